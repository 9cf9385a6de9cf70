"""The inner problems as multi-phase OCPs (nrv_design.ocp): re-fly, constraint, riding history,
envelope sensitivities, adversary parameters, step-table CSV."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nrv_sim import units as u
from nrv_sim.atmosphere import Atmosphere
from nrv_sim.config import DEFAULT_MISSION, load_mission
from nrv_sim.errors import InputError
from nrv_sim.history import BoundSelect

from nrv_design import ocp
from nrv_design.core import Design, fly
from nrv_design.ocp_starts import fly_riding

DECOMP = Design(-27.57, 2.55, 8.19, 35.0)


@pytest.fixture(scope="module")
def m():
    return load_mission(DEFAULT_MISSION)


@pytest.fixture(scope="module")
def r_min(m):
    return ocp.solve_inner_ocp(m, DECOMP, "min", starts=("riding", "random:1"))


@pytest.fixture(scope="module")
def r_max(m):
    return ocp.solve_inner_ocp(m, DECOMP, "max", starts=("paper", "bangbang"))


def test_model_atmosphere_is_the_1962_standard(m):
    M = ocp.Model(m, "linear")
    h = np.linspace(0.0, 32000.0, 97)
    rho, a, mu = Atmosphere().density_sound_viscosity(h)
    got = np.array([[float(v) for v in M.f_atm(x)] for x in h])
    assert np.max(np.abs(got[:, 0] / rho - 1)) < 1e-8
    assert np.max(np.abs(got[:, 1] / a - 1)) < 1e-8
    assert np.max(np.abs(got[:, 2] / mu - 1)) < 1e-8


@pytest.mark.parametrize("sense", ["max", "min"])
def test_refly_matches_and_arms_where_the_ocp_says(sense, r_min, r_max):
    r = r_min if sense == "min" else r_max
    assert r.kkt["success"]
    assert r.kkt["inf_pr"] < 1e-8 and r.kkt["inf_du"] < 1e-8
    assert abs(r.refly["gap_psf"]) < 0.1, r.refly
    assert abs(r.refly["dt_arm_s"]) < 1e-3, r.refly
    # the g-switch did not close early: before the OCP's arming instant A_x stayed below 35 g
    assert r.refly["t_arm_s"] > r.t_arm_s - 1e-3
    assert abs(r.refly["t_sep_s"] - r.t_sep_s) < 1e-3 and abs(r.refly["t_deploy_s"] - r.t_deploy_s) < 1e-3


def test_multistart_keeps_the_best(r_min):
    names = [s["name"] for s in r_min.starts]
    assert {"riding", "random0"} <= set(names)
    best = min(s["q_psf"] for s in r_min.starts if s["status"] == "Solve_Succeeded")
    assert r_min.q_psf == pytest.approx(best, abs=1e-6)


def test_riding_beats_paper_and_bangbang_but_not_the_ocp(m, r_min):
    from nrv_design.bangbang import BBProblem, solve_bangbang
    d = DECOMP
    hold = np.linspace(1.5, 2.1, 7)
    fl = fly_riding(m, gamma0_deg=d.gamma0_deg, t_sep_s=d.t_sep_s, t_cd_s=d.t_cd_s, threshold_g=d.threshold_g,
                    hold_s=hold)
    q_ride = float(np.min(u.pa_to_psf(fl.state("chute_deploy")["q_pa"])))
    paper = fly(m, BoundSelect("min", "max"), gamma0_deg=d.gamma0_deg, t_sep_s=d.t_sep_s, t_cd_s=d.t_cd_s,
                threshold_g=d.threshold_g, rtol=1e-9)
    q_paper = float(u.pa_to_psf(paper.state("chute_deploy")["q_pa"][0]))
    bb = solve_bangbang(m, [BBProblem(d, "min")])[0]
    assert q_ride < q_paper
    assert q_ride < bb.q_psf
    # the OCP is at least as extreme as the riding history, up to 0.1 %
    assert q_ride >= r_min.q_psf * (1 - 1e-3), (q_ride, r_min.q_psf)
    assert r_min.q_psf < bb.q_psf and r_min.q_psf < q_paper


def test_qmax_at_least_bangbang_within_gap(r_max):
    # bang-bang q_max at this design (docs/design.md: 2592.0 psf; the supremum is a jump arming,
    # the OCP approaches it with a last phase-1 interval of tau_min)
    assert r_max.q_psf > 2592.0 * (1 - 1e-3)
    assert r_max.constrained_arc_s == [] or r_max.constrained_arc_s[-1][1] <= r_max.t_arm_s + 1e-9


def test_constrained_arc_and_agreement(r_min):
    arcs = r_min.constrained_arc_s
    assert arcs, "q_min rides the arming constraint"
    longest = max(arcs, key=lambda a: a[1] - a[0])
    assert longest[1] - longest[0] > 0.5
    assert r_min.t_arm_s - 0.1 < longest[1] <= r_min.t_arm_s + 1e-9
    assert longest[0] > r_min.grid["fine_window_start_s"]       # the arc lies on the fine grid
    assert all(nu > 0 for nu in r_min.path_multipliers["nu"])
    ag = r_min.agreement
    for k in ("agreement_phase1_before_arming", "agreement_phase2_armed_to_separation",
              "agreement_phase3_separation_to_deployment"):
        assert 0.95 <= ag[k] <= 1.0, (k, ag[k])


def test_envelope_sensitivity_matches_finite_differences(m, r_min):
    d = DECOMP
    for field, h, key in (("gamma0_deg", 0.01, "dq_dgamma0_psf_per_deg"), ("t_cd_s", 0.005, "dq_dt_cd_psf_per_s"),
                          ("t_sep_s", 0.005, "dq_dt_sep_psf_per_s")):
        qp = ocp.solve_inner_ocp(m, dataclasses.replace(d, **{field: getattr(d, field) + h}), "min", warm=r_min,
                                 refly=False).q_psf
        qm = ocp.solve_inner_ocp(m, dataclasses.replace(d, **{field: getattr(d, field) - h}), "min", warm=r_min,
                                 refly=False).q_psf
        fd = (qp - qm) / (2 * h)
        assert r_min.sensitivity[key] == pytest.approx(fd, rel=0.02, abs=0.05), (key, fd)


def test_adversary_parameters_widen_and_refly(m, r_max):
    unc = {"density": 0.05, "clock_ppm": 1000.0, "threshold_g": 1.0, "v0": 10.0}
    r = ocp.solve_inner_ocp(m, DECOMP, "max", corners=unc, warm=r_max)
    assert r.kkt["success"]
    assert r.q_psf > r_max.q_psf + 1.0
    a = r.adversary
    assert 0.95 - 1e-7 <= a["density_scale"] <= 1.05 + 1e-7
    assert abs(a["threshold_offset_g"]) <= 1.0 + 1e-6 and abs(a["clock_drift_ppm"]) <= 1000.0 + 1e-3
    # the re-fly applies the same adversary (density scale, V0, timer drift and threshold offset)
    assert abs(r.refly["gap_psf"]) < 0.1, r.refly
    assert abs(r.refly["dt_arm_s"]) < 1e-3


def test_step_csv_roundtrip(tmp_path, m, r_min):
    p = ocp.write_step_csv(tmp_path / "q_min.csv", r_min)
    text = p.read_text()
    assert "# nrv-ca-steps: 1" in text and "\nt_s,ca_fraction\n" in text
    t = [float(l.split(",")[0]) for l in text.splitlines()[text.splitlines().index("t_s,ca_fraction") + 1:]]
    assert np.all(np.diff(t) > 0)
    h = ocp.read_step_csv(p)
    d = DECOMP
    fl = fly(m, h, gamma0_deg=d.gamma0_deg, t_sep_s=d.t_sep_s, t_cd_s=d.t_cd_s, threshold_g=d.threshold_g,
             rtol=1e-9)
    # same history (merged equal steps change only the integrator's step sequence)
    assert float(u.pa_to_psf(fl.state("chute_deploy")["q_pa"][0])) == pytest.approx(r_min.refly["q_psf"], abs=0.01)


def test_bad_input_is_one_line_error(m, capsys):
    with pytest.raises(InputError):
        ocp.solve_inner_ocp(m, DECOMP, "sideways")
    with pytest.raises(InputError):
        ocp.solve_inner_ocp(m, DECOMP, "min", corners={"densty": 0.1})
    from nrv_design.tools.ocp_cli import main as ocp_main
    assert ocp_main(["--t-sep-s", "-1", "--sense", "min"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "t_sep_s" in err[0]


def test_search_does_not_beat_the_optimiser(m, r_min, r_max):
    """Certification at the decomposition design: the independent search (small size here; the
    full size runs in bench/bench_certify.py), seeded with the OCP optima, beats neither by more
    than 0.1 % (a search result beyond that is a failure of the optimiser), and the certified
    value (the more extreme) is what the design file would carry, re-flown."""
    from nrv_design import certified as C
    from nrv_design.search import build, search_worst_case
    sr = search_worst_case(m, DECOMP, size=240, seed=3, seeds_histories=[r_max.history(), r_min.history()])
    cands = {"ocp": {"max": [(r_max.history(), {}, {})], "min": [(r_min.history(), {}, {})]},
             "search": {s: [(build([sr.best(s)]), {}, {})] for s in ("max", "min")},
             "boundary": C.boundary_candidates()}
    cert = C.certify_at(m, DECOMP, cands)
    assert set(cert.margin_pct) == {"max", "min"}
    assert not any(cert.optimiser_beaten.values()), cert.margin_pct
    # the certified worst cases, rebuilt from the specs they carry and flown here on the one-lane
    # path (nrv_sim.flight.fly, not the certification's batched re-flight), give the recorded q;
    # and each is the extreme of the candidates flown here the same way
    from nrv_sim.flight import fly as fly_one
    from nrv_sim.history import history_from_spec

    def q_psf(h):
        r = fly_one(m, history=h, gamma0_deg=DECOMP.gamma0_deg, t_sep_s=DECOMP.t_sep_s, t_cd_s=DECOMP.t_cd_s,
                    threshold_g=DECOMP.threshold_g, stop="chute", rtol=1e-10, record=False)
        return u.pa_to_psf(r.deployment.q_pa)
    for s, pick in (("max", max), ("min", min)):
        w = cert.worst[s]
        assert q_psf(history_from_spec(w.history)) == pytest.approx(w.q_psf, abs=0.01), s
        flown = [q_psf(h) for per in cands.values() for h, _, _ in per.get(s, [])]
        assert w.q_psf == pytest.approx(pick(flown), abs=0.01), (s, flown)
    # and beyond the paper's structure flown here, and the bang-bang extremals (docs/design.md)
    paper = {s: q_psf(BoundSelect(*b)) for s, b in (("max", ("max", "min")), ("min", ("min", "max")))}
    assert cert.worst["max"].q_psf > paper["max"] and cert.worst["min"].q_psf < paper["min"]
    assert cert.worst["min"].q_psf < 645.0 and cert.worst["max"].q_psf > 2585.0


@pytest.fixture(scope="module")
def r_hmin(m):
    return ocp.solve_inner_ocp(m, DECOMP, "hmin", starts=("riding",))


def test_lowest_deployment_ocp(m, r_hmin, r_min, r_max):
    """sense "hmin": the lowest deployment altitude over the admissible histories. The exact-event
    re-flight deploys where the OCP says (within 1 ft); it is lower than every bound pair's
    deployment and than both q-extremal optima's; it rides the g-switch threshold before arming
    (the most drag the switch allows, so the vehicle is slow and low when it arms)."""
    r = r_hmin
    assert r.kkt["success"] and r.kkt["inf_pr"] < 1e-8, r.kkt
    assert abs(r.refly["gap_ft"]) < 1.0, r.refly
    assert abs(r.refly["dt_arm_s"]) < 1e-3 and r.refly["t_arm_s"] > r.t_arm_s - 1e-3, r.refly
    fl = fly(m, BoundSelect(["min", "min", "max", "max"], ["min", "max", "min", "max"]), n=4, rtol=1e-9,
             **{k: getattr(DECOMP, k) for k in ("gamma0_deg", "t_sep_s", "t_cd_s", "threshold_g")})
    h_bounds = u.m_to_ft(fl.state("chute_deploy")["altitude_m"])
    assert r.refly["h_ft"] < h_bounds.min() - 100.0, (r.refly["h_ft"], h_bounds)
    assert r.refly["h_ft"] < u.m_to_ft(min(r_min.refly["h_deploy_m"], r_max.refly["h_deploy_m"]))
    arc = sum(b - a for a, b in r.constrained_arc_s)
    assert arc > 0.5 and all(b <= r.t_arm_s + 1e-6 for _, b in r.constrained_arc_s), r.constrained_arc_s
    # the envelope sensitivity dh*/dt_sep against a finite difference of re-solved optima
    dt = 0.02
    hp = ocp.solve_inner_ocp(m, dataclasses.replace(DECOMP, t_sep_s=DECOMP.t_sep_s + dt), "hmin", warm=r, refly=False)
    hm = ocp.solve_inner_ocp(m, dataclasses.replace(DECOMP, t_sep_s=DECOMP.t_sep_s - dt), "hmin", warm=r, refly=False)
    fd = (hp.h_ft - hm.h_ft) / (2 * dt)
    assert r.sensitivity["dh_dt_sep_ft_per_s"] == pytest.approx(fd, rel=0.02), (r.sensitivity, fd)


def test_search_does_not_undercut_the_lowest_deployment(m, r_hmin):
    """The independent search (small size), sense hmin, does not deploy lower than the OCP by more
    than certified.FAIL_FT; the certification keeps the lower of the two."""
    from nrv_design import certified as C
    from nrv_design.search import build, search_worst_case
    sr = search_worst_case(m, DECOMP, sense="hmin", size=240, seed=3, seeds_histories=[r_hmin.history()])
    cands = {"ocp": {"hmin": [(r_hmin.history(), {}, {})]}, "search": {"hmin": [(build([sr.best("hmin")]), {}, {})]},
             "boundary": C.boundary_candidates()}
    cert = C.certify_at(m, DECOMP, cands)
    assert not cert.optimiser_beaten["hmin"], cert.margin_pct
    assert cert.worst["hmin"].altitude_m <= u.ft_to_m(min(per["hmin"]["altitude_ft"] for per in cert.by_method.values())) + 1e-6
    assert cert.by_method["boundary"]["hmin"]["altitude_ft"] > cert.by_method["ocp"]["hmin"]["altitude_ft"] + 100.0


def test_compiled_nlp_is_the_same_nlp(m, r_max, tmp_path):
    """The NLP compiled to machine code (nrv_design.ocp_library, built by make) gives the same
    optimum, to the last bit, as CasADi's virtual machine on the same graph; without the library
    (an empty cache directory) a solve says so once on stderr and still solves."""
    import json
    import os
    import subprocess
    import sys
    from nrv_design import ocp_library
    nl = ocp._nlp(m, ocp.OcpOptions(), "linear")
    if ocp_library.compiler() is not None:
        assert nl.library is not None, "make setup builds the OCP library where a C compiler exists"
    d = DECOMP
    code = ("import json, sys; from nrv_design import ocp; from nrv_design.core import Design; "
            "from nrv_sim.config import load_mission; m = load_mission(); "
            f"r = ocp.solve_inner_ocp(m, Design({d.gamma0_deg!r}, {d.t_sep_s!r}, {d.t_cd_s!r}, {d.threshold_g!r}), "
            "'max', starts=('paper', 'bangbang'), refly=False); "
            "print(json.dumps({'q': r.q_psf, 'lib': ocp._nlp(m, ocp.OcpOptions(), 'linear').library}))")
    env = {**os.environ, "NRV_OCP_CACHE": str(tmp_path / "empty")}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    assert p.returncode == 0, p.stderr
    got = json.loads(p.stdout.strip().splitlines()[-1])
    assert got["lib"] is None
    assert p.stderr.count("the OCP NLP is not compiled") == 1, p.stderr
    assert got["q"] == r_max.q_psf          # bit for bit: the same expression graph


@pytest.mark.parametrize("design", [Design(-27.55, 2.5, 8.14, 35.0), Design(-25.828, 3.321, 7.890, 35.0)],
                         ids=["paper_point", "certified_design"])
def test_search_does_not_beat_the_optimiser_at_the_projects_designs(m, design):
    """At the paper's point and at the certified design (README): the three optimal-control
    problems from the optimiser's default start, and the independent search (small size; full
    size in bench/bench_certify.py) seeded with them; the search beats none of them beyond the
    tolerance (0.1 % in q, 5 ft in the lowest deployment)."""
    from nrv_design import certified as C
    from nrv_design.search import build, search_worst_case
    r = {s: ocp.solve_inner_ocp(m, design, s, starts=("riding",), refly=False) for s in ("max", "min", "hmin")}
    sr = search_worst_case(m, design, sense="all", size=240, seed=5, seeds_histories=[x.history() for x in r.values()])
    cands = {"ocp": {s: [(x.history(), {}, {})] for s, x in r.items()},
             "search": {s: [(build([sr.best(s)]), {}, {})] for s in ("max", "min", "hmin")},
             "boundary": C.boundary_candidates()}
    cert = C.certify_at(m, design, cands)
    assert set(cert.optimiser_beaten) == {"max", "min", "hmin"}
    assert not any(cert.optimiser_beaten.values()), cert.margin_pct
