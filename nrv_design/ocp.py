"""Inner problems as multi-phase optimal control problems (CasADi + IPOPT), issue 10 part A.

For a design (gamma0, t_sep, t_cd, threshold) the adversary chooses the band fraction f(t) in
[0, 1], C_A = C_A_min(s) + f (C_A_max(s) - C_A_min(s)), to maximise or minimise q at chute
deployment (senses "max", "min"), or to minimise the altitude at chute deployment (sense "hmin":
the worst case of the second recovery criterion, the chute opening above 1500 ft). Three phases, state continuity at their boundaries (x = h, V, gamma):

1. start (100 kft) -> arming, free duration, full vehicle: path constraint
   A_x <= threshold - margin_g at every node of the phase (with the control of the interval on
   either side of the node), and A_x = threshold at its end (the g-switch closes there);
2. arming -> separation, duration t_sep / (1 + drift) (full vehicle);
3. separation -> deployment, duration t_cd / (1 + drift) (nose section: the jettison at its start
   changes mass, area and the C_A table).

Discretisation: direct multiple shooting, f piecewise constant per interval, classical RK4 with a
few substeps inside each interval (model: :mod:`nrv_design.ocp_model`). Phase 1 is graded: a
coarse part, a fine part before arming (where the riding arc lives) and one last interval of free
length ``tau`` (so that a C_min -> C_max jump can arm the switch in the limit tau -> tau_min).
The control is then exactly a :class:`nrv_sim.history.PiecewiseFraction` in absolute time, which
the exact-event integrator (:func:`nrv_design.core.fly`) re-flies; the difference is reported
(``gap_psf``, the discretisation gap).

Solution strategy: multi-start (paper boundary structure, sin^2 (Eq. 2), bang-bang, the reviewer's
riding history, random) on the tabulated model (CasADi linear interpolants = ``nrv_sim.aero``'s
np.interp), the best kept; ``smooth_compare=True`` re-solves on smooth B-spline tables and re-flies
that control through the tabulated model to measure what the smoothing changes (on the riding
arc the smooth tables' A_x is not the tabulated one, so a control that rides the smooth model's
threshold can close the real switch early). A warm start (``warm=`` a previous result, at a
nearby design) is one IPOPT solve with primal and dual warm start (a few iterations). Adversary
parameters (``corners``, the meaning of ``nrv_design.optimize``'s ``--density-unc`` etc.) are
static decision variables in their boxes: density scale 1 +/- d, mass scale 1 +/- d,
V0 +/- dv [m/s], gamma0 +/- dg [deg], clock drift +/- ppm, threshold offset +/- dth [g].

Outputs (:class:`OcpResult`): q, the history table, event times, states at phase ends, the
constrained arc, multipliers, IPOPT's KKT residuals, per-phase Pontryagin agreement from the
OCP's own costates (the multipliers of the shooting constraints), the envelope-theorem
sensitivity dq*/d(gamma0, t_sep, t_cd, threshold) (IPOPT's parameter multipliers ``lam_p``), the
exact-event re-fly and the gap.

Step-table CSV (``write_step_csv`` / ``read_step_csv``), columns ``t_s,ca_fraction``, comment
header ``# nrv-ca-steps: 1`` and ``# interpolation: previous``: ca_fraction holds on
[t_s(i), t_s(i+1)), a jump at every row's t_s (strictly increasing t_s, no duplicated times); the
last row closes the table (its value repeats the previous one and holds on afterwards). Today's
``nrv_sim.history.load_tabulated`` interpolates linearly and does NOT read this convention.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from nrv_sim import units as u
from nrv_sim.designfile import jsonable
from nrv_sim.errors import InputError
from nrv_sim.outputs import write_text
from nrv_sim.history import BoundSelect, History, PhaseFraction, PiecewiseFraction, Sin2Poly

from . import ocp_library
from .core import SENSES, Design, Q_REF_PA, fly
from .ocp_model import Model
from .ocp_starts import fly_riding
from nrv_sim.hardware import HardwareModel
from .bangbang import BBProblem, solve_bangbang
from .inner import solve_inner

ADV_KEYS = ("density", "mass", "v0", "gamma0", "clock_ppm", "threshold_g")
H_REF_M = 1000.0                    # objective scale of the altitude sense
X_SCALE = np.array([1e4, 1e3, 1.0])
PHASE_NAMES = ("phase1_before_arming", "phase2_armed_to_separation", "phase3_separation_to_deployment")


@dataclass(frozen=True)
class OcpOptions:
    n1_coarse: int = 12          # phase-1 intervals over its free-duration first part
    n1_fine: int = 150           # intervals over the fixed-length part before arming (riding arc)
    fine1_s: float = 1.5         # its length (the riding arcs found are ~1.25 s long)
    n2: int = 24                 # arming -> separation
    n3: int = 24                 # separation -> deployment
    sub1_coarse: int = 4         # RK4 substeps per interval
    sub1_fine: int = 1
    sub2: int = 2
    sub3: int = 4
    margin_g: float = 1e-3       # path constraint A_x <= threshold - margin_g
    tau_min_s: float = 5e-4      # length bounds of the last phase-1 interval
    tau_max_s: float = 0.3
    tol: float = 1e-10
    max_iter: int = 500

    def key(self):
        return tuple(asdict(self).items())


@dataclass
class OcpResult:
    sense: str
    q_psf: float
    q_pa: float
    design: dict
    corners: dict
    adversary: dict                  # the adversary parameters at the optimum
    t_s: np.ndarray                  # history table: interval start times (+ final time)
    ca_fraction: np.ndarray          # value on [t_s[i], t_s[i+1]) (last repeats)
    t_arm_s: float
    t_sep_s: float                   # absolute event times (s since the start at 100 kft)
    t_deploy_s: float
    states: dict                     # per phase end: altitude_m, velocity_mps, flight_path_angle_rad, q_pa, ax_g
    constrained_arc_s: list          # [[t0, t1], ...] intervals where the path constraint is active
    path_multipliers: dict           # {"t_s": [...], "nu": [...]} per path row with nu > 0
    arming_multiplier: float
    kkt: dict                        # inf_pr, inf_du, iterations, return_status, success
    agreement: dict                  # agreement_phase1_before_arming, ...
    sensitivity: dict                # dq/dgamma0 [psf/deg], dq/dt_sep [psf/s], dq/dt_cd [psf/s], dq/dthreshold [psf/g]
    solve_s: dict                    # wall time per phase
    refly: dict                      # exact-event re-fly: q_psf, gap_psf, t_arm_s, dt_arm_s, ...
    smooth: dict = field(default_factory=dict)     # the B-spline (smooth-table) optimum and its re-fly
    starts: list = field(default_factory=list)     # per start: name, q_psf, status, iterations
    grid: dict = field(default_factory=dict)       # intervals per phase, last phase-1 interval tau_s, margin_g
    w: np.ndarray | None = None      # primal/dual solution (warm start)
    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None
    options: OcpOptions | None = None
    altitude_m: float = math.nan     # at chute deployment (the objective of sense "hmin")

    @property
    def h_ft(self) -> float:
        return u.m_to_ft(self.altitude_m)

    def history(self) -> PiecewiseFraction:
        return PiecewiseFraction(self.t_s, self.ca_fraction[:-1])

    def as_dict(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if k not in ("w", "lam_x", "lam_g", "options")}
        d["t_s"] = [float(x) for x in self.t_s]
        d["ca_fraction"] = [float(x) for x in self.ca_fraction]
        return jsonable(d)


# ----------------------------------------------------------------------------- the NLP
class OcpNlp:
    """The discretised OCP for one mission, table interpolation and grid (both senses: the sense
    is a parameter). Parameters p = (gamma0_rad, t_sep_s, t_cd_s, threshold_g, q weight, h weight):
    objective = q weight * q_deploy / Q_REF_PA + h weight * h_deploy / H_REF_M (:func:`_pvec`)."""

    def __init__(self, mission, opt: OcpOptions, interp: str, compiled: bool = True):
        t0 = time.perf_counter()
        self.mission, self.opt, self.interp = mission, opt, interp
        M = Model(mission, interp)
        self.model = M
        o = opt
        n1 = o.n1_coarse + o.n1_fine
        self.n1, self.N = n1, n1 + 1 + o.n2 + o.n3
        N = self.N
        Xs = ca.MX.sym("X", 3, N + 1)
        U = ca.MX.sym("U", 1, N)
        T1 = ca.MX.sym("T1")
        tau = ca.MX.sym("tau")
        adv = ca.MX.sym("adv", 6)
        p = ca.MX.sym("p", 6)
        ds, dv, dg, ppm, dth = adv[0], adv[2], adv[3], adv[4], adv[5]
        prm = adv[0:2]
        thr = p[3] + dth
        clock = 1.0 + ppm * 1e-6
        sc = ca.DM(X_SCALE)
        X = Xs * ca.repmat(sc, 1, N + 1)
        ini = mission.initial
        x0 = ca.vertcat(ini.altitude_m, ini.velocity_mps + dv, p[0] + dg)
        # interval groups: (k0, k1, configuration, substeps, interval length)
        i2, i3 = n1 + 1, n1 + 1 + o.n2
        self.groups = [(0, o.n1_coarse, "full", o.sub1_coarse, T1 / o.n1_coarse),
                       (o.n1_coarse, n1, "full", o.sub1_fine, o.fine1_s / o.n1_fine),
                       (n1, n1 + 1, "full", 2, tau),
                       (i2, i3, "full", o.sub2, p[1] / clock / o.n2),
                       (i3, N, "nose", o.sub3, p[2] / clock / o.n3)]
        self.cfgs = [None] * N
        self.subs = [None] * N
        F = {}
        g, lbg, ubg, kinds = [ca.vec(Xs[:, 0] - x0 / sc)], [0.0] * 3, [0.0] * 3, ["init"] * 3
        dts = []
        for k0, k1, cfg, sub, dt in self.groups:
            n = k1 - k0
            if (cfg, sub) not in F:
                F[(cfg, sub)] = M.rk4(cfg, sub)
            Fm = F[(cfg, sub)].map(n)
            xn = Fm(X[:, k0:k1], U[:, k0:k1], ca.repmat(dt, 1, n), ca.repmat(prm, 1, n))
            g.append(ca.vec(Xs[:, k0 + 1:k1 + 1] - xn / ca.repmat(sc, 1, n)))
            lbg += [0.0] * 3 * n
            ubg += [0.0] * 3 * n
            kinds += ["defect"] * 3 * n
            dts.append(ca.repmat(dt, n, 1))
            for k in range(k0, k1):
                self.cfgs[k], self.subs[k] = cfg, sub
        # phase-1 path constraint at both ends of every interval (end of the last: the arming equality)
        ax = M.f_aux["full"]
        axm = ax.map(n1 + 1)
        a_start = axm(X[:, 0:n1 + 1], U[:, 0:n1 + 1], ca.repmat(prm, 1, n1 + 1))[0]
        axe = ax.map(n1)
        a_end = axe(X[:, 1:n1 + 1], U[:, 0:n1], ca.repmat(prm, 1, n1))[0]
        self.path_rows = [(k, "start") for k in range(n1 + 1)] + [(k + 1, "end") for k in range(n1)]
        g.append(ca.vec(a_start) - thr)
        g.append(ca.vec(a_end) - thr)
        lbg += [-ca.inf] * (2 * n1 + 1)
        ubg += [-o.margin_g] * (2 * n1 + 1)
        kinds += ["path"] * (2 * n1 + 1)
        g.append(ax(X[:, n1 + 1], U[:, n1], prm)[0] - thr)
        lbg.append(0.0)
        ubg.append(0.0)
        kinds.append("arm")
        qN = M.f_q(X[0, N], X[1, N], ds)
        f = p[4] * qN / Q_REF_PA + p[5] * X[0, N] / H_REF_M
        w = ca.vertcat(ca.vec(Xs), ca.vec(U), T1, tau, adv)
        self.nx = 3 * (N + 1)
        self.iU = slice(self.nx, self.nx + N)
        self.iT1, self.itau = self.nx + N, self.nx + N + 1
        self.iadv = slice(self.nx + N + 2, self.nx + N + 8)
        self.nw = self.nx + N + 8
        G = ca.vertcat(*g)
        self.lbg, self.ubg = np.array(lbg, float), np.array(ubg, float)
        self.kinds = np.array(kinds)
        self.nlp = {"x": w, "p": p, "f": f, "g": G}
        self.base = {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": o.tol,
                     "ipopt.max_iter": o.max_iter, "ipopt.sb": "yes", "ipopt.acceptable_tol": 1e-7}
        #: the NLP functions as compiled machine code (nrv_design.ocp_library), when built
        self.library = None
        if compiled:
            if ocp_library.enabled():
                lib = ocp_library.library_path(ocp_library.nlp_key(mission, opt.key(), interp))
                if lib.is_file():
                    self.library = str(lib)
                elif interp == "linear":
                    ocp_library.note_once(f"the OCP NLP is not compiled ({lib.name} missing: `python -m nrv_design.ocp_build` "
                                          "or `make setup` builds it); solving on CasADi's virtual machine, 3-4x slower")
        self.solver = ca.nlpsol("ocp", "ipopt", self.library or self.nlp, self.base)
        self._warm = None
        self.f_dt = ca.Function("dts", [w, p], [ca.vertcat(*dts)])
        self.f_ax = {c: M.f_aux[c] for c in ("full", "nose")}
        self.F = F
        self.f_q = M.f_q
        self.build_s = time.perf_counter() - t0

    @property
    def solver_warm(self):
        if self._warm is None:
            self._warm = ca.nlpsol("ocp_w", "ipopt", self.library or self.nlp, {**self.base, "ipopt.warm_start_init_point": "yes",
                                                                "ipopt.warm_start_bound_push": 1e-9,
                                                                "ipopt.warm_start_bound_frac": 1e-9,
                                                                "ipopt.warm_start_slack_bound_push": 1e-9,
                                                                "ipopt.warm_start_slack_bound_frac": 1e-9,
                                                                "ipopt.warm_start_mult_bound_push": 1e-9,
                                                                "ipopt.mu_init": 1e-8})
        return self._warm

    def bounds(self, corners: dict):
        o, N = self.opt, self.N
        lbw = np.full(self.nw, -np.inf)
        ubw = np.full(self.nw, np.inf)
        lbx = np.tile(np.array([-4000.0, 1.0, -math.pi / 2]) / X_SCALE, N + 1)
        ubx = np.tile(np.array([60000.0, 9000.0, 0.2]) / X_SCALE, N + 1)
        lbw[:self.nx], ubw[:self.nx] = lbx, ubx
        lbw[self.iU], ubw[self.iU] = 0.0, 1.0
        lbw[self.iT1], ubw[self.iT1] = 0.5, 60.0
        lbw[self.itau], ubw[self.itau] = o.tau_min_s, o.tau_max_s
        lo, hi = adversary_box(corners)
        lbw[self.iadv], ubw[self.iadv] = lo, hi
        return lbw, ubw

    def simulate(self, Uv, T1, tau, adv, p):
        """States (scaled, flattened as w) of the discrete dynamics for the controls Uv."""
        o = self.opt
        w = np.zeros(self.nw)
        w[self.iU], w[self.iT1], w[self.itau], w[self.iadv] = Uv, T1, tau, adv
        dts = np.array(self.f_dt(w, p)).ravel()
        ini = self.mission.initial
        x = np.array([ini.altitude_m, ini.velocity_mps + adv[2], p[0] + adv[3]])
        xs = [x]
        for k in range(self.N):
            sub = self.subs[k]
            x = np.array(self.F[(self.cfgs[k], sub)](x, Uv[k], dts[k], adv[:2])).ravel()
            xs.append(x)
        X = np.array(xs)
        w[:self.nx] = (X / X_SCALE).ravel()
        return w


_CACHE: dict = {}


def _nlp(mission, opt: OcpOptions, interp: str) -> OcpNlp:
    key = (mission.data_hash(), mission.initial, opt.key(), interp)
    if key not in _CACHE:
        _CACHE[key] = OcpNlp(mission, opt, interp)
    return _CACHE[key]


def adversary_box(corners: dict | None):
    """(lo, hi) of (density scale, mass scale, dV0 [m/s], dgamma0 [rad], drift [ppm], dthreshold [g])
    from the uncertainty dict of nrv_design.outer (density, mass: fractions; v0: m/s; gamma0: deg;
    clock_ppm; threshold_g)."""
    c = dict(corners or {})
    bad = set(c) - set(ADV_KEYS)
    if bad:
        raise InputError(None, "corners", sorted(bad)[0], f"unknown uncertainty (expected {', '.join(ADV_KEYS)})")
    for k, v in c.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise InputError(None, f"corners.{k}", v, "must be a finite number >= 0")
    if c.get("density", 0) >= 0.5 or c.get("mass", 0) >= 0.5:
        raise InputError(None, "corners.density/mass", max(c.get("density", 0), c.get("mass", 0)), "must be < 0.5")
    d = [c.get(k, 0.0) for k in ADV_KEYS]
    nom = np.array([1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    half = np.array([d[0], d[1], d[2], math.radians(d[3]), d[4], d[5]])
    return nom - half, nom + half


# ----------------------------------------------------------------------------- starts
def _design(design) -> Design:
    if isinstance(design, Design):
        return design
    if isinstance(design, dict):
        return Design(**design)
    return Design(*design)


#: the riding start's band fractions (after arming, late, after separation) per sense; hmin:
#: ride the threshold, then the least drag to deployment
_RIDING_FRACTIONS = {"max": (1.0, 0.0, 0.0), "min": (0.0, 1.0, 1.0), "hmin": (0.0, 0.0, 0.0)}


def _riding(m, d: Design, sense):
    f_arm, f_late, f_sep = _RIDING_FRACTIONS[sense]
    return fly_riding(m, gamma0_deg=d.gamma0_deg, t_sep_s=d.t_sep_s, t_cd_s=d.t_cd_s, threshold_g=d.threshold_g,
                      hold_s=1.8, f_after_arm=f_arm, f_late=f_late, f_after_sep=f_sep, record=True, max_step_s=0.05,
                      rtol=1e-8)


def _start_histories(m, d: Design, sense, names, seed=0):
    """[(name, History or flight)] for the requested start families."""
    out = []
    rng = np.random.default_rng(seed)
    hsense = sense
    sense = _qsense(sense)
    for nm in names:
        if nm == "paper" and hsense == "hmin":
            out.append((nm, BoundSelect("min", "min")))     # the least drag throughout
        elif nm == "paper":
            out.append((nm, BoundSelect(*(("max", "min") if sense == "max" else ("min", "max")))))
        elif nm == "sin2":
            # a mixed sin^2 history (Eq. 2), the paper's shape family: p = a0 + a1 t (+ after)
            out.append((nm, Sin2Poly([[1.0 if sense == "max" else 0.6, 0.05, 0.0]],
                                     [[0.3 if sense == "max" else 1.3, 0.0, 0.0]])))
        elif nm == "bangbang":
            out.append((nm, "bangbang"))
        elif nm == "bangbang_solved":        # nrv_design.bangbang's optimised switch times (~2-5 s)
            out.append((nm, solve_bangbang(m, [BBProblem(d, sense)])[0].history()))
        elif nm == "sin2_solved":            # nrv_design.inner's sin^2 optimum (Eq. 2-5, ~3 s)
            a = np.asarray(solve_inner(m, d).best[sense].a, float).ravel()
            out.append((nm, Sin2Poly([a[:a.size // 2]], [a[a.size // 2:]])))
        elif nm == "riding":
            out.append((nm, "riding"))
        elif nm.startswith("random"):
            k = int(nm.split(":")[1]) if ":" in nm else 1
            for i in range(k):
                out.append((f"random{i}", ("random", rng.uniform(0, 1, 8))))
        else:
            raise InputError(None, "starts", nm, "unknown start (paper, sin2, sin2_solved, bangbang, bangbang_solved, "
                                                 "riding, random[:k])")
    return out


def _arming_time_cmax(m, d: Design):
    fl = fly(m, BoundSelect(["max", "min"], "nominal"), gamma0_deg=d.gamma0_deg, t_sep_s=d.t_sep_s,
             t_cd_s=d.t_cd_s, threshold_g=d.threshold_g, rtol=1e-8, n=2)
    return float(fl.t_s("armed")[0]), float(fl.t_s("armed")[1])


def _guess(nlp: OcpNlp, m, d: Design, sense, start, adv0, p, t_arms):
    """Initial guess w0 from a start: controls sampled on the OCP grid, states simulated."""
    name, h = start
    n1, N, o = nlp.n1, nlp.N, nlp.opt
    t_arm_max, t_arm_min = t_arms
    if isinstance(h, tuple) and h[0] == "random":
        levels = h[1]
        t_arm = 0.5 * (t_arm_max + t_arm_min)
        tau = 0.05
        T1 = t_arm - tau - nlp.opt.fine1_s
        w = np.zeros(nlp.nw)
        w[nlp.iT1], w[nlp.itau] = T1, tau
        dts = np.array(nlp.f_dt(w, p)).ravel()
        tk = np.r_[0.0, np.cumsum(dts)][:-1]
        idx = np.minimum((tk / tk[-1] * len(levels)).astype(int), len(levels) - 1) if tk[-1] > 0 else 0
        return nlp.simulate(levels[idx], T1, tau, adv0, p)
    if h == "bangbang":
        # the bang-bang structures of nrv_design.bangbang with rough switch times
        if _qsense(sense) == "max":
            t1, t2 = t_arm_max - 0.3, t_arm_max + 1.8
            hist = _Steps([t1, t2], [0.0, 1.0, 0.0], after=0.0)
        else:
            t1, t2 = t_arm_max - 0.02, t_arm_min + 1.8
            hist = _Steps([t1, t2], [1.0, 0.0, 1.0], after=1.0)
    elif h == "riding":
        hist = None
        fl = _riding(m, d, sense)
    else:
        hist = h
    if hist is not None:
        fl = fly(m, hist, gamma0_deg=d.gamma0_deg, t_sep_s=d.t_sep_s, t_cd_s=d.t_cd_s, threshold_g=d.threshold_g,
                 rtol=1e-8, record=True, max_step_s=0.05)
    tr = fl.trajectory(0)
    t_arm = float(fl.t_s("armed")[0])
    if not math.isfinite(t_arm):
        t_arm = t_arm_max
    span = np.maximum(tr["ca_max"] - tr["ca_min"], 1e-12)
    fr = np.clip((tr["ca"] - tr["ca_min"]) / span, 0, 1)
    tau = min(max(0.02, o.tau_min_s), o.tau_max_s)
    T1 = t_arm - tau - o.fine1_s
    w = np.zeros(nlp.nw)
    w[nlp.iT1], w[nlp.itau] = T1, tau
    w[nlp.iadv] = adv0
    dts = np.array(nlp.f_dt(w, p)).ravel()
    tk = np.r_[0.0, np.cumsum(dts)]
    Uv = np.empty(N)
    tt, order = tr["t_s"], np.argsort(tr["t_s"], kind="stable")
    for k in range(N):
        s = np.linspace(tk[k], tk[k + 1], 9)[1:-1]
        Uv[k] = np.mean(np.interp(s, tt[order], fr[order]))
    return nlp.simulate(Uv, T1, tau, adv0, p)


class _Steps(History):
    """Fraction steps in absolute time before separation (values[j] on [sw[j-1], sw[j])), ``after``
    after separation."""

    def __init__(self, sw, values, after):
        self.sw, self.v, self.after = np.asarray(sw, float), np.asarray(values, float), float(after)

    def ca(self, t, lanes, separated, cmin, cnom, cmax):
        j = np.searchsorted(self.sw, t, side="right")
        f = np.where(separated, self.after, self.v[j])
        return cmin + f * (cmax - cmin)

    def next_breakpoint(self, t, lanes):
        i = np.searchsorted(self.sw, np.asarray(t) + 1e-12, side="right")
        return np.where(i < self.sw.size, self.sw[np.minimum(i, self.sw.size - 1)], np.inf)

    def describe(self):
        return {"kind": "steps", "switch_s": self.sw.tolist(), "values": self.v.tolist(), "after": self.after}

    def kernel_encode(self, n, enc):
        """The same rule as a PhaseFraction: absolute switch times before separation."""
        steps = (self.sw, self.v)
        return enc.lanes(PhaseFraction(steps, steps, ((), (self.after,)), armed_ref="start", n=1), n)


# ----------------------------------------------------------------------------- solve
DEFAULT_STARTS = ("paper", "bangbang", "riding", "sin2", "random:1")


def _run(nlp: OcpNlp, w0, p, lbw, ubw, lam_x=None, lam_g=None):
    args = dict(x0=w0, p=p, lbx=lbw, ubx=ubw, lbg=nlp.lbg, ubg=nlp.ubg)
    if lam_x is not None:
        args.update(lam_x0=lam_x, lam_g0=lam_g)
        S = nlp.solver_warm
    else:
        S = nlp.solver
    sol = S(**args)
    st = S.stats()
    it = st.get("iterations", {})
    kkt = {"inf_pr": float(it["inf_pr"][-1]) if it.get("inf_pr") else float("nan"),
           "inf_du": float(it["inf_du"][-1]) if it.get("inf_du") else float("nan"),
           "iterations": int(st.get("iter_count", -1)), "return_status": st.get("return_status", ""),
           "success": bool(st.get("success", False))}
    return sol, kkt


def _pvec(d: Design, sense):
    wq = {"min": 1.0, "max": -1.0, "hmin": 0.0}[sense]
    wh = 1.0 if sense == "hmin" else 0.0
    return np.array([math.radians(d.gamma0_deg), d.t_sep_s, d.t_cd_s, d.threshold_g, wq, wh])


def _qsense(sense):
    """The q sense whose start histories serve ``sense`` (hmin: the least drag, as for q_max
    before arming: the vehicle arms low and falls fast)."""
    return "max" if sense == "hmin" else sense


def solve_inner_ocp(mission, design, sense: str, *, corners: dict | None = None, starts=DEFAULT_STARTS,
                    warm: OcpResult | None = None, options: OcpOptions | None = None, refly: bool = True,
                    smooth_compare: bool = False, seed: int = 0) -> OcpResult:
    """Max or min (``sense``) of q at chute deployment over admissible C_A histories (and over the
    adversary parameters within ``corners``), as a multi-phase OCP. ``warm``: a previous result
    (same options): its solution is the only start (primal + dual warm start; ``starts`` ignored).
    The OCP is solved on the tabulated (linear) tables, the model of ``nrv_sim.aero``;
    ``smooth_compare`` also solves it on smooth B-spline tables (warm-started from the tabulated
    optimum) and re-flies that control: ``result.smooth``. Returns an :class:`OcpResult`."""
    if sense not in SENSES:
        raise InputError(None, "sense", sense, "must be 'max', 'min' or 'hmin'")
    d = _design(design)
    for k in ("t_sep_s", "t_cd_s", "threshold_g"):
        v = getattr(d, k)
        if not (math.isfinite(v) and v > 0):
            raise InputError(None, k, v, "must be a finite number > 0")
    if not (-89.0 < d.gamma0_deg < 0.0):
        raise InputError(None, "gamma0_deg", d.gamma0_deg, "must be in (-89, 0) deg")
    opt = options or (warm.options if warm is not None and warm.options is not None else OcpOptions())
    times = {}
    t0 = time.perf_counter()
    nl_t = _nlp(mission, opt, "linear")
    times["build"] = time.perf_counter() - t0
    p = _pvec(d, sense)
    lbw, ubw = nl_t.bounds(corners)
    adv0 = 0.5 * (lbw[nl_t.iadv] + ubw[nl_t.iadv])
    start_log = []
    smooth = {}
    if warm is not None:
        w0 = np.clip(warm.w, lbw, ubw)
        t1 = time.perf_counter()
        sol, kkt = _run(nl_t, w0, p, lbw, ubw, warm.lam_x, warm.lam_g)
        if not kkt["success"]:
            sol, kkt = _run(nl_t, w0, p, lbw, ubw)
        times["solve_warm"] = time.perf_counter() - t1
        start_log.append({"name": "warm", _vkey(sense): _qpsf(sol, sense), "status": kkt["return_status"],
                          "iterations": kkt["iterations"]})
    else:
        t1 = time.perf_counter()
        t_arms = _arming_time_cmax(mission, d)
        hs = _start_histories(mission, d, sense, starts, seed)
        guesses = [(nm, _guess(nl_t, mission, d, sense, (nm, h), adv0, p, t_arms)) for nm, h in hs]
        times["starts"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        best = None
        for nm, w0 in guesses:
            sol, kkt = _run(nl_t, np.clip(w0, lbw, ubw), p, lbw, ubw)
            q = _qpsf(sol, sense)
            start_log.append({"name": nm, _vkey(sense): q, "status": kkt["return_status"],
                              "iterations": kkt["iterations"]})
            ok = kkt["success"] or kkt["return_status"] == "Solved_To_Acceptable_Level"
            if ok and (best is None or float(sol["f"]) < float(best[0]["f"])):
                best = (sol, kkt, nm)
        if best is None:
            raise RuntimeError(f"OCP ({sense}): no start converged: {start_log}")
        times["solve_starts"] = time.perf_counter() - t1
        sol, kkt, _ = best
    if smooth_compare and sense == "hmin":
        raise InputError(None, "smooth_compare", True, "is for the q senses ('max', 'min'), not 'hmin'")
    if smooth_compare:
        # the same OCP on smooth (B-spline) tables, started from the tabulated optimum
        t1 = time.perf_counter()
        nl_s = _nlp(mission, opt, "bspline")
        sol_s, kkt_s = _run(nl_s, np.array(sol["x"]).ravel(), p, lbw, ubw)
        smooth = {"q_psf": _qpsf(sol_s, sense), "kkt": kkt_s}
        if refly:
            smooth["refly_q_psf"] = _refly(mission, d, nl_s, sol_s, sense, corners)["q_psf"]
            smooth["refly_gap_psf"] = smooth["refly_q_psf"] - smooth["q_psf"]
        times["smooth_compare"] = time.perf_counter() - t1
    best_nlp = nl_t
    t1 = time.perf_counter()
    res = _extract(best_nlp, mission, d, sense, corners, sol, kkt, p)
    res.smooth = smooth
    res.starts = start_log
    res.options = opt
    times["extract"] = time.perf_counter() - t1
    if refly:
        t1 = time.perf_counter()
        res.refly = _refly(mission, d, best_nlp, sol, sense, corners)
        times["refly"] = time.perf_counter() - t1
    if smooth:
        smooth["tabulated_minus_smooth_psf"] = res.q_psf - smooth["q_psf"]
    times["total"] = time.perf_counter() - t0
    res.solve_s = times
    return res


def solve_both(mission, design, *, corners=None, warm: dict | None = None, **kw) -> dict:
    """{"max": OcpResult, "min": OcpResult}; ``warm`` = a previous solve_both result."""
    return {s: solve_inner_ocp(mission, design, s, corners=corners, warm=(warm or {}).get(s), **kw)
            for s in ("max", "min")}


def _qpsf(sol, sense):
    """The objective in report units: q [psf] for the q senses, the deployment altitude [ft] for hmin."""
    J = float(sol["f"])
    if sense == "hmin":
        return u.m_to_ft(J * H_REF_M)
    return u.pa_to_psf(J * Q_REF_PA * (1.0 if sense == "min" else -1.0))


def _vkey(sense):
    return "h_ft" if sense == "hmin" else "q_psf"


SNAP = 1e-6


def _snap(Uv):
    """The control in [0, 1], with IPOPT's interior values within SNAP of a bound put on the bound."""
    Uv = np.clip(np.asarray(Uv, float), 0.0, 1.0)
    return np.where(Uv < SNAP, 0.0, np.where(Uv > 1.0 - SNAP, 1.0, Uv))


