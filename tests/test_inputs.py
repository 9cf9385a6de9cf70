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
    (["fly", "--threshold-g", "500"], "--threshold-g"),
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


# =========================================================================== issue 13
# Every bad input: exit status 2, one line on stderr naming the option/field and the value,
# no traceback, nothing left behind (and an existing output not destroyed). Table-driven: each
# case is (id, command, argv, words expected in the one line, setup). ``setup(tmp)`` prepares
# files in the working directory ``tmp`` and returns the argv substitutions.
import json  # noqa: E402
import os  # noqa: E402

BAG = ROOT / "bags" / "default_flight"
#: the commands' entry points, run in-process (fast; the checks come before any work or node);
#: "nrv-subprocess" runs `nrv` as its own process (replay may re-execute itself for ROS)
COMMANDS = {"sim": "nrv_sim.tools.cli", "nrv": "nrv.cli", "mc": "nrv_sim.montecarlo",
            "buildup": "nrv_sim.tools.buildup", "figures": "nrv_sim.tools.figures", "nrv-subprocess": None}


def _mission(tmp: Path, old: str, new: str) -> str:
    d = tmp / "data"
    if not d.exists():
        shutil.copytree(DATA_DIR, d)
    _edit(d / "mission_nrv.yaml", old, new)
    return str(d / "mission_nrv.yaml")


def _design(tmp: Path, name="d.json", **change) -> str:
    m = load_mission()
    from nrv_design.core import PAPER
    from nrv_sim.designfile import SCHEMA, flight_spec_of
    doc = {"schema": SCHEMA, "flight_spec": flight_spec_of(m, PAPER), "G": 1.0,
           "predicted": {"q_max_psf": 2000.0, "q_min_psf": 1000.0, "q_max_pa": 95760.5, "q_min_pa": 47880.3,
                         "h_deploy_q_max_m": 1800.0, "h_deploy_q_min_m": 1700.0, "h_deploy_q_max_ft": 5905.5,
                         "h_deploy_q_min_ft": 5577.4},
           "provenance": {"data_hash": m.data_hash(), "hashes": {}}}
    for k, v in change.items():
        if k == "data_hash":
            doc["provenance"]["data_hash"] = v
        elif k == "gamma0_deg":
            doc["flight_spec"]["entry"][k] = v
        else:
            doc[k] = v
    (tmp / name).write_text(json.dumps(doc))
    return name


def _deep_yaml(tmp):
    p = tmp / "deep.yaml"
    p.write_text("format: nrv-mission/1\nfiles: " + "[" * 20000 + "]" * 20000 + "\n")
    return {"M": str(p)}


BOMB = "".join(f"{c}: &{c} [" + ", ".join([f"*{p}"] * 9 if p else ['"lol"'] * 9) + "]\n"
               for p, c in zip([""] + list("abcdefgh"), "abcdefghi"))       # 9^9 nodes with the aliases expanded


def _bomb(tmp, name="bomb.yaml"):
    (tmp / name).write_text("format: nrv-mission/1\n" + BOMB)
    return {"M": str(tmp / name)}


def _deep_json(tmp):
    (tmp / "deep.json").write_text("[" * 10000 + "]" * 10000)
    return {"D": str(tmp / "deep.json")}


def _huge(name):
    def make(tmp):
        with open(tmp / name, "wb") as f:
            f.truncate(100 * 1024 * 1024)          # 100 MB sparse file
        return {"F": str(tmp / name)}
    return make


def _flipped_bag(tmp):
    b = tmp / "flipped"
    shutil.copytree(BAG, b)
    f = next(b.glob("*.mcap"))
    data = bytearray(f.read_bytes())
    data[348777] ^= 0xFF          # inside a compressed chunk: CRC fails
    f.write_bytes(bytes(data))
    return {"B": str(b)}


