"""High-level flights: one trajectory with its event table, criteria and summary.

``fly(...)`` flies one offline trajectory (the timer logic in the loop) and
returns a :class:`FlightResult` with the recorded trajectory, the event table,
the deployment state, the touchdown speed and the recovery criteria.
Many lanes at once: :class:`nrv_sim.batch.Flight` with :func:`make_timer` (the optimiser's
``nrv_design.core.fly``, the Monte Carlo, the paper cases).
"""
from __future__ import annotations

import datetime as _dt
import math
import subprocess
from dataclasses import asdict, dataclass, field
from importlib.metadata import version
from pathlib import Path

import numpy as np

from nrv_timers.core import TimerSettings

from . import units as u
from .batch import PH_DROGUE, PH_FULL, PH_MAIN, PH_NOSE, PHASE_NAMES, STATE_FIELDS, Flight, per_lane
from .config import Mission
from .criteria import criteria_check
from .hardware import HardwareModel
from .history import History
from .onboard import TimerBank
from .spec import FlightSpec

SCHEMA = "nrv-flight-summary/1"
REPO = Path(__file__).resolve().parent.parent


def code_version() -> str:
    """git describe of the working tree (with -dirty), or 'unknown'."""
    try:
        out = subprocess.run(["git", "-C", str(REPO), "describe", "--always", "--dirty", "--abbrev=12"],
                             capture_output=True, text=True, timeout=5)
        if out.returncode == 0 and out.stdout.strip():
            return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        return "nrv " + version("nrv")
    except Exception:  # noqa: BLE001 - metadata may be missing
        return "unknown"


#: the ideal hardware (one frozen object: the timer bank validates it once per process)
_IDEAL = HardwareModel()


def _lane_values(v, n: int) -> list:
    """``v`` (a number or an array broadcastable to n lanes) as a list of n Python floats (one
    lane's number or one-element array read at once: the same float)."""
    if n == 1:
        if type(v) is float or type(v) is int:
            return [float(v)]
        if type(v) is np.ndarray and v.shape == (1,) and v.dtype.kind in "fiu":
            return [float(v[0])]
    return per_lane(v, n).tolist()


def make_timer(mission: Mission, n=1, *, threshold_g=None, t_sep_s=None, t_cd_s=None, hardware=None, design_id=""):
    """A TimerBank of n lanes: per-lane settings (scalars broadcast), the mission's defaults for
    any left None, ideal hardware unless given."""
    td = mission.timer
    th = _lane_values(td.threshold_g if threshold_g is None else threshold_g, n)
    ts = _lane_values(td.t_sep_s if t_sep_s is None else t_sep_s, n)
    tc = _lane_values(td.t_cd_s if t_cd_s is None else t_cd_s, n)
    if len(th) == 1:        # one lane: its settings at once
        settings = [TimerSettings(th[0], ts[0], tc[0], design_id)]
    else:
        one: dict = {}      # lanes with equal settings share one object (validated once)
        settings = [one.get((a, b, c)) or one.setdefault((a, b, c), TimerSettings(a, b, c, design_id))
                    for a, b, c in zip(th, ts, tc)]
    return TimerBank(n, settings, hardware if hardware is not None else _IDEAL)


class FlightResults:
    """What a batch of lanes flown together returns (:func:`fly_lanes`): the first occurrence of
    every event on every lane with the state then, as read-only arrays over the lanes (SI; NaN
    where a lane never had the event), the peak A_x, and the recorded trajectory of a lane when
    the lanes were flown with ``record=True``. The one way results of many lanes are read;
    :attr:`flight` is the flown :class:`~nrv_sim.batch.Flight` for the kernel's own tools."""

    def __init__(self, flight: Flight):
        self.flight = flight
        self.n = flight.n

    def t_s(self, event: str) -> np.ndarray:
        """The time of ``event``'s first occurrence per lane [s since the start] (NaN: never)."""
        v = self.flight.ev_t[event].view()
        v.flags.writeable = False
        return v

    def state(self, event: str) -> dict:
        """The state at ``event``'s first occurrence: {field: per-lane array} (batch.STATE_FIELDS)."""
        out = {}
        for f, a in self.flight.ev_state[event].items():
            out[f] = a.view()
            out[f].flags.writeable = False
        return out

    def happened(self, event: str) -> np.ndarray:
        """Per lane: did ``event`` happen."""
        return np.isfinite(self.flight.ev_t[event])

    def times(self, lane: int, *events: str) -> dict:
        """{event: its first time on ``lane``} as Python floats (NaN: never)."""
        return {e: float(self.flight.ev_t[e][lane]) for e in events}

    def trajectory(self, lane: int = 0) -> dict:
        """The recorded trajectory of ``lane`` (flown with record=True) as a dict of arrays."""
        return self.flight.trajectory(lane)

    def events_of(self, lane: int = 0) -> list[dict]:
        """The chronological event table of ``lane`` (name, t_s, detail and the state)."""
        return self.flight.events_of(lane)

    @property
    def max_ax(self) -> dict:
        """The peak A_x per phase (PH_FULL .. PH_MAIN), per lane [g]."""
        return self.flight.max_ax


