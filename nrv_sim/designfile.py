"""Design file (JSON, schema ``nrv-design/2``): written atomically, validated on load.

Fields: schema, flight_spec (the nominal flight at the design point, ``nrv-flight-spec/1``: the
timer settings {threshold_g, t_sep_s, t_cd_s} and the entry angle are there, once), predicted
{q_max_psf, q_max_pa, q_min_psf, q_min_pa, h_deploy_q_max_ft/m, h_deploy_q_min_ft/m}, G,
extremals {max, min: structure, coefficients a (paper's t convention), switch times},
active_constraints, verification, provenance {hashes, data_hash, code_version, created_utc,
options}. :func:`design_point` reads the design point back. See docs/design.md.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from nrv_sim.config import check_entry_angle
from nrv_sim.errors import InputError
from nrv_sim.inputs import load_json_document
from nrv_sim.outputs import write_text
from nrv_sim.spec import FlightSpec
from nrv_timers.core import SettingsError, TimerSettings, validate_settings

SCHEMA = "nrv-design/2"
#: the design point's values and where the flight specification holds them
POINT_FIELDS = {"threshold_g": ("timer", "threshold_g"), "t_sep_s": ("timer", "t_sep_s"),
                "t_cd_s": ("timer", "t_cd_s"), "gamma0_deg": ("entry", "gamma0_deg")}
DEFAULT_PATH = Path("out/design.json")
#: a design file larger than this is refused before it is read (the optimiser's are ~50 kB)
MAX_DESIGN_BYTES = 16 * 1024 * 1024


def jsonable(v):
    """A value as strict JSON takes it: numpy scalars and arrays to Python, non-finite floats to
    None, keys to str (the one converter of the design file, the certification and OCP results)."""
    import numpy as np
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, (np.floating, float)):
        v = float(v)
        return v if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def flight_spec_of(mission, point) -> dict:
    """The design file's ``flight_spec``: the nominal flight at the design point ``point`` (an
    object with threshold_g, t_sep_s, t_cd_s and gamma0_deg, e.g. nrv_design.core.Design; nominal
    C_A, ideal hardware, to chute deployment) as :meth:`nrv_sim.spec.FlightSpec.to_dict` writes it."""
    return FlightSpec.build(mission, threshold_g=float(point.threshold_g), t_sep_s=float(point.t_sep_s),
                            t_cd_s=float(point.t_cd_s), gamma0_deg=float(point.gamma0_deg), stop="chute").to_dict()


def design_point(doc: dict) -> dict:
    """The design point of a loaded design file: {threshold_g, t_sep_s, t_cd_s, gamma0_deg} as
    its flight specification holds them."""
    fs = doc["flight_spec"]
    return {k: float(fs[sec][f]) for k, (sec, f) in POINT_FIELDS.items()}


def write_design(doc: dict, path=DEFAULT_PATH) -> Path:
    """Write atomically (temp file in the same directory + fsync + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(jsonable(doc), indent=2, allow_nan=False) + "\n"
    write_text(path, text)      # nrv_sim.outputs: temp file + fsync + rename, only over a regular file
    return path


def _num(path, doc, dotted, lo=None, hi=None):
    cur = doc
    for k in dotted.split("."):
        if not isinstance(cur, dict) or k not in cur:
            raise InputError(path, dotted, None, "missing required field")
        cur = cur[k]
    if isinstance(cur, bool) or not isinstance(cur, (int, float)) or not math.isfinite(cur):
        raise InputError(path, dotted, cur, "not a finite number")
    if (lo is not None and cur < lo) or (hi is not None and cur > hi):
        raise InputError(path, dotted, cur, f"out of range [{lo}, {hi}]")
    return float(cur)


def _check_point(path, doc):
    """The design point of a design file's flight specification, checked (the timer's own limits)."""
    if not isinstance(doc.get("flight_spec"), dict):
        raise InputError(path, "flight_spec", None, "missing required object (the flight at the design point)")
    for k, (sec, f) in POINT_FIELDS.items():
        _num(path, doc, f"flight_spec.{sec}.{f}")
    pt = design_point(doc)
    check_entry_angle(pt["gamma0_deg"], path, "flight_spec.entry.gamma0_deg")
    try:
        validate_settings(TimerSettings(pt["threshold_g"], pt["t_sep_s"], pt["t_cd_s"]))
    except SettingsError as e:
        raise InputError(path, f"flight_spec.timer.{e.field}", e.value, e.reason) from None


def load_design(path, mission=None) -> dict:
    """Load and validate a design file; with ``mission``, refuse it if the data hashes differ."""
    path = Path(path)
    doc = load_json_document(path, MAX_DESIGN_BYTES, "design file")     # size and depth capped
    if not isinstance(doc, dict):
        raise InputError(path, None, None, "expected a JSON object")
    if doc.get("schema") != SCHEMA:
        old = " (a design file of an earlier version: make it again with python -m nrv_design.optimize)" \
            if doc.get("schema") == "nrv-design/1" else ""
        raise InputError(path, "schema", doc.get("schema"), f"expected '{SCHEMA}'{old}")
    _check_point(path, doc)
    if not isinstance(doc.get("predicted"), dict):
        raise InputError(path, "predicted", doc.get("predicted"), "missing required object")
    for k in ("q_max_psf", "q_min_psf", "q_max_pa", "q_min_pa"):
        _num(path, doc, f"predicted.{k}", 0)
    for k in ("h_deploy_q_max_m", "h_deploy_q_min_m", "h_deploy_q_max_ft", "h_deploy_q_min_ft"):
        _num(path, doc, f"predicted.{k}", -1e4, 1e6)
    if "all_pass" in doc["predicted"] and not isinstance(doc["predicted"]["all_pass"], bool):
        raise InputError(path, "predicted.all_pass", doc["predicted"]["all_pass"], "must be true or false (a JSON boolean)")
    if doc["predicted"]["q_min_pa"] > doc["predicted"]["q_max_pa"]:
        raise InputError(path, "predicted.q_min_pa", doc["predicted"]["q_min_pa"], "above predicted.q_max_pa")
    _num(path, doc, "G", 0)
    if "worst_case" in doc:
        wc = doc["worst_case"]
        if not isinstance(wc, dict) or any(not isinstance(wc.get(s), dict) for s in ("max", "min")):
            raise InputError(path, "worst_case", None, "expected objects worst_case.max and worst_case.min")
    prov = doc.get("provenance")
    if not isinstance(prov, dict) or not isinstance(prov.get("data_hash"), str):
        raise InputError(path, "provenance.data_hash", None, "missing required field")
    if mission is not None:
        want = mission.data_hash()
        if prov["data_hash"] != want:
            raise InputError(path, "provenance.data_hash", prov["data_hash"][:12],
                             f"does not match the mission data ({want[:12]}): design made with other tables")
        hs = prov.get("hashes", {})
        for k, v in mission.hashes().items():
            if k in hs and k != "mission" and hs[k] != v:
                raise InputError(path, f"provenance.hashes.{k}", str(hs[k])[:12],
                                 f"does not match the mission data ({v[:12]})")
        FlightSpec.from_dict(doc["flight_spec"], mission, where=f"{path}: flight_spec")   # the whole flight
    return doc
