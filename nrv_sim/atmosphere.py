"""U.S. Standard Atmosphere, 1962 (COESA 1962): geometric altitude, SI units, vectorised.

The paper integrates its trajectories through the 1962 U.S. Standard Atmosphere. This
module implements that standard from its defining constants, -5 km to 700 km geometric
altitude, and provides a fast tabulated version for the integrator.

Public API
----------
``us1962(altitude_m) -> AtmosphereState``
    The exact model (closed-form layer equations); any array shape, scalars give numpy
    scalars. Raises ``ValueError`` outside [-5 km, 700 km].
``Atmosphere(density_scale=1.0, top_m=150e3, *, step_m=1.0)``
    Fast path: a uniform table built from ``us1962`` and linear interpolation with O(1)
    index arithmetic. ``__call__`` gives the full ``AtmosphereState``;
    ``density_sound_viscosity`` gives (rho, a, mu) only. ``fingerprint`` is the sha256 of
    the defining parameters. Raises ``ValueError`` outside [-5 km, top_m].

Which model is used where
-------------------------
The whole range, -5 km to 700 km, uses one model: the 1962 standard as implemented here.
Below 51 km geopotential its constants are those of US 1976, so there it *is* US 1976.
``ambiance`` (ICAO 1993) appears only in the tests, as an independent check of this
hydrostatic code below 51 km. It is not used inside the model, for two reasons:

* ``ambiance`` starts each layer from an ICAO base pressure rounded to 6 digits (22632.0,
  5474.87, 868.014, 110.906, 66.9384 Pa), so its p and rho jump by up to 4.1e-6
  (relative) at 11, 20, 32, 47 and 51 km;
* ``ambiance`` uses the ICAO gas constant, 287.05287 = 8314.32 / 28.96442, while the 1962
  and 1976 standards define M0 = 28.9644, which gives R = 287.05307 (see below).

Because of these two differences, p and rho here differ from ``ambiance`` by up to 7e-6
below 51 km, and a by 3.5e-7 (the R ratio). T and mu agree to 1e-12. The tests show the
hydrostatics are the same: within each layer, R * ln(p / p_base) agrees with ``ambiance``
to ~1e-11. A continuous model keeps the interpolation table and the integrator's event
finder free of artificial steps. Between 51 and 81 km the 1962 standard (used here) and
US 1976 / ``ambiance`` genuinely differ, by up to ~8 % in density near 80 km.

Defining constants (COESA 1962; the same as US 1976 below 51 km)
----------------------------------------------------------------
g0 = 9.80665 m/s^2, r0 = 6 356 766 m (geopotential H = r0 Z / (r0 + Z)), T0 = 288.15 K,
p0 = 101 325 Pa, R* = 8314.32 J/(kmol K), M0 = 28.9644 kg/kmol, so R = R*/M0 =
287.05307 J/(kg K), gamma = 1.4, Sutherland beta = 1.458e-6 kg/(m s K^0.5), S = 110.4 K.

The brief asked for 287.05287, labelled "US76 R = 8314.32/28.9644". That quotient is
287.05307; 287.05287 is the ICAO 1993 value (M0 = 28.96442). R*/M0 is used here. It is
what the standards define, and it is needed to reproduce the project's reference table:
rho(100 kft) = 3.31825e-5 slug/ft^3, where the ICAO R gives 3.31824e-5. The two values
differ by 7e-7, which makes a 3.5e-7 difference in a and up to ~1e-5 in p at 150 km.

Molecular-scale temperature T_M, linear segments (dT_M/dH in K/km below 90 km, geopotential;
dT_M/dZ in K/km above 90 km, geometric):

    H 0-11 km  -6.5 | 11-20  0.0 | 20-32 +1.0 | 32-47 +2.8 | 47-52  0.0 (270.65 K)
    H 52-61   -2.0 | 61-79 -4.0 | 79-88.7436 (= Z 90 km) 0.0 (180.65 K)
    Z 90-100  +3   | 100-110 +5 | 110-120 +10 | 120-150 +20 | 150-160 +15 | 160-170 +10
    Z 170-190 +7   | 190-230 +5 | 230-300 +4 | 300-400 +3.3 | 400-500 +2.6 | 500-600 +1.7
    Z 600-700 +1.1

so that T_M = 288.15, 216.65, 216.65, 228.65, 270.65, 270.65, 252.65, 180.65 K at
H = 0, 11, 20, 32, 47, 52, 61, 79 km and 180.65, 210.65, 260.65, 360.65, 960.65 K at
Z = 90, 100, 110, 120, 150 km. The layers were checked against three independent public
transcriptions of the 1962 standard, which agree on all of them:

* poliastro, ``src/poliastro/earth/atmosphere/data/coesa62.dat`` and the table in the
  docstring of ``coesa62.py`` (its geometric Zb column has typos, 11.119 and 62.611 km for
  11.019 and 61.591 km; the Zb column is not needed for the geopotential layers);
* J. A. Huwaldt, ``StdAtmos1962.java`` (the 1962 tables in ft / deg R; its 79 km entry
  250186 ft is a typo for 259186 ft, as its own -4.0 K/km slope shows);
* R. Sells (DESE Research), ``TFAtm62.cpp``, "converted from a Fortran version", which
  cites "U.S. Standard Atmosphere, 1962, U.S. GPO, Washington 25, D.C.".

Pressure comes from the hydrostatic equation, chained exactly from p0 (no rounded base
pressures):

* below Z = 90 km (T_M linear in H): p = pb (Tb/T)^(g0/(R L)), or pb exp(-g0 (H-Hb)/(R Tb))
  if L = 0;
* above 90 km (T_M linear in Z, g = g0 (r0/(r0+Z))^2): d ln p / dZ = -g0 r0^2 /
  (R (r0+Z)^2 (Tb + L (Z-Zb))), integrated in closed form by partial fractions (the
  tests check it against numerical quadrature).

Against the 1962 tabulated base pressures (poliastro's transcription) this gives 59.0009 /
18.2101 / 1.03771 Pa at H = 52 / 61 / 79 km (tables: 59.0005 / 18.2099 / 1.0377, i.e.
within 1e-5; the ICAO R would give 59.0006 / 18.2100), and is 4e-5 to 7e-5 lower from 90
to 150 km (0.164374 Pa at 90 km against 0.16438). The cause of that last small, systematic
difference was not found; Sells' transcription scatters around the tables by the same
order. Densities agree with the tables to their 4-5 printed digits (+1e-4 above 90 km).

rho = p / (R T_M). In the 1962 standard the molecular weight is constant (M = M0) up to
90 km, so T = T_M there (the same as in ``ambiance``, which also uses T_M for a and mu).
Above 90 km M falls (28.88 at 100 km, 26.92 at 150 km) and ``temperature_k`` is the
**molecular-scale** temperature T_M = T M0 / M, not the kinetic temperature (which is lower
by the factor M/M0: 0.997 at 100 km, 0.929 at 150 km). a = sqrt(gamma R T_M) is exactly
sqrt(gamma R* T / M), the right speed of sound for a gas of varying M (gamma fixed at 1.4).
mu = Sutherland(T_M): the 1962 standard defines mu only up to 90 km; above 90 km this is a
convention (a few % high at 150 km), which matters only in free-molecular flow.

Fast table (``Atmosphere``)
---------------------------
Nodes are uniform, ``step_m`` (default 1 m, must divide 1000 m), in the coordinate
s = H(Z) below Z = 90 km and s = Z - 1000 m above. Every kink of T_M (integer km in H
below 90 km, integer km in Z above) is then a node, so T is interpolated exactly. p, rho,
a and mu are interpolated linearly. The largest relative error against ``us1962``,
measured at every cell midpoint from -5 to 150 km (and to 700 km) with step 1 m, is
5.4e-9 in rho and 4.6e-9 in p. This is h^2 / (8 H_rho^2) with scale height H_rho >= 5.4 km;
it is 3.4e-9 below 100 kft. In a and mu it is 1.4e-10; T is exact to 2e-16. With
step_m = 2 it is 2.2e-8 in rho. The tests require < 1e-7.

A query costs two reductions (the range check), about 4 arithmetic passes for s, 6
``take`` gathers (idx and idx + 1) from contiguous 1-D tables and 3 in-place lerps. There
is no searchsorted. Measured for 10 000 lanes over 0-100 kft, on a shared 2-core Xeon VM:
about 0.12-0.3 ms per ``density_sound_viscosity`` call, against about 0.5 ms for
``us1962``.

``density_scale``: a float, or a pair (altitudes_m, factors) interpolated linearly in
geometric altitude (``np.interp``: factors held constant outside the given altitudes). It
multiplies the **density only**. T, p, a and mu stay the standard values, so a scaled
state no longer satisfies p = rho R T; that is deliberate for density dispersions. The
factor is baked into the table nodes. Within one cell (<= step_m) of a profile knot that
does not fall on a node, the density is the chord between the nodes, with a relative
error <= |jump in d(factor)/dZ| * step_m / 4 (e.g. 2.5e-6 for a 1 %/100 m slope change).
"""
from __future__ import annotations