def fly_lanes(mission: Mission, n: int | None = None, *, history: History | None = None, gamma0_deg=None,
              velocity0_mps=None, threshold_g=None, t_sep_s=None, t_cd_s=None, hardware=None,
              density_scale=1.0, mass_scale=1.0, stop="chute", rtol=None, record=False,
              **flight_kw) -> FlightResults:
    """Fly ``n`` lanes as one batch: the one place a timer bank and a Flight of many lanes are
    built. Every per-lane value is a scalar (all lanes) or an array of n; None = the mission's
    (entry state, timer settings); ``hardware``: one model or one per lane (ideal when None).
    ``n`` defaults to the longest per-lane array. Other Flight keywords (max_step_s, output_dt_s,
    peak_q, atmosphere, ...) pass through."""
    vals = [v for v in (gamma0_deg, velocity0_mps, threshold_g, t_sep_s, t_cd_s, density_scale, mass_scale)
            if v is not None]
    if n is None:
        n = max([np.size(v) for v in vals] + [len(hardware) if isinstance(hardware, (list, tuple)) else 1])
    lanes = lambda v: None if v is None else np.broadcast_to(np.asarray(v, float), (n,)).copy()  # noqa: E731
    timer = make_timer(mission, n, threshold_g=threshold_g, t_sep_s=t_sep_s, t_cd_s=t_cd_s, hardware=hardware)
    g0 = lanes(gamma0_deg)
    fl = Flight(mission, n, timer=timer, history=history, gamma0_rad=None if g0 is None else u.deg_to_rad(g0),
                velocity0_mps=lanes(velocity0_mps), density_scale=lanes(density_scale), mass_scale=lanes(mass_scale),
                stop=stop, rtol=rtol, record=record, **flight_kw)
    fl.run()
    return FlightResults(fl)


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (np.floating,)):
        return _clean(float(v))
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    return v


@dataclass(frozen=True)
class State:
    """The vehicle's state at one instant, SI (the summary's English units come from :meth:`english`)."""

    t_s: float
    altitude_m: float
    velocity_mps: float
    flight_path_angle_rad: float
    downrange_m: float
    mach: float
    reynolds_per_m: float
    q_pa: float
    ax_g: float
    ca: float
    ca_min: float
    ca_max: float
    phase: str          # one of batch.PHASE_NAMES

    @classmethod
    def of(cls, t_s: float, st: dict) -> "State":
        """From a state record of the flight's event table (batch.STATE_FIELDS, phase as a code)."""
        return cls(t_s=float(t_s), phase=PHASE_NAMES[int(st["phase"])],
                   **{f: float(st[f]) for f in STATE_FIELDS if f != "phase"})

    def english(self) -> dict:
        """The flight summary's state block: SI and the paper's English units side by side."""
        return {
            "altitude_m": self.altitude_m, "altitude_ft": u.m_to_ft(self.altitude_m),
            "velocity_mps": self.velocity_mps, "velocity_fps": u.mps_to_fps(self.velocity_mps),
            "flight_path_angle_deg": u.rad_to_deg(self.flight_path_angle_rad),
            "downrange_m": self.downrange_m, "mach": self.mach,
            "reynolds_per_ft": u.per_m_to_per_ft(self.reynolds_per_m),
            "q_pa": self.q_pa, "q_psf": u.pa_to_psf(self.q_pa), "ax_g": self.ax_g,
            "ca": self.ca, "ca_min": self.ca_min, "ca_max": self.ca_max,
            "phase": self.phase,
        }


