"""A lone lane's number paths (issue 11, session 15): the Flight, the staging and the timer bank
judge a one-lane flight in Python numbers instead of one-element arrays. Each path must give what
the array path gives that lane, bit for bit; and every array a Flight hands the compiled kernel
keeps one compiled signature per entry point (a view of the wrong layout would compile another).
The whole flights are compared too: bench/flight_digest.py (61 configurations, 1, 3 and 12 lanes)
and tests/test_kernel.py's lane-alone comparisons."""
from __future__ import annotations

import itertools
import math
import subprocess
import sys

import numpy as np
import pytest

from nrv_sim.batch import Flight
from nrv_sim.config import load_mission
from nrv_sim.flight import make_timer
from nrv_sim.history import BoundSelect
from nrv_sim.kernel_rules import _BOUND_PAIRS, _Blocks, _encode_one, encode
from nrv_sim.staging import Stages, fmin
from nrv_timers.core import HardwareModel, TimerSettings
from nrv_timers.onboard import TimerBank

SPECIAL = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1.0, -1.0, 1e300, 5e-324, 2.5)
HARDWARE = (HardwareModel(), HardwareModel(clock_drift_ppm=120.0, clock_tick_s=1e-3), HardwareModel(dwell_s=0.01),
            HardwareModel(sample_rate_hz=500.0), HardwareModel(threshold_offset_g=-1.5, bias_g=0.3))


@pytest.fixture(scope="module")
def m():
    return load_mission()


def _bits(x) -> bytes:
    return np.float64(x).tobytes()


def test_fmin_is_numpys_minimum_of_two_numbers_bit_for_bit():
    for a, b in itertools.product(SPECIAL, SPECIAL):
        want = np.minimum(np.float64(a), np.float64(b))
        got = fmin(a, b)
        if math.isnan(want):
            assert math.isnan(got), (a, b)
        else:
            assert _bits(got) == _bits(want), (a, b, got, want)


def test_a_lone_lanes_stop_time_is_the_array_paths(m):
    """``Flight._external_stop`` of one lane (numbers) against the same lane in a flight of two
    (arrays), over time-event and interpolated outputs, canopy schedules, the timer's next time and
    committed commands, with infinities and nans among them."""
    rng = np.random.default_rng(7)
    pool = (math.inf, math.nan, 0.0, 12.5, 30.0, 1e300)
    for trial in range(300):
        kw = [{}, {"output_dt_s": 0.25}, {"output_dt_s": 0.25, "output_interpolate": True}][trial % 3]
        f1 = Flight(m, 1, timer=make_timer(m, 1), stop="touchdown", **kw)
        f2 = Flight(m, 2, timer=make_timer(m, 2), stop="touchdown", **kw)
        vals = {"t_out": rng.choice(pool), "_cmd_sep": rng.choice(pool), "_cmd_cd": rng.choice(pool)}
        sched = rng.choice(pool, size=4)
        timer_next = None if trial % 2 else np.array([rng.choice(pool)] * 2)
        for fl in (f1, f2):
            for k, v in vals.items():
                getattr(fl, k)[:] = v
            fl.stages._sched_block[:] = sched[:, None]
            fl.commit_commands = bool(trial % 5)
        got = f1._external_stop(None if timer_next is None else timer_next[:1]).copy()
        want = f2._external_stop(timer_next).copy()
        assert _bits(got[0]) == _bits(want[0]) or (math.isnan(got[0]) and math.isnan(want[0])), (trial, vals, sched)
        assert _bits(f1.stages.next_time_one()) == _bits(f2.stages._sched_block.min(axis=0)[0]) or math.isnan(
            f1.stages.next_time_one())


def test_a_lone_lanes_staging_and_rule_encoding_are_the_array_paths(m):
    s1, s2 = Stages(m, 1, 1.0), Stages(m, 2, np.array([1.0, 0.9]))
    for name in ("phase", "m_full", "m_nose", "mass", "area", "t_dls", "t_dfill", "t_mls", "t_mfill", "fill_step",
                 "_sched_block"):
        a, b = getattr(s1, name), getattr(s2, name)
        assert a.dtype == b.dtype and a.flags.c_contiguous and a.flags.writeable, name
        assert np.array_equal(a[..., 0], b[..., 0]), name
    assert Stages(m, 1, 2).mass[0] == Stages(m, 1, np.array([2.0])).mass[0]
    for before, after in itertools.product(("min", "nominal", "max"), repeat=2):
        h = BoundSelect(before, after)
        kinds, offs, P = encode(h, 1)
        blocks = _Blocks()
        k2, o2 = _encode_one(h, 1, blocks)
        assert np.array_equal(kinds, k2) and np.array_equal(offs, o2) and np.array_equal(P, blocks.array())
        assert P is not _BOUND_PAIRS and kinds.flags.writeable


