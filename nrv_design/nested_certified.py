"""The certified design: the outer problem sees the certified inner optimum at every step.

Outer problem over z = (gamma0_deg, t_sep_s, t_cd_s) (threshold fixed): the objective of
``outer.objective_value`` (G by default) of the inner worst cases q_max(z), q_min(z), subject to
    h_deploy(z) - h_min >= 0            for both worst-case histories and for the lowest deployment
                                        over all admissible histories (the inner "hmin" problem),
    t_sep - delay(z) >= 0               separation after peak q on both worst-case histories,
    gamma0, t_cd within their bounds.
The inner worst cases are solved at every outer iterate (warm-started from the previous iterate)
by an inner solver returning :class:`InnerPoint` per sense, with the parametric sensitivity
dq*/dz of the optimum (envelope theorem: the derivative of the Lagrangian in z at the fixed
optimal control and multipliers, not finite differences of noisy re-solves). SLSQP (scipy).
The answer is certified afterwards (``optimize._certify``: optimal control + independent search
+ every other method, re-flown).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from nrv_sim import units as u

from .core import PAPER, Design, Timer, fly, provenance as _provenance
from .outer import TIE_REL, OuterOptions, grid_from_options, objective_value, search_outer
from .history_ext import stack
from .worstcase import fly_args
from nrv_sim.designfile import SCHEMA, flight_spec_of
from nrv_design.outer import uncertainty_from_options

SCALE_PSF = 1000.0
MAX_RUNS = 8            # SLSQP runs (restarts from the best feasible iterate)
RESTART_TOL = 1e-4      # a run that improves the best feasible objective by less (relative) ends them


@dataclass
class InnerPoint:
    sense: str
    q_pa: float
    altitude_m: float
    dq_dz: np.ndarray                 # d q* / d (gamma0_deg, t_sep_s, t_cd_s) [Pa per deg, s, s]
    dh_dz: np.ndarray                 # d h_deploy / d z along the fixed optimal control [m per deg, s, s]
    delay_s: float                    # arming to peak q on this history
    history: object                   # an nrv_sim.history.History (one lane)
    adversary: dict = field(default_factory=dict)
    warm: object = None               # whatever the inner solver warm-starts from
    extra: dict = field(default_factory=dict)


@dataclass
class CertifiedDesignResult:
    design: Design
    points: dict                      # sense -> InnerPoint at the optimum
    value: float
    G: float
    active: list
    success: bool
    message: str
    iterations: int
    evaluations: int
    trace: list
    wall_s: float
    runs: list = field(default_factory=list)      # per SLSQP run: start, iterations, message, best objective
    feasible: bool = True             # a feasible iterate was found (else the answer is the last iterate)


class _Joined(Exception):
    """A certified SLSQP run reached (a feasible iterate within the merge tolerance of) the optimum
    of an earlier seed: it is in that basin, and goes no further."""

    def __init__(self, index):
        super().__init__(index)
        self.index = index


def solve_outer_certified(m, start: Design, inner_fn, *, opt, progress=None, join=(), join_tol=None) -> CertifiedDesignResult:
    """SLSQP over z with the inner optimum re-solved (warm) at every new z.

    ``join``: optima (z) of earlier seeds; the run stops at its first feasible iterate within
    ``join_tol`` (deg, s, s) of one of them (``runs[-1]["joined"]`` = its index): the same basin.

    ``inner_fn(design, warm) -> {"max": InnerPoint, "min": InnerPoint[, "hmin": InnerPoint]}``
    (hmin: the lowest deployment over the admissible histories, its altitude constrained); ``opt`` an
    ``outer.OuterOptions`` (objective, q_d, window, bounds, h_min_ft, maxiter)."""
    t0 = time.perf_counter()
    cache, trace = {}, []
    warm = {"w": None}
    h_min_m = u.ft_to_m(opt.h_min_ft) + m.criteria.ground_altitude_m
    hm_m = u.ft_to_m(opt.hmin_margin_ft)
    qd = opt.q_d_psf

    def ev(z):
        k = tuple(np.round(np.asarray(z, float), 10))
        if k not in cache:
            d = Design(float(z[0]), float(z[1]), float(z[2]), opt.threshold_g)
            pts = inner_fn(d, warm["w"])
            warm["w"] = {s: p.warm for s, p in pts.items()}
            cache[k] = pts
            qx, qn = u.pa_to_psf(pts["max"].q_pa), u.pa_to_psf(pts["min"].q_pa)
            trace.append({"z": [float(x) for x in z], "q_max_psf": qx, "q_min_psf": qn,
                          "G": (qx - qd) ** 2 + (qn - qd) ** 2,
                          "h_ft": [u.m_to_ft(pts[s].altitude_m) for s in ("max", "min")],
                          **({"h_min_ft": u.m_to_ft(pts["hmin"].altitude_m)} if "hmin" in pts else {})})
            if progress:
                progress(f"certified outer: gamma0 {z[0]:.3f} t_sep {z[1]:.3f} t_cd {z[2]:.3f} -> "
                         f"q {qn:.1f}..{qx:.1f} psf")
            j = joins(trace[-1])
            if j is not None and armed["on"]:
                raise _Joined(j)
        return cache[k]

    def joins(t):
        """index of the earlier seed's optimum this (feasible) trace point is in the basin of, or None"""
        if len(join) and _feasible(t, cache, h_min_m, hm_m):
            for j, zj in enumerate(join):
                if np.all(np.abs(np.asarray(t["z"], float) - np.asarray(zj, float)) <= np.asarray(join_tol)):
                    return j
        return None
    armed = {"on": False}

    def q_and_grad(z):
        p = ev(z)
        qx, qn = u.pa_to_psf(p["max"].q_pa), u.pa_to_psf(p["min"].q_pa)
        gx, gn = u.pa_to_psf(np.asarray(p["max"].dq_dz)), u.pa_to_psf(np.asarray(p["min"].dq_dz))
        return qx, qn, gx, gn

    def fun(z):
        qx, qn, _, _ = q_and_grad(z)
        return objective_value(opt, qx, qn) / (SCALE_PSF ** 2 if opt.objective == "G" else SCALE_PSF) \
            * (-1.0 if opt.objective == "margin" else 1.0)

    def jac(z):
        qx, qn, gx, gn = q_and_grad(z)
        if opt.objective == "G":
            return (2 * (qx - qd) * gx + 2 * (qn - qd) * gn) / SCALE_PSF ** 2
        lo_w, hi_w = opt.window_psf
        if opt.objective == "minimax":         # subgradient of max(q_max - qd, qd - q_min)
            return (gx if qx - qd >= qd - qn else -gn) / SCALE_PSF
        return -((gn if qn - lo_w <= hi_w - qx else -gx)) / SCALE_PSF      # margin (maximised)

    z0 = np.array([start.gamma0_deg, start.t_sep_s, start.t_cd_s], float)
    cons = []
    senses = tuple(ev(z0))
    # with the lowest deployment over ALL admissible histories (hmin) constrained, the q-extremal
    # histories' altitudes are above it by definition: their constraints are implied, and their
    # z-derivatives (central differences of a fixed history in time) are not trustworthy where a
    # history rides the g-switch threshold (a changed gamma0 closes the switch early: seen,
    # dh/dgamma0 = -47,600 m/deg on the q_min history, which held every SLSQP step to 0.0145 deg)
    for s in (("hmin",) if "hmin" in senses else senses):
        cons.append({"type": "ineq", "fun": lambda z, s=s: (ev(z)[s].altitude_m - h_min_m - (hm_m if s == "hmin" else 0.0)) / 100.0,
                     "jac": lambda z, s=s: np.asarray(ev(z)[s].dh_dz, float) / 100.0})
    for s in ("max", "min"):
        cons.append({"type": "ineq", "fun": lambda z, s=s: z[1] - ev(z)[s].delay_s,
                     "jac": lambda z, s=s: np.array([0.0, 1.0, 0.0])})
    bounds = [opt.gamma0_bounds_deg, opt.t_sep_bounds_s, opt.t_cd_bounds_s]
    key = lambda t: objective_value(opt, t["q_max_psf"], t["q_min_psf"])  # noqa: E731
    pick = max if opt.objective == "margin" else min

    def best_feasible():
        feas = [t for t in trace if _feasible(t, cache, h_min_m, hm_m)]
        return pick(feas, key=key) if feas else None

    # SLSQP runs of opt.maxiter iterations, each restarted from the best feasible iterate so far
    # with a fresh quasi-Newton Hessian (seen: after its first long step onto the altitude
    # constraint, one run creeps along it by ~0.015 deg per iteration), until a run improves the
    # best feasible objective by less than RESTART_TOL (relative) or MAX_RUNS runs
    runs, nit, r = [], 0, None
    j0 = joins(trace[0])
    if j0 is not None:        # the start itself is in an earlier seed's basin
        runs.append({"start": [float(x) for x in z0], "iterations": 0, "joined": j0,
                     "message": f"started in the basin of earlier seed {j0}", "best_objective": key(trace[0])})
    armed["on"] = True
    with Timer("certified_outer"):
        for k in range(0 if j0 is not None else MAX_RUNS):
            b0 = best_feasible()
            zk = z0 if b0 is None else np.array(b0["z"])
            try:
                r = minimize(fun, zk, jac=jac, method="SLSQP", bounds=bounds, constraints=cons,
                             options={"maxiter": opt.maxiter, "ftol": 1e-9})
            except _Joined as e:
                b1 = best_feasible()
                runs.append({"start": [float(x) for x in zk], "iterations": None, "joined": e.index,
                             "message": f"reached the basin of earlier seed {e.index}", "best_objective": key(b1)})
                r = None
                break
            nit += int(r.nit)
            b1 = best_feasible()
            runs.append({"start": [float(x) for x in zk], "iterations": int(r.nit), "message": str(r.message),
                         "best_objective": None if b1 is None else key(b1)})
            if b1 is None or (b0 is not None and abs(key(b1) - key(b0)) <= RESTART_TOL * max(abs(key(b0)), 1e-12)):
                break
            if r.success and b1 is not None and np.allclose(b1["z"], r.x, atol=1e-6):
                break           # converged on a feasible point: a restart would stand still
    z = np.array(trace[-1]["z"]) if r is None else np.clip(r.x, [b[0] for b in bounds], [b[1] for b in bounds])
    armed["on"] = False
    # the answer is the best FEASIBLE point seen (SLSQP's last iterate may not be)
    best = best_feasible()
    if best is not None:
        z = np.array(best["z"])
    pts = ev(z)
    d = Design(float(z[0]), float(z[1]), float(z[2]), opt.threshold_g)
    qx, qn = u.pa_to_psf(pts["max"].q_pa), u.pa_to_psf(pts["min"].q_pa)
    active = []
    lo, hi = opt.gamma0_bounds_deg
    if abs(z[0] - lo) < 1e-6 or abs(z[0] - hi) < 1e-6:
        active.append(f"gamma0 = {z[0]:g} deg (bound)")
    if "hmin" in pts and pts["hmin"].altitude_m - h_min_m - hm_m < 1.0:
        active.append(f"lowest deployment (all admissible histories) = {opt.h_min_ft:g} ft + {opt.hmin_margin_ft:g} ft margin")
    for s in ("max", "min"):
        if pts[s].altitude_m - h_min_m < 1.0:
            active.append(f"h_deploy(q_{s}) = {opt.h_min_ft:g} ft")
        if z[1] - pts[s].delay_s < 1e-3:
            active.append(f"t_sep = arming-to-peak-q delay of the q_{s} worst case")
    return CertifiedDesignResult(d, pts, objective_value(opt, qx, qn), (qx - qd) ** 2 + (qn - qd) ** 2, active,
                                 bool(r is not None and r.success), runs[-1]["message"], nit, len(cache), trace,
                                 time.perf_counter() - t0, runs, feasible=best is not None)


