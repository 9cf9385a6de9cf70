"""The adversary's C_A history interface (RuleContext, PhaseFraction, RideThreshold, step tables
with jumps) and the independent worst-case search (nrv_design.certify)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nrv_sim import units as u
from nrv_sim.config import DEFAULT_MISSION, load_mission
from nrv_sim.errors import InputError
from nrv_sim.flight import fly as fly_one
from nrv_sim.history import (BoundSelect, LaneBlocks, PhaseFraction, PiecewiseFraction, RIDE_MARGIN_G, RideThreshold,
                             Sin2Poly, load_tabulated)
from nrv_design.core import Design, fly
from nrv_design.history_ext import BangBang

ROOT = Path(__file__).resolve().parent.parent
DECOMP = dict(gamma0_deg=-27.57, t_sep_s=2.55, t_cd_s=8.19, threshold_g=35.0)


@pytest.fixture(scope="module")
def mission():
    return load_mission(DEFAULT_MISSION)


def _q(fl, i=0):
    return float(u.pa_to_psf(fl.state("chute_deploy")["q_pa"][i]))


def test_riding_history_beats_paper_structure_and_bang_bang(mission):
    """The reviewer's history (issue 10): ride A_x just under 35 g before arming, C_A_min for 1.8 s
    after arming, then C_A_max to deployment: ~641.4 psf, below the paper structure (min before,
    max after: 726 psf) and the bang-bang q_min (659.0 psf, switches 6.5037 / 9.5126 s)."""
    ride = RideThreshold(armed=([1.8], [0.0, 1.0]), sep=((), [1.0]))
    fl = fly(mission, ride, record=True, **DECOMP)
    q_ride = _q(fl)
    assert q_ride == pytest.approx(641.4, abs=0.5)          # measured 641.12 psf (margin 1e-3 g)
    paper = _q(fly(mission, BoundSelect("min", "max"), **DECOMP))
    # bang-bang: C_max until just before the C_max flight would arm (the infimum is this limit)
    t_arm_max = fly(mission, BoundSelect("max", "max"), **DECOMP).t_s("armed")[0]
    bb = _q(fly(mission, BangBang(["max", "min", "max"], [t_arm_max - 1e-4, 9.5126], ["max"], []), **DECOMP))
    assert bb == pytest.approx(659.0, abs=0.3)
    assert q_ride < bb - 15 and q_ride < paper - 80
    # the rule rides BELOW the level by its margin and arms only when even C_A_min reaches 35 g
    tr = fl.trajectory(0)
    t_arm = fl.t_s("armed")[0]
    pre = tr["t_s"] < t_arm
    assert tr["ax_g"][pre].max() <= 35.0 - RIDE_MARGIN_G + 1e-9
    f = (tr["ca"] - tr["ca_min"]) / (tr["ca_max"] - tr["ca_min"])
    riding = pre & (f > 1e-6) & (f < 1 - 1e-6)
    assert riding.sum() >= 3 and np.allclose(tr["ax_g"][riding], 35.0 - RIDE_MARGIN_G, atol=1e-8)
    at = fl.state("armed")
    assert at["ca"][0] == pytest.approx(at["ca_min"][0], rel=1e-9)      # armed on C_A_min: latest possible


def test_phase_relative_schedule_matches_absolute(mission):
    """PhaseFraction with absolute references is the PiecewiseFraction of the same switches
    (identical q); schedules relative to arming/separation move with the events; old-style
    histories inside LaneBlocks fly bit-identically to themselves alone."""
    pw = PiecewiseFraction([0.0, 6.0, 9.0, 60.0], [[1.0, 0.0, 1.0]])
    pf = PhaseFraction(([6.0, 9.0], [1.0, 0.0, 1.0]), ([6.0, 9.0], [1.0, 0.0, 1.0]), ([6.0, 9.0], [1.0, 0.0, 1.0]),
                       armed_ref="start", sep_ref="start")
    rel = PhaseFraction(((), [1.0]), ([0.5], [0.0, 1.0]), ([2.0], [0.0, 1.0]))
    hs = LaneBlocks([pw, pf, rel, BoundSelect("max", "min")], [1, 1, 1, 1])
    fl = fly(mission, hs, n=4, **DECOMP)
    assert _q(fl, 0) == pytest.approx(_q(fl, 1), abs=1e-9)
    alone = fly(mission, BoundSelect("max", "min"), **DECOMP)
    assert fl.state("chute_deploy")["q_pa"][3] == alone.state("chute_deploy")["q_pa"][0]
    # relative schedule == the absolute one placed at the flown arming / separation instants
    t_sep = fl.t_s("separation")[2]
    ab = PhaseFraction(((), [1.0]), ([0.5], [0.0, 1.0]), ([t_sep + 2.0], [0.0, 1.0]), sep_ref="start")
    fa = fly(mission, ab, **DECOMP)
    assert _q(fa) == pytest.approx(_q(fl, 2), abs=1e-6)


def _write(p, text):
    p.write_text(text)
    return p


def test_step_table_jump_is_an_event(mission, tmp_path):
    """Two rows with one t_s are a jump: the flight ends a step on it and matches the equivalent
    PiecewiseFraction to 1e-6 psf."""
    csv = _write(tmp_path / "steps.csv", "# max, min from 6.4 s, max from 9.5 s\nt_s,ca_fraction\n"
                 "0,1\n6.4,1\n6.4,0\n9.5,0\n9.5,1\n40,1\n")
    tab = load_tabulated(csv)
    assert tab.jumps.tolist() == [6.4, 9.5]
    assert tab.next_breakpoint(np.array([0.0, 6.4, 7.0, 9.5]), np.zeros(4, int)).tolist() == [6.4, 9.5, 9.5, np.inf]
    assert tab.raw(np.array([6.4 - 1e-9, 6.4, 9.5 - 1e-9, 9.5])).tolist() == [1.0, 0.0, 0.0, 1.0]
    kw = dict(gamma0_deg=-27.57, t_sep_s=2.55, t_cd_s=8.19, stop="chute", record=False)
    q_tab = fly_one(mission, history=tab, **kw).summary["deployment"]["q_psf"]
    q_pw = fly_one(mission, history=PiecewiseFraction([0, 6.4, 9.5, 40], [[1, 0, 1]]), **kw).summary["deployment"]["q_psf"]
    assert abs(q_tab - q_pw) < 1e-6
    # without the jump rows (a ramp between 6.4 and 6.4 + 1e-3 s) the answer differs
    ramp = _write(tmp_path / "ramp.csv", "t_s,ca_fraction\n0,1\n6.4,1\n6.401,0\n9.5,0\n9.501,1\n40,1\n")
    q_ramp = fly_one(mission, history=load_tabulated(ramp), **kw).summary["deployment"]["q_psf"]
    assert abs(q_ramp - q_pw) > 1e-3


@pytest.mark.parametrize("text, words", [
    ("t_s,ca_fraction\n0,1\n5,1\n5,0\n5,1\n9,1\n", "three rows with one time"),
    ("t_s,ca_fraction\n0,1\n0,0\n9,1\n", "a jump at t_s = 0"),
    ("t_s,ca_fraction\n0,1\n5,1\n4,0\n", "not strictly increasing"),
])
def test_bad_step_tables_one_line(tmp_path, text, words):
    p = _write(tmp_path / "bad.csv", text)
    with pytest.raises(InputError) as e:
        load_tabulated(p)
    assert words in str(e.value) and str(p) in str(e.value) and "\n" not in str(e.value)
    r = subprocess.run([sys.executable, "-m", "nrv_sim", "fly", "--ca-history", str(p)], capture_output=True,
                       text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and r.stdout == "" and words in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.fixture(scope="module")
def small_search(mission):
    from nrv_design.search import search_worst_case
    d = Design(-27.57, 2.55, 8.19)
    a = search_worst_case(mission, d, size=60, seed=3, refine_iters=1, refine_top=1)
    b = search_worst_case(mission, d, size=60, seed=3, refine_iters=1, refine_top=1)
    return a, b


def test_search_is_deterministic(small_search):
    a, b = small_search
    assert a.q_max_psf == b.q_max_psf and a.q_min_psf == b.q_min_psf
    assert a.max.history == b.max.history and a.min.history == b.min.history
    assert a.q_max_psf > a.boundary["q_max_psf"] and a.q_min_psf < a.boundary["q_min_psf"]
    d = a.to_dict()
    assert d["schema"] == "nrv-certify/1" and d["provenance"]["data_hash"] and d["trajectories"] >= 120
    json.dumps(d, allow_nan=False)


def test_worst_case_csv_reproduces_with_the_cli(small_search, tmp_path):
    from nrv_design.search import export_tables
    res = export_tables(small_search[0], tmp_path)
    for s in ("max", "min"):
        ex = getattr(res, s)
        assert abs(ex.table_gap_psf) < 0.1
        args = ex.cli.split()[3:]          # after "python -m nrv_sim"
        r = subprocess.run([sys.executable, "-m", "nrv_sim", *args], capture_output=True, text=True, cwd=ROOT, timeout=120)
        assert r.returncode == 0, r.stderr
        q = json.loads(r.stdout)["deployment"]["q_psf"]
        assert abs(q - ex.q_psf) < 0.1, (s, q, ex.q_psf)
        assert len(load_tabulated(ex.csv).jumps) >= 2          # arming and separation at least


def test_search_refines_an_injected_history(mission):
    """seeds_histories: the caller's candidate is flown and refined; the answer is never worse."""
    from nrv_design.search import search_worst_case
    seed = RideThreshold(armed=([1.5], [0.0, 1.0]), sep=((), [1.0]))
    q_seed = _q(fly(mission, seed, **DECOMP))
    r = search_worst_case(mission, Design(-27.57, 2.55, 8.19), sense="min", size=40, seed=1, refine_iters=1,
                          seeds_histories=[seed, Sin2Poly([[1.57, 0, 0]], [[0, 0, 0]])])
    assert r.q_min_psf <= q_seed + 0.05 and r.max is None
    assert r.families["seed"]["n"] == 2


