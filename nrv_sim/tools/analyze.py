"""``nrv analyze BAG [BAG2] [--out DIR]``: the post-flight data package of a recorded flight.

Writes ``DIR/report.md``, ``DIR/report.html`` (self-contained: figures embedded, see
nrv_sim/report_html.py) and PNG plots (timeseries, C_A flight check = the paper's Fig. 1
on its abscissa, deployment window; with two bags both overlaid and a differences table).

Messages are read with ``mcap`` and decoded with ``rosbags`` from the embedded ros2msg
schema text (no rclpy, no project message package needed). The vehicle (W, S per stage), criteria and
design come from the bag's attachments (what the recorder embedded); when a bag has no
such attachment the packaged default is used and the report says so.

Bad input (missing / truncated / non-MCAP / non-ros2 file, a bag without
/nrv/vehicle_state, an undecodable message type): one line on stderr, exit 2.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from nrv_sim import units as u
from nrv_bag.bagio import BagError
from nrv_sim.errors import USER_ERRORS, InputError
from nrv_sim.tools.recorded import RecordedFlight, criteria
from nrv_sim.tools.report_html import write_html
from nrv_sim.outputs import Outputs, check_output_dir, check_target
from nrv_ros.args import ArgumentParser

PHASES = ("full_vehicle", "nose", "drogue", "main", "landed")
EVENT_ORDER = ("arm", "armed", "separation", "chute_deploy", "drogue_line_stretch", "drogue_full_open",
               "main_line_stretch", "main_full_open", "touchdown")


# ----------------------------------------------------------------------------- plots
def _events_lines(ax, fl: RecordedFlight, style="--", label=True):
    colors = {"armed": "tab:orange", "separation": "tab:red", "chute_deploy": "tab:green",
              "drogue_full_open": "tab:olive", "main_full_open": "tab:cyan", "touchdown": "k"}
    for name, e in fl.events().items():
        if name in colors:
            ax.axvline(e["t_s"], color=colors[name], ls=style, lw=0.8, label=name if label else None)


def plot_timeseries(flights: list[RecordedFlight], path: Path, t_max: float | None = None) -> None:
    import matplotlib.pyplot as plt  # lazy: keeps matplotlib off start-up
    panels = (("altitude", lambda f: u.m_to_ft(f.s["altitude_m"]) / 1000, "h [kft]"),
              ("velocity", lambda f: u.mps_to_fps(f.s["velocity_mps"]), "V [ft/s]"),
              ("gamma", lambda f: np.degrees(f.s["flight_path_angle_rad"]), "gamma [deg]"),
              ("q", lambda f: u.pa_to_psf(f.s["q_pa"]), "q [psf]"),
              ("mach", lambda f: f.s["mach"], "Mach"),
              ("ax", lambda f: f.s["ax_g"], "A_x [g]"),
              ("ca", lambda f: f.ca_reconstructed(), "C_A (telemetry)"))
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 15), sharex=True)
    for j, fl in enumerate(flights):
        t = fl.s["t_s"]
        for k, (_n, fn, lab) in enumerate(panels):
            ax = axes[k]
            ax.plot(t, fn(fl), lw=1.0, ls="-" if j == 0 else ":", label=Path(fl.bag).name)
            ax.set_ylabel(lab)
            _events_lines(ax, fl, "--" if j == 0 else ":", label=(k == 0 and j == 0))
    axes[3].set_yscale("log")
    axes[0].legend(fontsize=7, ncol=3)
    if t_max:
        axes[-1].set_xlim(0, t_max)
    axes[-1].set_xlabel("sim time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def plot_ca_check(flights: list[RecordedFlight], path: Path) -> None:
    """The paper's Fig. 1 flight check: telemetry C_A vs nominal and bounds on the abscissa."""
    import matplotlib.pyplot as plt  # lazy: keeps matplotlib off start-up
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for j, fl in enumerate(flights):
        x, ca, s = fl.abscissa(), fl.ca_reconstructed(), fl.s
        for k, ph in enumerate((0, 1)):
            m = (s["phase"] == ph) & np.isfinite(ca) & np.isfinite(x)
            if not m.any():
                continue
            ax = axes[k]
            o = np.argsort(x[m])
            if j == 0:
                ax.fill_between(x[m][o], s["ca_min"][m][o], s["ca_max"][m][o], color="0.85",
                                label="C_A bounds (table)")
                if np.all(np.isfinite(s["ca_nom"][m])):
                    ax.plot(x[m][o], s["ca_nom"][m][o], "k--", lw=0.8, label="nominal (table)")
                else:
                    ax.plot(x[m][o], 0.5 * (s["ca_min"][m][o] + s["ca_max"][m][o]), "k--", lw=0.8,
                            label="nominal (mid-band: bag without ca_nom)")
                ax.plot(x[m][o], s["ca"][m][o], color="0.4", lw=0.8, label="C_A in use (sim)")
            ax.plot(x[m], ca[m], ".", ms=2, label=f"telemetry A_x W/(q S): {Path(fl.bag).name}")
    axes[0].set_xscale("log")
    axes[0].set_xlabel("M / sqrt(Re per ft)  (full vehicle, before separation)")
    axes[1].set_xlabel("Mach  (nose section, after separation)")
    for ax in axes:
        ax.set_ylabel("C_A")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def plot_deployment(flights: list[RecordedFlight], path: Path) -> None:
    import matplotlib.pyplot as plt  # lazy: keeps matplotlib off start-up
    fl0 = flights[0]
    c = fl0.criteria
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.axvspan(c["q_deploy_min_psf"], c["q_deploy_max_psf"], color="tab:green", alpha=0.12,
               label=f"q window {c['q_deploy_min_psf']:g}-{c['q_deploy_max_psf']:g} psf")
    ax.axhline(c["deploy_altitude_min_ft"] + c["ground_altitude_ft"], color="tab:red", ls="--",
               label=f"{c['deploy_altitude_min_ft']:g} ft floor")
    if fl0.q_pred:
        ax.axvspan(*fl0.q_pred, color="tab:blue", alpha=0.15, label="design's predicted [q_min, q_max]")
    for fl in flights:
        s = fl.s
        m = (s["phase"] >= 1) & (s["phase"] <= 2)
        ax.plot(u.pa_to_psf(s["q_pa"][m]), u.m_to_ft(s["altitude_m"][m]), lw=0.8,
                label=f"trajectory {Path(fl.bag).name}")
        dep = fl.events().get("chute_deploy")
        if dep:
            ax.plot(u.pa_to_psf(dep["q_pa"]), u.m_to_ft(dep["altitude_m"]), "o", ms=7,
                    label=f"deployment {Path(fl.bag).name}")
    ax.set_xscale("log")
    ax.set_xlim(100, 1e5)
    ax.set_ylim(0, 30000)
    ax.set_xlabel("dynamic pressure q [psf]")
    ax.set_ylabel("altitude [ft]")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