def _merge_arcs(t0s, t1s, tol=1e-9):
    arcs = []
    for a, b in sorted(zip(t0s, t1s)):
        if arcs and a <= arcs[-1][1] + tol:
            arcs[-1][1] = float(max(arcs[-1][1], b))
        else:
            arcs.append([float(a), float(b)])
    return arcs


def _extract(nlp: OcpNlp, m, d: Design, sense, corners, sol, kkt, p) -> OcpResult:
    w = np.array(sol["x"]).ravel()
    lam_g = np.array(sol["lam_g"]).ravel()
    lam_x = np.array(sol["lam_x"]).ravel()
    lam_p = np.array(sol["lam_p"]).ravel()
    N, n1, o = nlp.N, nlp.n1, nlp.opt
    X = w[:nlp.nx].reshape(N + 1, 3) * X_SCALE
    Uv = w[nlp.iU]
    adv = w[nlp.iadv]
    lo, hi = adversary_box(corners)
    adv = np.clip(adv, lo, hi)      # IPOPT relaxes bounds by ~1e-8 (bound_relax_factor)
    dts = np.array(nlp.f_dt(w, p)).ravel()
    tk = np.r_[0.0, np.cumsum(dts)]
    i_arm, i_sep = n1 + 1, n1 + 1 + o.n2
    sgn = 1.0 if sense == "min" else -1.0
    q_pa = float(nlp.f_q(X[N, 0], X[N, 1], adv[0]))
    prm = adv[:2]

    def state(k, cfg, uk):
        ax, q, _ = nlp.f_ax[cfg](X[k], uk, prm)
        return {"t_s": float(tk[k]), "altitude_m": float(X[k, 0]), "velocity_mps": float(X[k, 1]),
                "flight_path_angle_rad": float(X[k, 2]), "q_pa": float(q), "q_psf": u.pa_to_psf(float(q)),
                "ax_g": float(ax)}
    states = {"arming": state(i_arm, "full", Uv[i_arm - 1]), "separation": state(i_sep, "nose", Uv[i_sep]),
              "deployment": state(N, "nose", Uv[N - 1])}
    # path constraint multipliers -> constrained arc
    kinds = nlp.kinds
    ip = np.nonzero(kinds == "path")[0]
    nu = lam_g[ip]
    # active: the row sits on its bound (slack < 1e-6 g) with a multiplier above IPOPT's
    # complementarity noise (1e-6 of the arming multiplier, which prices the same g units)
    slack = -o.margin_g - np.array(sol["g"]).ravel()[ip]
    arm_nu = abs(float(lam_g[np.nonzero(kinds == "arm")[0][0]]))
    act = (slack < 1e-6) & (nu > 1e-6 * max(arm_nu, 1e-9))
    rows = nlp.path_rows
    t_rows = np.array([tk[k] for k, _ in rows])
    arcs_t0, arcs_t1 = [], []
    for j in np.nonzero(act)[0]:
        k, side = rows[j]
        # the row constrains the interval on that side of node k
        kk = k if side == "start" else k - 1
        arcs_t0.append(tk[kk])
        arcs_t1.append(tk[kk + 1])
    arcs = _merge_arcs(arcs_t0, arcs_t1)
    path_mult = {"t_s": t_rows[act].tolist(), "nu": nu[act].tolist(),
                 "side": [rows[j][1] for j in np.nonzero(act)[0]]}
    arm_mult = float(lam_g[np.nonzero(kinds == "arm")[0][0]])
    # costates: lambda(t_{k+1}-) = -mu_k (multiplier of the shooting defect of interval k), unscaled
    idef = np.nonzero(kinds == "defect")[0].reshape(N, 3)
    lam = -lam_g[idef] / X_SCALE            # (N, 3): costate at the END node of interval k (left limit)
    agreement = _agreement(nlp, X, Uv, lam, dts, tk, act, rows, prm, lam_x[nlp.iU])
    # envelope theorem: dJ*/dp = lam_p (CasADi: lam_p = -dL/dp? checked by the FD test): q = sgn J Q_REF
    if sense == "hmin":
        # h* = J* H_REF_M: dh*/dp = -lam_p H_REF_M
        dh = -lam_p * H_REF_M
        sens = {"dh_dgamma0_ft_per_deg": u.m_to_ft(dh[0]) * math.pi / 180.0,
                "dh_dt_sep_ft_per_s": u.m_to_ft(dh[1]), "dh_dt_cd_ft_per_s": u.m_to_ft(dh[2]),
                "dh_dthreshold_ft_per_g": u.m_to_ft(dh[3])}
    else:
        dq = -sgn * lam_p * Q_REF_PA
        sens = {"dq_dgamma0_psf_per_deg": u.pa_to_psf(dq[0]) * math.pi / 180.0,
                "dq_dt_sep_psf_per_s": u.pa_to_psf(dq[1]), "dq_dt_cd_psf_per_s": u.pa_to_psf(dq[2]),
                "dq_dthreshold_psf_per_g": u.pa_to_psf(dq[3])}
    advd = {"density_scale": adv[0], "mass_scale": adv[1], "dv0_mps": adv[2], "dgamma0_deg": math.degrees(adv[3]),
            "clock_drift_ppm": adv[4], "threshold_offset_g": adv[5]}
    Uv = _snap(Uv)
    fr = np.r_[Uv, Uv[-1]]
    grid = {"intervals_phase1": n1 + 1, "intervals_phase2": o.n2, "intervals_phase3": o.n3,
            "fine_window_s": o.fine1_s, "fine_window_start_s": float(tk[o.n1_coarse]), "tau_s": float(dts[n1]),
            "margin_g": o.margin_g}
    return OcpResult(sense=sense, q_psf=u.pa_to_psf(q_pa), q_pa=q_pa, design=d.as_dict(), corners=dict(corners or {}),
                     adversary={k: float(v) for k, v in advd.items()}, t_s=tk, ca_fraction=fr,
                     t_arm_s=float(tk[i_arm]), t_sep_s=float(tk[i_sep]), t_deploy_s=float(tk[N]), states=states,
                     constrained_arc_s=arcs, path_multipliers=path_mult, arming_multiplier=arm_mult, kkt=kkt,
                     agreement=agreement, sensitivity=sens, solve_s={}, refly={}, grid=grid, w=w, lam_x=lam_x,
                     lam_g=lam_g, altitude_m=float(X[N, 0]))


