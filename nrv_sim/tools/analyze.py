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
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from nrv_sim import units as u
from nrv_bag.bagio import BagError, BagReader
from nrv_sim.config import DATA_DIR, DEFAULT_MISSION, parse_mission_criteria, parse_vehicle
from nrv_sim.criteria import evaluate
from nrv_sim.errors import USER_ERRORS, InputError
from nrv_sim.inputs import parse_json_document

STATE = "/nrv/vehicle_state"
STATE_FIELDS = ("t_s", "altitude_m", "velocity_mps", "flight_path_angle_rad", "downrange_m", "mach",
                "reynolds_per_m", "q_pa", "ax_g", "ca", "ca_min", "ca_max", "phase")
PHASES = ("full_vehicle", "nose", "drogue", "main", "landed")
EVENT_ORDER = ("arm", "armed", "separation", "chute_deploy", "drogue_line_stretch", "drogue_full_open",
               "main_line_stretch", "main_full_open", "touchdown")


# ----------------------------------------------------------------------------- loading
class Flight:
    """Everything analyze needs from one bag (arrays in SI, dicts of events)."""

    def __init__(self, bag: str):
        self.bag = bag
        self.notes: list[str] = []
        r = BagReader(bag)  # one-line BagError for missing/truncated/non-MCAP/non-ros2
        self.reader = r
        if STATE not in r.topics or r.counts.get(STATE, 0) == 0:
            raise BagError(bag, f"no {STATE} messages in the bag (topics: "
                                f"{', '.join(f'{t} {n}' for t, n in r.counts.items()) or 'none'}); "
                                "not an NRV flight recording")
        self.types = dict(r.types)
        self.counts = dict(r.counts)
        self.attachments = r.attachments
        self.metadata = r.metadata
        self.run = self.metadata.get("nrv_run", {})
        self._decode()
        self._config()

    def _decode(self) -> None:
        # mcap reads the chunks; rosbags deserialises from the schema text embedded in the
        # bag (both independent of this project's code and of rclpy).
        from mcap.reader import make_reader
        from rosbags.typesys import Stores, get_typestore, get_types_from_msg
        want = [STATE, "/nrv/flight_event", "/nrv/flight_summary", "/nrv/timer_status",
                "/nrv/timer_command", "/nrv/timer_settings"]
        cols = {f: [] for f in STATE_FIELDS}
        self.events_msg, self.status, self.commands, self.settings = [], [], [], []
        self.summary = None
        store = get_typestore(Stores.EMPTY)
        for t in want:
            info = self.reader.topic_info.get(t)
            if info is None:
                continue
            try:
                store.register(get_types_from_msg(info.definition, info.type))
            except Exception as err:  # noqa: BLE001 - bad/unknown schema text
                raise BagError(self.bag, f"cannot decode {t}: unknown or unparseable message type "
                                         f"{info.type!r} ({err})") from None
        sinks = {"/nrv/flight_event": self.events_msg, "/nrv/timer_status": self.status,
                 "/nrv/timer_command": self.commands, "/nrv/timer_settings": self.settings}
        get = [(k, k) for k in STATE_FIELDS]
        from nrv_bag.bagio import _damage_is_bag_error
        for path in self.reader.files:
            with open(path, "rb") as f, _damage_is_bag_error(path):
                for schema, ch, msg in make_reader(f, validate_crcs=True).iter_messages(
                        topics=[t for t in want if t in self.types], log_time_order=False):
                    t = ch.topic
                    try:
                        m = store.deserialize_cdr(msg.data, self.types[t])
                    except Exception as err:  # noqa: BLE001
                        raise BagError(self.bag, f"cannot decode a {self.types[t]} message on "
                                                 f"{t}: {err}") from None
                    if t == STATE:
                        for k, a in get:
                            if not hasattr(m, a):
                                raise BagError(self.bag, f"topic {t}: message type {self.types[t]!r} is not the "
                                                         f"NRV VehicleState (no field {a!r})")
                            cols[k].append(getattr(m, a))
                        nom = getattr(m, "ca_nom", None)   # absent in bags recorded before the field existed
                        cols.setdefault("ca_nom", []).append(np.nan if nom is None else nom)
                    elif t == "/nrv/flight_summary":
                        self.summary = m
                    else:
                        sinks[t].append((msg.log_time, m))
        for lst in sinks.values():
            lst.sort(key=lambda x: x[0])
            lst[:] = [m for _t, m in lst]
        try:
            self.s = {k: np.asarray(v, dtype=float) for k, v in cols.items()}
        except (TypeError, ValueError):
            raise BagError(self.bag, f"{STATE} messages do not have the NRV VehicleState fields") from None
        order = np.argsort(self.s["t_s"], kind="stable")
        self.s = {k: v[order] for k, v in self.s.items()}
        self.summary_json = None
        if self.summary is not None:
            try:
                self.summary_json = json.loads(self.summary.json)
            except ValueError:
                self.notes.append("flight summary JSON unreadable")

    def _attachment(self, prefix: str, contains: str):
        for name, (_m, data) in self.attachments.items():
            if name.startswith(prefix) and contains in name:
                return name, data
        return None, None

    def _config(self) -> None:
        # vehicle (W, S per stage) and criteria from the embedded mission file set
        vname = self.run.get("config.vehicle")
        vdata = self.attachments.get(vname, (None, None))[1] if vname else None
        if vdata is None:
            vname, vdata = self._attachment("config/", "vehicle")
        if vdata is None:
            vname = str(DATA_DIR / "vehicle_nrv.yaml")
            vdata = Path(vname).read_bytes()
            self.notes.append("no vehicle file in the bag: packaged default vehicle_nrv.yaml used")
        self.vehicle_source = vname
        try:
            v = parse_vehicle(vdata, vname)          # the vehicle file's one parser (nrv_sim.config)
        except InputError as err:
            raise BagError(self.bag, f"embedded vehicle file {vname} unreadable: {err}") from None
        self.stage = {0: (v.full.mass_kg * u.G0_MPS2, v.full.reference_area_m2),
                      1: (v.nose.mass_kg * u.G0_MPS2, v.nose.reference_area_m2)}
        self.vehicle_name = v.name
        mname = self.run.get("config.mission")
        mdata = self.attachments.get(mname, (None, None))[1] if mname else None
        if mdata is None:
            mname, mdata = self._attachment("config/", "mission")
        # the packaged mission's criteria are the paper's (the default when the bag has none)
        self.criteria_si = parse_mission_criteria(DEFAULT_MISSION.read_bytes(), DEFAULT_MISSION)
        self.mission_source = mname or "(none in bag: paper defaults)"
        if mdata is not None:
            try:
                self.criteria_si = parse_mission_criteria(mdata, mname)
            except InputError:
                self.notes.append(f"criteria in {mname} unreadable: defaults used")
        else:
            self.notes.append("no mission file in the bag: the paper's criteria used")
        c = self.criteria_si
        self.criteria = {"q_deploy_min_psf": u.pa_to_psf(c.q_deploy_min_pa),
                         "q_deploy_max_psf": u.pa_to_psf(c.q_deploy_max_pa),
                         "deploy_altitude_min_ft": u.m_to_ft(c.deploy_altitude_min_m),
                         "touchdown_speed_max_fps": u.mps_to_fps(c.touchdown_speed_max_mps),
                         "ground_altitude_ft": u.m_to_ft(c.ground_altitude_m)}
        # design (predicted q window) from the design attachment
        self.design_name, self.design = None, None
        dname = self.run.get("design")
        ddata = self.attachments.get(dname, (None, None))[1] if dname else None
        if ddata is None:
            dname, ddata = self._attachment("design/", "")
        if ddata is not None:
            self.design_name = dname
            try:
                self.design = parse_json_document(ddata, f"{self.bag}: {dname}", "design attachment")
            except (InputError, UnicodeDecodeError) as e:
                self.notes.append(f"design attachment {dname} unreadable ({e})")
        self.q_pred = _find_q_window(self.design) if isinstance(self.design, dict) else None

    # -- derived ---------------------------------------------------------------------------
    def events(self) -> dict[str, dict]:
        """name -> state at the event (SI + t_s), from the flight events, else derived."""
        out: dict[str, dict] = {}
        for e in self.events_msg:
            name = "armed" if e.name in ("arm", "armed") else e.name
            if name not in out:
                out[name] = {"t_s": float(e.t_s), **self.state_at(float(e.t_s))}
        # timer view (what the timer reported) for arming/separation/chute
        st = self.status[-1] if self.status else None
        if st is not None:
            for name, t in (("armed", st.t_arm_s), ("separation", st.t_sep_fire_s),
                            ("chute_deploy", st.t_cd_fire_s)):
                if name not in out and math.isfinite(t):
                    out[name] = {"t_s": float(t), **self.state_at(float(t))}
        # from the phase stream when nothing else said so
        ph, t = self.s["phase"], self.s["t_s"]
        for k, name in ((1, "separation"), (2, "chute_deploy"), (4, "touchdown")):
            if name not in out:
                idx = np.nonzero(ph >= k)[0]
                if idx.size:
                    out[name] = {"t_s": float(t[idx[0]]), **self.state_at(float(t[idx[0]]))}
        return dict(sorted(out.items(), key=lambda kv: kv[1]["t_s"]))

    def state_at(self, t_s: float) -> dict:
        s = self.s
        i = int(np.clip(np.searchsorted(s["t_s"], t_s - 1e-9), 0, len(s["t_s"]) - 1))
        return {k: float(v[i]) for k, v in s.items() if k != "t_s"} | {"t_state_s": float(s["t_s"][i])}

    def timer_times(self) -> dict:
        st = self.status[-1] if self.status else None
        if st is None:
            return {}
        return {"t_arm_s": float(st.t_arm_s), "t_sep_fire_s": float(st.t_sep_fire_s),
                "t_cd_fire_s": float(st.t_cd_fire_s)}

    def ca_reconstructed(self) -> np.ndarray:
        """C_A = A_x W / (q S) with W, S of the current stage (NaN under the chutes)."""
        s = self.s
        ca = np.full_like(s["t_s"], np.nan)
        for ph, (w, area) in self.stage.items():
            m = (s["phase"] == ph) & (s["q_pa"] > 0)
            ca[m] = s["ax_g"][m] * w / (s["q_pa"][m] * area)
        return ca

    def abscissa(self) -> np.ndarray:
        """The paper's abscissa: M / sqrt(Re per ft) before separation, Mach after."""
        s = self.s
        re_ft = u.per_m_to_per_ft(s["reynolds_per_m"])
        with np.errstate(divide="ignore", invalid="ignore"):
            x = np.where(s["phase"] == 0, s["mach"] / np.sqrt(re_ft), s["mach"])
        return x

    def settings_used(self) -> dict:
        if self.settings:
            m = self.settings[-1]
            return {"threshold_g": m.threshold_g, "t_sep_s": m.t_sep_s, "t_cd_s": m.t_cd_s,
                    "design_id": m.design_id, "design_hash": m.design_hash, "source": "/nrv/timer_settings"}
        if self.status:
            m = self.status[-1].settings
            return {"threshold_g": m.threshold_g, "t_sep_s": m.t_sep_s, "t_cd_s": m.t_cd_s,
                    "design_id": m.design_id, "design_hash": m.design_hash,
                    "source": "/nrv/timer_status.settings"}
        return {}

    def opening_load(self) -> dict:
        s = self.s
        out = {}
        for ph, name in ((2, "drogue"), (3, "main")):
            m = s["phase"] == ph
            # the telemetry's A_x is the total (canopy + nose body drag), as the summary's *_peak_g
            out[f"{name}_peak_g (telemetry, total A_x)"] = float(np.max(np.abs(s["ax_g"][m]))) if m.any() else None
        sj = (self.summary_json or {}).get("opening_load") or {}
        for k, v in sj.items():
            out[f"summary_{k}"] = v
        return out


