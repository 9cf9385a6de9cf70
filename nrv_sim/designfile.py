"""Design file (JSON, schema ``nrv-design/1``): written atomically, validated on load.

Fields: schema, timer {threshold_g, t_sep_s, t_cd_s}, gamma0_deg, flight_spec (the nominal flight at
the design point, ``nrv-flight-spec/1``), predicted {q_max_psf, q_max_pa,
q_min_psf, q_min_pa, h_deploy_q_max_ft/m, h_deploy_q_min_ft/m}, G, extremals {max, min: structure,
coefficients a (paper's t convention), switch times}, active_constraints, verification,
provenance {hashes, data_hash, code_version, created_utc, options}. See docs/design.md.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from nrv_sim.config import check_entry_angle
from nrv_sim.errors import InputError
from nrv_sim.outputs import write_text
from nrv_sim.spec import FlightSpec

SCHEMA = "nrv-design/1"
DEFAULT_PATH = Path("out/design.json")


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


def flight_spec_of(mission, doc: dict) -> dict:
    """The design file's ``flight_spec``: the nominal flight at the design point (the design's timer
    settings and entry angle, nominal C_A, ideal hardware, to chute deployment) as
    :meth:`nrv_sim.spec.FlightSpec.to_dict` writes it."""
    t = doc["timer"]
    return FlightSpec.build(mission, threshold_g=t["threshold_g"], t_sep_s=t["t_sep_s"], t_cd_s=t["t_cd_s"],
                            gamma0_deg=doc["gamma0_deg"], stop="chute").to_dict()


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


def load_design(path, mission=None) -> dict:
    """Load and validate a design file; with ``mission``, refuse it if the data hashes differ."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(path, None, None, "design file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(path, None, None, f"cannot read design file ({e})") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(path, None, None, f"not valid JSON (line {e.lineno}: {e.msg})") from None
    if not isinstance(doc, dict):
        raise InputError(path, None, None, "expected a JSON object")
    if doc.get("schema") != SCHEMA:
        raise InputError(path, "schema", doc.get("schema"), f"expected '{SCHEMA}'")
    _num(path, doc, "timer.threshold_g", 5, 100)
    _num(path, doc, "timer.t_sep_s", 0, 60)
    _num(path, doc, "timer.t_cd_s", 0.001, 300)
    check_entry_angle(doc.get("gamma0_deg"), path, "gamma0_deg")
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
    return doc
