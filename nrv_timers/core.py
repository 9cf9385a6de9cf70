"""Onboard NRV timer logic (g-switch + separation timer + chute timer), vectorised.

This module is the ONLY implementation of the timer logic.  It is used by the
offline batch integrator (``nrv_sim.batch``, N lanes = N trajectories at once)
and, with ``n=1``, by the ROS 2 timer node.  It never imports rclpy and never
looks at altitude or velocity: its only inputs are the *sensed axial
acceleration* (via the crossing / sample calls below) and the timer's own clock.

Hardware (paper, Table 3): a g-switch closes (state ARMED, latched) when the
sensed axial acceleration reaches ``threshold_g`` (35 g); the separation command
fires ``t_sep_s`` (2.5 s) after arming; the chute command fires ``t_cd_s``
(8.14 s) after the separation command.

States (``TimerState``): SAFE -> ARMED -> SEPARATED -> CHUTE.  Transitions only go
forward; ARMED is latched (never a second arming).

Time bases
----------
* ``t`` = true simulation time [s]; power-on at ``t = 0``.  Every time the bank
  reports (``t_arm_s``, ``t_sep_fire_s``, ``t_cd_fire_s``, event stamps,
  ``next_time_s()``) is true time.
* ``tau`` = the timer's own clock: ``tau = t * (1 + clock_drift_ppm*1e-6)``.
  Tick edges are at ``k * clock_tick_s`` of ``tau`` (k integer, counted from power-on).

Hardware model (``HardwareModel``, all zero = the paper's ideal model)
------------------------------------------------------------------------
* closing level (sensed) ``L = threshold_g + threshold_offset_g``; sensed
  acceleration = ``ax_true + bias_g (+ noise)``.  In terms of the TRUE axial
  acceleration the simulator computes, the watch level is ``L - bias_g``.  The
  switch condition is ``sensed >= L`` (reaching the level counts).
* Continuous g-switch (``sample_rate_hz == 0``): the simulator locates crossings of
  ``watch_level_g()`` and reports them with ``on_crossing``.
    - ``dwell_s == 0``: ARMED exactly at the rising crossing time.
    - ``dwell_s > 0``: a rising crossing at ``t_c`` starts a dwell
      (``dwell_start``); if no falling crossing occurs before ``t_c + dwell_s`` the
      switch latches at exactly ``t_c + dwell_s`` (the simulator gets that time from
      ``next_time_s()`` and calls ``on_time``).  A falling crossing strictly before
      the dwell end resets the dwell (``dwell_reset``; watch direction back to +1).
      TIE RULE: a falling crossing at (within 1e-12 s of) the dwell end ARMS: the
      signal was ``>= L`` on the whole closed interval ``[t_c, t_c + dwell_s]``
      (at a crossing instant the signal equals the level).  Same "ties fire" rule
      as the deadlines.
    - The bank does not re-check the acceleration at the dwell end: it relies on
      the simulator reporting falling crossings.
    - The bank assumes the signal starts below the level.  If it may not (start of
      a simulation, after ``load``), call ``sync_level(lanes, t, ax_true_g)``,
      which treats a disagreement as a crossing at ``t``.
* Sampled accelerometer (``sample_rate_hz > 0``): samples at true times
  ``t_k = k / sample_rate_hz``, k = 0, 1, 2, ...; the logic acts on samples only
  (``watch_level_g`` direction 0 for these lanes; ``on_crossing`` ignores them).
  ``next_time_s()`` gives the next sample time (strictly after the last processed
  sample) while the lane is SAFE; sampling stops once ARMED (the switch is
  latched).  Sensed sample = ``ax_true_g + bias_g + noise_sigma_g * z_k`` with
  ``z_k`` the k-th draw of ``np.random.default_rng([seed, lane]).standard_normal``
  (deterministic: the k-th sample of a lane always gets the same ``z_k``, however
  the calls are split).  A *run* is a sequence of consecutive samples with
  ``sensed >= L``; the first sample of a run counts at its own time.  ARMED at the
  first sample ``t_k`` with ``t_k - t_run_start >= dwell_s`` (1e-12 s tolerance).
  Hence ``dwell_s == 0`` arms on the first qualifying sample, and any
  ``dwell_s > 0`` rejects a one-sample spike (a spike of m samples is rejected when
  ``dwell_s > (m-1)/rate``).  ``dwell_start``/``dwell_reset`` events are logged for
  runs only when ``dwell_s > 0``.
    - ``on_time`` should be called exactly at the sample time with the true
      acceleration at that time.  If it is called late, the supplied acceleration
      is used for the LATEST due sample; the earlier due samples are counted as
      missed (``samples_missed``), still consume their noise draws, and break a
      run in progress (``dwell_reset`` with detail "missed ...").
* Deadlines (timer clock, computed once at arming; settings are locked then):
  ``tau_arm = t_arm * (1 + d)``; ``tau_sep = tick_ceil(tau_arm + t_sep_s)``;
  ``tau_cd = tick_ceil(tau_sep + t_cd_s)``; true time = ``tau / (1 + d)``.
  ``tick_ceil`` = first tick edge at or after the value; a value within 1e-12 s
  (or 4 ulp) of an edge counts as ON the edge (robust to float noise).  With the
  ideal model the fire times are bit-identical to ``ideal_fire_times``.  One function computes
  them, ``fire_times_s`` (scalar arithmetic): ``TimerLogic.arm`` calls it per lane, and the flight
  kernel compiles the same function to arm a lane at a located crossing itself
  (``TimerBank.arming_plan`` says which lanes it may).
* Dwell and sampling are in true time (the switch and the accelerometer are not
  driven by the timer clock).

Calling protocol
----------------
* ``on_time(lanes, t, ax_true_g)`` must be called at (or after) ``next_time_s()``.
  Everything due at ``<= t + 1e-12`` is processed, in time order, each event
  stamped with ITS OWN time (not the call time): e.g. a late call with both
  deadlines due fires separation then chute, stamped with their deadlines.  A
  deadline exactly equal to ``t`` fires (ties fire).  ``t_sep_s == 0`` fires the
  separation in the same call as the arming.
* ``on_crossing(lanes, t, direction)``: the simulator located a crossing of the
  watch level exactly at ``t``.  Time events due at ``<= t`` are processed first
  (so separation/chute events can also come out of ``on_crossing``), then the
  crossing, then anything the crossing made due (arming with ``t_sep_s == 0``).
  Crossings that do not match the watch direction are ignored.
* ``lanes`` = integer index array (unique within a call) or scalar, or a boolean
  mask of length n; ``t_s``, ``direction``, ``ax_true_g`` are scalars or arrays
  matching ``lanes`` (each lane may be at its own time).  Calling ``on_time`` for
  lanes with nothing due is a cheap no-op.
* Per lane, call times must not go backwards (``ValueError``).
* Both ``on_*`` return ALL events of the call, sorted by time; the fired commands
  are the events of kind ``"separation"`` / ``"chute"``.
* ``load``: refused when invalid (reason = ``"field=value: reason"``), when the lane
  is not SAFE (``"locked: ARMED at t=... s"``) and also while the g-switch is
  dwelling (``"busy: dwelling since t=... s"``) because the dwell was started
  against the old level.
"""

