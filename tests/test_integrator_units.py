"""The integrator's units (nrv_sim.kernel, issue 9 item 3) checked one by one against results
nobody here wrote: the Dormand-Prince 5(4) tableau against scipy's RK45 and the order conditions,
the continuous extension at the step's ends, the step-size controller's limits, the canopy
filling law against its closed form, and the staging's canopy schedule against Knacke's fill time."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate._ivp.rk import RK45

from nrv_sim import kernel as K
from nrv_sim.config import load_mission
from nrv_sim.kernel import tableau as T
from nrv_sim.kernel.parachute import canopy_drag_area
from nrv_sim.staging import CANOPY_EVENTS, Stages


def test_the_tableau_is_scipys_rk45():
    s = RK45
    assert np.array_equal(T.TABLEAU_C[:6], s.C)
    assert np.allclose(T.TABLEAU_A[:6, :5], s.A, rtol=0, atol=1e-15)
    assert np.allclose(T.TABLEAU_B[:6], s.B, rtol=0, atol=1e-15)
    # scipy's E is the error of the 4th-order solution (b* - b); ours is b - b*
    assert np.allclose(T.TABLEAU_E, -s.E, rtol=0, atol=1e-15)
    assert np.allclose(T.DENSE_P, s.P, rtol=0, atol=1e-15)
    assert (s.order, s.error_estimator_order) == (5, 4)


def test_order_conditions_and_first_same_as_last():
    c, A, b = T.TABLEAU_C, T.TABLEAU_A, T.TABLEAU_B
    assert np.allclose(A.sum(axis=1), c, atol=1e-15)              # row sums = nodes
    assert np.array_equal(A[6, :6], b[:6]) and c[6] == 1.0          # FSAL: stage 7 = the solution
    bstar = b - T.TABLEAU_E
    for k in range(1, 6):                                            # bushy-tree conditions
        assert math.isclose(b @ c ** (k - 1), 1.0 / k, abs_tol=1e-14), k
    for k in range(1, 5):
        assert math.isclose(bstar @ c ** (k - 1), 1.0 / k, abs_tol=1e-14), k
    assert not math.isclose(bstar @ c ** 4, 0.2, abs_tol=1e-6)      # the embedded one is 4th order only
    assert math.isclose(b @ (A[:, :6] @ c[:6]), 1 / 6, abs_tol=1e-14)
    assert math.isclose(b @ (c * (A[:, :6] @ c[:6])), 1 / 8, abs_tol=1e-14)


def test_the_continuous_extension_ends_on_the_step():
    rng = np.random.default_rng(0)
    k = rng.normal(size=(7, 4))
    k[6] = k[0]                      # stage 7 does not enter the interpolant's value at x = 1 ...
    y0, hh = rng.normal(size=4), 0.37
    yq = np.empty(4)
    T.dense(y0, hh, k, 0.0, yq)
    assert np.array_equal(yq, y0)
    T.dense(y0, hh, k, 1.0, yq)
    y1 = y0 + hh * (T.TABLEAU_B @ k)  # ... which is the 5th-order solution
    assert np.allclose(yq, y1, rtol=0, atol=1e-14)
    # against scipy's own dense output formula, at an inner point
    x = 0.3
    Q = k.T @ T.DENSE_P
    ref = y0 + hh * (Q @ (x ** np.arange(1, 5)))
    T.dense(y0, hh, k, x, yq)
    assert np.allclose(yq, ref, rtol=0, atol=1e-14)


def test_the_step_size_controller():
    atol = (1e-6, 1e-8, 1e-10, 1e-2)
    y = np.array([30000.0, 2000.0, -0.4, 1e5])
    err = np.array([1e-6, 0.0, 0.0, 0.0])
    sc0 = atol[0] + 1e-8 * 30000.0
    assert math.isclose(T.error_norm(err, y, y, atol, 1e-8), math.sqrt((1e-6 / sc0) ** 2 / 4), rel_tol=1e-15)
    assert T.step_factor(0.0, True) == T.MAX_FACTOR            # growth capped at 5x
    assert T.step_factor(1e-12, True) == T.MAX_FACTOR
    assert T.step_factor(1e12, False) == T.MIN_FACTOR          # shrink floored at 0.2
    assert T.step_factor(1.0 - 1e-9, True) == pytest.approx(0.9, rel=1e-8)
    for en in (1.0001, 1.5, 3.0):
        f = T.step_factor(en, False)
        assert f <= T.SAFETY and f == pytest.approx(max(0.9 * en ** -0.2, 0.2))


def test_canopy_filling_law_closed_form():
    m = load_mission()
    c = np.zeros(K.N_CONST)
    d, mn = m.chute.drogue, m.chute.main
    c[K.C_CDS_D], c[K.C_J_D], c[K.C_CDS_M], c[K.C_J_M] = d.drag_area_m2, d.growth_exponent, mn.drag_area_m2, mn.growth_exponent
    t_dls, t_dfill, t_mls, t_mfill = 100.0, 0.8, 112.0, 2.5
    lp = [0.0] * 13
    lp[K.L_TDLS], lp[K.L_TDFILL], lp[K.L_TMLS], lp[K.L_TMFILL] = t_dls, t_dfill, t_mls, t_mfill
    lp = tuple(float(v) for v in lp)
    assert canopy_drag_area(99.999, lp, c) == 0.0
    for t in (100.0, 100.2, 100.8, 105.0):
        want = d.drag_area_m2 * min((t - t_dls) / t_dfill, 1.0) ** d.growth_exponent
        assert canopy_drag_area(t, lp, c) == pytest.approx(want, rel=1e-15, abs=0)
    for t in (112.0, 113.0, 114.5, 200.0):
        want = mn.drag_area_m2 * min((t - t_mls) / t_mfill, 1.0) ** mn.growth_exponent
        assert canopy_drag_area(t, lp, c) == pytest.approx(want, rel=1e-15, abs=0)


def test_staging_jettison_and_canopy_schedule():
    m = load_mission()
    st = Stages(m, 3, [1.0, 1.1, 0.9])
    lanes = np.array([0, 2])
    assert st.can_jettison(lanes).all()
    st.jettison(lanes)
    assert list(st.phase) == [1, 0, 1]
    assert st.mass[0] == m.vehicle.nose.mass_kg and st.mass[2] == pytest.approx(0.9 * m.vehicle.nose.mass_kg)
    assert st.mass[1] == pytest.approx(1.1 * m.vehicle.full.mass_kg) and st.area[1] == m.vehicle.full.reference_area_m2
    st.chute_command(lanes, np.array([50.0, 60.0]))
    assert list(st.phase) == [2, 0, 2]
    dl = m.chute.drogue.lag_s
    assert st.sched["drogue_line_stretch"][[0, 2]].tolist() == [50.0 + dl, 60.0 + dl]
    tn = st.next_time_s(np.full(3, 1e9))
    assert tn.tolist() == [50.0 + dl, 1e9, 60.0 + dl]
    # line stretch at 150 m/s: Knacke's fill time n D0 / V, full open after it, the step limit
    t = np.array([50.0 + dl])
    j = st.due("drogue_line_stretch", np.array([0]), t, 1e-12)
    assert j.tolist() == [0] and st.sched["drogue_line_stretch"][0] == np.inf
    st.canopy_event("drogue_line_stretch", j, t, np.array([150.0]))
    t_fill = m.chute.drogue.fill_constant * m.chute.drogue.nominal_diameter_m / 150.0
    assert st.t_dfill[0] == t_fill and st.sched["drogue_full_open"][0] == t[0] + t_fill
    assert st.fill_step[0] == t_fill / 50.0
    st.canopy_event("drogue_full_open", j, t + t_fill, np.array([140.0]))
    assert st.fill_step[0] == np.inf
    assert st.sched["main_line_stretch"][0] == t[0] + t_fill + m.chute.main.lag_s
    st.canopy_event("main_line_stretch", j, np.array([80.0]), np.array([60.0]))
    assert st.phase[0] == 3
    assert st.t_mfill[0] == m.chute.main.fill_constant * m.chute.main.nominal_diameter_m / 60.0
    assert CANOPY_EVENTS == tuple(st.sched)
    with pytest.raises(ValueError, match="canopy event"):
        st.canopy_event("reefing", j, t, np.array([1.0]))


def test_every_unit_is_compiled_and_in_the_fingerprint():
    names = {d.__module__.rsplit(".", 1)[1] for d in K.dispatchers()}
    assert names == {"tableau", "tables", "rules", "parachute", "physics", "step", "events", "outputs", "staging", "lane"}
    assert len(K.sources_fingerprint()) == 64


def test_kink_strength_of_the_aero_rows():
    """Row 4 of the kernel's aero table: how far the bounds leave the straight continuation of
    the segment before a row over one row spacing, relative to their value (the largest of the
    three columns; the bounds are held beyond the ends)."""
    from nrv_sim.aero import AeroTable
    x = np.array([1.0, 2.0, 3.0, 4.0])
    line = 0.1 + 0.01 * x
    kt = AeroTable("t", "mach", x, line, line, line).kernel_table
    assert kt.shape == (5, 4)
    assert np.array_equal(kt[:4], np.vstack([x, line, line, line]))
    assert kt[4, 1] == pytest.approx(0.0, abs=1e-15) and kt[4, 2] == pytest.approx(0.0, abs=1e-15)
    assert kt[4, 0] == pytest.approx(0.01 / 0.11) and kt[4, 3] == pytest.approx(0.01 / 0.14)   # the holds
    bent = line.copy()
    bent[2:] += 0.02 * (x[2:] - 2.0)                 # the slope grows by 0.02 at x = 2 (row 1)
    kb = AeroTable("t", "mach", x, line, bent, line).kernel_table
    # row 1: slope 0.01 -> 0.03 over a spacing of 1, relative to 0.12 (the nominal column's)
    assert kb[4, 1] == pytest.approx(0.02 / 0.12)
    assert kb[4, 2] == pytest.approx(0.0, abs=1e-15)


def test_kink_times_predicts_the_next_strong_row():
    """kink_times: the time until the Mach number (nose section) reaches its next rows, linear in
    its rate now; rows weaker than the threshold are skipped; a state moving away from every row,
    or a threshold above every row, gives inf."""
    from nrv_sim.batch import Flight
    from nrv_sim.kernel.tables import kink_times
    m = load_mission()
    fl = Flight(m, 1)
    c, atm, af, an = fl._kconst.copy(), fl._katm, fl._kaero[0], fl._kaero[1]
    h, V, dh, dV = 8000.0, 3000.0, -1500.0, -400.0            # decelerating: Mach falls
    c[K.C_KINK_STEPS] = 0.0
    d1, d2 = kink_times(h, V, dh, dV, True, 1.0, c, atm, af, an)
    assert 0.0 < d1 < d2 < np.inf
    # the Mach number after d1 on the linear prediction is the next row below it
    rows = an[0]

    def mach_at(dt):
        dy, aux = fl.rhs(np.array([0.0]), np.array([[h + dh * dt], [V + dV * dt], [-0.5], [0.0]]), np.array([0]))
        return aux["mach"][0]

    m0 = mach_at(0.0)
    below = rows[rows < m0]
    assert mach_at(d1) == pytest.approx(below[-1], rel=2e-3)
    assert mach_at(d2) == pytest.approx(below[-2], rel=4e-3)
    # only strong rows: the first row below m0 whose strength reaches the threshold
    kmin = float(np.median(an[4]))
    c[K.C_KINK_STEPS] = kmin
    s1, _ = kink_times(h, V, dh, dV, True, 1.0, c, atm, af, an)
    strong = rows[(rows < m0) & (an[4] >= kmin)]
    assert mach_at(s1) == pytest.approx(strong[-1], rel=5e-3) and s1 >= d1
    c[K.C_KINK_STEPS] = 1e9
    assert kink_times(h, V, dh, dV, True, 1.0, c, atm, af, an) == (np.inf, np.inf)
    c[K.C_KINK_STEPS] = 0.0
    assert kink_times(h, V, 0.0, 0.0, True, 1.0, c, atm, af, an) == (np.inf, np.inf)