import functools
import hashlib
import json
import math
from typing import NamedTuple

import numpy as np

__all__ = [
    "AtmosphereState",
    "us1962",
    "Atmosphere",
    "MODEL_NAME",
    "Z_MIN_M",
    "Z_MAX_M",
]

MODEL_NAME = "U.S. Standard Atmosphere 1962 (COESA 1962)"
MODEL_VERSION = 1  # bump when the implementation changes results

# ---- defining constants --------------------------------------------------------------
G0_MPS2 = 9.80665
R0_M = 6_356_766.0
R_STAR_J_KMOLK = 8314.32
M0_KG_KMOL = 28.9644
R_AIR_J_KGK = R_STAR_J_KMOLK / M0_KG_KMOL   # 287.05307
GAMMA = 1.4
T0_K = 288.15
P0_PA = 101_325.0
SUTHERLAND_BETA = 1.458e-6
SUTHERLAND_S_K = 110.4

Z_MIN_M = -5_000.0        # valid range, geometric altitude
Z_MAX_M = 700_000.0
Z_UPPER_M = 90_000.0      # T_M linear in H below, linear in Z above

# Geopotential layers: base H (m'), gradient dT_M/dH (K/m').
H_BASE_M = np.array([0.0, 11e3, 20e3, 32e3, 47e3, 52e3, 61e3, 79e3])
H_GRAD_K_M = np.array([-6.5e-3, 0.0, 1.0e-3, 2.8e-3, 0.0, -2.0e-3, -4.0e-3, 0.0])
# Geometric layers: base Z (m), gradient dT_M/dZ (K/m). The last one ends at 700 km.
_Z_BASE_M = np.array([90e3, 100e3, 110e3, 120e3, 150e3, 160e3, 170e3, 190e3,
                      230e3, 300e3, 400e3, 500e3, 600e3])
