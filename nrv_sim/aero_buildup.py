"""Engineering build-up of the NRV axial-force-coefficient tables (reproducible).

The paper's Figs. 1 and 2 are not available, so the tables are built from
engineering methods (physics-references.md section 3) and their free
parameters calibrated, inside physically plausible ranges, so that the paper's
reported results come out at the paper's design point (``nrv_sim.tools.calibrate``).

C_A = C_A,pressure + C_A,friction + C_A,base, at zero incidence, on the
reference area S of the stage:

* pressure: modified Newtonian on a tangent sphere-cone,
  C_A,p = k_p Cp_max(M) [sin^2 tc (1 - b^2 cos^2 tc) + (b^2/2)(1 - sin^4 tc)],
  Cp_max from the Rayleigh pitot formula (gamma = 1.4), b = r_n / r_b; k_p
  corrects the cone to Taylor-Maccoll (~1.0-1.15).
* friction: reference-temperature method (Eckert), T* = T (0.5 + 0.039 M^2) + 0.5 T_w;
  mean skin friction over the body length, laminar 1.328/sqrt(Re*_L) x sqrt(3)
  (Mangler), turbulent 0.074 Re*_L^-0.2 x 1.15 (cone), referred to free-stream q by
  rho*/rho; C_A,f = k_f C_F (S_wet/S) cos tc. Transition: the boundary layer is
  laminar above the transition altitude and turbulent below, blended linearly over
  ``transition_width_ft``.
* base: Cp_base = -k_b / M^2 at supersonic speed (bounded by the vacuum limit
  -2/(gamma M^2)), a transonic plateau ``cpb_transonic`` near M = 1 and
  ``cpb_subsonic`` below M = 0.8; C_A,base = -Cp_base A_base / S.

Before separation the table is tabulated against M/sqrt(Re per ft) (the paper's
Fig. 1): the build-up is evaluated along the nominal trajectory, which itself
depends on the table (fixed-point iteration, converged to 1e-6). The bounds are the
HABS-vs-flight-test error band (+/- ``band``) around the build-up with early
transition (72.3 kft, C_A_max) and late transition (58.7 kft, C_A_min); the nominal
uses the predicted 65.5 kft. After separation the nose-section table is tabulated
against Mach (Fig. 2) with its own band.

Run ``python -m nrv_sim.tools.buildup`` to rebuild the tables from
``data/aero_buildup.yaml``; ``--calibrate`` re-fits the calibrated parameters first. This module
is the build-up only (a pure core); the command and the calibration (which flies the build-up's
tables) sit on the tool floor, so the two no longer import each other.
"""
from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import yaml
from scipy.integrate import solve_ivp

from . import units as u
from .aero import AeroTable
from .atmosphere import Atmosphere, us1962
from .config import DATA_DIR, Stage, read_yaml
from .outputs import Outputs

GAMMA = 1.4
PARAMS_FILE = DATA_DIR / "aero_buildup.yaml"


# ----------------------------------------------------------------------------- components
def cp_max(mach):
    """Stagnation pressure coefficient behind a normal shock (Rayleigh pitot); subsonic: isentropic."""
    M = np.asarray(mach, float)
    g = GAMMA
    sup = M > 1.0
    Ms = np.where(sup, M, 1.0)
    p02_p = (((g + 1) ** 2 * Ms**2) / (4 * g * Ms**2 - 2 * (g - 1))) ** (g / (g - 1)) * (1 - g + 2 * g * Ms**2) / (g + 1)
    Mb = np.where(sup, 1.0, np.maximum(M, 1e-6))
    p0_p = (1 + 0.5 * (g - 1) * Mb**2) ** (g / (g - 1))
    ratio = np.where(sup, p02_p, p0_p)
    return (ratio - 1.0) / (0.5 * g * np.maximum(M, 1e-6) ** 2)


def newtonian_factor(stage: Stage) -> float:
    tc = stage.cone_half_angle_rad
    b = stage.nose_radius_m / (stage.base_diameter_m / 2)
    s, c = math.sin(tc), math.cos(tc)
    return s * s * (1 - b * b * c * c) + 0.5 * b * b * (1 - s**4)


def wetted_ratio(stage: Stage) -> float:
    """Lateral area of the cone frustum (tangency to base) / reference area."""
    rb, rn, tc = stage.base_diameter_m / 2, stage.nose_radius_m, stage.cone_half_angle_rad
    r_t = rn * math.cos(tc)                     # radius at the sphere-cone tangency
    slant = (rb - r_t) / math.sin(tc)
    return math.pi * (rb + r_t) * slant / stage.reference_area_m2


