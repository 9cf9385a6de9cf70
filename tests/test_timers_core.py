"""Exhaustive tests of the onboard timer logic (nrv_timers.core) and of the simulation's g-switch,
accelerometer and offline wiring around it (nrv_sim.gswitch, nrv_sim.accelerometer, nrv_sim.onboard,
their models nrv_sim.hardware)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nrv_sim.accelerometer import quiet_sample, sensed_g
from nrv_sim.hardware import HardwareModel, validate_hardware
from nrv_sim.onboard import TimerBank
from nrv_timers.core import (
    COMMAND_KINDS,
    EVENT_KINDS,
    SettingsError,
    SettingsLimits,
    TimerEvent,
    TimerSettings,
    TimerState,
    ideal_fire_times,
    tick_ceil,
    tick_ceil_s,
    fire_times_s,
    validate_settings,
)

SAFE, ARMED, SEPARATED, CHUTE = (int(s) for s in TimerState)
PAPER = TimerSettings()  # 35 g, 2.5 s, 8.14 s
US = 1e-6


def kinds(events):
    return [e.kind for e in events]


# =============================================================================== test drivers


class PWL:
    """Piecewise-linear true axial acceleration profile with exact crossings."""

    def __init__(self, t, a):
        self.t = np.asarray(t, float)
        self.a = np.asarray(a, float)
        assert np.all(np.diff(self.t) > 0)

    def __call__(self, t):
        return np.interp(t, self.t, self.a)

    def crossings(self, level, direction):
        a0, a1 = self.a[:-1], self.a[1:]
        t0, t1 = self.t[:-1], self.t[1:]
        if direction > 0:
            m = (a0 < level) & (a1 >= level)
            tc = t0[m] + (level - a0[m]) / (a1[m] - a0[m]) * (t1[m] - t0[m])
        else:
            m = (a0 >= level) & (a1 < level)
            tc = t0[m] + (a0[m] - level) / (a0[m] - a1[m]) * (t1[m] - t0[m])
        return tc

    def next_crossing(self, level, direction, t_after):
        tc = self.crossings(level, direction)
        tc = tc[tc > t_after]
        return float(tc[0]) if tc.size else math.inf


def drive_lane(bank, lane, prof, t_end, max_iter=200000):
    """Scalar event-driven driver (what the integrator does, for one lane)."""
    t = 0.0
    bank.sync_level(lane, 0.0, prof(0.0))
    for _ in range(max_iter):
        nt = float(bank.next_time_s()[lane])
        lvl, d = bank.watch_level_g()
        lvl, d = float(lvl[lane]), int(d[lane])
        tc = prof.next_crossing(lvl, d, t) if d != 0 else math.inf
        tn = min(nt, tc)
        if tn == math.inf or (bank.state[lane] == SAFE and tn > t_end):
            return
        if tc < nt:
            bank.on_crossing(lane, tc, d)
            t = tc
        else:
            bank.on_time(lane, nt, prof(nt))
            t = nt
    raise AssertionError("driver did not finish")


def drive_vectorised(bank, profs, t_end, max_iter=200000):
    """All lanes at once, each lane at its own next event time (per-lane time arrays)."""
    n = bank.n
    t = np.zeros(n)
    lanes = np.arange(n)
    a0 = np.array([p(0.0) for p in profs])
    bank.sync_level(lanes, 0.0, a0)
    for _ in range(max_iter):
        nt = bank.next_time_s().copy()
        lvl, d = bank.watch_level_g()
        tc = np.array(
            [profs[i].next_crossing(lvl[i], d[i], t[i]) if d[i] != 0 else math.inf for i in range(n)]
        )
        tn = np.minimum(nt, tc)
        active = np.isfinite(tn) & ~((bank.state == SAFE) & (tn > t_end))
        if not active.any():
            return
        cr = active & (tc < nt)
        ti = active & ~cr
        if cr.any():
            bank.on_crossing(lanes[cr], tc[cr], d[cr])
            t[cr] = tc[cr]
        if ti.any():
            ax = np.array([profs[i](nt[i]) for i in lanes[ti]])
            bank.on_time(lanes[ti], nt[ti], ax)
            t[ti] = nt[ti]
    raise AssertionError("driver did not finish")


# =============================================================================== brute-force reference


def ref_arm_continuous(prof, settings, hw, t_end, dt=US):
    """Step the true profile at dt; switch closed where sensed >= level held for dwell."""
    t = np.arange(int(t_end / dt) + 1) * dt
    cond = prof(t) + hw.bias_g >= settings.threshold_g + hw.threshold_offset_g
    idx = np.arange(t.size)
    last_false = np.maximum.accumulate(np.where(~cond, idx, -1))
    run_start = np.minimum(last_false + 1, t.size - 1)
    ok = cond & (t - t[run_start] >= hw.dwell_s - 1e-12)
    return float(t[np.argmax(ok)]) if ok.any() else math.nan


def ref_arm_sampled(prof, settings, hw, lane, t_end):
    """Naive loop over accelerometer samples with the lane's noise stream."""
    rate = hw.sample_rate_hz
    K = int(t_end * rate) + 1
    z = np.random.default_rng([hw.seed, lane]).standard_normal(K)
    level = settings.threshold_g + hw.threshold_offset_g
    run_k = None
    for k in range(K):
        tk = k / rate
        if tk > t_end:
            break
        sensed = prof(tk) + hw.bias_g + hw.noise_sigma_g * z[k]
        if sensed >= level:
            if run_k is None:
                run_k = k
            if (k - run_k) / rate >= hw.dwell_s - 1e-12:
                return tk
        else:
            run_k = None
    return math.nan


def ref_timers(t_arm, settings, hw, dt=US):
    """Step the timer clock at dt from t_arm and count tick edges (independent of tick_ceil)."""
    f = 1.0 + hw.clock_drift_ppm * 1e-6
    tau_arm = t_arm * f
    span = (settings.t_sep_s + settings.t_cd_s + 3 * hw.clock_tick_s) / f
    t = t_arm + np.arange(int(span / dt) + 20) * dt
    tau = t * f
    if hw.clock_tick_s == 0.0:
        i = np.argmax(tau - tau_arm >= settings.t_sep_s - 1e-12)
        tau_sep = tau_arm + settings.t_sep_s  # the analog timer expires exactly there
        j = np.argmax(tau - tau_sep >= settings.t_cd_s - 1e-12)
    else:
        last_edge = np.floor(tau / hw.clock_tick_s) * hw.clock_tick_s  # most recent edge seen
        i = np.argmax(last_edge >= tau_arm + settings.t_sep_s - 1e-12)
        e_sep = last_edge[i]
        j = np.argmax(last_edge >= e_sep + settings.t_cd_s - 1e-12)
    assert i > 0 or settings.t_sep_s == 0 or tau_arm + settings.t_sep_s <= tau[0] + 1e-12
    return float(t[i]), float(t[j])


# =============================================================================== basics


def test_enum_and_defaults():
    assert [int(s) for s in TimerState] == [0, 1, 2, 3]
    assert [s.name for s in TimerState] == ["SAFE", "ARMED", "SEPARATED", "CHUTE"]
    assert (PAPER.threshold_g, PAPER.t_sep_s, PAPER.t_cd_s, PAPER.design_id) == (35.0, 2.5, 8.14, "")
    hw = HardwareModel()
    assert all(getattr(hw, f) == 0 for f in hw.__dataclass_fields__)
    lim = SettingsLimits()
    assert lim.threshold_g == (5.0, 100.0) and lim.t_sep_s == (0.0, 60.0) and lim.t_cd_s == (0.001, 300.0)
    with pytest.raises(Exception):
        PAPER.t_sep_s = 3.0  # frozen
    assert set(COMMAND_KINDS) <= set(EVENT_KINDS)


def test_ideal_fire_times_scalar_and_array():
    assert ideal_fire_times(10.0, PAPER) == (12.5, 12.5 + 8.14)
    ts, tc = ideal_fire_times(np.array([0.0, 1.0]), PAPER)
    np.testing.assert_array_equal(ts, [2.5, 3.5])
    np.testing.assert_array_equal(tc, [2.5 + 8.14, 3.5 + 8.14])


def test_tick_ceil():
    assert tick_ceil(1.2345, 0.0) == 1.2345
    assert tick_ceil(1.2345, 1e-3) == pytest.approx(1.235, abs=1e-15)
    assert tick_ceil(1.235, 1e-3) == pytest.approx(1.235, abs=1e-15)
    # float noise around an edge counts as on the edge
    for k in (1, 7, 2600, 123456):
        e = k * 1e-3
        for x in (e, e + 5e-13, e - 5e-13, np.nextafter(e, 0), np.nextafter(e, 1)):
            assert tick_ceil(x, 1e-3) == pytest.approx(e, abs=1e-12), (k, x)
        # but 2e-12 past the edge is past it
        assert tick_ceil(e + 2e-12, 1e-3) == pytest.approx(e + 1e-3, abs=1e-12)
    assert tick_ceil(0.1 + 2.5, 1e-3) == pytest.approx(2.6, abs=1e-12)  # 2.6000000000000001 case
    out = tick_ceil(np.array([0.0, 0.00049, 0.0011]), np.array([1e-3, 1e-3, 0.0]))
    np.testing.assert_allclose(out, [0.0, 1e-3, 0.0011], atol=1e-15)


# =============================================================================== validation