@dataclass(frozen=True)
class Event:
    """One entry of a flight's event table: what happened, when, and the state then."""

    name: str
    t_s: float
    detail: str
    state: State


#: the events whose first occurrence the result names
KEY_EVENTS = {"arming": "armed", "separation": "separation", "peak_q": "peak_q", "deployment": "chute_deploy",
              "touchdown": "touchdown"}


@dataclass
class FlightResult:
    """What one flight returns: its events as data, the states at the key events, the recovery
    criteria (evaluated once, :func:`nrv_sim.criteria.criteria_check`), the loads, the trajectory;
    ``summary`` is the same as the flight summary (schema ``nrv-flight-summary/1``)."""

    flight: Flight
    mission: Mission
    settings: dict
    history: dict
    lane: int = 0
    events: tuple = ()
    arming: State | None = None
    separation: State | None = None
    peak_q: State | None = None
    deployment: State | None = None
    touchdown: State | None = None
    criteria: dict = field(default_factory=dict)
    loads: dict = field(default_factory=dict)
    opening_load: dict = field(default_factory=dict)
    peak_ax_g: float = math.nan
    late_command_s: float = 0.0
    spec: FlightSpec | None = None
    summary: dict = field(default_factory=dict)

    def trajectory(self) -> dict:
        return self.flight.trajectory(self.lane)

    def events_named(self, name: str) -> list[Event]:
        return [e for e in self.events if e.name == name]


def result_of(fl: Flight, mission: Mission, lane: int, settings: dict, history: dict,
              spec: FlightSpec | None = None) -> FlightResult:
    """The result of lane ``lane`` of a flown :class:`~nrv_sim.batch.Flight` (flown from ``spec``)."""
    events = tuple(Event(e["name"], e["t_s"], e["detail"], State.of(e["t_s"], e)) for e in fl.events_of(lane))

    def first(name):
        t = fl.ev_t[name][lane]
        if not np.isfinite(t):
            return None
        return State.of(float(t), {k: float(v[lane]) for k, v in fl.ev_state[name].items()})
    key = {attr: first(name) for attr, name in KEY_EVENTS.items()}
    dep, td = key["deployment"], key["touchdown"]
    crit = criteria_check(mission, dep.q_pa if dep else math.nan, dep.altitude_m if dep else math.nan,
                          td.velocity_mps if td else math.nan, dep is not None, td is not None)
    return FlightResult(fl, mission, settings, history, lane=lane, events=events, **key, criteria=crit,
                        loads=phase_loads(fl, lane), opening_load=opening_loads(fl, mission, lane),
                        peak_ax_g=float(fl.max_ax[0][lane]), late_command_s=float(fl.late_commands_s[lane]),
                        spec=spec)


#: phase -> the event that starts it (None: flown from the start)
PHASE_START = {PH_FULL: None, PH_NOSE: "separation", PH_DROGUE: "drogue_line_stretch", PH_MAIN: "main_line_stretch"}


def _peaks(fl: Flight, lane: int) -> tuple[dict, dict]:
    """Per phase: the largest total A_x and (under a canopy) the canopy's own share, in g of the
    weight of the mass flying in that phase. The integrator's per-step maxima plus the event
    states (the jettison's A_x is an event state: the nose section's drag on its own mass)."""
    total = {ph: float(a[lane]) for ph, a in fl.max_ax.items()}
    canopy = {ph: float(a[lane]) for ph, a in fl.max_ax_canopy.items()}
    for e in fl.events_of(lane):
        ph = int(e["phase"])
        if ph in total:
            total[ph] = max(total[ph], e["ax_g"])
        if ph in canopy:
            body_g = e["q_pa"] * fl.s_nose * e["ca"] / (fl.m_nose[lane] * u.G0_MPS2)
            canopy[ph] = max(canopy[ph], e["ax_g"] - body_g)
    return total, canopy


