"""State events over one accepted step: the sign-change test, the event functions (the g-switch's
A_x against the timer's watch level, touchdown, peak dynamic pressure), the graze samples inside a
step and the Illinois (regula falsi) location of the event on the step length, to 1e-10 s."""
from __future__ import annotations

from numba import njit

from .layout import A_AX, A_QDOT, C_GROUND, JIT, L_LEVEL, R_GSWITCH, R_PEAK_Q, R_TOUCHDOWN, ROOT_TOL_S
from .physics import rhs
from .step import dp_step
from .tableau import dense


@njit(inline="always", **JIT)
def crossed(g0, g1, d):
    return (d > 0 and g0 < 0 and g1 >= 0) or (d < 0 and g0 > 0 and g1 <= 0)


@njit(inline="always", **JIT)
def event_g(which, y, aux, lvl, ground):
    if which == R_GSWITCH:
        return aux[A_AX] - lvl
    if which == R_TOUCHDOWN:
        return y[0] - ground
    return aux[A_QDOT]


@njit(inline="always", **JIT)
def _g_at(x, hh, t0, y0, k, yq, dyq, auxq, lvl, lp, P, c, atm, aero_full, aero_nose):
    """A_x minus the watch level at the fraction x of the step (its continuous extension)."""
    dense(y0, hh, k, x, yq)
    rhs(t0 + x * hh, yq[0], yq[1], yq[2], lp, P, c, atm, aero_full, aero_nose, dyq, auxq, False)
    return auxq[A_AX] - lvl


@njit(inline="always", **JIT)
def graze(d_sw, g0, g1, hh, t0, y0, k, yq, dyq, auxq, lvl, band, lp, P, c, atm, aero_full, aero_nose):
    """A step whose two ends are both on the near side of the watch level, within ``band`` of it,
    may have crossed and come back inside: sample the step's continuous extension at 1/4, 1/2, 3/4;
    if none is on the far side, the parabola through the highest sample (towards the level) and its
    neighbours gives the extremum between the samples, sampled too when it predicts the far side
    (a peak close to a step end, between the last sample and the end). Returns (g at the bracket's
    far end, the bracket's length, right-hand-side evaluations spent): the first sample on the far
    side ends the bracket there; none leaves the step as it was."""
    hb = hh
    nr = 0
    if d_sw * g0 < 0 and d_sw * g1 < 0 and min(abs(g0), abs(g1)) < band:
        f0 = d_sw * g0
        f1 = 0.0
        f2 = 0.0
        f3 = 0.0
        f4 = d_sw * g1
        for xi in range(1, 4):
            x = 0.25 * xi
            gq = _g_at(x, hh, t0, y0, k, yq, dyq, auxq, lvl, lp, P, c, atm, aero_full, aero_nose)
            nr += 1
            if d_sw * gq >= 0:
                return gq, x * hh, nr
            if xi == 1:
                f1 = d_sw * gq
            elif xi == 2:
                f2 = d_sw * gq
            else:
                f3 = d_sw * gq
        # the highest of the five values and its neighbours (equally spaced, 1/4 apart)
        j = 0
        best = f0
        for jj, fv in ((1, f1), (2, f2), (3, f3), (4, f4)):
            if fv > best:
                best, j = fv, jj
        jm = min(max(j, 1), 3)
        fa = (f0, f1, f2, f3, f4)[jm - 1]
        fm = (f0, f1, f2, f3, f4)[jm]
        fb = (f0, f1, f2, f3, f4)[jm + 1]
        curv = fa - 2.0 * fm + fb
        if curv < 0.0:
            u = 0.5 * (fa - fb) / curv          # the vertex, in sample spacings from the middle one
            peak = fm - 0.125 * (fa - fb) * (fa - fb) / curv
            x = 0.25 * (jm + u)
            if peak >= 0.0 and 0.0 < x < 1.0:
                gq = _g_at(x, hh, t0, y0, k, yq, dyq, auxq, lvl, lp, P, c, atm, aero_full, aero_nose)
                nr += 1
                if d_sw * gq >= 0:
                    return gq, x * hh, nr
    return g1, hb, nr


@njit(_nrt=False, **JIT)
def locate(which, t0, y0, hb, g0, g1, k, kl, ytmp, ys, err, lp, P, c, atm, aero_full, aero_nose, aux):
    """Illinois iteration on the step length s in (0, hb]: the far end of the bracket (the event
    has happened at t0 + s) and the right-hand-side evaluations spent."""
    a = 0.0
    b = hb
    fa = g0
    fb = g1
    side = 0
    lvl = lp[L_LEVEL]
    ground = c[C_GROUND]
    need_qdot = which == R_PEAK_Q
    nr = 0
    for s in range(4):
        kl[0, s] = k[0, s]
    for _ in range(60):
        if b - a <= ROOT_TOL_S:
            break
        if fb != fa:
            s = b - fb * (b - a) / (fb - fa)
        else:
            s = 0.5 * (a + b)
        if s <= a or s >= b or not (s == s):
            s = 0.5 * (a + b)
        dp_step(t0, y0, s, kl, ytmp, ys, err, lp, P, c, atm, aero_full, aero_nose, aux, need_qdot)
        nr += 6
        fs = event_g(which, ys, aux, lvl, ground)
        if fs == 0.0:
            a = s
            b = s
            break
        left = (fs > 0) == (fa > 0) and (fs < 0) == (fa < 0)
        if left:
            a, fa = s, fs
            if side == 1:
                fb *= 0.5
            side = 1
        else:
            b, fb = s, fs
            if side == -1:
                fa *= 0.5
            side = -1
    return b, nr
