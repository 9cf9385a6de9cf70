"""Benchmark of the inner OCP (nrv_design.ocp): cold multi-start solves of both senses at the
decomposition design, then warm-started solves at a nearby design (what the design optimiser does),
with the time per phase, IPOPT iterations and the exact-event re-fly gap. Run once:
    python bench/bench_ocp.py
"""
from __future__ import annotations

import time

from nrv_sim.config import DEFAULT_MISSION, load_mission

from nrv_design import ocp
from nrv_design.core import Design


def main():
    m = load_mission(DEFAULT_MISSION)
    d0 = Design(-27.57, 2.55, 8.19, 35.0)
    d1 = Design(-27.60, 2.56, 8.20, 35.0)
    t0 = time.perf_counter()
    cold = ocp.solve_both(m, d0)
    t_cold = time.perf_counter() - t0
    for s, r in cold.items():
        print(f"cold {s}: q = {r.q_psf:.3f} psf, re-fly gap {r.refly['gap_psf']:+.4f} psf, "
              f"{sum(x.get('iterations', 0) for x in r.starts)} IPOPT iterations over {len(r.starts)} starts; "
              + ", ".join(f"{k} {v:.2f} s" for k, v in r.solve_s.items()))
    print(f"cold, both senses: {t_cold:.2f} s wall")
    t0 = time.perf_counter()
    warm = ocp.solve_both(m, d1, warm=cold, refly=False)
    t_warm = time.perf_counter() - t0
    for s, r in warm.items():
        print(f"warm {s} at {d1}: q = {r.q_psf:.3f} psf, {r.kkt['iterations']} iterations; "
              + ", ".join(f"{k} {v:.2f} s" for k, v in r.solve_s.items()))
    print(f"warm, both senses (no re-fly): {t_warm:.2f} s wall")


if __name__ == "__main__":
    main()
