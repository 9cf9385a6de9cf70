"""The compiled flight kernel: per-lane Dormand-Prince 5(4) with exact events (numba).

One lane = one trajectory. :func:`advance` steps every selected lane, in parallel over the
lanes (``prange``: each lane is independent, so the result is the same bit for bit for any
number of threads), until the lane reaches something only Python may handle:

- its stop time ``t_stop`` (the caller's: timer deadlines and accelerometer samples, canopy
  line stretch and full open, output instants when they are time events, t_max, t_until);
- a located state event: the g-switch crossing of the timer's watch level (with the graze
  check inside a step), touchdown, peak dynamic pressure;
- a jump of A_x through the watch level at a C_A history breakpoint;
- a full output or record buffer.

What the kernel handles by itself: the step-size control, the C_A rule (compiled from
:mod:`nrv_sim.history` objects by :mod:`nrv_sim.kernel_rules` into numbers: a kind and an
offset per lane into one flat parameter array), its time breakpoints, the canopy filling law, the per-phase peak loads, the dense (interpolated) outputs and the recorded steps.

The physics is the paper's Eq. (1) (flat Earth, point mass, plus downrange), the tabulated
1962 standard atmosphere of :class:`nrv_sim.atmosphere.Atmosphere` (its node tables, read with
the same linear interpolation) and the aero tables of :mod:`nrv_sim.aero` (``np.interp``
semantics: linear between rows, held at the ends).

Nothing here imports rclpy or knows about timers: the timer protocol stays in
:mod:`nrv_timers.core`, called by :class:`nrv_sim.batch.Flight` between kernel calls.
"""
from __future__ import annotations

import math
import threading
import warnings

import numpy as np
from numba import njit, objmode, prange
from numba.core.errors import NumbaWarning

# the K_PY branch's object-mode block takes the GIL when a Python rule is called back; numba says
# so at compile time for every entry point. Python-rule flights step on the serial entry point;
# every other lane never enters the block and runs in parallel as before.
warnings.filterwarnings("ignore", message="Code running in object mode won't allow parallel execution",
                        category=NumbaWarning)

from .units import FT_M, G0_MPS2

# ---------------------------------------------------------------------------- codes
PH_FULL, PH_NOSE, PH_DROGUE, PH_MAIN, PH_LANDED = 0, 1, 2, 3, 4

#: why a lane came back from advance()
R_RUNNING, R_TIME, R_GSWITCH, R_TOUCHDOWN, R_PEAK_Q, R_JUMP, R_BUFFER, R_DONE, R_ERROR = range(9)
REASONS = ("running", "time", "gswitch", "touchdown", "peak_q", "jump", "buffer", "done", "error")

# history kinds (nrv_sim.kernel_rules writes them; K_PY: a rule only Python can express, called
# back per evaluation, see python_rule)
K_BOUNDS, K_SIN2, K_PWF, K_TAB, K_PHASE, K_BANG, K_PY = 0, 1, 2, 3, 4, 5, 6

# aux vector layout (one evaluation point)
A_Q, A_MACH, A_RE, A_AX, A_CA, A_CMIN, A_CNOM, A_CMAX, A_QDOT = range(9)
N_AUX = 9

# constants vector layout
(C_RTOL, C_MAX_STEP, C_ATOL0, C_ATOL1, C_ATOL2, C_ATOL3, C_G, C_GROUND, C_CDS_D, C_J_D, C_CDS_M, C_J_M, C_OUT_DT, C_OUT_INTERP, C_RECORD, C_T_UNTIL, C_ATM_FLOOR, C_ATM_S0, C_ATM_INV_STEP, C_ATM_TOP, C_ATM_ZMIN, C_GRAZE) = range(22)
N_CONST = 22

# output row layout: t, h, V, gamma, x, phase, then the aux vector
O_T, O_H, O_V, O_GAM, O_X, O_PHASE = range(6)
N_OUT = 6 + N_AUX

ROOT_TOL_S = 1e-10
TIME_TOL_S = 1e-12
NEVER = 1e300
R0_M = 6_356_766.0
Z_UPPER_M = 90_000.0
Z_SHIFT_M = 1_000.0

# Dormand-Prince 5(4)
C2, C3, C4, C5 = 1 / 5, 3 / 10, 4 / 5, 8 / 9
A21 = 1 / 5
A31, A32 = 3 / 40, 9 / 40
A41, A42, A43 = 44 / 45, -56 / 15, 32 / 9
A51, A52, A53, A54 = 19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729
A61, A62, A63, A64, A65 = 9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656
A71, A73, A74, A75, A76 = 35 / 384, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84
E1, E3, E4, E5, E6, E7 = 71 / 57600, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40

