"""The onboard chain as the flight hardware wires it, simulated in one process: the g-switch
(:mod:`nrv_sim.gswitch`, simulated hardware: accelerometer + switch) closes, and the timers
(``nrv_timers.core.TimerLogic``, the flight software) arm and fire. :class:`TimerBank` is that wiring for n lanes in one process, with the
interface the offline simulator (:class:`nrv_sim.batch.Flight`) flies against: the switch's watch
level for crossing location, the next time either part needs the simulator, crossings and due
times in, all events out in time order. The closed loop wires the same two parts across processes
instead: the switch runs in the simulator node, the timer logic in the timer node
(docs/ros_interfaces.md).

Calling protocol
----------------
* ``on_time(lanes, t, ax_true_g)`` must be called at (or after) ``next_time_s()``. Everything due
  at ``<= t + 1e-12`` is processed, in time order, each event stamped with ITS OWN time (not the
  call time): a late call with both deadlines due fires separation then chute, stamped with their
  deadlines. A deadline exactly equal to ``t`` fires (ties fire). ``t_sep_s == 0`` fires the
  separation in the same call as the arming.
* ``on_crossing(lanes, t, direction)``: the simulator located a crossing of the watch level
  exactly at ``t``. Time events due at ``<= t`` are processed first, then the crossing, then
  anything the crossing made due (arming with ``t_sep_s == 0``). Crossings that do not match the
  watch direction are ignored.
* ``on_crossing_until(lanes, t, direction, until_s)``: ``on_crossing`` and then everything due up
  to ``until_s`` (as ``on_time(lanes, until_s)`` would), in one call.
* ``sync_level(lanes, t, ax_true_g)``: the acceleration at ``t`` without a crossing search (the
  start of a simulation, after ``load``): a disagreement with the watch direction is a crossing.
* ``lanes`` = integer index array (unique within a call) or scalar, or a boolean mask of length n;
  ``t_s``, ``direction``, ``ax_true_g`` are scalars or arrays matching ``lanes``. Per lane, call
  times must not go backwards (``ValueError``). Both ``on_*`` return ALL events of the call,
  sorted by time; the fired commands are the events of kind ``"separation"`` / ``"chute"``.
* ``arming_plan()``: which lanes a rising crossing arms at that instant, and the constants of
  their deadlines (``nrv_timers.core.fire_times_s``): a simulator may arm such a lane itself at a
  located crossing and report the crossing afterwards with ``on_crossing``.
* ``sampling_plan()`` / ``took_samples(lanes, k_last)``: the sampled accelerometer as data, for a
  simulator that takes the quiet samples itself (an open switch in no qualifying run, the sensed
  value below the closing level: :func:`nrv_sim.accelerometer.quiet_sample`, which changes nothing but
  the count of samples). It stops at every sample of such a lane, hands any other sample to
  ``on_time`` at its time as before, and reports the samples it took with ``took_samples`` before
  its next call (:class:`nrv_sim.batch.Flight` does, in its kernel).
* ``committed_commands_s(lanes)``: the separation and chute command times an armed lane will fire
  whatever the simulator reports (inf: none pending); a simulator may execute them at these times
  and report them afterwards with ``on_time`` (:class:`nrv_sim.batch.Flight` does, in its kernel).
* ``load``: refused when invalid (reason = ``"field=value: reason"``), when the lane is not SAFE
  (``"locked: ARMED at t=... s"``) and while the g-switch is dwelling (``"busy: dwelling since
  t=... s"``: the dwell was started against the old level); accepted settings give the switch
  its new level.
"""
from __future__ import annotations

import math
import numbers
from typing import Sequence

import numpy as np

from nrv_timers.core import (
    COMMAND_KINDS,
    SettingsError,
    SettingsLimits,
    TimerEvent,
    TimerLogic,
    TimerSettings,
    check_lanes,
    fmin,
    fmt12,
    lane_index,
    lanes_and_times,
    read_only,
    settings_detail,
    sorted_events,
    TIME_TOL_S,
)
from .gswitch import GSwitch
from .hardware import HARDWARE_LANES, HardwareModel, check_level


def _per_idx(v, shape) -> np.ndarray:
    """``v`` (a number or an array broadcastable to ``shape``) as a float array of that shape (read
    only here: the calls never write it); a float array of that shape is used as it is."""
    if type(v) is np.ndarray and v.dtype == np.float64 and v.shape == shape:
        return v
    return np.broadcast_to(np.asarray(v, dtype=float), shape)


