"""Trajectories per second, 100 kft -> chute deployment with exact events (issue 3).

Flies batches of designs (entry angle, timers and C_A case differ per lane) with the flight
integrator (the compiled kernel; bench_kernel.py has the full set of figures; the timed part is
``Flight.run``, the batch's construction outside it), at least 2,000 flights per size after a
first flight that loads the kernel, and a sample of the same trajectories one at a time with scipy's
solve_ivp (DOP853, rtol 1e-10) as the accuracy reference, in one run. Prints figures;
asserts nothing about time (shared, noisy machines).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from nrv_sim import units as u
from nrv_sim.batch import Flight
from nrv_sim.config import load_mission
from nrv_sim.flight import make_timer
from nrv_sim.history import BoundSelect
from nrv_sim.reference import reference_deployment

CASES = (("max", "min"), ("min", "max"), ("nominal", "nominal"), ("min", "min"), ("max", "max"))


def lanes(n, seed=1):
    rng = np.random.default_rng(seed)
    g = rng.uniform(-30.0, -25.0, n)
    ts = rng.uniform(2.3, 3.0, n)
    tc = rng.uniform(6.0, 10.0, n)
    case = rng.integers(0, len(CASES), n)
    return g, ts, tc, case


def fly_batch(m, g, ts, tc, case, rtol):
    n = g.size
    hist = BoundSelect([CASES[c][0] for c in case], [CASES[c][1] for c in case])
    fl = Flight(m, n, timer=make_timer(m, n, t_sep_s=ts, t_cd_s=tc), history=hist,
                gamma0_rad=np.radians(g), stop="chute", rtol=rtol)
    t0 = time.perf_counter()
    fl.run()
    return fl, time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=int, nargs="*", default=[1, 100, 1000, 10000])
    ap.add_argument("--rtol", type=float, default=1e-8)
    ap.add_argument("--ref-sample", type=int, default=12)
    a = ap.parse_args(argv)
    m = load_mission()
    print(f"batch integrator: Dormand-Prince 5(4), per-lane steps, rtol {a.rtol:g}; events exact")
    g, ts, tc, case = lanes(1)
    _, first = fly_batch(m, g, ts, tc, case, a.rtol)
    print(f"the process's first flight: {first:.3f} s (it loads the compiled kernel's machine code; not in the table)")
    print(f"{'lanes':>7} {'flights':>8} {'wall [s]':>9} {'traj/s':>9} {'steps':>6}")
    for n in a.sizes:
        reps = max(1, 2000 // n)        # small batches: enough flights (in batches of n) for a steady figure
        wall, steps = 0.0, 0
        for r in range(reps):
            g, ts, tc, case = lanes(n, seed=1 + r)
            fl, dt = fly_batch(m, g, ts, tc, case, a.rtol)
            wall += dt
            steps = max(steps, fl.n_steps)
        print(f"{n:>7} {n * reps:>8} {wall:>9.3f} {n * reps / wall:>9.0f} {steps:>6}")
    # accuracy against the reference on a sample of the largest batch's lanes
    g, ts, tc, case = lanes(a.sizes[-1])
    fl, _ = fly_batch(m, g, ts, tc, case, a.rtol)
    k = min(a.ref_sample, g.size)
    dq, darm, tref = [], [], 0.0
    for i in range(k):
        t0 = time.perf_counter()
        r = reference_deployment(m, ca_before=CASES[case[i]][0], ca_after=CASES[case[i]][1],
                                 gamma0_rad=np.radians(g[i]), t_sep_s=ts[i], t_cd_s=tc[i], rtol=1e-10)
        tref += time.perf_counter() - t0
        dq.append(u.pa_to_psf(fl.ev_state["chute_deploy"]["q_pa"][i] - r["q_pa"]))
        darm.append(fl.ev_t["armed"][i] - r["t_arm_s"])
    dq, darm = np.abs(dq), np.abs(darm)
    print(f"reference solve_ivp DOP853 rtol 1e-10, one trajectory at a time: {k / tref:.1f} traj/s")
    print(f"q at chute deployment vs reference: max |dq| = {dq.max():.4f} psf, mean {dq.mean():.4f} psf (goal < 0.1 psf)")
    print(f"arming time vs reference: max |dt| = {darm.max() * 1e6:.2f} us")


if __name__ == "__main__":
    main()
