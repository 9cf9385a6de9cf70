"""``nrv fly --live``: start the live node (nrv_sim/live_node.py) with the flight.

When the flight is recorded (the default), the live node serves what the recorder writes: it is
started with ``--from-recorder SOCKET`` and joins no ROS graph, and the recorder is started with
``--live-tee SOCKET`` (:mod:`nrv_sim.ros.live_tee`). The flight's processes then do no more DDS
work than without the live view. With ``--no-record`` the live node subscribes over DDS itself.

The flight never depends on it:
- it is started first and waited for (at most ``READY_TIMEOUT_S``). Recording, it is waited for
  before the recorder starts; over DDS, before the simulator starts (while the timer, design and
  recorder nodes start), so that it is subscribed before the first state. Then the simulator
  counts it among the vehicle-state subscribers it waits for at the start (otherwise the
  timer + live node could satisfy a count meant for timer + recorder). A live node that does
  not come up in time, or dies before that, is left out: the flight goes on without it.
- the recorder's tee never blocks (non-blocking sends; stream messages dropped, counted, when the
  live node falls 16 MiB behind); over DDS it subscribes best effort to the high-rate streams, so
  neither a slow nor a dead live node can fill the simulator's reliable writer history;
- ``nrv fly`` does not watch it during the flight: its death is reported (``ros.live`` in the
  summary, a line on stderr) and the flight goes on; the exit status is the flight's.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from nrv_sim.ros.live_server import (DEFAULT_HOST, DEFAULT_PORT, LiveServer, check_endpoint, is_loopback,
                                     latched_depth, read_status)
from nrv_sim.errors import InputError
from nrv_sim.ros.live_tee import socket_path

READY_TIMEOUT_S = 20.0


def add_live_options(ap) -> None:
    g = ap.add_argument_group("live view (Foxglove WebSocket)")
    g.add_argument("--live", action="store_true",
                   help=f"serve every topic + /clock to Foxglove while flying (ws://{DEFAULT_HOST}:{DEFAULT_PORT})")
    g.add_argument("--live-port", default=str(DEFAULT_PORT), help=f"port of the live server (default {DEFAULT_PORT})")
    g.add_argument("--live-host", default=DEFAULT_HOST,
                   help=f"address of the live server (default {DEFAULT_HOST}; loopback unless you say otherwise)")
    g.add_argument("--live-wait-client", type=float, default=0.0, metavar="S",
                   help="wait up to S s before the flight starts until a Foxglove client has subscribed to every "
                        "channel (default 0: do not wait)")


class LiveLauncher:
    """What nrv fly does for --live (None-like when --live is not given)."""

    def __init__(self, host: str, port: int, wait_client_s: float):
        self.host, self.port, self.wait_client_s = host, port, wait_client_s
        self.status_path: Path | None = None
        self.tee_path: Path | None = None
        self.ready = False
        self.url = None

    @classmethod
    def from_args(cls, args) -> "LiveLauncher | None":
        if not getattr(args, "live", False):
            return None
        host, port = check_endpoint(args.live_host, args.live_port)
        if not args.live_wait_client >= 0:
            raise InputError(None, "--live-wait-client", args.live_wait_client, "must be >= 0")
        return cls(host, port, float(args.live_wait_client))

    def __bool__(self) -> bool:
        return True

    def argv(self, py: str, log_dir: Path, tee: bool = False) -> list[str]:
        """The live node's command line; ``tee``: fed by the recorder (``tee_path``)."""
        self.status_path = Path(log_dir) / "live_status.json"
        self.tee_path = socket_path(log_dir) if tee else None
        return [py, "-m", "nrv_sim.ros.live_node", "--host", self.host, "--port", str(self.port),
                "--status-file", str(self.status_path),
                *(["--from-recorder", str(self.tee_path)] if tee else [])]

    def wait_ready(self, proc, argv: list[str]) -> None:
        """Wait (bounded) until the live node serves (over DDS: and is subscribed). Fed by the
        recorder: give the recorder's command line (``argv``) the tee. Over DDS: count it among
        the simulator's start subscribers (``argv`` = the simulator's). Optionally wait for a
        Foxglove client."""
        t0 = time.monotonic()
        st = None
        while time.monotonic() - t0 < READY_TIMEOUT_S:
            if proc.poll() is not None:
                break
            st = read_status(self.status_path)
            if st and st.get("ready"):
                break
            time.sleep(0.05)
        if not (st and st.get("ready")) or proc.poll() is not None:
            why = f"exited with {proc.poll()}" if proc.poll() is not None else f"not ready after {READY_TIMEOUT_S:g} s"
            print(f"nrv fly: the live server {why}: flying without it\n{proc.tail(5)}", file=sys.stderr, flush=True)
            return
        self.ready, self.url = True, st["url"]
        if self.tee_path is not None:       # argv: the recorder's
            argv += ["--live-tee", str(self.tee_path)]
        elif "--wait-for-subscribers" in argv:  # argv: the simulator's
            i = argv.index("--wait-for-subscribers")
            argv[i + 1] = str(int(argv[i + 1]) + 1)
        else:     # the sim's default: the timer (+ the recorder when it waits for its handshake)
            argv += ["--wait-for-subscribers", str((2 if "--wait-for-recorder" in argv else 1) + 1)]
        note = "" if is_loopback(self.host) else " (not loopback: reachable from the network)"
        print(f"nrv fly: live view on {self.url}{note} (Foxglove: open connection, Foxglove WebSocket)",
              file=sys.stderr, flush=True)
        if self.wait_client_s > 0:
            want = set(st.get("channels") or [])
            print(f"nrv fly: waiting up to {self.wait_client_s:g} s for a Foxglove client on {self.url}",
                  file=sys.stderr, flush=True)
            t1 = time.monotonic()
            while time.monotonic() - t1 < self.wait_client_s and proc.poll() is None:
                st = read_status(self.status_path) or {}
                if want and want <= set(st.get("subscribed") or []):
                    break
                time.sleep(0.05)
            else:
                print("nrv fly: no Foxglove client subscribed: flying anyway", file=sys.stderr, flush=True)

    def report(self, proc) -> dict:
        out = {"url": self.url, "served": self.ready, "feed": "recorder" if self.tee_path is not None else "dds"}
        if proc is not None:
            rc = proc.p.returncode
            st = read_status(self.status_path) if self.status_path else None
            out["exit_code"] = rc
            # stopped by nrv fly at the end: 0; anything else is the live server's own death
            out["died_during_flight"] = bool(self.ready and rc not in (0, None))
            if st:
                out["clients_seen"] = st.get("clients_seen")
            if out["died_during_flight"]:
                print(f"nrv fly: the live server died during the flight (exit {rc}); the flight went on without it",
                      file=sys.stderr, flush=True)
        return out


