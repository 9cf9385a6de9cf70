"""Flight physics validated against results nobody here wrote (issue 3).

- Allen & Eggers (NACA TR-1381) closed form: exponential atmosphere, constant C_A, no gravity.
- The paper's reported q at chute deployment for its four C_A histories (calibration held).
- An independent integration with scipy's solve_ivp (DOP853, rtol 1e-10).
- Convergence, physical sanity, exact events, vectorised == scalar.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from nrv_sim import units as u
from nrv_sim.aero import AeroTable
from nrv_sim.batch import Flight
from nrv_sim.paper import PAPER_CASES, PAPER_DEPLOY_ALTITUDE_FT, fly_paper_cases
from nrv_sim.config import load_mission
from nrv_sim.flight import fly, make_timer
from nrv_sim.history import BoundSelect, PiecewiseFraction, Sin2Poly, Tabulated
from nrv_sim.reference import reference_deployment


@pytest.fixture(scope="module")
def mission():
    return load_mission()


# ------------------------------------------------------------------ Allen & Eggers
class ExpAtmosphere:
    """rho = rho0 exp(-h/H) with Allen & Eggers' constants; a and mu constant."""
    parameters = {"model": "exponential (Allen & Eggers)"}

    def __init__(self, rho0=0.0034 * u.SLUG_FT3_KG_M3, H=u.ft_to_m(22000.0)):
        self.rho0, self.H = rho0, H

    def density_sound_viscosity(self, h):
        h = np.asarray(h, float)
        return self.rho0 * np.exp(-h / self.H), np.full(h.shape, 300.0), np.full(h.shape, 1.5e-5)


def _constant_tables(mission, ca):
    x = np.array([1e-6, 10.0])
    c = np.full(2, ca)
    full = AeroTable("const", "m_over_sqrt_re_per_ft", x, c, c, c)
    nose = AeroTable("const", "mach", np.array([0.0, 100.0]), c, c, c)
    from dataclasses import replace
    return replace(mission, aero_full=full, aero_nose=nose)


@pytest.mark.parametrize("ca, gamma_deg", [(0.10, 27.5), (0.07, 20.0), (0.15, 40.0)])
def test_allen_eggers_closed_form(mission, ca, gamma_deg):
    m = _constant_tables(mission, ca)
    atm = ExpAtmosphere()
    fl = Flight(m, 1, gamma0_rad=-u.deg_to_rad(gamma_deg), atmosphere=atm, gravity_mps2=0.0,
                record=True, rtol=1e-10).run()
    tr = fl.trajectory(0)
    veh = m.vehicle.full
    sg = math.sin(u.deg_to_rad(gamma_deg))
    B = atm.rho0 * atm.H * ca * veh.reference_area_m2 / (2 * veh.mass_kg * sg)
    VE, hE = m.initial.velocity_mps, m.initial.altitude_m
    h, V = tr["altitude_m"], tr["velocity_mps"]
    V_cf = VE * np.exp(-B * (np.exp(-h / atm.H) - np.exp(-hE / atm.H)))
    assert np.max(np.abs(V / V_cf - 1)) < 5e-3
    assert np.max(np.abs(V / V_cf - 1)) < 1e-6          # in fact exact to the integrator tolerance
    # gamma stays constant without gravity
    assert np.allclose(tr["flight_path_angle_rad"], -u.deg_to_rad(gamma_deg), atol=1e-12)
    # peak deceleration: a_max = V_E^2 sin(gamma) / (2 e H) x exp(2 x_E), x_E = B exp(-h_E/H)
    xE = B * math.exp(-hE / atm.H)
    a_max = VE**2 * sg / (2 * math.e * atm.H) * math.exp(2 * xE)
    a_peak = fl.ev_state["peak_q"]["ax_g"][0] * u.G0_MPS2
    assert abs(a_peak / a_max - 1) < 5e-3
    assert abs(a_peak / a_max - 1) < 1e-5
    h_star = atm.H * math.log(2 * B)
    assert abs(fl.ev_state["peak_q"]["altitude_m"][0] - h_star) < 1.0
    # the velocity at the peak is V_E exp(-1/2 + x_E)
    assert abs(fl.ev_state["peak_q"]["velocity_mps"][0] / (VE * math.exp(-0.5 + xE)) - 1) < 1e-6


