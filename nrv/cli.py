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
from nrv_ros.common import HEARTBEAT_TIMEOUT_S, PARENT_ENV, project_env, workspace_built
from nrv_sim.ros.live_fly import LiveLauncher, add_live_options
from nrv_sim.fly_checks import validate_fly_args
from nrv import analysis_cli
from nrv_ros.args import ArgumentParser

REPO = Path(__file__).resolve().parent.parent


# ----------------------------------------------------------------------------- process supervision
class Proc:
    """A node process in its own process group; it exits when this process dies, even by
    SIGKILL (``NRV_PARENT_PID``: the node asks for a parent-death signal, ros_common.die_with_parent)."""

    def __init__(self, name, argv, env, log_path):
        self.name, self.argv, self.log_path = name, argv, Path(log_path)
        self.log = open(self.log_path, "wb")
        env = dict(env)
        env[PARENT_ENV] = str(os.getpid())
        self.p = subprocess.Popen(argv, env=env, stdout=self.log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                  start_new_session=True, cwd=str(REPO))
        self.pgid = self.p.pid
        self.exit_seen_unix = None      # when the supervisor noticed the exit (time.time())

    def how(self) -> str:
        """'exit N' or 'killed by SIGNAME' of an exited process."""
        rc = self.p.returncode
        if rc is None:
            return "running"
        if rc < 0:
            try:
                return f"killed by {signal.Signals(-rc).name}"
            except ValueError:
                return f"killed by signal {-rc}"
        return f"exit {rc}"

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


class RunRefused(Exception):
    """Another run holds this ROS domain or this bag (exit 5)."""


def _lock(path: Path, what: str):
    """An exclusive lock held for the life of this process (the kernel drops it when we die);
    raises RunRefused with the holder's note when another process has it."""
    import fcntl
    path.parent.mkdir(parents=True, exist_ok=True)
    f = open(path, "a+")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.seek(0)
        holder = f.read().strip() or "another process"
        f.close()
        raise RunRefused(f"{what} is in use by {holder}") from None
    f.seek(0)
    f.truncate()
    return f


def claim_run(domain_id: str, run: str, bag: Path | None) -> list:
    """Run isolation: one `nrv fly` per ROS domain on this machine (discovery is localhost-only,
    so only runs on this machine can see each other) and one run per bag directory. Returns
    the held lock files; raises RunRefused with the reason."""
    note = f"nrv fly pid {os.getpid()} (run {run})"
    locks = [_lock(Path(tempfile.gettempdir()) / f"nrv-fly-domain-{domain_id}.lock", f"ROS_DOMAIN_ID {domain_id}")]
    locks[0].write(note + "\n")
    locks[0].flush()
    if bag is not None:
        try:
            lk = _lock(bag.parent / f".{bag.name}.nrv-fly.lock", f"the bag {bag}")
        except RunRefused:
            for f in locks:
                f.close()
            raise
        lk.write(note + "\n")
        lk.flush()
        locks.append(lk)
        if bag.exists() and (not bag.is_dir() or any(bag.iterdir())):
            for f in locks:
                f.close()
            raise RunRefused(f"the bag {bag} exists (a bag is never overwritten): choose another --run-name or --bag")
    return locks


class _Signalled(Exception):
    def __init__(self, signum):
        self.signum = signum