_Z_GRAD_K_M = np.array([3.0, 5.0, 10.0, 20.0, 15.0, 10.0, 7.0, 5.0,
                        4.0, 3.3, 2.6, 1.7, 1.1]) * 1e-3

G0_OVER_R_K_PER_M = G0_MPS2 / R_AIR_J_KGK          # g0 / R, K/m'


class AtmosphereState(NamedTuple):
    """Atmospheric state, SI. ``temperature_k`` is the molecular-scale temperature T_M
    (equal to the kinetic temperature below 90 km)."""

    temperature_k: np.ndarray
    pressure_pa: np.ndarray
    density_kg_m3: np.ndarray
    speed_of_sound_mps: np.ndarray
    viscosity_pa_s: np.ndarray


# ---- exact model ---------------------------------------------------------------------
def _geopotential_layers(h_m, hb, lb, tb, pb):
    """T_M and p at geopotential altitude h_m inside the layer (hb, lb, tb, pb)."""
    t = tb + lb * (h_m - hb)
    iso = lb == 0.0
    lb_safe = np.where(iso, 1.0, lb)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        p_grad = pb * (tb / t) ** (G0_OVER_R_K_PER_M / lb_safe)
        p_iso = pb * np.exp(-G0_OVER_R_K_PER_M * (h_m - hb) / tb)
    return t, np.where(iso, p_iso, p_grad)


def _geometric_layers(z_m, zb, lb, tb, pb):
    """T_M and p at geometric altitude z_m inside the layer (zb, lb, tb, pb), T_M linear in Z,
    inverse-square gravity. Closed form of  ln(p/pb) = -(g0 r0^2 / R) * I,
    I = int_0^u du' / ((rb + u')^2 (tb + lb u')),  u = z - zb,  rb = r0 + zb:
    I = (lb/D^2) [ln(1 + lb u/tb) - ln(1 + u/rb)] + u / (D rb (rb + u)),  D = tb - lb rb.
    (Valid for lb = 0 too: the first term vanishes.)"""
    u = z_m - zb
    rb = R0_M + zb
    d = tb - lb * rb
    integral = (lb / d**2) * (np.log1p(lb * u / tb) - np.log1p(u / rb)) + u / (d * rb * (rb + u))
    return tb + lb * u, pb * np.exp(-G0_OVER_R_K_PER_M * R0_M**2 * integral)


