"""The C_A rules, evaluated from their data: a kind and an offset per lane into one flat parameter
array (written by :mod:`nrv_sim.kernel_rules`). ``K_PY`` lanes call a rule only Python can express
back through numba's object mode (:class:`python_rule`; the serial entry point only)."""
from __future__ import annotations

import math
import threading

import numpy as np
from numba import njit, objmode

from ..units import G0_MPS2
from .layout import JIT, K_BANG, K_BOUNDS, K_PHASE, K_PWF, K_PY, K_SIN2, K_TAB

# ---------------------------------------------------------------------------- the Python path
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


@njit(inline="always", **JIT)
def bounds_ca(P, o, sep, cmin, cnom, cmax):
    """K_BOUNDS at P[o] (the bound selected before and after the separation: 0 min, 1 nominal,
    2 max)."""
    code = P[o + 1] if sep else P[o]
    if code == 0.0:
        return cmin
    if code == 2.0:
        return cmax
    return cnom


@njit(**JIT)
def python_ca(o, t, sep, t_arm, t_sep, cmin, cnom, cmax, q, mass, area, chute, level, h, V, gam, mach, re_m):
    """K_PY: the C_A of lane ``o``'s rule, Python's (object mode: with numba's reference counting)."""
    with objmode(v="float64"):
        v = _py_ca(o, t, sep, cmin, cnom, cmax, h, V, gam, q, mach, re_m, mass, area, chute, t_arm, t_sep, level)
    return v


@njit(**JIT)
def python_next(o, t, sep, t_arm, t_sep, level):
    """K_PY: lane ``o``'s next breakpoint, Python's (object mode)."""
    with objmode(v="float64"):
        v = _py_next(o, t, sep, t_arm, t_sep, level)
    return v


#: rule_ca and rule_next without numba's reference counting (they allocate nothing; the arrays are
#: the caller's): see :func:`nrv_sim.kernel.lane.lane_loop`. The Python path is its own function
@njit(_nrt=False, **JIT)
def rule_ca(kind, o, P, t, sep, t_arm, t_sep, cmin, cnom, cmax, q, mass, area, chute, level, h, V, gam, mach, re_m):
    """C_A of one lane's rule at one evaluation point (K_PY: ``o`` is the lane, the rule Python's)."""
    if kind == K_PY:
        return python_ca(o, t, sep, t_arm, t_sep, cmin, cnom, cmax, q, mass, area, chute, level, h, V, gam, mach, re_m)
    if kind == K_BOUNDS:
        return bounds_ca(P, o, sep, cmin, cnom, cmax)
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


@njit(inline="always", **JIT)
def lane_ca(kind, o, P, t, sep, t_arm, t_sep, cmin, cnom, cmax, q, mass, area, chute, level, h, V, gam, mach, re_m):
    """:func:`rule_ca`, with the common kind (K_BOUNDS: the paper's cases and the optimiser's)
    inlined into the caller instead of a call (the right-hand side, seven times per step)."""
    if kind == K_BOUNDS:
        return bounds_ca(P, o, sep, cmin, cnom, cmax)
    return rule_ca(kind, o, P, t, sep, t_arm, t_sep, cmin, cnom, cmax, q, mass, area, chute, level, h, V, gam, mach, re_m)


@njit(inline="always", **JIT)
def next_breakpoint(kind, o, P, t, sep, t_arm, t_sep, level):
    """:func:`rule_next`, with the kinds that have no time breakpoint (K_BOUNDS, K_SIN2: smooth
    in time) answered without a call (the step loop asks at every step)."""
    if kind == K_BOUNDS or kind == K_SIN2:
        return np.inf
    return rule_next(kind, o, P, t, sep, t_arm, t_sep, level)


@njit(_nrt=False, **JIT)
def rule_next(kind, o, P, t, sep, t_arm, t_sep, level):
    """The lane's next time breakpoint of its rule strictly after t (+1e-12 s), or inf."""
    if kind == K_PY:
        return python_next(o, t, sep, t_arm, t_sep, level)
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
