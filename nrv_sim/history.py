"""C_A histories inside the state-dependent bounds [C_A_min, C_A_max].

The bounds depend on the state (Mach, Reynolds number), so a history is a rule
evaluated along the flight, not a fixed curve. Every history is vectorised over
lanes (one trajectory per lane) and may carry per-lane parameters.

Time convention: ``t`` is the time since the start of the trajectory (the state
at 100 kft, t = 0), in seconds, for every history below.

Histories:
- :class:`BoundSelect`   nominal, min or max before separation and after it
                         (the paper's four check cases); per-lane codes.
- :class:`Sin2Poly`      the paper's Eq. (2)-(5): C_A = C_min + (C_max - C_min) sin^2 p,
                         p a polynomial in t, one polynomial per segment (before /
                         after separation), any degree; per-lane coefficients.
- :class:`PiecewiseFraction` C_A = C_min + f (C_max - C_min), f in [0, 1] piecewise
                         constant in t on given edges (direct optimal-control method);
                         per-lane values.
- :class:`PhaseFraction` per-lane piecewise-constant fractions before arming (absolute switch
                         times), after arming (times since arming) and after separation (times
                         since separation); optionally riding the arming threshold before arming.
- :class:`RideThreshold` the riding rule: before arming the highest fraction with A_x <= the
                         g-switch level - margin, then per-lane schedules since arming / separation.
- :class:`LaneBlocks`    several batched histories in consecutive lane blocks of one batch.
- :class:`Tabulated`     a time-tabulated history from a CSV file (``t_s,ca`` absolute,
                         linear in t, clipped to the bounds; or ``t_s,ca_fraction``); two rows
                         with one t_s are a jump (a time breakpoint of the integrator).

Context-aware histories (class attribute ``wants_context = True``) are called as
``ca(t, lanes, separated, cmin, cnom, cmax, ctx)`` and ``next_breakpoint(t, lanes, ctx)`` with a
read-only :class:`RuleContext` (state, timer and phase events of the active lanes); every other
history keeps the old signature and is called exactly as before.
"""
from __future__ import annotations

import csv
import hashlib
import math
from pathlib import Path

import numpy as np

from .errors import InputError, short_repr
from .units import G0_MPS2

MIN, NOM, MAX = 0, 1, 2
CODES = {"min": MIN, "nominal": NOM, "nom": NOM, "max": MAX}
CODE_NAMES = {MIN: "min", NOM: "nominal", MAX: "max"}


def _select(code, cmin, cnom, cmax):
    return np.where(code == MIN, cmin, np.where(code == MAX, cmax, cnom))


class History:
    """Base class. ``ca(t, lanes, separated, cmin, cnom, cmax)`` gives C_A for
    the active lanes (index array ``lanes``); ``separated`` is a bool array.

    A subclass with ``wants_context = True`` is called ``ca(..., ctx)`` and
    ``next_breakpoint(t, lanes, ctx)`` with a :class:`RuleContext` (state and timer of the
    active lanes); the Flight calls every other history exactly as before."""

    wants_context = False

    #: time breakpoints where the history is discontinuous in t (integrator steps land on them)
    def next_breakpoint(self, t, lanes):
        return np.full(np.shape(lanes), np.inf)

    def describe(self) -> dict:
        raise NotImplementedError

    def take(self, lanes) -> "History":
        """The history restricted to ``lanes`` (renumbered 0..k-1)."""
        return self


class BoundSelect(History):
    def __init__(self, before, after, n=None):
        b = np.atleast_1d(np.asarray([CODES[x] if isinstance(x, str) else x for x in np.atleast_1d(before)], dtype=np.int8))
        a = np.atleast_1d(np.asarray([CODES[x] if isinstance(x, str) else x for x in np.atleast_1d(after)], dtype=np.int8))
        if n is not None:
            b = np.broadcast_to(b, (n,)).copy() if b.size == 1 else b
            a = np.broadcast_to(a, (n,)).copy() if a.size == 1 else a
        self.before, self.after = b, a

    def ca(self, t, lanes, separated, cmin, cnom, cmax):
        b = self.before[lanes] if self.before.size > 1 else self.before[0]
        a = self.after[lanes] if self.after.size > 1 else self.after[0]
        return _select(np.where(separated, a, b), cmin, cnom, cmax)

    def describe(self):
        if self.before.size == 1 and self.after.size == 1:
            return {"kind": "bounds", "before": CODE_NAMES[int(self.before[0])], "after": CODE_NAMES[int(self.after[0])]}
        return {"kind": "bounds", "before": [CODE_NAMES[int(c)] for c in self.before],
                "after": [CODE_NAMES[int(c)] for c in self.after]}

    def take(self, lanes):
        return BoundSelect(self.before if self.before.size == 1 else self.before[lanes],
                           self.after if self.after.size == 1 else self.after[lanes])