def _find_q_window(d: dict):
    """The design's predicted [q_min, q_max] at deployment (psf), searched by key name."""
    stack = [d]
    while stack:
        x = stack.pop()
        if not isinstance(x, dict):
            continue
        lo = next((x[k] for k in ("q_min_psf", "q_deploy_min_psf", "predicted_q_min_psf") if k in x), None)
        hi = next((x[k] for k in ("q_max_psf", "q_deploy_max_psf", "predicted_q_max_psf") if k in x), None)
        if lo is not None and hi is not None:
            try:
                return float(lo), float(hi)
            except (TypeError, ValueError):
                pass
        if "q_min_pa" in x and "q_max_pa" in x:
            return u.pa_to_psf(float(x["q_min_pa"])), u.pa_to_psf(float(x["q_max_pa"]))
        stack.extend(v for v in x.values() if isinstance(v, dict))
    return None


# ----------------------------------------------------------------------------- criteria
def criteria(fl: Flight) -> list[dict]:
    ev = fl.events()
    c = fl.criteria
    rows = []
    dep = ev.get("chute_deploy")
    td = ev.get("touchdown")
    e = evaluate(fl.criteria_si, dep["q_pa"] if dep else math.nan, dep["altitude_m"] if dep else math.nan,
                 td["velocity_mps"] if td else math.nan, dep is not None, td is not None)
    q = u.pa_to_psf(dep["q_pa"]) if dep else None
    h = u.m_to_ft(dep["altitude_m"]) - c["ground_altitude_ft"] if dep else None
    rows.append({"criterion": "q at deployment", "value": q, "unit": "psf",
                 "limit": f"{c['q_deploy_min_psf']:g} .. {c['q_deploy_max_psf']:g}", "pass": bool(e.q_pass)})
    rows.append({"criterion": "deployment altitude (above ground)", "value": h, "unit": "ft",
                 "limit": f">= {c['deploy_altitude_min_ft']:g}", "pass": bool(e.h_pass)})
    if fl.q_pred is not None:
        lo, hi = fl.q_pred
        rows.append({"criterion": "q at deployment within the design's prediction", "value": q,
                     "unit": "psf", "limit": f"{lo:.0f} .. {hi:.0f}",
                     "pass": dep is not None and lo <= q <= hi})
    v = u.mps_to_fps(td["velocity_mps"]) if td else None
    # the touchdown criterion of a recording: landed under the limit (a bag can hold a landing
    # without a recorded chute command, so deployment is not required here as it is in v_pass)
    rows.append({"criterion": "touchdown speed", "value": v, "unit": "fps",
                 "limit": f"<= {c['touchdown_speed_max_fps']:g}", "pass": bool(e.landed & ~e.v_above)})
    return rows


