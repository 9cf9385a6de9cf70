"""The recorder's tee to the live process (nrv_sim.ros.live_tee; issue 15): framing, never
blocking the recorder, what is dropped when the live process falls behind (stream messages only),
a live process that dies, and a late connection (the latched topics' last messages)."""
from __future__ import annotations

import os
import random
import socket
import threading
import time

import pytest

from nrv_sim.ros.live_tee import HEADER, TeeReceiver, TeeSender, socket_path

STREAM, LATCHED = "/nrv/vehicle_state", "/nrv/flight_event"


class Collect:
    def __init__(self, path):
        self.topics, self.msgs = [], []
        self.rx = TeeReceiver(path, lambda t, typ, d: self.topics.append((t, typ, d)),
                              lambda t, data, ns: self.msgs.append((t, data, ns)))
        self.th = threading.Thread(target=self.rx.serve, daemon=True)
        self.th.start()

    def wait(self, n, timeout=10.0):
        t0 = time.monotonic()
        while len(self.msgs) < n and time.monotonic() - t0 < timeout:
            time.sleep(0.01)
        return len(self.msgs)

    def close(self):
        self.rx.stop()
        self.th.join(timeout=2.0)


def _flush_all(tx, timeout=10.0):
    t0 = time.monotonic()
    while tx._buf and time.monotonic() - t0 < timeout:
        tx.flush()
        time.sleep(0.001)


def test_every_record_arrives_whole_and_in_order(tmp_path):
    path = tmp_path / "tee.sock"
    c = Collect(path)
    tx = TeeSender(path, stream_topics=[STREAM])
    tx.add_topic(STREAM, "nrv_msgs/msg/VehicleState")
    assert tx.connect()
    tx.add_topic(LATCHED, "nrv_msgs/msg/FlightEvent", latched_depth=100)
    rnd = random.Random(3)
    sent = []
    for i in range(3000):
        topic = LATCHED if i % 97 == 0 else STREAM
        data = rnd.randbytes(rnd.choice([0, 1, 17, 300, 5000, 200_000]) if i % 500 == 0 else rnd.randrange(1, 400))
        tx.message(topic, data, 10**9 + i)
        sent.append((topic, data, 10**9 + i))
        if i % 7 == 0:
            tx.flush()
    _flush_all(tx)
    assert c.wait(len(sent)) == len(sent)
    assert c.msgs == sent
    assert c.topics == [(STREAM, "nrv_msgs/msg/VehicleState", 0), (LATCHED, "nrv_msgs/msg/FlightEvent", 100)]
    assert tx.sent == len(sent) and tx.dropped == 0
    tx.close()
    c.th.join(timeout=2.0)
    assert c.rx.ended and c.rx.clean_end      # the recorder's close ends the stream, with its end record
    c.close()


def test_a_stream_that_breaks_off_has_no_clean_end(tmp_path):
    """The recorder dies: its socket closes without the end record (the live node then serves
    over DDS, tests/test_faults.py)."""
    path = tmp_path / "tee.sock"
    c = Collect(path)
    tx = TeeSender(path, stream_topics=[STREAM])
    tx.add_topic(STREAM, "nrv_msgs/msg/VehicleState")
    assert tx.connect()
    tx.message(STREAM, b"x", 1)
    _flush_all(tx)
    assert c.wait(1) == 1
    tx.sock.close()          # as at a SIGKILL: no close(), no end record
    c.th.join(timeout=5.0)
    assert c.rx.ended and not c.rx.clean_end
    c.close()


def test_a_live_process_that_never_reads_neither_blocks_nor_grows_the_recorder(tmp_path):
    """A listener that accepts and never reads: 60 MB of states go through message/flush without
    any call waiting; states beyond the buffer are dropped and counted; every latched message is
    kept; the buffer stays bounded."""
    path = str(tmp_path / "stuck.sock")
    ls = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    ls.bind(path)
    ls.listen(1)
    tx = TeeSender(path, stream_topics=[STREAM], max_buffer_bytes=1 << 20)
    tx.add_topic(STREAM, "nrv_msgs/msg/VehicleState")
    tx.add_topic(LATCHED, "nrv_msgs/msg/FlightEvent", latched_depth=10)
    assert tx.connect()
    conn, _ = ls.accept()       # accepted, never read
    data = bytes(600)
    n_latched = 0
    for i in range(100_000):
        tx.message(STREAM, data, i)
        if i % 1000 == 0:
            tx.message(LATCHED, b"event", i)
            n_latched += 1
        tx.flush()
    # never blocks: the sender's socket is non-blocking, so a reader that never reads costs drops,
    # not waits (how long a call takes is bench/bench_live.py's figure, not a test's)
    assert tx.sock is not None and not tx.sock.getblocking()
    assert tx.dropped > 50_000 and tx.dead is None
    rec = HEADER.size + len(b"event")
    assert len(tx._buf) <= (1 << 20) + HEADER.size + len(data) + n_latched * rec
    # the latched messages are all still queued or sent: count them in the buffer + what the
    # socket took is not observable here, so drain the socket and parse everything
    conn.setblocking(False)
    got = bytearray()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        tx.flush()
        try:
            chunk = conn.recv(1 << 20)
        except BlockingIOError:
            if not tx._buf:
                break
            time.sleep(0.001)
            continue
        got += chunk
    pos, events, states = 0, 0, 0
    while pos + HEADER.size <= len(got):
        kind, _tid, _v, n = HEADER.unpack_from(got, pos)
        body = bytes(got[pos + HEADER.size:pos + HEADER.size + n])
        pos += HEADER.size + n
        if kind == ord("M"):
            events += body == b"event"
            states += body == data
    assert pos == len(got), "the stream is not framed"
    assert events == n_latched
    assert states + tx.dropped == 100_000
    conn.close()
    ls.close()


