"""Inner problem with bang-bang C_A histories: the switch times of a given bound sequence.

The Pontryagin check of the paper's boundary extremals (docs/design.md) shows the switching
function changing sign at the arming instant and once more between arming and separation. The
structures it suggests, with switch times in t (s since the start at 100 kft):

    q_max: C_min on [0, t1), C_max on [t1, t2), C_min on [t2, separation), C_min after
    q_min: C_max on [0, t1), C_min on [t1, t2), C_max on [t2, separation), C_max after

Arming is state-defined (A_x rises through the threshold), so C_A near the arming instant moves
every timer event: a min -> max switch while C_min/C_max * 35 g < A_x < 35 g makes A_x jump
through the level and arms the switch AT t1 (``nrv_sim.batch.Flight._check_jumps``); a max -> min switch just
before the C_max flight would arm drops A_x below the level and postpones the arming to where
A_x on C_min reaches it. The arming time thus becomes a control inside a window.

The switch times are found by a batched zooming grid search (derivative-free: q is only piecewise
smooth in t1, with a jump where the arming mechanism changes): every round, every problem's grid
of g^k candidates are lanes of ONE batch; the box shrinks around the best candidate.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from nrv_sim import units as u
from nrv_sim.history import BoundSelect, MAX, MIN

from .core import Design, Stats, fly
from .history_ext import BangBang
from .pontryagin import costates

#: sense -> (codes before separation, codes after separation)
STRUCTURES = {"max": ((MIN, MAX, MIN), (MIN,)), "min": ((MAX, MIN, MAX), (MAX,))}
NAMES = {MIN: "min", MAX: "max", 1: "nominal"}


@dataclass
class BBProblem:
    design: Design
    sense: str                              # "max" / "min"
    codes_before: tuple = None
    codes_after: tuple = None
    lo: np.ndarray = None                   # box of the switch times (k,)
    hi: np.ndarray = None
    kb: int = 0                              # number of switch times before separation (rest after)

    def __post_init__(self):
        cb, ca = STRUCTURES[self.sense]
        self.codes_before = tuple(self.codes_before or cb)
        self.codes_after = tuple(self.codes_after or ca)
        self.kb = len(self.codes_before) - 1


@dataclass
class BBResult:
    problem: BBProblem
    switches_s: np.ndarray                   # optimal switch times (t since start)
    q_pa: float
    altitude_m: float
    t_arm_s: float
    t_sep_s: float
    t_cd_s: float
    arm_by_jump: bool                        # the arming happened at a switch instant
    rounds: int
    lanes: int
    trace: list = field(default_factory=list)   # best q per round

    @property
    def q_psf(self):
        return float(u.pa_to_psf(self.q_pa))

    def history(self):
        return bb_history([self.problem], self.switches_s[None])

    def describe(self):
        p = self.problem
        return {"sense": p.sense, "codes_before": [NAMES[c] for c in p.codes_before],
                "codes_after": [NAMES[c] for c in p.codes_after],
                "switch_before_s": self.switches_s[:p.kb].tolist(), "switch_after_s": self.switches_s[p.kb:].tolist(),
                "q_psf": self.q_psf, "h_deploy_ft": float(u.m_to_ft(self.altitude_m)), "t_arm_s": self.t_arm_s,
                "t_sep_s": self.t_sep_s, "t_cd_s": self.t_cd_s, "arm_by_jump": self.arm_by_jump}


def bb_history(problems, S):
    """BangBang for problem rows (one per lane) with switch times S (n, k)."""
    S = np.atleast_2d(S)
    kb = [p.kb for p in problems]
    KB, KA = max(kb), max(len(p.codes_after) - 1 for p in problems)
    n = len(problems)
    cb = np.zeros((n, KB + 1), np.int8)
    ca = np.zeros((n, KA + 1), np.int8)
    sb = np.full((n, KB), np.inf)
    sa = np.full((n, KA), np.inf)
    for i, p in enumerate(problems):
        c = list(p.codes_before) + [p.codes_before[-1]] * (KB + 1 - len(p.codes_before))
        cb[i] = c
        c = list(p.codes_after) + [p.codes_after[-1]] * (KA + 1 - len(p.codes_after))
        ca[i] = c
        s = np.maximum.accumulate(S[i])
        sb[i, :p.kb] = s[:p.kb]
        sa[i, :len(p.codes_after) - 1] = s[p.kb:]
    return BangBang(cb, sb, ca, sa)


def boundary_flights(m, designs, rtol=1e-8):
    """The paper's boundary structure (max/min, then min/max) for each design: one batch of 2n lanes."""
    n = len(designs)
    g0, ts, tc, th = (np.repeat([getattr(d, k) for d in designs], 2)
                      for k in ("gamma0_deg", "t_sep_s", "t_cd_s", "threshold_g"))
    return fly(m, BoundSelect(["max", "min"] * n, ["min", "max"] * n), gamma0_deg=g0, t_sep_s=ts, t_cd_s=tc,
               threshold_g=th, rtol=rtol, n=2 * n)


def arming_times(m, designs, rtol=1e-8):
    """t_arm with C_A_max and with C_A_min before separation, for each design (one batch)."""
    t = boundary_flights(m, designs, rtol).t_s("armed").reshape(len(designs), 2)
    return t[:, 0], t[:, 1]