# ------------------------------------------------------------------ paper calibration
def test_paper_cases_reproduced(mission):
    q, h, fl = fly_paper_cases(mission, rtol=1e-10)
    for (before, after, q_paper, tol), qi in zip(PAPER_CASES, q):
        got = u.pa_to_psf(qi)
        assert abs(got / q_paper - 1) <= tol, f"C_A {before}/{after}: {got:.0f} psf vs paper {q_paper:.0f}"
    for i in (2, 3):     # the two extremal cases deploy at about 6000 ft
        assert abs(u.m_to_ft(h[i]) - PAPER_DEPLOY_ALTITUDE_FT) <= 1000.0
    # the paper's t_sep = 2.5 s sits on the "separation after peak q" bound: arming -> peak q ~ 2.5 s
    dt = fl.t_s("peak_q") - fl.t_s("armed")
    assert np.all((dt > 1.8) & (dt < 2.5))
    # separation comes after peak q in every case
    assert np.all(fl.t_s("separation") > fl.t_s("peak_q"))


def test_paper_structure_between(mission):
    """All-min and all-max flights land between the two switching extremes (paper)."""
    q, _, _ = fly_paper_cases(mission)
    q_minmin, q_maxmax, q_maxmin, q_minmax = q
    assert q_minmax < q_maxmax < q_minmin < q_maxmin


# ------------------------------------------------------------------ independent integrator
@pytest.mark.parametrize("before, after", [("nominal", "nominal"), ("max", "min"), ("min", "max")])
def test_against_solve_ivp_dop853(mission, before, after):
    ref = reference_deployment(mission, ca_before=before, ca_after=after, rtol=1e-10)
    r = fly(mission, ca_before=before, ca_after=after, stop="chute", record=False)
    fl = r.flight
    assert abs(u.pa_to_psf(fl.ev_state["chute_deploy"]["q_pa"][0] - ref["q_pa"])) < 0.1
    assert abs(fl.ev_t["armed"][0] - ref["t_arm_s"]) < 1e-6
    assert abs(fl.ev_t["chute_deploy"][0] - ref["t_chute_s"]) < 1e-6
    assert np.allclose(fl.y[:3, 0], ref["state"][:3], rtol=1e-6)


def test_convergence_tolerance(mission):
    q = []
    for rtol in (1e-9, 1e-10):
        r = fly(mission, ca_before="max", ca_after="min", stop="chute", record=False, rtol=rtol)
        q.append(r.flight.ev_state["chute_deploy"]["q_pa"][0])
    assert abs(q[0] / q[1] - 1) < 1e-4


