"""Table lookups of the right-hand side: ``np.interp`` for one value, the C_A bounds tables and
the atmosphere's node tables (:class:`nrv_sim.atmosphere.Atmosphere`, read with the same linear
interpolation)."""
from __future__ import annotations

import math

from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from ..units import FT_M
from .layout import C_ATM_FLOOR, C_ATM_INV_STEP, C_ATM_S0, C_ATM_TOP, C_ATM_ZMIN, C_KINK_STEPS, JIT, R0_M, Z_SHIFT_M, Z_UPPER_M
from .tableau import C2, C3, C4, C5


@njit(inline="always", **JIT)
def interp1(x, xp, fp):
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
def bounds3(x, tab):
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
def atm_index(h, c):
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
def atm_lookup(h, c, atm):
    """(density, speed of sound, viscosity) at altitude h; atm: a row per node, columns rho, a, mu
    (one lookup reads two neighbouring rows: 48 bytes, one or two cache lines)."""
    x = atm_index(h, c)
    if not (x == x):
        return math.nan, math.nan, math.nan
    i = int(x)
    f = x - i
    return (atm[i, 0] + (atm[i + 1, 0] - atm[i, 0]) * f, atm[i, 1] + (atm[i + 1, 1] - atm[i, 1]) * f, atm[i, 2] + (atm[i + 1, 2] - atm[i, 2]) * f)


@njit(inline="always", **JIT)
def density_at(h, c, atm):
    x = atm_index(h, c)
    if not (x == x):
        return math.nan
    i = int(x)
    return atm[i, 0] + (atm[i + 1, 0] - atm[i, 0]) * (x - i)


@intrinsic
def prefetch_row(typingctx, tab, i):
    """Ask the processor to fetch row i of the 2-D C-contiguous array tab into its caches
    (LLVM's ``llvm.prefetch``: read, high locality; a hint with no effect on any value)."""
    if not (isinstance(tab, types.Array) and tab.ndim == 2 and tab.layout == "C" and isinstance(i, types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        aryty, ity = signature.args
        ary = context.make_array(aryty)(context, builder, args[0])
        idx = context.cast(builder, args[1], ity, types.intp)
        ptr = cgutils.get_item_pointer2(context, builder, data=ary.data, shape=cgutils.unpack_tuple(builder, ary.shape),
                                        strides=cgutils.unpack_tuple(builder, ary.strides), layout=aryty.layout,
                                        inds=[idx, context.get_constant(types.intp, 0)], wraparound=False,
                                        boundscheck=False)
        i8p, i32 = ir.IntType(8).as_pointer(), ir.IntType(32)
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]),
                                            "llvm.prefetch.p0i8")
        builder.call(fn, [builder.bitcast(ptr, i8p), i32(0), i32(3), i32(1)])
        return context.get_dummy_value()

    return types.void(tab, i), codegen


#: the fractions of a Dormand-Prince step at which its stages evaluate the right-hand side (the
#: tableau's nodes; the last two stages both at the step's end)
STAGE_FRACS = (C2, C3, C4, C5, 1.0)


@njit(inline="always", **JIT)
def prefetch_stages(h0, dh, c, atm):
    """Fetch the atmosphere rows a step from altitude h0 will read (its stages at h0 + f dh, dh
    the step's first-order altitude change) before the right-hand sides need them, so that the
    cache misses of a flight's walk down the table overlap instead of stalling one by one. A hint:
    no value changes."""
    n = atm.shape[0]
    for f in STAGE_FRACS:
        x = atm_index(h0 + f * dh, c)
        if x == x:
            j = int(x)
            if j >= 0 and j < n - 1:
                prefetch_row(atm, j)
                prefetch_row(atm, j + 1)


@njit(inline="always", **JIT)
def _row_beyond(x, up, tab, kmin):
    """The abscissae of the next two rows of tab strictly beyond x, going up (or down), whose kink
    strength (row 4) is at least kmin; inf past the last one."""
    n = tab.shape[1]
    if up:
        if x < tab[0, 0]:
            j = 0
        else:
            lo, hi = 0, n
            while hi - lo > 1:           # the last row <= x
                mid = (lo + hi) >> 1
                if tab[0, mid] <= x:
                    lo = mid
                else:
                    hi = mid
            j = lo + 1
        while j < n and tab[4, j] < kmin:
            j += 1
        r1 = tab[0, j] if j < n else math.inf
        j += 1
        while j < n and tab[4, j] < kmin:
            j += 1
        r2 = tab[0, j] if j < n else math.inf
        return r1, r2
    if x > tab[0, n - 1]:
        j = n - 1
    else:
        lo, hi = -1, n - 1
        while hi - lo > 1:               # the first row >= x
            mid = (lo + hi) >> 1
            if tab[0, mid] >= x:
                hi = mid
            else:
                lo = mid
        j = hi - 1
    while j >= 0 and tab[4, j] < kmin:
        j -= 1
    r1 = tab[0, j] if j >= 0 else -math.inf
    j -= 1
    while j >= 0 and tab[4, j] < kmin:
        j -= 1
    r2 = tab[0, j] if j >= 0 else -math.inf
    return r1, r2


@njit(inline="always", **JIT)
def kink_times(h, V, dh, dV, sep, dscale, c, atm, aero_full, aero_nose):
    """The predicted times from now (a state h, V with rates dh, dV) at which the aero table's
    abscissa reaches its next two rows: the C_A bounds are piecewise linear in it, so their slope
    jumps there (a kink of the right-hand side). Linear in the abscissa's rate now (the
    atmosphere's node slopes give its altitude derivatives); inf when it does not move towards a
    row. The abscissa is the rhs's: the viscous parameter M / sqrt(Re' ft) for the full vehicle,
    the Mach number for the nose section."""
    xi = atm_index(h, c)
    if not (xi == xi):
        return math.inf, math.inf
    rho, a, mu = atm_lookup(h, c, atm)
    # d(table coordinate)/dh: geopotential below Z_UPPER_M (atm_index), held below the floor
    z = max(h, c[C_ATM_FLOOR])
    if h < c[C_ATM_FLOOR]:
        dsdz = 0.0
    elif z < Z_UPPER_M:
        g = R0_M / (R0_M + z)
        dsdz = g * g
    else:
        dsdz = 1.0
    i = int(xi)
    k = c[C_ATM_INV_STEP] * dsdz
    dlnrho = (atm[i + 1, 0] - atm[i, 0]) * k / rho
    dlna = (atm[i + 1, 1] - atm[i, 1]) * k / a
    dlnmu = (atm[i + 1, 2] - atm[i, 2]) * k / mu
    mach = V / a
    if sep:
        x = mach
        dlnx = dV / V - dlna * dh
        tab = aero_nose
    else:
        x = mach / math.sqrt(rho * dscale * V / mu * FT_M)
        dlnx = 0.5 * dV / V - dlna * dh - 0.5 * dlnrho * dh + 0.5 * dlnmu * dh
        tab = aero_full
    xdot = x * dlnx
    if not (xdot != 0.0 and xdot == xdot):
        return math.inf, math.inf
    r1, r2 = _row_beyond(x, xdot > 0.0, tab, c[C_KINK_STEPS])
    return (r1 - x) / xdot, (r2 - x) / xdot
