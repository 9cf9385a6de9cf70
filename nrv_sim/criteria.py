"""The recovery criteria, evaluated in one place.

The mission file's ``criteria`` (:class:`nrv_sim.config.Criteria`, SI): q at chute deployment
inside the window, deployment altitude above ground at least the floor, touchdown speed at most
the limit. :func:`evaluate` compares, for one flight or for many lanes at once; every consumer
calls it: the flight summary (:func:`criteria_check`, the ``criteria`` block), ``nrv analyze``
(the bag's recorded flight), the Monte Carlo (failure counts) and the design node (corner check).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nrv_sim import units as u
from nrv_sim.config import Criteria, Mission


@dataclass(frozen=True)
class Evaluation:
    """The comparisons (bool arrays, 0-d for one flight). A failed comparison needs its event:
    no deployment is neither below nor above the window."""
    deployed: np.ndarray
    landed: np.ndarray
    q_below: np.ndarray      # deployed with q below the window
    q_above: np.ndarray      # deployed with q above the window
    h_below: np.ndarray      # deployed below the altitude floor (above ground)
    v_above: np.ndarray      # landed faster than the limit

    @property
    def q_pass(self) -> np.ndarray:
        return self.deployed & ~self.q_below & ~self.q_above

    @property
    def h_pass(self) -> np.ndarray:
        return self.deployed & ~self.h_below

    @property
    def v_pass(self) -> np.ndarray:
        return self.landed & self.deployed & ~self.v_above

    @property
    def all_pass(self) -> np.ndarray:
        return self.q_pass & self.h_pass & self.v_pass

    def failures(self, touchdown: bool = True) -> dict[str, np.ndarray]:
        """Failure modes (the Monte Carlo's): each a bool array; ``any`` is their union. Without
        ``touchdown`` (flights stopped at deployment) the touchdown mode is left out."""
        f = {"no_deployment": ~self.deployed, "q_below_window": self.q_below,
             "q_above_window": self.q_above, "deployment_below_floor": self.h_below}
        if touchdown:
            f["touchdown_too_fast"] = ~self.landed | self.v_above
        f["any"] = np.logical_or.reduce(list(f.values()))
        return f


def evaluate(c: Criteria, q_deploy_pa, h_deploy_m, v_touchdown_mps, deployed, landed) -> Evaluation:
    """Compare (arrays or scalars, SI; values of events that did not happen are ignored)."""
    dep = np.asarray(deployed, bool)
    td = np.asarray(landed, bool)
    q = np.where(dep, q_deploy_pa, np.nan)
    h = np.where(dep, np.asarray(h_deploy_m, float) - c.ground_altitude_m, np.nan)
    v = np.where(td, v_touchdown_mps, np.nan)
    with np.errstate(invalid="ignore"):
        return Evaluation(deployed=dep, landed=td,
                          q_below=dep & (q < c.q_deploy_min_pa), q_above=dep & (q > c.q_deploy_max_pa),
                          h_below=dep & (h < c.deploy_altitude_min_m),
                          v_above=td & (v > c.touchdown_speed_max_mps))


def criteria_check(mission: Mission, q_deploy_pa, h_deploy_m, v_touchdown_mps, deployed: bool, landed: bool) -> dict:
    """The flight summary's ``criteria`` block for one flight (docs/flight_summary.md)."""
    c = mission.criteria
    g = c.ground_altitude_m
    e = evaluate(c, q_deploy_pa, h_deploy_m, v_touchdown_mps, deployed, landed)
    q_ok, h_ok, v_ok = bool(e.q_pass), bool(e.h_pass), bool(e.v_pass)
    return {
        "q_at_deployment": {"pass": q_ok, "value_psf": u.pa_to_psf(q_deploy_pa) if deployed else None,
                            "min_psf": u.pa_to_psf(c.q_deploy_min_pa), "max_psf": u.pa_to_psf(c.q_deploy_max_pa)},
        "deployment_altitude": {"pass": h_ok, "value_ft": u.m_to_ft(h_deploy_m - g) if deployed else None,
                                "min_ft": u.m_to_ft(c.deploy_altitude_min_m), "above": "ground"},
        "touchdown_speed": {"pass": v_ok, "value_fps": u.mps_to_fps(v_touchdown_mps) if landed else None,
                            "max_fps": u.mps_to_fps(c.touchdown_speed_max_mps)},
        "all_pass": q_ok and h_ok and v_ok,
    }
