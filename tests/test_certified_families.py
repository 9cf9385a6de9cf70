"""The certified worst case against histories the certification never generates (issue 32,
item 3): five seeded families of admissible C_A histories, parameterised unlike the
certification's own candidates (the paper's boundary structure, the degree-2 sin^2 extremals,
the optimal-control solutions, the independent search's phase schedules and riding rules, the
bang-bang extremals), flown at the default certified design. None may beat the certified q_max,
q_min or lowest deployment altitude beyond the certification's own failure margins
(nrv_design.certified FAIL_PCT, FAIL_FT). The full-size independent search is
bench/bench_certify.py.

The design and its certified q are the default run's (`python -m nrv_design.optimize`), stated
once in tests/test_design.py (CERTIFIED, which its end-to-end run holds); the lowest deployment is
the certified one docs/generated/numbers.json records (make docs-figures)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from nrv_design.certified import FAIL_FT, FAIL_PCT
from nrv_design.history_ext import BangBang
from nrv_sim import units as u
from nrv_sim.config import load_mission
from nrv_sim.flight import fly_lanes
from nrv_sim.history import PhaseFraction, PiecewiseFraction, RideThreshold, Sin2Poly

from test_design import CERTIFIED as _DEFAULT_RUN

DESIGN = dict(**{k: _DEFAULT_RUN[k][0] for k in ("gamma0_deg", "t_sep_s", "t_cd_s")}, threshold_g=35.0)
CERTIFIED = {k: _DEFAULT_RUN[k][0] for k in ("q_max_psf", "q_min_psf")}
CERTIFIED["h_deploy_min_ft"] = json.loads((Path(__file__).resolve().parent.parent / "docs" / "generated" / "numbers.json")
                                          .read_text())["entries"]["certified_method"]["value"]["h_deploy_min_ft"]
SEED = 20261225          # not a seed the certification's search uses (its default is 0)


def _families(rng, n):
    """name -> (history, lanes): each family's lanes one batch."""
    scale = np.array([1.5, 0.5, 0.05, 0.005, 0.0005])       # p(t) of degree 4 (the paper's is 2)
    sin2 = Sin2Poly(rng.normal(0, 1, (n, 5)) * scale, rng.normal(0, 1, (n, 5)) * scale)
    pieces = PiecewiseFraction(np.linspace(0.0, 20.0, 7), rng.random((n, 6)))   # absolute time, 6 steps
    up = rng.random(n) < 0.5                                # bang-bang: 3 switches before, 1 after
    bang = BangBang([["max", "min", "max", "min"] if k else ["min", "max", "min", "max"] for k in up],
                    np.sort(rng.uniform(4.0, 12.0, (n, 3)), axis=1),
                    [["min", "max"] if k else ["max", "min"] for k in rng.random(n) < 0.5],
                    rng.uniform(8.0, 20.0, (n, 1)))
    k = n // 2
    riding = RideThreshold(armed=(rng.uniform(0.0, 3.0, (k, 1)), rng.random((k, 2))), sep=((), rng.random((k, 1))),
                           margin_g=rng.uniform(1e-3, 0.5, k), n=k)      # margins up to 0.5 g, random schedules
    phase = PhaseFraction((rng.uniform(0.0, 8.0, (k, 1)), rng.random((k, 2))),
                          (np.sort(rng.uniform(0.0, 3.0, (k, 2)), axis=1), rng.random((k, 3))),
                          (rng.uniform(0.0, 5.0, (k, 1)), rng.random((k, 2))), n=k)   # no riding
    return {"sin2 degree 4": (sin2, n), "piecewise in time": (pieces, n), "bang-bang 3+1": (bang, n),
            "riding, random margins": (riding, k), "phase-relative steps": (phase, k)}


@pytest.fixture(scope="module")
def flown():
    m = load_mission()
    out = {}
    for name, (h, n) in _families(np.random.default_rng(SEED), 1000).items():
        r = fly_lanes(m, n, history=h, stop="chute", rtol=1e-9, **DESIGN)
        dep = r.state("chute_deploy")
        assert r.happened("chute_deploy").all(), name
        out[name] = (u.pa_to_psf(dep["q_pa"]), u.m_to_ft(dep["altitude_m"] - m.criteria.ground_altitude_m))
    return out


def test_no_family_beats_the_certified_worst_case(flown):
    q_max = max(float(q.max()) for q, _ in flown.values())
    q_min = min(float(q.min()) for q, _ in flown.values())
    h_min = min(float(h.min()) for _, h in flown.values())
    assert q_max <= CERTIFIED["q_max_psf"] * (1 + FAIL_PCT / 100), q_max
    assert q_min >= CERTIFIED["q_min_psf"] * (1 - FAIL_PCT / 100), q_min
    assert h_min >= CERTIFIED["h_deploy_min_ft"] - FAIL_FT, h_min


def test_the_families_reach_toward_the_certified_extremes(flown):
    """The families are not timid: the bang-bang family comes within 1 % of q_max and the riding
    family within 2 % of q_min (so a certificate wrong by that much would be caught), and every
    family spreads q over hundreds of psf."""
    q_bang = flown["bang-bang 3+1"][0]
    q_ride = flown["riding, random margins"][0]
    assert q_bang.max() > CERTIFIED["q_max_psf"] * 0.99, q_bang.max()
    assert q_ride.min() < CERTIFIED["q_min_psf"] * 1.02, q_ride.min()
    for name, (q, _) in flown.items():
        assert q.max() - q.min() > 200.0, (name, q.min(), q.max())
