"""The onboard timer logic, the flight software: :class:`TimerLogic`, vectorised over lanes.

The one implementation of the timers. The timer node runs it with one lane
(``nrv_timers.ros.timer_node``); the simulation's offline wiring of switch and timer
(``nrv_sim.onboard.TimerBank``) runs it with N lanes (N trajectories at once). Plain numpy; it
imports nothing of this project, never rclpy, and never sees altitude, velocity or the
acceleration: its inputs are the g-switch's latched closure, time and settings loads. The g-switch
and its accelerometer are simulated hardware and live on the simulation side
(``nrv_sim.gswitch``, ``nrv_sim.hardware``).

States (:class:`TimerState`)
----------------------------
SAFE -> ARMED -> SEPARATED -> CHUTE, forward only. A SAFE lane arms when it is told the switch
closed (:meth:`TimerLogic.on_switch_closed`); ARMED is latched (never a second arming); the
separation command fires ``t_sep_s`` after the arming, the chute command ``t_cd_s`` after the
separation command, each at its deadline on the timer's clock (:meth:`TimerLogic.on_time`).

Settings (:class:`TimerSettings`, :class:`SettingsLimits`, :func:`validate_settings`)
------------------------------------------------------------------------------------
``threshold_g`` (the level the switch is set to close at, sensed; the logic only carries it:
the switch reads it), ``t_sep_s``, ``t_cd_s``, ``design_id``; the paper's defaults (35 g, 2.5 s,
8.14 s). :meth:`TimerLogic.load` refuses invalid settings (reason ``"field=value: reason"``,
:class:`SettingsError`) and any change once a lane is not SAFE (``"locked: ARMED ..."``); every
decision is an event.

The clock (:class:`ClockModel`, :func:`validate_clock`; all zero = the paper's ideal timer)
--------------------------------------------------------------------------------------------
The timer's own hardware: ``clock_tick_s`` (its resolution, 0 = exact, at most
``CLOCK_LIMITS``) and ``clock_drift_ppm`` (``|d| < MAX_DRIFT_PPM``; positive = a fast clock).

* ``t`` = true time [s], power-on at ``t = 0``; every time the logic reports (``t_arm_s``,
  ``t_sep_fire_s``, ``t_cd_fire_s``, event stamps, ``next_time_s()``) is true time.
* ``tau`` = the timer's clock: ``tau = t * (1 + clock_drift_ppm * 1e-6)``; tick edges at
  ``k * clock_tick_s`` of ``tau`` (k integer, counted from power-on).

Deadlines (computed once, at the arming; the settings are locked then)
----------------------------------------------------------------------
``tau_arm = t_arm * (1 + d)``; ``tau_sep = tick_ceil(tau_arm + t_sep_s)``;
``tau_cd = tick_ceil(tau_sep + t_cd_s)``; true time = ``tau / (1 + d)``. ``tick_ceil`` = the first
tick edge at or after the value; a value within 1e-12 s (or 4 ulp) of an edge counts as ON the
edge. With the ideal clock the fire times are bit-identical to :func:`ideal_fire_times`. Once a
lane is armed no input changes its deadlines: :meth:`TimerLogic.committed_commands_s` gives
them.

The functions the flight kernel compiles
----------------------------------------
:func:`tick_ceil_s` and :func:`fire_times_s` are plain scalar arithmetic (floats, ``math``,
numpy's scalar floor and ceil) so that ``nrv_sim.kernel.timing`` compiles these very functions:
``TimerLogic.arm`` computes every deadline with :func:`fire_times_s`, and a simulator that arms a
lane at a located switch closure in compiled code (``nrv_sim.onboard.TimerBank.arming_plan``,
with :meth:`TimerLogic.deadline_constants`) gets the same numbers. The kernel's cache
fingerprint covers this file.

Calling protocol
----------------
* ``on_switch_closed(lanes, t)``: the switch closed at ``t``. Deadlines due at ``<= t`` fire
  first, then SAFE lanes arm at ``t``, then anything the arming made due (``t_sep_s == 0`` fires
  the separation in the same call).
* ``on_time(lanes, t)`` must be called at (or after) ``next_time_s()``: everything due at
  ``<= t + 1e-12`` fires, separation before chute, each event stamped with ITS OWN deadline (not
  the call time); a deadline equal to ``t`` fires (ties fire). Calling it for lanes with nothing
  due is a cheap no-op.
* ``lanes`` = integer index array (unique within a call) or scalar, or a boolean mask of length n;
  ``t_s`` a scalar or an array matching ``lanes`` (each lane may be at its own time). Per lane,
  call times must not go backwards (``ValueError``).
* Both return ALL events of the call (:class:`TimerEvent`), sorted by time; the fired commands
  are the events of kind ``"separation"`` / ``"chute"`` (``COMMAND_KINDS``).
* The event-list protocol (:meth:`TimerLogic.arm`, :meth:`TimerLogic.fire_due`,
  :meth:`TimerLogic.refresh`) lets a wiring of switch and timer run both on one event list per
  call; :func:`check_lanes` validates a bank's lanes, with the wiring's own hardware
  (:class:`LaneHardware`) beside the clock.
"""

