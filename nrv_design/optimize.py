"""python -m nrv_design.optimize: the paper's min-max design, verified.

Phases (timed): 1. inner worst-case C_A problems at the starting design (sin^2 method, multi-start,
batched BFGS); 2. outer design with the extremal structure fixed (paper's decomposition, SLSQP);
3. inner problems re-solved at the optimum (structure confirmed or not); 4. Pontryagin check
(costates + switching function) of the boundary extremals and of the re-solved ones; 5. design
file (out/design.json). ``--json`` prints a machine-readable result (docs/design.md).
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

from nrv_sim import designfile, units as u
from nrv_sim.config import check_entry_angle
from nrv_sim.errors import InputError, run_cli
from nrv_ros.args import ArgumentParser
from nrv_sim.paper import PAPER_TABLE3  # the paper's Table 3 (one source: nrv_sim.paper)

from nrv_timers.core import SettingsError, TimerSettings
from nrv_timers.options import add_timer_options, settings_from_args

from .core import PAPER, Design, Progress, Stats, Timer
from .outer import add_uncertainty_options, grid_from_options

MULTISTARTS = ((-25.0, 4.8, 6.5), (-29.5, 2.4, 9.0))
OUTER_T_SEP_MAX_S = 10.0          # the outer problem's bound on t_sep (outer.OuterOptions.t_sep_bounds_s)


def build_parser():
    p = ArgumentParser(prog="python -m nrv_design.optimize",
                description="Min-max design of the NRV timer settings (separation t_sep after the "
                            "A_x threshold, chute t_cd after separation) and entry angle gamma0 against "
                            "worst-case C_A histories inside the aero-table bounds.")
    g = p.add_argument_group("method")
    g.add_argument("--method", choices=("certified", "paper"), default="certified",
                   help="certified (default): the outer problem sees the certified inner worst case (optimal "
                        "control + independent search) at every step; paper: the paper's decomposition "
                        "(structure fixed, Table 2/3 reproduction). Either way the chosen design is certified "
                        "at the end (unless --no-certify) and the design file carries its worst-case histories")
    g.add_argument("--no-certify", action="store_true",
                   help="do not certify the chosen design (the prediction is then the method's own, not certified)")
    g.add_argument("--search-size", type=int, default=None,
                   help="histories the certification's independent search flies (default: its own default)")
    g.add_argument("--search-seed", type=int, default=0, help="seed of the certification search (default 0)")
    g.add_argument("--ocp-starts", nargs="+", default=["riding"], metavar="START",
                   help="starting histories of the cold optimal-control solves: paper, bangbang, riding, sin2, "
                        "random:N (default: riding; all of them converged to the same optimum at the designs "
                        "tried, docs/design.md; the independent search checks the answer either way)")
    g.add_argument("--certified-maxiter", type=int, default=15,
                   help="SLSQP iterations of --method certified (default 15)")
    g.add_argument("--certified-seeds", choices=("basins", "start"), default="basins",
                   help="seeds of --method certified: basins (default): the optimum of every basin of the "
                        "boundary-structure outer problem (its global search, seconds), the paper's Table 3 point, "
                        "the start and every --outer-start, one certified SLSQP (~0.5-1 min) each; start: the start "
                        "and the --outer-starts only")
    g.add_argument("--bangbang-candidates", action="store_true",
                   help="add the bang-bang switch-time extremals (~5 s) to the certification's candidates")
    g = p.add_argument_group("mission and starting point")
    g.add_argument("--mission", default=None, help="mission YAML (default: the packaged NRV mission)")
    g.add_argument("--gamma0-deg", type=float, default=PAPER.gamma0_deg, help="starting entry angle [deg] (default -27.55)")
    add_timer_options(g, TimerSettings(PAPER.threshold_g, PAPER.t_sep_s, PAPER.t_cd_s),
                      prefix="the start (the threshold held fixed): ")
    g = p.add_argument_group("outer problem")
    g.add_argument("--objective", choices=("G", "minimax", "margin"), default="G",
                   help="G = (q_max-q_d)^2+(q_min-q_d)^2 (paper); minimax = max |q - q_d|; "
                        "margin = maximise the distance of [q_min, q_max] inside the window")
    g.add_argument("--q-d-psf", type=float, default=2000.0, help="desired q at deployment [psf] (default 2000)")
    g.add_argument("--window-psf", type=float, nargs=2, default=(800.0, 2400.0), metavar=("LO", "HI"),
                   help="acceptable q window for --objective margin [psf] (default 800 2400)")
    g.add_argument("--gamma0-range-deg", type=float, nargs=2, default=(-30.0, -25.0), metavar=("LO", "HI"),
                   help="bounds on gamma0 [deg] (default -30 -25)")
    g.add_argument("--t-cd-range-s", type=float, nargs=2, default=(0.5, 30.0), metavar=("LO", "HI"),
                   help="bounds on t_cd [s] (default 0.5 30)")
    g.add_argument("--h-min-ft", type=float, default=1500.0, help="minimum deployment altitude [ft] (default 1500)")
    g.add_argument("--hmin-margin-ft", type=float, default=10.0,
                   help="--method certified: the optimal-control lowest deployment over all admissible histories must "
                        "clear --h-min-ft by this much (default 10 ft: the independent search found up to 4.5 ft lower, "
                        "its cause not established), so the certified value stays above the floor")
    g.add_argument("--outer-maxiter", type=int, default=40, help="SLSQP iterations (default 40)")
    g.add_argument("--multistart", action="store_true",
                   help="also start the outer SLSQP at gamma0 = -25 deg (t_sep 4.8, t_cd 6.5 s) and -29.5 deg "
                        "(2.4, 9.0 s), in lockstep (one batch per round); the best feasible answer wins. "
                        "Default for --objective minimax/margin")
    g.add_argument("--outer-start", type=float, nargs=3, action="append", default=None,
                   metavar=("GAMMA0_DEG", "T_SEP_S", "T_CD_S"),
                   help="one more start of the outer search (repeatable); it only adds a start: the answer is "
                        "the best basin the search finds, whatever the start (docs/design.md, 'Basins')")
    g.add_argument("--outer-grid", type=int, nargs=3, default=None, metavar=("N_GAMMA0", "N_T_SEP", "N_T_CD"),
                   help="grid of the global outer search (default 11 12 24, about 12,000 lanes; 0 0 0: no grid, "
                        "only the starts). Off by default with uncertainty corners (each design then costs "
                        "2 lanes per corner)")
    g.add_argument("--nested", action="store_true",
                   help="also run the full nested min-max (inner worst case re-solved at every outer "
                        "evaluation; ~1-2 min) and store it in the design file (verification.nested)")
    g.add_argument("--nested-inner", choices=("bangbang", "sin2"), default="bangbang",
                   help="inner solver of --nested: bang-bang switch times (default) or the sin^2 method")
    g.add_argument("--nested-maxiter", type=int, default=6, help="SLSQP iterations of --nested (default 6)")
    g = p.add_argument_group("inner problems (sin^2 method)")
    g.add_argument("--degree", type=int, default=2, help="polynomial degree per segment (paper: 2)")
    g.add_argument("--starts", type=int, default=1, help="random starts per problem beside the mid-bound start (default 1)")
    g.add_argument("--inner-maxiter", type=int, default=12, help="BFGS iterations (default 12)")
    g.add_argument("--seed", type=int, default=1, help="random seed of the multi-start (default 1)")
    g.add_argument("--rtol", type=float, default=1e-7, help="integrator relative tolerance in the iterations (default 1e-7)")
    g.add_argument("--skip-initial-inner", action="store_true",
                   help="do not solve the inner problems at the starting design (only at the optimum)")
    g = p.add_argument_group("extra uncertainties in the worst case (corners combined with the C_A extremals)")
    add_uncertainty_options(g)
    g = p.add_argument_group("verification and outputs")
    g.add_argument("--no-verify", action="store_true", help="skip the Pontryagin check")
    g.add_argument("--out", default="out/design.json", help="design file (default out/design.json)")
    g.add_argument("--figures", default=None, metavar="DIR", help="write Fig. 3/4 analogues (PNG) into DIR")
    g.add_argument("--maps", default=None, metavar="DIR",
                   help="also write the sensitivity maps and the extremal-structure map (PNG) into DIR "
                        "(~15 s more; default off)")
    g.add_argument("--bangbang", action="store_true",
                   help="also solve the inner problems at the optimum with bang-bang switch times "
                        "(arming instant as a control; ~5 s more) and report them beside the boundary case")
    g.add_argument("--json", action="store_true", help="print the result as JSON on stdout (docs/design.md)")
    g.add_argument("--quiet", action="store_true", help="no progress display on stderr")
    return p


def _check(args):
    def bad(name, v, why):
        raise InputError("command line", name, v, why)
    check_entry_angle(args.gamma0_deg, "command line", "--gamma0-deg")
    lo, hi = args.gamma0_range_deg
    if not (-90 < lo < hi < 0):
        bad("--gamma0-range-deg", [lo, hi], "need -90 < LO < HI < 0")
    try:
        settings_from_args(args, TimerSettings())       # the timer's own limits, named by their option
    except SettingsError as e:
        bad(e.field, e.value, e.reason)
    if not (0 < args.t_cd_range_s[0] < args.t_cd_range_s[1]):
        bad("--t-cd-range-s", list(args.t_cd_range_s), "need 0 < LO < HI")
    if not (0 <= args.degree <= 6):
        bad("--degree", args.degree, "must be in [0, 6]")
    if args.starts < 0 or args.inner_maxiter < 1 or args.outer_maxiter < 1 or args.nested_maxiter < 1:
        bad("--starts/--inner-maxiter/--outer-maxiter", (args.starts, args.inner_maxiter, args.outer_maxiter), "must be >= 0 / >= 1")
    if not (1e-12 <= args.rtol <= 1e-3):
        bad("--rtol", args.rtol, "must be in [1e-12, 1e-3]")
    for k in ("q_d_psf", "h_min_ft", "hmin_margin_ft"):
        v = getattr(args, k)
        if not (math.isfinite(v) and v >= 0):
            bad("--" + k.replace("_", "-"), v, "must be finite and >= 0")
    for k in ("density_unc", "mass_unc", "v0_unc_fps", "gamma0_unc_deg", "clock_ppm", "threshold_unc_g"):
        v = getattr(args, k)
        if not (math.isfinite(v) and v >= 0):
            bad("--" + k.replace("_", "-"), v, "must be finite and >= 0")
    if args.threshold_unc_g > 20.0:
        bad("--threshold-unc-g", args.threshold_unc_g, "must be <= 20 g (the g-switch's threshold-offset range)")
    if args.density_unc >= 0.5 or args.mass_unc >= 0.5:
        bad("--density-unc/--mass-unc", max(args.density_unc, args.mass_unc), "must be < 0.5")
    if args.search_size is not None and not (100 <= args.search_size <= 10_000_000):
        bad("--search-size", args.search_size, "must be in [100, 10000000]")
    for st in args.ocp_starts:
        if st not in ("paper", "bangbang", "riding", "sin2", "bangbang_solved", "sin2_solved") and not (st.startswith("random:") and st[7:].isdigit()):
            bad("--ocp-starts", st, "expected paper, bangbang, riding, sin2 or random:N")
    lo_g, hi_g = args.gamma0_range_deg
    lo_c, hi_c = args.t_cd_range_s
    for z in args.outer_start or ():
        if not all(math.isfinite(v) for v in z):
            bad("--outer-start", list(z), "must be finite numbers GAMMA0_DEG T_SEP_S T_CD_S")
        if not (lo_g <= z[0] <= hi_g):
            bad("--outer-start", list(z), f"GAMMA0_DEG must be in --gamma0-range-deg [{lo_g:g}, {hi_g:g}]")
        if not (0.0 <= z[1] <= OUTER_T_SEP_MAX_S):
            bad("--outer-start", list(z), f"T_SEP_S must be in [0, {OUTER_T_SEP_MAX_S:g}] s")
        if not (lo_c <= z[2] <= hi_c):
            bad("--outer-start", list(z), f"T_CD_S must be in --t-cd-range-s [{lo_c:g}, {hi_c:g}] s")
    if args.outer_grid is not None:
        n = args.outer_grid
        if not (all(k == 0 for k in n) or (2 <= n[0] <= 101 and 2 <= n[1] <= 101 and 3 <= n[2] <= 401)):
            bad("--outer-grid", list(n), "need 0 0 0 (no grid) or N_GAMMA0, N_T_SEP in [2, 101] and N_T_CD in [3, 401]")
    if args.certified_maxiter < 1:
        bad("--certified-maxiter", args.certified_maxiter, "must be >= 1")
    lo, hi = args.window_psf
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        bad("--window-psf", [lo, hi], "need finite 0 <= LO < HI [psf]")
    check_output_path("--out", args.out)
    for k in ("figures", "maps"):
        d = getattr(args, k)
        if d is not None and Path(d).exists() and not Path(d).is_dir():
            bad("--" + k, d, "exists and is not a directory")


def check_output_path(option, path):
    """Before any work: the design file must be a regular file (or not exist yet) in a directory we
    may create and write."""
    from nrv_sim.outputs import check_target
    p = Path(path)
    if p.parent.is_dir():
        check_target(path, option)       # a device, a directory, an unwritable place: refused
        return
    if p.exists() and not p.is_file():
        raise InputError("command line", option, str(path), "exists and is not a regular file")
    parent = p.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise InputError("command line", option, str(path), f"cannot write in {parent}")


def _ext_dict(e, cs=None):
    d = {"q_psf": u.pa_to_psf(e.q_pa), "q_pa": e.q_pa, "h_deploy_ft": u.m_to_ft(e.altitude_m),
         "h_deploy_m": e.altitude_m, "before": e.structure["before"], "after": e.structure["after"],
         "frac_before": e.structure["frac_before"], "frac_after": e.structure["frac_after"],
         "a": list(map(float, e.a)), "iterations": e.iterations, "grad_inf": e.grad_inf,
         "t_arm_s": e.t_arm_s, "t_sep_s": e.t_sep_s, "t_cd_s": e.t_cd_s}
    if cs is not None:
        d["pontryagin"] = _cs_dict(cs)
    return d


def _cs_dict(cs):
    return {"agreement": cs.agreement, "agreement_before_separation": cs.agreement_before,
            "agreement_after_separation": cs.agreement_after, "switches_s": cs.switches_s,
            "t_arm_s": cs.t_arm_s, "t_sep_s": cs.t_sep_s, "t_chute_s": cs.t_f_s}


def run(args, progress):
    """The whole run: the method's design, its certification, the design file (written once)."""
    from nrv_sim.config import DEFAULT_MISSION, load_mission

    from nrv_sim import designfile

    t_start = time.perf_counter()
    Stats.reset()
    m = load_mission(args.mission or DEFAULT_MISSION)
    if args.method == "paper":
        res = _run_paper(args, m, progress)
    else:
        res = _run_certified(args, m, progress)
    with Timer("certification"):
        res["certification"] = _certify(args, m, res, progress)
    res["path"] = str(designfile.write_design(res["doc"], args.out))
    res["wall_s"] = time.perf_counter() - t_start
    return res


