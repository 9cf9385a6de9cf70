"""Staging, per lane: which body flies and in what configuration (the Python side of the flight
between kernel calls; the kernel reads these arrays as data).

Phases (``nrv_sim.kernel.layout``): 0 full vehicle, 1 nose section (after the jettison of the
aft section), 2 nose section under the drogue (from the chute command), 3 under the main canopy
(from the main's line stretch), 4 landed.

- :meth:`Stages.jettison`: the separation command drops the aft section: the nose section's mass
  and reference area from then on (the aero tables switch with the phase, in the kernel).
- :meth:`Stages.chute_command`: the chute command; the drogue's line stretch follows after its
  deployment lag (``chute.drogue.lag_s``).
- :meth:`Stages.canopy_event`: the canopy schedule: at line stretch the fill time
  ``t_fill = n D_0 / V`` (Knacke; n the fill constant, D_0 the nominal diameter, V the speed at
  line stretch), full open at ``t_ls + t_fill``, the main's line stretch ``lag_s`` after the
  drogue's full open; while a canopy fills the step is limited to ``t_fill / 50``. The drag area
  itself is the kernel's (:mod:`nrv_sim.kernel.parachute`).

Every method acts on a set of lanes at once (integer index arrays) and only changes these arrays;
the caller (:class:`nrv_sim.batch.Flight`) logs the events and restarts the lanes' step sequences.
"""
from __future__ import annotations

import numpy as np

from nrv_timers.core import fmin  # noqa: F401 - re-exported: the Flight's lone-lane minima

from .config import Mission
from .kernel import staging as kstaging
from .kernel.layout import NEVER, PH_DROGUE, PH_FULL, PH_MAIN

#: the canopy schedule's time events, in the order they happen
CANOPY_EVENTS = ("drogue_line_stretch", "drogue_full_open", "main_line_stretch", "main_full_open")
_SCHED_ROW = {name: k for k, name in enumerate(CANOPY_EVENTS)}
#: while a canopy fills, the step is at most t_fill / FILL_STEPS
FILL_STEPS = 50.0
#: a fresh lane's line stretch and fill times (NEVER), step limit and canopy schedule (inf)
_FRESH_TIMES = [NEVER] * 4 + [np.inf] * (1 + len(CANOPY_EVENTS))
_FRESH_COLUMN = np.array(_FRESH_TIMES)[:, None]


#: a mission's fresh lane (the block's column) and constants, per mass scale: (id(mission), scale) ->
#: (column, constants, mission) (bounded, cleared when full; a Mission never changes once built, and
#: the entry keeps it, so its id stays its)
_COLUMNS: dict = {}


def _mission_column(mission: Mission, mass_scale: float):
    """(the column (9 + len(CANOPY_EVENTS), 1) of a fresh lane with this mass scale, (s_full, s_nose,
    cds_d, j_d, cds_m, j_m)) of ``mission``: the same numbers computed once (read them, copy the
    column)."""
    key = (id(mission), mass_scale)
    hit = _COLUMNS.get(key)
    if hit is None:
        v, ch = mission.vehicle, mission.chute
        s_full = v.full.reference_area_m2
        m_full, m_nose = v.full.mass_kg * mass_scale, v.nose.mass_kg * mass_scale
        col = np.array([m_full, m_nose, m_full, float(s_full)] + _FRESH_TIMES)[:, None]
        col.flags.writeable = False
        consts = (s_full, v.nose.reference_area_m2, ch.drogue.drag_area_m2, ch.drogue.growth_exponent,
                  ch.main.drag_area_m2 if ch.main else 0.0, ch.main.growth_exponent if ch.main else 1.0)
        if len(_COLUMNS) >= 256:
            _COLUMNS.clear()
        hit = _COLUMNS[key] = (col, consts, mission)
    return hit[0], hit[1]