def _polyval(coef, t):
    """coef (m, q+1) lowest order first; t (m,)."""
    out = np.zeros_like(t)
    for j in range(coef.shape[1] - 1, -1, -1):
        out = out * t + coef[:, j]
    return out


class Sin2Poly(History):
    """Eq. (2): C_A = (C_max - C_min) sin^2 p + C_min, p = a0 + a1 t + a2 t^2 + ...
    before separation (Eq. 4) and p = a3 + a4 t + a5 t^2 + ... after (Eq. 5)."""

    def __init__(self, coef_before, coef_after):
        self.cb = np.atleast_2d(np.asarray(coef_before, dtype=float))
        self.ca_ = np.atleast_2d(np.asarray(coef_after, dtype=float))

    def _c(self, c, lanes):
        return c[lanes] if c.shape[0] > 1 else np.broadcast_to(c, (len(lanes), c.shape[1]))

    def p(self, t, lanes, separated):
        return np.where(separated, _polyval(self._c(self.ca_, lanes), t), _polyval(self._c(self.cb, lanes), t))

    def ca(self, t, lanes, separated, cmin, cnom, cmax):
        s = np.sin(self.p(t, lanes, separated))
        return cmin + (cmax - cmin) * s * s

    def describe(self):
        return {"kind": "sin2", "coef_before": self.cb.tolist(), "coef_after": self.ca_.tolist()}

    def take(self, lanes):
        return Sin2Poly(self.cb if self.cb.shape[0] == 1 else self.cb[lanes],
                        self.ca_ if self.ca_.shape[0] == 1 else self.ca_[lanes])


class PiecewiseFraction(History):
    """C_A = C_min + f (C_max - C_min), f piecewise constant in t on ``edges_s``
    (k+1 increasing edges, k values per lane); f = last value after the last edge
    and first value before the first."""

    def __init__(self, edges_s, frac):
        self.edges = np.asarray(edges_s, dtype=float)
        self.frac = np.atleast_2d(np.asarray(frac, dtype=float))
        if self.frac.shape[1] != self.edges.size - 1:
            raise ValueError("PiecewiseFraction: need len(edges) - 1 values per lane")

    def _k(self, t):
        return np.clip(np.searchsorted(self.edges, t, side="right") - 1, 0, self.frac.shape[1] - 1)

    def ca(self, t, lanes, separated, cmin, cnom, cmax):
        k = self._k(t)
        f = self.frac[lanes, k] if self.frac.shape[0] > 1 else self.frac[0, k]
        return cmin + (cmax - cmin) * f

    def next_breakpoint(self, t, lanes):
        # an edge within 1e-12 s of t counts as reached (the integrator's time tolerance)
        i = np.searchsorted(self.edges, np.asarray(t) + 1e-12, side="right")
        out = np.full(np.shape(t), np.inf)
        ok = i < self.edges.size
        out[ok] = self.edges[i[ok]]
        return out

    def describe(self):
        return {"kind": "piecewise_fraction", "edges_s": self.edges.tolist(),
                "frac": self.frac.tolist() if self.frac.shape[0] > 1 else self.frac[0].tolist()}

    def take(self, lanes):
        return PiecewiseFraction(self.edges, self.frac if self.frac.shape[0] == 1 else self.frac[lanes])


# --------------------------------------------------------------------------- state-feedback rules


