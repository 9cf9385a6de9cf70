"""``python -m nrv_sim fly``: fly one offline NRV trajectory and report it.

Prints the event table and the recovery criteria (or, with ``--json``, the
flight summary, schema ``nrv-flight-summary/1``, see docs/flight_summary.md).
Bad input: one line on stderr naming the file/field/value, exit status 2.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
from pathlib import Path

from nrv_sim import units as u
from nrv_sim.errors import InputError, run_cli

CA_CHOICES = ("nominal", "min", "max")


def add_flight_options(ap: argparse.ArgumentParser):
    """Options shared by ``python -m nrv_sim fly`` and ``nrv fly``."""
    ap.add_argument("--mission", default=None, help="mission file (YAML; default: the paper's NRV, nrv_sim/data/mission_nrv.yaml)")
    ap.add_argument("--aero-full", default=None, metavar="CSV", help="your own full-vehicle C_A table (same format as nrv_sim/data/aero_full_vehicle.csv)")
    ap.add_argument("--aero-nose", default=None, metavar="CSV", help="your own nose-section C_A table (format of nrv_sim/data/aero_nose.csv)")
    ap.add_argument("--chute", default=None, metavar="YAML", help="parachute file (format of nrv_sim/data/chute_nrv.yaml)")
    ap.add_argument("--ca-before", choices=CA_CHOICES, default="nominal", help="C_A before separation: nominal, C_A_min or C_A_max (default nominal)")
    ap.add_argument("--ca-after", choices=CA_CHOICES, default="nominal", help="C_A after separation (default nominal)")
    ap.add_argument("--ca-history", default=None, metavar="CSV",
                    help="time-tabulated C_A history (columns t_s,ca or t_s,ca_fraction; t from the start at 100 kft); overrides --ca-before/--ca-after")
    ap.add_argument("--gamma0-deg", type=float, default=None, help="initial flight-path angle, deg, negative = down (default: mission file, -27.55)")
    ap.add_argument("--t-sep-s", type=float, default=None, help="separation timer, s after the g-switch arms (default 2.5)")
    ap.add_argument("--t-cd-s", type=float, default=None, help="chute timer, s after separation (default 8.14)")
    ap.add_argument("--threshold-g", type=float, default=None, help="g-switch arming threshold, g (default 35)")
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


def hardware_from_args(args):
    """HardwareModel from the options above; InputError naming the option when invalid."""
    from nrv_timers.core import HardwareModel, SettingsError, validate_hardware
    names = {"clock_tick_s": "--timer-tick-s", "clock_drift_ppm": "--timer-drift-ppm",
             "threshold_offset_g": "--threshold-offset-g", "dwell_s": "--gswitch-dwell-s",
             "sample_rate_hz": "--accel-rate-hz", "noise_sigma_g": "--accel-noise-g", "bias_g": "--accel-bias-g",
             "seed": "--seed"}
    hw = HardwareModel(clock_tick_s=args.timer_tick_s, clock_drift_ppm=args.timer_drift_ppm,
                       threshold_offset_g=args.threshold_offset_g, dwell_s=args.gswitch_dwell_s,
                       sample_rate_hz=args.accel_rate_hz, noise_sigma_g=args.accel_noise_g,
                       bias_g=args.accel_bias_g, seed=args.seed)
    try:
        validate_hardware(hw)
    except SettingsError as e:
        raise InputError(None, names.get(e.field, e.field), e.value, e.reason) from None
    return hw


def build_flight_inputs(args):
    """Validate the shared options; returns (mission, kwargs for flight.fly). Raises InputError."""
    from nrv_sim.config import DEFAULT_MISSION, load_mission
    from nrv_sim.history import load_tabulated
    for name in ("gamma0_deg", "t_sep_s", "t_cd_s", "threshold_g", "density_scale"):
        v = getattr(args, name)
        if v is not None and not math.isfinite(v):
            raise InputError(None, "--" + name.replace("_", "-"), v, "not finite")
    if args.gamma0_deg is not None and not (-90.0 < args.gamma0_deg < 0.0):
        raise InputError(None, "--gamma0-deg", args.gamma0_deg, "entry angle must point downward (-90 < gamma0 < 0)")
    if args.t_sep_s is not None and args.t_sep_s < 0:
        raise InputError(None, "--t-sep-s", args.t_sep_s, "must be >= 0")
    if args.t_cd_s is not None and args.t_cd_s <= 0:
        raise InputError(None, "--t-cd-s", args.t_cd_s, "must be > 0")
    if args.threshold_g is not None and args.threshold_g <= 0:
        raise InputError(None, "--threshold-g", args.threshold_g, "must be > 0")
    if not (0.2 <= args.density_scale <= 5.0):
        raise InputError(None, "--density-scale", args.density_scale, "out of range [0.2, 5]")
    mission = load_mission(args.mission or DEFAULT_MISSION, aero_full=args.aero_full, aero_nose=args.aero_nose, chute=args.chute)
    kw = dict(ca_before=args.ca_before, ca_after=args.ca_after, gamma0_deg=args.gamma0_deg,
              t_sep_s=args.t_sep_s, t_cd_s=args.t_cd_s, threshold_g=args.threshold_g,
              density_scale=args.density_scale, hardware=hardware_from_args(args))
    if args.ca_history:
        kw["history"] = load_tabulated(args.ca_history)
    return mission, kw


def _timer_errors(fn):
    from nrv_timers.core import SettingsError
    try:
        return fn()
    except SettingsError as e:
        raise InputError(None, "timer " + e.field, e.value, e.reason) from None


def write_csv_atomic(path, header, rows):
    path = Path(path)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    try:
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(header)
            w.writerows(rows)
        tmp.replace(path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise InputError(path, None, None, f"cannot write ({e.strerror})") from None


TRAJ_COLUMNS = ("t_s", "altitude_m", "altitude_ft", "velocity_mps", "velocity_fps", "flight_path_angle_deg",
                "downrange_m", "mach", "reynolds_per_ft", "q_pa", "q_psf", "ax_g", "ca", "ca_min", "ca_nom", "ca_max", "phase")


def trajectory_rows(tr):
    from nrv_sim.batch import PHASE_NAMES
    n = tr["t_s"].size
    for i in range(n):
        yield (f"{tr['t_s'][i]:.9f}", f"{tr['altitude_m'][i]:.4f}", f"{u.m_to_ft(tr['altitude_m'][i]):.3f}",
               f"{tr['velocity_mps'][i]:.5f}", f"{u.mps_to_fps(tr['velocity_mps'][i]):.4f}",
               f"{u.rad_to_deg(tr['flight_path_angle_rad'][i]):.6f}", f"{tr['downrange_m'][i]:.3f}",
               f"{tr['mach'][i]:.5f}", f"{u.per_m_to_per_ft(tr['reynolds_per_m'][i]):.6g}",
               f"{tr['q_pa'][i]:.3f}", f"{u.pa_to_psf(tr['q_pa'][i]):.4f}", f"{tr['ax_g'][i]:.5f}",
               f"{tr['ca'][i]:.6f}", f"{tr['ca_min'][i]:.6f}", f"{tr['ca_nom'][i]:.6f}", f"{tr['ca_max'][i]:.6f}",
               PHASE_NAMES[int(tr['phase'][i])])


def format_report(s: dict) -> str:
    out = []
    st = s["settings"]
    out.append(f"NRV flight: gamma0 {st['gamma0_deg']:.2f} deg, V0 {st['velocity0_fps']:.0f} ft/s at {st['altitude0_ft']:.0f} ft; "
               f"timers: arm at {st['threshold_g']:g} g, separation +{st['t_sep_s']:g} s, chute +{st['t_cd_s']:g} s")
    out.append(f"C_A history: {json.dumps(s['ca_history'])[:120]}")
    out.append("")
    out.append(f"{'event':<22}{'t [s]':>11}{'h [ft]':>11}{'V [ft/s]':>10}{'gamma':>8}{'Mach':>8}{'q [psf]':>10}{'A_x [g]':>9}{'C_A':>8}")
    for e in s["events"]:
        x = e["state"]
        out.append(f"{e['name']:<22}{e['t_s']:>11.6f}{x['altitude_ft']:>11.1f}{x['velocity_fps']:>10.1f}"
                   f"{x['flight_path_angle_deg']:>8.2f}{x['mach']:>8.3f}{x['q_psf']:>10.1f}{x['ax_g']:>9.2f}{x['ca']:>8.4f}")
    out.append("")
    if s.get("arming_to_peak_q_s") is not None:
        out.append(f"peak q {s['peak_q']['q_psf']:.0f} psf at t = {s['peak_q']['t_s']:.3f} s, {s['arming_to_peak_q_s']:.3f} s after arming; peak A_x {s['peak_ax_g']:.1f} g")
    ol = s["opening_load"]
    if ol.get("drogue_peak_g") is not None:
        out.append(f"opening load (trajectory peak / Knacke infinite-mass bound C_x q_s (C_D S)_0): drogue {ol['drogue_peak_g']:.1f} g / {ol['drogue_knacke_infinite_mass_g']:.1f} g"
                   + (f", main {ol['main_peak_g']:.1f} g / {ol['main_knacke_infinite_mass_g']:.1f} g" if ol.get("main_peak_g") is not None else ""))
    out.append("recovery criteria:")
    c = s["criteria"]
    q, h, v = c["q_at_deployment"], c["deployment_altitude"], c["touchdown_speed"]
    fmt = lambda x, f: "n/a" if x is None else f.format(x)  # noqa: E731
    out.append(f"  q at chute deployment   {fmt(q['value_psf'], '{:8.1f}')} psf  in [{q['min_psf']:g}, {q['max_psf']:g}]  {'PASS' if q['pass'] else 'FAIL'}")
    out.append(f"  deployment altitude     {fmt(h['value_ft'], '{:8.1f}')} ft   >= {h['min_ft']:g}           {'PASS' if h['pass'] else 'FAIL'}")
    out.append(f"  touchdown speed         {fmt(v['value_fps'], '{:8.1f}')} ft/s <= {v['max_fps']:g}             {'PASS' if v['pass'] else 'FAIL'}")
    out.append(f"  all criteria: {'PASS' if c['all_pass'] else 'FAIL'}")
    if s.get("late_command_s"):
        out.append(f"WARNING: a timer command was applied {s['late_command_s'] * 1e3:.3f} ms late")
    return "\n".join(out)


def cmd_fly(args) -> int:
    from nrv_sim.flight import fly
    mission, kw = build_flight_inputs(args)
    for p in (args.csv, args.plot):
        if p and not Path(p).resolve().parent.is_dir():
            raise InputError(p, None, None, "output directory does not exist")
    res = _timer_errors(lambda: fly(mission, **kw))
    s = res.summary
    if args.csv:
        write_csv_atomic(args.csv, TRAJ_COLUMNS, trajectory_rows(res.trajectory()))
    if args.plot:
        from nrv_sim.tools.plots import plot_flight
        plot_flight(res, args.plot)
    if args.json:
        print(json.dumps(s, indent=2))
    else:
        print(format_report(s))
        if args.csv:
            print(f"trajectory written to {args.csv}")
        if args.plot:
            print(f"plot written to {args.plot}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m nrv_sim", description="NRV flight physics (offline).")
    sub = ap.add_subparsers(dest="cmd", required=True)
    fp = sub.add_parser("fly", help="fly one trajectory from 100 kft to touchdown and print the event table and criteria",
                        description="Fly one offline NRV trajectory (paper's Eq. 1, 1962 standard atmosphere, C_A tables with "
                                    "bounds, onboard timers, jettison, drogue and main canopy) and print the event table "
                                    "and the recovery criteria.")
    add_flight_options(fp)
    fp.add_argument("--csv", default=None, metavar="PATH", help="write the trajectory (every integrator step and event) as CSV")
    fp.add_argument("--plot", default=None, metavar="PATH", help="write a PNG of h, V, q, A_x and C_A (with bounds) against time, events marked")
    fp.add_argument("--json", action="store_true", help="print the flight summary as JSON (schema nrv-flight-summary/1) instead of the report")
    args = ap.parse_args(argv)
    return run_cli({"fly": cmd_fly}[args.cmd], args)
