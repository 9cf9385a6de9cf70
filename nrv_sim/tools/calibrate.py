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

from nrv_sim import units as u

#: the paper's numbers at its design point
PAPER_CASES = (  # (before, after, q_psf, tolerance used in the tests)
    ("min", "min", 1920.0, 0.05),
    ("max", "max", 1060.0, 0.10),
    ("max", "min", 2460.0, 0.05),
    ("min", "max", 730.0, 0.10),
)
PAPER_DEPLOY_ALTITUDE_FT = 6000.0
PAPER_DESIGN = {"gamma0_deg": -27.55, "threshold_g": 35.0, "t_sep_s": 2.5, "t_cd_s": 8.14}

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


def fly_paper_cases(mission, rtol=1e-9):
    """q (Pa) and altitude (m) at chute deployment for the four paper cases, one batch."""
    from nrv_sim.batch import Flight
    from nrv_sim.flight import make_timer
    from nrv_sim.history import BoundSelect
    n = len(PAPER_CASES)
    timer = make_timer(mission, n, threshold_g=PAPER_DESIGN["threshold_g"], t_sep_s=PAPER_DESIGN["t_sep_s"],
                       t_cd_s=PAPER_DESIGN["t_cd_s"])
    hist = BoundSelect([c[0] for c in PAPER_CASES], [c[1] for c in PAPER_CASES])
    fl = Flight(mission, n, timer=timer, history=hist, gamma0_rad=u.deg_to_rad(PAPER_DESIGN["gamma0_deg"]),
                stop="chute", rtol=rtol).run()
    st = fl.ev_state["chute_deploy"]
    return st["q_pa"].copy(), st["altitude_m"].copy(), fl


def _mission_with(params, tmpdir):
    from nrv_sim.aero_buildup import build_tables, write_tables
    from nrv_sim.config import DATA_DIR, Initial, load_mission, load_vehicle
    vehicle = load_vehicle(DATA_DIR / "vehicle_nrv.yaml")
    ini = Initial(u.ft_to_m(100000.0), u.fps_to_mps(19104.0), u.deg_to_rad(-27.55))
    full, nose, _ = build_tables(params, vehicle, ini)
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
    from scipy.optimize import least_squares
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
        Path(path).write_text("\n".join(lines) + "\n")
    return out