def _certify(args, m, res, progress):
    """Certify the chosen design: every method's candidates re-flown, the most extreme per sense;
    the design file's predicted block and worst-case histories come from it."""
    from . import certified as C
    from .worstcase import predicted_block
    d = res["design"]
    cands = {"boundary": C.boundary_candidates()}
    if res.get("bb"):
        cands["bang_bang"] = {r.problem.sense: [(r.history(), {}, {})] for r in res["bb"]}
    elif args.bangbang_candidates:
        cands["bang_bang"] = C.bangbang_candidates(m, d, progress)
    for meth, per in (res.get("candidates") or {}).items():
        cands[meth] = per
    extra = {}
    if not args.no_certify:
        more = C.certification_candidates(m, d, cands, args, progress)
        extra = {k: more.pop(k) for k in list(more) if k.startswith("_")}
        for meth, per in more.items():          # merged per sense (the method may have solved some)
            cands.setdefault(meth, {}).update(per)
    cert = C.certify_at(m, d, cands, progress=progress)
    cert.phase_s.update({k[1:]: v for k, v in extra.items() if k.endswith("_s")})
    res["certification_extra"] = extra
    methods = sorted(cert.by_method)
    certified = not args.no_certify
    source = ("certified: most extreme of " if certified else "NOT certified (--no-certify): most extreme of ") \
        + ", ".join(methods) + ", re-flown by the exact-event integrator"
    doc = res["doc"]
    method_pred = doc.get("predicted")
    doc["predicted"] = predicted_block(m, cert.worst["max"], cert.worst["min"], args.q_d_psf, source,
                                       cert.worst.get("hmin"))
    doc["predicted"]["certified"] = certified
    if method_pred is not None:
        doc["predicted"]["method_prediction"] = method_pred
    doc["worst_case"] = {s: w.to_dict() for s, w in cert.worst.items()}
    doc["certification"] = cert.as_dict()
    doc["G"] = doc["predicted"]["G"]
    return cert


