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
    # one certified inner solve as nrv_design.optimize does it: the three optimal-control problems
    # (q_max, q_min, lowest deployment) from the riding start, then the independent search at its
    # default size seeded with them
    from nrv_design.search import DEFAULT_SIZE, search_worst_case
    t0 = time.perf_counter()
    r3 = {s: ocp.solve_inner_ocp(m, d0, s, starts=("riding",), refly=False) for s in ("max", "min", "hmin")}
    t_ocp = time.perf_counter() - t0
    t0 = time.perf_counter()
    sr = search_worst_case(m, d0, sense="all", seeds_histories=[r.history() for r in r3.values()])
    t_search = time.perf_counter() - t0
    lib = ocp._nlp(m, ocp.OcpOptions(), "linear").library
    print(f"certified inner solve: OCP q_max {r3['max'].q_psf:.2f} / q_min {r3['min'].q_psf:.2f} psf / lowest "
          f"deployment {r3['hmin'].h_ft:.1f} ft in {t_ocp:.2f} s + search (size {DEFAULT_SIZE}: {sr.q_max_psf:.2f} / "
          f"{sr.q_min_psf:.2f} psf / {sr.h_min_ft:.1f} ft) {t_search:.2f} s = {t_ocp + t_search:.2f} s wall "
          f"(goal 5 s; NLP {'compiled: ' + lib if lib else 'on the CasADi virtual machine'})")


if __name__ == "__main__":
    main()
