"""The dispersion model as data (nrv-dispersions/1 YAML) and its map from standard-normal space.

Every random input of a flight is a fixed transform of d independent standard normals ``u``
(one row per flight): the six normal dispersions (through the Cholesky factor of their
correlation matrix) and the C_A model's normals (``f = Phi(z)``, a Gaussian copula, so ``f`` is
uniform(0, 1)). Plain Monte Carlo draws ``u``; subset simulation (:mod:`nrv_sim.rare`) walks in
``u`` space; both fly the same :func:`inputs_from_u`. Pure module (numpy, scipy.special, yaml).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from nrv_sim import units as u_
from nrv_sim.errors import InputError

FORMAT = "nrv-dispersions/1"
from nrv_sim.config import DATA_DIR
from nrv_sim.inputs import load_yaml_document, read_input
from nrv_sim.history import PiecewiseFraction, Sin2Poly

DEFAULT_FILE = DATA_DIR / "dispersions_nrv.yaml"
#: the normal dispersions, in the order of the columns of u
NORMALS = ("density_sigma", "mass_sigma", "v0_sigma_fps", "gamma0_sigma_deg", "clock_sigma_ppm", "threshold_sigma_g")
CA_MODELS = ("per_segment", "per_flight", "correlated_in_time")
MAX_BYTES = 1 << 20
MAX_CA_SEGMENTS = 200


def _num(v, file, field, lo=None, hi=None, lo_open=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError(file, field, v, "must be a finite number")
    v = float(v)
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise InputError(file, field, v, f"must be {'>' if lo_open else '>='} {lo:g}")
    if hi is not None and v > hi:
        raise InputError(file, field, v, f"must be <= {hi:g}")
    return v


def check_model(doc: dict, file=None, sigma_max: dict | None = None) -> dict:
    """A validated, normalised model dict (plain data: it travels to the workers)."""
    if not isinstance(doc, dict):
        raise InputError(file, None, None, "not a mapping (nrv-dispersions/1 expected)")
    if doc.get("format") != FORMAT:
        raise InputError(file, "format", doc.get("format"), f"must be {FORMAT}")
    unknown = set(doc) - {"format", "provenance", "sigmas", "sources", "correlations", "ca"}
    if unknown:
        raise InputError(file, sorted(unknown)[0], None, "unknown key")
    sig = doc.get("sigmas")
    if not isinstance(sig, dict) or set(sig) != set(NORMALS):
        raise InputError(file, "sigmas", None, "must give exactly " + ", ".join(NORMALS))
    sigmas = {k: _num(sig[k], file, f"sigmas.{k}", 0.0, (sigma_max or {}).get(k)) for k in NORMALS}
    corr = np.eye(len(NORMALS))
    pairs = doc.get("correlations") or []
    if not isinstance(pairs, list):
        raise InputError(file, "correlations", None, "must be a list of {a, b, rho}")
    for j, p in enumerate(pairs):
        if not isinstance(p, dict) or set(p) != {"a", "b", "rho"} or p["a"] not in NORMALS or p["b"] not in NORMALS \
                or p["a"] == p["b"]:
            raise InputError(file, f"correlations[{j}]", p, "must be {a, b, rho} with two different names of sigmas")
        rho = _num(p["rho"], file, f"correlations[{j}].rho", -1.0, 1.0)
        a, b = NORMALS.index(p["a"]), NORMALS.index(p["b"])
        corr[a, b] = corr[b, a] = rho
    try:
        np.linalg.cholesky(corr)
    except np.linalg.LinAlgError:
        raise InputError(file, "correlations", None, "the correlation matrix is not positive definite") from None
    ca = doc.get("ca") or {"model": "per_segment"}
    if not isinstance(ca, dict) or ca.get("model") not in CA_MODELS:
        raise InputError(file, "ca.model", (ca or {}).get("model") if isinstance(ca, dict) else ca,
                         "must be one of " + ", ".join(CA_MODELS))
    out_ca = {"model": ca["model"]}
    if ca["model"] == "correlated_in_time":
        out_ca["correlation_time_s"] = _num(ca.get("correlation_time_s"), file, "ca.correlation_time_s", 0.0, 1e4, True)
        out_ca["segment_s"] = _num(ca.get("segment_s"), file, "ca.segment_s", 0.0, 1e4, True)
        out_ca["t_end_s"] = _num(ca.get("t_end_s"), file, "ca.t_end_s", 0.0, 1e5, True)
        if out_ca["t_end_s"] / out_ca["segment_s"] > MAX_CA_SEGMENTS:
            raise InputError(file, "ca.segment_s", out_ca["segment_s"],
                             f"at most {MAX_CA_SEGMENTS} segments over t_end_s")
    return {"format": FORMAT, "sigmas": sigmas, "correlation": corr.tolist(), "ca": out_ca,
            "provenance": str(doc.get("provenance", "")), "sources": dict(doc.get("sources") or {})}


def load_model(path=None, sigma_max: dict | None = None) -> dict:
    """Read and check a dispersion file (default: nrv_sim/data/dispersions_nrv.yaml)."""
    p = Path(path) if path is not None else DEFAULT_FILE
    return check_model(load_yaml_document(p, MAX_BYTES, "dispersion file"), p, sigma_max)


def with_sigmas(model: dict, sigmas: dict) -> dict:
    """The model with the normal dispersions' sigmas replaced (the CLI's --*-sigma options)."""
    m = dict(model)
    m["sigmas"] = {k: float(sigmas[k]) for k in NORMALS}
    return m


def ca_edges_s(model: dict) -> np.ndarray:
    ca = model["ca"]
    k = max(1, int(math.ceil(ca["t_end_s"] / ca["segment_s"] - 1e-9)))
    return np.arange(k + 1) * ca["segment_s"]


def dim(model: dict) -> int:
    """Number of standard normals per flight."""
    m = model["ca"]["model"]
    if m in ("per_segment", "per_flight"):
        return len(NORMALS) + (2 if m == "per_segment" else 1)
    return len(NORMALS) + len(ca_edges_s(model)) - 1


def inputs_from_u(model: dict, U: np.ndarray, gamma0_deg: float, v0_mps: float, threshold_g: float) -> dict:
    """The dispersed inputs (SI; arrays of len(U)) of the flights with standard normals U (n, dim)."""
    from scipy.special import ndtr  # lazy: keeps scipy off start-up
    U = np.asarray(U, float)
    n = U.shape[0]
    s = model["sigmas"]
    L = np.linalg.cholesky(np.asarray(model["correlation"], float))
    z = U[:, :len(NORMALS)] @ L.T
    x = {
        "density_scale": np.clip(1.0 + s["density_sigma"] * z[:, 0], 0.5, 1.5),
        "mass_scale": np.clip(1.0 + s["mass_sigma"] * z[:, 1], 0.8, 1.2),
        "velocity0_mps": np.maximum(v0_mps + u_.fps_to_mps(s["v0_sigma_fps"]) * z[:, 2], 0.1 * v0_mps),
        "gamma0_deg": np.clip(gamma0_deg + s["gamma0_sigma_deg"] * z[:, 3], -89.9, -1.0),
        "clock_drift_ppm": s["clock_sigma_ppm"] * z[:, 4],
        "threshold_offset_g": np.maximum(s["threshold_sigma_g"] * z[:, 5], -0.9 * float(threshold_g)),
    }
    w = U[:, len(NORMALS):]
    m = model["ca"]["model"]
    if m == "per_segment":
        x["f_before"], x["f_after"] = ndtr(w[:, 0]), ndtr(w[:, 1])
    elif m == "per_flight":
        x["f_before"] = ndtr(w[:, 0])
        x["f_after"] = x["f_before"].copy()
    else:
        e = ca_edges_s(model)
        mid = 0.5 * (e[1:] + e[:-1])
        R = np.exp(-np.abs(mid[:, None] - mid[None, :]) / model["ca"]["correlation_time_s"])
        Lt = np.linalg.cholesky(R + 1e-12 * np.eye(len(mid)))
        x["f_segments"] = ndtr(w @ Lt.T)            # (n, k)
        x["f_before"] = x["f_segments"].mean(axis=1)   # summaries for the per-flight table
        x["f_after"] = x["f_before"]
    assert all(np.shape(v)[0] == n for v in x.values())
    return x


def history_of(model: dict, x: dict):
    """The C_A history (nrv_sim.history rule) of the flights with inputs x."""
    if model["ca"]["model"] == "correlated_in_time":
        return PiecewiseFraction(ca_edges_s(model), x["f_segments"])
    # constant p per segment with sin^2 p = f (as the in-memory Monte Carlo)
    return Sin2Poly(np.arcsin(np.sqrt(x["f_before"]))[:, None], np.arcsin(np.sqrt(x["f_after"]))[:, None])


def describe_ca(model: dict) -> str:
    ca = model["ca"]
    if ca["model"] == "per_segment":
        return "constant fraction per segment, uniform(0, 1) between C_A_min and C_A_max"
    if ca["model"] == "per_flight":
        return "one constant fraction per flight (both segments), uniform(0, 1) between C_A_min and C_A_max"
    return (f"fraction correlated in time (exp(-dt / {ca['correlation_time_s']:g} s), {ca['segment_s']:g} s segments "
            f"to {ca['t_end_s']:g} s), uniform(0, 1) at every instant, between C_A_min and C_A_max")