def opening_loads(fl: Flight, mission: Mission, lane: int) -> dict:
    """Opening loads under each canopy, in g of the nose section's weight: ``*_peak_g`` the largest
    TOTAL A_x (canopy plus the nose body's drag; point-mass trajectory, filling-time law),
    ``*_canopy_peak_g`` the canopy's own force, and Knacke's estimate of that canopy force
    F = (C_D S)_0 q_s C_x (X1 = 1) at line stretch."""
    out = {}
    ch = mission.chute
    w = fl.m_nose[lane] * u.G0_MPS2
    _, canopy_peak = _peaks(fl, lane)
    for key, canopy, ph, ev in (("drogue", ch.drogue, PH_DROGUE, "drogue_line_stretch"),
                                ("main", ch.main, PH_MAIN, "main_line_stretch")):
        if canopy is None or not np.isfinite(fl.ev_t[ev][lane]):
            out[f"{key}_peak_g"] = None
            out[f"{key}_knacke_infinite_mass_g"] = None
            out[f"{key}_canopy_peak_g"] = None
            continue
        q_s = float(fl.ev_state[ev]["q_pa"][lane])
        out[f"{key}_peak_g"] = float(fl.max_ax[ph][lane])
        out[f"{key}_knacke_infinite_mass_g"] = canopy.drag_area_m2 * q_s * canopy.opening_force_factor / w
        out[f"{key}_line_stretch_q_psf"] = u.pa_to_psf(q_s)
        out[f"{key}_canopy_peak_g"] = canopy_peak[ph]
    return out


def phase_loads(fl: Flight, lane: int) -> dict:
    """The summary's ``loads``: per phase the largest axial load factor A_x [g] of the body that
    flies in it (full vehicle; nose section alone after the jettison; nose section under the
    drogue, then under the main), ``null`` for a phase not reached; under a canopy also the
    canopy's own share (``canopy_peak_ax_g``; the rest is the nose body's drag)."""
    total, canopy = _peaks(fl, lane)
    out = {}
    for ph, start in PHASE_START.items():
        flown = start is None or np.isfinite(fl.ev_t[start][lane])
        d = {"body": "full vehicle" if ph == PH_FULL else "nose section",
             "peak_ax_g": total[ph] if flown else None}
        if ph in canopy:
            d["canopy_peak_ax_g"] = canopy[ph] if flown else None
        out[PHASE_NAMES[ph]] = d
    return out


def summarize(fl: Flight, mission: Mission, lane: int, settings: dict, history: dict, extra: dict | None = None,
              spec: FlightSpec | None = None) -> dict:
    """The flight summary of lane ``lane`` (schema ``nrv-flight-summary/1``, docs/flight_summary.md)."""
    return summary_of(result_of(fl, mission, lane, settings, history, spec), extra)


