"""ROS 2 recorder node: every project topic + /clock into a rosbag2 (Jazzy) MCAP bag.

``ros2 run nrv_sim recorder --bag bags/NAME`` or
``python -m nrv_sim.ros.recorder_node --bag bags/NAME [--topics T ...] [--design FILE]
[--attach FILE ...] [--mission FILE]``

- Subscribes with ``raw=True`` (the CDR bytes exactly as rclpy receives them; nothing is
  deserialised) to the contract topics of docs/ros_interfaces.md with QoS matching the
  publishers (keep_all reliable for /clock and the state stream, so nothing is dropped;
  transient_local for the latched topics), plus any other ``/nrv/...`` topic that
  appears (heartbeats), with QoS adapted to the publishers' offers.
- log_time: the *sim time the sample is about*. For stamped messages (every project
  message whose first field is a std_msgs/Header, and /clock itself) that is the stamp,
  read straight from the CDR bytes; for the rest (timer settings, heartbeats) the sim clock
  at receipt: the last /clock sample recorded (use_sim_time's clock when /clock is not
  recorded). Rationale: under sim time, "receipt time" is the last /clock sample the
  recorder happened to have processed, which depends on thread scheduling; the stamp is exact and deterministic, so replay reproduces the original
  sim-time sequence. publish_time = the stamp as well.
- Written with :class:`nrv_bag.bagio.BagWriter` (zstd chunks; the chunk in progress is
  closed every ``--flush-interval`` s, so a SIGKILL loses at most that much: run
  ``nrv salvage BAG``). Attachments: the mission file set (mission, vehicle, aero
  tables, chute) and ``--design`` / ``--attach`` files. Metadata records ``nrv_run``
  (run name, code version, config/data hashes, attachment hashes, start time) and, on
  close, ``nrv_counts`` (messages per topic).
- SIGINT / SIGTERM: drain what DDS already delivered, finalise the bag, print the counts. A
  signal while the recorder ends by itself (launch's shutdown meeting ``--exit-when-complete``)
  changes nothing: its handlers stay until the bag is closed, then signals are ignored to the end.
- An existing non-empty bag directory is never overwritten (one line, exit 2).
- Heartbeat ``/nrv/heartbeat/recorder`` with ``ready`` once subscribed (the simulator's
  readiness handshake, ``wait_for_recorder``); ``exit`` when it stops on purpose.
- Exit status: 0 the bag is complete: it holds every state and clock sample the recorded
  flight summary announces (with ``--exit-when-complete``, what ``nrv fly``, the launch file and
  the README use: a summary is required; without it, a recording with no summary is not
  judged); 1 incomplete (samples missing: the start was missed or the stream was cut; or,
  with ``--exit-when-complete``, no summary was recorded) or a DDS error; 2 bad input / the
  bag exists.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import hashlib
import importlib
import os
import signal
import sys
import threading
import time
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
import rclpy
from rclpy.signals import SignalHandlerOptions
from rclpy.parameter import Parameter
from rclpy.clock import Clock, ClockType

from nrv_ros import common as rc
from nrv_ros.common import T_STATE as STATE_TOPIC, T_SUMMARY as SUMMARY_TOPIC  # noqa: E402
from nrv_ros.topics import (HEARTBEAT_PREFIX, PROJECT_PREFIX, TOPICS,
                                     stamp_ns)
from nrv_bag.bagio import BagError, BagWriter, normalize_type_name
from nrv_sim.errors import USER_ERRORS, InputError
from nrv_sim.ros.live_server import latched_depth
from nrv_sim.ros.live_tee import TeeSender

RECORDER_VERSION = "1.0"
#: how long the recorder keeps trying to reach the live process of --live-tee
TEE_CONNECT_S = 30.0
_MEDIA = {".yaml": "application/yaml", ".yml": "application/yaml", ".json": "application/json",
          ".csv": "text/csv", ".txt": "text/plain", ".md": "text/markdown"}


def media_type(path: Path) -> str:
    return _MEDIA.get(path.suffix.lower(), "application/octet-stream")


def mission_files(mission_path: str | os.PathLike | None) -> tuple[dict, dict]:
    """({attachment name: (media, bytes)}, {key: value} for nrv_run) of a mission file set."""
    from nrv_sim.config import DEFAULT_MISSION, load_mission, parse_yaml  # lazy: keeps numpy off start-up
    mission = load_mission(mission_path or DEFAULT_MISSION)
    mp = Path(mission.path)
    doc = parse_yaml(mp.read_bytes(), mp)
    files = {"mission": mp}
    for k, rel in (doc.get("files") or {}).items():
        p = Path(rel)
        files[k] = p if p.is_absolute() else mp.parent / p
    att, meta = {}, {"mission_file": str(mp), "data_hash": mission.data_hash()}
    for role, p in files.items():
        data = p.read_bytes()
        name = f"config/{p.name}"
        att[name] = (media_type(p), data)
        meta[f"config.{role}"] = name
    for k, v in mission.hashes().items():
        meta[f"hash.{k}"] = v
    return att, meta


def message_class(type_name: str):
    """The Python message class of a ROS type name (``pkg/msg/Name`` or ``pkg/Name``); a
    one-line BagError when its package is not built or sourced (also what ``nrv replay`` uses)."""
    pkg, ns, name = normalize_type_name(type_name).split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.{ns}"), name)
    except (ImportError, AttributeError):
        raise BagError(type_name, "unknown message type (package not built/sourced?)") from None


def _offer_dict(qos) -> dict:
    """A publisher's offered rclpy QoSProfile as a bagio QoS dict."""
    return {
        "history": "keep_all" if qos.history == HistoryPolicy.KEEP_ALL else "keep_last",
        "depth": int(qos.depth),
        "reliability": ("best_effort" if qos.reliability == ReliabilityPolicy.BEST_EFFORT
                        else "reliable"),
        "durability": ("transient_local" if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
                       else "volatile"),
    }


