"""ROS 2 simulator node (``ros2 run nrv_sim sim`` / ``python -m nrv_sim.ros.sim_node``).

Flies :class:`nrv_sim.batch.Flight` (n = 1) with the onboard timer running in ANOTHER process
(the timer node), and is the only ``/clock`` publisher. The timer is reached through
:class:`RemoteTimer`, which implements the duck-typed timer interface ``Flight`` uses
(``next_time_s``, ``watch_level_g``, ``on_crossing``, ``on_time``, ``sync_level``) over DDS:

* between exchanges ``Flight`` integrates freely; it never steps past ``next_time_s()`` (the
  timer's announced ``next_wakeup_s``, or the next lockstep frame) and locates crossings of
  the announced watch level exactly;
* an *exchange* = publish a VehicleState with ``exchange = true`` at exactly that sim time (the
  comparator output ``gswitch_closed`` flipped at a located crossing), spin until the
  TimerStatus acknowledges its ``seq`` and every TimerCommand it counts has arrived, and hand
  the commands (``t_fire_s <= t``) back to ``Flight`` as events, which applies them;
* regular states at ``state_rate_hz`` (sim time) carry ``exchange = false``: /clock first, then
  the VehicleState.

So the result does not depend on DDS latency or CPU load: the timer sees exactly the inputs
the offline TimerBank would see, at the same sim times. Faults: if the timer's heartbeat stops
(or an exchange is not acknowledged in time) the simulator logs it, records a ``fault`` event
and flies on without the timer (no separation or chute command any more) to touchdown, and
reports that outcome (``fault: true``). Protocol: docs/ros_interfaces.md; usage: docs/ros.md.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from nrv_ros import common as rc
from nrv_sim.errors import InputError

NODE_NAME = "sim"
TIMER_NODE = "timers"
WINDOW = 600           # flow control: states the simulator may run ahead of the timer
PHASE_WALL = ("startup", "full_vehicle", "nose", "drogue", "main", "summary")


def _sc(x) -> float:
    """A float from a scalar or a one-element array."""
    return float(np.asarray(x, dtype=float).ravel()[0])


class TimerFault(Exception):
    pass


class Interrupted(Exception):
    pass


# ----------------------------------------------------------------------------- arguments
def build_parser() -> argparse.ArgumentParser:
    from nrv_sim.options import add_flight_options
    ap = argparse.ArgumentParser(
        prog="sim", description="NRV simulator node: flies the nrv_sim physics with the timer node in the loop "
        "(event-driven co-simulation over DDS, see docs/ros_interfaces.md). Every option is also a ROS parameter "
        "(same name with underscores; --ros-args -p name:=value or --params-file FILE override the options). "
        "The timer settings (--threshold-g/--t-sep-s/--t-cd-s) belong to the timer/design nodes and are ignored here.")
    add_flight_options(ap)
    ap.add_argument("--rate-factor", type=float, default=0.0, help="pacing: 0 = as fast as possible (default), 1 = real time, k = k x real time")
    ap.add_argument("--state-rate-hz", type=float, default=100.0, help="vehicle state / clock rate in sim time (default 100 Hz)")
    ap.add_argument("--lockstep-dt-s", type=float, default=0.0, help="full lockstep: make every frame of this period an exchange (e.g. 0.001); 0 = event-driven (default)")
    ap.add_argument("--state-mode", choices=("interpolate", "exact"), default="interpolate",
                    help="regular states: 'interpolate' between the integrator's steps (default; the steps are those of "
                         "the offline run) or 'exact' (the integrator's steps end on every state instant; slower)")
    ap.add_argument("--stop", choices=("touchdown", "chute", "separation"), default="touchdown", help="end of the run (default touchdown)")
    ap.add_argument("--summary-out", default="", metavar="PATH", help="also write the flight summary JSON here")
    ap.add_argument("--no-wait-for-design", dest="wait_for_design", action="store_false",
                    help="start with the timer's current settings instead of waiting for the design node's push")
    ap.add_argument("--wait-for-subscribers", type=int, default=1, help="vehicle-state subscribers to wait for before the start (timer + recorder; default 1)")
    ap.add_argument("--start-timeout-s", type=float, default=120.0, help="give up when the timer/design are not ready after this wall time (default 120)")
    ap.add_argument("--exchange-timeout-s", type=float, default=5.0, help="fault when the (heartbeating) timer makes no progress for this wall time while the simulator waits for it (default 5; a dead timer is detected by its heartbeat within heartbeat_timeout_s)")
    ap.add_argument("--heartbeat-timeout-s", type=float, default=rc.HEARTBEAT_TIMEOUT_S, help=f"fault when the timer's heartbeat is silent this long (default {rc.HEARTBEAT_TIMEOUT_S})")
    ap.add_argument("--linger-s", type=float, default=0.5, help="keep serving the latched summary this long after the end (default 0.5 s)")
    return ap


# parameter name -> (argparse dest, type); None values are represented as "" / NaN
PARAMS = {
    "mission": str, "aero_full": str, "aero_nose": str, "chute": str, "ca_before": str, "ca_after": str,
    "ca_history": str, "gamma0_deg": float, "density_scale": float, "rate_factor": float,
    "state_rate_hz": float, "lockstep_dt_s": float, "stop": str, "summary_out": str, "wait_for_design": bool,
    "wait_for_subscribers": int, "start_timeout_s": float, "exchange_timeout_s": float,
    "heartbeat_timeout_s": float, "linger_s": float, "state_mode": str,
}


def _param_default(v, typ):
    if typ is str:
        return "" if v is None else str(v)
    if typ is float:
        return math.nan if v is None else float(v)
    return typ(v)


def apply_parameters(node, args):
    """Declare the ROS parameters (defaults = the command-line values) and read them back."""
    out = argparse.Namespace(**vars(args))
    for name, typ in PARAMS.items():
        val = node.declare_parameter(name, _param_default(getattr(args, name), typ)).value
        if typ is str:
            val = val or None
            if name in ("ca_before", "ca_after") and val is None:
                val = "nominal"
        elif typ is float:
            val = float(val)
            if name == "gamma0_deg" and math.isnan(val):
                val = None
        else:
            val = typ(val)
        setattr(out, name, val)
    if out.ca_before not in ("nominal", "min", "max") or out.ca_after not in ("nominal", "min", "max"):
        raise InputError(None, "ca_before/ca_after", (out.ca_before, out.ca_after), "must be nominal, min or max")
    if out.state_mode not in ("interpolate", "exact"):
        raise InputError(None, "state_mode", out.state_mode, "must be interpolate or exact")
    if out.stop not in ("touchdown", "chute", "separation"):
        raise InputError(None, "stop", out.stop, "must be touchdown, chute or separation")
    for name in ("rate_factor", "lockstep_dt_s"):
        if not (math.isfinite(getattr(out, name)) and getattr(out, name) >= 0):
            raise InputError(None, name, getattr(out, name), "must be >= 0")
    if not (math.isfinite(out.state_rate_hz) and out.state_rate_hz > 0):
        raise InputError(None, "state_rate_hz", out.state_rate_hz, "must be > 0")
    return out


# ----------------------------------------------------------------------------- the timer adapter
class RemoteTimer:
    """The timer interface of ``nrv_sim.batch.Flight`` over DDS (n = 1); see the module doc."""

    def __init__(self, sim, status, lockstep_dt_s: float = 0.0):
        self.sim = sim
        self.level = np.array([float(status.watch_level_g)])
        self.dir = np.array([int(status.watch_direction)], dtype=np.int8)
        self.next = np.array([float(status.next_wakeup_s)])
        self.closed = False            # comparator output (changes only at located crossings)
        self.state = int(status.state)
        self.applied_cmds: set[int] = set()
        self.faulted = False
        self.exchanges = 0
        self.wait_wall_s = 0.0
        self.max_wait_wall_s = 0.0
        self.dt = float(lockstep_dt_s)
        self.k_frame = 1
        self._nt = np.empty(1)

    # -- interface used by Flight
    def next_time_s(self):
        nxt = math.inf if self.faulted else float(self.next[0])
        if self.dt > 0:
            nxt = min(nxt, self.k_frame * self.dt)
        self._nt[0] = nxt
        return self._nt

    def watch_level_g(self):
        if self.faulted:
            return self.level, np.zeros(1, dtype=np.int8)
        return self.level, self.dir

    def sync_level(self, lanes, t_s, ax_true_g):
        t = float(np.ravel(t_s)[0])
        if self.dir[0] > 0 and float(np.ravel(ax_true_g)[0]) >= self.level[0]:
            self.closed = True
        return self._exchange(t)

    def on_crossing(self, lanes, t_s, direction):
        t = float(np.ravel(t_s)[0])
        d = float(np.ravel(direction)[0])
        if d > 0:
            self.closed = True
        elif d < 0:
            self.closed = False
        return self._exchange(t)

    def on_time(self, lanes, t_s, ax_true_g=None):
        t = float(np.ravel(t_s)[0])
        if self.dt > 0:
            while self.k_frame * self.dt <= t + 1e-12:
                self.k_frame += 1
        return self._exchange(t)

    # -- the exchange
    def _exchange(self, t: float):
        from nrv_timers.core import TimerEvent
        if self.faulted:
            return []
        sim = self.sim
        seq = sim.publish_state(t, exchange=True, comparator=self.closed)
        self.exchanges += 1
        w0 = time.monotonic()
        try:
            st = sim.wait_ack(seq)
        except TimerFault as e:
            self.fault(t, str(e))
            return []
        finally:
            w = time.monotonic() - w0
            self.wait_wall_s += w
            self.max_wait_wall_s = max(self.max_wait_wall_s, w)
        self.level[0] = st.watch_level_g
        self.dir[0] = st.watch_direction
        self.next[0] = st.next_wakeup_s
        events = []
        if self.state == 0 and st.state >= 1 and math.isfinite(st.t_arm_s):
            events.append(TimerEvent(0, float(st.t_arm_s), "armed", "timer node"))
        self.state = int(st.state)
        for cseq, c in sorted(sim.commands.items()):
            if cseq in self.applied_cmds or c.t_fire_s > t + 1e-12:
                continue
            self.applied_cmds.add(cseq)
            kind = "separation" if c.command == 1 else "chute"
            events.append(TimerEvent(0, float(c.t_fire_s), kind, f"timer command #{cseq}"))
        if self.next[0] <= t + 1e-12 and not (self.dt > 0):
            self.fault(t, f"timer announced next wakeup {self.next[0]!r} s, not after t={t!r} s")
        order = {"armed": 0, "separation": 1, "chute": 2}
        events.sort(key=lambda e: (e.t_s, order[e.kind]))
        return events

    def fault(self, t: float, reason: str):
        if self.faulted:
            return
        self.faulted = True
        self.sim.record_fault(t, reason)


# ----------------------------------------------------------------------------- the node
def make_node(args):
    import rclpy
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from nrv_msgs.msg import FlightEvent, FlightSummary, TimerCommand, TimerSettings, TimerStatus, VehicleState

    class SimNode(Node):
        def __init__(self):
            super().__init__(NODE_NAME)
            self.wall0 = time.monotonic()
            self.opts = apply_parameters(self, args)
            self.VehicleState, self.FlightEvent = VehicleState, FlightEvent
            self.pub_clock = self.create_publisher(Clock, rc.T_CLOCK, rc.qos_stream())
            self.pub_state = self.create_publisher(VehicleState, rc.T_STATE, rc.qos_stream())
            self.pub_event = self.create_publisher(FlightEvent, rc.T_EVENT, rc.qos_latched(100))
            self.pub_summary = self.create_publisher(FlightSummary, rc.T_SUMMARY, rc.qos_latched(1))
            self.status = None
            self.commands: dict[int, object] = {}
            self.settings = None
            self.create_subscription(TimerStatus, rc.T_STATUS, self._on_status, rc.qos_latched(1))
            self.create_subscription(TimerCommand, rc.T_COMMAND, self._on_command, rc.qos_latched(10))
            self.create_subscription(TimerSettings, rc.T_SETTINGS, self._on_settings, rc.qos_latched(1))
            self.hb = rc.Heartbeat(self, NODE_NAME)
            self.hb.watch(TIMER_NODE, self._on_timer_beat)
            self.progress_seq, self.progress_wall = 0, time.monotonic()
            from rclpy.executors import SingleThreadedExecutor
            self.ex = SingleThreadedExecutor()
            self.ex.add_node(self)
            self.seq = 0
            self.states = 0
            self.faults: list[dict] = []
            self.fl = None
            self.n_logged = 0
            self.pending_fault_events: list = []
            self.last_spin = time.monotonic()
            self.phase_wall = {k: 0.0 for k in PHASE_WALL}
            self.phase_cur, self.phase_t0 = "startup", self.wall0
            self.clock_msg = Clock()
            self.state_msg = VehicleState()
            self.timer = None
            self.flow_wait_s = 0.0
            self.last_check = 0.0
            self.publish_retries = 0

        # ---- callbacks
        def _progress(self, seq: int):
            if seq > self.progress_seq:
                self.progress_seq, self.progress_wall = seq, time.monotonic()

        def _on_timer_beat(self, other, m):
            for part in m.frame_id.split():
                if part.startswith("seq="):
                    try:
                        self._progress(int(part[4:]))
                    except ValueError:
                        pass

        def _on_status(self, m):
            self._progress(int(m.last_input_seq))
            if self.status is None or m.seq >= self.status.seq or m.last_input_seq >= self.status.last_input_seq:
                self.status = m

        def _on_command(self, m):
            self.commands.setdefault(int(m.seq), m)

        def _on_settings(self, m):
            self.settings = m

        # ---- spinning
        def spin_for(self, timeout_s: float):
            if not rclpy.ok():
                raise Interrupted()
            self.ex.spin_once(timeout_sec=max(0.0, timeout_s))
            self.last_spin = time.monotonic()
            if not rclpy.ok():
                raise Interrupted()

        def timer_alive(self) -> bool:
            return self.hb.age_s(TIMER_NODE) <= self.opts.heartbeat_timeout_s

        def wait_ack(self, seq: int):
            t0 = time.monotonic()
            while True:
                st = self.status
                if st is not None and st.last_input_seq >= seq and len(self.commands) >= st.n_commands:
                    return st
                now = time.monotonic()
                if not self.timer_alive():
                    raise TimerFault(f"timer node silent: no heartbeat for {self.hb.age_s(TIMER_NODE):.2f} s "
                                     f"(waiting for the ack of state #{seq})")
                if now - max(t0, self.progress_wall) > self.opts.exchange_timeout_s:
                    raise TimerFault(f"timer node stopped answering: state #{seq} not acknowledged and no progress "
                                     f"for {self.opts.exchange_timeout_s:g} s (timer at state #{self.progress_seq})")
                self.spin_for(0.02)

        def wait_ready(self):
            """Until the timer (and the design's settings, unless disabled) and the subscribers are there."""
            o = self.opts
            t0 = time.monotonic()
            last_log = t0
            while True:
                st, want = self.status, self.settings
                why = []
                if st is None:
                    why.append("timer status")
                elif not self.timer_alive():
                    why.append("timer heartbeat")
                if o.wait_for_design:
                    if want is None:
                        why.append("design settings on " + rc.T_SETTINGS)
                    elif st is not None and not (st.settings_version >= 1 and
                                                 (st.settings.threshold_g, st.settings.t_sep_s, st.settings.t_cd_s, st.settings.design_id)
                                                 == (want.threshold_g, want.t_sep_s, want.t_cd_s, want.design_id)):
                        why.append("timer to load the design's settings")
                if self.pub_state.get_subscription_count() < o.wait_for_subscribers:
                    why.append(f"{o.wait_for_subscribers} subscriber(s) of {rc.T_STATE}")
                if not why:
                    return st
                now = time.monotonic()
                if now - t0 > o.start_timeout_s:
                    raise TimerFault("not ready after %.0f s: waiting for %s" % (now - t0, ", ".join(why)))
                if now - last_log > 5.0:
                    self.get_logger().info("waiting for " + ", ".join(why))
                    last_log = now
                self.spin_for(0.05)

        # ---- publishing
        def publish_state(self, t: float, exchange: bool, comparator: bool, y=None, aux=None, phase=None) -> int:
            """/clock then /nrv/vehicle_state at sim time t. y (4,), aux {name: float}: the state to
            publish (default: Flight's current state)."""
            fl = self.fl
            if not rclpy.ok():
                raise Interrupted()
            if self.opts.rate_factor > 0:
                self.pace(t)
            self.seq += 1
            stamp = rc.stamp_of(t)
            self.clock_msg.clock = stamp
            self.publish_reliably(self.pub_clock, self.clock_msg)
            m = self.state_msg
            m.header.stamp = stamp
            m.t_s = float(t)
            m.seq = self.seq
            m.exchange = bool(exchange)
            m.gswitch_closed = bool(comparator)
            if y is None and fl is not None:
                y = fl.y[:, 0]
                aux = {k: _sc(v) for k, v in fl._aux_at(np.array([0])).items()}
                phase = int(fl.phase[0])
            if y is not None:
                m.altitude_m, m.velocity_mps, m.flight_path_angle_rad, m.downrange_m = (float(v) for v in y)
                m.mach = aux["mach"]
                m.reynolds_per_m = aux["reynolds_per_m"]
                m.q_pa = aux["q_pa"]
                m.ax_g = aux["ax_g"]
                m.ca = aux["ca"]
                m.ca_min = aux["ca_min"]
                m.ca_max = aux["ca_max"]
                m.ca_nom = aux["ca_nom"]
                m.phase = int(phase)
            if not exchange:
                self.flow_control()
            self.publish_reliably(self.pub_state, m)
            self.states += 1
            return self.seq

        def flow_control(self):
            """Never run more than WINDOW states ahead of the timer (its status reports progress):
            a reliable keep-all stream to a slower subscriber would otherwise fill the DDS history."""
            st = self.status
            if st is None or self.timer is None or self.timer.faulted:
                return
            if self.seq - st.last_input_seq <= WINDOW:
                return
            t0 = time.monotonic()
            while self.status.last_input_seq < self.seq - WINDOW // 2:
                self.spin_for(0.01)
                now = time.monotonic()
                t_now = float(self.fl.t[0]) if self.fl is not None else 0.0
                if not self.timer_alive():
                    self.timer.fault(t_now, f"timer node silent: no heartbeat for {self.hb.age_s(TIMER_NODE):.2f} s")
                    break
                if now - max(t0, self.progress_wall) > self.opts.exchange_timeout_s:
                    self.timer.fault(t_now, f"timer node stopped answering: no progress for {self.opts.exchange_timeout_s:g} s "
                                            f"(at state #{self.progress_seq} of #{self.seq})")
                    break
            self.flow_wait_s += time.monotonic() - t0

        def publish_reliably(self, pub, m):
            from rclpy._rclpy_pybind11 import RCLError
            t0 = time.monotonic()
            while True:
                try:
                    pub.publish(m)
                    return
                except RCLError:
                    if time.monotonic() - t0 > 5.0:
                        raise
                    self.publish_retries += 1
                    self.spin_for(0.01)

        def pace(self, t: float):
            target = self.flight_wall0 + t / self.opts.rate_factor
            while True:
                rem = target - time.monotonic()
                if rem <= 0:
                    return
                self.spin_for(min(rem, 0.05))

        def emit_state(self, t: float, y, aux: dict, phase: int):
            """A regular (exchange = false) state, plus the housekeeping done at the state rate."""
            self.publish_state(t, exchange=False, comparator=self.timer.closed, y=y, aux=aux, phase=phase)
            self.publish_new_events()
            self._phase_clock()
            now = time.monotonic()
            if now - self.last_spin > 0.05:
                self.spin_for(0.0)
            if now - self.last_check > 0.05:
                self.last_check = now
                if not self.timer.faulted and not self.timer_alive():
                    self.timer.fault(t, f"timer node silent: no heartbeat for {self.hb.age_s(TIMER_NODE):.2f} s")

        def on_output(self, lanes, t, aux):
            """A regular state from Flight's output instants (interpolated with the integrator's
            continuous extension, or, state_mode 'exact', steps truncated on the grid)."""
            y = np.array([_sc(aux[k]) for k in ("altitude_m", "velocity_mps", "flight_path_angle_rad", "downrange_m")])
            self.emit_state(_sc(t), y, {k: _sc(v) for k, v in aux.items()}, int(_sc(aux["phase"])))

        def _phase_clock(self):
            from nrv_sim.batch import PHASE_NAMES
            name = PHASE_NAMES[int(self.fl.phase[0])] if self.fl is not None else "startup"
            if name == "landed":
                name = "summary"
            if name != self.phase_cur:
                now = time.monotonic()
                self.phase_wall[self.phase_cur] = self.phase_wall.get(self.phase_cur, 0.0) + now - self.phase_t0
                self.phase_cur, self.phase_t0 = name, now

        def publish_new_events(self):
            fl = self.fl
            if fl is None:
                return
            while self.n_logged < len(fl.log):
                lane, t, name, detail, st = fl.log[self.n_logged]
                t = _sc(t)
                self.n_logged += 1
                e = FlightEvent()
                e.header.stamp = rc.stamp_of(t)
                e.name, e.t_s, e.detail = name, float(t), str(detail)
                e.altitude_m, e.velocity_mps, e.q_pa, e.mach = (_sc(st[k]) for k in ("altitude_m", "velocity_mps", "q_pa", "mach"))
                self.pub_event.publish(e)
                if name != "fault":
                    self.get_logger().info(f"t={t:.6f} s: {name} h={_sc(st['altitude_m']):.1f} m q={_sc(st['q_pa']):.1f} Pa")

        def record_fault(self, t: float, reason: str):
            wall = time.monotonic() - self.hb.last_seen.get(TIMER_NODE, self.wall0)
            self.faults.append({"t_s": t, "reason": reason, "wall_since_last_heartbeat_s": round(wall, 3)})
            self.get_logger().error(f"FAULT at t={t:.6f} s: {reason}; flying on without the timer (no separation/chute), "
                                    "as fast as possible, to touchdown")
            self.opts.rate_factor = 0.0
            if self.fl is not None:
                self._log_fault(t, reason)
            else:
                self.pending_fault_events.append((t, reason))

        def _log_fault(self, t, reason):
            fl = self.fl
            from nrv_sim.batch import STATE_FIELDS
            if "fault" not in fl.ev_t:
                fl.ev_t["fault"] = np.full(fl.n, np.nan)
                fl.ev_state["fault"] = {f: np.full(fl.n, np.nan) for f in STATE_FIELDS}
            fl._event(np.array([0]), "fault", np.array([float(fl.t[0])]), reason)

        # ---- the run
        def run(self) -> dict:
            from nrv_sim import units as u
            from nrv_sim.batch import Flight
            from nrv_sim.options import build_flight_inputs
            from nrv_sim.flight import flight_settings, summarize
            from nrv_sim.history import BoundSelect
            o = self.opts
            mission, kw = build_flight_inputs(o)
            self.mission = mission
            for k in ("threshold_g", "t_sep_s", "t_cd_s"):
                if kw.get(k) is not None:
                    self.get_logger().warning(f"--{k.replace('_', '-')} ignored: the timer settings come from the timer/design nodes")
            hist = kw.get("history") or BoundSelect(kw["ca_before"], kw["ca_after"])
            g0 = None if kw["gamma0_deg"] is None else u.deg_to_rad(kw["gamma0_deg"])
            st = self.wait_ready()
            if self.pub_state.get_subscription_count() and st.settings.design_hash and st.settings.design_hash != mission.data_hash():
                self.get_logger().warning("the timer's settings were designed with other data (design hash "
                                          f"{st.settings.design_hash[:12]} != data hash {mission.data_hash()[:12]})")
            self.get_logger().info(
                f"start: timer settings threshold {st.settings.threshold_g:g} g, t_sep {st.settings.t_sep_s:g} s, "
                f"t_cd {st.settings.t_cd_s:g} s (design {st.settings.design_id!r}), tick {st.clock_tick_s:g} s; "
                f"C_A {hist.describe()}; pacing {'as fast as possible' if o.rate_factor == 0 else f'{o.rate_factor:g} x real time'}; "
                f"{'lockstep %g s' % o.lockstep_dt_s if o.lockstep_dt_s > 0 else 'event-driven exchanges'}")
            self.timer = RemoteTimer(self, st, o.lockstep_dt_s)
            self._phase_clock()
            self.flight_wall0 = time.monotonic()
            exact = o.state_mode == "exact"
            fl = Flight(mission, 1, timer=self.timer, history=hist, gamma0_rad=g0,
                        density_scale=kw["density_scale"], stop=o.stop,
                        output_dt_s=1.0 / o.state_rate_hz, on_output=self.on_output,
                        output_interpolate=not exact, start_sync=False)
            self.fl = fl
            fl.sync_timer()          # the t = 0 exchange, published with the full initial state
            for t, reason in self.pending_fault_events:
                self._log_fault(t, reason)
            self.publish_new_events()
            fl.run()
            self.publish_new_events()
            self._phase_clock()
            # the summary
            s0 = st.settings if self.status is None else self.status.settings
            from nrv_timers.core import HardwareModel
            settings = flight_settings(fl, 0, s0, kw["density_scale"], 1.0, HardwareModel(clock_tick_s=st.clock_tick_s))
            now = time.monotonic()
            self.phase_wall[self.phase_cur] += now - self.phase_t0
            self.phase_cur, self.phase_t0 = "summary", now
            tm = self.timer
            ros = {"exchanges": tm.exchanges, "states_published": self.states,
                   "exchange_wait_wall_s": round(tm.wait_wall_s, 4), "exchange_wait_max_wall_s": round(tm.max_wait_wall_s, 4),
                   "wall_s": {k: round(v, 4) for k, v in self.phase_wall.items() if k != "summary"},
                   "flight_wall_s": round(now - self.flight_wall0, 4),
                   "flow_control_wait_wall_s": round(self.flow_wait_s, 4), "publish_retries": self.publish_retries,
                   "rate_factor": o.rate_factor, "state_rate_hz": o.state_rate_hz, "lockstep_dt_s": o.lockstep_dt_s,
                   "timer": {"clock_tick_s": st.clock_tick_s, "design_id": s0.design_id, "design_hash": s0.design_hash},
                   "ros_domain_id": int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)}
            summary = summarize(fl, mission, 0, settings, hist.describe(),
                                extra={"fault": bool(self.faults), "faults": self.faults, "ros": ros})
            return summary

        def wait_delivered(self, timeout_s: float = 60.0):
            """Before exiting: every reliable sample acknowledged by every subscriber (the
            recorder may lag behind the stream; samples still queued would die with us)."""
            from rclpy.duration import Duration
            t0 = time.monotonic()
            for pub in (self.pub_clock, self.pub_state, self.pub_event, self.pub_summary):
                left = max(0.1, timeout_s - (time.monotonic() - t0))
                if not pub.wait_for_all_acked(Duration(seconds=left)):
                    self.get_logger().warning(f"{pub.topic_name}: not every sample was acknowledged within {timeout_s:g} s")

        def publish_summary(self, summary: dict):
            m = FlightSummary()
            m.header.stamp = rc.stamp_of(float(self.fl.t[0]) if self.fl is not None else 0.0)
            m.json = json.dumps(summary)
            m.touchdown = summary.get("touchdown") is not None
            m.fault = bool(summary.get("fault"))
            self.pub_summary.publish(m)

    return SimNode()