#: continuous extension (4th order, as scipy's RK45.P): y(t0 + x h) = y0 + h sum_i k_i sum_j P[i, j] x^(j+1)
DENSE_P = np.array([
    [1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432], [0.0, 0.0, 0.0, 0.0], [0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799], [0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072], [0.0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632], [0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844], [0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423], ])

JIT = dict(cache=True, nogil=True, error_model="numpy", fastmath=False)


# ---------------------------------------------------------------------------- tables
@njit(inline="always", **JIT)
def _interp(x, xp, fp):
    """np.interp for one value (xp increasing; held at the ends)."""
    n = xp.shape[0]
    if x <= xp[0]:
        return fp[0]
    if x >= xp[n - 1]:
        return fp[n - 1]
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    w = (x - xp[lo]) / (xp[hi] - xp[lo])
    return fp[lo] + (fp[hi] - fp[lo]) * w


@njit(inline="always", **JIT)
def _bounds3(x, tab):
    """(ca_min, ca_nom, ca_max) at abscissa x; tab rows: x, min, nom, max."""
    n = tab.shape[1]
    if x <= tab[0, 0]:
        return tab[1, 0], tab[2, 0], tab[3, 0]
    if x >= tab[0, n - 1]:
        return tab[1, n - 1], tab[2, n - 1], tab[3, n - 1]
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if tab[0, mid] <= x:
            lo = mid
        else:
            hi = mid
    w = (x - tab[0, lo]) / (tab[0, hi] - tab[0, lo])
    return (tab[1, lo] + (tab[1, hi] - tab[1, lo]) * w, tab[2, lo] + (tab[2, hi] - tab[2, lo]) * w, tab[3, lo] + (tab[3, hi] - tab[3, lo]) * w)


@njit(inline="always", **JIT)
def _atm_x(h, c):
    """Fractional node index of altitude h in the atmosphere table (nan out of range)."""
    z = max(h, c[C_ATM_FLOOR])
    if z < c[C_ATM_ZMIN] or z > c[C_ATM_TOP]:
        return math.nan
    if z < Z_UPPER_M:
        s = R0_M * z / (R0_M + z)
    else:
        s = z - Z_SHIFT_M
    return (s - c[C_ATM_S0]) * c[C_ATM_INV_STEP]


@njit(inline="always", **JIT)
def _atm(h, c, atm):
    """(density, speed of sound, viscosity) at altitude h; atm rows: rho, a, mu."""
    x = _atm_x(h, c)
    if not (x == x):
        return math.nan, math.nan, math.nan
    i = int(x)
    f = x - i
    return (atm[0, i] + (atm[0, i + 1] - atm[0, i]) * f, atm[1, i] + (atm[1, i + 1] - atm[1, i]) * f, atm[2, i] + (atm[2, i + 1] - atm[2, i]) * f)


@njit(inline="always", **JIT)
def _rho(h, c, atm):
    x = _atm_x(h, c)
    if not (x == x):
        return math.nan
    i = int(x)
    return atm[0, i] + (atm[0, i + 1] - atm[0, i]) * (x - i)


# ---------------------------------------------------------------------------- C_A rules
#: the Python rule of the flight being stepped in this thread (K_PY lanes): an object with
#: ``ca_one(lane, t, sep, cmin, cnom, cmax, h, V, gamma, q, mach, re, mass, area, chute, t_arm,
#: t_sep, level)`` and ``next_one(lane, t, sep, t_arm, t_sep, level)`` (nrv_sim.batch gives it)
_PY_RULE = threading.local()


class python_rule:
    """``with python_rule(obj):`` K_PY lanes stepped in this block call ``obj`` back (from the
    compiled code, through numba's object mode). Only the serial entry points may step them."""

    def __init__(self, obj):
        self.obj = obj

    def __enter__(self):
        self.prev = getattr(_PY_RULE, "obj", None)
        _PY_RULE.obj = self.obj
        return self

    def __exit__(self, *exc):
        _PY_RULE.obj = self.prev
        return False


def _py_ca(lane, t, sep, cmin, cnom, cmax, h, V, gam, q, mach, re_m, mass, area, chute, t_arm, t_sep, level):
    return float(_PY_RULE.obj.ca_one(lane, t, sep, cmin, cnom, cmax, h, V, gam, q, mach, re_m, mass, area, chute,
                                     t_arm, t_sep, level))


