"""Tests of the bang-bang switch-time extremals, the direct method (adjoint gradient of the
piecewise history), the extremal-structure map and the uncertainty corners (nrv_design)."""
from __future__ import annotations

import numpy as np
import pytest

from nrv_sim import units as u
from nrv_sim.config import load_mission

from nrv_design.bangbang import BBProblem, boundary_q, limit_sequence, solve_bangbang, verify_bangbang
from nrv_design.core import Design, fly
from direct_method import bangbang_to_fraction, evaluate, fd_gradient, solve_direct_batch
from nrv_design.history_ext import BangBang

D = Design(-27.5655, 2.5501, 8.1899)        # the decomposition's optimum (G)


@pytest.fixture(scope="module")
def m():
    return load_mission()


@pytest.fixture(scope="module")
def bb(m):
    return solve_bangbang(m, [BBProblem(D, "max"), BBProblem(D, "min")], grid=7, rounds=8)


def test_switch_times_are_breakpoints_and_jump_arms(m):
    # min until 6.3 s then max: at 6.3 s A_x on C_min is between 35/1.29 g and 35 g, so the jump arms
    h = BangBang([["min", "max"], ["min", "max"]], [[6.3], [6.3]], [["min"], ["min"]], np.zeros((2, 0)))
    assert h.next_breakpoint(np.array([0.0, 6.3]), np.array([0, 1])).tolist() == [6.3, np.inf]
    fl = fly(m, h, n=2, gamma0_deg=D.gamma0_deg, t_sep_s=D.t_sep_s, t_cd_s=D.t_cd_s, threshold_g=35.0, rtol=1e-8)
    assert fl.t_s("armed") == pytest.approx([6.3, 6.3], abs=1e-12)
    assert np.isfinite(fl.t_s("chute_deploy")).all()


def test_bangbang_beats_boundary_with_high_pontryagin_agreement(m, bb):
    qx, qn = boundary_q(m, [D])
    rmax, rmin = bb
    assert rmax.q_psf > 1.05 * qx[0]           # +8.5 % found
    assert rmin.q_psf < 0.95 * qn[0]           # -9.2 % found
    cs, _ = verify_bangbang(m, bb, max_step_s=0.02)
    assert cs[0].agreement >= 0.995            # q_max: the minimum principle holds (switches aside)
    assert cs[0].agreement_after >= 0.999 and cs[1].agreement_after >= 0.999
    # q_min: disagreement only between the max->min switch (just before the C_max arming instant)
    # and the postponed arming, where the threshold acts as a state constraint (docs/design.md)
    assert cs[1].agreement >= 0.90
    t1, ta = rmin.switches_s[0], rmin.t_arm_s
    assert ta - t1 > 0.5
    # the sigma zeros are at the switches
    assert min(abs(s - rmax.switches_s[1]) for s in cs[0].switches_s) < 0.05
    assert min(abs(s - rmin.switches_s[1]) for s in cs[1].switches_s) < 0.05


def test_qmin_infimum_is_a_limit(m, bb):
    ta, seq = limit_sequence(m, bb[1], k_max=5)
    q = [s[1] for s in seq]
    # t1 -> t_arm(C_max) from below: q decreases to a limit; at t1 = t_arm the switch arms first: jump up
    assert all(a >= b - 0.05 for a, b in zip(q[:5], q[1:6]))
    assert q[-1] > q[-3] + 100


def test_adjoint_gradient_pwf_matches_fd(m):
    edges = np.linspace(0.0, 19.5, 101)
    rng = np.random.default_rng(0)
    f = np.clip(0.5 + 0.2 * rng.standard_normal(100), 0.05, 0.95)
    J, G, fl = evaluate(m, D, edges, f[None], ["max"], max_step_s=0.02)
    ka = int(np.searchsorted(edges, fl.t_s("armed")[0], side="right") - 1)
    which = np.array([5, 20, ka - 1, ka + 1, 50, 70, 85])
    gf = fd_gradient(m, D, edges, f, "max", h=1e-3, which=which)
    np.testing.assert_allclose(G[0][which], gf, rtol=0.02, atol=2e-4)
    # the arming interval carries the point term (without it the gradient is off by ~100x)
    ga = fd_gradient(m, D, edges, f, "max", h=5e-5, which=[ka])
    assert G[0][ka] == pytest.approx(ga[0], rel=0.01)


def test_direct_method_at_least_as_extreme_as_boundary(m, bb):
    qx, qn = boundary_q(m, [D])
    edges = [np.linspace(0.0, 19.5, 101)] * 2
    f0 = [bangbang_to_fraction(r, e) for r, e in zip(bb, edges)]
    R = solve_direct_batch(m, [D, D], ["max", "min"], n_intervals=100, maxiter=2, rtol=1e-7, max_step_s=0.05,
                           f0=f0)
    assert R[0].q_psf >= qx[0]
    assert R[1].q_psf <= qn[0]


def test_structure_map_coarse(m, tmp_path):
    from nrv_design.tools.maps import structure_map, structure_table
    rows = structure_map(m, D, t_cds=(2.0, 8.0), grid=5, rounds=4, outpath=tmp_path / "s.png")
    assert (tmp_path / "s.png").stat().st_size > 1000
    assert len(rows) == 2 and "| 2.0 |" in structure_table(rows)
    short, long_ = rows
    # short interval: the C_A_max segment after arming collapses (only a vanishing pulse arms the switch)
    assert short["max_segment_s"] < 0.05 and long_["max_segment_s"] > 1.0
    for r in rows:
        assert r["q_max_bb_psf"] >= r["q_max_boundary_psf"] and r["q_min_bb_psf"] <= r["q_min_boundary_psf"]


