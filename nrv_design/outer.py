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

``search_outer`` is the global search of ``--method paper`` (issue 32): a batched grid, descent
to the grid's minima, an SLSQP polish of each and of every start, the polished optima merged into
basins, the best basin the answer (docs/design.md, "Basins of the outer problem").
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from nrv_sim import units as u
from nrv_sim.history import BoundSelect

from .core import Q_D_PSF, Design, fly
from nrv_sim.hardware import HardwareModel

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
    #: certified design: the optimal-control lowest deployment must clear h_min_ft by this much,
    #: so that the certified value (the search may find a few ft lower than the OCP: 4.5 ft
    #: seen, cause not established) stays above the floor
    hmin_margin_ft: float = 0.0
    threshold_g: float = 35.0
    rtol: float = 1e-7
    maxiter: int = 40
    structure: tuple = (("max", "min"), ("min", "max"))   # (before, after) for q_max, q_min
    starts: tuple = ()                    # extra starting designs (gamma0, t_sep, t_cd), run in lockstep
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
    starts: list = field(default_factory=list)     # per start: (start z, final z, objective, feasible)
    extra: dict = field(default_factory=dict)


#: (option, help) of the uncertainty corners every design command takes
UNCERTAINTY_OPTIONS = (("--density-unc", "density scale +/- fraction (e.g. 0.1)"),
                       ("--mass-unc", "mass scale +/- fraction"),
                       ("--v0-unc-fps", "entry speed +/- [ft/s]"),
                       ("--gamma0-unc-deg", "entry angle dispersion +/- [deg]"),
                       ("--clock-ppm", "timer clock tolerance +/- [ppm]"),
                       ("--threshold-unc-g", "g-switch threshold tolerance +/- [g]"))


def add_uncertainty_options(ap) -> None:
    """Declare the six uncertainty options (floats, default 0 = off) on ``ap``, an argparse parser
    or argument group (no argparse import here: the commands own their parsers);
    :func:`uncertainty_from_options` reads them back."""
    for name, text in UNCERTAINTY_OPTIONS:
        ap.add_argument(name, type=float, default=0.0, help=text)


def uncertainty_from_options(args) -> dict:
    """The uncertainty dict (see :func:`corners`) from the options every design command shares
    (``--density-unc``, ``--mass-unc``, ``--v0-unc-fps``, ``--gamma0-unc-deg``, ``--clock-ppm``,
    ``--threshold-unc-g``); zero entries included."""
    return {"density": args.density_unc, "mass": args.mass_unc, "v0": u.fps_to_mps(args.v0_unc_fps),
            "gamma0": args.gamma0_unc_deg, "clock_ppm": args.clock_ppm, "threshold_g": args.threshold_unc_g}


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
        self.step = STEP

    def batch(self, Z, peak_lanes=True):
        """q_max, q_min (psf), h (ft) of each extremal, peak delay (s) for rows of Z, one batch.

        With uncertainty corners, q_max is the max over corners of the max-structure lanes,
        q_min the min over corners of the min-structure lanes (worst case combined).
        ``peak_lanes=False`` leaves out the two peak-q lanes per row (delay NaN): the delay
        depends on gamma0 alone, so a grid over the timers needs it once per gamma0."""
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
            for b in (("max", "min") if peak_lanes else ()):   # peak-q lanes: separation long after peak q
                before.append(b), after.append("nominal")
                g0.append(z[0]), ts.append(6.0), tc.append(0.01), ds.append(1.0), ms.append(1.0)
                v0.append(V0), hw.append(HardwareModel())
        n = len(before)
        fl = fly(self.m, BoundSelect(before, after), gamma0_deg=np.array(g0), t_sep_s=np.array(ts),
                 t_cd_s=np.array(tc), threshold_g=self.opt.threshold_g, rtol=self.opt.rtol, n=n,
                 density_scale=np.array(ds), mass_scale=np.array(ms), velocity0_mps=np.array(v0), hardware=hw)
        self.n_eval += 1
        per = 2 * C + (2 if peak_lanes else 0)
        q = u.pa_to_psf(fl.state("chute_deploy")["q_pa"]).reshape(k, per)
        h = u.m_to_ft(fl.state("chute_deploy")["altitude_m"] - self.m.criteria.ground_altitude_m).reshape(k, per)
        delay = (fl.t_s("peak_q") - fl.t_s("armed")).reshape(k, per)
        qx, qn = q[:, 0:2 * C:2], q[:, 1:2 * C:2]
        hx, hn = h[:, 0:2 * C:2], h[:, 1:2 * C:2]
        dl = np.nanmax(delay[:, 2 * C:], axis=1) if peak_lanes else np.full(k, np.nan)
        return {"q_max": qx.max(axis=1), "q_min": qn.min(axis=1), "h_max": hx.min(axis=1),
                "h_min": hn.min(axis=1), "delay": dl, "fl": fl}

    def points(self, z):
        S = self.step
        return [z] + [z + s * e for s, e in zip(S, np.eye(3))] + [z - s * e for s, e in zip(S, np.eye(3))]

    def from_batch(self, r, k0):
        """The stencil dict of the 7 rows k0..k0+6 of a batch result."""
        S = self.step
        out = {}
        for name in ("q_max", "q_min", "h_max", "h_min", "delay"):
            v = r[name][k0:k0 + 7]
            out[name] = float(v[0])
            out["d" + name] = (v[1:4] - v[4:7]) / (2 * S)
        return out

    @staticmethod
    def key(z):
        return tuple(np.round(np.asarray(z, float), 12))

    def stencil(self, z):
        key = self.key(z)
        if key not in self.cache:
            self.cache[key] = self.from_batch(self.batch(np.array(self.points(z))), 0)
        return self.cache[key]

    def stencils(self, zs):
        """Several stencils as ONE batch (the lockstep multi-start)."""
        todo = [z for z in zs if self.key(z) not in self.cache]
        uniq = {self.key(z): z for z in todo}
        if uniq:
            pts = np.array([p for z in uniq.values() for p in self.points(z)])
            r = self.batch(pts)
            for j, k in enumerate(uniq):
                self.cache[k] = self.from_batch(r, 7 * j)
        return [self.cache[self.key(z)] for z in zs]


