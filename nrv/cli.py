"""``nrv``: the project's command line (console script ``nrv = nrv.cli:main``).

Subcommands:
  fly       closed-loop flight over ROS 2: design, timer, simulator (and recorder) nodes as
            separate processes; prints the flight summary (same schema as
            ``python -m nrv_sim fly --json`` plus ``bag`` and ``ros``).
  replay    republish a recorded bag with its timing and QoS (like ``ros2 bag play``).
  analyze   post-flight data package (Markdown report + PNG plots) from one or two bags.
  salvage   recover every complete chunk of a truncated bag; ``check`` tells valid/truncated.

Adding a subcommand (replay / analyze / salvage): write ``add_<name>_parser(sub)`` that
creates the subparser and sets ``func=cmd_<name>`` with ``set_defaults``, and append it to
``SUBCOMMANDS`` below. ``cmd_<name>(args) -> int`` returns the exit status; raise
``nrv_sim.errors.InputError`` for bad input (one line on stderr, exit 2).

``nrv fly`` works from the activated venv without sourcing anything: the children get the
environment ``. scripts/env.sh`` would give (``nrv_ros.common.project_env``). Every child
runs in its own process group; SIGINT/SIGTERM to ``nrv`` and the end of the flight stop them
all (SIGINT, then SIGTERM, then SIGKILL), and no process is left behind when a node crashes.

Exit status of ``nrv fly``: 0 flight to touchdown without fault; 1 fault (a node died or
stopped answering: reported with ``fault: true``) or a node failed; 2 bad input; 3 the
design was refused (design node or timer); 124 timeout; 130/143 interrupted.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import importlib.util
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from nrv_sim.errors import InputError, run_cli

REPO = Path(__file__).resolve().parent.parent


# ----------------------------------------------------------------------------- process supervision
class Proc:
    def __init__(self, name, argv, env, log_path):
        self.name, self.argv, self.log_path = name, argv, Path(log_path)
        self.log = open(self.log_path, "wb")
        self.p = subprocess.Popen(argv, env=env, stdout=self.log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                  start_new_session=True, cwd=str(REPO))
        self.pgid = self.p.pid

    def poll(self):
        return self.p.poll()

    def signal_group(self, sig):
        try:
            os.killpg(self.pgid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def group_alive(self) -> bool:
        try:
            os.killpg(self.pgid, 0)
            return True
        except (ProcessLookupError, PermissionError):
            return False

    def tail(self, n=15) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(f"  [{self.name}] {ln}" for ln in lines[-n:])


def wait_for_recorder(rec, bag, quiet_s=10.0, limit_s=120.0):
    """Let the recorder finish by itself (it exits once every state the summary announces is
    written): wait while its bag keeps growing, at most ``limit_s``."""
    t0 = last = time.monotonic()
    size = -1
    while rec.poll() is None and time.monotonic() - t0 < limit_s:
        try:
            now_size = sum(f.stat().st_size for f in Path(bag).glob("*.mcap"))
        except OSError:
            now_size = size
        if now_size != size:
            size, last = now_size, time.monotonic()
        elif time.monotonic() - last > quiet_s:
            return
        time.sleep(0.05)


def stop_all(procs, grace_s=5.0):
    """SIGINT every live process group, then SIGTERM, then SIGKILL; reap everything."""
    for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
        live = [p for p in procs if p.group_alive()]
        if not live:
            break
        for p in live:
            p.signal_group(sig)
        t_end = time.monotonic() + wait
        while time.monotonic() < t_end:
            for p in live:
                p.poll()
            if not any(p.group_alive() for p in live):
                break
            time.sleep(0.05)
    for p in procs:
        try:
            p.p.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            pass
        p.log.close()


class _Signalled(Exception):
    def __init__(self, signum):
        self.signum = signum


# ----------------------------------------------------------------------------- nrv fly
def add_fly_parser(sub):
    from nrv_sim.options import add_flight_options
    fp = sub.add_parser("fly", help="closed-loop flight over ROS 2 (design, timer, simulator and recorder nodes)",
                        description="Fly the NRV closed loop over ROS 2: starts the design, timer and simulator nodes "
                                    "(and the recorder) as separate processes, waits for touchdown, stops them and prints "
                                    "the flight summary (the report of `python -m nrv_sim fly`, or --json).")
    add_flight_options(fp)
    fp.add_argument("--design", default=None, metavar="FILE", help="design file for the design node (default: the mission's "
                    "timer settings, or --threshold-g/--t-sep-s/--t-cd-s)")
    fp.add_argument("--optimize", action="store_true", help="run the optimiser first (the default run of "
                    "python -m nrv_design.optimize, ~7 s; writes out/design.json) and fly its design")
    fp.add_argument("--force", action="store_true", help="let the design node push a design whose predicted worst case fails")
    fp.add_argument("--rate-factor", type=float, default=0.0, help="pacing: 0 = as fast as possible (default), 1 = real time")
    fp.add_argument("--lockstep-dt-s", type=float, default=0.0, help="full lockstep with this frame (e.g. 0.001); default event-driven")
    fp.add_argument("--state-rate-hz", type=float, default=100.0, help="vehicle state rate in sim time (default 100)")
    fp.add_argument("--state-mode", choices=("interpolate", "exact"), default="interpolate", help="see `python -m nrv_sim.ros.sim_node --help`")
    fp.add_argument("--stop", choices=("touchdown", "chute", "separation"), default="touchdown", help="end of the run (default touchdown)")
    fp.add_argument("--clock-tick-s", type=float, default=0.001, help="timer resolution (default 0.001 s)")
    fp.add_argument("--no-record", action="store_true", help="do not start the recorder")
    fp.add_argument("--bag", default=None, metavar="DIR", help="bag directory (default bags/<run-name>)")
    fp.add_argument("--run-name", default=None, help="run name (default nrv_<UTC time>)")
    fp.add_argument("--log-dir", default=None, metavar="DIR", help="keep the nodes' logs here (default: a temp dir, kept on failure)")
    fp.add_argument("--timeout-s", type=float, default=600.0, help="give up after this wall time (default 600)")
    fp.add_argument("--json", action="store_true", help="print the flight summary JSON (schema nrv-flight-summary/1 + bag + ros)")
    fp.add_argument("--verbose", action="store_true", help="print the nodes' logs at the end")
    fp.set_defaults(func=cmd_fly)
    return fp


def _flag_args(args, names):
    out = []
    for n in names:
        v = getattr(args, n)
        if v is not None:
            out += ["--" + n.replace("_", "-"), str(v)]
    return out


def cmd_fly(args) -> int:
    from nrv_sim.options import build_flight_inputs
    from nrv_sim.tools.cli import format_report
    from nrv_ros.common import project_env, workspace_built
    build_flight_inputs(args)   # validate everything before starting any process (InputError -> exit 2)
    for name in ("rate_factor", "lockstep_dt_s"):
        if not getattr(args, name) >= 0:
            raise InputError(None, "--" + name.replace("_", "-"), getattr(args, name), "must be >= 0")
    if not args.timeout_s > 0:
        raise InputError(None, "--timeout-s", args.timeout_s, "must be > 0")
    if args.design and args.optimize:
        raise InputError(None, "--optimize", None, "give either --design FILE or --optimize, not both")
    if args.design and not Path(args.design).is_file():
        raise InputError(args.design, None, None, "no such design file")
    if args.optimize:
        from nrv_design.optimize import design_file_for
        print("nrv fly: running the optimiser (python -m nrv_design.optimize) ...", file=sys.stderr, flush=True)
        args.design = design_file_for(args.mission, REPO / "out" / "design.json")
        print(f"nrv fly: design {args.design}", file=sys.stderr, flush=True)
    if not workspace_built():
        raise InputError(None, "ros2_ws/install", None, "the ROS 2 workspace is not built: run `make setup`")
    run = args.run_name or "nrv_" + _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    log_dir = Path(args.log_dir) if args.log_dir else Path(tempfile.mkdtemp(prefix=f"nrv-fly-{run}-"))
    log_dir.mkdir(parents=True, exist_ok=True)
    summary_path = log_dir / "summary.json"
    env = project_env()
    py = sys.executable
    common = _flag_args(args, ("mission", "aero_full", "aero_nose", "chute"))
    record = not args.no_record and importlib.util.find_spec("nrv_sim.ros.recorder_node") is not None
    bag = Path(args.bag) if args.bag else REPO / "bags" / run

    specs = [("timers", [py, "-m", "nrv_timers.ros.timer_node", "--clock-tick-s", str(args.clock_tick_s)])]
    design = [py, "-m", "nrv_design.ros.design_node", *common, "--clock-tick-s", str(args.clock_tick_s),
              *_flag_args(args, ("threshold_g", "t_sep_s", "t_cd_s", "gamma0_deg", "design"))]
    if args.force:
        design.append("--force")
    specs.append(("design", design))
    if record:
        rec = [py, "-m", "nrv_sim.ros.recorder_node", "--bag", str(bag), "--run-name", run, "--exit-when-complete"]
        if args.mission:
            rec += ["--mission", args.mission]
        if args.design:
            rec += ["--design", args.design]
        specs.append(("recorder", rec))
    if args.design and args.gamma0_deg is None:
        # the design's entry angle is part of the design (nrv-design/1: gamma0_deg)
        try:
            g = json.loads(Path(args.design).read_text()).get("gamma0_deg")
            if isinstance(g, (int, float)):
                args.gamma0_deg = float(g)
        except (OSError, ValueError, AttributeError):
            pass
    sim = [py, "-m", "nrv_sim.ros.sim_node", *common,
           *_flag_args(args, ("ca_before", "ca_after", "ca_history", "gamma0_deg", "density_scale")),
           "--rate-factor", str(args.rate_factor), "--lockstep-dt-s", str(args.lockstep_dt_s),
           "--state-rate-hz", str(args.state_rate_hz), "--state-mode", args.state_mode, "--stop", args.stop,
           "--summary-out", str(summary_path), "--wait-for-subscribers", "2" if record else "1",
           "--start-timeout-s", str(min(args.timeout_s, 300.0))]
    specs.append(("sim", sim))

    procs: list[Proc] = []
    old = {}

    def on_signal(signum, frame):
        raise _Signalled(signum)
    for s in (signal.SIGINT, signal.SIGTERM):
        old[s] = signal.signal(s, on_signal)
    t0 = time.monotonic()
    outcome, code = None, 1
    try:
        for name, argv in specs:
            procs.append(Proc(name, argv, env, log_dir / f"{name}.log"))
        by = {p.name: p for p in procs}
        while True:
            rc_sim = by["sim"].poll()
            if rc_sim is not None:
                outcome = "sim_exit"
                if "recorder" in by:
                    wait_for_recorder(by["recorder"], bag)
                break
            rc_d = by["design"].poll()
            if rc_d not in (None, 0) and not summary_path.exists():
                outcome, code = "design_failed", (3 if rc_d in (3, 4) else 1)
                break
            rc_t = by["timers"].poll()
            if rc_t is not None and not summary_path.exists() and by["design"].poll() is None and time.monotonic() - t0 < 5:
                pass   # the simulator handles a dead timer (fault) once the flight has started
            if time.monotonic() - t0 > args.timeout_s:
                outcome, code = "timeout", 124
                break
            time.sleep(0.05)
    except _Signalled as e:
        outcome, code = "signal", 128 + e.signum
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print(f"nrv fly: {signal.Signals(e.signum).name}: stopping the nodes", file=sys.stderr)
    finally:
        if outcome is None:
            outcome = "error"
        try:
            stop_all(procs)
        finally:
            for s, h in old.items():
                signal.signal(s, h)
    wall = time.monotonic() - t0
    by = {p.name: p for p in procs}

    def dump_logs():
        for p in procs:
            print(f"--- {p.name} (exit {p.p.returncode}) log {p.log_path}:\n{p.tail()}", file=sys.stderr)
    if outcome in ("signal",):
        return code
    if outcome == "design_failed":
        print(f"nrv fly: the design node failed (exit {by['design'].p.returncode}): the design was not pushed", file=sys.stderr)
        dump_logs()
        return code
    if outcome == "timeout":
        print(f"nrv fly: timeout after {args.timeout_s:g} s", file=sys.stderr)
        dump_logs()
        return code
    if not summary_path.exists():
        print(f"nrv fly: the simulator ended without a summary (exit {by['sim'].p.returncode})", file=sys.stderr)
        dump_logs()
        return by["sim"].p.returncode or 1
    summary = json.loads(summary_path.read_text())
    ros = summary.setdefault("ros", {})
    ros["nrv_fly_wall_s"] = round(wall, 3)
    ros["exit_codes"] = {p.name: p.p.returncode for p in procs}
    ros["logs"] = str(log_dir)
    if record and bag.exists():
        summary["bag"] = str(bag)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_report(summary))
        print(f"ROS 2: {ros.get('exchanges')} exchanges, {ros.get('states_published')} states, flight "
              f"{ros.get('flight_wall_s')} s wall (per phase: {ros.get('wall_s')}), nrv fly {wall:.2f} s wall")
        if summary.get("bag"):
            print(f"bag: {summary['bag']}")
        for f in summary.get("faults") or []:
            print(f"FAULT at t = {f['t_s']:.3f} s: {f['reason']}")
    if args.verbose:
        dump_logs()
    if summary.get("fault"):
        print("nrv fly: the run ended with a fault (see above)", file=sys.stderr)
        return 1
    if not args.log_dir:
        import shutil
        shutil.rmtree(log_dir, ignore_errors=True)
    return 0


# ----------------------------------------------------------------------------- main
def add_bag_parsers(sub):
    from nrv import analysis_cli
    analysis_cli.add_subcommands(sub)      # replay, analyze, salvage, check


#: subcommand parser builders (see the module docstring)
SUBCOMMANDS = [add_fly_parser, add_bag_parsers]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="nrv", description="NRV closed-loop flight system (ROS 2).")
    sub = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(sub)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return run_cli(args.func, args)


if __name__ == "__main__":
    sys.exit(main())