# ----------------------------------------------------------------------------- report
def _fmt(v, nd=4):
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "PASS" if v else "FAIL"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        return f"{v:.{nd}g}" if abs(v) < 1e5 else f"{v:.0f}"
    return str(v)


def _table(head: list[str], rows: list[list]) -> list[str]:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(_fmt(x) for x in r) + " |" for r in rows]
    return out


def flight_section(fl: RecordedFlight, label: str) -> list[str]:
    L = [f"## {label}: `{fl.bag}`", ""]
    ev = fl.events()
    L += ["### Event timeline", ""]
    rows = []
    for name, e in ev.items():
        rows.append([name, e["t_s"], u.m_to_ft(e["altitude_m"]), u.mps_to_fps(e["velocity_mps"]),
                     math.degrees(e["flight_path_angle_rad"]), u.pa_to_psf(e["q_pa"]), e["mach"],
                     e["ax_g"], PHASES[int(e["phase"])] if 0 <= e["phase"] < 5 else e["phase"]])
    L += _table(["event", "t [s]", "h [ft]", "V [ft/s]", "gamma [deg]", "q [psf]", "Mach", "A_x [g]",
                 "phase (state)"], rows) + [""]
    tt = fl.timer_times()
    if tt:
        L += ["Timer node's own report (last /nrv/timer_status): "
              + ", ".join(f"{k} = {_fmt(v, 10)}" for k, v in tt.items()), ""]
    L += ["### Recovery criteria", ""]
    L += _table(["criterion", "value", "unit", "limit", "result"],
                [[r["criterion"], r["value"], r["unit"], r["limit"], bool(r["pass"])] for r in criteria(fl)])
    allp = all(r["pass"] for r in criteria(fl))
    L += ["", f"**Overall: {'PASS' if allp else 'FAIL'}**", ""]
    ol = fl.opening_load()
    L += ["### Opening load", ""] + _table(["quantity", "value [g]"], [[k, v] for k, v in ol.items()]) + [""]
    ca, s = fl.ca_reconstructed(), fl.s
    L += ["### C_A flight check (paper Fig. 1)", ""]
    rows = []
    for ph, name, absc in ((0, "full vehicle", "M/sqrt(Re per ft)"), (1, "nose section", "Mach")):
        m = (s["phase"] == ph) & np.isfinite(ca)
        if not m.any():
            continue
        inside = np.mean((ca[m] >= s["ca_min"][m] - 1e-9) & (ca[m] <= s["ca_max"][m] + 1e-9))
        dev = np.max(np.abs(ca[m] - s["ca"][m]))
        rows.append([name, absc, int(m.sum()), f"{100 * inside:.1f} %", dev])
    L += _table(["stage", "abscissa", "samples", "telemetry C_A within bounds", "max |C_A tel - C_A sim|"], rows)
    L += ["", "C_A from telemetry = A_x W / (q S), W and S of the current stage from "
          f"`{fl.vehicle_source}`; nominal = the table's C_A_nom the simulator reports (mid-band for bags without it).", ""]
    L += ["### Settings and design used", ""]
    su = fl.settings_used()
    L += _table(["setting", "value"], [[k, v] for k, v in su.items()] or [["(none recorded)", ""]]) + [""]
    L += [f"- design: `{fl.design_name or '(no design attachment)'}`"
          + (f", predicted q window {fl.q_pred[0]:.0f}-{fl.q_pred[1]:.0f} psf" if fl.q_pred else ""),
          f"- mission: `{fl.mission_source}`; vehicle `{fl.vehicle_name}` (`{fl.vehicle_source}`)", ""]
    L += ["### Provenance", ""]
    prov = [["bag", fl.bag], ["messages", sum(fl.counts.values())],
            ["duration (sim) [s]", fl.reader.duration_ns / 1e9]]
    for k in ("run_name", "code_version", "recorder", "started_utc", "data_hash", "hash.mission",
              "hash.vehicle", "hash.aero_full_vehicle", "hash.aero_nose", "hash.chute"):
        if k in fl.run:
            prov.append([k, fl.run[k]])
    if fl.summary_json:
        pv = fl.summary_json.get("provenance") or {}
        if "code_version" in pv:
            prov.append(["simulator code_version (summary)", pv["code_version"]])
    L += _table(["item", "value"], prov) + [""]
    L += ["Topics: " + ", ".join(f"`{t}` {n}" for t, n in fl.counts.items()), ""]
    if fl.notes:
        L += ["Notes: " + "; ".join(fl.notes), ""]
    return L