BAD_SETTINGS = [
    ("threshold_g", math.nan, "not finite"),
    ("threshold_g", math.inf, "not finite"),
    ("threshold_g", -math.inf, "not finite"),
    ("threshold_g", -35.0, "must be > 0"),
    ("threshold_g", 4.999, "out of range"),
    ("threshold_g", 100.001, "out of range"),
    ("threshold_g", "35", "not a number"),
    ("threshold_g", None, "not a number"),
    ("threshold_g", True, "not a number"),
    ("t_sep_s", math.nan, "not finite"),
    ("t_sep_s", math.inf, "not finite"),
    ("t_sep_s", -0.1, "must be >= 0"),
    ("t_sep_s", 60.5, "out of range"),
    ("t_sep_s", "2.5", "not a number"),
    ("t_cd_s", math.nan, "not finite"),
    ("t_cd_s", -math.inf, "not finite"),
    ("t_cd_s", -8.14, "must be > 0"),
    ("t_cd_s", 0.0, "must be > 0"),
    ("t_cd_s", 0.0005, "out of range"),
    ("t_cd_s", 301.0, "out of range"),
    ("design_id", 7, "not a str"),
]


@pytest.mark.parametrize("field,value,reason", BAD_SETTINGS)
def test_validate_settings_refuses(field, value, reason):
    s = TimerSettings(**{field: value})
    with pytest.raises(SettingsError) as ei:
        validate_settings(s)
    e = ei.value
    assert isinstance(e, ValueError)
    assert e.field == field
    assert reason in e.reason
    msg = str(e)
    assert msg.startswith(f"{field}=") and "\n" not in msg and reason in msg


def test_validate_settings_inclusive_limits_and_custom_limits():
    for s in (
        TimerSettings(threshold_g=5.0, t_sep_s=0.0, t_cd_s=0.001),
        TimerSettings(threshold_g=100.0, t_sep_s=60.0, t_cd_s=300.0),
        TimerSettings(threshold_g=np.float64(35.0), t_sep_s=np.float32(2.5), t_cd_s=8),
        PAPER,
    ):
        validate_settings(s)
    lim = SettingsLimits(threshold_g=(30.0, 40.0), t_sep_s=(1.0, 5.0), t_cd_s=(1.0, 10.0))
    validate_settings(PAPER, lim)
    with pytest.raises(SettingsError) as ei:
        validate_settings(TimerSettings(t_sep_s=0.5), lim)
    assert ei.value.field == "t_sep_s" and "[1, 5]" in str(ei.value)
    with pytest.raises(SettingsError) as ei:
        validate_settings(TimerSettings(threshold_g=41.0), lim)
    assert ei.value.field == "threshold_g"
    # t_cd_s > 0 and t_sep_s >= 0 even if the limits allow otherwise
    loose = SettingsLimits(t_sep_s=(-10.0, 10.0), t_cd_s=(-10.0, 10.0))
    with pytest.raises(SettingsError, match="t_cd_s"):
        validate_settings(TimerSettings(t_cd_s=0.0), loose)
    with pytest.raises(SettingsError, match="t_sep_s"):
        validate_settings(TimerSettings(t_sep_s=-1.0), loose)
    with pytest.raises(SettingsError, match="limits.t_cd_s"):
        validate_settings(PAPER, SettingsLimits(t_cd_s=(5.0, 1.0)))
    with pytest.raises(SettingsError, match="settings"):
        validate_settings({"threshold_g": 35.0})


BAD_HW = [
    ("clock_tick_s", -1e-3, "must be >= 0"),
    ("clock_tick_s", math.nan, "not finite"),
    ("clock_drift_ppm", 1e5, "|drift|"),
    ("clock_drift_ppm", -2e5, "|drift|"),
    ("clock_drift_ppm", math.inf, "not finite"),
    ("threshold_offset_g", math.nan, "not finite"),
    ("dwell_s", -0.01, "must be >= 0"),
    ("dwell_s", math.inf, "not finite"),
    ("sample_rate_hz", -100.0, "must be >= 0"),
    ("noise_sigma_g", -1.0, "must be >= 0"),
    ("noise_sigma_g", 1.0, "sampled"),  # noise without sampling
    ("bias_g", math.inf, "not finite"),
    ("seed", -1, "must be >= 0"),
    ("seed", 1.5, "not an integer"),
]


@pytest.mark.parametrize("field,value,reason", BAD_HW)
def test_validate_hardware_refuses(field, value, reason):
    with pytest.raises(SettingsError) as ei:
        validate_hardware(HardwareModel(**{field: value}))
    assert ei.value.field == field and reason in ei.value.reason
    assert str(ei.value).startswith(f"{field}=")


def test_validate_hardware_accepts():
    validate_hardware(HardwareModel())
    validate_hardware(
        HardwareModel(
            clock_tick_s=1e-3,
            clock_drift_ppm=-99999.0,
            threshold_offset_g=-3.0,
            dwell_s=0.01,
            sample_rate_hz=1000.0,
            noise_sigma_g=0.5,
            bias_g=-1.0,
            seed=12345,
        )
    )


def test_the_hardware_model_is_a_clock_and_a_switch():
    """The flight software's hardware is its clock (ClockModel, validated by validate_clock); the
    switch model is the simulation's. HardwareModel, the flat record of both, gives the same parts
    every time (the banks' per-object memories key on them) and is rebuilt from them."""
    from nrv_sim.gswitch import GSwitch
    from nrv_sim.hardware import SWITCH_FIELDS, SwitchModel, validate_switch
    from nrv_timers.core import CLOCK_FIELDS, ClockModel, TimerLogic, validate_clock
    hw = HardwareModel(clock_tick_s=1e-3, clock_drift_ppm=-40.0, threshold_offset_g=0.5, dwell_s=0.01,
                       sample_rate_hz=500.0, noise_sigma_g=0.2, bias_g=-0.1, seed=3)
    assert hw.clock == ClockModel(1e-3, -40.0) and hw.clock is hw.clock
    assert hw.switch == SwitchModel(0.5, 0.01, 500.0, 0.2, -0.1, 3) and hw.switch is hw.switch
    assert HardwareModel.of(hw.clock, hw.switch) == hw
    assert tuple(vars(hw)) == CLOCK_FIELDS + SWITCH_FIELDS          # the parts are no state of the record
    validate_clock(hw.clock)
    validate_switch(hw.switch)
    for field, value, reason in BAD_HW:
        where = "clock" if field.startswith("clock_") else "switch"
        with pytest.raises(SettingsError) as ei:
            (validate_clock(ClockModel(**{field: value})) if where == "clock" else
             validate_switch(SwitchModel(**{field: value})))
        assert ei.value.field == field and reason in ei.value.reason
    with pytest.raises(SettingsError, match="not a ClockModel"):
        validate_clock(hw)
    with pytest.raises(TypeError, match="ClockModel"):
        TimerLogic(1, PAPER, hw)                 # the flight software takes its clock only
    logic = TimerLogic(2, PAPER, [hw.clock, ClockModel()])
    assert logic.clock(0) is hw.clock and list(logic.clock_tick_s) == [1e-3, 0.0]
    a, b = GSwitch(1, 35.0, hw), GSwitch(1, 35.0, hw.switch)
    assert a.model(0) is b.model(0) is hw.switch and float(a.close_level_g[0]) == 35.5
    bank = TimerBank(1, PAPER, hw)
    assert bank.hardware(0) is hw and bank.timer.clock(0) is hw.clock and bank.switch.model(0) is hw.switch


def test_settings_error_format_and_pickle():
    import pickle

    e = SettingsError("t_cd_s", math.nan, "not finite")
    assert str(e) == "t_cd_s=nan: not finite"
    assert str(SettingsError("design_id", "a\nb", "x")) == "design_id='a\\nb': x"
    e2 = pickle.loads(pickle.dumps(e))
    assert (e2.field, e2.reason, str(e2)) == ("t_cd_s", "not finite", str(e))


# =============================================================================== construction


def test_constructor_arrays_and_events():
    s = [TimerSettings(35.0, 2.5, 8.14, "a"), TimerSettings(40.0, 3.0, 7.0, "b")]
    hw = [HardwareModel(), HardwareModel(threshold_offset_g=1.0, bias_g=0.5, clock_tick_s=1e-3)]
    b = TimerBank(2, s, hw)
    assert b.n == 2
    np.testing.assert_array_equal(b.threshold_g, [35.0, 40.0])
    np.testing.assert_array_equal(b.t_sep_s, [2.5, 3.0])
    np.testing.assert_array_equal(b.t_cd_s, [8.14, 7.0])
    np.testing.assert_array_equal(b.clock_tick_s, [0.0, 1e-3])
    assert b.state.dtype == np.int8 and list(b.state) == [SAFE, SAFE]
    assert np.isnan(b.t_arm_s).all() and np.isnan(b.t_sep_fire_s).all() and np.isnan(b.t_cd_fire_s).all()
    assert b.design_id == ["a", "b"] and b.settings(1) is s[1] and b.hardware(1) is hw[1]
    lvl, d = b.watch_level_g()
    np.testing.assert_array_equal(lvl, [35.0, 40.5])
    np.testing.assert_array_equal(d, [1, 1])
    assert np.isinf(b.next_time_s()).all()
    assert kinds(b.events) == ["settings_accepted"] * 2 and [e.lane for e in b.events] == [0, 1]
    assert not b.locked().any()