# ----------------------------------------------------------------------------- nrv fly
def add_fly_parser(sub):
    from nrv_sim.options import add_flight_options  # lazy: keeps numpy off start-up
    fp = sub.add_parser("fly", help="closed-loop flight over ROS 2 (design, timer, simulator and recorder nodes)",
                        description="Fly the NRV closed loop over ROS 2: starts the design, timer and simulator nodes "
                                    "(and the recorder) as separate processes, waits for touchdown, stops them and prints "
                                    "the flight summary (the report of `python -m nrv_sim fly`, or --json).")
    add_flight_options(fp)
    fp.add_argument("--design", default=None, metavar="FILE", help="design file for the design node (default: the mission's "
                    "timer settings, or --threshold-g/--t-sep-s/--t-cd-s)")
    fp.add_argument("--optimize", action="store_true", help="run the optimiser first (python -m nrv_design.optimize "
                    "--method M; writes out/design.json) and fly its design")
    fp.add_argument("--optimize-method", choices=("certified", "paper"), default="certified",
                    help="the optimiser's method for --optimize (default certified: minutes; paper: the paper's "
                         "decomposition, then certified, ~1 min)")
    fp.add_argument("--force", action="store_true", help="let the design node push a design whose predicted worst case fails")
    fp.add_argument("--rate-factor", type=float, default=0.0, help="pacing: 0 = as fast as possible (default), 1 = real time")
    fp.add_argument("--lockstep-dt-s", type=float, default=0.0, help="full lockstep with this frame (e.g. 0.001); default event-driven")
    fp.add_argument("--state-rate-hz", type=float, default=100.0, help="vehicle state rate in sim time (default 100)")
    fp.add_argument("--state-mode", choices=("interpolate", "exact"), default="interpolate", help="see `python -m nrv_sim.ros.sim_node --help`")
    fp.add_argument("--stop", choices=("touchdown", "chute", "separation"), default="touchdown", help="end of the run (default touchdown)")
    fp.add_argument("--clock-tick-s", type=float, default=0.001, help="timer resolution (default 0.001 s)")
    fp.add_argument("--heartbeat-timeout-s", type=float, default=HEARTBEAT_TIMEOUT_S,
                    help=f"a node whose heartbeat is silent this long (wall time) is a fault (default "
                         f"{HEARTBEAT_TIMEOUT_S:g} s: a killed node is reported within 2 s; raise it on a machine so "
                         "loaded that a live node can go unscheduled that long)")
    fp.add_argument("--no-record", action="store_true", help="do not start the recorder")
    fp.add_argument("--bag", default=None, metavar="DIR", help="bag directory (default bags/<run-name>)")
    fp.add_argument("--run-name", default=None, help="run name (default nrv_<UTC time>)")
    fp.add_argument("--log-dir", default=None, metavar="DIR", help="keep the nodes' logs here (default: a temp dir, kept on failure)")
    fp.add_argument("--timeout-s", type=float, default=600.0, help="give up after this wall time (default 600)")
    fp.add_argument("--json", action="store_true", help="print the flight summary JSON (schema nrv-flight-summary/1 + bag + ros)")
    fp.add_argument("--verbose", action="store_true", help="print the nodes' logs at the end")
    add_live_options(fp)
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
    validate_fly_args(args)   # every option and file, paths made absolute, before any process (exit 2)
    if args.optimize:
        from nrv_design.optimize import design_file_for  # lazy: keeps numba (the flight kernel) off start-up
        print("nrv fly: running the optimiser (python -m nrv_design.optimize) ...", file=sys.stderr, flush=True)
        args.design = design_file_for(args.mission, REPO / "out" / "design.json", method=args.optimize_method)
        print(f"nrv fly: design {args.design}", file=sys.stderr, flush=True)
    if not workspace_built():
        raise InputError(None, "ros2_ws/install", None, "the ROS 2 workspace is not built: run `make setup`")
    args.live_launcher = LiveLauncher.from_args(args)   # --live-host/--live-port checked (in use: exit 2) before any process
    run = args.run_name or "nrv_" + _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    log_dir = Path(args.log_dir) if args.log_dir else Path(tempfile.mkdtemp(prefix=f"nrv-fly-{run}-"))
    log_dir.mkdir(parents=True, exist_ok=True)
    summary_path = log_dir / "summary.json"
    started_path = log_dir / "started.json"
    env = project_env()
    env.setdefault("NRV_RUN_ID", f"{run}-{os.getpid()}")   # carried by every message; other runs' refused (docs/ros.md)
    py = sys.executable
    common = _flag_args(args, ("mission", "aero_full", "aero_nose", "chute"))
    record = not args.no_record and importlib.util.find_spec("nrv_sim.ros.recorder_node") is not None
    bag = Path(args.bag) if args.bag else REPO / "bags" / run

    # the whole hardware model: the tick is nrv fly's --clock-tick-s, the rest the flight options;
    # the timer's clock goes to the timer node, the g-switch and its accelerometer are simulation
    # hardware and fly in the simulator node (which records the whole model in the summary)
    from nrv_sim.options import hardware_from_args, hardware_option_args  # lazy: keeps numpy off start-up
    from nrv_timers.core import CLOCK_FIELDS  # lazy: keeps numpy off start-up
    hw = hardware_from_args(args)
    specs = [("timers", [py, "-m", "nrv_timers.ros.timer_node", "--clock-tick-s", str(args.clock_tick_s),
                         *hardware_option_args(hw, style="fields", fields=CLOCK_FIELDS)])]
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
        # the design's entry angle is part of the design (its flight_spec; the file was checked above)
        from nrv_sim.designfile import design_point, load_design  # lazy: keeps numpy off start-up
        args.gamma0_deg = design_point(load_design(args.design))["gamma0_deg"]
    sim = [py, "-m", "nrv_sim.ros.sim_node", *common,
           *_flag_args(args, ("ca_before", "ca_after", "ca_history", "gamma0_deg", "density_scale")),
           "--rate-factor", str(args.rate_factor), "--lockstep-dt-s", str(args.lockstep_dt_s),
           *hardware_option_args(hw),
           "--state-rate-hz", str(args.state_rate_hz), "--state-mode", args.state_mode, "--stop", args.stop,
           "--summary-out", str(summary_path), "--started-out", str(started_path),
           *(["--wait-for-recorder"] if record else []),
           "--heartbeat-timeout-s", repr(float(args.heartbeat_timeout_s)),
           "--start-timeout-s", str(min(args.timeout_s, 300.0))]
    specs.append(("sim", sim))

    try:
        locks = claim_run(env.get("ROS_DOMAIN_ID", "0") or "0", run, bag if record else None)
    except RunRefused as e:
        print(f"nrv fly: refused: {e}; wait for that run to end or use another "
              f"{'ROS_DOMAIN_ID' if 'DOMAIN' in str(e) else '--run-name/--bag'}", file=sys.stderr)
        return 5
    try:
        return _supervise(args, specs, env, log_dir, summary_path, started_path, record, bag, run)
    finally:
        for f in locks:
            f.close()


