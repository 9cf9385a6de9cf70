"""Outer problem: the timer settings and entry angle (the paper's G minimisation).

Design z = (gamma0_deg, t_sep_s, t_cd_s) (threshold fixed, default 35 g). The paper's
decomposition: the extremal structure is held fixed while the design moves (lanes
BoundSelect(max, min) -> q_max and BoundSelect(min, max) -> q_min), then the inner problem is
re-solved at the optimum (``optimize.py``) to confirm the structure.

Every evaluation is ONE batch: the design and its 2*3 central-difference neighbours, each with
the two extremal lanes and two "peak-q" lanes (before-separation history max / min, flown
without an early separation) that give the time from arming to peak q. SLSQP (scipy) with the
constraints
    t_sep - max_h (t_peak,h - t_arm,h) >= 0   (separation after peak q for every history),
    h_deploy,h - 1500 ft >= 0                  (each extremal),
    gamma0 in [-30, -25] deg, t_cd >= 0.5 s (t_cd > 0).
Objectives: "G" (the paper's), "minimax" (min max |q - q_d|), "margin" (max the distance of
[q_min, q_max] inside the 800-2400 psf window); the last two as epigraph problems.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from nrv_sim import units as u
from nrv_sim.history import BoundSelect

from .core import Q_D_PSF, Design, fly

STEP = np.array([0.01, 0.005, 0.005])          # central-difference steps (deg, s, s)
SCALE = 1000.0                                  # psf


@dataclass
class OuterOptions:
    objective: str = "G"
    q_d_psf: float = Q_D_PSF
    window_psf: tuple = (800.0, 2400.0)
    gamma0_bounds_deg: tuple = (-30.0, -25.0)
    t_sep_bounds_s: tuple = (0.0, 10.0)
    t_cd_bounds_s: tuple = (0.5, 30.0)
    h_min_ft: float = 1500.0
    threshold_g: float = 35.0
    rtol: float = 1e-7
    maxiter: int = 40
    structure: tuple = (("max", "min"), ("min", "max"))   # (before, after) for q_max, q_min
    uncertainty: dict = field(default_factory=dict)      # corner scales, see worst_case_lanes


@dataclass
class OuterResult:
    design: Design
    q_max_psf: float
    q_min_psf: float
    h_max_ft: float
    h_min_ft: float
    G: float
    peak_delay_s: float
    active: list
    constraints: dict
    success: bool
    message: str
    iterations: int
    evaluations: int
    history: list


def corners(unc: dict):
    """Uncertainty corners (lane multipliers): density, mass, V0 (m/s offset), gamma0 (deg offset),
    clock ppm, threshold offset g. Each switchable; corners = the +/- combinations of the enabled ones."""
    keys = [k for k in ("density", "mass", "v0", "gamma0", "clock_ppm", "threshold_g") if unc.get(k)]
    if not keys:
        return [dict()]
    import itertools
    out = []
    for signs in itertools.product((-1, 1), repeat=len(keys)):
        out.append({k: s * unc[k] for k, s in zip(keys, signs)})
    return out


class Evaluator:
    def __init__(self, m, opt: OuterOptions):
        self.m, self.opt = m, opt
        self.cache = {}
        self.n_eval = 0
        self.corners = corners(opt.uncertainty)

    def batch(self, Z):
        """q_max, q_min (psf), h (ft) of each extremal, peak delay (s) for rows of Z, one batch.

        With uncertainty corners, q_max is the max over corners of the max-structure lanes,
        q_min the min over corners of the min-structure lanes (worst case combined)."""
        from nrv_timers.core import HardwareModel
        Z = np.atleast_2d(Z)
        k, C = Z.shape[0], len(self.corners)
        (b1, a1), (b2, a2) = self.opt.structure
        before, after, g0, ts, tc, ds, ms, v0, hw = [], [], [], [], [], [], [], [], []
        V0 = self.m.initial.velocity_mps
        for z in Z:
            for c in self.corners:
                for b, a in ((b1, a1), (b2, a2)):
                    before.append(b), after.append(a)
                    g0.append(z[0] + c.get("gamma0", 0.0)), ts.append(z[1]), tc.append(z[2])
                    ds.append(1 + c.get("density", 0.0)), ms.append(1 + c.get("mass", 0.0))
                    v0.append(V0 + c.get("v0", 0.0))
                    hw.append(HardwareModel(clock_drift_ppm=c.get("clock_ppm", 0.0),
                                            threshold_offset_g=c.get("threshold_g", 0.0)))
            for b in ("max", "min"):           # peak-q lanes: separation long after peak q
                before.append(b), after.append("nominal")
                g0.append(z[0]), ts.append(6.0), tc.append(0.01), ds.append(1.0), ms.append(1.0)
                v0.append(V0), hw.append(HardwareModel())
        n = len(before)
        fl = fly(self.m, BoundSelect(before, after), gamma0_deg=np.array(g0), t_sep_s=np.array(ts),
                 t_cd_s=np.array(tc), threshold_g=self.opt.threshold_g, rtol=self.opt.rtol, n=n,
                 density_scale=np.array(ds), mass_scale=np.array(ms), velocity0_mps=np.array(v0), hardware=hw)
        self.n_eval += 1
        per = 2 * C + 2
        q = u.pa_to_psf(fl.ev_state["chute_deploy"]["q_pa"]).reshape(k, per)
        h = u.m_to_ft(fl.ev_state["chute_deploy"]["altitude_m"] - self.m.criteria.ground_altitude_m).reshape(k, per)
        delay = (fl.ev_t["peak_q"] - fl.ev_t["armed"]).reshape(k, per)
        qx, qn = q[:, 0:2 * C:2], q[:, 1:2 * C:2]
        hx, hn = h[:, 0:2 * C:2], h[:, 1:2 * C:2]
        return {"q_max": qx.max(axis=1), "q_min": qn.min(axis=1), "h_max": hx.min(axis=1),
                "h_min": hn.min(axis=1), "delay": np.nanmax(delay[:, 2 * C:], axis=1), "fl": fl}

    def stencil(self, z):
        key = tuple(np.round(z, 12))
        if key in self.cache:
            return self.cache[key]
        Z = [z] + [z + s * e for s, e in zip(STEP, np.eye(3))] + [z - s * e for s, e in zip(STEP, np.eye(3))]
        r = self.batch(np.array(Z))
        out = {}
        for name in ("q_max", "q_min", "h_max", "h_min", "delay"):
            v = r[name]
            out[name] = float(v[0])
            out["d" + name] = (v[1:4] - v[4:7]) / (2 * STEP)
        self.cache[key] = out
        return out


def solve_outer(m, start: Design, opt: OuterOptions | None = None, progress=None) -> OuterResult:
    opt = opt or OuterOptions()
    ev = Evaluator(m, opt)
    qd = opt.q_d_psf
    lo_w, hi_w = opt.window_psf
    epi = opt.objective in ("minimax", "margin")
    hist = []

    def split(x):
        return (x[:3], x[3]) if epi else (x, None)

    def fun(x):
        z, s = split(x)
        r = ev.stencil(z)
        if epi:
            return s if opt.objective == "minimax" else -s
        return ((r["q_max"] - qd) ** 2 + (r["q_min"] - qd) ** 2) / SCALE ** 2

    def jac(x):
        z, s = split(x)
        r = ev.stencil(z)
        if epi:
            return np.array([0, 0, 0, 1.0 if opt.objective == "minimax" else -1.0])
        return (2 * (r["q_max"] - qd) * r["dq_max"] + 2 * (r["q_min"] - qd) * r["dq_min"]) / SCALE ** 2

    def cons(x):
        z, s = split(x)
        r = ev.stencil(z)
        c = [z[1] - r["delay"], (r["h_max"] - opt.h_min_ft) / SCALE, (r["h_min"] - opt.h_min_ft) / SCALE]
        if opt.objective == "minimax":
            c += [s - (r["q_max"] - qd) / SCALE, s - (qd - r["q_min"]) / SCALE]
        elif opt.objective == "margin":
            c += [(r["q_min"] - lo_w) / SCALE - s, (hi_w - r["q_max"]) / SCALE - s]
        return np.array(c)

    def cjac(x):
        z, s = split(x)
        r = ev.stencil(z)
        rows = [np.array([0, 1.0, 0]) - r["ddelay"], r["dh_max"] / SCALE, r["dh_min"] / SCALE]
        if epi:
            rows = [np.append(v, 0.0) for v in rows]
        if opt.objective == "minimax":
            rows += [np.append(-r["dq_max"] / SCALE, 1.0), np.append(r["dq_min"] / SCALE, 1.0)]
        elif opt.objective == "margin":
            rows += [np.append(r["dq_min"] / SCALE, -1.0), np.append(-r["dq_max"] / SCALE, -1.0)]
        return np.array(rows)

    def cb(x):
        z, _ = split(x)
        r = ev.stencil(z)
        hist.append((z.tolist(), r["q_max"], r["q_min"]))
        if progress:
            progress(f"outer iteration {len(hist)}: gamma0 {z[0]:.3f} deg, t_sep {z[1]:.3f} s, t_cd {z[2]:.3f} s, "
                     f"q_max {r['q_max']:.0f}, q_min {r['q_min']:.0f} psf")

    z0 = np.array([start.gamma0_deg, start.t_sep_s, start.t_cd_s], float)
    # start feasible in t_sep (separation after peak q)
    r0 = ev.stencil(z0)
    z0[1] = max(z0[1], r0["delay"] + 0.01)
    bounds = [opt.gamma0_bounds_deg, opt.t_sep_bounds_s, opt.t_cd_bounds_s]
    x0 = z0
    if epi:
        r0 = ev.stencil(z0)
        s0 = (max(r0["q_max"] - qd, qd - r0["q_min"]) if opt.objective == "minimax"
              else min(r0["q_min"] - lo_w, hi_w - r0["q_max"])) / SCALE
        x0 = np.append(z0, s0)
        bounds.append((-10.0, 10.0))
    sol = minimize(fun, x0, jac=jac, method="SLSQP", bounds=bounds, callback=cb,
                   constraints=[{"type": "ineq", "fun": cons, "jac": cjac}],
                   options={"maxiter": opt.maxiter, "ftol": 1e-10})
    z, _ = split(sol.x)
    r = ev.stencil(z)
    G = (r["q_max"] - qd) ** 2 + (r["q_min"] - qd) ** 2
    c = cons(sol.x)
    active = []
    names = ["gamma0_deg", "t_sep_s", "t_cd_s"]
    for i, (lo, hi) in enumerate(bounds[:3]):
        if abs(z[i] - lo) < 1e-4 * max(1, abs(lo)):
            active.append(f"{names[i]} at lower bound {lo:g}")
        if abs(z[i] - hi) < 1e-4 * max(1, abs(hi)):
            active.append(f"{names[i]} at upper bound {hi:g}")
    cn = ["t_sep >= arming-to-peak-q", "deployment altitude (q_max extremal) >= 1500 ft",
          "deployment altitude (q_min extremal) >= 1500 ft"]
    for name, v in zip(cn, c[:3]):
        if v < 2e-3:
            active.append(name)
    d = Design(float(z[0]), float(z[1]), float(z[2]), opt.threshold_g)
    return OuterResult(d, r["q_max"], r["q_min"], r["h_max"], r["h_min"], float(G), r["delay"], active,
                       {"t_sep_minus_peak_delay_s": float(c[0]), "h_max_margin_ft": float(c[1] * SCALE),
                        "h_min_margin_ft": float(c[2] * SCALE)},
                       bool(sol.success), str(sol.message), int(sol.nit), ev.n_eval, hist)