def _agreement(nlp, X, Uv, lam, dts, tk, act_rows, rows, prm, zU, eps=1e-3):
    """Per phase, the time fraction where the control agrees with the sign of the switching function
    sigma = lambda_V dVdot/df = -lambda_V q S (C_max - C_min) / m (minimising the NLP objective:
    f = 1 where sigma < 0, f = 0 where sigma > 0). sigma is evaluated with the costate at each
    interval's end node (left limit) and that node's state. An interior f counts as agreeing on a
    constrained interval (path multiplier > 0) when sigma < 0 (more drag wanted, blocked by
    A_x <= threshold), and on an unconstrained one when it is singular (|sigma| below 1e-6 of
    the phase's max |sigma|)."""
    N, n1, o = nlp.N, nlp.n1, nlp.opt
    cons = np.zeros(N, bool)
    for j in np.nonzero(act_rows)[0]:
        k, side = rows[j]
        cons[k if side == "start" else k - 1] = True
    sig = np.empty(N)
    for k in range(N):
        cfg = nlp.cfgs[k]
        _, _, span_g = nlp.f_ax[cfg](X[k + 1], Uv[k], prm)
        sig[k] = -lam[k, 1] * float(span_g) * u.G0_MPS2
    phases = [range(0, n1 + 1), range(n1 + 1, n1 + 1 + o.n2), range(n1 + 1 + o.n2, N)]
    out = {}
    detail = {}
    for name, ks in zip(PHASE_NAMES, phases):
        ks = np.array(list(ks))
        smax = max(np.max(np.abs(sig[ks])), 1e-300)
        ok = np.zeros(ks.size, bool)
        kind = []
        for i, k in enumerate(ks):
            f = Uv[k]
            if f >= 1 - eps:
                ok[i] = sig[k] < 0
                kind.append("max")
            elif f <= eps:
                ok[i] = sig[k] > 0
                kind.append("min")
            elif cons[k]:
                ok[i] = sig[k] < 0
                kind.append("constrained")
            else:
                ok[i] = abs(sig[k]) <= 1e-6 * smax
                kind.append("interior")
        wts = dts[ks]
        out["agreement_" + name] = float(np.sum(wts[ok]) / np.sum(wts)) if np.sum(wts) > 0 else float("nan")
        disagree = [[float(tk[k]), float(tk[k + 1]), kind[i]] for i, k in enumerate(ks) if not ok[i]]
        detail[name] = {"disagree_intervals_s": disagree,
                        "time_on": {c: float(np.sum(wts[[kk == c for kk in kind]])) for c in ("max", "min", "constrained", "interior")}}
    out["detail"] = detail
    return out