# ------------------------------------------------------------------ events
def test_events_exact(mission):
    r = fly(mission, ca_before="max", ca_after="min")
    fl = r.flight
    thr = mission.timer.threshold_g
    t_arm = fl.ev_t["armed"][0]
    # the g-switch crossing is located on the trajectory: A_x equals the threshold there
    assert abs(fl.ev_state["armed"]["ax_g"][0] - thr) < 1e-6
    assert fl.ev_t["separation"][0] - t_arm == pytest.approx(mission.timer.t_sep_s, abs=1e-12)
    assert fl.ev_t["chute_deploy"][0] - fl.ev_t["separation"][0] == pytest.approx(mission.timer.t_cd_s, abs=1e-12)
    # A_x just before the arming instant is below the threshold (rising crossing, first one)
    tr = r.trajectory()
    before = tr["t_s"] < t_arm - 1e-9
    assert np.all(tr["ax_g"][before] < thr)
    # touchdown exactly on the ground
    assert abs(fl.ev_state["touchdown"]["altitude_m"][0] - mission.criteria.ground_altitude_m) < 1e-6
    # peak q is a true maximum: q at neighbouring recorded points is lower
    qpk = fl.ev_state["peak_q"]["q_pa"][0]
    assert np.all(tr["q_pa"][tr["t_s"] < fl.ev_t["separation"][0]] <= qpk * (1 + 1e-9))
    # canopy sequence
    ch = mission.chute
    t_ls = fl.ev_t["drogue_line_stretch"][0]
    assert t_ls - fl.ev_t["chute_deploy"][0] == pytest.approx(ch.drogue.lag_s, abs=1e-12)
    v_ls = fl.ev_state["drogue_line_stretch"]["velocity_mps"][0]
    assert fl.ev_t["drogue_full_open"][0] - t_ls == pytest.approx(ch.drogue.fill_constant * ch.drogue.nominal_diameter_m / v_ls, rel=1e-12)
    assert fl.ev_t["main_line_stretch"][0] - fl.ev_t["drogue_full_open"][0] == pytest.approx(ch.main.lag_s, abs=1e-12)
    names = [e["name"] for e in r.summary["events"]]
    assert names == ["start", "armed", "peak_q", "separation", "chute_deploy", "drogue_line_stretch",
                     "drogue_full_open", "main_line_stretch", "main_full_open", "touchdown"]


def test_physical_sanity(mission):
    r = fly(mission, ca_before="nominal", ca_after="nominal")
    tr = r.trajectory()
    g = mission.criteria.ground_altitude_m
    assert tr["altitude_m"].min() >= g - 1e-6
    # specific mechanical energy never increases (drag only removes energy)
    e = 0.5 * tr["velocity_mps"] ** 2 + u.G0_MPS2 * tr["altitude_m"]
    assert np.all(np.diff(e) <= 1e-9 * e[:-1])
    # the state is continuous across the jettison; mass and area switch there
    fl = r.flight
    t_sep = fl.ev_t["separation"][0]
    at = np.nonzero(np.abs(tr["t_s"] - t_sep) < 1e-12)[0]
    assert at.size >= 2
    rows = {int(tr["phase"][i]): i for i in at}
    i0, i1 = rows[0], rows[1]
    for k in ("altitude_m", "velocity_mps", "flight_path_angle_rad", "downrange_m", "q_pa"):
        assert tr[k][i0] == tr[k][i1]
    assert tr["ax_g"][i1] != tr["ax_g"][i0]     # C_A, S and m change, A_x jumps
    assert r.summary["criteria"]["all_pass"] is True
    assert r.summary["touchdown"]["speed_fps"] < 35


def test_vectorised_lanes_equal_single_flights(mission):
    gam = np.radians([-26.0, -27.55, -29.0])
    codes_b, codes_a = ["max", "nominal", "min"], ["min", "nominal", "max"]
    n = 3
    fl = Flight(mission, n, timer=make_timer(mission, n, t_sep_s=[2.5, 2.0, 3.0], t_cd_s=[8.14, 7.0, 9.0]),
                history=BoundSelect(codes_b, codes_a), gamma0_rad=gam, stop="chute").run()
    for i in range(n):
        r = fly(mission, ca_before=codes_b[i], ca_after=codes_a[i], gamma0_deg=math.degrees(gam[i]),
                t_sep_s=[2.5, 2.0, 3.0][i], t_cd_s=[8.14, 7.0, 9.0][i], stop="chute", record=False)
        assert r.flight.ev_state["chute_deploy"]["q_pa"][0] == pytest.approx(fl.ev_state["chute_deploy"]["q_pa"][i], rel=1e-12)
        assert r.flight.ev_t["armed"][0] == pytest.approx(fl.ev_t["armed"][i], abs=1e-12)


