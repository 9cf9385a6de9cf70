"""The compiled flight kernel (issue 11): trajectories/s by batch size and threads, ns per
right-hand-side evaluation, compile and cached-start times, one trajectory to touchdown with
100 Hz output, accuracy against solve_ivp DOP853, and the Python-rule path (the kernel calling a
rule's Python code back) side by side.

100 kft to chute deployment, exact events, the lanes of bench_flight (entry angle, timers and
the C_A case differ per lane). Prints figures; asserts nothing about time (shared, noisy
machines). ``--quick`` for a short run.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from nrv_sim import units as u
from nrv_sim.batch import Flight
from nrv_sim.config import load_mission
from nrv_sim.flight import fly, make_timer
from nrv_sim.history import BoundSelect
from nrv_sim.reference import reference_deployment
from nrv_sim.hardware import HardwareModel

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_flight import CASES, lanes  # noqa: E402
from machine_speed import line as machine_line  # noqa: E402


class PythonOnly(BoundSelect):
    """The same rule as BoundSelect, as a Python class the kernel has no encoding for: the kernel
    calls it back per evaluation (the side-by-side comparison)."""


def batch(m, n, rtol, python=False, seed=1):
    g, ts, tc, case = lanes(n, seed)
    cls = PythonOnly if python else BoundSelect
    hist = cls([CASES[c][0] for c in case], [CASES[c][1] for c in case])
    t0 = time.perf_counter()
    fl = Flight(m, n, timer=make_timer(m, n, t_sep_s=ts, t_cd_s=tc), history=hist,
                gamma0_rad=np.radians(g), stop="chute", rtol=rtol)
    t1 = time.perf_counter()
    fl.run()
    t2 = time.perf_counter()
    return fl, t2 - t0, t2 - t1


def start_times():
    """(cold compile s, cached start s): a fresh process flying one trajectory, first with an
    empty numba cache directory, then again with it."""
    code = ("import time; t=time.perf_counter(); from nrv_sim.config import load_mission; "
            "from nrv_sim.flight import fly; m=load_mission(); t1=time.perf_counter(); "
            "fly(m, record=False, stop='chute'); print(time.perf_counter()-t1)")
    out = []
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d)
        for _ in range(2):
            r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
            out.append(float(r.stdout.strip().splitlines()[-1]))
    # the project's own cache (warmed by make): the start a user sees
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    out.append(float(r.stdout.strip().splitlines()[-1]))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=int, nargs="*", default=[1, 10, 100, 1000, 10000])
    ap.add_argument("--rtol", type=float, default=1e-8)
    ap.add_argument("--python-sizes", type=int, nargs="*", default=[1, 10, 100])
    ap.add_argument("--ref-sample", type=int, default=12)
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    if a.quick:
        a.sizes, a.python_sizes, a.ref_sample = [1, 10, 100, 1000], [1, 10], 4
    m = load_mission()
    batch(m, 4, a.rtol)                       # load the compiled kernel
    print(f"compiled kernel: numba {numba.__version__}, {numba.config.NUMBA_NUM_THREADS} threads available; "
          f"rtol {a.rtol:g}; 100 kft -> chute deployment, exact events")
    cold, cached_tmp, cached = start_times()
    print(f"start in a fresh process, first flight: empty cache {cold:.2f} s (compilation), "
          f"cached {cached_tmp:.2f} s; with the project's cache {cached:.2f} s")
    print(machine_line())
    print("traj/s: the median of 5 blocks (the blocks' range beside it; this VM's wall clock is noisy)")
    print(f"{'lanes':>7} {'threads':>7} {'traj/s':>9} {'range':>13} {'run only':>9} {'ms/traj':>8} {'ns/rhs':>7} "
          f"{'rhs/traj':>8} {'kernel ms/traj':>14}")
    for n in a.sizes:
        for th in (1, 2):
            numba.set_num_threads(min(th, numba.config.NUMBA_NUM_THREADS))
            reps = max(1, min(200, 2000 // n))
            rates, tot, run, ks = [], 0.0, 0.0, 0.0
            for b in range(5):
                bt = 0.0
                for r in range(reps):
                    fl, dt, dr = batch(m, n, a.rtol, seed=1 + r + b * reps)
                    bt += dt
                    run += dr
                    ks += fl.kernel_s
                tot += bt
                rates.append(n * reps / bt)
            nrhs = int(fl._lane_rhs.sum())
            k = 5 * reps
            med = float(np.median(rates))
            print(f"{n:>7} {th:>7} {med:>9.0f} {f'{min(rates):.0f}-{max(rates):.0f}':>13} {n * k / run:>9.0f} "
                  f"{1e3 / med:>8.3f} {1e9 * (run / k) * th / nrhs:>7.0f} {nrhs / n:>8.0f} {1e3 * ks / (n * k):>14.3f}")
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    # the step sequence: steps ending at the aero tables' strong kinks (Flight.kink_min), side by
    # side with every row and with none (right-hand sides per trajectory are machine-independent)
    n = min(1000, a.sizes[-1])
    row = []
    for label, ks, km in (("none", False, 0.0), ("every row", True, 0.0), (f"strength >= {Flight.kink_min:g}", True, Flight.kink_min)):
        saved = Flight.kink_steps, Flight.kink_min
        Flight.kink_steps, Flight.kink_min = ks, km
        fl, dt, dr = batch(m, n, a.rtol)
        Flight.kink_steps, Flight.kink_min = saved
        row.append(f"{label}: {fl._lane_rhs.sum() / n:.0f} rhs/traj, {n / dr:.0f} traj/s")
    print(f"steps ending at the aero tables' kinks ({n} lanes): " + "; ".join(row))
    print("the Python-rule path (a rule without a kernel encoding, called back per evaluation), same lanes:")
    for n in a.python_sizes:
        fl, dt, dr = batch(m, n, a.rtol, python=True)
        print(f"{n:>7} {'-':>7} {n / dt:>9.1f} {n / dr:>9.1f} {1e3 * dt / n:>8.3f}")
    # one trajectory to touchdown, 100 Hz interpolated output: as arrays, and through a callback
    t0 = time.perf_counter()
    for _ in range(20):
        fl = Flight(m, 1, timer=make_timer(m, 1), history=BoundSelect("nominal", "nominal"), output_dt_s=0.01,
                    output_interpolate=True).run()
    dt = (time.perf_counter() - t0) / 20
    print(f"one trajectory to touchdown ({fl.t[0]:.1f} s) with 100 Hz output ({fl.output_table()['t_s'].size} "
          f"states as arrays): {1e3 * dt:.2f} ms (goal < 20 ms)")
    outs = []
    t0 = time.perf_counter()
    for _ in range(5):
        fl = Flight(m, 1, timer=make_timer(m, 1), history=BoundSelect("nominal", "nominal"), output_dt_s=0.01,
                    output_interpolate=True, on_output=lambda lanes_, t, aux: outs.append(t[0])).run()
    dt = (time.perf_counter() - t0) / 5
    print(f"  the same with a Python callback per state (the simulator node's path): {1e3 * dt:.1f} ms")
    # a sampled accelerometer (1 kHz, noisy, the hardware-realism case): the quiet samples taken in
    # the kernel (the sensor model as data) against every sample handed to the switch in Python
    hw = HardwareModel(sample_rate_hz=1000.0, noise_sigma_g=0.5, seed=1)
    row = []
    for commit in (True, False):
        reps = 20 if commit else 2
        t0 = time.perf_counter()
        for r in range(reps):
            fl = Flight(m, 1, timer=make_timer(m, 1, hardware=hw), history=BoundSelect("nominal", "nominal"), stop="chute")
            fl.commit_commands = commit
            fl.run()
        row.append((time.perf_counter() - t0) / reps)
    print(f"one trajectory to chute deployment with a sampled 1 kHz noisy accelerometer ({fl.ev_t['armed'][0] * 1e3:.0f} "
          f"samples to the arming): {1e3 * row[0]:.2f} ms with the quiet samples taken in the kernel, "
          f"{1e3 * row[1]:.0f} ms with every sample handed to the switch in Python (Flight.commit_commands = False)")
    t0 = time.perf_counter()
    for _ in range(5):
        fly(m)
    print(f"nrv_sim.flight.fly (to touchdown, recorded steps, summary): {1e3 * (time.perf_counter() - t0) / 5:.1f} ms")
    # accuracy
    n = a.sizes[-1]
    fl, _, _ = batch(m, n, a.rtol)
    g, ts, tc, case = lanes(n)
    k = min(a.ref_sample, n)
    dq, darm, tref = [], [], 0.0
    for i in range(k):
        t0 = time.perf_counter()
        r = reference_deployment(m, ca_before=CASES[case[i]][0], ca_after=CASES[case[i]][1],
                                 gamma0_rad=np.radians(g[i]), t_sep_s=ts[i], t_cd_s=tc[i], rtol=1e-10)
        tref += time.perf_counter() - t0
        dq.append(u.pa_to_psf(fl.ev_state["chute_deploy"]["q_pa"][i] - r["q_pa"]))
        darm.append(fl.ev_t["armed"][i] - r["t_arm_s"])
    dq, darm = np.abs(dq), np.abs(darm)
    print(f"vs solve_ivp DOP853 rtol 1e-10 ({k} lanes, {k / tref:.1f} traj/s): q at deployment max |dq| "
          f"{dq.max():.4f} psf (goal < 0.1), arming max |dt| {darm.max() * 1e6:.3f} us (goal < 20)")
    kk = min(n, 100)
    fl, _, _ = batch(m, kk, a.rtol)
    pf, _, _ = batch(m, kk, a.rtol, python=True)
    dqp = np.abs(u.pa_to_psf(fl.ev_state["chute_deploy"]["q_pa"][:kk] - pf.ev_state["chute_deploy"]["q_pa"]))
    dap = np.abs(fl.ev_t["armed"][:kk] - pf.ev_t["armed"])
    print(f"rule as data vs the same rule in Python ({kk} lanes): max |dq| {dqp.max():.4f} psf, "
          f"max |d t_arm| {dap.max() * 1e6:.3f} us")


if __name__ == "__main__":
    main()