def _chain_bases():
    """Base T_M and p of every layer, chained exactly from (T0, p0)."""
    n = len(H_BASE_M)
    tbh = np.empty(n)
    pbh = np.empty(n)
    tbh[0], pbh[0] = T0_K, P0_PA
    for i in range(1, n):
        t, p = _geopotential_layers(H_BASE_M[i], H_BASE_M[i - 1], H_GRAD_K_M[i - 1],
                                    tbh[i - 1], pbh[i - 1])
        tbh[i], pbh[i] = t, p
    h90 = R0_M * Z_UPPER_M / (R0_M + Z_UPPER_M)
    m = len(_Z_BASE_M)
    tbz = np.empty(m)
    pbz = np.empty(m)
    tbz[0], pbz[0] = _geopotential_layers(h90, H_BASE_M[-1], H_GRAD_K_M[-1], tbh[-1], pbh[-1])
    for i in range(1, m):
        t, p = _geometric_layers(_Z_BASE_M[i], _Z_BASE_M[i - 1], _Z_GRAD_K_M[i - 1],
                                 tbz[i - 1], pbz[i - 1])
        tbz[i], pbz[i] = t, p
    return tbh, pbh, tbz, pbz


#: temperature (K) and pressure (Pa) at the base of every layer (also read by the design's symbolic
#: atmosphere, nrv_design/ocp_model.py)
H_BASE_T_K, H_BASE_P_PA, _Z_BASE_T_K, _Z_BASE_P_PA = _chain_bases()


def _lower(h_m):
    """Regime below Z = 90 km, by geopotential altitude (last layer extended upward)."""
    i = np.clip(np.searchsorted(H_BASE_M, h_m, side="right") - 1, 0, len(H_BASE_M) - 1)
    return _geopotential_layers(h_m, H_BASE_M[i], H_GRAD_K_M[i], H_BASE_T_K[i], H_BASE_P_PA[i])


def _upper(z_m):
    """Regime above Z = 90 km, by geometric altitude (last layer extended upward)."""
    i = np.clip(np.searchsorted(_Z_BASE_M, z_m, side="right") - 1, 0, len(_Z_BASE_M) - 1)
    return _geometric_layers(z_m, _Z_BASE_M[i], _Z_GRAD_K_M[i], _Z_BASE_T_K[i], _Z_BASE_P_PA[i])


def _check_range(z, lo, hi):
    if z.size == 0:
        return
    if not (z.min() >= lo and z.max() <= hi):   # also catches NaN
        bad = z[~((z >= lo) & (z <= hi))].flat[0]
        raise ValueError(f"altitude {float(bad)!r} m is outside the atmosphere range "
                         f"[{lo:.0f}, {hi:.0f}] m")


def _speed_of_sound(t_k):
    return np.sqrt(GAMMA * R_AIR_J_KGK * t_k)


def _sutherland(t_k):
    return SUTHERLAND_BETA * t_k**1.5 / (t_k + SUTHERLAND_S_K)


def _exact_tp(z):
    """T_M, p for a 1-D float array z (no range check)."""
    t = np.empty_like(z)
    p = np.empty_like(z)
    low = z < Z_UPPER_M
    if low.any():
        zl = z[low]
        t[low], p[low] = _lower(R0_M * zl / (R0_M + zl))
    if not low.all():
        t[~low], p[~low] = _upper(z[~low])
    return t, p


def _shaped(x, shape):
    x = x.reshape(shape)
    return x[()] if x.ndim == 0 else x


def us1962(altitude_m) -> AtmosphereState:
    """Exact 1962 U.S. Standard Atmosphere at geometric altitude ``altitude_m`` (m).

    Any array shape (scalars give numpy scalars). Raises ValueError outside
    [-5 000, 700 000] m. See the module docstring for the model and its sources."""
    z = np.asarray(altitude_m, dtype=float)
    _check_range(z, Z_MIN_M, Z_MAX_M)
    shape = z.shape
    t, p = _exact_tp(z.ravel())
    rho = p / (R_AIR_J_KGK * t)
    return AtmosphereState(_shaped(t, shape), _shaped(p, shape), _shaped(rho, shape),
                           _shaped(_speed_of_sound(t), shape), _shaped(_sutherland(t), shape))


# ---- fast tabulated model ------------------------------------------------------------
_S_UPPER_M = 89_000.0                  # s of Z = 90 km (first whole km above H(90 km))
_Z_SHIFT_M = Z_UPPER_M - _S_UPPER_M     # s = Z - 1000 m above 90 km
_S0_M = -6_000.0                       # first node (below s(-5 km) = -5003.9 m)