def _py_next(lane, t, sep, t_arm, t_sep, level):
    return float(_PY_RULE.obj.next_one(lane, t, sep, t_arm, t_sep, level))


@njit(inline="always", **JIT)
def _polyval(P, o, deg1, t):
    """P[o .. o + deg1) lowest order first."""
    v = 0.0
    for j in range(deg1 - 1, -1, -1):
        v = v * t + P[o + j]
    return v


@njit(inline="always", **JIT)
def _seg(P, o, tau):
    """Segment (k, sw[k], fr[k+1]) at P[o]: fraction at tau (right-continuous) and the size."""
    k = int(P[o])
    j = 0
    while j < k and P[o + 1 + j] <= tau:
        j += 1
    return P[o + 1 + k + j], 2 * k + 2


@njit(inline="always", **JIT)
def _seg_next(P, o, ref, t):
    """First switch time (absolute) of the segment at P[o] after t; and the size."""
    k = int(P[o])
    out = np.inf
    for j in range(k):
        s = P[o + 1 + j] + ref
        if s > t + 1e-12:
            out = s
            break
    return out, 2 * k + 2


@njit(inline="always", **JIT)
def _phase_segment(P, o, sep, t_arm, t_sep):
    """K_PHASE at P[o] (armed_ref, sep_ref, margin, until, then the pre / armed / sep segments):
    (offset of the active segment, its reference time, before arming?, margin, until)."""
    armed_ref, sep_ref, margin, until = P[o], P[o + 1], P[o + 2], P[o + 3]
    op = o + 4
    oa = op + 2 * int(P[op]) + 2
    os_ = oa + 2 * int(P[oa]) + 2
    if sep:
        return os_, (t_sep if sep_ref == 0.0 else (t_arm if sep_ref == 1.0 else 0.0)), False, margin, until
    if t_arm == t_arm:
        return oa, (t_arm if armed_ref == 0.0 else 0.0), False, margin, until
    return op, 0.0, True, margin, until


@njit(**JIT)
def rule_ca(kind, o, P, t, sep, t_arm, t_sep, cmin, cnom, cmax, q, mass, area, chute, level, h, V, gam, mach, re_m):
    """C_A of one lane's rule at one evaluation point (K_PY: ``o`` is the lane, the rule Python's)."""
    if kind == K_PY:
        with objmode(v="float64"):
            v = _py_ca(o, t, sep, cmin, cnom, cmax, h, V, gam, q, mach, re_m, mass, area, chute, t_arm, t_sep, level)
        return v
    if kind == K_BOUNDS:
        code = P[o + 1] if sep else P[o]
        if code == 0.0:
            return cmin
        if code == 2.0:
            return cmax
        return cnom
    if kind == K_SIN2:
        nb = int(P[o])
        if sep:
            oa = o + 1 + nb
            p = _polyval(P, oa + 1, int(P[oa]), t)
        else:
            p = _polyval(P, o + 1, nb, t)
        s = math.sin(p)
        return cmin + (cmax - cmin) * s * s
    if kind == K_PWF:
        k = int(P[o])
        # edges P[o+1 .. o+k+1], fractions P[o+k+2 .. o+2k+1]
        j = -1
        for e in range(k + 1):
            if P[o + 1 + e] <= t:
                j = e
            else:
                break
        if j < 0:
            j = 0
        if j > k - 1:
            j = k - 1
        return cmin + (cmax - cmin) * P[o + k + 2 + j]
    if kind == K_TAB:
        n = int(P[o])
        absolute = P[o + 1] != 0.0
        ot, ov = o + 2, o + 2 + n
        # right-continuous piecewise-linear with jumps: i = the last row with t_i <= t
        i = -1
        lo, hi = 0, n
        while lo < hi:
            mid = (lo + hi) >> 1
            if P[ot + mid] <= t:
                lo = mid + 1
            else:
                hi = mid
        i = lo - 1
        if i < 0:
            v = P[ov]
        elif i >= n - 1:
            v = P[ov + n - 1]
        else:
            w = (t - P[ot + i]) / (P[ot + i + 1] - P[ot + i])
            v = P[ov + i] + (P[ov + i + 1] - P[ov + i]) * w
        if absolute:
            return min(max(v, cmin), cmax)
        return cmin + (cmax - cmin) * v
    if kind == K_BANG:
        kb = int(P[o])
        if sep:
            o = o + 2 * kb + 2
        code, _ = _seg(P, o, t)
        if code == 0.0:
            return cmin
        if code == 2.0:
            return cmax
        return cnom
    # K_PHASE: the active segment (pre / armed / sep) and its reference time
    so, ref, pre, margin, until = _phase_segment(P, o, sep, t_arm, t_sep)
    f, _ = _seg(P, so, t - ref)
    if pre and margin == margin and t < until:
        lvl = level - margin
        ca_lvl = (lvl * G0_MPS2 * mass / q - chute) / area
        fr = (ca_lvl - cmin) / max(cmax - cmin, 1e-300)
        f = min(max(min(f, fr), 0.0), 1.0)
    return cmin + (cmax - cmin) * f