from __future__ import annotations

import enum
import math
import numbers
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

__all__ = [
    "TimerState",
    "TimerSettings",
    "HardwareModel",
    "SettingsLimits",
    "SettingsError",
    "TimerEvent",
    "TimerLogic",
    "CLOCK_FIELDS",
    "SWITCH_FIELDS",
    "check_lanes",
    "check_level",
    "validate_settings",
    "validate_hardware",
    "ideal_fire_times",
    "tick_ceil",
    "tick_ceil_s",
    "fire_times_s",
    "TIME_TOL_S",
    "EVENT_KINDS",
    "COMMAND_KINDS",
]

#: absolute time tolerance [s] for "due" tests, tick edges and dwell ends
TIME_TOL_S = 1e-12
#: maximum |clock drift| [ppm] (exclusive)
MAX_DRIFT_PPM = 1e5
#: physical ranges of the hardware model (inclusive): a timer resolves at least 0.1 s, a
#: g-switch latches within 1 s, a sampled accelerometer runs at 10 Hz .. 20 kHz (0 = analog),
#: noise, bias and threshold tolerance are within 20 g of a ~35 g switch. Outside them a run
#: would never arm or would take minutes (a 1 MHz accelerometer), so they are refused.
HARDWARE_LIMITS = {
    "clock_tick_s": (0.0, 0.1),
    "dwell_s": (0.0, 1.0),
    "sample_rate_hz": (10.0, 20000.0),
    "noise_sigma_g": (0.0, 20.0),
    "bias_g": (-20.0, 20.0),
    "threshold_offset_g": (-20.0, 20.0),
}

EVENT_KINDS = (
    "settings_accepted",
    "settings_refused",
    "armed",
    "dwell_start",
    "dwell_reset",
    "separation",
    "chute",
)
COMMAND_KINDS = ("separation", "chute")
# tie-break order of events with equal time within one lane
_KIND_ORDER = {
    "settings_accepted": 0,
    "settings_refused": 0,
    "dwell_reset": 1,
    "dwell_start": 2,
    "armed": 3,
    "separation": 4,
    "chute": 5,
}


class TimerState(enum.IntEnum):
    SAFE = 0
    ARMED = 1
    SEPARATED = 2
    CHUTE = 3  # both commands fired


# the states as plain ints for the array code (an enum member's lookup and conversion cost ~1 us
# at every use, and the logic uses them a dozen times per call)
_SAFE, _ARMED, _SEPARATED, _CHUTE = (int(x) for x in TimerState)


@dataclass(frozen=True)
class TimerSettings:
    threshold_g: float = 35.0
    t_sep_s: float = 2.5
    t_cd_s: float = 8.14
    design_id: str = ""


@dataclass(frozen=True)
class HardwareModel:
    """Non-ideal hardware; all zero = the paper's ideal model. Two parts: the timer's clock
    (``CLOCK_FIELDS``: the flight software's hardware, :class:`TimerLogic`) and the g-switch with
    its accelerometer (``SWITCH_FIELDS``: :class:`nrv_timers.gswitch.GSwitch`, simulation side)."""

    clock_tick_s: float = 0.0
    clock_drift_ppm: float = 0.0
    threshold_offset_g: float = 0.0
    dwell_s: float = 0.0
    sample_rate_hz: float = 0.0
    noise_sigma_g: float = 0.0
    bias_g: float = 0.0
    seed: int = 0


#: the hardware model's fields of the timer's clock (the timer node's) and of the g-switch
CLOCK_FIELDS = ("clock_tick_s", "clock_drift_ppm")
SWITCH_FIELDS = ("threshold_offset_g", "dwell_s", "sample_rate_hz", "noise_sigma_g", "bias_g", "seed")


@dataclass(frozen=True)
class SettingsLimits:
    """Inclusive (lo, hi) ranges for the loadable settings."""

    threshold_g: tuple[float, float] = (5.0, 100.0)
    t_sep_s: tuple[float, float] = (0.0, 60.0)
    t_cd_s: tuple[float, float] = (0.001, 300.0)


class SettingsError(ValueError):
    """A refused setting / hardware parameter.  ``str()`` is one line ``field=value: reason``."""

    def __init__(self, field: str, value, reason: str):
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(self.__str__())

    def __str__(self) -> str:
        v = repr(self.value) if isinstance(self.value, str) else str(self.value)
        return f"{self.field}={v}: {self.reason}".replace("\n", " ")

    def __reduce__(self):
        return (SettingsError, (self.field, self.value, self.reason))


