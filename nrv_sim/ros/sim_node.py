"""ROS 2 simulator node (``ros2 run nrv_sim sim`` / ``python -m nrv_sim.ros.sim_node``).

Flies :class:`nrv_sim.batch.Flight` (n = 1) with the onboard timer logic running in ANOTHER
process (the timer node), and is the only ``/clock`` publisher. The g-switch and its
accelerometer are simulation hardware and run here (:class:`nrv_sim.gswitch.GSwitch`, the
switch fields of the flight's hardware options). Both are reached through :class:`RemoteTimer`,
which implements the duck-typed timer interface ``Flight`` uses (``next_time_s``,
``watch_level_g``, ``on_crossing``, ``on_time``, ``sync_level``): the switch locally, the timer
over DDS:

* between exchanges ``Flight`` integrates freely; it never steps past ``next_time_s()`` (the
  timer's announced ``next_wakeup_s``, the switch's dwell end or next sample, or the next
  lockstep frame) and locates crossings of the switch's watch level exactly;
* an *exchange* (only where the timer's outputs can change: the switch's closure, the timer's
  wakeup, a lockstep frame, the start) = publish a VehicleState with ``exchange = true`` at
  exactly that sim time (``gswitch_closed`` = the switch's latched output), pause the flight until
  the TimerStatus acknowledges its ``seq`` and every TimerCommand it counts has arrived, and hand
  the commands (``t_fire_s <= t``) back to ``Flight`` as events, which applies them;
* regular states at ``state_rate_hz`` (sim time) carry ``exchange = false``: /clock first, then
  the VehicleState.

The node's executor drives it all (:class:`FlightStepper`, :meth:`SimNode._drive`): the flight
runs as a coroutine of the executor and touches no DDS; every publish and every reply goes
through the executor's thread and rclpy's public API (docs/ros.md, "The closed loop").

So the result does not depend on DDS latency or CPU load: the timer sees exactly the inputs
the offline TimerBank would see, at the same sim times. Faults: if the timer's heartbeat stops
(or an exchange is not acknowledged in time) the simulator logs it, records a ``fault`` event
and flies on without the timer (no separation or chute command any more) to touchdown, and
reports that outcome (``fault: true``). Run identity: the run id (``run_id`` / ``--run-id``, else
``NRV_RUN_ID`` from ``nrv fly``, else one made up here) is in the header.frame_id (``run_id=<id>``)
of every state, event and summary; a timer status or command, the design's settings on
``/nrv/timer_settings`` (their ``run_id`` field), or a heartbeat, of another run is refused with one warning line naming that run (:class:`nrv_ros.common.RunGuard`).
Protocol: docs/ros_interfaces.md; usage: docs/ros.md.
"""
from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import math
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np

from rclpy.node import Node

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


class StartRefused(Exception):
    """Another run's nodes are on this ROS domain (exit 3)."""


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
    ap.add_argument("--wait-for-subscribers", type=int, default=1, help="vehicle-state subscribers to wait for before the start (default 1: the timer)")
    ap.add_argument("--wait-for-recorder", action="store_true",
                    help="readiness handshake: start only when the recorder (ros2 run nrv_sim recorder) announces it is ready "
                         "and is subscribed, and report its death as a fault (nrv fly and the launch file set this when recording)")
    ap.add_argument("--started-out", default="", metavar="PATH", help="write a small JSON here when the flight starts (nrv fly: "
                    "a node that dies before this is a start-up failure)")
    ap.add_argument("--start-timeout-s", type=float, default=120.0, help="give up when the timer/design are not ready after this wall time (default 120)")
    ap.add_argument("--exchange-timeout-s", type=float, default=5.0, help="fault when the (heartbeating) timer makes no progress for this wall time while the simulator waits for it (default 5; a dead timer is detected by its heartbeat within heartbeat_timeout_s)")
    ap.add_argument("--heartbeat-timeout-s", type=float, default=rc.HEARTBEAT_TIMEOUT_S, help=f"fault when the timer's heartbeat is silent this long (default {rc.HEARTBEAT_TIMEOUT_S})")
    ap.add_argument("--linger-s", type=float, default=0.5, help="keep serving the latched summary this long after the end (default 0.5 s)")
    ap.add_argument("--run-id", default=None, help="this run's identity, carried by every message (default $NRV_RUN_ID, "
                    "set by nrv fly; else sim-<pid>-<unix time>): another run's timer messages are refused")
    return ap


# parameter name -> (argparse dest, type); None values are represented as "" / NaN
PARAMS = {
    "mission": str, "aero_full": str, "aero_nose": str, "chute": str, "ca_before": str, "ca_after": str,
    "ca_history": str, "gamma0_deg": float, "density_scale": float, "rate_factor": float,
    "state_rate_hz": float, "lockstep_dt_s": float, "stop": str, "summary_out": str, "wait_for_design": bool,
    "wait_for_subscribers": int, "start_timeout_s": float, "exchange_timeout_s": float,
    "heartbeat_timeout_s": float, "linger_s": float, "state_mode": str, "wait_for_recorder": bool,
    "started_out": str, "run_id": str,
}


def _param_default(v, typ):
    if typ is str:
        return "" if v is None else str(v)
    if typ is float:
        return math.nan if v is None else float(v)
    return typ(v)


def apply_parameters(node, args):
    """Declare every ROS parameter up front (defaults = the command-line values; integers are
    accepted for floats, see ros_common.declare_parameters) and read them back, validated."""
    out = argparse.Namespace(**vars(args))
    vals = rc.declare_parameters(node, {name: (typ, _param_default(getattr(args, name), typ)) for name, typ in PARAMS.items()})
    for name, typ in PARAMS.items():
        val = vals[name]
        if typ is str:
            val = val or None
            if name in ("ca_before", "ca_after") and val is None:
                val = "nominal"
        elif typ is float and name == "gamma0_deg" and math.isnan(val):
            val = None
        setattr(out, name, val)
    if out.ca_before not in ("nominal", "min", "max") or out.ca_after not in ("nominal", "min", "max"):
        raise InputError(None, "ca_before/ca_after", (out.ca_before, out.ca_after), "must be nominal, min or max")
    if out.state_mode not in ("interpolate", "exact"):
        raise InputError(None, "state_mode", out.state_mode, "must be interpolate or exact")
    if out.stop not in ("touchdown", "chute", "separation"):
        raise InputError(None, "stop", out.stop, "must be touchdown, chute or separation")
    from nrv_sim.fly_checks import check_heartbeat_timeout, check_pacing
    check_pacing(out, prefix="")     # the ranges of nrv fly's options (nrv_sim/fly_checks.py)
    check_heartbeat_timeout(out.heartbeat_timeout_s, "heartbeat_timeout_s")
    return out


