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


# --- QoS --------------------------------------------------------------------------------------
def qos_stream():
    """reliable, volatile, keep_all (/clock, /nrv/vehicle_state)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def qos_latched(depth: int = 1):
    """reliable, transient_local, keep_last(depth) (status, summary, settings, events, commands)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def qos_heartbeat():
    """best effort, volatile, keep_last 1."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


QOS_DEPTH = {T_EVENT: 100, T_SUMMARY: 1, T_STATUS: 1, T_COMMAND: 10, T_SETTINGS: 1}


# --- time ---------------------------------------------------------------------------------------
def stamp_of(t_s: float):
    """builtin_interfaces/Time for a sim time in seconds (exact to the nanosecond)."""
    from builtin_interfaces.msg import Time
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
        from rclpy.utilities import remove_ros_args
        user = remove_ros_args(args=argv)
    except Exception:  # noqa: BLE001 - rclpy missing: argparse will still handle --help
        user = argv[: argv.index("--ros-args")] if "--ros-args" in argv else argv
    return list(user[1:]), argv


def default_ros_env() -> None:
    """Keep DDS on loopback unless the user chose otherwise (set before rclpy.init)."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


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
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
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


class Heartbeat:
    """2 Hz wall-clock heartbeat publisher on /nrv/heartbeat/<name> plus a watcher of others'."""

    def __init__(self, node, name: str, info=None):
        from rclpy.clock import Clock, ClockType
        from std_msgs.msg import Header
        self._Header = Header
        self.node = node
        self.name = name
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.pub = node.create_publisher(Header, T_HEARTBEAT + name, qos_heartbeat())
        self.timer = node.create_timer(HEARTBEAT_PERIOD_S, self.beat, clock=self._wall)
        self.last_seen: dict[str, float] = {}
        self.seq = 0
        self.info = info   # callable -> str appended to frame_id (e.g. the timer's "seq=<last input>")

    def beat(self):
        self.seq += 1
        fid = f"{self.name}#{self.seq}" + (f" {self.info()}" if self.info else "")
        self.pub.publish(self._Header(stamp=self.node.get_clock().now().to_msg(), frame_id=fid))

    def watch(self, other: str, callback=None):
        import time

        def cb(msg, other=other):
            self.last_seen[other] = time.monotonic()
            if callback:
                callback(other, msg)
        return self.node.create_subscription(self._Header, T_HEARTBEAT + other, cb, qos_heartbeat())

    def age_s(self, other: str) -> float:
        import time
        t = self.last_seen.get(other)
        return math.inf if t is None else time.monotonic() - t


# --- node lifetime ------------------------------------------------------------------------------
def init_node_process(argv, parser, module: str):
    """The start of every node's ``main``: split off the ROS arguments, parse ours (``--help``
    works without ROS), set the loopback defaults, make nrv_msgs importable (re-exec as
    ``python -m module`` when needed) and ``rclpy.init`` with the ROS arguments. Returns our args."""
    user, full = split_ros_args(argv)
    args = parser.parse_args(user)
    default_ros_env()
    ensure_overlay(module)
    import rclpy
    rclpy.init(args=full)
    return args


def teardown(node, executor=None) -> None:
    """Stop the executor, destroy the node and shut rclpy down (safe to call more than once)."""
    import rclpy
    if executor is not None:
        try:
            executor.shutdown()
        except Exception:  # noqa: BLE001 - shutting down anyway
            pass
    if node is not None:
        node.destroy_node()
    if rclpy.ok():
        rclpy.shutdown()


def main_entry(main) -> int:
    """``python -m`` entry: a SIGINT that arrives before rclpy installed its handler (while the
    node is still importing) is a clean stop, not a traceback."""
    try:
        return main()
    except KeyboardInterrupt:
        return 0
