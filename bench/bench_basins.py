"""Benchmark of the global outer search (issue 32): the wall time of `python -m nrv_design.optimize
--method paper --no-certify` (grid + polish of every basin) from three starts, the basin table and
the chosen design of each, then the same for the default `--method certified` (one certified SLSQP
per seed: minutes; `--quick` leaves it out).

    python bench/bench_basins.py [--quick]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from nrv_design import optimize  # noqa: E402
from nrv_design.core import Progress, Stats  # noqa: E402

STARTS = (None, (-29.5, 2.4, 9.0), (-25.5, 4.0, 7.0))     # None: the default run (the paper's point)


def one(argv):
    args = optimize.build_parser().parse_args(argv)
    optimize._check(args)
    t = time.perf_counter()
    r = optimize.run(args, Progress(enabled=False))
    return r, time.perf_counter() - t


def table(method, runs):
    print(f"\n{method}: the chosen design from each start")
    for label, r, wall in runs:
        d = r["design"]
        ph = ", ".join(f"{k} {v:.2f} s" for k, v in Stats.phases.items()) if r is runs[-1][1] else ""
        print(f"  {label:28s} gamma0 {d.gamma0_deg:8.3f} deg  t_sep {d.t_sep_s:6.3f} s  t_cd {d.t_cd_s:6.3f} s   "
              f"wall {wall:6.2f} s  {ph}")
    z = [(r["design"].gamma0_deg, r["design"].t_sep_s, r["design"].t_cd_s) for _, r, _ in runs]
    spread = [max(v[i] for v in z) - min(v[i] for v in z) for i in range(3)]
    print(f"  spread over the starts: {spread[0]:.4f} deg, {spread[1]:.4f} s, {spread[2]:.4f} s "
          f"({'within' if max(spread) <= 0.01 else 'NOT within'} 0.01 deg / 0.01 s)")
    print(optimize.basin_report(runs[0][1]["basins"], title=f"{method} outer problem (default run)"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="only --method paper")
    a = ap.parse_args()
    out = "/tmp/nrv_bench_basins.json"
    runs = []
    for z in STARTS:
        extra = [] if z is None else ["--outer-start", *map(str, z)]
        r, wall = one(["--method", "paper", "--no-certify", "--out", out, *extra])
        runs.append(("default start" if z is None else f"--outer-start {' '.join(map(str, z))}", r, wall))
    table("--method paper --no-certify", runs)
    if a.quick:
        return
    runs = []
    for z in STARTS:
        extra = [] if z is None else ["--outer-start", *map(str, z)]
        r, wall = one(["--out", out, *extra] + ([] if z is None else ["--no-certify"]))
        runs.append(("default (certified)" if z is None else f"--outer-start {' '.join(map(str, z))} --no-certify",
                     r, wall))
    table("--method certified (default)", runs)


if __name__ == "__main__":
    main()
