"""Worst-case records in the design file: re-flown before a push, forged predictions refused."""
from __future__ import annotations

import copy

import pytest

from nrv_sim import units as u
from nrv_sim.config import load_mission
from nrv_sim.errors import InputError
import numpy as np

from nrv_sim.history import BoundSelect, PhaseFraction, PiecewiseFraction, RideThreshold

from nrv_design import worstcase
from nrv_sim import designfile
from nrv_design.core import PAPER
from nrv_design.history_ext import BangBang


@pytest.fixture(scope="module")
def m():
    return load_mission()


@pytest.fixture(scope="module")
def doc(m):
    wmax = worstcase.record(m, PAPER, "max", BoundSelect("max", "min"), source="boundary")
    wmin = worstcase.record(m, PAPER, "min", BoundSelect("min", "max"), source="boundary")
    return {"schema": designfile.SCHEMA, "flight_spec": designfile.flight_spec_of(m, PAPER),
            "predicted": worstcase.predicted_block(m, wmax, wmin, 2000.0, "boundary"),
            "worst_case": {"max": wmax.to_dict(), "min": wmin.to_dict()},
            "G": 1.0, "provenance": {"data_hash": m.data_hash(), "hashes": m.hashes()}}


def test_record_is_the_paper_case(m, doc):
    # the paper's q_max / q_min boundary cases at its design point (README table: 2475 / 752 psf)
    assert doc["worst_case"]["max"]["q_psf"] == pytest.approx(2475, abs=2)
    assert doc["worst_case"]["min"]["q_psf"] == pytest.approx(752, abs=2)
    assert doc["predicted"]["all_pass"] is False          # 752 < 800 psf


def test_verify_accepts_the_true_file(m, doc, tmp_path):
    p = designfile.write_design(doc, tmp_path / "d.json")
    d = designfile.load_design(p, m)
    r = worstcase.verify_design(m, d, str(p))
    for s in ("max", "min"):
        assert abs(r[s]["diff_psf"]) <= 0.1
    assert r["all_pass"] is False


@pytest.mark.parametrize("field,value,match", [
    ("q_min_pa", +u.psf_to_pa(100.0), "predicted.q_min_pa"),
    ("q_max_pa", -u.psf_to_pa(0.5), "predicted.q_max_pa"),
    ("h_deploy_q_min_m", 50.0, "predicted.h_deploy_q_min_m"),
])
def test_edited_prediction_refused(m, doc, field, value, match):
    d = copy.deepcopy(doc)
    d["predicted"][field] += value
    with pytest.raises(InputError, match=match) as e:
        worstcase.verify_design(m, d, "d.json")
    assert "\n" not in str(e.value)


def test_forged_all_pass_refused(m, doc, tmp_path):
    d = copy.deepcopy(doc)
    d["predicted"]["all_pass"] = True
    with pytest.raises(InputError, match="all_pass"):
        worstcase.verify_design(m, d, "d.json")
    d["predicted"]["all_pass"] = "false"          # a string is not a boolean
    p = designfile.write_design(d, tmp_path / "s.json")
    with pytest.raises(InputError, match="all_pass"):
        designfile.load_design(p, m)


def test_typed_predicted_fields(m, doc, tmp_path):
    d = copy.deepcopy(doc)
    d["predicted"]["h_deploy_q_max_m"] = "high"
    p = designfile.write_design(d, tmp_path / "h.json")
    with pytest.raises(InputError, match="h_deploy_q_max_m") as e:
        designfile.load_design(p, m)
    assert "\n" not in str(e.value)


def test_history_swapped_refused(m, doc):
    d = copy.deepcopy(doc)
    d["worst_case"]["min"]["history"] = {"kind": "bounds", "before": "max", "after": "max"}
    with pytest.raises(InputError, match="worst_case.min"):
        worstcase.verify_design(m, d, "d.json")


def test_missing_worst_case_refused(m, doc):
    d = copy.deepcopy(doc)
    del d["worst_case"]
    with pytest.raises(InputError, match="worst_case"):
        worstcase.verify_design(m, d, "d.json")


@pytest.mark.parametrize("spec,match", [
    ({"kind": "spline"}, "kind"),
    ({"kind": "piecewise_fraction", "edges_s": [0, 1], "frac": [1.5]}, "frac"),
    ({"kind": "piecewise_fraction", "edges_s": [1, 0], "frac": [0.5]}, "edges_s"),
    ({"kind": "bang_bang", "codes_before": ["min", "top"], "switch_before_s": [3.0],
      "codes_after": ["max"], "switch_after_s": []}, "codes_before"),
    ("max", "history"),
])
def test_malformed_history_one_line(spec, match):
    with pytest.raises(InputError, match=match) as e:
        worstcase.history_from_spec(spec, "d.json", "worst_case.max.history")
    assert "\n" not in str(e.value)


def test_spec_roundtrip_is_bit_identical(m):
    hs = [PiecewiseFraction([0, 5, 7.5, 30], [[1.0, 0.3, 0.0]]),
          BangBang([["max", "min"]], [[6.5]], [["max"]], [[]]),
          BoundSelect("min", "max"),
          RideThreshold(armed=((1.8,), (0.0, 1.0)), sep=((), (1.0,))),
          PhaseFraction(pre=((5.0, np.inf), (1.0, 0.4, 0.0)), armed=((0.5,), (0.0, 1.0)), sep=((), (1.0,)))]
    for h in hs:
        w = worstcase.record(m, PAPER, "min", h)
        h2 = worstcase.history_from_spec(w.history)
        r = worstcase.refly(m, PAPER, [h2])[0]
        assert r["q_pa"] == w.q_pa