class TimerBank:
    """N onboard chains (lanes): a g-switch and the timers each; see the module doc."""

    def __init__(
        self,
        n: int,
        settings: TimerSettings | Sequence[TimerSettings],
        hw: HardwareModel | Sequence[HardwareModel] = HardwareModel(),
        limits: SettingsLimits = SettingsLimits(),
    ):
        n, s_list, h_list = check_lanes(n, settings, hw, limits, HARDWARE_LANES)
        self.n = n
        self.limits = limits
        self._hw = h_list
        # the flight software gets the clocks, the simulated switch the switch models
        self.timer = TimerLogic.checked(s_list, [h.clock for h in h_list], limits)
        self.switch = GSwitch.checked(self.timer.threshold_g, [h.switch for h in h_list])
        self.events: list[TimerEvent] = list(self.timer.events)
        self._t_last = np.array([-np.inf]) if n == 1 else np.full(n, -np.inf)
        # both parts are fresh, their caches current (what _update_next gives every lane)
        self._next = np.minimum(self.switch._next, self.timer._next)
        self._next_ro = read_only(self._next)     # changed in place only: one view for every call

    # ------------------------------------------------------------------ read-only views
    state = property(lambda self: self.timer.state, doc="TimerState per lane (int8)")
    t_arm_s = property(lambda self: self.timer.t_arm_s, doc="true arm time, nan until armed")
    t_sep_fire_s = property(lambda self: self.timer.t_sep_fire_s)
    t_cd_fire_s = property(lambda self: self.timer.t_cd_fire_s)
    tau_sep_s = property(lambda self: self.timer.tau_sep_s)
    tau_cd_s = property(lambda self: self.timer.tau_cd_s)
    threshold_g = property(lambda self: self.timer.threshold_g)
    t_sep_s = property(lambda self: self.timer.t_sep_s)
    t_cd_s = property(lambda self: self.timer.t_cd_s)
    clock_tick_s = property(lambda self: self.timer.clock_tick_s)
    clock_drift_ppm = property(lambda self: self.timer.clock_drift_ppm)
    threshold_offset_g = property(lambda self: self.switch.threshold_offset_g)
    dwell_s = property(lambda self: self.switch.dwell_s)
    sample_rate_hz = property(lambda self: self.switch.sample_rate_hz)
    noise_sigma_g = property(lambda self: self.switch.noise_sigma_g)
    bias_g = property(lambda self: self.switch.bias_g)
    seed = property(lambda self: self.switch.seed)
    samples_missed = property(lambda self: self.switch.samples_missed, doc="due samples skipped by late on_time calls")

    def settings(self, lane: int) -> TimerSettings:
        return self.timer.settings(lane)

    def hardware(self, lane: int) -> HardwareModel:
        return self._hw[lane_index(self.n, lane)]

    @property
    def design_id(self) -> list[str]:
        return self.timer.design_id

    def locked(self) -> np.ndarray:
        return self.timer.locked()

    def dwelling(self) -> np.ndarray:
        return self.switch.dwelling()

    def watch_level_g(self) -> tuple[np.ndarray, np.ndarray]:
        """(level_g, direction) per lane in TRUE axial acceleration (the switch's; read-only)."""
        return self.switch.watch_level_g()

    def next_time_s(self) -> np.ndarray:
        """Next true time at which ``on_time`` must be called, per lane (inf if none; read-only, cached)."""
        return self._next_ro

    sampled_any = property(lambda self: self.switch.sampled_any,
                           doc="whether any lane's accelerometer is sampled (fixed by the hardware models)")

    def commands_since(self, start: int = 0) -> list[TimerEvent]:
        """Separation/chute events in ``events[start:]``."""
        return [e for e in self.events[start:] if e.kind in COMMAND_KINDS]

    def committed_commands_s(self, lanes) -> tuple[np.ndarray, np.ndarray]:
        """(separation, chute) command times of ``lanes`` that nothing can change any more (inf:
        none pending): an armed lane's switch is latched and its deadlines are the timer's
        (:meth:`TimerLogic.committed_commands_s`). The simulator may execute them at these times
        and report them afterwards with :meth:`on_time`, which fires the same commands."""
        return self.timer.committed_commands_s(lanes)

    def arming_plan(self) -> tuple[np.ndarray, np.ndarray]:
        """The arming protocol as data, for a simulator that arms lanes itself: ``(arms, consts)``
        with ``arms`` per lane True where the next rising crossing of the watch level arms the
        timer at that instant whatever else happens (the switch closes at once,
        :meth:`GSwitch.closes_at_crossing`, and the timer is SAFE), and ``consts`` the (4, n)
        constants of the deadlines (:meth:`TimerLogic.deadline_constants`). At a crossing of such
        a lane the deadlines are ``nrv_timers.core.fire_times_s(t_crossing, *consts[:, lane])``;
        the simulator reports the crossing afterwards with :meth:`on_crossing`, which arms the
        lane at that time with the same deadlines (:class:`nrv_sim.batch.Flight` does this in its
        kernel, and checks it)."""
        arms = self.switch.closes_at_crossing() & ~self.timer.locked()
        return arms, self.timer.deadline_constants()

    def sampling_plan(self):
        """The sensor model as data, for a simulator that takes the quiet accelerometer samples
        itself (:meth:`GSwitch.sampling_plan`; the rule is :func:`nrv_sim.accelerometer.quiet_sample`,
        the very function the flight kernel compiles): ``(sint, sflt, noise, next_s)`` with
        ``next_s`` per lane the next time the bank needs the simulator apart from the samples the
        simulator may take (inf: none). The simulator stops at every sample of a lane it may
        sample, takes the quiet ones, and hands any other to :meth:`on_time` at its time as
        before; it reports the samples taken with :meth:`took_samples` before its next call."""
        sint, sflt, noise = self.switch.sampling_plan()
        return sint, sflt, noise, np.where(sint[0] != 0, self.timer._next, self._next)

    def took_samples(self, lanes, k_last) -> None:
        """The simulator took the quiet samples of ``lanes`` up to sample ``k_last`` (per lane,
        :meth:`sampling_plan`): the switch's count of samples moves on, the lanes' last call time
        is their last sample's, the next times are recomputed. Nothing else changes (quiet samples
        make no event)."""
        idx = np.atleast_1d(np.asarray(lanes, dtype=np.intp))
        if idx.size == 0:
            return
        t = self.switch.took_samples(idx, k_last)
        self._t_last[idx] = np.maximum(self._t_last[idx], t)
        self._update_next(idx)

    # ------------------------------------------------------------------ settings
    def load(self, lane: int, settings: TimerSettings, t_s: float = math.nan) -> tuple[bool, str]:
        """Load new settings into one lane.  Returns (accepted, reason); logs the decision."""
        i = lane_index(self.n, lane)
        t = float(t_s) if isinstance(t_s, numbers.Real) else math.nan
        reason = None
        if not self.timer.locked()[i] and self.switch.dwelling()[i]:
            reason = f"busy: g-switch dwelling since t={fmt12(self.switch.dwell_start_s(i))} s"
        else:
            reason = self.timer.refuse_load(i, settings)
            if reason is None:
                try:
                    check_level(settings.threshold_g, self._hw[i])
                except SettingsError as e:
                    reason = str(e)
        if reason is not None:
            self.events.append(TimerEvent(i, t, "settings_refused", reason))
            return False, reason
        self.timer.apply_load(i, settings)
        self.switch.set_threshold(i, settings.threshold_g)
        self.events.append(TimerEvent(i, t, "settings_accepted", settings_detail(settings)))
        return True, "accepted"

    # ------------------------------------------------------------------ public event calls
    def on_crossing(self, lanes, t_s, direction) -> list[TimerEvent]:
        """The simulator located a crossing of ``watch_level_g()`` exactly at ``t_s`` (+1 rising,
        -1 falling). Returns all events of the call, in time order."""
        return self.on_crossing_until(lanes, t_s, direction, None)

    def on_crossing_until(self, lanes, t_s, direction, until_s) -> list[TimerEvent]:
        """:meth:`on_crossing`, then (``until_s`` not None: per lane, not before ``t_s``) everything
        due at ``<= until_s``, as a following ``on_time(lanes, until_s)`` without an acceleration
        would (a due accelerometer sample is refused the same way). One call instead of two for a
        simulator that reports a crossing after the time reached (:class:`nrv_sim.batch.Flight`
        after a kernel call); the events of both, in time order (for one lane: the two calls'
        lists one after the other, as every event of the second is later than the crossing)."""
        idx, t = lanes_and_times(self.n, self._t_last, lanes, t_s)
        dirn = np.sign(_per_idx(direction, idx.shape))
        ev: list[tuple] = []
        one = idx.size == 1         # one lane: the checks in scalars
        if self._due_any(idx, t):
            self._advance(idx, t, None, ev)  # time events due at <= t happen first
        closed = self.switch.crossing(idx, t, dirn, ev)
        if closed[0].size:
            self._arm(closed, ev)
            self._advance(idx, t, None, ev)  # what the arming made due (t_sep_s == 0)
        if until_s is None:
            return self._finish(idx, t, ev)
        tu = np.array(_per_idx(until_s, idx.shape), dtype=float)
        if not ((math.isfinite(tu[0]) and tu[0] >= t[0] - TIME_TOL_S) if one else
                (np.isfinite(tu).all() and (tu >= t - TIME_TOL_S).all())):
            raise ValueError("until_s must be finite and not before t_s")
        self._advance(idx, tu, None, ev, need_samples=True)
        return self._finish(idx, np.maximum(tu, t), ev)

    def on_time(self, lanes, t_s, ax_true_g=None) -> list[TimerEvent]:
        """Process everything due at ``<= t_s`` (deadlines, dwell end, the latest due sample).

        ``ax_true_g`` = TRUE axial acceleration at ``t_s`` (needed when a sample is due on a
        sampled lane; may be None otherwise). Returns all events of the call, in time order."""
        idx, t = lanes_and_times(self.n, self._t_last, lanes, t_s)
        ax = None if ax_true_g is None else _per_idx(ax_true_g, idx.shape)
        # only lanes with something due can change (next_time_s covers every time event)
        due = self._next[idx] <= t + TIME_TOL_S
        if not due.all():
            if not due.any():
                return self._finish_quiet(idx, t)
            self._finish_quiet(idx, t)
            idx, t = idx[due], t[due]
            ax = None if ax is None else ax[due]
        ev: list[tuple] = []
        self._advance(idx, t, ax, ev, need_samples=True)
        return self._finish(idx, t, ev)

    def sync_level(self, lanes, t_s, ax_true_g) -> list[TimerEvent]:
        """Tell continuous lanes the true acceleration at ``t_s`` without a crossing search: if the
        switch condition disagrees with the watch direction, it is a crossing at ``t_s``."""
        idx, t = lanes_and_times(self.n, self._t_last, lanes, t_s)
        ax = _per_idx(ax_true_g, idx.shape)
        dirn = self.switch.sync_direction(idx, ax)
        if not (dirn[0] != 0 if idx.size == 1 else dirn.any()) and not self._due_any(idx, t):
            # no crossing and nothing due: what on_crossing would do comes down to the call time
            return self._finish_quiet(idx, t)
        return self.on_crossing(idx, t, dirn)

    # ------------------------------------------------------------------ internals
    def _arm(self, closures, ev) -> None:
        lanes, t_close, details = closures
        if lanes.size:
            self.timer.arm(lanes, t_close, details, ev)

    def _advance(self, idx, t, ax, ev, need_samples=False) -> None:
        """Per lane, in time order: the switch's due samples and dwell end (closing arms the timer),
        then the timer's deadlines."""
        if idx.size == 0:
            return
        self._arm(self.switch.due(idx, t, ax, ev, need_samples), ev)
        self.timer.fire_due(idx, t, ev)

    def _update_next(self, idx) -> None:
        self.switch.refresh(idx)
        self.timer.refresh(idx)
        if idx.size == 1:           # one lane: numpy's minimum of two numbers
            i = idx[0]
            self._next[i] = fmin(self.switch._next[i], self.timer._next[i])
            return
        self._next[idx] = np.minimum(self.switch._next[idx], self.timer._next[idx])

    def _due_any(self, idx, t) -> bool:
        """Whether anything of lanes idx is due at their times t (one lane: judged as numbers)."""
        if idx.size == 1:
            return bool(self._next[idx[0]] <= t[0] + TIME_TOL_S)
        return bool((self._next[idx] <= t + TIME_TOL_S).any())

    def _finish_quiet(self, idx, t) -> list:
        """The lanes' last call time, at the end of a call (all of the end when nothing happened)."""
        if idx.size == 1:
            i = idx[0]
            if t[0] > self._t_last[i]:
                self._t_last[i] = t[0]
        elif idx.size:
            self._t_last[idx] = np.maximum(self._t_last[idx], t)  # lanes are unique
        return []

    def _finish(self, idx, t, ev) -> list[TimerEvent]:
        self._finish_quiet(idx, t)
        self._update_next(idx)
        out = sorted_events(ev)
        self.events.extend(out)
        return out
