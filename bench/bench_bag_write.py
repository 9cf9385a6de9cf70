"""Bag write throughput: can the recorder keep up with the simulator at 1 kHz?

Writes 200,000 messages of a ~150-byte CDR payload (std_msgs/Float64MultiArray with 16
float64s, values varying like telemetry) round-robin over 3 topics into a rosbag2 MCAP
bag with zstd chunks (nrv_bag.bagio.BagWriter, default 1 MiB chunks), then reads it back
once to check the count. Prints messages/s, MB/s and the file size; no assertions on time.

    python bench/bench_bag_write.py [--messages N] [--chunk-size BYTES] [--compression zstd]
"""
from __future__ import annotations

import argparse
import math
import struct
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nrv_bag.bagio import BagReader, BagWriter  # noqa: E402

TOPICS = ("/nrv/state", "/nrv/aero", "/nrv/timers")
N_DOUBLES = 16


def payload(i: int) -> bytes:
    """CDR of Float64MultiArray{layout: {dim: [], data_offset: 0}, data: 16 doubles}."""
    t = i * 1e-3
    values = [math.sin(t + k) * (1000.0 + k) + i for k in range(N_DOUBLES)]
    # encapsulation (CDR LE), dim seq len, data_offset, data seq len, pad to 8, doubles
    return (b"\x00\x01\x00\x00" + struct.pack("<III", 0, 0, N_DOUBLES) + b"\x00" * 4
            + struct.pack(f"<{N_DOUBLES}d", *values))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=200_000)
    ap.add_argument("--chunk-size", type=int, default=1 << 20)
    ap.add_argument("--compression", default="zstd")
    args = ap.parse_args()

    n = args.messages
    payloads = [payload(i) for i in range(n)]  # built before timing
    size = len(payloads[0])
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bench"
        t0 = time.perf_counter()
        w = BagWriter(bag, compression=args.compression, chunk_size=args.chunk_size)
        for topic in TOPICS:
            w.add_topic(topic, "std_msgs/msg/Float64MultiArray",
                        {"reliability": "reliable", "durability": "volatile", "depth": 100})
        t1 = time.perf_counter()
        for i, data in enumerate(payloads):
            w.write(TOPICS[i % 3], data, 1_000_000 * (i // 3))  # 3 topics at 1 kHz sim time
        t2 = time.perf_counter()
        w.close()
        t3 = time.perf_counter()
        file_bytes = w.mcap_path.stat().st_size
        r = BagReader(bag)
        t4 = time.perf_counter()
        n_read = sum(1 for _ in r)
        t5 = time.perf_counter()

    total = t3 - t0
    payload_mb = n * size / 1e6
    rate = n / total
    print(f"bag write benchmark: {n} messages x {size} B CDR over {len(TOPICS)} topics, "
          f"{args.compression} chunks of {args.chunk_size} B")
    print(f"  open + add_topic : {t1 - t0:8.3f} s")
    print(f"  write()          : {t2 - t1:8.3f} s  ({n / (t2 - t1):,.0f} msg/s)")
    print(f"  close()          : {t3 - t2:8.3f} s")
    print(f"  total            : {total:8.3f} s  -> {rate:,.0f} messages/s")
    print(f"  payload written  : {payload_mb:8.2f} MB  -> {payload_mb / total:6.2f} MB/s")
    print(f"  file size        : {file_bytes / 1e6:8.2f} MB  -> {file_bytes / 1e6 / total:6.2f} "
          f"MB/s on disk (ratio {n * size / file_bytes:.2f}x)")
    print(f"  read back        : {n_read} messages in {t5 - t4:.3f} s "
          f"({n_read / (t5 - t4):,.0f} msg/s){'' if n_read == n else '  COUNT MISMATCH'}")
    need = 1000 * len(TOPICS)
    print(f"  headroom vs {len(TOPICS)} topics at 1 kHz ({need} msg/s): {rate / need:.0f}x")


if __name__ == "__main__":
    main()
