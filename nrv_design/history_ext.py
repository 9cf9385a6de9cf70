"""Extra C_A history helpers: stacking several single-lane histories into one batch (Stacked) and
bang-bang histories with switch times (BangBang)."""
from __future__ import annotations

import numpy as np

from nrv_sim.errors import InputError
from nrv_sim.history import (CODES, MAX, MIN, NOM, SPEC_BUILDERS, BoundSelect, History, LaneBlocks,  # noqa: F401
                              PiecewiseFraction, Sin2Poly, one_row, spec_code, spec_floats)


class Stacked(History):
    """Lane k uses histories[k] (each a one-lane history). Breakpoints: the union."""

    def __init__(self, histories):
        self.h = list(histories)

    def ca(self, t, lanes, separated, cmin, cnom, cmax):
        out = np.empty(np.shape(lanes))
        lanes = np.asarray(lanes)
        for k, hk in enumerate(self.h):
            sel = lanes == k
            if sel.any():
                z = np.zeros(int(sel.sum()), int)
                out[sel] = hk.ca(t[sel], z, separated[sel] if np.ndim(separated) else separated,
                                 _sel(cmin, sel), _sel(cnom, sel), _sel(cmax, sel))
        return out

    def next_breakpoint(self, t, lanes):
        out = np.full(np.shape(lanes), np.inf)
        lanes = np.asarray(lanes)
        for k, hk in enumerate(self.h):
            sel = lanes == k
            if sel.any():
                out[sel] = hk.next_breakpoint(t[sel], np.zeros(int(sel.sum()), int))
        return out

    def describe(self):
        return {"kind": "stacked", "lanes": [h.describe() for h in self.h]}

    def kernel_encode(self, n, enc):
        """Lane k = the encoding of histories[k] (nrv_sim.kernel_rules)."""
        if n != len(self.h):
            raise ValueError(f"Stacked: {len(self.h)} histories for {n} lanes")
        kinds, offs = np.empty(n, np.int64), np.empty(n, np.int64)
        for k, hk in enumerate(self.h):
            kk, oo = enc.lanes(hk, 1)
            kinds[k], offs[k] = kk[0], oo[0]
        return kinds, offs


def _sel(a, sel):
    return a[sel] if np.ndim(a) else a


def stack(histories):
    """One batched history, lane k = histories[k] (each a one-lane history). Rules that see the
    flight (``wants_context``) are dispatched by :class:`nrv_sim.history.LaneBlocks`, which hands
    each its lanes' context."""
    if len(histories) == 1:
        return histories[0]
    if any(getattr(h, "wants_context", False) for h in histories):
        return LaneBlocks(histories, [1] * len(histories))
    return Stacked(histories)