class TimerEvent(NamedTuple):
    """One event of the timers (immutable; a named tuple: a batch makes a few per lane, and a
    frozen dataclass cost 3-4x more to create, ~1.4 us each)."""

    lane: int
    t_s: float
    kind: str
    detail: str = ""


# ----------------------------------------------------------------------------- validation


def _check_real(field: str, value) -> float:
    if type(value) is float and math.isfinite(value):     # the usual case, judged at once
        return value
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise SettingsError(field, value, "not a number")
    v = float(value)
    if not math.isfinite(v):
        raise SettingsError(field, value, "not finite")
    return v


def _check_limits(limits: SettingsLimits) -> None:
    for f in ("threshold_g", "t_sep_s", "t_cd_s"):
        pair = getattr(limits, f)
        try:
            lo, hi = float(pair[0]), float(pair[1])
        except Exception:
            raise SettingsError(f"limits.{f}", pair, "not a (lo, hi) pair") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise SettingsError(f"limits.{f}", pair, "need finite lo <= hi")


def validate_settings(s: TimerSettings, limits: SettingsLimits = SettingsLimits()) -> None:
    """Raise ``SettingsError`` naming the offending field, else return None.

    Each value must be a finite real number within the inclusive limits; in any
    case ``t_sep_s >= 0`` and ``t_cd_s > 0``; ``design_id`` must be a str.
    """
    if type(s) is TimerSettings and type(limits) is SettingsLimits and (_check_limits, id(limits)) in _PASSED:
        # the usual case judged at once: three floats inside limits that passed (finite, lo <= hi);
        # anything else (a nan fails every comparison) goes through the checks below, which word it
        th, ts, tc = s.threshold_g, s.t_sep_s, s.t_cd_s
        if type(th) is float and type(ts) is float and type(tc) is float and type(s.design_id) is str:
            (lo_g, hi_g), (lo_s, hi_s), (lo_c, hi_c) = limits.threshold_g, limits.t_sep_s, limits.t_cd_s
            if 0.0 < th and lo_g <= th <= hi_g and 0.0 <= ts and lo_s <= ts <= hi_s and 0.0 < tc and lo_c <= tc <= hi_c:
                return
    if not isinstance(s, TimerSettings):
        raise SettingsError("settings", type(s).__name__, "not a TimerSettings")
    _once(_check_limits, limits)
    for f in ("threshold_g", "t_sep_s", "t_cd_s"):
        v = _check_real(f, getattr(s, f))
        if f == "t_sep_s" and v < 0.0:
            raise SettingsError(f, getattr(s, f), "must be >= 0")
        if f == "t_cd_s" and v <= 0.0:
            raise SettingsError(f, getattr(s, f), "must be > 0")
        if f == "threshold_g" and v <= 0.0:
            raise SettingsError(f, getattr(s, f), "must be > 0")
        lo, hi = getattr(limits, f)
        if not (lo <= v <= hi):
            raise SettingsError(f, getattr(s, f), f"out of range [{lo:g}, {hi:g}]")
    if not isinstance(s.design_id, str):
        raise SettingsError("design_id", s.design_id, "not a str")


def validate_hardware(hw: HardwareModel) -> None:
    """Raise ``SettingsError`` naming the offending field, else return None."""
    if not isinstance(hw, HardwareModel):
        raise SettingsError("hardware", type(hw).__name__, "not a HardwareModel")
    for f in ("clock_tick_s", "dwell_s", "sample_rate_hz", "noise_sigma_g"):
        v = _check_real(f, getattr(hw, f))
        if v < 0.0:
            raise SettingsError(f, getattr(hw, f), "must be >= 0")
    d = _check_real("clock_drift_ppm", hw.clock_drift_ppm)
    if not abs(d) < MAX_DRIFT_PPM:
        raise SettingsError("clock_drift_ppm", hw.clock_drift_ppm, f"|drift| must be < {MAX_DRIFT_PPM:g} ppm")
    _check_real("threshold_offset_g", hw.threshold_offset_g)
    _check_real("bias_g", hw.bias_g)
    for f, (lo, hi) in HARDWARE_LIMITS.items():
        v = float(getattr(hw, f))
        if f == "sample_rate_hz" and v == 0.0:
            continue
        if not (lo <= v <= hi):
            extra = " or 0 (analog)" if f == "sample_rate_hz" else ""
            raise SettingsError(f, getattr(hw, f), f"out of the physical range [{lo:g}, {hi:g}]{extra}")
    if float(hw.noise_sigma_g) > 0.0 and float(hw.sample_rate_hz) == 0.0:
        raise SettingsError("noise_sigma_g", hw.noise_sigma_g, "noise needs a sampled accelerometer (sample_rate_hz > 0)")
    if isinstance(hw.seed, (bool, np.bool_)) or not isinstance(hw.seed, numbers.Integral):
        raise SettingsError("seed", hw.seed, "not an integer")
    if int(hw.seed) < 0:
        raise SettingsError("seed", hw.seed, "must be >= 0")


def check_level(threshold_g: float, hw: HardwareModel) -> None:
    """The switch closes at threshold_g + threshold_offset_g (sensed): refused unless > 0."""
    if not float(threshold_g) + float(hw.threshold_offset_g) > 0.0:
        raise SettingsError(
            "threshold_offset_g",
            hw.threshold_offset_g,
            f"closing level threshold_g + offset = {float(threshold_g) + float(hw.threshold_offset_g):g} g must be > 0",
        )


_PLAIN_REAL = (float, int)


def _plain_reals(objs, field: str):
    """(values as a float array, mask of objects whose value is a plain int or float): the values
    a vectorised check may judge; any other type is left to the one-object validator."""
    vals = [getattr(o, field) for o in objs]
    plain = np.fromiter((type(v) in _PLAIN_REAL for v in vals), bool, len(vals))
    arr = np.array([v if p else math.nan for v, p in zip(vals, plain)], dtype=float)
    return arr, plain


