"""Inner problem: worst-case C_A histories for a given design (the paper's sin^2 method).

C_A = C_min + (C_max - C_min) sin^2 p (Eq. 2), p a polynomial in t (seconds since the start at
100 kft) on each segment (before / after separation, Eq. 4-5; degree configurable, the paper's is
2: a0..a2 before, a3..a5 after). q at chute deployment is maximised and minimised with a
quasi-Newton (BFGS, inverse-Hessian update, Armijo backtracking) method on central finite
differences. Every iteration of every start of both problems is ONE batch: for each active start
the 2P+1 perturbed histories (P = 2 (degree+1) parameters) are lanes of one Flight.

Internally the polynomial is in scaled time s = t / T_SCALE (T_SCALE = 10 s) for conditioning;
reported coefficients ``a`` are in t (a_k = b_k / T_SCALE^k), like the paper's Table 2.

The structure (which bound C_A sits on before / after separation) is *found*: it is classified
from the flown, recorded history of each converged solution (``core.classify_fraction``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from nrv_sim import units as u
from nrv_sim.history import BoundSelect, Sin2Poly

from .core import Q_REF_PA, Design, Stats, classify_fraction, fly

T_SCALE = 10.0


def to_paper(b, degree):
    """Scaled coefficients b (..., P) -> paper's a (..., P) (t in seconds), a0 and a_{q+1} mod pi."""
    b = np.asarray(b, float)
    k = np.arange(degree + 1)
    sc = np.concatenate([T_SCALE ** -k, T_SCALE ** -k])
    a = b * sc
    a[..., 0] = np.mod(a[..., 0], math.pi)
    a[..., degree + 1] = np.mod(a[..., degree + 1], math.pi)
    return a


def history_from_b(B, degree):
    """Sin2Poly for the rows of B (n, P) in scaled coefficients."""
    B = np.atleast_2d(B)
    a = B * np.concatenate([T_SCALE ** -np.arange(degree + 1)] * 2)
    return Sin2Poly(a[:, :degree + 1], a[:, degree + 1:])


@dataclass
class InnerOptions:
    degree: int = 2
    starts: int = 2            # random starts per problem, beside the deterministic mid-bound start
    seed: int = 1
    maxiter: int = 30
    fd_step: float = 2e-3      # central-difference step in scaled coefficients [rad]
    gtol: float = 2e-4         # |grad|_inf (q in units of 1000 psf per rad)
    rtol: float = 1e-8


@dataclass
class Extremal:
    sense: str                  # "max" or "min"
    b: np.ndarray               # scaled coefficients
    a: np.ndarray               # paper's coefficients (t in s)
    q_pa: float
    altitude_m: float
    iterations: int
    grad_inf: float
    structure: dict = field(default_factory=dict)
    t_arm_s: float = math.nan
    t_sep_s: float = math.nan
    t_cd_s: float = math.nan
    start: int = 0


@dataclass
class InnerResult:
    design: Design
    best: dict                  # "max"/"min" -> Extremal
    local: list                 # all distinct converged extremals
    checks: dict                # between-check etc.
    batches: int = 0
    lanes: int = 0


def _starts(opt: InnerOptions):
    P = 2 * (opt.degree + 1)
    rng = np.random.default_rng(opt.seed)
    X, S = [], []
    for sense in (+1.0, -1.0):
        x = np.zeros(P)
        x[0] = x[opt.degree + 1] = math.pi / 4       # C_A midway between the bounds
        X.append(x)
        S.append(sense)
        for _ in range(opt.starts):
            x = rng.normal(0.0, 0.6, P)
            x[0], x[opt.degree + 1] = rng.uniform(0, math.pi, 2)
            X.append(x)
            S.append(sense)
    return np.array(X), np.array(S)


class DesignRows:
    """One design per row of X (several designs' inner problems in one batched BFGS)."""

    def __init__(self, designs):
        self.designs = list(designs)

    def take(self, idx):
        return DesignRows([self.designs[i] for i in idx])

    def lanes(self, per):
        f = lambda k: np.repeat([getattr(d, k) for d in self.designs], per)  # noqa: E731
        return f("gamma0_deg"), f("t_sep_s"), f("t_cd_s"), f("threshold_g")