def friction_coefficients(mach, re_per_m, t_inf_k, length_m, wall_k):
    """Mean laminar and turbulent C_F on the free-stream q (reference-temperature method)."""
    M = np.asarray(mach, float)
    T = np.asarray(t_inf_k, float)
    t_star = T * (0.5 + 0.039 * M**2) + 0.5 * wall_k
    mu = lambda t: 1.458e-6 * t**1.5 / (t + 110.4)  # noqa: E731
    r = T / t_star                                   # rho*/rho at equal pressure
    re_star = re_per_m * length_m * r * mu(T) / mu(t_star)
    cf_lam = 1.328 / np.sqrt(re_star) * math.sqrt(3.0) * r
    cf_turb = 0.074 * re_star**-0.2 * 1.15 * r
    return cf_lam, cf_turb


def base_cp(mach, p):
    M = np.asarray(mach, float)
    sup = -np.minimum(p["k_b"] / np.maximum(M, 1e-6) ** 2, 2 / (GAMMA * np.maximum(M, 1e-6) ** 2))
    sup = np.maximum(sup, -p["cpb_transonic"])      # transonic plateau bounds the supersonic law
    m1, m2 = 0.8, 1.0
    w = np.clip((M - m1) / (m2 - m1), 0.0, 1.0)
    sub = -p["cpb_subsonic"] * (1 - w) - p["cpb_transonic"] * w
    return np.where(M >= m2, sup, sub)


def stage_ca(stage: Stage, p: dict, mach, re_per_m, t_inf_k, turb_fraction):
    """(C_A total, pressure, friction, base) for one stage."""
    cap = p["k_p"] * cp_max(mach) * newtonian_factor(stage)
    lam, turb = friction_coefficients(mach, re_per_m, t_inf_k, stage.length_m, p["wall_temperature_k"])
    cf = (1 - turb_fraction) * lam + turb_fraction * turb
    caf = p["k_f"] * cf * wetted_ratio(stage) * math.cos(stage.cone_half_angle_rad)
    a_base = math.pi * stage.base_diameter_m**2 / 4
    cab = -base_cp(mach, p) * a_base / stage.reference_area_m2
    return cap + caf + cab, cap, caf, cab


def nose_band(mach, p):
    """Relative half-width of the nose-section bounds: larger in the transonic regime,
    where base pressure and the shock/boundary-layer interaction are least predictable."""
    w = np.clip((np.asarray(mach, float) - 1.5) / 1.5, 0.0, 1.0)
    return p["band_transonic"] * (1 - w) + p["band"] * w


def turbulent_fraction(altitude_m, transition_ft, width_ft):
    h_ft = u.m_to_ft(np.asarray(altitude_m, float))
    return np.clip((transition_ft + 0.5 * width_ft - h_ft) / width_ft, 0.0, 1.0)


# ----------------------------------------------------------------------------- tables
def nominal_trajectory(veh_stage: Stage, table_x, table_ca, initial, n=4000):
    """Full-vehicle nominal trajectory (no separation) on C_A(M/sqrt(Re)) from 100 kft down to
    a low Mach number; returns arrays (altitude_m, mach, re_per_m, T) along it."""
    atm = Atmosphere()
    m, S = veh_stage.mass_kg, veh_stage.reference_area_m2

    def f(t, y):
        h, V, g = y
        rho, a, mu = atm.density_sound_viscosity(max(h, -4000.0))
        x = (V / a) / math.sqrt(rho * V / mu * u.FT_M)
        ca = float(np.interp(x, table_x, table_ca))
        D = 0.5 * rho * V * V * S * ca
        return [V * math.sin(g), -D / m - u.G0_MPS2 * math.sin(g), -u.G0_MPS2 * math.cos(g) / V]

    def low_mach(t, y):
        rho, a, mu = atm.density_sound_viscosity(max(y[0], -4000.0))
        return y[1] / a - 0.3
    low_mach.terminal = True

    def ground(t, y):
        return y[0]
    ground.terminal = True
    y0 = [initial.altitude_m, initial.velocity_mps, initial.flight_path_angle_rad]
    sol = solve_ivp(f, (0, 600), y0, method="DOP853", rtol=1e-9, atol=1e-9, events=(low_mach, ground), dense_output=True)
    tt = np.linspace(0, sol.t[-1], n)
    h, V, _ = sol.sol(tt)
    st = us1962(np.maximum(h, -4000.0))
    return h, V / st.speed_of_sound_mps, st.density_kg_m3 * V / st.viscosity_pa_s, st.temperature_k


