"""A stand-in publisher of the simulator's topics, for recorder tests and benchmarks.

NOT the simulator (that is nrv_sim/ros/sim_node.py, closed loop with the timer node). This
process publishes, over real DDS with the contract QoS, either

- ``--synthetic HZ``: VehicleState + /clock at HZ (wall-paced, sim time = k/HZ) for
  ``--duration`` s (recorder throughput / "counts recorded = counts published"), or
- ``--flight``: an *offline* flight (``nrv_sim.flight.fly``, timer logic in the loop)
  resampled at ``--state-hz`` plus a state at every event time, with /clock, flight
  events, timer settings/status/commands and the flight summary, paced at ``--speed``
  x real time.

On exit it prints one JSON line ``{"published": {topic: count}}`` after every reliable
publisher had all its messages acknowledged.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np


def _qos(q):
    from nrv_ros.common import rclpy_qos
    return rclpy_qos(q)


def _stamp(t_s: float):
    from builtin_interfaces.msg import Time
    ns = int(round(t_s * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class Pub:
    def __init__(self, node, topics):
        import importlib

        from nrv_ros.topics import TOPICS
        self.pubs, self.counts, self.types = {}, {}, {}
        for name in topics:
            typ, qos, _ = TOPICS[name]
            pkg, ns, cls = typ.split("/")
            t = getattr(importlib.import_module(f"{pkg}.{ns}"), cls)
            self.types[name] = t
            self.pubs[name] = node.create_publisher(t, name, _qos(qos))
            self.counts[name] = 0

    def publish(self, name, msg):
        self.pubs[name].publish(msg)
        self.counts[name] += 1

    def wait_subscribers(self, name, timeout=15.0):
        t0 = time.monotonic()
        while self.pubs[name].get_subscription_count() < 1:
            if time.monotonic() - t0 > timeout:
                raise SystemExit(f"fakesim: no subscriber on {name} after {timeout} s")
            time.sleep(0.02)
        time.sleep(0.2)

    def wait_acked(self, timeout=10.0):
        from rclpy.duration import Duration
        for p in self.pubs.values():
            p.wait_for_all_acked(Duration(seconds=timeout))


def state_msg(VS, st: dict, t: float, seq: int = 0, exchange: bool = False):
    m = VS()
    if hasattr(m, "seq"):  # fields added with the co-simulation protocol
        m.seq = int(seq)
        m.exchange = bool(exchange)
    m.header.stamp = _stamp(t)
    m.header.frame_id = "nrv"
    m.t_s = float(t)
    for f in ("altitude_m", "velocity_mps", "flight_path_angle_rad", "downrange_m", "mach",
              "reynolds_per_m", "q_pa", "ax_g", "ca", "ca_min", "ca_max"):
        if f in st:
            setattr(m, f, float(st[f]))
    m.phase = int(st.get("phase", 0))
    m.gswitch_closed = bool(st.get("gswitch_closed", False))
    return m


def synthetic(node, hz: float, duration: float) -> dict:
    from rosgraph_msgs.msg import Clock
    p = Pub(node, ["/clock", "/nrv/vehicle_state"])
    p.wait_subscribers("/nrv/vehicle_state")
    VS = p.types["/nrv/vehicle_state"]
    n = int(round(hz * duration))
    t0 = time.perf_counter()
    for k in range(n):
        t = k / hz
        target = t0 + t
        while True:
            d = target - time.perf_counter()
            if d <= 0:
                break
            time.sleep(min(d, 0.002) if d > 0.0005 else 0)
        c = Clock()
        c.clock = _stamp(t)
        p.publish("/clock", c)
        p.publish("/nrv/vehicle_state", state_msg(VS, {"altitude_m": 30000 - t, "ax_g": t,
                                                       "velocity_mps": 5000.0, "mach": 15.0}, t, k + 1))
    wall = time.perf_counter() - t0
    p.wait_acked()
    return {"published": p.counts, "wall_s": wall}


def flight_samples(state_hz: float, mission_path=None, **fly_kw):
    """(times, state arrays, events, summary, settings) of an offline flight, resampled."""
    from nrv_sim.config import DEFAULT_MISSION, load_mission
    from nrv_sim.flight import fly
    mission = load_mission(mission_path or DEFAULT_MISSION)
    res = fly(mission, **fly_kw)
    tr = res.trajectory()
    ts = tr["t_s"]
    ev = [e for e in res.summary["events"]]
    grid = np.arange(0.0, ts[-1], 1.0 / state_hz)
    ev_t = np.array([e["t_s"] for e in ev])
    tt = np.unique(np.concatenate([grid, ev_t, [ts[-1]]]))
    st = {}
    for k, v in tr.items():
        if k in ("t_s", "phase", "ca_nom"):
            continue
        st[k] = np.interp(tt, ts, v)
    idx = np.clip(np.searchsorted(ts, tt, side="right") - 1, 0, len(ts) - 1)
    phase = tr["phase"][idx].astype(int)
    # the phase changes exactly at the event times
    for e in ev:
        pass
    st["phase"] = phase
    return mission, res, tt, st


def flight(node, state_hz: float, speed: float, mission_path=None) -> dict:
    from rosgraph_msgs.msg import Clock

    from nrv_ros.topics import TOPICS
    from nrv_sim.batch import PHASE_NAMES
    mission, res, tt, st = flight_samples(state_hz, mission_path)
    s = res.summary
    p = Pub(node, list(TOPICS))
    p.wait_subscribers("/nrv/vehicle_state")
    VS = p.types["/nrv/vehicle_state"]
    TSet, TStat, TCmd = (p.types["/nrv/timer_settings"], p.types["/nrv/timer_status"],
                         p.types["/nrv/timer_command"])
    FE, FS = p.types["/nrv/flight_event"], p.types["/nrv/flight_summary"]
    sett = TSet(threshold_g=float(s["settings"]["threshold_g"]), t_sep_s=float(s["settings"]["t_sep_s"]),
                t_cd_s=float(s["settings"]["t_cd_s"]), design_id="paper-table-3",
                design_hash=mission.data_hash())
    p.publish("/nrv/timer_settings", sett)
    status_seq = [0]
    tstate = {"state": 0, "t_arm_s": math.nan, "t_sep_fire_s": math.nan, "t_cd_fire_s": math.nan}

    def status(t):
        m = TStat()
        m.header.stamp = _stamp(t)
        m.state = tstate["state"]
        m.locked = tstate["state"] > 0
        m.t_arm_s, m.t_sep_fire_s, m.t_cd_fire_s = (tstate["t_arm_s"], tstate["t_sep_fire_s"],
                                                    tstate["t_cd_fire_s"])
        m.next_wakeup_s = math.inf
        m.watch_level_g = float(sett.threshold_g)
        m.watch_direction = 1 if tstate["state"] == 0 else 0
        m.settings = sett
        status_seq[0] += 1
        m.seq = status_seq[0]
        p.publish("/nrv/timer_status", m)

    status(0.0)
    events = sorted(s["events"], key=lambda e: e["t_s"])
    ei = 0
    cmd_seq = 0
    t0 = time.perf_counter()
    thr = float(sett.threshold_g)
    for i, t in enumerate(tt):
        target = t0 + t / speed
        d = target - time.perf_counter()
        if d > 0:
            time.sleep(d)
        c = Clock()
        c.clock = _stamp(t)
        p.publish("/clock", c)
        row = {k: v[i] for k, v in st.items()}
        row["gswitch_closed"] = tstate["state"] > 0 or row["ax_g"] >= thr
        exchange = False
        while ei < len(events) and events[ei]["t_s"] <= t + 1e-12:
            exchange = True
            e = events[ei]
            ei += 1
            name = {"armed": "arm", "chute_deploy": "chute_deploy"}.get(e["name"], e["name"])
            if e["name"] == "armed":
                tstate.update(state=1, t_arm_s=e["t_s"])
                status(e["t_s"])
            elif e["name"] in ("separation", "chute_deploy"):
                cmd_seq += 1
                cm = TCmd()
                cm.header.stamp = _stamp(e["t_s"])
                cm.command = 1 if e["name"] == "separation" else 2
                cm.t_fire_s = e["t_s"]
                cm.seq = cmd_seq
                p.publish("/nrv/timer_command", cm)
                if e["name"] == "separation":
                    tstate.update(state=2, t_sep_fire_s=e["t_s"])
                else:
                    tstate.update(state=3, t_cd_fire_s=e["t_s"])
                status(e["t_s"])
            es = e["state"]
            fe = FE(name=name, t_s=float(e["t_s"]), altitude_m=float(es["altitude_m"]),
                    velocity_mps=float(es["velocity_mps"]), q_pa=float(es["q_pa"]),
                    mach=float(es["mach"]), detail=str(e.get("detail", "")))
            fe.header.stamp = _stamp(e["t_s"])
            p.publish("/nrv/flight_event", fe)
        p.publish("/nrv/vehicle_state", state_msg(VS, row, t, i + 1, exchange))
    # as the simulator's summary: how many states (and /clock samples) were published, which a
    # recorder with --exit-when-complete waits for
    s = {**s, "ros": {**(s.get("ros") or {}), "states_published": p.counts["/nrv/vehicle_state"]}}
    fs = FS(json=json.dumps(s), touchdown=s.get("touchdown") is not None, fault=False)
    fs.header.stamp = _stamp(float(tt[-1]))
    p.publish("/nrv/flight_summary", fs)
    wall = time.perf_counter() - t0
    p.wait_acked()
    _ = PHASE_NAMES
    return {"published": p.counts, "wall_s": wall, "events": {e["name"]: e["t_s"] for e in events}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tests/fakesim.py", description=__doc__.split("\n\n")[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--synthetic", type=float, metavar="HZ")
    g.add_argument("--flight", action="store_true")
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--state-hz", type=float, default=100.0)
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--mission", default=None)
    args = ap.parse_args(argv)
    import rclpy
    from nrv_ros.common import rclpy_init
    rclpy_init()          # DDS on loopback, as the nodes (docs/ros.md)
    node = rclpy.create_node("nrv_fakesim")
    try:
        if args.synthetic:
            out = synthetic(node, args.synthetic, args.duration)
        else:
            out = flight(node, args.state_hz, args.speed, args.mission)
        print(json.dumps(out), flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