def _suspects(settings: list, hardware: list, limits: SettingsLimits) -> tuple[np.ndarray, np.ndarray]:
    """Masks of the settings and hardware objects that might fail ``validate_settings`` /
    ``validate_hardware`` (vectorised; conservative: every object that fails is flagged, some
    that pass may be). The flagged ones go through the one-object validators, which decide and
    word the error, so a batch is refused exactly as one object at a time would be."""
    bad_s = np.fromiter((type(o) is not TimerSettings or type(o.design_id) is not str for o in settings),
                        bool, len(settings))
    with np.errstate(invalid="ignore"):
        for f in ("threshold_g", "t_sep_s", "t_cd_s"):
            v, plain = _plain_reals(settings, f)
            lo, hi = (float(x) for x in getattr(limits, f))
            ok = plain & np.isfinite(v) & (v >= lo) & (v <= hi) & ((v > 0.0) if f != "t_sep_s" else (v >= 0.0))
            bad_s |= ~ok
        bad_h = np.fromiter((type(o) is not HardwareModel or type(o.seed) is not int or o.seed < 0 for o in hardware),
                            bool, len(hardware))
        vals = {}
        for f in ("clock_tick_s", "clock_drift_ppm", "threshold_offset_g", "dwell_s", "sample_rate_hz",
                  "noise_sigma_g", "bias_g"):
            v, plain = _plain_reals(hardware, f)
            bad_h |= ~(plain & np.isfinite(v))
            vals[f] = v
        for f in ("clock_tick_s", "dwell_s", "sample_rate_hz", "noise_sigma_g"):
            bad_h |= ~(vals[f] >= 0.0)
        bad_h |= ~(np.abs(vals["clock_drift_ppm"]) < MAX_DRIFT_PPM)
        for f, (lo, hi) in HARDWARE_LIMITS.items():
            v = vals[f]
            inside = (v >= lo) & (v <= hi)
            if f == "sample_rate_hz":
                inside |= v == 0.0
            bad_h |= ~inside
        bad_h |= (vals["noise_sigma_g"] > 0.0) & (vals["sample_rate_hz"] == 0.0)
    return bad_s, bad_h


# ----------------------------------------------------------------------------- pure helpers


def tick_ceil_s(tau_s: float, tick_s: float) -> float:
    """First tick edge ``k*tick`` at or after ``tau`` (one value; tick 0 = exact).

    A value within ``max(1e-12 s, 4 ulp)`` of an edge counts as on that edge. Plain scalar
    arithmetic (floats, ``math``, numpy's scalar floor and ceil): the flight kernel compiles this same function
    (:mod:`nrv_sim.kernel.timing`), so the deadlines it executes are the timer's own."""
    if not tick_s > 0.0:
        return tau_s
    q = tau_s / tick_s
    k = np.floor(q)
    r = q - k                                    # exact: the fraction of a double is a double
    k_near = k + 1.0 if (r > 0.5 or (r == 0.5 and k % 2.0 == 1.0)) else k    # round half to even
    e = math.frexp(abs(tau_s))[1]
    tol = max(TIME_TOL_S, 4.0 * math.ldexp(1.0, e - 53))   # 4 ulp of tau (np.spacing, normal values)
    if abs(tau_s - k_near * tick_s) <= tol:
        return k_near * tick_s
    return np.ceil(q) * tick_s


def fire_times_s(t_arm_s: float, clock_f: float, tick_s: float, t_sep_s: float, t_cd_s: float):
    """The deadlines of a lane armed at true time ``t_arm_s``: ``(tau_sep, tau_cd, t_sep_due,
    t_cd_due)``, on the timer's clock and in true time (the module doc, "Deadlines"): ``clock_f``
    = 1 + drift, ``tick_s`` the clock's tick (0 = exact), ``t_sep_s`` / ``t_cd_s`` the settings.

    The one implementation of the deadlines: :meth:`TimerLogic.arm` calls it per lane, and the
    flight kernel compiles the same function to arm a lane at a located crossing itself
    (:mod:`nrv_sim.kernel.timing`; plain scalar arithmetic for that reason)."""
    tau_sep = tick_ceil_s(t_arm_s * clock_f + t_sep_s, tick_s)
    tau_cd = tick_ceil_s(tau_sep + t_cd_s, tick_s)
    return tau_sep, tau_cd, tau_sep / clock_f, tau_cd / clock_f


def tick_ceil(tau_s, tick_s):
    """:func:`tick_ceil_s` elementwise (arrays or scalars; tick 0 = exact)."""
    tau_b, tick_b = np.broadcast_arrays(np.asarray(tau_s, dtype=float), np.asarray(tick_s, dtype=float))
    if tau_b.ndim == 0:
        return tick_ceil_s(float(tau_b), float(tick_b))
    out = np.fromiter((tick_ceil_s(a, b) for a, b in zip(tau_b.ravel().tolist(), tick_b.ravel().tolist())),
                      float, tau_b.size)
    return out.reshape(tau_b.shape)


def ideal_fire_times(t_arm_s, settings: TimerSettings):
    """Ideal-model fire times ``(t_sep_fire, t_cd_fire)`` for arming at ``t_arm_s``.

    ``t_sep_fire = t_arm + t_sep_s``; ``t_cd_fire = t_sep_fire + t_cd_s`` (same
    float operations as the bank, so the ideal bank reproduces these bit for bit).
    """
    if isinstance(t_arm_s, numbers.Real):
        ts = float(t_arm_s) + float(settings.t_sep_s)
        return ts, ts + float(settings.t_cd_s)
    t = np.asarray(t_arm_s, dtype=float)
    ts = t + float(settings.t_sep_s)
    return ts, ts + float(settings.t_cd_s)


