"""The simulated vehicle's onboard hardware, as data: the g-switch with its accelerometer
(:class:`SwitchModel`, simulation side) and the whole of it as the simulation passes it around
(:class:`HardwareModel`: the timer's clock and the switch).

The flight software (:mod:`nrv_timers.core`) knows only its clock, ``nrv_timers.core.ClockModel``
(tick, drift), and validates only that. The switch and its accelerometer are hardware the
simulator models (:class:`nrv_sim.gswitch.GSwitch`; Basilisk keeps its sensors on the simulation
side the same way, ``src/simulation/sensors/imuSensor``): its fields are validated here. The
flight options set both (``nrv_sim.options``), and a flight specification carries both as one
flat ``"hardware"`` record (``FlightSpec.to_dict``, the flight summary's ``timer_hardware``):
the field names of :class:`HardwareModel`.

Switch model (all zero = the paper's ideal switch; the behaviour: :mod:`nrv_sim.gswitch`)
------------------------------------------------------------------------------------------
``threshold_offset_g`` (closing level minus the threshold the timer's settings give), ``dwell_s``
(how long the level must hold before the switch latches), ``sample_rate_hz`` (0 = a continuous
analog switch; else a sampled accelerometer), ``noise_sigma_g`` (per sample; needs sampling),
``bias_g``, ``seed`` (the noise streams). Physical ranges: :data:`SWITCH_LIMITS`.
"""
from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from nrv_timers.core import (
    CLOCK_FIELDS,
    ClockModel,
    LaneHardware,
    SettingsError,
    check_ranges,
    check_real,
    clock_suspects,
    plain_reals,
    validate_clock,
)

__all__ = ["SwitchModel", "HardwareModel", "SWITCH_FIELDS", "CLOCK_FIELDS", "SWITCH_LIMITS", "HARDWARE_LANES",
           "validate_switch", "validate_hardware", "check_level"]

#: physical ranges of the switch model (inclusive): a g-switch latches within 1 s, a sampled
#: accelerometer runs at 10 Hz .. 20 kHz (0 = analog), noise, bias and threshold tolerance are
#: within 20 g of a ~35 g switch. Outside them a run would never arm or would take minutes (a
#: 1 MHz accelerometer), so they are refused.
SWITCH_LIMITS = {
    "dwell_s": (0.0, 1.0),
    "sample_rate_hz": (10.0, 20000.0),
    "noise_sigma_g": (0.0, 20.0),
    "bias_g": (-20.0, 20.0),
    "threshold_offset_g": (-20.0, 20.0),
}


@dataclass(frozen=True)
class SwitchModel:
    """The g-switch and its accelerometer (the module doc); all zero = the ideal switch."""

    threshold_offset_g: float = 0.0
    dwell_s: float = 0.0
    sample_rate_hz: float = 0.0
    noise_sigma_g: float = 0.0
    bias_g: float = 0.0
    seed: int = 0


#: the switch model's fields (the simulator's hardware options beyond the clock)
SWITCH_FIELDS = ("threshold_offset_g", "dwell_s", "sample_rate_hz", "noise_sigma_g", "bias_g", "seed")


@dataclass(frozen=True)
class HardwareModel:
    """The simulated vehicle's onboard hardware, one flat record (what the flight options, the
    flight specification and its ``"hardware"`` dict name): the timer's clock (:data:`CLOCK_FIELDS`,
    :attr:`clock`, what the flight software gets) and the g-switch (:data:`SWITCH_FIELDS`,
    :attr:`switch`, what the simulated switch gets). All zero = the paper's ideal model."""

    clock_tick_s: float = 0.0
    clock_drift_ppm: float = 0.0
    threshold_offset_g: float = 0.0
    dwell_s: float = 0.0
    sample_rate_hz: float = 0.0
    noise_sigma_g: float = 0.0
    bias_g: float = 0.0
    seed: int = 0

    @classmethod
    def of(cls, clock: ClockModel = ClockModel(), switch: SwitchModel = SwitchModel()) -> "HardwareModel":
        """The hardware of a clock and a switch."""
        return cls(clock.clock_tick_s, clock.clock_drift_ppm, switch.threshold_offset_g, switch.dwell_s,
                   switch.sample_rate_hz, switch.noise_sigma_g, switch.bias_g, switch.seed)

    @property
    def clock(self) -> ClockModel:
        """The timer's clock (the same object every time for this model)."""
        return _parts(self)[1]

    @property
    def switch(self) -> SwitchModel:
        """The g-switch and its accelerometer (the same object every time for this model)."""
        return _parts(self)[2]


#: a hardware model's parts: id -> (the model, its clock, its switch); the model is kept, so its id
#: stays its own (the parts' ids are then stable, which the banks' per-object memories rely on);
#: cleared when full
_PARTS: dict = {}