def test_histories_agree(mission):
    """The paper's Table 2 sin^2 coefficients, a tabulated fraction and the bound switch agree."""
    base = fly(mission, ca_before="max", ca_after="min", stop="chute", record=False).flight.ev_state["chute_deploy"]["q_pa"][0]
    s2 = fly(mission, history=Sin2Poly([[math.pi / 2, 0, 0]], [[0, 0, 0]]), stop="chute", record=False)
    assert s2.flight.ev_state["chute_deploy"]["q_pa"][0] == pytest.approx(base, rel=1e-9)
    allmax = fly(mission, ca_before="max", ca_after="max", stop="chute", record=False).flight.ev_state["chute_deploy"]["q_pa"][0]
    tab = fly(mission, history=Tabulated([0.0, 100.0], [1.0, 1.0], absolute=False), stop="chute", record=False)
    assert tab.flight.ev_state["chute_deploy"]["q_pa"][0] == pytest.approx(allmax, rel=1e-9)
    pw = fly(mission, history=PiecewiseFraction(np.linspace(0, 40, 41), np.ones((1, 40))), stop="chute", record=False)
    assert pw.flight.ev_state["chute_deploy"]["q_pa"][0] == pytest.approx(allmax, rel=1e-6)
    # an absolute tabulated C_A far above the bounds is clipped to C_A_max
    clip = fly(mission, history=Tabulated([0.0, 100.0], [4.0, 4.0]), stop="chute", record=False)
    assert clip.flight.ev_state["chute_deploy"]["q_pa"][0] == pytest.approx(allmax, rel=1e-9)


def test_density_perturbation_moves_deployment(mission):
    q = [fly(mission, density_scale=s, stop="chute", record=False).flight.ev_state["chute_deploy"]["q_pa"][0]
         for s in (0.9, 1.0, 1.1)]
    assert q[0] != q[1] != q[2]
    assert len(set(np.sign(np.diff(q)))) == 1     # monotone in the density scale


def test_no_timer_flies_ballistic(mission):
    fl = Flight(mission, 1).run()          # no timer: no separation, no chute
    assert np.isnan(fl.ev_t["separation"][0]) and np.isnan(fl.ev_t["chute_deploy"][0])
    assert np.isfinite(fl.ev_t["touchdown"][0])
    assert fl.ev_state["touchdown"]["velocity_mps"][0] > 150.0


# ------------------------------------------------------------------ from the paper's 300 kft start
def test_start_at_300_kft_reaches_paper_velocity_at_100_kft(mission):
    """The paper: re-entry starts at 300 kft with 19,080.5 ft/s; integrating the nominal C_A
    down to 100 kft gave the 19,104 ft/s of Table 1 (a six-degree-of-freedom program). Our flat-Earth
    point mass through the 1962 atmosphere (its layers above 81 km included) agrees within 0.5 %."""
    h100 = u.ft_to_m(100000.0)

    def at_100kft(gamma300_deg):
        fl = Flight(mission, 1, altitude0_m=u.ft_to_m(300000.0), velocity0_mps=u.fps_to_mps(19080.5),
                    gamma0_rad=math.radians(gamma300_deg), record=True)
        fl.run(t_until=40.0)
        tr = fl.trajectory(0)
        h = tr["altitude_m"][::-1]
        return (np.interp(h100, h, tr["velocity_mps"][::-1]), math.degrees(np.interp(h100, h, tr["flight_path_angle_rad"][::-1])))

    g_a, g_b = -25.5, -26.0
    f_a, f_b = at_100kft(g_a)[1] + 27.55, at_100kft(g_b)[1] + 27.55
    for _ in range(6):                       # secant on the 300 kft angle
        g_c = g_b - f_b * (g_b - g_a) / (f_b - f_a)
        g_a, f_a, g_b = g_b, f_b, g_c
        V, gam = at_100kft(g_b)
        f_b = gam + 27.55
        if abs(f_b) < 1e-6:
            break
    assert abs(gam + 27.55) < 1e-4
    assert abs(u.mps_to_fps(V) / 19104.0 - 1) < 5e-3


