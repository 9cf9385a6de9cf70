"""ROS 2 live node: every project topic + /clock served to Foxglove over its WebSocket protocol.

``ros2 run nrv_sim live [--port 8765] [--host 127.0.0.1]`` or
``python -m nrv_sim.ros.live_node ...``; ``nrv fly --live`` starts it with the flight.

Connect the Foxglove app to ws://127.0.0.1:8765 (docs/foxglove/nrv_layout.json is the NRV
layout). A thin node over :class:`nrv_sim.ros.live_server.LiveServer`:

- subscribes with ``raw=True`` to the contract topics of docs/ros_interfaces.md + /clock and to
  every other ``/nrv/...`` topic that appears (heartbeats), and hands the CDR bytes, untouched,
  to the channel of that topic (ros2msg schema = the full definition text the bags carry);
- message time = the sim time of the sample (header.stamp; /clock: its value; unstamped: the
  node's sim clock), the recorder's log_time rule; the latest /clock is also the server time
  (broadcast at most 20 times per wall second, and once more when the clock stops);
- never holds the flight back: the high-rate streams (/clock, /nrv/vehicle_state) are
  subscribed **best effort** with a deep queue, so the simulator's reliable writers never wait
  for this node's acknowledgements (a hung or killed live node cannot fill their history), and
  the latched topics (events, summary, status, commands, settings: a few messages, keep_last)
  reliable + transient_local so a late start still gets them. Each Foxglove client has its
  own bounded queue in the SDK: a slow client loses its oldest data, nobody waits for it.

With ``--from-recorder SOCKET`` (what ``nrv fly --live`` runs when it records) the node joins no
ROS graph at all: it listens on that Unix socket for the recorder's tee
(:mod:`nrv_sim.ros.live_tee`) and serves exactly the messages the recorder writes, with their log
times. The flight's processes then do no more DDS work than without the live view (no extra
reader of the 100 Hz streams). Nothing waits for it: the recorder's sends are non-blocking and it
drops stream messages (never the latched topics') when this process falls 16 MiB behind. It ends
by itself (exit 0, after the send grace) once the recorder closes the stream at the end of the
recording. A stream that breaks off without the recorder's end record (the recorder died; the
flight goes on) makes it subscribe over DDS, as without a recorder, and serve the rest.

Bad --port/--host, or a port in use: one line, exit 2. SIGINT/SIGTERM: stop, print counts.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
import rclpy
from rclpy.signals import SignalHandlerOptions
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter

from nrv_ros import common as rc
from nrv_ros.topics import HEARTBEAT_PREFIX, HEARTBEAT_TYPE, PROJECT_PREFIX, TOPICS, stamp_ns
from nrv_sim.errors import InputError
from nrv_sim.ros.live_server import (DEFAULT_BACKLOG, DEFAULT_HOST, DEFAULT_PORT, LiveServer, check_host, check_port,
                                 is_loopback, latched_depth)
from nrv_sim.ros.live_tee import TeeReceiver

NODE_NAME = "nrv_live"
STREAM_DEPTH = 10000   # reader queue of the best-effort streams (~5 s of the 1 kHz state + clock stream)
TIME_PERIOD_S = 0.05   # server-time broadcasts at most 20 per wall second
STOP_TIMEOUT_S = 2.0   # longest wait for the WebSocket server to stop at the end
#: with a client connected: the grace time before the server stops, so that the messages handed
#: to the SDK just before the end (the last status, the summary) leave its send queue
SEND_GRACE_S = 1.0


def live_qos(qos: dict):
    """The live node's subscription QoS for a contract QoS dict: keep_all streams become best
    effort with a deep queue (never back-pressure the publisher); latched topics stay reliable +
    transient_local with their depth; the rest as offered."""
    if qos.get("history") == "keep_all" or qos.get("reliability") == "best_effort":
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=STREAM_DEPTH,
                          reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(1, int(qos.get("depth", 10) or 1)),
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if qos.get("durability") == "transient_local"
                                  else DurabilityPolicy.VOLATILE))


class Feed:
    """What both feeds (DDS, the recorder's tee) do with one message: hand it to the server,
    count it, and keep the server time on the latest /clock (at most every TIME_PERIOD_S)."""

    def __init__(self, server: LiveServer):
        self.server = server
        self.received: dict[str, int] = {}
        self.first_wall: float | None = None
        self.last_wall: float | None = None
        self.clock_ns: int | None = None
        self._time_sent_ns, self._time_sent_wall = None, 0.0

    def add_topic(self, topic: str, type_name: str, depth: int = 0) -> None:
        self.server.add_topic(topic, type_name, latched_depth=depth)
        self.received.setdefault(topic, 0)

    def one(self, topic: str, data: bytes, t_ns: int) -> None:
        now = time.monotonic()
        if self.first_wall is None:
            self.first_wall = now
        self.server.publish(topic, data, t_ns)
        if topic == rc.T_CLOCK:
            self.clock_ns = t_ns
            if now - self._time_sent_wall >= TIME_PERIOD_S:
                self.broadcast_time(now)
        self.received[topic] += 1
        self.last_wall = now

    def broadcast_time(self, now: float, only_new: bool = False) -> None:
        """The server time (Foxglove's "current time") = the latest /clock."""
        t = self.clock_ns
        if t is None or (only_new and t == self._time_sent_ns):
            return
        self.server.broadcast_time(t)
        self._time_sent_ns, self._time_sent_wall = t, now

    def report(self, t0: float) -> None:
        server = self.server
        n = sum(self.received.values())
        span = (self.last_wall - self.first_wall) if self.first_wall and self.last_wall else 0.0
        for t, k in self.received.items():
            print(f"live: {t}: {k}", flush=True)
        print("live: handed over while a client was subscribed: "
              + ", ".join(f"{t} {k}" for t, k in server.sent_subscribed.items()), flush=True)
        rate = f", {n / span:,.0f} msgs/s while the flight streamed ({span:.2f} s)" if span > 0 else ""
        print(f"live: {n} messages received and served ({len(server.clients_seen)} client(s) seen) in "
              f"{time.monotonic() - t0:.1f} s{rate}", flush=True)


def _import_type(type_name: str):
    import importlib
    pkg, ns, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{ns}"), name)


class LiveNode(Node):
    """Feeds one LiveServer with the raw messages of every project topic (over DDS)."""

    def __init__(self, server: LiveServer, discover: bool = True, feed: "Feed | None" = None):
        super().__init__(NODE_NAME, parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        self.server = server
        self.feed = feed if feed is not None else Feed(server)
        self.received = self.feed.received
        self._subs: dict[str, object] = {}
        for name, (typ, qos, stamped) in TOPICS.items():
            self._subscribe(name, typ, qos, stamped)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(2 * TIME_PERIOD_S, lambda: self.feed.broadcast_time(time.monotonic(), only_new=True),
                          clock=wall)
        if discover:
            self.create_timer(0.5, self._discover, clock=wall)

    def _subscribe(self, topic: str, typ: str, qos: dict, stamped: bool) -> None:
        self.feed.add_topic(topic, typ, latched_depth(qos))
        self._subs[topic] = self.create_subscription(_import_type(typ), topic, self._callback(topic, stamped),
                                                     live_qos(qos), raw=True)

    def _callback(self, topic: str, stamped: bool):
        feed_one, clock = self.feed.one, self.get_clock()
        last = [0]

        def one(data: bytes) -> None:
            t = stamp_ns(data) if stamped else None
            if t is None:
                t = clock.now().nanoseconds or last[0]
            last[0] = t
            feed_one(topic, data, t)

        return one      # the executor's callback of each message (rc.make_executor: the EventsExecutor)

    def _discover(self) -> None:
        try:
            names = self.get_topic_names_and_types()
        except Exception:  # noqa: BLE001 - context going down
            return
        for name, types in names:
            if name in self._subs or not name.startswith(PROJECT_PREFIX) or len(types) != 1:
                continue
            typ = types[0]
            heartbeat = name.startswith(HEARTBEAT_PREFIX)
            qos = ({"history": "keep_last", "depth": 10, "reliability": "best_effort", "durability": "volatile"}
                   if heartbeat or typ == HEARTBEAT_TYPE else
                   {"history": "keep_last", "depth": 10, "reliability": "reliable", "durability": "volatile"})
            try:
                self._subscribe(name, typ, qos, stamped=typ.startswith("nrv_msgs/") and not heartbeat)
                self.get_logger().info(f"serving {name} [{typ}]")
            except Exception as err:  # noqa: BLE001 - unknown type: not served, say so once
                self.get_logger().warning(f"not serving {name}: {err}")
                self._subs[name] = None


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="live", description=__doc__.split("\n\n")[0])
    ap.add_argument("--host", default=DEFAULT_HOST, help=f"address to listen on (default {DEFAULT_HOST}: loopback only)")
    ap.add_argument("--port", default=str(DEFAULT_PORT), help=f"TCP port (default {DEFAULT_PORT}; 0 = any free port)")
    ap.add_argument("--backlog", type=int, default=DEFAULT_BACKLOG,
                    help=f"messages queued per client before its oldest are dropped (default {DEFAULT_BACKLOG})")
    ap.add_argument("--status-file", default=None, metavar="FILE",
                    help="keep a JSON status here (url, ready, channels, subscribed topics); nrv fly reads it")
    ap.add_argument("--no-discover", action="store_true", help="serve only the contract topics + /clock")
    ap.add_argument("--from-recorder", default=None, metavar="SOCKET",
                    help="serve what the recorder writes, handed over on this Unix socket (the recorder's "
                         "--live-tee; nrv fly --live), instead of subscribing over DDS")
    return ap


def _finish(server: LiveServer, feed: Feed, t0: float) -> int:
    if server.clients_seen:
        time.sleep(SEND_GRACE_S)
    stopped = server.stop(timeout_s=STOP_TIMEOUT_S)
    feed.report(t0)
    if not stopped:
        # a client that stopped reading can hold the SDK's shutdown (seen: > 5 s): leave without it
        print(f"live: the server did not stop within {STOP_TIMEOUT_S:g} s (a client not reading?): exiting anyway",
              file=sys.stderr, flush=True)
        sys.stderr.flush()
        os._exit(0)
    return 0


def main(argv=None) -> int:
    user, _full = rc.split_ros_args(argv)
    args = build_parser().parse_args(user)
    try:
        check_host(args.host, "--host")
        check_port(args.port, "--port")
        if args.backlog < 1:
            raise InputError(None, "--backlog", args.backlog, "must be >= 1")
    except InputError as err:
        print(f"live: error: {err}", file=sys.stderr)
        return 2
    if args.from_recorder:
        try:
            return _serve_tee(args)
        finally:
            rc.ignore_late_signals()      # it may end by itself as nrv fly stops everything
    args = rc.init_node_process(argv, build_parser(), "nrv_sim.ros.live_node")
    try:
        server = LiveServer(args.host, int(args.port), name="nrv live (flight)", backlog=args.backlog,
                            status_file=args.status_file, start=False)
        node = LiveNode(server, discover=not args.no_discover)   # the contract channels, then listen
        server.start()
    except InputError as err:
        print(f"live: error: {str(err).replace('--live-port', '--port')}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    ex = None
    t0 = time.monotonic()
    try:
        ex = rc.make_executor()     # the EventsExecutor: ~15 us a message (the other: ~150 us)
        ex.add_node(node)
        server.mark_ready()
        where = "" if is_loopback(args.host) else " (NOT loopback: reachable from the network)"
        print(f"live: serving {len(node.received)} topics on {server.url}{where} "
              f"(ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')})", flush=True)
        rc.spin(ex, node)           # until SIGINT/SIGTERM (rc.STOP)
    finally:
        rc.teardown(node, ex)
    return _finish(server, node.feed, t0)


def _serve_tee(args) -> int:
    """--from-recorder: no ROS graph; the recorder's tee feeds the server (nrv_sim.ros.live_tee)."""
    import signal
    import threading
    rc.die_with_parent()
    rc.ensure_overlay("nrv_sim.ros.live_node")    # the .msg definitions of nrv_msgs (the schemas)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        server = LiveServer(args.host, int(args.port), name="nrv live (flight)", backlog=args.backlog,
                            status_file=args.status_file, start=False)
        feed = Feed(server)
        for name, (typ, qos, _stamped) in TOPICS.items():   # the contract channels before any client
            feed.add_topic(name, typ, latched_depth(qos))
        server.start()
    except InputError as err:
        print(f"live: error: {str(err).replace('--live-port', '--port')}", file=sys.stderr)
        return 2

    def on_topic(topic: str, typ: str, depth: int) -> None:
        if topic in feed.received:
            return
        try:
            feed.add_topic(topic, typ, depth)
            print(f"live: serving {topic} [{typ}]", flush=True)
        except Exception as err:  # noqa: BLE001 - unknown type: not served, say so once
            print(f"live: not serving {topic}: {err}", file=sys.stderr, flush=True)
            feed.received[topic] = 0

    def on_message(topic: str, data: bytes, t_ns: int) -> None:
        if server.has_topic(topic):
            feed.one(topic, data, t_ns)

    try:
        rx = TeeReceiver(args.from_recorder, on_topic, on_message)
    except OSError as err:
        print(f"live: error: --from-recorder {args.from_recorder}: cannot listen: {err.strerror or err}",
              file=sys.stderr)
        server.stop(timeout_s=STOP_TIMEOUT_S)
        return 2
    t0 = time.monotonic()
    th = threading.Thread(target=rx.serve, name="live-tee", daemon=True)
    th.start()
    server.mark_ready()
    where = "" if is_loopback(args.host) else " (NOT loopback: reachable from the network)"
    print(f"live: serving {len(feed.received)} topics on {server.url}{where} from the recorder "
          f"({args.from_recorder})", flush=True)
    while not stop.wait(2 * TIME_PERIOD_S):
        feed.broadcast_time(time.monotonic(), only_new=True)   # the last /clock once the stream stops
        if rx.ended and rx.clean_end:
            # the recorder closed its tee: the recording (with the flight summary) is over; end now
            # rather than when nrv fly stops us, so the send grace overlaps the others' ending
            print("live: the recorder closed the stream (the recording is over)", flush=True)
            break
        if rx.ended:
            # the stream broke off without its end record: the recorder died, the flight goes on
            print("live: the recorder's stream broke off (the recorder died?): serving over DDS from now on "
                  f"(after {sum(feed.received.values())} messages from the recorder, "
                  f"{feed.received.get(rc.T_STATE, 0)} of them states)", file=sys.stderr, flush=True)
            rx.stop()
            return _serve_dds_after_tee(args, server, feed, t0, stop)
    rx.stop()
    th.join(timeout=1.0)
    feed.broadcast_time(time.monotonic(), only_new=True)
    return _finish(server, feed, t0)


def _serve_dds_after_tee(args, server: LiveServer, feed: Feed, t0: float, stop) -> int:
    """The recorder died: the same server and counts, fed over DDS from now on (the streams best
    effort, the latched topics transient_local: the settings, status and events published so far
    arrive again). Until SIGINT/SIGTERM."""
    node = ex = None
    try:
        rc.rclpy_init(args=None, signal_handler_options=SignalHandlerOptions.NO)   # our handlers stay
        node = LiveNode(server, discover=not args.no_discover, feed=feed)
        ex = rc.make_executor()
        ex.add_node(node)
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.1)
    except Exception as err:  # noqa: BLE001 - the live view ends, the flight never depended on it
        print(f"live: error: serving over DDS failed: {err}", file=sys.stderr, flush=True)
    finally:
        rc.teardown(node, ex)
    return _finish(server, feed, t0)


if __name__ == "__main__":
    sys.exit(rc.main_entry(main))
