"""The recorder's tee to the live server: the bytes the recorder writes, handed to the live
process over a local socket (pure module: no rclpy).

Why: a live node that subscribes over DDS is one more reader of every stream. The simulator then
publishes each state and clock sample to one more reader, and the live node pays rclpy's
per-message cost again for what the recorder already holds. With the tee, ``nrv fly --live``
serves exactly what the recorder writes (same bytes, same log times). The flight's processes do
no more DDS work than without the live view; the live process runs no ROS at all.

The protocol is a Unix stream socket (``AF_UNIX``, a path in the run's log directory). The live
process listens and the recorder connects. The stream is a sequence of records:

- ``T`` (topic): ``<B H q I`` = kind, topic id, latched depth, length; then a JSON body with
  ``{"topic", "type"}``. It is sent once per topic, before the topic's first message.
- ``M`` (message): ``<B H q I`` = kind, topic id, log time [ns], length; then the CDR bytes.
- ``E`` (end): the recording is over (:meth:`TeeSender.close`). A stream that ends without it
  broke off: the recorder died. The live node then goes on serving over DDS.

The sending side never blocks the recorder. Each record is appended to a user-space buffer,
which is flushed with non-blocking sends: after a batch of callbacks once 64 KiB are queued or
20 ms have passed (``maybe_flush``), and from the recorder's main loop every 50 ms. A record is
never split across a drop, so the stream stays framed.

- When the buffer holds more than ``max_buffer_bytes`` (default 16 MiB: several seconds of a
  100 Hz flight), new *stream* messages (``/clock``, ``/nrv/vehicle_state``) are dropped and
  counted. Topic records and the latched topics' messages (events, summary, status, commands,
  settings: a few hundred per flight) are always kept.
- When the live process is gone (EPIPE, ECONNRESET), the tee closes. It says so once (the
  ``on_dead`` callback), and the recording goes on without it.
- Before it connects, the sender keeps the last ``depth`` messages of each latched topic, like a
  transient_local writer. It sends them when it connects, so a late connection still shows the
  settings and the events.
"""
from __future__ import annotations

import collections
import errno
import json
import os
import socket
import stat
import struct
import tempfile
import threading
import time
from pathlib import Path

HEADER = struct.Struct("<BHqI")
K_TOPIC, K_MESSAGE, K_END = ord("T"), ord("M"), ord("E")
MAX_BUFFER_BYTES = 16 << 20
#: maybe_flush sends once this much is queued, or this long after the last flush
FLUSH_BYTES = 64 << 10
FLUSH_PERIOD_S = 0.02
#: the longest AF_UNIX path Linux takes (108 bytes with the terminating NUL)
MAX_SOCKET_PATH = 100
#: the private directory socket_path (and the launch file) make when the log directory's path is long
PRIVATE_DIR_PREFIX = "nrv-live-"
_GONE = (errno.EPIPE, errno.ECONNRESET, errno.ENOTCONN, errno.ECONNREFUSED, errno.ENOENT)


def socket_path(log_dir: str | os.PathLike) -> Path:
    """The tee's socket path in ``log_dir``. A log directory with too long a path gets a fresh
    private directory under the system's temp directory instead (AF_UNIX paths are short)."""
    p = Path(log_dir).resolve() / "live_tee.sock"
    if len(str(p)) <= MAX_SOCKET_PATH:
        return p
    return Path(tempfile.mkdtemp(prefix=PRIVATE_DIR_PREFIX)) / "tee.sock"