class _Lockstep:
    """Stencil requests of several SLSQP threads answered together (one batch per round)."""

    def __init__(self, ev, n):
        import threading
        self.ev, self.n = ev, n
        self.req, self.ans, self.done = [None] * n, [None] * n, [False] * n
        self.cv = threading.Condition()

    def stencil(self, i, z):
        k = self.ev.key(z)
        if k in self.ev.cache:
            return self.ev.cache[k]
        with self.cv:
            self.req[i] = np.array(z, float)
            self.cv.notify_all()
            while self.ans[i] is None:
                self.cv.wait()
            a, self.ans[i] = self.ans[i], None
        return a

    def finish(self, i):
        with self.cv:
            self.done[i] = True
            self.cv.notify_all()

    def serve(self):
        while True:
            with self.cv:
                while not all(self.done[i] or self.req[i] is not None for i in range(self.n)):
                    self.cv.wait()
                pend = [i for i in range(self.n) if self.req[i] is not None]
                if not pend:
                    return
                zs = [self.req[i] for i in pend]
            try:
                res = self.ev.stencils(zs)
            except BaseException as e:          # hand the error to every waiting thread
                res = [e] * len(pend)
            with self.cv:
                for i, r in zip(pend, res):
                    self.ans[i], self.req[i] = r, None
                self.cv.notify_all()


def objective_value(opt: OuterOptions, q_max, q_min):
    """The outer objective on its own scale: G [psf^2]; minimax: max |q - q_d| [psf] (smaller is
    better); margin: min distance of [q_min, q_max] inside the window [psf] (larger is better)."""
    qd = opt.q_d_psf
    lo_w, hi_w = opt.window_psf
    if opt.objective == "minimax":
        return max(q_max - qd, qd - q_min)
    if opt.objective == "margin":
        return min(q_min - lo_w, hi_w - q_max)
    return (q_max - qd) ** 2 + (q_min - qd) ** 2


def _better(opt, a, b):
    return a > b if opt.objective == "margin" else a < b


