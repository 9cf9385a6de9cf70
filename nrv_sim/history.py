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
- :class:`Tabulated`     a time-tabulated history from a CSV file (``t_s,ca`` absolute,
                         linear in t, clipped to the bounds; or ``t_s,ca_fraction``).
"""
from __future__ import annotations

import csv
import hashlib
import math
from pathlib import Path

import numpy as np

from .errors import InputError

MIN, NOM, MAX = 0, 1, 2
CODES = {"min": MIN, "nominal": NOM, "nom": NOM, "max": MAX}
CODE_NAMES = {MIN: "min", NOM: "nominal", MAX: "max"}


def _select(code, cmin, cnom, cmax):
    return np.where(code == MIN, cmin, np.where(code == MAX, cmax, cnom))


class History:
    """Base class. ``ca(t, lanes, separated, cmin, cnom, cmax)`` gives C_A for
    the active lanes (index array ``lanes``); ``separated`` is a bool array."""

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


class Tabulated(History):
    """A C_A history tabulated in time (same for every lane), linear in t,
    held constant outside the table. ``absolute`` values are clipped into the
    state-dependent bounds (the flight summary reports how much time was clipped);
    fractions (0..1) place C_A between the bounds."""

    def __init__(self, t_s, values, absolute=True, source="", sha256=""):
        self.t = np.asarray(t_s, float)
        self.v = np.asarray(values, float)
        self.absolute = absolute
        self.source, self.sha256 = source, sha256

    def ca(self, t, lanes, separated, cmin, cnom, cmax):
        v = np.interp(t, self.t, self.v)
        if self.absolute:
            return np.clip(v, cmin, cmax)
        return cmin + (cmax - cmin) * v

    def raw(self, t):
        return np.interp(t, self.t, self.v)

    def describe(self):
        return {"kind": "tabulated", "file": self.source, "sha256": self.sha256,
                "column": "ca" if self.absolute else "ca_fraction"}


def load_tabulated(path) -> Tabulated:
    """CSV with a header row ``t_s,ca`` or ``t_s,ca_fraction`` (comment lines '#')."""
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
    ts, vs = [], []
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
    if len(ts) < 1:
        raise InputError(path, "rows", 0, "no data rows")
    if np.any(np.diff(ts) <= 0):
        i = int(np.nonzero(np.diff(ts) <= 0)[0][0]) + 1
        raise InputError(path, "t_s", ts[i], f"times not strictly increasing at data row {i + 1}")
    return Tabulated(ts, vs, absolute=head[1] == "ca", source=str(path), sha256=hashlib.sha256(raw).hexdigest())
