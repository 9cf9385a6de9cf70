"""One Dormand-Prince 5(4) step of one lane: the stages of :mod:`.tableau` through the
right-hand side of :mod:`.physics`."""
from __future__ import annotations

from numba import njit

from .layout import JIT
from .physics import rhs_inline as rhs
from .tableau import (A21, A31, A32, A41, A42, A43, A51, A52, A53, A54, A61, A62, A63, A64, A65, A71, A73, A74, A75,
                      A76, C2, C3, C4, C5, E1, E3, E4, E5, E6, E7)


@njit(_nrt=False, **JIT)
def dp_step(t0, y0, hh, k, ytmp, y1, err, lp, P, c, atm, aero_full, aero_nose, aux, need_qdot):
    """One Dormand-Prince step of length hh from (t0, y0) with k[0] = f(t0, y0) given: the stages
    into k[1..6], the 5th-order result into y1, the error estimate into err, aux at the end."""
    for s in range(4):
        ytmp[s] = y0[s] + hh * A21 * k[0, s]
    rhs(t0 + C2 * hh, ytmp[0], ytmp[1], ytmp[2], lp, P, c, atm, aero_full, aero_nose, k[1], aux, False)
    for s in range(4):
        ytmp[s] = y0[s] + hh * (A31 * k[0, s] + A32 * k[1, s])
    rhs(t0 + C3 * hh, ytmp[0], ytmp[1], ytmp[2], lp, P, c, atm, aero_full, aero_nose, k[2], aux, False)
    for s in range(4):
        ytmp[s] = y0[s] + hh * (A41 * k[0, s] + A42 * k[1, s] + A43 * k[2, s])
    rhs(t0 + C4 * hh, ytmp[0], ytmp[1], ytmp[2], lp, P, c, atm, aero_full, aero_nose, k[3], aux, False)
    for s in range(4):
        ytmp[s] = y0[s] + hh * (A51 * k[0, s] + A52 * k[1, s] + A53 * k[2, s] + A54 * k[3, s])
    rhs(t0 + C5 * hh, ytmp[0], ytmp[1], ytmp[2], lp, P, c, atm, aero_full, aero_nose, k[4], aux, False)
    for s in range(4):
        ytmp[s] = y0[s] + hh * (A61 * k[0, s] + A62 * k[1, s] + A63 * k[2, s] + A64 * k[3, s] + A65 * k[4, s])
    rhs(t0 + hh, ytmp[0], ytmp[1], ytmp[2], lp, P, c, atm, aero_full, aero_nose, k[5], aux, False)
    for s in range(4):
        y1[s] = y0[s] + hh * (A71 * k[0, s] + A73 * k[2, s] + A74 * k[3, s] + A75 * k[4, s] + A76 * k[5, s])
    rhs(t0 + hh, y1[0], y1[1], y1[2], lp, P, c, atm, aero_full, aero_nose, k[6], aux, need_qdot)
    for s in range(4):
        err[s] = hh * (E1 * k[0, s] + E3 * k[2, s] + E4 * k[3, s] + E5 * k[4, s] + E6 * k[5, s] + E7 * k[6, s])