def solve_outer(m, start: Design, opt: OuterOptions | None = None, progress=None, evaluator=None) -> OuterResult:
    """SLSQP from ``start`` and from every ``opt.starts`` design, in lockstep (the pending stencils
    of all starts are ONE batch); the best feasible answer on the objective's own scale wins."""
    opt = opt or OuterOptions()
    ev = evaluator or Evaluator(m, opt)
    z0s = [np.array([start.gamma0_deg, start.t_sep_s, start.t_cd_s], float)] + [np.array(z, float) for z in opt.starts]
    results = polish_many(ev, z0s, opt, progress)
    feas = [r for r in results if r.extra["feasible"]] or results
    best = feas[0]
    for r in feas[1:]:
        if _better(opt, r.extra["value"], best.extra["value"]):
            best = r
    best.starts = [_start_summary(z, r) for z, r in zip(z0s, results)]
    best.evaluations = ev.n_eval
    return best


def _start_summary(z, r) -> dict:
    return {"start": [float(x) for x in z], "end": [r.design.gamma0_deg, r.design.t_sep_s, r.design.t_cd_s],
            "value": r.extra["value"], "G": r.G, "q_max_psf": r.q_max_psf, "q_min_psf": r.q_min_psf,
            "feasible": r.extra["feasible"], "iterations": r.iterations, "success": r.success}


def polish_many(ev, z0s, opt: OuterOptions, progress=None) -> list:
    """SLSQP from every start of ``z0s``, in lockstep threads (every round's pending stencils of all
    starts are ONE batch); one :class:`OuterResult` per start, in order. Each start's path is
    that of a lone SLSQP run from it (a lane's flight does not depend on the other lanes)."""
    if len(z0s) == 1:
        return [_slsqp(ev, ev.stencil, np.asarray(z0s[0], float), opt, progress, 0)]
    import threading
    ls = _Lockstep(ev, len(z0s))
    results = [None] * len(z0s)

    def worker(i):
        def get(z):
            a = ls.stencil(i, z)
            if isinstance(a, BaseException):
                raise a
            return a
        try:
            results[i] = _slsqp(ev, get, np.asarray(z0s[i], float), opt, progress, i)
        except BaseException as e:     # noqa: BLE001
            results[i] = e
        finally:
            ls.finish(i)
    th = [threading.Thread(target=worker, args=(i,), daemon=True) for i in range(len(z0s))]
    for t in th:
        t.start()
    ls.serve()
    for t in th:
        t.join()
    for r in results:
        if isinstance(r, BaseException):
            raise r
    return results


