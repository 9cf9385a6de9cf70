"""The fault matrix of issue 12 over `nrv fly` (real node processes, real DDS, no mocks).

Each case starts `nrv fly` (paced at RATE x real time so that a phase lasts long enough to be
hit, recording a bag), kills one process at a representative point of the flight (found in
the simulator's log, pids from LOG_DIR/procs.json), and checks the documented outcome
(docs/ros.md, "Faults"): exit status, the summary and its fault entries, the detection time
(bounded by the issue's 2 s: for faults the simulator detects, the wall time since the last
heartbeat it got from the dead node, which bounds the time since the kill; for those
`nrv fly` detects, the time between our kill and its detection in LOG_DIR/nrv_fly.json), the
bag (complete, or salvageable with `nrv salvage`) and that no process is left behind.

Every process runs on this test run's ROS_DOMAIN_ID with localhost-only discovery
(tests/conftest.py).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from test_ros_flight import INSTALL, ROOT, ev, offline, procs_with_tag, tagged_env

RATE = 20.0              # pacing: touchdown (207 s sim) in ~10 s wall
DETECT_S = 2.0           # the detection bound
FLY_TIMEOUT = 180

pytestmark = pytest.mark.skipif(not (INSTALL / "nrv_msgs").is_dir(), reason="ROS 2 workspace not built (make setup)")


class Fly:
    """One `nrv fly --json` with a log dir and a bag, as a subprocess."""

    def __init__(self, tmp: Path, *args, rate=RATE, record=True, run_name=None, env=None):
        self.tag = uuid.uuid4().hex
        tmp.mkdir(parents=True, exist_ok=True)     # nrv fly never creates a missing parent of --bag
        self.log = tmp / "logs"
        self.bag = tmp / "bag"
        argv = [sys.executable, "-m", "nrv.cli", "fly", "--json", "--rate-factor", str(rate),
                "--log-dir", str(self.log), *args]
        argv += ["--bag", str(self.bag)] if record else ["--no-record"]
        if run_name:
            argv += ["--run-name", run_name]
        e = tagged_env(self.tag)
        e.update(env or {})
        self.p = subprocess.Popen(argv, cwd=ROOT, env=e, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.out = self.err = ""

    def pid(self, node: str, timeout=60) -> int:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            try:
                return json.loads((self.log / "procs.json").read_text())[node]
            except (OSError, ValueError, KeyError):
                time.sleep(0.02)
        raise AssertionError(f"no pid of {node}")

    def wait_log(self, text: str, node="sim", timeout=90):
        path = self.log / f"{node}.log"
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            if path.exists() and text in path.read_text(errors="replace"):
                return
            assert self.p.poll() is None, f"nrv fly ended ({self.p.returncode}) before {text!r}:\n{self.p.stderr.read()[-3000:]}"
            time.sleep(0.02)
        raise AssertionError(f"{text!r} not in {path}")

    def wait_states_on_disk(self, timeout=30):
        """Until the bag being written holds vehicle states in a finished chunk."""
        from nrv_bag.bagio import check
        from nrv_bag.errors import BagError
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            try:
                if check(self.bag).messages.get("/nrv/vehicle_state", 0) > 0:
                    return
            except (BagError, OSError, ValueError):
                pass    # not there yet, or caught mid-write
            time.sleep(0.02)
        raise AssertionError(f"no vehicle state on disk in {self.bag} after {timeout} s")

    def kill(self, node: str, sig=signal.SIGKILL) -> float:
        os.kill(self.pid(node), sig)
        return time.time()

    def finish(self, timeout=FLY_TIMEOUT):
        try:
            self.out, self.err = self.p.communicate(timeout=timeout)
        finally:
            if self.p.poll() is None:
                self.p.kill()
                self.p.communicate()
        return self.p.returncode

    @property
    def summary(self):
        return json.loads(self.out) if self.out.strip().startswith("{") else None

    def detections(self):
        return json.loads((self.log / "nrv_fly.json").read_text())["detections"]

    def no_process_left(self, within_s=10.0):
        t0 = time.monotonic()
        while procs_with_tag(self.tag):
            assert time.monotonic() - t0 < within_s, f"processes left behind: {procs_with_tag(self.tag)}"
            time.sleep(0.1)


_ref = {}


def reference():
    if "n" not in _ref:
        _ref["n"] = offline("nominal", "nominal")
    return _ref["n"]


def same_flight_as_offline(s):
    ref = reference()
    for name in ("armed", "separation", "chute_deploy", "touchdown"):
        assert ev(s, name)["t_s"] == pytest.approx(ev(ref, name)["t_s"], abs=1e-9), name
    assert s["deployment"]["q_pa"] == pytest.approx(ref["deployment"]["q_pa"], rel=1e-9)
    assert s["criteria"] == ref["criteria"]
    assert s["ros"]["publish_dropped"] == 0        # a dead reader held the writers up, nothing was lost


def salvageable(bag: Path, tmp: Path) -> int:
    """`nrv salvage` recovers the bag; returns the number of vehicle states recovered."""
    from nrv_bag.bagio import check
    out = tmp / "salvaged"
    r = subprocess.run([sys.executable, "-m", "nrv.cli", "salvage", str(bag), "--out", str(out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = check(out)
    assert rep.status == "valid", rep
    return rep.messages.get("/nrv/vehicle_state", 0)


def the_fault(s, node, t_kill):
    """The fault entry of ``node``, detected within DETECT_S of our kill (``t_kill``, unix s: the
    simulator stamps the detection with the same clock). The time since the dead node's last
    heartbeat is not the bound: on a loaded machine that beat may have come late, before the kill."""
    fs = [f for f in s["faults"] if f["node"] == node]
    assert fs, s["faults"]
    f = fs[0]
    assert 0.0 < f["detected_unix_s"] - t_kill <= DETECT_S, (
        f"detected {f['detected_unix_s'] - t_kill:.3f} s after the kill; fault entry {json.dumps(f)}; "
        f"publish retries {s.get('ros', {}).get('publish_retries')}")
    assert any(e["name"] == "fault" and node in e["detail"] for e in s["events"]), s["events"]
    return f


# ----------------------------------------------------------------------------- recorder
@pytest.mark.parametrize("when", ["separation", "main_full_open"])
def test_recorder_killed_in_flight(tmp_path, when):
    """Between separation and chute / under the canopy: the flight goes on to its summary, the
    fault is reported (exit 1), the bag is salvageable."""
    f = Fly(tmp_path)
    f.wait_log(f": {when} ")
    # the recorder writes a chunk every 0.25 s and may lag the stream on a loaded machine: kill it
    # once its file holds some vehicle states (else there is nothing to salvage, by design)
    f.wait_states_on_disk()
    t_kill = f.kill("recorder")
    assert f.finish() == 1, f.err[-3000:]
    s = f.summary
    assert s and s["touchdown"] is not None and s["bag_complete"] is False
    fault = the_fault(s, "recorder", t_kill)
    assert fault["affects_flight"] is False and "salvage" in fault["effect"]
    same_flight_as_offline(s)
    assert "INCOMPLETE" in f.err
    assert salvageable(f.bag, tmp_path) > 0
    f.no_process_left()
    print(f"recorder killed after {when}: detected {fault['detected_unix_s'] - t_kill:.3f} s after the kill ({fault['wall_since_last_heartbeat_s']} s after its last heartbeat; {s['ros']['publish_retries']} publish retries; checks {fault['check_gap_s']} s apart; own beat held up {fault['own_heartbeat_stall_s']} s; "
          f"longest publish: own beat {fault['own_beat_publish_max_s']} s, state {fault['state_publish_max_s']} s)")


def test_recorder_killed_with_the_live_view(tmp_path):
    """nrv fly --live feeds the live node from the recorder (its tee). The recorder's death (after
    separation) is the recorder fault as above; the live view goes on: the stream broke off
    without its end record, so the live node subscribes over DDS and serves the rest."""
    import socket as _socket
    with _socket.socket() as k:
        k.bind(("127.0.0.1", 0))
        port = k.getsockname()[1]
    f = Fly(tmp_path, "--live", "--live-port", str(port))
    f.wait_log(": separation ")
    f.wait_states_on_disk()
    t_kill = f.kill("recorder")
    assert f.finish() == 1, f.err[-3000:]
    s = f.summary
    assert s and s["touchdown"] is not None and s["bag_complete"] is False
    the_fault(s, "recorder", t_kill)
    live = s["ros"]["live"]
    assert live["feed"] == "recorder" and live["served"] and not live["died_during_flight"], live
    log = (f.log / "live.log").read_text()
    line = [ln for ln in log.splitlines() if "stream broke off" in ln]
    assert len(line) == 1, log[-3000:]
    before = int(line[0].rsplit("messages from the recorder, ", 1)[1].split(" ", 1)[0])
    total = {ln.split("live: ", 1)[1].rsplit(": ", 1)[0]: int(ln.rsplit(": ", 1)[1])
             for ln in log.splitlines() if ln.startswith("live: /") and ln.rsplit(": ", 1)[1].isdigit()}
    # states kept coming over DDS after the switch, up to touchdown (the summary is latched)
    assert total["/nrv/vehicle_state"] > before + 1000, (before, total)
    assert total["/nrv/flight_summary"] >= 1
    f.no_process_left()


def test_recorder_killed_at_startup(tmp_path):
    f = Fly(tmp_path)
    t_kill = f.kill("recorder")
    assert f.finish() == 4, f.err[-3000:]
    d = [x for x in f.detections() if x.get("node") == "recorder"]
    assert d and d[0]["started"] is False
    assert d[0]["unix"] - t_kill <= DETECT_S, d
    assert "recorder" in f.err and "before the flight started" in f.err
    f.no_process_left()
    print(f"recorder killed at start-up: detected after {d[0]['unix'] - t_kill:.3f} s")


# ----------------------------------------------------------------------------- timer
def test_timer_killed_under_the_canopy(tmp_path):
    """The timer's job is done: the flight ends normally (same as offline) with the fault noted."""
    f = Fly(tmp_path)
    f.wait_log(": main_full_open ")
    t_kill = f.kill("timers")
    assert f.finish() == 1, f.err[-3000:]
    s = f.summary
    fault = the_fault(s, "timers", t_kill)
    assert fault["affects_flight"] is False and "work was done" in fault["effect"]
    same_flight_as_offline(s)
    assert s["bag_complete"] is True
    f.no_process_left()
    print(f"timer killed under the canopy: detected {fault['detected_unix_s'] - t_kill:.3f} s after the kill ({fault['wall_since_last_heartbeat_s']} s after its last heartbeat)")