@njit(**JIT)
def rule_next(kind, o, P, t, sep, t_arm, t_sep, level):
    """The lane's next time breakpoint of its rule strictly after t (+1e-12 s), or inf."""
    if kind == K_PY:
        with objmode(v="float64"):
            v = _py_next(o, t, sep, t_arm, t_sep, level)
        return v
    if kind == K_PWF:
        k = int(P[o])
        for e in range(k + 1):
            if P[o + 1 + e] > t + 1e-12:
                return P[o + 1 + e]
        return np.inf
    if kind == K_TAB:
        n = int(P[o])
        ot = o + 2
        for j in range(1, n):
            if P[ot + j] == P[ot + j - 1] and P[ot + j] > t + 1e-12:
                return P[ot + j]
        return np.inf
    if kind == K_BANG:
        a, nb = _seg_next(P, o, 0.0, t)
        b, _ = _seg_next(P, o + nb, 0.0, t)
        return min(a, b)
    if kind != K_PHASE:
        return np.inf
    so, ref, pre, margin, until = _phase_segment(P, o, sep, t_arm, t_sep)
    out, _ = _seg_next(P, so, ref, t)
    if pre and margin == margin and until > t + 1e-12:
        out = min(out, until)
    return out


# ---------------------------------------------------------------------------- right-hand side
@njit(inline="always", **JIT)
def _lane(i, phase, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, t_arm, t_sep, level, hkind, hoff):
    """The lane's parameters as one tuple of scalars (constant between two kernel returns)."""
    return (float(phase[i]), mass[i], area[i], dscale[i], t_dls[i], t_dfill[i], t_mls[i], t_mfill[i], t_arm[i], t_sep[i], level[i], float(hkind[i]), float(hoff[i]))


# lane tuple fields
L_PHASE, L_MASS, L_AREA, L_DSCALE, L_TDLS, L_TDFILL, L_TMLS, L_TMFILL, L_TARM, L_TSEP, L_LEVEL, L_KIND, L_OFF = range(13)


@njit(**JIT)
def _rhs(t, h, V, gam, lp, P, c, atm, aero_full, aero_nose, dy, aux, need_qdot):
    """Derivatives into dy[0:4] and the auxiliary quantities into aux[0:N_AUX] for the lane lp."""
    rho0, a, mu = _atm(h, c, atm)
    rho = rho0 * lp[L_DSCALE]
    q = 0.5 * rho * V * V
    mach = V / a
    re_m = rho * V / mu
    sep = lp[L_PHASE] >= PH_NOSE
    if sep:
        cmin, cnom, cmax = _bounds3(mach, aero_nose)
    else:
        cmin, cnom, cmax = _bounds3(mach / math.sqrt(re_m * FT_M), aero_full)
    # canopy drag area: Knacke's filling-time law from line stretch
    chute = 0.0
    if t >= lp[L_TDLS]:
        if t < lp[L_TMLS]:
            chute = c[C_CDS_D] * min((t - lp[L_TDLS]) / lp[L_TDFILL], 1.0) ** c[C_J_D]
        else:
            chute = c[C_CDS_M] * min((t - lp[L_TMLS]) / lp[L_TMFILL], 1.0) ** c[C_J_M]
    m = lp[L_MASS]
    area = lp[L_AREA]
    ca = rule_ca(int(lp[L_KIND]), int(lp[L_OFF]), P, t, sep, lp[L_TARM], lp[L_TSEP], cmin, cnom, cmax, q, m, area, chute,
                 lp[L_LEVEL], h, V, gam, mach, re_m)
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
        r1 = _rho(max(h + 0.5, fl), c, atm)
        r0 = _rho(max(h - 0.5, fl), c, atm)
        dlnrho = (math.log(r1) - math.log(r0)) / 1.0
        aux[A_QDOT] = q * (dlnrho * dh + 2.0 * dV / V)
    else:
        aux[A_QDOT] = math.nan