def fmin(a: float, b: float) -> float:
    """numpy's ``minimum`` of two numbers, without an array: the same result bit for bit (a nan in
    either gives nan; of two equal numbers, such as 0.0 and -0.0, the second)."""
    return a if a < b or a != a else b


def read_only(a: np.ndarray) -> np.ndarray:
    """A read-only view of ``a`` (what the banks hand out of their state)."""
    v = a.view()
    v.setflags(write=False)
    return v


def fmt12(x: float) -> str:
    """A time or level in event details: 12 significant digits."""
    return f"{x:.12g}"


def per_lane(n: int, obj, cls, name: str) -> list:
    """``obj`` (one ``cls`` for every lane, or a sequence of n) as a list of n objects."""
    if isinstance(obj, cls):
        return [obj] * n
    if type(obj) is list or type(obj) is tuple:     # the usual sequences, judged without the ABC
        if len(obj) != n:
            raise ValueError(f"{name}: got {len(obj)} entries for n={n} lanes")
        return list(obj)
    if isinstance(obj, (str, bytes)) or not isinstance(obj, Sequence):
        raise TypeError(f"{name}: expected {cls.__name__} or a sequence of {n}")
    lst = list(obj)
    if len(lst) != n:
        raise ValueError(f"{name}: got {len(lst)} entries for n={n} lanes")
    return lst


#: the objects that passed a validator: (validator, their ids) -> the objects (kept here, so the
#: ids stay theirs); bounded, cleared when full
_PASSED: dict = {}
#: the frozen types whose objects a pass is remembered for (a field cannot change afterwards)
_FROZEN = (TimerSettings, HardwareModel, SettingsLimits)


def _once(check, *objs) -> None:
    """``check(*objs)``, skipped for the very objects that passed it before (a bank of lanes built
    again and again from the same hardware model and limits validates them once per process).
    Only passes are remembered, so a refusal is always worded by the validator itself; only for
    objects of the frozen types themselves (a subclass could change its fields)."""
    key = None
    for o in objs:
        if type(o) not in _FROZEN:
            break
    else:
        key = (check, *map(id, objs))
        if key in _PASSED:          # the very objects: the memory holds them, so no other has their ids
            return
    check(*objs)
    if key is not None:
        if len(_PASSED) >= 4096:
            _PASSED.clear()
        _PASSED[key] = objs


def check_lanes(n, settings, hw, limits: SettingsLimits) -> tuple[int, list, list]:
    """Validate the lanes of a bank before anything is built: ``(n, settings per lane, hardware per
    lane)``, or ``SettingsError`` naming the first failing lane's first error (as checking lane by
    lane would), ``ValueError`` / ``TypeError`` for a bad ``n`` or a wrong number of objects."""
    if type(n) is not int and (isinstance(n, (bool, np.bool_)) or not isinstance(n, numbers.Integral)) or int(n) < 1:
        raise ValueError(f"n={n!r}: need an integer >= 1")
    n = int(n)
    _once(_check_limits, limits)
    s_list = per_lane(n, settings, TimerSettings, "settings")
    h_list = per_lane(n, hw, HardwareModel, "hw")
    # each distinct object once, vectorised; the lanes that may fail (in lane order) go through the
    # one-object checks (a few lanes: each lane through them directly, cheaper than the set-up)
    if n <= 16:
        suspect = None      # every lane, in order
    else:
        us = {id(o): o for o in s_list}
        uh = {id(o): o for o in h_list}
        bad_s, bad_h = _suspects(list(us.values()), list(uh.values()), limits)
        pos_s = {k: j for j, k in enumerate(us)}
        pos_h = {k: j for j, k in enumerate(uh)}
        js = np.fromiter((pos_s[id(o)] for o in s_list), np.intp, n)
        jh = np.fromiter((pos_h[id(o)] for o in h_list), np.intp, n)
        suspect = bad_s[js] | bad_h[jh]
        ok = np.nonzero(~suspect)[0]
        if ok.size:        # the closing level of the lanes whose objects passed
            lvl = np.array([float(s_list[i].threshold_g) + float(h_list[i].threshold_offset_g) for i in ok.tolist()])
            suspect[ok[~(lvl > 0.0)]] = True
    for i in (range(n) if suspect is None else np.nonzero(suspect)[0].tolist()):
        s, h = s_list[i], h_list[i]
        try:
            _once(validate_settings, s, limits)
            _once(validate_hardware, h)
            check_level(s.threshold_g, h)
        except SettingsError as e:
            raise (SettingsError(e.field, e.value, f"{e.reason} (lane {i})") if n > 1 else e) from None
    return n, s_list, h_list


def lanes_and_times(n: int, t_last: np.ndarray, lanes, t_s):
    """The ``lanes`` argument of the event calls as unique integer indices and ``t_s`` as a float
    array matching them; refuses lanes out of range, repeated lanes, non-finite times and a time
    before a lane's last call (``t_last``)."""
    if type(lanes) is np.ndarray and lanes.ndim == 1 and lanes.dtype == np.intp:
        idx = lanes         # what the steps below make of an index array already (the same object)
    else:
        idx = np.atleast_1d(np.asarray(lanes))
        if idx.dtype == bool and idx.shape == (n,):
            idx = np.nonzero(idx)[0]  # a boolean lane mask is accepted too
        if idx.dtype.kind not in "iu":
            raise TypeError("lanes must be integer indices")
        idx = idx.astype(np.intp, copy=False).ravel()
    if idx.size == 1:
        if not 0 <= idx[0] < n:
            raise IndexError(f"lanes out of range [0, {n})")
    elif idx.size and (idx.min() < 0 or idx.max() >= n):
        raise IndexError(f"lanes out of range [0, {n})")
    if idx.size > 1 and np.bincount(idx, minlength=n).max() > 1:
        raise ValueError("lanes must be unique within one call")
    if type(t_s) is np.ndarray and t_s.dtype == np.float64 and t_s.shape == idx.shape:
        t = t_s.copy()
    else:
        t = np.broadcast_to(np.asarray(t_s, dtype=float), idx.shape).astype(float)
    if idx.size == 1:       # one lane (the simulator node's, a lone offline flight): scalar checks
        tv = float(t[0])
        if not math.isfinite(tv):
            raise ValueError("t_s must be finite")
        if not tv < float(t_last[idx[0]]) - TIME_TOL_S:
            return idx, t
    elif not np.isfinite(t).all():
        raise ValueError("t_s must be finite")
    back = t < t_last[idx] - TIME_TOL_S
    if back.any():
        j = int(np.argmax(back))
        raise ValueError(
            f"lane {int(idx[j])}: time went backwards (t={fmt12(t[j])} s < last call {fmt12(t_last[idx[j]])} s)"
        )
    return idx, t


