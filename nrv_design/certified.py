"""The certified worst case of a design: the most extreme q at chute deployment that any method
finds, re-flown by the exact-event integrator, with every method's number beside it.

Methods (each gives candidate histories; every candidate is re-flown at ``worstcase.REFLY_RTOL``
so all numbers are on one footing):
  boundary   the paper's structure (C_A max/min and min/max before/after separation);
  bang_bang  switch-time extremals (``bangbang.solve_bangbang``);
  ocp        the multi-phase optimal-control problem with the A_x <= threshold path constraint
             (``ocp.solve_inner_ocp``, CasADi + IPOPT);
  search     the independent adversary (``certify.search_worst_case``): random admissible
             histories of several families + local refinement, seeded with the optimiser's answer.

certified = the most extreme of all. The optimiser (ocp) fails certification when the search beats
it by more than ``FAIL_PCT`` (0.1 %): reported as ``optimiser_beaten``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

from nrv_sim import units as u
from nrv_sim.history import BoundSelect

from . import worstcase
from .core import Design

FAIL_PCT = 0.1
BOUNDARY = {"max": ("max", "min"), "min": ("min", "max")}


@dataclass
class Certification:
    design: Design
    worst: dict                               # sense -> WorstCase (the certified one)
    by_method: dict                           # method -> sense -> {q_psf, altitude_ft, ...}
    optimiser_beaten: dict                    # sense -> bool (search beat the optimiser by > FAIL_PCT)
    margin_pct: dict                          # sense -> (search - optimiser) / optimiser in the adverse sense [%]
    phase_s: dict = field(default_factory=dict)
    trajectories: int = 0
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"design": self.design.as_dict(),
                "certified": {s: {"q_psf": w.q_psf, "altitude_ft": u.m_to_ft(w.altitude_m), "source": w.source}
                              for s, w in self.worst.items()},
                "by_method": self.by_method, "optimiser_beaten": self.optimiser_beaten,
                "margin_pct": self.margin_pct, "phase_s": self.phase_s, **self.extra}


def _more_extreme(sense, a, b):
    return a > b if sense == "max" else a < b


def certify_at(m, design: Design, candidates: dict, *, progress=None) -> Certification:
    """Re-fly every method's candidates at ``design`` and keep the most extreme per sense.

    ``candidates``: method -> sense -> list of (history, adversary dict, extra dict)."""
    t0 = time.perf_counter()
    by_method, best = {}, {}
    recs = {}
    flat = [(meth, s, h, adv, ex) for meth, per in candidates.items() for s, lst in per.items() for h, adv, ex in lst]
    if progress:
        progress(f"certification: re-flying {len(flat)} candidate histories")
    flown = worstcase.refly(m, design, [f[2] for f in flat], [f[3] for f in flat])
    for (meth, s, h, adv, ex), r in zip(flat, flown):
        q = r["q_pa"]
        if q != q:          # never deployed: not a candidate
            continue
        cur = recs.get((meth, s))
        if cur is None or _more_extreme(s, q, cur[1]["q_pa"]):
            recs[(meth, s)] = ((h, adv, ex), r)
    for (meth, s), ((h, adv, ex), r) in recs.items():
        by_method.setdefault(meth, {})[s] = {"q_psf": r["q_psf"], "altitude_ft": u.m_to_ft(r["altitude_m"]),
                                              "events_s": r["events_s"], **({"adversary": adv} if adv else {})}
        if s not in best or _more_extreme(s, r["q_pa"], best[s][1]["q_pa"]):
            best[s] = (meth, r, h, adv, ex)
    worst = {}
    for s, (meth, r, h, adv, ex) in best.items():
        spec = {k: worstcase._one_row(v) for k, v in h.describe().items()}
        worst[s] = worstcase.WorstCase(s, r["q_pa"], r["altitude_m"], spec, adv, meth, r["events_s"], ex)
    beaten, margin = {}, {}
    for s in ("max", "min"):
        o = by_method.get("ocp", {}).get(s)
        f = by_method.get("search", {}).get(s)
        if o and f:
            d = (f["q_psf"] - o["q_psf"]) / o["q_psf"] * 100.0
            margin[s] = d if s == "max" else -d
            beaten[s] = margin[s] > FAIL_PCT
    return Certification(design, worst, by_method, beaten, margin, {"refly": time.perf_counter() - t0}, len(flat))


def boundary_candidates(adversaries=({},)):
    return {s: [(BoundSelect(*BOUNDARY[s]), dict(a), {}) for a in adversaries] for s in ("max", "min")}


def bangbang_candidates(m, design: Design, progress=None):
    from .bangbang import BBProblem, solve_bangbang
    res = solve_bangbang(m, [BBProblem(design, "max"), BBProblem(design, "min")], progress=progress)
    return {r.problem.sense: [(r.history(), {}, {"switches_s": [float(x) for x in r.switches_s]})] for r in res}
