"""nrv_bag.bagio: rosbag2 (Jazzy) MCAP bags, checked against readers nobody here wrote.

Bags written by BagWriter are read back with rosbags (AnyReader: opens the bag dir via
metadata.yaml, parses the embedded .msg text and verifies the RIHS01 hashes against it)
and with mcap + mcap_ros2 (decodes every message from the embedded schema text alone).
Truncation/kill tests compute what must be recoverable from the intact file's own
chunk index (read with mcap), not from bagio.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import signal
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from mcap.reader import make_reader
from mcap.stream_reader import breakup_chunk
from mcap.records import Chunk, Message
from mcap.data_stream import ReadDataStream
from mcap.writer import Writer as McapWriter
from mcap_ros2._dynamic import generate_dynamic
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from nrv_bag import bagio
from nrv_bag.bagio import BagError, BagReader, BagWriter, check, salvage

ROOT = Path(__file__).resolve().parents[1]

LATCHED = {"reliability": "reliable", "durability": "transient_local", "depth": 1}
VOLATILE = {"reliability": "reliable", "durability": "volatile", "depth": 10}
BEST_EFFORT = {"reliability": "best_effort", "durability": "volatile", "depth": 5}

TOPICS = {
    "/nrv/status": ("std_msgs/msg/String", LATCHED),
    "/nrv/array": ("std_msgs/msg/Float64MultiArray", BEST_EFFORT),
    "/nrv/pose": ("geometry_msgs/msg/PoseStamped", VOLATILE),
    "/clock": ("rosgraph_msgs/msg/Clock", VOLATILE),
}
ATTACHMENTS = {
    "design.yaml": ("application/yaml", b"design:\n  t_arm_s: 12.5\n  t_sep_s: 40.0\n"),
    "vehicle.yaml": ("application/yaml", b"vehicle:\n  mass_kg: 150.0\n"),
}
EXTRA_METADATA = {"nrv_run": {"run_name": "unit", "git": "deadbeef"}}


def _stamp(t_ns: int) -> Time:
    return Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


# CDR bytes of each test message, serialised once: rclpy leaves CDR alignment padding
# uninitialised, so serialising the same message twice need not give the same bytes.
_CDR: dict[int, bytes] = {}


def cdr(msg) -> bytes:
    if id(msg) not in _CDR:
        _CDR[id(msg)] = serialize_message(msg)
    return _CDR[id(msg)]


def make_messages(n: int = 120):
    """[(topic, log_time_ns, python message)] in log-time order, all four types."""
    out = []
    for i in range(n):
        t = 1_000_000 * i + 7  # 1 ms steps, sim time from ~0
        out.append(("/clock", t, Clock(clock=_stamp(t))))
        p = PoseStamped()
        p.header.stamp = _stamp(t)
        p.header.frame_id = "earth"
        p.pose.position.x, p.pose.position.y, p.pose.position.z = 1.5 * i, -2.0, 30000.0 - i
        p.pose.orientation.w = 1.0
        p.pose.orientation.z = i / 1000.0
        out.append(("/nrv/pose", t + 1, p))
        a = Float64MultiArray()
        a.layout.dim = [MultiArrayDimension(label="state", size=3, stride=3)]
        a.data = [float(i), i * 0.5, -float(i)]
        out.append(("/nrv/array", t + 2, a))
        if i % 40 == 0:
            out.append(("/nrv/status", t + 3, String(data=f"phase {i // 40}")))
    return out


def write_bag(bag_dir: Path, msgs, *, chunk_size=1 << 20, attachments=ATTACHMENTS,
              metadata=EXTRA_METADATA) -> Path:
    with BagWriter(bag_dir, chunk_size=chunk_size, attachments=attachments,
                   metadata=metadata) as w:
        for name, (typ, qos) in TOPICS.items():
            w.add_topic(name, typ, qos)
        for topic, t, msg in msgs:
            w.write(topic, cdr(msg), t, publish_time_ns=t - 5)
    return bag_dir


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    msgs = make_messages()
    bag = write_bag(tmp_path_factory.mktemp("bags") / "flight1", msgs, chunk_size=4096)
    return bag, msgs


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def chunk_table(mcap_path: Path):
    """[(start, end, [(topic, log_time, data), ...])] of every chunk, read with mcap alone."""
    with open(mcap_path, "rb") as f:
        summary = make_reader(f).get_summary()
        table = []
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            f.seek(ci.chunk_start_offset + 9)
            chunk = Chunk.read(ReadDataStream(f))
            msgs = [(summary.channels[r.channel_id].topic, r.log_time, r.data)
                    for r in breakup_chunk(chunk) if isinstance(r, Message)]
            table.append((ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length, msgs))
    return table, summary


def bag_messages(bag) -> list:
    """Messages of a bag as read by rosbags: [(topic, timestamp, rawdata)] in file order."""
    with AnyReader([Path(bag)]) as r:
        return [(c.topic, t, bytes(d)) for c, t, d in r.messages(connections=r.connections)]


# ---------------------------------------------------------------------------------------
# message definitions and hashes
# ---------------------------------------------------------------------------------------

def _sections(text: str):
    parts = text.split("\n" + "=" * 80 + "\n")
    names = []
    for p in parts[1:]:
        head, _ = p.split("\n", 1)
        assert head.startswith("MSG: ")
        names.append(head[5:])
    return parts, names


def test_definition_text_nested_order_and_dedup():
    text = bagio.msg_definition_text("geometry_msgs/msg/PoseStamped")
    parts, names = _sections(text)
    share = Path(sys.prefix, "share")
    assert parts[0] == (share / "geometry_msgs/msg/PoseStamped.msg").read_text()
    # rosbag2 order: depth first, each .msg's dependencies in sorted order
    assert names == ["geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion",
                     "std_msgs/Header", "builtin_interfaces/Time"]
    assert bagio.msg_definition_text("geometry_msgs/PoseStamped") == text
    # Odometry uses Header, Pose, Point, Vector3 twice...: every type exactly once
    _, onames = _sections(bagio.msg_definition_text("nav_msgs/msg/Odometry"))
    assert len(onames) == len(set(onames))
    assert {"geometry_msgs/Vector3", "geometry_msgs/Twist",
            "builtin_interfaces/Time"} <= set(onames)
    # a leaf type has no sections
    assert bagio.msg_definition_text("std_msgs/msg/String") == \
        (share / "std_msgs/msg/String.msg").read_text()


@pytest.mark.parametrize("typ", [
    "std_msgs/msg/String", "std_msgs/msg/Float64MultiArray", "geometry_msgs/msg/PoseStamped",
    "rosgraph_msgs/msg/Clock", "sensor_msgs/msg/Imu", "nav_msgs/msg/Odometry",
    "sensor_msgs/msg/NavSatFix", "diagnostic_msgs/msg/DiagnosticArray"])
def test_definitions_parse_in_independent_readers(typ):
    text = bagio.msg_definition_text(typ)
    # mcap_ros2: a decoder is generated for the root from the text alone
    assert typ in generate_dynamic(typ, text)
    # rosbags: parses every section and computes REP-2011 hashes; they must equal the
    # rosidl-generated hashes (any missing or altered nested definition changes the hash)
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, typ))
    assert bagio.type_hash(typ).startswith("RIHS01_")
    assert store.hash_rihs01(typ) == bagio.type_hash(typ)


def test_type_hash_comes_from_rosidl_json():
    import json
    doc = json.loads(Path(sys.prefix, "share/std_msgs/msg/Header.json").read_text())
    want = next(e["hash_string"] for e in doc["type_hashes"]
                if e["type_name"] == "std_msgs/msg/Header")
    assert bagio.type_hash("std_msgs/msg/Header") == want


def test_definition_edge_cases_custom_package(tmp_path, monkeypatch):
    """Bounded arrays/strings, constants, comments, relative and builtin types; no .json."""
    msg_dir = tmp_path / "share" / "nrvtest_msgs" / "msg"
    msg_dir.mkdir(parents=True)
    idx = tmp_path / "share" / "ament_index" / "resource_index" / "packages"
    idx.mkdir(parents=True)
    (idx / "nrvtest_msgs").write_text("")
    (msg_dir / "Inner.msg").write_text("# Inner uses nothing\nfloat32 v\nstring<=8 tag\n")
    (msg_dir / "Leaf.msg").write_text("uint8 MODE_A=1\nuint8 mode\n")
    (msg_dir / "Outer.msg").write_text(textwrap.dedent("""\
        # Outer: not a field line: Leaf leaf
        uint8 STATE_IDLE=0
        string NAME="outer # not a comment"
        std_msgs/Header header
        builtin_interfaces/Time t0

        Inner[] items
        Inner[<=2] few
        nrvtest_msgs/Leaf[3] leaves
        int32[<=4] vals
        string<=16 label
        string[<=3] names
        """))
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{tmp_path}{os.pathsep}{sys.prefix}")
    text = bagio.msg_definition_text("nrvtest_msgs/msg/Outer")
    parts, names = _sections(text)
    assert parts[0] == (msg_dir / "Outer.msg").read_text()
    assert names == ["builtin_interfaces/Time", "nrvtest_msgs/Inner", "nrvtest_msgs/Leaf",
                     "std_msgs/Header"]
    assert typ_in_mcap_ros2("nrvtest_msgs/msg/Outer", text)
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, "nrvtest_msgs/msg/Outer"))
    # no Outer.json: the documented fallback computes the hash with rosbags
    assert bagio.type_hash("nrvtest_msgs/msg/Outer") == store.hash_rihs01("nrvtest_msgs/msg/Outer")
    # wstring is primitive (rosbags' parser cannot read it, so only checked here)
    (msg_dir / "Wide.msg").write_text("wstring w\nwstring<=4 v\nwstring[] ws\n")
    assert bagio.msg_definition_text("nrvtest_msgs/msg/Wide") == \
        "wstring w\nwstring<=4 v\nwstring[] ws\n"
    with pytest.raises(BagError, match="nrvtest_msgs/msg/Missing|Missing.msg"):
        bagio.msg_definition_text("nrvtest_msgs/msg/Missing")
    with pytest.raises(BagError, match="no_such_pkg"):
        bagio.msg_definition_text("no_such_pkg/msg/X")


def typ_in_mcap_ros2(typ, text) -> bool:
    return typ in generate_dynamic(typ, text)


# ---------------------------------------------------------------------------------------
# read back with rosbags and mcap_ros2
# ---------------------------------------------------------------------------------------

def test_rosbags_reads_bag_dir(sample):
    bag, msgs = sample
    with AnyReader([bag]) as r:
        conns = {c.topic: c for c in r.connections}
        assert set(conns) == set(TOPICS)
        for topic, (typ, qos) in TOPICS.items():
            c = conns[topic]
            assert c.msgtype == typ
            assert c.msgcount == sum(1 for m in msgs if m[0] == topic)
            assert c.digest == bagio.type_hash(typ)
            q = c.ext.offered_qos_profiles[0]
            assert q.depth == qos["depth"]
            assert q.durability == (QosDurability.TRANSIENT_LOCAL if qos is LATCHED
                                    else QosDurability.VOLATILE)
            assert q.reliability == (QosReliability.BEST_EFFORT if qos is BEST_EFFORT
                                     else QosReliability.RELIABLE)
        got = [(c.topic, t, r.deserialize(d, c.msgtype))
               for c, t, d in r.messages(connections=r.connections)]
    assert [(t, ts) for t, ts, _ in got] == [(t, ts) for t, ts, _ in msgs]
    for (topic, _, want), (_, _, m) in zip(msgs, got):
        if topic == "/clock":
            assert (m.clock.sec, m.clock.nanosec) == (want.clock.sec, want.clock.nanosec)
        elif topic == "/nrv/pose":
            assert m.header.frame_id == "earth"
            assert m.header.stamp.nanosec == want.header.stamp.nanosec
            assert (m.pose.position.x, m.pose.position.z, m.pose.orientation.z) == (
                want.pose.position.x, want.pose.position.z, want.pose.orientation.z)
        elif topic == "/nrv/array":
            assert list(m.data) == list(want.data)
            assert m.layout.dim[0].label == "state" and m.layout.dim[0].size == 3
        else:
            assert m.data == want.data


def test_mcap_ros2_decodes_from_embedded_schemas(sample):
    bag, msgs = sample
    path = bag / "flight1_0.mcap"
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2" and "nrv_bag" in header.library
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(msgs)
        assert summary.statistics.chunk_count > 3  # 4 KiB chunks
        assert all(ci.compression == "zstd" for ci in summary.chunk_indexes)
        for ch in summary.channels.values():
            typ, qos = TOPICS[ch.topic]
            assert ch.message_encoding == "cdr"
            schema = summary.schemas[ch.schema_id]
            assert (schema.name, schema.encoding) == (typ, "ros2msg")
            assert schema.data.decode() == bagio.msg_definition_text(typ)
            assert ch.metadata["topic_type_hash"] == bagio.type_hash(typ)
            offered = yaml.safe_load(ch.metadata["offered_qos_profiles"])
            assert offered[0]["durability"] == qos["durability"]
            assert offered[0]["reliability"] == qos["reliability"]
            assert offered[0]["depth"] == qos["depth"]
            assert summary.statistics.channel_message_counts[ch.id] == \
                sum(1 for m in msgs if m[0] == ch.topic)
        decoded = list(reader.iter_decoded_messages(log_time_order=True))
        attachments = {a.name: (a.media_type, a.data) for a in reader.iter_attachments()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    times = [m.log_time for _, _, m, _ in decoded]
    assert times == sorted(times)
    assert [(c.topic, m.log_time, m.publish_time) for _, c, m, _ in decoded] == \
        [(t, ts, ts - 5) for t, ts, _ in msgs]
    for (topic, _, want), (_, _, _, d) in zip(msgs, decoded):
        if topic == "/clock":
            assert (d.clock.sec, d.clock.nanosec) == (want.clock.sec, want.clock.nanosec)
        elif topic == "/nrv/pose":
            assert d.header.frame_id == "earth"
            assert (d.header.stamp.sec, d.header.stamp.nanosec) == (
                want.header.stamp.sec, want.header.stamp.nanosec)
            assert (d.pose.position.x, d.pose.position.y, d.pose.orientation.w) == (
                want.pose.position.x, want.pose.position.y, 1.0)
        elif topic == "/nrv/array":
            assert list(d.data) == list(want.data) and d.layout.dim[0].stride == 3
        else:
            assert d.data == want.data
    assert attachments == ATTACHMENTS
    assert metadata["nrv_run"] == EXTRA_METADATA["nrv_run"]
    rec = yaml.safe_load(metadata["rosbag2"]["serialized_metadata"])
    on_disk = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert rec == on_disk


def test_metadata_yaml(sample):
    bag, msgs = sample
    doc = yaml.safe_load((bag / "metadata.yaml").read_text())
    info = doc["rosbag2_bagfile_information"]
    for key in ("version", "storage_identifier", "relative_file_paths", "files",
                "topics_with_message_count", "message_count", "duration", "starting_time",
                "compression_format", "compression_mode", "ros_distro", "custom_data"):
        assert key in info, key
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["ros_distro"] == "jazzy"
    assert info["relative_file_paths"] == ["flight1_0.mcap"]
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    times = [t for _, t, _ in msgs]
    assert info["message_count"] == len(msgs)
    assert info["starting_time"]["nanoseconds_since_epoch"] == min(times)
    assert info["duration"]["nanoseconds"] == max(times) - min(times)
    (f,) = info["files"]
    assert f["path"] == "flight1_0.mcap" and f["message_count"] == len(msgs)
    assert f["starting_time"] == info["starting_time"] and f["duration"] == info["duration"]
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert set(topics) == set(TOPICS)
    for name, (typ, qos) in TOPICS.items():
        tm = topics[name]["topic_metadata"]
        assert tm["type"] == typ and tm["serialization_format"] == "cdr"
        assert tm["type_description_hash"] == bagio.type_hash(typ)
        (offer,) = tm["offered_qos_profiles"]
        assert list(offer) == ["history", "depth", "reliability", "durability", "deadline",
                               "lifespan", "liveliness", "liveliness_lease_duration",
                               "avoid_ros_namespace_conventions"]
        assert (offer["reliability"], offer["durability"], offer["depth"]) == (
            qos["reliability"], qos["durability"], qos["depth"])
        assert topics[name]["message_count"] == sum(1 for m in msgs if m[0] == name)


def test_metadata_yaml_exact_text(tmp_path):
    bag = tmp_path / "tiny"
    with BagWriter(bag) as w:
        w.add_topic("/nrv/status", "std_msgs/msg/String", LATCHED)
        w.write("/nrv/status", serialize_message(String(data="armed")), 5_000_000)
        w.write("/nrv/status", serialize_message(String(data="separated")), 45_000_000)
    h = bagio.type_hash("std_msgs/msg/String")
    inf = "\n" + " " * 22 + "sec: 9223372036\n" + " " * 22 + "nsec: 854775807"
    assert (bag / "metadata.yaml").read_text() == textwrap.dedent(f"""\
        rosbag2_bagfile_information:
          version: 9
          storage_identifier: mcap
          duration:
            nanoseconds: 40000000
          starting_time:
            nanoseconds_since_epoch: 5000000
          message_count: 2
          topics_with_message_count:
            - topic_metadata:
                name: /nrv/status
                type: std_msgs/msg/String
                serialization_format: cdr
                offered_qos_profiles:
                  - history: keep_last
                    depth: 1
                    reliability: reliable
                    durability: transient_local
                    deadline:{inf}
                    lifespan:{inf}
                    liveliness: automatic
                    liveliness_lease_duration:{inf}
                    avoid_ros_namespace_conventions: false
                type_description_hash: {h}
              message_count: 2
          compression_format: ""
          compression_mode: ""
          relative_file_paths:
            - tiny_0.mcap
          files:
            - path: tiny_0.mcap
              starting_time:
                nanoseconds_since_epoch: 5000000
              duration:
                nanoseconds: 40000000
              message_count: 2
          custom_data: ~
          ros_distro: jazzy
        """)
    assert sorted(os.listdir(bag)) == ["metadata.yaml", "tiny_0.mcap"]


def test_bag_reader(sample):
    bag, msgs = sample
    for src in (bag, bag / "flight1_0.mcap"):
        r = BagReader(src)
        assert set(r.topics) == set(TOPICS)
        assert r.types == {t: typ for t, (typ, _) in TOPICS.items()}
        assert r.counts == {t: sum(1 for m in msgs if m[0] == t) for t in TOPICS}
        assert r.qos["/nrv/status"][0]["durability"] == "transient_local"
        assert r.type_hashes["/clock"] == bagio.type_hash("rosgraph_msgs/msg/Clock")
        assert r.message_count == len(msgs)
        assert (r.start_ns, r.end_ns) == (msgs[0][1], msgs[-1][1])
        got = list(r)
        assert [(t, ts, d) for t, ts, d in got] == \
            [(t, ts, cdr(m)) for t, ts, m in msgs]
        assert r.attachments == ATTACHMENTS
        assert r.metadata["nrv_run"] == EXTRA_METADATA["nrv_run"]
        assert r.bag_metadata["message_count"] == len(msgs)
        only = list(r.messages(topics="/nrv/status"))
        assert [m.topic for m in only] == ["/nrv/status"] * 3
        window = list(r.messages(start_ns=10_000_000, end_ns=20_000_000))
        assert window and all(10_000_000 <= m.log_time_ns < 20_000_000 for m in window)
        rec = next(iter(r.records("/nrv/pose")))
        assert rec[2] == rec[1] - 5 and rec[3] == 1  # publish time, per-topic sequence
    assert check(bag).valid and check(bag).message_count == len(msgs)


def test_empty_and_no_message_topic(tmp_path):
    bag = tmp_path / "empty"
    with BagWriter(bag) as w:
        w.add_topic("/clock", "rosgraph_msgs/msg/Clock")
    r = BagReader(bag)
    assert r.topics == ["/clock"] and r.counts == {"/clock": 0} and list(r) == []
    with AnyReader([bag]) as ar:
        assert [c.topic for c in ar.connections] == ["/clock"]
        assert list(ar.messages()) == []
    assert check(bag).valid


# ---------------------------------------------------------------------------------------
# writer behaviour
# ---------------------------------------------------------------------------------------

def test_never_overwrites(sample, tmp_path):
    bag, _ = sample
    before = {p.name: sha(p) for p in bag.iterdir()}
    with pytest.raises(BagError, match="never overwritten") as err:
        BagWriter(bag)
    assert str(bag) in str(err.value) and "\n" not in str(err.value)
    assert {p.name: sha(p) for p in bag.iterdir()} == before
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("x")
    with pytest.raises(BagError, match="not empty"):
        BagWriter(other)
    assert os.listdir(other) == ["notes.txt"]
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(BagError, match="not a directory"):
        BagWriter(afile)
    empty = tmp_path / "empty_dir"
    empty.mkdir()
    BagWriter(empty).close()  # an empty directory is fine
    assert (empty / "metadata.yaml").is_file()


def test_bad_arguments_write_nothing(tmp_path):
    with pytest.raises(ValueError):
        BagWriter(tmp_path / "a", compression="brotli")
    with pytest.raises(ValueError):
        BagWriter(tmp_path / "b", metadata={"rosbag2": {"x": "y"}})
    with pytest.raises(ValueError):
        BagWriter(tmp_path / "c", attachments={"x": b"no media type"})
    assert not any(tmp_path.iterdir())
    with BagWriter(tmp_path / "d") as w:
        with pytest.raises(BagError, match="no_such_pkg"):
            w.add_topic("/x", "no_such_pkg/msg/Thing")
        with pytest.raises(BagError, match="message type"):
            w.add_topic("/x", "not a type")
        with pytest.raises(ValueError, match="QoS"):
            w.add_topic("/x", "std_msgs/msg/String", {"durability": "forever"})
        with pytest.raises(ValueError, match="absolute"):
            w.add_topic("x", "std_msgs/msg/String")
        with pytest.raises(ValueError, match="add_topic"):
            w.write("/nope", b"", 0)
        cid = w.add_topic("/x", "std_msgs/msg/String")
        assert w.add_topic("/x", "std_msgs/msg/String") == cid
        with pytest.raises(ValueError, match="already"):
            w.add_topic("/x", "std_msgs/msg/Float64MultiArray")


def test_close_idempotent_and_context_manager_on_error(tmp_path):
    bag = tmp_path / "interrupted"
    with pytest.raises(KeyboardInterrupt):
        with BagWriter(bag) as w:
            w.add_topic("/nrv/status", "std_msgs/msg/String", LATCHED)
            w.write("/nrv/status", serialize_message(String(data="a")), 1)
            raise KeyboardInterrupt  # what SIGINT does in the recorder
    w.close()
    w.close()
    assert w.closed and check(bag).valid
    assert BagReader(bag).counts == {"/nrv/status": 1}
    with pytest.raises(ValueError, match="closed"):
        w.write("/nrv/status", b"", 2)


def test_fsync_and_flush(tmp_path):
    bag = tmp_path / "durable"
    with BagWriter(bag, fsync=True, chunk_size=512, custom_data={"run": "x: y"}) as w:
        w.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        for i in range(100):
            w.write("/clock", cdr(Clock(clock=_stamp(i))), i)
        assert 0 < w.messages_on_disk < 100
        w.flush()
        assert w.messages_on_disk == 100
        w.add_attachment("late.txt", "text/plain", b"added later")
        w.add_metadata("late", {"k": "v"})
    r = BagReader(bag)
    assert r.counts == {"/clock": 100}
    assert r.attachments["late.txt"] == ("text/plain", b"added later")
    assert r.metadata["late"] == {"k": "v"}
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["custom_data"] == {"run": "x: y"}
    with AnyReader([bag]) as ar:
        assert ar.connections[0].msgcount == 100


def test_chunks_reach_the_os_as_they_complete(tmp_path):
    """Copying the file while the writer is open (= the on-disk state at a SIGKILL)."""
    bag = tmp_path / "live"
    msgs = make_messages(200)
    snaps = []
    w = BagWriter(bag, chunk_size=2048, attachments=ATTACHMENTS)
    for name, (typ, qos) in TOPICS.items():
        w.add_topic(name, typ, qos)
    for k, (topic, t, m) in enumerate(msgs, 1):
        w.write(topic, cdr(m), t)
        if k in (50, 333, 601):
            snap = tmp_path / f"snap{k}"
            snap.mkdir()
            shutil.copyfile(w.mcap_path, snap / "live_0.mcap")
            snaps.append((snap, w.messages_on_disk))
    w.flush()
    assert w.messages_on_disk == len(msgs)
    w.close()
    for snap, on_disk in snaps:
        assert check(snap).status == "truncated"
        rep = salvage(snap)
        assert rep.message_count == on_disk and rep.attachments == list(ATTACHMENTS)
        want = [(t, ts, cdr(m)) for t, ts, m in msgs[:on_disk]]
        assert bag_messages(rep.out_dir) == want
    assert snaps[-1][1] > 0


@pytest.mark.parametrize("where", [
    "after_header", "mid_first_chunk", "chunk_boundary", "in_message_index",
    "mid_last_chunk", "after_last_chunk", "in_summary", "in_footer", "last_byte"])
def test_salvage_truncated_file(sample, tmp_path, where):
    bag, msgs = sample
    src = bag / "flight1_0.mcap"
    table, summary = chunk_table(src)
    size = src.stat().st_size
    with open(src, "rb") as f:
        f.seek(size - 8 - 29 + 9)
        summary_start = struct.unpack("<Q", f.read(8))[0]
    cut = {
        "after_header": table[0][0] - 3,
        "mid_first_chunk": (table[0][0] + table[0][1]) // 2,
        "chunk_boundary": table[1][0],
        "in_message_index": table[1][1] + 5,
        "mid_last_chunk": (table[-1][0] + table[-1][1]) // 2,
        "after_last_chunk": table[-1][1] + 3,
        "in_summary": summary_start + 40,
        "in_footer": size - 8 - 10,
        "last_byte": size - 1,
    }[where]
    broken = tmp_path / "broken"
    broken.mkdir()
    data = src.read_bytes()[:cut]
    (broken / "flight1_0.mcap").write_bytes(data)
    before = sha(broken / "flight1_0.mcap")

    want = [m for start, end, ms in table if end <= cut for m in ms]
    report = check(broken)
    assert report.status == "truncated" and report.message_count == len(want)
    with pytest.raises(BagError, match="truncated.*salvage"):
        BagReader(broken)

    rep = salvage(broken)
    assert sha(broken / "flight1_0.mcap") == before  # the original is never modified
    assert Path(rep.out_dir) == tmp_path / "broken_salvaged"
    assert rep.source_status == "truncated"
    assert rep.message_count == len(want)
    per_topic = {t: sum(1 for m in want if m[0] == t) for t in TOPICS}
    assert {t: n for t, n in rep.messages.items() if n} == {t: n for t, n in per_topic.items() if n}
    assert rep.bytes_total == cut and 0 <= rep.bytes_lost <= cut
    assert rep.data_complete == (cut >= summary_start)
    assert str(rep).startswith(str(broken))
    out = Path(rep.out_dir)
    assert check(out).valid
    if want:
        assert bag_messages(out) == want
        with open(next(out.glob("*.mcap")), "rb") as f:  # decodable from its own schemas
            assert len(list(make_reader(f, decoder_factories=[DecoderFactory()])
                            .iter_decoded_messages())) == len(want)
        r = BagReader(out)
        for t in r.topics:
            assert r.qos[t][0]["durability"] == TOPICS[t][1]["durability"]
            assert r.type_hashes[t] == bagio.type_hash(TOPICS[t][0])
        assert r.attachments == ATTACHMENTS
        assert r.metadata["nrv_run"] == EXTRA_METADATA["nrv_run"]
    # salvaging again never overwrites the first result
    with pytest.raises(BagError, match="never overwritten"):
        salvage(broken)


def test_salvage_complete_bag_is_a_copy(sample, tmp_path):
    bag, msgs = sample
    rep = salvage(bag, tmp_path / "copy")
    assert rep.source_status == "valid" and rep.data_complete and rep.bytes_lost == 0
    assert rep.message_count == len(msgs)
    assert bag_messages(tmp_path / "copy") == bag_messages(bag)


def test_salvage_corrupt_chunk_is_skipped(sample, tmp_path):
    bag, msgs = sample
    src = bag / "flight1_0.mcap"
    table, _ = chunk_table(src)
    data = bytearray(src.read_bytes())
    start, end, lost = table[1]
    data[end - 20] ^= 0xFF  # inside chunk 2's compressed data
    broken = tmp_path / "flipped.mcap"
    broken.write_bytes(bytes(data))
    rep = salvage(broken)
    assert rep.chunks_lost == 1 and rep.source_status == "truncated"
    assert rep.message_count == len(msgs) - len(lost)
    assert Path(rep.out_dir) == tmp_path / "flipped_salvaged"


SIGKILL_CHILD = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, sys.argv[2])
    from nrv_bag.bagio import BagWriter
    w = BagWriter(sys.argv[1], chunk_size=4096)
    w.add_topic("/nrv/status", "std_msgs/msg/String",
                {"reliability": "reliable", "durability": "transient_local", "depth": 1})
    for i in range(5000):
        s = ("msg %06d" % i).encode()
        cdr = b"\\x00\\x01\\x00\\x00" + (len(s) + 1).to_bytes(4, "little") + s + b"\\x00"
        w.write("/nrv/status", cdr, 1000 * i)
    print(w.messages_on_disk, w.message_count, flush=True)
    time.sleep(60)
""")


