"""Closed-loop ROS 2 flight (issue 5): real node processes over real DDS, no rclpy mocks.

Every process runs on this test run's own ROS_DOMAIN_ID with localhost-only discovery
(tests/conftest.py). Flights use `nrv fly --json --no-record` (as a subprocess of the venv's
python) and are compared with the offline model `nrv_sim.flight.fly` with the same 1 ms tick.
"""
from __future__ import annotations

import ast
import json
import math
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / "ros2_ws" / "install"
TICK = 0.001
FLY_TIMEOUT = 150

pytestmark = pytest.mark.skipif(not (INSTALL / "nrv_msgs").is_dir(), reason="ROS 2 workspace not built (make setup)")


# ----------------------------------------------------------------------------- helpers
def tagged_env(tag: str) -> dict:
    env = dict(os.environ)
    env["NRV_TEST_TAG"] = tag
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return env


def procs_with_tag(tag: str) -> list[int]:
    """pids whose environment carries NRV_TEST_TAG=tag (a /proc scan, no psutil)."""
    needle = f"NRV_TEST_TAG={tag}".encode()
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/environ", "rb") as f:
                env = f.read()
            with open(f"/proc/{d}/stat") as f:
                state = f.read().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if needle in env.split(b"\0") and state != "Z":
            out.append(int(d))
    return out


