"""Mission, vehicle and parachute configuration: YAML files in English units.

Every file is validated on load. A missing, unknown (misspelt), non-finite,
negative or out-of-range value raises :class:`~nrv_sim.errors.InputError`
naming the file, the field and the value. Values are converted to SI here and
nowhere else (through :mod:`nrv_sim.units`).
"""
from __future__ import annotations

import difflib
import hashlib
import math
from dataclasses import dataclass, replace
from pathlib import Path

import yaml

from . import units as u
from .aero import AeroTable, load_table
from .errors import InputError
from .inputs import parse_yaml_document, read_input
from nrv_timers.core import SettingsLimits  # the timer's own limits: one rule

DATA_DIR = Path(__file__).resolve().parent / "data"
DEFAULT_MISSION = DATA_DIR / "mission_nrv.yaml"

#: a configuration file larger than this is refused before it is read
MAX_CONFIG_BYTES = 4 * 1024 * 1024

#: integrator limits that cannot make a flight hang: the step cap is at least 0.05 s and the
#: run can force at most MAX_FORCED_STEPS steps (t_max_s / max_step_s), a few seconds of wall
MIN_MAX_STEP_S = 0.05
MAX_FORCED_STEPS = 20000


# --------------------------------------------------------------------------- shared rules
def check_entry_angle(value, file=None, field="initial.flight_path_angle_deg") -> float:
    """The one rule for the entry (initial flight-path) angle, wherever it enters (mission file,
    ``--gamma0-deg``, design file ``gamma0_deg``, Monte Carlo): a finite number of degrees
    pointing downward and not past vertical, -90 < gamma0 < 0. Returns it as float."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(file, field, value, "not a number")
    v = float(value)
    if not math.isfinite(v):
        raise InputError(file, field, v, "not finite")
    if not (-90.0 < v < 0.0):
        raise InputError(file, field, v, "entry angle must point downward (-90 < gamma0 < 0 deg)")
    return v


# --------------------------------------------------------------------------- helpers
def read_yaml(path) -> tuple[dict, bytes]:
    path = Path(path)
    raw = read_input(path, MAX_CONFIG_BYTES, "configuration file")
    return parse_yaml(raw, path), raw


def parse_yaml(raw: bytes, path) -> dict:
    """A YAML mapping from the bytes of a file (``path`` names it in errors), parsed with the
    document caps of :mod:`nrv_sim.inputs` (depth, aliases expanded)."""
    doc = parse_yaml_document(raw, path, "configuration file")
    if not isinstance(doc, dict):
        raise InputError(path, None, None, "expected a YAML mapping at the top level")
    return doc


class Section:
    """Reads fields from one mapping, remembering which were used."""

    def __init__(self, doc, file, prefix=""):
        if not isinstance(doc, dict):
            raise InputError(file, prefix.rstrip(".") or None, doc, "expected a mapping")
        self.doc, self.file, self.prefix, self.used = doc, str(file), prefix, set()

    def _name(self, key):
        return f"{self.prefix}{key}"

    def has(self, key):
        return key in self.doc

    def _missing(self, key):
        """A required field is absent: blame a misspelt neighbour if there is one."""
        others = [str(k) for k in self.doc if k not in self.used]
        close = difflib.get_close_matches(key, others, n=1, cutoff=0.75)
        if close:
            raise InputError(self.file, self._name(close[0]), self.doc[close[0]],
                             f"unknown field (did you mean '{self._name(key)}'?)")
        raise InputError(self.file, self._name(key), None, "missing required field")

    def number(self, key, *, lo=None, hi=None, lo_open=False, default=None, required=True):
        self.used.add(key)
        if key not in self.doc:
            if default is not None or not required:
                return default
            self._missing(key)
        v = self.doc[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            if isinstance(v, str):
                try:
                    v = float(v)
                except ValueError:
                    raise InputError(self.file, self._name(key), v, "not a number") from None
            else:
                raise InputError(self.file, self._name(key), v, "not a number")
        v = float(v)
        if not math.isfinite(v):
            raise InputError(self.file, self._name(key), v, "not finite")
        if lo is not None and (v < lo or (lo_open and v == lo)):
            rel = ">" if lo_open else ">="
            raise InputError(self.file, self._name(key), v, f"out of range (must be {rel} {lo:g})")
        if hi is not None and v > hi:
            raise InputError(self.file, self._name(key), v, f"out of range (must be <= {hi:g})")
        return v

    def text(self, key, default=None, choices=None):
        self.used.add(key)
        if key not in self.doc:
            if default is not None:
                return default
            self._missing(key)
        v = self.doc[key]
        if not isinstance(v, str):
            raise InputError(self.file, self._name(key), v, "expected text")
        if choices and v not in choices:
            raise InputError(self.file, self._name(key), v, f"must be one of {', '.join(choices)}")
        return v

    def sub(self, key, required=True):
        self.used.add(key)
        if key not in self.doc:
            if not required:
                return None
            self._missing(key)
        return Section(self.doc[key], self.file, f"{self.prefix}{key}.")

    def finish(self):
        for k in self.doc:
            if k not in self.used:
                close = difflib.get_close_matches(str(k), [str(x) for x in self.used], n=1)
                hint = f" (did you mean '{self.prefix}{close[0]}'?)" if close else ""
                raise InputError(self.file, self._name(k), self.doc[k], f"unknown field{hint}")


def _check_format(sec: Section, want: str):
    fmt = sec.text("format")
    if fmt != want:
        raise InputError(sec.file, "format", fmt, f"expected '{want}'")


# --------------------------------------------------------------------------- vehicle
@dataclass(frozen=True)
class Stage:
    """One mass configuration of the vehicle (SI)."""
    reference_area_m2: float
    base_diameter_m: float
    mass_kg: float
    cone_half_angle_rad: float
    nose_radius_m: float
    length_m: float


@dataclass(frozen=True)
class Vehicle:
    name: str
    full: Stage       # before mass jettison
    nose: Stage       # nose section after jettison
    provenance: str
    sha256: str
    path: str


def _stage(sec: Section) -> Stage:
    st = Stage(
        reference_area_m2=u.ft2_to_m2(sec.number("reference_area_ft2", lo=0, lo_open=True, hi=100)),
        base_diameter_m=u.ft_to_m(sec.number("base_diameter_ft", lo=0, lo_open=True, hi=20)),
        mass_kg=u.lb_to_kg(sec.number("weight_lb", lo=0, lo_open=True, hi=1e5)),
        cone_half_angle_rad=u.deg_to_rad(sec.number("cone_half_angle_deg", lo=0, lo_open=True, hi=60)),
        nose_radius_m=u.in_to_m(sec.number("nose_radius_in", lo=0, hi=100)),
        length_m=u.ft_to_m(sec.number("length_ft", lo=0, lo_open=True, hi=100)),
    )
    sec.finish()
    if st.nose_radius_m >= st.base_diameter_m / 2:
        raise InputError(sec.file, sec.prefix + "nose_radius_in", u.m_to_ft(st.nose_radius_m) * 12,
                         "nose radius must be smaller than the base radius")
    return st


def load_vehicle(path) -> Vehicle:
    doc, raw = read_yaml(path)
    return _vehicle(doc, raw, path)


def parse_vehicle(raw: bytes, path) -> Vehicle:
    """A vehicle file from its bytes (e.g. embedded in a bag); ``path`` names it in errors."""
    return _vehicle(parse_yaml(raw, path), raw, path)


def _vehicle(doc: dict, raw: bytes, path) -> Vehicle:
    sec = Section(doc, path)
    _check_format(sec, "nrv-vehicle/1")
    name = sec.text("name")
    prov = sec.text("provenance")
    full = _stage(sec.sub("full_vehicle"))
    nose = _stage(sec.sub("nose_section"))
    sec.finish()
    if nose.mass_kg >= full.mass_kg:
        raise InputError(path, "nose_section.weight_lb", u.kg_to_lb(nose.mass_kg),
                         "the nose section must weigh less than the full vehicle")
    return Vehicle(name, full, nose, prov, hashlib.sha256(raw).hexdigest(), str(path))


# --------------------------------------------------------------------------- parachute
@dataclass(frozen=True)
class Canopy:
    """One canopy. Drag area grows by Knacke's filling-time law
    (C_D S)(t) = (C_D S)_0 [(t - t_ls)/t_f]^j, t_f = n D0 / v_ls."""
    kind: str
    nominal_diameter_m: float
    drag_coefficient: float
    lag_s: float            # drogue: command -> line stretch; main: drogue full open -> main line stretch
    fill_constant: float    # n
    growth_exponent: float  # j
    opening_force_factor: float  # C_x (reported with the opening load)

    @property
    def drag_area_m2(self) -> float:
        return self.drag_coefficient * math.pi * self.nominal_diameter_m**2 / 4.0


@dataclass(frozen=True)
class Chute:
    drogue: Canopy
    main: Canopy | None
    provenance: str
    sha256: str
    path: str


def _canopy(sec: Section, lag_key: str) -> Canopy:
    c = Canopy(
        kind=sec.text("type"),
        nominal_diameter_m=u.ft_to_m(sec.number("nominal_diameter_ft", lo=0, lo_open=True, hi=200)),
        drag_coefficient=sec.number("drag_coefficient", lo=0, lo_open=True, hi=2.0),
        lag_s=sec.number(lag_key, lo=0, hi=120),
        fill_constant=sec.number("fill_constant_n", lo=0, lo_open=True, hi=100),
        growth_exponent=sec.number("growth_exponent", lo=0.25, hi=6),
        opening_force_factor=sec.number("opening_force_factor", lo=0.5, hi=3),
    )
    sec.finish()
    return c


def load_chute(path) -> Chute:
    doc, raw = read_yaml(path)
    sec = Section(doc, path)
    _check_format(sec, "nrv-chute/1")
    prov = sec.text("provenance")
    drogue = _canopy(sec.sub("drogue"), "deployment_lag_s")
    m = sec.sub("main", required=False)
    main = _canopy(m, "delay_after_drogue_open_s") if m is not None else None
    sec.finish()
    return Chute(drogue, main, prov, hashlib.sha256(raw).hexdigest(), str(path))


# --------------------------------------------------------------------------- mission
@dataclass(frozen=True)
class Initial:
    altitude_m: float
    velocity_mps: float
    flight_path_angle_rad: float
    downrange_m: float = 0.0


@dataclass(frozen=True)
class TimerDefaults:
    threshold_g: float
    t_sep_s: float
    t_cd_s: float


@dataclass(frozen=True)
class Criteria:
    q_deploy_min_pa: float
    q_deploy_max_pa: float
    deploy_altitude_min_m: float
    touchdown_speed_max_mps: float
    ground_altitude_m: float


@dataclass(frozen=True)
class Integration:
    rtol: float
    atol_altitude_m: float
    max_step_s: float
    t_max_s: float


@dataclass(frozen=True)
class Mission:
    vehicle: Vehicle
    aero_full: AeroTable
    aero_nose: AeroTable
    chute: Chute
    initial: Initial
    timer: TimerDefaults
    criteria: Criteria
    integration: Integration
    sha256: str
    path: str

    def hashes(self) -> dict:
        """Config and data hashes recorded in every output."""
        return {
            "mission": self.sha256,
            "vehicle": self.vehicle.sha256,
            "aero_full_vehicle": self.aero_full.sha256,
            "aero_nose": self.aero_nose.sha256,
            "chute": self.chute.sha256,
        }

    def data_hash(self) -> str:
        """One hash over the physics data (vehicle, aero tables, chute)."""
        h = hashlib.sha256()
        for k in ("vehicle", "aero_full_vehicle", "aero_nose", "chute"):
            h.update(self.hashes()[k].encode())
        return h.hexdigest()

    def with_initial(self, **kw) -> "Mission":
        return replace(self, initial=replace(self.initial, **kw))


def _rel(base: Path, p: str) -> Path:
    q = Path(p)
    return q if q.is_absolute() else (base.parent / q)


def _criteria(cr: Section, path) -> Criteria:
    criteria = Criteria(
        q_deploy_min_pa=u.psf_to_pa(cr.number("q_deploy_min_psf", lo=0)),
        q_deploy_max_pa=u.psf_to_pa(cr.number("q_deploy_max_psf", lo=0, lo_open=True)),
        deploy_altitude_min_m=u.ft_to_m(cr.number("deploy_altitude_min_ft", lo=0)),
        touchdown_speed_max_mps=u.fps_to_mps(cr.number("touchdown_speed_max_fps", lo=0, lo_open=True)),
        ground_altitude_m=u.ft_to_m(cr.number("ground_altitude_ft", lo=-1000, hi=20000, default=0.0)),
    )
    cr.finish()
    if criteria.q_deploy_min_pa >= criteria.q_deploy_max_pa:
        raise InputError(path, "criteria.q_deploy_min_psf", u.pa_to_psf(criteria.q_deploy_min_pa),
                         "must be below criteria.q_deploy_max_psf")
    return criteria


def parse_mission_criteria(raw: bytes, path) -> Criteria:
    """Only the ``criteria`` of a mission file, from its bytes (a bag's embedded mission file;
    the referenced data files need not exist). Validated as :func:`load_mission` does."""
    return _criteria(Section(parse_yaml(raw, path), path).sub("criteria"), path)


def load_mission(path=DEFAULT_MISSION, *, aero_full=None, aero_nose=None, chute=None, vehicle=None) -> Mission:
    """Load a mission file and the files it references (relative to it).

    Keyword arguments override the referenced file paths (user's own tables)."""
    path = Path(path)
    doc, raw = read_yaml(path)
    sec = Section(doc, path)
    _check_format(sec, "nrv-mission/1")
    files = sec.sub("files")
    ref = {k: _rel(path, files.text(k)) for k in ("vehicle", "aero_full_vehicle", "aero_nose", "chute")}
    veh_p = Path(vehicle) if vehicle else ref["vehicle"]
    af_p = Path(aero_full) if aero_full else ref["aero_full_vehicle"]
    an_p = Path(aero_nose) if aero_nose else ref["aero_nose"]
    ch_p = Path(chute) if chute else ref["chute"]
    files.finish()
    ini = sec.sub("initial")
    gamma_deg = check_entry_angle(ini.number("flight_path_angle_deg"), path)
    initial = Initial(
        altitude_m=u.ft_to_m(ini.number("altitude_ft", lo=1000, hi=492000)),
        velocity_mps=u.fps_to_mps(ini.number("velocity_fps", lo=0, lo_open=True, hi=40000)),
        flight_path_angle_rad=u.deg_to_rad(gamma_deg),
        downrange_m=u.ft_to_m(ini.number("downrange_ft", default=0.0)),
    )
    ini.finish()
    tm = sec.sub("timer")
    lim = SettingsLimits()
    timer = TimerDefaults(tm.number("threshold_g", lo=lim.threshold_g[0], hi=lim.threshold_g[1]),
                          tm.number("t_sep_s", lo=lim.t_sep_s[0], hi=lim.t_sep_s[1]),
                          tm.number("t_cd_s", lo=lim.t_cd_s[0], hi=lim.t_cd_s[1]))
    tm.finish()
    criteria = _criteria(sec.sub("criteria"), path)
    if criteria.ground_altitude_m >= initial.altitude_m:
        raise InputError(path, "criteria.ground_altitude_ft", u.m_to_ft(criteria.ground_altitude_m),
                         f"the ground must be below the start altitude (initial.altitude_ft = "
                         f"{u.m_to_ft(initial.altitude_m):g})")
    it = sec.sub("integration", required=False)
    if it is None:
        it = Section({}, path, "integration.")
    integration = Integration(
        rtol=it.number("rtol", lo=1e-12, hi=1e-3, default=1e-9),
        atol_altitude_m=it.number("atol_altitude_m", lo=1e-9, hi=10.0, default=1e-6),
        max_step_s=it.number("max_step_s", lo=MIN_MAX_STEP_S, hi=10.0, default=0.25),
        t_max_s=it.number("t_max_s", lo=1.0, hi=1e5, default=3600.0),
    )
    it.finish()
    if integration.t_max_s / integration.max_step_s > MAX_FORCED_STEPS:
        raise InputError(path, "integration.t_max_s", integration.t_max_s,
                         f"t_max_s / max_step_s must be <= {MAX_FORCED_STEPS} (a run that cannot hang): "
                         f"at max_step_s = {integration.max_step_s:g}, t_max_s <= "
                         f"{MAX_FORCED_STEPS * integration.max_step_s:g}")
    sec.finish()
    return Mission(
        vehicle=load_vehicle(veh_p),
        aero_full=load_table(af_p, expect_abscissa="m_over_sqrt_re_per_ft"),
        aero_nose=load_table(an_p, expect_abscissa="mach"),
        chute=load_chute(ch_p),
        initial=initial, timer=timer, criteria=criteria, integration=integration,
        sha256=hashlib.sha256(raw).hexdigest(), path=str(path),
    )
