"""The live server core: ROS 2 messages (CDR bytes) served over the Foxglove WebSocket protocol.

Pure module (no rclpy): the live node (nrv_sim/live_node.py, ``nrv fly --live``) feeds it the
bytes it receives over DDS, ``nrv replay BAG --live`` the bytes stored in a bag.

- Served with the Foxglove SDK for Python (``foxglove-sdk``, the same protocol foxglove_bridge
  speaks) on 127.0.0.1:8765 by default; a private ``foxglove.Context`` per server.
- One channel per topic: message encoding ``cdr`` (the payload is exactly the bytes the
  recorder writes), schema encoding ``ros2msg`` with the full nested definition text as the
  bags carry it (:func:`nrv_bag.bagio.msg_definition_text`, or a bag's own schema text).
- Message timestamps = the sim time the sample is about (the recorder's log_time rule), and
  /clock samples are also broadcast as the server time (``Time`` capability), so a live view
  and a bag of the same flight share one time axis.
- Never blocks the caller on a client: every client has its own bounded queue
  (``backlog`` messages; the SDK drops the oldest data message when it is full), so a slow or
  vanished client loses data, never the flight its time.

Protocol note (checked with foxglove-sdk 0.30.3): the server accepts only the WebSocket
subprotocol ``foxglove.sdk.v1`` and answers HTTP 400 to a client offering only
``foxglove.websocket.v1``; ``@foxglove/ws-protocol`` 0.8 clients work when they offer both.
"""
from __future__ import annotations

import collections
import ipaddress
import json
import os
import socket
import threading
import time
from pathlib import Path

from nrv_sim.errors import InputError
from nrv_sim.outputs import write_text

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
DEFAULT_BACKLOG = 20000       # messages queued per client (~2 s of a 1 kHz state + clock stream x 10)
SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")


def latched_depth(qos: dict) -> int:
    """What the server keeps of a topic for late clients (``LiveServer.add_topic``'s
    ``latched_depth``): the depth of a transient_local topic, 0 for any other (a QoS dict as in
    the topic table and the bags' metadata)."""
    return int(qos.get("depth") or 1) if qos.get("durability") == "transient_local" else 0


def check_port(port, opt: str = "--live-port") -> int:
    """The port as an int in 0..65535 (0 = any free port), else InputError."""
    if isinstance(port, bool) or not (isinstance(port, int) or str(port).strip().isdigit()):
        raise InputError(None, opt, port, "not a port number")
    p = int(port)
    if not 0 <= p <= 65535:
        raise InputError(None, opt, port, "must be in 0..65535")
    return p


def check_host(host, opt: str = "--live-host") -> str:
    """An IP address or a name that resolves, else InputError."""
    h = str(host).strip()
    if not h:
        raise InputError(None, opt, host, "empty host")
    try:
        ipaddress.ip_address(h)
        return h
    except ValueError:
        pass
    try:
        socket.getaddrinfo(h, None)
    except OSError:
        raise InputError(None, opt, host, "not an IP address or a name that resolves") from None
    return h


