"""Pontryagin verification of an extremal C_A history (notes section 6, Bryson & Ho 3.5).

States x = (h, V, gamma); control f in [0, 1] with C_A = C_min(x) + f (C_max(x) - C_min(x)).
Cost J = s q(t_f) / Q_REF at the chute command t_f (s = -1: maximise q, s = +1: minimise q).

Costates: lam' = -A(t)^T lam with A = df/dx of Eq. (1) *including* the dependence of C_A on the
state through the bound tables (full vehicle: C(M/sqrt(Re_ft)), nose: C(M); M and Re depend on h
and V), obtained by central differences of the same model the integrator flies. Integrated
backward along a finely recorded trajectory with the (second-order, A-stable) trapezoidal rule.

Interior points. Separation and chute times are t_arm + t_sep and t_arm + t_sep + t_cd, t_arm the
state-defined instant where A_x(x, C) rises through the threshold. A perturbation dx(t_arm)
shifts t_arm by dt = K dx, K = -g_x / (dg/dt), g = A_x - threshold, and with it both timer
instants: dJ = lam(t_arm+) dx + mu dt with
    mu = lam(t_s) . (f_full(t_s) - f_nose(t_s)) + phi_x . f_nose(t_f)
(the Hamiltonian jump at the jettison plus the terminal term), so
    lam(t_arm-) = lam(t_arm+) + mu K^T,     lam continuous at the jettison (time not free).
Terminal: lam(t_f) = s dq/dx / Q_REF = s [q rho'/rho, rho V, 0] / Q_REF.

Switching function (per unit C_A) sigma = -lam_V rho V^2 S / (2 m); minimising H gives
C_A = C_max where sigma < 0 and C_min where sigma > 0. Adjoint gradient of J w.r.t. a
perturbation dC(t): dJ = int sigma dC dt (used for the direct method).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nrv_sim import units as u

from .core import Q_REF_PA, Design, fly
from .history_ext import Stacked, stack

G0 = u.G0_MPS2
STEPS = np.array([2.0, 0.2, 1e-6])       # central-difference steps in h [m], V [m/s], gamma [rad]


def dynamics(m, atm, x, phase, frac, dscale=1.0, mscale=1.0):
    """Eq. (1) for states x (3, n) in phase 0 (full) / 1 (nose) with bound fraction frac (n,).

    Returns f (3, n) and a dict (C, span = Cmax - Cmin, rho, ax_g, qfac = rho V^2 S / (2 m))."""
    h, V, g = x
    rho, a, mu = atm.density_sound_viscosity(h)
    rho = rho * dscale
    mach = V / a
    re_ft = rho * V / mu * u.FT_M
    phase = np.broadcast_to(phase, h.shape)
    c0 = m.aero_full.bounds(mach / np.sqrt(re_ft))
    c1 = m.aero_nose.bounds(mach)
    nose = phase >= 1
    cmin = np.where(nose, c1[0], c0[0])
    cmax = np.where(nose, c1[2], c0[2])
    C = cmin + frac * (cmax - cmin)
    v = m.vehicle
    S = np.where(nose, v.nose.reference_area_m2, v.full.reference_area_m2)
    M = np.where(nose, v.nose.mass_kg, v.full.mass_kg) * mscale
    qfac = 0.5 * rho * V * V * S / M
    ax = qfac * C
    f = np.vstack([V * np.sin(g), -ax - G0 * np.sin(g), -G0 * np.cos(g) / V])
    return f, {"C": C, "span": cmax - cmin, "rho": rho, "ax_g": ax / G0, "qfac": qfac}


def jacobian(m, atm, x, phase, frac, **kw):
    """A = df/dx (n, 3, 3) and d(A_x in g)/dx (n, 3) by central differences."""
    n = x.shape[1]
    A = np.empty((n, 3, 3))
    gx = np.empty((n, 3))
    for j in range(3):
        e = np.zeros((3, 1))
        e[j] = STEPS[j]
        fp, ap = dynamics(m, atm, x + e, phase, frac, **kw)
        fm, am = dynamics(m, atm, x - e, phase, frac, **kw)
        A[:, :, j] = ((fp - fm) / (2 * STEPS[j])).T
        gx[:, j] = (ap["ax_g"] - am["ax_g"]) / (2 * STEPS[j])
    return A, gx


@dataclass
class Costates:
    t: np.ndarray          # node times
    lam: np.ndarray        # (3, n) costates at the nodes (right limits at t_arm)
    sigma: np.ndarray      # switching function per unit C_A at the nodes
    sigma_f: np.ndarray    # per unit bound fraction (sigma * span) at the nodes
    frac_mid: np.ndarray   # flown bound fraction on each interval
    dt: np.ndarray         # interval lengths
    phase_mid: np.ndarray
    agreement: float       # fraction of flight time where the flown bound = sign(sigma) choice
    agreement_before: float
    agreement_after: float
    switches_s: list       # zeros of sigma (times, s since start)
    t_arm_s: float
    t_sep_s: float
    t_f_s: float
    J: float
    mu: float
    K: np.ndarray
    phase_nodes: np.ndarray = None
    arm_point: float = 0.0
    arm_by_jump: bool = False


def _trapezoid_backward(A, t, lam_end):
    """lam' = -A^T lam backward over nodes t (A (n,3,3) at the nodes)."""
    n = t.size
    lam = np.empty((3, n))
    lam[:, -1] = lam_end
    I = np.eye(3)
    for i in range(n - 2, -1, -1):
        dt = t[i + 1] - t[i]
        lhs = I - 0.5 * dt * A[i].T
        rhs = (I + 0.5 * dt * A[i + 1].T) @ lam[:, i + 1]
        lam[:, i] = np.linalg.solve(lhs, rhs)
    return lam


