"""Shared ROS 2 helpers for the NRV nodes: QoS profiles of the contract, topic names,
argument handling, heartbeats, and the environment for child processes.

The QoS profiles and topic names here ARE the contract of docs/ros_interfaces.md; every node
imports them from this module so the publisher and subscriber sides always agree.

Importing this module does not import rclpy (so ``--help`` works without a ROS environment);
the QoS helpers import it lazily.
"""
from __future__ import annotations

import math
import os
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
WS_INSTALL = REPO / "ros2_ws" / "install"

# --- topic / service names (all absolute) ---------------------------------------------------
T_CLOCK = "/clock"
T_STATE = "/nrv/vehicle_state"
T_EVENT = "/nrv/flight_event"
T_SUMMARY = "/nrv/flight_summary"
T_STATUS = "/nrv/timer_status"
T_COMMAND = "/nrv/timer_command"
T_SETTINGS = "/nrv/timer_settings"
T_HEARTBEAT = "/nrv/heartbeat/"          # + node name
S_LOAD = "/nrv/load_timer_settings"

HEARTBEAT_PERIOD_S = 0.5                 # 2 Hz wall
HEARTBEAT_TIMEOUT_S = 1.25               # a node is considered gone after this much silence (wall)


# --- the topic table: names, types, QoS (one source) --------------------------------------------
# QoS as data, in the form rosbag2's metadata (and nrv_bag.bagio.qos_profile) uses; the rclpy
# profiles of the nodes are built from the same dicts (rclpy_qos), so the publishers, the
# subscribers, the recorder's subscriptions and the bag metadata cannot disagree.
QOS_STREAM = {"history": "keep_all", "depth": 0, "reliability": "reliable", "durability": "volatile"}
QOS_HEARTBEAT = {"history": "keep_last", "depth": 1, "reliability": "best_effort", "durability": "volatile"}


def latched(depth: int) -> dict:
    """reliable, transient_local, keep_last(depth) as a QoS dict."""
    return {"history": "keep_last", "depth": int(depth), "reliability": "reliable", "durability": "transient_local"}


#: topic -> (type, QoS dict, stamped in sim time: first field a builtin_interfaces/Time)
TOPICS: dict[str, tuple[str, dict, bool]] = {
    T_CLOCK: ("rosgraph_msgs/msg/Clock", QOS_STREAM, True),
    T_STATE: ("nrv_msgs/msg/VehicleState", QOS_STREAM, True),
    T_EVENT: ("nrv_msgs/msg/FlightEvent", latched(100), True),
    T_SUMMARY: ("nrv_msgs/msg/FlightSummary", latched(1), True),
    T_STATUS: ("nrv_msgs/msg/TimerStatus", latched(1), True),
    T_COMMAND: ("nrv_msgs/msg/TimerCommand", latched(10), True),
    T_SETTINGS: ("nrv_msgs/msg/TimerSettings", latched(1), False),
}
HEARTBEAT_TYPE = "std_msgs/msg/Header"
QOS_DEPTH = {t: q["depth"] for t, (_typ, q, _st) in TOPICS.items() if q["history"] == "keep_last"}


def rclpy_qos(q: dict):
    """The rclpy QoSProfile of a QoS dict (keep_all/keep_last, depth, reliability, durability)."""
    # lazy: keeps rclpy off start-up
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    keep_all = q.get("history") == "keep_all"
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST,
        depth=max(1, int(q.get("depth", 10) or 1)),
        reliability=(ReliabilityPolicy.BEST_EFFORT if q.get("reliability") == "best_effort"
                     else ReliabilityPolicy.RELIABLE),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if q.get("durability") == "transient_local"
                    else DurabilityPolicy.VOLATILE))


def qos(topic: str):
    """The contract's rclpy QoS profile of a topic of :data:`TOPICS` (or a heartbeat topic)."""
    if topic.startswith(T_HEARTBEAT):
        return rclpy_qos(QOS_HEARTBEAT)
    return rclpy_qos(TOPICS[topic][1])


def qos_stream():
    """reliable, volatile, keep_all (/clock, /nrv/vehicle_state)."""
    return rclpy_qos(QOS_STREAM)


def qos_latched(depth: int = 1):
    """reliable, transient_local, keep_last(depth) (status, summary, settings, events, commands)."""
    return rclpy_qos(latched(depth))


def qos_heartbeat():
    """best effort, volatile, keep_last 1."""
    return rclpy_qos(QOS_HEARTBEAT)


