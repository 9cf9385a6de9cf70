"""Recorder throughput: 1 kHz VehicleState + 1 kHz /clock for 5 s over DDS (separate
processes), then the writer alone (msgs/s, MB/s) on the recorded messages."""
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(60 + os.getpid() % 30))
with tempfile.TemporaryDirectory() as d:
    bag = Path(d) / "b"
    rec = subprocess.Popen([sys.executable, "-m", "nrv_sim.ros.recorder_node", "--bag", str(bag)],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    rec.stdout.readline()
    rate, dur = 1000, 5.0
    pub = subprocess.run([sys.executable, str(ROOT / "tests" / "fakesim.py"), "--synthetic", str(rate),
                          "--duration", str(dur)], cwd=ROOT, capture_output=True, text=True)
    rec.send_signal(signal.SIGINT)
    out, err = rec.communicate(timeout=30)
    published = json.loads(pub.stdout.strip().splitlines()[-1])["published"]
    from nrv_bag.bagio import BagReader, BagWriter
    r = BagReader(bag)
    print(f"bench_record: DDS 1 kHz state + clock for {dur:g} s: published {published}, "
          f"recorded {r.counts.get('/nrv/vehicle_state')} states / {r.counts.get('/clock')} clock "
          f"({'no loss' if r.counts.get('/nrv/vehicle_state') == published['/nrv/vehicle_state'] else 'LOSS'})")
    msgs = list(r.messages())
    nbytes = sum(len(m.data) for m in msgs)
    t0 = time.perf_counter()
    with BagWriter(Path(d) / "w") as w:
        for t in r.topics:
            w.add_topic(t, r.types[t], r.qos[t])
        for k in range(5):
            for m in msgs:
                w.write(m.topic, m.data, m.log_time_ns + k * 10**10)
    dt = time.perf_counter() - t0
    n = 5 * len(msgs)
    print(f"bench_record: writer alone (zstd chunks): {n / dt:,.0f} msgs/s, {5 * nbytes / dt / 1e6:.1f} MB/s "
          f"(1 kHz state + clock needs 2,000 msgs/s: headroom x{n / dt / 2000:.0f})")

# the recorder in the real closed loop: the simulator publishes the whole flight as fast as it
# can (100 Hz state in sim time, ~20,700 states + clock), the recorder must keep up
with tempfile.TemporaryDirectory() as d:
    logs = Path(d) / "logs"
    r = subprocess.run([sys.executable, "-m", "nrv.cli", "fly", "--json", "--bag", str(Path(d) / "fly"),
                        "--log-dir", str(logs)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    s = json.loads(r.stdout)
    line = [l for l in (logs / "recorder.log").read_text().splitlines() if "msgs/s" in l]
    from nrv_bag.bagio import BagReader
    counts = BagReader(Path(d) / "fly").counts
    print(f"bench_record: nrv fly (full flight, as fast as possible): {s['ros']['states_published']} states published, "
          f"{counts.get('/nrv/vehicle_state')} recorded; {line[-1].split(',', 1)[-1].strip() if line else 'rate n/a'}; "
          f"flight {s['ros']['flight_wall_s']:.2f} s wall")
