"""Benchmark: what the live server adds to `nrv fly` (issue 15; goal: under 10 % wall time).

Runs pairs of closed-loop flights (100 kft -> touchdown, 100 Hz state, with the recorder),
alternating: `nrv fly` without the live server, and `nrv fly --live` with one Foxglove client
subscribed to every channel (the Node.js client of tests/js: Foxglove's @foxglove/ws-protocol,
decoding every message). Prints per pair and as medians: the flight wall time (the simulator's own
measure, start to touchdown) and nrv fly's wall time (process start to exit; for --live this
includes starting the live node and waiting for the client to subscribe before the flight), the
overhead in % (of the medians, and the median of the pairs' own overheads), the CPU seconds of every
process of the run (nrv fly, its nodes, the client: a figure the machine's other load moves less
than wall time), the messages/s the client received while the flight streamed, and the states lost
on the way (the recorder's tee drops states only when the live node falls 16 MiB behind). Also
prints the 1-min load average: on a shared machine the pair-to-pair spread is large; read the
medians.

Usage: python bench/bench_live.py [--pairs 3] [--json]
Needs Node.js and tests/js/node_modules (bash scripts/install_test_tools.sh).
"""
import argparse
import json
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from live_tools import finish_js_client, free_port, never_reading_client, node_missing, start_js_client  # noqa: E402


def fly(tmp: Path, env: dict, live: bool, never_reading: bool = False) -> dict:
    """One flight; live: with the live server and one client (the decoding Node.js client, or
    with ``never_reading`` a client that subscribes to every channel and then never reads)."""
    import resource

    def children_cpu():
        u = resource.getrusage(resource.RUSAGE_CHILDREN)
        return u.ru_utime + u.ru_stime
    c0 = children_cpu()
    port = free_port()
    extra = ["--live", "--live-port", str(port), "--live-wait-client", "60"] if live else []
    client = start_js_client(f"ws://127.0.0.1:{port}", tmp / "client.json") if live and not never_reading else None
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-m", "nrv.cli", "fly", "--json", "--state-rate-hz", "100",
                          "--bag", str(tmp / "bag"), "--log-dir", str(tmp / "logs"), *extra],
                         cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sock = None
    if live and never_reading:
        from nrv_ros.topics import TOPICS
        sock = never_reading_client(port, want_topics=len(TOPICS))
    stdout, stderr = p.communicate(timeout=600)
    if sock is not None:
        sock.close()
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"nrv fly failed ({p.returncode}):\n{stderr[-2000:]}")
    s = json.loads(stdout)
    out = {"flight_wall_s": s["ros"]["flight_wall_s"], "nrv_fly_wall_s": wall, "states": s["ros"]["states_published"],
           "events": [(ev["name"], ev["t_s"]) for ev in s["events"]]}
    if live and never_reading:
        out.update(messages=0, msgs_per_s=0.0, states_received=out["states"])
    elif live:
        js = finish_js_client(client, tmp / "client.json")
        out.update(messages=js["messages"], msgs_per_s=js["messagesPerS"] or 0.0,
                   states_received=js["counts"].get("/nrv/vehicle_state", 0))
    # CPU of every process of the run (nrv fly and its nodes, the client): reaped children
    out["cpu_s"] = children_cpu() - c0
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--never-reading", action="store_true",
                    help="the client subscribes to every channel and never reads (issue 15: events unchanged, "
                         "wall time within 10 %%)")
    a = ap.parse_args()
    why = node_missing()
    if why:
        print(f"bench_live: skipped: {why}")
        return 0
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randrange(60, 100)))
    rows = []
    with tempfile.TemporaryDirectory(prefix="nrv-bench-live-") as d:
        for i in range(a.pairs):
            pair = {}
            for live in (False, True) if i % 2 == 0 else (True, False):
                tmp = Path(d) / f"{i}_{'live' if live else 'base'}"
                tmp.mkdir()
                pair["live" if live else "base"] = fly(tmp, env, live, a.never_reading)
            pair["load"] = os.getloadavg()[0]
            rows.append(pair)
            b, lv = pair["base"], pair["live"]
            if a.never_reading:
                print(f"pair {i + 1}: events {'identical' if b['events'] == lv['events'] else 'DIFFER'} with a never-reading client")
            print(f"pair {i + 1}: flight {b['flight_wall_s']:.2f} s -> {lv['flight_wall_s']:.2f} s with --live "
                  f"({100 * (lv['flight_wall_s'] / b['flight_wall_s'] - 1):+.1f} %); nrv fly {b['nrv_fly_wall_s']:.2f} s"
                  f" -> {lv['nrv_fly_wall_s']:.2f} s; client {lv['messages']} msgs, {lv['msgs_per_s']:.0f} msgs/s; "
                  f"states {lv['states_received']}/{lv['states']}; CPU {b['cpu_s']:.2f} s -> {lv['cpu_s']:.2f} s; "
                  f"load {pair['load']:.1f}", flush=True)
    med = lambda k, w: statistics.median(r[w][k] for r in rows)  # noqa: E731
    res = {"pairs": len(rows), "cores": os.cpu_count(),
           "flight_wall_s_base": med("flight_wall_s", "base"), "flight_wall_s_live": med("flight_wall_s", "live"),
           "nrv_fly_wall_s_base": med("nrv_fly_wall_s", "base"), "nrv_fly_wall_s_live": med("nrv_fly_wall_s", "live"),
           "msgs_per_s_served": med("msgs_per_s", "live"), "messages_served": med("messages", "live"),
           "states_lost": statistics.median(r["live"]["states"] - r["live"]["states_received"] for r in rows),
           "load_average": statistics.median(r["load"] for r in rows)}
    res["flight_overhead_pct"] = 100 * (res["flight_wall_s_live"] / res["flight_wall_s_base"] - 1)
    res["flight_overhead_pct_pairwise_median"] = statistics.median(
        100 * (r["live"]["flight_wall_s"] / r["base"]["flight_wall_s"] - 1) for r in rows)
    res["cpu_s_base"], res["cpu_s_live"] = med("cpu_s", "base"), med("cpu_s", "live")
    res["nrv_fly_overhead_pct"] = 100 * (res["nrv_fly_wall_s_live"] / res["nrv_fly_wall_s_base"] - 1)
    if a.json:
        print(json.dumps(res, indent=2))
    print(f"live server overhead (median of {len(rows)} pairs): flight wall {res['flight_wall_s_base']:.2f} -> "
          f"{res['flight_wall_s_live']:.2f} s ({res['flight_overhead_pct']:+.1f} %; median of the pairs' own "
          f"overheads {res['flight_overhead_pct_pairwise_median']:+.1f} %), nrv fly wall "
          f"{res['nrv_fly_wall_s_base']:.2f} -> {res['nrv_fly_wall_s_live']:.2f} s ({res['nrv_fly_overhead_pct']:+.1f} %); "
          f"CPU of all processes {res['cpu_s_base']:.2f} -> {res['cpu_s_live']:.2f} s; "
          f"served {res['msgs_per_s_served']:.0f} msgs/s to one client ({res['messages_served']:.0f} messages), "
          f"states lost {res['states_lost']:.0f}; load average {res['load_average']:.1f} on {res['cores']} cores "
          f"(goal: < 10 %)" + ("; the client never read" if a.never_reading else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