class RuleContext:
    """Read-only view of the flight a context-aware history (``wants_context = True``) sees,
    arrays over the active lanes of one right-hand-side evaluation (SI units).

    State (at the evaluation point, e.g. an integrator stage): ``t_s``, ``altitude_m``,
    ``velocity_mps``, ``flight_path_angle_rad``, ``q_pa``, ``mach``, ``reynolds_per_m``,
    ``mass_kg``, ``area_m2`` (reference area of the current configuration), ``chute_cds_m2``
    (canopy drag area, 0 before the chute). Timer: ``armed`` (g-switch latched), ``t_arm_s``
    (nan until armed), ``separated``, ``t_sep_s`` (jettison instant, nan before), ``threshold_g``
    (the timer's setting) and ``watch_level_g`` (the TRUE axial acceleration at which the
    g-switch closes: setting + threshold offset - accelerometer bias; nan without a timer).

    For ``next_breakpoint(t, lanes, ctx)`` only the timer fields are filled (state fields None).

    A_x depends on C_A itself: ``ax_g(ca)`` is the axial load that a C_A would give at this
    state, ``ca_for_ax(ax_g)`` the C_A that puts A_x at a level."""

    __slots__ = ("t_s", "lanes", "altitude_m", "velocity_mps", "flight_path_angle_rad", "q_pa", "mach",
                 "reynolds_per_m", "mass_kg", "area_m2", "chute_cds_m2", "armed", "t_arm_s", "separated",
                 "t_sep_s", "threshold_g", "watch_level_g")

    def __init__(self, **kw):
        # the Flight passes copies (fancy-indexed) of its arrays: a rule cannot change the flight
        for k in self.__slots__:
            object.__setattr__(self, k, kw.pop(k, None))
        if kw:
            raise TypeError(f"RuleContext: unknown fields {sorted(kw)}")

    def __setattr__(self, k, v):
        raise AttributeError("RuleContext is read-only")

    def since_arm_s(self, t=None):
        """Time since arming (nan where not armed)."""
        t = self.t_s if t is None else t
        return np.where(self.armed, t - self.t_arm_s, np.nan)

    def since_sep_s(self, t=None):
        t = self.t_s if t is None else t
        return np.where(self.separated, t - self.t_sep_s, np.nan)

    def ax_g(self, ca):
        return self.q_pa * (self.area_m2 * ca + self.chute_cds_m2) / (self.mass_kg * G0_MPS2)

    def ca_for_ax(self, ax_g):
        return (ax_g * G0_MPS2 * self.mass_kg / self.q_pa - self.chute_cds_m2) / self.area_m2

    def take(self, sel):
        """The context of a subset of its lanes (boolean mask, index array or slice)."""
        out = object.__new__(RuleContext)
        for k in self.__slots__:
            v = getattr(self, k)
            object.__setattr__(out, k, v[sel] if isinstance(v, np.ndarray) and v.ndim == 1 else v)
        return out


def _full(x, shape, dtype):
    x = np.asarray(x, dtype)
    return x if x.shape == shape else np.full(shape, x) if x.ndim == 0 else np.broadcast_to(x, shape)


def _sched(spec, n, name):
    """(switch times (n, k), fractions (n, k+1)) from ``(switch_s, frac)``; switch times per lane
    non-decreasing, padded with +inf; ``None`` = no switches, fraction 0."""
    if spec is None:
        spec = ((), (0.0,))
    sw, fr = spec
    fr = np.atleast_2d(np.asarray(fr, float))
    k = fr.shape[1] - 1
    sw = np.asarray(sw, float)
    sw = sw.reshape(-1, k) if sw.size else np.zeros((1, k))
    m = max(n or 1, fr.shape[0], sw.shape[0])
    if fr.shape[0] not in (1, m) or sw.shape[0] not in (1, m):
        raise ValueError(f"PhaseFraction.{name}: lane counts differ")
    fr = np.broadcast_to(fr, (m, k + 1)).copy()
    sw = np.broadcast_to(sw, (m, k)).copy()
    with np.errstate(invalid="ignore"):
        bad = np.any(np.diff(sw, axis=1) < 0)
    if bad or np.any(np.isnan(sw)):
        raise ValueError(f"PhaseFraction.{name}: switch times must be non-decreasing (pad with inf)")
    if np.any(~np.isfinite(fr)) or np.any((fr < 0) | (fr > 1)):
        raise ValueError(f"PhaseFraction.{name}: fractions must be in [0, 1]")
    return sw, fr


def _seg_value(sw, fr, tau):
    """Fraction of the segment holding tau (right-continuous): rows of sw/fr per lane."""
    j = (sw <= tau[:, None]).sum(axis=1)
    return fr[np.arange(j.size), j]


