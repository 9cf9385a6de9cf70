"""The flight specification (issue 9, item 2): one object built from the flight options by every
command, validated once, flown by fly_spec, written into the flight summary and the design file."""
from __future__ import annotations

import argparse
import dataclasses
import json

import pytest

from nrv_sim import units as u
from nrv_sim.config import load_mission
from nrv_design.core import Design
from nrv_design.history_ext import BangBang
from nrv_sim import designfile
from nrv_sim.designfile import flight_spec_of
from nrv_sim.errors import InputError
from nrv_sim.flight import fly, fly_spec
from nrv_sim.history import BoundSelect, PhaseFraction, PiecewiseFraction, RideThreshold, Sin2Poly, load_tabulated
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
    d = flight_spec_of(m, Design(-25.828, 3.321, 7.89, 35.0))
    assert d["schema"] == SCHEMA and d["stop"] == "chute"
    assert d["timer"]["t_sep_s"] == 3.321 and d["entry"]["gamma0_deg"] == -25.828
    assert d["hardware"] == dataclasses.asdict(HardwareModel())
    doc = {"schema": designfile.SCHEMA, "flight_spec": d}
    assert designfile.design_point(doc) == {"threshold_g": 35.0, "t_sep_s": 3.321, "t_cd_s": 7.89, "gamma0_deg": -25.828}
    assert Design.of(doc) == Design(-25.828, 3.321, 7.89, 35.0)


# ----------------------------------------------------------------------------- from_dict (issue 31)
def _rules(tmp_path):
    table = tmp_path / "ca.csv"
    table.write_text("t_s,ca_fraction\n0,0.2\n9.5,0.2\n9.5,0.8\n40,0.6\n")
    return [BoundSelect("max", "min"), Sin2Poly([1.57, 0.0, 0.0], [0.0, 0.0, 1.57]),
            PiecewiseFraction([0.0, 5.0, 30.0], [[0.2, 0.9]]),
            RideThreshold(((1.0,), (0.0, 1.0)), ((2.0,), (1.0, 0.0))),
            PhaseFraction(((3.0,), (0.5, 1.0)), ((), (0.0,)), ((1.0,), (1.0, 0.0)), armed_ref="start"),
            BangBang([["max", "min"]], [[4.0]], [["min"]], [[]]), load_tabulated(table)]


SPEC_KW = [dict(), dict(gamma0_deg=-25.828, t_sep_s=3.321, t_cd_s=7.89, velocity0_fps=19100.3, mass_scale=1.01,
                        density_scale=0.93, rtol=1e-9, stop="chute"),
           dict(gamma0_deg=-29.1, stop="separation",
                hardware=HardwareModel(clock_tick_s=1e-3, clock_drift_ppm=40.0, threshold_offset_g=-0.3,
                                       dwell_s=0.002, sample_rate_hz=500.0, noise_sigma_g=0.1, bias_g=0.05, seed=3))]


@pytest.mark.parametrize("kw", SPEC_KW, ids=["defaults", "every-number", "hardware"])
def test_from_dict_reads_back_exactly_what_to_dict_writes_for_every_rule(tmp_path, kw):
    m = load_mission()
    for h in _rules(tmp_path):
        spec = FlightSpec.build(m, history=h, **kw)
        d = spec.to_dict()
        back = FlightSpec.from_dict(json.loads(json.dumps(d)))        # through a file's JSON
        assert back.to_dict() == d, h.describe()["kind"]
        assert FlightSpec.from_dict(d, m).to_dict() == d
        # the mission's values stay the mission's (None), the spec's own stay its own
        assert (back.gamma0_deg, back.velocity0_fps, back.rtol) == (spec.gamma0_deg, spec.velocity0_fps, spec.rtol)
        assert (back.timer, back.hardware, back.stop) == (spec.timer, spec.hardware, spec.stop)