def test_constructor_refuses():
    with pytest.raises(SettingsError) as ei:
        TimerBank(3, [PAPER, TimerSettings(t_cd_s=math.nan), PAPER])
    assert ei.value.field == "t_cd_s" and "lane 1" in str(ei.value)
    with pytest.raises(SettingsError) as ei:
        TimerBank(1, PAPER, HardwareModel(dwell_s=-1.0))
    assert ei.value.field == "dwell_s"
    with pytest.raises(SettingsError) as ei:
        TimerBank(1, TimerSettings(threshold_g=5.0), HardwareModel(threshold_offset_g=-5.0))
    assert ei.value.field == "threshold_offset_g"
    with pytest.raises(SettingsError):
        TimerBank(1, TimerSettings(threshold_g=30.0), limits=SettingsLimits(threshold_g=(31.0, 40.0)))
    with pytest.raises(ValueError):
        TimerBank(2, [PAPER])
    with pytest.raises(ValueError):
        TimerBank(0, PAPER)
    with pytest.raises(TypeError):
        TimerBank(2, "PAPER")


def test_public_arrays_are_read_only():
    b = TimerBank(2, PAPER)
    for arr in (b.state, b.t_arm_s, b.next_time_s(), b.watch_level_g()[0], b.threshold_g):
        with pytest.raises(ValueError):
            arr[0] = 1


# =============================================================================== transitions (ideal model)


def test_full_sequence_ideal_model():
    b = TimerBank(1, PAPER)
    assert b.next_time_s()[0] == math.inf
    assert b.on_time(0, 5.0, 10.0) == []  # nothing due, nothing happens
    ev = b.on_crossing(0, 30.123, +1)
    assert kinds(ev) == ["armed"] and ev[0].t_s == 30.123 and ev[0].lane == 0
    assert b.state[0] == ARMED and b.t_arm_s[0] == 30.123 and b.locked()[0]
    ts, tc = ideal_fire_times(30.123, PAPER)
    assert b.next_time_s()[0] == ts
    assert b.watch_level_g()[1][0] == 0
    assert b.on_time(0, ts - 1e-9, 0.0) == []  # just before: nothing
    ev = b.on_time(0, ts, 0.0)
    assert kinds(ev) == ["separation"] and ev[0].t_s == ts
    assert b.state[0] == SEPARATED and b.t_sep_fire_s[0] == ts
    assert b.next_time_s()[0] == tc
    ev = b.on_time(0, tc, 0.0)
    assert kinds(ev) == ["chute"] and ev[0].t_s == tc
    assert b.state[0] == CHUTE and b.t_cd_fire_s[0] == tc  # bit-identical to the ideal helper
    assert b.next_time_s()[0] == math.inf
    assert b.on_time(0, 1e6, 0.0) == []
    assert kinds(b.events) == ["settings_accepted", "armed", "separation", "chute"]
    assert [e.kind for e in b.commands_since(0)] == ["separation", "chute"]
    assert b.commands_since(3) == [b.events[3]]


def test_no_double_arming_and_ignored_crossings():
    b = TimerBank(1, PAPER)
    assert b.on_crossing(0, 1.0, -1) == []  # falling while not dwelling: ignored
    assert b.on_crossing(0, 1.5, 0) == []
    assert b.state[0] == SAFE
    b.on_crossing(0, 2.0, +1)
    for t, d in ((2.1, +1), (2.2, -1), (3.0, +1)):
        assert b.on_crossing(0, t, d) == []
    assert b.t_arm_s[0] == 2.0 and kinds(b.events).count("armed") == 1
    assert np.isnan(b.t_sep_fire_s[0])
    # a crossing call after a deadline first processes the due deadline (time order)
    ev = b.on_crossing(0, 5.0, +1)
    assert kinds(ev) == ["separation"] and ev[0].t_s == 4.5


def test_ties_fire_at_exact_deadline_and_tolerance():
    s = TimerSettings(t_sep_s=1.0, t_cd_s=2.0)
    b = TimerBank(3, s)
    b.on_crossing([0, 1, 2], 0.1, +1)
    ts = 0.1 + 1.0
    ev = b.on_time([0, 1, 2], [ts, ts - 5e-13, ts - 1e-9], 0.0)
    # exact tie fires; within 1e-12 counts as the tie; 1 ns early does not
    assert [(e.lane, e.kind) for e in ev] == [(0, "separation"), (1, "separation")]
    assert all(e.t_s == ts for e in ev)  # stamped with the deadline, not the call time
    assert list(b.state) == [SEPARATED, SEPARATED, ARMED]


def test_t_sep_zero_fires_with_arming():
    b = TimerBank(1, TimerSettings(t_sep_s=0.0, t_cd_s=0.5))
    ev = b.on_crossing(0, 3.0, +1)
    assert kinds(ev) == ["armed", "separation"] and ev[1].t_s == 3.0
    assert b.state[0] == SEPARATED and b.next_time_s()[0] == 3.5


def test_late_on_time_fires_both_with_own_stamps():
    b = TimerBank(2, [PAPER, TimerSettings(t_sep_s=1.0, t_cd_s=1.0)])
    b.on_crossing([0, 1], [10.0, 20.0], +1)
    ev = b.on_time([0, 1], 100.0, 0.0)
    assert [(e.lane, e.kind, e.t_s) for e in ev] == [
        (0, "separation", 12.5),
        (0, "chute", 12.5 + 8.14),
        (1, "separation", 21.0),
        (1, "chute", 22.0),
    ]
    assert list(b.state) == [CHUTE, CHUTE]
    assert np.isinf(b.next_time_s()).all()
    # the events of one call are in time order, and so is each lane's log
    assert [e.t_s for e in ev] == sorted(e.t_s for e in ev)
    for ln in (0, 1):
        tl = [e.t_s for e in b.events if e.lane == ln and not math.isnan(e.t_s)]
        assert tl == sorted(tl)


def test_time_cannot_go_backwards_and_input_checks():
    b = TimerBank(2, PAPER)
    b.on_time(0, 5.0, 0.0)
    with pytest.raises(ValueError, match="backwards"):
        b.on_crossing(0, 4.0, +1)
    b.on_crossing(0, 5.0 - 1e-13, +1)  # within tolerance is not "backwards"
    with pytest.raises(ValueError, match="unique"):
        b.on_time([1, 1], 1.0, 0.0)
    with pytest.raises(IndexError):
        b.on_time([2], 1.0, 0.0)
    with pytest.raises(IndexError):
        b.load(-1, PAPER)
    with pytest.raises(ValueError, match="finite"):
        b.on_time(1, math.nan, 0.0)
    with pytest.raises(TypeError):
        b.on_time([0.5], 1.0, 0.0)
    assert b.on_time(np.array([], dtype=int), 1.0, 0.0) == []


# =============================================================================== load / refusal


def test_load_before_arming_then_locked_in_every_later_state():
    b = TimerBank(1, PAPER, HardwareModel(threshold_offset_g=1.0, bias_g=-0.5))
    ok, why = b.load(0, TimerSettings(threshold_g=40.0, t_sep_s=1.0, t_cd_s=1.0, design_id="D7"), t_s=-1.0)
    assert ok and why == "accepted"
    assert b.threshold_g[0] == 40.0 and b.design_id == ["D7"]
    assert b.watch_level_g()[0][0] == 40.0 + 1.0 + 0.5
    assert b.events[-1] == TimerEvent(0, -1.0, "settings_accepted", b.events[-1].detail)
    b.on_crossing(0, 1.0, +1)
    for t_call, st in ((1.5, ARMED), (2.5, SEPARATED), (3.5, CHUTE)):
        b.on_time(0, t_call, 0.0)
        assert b.state[0] == st
        ok, why = b.load(0, PAPER, t_s=t_call)
        assert not ok and why.startswith("locked:") and "armed at t=1 s" in why
        assert TimerState(st).name in why
        assert b.events[-1] == TimerEvent(0, t_call, "settings_refused", why)
    assert b.t_sep_s[0] == 1.0 and b.t_cd_fire_s[0] == 3.0  # nothing changed


@pytest.mark.parametrize("field,value,reason", BAD_SETTINGS)
def test_load_refuses_invalid_with_field_in_reason(field, value, reason):
    b = TimerBank(1, PAPER)
    ok, why = b.load(0, TimerSettings(**{field: value}))
    assert not ok and why.startswith(f"{field}=") and reason in why
    assert b.events[-1].kind == "settings_refused"
    assert b.settings(0) is PAPER and b.threshold_g[0] == 35.0 and b.t_cd_s[0] == 8.14


def test_load_refuses_bad_level_custom_limits_and_while_dwelling():
    b = TimerBank(1, PAPER, HardwareModel(threshold_offset_g=-6.0, dwell_s=0.1),
                  limits=SettingsLimits(t_sep_s=(1.0, 3.0)))
    ok, why = b.load(0, TimerSettings(threshold_g=5.5))
    assert not ok and why.startswith("threshold_offset_g=")
    ok, why = b.load(0, TimerSettings(t_sep_s=0.5))
    assert not ok and why.startswith("t_sep_s=")
    b.on_crossing(0, 1.0, +1)
    assert b.dwelling()[0] and not b.locked()[0]
    ok, why = b.load(0, PAPER)
    assert not ok and why.startswith("busy:")
    b.on_crossing(0, 1.05, -1)
    assert b.load(0, TimerSettings(t_sep_s=2.0)) == (True, "accepted")
    assert not isinstance(b.load(0, "x"), Exception) and b.load(0, "x")[0] is False


# =============================================================================== timer clock


