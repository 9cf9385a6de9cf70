"""ROS 2 timer node (``ros2 run nrv_timers timers`` / ``python -m nrv_timers.ros.timer_node``).

A thin wrapper of :class:`nrv_timers.core.TimerLogic` (n = 1), the flight software as it would
run on its own hardware. Its only inputs are, from each ``/nrv/vehicle_state``: the g-switch's
output ``gswitch_closed`` (latched closed) and the sim time ``t_s`` (never altitude, velocity or
the acceleration: the g-switch and its accelerometer are hardware, simulated on the simulation
side by the simulator node, ``nrv_sim.gswitch``). A state with ``gswitch_closed`` while the
timer is SAFE arms it at that state's time (the simulator publishes the exact closing instant as
an exchange).

Outputs: ``/nrv/timer_command`` (separation / chute deploy, stamped with the fire time) and the
latched ``/nrv/timer_status``, which also acknowledges every exchange state
(``last_input_seq``), announces when the outputs can next change (``next_wakeup_s``: a deadline)
and carries the settings in effect, whose ``threshold_g`` the simulator's g-switch closes at
(``watch_level_g`` = that threshold, ``watch_direction`` +1 while SAFE). Serves
``/nrv/load_timer_settings``: invalid settings and any change after arming are refused with the
reason; every decision is logged.

The timer's hardware is its clock (``nrv_timers.core.ClockModel``): ``clock_tick_s`` (default
1 ms) and ``clock_drift_ppm``, one ROS parameter (and option) each. The g-switch's hardware
(threshold offset, dwell, sampling, noise, bias, seed) is the simulator's and is not modelled
here; given to this node by those names it is refused with that reason.

Run identity: the node's run id (``run_id`` parameter / ``--run-id``, else ``NRV_RUN_ID``, which
``nrv fly`` sets; else adopted from the first simulator state that carries one) is in the
header.frame_id (``run_id=<id>``) of everything it publishes; a vehicle state of another run is
refused with one warning line naming that run and never acted on (:class:`nrv_ros.common.RunGuard`).
Settings loads carry the run they are for (``TimerSettings.run_id``, filled by the design node):
settings of another run are refused (``accepted = false``, the reason names both run ids, one
warning line per request); untagged settings (``ros2 service call`` by hand) are accepted; a
timer without a run id adopts the id of the first tagged settings or state it meets.
Protocol: docs/ros_interfaces.md; parameters: docs/ros.md.
"""
from __future__ import annotations

import argparse
import math
import os
import sys

from rclpy.node import Node

from nrv_ros import common as rc
from nrv_timers.options import add_timer_options
from nrv_timers.core import COMMAND_KINDS, ClockModel, SettingsError, TimerLogic, TimerSettings, TimerState

NODE_NAME = "timers"
#: the timer clock's fields beyond the tick, each a ROS parameter and an option of this node
#: (the names of nrv_timers.core.ClockModel; 0 = the ideal timer)
HARDWARE_PARAMS = {
    "clock_drift_ppm": (float, "timer clock drift, ppm (positive = fast clock, fires early; default 0)"),
}
#: the names under which the simulator takes the g-switch's hardware (nrv_sim.hardware.SwitchModel,
#: not modelled here): refused by name, with the reason, as parameters and options of this node
SIMULATOR_HARDWARE = ("threshold_offset_g", "dwell_s", "sample_rate_hz", "noise_sigma_g", "bias_g", "seed")
PROGRESS_EVERY = 200   # states between unsolicited status messages (flow control of the simulator)