def compare(a: RecordedFlight, b: RecordedFlight) -> list[str]:
    ea, eb = a.events(), b.events()
    rows = []
    for name in [n for n in ea if n in eb]:
        rows.append([f"t {name} [s]", ea[name]["t_s"], eb[name]["t_s"], eb[name]["t_s"] - ea[name]["t_s"]])
    for name, key, conv, unit in (("chute_deploy", "q_pa", u.pa_to_psf, "psf"),
                                  ("chute_deploy", "altitude_m", u.m_to_ft, "ft"),
                                  ("chute_deploy", "mach", float, "-"),
                                  ("touchdown", "velocity_mps", u.mps_to_fps, "fps")):
        if name in ea and name in eb:
            va, vb = conv(ea[name][key]), conv(eb[name][key])
            rows.append([f"{key} at {name} [{unit}]", va, vb, vb - va])
    ta, tb = a.timer_times(), b.timer_times()
    for k in ta:
        if k in tb:
            rows.append([f"timer {k}", ta[k], tb[k], tb[k] - ta[k]])
    ia, ib = np.argmax(a.s["q_pa"]), np.argmax(b.s["q_pa"])
    rows.append(["peak q [psf]", u.pa_to_psf(a.s["q_pa"][ia]), u.pa_to_psf(b.s["q_pa"][ib]),
                 u.pa_to_psf(b.s["q_pa"][ib] - a.s["q_pa"][ia])])
    # state difference on the common time grid
    t0, t1 = max(a.s["t_s"][0], b.s["t_s"][0]), min(a.s["t_s"][-1], b.s["t_s"][-1])
    grid = np.linspace(t0, t1, 2000) if t1 > t0 else np.array([t0])
    for k, conv, unit in (("altitude_m", u.m_to_ft, "ft"), ("velocity_mps", u.mps_to_fps, "fps")):
        d = np.interp(grid, b.s["t_s"], conv(b.s[k])) - np.interp(grid, a.s["t_s"], conv(a.s[k]))
        rows.append([f"max |delta {k}| over common time [{unit}]", None, None, float(np.max(np.abs(d)))])
    ca_, cb_ = criteria(a), criteria(b)
    for x, y in zip(ca_, cb_):
        rows.append([f"{x['criterion']}", "PASS" if x["pass"] else "FAIL", "PASS" if y["pass"] else "FAIL", ""])
    return ["## Differences (bag 2 - bag 1)", ""] + _table(["quantity", "bag 1", "bag 2", "difference"], rows) + [""]