def nrv_fly(*args, tag=None, extra_env=None, timeout=FLY_TIMEOUT):
    tag = tag or uuid.uuid4().hex
    env = tagged_env(tag)
    if extra_env:
        env.update(extra_env)
    r = subprocess.run([sys.executable, "-m", "nrv.cli", "fly", "--json", "--no-record", *args],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
    summary = json.loads(r.stdout) if r.stdout.strip().startswith("{") else None
    return r, summary, tag


def offline(ca_before, ca_after, **kw):
    from nrv_sim.config import load_mission
    from nrv_sim.flight import fly
    from nrv_sim.hardware import HardwareModel
    return fly(load_mission(), ca_before=ca_before, ca_after=ca_after, record=False,
               hardware=HardwareModel(clock_tick_s=TICK), **kw).summary


def ev(summary, name):
    for e in summary["events"]:
        if e["name"] == name:
            return e
    return None


def event_table(summary):
    return [(e["name"], e["t_s"], e["state"]["q_pa"], e["state"]["altitude_m"]) for e in summary["events"]]


_cache: dict = {}


def fly_case(ca_before, ca_after):
    key = (ca_before, ca_after)
    if key not in _cache:
        r, s, tag = nrv_fly("--ca-before", ca_before, "--ca-after", ca_after)
        assert r.returncode == 0, f"nrv fly failed ({r.returncode}):\n{r.stderr[-4000:]}"
        assert not procs_with_tag(tag), "processes left behind"
        _cache[key] = s
    return _cache[key]


# ----------------------------------------------------------------------------- settings service
def test_settings_service_accept_refuse(ros_domain_id):
    """Accepted; refused when invalid; refused after arming (the timer armed by a real state)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from nrv_ros import common as rc
    from nrv_msgs.msg import TimerSettings, TimerStatus, VehicleState
    from nrv_msgs.srv import LoadTimerSettings

    tag = uuid.uuid4().hex
    timer = subprocess.Popen([sys.executable, "-m", "nrv_timers.ros.timer_node"], cwd=ROOT, env=tagged_env(tag),
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    ctx = rclpy.Context()
    rc.rclpy_init(context=ctx)       # DDS on loopback, as the nodes
    try:
        node = Node("test_client", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        status = []
        node.create_subscription(TimerStatus, rc.T_STATUS, status.append, rc.qos_latched(1))
        pub = node.create_publisher(VehicleState, rc.T_STATE, rc.qos_stream())
        cli = node.create_client(LoadTimerSettings, rc.S_LOAD)
        t0 = time.monotonic()
        while not cli.service_is_ready() or pub.get_subscription_count() < 1:
            ex.spin_once(timeout_sec=0.05)
            assert time.monotonic() - t0 < 30, "timer node did not come up"

        def call(th, ts, tc, did="test"):
            fut = cli.call_async(LoadTimerSettings.Request(settings=TimerSettings(
                threshold_g=th, t_sep_s=ts, t_cd_s=tc, design_id=did, design_hash="")))
            t1 = time.monotonic()
            while not fut.done():
                ex.spin_once(timeout_sec=0.05)
                assert time.monotonic() - t1 < 10
            return fut.result()

        r = call(30.0, 2.0, 8.0, "good")
        assert r.accepted, r.reason
        for bad, field in (((math.nan, 2.0, 8.0), "threshold_g"), ((30.0, -1.0, 8.0), "t_sep_s"),
                           ((30.0, 2.0, 0.0), "t_cd_s"), ((500.0, 2.0, 8.0), "threshold_g")):
            r = call(*bad)
            assert not r.accepted and field in r.reason, (bad, r.reason)

        def wait_status(pred):
            t1 = time.monotonic()
            while not (status and pred(status[-1])):
                ex.spin_once(timeout_sec=0.05)
                assert time.monotonic() - t1 < 10, status[-1] if status else None
            return status[-1]
        st = wait_status(lambda s: s.settings.design_id == "good")
        assert (st.settings.threshold_g, st.settings.t_sep_s, st.settings.t_cd_s) == (30.0, 2.0, 8.0)
        assert st.watch_level_g == 30.0 and st.watch_direction == 1 and st.settings_version == 1
        # arm it: a state with the comparator closed at t = 1.234 s (an exchange)
        m = VehicleState(t_s=1.234, seq=1, exchange=True, gswitch_closed=True, ax_g=31.0)
        pub.publish(m)
        st = wait_status(lambda s: s.last_input_seq == 1)
        assert st.state == TimerStatus.STATE_ARMED and st.locked and st.t_arm_s == 1.234
        assert st.next_wakeup_s == pytest.approx(3.234, abs=1e-12)
        r = call(40.0, 2.0, 8.0, "late")
        assert not r.accepted and "locked" in r.reason, r.reason
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
        timer.send_signal(signal.SIGINT)
        out, _ = timer.communicate(timeout=10)
    assert timer.returncode == 0, out
    # every decision is logged
    assert "ACCEPTED" in out and out.count("REFUSED") == 5, out


def design_doc(data_hash=None, t_cd_s=8.0):
    """A real design file (worst-case histories recorded by re-flight) for the paper's settings."""
    from nrv_sim.config import load_mission
    from nrv_sim.history import BoundSelect
    from nrv_design import worstcase
    from nrv_design.core import Design
    m = load_mission()
    d = Design(-27.55, 2.5, t_cd_s, 35.0)
    wmax = worstcase.record(m, d, "max", BoundSelect("max", "min"), source="boundary")
    wmin = worstcase.record(m, d, "min", BoundSelect("min", "max"), source="boundary")
    from nrv_sim.designfile import SCHEMA, flight_spec_of
    return {"schema": SCHEMA, "flight_spec": flight_spec_of(m, d), "G": 1.0,
            "predicted": worstcase.predicted_block(m, wmax, wmin, 2000.0, "boundary structure"),
            "worst_case": {"max": wmax.to_dict(), "min": wmin.to_dict()},
            "provenance": {"data_hash": data_hash or m.data_hash(), "hashes": {}}}


def test_design_node_refuses_hash_mismatch(tmp_path):
    d = tmp_path / "design.json"
    d.write_text(json.dumps(design_doc(data_hash="0" * 64)))
    r = subprocess.run([sys.executable, "-m", "nrv_design.ros.design_node", "--design", str(d), "--exit-after-push",
                        "--service-timeout-s", "2"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 3, r.stdout + r.stderr
    assert "other data" in r.stdout + r.stderr


def test_design_node_refuses_failing_worst_case(tmp_path):
    d = tmp_path / "design.json"
    d.write_text(json.dumps(design_doc()))       # q_min about 740 psf: below the 800 psf criterion
    r = subprocess.run([sys.executable, "-m", "nrv_design.ros.design_node", "--design", str(d), "--exit-after-push",
                        "--service-timeout-s", "2"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 3 and "worst case" in r.stdout + r.stderr, r.stdout + r.stderr
    # with --force it is pushed (here: no timer, so the service wait times out -> 5)
    r = subprocess.run([sys.executable, "-m", "nrv_design.ros.design_node", "--design", str(d), "--exit-after-push",
                        "--force", "--service-timeout-s", "1"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 5, r.stdout + r.stderr


def test_design_node_refuses_forged_prediction(tmp_path):
    """A design file whose predicted q range was edited is refused even with --force: the node
    re-flies the file's worst-case histories and they give other numbers."""
    from nrv_sim import units as u
    doc = design_doc()
    doc["predicted"].update(q_min_psf=1000.0, q_min_pa=u.psf_to_pa(1000.0), all_pass=True)
    d = tmp_path / "forged.json"
    d.write_text(json.dumps(doc))
    r = subprocess.run([sys.executable, "-m", "nrv_design.ros.design_node", "--design", str(d), "--exit-after-push",
                        "--force", "--service-timeout-s", "1"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 3, r.stdout + r.stderr
    assert "forged" in r.stdout + r.stderr and "predicted.q_min_pa" in r.stdout + r.stderr


def test_nrv_fly_optimize_flies_the_optimisers_design(tmp_path):
    """nrv fly --optimize: the optimiser's design (out/design.json) is pushed and flown; its
    predicted worst case fails the 800 psf floor with our tables, so it is refused without --force."""
    r, s, tag = nrv_fly("--optimize", "--optimize-method", "paper", "--stop", "chute")
    assert r.returncode == 3 and "REFUSED" in r.stderr, r.stderr[-2000:]
    # the file the optimiser wrote, pushed with --force (the optimiser is not run twice)
    r, s, tag = nrv_fly("--design", str(ROOT / "out" / "design.json"), "--force", "--stop", "chute")
    assert r.returncode == 0, r.stderr[-3000:]
    from nrv_sim.designfile import design_point
    design = design_point(json.loads((ROOT / "out" / "design.json").read_text()))
    assert s["settings"]["t_sep_s"] == pytest.approx(design["t_sep_s"], abs=1e-12)
    assert s["settings"]["t_cd_s"] == pytest.approx(design["t_cd_s"], abs=1e-12)
    assert s["settings"]["gamma0_deg"] == pytest.approx(design["gamma0_deg"], abs=1e-9)
    assert s["ros"]["timer"]["design_hash"]
    assert not procs_with_tag(tag)


# ----------------------------------------------------------------------------- closed loop vs offline
@pytest.mark.parametrize("case", [("nominal", "nominal"), ("max", "min"), ("min", "max")])
def test_closed_loop_matches_offline(case):
    s = fly_case(*case)
    ref = offline(*case)
    assert s["schema"] == ref["schema"] == "nrv-flight-summary/1"
    assert s["fault"] is False and s["touchdown"] is not None
    assert s["ros"]["exchanges"] >= 4 and s["ros"]["timer"]["clock_tick_s"] == TICK
    for name in ("armed", "separation", "chute_deploy"):
        a, b = ev(s, name), ev(ref, name)
        assert a and b, name
        assert abs(a["t_s"] - b["t_s"]) <= 1e-3, (name, a["t_s"], b["t_s"])
        assert a["t_s"] == pytest.approx(b["t_s"], abs=1e-9), (name, a["t_s"], b["t_s"])   # in fact identical
    # the fire times are on the 1 ms tick of the ideal timer
    t_arm = ev(s, "armed")["t_s"]
    st = s["settings"]
    ideal_sep = math.ceil((t_arm + st["t_sep_s"]) / TICK - 1e-9) * TICK
    assert abs(ev(s, "separation")["t_s"] - ideal_sep) <= 1e-9
    assert abs(ev(s, "chute_deploy")["t_s"] - (ideal_sep + st["t_cd_s"])) <= 1e-3
    q, qr = s["deployment"]["q_pa"], ref["deployment"]["q_pa"]
    assert abs(q - qr) <= 0.005 * qr
    assert q == pytest.approx(qr, rel=1e-9)
    assert s["criteria"] == ref["criteria"]
    assert s["touchdown"]["t_s"] == pytest.approx(ref["touchdown"]["t_s"], rel=1e-9)


#: hardware models flown closed loop and offline with the same options (nrv fly's flight options;
#: the tick is --clock-tick-s there and TICK offline)
HARDWARE_CASES = {
    "continuous": (["--timer-drift-ppm", "80", "--threshold-offset-g", "0.7", "--accel-bias-g", "-0.4",
                    "--gswitch-dwell-s", "0.004"],
                   dict(clock_drift_ppm=80.0, threshold_offset_g=0.7, bias_g=-0.4, dwell_s=0.004)),
    "sampled": (["--accel-rate-hz", "200", "--accel-noise-g", "0.6", "--seed", "7", "--gswitch-dwell-s", "0.01",
                 "--timer-drift-ppm", "-150"],
                dict(sample_rate_hz=200.0, noise_sigma_g=0.6, seed=7, dwell_s=0.01, clock_drift_ppm=-150.0)),
}


@pytest.mark.parametrize("case", sorted(HARDWARE_CASES))
def test_closed_loop_flies_the_whole_hardware_model_as_offline(case):
    """The closed loop carries the whole hardware model (drift, threshold offset, bias, dwell; a
    sampled accelerometer with noise): the same events as the offline model with the same options,
    and the summary records the model flown; the ideal timer's events differ (the test is not
    vacuous)."""
    from nrv_sim.config import load_mission
    from nrv_sim.flight import fly
    from nrv_sim.hardware import HardwareModel
    opts, fields = HARDWARE_CASES[case]
    hw = HardwareModel(clock_tick_s=TICK, **fields)
    r, s, tag = nrv_fly("--stop", "chute", *opts)
    assert r.returncode == 0, f"nrv fly failed ({r.returncode}):\n{r.stderr[-4000:]}"
    ref = fly(load_mission(), record=False, stop="chute", hardware=hw).summary
    ideal = fly(load_mission(), record=False, stop="chute", hardware=HardwareModel(clock_tick_s=TICK)).summary
    assert s["fault"] is False
    assert s["settings"]["timer_hardware"] == ref["settings"]["timer_hardware"] == {**HardwareModel().__dict__,
                                                                                      **hw.__dict__}
    for name in ("armed", "separation", "chute_deploy"):
        a, b = ev(s, name), ev(ref, name)
        assert a and b, name
        assert a["t_s"] == pytest.approx(b["t_s"], abs=1e-9), (name, a["t_s"], b["t_s"])
    assert s["deployment"]["q_pa"] == pytest.approx(ref["deployment"]["q_pa"], rel=1e-9)
    assert abs(ev(s, "armed")["t_s"] - ev(ideal, "armed")["t_s"]) > 1e-4
    # the flight specification flown, as data, the same both ways (timer settings from the timer node)
    fs, fr = s["flight_spec"], ref["flight_spec"]
    for k in ("hardware", "entry", "ca_rule", "tolerances", "dispersions", "stop"):
        assert fs[k] == fr[k], k
    assert {k: fs["timer"][k] for k in ("threshold_g", "t_sep_s", "t_cd_s")} == \
        {k: fr["timer"][k] for k in ("threshold_g", "t_sep_s", "t_cd_s")}
    # the g-switch and its accelerometer fly in the simulator: its samples, dwell starts and resets
    # are no exchanges; the timer hears of the switch only when it closes (plus the start and the
    # two deadlines): at most a handful of exchanges, where each sample before arming was one
    assert s["ros"]["exchanges"] <= 6, s["ros"]["exchanges"]


def test_nrv_fly_prints_the_report():
    """What `make run` shows: nrv fly without --json prints the report and the ROS 2 line."""
    tag = uuid.uuid4().hex
    r = subprocess.run([sys.executable, "-m", "nrv.cli", "fly", "--no-record", "--stop", "chute"], cwd=ROOT,
                       env=tagged_env(tag), capture_output=True, text=True, timeout=FLY_TIMEOUT)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Traceback" not in r.stderr and "all criteria:" in r.stdout and "ROS 2: " in r.stdout, r.stdout[-2000:]
    assert "exchanges" in r.stdout.splitlines()[-1]


def test_nrv_fly_refuses_the_offline_tick_option():
    r, s, _ = nrv_fly("--timer-tick-s", "0.002")
    assert r.returncode == 2 and s is None
    assert "--timer-tick-s" in r.stderr and "--clock-tick-s" in r.stderr and "Traceback" not in r.stderr
    r, s, _ = nrv_fly("--accel-noise-g", "0.5")
    assert r.returncode == 2 and "--accel-noise-g" in r.stderr and "Traceback" not in r.stderr


def test_determinism_two_runs_identical():
    a = fly_case("nominal", "nominal")
    r, b, _ = nrv_fly("--ca-before", "nominal", "--ca-after", "nominal")
    assert r.returncode == 0, r.stderr[-3000:]
    assert event_table(a) == event_table(b)
    assert a["deployment"] == b["deployment"] and a["touchdown"] == b["touchdown"]


def test_under_cpu_load_identical():
    a = fly_case("min", "max")
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"], start_new_session=True) for _ in range(3)]
    try:
        r, b, _ = nrv_fly("--ca-before", "min", "--ca-after", "max")
    finally:
        for h in hogs:
            os.killpg(h.pid, signal.SIGKILL)
            h.wait()
    assert r.returncode == 0, r.stderr[-3000:]
    assert event_table(a) == event_table(b)


def test_realtime_pacing_identical_until_chute():
    """Paced (here 4 x real time, to chute deployment) gives the same events as as-fast-as-possible."""
    a = fly_case("nominal", "nominal")
    r, b, _ = nrv_fly("--rate-factor", "4", "--stop", "chute")
    assert r.returncode == 0, r.stderr[-3000:]
    assert b["ros"]["flight_wall_s"] >= 17.44 / 4 * 0.95
    tab_b = event_table(b)
    assert tab_b == event_table(a)[: len(tab_b)]
    assert b["deployment"] == a["deployment"]


def test_full_lockstep_same_result():
    """A 1 ms lockstep (every frame an exchange) to chute deployment = the event-driven exchange."""
    a = fly_case("nominal", "nominal")
    r, b, _ = nrv_fly("--lockstep-dt-s", "0.001", "--stop", "chute", timeout=600)   # 17 440 exchanges: slow under load
    assert r.returncode == 0, r.stderr[-3000:]
    assert b["ros"]["exchanges"] >= 17000
    assert ev(b, "separation")["t_s"] == ev(a, "separation")["t_s"]
    assert ev(b, "chute_deploy")["t_s"] == ev(a, "chute_deploy")["t_s"]
    # the integrator's steps end on every 1 ms frame in lockstep: same result to integrator precision
    assert ev(b, "armed")["t_s"] == pytest.approx(ev(a, "armed")["t_s"], abs=1e-6)
    assert b["deployment"]["q_pa"] == pytest.approx(a["deployment"]["q_pa"], rel=1e-6)


# ----------------------------------------------------------------------------- faults and shutdown
def _start_fly(tag, *args, log_dir):
    return subprocess.Popen([sys.executable, "-m", "nrv.cli", "fly", "--json", "--no-record",
                             "--log-dir", str(log_dir), *args], cwd=ROOT, env=tagged_env(tag),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_log(path: Path, text: str, timeout=60):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if path.exists() and text in path.read_text(errors="replace"):
            return
        time.sleep(0.05)
    raise AssertionError(f"{text!r} not in {path}")


def _pid_of(tag, module):
    for pid in procs_with_tag(tag):
        try:
            cmd = open(f"/proc/{pid}/cmdline", "rb").read().split(b"\0")
        except OSError:
            continue
        if module.encode() in cmd:
            return pid
    return None


def test_killed_timer_node_fault(tmp_path):
    tag = uuid.uuid4().hex
    p = _start_fly(tag, "--rate-factor", "1", log_dir=tmp_path)
    try:
        _wait_log(tmp_path / "sim.log", "start: timer settings")
        time.sleep(1.0)                                  # t ~ 1 s, before arming (6.8 s)
        pid = _pid_of(tag, "nrv_timers.ros.timer_node")
        assert pid
        os.kill(pid, signal.SIGKILL)
        t_kill = time.time()
        out, err = p.communicate(timeout=90)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 1, err[-3000:]
    s = json.loads(out)
    assert s["fault"] is True and s["faults"]
    f = s["faults"][0]
    assert 0.0 < f["detected_unix_s"] - t_kill <= 2.0, (f["detected_unix_s"] - t_kill, f)
    assert "timer" in f["reason"]
    assert ev(s, "fault") is not None
    assert ev(s, "armed") is None and ev(s, "chute_deploy") is None   # flew on without the timer
    assert s["touchdown"] is not None and s["criteria"]["all_pass"] is False
    assert not procs_with_tag(tag)


def test_sigint_stops_everything(tmp_path):
    tag = uuid.uuid4().hex
    p = _start_fly(tag, "--rate-factor", "1", log_dir=tmp_path)
    try:
        _wait_log(tmp_path / "sim.log", "start: timer settings")
        assert len(procs_with_tag(tag)) >= 4          # nrv + timers + design + sim
        p.send_signal(signal.SIGINT)
        p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130
    time.sleep(0.2)
    assert not procs_with_tag(tag), "processes left behind after SIGINT"


def test_node_crash_stops_everything(tmp_path):
    tag = uuid.uuid4().hex
    p = _start_fly(tag, "--rate-factor", "1", log_dir=tmp_path)
    try:
        _wait_log(tmp_path / "sim.log", "start: timer settings")
        os.kill(_pid_of(tag, "nrv_sim.ros.sim_node"), signal.SIGKILL)
        p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode not in (0, None)
    time.sleep(0.2)
    assert not procs_with_tag(tag), "processes left behind after a node crash"


# ----------------------------------------------------------------------------- entry points
@pytest.mark.parametrize("module", ["nrv_sim.ros.sim_node", "nrv_timers.ros.timer_node", "nrv_design.ros.design_node"])
def test_python_m_help(module):
    r = subprocess.run([sys.executable, "-m", module, "--help"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "usage" in r.stdout, r.stderr


@pytest.mark.parametrize("bad", [("--gamma0-deg", "10"), ("--heartbeat-timeout-s", "0.5"),
                                 ("--heartbeat-timeout-s", "nan")], ids=["gamma0", "heartbeat-short", "heartbeat-nan"])
def test_nrv_fly_bad_input_exit_2(bad):
    r = subprocess.run([sys.executable, "-m", "nrv.cli", "fly", *bad], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.startswith("error:") and len(r.stderr.strip().splitlines()) == 1
    assert bad[0] in r.stderr


def test_launch_file_names_installed_executables():
    """Without `launch` (not on PyPI): every Node(package=..., executable=...) of the launch file
    is an executable the workspace installs where `ros2 run`/`ros2 launch` look for it, and the
    launch file is installed into the package's share directory."""
    path = ROOT / "nrv_sim" / "launch" / "nrv_flight.launch.py"
    nodes = []
    for call in ast.walk(ast.parse(path.read_text())):
        if isinstance(call, ast.Call) and getattr(call.func, "id", None) == "Node":
            kw = {k.arg: k.value.value for k in call.keywords if isinstance(k.value, ast.Constant)}
            nodes.append((kw["package"], kw["executable"]))
    assert sorted(nodes) == sorted([("nrv_timers", "timers"), ("nrv_design", "design"),
                                    ("nrv_sim", "recorder"), ("nrv_sim", "sim"), ("nrv_sim", "live")])
    for pkg, exe in nodes:
        assert (INSTALL / pkg / "lib" / pkg / exe).is_file(), (pkg, exe)
    assert (INSTALL / "nrv_sim" / "share" / "nrv_sim" / "launch" / path.name).exists()


def test_launch_file_valid():
    path = ROOT / "nrv_sim" / "launch" / "nrv_flight.launch.py"
    ast.parse(path.read_text())
    try:
        import launch  # noqa: F401
        import launch_ros  # noqa: F401
    except ImportError:
        pytest.skip("launch/launch_ros not installed (not on PyPI)")
    import importlib.util
    spec = importlib.util.spec_from_file_location("nrv_flight_launch", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.generate_launch_description() is not None


# ----------------------------------------------------------------------------- with the real ROS 2 tools
# (ros2cli, launch, launch_ros from ../shared/ros2-tools, installed by `make setup` when present)
def _ros2_tools_reason():
    import shutil
    venv_ros2 = Path(sys.prefix) / "bin" / "ros2"
    if not venv_ros2.exists() and not shutil.which("ros2"):
        return ("the real ros2 tools are not installed (make setup installs them from NRV_ROS2_TOOLS or "
                "../shared/ros2-tools when present)")
    if not (Path(sys.prefix) / "opt" / "ros2-tools" / "local_setup.bash").exists():
        return "ros2-tools' composition_interfaces not built (make setup)"
    return None


needs_ros2 = pytest.mark.skipif(_ros2_tools_reason() is not None, reason=str(_ros2_tools_reason()))


def ros2_sh(cmd: str, tag: str, cwd=ROOT, **kw):
    """A shell command in the project environment (scripts/env.sh: venv, ros2-tools, workspace)."""
    return subprocess.Popen(["bash", "-c", f". {ROOT}/scripts/env.sh && exec {cmd}"], cwd=cwd, env=tagged_env(tag),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True, **kw)


def ros2_run(cmd: str, tag=None, timeout=120):
    p = ros2_sh(cmd, tag or uuid.uuid4().hex)
    try:
        out, _ = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.communicate()
    return p.returncode, out


def _stop(p, timeout=20):
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGINT)
    try:
        out, _ = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, _ = p.communicate()
    return out


def bag_counts(bag):
    from nrv_bag.bagio import check
    rep = check(bag)
    assert rep.status == "valid", rep
    return rep.messages


@needs_ros2
def test_ros2_pkg_executables():
    for pkg, exes in (("nrv_sim", {"recorder", "sim", "live"}), ("nrv_timers", {"timers"}), ("nrv_design", {"design"})):
        code, out = ros2_run(f"ros2 pkg executables {pkg}")
        assert code == 0, out
        assert {ln.split()[1] for ln in out.splitlines() if ln.startswith(pkg + " ")} == exes, out


@needs_ros2
def test_ros2_run_every_node_records_the_whole_flight(tmp_path):
    """README's four `ros2 run` commands, the simulator started FIRST and the recorder last: the
    readiness handshake holds the start until the recorder is subscribed, so the bag is complete
    (the recorder exits 0); `-p rate_factor:=0` is an INTEGER parameter for a float."""
    tag = uuid.uuid4().hex
    bag, summ = tmp_path / "bag", tmp_path / "summary.json"
    sim = ros2_sh(f"ros2 run nrv_sim sim --ros-args -p rate_factor:=0 -p wait_for_recorder:=true -p summary_out:={summ}", tag)
    timers = ros2_sh("ros2 run nrv_timers timers", tag)
    design = ros2_sh("ros2 run nrv_design design", tag)
    try:
        time.sleep(3.0)
        assert sim.poll() is None, sim.communicate()[0]
        assert not summ.exists()                     # waiting for the recorder
        rec = ros2_sh(f"ros2 run nrv_sim recorder --bag {bag} --exit-when-complete", tag)
        rec_out, _ = rec.communicate(timeout=FLY_TIMEOUT)
        sim_out, _ = sim.communicate(timeout=60)
    finally:
        for p in (sim, timers, design):
            _stop(p)
    assert sim.returncode == 0, sim_out[-3000:]
    assert rec.returncode == 0, rec_out[-3000:]
    s = json.loads(summ.read_text())
    counts = bag_counts(bag)
    assert counts["/nrv/vehicle_state"] == counts["/clock"] == s["ros"]["states_published"]
    ref = offline("nominal", "nominal")
    assert s["deployment"]["q_pa"] == pytest.approx(ref["deployment"]["q_pa"], rel=1e-9)
    assert not procs_with_tag(tag)


@needs_ros2
def test_ros2_run_recorder_started_late_says_so(tmp_path):
    """Without the handshake a recorder that starts after the flight began exits non-zero."""
    tag = uuid.uuid4().hex
    bag, summ = tmp_path / "bag", tmp_path / "summary.json"
    timers = ros2_sh("ros2 run nrv_timers timers", tag)
    design = ros2_sh("ros2 run nrv_design design", tag)
    sim = ros2_sh(f"ros2 run nrv_sim sim --ros-args -p rate_factor:=10 -p summary_out:={summ} -p linger_s:=3", tag)
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60:
            line = sim.stdout.readline()
            assert line, "the simulator ended before the start"
            if "start: timer settings" in line:
                break
        time.sleep(2.0)          # t ~ 20 s sim: the recorder misses the start
        code, out = ros2_run(f"ros2 run nrv_sim recorder --bag {bag} --exit-when-complete", tag, timeout=FLY_TIMEOUT)
    finally:
        for p in (sim, timers, design):
            _stop(p)
    assert code == 1 and "INCOMPLETE" in out, out[-3000:]


@needs_ros2
def test_ros2_launch_to_touchdown_complete_bag(tmp_path):
    tag = uuid.uuid4().hex
    bag, summ = tmp_path / "bag", tmp_path / "summary.json"
    code, out = ros2_run(f"ros2 launch nrv_sim nrv_flight.launch.py rate_factor:=0 bag:={bag} summary_out:={summ} "
                         "ca_before:=min ca_after:=max", tag, timeout=FLY_TIMEOUT)
    assert code == 0, out[-4000:]
    s = json.loads(summ.read_text())
    counts = bag_counts(bag)
    assert counts["/nrv/vehicle_state"] == counts["/clock"] == s["ros"]["states_published"]
    assert s["touchdown"] is not None and s["fault"] is False
    ref = offline("min", "max")
    assert s["deployment"]["q_pa"] == pytest.approx(ref["deployment"]["q_pa"], rel=1e-9)
    assert not procs_with_tag(tag)


@needs_ros2
def test_ros2_launch_live_is_fed_by_the_recorder(tmp_path):
    """live:=true with the recorder: the live node serves what the recorder writes (its tee;
    no DDS reader of its own); the flight and the bag are as without it, and the live node
    handed over the recorded messages."""
    tag = uuid.uuid4().hex
    bag, summ = tmp_path / "bag", tmp_path / "summary.json"
    port = socket_free_port()
    code, out = ros2_run(f"ros2 launch nrv_sim nrv_flight.launch.py rate_factor:=0 bag:={bag} summary_out:={summ} "
                         f"stop:=chute live:=true live_port:={port}", tag, timeout=FLY_TIMEOUT)
    assert code == 0, out[-4000:]
    s = json.loads(summ.read_text())
    counts = bag_counts(bag)
    assert counts["/nrv/vehicle_state"] == s["ros"]["states_published"]
    assert "from the recorder" in out, out[-4000:]
    served = {ln.split("live: ", 1)[1].rsplit(": ", 1)[0]: int(ln.rsplit(": ", 1)[1])
              for ln in out.splitlines() if "live: /" in ln and ln.rsplit(": ", 1)[1].strip().isdigit()}
    tee = [ln for ln in out.splitlines() if "recorder: live tee:" in ln]
    assert tee and "(complete)" in tee[0], out[-4000:]
    # the events are latched (re-sent on the tee's connection); the stream from the tee's
    # connection on: the recorder and the live node start together, so at most the first
    # samples before the connection are not on the view
    assert served["/nrv/flight_event"] == counts["/nrv/flight_event"]
    assert 0.9 * counts["/nrv/vehicle_state"] <= served["/nrv/vehicle_state"] <= counts["/nrv/vehicle_state"]
    ref = offline("nominal", "nominal", stop="chute")
    assert s["deployment"]["q_pa"] == pytest.approx(ref["deployment"]["q_pa"], rel=1e-9)
    assert not procs_with_tag(tag)


def socket_free_port() -> int:
    import socket as _s
    with _s.socket() as k:
        k.bind(("127.0.0.1", 0))
        return k.getsockname()[1]


@needs_ros2
def test_ros2_launch_flies_the_hardware_model(tmp_path):
    """The launch file's hardware arguments reach the timer node (its clock, as parameters) and the
    simulator (the g-switch and its accelerometer, which it flies, and the summary): a drifting
    clock with a sampled, noisy accelerometer flies as offline. Its heartbeat timeout reaches the
    simulator too (recorded in the summary)."""
    from nrv_sim.config import load_mission
    from nrv_sim.flight import fly
    from nrv_sim.hardware import HardwareModel
    tag = uuid.uuid4().hex
    summ = tmp_path / "summary.json"
    code, out = ros2_run(f"ros2 launch nrv_sim nrv_flight.launch.py record:=false stop:=chute summary_out:={summ} "
                         "sample_rate_hz:=200 noise_sigma_g:=0.6 seed:=7 dwell_s:=0.01 clock_drift_ppm:=-150 "
                         "heartbeat_timeout_s:=3.5", tag, timeout=FLY_TIMEOUT)
    assert code == 0, out[-4000:]
    s = json.loads(summ.read_text())
    assert s["ros"]["heartbeat_timeout_s"] == 3.5
    hw = HardwareModel(clock_tick_s=TICK, sample_rate_hz=200.0, noise_sigma_g=0.6, seed=7, dwell_s=0.01,
                       clock_drift_ppm=-150.0)
    ref = fly(load_mission(), record=False, stop="chute", hardware=hw).summary
    assert s["settings"]["timer_hardware"] == ref["settings"]["timer_hardware"]
    assert s["ros"]["exchanges"] <= 6
    for name in ("armed", "separation", "chute_deploy"):
        assert ev(s, name)["t_s"] == pytest.approx(ev(ref, name)["t_s"], abs=1e-9), name
    assert not procs_with_tag(tag)


@needs_ros2
def test_ros2_launch_fails_when_a_node_fails(tmp_path):
    """docs/ros.md's `rate_factor:=1 record:=false` form, with a design the design node refuses
    (other data): the launch shuts down and exits non-zero."""
    d = tmp_path / "design.json"
    d.write_text(json.dumps(design_doc(data_hash="0" * 64)))
    tag = uuid.uuid4().hex
    code, out = ros2_run(f"ros2 launch nrv_sim nrv_flight.launch.py rate_factor:=1 record:=false design:={d}", tag, timeout=120)
    assert code != 0 and "design node failed (exit 3)" in out, out[-3000:]
    assert not procs_with_tag(tag)


@needs_ros2
def test_ros2_param_and_service_calls_on_the_timer():
    """`ros2 param set` with an integer for a float; `ros2 service call` of the settings
    service: accepted, refused (invalid; settings tagged with another run's id), and refused once
    armed (locked)."""
    tag = uuid.uuid4().hex
    timers = ros2_sh("ros2 run nrv_timers timers --ros-args -p clock_tick_s:=0 -p run_id:=run_A-1", tag)
    try:
        t0 = time.monotonic()
        while True:
            code, out = ros2_run("ros2 param get /timers clock_tick_s", tag, timeout=60)
            if code == 0:
                break
            assert time.monotonic() - t0 < 60, out
        assert "0" in out, out
        code, out = ros2_run("ros2 param set /timers clock_tick_s 1", tag)
        assert code == 0 and "successful" in out, out
        code, out = ros2_run("ros2 param set /timers clock_tick_s not_a_number", tag)
        assert "must be a float" in out, out
        srv = "ros2 service call /nrv/load_timer_settings nrv_msgs/srv/LoadTimerSettings"
        code, out = ros2_run(srv + " \"{settings: {threshold_g: 30.0, t_sep_s: 2.0, t_cd_s: 8.0, design_id: ok}}\"", tag)
        assert code == 0 and "accepted=True" in out, out
        code, out = ros2_run(srv + " \"{settings: {threshold_g: 30.0, t_sep_s: 2.0, t_cd_s: 0.0, design_id: bad}}\"", tag)
        assert code == 0 and "accepted=False" in out and "t_cd_s" in out, out
        code, out = ros2_run(srv + " \"{settings: {threshold_g: 30.0, t_sep_s: 2.0, t_cd_s: 8.0, design_id: B, "
                                   "run_id: run_B-2}}\"", tag)     # another run's settings (run isolation)
        assert code == 0 and "accepted=False" in out and "run_B-2" in out and "run_A-1" in out, out
        code, out = ros2_run("ros2 topic pub --once -w 1 /nrv/vehicle_state nrv_msgs/msg/VehicleState "
                             "\"{t_s: 1.0, seq: 1, exchange: true, gswitch_closed: true, ax_g: 31.0}\"", tag)
        assert code == 0, out
        code, out = ros2_run("ros2 topic echo --once --qos-durability transient_local --qos-reliability reliable /nrv/timer_status", tag)
        assert code == 0 and "locked: true" in out, out
        code, out = ros2_run(srv + " \"{settings: {threshold_g: 40.0, t_sep_s: 2.0, t_cd_s: 8.0, design_id: late}}\"", tag)
        assert code == 0 and "accepted=False" in out and "locked" in out, out
    finally:
        out = _stop(timers)
        ros2_run("ros2 daemon stop", tag, timeout=60)     # the ros2 CLI's daemon, started by param/service/topic
    assert timers.returncode == 0, out
    t0 = time.monotonic()
    while procs_with_tag(tag) and time.monotonic() - t0 < 10:
        time.sleep(0.2)
    assert not procs_with_tag(tag), "processes left behind"


# ----------------------------------------------------------------------------- node logic without a process
def test_nodes_build_and_work_in_process(ros_domain_id):
    """The node classes are importable and testable without a process: built in this test's own
    rclpy context, integer parameter values accepted for floats, the timer's state handling and
    settings service called directly."""
    import rclpy
    from rclpy.parameter import Parameter
    from nrv_msgs.msg import TimerSettings, VehicleState
    from nrv_msgs.srv import LoadTimerSettings
    from nrv_sim.ros.sim_node import SimNode
    from nrv_timers.ros.timer_node import TimerNode
    from nrv_ros import common as rc
    ctx = rclpy.Context()
    rc.rclpy_init(context=ctx)       # DDS on loopback, as the nodes
    try:
        sim = SimNode(context=ctx, parameter_overrides=[Parameter("rate_factor", value=1),
                                                        Parameter("state_rate_hz", value=50)])
        assert sim.opts.rate_factor == 1.0 and isinstance(sim.opts.rate_factor, float)
        assert sim.opts.state_rate_hz == 50.0 and sim.opts.wait_for_recorder is False
        res = sim.set_parameters([Parameter("rate_factor", value="fast")])
        assert not res[0].successful and "must be a float" in res[0].reason
        sim.destroy_node()
        tm = TimerNode(context=ctx, parameter_overrides=[Parameter("clock_tick_s", value=0)])
        assert tm.hw.clock_tick_s == 0.0
        r = tm.on_load(LoadTimerSettings.Request(settings=TimerSettings(threshold_g=30.0, t_sep_s=2.0, t_cd_s=8.0,
                                                                        design_id="t")), LoadTimerSettings.Response())
        assert r.accepted, r.reason
        tm.on_state(VehicleState(t_s=1.5, seq=1, exchange=True, gswitch_closed=True, ax_g=31.0))
        assert int(tm.bank.state[0]) == 1 and tm.last_seq == 1 and float(tm.bank.t_arm_s[0]) == 1.5
        r = tm.on_load(LoadTimerSettings.Request(settings=TimerSettings(threshold_g=40.0, t_sep_s=2.0, t_cd_s=8.0,
                                                                        design_id="late")), LoadTimerSettings.Response())
        assert not r.accepted and "locked" in r.reason
        tm.destroy_node()
        # the timer's hardware is its clock (an integer for a float); the g-switch's fields are the
        # simulator's and are refused here with that reason
        tm = TimerNode(context=ctx, parameter_overrides=[Parameter("clock_drift_ppm", value=-40)])
        assert (tm.hw.clock_drift_ppm, tm.hw.clock_tick_s) == (-40.0, 0.001)
        assert math.isinf(float(tm.bank.next_time_s()[0]))      # SAFE: nothing until the switch closes
        tm.on_state(VehicleState(t_s=2.0, seq=1, exchange=True, gswitch_closed=False, ax_g=80.0))
        assert int(tm.bank.state[0]) == 0                        # the acceleration itself is not its input
        tm.on_state(VehicleState(t_s=2.5, seq=2, exchange=True, gswitch_closed=True, ax_g=0.0))
        assert int(tm.bank.state[0]) == 1 and float(tm.bank.t_arm_s[0]) == 2.5
        tm.destroy_node()
        for name, value in (("sample_rate_hz", 500), ("dwell_s", 0.002), ("bias_g", -0.5)):
            with pytest.raises(rc.ParameterError, match=f"{name}=.*the g-switch's hardware, flown by the simulator node"):
                TimerNode(context=ctx, parameter_overrides=[Parameter(name, value=value)])
    finally:
        rclpy.shutdown(context=ctx)


@needs_ros2
def test_launch_testing_of_the_launch_file(tmp_path):
    """tests/launch/launch_nrv_flight.py run by the real `launch_test` (launch_testing): the
    flight ends while it watches, and every node exits 0 after the shutdown."""
    tag = uuid.uuid4().hex
    bag, summ = tmp_path / "bag", tmp_path / "summary.json"
    p = subprocess.Popen(["bash", "-c", f". {ROOT}/scripts/env.sh && exec launch_test {ROOT}/tests/launch/launch_nrv_flight.py"],
                         cwd=tmp_path, env={**tagged_env(tag), "NRV_LT_BAG": str(bag), "NRV_LT_SUMMARY": str(summ)},
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = p.communicate(timeout=FLY_TIMEOUT)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.communicate()
    assert p.returncode == 0, out[-4000:]
    assert json.loads(summ.read_text())["deployment"] is not None
    assert not procs_with_tag(tag)
