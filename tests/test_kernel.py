"""The compiled flight kernel (issue 11): accuracy against solve_ivp, the C_A rules against their
Python definitions, threads, the Python-only path, and a missing or broken cache."""
from __future__ import annotations

import os
import subprocess
import sys
import zlib
from pathlib import Path

import numba
import numpy as np
import pytest

from nrv_sim import kernel as K
from nrv_sim import units as u
from nrv_sim.batch import Flight
from nrv_sim.config import load_mission
from nrv_sim.flight import make_timer
from nrv_sim.history import BoundSelect, PhaseFraction, PiecewiseFraction, RideThreshold, Sin2Poly, Tabulated
from nrv_sim.kernel_rules import encode
from nrv_sim.reference import reference_deployment
from nrv_sim.hardware import HardwareModel

CASES = (("max", "min"), ("min", "max"), ("nominal", "nominal"), ("min", "min"), ("max", "max"))


@pytest.fixture(scope="module")
def m():
    return load_mission()


def _lanes(n, seed):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-30.0, -25.0, n), rng.uniform(2.3, 3.6, n), rng.uniform(6.0, 10.0, n),
            rng.integers(0, len(CASES), n))


def _fly(m, n, hist, g, ts, tc, rtol=1e-8, hardware=None, **kw):
    return Flight(m, n, timer=make_timer(m, n, t_sep_s=ts, t_cd_s=tc, hardware=hardware), history=hist,
                  gamma0_rad=np.radians(g), stop="chute", rtol=rtol, **kw).run()


def _python(h):
    """The same rule as a class the kernel has no encoding for (the kernel calls its Python code back)."""
    cls = type("Py" + type(h).__name__, (type(h),), {})
    obj = object.__new__(cls)
    obj.__dict__.update(h.__dict__)
    return obj


def test_kernel_matches_the_solve_ivp_reference_on_random_lanes(m):
    g, ts, tc, case = _lanes(24, seed=11)
    hist = BoundSelect([CASES[c][0] for c in case], [CASES[c][1] for c in case])
    fl = _fly(m, g.size, hist, g, ts, tc)
    assert not fl.python_rule
    for i in range(0, g.size, 4):
        r = reference_deployment(m, ca_before=CASES[case[i]][0], ca_after=CASES[case[i]][1],
                                 gamma0_rad=np.radians(g[i]), t_sep_s=ts[i], t_cd_s=tc[i], rtol=1e-10)
        assert abs(u.pa_to_psf(fl.ev_state["chute_deploy"]["q_pa"][i] - r["q_pa"])) < 0.1
        assert abs(fl.ev_t["armed"][i] - r["t_arm_s"]) < 20e-6


def _rules(n, rng, m):
    t_tab = np.array([0.0, 3.0, 6.0, 6.0, 9.0, 14.0, 30.0])
    return {
        "sin2": Sin2Poly(rng.uniform(-2, 2, (n, 3)) * [1, 0.5, 0.05], rng.uniform(-2, 2, (n, 2)) * [1, 0.3]),
        "piecewise": PiecewiseFraction(np.array([0.0, 4.0, 7.5, 9.0, 60.0]), rng.uniform(0, 1, (n, 4))),
        "tabulated_jumps": Tabulated(t_tab, [0.1, 0.9, 0.2, 0.8, 0.5, 0.0, 1.0], absolute=False),
        "tabulated_abs": Tabulated([0.0, 5.0, 12.0], [0.2, 0.5, 0.3], absolute=True),
        "phase": PhaseFraction(((rng.uniform(2, 6, (n, 1))), rng.uniform(0, 1, (n, 2))),
                               (np.sort(rng.uniform(0, 3, (n, 2)), axis=1), rng.uniform(0, 1, (n, 3))),
                               (rng.uniform(0, 4, (n, 1)), rng.uniform(0, 1, (n, 2)))),
        "ride": RideThreshold(armed=(rng.uniform(1.0, 2.5, (n, 1)), np.tile([0.0, 1.0], (n, 1))),
                              sep=((), np.ones((n, 1))), n=n),
    }