def costates(m, fl, lane, history, sense: str, dscale=1.0) -> Costates:
    """Costates and switching function along lane ``lane`` of recorded lanes ``fl``
    (:class:`nrv_sim.flight.FlightResults`)."""
    s = -1.0 if sense == "max" else 1.0
    atm = fl.flight.atm
    tr = fl.trajectory(lane)
    keep = tr["phase"] <= 1
    t, ph = tr["t_s"][keep], tr["phase"][keep].astype(int)
    X = np.vstack([tr["altitude_m"][keep], tr["velocity_mps"][keep], tr["flight_path_angle_rad"][keep]])
    t_arm, t_sep, t_f = (float(fl.t_s(k)[lane]) for k in ("armed", "separation", "chute_deploy"))

    def fr(tt, sep):
        tt = np.atleast_1d(tt)
        return history.ca(tt, np.full(tt.shape, lane) if _per_lane(history) else np.zeros(tt.shape, int),
                          np.full(tt.shape, sep), 0.0, 0.5, 1.0)

    segs = []
    for p in (0, 1):
        sel = ph == p
        ts, xs = t[sel], X[:, sel]
        ts, iu = np.unique(ts, return_index=True)        # drop duplicate rows (events)
        xs = xs[:, iu]
        segs.append((ts, xs))
    # --- phase 1 (nose): t_sep .. t_f
    t1, x1 = segs[1]
    fmid1 = fr(0.5 * (t1[1:] + t1[:-1]), True)
    fnode1 = np.concatenate([fmid1[:1], 0.5 * (fmid1[1:] + fmid1[:-1]), fmid1[-1:]]) if fmid1.size else fr(t1, True)
    A1, _ = jacobian(m, atm, x1, 1, fnode1, dscale=dscale)
    hf, Vf = x1[0, -1], x1[1, -1]
    rp = (atm.density_sound_viscosity(np.array([hf + 1.0]))[0] - atm.density_sound_viscosity(np.array([hf - 1.0]))[0]) / 2.0
    rho_f = atm.density_sound_viscosity(np.array([hf]))[0][0]
    phi_x = s * np.array([0.5 * rp[0] * dscale * Vf * Vf, rho_f * dscale * Vf, 0.0]) / Q_REF_PA
    J = s * 0.5 * rho_f * dscale * Vf * Vf / Q_REF_PA
    lam1 = _trapezoid_backward(A1, t1, phi_x)
    f_nose_f, _ = dynamics(m, atm, x1[:, -1:], 1, fmid1[-1:], dscale=dscale)
    # --- phase 0 (full): 0 .. t_sep, with the arming point inside
    t0, x0 = segs[0]
    fmid0 = fr(0.5 * (t0[1:] + t0[:-1]), False)
    fnode0 = np.concatenate([fmid0[:1], 0.5 * (fmid0[1:] + fmid0[:-1]), fmid0[-1:]])
    A0, gx0 = jacobian(m, atm, x0, 0, fnode0, dscale=dscale)
    f_full_s, _ = dynamics(m, atm, x0[:, -1:], 0, fmid0[-1:], dscale=dscale)
    f_nose_s, _ = dynamics(m, atm, x1[:, :1], 1, fmid1[:1], dscale=dscale)
    lam_s = lam1[:, 0]
    mu = float(lam_s @ (f_full_s[:, 0] - f_nose_s[:, 0]) + phi_x @ f_nose_f[:, 0])
    ia = int(np.argmin(np.abs(t0 - t_arm)))
    # after arming (ia .. end) then the jump, then before arming (0 .. ia)
    lam0b = _trapezoid_backward(A0[ia:], t0[ia:], lam_s)
    xa = x0[:, ia:ia + 1]
    fa = np.array([fmid0[ia - 1] if ia > 0 else fmid0[0]])
    _, ga = jacobian(m, atm, xa, 0, fa, dscale=dscale)
    f_a, _ = dynamics(m, atm, xa, 0, fa, dscale=dscale)
    # dg/dt along the flown trajectory includes the control's own rate (g depends on C directly)
    _, aux_a = dynamics(m, atm, xa, 0, fa, dscale=dscale)
    g_f = float(aux_a["qfac"][0] * aux_a["span"][0] / G0)        # d(A_x in g) / d(bound fraction)
    eps = 1e-4
    fdot = float((fr(t_arm - eps, False)[0] - fr(t_arm - 2 * eps, False)[0]) / eps)
    gdot = float(ga[0] @ f_a[:, 0]) + g_f * fdot
    K = -ga[0] / gdot
    arm_point = -mu * g_f / gdot     # dJ per unit jump of the bound fraction AT the arming instant
    # arming by a control jump: A_x jumped through the level at a history breakpoint, so the arming
    # instant is the switch time (fixed in t), locally independent of the state: no costate jump
    li = np.array([lane]) if _per_lane(history) else np.array([0])
    nb = float(np.asarray(history.next_breakpoint(np.array([t_arm - 1e-9]), li))[0])
    arm_by_jump = abs(nb - t_arm) < 1e-8
    if arm_by_jump:
        K = np.zeros(3)
        arm_point = 0.0
    lam_a_minus = lam0b[:, 0] + mu * K
    lam0a = _trapezoid_backward(A0[:ia + 1], t0[:ia + 1], lam_a_minus)
    lam0 = np.concatenate([lam0a[:, :-1], lam0b], axis=1)
    # --- assemble nodes
    T = np.concatenate([t0, t1])
    L = np.concatenate([lam0, lam1], axis=1)
    Xn = np.concatenate([x0, x1], axis=1)
    PH = np.concatenate([np.zeros(t0.size, int), np.ones(t1.size, int)])
    FN = np.concatenate([fnode0, fnode1])
    _, aux = dynamics(m, atm, Xn, PH, FN, dscale=dscale)
    sigma = -L[1] * aux["qfac"]
    sigma_f = sigma * aux["span"]
    # intervals (within each phase)
    dts, fm, sm, pm = [], [], [], []
    for (ts, _), fmid, off, p in ((segs[0], fmid0, 0, 0), (segs[1], fmid1, t0.size, 1)):
        dts.append(np.diff(ts))
        fm.append(fmid)
        sg = sigma[off:off + ts.size]
        sm.append(0.5 * (sg[1:] + sg[:-1]))
        pm.append(np.full(ts.size - 1, p))
    dt, fmid, smid, pmid = (np.concatenate(a) for a in (dts, fm, sm, pm))
    want = np.where(smid < 0, 1.0, 0.0)
    agree = (np.abs(fmid - want) < 0.5) | (np.abs(smid) < 1e-12)
    def frac_ok(sel):
        tot = dt[sel].sum()
        return float(dt[sel & agree].sum() / tot) if tot > 0 else float("nan")
    sw = []
    for ts, off in ((segs[0][0], 0), (segs[1][0], t0.size)):
        sg = sigma[off:off + ts.size]
        k = np.nonzero(np.sign(sg[1:]) * np.sign(sg[:-1]) < 0)[0]
        for i in k:
            sw.append(float(ts[i] - sg[i] * (ts[i + 1] - ts[i]) / (sg[i + 1] - sg[i])))
    return Costates(T, L, sigma, sigma_f, fmid, dt, pmid, frac_ok(np.ones_like(agree)), frac_ok(pmid == 0),
                    frac_ok(pmid == 1), sw, t_arm, t_sep, t_f, float(J), mu, K, PH, arm_point, arm_by_jump)


