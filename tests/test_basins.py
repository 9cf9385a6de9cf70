"""The global outer search of ``--method paper`` (issue 32, "Table 3, robustly"): a batched grid,
every basin polished and reported, the answer independent of the start."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nrv_sim.config import load_mission

from nrv_design.core import PAPER, Design
from nrv_design.outer import GridOptions, OuterOptions, _grid_descent, search_outer, solve_outer

ROOT = Path(__file__).resolve().parent.parent
TOL = np.array([0.01, 0.01, 0.01])          # deg, s, s: the reproducibility
#: three starts: the paper's Table 3 point, one that SLSQP alone takes to the gamma0 = -30 deg
#: corner, one near the -25 deg bound
STARTS = ((-27.55, 2.5, 8.14), (-29.5, 2.4, 9.0), (-25.5, 4.0, 7.0))
#: the best basin of ``--method paper`` (its answer) with the shipped tables (value, abs tolerance),
#: as README.md and docs/design.md quote it; tests/test_docs_numbers.py holds
#: docs/generated/numbers.json to it
BASIN_1 = {"gamma0_deg": (-25.0, 1e-6), "t_sep_s": (5.020, 0.01), "t_cd_s": (6.384, 0.01)}


@pytest.fixture(scope="module")
def m():
    return load_mission()


def _z(d):
    return np.array([d["gamma0_deg"], d["t_sep_s"], d["t_cd_s"]]) if isinstance(d, dict) else \
        np.array([d.gamma0_deg, d.t_sep_s, d.t_cd_s])


@pytest.fixture(scope="module")
def searches(m):
    """search_outer from the default start with each of STARTS added (a fresh evaluator each)."""
    return [search_outer(m, PAPER, OuterOptions(), GridOptions(), outer_starts=[z], paper_point=PAPER)
            for z in STARTS]


def test_default_design_same_from_three_starts(searches):
    z = [_z(r.design) for r in searches]
    for zk in z[1:]:
        assert np.all(np.abs(zk - z[0]) <= TOL), (z[0], zk)
    # and the basin table itself: the same basins, in the same order, to the same tolerance
    tables = [[_z(b["design"]) for b in r.extra["basins"]] for r in searches]
    assert all(len(t) == len(tables[0]) for t in tables)
    for t in tables[1:]:
        for a, b in zip(t, tables[0]):
            assert np.all(np.abs(a - b) <= TOL)


def test_basin_list_holds_the_default_as_its_best(searches):
    for r in searches:
        bs = r.extra["basins"]
        assert bs[0]["chosen"] and sum(b["chosen"] for b in bs) == 1
        assert np.all(np.abs(_z(bs[0]["design"]) - _z(r.design)) <= 1e-9)
        assert all(b["G"] >= bs[0]["G"] for b in bs if b["feasible"])
        # every basin's optimum is a local optimum the polish stood still on, within the merge tolerance
        for b in bs:
            assert np.all(np.array(b["polished_spread"]) <= TOL)
        # the grid's feasible columns are all accounted for by the basins
        gr = r.extra["search"]["grid"]
        assert sum(b["grid_points"] for b in bs) == gr["feasible_columns"]


def test_paper_point_basin_and_the_landscape(searches):
    """With the shipped tables: the Table 3 point and the default start converge to the
    gamma0 = -25 deg / 1500 ft basin (the best); the paper's analogue, t_sep on its bound,
    is a second basin at the gamma0 = -30 deg corner."""
    bs = searches[0].extra["basins"]
    holders = [b for b in bs if b["contains_paper_point"]]
    assert len(holders) == 1 and holders[0]["contains_start"]
    best = bs[0]
    assert holders[0] is best
    for k, (value, tol) in BASIN_1.items():
        assert best["design"][k] == pytest.approx(value, abs=tol), k
    assert "deployment altitude (q_min extremal) >= 1500 ft" in best["active_constraints"]
    corner = [b for b in bs if abs(b["design"]["gamma0_deg"] + 30.0) < 1e-6]
    assert len(corner) == 1 and "t_sep >= arming-to-peak-q" in corner[0]["active_constraints"]
    assert corner[0]["G"] > best["G"]


def test_the_start_alone_would_decide_the_answer(m, searches):
    """What the search removes: SLSQP alone from the second start ends in the -30 deg corner,
    while the search with that start added still gives the best basin."""
    alone = solve_outer(m, Design(*STARTS[1]), OuterOptions())
    assert alone.design.gamma0_deg == pytest.approx(-30.0, abs=1e-6)
    assert alone.G > searches[1].G
    st = [s for s in searches[1].extra["search"]["starts"] if s["label"] == "outer_start"]
    assert len(st) == 1 and st[0]["end"][0] == pytest.approx(-30.0, abs=1e-6)


def test_grid_descent_finds_every_minimum_and_counts_its_points():
    v = np.array([[3.0, 2.0, 3.0, 4.0, 1.5],
                  [4.0, 3.0, 4.0, 3.0, 2.0],
                  [np.inf, 4.0, 5.0, 2.5, 3.0]])
    mins, count = _grid_descent(v)
    assert mins == [(0, 4), (0, 1)]
    assert count[(0, 4)] + count[(0, 1)] == int(np.isfinite(v).sum())
    assert count[(0, 1)] == 7 and count[(0, 4)] == 7      # (2, 2) descends via (2, 3) to (0, 4)


def _cli(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "nrv_design.optimize", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def test_cli_json_lists_the_basins(tmp_path):
    out = tmp_path / "d.json"
    r = _cli("--method", "paper", "--no-certify", "--skip-initial-inner", "--no-verify", "--quiet", "--json",
             "--outer-start", *map(str, STARTS[1]), "--out", str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    d = json.loads(r.stdout)
    bs = d["basins"]
    assert len(bs) >= 2 and bs[0]["chosen"]
    for k in ("design", "G", "q_max_psf", "q_min_psf", "active_constraints", "grid_points", "starts",
              "contains_paper_point", "contains_start"):
        assert k in bs[0]
    assert d["gamma0_deg"] == pytest.approx(bs[0]["design"]["gamma0_deg"], abs=1e-9)
    assert any("outer_start" in b["starts"] for b in bs)
    doc = json.loads(out.read_text())
    assert [b["design"] for b in doc["verification"]["basins"]] == [b["design"] for b in bs]


@pytest.mark.parametrize("args,words", [
    (["--outer-start", "-24", "3", "8"], "GAMMA0_DEG"),
    (["--outer-start", "-27", "nan", "8"], "finite"),
    (["--outer-start", "-27", "3", "0.1"], "T_CD_S"),
    (["--outer-start", "-27", "3"], "expected 3 arguments"),
    (["--outer-grid", "1", "5", "5"], "--outer-grid"),
])
def test_cli_bad_outer_start_refused(args, words, tmp_path):
    out = tmp_path / "d.json"
    r = _cli("--method", "paper", *args, "--out", str(out), timeout=60)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert args[0] in r.stderr and words in r.stderr
    assert not out.exists()


def _fake(z, G, feasible=True):
    """A CertifiedDesignResult standing for one certified SLSQP run that ended at z with G."""
    from nrv_design.nested_certified import CertifiedDesignResult, InnerPoint
    from nrv_sim import units as u
    q = 2000.0 + np.sqrt(G / 2.0)
    pts = {s: InnerPoint(s, u.psf_to_pa(q if s == "max" else 4000.0 - q), 1000.0, np.zeros(3), np.zeros(3), 2.0, None)
           for s in ("max", "min")}
    return CertifiedDesignResult(Design(*z), pts, G, G, ["x"], True, "", 1, 1, [], 1.0, feasible=feasible)


def test_certified_basins_merge_and_choose():
    """The certified seeds' ends: those within the certified merge tolerance are one basin whose
    design is the best FIXED seed's end (boundary basins, paper's point), so an --outer-start
    reaching the same basin with a marginally lower G does not move the design; an infeasible
    end is never chosen; a start reaching a better basin beyond the tolerance is."""
    from nrv_design.nested_certified import CERT_MERGE_TOL, certified_basins
    opt = OuterOptions()
    seeds = [(["boundary_basin_1"], None), (["boundary_basin_2"], None), (["paper_table3", "start"], None),
             (["outer_start"], None), (["outer_start"], None)]
    zA = (-25.8398, 3.3215, 7.8822)
    res = [_fake(zA, 2.242000e6), _fake((-25.8389, 3.3215, 7.8825), 2.242032e6),
           _fake((-25.8276, 3.3212, 7.8901), 2.241809e6), _fake((-25.8300, 3.3210, 7.8890), 2.241700e6),
           _fake((-29.0, 2.5, 8.0), 1.0e6, feasible=False)]
    basins, best = certified_basins(opt, seeds, res)
    feas = [b for b in basins if b["feasible"]]
    assert len(feas) == 1 and len(basins) == 2 and basins[0] is feas[0]
    b = feas[0]
    assert b["chosen"] and b["polishes"] == 4 and b["merge_tol"] == list(CERT_MERGE_TOL)
    assert b["design"]["gamma0_deg"] == -25.8276 and best is res[2]        # the best FIXED end
    assert {"boundary_basin_1", "boundary_basin_2", "paper_table3", "start", "outer_start"} <= set(b["starts"])
    assert not basins[1]["chosen"] and not basins[1]["feasible"]
    # a start that reaches a better basin beyond the tolerance wins
    res[3] = _fake((-25.0, 3.0, 8.0), 2.1e6)
    basins, best = certified_basins(opt, seeds, res)
    assert best is res[3] and basins[0]["chosen"] and basins[0]["starts"] == ["outer_start"]
