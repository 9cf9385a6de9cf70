"""The flight specification: everything that defines one flight, in one validated object.

A :class:`FlightSpec` holds the mission (vehicle, aero tables, chute, criteria, the integration
tolerances, the default entry state and timer settings, with their files' hashes), the entry
state actually flown, the timer settings, the C_A rule, the hardware model (the timer's clock and
the g-switch), the dispersion factors, the relative tolerance and where the flight ends. It is
built once from the flight options (:func:`nrv_sim.options.flight_spec`, the option set of
``python -m nrv_sim fly``, ``nrv fly`` and the simulator node) or from keywords
(:meth:`FlightSpec.build`, what :func:`nrv_sim.flight.fly` takes), validated on construction,
flown by :func:`nrv_sim.flight.fly_spec`, and written as data (:meth:`FlightSpec.to_dict`,
schema ``nrv-flight-spec/1``) into the flight summary (``flight_spec``, so also into every bag's
FlightSummary message) and the design file. SI inside; the dict gives English units beside.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

from nrv_timers.core import SettingsError, TimerSettings, validate_settings

from . import units as u
from .config import DEFAULT_MISSION, Mission, check_entry_angle, load_mission
from .errors import InputError, short_repr
from .hardware import HardwareModel, validate_hardware
from .history import BoundSelect, History, history_from_spec

SCHEMA = "nrv-flight-spec/1"
STOPS = ("touchdown", "chute", "separation")


@dataclass(frozen=True)
class FlightSpec:
    """One flight, fully specified (see the module doc). ``None`` for an entry field = the mission's."""

    mission: Mission
    timer: TimerSettings
    history: History = field(default_factory=lambda: BoundSelect("nominal", "nominal"))
    hardware: HardwareModel = HardwareModel()
    gamma0_deg: float | None = None
    velocity0_fps: float | None = None
    density_scale: float = 1.0
    mass_scale: float = 1.0
    rtol: float | None = None
    stop: str = "touchdown"

    def __post_init__(self):
        validate_settings(self.timer)
        validate_hardware(self.hardware)
        if not isinstance(self.history, History):
            raise TypeError(f"history={self.history!r}: not an nrv_sim.history rule")
        if self.stop not in STOPS:
            raise ValueError(f"stop={self.stop!r}: one of {', '.join(STOPS)}")
        if self.gamma0_deg is not None:
            check_entry_angle(self.gamma0_deg, None, "gamma0_deg")
        for name in ("velocity0_fps", "density_scale", "mass_scale", "rtol"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}={v!r}: must be a finite number > 0")

    @classmethod
    def build(cls, mission: Mission, *, ca_before="nominal", ca_after="nominal", history: History | None = None,
              threshold_g=None, t_sep_s=None, t_cd_s=None, design_id="", hardware=None, **kw) -> "FlightSpec":
        """From keywords (English entry units as the names say); the mission's timer defaults for
        any setting left None, the nominal-or-given bounds rule unless a ``history`` is given."""
        td = mission.timer
        timer = TimerSettings(float(td.threshold_g if threshold_g is None else threshold_g),
                              float(td.t_sep_s if t_sep_s is None else t_sep_s),
                              float(td.t_cd_s if t_cd_s is None else t_cd_s), design_id)
        hist = history if history is not None else BoundSelect(ca_before, ca_after)
        return cls(mission, timer, hist, hardware if hardware is not None else HardwareModel(), **kw)

    def with_timer(self, timer: TimerSettings, clock_tick_s: float | None = None) -> "FlightSpec":
        """The same flight with the timer settings (and tick) another party holds (the timer node's)."""
        hw = self.hardware if clock_tick_s is None else replace(self.hardware, clock_tick_s=float(clock_tick_s))
        return replace(self, timer=timer, hardware=hw)

    # ------------------------------------------------------------------ resolved values (SI)
    @property
    def gamma0_rad(self) -> float:
        ini = self.mission.initial
        return ini.flight_path_angle_rad if self.gamma0_deg is None else u.deg_to_rad(self.gamma0_deg)

    @property
    def velocity0_mps(self) -> float:
        ini = self.mission.initial
        return ini.velocity_mps if self.velocity0_fps is None else u.fps_to_mps(self.velocity0_fps)

    @property
    def effective_rtol(self) -> float:
        return float(self.rtol if self.rtol is not None else self.mission.integration.rtol)

    def to_dict(self) -> dict:
        """The specification as data (schema ``nrv-flight-spec/1``; docs/flight_summary.md)."""
        m, ig, ini = self.mission, self.mission.integration, self.mission.initial
        return {
            "schema": SCHEMA,
            "mission": {"name": m.vehicle.name, "file": m.path, "data_hash": m.data_hash(), "hashes": m.hashes()},
            # the English entry values are the spec's own where it sets them (what from_dict reads)
            "entry": {"altitude_m": ini.altitude_m, "altitude_ft": u.m_to_ft(ini.altitude_m),
                      "velocity_mps": self.velocity0_mps,
                      "velocity_fps": u.mps_to_fps(self.velocity0_mps) if self.velocity0_fps is None else self.velocity0_fps,
                      "flight_path_angle_rad": self.gamma0_rad,
                      "gamma0_deg": u.rad_to_deg(self.gamma0_rad) if self.gamma0_deg is None else self.gamma0_deg,
                      "downrange_m": ini.downrange_m},
            "timer": {"threshold_g": self.timer.threshold_g, "t_sep_s": self.timer.t_sep_s,
                      "t_cd_s": self.timer.t_cd_s, "design_id": self.timer.design_id},
            "ca_rule": self.history.describe(),
            "hardware": asdict(self.hardware),
            "dispersions": {"density_scale": self.density_scale, "mass_scale": self.mass_scale},
            "tolerances": {"rtol": self.effective_rtol, "atol_altitude_m": ig.atol_altitude_m,
                           "max_step_s": ig.max_step_s, "t_max_s": ig.t_max_s},
            "stop": self.stop,
        }

    @classmethod
    def from_dict(cls, d, mission: Mission | None = None, where="flight spec") -> "FlightSpec":
        """The specification :meth:`to_dict` wrote, read back: ``from_dict(s.to_dict()).to_dict() ==
        s.to_dict()`` and the same flight bit for bit. ``mission``: the mission to fly it with (its
        data must be the one recorded), else the recorded mission file is loaded and its hashes
        checked. Bad input is a one-line InputError naming ``where`` and the field."""
        if not isinstance(d, dict):
            raise InputError(where, None, None, "expected a JSON object (nrv-flight-spec/1)")
        if d.get("schema") != SCHEMA:
            raise InputError(where, "schema", d.get("schema"), f"expected '{SCHEMA}'")
        sec = lambda k: _obj(d, k, where)  # noqa: E731
        md = sec("mission")
        if mission is None:
            f = md.get("file")
            if not isinstance(f, str) or not f:
                raise InputError(where, "mission.file", short_repr(f), "expected the mission file's name")
            mission = load_mission(f or DEFAULT_MISSION)
        for k, v in mission.hashes().items():      # the data; the mission file's own fields are checked below
            if k == "mission":
                continue
            rec = _obj(md, "hashes", where, "mission.").get(k)
            if rec != v:
                raise InputError(where, f"mission.hashes.{k}", short_repr(rec),
                                 f"not the mission's data ({v[:12]}): fly it with the files it was made with")
        ini, ig = mission.initial, mission.integration
        entry, tol = sec("entry"), sec("tolerances")
        for key, have in (("altitude_m", ini.altitude_m), ("downrange_m", ini.downrange_m)):
            if _num(entry, key, where, "entry.") != have:
                raise InputError(where, f"entry.{key}", entry[key], f"not the mission's ({have!r}): a mission field")
        for key in ("atol_altitude_m", "max_step_s", "t_max_s"):
            if _num(tol, key, where, "tolerances.") != getattr(ig, key):
                raise InputError(where, f"tolerances.{key}", tol[key], f"not the mission's ({getattr(ig, key)!r})")
        # a value equal to the mission's is the mission's (None): the flight then uses it as it is
        gamma0 = None if _num(entry, "flight_path_angle_rad", where, "entry.") == ini.flight_path_angle_rad \
            else _num(entry, "gamma0_deg", where, "entry.")
        v0 = None if _num(entry, "velocity_mps", where, "entry.") == ini.velocity_mps \
            else _num(entry, "velocity_fps", where, "entry.")
        rtol = _num(tol, "rtol", where, "tolerances.")
        tm, hw, disp = sec("timer"), sec("hardware"), sec("dispersions")
        try:
            timer = TimerSettings(_num(tm, "threshold_g", where, "timer."), _num(tm, "t_sep_s", where, "timer."),
                                  _num(tm, "t_cd_s", where, "timer."), tm.get("design_id", ""))
            unknown = sorted(set(hw) - set(HardwareModel.__dataclass_fields__))
            if unknown:
                raise InputError(where, f"hardware.{unknown[0]}", hw[unknown[0]], "unknown hardware field")
            hardware = HardwareModel(**hw)
            return cls(mission, timer, history_from_spec(d.get("ca_rule"), where, "ca_rule"), hardware,
                       gamma0_deg=gamma0, velocity0_fps=v0,
                       density_scale=_num(disp, "density_scale", where, "dispersions."),
                       mass_scale=_num(disp, "mass_scale", where, "dispersions."),
                       rtol=None if rtol == ig.rtol else rtol, stop=d.get("stop"))
        except SettingsError as e:
            section = "timer" if e.field in TimerSettings.__dataclass_fields__ else "hardware"
            raise InputError(where, f"{section}.{e.field}", e.value, e.reason) from None
        except (TypeError, ValueError) as e:
            raise InputError(where, None, None, str(e)) from None


def _obj(d, key, where, prefix=""):
    v = d.get(key)
    if not isinstance(v, dict):
        raise InputError(where, prefix + key, short_repr(v), "expected an object")
    return v


def _num(d, key, where, prefix=""):
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError(where, prefix + key, short_repr(v), "expected a finite number")
    return float(v)
