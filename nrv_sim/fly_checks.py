"""``nrv fly``: every option checked before any node is started (pure: no rclpy).

:func:`validate_fly_args` is the first thing ``nrv fly`` does. It resolves every path against
the caller's directory (once: the nodes run elsewhere), validates the flight options and the
files they name exactly as ``python -m nrv_sim fly`` does, the design file (by the design
loader's rules and the one entry-angle rule), the ROS pacing options by the ranges below (the
simulator node checks its ROS parameters with the same :func:`check_pacing`), and refuses a bag
or log folder that cannot be created or that would replace an existing bag. Any violation is
an :class:`~nrv_sim.errors.InputError`: one line, exit status 2, no node started, nothing
written.
"""
from __future__ import annotations

import math
import os
import re
from pathlib import Path

from .errors import InputError
from .outputs import check_output_dir

REPO = Path(__file__).resolve().parent.parent

#: pacing/run ranges (inclusive). 0 is allowed where it means "off" (as fast as possible,
#: event-driven). Outside them a run waits forever or for hours (a state every 1e-9 s).
PACING_LIMITS = {
    "rate_factor": (0.01, 1000.0),      # x real time; 0 = as fast as possible
    "lockstep_dt_s": (0.001, 1.0),      # s; 0 = event-driven exchanges
    "state_rate_hz": (1.0, 1000.0),     # Hz of sim time
}
ZERO_MEANS_OFF = ("rate_factor", "lockstep_dt_s")
#: ``nrv fly --timeout-s`` range, s
TIMEOUT_LIMITS = (1.0, 86400.0)
#: the heartbeat silence that is a fault (``--heartbeat-timeout-s``), s: above two beat periods
#: (0.5 s each: one late beat is not a death), at most a minute
HEARTBEAT_TIMEOUT_LIMITS = (1.0, 60.0)
#: a run name becomes a folder name under bags/: no path separators, no leading dot
RUN_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
PATH_OPTIONS = ("mission", "aero_full", "aero_nose", "chute", "ca_history", "design", "bag", "log_dir")


def _opt(name: str, prefix: str) -> str:
    return prefix + name.replace("_", "-") if prefix else name


def check_pacing(ns, prefix: str = "--") -> None:
    """Check rate_factor, lockstep_dt_s and state_rate_hz on ``ns`` (argparse namespace or
    parameters); ``prefix`` "--" names options, "" names ROS parameters."""
    for name, (lo, hi) in PACING_LIMITS.items():
        v = getattr(ns, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(None, _opt(name, prefix), v, "not a finite number")
        if name in ZERO_MEANS_OFF and v == 0:
            continue
        if not (lo <= v <= hi):
            off = " or 0" if name in ZERO_MEANS_OFF else ""
            raise InputError(None, _opt(name, prefix), v, f"out of range [{lo:g}, {hi:g}]{off}")


def check_heartbeat_timeout(v, what="--heartbeat-timeout-s") -> float:
    """The silence of a node's heartbeat that makes a fault (:data:`HEARTBEAT_TIMEOUT_LIMITS`)."""
    lo, hi = HEARTBEAT_TIMEOUT_LIMITS
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError(None, what, v, "not a finite number")
    if not (lo <= v <= hi):
        raise InputError(None, what, v, f"out of range [{lo:g}, {hi:g}] s")
    return float(v)


def check_clock_tick(v, what="--clock-tick-s") -> float:
    """The timer node's resolution by the clock's range (nrv_timers.core.CLOCK_LIMITS)."""
    from nrv_timers.core import CLOCK_LIMITS  # lazy: keeps numpy off start-up
    lo, hi = CLOCK_LIMITS["clock_tick_s"]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError(None, what, v, "not a finite number")
    if not (lo <= v <= hi):
        raise InputError(None, what, v, f"out of the physical range [{lo:g}, {hi:g}] s")
    return float(v)


def resolve_paths(args, cwd=None) -> None:
    """Make every path option absolute against the caller's directory (in place)."""
    base = Path(cwd) if cwd else Path.cwd()
    for name in PATH_OPTIONS:
        v = getattr(args, name, None)
        if v:
            p = Path(os.path.expanduser(str(v)))
            setattr(args, name, str(p if p.is_absolute() else base / p))


def check_design(path, mission, gamma0_deg=None) -> dict:
    """The design file by the design loader's rules (its entry angle among them), against the
    mission's data."""
    from nrv_sim.designfile import load_design  # lazy: keeps numpy off start-up
    p = Path(path)
    if p.is_dir():
        raise InputError(path, None, None, "is a directory, not a design file")
    if not p.is_file():
        raise InputError(path, None, None, "no such design file")
    return load_design(p, mission)


def check_closed_loop_hardware(args, hardware) -> None:
    """The hardware model of a closed-loop flight (``hardware``: the flight options' model): the
    timer node's tick is ``--clock-tick-s`` (``--timer-tick-s`` of the offline command is refused
    here rather than silently dropped); the whole model (tick included) must be one the timer node
    accepts."""
    import dataclasses
    from nrv_sim.hardware import validate_hardware  # lazy: keeps numpy off start-up
    from nrv_timers.core import SettingsError  # lazy: keeps numpy off start-up
    from nrv_sim.options import HARDWARE_OPTIONS  # lazy: keeps numpy off start-up
    if args.timer_tick_s:
        raise InputError(None, "--timer-tick-s", args.timer_tick_s,
                         "nrv fly sets the timer node's tick with --clock-tick-s (default 0.001 s)")
    hw = dataclasses.replace(hardware, clock_tick_s=float(args.clock_tick_s))
    try:
        validate_hardware(hw)
    except SettingsError as e:
        opt = "--clock-tick-s" if e.field == "clock_tick_s" else HARDWARE_OPTIONS.get(e.field, e.field)
        raise InputError(None, opt, e.value, e.reason) from None


def validate_fly_args(args) -> None:
    """Everything ``nrv fly`` takes, before any process starts. Raises InputError."""
    from nrv_sim.options import flight_spec  # lazy: keeps numpy off start-up
    resolve_paths(args)
    spec = flight_spec(args)
    mission = spec.mission
    check_pacing(args)
    check_clock_tick(args.clock_tick_s)
    check_heartbeat_timeout(args.heartbeat_timeout_s)
    check_closed_loop_hardware(args, spec.hardware)
    lo, hi = TIMEOUT_LIMITS
    if not (math.isfinite(args.timeout_s) and lo <= args.timeout_s <= hi):
        raise InputError(None, "--timeout-s", args.timeout_s, f"out of range [{lo:g}, {hi:g}] s")
    if args.design and args.optimize:
        raise InputError(None, "--optimize", None, "give either --design FILE or --optimize, not both")
    if args.design:
        check_design(args.design, mission, args.gamma0_deg)
    if args.run_name is not None and not RUN_NAME_RE.match(args.run_name):
        raise InputError(None, "--run-name", args.run_name,
                         "letters, digits, '.', '_' and '-' only, starting with a letter or digit (at most 128)")
    if not args.no_record:
        bag = args.bag or (str(REPO / "bags" / args.run_name) if args.run_name else None)
        if bag:
            what = "--bag" if args.bag else "--run-name"
            if Path(bag).exists() or Path(bag).is_symlink():
                raise InputError(None, what, bag, "already exists (an existing bag or file is never replaced)")
            check_output_dir(bag, what, must_not_exist=True)
    if args.log_dir:
        check_output_dir(args.log_dir, "--log-dir")