class PhaseFraction(History):
    """Per-lane piecewise-constant band fractions in three phases of the flight, with switch
    times relative to the phase events; optionally riding the arming threshold before arming.

    C_A = C_A_min + f (C_A_max - C_A_min), f in [0, 1]:
      - before arming (``pre``): switch times in t since the start (absolute);
      - armed, before separation (``armed``): switch times in t - t_arm (``armed_ref="arm"``,
        default) or absolute (``"start"``);
      - after separation (``sep``): switch times in t - t_sep (``sep_ref="sep"``, default),
        t - t_arm (``"arm"``) or absolute (``"start"``).
    Each phase spec is ``(switch_s, frac)``: switch_s (n, k) non-decreasing (pad with inf),
    frac (n, k+1), or one row for all lanes.

    Riding (``ride_margin_g`` finite, per lane; nan = off): before arming and for
    t < ``ride_until_s``, f = min(f_pre, f_ride) where f_ride is the highest fraction with
    A_x <= watch_level - margin (computed from the state: ``RuleContext.ca_for_ax``), clipped to
    [0, 1]. The rule's A_x is exact at every evaluation point (integrator stages, the graze
    samples), so the g-switch cannot arm by numerical noise as long as margin >> roundoff
    (margins >= 1e-6 g are safe for the rule itself; a step table sampled from a riding flight
    needs the margin to cover its interpolation error, see nrv_design.certify). When even C_A_min
    gives A_x above the riding level, f = 0 and A_x crosses the level continuously: the switch
    arms there (the latest arming the band allows). After ``ride_until_s`` the pre schedule alone
    applies (a jump up there may arm the switch at that instant).

    Time breakpoints: every switch time (once its reference event has happened) and
    ``ride_until_s``; the phase events themselves are timer events of the flight."""

    wants_context = True

    def __init__(self, pre=None, armed=None, sep=None, *, ride_margin_g=np.nan, ride_until_s=np.inf,
                 armed_ref="arm", sep_ref="sep", n=None):
        if armed_ref not in ("arm", "start") or sep_ref not in ("sep", "arm", "start"):
            raise ValueError("PhaseFraction: armed_ref in (arm, start), sep_ref in (sep, arm, start)")
        pre, armed, sep = _sched(pre, n, "pre"), _sched(armed, n, "armed"), _sched(sep, n, "sep")
        margin = np.atleast_1d(np.asarray(ride_margin_g, float))
        until = np.atleast_1d(np.asarray(ride_until_s, float))
        self.n = max(pre[0].shape[0], armed[0].shape[0], sep[0].shape[0], margin.size, until.size)
        full = lambda a: np.broadcast_to(a, (self.n,) + a.shape[1:]).copy()  # noqa: E731
        self.pre = tuple(map(full, pre))
        self.armed = tuple(map(full, armed))
        self.sep = tuple(map(full, sep))
        self.margin, self.until = full(margin), full(until)
        self.armed_ref, self.sep_ref = armed_ref, sep_ref
        self._rides = bool(np.any(np.isfinite(self.margin)))

    def _tau(self, which, t, ctx, m):
        ref = "start" if which == "pre" else (self.armed_ref if which == "armed" else self.sep_ref)
        if ref == "arm":
            return t[m] - ctx.t_arm_s[m]
        if ref == "sep":
            return t[m] - ctx.t_sep_s[m]
        return t[m]

    def fraction(self, t, lanes, separated, cmin, cmax, ctx):
        lanes = np.asarray(lanes)
        t = _full(t, lanes.shape, float)
        sep = _full(separated, lanes.shape, bool)
        armed = ctx.armed & ~sep
        pre = ~(armed | sep)
        f = np.empty(lanes.shape)
        for m, which, (sw, fr) in ((pre, "pre", self.pre), (armed, "armed", self.armed), (sep, "sep", self.sep)):
            if not m.any():
                continue
            lm = lanes[m]
            if sw.shape[1] == 0:
                f[m] = fr[lm, 0]
                continue
            tau = self._tau(which, t, ctx, m)
            j = (sw[lm] <= tau[:, None]).sum(axis=1)
            f[m] = fr[lm, j]
        if self._rides:
            mg = self.margin[lanes]
            ride = pre & np.isfinite(mg) & (t < self.until[lanes])
            if ride.any():
                lvl = ctx.watch_level_g[ride] - mg[ride]
                ca_lvl = (lvl * G0_MPS2 * ctx.mass_kg[ride] / ctx.q_pa[ride] - ctx.chute_cds_m2[ride]) / ctx.area_m2[ride]
                lo, hi = cmin[ride], cmax[ride]
                fr_ride = (ca_lvl - lo) / np.maximum(hi - lo, 1e-300)
                f[ride] = np.clip(np.minimum(f[ride], fr_ride), 0.0, 1.0)
        return f

    def ca(self, t, lanes, separated, cmin, cnom, cmax, ctx=None):
        if ctx is None:
            raise ValueError("PhaseFraction needs the rule context (wants_context)")
        return cmin + (cmax - cmin) * self.fraction(t, lanes, separated, cmin, cmax, ctx)

    def next_breakpoint(self, t, lanes, ctx=None):
        lanes = np.asarray(lanes)
        t = _full(t, lanes.shape, float)
        out = np.full(lanes.shape, np.inf)
        if ctx is None:
            return out
        sep = np.asarray(ctx.separated, bool)
        armed = ctx.armed & ~sep
        pre = ~(armed | sep)
        for m, which, (sw, _) in ((pre, "pre", self.pre), (armed, "armed", self.armed), (sep, "sep", self.sep)):
            if sw.shape[1] == 0 or not m.any():
                continue
            ref = t[m] - self._tau(which, t, ctx, m)
            S = sw[lanes[m]] + ref[:, None]
            S = np.where(S > t[m][:, None] + 1e-12, S, np.inf)
            out[m] = np.minimum(out[m], S.min(axis=1))
        if self._rides:
            u = self.until[lanes]
            out = np.minimum(out, np.where(pre & np.isfinite(self.margin[lanes]) & (u > t + 1e-12), u, np.inf))
        return out

    def switch_times(self, lane, t_arm_s, t_sep_s):
        """Absolute times of the schedule switches of one lane given its flown t_arm / t_sep
        (only those inside their phase), plus ride_until (the step-table writer puts a jump
        at each; where f is continuous the jump is zero)."""
        out = [x for x in self.pre[0][lane] if x < t_arm_s]
        u = self.until[lane]
        if np.isfinite(self.margin[lane]) and u < t_arm_s:
            out.append(u)
        ref_a = t_arm_s if self.armed_ref == "arm" else 0.0
        out += [x + ref_a for x in self.armed[0][lane] if t_arm_s <= x + ref_a < t_sep_s]
        ref_s = {"sep": t_sep_s, "arm": t_arm_s, "start": 0.0}[self.sep_ref]
        out += [x + ref_s for x in self.sep[0][lane] if np.isfinite(x) and x + ref_s >= t_sep_s]
        return sorted(float(x) for x in out if np.isfinite(x))

    def describe(self):
        one = self.n == 1

        def sd(s):
            sw, fr = s
            return {"switch_s": sw[0].tolist() if one else sw.tolist(), "frac": fr[0].tolist() if one else fr.tolist()}
        d = {"kind": "phase_fraction", "pre": sd(self.pre), "armed": sd(self.armed), "sep": sd(self.sep),
             "armed_ref": self.armed_ref, "sep_ref": self.sep_ref}
        if self._rides:
            d["ride_margin_g"] = float(self.margin[0]) if one else self.margin.tolist()
            d["ride_until_s"] = float(self.until[0]) if one else self.until.tolist()
        return d

    def take(self, lanes):
        f = lambda a: a[lanes]  # noqa: E731
        return PhaseFraction((f(self.pre[0]), f(self.pre[1])), (f(self.armed[0]), f(self.armed[1])),
                             (f(self.sep[0]), f(self.sep[1])), ride_margin_g=f(self.margin),
                             ride_until_s=f(self.until), armed_ref=self.armed_ref, sep_ref=self.sep_ref)


