"""State-feedback C_A histories used as adversary starts (and as independent checks) of the OCP.

:func:`fly_riding` flies the reviewer's "riding" history of issue 10: before arming, C_A as high
as the band allows while the axial acceleration stays ``eps_g`` below the g-switch's watch level
(the switch does not close until even C_A_min reaches the level), then the fraction
``f_after_arm`` for ``hold_s`` seconds after arming, then ``f_late`` until separation and
``f_after_sep`` after it. All per lane (arrays) or scalars. The rule is
:class:`nrv_sim.history.RideThreshold` (state and timer from the flight's rule context), flown by
the compiled kernel.
"""
from __future__ import annotations

import numpy as np

from nrv_sim.flight import FlightResults, fly_lanes
from nrv_sim.history import RideThreshold


def fly_riding(m, *, gamma0_deg, t_sep_s, t_cd_s, threshold_g, hold_s=1.8, eps_g=1e-3, f_after_arm=0.0,
               f_late=1.0, f_after_sep=1.0, rtol=1e-9, record=False, max_step_s=None, hardware=None,
               density_scale=1.0, mass_scale=1.0, velocity0_mps=None) -> FlightResults:
    """Fly the riding history (lanes = the broadcast of the array arguments) to chute deployment.
    ``threshold_g`` is the TRUE arming level the rule rides below (threshold + hardware offset)."""
    arrs = [np.atleast_1d(np.asarray(a, float)) for a in (gamma0_deg, t_sep_s, t_cd_s, threshold_g, hold_s,
                                                          f_after_arm, f_late, f_after_sep)]
    n = max(a.size for a in arrs)
    g0, ts, tc, th, hs, fa, fl_, fs = (np.broadcast_to(a, (n,)).copy() for a in arrs)
    hist = RideThreshold(armed=(hs[:, None], np.stack([fa, fl_], axis=1)), sep=((), fs[:, None]), margin_g=eps_g, n=n)
    off = 0.0 if hardware is None else float(getattr(hardware, "threshold_offset_g", 0.0))
    return fly_lanes(m, n, history=hist, gamma0_deg=g0, velocity0_mps=velocity0_mps, threshold_g=th - off,
                     t_sep_s=ts, t_cd_s=tc, hardware=hardware, density_scale=density_scale, mass_scale=mass_scale,
                     stop="chute", rtol=rtol, record=record, max_step_s=max_step_s)
