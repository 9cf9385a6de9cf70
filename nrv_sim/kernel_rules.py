"""C_A rules as data for the compiled kernel (:mod:`nrv_sim.kernel`).

:func:`encode` turns a :mod:`nrv_sim.history` object into three arrays: a kind and an offset per
lane into one flat float64 parameter array. Lanes that share parameters share one block (a
tabulated history is stored once, whatever the number of lanes). The layouts, per kind:

- ``K_BOUNDS`` (:class:`BoundSelect`): ``[code before, code after]`` (0 min, 1 nominal, 2 max);
- ``K_SIN2`` (:class:`Sin2Poly`): ``[nb, a_0 .. a_nb-1, na, a_0 .. a_na-1]`` lowest order first;
- ``K_PWF`` (:class:`PiecewiseFraction`): ``[k, edge_0 .. edge_k, f_0 .. f_k-1]``;
- ``K_TAB`` (:class:`Tabulated`): ``[n, absolute, t_0 .. t_n-1, v_0 .. v_n-1]``;
- ``K_PHASE`` (:class:`PhaseFraction`, :class:`RideThreshold`): ``[armed_ref, sep_ref, margin_g,
  until_s, pre, armed, sep]`` with each segment ``[k, switch_0 .. switch_k-1, f_0 .. f_k]``;
  armed_ref 0 = since arming, 1 = absolute; sep_ref 0 = since separation, 1 = since arming,
  2 = absolute; margin nan = no riding.
- ``K_BANG`` (bang-bang on the bounds with absolute switch times, e.g.
  ``nrv_design.history_ext.BangBang``): ``[kb, sb_0 .. sb_kb-1, cb_0 .. cb_kb, ka, sa.., ca..]``;
- :class:`LaneBlocks` concatenates the encodings of its blocks.

A history class defined elsewhere gives itself an encoding with a method
``kernel_encode(self, n, enc)`` defined on the class itself (not inherited), returning
``(kinds int64[n], offsets int64[n])`` built with ``enc.add(block) -> offset`` and
``enc.lanes(sub_history, m) -> (kinds, offsets)`` (see ``nrv_design.history_ext``).

Any other history (a user's own class, a subclass that changes ``ca``) has no encoding:
:func:`encode` returns ``None`` and :class:`nrv_sim.batch.Flight` flies it on its slower Python
path (documented in docs/kernel.md).
"""
from __future__ import annotations

import numpy as np

from .history import BoundSelect, LaneBlocks, PhaseFraction, PiecewiseFraction, RideThreshold, Sin2Poly, Tabulated
from .kernel import K_BANG, K_BOUNDS, K_PHASE, K_PWF, K_SIN2, K_TAB  # noqa: F401 - K_BANG for kernel_encode users

_ARMED_REF = {"arm": 0.0, "start": 1.0}
#: every (before, after) pair of bound codes (0 min, 1 nominal, 2 max), pair k = 3 * before + after
_BOUND_PAIRS = np.array([(b, a) for b in (0.0, 1.0, 2.0) for a in (0.0, 1.0, 2.0)]).ravel()
_SEP_REF = {"sep": 0.0, "arm": 1.0, "start": 2.0}
#: the kind array of one lane of bound codes (copied per flight: the Flight owns its arrays)
_ONE_BOUNDS_KIND = np.array([K_BOUNDS], np.int64)


class NoEncoding(Exception):
    """The history (or one of its parts) has no kernel encoding."""


class _Blocks:
    """Parameter blocks, deduplicated by content; ``lanes`` encodes a (sub-)history."""

    def __init__(self):
        self.parts: list[np.ndarray] = []
        self.size = 0
        self.seen: dict[bytes, int] = {}

    def add(self, block) -> int:
        b = np.ascontiguousarray(block, dtype=float)
        key = b.tobytes()
        off = self.seen.get(key)
        if off is None:
            off = self.size
            self.parts.append(b)
            self.size += b.size
            self.seen[key] = off
        return off

    def lanes(self, h, n):
        r = _encode_one(h, int(n), self)
        if r is None:
            raise NoEncoding(type(h).__name__)
        return r

    def array(self) -> np.ndarray:
        return np.concatenate(self.parts) if self.parts else np.zeros(1)


def _rows(a, n, name):
    a = np.atleast_2d(np.asarray(a, float))
    if a.shape[0] not in (1, n):
        raise ValueError(f"{name}: {a.shape[0]} rows for {n} lanes")
    return a


def _lane_row(a, i):
    return a[i] if a.shape[0] > 1 else a[0]


def _seg(sw, fr):
    return np.concatenate([[float(sw.size)], sw, fr])