def build_parser() -> argparse.ArgumentParser:
    d = TimerSettings()
    ap = argparse.ArgumentParser(
        prog="timers", description="NRV onboard timer node: g-switch + separation and chute timers over ROS 2. "
        "ROS parameters (override with --ros-args -p name:=value): clock_tick_s, threshold_g, t_sep_s, t_cd_s, "
        + ", ".join(HARDWARE_PARAMS) + " "
        "(power-on settings; the design node loads the flight's settings through /nrv/load_timer_settings).")
    ap.add_argument("--clock-tick-s", type=float, default=None, help="timer resolution, s (default 0.001)")
    hw = ap.add_argument_group("the timer's clock (nrv_timers.core.ClockModel; default ideal)")
    for f, (typ, text) in HARDWARE_PARAMS.items():
        hw.add_argument("--" + f.replace("_", "-"), type=typ, default=None, help=text)
    for f in SIMULATOR_HARDWARE:   # the g-switch's: refused with the reason (not argparse's "unrecognized")
        hw.add_argument("--" + f.replace("_", "-"), dest="switch_" + f, default=None, help=argparse.SUPPRESS)
    add_timer_options(ap, default_text=f"{d.threshold_g:g} g, {d.t_sep_s:g} s, {d.t_cd_s:g} s", prefix="power-on ")
    ap.add_argument("--run-id", default=None, help="this run's identity (default $NRV_RUN_ID, set by nrv fly; else the "
                    "first simulator's): vehicle states of another run are refused")
    return ap


def _f(x) -> float:
    return float(x)