def _s_of_z(z):
    return np.where(z < Z_UPPER_M, R0_M * z / (R0_M + z), z - _Z_SHIFT_M)


def _normalise_scale(density_scale):
    """-> (kind, value) with value a float or (alts, factors) float arrays."""
    if isinstance(density_scale, (tuple, list)):
        if len(density_scale) != 2:
            raise ValueError("density_scale profile must be a pair (altitudes_m, factors)")
        alts = np.asarray(density_scale[0], dtype=float)
        facs = np.asarray(density_scale[1], dtype=float)
        if alts.ndim != 1 or facs.shape != alts.shape or alts.size == 0:
            raise ValueError(f"density_scale profile: altitudes {alts.shape} and factors "
                             f"{facs.shape} must be equal-length non-empty 1-D arrays")
        if not np.all(np.isfinite(alts)) or np.any(np.diff(alts) <= 0):
            raise ValueError("density_scale profile: altitudes must be finite and strictly "
                             "increasing")
        if not np.all(np.isfinite(facs)) or np.any(facs <= 0):
            raise ValueError("density_scale profile: factors must be finite and > 0")
        return "profile", (alts, facs)
    try:
        f = float(density_scale)
    except (TypeError, ValueError):
        raise ValueError(f"density_scale {density_scale!r} is neither a number nor a pair "
                         "(altitudes_m, factors)") from None
    if not (math.isfinite(f) and f > 0):
        raise ValueError(f"density_scale {f!r} must be finite and > 0")
    return "constant", f


def _node_grid(top_m: float, step_m: float):
    """The table's nodes up to ``top_m``: (s, below the 90 km join, the geometric altitude Z)."""
    s_top = float(_s_of_z(np.float64(top_m)))
    n = int(math.ceil((s_top - _S0_M) / step_m)) + 2
    s = _S0_M + step_m * np.arange(n)
    low = s < _S_UPPER_M
    z = np.empty(n)
    z[low] = R0_M * s[low] / (R0_M - s[low])
    z[~low] = s[~low] + _Z_SHIFT_M
    return s, low, z


def node_tables(model, top_m: float = 150e3, step_m: float = 1.0):
    """The compiled kernel's atmosphere tables (as :meth:`Atmosphere.kernel_tables`) of any model
    with ``density_sound_viscosity(altitude_m) -> (rho, a, mu)`` arrays, e.g. a closed-form
    atmosphere a validation test writes: the model evaluated at the nodes of the standard
    table's grid (``step_m`` in s, geopotential below 90 km) and read by the kernel with the same
    linear interpolation (relative error of an exponential profile of scale height H on 1 m
    nodes: (1 m / H)^2 / 8, 3e-9 for H = 6.7 km)."""
    _, _, z = _node_grid(top_m, step_m)
    rho, a, mu = (np.broadcast_to(np.asarray(v, float), z.shape) for v in model.density_sound_viscosity(z))
    return np.ascontiguousarray(np.vstack([rho, a, mu]).T), _S0_M, 1.0 / step_m, float(top_m), Z_MIN_M


