"""What an accepted step leaves behind: the dense (interpolated) outputs due within it, from the
step's continuous extension, and the per-phase peak loads and the recorded step."""
from __future__ import annotations

from numba import njit

from ..units import G0_MPS2
from .layout import A_AX, A_CA, A_Q, C_OUT_DT, JIT, L_PHASE, N_AUX, O_H, O_PHASE, O_T, PH_DROGUE, PH_MAIN, TIME_TOL_S
from .physics import rhs
from .tableau import dense


@njit(_nrt=False, **JIT)
def dense_outputs(i, t0, t1, hh, y0, k, yq, dyq, auxq, lp, P, c, atm, aero_full, aero_nose, t_out, out_k, outbuf, out_n):
    """Outputs due in (t0, t1] from the step's continuous extension, in time order."""
    dt = c[C_OUT_DT]
    cap = outbuf.shape[1]
    nr = 0
    while t_out[i] <= t1 + TIME_TOL_S and out_n[i] < cap:
        tq = min(out_k[i] * dt, t1)
        x = (tq - t0) / hh if hh > 0 else 1.0
        dense(y0, hh, k, x, yq)
        rhs(tq, yq[0], yq[1], yq[2], lp, P, c, atm, aero_full, aero_nose, dyq, auxq, False)
        nr += 1
        r = out_n[i]
        outbuf[i, r, O_T] = tq
        for s in range(4):
            outbuf[i, r, O_H + s] = yq[s]
        outbuf[i, r, O_PHASE] = lp[L_PHASE]
        for a in range(N_AUX):
            outbuf[i, r, 6 + a] = auxq[a]
        out_n[i] = r + 1
        out_k[i] += 1
        t_out[i] = out_k[i] * dt
    return nr


@njit(inline="always", **JIT)
def after_step(i, t1, y1, aux, phase, mass, area, max_ax, max_ax_canopy, max_q, record, recbuf, rec_n):
    ph = phase[i]
    ax = aux[A_AX]
    if ph <= PH_MAIN:
        if ax > max_ax[ph, i]:
            max_ax[ph, i] = ax
        if ph >= PH_DROGUE:
            body_g = aux[A_Q] * area[i] * aux[A_CA] / mass[i] / G0_MPS2
            v = ax - body_g
            if v > max_ax_canopy[ph, i]:
                max_ax_canopy[ph, i] = v
    if aux[A_Q] > max_q[i]:
        max_q[i] = aux[A_Q]
    if record:
        r = rec_n[i]
        recbuf[i, r, O_T] = t1
        for s in range(4):
            recbuf[i, r, O_H + s] = y1[s]
        recbuf[i, r, O_PHASE] = ph
        for a in range(N_AUX):
            recbuf[i, r, 6 + a] = aux[a]
        rec_n[i] = r + 1