def _slsqp(ev, stencil, z0, opt: OuterOptions, progress, tag) -> OuterResult:
    qd = opt.q_d_psf
    lo_w, hi_w = opt.window_psf
    epi = opt.objective in ("minimax", "margin")
    hist = []

    def split(x):
        return (x[:3], x[3]) if epi else (x, None)

    def fun(x):
        z, s = split(x)
        r = stencil(z)
        if epi:
            return s if opt.objective == "minimax" else -s
        return ((r["q_max"] - qd) ** 2 + (r["q_min"] - qd) ** 2) / SCALE ** 2

    def jac(x):
        z, s = split(x)
        r = stencil(z)
        if epi:
            return np.array([0, 0, 0, 1.0 if opt.objective == "minimax" else -1.0])
        return (2 * (r["q_max"] - qd) * r["dq_max"] + 2 * (r["q_min"] - qd) * r["dq_min"]) / SCALE ** 2

    def cons(x):
        z, s = split(x)
        r = stencil(z)
        c = [z[1] - r["delay"], (r["h_max"] - opt.h_min_ft) / SCALE, (r["h_min"] - opt.h_min_ft) / SCALE]
        if opt.objective == "minimax":
            c += [s - (r["q_max"] - qd) / SCALE, s - (qd - r["q_min"]) / SCALE]
        elif opt.objective == "margin":
            c += [(r["q_min"] - lo_w) / SCALE - s, (hi_w - r["q_max"]) / SCALE - s]
        return np.array(c)

    def cjac(x):
        z, s = split(x)
        r = stencil(z)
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
        r = stencil(z)
        hist.append((z.tolist(), r["q_max"], r["q_min"]))
        if progress:
            progress(f"outer iteration {len(hist)} (start {tag}): gamma0 {z[0]:.3f} deg, t_sep {z[1]:.3f} s, "
                     f"t_cd {z[2]:.3f} s, q_max {r['q_max']:.0f}, q_min {r['q_min']:.0f} psf")

    z0 = np.array(z0, float)
    bounds = [opt.gamma0_bounds_deg, opt.t_sep_bounds_s, opt.t_cd_bounds_s]
    z0 = np.clip(z0, [b[0] for b in bounds], [b[1] for b in bounds])
    # start feasible in t_sep (separation after peak q)
    r0 = stencil(z0)
    if z0[1] < r0["delay"] + 0.01:
        z0[1] = r0["delay"] + 0.01
        r0 = stencil(z0)
    x0 = z0
    if epi:
        # the epigraph variable starts ON its constraint (feasible start)
        s0 = (max(r0["q_max"] - qd, qd - r0["q_min"]) if opt.objective == "minimax"
              else min(r0["q_min"] - lo_w, hi_w - r0["q_max"])) / SCALE
        x0 = np.append(z0, s0)
        bounds.append((-10.0, 10.0))
    sol = minimize(fun, x0, jac=jac, method="SLSQP", bounds=bounds, callback=cb,
                   constraints=[{"type": "ineq", "fun": cons, "jac": cjac}],
                   options={"maxiter": opt.maxiter, "ftol": 1e-10})
    z, _ = split(sol.x)
    # the answer is the best FEASIBLE point seen (SLSQP's last iterate, or an earlier one when the
    # iteration limit stopped it on an infeasible or worse point)
    cand = [z] + [np.array(h[0]) for h in hist] + [z0]
    best, bv, bf = None, None, None
    for zc in cand:
        r = stencil(zc)
        c = np.array([zc[1] - r["delay"], r["h_max"] - opt.h_min_ft, r["h_min"] - opt.h_min_ft])
        f = bool(np.all(c >= -1e-3))
        v = objective_value(opt, r["q_max"], r["q_min"])
        if best is None or (f and not bf) or (f == bf and _better(opt, v, bv)):
            best, bv, bf = zc, v, f
    z = best
    r = stencil(z)
    G = (r["q_max"] - qd) ** 2 + (r["q_min"] - qd) ** 2
    c = np.array([z[1] - r["delay"], (r["h_max"] - opt.h_min_ft) / SCALE, (r["h_min"] - opt.h_min_ft) / SCALE])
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
                       bool(sol.success), str(sol.message), int(sol.nit), ev.n_eval, hist,
                       extra={"feasible": bf, "value": float(bv)})


# --------------------------------------------------------------------------------------------
# Global outer search (issue 32): a batched grid, every basin polished, the basins reported
# --------------------------------------------------------------------------------------------

#: two polished optima closer than this in every coordinate (deg, s, s) are one basin
MERGE_TOL = (0.01, 0.01, 0.01)
#: objectives closer than this (relative) are a tie, broken by the smaller (gamma0, t_sep, t_cd)
TIE_REL = 1e-6
#: a polish is restarted (fresh quasi-Newton Hessian) from its end while the end moves more than this
RESTART_MOVE = 1e-4
RESTART_ROUNDS = 3


@dataclass
class GridOptions:
    """The search grid. gamma0: ``n_gamma0`` points over its bounds; t_sep: ``n_t_sep`` offsets
    0 .. ``t_sep_span_s`` above the arming-to-peak-q delay of each gamma0 (spacing growing as
    k^1.5, so the first layer is ON the separation constraint and the next ones close to it);
    t_cd: ``n_t_cd`` points over [t_cd lower bound, min(upper bound, ``t_cd_max_s``)], then, per
    (gamma0, t_sep) column, ``zoom_rounds`` zooms of ``zoom_points`` points around the best
    feasible t_cd (the valley of G is narrow in t_cd: a coarse t_cd grid alone makes the grid's
    local minima an accident of where its points fall)."""
    n_gamma0: int = 11
    n_t_sep: int = 12
    n_t_cd: int = 24
    t_sep_span_s: float = 6.0
    t_cd_max_s: float = 14.0
    zoom_rounds: int = 3
    zoom_points: int = 7

    @property
    def size(self) -> int:
        return self.n_gamma0 * self.n_t_sep * (self.n_t_cd + self.zoom_rounds * self.zoom_points)