#: what nrv fly's exit status means (docs/ros.md "Faults")
EXIT_OK, EXIT_FAULT, EXIT_INPUT, EXIT_DESIGN, EXIT_LOST, EXIT_REFUSED, EXIT_TIMEOUT = 0, 1, 2, 3, 4, 5, 124


def _supervise(args, specs, env, log_dir, summary_path, started_path, record, bag, run) -> int:
    """Start the nodes, watch them (every 50 ms), stop them, report. A node that dies before
    the flight started ends the run (exit 4, or the design node's own refusal 3); after the
    start only the simulator's death ends it (exit 4, no summary): the others' deaths are
    faults that the simulator records in the flight (heartbeats, within 2 s) and the flight
    goes on. Every detection is written to LOG_DIR/nrv_fly.json (unix times)."""
    from nrv_sim.tools.cli import format_report  # lazy: keeps numba (the flight kernel) off start-up
    procs: list[Proc] = []
    old = {}
    record_log = {"run": run, "pid": os.getpid(), "started_unix": time.time(), "detections": []}

    def note(what: str, **kw):
        d = {"what": what, "unix": time.time(), **kw}
        record_log["detections"].append(d)
        print(f"nrv fly: {what}", file=sys.stderr, flush=True)

    def on_signal(signum, frame):
        raise _Signalled(signum)
    for s in (signal.SIGINT, signal.SIGTERM):
        old[s] = signal.signal(s, on_signal)
    t0 = time.monotonic()
    outcome, code = None, EXIT_FAULT
    try:
        live = args.live_launcher
        if live:   # first: serving before the flight starts; the flight never waits on it after that
            # recording: the live node serves what the recorder writes (nrv_sim.ros.live_tee)
            procs.append(Proc("live", live.argv(sys.executable, log_dir, tee=record), env, log_dir / "live.log"))
        for name, argv in specs:
            if live and name == ("recorder" if record else "sim"):
                live.wait_ready(procs[0], argv)   # bounded; the recorder's tee, or the sim's subscriber count
            procs.append(Proc(name, argv, env, log_dir / f"{name}.log"))
        (log_dir / "procs.json").write_text(json.dumps({p.name: p.p.pid for p in procs}))
        by = {p.name: p for p in procs}
        done_early = False
        while True:
            started = started_path.exists()
            if started and not done_early and summary_path.exists():
                # the flight is over (the simulator saved its summary): the timer and the design node
                # are stopped now, beside the simulator's delivery and linger and the recorder's end,
                # instead of after them (their stops took ~0.7 s one after the other)
                done_early = True
                for p in procs:
                    if p.name in ("timers", "design") and p.poll() is None:
                        p.signal_group(signal.SIGINT)
            for p in procs:
                if p.exit_seen_unix is None and p.poll() is not None:
                    p.exit_seen_unix = time.time()
                    if p.name != "sim" and (p.p.returncode != 0 or (started and not summary_path.exists())):
                        note(f"the {p.name} node {'died' if p.p.returncode else 'exited'} ({p.how()}) "
                             f"{'during the flight' if started else 'before the flight started'}",
                             node=p.name, returncode=p.p.returncode, started=started)
            rc_sim = by["sim"].p.returncode
            if rc_sim is not None:
                outcome = "sim_exit"
                if "recorder" in by and summary_path.exists() and by["recorder"].poll() is None:
                    wait_for_recorder(by["recorder"], bag)
                elif not summary_path.exists():
                    note(f"the simulator {'died' if rc_sim < 0 else 'ended'} ({by['sim'].how()}) without a flight summary",
                         node="sim", returncode=rc_sim, started=started)
                break
            if not started:
                dead = [p for p in procs if p.name not in ("sim", "live") and p.p.returncode is not None
                        and not summary_path.exists()]
                if dead:
                    p = dead[0]
                    if p.name == "design" and p.p.returncode in (2, 3, 4, 5):
                        outcome, code = "design_failed", (EXIT_DESIGN if p.p.returncode in (3, 4) else EXIT_FAULT)
                    else:
                        outcome, code = "startup_failed", EXIT_LOST
                    break
            if time.monotonic() - t0 > args.timeout_s:
                outcome, code = "timeout", EXIT_TIMEOUT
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
            print(f"--- {p.name} ({p.how()}) log {p.log_path}:\n{p.tail()}", file=sys.stderr)

    def finish(c: int, keep_logs: bool = True) -> int:
        record_log.update(outcome=outcome, exit_status=c, exits={p.name: p.p.returncode for p in procs},
                          wall_s=round(wall, 3))
        try:
            (log_dir / "nrv_fly.json").write_text(json.dumps(record_log, indent=2))
        except OSError:
            pass
        if not keep_logs and not args.log_dir:
            import shutil
            shutil.rmtree(log_dir, ignore_errors=True)
        return c

    if outcome == "design_failed":
        print(f"nrv fly: the design node failed ({by['design'].how()}): the design was not pushed", file=sys.stderr)
        dump_logs()
        return finish(code)
    if outcome == "startup_failed":
        dead = [p for p in procs if p.name != "sim" and p.p.returncode is not None and p.exit_seen_unix]
        who = ", ".join(f"the {p.name} node ({p.how()})" for p in dead) or "a node"
        print(f"nrv fly: FAULT: {who} died before the flight started: nothing was flown (exit {EXIT_LOST})", file=sys.stderr)
        dump_logs()
        return finish(EXIT_LOST)
    if outcome == "timeout":
        print(f"nrv fly: timeout after {args.timeout_s:g} s", file=sys.stderr)
        dump_logs()
        return finish(code)
    if not summary_path.exists():
        if outcome == "signal":
            return finish(code)
        rc_sim = by["sim"].p.returncode
        if rc_sim == 2:
            print("nrv fly: the simulator refused its input", file=sys.stderr)
            dump_logs()
            return finish(EXIT_INPUT)
        if rc_sim == 3:
            print("nrv fly: refused by the simulator: another run's nodes are on this ROS domain", file=sys.stderr)
            dump_logs()
            return finish(EXIT_REFUSED)
        print(f"nrv fly: FAULT: the simulator ended without a summary ({by['sim'].how()}): the flight is lost "
              f"(exit {EXIT_LOST})" + (f"; the bag {bag} is incomplete: recover it with `nrv salvage {bag}`"
                                       if record and bag.exists() else ""), file=sys.stderr)
        dump_logs()
        return finish(EXIT_LOST)
    summary = json.loads(summary_path.read_text())
    ros = summary.setdefault("ros", {})
    ros["nrv_fly_wall_s"] = round(wall, 3)
    ros["exit_codes"] = {p.name: p.p.returncode for p in procs}
    ros["logs"] = str(log_dir)
    ros["supervisor"] = record_log["detections"]
    if args.live_launcher:
        ros["live"] = args.live_launcher.report(by.get("live"))
    bag_ok = True
    if record:
        rec = by.get("recorder")
        bag_ok = rec is not None and rec.p.returncode == 0
        summary["bag_complete"] = bag_ok
        if bag.exists():
            summary["bag"] = str(bag)
    # the summary is saved (LOG_DIR/summary.json, kept) whatever happens next
    summary_path.write_text(json.dumps(summary, indent=2))
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_report(summary))
        print(f"ROS 2: {ros.get('exchanges')} exchanges, {ros.get('states_published')} states, flight "
              f"{ros.get('flight_wall_s')} s wall (per phase: {ros.get('wall_s')}), nrv fly {wall:.2f} s wall")
        if summary.get("bag"):
            print(f"bag: {summary['bag']}" + ("" if bag_ok else " (INCOMPLETE)"))
        for f in summary.get("faults") or []:
            print(f"FAULT at t = {f['t_s']:.3f} s ({f.get('node', '?')}, {f.get('phase', '?')}): {f['reason']}; "
                  f"effect: {f.get('effect', '')}")
    print(f"nrv fly: summary saved in {summary_path}", file=sys.stderr)
    if args.verbose:
        dump_logs()
    if outcome == "signal":
        print(f"nrv fly: interrupted after the flight had ended (exit {code})", file=sys.stderr)
        return finish(code)
    if record and not bag_ok:
        print(f"nrv fly: the bag {bag} is INCOMPLETE (recorder {by['recorder'].how()})"
              + (f": recover it with `nrv salvage {bag}`" if by["recorder"].p.returncode not in (0, 1) else ""),
              file=sys.stderr)
    if summary.get("fault"):
        print("nrv fly: the run ended with a fault (see above)", file=sys.stderr)
        return finish(EXIT_FAULT)
    if record and not bag_ok:
        return finish(EXIT_FAULT)
    return finish(EXIT_OK, keep_logs=False)


# ----------------------------------------------------------------------------- main
def add_bag_parsers(sub):
    analysis_cli.add_subcommands(sub)      # replay, analyze, salvage, check


#: subcommand parser builders (see the module docstring)
SUBCOMMANDS = [add_fly_parser, add_bag_parsers]


def build_parser() -> argparse.ArgumentParser:
    ap = ArgumentParser(prog="nrv", description="NRV closed-loop flight system (ROS 2).")
    sub = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(sub)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return run_cli(args.func, args)


if __name__ == "__main__":
    sys.exit(main())