def _feasible(t, cache, h_min_m, hmin_margin_m=0.0):
    k = tuple(np.round(np.asarray(t["z"], float), 10))
    p = cache[k]
    return (all(p[s].altitude_m - h_min_m >= -0.5 and t["z"][1] - p[s].delay_s >= -1e-3 for s in ("max", "min"))
            and ("hmin" not in p or p["hmin"].altitude_m - h_min_m - hmin_margin_m >= -0.5))


STEP = np.array([0.01, 0.005, 0.005])          # central-difference steps (deg, s, s)


def fixed_history_points(m, design: Design, items, rtol=1e-9, late_sep_s=6.0):
    """InnerPoints of fixed histories: q, h and their z-derivatives by central differences of the
    re-flown FIXED history (at a fixed optimal control this is the envelope-theorem derivative of
    q*), and the arming-to-peak-q delay (history flown with a late separation).

    ``items``: list of (sense, history, adversary). One batch for everything."""
    z = np.array([design.gamma0_deg, design.t_sep_s, design.t_cd_s])
    pts = [z] + [z + s * e for s, e in zip(STEP, np.eye(3))] + [z - s * e for s, e in zip(STEP, np.eye(3))]
    hs, advs, zs = [], [], []
    for _, h, a in items:
        for p in pts:
            hs.append(h), advs.append(a), zs.append(p)
        hs.append(h), advs.append(a), zs.append(np.array([z[0], late_sep_s, 0.01]))
    kw = fly_args(m, design, advs)
    zz = np.array(zs)
    kw["gamma0_deg"] = zz[:, 0] + (kw["gamma0_deg"] - design.gamma0_deg)
    kw["t_sep_s"], kw["t_cd_s"] = zz[:, 1], zz[:, 2]
    fl = fly(m, stack(hs), rtol=rtol, stop="chute", **kw)
    q = fl.state("chute_deploy")["q_pa"]
    h = fl.state("chute_deploy")["altitude_m"]
    delay = fl.t_s("peak_q") - fl.t_s("armed")
    out = []
    ground = m.criteria.ground_altitude_m
    for k, (sense, hist, adv) in enumerate(items):
        o = 8 * k
        qq, hh = q[o:o + 7].copy(), h[o:o + 7].copy()
        # a lane that lands before its chute opens deploys "below ground": infeasible for the
        # altitude constraint, and q at deployment taken as 0 (the worst of all for q_min)
        miss = ~np.isfinite(qq)
        qq[miss], hh[miss] = 0.0, ground - 100.0
        out.append(InnerPoint(sense, float(qq[0]), float(hh[0]), (qq[1:4] - qq[4:7]) / (2 * STEP),
                              (hh[1:4] - hh[4:7]) / (2 * STEP), float(delay[o + 7]), hist, dict(adv)))
    return out