# ----------------------------------------------------------------------------- plots
def _events_lines(ax, fl: Flight, style="--", label=True):
    colors = {"armed": "tab:orange", "separation": "tab:red", "chute_deploy": "tab:green",
              "drogue_full_open": "tab:olive", "main_full_open": "tab:cyan", "touchdown": "k"}
    for name, e in fl.events().items():
        if name in colors:
            ax.axvline(e["t_s"], color=colors[name], ls=style, lw=0.8, label=name if label else None)


def plot_timeseries(flights: list[Flight], path: Path, t_max: float | None = None) -> None:
    import matplotlib.pyplot as plt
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


def plot_ca_check(flights: list[Flight], path: Path) -> None:
    """The paper's Fig. 1 flight check: telemetry C_A vs nominal and bounds on the abscissa."""
    import matplotlib.pyplot as plt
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


def plot_deployment(flights: list[Flight], path: Path) -> None:
    import matplotlib.pyplot as plt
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


def flight_section(fl: Flight, label: str) -> list[str]:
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


def compare(a: Flight, b: Flight) -> list[str]:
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
    from nrv_sim.outputs import Outputs, check_output_dir, check_target
    from nrv_sim.tools.plots import use_file_backend
    t0 = time.perf_counter()
    out = check_output_dir(out, "--out")
    made = not out.exists()
    if not made and ((out / "metadata.yaml").exists() or any(out.glob("*.mcap"))):
        raise InputError(None, "--out", str(out), "is a bag folder (a report never goes into a bag)")
    if not made:
        for name in REPORT_FILES + HTML_FILES:       # every target replaceable, before any work
            check_target(out / name, "--out")
    flights = [Flight(b) for b in bags]
    use_file_backend()
    if made:
        out.mkdir()
    try:
        with Outputs() as res:
            tmp = {name: res.add(out / name, "--out") for name in REPORT_FILES}
            lines = _write_report(flights, bags, tmp, t0)
        from nrv_sim.tools.report_html import write_html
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
    from nrv_sim.tools.plots import use_file_backend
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
    from nrv_ros.args import ArgumentParser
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