def _refly(m, d: Design, nlp: OcpNlp, sol, sense, corners=None) -> dict:
    """Fly the OCP's control (PiecewiseFraction on the OCP's node times) with the exact-event
    integrator at the OCP's adversary parameters; compare q and the event times."""
    w = np.array(sol["x"]).ravel()
    p = _pvec(d, sense)
    dts = np.array(nlp.f_dt(w, p)).ravel()
    tk = np.r_[0.0, np.cumsum(dts)]
    Uv = _snap(w[nlp.iU])
    adv = np.clip(w[nlp.iadv], *adversary_box(corners))
    hist = PiecewiseFraction(tk, Uv[None, :])
    hw = HardwareModel(clock_drift_ppm=float(adv[4]), threshold_offset_g=float(adv[5]))
    fl = fly(m, hist, gamma0_deg=d.gamma0_deg + math.degrees(adv[3]), t_sep_s=d.t_sep_s, t_cd_s=d.t_cd_s,
             threshold_g=d.threshold_g, rtol=1e-9, hardware=hw, density_scale=float(adv[0]),
             mass_scale=float(adv[1]), velocity0_mps=m.initial.velocity_mps + float(adv[2]), n=1)
    q = u.pa_to_psf(float(fl.state("chute_deploy")["q_pa"][0]))
    h_ocp = float(w[nlp.nx - 3] * X_SCALE[0])          # altitude at the last node
    q_ocp = (u.pa_to_psf(float(nlp.f_q(h_ocp, float(w[nlp.nx - 2] * X_SCALE[1]), float(adv[0]))))
             if sense == "hmin" else _qpsf(sol, sense))
    n1, o = nlp.n1, nlp.opt
    t_arm_ocp = float(tk[n1 + 1])
    t_arm = float(fl.t_s("armed")[0])
    return {"q_psf": q, "q_pa": u.psf_to_pa(q), "gap_psf": q - q_ocp, "t_arm_s": t_arm, "dt_arm_s": t_arm - t_arm_ocp,
            "t_sep_s": float(fl.t_s("separation")[0]), "t_deploy_s": float(fl.t_s("chute_deploy")[0]),
            "h_deploy_m": float(fl.state("chute_deploy")["altitude_m"][0]),
            "h_ft": u.m_to_ft(float(fl.state("chute_deploy")["altitude_m"][0])),
            "gap_ft": u.m_to_ft(float(fl.state("chute_deploy")["altitude_m"][0]) - h_ocp),
            "max_ax_full_vehicle_g": float(fl.max_ax[0][0])}