# --- time ---------------------------------------------------------------------------------------
def stamp_of(t_s: float):
    """builtin_interfaces/Time for a sim time in seconds (exact to the nanosecond)."""
    from builtin_interfaces.msg import Time  # lazy: keeps rclpy off start-up
    ns = int(round(float(t_s) * 1e9)) if math.isfinite(t_s) else 0
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


# --- arguments ----------------------------------------------------------------------------------
def split_ros_args(argv=None):
    """(user args, full argv for rclpy.init): argparse sees only the non-ROS arguments.

    Everything after ``--ros-args`` (ROS 2 convention) goes to rclpy; ``--help`` therefore works
    before rclpy is initialised.
    """
    argv = list(sys.argv if argv is None else argv)
    try:
        from rclpy.utilities import remove_ros_args  # lazy: keeps rclpy off start-up
        user = remove_ros_args(args=argv)
    except Exception:  # noqa: BLE001 - rclpy missing: argparse will still handle --help
        user = argv[: argv.index("--ros-args")] if "--ros-args" in argv else argv
    return list(user[1:]), argv


DDS_DIR = REPO / "nrv_sim" / "data" / "dds"
DDS_PROFILE = DDS_DIR / "fastdds_nrv.xml"            # loopback only (the default)
DDS_PROFILE_LAN = DDS_DIR / "fastdds_nrv_lan.xml"    # the user left loopback: Fast DDS's transports, 2 s lease
DDS_PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"   # the variable Fast DDS 2.14 (Jazzy) reads
RANGE_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"


def _same_file(a, b) -> bool:
    try:
        return Path(a).resolve() == Path(b).resolve()
    except (OSError, RuntimeError, TypeError):
        return False


def _project_profile(path) -> bool:
    """``path`` is one of the project's own profiles (a default, not the user's choice)."""
    return bool(path) and (_same_file(path, DDS_PROFILE) or _same_file(path, DDS_PROFILE_LAN))


def on_loopback(env) -> bool:
    """The DDS settings of ``env`` keep discovery on this machine (LOCALHOST, no static peers)."""
    return env.get(RANGE_ENV, "LOCALHOST") == "LOCALHOST" and not env.get("ROS_STATIC_PEERS")


def dds_defaults(env) -> None:
    """The project's DDS defaults, unless the user chose otherwise: discovery on loopback
    (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and the Fast DDS participant profile
    ``nrv_sim/data/dds/fastdds_nrv.xml`` (every socket bound to 127.0.0.1; a dead participant
    dropped after 2 s instead of Fast DDS's 20 s, so a killed subscriber never blocks a
    reliable publisher for long). A user who leaves loopback (another range, ROS_STATIC_PEERS)
    gets ``fastdds_nrv_lan.xml`` (Fast DDS's transports, the same lease); a profile file of the
    user's own (FASTRTPS_DEFAULT_PROFILES_FILE) is kept as it is."""
    env.setdefault(RANGE_ENV, "LOCALHOST")
    current = env.get(DDS_PROFILE_ENV)
    if current and not _project_profile(current):
        return
    want = DDS_PROFILE if on_loopback(env) else DDS_PROFILE_LAN
    if want.is_file():
        env[DDS_PROFILE_ENV] = str(want)


def default_ros_env() -> None:
    """Set the project's DDS defaults in this process (before rclpy.init): :func:`dds_defaults`."""
    dds_defaults(os.environ)


def rmw_range_for(env) -> str:
    """The discovery range to hand rmw_fastrtps_cpp: LOCALHOST with the project's loopback
    profile in effect -> SYSTEM_DEFAULT, because the profile already is LOCALHOST (unicast
    127.0.0.1, no multicast, initial peer 127.0.0.1) with every socket bound to 127.0.0.1, while
    rmw_fastrtps_cpp 8.4's own LOCALHOST mode adds a second UDPv4 transport without an
    allow-list (sockets bound to 0.0.0.0 and to every interface address). Else the range as set."""
    rng = env.get(RANGE_ENV, "LOCALHOST")
    if on_loopback(env) and _same_file(env.get(DDS_PROFILE_ENV, ""), DDS_PROFILE):
        return "SYSTEM_DEFAULT"
    return rng