def test_tick_quantisation_1ms():
    tick = 1e-3
    rng = np.random.default_rng(1)
    t_arm = rng.uniform(0.0, 50.0, 200)
    s = TimerSettings(t_sep_s=2.5, t_cd_s=8.14)
    b = TimerBank(t_arm.size, s, HardwareModel(clock_tick_s=tick))
    lanes = np.arange(t_arm.size)
    b.on_crossing(lanes, t_arm, +1)
    b.on_time(lanes, 100.0, 0.0)
    ts_id, tc_id = ideal_fire_times(t_arm, s)
    for fire, tau, ideal in ((b.t_sep_fire_s, b.tau_sep_s, ts_id), (b.t_cd_fire_s, b.tau_cd_s, None)):
        q = tau / tick
        np.testing.assert_allclose(q, np.round(q), atol=1e-6)  # on the tick grid of the timer clock
        np.testing.assert_array_equal(fire, tau)  # no drift: timer clock == true time
    assert np.all(b.t_sep_fire_s >= ts_id - 1e-12) and np.all(b.t_sep_fire_s < ts_id + tick)
    d = b.t_cd_fire_s - b.t_sep_fire_s
    assert np.all(d >= 8.14 - 1e-12) and np.all(d < 8.14 + tick)
    assert np.all(np.abs(b.t_cd_fire_s - tc_id) < tick)  # within 1 ms of ideal


def test_tick_robust_to_float_noise_at_an_edge():
    # arm exactly on a tick edge, t_sep a whole number of ticks: must NOT slip one tick
    tick = 1e-3
    t_arm = np.array([0.1, 0.3, 0.7, 1.1, 12.345, 0.123])
    b = TimerBank(t_arm.size, TimerSettings(t_sep_s=2.5, t_cd_s=0.007), HardwareModel(clock_tick_s=tick))
    b.on_crossing(np.arange(t_arm.size), t_arm, +1)
    b.on_time(np.arange(t_arm.size), 50.0, 0.0)
    np.testing.assert_allclose(b.t_sep_fire_s, t_arm + 2.5, atol=1e-12)
    np.testing.assert_allclose(b.t_cd_fire_s, t_arm + 2.507, atol=1e-12)


@pytest.mark.parametrize("drift", [100.0, -100.0, 5000.0, -99000.0])
def test_clock_drift(drift):
    f = 1 + drift * 1e-6
    b = TimerBank(1, PAPER, HardwareModel(clock_drift_ppm=drift))
    b.on_crossing(0, 20.0, +1)
    b.on_time(0, 1e4, 0.0)
    # a fast clock (drift > 0) fires early in true time, a slow one late
    assert b.t_sep_fire_s[0] == pytest.approx(20.0 + 2.5 / f, abs=1e-12)
    assert b.t_cd_fire_s[0] == pytest.approx(20.0 + (2.5 + 8.14) / f, abs=1e-12)
    assert b.tau_sep_s[0] == pytest.approx(20.0 * f + 2.5, abs=1e-12)
    assert (b.t_sep_fire_s[0] < 22.5) == (drift > 0)


def test_drift_and_tick_together():
    tick, drift = 1e-3, 250.0
    f = 1 + drift * 1e-6
    b = TimerBank(1, PAPER, HardwareModel(clock_tick_s=tick, clock_drift_ppm=drift))
    b.on_crossing(0, 17.0004, +1)
    b.on_time(0, 1e4, 0.0)
    for tau, t in ((b.tau_sep_s[0], b.t_sep_fire_s[0]), (b.tau_cd_s[0], b.t_cd_fire_s[0])):
        assert abs(tau / tick - round(tau / tick)) < 1e-6
        assert t == pytest.approx(tau / f, abs=1e-12)
    assert 17.0004 * f + 2.5 <= b.tau_sep_s[0] < 17.0004 * f + 2.5 + tick
    assert 8.14 - 1e-12 <= b.tau_cd_s[0] - b.tau_sep_s[0] < 8.14 + tick


# =============================================================================== level, offset, bias


def test_threshold_offset_and_bias_continuous():
    hw = [HardwareModel(), HardwareModel(threshold_offset_g=2.0), HardwareModel(bias_g=3.0),
          HardwareModel(threshold_offset_g=-1.0, bias_g=-2.0)]
    b = TimerBank(4, PAPER, hw)
    lvl, _ = b.watch_level_g()
    np.testing.assert_array_equal(lvl, [35.0, 37.0, 32.0, 36.0])
    # a ramp of 10 g/s: crossings at level/10
    prof = PWL([0.0, 10.0], [0.0, 100.0])
    for lane in range(4):
        drive_lane(b, lane, prof, 10.0)
    np.testing.assert_allclose(b.t_arm_s, [3.5, 3.7, 3.2, 3.6], atol=1e-12)


def test_threshold_offset_and_bias_sampled():
    hw = HardwareModel(sample_rate_hz=100.0, bias_g=2.0, threshold_offset_g=0.5)
    b = TimerBank(2, PAPER, hw)
    # sensed = true + 2 must reach 35.5: 33.5 arms, 33.49 does not
    assert b.on_time([0, 1], 0.0, [33.49, 33.5])[0].lane == 1
    assert list(b.state) == [SAFE, ARMED] and b.t_arm_s[1] == 0.0
    assert b.watch_level_g()[1].tolist() == [0, 0]  # sampled lanes never ask for crossings


# =============================================================================== continuous dwell


def test_dwell_reset_by_falling_crossing_then_arm():
    b = TimerBank(1, PAPER, HardwareModel(dwell_s=0.05))
    ev = b.on_crossing(0, 1.0, +1)
    assert kinds(ev) == ["dwell_start"] and b.state[0] == SAFE and b.dwelling()[0]
    assert b.next_time_s()[0] == 1.05 and b.watch_level_g()[1][0] == -1
    ev = b.on_crossing(0, 1.049, -1)
    assert kinds(ev) == ["dwell_reset"] and ev[0].t_s == 1.049
    assert b.next_time_s()[0] == math.inf and b.watch_level_g()[1][0] == 1 and not b.dwelling()[0]
    assert b.on_time(0, 1.05, 40.0) == []  # the old dwell end is gone
    b.on_crossing(0, 2.0, +1)
    ev = b.on_time(0, 2.05, 40.0)
    assert kinds(ev) == ["armed"] and ev[0].t_s == 2.05 and b.t_arm_s[0] == 2.05
    assert b.next_time_s()[0] == 2.05 + 2.5
    assert kinds(b.events)[1:] == ["dwell_start", "dwell_reset", "dwell_start", "armed"]


def test_dwell_falling_crossing_exactly_at_dwell_end_arms():
    b = TimerBank(2, PAPER, HardwareModel(dwell_s=0.05))
    b.on_crossing([0, 1], 1.0, +1)
    end = 1.0 + 0.05
    ev = b.on_crossing([0, 1], [end, end - 2e-9], -1)
    assert [(e.lane, e.kind, e.t_s) for e in ev] == [(1, "dwell_reset", end - 2e-9), (0, "armed", end)]
    assert list(b.state) == [ARMED, SAFE]


def test_dwell_end_processed_late_and_with_deadlines():
    b = TimerBank(2, TimerSettings(t_sep_s=0.01, t_cd_s=0.02), HardwareModel(dwell_s=0.1))
    b.on_crossing([0, 1], 1.0, +1)
    # lane 0: the simulator reports the falling crossing after the dwell end: armed at the end
    ev0 = b.on_crossing(0, 1.2, -1)
    assert [(e.kind, e.t_s) for e in ev0] == [("armed", 1.1), ("separation", 1.1 + 0.01), ("chute", 1.1 + 0.01 + 0.02)]
    # lane 1: on_time late
    ev1 = b.on_time(1, 1.115, 50.0)
    assert [(e.kind, e.t_s) for e in ev1] == [("armed", 1.1), ("separation", 1.1 + 0.01)]


def test_sync_level_at_start():
    b = TimerBank(3, PAPER, [HardwareModel(), HardwareModel(dwell_s=0.1), HardwareModel(sample_rate_hz=10.0)])
    ev = b.sync_level([0, 1, 2], 0.0, [36.0, 36.0, 36.0])
    assert [(e.lane, e.kind) for e in ev] == [(0, "armed"), (1, "dwell_start")]
    assert b.sync_level(1, 0.05, 36.0) == []  # consistent: nothing
    assert kinds(b.sync_level(1, 0.06, 1.0)) == ["dwell_reset"]
    assert b.sync_level(0, 0.1, 1.0) == []  # armed lanes ignore it
    assert b.state[2] == SAFE  # the sampled lane only acts on samples


# =============================================================================== sampled accelerometer


def _run_sampled(bank, lanes, ax_fn, t_end):
    """Call on_time exactly at every requested sample time until t_end."""
    lanes = np.asarray(lanes)
    while True:
        nt = bank.next_time_s()[lanes]
        m = (nt <= t_end)
        if not m.any():
            return
        t = nt[m].min()
        sel = lanes[m][nt[m] == t]
        bank.on_time(sel, t, ax_fn(t) * np.ones(sel.size))


