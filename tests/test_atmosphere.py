"""Tests of nrv_sim.atmosphere against values written outside this project.

Reference values:
* US 1976 / ICAO 1993 table (geometric altitude), docs physics-references section 2: the
  same as the 1962 standard below 51 km.
* English-unit standard values (slug/ft^3, ft/s) from the same section.
* COESA 1962 tables above 51 km, as transcribed in public code: poliastro
  (src/poliastro/earth/atmosphere/data/coesa62.dat and the coesa62.py docstring table:
  layer-base T_M, p, rho) and R. Sells, TFAtm62.cpp (density ratios vs geopotential
  altitude, 4 digits).
* ``ambiance`` 1.3.1 (ICAO 1993), an independent implementation, below 51 km.
"""
from decimal import Decimal

import numpy as np
import pytest
from ambiance import Atmosphere as Ambiance
from scipy.integrate import quad

from nrv_sim import atmosphere as atm
from nrv_sim.atmosphere import Atmosphere, AtmosphereState, us1962

SLUG_FT3 = 515.378818      # kg/m^3 per slug/ft^3
FT = 0.3048                # m per ft
R0 = 6_356_766.0           # m, r0 of the standards (geopotential conversion)


def z_of_h(h_m):
    """Geometric altitude of a geopotential altitude."""
    return R0 * h_m / (R0 - h_m)


def assert_printed(value, printed, extra_rel=0.0, what=""):
    """``value`` agrees with the decimal string ``printed`` to its last printed digit
    (half a unit), plus an optional relative slack."""
    d = Decimal(printed)
    tol = 0.5 * 10.0 ** d.as_tuple().exponent + extra_rel * abs(float(d))
    assert abs(float(value) - float(d)) <= tol, f"{what}: {float(value)!r} vs {printed} (tol {tol:.3g})"


# ---------------------------------------------------------------- reference tables
SI_TABLE = [  # Z km, T K, p Pa, rho kg/m^3, a m/s, mu Pa s
    ("0", "288.150", "101325", "1.2250", "340.29", "1.7894e-5"),
    ("10", "223.252", "26500", "0.41351", "299.53", "1.4577e-5"),
    ("20", "216.650", "5529.3", "0.088910", "295.07", "1.4216e-5"),
    ("30", "226.509", "1197.0", "0.018410", "301.71", "1.4753e-5"),
    ("50", "270.650", "79.779", "1.0269e-3", "329.80", "1.7037e-5"),
]


@pytest.mark.parametrize("row", SI_TABLE, ids=[r[0] + "km" for r in SI_TABLE])
@pytest.mark.parametrize("model", ["exact", "table"])
def test_si_reference_table(row, model):
    z_m = float(row[0]) * 1e3
    st = us1962(z_m) if model == "exact" else Atmosphere()(z_m)
    for value, printed, name in zip(st, row[1:], AtmosphereState._fields):
        assert_printed(value, printed, what=f"{name} at {row[0]} km")


@pytest.mark.parametrize("model", ["exact", "table"])
def test_english_reference_values(model):
    f = us1962 if model == "exact" else Atmosphere()
    assert_printed(f(0.0).density_kg_m3 / SLUG_FT3, "2.37689e-3", what="rho SL")
    st = f(6000 * FT)
    assert_printed(st.density_kg_m3 / SLUG_FT3, "1.98685e-3", what="rho 6 kft")
    assert_printed(st.speed_of_sound_mps / FT, "1093.2", what="a 6 kft")
    st = f(100_000 * FT)
    assert_printed(st.density_kg_m3 / SLUG_FT3, "3.31825e-5", what="rho 100 kft")
    assert_printed(st.speed_of_sound_mps / FT, "990.9", what="a 100 kft")


# ---------------------------------------------------------------- 1962 above 51 km
# Molecular-scale temperature at the layer bases (all three transcriptions agree).
T_BASES_H = [(47e3, 270.65), (52e3, 270.65), (61e3, 252.65), (79e3, 180.65)]
T_BASES_Z = [(90e3, 180.65), (100e3, 210.65), (110e3, 260.65), (120e3, 360.65),
             (150e3, 960.65), (160e3, 1110.65), (170e3, 1210.65), (190e3, 1350.65),
             (230e3, 1550.65), (300e3, 1830.65), (400e3, 2160.65), (500e3, 2420.65),
             (600e3, 2590.65), (700e3, 2700.65)]