@pytest.mark.parametrize("name", ["sin2", "piecewise", "tabulated_jumps", "tabulated_abs", "phase", "ride"])
def test_compiled_rules_equal_their_python_definition(m, name):
    """The rule as data (compiled) against the rule's own numpy code (called back by the kernel):
    two implementations of the rule in one integrator."""
    n = 6
    rng = np.random.default_rng(zlib.crc32(name.encode()))      # str hash() is salted per process
    hist = _rules(n, rng, m)[name]
    g, ts, tc, _ = _lanes(n, seed=5)
    fk = _fly(m, n, hist, g, ts, tc, rtol=1e-10)
    fp = _fly(m, n, _python(hist), g, ts, tc, rtol=1e-10)
    assert not fk.python_rule and fp.python_rule
    qk, qp = (u.pa_to_psf(f.ev_state["chute_deploy"]["q_pa"]) for f in (fk, fp))
    assert np.all(np.isfinite(qk))
    np.testing.assert_allclose(qk, qp, atol=0.02, rtol=0)
    # event times within the arming tolerance (a rule that makes A_x cross 35 g at a
    # shallow slope turns last-digit state differences into microseconds)
    for ev in ("armed", "separation", "chute_deploy"):
        np.testing.assert_allclose(fk.ev_t[ev], fp.ev_t[ev], atol=20e-6, rtol=0)


def test_hardware_options_through_the_kernel(m):
    n = 4
    g, ts, tc, case = _lanes(n, seed=3)
    hist = BoundSelect([CASES[c][0] for c in case], [CASES[c][1] for c in case])
    hw = HardwareModel(threshold_offset_g=0.7, clock_drift_ppm=150.0, clock_tick_s=0.001, dwell_s=0.002)
    fk = _fly(m, n, hist, g, ts, tc, rtol=1e-10, hardware=hw)
    fp = _fly(m, n, _python(hist), g, ts, tc, rtol=1e-10, hardware=hw)
    np.testing.assert_allclose(fk.ev_t["armed"], fp.ev_t["armed"], atol=2e-6, rtol=0)
    np.testing.assert_allclose(u.pa_to_psf(fk.ev_state["chute_deploy"]["q_pa"]),
                               u.pa_to_psf(fp.ev_state["chute_deploy"]["q_pa"]), atol=0.02, rtol=0)
    # the deadlines are the timer's (tick and drift), exactly as it computed them
    np.testing.assert_array_equal(fk.ev_t["separation"], fk.timer.t_sep_fire_s)


def test_one_thread_equals_two_bit_for_bit(m):
    n = 48
    g, ts, tc, case = _lanes(n, seed=21)
    hist = BoundSelect([CASES[c][0] for c in case], [CASES[c][1] for c in case])
    out = []
    for threads in (1, 2, 1):
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        fl = _fly(m, n, hist, g, ts, tc)
        out.append((fl.ev_state["chute_deploy"]["q_pa"].copy(), fl.ev_t["armed"].copy(), fl.y.copy()))
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    for a, b in zip(out[0], out[1]):
        np.testing.assert_array_equal(a, b)
    # a lane's result does not depend on its batch: the lane flown alone
    one = _fly(m, 1, BoundSelect(*CASES[case[7]]), g[7:8], ts[7:8], tc[7:8])
    assert one.ev_state["chute_deploy"]["q_pa"][0] == out[0][0][7]


def test_a_python_only_rule_flies_on_the_slower_path(m):
    class Wobble(BoundSelect):
        """A user's own rule: C_A swings between the bounds with time."""

        def ca(self, t, lanes, separated, cmin, cnom, cmax):
            return cmin + (cmax - cmin) * 0.5 * (1 + np.sin(np.asarray(t) * 2.0))

    assert encode(Wobble("nominal", "nominal"), 1) is None
    fp = _fly(m, 1, Wobble("nominal", "nominal"), np.array([-27.5]), np.array([2.5]), np.array([8.14]))
    assert fp.python_rule
    # the same rule as data: sin^2(t + pi/4) = (1 + sin 2t) / 2
    fk = _fly(m, 1, Sin2Poly([[np.pi / 4, 1.0]], [[np.pi / 4, 1.0]]), np.array([-27.5]), np.array([2.5]),
              np.array([8.14]))
    assert not fk.python_rule
    assert abs(u.pa_to_psf(fp.ev_state["chute_deploy"]["q_pa"][0] - fk.ev_state["chute_deploy"]["q_pa"][0])) < 0.05