def _bank_arrays(bank, lane):
    t, s = bank.timer, bank.switch
    out = {k: v[..., lane].copy() for k, v in vars(t).items() if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[-1] == bank.n}
    out.update({"sw" + k: v[..., lane].copy() for k, v in vars(s).items()
                if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[-1] == bank.n})
    out["next"] = bank.next_time_s()[lane]
    out["watch"] = np.array([x[lane] for x in bank.watch_level_g()])
    return out


@pytest.mark.parametrize("hw", HARDWARE, ids=lambda h: repr(h)[:40])
def test_a_bank_of_one_lane_is_a_lane_of_a_bigger_bank(hw):
    """A TimerBank of one lane (its column built from numbers, its arming and closing as numbers)
    against lane 0 of a bank of two with another lane beside it, called for both lanes (its array
    paths): every state array, the next time, the watch level and the arming plan, fresh and after
    the same crossing (or sample) and deadlines; the events the same."""
    s = TimerSettings(35.0, 2.5, 8.0, "d1")
    other = TimerSettings(30.0, 1.0, 5.0, "d2")
    b1 = TimerBank(1, [s], hw)
    b2 = TimerBank(2, [s, other], [hw, HardwareModel(clock_tick_s=1e-2)])
    assert b1.sampled_any == bool(hw.sample_rate_hz > 0)
    for stage in range(3):
        a1, a2 = _bank_arrays(b1, 0), _bank_arrays(b2, 0)
        assert a1.keys() == a2.keys()
        for k in a1:
            assert np.array_equal(a1[k], a2[k], equal_nan=True), (stage, k, a1[k], a2[k])
        p1, p2 = b1.arming_plan(), b2.arming_plan()
        assert p1[0].dtype == p2[0].dtype and bool(p1[0][0]) == bool(p2[0][0])
        assert np.array_equal(p1[1][:, 0], p2[1][:, 0])
        both = np.array([0, 1])     # the bigger bank called for both lanes: its array paths
        if stage == 0 and not hw.sample_rate_hz:
            e1 = b1.on_crossing_until(np.array([0]), np.array([30.0]), np.ones(1), np.array([45.0]))
            e2 = b2.on_crossing_until(both, np.array([30.0, 30.0]), np.ones(2), np.array([45.0, 45.0]))
        else:
            t = 30.0 if stage == 0 else 45.0 + 10 * stage
            e1, e2 = b1.on_time(0, t, 40.0), b2.on_time(both, t, np.array([40.0, 40.0]))
        assert e1 == [e for e in e2 if e.lane == 0], (stage, e1, e2)
    assert b1.events == [e for e in b2.events if e.lane == 0]


def test_every_array_a_flight_hands_the_kernel_keeps_one_signature_per_entry_point():
    """Lone lanes and batches of several kinds in a fresh process: each compiled entry point was
    called with arrays of one layout and type only (a view of another layout, a read-only copy
    or another integer type would have compiled a second signature)."""
    code = r"""
import numpy as np
from nrv_sim import kernel as K
from nrv_sim.batch import Flight
from nrv_sim.config import load_mission
from nrv_sim.flight import make_timer
from nrv_sim.history import BoundSelect
from nrv_timers.core import HardwareModel
m = load_mission()
for n in (1, 3):
    for hw, kw in ((None, {}), (HardwareModel(dwell_s=0.01), {"record": True}), (HardwareModel(sample_rate_hz=500.0), {}),
                   (None, {"output_dt_s": 0.5}), (None, {"output_dt_s": 0.5, "output_interpolate": True})):
        fl = Flight(m, n, timer=make_timer(m, n, hardware=hw), history=BoundSelect("max", "min"), stop="touchdown", **kw)
        fl.run()
        fl.rhs(np.full(n, 1.0), fl.y.copy(), np.arange(n))
for d in K.dispatchers():
    print(d.__module__ + "." + d.__name__, len(d.signatures))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    counts = dict(line.split() for line in r.stdout.split("\n") if line.strip())
    assert counts, r.stdout
    for name, k in counts.items():
        assert int(k) <= 1, (name, r.stdout)
    for entry in ("advance_serial", "advance", "aux_at"):
        assert int(counts["nrv_sim.kernel.lane." + entry]) == 1, counts