def _design_lanes(design, K, per):
    if isinstance(design, DesignRows):
        return design.lanes(per)
    return design.gamma0_deg, design.t_sep_s, design.t_cd_s, design.threshold_g


def _stencil(m, design, X, signs, opt: InnerOptions):
    """J = -sign q/Q_REF and its central-difference gradient for the rows of X, one batch."""
    K, P = X.shape
    h = opt.fd_step
    E = np.eye(P)
    rows = [X[:, None, :], X[:, None, :] + h * E[None], X[:, None, :] - h * E[None]]
    L = np.concatenate(rows, axis=1).reshape(-1, P)          # (K*(2P+1), P)
    g0, ts, tc, th = _design_lanes(design, K, 2 * P + 1)
    fl = fly(m, history_from_b(L, opt.degree), gamma0_deg=g0, t_sep_s=ts,
             t_cd_s=tc, threshold_g=th, rtol=opt.rtol, n=L.shape[0])
    q = fl.state("chute_deploy")["q_pa"].reshape(K, 2 * P + 1) / Q_REF_PA
    Jall = -signs[:, None] * q
    J = Jall[:, 0]
    G = (Jall[:, 1:P + 1] - Jall[:, P + 1:]) / (2 * h)
    bad = ~np.isfinite(Jall).all(axis=1)
    J = np.where(bad, np.inf, J)
    G = np.where(bad[:, None], 0.0, G)
    return J, G, L.shape[0]


def bfgs_batched(m, design, X0, signs, opt: InnerOptions, progress=None):
    """Vectorised BFGS over K starts (rows of X0); returns X, J, G, iterations, lanes flown."""
    K, P = X0.shape
    X = X0.copy()
    J, G, lanes = _stencil(m, design, X, signs, opt)
    H = np.repeat(np.eye(P)[None], K, axis=0)
    gmax = np.maximum(np.abs(G).max(axis=1), 1e-12)
    H *= (0.5 / gmax)[:, None, None]                    # first step at most 0.5 rad
    alpha = np.ones(K)
    active = np.abs(G).max(axis=1) > opt.gtol
    its = np.zeros(K, int)
    first = np.ones(K, bool)
    stall = np.zeros(K, int)
    for it in range(opt.maxiter):
        if not active.any():
            break
        ia = np.nonzero(active)[0]
        d = -np.einsum("kij,kj->ki", H[ia], G[ia])
        slope = np.einsum("ki,ki->k", G[ia], d)
        bad = slope >= 0
        if bad.any():                                  # not a descent direction: reset
            gm = np.maximum(np.abs(G[ia][bad]).max(axis=1), 1e-12)
            H[ia[bad]] = np.eye(P)[None] * (0.5 / gm)[:, None, None]
            d[bad] = -G[ia][bad] * (0.5 / gm)[:, None]
            slope[bad] = np.einsum("ki,ki->k", G[ia][bad], d[bad])
        cap = np.minimum(1.0, 1.0 / np.maximum(np.abs(d).max(axis=1), 1e-12))
        step = (alpha[ia] * cap)[:, None] * d
        Xt = X[ia] + step
        Jt, Gt, nl = _stencil(m, design.take(ia) if isinstance(design, DesignRows) else design, Xt, signs[ia], opt)
        lanes += nl
        ok = Jt <= J[ia] + 1e-4 * alpha[ia] * cap * slope
        for j, k in enumerate(ia):
            its[k] += 1
            if ok[j]:
                s, y = step[j], Gt[j] - G[k]
                sy = s @ y
                if sy > 1e-14:
                    if first[k]:
                        H[k] = np.eye(P) * (sy / (y @ y))
                        first[k] = False
                    rho = 1.0 / sy
                    V = np.eye(P) - rho * np.outer(s, y)
                    H[k] = V @ H[k] @ V.T + rho * np.outer(s, s)
                dJ = J[k] - Jt[j]
                X[k], J[k], G[k] = Xt[j], Jt[j], Gt[j]
                alpha[k] = 1.0
                stall[k] = stall[k] + 1 if dJ < 1e-9 else 0
                if np.abs(G[k]).max() <= opt.gtol or stall[k] >= 2:
                    active[k] = False
            else:
                alpha[k] *= 0.2
                if alpha[k] < 1e-4:
                    active[k] = False
        if progress:
            progress(f"inner BFGS iteration {it + 1}: {int(active.sum())}/{K} starts active, "
                     f"q_max {-J[signs > 0].min() * 1000:.0f} psf, q_min {J[signs < 0].min() * 1000:.0f} psf")
    return X, J, G, its, lanes


