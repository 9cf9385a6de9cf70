"""DDS stays on loopback (issue 12): every UDP/TCP socket of an NRV node is bound to 127.0.0.1,
and no node uses Fast DDS's shared-memory transport (no /dev/shm/fastrtps_* segment mapped).

The node is a real process (the timer node, started as ``nrv fly`` starts it); its sockets are
read from /proc/<pid>/fd and /proc/net/{udp,udp6,tcp,tcp6}. A participant of this test process
(created with the same helper the nodes use) must discover it and receive its latched status,
so loopback-only discovery is shown to work, not just to bind.
"""
from __future__ import annotations

import ipaddress
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from nrv_ros import common as rc

REPO = Path(__file__).resolve().parent.parent


# ----------------------------------------------------------------------------- /proc reading
def _addr(hexaddr: str) -> tuple[str, int]:
    """'0100007F:1A2B' (as /proc/net/udp writes it) -> ('127.0.0.1', 6699)."""
    ip, port = hexaddr.split(":")
    raw = bytes.fromhex(ip)
    if len(raw) == 4:
        text = socket.inet_ntop(socket.AF_INET, struct.pack("<I", int(ip, 16)))
    else:
        words = [struct.pack("<I", int(ip[i:i + 8], 16)) for i in range(0, 32, 8)]
        text = socket.inet_ntop(socket.AF_INET6, b"".join(words))
    return text, int(port, 16)


def socket_inodes(pid: int) -> set[str]:
    out = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            link = os.readlink(fd)
        except OSError:
            continue
        if link.startswith("socket:["):
            out.add(link[8:-1])
    return out


def bound_sockets(pid: int) -> list[tuple[str, str, int]]:
    """(protocol, local address, local port) of every IP socket the process holds."""
    inodes = socket_inodes(pid)
    out = []
    for proto in ("udp", "udp6", "tcp", "tcp6"):
        path = Path("/proc/net") / proto
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            cols = line.split()
            if len(cols) > 9 and cols[9] in inodes:
                ip, port = _addr(cols[1])
                out.append((proto, ip, port))
    return out


def not_loopback(socks) -> list:
    bad = []
    for proto, ip, port in socks:
        a = ipaddress.ip_address(ip)
        if isinstance(a, ipaddress.IPv6Address) and a.ipv4_mapped:
            a = a.ipv4_mapped
        if not a.is_loopback:
            bad.append(f"{proto} {ip}:{port}")
    return bad


# ----------------------------------------------------------------------------- the defaults (no ROS)
def test_defaults_pick_the_loopback_profile():
    env = {}
    rc.dds_defaults(env)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"]) == rc.DDS_PROFILE
    assert rc.DDS_PROFILE.is_file() and rc.DDS_PROFILE_LAN.is_file()
    assert rc.rmw_range_for(env) == "SYSTEM_DEFAULT"      # the profile does LOCALHOST itself


def test_leaving_loopback_and_own_profiles_are_respected():
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "FASTRTPS_DEFAULT_PROFILES_FILE": str(rc.DDS_PROFILE)}
    rc.dds_defaults(env)          # the project's loopback profile is a default, not a choice: switched
    assert Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"]) == rc.DDS_PROFILE_LAN
    assert rc.rmw_range_for(env) == "SUBNET"
    env = {"ROS_STATIC_PEERS": "192.0.2.7"}
    rc.dds_defaults(env)
    assert Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"]) == rc.DDS_PROFILE_LAN
    assert rc.rmw_range_for(env) == "LOCALHOST"
    env = {"FASTRTPS_DEFAULT_PROFILES_FILE": "/somewhere/mine.xml"}
    rc.dds_defaults(env)
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/somewhere/mine.xml"
    assert rc.rmw_range_for(env) == "LOCALHOST"           # the user's profile: rmw's own LOCALHOST mode


def test_env_sh_exports_the_profile():
    base = {k: v for k, v in os.environ.items() if k not in ("FASTRTPS_DEFAULT_PROFILES_FILE", "ROS_STATIC_PEERS")}
    for rng, want in (("LOCALHOST", rc.DDS_PROFILE), ("SUBNET", rc.DDS_PROFILE_LAN)):
        env = dict(base, ROS_AUTOMATIC_DISCOVERY_RANGE=rng)
        out = subprocess.run(["bash", "-c", "set -u; . scripts/env.sh; echo \"$FASTRTPS_DEFAULT_PROFILES_FILE\""],
                             cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        assert Path(out.stdout.strip()) == want


# ----------------------------------------------------------------------------- a real node
def _wait_sockets(pid: int, proc, timeout_s: float = 60.0) -> list:
    """The node's sockets once its participant exists (>= 3 UDP sockets, stable for 1 s)."""
    t0 = time.monotonic()
    last, since = None, time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        assert proc.poll() is None, f"the node exited ({proc.returncode})"
        socks = bound_sockets(pid)
        if socks != last:
            last, since = socks, time.monotonic()
        elif len(socks) >= 3 and time.monotonic() - since > 1.0:
            return socks
        time.sleep(0.2)
    raise AssertionError(f"the node's participant did not appear: {last}")


@pytest.mark.skipif(not Path("/proc/net/udp").exists(), reason="needs Linux /proc/net")
def test_node_sockets_are_bound_to_loopback_only(tmp_path):
    pytest.importorskip("rclpy")
    if not rc.workspace_built():
        pytest.skip("ros2_ws not built (make setup)")
    env = rc.project_env()
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)       # the project's default, as a user gets it
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    log = open(tmp_path / "timer.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "nrv_timers.ros.timer_node"], cwd=REPO, env=env,
                            stdout=log, stderr=subprocess.STDOUT)
    try:
        import rclpy
        from rclpy.context import Context
        from nrv_msgs.msg import TimerStatus
        socks = _wait_sockets(proc.pid, proc)
        assert not_loopback(socks) == [], f"non-loopback sockets of the timer node: {socks}"
        assert any(p == "udp" for p, _ip, _port in socks)
        # no shared-memory transport (docs/ros.md, "Faults": a peer killed holding a port's
        # interprocess lock could hold every writer to it up): no Fast DDS segment is mapped
        shm = [ln for ln in Path(f"/proc/{proc.pid}/maps").read_text().splitlines() if "/dev/shm/fastrtps" in ln]
        assert shm == [], f"the timer node maps Fast DDS shared memory: {shm[:2]}"
        # discovery over loopback: this process's participant (same helper) gets the latched status
        before = set(bound_sockets(os.getpid()))      # other tests' sockets in this process, if any
        ctx = Context()
        rc.rclpy_init(context=ctx)
        assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"   # given back after the init
        node = rclpy.create_node("dds_loopback_probe", context=ctx)
        got = []
        node.create_subscription(TimerStatus, rc.T_STATUS, got.append, rc.qos(rc.T_STATUS))
        from rclpy.executors import SingleThreadedExecutor
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        t0 = time.monotonic()
        while not got and time.monotonic() - t0 < 30:
            ex.spin_once(timeout_sec=0.2)
        mine = [s for s in bound_sockets(os.getpid()) if s not in before]
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
        assert got, "the timer's status did not arrive over loopback"
        assert not_loopback(mine) == [], f"non-loopback sockets of the test's participant: {mine}"
        assert not [ln for ln in Path("/proc/self/maps").read_text().splitlines() if "/dev/shm/fastrtps" in ln]
        assert not_loopback(bound_sockets(proc.pid)) == []
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()