def rclpy_init(**kw):
    """``rclpy.init(**kw)`` with the project's DDS defaults (:func:`default_ros_env`) and the
    discovery range of :func:`rmw_range_for`; the process environment is given back unchanged
    after the init (rcl reads the range once, there), so children still see LOCALHOST."""
    import rclpy  # lazy: keeps rclpy off start-up
    default_ros_env()
    before = os.environ.get(RANGE_ENV)
    os.environ[RANGE_ENV] = rmw_range_for(os.environ)
    try:
        rclpy.init(**kw)
    finally:
        if before is None:
            os.environ.pop(RANGE_ENV, None)
        else:
            os.environ[RANGE_ENV] = before


# --- child processes (nrv fly) -------------------------------------------------------------------
def _prepend(env: dict, var: str, *dirs) -> None:
    cur = [p for p in env.get(var, "").split(os.pathsep) if p]
    new = [str(d) for d in dirs if str(d) not in cur]
    env[var] = os.pathsep.join(new + cur)


def project_env(base: dict | None = None) -> dict:
    """Environment for the node processes: what ``. scripts/env.sh`` gives, without a shell.

    The venv (sys.prefix) is the ROS underlay (AMENT_PREFIX_PATH/CMAKE_PREFIX_PATH); the
    workspace overlay ros2_ws/install adds its packages to AMENT_PREFIX_PATH, PYTHONPATH
    (site-packages of each package; nrv_msgs' generated Python code) and LD_LIBRARY_PATH
    (nrv_msgs' typesupport libraries), which is what sourcing install/setup.bash does.
    The repository root goes first on PYTHONPATH (the import root).
    """
    env = dict(os.environ if base is None else base)
    venv = sys.prefix
    env["VIRTUAL_ENV"] = venv
    _prepend(env, "PATH", Path(venv) / "bin")
    _prepend(env, "AMENT_PREFIX_PATH", venv)
    _prepend(env, "CMAKE_PREFIX_PATH", venv)
    dds_defaults(env)
    env.pop("PYTHONHOME", None)
    py = f"python{sys.version_info.major}.{sys.version_info.minor}"
    pkgs, sps, libs = [], [], []
    if WS_INSTALL.is_dir():
        for pkg in sorted(p for p in WS_INSTALL.iterdir() if p.is_dir()):
            if not (pkg / "share" / "ament_index").is_dir() and not (pkg / "share" / pkg.name).is_dir():
                continue
            pkgs.append(pkg)
            for sp in (pkg / "lib" / py / "site-packages", pkg / "local" / "lib" / py / "dist-packages"):
                if sp.is_dir():
                    sps.append(sp)
            if (pkg / "lib").is_dir():
                libs.append(pkg / "lib")
    if pkgs:
        _prepend(env, "AMENT_PREFIX_PATH", *pkgs)
        _prepend(env, "CMAKE_PREFIX_PATH", *pkgs)
        env["COLCON_PREFIX_PATH"] = str(WS_INSTALL)
    _prepend(env, "PYTHONPATH", REPO, *sps)
    if libs:
        _prepend(env, "LD_LIBRARY_PATH", *libs)
    return env


def workspace_built() -> bool:
    return (WS_INSTALL / "nrv_msgs").is_dir()


def invoked_module(default: str = "nrv.cli") -> str:
    """The module this process runs as (``python -m X`` -> X); a console script (``nrv``) -> default."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    return spec.name if spec is not None and spec.name else default


def ensure_overlay(module: str | None = None) -> None:
    """Make nrv_msgs importable in this process when the workspace overlay was not sourced.

    ``python -m <module>`` (or ``nrv ...``) from the plain venv: nrv_msgs' typesupport libraries
    need LD_LIBRARY_PATH, which cannot change for a running process, so re-execute once with
    :func:`project_env` (the environment ``nrv fly`` gives its children). ``module`` defaults to
    the module this process was started as.
    """
    module = module or invoked_module()
    try:
        # lazy: keeps rclpy off start-up
        import nrv_msgs.msg  # noqa: F401
        return
    except ImportError:
        if os.environ.get("NRV_OVERLAY_REEXEC") or not workspace_built():
            raise SystemExit(f"{module}: cannot import nrv_msgs: build the workspace first (make setup) "
                             "or source ros2_ws/install/setup.bash")
    env = project_env()
    env["NRV_OVERLAY_REEXEC"] = "1"
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, [sys.executable, "-m", module] + sys.argv[1:], env)


# --- run identity ----------------------------------------------------------------------------------
RUN_ID_ENV = "NRV_RUN_ID"        # set by `nrv fly` for its children (the run name + its pid)
RUN_ID_TAG = "run_id="           # header.frame_id of every stamped NRV message, a heartbeat token


def env_run_id() -> str:
    """This process's run id from the environment ('' when none was given)."""
    return os.environ.get(RUN_ID_ENV, "").strip()


