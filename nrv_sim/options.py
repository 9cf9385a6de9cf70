"""The flight option set: one declaration of the options every flight command and node takes.

``python -m nrv_sim fly``, ``nrv fly`` and the simulator node (``ros2 run nrv_sim sim``) declare
the same options with :func:`add_flight_options` and turn the parsed values into the flight they
specify, a :class:`nrv_sim.spec.FlightSpec`, with :func:`flight_spec` (validated once, here; bad
input is an :class:`~nrv_sim.errors.InputError` naming the option).

A floor-0 module: it declares options on the parser it is given and reads a parsed namespace,
so it needs no argparse import (the commands and nodes own their parsers).
"""
from __future__ import annotations

import math

from nrv_sim.config import DEFAULT_MISSION, check_entry_angle, load_mission
from nrv_sim.errors import InputError
from nrv_sim.hardware import HardwareModel, validate_hardware
from nrv_sim.history import load_tabulated
from nrv_sim.inputs import check_input
from nrv_sim.spec import FlightSpec
from nrv_timers.core import SettingsError
from nrv_timers.options import TIMER_OPTIONS, add_timer_options

CA_CHOICES = ("nominal", "min", "max")


def add_flight_options(ap):
    """Declare the flight options on ``ap`` (an argparse parser or argument group)."""
    ap.add_argument("--mission", default=None, help="mission file (YAML; default: the paper's NRV, nrv_sim/data/mission_nrv.yaml)")
    ap.add_argument("--aero-full", default=None, metavar="CSV", help="your own full-vehicle C_A table (same format as nrv_sim/data/aero_full_vehicle.csv)")
    ap.add_argument("--aero-nose", default=None, metavar="CSV", help="your own nose-section C_A table (format of nrv_sim/data/aero_nose.csv)")
    ap.add_argument("--chute", default=None, metavar="YAML", help="parachute file (format of nrv_sim/data/chute_nrv.yaml)")
    ap.add_argument("--ca-before", choices=CA_CHOICES, default="nominal", help="C_A before separation: nominal, C_A_min or C_A_max (default nominal)")
    ap.add_argument("--ca-after", choices=CA_CHOICES, default="nominal", help="C_A after separation (default nominal)")
    ap.add_argument("--ca-history", default=None, metavar="CSV",
                    help="time-tabulated C_A history (columns t_s,ca or t_s,ca_fraction; t from the start at 100 kft); overrides --ca-before/--ca-after")
    ap.add_argument("--gamma0-deg", type=float, default=None, help="initial flight-path angle, deg, negative = down (default: mission file, -27.55)")
    add_timer_options(ap, default_text="the mission file's")
    ap.add_argument("--density-scale", type=float, default=1.0, help="multiply the standard-atmosphere density (dispersion), default 1")
    hw = ap.add_argument_group("timer hardware realism (all off by default: the paper's ideal timers)")
    hw.add_argument("--timer-tick-s", type=float, default=0.0, help="timer clock resolution, s (e.g. 0.001); commands fire on the next tick edge")
    hw.add_argument("--timer-drift-ppm", type=float, default=0.0, help="timer clock drift, ppm (positive = fast clock, fires early)")
    hw.add_argument("--threshold-offset-g", type=float, default=0.0, help="g-switch closing level minus the nominal threshold, g (tolerance)")
    hw.add_argument("--gswitch-dwell-s", type=float, default=0.0, help="A_x must stay at or above the level this long before the switch latches, s")
    hw.add_argument("--accel-rate-hz", type=float, default=0.0, help="sample the accelerometer at this rate (0 = continuous analog g-switch)")
    hw.add_argument("--accel-noise-g", type=float, default=0.0, help="accelerometer noise, 1-sigma per sample, g (needs --accel-rate-hz)")
    hw.add_argument("--accel-bias-g", type=float, default=0.0, help="accelerometer bias, g")
    hw.add_argument("--seed", type=int, default=0, help="noise seed (deterministic)")


