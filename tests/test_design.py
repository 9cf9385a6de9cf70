"""Tests of nrv_design (inner sin^2 problems, outer design, Pontryagin/adjoint, design file, CLI)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nrv_sim import units as u
from nrv_sim.config import load_mission
from nrv_sim.errors import InputError

from nrv_design.core import PAPER, Q_REF_PA, fly
from nrv_design.inner import InnerOptions, history_from_b, solve_inner
from nrv_design.outer import OuterOptions, solve_outer
from nrv_design import worstcase
from nrv_sim import designfile
from nrv_design.pontryagin import adjoint_gradient_sin2, verify

ROOT = Path(__file__).resolve().parent.parent
#: the default certified design and its certified worst case (value, abs tolerance), as README.md
#: and docs/design.md quote them; tests/test_docs_numbers.py holds docs/generated/numbers.json to these
CERTIFIED = {"gamma0_deg": (-25.828, 1e-3), "t_sep_s": (3.321, 1e-3), "t_cd_s": (7.890, 1e-3),
             "q_max_psf": (2422.0, 0.1), "q_min_psf": (563.1, 0.1)}


@pytest.fixture(scope="module")
def m():
    return load_mission()


@pytest.fixture(scope="module")
def inner(m):
    return solve_inner(m, PAPER, InnerOptions(starts=1, maxiter=12, rtol=1e-7))


def test_inner_structure_found_after_separation(inner):
    # found from the flown history, not assumed: after separation the max-q extremal sits on
    # C_A_min and the min-q extremal on C_A_max (the paper's finding)
    assert inner.best["max"].structure["after"] in ("min",) or inner.best["max"].structure["frac_after"] < 0.2
    assert inner.best["min"].structure["after"] == "max"
    assert inner.best["max"].q_pa > inner.best["min"].q_pa


def test_inner_at_least_as_extreme_as_boundary_cases(inner):
    c = inner.checks
    # the optimiser must not do worse than the paper's boundary structure (2 % slack for 12 iterations)
    assert u.pa_to_psf(inner.best["max"].q_pa) >= 0.98 * c["q_bounds_max_min_psf"]
    assert u.pa_to_psf(inner.best["min"].q_pa) <= 1.02 * c["q_bounds_min_max_psf"]


def test_between_check(inner):
    c = inner.checks
    assert c["between"]
    assert u.pa_to_psf(inner.best["min"].q_pa) < c["q_all_max_psf"] < c["q_all_min_psf"] < u.pa_to_psf(inner.best["max"].q_pa)


def test_adjoint_gradient_matches_finite_differences(m):
    b = np.array([0.9, 0.3, -0.2, 0.7, 0.2, 0.1])
    cs, _ = verify(m, PAPER, [history_from_b(b, 2)], ["max"], max_step_s=0.01)
    ga = adjoint_gradient_sin2(cs[0], b, 2)
    h = 1e-3
    B = np.vstack([b] + [b + h * e for e in np.eye(6)] + [b - h * e for e in np.eye(6)])
    fl = fly(m, history_from_b(B, 2), gamma0_deg=PAPER.gamma0_deg, t_sep_s=PAPER.t_sep_s, t_cd_s=PAPER.t_cd_s,
             threshold_g=PAPER.threshold_g, n=13, rtol=1e-10)
    q = -fl.state("chute_deploy")["q_pa"] / Q_REF_PA
    gf = (q[1:7] - q[7:]) / (2 * h)
    assert abs(cs[0].J - q[0]) < 1e-5
    np.testing.assert_allclose(ga, gf, rtol=0.02, atol=2e-3)


def test_pontryagin_after_separation(m):
    from nrv_sim.history import BoundSelect
    cs, _ = verify(m, PAPER, [BoundSelect("max", "min"), BoundSelect("min", "max")], ["max", "min"], max_step_s=0.02)
    for c in cs:
        # after separation the boundary extremals satisfy the minimum principle
        assert c.agreement_after >= 0.99
        # before separation they do not with these tables (documented in docs/design.md): sigma
        # changes sign at the arming instant
        assert any(abs(s - c.t_arm_s) < 0.05 for s in c.switches_s)


@pytest.fixture(scope="module")
def outer(m):
    return solve_outer(m, PAPER, OuterOptions())


def test_outer_respects_constraints(outer):
    d = outer.design
    assert -30 - 1e-9 <= d.gamma0_deg <= -25 + 1e-9
    assert d.t_cd_s > 0
    assert d.t_sep_s >= outer.peak_delay_s - 1e-3
    # an active constraint: feasible to the solver's own tolerance (1e-3 ft, nrv_design/outer.py)
    assert outer.h_max_ft >= 1500 - 1e-3 and outer.h_min_ft >= 1500 - 1e-3
    assert outer.q_min_psf < 2000 < outer.q_max_psf
    G0 = (2474.7 - 2000) ** 2 + (752.3 - 2000) ** 2
    assert outer.G <= G0 * 1.05     # no worse than the paper's design point (within table drift)


def _doc(m):
    return {"schema": designfile.SCHEMA, "flight_spec": designfile.flight_spec_of(m, PAPER), "predicted": {"q_max_psf": 2400.0, "q_min_psf": 730.0, "q_max_pa": 1.1e5,
                                                 "q_min_pa": 3.5e4, "h_deploy_q_max_m": 2000.0,
                                                 "h_deploy_q_min_m": 1700.0, "h_deploy_q_max_ft": 6561.7,
                                                 "h_deploy_q_min_ft": 5577.4},
            "G": 1.7e6, "provenance": {"data_hash": m.data_hash(), "hashes": m.hashes()}}


def test_designfile_roundtrip_and_refusals(m, tmp_path):
    p = designfile.write_design(_doc(m), tmp_path / "sub" / "d.json")
    assert designfile.design_point(designfile.load_design(p, m))["t_cd_s"] == 8.14
    assert not list((tmp_path / "sub").glob("*.tmp"))
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema": "nrv-design/2", "flight_spec": ')
    with pytest.raises(InputError) as e:
        designfile.load_design(bad, m)
    assert "\n" not in str(e.value) and "bad.json" in str(e.value)
    d = _doc(m)
    d["flight_spec"]["timer"]["t_cd_s"] = "soon"
    designfile.write_design(d, bad)
    with pytest.raises(InputError, match="flight_spec.timer.t_cd_s"):
        designfile.load_design(bad, m)
    for value, reason in ((600.0, "300"), (0.0, "> 0")):       # the timer's own limits, the one range
        d = _doc(m)
        d["flight_spec"]["timer"]["t_cd_s"] = value
        designfile.write_design(d, bad)
        with pytest.raises(InputError, match=f"flight_spec.timer.t_cd_s.*{reason}"):
            designfile.load_design(bad, m)
    d = _doc(m)
    d["flight_spec"]["hardware"]["dwell_s"] = -1.0                # the whole flight, with the mission
    designfile.write_design(d, bad)
    with pytest.raises(InputError, match="flight_spec: hardware.dwell_s"):
        designfile.load_design(bad, m)
    d = _doc(m)
    d.update(schema="nrv-design/1", timer={"threshold_g": 35.0, "t_sep_s": 2.5, "t_cd_s": 8.14})
    designfile.write_design(d, bad)
    with pytest.raises(InputError, match="earlier version: make it again"):
        designfile.load_design(bad, m)
    d = _doc(m)
    d["provenance"]["data_hash"] = "0" * 64
    designfile.write_design(d, bad)
    with pytest.raises(InputError, match="data_hash"):
        designfile.load_design(bad, m)


def _cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "nrv_design.optimize", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def test_cli_help_documents_options():
    r = _cli("--help")
    assert r.returncode == 0
    for opt in ("--objective", "--density-unc", "--gamma0-range-deg", "--gamma0-deg", "--out", "--figures", "--json",
                "--clock-ppm", "--threshold-unc-g", "--starts", "--degree"):
        assert opt in r.stdout


@pytest.mark.parametrize("args", [["--gamma0-deg", "5"], ["--objective", "best"], ["--t-cd-s", "x"],
                                  ["--starts", "-1"]])
def test_cli_bad_input_exit_2(args):
    r = _cli(*args)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_cli_json(tmp_path):
    out = tmp_path / "design.json"
    r = _cli("--json", "--quiet", "--method", "paper", "--no-certify", "--skip-initial-inner", "--out", str(out))
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for k in ("method", "gamma0_deg", "t_sep_s", "t_cd_s", "threshold_g", "q_max_psf", "q_min_psf", "h_deploy_q_max_ft",
              "h_deploy_q_min_ft", "G", "all_pass", "certified", "certification", "methods", "wall_s"):
        assert k in d
    assert d["method"] == "paper" and d["certified"] is False and isinstance(d["all_pass"], bool)
    pm = d["methods"]["paper"]
    for s in ("max", "min"):
        assert pm["extremals"][s]["before"] in ("max", "min", "mixed")
        assert pm["extremals"][s]["after"] in ("max", "min", "mixed")
    # per-phase Pontryagin agreement: after separation the paper's structure holds
    assert pm["pontryagin_agreement"]["boundary_max"]["after_separation"] > 0.99
    # the top level is the chosen design and the worst case its histories give (never milder than
    # the paper structure's own numbers)
    assert d["q_max_psf"] >= pm["q_max_psf"] - 0.5 and d["q_min_psf"] <= pm["q_min_psf"] + 0.5
    doc = designfile.load_design(out, load_mission())
    assert designfile.design_point(doc)["t_sep_s"] == d["t_sep_s"]
    assert "timer" not in doc and "gamma0_deg" not in doc          # the flight once: in flight_spec
    assert worstcase.verify_design(load_mission(), doc, str(out))["all_pass"] is d["all_pass"]


def test_cli_default_certified_method_runs_to_its_design(tmp_path):
    """The default run (``python -m nrv_design.optimize``, the certified method) end to end: it
    finishes and gives the design and certified worst case the README records. Session 18 found
    it stopping with a RuntimeError after a few seconds (a command the kernel executed within the
    time tolerance before its deadline was refused by the check of the timer's events: fixed in
    ``Flight._told``); no test ran the default method whole before."""
    out = tmp_path / "design.json"
    r = _cli("--json", "--quiet", "--out", str(out), timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    d = json.loads(r.stdout)
    assert d["method"] == "certified" and d["certified"] is True
    for k, (value, tol) in CERTIFIED.items():
        assert d[k] == pytest.approx(value, abs=tol), k
    # seeded from the paper's point and every boundary-structure basin (issue 32): all reach one
    # certified basin, whose design is the answer
    bs = d["basins"]
    assert bs[0]["chosen"] and bs[0]["feasible"]
    assert {"paper_table3", "start", "boundary_basin_1", "boundary_basin_2"} <= set(bs[0]["starts"])
    assert bs[0]["design"]["gamma0_deg"] == d["gamma0_deg"] and bs[0]["contains_paper_point"]
    assert len(d["methods"]["certified"]["boundary_basins"]) == 2
    doc = designfile.load_design(out, load_mission())
    assert designfile.design_point(doc)["t_sep_s"] == d["t_sep_s"]
    assert "timer" not in doc and "gamma0_deg" not in doc          # the flight once: in flight_spec


@pytest.mark.parametrize("args,option", [(["--window-psf", "2400", "800"], "--window-psf"),
                                         (["--window-psf", "nan", "2400"], "--window-psf")])
def test_cli_bad_window_refused_at_once(args, option, tmp_path):
    out = tmp_path / "d.json"
    r = _cli(*args, "--out", str(out), timeout=30)
    assert r.returncode == 2 and option in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_cli_out_directory_refused_before_work(tmp_path):
    r = _cli("--out", str(tmp_path), timeout=30)
    assert r.returncode == 2 and "--out" in r.stderr and "Traceback" not in r.stderr