def ocp_adversary(adv: dict) -> dict:
    """The OCP's adversary parameters in the design file's names (nominal values left out)."""
    names = {"density_scale": ("density_scale", 1.0), "mass_scale": ("mass_scale", 1.0),
             "dv0_mps": ("velocity0_offset_mps", 0.0), "dgamma0_deg": ("gamma0_offset_deg", 0.0),
             "clock_drift_ppm": ("clock_drift_ppm", 0.0), "threshold_offset_g": ("threshold_offset_g", 0.0)}
    out = {}
    for k, v in (adv or {}).items():
        name, nom = names[k]
        if abs(float(v) - nom) > 1e-12:
            out[name] = float(v)
    return out


def ocp_inner(m, corners=None, starts=("riding",), altitude=True):
    """Inner solver of the certified outer problem: the OCPs (warm-started from the previous
    iterate): q_max, q_min and (``altitude``) the lowest deployment altitude "hmin"; q* (h*) and
    its envelope sensitivity from the OCP; h, its derivative (q senses) and the peak-q delay from
    the exact-event re-flight of the optimal control (``fixed_history_points``)."""
    from .ocp import solve_inner_ocp  # lazy: keeps casadi off start-up
    senses = ("max", "min", "hmin") if altitude else ("max", "min")

    def inner(d, warm):
        kw = {} if warm else {"starts": tuple(starts)}
        r = {s: solve_inner_ocp(m, d, s, corners=corners, warm=(warm or {}).get(s), refly=False, **kw)
             for s in senses}
        items = [(s, r[s].history(), ocp_adversary(r[s].adversary)) for s in senses]
        pts = fixed_history_points(m, d, items)
        out = {}
        for p in pts:
            sn = r[p.sense].sensitivity
            if p.sense == "hmin":
                # the optimum's own envelope sensitivity dh*/dz (the altitude is its objective)
                p.dh_dz = u.ft_to_m(np.array([sn["dh_dgamma0_ft_per_deg"], sn["dh_dt_sep_ft_per_s"],
                                              sn["dh_dt_cd_ft_per_s"]]))
                p.dq_dz = np.full(3, np.nan)
                p.extra = {"ocp_h_ft": r[p.sense].h_ft, "kkt": r[p.sense].kkt}
            else:
                p.dq_dz = u.psf_to_pa(np.array([sn["dq_dgamma0_psf_per_deg"], sn["dq_dt_sep_psf_per_s"],
                                                sn["dq_dt_cd_psf_per_s"]]))
                p.extra = {"ocp_q_psf": r[p.sense].q_psf, "kkt": r[p.sense].kkt}
            p.warm = r[p.sense]
            out[p.sense] = p
        return out
    return inner