def test_uncertainty_corners_widen(m):
    from nrv_design.outer import Evaluator, OuterOptions
    z = np.array([[D.gamma0_deg, D.t_sep_s, D.t_cd_s]])
    base = Evaluator(m, OuterOptions()).batch(z)
    for unc in ({"density": 0.1}, {"mass": 0.05}, {"v0": 30.0}, {"gamma0": 0.5}, {"clock_ppm": 2000.0},
                {"threshold_g": 2.0}):
        r = Evaluator(m, OuterOptions(uncertainty=unc)).batch(z)
        assert r["q_max"][0] >= base["q_max"][0] - 1e-6 and r["q_min"][0] <= base["q_min"][0] + 1e-6, unc
        assert r["q_max"][0] - r["q_min"][0] > base["q_max"][0] - base["q_min"][0] + 1.0, unc


def test_nested_coarse_beats_decomposition_on_true_worst_case(m):
    """Full nested min-max (bang-bang inner re-solved at every outer evaluation), coarse: started
    at the decomposition's design, two SLSQP iterations.

    The decomposition design violates separation-after-peak-q for its own worst-case (bang-bang)
    histories (their peak q comes 3.35 s after arming, t_sep is 2.55 s), so its true-worst-case G
    (2.149e6) is that of an infeasible design. The coarse nested run must (a) be feasible for the
    worst-case histories and (b) have a true-worst-case G no larger than the decomposition design
    made feasible (t_sep raised to the worst-case peak delay). The full run (--nested, 6
    iterations from the paper's point) also beats the infeasible 2.149e6: 2.05e6 (docs/design.md)."""
    from nrv_design.nested import InnerSettings, solve_nested, true_worst_case
    from nrv_design.outer import OuterOptions
    opt = OuterOptions(maxiter=2)
    nr = solve_nested(m, D, opt, InnerSettings(grid=5, rounds_cold=7, rounds_warm=5))
    tw_dec = true_worst_case(m, [D], grid=5, rounds=8, opt=opt)[0]
    assert not tw_dec["t_sep_after_peak_q"]          # the finding
    Df = Design(D.gamma0_deg, tw_dec["peak_q_delay_s"] + 0.01, D.t_cd_s)
    tw_f, tw_nest = true_worst_case(m, [Df, nr.design], grid=5, rounds=8, opt=opt)
    assert tw_nest["t_sep_after_peak_q"] and tw_nest["h_ok"]
    assert tw_nest["G"] <= tw_f["G"] * (1 + 2e-3)
    assert tw_nest["q_max_psf"] >= tw_nest["q_max_boundary_psf"] and tw_nest["q_min_psf"] <= tw_nest["q_min_boundary_psf"]


def test_predicted_is_true_worst_case_when_bangbang_ran(m, bb, tmp_path):
    from nrv_sim import designfile
    from nrv_design.optimize import _honest_predicted
    qx, qn = boundary_q(m, [D])
    bs = {"q_max_psf": float(qx[0]), "q_max_pa": float(u.psf_to_pa(qx[0])), "q_min_psf": float(qn[0]),
          "q_min_pa": float(u.psf_to_pa(qn[0])), "h_deploy_q_max_m": 1950.0, "h_deploy_q_max_ft": 6398.0,
          "h_deploy_q_min_m": 1617.0, "h_deploy_q_min_ft": 5305.0}
    doc = {"schema": designfile.SCHEMA, "flight_spec": designfile.flight_spec_of(m, D), "predicted": dict(bs), "G": 1.77e6,
           "provenance": {"data_hash": m.data_hash(), "hashes": m.hashes()}}
    _honest_predicted(doc, bb, 2000.0)
    p = doc["predicted"]
    assert p["q_max_psf"] == pytest.approx(bb[0].q_psf) and p["q_min_psf"] == pytest.approx(bb[1].q_psf)
    assert p["q_max_psf"] > p["boundary_structure"]["q_max_psf"] and p["q_min_psf"] < p["boundary_structure"]["q_min_psf"]
    assert p["source"].startswith("bang_bang")
    out = designfile.write_design(doc, tmp_path / "d.json")
    back = designfile.load_design(out, m)
    assert back["predicted"]["q_max_pa"] == pytest.approx(u.psf_to_pa(bb[0].q_psf))
    # the design node's check reads exactly these keys
    from nrv_design.ros.design_node import predicted_pass
    # the design node's verdict is the criteria's on the predicted worst case (q window, deployment
    # altitudes above the ground), here computed from the criteria themselves
    p, c = back["predicted"], m.criteria
    want = (c.q_deploy_min_pa <= p["q_min_pa"] and p["q_max_pa"] <= c.q_deploy_max_pa
            and all(p[k] - c.ground_altitude_m >= c.deploy_altitude_min_m for k in ("h_deploy_q_max_m", "h_deploy_q_min_m", "h_deploy_min_m") if k in p))
    assert predicted_pass(m, p) is p.get("all_pass", want)
    if "all_pass" in p:
        assert p["all_pass"] is want, (p, want)
    bare = {k: v for k, v in p.items() if k != "all_pass"}
    assert predicted_pass(m, bare) is want
    assert predicted_pass(m, {**bare, "q_max_pa": c.q_deploy_max_pa * 1.01}) is False
    assert predicted_pass(m, {**bare, "h_deploy_q_min_m": c.ground_altitude_m + c.deploy_altitude_min_m - 1.0}) is False