class TimerNode(Node):
    """The timer node: parameters declared up front (the command-line options give their
    defaults), TimerLogic built from them, publishers/subscription/service created here; the
    state handling (:meth:`on_state`) and the settings service (:meth:`on_load`) are plain
    methods that tests can drive without a process."""

    def __init__(self, args=None, **node_kw):
        from nrv_msgs.msg import TimerCommand, TimerStatus, VehicleState  # lazy: keeps rclpy off start-up
        from nrv_msgs.msg import TimerSettings as TimerSettingsMsg  # lazy: keeps rclpy off start-up
        from nrv_msgs.srv import LoadTimerSettings  # lazy: keeps rclpy off start-up
        super().__init__(NODE_NAME, **node_kw)
        args = args if args is not None else build_parser().parse_args([])
        d = TimerSettings()
        pick = lambda a, v: v if a is None else a  # noqa: E731
        p = rc.declare_parameters(self, {
            "clock_tick_s": (float, float(pick(args.clock_tick_s, 0.001))),
            "threshold_g": (float, float(pick(args.threshold_g, d.threshold_g))),
            "t_sep_s": (float, float(pick(args.t_sep_s, d.t_sep_s))),
            "t_cd_s": (float, float(pick(args.t_cd_s, d.t_cd_s))),
            "run_id": (str, pick(getattr(args, "run_id", None), rc.env_run_id())),
            **{f: (typ, typ(pick(getattr(args, f, None), 0))) for f, (typ, _) in HARDWARE_PARAMS.items()},
        })
        for f in SIMULATOR_HARDWARE:
            given = getattr(args, "switch_" + f, None)
            if given is None and f in getattr(self, "_parameter_overrides", {}):
                given = self._parameter_overrides[f].value
            if given is not None:
                raise rc.ParameterError(f"{f}={given}: the g-switch's hardware, flown by the simulator node "
                                        f"(nrv_sim sim / nrv fly option {f.replace('_', '-')}), not by the timer")
        self.guard = rc.RunGuard(self, p["run_id"].strip(), adopt=True)
        self.VehicleState, self.TimerSettingsMsg = VehicleState, TimerSettingsMsg
        self.hw = ClockModel(clock_tick_s=p["clock_tick_s"], **{f: p[f] for f in HARDWARE_PARAMS})
        s0 = TimerSettings(p["threshold_g"], p["t_sep_s"], p["t_cd_s"], "power-on")
        self.bank = TimerLogic(1, s0, self.hw)  # raises SettingsError on bad parameters
        self.settings_msg = self._to_msg(s0, "")
        self.settings_version = 0
        self.last_seq = 0
        self.last_t = math.nan
        self.n_commands = 0
        self.status_seq = 0
        self.TimerCommand, self.TimerStatus = TimerCommand, TimerStatus
        self.pub_status = self.create_publisher(TimerStatus, rc.T_STATUS, rc.qos(rc.T_STATUS))
        self.pub_cmd = self.create_publisher(TimerCommand, rc.T_COMMAND, rc.qos(rc.T_COMMAND))
        self.next_wakeup = float(self.bank.next_time_s()[0])
        self.sub_state = self.create_subscription(VehicleState, rc.T_STATE, self.on_state, rc.qos(rc.T_STATE))
        self.srv = self.create_service(LoadTimerSettings, rc.S_LOAD, self.on_load)
        self.hb = rc.Heartbeat(self, NODE_NAME, info=lambda: f"seq={self.last_seq}", guard=self.guard)
        self.get_logger().info(
            f"timer ready: tick {self.hw.clock_tick_s:g} s{self._hardware_text()}, power-on settings threshold {s0.threshold_g:g} g, "
            f"t_sep {s0.t_sep_s:g} s, t_cd {s0.t_cd_s:g} s; run id {self.guard.run_id or '(from the simulator)'!r}")
        self.publish_status()

    def _hardware_text(self) -> str:
        """The non-ideal clock fields beyond the tick, for the start-up line ('' if ideal)."""
        d = {f: getattr(self.hw, f) for f in HARDWARE_PARAMS if getattr(self.hw, f)}
        return (", hardware " + " ".join(f"{k}={v:g}" for k, v in d.items())) if d else ""

    def _to_msg(self, s: TimerSettings, design_hash: str, run_id: str = ""):
        return self.TimerSettingsMsg(threshold_g=float(s.threshold_g), t_sep_s=float(s.t_sep_s), t_cd_s=float(s.t_cd_s),
                                     design_id=s.design_id, design_hash=design_hash, run_id=run_id)

    def publish_status(self):
        b = self.bank
        self.status_seq += 1
        m = self.TimerStatus()
        m.header.stamp = rc.stamp_of(self.last_t if math.isfinite(self.last_t) else 0.0)
        m.header.frame_id = self.guard.tag()
        m.state = int(b.state[0])
        m.locked = bool(b.locked()[0])
        m.t_arm_s = _f(b.t_arm_s[0])
        m.t_sep_fire_s = _f(b.t_sep_fire_s[0])
        m.t_cd_fire_s = _f(b.t_cd_fire_s[0])
        m.next_wakeup_s = _f(b.next_time_s()[0])
        m.watch_level_g = _f(b.threshold_g[0])       # what the g-switch is set to close at (sensed)
        m.watch_direction = 1 if int(b.state[0]) == TimerState.SAFE else 0
        m.settings = self.settings_msg
        m.seq = self.status_seq
        m.last_input_seq = self.last_seq
        m.last_input_t_s = self.last_t
        m.n_commands = self.n_commands
        m.clock_tick_s = float(self.hw.clock_tick_s)
        m.settings_version = self.settings_version
        self.pub_status.publish(m)

    def on_state(self, msg):
        """Executor callback of every vehicle state (the EventsExecutor hands each one over from
        C++: the node keeps up with the simulator's stream through rclpy's public API)."""
        if self.guard.foreign(msg.header.frame_id, f"vehicle state (seq {msg.seq}, t={float(msg.t_s):g} s)"):
            return
        if msg.seq <= self.last_seq:
            self.get_logger().warning(f"ignoring vehicle state seq {msg.seq} (already at {self.last_seq})")
            return
        t = float(msg.t_s)
        arm = bool(msg.gswitch_closed) and int(self.bank.state[0]) == TimerState.SAFE
        if (not arm and not msg.exchange and msg.seq % PROGRESS_EVERY
                and t + 1e-9 < self.next_wakeup and t >= self.last_t):
            # nothing can happen before the next wakeup (TimerLogic.on_time would be a no-op)
            self.last_seq = int(msg.seq)
            self.last_t = t
            return
        try:
            if arm:
                events = self.bank.on_switch_closed(0, t, "g-switch closed (simulator)")
            else:
                events = self.bank.on_time(0, t)
        except ValueError as e:
            self.get_logger().error(f"state seq {msg.seq} t={t!r}: {e}")
            events = []
        self.next_wakeup = float(self.bank.next_time_s()[0])
        self.last_seq = int(msg.seq)
        self.last_t = t
        for e in events:
            self.get_logger().info(f"t={e.t_s:.6f} s: {e.kind}" + (f" ({e.detail})" if e.detail else ""))
            if e.kind in COMMAND_KINDS:
                c = self.TimerCommand()
                c.header.stamp = rc.stamp_of(e.t_s)
                c.header.frame_id = self.guard.tag()
                c.command = self.TimerCommand.SEPARATION if e.kind == "separation" else self.TimerCommand.CHUTE_DEPLOY
                c.t_fire_s = float(e.t_s)
                self.n_commands += 1
                c.seq = self.n_commands
                self.pub_cmd.publish(c)
        # exchanges are acknowledged; progress every PROGRESS_EVERY states lets the simulator
        # keep its flow-control window (it never runs more than a window ahead of the timer)
        if msg.exchange or events or msg.seq % PROGRESS_EVERY == 0:
            self.publish_status()

    def on_load(self, req, resp):
        s = req.settings
        run = "_".join(s.run_id.split())
        if self.guard.foreign_run(run, f"settings load request (design {s.design_id!r})", log=False):
            reason = (f"settings of another run: run_id {run!r} (this timer's run: {self.guard.run_id!r}); not loaded "
                      f"(two runs on ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')}: give each its own)")
            self.get_logger().warning(f"settings REFUSED (design {s.design_id!r}): {reason}")
            resp.accepted = False
            resp.reason = reason
            return resp
        new = TimerSettings(s.threshold_g, s.t_sep_s, s.t_cd_s, s.design_id)
        try:
            ok, reason = self.bank.load(0, new, self.last_t)
        except SettingsError as e:  # defensive: load() reports, it should not raise
            ok, reason = False, str(e)
        if ok:
            self.settings_version += 1
            self.next_wakeup = float(self.bank.next_time_s()[0])
            self.settings_msg = self._to_msg(new, s.design_hash, run)
            self.get_logger().info(
                f"settings ACCEPTED (version {self.settings_version}): threshold {new.threshold_g:g} g, "
                f"t_sep {new.t_sep_s:g} s, t_cd {new.t_cd_s:g} s, design {new.design_id!r} hash {s.design_hash[:12]!r}, "
                + (f"run_id {run!r}" if run else "untagged"))
            self.publish_status()
        else:
            st = TimerState(int(self.bank.state[0])).name
            self.get_logger().warning(f"settings REFUSED (state {st}): {reason}; request threshold "
                                      f"{s.threshold_g!r} g, t_sep {s.t_sep_s!r} s, t_cd {s.t_cd_s!r} s, design {s.design_id!r}")
        resp.accepted = bool(ok)
        resp.reason = "ok" if ok else reason
        return resp



def main(argv=None) -> int:
    """Init, spin until SIGINT/SIGTERM (or the launcher's death), shut down."""
    args = rc.init_node_process(argv, build_parser(), "nrv_timers.ros.timer_node")
    # the EventsExecutor (rc.make_executor): every state through its callback at ~15 us of CPU
    # (the SingleThreadedExecutor: ~150 us a state, more than the simulator's own cost per state);
    # its heartbeat timer fires under rc.spin's spin_once (measured). NRV_EXECUTOR=single: the other.
    node, ex = None, rc.make_executor()
    try:
        try:
            node = TimerNode(args)
        except (SettingsError, rc.ParameterError) as e:
            print(f"error: timer parameter {e}", file=sys.stderr)
            return 2
        ex.add_node(node)
        rc.spin(ex, node)           # until SIGINT/SIGTERM (rc.STOP)
    finally:
        rc.teardown(node, ex)
    return 0


if __name__ == "__main__":
    sys.exit(rc.main_entry(main))