def _run_paper(args, m, progress):
    """The paper's decomposition (structure fixed), Table 2/3; extras on request."""
    from nrv_sim.history import BoundSelect

    from nrv_sim import designfile
    from .inner import InnerOptions, solve_inner
    from .outer import OuterOptions, search_outer

    start = Design(args.gamma0_deg, args.t_sep_s, args.t_cd_s, args.threshold_g)
    iopt = InnerOptions(degree=args.degree, starts=args.starts, seed=args.seed, maxiter=args.inner_maxiter,
                        rtol=max(args.rtol, 1e-9) if args.rtol > 1e-8 else args.rtol)
    from nrv_design.outer import uncertainty_from_options
    unc = uncertainty_from_options(args)
    oopt = OuterOptions(objective=args.objective, q_d_psf=args.q_d_psf, window_psf=tuple(args.window_psf),
                        gamma0_bounds_deg=tuple(args.gamma0_range_deg), t_cd_bounds_s=tuple(args.t_cd_range_s),
                        h_min_ft=args.h_min_ft, threshold_g=args.threshold_g, rtol=args.rtol,
                        maxiter=args.outer_maxiter, uncertainty={k: v for k, v in unc.items() if v},
                        starts=(MULTISTARTS if (args.multistart or args.objective != "G") else ()))
    res = {}
    inner0 = None
    if not args.skip_initial_inner:
        with Timer("inner_at_start"):
            progress("inner problems at the starting design")
            inner0 = solve_inner(m, start, iopt, progress)
    with Timer("outer"):
        progress("outer design (structure fixed: C_A max/min and min/max): global search")
        outer = search_outer(m, start, oopt, grid_from_options(args.outer_grid, oopt.uncertainty),
                             outer_starts=[tuple(z) for z in (args.outer_start or ())], paper_point=PAPER,
                             progress=progress)
    with Timer("inner_at_optimum"):
        progress("inner problems re-solved at the optimum")
        inner1 = solve_inner(m, outer.design, iopt, progress)
    cs = {}
    fl_v = None
    if not args.no_verify:
        with Timer("pontryagin"):
            progress("Pontryagin check (costates backward)")
            from .inner import history_from_b
            from .pontryagin import verify
            hs = [BoundSelect("max", "min"), BoundSelect("min", "max"),
                  history_from_b(inner1.best["max"].b, args.degree), history_from_b(inner1.best["min"].b, args.degree)]
            out, fl_v = verify(m, outer.design, hs, ["max", "min", "max", "min"], max_step_s=0.02)
            cs = {"boundary_max": out[0], "boundary_min": out[1], "sin2_max": out[2], "sin2_min": out[3]}
    same = all(inner1.best[s].structure["before"] == b and inner1.best[s].structure["after"] == a
               for s, (b, a) in zip(("max", "min"), oopt.structure))
    d = outer.design
    bx = inner1.checks
    doc = {
        "schema": designfile.SCHEMA,
        "flight_spec": designfile.flight_spec_of(m, d),
        "objective": args.objective,
        "method": "paper",
        "predicted": {"q_max_psf": outer.q_max_psf, "q_max_pa": u.psf_to_pa(outer.q_max_psf),
                      "q_min_psf": outer.q_min_psf, "q_min_pa": u.psf_to_pa(outer.q_min_psf),
                      "h_deploy_q_max_ft": outer.h_max_ft, "h_deploy_q_max_m": u.ft_to_m(outer.h_max_ft),
                      "h_deploy_q_min_ft": outer.h_min_ft, "h_deploy_q_min_m": u.ft_to_m(outer.h_min_ft),
                      "structure": {"q_max": {"before": "max", "after": "min"}, "q_min": {"before": "min", "after": "max"}},
                      "source": "boundary_structure (paper's decomposition; NOT the true worst case: "
                                "run --bangbang for it, docs/design.md)"},
        "G": outer.G,
        "extremals": {"max": _ext_dict(inner1.best["max"], cs.get("sin2_max")),
                      "min": _ext_dict(inner1.best["min"], cs.get("sin2_min")),
                      "degree": args.degree},
        "active_constraints": outer.active,
        "constraints": outer.constraints,
        "peak_q_delay_s": outer.peak_delay_s,
        "verification": {
            "structure_unchanged_at_optimum": same,
            "between_check": bx,
            "pontryagin": {k: _cs_dict(v) for k, v in cs.items()},
            "inner_at_start": ({s: _ext_dict(inner0.best[s]) for s in ("max", "min")} if inner0 else None),
            "outer_success": outer.success, "outer_message": outer.message,
            "basins": outer.extra["basins"],
            "outer_search": {k: v for k, v in outer.extra["search"].items() if k != "profile"},
        },
        "provenance": _provenance(m, args),
    }
    if args.figures and fl_v is not None:
        with Timer("figures"):
            figures(fl_v, args.figures)
    bb = None
    if args.bangbang or args.maps or args.nested:
        with Timer("bangbang"):
            progress("inner problems with bang-bang switch times at the optimum")
            from .bangbang import BBProblem, solve_bangbang, verify_bangbang
            bb = solve_bangbang(m, [BBProblem(d, "max"), BBProblem(d, "min")], progress=progress)
            bcs, _ = verify_bangbang(m, bb, max_step_s=0.02)
            doc["extremals"]["bang_bang"] = {r.problem.sense: {**r.describe(), "pontryagin": _cs_dict(c)}
                                             for r, c in zip(bb, bcs)}
            _honest_predicted(doc, bb, args.q_d_psf)
    nested = None
    if args.nested:
        with Timer("nested"):
            progress(f"nested min-max (inner: {args.nested_inner} re-solved at every outer evaluation)")
            from .nested import InnerSettings, solve_nested, true_worst_case
            nopt = OuterOptions(**{**vars(oopt), "maxiter": args.nested_maxiter, "uncertainty": {}})
            nr = solve_nested(m, start, nopt, InnerSettings(kind=args.nested_inner), progress=progress)
            progress("true (bang-bang) worst case of both designs")
            tw = true_worst_case(m, [d, nr.design], opt=nopt)
            nested = {"inner": args.nested_inner, "design": nr.design.as_dict(),
                      "q_max_psf": nr.q_max_psf, "q_min_psf": nr.q_min_psf, "G": nr.G,
                      "h_deploy_q_max_ft": nr.h_max_ft, "h_deploy_q_min_ft": nr.h_min_ft,
                      "peak_q_delay_s": nr.peak_delay_s, "active_constraints": nr.active,
                      "q_max_boundary_psf": nr.extra["q_max_boundary_psf"],
                      "q_min_boundary_psf": nr.extra["q_min_boundary_psf"],
                      "inner_at_optimum": nr.extra["inner_at_optimum"], "starts": nr.starts,
                      "slsqp": {"success": nr.success, "message": nr.message, "iterations": nr.iterations,
                                "evaluations": nr.extra["evaluations"]},
                      "true_worst_case": {"decomposition_design": tw[0], "nested_design": tw[1]}}
            doc["verification"]["nested"] = nested
    maps = None
    if args.maps:
        with Timer("maps"):
            progress("sensitivity maps and extremal-structure map")
            from pathlib import Path as _P

            from .tools.maps import sensitivity_maps, structure_map
            sm = sensitivity_maps(m, d, args.maps)
            rows = structure_map(m, d, outpath=_P(args.maps) / "design_structure_map.png", progress=progress)
            maps = {"sensitivity": {k: v["path"] for k, v in sm.items()}, "structure": rows}
    from .inner import history_from_b as _hb
    sin2 = {s_: [(_hb(inner1.best[s_].b, args.degree), {}, {})] for s_ in ("max", "min")}
    return {"doc": doc, "design": d, "candidates": {"sin2": sin2}, "outer": outer, "basins": outer.extra["basins"], "bb": bb, "nested": nested, "maps": maps, "inner0": inner0,
            "inner1": inner1, "cs": cs, "same": same}


