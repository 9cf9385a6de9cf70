"""The vehicle's right-hand side: the paper's Eq. (1) (flat Earth, point mass, constant g, plus
downrange) with the atmosphere, the aero tables, the lane's C_A rule and the canopy drag area
(:mod:`.parachute`)."""
from __future__ import annotations

import math

from numba import njit

from ..units import FT_M, G0_MPS2
from .layout import (A_AX, A_CA, A_CMAX, A_CMIN, A_CNOM, A_MACH, A_Q, A_QDOT, A_RE, C_ATM_FLOOR, C_G, JIT, L_AREA,
                     L_DSCALE, L_KIND, L_LEVEL, L_MASS, L_OFF, L_PHASE, L_TARM, L_TSEP, PH_NOSE)
from .parachute import canopy_drag_area
from .rules import lane_ca
from .tables import atm_lookup, bounds3, density_at


@njit(inline="always", **JIT)
def lane_params(i, phase, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, t_arm, t_sep, level, hkind, hoff):
    """The lane's parameters as one tuple of scalars (constant between two kernel returns)."""
    return (float(phase[i]), mass[i], area[i], dscale[i], t_dls[i], t_dfill[i], t_mls[i], t_mfill[i], t_arm[i], t_sep[i], level[i], float(hkind[i]), float(hoff[i]))


def _rhs(t, h, V, gam, lp, P, c, atm, aero_full, aero_nose, dy, aux, need_qdot):
    """Derivatives into dy[0:4] and the auxiliary quantities into aux[0:N_AUX] for the lane lp."""
    rho0, a, mu = atm_lookup(h, c, atm)
    rho = rho0 * lp[L_DSCALE]
    q = 0.5 * rho * V * V
    mach = V / a
    re_m = rho * V / mu
    sep = lp[L_PHASE] >= PH_NOSE
    if sep:
        cmin, cnom, cmax = bounds3(mach, aero_nose)
    else:
        cmin, cnom, cmax = bounds3(mach / math.sqrt(re_m * FT_M), aero_full)
    chute = canopy_drag_area(t, lp, c)
    m = lp[L_MASS]
    area = lp[L_AREA]
    ca = lane_ca(int(lp[L_KIND]), int(lp[L_OFF]), P, t, sep, lp[L_TARM], lp[L_TSEP], cmin, cnom, cmax, q, m, area,
                 chute, lp[L_LEVEL], h, V, gam, mach, re_m)
    axm = q * (area * ca + chute) / m
    g = c[C_G]
    sg = math.sin(gam)
    cg = math.cos(gam)
    dh = V * sg
    dV = -axm - g * sg
    dy[0] = dh
    dy[1] = dV
    dy[2] = -g * cg / V
    dy[3] = V * cg
    aux[A_Q] = q
    aux[A_MACH] = mach
    aux[A_RE] = re_m
    aux[A_AX] = axm / G0_MPS2
    aux[A_CA] = ca
    aux[A_CMIN] = cmin
    aux[A_CNOM] = cnom
    aux[A_CMAX] = cmax
    if need_qdot:
        fl = c[C_ATM_FLOOR]
        r1 = density_at(max(h + 0.5, fl), c, atm)
        r0 = density_at(max(h - 0.5, fl), c, atm)
        dlnrho = (math.log(r1) - math.log(r0)) / 1.0
        aux[A_QDOT] = q * (dlnrho * dh + 2.0 * dV / V)
    else:
        aux[A_QDOT] = math.nan


#: the right-hand side, one compiled function (the events, the outputs, aux_at call it)
rhs = njit(_nrt=False, **JIT)(_rhs)
#: the same function inlined into its caller (numba IR): the stages of a step (:mod:`.step`), where
#: a call's overhead (its arguments, the arrays' reference counts) cost as much as the physics:
#: measured 212 -> 117-131 ns per evaluation in a loop of steps
rhs_inline = njit(inline="always", **JIT)(_rhs)
