"""Recorder node over real DDS (separate processes, this run's ROS_DOMAIN_ID, loopback).

The bag is read back with readers nobody here wrote: rosbags (AnyReader) and
mcap + mcap_ros2 (decodes every message from the embedded schema text).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

ROOT = Path(__file__).resolve().parents[1]


def start_recorder(bag: Path, *extra: str) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-m", "nrv_sim.ros.recorder_node", "--bag", str(bag), *extra],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = p.stdout.readline()  # "recorder: recording N topics ..." once subscribed
    assert "recording" in line, (line, p.stderr.read() if p.poll() is not None else "")
    return p


def stop(p: subprocess.Popen, sig=signal.SIGINT, timeout=20) -> tuple[int, str, str]:
    p.send_signal(sig)
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out, err


def fakesim(*args: str, timeout=120) -> dict:
    r = subprocess.run([sys.executable, str(ROOT / "tests" / "fakesim.py"), *args], cwd=ROOT,
                       capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def rosbags_counts(bag: Path) -> dict:
    counts: dict = {}
    with AnyReader([bag]) as reader:
        for conn, _t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)  # every message decodes
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    return counts


def test_counts_recorded_equal_published_at_1khz(tmp_path):
    """1 kHz VehicleState + 1 kHz /clock for 3 s: every message is in the bag, in order."""
    bag = tmp_path / "rate"
    rec = start_recorder(bag)
    try:
        pub = fakesim("--synthetic", "1000", "--duration", "3")
    finally:
        rc, out, err = stop(rec)
    assert rc == 0, err
    published = {k: v for k, v in pub["published"].items()}
    assert published["/nrv/vehicle_state"] == 3000
    recorded = {k: v for k, v in rosbags_counts(bag).items()}
    assert recorded == published
    # the recorder's own report (stdout) and metadata records agree
    assert f"/nrv/vehicle_state: 3000" in out
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["nrv_counts"]["/nrv/vehicle_state"] == "3000"
        assert meta["nrv_run"]["code_version"]
        assert len(meta["nrv_run"]["data_hash"]) == 64
        f.seek(0)
        ts = []
        for _s, ch, msg, dec in make_reader(f, decoder_factories=[DecoderFactory()]
                                            ).iter_decoded_messages(topics=["/nrv/vehicle_state"]):
            ts.append(dec.t_s)
            assert msg.log_time == dec.header.stamp.sec * 10**9 + dec.header.stamp.nanosec
        assert ts == sorted(ts) and len(ts) == 3000 and abs(ts[-1] - 2.999) < 1e-9
        f.seek(0)
        att = {a.name for a in make_reader(f).iter_attachments()}
    assert {"config/mission_nrv.yaml", "config/vehicle_nrv.yaml", "config/chute_nrv.yaml"} <= att
    # rosbag2 layout: metadata.yaml v9 + NAME_0.mcap
    import yaml
    md = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert md["version"] == 9 and md["relative_file_paths"] == ["rate_0.mcap"]
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
           for t in md["topics_with_message_count"]}
    assert qos["/nrv/vehicle_state"][0]["history"] == "keep_all"
    assert qos["/nrv/timer_status"][0]["durability"] == "transient_local"


def test_sigterm_finalises_attachments_and_no_overwrite(tmp_path):
    design = tmp_path / "design.yaml"
    design.write_text("design:\n  t_sep_s: 2.5\n")
    bag = tmp_path / "term"
    rec = start_recorder(bag, "--design", str(design))
    try:
        fakesim("--synthetic", "200", "--duration", "1")
    finally:
        rc, out, err = stop(rec, signal.SIGTERM)
    assert rc == 0, err
    assert rosbags_counts(bag)["/nrv/vehicle_state"] == 200
    from nrv_bag.bagio import BagReader
    r = BagReader(bag)
    assert r.attachments["design/design.yaml"][1] == design.read_bytes()
    assert r.metadata["nrv_run"]["design"] == "design/design.yaml"
    before = sorted((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in bag.iterdir())
    again = subprocess.run([sys.executable, "-m", "nrv_sim.ros.recorder_node", "--bag", str(bag)],
                           cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert again.returncode == 2
    assert "never overwritten" in again.stderr and "Traceback" not in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1
    assert sorted((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in bag.iterdir()) == before


def test_signals_while_the_recorder_ends_by_itself_change_nothing(tmp_path):
    """A recorder that ends by itself (--exit-when-complete) while SIGINTs keep arriving (launch's
    shutdown reaching it as it finishes: seen in CI as exit -2, a KeyboardInterrupt after the bag
    was closed): every signal is noted, the bag is complete and the exit status is 0."""
    import threading
    bag = tmp_path / "late"
    rec = start_recorder(bag, "--exit-when-complete")
    lines, sent = [], []

    def read():
        # signals from the line that says the flight is recorded to the process's very end
        for line in rec.stdout:
            lines.append(line)
            if "the flight summary arrived" in line:
                while rec.poll() is None and len(sent) < 20000:
                    try:
                        rec.send_signal(signal.SIGINT)
                    except ProcessLookupError:
                        break
                    sent.append(1)
                    time.sleep(0.0005)
    th = threading.Thread(target=read, daemon=True)
    th.start()
    try:
        fakesim("--flight", "--state-hz", "10", "--speed", "40")
        rec.wait(timeout=60)
    finally:
        if rec.poll() is None:
            rec.kill()
    th.join(timeout=10)
    err = rec.stderr.read()
    assert sent, "".join(lines)
    assert rec.returncode == 0, (rec.returncode, len(sent), err[-2000:])
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    counts = rosbags_counts(bag)
    assert counts["/nrv/flight_summary"] == 1 and counts["/nrv/vehicle_state"] > 100


def test_sigkill_then_salvage_recovers_completed_chunks(tmp_path):
    bag = tmp_path / "killed"
    rec = start_recorder(bag, "--flush-interval", "0.2")
    try:
        fakesim("--synthetic", "500", "--duration", "2")
        time.sleep(0.6)  # > flush interval: everything received is in completed chunks
    finally:
        rec.send_signal(signal.SIGKILL)
        rec.communicate(timeout=20)
    assert not (bag / "metadata.yaml").exists()
    r = subprocess.run([sys.executable, "-m", "nrv.cli", "salvage", str(bag)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "salvaged" in r.stdout
    out = tmp_path / "killed_salvaged"
    counts = rosbags_counts(out)
    assert counts["/nrv/vehicle_state"] == 1000 and counts["/clock"] == 1000