# ----------------------------------------------------------------------------- the timer adapter
class RemoteTimer:
    """The onboard chain behind ``nrv_sim.batch.Flight``'s timer interface (n = 1), wired across
    processes: the g-switch and its accelerometer (hardware: :class:`nrv_sim.gswitch.GSwitch`,
    the switch of the flight's hardware model) run here, on the simulation side; the timer
    logic runs in the timer node and is reached over DDS by exchanges. The switch's samples, dwell
    starts and resets stay here; an exchange is made only where the timer's outputs can change:
    the switch's closure, the timer's announced wakeup (its deadlines), a lockstep frame, the start."""

    def __init__(self, sim, status, lockstep_dt_s: float = 0.0, hardware=None):
        from nrv_sim.gswitch import GSwitch
        from nrv_sim.hardware import SwitchModel
        self.sim = sim
        # the switch closes at the flight software's threshold setting (+ its own offset)
        self.switch = GSwitch(1, float(status.settings.threshold_g), hardware.switch if hardware is not None else SwitchModel())
        self.timer_next = float(status.next_wakeup_s)
        self.state = int(status.state)
        self.applied_cmds: set[int] = set()
        self.faulted = False
        self.exchanges = 0
        self.wait_wall_s = 0.0
        self.max_wait_wall_s = 0.0
        self.dt = float(lockstep_dt_s)
        self.k_frame = 1
        self._nt = np.empty(1)
        self._lane = np.zeros(1, dtype=np.intp)
        self._quiet = np.zeros(1, dtype=np.int8)

    @property
    def closed(self) -> bool:
        """The switch's output (latched closed), what the vehicle states carry as gswitch_closed."""
        return bool(self.switch.closed[0])

    # -- interface used by Flight
    def next_time_s(self):
        nxt = float(self.switch.next_time_s()[0])
        if not self.faulted:
            nxt = min(nxt, self.timer_next)
        if self.dt > 0:
            nxt = min(nxt, self.k_frame * self.dt)
        self._nt[0] = nxt
        return self._nt

    def watch_level_g(self):
        level, direc = self.switch.watch_level_g()
        return (level, self._quiet) if self.faulted else (level, direc)

    def sync_level(self, lanes, t_s, ax_true_g):
        """The start: the switch told the acceleration at t, then the first exchange."""
        t = np.array([float(np.ravel(t_s)[0])])
        dirn = self.switch.sync_direction(self._lane, np.array([float(np.ravel(ax_true_g)[0])]))
        ev: list = []
        self.switch.crossing(self._lane, t, dirn, ev)
        self.switch.refresh(self._lane)
        return self._exchange(float(t[0]), ev)

    def on_crossing(self, lanes, t_s, direction):
        t = np.array([float(np.ravel(t_s)[0])])
        dirn = np.sign(np.array([float(np.ravel(direction)[0])]))
        ev: list = []
        c1 = self.switch.due(self._lane, t, None, ev, False)
        c2 = self.switch.crossing(self._lane, t, dirn, ev)
        self.switch.refresh(self._lane)
        return self._after_switch(float(t[0]), ev, c1[0].size + c2[0].size > 0, frame=False)

    def on_time(self, lanes, t_s, ax_true_g=None):
        t = float(np.ravel(t_s)[0])
        frame = False
        if self.dt > 0:
            while self.k_frame * self.dt <= t + 1e-12:
                self.k_frame += 1
                frame = True
        ax = None if ax_true_g is None else np.array([float(np.ravel(ax_true_g)[0])])
        ev: list = []
        c = self.switch.due(self._lane, np.array([t]), ax, ev, True)
        self.switch.refresh(self._lane)
        return self._after_switch(t, ev, c[0].size > 0, frame)

    def _after_switch(self, t: float, ev: list, closed_now: bool, frame: bool):
        """Exchange when the timer's outputs can change (the switch closed, its wakeup, a lockstep
        frame); otherwise only the switch's own events (samples, dwell starts/resets) happened."""
        if closed_now or frame or self.timer_next <= t + 1e-12:
            return self._exchange(t, ev)
        from nrv_timers.core import sorted_events
        return sorted_events(ev)

    # -- the exchange
    def _exchange(self, t: float, switch_events: list):
        """Publish the exchange state at t, wait for the timer's answer; the events of the call
        (the switch's event tuples and the timer's arming and commands) in time order."""
        from nrv_timers.core import sorted_events
        if self.faulted:
            return sorted_events(switch_events)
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
        self.timer_next = float(st.next_wakeup_s)
        th = float(st.settings.threshold_g)
        sw = self.switch
        if th != float(sw.threshold_g[0]) and not sw.closed[0] and not sw.dwelling()[0]:
            sw.set_threshold(0, th)          # the flight software loaded a new threshold (SAFE only)
            sw.refresh(self._lane)
        events = list(switch_events)      # (t, lane, kind, detail), as nrv_timers.core.sorted_events takes them
        if self.state == 0 and st.state >= 1 and math.isfinite(st.t_arm_s):
            events.append((float(st.t_arm_s), 0, "armed", "timer node"))
        self.state = int(st.state)
        for cseq, c in sorted(sim.commands.items()):
            if cseq in self.applied_cmds or c.t_fire_s > t + 1e-12:
                continue
            self.applied_cmds.add(cseq)
            kind = "separation" if c.command == 1 else "chute"
            events.append((float(c.t_fire_s), 0, kind, f"timer command #{cseq}"))
        if self.timer_next <= t + 1e-12 and not (self.dt > 0):
            self.fault(t, f"timer announced next wakeup {self.timer_next!r} s, not after t={t!r} s")
        return sorted_events(events)

    def fault(self, t: float, reason: str):
        if self.faulted:
            return
        self.faulted = True
        done = self.state >= 3      # TimerStatus.STATE_CHUTE: both commands fired and applied
        self.sim.record_fault(t, reason, node=TIMER_NODE,
                              effect=("none: the timer's work was done (separation and chute commanded)" if done else
                                      "flying on without the timer: no further separation/chute command"),
                              affects_flight=not done)