def test_a_python_rule_is_called_back_with_its_context_and_its_errors_surface(m):
    """The callback path: a context-aware rule sees the state and the timer of its lane (here it
    rides the g-switch level before arming, as RideThreshold does as data); a rule that raises
    stops the flight with its own exception, not a crash of the compiled code."""
    seen = []

    class Ride(RideThreshold):
        def ca(self, t, lanes, separated, cmin, cnom, cmax, ctx=None):
            seen.append((float(ctx.altitude_m[0]), float(ctx.watch_level_g[0]), float(ctx.threshold_g[0])))
            return super().ca(t, lanes, separated, cmin, cnom, cmax, ctx)

    kw = dict(armed=(np.array([[1.5]]), np.array([[0.0, 1.0]])), sep=((), np.ones((1, 1))), n=1)
    g, ts, tc = np.array([-27.5]), np.array([2.5]), np.array([8.14])
    fp = _fly(m, 1, Ride(**kw), g, ts, tc, rtol=1e-10)
    fk = _fly(m, 1, RideThreshold(**kw), g, ts, tc, rtol=1e-10)
    assert fp.python_rule and not fk.python_rule and len(seen) > 1000
    assert all(lvl == 35.0 and thr == 35.0 for _, lvl, thr in seen) and seen[0][0] == pytest.approx(30480.0)
    assert abs(fp.ev_t["armed"][0] - fk.ev_t["armed"][0]) < 20e-6
    assert abs(u.pa_to_psf(fp.ev_state["chute_deploy"]["q_pa"][0] - fk.ev_state["chute_deploy"]["q_pa"][0])) < 0.02

    class Broken(BoundSelect):
        def ca(self, t, lanes, separated, cmin, cnom, cmax):
            if np.any(np.asarray(t) > 5.0):
                raise ValueError("my rule cannot go past 5 s")
            return cnom

    with pytest.raises(ValueError, match="past 5 s"):
        _fly(m, 1, Broken("nominal", "nominal"), g, ts, tc)


_FLY = ("from nrv_sim.config import load_mission; from nrv_sim.flight import fly; "
        "r = fly(load_mission(), record=False, stop='chute'); print(r.summary['deployment']['q_psf'])")


def _fresh_process(env):
    return subprocess.run([sys.executable, "-c", _FLY], env=env, capture_output=True, text=True, timeout=600)