class Recorder(Node):
    """The recorder node writing into one BagWriter: subscriptions created up front (the
    contract's topics, :data:`nrv_ros.common.TOPICS`), others discovered; a heartbeat
    ``/nrv/heartbeat/recorder`` that says ``ready`` once every subscription exists (the
    simulator's readiness handshake, ``wait_for_recorder``)."""

    def __init__(self, writer: BagWriter, topics: list[str] | None, discover: bool, run_name: str = "",
                 tee=None):
        # the sim clock of an unstamped message: the last /clock sample this recorder wrote (what
        # use_sim_time's clock would say, without the extra /clock reader and its callback per
        # sample); use_sim_time only when /clock is not recorded (--topics without it)
        self.clock_recorded = not topics or rc.T_CLOCK in topics
        super().__init__("nrv_recorder", parameter_overrides=[
            Parameter("use_sim_time", Parameter.Type.BOOL, not self.clock_recorded)])
        self.sim_now_ns = 0
        self.node = self
        self.writer = writer
        self._subs = {}
        self._stamped: dict[str, bool] = {}
        self._lock = threading.Lock()
        self.last_msg_wall = time.monotonic()
        self.last_stream_wall = self.last_msg_wall
        self.last_log_ns = 0
        self.stopping = False
        self.write_errors = 0
        self.expected: dict[str, int] | None = None
        self.first_msg_wall: float | None = None
        self.only = set(topics) if topics else None
        #: the tee to the live process (nrv_sim.ros.live_tee.TeeSender; nrv fly --live) or None
        self.tee = tee
        for name, (typ, qos, stamped) in TOPICS.items():
            if self.only is None or name in self.only:
                self._subscribe(name, typ, qos, stamped)
        self.discover = discover
        if discover:
            self.node.create_timer(0.5, self._discover, clock=Clock(clock_type=ClockType.STEADY_TIME))
            self._discover()
        self.run_name = run_name
        self.hb = rc.Heartbeat(self, "recorder", info=lambda: "ready" + (f" run={self.run_name}" if self.run_name else ""))

    def _subscribe(self, name: str, typ: str, qos: dict, stamped: bool, offered=None) -> None:
        cls = message_class(typ)
        self.writer.add_topic(name, typ, offered if offered else qos)
        if self.tee is not None:
            self.tee.add_topic(name, typ, latched_depth(qos))
        self._stamped[name] = stamped
        cb = self._make_callback(name, stamped)
        self._subs[name] = self.node.create_subscription(cls, name, cb, rc.rclpy_qos(qos), raw=True)

    def _expect_from_summary(self, data: bytes) -> None:
        """The flight summary (the simulator's last message) says how many states and clock
        samples were published: the recorder is complete once it has them all."""
        import json
        from rclpy.serialization import deserialize_message  # lazy: keeps rclpy off start-up
        try:
            from nrv_msgs.msg import FlightSummary  # lazy: keeps rclpy off start-up
            ros = json.loads(deserialize_message(data, FlightSummary).json).get("ros") or {}
            n = int(ros["states_published"])
        except Exception:  # noqa: BLE001 - a summary without the count: nothing to wait for
            return
        self.expected = {t: n for t in (STATE_TOPIC, rc.T_CLOCK) if t in self._subs}

    def complete(self) -> bool:
        """True once the summary arrived and every state / clock sample it announced is written."""
        if self.expected is None:
            return False
        counts = self.writer.counts
        return all(counts.get(t, 0) >= n for t, n in self.expected.items())

    def _make_callback(self, topic: str, stamped: bool):
        write = self.writer.write
        clock = self.node.get_clock()
        is_clock = topic == rc.T_CLOCK
        stream = topic in (STATE_TOPIC, rc.T_CLOCK)
        tee = self.tee
        tee_message = tee.message if tee is not None else None

        def one(data: bytes) -> bool:
            if topic == SUMMARY_TOPIC:
                self._expect_from_summary(data)
            t = stamp_ns(data) if stamped else None
            if t is None:
                t = (self.sim_now_ns if self.clock_recorded else clock.now().nanoseconds) or self.last_log_ns
            elif is_clock:
                self.sim_now_ns = t
            try:
                write(topic, data, t, t)
            except ValueError:  # writer closed under us (shutdown race)
                self.write_errors += 1
                return False
            if tee_message is not None:
                tee_message(topic, data, t)
            self.last_log_ns = t
            now = time.monotonic()
            self.last_msg_wall = now
            if stream:
                self.last_stream_wall = now
            if self.first_msg_wall is None:
                self.first_msg_wall = now
            return True

        def cb(data: bytes) -> None:
            """Write this message (the executor's callback of each one: the EventsExecutor of
            :func:`_make_executor` keeps up with the whole stream through rclpy's public API)."""
            if self.stopping and self.writer.closed:
                return
            one(data)
            if tee is not None:
                tee.maybe_flush()   # to the live process in batches (<= 20 ms), non-blocking
        return cb

    def _discover(self) -> None:
        try:
            names = self.node.get_topic_names_and_types()
        except Exception:  # noqa: BLE001 - context going down
            return
        for name, types in names:
            if name in self._subs or not name.startswith(PROJECT_PREFIX) or len(types) != 1:
                continue
            if name == HEARTBEAT_PREFIX + "recorder":      # our own (the handshake), not flight data
                continue
            if self.only is not None and name not in self.only:
                continue
            typ = types[0]
            try:
                infos = self.node.get_publishers_info_by_topic(name)
            except Exception:  # noqa: BLE001
                infos = []
            offers = [_offer_dict(i.qos_profile) for i in infos]
            if not offers:
                continue
            qos = {"history": "keep_last", "depth": max(o["depth"] for o in offers) or 10,
                   "reliability": ("reliable" if all(o["reliability"] == "reliable" for o in offers)
                                   else "best_effort"),
                   "durability": ("transient_local" if all(o["durability"] == "transient_local"
                                                           for o in offers) else "volatile")}
            stamped = typ.startswith("nrv_msgs/") and not name.startswith(HEARTBEAT_PREFIX)
            try:
                self._subscribe(name, typ, qos, stamped, offered=offers)
                self.node.get_logger().info(f"recording {name} [{typ}]")
            except (BagError, ValueError) as err:
                self.node.get_logger().warning(f"not recording {name}: {err}")
                self._subs[name] = None