def test_layer_base_temperatures_1962():
    for h, t in T_BASES_H:
        assert us1962(z_of_h(h)).temperature_k == pytest.approx(t, abs=1e-9), h
    for z, t in T_BASES_Z:
        assert us1962(z).temperature_k == pytest.approx(t, abs=1e-9), z
    # mid-layer gradients: 52-61 km -2.0 K/km, 61-79 km -4.0 K/km (geopotential),
    # 90-100 +3, 120-150 +20 K/km (geometric)
    assert us1962(z_of_h(56e3)).temperature_k == pytest.approx(270.65 - 8.0, abs=1e-9)
    assert us1962(z_of_h(70e3)).temperature_k == pytest.approx(252.65 - 36.0, abs=1e-9)
    assert us1962(95e3).temperature_k == pytest.approx(180.65 + 15.0, abs=1e-9)
    assert us1962(135e3).temperature_k == pytest.approx(360.65 + 300.0, abs=1e-9)


# 1962 tables (poliastro transcription), mbar converted to Pa. Below 90 km the chained
# 1962 table values differ from the exact chain by a few units in their last digit (<= 1e-5);
# from 90 to 150 km this implementation is 4e-5..7e-5 low (documented in the module).
P_1962 = [  # (geometric altitude m, p Pa printed, extra relative slack)
    (z_of_h(52e3), "59.0005", 1e-5), (z_of_h(61e3), "18.2099", 1e-5),
    (z_of_h(79e3), "1.0377", 1e-5),
    (90e3, "0.16438", 1e-4), (100e3, "0.030075", 1e-4), (110e3, "7.3544e-3", 1e-4),
    (120e3, "2.5217e-3", 1e-4), (150e3, "5.0617e-4", 1e-4),
]
RHO_1962 = [
    (z_of_h(47e3), "1.4275e-3", 0.0), (z_of_h(52e3), "7.5943e-4", 0.0),
    (z_of_h(61e3), "2.5109e-4", 0.0), (z_of_h(79e3), "2.001e-5", 0.0),
    (90e3, "3.170e-6", 1e-4), (100e3, "4.974e-7", 1e-4), (110e3, "9.829e-8", 1e-4),
    (120e3, "2.436e-8", 1e-4), (150e3, "1.836e-9", 1e-4),
]


@pytest.mark.parametrize("z, printed, slack", P_1962)
def test_pressure_1962_tables(z, printed, slack):
    assert_printed(us1962(z).pressure_pa, printed, slack, what=f"p at {z:.0f} m")


@pytest.mark.parametrize("z, printed, slack", RHO_1962)
def test_density_1962_tables(z, printed, slack):
    assert_printed(us1962(z).density_kg_m3, printed, slack, what=f"rho at {z:.0f} m")
    assert_printed(Atmosphere()(z).density_kg_m3, printed, slack, what=f"table rho at {z:.0f} m")


# Sells, TFAtm62.cpp: rho / 1.2250 against geopotential altitude (km), 4 digits.
SELLS_RATIO = [(25, "0.03222"), (30, "0.01470"), (40, "0.003144"), (47, "0.001165"),
               (50, "0.0007980"), (52, "0.0006199"), (55, "0.0004323"), (60, "0.0002327"),
               (61, "0.0002050")]


@pytest.mark.parametrize("h_km, printed", SELLS_RATIO)
def test_density_ratio_sells(h_km, printed):
    rho = us1962(z_of_h(h_km * 1e3)).density_kg_m3
    assert_printed(rho / 1.2250, printed, what=f"sigma at H={h_km} km")


def test_1962_is_not_us1976_above_51km():
    """Above 51 km the model must be the 1962 one, which differs from US76 (ambiance)."""
    for z in (z_of_h(60e3), z_of_h(70e3), 79.994e3):
        r62 = us1962(z).density_kg_m3
        r76 = Ambiance(z).density[0]
        assert abs(r62 / r76 - 1) > 0.01, z
    assert us1962(79.994e3).density_kg_m3 / Ambiance(79.994e3).density[0] > 1.07   # ~8 %


# ---------------------------------------------------------------- against ambiance
Z_BELOW_51 = np.linspace(-5000.0, z_of_h(51e3), 20001)


R_ICAO = 287.05287            # ambiance's gas constant (ICAO 1993, M0 = 28.96442)


