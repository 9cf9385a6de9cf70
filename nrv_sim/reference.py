"""Accuracy reference: the same flight to chute deployment with scipy's solve_ivp.

Segment-wise DOP853 integration of the same model (``Flight.rhs`` physics,
n = 1) with the ideal timer: integrate to the g-switch crossing (a solve_ivp
terminal event), then to separation (t_arm + t_sep), switch to the nose
section, then to the chute command (t_sep_event + t_cd). Used by the tests and
by bench/bench_flight.py as the accuracy reference for the batch integrator.
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from .batch import PH_NOSE, Flight
from .history import BoundSelect


def reference_deployment(mission, *, ca_before="nominal", ca_after="nominal", gamma0_rad=None,
                         threshold_g=None, t_sep_s=None, t_cd_s=None, rtol=1e-10, atol=None, method="DOP853"):
    """(t_arm, t_separation, t_chute, state at chute command (h, V, gamma, x), q_pa)."""
    td = mission.timer
    thr = td.threshold_g if threshold_g is None else threshold_g
    tsep = td.t_sep_s if t_sep_s is None else t_sep_s
    tcd = td.t_cd_s if t_cd_s is None else t_cd_s
    fl = Flight(mission, 1, history=BoundSelect(ca_before, ca_after), gamma0_rad=gamma0_rad)
    lane = np.array([0])
    atol = atol if atol is not None else np.array([1e-6, 1e-8, 1e-12, 1e-4])

    def f(t, y):
        return fl.rhs(np.array([t]), y.reshape(4, 1), lane)[0][:, 0]

    def ax(t, y):
        return fl.rhs(np.array([t]), y.reshape(4, 1), lane)[1]["ax_g"][0] - thr
    ax.terminal, ax.direction = True, 1
    y0 = fl.y[:, 0].copy()
    s1 = solve_ivp(f, (0.0, 200.0), y0, method=method, rtol=rtol, atol=atol, events=ax)
    t_arm = float(s1.t_events[0][0])
    y_arm = s1.y_events[0][0]
    t_sep = t_arm + tsep
    s2 = solve_ivp(f, (t_arm, t_sep), y_arm, method=method, rtol=rtol, atol=atol)
    fl.phase[0] = PH_NOSE
    fl.mass[0] = fl.m_nose[0]
    fl.area[0] = fl.s_nose
    t_cd = t_sep + tcd
    s3 = solve_ivp(f, (t_sep, t_cd), s2.y[:, -1], method=method, rtol=rtol, atol=atol)
    y = s3.y[:, -1]
    q = float(fl.rhs(np.array([t_cd]), y.reshape(4, 1), lane)[1]["q_pa"][0])
    nfev = s1.nfev + s2.nfev + s3.nfev
    return {"t_arm_s": t_arm, "t_separation_s": t_sep, "t_chute_s": t_cd, "state": y, "q_pa": q, "nfev": nfev}