# ----------------------------------------------------------------------------- step-table CSV
def write_step_csv(path, res: OcpResult, merge_tol=1e-12) -> Path:
    """Write the history as a step table (see the module docstring). Equal consecutive values are
    merged. Returns the path."""
    t, f = np.asarray(res.t_s, float), np.asarray(res.ca_fraction, float)
    keep = [0] + [i for i in range(1, len(t) - 1) if abs(f[i] - f[i - 1]) > merge_tol] + [len(t) - 1]
    path = Path(path)
    lines = ["# nrv-ca-steps: 1",
             "# interpolation: previous (ca_fraction holds on [t_s(i), t_s(i+1)); a jump at every row's t_s;"
             " the last row closes the table and holds on)",
             f"# source: nrv_design.ocp sense={res.sense} q_psf={res.q_psf:.6f} h_deploy_ft={res.h_ft:.3f}",
             f"# design: gamma0_deg={res.design['gamma0_deg']:.6g} t_sep_s={res.design['t_sep_s']:.6g}"
             f" t_cd_s={res.design['t_cd_s']:.6g} threshold_g={res.design['threshold_g']:.6g}",
             f"# events_s: arming={res.t_arm_s:.12g} separation={res.t_sep_s:.12g} deployment={res.t_deploy_s:.12g}",
             "t_s,ca_fraction"]
    for i in keep:
        lines.append(f"{float(t[i]):.17g},{min(max(float(f[i]), 0.0), 1.0):.17g}")
    write_text(path, "\n".join(lines) + "\n")      # nrv_sim.outputs: only over a regular file, atomically
    return path


