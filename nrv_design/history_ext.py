"""Extra C_A history helpers: stacking several single-lane histories into one batch."""
from __future__ import annotations

import numpy as np

from nrv_sim.history import BoundSelect, History, PiecewiseFraction, Sin2Poly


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


def _sel(a, sel):
    return a[sel] if np.ndim(a) else a


def stack(histories):
    return histories[0] if len(histories) == 1 else Stacked(histories)
