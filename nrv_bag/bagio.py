"""rosbag2 (Jazzy) compatible MCAP bags: write, read, check and salvage.

Pure library (never imports rclpy): messages go in and come out as the CDR bytes
``rclpy.serialization.serialize_message`` produces.

Layout written (what ``ros2 bag record -s mcap`` produces on Jazzy)::

    <bag_dir>/
        <bag_dir.name>_0.mcap   profile "ros2"; schema per type (encoding ros2msg,
                                name pkg/msg/Type, data = full nested .msg text);
                                channel per topic (encoding cdr, metadata
                                offered_qos_profiles + topic_type_hash); zstd chunks;
                                Metadata "rosbag2" {serialized_metadata}; statistics,
                                summary, chunk/message/attachment/metadata indexes
        metadata.yaml           rosbag2_bagfile_information, version 9 (written on close)

Crash safety: the MCAP file is written unbuffered, so every chunk is handed to the
OS in one ``write()`` the moment it completes (after SIGKILL every completed chunk is
in the file; with ``fsync=True`` also after power loss). ``salvage()`` rewrites every
message of every complete chunk of a truncated file into a new, valid bag.

Errors about files (missing, not MCAP, truncated, not ros2, exists already, unknown
message type) are :class:`BagError`: one line naming the file and what is wrong.
"""
from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import re
import struct
import sys
import threading
import time
import zlib
from functools import lru_cache
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, NamedTuple

import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import breakup_chunk
from mcap.writer import LIBRARY_IDENTIFIER as _MCAP_LIBRARY
from mcap.writer import CompressionType, IndexType, Writer

from nrv_bag.errors import BagError

__all__ = [
    "BagError",
    "BagWriter",
    "BagReader",
    "BagMessage",
    "TopicInfo",
    "CheckReport",
    "SalvageReport",
    "msg_definition_text",
    "type_hash",
    "normalize_type_name",
    "qos_profile",
    "qos_profiles_yaml",
    "playback_qos",
    "damage_is_bag_error",
    "check",
    "salvage",
]

BAGIO_VERSION = "1.0"
LIBRARY = f"nrv_bag.bagio/{BAGIO_VERSION} ({_MCAP_LIBRARY})"
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
MCAP_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_RECORD_SIZE = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc
_SEPARATOR = "=" * 80
_MAX_RECURSION_DEPTH = 50  # ROSBAG2_CPP_LOCAL_MESSAGE_DEFINITION_SOURCE_MAX_RECURSION_DEPTH
_INT64_MAX = 9223372036854775807


@contextlib.contextmanager
def damage_is_bag_error(path):
    """Reading a damaged MCAP (a flipped byte: bad CRC, bad compressed data, a record naming an
    unknown channel) raises many exception types; each is one BagError naming the file."""
    try:
        yield
    except BagError:
        raise
    except Exception as err:  # noqa: BLE001 - any decoder error on damaged data
        msg = " ".join(str(err).split())[:200]
        raise BagError(path, f"damaged MCAP data ({type(err).__name__}: {msg}); "
                             f"`nrv check` shows where the damage is, `nrv salvage` recovers the rest") from None


# ---------------------------------------------------------------------------------------
# Message definitions (ros2msg full text, as rosbag2_cpp's LocalMessageDefinitionSource)
# ---------------------------------------------------------------------------------------

# Exactly rosbag2's MSG_FIELD_TYPE_REGEX: the type at the start of every field line
# ("foo_msgs/Bar" in "foo_msgs/Bar[] bar", "Bar" in "Bar[<=3] bar"); comment lines,
# "string<=N" (no whitespace right after the type word) and constants' values never match.
_MSG_FIELD_TYPE_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
# rosbag2's list, plus wstring (rosbag2 would look for a "pkg/wstring" .msg, fail, and
# fall back to an IDL definition; here wstring is simply primitive).
_PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})
_ROS_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_RE_2 = re.compile(rf"^({_ROS_NAME})/({_ROS_NAME})$")
_TYPE_RE_3 = re.compile(rf"^({_ROS_NAME})/({_ROS_NAME})/({_ROS_NAME})$")