REPORT_FILES = ("timeseries.png", "timeseries_entry.png", "ca_flight_check.png", "deployment.png", "report.md")
HTML_FILES = ("timeline.png", "report.html")      # written by nrv_sim.tools.report_html after the commit


def analyze(bags: list[str], out: Path) -> Path:
    """Write the report into ``out`` (checked first; the files are written to temporaries and
    committed together; a failing run leaves nothing, and removes ``out`` if it created it)."""
    from nrv_sim.tools.plots import use_file_backend  # lazy: keeps matplotlib off start-up
    t0 = time.perf_counter()
    out = check_output_dir(out, "--out")
    made = not out.exists()
    if not made and ((out / "metadata.yaml").exists() or any(out.glob("*.mcap"))):
        raise InputError(None, "--out", str(out), "is a bag folder (a report never goes into a bag)")
    if not made:
        for name in REPORT_FILES + HTML_FILES:       # every target replaceable, before any work
            check_target(out / name, "--out")
    flights = [RecordedFlight(b) for b in bags]
    use_file_backend()
    if made:
        out.mkdir()
    try:
        with Outputs() as res:
            tmp = {name: res.add(out / name, "--out") for name in REPORT_FILES}
            lines = _write_report(flights, bags, tmp, t0)
        write_html(lines, out, flights)   # report.html beside it: self-contained (figures embedded)
    except BaseException:
        if made:
            import shutil
            shutil.rmtree(out, ignore_errors=True)
        raise
    return out / "report.md"


def _write_report(flights, bags, tmp: dict, t0: float) -> None:
    plot_timeseries(flights, tmp["timeseries.png"])
    t_sep = max((f.events().get("chute_deploy", {"t_s": 30.0})["t_s"] for f in flights))
    plot_timeseries(flights, tmp["timeseries_entry.png"], t_max=t_sep + 10)
    plot_ca_check(flights, tmp["ca_flight_check.png"])
    plot_deployment(flights, tmp["deployment.png"])
    L = ["# NRV post-flight report", "",
         "Bags: " + ", ".join(f"`{b}`" for b in bags), "",
         "![timeseries (entry)](timeseries_entry.png)", "", "![timeseries](timeseries.png)", "",
         "![C_A flight check](ca_flight_check.png)", "", "![deployment](deployment.png)", ""]
    if len(flights) == 2:
        L += compare(*flights)
    for i, fl in enumerate(flights):
        L += flight_section(fl, f"Bag {i + 1}")
    L += [f"_Generated by nrv analyze in {time.perf_counter() - t0:.2f} s._", ""]
    tmp["report.md"].write_text("\n".join(L), encoding="utf-8")
    return L


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("bag", help="recorded flight (bag directory or .mcap)")
    ap.add_argument("bag2", nargs="?", default=None, help="second flight to overlay and compare")
    ap.add_argument("--out", default=None, help="output directory (default BAG_report)")


def cmd_analyze(args) -> int:
    from nrv_sim.tools.plots import use_file_backend  # lazy: keeps matplotlib off start-up
    use_file_backend()          # PNG files only (a command entry point: nrv analyze)
    bags = [args.bag] + ([args.bag2] if args.bag2 else [])
    out = Path(args.out) if args.out else Path(str(Path(args.bag)).rstrip("/") + "_report")
    for b in bags:
        if not Path(b).exists():
            raise BagError(b, "no such file or directory")
    rep = analyze(bags, out)
    print(f"nrv analyze: wrote {rep} (+ {len(list(out.glob('*.png')))} plots) and {out / 'report.html'}")
    return 0


def add_parser(sub) -> argparse.ArgumentParser:
    """Register ``analyze`` on an argparse subparsers object (``nrv analyze``)."""
    ap = sub.add_parser("analyze", help="post-flight report (Markdown + PNG) of one or two bags",
                        description=__doc__.split("\n\n")[0])
    add_arguments(ap)
    ap.set_defaults(func=cmd_analyze)
    return ap


def main(argv=None) -> int:
    ap = ArgumentParser(prog="nrv analyze", description=__doc__.split("\n\n")[0])
    add_arguments(ap)
    args = ap.parse_args(argv)
    try:
        return cmd_analyze(args)
    except USER_ERRORS as err:
        print(f"nrv analyze: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