# ----------------------------------------------------------------------------- design
def test_design_killed_after_the_push(tmp_path):
    """Once its settings are loaded the design node is not needed: the flight is unchanged."""
    f = Fly(tmp_path)
    f.wait_log(": armed ")
    t_kill = f.kill("design")
    assert f.finish() == 1, f.err[-3000:]
    s = f.summary
    fault = the_fault(s, "design", t_kill)
    assert fault["affects_flight"] is False
    same_flight_as_offline(s)
    assert s["bag_complete"] is True
    f.no_process_left()
    print(f"design killed in flight: detected {fault['detected_unix_s'] - t_kill:.3f} s after the kill ({fault['wall_since_last_heartbeat_s']} s after its last heartbeat)")


def test_design_killed_before_the_push(tmp_path):
    f = Fly(tmp_path, record=False)
    t_kill = f.kill("design")
    assert f.finish() == 4, f.err[-3000:]
    d = [x for x in f.detections() if x.get("node") == "design"]
    assert d and d[0]["started"] is False and d[0]["unix"] - t_kill <= DETECT_S, d
    assert "design" in f.err and "before the flight started" in f.err
    f.no_process_left()
    print(f"design killed before the push: detected after {d[0]['unix'] - t_kill:.3f} s")


# ----------------------------------------------------------------------------- simulator
def test_sim_killed(tmp_path):
    f = Fly(tmp_path)
    f.wait_log(": separation ")
    t_kill = f.kill("sim")
    assert f.finish() == 4, f.err[-3000:]
    d = [x for x in f.detections() if x.get("node") == "sim"]
    assert d and d[0]["unix"] - t_kill <= DETECT_S, d
    assert "the flight is lost" in f.err and "nrv salvage" in f.err
    assert salvageable(f.bag, tmp_path) > 0
    f.no_process_left()
    print(f"simulator killed: detected after {d[0]['unix'] - t_kill:.3f} s")


