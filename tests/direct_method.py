"""Direct method for the inner problem: piecewise-constant C_A, adjoint gradient, L-BFGS-B.

C_A = C_min + f (C_max - C_min), f in [0, 1] piecewise constant on N (>= 100) equal intervals over
[0, T] (T past the latest chute instant; t in s since the start at 100 kft), the same fraction
rule before and after separation (the bounds switch tables at the jettison). J = -/+ q(t_chute) /
Q_REF. The gradient is the adjoint one (``pontryagin.adjoint_gradient_pwf``: the integral of the
switching function over each interval plus the arming point term in the interval holding t_arm),
cross-checked against finite differences in tests/test_design_ext.py. L-BFGS-B (scipy) with the
box bounds 0 <= f <= 1.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from nrv_sim import units as u
from nrv_sim.history import PiecewiseFraction

from nrv_design.core import Q_REF_PA, Design, fly
from nrv_design.pontryagin import adjoint_gradient_pwf, costates


@dataclass
class DirectResult:
    sense: str
    edges: np.ndarray
    frac: np.ndarray
    q_psf: float
    q0_psf: float                # at the starting guess
    iterations: int
    evaluations: int
    message: str
    wall_s: float
    t_arm_s: float = np.nan
    t_sep_s: float = np.nan
    t_cd_s: float = np.nan
    trace: list = field(default_factory=list)

    def structure(self, tol=0.05):
        """Runs of (value class, t_start, t_end) up to the chute instant: 'max', 'min' or 'mid'."""
        e, f = self.edges, self.frac
        cls = np.where(f > 1 - tol, "max", np.where(f < tol, "min", "mid"))
        runs = []
        for k in range(f.size):
            if e[k] >= self.t_cd_s:
                break
            if runs and runs[-1][0] == cls[k]:
                runs[-1][2] = float(min(e[k + 1], self.t_cd_s))
            else:
                runs.append([str(cls[k]), float(e[k]), float(min(e[k + 1], self.t_cd_s))])
        return runs


def evaluate(m, design: Design, edges, F, senses, rtol=1e-8, max_step_s=0.02, grad=True):
    """J (= -q/Q_REF for max, +q/Q_REF for min) and its adjoint gradient for the rows of F (one batch)."""
    F = np.atleast_2d(F)
    n = F.shape[0]
    hist = PiecewiseFraction(edges, F)
    fl = fly(m, hist, gamma0_deg=design.gamma0_deg, t_sep_s=design.t_sep_s, t_cd_s=design.t_cd_s,
             threshold_g=design.threshold_g, rtol=rtol, n=n, record=grad, max_step_s=max_step_s if grad else None)
    q = fl.state("chute_deploy")["q_pa"] / Q_REF_PA
    sg = np.array([-1.0 if s == "max" else 1.0 for s in senses])
    J = sg * q
    if not grad:
        return J, None, fl
    G = np.zeros_like(F)
    for k, s in enumerate(senses):
        cs = costates(m, fl, k, hist, s)
        G[k] = adjoint_gradient_pwf(cs, edges)
    return J, G, fl


def solve_direct(m, design: Design, sense: str, n_intervals=120, t_end_s=None, f0=None, maxiter=60,
                 rtol=1e-8, max_step_s=0.02, progress=None) -> DirectResult:
    """L-BFGS-B on the interval fractions with the adjoint gradient."""
    t0 = time.perf_counter()
    if t_end_s is None:
        from nrv_design.bangbang import arming_times
        _, ta_min = arming_times(m, [design])
        t_end_s = float(ta_min[0]) + design.t_sep_s + design.t_cd_s + 1.0
    edges = np.linspace(0.0, t_end_s, n_intervals + 1)
    x0 = np.full(n_intervals, 0.5) if f0 is None else np.clip(np.asarray(f0, float), 0, 1)
    cache = {}
    trace = []

    def fg(x):
        key = x.tobytes()
        if key not in cache:
            J, G, _ = evaluate(m, design, edges, x[None], [sense], rtol=rtol, max_step_s=max_step_s)
            cache[key] = (float(J[0]), G[0].copy())
            trace.append(float(J[0]))
            if progress:
                progress(f"direct method ({sense}): evaluation {len(cache)}, q {abs(J[0]) * 1000:.1f} psf")
        return cache[key]

    J0, _ = fg(x0)
    sol = minimize(lambda x: fg(x)[0], x0, jac=lambda x: fg(x)[1], method="L-BFGS-B",
                   bounds=[(0.0, 1.0)] * n_intervals, options={"maxiter": maxiter, "ftol": 1e-12, "gtol": 1e-9})
    x = np.clip(sol.x, 0, 1)
    J, _, fl = evaluate(m, design, edges, x[None], [sense], rtol=rtol, grad=False)
    to_psf = lambda j: float(u.pa_to_psf(abs(j) * Q_REF_PA))  # noqa: E731
    return DirectResult(sense, edges, x, to_psf(J[0]), to_psf(J0), int(sol.nit), len(cache), str(sol.message),
                        time.perf_counter() - t0, float(fl.t_s("armed")[0]), float(fl.t_s("separation")[0]),
                        float(fl.t_s("chute_deploy")[0]), [to_psf(j) for j in trace])


def solve_direct_batch(m, designs, senses, n_intervals=120, maxiter=60, rtol=1e-8, max_step_s=0.02, f0=None,
                       progress=None):
    """Several direct problems (design, sense) at once: one scipy L-BFGS-B per problem, run in
    lockstep threads; every round the pending evaluations of all problems are lanes of ONE batch."""
    from nrv_design.bangbang import arming_times
    t0 = time.perf_counter()
    P = len(designs)
    _, ta_min = arming_times(m, designs)
    edges = [np.linspace(0.0, float(ta) + d.t_sep_s + d.t_cd_s + 1.0, n_intervals + 1) for d, ta in zip(designs, ta_min)]
    req = [None] * P
    ans = [None] * P
    done = [False] * P
    cv = threading.Condition()
    out = [None] * P
    first = [None] * P
    nev = [0] * P
    traces = [[] for _ in range(P)]

    def worker(i):
        cache = {}

        def fg(x):
            key = x.tobytes()
            if key not in cache:
                with cv:
                    req[i] = x.copy()
                    cv.notify_all()
                    while ans[i] is None:
                        cv.wait()
                    cache[key] = ans[i]
                    ans[i] = None
            return cache[key]
        x0 = np.full(n_intervals, 0.5) if f0 is None else np.clip(np.asarray(f0[i], float), 0, 1)
        try:
            out[i] = minimize(lambda x: fg(x)[0], x0, jac=lambda x: fg(x)[1], method="L-BFGS-B",
                              bounds=[(0.0, 1.0)] * n_intervals,
                              options={"maxiter": maxiter, "ftol": 1e-12, "gtol": 1e-9})
        finally:
            with cv:
                done[i] = True
                cv.notify_all()

    th = [threading.Thread(target=worker, args=(i,), daemon=True) for i in range(P)]
    for t in th:
        t.start()
    rounds = 0
    while True:
        with cv:
            while not all(done[i] or req[i] is not None for i in range(P)):
                cv.wait()
            pend = [i for i in range(P) if req[i] is not None]
            if not pend:
                break
            X = [req[i] for i in pend]
        # one batch: lanes = pending problems (own design and edges each)
        res = _evaluate_many(m, [designs[i] for i in pend], [edges[i] for i in pend], X,
                             [senses[i] for i in pend], rtol, max_step_s)
        rounds += 1
        with cv:
            for i, r in zip(pend, res):
                ans[i] = r
                req[i] = None
                nev[i] += 1
                traces[i].append(float(u.pa_to_psf(abs(r[0]) * Q_REF_PA)))
                if first[i] is None:
                    first[i] = r[0]
            cv.notify_all()
        if progress:
            progress(f"direct method: round {rounds}, {len(pend)} problems pending")
    for t in th:
        t.join()
    X = [np.clip(o.x, 0, 1) for o in out]
    # final flight with the iteration's own step settings (a grazing A_x = threshold is step-sensitive)
    res = _evaluate_many(m, designs, edges, X, senses, rtol, max_step_s, grad=True)
    to_psf = lambda j: float(u.pa_to_psf(abs(j) * Q_REF_PA))  # noqa: E731
    wall = time.perf_counter() - t0
    return [DirectResult(senses[i], edges[i], X[i], to_psf(res[i][0]), to_psf(first[i]), int(out[i].nit), nev[i],
                         str(out[i].message), wall, res[i][2]["armed"], res[i][2]["separation"],
                         res[i][2]["chute_deploy"], traces[i]) for i in range(P)]


def _evaluate_many(m, designs, edges_list, X, senses, rtol, max_step_s, grad=True):
    """J, gradient, event times for problems with their own design and edges (one batch)."""
    from nrv_design.history_ext import stack
    hs = [PiecewiseFraction(e, x[None]) for e, x in zip(edges_list, X)]
    hist = stack(hs)
    n = len(hs)
    fl = fly(m, hist, gamma0_deg=np.array([d.gamma0_deg for d in designs]),
             t_sep_s=np.array([d.t_sep_s for d in designs]), t_cd_s=np.array([d.t_cd_s for d in designs]),
             threshold_g=np.array([d.threshold_g for d in designs]), rtol=rtol, n=n, record=grad,
             max_step_s=max_step_s if grad else None)
    q = fl.state("chute_deploy")["q_pa"] / Q_REF_PA
    out = []
    for k, s in enumerate(senses):
        J = (-1.0 if s == "max" else 1.0) * q[k]
        G = None
        if grad:
            cs = costates(m, fl, k, hist, s)
            G = adjoint_gradient_pwf(cs, edges_list[k])
        ev = {e: float(fl.t_s(e)[k]) for e in ("armed", "separation", "chute_deploy")}
        out.append((float(J), G, ev))
    return out


def bangbang_to_fraction(bb, edges):
    """Interval fractions (time-weighted bound code) of a bang-bang result on ``edges``."""
    e = np.asarray(edges)
    fine = np.linspace(e[0], e[-1], 40 * (e.size - 1) + 1)
    mid = 0.5 * (fine[1:] + fine[:-1])
    h = bb.history()
    code = h.code(mid, np.zeros(mid.size, int), mid >= bb.t_sep_s)
    f = np.where(code == 2, 1.0, np.where(code == 0, 0.0, 0.5))
    return f.reshape(e.size - 1, 40).mean(axis=1)


def fd_gradient(m, design: Design, edges, f, sense, h=1e-3, rtol=1e-10, which=None):
    """Central differences of J w.r.t. the interval fractions ``which`` (one batch)."""
    which = np.arange(f.size) if which is None else np.asarray(which)
    E = np.zeros((which.size, f.size))
    E[np.arange(which.size), which] = h
    F = np.vstack([f[None] + E, f[None] - E])
    J, _, _ = evaluate(m, design, edges, F, [sense] * F.shape[0], rtol=rtol, grad=False)
    return (J[:which.size] - J[which.size:]) / (2 * h)