@njit(**JIT)
def _dp_step(t0, y0, hh, k, ytmp, y1, err, lp, P, c, atm, aero_full, aero_nose, aux, need_qdot):
    """One Dormand-Prince step of length hh from (t0, y0) with k[0] = f(t0, y0) given: the stages
    into k[1..6], the 5th-order result into y1, the error estimate into err, aux at the end."""
    for s in range(4):
        ytmp[s] = y0[s] + hh * A21 * k[0, s]
    _rhs(t0 + C2 * hh, ytmp[0], ytmp[1], ytmp[2], lp, P, c, atm, aero_full, aero_nose, k[1], aux, False)
    for s in range(4):
        ytmp[s] = y0[s] + hh * (A31 * k[0, s] + A32 * k[1, s])
    _rhs(t0 + C3 * hh, ytmp[0], ytmp[1], ytmp[2], lp, P, c, atm, aero_full, aero_nose, k[2], aux, False)
    for s in range(4):
        ytmp[s] = y0[s] + hh * (A41 * k[0, s] + A42 * k[1, s] + A43 * k[2, s])
    _rhs(t0 + C4 * hh, ytmp[0], ytmp[1], ytmp[2], lp, P, c, atm, aero_full, aero_nose, k[3], aux, False)
    for s in range(4):
        ytmp[s] = y0[s] + hh * (A51 * k[0, s] + A52 * k[1, s] + A53 * k[2, s] + A54 * k[3, s])
    _rhs(t0 + C5 * hh, ytmp[0], ytmp[1], ytmp[2], lp, P, c, atm, aero_full, aero_nose, k[4], aux, False)
    for s in range(4):
        ytmp[s] = y0[s] + hh * (A61 * k[0, s] + A62 * k[1, s] + A63 * k[2, s] + A64 * k[3, s] + A65 * k[4, s])
    _rhs(t0 + hh, ytmp[0], ytmp[1], ytmp[2], lp, P, c, atm, aero_full, aero_nose, k[5], aux, False)
    for s in range(4):
        y1[s] = y0[s] + hh * (A71 * k[0, s] + A73 * k[2, s] + A74 * k[3, s] + A75 * k[4, s] + A76 * k[5, s])
    _rhs(t0 + hh, y1[0], y1[1], y1[2], lp, P, c, atm, aero_full, aero_nose, k[6], aux, need_qdot)
    for s in range(4):
        err[s] = hh * (E1 * k[0, s] + E3 * k[2, s] + E4 * k[3, s] + E5 * k[4, s] + E6 * k[5, s] + E7 * k[6, s])


@njit(inline="always", **JIT)
def _dense(y0, hh, k, x, yq):
    x2 = x * x
    x3 = x2 * x
    x4 = x3 * x
    for s in range(4):
        acc = 0.0
        for r in range(7):
            if r != 1:
                acc += k[r, s] * (DENSE_P[r, 0] * x + DENSE_P[r, 1] * x2 + DENSE_P[r, 2] * x3 + DENSE_P[r, 3] * x4)
        yq[s] = y0[s] + hh * acc


@njit(inline="always", **JIT)
def _crossed(g0, g1, d):
    return (d > 0 and g0 < 0 and g1 >= 0) or (d < 0 and g0 > 0 and g1 <= 0)


@njit(inline="always", **JIT)
def _event_g(which, y, aux, lvl, ground):
    if which == R_GSWITCH:
        return aux[A_AX] - lvl
    if which == R_TOUCHDOWN:
        return y[0] - ground
    return aux[A_QDOT]