def read_step_csv(path) -> PiecewiseFraction:
    """Read a step table written by :func:`write_step_csv` into a PiecewiseFraction."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise InputError(path, None, None, f"cannot read step table ({e.strerror})") from None
    rows = [l for l in text.splitlines() if l.strip() and not l.lstrip().startswith("#")]
    if "# nrv-ca-steps: 1" not in text or not rows or rows[0].replace(" ", "") != "t_s,ca_fraction":
        raise InputError(path, "header", rows[0] if rows else None, "expected '# nrv-ca-steps: 1' and columns t_s,ca_fraction")
    t, f = [], []
    for i, r in enumerate(rows[1:], 2):
        a, _, b = r.partition(",")
        try:
            t.append(float(a))
            f.append(float(b))
        except ValueError:
            raise InputError(path, f"row {i}", r, "not a number") from None
    if len(t) < 2 or np.any(np.diff(t) <= 0):
        raise InputError(path, "t_s", None, "need >= 2 rows with strictly increasing t_s")
    if not all(0.0 <= v <= 1.0 for v in f):
        raise InputError(path, "ca_fraction", None, "fractions must be in [0, 1]")
    return PiecewiseFraction(np.array(t), np.array(f[:-1])[None, :])


# ----------------------------------------------------------------------------- CLI
def summary_text(r: OcpResult) -> str:
    """The solve in a few lines of text (what ``python -m nrv_design.tools.ocp_cli`` prints)."""
    if r.sense == "hmin":
        head = (f"h_min = {r.h_ft:.2f} ft at deployment (OCP, tabulated tables; q there {r.q_psf:.1f} psf); re-fly "
                f"{r.refly.get('h_ft', float('nan')):.2f} ft (gap {r.refly.get('gap_ft', float('nan')):+.3f} ft)")
    else:
        head = (f"q_{r.sense} = {r.q_psf:.3f} psf (OCP, tabulated tables); re-fly {r.refly.get('q_psf', float('nan')):.3f} psf "
                f"(gap {r.refly.get('gap_psf', float('nan')):+.4f} psf); smooth-table optimum {r.smooth.get('q_psf', float('nan')):.3f}")
    L = [head,
         f"  arming {r.t_arm_s:.4f} s (re-fly {r.refly.get('t_arm_s', float('nan')):.6f}), separation {r.t_sep_s:.4f} s,"
         f" deployment {r.t_deploy_s:.4f} s",
         f"  constrained arc A_x = threshold - margin: {r.constrained_arc_s}",
         f"  KKT inf_pr {r.kkt['inf_pr']:.2e} inf_du {r.kkt['inf_du']:.2e} ({r.kkt['iterations']} it, {r.kkt['return_status']})",
         "  " + ", ".join(f"{k} {v:.3f}" for k, v in r.agreement.items() if k.startswith("agreement")),
         "  " + ", ".join(f"{k} {v:.3f}" for k, v in r.sensitivity.items()),
         "  time [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in r.solve_s.items()),
         "  starts: " + ", ".join(f"{s['name']} {s[_vkey(r.sense)]:.2f}" for s in r.starts)]
    return "\n".join(L)
