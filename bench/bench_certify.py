"""Benchmark of the worst-case search (nrv_design.certify): trajectories per second, wall and CPU
time per phase and the extremes found, at the default size and at 5x, at the decomposition design.

    python bench/bench_certify.py [--design GAMMA0 T_SEP T_CD] [--seed S] [--sizes N ...]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from nrv_design.search import DEFAULT_SIZE, search_worst_case  # noqa: E402
from nrv_design.core import Design  # noqa: E402
from nrv_sim.config import DEFAULT_MISSION, load_mission  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--design", nargs=3, type=float, default=(-27.57, 2.55, 8.19), metavar=("GAMMA0", "T_SEP", "T_CD"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sizes", nargs="+", type=int, default=(DEFAULT_SIZE, 5 * DEFAULT_SIZE))
    a = ap.parse_args()
    m = load_mission(DEFAULT_MISSION)
    d = Design(*a.design)
    print(f"design gamma0 {d.gamma0_deg} deg, t_sep {d.t_sep_s} s, t_cd {d.t_cd_s} s; seed {a.seed}")
    print(f"{'size':>6} {'traj':>6} {'wall s':>7} {'cpu s':>6} {'traj/s':>7} {'q_max psf':>10} {'q_min psf':>10}  phases wall (cpu) [s]")
    for n in a.sizes:
        t0 = time.perf_counter()
        r = search_worst_case(m, d, size=n, seed=a.seed)
        wall = time.perf_counter() - t0
        ph = ", ".join(f"{k} {v:.2f} ({r.phase_cpu_s.get(k, 0):.2f})" for k, v in r.phase_s.items())
        print(f"{n:>6} {r.trajectories:>6} {wall:>7.2f} {r.cpu_s:>6.2f} {r.trajectories / wall:>7.0f} "
              f"{r.q_max_psf:>10.2f} {r.q_min_psf:>10.2f}  {ph}")
        print(f"{'':>6} q_max by {r.max.family}, q_min by {r.min.family}; paper structure "
              f"{r.boundary['q_max_psf']:.1f} / {r.boundary['q_min_psf']:.1f} psf")


if __name__ == "__main__":
    main()