def solve_inner(m, design: Design, opt: InnerOptions | None = None, progress=None) -> InnerResult:
    """Maximise and minimise q at chute deployment over sin^2 histories (multi-start, batched)."""
    opt = opt or InnerOptions()
    b0 = Stats.batches
    X0, signs = _starts(opt)
    X, J, G, its, lanes = bfgs_batched(m, design, X0, signs, opt, progress)
    # fly every converged solution once more, recorded, plus the four bound cases (one batch)
    K = X.shape[0]
    fl = fly(m, history_from_b(X, opt.degree), gamma0_deg=design.gamma0_deg, t_sep_s=design.t_sep_s,
             t_cd_s=design.t_cd_s, threshold_g=design.threshold_g, rtol=opt.rtol, record=True, n=K)
    ext = []
    for k in range(K):
        tr = fl.trajectory(k)
        st = fl.state("chute_deploy")
        ext.append(Extremal("max" if signs[k] > 0 else "min", X[k].copy(), to_paper(X[k], opt.degree),
                            float(st["q_pa"][k]), float(st["altitude_m"][k]), int(its[k]),
                            float(np.abs(G[k]).max()), classify_fraction(tr),
                            float(fl.t_s("armed")[k]), float(fl.t_s("separation")[k]),
                            float(fl.t_s("chute_deploy")[k]), k))
    best = {}
    for sense in ("max", "min"):
        cand = [e for e in ext if e.sense == sense and np.isfinite(e.q_pa)]
        best[sense] = max(cand, key=lambda e: e.q_pa) if sense == "max" else min(cand, key=lambda e: e.q_pa)
    # distinct local extremals: cluster by q (0.1 %) and structure
    local = []
    for e in sorted(ext, key=lambda e: (e.sense, -e.q_pa if e.sense == "max" else e.q_pa)):
        if not any(l.sense == e.sense and abs(l.q_pa - e.q_pa) < 1e-3 * l.q_pa and
                   l.structure.get("before") == e.structure.get("before") for l in local):
            local.append(e)
    checks = between_check(m, design, best, rtol=opt.rtol)
    return InnerResult(design, best, local, checks, Stats.batches - b0, lanes + K + 4)


def solve_inner_many(m, designs, opt: InnerOptions | None = None):
    """The sin^2 inner problems of several designs as one batched BFGS (rows = design x start x
    sense); returns [{"max": Extremal, "min": Extremal}] per design (altitudes above ground)."""
    opt = opt or InnerOptions()
    X1, s1 = _starts(opt)
    n = len(designs)
    X0 = np.tile(X1, (n, 1))
    signs = np.tile(s1, n)
    rows = DesignRows([d for d in designs for _ in range(len(s1))])
    X, J, G, its, lanes = bfgs_batched(m, rows, X0, signs, opt)
    g0, ts, tc, th = rows.lanes(1)
    fl = fly(m, history_from_b(X, opt.degree), gamma0_deg=g0, t_sep_s=ts, t_cd_s=tc, threshold_g=th,
             rtol=opt.rtol, record=True, n=X.shape[0])
    st = fl.state("chute_deploy")
    out = []
    for i in range(n):
        best = {}
        for k in range(i * len(s1), (i + 1) * len(s1)):
            sense = "max" if signs[k] > 0 else "min"
            q = float(st["q_pa"][k])
            if not np.isfinite(q):
                continue
            if sense not in best or (q > best[sense].q_pa if sense == "max" else q < best[sense].q_pa):
                best[sense] = Extremal(sense, X[k].copy(), to_paper(X[k], opt.degree), q,
                                       float(st["altitude_m"][k] - m.criteria.ground_altitude_m), int(its[k]),
                                       float(np.abs(G[k]).max()), classify_fraction(fl.trajectory(k)),
                                       float(fl.t_s("armed")[k]), float(fl.t_s("separation")[k]),
                                       float(fl.t_s("chute_deploy")[k]), k)
        out.append(best)
    return out