# ----------------------------------------------------------------------------- nrv replay --live
REPLAY_DRAIN_S = 1.0   # keep serving this long after the last message (clients empty their queues)


def add_replay_live_options(ap) -> None:
    g = ap.add_argument_group("live view (Foxglove WebSocket)")
    g.add_argument("--live", action="store_true",
                   help=f"also stream the bag to Foxglove with the same timing (ws://{DEFAULT_HOST}:{DEFAULT_PORT})")
    g.add_argument("--live-port", default=str(DEFAULT_PORT), help=f"port of the live server (default {DEFAULT_PORT})")
    g.add_argument("--live-host", default=DEFAULT_HOST,
                   help=f"address of the live server (default {DEFAULT_HOST}; loopback unless you say otherwise)")


class ReplayLive:
    """The live server of ``nrv replay --live``: one channel per replayed topic with the schema
    text stored in the bag, fed the recorded bytes at their playback instants."""

    def __init__(self, args, reader, topics: list[str]):
        from nrv_bag.bagio import playback_qos   # lazy: keeps mcap off nrv fly's start-up
        host, port = check_endpoint(args.live_host, args.live_port)
        self.server = LiveServer(host, port, name=f"nrv live (replay {Path(str(reader.path)).name})", start=False)
        for t in topics:
            info = reader.topic_info[t]
            q = playback_qos(reader.qos[t])
            self.server.add_topic(t, info.type, info.definition or None,
                                  metadata={"topic_type_hash": info.type_hash} if info.type_hash else None,
                                  latched_depth=latched_depth(q))
        if getattr(args, "clock", None) is not None and not self.server.has_topic("/clock"):
            info = reader.topic_info.get("/clock")
            self.server.add_topic("/clock", "rosgraph_msgs/msg/Clock", info.definition if info else None)
        self.server.start()   # after the channels (see LiveServer.start)
        self.loops = 0
        if not args.quiet:
            print(f"replay: live view on {self.server.url}", flush=True)

    def publish(self, topic: str, data: bytes, log_ns: int) -> None:
        self.server.publish(topic, data, log_ns)
        if topic == "/clock":
            self.server.broadcast_time(log_ns)

    def publish_clock(self, clock_msg, ns: int) -> None:
        from rclpy.serialization import serialize_message  # lazy: keeps rclpy off start-up
        self.publish("/clock", serialize_message(clock_msg), ns)

    def new_loop(self) -> None:
        """--loop: time jumps back, so tell the clients to start over."""
        self.loops += 1
        if self.loops > 1:
            self.server.server.clear_session()

    def close(self, drain: bool = True) -> None:
        if drain:
            time.sleep(REPLAY_DRAIN_S)
        self.server.stop(timeout_s=2.0)