def _per_lane(history):
    if isinstance(history, Stacked):
        return True
    for attr in ("before", "cb", "frac"):
        v = getattr(history, attr, None)
        if v is not None:
            return np.shape(v)[0] > 1
    return False


def verify(m, design: Design, histories: list, senses: list, rtol=1e-9, max_step_s=0.01) -> list:
    """Fly each (history, sense) recorded on a fine grid (one batch) and compute its costates."""
    hist = stack(histories)
    n = len(histories)
    fl = fly(m, hist, gamma0_deg=design.gamma0_deg, t_sep_s=design.t_sep_s, t_cd_s=design.t_cd_s,
             threshold_g=design.threshold_g, rtol=rtol, record=True, n=n, max_step_s=max_step_s)
    return [costates(m, fl, k, hist, s) for k, s in enumerate(senses)], fl


def adjoint_gradient_pwf(cs: Costates, edges):
    """dJ/dfrac_k for a PiecewiseFraction on ``edges`` from the costates: int_k sigma_f dt, plus the
    arming point term (-mu dg/dfrac / gdot) in the interval holding t_arm."""
    T = cs.t
    # node-based trapezoid per interval, assigned by interval midpoint
    g = np.zeros(len(edges) - 1)
    n0 = np.nonzero(np.diff(T) > 0)[0]
    mids = 0.5 * (T[n0] + T[n0 + 1])
    vals = 0.5 * (cs.sigma_f[n0] + cs.sigma_f[n0 + 1]) * (T[n0 + 1] - T[n0])
    k = np.clip(np.searchsorted(edges, mids, side="right") - 1, 0, len(g) - 1)
    np.add.at(g, k, vals)
    # point term: the fraction at the arming instant moves t_arm (A_x depends on C directly); it
    # lands in the interval holding t_arm (the history value there is the right limit at t_arm)
    ka = int(np.clip(np.searchsorted(edges, cs.t_arm_s, side="right") - 1, 0, len(g) - 1))
    g[ka] += cs.arm_point
    return g


def adjoint_gradient_sin2(cs: Costates, b, degree, t_scale=10.0):
    """dJ/db for the sin^2 history with scaled coefficients b: int sigma_f d(sin^2 p)/db dt."""
    b = np.asarray(b, float)
    T, ph = cs.t, cs.phase_nodes
    s = T / t_scale
    g = np.zeros(b.size)
    for seg in (0, 1):
        sel = ph == seg
        ts, ss, sf = T[sel], s[sel], cs.sigma_f[sel]
        c = b[seg * (degree + 1):(seg + 1) * (degree + 1)]
        p = sum(ck * ss ** k for k, ck in enumerate(c))
        dfd = np.sin(2 * p)
        for k in range(degree + 1):
            w = sf * dfd * ss ** k
            g[seg * (degree + 1) + k] = np.trapz(w, ts) if hasattr(np, "trapz") else np.trapezoid(w, ts)
    # point term: the control at the arming instant moves the arming time (A_x depends on C)
    sa = cs.t_arm_s / t_scale
    c = b[:degree + 1]
    pa = sum(ck * sa ** k for k, ck in enumerate(c))
    for k in range(degree + 1):
        g[k] += cs.arm_point * np.sin(2 * pa) * sa ** k
    return g