def write_json_atomic(path, obj):
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=2))
    tmp.replace(p)


def main(argv=None) -> int:
    args = rc.init_node_process(argv, build_parser(), "nrv_sim.ros.sim_node")
    import rclpy
    node = None
    code = 0
    try:
        node = make_node(args)
        summary = node.run()
        node.publish_summary(summary)
        ros = summary["ros"]
        if node.opts.summary_out:
            write_json_atomic(node.opts.summary_out, summary)
        td = summary.get("touchdown")
        dep = summary.get("deployment")
        node.get_logger().info(
            f"end: {'touchdown at t=%.3f s, %.1f ft/s' % (td['t_s'], td['speed_fps']) if td else 'no touchdown'}; "
            f"q at deployment {'%.1f psf' % dep['q_psf'] if dep else 'n/a (no chute)'}; criteria "
            f"{'PASS' if summary['criteria']['all_pass'] else 'FAIL'}; fault {summary['fault']}; "
            f"{ros['exchanges']} exchanges, {ros['states_published']} states, flight {ros['flight_wall_s']:.2f} s wall")
        node.wait_delivered()
        t_end = time.monotonic() + node.opts.linger_s
        while time.monotonic() < t_end and rclpy.ok():
            node.spin_for(0.05)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        code = 2
    except TimerFault as e:
        print(f"error: {e}", file=sys.stderr)
        code = 1
    except (Interrupted, KeyboardInterrupt):
        print("sim: interrupted", file=sys.stderr)
        code = 0
    except Exception as e:  # noqa: BLE001
        from rclpy.executors import ExternalShutdownException
        if isinstance(e, ExternalShutdownException) or not rclpy.ok():
            print("sim: interrupted", file=sys.stderr)
        else:
            raise
    finally:
        rc.teardown(node, node.ex if node is not None else None)
    return code


if __name__ == "__main__":
    sys.exit(rc.main_entry(main))
