"""``nrv replay BAG``: republish a recorded bag like ``ros2 bag play``.

``nrv replay BAG [--rate R] [--clock [HZ]] [--topics T ...] [--start-offset S]
[--duration S] [--loop] [--start-paused] [--wait-subscribers]``

- Nothing is deserialised: each message's recorded CDR bytes are published with a
  publisher of the topic's type (``Publisher.publish(bytes)`` = rcl publish_serialized).
- Timing: messages go out in log_time order at wall time
  ``t0 + (log_time - start) / rate`` (log_time is the recorded sim time, see
  nrv_sim/ros/recorder_node.py).
- QoS: the recorded offers (``offered_qos_profiles``): reliable if every offer was,
  transient_local ("latched") if every offer was, keep_all or keep_last with the
  recorded depth, exactly as ``ros2 bag play`` adapts them.
- ``--clock [HZ]``: publish /clock (playback time) at HZ (default 40, as rosbag2);
  the recorded /clock is then not republished. Without it the recorded /clock is
  replayed like any other topic (what a hardware-in-the-loop replay wants: the exact
  recorded sim-time samples).
- ``--start-paused``: wait for SIGUSR1 (``kill -USR1 PID``) or a line on stdin; SIGUSR1
  also toggles pause while playing.
- Ends after the last message once every reliable subscriber acknowledged (max 10 s).
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time

from nrv_bag.bagio import BagError, BagReader, check, playback_qos, type_hash
from nrv_sim.errors import USER_ERRORS, InputError
from nrv_sim.ros.live_fly import ReplayLive, add_replay_live_options
from nrv_ros.topics import KEEP_ALL_RELIABLE
from nrv_ros import common as rc
from nrv_ros.args import ArgumentParser


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("bag", help="bag directory (metadata.yaml + .mcap) or .mcap file")
    ap.add_argument("--rate", "-r", type=float, default=1.0, help="playback rate factor (default 1)")
    ap.add_argument("--clock", nargs="?", type=float, const=40.0, default=None, metavar="HZ",
                    help="publish /clock at HZ (default 40) from the playback time")
    ap.add_argument("--topics", nargs="+", default=None, metavar="TOPIC", help="replay only these topics")
    ap.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                    help="start S seconds (bag time) after the first message")
    ap.add_argument("--duration", type=float, default=None, metavar="S",
                    help="stop after S seconds of bag time")
    ap.add_argument("--loop", "-l", action="store_true", help="loop until interrupted")
    ap.add_argument("--start-paused", action="store_true",
                    help="wait for SIGUSR1 or a line on stdin before playing")
    ap.add_argument("--wait-subscribers", action="store_true",
                    help="wait (max 30 s) until every publisher (except /clock) has a subscriber before playing")
    ap.add_argument("--quiet", "-q", action="store_true")
    add_replay_live_options(ap)     # --live, --live-port, --live-host


def add_parser(sub) -> argparse.ArgumentParser:
    """Register ``replay`` on an argparse subparsers object (``nrv replay``)."""
    ap = sub.add_parser("replay", help="republish a bag with its recorded timing and QoS",
                        description=__doc__.split("\n\n")[0])
    add_arguments(ap)
    ap.set_defaults(func=cmd_replay)
    return ap


def _import_type(type_name: str, bag):
    from nrv_sim.ros.recorder_node import message_class   # lazy: keeps rclpy off nrv's start-up
    try:
        return message_class(type_name)
    except BagError:
        raise BagError(bag, f"unknown message type {type_name} (build and source its package)") from None


def _check(args) -> None:
    for name in ("rate", "start_offset"):
        v = getattr(args, name)
        if v != v or v in (float("inf"), float("-inf")):
            raise InputError(None, "--" + name.replace("_", "-"), v, "not finite")
    if not 0.01 <= args.rate <= 1000:
        raise InputError(None, "--rate", args.rate, "out of range [0.01, 1000] (x recorded speed)")
    if args.start_offset < 0:
        raise InputError(None, "--start-offset", args.start_offset, "must be >= 0")
    if args.clock is not None and not 1 <= args.clock <= 1000:
        raise InputError(None, "--clock", args.clock, "out of range [1, 1000] Hz")
    if args.duration is not None and not (args.duration > 0 and args.duration != float("inf")):
        raise InputError(None, "--duration", args.duration, "must be a finite number > 0 s")


def cmd_replay(args) -> int:
    _check(args)
    reader = BagReader(args.bag)
    if args.start_offset * 1e9 > reader.duration_ns:
        raise InputError(None, "--start-offset", args.start_offset,
                         f"beyond the end of the bag (it lasts {reader.duration_ns / 1e9:g} s)")
    damage = [p for p in check(args.bag).problems if "corrupt" in p or "unreadable (" in p]
    if damage:      # refuse before any node starts (nrv check shows the same lines)
        raise BagError(args.bag, "damaged bag: " + "; ".join(damage)[:300] + " (`nrv salvage` recovers the rest)")
    if any(t.startswith("nrv_msgs/") for t in reader.types.values()):
        rc.default_ros_env()
        rc.ensure_overlay()      # the project's message types: re-exec with the workspace environment
    topics = list(reader.topics)
    if args.topics:
        missing = [t for t in args.topics if t not in reader.topics]
        if missing:
            raise BagError(args.bag, f"no topic {', '.join(missing)} in the bag "
                                     f"(has {', '.join(reader.topics)})")
        topics = [t for t in topics if t in args.topics]
    if args.clock is not None:
        topics = [t for t in topics if t != "/clock"]
    if not topics and args.clock is None:
        raise BagError(args.bag, "nothing to replay (no topics)")
    classes = {t: _import_type(reader.types[t], args.bag) for t in topics}
    for t in topics:     # recorded with an older definition (e.g. TimerSettings before run_id): say so
        rec, here = reader.type_hashes.get(t, ""), type_hash(reader.types[t])
        if rec and here and rec != here:
            print(f"nrv replay: warning: {t} was recorded with another definition of {reader.types[t]} "
                  f"(type hash {rec[7:19]}..., here {here[7:19]}...): replayed as recorded, which subscribers "
                  "built with the current definition cannot decode", file=sys.stderr, flush=True)
    live = None
    if getattr(args, "live", False):
        live = ReplayLive(args, reader, topics)   # bad/in-use port: one line, exit 2

    import rclpy  # lazy: keeps rclpy off start-up
    from rclpy.signals import SignalHandlerOptions  # lazy: keeps rclpy off start-up

    rc.rclpy_init(signal_handler_options=SignalHandlerOptions.NO)   # DDS on loopback (docs/ros.md)
    stop = threading.Event()
    paused = threading.Event()
    if args.start_paused:
        paused.set()

    def on_stop(_s, _f):
        stop.set()

    def on_usr1(_s, _f):
        if paused.is_set():
            paused.clear()
        else:
            paused.set()

    # our handlers to the process's end (never restored: a signal while the node is destroyed is
    # noted, then ignored: rc.ignore_late_signals)
    for s, h in ((signal.SIGINT, on_stop), (signal.SIGTERM, on_stop), (signal.SIGUSR1, on_usr1)):
        signal.signal(s, h)
    node = rclpy.create_node("nrv_replay")
    sent = {t: 0 for t in topics}
    try:
        pubs = {t: node.create_publisher(classes[t], t, rc.rclpy_qos(playback_qos(reader.qos[t])))
                for t in topics}
        clock_pub = None
        if args.clock is not None:
            from rosgraph_msgs.msg import Clock  # lazy: keeps rclpy off start-up
            clock_pub = node.create_publisher(Clock, "/clock", rc.rclpy_qos(KEEP_ALL_RELIABLE))
        if args.wait_subscribers:
            t0 = time.monotonic()
            while (not stop.is_set() and time.monotonic() - t0 < 30.0
                   and any(p.get_subscription_count() < 1 for t, p in pubs.items()
                           if t != "/clock")):
                time.sleep(0.02)
            time.sleep(0.3)  # let the matched readers finish discovery of each other
        if args.start_paused:
            if not args.quiet:
                print(f"replay: paused; kill -USR1 {os.getpid()} or press Enter to play", flush=True)
            if sys.stdin is not None and sys.stdin.isatty():
                threading.Thread(target=lambda: (sys.stdin.readline(), paused.clear()),
                                 daemon=True).start()
            while paused.is_set() and not stop.is_set():
                time.sleep(0.02)
        if reader.start_ns is None:
            raise BagError(args.bag, "the bag holds no messages")
        begin = reader.start_ns + int(round(args.start_offset * 1e9))
        end = None if args.duration is None else begin + int(round(args.duration * 1e9))
        if not args.quiet:
            print(f"replay: {reader.path} ({', '.join(topics)}) at rate {args.rate:g}", flush=True)
        while not stop.is_set():
            if live:
                live.new_loop()
            _play_once(reader, topics, pubs, clock_pub, begin, end, args, stop, paused, sent, live)
            if not args.loop:
                break
        from rclpy.duration import Duration  # lazy: keeps rclpy off start-up
        for p in pubs.values():
            p.wait_for_all_acked(Duration(seconds=10))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        if live:
            live.close(drain=not stop.is_set())
        rc.ignore_late_signals()
    if not args.quiet:
        for t, n in sent.items():
            print(f"replay: {t}: {n}", flush=True)
    return 0


def _play_once(reader, topics, pubs, clock_pub, begin, end, args, stop, paused, sent, live=None) -> None:
    rate = args.rate
    clock_dt = None if clock_pub is None else 1.0 / args.clock
    from rosgraph_msgs.msg import Clock  # lazy: keeps rclpy off start-up
    wall0 = time.monotonic()
    pause_total = 0.0
    next_clock = wall0

    def bag_time_at(wall):  # playback time [ns] at a wall instant
        return begin + int((wall - wall0 - pause_total) * rate * 1e9)

    def publish_clock(now):
        c = Clock()
        t = bag_time_at(now)
        c.clock.sec, c.clock.nanosec = divmod(t, 1_000_000_000)
        clock_pub.publish(c)
        if live:
            live.publish_clock(c, t)

    for topic, log_ns, data in reader.messages(topics=topics, start_ns=begin, end_ns=end):
        target = wall0 + pause_total + (log_ns - begin) / 1e9 / rate
        while True:
            if stop.is_set():
                return
            if paused.is_set():
                p0 = time.monotonic()
                while paused.is_set() and not stop.is_set():
                    time.sleep(0.01)
                pause_total += time.monotonic() - p0
                target = wall0 + pause_total + (log_ns - begin) / 1e9 / rate
            now = time.monotonic()
            if clock_pub is not None and now >= next_clock:
                publish_clock(now)
                next_clock += clock_dt
                continue
            wake = target if clock_pub is None else min(target, next_clock)
            d = wake - now
            if d <= 0:
                break
            time.sleep(d if d < 0.05 else 0.05)
        pubs[topic].publish(data)
        if live:
            live.publish(topic, data, log_ns)
        sent[topic] += 1
    if clock_pub is not None and not stop.is_set():
        publish_clock(time.monotonic())


def main(argv=None) -> int:
    ap = ArgumentParser(prog="nrv replay", description=__doc__.split("\n\n")[0])
    add_arguments(ap)
    args = ap.parse_args(argv)
    try:
        return cmd_replay(args)
    except USER_ERRORS as err:
        print(f"nrv replay: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