def between_check(m, design: Design, best: dict, rtol=1e-8) -> dict:
    """All-min, all-max and the two boundary cases (one batch); q_min <= q(all-min/max) <= q_max."""
    codes = [("min", "min"), ("max", "max"), ("max", "min"), ("min", "max")]
    fl = fly(m, BoundSelect([c[0] for c in codes], [c[1] for c in codes]), gamma0_deg=design.gamma0_deg,
             t_sep_s=design.t_sep_s, t_cd_s=design.t_cd_s, threshold_g=design.threshold_g, rtol=rtol, n=4)
    q = fl.state("chute_deploy")["q_pa"]
    qmax, qmin = best["max"].q_pa, best["min"].q_pa
    tol = 1e-4 * qmax
    return {
        "q_all_min_psf": float(u.pa_to_psf(q[0])), "q_all_max_psf": float(u.pa_to_psf(q[1])),
        "q_bounds_max_min_psf": float(u.pa_to_psf(q[2])), "q_bounds_min_max_psf": float(u.pa_to_psf(q[3])),
        "between": bool(qmin - tol <= q[0] <= qmax + tol and qmin - tol <= q[1] <= qmax + tol),
    }


def table2(res: InnerResult) -> str:
    """The paper's Table 2 beside ours."""
    deg = len(res.best["max"].a) // 2 - 1
    paper = {"max": [1.57, 0, 0, 0, 0, 0], "min": [0, 0, 0, 1.57, 0, 0]}
    lines = ["Table 2: parameters for maximum / minimum q at chute deployment "
             f"(p in t [s]; a0, a{deg + 1} modulo pi)"]
    for sense, title in (("max", "Maximum dynamic pressure"), ("min", "Minimum dynamic pressure")):
        e = res.best[sense]
        lines.append(f"  {title}: q = {u.pa_to_psf(e.q_pa):7.1f} psf, C_A on {e.structure['before']} before / "
                     f"{e.structure['after']} after separation ({e.iterations} iterations, |g| {e.grad_inf:.1e})")
        for k, a in enumerate(e.a):
            pv = paper[sense][k] if deg == 2 else None
            lines.append(f"    a{k} = {a:9.4f}" + (f"    (paper {pv:.2f})" if pv is not None else ""))
    c = res.checks
    lines.append(f"  between-check: all-min {c['q_all_min_psf']:.0f} psf, all-max {c['q_all_max_psf']:.0f} psf "
                 f"in [{u.pa_to_psf(res.best['min'].q_pa):.0f}, {u.pa_to_psf(res.best['max'].q_pa):.0f}]: "
                 f"{'yes' if c['between'] else 'NO'} (paper: 1920 and 1060 in [730, 2460])")
    if len(res.local) > 2:
        lines.append("  other local extremals (multi-start):")
        for e in res.local:
            if e is res.best[e.sense]:
                continue
            ref = res.best[e.sense].q_pa
            lines.append(f"    {e.sense}: q = {u.pa_to_psf(e.q_pa):7.1f} psf ({100 * (e.q_pa - ref) / ref:+.1f} %), "
                         f"structure {e.structure['before']}/{e.structure['after']}")
    return "\n".join(lines)
