"""How a node process stops (nrv_ros.common: install_stop_handlers, spin, teardown; docs/ros.md
"How a node stops"): SIGINT/SIGTERM end the spin in order from the main thread (no exception
raised wherever it happens to be), the node says goodbye on its heartbeat while its context is
still up, and exits 0; a shutdown that hangs dumps its stacks and exits 1 at the deadline.

Real processes over real DDS (this run's ROS_DOMAIN_ID, loopback)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


class HeartbeatWatch:
    """Every heartbeat frame_id of one node, taken in this test's own rclpy context."""

    def __init__(self, name: str):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Header
        from nrv_ros import common as rc
        self.ctx = rclpy.Context()
        rc.rclpy_init(context=self.ctx)
        self.node = rclpy.create_node(f"watch_{name}", context=self.ctx)
        self.frames: list[str] = []
        self.node.create_subscription(Header, rc.T_HEARTBEAT + name, lambda m: self.frames.append(m.frame_id),
                                      rc.qos_heartbeat())
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.stop = False
        self.th = threading.Thread(target=self._spin, daemon=True)
        self.th.start()

    def _spin(self):
        while not self.stop and self.ctx.ok():
            self.ex.spin_once(timeout_sec=0.05)

    def wait(self, pred, timeout_s: float) -> bool:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            if any(pred(f) for f in list(self.frames)):
                return True
            time.sleep(0.02)
        return False

    def close(self):
        import rclpy
        self.stop = True
        self.th.join(timeout=5)
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


NODES = {
    "timers": [sys.executable, "-m", "nrv_timers.ros.timer_node"],
    "design": [sys.executable, "-m", "nrv_design.ros.design_node", "--no-check"],
}


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("name", sorted(NODES))
def test_a_signal_stops_the_node_in_order_with_its_goodbye(name, sig):
    """The node beats; on the signal it exits 0 without a traceback, and its heartbeat's goodbye
    ('exit') is sent: its context was still up when it said goodbye (rclpy's own handlers shut the
    context down from their thread first, so the goodbye was lost, and raised KeyboardInterrupt
    wherever the main thread was)."""
    watch = HeartbeatWatch(name)
    p = subprocess.Popen(NODES[name], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert watch.wait(lambda f: f.startswith(f"{name}#"), 60), "no heartbeat from the node"
        p.send_signal(sig)
        out, err = p.communicate(timeout=30)
        assert p.returncode == 0, err[-3000:]
        assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-3000:]
        assert watch.wait(lambda f: "exit" in f.split(), 5), watch.frames[-5:]
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
        watch.close()



def test_the_goodbye_arrives_in_every_one_of_several_stops():
    """Six stops of the timer node in a row, each right after its first beat: every goodbye
    arrives. A node destroyed at once after its goodbye lost it in 2-4 of 15 stops (a watcher's
    reader drops the samples of a writer that goes away before they were taken; session 18, one
    CI failure of the test above); the goodbye now lingers ``GOODBYE_LINGER_S`` first."""
    for k in range(6):
        watch = HeartbeatWatch("timers")
        p = subprocess.Popen(NODES["timers"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert watch.wait(lambda f: f.startswith("timers#"), 60), "no heartbeat from the node"
            p.send_signal(signal.SIGINT if k % 2 == 0 else signal.SIGTERM)
            out, err = p.communicate(timeout=30)
            assert p.returncode == 0, err[-3000:]
            assert watch.wait(lambda f: "exit" in f.split(), 5), (k, watch.frames[-5:])
        finally:
            if p.poll() is None:
                p.kill()
                p.communicate()
            watch.close()


SCRIPT = textwrap.dedent("""
    import sys, time
    from nrv_ros import common as rc
    from rclpy.signals import SignalHandlerOptions
    rc.install_stop_handlers()
    rc.rclpy_init(signal_handler_options=SignalHandlerOptions.NO)
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    node = rclpy.create_node("stop_probe")          # no timer, no subscription: nothing else wakes it
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    print("spinning", flush=True)
    rc.spin(ex, node)
    print(f"spin ended signum={rc.STOP.signum} context_ok={rclpy.ok()}", flush=True)
    if sys.argv[1] == "hang":
        def teardown_that_hangs():
            time.sleep(3600)
        teardown_that_hangs()
    rc.teardown(node, ex)
    print("teardown done", flush=True)
""")


def _probe(mode: str) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", SCRIPT, mode], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.stdout.readline().strip() == "spinning", p.stderr.read() if p.poll() is not None else ""
    return p


def test_a_signal_wakes_an_executor_blocked_in_rcl_wait():
    """A node with nothing that would wake its executor (no timer, no message) still stops on
    SIGINT: the signal's byte in Python's wakeup fd wakes our relay thread, which wakes the spin;
    the context is still up when the spin ends (the node shuts it down itself)."""
    p = _probe("clean")
    try:
        time.sleep(0.5)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 0, err
    assert f"spin ended signum={int(signal.SIGINT)} context_ok=True" in out and "teardown done" in out, (out, err)
    assert "Traceback" not in err


def test_a_shutdown_that_hangs_dumps_its_stacks_and_exits_at_the_deadline():
    """From the first signal, a process still alive SHUTDOWN_DEADLINE_S later writes every
    thread's stack to stderr and exits 1 (instead of waiting for a launcher's SIGKILL); a second
    signal in the meantime changes nothing."""
    from nrv_ros.common import SHUTDOWN_DEADLINE_S
    p = _probe("hang")
    try:
        p.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        time.sleep(0.5)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=SHUTDOWN_DEADLINE_S + 30)
        took = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 1, (p.returncode, err[-2000:])
    assert "spin ended signum=15" in out and "teardown done" not in out
    assert "Timeout" in err and "teardown_that_hangs" in err, err[-3000:]
    assert took >= SHUTDOWN_DEADLINE_S - 0.5


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_interrupts_the_design_nodes_optimisation_at_once(tmp_path, sig):
    """The design node's work before its spin (here --optimize: the optimiser, a child process,
    minutes) is interrupted at once by SIGINT/SIGTERM: exit 0, no traceback, the optimiser gone,
    no design file written (it would be written only by a finished optimisation)."""
    out = tmp_path / "design.json"
    p = subprocess.Popen([sys.executable, "-m", "nrv_design.ros.design_node", "--optimize", "--optimize-out", str(out)],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    kids = []
    try:
        t_end = time.monotonic() + 60
        while time.monotonic() < t_end and not kids and p.poll() is None:
            kids = _children(p.pid)
            time.sleep(0.05)
        assert kids, "the optimiser was not started"
        time.sleep(0.5)
        p.send_signal(sig)
        _out, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 0, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    t_end = time.monotonic() + 10
    while time.monotonic() < t_end and any(Path(f"/proc/{k}").exists() for k in kids):
        time.sleep(0.05)
    assert not any(Path(f"/proc/{k}").exists() for k in kids), "the optimiser outlived the node"
    assert not out.exists()