# ----------------------------------------------------------------------------- the flight as a coroutine
class FlightStepper:
    """``Flight.run`` as a generator of exchange points, driven by the node's executor.

    :meth:`resume` (executor thread) runs the flight in a thread of its own until the flight calls
    :meth:`pause` (an exchange, a batch of states, its end), and waits for that meanwhile: the two
    threads never run at the same time, so the flight reads the node's state (the timer's status and
    commands) and the executor reads the flight's (its log, its state at an exchange) without locks,
    and every DDS call is made by the executor thread. The flight hands over what it computed (the
    states to publish, the exchange to make); the reply (the timer's status, or a TimerFault) comes
    back as :meth:`pause`'s value. A plain generator would need ``Flight.run`` to yield from inside
    its loop; this keeps ``nrv_sim.batch`` as it is. The first stretch (:meth:`start`: the flight's
    set-up, which may compile the kernel) runs beside the executor, which keeps spinning until the
    first pause calls ``on_pause`` (a guard condition's trigger)."""

    def __init__(self, body, on_pause):
        self._body, self._on_pause = body, on_pause
        self._cv = threading.Condition()
        self._flight_turn = False
        self._detached = False
        self._value = None
        self.value = None           # what the flight handed over at its last pause
        self.paused = False         # parked in pause(): resume() may be called
        self.done = False           # the body returned (result) or raised (error)
        self.result = None
        self.error: BaseException | None = None
        self.cancelled = False
        self._thread = threading.Thread(target=self._main, name="sim-flight", daemon=True)

    def start(self):
        """Run the body's first stretch beside the executor (``on_pause`` says when it paused)."""
        self._detached = self._flight_turn = True
        self._thread.start()

    def resume(self, value=None):
        """Executor thread: hand ``value`` to the paused flight (an exception instance is raised
        there) and wait until it pauses again; returns what it paused with (None at its end)."""
        with self._cv:
            if not self.paused:
                raise RuntimeError("the flight is not paused")
            self.paused = False
            self._value = value
            self._flight_turn = True
            self._cv.notify_all()
            while self._flight_turn:
                self._cv.wait()
            return self._value

    def pause(self, what):
        """Flight thread: hand ``what`` to the executor, wait to be resumed, return the value."""
        with self._cv:
            if self.cancelled:
                raise Interrupted()
            self._value = self.value = what
            self.paused, self._flight_turn = True, False
            self._cv.notify_all()
            if self._detached:
                self._detached = False
                self._on_pause()
            while not self._flight_turn and not self.cancelled:
                self._cv.wait()
            if self.cancelled:
                raise Interrupted()
            value = self._value
        if isinstance(value, BaseException):
            raise value
        return value

    def _main(self):
        try:
            self.result = self._body()
        except BaseException as e:  # noqa: BLE001 - handed to the executor, which reports it
            self.error = e
        with self._cv:
            self.done, self.paused = True, False
            self._value = None
            self._flight_turn = False
            self._cv.notify_all()
            if self._detached:
                self._detached = False
                self._on_pause()

    def cancel(self, timeout_s: float = 5.0):
        """The node stops: a paused flight raises Interrupted and ends (a running set-up at its
        first pause)."""
        with self._cv:
            self.cancelled = True
            self._cv.notify_all()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)


