"""State-feedback C_A histories used as adversary starts (and as independent checks) of the OCP.

:class:`RidingHistory` is the reviewer's "riding" history of issue 10: before arming, C_A as high
as the band allows while the axial acceleration stays ``eps_g`` below the g-switch level (the
switch does not close until even C_A_min reaches the level), then the fraction ``f_after_arm`` for
``hold_s`` seconds after arming, then ``f_late`` until separation and ``f_after_sep`` after it.
All per lane (arrays) or scalars.

The rule needs the state (q) and the timer (time of arming), which ``History.ca`` is not given,
so it is flown with :class:`RidingFlight`, a :class:`nrv_sim.batch.Flight` that hands the state
of every right-hand-side evaluation to the history before calling it (no private timer state is
read: the arming time is the flight's own ``ev_t["armed"]`` event record).
"""
from __future__ import annotations

import numpy as np

from nrv_sim import units as u
from nrv_sim.batch import Flight
from nrv_sim.flight import make_timer
from nrv_sim.history import History


class RidingHistory(History):
    def __init__(self, threshold_g, *, eps_g=1e-3, hold_s=1.8, f_after_arm=0.0, f_late=1.0, f_after_sep=1.0):
        self.threshold_g = np.atleast_1d(np.asarray(threshold_g, float))
        self.eps_g = float(eps_g)
        self.hold_s = np.atleast_1d(np.asarray(hold_s, float))
        self.f_after_arm = np.atleast_1d(np.asarray(f_after_arm, float))
        self.f_late = np.atleast_1d(np.asarray(f_late, float))
        self.f_after_sep = np.atleast_1d(np.asarray(f_after_sep, float))
        self.flight: Flight | None = None
        self._y = None

    @staticmethod
    def _lane(a, lanes):
        return a[lanes] if a.size > 1 else np.full(np.shape(lanes), a[0])

    def ca(self, t, lanes, separated, cmin, cnom, cmax):
        fl = self.flight
        lanes = np.asarray(lanes)
        y = self._y
        h, V = y[0], y[1]
        rho = fl.atm.density_sound_viscosity(np.maximum(h, fl.atm_floor))[0] * fl.dscale[lanes]
        q = 0.5 * rho * V * V
        c_ride = (self._lane(self.threshold_g, lanes) - self.eps_g) * u.G0_MPS2 * fl.mass[lanes] / (q * fl.area[lanes])
        span = np.maximum(cmax - cmin, 1e-15)
        f_ride = np.clip((c_ride - cmin) / span, 0.0, 1.0)
        t_arm = fl.ev_t["armed"][lanes]
        armed = np.isfinite(t_arm)
        tt = np.broadcast_to(np.asarray(t, float), lanes.shape)
        early = armed & (tt < t_arm + self._lane(self.hold_s, lanes))
        f = np.where(~armed, f_ride, np.where(early, self._lane(self.f_after_arm, lanes), self._lane(self.f_late, lanes)))
        f = np.where(np.asarray(separated, bool), self._lane(self.f_after_sep, lanes), f)
        return cmin + span * f

    def next_breakpoint(self, t, lanes):
        fl = self.flight
        t_arm = fl.ev_t["armed"][np.asarray(lanes)]
        tb = t_arm + self._lane(self.hold_s, lanes)
        ok = np.isfinite(tb) & (tb > np.asarray(t) + 1e-12)
        return np.where(ok, tb, np.inf)

    def describe(self):
        return {"kind": "riding", "eps_g": self.eps_g, "hold_s": self.hold_s.tolist(),
                "f_after_arm": self.f_after_arm.tolist(), "f_late": self.f_late.tolist(),
                "f_after_sep": self.f_after_sep.tolist()}


class RidingFlight(Flight):
    """A Flight whose history sees the state of every right-hand-side evaluation."""

    def rhs(self, t, y, idx, need_qdot=False):
        self.history._y = y
        self.history.flight = self
        return super().rhs(t, y, idx, need_qdot)


def fly_riding(m, *, gamma0_deg, t_sep_s, t_cd_s, threshold_g, hold_s=1.8, eps_g=1e-3, f_after_arm=0.0,
               f_late=1.0, f_after_sep=1.0, rtol=1e-9, record=False, max_step_s=None, hardware=None,
               density_scale=1.0, mass_scale=1.0, velocity0_mps=None) -> RidingFlight:
    """Fly the riding history (lanes = the broadcast of the array arguments) to chute deployment.
    ``threshold_g`` is the TRUE arming level the rule rides below (threshold + hardware offset)."""
    arrs = [np.atleast_1d(np.asarray(a, float)) for a in (gamma0_deg, t_sep_s, t_cd_s, threshold_g, hold_s,
                                                          f_after_arm, f_late, f_after_sep)]
    n = max(a.size for a in arrs)
    g0, ts, tc, th, hs, fa, fl_, fs = (np.broadcast_to(a, (n,)).copy() for a in arrs)
    hist = RidingHistory(th, eps_g=eps_g, hold_s=hs, f_after_arm=fa, f_late=fl_, f_after_sep=fs)
    off = 0.0 if hardware is None else float(getattr(hardware, "threshold_offset_g", 0.0))
    timer = make_timer(m, n, threshold_g=th - off, t_sep_s=ts, t_cd_s=tc, hardware=hardware)
    v0 = None if velocity0_mps is None else np.broadcast_to(np.asarray(velocity0_mps, float), (n,)).copy()
    fl = RidingFlight(m, n, timer=timer, history=hist, gamma0_rad=u.deg_to_rad(g0), velocity0_mps=v0,
                      density_scale=density_scale, mass_scale=mass_scale, stop="chute", rtol=rtol,
                      record=record, max_step_s=max_step_s, start_sync=False)
    fl.sync_timer()
    fl.run()
    return fl
