"""CasADi model of the paper's Eq. (1) as flown by ``nrv_sim.batch.Flight`` (symbolic, SX).

Matches the exact-event integrator term by term:
- atmosphere: the 1962 U.S. Standard Atmosphere in CLOSED FORM from the constants of
  :mod:`nrv_sim.atmosphere` (geopotential layers 0-47 km, the same layer equations as
  ``us1962``; the integrator's 1 m table differs from these by < 6e-9 relative), density times the
  density scale (which also enters the Reynolds number, as in ``Flight.rhs``);
- q = rho V^2 / 2, Mach = V / a, Re per m = rho V / mu, abscissa s = M / sqrt(Re per ft) before
  separation (full-vehicle table) and Mach after (nose table), held constant outside the tables;
- C_A = C_A_min(s) + f (C_A_max(s) - C_A_min(s)), f the band fraction (the control);
- A_x = q S C_A / m (m = stage mass x mass scale), in g = A_x / g0; dV = -A_x - g sin(gamma),
  dh = V sin(gamma), dgamma = -g cos(gamma) / V with g = g0 (flat Earth, constant gravity).

Table interpolation: ``interp="linear"`` is the tabulated model itself (CasADi's linear
interpolant = np.interp inside the table); ``"bspline"`` is a smooth (C2) interpolating cubic
B-spline through the same rows (a different model between the rows, notably at the kinks of the
nose table; the difference is reported by the OCP).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from nrv_sim import atmosphere as atm
from nrv_sim import units as u

G0 = u.G0_MPS2


def _atmosphere_sx(h_m):
    """(rho, a, mu) of the 1962 standard at geometric altitude h_m (SX), layers below 47 km' (plus
    the 47-52 km' isothermal layer, extended upward)."""
    H = atm.R0_M * h_m / (atm.R0_M + h_m)
    hb, lb, tb, pb = atm.H_BASE_M, atm.H_GRAD_K_M, atm.H_BASE_T_K, atm.H_BASE_P_PA
    gm_r = atm.G0_OVER_R_K_PER_M
    T = None
    P = None
    for i in range(4, -1, -1):                 # layers 0..4: 0, 11, 20, 32, 47 km'
        t_i = tb[i] + lb[i] * (H - hb[i])
        if lb[i] == 0.0:
            p_i = pb[i] * ca.exp(-gm_r * (H - hb[i]) / tb[i])
        else:
            p_i = pb[i] * (tb[i] / t_i) ** (gm_r / lb[i])
        if T is None:
            T, P = t_i, p_i
        else:
            T = ca.if_else(H < hb[i + 1], t_i, T)
            P = ca.if_else(H < hb[i + 1], p_i, P)
    rho = P / (atm.R_AIR_J_KGK * T)
    a = ca.sqrt(atm.GAMMA * atm.R_AIR_J_KGK * T)
    mu = atm.SUTHERLAND_BETA * T ** 1.5 / (T + atm.SUTHERLAND_S_K)
    return rho, a, mu


def _table(tab, interp, name):
    x = np.asarray(tab.x, float)
    lo = ca.interpolant(f"{name}_min", interp, [x], np.asarray(tab.ca_min, float))
    hi = ca.interpolant(f"{name}_max", interp, [x], np.asarray(tab.ca_max, float))
    return float(x[0]), float(x[-1]), lo, hi


class Model:
    """Symbolic right-hand sides of the two configurations (full vehicle, nose section)."""

    def __init__(self, mission, interp="linear"):
        if interp not in ("linear", "bspline"):
            raise ValueError(f"interp={interp!r}")
        self.interp = interp
        v = mission.vehicle
        self.m_full, self.m_nose = v.full.mass_kg, v.nose.mass_kg
        self.s_full, self.s_nose = v.full.reference_area_m2, v.nose.reference_area_m2
        self.tables = {"full": _table(mission.aero_full, interp, "full"),
                       "nose": _table(mission.aero_nose, interp, "nose")}
        x = ca.SX.sym("x", 3)
        f = ca.SX.sym("f")
        prm = ca.SX.sym("prm", 2)          # density scale, mass scale
        self.f_rhs, self.f_aux = {}, {}
        for cfg in ("full", "nose"):
            dx, aux = self._rhs(x, f, prm, cfg)
            self.f_rhs[cfg] = ca.Function(f"rhs_{cfg}", [x, f, prm], [dx])
            self.f_aux[cfg] = ca.Function(f"aux_{cfg}", [x, f, prm], [aux["ax_g"], aux["q_pa"], aux["span_ax_g"]])
        h = ca.SX.sym("h")
        ds = ca.SX.sym("ds")
        rho, _, _ = _atmosphere_sx(h)
        V = ca.SX.sym("V")
        self.f_q = ca.Function("q", [h, V, ds], [0.5 * rho * ds * V * V])
        self.f_atm = ca.Function("atm", [h], list(_atmosphere_sx(h)))

    def _rhs(self, x, f, prm, cfg):
        h, V, gam = x[0], x[1], x[2]
        rho, a, mu = _atmosphere_sx(h)
        rho = rho * prm[0]
        q = 0.5 * rho * V * V
        mach = V / a
        x0, x1, lo, hi = self.tables[cfg]
        if cfg == "full":
            s = mach / ca.sqrt(rho * V / mu * u.FT_M)
            m, S = self.m_full * prm[1], self.s_full
        else:
            s = mach
            m, S = self.m_nose * prm[1], self.s_nose
        s = ca.fmin(ca.fmax(s, x0), x1)
        cmin, cmax = lo(s), hi(s)
        c = cmin + f * (cmax - cmin)
        axm = q * S * c / m
        dx = ca.vertcat(V * ca.sin(gam), -axm - G0 * ca.sin(gam), -G0 * ca.cos(gam) / V)
        return dx, {"ax_g": axm / G0, "q_pa": q, "span_ax_g": q * S * (cmax - cmin) / m / G0}

    def rk4(self, cfg, substeps):
        """x_next = F(x, f, dt, prm): ``substeps`` classical RK4 steps of length dt / substeps."""
        x = ca.SX.sym("x", 3)
        f = ca.SX.sym("f")
        dt = ca.SX.sym("dt")
        prm = ca.SX.sym("prm", 2)
        r = self.f_rhs[cfg]
        h = dt / substeps
        y = x
        for _ in range(substeps):
            k1 = r(y, f, prm)
            k2 = r(y + 0.5 * h * k1, f, prm)
            k3 = r(y + 0.5 * h * k2, f, prm)
            k4 = r(y + h * k3, f, prm)
            y = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function(f"F_{cfg}_{substeps}", [x, f, dt, prm], [y])