def test_sampled_sample_times_and_no_sampling_after_arming():
    b = TimerBank(1, PAPER, HardwareModel(sample_rate_hz=200.0))
    seen = []
    while b.state[0] == SAFE:
        t = b.next_time_s()[0]
        if seen:
            assert t > seen[-1]
        seen.append(t)
        b.on_time(0, t, 20.0 + 100.0 * t)  # reaches 35 g at t = 0.15
    np.testing.assert_array_equal(seen, np.arange(len(seen)) / 200.0)
    assert b.t_arm_s[0] == 30 / 200.0
    assert b.next_time_s()[0] == 30 / 200.0 + 2.5  # sampling stopped: next is the deadline


def test_sampled_single_spike():
    spike = lambda t: 50.0 if abs(t - 0.5) < 1e-9 else 0.0  # one sample at 100 Hz  # noqa: E731
    double = lambda t: 50.0 if 0.5 - 1e-9 < t < 0.51 + 1e-9 else 0.0  # two samples  # noqa: E731
    hw = [HardwareModel(sample_rate_hz=100.0, dwell_s=d) for d in (0.0, 0.005, 0.01, 0.015, 0.025)]
    b = TimerBank(5, PAPER, hw)
    _run_sampled(b, np.arange(5), spike, 2.0)
    assert list(b.state) == [ARMED, SAFE, SAFE, SAFE, SAFE]  # dwell > 0: a single sample never arms
    assert b.t_arm_s[0] == 0.5
    assert kinds(b.events).count("dwell_start") == 4 and kinds(b.events).count("dwell_reset") == 4
    b2 = TimerBank(5, PAPER, hw)
    _run_sampled(b2, np.arange(5), double, 2.0)
    # two consecutive samples span 1/rate = 0.01 s: arms when dwell <= 0.01
    assert list(b2.state) == [ARMED, ARMED, ARMED, SAFE, SAFE]
    np.testing.assert_array_equal(b2.t_arm_s[:3], [0.5, 0.51, 0.51])


def test_sampled_noisy_oscillation_arms_exactly_once():
    n = 40
    hw = [HardwareModel(sample_rate_hz=1000.0, noise_sigma_g=1.5, dwell_s=0.004 * (i % 4), seed=7)
          for i in range(n)]
    b = TimerBank(n, PAPER, hw)
    ax = lambda t: 35.0 + 2.0 * np.sin(2 * np.pi * 15.0 * t)  # oscillates around the threshold  # noqa: E731
    lanes = np.arange(n)
    armed_events = []
    t = 0.0
    while t < 1.0:
        # a vectorised driver calling ALL lanes every sample (also armed ones)
        ev = b.on_time(lanes, t, ax(t))
        armed_events += [e for e in ev if e.kind == "armed"]
        t = (round(t * 1000) + 1) / 1000.0
    for ln in lanes:
        assert [e.lane for e in armed_events].count(ln) == 1
    assert (b.state != SAFE).all()
    assert np.all(np.isclose(b.t_arm_s * 1000, np.round(b.t_arm_s * 1000)))  # at sample times
    assert kinds(b.events).count("armed") == n
    # later rising crossings / samples cannot re-arm
    b.on_crossing(lanes, 1.5, +1)
    assert kinds(b.events).count("armed") == n


def test_sampled_noise_determinism_and_lane_streams():
    hw = HardwareModel(sample_rate_hz=500.0, noise_sigma_g=3.0, dwell_s=0.01, seed=42)
    ax = lambda t: 30.0 + 10.0 * t  # noqa: E731

    def run(hwm, n=6):
        b = TimerBank(n, PAPER, hwm)
        _run_sampled(b, np.arange(n), ax, 2.0)
        return b

    b1, b2 = run(hw), run(hw)
    assert b1.events == b2.events and np.array_equal(b1.t_arm_s, b2.t_arm_s)
    assert len(set(b1.t_arm_s.tolist())) > 1  # lanes have independent streams
    b3 = run(HardwareModel(sample_rate_hz=500.0, noise_sigma_g=3.0, dwell_s=0.01, seed=43))
    assert not np.array_equal(b1.t_arm_s, b3.t_arm_s)
    b4 = run(hw, n=3)  # lane i uses default_rng([seed, i]) whatever the bank size
    np.testing.assert_array_equal(b4.t_arm_s, b1.t_arm_s[:3])
    prof = PWL([0.0, 2.0], [30.0, 50.0])
    for i in range(6):
        assert b1.t_arm_s[i] == ref_arm_sampled(prof, PAPER, hw, i, 2.0)


def test_sampled_late_call_counts_missed_samples():
    b = TimerBank(1, PAPER, HardwareModel(sample_rate_hz=100.0, dwell_s=0.02))
    b.on_time(0, 0.0, 40.0)  # run starts at sample 0
    assert b.dwelling()[0]
    ev = b.on_time(0, 0.055, 40.0)  # samples 1..4 missed, sample 5 processed with this value
    assert [(e.kind, e.t_s) for e in ev] == [("dwell_reset", 0.01), ("dwell_start", 0.05)]
    assert b.samples_missed[0] == 4 and b.next_time_s()[0] == 0.06
    b.on_time(0, 0.06, 40.0)
    ev = b.on_time(0, 0.07, 40.0)
    assert kinds(ev) == ["armed"] and ev[0].t_s == 0.07
    with pytest.raises(ValueError, match="ax_true_g"):
        TimerBank(1, PAPER, HardwareModel(sample_rate_hz=10.0)).on_time(0, 0.0, None)
    with pytest.raises(ValueError, match="finite"):
        TimerBank(1, PAPER, HardwareModel(sample_rate_hz=10.0)).on_time(0, 0.0, math.nan)


def test_noise_stream_is_the_documented_one_across_block_refills():
    # sigma large, dwell 0: arms at the first k with ax + sigma*z_k >= 35 -> compare with the raw stream
    rate, sigma = 1000.0, 1.0
    b = TimerBank(3, PAPER, HardwareModel(sample_rate_hz=rate, noise_sigma_g=sigma, seed=5))
    _run_sampled(b, np.arange(3), lambda t: 31.5, 30.0)  # needs a 3.5-sigma draw: block refills
    for i in range(3):
        z = np.random.default_rng([5, i]).standard_normal(30001)
        k = int(np.argmax(31.5 + sigma * z >= 35.0))
        assert 31.5 + sigma * z[k] >= 35.0
        assert b.t_arm_s[i] == k / rate
    assert (b.t_arm_s > 1024 / rate).any()  # really went through a refill


# =============================================================================== vectorisation


def _random_case(rng, sampled=False, noisy=False):
    thr = float(rng.uniform(20.0, 50.0))
    s = TimerSettings(threshold_g=thr, t_sep_s=float(rng.choice([0.0, rng.uniform(0.0, 0.3)])),
                      t_cd_s=float(rng.uniform(0.001, 0.3)), design_id=f"r{rng.integers(1000)}")
    hw = HardwareModel(
        clock_tick_s=float(rng.choice([0.0, 1e-3, 1e-4, 2.5e-3])),
        clock_drift_ppm=float(rng.choice([0.0, rng.uniform(-500, 500), rng.uniform(-20000, 20000)])),
        threshold_offset_g=float(rng.choice([0.0, rng.uniform(-3, 3)])),
        dwell_s=float(rng.choice([0.0, round(float(rng.uniform(0.0, 0.05)), 6)])),
        sample_rate_hz=float(rng.choice([100.0, 1000.0, 250.0])) if sampled else 0.0,
        noise_sigma_g=float(rng.uniform(0.0, 2.0)) if (sampled and noisy) else 0.0,
        bias_g=float(rng.choice([0.0, rng.uniform(-2, 2)])),
        seed=int(rng.integers(0, 2**31)),
    )
    level = thr + hw.threshold_offset_g - hw.bias_g
    T = 0.5
    tk = np.concatenate([[0.0], np.sort(rng.uniform(0.0, T, int(rng.integers(5, 60)))), [T]])
    tk = np.unique(tk)
    amp = float(rng.uniform(0.0, 6.0))
    ak = level * (0.5 + 0.8 * tk / T) + amp * rng.uniform(-1, 1, tk.size)
    ak[0] = 0.0
    return s, hw, PWL(tk, ak), T


def _dwell_ambiguous(prof, s, hw):
    """True if a falling crossing lies within 3 us of a dwell end (grid reference cannot decide)."""
    if hw.dwell_s == 0 or hw.sample_rate_hz > 0:
        return False
    lvl = s.threshold_g + hw.threshold_offset_g - hw.bias_g
    r, f = prof.crossings(lvl, +1), prof.crossings(lvl, -1)
    return any(abs((ff - rr) - hw.dwell_s) < 3e-6 for rr in r for ff in f)


def _lane_by_lane_error(settings, hws):
    """The error checking each lane alone would raise first (the unvectorised rule)."""
    for i, (s, h) in enumerate(zip(settings, hws)):
        try:
            TimerBank(1, s, h)
        except SettingsError as e:
            return SettingsError(e.field, e.value, f"{e.reason} (lane {i})")
    return None


@pytest.mark.parametrize("where", [0, 17, 39])
@pytest.mark.parametrize("bad", [("settings", f, v) for f, v, _ in BAD_SETTINGS]
                         + [("hardware", f, v) for f, v, _ in BAD_HW] + [("level", None, None)])
