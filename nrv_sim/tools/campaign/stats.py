"""Exactly mergeable statistics of a campaign (pure module: numpy + the standard library).

A chunk's statistics are integers (counts, fixed-bin histograms), exact minima and maxima, and
exact sums kept as Shewchuk partials (a short list of non-overlapping floats whose sum is the
exact real sum of the values). Merging is then associative and commutative *exactly*: any
number of workers, any chunk order and any retry give the same numbers bit for bit. The mean
and the standard deviation are computed once at the end from the exact sums (rational
arithmetic); the quantiles come from the histogram, to its bin width.
"""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

#: fixed histogram bins (lo, hi, width) per statistic, in the report's units
BINS = {"q_deploy_psf": (0.0, 20000.0, 0.5), "h_deploy_ft": (-20000.0, 200000.0, 2.0),
        "touchdown_fps": (0.0, 2000.0, 0.05)}
PERCENTILES = (0.135, 1, 50, 99, 99.865)


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion k/n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


def msum(partials: list, values) -> list:
    """Add ``values`` to the Shewchuk partials (exact; the recipe behind math.fsum)."""
    for x in values:
        x = float(x)
        i = 0
        for y in partials:
            if abs(x) < abs(y):
                x, y = y, x
            hi = x + y
            lo = y - (hi - x)
            if lo:
                partials[i] = lo
                i += 1
            x = hi
        partials[i:] = [x]
    return partials


def exact(partials) -> Fraction:
    return sum((Fraction(p) for p in partials), Fraction(0))


class Hist:
    """Statistics of one quantity: n, exact sums of v and v^2, min, max, fixed-bin counts."""

    def __init__(self, name: str):
        self.name = name
        self.lo, self.hi, self.w = BINS[name]
        self.nb = int(round((self.hi - self.lo) / self.w))
        self.counts = np.zeros(self.nb + 2, np.int64)   # [underflow, bins..., overflow]
        self.n = 0
        self.s1: list = []
        self.s2: list = []
        self.min = math.inf
        self.max = -math.inf

    def add(self, v) -> "Hist":
        v = np.asarray(v, float)
        v = v[np.isfinite(v)]
        if v.size == 0:
            return self
        self.n += int(v.size)
        msum(self.s1, np.sort(v).tolist())          # sorted: fewer partials; the result is exact anyway
        msum(self.s2, np.sort(v * v).tolist())
        self.min = min(self.min, float(v.min()))
        self.max = max(self.max, float(v.max()))
        k = np.floor((v - self.lo) / self.w).astype(np.int64) + 1
        np.add.at(self.counts, np.clip(k, 0, self.nb + 1), 1)
        return self

    def merge(self, o: "Hist") -> "Hist":
        self.n += o.n
        msum(self.s1, o.s1)
        msum(self.s2, o.s2)
        self.min, self.max = min(self.min, o.min), max(self.max, o.max)
        self.counts += o.counts
        return self

    def _order_stat(self, k: int, cum) -> float:
        """The k-th smallest value (0-based), to the bin width: its bin, evenly spaced inside it."""
        j = int(np.searchsorted(cum, k, side="right"))
        if j == 0:
            return self.min
        if j >= self.nb + 1:
            return self.max
        before = cum[j - 1]
        v = self.lo + (j - 1) * self.w + self.w * (k - before + 0.5) / self.counts[j]
        return float(min(max(v, self.min), self.max))

    def quantile(self, pct: float) -> float:
        """Percentile with numpy's 'linear' rule (rank (n-1) p between two order statistics), the
        order statistics located in the histogram: within one bin width of the exact value."""
        r = pct / 100.0 * (self.n - 1)
        k = int(math.floor(r))
        cum = np.cumsum(self.counts)
        a = self._order_stat(k, cum)
        if r == k or k + 1 >= self.n:
            return a
        return a + (r - k) * (self._order_stat(k + 1, cum) - a)

    def summary(self) -> dict:
        """The in-memory Monte Carlo's statistics dict (same keys)."""
        if self.n == 0:
            return {"n": 0}
        s1, s2 = exact(self.s1), exact(self.s2)
        mean = s1 / self.n
        var = (s2 - s1 * s1 / self.n) / (self.n - 1) if self.n > 1 else Fraction(0)
        p = [self.quantile(x) for x in PERCENTILES]
        return {"n": self.n, "mean": float(mean), "std": math.sqrt(max(float(var), 0.0)), "min": self.min,
                "p0.135": p[0], "p1": p[1], "median": p[2], "p99": p[3], "p99.865": p[4], "max": self.max,
                "quantile_bin_width": self.w}

    def to_dict(self) -> dict:
        nz = np.flatnonzero(self.counts)
        return {"name": self.name, "n": self.n, "s1": list(self.s1), "s2": list(self.s2), "min": self.min,
                "max": self.max, "bins": nz.tolist(), "counts": self.counts[nz].tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Hist":
        h = cls(d["name"])
        h.n, h.s1, h.s2, h.min, h.max = int(d["n"]), list(d["s1"]), list(d["s2"]), float(d["min"]), float(d["max"])
        h.counts[np.asarray(d["bins"], np.int64)] = np.asarray(d["counts"], np.int64)
        return h


class CampaignStats:
    """Everything a campaign reports, mergeable exactly; small (independent of N)."""

    def __init__(self, criteria: tuple, quantities: tuple):
        self.n = 0
        self.fail = {k: 0 for k in criteria}
        self.h = {q: Hist(q) for q in quantities}
        self.per_chunk: dict[int, tuple] = {}     # chunk index -> (n, fail counts...) for the convergence plot

    def add_chunk(self, index: int, n: int, fail: dict, values: dict) -> "CampaignStats":
        self.n += int(n)
        for k in self.fail:
            self.fail[k] += int(fail[k])
        for q, v in values.items():
            self.h[q].add(v)
        self.per_chunk[int(index)] = (int(n),) + tuple(int(fail[k]) for k in self.fail)
        return self

    def merge(self, o: "CampaignStats") -> "CampaignStats":
        if set(o.per_chunk) & set(self.per_chunk):
            raise ValueError("chunk merged twice: " + str(sorted(set(o.per_chunk) & set(self.per_chunk))[:5]))
        self.n += o.n
        for k in self.fail:
            self.fail[k] += o.fail[k]
        for q in self.h:
            self.h[q].merge(o.h[q])
        self.per_chunk.update(o.per_chunk)
        return self

    def convergence(self):
        """(flights flown, failures of each criterion) cumulated in chunk-index order."""
        idx = sorted(self.per_chunk)
        a = np.array([self.per_chunk[i] for i in idx], np.int64).reshape(len(idx), 1 + len(self.fail))
        return np.cumsum(a[:, 0]), {k: np.cumsum(a[:, 1 + j]) for j, k in enumerate(self.fail)}