# ----------------------------------------------------------------------------- the launcher
def test_kill_9_of_nrv_fly_takes_the_nodes(tmp_path):
    f = Fly(tmp_path)
    f.wait_log(": separation ")
    pids = json.loads((f.log / "procs.json").read_text())
    f.p.kill()
    f.p.communicate()
    t0 = time.monotonic()
    f.no_process_left(within_s=15.0)
    print(f"kill -9 of nrv fly: its {len(pids)} nodes gone after {time.monotonic() - t0:.2f} s")


def test_sigint_just_after_touchdown_keeps_the_summary(tmp_path):
    f = Fly(tmp_path)
    f.wait_log("end: touchdown")
    f.p.send_signal(signal.SIGINT)
    code = f.finish()
    assert code == 130, f.err[-3000:]
    s = f.summary
    assert s is not None and s["touchdown"] is not None, f.err[-3000:]
    saved = json.loads((f.log / "summary.json").read_text())
    assert saved["touchdown"] == s["touchdown"]
    f.no_process_left()


# ----------------------------------------------------------------------------- run isolation
def test_two_runs_on_one_domain_second_refused(tmp_path):
    a = Fly(tmp_path / "a")
    a.wait_log("start: timer settings")
    b = Fly(tmp_path / "b", rate=0.0)
    assert b.finish() == 5, b.err[-3000:]
    assert "refused" in b.err and "ROS_DOMAIN_ID" in b.err
    assert a.finish() == 0, a.err[-3000:]
    s = a.summary
    assert s["fault"] is False and s["bag_complete"] is True
    assert s["ros"]["states_published"] == 20734   # 100 Hz grid to 207.28 s + the touchdown state
    same_flight_as_offline(s)
    a.no_process_left()
    b.no_process_left()


def test_same_run_name_second_refused(tmp_path, ros_domain_id):
    """Different domains, one bag directory: the second run is refused."""
    bag_env = {"ROS_DOMAIN_ID": str((ros_domain_id % 100) + 101)}   # another domain (102..201)
    a = Fly(tmp_path, rate=RATE)
    a.wait_log("start: timer settings")
    argv = [sys.executable, "-m", "nrv.cli", "fly", "--json", "--bag", str(a.bag), "--log-dir", str(tmp_path / "b")]
    r = subprocess.run(argv, cwd=ROOT, env={**tagged_env(a.tag), **bag_env}, capture_output=True, text=True, timeout=120)
    # refused with the reason: before any node (exit 2, the bag exists) or by the bag's lock (exit 5)
    assert r.returncode in (2, 5) and "bag" in r.stderr, r.stderr[-3000:]
    assert ("refused" in r.stderr or "already exists" in r.stderr), r.stderr[-3000:]
    assert a.finish() == 0, a.err[-3000:]
    assert a.summary["bag_complete"] is True
    a.no_process_left()
