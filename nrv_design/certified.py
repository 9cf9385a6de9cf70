"""The certified worst case of a design: the most extreme q at chute deployment that any method
finds, re-flown by the exact-event integrator, with every method's number beside it.

Methods (each gives candidate histories; every candidate is re-flown at ``worstcase.REFLY_RTOL``
so all numbers are on one footing):
  boundary   the paper's structure (C_A max/min and min/max before/after separation);
  bang_bang  switch-time extremals (``bangbang.solve_bangbang``);
  ocp        the multi-phase optimal-control problem with the A_x <= threshold path constraint
             (``ocp.solve_inner_ocp``, CasADi + IPOPT);
  search     the independent adversary (``search.search_worst_case``): random admissible
             histories of several families + local refinement, seeded with the optimiser's answer.

certified = the most extreme of all. The optimiser (ocp) fails certification when the search beats
it by more than ``FAIL_PCT`` (0.1 %): reported as ``optimiser_beaten``.

Senses: "max" / "min" of q at deployment, and "hmin", the lowest deployment altitude over the same
admissible histories (the second recovery criterion: the chute opens above 1500 ft). For hmin the
optimiser fails when the search deploys more than ``FAIL_FT`` lower.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

from nrv_sim import units as u
from nrv_sim.history import BoundSelect, history_from_spec, one_lane_spec

from . import worstcase
from .core import SENSES, Design
from .bangbang import BBProblem, solve_bangbang
from .search import DEFAULT_SIZE, build, search_worst_case

FAIL_PCT = 0.1
FAIL_FT = 5.0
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
                "fail_pct": FAIL_PCT, "fail_hmin_ft": FAIL_FT,
                "by_method": self.by_method, "optimiser_beaten": self.optimiser_beaten,
                "margin_pct": self.margin_pct, "phase_s": self.phase_s, **self.extra}


def _more_extreme(sense, a, b):
    return a > b if sense == "max" else a < b


def _value(sense, r) -> float:
    """What a sense judges a re-flight by: q at deployment [Pa], or (hmin) the altitude [m]."""
    return r["altitude_m"] if sense == "hmin" else r["q_pa"]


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
        if cur is None or _more_extreme(s, _value(s, r), _value(s, cur[1])):
            recs[(meth, s)] = ((h, adv, ex), r)
    for (meth, s), ((h, adv, ex), r) in recs.items():
        by_method.setdefault(meth, {})[s] = {"q_psf": r["q_psf"], "altitude_ft": u.m_to_ft(r["altitude_m"]),
                                              "events_s": r["events_s"], **({"adversary": adv} if adv else {})}
        if s not in best or _more_extreme(s, _value(s, r), _value(s, best[s][1])):
            best[s] = (meth, r, h, adv, ex)
    worst = {}
    for s, (meth, r, h, adv, ex) in best.items():
        spec = one_lane_spec(h)
        # the file must rebuild exactly what was flown
        again = worstcase.refly(m, design, [history_from_spec(spec, "certification")], [adv])[0]
        if again["q_pa"] != r["q_pa"] or again["altitude_m"] != r["altitude_m"]:
            raise RuntimeError(f"certification: the {meth} q_{s} history does not survive its spec "
                               f"({u.pa_to_psf(again['q_pa']):.4f} vs {r['q_psf']:.4f} psf)")
        worst[s] = worstcase.WorstCase(s, r["q_pa"], r["altitude_m"], spec, adv, meth, r["events_s"], ex)
    beaten, margin = {}, {}
    for s in ("max", "min"):
        o = by_method.get("ocp", {}).get(s)
        f = by_method.get("search", {}).get(s)
        if o and f:
            d = (f["q_psf"] - o["q_psf"]) / o["q_psf"] * 100.0
            margin[s] = d if s == "max" else -d
            beaten[s] = margin[s] > FAIL_PCT
    o = by_method.get("ocp", {}).get("hmin")
    f = by_method.get("search", {}).get("hmin")
    if o and f:
        margin["hmin_ft"] = o["altitude_ft"] - f["altitude_ft"]      # > 0: the search deploys lower
        beaten["hmin"] = margin["hmin_ft"] > FAIL_FT
    return Certification(design, worst, by_method, beaten, margin, {"refly": time.perf_counter() - t0}, len(flat))


def boundary_candidates(adversaries=({},)):
    out = {s: [(BoundSelect(*BOUNDARY[s]), dict(a), {}) for a in adversaries] for s in ("max", "min")}
    # the lowest deployment on the bounds: the least drag throughout (also every other bound pair)
    out["hmin"] = [(BoundSelect(b, c), dict(a), {}) for a in adversaries
                   for b, c in (("min", "min"), ("min", "max"), ("max", "min"), ("max", "max"))]
    return out


def bangbang_candidates(m, design: Design, progress=None):
    res = solve_bangbang(m, [BBProblem(design, "max"), BBProblem(design, "min")], progress=progress)
    return {r.problem.sense: [(r.history(), {}, {"switches_s": [float(x) for x in r.switches_s]})] for r in res}


def corner_adversary(c: dict) -> dict:
    """An uncertainty corner of nrv_design.outer.corners in the design file's adversary names."""
    out = {}
    for k, (name, f) in {"density": ("density_scale", lambda v: 1.0 + v), "mass": ("mass_scale", lambda v: 1.0 + v),
                         "v0": ("velocity0_offset_mps", float), "gamma0": ("gamma0_offset_deg", float),
                         "clock_ppm": ("clock_drift_ppm", float), "threshold_g": ("threshold_offset_g", float)}.items():
        if c.get(k):
            out[name] = f(c[k])
    return out


