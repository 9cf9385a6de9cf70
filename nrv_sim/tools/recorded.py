"""A recorded flight read back from its bag (``RecordedFlight``) and its recovery criteria as
report rows (``criteria``): what ``nrv analyze`` (nrv_sim/tools/analyze.py) and its HTML page
(nrv_sim/tools/report_html.py) both read.

Messages are read with ``mcap`` and decoded with ``rosbags`` from the embedded ros2msg schema
text (no rclpy, no project message package needed). Bad input (missing / truncated / non-MCAP /
non-ros2 file, a bag without /nrv/vehicle_state, an undecodable message type): ``BagError``.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from nrv_sim import units as u
from nrv_bag.bagio import BagError, BagReader, damage_is_bag_error
from nrv_sim.config import DATA_DIR, DEFAULT_MISSION, parse_mission_criteria, parse_vehicle
from nrv_sim.criteria import evaluate
from nrv_sim.errors import InputError
from nrv_sim.inputs import parse_json_document

STATE = "/nrv/vehicle_state"
STATE_FIELDS = ("t_s", "altitude_m", "velocity_mps", "flight_path_angle_rad", "downrange_m", "mach",
                "reynolds_per_m", "q_pa", "ax_g", "ca", "ca_min", "ca_max", "phase")
# ----------------------------------------------------------------------------- loading
class RecordedFlight:
    """One flight read back from its bag: the vehicle states as arrays (SI), the flight events,
    timer status, commands and settings, the summary, and the vehicle, criteria and design the
    bag embeds (the packaged defaults when it has none, said in ``notes``)."""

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
        from rosbags.typesys import Stores, get_typestore, get_types_from_msg  # lazy: keeps rosbags off start-up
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
        for path in self.reader.files:
            with open(path, "rb") as f, damage_is_bag_error(path):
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
            except InputError as e:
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
def criteria(fl: RecordedFlight) -> list[dict]:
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