def test_missing_or_broken_cache_still_flies_and_says_so_once(m, tmp_path):
    """An empty cache directory: the process compiles, says so once on stderr, flies the same
    flight; a cache written from other sources of a kernel unit: the same (flushed, compiled once);
    garbage in the cache files: the same again (numba recompiles)."""
    ref = _fresh_process(dict(os.environ))
    assert ref.returncode == 0, ref.stderr
    assert "compiled the flight kernel" not in ref.stderr          # make warmed the project's cache
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    r = _fresh_process(env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == ref.stdout.strip()
    assert r.stderr.count("compiled the flight kernel") == 1, r.stderr
    # a unit's source changed (numba itself would only notice a change of the calling function's
    # own file): the fingerprint beside the cache differs, every unit's cache is flushed and the
    # process compiles again, once; the next process loads what it wrote
    (stamp,) = (tmp_path / "cache").rglob(K.STAMP_NAME)
    assert stamp.read_text().strip() == K.sources_fingerprint()
    stamp.write_text("0" * 64 + "\n")
    r3 = _fresh_process(env)
    assert r3.returncode == 0, r3.stderr
    assert r3.stdout.strip() == ref.stdout.strip()
    assert r3.stderr.count("compiled the flight kernel") == 1, r3.stderr
    assert stamp.read_text().strip() == K.sources_fingerprint()
    r4 = _fresh_process(env)
    assert r4.returncode == 0 and "compiled the flight kernel" not in r4.stderr, r4.stderr
    for f in (tmp_path / "cache").rglob("*.nbi"):
        f.write_bytes(b"not a numba index")
    r2 = _fresh_process(env)
    assert r2.returncode == 0, r2.stderr
    assert r2.stdout.strip() == ref.stdout.strip()


def test_no_writable_cache_anywhere_still_flies_and_says_so_once(tmp_path):
    """The kernel's sources where nothing can be written beside them (their __pycache__ a file),
    NUMBA_CACHE_DIR and the user cache directory unusable too: numba would refuse to compile a
    cache=True function at all; the kernel compiles uncached instead, says so once, and flies the
    same flight."""
    import shutil
    ref = _fresh_process(dict(os.environ))
    assert ref.returncode == 0, ref.stderr
    tree = tmp_path / "tree"
    pkg = Path(K.__file__).resolve().parent.parent
    shutil.copytree(pkg, tree / "nrv_sim", ignore=shutil.ignore_patterns("__pycache__"))
    (tree / "nrv_sim" / "kernel" / "__pycache__").write_text("")     # no cache beside the sources
    blocker = tmp_path / "blocker"
    blocker.write_text("")                                           # every other place: under a file
    env = dict(os.environ, PYTHONPATH=f"{tree}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
               NUMBA_CACHE_DIR=str(blocker / "numba"), XDG_CACHE_HOME=str(blocker / "xdg"), HOME=str(blocker))
    r = subprocess.run([sys.executable, "-c", "import nrv_sim.kernel as K; assert not K.CACHE_OK, K.__file__"],
                       env=env, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-c", "import nrv_sim; print(nrv_sim.__file__); " + _FLY], env=env,
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    where, q = r.stdout.strip().splitlines()
    assert where.startswith(str(tree)), where
    assert q == ref.stdout.strip()
    assert r.stderr.count("compiled the flight kernel") == 1, r.stderr
    assert "no place to cache it is writable" in r.stderr, r.stderr


def _flight_record(fl):
    """Everything a flight hands out, per lane (the timer's events per lane: their order across
    lanes follows the calls)."""
    per_lane = []
    for i in range(fl.n):
        per_lane.append((fl.events_of(i), [(e.t_s, e.kind, e.detail) for e in fl.timer.events if e.lane == i],
                         sorted(fl.rows[i]) if fl.record else None,
                         fl.output_table(i)["q_pa"].tolist() if fl.output_interp else None))
    arrays = [fl.y, fl.phase, fl.mass, fl.area, fl._max_ax, fl._max_ax_canopy, fl.max_q, fl._lane_steps]
    arrays += [fl.ev_t[k] for k in fl.ev_t] + [fl.ev_state[k][f] for k in fl.ev_state for f in fl.ev_state[k]]
    return per_lane, arrays


#: flights the kernel and the Python path must fly alike (also bench/flight_digest.py's configurations)
COMMIT_CASES = [
    ("chute", None, {}),
    ("separation", None, {}),
    ("touchdown", None, {"record": True, "output_dt_s": 0.1}),
    ("chute", HardwareModel(threshold_offset_g=0.7, clock_drift_ppm=150.0, clock_tick_s=0.001, dwell_s=0.002), {}),
    ("touchdown", HardwareModel(sample_rate_hz=1000.0, noise_sigma_g=0.5, seed=4, clock_tick_s=0.01),
     {"output_dt_s": 0.05, "output_interpolate": True}),
    # lanes the kernel arms itself (no dwell): a clock with drift and tick, a biased switch, a
    # rule that reads the arming and separation times, t_sep_s = 0 (the jettison at the arming)
    ("chute", HardwareModel(threshold_offset_g=-0.4, bias_g=0.3, clock_drift_ppm=-90.0, clock_tick_s=0.002),
     {"record": True, "rule": "phase"}),
    ("touchdown", HardwareModel(clock_tick_s=0.005), {"rule": "ride", "t_sep_zero": True, "output_dt_s": 0.2}),
    ("chute", None, {"t_sep_zero": True}),
]


@pytest.mark.parametrize("stop,hw,kw", COMMIT_CASES)
def test_committed_commands_in_the_kernel_equal_the_python_path_bit_for_bit(m, stop, hw, kw):
    """The kernel arming lanes at their located crossings (the timer's arming plan) and executing
    the timer's committed commands (the jettison, the chute command of a flight that ends there)
    gives the flight the Python path gives, bit for bit, and the timer arms and fires the same
    commands at the same times."""
    kw = dict(kw)
    rule, t_sep_zero = kw.pop("rule", None), kw.pop("t_sep_zero", False)
    n = 3 if stop == "touchdown" else 12
    g, ts, tc, case = _lanes(n, seed=5)
    if t_sep_zero:
        ts = np.zeros(n)
    hist = BoundSelect([CASES[c][0] for c in case], [CASES[c][1] for c in case])
    if rule:
        hist = _rules(n, np.random.default_rng(3), m)[rule]
    out = []
    for commit in (True, False):
        fl = Flight(m, n, timer=make_timer(m, n, t_sep_s=ts, t_cd_s=tc, hardware=hw), history=hist,
                    gamma0_rad=np.radians(g), stop=stop, **kw)
        fl.commit_commands = commit
        out.append(_flight_record(fl.run()))
    (la, aa), (lb, ab) = out
    assert la == lb
    for a, b in zip(aa, ab):
        np.testing.assert_array_equal(a, b)
    assert not np.isnan(fl.ev_t["separation"]).any()


def test_the_kernel_arms_with_the_timers_own_deadlines(m):
    """kernel.timing compiles nrv_timers.core.fire_times_s: the same deadlines bit for bit."""
    from nrv_sim.kernel import timing
    from nrv_timers.core import fire_times_s
    rng = np.random.default_rng(11)
    for _ in range(2000):
        args = (float(rng.uniform(0.0, 40.0)), 1.0 + float(rng.uniform(-500, 500)) * 1e-6,
                float(rng.choice([0.0, 1e-3, 0.01, 0.005])), float(rng.choice([0.0, 2.5, rng.uniform(0, 5)])),
                float(rng.uniform(0.1, 12.0)))
        assert timing.fire_times(*args) == fire_times_s(*args), args


@pytest.fixture
def kernel_calls(monkeypatch):
    """The compiled entry points the Flights of a test call, in order (``nrv_sim.kernel.call`` spied)."""
    calls = []
    real = K.call

    def spy(fn, *a):
        calls.append(fn)
        return real(fn, *a)
    import nrv_sim.batch as batch
    monkeypatch.setattr(batch.K, "call", spy)
    return calls


def test_a_flight_to_chute_deployment_is_one_kernel_call(m, kernel_calls):
    """The lanes the timer's arming plan covers arm in the kernel: a flight to the chute command
    goes back to Python once (with commit_commands off, also at the crossing, and more)."""
    calls = kernel_calls
    for commit in (True, False):
        calls.clear()
        fl = Flight(m, 4, timer=make_timer(m, 4), stop="chute")
        fl.commit_commands = commit
        fl.run()
        assert (calls.count(K.advance) == 1) == commit, (commit, calls)
        assert not np.isnan(fl.ev_t["chute_deploy"]).any()


def test_bound_rules_encode_each_lanes_codes():
    """A BoundSelect's lanes point into one block of the nine (before, after) code pairs: each lane
    reads its own two codes; lanes of a LaneBlocks share the block."""
    from nrv_sim.history import LaneBlocks
    rng = np.random.default_rng(7)
    b, a = rng.integers(0, 3, 50), rng.integers(0, 3, 50)
    kinds, offs, P = encode(BoundSelect(b, a), 50)
    assert (kinds == K.K_BOUNDS).all() and P.size == 18
    np.testing.assert_array_equal(P[offs], b)
    np.testing.assert_array_equal(P[offs + 1], a)
    kinds, offs, P = encode(LaneBlocks([BoundSelect(b[:20], a[:20]), BoundSelect("max", "min")], [20, 30]), 50)
    assert P.size == 18
    np.testing.assert_array_equal(P[offs], np.r_[b[:20], np.full(30, 2)])
    np.testing.assert_array_equal(P[offs + 1], np.r_[a[:20], np.zeros(30)])
    for bi in range(3):             # one lane (its codes judged as numbers): every pair
        for ai in range(3):
            kinds, offs, P = encode(BoundSelect([bi], [ai]), 1)
            assert kinds.tolist() == [K.K_BOUNDS] and P.size == 18
            assert (P[offs[0]], P[offs[0] + 1]) == (bi, ai)


def test_machine_speed_bench_runs_against_this_kernel():
    """bench/machine_speed.py (the machine's phase printed beside the kernel benches) calls the
    kernel's aux_at entry point with the Flight's own arrays: it must keep working when the
    kernel's signature changes, and give finite positive figures."""
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "bench" / "machine_speed.py"
    spec = importlib.util.spec_from_file_location("machine_speed", path)
    ms = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ms)
    r, p = ms.rhs_ns(lanes=2000, repeats=1), ms.python_ns(calls=2000, repeats=1)
    assert np.isfinite(r) and r > 0 and np.isfinite(p) and p > 0


#: sampled accelerometers whose quiet samples the kernel takes (kernel.sampling): (stop, hardware, lanes, Flight options)
SAMPLED_CASES = [
    ("chute", HardwareModel(sample_rate_hz=1000.0), 1, {}),
    ("chute", HardwareModel(sample_rate_hz=500.0, dwell_s=0.01, noise_sigma_g=0.8, bias_g=0.2, threshold_offset_g=-0.3,
                            clock_tick_s=0.001, seed=9), 3, {"record": True}),
    ("touchdown", HardwareModel(sample_rate_hz=200.0, noise_sigma_g=1.5, seed=2), 2,
     {"output_dt_s": 0.1, "output_interpolate": True, "rule": "phase"}),
]


@pytest.mark.parametrize("stop,hw,n,kw", SAMPLED_CASES)
def test_the_kernel_takes_the_quiet_samples_and_flies_as_the_python_path(m, kernel_calls, stop, hw, n, kw):
    """A sampled accelerometer's quiet samples are the kernel's (the sensor model as data): the
    flight is the one the Python path (every sample handed to the switch) gives, bit for bit, every
    lane's events, timer events, recorded steps, outputs and state; and it takes a handful of kernel
    calls instead of one per sample (noise-block refills, runs and the closing sample go back to the
    switch)."""
    kw = dict(kw)
    rule = kw.pop("rule", None)
    g, ts, tc, case = _lanes(n, seed=8)
    hist = BoundSelect([CASES[c][0] for c in case], [CASES[c][1] for c in case])
    if rule:
        hist = _rules(n, np.random.default_rng(3), m)[rule]
    calls = kernel_calls
    out, counts = [], []
    for commit in (True, False):
        calls.clear()
        fl = Flight(m, n, timer=make_timer(m, n, t_sep_s=ts, t_cd_s=tc, hardware=hw), history=hist,
                    gamma0_rad=np.radians(g), stop=stop, **kw)
        fl.commit_commands = commit
        out.append(_flight_record(fl.run()))
        counts.append(calls.count(K.advance) + calls.count(K.advance_serial))
        assert not np.isnan(fl.ev_t["armed"]).any()
        if fl.output_interp:            # every output instant, the start's too
            for i in range(n):
                ts_out = fl.output_table(i)["t_s"]
                assert ts_out[0] == 0.0 and np.allclose(np.diff(ts_out[:-1]), fl.output_dt)
    (la, aa), (lb, ab) = out
    assert la == lb
    for a, b in zip(aa, ab):
        np.testing.assert_array_equal(a, b)
    per_sample = float(np.nanmax(fl.ev_t["armed"])) * hw.sample_rate_hz
    assert counts[1] > 0.9 * per_sample and counts[0] < 0.05 * per_sample, (counts, per_sample)


def test_the_atmosphere_prefetch_is_a_hint_that_changes_no_value(m):
    """``tables.prefetch_stages`` (the rows a step's stages will read, asked for early) compiles,
    leaves every value alone and skips altitudes off the table (nan index, the last row, below
    the floor) without reading or faulting."""
    from numba import njit

    from nrv_sim.kernel.tables import atm_lookup, prefetch_stages

    fl = Flight(m, 1, stop="chute")
    atm, c = fl._katm, fl._kconst

    @njit
    def probe(hs, dhs, c, atm):
        out = np.empty((hs.size, 3))
        for j in range(hs.size):
            prefetch_stages(hs[j], dhs[j], c, atm)
            out[j, 0], out[j, 1], out[j, 2] = atm_lookup(hs[j], c, atm)
        return out

    top = float(c[K.C_ATM_TOP])
    hs = np.array([30480.0, 0.0, -500.0, top - 0.5, top, top + 10.0, 1e9, np.nan])
    dhs = np.array([-150.0, 1e6, -1e6, 10.0, 5.0, -1.0, 0.0, 1.0])
    before = atm.copy()
    got = probe(hs, dhs, c, atm)
    want = np.array([atm_lookup.py_func(h, c, atm) for h in hs])
    assert np.array_equal(got, want, equal_nan=True)
    assert np.array_equal(atm, before)


def test_a_lone_lane_steps_on_the_serial_entry_and_never_wakes_the_thread_pool(m, kernel_calls):
    """Two lanes or more step in parallel (``advance``); a lane alone in a call steps on
    ``advance_serial`` (faster for one lane, docs/kernel.md), the same flight bit for bit; and a
    process that flies only lone lanes never starts numba's thread pool (whose threads would spin
    after each parallel region and burn the core the simulator node's neighbours need)."""
    calls = kernel_calls
    fl1 = Flight(m, 1, timer=make_timer(m, 1), stop="chute").run()
    assert K.advance_serial in calls and K.advance not in calls, calls
    calls.clear()
    fl2 = Flight(m, 2, timer=make_timer(m, 2), stop="chute").run()
    assert K.advance in calls and K.advance_serial not in calls, calls
    assert fl1.ev_t["chute_deploy"][0] == fl2.ev_t["chute_deploy"][0]
    assert np.array_equal(fl1.y[:, 0], fl2.y[:, 1])
    code = ("import numpy as np; from numba.np.ufunc import parallel as P; from nrv_sim.config import load_mission; "
            "from nrv_sim.batch import Flight; from nrv_sim.flight import make_timer; m = load_mission(); "
            "[Flight(m, 1, timer=make_timer(m, 1), output_dt_s=0.5, output_interpolate=True).run() for _ in range(2)]; "
            "print(getattr(P, '_is_initialized', 'unknown'))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    started = r.stdout.strip().splitlines()[-1]
    if started == "unknown":
        pytest.skip("this numba does not say whether its thread pool started")
    assert started == "False", r.stdout


def test_a_compilation_is_said_once_per_process_whichever_entry_points_compiled(monkeypatch, capsys):
    """A process whose cache was stale compiles the entry point of a lone lane and later the one
    of a batch: ``_note_compilation`` says so once; an entry point loaded from the cache says
    nothing."""
    import types

    import nrv_sim.batch as batch
    monkeypatch.setattr(batch, "_COMPILE_SAID", False)
    monkeypatch.setattr(batch, "_COMPILE_NOTED", set())

    class Entry:            # a dispatcher's stats, as numba keeps them
        def __init__(self, misses):
            self.stats = types.SimpleNamespace(cache_misses={("sig",): misses})
    loaded, serial, parallel = Entry(0), Entry(1), Entry(1)
    batch._note_compilation(loaded, 0.1)
    assert capsys.readouterr().err == ""
    batch._note_compilation(serial, 60.0)
    batch._note_compilation(parallel, 40.0)
    err = capsys.readouterr().err
    assert err.count("compiled the flight kernel in this process") == 1, err
    assert "(60.0 s)" in err
    assert {loaded, serial, parallel} <= batch._COMPILE_NOTED


@pytest.mark.parametrize("n", [1, 3])
def test_a_command_reached_within_the_time_tolerance_before_its_deadline(m, n):
    """A step may end less than TIME_TOL_S before the timer's separation deadline (here at a
    rule's breakpoint 5e-13 s before it). The kernel then judges the command due and executes it
    there, as the Python path fires it there (everything due at <= t + 1e-12). The timer, told
    afterwards, stamps its event with the deadline: the same command, and the flight goes on. The
    design's optimiser met this in a batch of 24 lanes (issue 11, session 18): the check then
    wanted the two times equal to the last bit and stopped the run. One lane and three lanes take
    the two paths of the check (``_kernel_commands_one`` / ``_kernel_commands``)."""
    kw = dict(stop="chute", gamma0_rad=np.full(n, np.radians(-25.0)))
    probe = Flight(m, n, timer=make_timer(m, n, t_sep_s=3.0, t_cd_s=6.0),
                   history=PiecewiseFraction([0.0, 1e3], [[0.5]]), **kw)
    probe.run()
    deadline = float(probe.timer.t_sep_fire_s[0])
    bp = deadline - 5e-13
    assert deadline - bp <= K.TIME_TOL_S and bp < deadline
    fl = Flight(m, n, timer=make_timer(m, n, t_sep_s=3.0, t_cd_s=6.0),
                history=PiecewiseFraction([0.0, bp, 1e3], [[0.5, 0.5]]), **kw)
    fl.run()
    assert np.array_equal(fl.timer.t_sep_fire_s, probe.timer.t_sep_fire_s)     # the same arming
    assert np.array_equal(fl.ev_t["separation"], np.full(n, bp))               # executed at the step's end
    sep = [e for e in fl.timer_events if e.kind == "separation"]
    assert [e.t_s for e in sep] == [deadline] * n                              # the timer's own stamp
    assert np.all(fl.done) and np.isfinite(fl.ev_t["chute_deploy"]).all()