def _run_certified(args, m, progress):
    from .nested_certified import solve_certified_design
    return solve_certified_design(m, args, progress)


def _provenance(m, args):
    from .core import provenance
    return provenance(m, args)


def _honest_predicted(doc, bb, q_d):
    """predicted = the worst case actually found (bang-bang, or the boundary structure if that is
    more extreme); the paper-structure numbers stay under predicted.boundary_structure."""
    pr = doc["predicted"]
    bs = pr.get("boundary_structure") or {k: pr[k] for k in list(pr) if k != "source"}
    bmax, bmin = bb
    qx = max(bmax.q_psf, bs["q_max_psf"])
    qn = min(bmin.q_psf, bs["q_min_psf"])
    hx = bmax.altitude_m if bmax.q_psf >= bs["q_max_psf"] else bs["h_deploy_q_max_m"]
    hn = bmin.altitude_m if bmin.q_psf <= bs["q_min_psf"] else bs["h_deploy_q_min_m"]
    doc["predicted"] = {
        "source": "bang_bang (true worst case found: switch-time extremals, arming instant as a control)",
        "q_max_psf": qx, "q_max_pa": u.psf_to_pa(qx), "q_min_psf": qn, "q_min_pa": u.psf_to_pa(qn),
        "h_deploy_q_max_ft": u.m_to_ft(hx), "h_deploy_q_max_m": hx,
        "h_deploy_q_min_ft": u.m_to_ft(hn), "h_deploy_q_min_m": hn,
        "G": (qx - q_d) ** 2 + (qn - q_d) ** 2,
        "structure": {"q_max": {"before": "/".join(bmax.describe()["codes_before"]), "after": "min"},
                      "q_min": {"before": "/".join(bmin.describe()["codes_before"]), "after": "max"}},
        "boundary_structure": {**bs, "source": "paper's boundary structure (max/min, min/max): what the design optimised"},
    }


