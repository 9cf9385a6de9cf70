"""The simulator / flight-software boundary (issue 9, item 5) without DDS: the simulator node's
RemoteTimer (the g-switch on the simulation side, the timer logic behind exchanges) driven by a
stand-in for the timer node that runs TimerLogic as the node does, against the offline chain
(nrv_sim.onboard.TimerBank) on the same flights. Random hardware models, continuous and
sampled switches: the events must be equal bit for bit, with an exchange only at the start, the
switch's closure and the timer's deadlines."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from nrv_sim.batch import Flight
from nrv_sim.config import load_mission
from nrv_sim.history import BoundSelect
from nrv_sim.hardware import HardwareModel
from nrv_sim.onboard import TimerBank
from nrv_timers.core import TimerLogic, TimerSettings, TimerState

pytest.importorskip("rclpy")
from nrv_sim.ros.sim_node import RemoteTimer  # noqa: E402

SETTINGS = TimerSettings(35.0, 2.5, 8.14, "boundary")


class TimerNodeStandIn:
    """What the simulator node talks to: publish_state / wait_ack / commands, answered by a
    TimerLogic exactly as nrv_timers/ros/timer_node.py's on_state and publish_status do."""

    def __init__(self, hw: HardwareModel):
        self.logic = TimerLogic(1, SETTINGS, hw.clock)
        self.commands: dict[int, object] = {}
        self.seq = 0
        self.inputs: list[tuple] = []

    def status(self):
        b = self.logic
        return SimpleNamespace(state=int(b.state[0]), t_arm_s=float(b.t_arm_s[0]), next_wakeup_s=float(b.next_time_s()[0]),
                               settings=SimpleNamespace(threshold_g=float(b.threshold_g[0])), last_input_seq=self.seq,
                               n_commands=len(self.commands))

    def publish_state(self, t, exchange, comparator, **_):
        self.seq += 1
        self.inputs.append((t, bool(comparator)))
        if comparator and int(self.logic.state[0]) == TimerState.SAFE:
            events = self.logic.on_switch_closed(0, t, "g-switch closed (simulator)")
        else:
            events = self.logic.on_time(0, t)
        for e in events:
            if e.kind in ("separation", "chute"):
                n = len(self.commands) + 1
                self.commands[n] = SimpleNamespace(command=1 if e.kind == "separation" else 2, t_fire_s=e.t_s)
        return self.seq

    def wait_ack(self, seq):
        return self.status()

    def record_fault(self, *a, **k):          # pragma: no cover - a fault fails the comparison anyway
        raise AssertionError(f"fault: {a} {k}")


def _fly(m, timer):
    fl = Flight(m, 1, timer=timer, history=BoundSelect("nominal", "nominal"), stop="chute", start_sync=False)
    fl.sync_timer()
    fl.run()
    return fl


def _models():
    rng = np.random.default_rng(2026)
    out = [HardwareModel(), HardwareModel(clock_tick_s=0.001)]
    for k in range(10):
        sampled = k % 2 == 1
        out.append(HardwareModel(
            clock_tick_s=float(rng.choice([0.0, 0.001, 0.01])), clock_drift_ppm=float(rng.uniform(-200, 200)),
            threshold_offset_g=float(rng.uniform(-1.5, 1.5)), bias_g=float(rng.uniform(-0.8, 0.8)),
            dwell_s=float(rng.choice([0.0, 0.003, 0.02])),
            sample_rate_hz=float(rng.choice([100.0, 200.0, 1000.0])) if sampled else 0.0,
            noise_sigma_g=float(rng.uniform(0.0, 1.0)) if sampled else 0.0, seed=int(rng.integers(0, 1000))))
    return out


@pytest.mark.parametrize("hw", _models(), ids=lambda h: f"rate{h.sample_rate_hz:g}-dwell{h.dwell_s:g}-tick{h.clock_tick_s:g}")
def test_the_split_chain_flies_as_the_offline_chain(hw):
    m = load_mission()
    ref = _fly(m, TimerBank(1, SETTINGS, hw))
    node = TimerNodeStandIn(hw)
    remote = RemoteTimer(node, node.status(), 0.0, hw)
    fl = _fly(m, remote)
    for name in ("armed", "separation", "chute_deploy"):
        a, b = float(fl.ev_t[name][0]), float(ref.ev_t[name][0])
        assert math.isfinite(a) and a == b, (name, a, b)
    assert float(fl.ev_state["chute_deploy"]["q_pa"][0]) == float(ref.ev_state["chute_deploy"]["q_pa"][0])
    # exchanges: the start, the closure, the two deadlines (nothing for the switch's samples)
    assert remote.exchanges <= 4, remote.exchanges
    closed_at = [t for t, c in node.inputs if c]
    assert closed_at and closed_at[0] == float(ref.ev_t["armed"][0])
    # the local switch and the offline one saw the same samples
    assert int(remote.switch.samples_missed[0]) == int(ref.timer.samples_missed[0]) == 0


def test_the_timer_logic_alone_ignores_everything_but_the_switch_and_time():
    logic = TimerLogic(1, SETTINGS, HardwareModel(clock_tick_s=0.001).clock)
    assert logic.on_time(0, 1.0) == [] and int(logic.state[0]) == TimerState.SAFE
    ev = logic.on_switch_closed(0, 2.0)
    assert [e.kind for e in ev] == ["armed"] and float(logic.t_arm_s[0]) == 2.0
    assert float(logic.next_time_s()[0]) == pytest.approx(4.5)
    assert logic.on_switch_closed(0, 2.1) == []          # latched: a second closure is no second arming
    ev = logic.on_time(0, 20.0)                          # late: both deadlines, stamped with their own times
    assert [(e.kind, round(e.t_s, 9)) for e in ev] == [("separation", 4.5), ("chute", 12.64)]
    with pytest.raises(ValueError, match="backwards"):
        logic.on_time(0, 19.0)
