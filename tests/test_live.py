"""Live view (issue 15): `nrv fly --live` / `nrv replay --live` checked with a real client of the
Foxglove WebSocket protocol (Foxglove's own @foxglove/ws-protocol client under Node.js, decoding
every message with @foxglove/rosmsg2-serialization against the advertised schema), a client
that never reads, the live server's death during a flight, and bad ports.

Skipped with the reason when Node.js / the pinned npm packages are absent (CI installs them:
scripts/install_test_tools.sh from .ci/run).
"""
from __future__ import annotations

import json
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from live_tools import finish_js_client, free_port, never_reading_client, node_missing, start_js_client
from nrv_sim.tools.recorded import RecordedFlight
from nrv_bag.bagio import BagReader

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "default_flight"
CONTRACT = ("/clock", "/nrv/vehicle_state", "/nrv/flight_event", "/nrv/flight_summary", "/nrv/timer_status",
            "/nrv/timer_command", "/nrv/timer_settings")
needs_node = pytest.mark.skipif(node_missing() is not None, reason=node_missing() or "")


def _fly(tmp: Path, port: int, *extra: str, env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "nrv.cli", "fly", "--json", "--live", "--live-port",
                             str(port), "--bag", str(tmp / "bag"), "--log-dir", str(tmp / "logs"), *extra],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _why(p: subprocess.Popen) -> str:
    """A failed flight's faults (its summary) and the end of its simulator's log (its --log-dir)."""
    args = list(p.args)
    if "--log-dir" not in args:
        return ""
    logs = Path(args[args.index("--log-dir") + 1])
    parts = []
    try:
        parts.append(f"faults: {json.loads((logs / 'summary.json').read_text()).get('faults')}")
    except (OSError, ValueError):
        pass
    for name in ("sim.log", "timers.log"):
        try:
            parts.append(f"--- {name} (end)\n" + (logs / name).read_text(errors="replace")[-2500:])
        except OSError:
            pass
    return "\n".join(parts)


def _done(p: subprocess.Popen, timeout: float = 240) -> dict:
    out, err = p.communicate(timeout=timeout)
    assert p.returncode == 0, err[-3000:] + "\n" + _why(p)
    return json.loads(out)


def _events(summary: dict) -> list[tuple[str, float]]:
    return [(e["name"], round(e["t_s"], 9)) for e in summary["events"]]


def _other_domain_env() -> tuple[dict, object]:
    import conftest
    dom, lock = conftest._claim_domain_id()
    return {**os.environ, "ROS_DOMAIN_ID": str(dom)}, lock


LATCHED = ("/nrv/flight_event", "/nrv/flight_summary", "/nrv/timer_status", "/nrv/timer_command",
           "/nrv/timer_settings")


def _live_counts(log: Path) -> dict:
    out = {}
    for ln in log.read_text().splitlines():
        if ln.startswith("live: /"):
            t, n = ln[len("live: "):].rsplit(": ", 1)
            out[t] = int(n)
    return out


def _live_counts_subscribed(log: Path) -> dict:
    """Per topic, what the live node handed over while a client was subscribed to it."""
    key = "live: handed over while a client was subscribed: "
    for ln in log.read_text().splitlines():
        if ln.startswith(key):
            return {t: int(n) for t, n in (x.rsplit(" ", 1) for x in ln[len(key):].split(", ") if x)}
    raise AssertionError(f"no '{key}' line in {log}")


def _last_decoded(r: BagReader, topic: str, js: dict) -> dict:
    """The bag's last message on a topic, decoded by rosbags from the bag's schema text, as the
    JS client's plain JSON would show it (field names as in the .msg)."""
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(r.topic_info[topic].definition, r.types[topic]))
    data = list(r.messages(topic))[-1][2]
    m = store.deserialize_cdr(data, r.types[topic])
    return {k: getattr(m, k) for k in js["last"][topic]}


def _check_client_against_bag(js: dict, bag: Path) -> BagReader:
    r = BagReader(bag)
    assert js["subprotocol"] == "foxglove.sdk.v1", js["subprotocol"]
    assert not js["errors"], js["errors"]
    assert not js["decodeErrors"], (js["decodeErrors"], js["firstError"])
    for t in CONTRACT:
        ch = js["channels"][t]
        assert ch["encoding"] == "cdr" and ch["schemaEncoding"] == "ros2msg", ch
        assert ch["schemaName"] == r.types[t]
        assert ch["schema"] == r.topic_info[t].definition, f"{t}: advertised schema text differs from the bag's"
    return r