#: default riding margin below the g-switch closing level [g]
RIDE_MARGIN_G = 1e-3


class RideThreshold(PhaseFraction):
    """The riding rule: before arming C_A as high as the band allows (capped by ``pre_cap``)
    while A_x <= watch_level - ``margin_g``; then the per-lane schedule ``armed`` (switch times
    since ARMING) and ``sep`` (since SEPARATION). See :class:`PhaseFraction` for the margin."""

    def __init__(self, armed=((), (0.0,)), sep=((), (1.0,)), *, margin_g=RIDE_MARGIN_G, pre_cap=1.0,
                 ride_until_s=np.inf, n=None):
        super().__init__(((), np.atleast_1d(np.asarray(pre_cap, float))[:, None]), armed, sep,
                         ride_margin_g=margin_g, ride_until_s=ride_until_s, n=n)

    def describe(self):
        d = super().describe()
        d["kind"] = "ride_threshold"
        return d


class LaneBlocks(History):
    """Consecutive blocks of lanes, each flown with its own (batched) history: lanes
    [off_k, off_k + n_k) use ``histories[k]`` with lanes renumbered from 0. Lets several
    history families share one batch."""

    def __init__(self, histories, sizes):
        self.h = list(histories)
        self.sizes = np.asarray(sizes, int)
        self.off = np.concatenate([[0], np.cumsum(self.sizes)])
        self.wants_context = any(getattr(h, "wants_context", False) for h in self.h)

    def _blocks(self, lanes):
        if lanes.size > 1 and np.any(lanes[1:] < lanes[:-1]):
            b = np.searchsorted(self.off, lanes, side="right") - 1
            for k in np.unique(b):
                sel = b == k
                yield k, sel, lanes[sel] - self.off[k]
            return
        # sorted lanes (the integrator's index arrays are): each block is a slice
        cut = np.searchsorted(lanes, self.off)
        for k in range(len(self.h)):
            a, b = cut[k], cut[k + 1]
            if b > a:
                sel = slice(a, b)
                yield k, sel, lanes[sel] - self.off[k]

    def ca(self, t, lanes, separated, cmin, cnom, cmax, ctx=None):
        lanes = np.asarray(lanes)
        out = np.empty(lanes.shape)
        sep = _full(separated, lanes.shape, bool)
        t = _full(t, lanes.shape, float)
        for k, sel, loc in self._blocks(lanes):
            h = self.h[k]
            args = (t[sel], loc, sep[sel], cmin[sel], cnom[sel], cmax[sel])
            out[sel] = h.ca(*args, ctx.take(sel)) if getattr(h, "wants_context", False) else h.ca(*args)
        return out

    def next_breakpoint(self, t, lanes, ctx=None):
        lanes = np.asarray(lanes)
        out = np.full(lanes.shape, np.inf)
        t = _full(t, lanes.shape, float)
        for k, sel, loc in self._blocks(lanes):
            h = self.h[k]
            out[sel] = (h.next_breakpoint(t[sel], loc, ctx.take(sel)) if getattr(h, "wants_context", False)
                        else h.next_breakpoint(t[sel], loc))
        return out

    def block_of(self, lane):
        k = int(np.searchsorted(self.off, lane, side="right") - 1)
        return k, int(lane - self.off[k])

    def describe(self):
        return {"kind": "lane_blocks", "sizes": self.sizes.tolist(), "blocks": [h.describe() for h in self.h]}


