"""Monte Carlo dispersions (python -m nrv_sim.montecarlo): each lane is an ordinary flight."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nrv_sim import units as u
from nrv_sim.config import load_mission
from nrv_sim.flight import fly
from nrv_sim.history import Sin2Poly
from nrv_sim.tools.campaign.stats import wilson
from nrv_sim.tools.montecarlo import DEFAULTS, fly_dispersed

ROOT = Path(__file__).resolve().parent.parent


def test_each_lane_is_the_single_flight_with_its_inputs():
    m = load_mission()
    x, fl = fly_dispersed(m, 12, 7, dict(DEFAULTS), threshold_g=35.0, t_sep_s=2.5, t_cd_s=8.14, gamma0_deg=-27.55,
                          rtol=1e-9)
    from nrv_sim.batch import Flight
    from nrv_sim.flight import make_timer
    from nrv_sim.hardware import HardwareModel
    for i in (0, 5, 11):
        hw = HardwareModel(clock_drift_ppm=float(x["clock_drift_ppm"][i]), threshold_offset_g=float(x["threshold_offset_g"][i]))
        one = Flight(m, 1, timer=make_timer(m, 1, threshold_g=35.0, t_sep_s=2.5, t_cd_s=8.14, hardware=hw),
                     history=Sin2Poly([[math.asin(math.sqrt(x["f_before"][i]))]], [[math.asin(math.sqrt(x["f_after"][i]))]]),
                     gamma0_rad=u.deg_to_rad(float(x["gamma0_deg"][i])), velocity0_mps=float(x["velocity0_mps"][i]),
                     density_scale=float(x["density_scale"][i]), mass_scale=float(x["mass_scale"][i]),
                     stop="chute", rtol=1e-9).run()
        assert one.ev_state["chute_deploy"]["q_pa"][0] == pytest.approx(fl.state("chute_deploy")["q_pa"][i], rel=1e-12)
        assert one.ev_t["armed"][0] == pytest.approx(fl.t_s("armed")[i], abs=1e-12)
    # and the offline CLI path (English units round trip) agrees to the integrator tolerance
    r = fly(m, history=Sin2Poly([[math.asin(math.sqrt(x["f_before"][0]))]], [[math.asin(math.sqrt(x["f_after"][0]))]]),
            gamma0_deg=float(x["gamma0_deg"][0]), velocity0_fps=u.mps_to_fps(float(x["velocity0_mps"][0])),
            density_scale=float(x["density_scale"][0]), mass_scale=float(x["mass_scale"][0]),
            hardware=HardwareModel(clock_drift_ppm=float(x["clock_drift_ppm"][0]),
                                   threshold_offset_g=float(x["threshold_offset_g"][0])),
            stop="chute", record=False, rtol=1e-9)
    assert r.deployment.q_pa == pytest.approx(fl.state("chute_deploy")["q_pa"][0], rel=1e-5)


def test_seeded_and_within_the_worst_case():
    m = load_mission()
    kw = dict(threshold_g=35.0, t_sep_s=2.5, t_cd_s=8.14, gamma0_deg=-27.55)
    zero = {k: 0.0 for k in DEFAULTS}
    a = fly_dispersed(m, 200, 3, zero, **kw)[1].state("chute_deploy")["q_pa"]
    b = fly_dispersed(m, 200, 3, zero, **kw)[1].state("chute_deploy")["q_pa"]
    assert np.array_equal(a, b)
    # with only the C_A band dispersed, every q lies inside the paper-structure extremes
    # (constant fractions per segment are admissible histories of the inner problem)
    from nrv_sim.paper import fly_paper_cases
    q_ext, _, _ = fly_paper_cases(m, rtol=1e-8)
    assert np.all(a <= q_ext[2] * (1 + 1e-6)) and np.all(a >= q_ext[3] * (1 - 1e-6))


def test_wilson_interval():
    lo, hi = wilson(0, 100)
    assert lo == 0.0 and hi == pytest.approx(0.0370, abs=5e-4)
    lo, hi = wilson(50, 100)
    assert lo == pytest.approx(0.4038, abs=5e-4) and hi == pytest.approx(0.5962, abs=5e-4)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "nrv_sim.montecarlo", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)


def test_cli_json_parquet_plot(tmp_path):
    """The command is a campaign (here in-process): --json keeps its keys, per-flight results go to
    --parquet, --csv is refused with one line naming --parquet and writes nothing."""
    c, p, pq = tmp_path / "mc.csv", tmp_path / "mc.png", tmp_path / "pq"
    r = _cli("--n", "300", "--no-cluster", "--json", "--parquet", str(pq), "--plot", str(p))
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["schema"] == "nrv-montecarlo/1" and d["n"] == 300 and d["campaign"]["runner"] == "in-process"
    assert d["q_deploy_psf"]["n"] == 300 and d["q_deploy_psf"]["min"] <= d["q_deploy_psf"]["median"] <= d["q_deploy_psf"]["max"]
    fp = d["failure_probability"]
    assert fp["any"]["count"] >= max(v["count"] for k, v in fp.items() if k != "any")
    assert len(d["provenance"]["data_hash"]) == 64
    import pyarrow.dataset as ds
    assert ds.dataset(str(pq)).to_table(columns=["flight"]).num_rows == 300
    assert p.read_bytes()[:4] == b"\x89PNG"
    r = _cli("--n", "300", "--no-cluster", "--csv", str(c))
    assert r.returncode == 2 and "--csv" in r.stderr and "--parquet" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not c.exists()


@pytest.mark.parametrize("args, words", [(["--n", "0"], "--n"), (["--density-sigma", "-1"], "--density-sigma"),
                                         (["--gamma0-deg", "3"], "--gamma0-deg"), (["--t-cd-s", "-2"], "--t-cd-s = -2.0")])
def test_cli_bad_input(args, words):
    r = _cli(*args)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and words in r.stderr
