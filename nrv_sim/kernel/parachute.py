"""The canopies' drag area: Knacke's filling-time law from line stretch,
(C_D S)(t) = (C_D S)_0 * min((t - t_ls) / t_fill, 1)^j, drogue from its line stretch until the
main's line stretch, then the main (the schedule of line stretch and full open, and the fill time
t_fill = n D_0 / V at line stretch, are the staging's: :mod:`nrv_sim.staging`)."""
from __future__ import annotations

from numba import njit

from .layout import C_CDS_D, C_CDS_M, C_J_D, C_J_M, JIT, L_TDFILL, L_TDLS, L_TMFILL, L_TMLS


@njit(inline="always", **JIT)
def canopy_drag_area(t, lp, c):
    """The lane's canopy drag area [m^2] at time t (0 before the drogue's line stretch)."""
    chute = 0.0
    if t >= lp[L_TDLS]:
        if t < lp[L_TMLS]:
            chute = c[C_CDS_D] * min((t - lp[L_TDLS]) / lp[L_TDFILL], 1.0) ** c[C_J_D]
        else:
            chute = c[C_CDS_M] * min((t - lp[L_TMLS]) / lp[L_TMFILL], 1.0) ** c[C_J_M]
    return chute
