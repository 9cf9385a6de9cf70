"""The g-switch as hardware, vectorised over lanes: an axial accelerometer (bias, noise, sampling)
and the switch itself (its closing level, its dwell). Simulation-side hardware in the Basilisk
sense (``src/simulation/sensors/imuSensor``): it sees the TRUE axial specific force the simulator
computes and gives the flight software one discrete, the latched closure (``nrv_timers.core``
``TimerLogic.on_switch_closed``). Its model is :class:`nrv_sim.hardware.SwitchModel`; one
sample's arithmetic is :mod:`nrv_sim.accelerometer` (which the flight kernel compiles).

Model (``SwitchModel`` fields; all zero = the paper's ideal switch)
-------------------------------------------------------------------
* closing level (sensed) ``L = threshold_g + threshold_offset_g`` (``threshold_g`` the level the
  flight software's settings give the switch, :meth:`GSwitch.set_threshold`); sensed acceleration
  = ``ax_true + bias_g (+ noise)``. In terms of the TRUE axial acceleration the watch level is
  ``L - bias_g`` (:meth:`GSwitch.watch_level_g`). The switch condition is ``sensed >= L``.
* Continuous switch (``sample_rate_hz == 0``): the simulator locates crossings of the watch level
  and reports them (:meth:`GSwitch.crossing`).
    - ``dwell_s == 0``: closed exactly at the rising crossing time.
    - ``dwell_s > 0``: a rising crossing at ``t_c`` starts a dwell (``dwell_start``); if no falling
      crossing occurs before ``t_c + dwell_s`` the switch latches at exactly ``t_c + dwell_s``
      (the simulator gets that time from ``next_time_s()``). A falling crossing strictly before
      the dwell end resets the dwell (``dwell_reset``). TIE RULE: a falling crossing at (within
      1e-12 s of) the dwell end closes: the signal was ``>= L`` on the whole closed interval.
    - The switch relies on the simulator reporting falling crossings, and assumes the signal
      starts below the level (else ``sync``: a disagreement is a crossing at that time).
* Sampled accelerometer (``sample_rate_hz > 0``): samples at true times ``t_k = k / rate``,
  k = 0, 1, 2, ...; the switch acts on samples only (watch direction 0). ``next_time_s()`` gives
  the next sample time while the switch is open; sampling stops once it is closed (latched).
  Sample = ``ax_true + bias_g + noise_sigma_g * z_k``, ``z_k`` the k-th draw of
  ``np.random.default_rng([seed, lane]).standard_normal`` (the k-th sample of a lane always gets
  the same ``z_k``, however the calls are split). A *run* is a sequence of consecutive samples with
  ``sensed >= L``; closed at the first sample ``t_k`` with ``t_k - t_run_start >= dwell_s``
  (1e-12 s tolerance): ``dwell_s == 0`` closes on the first qualifying sample. A late call uses
  the supplied acceleration for the LATEST due sample; the earlier due samples are missed
  (``samples_missed``), still consume their noise draws, and break a run (``dwell_reset``).
* Dwell and sampling are in true time (the switch is not driven by the timer's clock).

The event-list protocol: :meth:`GSwitch.crossing` and :meth:`GSwitch.due` append their
``dwell_start`` / ``dwell_reset`` tuples ``(t, lane, kind, detail)`` to the caller's list and return
the lanes that closed, the closing times and a detail per lane (the ``armed`` event of the timer).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from nrv_timers.core import TIME_TOL_S, fmt12, per_lane, read_only

from .hardware import HardwareModel, SwitchModel, check_level, validate_switch

_NONE = (np.zeros(0, np.intp), np.zeros(0), [])
_NAN_INF = np.array([[np.nan], [np.inf]])              # a fresh switch's dwell start and end
_MINUS1_0_MINUS1 = np.array([[-1], [0], [-1]])         # ... last sample, missed samples, noise slot


#: a fresh switch's columns per (frozen) switch model: id -> (the model, floats (11, 1), integers
#: (4, 1), flags (4, 1), watch direction, noise block size), as :meth:`GSwitch._build` gives a lane
#: of it, or (the model, None) for a noisy one; the model is kept, so its id stays its own;
#: cleared when full
_FRESH: dict = {}


def _fresh_columns(hw: SwitchModel):
    """The columns of a fresh one-lane switch of ``hw`` built the general way, remembered in
    :data:`_FRESH`; (hw, None) for a noisy model (its lanes draw their own noise streams)."""
    if len(_FRESH) >= 4096:
        _FRESH.clear()
    if not float(hw.noise_sigma_g) == 0.0:
        fresh = _FRESH[id(hw)] = (hw, None)
        return fresh
    proto = GSwitch.__new__(GSwitch)
    proto._build(np.zeros(1), [hw])
    fb = np.vstack([proto._offset, proto._dwell, proto._rate, proto._sigma, proto._bias, proto._dwell_start,
                    proto._dwell_end, proto._threshold_g, proto._close_level, proto._level, proto._next])
    ib = np.vstack([proto._seed, proto._k_last, proto._missed, proto._noise_slot])
    bb = np.vstack([proto._sampled, proto._cont, proto._has_dwell, proto._closed])
    fresh = _FRESH[id(hw)] = (hw, fb, ib, bb, int(proto._dir[0]), proto._noise_B)
    return fresh


#: a fresh noiseless lane's floats with the levels of a threshold: (id(model), threshold) -> (floats
#: (11, 1), read-only; the model's fresh columns, which keep the model); cleared when full
_FRESH_LEVELS: dict = {}
#: the noise draws (per block size) and their bases of a lane without noise (read-only: nothing draws)
_NO_DRAWS: dict = {}
_NO_SLOTS = np.zeros(0, dtype=np.int64)
_NO_SLOTS.flags.writeable = False


def _no_draws(block: int) -> np.ndarray:
    d = _NO_DRAWS.get(block)
    if d is None:
        d = _NO_DRAWS[block] = np.empty((0, block))
        d.flags.writeable = False
    return d


def _one_lane_floats(fresh, threshold_g: float) -> np.ndarray:
    """The float column of a fresh lane of the noiseless model of ``fresh`` (:func:`_fresh_columns`)
    at the level ``threshold_g``: what :meth:`GSwitch._build_from` computes for it (the same
    operations, done once per model and threshold). Read-only: copy it."""
    key = (id(fresh[0]), threshold_g)
    hit = _FRESH_LEVELS.get(key)
    if hit is None:
        fb = fresh[1].copy()
        fb[7] = threshold_g                     # the rows of _blocks: threshold, closing level, level
        np.add(fb[7], fb[0], out=fb[8])         # sensed: threshold + offset
        np.subtract(fb[8], fb[4], out=fb[9])    # true: closing level - bias
        fb.flags.writeable = False
        if len(_FRESH_LEVELS) >= 4096:
            _FRESH_LEVELS.clear()
        hit = _FRESH_LEVELS[key] = (fb, fresh)
    return hit[0]



def sensed_values(a, bias, sigma, noise):
    """The sensed accelerations of samples [g], vectorised: the true ``a`` plus the ``bias``, plus
    ``sigma * z`` where ``sigma > 0`` (``noise(mask)`` gives the standard normal draws of the noisy
    samples; none is drawn for a quiet accelerometer). What the switch samples
    (:meth:`GSwitch._samples`); :func:`nrv_sim.accelerometer.sensed_g` is its scalar form, which
    the kernel compiles."""
    sensed = a + bias
    noisy = sigma > 0.0
    if noisy.any():
        sensed = sensed.copy()
        sensed[noisy] += sigma[noisy] * noise(noisy)
    return sensed

class GSwitch:
    """n g-switches with their accelerometers (one per lane); see the module doc."""

    def __init__(self, n: int, threshold_g, hw: SwitchModel | Sequence[SwitchModel] = SwitchModel()):
        """``hw``: the switch model of every lane or one per lane (a :class:`HardwareModel` gives
        its switch)."""
        n = int(n)
        if isinstance(hw, HardwareModel):
            hw = hw.switch
        elif type(hw) is list or type(hw) is tuple:
            hw = [h.switch if isinstance(h, HardwareModel) else h for h in hw]
        h_list = per_lane(n, hw, SwitchModel, "hw")
        th = np.broadcast_to(np.asarray(threshold_g, float), (n,))
        for h in {id(h): h for h in h_list}.values():
            validate_switch(h)
        for i in range(n):
            check_level(th[i], h_list[i])
        self.build(th, h_list)

    @classmethod
    def checked(cls, threshold_g: np.ndarray, h_list: list) -> "GSwitch":
        """Switches of lanes already validated (switch models per lane, ``nrv_sim.onboard.check_lanes``)."""
        obj = cls.__new__(cls)
        obj.build(threshold_g, h_list)
        return obj

    def build(self, threshold_g: np.ndarray, h_list: list) -> None:
        h0 = h_list[0]
        if type(h0) is SwitchModel and (len(h_list) == 1 or len(set(map(id, h_list))) == 1):
            fresh = _FRESH.get(id(h0)) or _fresh_columns(h0)
            if fresh[1] is not None:
                self._build_from(fresh, threshold_g, h_list)
                self._views(bool(fresh[3][0, 0]))       # every lane the fresh one: sampled or not alike
                return
        self._build(threshold_g, h_list)
        self._views(bool(self._sampled.any()))

    def _views(self, sampled_any: bool) -> None:
        """The read-only views the bank hands out on every call (of arrays changed in place only),
        made once per bank instead of per call, and whether any lane is sampled."""
        self._watch = (read_only(self._level), read_only(self._dir))
        self.sampled_any = sampled_any

    def _blocks(self, n: int, f=None, ib=None, bb=None):
        """The per-lane floats, integers (seed, last processed sample, missed samples, noise slot) and
        flags (sampled, continuous, with dwell, closed) of n lanes: rows of one block each (three
        allocations, or the given blocks), the attributes views of the rows."""
        f = np.empty((11, n)) if f is None else f
        (self._offset, self._dwell, self._rate, self._sigma, self._bias, self._dwell_start, self._dwell_end,
         self._threshold_g, self._close_level, self._level, self._next) = f
        ib = np.empty((4, n), np.int64) if ib is None else ib
        self._seed, self._k_last, self._missed, self._noise_slot = ib
        bb = np.empty((4, n), bool) if bb is None else bb
        self._sampled, self._cont, self._has_dwell, self._closed = bb
        return f, ib, bb

    def _build_from(self, fresh, threshold_g, h_list) -> None:
        """A bank of lanes sharing one (noiseless) hardware model: every lane a copy of the fresh
        switch's columns that :meth:`_build` gave that model (:func:`_fresh_columns`), then the
        levels of its own threshold."""
        n = self.n = len(h_list)
        self._hw = list(h_list)
        if n == 1:          # one lane: its blocks are copies of the fresh columns with its levels
            fb = _one_lane_floats(fresh, float(threshold_g[0]))
            self._blocks(1, fb.copy(), fresh[2].copy(), fresh[3].copy())
            self._dir = np.array([fresh[4]], np.int8)
        else:
            f, ib, bb = self._blocks(n)
            f[:] = fresh[1]
            ib[:] = fresh[2]
            bb[:] = fresh[3]
            self._dir = np.full(n, fresh[4], np.int8)
            self._threshold_g[:] = threshold_g
            np.add(self._threshold_g, self._offset, out=self._close_level)  # sensed
            np.subtract(self._close_level, self._bias, out=self._level)  # true
        self._noise_B, self._rngs = fresh[5], []        # a noiseless model: no draws
        self._noise_buf, self._noise_base = _no_draws(fresh[5]), _NO_SLOTS

    def _build(self, threshold_g: np.ndarray, h_list: list) -> None:
        n = self.n = len(h_list)
        self._hw = list(h_list)
        f, ib, bb = self._blocks(n)
        fields = ("threshold_offset_g", "dwell_s", "sample_rate_hz", "noise_sigma_g", "bias_g")
        if len(set(map(id, h_list))) == 1:
            h0 = h_list[0]
            f[:5] = np.array([float(getattr(h0, k)) for k in fields])[:, None]
            self._seed[:] = int(h0.seed)
        else:
            f[:5] = np.array([[float(getattr(h, k)) for k in fields] for h in h_list]).T
            self._seed[:] = [int(h.seed) for h in h_list]
        np.greater(self._rate, 0.0, out=self._sampled)
        np.logical_not(self._sampled, out=self._cont)
        np.greater(self._dwell, 0.0, out=self._has_dwell)
        # dynamic state: open; no dwell start (continuous) / run start (sampled), no dwell end
        # (continuous lanes only); no sample processed, none missed
        self._closed[:] = False
        f[5:7] = _NAN_INF
        ib[1:] = _MINUS1_0_MINUS1
        # caches (updated on change)
        self._threshold_g[:] = threshold_g
        np.add(self._threshold_g, self._offset, out=self._close_level)  # sensed
        np.subtract(self._close_level, self._bias, out=self._level)  # true
        # what refresh() gives a fresh switch (open, not dwelling): continuous lanes watch for the
        # rise, sampled ones wait for their first sample, at t = 0
        self._next[:] = np.where(self._sampled, 0.0, np.inf)
        self._dir = self._cont.astype(np.int8)
        # noise streams (block-buffered; identical to one-at-a-time draws)
        noisy = np.nonzero(self._sigma > 0.0)[0]
        self._noise_slot[noisy] = np.arange(noisy.size)
        self._noise_B = int(max(16, min(1024, (1 << 20) // max(1, noisy.size))))
        self._rngs = [np.random.default_rng([int(self._seed[i]), int(i)]) for i in noisy]
        self._noise_buf = np.empty((noisy.size, self._noise_B))
        for j, r in enumerate(self._rngs):
            self._noise_buf[j] = r.standard_normal(self._noise_B)
        self._noise_base = np.zeros(noisy.size, dtype=np.int64)

    # ------------------------------------------------------------------ read-only views
    threshold_g = property(lambda self: read_only(self._threshold_g), doc="the level the settings give the switch [g]")
    threshold_offset_g = property(lambda self: read_only(self._offset))
    dwell_s = property(lambda self: read_only(self._dwell))
    sample_rate_hz = property(lambda self: read_only(self._rate))
    noise_sigma_g = property(lambda self: read_only(self._sigma))
    bias_g = property(lambda self: read_only(self._bias))
    seed = property(lambda self: read_only(self._seed))
    samples_missed = property(lambda self: read_only(self._missed), doc="due samples skipped by late calls")
    closed = property(lambda self: read_only(self._closed), doc="latched closed (the switch's discrete output)")
    close_level_g = property(lambda self: read_only(self._close_level), doc="closing level, sensed [g]")

    def model(self, lane: int) -> SwitchModel:
        return self._hw[lane]

    def dwelling(self) -> np.ndarray:
        """True where a dwell (continuous) or a qualifying sample run (sampled) is in progress."""
        return ~self._closed & ~np.isnan(self._dwell_start)

    def dwell_start_s(self, lane: int) -> float:
        return float(self._dwell_start[lane])

    def closes_at_crossing(self) -> np.ndarray:
        """Per lane: True where the next rising crossing of the watch level closes the switch at
        that instant, whatever else happens (a continuous switch without dwell, open)."""
        if self.n == 1:             # one lane: the same flags judged as numbers
            return np.array([bool(self._cont[0]) and not self._has_dwell[0] and not self._closed[0]])
        return self._cont & ~self._has_dwell & ~self._closed

    def sampling_plan(self):
        """The sampled accelerometer as data, for a simulator that takes the quiet samples itself
        (:func:`nrv_sim.accelerometer.quiet_sample`: an open switch, no run in progress, the sensed
        value below the closing level; nothing changes but the count of samples taken):
        ``(sint, sflt, noise)``, fresh arrays but the last:

        - ``sint`` (4, n) int64: 1 where the simulator may take the lane's next samples (sampled,
          open, no qualifying run in progress), the last sample taken ``k`` (the next is at
          ``(k + 1) / rate``), the lane's row of the noise draws (-1: not noisy) and the index of
          that row's first draw;
        - ``sflt`` (4, n) float64: the sample rate, the bias, the noise sigma, the closing level
          (sensed) [Hz, g, g, g];
        - ``noise`` (read-only view): the current block of standard normal draws per noisy lane.

        The simulator stops at a lane's next sample, and takes it when it is quiet with the draw
        ``noise[row, k - first]`` (a draw beyond the block: not its to take); every other sample
        is handed to :meth:`due` as before (at its time, with the true acceleration). It reports
        the samples taken with :meth:`took_samples`."""
        n = self.n
        sint = np.zeros((4, n), np.int64)
        sint[0] = self._may_sample()
        sint[1] = self._k_last
        sint[2] = self._noise_slot
        noisy = self._noise_slot >= 0
        if noisy.any():
            sint[3, noisy] = self._noise_base[self._noise_slot[noisy]]
        sflt = np.vstack([self._rate, self._bias, self._sigma, self._close_level])
        return sint, sflt, read_only(self._noise_buf)

    def _may_sample(self) -> np.ndarray:
        """Per lane: a simulator may take its quiet samples (sampled, open, no qualifying run)."""
        return self._sampled & ~self._closed & np.isnan(self._dwell_start)

    def took_samples(self, lanes: np.ndarray, k_last: np.ndarray) -> np.ndarray:
        """A simulator took the quiet samples of ``lanes`` up to sample ``k_last`` (one per lane;
        :meth:`sampling_plan`): the count of samples taken moves on, nothing else changes (those
        samples break no run and close nothing). Returns the time of each lane's last sample."""
        lanes = np.asarray(lanes, dtype=np.intp)
        k_last = np.asarray(k_last, dtype=np.int64)
        if lanes.size:
            if not self._may_sample()[lanes].all():
                raise ValueError("took_samples: a lane that is not sampled, is closed or is in a run")
            if (k_last < self._k_last[lanes]).any():
                raise ValueError("took_samples: the count of samples taken cannot go back")
            self._k_last[lanes] = k_last
            self.refresh(lanes)
        return k_last / self._rate[lanes]

    def watch_level_g(self) -> tuple[np.ndarray, np.ndarray]:
        """(level_g, direction) per lane in TRUE axial acceleration (read-only, cached).

        Continuous lanes: open & not dwelling -> +1 (report the rising crossing); dwelling -> -1
        (report a falling crossing); otherwise 0.  Sampled lanes: 0."""
        return self._watch

    def next_time_s(self) -> np.ndarray:
        """Next true time the switch needs the simulator (dwell end, sample), per lane (inf: none)."""
        return read_only(self._next)

    def sync_direction(self, idx: np.ndarray, ax_true_g: np.ndarray) -> np.ndarray:
        """The crossing (+1, -1, or 0) that the TRUE acceleration ``ax_true_g`` of lanes idx implies
        against their watch direction, told without a crossing search (the start of a simulation,
        after a new level): a switch watching for a rise that is already at or above its level has
        risen; one watching for a fall that is below it has fallen."""
        if idx.size == 1:           # one lane: judged in scalars
            i = idx[0]
            d, above = self._dir[i], ax_true_g[0] >= self._level[i]
            return np.array([1 if d > 0 and above else -1 if d < 0 and not above else 0])
        above = ax_true_g >= self._level[idx]
        d = self._dir[idx]
        return np.where((d > 0) & above, 1, np.where((d < 0) & ~above, -1, 0))

    def set_threshold(self, lane: int, threshold_g: float) -> None:
        """The flight software's settings give the switch a new level (an open, not dwelling switch:
        the caller checks, as a dwell started against the old level)."""
        self._threshold_g[lane] = float(threshold_g)
        self._close_level[lane] = self._threshold_g[lane] + self._offset[lane]
        self._level[lane] = self._close_level[lane] - self._bias[lane]

    # ------------------------------------------------------------------ the event-list protocol
    def refresh(self, idx: np.ndarray) -> None:
        """Recompute the cached next time and watch direction of lanes idx."""
        if idx.size == 1 and self._closed[idx[0]]:    # one latched lane, told at once
            self._next[idx[0]] = np.inf
            self._dir[idx[0]] = 0
            return
        closed = self._closed[idx]
        if closed.all():            # latched: nothing to watch or wait for any more
            self._next[idx] = np.inf
            self._dir[idx] = 0
            return
        open_ = ~closed
        cont = self._cont[idx]
        dw = ~np.isnan(self._dwell_start[idx])
        nxt = np.where(open_ & cont & dw, self._dwell_end[idx], np.inf)
        samp = open_ & ~cont
        if samp.any():
            j = idx[samp]
            nxt[samp] = (self._k_last[j] + 1) / self._rate[j]
        self._next[idx] = nxt
        self._dir[idx] = np.where(open_ & cont, np.where(dw, -1, 1), 0)

    def _close(self, lanes: np.ndarray) -> None:
        if lanes.size == 1:         # one lane: the same assignments as numbers
            i = lanes[0]
            self._closed[i] = True
            self._dwell_start[i] = np.nan
            self._dwell_end[i] = np.inf
            return
        self._closed[lanes] = True
        self._dwell_start[lanes] = np.nan
        self._dwell_end[lanes] = np.inf

    def _closed_details(self, lanes: np.ndarray) -> list:
        cl = self._close_level[lanes].tolist()
        dw = self._dwell[lanes].tolist()
        return [f"g-switch closed at sensed {fmt12(c)} g" + (f" after dwell {fmt12(d)} s" if d > 0 else "")
                for c, d in zip(cl, dw)]

    def crossing(self, idx: np.ndarray, t: np.ndarray, dirn: np.ndarray, ev: list):
        """The simulator located a crossing of the watch level at ``t`` (direction +1 rising, -1
        falling) on lanes idx; crossings against the watch direction and on sampled or closed lanes
        are ignored. Returns the closures (lanes, times, details)."""
        if idx.size == 1:           # one lane: judged in scalars; only a closing is returned
            i = int(idx[0])
            if not self._cont[i] or self._closed[i]:
                return _NONE
            if dirn[0] > 0 and not self._has_dwell[i] and self._dwell_start[i] != self._dwell_start[i]:
                out = (idx.copy(), t.copy(), self._closed_details(idx))     # rising, no dwell: closes
                self._close(idx)
                return out
        cont_open = self._cont[idx] & ~self._closed[idx]
        dw = ~np.isnan(self._dwell_start[idx])
        out = _NONE
        rise = cont_open & ~dw & (dirn > 0)
        if rise.any():
            has_dw = self._has_dwell[idx]
            a = rise & ~has_dw
            if a.any():
                ia = idx[a]
                out = (ia, t[a], self._closed_details(ia))
                self._close(ia)
            b = rise & has_dw
            if b.any():
                ib, tb = idx[b], t[b]
                self._dwell_start[ib] = tb
                self._dwell_end[ib] = tb + self._dwell[ib]
                for i, ti, te in zip(ib.tolist(), tb.tolist(), self._dwell_end[ib].tolist()):
                    ev.append((ti, i, "dwell_start", f"rising crossing; latches at t={fmt12(te)} s"))
        # falling crossings (a dwell ending at <= t was processed by due() first)
        fall = cont_open & dw & (dirn < 0)
        if fall.any():
            ifl, tf = idx[fall], t[fall]
            for i, ti, ts in zip(ifl.tolist(), tf.tolist(), self._dwell_start[ifl].tolist()):
                ev.append((ti, i, "dwell_reset", f"falling crossing after {fmt12(ti - ts)} s of dwell"))
            self._dwell_start[ifl] = np.nan
            self._dwell_end[ifl] = np.inf
        return out

    def due(self, idx: np.ndarray, t: np.ndarray, ax, ev: list, need_samples: bool):
        """Process, per lane, what is due at <= t (+tol): the accelerometer samples (``need_samples``;
        ``ax`` = the TRUE axial acceleration at t) and the end of a continuous dwell. Returns the
        closures (lanes, times, details): sampled lanes first, then continuous ones."""
        if idx.size == 0 or (self._closed[idx[0]] if idx.size == 1 else self._closed[idx].all()):
            return _NONE            # a latched switch has nothing due
        tt = t + TIME_TOL_S
        parts = []
        if need_samples:
            m = self._sampled[idx] & ~self._closed[idx]
            if m.any():
                ii = idx[m]
                rate = self._rate[ii]
                k_next = self._k_last[ii] + 1
                dm = k_next / rate <= tt[m]
                if dm.any():
                    if ax is None:
                        raise ValueError("ax_true_g is required: an accelerometer sample is due")
                    ii, rate, k_next = ii[dm], rate[dm], k_next[dm]
                    tl = tt[m][dm]
                    a = ax[m][dm]
                    if not np.isfinite(a).all():
                        raise ValueError("ax_true_g must be finite for lanes with a due sample")
                    c = self._samples(ii, rate, k_next, tl, a, ev)
                    if c[0].size:
                        parts.append(c)
        m = self._cont[idx] & ~self._closed[idx] & (self._dwell_end[idx] <= tt)
        if m.any():
            ii = idx[m]
            parts.append((ii, self._dwell_end[ii].copy(), self._closed_details(ii)))
            self._close(ii)
        if not parts:
            return _NONE
        if len(parts) == 1:
            return parts[0]
        return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                [d for p in parts for d in p[2]])

    def _noise(self, lanes: np.ndarray, k: np.ndarray) -> np.ndarray:
        """z_k for the given (noisy) lanes; k non-decreasing per lane across calls."""
        slot = self._noise_slot[lanes]
        B = self._noise_B
        off = k - self._noise_base[slot]
        need = off >= B
        if need.any():
            for s, o in zip(slot[need].tolist(), off[need].tolist()):
                nb = o // B
                draws = self._rngs[s].standard_normal(nb * B)
                self._noise_buf[s] = draws[-B:]
                self._noise_base[s] += nb * B
            off = k - self._noise_base[slot]
        return self._noise_buf[slot, off]

    def _samples(self, ii, rate, k_next, tl, a, ev):
        # latest sample index with k/rate <= tl
        k_new = np.floor(tl * rate).astype(np.int64)
        k_new = np.where((k_new + 1) / rate <= tl, k_new + 1, k_new)
        k_new = np.where(k_new / rate > tl, k_new - 1, k_new)
        k_new = np.maximum(k_new, k_next)
        t_k = k_new / rate

        skipped = k_new - k_next
        sk = skipped > 0
        if sk.any():
            j = ii[sk]
            self._missed[j] += skipped[sk]
            run = ~np.isnan(self._dwell_start[j])
            if run.any():
                jr = j[run]
                t_miss = (k_next[sk][run] / rate[sk][run]).tolist()
                for i, tm, ns in zip(jr.tolist(), t_miss, skipped[sk][run].tolist()):
                    if self._has_dwell[i]:
                        ev.append((tm, i, "dwell_reset", f"missed {ns} sample(s) (late on_time call)"))
                self._dwell_start[jr] = np.nan

        sensed = sensed_values(a, self._bias[ii], self._sigma[ii], lambda m: self._noise(ii[m], k_new[m]))
        cond = sensed >= self._close_level[ii]
        run = ~np.isnan(self._dwell_start[ii])
        has_dw = self._has_dwell[ii]

        # run ends
        end = run & ~cond
        if end.any():
            j = ii[end]
            for i, tk, ts, s in zip(j.tolist(), t_k[end].tolist(), self._dwell_start[j].tolist(), sensed[end].tolist()):
                if self._has_dwell[i]:
                    ev.append((tk, i, "dwell_reset", f"sample sensed {fmt12(s)} g after {fmt12(tk - ts)} s"))
            self._dwell_start[j] = np.nan
        # run starts
        start = ~run & cond
        if start.any():
            self._dwell_start[ii[start]] = t_k[start]
            sd = start & has_dw
            if sd.any():
                for i, tk, s in zip(ii[sd].tolist(), t_k[sd].tolist(), sensed[sd].tolist()):
                    ev.append((tk, i, "dwell_start", f"sample sensed {fmt12(s)} g"))
        self._k_last[ii] = k_new
        # closing
        arm = cond & (t_k - self._dwell_start[ii] >= self._dwell[ii] - TIME_TOL_S)
        if not arm.any():
            return _NONE
        j = ii[arm]
        details = [
            f"sample k={k} sensed {fmt12(s)} g >= {fmt12(c)} g"
            for k, s, c in zip(k_new[arm].tolist(), sensed[arm].tolist(), self._close_level[j].tolist())
        ]
        self._close(j)
        return j, t_k[arm], details