# ------------------------------------------------------------------ timer hardware in the loop
def test_timer_hardware_realism_in_the_loop(mission):
    from nrv_sim.hardware import HardwareModel
    ideal = fly(mission, stop="chute", record=False).flight
    tick = fly(mission, stop="chute", record=False, hardware=HardwareModel(clock_tick_s=1e-3)).flight
    for name in ("separation", "chute_deploy"):
        t = tick.ev_t[name][0]
        assert abs(t * 1000 - round(t * 1000)) < 1e-6          # on a 1 ms tick edge
        assert 0 <= t - ideal.ev_t[name][0] < 2e-3              # at most one tick per timer late
    assert tick.ev_t["armed"][0] == ideal.ev_t["armed"][0]       # the g-switch itself is analog
    sampled = fly(mission, stop="chute", record=False, hardware=HardwareModel(sample_rate_hz=1000.0)).flight
    t = sampled.ev_t["armed"][0]
    assert abs(t * 1000 - round(t * 1000)) < 1e-6 and 0 <= t - ideal.ev_t["armed"][0] < 1e-3
    dwell = fly(mission, stop="chute", record=False, hardware=HardwareModel(dwell_s=0.05)).flight
    assert dwell.ev_t["armed"][0] - ideal.ev_t["armed"][0] == pytest.approx(0.05, abs=1e-9)
    fast = fly(mission, stop="chute", record=False, hardware=HardwareModel(clock_drift_ppm=1000.0)).flight
    dt_sep = fast.ev_t["separation"][0] - fast.ev_t["armed"][0]
    assert dt_sep == pytest.approx(mission.timer.t_sep_s / 1.001, rel=1e-9)   # a fast clock fires early
    noisy = [fly(mission, stop="chute", record=False,
                 hardware=HardwareModel(sample_rate_hz=1000.0, noise_sigma_g=2.0, dwell_s=0.003, seed=s)).flight
             for s in (1, 1, 2)]
    assert noisy[0].ev_t["armed"][0] == noisy[1].ev_t["armed"][0]        # deterministic per seed
    arms = [e for e in noisy[0].timer_events if e.kind == "armed"]
    assert len(arms) == 1                                                 # armed once, latched


def test_outputs_interpolated_do_not_change_the_flight(mission):
    """Output instants from the continuous extension leave the step sequence alone: the events are
    bit-identical with and without outputs, and the states agree with outputs made time events."""
    def run(**kw):
        rows = []
        fl = Flight(mission, 1, timer=make_timer(mission, 1), stop="chute",
                    on_output=lambda lanes, t, aux: rows.append((t[0], aux["altitude_m"][0], aux["velocity_mps"][0], aux["q_pa"][0])),
                    **kw).run()
        return fl, np.array(rows)
    bare, _ = run()
    interp, a = run(output_dt_s=0.01, output_interpolate=True)
    exact, b = run(output_dt_s=0.01, output_interpolate=False)
    for name in ("armed", "separation", "chute_deploy", "peak_q"):
        assert interp.ev_t[name][0] == bare.ev_t[name][0]
    assert interp.ev_state["chute_deploy"]["q_pa"][0] == bare.ev_state["chute_deploy"]["q_pa"][0]
    assert a.shape == b.shape and a.shape[0] > 1500
    assert np.all(np.diff(a[:, 0]) > 0)
    assert np.allclose(a[:, 0], np.round(a[:, 0] / 0.01) * 0.01, atol=1e-12, rtol=0)   # on the 10 ms grid
    assert np.allclose(a[:, 1:], b[:, 1:], rtol=2e-6, atol=1e-3)