class TeeSender:
    """The recorder's side. ``add_topic``, ``message``, ``flush`` and ``connect`` may be called from
    the recorder's spin thread and from its main thread (one lock)."""

    def __init__(self, path: str | os.PathLike, stream_topics=(), max_buffer_bytes: int = MAX_BUFFER_BYTES,
                 on_dead=None):
        self.path = str(path)
        self.stream_topics = set(stream_topics)
        self.max_buffer_bytes = int(max_buffer_bytes)
        self.on_dead = on_dead
        self.sock: socket.socket | None = None
        self.was_connected = False
        self.dead: str | None = None
        self._buf = bytearray()
        self._ids: dict[str, int] = {}
        self._topics: list[tuple[str, str, int]] = []
        self._latched: dict[str, collections.deque] = {}
        self._lock = threading.Lock()
        self._last_flush = 0.0
        self.sent = 0          # message records handed to the socket (whole)
        self.dropped = 0       # stream messages dropped (the live process fell behind)
        self.queued = 0

    # -- set-up ---------------------------------------------------------------------------
    def connect(self) -> bool:
        """Connect to the live process (non-blocking afterwards). True when connected; False
        when it is not listening (yet); the caller may try again."""
        with self._lock:
            if self.sock is not None or self.dead:
                return self.sock is not None
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                s.connect(self.path)
            except OSError:
                s.close()
                return False
            s.setblocking(False)
            self.sock = s
            self.was_connected = True
            # what came before the connection: every topic, then the latched topics' last messages
            for topic, typ, depth in self._topics:
                self._append_topic(topic, typ, depth)
            for topic, keep in self._latched.items():
                for t_ns, data in keep:
                    self._append(K_MESSAGE, self._ids[topic], t_ns, data)
            self._flush_locked()
            return self.sock is not None

    @property
    def connected(self) -> bool:
        return self.sock is not None

    def add_topic(self, topic: str, type_name: str, latched_depth: int = 0) -> None:
        with self._lock:
            if topic in self._ids:
                return
            self._ids[topic] = len(self._ids)
            self._topics.append((topic, type_name, int(latched_depth)))
            if latched_depth > 0:
                self._latched[topic] = collections.deque(maxlen=int(latched_depth))
            if self.sock is not None:
                self._append_topic(topic, type_name, latched_depth)

    # -- per message ----------------------------------------------------------------------
    def message(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """One message (the bytes the recorder writes). Appended to the buffer. Nothing is sent
        until :meth:`flush`."""
        with self._lock:
            keep = self._latched.get(topic)
            if keep is not None:
                keep.append((int(log_time_ns), bytes(data)))
            if self.sock is None:
                return
            if len(self._buf) > self.max_buffer_bytes and topic in self.stream_topics:
                self.dropped += 1
                return
            self._append(K_MESSAGE, self._ids[topic], log_time_ns, data)
            self.queued += 1

    def flush(self) -> None:
        """Send what the socket takes now (never waits)."""
        with self._lock:
            self._flush_locked()

    def maybe_flush(self) -> None:
        """:meth:`flush` once ``FLUSH_BYTES`` are queued or ``FLUSH_PERIOD_S`` has passed since the
        last flush. The recorder calls it after every batch of callbacks. A flight streams
        thousands of messages per second, so one send per batch would be one system call (and one
        wake-up of the live process) per message; this batches them for at most 20 ms."""
        if self.sock is None or not self._buf:
            return
        now = time.monotonic()
        if len(self._buf) >= FLUSH_BYTES or now - self._last_flush >= FLUSH_PERIOD_S:
            with self._lock:
                self._last_flush = now
                self._flush_locked()

    def close(self, linger_s: float = 1.0) -> None:
        """Say the recording is over (an ``E`` record), send what is left (for at most
        ``linger_s``), then close."""
        t0 = time.monotonic()
        with self._lock:
            if self.sock is not None:
                self._append(K_END, 0, 0, b"")
        while True:
            with self._lock:
                self._flush_locked()
                if self.sock is None or not self._buf or time.monotonic() - t0 >= linger_s:
                    break
            time.sleep(0.01)
        with self._lock:
            if self.sock is not None:
                try:
                    self.sock.close()
                finally:
                    self.sock = None

    # -- internals (lock held) ------------------------------------------------------------
    def _append_topic(self, topic: str, type_name: str, depth: int) -> None:
        self._append(K_TOPIC, self._ids[topic], depth, json.dumps({"topic": topic, "type": type_name}).encode())

    def _append(self, kind: int, tid: int, value: int, data) -> None:
        self._buf += HEADER.pack(kind, tid, int(value), len(data))
        self._buf += data

    def _flush_locked(self) -> None:
        s = self.sock
        if s is None or not self._buf:
            return
        try:
            n = s.send(self._buf)
        except BlockingIOError:
            return
        except OSError as err:
            self._die(err)
            return
        if n:
            del self._buf[:n]
        if not self._buf:
            self.sent += self.queued
            self.queued = 0

    def _die(self, err: OSError) -> None:
        why = f"{type(err).__name__}: {err.strerror or err}" if err.errno in _GONE else f"{type(err).__name__}: {err}"
        try:
            self.sock.close()
        finally:
            self.sock = None
        self.dead = why
        self._buf.clear()
        if self.on_dead is not None:
            self.on_dead(why)


class TeeReceiver:
    """The live process's side. It listens on ``path`` and takes one connection (the recorder's).
    It calls ``on_topic(topic, type_name, latched_depth)`` and ``on_message(topic, data,
    log_time_ns)`` in stream order, from :meth:`serve` (run it in a thread)."""

    def __init__(self, path: str | os.PathLike, on_topic, on_message, on_end=None):
        self.path = Path(path)
        self.on_topic, self.on_message, self.on_end = on_topic, on_message, on_end
        self.messages = 0
        self.connected = False
        self.ended = False
        #: the recorder said the recording is over (an ``E`` record) before the stream ended
        self.clean_end = False
        try:
            mode = self.path.lstat().st_mode
        except FileNotFoundError:
            mode = None
        if mode is not None:
            if not stat.S_ISSOCK(mode):      # never remove anything but a stale socket
                raise FileExistsError(errno.EEXIST, "exists and is not a socket", str(self.path))
            self.path.unlink()
        self.listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old = os.umask(0o177)           # the socket is the user's alone
        try:
            self.listener.bind(str(self.path))
        finally:
            os.umask(old)
        self.listener.listen(1)
        self._stop = threading.Event()

    def serve(self) -> None:
        """Accept the recorder and hand on its records until it closes (or :meth:`stop`)."""
        self.listener.settimeout(0.2)
        conn = None
        while not self._stop.is_set():
            try:
                conn, _ = self.listener.accept()
                break
            except socket.timeout:
                continue
            except OSError:
                return
        if conn is None:
            return
        self.connected = True
        conn.settimeout(0.2)
        names: dict[int, str] = {}
        buf = bytearray()
        h = HEADER.size
        try:
            while not self._stop.is_set():
                try:
                    chunk = conn.recv(1 << 20)
                except socket.timeout:
                    continue
                except OSError:
                    break
                if not chunk:
                    break
                buf += chunk
                mv = memoryview(buf)
                pos, end = 0, len(buf)
                while end - pos >= h:
                    kind, tid, value, n = HEADER.unpack_from(mv, pos)
                    if end - pos - h < n:
                        break
                    body = bytes(mv[pos + h:pos + h + n])
                    pos += h + n
                    if kind == K_MESSAGE:
                        topic = names.get(tid)
                        if topic is not None:
                            self.messages += 1
                            self.on_message(topic, body, value)
                    elif kind == K_TOPIC:
                        d = json.loads(body)
                        names[tid] = d["topic"]
                        self.on_topic(d["topic"], d["type"], int(value))
                    elif kind == K_END:
                        self.clean_end = True
                mv.release()
                del buf[:pos]
        finally:
            conn.close()
            self.ended = True
            if self.on_end is not None:
                self.on_end()

    def stop(self) -> None:
        self._stop.set()
        try:
            self.listener.close()
        finally:
            try:
                self.path.unlink()
            except OSError:
                pass
            if self.path.parent.name.startswith(PRIVATE_DIR_PREFIX):
                try:
                    self.path.parent.rmdir()     # the private directory of socket_path (when empty)
                except OSError:
                    pass
