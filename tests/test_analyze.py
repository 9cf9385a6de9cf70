"""nrv analyze: report content on the default bag, two-bag comparison, bad input, speed."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "default_flight"


def run(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "nrv.cli", "analyze", *map(str, args)],
                          cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def test_report_single_bag(tmp_path):
    r = run(BAG, "--out", tmp_path / "rep")
    assert r.returncode == 0, r.stderr
    md = (tmp_path / "rep" / "report.md").read_text()
    for png in ("timeseries.png", "timeseries_entry.png", "ca_flight_check.png", "deployment.png"):
        assert (tmp_path / "rep" / png).stat().st_size > 10_000
        assert f"({png})" in md
    for s in ("Event timeline", "| armed |", "| separation |", "| chute_deploy |", "| touchdown |",
              "q at deployment", "800 .. 2400", ">= 1500", "touchdown speed", "Opening load",
              "M/sqrt(Re per ft)", "code_version", "data_hash", "Overall: PASS", "threshold_g"):
        assert s in md, s
    # the telemetry C_A reconstruction agrees with the simulator's C_A (same W, S)
    assert "| full vehicle | M/sqrt(Re per ft) |" in md and "100.0 %" in md
    # speed: bench/bench_analyze.py measures the < 5 s target (no timed assertion on a shared machine)


def test_two_bags_compared(tmp_path):
    r = run(BAG, BAG, "--out", tmp_path / "rep2")
    assert r.returncode == 0, r.stderr
    md = (tmp_path / "rep2" / "report.md").read_text()
    assert "Differences (bag 2 - bag 1)" in md and "| t separation [s] |" in md
    assert "## Bag 2" in md


@pytest.mark.parametrize("kind", ["missing", "junk", "truncated", "not_ros2", "no_state", "dir_empty"])
def test_bad_input_one_line_exit_2(tmp_path, kind):
    p = tmp_path / "x"
    if kind == "junk":
        p = tmp_path / "junk.mcap"
        p.write_bytes(b"hello world" * 10)
    elif kind == "truncated":
        p = tmp_path / "trunc.mcap"
        data = next(BAG.glob("*.mcap")).read_bytes()
        p.write_bytes(data[: len(data) // 2])
    elif kind == "not_ros2":
        from mcap.writer import Writer
        p = tmp_path / "other.mcap"
        with open(p, "wb") as f:
            w = Writer(f)
            w.start(profile="", library="t")
            w.finish()
    elif kind == "no_state":
        from nrv_bag.bagio import BagWriter
        p = tmp_path / "nostate"
        with BagWriter(p) as w:
            w.add_topic("/chatter", "std_msgs/msg/String")
            w.write("/chatter", b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00", 1)
    elif kind == "dir_empty":
        p.mkdir()
    r = run(p, "--out", tmp_path / "out")
    assert r.returncode == 2, (kind, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "out" / "report.md").exists()