@pytest.mark.parametrize("kw", SPEC_KW[1:], ids=["every-number", "hardware"])
def test_the_spec_read_back_flies_the_same_flight_bit_for_bit(tmp_path, kw):
    m = load_mission()
    for h in _rules(tmp_path)[::3]:
        spec = FlightSpec.build(m, history=h, **kw)
        a = fly_spec(spec, record=False)
        b = fly_spec(FlightSpec.from_dict(json.loads(json.dumps(spec.to_dict()))), record=False)
        assert [(e.name, e.t_s, e.detail) for e in a.events] == [(e.name, e.t_s, e.detail) for e in b.events]
        assert _strip(a.summary) == _strip(b.summary)


def test_from_dict_refuses_in_one_line_naming_the_field(tmp_path):
    m = load_mission()
    good = FlightSpec.build(m, gamma0_deg=-26.0).to_dict()

    def refused(edit, field, reason):
        d = json.loads(json.dumps(good))
        edit(d)
        with pytest.raises(InputError) as e:
            FlightSpec.from_dict(d, m, where="x.json")
        msg = str(e.value)
        assert "\n" not in msg and msg.startswith("x.json") and field in msg and reason in msg, msg

    refused(lambda d: d.update(schema="nrv-flight-spec/0"), "schema", "nrv-flight-spec/1")
    refused(lambda d: d["timer"].update(t_sep_s=600.0), "timer.t_sep_s", "60")
    refused(lambda d: d["timer"].update(t_cd_s="soon"), "timer.t_cd_s", "finite number")
    refused(lambda d: d["hardware"].update(noise_g=0.1), "hardware.noise_g", "unknown hardware field")
    refused(lambda d: d["hardware"].update(dwell_s=-1.0), "hardware.dwell_s", ">= 0")
    refused(lambda d: d["mission"]["hashes"].update(aero_nose="0" * 64), "mission.hashes.aero_nose", "not the mission's data")
    refused(lambda d: d["entry"].update(altitude_m=20000.0), "entry.altitude_m", "mission field")
    refused(lambda d: d["tolerances"].update(max_step_s=1.0), "tolerances.max_step_s", "not the mission's")
    refused(lambda d: d.update(ca_rule={"kind": "wiggle"}), "ca_rule.kind", "unknown history kind")
    refused(lambda d: d.update(dispersions=None), "dispersions", "expected an object")
    refused(lambda d: d.update(stop="apogee"), "stop", "one of")


# ----------------------------------------------------------------------------- one form per concept
def test_the_timer_options_are_declared_once_and_their_range_written_once():
    """--threshold-g / --t-sep-s / --t-cd-s: one declaration (nrv_timers.options) that every
    command and node uses; their ranges are SettingsLimits' alone (issue 31, item 5)."""
    import ast
    from pathlib import Path
    root = Path(__file__).resolve().parent.parent
    opts = {"--threshold-g", "--t-sep-s", "--t-cd-s"}
    users = []
    for f in sorted(root.glob("nrv*/**/*.py")):
        tree = ast.parse(f.read_text())
        for n in ast.walk(tree):
            if isinstance(n, ast.Call) and getattr(n.func, "attr", "") == "add_argument" and n.args \
                    and isinstance(n.args[0], ast.Constant) and n.args[0].value in opts:
                raise AssertionError(f"{f.relative_to(root)}:{n.lineno}: declares {n.args[0].value} itself")
            if isinstance(n, ast.Call) and getattr(n.func, "id", getattr(n.func, "attr", "")) == "add_timer_options":
                users.append(str(f.relative_to(root)))
            if isinstance(n, ast.Compare) and any(isinstance(c, ast.Constant) and c.value in (60, 60.0, 300, 300.0)
                                                  for c in n.comparators + [n.left]):
                src = ast.get_source_segment(f.read_text(), n) or ""
                assert not any(k in src for k in ("t_sep", "t_cd")), f"{f.relative_to(root)}:{n.lineno}: {src}"
    assert set(users) >= {"nrv_sim/options.py", "nrv_sim/tools/montecarlo.py", "nrv_design/optimize.py",
                          "nrv_design/certify.py", "nrv_design/tools/ocp_cli.py", "nrv_design/ros/design_node.py",
                          "nrv_timers/ros/timer_node.py"}, users