# ---------------------------------------------------------------------------- the lane loop
@njit(**JIT)
def _advance_lane(i, t, y, h, k1, k1_ok, c_ax, c_qdot, phase, done, peak_found, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, fill_step, t_arm, t_sep, level, direc, t_stop, hkind, hoff, P, c, atm, aero_full, aero_nose, max_ax, max_ax_canopy, max_q, t_out, out_k, outbuf, out_n, recbuf, rec_n, n_steps, n_rhs):
    """Advance lane i until it must go back to Python; returns the reason (R_*)."""
    k = np.empty((7, 4))
    kl = np.empty((7, 4))
    ytmp = np.empty(4)
    y0 = np.empty(4)
    y1 = np.empty(4)
    ys = np.empty(4)
    yq = np.empty(4)
    err = np.empty(4)
    aux = np.empty(N_AUX)
    auxq = np.empty(N_AUX)
    dyq = np.empty(4)
    atol = (c[C_ATOL0], c[C_ATOL1], c[C_ATOL2], c[C_ATOL3])
    rtol = c[C_RTOL]
    ground = c[C_GROUND]
    out_dt = c[C_OUT_DT]
    interp = c[C_OUT_INTERP] != 0.0
    record = c[C_RECORD] != 0.0
    out_cap = outbuf.shape[1]
    rec_cap = recbuf.shape[1]
    t_until = c[C_T_UNTIL]
    lp = _lane(i, phase, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, t_arm, t_sep, level, hkind, hoff)
    while True:
        if done[i]:
            return R_DONE
        t0 = t[i]
        sep = phase[i] >= PH_NOSE
        t_ext = min(t_stop[i], t_until)
        t_bp = rule_next(hkind[i], hoff[i], P, t0, sep, t_arm[i], t_sep[i], level[i])
        tn = min(t_ext, t_bp)
        if tn - t0 <= TIME_TOL_S:
            if t_ext - t0 <= TIME_TOL_S:
                return R_TIME
            # a breakpoint of the rule: the step sequence restarts here; a jump of A_x through
            # the watch level at this instant is a crossing (the timer must hear of it)
            k1_ok[i] = False
            t[i] = t_bp if t_bp > t0 else t0
            if direc[i] != 0:
                for s in range(4):
                    y0[s] = y[s, i]
                _rhs(t[i] - 1e-9, y0[0], y0[1], y0[2], lp, P, c, atm, aero_full, aero_nose, dyq, auxq, False)
                axl = auxq[A_AX]
                _rhs(t[i], y0[0], y0[1], y0[2], lp, P, c, atm, aero_full, aero_nose, dyq, auxq, False)
                n_rhs[i] += 2
                if _crossed(axl - level[i], auxq[A_AX] - level[i], float(direc[i])):
                    return R_JUMP
            continue
        if interp and out_n[i] + 2 + int((min(h[i], c[C_MAX_STEP]) + TIME_TOL_S) / out_dt) >= out_cap:
            if out_n[i] > 0:
                return R_BUFFER
        if record and rec_n[i] + 2 >= rec_cap:
            return R_BUFFER
        hh = min(min(h[i], c[C_MAX_STEP]), tn - t0)
        hh = min(hh, fill_step[i])
        lands = hh >= tn - t0
        if lands:
            hh = tn - t0
        for s in range(4):
            y0[s] = y[s, i]
        need_qdot = phase[i] == PH_FULL and not peak_found[i]
        if not k1_ok[i]:
            _rhs(t0, y0[0], y0[1], y0[2], lp, P, c, atm, aero_full, aero_nose, dyq, auxq, need_qdot)
            n_rhs[i] += 1
            for s in range(4):
                k1[s, i] = dyq[s]
            k1_ok[i] = True
            c_ax[i] = auxq[A_AX]
            c_qdot[i] = auxq[A_QDOT]
            if not (auxq[A_Q] == auxq[A_Q]):
                return R_ERROR
        for s in range(4):
            k[0, s] = k1[s, i]
        _dp_step(t0, y0, hh, k, ytmp, y1, err, lp, P, c, atm, aero_full, aero_nose, aux, need_qdot)
        n_rhs[i] += 6
        n_steps[i] += 1
        acc = 0.0
        for s in range(4):
            sc = atol[s] + rtol * max(abs(y0[s]), abs(y1[s]))
            e = err[s] / sc
            acc += e * e
        en = math.sqrt(acc / 4.0)
        if not (en == en):
            return R_ERROR
        ok = en <= 1.0
        fac = 0.9 * (en if en > 0 else 1e-10) ** -0.2
        fac = min(max(fac, 0.2), 5.0)
        newh = hh * (fac if ok else min(fac, 0.9))
        if ok and lands:
            h[i] = max(newh, h[i])
        else:
            h[i] = newh
        if not ok:
            continue
        # ---------------------------------------------------------- state events over the step
        s_ev = np.inf
        which = 0
        d_sw = float(direc[i])
        if d_sw != 0.0:
            lvl = level[i]
            g0 = c_ax[i] - lvl
            g1 = aux[A_AX] - lvl
            hb = hh
            if d_sw * g0 < 0 and d_sw * g1 < 0 and min(abs(g0), abs(g1)) < c[C_GRAZE]:
                # a graze: sample the step's continuous extension at 1/4, 1/2, 3/4
                for xi in range(1, 4):
                    x = 0.25 * xi
                    _dense(y0, hh, k, x, yq)
                    _rhs(t0 + x * hh, yq[0], yq[1], yq[2], lp, P, c, atm, aero_full, aero_nose, dyq, auxq, False)
                    n_rhs[i] += 1
                    gq = auxq[A_AX] - lvl
                    if d_sw * gq >= 0:
                        g1 = gq
                        hb = x * hh
                        break
            if _crossed(g0, g1, d_sw):
                s_loc, nr = _locate(R_GSWITCH, t0, y0, hb, g0, g1, k, kl, ytmp, ys, err, lp, P, c, atm, aero_full,
                                    aero_nose, auxq)
                n_rhs[i] += nr
                if s_loc < s_ev:
                    s_ev, which = s_loc, R_GSWITCH
        g0 = y0[0] - ground
        g1 = y1[0] - ground
        if _crossed(g0, g1, -1.0):
            s_loc, nr = _locate(R_TOUCHDOWN, t0, y0, hh, g0, g1, k, kl, ytmp, ys, err, lp, P, c, atm, aero_full,
                                aero_nose, auxq)
            n_rhs[i] += nr
            if s_loc < s_ev:
                s_ev, which = s_loc, R_TOUCHDOWN
        if need_qdot:
            g0 = c_qdot[i]
            g1 = aux[A_QDOT]
            if _crossed(g0, g1, -1.0):
                s_loc, nr = _locate(R_PEAK_Q, t0, y0, hh, g0, g1, k, kl, ytmp, ys, err, lp, P, c, atm, aero_full,
                                    aero_nose, auxq)
                n_rhs[i] += nr
                if s_loc < s_ev:
                    s_ev, which = s_loc, R_PEAK_Q
        if which == 0:
            t1 = tn if lands else t0 + hh
            if interp:
                n_rhs[i] += _outputs(i, t0, t1, hh, y0, k, yq, dyq, auxq, lp, P, c, atm, aero_full, aero_nose, t_out, out_k, outbuf, out_n)
            t[i] = t1
            for s in range(4):
                y[s, i] = y1[s]
                k1[s, i] = k[6, s]
            c_ax[i] = aux[A_AX]
            c_qdot[i] = aux[A_QDOT]
            _after_step(i, t1, y1, aux, phase, mass, area, max_ax, max_ax_canopy, max_q, record, recbuf, rec_n)
            continue
        # the step to the event
        _dp_step(t0, y0, s_ev, kl, ytmp, ys, err, lp, P, c, atm, aero_full, aero_nose, aux, False)
        n_rhs[i] += 6
        if interp:
            n_rhs[i] += _outputs(i, t0, t0 + s_ev, s_ev, y0, kl, yq, dyq, auxq, lp, P, c, atm, aero_full, aero_nose, t_out, out_k, outbuf, out_n)
        t[i] = t0 + s_ev
        for s in range(4):
            y[s, i] = ys[s]
        k1_ok[i] = False
        _after_step(i, t[i], ys, aux, phase, mass, area, max_ax, max_ax_canopy, max_q, record, recbuf, rec_n)
        return which