def lane_index(n: int, lane) -> int:
    if isinstance(lane, (bool, np.bool_)) or not isinstance(lane, numbers.Integral):
        raise TypeError(f"lane={lane!r}: not an integer")
    i = int(lane)
    if not 0 <= i < n:
        raise IndexError(f"lane={i}: out of range [0, {n})")
    return i


def sorted_events(ev: list) -> list[TimerEvent]:
    """The event tuples ``(t, lane, kind, detail)`` of one call as TimerEvents, in time order
    (ties: by lane, then in the order of ``_KIND_ORDER``)."""
    if len(ev) > 1:
        ev.sort(key=lambda e: (e[0], e[1], _KIND_ORDER[e[2]]))
    return [TimerEvent(i, ti, k, d) for (ti, i, k, d) in ev]


def settings_detail(s: TimerSettings) -> str:
    return f"threshold_g={s.threshold_g} t_sep_s={s.t_sep_s} t_cd_s={s.t_cd_s} design_id={s.design_id!r}"


# ----------------------------------------------------------------------------- the timers


#: a fresh lane's times (TimerLogic.build): arming, fire and deadline times nan, due times inf, the
#: last call -inf
_FRESH_TIME_LIST = [math.nan] * 5 + [math.inf] * 3 + [-math.inf]
_FRESH_TIMES = np.array(_FRESH_TIME_LIST)[:, None]


#: a fresh lane's column of a (frozen) hardware model: id -> (column (15, 1) read-only, the model)
_CLOCK_COLUMNS: dict = {}


def _clock_column(hw: HardwareModel) -> np.ndarray:
    """The column :meth:`TimerLogic.build` gives a fresh lane of ``hw`` with the settings' rows (2-4)
    nan: the clock factor ``1 + drift * 1e-6``, the tick, the drift, the fresh times (read-only:
    copy it; remembered per model object, which the memory keeps, so its id stays its own)."""
    hit = _CLOCK_COLUMNS.get(id(hw))
    if hit is None:
        d = float(hw.clock_drift_ppm)
        col = np.array([1.0 + d * 1e-6, float(hw.clock_tick_s), math.nan, math.nan, math.nan, d]
                       + _FRESH_TIME_LIST).reshape(15, 1)
        col.setflags(write=False)
        if type(hw) is not HardwareModel:       # only the frozen type itself is remembered
            return col
        if len(_CLOCK_COLUMNS) >= 4096:
            _CLOCK_COLUMNS.clear()
        hit = _CLOCK_COLUMNS[id(hw)] = (col, hw)
    return hit[0]