def solve_certified_design(m, args, progress):
    """``optimize --method certified``: SLSQP on the certified inner optimum (optimal control) from
    the paper's design point (or --gamma0-deg/--t-sep-s/--t-cd-s); result dict for optimize.run."""
    unc = uncertainty_from_options(args)
    corners = {k: v for k, v in unc.items() if v} or None
    opt = OuterOptions(objective=args.objective, q_d_psf=args.q_d_psf, window_psf=tuple(args.window_psf),
                       gamma0_bounds_deg=tuple(args.gamma0_range_deg), t_cd_bounds_s=tuple(args.t_cd_range_s),
                       h_min_ft=args.h_min_ft, threshold_g=args.threshold_g, maxiter=args.certified_maxiter,
                       hmin_margin_ft=args.hmin_margin_ft)
    start = Design(args.gamma0_deg, args.t_sep_s, args.t_cd_s, args.threshold_g)
    seeds, boundary = certified_seeds(m, args, start, unc, progress)
    progress(f"certified design: optimal-control inner problems at every outer iterate, from {len(seeds)} seed(s)")
    inner_fn = ocp_inner(m, corners, args.ocp_starts)
    results, known, known_of = [], [], []
    for k, (labels, z) in enumerate(seeds):
        progress(f"certified design: seed {k + 1}/{len(seeds)} ({', '.join(labels)}): gamma0 {z[0]:.3f} deg, "
                 f"t_sep {z[1]:.3f} s, t_cd {z[2]:.3f} s")
        r_k = solve_outer_certified(m, Design(*map(float, z), args.threshold_g), inner_fn, opt=opt,
                                    progress=progress, join=known, join_tol=CERT_MERGE_TOL)
        results.append(r_k)
        j = r_k.runs[-1].get("joined") if r_k.runs else None
        if j is None and r_k.feasible:        # a run that went to its own end: later seeds may join it
            known.append(np.array([r_k.design.gamma0_deg, r_k.design.t_sep_s, r_k.design.t_cd_s]))
            known_of.append(k)
        elif j is not None:
            r_k.runs[-1]["joined_seed"] = seeds[known_of[j]][0]
    basins, r = certified_basins(opt, seeds, results)
    d = r.design
    qx, qn = (u.pa_to_psf(r.points[s].q_pa) for s in ("max", "min"))
    ocp_res = {s: r.points[s].warm for s in r.points}
    summary = {"design": d.as_dict(), "q_max_psf": qx, "q_min_psf": qn, "G": r.G, "objective_value": r.value,
               "h_deploy_q_max_ft": u.m_to_ft(r.points["max"].altitude_m),
               "h_deploy_q_min_ft": u.m_to_ft(r.points["min"].altitude_m),
               **({"h_deploy_min_ft": u.m_to_ft(r.points["hmin"].altitude_m)} if "hmin" in r.points else {}),
               "active_constraints": r.active, "corners": corners or {},
               "slsqp": {"success": r.success, "message": r.message, "iterations": r.iterations,
                         "inner_solves": r.evaluations, "runs": r.runs},
               "ocp": {s: _ocp_summary(ocp_res[s]) for s in ocp_res},
               "basins": basins,
               "seeds": [{"labels": labels, "start": [float(x) for x in z],
                          "end": [res.design.gamma0_deg, res.design.t_sep_s, res.design.t_cd_s],
                          "value": res.value, "G": res.G, "feasible": res.feasible, "iterations": res.iterations,
                          "inner_solves": res.evaluations, "wall_s": res.wall_s,
                          "joined": (res.runs[-1].get("joined_seed") if res.runs else None)}
                         for (labels, z), res in zip(seeds, results)],
               "boundary_basins": boundary,
               "trace": r.trace}
    doc = {"schema": SCHEMA, "method": "certified", "flight_spec": flight_spec_of(m, d), "objective": args.objective, "G": r.G,
           "active_constraints": r.active,
           "verification": {"certified_outer": {k: v for k, v in summary.items() if k != "boundary_basins"},
                            "basins": basins, "boundary_basins": boundary},
           "provenance": _provenance(m, args)}
    cands = {"ocp": {s: [(r.points[s].history, r.points[s].adversary, {})] for s in r.points}}
    return {"doc": doc, "design": d, "candidates": cands, "ocp": ocp_res, "method_summary": summary,
            "certified_outer": r, "basins": basins}