def figures(fl, outdir):
    from pathlib import Path

    from nrv_sim.tools.plots import flight_axes, draw_flight, save
    Path(outdir).mkdir(parents=True, exist_ok=True)
    for lane, name, title in ((0, "design_fig3_qmax.png", "Fig. 3 analogue: C_A max before / min after separation (q max)"),
                              (1, "design_fig4_qmin.png", "Fig. 4 analogue: C_A min before / max after separation (q min)")):
        fig, axs = flight_axes(title)
        draw_flight(axs, fl.trajectory(lane), fl.events_of(lane))
        save(fig, Path(outdir) / name)


def json_summary(r) -> dict:
    """``nrv-design-result/2``: the top level is the design the run chose and its (certified) worst
    case; each method's own numbers sit under ``methods.<name>``."""
    doc = r["doc"]
    p = doc["predicted"]
    out = {
        "schema": "nrv-design-result/2", "method": doc["method"],
        **designfile.design_point(doc), "objective": doc["objective"],
        "q_max_psf": p["q_max_psf"], "q_min_psf": p["q_min_psf"],
        "h_deploy_q_max_ft": p["h_deploy_q_max_ft"], "h_deploy_q_min_ft": p["h_deploy_q_min_ft"],
        "h_deploy_min_ft": p.get("h_deploy_min_ft"), "h_deploy_min_source": p.get("h_deploy_min_source"),
        "G": p["G"], "all_pass": p["all_pass"], "certified": p["certified"], "predicted_source": p["source"],
        "worst_case_sources": {s: w["source"] for s, w in doc["worst_case"].items()},
        "certification": doc["certification"],
        "methods": {doc["method"]: (_paper_summary(r) if doc["method"] == "paper" else r.get("method_summary"))},
        "basins": r.get("basins"),
        "design_file": r["path"],
        "trajectories": Stats.trajectories, "batches": Stats.batches,
        "phase_s": dict(Stats.phases), "wall_s": r["wall_s"],
    }
    return out