def run_tag(run_id: str) -> str:
    """The frame_id / heartbeat token that carries a run id ('' for no id)."""
    return f"{RUN_ID_TAG}{run_id}" if run_id else ""


def run_of(frame_id: str) -> str:
    """The run id a header.frame_id (or heartbeat frame_id) carries; '' = untagged."""
    for part in (frame_id or "").split():
        if part.startswith(RUN_ID_TAG):
            return part[len(RUN_ID_TAG):]
    return ""


class RunGuard:
    """Refuses messages of another run: a message whose frame_id carries a run id other than
    this node's is not acted on, and the node says so in one warning line per foreign run id.
    Untagged messages (no ``run_id=``: hand-made tools, older nodes) are accepted.
    ``adopt``: a node without a run id of its own takes the first one it meets (the timer
    follows the first simulator it hears) and refuses every other from then on."""

    def __init__(self, node, run_id: str = "", adopt: bool = False):
        self.node = node
        self.run_id = "_".join((run_id or "").split())    # one token (a run name may hold spaces)
        self.adopt = adopt
        self.refused: dict[str, int] = {}

    def tag(self) -> str:
        return run_tag(self.run_id)

    def foreign(self, frame_id: str, what: str) -> bool:
        """True when the message (its header.frame_id) belongs to another run: refuse it."""
        return self.foreign_run(run_of(frame_id), what)

    def foreign_run(self, run_id: str, what: str, log: bool = True) -> bool:
        """True when a message that carries the bare run id ``run_id`` (a ``run_id`` field, e.g.
        nrv_msgs/TimerSettings; '' = untagged) belongs to another run: refuse it. Adoption and
        the count per foreign run as :meth:`foreign`; ``log=False``: the caller says so itself."""
        other = "_".join((run_id or "").split())
        if not other or other == self.run_id:
            return False
        if not self.run_id and self.adopt:
            self.run_id = other
            self.node.get_logger().info(f"run id {other!r} adopted from the first {what}")
            return False
        if not self.run_id:
            return False
        n = self.refused.get(other, 0)
        self.refused[other] = n + 1
        if n == 0 and log:
            self.node.get_logger().warning(
                f"REFUSED {what} of another run: run_id {other!r} (this run: {self.run_id!r}); not acted on, "
                f"nor any further message of that run (two runs on ROS_DOMAIN_ID "
                f"{os.environ.get('ROS_DOMAIN_ID', '0')}: give each its own)")
        return True


#: how long a node waits after its goodbye before its DDS entities go (Heartbeat.goodbye)
GOODBYE_LINGER_S = 0.1