def _make_executor():
    # rclpy's EventsExecutor (nrv_ros.common.make_executor): every message through its callback
    # at ~15 us of CPU (the SingleThreadedExecutor rebuilds its wait set per message, ~150 us: it
    # could not keep up with the 100 Hz flight as fast as it flies). Its spin() runs the raw
    # callbacks and releases the GIL while it waits in spin_once(timeout) (measured with rclpy 7.1.6:
    # the main thread's flush loop keeps running; its spin() fires no timer, hence the loop in run).
    # NRV_EXECUTOR=single: the SingleThreadedExecutor.
    return rc.make_executor()


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--bag", default=None, help="bag directory to create (default bags/nrv_<UTC time>); "
                    "never overwritten")
    ap.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                    help="record only these topics (default: every project topic + /clock)")
    ap.add_argument("--mission", default=None, help="mission file whose file set is embedded "
                    "(default: nrv_sim/data/mission_nrv.yaml)")
    ap.add_argument("--design", default=None, metavar="FILE", help="design file to embed (attachment design/<name>)")
    ap.add_argument("--attach", nargs="+", default=[], metavar="FILE", help="more files to embed")
    ap.add_argument("--run-name", default=None, help="run name stored in the bag (default: the bag's name)")
    ap.add_argument("--flush-interval", type=float, default=0.25,
                    help="close the chunk in progress every S wall seconds (bounds SIGKILL loss; default 0.25)")
    ap.add_argument("--fsync", action="store_true", help="fsync every chunk (survives power loss)")
    ap.add_argument("--no-discover", action="store_true", help="do not add other /nrv/ topics as they appear")
    ap.add_argument("--live-tee", default=None, metavar="SOCKET",
                    help="also hand every message written to the live process listening on this Unix socket "
                         "(nrv fly --live; best effort: never holds the recording back)")
    ap.add_argument("--exit-when-complete", action="store_true",
                    help="finish by itself once the flight summary arrived and every state and clock sample it "
                         "announces is recorded (what nrv fly uses)")