def test_ambiance_constants_as_assumed():
    from ambiance import CONST
    assert CONST.R == R_ICAO and CONST.r == R0 and CONST.g_0 == atm.G0_MPS2
    assert atm.R_AIR_J_KGK == pytest.approx(8314.32 / 28.9644, rel=1e-15)


def test_agrees_with_ambiance_below_51km():
    st = us1962(Z_BELOW_51)
    am = Ambiance(Z_BELOW_51)
    np.testing.assert_allclose(st.temperature_k, am.temperature, rtol=1e-12)
    np.testing.assert_allclose(st.viscosity_pa_s, am.dynamic_viscosity, rtol=1e-12)
    # a differs only by sqrt(R / R_ICAO) = 1 + 3.5e-7
    np.testing.assert_allclose(st.speed_of_sound_mps,
                               am.speed_of_sound * np.sqrt(atm.R_AIR_J_KGK / R_ICAO), rtol=1e-12)
    # ambiance restarts every layer from the ICAO base pressure rounded to 6 digits (jumps
    # up to 4.1e-6 at 11/20/32/47/51 km) and uses R_ICAO: together <= 7e-6 (measured 6.8e-6).
    np.testing.assert_allclose(st.pressure_pa, am.pressure, rtol=8e-6)
    np.testing.assert_allclose(st.density_kg_m3, am.density, rtol=8e-6)


@pytest.mark.parametrize("hb, ht", [(0.0, 11e3), (11e3, 20e3), (20e3, 32e3), (32e3, 47e3),
                                    (47e3, 51e3)])
def test_same_hydrostatics_as_ambiance_within_layers(hb, ht):
    """Within every layer R * ln(p / p_base) is the same function to ~1e-11: the only
    differences from ambiance are R and the 6-digit rounding of its base pressures."""
    zb = z_of_h(hb) + 1e-6                   # just inside the layer for both models
    z = np.linspace(zb + 1.0, z_of_h(ht) - 1e-3, 2001)
    mine = atm.R_AIR_J_KGK * np.log(us1962(z).pressure_pa / us1962(zb).pressure_pa)
    theirs = R_ICAO * np.log(Ambiance(z).pressure / Ambiance(zb).pressure[0])
    np.testing.assert_allclose(mine, theirs, rtol=1e-10)


def test_hydrostatic_equation_by_quadrature():
    """ln p(Z) - ln p(0) = -int g0 (r0/(r0+z))^2 / (R T(z)) dz, T(z) from the model itself,
    integrated numerically across all layers up to 150 km (checks the closed forms)."""
    breaks = sorted({0.0, *[z_of_h(h) for h in atm.H_BASE_M], *atm._Z_BASE_M[:5]})
    g0, r = atm.G0_MPS2, atm.R_AIR_J_KGK

    def f(z):
        return g0 * (R0 / (R0 + z)) ** 2 / (r * float(us1962(z).temperature_k))

    lnp, z0 = np.log(101325.0), 0.0
    for z1 in breaks[1:] + [150e3]:
        integral, _ = quad(f, z0, z1, epsabs=0.0, epsrel=1e-13, limit=200)
        lnp -= integral
        assert np.exp(lnp) == pytest.approx(us1962(z1).pressure_pa, rel=1e-10), z1
        z0 = z1


# ---------------------------------------------------------------- continuity
BOUNDARIES = ([z_of_h(h) for h in atm.H_BASE_M[1:]] + list(atm._Z_BASE_M)
              + [z_of_h(51e3)])


@pytest.mark.parametrize("zb", BOUNDARIES, ids=[f"{b / 1e3:.3f}km" for b in BOUNDARIES])
def test_continuity_at_layer_boundaries(zb):
    below = us1962(zb - 1e-6)
    above = us1962(zb + 1e-6)
    for name, lo, hi in zip(AtmosphereState._fields, below, above):
        assert hi == pytest.approx(lo, rel=1e-9), name


# ---------------------------------------------------------------- fast table
def _midpoints(atmos, top):
    """Geometric altitudes of all cell midpoints of the table that queries can reach."""
    step = atmos.step_m
    s = atm._S0_M + step * (np.arange(atmos._rho.size - 1) + 0.5)
    h90 = R0 * 90e3 / (R0 + 90e3)
    z = np.where(s < atm._S_UPPER_M, R0 * s / (R0 - s), s + atm._Z_SHIFT_M)
    keep = ((s < h90) | (s >= atm._S_UPPER_M)) & (z >= -5000.0) & (z <= top)
    return z[keep]


