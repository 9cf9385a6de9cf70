"""Benchmark: one closed-loop ROS 2 flight, 100 kft -> touchdown, 1 ms timer resolution, 100 Hz state.

Runs `nrv fly --json` (design, timer, simulator and, by default, the recorder as separate processes
over DDS on loopback, on its own ROS_DOMAIN_ID, the bag in a temp dir) and prints the wall time per
phase, the flight wall, the total wall of `nrv fly`, the states published per second of flight wall,
the exchanges and each node's CPU time. Targets (issue 31, on the 2-core machine): flight <= 5 s,
total <= 10 s with the recorder on. A benchmark, not a test: the figures depend on the machine's load
(printed). Usage: python bench/bench_ros_flight.py [--no-record] [--runs N] [--lockstep-dt-s 0.001]
"""
import argparse
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def node_cpu_s(pid: int):
    """utime + stime of a live process, s (None once it is gone)."""
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def one_run(a, env) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="nrv-bench-"))
    logs = tmp / "logs"
    argv = [sys.executable, "-m", "nrv.cli", "fly", "--json", "--log-dir", str(logs),
            "--clock-tick-s", "0.001", "--state-rate-hz", "100", "--lockstep-dt-s", a.lockstep_dt_s,
            "--ca-before", a.ca_before, "--ca-after", a.ca_after]
    argv += ["--no-record"] if a.no_record else ["--bag", str(tmp / "bag")]
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    p = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    cpu, pids = {}, None
    while p.poll() is None:       # each node's CPU time, sampled until it exits
        if pids is None and (logs / "procs.json").exists():
            try:
                pids = json.loads((logs / "procs.json").read_text())
            except ValueError:
                pass
        for name, pid in (pids or {}).items():
            c = node_cpu_s(pid)
            if c is not None:
                cpu[name] = c
        time.sleep(0.02)
    out, err = p.communicate()
    wall = time.perf_counter() - t0
    shutil.rmtree(tmp, ignore_errors=True)
    if p.returncode != 0:
        print(err[-3000:], file=sys.stderr)
        raise SystemExit(p.returncode)
    s = json.loads(out)
    ros = s["ros"]
    return {"summary": s, "ros": ros, "wall": wall, "cpu": cpu, "load": (load0, os.getloadavg()[0])}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lockstep-dt-s", default="0")
    ap.add_argument("--ca-before", default="nominal")
    ap.add_argument("--ca-after", default="nominal")
    ap.add_argument("--no-record", action="store_true", help="without the recorder")
    ap.add_argument("--runs", type=int, default=1, help="flights in a row (default 1)")
    a = ap.parse_args()
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randrange(60, 100)))
    ok = True
    for k in range(a.runs):
        r = one_run(a, env)
        s, ros, wall = r["summary"], r["ros"], r["wall"]
        n = ros["states_published"]
        print(f"run {k + 1}: closed-loop flight 100 kft -> touchdown at t = {s['touchdown']['t_s']:.3f} s (sim), "
              f"timer tick {ros['timer']['clock_tick_s']} s, state {ros['state_rate_hz']:g} Hz, "
              f"lockstep {ros['lockstep_dt_s']:g} s, recorder {'off' if a.no_record else 'on'}, "
              f"ROS_DOMAIN_ID {ros['ros_domain_id']}")
        print("  wall per phase: " + ", ".join(f"{k} {v:.3f} s" for k, v in ros["wall_s"].items()))
        print(f"  flight wall (sim node, start -> touchdown) {ros['flight_wall_s']:.3f} s   [target <= 5 s]")
        print(f"  nrv fly total (process start -> all stopped) {wall:.3f} s   [target <= 10 s]")
        print(f"  {n} states, {n / ros['flight_wall_s']:,.0f} states/s of flight wall; exchanges {ros['exchanges']}, "
              f"exchange wait {ros['exchange_wait_wall_s']:.3f} s (max {ros['exchange_wait_max_wall_s']:.4f} s), "
              f"flow-control wait {ros['flow_control_wait_wall_s']:.3f} s")
        print("  CPU s per node: " + ", ".join(f"{k} {v:.2f}" for k, v in sorted(r["cpu"].items())))
        print(f"  q at deployment {s['deployment']['q_psf']:.2f} psf at t = {s['deployment']['t_s']:.3f} s; "
              f"criteria {'PASS' if s['criteria']['all_pass'] else 'FAIL'}; bag complete {s.get('bag_complete', 'n/a')}")
        print(f"  machine load average {r['load'][0]:.2f} -> {r['load'][1]:.2f} on {os.cpu_count()} CPUs")
        ok = ok and ros["flight_wall_s"] <= 5.0 and wall <= 10.0
    return 0


if __name__ == "__main__":
    sys.exit(main())