def _pontryagin_summary(c):
    return {"before_separation": c.agreement_before, "after_separation": c.agreement_after,
            "whole_flight": c.agreement, "switches_s": c.switches_s}


def _paper_summary(r) -> dict:
    """The paper method's own numbers (boundary structure, Table 3) and its verification extras."""
    doc, cs, o = r["doc"], r["cs"], r["outer"]
    ex = doc["extremals"]
    return {
        "design": o.design.as_dict(),
        "q_max_psf": o.q_max_psf, "q_min_psf": o.q_min_psf, "h_deploy_q_max_ft": o.h_max_ft,
        "h_deploy_q_min_ft": o.h_min_ft, "G": o.G, "structure": "boundary (max/min for q_max, min/max for q_min)",
        "active_constraints": doc["active_constraints"],
        "extremals": {s: {"before": ex[s]["before"], "after": ex[s]["after"], "q_psf": ex[s]["q_psf"],
                          "h_deploy_ft": ex[s]["h_deploy_ft"], "a": ex[s]["a"]} for s in ("max", "min")},
        "structure_unchanged_at_optimum": doc["verification"]["structure_unchanged_at_optimum"],
        "between_check": doc["verification"]["between_check"]["between"],
        "pontryagin_agreement": {k: _pontryagin_summary(v) for k, v in cs.items()},
        "bang_bang": ({k: {kk: v[kk] for kk in ("q_psf", "codes_before", "switch_before_s", "codes_after", "t_arm_s",
                                                 "arm_by_jump")}
                       | {"pontryagin_agreement": {"before_separation": v["pontryagin"]["agreement_before_separation"],
                                                   "after_separation": v["pontryagin"]["agreement_after_separation"]}}
                       for k, v in ex["bang_bang"].items()} if "bang_bang" in ex else None),
        "outer_starts": o.starts or None,
        "basins": o.extra.get("basins"),
        "outer_search": o.extra.get("search"),
        "nested": r.get("nested"),
    }


def report(r) -> str:
    doc = r["doc"]
    L = [_paper_report(r) if doc["method"] == "paper" else _certified_report(r), "", certification_report(r)]
    L.append("")
    L.append(f"design file: {r['path']}")
    L.append(f"trajectories flown {Stats.trajectories} in {Stats.batches} batches; phases: "
             + ", ".join(f"{k} {v:.2f} s" for k, v in Stats.phases.items()) + f"; wall {r['wall_s']:.2f} s")
    return "\n".join(L)


def _certified_report(r) -> str:
    s = r["method_summary"]
    d = s["design"]
    L = ["== Certified design (the outer problem sees the optimal-control worst case at every step) =="]
    L.append(f"  gamma0 {d['gamma0_deg']:.3f} deg, t_sep {d['t_sep_s']:.3f} s after A_x = {d['threshold_g']:g} g, "
             f"t_cd {d['t_cd_s']:.3f} s after separation")
    L.append(f"  optimal-control worst case: q {s['q_min_psf']:.1f}..{s['q_max_psf']:.1f} psf, G {s['G']:.4g} psf^2; "
             f"deployment {s['h_deploy_q_max_ft']:.0f} / {s['h_deploy_q_min_ft']:.0f} ft")
    if s.get("h_deploy_min_ft") is not None:
        L.append(f"  lowest deployment over the admissible histories (optimal control): {s['h_deploy_min_ft']:.1f} ft")
    L.append("  active constraints: " + (", ".join(s["active_constraints"]) or "none"))
    if s.get("boundary_basins"):
        L.append(basin_report(s["boundary_basins"], title="boundary-structure outer problem (the seeds)"))
    if s.get("basins"):
        L.append(basin_report(s["basins"], title="certified outer problem, one certified SLSQP per seed"))
    sl = s["slsqp"]
    L.append(f"  SLSQP: {sl['message']} ({sl['iterations']} iterations in {len(sl.get('runs') or [1])} run(s), "
             f"each restarted from the best feasible iterate; {sl['inner_solves']} inner solves)")
    for sense in ("max", "min"):
        o = s["ocp"][sense]
        arc = ", ".join(f"[{a:.3f}, {b:.3f}]" for a, b in o["constrained_arc_s"]) or "none"
        ag = ", ".join(f"{k.replace('agreement_', '')} {100 * v:.1f} %" for k, v in o["agreement"].items()
                       if isinstance(v, (int, float)))
        L.append(f"  q_{sense}: IPOPT {o['kkt'].get('return_status')}, inf_pr {o['kkt'].get('inf_pr', float('nan')):.1e}, "
                 f"inf_du {o['kkt'].get('inf_du', float('nan')):.1e}; A_x <= threshold active on {arc} s; "
                 f"arming {o['t_arm_s']:.3f} s; costate agreement {ag}")
    return "\n".join(L)