@needs_node
def test_fly_live_real_foxglove_client(tmp_path):
    """Subscribed to every channel before the flight (--live-wait-client): every message arrives
    and decodes; counts equal the bag's and the summary's; the last state equals the bag's."""
    port = free_port()
    out = tmp_path / "client.json"
    client = start_js_client(f"ws://127.0.0.1:{port}", out)
    summary = _done(_fly(tmp_path, port, "--live-wait-client", "90"))
    js = finish_js_client(client, out)
    assert summary["ros"]["live"]["served"] and not summary["ros"]["live"]["died_during_flight"]
    assert summary["ros"]["live"]["clients_seen"] >= 1
    # recording: the live node serves what the recorder writes (its tee), and joins no ROS graph
    assert summary["ros"]["live"]["feed"] == "recorder"
    rec_log = (tmp_path / "logs" / "recorder.log").read_text()
    tee_line = [ln for ln in rec_log.splitlines() if ln.startswith("recorder: live tee: ")]
    assert len(tee_line) == 1 and tee_line[0].endswith("(complete)"), rec_log[-2000:]
    r = _check_client_against_bag(js, tmp_path / "bag")
    n_states = summary["ros"]["states_published"]
    assert r.counts["/nrv/vehicle_state"] == n_states
    # the WebSocket path loses nothing: the client got every message the live node received
    live_counts = _live_counts(tmp_path / "logs" / "live.log")
    while_sub = _live_counts_subscribed(tmp_path / "logs" / "live.log")
    for t in CONTRACT:
        # streams: subscribed before the flight, every message; latched topics: every message
        # handed over while the client was subscribed, plus the re-sent last `depth` of those
        # before (a latched status published twice before the client subscribed arrives once)
        if t in LATCHED:
            assert js["counts"][t] >= while_sub[t], (t, js["counts"][t], while_sub[t], live_counts[t])
        else:
            assert js["counts"][t] == live_counts[t], (t, js["counts"][t], live_counts[t])
    # the events (published during the flight) all arrive; latched topics: the last message is the bag's
    # (latched: a message already published when the client subscribed is sent again to it, so the
    # client may count one more than the bag; every recorded event must arrive)
    assert r.counts["/nrv/flight_event"] <= js["counts"]["/nrv/flight_event"] <= r.counts["/nrv/flight_event"] + 2
    assert js["counts"]["/nrv/flight_summary"] == 1
    # the tee drops stream messages only when the live node falls 16 MiB behind (never holds the
    # flight back): lossless unless the machine is overloaded (then counted, bounded, reported)
    lost = n_states - js["counts"]["/nrv/vehicle_state"]
    print(f"live view: {js['counts']['/nrv/vehicle_state']}/{n_states} states ({lost} lost in DDS, "
          f"{js['stateGaps']} gaps), load average {os.getloadavg()[0]:.1f}, {js['messagesPerS'] or 0:.0f} msgs/s")
    if os.getloadavg()[0] <= (os.cpu_count() or 2):
        assert lost == 0, f"{lost} states lost on a machine that is not overloaded: gaps {js['firstGaps']}"
    else:
        assert lost <= 0.25 * n_states, f"{lost} of {n_states} states lost: gaps {js['firstGaps']}"
    last = js["last"]["/nrv/vehicle_state"]
    fl = RecordedFlight(str(tmp_path / "bag"))
    i = int(np.nonzero(fl.s["t_s"] == last["t_s"])[0][0])   # the last state the client got, in the bag
    assert last["altitude_m"] == fl.s["altitude_m"][i] and last["velocity_mps"] == fl.s["velocity_mps"][i]
    if lost == 0:
        assert last["seq"] == n_states and last["phase"] == 4
        assert last["t_s"] == pytest.approx(summary["touchdown"]["t_s"], abs=1e-9) and i == len(fl.s["t_s"]) - 1
    # the summary message the client decoded is the flight summary nrv fly printed
    sj = json.loads(js["last"]["/nrv/flight_summary"]["json"])
    assert _events(sj) == _events(summary) and sj["touchdown"] == summary["touchdown"]
    assert js["last"]["/nrv/timer_status"]["t_cd_fire_s"] == pytest.approx(
        [e["t_s"] for e in summary["events"] if e["name"] == "chute_deploy"][0], abs=1e-3)
    assert js["last"]["/nrv/timer_settings"] == _last_decoded(r, "/nrv/timer_settings", js)
    # message time = sim time (the bag's log_time), and /clock drives the server time
    assert int(js["lastTimeNs"]["/nrv/vehicle_state"]) == int(round(last["t_s"] * 1e9))
    assert 1 <= js["serverTimes"] <= js["counts"]["/clock"]
    if lost == 0:
        assert int(js["lastServerTimeNs"]) == r.end_ns