def _parts(hw: HardwareModel):
    hit = _PARTS.get(id(hw))
    if hit is None:
        if len(_PARTS) >= 4096:
            _PARTS.clear()
        hit = (hw, ClockModel(hw.clock_tick_s, hw.clock_drift_ppm),
               SwitchModel(hw.threshold_offset_g, hw.dwell_s, hw.sample_rate_hz, hw.noise_sigma_g, hw.bias_g, hw.seed))
        if type(hw) is HardwareModel:           # only the frozen type itself is remembered
            _PARTS[id(hw)] = hit
    return hit


# ----------------------------------------------------------------------------- validation


def validate_switch(sw) -> None:
    """Raise ``SettingsError`` naming the offending field of the switch model (a
    :class:`SwitchModel`, or any object with its fields), else return None."""
    for f in ("dwell_s", "sample_rate_hz", "noise_sigma_g"):
        if check_real(f, getattr(sw, f)) < 0.0:
            raise SettingsError(f, getattr(sw, f), "must be >= 0")
    check_real("threshold_offset_g", sw.threshold_offset_g)
    check_real("bias_g", sw.bias_g)
    check_ranges(sw, SWITCH_LIMITS, zero_ok=("sample_rate_hz",))
    if float(sw.noise_sigma_g) > 0.0 and float(sw.sample_rate_hz) == 0.0:
        raise SettingsError("noise_sigma_g", sw.noise_sigma_g, "noise needs a sampled accelerometer (sample_rate_hz > 0)")
    if isinstance(sw.seed, (bool, np.bool_)) or not isinstance(sw.seed, numbers.Integral):
        raise SettingsError("seed", sw.seed, "not an integer")
    if int(sw.seed) < 0:
        raise SettingsError("seed", sw.seed, "must be >= 0")


def validate_hardware(hw: HardwareModel) -> None:
    """Raise ``SettingsError`` naming the offending field, else return None: the clock's fields
    (``nrv_timers.core.validate_clock``), then the switch's (:func:`validate_switch`)."""
    if not isinstance(hw, HardwareModel):
        raise SettingsError("hardware", type(hw).__name__, "not a HardwareModel")
    validate_clock(hw.clock)
    validate_switch(hw)


def check_level(threshold_g: float, sw) -> None:
    """The switch closes at threshold_g + threshold_offset_g (sensed): refused unless > 0."""
    if not float(threshold_g) + float(sw.threshold_offset_g) > 0.0:
        raise SettingsError(
            "threshold_offset_g",
            sw.threshold_offset_g,
            f"closing level threshold_g + offset = {float(threshold_g) + float(sw.threshold_offset_g):g} g must be > 0",
        )


def switch_suspects(models: list) -> np.ndarray:
    """Mask of the objects (with the switch model's fields) that might fail :func:`validate_switch`
    (vectorised; conservative: every one that fails is flagged, some that pass may be)."""
    bad = np.fromiter((type(o.seed) is not int or o.seed < 0 for o in models), bool, len(models))
    with np.errstate(invalid="ignore"):
        vals = {}
        for f in ("threshold_offset_g", "dwell_s", "sample_rate_hz", "noise_sigma_g", "bias_g"):
            v, plain = plain_reals(models, f)
            bad |= ~(plain & np.isfinite(v))
            vals[f] = v
        for f in ("dwell_s", "sample_rate_hz", "noise_sigma_g"):
            bad |= ~(vals[f] >= 0.0)
        for f, (lo, hi) in SWITCH_LIMITS.items():
            v = vals[f]
            inside = (v >= lo) & (v <= hi)
            if f == "sample_rate_hz":
                inside |= v == 0.0
            bad |= ~inside
        bad |= (vals["noise_sigma_g"] > 0.0) & (vals["sample_rate_hz"] == 0.0)
    return bad


def _hardware_suspects(models: list) -> np.ndarray:
    """Mask of the hardware models that might fail :func:`validate_hardware` (vectorised; every
    object is a HardwareModel, ``per_lane`` checked: a subclass goes through the one-object check)."""
    bad = np.fromiter((type(o) is not HardwareModel for o in models), bool, len(models))
    return bad | clock_suspects([o.clock for o in models]) | switch_suspects(models)


def _level_ok(settings: list, models: list) -> np.ndarray:
    lvl = np.array([float(s.threshold_g) + float(h.threshold_offset_g) for s, h in zip(settings, models)])
    return lvl > 0.0


#: the per-lane hardware of the offline wiring (``nrv_timers.core.check_lanes``): the whole
#: hardware model, the closing level checked against the lane's threshold
HARDWARE_LANES = LaneHardware(HardwareModel, "hw", validate_hardware, _hardware_suspects, check_level, _level_ok)