@njit(**JIT)
def _locate(which, t0, y0, hb, g0, g1, k, kl, ytmp, ys, err, lp, P, c, atm, aero_full, aero_nose, aux):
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
        _dp_step(t0, y0, s, kl, ytmp, ys, err, lp, P, c, atm, aero_full, aero_nose, aux, need_qdot)
        nr += 6
        fs = _event_g(which, ys, aux, lvl, ground)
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


@njit(**JIT)
def _outputs(i, t0, t1, hh, y0, k, yq, dyq, auxq, lp, P, c, atm, aero_full, aero_nose, t_out, out_k, outbuf, out_n):
    """Outputs due in (t0, t1] from the step's continuous extension, in time order."""
    dt = c[C_OUT_DT]
    cap = outbuf.shape[1]
    nr = 0
    while t_out[i] <= t1 + TIME_TOL_S and out_n[i] < cap:
        tq = min(out_k[i] * dt, t1)
        x = (tq - t0) / hh if hh > 0 else 1.0
        _dense(y0, hh, k, x, yq)
        _rhs(tq, yq[0], yq[1], yq[2], lp, P, c, atm, aero_full, aero_nose, dyq, auxq, False)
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


@njit(**JIT)
def _after_step(i, t1, y1, aux, phase, mass, area, max_ax, max_ax_canopy, max_q, record, recbuf, rec_n):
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


