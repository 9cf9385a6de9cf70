"""Worst-case search, independent of the optimiser: ``python -m nrv_design.certify``.

An adversary that the optimiser does not control: large batches of random admissible C_A
histories (every one inside the band [C_A_min, C_A_max]) from several families, flown as
vectorised batches, then a batched local refinement of the best few. Reports the most extreme
q at chute deployment found (max and min), the history that gives each (as data, and as a
step-table CSV that ``python -m nrv_sim fly --ca-history`` reproduces), trajectories and wall
time per phase.

Families (``FAMILIES``; t in s since the start at 100 kft, arming = the g-switch closing):
  pwc     piecewise-constant band fractions, 0-4 switches in each phase (before arming:
          absolute times dense around the arming window of the C_A_max / C_A_min flights;
          after arming: times since arming, dense near 0 and t_sep; after separation: times
          since separation, dense near 0 and t_cd), values a mix of bounds and interior;
  bang    bang-bang (fraction 0 / 1) with 1-4 switches over the flight, the same time laws;
  smooth  the paper's sin^2 of random polynomials (degree 1-3) before and after separation;
  ride    state feedback: before arming the highest fraction with A_x <= the g-switch level -
          margin (``nrv_sim.history.RideThreshold``), sometimes released earlier (a jump that
          may arm the switch), then random bang-bang schedules since arming / separation;
  corners (with ``corners``) every lane also draws a vertex of the uncertainty box (density,
          mass, V0, gamma0, clock drift, threshold offset; meaning as in nrv_design.outer), and
          the best candidates are re-flown at every vertex.

Refinement: batched compass search on the switch times and fractions of the best candidates of
each sense (all perturbations of all candidates are lanes of one batch per iteration; step
halved on failure). Deterministic for a seed (numpy default_rng). With a ``runner`` the sampled
histories fly in chunks, each a pure task (:func:`sample_chunk`), the same result on any runner
(:func:`run_sampling`; docs/campaigns.md).

The step table written for a worst case samples the flown fraction from the integrator's dense
output (2 ms) between the history's jumps, and writes every jump (arming, separation, schedule
switches) as two rows with one t_s; ``python -m nrv_sim fly --ca-history`` honours them as
events. A riding arc needs its margin (``RIDE_MARGIN_G`` = 1e-3 g by default) to cover the
table's interpolation error (~1e-6 in the fraction at 2 ms): the re-flown q is reported
beside the search's (``table_q_psf``, ``table_gap_psf``).
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from nrv_sim import units as u
from nrv_sim.designfile import jsonable
from nrv_sim.errors import InputError, run_cli
from nrv_sim.outputs import write_text
from nrv_sim.flight import code_version, fly_lanes
from nrv_sim.history import (BoundSelect, LaneBlocks, PhaseFraction, PiecewiseFraction, RIDE_MARGIN_G, Sin2Poly,
                             History)

from .core import SENSES, Design, Stats
from .history_ext import BangBang
from nrv_sim.hardware import HardwareModel
from nrv_sim.history import load_tabulated

SCHEMA = "nrv-certify/1"
FAMILIES = ("pwc", "bang", "smooth", "ride")
DEFAULT_SIZE = 800
#: candidates with more refinable coordinates than this are flown, not refined
MAX_REFINE_COORDS = 60
KP = KA = KS = 4                    # switch slots per phase in the sampled families
TABLE_DT_S = 0.002                  # dense-output sampling of a worst case's step table
ARM_LAG_S = 1e-5                    # a step table's jump at arming is written this long after it


# ----------------------------------------------------------------------------- candidates
@dataclass
class Candidate:
    """One admissible history of one lane: ``kind`` "pf" (PhaseFraction parameters), "sin2"
    (coefficients) or "fixed" (any History, evaluated but not refined); ``corner`` index."""
    kind: str
    family: str
    p: dict
    corner: int = 0
    q_pa: float = math.nan
    h_m: float = math.nan
    t_arm_s: float = math.nan
    t_sep_s: float = math.nan
    t_cd_s: float = math.nan
    order: int = -1                 # lane index among the sampled histories (-1: not sampled)

    @property
    def q_psf(self):
        return float(u.pa_to_psf(self.q_pa))

    def history(self) -> History:
        return build([self])

    def describe(self):
        return build([self]).describe()


def _pf_from_rows(rows):
    """One PhaseFraction for candidates with the same phase references (switch lists padded with
    +inf, fraction lists with their last value: the padding is never reached)."""
    P = [c.p for c in rows]

    def st(sw, fr):
        k = max(len(p[sw]) for p in P)
        S = np.full((len(P), k), np.inf)
        F = np.empty((len(P), k + 1))
        for i, p in enumerate(P):
            S[i, :len(p[sw])] = p[sw]
            F[i, :len(p[fr])] = p[fr]
            F[i, len(p[fr]):] = p[fr][-1]
        return S, F
    return PhaseFraction(st("pre_sw", "pre_f"), st("arm_sw", "arm_f"), st("sep_sw", "sep_f"),
                         ride_margin_g=np.array([p["margin"] for p in P]), ride_until_s=np.array([p["until"] for p in P]),
                         armed_ref=P[0]["armed_ref"], sep_ref=P[0]["sep_ref"])


def _shape_key(c):
    if c.kind == "pf":
        return ("pf", c.p["armed_ref"], c.p["sep_ref"])
    if c.kind == "sin2":
        return ("sin2", len(c.p["cb"]), len(c.p["ca"]))
    return ("fixed", id(c.p["history"]))


def build(cands) -> History:
    """One batched history for a list of candidates (lane i = cands[i]); consecutive candidates of
    one shape share a block."""
    blocks, sizes = [], []
    i = 0
    while i < len(cands):
        j = i
        key = _shape_key(cands[i])
        while j < len(cands) and _shape_key(cands[j]) == key:
            j += 1
        rows = cands[i:j]
        if key[0] == "pf":
            blocks.append(_pf_from_rows(rows))
        elif key[0] == "sin2":
            blocks.append(Sin2Poly(np.array([c.p["cb"] for c in rows]), np.array([c.p["ca"] for c in rows])))
        else:
            h = rows[0].p["history"]
            blocks.append(h if len(rows) == 1 else _Repeat(h))
        sizes.append(j - i)
        i = j
    return blocks[0] if len(blocks) == 1 else LaneBlocks(blocks, sizes)


class _Repeat(History):
    """A one-lane history on every lane of its block."""

    def __init__(self, h):
        self.h = h
        self.wants_context = bool(getattr(h, "wants_context", False))

    def ca(self, t, lanes, separated, cmin, cnom, cmax, ctx=None):
        z = np.zeros(np.shape(lanes), int)
        return self.h.ca(t, z, separated, cmin, cnom, cmax, *(() if ctx is None else (ctx,)))

    def next_breakpoint(self, t, lanes, ctx=None):
        z = np.zeros(np.shape(lanes), int)
        return self.h.next_breakpoint(t, z, *(() if ctx is None else (ctx,)))

    def describe(self):
        return self.h.describe()

    def kernel_encode(self, n, enc):
        k, o = enc.lanes(self.h, 1)
        return np.full(n, k[0], np.int64), np.full(n, o[0], np.int64)


def _strip(sw, f):
    """Drop +inf-padded switch times (and the unreachable fractions after them)."""
    sw = np.asarray(sw, float)
    k = int(np.isfinite(sw).sum())
    return sw[:k].tolist(), np.asarray(f, float)[:k + 1].tolist()


def pf_params(pre, arm, sep, margin=math.nan, until=math.inf, armed_ref="arm", sep_ref="sep"):
    ps, pf = _strip(*pre)
    as_, af = _strip(*arm)
    ss, sf = _strip(*sep)
    return {"pre_sw": ps, "pre_f": pf, "arm_sw": as_, "arm_f": af, "sep_sw": ss, "sep_f": sf,
            "margin": float(margin), "until": float(until), "armed_ref": armed_ref, "sep_ref": sep_ref}


def candidate_from_history(h: History, family="seed") -> Candidate:
    """A caller's history (one lane) as a candidate: PhaseFraction / RideThreshold, PiecewiseFraction
    and BangBang (bound codes min/max) become refinable "pf" candidates, Sin2Poly "sin2", anything
    else is flown as given ("fixed")."""
    if isinstance(h, PhaseFraction):
        g = lambda s: (s[0][0], s[1][0])  # noqa: E731
        return Candidate("pf", family, pf_params(g(h.pre), g(h.armed), g(h.sep), float(h.margin[0]), float(h.until[0]),
                                                 h.armed_ref, h.sep_ref))
    if isinstance(h, PiecewiseFraction) and h.frac.shape[0] == 1:
        s = (h.edges[1:-1], h.frac[0])
        return Candidate("pf", family, pf_params(s, s, s, armed_ref="start", sep_ref="start"))
    if isinstance(h, BangBang) and h.n == 1 and not (np.any(h.cb == 1) or np.any(h.ca_ == 1)):
        fb, fa = h.cb[0] / 2.0, h.ca_[0] / 2.0
        pre = (h.sb[0], fb)
        return Candidate("pf", family, pf_params(pre, pre, (h.sa[0], fa), armed_ref="start", sep_ref="start"))
    if isinstance(h, Sin2Poly) and h.cb.shape[0] == 1 and h.ca_.shape[0] == 1:
        return Candidate("sin2", family, {"cb": h.cb[0].tolist(), "ca": h.ca_[0].tolist()})
    return Candidate("fixed", family, {"history": h})


# ----------------------------------------------------------------------------- flying
@dataclass
class Problem:
    mission: object
    design: Design
    corners: list                      # list of corner dicts (outer.corners); [{}] = none
    rtol: float = 1e-7

    def corner(self, i):
        """Corner dict of index i; -1 = the nominal point (no dispersion)."""
        return {} if i < 0 else self.corners[i]


def fly_candidates(pb: Problem, cands, rtol=None, peak_q=False) -> None:
    """Fly the candidates as one batch to chute deployment; fills q/h/event times in place."""
    if not cands:
        return
    _fly_batch(pb, cands, rtol, peak_q)
    Stats.trajectories += len(cands)
    Stats.batches += 1


def _fly_batch(pb: Problem, cands, rtol=None, peak_q=False) -> None:
    """fly_candidates without the process-wide counters (``Stats``)."""
    # one block per history shape (stable order; the results go back to the candidate objects)
    cands = sorted(cands, key=lambda c: str(_shape_key(c)))
    n = len(cands)
    d, m = pb.design, pb.mission
    C = [pb.corner(c.corner) for c in cands]
    g0 = np.array([d.gamma0_deg + c.get("gamma0", 0.0) for c in C])
    ds = np.array([1.0 + c.get("density", 0.0) for c in C])
    ms = np.array([1.0 + c.get("mass", 0.0) for c in C])
    v0 = np.array([m.initial.velocity_mps + c.get("v0", 0.0) for c in C])
    if any(c.get("clock_ppm") or c.get("threshold_g") for c in C):
        hw = [HardwareModel(clock_drift_ppm=c.get("clock_ppm", 0.0), threshold_offset_g=c.get("threshold_g", 0.0))
              for c in C]
    else:
        hw = None
    r = fly_lanes(m, n, history=build(cands), gamma0_deg=g0, velocity0_mps=v0, density_scale=ds, mass_scale=ms,
                  threshold_g=d.threshold_g, t_sep_s=d.t_sep_s, t_cd_s=d.t_cd_s, hardware=hw, stop="chute",
                  rtol=pb.rtol if rtol is None else rtol, peak_q=peak_q)
    dep = r.state("chute_deploy")
    q, h = dep["q_pa"], dep["altitude_m"] - m.criteria.ground_altitude_m
    t_arm, t_sep, t_cd = r.t_s("armed"), r.t_s("separation"), r.t_s("chute_deploy")
    for i, c in enumerate(cands):
        c.q_pa, c.h_m = float(q[i]), float(h[i])
        c.t_arm_s, c.t_sep_s, c.t_cd_s = float(t_arm[i]), float(t_sep[i]), float(t_cd[i])


# ----------------------------------------------------------------------------- sampling
def _times_pre(rng, k, win):
    """k absolute switch times before arming: dense around the arming window [a, b]."""
    a, b = win
    r = rng.random(k)
    x = np.where(r < 0.6, rng.uniform(a - 0.6, b + 0.3, k),
                 np.where(r < 0.85, rng.normal(b, 0.4, k), rng.uniform(0.0, b + 0.5, k)))
    return np.sort(np.maximum(x, 0.0))


def _times_rel(rng, k, span):
    """k switch times in [0, span]: dense near 0 and near span."""
    r = rng.random(k)
    e = np.abs(rng.normal(0.0, 0.15 * span, k))
    x = np.where(r < 0.35, e, np.where(r < 0.6, span - e, rng.uniform(0.0, span, k)))
    return np.sort(np.clip(x, 0.0, span))


def _values(rng, k, p_bound):
    v = rng.random(k)
    b = rng.random(k) < p_bound
    return np.where(b, np.round(v), v)


def sample_family(rng, family, n, pb: Problem, win, corner_idx):
    d = pb.design
    out = []
    for i in range(n):
        ci = int(corner_idx[i])
        if family == "smooth":
            deg_b, deg_a = rng.integers(1, 4), rng.integers(1, 4)
            # p(tau) with tau = t / 10 s; coefficients of t: b_k / 10^k
            cb = rng.normal(0.0, 2.0, 4) * (np.arange(4) <= deg_b)
            ca = rng.normal(0.0, 2.0, 4) * (np.arange(4) <= deg_a)
            cb[0] = rng.uniform(0, math.pi)
            ca[0] = rng.uniform(0, math.pi)
            sc = 10.0 ** -np.arange(4)
            out.append(Candidate("sin2", family, {"cb": (cb * sc).tolist(), "ca": (ca * sc).tolist()}, ci))
            continue
        if family == "pwc":
            kp, ka, ks = rng.integers(0, KP + 1), rng.integers(0, KA + 1), rng.integers(0, KS + 1)
            pre = (_times_pre(rng, kp, win), _values(rng, kp + 1, 0.6))
            arm = (_times_rel(rng, ka, d.t_sep_s), _values(rng, ka + 1, 0.6))
            sep = (_times_rel(rng, ks, d.t_cd_s), _values(rng, ks + 1, 0.6))
            out.append(Candidate("pf", family, pf_params(pre, arm, sep), ci))
            continue
        if family == "bang":
            k = int(rng.integers(1, 5))
            ph = np.sort(rng.integers(0, 3, k))
            kp, ka, ks = (int((ph == j).sum()) for j in range(3))
            v = float(rng.integers(0, 2))
            seq = [v]
            for _ in range(k):
                v = 1.0 - v
                seq.append(v)
            fp, fa, fs = seq[:kp + 1], seq[kp:kp + ka + 1], seq[kp + ka:]
            pre = (_times_pre(rng, kp, win), fp)
            arm = (_times_rel(rng, ka, d.t_sep_s), fa)
            sep = (_times_rel(rng, ks, d.t_cd_s), fs)
            out.append(Candidate("pf", family, pf_params(pre, arm, sep), ci))
            continue
        # ride
        ka, ks = int(rng.integers(0, 4)), int(rng.integers(0, 3))
        v = float(rng.integers(0, 2))
        fa = [v]
        for _ in range(ka):
            v = 1.0 - v
            fa.append(v)
        fs = [v] if rng.random() < 0.5 else [1.0 - v]
        for _ in range(ks):
            fs.append(1.0 - fs[-1])
        cap = 1.0 if rng.random() < 0.8 else float(rng.uniform(0.5, 1.0))
        until = math.inf if rng.random() < 0.75 else float(rng.uniform(win[0] - 0.8, win[1] + 0.2))
        pre = ([], [cap])
        margin = RIDE_MARGIN_G * (1.0 if rng.random() < 0.7 else float(rng.uniform(1.0, 50.0)))
        arm = (_times_rel(rng, ka, d.t_sep_s), fa)
        sep = (_times_rel(rng, ks, d.t_cd_s), fs)
        out.append(Candidate("pf", family, pf_params(pre, arm, sep, margin, until), ci))
    return out


# ----------------------------------------------------------------------------- chunks of the sampling
#: sampled lanes per chunk (one batch each) unless the caller says otherwise
SAMPLE_CHUNK = 2000
SHARES = {"pwc": 0.3, "bang": 0.25, "smooth": 0.15, "ride": 0.3}


def family_counts(size: int) -> dict:
    """Sampled lanes per family (the lanes are numbered family after family, in FAMILIES order)."""
    counts = {f: max(1, int(round(size * SHARES[f]))) for f in FAMILIES}
    counts["pwc"] += size - sum(counts.values())
    return counts


def chunk_segments(size: int, chunk: int, k: int) -> list:
    """(family, lanes) of chunk k: the families its lane range [k chunk, (k + 1) chunk) crosses."""
    lo, hi = k * chunk, min(size, (k + 1) * chunk)
    out, a = [], 0
    for f, n in family_counts(size).items():
        s, e = max(a, lo), min(a + n, hi)
        if e > s:
            out.append((f, e - s))
        a += n
    return out


@dataclass
class SampleJob:
    """Everything one sampling chunk needs (sent to a worker): the chunk's candidates are a pure
    function of (problem, arming window, seed, index, size, chunk)."""
    pb: Problem
    win: tuple
    seed: int
    index: int
    size: int
    chunk: int
    keep: int                          # candidates kept per sense (besides the best of each family)
    senses: tuple

    def rng(self):
        """Chunk 0 draws from ``default_rng(seed)`` (a search of one chunk is the one-batch search of
        before), chunk k >= 1 from ``SeedSequence(seed, spawn_key=(k,))``."""
        return np.random.default_rng(self.seed if self.index == 0 else np.random.SeedSequence(self.seed, spawn_key=(self.index,)))


def draw_chunk(job: SampleJob) -> list:
    rng = job.rng()
    cands = []
    for f, n in chunk_segments(job.size, job.chunk, job.index):
        ci = rng.integers(0, len(job.pb.corners), n)
        cands += sample_family(rng, f, n, job.pb, job.win, ci)
    return cands


def sample_chunk(job: SampleJob) -> dict:
    """The task: draw and fly one chunk; its summary (small, independent of the chunk size)."""
    c0 = time.process_time()
    cands = draw_chunk(job)
    out = summarise(job.pb, cands, job.index * job.chunk, job.keep, job.senses)
    out["index"], out["cpu_s"] = job.index, time.process_time() - c0
    return out


def summarise(pb: Problem, cands: list, order0: int, keep: int, senses: tuple) -> dict:
    """Fly one batch of sampled candidates (lane numbers from order0); per family the q extremes
    and finite count (in Pa), and the candidates any later phase may select: the best ``keep``
    per sense and the best of each family per sense."""
    _fly_batch(pb, cands)
    for i, c in enumerate(cands):
        c.order = order0 + i
    fam = {}
    for f in FAMILIES:
        qs = np.array([c.q_pa for c in cands if c.family == f])
        qs = qs[np.isfinite(qs)]
        if qs.size:
            fam[f] = [float(qs.max()), float(qs.min()), int(qs.size)]
    return {"n": len(cands), "families": fam, "kept": select_kept(cands, keep, senses)}


def _val(sense, c) -> float:
    """What a sense judges a flown candidate by: q at deployment [Pa], or (hmin) its altitude [m]."""
    return c.h_m if sense == "hmin" else c.q_pa


def _rank(sense, within):
    """Finite candidates, best first; ties in the order of ``within`` (the stable sort of before)."""
    ok = [c for c in within if math.isfinite(_val(sense, c))]
    ok.sort(key=lambda c: -_val(sense, c) if sense == "max" else _val(sense, c))
    return ok


def select_kept(cands: list, keep: int, senses: tuple) -> list:
    """The candidates of ``cands`` (sorted by lane number) that are among the best ``keep`` of a
    sense or the best of their family: selecting again from the union of two such sets is the
    selection from the union of the originals, so chunks merge in any order."""
    cands = sorted(cands, key=lambda c: c.order)
    ids = set()
    for sn in senses:
        ids.update(c.order for c in _rank(sn, cands)[:keep])
        for f in FAMILIES:
            ids.update(c.order for c in _rank(sn, [c for c in cands if c.family == f])[:1])
    return [c for c in cands if c.order in ids]


class SampleMerge:
    """The client's side of the sampling: merged family extremes, kept candidates, counters."""

    def __init__(self, keep: int, senses: tuple):
        self.keep, self.senses = keep, senses
        self.fam: dict = {}
        self.kept: list = []
        self.n = self.batches = 0
        self.task_cpu_s = 0.0

    def add(self, part: dict) -> None:
        self.n += part["n"]
        self.batches += 1
        self.task_cpu_s += part.get("cpu_s", 0.0)
        for f, (hi, lo, k) in part["families"].items():
            o = self.fam.get(f)
            self.fam[f] = [hi, lo, k] if o is None else [max(o[0], hi), min(o[1], lo), o[2] + k]
        self.kept = select_kept(self.kept + part["kept"], self.keep, self.senses)