def certification_candidates(m, design: Design, have: dict, args, progress=None) -> dict:
    """The optimal-control optimum at the design (unless the method already solved it there) and
    the independent search, seeded with every history the other methods found."""
    from .nested_certified import ocp_adversary  # lazy: keeps scipy off start-up
    from .ocp import solve_both  # lazy: keeps casadi off start-up
    out = {}
    from nrv_design.outer import uncertainty_from_options  # lazy: keeps scipy off start-up
    unc = uncertainty_from_options(args)
    corners = {k: v for k, v in unc.items() if v} or None
    if "ocp" not in have:
        if progress:
            progress("certification: optimal-control inner problems (CasADi + IPOPT)")
        t0 = time.perf_counter()
        r = solve_both(m, design, corners=corners, refly=False, starts=tuple(args.ocp_starts))
        out["ocp"] = {s: [(r[s].history(), ocp_adversary(r[s].adversary), {})] for s in ("max", "min")}
        out["_ocp_results"] = r
        out["_ocp_s"] = time.perf_counter() - t0
    if "hmin" not in have.get("ocp", {}) and "hmin" not in out.get("ocp", {}):
        # the lowest deployment altitude, as its own optimal-control problem (cold, from the
        # method's OCP starts)
        from .ocp import solve_inner_ocp  # lazy: keeps casadi off start-up
        if progress:
            progress("certification: optimal-control problem of the lowest deployment altitude")
        t0 = time.perf_counter()
        rh = solve_inner_ocp(m, design, "hmin", corners=corners, refly=False, starts=tuple(args.ocp_starts))
        out.setdefault("ocp", {})["hmin"] = [(rh.history(), ocp_adversary(rh.adversary), {})]
        out["_ocp_hmin_result"] = rh
        out["_ocp_hmin_s"] = time.perf_counter() - t0
    seeds = [h for per in list(have.values()) + [out.get("ocp", {})] for lst in per.values() for h, _, _ in lst]
    kw = {"size": DEFAULT_SIZE if args.search_size is None else args.search_size}
    if progress:
        progress(f"certification: independent worst-case search (size {kw['size']}, seed {args.search_seed}, "
                 f"{len(seeds)} seed histories)")
    t0 = time.perf_counter()
    sr = search_worst_case(m, design, sense="all", seed=args.search_seed, corners=corners, seeds_histories=seeds, **kw)
    out["search"] = {s: [(build([sr.best(s)]), corner_adversary(getattr(sr, s).corner),
                          {"family": getattr(sr, s).family})] for s in SENSES}
    out["_search_result"] = sr
    out["_search_s"] = time.perf_counter() - t0
    return out