from __future__ import annotations

import enum
import math
import numbers
from dataclasses import dataclass
from typing import Callable, NamedTuple, Sequence

import numpy as np

__all__ = [
    "TimerState",
    "TimerSettings",
    "ClockModel",
    "SettingsLimits",
    "SettingsError",
    "TimerEvent",
    "TimerLogic",
    "CLOCK_FIELDS",
    "CLOCK_LIMITS",
    "LaneHardware",
    "CLOCK_LANES",
    "check_lanes",
    "validate_settings",
    "validate_clock",
    "validate_once",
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
#: physical range of the clock (inclusive): a timer resolves at least 0.1 s
CLOCK_LIMITS = {"clock_tick_s": (0.0, 0.1)}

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
class ClockModel:
    """The timer's clock, the flight software's own hardware (the module doc, "The clock"):
    its tick (resolution, 0 = exact) and drift; all zero = the paper's ideal timer."""

    clock_tick_s: float = 0.0
    clock_drift_ppm: float = 0.0


#: the clock's fields (the timer node's parameters)
CLOCK_FIELDS = ("clock_tick_s", "clock_drift_ppm")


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
    validate_once(_check_limits, limits)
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


def check_real(field: str, value) -> float:
    """``value`` as a float, or ``SettingsError`` naming ``field``: not a number, not finite."""
    return _check_real(field, value)


def validate_clock(clock: ClockModel) -> None:
    """Raise ``SettingsError`` naming the offending field of the clock, else return None."""
    if not isinstance(clock, ClockModel):
        raise SettingsError("clock", type(clock).__name__, "not a ClockModel")
    if _check_real("clock_tick_s", clock.clock_tick_s) < 0.0:
        raise SettingsError("clock_tick_s", clock.clock_tick_s, "must be >= 0")
    d = _check_real("clock_drift_ppm", clock.clock_drift_ppm)
    if not abs(d) < MAX_DRIFT_PPM:
        raise SettingsError("clock_drift_ppm", clock.clock_drift_ppm, f"|drift| must be < {MAX_DRIFT_PPM:g} ppm")
    check_ranges(clock, CLOCK_LIMITS)


def check_ranges(obj, limits: dict, zero_ok=()) -> None:
    """Each field of ``limits`` within its inclusive physical range (``zero_ok``: fields for which
    0 also passes: "off"), else ``SettingsError`` naming it."""
    for f, (lo, hi) in limits.items():
        v = float(getattr(obj, f))
        if f in zero_ok and v == 0.0:
            continue
        if not (lo <= v <= hi):
            extra = " or 0 (analog)" if f in zero_ok else ""
            raise SettingsError(f, getattr(obj, f), f"out of the physical range [{lo:g}, {hi:g}]{extra}")


_PLAIN_REAL = (float, int)


def plain_reals(objs, field: str):
    """(values as a float array, mask of objects whose value is a plain int or float): the values
    a vectorised check may judge; any other type is left to the one-object validator."""
    vals = [getattr(o, field) for o in objs]
    plain = np.fromiter((type(v) in _PLAIN_REAL for v in vals), bool, len(vals))
    arr = np.array([v if p else math.nan for v, p in zip(vals, plain)], dtype=float)
    return arr, plain


def _settings_suspects(settings: list, limits: SettingsLimits) -> np.ndarray:
    """Mask of the settings objects that might fail ``validate_settings`` (vectorised;
    conservative: every object that fails is flagged, some that pass may be). The flagged ones go
    through the one-object validator, which decides and words the error, so a batch is refused
    exactly as one object at a time would be."""
    bad_s = np.fromiter((type(o) is not TimerSettings or type(o.design_id) is not str for o in settings),
                        bool, len(settings))
    with np.errstate(invalid="ignore"):
        for f in ("threshold_g", "t_sep_s", "t_cd_s"):
            v, plain = plain_reals(settings, f)
            lo, hi = (float(x) for x in getattr(limits, f))
            ok = plain & np.isfinite(v) & (v >= lo) & (v <= hi) & ((v > 0.0) if f != "t_sep_s" else (v >= 0.0))
            bad_s |= ~ok
    return bad_s


def clock_suspects(clocks: list) -> np.ndarray:
    """Mask of the clocks that might fail :func:`validate_clock` (vectorised, conservative as
    :func:`_settings_suspects`)."""
    bad = np.fromiter((type(o) is not ClockModel for o in clocks), bool, len(clocks))
    with np.errstate(invalid="ignore"):
        tick, plain_t = plain_reals(clocks, "clock_tick_s")
        drift, plain_d = plain_reals(clocks, "clock_drift_ppm")
        bad |= ~(plain_t & np.isfinite(tick) & plain_d & np.isfinite(drift))
        bad |= ~(tick >= 0.0) | ~(np.abs(drift) < MAX_DRIFT_PPM)
        lo, hi = CLOCK_LIMITS["clock_tick_s"]
        bad |= ~((tick >= lo) & (tick <= hi))
    return bad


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
_FROZEN = (TimerSettings, ClockModel, SettingsLimits)


def validate_once(check, *objs, frozen: tuple = ()) -> None:
    """``check(*objs)``, skipped for the very objects that passed it before (a bank of lanes built
    again and again from the same clock or hardware model and limits validates them once per process).
    Only passes are remembered, so a refusal is always worded by the validator itself; only for
    objects of the frozen types themselves (this module's, and the caller's ``frozen``: a subclass
    could change its fields)."""
    key = None
    for o in objs:
        if type(o) not in _FROZEN and type(o) not in frozen:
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


class LaneHardware(NamedTuple):
    """The hardware a bank takes per lane beside its settings, as :func:`check_lanes` validates it:
    its type, the argument's name, the one-object validator, the vectorised suspects (a mask of
    the objects that might fail it, conservative) and, optionally, the check of an object against
    the lane's settings with its vectorised form (``pair_ok(settings, objects)``: True where the
    pair surely passes). The timer logic's is :data:`CLOCK_LANES`; a wiring of the timer with
    more hardware gives its own (``nrv_sim.onboard``)."""

    cls: type
    name: str
    validate: Callable
    suspects: Callable
    check_pair: Callable | None = None
    pair_ok: Callable | None = None


#: the timer logic's per-lane hardware: its clock
CLOCK_LANES = LaneHardware(ClockModel, "clock", validate_clock, clock_suspects)


def check_lanes(n, settings, hw, limits: SettingsLimits, kind: LaneHardware = CLOCK_LANES) -> tuple[int, list, list]:
    """Validate the lanes of a bank before anything is built: ``(n, settings per lane, hardware per
    lane)`` (the hardware of ``kind``, :class:`LaneHardware`: by default the clock), or
    ``SettingsError`` naming the first failing lane's first error (as checking lane by lane would:
    its settings, its hardware, the pair), ``ValueError`` / ``TypeError`` for a bad ``n`` or a
    wrong number of objects."""
    if type(n) is not int and (isinstance(n, (bool, np.bool_)) or not isinstance(n, numbers.Integral)) or int(n) < 1:
        raise ValueError(f"n={n!r}: need an integer >= 1")
    n = int(n)
    validate_once(_check_limits, limits)
    s_list = per_lane(n, settings, TimerSettings, "settings")
    h_list = per_lane(n, hw, kind.cls, kind.name)
    # each distinct object once, vectorised; the lanes that may fail (in lane order) go through the
    # one-object checks (a few lanes: each lane through them directly, cheaper than the set-up)
    if n <= 16:
        suspect = None      # every lane, in order
    else:
        us = {id(o): o for o in s_list}
        uh = {id(o): o for o in h_list}
        bad_s, bad_h = _settings_suspects(list(us.values()), limits), kind.suspects(list(uh.values()))
        pos_s = {k: j for j, k in enumerate(us)}
        pos_h = {k: j for j, k in enumerate(uh)}
        js = np.fromiter((pos_s[id(o)] for o in s_list), np.intp, n)
        jh = np.fromiter((pos_h[id(o)] for o in h_list), np.intp, n)
        suspect = bad_s[js] | bad_h[jh]
        ok = np.nonzero(~suspect)[0]
        if ok.size and kind.pair_ok is not None:      # the pairs of the lanes whose objects passed
            okl = ok.tolist()
            suspect[ok[~kind.pair_ok([s_list[i] for i in okl], [h_list[i] for i in okl])]] = True
    frozen = (kind.cls,)
    for i in (range(n) if suspect is None else np.nonzero(suspect)[0].tolist()):
        s, h = s_list[i], h_list[i]
        try:
            validate_once(validate_settings, s, limits)
            validate_once(kind.validate, h, frozen=frozen)
            if kind.check_pair is not None:
                kind.check_pair(s.threshold_g, h)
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


#: a fresh lane's column of a (frozen) clock: id -> (column (15, 1) read-only, the clock)
_CLOCK_COLUMNS: dict = {}


def _clock_column(hw: ClockModel) -> np.ndarray:
    """The column :meth:`TimerLogic.build` gives a fresh lane of the clock ``hw`` with the
    settings' rows (2-4) nan: the clock factor ``1 + drift * 1e-6``, the tick, the drift, the fresh
    times (read-only: copy it; remembered per clock object, which the memory keeps, so its id
    stays its own)."""
    hit = _CLOCK_COLUMNS.get(id(hw))
    if hit is None:
        d = float(hw.clock_drift_ppm)
        col = np.array([1.0 + d * 1e-6, float(hw.clock_tick_s), math.nan, math.nan, math.nan, d]
                       + _FRESH_TIME_LIST).reshape(15, 1)
        col.setflags(write=False)
        if type(hw) is not ClockModel:          # only the frozen type itself is remembered
            return col
        if len(_CLOCK_COLUMNS) >= 4096:
            _CLOCK_COLUMNS.clear()
        hit = _CLOCK_COLUMNS[id(hw)] = (col, hw)
    return hit[0]


class TimerLogic:
    """The onboard timers of n lanes, numpy-vectorised: the flight software alone.

    A lane is SAFE until it is told its g-switch closed (:meth:`on_switch_closed`, the switch's
    discrete output; the switch and its accelerometer are simulated hardware, ``nrv_sim.gswitch``);
    then the separation and chute deadlines run on the timer's own clock (:class:`ClockModel`, one
    per lane) and fire in :meth:`on_time`. Deadlines, ties and the calling rules: the module doc.

    The event-list protocol (:meth:`arm`, :meth:`fire_due`, :meth:`refresh`) lets a wiring of
    switch and timer (``nrv_sim.onboard.TimerBank``) run both on one event list per call.
    """

    def __init__(
        self,
        n: int,
        settings: TimerSettings | Sequence[TimerSettings],
        clock: ClockModel | Sequence[ClockModel] = ClockModel(),
        limits: SettingsLimits = SettingsLimits(),
    ):
        n, s_list, c_list = check_lanes(n, settings, clock, limits)
        self.build(s_list, c_list, limits)

    @classmethod
    def checked(cls, s_list: list, c_list: list, limits: SettingsLimits) -> "TimerLogic":
        """A bank of lanes :func:`check_lanes` has validated (settings and clocks per lane; no
        second validation)."""
        obj = cls.__new__(cls)
        obj.build(s_list, c_list, limits)
        return obj

    def build(self, s_list: list, h_list: list, limits: SettingsLimits) -> None:
        n = self.n = len(s_list)
        self.limits = limits
        self._settings: list[TimerSettings] = list(s_list)
        self._hw: list[ClockModel] = list(h_list)
        # the per-lane floats, rows of one allocation: the constants of the deadlines (fire_times_s:
        # clock factor, tick, t_sep, t_cd), the threshold, the drift, and the times (nan until set,
        # inf = none due)
        s0, h0 = s_list[0], h_list[0]
        same_s = n == 1 or len(set(map(id, s_list))) == 1
        same_h = n == 1 or len(set(map(id, h_list))) == 1
        if same_s and same_h:
            # every lane alike: one column of numbers (the same values as the rows written below):
            # the clock's (remembered per clock object), then the settings'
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

    def clock(self, lane: int) -> ClockModel:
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