def run_sampling(pb: Problem, win, seed: int, size: int, chunk: int | None, keep: int, senses: tuple,
                 runner=None, progress=None) -> SampleMerge:
    """The sampling phase. ``runner`` None (the in-process library call, e.g. nrv_design.optimize):
    one random stream ``default_rng(seed)`` for all lanes, flown in batches of SAMPLE_CHUNK, as
    before. A runner (nrv_sim.tools.campaign.runner: in-process, embedded LocalCluster or an existing
    Dask cluster): chunks of ``chunk`` lanes, each a pure task (:func:`sample_chunk`); any runner
    and any order give the same result bit for bit. Both are the same for size <= chunk."""
    merged = SampleMerge(keep, senses)
    chunk = int(chunk or SAMPLE_CHUNK)
    if runner is None:
        rng = np.random.default_rng(seed)
        cands = []
        for f, n in family_counts(size).items():
            ci = rng.integers(0, len(pb.corners), n)
            cands += sample_family(rng, f, n, pb, win, ci)
        for i in range(0, len(cands), SAMPLE_CHUNK):
            merged.add(summarise(pb, cands[i:i + SAMPLE_CHUNK], i, keep, senses))
        return merged
    jobs = [SampleJob(pb, tuple(win), int(seed), k, size, chunk, keep, senses) for k in range(-(-size // chunk))]
    for _, part in runner.map(sample_chunk, jobs):
        merged.add(part)
        if progress and len(jobs) > 1:
            progress(f"sampled {merged.n}/{size} histories ({merged.batches}/{len(jobs)} chunks)")
    return merged


# ----------------------------------------------------------------------------- refinement
def _coords(c: Candidate):
    """(getter/setter specs) of the refinable coordinates: [(path, index, kind)]."""
    if c.kind == "sin2":
        return [("cb", i, "coef") for i in range(len(c.p["cb"]))] + [("ca", i, "coef") for i in range(len(c.p["ca"]))]
    if c.kind != "pf":
        return []
    out = []
    for k in ("pre", "arm", "sep"):
        out += [(k + "_sw", i, "time") for i in range(len(c.p[k + "_sw"]))]
        out += [(k + "_f", i, "frac") for i in range(len(c.p[k + "_f"]))]
    if math.isfinite(c.p["margin"]) and math.isfinite(c.p["until"]):
        out.append(("until", None, "time"))
    return out


def _moved(c: Candidate, coord, delta):
    key, i, kind = coord
    p = {k: (list(v) if isinstance(v, list) else v) for k, v in c.p.items()}
    if i is None:
        p[key] = max(0.0, p[key] + delta)
    elif kind == "frac":
        p[key][i] = float(min(1.0, max(0.0, p[key][i] + delta)))
    elif kind == "time":
        lo = p[key][i - 1] if i > 0 else 0.0
        hi = p[key][i + 1] if i + 1 < len(p[key]) else math.inf
        p[key][i] = float(min(hi, max(lo, p[key][i] + delta)))
    else:
        p[key][i] = p[key][i] + delta * 10.0 ** -(i % 4)
    return Candidate(c.kind, c.family, p, c.corner)


def _step0(coord):
    return {"time": 0.15, "frac": 0.3, "coef": 0.2}[coord[2]]


def _better(sense, a, b):
    """a strictly more extreme than b for the sense."""
    if not math.isfinite(a):
        return False
    if not math.isfinite(b):
        return True
    return a > b if sense == "max" else a < b


def prune(c: Candidate) -> Candidate:
    """Drop the switch times a flown candidate never reaches (beyond its phase's end by more than
    0.3 s; the nearer ones stay, refinement may move them in) and the fractions after them."""
    if c.kind != "pf" or not all(map(math.isfinite, (c.t_arm_s, c.t_sep_s, c.t_cd_s))):
        return c
    p = dict(c.p)
    ref_a = c.t_arm_s if p["armed_ref"] == "arm" else 0.0
    ref_s = {"sep": c.t_sep_s, "arm": c.t_arm_s, "start": 0.0}[p["sep_ref"]]
    for k, end in (("pre", c.t_arm_s), ("arm", c.t_sep_s - ref_a), ("sep", c.t_cd_s - ref_s)):
        sw = [x for x in p[k + "_sw"] if x < end + 0.3]
        p[k + "_sw"], p[k + "_f"] = list(sw), list(p[k + "_f"][:len(sw) + 1])
    out = Candidate(c.kind, c.family, p, c.corner, c.q_pa, c.h_m, c.t_arm_s, c.t_sep_s, c.t_cd_s)
    return out


def refine(pb: Problem, starts: dict, iters: int, progress=None):
    """Batched compass search with per-coordinate steps (halved when neither direction improves,
    grown by 1.5 when the move wins). starts: sense -> [Candidate]; returns sense -> [refined]."""
    state = []      # [sense, cand, steps, coords]
    for sense, cs in starts.items():
        for c in cs:
            c = prune(c)
            co = _coords(c)
            if co:
                state.append([sense, c, np.array([_step0(x) for x in co]), co])
    for it in range(iters):
        trial, owner = [], []
        for k, (sense, c, st, co) in enumerate(state):
            for j, x in enumerate(co):
                if st[j] < 1e-4:
                    continue
                for sgn in (1.0, -1.0):
                    trial.append(_moved(c, x, sgn * st[j]))
                    owner.append((k, j))
        if not trial:
            break
        fly_candidates(pb, trial)
        best, won = {}, {}
        for t, (k, j) in zip(trial, owner):
            sense = state[k][0]
            if _better(sense, _val(sense, t), _val(sense, state[k][1])):
                won.setdefault(k, set()).add(j)
                if k not in best or _better(sense, _val(sense, t), _val(sense, best[k][0])):
                    best[k] = (t, j)
        for k, s in enumerate(state):
            tried = {j for kk, j in owner if kk == k}
            for j in tried:
                s[2][j] *= 1.5 if j in won.get(k, ()) else 0.5
            if k in best:
                s[1] = best[k][0]
        if progress:
            progress(f"refine {it + 1}/{iters}: {len(trial)} lanes")
    out = {s: [] for s in starts}
    for sense, c, _, _ in state:
        out[sense].append(c)
    return out


# ----------------------------------------------------------------------------- result
@dataclass
class Extreme:
    sense: str
    q_psf: float
    q_pa: float
    h_deploy_ft: float
    family: str
    corner: dict
    t_arm_s: float
    t_sep_s: float
    t_cd_s: float
    history: dict
    search_q_psf: float | None = None     # the same history at the search's tolerance (rtol)
    csv: str | None = None
    table_q_psf: float | None = None
    table_gap_psf: float | None = None
    cli: str | None = None


@dataclass
class CertifyResult:
    schema: str
    design: dict
    size: int
    seed: int
    sense: str
    corners: dict
    q_max_psf: float | None
    q_min_psf: float | None
    max: Extreme | None
    min: Extreme | None
    boundary: dict                  # the paper's structure (BoundSelect max/min, min/max), nominal corner
    families: dict                  # family -> {q_max_psf, q_min_psf} after sampling
    refined_gain_psf: dict          # sense -> improvement of the refinement over the sampled best
    trajectories: int
    batches: int
    phase_s: dict
    wall_s: float
    phase_cpu_s: dict = field(default_factory=dict)
    cpu_s: float = 0.0
    provenance: dict = field(default_factory=dict)
    runner: dict | None = None      # where the sampling chunks ran (None: the in-process library call)
    h_min_ft: float | None = None   # sense "hmin"/"all": the lowest deployment altitude found
    hmin: Extreme | None = None

    def best(self, sense) -> Candidate:
        return self._best[sense]

    def to_dict(self):
        d = {k: v for k, v in asdict(self).items()}
        if d["runner"] is None:
            del d["runner"]
        return jsonable(d)


# ----------------------------------------------------------------------------- the search
def search_worst_case(mission, design: Design, *, sense="both", size=DEFAULT_SIZE, seed=0, corners=None,
                      seeds_histories=None, refine_top=2, refine_iters=3, rtol=1e-7, progress=None,
                      runner=None, chunk=None) -> CertifyResult:
    """Random admissible histories (``size`` lanes, families ``FAMILIES``), then a batched compass
    refinement (``refine_iters`` rounds) of the best ``refine_top`` per sense, the best riding and
    the best bang-bang candidate, and the injected ``seeds_histories`` (Histories of one lane, see
    ``candidate_from_history``; they are flown, and refined when they have a parametric form).

    corners: None, or the uncertainty dict of nrv_design.outer.OuterOptions.uncertainty
    (density, mass, v0 [m/s], gamma0 [deg], clock_ppm, threshold_g); every vertex is a corner.

    runner / chunk: where the sampled lanes fly (:func:`run_sampling`): None, in this process as
    one random stream (the library default, what nrv_design.optimize uses); or a runner of
    ``nrv_sim.tools.campaign.runner`` with chunks of ``chunk`` lanes (default SAMPLE_CHUNK), the
    same result on every runner. The reference, corner-sweep, refinement and verification
    batches (a few hundred lanes) fly here."""
    from .outer import corners as corner_list  # lazy: keeps scipy off start-up
    if sense not in ("both", "all") + SENSES:
        raise ValueError(f"sense={sense!r}")
    senses = {"both": ("max", "min"), "all": SENSES}.get(sense, (sense,))
    size = int(size)
    if size < len(FAMILIES):
        raise ValueError("size: need at least one lane per family")
    t_all, c_all = time.perf_counter(), time.process_time()
    s0, b0 = Stats.trajectories, Stats.batches
    phases, cpu = {}, {}
    clock = [time.perf_counter(), time.process_time()]

    def lap(name):
        w, c = time.perf_counter(), time.process_time()
        phases[name] = phases.get(name, 0.0) + w - clock[0]
        cpu[name] = cpu.get(name, 0.0) + c - clock[1]
        clock[:] = [w, c]
    C = corner_list(corners or {})
    pb = Problem(mission, design, C, rtol)

    # reference flights: the arming window and the paper-structure boundary cases
    refs = [Candidate("fixed", "boundary", {"history": BoundSelect(b, a)}, -1) for b, a in
            (("max", "max"), ("min", "min"), ("max", "min"), ("min", "max"))]
    fly_candidates(pb, refs)
    win = (min(refs[0].t_arm_s, refs[1].t_arm_s), max(refs[0].t_arm_s, refs[1].t_arm_s))
    if not all(map(math.isfinite, win)):
        raise InputError(None, "design", design.as_dict(), "the g-switch does not arm on the C_A bounds: nothing to certify")
    boundary = {"q_max_psf": refs[2].q_psf, "q_min_psf": refs[3].q_psf, "structure": {"max": ["max", "min"], "min": ["min", "max"]},
                "t_arm_s": {"ca_max": refs[0].t_arm_s, "ca_min": refs[1].t_arm_s}}
    lap("reference")

    # sampling: the bulk of the lanes, in chunks on the runner; only the candidates a later phase
    # can select come back (nothing of size `size` is kept here)
    sm = run_sampling(pb, win, seed, size, chunk, max(refine_top, 2), senses, runner, progress)
    Stats.trajectories += sm.n
    Stats.batches += sm.batches
    cands = sm.kept
    seeds = [candidate_from_history(h) for h in (seeds_histories or [])]
    fly_candidates(pb, seeds)
    lap("sample")
    if progress:
        progress(f"sampled {sm.n} histories")
    pool = cands + seeds + refs[2:] + (refs[1:2] if "hmin" in senses else [])   # hmin: C_A min throughout too
    fam = {}
    for f in FAMILIES:
        hi, lo, k = sm.fam.get(f, (None, None, 0))
        fam[f] = {"q_max_psf": float(u.pa_to_psf(hi)) if k else None,
                  "q_min_psf": float(u.pa_to_psf(lo)) if k else None, "n": int(k)}
    if seeds:
        qs = np.array([c.q_pa for c in seeds])
        qs = qs[np.isfinite(qs)]
        fam["seed"] = {"q_max_psf": float(u.pa_to_psf(qs.max())) if qs.size else None,
                       "q_min_psf": float(u.pa_to_psf(qs.min())) if qs.size else None, "n": int(qs.size)}

    def top(sense, k, within):
        return _rank(sense, within)[:k]

    sampled_best = {s: top(s, 1, pool)[0] for s in senses}
    # corner sweep of the best candidates
    if len(C) > 1:
        sweep = []
        for s in senses:
            for c in top(s, 2, cands + seeds):
                for k in range(len(C)):
                    if k != c.corner:
                        sweep.append(Candidate(c.kind, c.family, c.p, k))
        fly_candidates(pb, sweep)
        pool += sweep
        lap("corners")

    # refinement: the best of every family per sense, refine_top more, plus the seeds
    starts = {}
    for s in senses:
        st = top(s, refine_top, pool)
        for f in ("ride", "bang"):
            for c in top(s, 1, [c for c in pool if c.family == f]):
                if not any(c is x for x in st):
                    st.append(c)
        st += [c for c in seeds if c.kind != "fixed"]
        # a history with many switch times (an optimal-control answer on its grid) is flown as
        # given but not refined coordinate by coordinate (the compass search would cost
        # thousands of lanes per iteration)
        starts[s] = [c for c in st if len(_coords(c)) <= MAX_REFINE_COORDS]
    refined = refine(pb, starts, refine_iters, progress)
    lap("refine")
    best, gains = {}, {}
    for s in senses:
        allc = pool + refined[s]
        best[s] = top(s, 1, allc)[0]
        # q senses: psf gained; hmin: ft lowered
        gains[s] = (float(u.m_to_ft(sampled_best[s].h_m - best[s].h_m)) if s == "hmin"
                    else best[s].q_psf - sampled_best[s].q_psf)

    # the extremes re-flown at the mission's integration tolerance (what python -m nrv_sim fly uses)
    fine = [Candidate(best[s].kind, best[s].family, best[s].p, best[s].corner) for s in senses]
    fly_candidates(pb, fine, rtol=mission.integration.rtol, peak_q=True)
    lap("verify")
    ext = {}
    for s, c in zip(senses, fine):
        ext[s] = Extreme(s, c.q_psf, c.q_pa, float(u.m_to_ft(c.h_m)), c.family, pb.corner(c.corner), c.t_arm_s, c.t_sep_s,
                         c.t_cd_s, c.describe(), search_q_psf=best[s].q_psf)
        best[s] = c
    wall = time.perf_counter() - t_all
    res = CertifyResult(SCHEMA, design.as_dict(), size, int(seed), sense, dict(corners or {}),
                        ext["max"].q_psf if "max" in ext else None, ext["min"].q_psf if "min" in ext else None,
                        ext.get("max"), ext.get("min"), boundary, fam, gains,
                        Stats.trajectories - s0, Stats.batches - b0, phases, wall,
                        phase_cpu_s=cpu, cpu_s=time.process_time() - c_all,
                        provenance=_provenance(mission, {"size": size, "seed": seed, "sense": sense,
                                                         "corners": corners or {}, "refine_top": refine_top,
                                                         "refine_iters": refine_iters, "rtol": rtol,
                                                         "rtol_final": mission.integration.rtol,
                                                         **({"chunk": int(chunk or SAMPLE_CHUNK)} if runner else {})}))
    if "hmin" in ext:
        res.hmin, res.h_min_ft = ext["hmin"], ext["hmin"].h_deploy_ft
    if runner is not None:
        res.runner = {"name": runner.name, "workers": runner.workers, "chunk_size": int(chunk or SAMPLE_CHUNK),
                      "chunks": sm.batches, "task_cpu_s": sm.task_cpu_s}
    res._best = best
    res._problem = pb
    return res


def _provenance(mission, options):
    return {"code_version": code_version(), "hashes": mission.hashes(), "data_hash": mission.data_hash(),
            "mission_file": mission.path, "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "options": options}


# ----------------------------------------------------------------------------- step tables
def step_table(pb: Problem, c: Candidate, dt_s=TABLE_DT_S):
    """The flown band fraction of one candidate as a step table [(t_s, f)], jumps as two rows.

    Re-flies the candidate alone with the integrator's dense output every dt_s (the step
    sequence is unchanged by it) and writes: at every jump time (schedule switches, arming,
    separation) the left limit and the value from then on; between jumps the dense samples
    (a constant stretch keeps only its ends)."""
    m, d = pb.mission, pb.design
    cor = pb.corner(c.corner)
    hw = HardwareModel(clock_drift_ppm=cor.get("clock_ppm", 0.0), threshold_offset_g=cor.get("threshold_g", 0.0))
    samples = []

    def on_out(lanes, t, aux):
        span = np.maximum(aux["ca_max"] - aux["ca_min"], 1e-300)
        f = np.clip((aux["ca"] - aux["ca_min"]) / span, 0.0, 1.0)
        samples.extend(zip(np.asarray(t).tolist(), f.tolist()))

    h = build([c])
    fl = fly_lanes(m, 1, history=h, gamma0_deg=d.gamma0_deg + cor.get("gamma0", 0.0),
                   velocity0_mps=m.initial.velocity_mps + cor.get("v0", 0.0), density_scale=1.0 + cor.get("density", 0.0),
                   mass_scale=1.0 + cor.get("mass", 0.0), threshold_g=d.threshold_g, t_sep_s=d.t_sep_s,
                   t_cd_s=d.t_cd_s, hardware=hw, stop="chute", rtol=m.integration.rtol, record=True,
                   output_dt_s=dt_s, on_output=on_out, output_interpolate=True)
    Stats.trajectories += 1
    Stats.batches += 1
    tr = fl.trajectory(0)
    span = np.maximum(tr["ca_max"] - tr["ca_min"], 1e-300)
    samples.extend(zip(tr["t_s"].tolist(), np.clip((tr["ca"] - tr["ca_min"]) / span, 0, 1).tolist()))
    t_arm, t_sep, t_cd = fl.times(0, "armed", "separation", "chute_deploy").values()
    # the jump at the arming instant is written ARM_LAG_S after it: a table flight arms on the same
    # crossing within ~1e-10 s, and a jump down placed before its crossing would postpone the arming
    # (ties in favour of the arming; the lag costs < 0.01 psf)
    t_arm_j = t_arm + ARM_LAG_S
    jumps = [x for x in (t_arm_j, t_sep) if math.isfinite(x)]
    if isinstance(h, PhaseFraction):
        jumps += [x for x in h.switch_times(0, t_arm if math.isfinite(t_arm) else math.inf,
                                            t_sep if math.isfinite(t_sep) else math.inf)
                  if not (t_arm <= x < t_arm_j)]
    jumps = sorted(set(x for x in jumps if 0.0 < x < t_cd))
    byt = {}
    for x, y in samples:
        byt[x] = y
    ts = np.array(sorted(x for x in byt if not (t_arm <= x < t_arm_j)))
    fs = np.array([byt[x] for x in ts])
    t_end = float(ts[-1])
    edges = [0.0] + jumps + [t_end]
    rows = []
    for k, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
        # values at the ends from the samples strictly inside (a sample AT a jump instant may carry
        # either side's value): the right limit at a, the left limit at b, by linear extrapolation
        sel = (ts > a) & (ts < b)
        tt, ff = ts[sel], fs[sel]
        if tt.size == 0:
            continue
        if tt.size < 2:
            ra = lb = ff[0]
        else:
            ra = ff[0] + (ff[1] - ff[0]) * (a - tt[0]) / (tt[1] - tt[0])
            lb = ff[-1] + (ff[-1] - ff[-2]) * (b - tt[-1]) / (tt[-1] - tt[-2])
        if k == len(edges) - 2:
            lb = fs[-1] if ts[-1] == b and tt.size < 2 else lb
        seg = [(a, ra)] + list(zip(tt.tolist(), ff.tolist())) + [(b, lb)]
        if np.ptp([y for _, y in seg]) < 1e-12:
            seg = [seg[0], seg[-1]]
        rows += [(float(x), float(min(1.0, max(0.0, y)))) for x, y in seg]
    return rows, {"t_arm_s": t_arm, "t_sep_s": t_sep, "t_cd_s": t_cd, "q_pa": float(fl.state("chute_deploy")["q_pa"][0])}


def write_step_table(path, rows, header_comment=""):
    """Write atomically (nrv_sim.outputs); consecutive equal t_s are the jumps."""
    path = Path(path)
    text = "".join(f"# {line}\n" for line in header_comment.splitlines())
    text += "t_s,ca_fraction\n" + "".join(f"{x!r},{y!r}\n" for x, y in rows)
    return write_text(path, text)      # nrv_sim.outputs: only over a regular file, atomically


def cli_args(design: Design, corner: dict):
    """``python -m nrv_sim fly`` options that reproduce a worst case (None if the corner has no CLI form)."""
    if corner.get("mass") or corner.get("v0"):
        return None
    a = ["--gamma0-deg", repr(design.gamma0_deg + corner.get("gamma0", 0.0)), "--t-sep-s", repr(design.t_sep_s),
         "--t-cd-s", repr(design.t_cd_s), "--threshold-g", repr(design.threshold_g)]
    if corner.get("density"):
        a += ["--density-scale", repr(1.0 + corner["density"])]
    if corner.get("clock_ppm"):
        a += ["--timer-drift-ppm", repr(corner["clock_ppm"])]
    if corner.get("threshold_g"):
        a += ["--threshold-offset-g", repr(corner["threshold_g"])]
    return a


def export_tables(res: CertifyResult, outdir, progress=None):
    """Write worst_q_max.csv / worst_q_min.csv into outdir, re-fly each table (in process, as the
    CLI does) and store the re-flown q and the gap in the result."""
    outdir = Path(outdir)
    if not outdir.is_dir():
        raise InputError(outdir, None, None, "output directory does not exist")
    pb = res._problem
    t0 = time.perf_counter()
    for s in ("max", "min"):
        ex = getattr(res, s)
        if ex is None:
            continue
        c = res._best[s]
        rows, info = step_table(pb, c)
        args = cli_args(pb.design, pb.corner(c.corner))
        note = (f"nrv-certify worst case q_{s}: {ex.q_psf:.3f} psf ({ex.family}); design "
                f"{json.dumps(pb.design.as_dict())}; corner {json.dumps(pb.corner(c.corner))}\n"
                + (f"reproduce: python -m nrv_sim fly --json --ca-history FILE {' '.join(args)}" if args else
                   "the corner (mass / V0) has no python -m nrv_sim fly option"))
        path = write_step_table(outdir / f"worst_q_{s}.csv", rows, note)
        tab = load_tabulated(path)
        probe = Candidate("fixed", "table", {"history": tab}, c.corner)
        fly_candidates(pb, [probe], rtol=pb.mission.integration.rtol, peak_q=True)
        ex.csv, ex.table_q_psf = str(path), probe.q_psf
        ex.table_gap_psf = probe.q_psf - ex.q_psf
        ex.cli = " ".join(["python -m nrv_sim fly --json --ca-history", str(path)] + args) if args else None
    res.phase_s["export"] = time.perf_counter() - t0
    res.wall_s += res.phase_s["export"]
    res.trajectories += 4
    res.batches += 4
    return res


# ----------------------------------------------------------------------------- CLI


def format_report(res: CertifyResult) -> str:
    d = res.design
    out = [f"worst-case search at gamma0 {d['gamma0_deg']:.3f} deg, t_sep {d['t_sep_s']:.3f} s, t_cd {d['t_cd_s']:.3f} s, "
           f"{d['threshold_g']:g} g; size {res.size}, seed {res.seed}" + (f", corners {res.corners}" if res.corners else "")]
    b = res.boundary
    out.append(f"paper structure (boundary): q_max {b['q_max_psf']:.1f} psf, q_min {b['q_min_psf']:.1f} psf")
    for s in ("max", "min"):
        ex = getattr(res, s)
        if ex is None:
            continue
        out.append(f"q_{s}: {ex.q_psf:.2f} psf ({ex.family}; refinement {res.refined_gain_psf[s]:+.2f} psf; "
                   f"{ex.search_q_psf:.2f} at the search rtol), "
                   f"arming {ex.t_arm_s:.4f} s, separation {ex.t_sep_s:.4f} s, h deploy {ex.h_deploy_ft:.0f} ft"
                   + (f", corner {ex.corner}" if ex.corner else ""))
        if ex.csv:
            out.append(f"  step table {ex.csv}: re-flown q {ex.table_q_psf:.2f} psf (gap {ex.table_gap_psf:+.3f} psf)")
    if res.hmin is not None:
        ex = res.hmin
        out.append(f"h_min: {ex.h_deploy_ft:.1f} ft at deployment ({ex.family}; refinement "
                   f"{res.refined_gain_psf['hmin']:+.1f} ft lower), q there {ex.q_psf:.1f} psf, arming {ex.t_arm_s:.4f} s"
                   + (f", corner {ex.corner}" if ex.corner else ""))
    out.append("families (sampled): " + "; ".join(f"{k} {v['q_min_psf']:.1f}-{v['q_max_psf']:.1f}"
                                                   for k, v in res.families.items() if v["n"]))
    out.append(f"{res.trajectories} trajectories in {res.batches} batches, {res.wall_s:.2f} s wall ("
               + ", ".join(f"{k} {v:.2f} s" for k, v in res.phase_s.items()) + f"); search cpu {res.cpu_s:.2f} s ("
               + ", ".join(f"{k} {v:.2f} s" for k, v in res.phase_cpu_s.items()) + ")")
    return "\n".join(out)
