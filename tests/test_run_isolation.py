"""Run isolation (issue 12): a node that sees another run's traffic refuses it and says so.

Every stamped NRV message carries its run's id in header.frame_id (``run_id=<id>``), every
heartbeat as a token. The timer node (a real process, as ``nrv fly`` starts it, and in-process)
and the simulator (in-process) are sent forged messages of another run from a second
publisher: they are not acted on, and one warning line names the foreign run.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from nrv_ros import common as rc

REPO = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.skipif(not rc.workspace_built(), reason="ros2_ws not built (make setup)")


def test_run_tags():
    assert rc.run_tag("a-1") == "run_id=a-1" and rc.run_tag("") == ""
    assert rc.run_of("run_id=a-1") == "a-1"
    assert rc.run_of("timers#3 seq=7 run_id=b-2") == "b-2"
    assert rc.run_of("") == "" and rc.run_of("nrv") == "" and rc.run_of("recorder#2 ready run=x") == ""


def test_run_id_with_spaces_is_one_token():
    class _N:
        def get_logger(self):
            raise AssertionError("nothing to say")
    g = rc.RunGuard(_N(), " my run-7 ")
    assert g.run_id == "my_run-7" and rc.run_of(g.tag()) == "my_run-7"
    assert not g.foreign("timers#1 seq=0 " + g.tag(), "heartbeat")


# ----------------------------------------------------------------------------- helpers
class _Probe:
    """A participant of this test process: publishes forged vehicle states, watches the timer's status."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from nrv_msgs.msg import TimerStatus, VehicleState
        self.VehicleState = VehicleState
        self.ctx = rclpy.Context()
        rc.rclpy_init(context=self.ctx)
        self.node = rclpy.create_node("run_isolation_probe", context=self.ctx)
        self.pub = self.node.create_publisher(VehicleState, rc.T_STATE, rc.qos(rc.T_STATE))
        self.status = None
        self.node.create_subscription(TimerStatus, rc.T_STATUS, self._on_status, rc.qos(rc.T_STATUS))
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def _on_status(self, m):
        self.status = m

    def spin_until(self, cond, timeout_s: float) -> bool:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            self.ex.spin_once(timeout_sec=0.05)
            if cond():
                return True
        return False

    def state(self, run_id: str, seq: int, t_s: float, closed: bool, ax_g: float):
        m = self.VehicleState(t_s=t_s, seq=seq, exchange=True, gswitch_closed=closed, ax_g=ax_g)
        m.header.frame_id = rc.run_tag(run_id)
        self.pub.publish(m)

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


def _stop(proc) -> str:
    proc.terminate()
    try:
        out, _ = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out


