"""Calibration of the aero build-up to the paper's reported results.

At the paper's design point (gamma0 = -27.55 deg, separation 2.5 s after
A_x = 35 g, chute 8.14 s after separation) the paper reports q at chute
deployment for four C_A histories (1920, 1060, 2460, 730 psf) and a deployment
altitude of about 6000 ft for the two extremal ones. The free parameters of the
build-up (``CALIBRATED``) are fitted to those numbers by bounded least squares,
each kept inside its physically plausible range (``BOUNDS``).
"""
from __future__ import annotations

import copy
import math
import tempfile
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from nrv_sim import units as u
from nrv_sim.aero_buildup import build_tables, write_tables
from nrv_sim.config import DATA_DIR, load_mission, load_vehicle
from nrv_sim.paper import PAPER_CASES, PAPER_DEPLOY_ALTITUDE_FT, fly_paper_cases, paper_initial
from nrv_sim.outputs import write_text

#: (section, key): plausible range
BOUNDS = {
    ("full_vehicle", "k_f"): (0.8, 3.0),
    ("full_vehicle", "band"): (0.03, 0.25),
    ("nose_section", "k_f"): (0.8, 3.0),
    ("nose_section", "k_b"): (0.4, 1.2),
    ("nose_section", "cpb_transonic"): (0.15, 0.5),
    ("nose_section", "cpb_subsonic"): (0.08, 0.30),
    ("nose_section", "band"): (0.05, 0.30),
    ("nose_section", "band_transonic"): (0.05, 0.35),
}
CALIBRATED = tuple(BOUNDS)


def _mission_with(params, tmpdir):
    vehicle = load_vehicle(DATA_DIR / "vehicle_nrv.yaml")
    full, nose, _ = build_tables(params, vehicle, paper_initial())
    write_tables(full, nose, tmpdir)
    return load_mission(aero_full=Path(tmpdir) / "aero_full_vehicle.csv", aero_nose=Path(tmpdir) / "aero_nose.csv")


def residuals(params):
    with tempfile.TemporaryDirectory() as d:
        m = _mission_with(params, d)
        q, h, _ = fly_paper_cases(m, rtol=1e-8)
    r = [math.log(u.pa_to_psf(qi) / c[2]) / c[3] for qi, c in zip(q, PAPER_CASES)]
    # "approximately 6000 ft": no penalty within +/- 500 ft
    r += [max(0.0, abs(u.m_to_ft(h[i]) - PAPER_DEPLOY_ALTITUDE_FT) - 500.0) / 500.0 for i in (2, 3)]
    return np.array(r), q, h


def calibrate(doc: dict, vehicle, initial, path=None, verbose=True) -> dict:
    p0 = doc["parameters"]
    x0 = np.array([p0[s][k] for s, k in CALIBRATED])
    lo = np.array([BOUNDS[c][0] for c in CALIBRATED])
    hi = np.array([BOUNDS[c][1] for c in CALIBRATED])

    def put(x):
        p = copy.deepcopy(p0)
        for (s, k), v in zip(CALIBRATED, x):
            p[s][k] = float(v)
        return p

    def f(x):
        r, q, h = residuals(put(x))
        if verbose:
            print("  x =", np.round(x, 4), " q_psf =", np.round(u.pa_to_psf(q), 1), " h_ft =", np.round(u.m_to_ft(h)), flush=True)
        return r

    sol = least_squares(f, np.clip(x0, lo, hi), bounds=(lo, hi), diff_step=1e-3, xtol=1e-6, ftol=1e-8)
    out = copy.deepcopy(doc)
    out["parameters"] = put(sol.x)
    if path is not None:
        text = Path(path).read_text()
        # rewrite the calibrated values in place, keeping the comments
        lines = text.splitlines()
        section = None
        for i, line in enumerate(lines):
            s = line.strip()
            if s.endswith(":") and not line.startswith("    ") and line.startswith("  "):
                section = s[:-1]
            for (sec, k), v in zip(CALIBRATED, sol.x):
                if section == sec and s.startswith(k + ":"):
                    pre, _, rest = line.partition(":")
                    comment = rest[rest.index("#"):] if "#" in rest else ""
                    lines[i] = f"{pre}: {float(v):.4f}" + (" " * max(1, 26 - len(pre) - 8) + comment if comment else "")
        write_text(path, "\n".join(lines) + "\n")
    return out