@needs_node
def test_fly_live_without_recorder_serves_over_dds(tmp_path):
    """--no-record: the live node subscribes over DDS itself (best effort streams). The client
    gets every channel decoded, the flight's states (lossless unless the machine is overloaded)
    and the summary nrv fly printed."""
    port = free_port()
    out = tmp_path / "client.json"
    client = start_js_client(f"ws://127.0.0.1:{port}", out)
    p = subprocess.Popen([sys.executable, "-m", "nrv.cli", "fly", "--json", "--live", "--live-port", str(port),
                          "--no-record", "--stop", "chute", "--live-wait-client", "90", "--log-dir",
                          str(tmp_path / "logs")], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    summary = _done(p)
    js = finish_js_client(client, out)
    live = summary["ros"]["live"]
    assert live["feed"] == "dds" and live["served"] and not live["died_during_flight"]
    assert "--from-recorder" not in (tmp_path / "logs" / "live.log").read_text()
    assert not js["errors"] and not js["decodeErrors"], (js["errors"], js["firstError"])
    assert js["subprotocol"] == "foxglove.sdk.v1"
    for t in CONTRACT:
        assert js["channels"][t]["encoding"] == "cdr" and js["channels"][t]["schemaEncoding"] == "ros2msg"
    n_states = summary["ros"]["states_published"]
    lost = n_states - js["counts"]["/nrv/vehicle_state"]
    # best effort over DDS (never back-pressures the simulator): a loaded machine loses some on the
    # way to the view (seen: 102 of 1,749 at load 2 on 2 cores); the bag is not involved here
    print(f"DDS feed: {lost} of {n_states} states lost, load {os.getloadavg()[0]:.1f}")
    assert 0 <= lost <= 0.25 * n_states, f"{lost} of {n_states} states lost"
    sj = json.loads(js["last"]["/nrv/flight_summary"]["json"])
    assert _events(sj) == _events(summary)


@needs_node
def test_replay_live_real_foxglove_client(tmp_path):
    """nrv replay BAG --live: every recorded message, in order, with its recorded time."""
    port = free_port()
    out = tmp_path / "client.json"
    client = start_js_client(f"ws://127.0.0.1:{port}", out)
    p = subprocess.Popen([sys.executable, "-m", "nrv_sim.ros.replay", str(BAG), "--rate", "40", "--start-paused",
                          "--live", "--live-port", str(port)], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    # paused until the client is subscribed to every channel (SIGUSR1 resumes)
    r = BagReader(BAG)
    assert "paused" in p.stdout.readline() + p.stdout.readline()
    while True:
        line = client.stderr.readline()
        assert line, "the Node client ended before subscribing"
        if line.startswith("subscribed") and int(line.split()[1]) >= len(r.topics):
            break
    time.sleep(0.3)   # the subscribe request is on its way to the server
    p.send_signal(signal.SIGUSR1)
    o, e = p.communicate(timeout=120)
    assert p.returncode == 0, e
    js = finish_js_client(client, out)
    _check_client_against_bag(js, BAG)
    for t in r.topics:
        assert js["counts"][t] == r.counts[t], (t, js["counts"][t], r.counts[t])
    fl = RecordedFlight(str(BAG))
    last = js["last"]["/nrv/vehicle_state"]
    assert last["t_s"] == fl.s["t_s"][-1] and last["altitude_m"] == fl.s["altitude_m"][-1]
    assert int(js["firstTimeNs"]["/nrv/vehicle_state"]) >= r.start_ns
    assert int(js["lastTimeNs"]["/nrv/vehicle_state"]) <= r.end_ns
    # recorded timing at rate 40: the bag's sim span / 40 (plus the client's view of it)
    span_s = (r.end_ns - r.start_ns) / 1e9 / 40
    assert js["receiveSpanS"] == pytest.approx(span_s, rel=0.25)


def test_never_reading_client_changes_neither_events_nor_the_flight(tmp_path):
    """Two flights at once (separate ROS domains, same load): one with a WebSocket client that
    subscribes to everything and never reads (and one that vanishes mid-flight). Same events,
    same states, a complete bag, and the flight is not held up (the overhead figure itself:
    bench/bench_live.py).

    Two flights as fast as they go on 2 cores (ten busy processes) can leave a live node
    unscheduled for more than the default 1.25 s: seen here with two CPU hogs besides, and once
    in CI, a "timer node silent" fault under the main canopy (the timer's work long done). The
    subject here is the live view, not the detection of a dead node (tests/test_faults.py), so
    both flights judge silence after 5 s (--heartbeat-timeout-s, recorded in the summary)."""
    env2, lock = _other_domain_env()
    hb = ("--heartbeat-timeout-s", "5")
    try:
        p_base, p_slow = free_port(), free_port()
        (tmp_path / "base").mkdir()
        (tmp_path / "slow").mkdir()
        slow = _fly(tmp_path / "slow", p_slow, "--live-wait-client", "90", *hb, env=env2)
        base = _fly(tmp_path / "base", p_base, *hb)
        # the slow-client flight starts once its clients are subscribed: connect them when the
        # other flight starts, so that both fly at the same time (same machine load)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and base.poll() is None:
            log = tmp_path / "base" / "logs" / "sim.log"
            if log.is_file() and "start: timer settings" in log.read_text(errors="replace"):
                break
            time.sleep(0.02)
        sock = never_reading_client(p_slow, want_topics=len(CONTRACT))
        gone = never_reading_client(p_slow, want_topics=len(CONTRACT))   # vanishes mid-flight
        sim_log = tmp_path / "slow" / "logs" / "sim.log"
        while time.monotonic() < deadline and slow.poll() is None:
            if sim_log.is_file() and "separation" in sim_log.read_text(errors="replace"):
                break
            time.sleep(0.05)
        gone.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        gone.close()   # RST: a client that vanishes without a goodbye
        s_base, s_slow = _done(base), _done(slow)
        sock.close()
    finally:
        if lock is not None:
            lock.close()
    assert s_slow["ros"]["live"]["clients_seen"] == 2 and not s_slow["ros"]["live"]["died_during_flight"]
    assert s_base["ros"]["heartbeat_timeout_s"] == s_slow["ros"]["heartbeat_timeout_s"] == 5.0
    assert _events(s_slow) == _events(s_base)
    assert s_slow["ros"]["states_published"] == s_base["ros"]["states_published"]
    w_b, w_s = s_base["ros"]["flight_wall_s"], s_slow["ros"]["flight_wall_s"]
    load = os.getloadavg()[0]
    print(f"flight wall {w_s:.2f} s with a never-reading client vs {w_b:.2f} s without (load {load:.1f})")
    # Not a speed test (shared machine: two flights side by side differ by 50 % by themselves;
    # bench/bench_live.py measures the overhead): this only catches a flight held up by the
    # client, which would wait for it without end (the flight is paced by nothing but its work).
    # test_never_reading_client_costs_the_server_nothing checks the mechanism itself.
    assert w_s <= 3.0 * w_b + 10.0, f"flight wall {w_s:.2f} s with a never-reading client vs {w_b:.2f} s without"
    # the bag of the slow-client flight is complete (the recorder was not held back either)
    assert BagReader(tmp_path / "slow" / "bag").counts["/nrv/vehicle_state"] == s_slow["ros"]["states_published"]


def test_never_reading_client_costs_the_server_nothing():
    """The server side alone (no ROS): a whole flight's /clock + state stream (the shipped bag,
    twice) handed to a server whose only client subscribed to everything and never reads. No
    call blocks (the per-client queue drops its oldest), the CPU cost stays that of logging,
    nothing runs afterwards, and stopping does not hang the caller."""
    import resource
    from nrv_sim.ros.live_server import LiveServer
    r = BagReader(BAG)
    msgs = list(r.messages(topics=["/clock", "/nrv/vehicle_state"])) * 2
    s = LiveServer(port=0, start=False, backlog=1000)
    for t in r.topics:
        s.add_topic(t, r.types[t], r.topic_info[t].definition)
    s.start()
    sock = never_reading_client(s.port, want_topics=len(r.topics))
    time.sleep(0.3)

    def cpu():
        u = resource.getrusage(resource.RUSAGE_SELF)
        return u.ru_utime + u.ru_stime
    c0, worst = cpu(), 0.0
    for topic, t, data in msgs:
        w = time.perf_counter()
        s.publish(topic, data, t)
        worst = max(worst, time.perf_counter() - w)
    c1 = cpu()
    time.sleep(1.0)
    c2 = cpu()
    t0 = time.monotonic()
    s.stop(timeout_s=2.0)
    sock.close()
    assert s.sent["/nrv/vehicle_state"] == 2 * r.counts["/nrv/vehicle_state"]
    assert worst < 0.2, f"a publish call took {worst:.3f} s"
    assert c1 - c0 < 5e-5 * len(msgs) + 0.5, f"{c1 - c0:.2f} s CPU for {len(msgs)} messages"
    assert c2 - c1 < 0.2, f"{c2 - c1:.2f} s CPU while idle after the stream"
    assert time.monotonic() - t0 < 3.0


@pytest.mark.parametrize("feed", ["recorder", "dds"])
def test_live_server_death_is_survived(tmp_path, feed):
    """SIGKILL of the live node at arming: the flight goes on (separation, chute: the exchanges
    with the timer) to its end, no fault, exit 0, the death reported. Fed by the recorder's tee:
    the recording goes on without it and the bag is complete; over DDS (--no-record) likewise
    the flight."""
    port = free_port()
    p = _fly(tmp_path, port, "--stop", "chute", *(["--no-record"] if feed == "dds" else []))
    sim_log, status = tmp_path / "logs" / "sim.log", tmp_path / "logs" / "live_status.json"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None:
        if sim_log.is_file() and "armed" in sim_log.read_text(errors="replace"):
            break
        time.sleep(0.05)
    pid = json.loads(status.read_text())["pid"]
    os.kill(pid, signal.SIGKILL)
    s = _done(p)
    assert not s["fault"] and [e["name"] for e in s["events"]][-1] == "chute_deploy"
    assert s["ros"]["live"]["died_during_flight"] and s["ros"]["live"]["exit_code"] == -9
    assert s["ros"]["live"]["feed"] == feed
    if feed == "recorder":
        assert BagReader(tmp_path / "bag").counts["/nrv/vehicle_state"] == s["ros"]["states_published"]
        rec_log = (tmp_path / "logs" / "recorder.log").read_text()
        assert "the live view's socket closed" in rec_log and "closed early" in rec_log, rec_log[-2000:]


def _one_line_exit_2(r: subprocess.CompletedProcess, *words: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in lines[0], lines[0]


@pytest.mark.parametrize("port,word", [("70000", "0..65535"), ("abc", "not a port"), ("-1", "not a port")])
def test_bad_live_port_one_line(port, word):
    for argv in (["-m", "nrv.cli", "fly", "--live", "--live-port", port],
                 ["-m", "nrv.cli", "replay", str(BAG), "--live", "--live-port", port]):
        r = subprocess.run([sys.executable, *argv], cwd=ROOT, capture_output=True, text=True, timeout=60)
        _one_line_exit_2(r, "--live-port", word)
    r = subprocess.run([sys.executable, "-m", "nrv_sim.ros.live_node", "--port", port], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    _one_line_exit_2(r, "--port", word)


def test_port_in_use_one_line():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = str(s.getsockname()[1])
        for argv in (["-m", "nrv.cli", "fly", "--live", "--live-port", port],
                     ["-m", "nrv.cli", "replay", str(BAG), "--live", "--live-port", port],
                     ["-m", "nrv_sim.ros.live_node", "--port", port]):
            r = subprocess.run([sys.executable, *argv], cwd=ROOT, capture_output=True, text=True, timeout=60)
            _one_line_exit_2(r, "port in use", port)
    r = subprocess.run([sys.executable, "-m", "nrv.cli", "fly", "--live", "--live-host", "no.such.host.invalid"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    _one_line_exit_2(r, "--live-host")


def test_foxglove_layout_refers_to_real_topics_and_fields():
    """docs/foxglove/nrv_layout.json: every plotted path is a contract topic's field (from the
    installed .msg definitions, as the live server advertises them) or an output of its script."""
    import re
    from nrv_ros.topics import TOPICS
    from nrv_bag.bagio import msg_definition_text
    lay = json.loads((ROOT / "docs" / "foxglove" / "nrv_layout.json").read_text())
    script = lay["userNodes"]["nrv_units"]["sourceCode"]
    out_topic = re.search(r'output = "([^"]+)"', script).group(1)
    out_fields = set(re.findall(r"(\w+): number", script))
    panels = set(re.findall(r'"(\w+![\w]+)"', json.dumps(lay["layout"])))
    assert panels == set(lay["configById"]), "layout tree and panel configs differ"
    paths = [p["value"] for c in lay["configById"].values() for p in c.get("paths", [])]
    paths += [c["topicPath"] for c in lay["configById"].values() if "topicPath" in c]
    assert len(paths) >= 15
    for path in paths:
        topic, _, field = path.partition(".")
        if topic == out_topic:
            assert field in out_fields, path
            continue
        assert topic in TOPICS, path
        if field:
            root = msg_definition_text(TOPICS[topic][0]).split("=" * 80)[0]
            assert re.search(rf"^\s*\S+\s+{re.escape(field)}\b", root, re.M), path