class Heartbeat:
    """2 Hz wall-clock heartbeat publisher on /nrv/heartbeat/<name> plus a watcher of others'.

    frame_id = ``<name>#<n>[ <info>][ run_id=<id>]``; a node that stops cleanly sends
    ``<name>#<n> exit[ run_id=<id>]`` (:meth:`goodbye`), so its watchers can tell a clean exit
    from a death (silence). A beat of another run (:class:`RunGuard`) is refused: a node of the
    same name in another run is no sign of life of this run's node.
    A watcher judges silence only while it is itself being scheduled: when its own beat timer
    was held up (a blocking publish, CPU starvation), the ages are not trusted again until a
    full heartbeat period has passed (:meth:`silent`), so a busy watcher never mistakes its
    own stall for a dead peer.
    """

    def __init__(self, node, name: str, info=None, guard: RunGuard | None = None):
        import time
        from rclpy.clock import Clock, ClockType  # lazy: keeps rclpy off start-up
        from std_msgs.msg import Header  # lazy: keeps rclpy off start-up
        self._Header = Header
        self.node = node
        self.name = name
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.pub = node.create_publisher(Header, T_HEARTBEAT + name, qos_heartbeat())
        self.timer = node.create_timer(HEARTBEAT_PERIOD_S, self.beat, clock=self._wall)
        self.last_seen: dict[str, float] = {}
        self.first_seen: dict[str, float] = {}
        self.last_info: dict[str, str] = {}
        self.left: set[str] = set()        # peers that said goodbye
        self.seq = 0
        self.info = info   # callable -> str appended to frame_id (e.g. the timer's "seq=<last input>")
        self.guard = guard if guard is not None else RunGuard(node, env_run_id())   # run_id token; foreign beats ignored
        self._last_beat = time.monotonic()
        self.trust_from = 0.0
        self._stalls: list[tuple[float, float]] = []     # (wall, gap) of own beats held up
        self._declined: dict[str, float] = {}            # peer -> wall when its silence was first not judged
        self.publish_max_s = 0.0                         # the longest own beat publish (a DDS hold-up)
        self.after_beat = None                           # called after each own beat (a stall watchdog)
        self.max_gap_s = 0.0                             # the longest time between two own beats

    def beat(self):
        import time
        now = time.monotonic()
        gap = now - self._last_beat
        self.max_gap_s = max(self.max_gap_s, gap)
        if gap > 2 * HEARTBEAT_PERIOD_S:
            self.trust_from = now + HEARTBEAT_PERIOD_S + 0.1
            self._stalls = [x for x in self._stalls if now - x[0] < 10.0][-7:] + [(now, gap)]
        self._last_beat = now
        self.seq += 1
        fid = self._frame_id(self.info() if self.info else "")
        self.pub.publish(self._Header(stamp=self.node.get_clock().now().to_msg(), frame_id=fid))
        self.publish_max_s = max(self.publish_max_s, time.monotonic() - now)
        if self.after_beat is not None:
            self.after_beat()

    def _frame_id(self, info: str) -> str:
        """``<name>#<n>[ <info>][ run_id=<id>]``."""
        return " ".join(p for p in (f"{self.name}#{self.seq}", info, self.guard.tag()) if p)

    def goodbye(self, linger_s: float = GOODBYE_LINGER_S):
        """Tell the watchers that this node stops on purpose (best effort, sent 3 times), then wait
        ``linger_s`` so that they can take it: a watcher's reader drops the samples of a writer
        that goes away before they were taken. Measured: destroyed at once after the goodbye, the
        timer node's goodbye was lost in 2-4 of 15 stops (tests/test_node_stop.py)."""
        import time
        try:
            for _ in range(3):
                self.seq += 1
                self.pub.publish(self._Header(stamp=self.node.get_clock().now().to_msg(),
                                              frame_id=self._frame_id("exit")))
        except Exception:  # noqa: BLE001 - the context may already be shut down
            return
        time.sleep(linger_s)

    def watch(self, other: str, callback=None):
        import time

        def cb(msg, other=other):
            if self.guard.foreign(msg.frame_id, f"heartbeat of {other!r}"):
                return          # another run's node of that name: not a sign of life of ours
            now = time.monotonic()
            self.last_seen[other] = now
            self.first_seen.setdefault(other, now)
            info = msg.frame_id.split(" ", 1)[1] if " " in msg.frame_id else ""
            self.last_info[other] = info
            if "exit" in info.split():
                self.left.add(other)
            if callback:
                callback(other, msg)
        return self.node.create_subscription(self._Header, T_HEARTBEAT + other, cb, qos_heartbeat())

    def own_stall_s(self, window_s: float = 5.0) -> float:
        """The longest time this node's own heartbeat was held up (beyond two periods) within the
        last ``window_s`` of wall time, the current overdue beat included (0: none): what kept
        :meth:`silent` from judging (a diagnostic for a late detection)."""
        import time
        now = time.monotonic()
        gaps = [g for (w, g) in self._stalls if now - w < window_s]
        overdue = now - self._last_beat
        if overdue > 2 * HEARTBEAT_PERIOD_S:
            gaps.append(overdue)
        return max(gaps, default=0.0)

    def age_s(self, other: str) -> float:
        import time
        t = self.last_seen.get(other)
        return math.inf if t is None else time.monotonic() - t

    def silent(self, other: str, timeout_s: float = HEARTBEAT_TIMEOUT_S) -> bool:
        """``other`` was seen, did not say goodbye, and has been silent for more than
        ``timeout_s`` while this node was being scheduled (see the class doc).

        A caller on another thread than the executor (the simulator's worker) can get here right
        after a stall, before the executor has run this node's beat (which notes the stall) or
        taken the beats queued meanwhile: an own beat that is overdue means the same stall, so
        the ages are not judged then either."""
        import time
        if other not in self.last_seen or other in self.left:
            return False
        now = time.monotonic()
        if self.age_s(other) <= timeout_s:
            self._declined.pop(other, None)
            return False
        if now - self._last_beat > 2 * HEARTBEAT_PERIOD_S or now < self.trust_from:
            self._declined.setdefault(other, now)      # silent, but not judged: this node stalled
            return False
        return True

    def declined_s(self, other: str) -> float:
        """How long ``other``'s silence has been seen but not judged (own stall; 0: never)."""
        import time
        t = self._declined.get(other)
        return 0.0 if t is None else time.monotonic() - t