class Stages:
    """The per-lane configuration arrays of n lanes (mass scale per lane)."""

    def __init__(self, mission: Mission, n: int, mass_scale):
        self.chute = mission.chute
        self.phase = np.zeros(n, np.int8)
        # the per-lane floats, rows of one block (one allocation): the masses, the area, the
        # canopies' line stretch and fill times (NEVER: not yet; finite, keeps the arithmetic
        # warning-free), the step limit while filling, and the schedule of the next canopy events
        if type(mass_scale) is float or type(mass_scale) is int:
            # one scale for every lane: the block from one column of numbers (the same products)
            col, consts = _mission_column(mission, float(mass_scale))
            f = col.copy() if n == 1 else np.repeat(col, n, axis=1)
        else:
            consts = _mission_column(mission, 1.0)[1]
            v = mission.vehicle
            ms = np.asarray(mass_scale, float)      # n lanes' (np.multiply broadcasts it below)
            f = np.empty((9 + len(CANOPY_EVENTS), n))
            np.multiply(v.full.mass_kg, ms, out=f[0])
            np.multiply(v.nose.mass_kg, ms, out=f[1])
            f[2] = f[0]
            f[3] = consts[0]
            f[4:] = _FRESH_COLUMN
        self.block = f              # the kernel's entry points take it whole (kernel.layout S_*)
        (self.m_full, self.m_nose, self.mass, self.area, self.t_dls, self.t_dfill, self.t_mls, self.t_mfill,
         self.fill_step) = f[:9]
        # the reference areas and the canopies' constants (the kernel's constants vector)
        self.s_full, self.s_nose, self.cds_d, self.j_d, self.cds_m, self.j_m = consts
        self._sched_block = f[9:]
        self._sched = None

    @property
    def sched(self) -> dict:
        """The next time of each canopy event per lane (inf: none scheduled): rows of one block,
        ``sched[name]`` (the dict made when first asked for)."""
        if self._sched is None:
            self._sched = dict(zip(CANOPY_EVENTS, self._sched_block))
        return self._sched

    def next_time_s(self, out: np.ndarray) -> np.ndarray:
        """``out`` lowered, per lane, to the next canopy event's time (in place; returned)."""
        return np.minimum(out, self._sched_block.min(axis=0), out=out)

    def next_time_one(self, lane: int = 0) -> float:
        """The next canopy event's time of one lane, a number (:meth:`next_time_s` of that lane)."""
        vals = self._sched_block[:, lane].tolist()
        v = vals[0]
        for x in vals[1:]:
            v = fmin(v, x)
        return v

    def can_jettison(self, lanes: np.ndarray) -> np.ndarray:
        return self.phase[lanes] == PH_FULL

    def jettison(self, lanes: np.ndarray) -> None:
        """The aft section leaves: the nose section flies on (the kernel's own function, which
        also executes a committed separation command: :mod:`nrv_sim.kernel.staging`)."""
        kstaging.jettison(np.ascontiguousarray(lanes, dtype=np.int64), self.phase, self.mass, self.area, self.m_nose,
                          float(self.s_nose))

    def can_deploy(self, lanes: np.ndarray) -> np.ndarray:
        return self.phase[lanes] < PH_DROGUE

    def chute_command(self, lanes: np.ndarray, t_s: np.ndarray) -> None:
        """The chute command at t_s: the drogue's line stretch is scheduled after its lag."""
        self.phase[lanes] = PH_DROGUE
        self._sched_block[_SCHED_ROW["drogue_line_stretch"]][lanes] = t_s + self.chute.drogue.lag_s

    def due(self, name: str, lanes: np.ndarray, t_s: np.ndarray, tol_s: float) -> np.ndarray:
        """The lanes (of ``lanes``) whose canopy event ``name`` is due at t_s; taken off the schedule."""
        arr = self.sched[name]
        j = lanes[arr[lanes] <= t_s + tol_s]
        arr[j] = np.inf
        return j

    def canopy_event(self, name: str, lanes: np.ndarray, t_s: np.ndarray, speed_mps: np.ndarray) -> None:
        """Apply the canopy event ``name`` at t_s (speed at that instant)."""
        ch = self.chute
        if name == "drogue_line_stretch":
            self.t_dls[lanes] = t_s
            self.t_dfill[lanes] = ch.drogue.fill_constant * ch.drogue.nominal_diameter_m / speed_mps
            self.sched["drogue_full_open"][lanes] = t_s + self.t_dfill[lanes]
            self.fill_step[lanes] = self.t_dfill[lanes] / FILL_STEPS
        elif name == "drogue_full_open":
            self.fill_step[lanes] = np.inf
            if ch.main is not None:
                self.sched["main_line_stretch"][lanes] = t_s + ch.main.lag_s
        elif name == "main_line_stretch":
            self.t_mls[lanes] = t_s
            self.t_mfill[lanes] = ch.main.fill_constant * ch.main.nominal_diameter_m / speed_mps
            self.sched["main_full_open"][lanes] = t_s + self.t_mfill[lanes]
            self.fill_step[lanes] = self.t_mfill[lanes] / FILL_STEPS
            self.phase[lanes] = PH_MAIN
        elif name == "main_full_open":
            self.fill_step[lanes] = np.inf
        else:
            raise ValueError(f"canopy event {name!r}: not one of {CANOPY_EVENTS}")