def test_gswitch_sees_jumps_and_grazes(mission):
    """The g-switch arms (a) when a C_A jump takes A_x through the level at a breakpoint, and
    (b) when A_x only grazes the level inside one integrator step."""
    ref = fly(mission, ca_before="min", ca_after="min", stop="separation", record=False).flight
    t_arm_min = ref.ev_t["armed"][0]
    # (a) C_A_min until t_b, C_A_max after: at t_b A_x jumps by C_max/C_min > 35/A_x(t_b)
    t_b = t_arm_min - 0.3
    edges = np.array([0.0, t_b, 100.0])
    fl = Flight(mission, 1, timer=make_timer(mission, 1), history=PiecewiseFraction(edges, [[0.0, 1.0]]),
                stop="separation").run()
    assert fl.ev_t["armed"][0] == pytest.approx(t_b, abs=1e-9)
    assert fl.ev_state["armed"]["ax_g"][0] >= mission.timer.threshold_g
    # (b) a threshold between the largest A_x at the integrator's step ends and the true peak
    # (found on a 0.1 ms grid of the continuous extension): A_x crosses it up and down inside
    # one step; the step-end signs alone miss it
    dense = []
    steps = Flight(mission, 1, stop="separation", t_max_s=12.0, output_dt_s=1e-4, output_interpolate=True,
                   on_output=lambda lanes, t, aux: dense.append(aux["ax_g"][0])).run()
    at_steps, true_peak = float(steps.max_ax[0][0]), max(dense)
    assert true_peak > at_steps + 1e-5
    level = 0.5 * (at_steps + true_peak)
    for band, arms in ((Flight.GRAZE_BAND_G, True), (0.0, False)):
        fl = Flight(mission, 1, timer=make_timer(mission, 1, threshold_g=level), stop="separation", t_max_s=12.0)
        fl.GRAZE_BAND_G = band
        fl.run()
        assert np.isfinite(fl.ev_t["armed"][0]) == arms
        if arms:
            assert abs(fl.ev_state["armed"]["ax_g"][0] - level) < 1e-6


def test_buildup_reproduces_the_shipped_tables_and_leaves_them(tmp_path, capsys):
    """``python -m nrv_sim.tools.buildup`` on the shipped tables: the rebuild agrees with them to
    the fixed point's tolerance, so the command leaves them byte for byte (their hashes are the
    mission's data hash, recorded by every design file and bag). Before session 18 it rewrote
    them with their last digits moved (a rebuild in another environment), which changed the data
    hash and made every shipped design file refused. A table that differs, or ``--force``, is
    written, and says so."""
    import hashlib
    import shutil

    from nrv_sim.aero_buildup import DATA_DIR
    from nrv_sim.tools import buildup

    names = ("aero_full_vehicle.csv", "aero_nose.csv")
    for n in names:
        shutil.copy(DATA_DIR / n, tmp_path / n)
    sha = {n: hashlib.sha256((tmp_path / n).read_bytes()).hexdigest() for n in names}
    assert buildup.main(["--out-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("reproduced:") and "tolerance 1e-06" in out
    d = float(out.split("rebuild to ")[1].split()[0])
    assert 0 < d <= buildup.REPRODUCE_RTOL
    assert {n: hashlib.sha256((tmp_path / n).read_bytes()).hexdigest() for n in names} == sha
    # a C_A value moved by 1e-4 (relative): not the build-up's table, so rewritten
    lines = (tmp_path / names[1]).read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if line and line[0].isdigit())
    row = lines[k].split(",")
    row[2] = f"{float(row[2]) * (1 + 1e-4):.8g}"
    lines[k] = ",".join(row)
    (tmp_path / names[1]).write_text("\n".join(lines) + "\n")
    assert buildup.main(["--out-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("wrote") and "differed from it by up to 1.0e-04" in out
    assert (tmp_path / names[1]).read_text().splitlines()[k] != lines[k]        # the moved value rebuilt
    # reproduced now (the rebuild's own text), and --force writes it again
    assert buildup.main(["--out-dir", str(tmp_path)]) == 0
    assert capsys.readouterr().out.startswith("reproduced:")
    assert buildup.main(["--out-dir", str(tmp_path), "--force"]) == 0
    assert capsys.readouterr().out.startswith("wrote")
    # an empty folder: written
    empty = tmp_path / "empty"
    empty.mkdir()
    assert buildup.main(["--out-dir", str(empty)]) == 0
    assert capsys.readouterr().out.startswith("wrote") and all((empty / n).exists() for n in names)