def test_a_dead_live_process_closes_the_tee_once(tmp_path):
    path = tmp_path / "tee.sock"
    c = Collect(path)
    why = []
    tx = TeeSender(path, stream_topics=[STREAM], on_dead=why.append)
    tx.add_topic(STREAM, "nrv_msgs/msg/VehicleState")
    assert tx.connect()
    tx.message(STREAM, b"x" * 100, 1)
    _flush_all(tx)
    assert c.wait(1) == 1
    c.close()                    # the live process goes away
    time.sleep(0.3)
    for i in range(20_000):      # the recording goes on
        tx.message(STREAM, b"x" * 100, i)
        tx.flush()
        if tx.dead:
            break
    assert tx.dead and len(why) == 1 and not tx.connected
    for i in range(10):
        tx.message(STREAM, b"x", i)   # no error, nothing kept
        tx.flush()
    assert not tx._buf
    tx.close()


def test_late_connection_gets_the_latched_topics_last_messages(tmp_path):
    path = tmp_path / "tee.sock"
    tx = TeeSender(path, stream_topics=[STREAM])
    tx.add_topic(STREAM, "nrv_msgs/msg/VehicleState")
    tx.add_topic(LATCHED, "nrv_msgs/msg/FlightEvent", latched_depth=3)
    assert not tx.connect()       # nobody listens yet
    for i in range(5):
        tx.message(LATCHED, bytes([i]), i)
        tx.message(STREAM, b"s", i)
    c = Collect(path)
    assert tx.connect()
    tx.message(STREAM, b"after", 9)
    _flush_all(tx)
    assert c.wait(4) == 4
    assert c.msgs == [(LATCHED, bytes([2]), 2), (LATCHED, bytes([3]), 3), (LATCHED, bytes([4]), 4), (STREAM, b"after", 9)]
    assert [t for t, _typ, _d in c.topics] == [STREAM, LATCHED]
    tx.close()
    c.close()


def test_socket_path_stays_short(tmp_path):
    assert socket_path(tmp_path) == tmp_path.resolve() / "live_tee.sock"
    deep = tmp_path / ("d" * 120)
    deep.mkdir()
    p = socket_path(deep)
    assert len(str(p)) <= 100 and p.parent.is_dir()
    rx = TeeReceiver(p, lambda *a: None, lambda *a: None)
    rx.stop()
    assert not p.parent.exists()      # the private directory goes with the socket


def test_receiver_socket_is_private(tmp_path):
    path = tmp_path / "tee.sock"
    rx = TeeReceiver(path, lambda *a: None, lambda *a: None)
    try:
        assert (os.stat(path).st_mode & 0o077) == 0
    finally:
        rx.stop()
    assert not path.exists()


@pytest.mark.parametrize("n", [0, 1])
def test_close_without_peer_is_quiet(tmp_path, n):
    tx = TeeSender(tmp_path / "nobody.sock", stream_topics=[STREAM])
    tx.add_topic(STREAM, "t/msg/T")
    for i in range(n):
        tx.message(STREAM, b"x", i)
    tx.close()
    assert tx.sent == 0 and tx.dead is None and not tx.was_connected


def test_maybe_flush_batches_by_size_and_age(tmp_path, monkeypatch):
    import nrv_sim.ros.live_tee as lt
    path = tmp_path / "tee.sock"
    c = Collect(path)
    tx = TeeSender(path, stream_topics=[STREAM])
    tx.add_topic(STREAM, "nrv_msgs/msg/VehicleState")
    assert tx.connect()
    monkeypatch.setattr(lt, "FLUSH_PERIOD_S", 3600.0)
    tx._last_flush = time.monotonic()
    for i in range(10):
        tx.message(STREAM, b"x" * 100, i)
        tx.maybe_flush()
    assert tx.queued == 10 and len(tx._buf) > 0          # small and young: kept
    n = 0
    while tx.queued:                                     # until 64 KiB are queued
        tx.message(STREAM, b"y" * 1000, 100 + n)
        n += 1
        tx.maybe_flush()
    assert HEADER.size * (10 + n) + 1000 + 1000 * n >= lt.FLUSH_BYTES
    assert c.wait(10 + n) == 10 + n
    monkeypatch.setattr(lt, "FLUSH_PERIOD_S", 0.0)       # old enough: sent at once
    tx.message(STREAM, b"z", 999)
    tx.maybe_flush()
    assert c.wait(11 + n) == 11 + n and c.msgs[-1] == (STREAM, b"z", 999)
    tx.close()
    c.close()


def test_receiver_never_removes_a_file_that_is_not_a_socket(tmp_path):
    f = tmp_path / "precious.txt"
    f.write_text("keep me")
    with pytest.raises(FileExistsError, match="not a socket"):
        TeeReceiver(f, lambda *a: None, lambda *a: None)
    assert f.read_text() == "keep me"


@pytest.mark.parametrize("where", ["missing_dir", "regular_file"])
def test_live_node_bad_socket_path_one_line(tmp_path, where):
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    if where == "regular_file":
        path = tmp_path / "file"
        path.write_text("x")
    else:
        path = tmp_path / "no" / "such" / "tee.sock"
    r = subprocess.run([sys.executable, "-m", "nrv_sim.ros.live_node", "--port", "0", "--from-recorder", str(path)],
                       cwd=root, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr and "--from-recorder" in lines[0], r.stderr
    if where == "regular_file":
        assert path.read_text() == "x"
