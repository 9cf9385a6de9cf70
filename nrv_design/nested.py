"""The full nested min-max (issue item 5, "as a check"): every outer evaluation re-solves the
inner worst case instead of holding the extremal structure fixed (the paper's decomposition).

``NestedEvaluator`` is a drop-in replacement of ``outer.Evaluator`` (same ``batch`` / ``stencil``
interface), so the outer problem (objective, constraints, SLSQP, multi-start) is exactly the
decomposition's; only the worst case behind q_max(z), q_min(z) differs:

* ``inner="bangbang"``: the bang-bang switch-time extremals (``bangbang.py``: C_min/C_max/C_min
  before separation for q_max, C_max/C_min/C_max for q_min, the arming instant a control). All
  designs of one finite-difference stencil (7 designs x 2 senses) are problems of ONE
  ``solve_bangbang`` call, so every zooming round is one batch of ~350 lanes. Warm start: after the
  first evaluation the switch-time boxes are centred on the last centre solution, expressed
  relative to each design's own C_A_max arming instant (the switch times move with the arming
  instant), so neighbouring designs see the same relative grid and the finite differences stay
  smooth.
* ``inner="sin2"``: the paper's sin^2 method (Eq. 2-5) re-solved for every design; all designs'
  starts are rows of one batched BFGS (``inner.solve_inner_many``).

Whatever the inner solver, the worst case used is the more extreme of the solver's answer and
the paper's boundary structure (so the nested q range is never narrower than the decomposition's).
The constraint "separation after peak q for every history considered" uses the boundary C_A
max/min histories and the worst-case histories found (flown with a late separation to time the
peak), the altitude constraint the deployment altitude of the worst-case flights.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nrv_sim import units as u

from .core import Design, Stats, fly
from .outer import Evaluator, OuterOptions, solve_outer
from .bangbang import BBProblem, arming_times, fly_candidates, solve_bangbang
from .inner import InnerOptions, solve_inner_many

#: finite-difference steps of the nested outer problem (deg, s, s): larger than the
#: decomposition's (the inner optimum is found to ~1e-3 s, not to machine precision)
NESTED_STEP = np.array([0.05, 0.02, 0.02])


@dataclass
class InnerSettings:
    kind: str = "bangbang"          # "bangbang" or "sin2"
    grid: int = 5                   # bang-bang: grid points per switch time and round
    rounds_cold: int = 9            # bang-bang: rounds with the default (wide) boxes
    rounds_warm: int = 7            # bang-bang: rounds with warm boxes
    warm_halfwidth_s: float = 0.25  # bang-bang: half width of the warm boxes
    degree: int = 2                 # sin^2
    starts: int = 1
    maxiter: int = 12
    rtol: float = 1e-8


class NestedEvaluator(Evaluator):
    """outer.Evaluator whose q_max / q_min come from the inner problem re-solved per design."""

    def __init__(self, m, opt: OuterOptions, inner: InnerSettings | None = None, progress=None):
        super().__init__(m, opt)
        if self.corners != [dict()]:
            raise ValueError("nested min-max: uncertainty corners are not supported (use the decomposition)")
        self.inner = inner or InnerSettings()
        self.seen = []                    # [(z, {"max": offsets rel. t_arm(C_max), "min": ...})]
        self.progress = progress
        self.last = None                  # inner results of the last batch's first design
        self.step = NESTED_STEP

    # -- one batch of designs
    def batch(self, Z):
        Z = np.atleast_2d(Z)
        base = super().batch(Z)           # boundary structure + peak-q lanes (one batch)
        designs = [Design(float(z[0]), float(z[1]), float(z[2]), self.opt.threshold_g) for z in Z]
        if self.inner.kind == "bangbang":
            w = self._bangbang(designs)
        elif self.inner.kind == "sin2":
            w = self._sin2(designs)
        else:
            raise ValueError(f"unknown inner solver {self.inner.kind!r}")
        qx = np.maximum(w["q_max"], base["q_max"])
        qn = np.minimum(w["q_min"], base["q_min"])
        hx = np.where(w["q_max"] >= base["q_max"], w["h_max"], base["h_max"])
        hn = np.where(w["q_min"] <= base["q_min"], w["h_min"], base["h_min"])
        delay = np.fmax(base["delay"], w["delay"])
        if self.progress:
            self.progress(f"nested evaluation {self.n_eval}: {len(Z)} designs, q_max {qx[0]:.0f}, q_min {qn[0]:.0f} psf")
        return {"q_max": qx, "q_min": qn, "h_max": hx, "h_min": hn, "delay": delay,
                "q_max_boundary": base["q_max"], "q_min_boundary": base["q_min"], "inner": w}

    def from_batch(self, r, k0):
        out = super().from_batch(r, k0)
        out["q_max_boundary"], out["q_min_boundary"] = float(r["q_max_boundary"][k0]), float(r["q_min_boundary"][k0])
        out["inner"] = r["inner"]["rows"][k0]
        return out

    def _warm_for(self, z):
        """Switch-time offsets (rel. t_arm(C_max)) of the nearest design solved so far, or None."""
        if not self.seen:
            return None
        Zs = np.array([a for a, _ in self.seen])
        d = np.max(np.abs(Zs - z) / np.array([0.5, 0.2, 0.2]), axis=1)
        k = int(np.argmin(d))
        return self.seen[k][1] if d[k] <= 1.0 else None

    # -- inner solvers
    def _bangbang(self, designs):
        s = self.inner
        ta_max, _ = arming_times(self.m, designs, s.rtol)
        probs, cold = [], False
        for d, tx in zip(designs, ta_max):
            w = self._warm_for(np.array([d.gamma0_deg, d.t_sep_s, d.t_cd_s]))
            cold |= w is None
            for sense in ("max", "min"):
                p = BBProblem(d, sense)
                if w is not None:
                    c = tx + w[sense]
                    p.lo, p.hi = c - s.warm_halfwidth_s, c + s.warm_halfwidth_s
                probs.append(p)
        rounds = s.rounds_cold if cold else s.rounds_warm
        res = solve_bangbang(self.m, probs, grid=s.grid, rounds=rounds, rtol=s.rtol)
        for k, (d, tx) in enumerate(zip(designs, ta_max)):
            self.seen.append((np.array([d.gamma0_deg, d.t_sep_s, d.t_cd_s]),
                              {r.problem.sense: r.switches_s - tx for r in res[2 * k:2 * k + 2]}))
        # separation after peak q for the worst-case histories too: fly them with a late separation
        late = [BBProblem(Design(p.design.gamma0_deg, 6.0, 0.01, p.design.threshold_g), p.sense,
                          p.codes_before, p.codes_after) for p in probs]
        fl = fly_candidates(self.m, late, np.vstack([r.switches_s for r in res]), s.rtol)
        delay = (fl.t_s("peak_q") - fl.t_s("armed")).reshape(-1, 2)
        q = np.array([r.q_psf for r in res]).reshape(-1, 2)
        h = np.array([u.m_to_ft(r.altitude_m) for r in res]).reshape(-1, 2)
        self.last = res[:2]
        return {"q_max": q[:, 0], "q_min": q[:, 1], "h_max": h[:, 0], "h_min": h[:, 1],
                "delay": np.nanmax(delay, axis=1),
                "rows": [[r.describe() for r in res[2 * k:2 * k + 2]] for k in range(len(designs))]}

    def _sin2(self, designs):
        s = self.inner
        res = solve_inner_many(self.m, designs, InnerOptions(degree=s.degree, starts=s.starts, maxiter=s.maxiter,
                                                             rtol=s.rtol))
        qx = np.array([u.pa_to_psf(r["max"].q_pa) for r in res])
        qn = np.array([u.pa_to_psf(r["min"].q_pa) for r in res])
        hx = np.array([u.m_to_ft(r["max"].altitude_m) for r in res])
        hn = np.array([u.m_to_ft(r["min"].altitude_m) for r in res])
        return {"q_max": qx, "q_min": qn, "h_max": hx, "h_min": hn, "delay": np.full(len(designs), -np.inf),
                "rows": [[{"sense": k, "q_psf": float(u.pa_to_psf(rr[k].q_pa)), "a": rr[k].a.tolist(),
                           "before": rr[k].structure.get("before"), "after": rr[k].structure.get("after")}
                          for k in ("max", "min")] for rr in res]}


def solve_nested(m, start: Design, opt: OuterOptions | None = None, inner: InnerSettings | None = None,
                 progress=None):
    """The outer problem with the inner worst case re-solved at every evaluation (SLSQP on the
    batched finite-difference stencil; starts = opt.starts as in the decomposition)."""
    opt = opt or OuterOptions()
    ev = NestedEvaluator(m, opt, inner, progress)
    res = solve_outer(m, start, opt, progress=progress, evaluator=ev)
    r = ev.stencil(_z(res.design))
    res.extra.update({"inner_kind": ev.inner.kind, "evaluations": ev.n_eval, "q_max_boundary_psf": r["q_max_boundary"],
                      "q_min_boundary_psf": r["q_min_boundary"], "inner_at_optimum": r["inner"]})
    return res


def _z(d: Design):
    return np.array([d.gamma0_deg, d.t_sep_s, d.t_cd_s], float)


def true_worst_case(m, designs, grid=7, rounds=9, rtol=1e-8, opt: OuterOptions | None = None):
    """The true (bang-bang) worst case of each design, cold boxes, fine grid: [{q_max, q_min,
    h_max, h_min (ft), delay (s), G, q_max_boundary, q_min_boundary, feasible}] (one batch per round)."""
    opt = opt or OuterOptions()
    ev = NestedEvaluator(m, opt, InnerSettings(grid=grid, rounds_cold=rounds, rtol=rtol))
    Z = np.array([_z(d) for d in designs])
    r = ev.batch(Z)
    qd = opt.q_d_psf
    out = []
    for k, d in enumerate(designs):
        G = (r["q_max"][k] - qd) ** 2 + (r["q_min"][k] - qd) ** 2
        out.append({"q_max_psf": float(r["q_max"][k]), "q_min_psf": float(r["q_min"][k]),
                    "h_deploy_q_max_ft": float(r["h_max"][k]), "h_deploy_q_min_ft": float(r["h_min"][k]),
                    "peak_q_delay_s": float(r["delay"][k]), "G": float(G),
                    "q_max_boundary_psf": float(r["q_max_boundary"][k]), "q_min_boundary_psf": float(r["q_min_boundary"][k]),
                    "t_sep_after_peak_q": bool(d.t_sep_s >= r["delay"][k] - 1e-3),
                    "h_ok": bool(min(r["h_max"][k], r["h_min"][k]) >= opt.h_min_ft)})
    return out


_ = Stats, fly
