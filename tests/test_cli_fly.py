"""`python -m nrv_sim fly`: report, JSON schema, CSV, plot, user tables (issue 3)."""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "nrv_sim", *args], capture_output=True, text=True, cwd=ROOT, timeout=180)


def test_help_lists_every_option():
    r = _cli("fly", "--help")
    assert r.returncode == 0
    for opt in ("--ca-before", "--ca-after", "--ca-history", "--gamma0-deg", "--t-sep-s", "--t-cd-s",
                "--threshold-g", "--csv", "--plot", "--json", "--aero-full", "--aero-nose", "--mission"):
        assert opt in r.stdout


def test_report_default():
    r = _cli("fly")
    assert r.returncode == 0, r.stderr
    for word in ("armed", "separation", "chute_deploy", "drogue_full_open", "main_full_open", "touchdown",
                 "q at chute deployment", "deployment altitude", "touchdown speed", "PASS"):
        assert word in r.stdout


def test_json_schema(tmp_path):
    r = _cli("fly", "--json", "--ca-before", "max", "--ca-after", "min")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["schema"] == "nrv-flight-summary/1"
    d = s["deployment"]
    for k in ("t_s", "q_psf", "q_pa", "h_ft", "h_m", "mach"):
        assert isinstance(d[k], float)
    assert abs(d["q_pa"] / d["q_psf"] - 47.880259) < 1e-4
    assert abs(d["h_m"] / d["h_ft"] - 0.3048) < 1e-9
    names = [e["name"] for e in s["events"]]
    assert names[0] == "start" and names[-1] == "touchdown"
    for e in s["events"]:
        assert {"altitude_ft", "velocity_fps", "q_psf", "mach", "ax_g", "ca"} <= set(e["state"])
    assert s["touchdown"]["speed_fps"] > 0
    c = s["criteria"]
    assert set(c) >= {"q_at_deployment", "deployment_altitude", "touchdown_speed", "all_pass"}
    assert c["q_at_deployment"]["pass"] is False      # the paper's q_max case (~2460 psf) is above 2400
    prov = s["provenance"]
    assert len(prov["hashes"]["aero_full_vehicle"]) == 64 and prov["code_version"]
    assert s["ca_history"] == {"kind": "bounds", "before": "max", "after": "min"}


def test_csv_and_plot(tmp_path):
    c, p = tmp_path / "t.csv", tmp_path / "t.png"
    r = _cli("fly", "--csv", str(c), "--plot", str(p), "--ca-before", "min", "--ca-after", "max")
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(c.open()))
    assert len(rows) > 100
    assert {"t_s", "altitude_ft", "q_psf", "ax_g", "ca", "ca_min", "ca_max", "phase"} <= set(rows[0])
    assert rows[-1]["phase"] == "landed" and abs(float(rows[-1]["altitude_m"])) < 1e-6
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_user_tables_and_history(tmp_path):
    # the user's own table: the shipped one with C_A scaled up 10 % changes the flight
    src = (ROOT / "nrv_sim/data/aero_nose.csv").read_text().splitlines()
    out = []
    for line in src:
        if line and line[0].isdigit():
            x, *cs = line.split(",")
            line = ",".join([x] + [f"{float(v) * 1.1:.6g}" for v in cs])
        out.append(line)
    t = tmp_path / "nose.csv"
    t.write_text("\n".join(out) + "\n")
    base = json.loads(_cli("fly", "--json").stdout)["deployment"]["q_psf"]
    mine = json.loads(_cli("fly", "--json", "--aero-nose", str(t)).stdout)["deployment"]["q_psf"]
    assert mine < base * 0.95
    h = tmp_path / "h.csv"
    h.write_text("# all at the upper bound\nt_s,ca_fraction\n0,1\n300,1\n")
    tab = json.loads(_cli("fly", "--json", "--ca-history", str(h)).stdout)
    allmax = json.loads(_cli("fly", "--json", "--ca-before", "max", "--ca-after", "max").stdout)
    assert tab["deployment"]["q_psf"] == pytest.approx(allmax["deployment"]["q_psf"], rel=1e-9)
    assert tab["ca_history"]["kind"] == "tabulated"