def test_a_large_bank_refuses_each_bad_lane_as_one_lane_would(bad, where):
    """Banks above 16 lanes validate their objects vectorised: the same first lane, field and
    words as validating lane by lane, for every refused value of the one-object tests."""
    n = 40
    rng = np.random.default_rng(where)
    settings = [TimerSettings(35.0 + float(rng.uniform(-1, 1)), 2.5, 8.14, "x") for _ in range(n)]
    hws = [HardwareModel(clock_drift_ppm=float(rng.normal(0, 50))) for _ in range(n)]
    kind, field, value = bad
    if kind == "settings":
        settings[where] = TimerSettings(**{**settings[where].__dict__, field: value})
    elif kind == "hardware":
        hws[where] = HardwareModel(**{**hws[where].__dict__, field: value})
    else:
        settings[where] = TimerSettings(10.0, 2.5, 8.14)
        hws[where] = HardwareModel(threshold_offset_g=-10.0)
    want = _lane_by_lane_error(settings, hws)
    assert want is not None and f"(lane {where})" in str(want)
    with pytest.raises(SettingsError) as ei:
        TimerBank(n, settings, hws)
    assert (ei.value.field, str(ei.value)) == (want.field, str(want))


def test_a_large_bank_accepts_what_one_lane_accepts():
    """numpy scalars, ints, subclasses and shared objects pass the vectorised check as they pass
    the one-object one; the bank equals one built from plain floats."""
    class MySettings(TimerSettings):
        pass
    n = 30
    odd = [TimerSettings(np.float64(35.0), np.float32(2.5), 8, "a"), MySettings(35.0, 2.5, 8.0, "b"),
           TimerSettings(5.0, 0.0, 0.001), TimerSettings(100.0, 60.0, 300.0)]
    settings = [odd[i % len(odd)] for i in range(n)]
    hws = [HardwareModel(seed=np.int64(3), clock_tick_s=np.float64(1e-3)), HardwareModel(sample_rate_hz=0),
           HardwareModel(sample_rate_hz=10.0, noise_sigma_g=0.5, threshold_offset_g=-2.0)] * 10
    b = TimerBank(n, settings, hws)
    np.testing.assert_array_equal(b.threshold_g, [float(s.threshold_g) for s in settings])
    np.testing.assert_array_equal(b.sample_rate_hz, [float(h.sample_rate_hz) for h in hws])


def test_vectorised_lanes_match_n1_banks():
    rng = np.random.default_rng(2024)
    cases = []
    while len(cases) < 24:
        c = _random_case(rng, sampled=len(cases) % 3 == 2)
        if not _dwell_ambiguous(c[2], c[0], c[1]):
            cases.append(c)
    settings = [c[0] for c in cases]
    hws = [c[1] for c in cases]
    profs = [c[2] for c in cases]
    big = TimerBank(len(cases), settings, hws)
    drive_vectorised(big, profs, 0.5)
    n_armed = 0
    for i, (s, hw, prof, T) in enumerate(cases):
        one = TimerBank(1, s, hw)
        drive_lane(one, 0, prof, T)
        for a, b1 in ((big.t_arm_s[i], one.t_arm_s[0]), (big.t_sep_fire_s[i], one.t_sep_fire_s[0]),
                      (big.t_cd_fire_s[i], one.t_cd_fire_s[0])):
            assert (math.isnan(a) and math.isnan(b1)) or a == b1, i
        assert big.state[i] == one.state[0]
        lane_ev = [(e.t_s, e.kind, e.detail) for e in big.events if e.lane == i]
        assert lane_ev[1:] == [(e.t_s, e.kind, e.detail) for e in one.events][1:]
        n_armed += not math.isnan(a)
    assert n_armed >= len(cases) // 2  # the comparison was not vacuous


def test_10000_lanes_in_one_call_each():
    """A bank of 10,000 lanes armed, separated and commanded in three vectorised calls (its speed
    is bench/bench_timers.py's figure, not a test's)."""
    n = 10000
    rng = np.random.default_rng(0)
    b = TimerBank(n, PAPER, HardwareModel(clock_tick_s=1e-3, dwell_s=0.01))
    assert b.next_time_s().shape == (n,) and b.watch_level_g()[0].shape == (n,)
    lanes = np.arange(n)
    t_c = rng.uniform(0.0, 10.0, n)
    b.on_crossing(lanes, t_c, +1)
    b.on_time(lanes, b.next_time_s(), 40.0)
    ev = b.on_time(lanes, 1e3, 0.0)
    assert len(ev) == 2 * n and (b.state == CHUTE).all()
    np.testing.assert_allclose(b.t_arm_s, t_c + 0.01, atol=1e-12)


# =============================================================================== brute-force reference


def _check_against_reference(bank, lane, s, hw, prof, T, lane_for_noise=None):
    if hw.sample_rate_hz > 0:
        r_arm = ref_arm_sampled(prof, s, hw, lane if lane_for_noise is None else lane_for_noise, T)
        ok_arm = (math.isnan(r_arm) and math.isnan(bank.t_arm_s[lane])) or r_arm == bank.t_arm_s[lane]
    else:
        r_arm = ref_arm_continuous(prof, s, hw, T)
        b_arm = bank.t_arm_s[lane]
        ok_arm = (math.isnan(r_arm) and math.isnan(b_arm)) or (-1e-12 <= r_arm - b_arm <= US + 1e-9)
    if not ok_arm:
        return f"arm: ref {r_arm!r} bank {bank.t_arm_s[lane]!r}"
    if math.isnan(r_arm):
        return None
    r_sep, r_cd = ref_timers(float(bank.t_arm_s[lane]), s, hw)
    for name, r, b_ in (("sep", r_sep, bank.t_sep_fire_s[lane]), ("cd", r_cd, bank.t_cd_fire_s[lane])):
        if not (-1e-12 <= r - b_ <= US + 1e-9):  # the grid point may sit on the edge
            return f"{name}: ref {r!r} bank {b_!r}"
    return None


@pytest.mark.parametrize("mode", ["continuous", "sampled", "sampled_noisy"])
def test_randomized_against_brute_force_reference(mode):
    rng = np.random.default_rng({"continuous": 11, "sampled": 12, "sampled_noisy": 13}[mode])
    n_cases, n_armed, n_dwell_resets = 40, 0, 0
    done = 0
    while done < n_cases:
        s, hw, prof, T = _random_case(rng, sampled=mode != "continuous", noisy=mode == "sampled_noisy")
        if _dwell_ambiguous(prof, s, hw):
            continue
        bank = TimerBank(1, s, hw)
        drive_lane(bank, 0, prof, T)
        err = _check_against_reference(bank, 0, s, hw, prof, T)
        assert err is None, (err, s, hw)
        assert kinds(bank.events).count("armed") <= 1
        n_armed += bank.state[0] == CHUTE
        n_dwell_resets += kinds(bank.events).count("dwell_reset")
        done += 1
    assert n_armed >= n_cases // 2
    if mode == "continuous":
        assert n_dwell_resets > 0  # dwell resets were really exercised


def test_reference_comparison_can_fail():
    """The harness detects a wrong bank: bank and reference disagree on the hardware."""
    rng = np.random.default_rng(99)
    s, hw, prof, T = _random_case(rng)
    s = TimerSettings(threshold_g=s.threshold_g, t_sep_s=0.3, t_cd_s=0.3)
    hw = HardwareModel(threshold_offset_g=0.0)
    wrong = [HardwareModel(clock_drift_ppm=1000.0), HardwareModel(clock_tick_s=1e-3),
             HardwareModel(threshold_offset_g=0.01), HardwareModel(dwell_s=2e-6)]
    bank = TimerBank(1, s, hw)
    drive_lane(bank, 0, prof, T)
    assert bank.state[0] == CHUTE
    assert _check_against_reference(bank, 0, s, hw, prof, T) is None
    for w in wrong:
        b = TimerBank(1, s, w)
        drive_lane(b, 0, prof, T)
        if w.clock_tick_s and abs(b.t_sep_fire_s[0] - bank.t_sep_fire_s[0]) < 2e-6:
            continue  # landed on an edge by chance
        assert _check_against_reference(b, 0, s, hw, prof, T) is not None, w


def test_committed_commands_are_the_fire_times_once_armed():
    """An armed lane's commands are fixed (the deadlines on its clock): committed_commands_s gives
    exactly the times on_time later fires them at, whenever it is called; nothing is committed
    before the arming, and a fired command is no longer pending."""
    hw = [HardwareModel(), HardwareModel(clock_tick_s=0.01, clock_drift_ppm=-250.0),
          HardwareModel(dwell_s=0.002, threshold_offset_g=0.5)]
    b = TimerBank(3, [PAPER, TimerSettings(35.0, 0.0, 3.0), PAPER], hw)
    sep, cd = b.committed_commands_s(np.arange(3))
    assert np.isinf(sep).all() and np.isinf(cd).all()
    b.on_crossing(np.arange(3), np.array([1.0, 1.25, 1.5]), 1)
    sep, cd = b.committed_commands_s(np.arange(3))
    # lane 2 dwells: not armed yet, nothing committed; lane 1 (t_sep_s = 0) separates on its
    # clock's next tick edge
    assert 1.25 < sep[1] < 1.27 and np.isinf(sep[2]) and np.isinf(cd[2])
    b.on_time([2], b.next_time_s()[2])                       # the dwell ends: armed
    s2, c2 = b.committed_commands_s([2])
    fired = b.on_time(np.arange(3), np.array([30.0, 30.0, 30.0]))   # late: everything fires
    t = {(e.lane, e.kind): e.t_s for e in fired}
    assert t[(0, "separation")] == sep[0] and t[(0, "chute")] == cd[0]
    assert t[(1, "separation")] == sep[1] and t[(1, "chute")] == cd[1]
    assert t[(2, "separation")] == s2[0] and t[(2, "chute")] == c2[0]
    assert cd[1] == b.t_cd_fire_s[1] != 4.25                   # the tick and the drift are in it
    sep, cd = b.committed_commands_s(np.arange(3))
    assert np.isinf(sep).all() and np.isinf(cd).all()