def certification_report(r) -> str:
    doc = r["doc"]
    c, p = doc["certification"], doc["predicted"]
    d = c["design"]
    L = [f"== Worst case of the chosen design (gamma0 {d['gamma0_deg']:.3f} deg, t_sep {d['t_sep_s']:.3f} s, "
         f"t_cd {d['t_cd_s']:.3f} s): every method's histories re-flown =="]
    L.append(f"  {'method':12s} {'q_max [psf]':>12s} {'h [ft]':>8s} {'q_min [psf]':>12s} {'h [ft]':>8s} {'h_min [ft]':>11s}")
    for meth, per in c["by_method"].items():
        mx, mn, hm = per.get("max"), per.get("min"), per.get("hmin")
        L.append(f"  {meth:12s} " + (f"{mx['q_psf']:12.1f} {mx['altitude_ft']:8.0f} " if mx else f"{'-':>12s} {'-':>8s} ")
                 + (f"{mn['q_psf']:12.1f} {mn['altitude_ft']:8.0f}" if mn else f"{'-':>12s} {'-':>8s}")
                 + (f" {hm['altitude_ft']:11.1f}" if hm else f" {'-':>11s}"))
    cc = c["certified"]
    hm = cc.get("hmin")
    L.append(f"  {'CERTIFIED' if p['certified'] else 'worst found':12s} {cc['max']['q_psf']:12.1f} {cc['max']['altitude_ft']:8.0f} "
             f"{cc['min']['q_psf']:12.1f} {cc['min']['altitude_ft']:8.0f}" + (f" {hm['altitude_ft']:11.1f}" if hm else "")
             + f"   (from: max {cc['max']['source']}, min {cc['min']['source']}"
             + (f", h_min {hm['source']})" if hm else ")"))
    for s_ in ("max", "min"):
        if s_ in c["margin_pct"]:
            L.append(f"  search vs optimiser, q_{s_}: {c['margin_pct'][s_]:+.3f} % in the adverse sense"
                     + ("  ** OPTIMISER BEATEN (> 0.1 %) **" if c["optimiser_beaten"][s_] else " (optimiser holds)"))
    if "hmin_ft" in c["margin_pct"]:
        L.append(f"  search vs optimiser, h_min: {c['margin_pct']['hmin_ft']:+.2f} ft lower"
                 + (f"  ** OPTIMISER BEATEN (> {c.get('fail_hmin_ft', 5):g} ft) **" if c["optimiser_beaten"]["hmin"]
                    else " (optimiser holds)"))
    if p.get("h_deploy_min_ft") is not None:
        L.append(f"  lowest deployment altitude over the admissible histories: {p['h_deploy_min_ft']:.1f} ft "
                 f"({p['h_deploy_min_source']}; the floor: 1500 ft above ground)")
    lo, hi = p["q_window_psf"]
    L.append(f"  criteria (q in {lo:g}-{hi:g} psf, deployment >= 1500 ft above ground) for the worst case: "
             f"{'PASS' if p['all_pass'] else 'FAIL'}")
    if not p["certified"]:
        L.append("  NOT certified (--no-certify): only the method's own histories were flown")
    return "\n".join(L)


def _paper_report(r) -> str:
    doc, o = r["doc"], r["outer"]
    L = []
    if r["inner0"] is not None:
        L.append("== Inner problems at the starting design ==")
        L.append(_t2(r["inner0"]))
    L.append("")
    L.append(f"== Table 3: results of the optimisation (objective {doc['objective']}) ==")
    P = PAPER_TABLE3
    rows = [("gamma0 [deg]", P["gamma0_deg"], o.design.gamma0_deg),
            (f"t_sep after A_x = {o.design.threshold_g:g} g [s]", P["t_sep_s"], o.design.t_sep_s),
            ("t_cd after separation [s]", P["t_cd_s"], o.design.t_cd_s),
            ("q_max [psf]", P["q_max_psf"], o.q_max_psf), ("q_min [psf]", P["q_min_psf"], o.q_min_psf),
            ("h deploy, q_max case [ft]", P["h_deploy_ft"], o.h_max_ft), ("h deploy, q_min case [ft]", P["h_deploy_ft"], o.h_min_ft),
            ("G [psf^2]", (2460 - 2000) ** 2 + (730 - 2000) ** 2, o.G)]
    L.append(f"  {'':32s} {'paper':>10s} {'ours':>10s}")
    for name, p, v in rows:
        L.append(f"  {name:32s} {p:10.2f} {v:10.2f}")
    L.append(f"  arming-to-peak-q delay (bound on t_sep): {o.peak_delay_s:.3f} s")
    L.append("  active constraints: " + (", ".join(o.active) if o.active else "none (all interior)")
             + "   (paper: t_sep on its bound, gamma0 interior)")
    L.append(f"  SLSQP: {o.message} ({o.iterations} iterations, {o.evaluations} batches)")
    L.append("")
    L.append("== Inner problems re-solved at the optimum (decomposition check) ==")
    L.append(_t2(r["inner1"]))
    L.append(f"  structure unchanged (max: max/min, min: min/max): {'yes' if r['same'] else 'NO'}")
    if r["cs"]:
        L.append("")
        L.append("== Pontryagin check (fraction of flight time where C_A is on the bound sign(sigma) prescribes) ==")
        for k, c in r["cs"].items():
            L.append(f"  {k:13s}: {100 * c.agreement:6.2f} % (before sep {100 * c.agreement_before:6.2f} %, after "
                     f"{100 * c.agreement_after:6.2f} %); sigma zeros at t = {', '.join(f'{s:.2f}' for s in c.switches_s) or '-'} s "
                     f"(arming {c.t_arm_s:.2f}, separation {c.t_sep_s:.2f}, chute {c.t_f_s:.2f})")
    if r.get("bb"):
        L.append("")
        L.append("== Bang-bang switch-time extremals at the optimum (arming instant as a control) ==")
        bd = r["doc"]["extremals"]["bang_bang"]
        qb = {"max": o.q_max_psf, "min": o.q_min_psf}
        for s_ in ("max", "min"):
            e = bd[s_]
            L.append(f"  q_{s_}: {e['q_psf']:.1f} psf ({100 * (e['q_psf'] - qb[s_]) / qb[s_]:+.1f} % vs boundary "
                     f"{qb[s_]:.1f}); before sep {'/'.join(e['codes_before'])} switches "
                     f"{', '.join(f'{x:.4f}' for x in e['switch_before_s'])} s; arming {e['t_arm_s']:.4f} s; "
                     f"Pontryagin {100 * e['pontryagin']['agreement']:.2f} %")
    if o.extra.get("basins"):
        L.append("")
        L.append(basin_report(o.extra["basins"], o.extra.get("search")))
    elif len(o.starts) > 1:
        L.append("")
        L.append("== Outer multi-start (lockstep) ==")
        for st in o.starts:
            L.append(f"  start {st['start']} -> gamma0 {st['end'][0]:.3f}, t_sep {st['end'][1]:.3f}, t_cd {st['end'][2]:.3f}: "
                     f"q {st['q_min_psf']:.1f}..{st['q_max_psf']:.1f} psf, G {st['G']:.4g}, objective {st['value']:.4g}"
                     f"{'' if st['feasible'] else ' (INFEASIBLE)'}")
    if r.get("nested"):
        n_ = r["nested"]
        tw = n_["true_worst_case"]
        L.append("")
        L.append(f"== Nested min-max (inner {n_['inner']} re-solved at every evaluation) vs decomposition ==")
        L.append(f"  {'':22s} {'gamma0':>8s} {'t_sep':>7s} {'t_cd':>7s} {'q_min':>7s} {'q_max':>7s} {'G':>10s} "
                 f"{'true q_min':>10s} {'true q_max':>10s} {'true G':>10s} {'peak delay':>10s}")
        for name, dd, q1, q2, G, t in (("decomposition", o.design.as_dict(), o.q_min_psf, o.q_max_psf, o.G, tw["decomposition_design"]),
                                       ("nested", n_["design"], n_["q_min_psf"], n_["q_max_psf"], n_["G"], tw["nested_design"])):
            L.append(f"  {name:22s} {dd['gamma0_deg']:8.3f} {dd['t_sep_s']:7.3f} {dd['t_cd_s']:7.3f} {q1:7.1f} {q2:7.1f} "
                     f"{G:10.4g} {t['q_min_psf']:10.1f} {t['q_max_psf']:10.1f} {t['G']:10.4g} {t['peak_q_delay_s']:10.3f}"
                     f"{'' if t['t_sep_after_peak_q'] else '  (t_sep < delay!)'}")
        L.append(f"  nested active constraints: {', '.join(n_['active_constraints']) or 'none'}; SLSQP {n_['slsqp']['message']} "
                 f"({n_['slsqp']['iterations']} iterations, {n_['slsqp']['evaluations']} batched evaluations)")
    if r.get("maps"):
        from .tools.maps import structure_table
        L.append("")
        L.append("== Extremal structure over t_cd ==")
        L.append(structure_table(r["maps"]["structure"]))
    return "\n".join(L)