class BangBang(History):
    """Bang-bang C_A history with switch times, per lane.

    Before separation lane k sits on bound ``codes_before[k, j]`` (0 = C_A_min, 1 = nominal,
    2 = C_A_max, or "min"/"nominal"/"max") for t in [sw_before[k, j-1], sw_before[k, j]) (t in s
    since the start at 100 kft; sw_before[k, -1] = -inf, sw_before[k, K] = +inf); after separation
    the same with ``codes_after`` / ``sw_after``. Pad unused switch times with +inf.

    Every switch time is a time breakpoint (``next_breakpoint``): the integrator's steps end on it
    exactly. Separation and arming stay state / timer events of the flight; a switch that makes
    A_x jump through the arming level arms the g-switch at the switch instant (see
    ``nrv_sim.batch.Flight._check_jumps``)."""

    def __init__(self, codes_before, sw_before, codes_after, sw_after):
        def codes(c):
            c = np.atleast_2d(np.asarray(c, dtype=object))
            return np.vectorize(lambda x: CODES[x] if isinstance(x, str) else int(x), otypes=[np.int8])(c)

        self.cb, self.ca_ = codes(codes_before), codes(codes_after)
        self.sb = np.atleast_2d(np.asarray(sw_before, float)).reshape(self.cb.shape[0], self.cb.shape[1] - 1)
        self.sa = np.atleast_2d(np.asarray(sw_after, float)).reshape(self.ca_.shape[0], self.ca_.shape[1] - 1)
        if np.any(np.diff(self.sb, axis=1) < 0) or np.any(np.diff(self.sa, axis=1) < 0):
            raise ValueError("BangBang: switch times must be non-decreasing")
        self.n = max(self.cb.shape[0], self.ca_.shape[0], self.sb.shape[0], self.sa.shape[0])

    @staticmethod
    def _rows(a, lanes):
        return a[lanes] if a.shape[0] > 1 else np.broadcast_to(a[0], (len(lanes), a.shape[1]))

    def code(self, t, lanes, separated):
        lanes = np.asarray(lanes)
        t = np.broadcast_to(np.asarray(t, float), lanes.shape)
        out = np.empty(lanes.shape, np.int8)
        sep = np.broadcast_to(np.asarray(separated, bool), lanes.shape)
        for s, c, m in ((self.sb, self.cb, ~sep), (self.sa, self.ca_, sep)):
            if m.any():
                S, C = self._rows(s, lanes[m]), self._rows(c, lanes[m])
                j = (S <= t[m][:, None]).sum(axis=1)          # segments started so far
                out[m] = C[np.arange(j.size), j]
        return out

    def ca(self, t, lanes, separated, cmin, cnom, cmax):
        c = self.code(t, lanes, separated)
        return np.where(c == MIN, cmin, np.where(c == MAX, cmax, cnom))

    def next_breakpoint(self, t, lanes):
        lanes = np.asarray(lanes)
        t = np.asarray(t, float)
        S = np.concatenate([self._rows(self.sb, lanes), self._rows(self.sa, lanes)], axis=1)
        S = np.where(S > t[:, None] + 1e-12, S, np.inf)       # within the time tolerance = reached
        return S.min(axis=1) if S.shape[1] else np.full(lanes.shape, np.inf)

    def describe(self):
        names = {MIN: "min", NOM: "nominal", MAX: "max"}
        return {"kind": "bang_bang",
                "codes_before": [[names[int(x)] for x in r] for r in self.cb],
                "switch_before_s": self.sb.tolist(),
                "codes_after": [[names[int(x)] for x in r] for r in self.ca_],
                "switch_after_s": self.sa.tolist()}

    def kernel_encode(self, n, enc):
        """Per lane [kb, sb, cb, ka, sa, ca] (nrv_sim.kernel_rules K_BANG)."""
        from nrv_sim.kernel_rules import K_BANG  # lazy: keeps numba (the flight kernel) off start-up
        if self.n not in (1, n):
            raise ValueError(f"BangBang: {self.n} lanes for {n}")
        offs = np.empty(n, np.int64)
        row = lambda a, i: a[i] if a.shape[0] > 1 else a[0]  # noqa: E731
        for i in range(n):
            sb, cb, sa, ca = row(self.sb, i), row(self.cb, i), row(self.sa, i), row(self.ca_, i)
            offs[i] = enc.add(np.concatenate([[sb.size], sb, cb, [sa.size], sa, ca]).astype(float))
        return np.full(n, K_BANG, np.int64), offs

    def take(self, lanes):
        f = lambda a: a if a.shape[0] == 1 else a[lanes]  # noqa: E731
        return BangBang(f(self.cb), f(self.sb), f(self.ca_), f(self.sa))


def _spec_bang_bang(spec, where, name):
    """A one-lane bang-bang spec (nrv_sim.history.one_lane_spec of a BangBang) -> BangBang."""
    cb = [spec_code(where, f"{name}.codes_before", c) for c in one_row(spec.get("codes_before") or [])]
    ca = [spec_code(where, f"{name}.codes_after", c) for c in one_row(spec.get("codes_after") or [])]
    sb = spec_floats(where, f"{name}.switch_before_s", one_row(spec.get("switch_before_s")), n=len(cb) - 1,
                     nondecreasing=True)
    sa = spec_floats(where, f"{name}.switch_after_s", one_row(spec.get("switch_after_s")), n=len(ca) - 1,
                     nondecreasing=True)
    if not cb or not ca:
        raise InputError(where, name, "bang_bang", "codes_before and codes_after must not be empty")
    return BangBang([cb], sb[None, :], [ca], sa[None, :])


SPEC_BUILDERS["bang_bang"] = _spec_bang_bang