def grid_from_options(n=None, uncertainty=None):
    """The search grid of the ``--outer-grid N_GAMMA0 N_T_SEP N_T_CD`` option (None: not given):
    by default the default grid, and none with uncertainty corners (each design then costs 2 lanes
    per corner); ``0 0 0``: no grid (the starts alone)."""
    if n is None:
        return None if uncertainty else GridOptions()
    if all(k == 0 for k in n):
        return None
    return GridOptions(n_gamma0=int(n[0]), n_t_sep=int(n[1]), n_t_cd=int(n[2]))


def _grid_profile(ev, opt: OuterOptions, g: GridOptions, progress=None):
    """The grid: per (gamma0, t_sep) column the best feasible t_cd (coarse grid, then zooms), as
    one batch per stage. Returns the arrays of the profile (shape n_gamma0 x n_t_sep)."""
    lo_g, hi_g = opt.gamma0_bounds_deg
    G0 = np.linspace(lo_g, hi_g, g.n_gamma0)
    # the separation constraint's delay depends on gamma0 alone: once per gamma0
    delay = ev.batch(np.column_stack([G0, np.full_like(G0, 6.0), np.full_like(G0, 8.0)]))["delay"]
    off = g.t_sep_span_s * (np.arange(g.n_t_sep) / max(g.n_t_sep - 1, 1)) ** 1.5
    TS = np.clip(delay[:, None] + off[None, :], opt.t_sep_bounds_s[0], opt.t_sep_bounds_s[1])
    lo_c, hi_c = opt.t_cd_bounds_s
    TC = np.linspace(lo_c, min(hi_c, g.t_cd_max_s), g.n_t_cd)
    sign = -1.0 if opt.objective == "margin" else 1.0     # the profile is minimised
    ncol = g.n_gamma0 * g.n_t_sep
    gcol = np.repeat(G0, g.n_t_sep)
    scol = TS.reshape(-1)

    def evaluate(tcd):                 # tcd: (ncol, k) -> value (ncol, k) (+inf infeasible), parts
        k = tcd.shape[1]
        Z = np.column_stack([np.repeat(gcol, k), np.repeat(scol, k), tcd.reshape(-1)])
        r = ev.batch(Z, peak_lanes=False)
        v = np.array([objective_value(opt, a, b) for a, b in zip(r["q_max"], r["q_min"])]) * sign
        ok = (r["h_max"] >= opt.h_min_ft) & (r["h_min"] >= opt.h_min_ft) & np.isfinite(v)
        return np.where(ok, v, np.inf).reshape(ncol, k), {n: r[n].reshape(ncol, k) for n in ("q_max", "q_min", "h_max", "h_min")}

    tcd = np.tile(TC, (ncol, 1))
    val, parts = evaluate(tcd)
    step = TC[1] - TC[0] if TC.size > 1 else 0.5
    best_i = np.argmin(val, axis=1)
    bt, bv = tcd[np.arange(ncol), best_i], val[np.arange(ncol), best_i]
    bparts = {n: a[np.arange(ncol), best_i] for n, a in parts.items()}
    for _ in range(g.zoom_rounds):
        if progress:
            progress(f"outer grid: zoom in t_cd (step {2 * step / (g.zoom_points - 1):.4f} s)")
        tz = np.clip(bt[:, None] + np.linspace(-step, step, g.zoom_points)[None, :], lo_c, hi_c)
        vz, pz = evaluate(tz)
        j = np.argmin(vz, axis=1)
        better = vz[np.arange(ncol), j] < bv
        bt = np.where(better, tz[np.arange(ncol), j], bt)
        bv = np.where(better, vz[np.arange(ncol), j], bv)
        for n in bparts:
            bparts[n] = np.where(better, pz[n][np.arange(ncol), j], bparts[n])
        step = 2 * step / (g.zoom_points - 1)
    shape = (g.n_gamma0, g.n_t_sep)
    return {"gamma0_deg": G0, "delay_s": delay, "t_sep_s": TS, "t_cd_s": bt.reshape(shape),
            "value": bv.reshape(shape), **{n: a.reshape(shape) for n, a in bparts.items()}}