def default_boxes(m, problems, rtol=1e-8):
    """Boxes for the switch times around the arming window of each design."""
    ta_max, ta_min = arming_times(m, [p.design for p in problems], rtol)
    for p, tx, tn in zip(problems, ta_max, ta_min):
        if p.lo is not None:
            continue
        d = p.design
        if p.sense == "max":
            lo = [tx - 1.2, tx - 0.5]
            hi = [tx + 0.3, tn + d.t_sep_s + 0.5]
        else:
            lo = [tx - 0.8, tx]
            hi = [tn + 0.2, tn + d.t_sep_s + 1.0]
        # switch times after separation: over the whole nose flight
        for _ in range(len(p.codes_after) - 1):
            lo.append(tx + d.t_sep_s - 0.5)
            hi.append(tn + d.t_sep_s + d.t_cd_s + 1.0)
        p.lo, p.hi = np.array(lo, float), np.array(hi, float)
    return problems


def fly_candidates(m, problems, S, rtol, record=False, max_step_s=None):
    d = [p.design for p in problems]
    return fly(m, bb_history(problems, S), gamma0_deg=np.array([x.gamma0_deg for x in d]),
               t_sep_s=np.array([x.t_sep_s for x in d]), t_cd_s=np.array([x.t_cd_s for x in d]),
               threshold_g=np.array([x.threshold_g for x in d]), rtol=rtol, n=len(problems), record=record,
               max_step_s=max_step_s)


def solve_bangbang(m, problems, grid=7, rounds=9, shrink=0.45, rtol=1e-8, progress=None):
    """Optimise the switch times of every problem (zooming grid search, one batch per round)."""
    problems = default_boxes(m, list(problems), rtol)
    P = len(problems)
    lo = [p.lo.copy() for p in problems]
    hi = [p.hi.copy() for p in problems]
    best_s = [None] * P
    best_q = np.full(P, np.nan)
    lanes = 0
    traces = [[] for _ in range(P)]
    for r in range(rounds):
        rows, owner, cand = [], [], []
        for i, p in enumerate(problems):
            axes = [np.linspace(a, b, grid) for a, b in zip(lo[i], hi[i])]
            C = np.array(list(itertools.product(*axes)))
            if best_s[i] is not None:
                C = np.vstack([best_s[i][None], C])
            C = np.maximum.accumulate(C, axis=1)          # switch times in order
            cand.append(C)
            rows += [p] * len(C)
            owner += [i] * len(C)
        S = np.vstack(cand)
        fl = fly_candidates(m, rows, S, rtol)
        lanes += len(rows)
        q = fl.state("chute_deploy")["q_pa"]
        owner = np.array(owner)
        for i, p in enumerate(problems):
            sel = np.nonzero(owner == i)[0]
            qi = q[sel]
            if not np.isfinite(qi).any():
                continue
            qi = np.where(np.isfinite(qi), qi, -np.inf if p.sense == "max" else np.inf)
            j = int(np.argmax(qi) if p.sense == "max" else np.argmin(qi))
            best_s[i], best_q[i] = S[sel[j]].copy(), qi[j]
            w = (hi[i] - lo[i]) * shrink / 2
            lo[i], hi[i] = best_s[i] - w, best_s[i] + w
            traces[i].append(float(u.pa_to_psf(qi[j])))
        if progress:
            progress(f"bang-bang switch times, round {r + 1}/{rounds}: {len(rows)} lanes")
    # final flight of the optima (one batch) for the event times
    S = np.vstack(best_s)
    fl = fly_candidates(m, problems, S, rtol)
    out = []
    for i, p in enumerate(problems):
        ta = float(fl.t_s("armed")[i])
        jump = bool(np.any(np.abs(S[i][:p.kb] - ta) < 1e-9))
        out.append(BBResult(p, S[i], float(fl.state("chute_deploy")["q_pa"][i]),
                            float(fl.state("chute_deploy")["altitude_m"][i] - m.criteria.ground_altitude_m),
                            ta, float(fl.t_s("separation")[i]), float(fl.t_s("chute_deploy")[i]), jump,
                            rounds, lanes, traces[i]))
    return out


def limit_sequence(m, res: BBResult, k_max=7, rtol=1e-9):
    """q along t1 = t_arm(C_max) - 10^-k (k = 1..k_max) for a q_min result whose t1 sits just before
    the C_max arming instant, plus t1 = t_arm(C_max) itself (arming then happens on C_max)."""
    p = res.problem
    ta_max, _ = arming_times(m, [p.design], rtol)
    ta = float(ta_max[0])
    eps = [10.0 ** -k for k in range(1, k_max + 1)] + [0.0, -1e-3]
    S = np.repeat(res.switches_s[None], len(eps), axis=0)
    S[:, 0] = ta - np.array(eps)
    fl = fly_candidates(m, [p] * len(eps), S, rtol)
    return ta, [(e, float(u.pa_to_psf(q)), float(t)) for e, q, t in
                zip(eps, fl.state("chute_deploy")["q_pa"], fl.t_s("armed"))]


def verify_bangbang(m, results, max_step_s=0.01, rtol=1e-9):
    """Pontryagin check (costates, switching function) of each result (one recorded batch)."""
    problems = [r.problem for r in results]
    S = np.vstack([r.switches_s for r in results])
    hist = bb_history(problems, S)
    fl = fly_candidates(m, problems, S, rtol, record=True, max_step_s=max_step_s)
    return [costates(m, fl, k, hist, r.problem.sense) for k, r in enumerate(results)], fl


def boundary_q(m, designs, rtol=1e-8):
    """q at deployment of the paper's boundary structure (max/min and min/max) per design, psf."""
    fl = boundary_flights(m, designs, rtol)
    q = u.pa_to_psf(fl.state("chute_deploy")["q_pa"]).reshape(len(designs), 2)
    return q[:, 0], q[:, 1]


_ = (math, Stats)