# --- parameters ---------------------------------------------------------------------------------
class ParameterError(ValueError):
    """A node parameter that cannot be used (one-line message)."""


def coerce_param(name: str, value, typ):
    """A parameter value as the node uses it: what ``ros2 param set`` and launch substitutions
    produce is accepted (an integer for a float, a number for a path, ``true``/``false`` text
    for a bool); anything else raises :class:`ParameterError` (a ValueError; its ``str`` is one line)."""
    if typ is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                pass
    elif typ is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, str):
            try:
                return int(value)
            except ValueError:
                pass
    elif typ is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false"):
            return value.lower() == "true"
    elif typ is str:
        if isinstance(value, (str, int, float)) and not isinstance(value, bool):
            return str(value)
    raise ParameterError(f"parameter {name} = {value!r}: must be a {typ.__name__}")


def declare_parameters(node, spec: dict) -> dict:
    """Declare every parameter of a node up front: ``spec`` = {name: (type, default)}.

    Declared with dynamic typing so that ``-p rate_factor:=1`` (an INTEGER) or a launch
    substitution (a string) is not refused by rclpy's type check; the values are coerced to
    ``type`` here (:func:`coerce_param`). Later ``ros2 param set`` calls are checked the same
    way (a value that cannot be coerced is refused with the reason). Returns {name: value}.
    """
    from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult  # lazy: keeps rclpy off start-up
    out = {}
    for name, (typ, default) in spec.items():
        p = node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True))
        out[name] = coerce_param(name, p.value, typ)

    def check(params):
        for prm in params:
            if prm.name in spec:
                try:
                    coerce_param(prm.name, prm.value, spec[prm.name][0])
                except Exception as e:  # noqa: BLE001 - InputError: the reason goes back to the caller
                    return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)
    node.add_on_set_parameters_callback(check)
    return out


# --- process supervision --------------------------------------------------------------------------
PARENT_ENV = "NRV_PARENT_PID"     # set by `nrv fly` for its children


def die_with_parent() -> None:
    """A node started by ``nrv fly`` (``NRV_PARENT_PID`` in its environment) exits when its
    launcher dies, even by SIGKILL: the kernel sends it SIGTERM (``prctl(PR_SET_PDEATHSIG)``,
    kept across exec); if the launcher is already gone, exit now."""
    ppid = os.environ.get(PARENT_ENV)
    if not ppid or not ppid.isdigit():
        return
    import signal
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)      # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):                   # not Linux: a watchdog thread instead
        import threading
        import time

        def watch():
            while os.getppid() == int(ppid):
                time.sleep(0.5)
            os.kill(os.getpid(), signal.SIGTERM)
        threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()
    if os.getppid() != int(ppid):
        sys.stderr.write(f"{invoked_module()}: the launcher (pid {ppid}) is gone: exiting\n")
        os._exit(143)


# --- stopping: SIGINT / SIGTERM as a flag, never an exception -----------------------------------
#: from the first SIGINT/SIGTERM, a node process that is still alive this long afterwards writes
#: every thread's stack to stderr and exits 1 (faulthandler's watchdog thread: no GIL needed). Below
#: the launchers' SIGKILL (nrv fly: 7 s after the SIGINT; ros2 launch: 15 s), so a shutdown that
#: hangs leaves its stacks in the node's log instead of a silent kill.
SHUTDOWN_DEADLINE_S = 6.0


class _Stop:
    """The process's stop request: the first signal's number (None: running), the callables that
    wake the spinning executors (:func:`spin`), and whether the shutdown deadline is armed."""

    def __init__(self):
        self.signum: int | None = None
        self.wakers: list = []
        self.deadline_armed = False


STOP = _Stop()


def _note_stop(signum: int) -> None:
    """A stop request: note the first signal, arm the shutdown deadline, wake every spin. Takes no
    lock and raises nothing (see :func:`install_stop_handlers`)."""
    if STOP.signum is None:
        STOP.signum = signum
        arm_shutdown_deadline()
    for wake in tuple(STOP.wakers):
        try:
            wake()
        except Exception:  # noqa: BLE001 - a destroyed guard condition: its spin is over
            pass


def _on_stop_signal(signum, _frame) -> None:
    _note_stop(signum)