def _tick_ceil_numpy(x, tick):
    """The tick rounding written with numpy's own rounding (np.round: half to even, np.spacing,
    np.ceil): the reference the scalar arithmetic of tick_ceil_s must equal bit for bit."""
    if tick == 0.0:
        return x
    q = x / tick
    k = np.round(q)
    tol = max(1e-12, 4.0 * float(np.spacing(abs(x))))
    return float((k if abs(x - k * tick) <= tol else np.ceil(q)) * tick)


def test_tick_ceil_s_equals_numpy_rounding_bit_for_bit():
    """tick_ceil_s is plain scalar arithmetic (the flight kernel compiles it): it gives what
    numpy's rounding gives, bit for bit, on edges, near edges, half-way between and anywhere."""
    rng = np.random.default_rng(7)
    for _ in range(20000):
        tick = float(rng.choice([1e-3, 0.01, 0.1, 0.005, 0.0625, 1e-13]))
        x = float(rng.uniform(-3.0, 5000.0))
        r = rng.random()
        if r < 0.3:
            x = round(x / tick) * tick + float(rng.normal(0.0, 2e-12))
        elif r < 0.4:
            x = (math.floor(x / tick) + 0.5) * tick
        assert tick_ceil_s(x, tick) == _tick_ceil_numpy(x, tick), (x, tick)
    assert tick_ceil_s(1.25, 0.0) == 1.25
    np.testing.assert_array_equal(tick_ceil(np.array([0.0011, 2.6]), np.array([1e-3, 1e-3])),
                                  [tick_ceil_s(0.0011, 1e-3), tick_ceil_s(2.6, 1e-3)])


def test_fire_times_s_are_the_banks_deadlines():
    """fire_times_s (the one implementation of the deadlines) is what the bank arms with."""
    hw = HardwareModel(clock_tick_s=0.01, clock_drift_ppm=-250.0)
    b = TimerBank(1, PAPER, hw)
    b.on_crossing([0], 3.3, 1)
    f = 1.0 + hw.clock_drift_ppm * 1e-6
    tau_s, tau_c, due_s, due_c = fire_times_s(3.3, f, 0.01, PAPER.t_sep_s, PAPER.t_cd_s)
    assert (b.tau_sep_s[0], b.tau_cd_s[0]) == (tau_s, tau_c)
    assert b.committed_commands_s([0]) == (np.array([due_s]), np.array([due_c]))
    assert fire_times_s(10.0, 1.0, 0.0, PAPER.t_sep_s, PAPER.t_cd_s)[2:] == ideal_fire_times(10.0, PAPER)


def test_arming_plan():
    """arming_plan: the lanes whose next rising crossing arms them at that instant (continuous
    switch without dwell, open, timer SAFE) and the constants of their deadlines; a crossing of
    such a lane arms it with fire_times_s of the crossing time and those constants."""
    hw = [HardwareModel(), HardwareModel(clock_tick_s=0.01, clock_drift_ppm=120.0, bias_g=0.5),
          HardwareModel(dwell_s=0.002), HardwareModel(sample_rate_hz=1000.0)]
    s = [PAPER, TimerSettings(30.0, 0.0, 3.0), PAPER, PAPER]
    b = TimerBank(4, s, hw)
    arms, consts = b.arming_plan()
    assert arms.tolist() == [True, True, False, False]
    np.testing.assert_array_equal(consts[:, 1], [1.0 + 120e-6, 0.01, 0.0, 3.0])
    consts[:, 1] = 0.0                      # a copy: the bank's own constants are untouched
    assert b.arming_plan()[1][3, 1] == 3.0
    ev = b.on_crossing([0, 1], [2.0, 2.5], 1)
    assert b.arming_plan()[0].tolist() == [False, False, False, False]
    c = b.arming_plan()[1]
    due = fire_times_s(2.5, *c[:, 1])
    assert [e.kind for e in ev] == ["armed", "armed"]
    assert b.committed_commands_s([1]) == (np.array([due[2]]), np.array([due[3]]))
    assert 2.5 < due[2] <= 2.51            # t_sep_s = 0: the clock's next tick edge
    ok, _ = b.load(2, TimerSettings(40.0, 1.0, 2.0))
    assert ok and b.arming_plan()[1][2, 2] == 1.0


def test_a_bank_remembers_only_passes_of_the_very_objects():
    """A bank does not validate again an object that passed before (the same object): an equal
    value of a refused type (True for 1, a float seed) is still refused, worded by the validator,
    a refusal is never remembered, and the same settings are judged again under other limits."""
    import nrv_timers.core as core
    hw = HardwareModel(seed=1)
    TimerBank(1, TimerSettings(), hw)
    assert any(any(o is hw for o in objs) for objs in core._PASSED.values())
    TimerBank(1, TimerSettings(), hw)
    for hw, field in ((HardwareModel(seed=True), "seed"), (HardwareModel(seed=1.0), "seed"),
                      (HardwareModel(bias_g=True), "bias_g")):
        for _ in range(2):
            with pytest.raises(SettingsError) as ei:
                TimerBank(1, TimerSettings(), hw)
            assert ei.value.field == field
    TimerBank(1, TimerSettings(t_sep_s=2.0), HardwareModel())
    with pytest.raises(SettingsError) as ei:
        TimerBank(1, TimerSettings(t_sep_s=2.0), HardwareModel(), SettingsLimits(t_sep_s=(3.0, 4.0)))
    assert ei.value.field == "t_sep_s"          # the same settings against other limits
    with pytest.raises(SettingsError):
        TimerBank(1, TimerSettings(t_sep_s=math.nan), HardwareModel())


def test_a_fresh_switch_caches_what_refresh_gives():
    """The switch's next time and watch direction as built equal what refresh() computes for every
    lane (continuous, dwelling kind, sampled, noisy)."""
    from nrv_sim.gswitch import GSwitch
    hws = [HardwareModel(), HardwareModel(dwell_s=0.01), HardwareModel(sample_rate_hz=500.0),
           HardwareModel(sample_rate_hz=1000.0, noise_sigma_g=0.3, dwell_s=0.002, seed=3)]
    sw = GSwitch(len(hws), 35.0, hws)
    built = (sw.next_time_s().copy(), sw.watch_level_g()[1].copy())
    sw.refresh(np.arange(len(hws)))
    np.testing.assert_array_equal(built[0], sw.next_time_s())
    np.testing.assert_array_equal(built[1], sw.watch_level_g()[1])
    np.testing.assert_array_equal(built[0], [np.inf, np.inf, 0.0, 0.0])
    np.testing.assert_array_equal(built[1], [1, 1, 0, 0])


@pytest.mark.parametrize("hw", [HardwareModel(), HardwareModel(clock_tick_s=0.01, clock_drift_ppm=80.0),
                                HardwareModel(dwell_s=0.02)])
@pytest.mark.parametrize("t_sep", [0.0, 2.5])
def test_on_crossing_until_equals_the_crossing_then_the_time(hw, t_sep):
    """One lane: on_crossing_until gives the events and the state that on_crossing followed by
    on_time give, for every time reached (before, at and after each deadline)."""
    s = TimerSettings(t_sep_s=t_sep, t_cd_s=8.0)
    for until in (10.0, 10.0 + t_sep, 10.0 + t_sep + 0.01, 10.02 + t_sep + 8.0, 40.0):
        a, b = TimerBank(1, s, hw), TimerBank(1, s, hw)
        ev_a = a.on_crossing(np.array([0]), 10.0, 1.0) + a.on_time(np.array([0]), until)
        ev_b = b.on_crossing_until(np.array([0]), 10.0, 1.0, until)
        assert ev_a == ev_b and a.events == b.events
        for f in ("state", "t_arm_s", "t_sep_fire_s", "t_cd_fire_s", "next_time_s"):
            va, vb = getattr(a, f), getattr(b, f)
            np.testing.assert_array_equal(va() if callable(va) else va, vb() if callable(vb) else vb)
        np.testing.assert_array_equal(a.watch_level_g()[1], b.watch_level_g()[1])
    b = TimerBank(1, s, hw)
    with pytest.raises(ValueError, match="until_s"):
        b.on_crossing_until(np.array([0]), 10.0, 1.0, 9.0)
    sampled = TimerBank(1, s, HardwareModel(sample_rate_hz=100.0))
    with pytest.raises(ValueError, match="ax_true_g is required"):
        sampled.on_crossing_until(np.array([0]), 0.5, 1.0, 1.0)