def test_salvage_after_sigkill(tmp_path):
    bag = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", SIGKILL_CHILD, str(bag), str(ROOT)],
                            stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    on_disk, written = map(int, line.split())
    assert 0 < on_disk < written == 5000
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(BagError, match="salvage"):
        BagReader(bag)
    rep = salvage(bag)
    assert rep.messages == {"/nrv/status": on_disk}
    got = list(BagReader(rep.out_dir))
    assert [t for _, t, _ in got] == [1000 * i for i in range(on_disk)]
    assert got[-1][2].endswith(b"msg %06d\x00" % (on_disk - 1))
    with AnyReader([Path(rep.out_dir)]) as r:
        c = r.connections[0]
        assert c.ext.offered_qos_profiles[0].durability == QosDurability.TRANSIENT_LOCAL
        last = [r.deserialize(d, c.msgtype).data for _, _, d in r.messages()][-1]
    assert last == "msg %06d" % (on_disk - 1)


# ---------------------------------------------------------------------------------------
# bad input: one clear line naming the file
# ---------------------------------------------------------------------------------------

def _one_line(err, path) -> str:
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg, msg
    return msg


def test_bad_inputs(sample, tmp_path):
    bag, _ = sample
    missing = tmp_path / "nope"
    for fn in (BagReader, check, salvage):
        with pytest.raises(BagError, match="no such file") as e:
            fn(missing)
        _one_line(e, missing)

    no_mcap = tmp_path / "dir_without_mcap"
    no_mcap.mkdir()
    (no_mcap / "readme.txt").write_text("hello")
    with pytest.raises(BagError, match="no .mcap") as e:
        BagReader(no_mcap)
    _one_line(e, no_mcap)

    text = tmp_path / "notes.mcap"
    text.write_text("this is not an mcap file\n" * 10)
    for fn in (BagReader, check, salvage):
        with pytest.raises(BagError, match="not an MCAP") as e:
            fn(text)
        _one_line(e, text)
    assert not (tmp_path / "notes_salvaged").exists()

    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(BagError, match="empty") as e:
        BagReader(empty)
    _one_line(e, empty)

    trunc = tmp_path / "trunc.mcap"
    trunc.write_bytes((bag / "flight1_0.mcap").read_bytes()[:5000])
    with pytest.raises(BagError, match="truncated.*salvage") as e:
        BagReader(trunc)
    _one_line(e, trunc)

    other = tmp_path / "other_profile.mcap"
    with open(other, "wb") as f:
        w = McapWriter(f)
        w.start(profile="", library="test")
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/x", "json", sid)
        w.add_message(cid, 1, b"{}", 1)
        w.finish()
    for fn in (BagReader, check, salvage):
        with pytest.raises(BagError, match="not 'ros2'") as e:
            fn(other)
        _one_line(e, other)

    dangling = tmp_path / "dangling"
    dangling.mkdir()
    shutil.copyfile(bag / "metadata.yaml", dangling / "metadata.yaml")
    with pytest.raises(BagError, match="missing") as e:
        BagReader(dangling)
    _one_line(e, dangling / "metadata.yaml")

    badyaml = tmp_path / "badyaml"
    badyaml.mkdir()
    (badyaml / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    with pytest.raises(BagError, match="YAML") as e:
        BagReader(badyaml)
    _one_line(e, badyaml / "metadata.yaml")

    with pytest.raises(BagError, match="new directory"):
        salvage(bag, bag)