def basin_report(basins, search=None, title="outer problem on the boundary structure") -> str:
    """The basin table: every local optimum the search found, best first."""
    L = [f"== Basins of the {title} (every local optimum found, best first) =="]
    if search is not None:
        gr = search.get("grid")
        L.append("  " + (f"grid {gr['n_gamma0']} gamma0 x {gr['n_t_sep']} t_sep x {gr['n_t_cd']} t_cd (+{gr['zoom_rounds']} "
                         f"t_cd zooms): {gr['designs']} designs, {gr['feasible_columns']} of {gr['columns']} (gamma0, t_sep) "
                         f"columns feasible, {gr['grid_minima']} grid minima; " if gr else
                         "no grid (off with uncertainty corners unless --outer-grid is given, or --outer-grid 0 0 0); ")
                 + f"polished {len({tuple(x['start']) for x in search['starts']})} starts; merged within "
                   f"{search['merge_tol'][0]:g} deg / {search['merge_tol'][1]:g} s"
                 + (f"; grid {search['grid_s']:.2f} s, polish {search['polish_s']:.2f} s" if "grid_s" in search else ""))
    L.append(f"  {'#':>2s} {'gamma0':>8s} {'t_sep':>7s} {'t_cd':>7s} {'q_min':>7s} {'q_max':>7s} {'G [psf^2]':>11s} "
             f"{'grid pts':>8s}  starts / active constraints")
    for k, b in enumerate(basins, 1):
        d = b["design"]
        tags = ", ".join(b["starts"]) or "-"
        gp = f"{b['grid_points']:8d}" if "grid_points" in b else f"{'-':>8s}"
        L.append(f"  {k:2d} {d['gamma0_deg']:8.3f} {d['t_sep_s']:7.3f} {d['t_cd_s']:7.3f} {b['q_min_psf']:7.1f} "
                 f"{b['q_max_psf']:7.1f} {b['G']:11.5g} {gp}  {tags}"
                 + ("  <- CHOSEN" if b["chosen"] else "") + ("" if b["feasible"] else "  (INFEASIBLE)"))
        L.append(f"  {'':2s} active: " + (", ".join(b["active_constraints"]) or "none (interior)"))
        if b.get("polishes", 1) > 1:
            sp = b["polished_spread"]
            L.append(f"  {'':2s} {b['polishes']} polished ends merged, spread {sp[0]:.4f} deg / {sp[1]:.4f} s / {sp[2]:.4f} s"
                     + (f" (merge tolerance {b['merge_tol'][0]:g})" if "merge_tol" in b else ""))
    return "\n".join(L)


def _t2(inner):
    from .inner import table2
    return table2(inner)


def design_file_for(mission_path=None, out="out/design.json", method="certified") -> str:
    """Run the optimisation (exactly ``python -m nrv_design.optimize --quiet --method METHOD``) and
    return the path of the design file it wrote (what ``nrv fly --optimize`` flies)."""
    argv = ["--quiet", "--method", method, "--out", str(out)] + (["--mission", str(mission_path)] if mission_path else [])
    args = build_parser().parse_args(argv)
    _check(args)
    return str(run(args, Progress(enabled=False))["path"])


def _optimize(args) -> int:
    if args.figures or args.maps:
        from nrv_sim.tools.plots import use_file_backend   # the command chooses the backend
        use_file_backend()
    _check(args)
    progress = Progress(enabled=not args.quiet)
    r = run(args, progress)
    progress.done()
    if args.json:
        print(json.dumps(json_summary(r), indent=2, default=float))
    else:
        print(report(r))
    return 0


def main(argv=None):
    return run_cli(_optimize, build_parser().parse_args(argv), prog="nrv_design.optimize")


if __name__ == "__main__":
    sys.exit(main())