def install_stop_handlers() -> None:
    """SIGINT and SIGTERM end the node's spin in order, from the main thread, instead of an
    exception raised wherever that thread happens to be.

    - Python's handler (run by the main thread between two bytecodes) only notes the request
      (:data:`STOP`) and wakes the spinning executors: it takes no lock (one the interrupted code
      holds would deadlock) and raises nothing (KeyboardInterrupt at an arbitrary point of rclpy's
      executor or of a with-block can leave its state half-changed: a node then hangs at the
      shutdown; seen in CI, a design node that outlived SIGINT and SIGTERM until SIGKILL).
    - A main thread blocked in ``rcl_wait`` runs no Python handler: the signal's byte in Python's
      wakeup file descriptor wakes a thread of ours, which notes the request and wakes the
      executors (a guard condition), as rclpy's own handlers would, but without shutting the
      context down behind the main thread's back: the node says goodbye, is destroyed and shuts
      rclpy down itself (:func:`teardown`). rclpy is therefore initialised without its signal
      handlers (:func:`init_node_process`)."""
    import signal
    import threading
    r, w = os.pipe()
    os.set_blocking(w, False)
    signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _on_stop_signal)
    stops = {int(signal.SIGINT), int(signal.SIGTERM)}

    def relay():
        while True:
            try:
                data = os.read(r, 64)
            except OSError:
                return
            if not data:
                return
            for b in data:
                if b in stops:
                    _note_stop(b)
    threading.Thread(target=relay, name="nrv-stop-signals", daemon=True).start()


def arm_shutdown_deadline() -> None:
    """Start the :data:`SHUTDOWN_DEADLINE_S` watchdog (once; faulthandler's one watchdog per process,
    so :func:`cancel_stack_dump` leaves it in place from here on)."""
    import faulthandler
    if STOP.deadline_armed:
        return
    try:
        faulthandler.dump_traceback_later(SHUTDOWN_DEADLINE_S, repeat=False, file=sys.stderr, exit=True)
    except (AttributeError, OSError, ValueError):      # stderr without a file descriptor (embedded)
        return
    STOP.deadline_armed = True


def arm_stack_dump(timeout_s: float) -> bool:
    """faulthandler's watchdog for a node's own use (the simulator's stall dump): False, and nothing
    armed, once a stop was requested (the shutdown deadline owns the watchdog then) or when stderr
    has no file descriptor."""
    import faulthandler
    if STOP.signum is not None:
        return False
    try:
        faulthandler.dump_traceback_later(timeout_s, repeat=False, file=sys.stderr)
    except (AttributeError, OSError, ValueError):
        return False
    return True


def cancel_stack_dump() -> None:
    """Cancel what :func:`arm_stack_dump` armed (never the shutdown deadline)."""
    import faulthandler
    if not STOP.deadline_armed:
        faulthandler.cancel_dump_traceback_later()


#: the timeout of each ``spin_once`` of an EventsExecutor (see :func:`make_executor`)
EVENTS_SPIN_S = 0.1


def make_executor(events: bool = True):
    """The executor of a node that takes many messages (the timer, the recorder, the live node):
    rclpy's ``EventsExecutor`` (public, ``rclpy.experimental``), which hands each message to its
    callback from C++ (measured here: ~15 us of CPU a message, where the SingleThreadedExecutor
    rebuilds its wait set for every message, ~130-200 us). It supports subscriptions (raw too, and
    ones created while it spins), timers, services, clients and futures, but no guard conditions
    (:func:`spin` wakes it with its ``wake()``). Spin it with ``spin_once(timeout_sec=...)`` only
    (:data:`EVENTS_SPIN_S`): measured with rclpy 7.1.6, its ``spin()`` and a ``spin_once()`` without
    a timeout never fire a timer (no heartbeat), and the latter never returns.
    ``NRV_EXECUTOR=single`` (or ``events=False``): the SingleThreadedExecutor."""
    if events and os.environ.get("NRV_EXECUTOR", "events") != "single":
        try:
            from rclpy.experimental import EventsExecutor  # lazy: keeps rclpy off start-up
            return EventsExecutor()
        except Exception:  # noqa: BLE001 - an rclpy without it: the standard executor
            pass
    from rclpy.executors import SingleThreadedExecutor  # lazy: keeps rclpy off start-up
    return SingleThreadedExecutor()


