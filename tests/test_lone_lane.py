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
from nrv_sim.hardware import HardwareModel
from nrv_sim.onboard import TimerBank
from nrv_timers.core import TimerSettings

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
from nrv_sim.hardware import HardwareModel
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


# ---------------------------------------------------------------- session 17: what a lone flight reuses


def _fresh_kconst(m, **kw):
    """A flight's constants vector computed with the cache empty (the way every flight did before)."""
    from nrv_sim import batch as B
    B._KCONST.clear()
    return Flight(m, 1, timer=make_timer(m, 1), **kw)._kconst.copy()


def test_the_cached_constants_vector_follows_everything_it_is_made_of(m, monkeypatch):
    """``Flight._setup_kernel`` copies the constants vector of an earlier flight made of the same
    numbers: each setting that enters it (tolerance, stop, outputs, recording, gravity, the class
    settings of the kink steps and the atmosphere floor, another mission) gives its own, equal to
    the one computed afresh, in any order of flights."""
    from dataclasses import replace
    m2 = replace(m, integration=replace(m.integration, atol_altitude_m=m.integration.atol_altitude_m * 2))
    cases = [{}, {"rtol": 1e-6}, {"stop": "chute"}, {"stop": "separation"}, {"record": True}, {"output_dt_s": 0.5},
             {"output_dt_s": 0.5, "output_interpolate": True}, {"gravity_mps2": 0.0}, {"max_step_s": 0.5}]
    want = [_fresh_kconst(m, **kw) for kw in cases]
    assert len({w.tobytes() for w in want}) == len(cases)       # every setting shows in the vector
    for order in (cases, cases[::-1]):
        for kw in order:
            got = Flight(m, 1, timer=make_timer(m, 1), **kw)._kconst
            assert np.array_equal(got, want[cases.index(kw)]), kw
    other = Flight(m2, 1, timer=make_timer(m2, 1))._kconst
    assert not np.array_equal(other, want[0]) and np.array_equal(other, _fresh_kconst(m2))
    for attr, value in (("kink_min", 1e-3), ("kink_steps", False), ("atm_floor", -3000.0)):
        with monkeypatch.context() as mp:
            mp.setattr(Flight, attr, value)
            got = Flight(m, 1, timer=make_timer(m, 1))._kconst
            assert not np.array_equal(got, want[0]) and np.array_equal(got, _fresh_kconst(m)), attr
    fl = Flight(m, 1, timer=make_timer(m, 1))
    fl._kconst[0] = -1.0                                       # a flight's copy is its own
    assert np.array_equal(Flight(m, 1, timer=make_timer(m, 1))._kconst, want[0])


def test_validate_settings_at_once_refuses_what_the_checks_refuse():
    """The lone lane's settings judged at once (three floats inside limits that passed) accept
    exactly what the field-by-field checks accept, and every refusal keeps their words."""
    from nrv_timers.core import SettingsError, SettingsLimits, validate_settings
    ok = [(35.0, 2.5, 8.14), (5.0, 0.0, 0.001), (100.0, 60.0, 300.0), (35, 2, 8), (np.float64(35.0), 2.5, 8.0)]
    for th, ts, tc in ok:
        assert validate_settings(TimerSettings(th, ts, tc)) is None
    bad = [((math.nan, 2.5, 8.0), "threshold_g", "not finite"), ((0.0, 2.5, 8.0), "threshold_g", "must be > 0"),
           ((200.0, 2.5, 8.0), "threshold_g", "out of range"), ((35.0, -1.0, 8.0), "t_sep_s", "must be >= 0"),
           ((35.0, 2.5, 0.0), "t_cd_s", "must be > 0"), ((35.0, 2.5, 400.0), "t_cd_s", "out of range"),
           ((35.0, math.inf, 8.0), "t_sep_s", "not finite"), ((35.0, 2.5, True), "t_cd_s", "not a number")]
    seen = SettingsLimits()
    assert validate_settings(TimerSettings(35.0, 2.5, 8.0), seen) is None      # now remembered as passed
    for limits in (seen, SettingsLimits()):      # limits seen before (the settings judged at once), and new ones
        for (th, ts, tc), field, words in bad:
            with pytest.raises(SettingsError) as e:
                validate_settings(TimerSettings(th, ts, tc), limits)
            assert e.value.field == field and words in e.value.reason, (th, ts, tc, e.value)
        with pytest.raises(SettingsError) as e:
            validate_settings(TimerSettings(35.0, 2.5, 8.0, 5), limits)
        assert e.value.field == "design_id"


def test_make_timer_of_one_lane_is_the_general_one(m):
    """``make_timer`` of one lane (its numbers read at once) builds the bank the general path
    builds, refuses what it refuses (a bool or a non-integer lane count), and takes arrays and
    numbers alike."""
    b1 = make_timer(m, 1, t_sep_s=np.array([2.25]), t_cd_s=7.5, threshold_g=np.array([30]))
    assert b1.settings(0) == TimerSettings(30.0, 2.25, 7.5, "")
    assert type(b1.settings(0).threshold_g) is float
    b2 = make_timer(m, 2, t_sep_s=np.array([2.25, 2.25]), t_cd_s=7.5, threshold_g=30)
    assert b1.settings(0) == b2.settings(0)
    for bad in (True, 1.0, 0):
        with pytest.raises((ValueError, TypeError)):
            make_timer(m, bad)