class Tabulated(History):
    """A C_A history tabulated in time (same for every lane), linear in t,
    held constant outside the table. ``absolute`` values are clipped into the
    state-dependent bounds (the flight summary reports how much time was clipped);
    fractions (0..1) place C_A between the bounds.

    Jumps (step tables): two consecutive rows with the same t_s are a jump at that
    instant (first row = the value just before, second = the value from t_s on; the
    history is right-continuous). Every jump time is a time breakpoint
    (``next_breakpoint``): the integrator's steps end on it exactly, so the jump is an
    event of the flight, not a ramp."""

    def __init__(self, t_s, values, absolute=True, source="", sha256=""):
        self.t = np.asarray(t_s, float)
        self.v = np.asarray(values, float)
        self.absolute = absolute
        self.source, self.sha256 = source, sha256
        d = np.diff(self.t)
        if np.any(d < 0):
            raise ValueError("Tabulated: times must be non-decreasing")
        if np.any((d[1:] == 0) & (d[:-1] == 0)):
            raise ValueError("Tabulated: at most two rows per time (a jump)")
        self.jumps = self.t[1:][d == 0]

    def _value(self, t):
        if self.jumps.size == 0:
            return np.interp(t, self.t, self.v)
        # right-continuous piecewise-linear with jumps: i = the last row with t_i <= t
        t = np.asarray(t, float)
        n = self.t.size
        i = np.searchsorted(self.t, t, side="right") - 1
        lo = np.clip(i, 0, n - 1)
        hi = np.clip(i + 1, 0, n - 1)
        t0, t1, v0, v1 = self.t[lo], self.t[hi], self.v[lo], self.v[hi]
        inside = (i >= 0) & (i < n - 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            w = np.where(inside, (t - t0) / np.where(inside, t1 - t0, 1.0), 0.0)
        out = np.where(inside, v0 + (v1 - v0) * w, v0)
        return np.where(i < 0, self.v[0], out)

    def ca(self, t, lanes, separated, cmin, cnom, cmax):
        v = self._value(t)
        if self.absolute:
            return np.clip(v, cmin, cmax)
        return cmin + (cmax - cmin) * v

    def raw(self, t):
        return self._value(t)

    def next_breakpoint(self, t, lanes):
        out = np.full(np.shape(lanes), np.inf)
        if self.jumps.size == 0:
            return out
        t = np.broadcast_to(np.asarray(t, float), np.shape(lanes))
        i = np.searchsorted(self.jumps, t + 1e-12, side="right")
        ok = i < self.jumps.size
        out[ok] = self.jumps[i[ok]]
        return out

    def describe(self):
        d = {"kind": "tabulated", "file": self.source, "sha256": self.sha256,
             "column": "ca" if self.absolute else "ca_fraction"}
        if self.jumps.size:
            d["jumps_s"] = self.jumps.tolist()
        return d


def load_tabulated(path) -> Tabulated:
    """CSV with a header row ``t_s,ca`` or ``t_s,ca_fraction`` (comment lines '#').

    Times must increase; two consecutive rows with the same t_s are a jump (step table:
    first row = value before the jump, second = after); three rows with one t_s are an error."""
    path = Path(path)
    try:
        raw = path.read_bytes()
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise InputError(path, None, None, "C_A history file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(path, None, None, f"cannot read C_A history ({e})") from None
    lines = [(i, l) for i, l in enumerate(text.splitlines(), 1) if l.strip() and not l.lstrip().startswith("#")]
    if not lines:
        raise InputError(path, None, None, "empty C_A history")
    head = [c.strip() for c in lines[0][1].split(",")]
    if len(head) != 2 or head[0] != "t_s" or head[1] not in ("ca", "ca_fraction"):
        raise InputError(path, "header", ",".join(head), "expected columns t_s,ca or t_s,ca_fraction")
    ts, vs, linenos = [], [], []
    for (lineno, line), row in zip(lines[1:], csv.reader([l for _, l in lines[1:]])):
        if len(row) != 2:
            raise InputError(f"{path}:{lineno}", "row", line, "expected 2 values")
        for name, s in zip(head, row):
            try:
                v = float(s)
            except ValueError:
                raise InputError(f"{path}:{lineno}", name, s.strip(), "not a number") from None
            if not math.isfinite(v):
                raise InputError(f"{path}:{lineno}", name, s.strip(), "not finite")
            if name == "t_s" and v < 0:
                raise InputError(f"{path}:{lineno}", name, v, "time must be >= 0 (seconds since the start at 100 kft)")
            if name == "ca" and not (0 < v <= 5):
                raise InputError(f"{path}:{lineno}", name, v, "axial force coefficient out of range (0, 5]")
            if name == "ca_fraction" and not (0 <= v <= 1):
                raise InputError(f"{path}:{lineno}", name, v, "fraction must be within [0, 1]")
        ts.append(float(row[0]))
        vs.append(float(row[1]))
        linenos.append(lineno)
    if len(ts) < 1:
        raise InputError(path, "rows", 0, "no data rows")
    d = np.diff(ts)
    if np.any(d < 0):
        i = int(np.nonzero(d < 0)[0][0]) + 1
        raise InputError(f"{path}:{linenos[i]}", "t_s", ts[i], f"times not strictly increasing at data row {i + 1}")
    if len(ts) > 2 and np.any((d[1:] == 0) & (d[:-1] == 0)):
        i = int(np.nonzero((d[1:] == 0) & (d[:-1] == 0))[0][0]) + 2
        raise InputError(f"{path}:{linenos[i]}", "t_s", ts[i],
                         f"times not strictly increasing at data row {i + 1}: three rows with one time "
                         "(a jump is two rows: the value before, then the value after)")
    if len(ts) > 1 and d[0] == 0 and ts[0] == 0.0:
        raise InputError(f"{path}:{linenos[1]}", "t_s", ts[1],
                         "times not strictly increasing at data row 2: a jump at t_s = 0 has no time before it")
    return Tabulated(ts, vs, absolute=head[1] == "ca", source=str(path), sha256=hashlib.sha256(raw).hexdigest())


# ----------------------------------------------------------------------------- one-lane specs
# A history spec is the describe() dict of a one-lane history with its rows flattened: what a
# flight specification (nrv_sim.spec), a design file's worst cases and a certification carry.
# history_from_spec rebuilds the history; a kind defined outside nrv_sim (nrv_design's bang-bang
# rule) registers its builder in SPEC_BUILDERS.

def spec_floats(where, name, v, n=None, lo=None, hi=None, nondecreasing=False):
    if not isinstance(v, list) or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v):
        raise InputError(where, name, short_repr(v), "expected a list of numbers")
    a = np.asarray(v, float)
    if not np.all(np.isfinite(a)) and not (name.rsplit(".", 1)[-1].startswith("switch")
                                           and np.all(np.isfinite(a) | (a == np.inf))):
        raise InputError(where, name, short_repr(v), "values must be finite")
    if n is not None and a.size != n:
        raise InputError(where, name, short_repr(v), f"expected {n} values, got {a.size}")
    if lo is not None and np.any(a < lo) or hi is not None and np.any(a > hi):
        raise InputError(where, name, short_repr(v), f"values must be within [{lo}, {hi}]")
    if nondecreasing and np.any(np.diff(a) < 0):
        raise InputError(where, name, short_repr(v), "values must be non-decreasing")
    return a


def spec_code(where, name, v):
    """A bound's name in a spec ('min', 'max' or 'nominal'), else a one-line InputError."""
    if v not in ("min", "max", "nominal"):
        raise InputError(where, name, v, "expected 'min', 'max' or 'nominal'")
    return v


def one_row(a):
    """A describe() list of rows -> the single row (specs are one lane)."""
    return a[0] if isinstance(a, list) and a and isinstance(a[0], list) else a


def one_lane_spec(history: History) -> dict:
    """The spec of a one-lane history for a file: rows flattened, and switch times padded with
    +inf (never reached) dropped together with the values that would follow them (JSON has no inf)."""
    spec = {k: one_row(v) for k, v in history.describe().items()}

    def strip(sw, vals):
        keep = [i for i, x in enumerate(sw) if math.isfinite(x)]
        return [sw[i] for i in keep], [vals[0]] + [vals[i + 1] for i in keep]
    for key in ("pre", "armed", "sep"):
        if isinstance(spec.get(key), dict):
            d = spec[key]
            sw, fr = strip(one_row(d["switch_s"]), one_row(d["frac"]))
            spec[key] = {"switch_s": sw, "frac": fr}
    for sw_k, c_k in (("switch_before_s", "codes_before"), ("switch_after_s", "codes_after")):
        if sw_k in spec:
            spec[sw_k], spec[c_k] = strip(spec[sw_k], spec[c_k])
    if isinstance(spec.get("ride_until_s"), float) and not math.isfinite(spec["ride_until_s"]):
        spec["ride_until_s"] = None
    return spec


def _spec_bounds(spec, where, name):
    return BoundSelect(spec_code(where, f"{name}.before", spec.get("before")),
                       spec_code(where, f"{name}.after", spec.get("after")))


def _spec_piecewise(spec, where, name):
    e = spec_floats(where, f"{name}.edges_s", spec.get("edges_s"), lo=0.0)
    if e.size < 2 or np.any(np.diff(e) <= 0):
        raise InputError(where, f"{name}.edges_s", short_repr(spec.get("edges_s")), "need >= 2 strictly increasing edges")
    f = spec_floats(where, f"{name}.frac", one_row(spec.get("frac")), n=e.size - 1, lo=0.0, hi=1.0)
    return PiecewiseFraction(e, f[None, :])


def _spec_phase(spec, where, name):
    def sched(key):
        d = spec.get(key)
        if not isinstance(d, dict):
            raise InputError(where, f"{name}.{key}", short_repr(d), "expected {switch_s, frac}")
        sw = spec_floats(where, f"{name}.{key}.switch_s", one_row(d.get("switch_s")), nondecreasing=True)
        fr = spec_floats(where, f"{name}.{key}.frac", one_row(d.get("frac")), n=sw.size + 1, lo=0.0, hi=1.0)
        return sw[None, :], fr[None, :]
    kw = {}
    if "ride_margin_g" in spec:
        m_ = spec["ride_margin_g"]
        if isinstance(m_, bool) or not isinstance(m_, (int, float)) or not 0 < m_ <= 1:
            raise InputError(where, f"{name}.ride_margin_g", m_, "must be a number in (0, 1] g")
        kw["ride_margin_g"] = float(m_)
        u_ = spec.get("ride_until_s", math.inf)
        u_ = math.inf if u_ is None else u_
        if isinstance(u_, bool) or not isinstance(u_, (int, float)) or not u_ > 0:
            raise InputError(where, f"{name}.ride_until_s", u_, "must be a number > 0 (or null: no limit)")
        kw["ride_until_s"] = float(u_)
    for key in ("armed_ref", "sep_ref"):
        if key in spec:
            kw[key] = spec[key]
    pre, armed, sep = sched("pre"), sched("armed"), sched("sep")
    if spec["kind"] == "ride_threshold":
        if pre[0].size or "ride_margin_g" not in kw or kw.get("armed_ref", "arm") != "arm" \
                or kw.get("sep_ref", "sep") != "sep":
            raise InputError(where, name, "ride_threshold", "a riding rule has no pre switch times, a ride_margin_g "
                                                            "and the references arm / sep")
        return RideThreshold(armed, sep, margin_g=kw["ride_margin_g"], pre_cap=pre[1][0, 0],
                             ride_until_s=kw.get("ride_until_s", np.inf))
    return PhaseFraction(pre, armed, sep, **kw)


def _spec_sin2(spec, where, name):
    b = spec_floats(where, f"{name}.coef_before", one_row(spec.get("coef_before")))
    a = spec_floats(where, f"{name}.coef_after", one_row(spec.get("coef_after")))
    return Sin2Poly(b[None, :], a[None, :])


def _spec_tabulated(spec, where, name):
    f, sha = spec.get("file"), spec.get("sha256")
    if not isinstance(f, str) or not f:
        raise InputError(where, f"{name}.file", short_repr(f), "expected the table's file name")
    h = load_tabulated(f)
    if h.sha256 != sha:
        raise InputError(where, f"{name}.sha256", short_repr(sha), f"does not match the file {f} now ({h.sha256[:12]})")
    if ("ca" if h.absolute else "ca_fraction") != spec.get("column"):
        raise InputError(where, f"{name}.column", short_repr(spec.get("column")), f"the file {f} has another column")
    return h


#: builders of history specs by kind: (spec, where, name) -> History; nrv_design adds its kinds
SPEC_BUILDERS = {"bounds": _spec_bounds, "piecewise_fraction": _spec_piecewise, "phase_fraction": _spec_phase,
                 "ride_threshold": _spec_phase, "sin2": _spec_sin2, "tabulated": _spec_tabulated}


def history_from_spec(spec, where="design file", name="history") -> History:
    """Rebuild a one-lane history from its spec; a malformed spec is a one-line InputError."""
    if not isinstance(spec, dict) or not isinstance(spec.get("kind"), str):
        raise InputError(where, name, short_repr(spec), "expected an object with a 'kind'")
    kind = spec["kind"]
    if kind not in SPEC_BUILDERS:
        raise InputError(where, f"{name}.kind", kind, f"unknown history kind (expected {', '.join(SPEC_BUILDERS)})")
    try:
        return SPEC_BUILDERS[kind](spec, where, name)
    except (TypeError, ValueError) as exc:       # shape errors inside the history classes
        raise InputError(where, name, kind, f"malformed history ({exc})") from None
