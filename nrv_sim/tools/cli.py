"""``python -m nrv_sim fly``: fly one offline NRV trajectory and report it.

Prints the event table and the recovery criteria (or, with ``--json``, the
flight summary, schema ``nrv-flight-summary/1``, see docs/flight_summary.md).
Bad input: one line on stderr naming the file/field/value, exit status 2.
"""
from __future__ import annotations

import csv
import json

from nrv_sim import units as u
from nrv_sim.batch import PHASE_NAMES
from nrv_sim.errors import InputError, run_cli
from nrv_ros.args import ArgumentParser
from nrv_sim.outputs import Outputs, write_with
from nrv_sim.flight import fly_spec
from nrv_sim.options import add_flight_options, flight_spec
from nrv_timers.core import SettingsError

def _timer_errors(fn):
    try:
        return fn()
    except SettingsError as e:
        raise InputError(None, "timer " + e.field, e.value, e.reason) from None


def write_csv(path, header, rows):
    """Write a CSV file to ``path`` (a temporary of :class:`nrv_sim.outputs.Outputs`)."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


def write_csv_atomic(path, header, rows, what=None):
    """One CSV output, atomically (nrv_sim.outputs)."""
    return write_with(path, lambda t: write_csv(t, header, rows), what)


TRAJ_COLUMNS = ("t_s", "altitude_m", "altitude_ft", "velocity_mps", "velocity_fps", "flight_path_angle_deg",
                "downrange_m", "mach", "reynolds_per_ft", "q_pa", "q_psf", "ax_g", "ca", "ca_min", "ca_nom", "ca_max", "phase")


def trajectory_rows(tr):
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
        out.append(f"peak q {s['peak_q']['q_psf']:.0f} psf at t = {s['peak_q']['t_s']:.3f} s, {s['arming_to_peak_q_s']:.3f} s after arming")
    out.append("loads, peak A_x per phase [g of the flying body's weight]:")
    ol = s["opening_load"]
    for ph, d in (s.get("loads") or {}).items():
        if d["peak_ax_g"] is None:
            continue
        line = f"  {ph:<13}{d['body']:<14}{d['peak_ax_g']:7.1f} g total"
        if d.get("canopy_peak_ax_g") is not None:
            line += f"; canopy alone {d['canopy_peak_ax_g']:.1f} g"
            kn = ol.get(f"{ph}_knacke_infinite_mass_g")
            if kn is not None:
                line += f" (Knacke infinite-mass estimate of the canopy force {kn:.1f} g)"
        out.append(line)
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
    spec = flight_spec(args)
    with Outputs() as out:     # outputs checked before the flight; committed together at the end
        csv_tmp = out.add(args.csv, "--csv") if args.csv is not None else None
        plot_tmp = out.add(args.plot, "--plot", suffix=".png") if args.plot is not None else None
        res = _timer_errors(lambda: fly_spec(spec))
        s = res.summary
        if csv_tmp:
            try:
                write_csv(csv_tmp, TRAJ_COLUMNS, trajectory_rows(res.trajectory()))
            except OSError as e:
                raise InputError(None, "--csv", args.csv, f"cannot write ({e.strerror})") from None
        if plot_tmp:
            # lazy: keeps matplotlib off start-up
            from nrv_sim.tools.plots import plot_flight, use_file_backend  # matplotlib only when plotting
            use_file_backend()
            plot_flight(res, plot_tmp)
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
    ap = ArgumentParser(prog="python -m nrv_sim", description="NRV flight physics (offline).")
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
