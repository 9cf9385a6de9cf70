"""A flight's result as data (issue 9, item 2's result object): nrv_sim.flight.FlightResult carries
the events (Event: name, time, detail, State), the states at the key events, the criteria and the
loads as typed fields; the flight summary is written from them and says the same."""
from __future__ import annotations

import dataclasses

import pytest

from nrv_sim import units as u
from nrv_sim.config import load_mission
from nrv_sim.flight import Event, FlightResult, State, fly


@pytest.fixture(scope="module")
def m():
    return load_mission()


def test_the_result_holds_the_flight_as_data(m):
    r = fly(m)
    assert isinstance(r, FlightResult) and r.events and all(isinstance(e, Event) for e in r.events)
    s = r.summary
    assert [e.name for e in r.events] == [e["name"] for e in s["events"]]
    for e, se in zip(r.events, s["events"]):
        assert isinstance(e.state, State) and e.t_s == se["t_s"] and e.state.english() == se["state"]
    dep = r.deployment
    assert isinstance(dep, State) and dep.phase == "nose"
    assert (dep.t_s, dep.q_pa, dep.altitude_m, dep.mach) == (s["deployment"]["t_s"], s["deployment"]["q_pa"],
                                                             s["deployment"]["h_m"], s["deployment"]["mach"])
    assert s["deployment"]["q_psf"] == u.pa_to_psf(dep.q_pa)
    assert r.arming.t_s == s["arming_t_s"] == r.events_named("armed")[0].t_s
    assert r.separation.t_s == s["separation_t_s"]
    assert r.peak_q.q_pa == s["peak_q"]["q_pa"] and r.peak_q.t_s > r.arming.t_s
    assert r.touchdown.velocity_mps == s["touchdown"]["speed_mps"] and r.touchdown.phase == "landed"
    assert r.criteria == s["criteria"] and r.criteria["all_pass"] is True
    assert r.loads == s["loads"] and r.peak_ax_g == s["peak_ax_g"]
    tr = r.trajectory()
    assert tr["t_s"][-1] == pytest.approx(r.touchdown.t_s)
    with pytest.raises(dataclasses.FrozenInstanceError):
        dep.q_pa = 0.0


def test_a_flight_stopped_at_the_chute_has_no_touchdown(m):
    r = fly(m, stop="chute", record=False)
    assert r.touchdown is None and r.summary["touchdown"] is None
    assert r.deployment is not None and r.events[-1].name == "chute_deploy"
    assert r.criteria["touchdown_speed"]["value_fps"] is None and r.criteria["touchdown_speed"]["pass"] is False
    assert r.criteria == r.summary["criteria"]