#: the hardware model's fields (nrv_sim.hardware.HardwareModel) and the options that set them
HARDWARE_OPTIONS = {"clock_tick_s": "--timer-tick-s", "clock_drift_ppm": "--timer-drift-ppm",
                    "threshold_offset_g": "--threshold-offset-g", "dwell_s": "--gswitch-dwell-s",
                    "sample_rate_hz": "--accel-rate-hz", "noise_sigma_g": "--accel-noise-g",
                    "bias_g": "--accel-bias-g", "seed": "--seed"}


def hardware_option_args(hw, style="options", fields=None) -> list:
    """Command-line arguments that give another process the hardware model ``hw`` beyond its tick
    (a closed loop carries the tick separately, ``--clock-tick-s``): the non-zero fields (of
    ``fields``, default all) as the flight options (``style="options"``: --timer-drift-ppm ...,
    what the simulator node takes) or as the timer node's own (``style="fields"``:
    --clock-drift-ppm ..., the HardwareModel names; the timer node takes only its clock's)."""
    out = []
    for f, opt in HARDWARE_OPTIONS.items():
        v = getattr(hw, f)
        if f != "clock_tick_s" and v and (fields is None or f in fields):
            out += [opt if style == "options" else "--" + f.replace("_", "-"), str(v)]
    return out


def hardware_from_args(args):
    """HardwareModel from the options above; InputError naming the option when invalid."""
    hw = HardwareModel(clock_tick_s=args.timer_tick_s, clock_drift_ppm=args.timer_drift_ppm,
                       threshold_offset_g=args.threshold_offset_g, dwell_s=args.gswitch_dwell_s,
                       sample_rate_hz=args.accel_rate_hz, noise_sigma_g=args.accel_noise_g,
                       bias_g=args.accel_bias_g, seed=args.seed)
    try:
        validate_hardware(hw)
    except SettingsError as e:
        raise InputError(None, HARDWARE_OPTIONS.get(e.field, e.field), e.value, e.reason) from None
    return hw


def flight_spec(args):
    """The flight the shared options specify, validated once (:class:`nrv_sim.spec.FlightSpec`).
    Raises InputError naming the option."""
    mission, kw = _checked_options(args)
    try:
        return FlightSpec.build(mission, **kw)
    except SettingsError as e:       # the timer's own limits, named by their option
        raise InputError(None, TIMER_OPTIONS.get(e.field, "--" + e.field.replace("_", "-")), e.value, e.reason) from None


def _checked_options(args):
    """The shared options checked one by one (option names in the errors): (mission, keywords of
    FlightSpec.build). Raises InputError."""
    for name in ("mission", "aero_full", "aero_nose", "chute", "ca_history"):
        if getattr(args, name) == "":
            raise InputError(None, "--" + name.replace("_", "-"), "", "empty file name")
    for name in ("gamma0_deg", "t_sep_s", "t_cd_s", "threshold_g", "density_scale"):
        v = getattr(args, name)
        if v is not None and not math.isfinite(v):
            raise InputError(None, "--" + name.replace("_", "-"), v, "not finite")
    if args.gamma0_deg is not None:
        check_entry_angle(args.gamma0_deg, None, "--gamma0-deg")
    if not (0.2 <= args.density_scale <= 5.0):
        raise InputError(None, "--density-scale", args.density_scale, "out of range [0.2, 5]")
    mission = load_mission(args.mission or DEFAULT_MISSION, aero_full=args.aero_full, aero_nose=args.aero_nose, chute=args.chute)
    kw = dict(ca_before=args.ca_before, ca_after=args.ca_after, gamma0_deg=args.gamma0_deg,
              t_sep_s=args.t_sep_s, t_cd_s=args.t_cd_s, threshold_g=args.threshold_g,
              density_scale=args.density_scale, hardware=hardware_from_args(args))
    if args.ca_history is not None:
        check_input(args.ca_history, MAX_TABLE_BYTES, "C_A history")
        kw["history"] = load_tabulated(args.ca_history)
    return mission, kw


#: an input table (C_A history) larger than this is refused before it is read
MAX_TABLE_BYTES = 16 * 1024 * 1024
