"""Helpers of the live-view tests (tests/test_live.py, bench/bench_live.py): the Node.js test
client (tests/js, Foxglove's own @foxglove/ws-protocol + @foxglove/rosmsg2-serialization), a
raw WebSocket client that subscribes and then never reads, free ports, Chromium."""
from __future__ import annotations

import base64
import json
import os
import shutil
import socket
import struct
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
JS_DIR = ROOT / "tests" / "js"
JS_CLIENT = JS_DIR / "live_client.js"
INSTALL = "bash scripts/install_test_tools.sh"


def node_missing() -> str | None:
    """Why the Node.js client cannot run here (None when it can)."""
    if shutil.which("node") is None:
        return f"Node.js is not installed (CI installs it: {INSTALL})"
    for pkg in ("@foxglove/ws-protocol", "@foxglove/rosmsg2-serialization", "@foxglove/rosmsg", "ws"):
        if not (JS_DIR / "node_modules" / pkg / "package.json").is_file():
            return f"npm package {pkg} not installed in tests/js (run {INSTALL})"
    return None


def chromium_path() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        p = shutil.which(name)
        if p:
            return p
    return None


CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_js_client(url: str, out: Path, timeout_s: float = 240.0) -> subprocess.Popen:
    return subprocess.Popen(["node", str(JS_CLIENT), url, "--connect-timeout-s", "90", "--timeout-s", str(timeout_s),
                             "--out", str(out)], cwd=JS_DIR, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def finish_js_client(p: subprocess.Popen, out: Path, timeout: float = 60.0) -> dict:
    try:
        _o, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        _o, err = p.communicate()
    assert out.is_file(), f"the Node client wrote no result (exit {p.returncode}): {err}"
    return json.loads(out.read_text())


# ----------------------------------------------------------------------------- raw WebSocket
def _recv_exact(s: socket.socket, n: int) -> bytes:
    buf = b""
    while len(buf) < n:
        chunk = s.recv(n - len(buf))
        if not chunk:
            raise ConnectionError("closed")
        buf += chunk
    return buf


def _recv_frame(s: socket.socket) -> tuple[int, bytes]:
    b0, b1 = _recv_exact(s, 2)
    n = b1 & 0x7F
    if n == 126:
        n = struct.unpack(">H", _recv_exact(s, 2))[0]
    elif n == 127:
        n = struct.unpack(">Q", _recv_exact(s, 8))[0]
    return b0 & 0x0F, _recv_exact(s, n)


def _send_text(s: socket.socket, text: str) -> None:
    data = text.encode()
    mask = os.urandom(4)
    n = len(data)
    head = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n))
    s.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))


def never_reading_client(port: int, want_topics: int, connect_timeout_s: float = 90.0) -> socket.socket:
    """Connect (retrying), read the channel advertisements, subscribe to every channel, and from
    then on never read again (tiny receive buffer). Returns the open socket (close it later)."""
    t0 = time.monotonic()
    while True:
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        try:
            s.settimeout(10)
            s.connect(("127.0.0.1", port))
            break
        except OSError:
            s.close()
            if time.monotonic() - t0 > connect_timeout_s:
                raise
            time.sleep(0.1)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
               f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
               "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:
        head += _recv_exact(s, 1)
    assert b" 101 " in head.split(b"\r\n")[0], head
    channels = {}
    while len(channels) < want_topics:
        op, payload = _recv_frame(s)
        if op == 1:
            msg = json.loads(payload)
            if msg.get("op") == "advertise":
                channels.update({c["topic"]: c["id"] for c in msg["channels"]})
    subs = [{"id": i, "channelId": cid} for i, cid in enumerate(channels.values())]
    _send_text(s, json.dumps({"op": "subscribe", "subscriptions": subs}))
    return s