def test_a_flights_tables_are_made_when_first_asked_for(m):
    """``Flight.ev_t`` and the canopy schedule (``Stages.sched``, ``Flight.sched``): one dict per
    flight, made at the first question, rows of the flight's blocks (a write shows in both), and a
    caller's own event kept in it (the simulator node's fault); a caller's own attribute on a
    Flight (its slots keep a ``__dict__``)."""
    fl = Flight(m, 1, timer=make_timer(m, 1), stop="chute")
    fl.run()
    ev = fl.ev_t
    assert ev is fl.ev_t and tuple(ev) == ("start", "armed", "peak_q", "separation", "chute_deploy",
                                           "drogue_line_stretch", "drogue_full_open", "main_line_stretch",
                                           "main_full_open", "touchdown", "timeout")
    assert np.isfinite(ev["chute_deploy"][0]) and np.shares_memory(ev["armed"], fl._fblk)
    ev["fault"] = np.full(1, 3.0)
    assert fl.ev_t["fault"][0] == 3.0
    assert fl.sched is fl.stages.sched and tuple(fl.sched) == ("drogue_line_stretch", "drogue_full_open",
                                                               "main_line_stretch", "main_full_open")
    fl.sched["drogue_full_open"][0] = 99.0
    assert fl.stages.next_time_one() == min(99.0, float(fl.sched["drogue_line_stretch"][0]))
    fl.commit_commands = False
    assert fl.commit_commands is False and Flight.commit_commands is True


def test_the_kernel_reads_the_rows_the_flight_names():
    """The entry points take a flight's blocks whole and read them by row (kernel.layout F_*, I_*,
    B_*, S_*): each named array of the Flight and of its Stages is that row of its block."""
    from nrv_sim.kernel import layout as L
    m = load_mission()
    for n in (1, 3):
        fl = Flight(m, n, timer=make_timer(m, n))
        rows = {"t": ("_fblk", L.F_T), "h": ("_fblk", L.F_H), "dscale": ("_fblk", L.F_DSCALE),
                "t_out": ("_fblk", L.F_T_OUT), "c_ax": ("_fblk", L.F_C_AX), "c_qdot": ("_fblk", L.F_C_QDOT),
                "max_q": ("_fblk", L.F_MAX_Q), "_level": ("_fblk", L.F_LEVEL), "_t_stop": ("_fblk", L.F_T_STOP),
                "_cmd_sep": ("_fblk", L.F_CMD_SEP), "_cmd_cd": ("_fblk", L.F_CMD_CD),
                "out_k": ("_iblk", L.I_OUT_K), "_direc": ("_iblk", L.I_DIREC), "_reason": ("_iblk", L.I_REASON),
                "_ev_flag": ("_iblk", L.I_EV_FLAG), "_arm_mode": ("_iblk", L.I_ARM_MODE),
                "_lane_steps": ("_iblk", L.I_STEPS), "_lane_rhs": ("_iblk", L.I_RHS), "_out_n": ("_iblk", L.I_OUT_N),
                "_rec_n": ("_iblk", L.I_REC_N), "done": ("_bblk", L.B_DONE), "k1_ok": ("_bblk", L.B_K1_OK),
                "peak_found": ("_bblk", L.B_PEAK)}
        multi = {"y": ("_fblk", L.F_Y), "k1": ("_fblk", L.F_K1), "_max_ax": ("_fblk", L.F_MAX_AX),
                 "_max_ax_canopy": ("_fblk", L.F_MAX_AX_CANOPY), "_tclk": ("_fblk", L.F_TCLK),
                 "_sflt": ("_fblk", L.F_SFLT), "_sint": ("_iblk", L.I_SINT)}
        for name, (blk, r) in rows.items():
            a, b = getattr(fl, name), getattr(fl, blk)
            assert a.base is b.base or a.base is b, name
            assert a.__array_interface__["data"][0] == b[r].__array_interface__["data"][0], name
        for name, (blk, r) in multi.items():
            a, b = getattr(fl, name), getattr(fl, blk)
            assert a.shape == (4, n) and a.__array_interface__["data"][0] == b[r].__array_interface__["data"][0], name
        for name, r in (("armed", L.F_T_ARM), ("separation", L.F_T_SEP)):
            assert fl.ev_t[name].__array_interface__["data"][0] == fl._fblk[r].__array_interface__["data"][0], name
        st = fl.stages
        for name, r in (("m_full", L.S_M_FULL), ("m_nose", L.S_M_NOSE), ("mass", L.S_MASS), ("area", L.S_AREA),
                        ("t_dls", L.S_T_DLS), ("t_dfill", L.S_T_DFILL), ("t_mls", L.S_T_MLS), ("t_mfill", L.S_T_MFILL),
                        ("fill_step", L.S_FILL_STEP)):
            assert getattr(st, name).__array_interface__["data"][0] == st.block[r].__array_interface__["data"][0], name