@njit(parallel=True, **JIT)
def advance(idx, reason, t, y, h, k1, k1_ok, c_ax, c_qdot, phase, done, peak_found, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, fill_step, t_arm, t_sep, level, direc, t_stop, hkind, hoff, P, c, atm, aero_full, aero_nose, max_ax, max_ax_canopy, max_q, t_out, out_k, outbuf, out_n, recbuf, rec_n, n_steps, n_rhs):
    """Advance the lanes ``idx`` (in parallel) until each must go back to Python; ``reason[i]``
    says why (R_*)."""
    for j in prange(idx.shape[0]):
        i = idx[j]
        reason[i] = _advance_lane(i, t, y, h, k1, k1_ok, c_ax, c_qdot, phase, done, peak_found, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, fill_step, t_arm, t_sep, level, direc, t_stop, hkind, hoff, P, c, atm, aero_full, aero_nose, max_ax, max_ax_canopy, max_q, t_out, out_k, outbuf, out_n, recbuf, rec_n, n_steps, n_rhs)


@njit(**JIT)
def advance_serial(idx, reason, t, y, h, k1, k1_ok, c_ax, c_qdot, phase, done, peak_found, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, fill_step, t_arm, t_sep, level, direc, t_stop, hkind, hoff, P, c, atm, aero_full, aero_nose, max_ax, max_ax_canopy, max_q, t_out, out_k, outbuf, out_n, recbuf, rec_n, n_steps, n_rhs):
    """:func:`advance` on one thread (small batches: no thread start-up; the same result)."""
    for j in range(idx.shape[0]):
        i = idx[j]
        reason[i] = _advance_lane(i, t, y, h, k1, k1_ok, c_ax, c_qdot, phase, done, peak_found, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, fill_step, t_arm, t_sep, level, direc, t_stop, hkind, hoff, P, c, atm, aero_full, aero_nose, max_ax, max_ax_canopy, max_q, t_out, out_k, outbuf, out_n, recbuf, rec_n, n_steps, n_rhs)



@njit(**JIT)
def aux_at(idx, t_eval, y, phase, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, t_arm, t_sep, level, hkind, hoff, P, c, atm, aero_full, aero_nose, need_qdot, dy_out, out):
    """Derivatives and auxiliary quantities of lanes idx at (t_eval[j], y[:, j]) into dy_out[:, j]
    and out[j, :] (y holds the states of the lanes idx, in that order)."""
    dy = np.empty(4)
    aux = np.empty(N_AUX)
    for j in range(idx.shape[0]):
        lp = _lane(idx[j], phase, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, t_arm, t_sep, level, hkind, hoff)
        _rhs(t_eval[j], y[0, j], y[1, j], y[2, j], lp, P, c, atm, aero_full, aero_nose, dy, aux, need_qdot)
        for s in range(4):
            dy_out[s, j] = dy[s]
        for a in range(N_AUX):
            out[j, a] = aux[a]


#: the compiled entry points Python calls (kernel_warm compiles them; Flight notes a compilation)
DISPATCHERS = (advance, advance_serial, aux_at)

_CACHE_BROKEN: list = []


def call(entry, *args):
    """Call a compiled entry point; an unreadable cache (truncated or foreign files) is not an
    error: say so once on stderr, drop the cache of every kernel function and compile."""
    try:
        return entry(*args)
    except Exception as e:  # noqa: BLE001 - numba's cache loader raises whatever unpickling raises
        if _CACHE_BROKEN or not _is_cache_error(e):
            raise
        _CACHE_BROKEN.append(e)
        import sys
        from numba.core.caching import NullCache
        from numba.core.registry import CPUDispatcher
        print(f"nrv_sim: the flight kernel's cache ({entry.stats.cache_path}) is unreadable "
              f"({type(e).__name__}: {e}); compiling without it", file=sys.stderr)
        for v in globals().values():
            if isinstance(v, CPUDispatcher):
                v._cache = NullCache()
        return entry(*args)


def _is_cache_error(e) -> bool:
    import pickle
    tb = e.__traceback__
    while tb is not None:
        if tb.tb_frame.f_code.co_filename.endswith("caching.py"):
            return True
        tb = tb.tb_next
    return isinstance(e, (pickle.UnpicklingError, EOFError))