def spin(executor, node, done=None) -> None:
    """Execute callbacks until a stop is requested (:data:`STOP`), the context is shut down, or
    ``done`` (an rclpy Future) completes. A guard condition of ``node`` (an EventsExecutor, which
    has none: its ``wake()``) wakes the executor for the stop and for ``done``, so either ends the
    spin at once."""
    from rclpy.executors import ExternalShutdownException  # lazy: keeps rclpy off start-up
    timeout = None
    if hasattr(executor, "wake"):         # the EventsExecutor (make_executor)
        wake, timeout = executor.wake, EVENTS_SPIN_S
    else:
        gc = node.create_guard_condition(lambda: None)
        wake = gc.trigger
    STOP.wakers.append(wake)
    if done is not None:
        done.add_done_callback(lambda _f: wake())
    try:
        while STOP.signum is None and executor.context.ok() and (done is None or not done.done()):
            executor.spin_once(timeout_sec=timeout)
    except ExternalShutdownException:      # the context was shut down from elsewhere: the end too
        pass
    finally:
        STOP.wakers.remove(wake)


def ignore_late_signals() -> None:
    """The process's work is done (its files are closed): SIGINT, SIGTERM and SIGUSR1 are ignored to
    its end. Python's finalisation puts back the default action of every signal it handled, so
    otherwise a signal arriving then (a launcher's shutdown meeting a node that ends by itself)
    kills the process (exit -2) after it did everything right; an ignored signal stays ignored."""
    import signal
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
        signal.signal(s, signal.SIG_IGN)


# --- node lifetime ------------------------------------------------------------------------------
def interruptible() -> None:
    """SIGINT and SIGTERM raise KeyboardInterrupt: for a node's long work before it spins (the
    design node's check or optimisation), where nothing of rclpy's executor is under way; then
    :func:`install_stop_handlers`."""
    import signal
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.default_int_handler)


def init_node_process(argv, parser, module: str, stop_handlers: bool = True):
    """The start of every node's ``main``: split off the ROS arguments, parse ours (``--help``
    works without ROS), set the loopback defaults, make nrv_msgs importable (re-exec as
    ``python -m module`` when needed), install the stop handlers (:func:`install_stop_handlers`;
    with ``stop_handlers=False`` :func:`interruptible` instead, and the node installs them once its
    work before the spin is done) and ``rclpy.init`` with the ROS arguments, without rclpy's own
    signal handlers. Returns our args."""
    user, full = split_ros_args(argv)
    args = parser.parse_args(user)
    die_with_parent()
    default_ros_env()
    ensure_overlay(module)
    if stop_handlers:
        install_stop_handlers()
    else:
        interruptible()
    from rclpy.signals import SignalHandlerOptions  # lazy: keeps rclpy off start-up
    rclpy_init(args=full, signal_handler_options=SignalHandlerOptions.NO)
    return args


def teardown(node, executor=None, destroy_dds: bool = True) -> None:
    """Say goodbye (heartbeat), stop the executor, destroy the node and shut rclpy down (safe to
    call more than once); the process ends from here (:func:`ignore_late_signals`, the shutdown
    deadline). ``destroy_dds=False``: no DDS entity is destroyed (for :func:`exit_now`)."""
    import rclpy  # lazy: keeps rclpy off start-up
    hb = getattr(node, "hb", None)
    if isinstance(hb, Heartbeat):
        hb.goodbye()
    if executor is not None:
        try:
            executor.shutdown()
        except Exception:  # noqa: BLE001 - shutting down anyway
            pass
    if destroy_dds and node is not None:
        node.destroy_node()
    if destroy_dds and rclpy.ok():
        rclpy.shutdown()
    # the node is gone: what is left is the interpreter's finalisation, which a late signal must
    # not turn into a death by signal, and which must not hang
    ignore_late_signals()
    arm_shutdown_deadline()


def exit_now(code: int) -> None:
    """End the process with ``code`` at once, without destroying its DDS entities (after
    ``teardown(..., destroy_dds=False)``: the goodbye beat is sent, so the peers know it left on
    purpose; DDS drops its participant at the lease's end). For the design node: Fast DDS was seen
    twice in CI to hang in ``rmw_destroy_node`` of the design node at launch's shutdown (the stack
    left by the shutdown deadline: ``rclpy/node.py destroy_node``, the rcl node's fini), until
    SIGKILL; it has no file to close."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(int(code))


def main_entry(main) -> int:
    """``python -m`` entry: a SIGINT that arrives before rclpy installed its handler (while the
    node is still importing) is a clean stop, not a traceback."""
    try:
        return main()
    except KeyboardInterrupt:
        return 0