def _encode_one(h, n, blocks: _Blocks):
    """(kind, offsets) of history h for n lanes, or None when h has no encoding."""
    t = type(h)
    kind_arr = None
    offs = np.empty(n, np.int64)
    if t is BoundSelect:
        kind_arr = K_BOUNDS
        b = np.broadcast_to(h.before, (n,)) if h.before.size == 1 and n != 1 else h.before
        a = np.broadcast_to(h.after, (n,)) if h.after.size == 1 and n != 1 else h.after
        if b.size != n or a.size != n:
            raise ValueError(f"BoundSelect: {b.size}/{a.size} codes for {n} lanes")
        if b.size == 1:             # one lane: its two codes judged as numbers
            lo, hi = min(int(b[0]), int(a[0])), max(int(b[0]), int(a[0]))
        elif b.size:
            lo, hi = min(int(b.min()), int(a.min())), max(int(b.max()), int(a.max()))
        if b.size and 0 <= lo and hi <= 2:
            # the nine (before, after) pairs as one block, each lane at its pair: no block per lane
            # (the kernel reads the same two codes at the offset)
            offs[:] = blocks.add(_BOUND_PAIRS) + 2 * (3 * b.astype(np.int64) + a.astype(np.int64))
        else:
            for i in range(n):
                offs[i] = blocks.add((float(b[i]), float(a[i])))
    elif t is Sin2Poly:
        kind_arr = K_SIN2
        cb, ca = _rows(h.cb, n, "Sin2Poly before"), _rows(h.ca_, n, "Sin2Poly after")
        for i in range(n):
            rb, ra = _lane_row(cb, i), _lane_row(ca, i)
            offs[i] = blocks.add(np.concatenate([[float(rb.size)], rb, [float(ra.size)], ra]))
    elif t is PiecewiseFraction:
        kind_arr = K_PWF
        fr = _rows(h.frac, n, "PiecewiseFraction")
        for i in range(n):
            offs[i] = blocks.add(np.concatenate([[float(fr.shape[1])], h.edges, _lane_row(fr, i)]))
    elif t is Tabulated:
        kind_arr = K_TAB
        offs[:] = blocks.add(np.concatenate([[float(h.t.size), 1.0 if h.absolute else 0.0], h.t, h.v]))
    elif t in (PhaseFraction, RideThreshold):
        kind_arr = K_PHASE
        if h.n not in (1, n):
            raise ValueError(f"PhaseFraction: {h.n} lanes for {n}")
        for i in range(n):
            j = i if h.n > 1 else 0
            head = [_ARMED_REF[h.armed_ref], _SEP_REF[h.sep_ref], float(h.margin[j]), float(h.until[j])]
            offs[i] = blocks.add(np.concatenate([head, _seg(h.pre[0][j], h.pre[1][j]),
                                                 _seg(h.armed[0][j], h.armed[1][j]),
                                                 _seg(h.sep[0][j], h.sep[1][j])]))
    elif t is LaneBlocks:
        if int(h.sizes.sum()) != n:
            raise ValueError(f"LaneBlocks: {int(h.sizes.sum())} lanes for {n}")
        kinds = np.empty(n, np.int64)
        for k, sub in enumerate(h.h):
            r = _encode_one(sub, int(h.sizes[k]), blocks)
            if r is None:
                return None
            a, b = int(h.off[k]), int(h.off[k + 1])
            kinds[a:b], offs[a:b] = r
        return kinds, offs
    else:
        own = type(h).__dict__.get("kernel_encode")
        if own is None:
            return None
        try:
            kinds, offs = own(h, n, blocks)
        except NoEncoding:
            return None
        return np.asarray(kinds, np.int64), np.asarray(offs, np.int64)
    return np.full(n, kind_arr, np.int64), offs


def encode(history, n: int):
    """(kind int64[n], offset int64[n], params float64[]) of ``history`` for n lanes, or None."""
    if type(history) is BoundSelect and n == 1 and history.before.size == 1 and history.after.size == 1:
        # one lane of bound codes (a lone flight's commonest rule): what the general path below gives
        # it, in numbers (the nine pairs as the one block, the lane at its pair)
        b, a = int(history.before[0]), int(history.after[0])
        if 0 <= min(b, a) and max(b, a) <= 2:
            return _ONE_BOUNDS_KIND.copy(), np.array([2 * (3 * b + a)], np.int64), _BOUND_PAIRS.copy()
    blocks = _Blocks()
    r = _encode_one(history, int(n), blocks)
    if r is None:
        return None
    return r[0], r[1], blocks.array()
