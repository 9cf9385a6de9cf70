"""The flight specification (issue 9, item 2): one object built from the flight options by every
command, validated once, flown by fly_spec, written into the flight summary and the design file."""
from __future__ import annotations

import argparse
import dataclasses

import pytest

from nrv_sim import units as u
from nrv_sim.config import load_mission
from nrv_sim.designfile import flight_spec_of
from nrv_sim.errors import InputError
from nrv_sim.flight import fly, fly_spec
from nrv_sim.history import BoundSelect
from nrv_sim.options import add_flight_options, flight_spec
from nrv_sim.spec import SCHEMA, FlightSpec
from nrv_sim.hardware import HardwareModel
from nrv_timers.core import SettingsError, TimerSettings


def _args(*argv):
    ap = argparse.ArgumentParser()
    add_flight_options(ap)
    return ap.parse_args(list(argv))


def _strip(s):
    s = dict(s)
    s["provenance"] = {k: v for k, v in s["provenance"].items() if k != "created_utc"}
    return s


def test_the_options_build_one_spec_and_it_flies_as_the_keywords():
    spec = flight_spec(_args("--ca-before", "max", "--ca-after", "min", "--gamma0-deg", "-27", "--t-sep-s", "3.0",
                             "--accel-rate-hz", "500", "--gswitch-dwell-s", "0.004", "--density-scale", "1.1"))
    assert isinstance(spec, FlightSpec)
    assert spec.timer == TimerSettings(35.0, 3.0, 8.14, "")
    assert spec.hardware == HardwareModel(sample_rate_hz=500.0, dwell_s=0.004)
    assert spec.history.describe() == BoundSelect("max", "min").describe()
    assert (spec.gamma0_deg, spec.density_scale) == (-27.0, 1.1)
    a = fly_spec(spec, record=False)
    b = fly(spec.mission, ca_before="max", ca_after="min", gamma0_deg=-27.0, t_sep_s=3.0, density_scale=1.1,
            hardware=HardwareModel(sample_rate_hz=500.0, dwell_s=0.004), record=False)
    assert _strip(a.summary) == _strip(b.summary)
    assert a.spec == spec and a.summary["flight_spec"] == spec.to_dict()


def test_the_spec_as_data():
    m = load_mission()
    spec = FlightSpec.build(m, gamma0_deg=-24.0, t_cd_s=9.0, hardware=HardwareModel(clock_tick_s=0.001), stop="chute")
    d = spec.to_dict()
    assert d["schema"] == SCHEMA and d["mission"]["data_hash"] == m.data_hash()
    e = d["entry"]
    assert e["gamma0_deg"] == pytest.approx(-24.0) and e["velocity_fps"] == pytest.approx(u.mps_to_fps(e["velocity_mps"]))
    assert e["altitude_ft"] == pytest.approx(100000.0, rel=1e-6)
    assert d["timer"] == {"threshold_g": 35.0, "t_sep_s": 2.5, "t_cd_s": 9.0, "design_id": ""}
    assert d["hardware"] == dataclasses.asdict(HardwareModel(clock_tick_s=0.001))
    assert d["tolerances"]["rtol"] == m.integration.rtol and d["stop"] == "chute"
    assert d["ca_rule"] == {"kind": "bounds", "before": "nominal", "after": "nominal"}


def test_the_spec_refuses_what_cannot_fly():
    m = load_mission()
    with pytest.raises(SettingsError, match="t_sep_s"):
        FlightSpec.build(m, t_sep_s=-1.0)
    with pytest.raises(SettingsError, match="dwell_s"):
        FlightSpec.build(m, hardware=HardwareModel(dwell_s=5.0))
    with pytest.raises(ValueError, match="stop"):
        FlightSpec.build(m, stop="apogee")
    with pytest.raises(InputError, match="entry angle"):
        FlightSpec.build(m, gamma0_deg=10.0)
    with pytest.raises(ValueError, match="density_scale"):
        FlightSpec.build(m, density_scale=0.0)
    with pytest.raises(TypeError, match="history"):
        FlightSpec(m, TimerSettings(), history="nominal")
    with pytest.raises(InputError, match="--t-cd-s"):          # the options name the option
        flight_spec(_args("--t-cd-s", "400"))
    spec = FlightSpec.build(m)
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.stop = "chute"


def test_the_design_file_carries_the_flight_at_the_design_point():
    m = load_mission()
    doc = {"timer": {"threshold_g": 35.0, "t_sep_s": 3.321, "t_cd_s": 7.89}, "gamma0_deg": -25.828}
    d = flight_spec_of(m, doc)
    assert d["schema"] == SCHEMA and d["stop"] == "chute"
    assert d["timer"]["t_sep_s"] == 3.321 and d["entry"]["gamma0_deg"] == pytest.approx(-25.828)
    assert d["hardware"] == dataclasses.asdict(HardwareModel())