def _foreign_bag(tmp):
    from nrv_bag.bagio import BagWriter
    with BagWriter(tmp / "foreign") as w:
        w.add_topic("/nrv/vehicle_state", "std_msgs/msg/String")
        w.write("/nrv/vehicle_state", b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00", 1)
    return {"B": str(tmp / "foreign")}


def _existing(tmp):
    (tmp / "a.csv").write_text("precious\n")
    (tmp / "DIR").mkdir()
    (tmp / "old_bag").mkdir()
    (tmp / "old_bag" / "metadata.yaml").write_text("precious\n")
    return {}


def _sparse(tmp):
    with open(tmp / "huge.csv", "wb") as f:
        f.truncate(1 << 30)          # 1 GB sparse file
    return {}


CASES = [
    # -- outputs
    ("csv_then_plot_dir", "sim", ["fly", "--csv", "new.csv", "--plot", "DIR"], ["--plot", "'DIR'", "is a directory"], _existing),
    ("csv_dir", "sim", ["fly", "--csv", "DIR"], ["--csv", "is a directory"], _existing),
    ("csv_existing_kept_plot_bad", "sim", ["fly", "--csv", "a.csv", "--plot", "DIR"], ["--plot", "DIR"], _existing),
    ("csv_stdout", "sim", ["fly", "--csv", "/dev/stdout"], ["--csv", "/dev/stdout", "not a regular file"], None),
    ("csv_empty_name", "sim", ["fly", "--csv", ""], ["--csv", "empty output path"], None),
    ("csv_missing_dir", "sim", ["fly", "--csv", "nope/t.csv"], ["--csv", "output directory does not exist"], None),
    ("csv_parent_is_file", "sim", ["fly", "--csv", "a.csv/t.csv"], ["--csv", "not a directory"], _existing),
    ("plot_not_png", "sim", ["fly", "--plot", "x.jpg"], ["--plot", "x.jpg", ".png"], None),
    ("mc_plot_dir", "mc", ["--n", "10", "--no-cluster", "--plot", "DIR"], ["--plot", "DIR"], _existing),
    ("buildup_out_dir_file", "buildup", ["--out-dir", "a.csv"], ["--out-dir", "a.csv"], _existing),
    ("analyze_out_into_bag", "nrv", ["analyze", "{B}", "--out", "{B}"], ["--out", "is a bag folder"], _flipped_bag),
    ("figures_out_file", "figures", ["--out", "a.csv"], ["--out", "a.csv", "not a directory"], _existing),
    ("analyze_out_existing_file", "nrv", ["analyze", str(BAG), "--out", "a.csv"], ["--out", "a.csv", "not a directory"], _existing),
    # -- mission file
    ("mission_nested_20000", "sim", ["fly", "--mission", "{M}"], ["deep.yaml", "nested too deeply"], _deep_yaml),
    ("mission_alias_bomb", "sim", ["fly", "--mission", "{M}"], ["bomb.yaml", "aliases expanded", "100,000 nodes"], _bomb),
    ("mission_100_mb", "sim", ["fly", "--mission", "{F}"], ["big.yaml", "file too large"], _huge("big.yaml")),
    ("dispersions_alias_bomb", "mc", ["--n", "10", "--no-cluster", "--dispersions", "{M}"], ["bomb.yaml", "aliases expanded"],
     _bomb),
    ("design_nested_10000", "mc", ["--n", "10", "--design", "{D}"], ["deep.json", "nested too deeply"], _deep_json),
    ("design_100_mb", "nrv", ["fly", "--design", "{F}"], ["big.json", "file too large"], _huge("big.json")),
    ("mission_ground_above_start", "sim", ["fly", "--mission", "{M}"], ["criteria.ground_altitude_ft = 16000.0", "below the start altitude"],
     lambda t: [_mission(t, "altitude_ft: 100000", "altitude_ft: 15000"),
                {"M": _mission(t, "ground_altitude_ft: 0", "ground_altitude_ft: 16000")}][1]),
    ("mission_ground_equal_start", "sim", ["fly", "--mission", "{M}"], ["criteria.ground_altitude_ft = 15000.0", "below the start"],
     lambda t: [_mission(t, "altitude_ft: 100000", "altitude_ft: 15000"),
                {"M": _mission(t, "ground_altitude_ft: 0", "ground_altitude_ft: 15000")}][1]),
    ("mission_max_step_1e-5", "sim", ["fly", "--mission", "{M}"], ["integration.max_step_s = 1e-05", ">= 0.05"],
     lambda t: {"M": _mission(t, "max_step_s: 0.25", "max_step_s: 1.0e-5")}),
    ("mission_forced_steps", "sim", ["fly", "--mission", "{M}"], ["integration.t_max_s = 3600.0", "t_max_s / max_step_s"],
     lambda t: {"M": _mission(t, "max_step_s: 0.25", "max_step_s: 0.05")}),
    ("mission_rtol_1e-14", "sim", ["fly", "--mission", "{M}"], ["integration.rtol", ">= 1e-12"],
     lambda t: {"M": _mission(t, "rtol: 1.0e-10", "rtol: 1.0e-14")}),
    ("mission_gamma0_zero", "sim", ["fly", "--mission", "{M}"], ["initial.flight_path_angle_deg = 0.0", "-90 < gamma0 < 0"],
     lambda t: {"M": _mission(t, "flight_path_angle_deg: -27.55", "flight_path_angle_deg: 0")}),
    ("mission_gamma0_vertical", "sim", ["fly", "--mission", "{M}"], ["initial.flight_path_angle_deg = -90.0", "-90 < gamma0 < 0"],
     lambda t: {"M": _mission(t, "flight_path_angle_deg: -27.55", "flight_path_angle_deg: -90")}),
    ("mission_t_sep_600", "sim", ["fly", "--mission", "{M}"], ["mission_nrv.yaml", "timer.t_sep_s = 600.0", "<= 60"],
     lambda t: {"M": _mission(t, "t_sep_s: 2.5", "t_sep_s: 600")}),
    ("mission_empty_name", "sim", ["fly", "--mission", ""], ["--mission", "empty file name"], None),
    ("mission_directory", "sim", ["fly", "--mission", "DIR"], ["DIR", "is a directory"], _existing),
    ("mission_sparse_1gb", "sim", ["fly", "--mission", "huge.csv"], ["huge.csv", "too large"], _sparse),
    ("mission_dev_zero", "sim", ["fly", "--mission", "/dev/zero"], ["/dev/zero", "is a device"], None),
    ("aero_dev_zero", "sim", ["fly", "--aero-full", "/dev/zero"], ["/dev/zero", "is a device"], None),
    ("aero_sparse_1gb", "sim", ["fly", "--aero-nose", "huge.csv"], ["huge.csv", "too large"], _sparse),
    ("ca_history_dev_zero", "sim", ["fly", "--ca-history", "/dev/zero"], ["/dev/zero", "is a device"], None),
    ("ca_history_sparse_1gb", "sim", ["fly", "--ca-history", "huge.csv"], ["huge.csv", "too large"], _sparse),
    # -- flight options: physical ranges
    ("gswitch_dwell_1e12", "sim", ["fly", "--gswitch-dwell-s", "1e12"], ["--gswitch-dwell-s = 1000000000000.0", "physical range"], None),
    ("accel_rate_1e6", "sim", ["fly", "--accel-rate-hz", "1e6"], ["--accel-rate-hz", "physical range"], None),
    ("accel_rate_tiny", "sim", ["fly", "--accel-rate-hz", "1e-6"], ["--accel-rate-hz", "or 0"], None),
    ("timer_tick_100", "sim", ["fly", "--timer-tick-s", "100"], ["--timer-tick-s = 100.0", "physical range"], None),
    ("accel_bias_1e6", "sim", ["fly", "--accel-bias-g", "1e6"], ["--accel-bias-g", "physical range"], None),
    ("gamma0_zero_cli", "sim", ["fly", "--gamma0-deg", "0"], ["--gamma0-deg = 0.0", "-90 < gamma0 < 0"], None),
    ("bad_float", "sim", ["fly", "--t-cd-s", "soon"], ["argument --t-cd-s", "invalid float value: 'soon'"], None),
    ("bad_choice", "sim", ["fly", "--ca-before", "maximum"], ["argument --ca-before", "invalid choice", "nominal"], None),
    ("unknown_option", "nrv", ["fly", "--tiemout-s", "3"], ["unrecognized arguments: --tiemout-s"], None),
    # -- Monte Carlo
    ("mc_v0_sigma_1e6", "mc", ["--n", "10", "--v0-sigma-fps", "1e6"], ["--v0-sigma-fps = 1000000.0", "[0, 2000]"], None),
    ("mc_gamma0_sigma_1e3", "mc", ["--n", "10", "--gamma0-sigma-deg", "1e3"], ["--gamma0-sigma-deg = 1000.0", "[0, 5]"], None),
    ("mc_design_gamma0_zero", "mc", ["--n", "10", "--design", "{D}"], ["d.json", "gamma0_deg = 0.0", "-90 < gamma0 < 0"],
     lambda t: {"D": _design(t, gamma0_deg=0.0)}),
    ("mc_threshold_sigma_vs_threshold", "mc", ["--n", "10", "--threshold-g", "5", "--threshold-sigma-g", "5"],
     ["--threshold-sigma-g = 5.0", "a sixth of the threshold"], None),
    ("mc_t_cd_nan", "mc", ["--n", "10", "--t-cd-s", "nan"], ["--t-cd-s = nan"], None),
    ("mc_threshold_500", "mc", ["--n", "10", "--threshold-g", "500"], ["--threshold-g = 500.0", "out of range"], None),
    # -- nrv fly: checked before any node starts
    ("fly_state_rate_0", "nrv", ["fly", "--state-rate-hz", "0"], ["--state-rate-hz = 0.0", "out of range"], None),
    ("fly_state_rate_nan", "nrv", ["fly", "--state-rate-hz", "nan"], ["--state-rate-hz = nan", "finite"], None),
    ("fly_rate_factor_inf", "nrv", ["fly", "--rate-factor", "inf"], ["--rate-factor = inf", "finite"], None),
    ("fly_lockstep_tiny", "nrv", ["fly", "--lockstep-dt-s", "1e-9"], ["--lockstep-dt-s", "or 0"], None),
    ("fly_clock_tick_nan", "nrv", ["fly", "--clock-tick-s", "nan"], ["--clock-tick-s = nan", "finite"], None),
    ("fly_timeout_inf", "nrv", ["fly", "--timeout-s", "inf"], ["--timeout-s = inf", "out of range"], None),
    ("fly_design_gamma0_zero", "nrv", ["fly", "--design", "{D}"], ["d.json", "gamma0_deg = 0.0", "-90 < gamma0 < 0"],
     lambda t: {"D": _design(t, gamma0_deg=0.0)}),
    ("fly_design_garbage", "nrv", ["fly", "--design", "g.json"], ["g.json", "not valid JSON"],
     lambda t: (t / "g.json").write_text("garbage{") and {}),
    ("fly_design_other_data", "nrv", ["fly", "--design", "{D}"], ["d.json", "provenance.data_hash", "other tables"],
     lambda t: {"D": _design(t, data_hash="0" * 64)}),
    ("fly_design_missing", "nrv", ["fly", "--design", "nothere.json"], ["nothere.json", "no such design file"], None),
    ("fly_bag_existing", "nrv", ["fly", "--bag", "old_bag"], ["--bag", "old_bag", "already exists"], _existing),
    ("fly_bag_file", "nrv", ["fly", "--bag", "a.csv"], ["--bag", "a.csv", "already exists"], _existing),
    ("fly_run_name_escape", "nrv", ["fly", "--run-name", "../../etc"], ["--run-name", "letters, digits"], None),
    ("fly_relative_ca_history", "nrv", ["fly", "--ca-history", "h.csv"], ["{T}/h.csv", "expected columns"],
     lambda t: (t / "h.csv").write_text("t_s,cd\n0,0.1\n") and {}),
    # -- bags
    ("analyze_flipped_byte", "nrv", ["analyze", "{B}", "--out", "rep"], ["flipped", "damaged MCAP data", "nrv check"], _flipped_bag),
    ("replay_flipped_byte", "nrv-subprocess", ["replay", "{B}", "--topics", "/nrv/vehicle_state"], ["flipped", "damaged"], _flipped_bag),
    ("analyze_foreign_schema", "nrv", ["analyze", "{B}", "--out", "rep"], ["/nrv/vehicle_state", "std_msgs/msg/String", "not the NRV VehicleState"],
     _foreign_bag),
    ("replay_rate_tiny", "nrv-subprocess", ["replay", str(BAG), "--rate", "1e-9"], ["--rate = 1e-09", "out of range"], None),
    ("replay_start_offset_huge", "nrv-subprocess", ["replay", str(BAG), "--start-offset", "1e300"],
     ["--start-offset = 1e+300", "beyond the end of the bag"], None),
    ("replay_clock_inf", "nrv-subprocess", ["replay", str(BAG), "--clock", "inf"], ["--clock = inf", "out of range"], None),
]


def _snapshot(d: Path) -> dict:
    """Every file and folder under ``d`` with its content (size and mtime for big files)."""
    def content(p: Path):
        if not p.is_file():
            return None
        st = p.stat()
        return p.read_bytes() if st.st_size < (1 << 22) else (st.st_size, st.st_mtime_ns)
    return {str(p.relative_to(d)): content(p) for p in sorted(d.rglob("*"))}


def _run(cmd, argv, cwd, monkeypatch, capsys):
    """(exit status, stdout, stderr) of one command run in ``cwd``."""
    if COMMANDS[cmd] is None:
        r = subprocess.run([sys.executable, "-m", "nrv.cli", *argv], capture_output=True, text=True,
                           cwd=cwd, timeout=60, env={**os.environ, "PYTHONPATH": str(ROOT)})
        err = "\n".join(ln for ln in r.stderr.splitlines() if "RTPS_TRANSPORT_SHM" not in ln)  # DDS noise
        return r.returncode, r.stdout, err
    import importlib
    main = importlib.import_module(COMMANDS[cmd]).main
    monkeypatch.chdir(cwd)
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as e:     # argparse
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_table(tmp_path, monkeypatch, capsys, case):
    """issue 13: every bad input is one line naming the option/field and value, exit 2,
    no traceback, nothing written and nothing lost."""
    _id, cmd, argv, words, setup = case
    subs = (setup(tmp_path) if setup else None) or {}
    subs = {"T": str(tmp_path), **subs}
    argv = [a.format(**subs) if "{" in a else a for a in argv]
    words = [w.format(**subs) if "{" in w else w for w in words]
    before = _snapshot(tmp_path)
    bags_before = set(os.listdir(ROOT / "bags"))
    code, out, err = _run(cmd, argv, tmp_path, monkeypatch, capsys)
    assert code == 2, (code, out[-500:], err[-2000:])
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert _snapshot(tmp_path) == before, "a bad input left or changed a file"
    assert set(os.listdir(ROOT / "bags")) == bags_before, "a bag folder was left"
    assert out == ""


def test_dev_full_never_replaced(tmp_path):
    """`fly --csv /dev/full` as root used to rename the CSV over the device node."""
    if os.geteuid() != 0 or not Path("/dev/full").is_char_device():
        pytest.skip("needs root and /dev/full")
    r = _cli("fly", "--csv", "/dev/full")
    assert r.returncode == 2 and "--csv = '/dev/full'" in r.stderr and "not a regular file" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert Path("/dev/full").is_char_device()


def test_failed_plot_keeps_existing_csv(tmp_path):
    """A run whose plot cannot be written leaves the existing CSV untouched and no temporaries."""
    (tmp_path / "a.csv").write_text("precious\n")
    (tmp_path / "DIR").mkdir()
    r = _cli("fly", "--csv", str(tmp_path / "a.csv"), "--plot", str(tmp_path / "DIR"))
    assert r.returncode == 2
    assert (tmp_path / "a.csv").read_text() == "precious\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["DIR", "a.csv"]


def test_fly_paths_resolved_against_caller(tmp_path, monkeypatch):
    """nrv fly: every path option made absolute against the caller's directory, once."""
    import argparse
    from nrv_sim.fly_checks import PATH_OPTIONS, resolve_paths
    ns = argparse.Namespace(**{k: None for k in PATH_OPTIONS})
    ns.mission, ns.bag, ns.log_dir, ns.design = "m.yaml", "bags/b1", str(tmp_path / "abs"), None
    resolve_paths(ns, cwd=tmp_path)
    assert ns.mission == str(tmp_path / "m.yaml") and ns.bag == str(tmp_path / "bags" / "b1")
    assert ns.log_dir == str(tmp_path / "abs") and ns.design is None


def test_one_entry_angle_rule():
    """The entry angle: one rule (config.check_entry_angle) for mission, CLI, design and Monte Carlo."""
    from nrv_sim.config import check_entry_angle
    assert check_entry_angle(-27.55) == -27.55
    for bad in (0.0, -90.0, 5.0, float("nan"), "x", True):
        with pytest.raises(InputError):
            check_entry_angle(bad, "f", "gamma0_deg")


def test_pacing_rule_shared_by_nrv_fly_and_sim_node_parameters():
    """The simulator node checks its ROS parameters with the ranges of nrv fly's options."""
    import argparse
    from nrv_sim.fly_checks import check_pacing
    ok = argparse.Namespace(rate_factor=0.0, lockstep_dt_s=0.0, state_rate_hz=100.0)
    check_pacing(ok, prefix="")
    for name, bad in (("state_rate_hz", 0.0), ("state_rate_hz", float("nan")), ("rate_factor", float("inf")),
                      ("lockstep_dt_s", 1e-9), ("rate_factor", -1.0)):
        ns = argparse.Namespace(**{**vars(ok), name: bad})
        with pytest.raises(InputError) as e:
            check_pacing(ns, prefix="")
        assert str(e.value).startswith(f"{name} = ")


def test_heartbeat_timeout_rule_shared_by_nrv_fly_and_sim_node_parameters():
    """nrv fly's --heartbeat-timeout-s and the simulator node's heartbeat_timeout_s parameter: one
    range (above two beat periods, at most a minute), one-line errors naming the option."""
    from nrv_ros.common import HEARTBEAT_PERIOD_S, HEARTBEAT_TIMEOUT_S
    from nrv_sim.fly_checks import HEARTBEAT_TIMEOUT_LIMITS, check_heartbeat_timeout
    assert HEARTBEAT_TIMEOUT_LIMITS[0] >= 2 * HEARTBEAT_PERIOD_S
    assert check_heartbeat_timeout(HEARTBEAT_TIMEOUT_S) == HEARTBEAT_TIMEOUT_S
    assert check_heartbeat_timeout(5) == 5.0
    for bad in (0.5, 61.0, float("nan"), float("inf"), True, "5"):
        with pytest.raises(InputError) as e:
            check_heartbeat_timeout(bad, "heartbeat_timeout_s")
        assert str(e.value).startswith("heartbeat_timeout_s = ")


def test_the_document_caps_refuse_only_what_passes_them():
    """nrv_sim.inputs' one document loader (issue 32, item 4): the caps bite at their limits and
    nowhere else; a few aliases, brackets inside strings and every shipped file pass."""
    from nrv_sim.inputs import MAX_DOC_DEPTH, MAX_DOC_NODES, parse_json_document, parse_yaml_document
    from nrv_sim.config import DATA_DIR
    for f in sorted(DATA_DIR.glob("*.yaml")):
        assert isinstance(parse_yaml_document(f.read_bytes(), f), dict), f
    nest = lambda n: "[" * n + "]" * n  # noqa: E731
    assert parse_yaml_document(f"a: {nest(MAX_DOC_DEPTH - 1)}".encode(), "x")      # the mapping is a level
    with pytest.raises(InputError, match="nested too deeply"):
        parse_yaml_document(f"a: {nest(MAX_DOC_DEPTH)}".encode(), "x")
    assert parse_json_document(nest(MAX_DOC_DEPTH), "x") is not None
    with pytest.raises(InputError, match="nested too deeply"):
        parse_json_document(nest(MAX_DOC_DEPTH + 1), "x")
    assert parse_json_document('{"a": "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[\\" {{{{"}', "x")["a"].startswith("[[")
    doc = parse_yaml_document(b"base: &b {cd: 1.2, area_m2: 0.3}\nmain: *b\ndrogue: *b\n", "x")
    assert doc["main"] == doc["drogue"] == {"cd": 1.2, "area_m2": 0.3}
    k = int(MAX_DOC_NODES ** 0.5) + 10            # k aliases of a k-element list: k^2 nodes expanded
    wide = "a: &a [" + ", ".join(["1"] * k) + "]\nb: [" + ", ".join(["*a"] * k) + "]\n"
    with pytest.raises(InputError, match="aliases expanded"):
        parse_yaml_document(wide.encode(), "x")
    with pytest.raises(InputError, match="aliases expanded"):
        parse_yaml_document(BOMB.encode(), "x")