def test_adversary_parameters_are_flown_and_checked(m):
    w0 = worstcase.record(m, PAPER, "min", BoundSelect("min", "max"))
    w1 = worstcase.record(m, PAPER, "min", BoundSelect("min", "max"), adversary={"density_scale": 1.1})
    assert w1.q_pa != w0.q_pa
    with pytest.raises(InputError, match="density_scale"):
        worstcase.check_adversary({"density_scale": 7.0})
    with pytest.raises(InputError, match="unknown"):
        worstcase.check_adversary({"wind": 1.0})


def test_refly_mixes_rules_that_see_the_flight_with_plain_histories(m):
    """A riding rule (wants the flight's context) and plain histories in one re-flight batch
    give the same q as each flown alone."""
    hs = [BoundSelect("min", "max"), RideThreshold(armed=((1.8,), (0.0, 1.0)), sep=((), (1.0,)))]
    both = worstcase.refly(m, PAPER, hs)
    alone = [worstcase.refly(m, PAPER, [h])[0] for h in hs]
    for b, a in zip(both, alone):
        assert b["q_pa"] == pytest.approx(a["q_pa"], rel=1e-9)


# ----------------------------------------------------------------------------- the lowest deployment
@pytest.fixture(scope="module")
def doc_low(m):
    """A design whose q-extremal histories deploy above 1500 ft while C_A min throughout deploys
    far lower (t_sep 3.516 s: the last session's certified design): the altitude criterion is
    judged on the lowest of the three."""
    from nrv_design.core import Design
    d = Design(-27.805, 3.516, 7.572, 35.0)
    wmax = worstcase.record(m, d, "max", BoundSelect("max", "min"), source="boundary")
    wmin = worstcase.record(m, d, "min", BoundSelect("min", "max"), source="boundary")
    wlow = worstcase.record(m, d, "hmin", BoundSelect("min", "min"), source="boundary")
    pred = worstcase.predicted_block(m, wmax, wmin, 2000.0, "boundary", wlow)
    return {"schema": designfile.SCHEMA, "flight_spec": designfile.flight_spec_of(m, d), "predicted": pred,
            "worst_case": {"max": wmax.to_dict(), "min": wmin.to_dict(), "hmin": wlow.to_dict()},
            "G": 1.0, "provenance": {"data_hash": m.data_hash(), "hashes": m.hashes()}}


def test_lowest_deployment_decides_the_altitude_criterion(m, doc_low):
    p = doc_low["predicted"]
    assert u.m_to_ft(doc_low["worst_case"]["max"]["altitude_m"]) > 1500.0
    assert u.m_to_ft(doc_low["worst_case"]["min"]["altitude_m"]) > 1500.0
    assert p["h_deploy_min_ft"] == pytest.approx(558.5, abs=1.0)     # C_A min throughout (README table)
    assert p["h_deploy_min_source"] == "boundary"
    assert p["all_pass"] is False
    r = worstcase.verify_design(m, doc_low, "d.json")
    assert r["h_deploy_min_m"] == pytest.approx(p["h_deploy_min_m"], abs=1e-6) and r["all_pass"] is False


@pytest.mark.parametrize("where,field,value,match", [
    ("predicted", "h_deploy_min_m", 500.0, "predicted.h_deploy_min_m"),
    ("hmin", "altitude_m", 500.0, "worst_case.hmin.altitude_m"),
])
def test_edited_lowest_deployment_refused(m, doc_low, where, field, value, match):
    d = copy.deepcopy(doc_low)
    (d["predicted"] if where == "predicted" else d["worst_case"]["hmin"])[field] += value
    with pytest.raises(InputError, match=match) as e:
        worstcase.verify_design(m, d, "d.json")
    assert "\n" not in str(e.value)
    d = copy.deepcopy(doc_low)
    del d["predicted"]["h_deploy_min_m"]
    with pytest.raises(InputError, match="predicted.h_deploy_min_m"):
        worstcase.verify_design(m, d, "d.json")


def test_worst_case_figure(m, doc_low, tmp_path, capsys):
    """python -m nrv_design.tools.worst_figures: re-flies the file's three histories and draws them;
    a missing design file is one line, exit 2."""
    from nrv_design.tools import worst_figures as W
    p = designfile.write_design(doc_low, tmp_path / "d.json")
    png = tmp_path / "w.png"
    assert W.main(["--design", str(p), "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = capsys.readouterr().out
    assert "lowest deployment" in out and "h 558" in out
    assert W.main(["--design", str(tmp_path / "nope.json"), "--out", str(png)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope.json" in err[0]
    tr = {"t_s": np.array([0.0, 1.0, 2.0, 3.0, 4.0]), "ax_g": np.array([30.0, 34.995, 34.999, 34.999, 40.0])}
    assert W.riding_arcs(tr, 3.5, 35.0) == [(1.0, 4.0)]
