"""The paper's numbers, in one place: its design point, its four check cases, its Table 3.

Every module that needs the paper's design point reads it here (the calibration, the figures,
``nrv_design.core.PAPER``, the optimiser's Table 3 comparison). Two copies exist where the floors
forbid an import, and tests/test_layers.py holds them equal to this module: the packaged mission
file (``data/mission_nrv.yaml``: the mission's default entry angle and timer settings ARE the
paper's design point) and ``nrv_timers.core.TimerSettings()``'s defaults (the timer logic imports
nothing of ours).
"""
from __future__ import annotations

from nrv_sim import units as u
from nrv_sim.config import Initial
from nrv_sim.flight import fly_lanes
from nrv_sim.history import BoundSelect

#: the paper's design point (Table 3): entry angle, g-switch level, separation delay after
#: arming, chute delay after separation
PAPER_DESIGN = {"gamma0_deg": -27.55, "threshold_g": 35.0, "t_sep_s": 2.5, "t_cd_s": 8.14}
#: the entry state of every trajectory in the paper (Table 1 and text): 100 kft, 19,104 ft/s
PAPER_ENTRY = {"altitude_ft": 100000.0, "velocity_fps": 19104.0}
#: the paper's reported results at its design point (Table 3)
PAPER_TABLE3 = {"gamma0_deg": PAPER_DESIGN["gamma0_deg"], "t_sep_s": PAPER_DESIGN["t_sep_s"],
                "t_cd_s": PAPER_DESIGN["t_cd_s"], "q_max_psf": 2460.0, "q_min_psf": 730.0,
                "h_deploy_ft": 6000.0}
#: the paper's four C_A histories at its design point: (before, after, q at chute deployment in
#: psf, relative tolerance the tests use)
PAPER_CASES = (
    ("min", "min", 1920.0, 0.05),
    ("max", "max", 1060.0, 0.10),
    ("max", "min", 2460.0, 0.05),
    ("min", "max", 730.0, 0.10),
)
#: "approximately 6000 ft" deployment altitude of the two extremal cases
PAPER_DEPLOY_ALTITUDE_FT = 6000.0


def paper_initial():
    """The paper's entry state as a :class:`nrv_sim.config.Initial` (SI)."""
    return Initial(u.ft_to_m(PAPER_ENTRY["altitude_ft"]), u.fps_to_mps(PAPER_ENTRY["velocity_fps"]),
                   u.deg_to_rad(PAPER_DESIGN["gamma0_deg"]))


def fly_paper_cases(mission, rtol=1e-9):
    """q (Pa) and altitude (m) at chute deployment for the four paper cases, one batch."""
    n = len(PAPER_CASES)
    r = fly_lanes(mission, n, history=BoundSelect([c[0] for c in PAPER_CASES], [c[1] for c in PAPER_CASES]),
                  gamma0_deg=PAPER_DESIGN["gamma0_deg"], threshold_g=PAPER_DESIGN["threshold_g"],
                  t_sep_s=PAPER_DESIGN["t_sep_s"], t_cd_s=PAPER_DESIGN["t_cd_s"], stop="chute", rtol=rtol)
    st = r.state("chute_deploy")
    return st["q_pa"].copy(), st["altitude_m"].copy(), r