def is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def check_endpoint(host, port, host_opt: str = "--live-host", port_opt: str = "--live-port") -> tuple[str, int]:
    """Validate host and port and that the port can be bound (not in use): InputError otherwise."""
    h, p = check_host(host, host_opt), check_port(port, port_opt)
    if p == 0:
        return h, p
    try:
        infos = socket.getaddrinfo(h, p, type=socket.SOCK_STREAM)
    except OSError as err:
        raise InputError(None, host_opt, host, f"cannot resolve: {err}") from None
    fam, _t, _p, _c, addr = infos[0]
    s = socket.socket(fam, socket.SOCK_STREAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(addr)
    except OSError as err:
        why = "port in use" if err.errno in (98, 48) else (err.strerror or str(err))
        raise InputError(None, port_opt, p, f"cannot listen on {h}:{p}: {why}") from None
    finally:
        s.close()
    return h, p


class _Listener:
    """foxglove ServerListener: who is subscribed to what (called from the SDK's threads)."""

    def __init__(self, owner: "LiveServer"):
        self.owner = owner

    def on_subscribe(self, client, channel) -> None:
        self.owner._on_sub(client.id, channel.topic, True)

    def on_unsubscribe(self, client, channel) -> None:
        self.owner._on_sub(client.id, channel.topic, False)


class LiveServer:
    """A Foxglove WebSocket server with one ros2msg/cdr channel per ROS topic.

    ``add_topic(topic, type_name, definition=None)`` (definition: the ros2msg schema text;
    default: the installed .msg files, as the recorder embeds them), ``publish(topic, cdr,
    log_time_ns)``, ``broadcast_time(ns)``, ``status()``, ``stop()``. ``status_file``: a JSON
    file rewritten (atomically) whenever the subscriptions change (what ``nrv fly`` reads).
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, name: str = "nrv live",
                 backlog: int = DEFAULT_BACKLOG, status_file: str | os.PathLike | None = None,
                 start: bool = True):
        import foxglove  # lazy: keeps foxglove off start-up
        self.host = check_host(host)
        self._port, self._name, self._backlog = check_port(port), name, int(backlog)
        self.server = None
        self.port = None
        self._lock = threading.Lock()
        self._file_lock = threading.Lock()
        self._channels: dict[str, object] = {}
        self._types: dict[str, str] = {}
        self.sent: dict[str, int] = {}
        #: per topic, the messages handed over while a client was subscribed to it (a client that
        #: subscribes later gets only the last `depth` of a latched topic, as a DDS late joiner)
        self.sent_subscribed: dict[str, int] = {}
        self._subs: dict[str, set[int]] = {}
        self._latched: dict[str, collections.deque] = {}
        self.clients_seen: set[int] = set()
        self.ready = False
        self.status_file = Path(status_file) if status_file else None
        self.ctx = foxglove.Context()
        if start:
            self.start()

    def start(self) -> None:
        """Start listening. Add the topics known up front first: foxglove-sdk 0.30.3 was seen to
        answer "Unknown channel ID" to a client that connected while channels were being added
        (the advertisement reached the client before the channel did), so the fixed channels
        exist before the first client can connect."""
        from foxglove import start_server  # lazy: keeps foxglove off start-up
        from foxglove.websocket import Capability  # lazy: keeps foxglove off start-up
        port = self._port
        try:
            self.server = start_server(
                name=self._name, host=self.host, port=port, capabilities=[Capability.Time],
                server_listener=_Listener(self), supported_encodings=["cdr"], context=self.ctx,
                message_backlog_size=self._backlog)
        except Exception as err:  # noqa: BLE001 - the SDK raises a RuntimeError-like error
            msg = str(err).splitlines()[0] if str(err) else type(err).__name__
            if "in use" in msg.lower() or "98" in msg:
                msg = "port in use"
            raise InputError(None, "--live-port", port, f"cannot listen on {self.host}:{port}: {msg}") from None
        self.port = int(self.server.port)
        self.started_wall = time.monotonic()
        self._write_status()

    @property
    def url(self) -> str:
        h = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{h}:{self.port}"

    # -- channels / messages -------------------------------------------------------------
    def add_topic(self, topic: str, type_name: str, definition: str | None = None,
                  metadata: dict[str, str] | None = None, latched_depth: int = 0) -> None:
        """Advertise a channel for a ROS topic (idempotent). Raises BagError (an InputError)
        when no definition is given and the type's .msg files are not found.

        ``latched_depth`` > 0 (transient_local topics): the last that many messages are kept
        and logged again when a client subscribes, so a client that connects mid-flight still
        gets the settings, status, events (clients already subscribed see them once more)."""
        import foxglove  # lazy: keeps foxglove off start-up
        from nrv_bag.bagio import msg_definition_text, normalize_type_name  # lazy: keeps mcap off start-up
        if topic in self._channels:
            return
        full = normalize_type_name(type_name)
        text = definition if definition is not None else msg_definition_text(full)
        ch = foxglove.Channel(topic, schema=foxglove.Schema(name=full, encoding="ros2msg",
                                                            data=text.encode("utf-8")),
                              message_encoding="cdr", context=self.ctx,
                              metadata={k: str(v) for k, v in (metadata or {}).items()})
        with self._lock:
            self._channels[topic] = ch
            self._types[topic] = full
            self.sent.setdefault(topic, 0)
            self.sent_subscribed.setdefault(topic, 0)
            if latched_depth > 0:
                self._latched[topic] = collections.deque(maxlen=int(latched_depth))
        self._write_status()

    def has_topic(self, topic: str) -> bool:
        return topic in self._channels

    def publish(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Hand one CDR message to every subscribed client's queue (never blocks on a client)."""
        ch = self._channels[topic]
        data = bytes(data)
        ch.log(data, log_time=int(log_time_ns))
        self.sent[topic] += 1
        keep = self._latched.get(topic)
        with self._lock:
            if self._subs.get(topic):
                self.sent_subscribed[topic] += 1
            if keep is not None:
                keep.append((data, int(log_time_ns)))

    def broadcast_time(self, ns: int) -> None:
        server = self.server
        if server is not None:
            server.broadcast_time(int(ns))

    # -- subscriptions / status ----------------------------------------------------------
    def _on_sub(self, client_id: int, topic: str, on: bool) -> None:
        with self._lock:
            s = self._subs.setdefault(topic, set())
            (s.add if on else s.discard)(client_id)
            if on:
                self.clients_seen.add(client_id)
            again = list(self._latched.get(topic) or ()) if on else []
        if again:   # not from the SDK's callback thread
            ch = self._channels[topic]
            threading.Thread(target=lambda: [ch.log(d, log_time=t) for d, t in again], daemon=True).start()
        self._write_status()

    def mark_ready(self) -> None:
        """Say (in the status file) that the feeding side is set up (e.g. DDS subscriptions made)."""
        self.ready = True
        self._write_status()

    def subscribed_topics(self) -> set[str]:
        with self._lock:
            return {t for t, s in self._subs.items() if s and t in self._channels}

    def status(self) -> dict:
        with self._lock:
            return {"url": self.url, "pid": os.getpid(), "ready": self.ready, "channels": sorted(self._channels),
                    "subscribed": sorted(t for t, s in self._subs.items() if s),
                    "clients_seen": len(self.clients_seen), "sent": dict(self.sent)}

    def _write_status(self) -> None:
        if self.status_file is None or self.server is None:
            return
        with self._file_lock:   # the SDK calls the listener from several threads: newest state last
            try:
                write_text(self.status_file, json.dumps(self.status()))   # nrv_sim.outputs, atomically
            except (OSError, InputError):
                pass   # a status file is a convenience; the server goes on

    def stop(self, timeout_s: float | None = None) -> bool:
        """Stop serving. With ``timeout_s``: give up waiting after that long (the SDK's stop was
        seen to wait on a client that no longer reads) and return False; True when stopped."""
        if self.server is None:
            return True
        server, self.server = self.server, None

        def run():
            try:
                server.stop()
            except Exception:  # noqa: BLE001 - stopping anyway
                pass
        if timeout_s is None:
            run()
            return True
        th = threading.Thread(target=run, name="live-stop", daemon=True)
        th.start()
        th.join(timeout_s)
        return not th.is_alive()


def read_status(path: str | os.PathLike) -> dict | None:
    """The status JSON a LiveServer wrote (None when absent or half written)."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
