"""Benchmark: one closed-loop ROS 2 flight, 100 kft -> touchdown, 1 ms timer resolution, 100 Hz state.

Runs `nrv fly --json --no-record` (design, timer and simulator as separate processes over DDS on
loopback, on its own ROS_DOMAIN_ID) and prints the wall time per phase, the exchanges made and the
states published. Goal: flight < 20 s wall. Usage: python bench/bench_ros_flight.py [--lockstep-dt-s 0.001]
"""
import argparse
import json
import os
import random
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lockstep-dt-s", default="0")
    ap.add_argument("--ca-before", default="nominal")
    ap.add_argument("--ca-after", default="nominal")
    a = ap.parse_args()
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randrange(60, 100)))
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "nrv.cli", "fly", "--json", "--no-record",
                        "--clock-tick-s", "0.001", "--state-rate-hz", "100", "--lockstep-dt-s", a.lockstep_dt_s,
                        "--ca-before", a.ca_before, "--ca-after", a.ca_after],
                       cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        print(r.stderr[-3000:], file=sys.stderr)
        return r.returncode
    s = json.loads(r.stdout)
    ros = s["ros"]
    print(f"closed-loop flight 100 kft -> touchdown at t = {s['touchdown']['t_s']:.3f} s (sim), "
          f"timer tick {ros['timer']['clock_tick_s']} s, state {ros['state_rate_hz']:g} Hz, "
          f"lockstep {ros['lockstep_dt_s']:g} s, ROS_DOMAIN_ID {ros['ros_domain_id']}")
    for k, v in ros["wall_s"].items():
        print(f"  wall {k:<14} {v:8.3f} s")
    print(f"  flight (sim node, start -> touchdown) {ros['flight_wall_s']:.3f} s wall   [goal < 20 s]")
    print(f"  nrv fly total (process start -> all stopped) {wall:.3f} s wall")
    print(f"  exchanges {ros['exchanges']}, states published {ros['states_published']}, "
          f"exchange wait {ros['exchange_wait_wall_s']:.3f} s (max {ros['exchange_wait_max_wall_s']:.4f} s), "
          f"flow-control wait {ros['flow_control_wait_wall_s']:.3f} s")
    print(f"  q at deployment {s['deployment']['q_psf']:.2f} psf at t = {s['deployment']['t_s']:.3f} s; "
          f"criteria {'PASS' if s['criteria']['all_pass'] else 'FAIL'}")
    try:
        print(f"  machine load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    except OSError:
        pass
    return 0 if ros["flight_wall_s"] < 20 else 1


if __name__ == "__main__":
    sys.exit(main())