def build_tables(params: dict, vehicle, initial, iterations=8):
    """Return (full_vehicle AeroTable, nose AeroTable, info dict)."""
    pf, pn = params["full_vehicle"], params["nose_section"]
    # --- before separation: fixed point on the nominal trajectory
    tx = np.array([1e-5, 1.0])
    tca = np.array([0.08, 0.08])
    for it in range(iterations):
        h, M, re, T = nominal_trajectory(vehicle.full, tx, tca, initial)
        x = M / np.sqrt(re * u.FT_M)
        order = np.argsort(x)
        h, M, re, T, x = h[order], M[order], re[order], T[order], x[order]
        keep = np.concatenate([[True], np.diff(x) > 0])
        h, M, re, T, x = h[keep], M[keep], re[keep], T[keep], x[keep]
        cas = {}
        for key, tr in (("nom", pf["transition_nominal_ft"]), ("min", pf["transition_late_ft"]), ("max", pf["transition_early_ft"])):
            f = turbulent_fraction(h, tr, pf["transition_width_ft"])
            cas[key] = stage_ca(vehicle.full, pf, M, re, T, f)[0]
        new = np.interp(tx, x, cas["nom"]) if it else None
        change = float(np.max(np.abs(new - tca))) if new is not None else math.inf
        tx, tca = x, cas["nom"]
        if change < 1e-6:
            break
    # resample on a log grid of the abscissa with the transition ramps resolved
    grid = np.unique(np.concatenate([np.geomspace(x[0], x[-1], 160), x[np.searchsorted(x, np.interp(
        [pf[k] + s * pf["transition_width_ft"] / 2 for k in ("transition_nominal_ft", "transition_late_ft", "transition_early_ft") for s in (-1, 1)],
        u.m_to_ft(h[::-1]), x[::-1])).clip(0, x.size - 1)]]))
    band = pf["band"]
    f_nom = np.interp(grid, x, cas["nom"])
    f_min = np.interp(grid, x, cas["min"]) * (1 - band)
    f_max = np.interp(grid, x, cas["max"]) * (1 + band)
    f_min, f_max = np.minimum(f_min, f_nom), np.maximum(f_max, f_nom)
    # --- nose section after separation: against Mach
    mach = np.unique(np.concatenate([np.linspace(0.3, 3.0, 55), np.linspace(3.0, 25.0, 45)]))
    # free-stream T and Re per m along the nominal nose flight are represented by a
    # reference altitude-Mach schedule: the nose decelerates from M ~12 at ~25 kft to
    # M ~1 near 6 kft (turbulent boundary layer throughout).
    h_ref = u.ft_to_m(np.interp(mach, [0.3, 1.0, 3.0, 8.0, 25.0], [0.0, 6000.0, 12000.0, 20000.0, 30000.0]))
    st = us1962(h_ref)
    re = st.density_kg_m3 * mach * st.speed_of_sound_mps / st.viscosity_pa_s
    n_nom = stage_ca(vehicle.nose, pn, mach, re, st.temperature_k, 1.0)[0]
    band_n = nose_band(mach, pn)
    n_min = n_nom * (1 - band_n)
    n_max = n_nom * (1 + band_n)
    # The stamp keeps the name the shipped tables were built under (the command is now
    # ``python -m nrv_sim.tools.buildup``). A rebuild reproduces their values to ~1e-8, not byte
    # for byte in every environment; the command then leaves them as they are, so their hashes
    # (every design file's data_hash) stay.
    stamp = {"generator": "python -m nrv_sim.aero_buildup", "params_sha256": _sha(params)}
    full = AeroTable("full_vehicle", "m_over_sqrt_re_per_ft", grid, f_min, f_nom, f_max, header={
        "provenance": [
            "engineering build-up (nrv_sim/aero_buildup.py): modified Newtonian pressure + reference-temperature skin friction with transition + base drag",
            "stands in for the paper's Fig. 1 (HABS prediction and bounds), which is not available",
            f"nominal: transition at {pf['transition_nominal_ft']:g} ft; C_A_max: early transition {pf['transition_early_ft']:g} ft x (1 + {band:g}); C_A_min: late transition {pf['transition_late_ft']:g} ft x (1 - {band:g})",
            "abscissa mapped to altitude along the nominal full-vehicle trajectory from 100 kft (fixed point)",
            "calibrated parameters: see nrv_sim/data/aero_buildup.yaml",
        ], **stamp})
    nose = AeroTable("nose_section", "mach", mach, n_min, n_nom, n_max, header={
        "provenance": [
            "engineering build-up (nrv_sim/aero_buildup.py) for the nose section after separation, turbulent boundary layer",
            "stands in for the paper's Fig. 2 (Ref. 8 prediction and bounds), which is not available",
            f"bounds: nominal x (1 -/+ band), band {pn['band_transonic']:g} at M <= 1.5 to {pn['band']:g} at M >= 3 (linear between)",
            "calibrated parameters: see nrv_sim/data/aero_buildup.yaml",
        ], **stamp})
    info = {"iterations": it + 1}
    return full, nose, info


def _sha(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def load_params(path=PARAMS_FILE) -> dict:
    doc, _ = read_yaml(path)      # InputError (one line) for a missing, unreadable or non-YAML file
    return doc


def write_tables(full: AeroTable, nose: AeroTable, out_dir=DATA_DIR):
    out_dir = Path(out_dir)
    with Outputs() as out:      # both tables or neither
        for tab, name in ((full, "aero_full_vehicle.csv"), (nose, "aero_nose.csv")):
            out.add(out_dir / name, "--out-dir").write_text(tab.to_csv_text())