def test_certify_cli_errors(tmp_path):
    def run(*a):
        return subprocess.run([sys.executable, "-m", "nrv_design.certify", *a], capture_output=True, text=True,
                              cwd=ROOT, timeout=120)
    for args, words in ((("--size", "2"), "--size"), (("--design", str(tmp_path / "none.json")), "design file not found"),
                        (("--out", str(tmp_path / "nodir")), "output directory does not exist"),
                        (("--t-cd-s", "-1"), "--t-cd-s"), (("--workers", "2", "--no-cluster"), "at most one"),
                        (("--scheduler", "http://x"), "--scheduler"), (("--chunk-size", "0"), "--chunk-size")):
        r = run(*args)
        assert r.returncode == 2 and words in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_certify_cli_design_file_json_and_tables(tmp_path, mission):
    """--design FILE (nrv-design/2) with --json and --out: the schema, the design read from the
    file, both step tables written."""
    from nrv_sim.designfile import write_design
    from nrv_design.core import Design
    from nrv_sim.designfile import SCHEMA, flight_spec_of
    doc = {"schema": SCHEMA, "flight_spec": flight_spec_of(mission, Design(-27.73, 3.42, 7.79, 35.0)), "G": 2.05e6,
           "predicted": {"q_max_psf": 2237.7, "q_min_psf": 588.0, "q_max_pa": u.psf_to_pa(2237.7),
                         "q_min_pa": u.psf_to_pa(588.0), "h_deploy_q_max_m": 1300.0, "h_deploy_q_min_m": 900.0,
                         "h_deploy_q_max_ft": u.m_to_ft(1300.0), "h_deploy_q_min_ft": u.m_to_ft(900.0)},
           "provenance": {"data_hash": mission.data_hash(), "hashes": mission.hashes()}}
    f = write_design(doc, tmp_path / "design.json")
    r = subprocess.run([sys.executable, "-m", "nrv_design.certify", "--design", str(f), "--size", "40", "--seed", "2",
                        "--refine-iters", "1", "--json", "--quiet", "--out", str(tmp_path)],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["schema"] == "nrv-certify/1" and d["design"]["t_sep_s"] == 3.42 and d["design"]["gamma0_deg"] == -27.73
    assert d["q_min_psf"] < d["boundary"]["q_min_psf"] and d["q_max_psf"] >= d["boundary"]["q_max_psf"] - 1e-6
    for s in ("max", "min"):
        assert Path(d[s]["csv"]).is_file() and abs(d[s]["table_gap_psf"]) < 0.1


def test_search_with_corners(mission):
    """Corners (here density +/-10 %, threshold +/-1 g): lanes draw vertices, the best candidates are
    swept over every vertex; the worst case names its vertex and widens the nominal range."""
    from nrv_design.search import cli_args, search_worst_case
    d = Design(-27.57, 2.55, 8.19)
    r = search_worst_case(mission, d, size=60, seed=4, refine_iters=1, corners={"density": 0.1, "threshold_g": 1.0})
    assert set(r.min.corner) == {"density", "threshold_g"} and set(r.max.corner) == {"density", "threshold_g"}
    assert r.q_min_psf < r.boundary["q_min_psf"] - 50 and r.q_max_psf > r.boundary["q_max_psf"] + 50
    assert "corners" in r.phase_s
    a = cli_args(d, r.min.corner)
    assert "--density-scale" in a and "--threshold-offset-g" in a
    assert cli_args(d, {"mass": 0.02}) is None


# --- the sampling in chunks on the campaigns' runners (issue 14) ---------------------------------

VOLATILE = ("wall_s", "phase_s", "phase_cpu_s", "cpu_s", "provenance", "runner")


def _numbers(d: dict) -> dict:
    return {k: v for k, v in d.items() if k not in VOLATILE}


def test_search_in_chunks_of_one_is_the_one_stream_search(mission, small_search):
    """A search that fits one chunk gives on a runner what the library call without one gives
    (nrv_design.optimize's): the same candidates, the same numbers, bit for bit."""
    from nrv_design.search import search_worst_case
    from nrv_sim.tools.campaign.runner import InProcess
    r = search_worst_case(mission, Design(-27.57, 2.55, 8.19), size=60, seed=3, refine_iters=1, refine_top=1,
                          runner=InProcess())
    a = small_search[1].to_dict()          # [0] gets its step tables written by another test
    d = r.to_dict()
    assert "runner" not in a and d["runner"]["name"] == "in-process" and d["runner"]["chunks"] == 1
    assert _numbers(d) == _numbers(a)


def test_certify_on_the_embedded_cluster_is_the_in_process_search_bit_for_bit():
    """4 chunks of 50 histories: --no-cluster and an embedded LocalCluster of 2 workers agree in
    every number and every history of the JSON (chunk results merge in any arrival order)."""
    args = ["--size", "200", "--chunk-size", "50", "--refine-iters", "1", "--seed", "5", "--json", "--quiet"]
    out = {}
    for how in (["--no-cluster"], ["--workers", "2"]):
        r = subprocess.run([sys.executable, "-m", "nrv_design.certify", *args, *how], capture_output=True, text=True,
                           cwd=ROOT, timeout=600)
        assert r.returncode == 0, r.stderr
        out[how[0]] = json.loads(r.stdout)
    a, b = out["--no-cluster"], out["--workers"]
    assert a["runner"]["name"] == "in-process" and b["runner"]["name"].startswith("dask LocalCluster")
    assert a["runner"]["chunks"] == b["runner"]["chunks"] == 4 and a["trajectories"] == b["trajectories"]
    assert _numbers(a) == _numbers(b)
