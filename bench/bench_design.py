"""Benchmark of nrv_design: the default run (phases, trajectories flown) and the same inner
evaluation (one sin^2 central-difference stencil, 13 histories, and one bang-bang zooming round,
50 switch-time candidates) batched vs plain scipy solve_ivp one trajectory at a time.

    python bench/bench_design.py          (< 60 s)
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from nrv_sim import designfile, units as u  # noqa: E402
from nrv_sim.config import load_mission  # noqa: E402
from nrv_design import optimize  # noqa: E402
from results import record  # noqa: E402  (bench/results.py: bench/results.json)
from nrv_design.core import PAPER, Design, Stats, fly  # noqa: E402
from nrv_design.inner import history_from_b  # noqa: E402
from nrv_design.pontryagin import dynamics  # noqa: E402


def solve_ivp_one(m, atm, hist, lane, d=PAPER, rtol=1e-7):
    """q at chute deployment of lane ``lane`` of a history with scipy: full vehicle to the arming
    event (A_x rising through the threshold; a jump at a breakpoint arms at the breakpoint), then
    the fixed timer delays. Breakpoints of the history split the integration."""
    L = np.array([lane])

    def frac_of(t, x, seg):       # the history's bound fraction (C_min -> 0, C_max -> 1)
        return np.asarray(hist.ca(np.array([t]), L, np.array([bool(seg)]), 0.0, 0.5, 1.0), float).reshape(1)

    def rhs(seg):
        return lambda t, x: dynamics(m, atm, x.reshape(3, 1), seg, frac_of(t, x, seg))[0][:, 0]

    def ax(t, x, seg):
        return dynamics(m, atm, np.asarray(x, float).reshape(3, 1), seg, frac_of(t, x, seg))[1]["ax_g"][0]

    def legs(t0, t1, x, seg, event=None):
        """integrate [t0, t1] stopping at history breakpoints (and at the event if given)."""
        t = t0
        while t < t1:
            bp = float(hist.next_breakpoint(np.array([t]), L)[0])
            te = min(t1, bp)
            s = solve_ivp(rhs(seg), (t, te), x, events=event, rtol=rtol, atol=1e-6)
            if event is not None and s.t_events[0].size:
                return s.t_events[0][0], s.y_events[0][0], True
            x, t = s.y[:, -1], te
            if event is not None and ax(t + 1e-12, x, seg) >= d.threshold_g:     # a jump arms at the breakpoint
                return t, x, True
        return t, x, False
    arm = lambda t, x: ax(t, x, 0) - d.threshold_g  # noqa: E731
    arm.terminal, arm.direction = True, 1
    ini = m.initial
    x0 = np.array([ini.altitude_m, ini.velocity_mps, u.deg_to_rad(d.gamma0_deg)])
    ta, xa, ok = legs(0.0, 100.0, x0, 0, arm)
    _, xs, _ = legs(ta, ta + d.t_sep_s, xa, 0)
    _, xf, _ = legs(ta + d.t_sep_s, ta + d.t_sep_s + d.t_cd_s, xs, 1)
    rho = atm.density_sound_viscosity(np.array([xf[0]]))[0][0]
    return 0.5 * rho * xf[1] ** 2


def main():
    t_all = time.perf_counter()
    m = load_mission()
    t = time.perf_counter()
    design_file = "/tmp/nrv_bench_design.json"
    optimize.run(optimize.build_parser().parse_args(["--out", design_file]),
                 optimize.Progress(enabled=False))
    wall = time.perf_counter() - t
    print(f"default run: {wall:.2f} s wall, {Stats.trajectories} trajectories in {Stats.batches} batches")
    figures = {"default_run_wall_s": round(wall, 2), "trajectories": Stats.trajectories, "batches": Stats.batches,
               "phases_s": {k: round(v, 2) for k, v in Stats.phases.items()}}
    for k, v in Stats.phases.items():
        print(f"  {k:18s} {v:6.2f} s")
    import json
    with open(design_file) as f:
        doc = json.load(f)
    pr, dd = doc["predicted"], designfile.design_point(doc)
    print(f"  design gamma0 {dd['gamma0_deg']:.3f} deg, t_sep {dd['t_sep_s']:.3f} s, t_cd {dd['t_cd_s']:.3f} s; certified "
          f"q {pr['q_min_psf']:.1f}..{pr['q_max_psf']:.1f} psf, lowest deployment {pr.get('h_deploy_min_ft', float('nan')):.1f} ft "
          f"({pr.get('h_deploy_min_source')}); {'ABOVE' if pr.get('h_deploy_min_ft', 0) >= 1500 else 'BELOW'} the 1500 ft floor")
    # 1. one sin^2 stencil (13 histories)
    b = np.array([0.9, 0.3, -0.2, 0.7, 0.2, 0.1])
    B = np.vstack([b] + [b + 2e-3 * e for e in np.eye(6)] + [b - 2e-3 * e for e in np.eye(6)])
    cases = [("sin^2 stencil (13 histories)", history_from_b(B, 2), 13, PAPER)]
    # 2. one bang-bang zooming round (50 candidates, q_max structure around the arming window)
    from nrv_design.bangbang import BBProblem, bb_history
    D = Design(-27.5655, 2.5501, 8.1899)
    S = np.column_stack([np.linspace(5.9, 6.4, 50), np.full(50, 8.19)])
    cases.append(("bang-bang round (50 candidates)", bb_history([BBProblem(D, "max")] * 50, S), 50, D))
    for name, hist, n, d in cases:
        t = time.perf_counter()
        fl = fly(m, hist, gamma0_deg=d.gamma0_deg, t_sep_s=d.t_sep_s, t_cd_s=d.t_cd_s, threshold_g=d.threshold_g,
                 n=n, rtol=1e-7)
        tb = time.perf_counter() - t
        qb = fl.state("chute_deploy")["q_pa"]
        t = time.perf_counter()
        qs = np.array([solve_ivp_one(m, fl.flight.atm, hist, k, d) for k in range(n)])
        ts = time.perf_counter() - t
        dq = float(u.pa_to_psf(np.max(np.abs(qs - qb))))
        print(f"{name}: batched {tb:.2f} s, solve_ivp one at a time {ts:.2f} s (x{ts / tb:.1f}); "
              f"max |dq| {dq:.2f} psf")
        figures[name] = {"batched_s": round(tb, 3), "solve_ivp_s": round(ts, 3), "max_dq_psf": round(dq, 3)}
    figures["bench_wall_s"] = round(time.perf_counter() - t_all, 1)
    print(f"bench wall {figures['bench_wall_s']:.1f} s")
    record("bench_design", figures)


if __name__ == "__main__":
    main()