# ----------------------------------------------------------------------------- the node
class SimNode(Node):
    """The simulator node: declares its parameters, publishers and subscriptions up front. Its
    executor owns the closed loop (:meth:`start`, then ``main`` spins): a guard condition and a
    10 ms steady timer call :meth:`_drive`, which waits for the peers, then advances the flight
    (:class:`FlightStepper`) from one pause to the next, publishes what it handed over (states,
    exchanges, events) and takes the timer's replies through the subscription callbacks. Every DDS
    call is made on the executor's thread, through rclpy's public API. :attr:`done` completes with
    the exit status.

    Fault model (docs/ros.md, "Faults"): a peer whose heartbeat is silent for
    ``heartbeat_timeout_s`` is a fault event (in the summary's ``faults`` and events, and on
    /nrv/flight_event); publish failures are retried and never end the flight.
    """

    PEERS = (TIMER_NODE, "design", "recorder")
    BATCH = 100        # states the flight hands over at a time (a pause every ~2-5 ms of its compute)
    SLICE_S = 0.02     # the longest stretch of the executor's work between two turns of the other callbacks
    POLL_S = 0.01      # the steady timer that retries what waits (peers, acks, flow control, pacing, retries)

    def __init__(self, args=None, **node_kw):
        from rclpy.task import Future
        from rosgraph_msgs.msg import Clock
        from nrv_msgs.msg import FlightEvent, FlightSummary, TimerCommand, TimerSettings, TimerStatus, VehicleState
        super().__init__(NODE_NAME, **node_kw)
        self.wall0 = time.monotonic()
        self.opts = apply_parameters(self, args if args is not None else build_parser().parse_args([]))
        self.VehicleState, self.FlightEvent, self.FlightSummary = VehicleState, FlightEvent, FlightSummary
        self.guard = rc.RunGuard(self, own_run_id(self.opts.run_id))
        self.pub_clock = self.create_publisher(Clock, rc.T_CLOCK, rc.qos(rc.T_CLOCK))
        self.pub_state = self.create_publisher(VehicleState, rc.T_STATE, rc.qos(rc.T_STATE))
        self.pub_event = self.create_publisher(FlightEvent, rc.T_EVENT, rc.qos(rc.T_EVENT))
        self.pub_summary = self.create_publisher(FlightSummary, rc.T_SUMMARY, rc.qos(rc.T_SUMMARY))
        self.status = None
        self.commands: dict[int, object] = {}
        self.settings = None
        self.sub_status = self.create_subscription(TimerStatus, rc.T_STATUS, self._on_status, rc.qos(rc.T_STATUS))
        self.sub_command = self.create_subscription(TimerCommand, rc.T_COMMAND, self._on_command, rc.qos(rc.T_COMMAND))
        self.create_subscription(TimerSettings, rc.T_SETTINGS, self._on_settings, rc.qos(rc.T_SETTINGS))
        self.hb = rc.Heartbeat(self, NODE_NAME, guard=self.guard)
        self.hb.after_beat = self._stall_watchdog
        for peer in self.PEERS:
            self.hb.watch(peer, self._on_beat)
        self.progress_seq, self.progress_wall = 0, time.monotonic()
        self.seq = 0
        self.states = 0
        self.last_state_t = None    # sim time of the last VehicleState published
        self.faults: list[dict] = []
        self.lost_peers: set[str] = set()
        self.fl = None
        self.n_logged = 0
        self.pending_fault_events: list = []
        self.phase_wall = {k: 0.0 for k in PHASE_WALL}
        self.phase_cur, self.phase_t0 = "startup", self.wall0
        self.clock_msg = Clock()
        self.state_msg = VehicleState()
        self.state_msg.header.frame_id = self.guard.tag()
        self.timer = None
        self.flow_wait_s = 0.0
        self.last_check = 0.0
        self.last_graph_check = 0.0
        self._last_peer_check = 0.0     # wall (monotonic) of the last check_peers, and the gap before it
        self._check_gap_s = 0.0
        self.publish_retries = 0
        self.publish_max_s = 0.0
        self._stall_dump_armed = False
        self.publish_dropped = 0
        self.started_wall = None
        self.summary = None
        self.stop_event = threading.Event()
        self.done = Future()
        self.exit_code = None
        # the closed loop, owned by the executor (_drive)
        self.mode = "idle"            # ready (waiting for the peers), flying, summary, delivering, linger, done
        self.stepper: FlightStepper | None = None
        self.outbox: collections.deque = collections.deque()   # states handed over by the flight, in order
        self.awaiting = None          # (seq, t) of the exchange state whose ack is awaited
        self._ack_t0 = 0.0
        self._stage = 0               # of the outbox's first state: 1 = its /clock sample is published
        self._flow_since = None       # wall time since the flow control holds the stream
        self._fail_since: dict = {}   # publisher -> wall time of its first failed publish in a row
        self._ready_t0 = self._ready_log = 0.0
        self._deliver_t0 = self._linger_until = 0.0
        self._tail_queued = False
        self._warm = None
        self._go = self.create_guard_condition(self._drive)
        from rclpy.clock import Clock as WallClock, ClockType
        self.create_timer(self.POLL_S, self._drive, clock=WallClock(clock_type=ClockType.STEADY_TIME))

    # ---- callbacks (executor thread)
    STALL_DUMP_S = 1.5      # own beat (every 0.5 s) this late: every thread's stack goes to stderr (the log)


    # ---- callbacks (executor thread)
    STALL_DUMP_S = 1.5      # own beat (every 0.5 s) this late: every thread's stack goes to stderr (the log)

    def _stall_watchdog(self):
        """Re-armed at each own beat: when the executor does not beat again within STALL_DUMP_S
        (it is held up, so peers' beats are not taken and silences not judged), faulthandler's
        watchdog thread (no GIL needed) writes every thread's Python stack to stderr, so a late
        fault detection can be traced to what held the process up."""
        if not rc.arm_stack_dump(self.STALL_DUMP_S):     # stopping (the shutdown deadline), or no stderr fd
            self.hb.after_beat = None
            return
        if not self._stall_dump_armed:
            self._stall_dump_armed = True
            print(f"sim: stall watchdog: stacks dumped when the executor is held up > {self.STALL_DUMP_S:g} s",
                  file=sys.stderr, flush=True)

    def stop_stall_watchdog(self):
        """The executor stops beating on purpose (the flight is over, or the node is destroyed):
        no stack dump for that. faulthandler's watchdog is one per process."""
        self.hb.after_beat = None
        if self._stall_dump_armed:
            rc.cancel_stack_dump()

    def destroy_node(self):
        self.stop_stall_watchdog()
        return super().destroy_node()

    def _notify(self):
        """News for the loop (a status, a command, a heartbeat): run :meth:`_drive` soon, or now
        when the loop waits for an exchange's ack (one executor turn less per exchange)."""
        if self.mode == "flying" and self.awaiting is not None and not self.outbox:
            self._drive()
        else:
            self._go.trigger()

    def _progress(self, seq: int):
        if seq > self.progress_seq:
            self.progress_seq, self.progress_wall = seq, time.monotonic()

    def _on_beat(self, other, m):
        if other == TIMER_NODE:
            for part in m.frame_id.split():
                if part.startswith("seq="):
                    try:
                        self._progress(int(part[4:]))
                    except ValueError:
                        pass
        self._notify()

    def _on_status(self, m):
        if self.guard.foreign(m.header.frame_id, f"timer status (seq {m.seq})"):
            return
        self._progress(int(m.last_input_seq))
        if self.status is None or m.seq >= self.status.seq or m.last_input_seq >= self.status.last_input_seq:
            self.status = m
        self._notify()

    def _on_command(self, m):
        if self.guard.foreign(m.header.frame_id, f"timer command #{m.seq} (t_fire {m.t_fire_s:g} s)"):
            return
        self.commands.setdefault(int(m.seq), m)
        self._notify()

    def _on_settings(self, m):
        # the design's settings of another run (TimerSettings.run_id) are not waited for
        if self.guard.foreign_run(m.run_id, f"timer settings (design {m.design_id!r}) on {rc.T_SETTINGS}"):
            return
        self.settings = m
        self._notify()

    # ---- the loop (executor thread)
    def start(self):
        """Start the closed loop: from here the executor's :meth:`_drive` waits for the peers,
        flies, publishes the summary and lingers; :attr:`done` gets the exit status. Meanwhile a
        thread loads the flight kernel (:func:`warm_kernel`)."""
        self._ready_t0 = self._ready_log = time.monotonic()
        self.mode = "ready"
        self._warm = threading.Thread(target=warm_kernel, name="sim-warm", daemon=True)
        self._warm.start()
        self._notify()

    def _drive(self):
        """One turn of the closed loop (the guard condition's and the poll timer's callback)."""
        if self.mode in ("idle", "done"):
            return
        import rclpy
        try:
            if self.stopping():
                raise Interrupted()
            if self.mode == "ready":
                st = self.check_ready()
                if st is not None:
                    self._begin_flight(st)
            elif self.mode == "flying":
                self._drive_flight()
            elif self.mode == "summary":
                self._drive_summary()
            elif self.mode == "delivering":
                self._drive_delivery()
            elif self.mode == "linger" and time.monotonic() >= self._linger_until:
                self._end(0)
        except (InputError, rc.ParameterError) as e:
            print(f"error: {e}", file=sys.stderr)
            self._end(2)
        except StartRefused as e:
            print(f"error: refused: {e}", file=sys.stderr)
            self._end(3)
        except TimerFault as e:
            print(f"error: {e}", file=sys.stderr)
            self._end(1)
        except Interrupted:
            print("sim: interrupted", file=sys.stderr)
            self._end(0)
        except Exception:  # noqa: BLE001
            if not rclpy.ok(context=self.context) or self.stop_event.is_set():
                print("sim: interrupted", file=sys.stderr)
                self._end(0)
            else:
                import traceback
                traceback.print_exc()
                self._end(1)

    def _end(self, code: int):
        self.mode = "done"
        self.exit_code = code
        if self.stepper is not None and not self.stepper.done:
            self.stepper.cancel(timeout_s=0.0)
        if not self.done.done():
            self.done.set_result(code)

    def stopping(self) -> bool:
        import rclpy
        return self.stop_event.is_set() or not rclpy.ok(context=self.context)

    # ---- peers
    def check_peers(self, t: float, timer: bool = True):
        """Faults for peers gone silent (design, recorder; the timer through the adapter, unless
        ``timer`` is False: a wait for the timer judges it itself) and for another run's
        simulator or timer appearing on this domain."""
        now = time.monotonic()
        self._check_gap_s = now - self._last_peer_check if self._last_peer_check else 0.0
        self._last_peer_check = now
        if timer and not self.timer.faulted and self.hb.silent(TIMER_NODE, self.opts.heartbeat_timeout_s):
            self.timer.fault(t, f"timer node silent: no heartbeat for {self.hb.age_s(TIMER_NODE):.2f} s")
        for peer in ("design", "recorder"):
            if peer in self.lost_peers or not self.hb.silent(peer, self.opts.heartbeat_timeout_s):
                continue
            self.lost_peers.add(peer)
            if peer == "design":
                self.record_fault(t, f"design node silent: no heartbeat for {self.hb.age_s(peer):.2f} s", node=peer,
                                  effect="none: its settings were loaded into the timer before the start",
                                  affects_flight=False)
            else:
                self.record_fault(t, f"recorder silent: no heartbeat for {self.hb.age_s(peer):.2f} s", node=peer,
                                  effect="the bag is incomplete from here on (recover it: nrv salvage BAG)",
                                  affects_flight=False)
        now = time.monotonic()
        if now - self.last_graph_check < 0.5 or "other_run" in self.lost_peers:
            return
        self.last_graph_check = now
        others = self.other_runs()
        if others:
            self.lost_peers.add("other_run")
            self.record_fault(t, f"another run on ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')}: {others}",
                              node="domain", effect="its messages may mix with this run's", affects_flight=True)

    def other_runs(self) -> str:
        """'' or why another run's nodes are visible (a second simulator or timer)."""
        why = []
        try:
            n_sim = self.count_publishers(rc.T_STATE)
            n_timer = self.count_publishers(rc.T_STATUS)
        except Exception:  # noqa: BLE001 - graph not available while shutting down
            return ""
        if n_sim > 1:
            why.append(f"{n_sim} publishers of {rc.T_STATE} (another simulator)")
        if n_timer > 1:
            why.append(f"{n_timer} publishers of {rc.T_STATUS} (another timer)")
        return "; ".join(why)


    def check_ready(self):
        """The timer's status once the timer (and the design's settings, unless disabled), the
        recorder (when asked for: the readiness handshake) and the subscribers are there; None
        while waiting (called again by the poll timer and at every news)."""
        o = self.opts
        st, want = self.status, self.settings
        why = []
        if st is None:
            why.append("timer status")
        elif self.hb.age_s(TIMER_NODE) > o.heartbeat_timeout_s:
            why.append("timer heartbeat")
        if self.hb.silent(TIMER_NODE, o.heartbeat_timeout_s) or TIMER_NODE in self.hb.left:
            raise TimerFault(f"the timer node died before the start (no heartbeat for {self.hb.age_s(TIMER_NODE):.2f} s)")
        if o.wait_for_design:
            if want is None:
                why.append("design settings on " + rc.T_SETTINGS)
                if self.hb.silent("design", o.heartbeat_timeout_s):
                    raise TimerFault(f"the design node died before pushing its settings (no heartbeat for "
                                     f"{self.hb.age_s('design'):.2f} s)")
            elif st is not None and not (st.settings_version >= 1 and
                                         (st.settings.threshold_g, st.settings.t_sep_s, st.settings.t_cd_s, st.settings.design_id)
                                         == (want.threshold_g, want.t_sep_s, want.t_cd_s, want.design_id)):
                why.append("timer to load the design's settings")
        if o.wait_for_recorder:
            if "ready" not in self.hb.last_info.get("recorder", "").split():
                why.append("the recorder's ready heartbeat")
                if self.hb.silent("recorder", o.heartbeat_timeout_s) or "recorder" in self.hb.left:
                    raise TimerFault("the recorder died before the start")
            elif self.pub_clock.get_subscription_count() < 1:
                why.append(f"the recorder's subscription of {rc.T_CLOCK}")
        n_subs = max(o.wait_for_subscribers, 2 if o.wait_for_recorder else 1)
        if self.pub_state.get_subscription_count() < n_subs:
            why.append(f"{n_subs} subscriber(s) of {rc.T_STATE}")
        now = time.monotonic()
        if now - self.last_graph_check >= 0.05 or not why:     # the graph at most every 50 ms
            self.last_graph_check = now
            others = self.other_runs()
            if others:
                raise StartRefused(f"another run is active on ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')}: "
                                   f"{others}; use another ROS_DOMAIN_ID")
        if not why:
            return st
        if now - self._ready_t0 > o.start_timeout_s:
            raise TimerFault("not ready after %.0f s: waiting for %s" % (now - self._ready_t0, ", ".join(why)))
        if now - self._ready_log > 5.0:
            self.get_logger().info("waiting for " + ", ".join(why))
            self._ready_log = now
        return None

    # ---- the flight
    def _begin_flight(self, st):
        """Everything is ready: check the flight's options, build the timer adapter, and start the
        flight (its set-up beside the executor, then paused at every exchange point)."""
        from nrv_sim.options import HARDWARE_OPTIONS, flight_spec
        from nrv_timers.core import SettingsError
        o = self.opts
        # the flight options, validated once (the timer's part comes from the timer); every field flown
        spec = dataclasses.replace(flight_spec(o), stop=o.stop)
        mission = spec.mission
        self.mission, self.spec, self.st0 = mission, spec, st
        for k in ("threshold_g", "t_sep_s", "t_cd_s"):
            if getattr(o, k, None) is not None:
                self.get_logger().warning(f"--{k.replace('_', '-')} ignored: the timer settings come from the timer/design nodes")
        if spec.hardware.clock_tick_s:
            self.get_logger().warning("--timer-tick-s ignored: the timer node's tick (its clock_tick_s) is used")
        hist = spec.history
        if self.pub_state.get_subscription_count() and st.settings.design_hash and st.settings.design_hash != mission.data_hash():
            self.get_logger().warning("the timer's settings were designed with other data (design hash "
                                      f"{st.settings.design_hash[:12]} != data hash {mission.data_hash()[:12]})")
        self.get_logger().info(
            f"start: timer settings threshold {st.settings.threshold_g:g} g, t_sep {st.settings.t_sep_s:g} s, "
            f"t_cd {st.settings.t_cd_s:g} s (design {st.settings.design_id!r}), tick {st.clock_tick_s:g} s; "
            f"C_A {hist.describe()}; pacing {'as fast as possible' if o.rate_factor == 0 else f'{o.rate_factor:g} x real time'}; "
            f"{'lockstep %g s' % o.lockstep_dt_s if o.lockstep_dt_s > 0 else 'event-driven exchanges'}"
            f"{'; recorder ready' if o.wait_for_recorder else ''}")
        self.started_wall = time.monotonic()
        if o.started_out:
            write_json_atomic(o.started_out, {"started": True, "pid": os.getpid(),
                                              "settings": {"threshold_g": st.settings.threshold_g, "t_sep_s": st.settings.t_sep_s,
                                                           "t_cd_s": st.settings.t_cd_s, "design_id": st.settings.design_id}})
        try:      # the switch closes at the timer's threshold + its offset: refused unless > 0
            self.timer = RemoteTimer(self, st, o.lockstep_dt_s, spec.hardware)
        except SettingsError as e:
            raise InputError(None, HARDWARE_OPTIONS.get(e.field, e.field), e.value,
                             f"{e.reason} (the timer's threshold is {st.settings.threshold_g:g} g)") from None
        self._phase_clock()
        self.flight_wall0 = time.monotonic()
        self.mode = "flying"
        self.stepper = FlightStepper(self._flight_body, self._go.trigger)
        self.stepper.start()

    def _flight_body(self):
        """The flight (its own thread, see FlightStepper): touches no DDS. Pauses once built (the
        executor takes the Flight), after the t = 0 exchange, at every exchange (RemoteTimer:
        :meth:`publish_state`, :meth:`wait_ack`) and every BATCH states (:meth:`emit_state`)."""
        from nrv_sim.flight import spec_flight
        o = self.opts
        if self._warm is not None:
            self._warm.join()
        fl = spec_flight(self.spec, self.timer, output_dt_s=1.0 / o.state_rate_hz, on_output=self.on_output,
                         output_interpolate=o.state_mode != "exact", start_sync=False)
        self.stepper.pause(("built", fl))
        fl.sync_timer()          # the t = 0 exchange, published with the full initial state
        self.stepper.pause(("synced",))
        fl.run()

    def _resume(self, value=None):
        """Run the flight to its next pause and take what it handed over."""
        self._take(self.stepper.resume(value))

    def _take(self, what):
        """What the flight handed over at a pause (see _flight_body); its error at its end."""
        if self.stepper.done:
            if self.stepper.error is not None:
                raise self.stepper.error
            return
        kind = what[0]
        if kind == "built":
            self.fl = what[1]
        elif kind == "synced":
            for t, reason in self.pending_fault_events:
                self._log_fault(t, reason)
            self.pending_fault_events = []
        elif kind == "exchange":
            self.awaiting = (what[1], what[2])

    def _drive_flight(self):
        sp = self.stepper
        if not (sp.paused or sp.done):
            return       # the set-up runs beside the executor until its first pause (which triggers _go)
        if self.fl is None:
            self._take(sp.value)       # that first pause: the Flight built (or the set-up's error)
        t_end = time.monotonic() + self.SLICE_S
        while True:
            if self.outbox:
                if not self._pump(t_end):
                    break
                continue
            if self.awaiting is not None:
                reply = self._ack()
                if reply is None:
                    break
                self.awaiting = None
                self._resume(reply)
                continue
            if sp.done:
                if sp.error is not None:
                    raise sp.error
                self._end_of_flight()
                return
            self._resume()
            if time.monotonic() > t_end:
                self._go.trigger()        # the rest at the next turn
                return
        # waiting (an ack, the flow control, pacing, a publish retry): the other peers meanwhile
        t_now = self.last_state_t if self.last_state_t is not None else 0.0
        self.check_peers_due(t_now, timer=self.awaiting is None and self._flow_since is None)

    def _ack(self):
        """The timer's status once it acknowledged the awaited exchange state and every command it
        counts arrived; a TimerFault (the fault recorded) when the timer died or stopped answering;
        None while waiting."""
        seq, t = self.awaiting
        st = self.status
        if st is not None and st.last_input_seq >= seq and len(self.commands) >= st.n_commands:
            return st
        now = time.monotonic()
        if self.hb.silent(TIMER_NODE, self.opts.heartbeat_timeout_s):
            reason = (f"timer node silent: no heartbeat for {self.hb.age_s(TIMER_NODE):.2f} s "
                      f"(waiting for the ack of state #{seq})")
        elif now - max(self._ack_t0, self.progress_wall) > self.opts.exchange_timeout_s:
            reason = (f"timer node stopped answering: state #{seq} not acknowledged and no progress "
                      f"for {self.opts.exchange_timeout_s:g} s (timer at state #{self.progress_seq})")
        else:
            return None
        self.timer.fault(t, reason)
        return TimerFault(reason)

    def _pump(self, t_end: float) -> bool:
        """Publish the outbox's first state (/clock, then the VehicleState, then the flight events
        logged before it); False when it has to wait (pacing, flow control, a failed publish) or
        the slice is used up (then _go is triggered)."""
        seq, t, exchange, closed, y, aux, phase, n_log = self.outbox[0]
        if self.opts.rate_factor > 0 and time.monotonic() < self.flight_wall0 + t / self.opts.rate_factor:
            return False
        if not exchange and not self.flow_control(seq):
            return False
        stamp = rc.stamp_of(t)
        if self._stage == 0:
            self.clock_msg.clock = stamp
            if not self.publish_reliably(self.pub_clock, self.clock_msg):
                return False
            self._stage = 1
        m = self.state_msg
        m.header.stamp = stamp
        m.t_s = t
        m.seq = seq
        m.exchange = exchange
        m.gswitch_closed = closed
        if y is not None:
            m.altitude_m, m.velocity_mps, m.flight_path_angle_rad, m.downrange_m = y
            m.mach = aux["mach"]
            m.reynolds_per_m = aux["reynolds_per_m"]
            m.q_pa = aux["q_pa"]
            m.ax_g = aux["ax_g"]
            m.ca = aux["ca"]
            m.ca_min = aux["ca_min"]
            m.ca_max = aux["ca_max"]
            m.ca_nom = aux["ca_nom"]
            m.phase = int(phase)
        if not self.publish_reliably(self.pub_state, m):
            return False
        self._stage = 0
        self.outbox.popleft()
        self.states += 1
        if exchange:
            self._ack_t0 = time.monotonic()
        self.publish_new_events(n_log)
        self._phase_clock(phase)
        self.check_peers_due(t)
        if time.monotonic() > t_end:
            self._go.trigger()            # the rest at the next turn
            return False
        return True

    # ---- what the flight calls (flight thread, while the executor waits for it)
    def publish_state(self, t: float, exchange: bool, comparator: bool, y=None, aux=None, phase=None) -> int:
        """Hand /clock + /nrv/vehicle_state at sim time t to the executor (published in order by
        :meth:`_pump`); returns its seq. y (4,), aux {name: float}: the state to publish (default:
        Flight's current state)."""
        fl = self.fl
        if self.stopping():
            raise Interrupted()
        self.seq += 1
        self.last_state_t = float(t)
        if y is None and fl is not None:
            y = fl.y[:, 0]
            aux = {k: _sc(v) for k, v in fl.aux_now(np.array([0])).items()}
            phase = int(fl.phase[0])
        if y is not None:
            y = tuple(float(v) for v in y)
        self.outbox.append((self.seq, float(t), bool(exchange), bool(comparator), y, aux, phase,
                            len(fl.log) if fl is not None else 0))
        return self.seq

    def wait_ack(self, seq: int):
        """The exchange's reply: the flight pauses until the executor has published the exchange
        state (seq) and the timer acknowledged it; raises TimerFault when it did not (the fault is
        recorded by then)."""
        return self.stepper.pause(("exchange", seq, self.last_state_t))

    def emit_state(self, t: float, y, aux: dict, phase: int):
        """A regular (exchange = false) state; every BATCH of them the flight pauses, so the
        executor publishes them and takes its other callbacks."""
        self.publish_state(t, exchange=False, comparator=self.timer.closed, y=y, aux=aux, phase=phase)
        if len(self.outbox) >= self.BATCH:
            self.stepper.pause(("batch",))

    def on_output(self, lanes, t, aux):
        """A regular state from Flight's output instants (interpolated with the integrator's
        continuous extension, or, state_mode 'exact', steps truncated on the grid)."""
        aux = {k: float(v.item(0)) for k, v in aux.items()}     # one lane: arrays of one element
        y = (aux["altitude_m"], aux["velocity_mps"], aux["flight_path_angle_rad"], aux["downrange_m"])
        self.emit_state(float(t.item(0)), y, aux, int(aux["phase"]))

    # ---- flow control, publishing (executor thread)
    def flow_control(self, seq: int) -> bool:
        """Never run more than WINDOW states ahead of the timer (its status reports progress every
        200 states): a reliable keep-all stream to a slower subscriber would otherwise fill the DDS
        history. False while the stream is held (until the timer is within WINDOW / 2, or faulted)."""
        st = self.status
        if st is None or self.timer is None or self.timer.faulted:
            self._flow_since = None
            return True
        now = time.monotonic()
        if self._flow_since is None:
            if seq - st.last_input_seq <= WINDOW:
                return True
            self._flow_since = now
        if st.last_input_seq >= seq - WINDOW // 2:
            self.flow_wait_s += now - self._flow_since
            self._flow_since = None
            return True
        t_now = self.last_state_t if self.last_state_t is not None else 0.0
        if self.hb.silent(TIMER_NODE, self.opts.heartbeat_timeout_s):
            self.timer.fault(t_now, f"timer node silent: no heartbeat for {self.hb.age_s(TIMER_NODE):.2f} s")
        elif now - max(self._flow_since, self.progress_wall) > self.opts.exchange_timeout_s:
            self.timer.fault(t_now, f"timer node stopped answering: no progress for {self.opts.exchange_timeout_s:g} s "
                                    f"(at state #{self.progress_seq} of #{seq})")
        else:
            return False
        self.flow_wait_s += now - self._flow_since
        self._flow_since = None
        return True

    PUBLISH_RETRY_S = 30.0   # >> the DDS profile's 2 s lease: a dead reader is dropped well before, even on a loaded machine

    def publish_reliably(self, pub, m) -> bool:
        """Publish (executor thread). A failure (a reliable writer's history held by a subscriber
        that just died) returns False: the caller tries again at a later turn of the loop, while
        the peers' silence is judged as between states (so the recorder's death is detected before
        the lease drops it); after PUBLISH_RETRY_S the sample is dropped and counted (True): a
        publish failure never ends the flight."""
        t1 = time.monotonic()
        try:
            pub.publish(m)      # raises RuntimeError (rclpy's RCLError) when the DDS write fails
        except RuntimeError as e:
            if self.stopping():
                raise Interrupted() from None
            t0 = self._fail_since.setdefault(pub, t1)
            if t1 - t0 <= self.PUBLISH_RETRY_S:
                self.publish_retries += 1
                return False
            del self._fail_since[pub]
            self.publish_dropped += 1
            if self.publish_dropped == 1:
                self.get_logger().error(f"{pub.topic_name}: publish failed for {self.PUBLISH_RETRY_S:g} s ({e}); "
                                        "dropping samples that cannot be published")
            return True
        self.publish_max_s = max(self.publish_max_s, time.monotonic() - t1)   # one call, retries apart
        self._fail_since.pop(pub, None)
        return True

    def check_peers_due(self, t: float, timer: bool = True):
        """:meth:`check_peers` at most every 50 ms of wall time."""
        now = time.monotonic()
        if now - self.last_check > 0.05:
            self.last_check = now
            self.check_peers(t, timer)

    def _phase_clock(self, phase=None):
        from nrv_sim.batch import PHASE_NAMES
        if phase is None and self.fl is not None:
            phase = int(self.fl.phase[0])
        name = PHASE_NAMES[phase] if phase is not None else "startup"
        if name == "landed":
            name = "summary"
        if name != self.phase_cur:
            now = time.monotonic()
            self.phase_wall[self.phase_cur] = self.phase_wall.get(self.phase_cur, 0.0) + now - self.phase_t0
            self.phase_cur, self.phase_t0 = name, now

    def publish_new_events(self, upto=None) -> bool:
        """The flight's log entries not yet published (up to ``upto``); False when a publish has to
        be tried again (the entry stays first in line)."""
        fl = self.fl
        if fl is None:
            return True
        n = len(fl.log) if upto is None else min(upto, len(fl.log))
        while self.n_logged < n:
            lane, t, name, detail, st = fl.log[self.n_logged]
            t = _sc(t)
            e = self.FlightEvent()
            e.header.stamp = rc.stamp_of(t)
            e.header.frame_id = self.guard.tag()
            e.name, e.t_s, e.detail = name, float(t), str(detail)
            e.altitude_m, e.velocity_mps, e.q_pa, e.mach = (_sc(st[k]) for k in ("altitude_m", "velocity_mps", "q_pa", "mach"))
            if not self.publish_reliably(self.pub_event, e):
                return False
            self.n_logged += 1
            if name != "fault":
                self.get_logger().info(f"t={t:.6f} s: {name} h={_sc(st['altitude_m']):.1f} m q={_sc(st['q_pa']):.1f} Pa")
        return True

    def record_fault(self, t: float, reason: str, node: str = TIMER_NODE, effect: str = "", affects_flight: bool = True):
        """A fault: logged, in the summary's ``faults`` and as a ``fault`` flight event."""
        last = self.hb.last_seen.get(node, self.wall0)
        wall = time.monotonic() - last
        phase = self.phase_cur
        self.faults.append({"t_s": t, "node": node, "phase": phase, "reason": reason, "effect": effect,
                            "affects_flight": bool(affects_flight),
                            "wall_since_last_heartbeat_s": round(wall, 3),
                            # why a detection may come late: the wall time between the last two
                            # peer checks, and the longest hold-up of the simulator's own beat
                            "check_gap_s": round(self._check_gap_s, 3),
                            "own_heartbeat_stall_s": round(self.hb.own_stall_s(), 3),
                            "judging_declined_s": round(self.hb.declined_s(node), 3),
                            "own_beat_publish_max_s": round(self.hb.publish_max_s, 3),
                            "state_publish_max_s": round(self.publish_max_s, 3),
                            "detected_unix_s": round(time.time(), 3)})
        self.get_logger().error(f"FAULT at t={t:.6f} s ({phase}): {reason}; effect: {effect}")
        if affects_flight and node == TIMER_NODE:
            self.opts.rate_factor = 0.0      # flying on without the timer: as fast as possible, to touchdown
        if self.fl is not None:
            self._log_fault(t, f"{node}: {reason}")
        else:
            self.pending_fault_events.append((t, f"{node}: {reason}"))

    def _log_fault(self, t, reason):
        self.fl.add_event("fault", reason, lanes=[0])

    # ---- the run

    # ---- the end (executor thread)
    def _end_of_flight(self):
        """The flight ended: the stream ends with the flight's end state, then the summary."""
        fl = self.fl
        if not self._tail_queued:
            self._tail_queued = True
            if self.last_state_t is None or float(fl.t[0]) > self.last_state_t:
                # the stream ends with the flight's end state (touchdown, phase landed), which is
                # rarely on the state-rate grid: a post-flight reader finds the landing in the bag
                self.publish_state(float(fl.t[0]), exchange=False, comparator=self.timer.closed)
                self._go.trigger()
                return
        self.check_peers(float(fl.t[0]))
        if not self.publish_new_events():
            return                      # tried again at the next turn
        self._phase_clock()
        summary = self.flight_summary()
        self.summary = summary
        if self.opts.summary_out:
            write_json_atomic(self.opts.summary_out, summary)     # saved first: a signal now cannot lose it
        ros = summary["ros"]
        td = summary.get("touchdown")
        dep = summary.get("deployment")
        self.get_logger().info(
            f"end: {'touchdown at t=%.3f s, %.1f ft/s' % (td['t_s'], td['speed_fps']) if td else 'no touchdown'}; "
            f"q at deployment {'%.1f psf' % dep['q_psf'] if dep else 'n/a (no chute)'}; criteria "
            f"{'PASS' if summary['criteria']['all_pass'] else 'FAIL'}; fault {summary['fault']}; "
            f"{ros['exchanges']} exchanges, {ros['states_published']} states, flight {ros['flight_wall_s']:.2f} s wall")
        self.mode = "summary"
        self._drive_summary()

    def flight_summary(self) -> dict:
        """The flight summary (schema nrv-flight-summary/1 + its ``ros`` block)."""
        from nrv_sim.flight import flight_settings, summarize
        from nrv_timers.core import TimerSettings
        fl, spec, st = self.fl, self.spec, self.st0
        # the summary
        s0 = st.settings if self.status is None else self.status.settings
        # the flight flown: the timer's settings and tick (from its status), the rest as this node
        # was given it (the g-switch flew here; nrv fly gives the timer node its clock options)
        flown = spec.with_timer(TimerSettings(float(s0.threshold_g), float(s0.t_sep_s), float(s0.t_cd_s),
                                              str(s0.design_id)), float(st.clock_tick_s))
        settings = flight_settings(fl, 0, s0, spec.density_scale, spec.mass_scale, flown.hardware)
        now = time.monotonic()
        self.phase_wall[self.phase_cur] += now - self.phase_t0
        self.phase_cur, self.phase_t0 = "summary", now
        o = self.opts
        tm = self.timer
        ros = {"exchanges": tm.exchanges, "states_published": self.states,
               "exchange_wait_wall_s": round(tm.wait_wall_s, 4), "exchange_wait_max_wall_s": round(tm.max_wait_wall_s, 4),
               "wall_s": {k: round(v, 4) for k, v in self.phase_wall.items() if k != "summary"},
               "flight_wall_s": round(now - self.flight_wall0, 4),
               "flow_control_wait_wall_s": round(self.flow_wait_s, 4), "publish_retries": self.publish_retries,
               "publish_dropped": self.publish_dropped,
               # the longest single publish (a writer held up by a reader) and own heartbeat hold-up
               "publish_max_wall_s": round(self.publish_max_s, 4),
               "own_beat_publish_max_wall_s": round(self.hb.publish_max_s, 4),
               "own_beat_max_gap_wall_s": round(self.hb.max_gap_s, 4),
               "rate_factor": o.rate_factor, "state_rate_hz": o.state_rate_hz, "lockstep_dt_s": o.lockstep_dt_s,
               "heartbeat_timeout_s": o.heartbeat_timeout_s,       # the silence that was a fault
               "timer": {"clock_tick_s": st.clock_tick_s, "design_id": s0.design_id, "design_hash": s0.design_hash},
               "ros_domain_id": int(os.environ.get("ROS_DOMAIN_ID", "0") or 0), "run_id": self.guard.run_id,
               "refused_other_runs": dict(self.guard.refused)}
        return summarize(fl, self.mission, 0, settings, spec.history.describe(),
                         extra={"fault": bool(self.faults), "faults": self.faults, "ros": ros}, spec=flown)

    def _drive_summary(self):
        """Publish the latched summary (retried as a state would be), then wait for delivery."""
        if not self.publish_summary(self.summary):
            return
        self.mode = "delivering"
        self._deliver_t0 = time.monotonic()
        self._drive_delivery()

    DELIVERY_TIMEOUT_S = 60.0

    def _drive_delivery(self):
        """Before exiting: every reliable sample acknowledged by every subscriber (the recorder may
        lag behind the stream; samples still queued would die with us), checked without blocking at
        every turn; then linger (the latched summary stays served) and end."""
        from rclpy.duration import Duration
        now_zero = Duration(seconds=0)
        if not all(pub.wait_for_all_acked(now_zero)
                   for pub in (self.pub_clock, self.pub_state, self.pub_event, self.pub_summary)):
            if time.monotonic() - self._deliver_t0 <= self.DELIVERY_TIMEOUT_S:
                return
            self.get_logger().warning(f"not every sample was acknowledged within {self.DELIVERY_TIMEOUT_S:g} s")
        self.mode = "linger"
        self._linger_until = time.monotonic() + self.opts.linger_s

    def publish_summary(self, summary: dict) -> bool:
        m = self.FlightSummary()
        m.header.stamp = rc.stamp_of(float(self.fl.t[0]) if self.fl is not None else 0.0)
        m.header.frame_id = self.guard.tag()
        m.json = json.dumps(summary)
        m.touchdown = summary.get("touchdown") is not None
        m.fault = bool(summary.get("fault"))
        return self.publish_reliably(self.pub_summary, m)