def certified_seeds(m, args, start: Design, unc: dict, progress=None):
    """The seeds of the certified SLSQP, in the order they run: with ``--certified-seeds basins``
    (default) the paper's Table 3 point, the optimum of every basin of the outer problem on the
    boundary structure (the paper method's global search, seconds), then the start and every
    ``--outer-start``; with ``start`` the start and the ``--outer-start``s only. Exact duplicates
    are one seed (their labels joined). A seed's run stops when it reaches the optimum of an
    earlier one (same basin, :data:`CERT_MERGE_TOL`).
    Returns ([(labels, z)], the boundary basins or None)."""
    seeds = []
    boundary = None
    if getattr(args, "certified_seeds", "basins") == "basins":
        bopt = OuterOptions(objective=args.objective, q_d_psf=args.q_d_psf, window_psf=tuple(args.window_psf),
                            gamma0_bounds_deg=tuple(args.gamma0_range_deg), t_cd_bounds_s=tuple(args.t_cd_range_s),
                            h_min_ft=args.h_min_ft, threshold_g=args.threshold_g, rtol=args.rtol,
                            maxiter=args.outer_maxiter, uncertainty={k: v for k, v in unc.items() if v})
        with Timer("boundary_search"):
            progress("certified design: seeds from the basins of the boundary-structure outer problem")
            br = search_outer(m, start, bopt, grid_from_options(args.outer_grid, bopt.uncertainty), paper_point=PAPER, progress=progress)
        boundary = br.extra["basins"]
        seeds.append((["paper_table3"], np.array([PAPER.gamma0_deg, PAPER.t_sep_s, PAPER.t_cd_s])))
        for k, b in enumerate(boundary, 1):
            d = b["design"]
            seeds.append(([f"boundary_basin_{k}"], np.array([d["gamma0_deg"], d["t_sep_s"], d["t_cd_s"]])))
    seeds.append((["start"], np.array([start.gamma0_deg, start.t_sep_s, start.t_cd_s])))
    seeds += [(["outer_start"], np.array(z, float)) for z in (getattr(args, "outer_start", None) or ())]
    out = []
    for labels, z in seeds:
        for lab2, z2 in out:
            if np.array_equal(z, z2):
                lab2 += [x for x in labels if x not in lab2]
                break
        else:
            out.append((list(labels), z))
    return out, boundary