def _split_type(type_name: str) -> tuple[str, str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> (pkg, 'msg', Type)."""
    m = _TYPE_RE_3.match(type_name)
    if m:
        return m.group(1), m.group(2), m.group(3)
    m = _TYPE_RE_2.match(type_name)
    if m:
        return m.group(1), "msg", m.group(2)
    raise BagError(type_name, "not a ROS 2 message type name (expected pkg/msg/Type)")


def normalize_type_name(type_name: str) -> str:
    """'std_msgs/String' or 'std_msgs/msg/String' -> 'std_msgs/msg/String'."""
    pkg, ns, name = _split_type(type_name)
    return f"{pkg}/{ns}/{name}"


def _prefixes() -> list[str]:
    """Install prefixes searched for share/<pkg>/: AMENT_PREFIX_PATH, then the venv."""
    out = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for extra in (os.environ.get("VIRTUAL_ENV"), sys.prefix):
        if extra and extra not in out:
            out.append(extra)
    return out


def _package_share_dir(pkg: str, prefixes: tuple[str, ...]) -> Path:
    # Same rule as ament_index_python.get_package_share_directory (first prefix in
    # AMENT_PREFIX_PATH with the ament index marker wins), extended with the venv prefix
    # because the pip wheels' venv is not always on AMENT_PREFIX_PATH.
    for p in prefixes:
        if Path(p, "share", "ament_index", "resource_index", "packages", pkg).is_file():
            return Path(p, "share", pkg)
    for p in prefixes:
        if Path(p, "share", pkg).is_dir():
            return Path(p, "share", pkg)
    raise BagError(pkg, "message package not found in AMENT_PREFIX_PATH or the venv "
                        "(build it with colcon and source install/setup.bash)")


@lru_cache(maxsize=512)
def _load_spec(ident: str, prefixes: tuple[str, ...]) -> tuple[str, tuple[str, ...]]:
    """(file text, sorted dependency names) of one .msg; ident is pkg/Type or pkg/ns/Type."""
    pkg, ns, name = _split_type(ident)
    path = _package_share_dir(pkg, prefixes) / ns / f"{name}.msg"
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise BagError(path, f"no .msg definition for message type {ident}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise BagError(path, f"cannot read message definition: {err}") from None
    deps = set()
    for m in _MSG_FIELD_TYPE_RE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVE_TYPES:
            continue
        deps.add(t if "/" in t else f"{pkg}/{t}")
    # rosbag2 keeps dependencies in a std::set<std::string>: byte-wise sorted order.
    return text, tuple(sorted(deps, key=lambda s: s.encode()))


@lru_cache(maxsize=256)
def _full_text(root: str, prefixes: tuple[str, ...]) -> str:
    seen: set[str] = set()

    def rec(ident: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(root, "message definition nests too deeply (recursive type?)")
        text, deps = _load_spec(ident, prefixes)
        parts = [text]
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                parts.append(f"\n{_SEPARATOR}\nMSG: {dep}\n")
                parts.append(rec(dep, depth - 1))
        return "".join(parts)

    return rec(root, _MAX_RECURSION_DEPTH)


def msg_definition_text(type_name: str) -> str:
    """Full ros2msg schema text of a message type, byte for byte as rosbag2 (Jazzy) embeds it.

    The root .msg file text, then for each nested type (depth first, each dependency list
    in sorted order, every type once) ``"\\n" + "=" * 80 + "\\nMSG: pkg/Type\\n"`` + its
    .msg text. Files are found under share/<pkg>/msg/ of AMENT_PREFIX_PATH (then the venv).
    """
    return _full_text(normalize_type_name(type_name), tuple(_prefixes()))


@lru_cache(maxsize=256)
def _type_hash(full: str, prefixes: tuple[str, ...]) -> str:
    pkg, ns, name = _split_type(full)
    try:
        jpath = _package_share_dir(pkg, prefixes) / ns / f"{name}.json"
    except BagError:
        jpath = None
    if jpath is not None and jpath.is_file():
        try:
            doc = json.loads(jpath.read_text(encoding="utf-8"))
            for entry in doc.get("type_hashes", []):
                if entry.get("type_name") == full and entry.get("hash_string"):
                    return str(entry["hash_string"])
        except (OSError, ValueError, AttributeError):
            pass
    # Fallback: compute RIHS01 from the .msg text with rosbags' implementation of REP 2011
    # (the same code rosbags uses to verify hashes when it reads a bag).
    try:
        from rosbags.typesys import Stores, get_typestore, get_types_from_msg  # lazy: keeps rosbags off start-up

        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(_full_text(full, prefixes), full))
        return str(store.hash_rihs01(full))
    except Exception:  # noqa: BLE001 - no hash is a legal rosbag2 value ("")
        return ""


def type_hash(type_name: str) -> str:
    """REP 2011 type hash ('RIHS01_<64 hex>') of a message type.

    Looked up in share/<pkg>/msg/<Type>.json (the rosidl type description the build
    generates, key "type_hashes"). Fallback when that file is missing or has no entry:
    computed from the .msg text with rosbags (if installed); else "" (what rosbag2
    stores when it does not know the hash).
    """
    return _type_hash(normalize_type_name(type_name), tuple(_prefixes()))


# ---------------------------------------------------------------------------------------
# QoS (rosbag2 metadata version 9 serialisation)
# ---------------------------------------------------------------------------------------

#: How DDS reports an infinite duration (RMW_DURATION_INFINITE) in recorded offers.
DURATION_INFINITE = {"sec": 9223372036, "nsec": 854775807}
_QOS_CHOICES = {
    "history": ("keep_last", "keep_all", "system_default", "unknown"),
    "reliability": ("reliable", "best_effort", "system_default", "unknown", "best_available"),
    "durability": ("volatile", "transient_local", "system_default", "unknown", "best_available"),
    "liveliness": ("automatic", "manual_by_topic", "system_default", "unknown", "best_available"),
}
_QOS_KEYS = ("history", "depth", "reliability", "durability", "deadline", "lifespan",
             "liveliness", "liveliness_lease_duration", "avoid_ros_namespace_conventions")
_QOS_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")


def qos_profile(qos: Mapping[str, Any] | None = None) -> dict:
    """Complete a QoS dict into the full profile rosbag2 v9 stores (all keys, in order).

    ``qos`` keys: reliability (reliable / best_effort), durability (volatile /
    transient_local), depth (int), optionally history, liveliness, deadline / lifespan /
    liveliness_lease_duration ({sec, nsec}), avoid_ros_namespace_conventions. Defaults:
    keep_last, depth 10, reliable, volatile, infinite durations, automatic liveliness.
    """
    q = dict(qos or {})
    unknown = set(q) - set(_QOS_KEYS)
    if unknown:
        raise ValueError(f"unknown QoS keys {sorted(unknown)}; expected some of {_QOS_KEYS}")
    out: dict[str, Any] = {}
    for key in _QOS_KEYS:
        if key in _QOS_CHOICES:
            default = {"history": "keep_last", "reliability": "reliable",
                       "durability": "volatile", "liveliness": "automatic"}[key]
            val = str(q.get(key, default)).lower()
            if val not in _QOS_CHOICES[key]:
                raise ValueError(f"QoS {key} = {q.get(key)!r}: expected one of {_QOS_CHOICES[key]}")
            out[key] = val
        elif key == "depth":
            depth = q.get("depth", 10)
            if isinstance(depth, bool) or not isinstance(depth, int) or depth < 0:
                raise ValueError(f"QoS depth = {depth!r}: expected an integer >= 0")
            out[key] = depth
        elif key in _QOS_DURATIONS:
            d = q.get(key, DURATION_INFINITE)
            try:
                out[key] = {"sec": int(d["sec"]), "nsec": int(d["nsec"])}
            except (TypeError, KeyError, ValueError):
                raise ValueError(f"QoS {key} = {d!r}: expected {{sec: int, nsec: int}}") from None
        else:
            out[key] = bool(q.get(key, False))
    return out


def playback_qos(offers: list[dict]) -> dict:
    """The one QoS a player publishes a topic with to reproduce its recorded offers
    (``offered_qos_profiles``), as ``ros2 bag play`` adapts them: reliable if every offer was,
    transient_local ("latched") if every offer was, keep_all if any offer was, else keep_last
    with the largest recorded depth."""
    if not offers:
        return {"history": "keep_last", "depth": 10, "reliability": "reliable",
                "durability": "volatile"}
    keep_all = any(o.get("history") == "keep_all" for o in offers)
    return {
        "history": "keep_all" if keep_all else "keep_last",
        "depth": max(int(o.get("depth") or 0) for o in offers) or 10,
        "reliability": ("reliable" if all(o.get("reliability") == "reliable" for o in offers)
                        else "best_effort"),
        "durability": ("transient_local" if all(o.get("durability") == "transient_local"
                                                for o in offers) else "volatile"),
    }


def _qos_list(qos: Any) -> list[dict]:
    if qos is None or isinstance(qos, Mapping):
        return [qos_profile(qos)]
    return [qos_profile(x) for x in qos]


def qos_profiles_yaml(profiles: list[dict]) -> str:
    """The string rosbag2 puts in channel metadata 'offered_qos_profiles' (YAML::Dump)."""
    return "\n".join(_yseq(profiles, 0)) if profiles else "[]"


# ---------------------------------------------------------------------------------------
# A tiny YAML emitter in yaml-cpp's block style (what rosbag2 writes)
# ---------------------------------------------------------------------------------------

_PLAIN_RE = re.compile(r"[A-Za-z_/][A-Za-z0-9_./\-]*")
_YAML_WORDS = {"true", "false", "yes", "no", "on", "off", "null", "y", "n", "~"}


def _yscalar(v: Any) -> str:
    if v is None:
        return "~"
    if v is True:
        return "true"
    if v is False:
        return "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, dict):
        return "{}"
    if isinstance(v, (list, tuple)):
        return "[]"
    s = str(v)
    if _PLAIN_RE.fullmatch(s) and s.lower() not in _YAML_WORDS:
        return s
    return json.dumps(s, ensure_ascii=False)  # a JSON string is a YAML double-quoted scalar


def _ymap(d: Mapping, ind: int) -> list[str]:
    sp = " " * ind
    lines = []
    for k, v in d.items():
        key = _yscalar(k)
        if isinstance(v, Mapping) and v:
            lines.append(f"{sp}{key}:")
            lines += _ymap(v, ind + 2)
        elif isinstance(v, (list, tuple)) and v:
            lines.append(f"{sp}{key}:")
            lines += _yseq(v, ind + 2)
        else:
            lines.append(f"{sp}{key}: {_yscalar(v)}")
    return lines


def _yseq(items: Iterable, ind: int) -> list[str]:
    sp = " " * ind
    lines = []
    for item in items:
        if isinstance(item, Mapping) and item:
            sub = _ymap(item, ind + 2)
        elif isinstance(item, (list, tuple)) and item:
            sub = _yseq(item, ind + 2)
        else:
            lines.append(f"{sp}- {_yscalar(item)}")
            continue
        sub[0] = f"{sp}- {sub[0][ind + 2:]}"
        lines += sub
    return lines


def _bag_metadata(
    *, files: list[dict], topics: list[dict], custom_data: Mapping[str, str] | None
) -> dict:
    """The BagMetadata mapping (keys in rosbag2's order).

    files: [{path, start, end, count}], topics: [{name, type, qos (list), hash, count}].
    Times are ns; start/end None when the file holds no message.
    """
    starts = [f["start"] for f in files if f["count"]]
    ends = [f["end"] for f in files if f["count"]]
    start = min(starts) if starts else _INT64_MAX
    duration = (max(ends) - start) if starts else 0
    count = sum(f["count"] for f in files)
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t["name"],
                    "type": t["type"],
                    "serialization_format": "cdr",
                    "offered_qos_profiles": t["qos"],
                    "type_description_hash": t["hash"],
                },
                "message_count": t["count"],
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f["path"] for f in files],
        "files": [
            {
                "path": f["path"],
                "starting_time": {
                    "nanoseconds_since_epoch": f["start"] if f["count"] else _INT64_MAX},
                "duration": {"nanoseconds": (f["end"] - f["start"]) if f["count"] else 0},
                "message_count": f["count"],
            }
            for f in files
        ],
        "custom_data": dict(custom_data) if custom_data else None,
        "ros_distro": ROS_DISTRO,
    }


def metadata_yaml_text(bag_metadata: dict) -> str:
    """metadata.yaml content for a BagMetadata mapping."""
    return "\n".join(["rosbag2_bagfile_information:"] + _ymap(bag_metadata, 2)) + "\n"


# ---------------------------------------------------------------------------------------
# Writer
# ---------------------------------------------------------------------------------------


class _RawOut:
    """Unbuffered output for mcap.writer.Writer: every write() goes straight to the OS."""

    def __init__(self, fd: int):
        self.fd = fd
        self.pos = 0

    def write(self, data) -> int:
        view = memoryview(data)
        n = len(view)
        while view:
            k = os.write(self.fd, view)
            view = view[k:]
        self.pos += n
        return n

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        pass

    def fsync(self) -> None:
        os.fsync(self.fd)

    def close(self) -> None:
        os.close(self.fd)


_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE, "": CompressionType.NONE}


@dataclasses.dataclass
class _Topic:
    name: str
    type: str
    channel_id: int
    qos: list
    hash: str
    count: int = 0


class BagWriter:
    """Write a rosbag2 (Jazzy) bag: ``bag_dir/<name>_0.mcap`` + ``metadata.yaml``.

    ``BagWriter(bag_dir, *, compression="zstd", chunk_size=1 << 20, attachments={},
    metadata={}, custom_data=None, fsync=False)``

    - refuses (BagError, nothing written) if ``bag_dir`` exists and is not empty;
    - ``attachments``: {name: (media_type, bytes)} embedded as MCAP attachments at once;
    - ``metadata``: {name: {key: value}} extra MCAP Metadata records (not "rosbag2");
    - ``custom_data``: {key: value} for metadata.yaml's custom_data;
    - ``fsync``: also fsync after every completed chunk (survives power loss, slower).

    Thread-safe. ``close()`` is idempotent; use as a context manager (the bag is
    finalised even when the block raises, e.g. KeyboardInterrupt on SIGINT).
    """

    def __init__(
        self,
        bag_dir: str | os.PathLike,
        *,
        compression: str | None = "zstd",
        chunk_size: int = 1 << 20,
        attachments: Mapping[str, tuple[str, bytes]] | None = None,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        custom_data: Mapping[str, str] | None = None,
        fsync: bool = False,
    ):
        bag_dir = Path(bag_dir)
        comp = _COMPRESSION.get(str(compression or "").lower())
        if comp is None:
            raise ValueError(f"compression = {compression!r}: expected zstd, lz4 or none")
        if not isinstance(chunk_size, int) or chunk_size <= 0:
            raise ValueError(f"chunk_size = {chunk_size!r}: expected a positive integer")
        attachments = dict(attachments or {})
        metadata = dict(metadata or {})
        for name, value in attachments.items():
            if (not isinstance(name, str) or not isinstance(value, tuple) or len(value) != 2
                    or not isinstance(value[0], str)
                    or not isinstance(value[1], (bytes, bytearray, memoryview))):
                raise ValueError(f"attachment {name!r}: expected name -> (media_type, bytes)")
        for name, kv in metadata.items():
            self._check_metadata(name, kv)
        if custom_data is not None:
            self._check_metadata("custom_data", custom_data)
        if bag_dir.exists() or bag_dir.is_symlink():
            if not bag_dir.is_dir():
                raise BagError(bag_dir, "exists and is not a directory; a bag is never overwritten")
            if any(bag_dir.iterdir()):
                raise BagError(bag_dir, "exists and is not empty; a bag is never overwritten "
                                        "(choose another run name)")

        self.bag_dir = bag_dir
        self.name = bag_dir.resolve().name
        self.mcap_path = bag_dir / f"{self.name}_0.mcap"
        self.metadata_path = bag_dir / "metadata.yaml"
        self._fsync = bool(fsync)
        self._custom_data = dict(custom_data) if custom_data else None
        self._lock = threading.Lock()
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._count = 0
        self._start: int | None = None
        self._end: int | None = None
        self._on_disk = 0
        self._closed = False

        try:
            bag_dir.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.mcap_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            raise BagError(self.mcap_path, "exists; a bag is never overwritten") from None
        except OSError as err:
            raise BagError(bag_dir, f"cannot create the bag: {err.strerror or err}") from None
        self._out = _RawOut(fd)
        self._w = Writer(self._out, chunk_size=chunk_size, compression=comp,
                         index_types=IndexType.ALL, repeat_channels=True, repeat_schemas=True,
                         use_chunking=True, use_statistics=True, use_summary_offsets=True,
                         enable_crcs=True)
        self._w.start(profile="ros2", library=LIBRARY)
        for name, (media_type, data) in attachments.items():
            self._w.add_attachment(create_time=time.time_ns(), log_time=0, name=name,
                                   media_type=media_type, data=bytes(data))
        for name, kv in metadata.items():
            self._w.add_metadata(name, {str(k): str(v) for k, v in kv.items()})
        if self._fsync:
            self._out.fsync()

    @staticmethod
    def _check_metadata(name: Any, kv: Any) -> None:
        if not isinstance(name, str) or not isinstance(kv, Mapping):
            raise ValueError(f"metadata {name!r}: expected name -> {{key: value}} of strings")
        if name == "rosbag2":
            raise ValueError("metadata name 'rosbag2' is reserved for the bag metadata")
        for k, v in kv.items():
            if not isinstance(k, str) or not isinstance(v, str):
                raise ValueError(f"metadata {name!r}: keys and values must be strings")

    # -- topics and messages ---------------------------------------------------------

    def add_topic(
        self,
        name: str,
        type_name: str,
        qos: Mapping[str, Any] | list[Mapping[str, Any]] | None = None,
        *,
        definition: str | None = None,
        type_hash_: str | None = None,
    ) -> int:
        """Register a topic; returns its MCAP channel id.

        ``qos``: {reliability: reliable|best_effort, durability: volatile|transient_local,
        depth: int, ...} (see :func:`qos_profile`) or a list of such offers. Store
        transient_local for latched topics so replay latches them too.
        ``definition`` / ``type_hash_`` override the schema text / hash looked up locally
        (salvage uses them to keep the original file's definitions).
        """
        if not isinstance(name, str) or not name.startswith("/"):
            raise ValueError(f"topic name {name!r}: expected an absolute name like /nrv/state")
        full = normalize_type_name(type_name)
        profiles = _qos_list(qos)
        with self._lock:
            self._check_open()
            if name in self._topics:
                t = self._topics[name]
                if t.type == full and t.qos == profiles:
                    return t.channel_id
                raise ValueError(f"topic {name} already added with type {t.type} / other QoS")
            schema_id = self._schemas.get(full)
            if schema_id is None:
                text = msg_definition_text(full) if definition is None else definition
                schema_id = self._w.register_schema(name=full, encoding="ros2msg",
                                                    data=text.encode("utf-8"))
                self._schemas[full] = schema_id
            th = type_hash(full) if type_hash_ is None else type_hash_
            cid = self._w.register_channel(
                topic=name, message_encoding="cdr", schema_id=schema_id,
                metadata={"offered_qos_profiles": qos_profiles_yaml(profiles),
                          "topic_type_hash": th})
            self._topics[name] = _Topic(name, full, cid, profiles, th)
            return cid

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None, sequence: int | None = None) -> None:
        """Append one message (CDR bytes). log_time = receive time (replay's time base)."""
        with self._lock:
            self._check_open()
            t = self._topics.get(topic)
            if t is None:
                raise ValueError(f"topic {topic!r} was not added (call add_topic first)")
            if not 0 <= log_time_ns < 1 << 64:
                raise ValueError(f"log_time_ns = {log_time_ns!r}: expected 0 <= t < 2**64")
            before = self._out.pos
            t.count += 1
            self._w.add_message(
                channel_id=t.channel_id, log_time=log_time_ns, data=data,
                publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
                sequence=t.count if sequence is None else sequence)
            self._count += 1
            if self._start is None or log_time_ns < self._start:
                self._start = log_time_ns
            if self._end is None or log_time_ns > self._end:
                self._end = log_time_ns
            if self._out.pos != before:  # a chunk completed and is now in the OS
                self._on_disk = self._count
                if self._fsync:
                    self._out.fsync()

    def add_attachment(self, name: str, media_type: str, data: bytes) -> None:
        """Embed a file (e.g. the run's design or configuration) as an MCAP attachment."""
        with self._lock:
            self._check_open()
            self._w.add_attachment(create_time=time.time_ns(), log_time=0, name=name,
                                   media_type=media_type, data=bytes(data))

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add an MCAP Metadata record (string keys and values)."""
        self._check_metadata(name, data)
        with self._lock:
            self._check_open()
            self._w.add_metadata(name, dict(data))

    def flush(self) -> None:
        """Close the chunk in progress now (bounds what a kill can lose) and push it to the OS."""
        with self._lock:
            self._check_open()
            self._w.flush()
            self._on_disk = self._count
            if self._fsync:
                self._out.fsync()

    # -- state -------------------------------------------------------------------------

    @property
    def counts(self) -> dict[str, int]:
        return {t.name: t.count for t in self._topics.values()}

    @property
    def message_count(self) -> int:
        return self._count

    @property
    def messages_on_disk(self) -> int:
        """Messages already in completed chunks (what survives a SIGKILL now)."""
        return self._on_disk

    @property
    def closed(self) -> bool:
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"{self.mcap_path}: bag writer is closed")

    def bag_metadata(self) -> dict:
        """The BagMetadata mapping as it is (or will be) written on close."""
        files = [{"path": self.mcap_path.name, "start": self._start, "end": self._end,
                  "count": self._count}]
        topics = [{"name": t.name, "type": t.type, "qos": t.qos, "hash": t.hash,
                   "count": t.count} for t in self._topics.values()]
        return _bag_metadata(files=files, topics=topics, custom_data=self._custom_data)

    def close(self) -> None:
        """Finalise: rosbag2 Metadata record, summary, indexes, footer; then metadata.yaml."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._w.flush()
                meta = self.bag_metadata()
                self._w.add_metadata("rosbag2",
                                     {"serialized_metadata": "\n".join(_ymap(meta, 0))})
                self._w.finish()
                self._out.fsync()
            finally:
                self._out.close()
            self._on_disk = self._count
            tmp = self.metadata_path.with_name("metadata.yaml.tmp")
            with open(tmp, "w", encoding="utf-8") as f:
                f.write(metadata_yaml_text(meta))
                f.flush()
                os.fsync(f.fileno())
            if self.metadata_path.exists() and not self.metadata_path.is_file():   # only over a regular file
                tmp.unlink(missing_ok=True)
                raise BagError(self.metadata_path, "is not a regular file (never replaced)")
            os.replace(tmp, self.metadata_path)

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------------------------
# Locating and checking files
# ---------------------------------------------------------------------------------------


def _load_metadata_yaml(path: Path) -> dict:
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
        info = doc["rosbag2_bagfile_information"]
        if not isinstance(info, dict):
            raise TypeError("not a mapping")
        return info
    except (OSError, UnicodeDecodeError) as err:
        raise BagError(path, f"cannot read: {err}") from None
    except yaml.YAMLError as err:
        raise BagError(path, "not valid YAML: " + " ".join(str(err).split())) from None
    except (KeyError, TypeError):
        raise BagError(path, "no rosbag2_bagfile_information mapping: not a rosbag2 "
                             "metadata.yaml") from None


def _resolve(path: str | os.PathLike) -> tuple[Path, list[Path], dict | None]:
    """bag dir or .mcap -> (bag path, mcap files, metadata.yaml info or None)."""
    p = Path(path)
    if not p.exists():
        raise BagError(p, "no such file or directory")
    if p.is_dir():
        meta_path = p / "metadata.yaml"
        if meta_path.is_file():
            info = _load_metadata_yaml(meta_path)
            if info.get("storage_identifier", "mcap") != "mcap":
                raise BagError(meta_path, f"storage {info.get('storage_identifier')!r} is not "
                                          "mcap (only MCAP bags are supported)")
            rels = info.get("relative_file_paths") or []
            files = [p / Path(r).name for r in rels]
            missing = [f for f in files if not f.is_file()]
            if missing:
                raise BagError(meta_path, f"lists {missing[0].name}, which is missing")
            if files:
                return p, files, info
        files = sorted(p.glob("*.mcap"))
        if not files:
            raise BagError(p, "directory holds no .mcap file (not a bag)")
        return p, files, None
    return p, [p], None


def _read_header(f, path: Path) -> Header:
    magic = f.read(8)
    if magic != MCAP_MAGIC:
        raise BagError(path, "empty file, not an MCAP file" if not magic
                       else "not an MCAP file (bad magic)")
    head = f.read(9)
    if len(head) < 9:
        raise BagError(path, "truncated MCAP (no complete header); nothing to recover")
    op, length = struct.unpack("<BQ", head)
    if op != Opcode.HEADER or length > 1 << 20:
        raise BagError(path, "not a valid MCAP file (no header record)")
    body = f.read(length)
    if len(body) < length:
        raise BagError(path, "truncated MCAP (no complete header); nothing to recover")
    try:
        return Header.read(ReadDataStream(io.BytesIO(body)))
    except Exception:  # noqa: BLE001
        raise BagError(path, "not a valid MCAP file (bad header record)") from None


def _has_footer(f, size: int) -> bool:
    if size < 8 + _FOOTER_RECORD_SIZE + 8:
        return False
    f.seek(size - 8 - _FOOTER_RECORD_SIZE)
    tail = f.read(_FOOTER_RECORD_SIZE + 8)
    return (tail[-8:] == MCAP_MAGIC and tail[0] == Opcode.FOOTER
            and struct.unpack_from("<Q", tail, 1)[0] == 20)


@dataclasses.dataclass
class _Scan:
    """Result of a tolerant record-by-record pass over one MCAP file."""

    path: Path
    size: int
    header: Header | None = None
    schemas: dict = dataclasses.field(default_factory=dict)
    channels: dict = dataclasses.field(default_factory=dict)
    attachments: list = dataclasses.field(default_factory=list)
    metadata: list = dataclasses.field(default_factory=list)
    counts: dict = dataclasses.field(default_factory=dict)  # channel id -> messages
    messages: int = 0
    chunks_ok: int = 0
    chunks_bad: int = 0
    bad_bytes: int = 0  # bytes of complete but corrupt chunks
    good_end: int = 0  # end offset of the last record read intact
    data_end: bool = False  # DataEnd record reached: the data section is complete
    footer: bool = False  # footer + closing magic at the very end
    stop_reason: str = ""
    last_log_time: int | None = None
    problems: list = dataclasses.field(default_factory=list)


_KNOWN_OPS = {int(o) for o in Opcode}


def _scan(path: Path, on_message=None, on_channel=None) -> _Scan:
    """Read every record in file order, tolerating a truncated or corrupt tail.

    Complete chunks are decompressed and CRC-checked; their schemas, channels and
    messages are reported (on_channel(channel, schema), on_message(channel, message)).
    """
    size = path.stat().st_size
    res = _Scan(path=path, size=size)
    with open(path, "rb") as f:
        res.header = _read_header(f, path)
        pos = f.tell()
        res.good_end = pos

        def channel_seen(ch: Channel) -> None:
            if ch.id in res.channels:
                return
            res.channels[ch.id] = ch
            res.counts.setdefault(ch.id, 0)
            if on_channel is not None:
                on_channel(ch, res.schemas.get(ch.schema_id))

        def message_seen(msg: Message) -> None:
            ch = res.channels.get(msg.channel_id)
            if ch is None:
                res.problems.append(f"message on unknown channel {msg.channel_id} skipped")
                return
            res.counts[msg.channel_id] += 1
            res.messages += 1
            if res.last_log_time is None or msg.log_time > res.last_log_time:
                res.last_log_time = msg.log_time
            if on_message is not None:
                on_message(ch, msg)

        while True:
            if pos == size:
                res.stop_reason = "file ends without a footer"
                break
            head = f.read(9)
            if len(head) < 9:
                res.stop_reason = f"partial record header at byte {pos}"
                break
            op, length = struct.unpack("<BQ", head)
            if op not in _KNOWN_OPS and op < 0x80:
                res.stop_reason = f"invalid record (opcode 0x{op:02x}) at byte {pos}"
                break
            if pos + 9 + length > size:
                if op in _KNOWN_OPS:
                    what = Opcode(op).name.lower().replace("_", " ")
                else:
                    what = f"record 0x{op:02x}"
                res.stop_reason = (f"{what} at byte {pos} is truncated "
                                   f"({size - pos - 9} of {length} bytes on disk)")
                break
            body = f.read(length)
            stream = ReadDataStream(io.BytesIO(body))
            try:
                if op == Opcode.CHUNK:
                    try:
                        records = breakup_chunk(Chunk.read(stream), validate_crc=True)
                    except Exception as err:  # noqa: BLE001 - corrupt chunk: skip it
                        res.chunks_bad += 1
                        res.bad_bytes += 9 + length
                        res.problems.append(f"chunk at byte {pos} unreadable ({err}); skipped")
                        records = None
                    if records is not None:
                        res.chunks_ok += 1
                        # The chunk is intact: its records are all valid.
                        for rec in records:
                            if isinstance(rec, Schema):
                                res.schemas.setdefault(rec.id, rec)
                            elif isinstance(rec, Channel):
                                channel_seen(rec)
                        for rec in records:
                            if isinstance(rec, Message):
                                message_seen(rec)
                elif op == Opcode.SCHEMA:
                    s = Schema.read(stream)
                    res.schemas.setdefault(s.id, s)
                elif op == Opcode.CHANNEL:
                    channel_seen(Channel.read(stream))
                elif op == Opcode.MESSAGE:
                    message_seen(Message.read(stream, length))
                elif op == Opcode.ATTACHMENT:
                    a = Attachment.read(stream)
                    crc = struct.unpack_from("<I", body, length - 4)[0]
                    if crc and crc != zlib.crc32(body[:-4]):
                        res.problems.append(f"attachment {a.name!r} CRC mismatch; skipped")
                    else:
                        res.attachments.append(a)
                elif op == Opcode.METADATA:
                    res.metadata.append(Metadata.read(stream))
                elif op == Opcode.DATA_END:
                    res.data_end = True
                elif op == Opcode.FOOTER:
                    Footer.read(stream)
                    pos += 9 + length
                    res.good_end = pos
                    magic = f.read(8)
                    if magic == MCAP_MAGIC and pos + 8 == size:
                        res.footer = True
                        res.good_end = size
                        res.stop_reason = ""
                    else:
                        res.stop_reason = "footer not followed by the closing magic"
                    break
            except Exception as err:  # noqa: BLE001 - unparseable record: stop here
                res.stop_reason = f"unreadable record (opcode 0x{op:02x}) at byte {pos}: {err}"
                break
            pos += 9 + length
            res.good_end = pos
    return res


@dataclasses.dataclass
class CheckReport:
    """Result of :func:`check`. ``status`` is "valid" or "truncated"."""

    path: str
    files: list
    status: str
    messages: dict  # topic -> messages readable
    message_count: int
    problems: list

    @property
    def valid(self) -> bool:
        return self.status == "valid"

    def __str__(self) -> str:
        line = f"{self.path}: {self.status}, {self.message_count} messages readable"
        return line + ("; " + "; ".join(self.problems) if self.problems else "")


def check(bag: str | os.PathLike) -> CheckReport:
    """Check a bag dir or .mcap: every record read and every chunk CRC-checked.

    "valid": complete files (footer, summary) with profile ros2, and metadata.yaml
    present and agreeing on the message count. "truncated": anything else that is still
    MCAP (recording interrupted): ``salvage()`` recovers it. BagError for a missing path,
    a non-MCAP file or a non-ros2 profile.
    """
    root, files, info = _resolve(bag)
    problems: list[str] = []
    messages: dict[str, int] = {}
    status = "valid"
    total = 0
    for path in files:
        res = _scan(path)
        if res.header.profile != "ros2":
            raise BagError(path, f"MCAP profile is {res.header.profile!r}, not 'ros2'")
        for cid, n in res.counts.items():
            topic = res.channels[cid].topic
            messages[topic] = messages.get(topic, 0) + n
        total += res.messages
        if not res.footer or res.chunks_bad:
            status = "truncated"
            problems.append(f"{path.name}: {res.stop_reason or 'corrupt chunks'}; "
                            f"{res.size - res.good_end} bytes unreadable")
        problems += [f"{path.name}: {p}" for p in res.problems]
    if root.is_dir():
        if info is None:
            status = "truncated"
            problems.append("metadata.yaml missing (salvage regenerates it)")
        elif info.get("message_count") != total and status == "valid":
            status = "truncated"
            problems.append(f"metadata.yaml says {info.get('message_count')} messages, "
                            f"files hold {total}")
    return CheckReport(path=str(root), files=[str(f) for f in files], status=status,
                       messages=messages, message_count=total, problems=problems)


# ---------------------------------------------------------------------------------------
# Salvage
# ---------------------------------------------------------------------------------------


@dataclasses.dataclass
class SalvageReport:
    """What :func:`salvage` saved."""

    source: str
    out_dir: str
    source_status: str  # "valid" or "truncated"
    messages: dict  # topic -> messages recovered
    message_count: int
    chunks_recovered: int
    chunks_lost: int  # corrupt complete chunks skipped (a partial last chunk is not counted)
    bytes_total: int
    bytes_lost: int  # bytes after the last intact record (+ corrupt chunks)
    data_complete: bool  # the data section was intact (only summary/footer were lost)
    last_log_time_ns: int | None
    attachments: list
    problems: list

    def __str__(self) -> str:
        per = ", ".join(f"{t} {n}" for t, n in self.messages.items()) or "none"
        if self.data_complete:
            tail = "data section complete"
        elif self.last_log_time_ns is None:
            tail = "no complete chunk was on disk"
        else:
            tail = f"messages after log_time {self.last_log_time_ns} ns were not on disk"
        return (f"{self.source}: {self.source_status}; salvaged {self.message_count} messages "
                f"({per}) from {self.chunks_recovered} chunks into {self.out_dir}; "
                f"{self.bytes_lost} of {self.bytes_total} bytes lost; {tail}")


def _parse_qos_string(text: str) -> list[dict] | None:
    try:
        items = yaml.safe_load(text) if text else []
        return [qos_profile({k: v for k, v in it.items() if k in _QOS_KEYS})
                for it in (items or [])]
    except Exception:  # noqa: BLE001 - unparseable offers: record the rosbag2 default
        return None


def salvage(bag_dir_or_mcap: str | os.PathLike, out_dir: str | os.PathLike | None = None
            ) -> SalvageReport:
    """Rewrite every message of every complete chunk of a (truncated) bag into a new bag.

    The source is only read. ``out_dir`` defaults to ``<bag>_salvaged`` next to the
    source (for a bare .mcap: ``<stem>_salvaged``); it must not exist or be empty.
    Schemas, QoS, type hashes, attachments and extra metadata records are carried over;
    metadata.yaml and the rosbag2 record are regenerated.
    """
    root, files, _info = _resolve(bag_dir_or_mcap)
    for path in files:  # validate before creating anything
        with open(path, "rb") as f:
            header = _read_header(f, path)
        if header.profile != "ros2":
            raise BagError(path, f"MCAP profile is {header.profile!r}, not 'ros2'")
    if out_dir is None:
        base = root if root.is_dir() else root.with_suffix("")
        out_dir = base.parent / f"{base.name}_salvaged"
    out_dir = Path(out_dir)
    if out_dir.resolve() == root.resolve() or (root.is_file()
                                                and out_dir.resolve() == root.parent.resolve()):
        raise BagError(out_dir, "salvage output must be a new directory, not the source")

    writer = BagWriter(out_dir)
    problems: list[str] = []
    status = "valid"
    total_bytes = lost = chunks_ok = chunks_bad = 0
    data_complete = True
    last_log: int | None = None
    attachments: list[str] = []
    try:
        for path in files:
            topic_of: dict[int, str] = {}

            def on_channel(ch: Channel, schema: Schema | None, _t=topic_of) -> None:
                qos = _parse_qos_string(ch.metadata.get("offered_qos_profiles", ""))
                if qos is None:
                    problems.append(f"{ch.topic}: offered_qos_profiles unreadable; "
                                    "default QoS recorded")
                if schema is None or ch.message_encoding != "cdr":
                    problems.append(f"{ch.topic}: no ros2msg schema or not cdr; skipped")
                    return
                try:
                    writer.add_topic(ch.topic, schema.name, qos,
                                     definition=schema.data.decode("utf-8"),
                                     type_hash_=ch.metadata.get("topic_type_hash", ""))
                except (ValueError, BagError) as err:
                    problems.append(f"{ch.topic}: {err}; skipped")
                    return
                _t[ch.id] = ch.topic

            def on_message(ch: Channel, msg: Message, _t=topic_of) -> None:
                topic = _t.get(ch.id)
                if topic is not None:
                    writer.write(topic, msg.data, msg.log_time, msg.publish_time, msg.sequence)

            res = _scan(path, on_message=on_message, on_channel=on_channel)
            total_bytes += res.size
            lost += res.size - res.good_end + res.bad_bytes
            chunks_ok += res.chunks_ok
            chunks_bad += res.chunks_bad
            if not res.footer or res.chunks_bad:
                status = "truncated"
            if not res.data_end or res.chunks_bad:
                data_complete = False
            if res.stop_reason:
                problems.append(f"{path.name}: {res.stop_reason}")
            problems += [f"{path.name}: {p}" for p in res.problems]
            if res.last_log_time is not None:
                last_log = res.last_log_time if last_log is None else max(last_log,
                                                                          res.last_log_time)
            for a in res.attachments:
                writer.add_attachment(a.name, a.media_type, a.data)
                attachments.append(a.name)
            for m in res.metadata:
                if m.name != "rosbag2":
                    writer.add_metadata(m.name, m.metadata)
    finally:
        writer.close()
    return SalvageReport(
        source=str(root), out_dir=str(out_dir), source_status=status,
        messages=writer.counts, message_count=writer.message_count,
        chunks_recovered=chunks_ok, chunks_lost=chunks_bad, bytes_total=total_bytes,
        bytes_lost=lost, data_complete=data_complete, last_log_time_ns=last_log,
        attachments=attachments, problems=problems)


# ---------------------------------------------------------------------------------------
# Reader
# ---------------------------------------------------------------------------------------


class BagMessage(NamedTuple):
    topic: str
    log_time_ns: int
    data: bytes


@dataclasses.dataclass
class TopicInfo:
    name: str
    type: str
    count: int
    qos: list  # offered QoS profiles (dicts)
    type_hash: str
    definition: str  # ros2msg schema text


class BagReader:
    """Read a rosbag2 MCAP bag (dir with metadata.yaml, dir with .mcap, or a .mcap file).

    ``topics`` (names), ``types`` / ``counts`` / ``qos`` / ``type_hashes`` (by topic),
    ``topic_info``, ``message_count``, ``start_ns`` / ``end_ns``, ``attachments``
    ({name: (media_type, bytes)}), ``metadata`` ({name: {key: value}}),
    ``bag_metadata`` (metadata.yaml's mapping or the rosbag2 record), and iteration:
    ``messages(topics=None, start_ns=None, end_ns=None)`` -> (topic, log_time_ns, cdr)
    in log-time order. Raises BagError (one line) for a missing path, a directory
    without an MCAP, a non-MCAP file, a truncated file or a non-ros2 profile.
    """

    def __init__(self, bag: str | os.PathLike):
        self.path, self.files, self.bag_metadata = _resolve(bag)
        self.topic_info: dict[str, TopicInfo] = {}
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.message_count = 0
        for path in self.files:
            self._open_one(path)
        if self.bag_metadata is None:
            record = self.metadata.get("rosbag2", {}).get("serialized_metadata")
            try:
                self.bag_metadata = yaml.safe_load(record) if record else None
            except yaml.YAMLError:
                self.bag_metadata = None
        self.topics = list(self.topic_info)
        self.types = {t: i.type for t, i in self.topic_info.items()}
        self.counts = {t: i.count for t, i in self.topic_info.items()}
        self.qos = {t: i.qos for t, i in self.topic_info.items()}
        self.type_hashes = {t: i.type_hash for t, i in self.topic_info.items()}

    def _open_one(self, path: Path) -> None:
        size = path.stat().st_size
        with open(path, "rb") as f:
            header = _read_header(f, path)
            if header.profile != "ros2":
                raise BagError(path, f"MCAP profile is {header.profile!r}, not 'ros2' "
                                     "(not a ROS 2 bag)")
            if not _has_footer(f, size):
                raise BagError(path, "truncated MCAP (no footer: recording was interrupted); "
                                     "run salvage to recover the complete chunks")
            f.seek(0)
            try:
                summary = make_reader(f).get_summary()
            except Exception as err:  # noqa: BLE001 - any decoder error on a damaged summary
                raise BagError(path, f"corrupt MCAP summary ({type(err).__name__}: {err}); run salvage") from None
            if summary is None or summary.statistics is None:
                raise BagError(path, "MCAP has no summary/statistics; run salvage to rebuild it")
        stats = summary.statistics
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            n = stats.channel_message_counts.get(cid, 0)
            info = self.topic_info.get(ch.topic)
            if info is None:
                self.topic_info[ch.topic] = TopicInfo(
                    name=ch.topic, type=schema.name if schema else "",
                    count=n, qos=_parse_qos_string(ch.metadata.get("offered_qos_profiles", ""))
                    or [], type_hash=ch.metadata.get("topic_type_hash", ""),
                    definition=schema.data.decode("utf-8", "replace") if schema else "")
            else:
                info.count += n
        if stats.message_count:
            self.message_count += stats.message_count
            s, e = stats.message_start_time, stats.message_end_time
            self.start_ns = s if self.start_ns is None else min(self.start_ns, s)
            self.end_ns = e if self.end_ns is None else max(self.end_ns, e)

    @property
    def duration_ns(self) -> int:
        return 0 if self.start_ns is None else self.end_ns - self.start_ns

    def messages(self, topics: Iterable[str] | str | None = None,
                 start_ns: int | None = None, end_ns: int | None = None
                 ) -> Iterator[BagMessage]:
        """(topic, log_time_ns, cdr bytes) in log-time order; end_ns is exclusive."""
        if isinstance(topics, str):
            topics = [topics]
        topics = None if topics is None else list(topics)
        for path in self.files:
            with open(path, "rb") as f, damage_is_bag_error(path):
                reader = make_reader(f, validate_crcs=True)
                for _schema, channel, msg in reader.iter_messages(
                        topics=topics, log_time_order=True,
                        starting_at=start_ns, ending_before=end_ns):
                    yield BagMessage(channel.topic, msg.log_time, msg.data)

    def records(self, topics: Iterable[str] | str | None = None
                ) -> Iterator[tuple[str, int, int, int, bytes]]:
        """(topic, log_time_ns, publish_time_ns, sequence, cdr bytes) in log-time order."""
        if isinstance(topics, str):
            topics = [topics]
        for path in self.files:
            with open(path, "rb") as f, damage_is_bag_error(path):
                for _s, ch, msg in make_reader(f, validate_crcs=True).iter_messages(
                        topics=topics, log_time_order=True):
                    yield ch.topic, msg.log_time, msg.publish_time, msg.sequence, msg.data

    __iter__ = messages

    @property
    def attachments(self) -> dict[str, tuple[str, bytes]]:
        out = {}
        for path in self.files:
            with open(path, "rb") as f, damage_is_bag_error(path):
                for a in make_reader(f, validate_crcs=True).iter_attachments():
                    out[a.name] = (a.media_type, a.data)
        return out

    @property
    def metadata(self) -> dict[str, dict[str, str]]:
        out = {}
        for path in self.files:
            with open(path, "rb") as f, damage_is_bag_error(path):
                for m in make_reader(f, validate_crcs=True).iter_metadata():
                    out[m.name] = dict(m.metadata)
        return out

    def close(self) -> None:  # files are opened per call; kept for symmetry
        pass

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
