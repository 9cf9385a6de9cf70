"""nrv replay over real DDS: counts/QoS, and hardware-in-the-loop replay into a fresh timer node.

HIL: the recorded /nrv/vehicle_state (+ /clock) of bags/default_flight is replayed into a
fresh nrv_timers timer node (the node's own class, nrv_timers.ros.timer_node.TimerNode, same
power-on settings as the recorded flight: 35 g / 2.5 s / 8.14 s, 1 ms tick); its
/nrv/timer_status and /nrv/timer_command are recorded by the recorder node and compared with
the arming/separation/chute times in the original bag: equal within the 1 ms resolution.
"""
from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from nrv_sim.tools.recorded import RecordedFlight

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "default_flight"

# The timer node's class, spun with a SingleThreadedExecutor (rclpy 7.1.6's EventsExecutor
# was seen not to run callbacks on these machines).
TIMER = """
import sys, rclpy
from rclpy.executors import SingleThreadedExecutor, ExternalShutdownException
from nrv_timers.ros.timer_node import TimerNode
from nrv_ros.common import rclpy_init
rclpy_init()
node = TimerNode()
ex = SingleThreadedExecutor(); ex.add_node(node)
print("timer up", flush=True)
try:
    ex.spin()
except (KeyboardInterrupt, ExternalShutdownException):
    pass
"""


def _recorder(bag: Path, *topics: str) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-m", "nrv_sim.ros.recorder_node", "--bag", str(bag),
                          "--no-discover", "--topics", *topics], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert "recording" in p.stdout.readline()
    return p