def warm_kernel():
    """Import the flight modules and load the flight kernel's machine code (numba's cache) by
    flying the default mission's first 50 ms offline: the simulator does this beside its executor
    while it waits for its peers, which takes 2-4 s of the flight's set-up off the flight (measured
    on the 2-core machine: importing the kernel 2.6 s, the first Flight 1.9 s). Touches nothing of
    the node and no DDS; a failure is left to the flight itself to report."""
    try:
        from nrv_sim.batch import Flight
        from nrv_sim.config import load_mission
        from nrv_sim.flight import make_timer, spec_flight  # noqa: F401 - imported for the flight
        from nrv_sim.history import BoundSelect
        m = load_mission()
        Flight(m, 1, timer=make_timer(m, 1), history=BoundSelect("nominal", "nominal"), stop="chute",
               output_dt_s=0.01, output_interpolate=True).run(t_until=0.05)
    except Exception:  # noqa: BLE001 - the flight meets it again and says so
        pass


def own_run_id(given) -> str:
    """The simulator's run id: the parameter, else $NRV_RUN_ID (nrv fly), else sim-<pid>-<unix time>."""
    return (given or "").strip() or rc.env_run_id() or f"sim-{os.getpid()}-{int(time.time())}"


def write_json_atomic(path, obj):
    from nrv_sim.outputs import write_text
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    write_text(p, json.dumps(obj, indent=2))


def main(argv=None) -> int:
    """Init, spin (the executor owns the closed loop, SimNode.start), shut down."""
    args = rc.init_node_process(argv, build_parser(), "nrv_sim.ros.sim_node")
    from rclpy.executors import SingleThreadedExecutor
    # the SingleThreadedExecutor: the loop runs on a guard condition (the EventsExecutor has none);
    # the node takes few messages (status, commands, heartbeats), it publishes the stream
    node, ex = None, SingleThreadedExecutor()
    try:
        try:
            node = SimNode(args)
        except (InputError, rc.ParameterError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        ex.add_node(node)
        node.start()
        rc.spin(ex, node, node.done)    # until the flight is done, or SIGINT/SIGTERM (rc.STOP)
        node.stop_stall_watchdog()      # no beats from here on: not a stall
        node.stop_event.set()
        if node.exit_code is None:
            print("sim: interrupted", file=sys.stderr)
        if node.stepper is not None:
            node.stepper.cancel(2.0)    # a paused flight ends (Interrupted) before the node goes
        return node.exit_code if node.exit_code is not None else 0
    finally:
        rc.teardown(node, ex)


if __name__ == "__main__":
    sys.exit(rc.main_entry(main))