def summary_of(r: FlightResult, extra: dict | None = None) -> dict:
    """The flight summary (schema ``nrv-flight-summary/1``, documented in docs/flight_summary.md)
    written from a :class:`FlightResult`."""
    fl, mission = r.flight, r.mission
    evs = [{"name": e.name, "t_s": e.t_s, **({"detail": e.detail} if e.detail else {}), "state": e.state.english()}
           for e in r.events]
    dep, td, arm, pk, sep = r.deployment, r.touchdown, r.arming, r.peak_q, r.separation
    d = dep.english() if dep else None
    s = {
        "schema": SCHEMA,
        "mission": mission.vehicle.name,
        "settings": r.settings,
        "ca_history": r.history,
        "events": evs,
        "deployment": ({"t_s": dep.t_s, "q_psf": d["q_psf"], "q_pa": dep.q_pa, "h_ft": d["altitude_ft"],
                        "h_m": dep.altitude_m, "mach": dep.mach, "velocity_fps": d["velocity_fps"],
                        "velocity_mps": dep.velocity_mps} if dep else None),
        "arming_t_s": arm.t_s if arm else None,
        "separation_t_s": sep.t_s if sep else None,
        "peak_q": ({"t_s": pk.t_s, "q_psf": u.pa_to_psf(pk.q_pa), "q_pa": pk.q_pa, "h_ft": u.m_to_ft(pk.altitude_m)}
                   if pk else None),
        "arming_to_peak_q_s": (pk.t_s - arm.t_s) if (pk and arm) else None,
        "peak_ax_g": r.peak_ax_g,
        "touchdown": ({"t_s": td.t_s, "speed_fps": u.mps_to_fps(td.velocity_mps), "speed_mps": td.velocity_mps,
                       "downrange_ft": u.m_to_ft(td.downrange_m)} if td else None),
        "opening_load": r.opening_load,
        "loads": r.loads,
        "criteria": r.criteria,
        "late_command_s": r.late_command_s,
        "fault": False,          # the closed loop reports node faults here (nrv fly)
        "faults": [],
        "provenance": {
            "code_version": code_version(),
            "hashes": mission.hashes(),
            "data_hash": mission.data_hash(),
            "mission_file": mission.path,
            "atmosphere": fl.atm.parameters["model"] if hasattr(fl.atm, "parameters") else "us1962",
            "rtol": fl.rtol,
            "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        },
    }
    if r.spec is not None:
        s["flight_spec"] = r.spec.to_dict()
    if extra:
        s.update(extra)
    return _clean(s)


def _hardware_dict(hw) -> dict:
    return asdict(hw if hw is not None else HardwareModel())


def flight_settings(fl: Flight, lane: int, timer_settings, density_scale=1.0, mass_scale=1.0, hardware=None) -> dict:
    """The summary's ``settings`` block (timer settings: anything with threshold_g, t_sep_s, t_cd_s)."""
    st = fl.ev_state["start"]
    return {"threshold_g": float(timer_settings.threshold_g), "t_sep_s": float(timer_settings.t_sep_s),
            "t_cd_s": float(timer_settings.t_cd_s),
            "gamma0_deg": u.rad_to_deg(float(st["flight_path_angle_rad"][lane])),
            "velocity0_fps": u.mps_to_fps(float(st["velocity_mps"][lane])),
            "altitude0_ft": u.m_to_ft(float(st["altitude_m"][lane])),
            "density_scale": float(np.asarray(density_scale).ravel()[0]),
            "mass_scale": float(np.asarray(mass_scale).ravel()[0]),
            "timer_hardware": _hardware_dict(hardware)}


def spec_flight(spec: FlightSpec, timer, **outputs) -> Flight:
    """The one place a :class:`FlightSpec` becomes a lane to fly, offline (:func:`fly_spec`) and in
    the simulator node: every field of the spec reaches the flight. ``timer``: the onboard timer
    (a TimerBank offline, the node's RemoteTimer in the closed loop); ``outputs``: the Flight's
    output keywords (record, output_dt_s, on_output, output_interpolate, start_sync)."""
    return Flight(spec.mission, 1, timer=timer, history=spec.history, gamma0_rad=spec.gamma0_rad,
                  velocity0_mps=spec.velocity0_mps, density_scale=spec.density_scale, mass_scale=spec.mass_scale,
                  stop=spec.stop, rtol=spec.rtol, **outputs)


def fly_spec(spec: FlightSpec, *, record=True, output_dt_s=0.0) -> FlightResult:
    """Fly the flight ``spec`` specifies (one trajectory); the result carries the specification."""
    m = spec.mission
    timer = TimerBank(1, spec.timer, spec.hardware)
    fl = spec_flight(spec, timer, record=record, output_dt_s=output_dt_s)
    fl.run()
    settings = flight_settings(fl, 0, timer.settings(0), spec.density_scale, spec.mass_scale, spec.hardware)
    res = result_of(fl, m, 0, settings, spec.history.describe(), spec)
    res.summary = summary_of(res)
    return res


def fly(mission: Mission, *, ca_before="nominal", ca_after="nominal", history: History | None = None,
        gamma0_deg=None, threshold_g=None, t_sep_s=None, t_cd_s=None, hardware=None,
        density_scale=1.0, mass_scale=1.0, velocity0_fps=None, record=True, stop="touchdown",
        rtol=None, output_dt_s=0.0) -> FlightResult:
    """Fly one trajectory (SI inside; English arguments named so): :func:`fly_spec` of the
    :class:`~nrv_sim.spec.FlightSpec` these keywords build (the mission's defaults for the rest)."""
    spec = FlightSpec.build(mission, ca_before=ca_before, ca_after=ca_after, history=history, threshold_g=threshold_g,
                            t_sep_s=t_sep_s, t_cd_s=t_cd_s, hardware=hardware, gamma0_deg=gamma0_deg,
                            velocity0_fps=velocity0_fps, density_scale=density_scale, mass_scale=mass_scale,
                            rtol=rtol, stop=stop)
    return fly_spec(spec, record=record, output_dt_s=output_dt_s)
