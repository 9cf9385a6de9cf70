"""Benchmark of nrv_design: default run phases, trajectories flown, and one inner stencil
(13 sin^2 histories) batched vs plain scipy solve_ivp one trajectory at a time."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from nrv_sim import units as u  # noqa: E402
from nrv_sim.config import load_mission  # noqa: E402
from nrv_design import optimize  # noqa: E402
from nrv_design.core import PAPER, Stats, fly  # noqa: E402
from nrv_design.inner import T_SCALE, history_from_b  # noqa: E402
from nrv_design.pontryagin import dynamics  # noqa: E402


def solve_ivp_one(m, atm, b, d=PAPER, rtol=1e-7):
    """q at chute deployment for one sin^2 history with scipy (arming event, then fixed times)."""
    def frac(t, seg):
        c = b[seg * 3:(seg + 1) * 3]
        p = c[0] + c[1] * t / T_SCALE + c[2] * (t / T_SCALE) ** 2
        return np.sin(p) ** 2

    def rhs(seg):
        def f(t, x):
            return dynamics(m, atm, x.reshape(3, 1), seg, np.array([frac(t, seg)]))[0][:, 0]
        return f

    def arm(t, x):
        return dynamics(m, atm, np.asarray(x, float).reshape(3, 1), 0, np.array([frac(t, 0)]))[1]["ax_g"][0] - d.threshold_g
    arm.terminal, arm.direction = True, 1
    ini = m.initial
    x0 = [ini.altitude_m, ini.velocity_mps, u.deg_to_rad(d.gamma0_deg)]
    s1 = solve_ivp(rhs(0), (0, 100), x0, events=arm, rtol=rtol, atol=1e-6)
    ta = s1.t_events[0][0]
    s2 = solve_ivp(rhs(0), (ta, ta + d.t_sep_s), s1.y_events[0][0], rtol=rtol, atol=1e-6)
    s3 = solve_ivp(rhs(1), (ta + d.t_sep_s, ta + d.t_sep_s + d.t_cd_s), s2.y[:, -1], rtol=rtol, atol=1e-6)
    h, V = s3.y[0, -1], s3.y[1, -1]
    rho = atm.density_sound_viscosity(np.array([h]))[0][0]
    return 0.5 * rho * V * V


def main():
    m = load_mission()
    t = time.perf_counter()
    r = optimize.run(optimize.build_parser().parse_args(["--out", "/tmp/nrv_bench_design.json"]),
                     optimize.Progress(enabled=False))
    wall = time.perf_counter() - t
    print(f"default run: {wall:.2f} s wall, {Stats.trajectories} trajectories in {Stats.batches} batches")
    for k, v in Stats.phases.items():
        print(f"  {k:18s} {v:6.2f} s")
    b = np.array([0.9, 0.3, -0.2, 0.7, 0.2, 0.1])
    B = np.vstack([b] + [b + 2e-3 * e for e in np.eye(6)] + [b - 2e-3 * e for e in np.eye(6)])
    t = time.perf_counter()
    fl = fly(m, history_from_b(B, 2), gamma0_deg=PAPER.gamma0_deg, t_sep_s=PAPER.t_sep_s, t_cd_s=PAPER.t_cd_s,
             threshold_g=PAPER.threshold_g, n=13, rtol=1e-7)
    tb = time.perf_counter() - t
    qb = fl.ev_state["chute_deploy"]["q_pa"]
    t = time.perf_counter()
    qs = np.array([solve_ivp_one(m, fl.atm, x) for x in B])
    ts = time.perf_counter() - t
    print(f"one inner stencil (13 histories): batched {tb:.2f} s, solve_ivp one at a time {ts:.2f} s "
          f"(x{ts / tb:.1f}); max |dq| {u.pa_to_psf(np.max(np.abs(qs - qb))):.2f} psf")


if __name__ == "__main__":
    main()