class TimerLogic:
    """The onboard timers of n lanes, numpy-vectorised: the flight software alone.

    A lane is SAFE until its g-switch closes (:meth:`on_switch_closed`, the switch's discrete
    output: the switch and its accelerometer are hardware, :mod:`nrv_timers.gswitch`); then the
    separation and chute deadlines run on the timer's own clock (``clock_tick_s``,
    ``clock_drift_ppm`` of the hardware model; the switch's fields of the model are not used
    here) and fire in :meth:`on_time`. Deadlines, ties and the calling rules: the module doc.

    The event-list protocol (:meth:`arm`, :meth:`fire_due`, :meth:`refresh`) lets a wiring of
    switch and timer (:class:`nrv_timers.onboard.TimerBank`) run both on one event list per call.
    """

    def __init__(
        self,
        n: int,
        settings: TimerSettings | Sequence[TimerSettings],
        hw: HardwareModel | Sequence[HardwareModel] = HardwareModel(),
        limits: SettingsLimits = SettingsLimits(),
    ):
        n, s_list, h_list = check_lanes(n, settings, hw, limits)
        self.build(s_list, h_list, limits)

    @classmethod
    def checked(cls, s_list: list, h_list: list, limits: SettingsLimits) -> "TimerLogic":
        """A bank of lanes :func:`check_lanes` has validated (no second validation)."""
        obj = cls.__new__(cls)
        obj.build(s_list, h_list, limits)
        return obj

    def build(self, s_list: list, h_list: list, limits: SettingsLimits) -> None:
        n = self.n = len(s_list)
        self.limits = limits
        self._settings: list[TimerSettings] = list(s_list)
        self._hw: list[HardwareModel] = list(h_list)
        # the per-lane floats, rows of one allocation: the constants of the deadlines (fire_times_s:
        # clock factor, tick, t_sep, t_cd), the threshold, the drift, and the times (nan until set,
        # inf = none due)
        s0, h0 = s_list[0], h_list[0]
        same_s = n == 1 or len(set(map(id, s_list))) == 1
        same_h = n == 1 or len(set(map(id, h_list))) == 1
        if same_s and same_h:
            # every lane alike: one column of numbers (the same values as the rows written below):
            # the hardware model's (remembered per model), then the settings'
            col = _clock_column(h0).copy()
            col[2, 0], col[3, 0], col[4, 0] = float(s0.t_sep_s), float(s0.t_cd_s), float(s0.threshold_g)
            blk = col if n == 1 else np.repeat(col, n, axis=1)
        else:
            blk = np.empty((15, n))
        self._consts = blk[:4]
        (self._clock_f, self._tick, self._t_sep, self._t_cd, self._threshold_g, self._drift, self._t_arm,
         self._t_sep_fire, self._t_cd_fire, self._tau_sep, self._tau_cd, self._sep_due, self._cd_due, self._next,
         self._t_last) = blk
        if not (same_s and same_h):
            if same_s:
                blk[2:5] = [[float(s0.t_sep_s)], [float(s0.t_cd_s)], [float(s0.threshold_g)]]
            else:
                blk[2:5] = np.array([(float(s.t_sep_s), float(s.t_cd_s), float(s.threshold_g)) for s in s_list]).T
            if same_h:
                d = float(h0.clock_drift_ppm)
                blk[[0, 1, 5]] = [[1.0 + d * 1e-6], [float(h0.clock_tick_s)], [d]]    # clock factor, tick, drift
            else:
                self._tick[:] = [float(h.clock_tick_s) for h in h_list]
                self._drift[:] = [float(h.clock_drift_ppm) for h in h_list]
                np.multiply(self._drift, 1e-6, out=self._clock_f)
                self._clock_f += 1.0                # 1 + drift * 1e-6, the same operations
            blk[6:] = _FRESH_TIMES
        self._state = np.zeros(n, dtype=np.int8)
        if n == 1:
            self.events: list[TimerEvent] = [TimerEvent(0, math.nan, "settings_accepted", settings_detail(s0))]
            return
        detail: dict = {}
        self.events = [
            TimerEvent(i, math.nan, "settings_accepted", detail.get(id(s)) or detail.setdefault(id(s), settings_detail(s)))
            for i, s in enumerate(s_list)
        ]

    # ------------------------------------------------------------------ read-only views
    state = property(lambda self: read_only(self._state), doc="TimerState per lane (int8)")
    t_arm_s = property(lambda self: read_only(self._t_arm), doc="true arm time, nan until armed")
    t_sep_fire_s = property(lambda self: read_only(self._t_sep_fire), doc="true separation command time, nan until fired")
    t_cd_fire_s = property(lambda self: read_only(self._t_cd_fire), doc="true chute command time, nan until fired")
    tau_sep_s = property(lambda self: read_only(self._tau_sep), doc="separation deadline on the timer clock (nan until armed)")
    tau_cd_s = property(lambda self: read_only(self._tau_cd), doc="chute deadline on the timer clock (nan until armed)")
    threshold_g = property(lambda self: read_only(self._threshold_g), doc="the g-switch level the settings give (sensed)")
    t_sep_s = property(lambda self: read_only(self._t_sep))
    t_cd_s = property(lambda self: read_only(self._t_cd))
    clock_tick_s = property(lambda self: read_only(self._tick))
    clock_drift_ppm = property(lambda self: read_only(self._drift))

    def settings(self, lane: int) -> TimerSettings:
        return self._settings[lane_index(self.n, lane)]

    def hardware(self, lane: int) -> HardwareModel:
        return self._hw[lane_index(self.n, lane)]

    @property
    def design_id(self) -> list[str]:
        return [s.design_id for s in self._settings]

    def locked(self) -> np.ndarray:
        """True where the settings can no longer be changed (lane not SAFE)."""
        return self._state != _SAFE

    def next_time_s(self) -> np.ndarray:
        """Next true time at which ``on_time`` must be called, per lane (inf if none; read-only, cached)."""
        return read_only(self._next)

    def commands_since(self, start: int = 0) -> list[TimerEvent]:
        """Separation/chute events in ``events[start:]``."""
        return [e for e in self.events[start:] if e.kind in COMMAND_KINDS]

    def committed_commands_s(self, lanes) -> tuple[np.ndarray, np.ndarray]:
        """(separation, chute) command times of ``lanes`` that are fixed already (true time; inf:
        none pending). Once a lane is armed its deadlines are locked on the timer's clock and no
        input changes them, so a simulator may execute these commands at these times and tell the
        timer afterwards (:meth:`on_time` then fires them, stamped with the same times)."""
        idx = np.atleast_1d(np.asarray(lanes, dtype=np.intp))
        st = self._state[idx]
        sep = np.where(st == _ARMED, self._sep_due[idx], np.inf)
        cd = np.where((st == _ARMED) | (st == _SEPARATED), self._cd_due[idx], np.inf)
        return sep, cd

    def deadline_constants(self) -> np.ndarray:
        """The constants of every lane's deadlines as one (4, n) array (a copy): the clock factor
        ``1 + drift``, the tick, ``t_sep_s``, ``t_cd_s``, the arguments of :func:`fire_times_s`
        after the arming time. A simulator that arms a lane itself (``TimerBank.arming_plan``)
        computes its deadlines with them."""
        return self._consts.copy()

    # ------------------------------------------------------------------ settings
    def refuse_load(self, i: int, settings: TimerSettings) -> str | None:
        """Why lane i may not load ``settings`` now (None: it may)."""
        st = int(self._state[i])
        if st != _SAFE:
            return f"locked: {TimerState(st).name} (armed at t={fmt12(self._t_arm[i])} s)"
        try:
            validate_settings(settings, self.limits)
            check_level(settings.threshold_g, self._hw[i])
        except SettingsError as e:
            return str(e)
        return None

    def apply_load(self, i: int, settings: TimerSettings) -> None:
        self._settings[i] = settings
        self._threshold_g[i] = float(settings.threshold_g)
        self._t_sep[i] = float(settings.t_sep_s)
        self._t_cd[i] = float(settings.t_cd_s)

    def load(self, lane: int, settings: TimerSettings, t_s: float = math.nan) -> tuple[bool, str]:
        """Load new settings into one lane.  Returns (accepted, reason); logs the decision."""
        i = lane_index(self.n, lane)
        t = float(t_s) if isinstance(t_s, numbers.Real) else math.nan
        reason = self.refuse_load(i, settings)
        if reason is not None:
            self.events.append(TimerEvent(i, t, "settings_refused", reason))
            return False, reason
        self.apply_load(i, settings)
        self.events.append(TimerEvent(i, t, "settings_accepted", settings_detail(settings)))
        return True, "accepted"

    # ------------------------------------------------------------------ the event calls
    def on_switch_closed(self, lanes, t_s, detail: str = "g-switch closed") -> list[TimerEvent]:
        """The g-switch closed at ``t_s`` (its latched discrete output): SAFE lanes arm there.
        Deadlines due at ``<= t_s`` are processed first, then the arming, then anything it made due
        (``t_sep_s == 0``). Returns all events of the call, in time order."""
        idx, t = lanes_and_times(self.n, self._t_last, lanes, t_s)
        ev: list[tuple] = []
        self.fire_due(idx, t, ev)
        safe = self._state[idx] == _SAFE
        if safe.any():
            self.arm(idx[safe], t[safe], [detail] * int(safe.sum()), ev)
        self.fire_due(idx, t, ev)
        return self._finish(idx, t, ev)

    def on_time(self, lanes, t_s) -> list[TimerEvent]:
        """Fire every deadline due at ``<= t_s``; each event stamped with its own deadline."""
        idx, t = lanes_and_times(self.n, self._t_last, lanes, t_s)
        due = self._next[idx] <= t + TIME_TOL_S
        if not due.all():
            if idx.size:
                self._t_last[idx] = np.maximum(self._t_last[idx], t)
            if not due.any():
                return []
            idx, t = idx[due], t[due]
        ev: list[tuple] = []
        self.fire_due(idx, t, ev)
        return self._finish(idx, t, ev)

    def _finish(self, idx, t, ev) -> list[TimerEvent]:
        if idx.size:
            self._t_last[idx] = np.maximum(self._t_last[idx], t)  # lanes are unique
        self.refresh(idx)
        out = sorted_events(ev)
        self.events.extend(out)
        return out

    # ------------------------------------------------------------------ the event-list protocol
    def refresh(self, idx: np.ndarray) -> None:
        """Recompute the cached next deadline of lanes idx."""
        if idx.size == 1:           # one lane (a lone flight, the timer node's): in scalars
            i = int(idx[0])
            st = self._state[i]
            self._next[i] = self._sep_due[i] if st == _ARMED else self._cd_due[i] if st == _SEPARATED else math.inf
            return
        st = self._state[idx]
        nxt = np.where(st == _ARMED, self._sep_due[idx], np.inf)
        self._next[idx] = np.where(st == _SEPARATED, self._cd_due[idx], nxt)

    def arm(self, lanes: np.ndarray, t_arm: np.ndarray, details: list, ev: list) -> None:
        """Arm the (SAFE) ``lanes`` at ``t_arm``: the deadlines on the timer clock
        (:func:`fire_times_s`, lane by lane), locked settings."""
        # per lane: clock factor, tick, t_sep, t_cd
        if lanes.size == 1:         # one lane: the same in numbers
            i, ti = int(lanes[0]), float(t_arm[0])
            self._tau_sep[i], self._tau_cd[i], self._sep_due[i], self._cd_due[i] = fire_times_s(ti, *self._consts[:, i].tolist())
            ev.append((ti, i, "armed", details[0]))
            self._state[i] = _ARMED
            self._t_arm[i] = ti
            return
        consts = self._consts[:, lanes].T.tolist()
        for i, ti, d, c in zip(lanes.tolist(), t_arm.tolist(), details, consts):
            self._tau_sep[i], self._tau_cd[i], self._sep_due[i], self._cd_due[i] = fire_times_s(ti, *c)
            ev.append((ti, i, "armed", d))
        self._state[lanes] = _ARMED
        self._t_arm[lanes] = t_arm

    def fire_due(self, idx: np.ndarray, t: np.ndarray, ev: list) -> None:
        """Fire, per lane, the deadlines due at <= t (+tol), separation before chute."""
        if idx.size == 0:
            return
        if idx.size == 1:           # one lane: the same decisions in scalars
            i, tt = int(idx[0]), float(t[0]) + TIME_TOL_S
            if self._state[i] == _ARMED and self._sep_due[i] <= tt:
                self._state[i] = _SEPARATED
                ts = self._t_sep_fire[i] = self._sep_due[i]
                ev.append((float(ts), i, "separation", f"tau={fmt12(float(self._tau_sep[i]))} s"))
            if self._state[i] == _SEPARATED and self._cd_due[i] <= tt:
                self._state[i] = _CHUTE
                ts = self._t_cd_fire[i] = self._cd_due[i]
                ev.append((float(ts), i, "chute", f"tau={fmt12(float(self._tau_cd[i]))} s"))
            return
        tt = t + TIME_TOL_S
        m = (self._state[idx] == _ARMED) & (self._sep_due[idx] <= tt)
        if m.any():
            ii = idx[m]
            self._state[ii] = _SEPARATED
            self._t_sep_fire[ii] = self._sep_due[ii]
            for i, ts, tau in zip(ii.tolist(), self._sep_due[ii].tolist(), self._tau_sep[ii].tolist()):
                ev.append((ts, i, "separation", f"tau={fmt12(tau)} s"))
        m = (self._state[idx] == _SEPARATED) & (self._cd_due[idx] <= tt)
        if m.any():
            ii = idx[m]
            self._state[ii] = _CHUTE
            self._t_cd_fire[ii] = self._cd_due[ii]
            for i, ts, tau in zip(ii.tolist(), self._cd_due[ii].tolist(), self._tau_cd[ii].tolist()):
                ev.append((ts, i, "chute", f"tau={fmt12(tau)} s"))