@pytest.mark.parametrize("step_m, top_m", [(1.0, 150e3), (2.0, 150e3), (1.0, 700e3)])
def test_table_interpolation_error(step_m, top_m):
    a = Atmosphere(top_m=top_m, step_m=step_m)
    rng = np.random.default_rng(7)
    z = np.concatenate([_midpoints(a, top_m), rng.uniform(-5000.0, top_m, 200_000),
                        np.array(BOUNDARIES + [-5000.0, 0.0, 90e3 - 1e-9, top_m]),
                        np.array(BOUNDARIES) - 0.3, np.array(BOUNDARIES) + 0.3])
    z = z[(z >= -5000.0) & (z <= top_m)]
    exact = us1962(z)
    fast = a(z)
    rel = {n: np.max(np.abs(f / e - 1)) for n, e, f in zip(AtmosphereState._fields, exact, fast)}
    assert rel["density_kg_m3"] < 1e-7, rel
    assert rel["pressure_pa"] < 1e-7, rel
    assert rel["temperature_k"] < 1e-12, rel
    assert rel["speed_of_sound_mps"] < 1e-9, rel
    assert rel["viscosity_pa_s"] < 1e-9, rel
    rho, snd, mu = a.density_sound_viscosity(z)
    np.testing.assert_array_equal(rho, fast.density_kg_m3)
    np.testing.assert_array_equal(snd, fast.speed_of_sound_mps)
    np.testing.assert_array_equal(mu, fast.viscosity_pa_s)


def test_density_scale_constant():
    z = np.linspace(-5000.0, 150e3, 10001)
    base, scaled = Atmosphere()(z), Atmosphere(1.1)(z)
    np.testing.assert_allclose(scaled.density_kg_m3, 1.1 * base.density_kg_m3, rtol=1e-14)
    for name in ("temperature_k", "pressure_pa", "speed_of_sound_mps", "viscosity_pa_s"):
        np.testing.assert_array_equal(getattr(scaled, name), getattr(base, name))


def test_density_scale_profile():
    alts, facs = np.array([0.0, 20e3, 40e3, 100e3]), np.array([1.0, 1.2, 0.9, 1.05])
    a = Atmosphere((alts, facs))
    rng = np.random.default_rng(3)
    z = rng.uniform(-5000.0, 150e3, 100_000)
    want = us1962(z).density_kg_m3 * np.interp(z, alts, facs)
    rel = np.abs(a(z).density_kg_m3 / want - 1)
    near_knot = np.min(np.abs(z[:, None] - alts[None, :]), axis=1) < 2.0
    assert rel[~near_knot].max() < 1e-7
    # within one cell of a knot: chord error <= |slope jump| * step / 4 (documented)
    slopes = np.diff(facs) / np.diff(alts)
    jump = np.max(np.abs(np.diff(np.concatenate([[0.0], slopes, [0.0]]))))
    assert rel.max() < jump * 1.0 / 4 / facs.min() + 1e-7
    # clamped outside the profile; T, a, mu untouched
    st = a(np.array([-4000.0, 140e3]))
    np.testing.assert_allclose(st.density_kg_m3 / us1962(np.array([-4000.0, 140e3])).density_kg_m3,
                               [1.0, 1.05], rtol=1e-7)
    np.testing.assert_array_equal(st.speed_of_sound_mps,
                                  Atmosphere()(np.array([-4000.0, 140e3])).speed_of_sound_mps)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), "x",
                                 ([0.0, 1.0], [1.0]), ([1.0, 0.0], [1.0, 1.0]),
                                 ([0.0, 1.0], [1.0, -1.0]), ([0.0], [1.0], [2.0])])
def test_density_scale_rejected(bad):
    with pytest.raises(ValueError):
        Atmosphere(bad)


def test_bad_table_parameters():
    for kw in ({"top_m": 800e3}, {"top_m": -6000.0}, {"step_m": 0.0}, {"step_m": 3.0},
               {"step_m": -1.0}):
        with pytest.raises(ValueError):
            Atmosphere(**kw)


def test_fingerprint():
    a, b = Atmosphere(), Atmosphere()
    assert a.fingerprint == b.fingerprint
    assert len(a.fingerprint) == 64 and int(a.fingerprint, 16) >= 0
    others = {Atmosphere(1.01).fingerprint, Atmosphere(top_m=120e3).fingerprint,
              Atmosphere(([0.0, 1e4], [1.0, 1.1])).fingerprint,
              Atmosphere(([0.0, 1e4], [1.0, 1.2])).fingerprint,
              Atmosphere(step_m=2.0).fingerprint}
    assert a.fingerprint not in others and len(others) == 5
    assert Atmosphere(1.0).fingerprint == Atmosphere(1).fingerprint