#: certified optima closer than this (deg, s, s) are one basin. Wider than the boundary search's
#: 0.01: at the certified optimum two constraints are active (lowest deployment, separation after
#: the q_max worst case's peak q), G is flat along the curve they leave (1e-4 relative over
#: 0.012 deg, measured), and the certified SLSQP, restarted until a run gains < 0.01 %, stops
#: within ~0.015 deg of the same point from different seeds
CERT_MERGE_TOL = (0.05, 0.05, 0.05)
#: seeds whose ends stand for a basin: those every run has, whatever its start
FIXED_SEEDS = ("boundary_basin", "paper_table3")


def certified_basins(opt, seeds, results):
    """Merge the certified optima of the seeds into basins (:data:`CERT_MERGE_TOL`, best first) and
    choose the answer as ``outer.search_outer`` does (best feasible basin, ties by the smaller
    design). A basin's design is the best end among its FIXED seeds (the paper's point and the
    boundary basins, which every run has) that ran to their own end (not stopped on joining an
    earlier seed's basin): a start or ``--outer-start`` that reaches the same basin does not move
    the design inside it; one that reaches a new or better basin does."""
    MERGE_TOL = CERT_MERGE_TOL
    sgn = -1.0 if opt.objective == "margin" else 1.0

    def z_of(r):
        return np.array([r.design.gamma0_deg, r.design.t_sep_s, r.design.t_cd_s])
    order = sorted(range(len(results)), key=lambda k: (not results[k].feasible, sgn * results[k].value,
                                                       tuple(z_of(results[k]))))
    groups = []
    for k in order:
        for g in groups:
            r0 = results[g[0]]
            if r0.feasible == results[k].feasible and np.all(np.abs(z_of(results[k]) - z_of(r0)) <= np.array(MERGE_TOL)):
                g.append(k)
                break
        else:
            groups.append([k])
    def fixed(k):
        return any(lab.startswith(FIXED_SEEDS) for lab in seeds[k][0])

    def joined(k):
        return bool(results[k].runs) and results[k].runs[-1].get("joined") is not None
    for g in groups:   # representative first: the best fixed seed's own end (not one that joined)
        g.sort(key=lambda k: (not fixed(k), joined(k), order.index(k)))
    reps = [results[g[0]] for g in groups]
    feas = [r for r in reps if r.feasible] or reps
    vb = min(sgn * r.value for r in feas)
    best = min((r for r in feas if sgn * r.value <= vb + TIE_REL * max(abs(vb), 1e-12)), key=lambda r: tuple(z_of(r)))
    basins = []
    for g in groups:
        r = results[g[0]]
        qx, qn = (u.pa_to_psf(r.points[s].q_pa) for s in ("max", "min"))
        ends = np.array([z_of(results[k]) for k in g])
        basins.append({"design": r.design.as_dict(), "objective": opt.objective, "value": r.value, "G": r.G,
                       "q_max_psf": qx, "q_min_psf": qn,
                       "h_deploy_q_max_ft": u.m_to_ft(r.points["max"].altitude_m),
                       "h_deploy_q_min_ft": u.m_to_ft(r.points["min"].altitude_m),
                       **({"h_deploy_min_ft": u.m_to_ft(r.points["hmin"].altitude_m)} if "hmin" in r.points else {}),
                       "active_constraints": list(r.active), "feasible": bool(r.feasible),
                       "starts": sorted({lab for k in g for lab in seeds[k][0]}),
                       "polishes": len(g), "polished_spread": np.ptp(ends, axis=0).tolist(),
                       "ends": [{"labels": seeds[k][0], "design": results[k].design.as_dict(), "G": results[k].G,
                                 "value": results[k].value, "feasible": bool(results[k].feasible),
                                 "joined": joined(k)} for k in g],
                       "merge_tol": list(MERGE_TOL),
                       "contains_start": any("start" in seeds[k][0] for k in g),
                       "contains_paper_point": any("paper_table3" in seeds[k][0] for k in g),
                       "inner_solves": int(sum(results[k].evaluations for k in g)),
                       "wall_s": float(sum(results[k].wall_s for k in g)),
                       "chosen": r is best})
    return basins, best


def _ocp_summary(o) -> dict:
    return {"q_psf": o.q_psf, "h_deploy_ft": o.h_ft, "t_arm_s": o.t_arm_s, "t_sep_s": o.t_sep_s, "t_deploy_s": o.t_deploy_s,
            "constrained_arc_s": o.constrained_arc_s, "arming_multiplier": o.arming_multiplier,
            "kkt": o.kkt, "agreement": o.agreement, "sensitivity": o.sensitivity, "adversary": o.adversary,
            "solve_s": o.solve_s}