@pytest.mark.parametrize("n", [1, 3])
def test_a_switch_from_the_fresh_columns_equals_the_general_build(n):
    """A bank of lanes sharing one hardware model is built from the columns the general build gave
    a lane of that model (``gswitch._FRESH``): every array of the switch equal to the general
    build's, for each kind of model and threshold; a noisy model is built the general way."""
    from nrv_sim import gswitch
    from nrv_sim.gswitch import GSwitch
    names = ("_offset", "_dwell", "_rate", "_sigma", "_bias", "_dwell_start", "_dwell_end", "_threshold_g",
             "_close_level", "_level", "_next", "_seed", "_k_last", "_missed", "_noise_slot", "_sampled", "_cont",
             "_has_dwell", "_closed", "_dir", "_noise_base", "_noise_buf")
    hws = [HardwareModel(), HardwareModel(dwell_s=0.01, threshold_offset_g=-0.5, bias_g=0.25),
           HardwareModel(sample_rate_hz=500.0, seed=7), HardwareModel(clock_tick_s=0.01, clock_drift_ppm=80.0),
           HardwareModel(sample_rate_hz=1000.0, noise_sigma_g=0.3, seed=3)]
    th = np.array([35.0, 12.5, 40.0][:n])
    for hw in (h.switch for h in hws):
        gswitch._FRESH.pop(id(hw), None)
        made = [GSwitch(n, th, hw) for _ in range(2)]        # the first fills the memory, the second uses it
        ref = GSwitch.__new__(GSwitch)
        ref._build(th.copy(), [hw] * n)
        assert gswitch._FRESH[id(hw)][0] is hw
        assert (gswitch._FRESH[id(hw)][1] is None) == (hw.noise_sigma_g > 0)
        for sw in made:
            for a in names:
                va, vr = getattr(sw, a), getattr(ref, a)
                assert va.dtype == vr.dtype and va.shape == vr.shape, (hw, a)
                np.testing.assert_array_equal(va, vr, err_msg=f"{hw} {a}")
            assert sw._noise_B == ref._noise_B and len(sw._rngs) == len(ref._rngs)
        # the lanes are independent copies: closing one leaves the memory's columns as they were
        made[1]._close(np.array([0]))
        assert GSwitch(n, th, hw).closed.sum() == 0


@pytest.mark.parametrize("n", [True, np.True_, 0, -1, 1.0, "2", None])
def test_a_bank_refuses_a_lane_count_that_is_not_a_positive_integer(n):
    with pytest.raises(ValueError, match="need an integer >= 1"):
        TimerBank(n, PAPER)


@pytest.mark.parametrize("n", [2, np.int64(2)])
def test_a_bank_takes_an_integer_lane_count(n):
    assert TimerBank(n, PAPER).n == 2


# ============================================================ the sensor model as data (issue 11)


def _switch_state(b, caches=True):
    """Every array of the bank's switch (its next time, a cache of the sample count, unless
    ``caches`` is False) and the timer's state."""
    sw = b.switch
    return [a.copy() for a in (sw._offset, sw._dwell, sw._rate, sw._sigma, sw._bias, sw._dwell_start,
                               sw._dwell_end, sw._threshold_g, sw._close_level, sw._level,
                               sw._next if caches else np.zeros(0), sw._seed,
                               sw._missed, sw._noise_slot, sw._sampled, sw._cont, sw._has_dwell, sw._closed,
                               sw._dir, sw._noise_buf, sw._noise_base)] + [b.timer._state.copy()]


def _plan_draw(b, lane):
    """The next sample's index, its draw (0 without noise; None beyond the switch's block) and
    whether a run is in progress, as the sampling plan gives them."""
    sint, sflt, noise, _ = b.sampling_plan()
    k = int(sint[1, lane]) + 1
    z = 0.0
    if sflt[2, lane] > 0.0:
        off = k - int(sint[3, lane])
        z = float(noise[sint[2, lane], off]) if 0 <= off < noise.shape[1] else None
    return k, z, not math.isnan(b.switch._dwell_start[lane]), sflt[:, lane]


@pytest.mark.parametrize("seed", range(6))
def test_quiet_sample_is_the_switchs_own_rule(seed):
    """nrv_sim.accelerometer.quiet_sample (the rule the flight kernel compiles) says a sample is quiet
    exactly when the switch, given it, changes nothing but its count of samples and makes no event:
    random hardware (bias, offset, noise, dwell), accelerations around the closing level."""
    rng = np.random.default_rng(seed)
    hw = HardwareModel(sample_rate_hz=float(rng.choice([100.0, 1000.0])), bias_g=float(rng.uniform(-2, 2)),
                       threshold_offset_g=float(rng.uniform(-1, 1)), noise_sigma_g=float(rng.choice([0.0, 1.2])),
                       dwell_s=float(rng.choice([0.0, 0.02])), seed=int(rng.integers(1000)))
    b = TimerBank(1, PAPER, hw)
    quiet_seen = loud_seen = 0
    for j in range(3000):
        if b.locked()[0]:               # closed: a fresh switch
            b = TimerBank(1, PAPER, hw)
        k, z, in_run, (rate, bias, sigma, level) = _plan_draw(b, 0)
        ax = float(rng.uniform(level - bias - 3.0, level - bias + (1.0 if rng.random() < 0.2 else -0.5)))
        q = None if z is None else quiet_sample(ax, bias, sigma, z, level, in_run)
        before = _switch_state(b, caches=False)
        ev = b.on_time(0, k / rate, ax)
        after = _switch_state(b, caches=False)
        same = len(ev) == 0 and all(np.array_equal(x, y, equal_nan=True) for x, y in zip(before, after))
        assert int(b.switch._k_last[0]) == k
        if q is None:
            continue
        if q:
            quiet_seen += 1
            assert same, (j, ax, ev)
        elif not in_run:
            loud_seen += 1
            assert not same, (j, ax)          # a run starts or the switch closes
    assert quiet_seen > 500 and loud_seen > 20, (quiet_seen, loud_seen)


def test_sensed_g_is_the_switchs_sensed_value():
    """The scalar sensed value (the kernel's) equals the switch's own vectorised one, the code its
    samples run (nrv_sim.gswitch.sensed_values), bit for bit, noisy and not; and a sampled switch
    closes on the first sample whose sensed value reaches its level."""
    from nrv_sim.gswitch import sensed_values
    rng = np.random.default_rng(4)
    ax, bias, sig, z = rng.normal(35, 3, 2000), rng.uniform(-2, 2, 2000), rng.uniform(0, 2, 2000), rng.normal(0, 1, 2000)
    sig[::3] = 0.0
    drawn = []
    vec = sensed_values(ax, bias, sig, lambda m: (drawn.append(int(m.sum())), z[m])[1])
    assert drawn == [int((sig > 0).sum())]                  # only the noisy samples draw
    assert [sensed_g(*v) for v in zip(ax, bias, sig, z)] == vec.tolist()
    assert sensed_values(ax, bias, np.zeros_like(sig), lambda m: 1 / 0).tolist() == (ax + bias).tolist()


@pytest.mark.parametrize("hw", [HardwareModel(sample_rate_hz=1000.0),
                                HardwareModel(sample_rate_hz=500.0, noise_sigma_g=0.8, bias_g=0.3, seed=3),
                                HardwareModel(sample_rate_hz=250.0, dwell_s=0.02, noise_sigma_g=0.5, seed=8)])
def test_took_samples_equals_on_time_with_the_quiet_samples(hw):
    """A simulator that takes the quiet samples itself and reports them with took_samples leaves the
    bank exactly as on_time with those samples would (every array, the last call time, the next
    times); both then arm on the same sample with the same events. Noise blocks are refilled by the
    switch (a draw beyond the block is not the simulator's)."""
    a, b = TimerBank(2, PAPER, hw), TimerBank(2, PAPER, hw)
    ax = lambda t: 20.0 + 8.0 * t          # noqa: E731 - rises through the closing level at ~1.9 s
    lanes = np.arange(2)
    events_a, events_b = [], []
    for _ in range(3000):
        if a.locked().all():
            break
        sint, sflt, noise, next_s = b.sampling_plan()
        assert (next_s[sint[0] != 0] == np.inf).all()      # nothing else due while the switch samples
        took = []
        for i in lanes:
            if b.locked()[i]:
                continue
            k, z, in_run, (rate, bias, sigma, level) = _plan_draw(b, i)
            t = k / rate
            if sint[0, i] and z is not None and quiet_sample(ax(t), bias, sigma, z, level, in_run):
                took.append((i, k))
            else:
                events_b += b.on_time(i, t, ax(t))
        if took:
            b.took_samples([i for i, _ in took], [k for _, k in took])
        for i in lanes:
            if not a.locked()[i]:
                t = (a.switch._k_last[i] + 1) / a.switch._rate[i]
                events_a += a.on_time(i, t, ax(t))
        for x, y in zip(_switch_state(a), _switch_state(b)):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(a._t_last, b._t_last)
        np.testing.assert_array_equal(a.next_time_s(), b.next_time_s())
        np.testing.assert_array_equal(a.switch._k_last, b.switch._k_last)
    assert a.locked().all() and b.locked().all()
    assert events_a == events_b and any(e.kind == "armed" for e in events_a)


def test_took_samples_refuses_what_it_cannot_be():
    b = TimerBank(3, PAPER, [HardwareModel(sample_rate_hz=100.0), HardwareModel(), HardwareModel(sample_rate_hz=100.0)])
    b.on_time([0, 2], 0.0, 1.0)
    with pytest.raises(ValueError, match="not sampled"):
        b.took_samples([1], [5])
    with pytest.raises(ValueError, match="go back"):
        b.took_samples([0], [-1])
    b.took_samples([0, 2], [3, 4])
    assert b.switch._k_last[[0, 2]].tolist() == [3, 4]
    assert b.next_time_s()[[0, 2]].tolist() == [0.04, 0.05]
    b.on_time(0, 0.04, 40.0)              # closes: the simulator may not sample it any more
    assert b.sampling_plan()[0][0].tolist() == [0, 0, 1]
    with pytest.raises(ValueError, match="closed"):
        b.took_samples([0], [9])