# ---------------------------------------------------------------- shapes and errors
@pytest.mark.parametrize("model", ["exact", "table", "dsv"])
def test_vectorised_shapes(model):
    a = Atmosphere()
    f = {"exact": us1962, "table": a, "dsv": a.density_sound_viscosity}[model]
    z2 = np.linspace(0.0, 30e3, 12).reshape(3, 4)
    out = f(z2)
    assert all(np.shape(v) == (3, 4) for v in out)
    flat = f(z2.ravel())
    for v, w in zip(out, flat):
        np.testing.assert_array_equal(np.asarray(v).ravel(), w)
    scalar = f(1234.5)
    assert all(np.ndim(v) == 0 and isinstance(float(v), float) for v in scalar)
    for v, w in zip(scalar, f(np.array([1234.5]))):
        assert float(v) == w[0]
    assert all(np.shape(v) == (2,) for v in f([100.0, 200.0]))
    assert all(np.shape(v) == (0,) for v in f(np.array([])))


@pytest.mark.parametrize("call, value", [
    (lambda z: us1962(z), -5000.5), (lambda z: us1962(z), 700_001.0),
    (lambda z: Atmosphere()(z), 150_000.5), (lambda z: Atmosphere()(z), -6000.0),
    (lambda z: Atmosphere().density_sound_viscosity(np.array([0.0, 1e3, z])), 2.0e5),
    (lambda z: Atmosphere(top_m=50e3).density_sound_viscosity(z), 50_001.0),
    (lambda z: us1962(np.array([[0.0], [z]])), float("nan")),
])
def test_out_of_range(call, value):
    with pytest.raises(ValueError) as exc:
        call(value)
    msg = str(exc.value)
    assert "\n" not in msg and repr(float(value)) in msg


def test_range_edges_accepted():
    assert np.isfinite(us1962(-5000.0).density_kg_m3)
    assert np.isfinite(us1962(700e3).density_kg_m3)
    assert np.isfinite(Atmosphere()(150e3).density_kg_m3)
    assert np.isfinite(Atmosphere().density_sound_viscosity(-5000.0)[0])


def test_kernel_tables_a_row_per_node():
    """The compiled kernel's node tables: a row per node (columns rho, a, mu), C-contiguous, the
    nodes the Python lookup interpolates; a closed-form model tabulated on the same grid in the
    same layout; the kernel's lookup reads them as the Python lookup does."""
    from nrv_sim.kernel.tables import atm_lookup
    from nrv_sim.kernel.layout import C_ATM_INV_STEP, C_ATM_S0, C_ATM_TOP, C_ATM_ZMIN, C_ATM_FLOOR, N_CONST
    a = Atmosphere()
    tab, s0, inv_step, top, zmin = a.kernel_tables()
    assert tab.ndim == 2 and tab.shape[1] == 3 and tab.flags.c_contiguous
    np.testing.assert_array_equal(tab[:, 0], a._rho)
    np.testing.assert_array_equal(tab[:, 1], a._a)
    np.testing.assert_array_equal(tab[:, 2], a._mu)

    class Exp:
        def density_sound_viscosity(self, z):
            return 1.2 * np.exp(-np.asarray(z) / 7000.0), 300.0, 1.7e-5
    nt = atm.node_tables(Exp())[0]
    assert nt.shape == tab.shape and nt.flags.c_contiguous
    np.testing.assert_allclose(nt[:, 1], 300.0)
    c = np.zeros(N_CONST)
    c[C_ATM_S0], c[C_ATM_INV_STEP], c[C_ATM_TOP], c[C_ATM_ZMIN], c[C_ATM_FLOOR] = s0, inv_step, top, zmin, -4000.0
    for z in (0.0, 1234.5, 30480.0, 86000.0):
        rho, snd, mu = atm_lookup(z, c, tab)
        st = a(z)
        assert rho == pytest.approx(st.density_kg_m3, rel=1e-8)
        assert snd == pytest.approx(st.speed_of_sound_mps, rel=1e-8)
        assert mu == pytest.approx(st.viscosity_pa_s, rel=1e-8)
