"""The staging acts the kernel performs itself, and the timer's committed commands.

Once a lane's onboard chain has armed, its commands no longer depend on anything the simulator
reports (the g-switch is latched, the deadlines are fixed on the timer's clock): the times of
the separation and chute commands are *committed* (``TimerBank.committed_commands_s``, computed
by the timer logic, :mod:`nrv_timers.core`). Python hands them to the kernel as data
(``cmd_sep``, ``cmd_cd``); the kernel executes them at exactly those times without a return to
Python: the jettison (:func:`jettison_lane`, the same function :class:`nrv_sim.staging.Stages`
calls) and, for a flight that ends there, the chute command. It records the state at each
(``evbuf``, ``ev_flag``) for Python to log the events and to tell the timer afterwards
(``TimerBank.on_time``, which then fires the same commands at the same times)."""
from __future__ import annotations

from numba import njit

import numpy as np

from .layout import C_STOP, JIT, L_PHASE, N_AUX, O_H, O_PHASE, O_T, PH_DROGUE, PH_FULL, PH_NOSE, STOP_CHUTE
from .physics import rhs


@njit(inline="always", **JIT)
def jettison_lane(i, phase, mass, area, m_nose, s_nose):
    """The aft section leaves lane i: the nose section's mass and reference area fly on."""
    phase[i] = PH_NOSE
    mass[i] = m_nose[i]
    area[i] = s_nose


@njit(**JIT)
def jettison(lanes, phase, mass, area, m_nose, s_nose):
    """:func:`jettison_lane` for each of ``lanes`` (the Python side's staging)."""
    for j in range(lanes.shape[0]):
        jettison_lane(lanes[j], phase, mass, area, m_nose, s_nose)


@njit(inline="always", **JIT)
def commit_lane(i, sep_s, cd_s, phase, c, cmd_sep, cmd_cd):
    """The timer's committed commands of armed lane i (true times) into the kernel's arrays: the
    separation while the full vehicle flies; the chute command only for a flight that ends at it
    (a later one needs the canopy schedule, Python's) and before the drogue. Used where the kernel
    arms a lane itself and, through :func:`commit`, where Python did."""
    cmd_sep[i] = sep_s if phase[i] == PH_FULL else np.inf
    cmd_cd[i] = cd_s if (c[C_STOP] == STOP_CHUTE and phase[i] < PH_DROGUE) else np.inf


@njit(**JIT)
def commit(lanes, sep_s, cd_s, phase, c, cmd_sep, cmd_cd):
    """:func:`commit_lane` for each of ``lanes`` (the Python side's arming)."""
    for j in range(lanes.shape[0]):
        commit_lane(lanes[j], sep_s[j], cd_s[j], phase, c, cmd_sep, cmd_cd)


@njit(_nrt=False, **JIT)
def event_row(i, row, t, y, lp, P, c, atm, aero_full, aero_nose, evbuf, ev_flag, dy, aux):
    """The state of lane i at t (its right-hand side's quantities) into evbuf[i, row]; flag it."""
    rhs(t, y[0, i], y[1, i], y[2, i], lp, P, c, atm, aero_full, aero_nose, dy, aux, False)
    evbuf[i, row, O_T] = t
    for s in range(4):
        evbuf[i, row, O_H + s] = y[s, i]
    evbuf[i, row, O_PHASE] = lp[L_PHASE]
    for a in range(N_AUX):
        evbuf[i, row, 6 + a] = aux[a]
    ev_flag[i] |= 1 << row