def _attachments(args) -> tuple[dict, dict]:
    att, meta = mission_files(args.mission)
    for role, files in (("design", [args.design] if args.design else []), ("files", args.attach)):
        for f in files:
            p = Path(f)
            try:
                data = p.read_bytes()
            except OSError as err:
                raise InputError(p, None, None, f"cannot read: {err.strerror or err}") from None
            name = f"{role}/{p.name}"
            att[name] = (media_type(p), data)
            if role == "design":
                meta["design"] = name
                meta["design_file"] = str(p)
    for name, (_m, data) in att.items():
        meta[f"sha256.{name}"] = hashlib.sha256(data).hexdigest()
    return att, meta


def run(args) -> int:
    from nrv_sim.flight import code_version  # lazy: keeps numba (the flight kernel) off start-up
    bag = Path(args.bag) if args.bag else Path("bags") / _dt.datetime.now(
        _dt.timezone.utc).strftime("nrv_%Y%m%dT%H%M%SZ")
    if bag.exists() and (not bag.is_dir() or any(bag.iterdir())):
        raise BagError(bag, "exists; a bag is never overwritten (choose another --bag)")
    if not args.flush_interval > 0:
        raise InputError(None, "--flush-interval", args.flush_interval, "must be > 0")
    att, meta = _attachments(args)
    run_name = args.run_name or bag.resolve().name
    meta.update({"run_name": run_name, "code_version": code_version(),
                 "recorder": f"nrv_sim.ros.recorder_node/{RECORDER_VERSION}",
                 "started_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                 "log_time": "sim time: header.stamp (Clock: its value); unstamped: sim clock at receipt"})
    custom = {"run_name": run_name, "code_version": meta["code_version"], "data_hash": meta["data_hash"]}

    stop = threading.Event()
    spin_end = threading.Event()      # the spin thread's end (after the drain below)
    signals = []
    rec = None

    def on_signal(signum, _frame):
        signals.append(signum)
        if len(signals) > 1 and rec is not None:  # second signal: stop draining at once
            rec.last_msg_wall = 0.0
        stop.set()

    # our handlers from before the bag exists until the process exits (never restored): a SIGINT
    # or SIGTERM at any point is noted, never a KeyboardInterrupt in the middle of creating or
    # closing the bag, nor after it (launch's shutdown arriving while the recorder ends by
    # itself: the exit status stays the bag's)
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_signal)
    rc.die_with_parent()
    rc.rclpy_init(args=None, signal_handler_options=SignalHandlerOptions.NO)   # DDS on loopback (docs/ros.md)
    writer = BagWriter(bag, attachments=att, metadata={"nrv_run": meta}, custom_data=custom,
                       fsync=args.fsync)
    tee = None
    if args.live_tee:
        tee = TeeSender(args.live_tee, stream_topics=(STATE_TOPIC, rc.T_CLOCK), on_dead=lambda why: print(
            f"recorder: the live view's socket closed ({why}): recording goes on without it",
            file=sys.stderr, flush=True))
        tee.connect()
    executor = _make_executor()
    spin_error = []
    complete = False
    try:
        rec = Recorder(writer, args.topics, not args.no_discover, run_name, tee=tee)
        executor.add_node(rec.node)

        def spin():
            try:
                while not spin_end.is_set():   # spin_once with a timeout: see rc.make_executor
                    executor.spin_once(timeout_sec=rc.EVENTS_SPIN_S)
            except Exception as err:  # noqa: BLE001 - reported below
                if not stop.is_set():
                    spin_error.append(err)
                    stop.set()

        th = threading.Thread(target=spin, name="recorder-spin", daemon=True)
        th.start()
        print(f"recorder: recording {len(rec._subs)} topics to {bag} "
              f"(ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')})", flush=True)
        last_flush = t_rec = time.monotonic()
        tee_given_up = False
        while not stop.wait(0.05):
            now = time.monotonic()
            if tee is not None:
                if not tee.was_connected and not tee_given_up:
                    if tee.connect():       # the live process may still be starting
                        pass
                    elif now - t_rec >= TEE_CONNECT_S:
                        tee_given_up = True
                        print(f"recorder: no live process listens on {args.live_tee} after {TEE_CONNECT_S:g} s: "
                              "recording without the live view", file=sys.stderr, flush=True)
                tee.flush()
            if now - last_flush >= args.flush_interval:
                writer.flush()
                last_flush = now
            if args.exit_when_complete and rec.complete():
                print("recorder: the flight summary arrived and every state it announced is recorded", flush=True)
                break
            if args.exit_when_complete and rec.expected is not None and now - rec.last_stream_wall > 5.0:
                break      # the summary is here, the stream has ended, and samples are missing
        # drain: keep taking what DDS delivers: until the summary's counts are complete (while
        # messages keep coming), or else until 0.3 s of silence (max 5 s)
        t_stop = time.monotonic()
        while len(signals) < 2 and th.is_alive() and not rec.complete():
            quiet = time.monotonic() - rec.last_msg_wall
            if rec.expected is None and (quiet > 0.3 or time.monotonic() - t_stop > 5.0):
                break
            if rec.expected is not None and time.monotonic() - rec.last_stream_wall > 5.0:
                print(f"recorder: WARNING: incomplete: expected {rec.expected}, have "
                      f"{ {t: writer.counts.get(t, 0) for t in rec.expected} }", file=sys.stderr, flush=True)
                break
            if tee is not None:
                tee.flush()
            time.sleep(0.05)
        complete = rec.complete()
        rec.hb.goodbye()
        rec.stopping = True
        # from here an exception in the spin thread is the shutdown's doing (seen: rclpy's
        # executor meeting the destroyed context, "'NoneType' object has no attribute 'handle'"),
        # not a recording error
        stop.set()
        spin_end.set()
        th.join(timeout=2.0)
        try:
            executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001
            pass
        rclpy.try_shutdown()
        th.join(timeout=2.0)
        if tee is not None:
            tee.close(linger_s=1.0)
    finally:
        # the bag is closed with our handlers still in place (see above)
        counts = writer.counts
        if not writer.closed:
            try:
                writer.add_metadata("nrv_counts", {t: str(n) for t, n in counts.items()})
            except ValueError:
                pass
            writer.close()
        rclpy.try_shutdown()
    for t, n in counts.items():
        print(f"recorder: {t}: {n}", flush=True)
    if tee is not None:
        state = ("never connected" if not tee.was_connected else
                 f"closed early ({tee.dead})" if tee.dead else "complete")
        print(f"recorder: live tee: {tee.sent} messages handed to the live process, {tee.dropped} stream messages "
              f"dropped ({state})", flush=True)
    span = (rec.last_msg_wall - rec.first_msg_wall) if rec is not None and rec.first_msg_wall is not None else 0.0
    rate = f", {sum(counts.values()) / span:,.0f} msgs/s while recording ({span:.2f} s wall)" if span > 0 else ""
    print(f"recorder: {sum(counts.values())} messages in {bag}{rate}", flush=True)
    if spin_error:
        print(f"recorder: error: {spin_error[0]}", file=sys.stderr)
        return 1
    # incomplete: the summary is in and samples are missing, or (recording a flight,
    # --exit-when-complete) the flight's summary never came
    if not complete and (rec is None or SUMMARY_TOPIC in rec._subs) and (
            args.exit_when_complete or (rec is not None and rec.expected is not None)):
        if rec is None or rec.expected is None:
            why = "no flight summary was recorded (the flight did not end while recording)"
        else:
            why = (f"the flight summary announces {rec.expected}, the bag has "
                   f"{ {t: counts.get(t, 0) for t in rec.expected} } (the recording missed part of the flight)")
        print(f"recorder: INCOMPLETE bag {bag}: {why}", file=sys.stderr, flush=True)
        return 1
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="recorder", description=__doc__.split("\n\n")[0])
    add_arguments(ap)
    # ros2 run passes --ros-args ...; ignore them
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--ros-args" in argv:
        argv = argv[:argv.index("--ros-args")]
    args = ap.parse_args(argv)
    try:
        return run(args)
    except USER_ERRORS as err:
        print(f"recorder: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:   # before the bag was created (reading the mission files): nothing written
        print("recorder: interrupted before the recording started", file=sys.stderr)
        return 130
    finally:
        # the recording is over: a signal from here to the process's end changes nothing (exit -2
        # seen in CI, launch's shutdown meeting a recorder that ended by itself)
        rc.ignore_late_signals()


if __name__ == "__main__":
    sys.exit(main())