class Atmosphere:
    """Fast tabulated 1962 standard atmosphere (see the module docstring).

    ``density_scale``: float or (altitudes_m, factors); scales density only.
    ``top_m``: highest altitude served (<= 700 km). ``step_m``: node spacing of the table
    in s (geopotential below 90 km), must divide 1000 m."""

    def __init__(self, density_scale: float | tuple = 1.0, top_m: float = 150e3, *,
                 step_m: float = 1.0):
        top_m = float(top_m)
        if not (Z_MIN_M < top_m <= Z_MAX_M):
            raise ValueError(f"top_m {top_m!r} must be in ({Z_MIN_M:.0f}, {Z_MAX_M:.0f}] m")
        step_m = float(step_m)
        per_km = 1000.0 / step_m if step_m > 0 else float("nan")
        if not (step_m > 0 and abs(per_km - round(per_km)) < 1e-9 * per_km):
            raise ValueError(f"step_m {step_m!r} must be > 0 and divide 1000 m exactly")
        kind, scale = _normalise_scale(density_scale)
        self.top_m = top_m
        self.step_m = step_m
        self.density_scale = scale
        self._inv_step = 1.0 / step_m

        s, low, z_nodes = _node_grid(top_m, step_m)
        n = s.size
        t = np.empty(n)
        p = np.empty(n)
        t[low], p[low] = _lower(s[low])          # the gap (H(90 km), 89 km) holds the
        t[~low], p[~low] = _upper(z_nodes[~low])  # isothermal extension of the 79 km layer
        rho = p / (R_AIR_J_KGK * t)
        if kind == "constant":
            rho = rho * scale
        else:
            rho = rho * np.interp(z_nodes, scale[0], scale[1])

        # Separate contiguous 1-D node tables, read with ndarray.take at idx and idx + 1
        # (fastest of the layouts tried: interleaved rows and stored differences were slower).
        self._t = t
        self._p = p
        self._rho = rho
        self._a = _speed_of_sound(t)
        self._mu = _sutherland(t)

        params = {
            "model": MODEL_NAME,
            "model_version": MODEL_VERSION,
            "constants": {"g0": G0_MPS2, "r0": R0_M, "R*": R_STAR_J_KMOLK, "M0": M0_KG_KMOL,
                          "gamma": GAMMA,
                          "T0": T0_K, "p0": P0_PA, "beta_s": SUTHERLAND_BETA,
                          "S": SUTHERLAND_S_K},
            "layers_H": [H_BASE_M.tolist(), H_GRAD_K_M.tolist()],
            "layers_Z": [_Z_BASE_M.tolist(), _Z_GRAD_K_M.tolist()],
            "density_scale": (scale if kind == "constant"
                              else [scale[0].tolist(), scale[1].tolist()]),
            "top_m": top_m,
            "step_m": step_m,
        }
        self.parameters = params
        self.fingerprint = hashlib.sha256(
            json.dumps(params, sort_keys=True, separators=(",", ":")).encode()).hexdigest()

    def kernel_tables(self):
        """(the nodes (nodes, 3): a row per node, columns rho/a/mu; s0_m, 1/step, top_m, z_min_m) for
        the compiled kernel. A row per node: one lookup reads two neighbouring rows, 48 bytes (one or
        two cache lines) instead of a pair from each of three 1.2 MB rows (three to six lines),
        measured in docs/kernel.md."""
        kt = getattr(self, "_kernel", None)
        if kt is None:
            kt = (np.ascontiguousarray(np.vstack([self._rho, self._a, self._mu]).T), _S0_M, self._inv_step,
                  self.top_m, Z_MIN_M)
            self._kernel = kt
        return kt

    def __repr__(self):
        return (f"Atmosphere(density_scale={self.parameters['density_scale']!r}, "
                f"top_m={self.top_m!r}, step_m={self.step_m!r})")

    def _locate(self, altitude_m):
        z = np.asarray(altitude_m, dtype=float)
        if z.size == 0:
            return np.zeros(z.shape, np.intp), np.zeros(z.shape)
        zmin, zmax = z.min(), z.max()
        if not (zmin >= Z_MIN_M and zmax <= self.top_m):
            _check_range(z, Z_MIN_M, self.top_m)
        if zmax < Z_UPPER_M and z.ndim:
            x = z + R0_M
            np.divide(z, x, out=x)
            x *= R0_M * self._inv_step
            x -= _S0_M * self._inv_step
        else:
            x = (_s_of_z(z) - _S0_M) * self._inv_step
        idx = x.astype(np.intp)         # x > 0: truncation is floor
        return idx, x - idx

    @staticmethod
    def _lerp(table, idx, idx1, frac):
        lo = table.take(idx)
        v = table.take(idx1)
        v -= lo
        v *= frac
        v += lo
        return v

    def density_sound_viscosity(self, altitude_m):
        """(density_kg_m3, speed_of_sound_mps, viscosity_pa_s): the cheapest path."""
        idx, frac = self._locate(altitude_m)
        idx1 = idx + 1
        return (self._lerp(self._rho, idx, idx1, frac),
                self._lerp(self._a, idx, idx1, frac),
                self._lerp(self._mu, idx, idx1, frac))

    def __call__(self, altitude_m) -> AtmosphereState:
        idx, frac = self._locate(altitude_m)
        idx1 = idx + 1
        return AtmosphereState(*(self._lerp(tab, idx, idx1, frac)
                                 for tab in (self._t, self._p, self._rho, self._a, self._mu)))


@functools.lru_cache(maxsize=8)
def standard(density_scale: float = 1.0) -> Atmosphere:
    """A shared Atmosphere with a constant density scale (the tables take ~70 ms to build;
    Atmosphere objects never change once built)."""
    return Atmosphere(density_scale)