def _replay(*args: str, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "nrv_sim.ros.replay", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def _stop(p: subprocess.Popen) -> None:
    p.send_signal(signal.SIGINT)
    try:
        p.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()


@pytest.fixture(scope="module")
def default_bag():
    if not BAG.is_dir():
        pytest.fail(f"{BAG} missing (the default flight bag ships with the repository)")
    return BAG


def test_replay_counts_timing_and_latched_qos(tmp_path, default_bag):
    """Every message of the selected topics arrives once; latched topics latched."""
    out = tmp_path / "again"
    rec = _recorder(out, "/nrv/vehicle_state", "/nrv/timer_settings", "/nrv/flight_event")
    try:
        t0 = time.monotonic()
        r = _replay(str(default_bag), "--topics", "/nrv/vehicle_state", "/nrv/timer_settings",
                    "/nrv/flight_event", "--duration", "30", "--rate", "15", "--wait-subscribers")
        wall = time.monotonic() - t0
        assert r.returncode == 0, r.stderr
    finally:
        _stop(rec)
    orig = RecordedFlight(str(default_bag))
    n_expected = int(sum(1 for t in orig.s["t_s"] if t < orig.s["t_s"][0] + 30))
    with AnyReader([out]) as reader:
        counts = {}
        for c, _t, _raw in reader.messages():
            counts[c.topic] = counts.get(c.topic, 0) + 1
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert counts["/nrv/vehicle_state"] == n_expected
    assert counts["/nrv/timer_settings"] == 1
    assert wall > 30 / 15 * 0.9  # paced on log_time, not as fast as possible
    # the replayed stream is the recorded one, byte for byte in content
    from nrv_bag.bagio import BagReader
    a = [d for _t, _l, d in BagReader(default_bag).messages("/nrv/vehicle_state")][:n_expected]
    b = [d for _t, _l, d in BagReader(out).messages("/nrv/vehicle_state")]
    assert [x[4:] for x in a] == [x[4:] for x in b]
    # the replayer offered each topic the topic table's reliability and durability (latched topics
    # transient_local, the stream volatile), as the recorder saw and wrote it
    from nrv_ros.topics import TOPICS
    assert set(qos) == {"/nrv/vehicle_state", "/nrv/timer_settings", "/nrv/flight_event"}, qos
    for topic, offers in qos.items():
        want = TOPICS[topic][1]
        assert offers, topic
        for q in offers:
            assert q.reliability.name.lower() == want["reliability"], (topic, q.reliability, want)
            assert q.durability.name.lower() == want["durability"], (topic, q.durability, want)
    assert TOPICS["/nrv/timer_settings"][1]["durability"] == "transient_local"


def test_replay_bad_input_one_line(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap at all")
    for args in ([str(tmp_path / "missing")], [str(junk)], [str(BAG), "--topics", "/nope"],
                 [str(BAG), "--rate", "0"]):
        r = _replay(*args, timeout=60)
        assert r.returncode == 2, (args, r.stderr)
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_hil_replay_into_fresh_timer_reproduces_event_times(tmp_path, default_bag):
    orig = RecordedFlight(str(default_bag))
    want = orig.timer_times()
    ev = orig.events()
    assert all(math.isfinite(v) for v in want.values()), want
    out = tmp_path / "hil"
    timer = subprocess.Popen([sys.executable, "-c", TIMER], cwd=ROOT, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        assert "timer up" in timer.stdout.readline()
        rec = _recorder(out, "/nrv/timer_status", "/nrv/timer_command")
        try:
            # up to 5 s after the recorded chute command, at 10x
            r = _replay(str(default_bag), "--topics", "/clock", "/nrv/vehicle_state",
                        "--duration", f"{want['t_cd_fire_s'] + 5:.3f}", "--rate", "10",
                        "--wait-subscribers", "--quiet")
            assert r.returncode == 0, r.stderr
            time.sleep(0.5)
        finally:
            _stop(rec)
    finally:
        _stop(timer)
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg
    from nrv_bag.bagio import BagReader
    br = BagReader(out)
    store = get_typestore(Stores.EMPTY)
    for t in ("/nrv/timer_status", "/nrv/timer_command"):
        store.register(get_types_from_msg(br.topic_info[t].definition, br.types[t]))
    status = [store.deserialize_cdr(d, br.types[t]) for t, _l, d in br.messages("/nrv/timer_status")]
    cmds = [store.deserialize_cdr(d, br.types[t]) for t, _l, d in br.messages("/nrv/timer_command")]
    assert status and len(cmds) == 2, (len(status), len(cmds))
    last = max(status, key=lambda m: m.seq)
    got = {"t_arm_s": last.t_arm_s, "t_sep_fire_s": last.t_sep_fire_s, "t_cd_fire_s": last.t_cd_fire_s}
    for k in want:
        assert abs(got[k] - want[k]) <= 1e-3 + 1e-9, (k, got[k], want[k])
    assert abs(got["t_arm_s"] - ev["armed"]["t_s"]) <= 1e-3
    assert [c.command for c in sorted(cmds, key=lambda c: c.seq)] == [1, 2]
    assert abs(cmds[0].t_fire_s - ev["separation"]["t_s"]) <= 1e-3
    assert abs(cmds[1].t_fire_s - ev["chute_deploy"]["t_s"]) <= 1e-3


def _count(bag: Path, topic: str) -> int:
    from nrv_bag.bagio import BagReader
    return BagReader(bag).counts.get(topic, 0)


def test_replay_start_paused_and_loop(tmp_path, default_bag):
    """--start-paused publishes nothing until SIGUSR1; --loop plays the bag again and again."""
    n_events = _count(default_bag, "/nrv/flight_event")
    assert n_events >= 5
    args = [sys.executable, "-m", "nrv_sim.ros.replay", str(default_bag), "--topics", "/nrv/flight_event",
            "--rate", "100", "--start-paused", "--loop"]
    # paused, never resumed: nothing arrives
    rec = _recorder(tmp_path / "paused", "/nrv/flight_event")
    play = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.PIPE)
    try:
        assert "paused" in play.stdout.readline()
        time.sleep(2.0)
    finally:
        _stop(play)
        _stop(rec)
    assert _count(tmp_path / "paused", "/nrv/flight_event") == 0
    # resumed with SIGUSR1, looping: more than one pass of the bag arrives
    rec = _recorder(tmp_path / "looped", "/nrv/flight_event")
    play = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.PIPE)
    try:
        assert "paused" in play.stdout.readline()
        time.sleep(1.0)
        play.send_signal(signal.SIGUSR1)
        time.sleep(6.0)           # 207 s of bag at 100 x: ~2 s a pass
    finally:
        _stop(play)
        _stop(rec)
    assert play.returncode == 0
    assert _count(tmp_path / "looped", "/nrv/flight_event") > n_events


def test_replay_from_the_plain_venv(default_bag):
    """`nrv replay` works from the activated venv alone (no workspace overlay sourced)."""
    import os
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "LD_LIBRARY_PATH", "AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH",
                        "CMAKE_PREFIX_PATH", "NRV_OVERLAY_REEXEC", "_ROS_WHEELS_BOOTSTRAP_COMPLETE")}
    r = subprocess.run([sys.executable, "-m", "nrv.cli", "replay", str(default_bag), "--topics",
                        "/nrv/flight_event", "--duration", "1", "--rate", "50"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "/nrv/flight_event:" in r.stdout
