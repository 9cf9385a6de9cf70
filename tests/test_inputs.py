"""Bad input: one clear line naming the file, the field and the value; exit 2; nothing half-written."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from nrv_sim.aero import load_table
from nrv_sim.config import DATA_DIR, load_mission, load_vehicle, load_chute
from nrv_sim.errors import InputError
from nrv_sim.history import load_tabulated

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def data(tmp_path):
    d = tmp_path / "data"
    shutil.copytree(DATA_DIR, d)
    return d


def _edit(path: Path, old: str, new: str):
    s = path.read_text()
    assert old in s, old
    path.write_text(s.replace(old, new, 1))


@pytest.mark.parametrize("old, new, field, words", [
    ("  weight_lb: 102.9", "  weight_lb: -102.9", "full_vehicle.weight_lb", "out of range"),
    ("  weight_lb: 102.9", "  weigth_lb: 102.9", "full_vehicle.weigth_lb", "did you mean 'full_vehicle.weight_lb'"),
    ("  weight_lb: 102.9", "  weight_lb: .nan", "full_vehicle.weight_lb", "not finite"),
    ("  weight_lb: 102.9", "  weight_lb: heavy", "full_vehicle.weight_lb", "not a number"),
    ("  reference_area_ft2: 0.775\n", "", "full_vehicle.reference_area_ft2", "missing"),
    ("  weight_lb: 40.8", "  weight_lb: 140.8", "nose_section.weight_lb", "less than the full vehicle"),
    ("format: nrv-vehicle/1", "format: nrv-vehicle/9", "format", "expected"),
])
def test_vehicle_errors(data, old, new, field, words):
    p = data / "vehicle_nrv.yaml"
    _edit(p, old, new)
    with pytest.raises(InputError) as e:
        load_vehicle(p)
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg and field in msg and words in msg


@pytest.mark.parametrize("old, new, field, words", [
    ("  flight_path_angle_deg: -27.55", "  flight_path_angle_deg: 27.55", "initial.flight_path_angle_deg", "downward"),
    ("  velocity_fps: 19104", "  velocity_fps: inf", "initial.velocity_fps", "not finite"),
    ("  t_cd_s: 8.14", "  t_cd_s: 0", "timer.t_cd_s", "out of range"),
    ("  q_deploy_min_psf: 800", "  q_deploy_min_psf: 3000", "criteria.q_deploy_min_psf", "below"),
    ("  chute: chute_nrv.yaml", "  chute: nothere.yaml", None, "file not found"),
    ("  rtol: 1.0e-10", "  rtoll: 1.0e-10", "integration.rtoll", "unknown field"),
])
def test_mission_errors(data, old, new, field, words):
    p = data / "mission_nrv.yaml"
    _edit(p, old, new)
    with pytest.raises(InputError) as e:
        load_mission(p)
    msg = str(e.value)
    assert "\n" not in msg and words in msg
    if field:
        assert field in msg and str(p) in msg


def test_chute_errors(data):
    p = data / "chute_nrv.yaml"
    _edit(p, "  drag_coefficient: 0.50", "  drag_coefficient: -0.5")
    with pytest.raises(InputError, match=r"drogue\.drag_coefficient = -0\.5: out of range"):
        load_chute(p)


def _table_lines(p):
    return p.read_text().splitlines()


def test_aero_non_monotonic(data):
    p = data / "aero_nose.csv"
    lines = _table_lines(p)
    i = next(k for k, l in enumerate(lines) if l and l[0].isdigit())
    lines[i], lines[i + 1] = lines[i + 1], lines[i]
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match="not strictly increasing"):
        load_table(p)


def test_aero_bounds_out_of_order(data):
    p = data / "aero_nose.csv"
    lines = _table_lines(p)
    i = next(k for k, l in enumerate(lines) if l and l[0].isdigit()) + 3
    x, lo, nom, hi = lines[i].split(",")
    lines[i] = ",".join([x, hi, nom, lo])
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as e:
        load_table(p)
    assert "ca_min" in str(e.value) and "out of order" in str(e.value) and str(p) in str(e.value)


@pytest.mark.parametrize("bad, words", [("nan", "not finite"), ("-0.1", "must be positive"), ("abc", "not a number"), ("9", "implausible")])
def test_aero_bad_values(data, bad, words):
    p = data / "aero_full_vehicle.csv"
    lines = _table_lines(p)
    i = next(k for k, l in enumerate(lines) if l and l[0].isdigit()) + 2
    parts = lines[i].split(",")
    parts[2] = bad
    lines[i] = ",".join(parts)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as e:
        load_table(p)
    assert words in str(e.value) and "ca_nom" in str(e.value) and f"{p}:" in str(e.value)


def test_aero_wrong_abscissa(data):
    with pytest.raises(InputError, match="must be tabulated against mach"):
        load_mission(aero_nose=data / "aero_full_vehicle.csv")


@pytest.mark.parametrize("text, words", [
    ("t_s,cd\n0,0.1\n", "expected columns"),
    ("t_s,ca\n0,0.1\n0,0.2\n", "not strictly increasing"),
    ("t_s,ca\n0,-1\n", "out of range"),
    ("t_s,ca_fraction\n0,1.5\n", "within [0, 1]"),
    ("t_s,ca\n-1,0.1\n", "time must be >= 0"),
])
def test_history_errors(tmp_path, text, words):
    p = tmp_path / "h.csv"
    p.write_text(text)
    with pytest.raises(InputError) as e:
        load_tabulated(p)
    assert words in str(e.value) and str(p) in str(e.value)


def _cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "nrv_sim", *args], capture_output=True, text=True, cwd=cwd, timeout=120)


@pytest.mark.parametrize("args, words", [
    (["fly", "--gamma0-deg", "5"], "--gamma0-deg"),
    (["fly", "--t-cd-s", "-1"], "--t-cd-s"),
    (["fly", "--t-sep-s", "nan"], "not finite"),
    (["fly", "--mission", "/nonexistent/m.yaml"], "file not found"),
    (["fly", "--aero-nose", "/nonexistent/a.csv"], "not found"),
    (["fly", "--threshold-g", "500"], "threshold_g"),
])
def test_cli_bad_input_one_line_exit_2(args, words):
    r = _cli(*args)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and words in lines[0], r.stderr


def test_cli_output_dir_missing_writes_nothing(tmp_path):
    out = tmp_path / "nope" / "traj.csv"
    r = _cli("fly", "--csv", str(out))
    assert r.returncode == 2 and "output directory does not exist" in r.stderr
    assert not out.exists()