# ----------------------------------------------------------------------------- the timer, as a process
def test_timer_node_refuses_another_runs_states():
    """The timer of run A ignores run B's vehicle states (even an arming one), says so once
    naming run B, and still serves run A (its status carries run A's id)."""
    env = rc.project_env()
    env["NRV_RUN_ID"] = "run_A-1"
    proc = subprocess.Popen([sys.executable, "-m", "nrv_timers.ros.timer_node"], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    probe = None
    try:
        probe = _Probe()
        assert probe.spin_until(lambda: probe.status is not None, 60), "no timer status"
        assert probe.status.header.frame_id == "run_id=run_A-1"
        assert probe.spin_until(lambda: probe.pub.get_subscription_count() >= 1, 30)
        # run B's states: an exchange that would arm the timer, twice
        probe.state("run_B-2", 1, 1.0, True, 40.0)
        probe.state("run_B-2", 2, 1.5, True, 40.0)
        probe.spin_until(lambda: False, 2.0)
        assert probe.status.last_input_seq == 0 and probe.status.state == 0, "acted on another run's state"
        # run A's state is acknowledged
        probe.state("run_A-1", 1, 1.0, False, 1.0)
        assert probe.spin_until(lambda: probe.status.last_input_seq == 1, 30), "run A's state not acknowledged"
        assert probe.status.state == 0 and probe.status.header.frame_id == "run_id=run_A-1"
    finally:
        if probe is not None:
            probe.close()
        out = _stop(proc)
    refused = [ln for ln in out.splitlines() if "REFUSED" in ln]
    assert len(refused) == 1, out
    assert "run_id 'run_B-2'" in refused[0] and "this run: 'run_A-1'" in refused[0], refused


# ----------------------------------------------------------------------------- in-process: adoption, the simulator
@pytest.fixture
def ctx():
    import rclpy
    c = rclpy.Context()
    rc.rclpy_init(context=c)
    yield c
    c.try_shutdown()


def test_timer_without_run_id_follows_the_first_simulator(ctx, monkeypatch):
    from nrv_msgs.msg import VehicleState
    from nrv_timers.ros.timer_node import TimerNode
    monkeypatch.delenv("NRV_RUN_ID", raising=False)
    tm = TimerNode(context=ctx)
    try:
        assert tm.guard.run_id == ""
        tm.on_state(VehicleState(t_s=0.5, seq=1, exchange=True, ax_g=1.0))          # untagged: accepted
        assert tm.last_seq == 1 and tm.guard.run_id == ""
        m = VehicleState(t_s=1.0, seq=2, exchange=True, ax_g=1.0)
        m.header.frame_id = "run_id=first"
        tm.on_state(m)
        assert tm.last_seq == 2 and tm.guard.run_id == "first"                       # adopted
        m = VehicleState(t_s=1.5, seq=3, exchange=True, gswitch_closed=True, ax_g=40.0)
        m.header.frame_id = "run_id=second"
        tm.on_state(m)
        assert tm.last_seq == 2 and int(tm.bank.state[0]) == 0 and tm.guard.refused == {"second": 1}
        assert tm.hb.guard is tm.guard and tm.hb._frame_id("seq=2").endswith("run_id=first")
    finally:
        tm.destroy_node()


def test_simulator_refuses_another_runs_timer(ctx):
    """The simulator of run A: run B's timer status, command and heartbeat are not acted on
    (no status, no command, the timer not seen alive); run A's and untagged ones are."""
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Header
    from nrv_msgs.msg import TimerCommand, TimerStatus
    from nrv_sim.ros.sim_node import TIMER_NODE, SimNode
    from rclpy.parameter import Parameter
    import rclpy
    sim = SimNode(context=ctx, parameter_overrides=[Parameter("run_id", value="run_A-1")])
    try:
        assert sim.guard.run_id == "run_A-1" and sim.state_msg.header.frame_id == "run_id=run_A-1"
        st = TimerStatus(seq=5, last_input_seq=3, n_commands=1)
        st.header.frame_id = "run_id=run_B-2"
        sim._on_status(st)
        cmd = TimerCommand(command=TimerCommand.SEPARATION, t_fire_s=2.0, seq=1)
        cmd.header.frame_id = "run_id=run_B-2"
        sim._on_command(cmd)
        assert sim.status is None and sim.commands == {} and sim.progress_seq == 0
        # a heartbeat of run B's timer, through DDS: no sign of life of run A's timer
        other = rclpy.create_node("forger", context=ctx)
        pub = other.create_publisher(Header, rc.T_HEARTBEAT + TIMER_NODE, rc.qos_heartbeat())
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(sim)
        ex.add_node(other)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 3.0:
            pub.publish(Header(frame_id="timers#1 seq=3 run_id=run_B-2"))
            ex.spin_once(timeout_sec=0.05)
        assert TIMER_NODE not in sim.hb.last_seen
        assert sim.guard.refused["run_B-2"] >= 3
        # run A's and untagged messages are taken
        st.header.frame_id = "run_id=run_A-1"
        sim._on_status(st)
        cmd.header.frame_id = ""
        sim._on_command(cmd)
        assert sim.status is st and 1 in sim.commands
        t0 = time.monotonic()
        while TIMER_NODE not in sim.hb.last_seen and time.monotonic() - t0 < 5.0:
            pub.publish(Header(frame_id="timers#2 seq=3 run_id=run_A-1"))
            ex.spin_once(timeout_sec=0.05)
        assert TIMER_NODE in sim.hb.last_seen
        ex.shutdown()
        other.destroy_node()
    finally:
        sim.destroy_node()


# ----------------------------------------------------------------------------- the settings path
def _settings(run_id: str = "", design_id: str = "d", th: float = 30.0):
    from nrv_msgs.msg import TimerSettings
    return TimerSettings(threshold_g=th, t_sep_s=2.0, t_cd_s=8.0, design_id=design_id, design_hash="", run_id=run_id)


def test_timer_node_refuses_another_runs_settings_through_the_service():
    """The timer of run A (a process, as nrv fly starts it) refuses run B's settings through
    /nrv/load_timer_settings: accepted = false, the reason names both runs, one warning line per
    request; untagged settings (``ros2 service call`` by hand) and run A's own are accepted."""
    from nrv_msgs.srv import LoadTimerSettings
    env = rc.project_env()
    env["NRV_RUN_ID"] = "run_A-1"
    proc = subprocess.Popen([sys.executable, "-m", "nrv_timers.ros.timer_node"], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    probe = None
    try:
        probe = _Probe()
        cli = probe.node.create_client(LoadTimerSettings, rc.S_LOAD)
        assert probe.spin_until(cli.service_is_ready, 60), "no settings service"

        def call(settings):
            fut = cli.call_async(LoadTimerSettings.Request(settings=settings))
            assert probe.spin_until(fut.done, 20), "no response"
            return fut.result()

        r = call(_settings("run_B-2", "B's design", 40.0))
        assert not r.accepted
        assert "run_id 'run_B-2'" in r.reason and "'run_A-1'" in r.reason, r.reason
        assert probe.spin_until(lambda: probe.status is not None, 30)
        assert probe.status.settings_version == 0 and probe.status.settings.design_id == "power-on"
        r = call(_settings("", "by hand", 30.0))                   # untagged: accepted
        assert r.accepted, r.reason
        assert probe.spin_until(lambda: probe.status.settings_version == 1, 20)
        assert probe.status.settings.design_id == "by hand" and probe.status.settings.run_id == ""
        r = call(_settings("run_B-2", "B again", 40.0))            # refused again: said again
        assert not r.accepted and "run_B-2" in r.reason
        r = call(_settings("run_A-1", "A's design", 31.0))         # this run's own: accepted
        assert r.accepted, r.reason
        assert probe.spin_until(lambda: probe.status.settings_version == 2, 20)
        assert probe.status.settings.design_id == "A's design" and probe.status.settings.run_id == "run_A-1"
        assert probe.status.settings.threshold_g == 31.0
    finally:
        if probe is not None:
            probe.close()
        out = _stop(proc)
    refused = [ln for ln in out.splitlines() if "REFUSED" in ln]
    assert len(refused) == 2, out                                 # one line per refused request
    for ln, design in zip(refused, ("B's design", "B again")):
        assert "WARN" in ln and repr(design) in ln, ln
        assert "run_id 'run_B-2'" in ln and "this timer's run: 'run_A-1'" in ln, ln
    assert sum("ACCEPTED" in ln for ln in out.splitlines()) == 2, out


def test_timer_without_run_id_adopts_the_first_tagged_settings(ctx, monkeypatch):
    from nrv_msgs.srv import LoadTimerSettings
    from nrv_timers.ros.timer_node import TimerNode
    monkeypatch.delenv("NRV_RUN_ID", raising=False)
    tm = TimerNode(context=ctx)
    try:
        def load(s):
            return tm.on_load(LoadTimerSettings.Request(settings=s), LoadTimerSettings.Response())
        assert load(_settings("", "hand")).accepted and tm.guard.run_id == ""
        assert load(_settings("first", "one")).accepted and tm.guard.run_id == "first"
        assert tm.settings_msg.run_id == "first"
        r = load(_settings("second", "two", 40.0))
        assert not r.accepted and "'second'" in r.reason and "'first'" in r.reason
        assert tm.settings_msg.design_id == "one" and tm.settings_version == 2 and tm.guard.refused == {"second": 1}
    finally:
        tm.destroy_node()


def test_simulator_refuses_another_runs_settings_on_the_topic(ctx):
    """/nrv/timer_settings of another run (its run_id field) is not what the simulator of run A
    waits for; run A's and untagged settings are. Through DDS (latched), then directly."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from nrv_msgs.msg import TimerSettings
    from nrv_sim.ros.sim_node import SimNode
    sim = SimNode(context=ctx, parameter_overrides=[Parameter("run_id", value="run_A-1")])
    other = rclpy.create_node("forger", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    try:
        pub = other.create_publisher(TimerSettings, rc.T_SETTINGS, rc.qos(rc.T_SETTINGS))
        ex.add_node(sim)
        ex.add_node(other)
        pub.publish(_settings("run_B-2", "B's design", 40.0))
        t0 = time.monotonic()
        while not sim.guard.refused and time.monotonic() - t0 < 10.0:
            ex.spin_once(timeout_sec=0.05)
        assert sim.guard.refused == {"run_B-2": 1} and sim.settings is None
        pub.publish(_settings("run_A-1", "A's design", 31.0))
        t0 = time.monotonic()
        while sim.settings is None and time.monotonic() - t0 < 10.0:
            ex.spin_once(timeout_sec=0.05)
        assert sim.settings is not None and sim.settings.design_id == "A's design" and sim.settings.run_id == "run_A-1"
        sim._on_settings(_settings("run_B-2", "B again"))
        assert sim.settings.design_id == "A's design" and sim.guard.refused == {"run_B-2": 2}
        sim._on_settings(_settings("", "untagged"))
        assert sim.settings.design_id == "untagged"
    finally:
        ex.shutdown()
        other.destroy_node()
        sim.destroy_node()


def _design_settings(design_id: str, th: float = 30.0):
    from nrv_design.ros.design_node import Pushed
    from nrv_timers.core import TimerSettings
    return Pushed(TimerSettings(th, 2.0, 8.0, design_id), data_hash="h")


def test_design_node_tags_its_settings(ctx, monkeypatch):
    """The design node takes its run id as the others do (``run_id`` parameter, else NRV_RUN_ID)
    and puts it in the settings it pushes and publishes and in its heartbeat; a timer of another
    run refuses them (exit 4), the timer of its own run loads them."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from nrv_msgs.msg import TimerSettings
    from nrv_design.ros.design_node import DesignNode
    from nrv_timers.ros.timer_node import TimerNode
    monkeypatch.delenv("NRV_RUN_ID", raising=False)
    d = DesignNode(_design_settings("none"), context=ctx)
    assert d.msg.run_id == "" and d.guard.run_id == ""            # no run id: untagged
    d.destroy_node()
    d = DesignNode(_design_settings("p"), context=ctx, parameter_overrides=[Parameter("run_id", value="run P-3")])
    assert d.msg.run_id == "run_P-3" and d.hb._frame_id("pushed").endswith("run_id=run_P-3")
    d.destroy_node()
    monkeypatch.setenv("NRV_RUN_ID", "run_B-2")
    tm = TimerNode(context=ctx, parameter_overrides=[Parameter("run_id", value="run_A-1")])
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(tm)
    got = []
    try:
        b = DesignNode(_design_settings("B's design", 40.0), service_timeout_s=20.0, context=ctx)   # run B (env)
        assert b.msg.run_id == "run_B-2" and b.hb.guard is b.guard
        ex.add_node(b)
        ex.spin_until_future_complete(b.done, timeout_sec=30)
        assert b.done.done() and b.done.result() == 4 and not b.pushed
        assert tm.settings_version == 0 and tm.settings_msg.design_id == "power-on"
        ex.remove_node(b)
        b.destroy_node()
        tm.create_subscription(TimerSettings, rc.T_SETTINGS, got.append, rc.qos(rc.T_SETTINGS))
        a = DesignNode(_design_settings("A's design", 31.0), service_timeout_s=20.0, exit_after_push=True,
                       run_id="run_A-1", context=ctx)
        ex.add_node(a)
        ex.spin_until_future_complete(a.done, timeout_sec=30)
        assert a.done.done() and a.done.result() == 0 and a.pushed
        assert tm.settings_version == 1 and tm.settings_msg.design_id == "A's design"
        assert tm.settings_msg.run_id == "run_A-1"
        t0 = time.monotonic()
        while not got and time.monotonic() - t0 < 10:
            ex.spin_once(timeout_sec=0.05)
        assert got and got[-1].run_id == "run_A-1" and got[-1].design_id == "A's design"
        ex.remove_node(a)
        a.destroy_node()
    finally:
        ex.shutdown()
        tm.destroy_node()