def _grid_descent(value):
    """Steepest descent on the grid (8-neighbourhood) from every finite point: the grid's local
    minima and, per minimum, how many grid points descend to it (ties: the first in C order)."""
    n0, n1 = value.shape
    nxt = {}
    for i in range(n0):
        for j in range(n1):
            if not np.isfinite(value[i, j]):
                continue
            b, bv = (i, j), value[i, j]
            for di in (-1, 0, 1):
                for dj in (-1, 0, 1):
                    a, c = i + di, j + dj
                    if 0 <= a < n0 and 0 <= c < n1 and value[a, c] < bv:
                        b, bv = (a, c), value[a, c]
            nxt[(i, j)] = b
    count = {}
    for p in nxt:
        q = p
        while nxt[q] != q:
            q = nxt[q]
        count[q] = count.get(q, 0) + 1
    return sorted(count, key=lambda p: (value[p], p)), count


def search_outer(m, start: Design, opt: OuterOptions | None = None, grid: GridOptions | None = None,
                 outer_starts=(), paper_point=None, progress=None, evaluator=None) -> OuterResult:
    """The global outer search of ``--method paper``: a batched grid over gamma0 x t_sep x t_cd
    (the profile over t_cd, see :class:`GridOptions`), steepest descent on it to the grid's local
    minima, SLSQP polish of every one of them and of the extra starts (``start``, the paper's
    Table 3 point ``paper_point``, ``opt.starts``, ``outer_starts``), all in lockstep, each
    polish restarted from its end until it stands still; polished optima within
    :data:`MERGE_TOL` are one basin. The answer is the best feasible basin (ties within
    :data:`TIE_REL` broken by the smaller design), so it does not depend on ``start``: the start
    only adds a start. ``grid=None`` skips the grid (the starts alone).

    The result is the best basin's :class:`OuterResult`; ``extra["basins"]`` lists every basin
    (best first) and ``extra["search"]`` the grid and its cost."""
    import time as _time
    opt = opt or OuterOptions()
    ev = evaluator or Evaluator(m, opt)
    t0 = _time.perf_counter()
    labelled = []                      # (label, z, grid points it stands for)
    prof = None
    if grid is not None:
        if progress:
            progress(f"outer grid: {grid.n_gamma0} gamma0 x {grid.n_t_sep} t_sep x {grid.n_t_cd} t_cd "
                     f"(+{grid.zoom_rounds} zooms), boundary structure")
        prof = _grid_profile(ev, opt, grid, progress)
        mins, count = _grid_descent(prof["value"])
        for p in mins:
            z = np.array([prof["gamma0_deg"][p[0]], prof["t_sep_s"][p], prof["t_cd_s"][p]])
            labelled.append(("grid", z, count[p]))
    t_grid = _time.perf_counter() - t0
    z_start = np.array([start.gamma0_deg, start.t_sep_s, start.t_cd_s], float)
    labelled.append(("start", z_start, 0))
    if paper_point is not None:
        labelled.append(("paper_table3", np.array([paper_point.gamma0_deg, paper_point.t_sep_s,
                                                   paper_point.t_cd_s], float), 0))
    labelled += [("multistart", np.array(z, float), 0) for z in opt.starts]
    labelled += [("outer_start", np.array(z, float), 0) for z in outer_starts]
    # one polish per distinct start
    uniq, owner = [], []
    for lab, z, n in labelled:
        for k, u_ in enumerate(uniq):
            if np.array_equal(u_, z):
                owner.append(k)
                break
        else:
            owner.append(len(uniq))
            uniq.append(z)
    if progress:
        progress(f"outer polish: SLSQP from {len(uniq)} starts in lockstep")
    res = polish_many(ev, uniq, opt, progress)
    rounds = [1] * len(uniq)
    iters = [r.iterations for r in res]
    moved = [True] * len(uniq)
    for _ in range(RESTART_ROUNDS - 1):          # restart from the ends until they stand still
        again = [k for k in range(len(uniq)) if moved[k]]
        if not again:
            break
        ends = {k: _zof(res[k]) for k in again}
        new = polish_many(ev, [ends[k] for k in again], opt, None)
        for k, r in zip(again, new):
            moved[k] = bool(np.max(np.abs(_zof(r) - ends[k])) > RESTART_MOVE)
            if r.extra["feasible"] >= res[k].extra["feasible"] and not _better(opt, res[k].extra["value"], r.extra["value"]):
                res[k] = r
            rounds[k] += 1
            iters[k] += r.iterations
    for k, r in enumerate(res):
        r.iterations = iters[k]            # over all its rounds
    t_polish = _time.perf_counter() - t0 - t_grid
    # basins: polished ends merged (best first, so a basin's representative is its best end)
    order = sorted(range(len(uniq)), key=lambda k: _rank_key(opt, res[k]))
    basins, of = [], [None] * len(uniq)
    for k in order:
        z = _zof(res[k])
        for b in basins:
            if np.all(np.abs(z - _zof(b["result"])) <= np.array(MERGE_TOL)) and b["result"].extra["feasible"] == res[k].extra["feasible"]:
                of[k] = b
                b["members"].append(k)
                break
        else:
            b = {"result": res[k], "members": [k]}
            basins.append(b)
            of[k] = b
    best = _choose(opt, [b["result"] for b in basins])
    out = []
    for b in sorted(basins, key=lambda b: _rank_key(opt, b["result"])):
        r = b["result"]
        labs = [(lab, n, k) for (lab, z, n), k in zip(labelled, owner) if k in b["members"]]
        ends = np.array([_zof(res[k]) for k in b["members"]])
        out.append({
            "design": r.design.as_dict(), "objective": opt.objective, "value": r.extra["value"], "G": r.G,
            "q_max_psf": r.q_max_psf, "q_min_psf": r.q_min_psf,
            "h_deploy_q_max_ft": r.h_max_ft, "h_deploy_q_min_ft": r.h_min_ft, "peak_q_delay_s": r.peak_delay_s,
            "active_constraints": list(r.active), "feasible": bool(r.extra["feasible"]),
            "grid_points": int(sum(n for lab, n, _ in labs if lab == "grid")),
            "grid_minima": int(sum(1 for lab, _, _ in labs if lab == "grid")),
            "starts": sorted({lab for lab, _, _ in labs if lab != "grid"}),
            "polishes": len(b["members"]), "polished_spread": (np.ptp(ends, axis=0).tolist() if len(ends) else [0, 0, 0]),
            "contains_start": any(lab == "start" for lab, _, _ in labs),
            "contains_paper_point": any(lab == "paper_table3" for lab, _, _ in labs),
            "chosen": r is best})
    best.extra["basins"] = out
    best.extra["search"] = {
        "grid": (None if grid is None else {**vars(grid), "designs": grid.size,
                                             "lanes": 2 * len(ev.corners) * grid.size + 4 * grid.n_gamma0,
                                             "feasible_columns": int(np.isfinite(prof["value"]).sum()),
                                             "columns": int(prof["value"].size),
                                             "grid_minima": sum(1 for lab, _, _ in labelled if lab == "grid")}),
        "profile": (None if prof is None else {k: np.asarray(v).tolist() for k, v in prof.items()}),
        "starts": [{"label": lab, "start": z.tolist(), "end": _zof(res[k]).tolist(), "value": res[k].extra["value"],
                    "feasible": bool(res[k].extra["feasible"]), "rounds": rounds[k], "iterations": iters[k],
                    "grid_points": n} for (lab, z, n), k in zip(labelled, owner)],
        "merge_tol": list(MERGE_TOL), "tie_rel": TIE_REL,
        "grid_s": t_grid, "polish_s": t_polish, "batches": ev.n_eval,
    }
    best.starts = [_start_summary(z, res[k]) for (lab, z, n), k in zip(labelled, owner) if lab != "grid"]
    best.evaluations = ev.n_eval
    return best


def _zof(r):
    return np.array([r.design.gamma0_deg, r.design.t_sep_s, r.design.t_cd_s])


def _rank_key(opt, r):
    v = r.extra["value"]
    return (not r.extra["feasible"], -v if opt.objective == "margin" else v, tuple(_zof(r)))


def _choose(opt, results):
    """The best feasible result; objectives within TIE_REL of the best are a tie, broken by the
    smaller (gamma0, t_sep, t_cd)."""
    feas = [r for r in results if r.extra["feasible"]] or list(results)
    s = -1.0 if opt.objective == "margin" else 1.0
    vb = min(s * r.extra["value"] for r in feas)
    tied = [r for r in feas if s * r.extra["value"] <= vb + TIE_REL * max(abs(vb), 1e-12)]
    return min(tied, key=lambda r: tuple(_zof(r)))
