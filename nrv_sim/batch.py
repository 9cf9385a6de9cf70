"""The flight integrator with exact events: the Python face of the compiled kernel.

Every flight is stepped by the compiled kernel :mod:`nrv_sim.kernel` (numba, one Dormand-Prince
sequence per lane, lanes in parallel); this class holds the lanes' arrays, calls the kernel, and
handles in Python what the kernel hands back: the timer (its watch level, deadlines and samples),
the jettison, the chute command, the canopy schedule, the event table, outputs and recorded
steps. The C_A rules reach the kernel as data (:mod:`nrv_sim.kernel_rules`); a rule only Python
can express (a user's own ``History`` class) is called back by the kernel per evaluation
(``Flight.python_rule``; one thread, the slower documented path, docs/kernel.md). There is one
integrator and one right-hand side: the kernel's.

Integrates the paper's Eq. (1) (flat Earth, point mass; plus downrange)

    dh/dt = V sin(gamma)
    dV/dt = -D/m - g sin(gamma)
    dgamma/dt = -g cos(gamma) / V
    dx/dt = V cos(gamma)

for N independent trajectories ("lanes") at once, with an embedded
Dormand-Prince 5(4) method and a per-lane step size. Lanes may differ in every
parameter (entry angle, entry speed, timer settings, C_A history, density and
mass scale factors).

Events are exact, never "the first step past it":
- time events (timer deadlines, accelerometer samples, line stretch and full
  open of the canopies, C_A history breakpoints, output instants) are reached by
  truncating the step so that it ends on the event time;
- state events (the g-switch crossing of the timer's watch level, peak dynamic
  pressure, touchdown) are located by an Illinois (regula falsi) iteration on the
  length of the step from its start, to 1e-10 s.

The onboard chain is :class:`nrv_sim.onboard.TimerBank` (the g-switch, simulation-side
hardware that sees the true axial acceleration the simulator computes, wired to the timer logic,
which sees only the switch's closure), or any object with its interface: ``next_time_s``,
``watch_level_g``, ``on_crossing``, ``on_time`` (the simulator node's ``RemoteTimer``).

Phases: 0 full vehicle, 1 nose section (after the jettison), 2 drogue (from the
chute command), 3 main canopy (from main line stretch), 4 landed.
"""
from __future__ import annotations

import contextlib
import gc
import math
import sys
import time
from collections.abc import Mapping

import numpy as np

from . import units as u
from .atmosphere import Atmosphere
from .atmosphere import node_tables
from .atmosphere import standard as standard_atmosphere
from .config import Mission
from . import kernel as K
from .kernel.layout import PH_DROGUE, PH_FULL, PH_LANDED, PH_MAIN, PH_NOSE, TIME_TOL_S  # noqa: F401 - PH_* re-exported
from .history import BoundSelect, History, RuleContext
from .kernel_rules import encode as encode_rule
from .staging import CANOPY_EVENTS, Stages, fmin

PHASE_NAMES = ("full_vehicle", "nose", "drogue", "main", "landed")   # by phase code (kernel.layout PH_*)
G0 = u.G0_MPS2

EVENT_NAMES = ("start", "armed", "peak_q", "separation", "chute_deploy", "drogue_line_stretch",
               "drogue_full_open", "main_line_stretch", "main_full_open", "touchdown", "timeout")
STATE_FIELDS = ("altitude_m", "velocity_mps", "flight_path_angle_rad", "downrange_m", "mach",
                "reynolds_per_m", "q_pa", "ax_g", "ca", "ca_min", "ca_max", "phase")
#: the column of each quantity in a kernel output row (kernel.layout O_*, then the aux vector)
_ROW_COLUMN = {"q_pa": 6 + K.A_Q, "mach": 6 + K.A_MACH, "reynolds_per_m": 6 + K.A_RE, "ax_g": 6 + K.A_AX,
               "ca": 6 + K.A_CA, "ca_min": 6 + K.A_CMIN, "ca_max": 6 + K.A_CMAX, "ca_nom": 6 + K.A_CNOM,
               "altitude_m": K.O_H, "velocity_mps": K.O_V, "flight_path_angle_rad": K.O_GAM, "downrange_m": K.O_X,
               "phase": K.O_PHASE}
#: ... of the STATE_FIELDS, in their order
_ROW_STATE = np.array([_ROW_COLUMN[f] for f in STATE_FIELDS])
_ROW_STATE_COL = _ROW_STATE[:, None]      # ... as a column (a take of one row gives a state block)
_EVENT_ROW = {name: k for k, name in enumerate(EVENT_NAMES)}
_FIELD_ROW = {f: k for k, f in enumerate(STATE_FIELDS)}
#: the aux quantities of STATE_FIELDS[4:11], columns of the kernel's aux block
_AUX_STATE = np.array([K.A_MACH, K.A_RE, K.A_Q, K.A_AX, K.A_CA, K.A_CMIN, K.A_CMAX])
assert tuple(STATE_FIELDS[4:11]) == ("mach", "reynolds_per_m", "q_pa", "ax_g", "ca", "ca_min", "ca_max")
#: the noise draws the kernel gets without a sampling plan (read-only, as the plan's are: one
#: compiled signature)
_NO_NOISE = np.zeros((1, 1))
_NO_NOISE.flags.writeable = False
_N_REASONS = len(K.REASONS)           # the kernel's return codes R_* are 0 .. len(REASONS) - 1
#: the kernel's return codes of the state events Python handles, and their names (_state_event)
_STATE_EVENTS = ((K.R_GSWITCH, "gswitch"), (K.R_TOUCHDOWN, "touchdown"), (K.R_PEAK_Q, "peak_q"))
_STATE_EVENT_NAME = dict(_STATE_EVENTS)
#: the kernel's event flags (``ev_flag``: bit EV_* set where it recorded that event)
_BIT_ARMED, _BIT_PEAK_Q, _BIT_SEPARATION, _BIT_CHUTE = (1 << b for b in (K.EV_ARMED, K.EV_PEAK_Q, K.EV_SEPARATION, K.EV_CHUTE))
_ONE = np.ones(1)
_ONE.flags.writeable = False
_FIRST = np.ones(1, bool)           # a lone lane's event that is its first occurrence (_log_event)
_FIRST.flags.writeable = False
#: a Flight's per-lane float arrays (rows of one block) and their initial values
_FLOAT_ROWS = (("t", 0.0), ("h", 1e-3), ("dscale", 1.0), ("t_out", np.inf), ("c_ax", 0.0), ("c_qdot", np.nan),
               ("late_commands_s", 0.0), ("max_q", 0.0), ("clipped_s", 0.0), ("_level", np.nan), ("_t_stop", np.inf),
               ("_cmd_sep", np.inf), ("_cmd_cd", np.inf))
_FLOAT_FILL = np.array([v for _, v in _FLOAT_ROWS])[:, None]
#: every per-lane float row of a Flight as one block (one allocation, copied from this column):
#: the _FLOAT_ROWS, then the state y (4 rows, written by the constructor), k1 (4), the peak loads
#: per phase (4) and the canopy's share (4), the arming plan's clock constants (4), the sampling
#: plan's floats (4), the first occurrence of each event (len(EVENT_NAMES)) and its state
#: (len(EVENT_NAMES) * len(STATE_FIELDS))
_B_Y = len(_FLOAT_ROWS)
_B_EV = _B_Y + 24
_B_STATE = _B_EV + len(EVENT_NAMES)
# the rows the kernel's entry points read (kernel.layout): the same order
assert tuple(k for k, _ in _FLOAT_ROWS) == ("t", "h", "dscale", "t_out", "c_ax", "c_qdot", "late_commands_s", "max_q",
                                           "clipped_s", "_level", "_t_stop", "_cmd_sep", "_cmd_cd")
assert (_B_Y, _B_EV) == (K.layout.F_Y, K.layout.F_EV) and K.layout.F_CMD_CD == _B_Y - 1
assert K.layout.F_T_ARM == _B_EV + EVENT_NAMES.index("armed") and K.layout.F_T_SEP == _B_EV + EVENT_NAMES.index("separation")
_BLOCK_COLUMN = np.concatenate([_FLOAT_FILL[:, 0], np.zeros(_B_EV - _B_Y),
                                np.full(len(EVENT_NAMES) * (1 + len(STATE_FIELDS)), np.nan)])[:, None]


class EventState(Mapping):
    """The state of one event-log entry: a read-only mapping of STATE_FIELDS to the lanes' values
    (rows of the entry's state block; made without a dict per entry)."""

    __slots__ = ("block",)

    def __init__(self, block: np.ndarray):
        self.block = block

    def __getitem__(self, field):
        return self.block[_FIELD_ROW[field]]

    def __iter__(self):
        return iter(STATE_FIELDS)

    def __len__(self):
        return len(STATE_FIELDS)


#: the entry points whose first call was checked for a compilation (:func:`_note_compilation`)
_COMPILE_NOTED: set = set()


#: whether this process has said it compiled the kernel (once, whichever entry point it was)
_COMPILE_SAID = False


def no_compile_note(steps) -> None:
    """Say nothing of a compilation at the first calls of these kernel entry points
    (``python -m nrv_sim.kernel_warm``: compiling is what it does, and it says so itself)."""
    _COMPILE_NOTED.update(steps)


def _note_compilation(step, seconds):
    """Say once per process, on stderr, that the kernel was compiled here (its cache was missing,
    stale or not writable): at the first call of an entry point that was compiled (a process that
    flies a lone lane on the serial entry and then a batch on the parallel one says it once)."""
    global _COMPILE_SAID
    _COMPILE_NOTED.add(step)
    if _COMPILE_SAID or (K.CACHE_OK and not sum(step.stats.cache_misses.values())):
        return
    _COMPILE_SAID = True
    if not K.CACHE_OK:
        print(f"nrv_sim: compiled the flight kernel in this process ({seconds:.1f} s): no place to cache it is "
              "writable (beside its sources, NUMBA_CACHE_DIR, the user cache directory), so every process "
              "compiles it", file=sys.stderr)
    else:
        print(f"nrv_sim: compiled the flight kernel in this process ({seconds:.1f} s): its cache "
              f"({K.advance.stats.cache_path}) was missing, stale or not writable; `make setup` warms it",
              file=sys.stderr)


@contextlib.contextmanager
def gc_paused():
    """Pause Python's cyclic garbage collector for the block (re-enabled after it if it was on).

    A batch creates tens of thousands of short-lived objects (the timer's events, their details,
    the event table's rows), none of them in reference cycles, so reference counting frees them
    all; the collector's passes over the process's whole heap (numba's, numpy's, Dask's objects)
    that these allocations trigger only cost time: measured 10-18 % of a 20,000-flight Monte
    Carlo chunk. Process-wide, as ``gc.disable`` is; a cycle made meanwhile is collected by the
    first pass after the block."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def per_lane(v, n: int) -> np.ndarray:
    """``v`` (a number or an array broadcastable to n lanes) as a fresh writable float array of n
    lanes."""
    if type(v) is float or type(v) is int:
        return np.full(n, float(v))
    if type(v) is np.ndarray and v.dtype == np.float64 and v.shape == (n,):
        return v.copy()             # what np.array(v, dtype=float) gives it
    if np.shape(v) == (n,):
        return np.array(v, dtype=float)
    return np.broadcast_to(np.asarray(v, float), (n,)).copy()


def _one(v) -> np.ndarray:
    return np.array([v], float)


class _PythonRule:
    """A history the kernel has no encoding for, as the kernel's callback (kind K_PY): one lane's
    C_A (``ca_one``) or next time breakpoint (``next_one``) per call, the history called with
    one-lane arrays exactly as the Flight always called it (a context-aware history with its
    :class:`RuleContext`)."""

    def __init__(self, flight: "Flight"):
        self.h = flight.history
        self.ctx = bool(getattr(flight.history, "wants_context", False))
        self.timer = flight.timer

    def _threshold(self, lane):
        thr = getattr(self.timer, "threshold_g", None)       # the timer's setting (nan without one)
        return float(thr[lane]) if thr is not None else math.nan

    def _context(self, lane, t, sep, t_arm, t_sep, level, **state):
        return RuleContext(t_s=_one(t), lanes=np.array([lane]), armed=np.array([t_arm == t_arm]), t_arm_s=_one(t_arm),
                           separated=np.array([bool(sep)]), t_sep_s=_one(t_sep), threshold_g=_one(self._threshold(lane)),
                           watch_level_g=_one(level), **{k: _one(v) for k, v in state.items()})

    def ca_one(self, lane, t, sep, cmin, cnom, cmax, h, V, gam, q, mach, re_m, mass, area, chute, t_arm, t_sep, level):
        args = (_one(t), np.array([lane]), np.array([bool(sep)]), _one(cmin), _one(cnom), _one(cmax))
        if self.ctx:
            ctx = self._context(lane, t, sep, t_arm, t_sep, level, altitude_m=h, velocity_mps=V,
                                flight_path_angle_rad=gam, q_pa=q, mach=mach, reynolds_per_m=re_m, mass_kg=mass,
                                area_m2=area, chute_cds_m2=chute)
            return np.asarray(self.h.ca(*args, ctx), float).reshape(-1)[0]
        return np.asarray(self.h.ca(*args), float).reshape(-1)[0]

    def next_one(self, lane, t, sep, t_arm, t_sep, level):
        if self.ctx:
            r = self.h.next_breakpoint(_one(t), np.array([lane]), self._context(lane, t, sep, t_arm, t_sep, level))
        else:
            r = self.h.next_breakpoint(_one(t), np.array([lane]))
        return np.asarray(r, float).reshape(-1)[0]


_STOP_CODE = {"touchdown": K.STOP_TOUCHDOWN, "chute": K.STOP_CHUTE, "separation": K.STOP_SEPARATION}
#: the kernel's constants vectors, atmosphere and aero tables of the flights flown so far, by what they
#: are made of (:meth:`Flight._setup_kernel`; bounded, cleared when full)
_KCONST: dict = {}


class Flight:
    """N trajectories from the mission's initial state, integrated together.

    Parameters (per-lane arrays or scalars):
      gamma0_rad, velocity0_mps, altitude0_m: initial state overrides;
      history: a :mod:`nrv_sim.history` rule (default: nominal everywhere);
      timer: a TimerBank of n lanes (required to separate / deploy);
      density_scale, mass_scale: dispersion factors (density multiplies the
        standard atmosphere; mass multiplies both stages);
      stop: "touchdown" (default), "chute" (end a lane at the chute command) or
        "separation";
      record: keep every accepted step (for plots / CSV; small n only);
      output_dt_s: add output instants every output_dt_s (time events) and call
        ``on_output(lanes, t, state)``;
      rtol: relative tolerance of the error control;
      peak_q: locate the peak dynamic pressure event (default True; False skips it).
    """

    #: the instance's attributes as slots (about 90: past 30 an instance dict is no longer a shared
    #: one, so a dict cost ~3.5 us to fill per flight against ~0.8 us for slots, measured), and a
    #: ``__dict__`` for any other a caller adds (a class setting overridden per flight, such as
    #: ``commit_commands``)
    __slots__ = ('area', '_arm_mode', 'atm', 'atol', '_bblk', 'c_ax', 'c_qdot', 'clipped_s', '_cmd_cd',
                 '_cmd_sep', '_direc', 'done', 'dscale', '_ev_flag', '_ev_state', '_ev_state_block', '_ev_t',
                 '_ev_t_block', '_evbuf', '_fblk', 'fill_step', 'g', 'ground', 'h', '_hP', 'history', '_hkind',
                 '_hoff', '_iblk', 'k1', 'k1_ok', '_kaero', '_katm', '_kconst', 'kernel_s', '_lane_rhs',
                 '_lane_steps', 'late_commands_s', '_level', 'log', 'm_full', 'm_nose', 'mass', '_max_ax',
                 '_max_ax_canopy', 'max_q', 'max_step', 'mission', 'n', 'n_outputs', 'n_rhs_lanes', 'n_steps',
                 '_nbuf', 'on_output', 'out_k', '_out_n', '_out_store', '_outbuf', 'output_dt',
                 'output_interp', 'peak_found', 'phase', '_py', '_reason', '_rec_n', '_recbuf', 'record',
                 'rows', 'rtol', 's_full', 's_nose', '_samples_any', '_sflt', '_sint', 'stages', 'stop', 't',
                 '_t_arm_row', 't_dfill', 't_dls', 't_max', 't_mfill', 't_mls', 't_out', '_t_sep_row',
                 '_t_stop', '_tclk', '_tell_until', 'timer', 'timer_events', 'y', '__dict__')

    def __init__(self, mission: Mission, n: int = 1, *, timer=None, history: History | None = None,
                 gamma0_rad=None, velocity0_mps=None, altitude0_m=None,
                 density_scale=1.0, mass_scale=1.0, stop: str = "touchdown",
                 record: bool = False, output_dt_s: float = 0.0, on_output=None, output_interpolate: bool = False,
                 rtol: float | None = None, atmosphere: Atmosphere | None = None,
                 max_step_s: float | None = None, t_max_s: float | None = None,
                 gravity_mps2: float = G0, start_sync: bool = True, peak_q: bool = True):
        if stop not in ("touchdown", "chute", "separation"):
            raise ValueError(f"stop={stop!r}")
        self.mission, self.n, self.stop = mission, int(n), stop
        self.g = float(gravity_mps2)   # flat-Earth constant gravity (paper); 0 for closed-form checks
        self.timer = timer
        self._tell_until = hasattr(timer, "on_crossing_until")
        self.history = history if history is not None else BoundSelect("nominal", "nominal")
        self.atm = atmosphere if atmosphere is not None else standard_atmosphere()
        ig = mission.integration
        self.rtol = float(rtol if rtol is not None else ig.rtol)
        self.max_step = float(max_step_s if max_step_s is not None else ig.max_step_s)
        self.t_max = float(t_max_s if t_max_s is not None else ig.t_max_s)
        #: the absolute tolerances of the state (altitude, speed, flight-path angle, downrange)
        self.atol = (ig.atol_altitude_m, ig.atol_altitude_m * 1e-2, 1e-10, 1e-2)
        n = self.n
        ini = mission.initial
        # the per-lane arrays, rows of three blocks (floats, integers, flags: 3 allocations, not 50;
        # every array the kernel reads a C-contiguous view of its block's rows)
        f = _BLOCK_COLUMN.copy() if n == 1 else np.repeat(_BLOCK_COLUMN, n, axis=1)
        self._fblk = f                  # the kernel's entry points take the blocks (kernel.layout F_*, I_*, B_*)
        (self.t, self.h, self.dscale, self.t_out, self.c_ax, self.c_qdot, self.late_commands_s, self.max_q,
         self.clipped_s, self._level, self._t_stop, self._cmd_sep, self._cmd_cd) = f[:_B_Y]
        self.y = f[_B_Y:_B_Y + 4]
        # k1 cache (FSAL); c_ax, c_qdot: A_x and dq/dt at the current point (valid with k1_ok)
        self.k1 = f[_B_Y + 4:_B_Y + 8]
        # the peak A_x per phase, and the canopy's own share of it under each chute (A_x minus the
        # nose body's drag)
        self._max_ax, self._max_ax_canopy = f[_B_Y + 8:_B_Y + 12], f[_B_Y + 12:_B_Y + 16]
        # the timer's arming protocol as data (TimerBank.arming_plan, kernel.timing): the constants
        # of the deadlines of the lanes a rising crossing arms at once (their flags: _arm_mode);
        # the sensor model's floats (TimerBank.sampling_plan, kernel.sampling; integers: _sint)
        self._tclk, self._sflt = f[_B_Y + 16:_B_Y + 20], f[_B_Y + 20:_B_EV]
        # events: first occurrence per name (time and state), plus the chronological log (the
        # per-name arrays are rows of the block)
        self._ev_t_block = f[_B_EV:_B_STATE]
        self._ev_state_block = f[_B_STATE:].reshape(len(EVENT_NAMES), len(STATE_FIELDS), n)
        # the start state (a default: the mission's number, written into its row as it is)
        self.y[0] = ini.altitude_m if altitude0_m is None else per_lane(altitude0_m, n)
        self.y[1] = ini.velocity_mps if velocity0_mps is None else per_lane(velocity0_mps, n)
        self.y[2] = ini.flight_path_angle_rad if gamma0_rad is None else per_lane(gamma0_rad, n)
        self.y[3] = ini.downrange_m
        if density_scale is not None:
            self.dscale[:] = density_scale if type(density_scale) is float else per_lane(density_scale, n)
        self._iblk = ib = np.zeros((13, n), np.int64)
        (self.out_k, self._direc, self._reason, self._ev_flag, self._arm_mode, self._lane_steps, self._lane_rhs,
         self._out_n, self._rec_n) = ib[:9]
        self._sint = ib[9:]
        self._bblk = np.zeros((3, n), bool)
        self.done, self.k1_ok, self.peak_found = self._bblk
        # staging (nrv_sim.staging): the configuration arrays the kernel reads, shared (same objects)
        self.stages = st = Stages(mission, n, 1.0 if mass_scale is None else mass_scale)
        self.phase, self.mass, self.area = st.phase, st.mass, st.area
        self.m_full, self.m_nose, self.s_full, self.s_nose = st.m_full, st.m_nose, st.s_full, st.s_nose
        self.t_dls, self.t_dfill, self.t_mls, self.t_mfill = st.t_dls, st.t_dfill, st.t_mls, st.t_mfill
        self.fill_step = st.fill_step
        self.ground = mission.criteria.ground_altitude_m
        self.output_dt = float(output_dt_s)
        self.on_output = on_output
        if self.output_dt > 0:
            self.t_out[:] = 0.0
        # interpolate outputs with the integrator's continuous extension (outputs then do not
        # touch the step sequence: the trajectory is independent of the output rate), or make
        # each output instant a time event (the step ends there)
        self.output_interp = bool(output_interpolate) and self.output_dt > 0
        # output instants are out_k * output_dt (no drift)
        self.n_outputs = 0
        # peak_q=False: no peak-dynamic-pressure event (saves its location where nobody reads it)
        if not peak_q:
            self.peak_found[:] = True
        self.record = record
        self.rows: list[list] = [[] for _ in range(n)] if record else []
        self._ev_t = None              # ev_t, made when first asked for
        # the rows of the arming and separation times the aux calls hand the kernel (its rules ride them)
        self._t_arm_row, self._t_sep_row = self._ev_t_block[_EVENT_ROW["armed"]], self._ev_t_block[_EVENT_ROW["separation"]]
        self._ev_state = None          # ev_state, made when first asked for
        self.log: list[tuple] = []   # (lane, t, name, detail, state)
        self.timer_events: list = []
        self.n_steps = 0
        self.n_rhs_lanes = 0
        self.kernel_s = 0.0            # wall time spent inside the compiled kernel's advance() calls
        self._setup_kernel()
        if n == 1:
            ax0 = self._start_one()
        else:
            self._event(np.arange(n), "start", self.t.copy())
            ax0 = self._ev_state_block[_EVENT_ROW["start"], _FIELD_ROW["ax_g"]].copy()
        if start_sync:      # the start state's A_x, as the start event has just evaluated it
            self.sync_timer(ax0)

    def _start_one(self) -> np.ndarray:
        """The start event of a lone lane (what ``_event(np.arange(1), "start", self.t.copy())``
        does, without its index arithmetic): the kernel's right-hand side at the lane's state, read
        from its arrays as they are (one lane: lane 0 is column 0), the state into the event's first
        occurrence and the log. Returns A_x there (one-element array) [g]."""
        lane = np.zeros(1, np.intp)
        out = self._kernel_aux_block(self.t, self.y, lane, False, True)[1]
        st = np.empty((len(STATE_FIELDS), 1))
        st[:4] = self.y
        st[4:11, 0] = out[0].take(_AUX_STATE)          # the aux quantities of the state
        st[11, 0] = self.phase[0]
        self._log_event("start", lane, self.t.copy(), "", st, _FIRST)   # a new flight's first occurrence
        if self.record:
            self._record(lane, self._aux_dict(out))
        return st[_FIELD_ROW["ax_g"]].copy()

    @property
    def ev_t(self) -> dict:
        """The time of each event's first occurrence: ``ev_t[name]`` per lane (rows of one block;
        the dict is made when first asked for, and a caller may add its own events)."""
        if self._ev_t is None:
            self._ev_t = dict(zip(EVENT_NAMES, self._ev_t_block))
        return self._ev_t

    #: the canopy schedule (:attr:`nrv_sim.staging.Stages.sched`)
    sched = property(lambda self: self.stages.sched)

    def _first_t(self, name) -> np.ndarray:
        """The row of ``ev_t`` of event ``name`` (one of EVENT_NAMES, or an event a caller added)."""
        k = _EVENT_ROW.get(name)
        return self._ev_t_block[k] if k is not None else self.ev_t[name]

    @property
    def ev_state(self) -> dict:
        """The state at each event's first occurrence: ``ev_state[name][field]`` per lane (rows of
        one block; the dict is made when first asked for, and a caller may add its own events)."""
        if self._ev_state is None:
            self._ev_state = {k: dict(zip(STATE_FIELDS, blk)) for k, blk in zip(EVENT_NAMES, self._ev_state_block)}
        return self._ev_state

    @property
    def max_ax(self) -> dict:
        """The peak A_x per phase (PH_FULL .. PH_MAIN), per lane [g]."""
        return {ph: self._max_ax[ph] for ph in (PH_FULL, PH_NOSE, PH_DROGUE, PH_MAIN)}

    @property
    def max_ax_canopy(self) -> dict:
        """The canopy's own share of the peak A_x under each chute (PH_DROGUE, PH_MAIN), per lane [g]."""
        return {ph: self._max_ax_canopy[ph] for ph in (PH_DROGUE, PH_MAIN)}

    def sync_timer(self, ax_g=None):
        """Tell the timer the acceleration at the start (it assumes a signal below its level).
        Done by the constructor unless ``start_sync=False`` (a caller that must be ready first)."""
        if self.timer is not None and hasattr(self.timer, "sync_level"):
            idx = np.arange(self.n)
            ax = self.aux_now(idx)["ax_g"] if ax_g is None else ax_g
            self._handle_timer_events(self.timer.sync_level(idx, self.t.copy(), ax))

    # ----------------------------------------------------------------- the compiled kernel
    #: two lanes or more step on the parallel entry point (``advance``: the lane loop of a parallel
    #: region, which also hands the compiled units arrays without reference counts); a lane alone
    #: in a call, and a Python rule (its callback takes the GIL), on the serial one
    #: (``advance_serial``). Measured for a lone lane since the right-hand side is inlined into the
    #: stages (session 14, docs/kernel.md): the serial call is the faster one (a flight to chute
    #: deployment 0.234 -> 0.215 ms in the kernel; 2,070 returns of a 10 Hz time-event flight 116 ->
    #: 62 ms: the parallel region's launch costs ~26 us a call), and it never wakes the thread pool,
    #: whose threads would spin after the region and burn a core the simulator node's neighbours need
    #: output / record buffer rows per lane between two returns of the kernel
    BUFFER_ROWS = 512

    def _setup_kernel(self):
        """Everything the compiled kernel reads, as arrays. A history with no encoding as data
        (a rule only Python can express: ``self.python_rule``) gets the kernel's callback kind
        K_PY: the kernel calls it back per evaluation (:class:`_PythonRule`), on one thread, the
        slower documented path. An atmosphere object without node tables (a closed-form model)
        is tabulated on the standard atmosphere's node grid (:func:`nrv_sim.atmosphere.node_tables`)."""
        enc = encode_rule(self.history, self.n)
        self._py = None if enc is not None else _PythonRule(self)
        if enc is None:
            enc = (np.full(self.n, K.K_PY, np.int64), np.arange(self.n, dtype=np.int64), np.zeros(1))
        self._hkind, self._hoff, self._hP = enc
        n = self.n
        st = self.stages
        stop = _STOP_CODE[self.stop]
        # the constants vector from the numbers it is made of (a flight like an earlier one: a copy
        # of that one's; the mission and atmosphere objects never change once built, and the cache
        # keeps them, so their ids stay theirs)
        key = (id(self.mission), id(self.atm), self.rtol, self.max_step, self.g, self.output_dt, self.output_interp,
               self.record, self.atm_floor, self.kink_steps, self.kink_min, stop, st.cds_d, st.j_d, st.cds_m, st.j_m,
               st.s_nose)
        own = hasattr(self.atm, "kernel_tables")     # an Atmosphere (immutable); another model: never cached
        hit = _KCONST.get(key) if own else None
        if hit is None:
            c = np.zeros(K.N_CONST)
            c[K.C_RTOL], c[K.C_MAX_STEP] = self.rtol, self.max_step
            c[K.C_ATOL0:K.C_ATOL3 + 1] = self.atol
            c[K.C_G], c[K.C_GROUND] = self.g, self.ground
            c[K.C_CDS_D], c[K.C_J_D], c[K.C_CDS_M], c[K.C_J_M] = st.cds_d, st.j_d, st.cds_m, st.j_m
            c[K.C_OUT_DT] = self.output_dt if self.output_dt > 0 else 1.0
            c[K.C_OUT_INTERP] = 1.0 if self.output_interp else 0.0
            c[K.C_RECORD] = 1.0 if self.record else 0.0
            c[K.C_ATM_FLOOR] = self.atm_floor
            c[K.C_KINK_STEPS] = float(self.kink_min) if self.kink_steps else -1.0
            c[K.C_S_NOSE] = st.s_nose
            c[K.C_STOP] = stop
            tabs = self.atm.kernel_tables() if own else node_tables(self.atm)
            c[K.C_ATM_S0], c[K.C_ATM_INV_STEP], c[K.C_ATM_TOP], c[K.C_ATM_ZMIN] = tabs[1:]
            hit = (c, tabs[0], (self.mission.aero_full.kernel_table, self.mission.aero_nose.kernel_table),
                   self.mission, self.atm)
            if own:
                if len(_KCONST) >= 256:
                    _KCONST.clear()
                _KCONST[key] = hit
        self._kconst = hit[0].copy()     # the kernel writes its per-call entries (C_T_UNTIL, C_GRAZE)
        self._katm, self._kaero = hit[1], hit[2]
        # the timer's committed commands the kernel executes (kernel.staging), their states
        self._evbuf = np.zeros((n, K.N_EV, K.N_OUT))
        # the timer's sensor model as data (TimerBank.sampling_plan, kernel.sampling): the lanes whose
        # quiet accelerometer samples the kernel takes, their sample counts (_sint), rates, bias,
        # noise and closing level (_sflt), the noise draws (read-only; none here until a plan gives them)
        self._nbuf = _NO_NOISE
        self._samples_any = hasattr(self.timer, "sampling_plan") and self._timer_samples()
        rows = self.BUFFER_ROWS
        if self.output_interp:
            rows = max(rows, int(math.ceil(min(self.max_step, self.t_max) / self.output_dt)) + 8)
        self._outbuf = np.zeros((n, rows if self.output_interp else 1, K.N_OUT))
        self._recbuf = np.zeros((n, self.BUFFER_ROWS if self.record else 1, K.N_OUT))
        self._out_store: dict = {}

    def _timer_samples(self) -> bool:
        """Whether any lane's accelerometer is sampled (the bank says so, or its sample rates)."""
        said = getattr(self.timer, "sampled_any", None)
        if said is not None:
            return bool(said)
        rate = getattr(self.timer, "sample_rate_hz", None)
        return rate is not None and bool((rate > 0).any())

    #: the history has no encoding as data: the kernel calls it back (one thread)
    python_rule = property(lambda self: self._py is not None)

    def _kcall(self, fn, *args):
        """A compiled entry point; with a Python rule, its callback active (this thread)."""
        if self._py is None:
            return K.call(fn, *args)
        with K.python_rule(self._py):
            return K.call(fn, *args)

    def _watch(self):
        """The timer's watch level and direction into the kernel's arrays."""
        if self.timer is None:
            return
        level, direc = self.timer.watch_level_g()
        self._level[:] = level
        self._direc[:] = direc

    def _kernel_aux_block(self, t, y, idx, need_qdot, fresh=False):
        """The kernel's right-hand side at (t, y) for lanes idx: (dy (4, m), aux (m, N_AUX)).
        ``fresh``: t and y are C-contiguous float arrays of shapes (m,) and (4, m) (this class's
        calls: :meth:`_lanes_now`, or a lone lane's own rows), handed to the kernel as they are (it
        only reads them)."""
        idx = np.ascontiguousarray(idx, dtype=np.int64)
        m = idx.size
        if fresh:
            te, yy = t, y
        else:
            # fresh writable C arrays (a read-only one, or the F-ordered columns ``y[:, idx]`` of the
            # state, would be another compiled signature)
            te = per_lane(t, m)
            yy = np.array(y, dtype=float, order="C").reshape(4, m)
        dy = np.empty((4, m))
        out = np.empty((m, K.N_AUX))
        self._watch()
        self._kcall(K.aux_at, idx, te, yy, self.phase, self.mass, self.area, self.dscale, self.t_dls, self.t_dfill, self.t_mls,
                 self.t_mfill, self._t_arm_row, self._t_sep_row,
                 self._level, self._hkind, self._hoff, self._hP, self._kconst, self._katm, self._kaero[0],
                 self._kaero[1], bool(need_qdot), dy, out)
        self.n_rhs_lanes += m
        return dy, out

    def _kernel_aux(self, t, y, idx, need_qdot):
        dy, out = self._kernel_aux_block(t, y, idx, need_qdot)
        return dy, self._aux_dict(out, need_qdot)

    @staticmethod
    def _aux_dict(out, need_qdot=False) -> dict:
        """The kernel's aux block (m, N_AUX) as a dict of the lanes' values per quantity."""
        aux = {"q_pa": out[:, K.A_Q], "mach": out[:, K.A_MACH], "reynolds_per_m": out[:, K.A_RE],
               "ax_g": out[:, K.A_AX], "ca": out[:, K.A_CA], "ca_min": out[:, K.A_CMIN], "ca_max": out[:, K.A_CMAX],
               "ca_nom": out[:, K.A_CNOM]}
        if need_qdot:
            aux["qdot"] = out[:, K.A_QDOT]
        return aux

    def _sampling_plan(self):
        """The timer's sensor model as data into the kernel's arrays (``TimerBank.sampling_plan``):
        returns the bank's next times apart from the samples the kernel may take, or None when it
        takes none (the bank's own next times hold)."""
        if not self._can_sample:
            return None
        sint, sflt, noise, next_s = self.timer.sampling_plan()
        if not sint[0].any():
            self._sint[0] = 0
            return None
        self._sint[:] = sint
        self._sflt[:] = sflt
        self._nbuf = noise
        return next_s

    def _took_samples(self):
        """Tell the timer of the quiet samples the kernel took in its last call (its sample counts)."""
        on = np.nonzero(self._sint[0])[0]
        if on.size:
            self.timer.took_samples(on, self._sint[1, on])

    def _external_stop(self, timer_next=None):
        """Per lane, into ``_t_stop``: the next time only Python can handle (timer, canopy schedule,
        time-event outputs, t_max); the rule's own breakpoints are the kernel's, and so are the
        accelerometer samples it takes (``timer_next``: the timer's next times without them)."""
        tn = self._t_stop
        if self.n == 1:
            tn[0] = self._external_stop_one(timer_next)
            return tn
        if self.output_interp or self.output_dt <= 0:
            tn[:] = self.t_max
        else:
            np.minimum(self.t_out, self.t_max, out=tn)
        self.stages.next_time_s(tn)
        if self.timer is not None:
            nt = self.timer.next_time_s() if timer_next is None else timer_next
            if self._can_commit:
                # a lane with a committed command pending: the timer's next deadline is the
                # kernel's to execute (cmd_sep / cmd_cd), not a return to Python
                nt = np.where(np.minimum(self._cmd_sep, self._cmd_cd) < np.inf, np.inf, nt)
            np.minimum(tn, nt, out=tn)
        return tn

    def _external_stop_one(self, timer_next):
        """:meth:`_external_stop` of a lone lane, in numbers: the same minima (:func:`fmin`, numpy's
        minimum of two numbers)."""
        v = self.t_max if self.output_interp or self.output_dt <= 0 else fmin(float(self.t_out[0]), self.t_max)
        v = fmin(v, self.stages.next_time_one())
        if self.timer is not None:
            nt = float((self.timer.next_time_s() if timer_next is None else timer_next)[0])
            if self._can_commit and fmin(float(self._cmd_sep[0]), float(self._cmd_cd[0])) < math.inf:
                nt = math.inf
            v = fmin(v, nt)
        return v

    def _run_kernel(self, t_until):
        stalled, last, last_t = 0, None, None
        c = self._kconst
        one = self.n == 1
        while True:
            if one:         # a lone lane: the same decisions in numbers (_after_call_one)
                if self.done[0] or not self.t[0] < t_until - TIME_TOL_S:
                    return self
                idx = np.zeros(1, np.intp)
            else:
                idx = np.nonzero(~self.done & (self.t < t_until - TIME_TOL_S))[0]
                if idx.size == 0:
                    return self
            samp_next = self._sampling_plan()
            self._external_stop(samp_next)
            self._watch()
            if self._can_arm:
                arms, self._tclk[:] = self.timer.arming_plan()
                self._arm_mode[:] = arms
            c[K.C_T_UNTIL] = t_until
            c[K.C_GRAZE] = self.GRAZE_BAND_G
            tk = time.perf_counter()
            step = K.advance if self._py is None and idx.size > 1 else K.advance_serial
            self._kcall(step, idx, self._fblk, self._iblk, self._bblk, self.stages.block, self.phase, self._evbuf,
                        self._nbuf, self._hkind, self._hoff, self._hP, c, self._katm, self._kaero[0], self._kaero[1],
                        self._outbuf, self._recbuf)
            self.kernel_s += time.perf_counter() - tk
            if step not in _COMPILE_NOTED:
                _note_compilation(step, time.perf_counter() - tk)
            if samp_next is not None:
                self._took_samples()
            self.n_steps = int(self._lane_steps[0] if self.n == 1 else self._lane_steps.max())
            self._drain()
            if one:
                if self._ev_flag[0]:
                    self._kernel_commands_one(idx)
                stalled, last_t = self._after_call_one(idx, stalled, last_t)
                continue
            hit = idx[self._ev_flag[idx] != 0]
            if hit.size == 1:
                self._kernel_commands_one(hit)
            elif hit.size:
                self._kernel_commands(hit)
            r = self._reason[idx]
            seen = np.bincount(r, minlength=_N_REASONS)      # which reasons came back at all
            if seen[K.R_ERROR]:
                raise self._left_model(int(idx[r == K.R_ERROR][0]))
            if seen[K.R_TIME]:
                tl = idx[r == K.R_TIME]
                due = tl[self._t_stop[tl] - self.t[tl] <= TIME_TOL_S]
                if due.size:
                    self._time_events(due)
                    stalled = stalled + 1 if np.array_equal(due, last) and np.array_equal(self.t[due], last_t) else 0
                    last, last_t = due, self.t[due].copy()
                    if stalled > 1000:
                        raise self._stalled(int(due[0]))
            if seen[K.R_SAMPLE]:       # a sample the switch decides (kernel.sampling): at its time, as before
                self._time_events(idx[r == K.R_SAMPLE])
            for code, name in _STATE_EVENTS:
                if seen[code]:
                    self._state_event(name, idx[r == code])
            if seen[K.R_JUMP]:
                self._jumped(idx[r == K.R_JUMP])

    def _left_model(self, i) -> RuntimeError:
        return RuntimeError(f"flight kernel: lane {i} left the model at t = {self.t[i]:.6g} s (altitude "
                            f"{self.y[0, i]:.6g} m outside the atmosphere table or a non-finite state)")

    def _stalled(self, i) -> RuntimeError:
        return RuntimeError(f"integrator stalled at t = {self.t[i]!r} s on lane {i}: a time event at "
                            f"{self._t_stop[i]!r} s is never consumed")

    def _jumped(self, lanes):
        """The kernel saw A_x jump through the watch level on ``lanes``: a crossing there, told the timer."""
        level, direc = self.timer.watch_level_g()
        self._handle_timer_events(self.timer.on_crossing(lanes, self.t[lanes].copy(), direc[lanes].copy()))

    def _after_call_one(self, idx, stalled, last_t):
        """What the rest of :meth:`_run_kernel`'s loop does after a kernel call, for a lone lane
        (``idx``: its index array): the reason it came back, judged as a number. Returns the stall
        count and the time of the last time event taken (the loop's own detection of a time event
        that is never consumed)."""
        r = int(self._reason[0])
        if r == K.R_ERROR:
            raise self._left_model(0)
        if r == K.R_TIME:
            if self._t_stop[0] - self.t[0] <= TIME_TOL_S:
                self._time_events(idx)
                t_now = float(self.t[0])
                stalled = stalled + 1 if t_now == last_t else 0
                last_t = t_now
                if stalled > 1000:
                    raise self._stalled(0)
        elif r == K.R_SAMPLE:
            self._time_events(idx)
        elif r in _STATE_EVENT_NAME:
            self._state_event(_STATE_EVENT_NAME[r], idx)
        elif r == K.R_JUMP:
            self._jumped(idx)
        return stalled, last_t


    def _drain(self):
        """Hand the kernel's buffered outputs and recorded steps to Python."""
        if self.output_interp:
            on = self._out_n
            lanes = np.nonzero(on)[0]
            if lanes.size and self.on_output is None:
                # no callback: keep the states (output_table) as arrays, one block per drain
                for i in lanes:
                    self._out_store.setdefault(int(i), []).append(self._outbuf[i, :on[i]].copy())
                self.n_outputs += int(on[lanes].sum())
            elif lanes.size:
                buf = self._outbuf
                for r in range(int(on[lanes].max())):
                    ln = lanes[on[lanes] > r]
                    rows = buf[ln, r]
                    self.n_outputs += ln.size
                    self.on_output(ln, rows[:, K.O_T].copy(), self._out_dict(ln, rows))
            on[lanes] = 0
        if self.record:
            rn = self._rec_n
            lanes = np.nonzero(rn)[0]
            for i in lanes:
                for row in self._recbuf[i, :rn[i]]:
                    self.rows[i].append(self._row_tuple(row))
            rn[lanes] = 0

    @staticmethod
    def _row_tuple(row):
        """A recorded step (the rows of :meth:`trajectory`) from a kernel row (output layout)."""
        o = 6
        return (row[K.O_T], row[K.O_H], row[K.O_V], row[K.O_GAM], row[K.O_X], row[o + K.A_MACH], row[o + K.A_RE],
                row[o + K.A_Q], row[o + K.A_AX], row[o + K.A_CA], row[o + K.A_CMIN], row[o + K.A_CNOM],
                row[o + K.A_CMAX], int(row[K.O_PHASE]))

    def output_table(self, lane=0) -> dict:
        """The interpolated output states of one lane (``output_dt_s`` with ``output_interpolate``
        and no ``on_output`` callback) as a dict of arrays: t_s, the state, the aux quantities."""
        blocks = self._out_store.get(int(lane), [])
        rows = np.concatenate(blocks) if blocks else np.zeros((0, K.N_OUT))
        out = self._out_dict(None, rows)
        out["t_s"] = rows[:, K.O_T].copy()
        return out

    @staticmethod
    def _out_dict(lanes, rows):
        out = {f: rows[:, col].copy() for f, col in _ROW_COLUMN.items() if f != "phase"}
        out["phase"] = rows[:, K.O_PHASE].astype(np.int8)
        return out

    def rhs(self, t, y, idx, need_qdot=False):
        """Derivatives (4, m) and the auxiliary quantities at (t, y) for lanes idx (the kernel's
        right-hand side)."""
        return self._kernel_aux(t, y, idx, need_qdot)

    atm_floor = -4000.0
    #: end a step at the aero tables' next row when it would cross one (kernel.tables.kink_times)
    kink_steps = True
    #: ... a row whose kink strength (``AeroTable.kernel_table`` row 4) is at least this: weaker
    #: kinks stay inside a step, which the error control accepts. Measured (1,000 lanes, rtol 1e-8,
    #: right-hand sides per trajectory): no kink steps 1,376; every row 1,275; 1e-5 1,113; 1e-4 942;
    #: 3e-4 846; 5e-4 846; 2e-3 905; 1e-2 1,075; q at deployment within 0.023 psf and arming
    #: within 2 us of DOP853 rtol 1e-10 at 5e-4 (docs/kernel.md)
    kink_min = 5e-4

    def _lanes_now(self, idx):
        """(t, y) of the lanes ``idx`` (integer indices) now: new C-contiguous arrays (m,), (4, m)."""
        return self.t.take(idx), self.y.take(idx, axis=1)

    def aux_now(self, idx, need_qdot=False):
        """The auxiliary quantities (Mach, Reynolds number, q, A_x, C_A and its bounds, ...) of the
        lanes ``idx`` at their current state, as a dict of arrays (what the simulator node
        publishes beside the state)."""
        return self._aux_dict(self._kernel_aux_block(*self._lanes_now(idx), idx, need_qdot, True)[1], need_qdot)

    GRAZE_BAND_G = 1.0     # look inside a step when both ends are this close below/above the g-switch level

    @staticmethod
    def _crossed(g0, g1, d):
        return ((d > 0) & (g0 < 0) & (g1 >= 0)) | ((d < 0) & (g0 > 0) & (g1 <= 0))

    def run(self, t_until: float = math.inf):
        """Advance every lane until it is done (or reaches ``t_until``). Returns self.

        Python's cyclic garbage collector is paused meanwhile (:func:`gc_paused`)."""
        was = gc.isenabled()           # gc_paused, inline (a context manager's calls cost ~3 us a flight)
        gc.disable()
        try:
            return self._run_kernel(float(t_until))
        finally:
            if was:
                gc.enable()

    def _record(self, idx, aux):
        for k, i in enumerate(idx):
            self.rows[i].append((self.t[i], *self.y[:, i], aux["mach"][k], aux["reynolds_per_m"][k],
                                 aux["q_pa"][k], aux["ax_g"][k], aux["ca"][k], aux["ca_min"][k],
                                 aux["ca_nom"][k], aux["ca_max"][k], int(self.phase[i])))

    # ----------------------------------------------------------------- event handling
    def add_event(self, name: str, detail: str = "", lanes=None) -> None:
        """Record the event ``name``, one the flight does not raise itself (the simulator node's
        ``fault``), at the lanes ``lanes`` (default: all) at their current time and state, like
        the flight's own events (the event log; ``ev_t`` / ``ev_state``, whose entry for ``name``
        is made at its first occurrence)."""
        idx = np.arange(self.n) if lanes is None else np.asarray(lanes, dtype=np.int64)
        if name not in _EVENT_ROW and name not in self.ev_t:
            self.ev_t[name] = np.full(self.n, np.nan)
            self.ev_state[name] = {f: np.full(self.n, np.nan) for f in STATE_FIELDS}
        self._event(idx, name, self.t[idx].copy(), detail)

    def _event(self, idx, name, t, detail=""):
        if len(idx) == 0:
            return
        tn, yn = self._lanes_now(idx)
        out = self._kernel_aux_block(tn, yn, idx, False, True)[1]
        st = np.empty((len(STATE_FIELDS), len(idx)))
        st[:4] = yn
        st[4:11] = out[:, _AUX_STATE].T                 # the aux quantities of the state
        st[11] = self.phase[idx]
        self._log_event(name, idx, per_lane(t, len(idx)), detail, st, np.isnan(self._first_t(name)[idx]))
        if self.record:
            self._record(idx, self._aux_dict(out))

    def _log_event(self, name, idx, t, detail, st, first):
        """The event ``name`` of lanes idx at times t (one per lane) with its state ``st`` (a fresh
        (len(STATE_FIELDS), m) block, the log entry keeps it): the first occurrences (mask
        ``first``) into ev_t / ev_state, and the log entry."""
        k = _EVENT_ROW.get(name)
        if k is not None and len(idx) == 1:     # one lane: the same assignments by number
            if first[0]:
                i = idx[0]
                self._ev_t_block[k, i] = t[0]
                self._ev_state_block[k, :, i] = st[:, 0]
            self.log.append((idx.copy(), t, name, detail, EventState(st)))
            return
        fi = idx[first]
        if k is not None:
            self._ev_t_block[k, fi] = t[first]
            self._ev_state_block[k][:, fi] = st[:, first]
        else:                   # an event a caller added to the tables (the simulator node's fault)
            self.ev_t[name][fi] = t[first]
            for j, f in enumerate(STATE_FIELDS):
                self.ev_state[name][f][fi] = st[j, first]
        self.log.append((idx.copy(), t, name, detail, EventState(st)))

    def _state_event(self, name, idx):
        t = self.t[idx].copy()
        if name == "touchdown":
            self.phase[idx] = PH_LANDED
            self._event(idx, "touchdown", t)
            self.done[idx] = True
        elif name == "peak_q":
            self.peak_found[idx] = True
            self._event(idx, "peak_q", t)
        elif name == "gswitch":
            level, direc = self.timer.watch_level_g()
            d = direc[idx].copy()
            self._handle_timer_events(self.timer.on_crossing(idx, t, d))

    def _time_events(self, idx):
        t = self.t[idx].copy()
        self.k1_ok[idx] = False
        if self.timer is not None:
            # A_x just before the event: a jump of the control at a breakpoint (or any other
            # discontinuity here) may take A_x through the g-switch level (see _check_jumps)
            ax_left = self._kernel_aux_block(t - 1e-9, self.y.take(idx, axis=1), idx, False, True)[1][:, K.A_AX]
        if self.timer is not None:
            nt = self.timer.next_time_s()[idx]
            due = nt <= t + TIME_TOL_S
            if due.any():
                j = idx[due]
                ax = self.aux_now(j)["ax_g"]
                self._handle_timer_events(self.timer.on_time(j, self.t[j].copy(), ax))
        for name in CANOPY_EVENTS:
            j = self.stages.due(name, idx, t, TIME_TOL_S)
            if j.size:
                self._chute_event(name, j)
        # output instants as time events (interpolated outputs are the kernel's dense outputs, which
        # emit an instant at a stop too, in the next step: taking it here kept it out of the table)
        due = self.t_out[idx] <= t + TIME_TOL_S
        if not self.output_interp and due.any():
            j = idx[due]
            self.n_outputs += j.size
            if self.on_output is not None:
                self.on_output(j, self.t[j].copy(), self._output_aux(j, self.y[:, j], self.aux_now(j)))
            self.out_k[j] = np.floor(self.t[j] / self.output_dt + 1e-9).astype(np.int64) + 1
            self.t_out[j] = self.out_k[j] * self.output_dt
        due = self.t_max <= t + TIME_TOL_S
        if due.any():
            j = idx[due]
            self._event(j, "timeout", self.t[j].copy())
            self.done[j] = True
        if self.timer is not None:
            self._check_jumps(idx, ax_left)

    def _check_jumps(self, idx, ax_left):
        """A_x jumped through the g-switch level at this instant (the control or the configuration
        changed): that is a crossing at this instant, reported to the timer like any other."""
        live = ~self.done[idx]
        if not live.any():
            return
        j, axl = idx[live], ax_left[live]
        level, direc = self.timer.watch_level_g()
        d = direc[j].astype(float)
        if not d.any():
            return
        axr = self.aux_now(j)["ax_g"]
        cr = self._crossed(axl - level[j], axr - level[j], d)
        if cr.any():
            self._handle_timer_events(self.timer.on_crossing(j[cr], self.t[j[cr]].copy(), d[cr]))

    def _output_aux(self, lanes, y, aux):
        aux = dict(aux)
        aux.update(altitude_m=y[0], velocity_mps=y[1], flight_path_angle_rad=y[2], downrange_m=y[3],
                   phase=self.phase[lanes].copy())
        return aux

    def _handle_timer_events(self, events):
        """Apply the timer's events in time order, vectorised over lanes per kind."""
        if not events:
            return
        self.timer_events.extend(events)
        i = 0
        while i < len(events):            # runs of equal kind keep the per-lane order
            j = i
            while j < len(events) and events[j].kind == events[i].kind:
                j += 1
            kind = events[i].kind
            lanes = np.array([e.lane for e in events[i:j]], dtype=np.intp)
            tf = np.array([e.t_s for e in events[i:j]], dtype=float)
            if kind == "armed":
                self._event(lanes, "armed", tf)
                if self._can_commit:
                    self._commit(lanes)
            elif kind == "separation":
                self.apply_separation(lanes, tf)
            elif kind == "chute":
                self.apply_chute(lanes, tf)
            i = j

    #: hand an armed lane's committed commands to the kernel (False: every command via Python;
    #: the same flight bit for bit, tests/test_kernel.py)
    commit_commands = True
    _can_commit = property(lambda self: self.commit_commands and hasattr(self.timer, "committed_commands_s"))
    #: ... and arm a lane at a located crossing when the timer's arming plan says the crossing arms
    #: it (``TimerBank.arming_plan``; same switch)
    _can_arm = property(lambda self: self.commit_commands and hasattr(self.timer, "arming_plan"))
    #: ... and take the quiet samples of a sampled accelerometer in the kernel (``TimerBank.sampling_plan``;
    #: same switch; only a bank with a sampled lane gives a plan)
    _can_sample = property(lambda self: self.commit_commands and self._samples_any)

    def _commit(self, lanes):
        """The armed ``lanes``' committed commands (the timer's, fixed once armed) into the kernel,
        which executes them itself (:mod:`nrv_sim.kernel.staging`): the separation always, the
        chute command when the flight ends there (later ones need the canopy schedule: Python's)."""
        sep, cd = self.timer.committed_commands_s(lanes)
        live = ~self.done[lanes] & (self.timer.watch_level_g()[1][lanes] == 0)
        self._cmd_sep[lanes[~live]] = np.inf
        self._cmd_cd[lanes[~live]] = np.inf
        K.staging.commit(np.ascontiguousarray(lanes[live], dtype=np.int64), sep[live], cd[live], self.phase,
                         self._kconst, self._cmd_sep, self._cmd_cd)

    def _kernel_commands(self, hit):
        """What the kernel handled itself in its last call (lanes ``hit``): the peak dynamic
        pressure, the arming at a crossing and the timer's committed commands. The event table
        from the states it recorded (each lane's events in time order), the chute command's
        staging, and the timer told: of the crossing (it arms there) and of the time reached (it
        fires the same commands at the same times). Both are checked."""
        f = self._ev_flag[hit]
        self._ev_flag[hit] = 0
        armed, peak, sep, chute = ((f & (1 << b)) != 0 for b in (K.EV_ARMED, K.EV_PEAK_Q, K.EV_SEPARATION, K.EV_CHUTE))
        evb = self._evbuf
        late_peak = peak & armed         # a peak after the arming is logged after it
        if late_peak.any():
            late_peak &= evb[hit, K.EV_PEAK_Q, K.O_T] >= evb[hit, K.EV_ARMED, K.O_T]
        for name, row, m in (("peak_q", K.EV_PEAK_Q, peak & ~late_peak), ("armed", K.EV_ARMED, armed),
                             ("peak_q", K.EV_PEAK_Q, late_peak)):
            if m.any():
                self._row_event(name, hit[m], evb[hit[m], row])
        a_l = hit[armed]
        events = []
        if a_l.size:
            events = self.timer.on_crossing(a_l, evb[a_l, K.EV_ARMED, K.O_T].copy(), np.ones(a_l.size))
        s_l, c_l = hit[sep], hit[chute]
        if s_l.size:
            self._row_event("separation", s_l, evb[s_l, K.EV_SEPARATION])
        if c_l.size:
            rows = evb[c_l, K.EV_CHUTE]
            self._row_event("chute_deploy", c_l, rows)
            self.stages.chute_command(c_l, rows[:, K.O_T].copy())
        cmd = sep | chute
        if cmd.any():
            h = hit[cmd]
            last = np.where(chute[cmd], evb[h, K.EV_CHUTE, K.O_T], evb[h, K.EV_SEPARATION, K.O_T])
            events = events + self.timer.on_time(h, last)
        if not events:
            return
        executed = {}
        for kind, lanes_k, row in (("armed", a_l, K.EV_ARMED), ("separation", s_l, K.EV_SEPARATION),
                                   ("chute", c_l, K.EV_CHUTE)):
            executed.update(((kind, i), t) for i, t in zip(lanes_k.tolist(), evb[lanes_k, row, K.O_T].tolist()))
        self._told(events, executed)

    def _told(self, events, executed: dict) -> None:
        """The timer's events of a kernel call: kept, and checked against what the kernel executed
        (``executed[(kind, lane)]`` = its time): every arming and command the timer reports must be
        one of them, at the same time within TIME_TOL_S. The kernel executes a command due within
        that tolerance at the state's time, which a step may have ended just before the deadline
        (the Python path fires it there too: everything due at <= t + TIME_TOL_S), while the
        timer stamps its event with the deadline."""
        self.timer_events.extend(events)
        for e in events:
            t = executed.get((e.kind, e.lane))
            if t is None or not abs(t - e.t_s) <= TIME_TOL_S:
                raise RuntimeError(f"lane {e.lane}: the timer's {e.kind} at {e.t_s!r} s is not what the kernel "
                                   "executed (its arming plan and committed commands)")

    def _kernel_commands_one(self, lane):
        """:meth:`_kernel_commands` for one lane (``lane``: its index array), in scalars: the same
        events in the same order, the same calls of the timer, the same checks."""
        i = int(lane[0])
        f = int(self._ev_flag[i])
        self._ev_flag[i] = 0
        armed, peak, sep, chute = bool(f & _BIT_ARMED), bool(f & _BIT_PEAK_Q), bool(f & _BIT_SEPARATION), bool(f & _BIT_CHUTE)
        E = self._evbuf[i]
        et = E[:, K.O_T].tolist()
        # every recorded event's state at once (N_EV, len(STATE_FIELDS), 1): a fresh block, whose
        # rows the log entries keep
        S = E.take(_ROW_STATE_COL, axis=1)
        t_arm, t_sep, t_cd = et[K.EV_ARMED], et[K.EV_SEPARATION], et[K.EV_CHUTE]
        late_peak = peak and armed and et[K.EV_PEAK_Q] >= t_arm   # a peak after the arming is logged after it
        if peak and not late_peak:
            self._row_event_one("peak_q", i, et[K.EV_PEAK_Q], S[K.EV_PEAK_Q], E, K.EV_PEAK_Q)
        if armed:
            self._row_event_one("armed", i, t_arm, S[K.EV_ARMED], E, K.EV_ARMED)
        if late_peak:
            self._row_event_one("peak_q", i, et[K.EV_PEAK_Q], S[K.EV_PEAK_Q], E, K.EV_PEAK_Q)
        t_last = np.array([t_cd if chute else t_sep]) if sep or chute else None
        in_one = armed and self._tell_until        # the crossing, then the time reached: one call
        events = []
        if in_one:
            events = self.timer.on_crossing_until(lane, np.array([t_arm]), _ONE, t_last)
        elif armed:
            events = self.timer.on_crossing(lane, np.array([t_arm]), _ONE)
        if sep:
            self._row_event_one("separation", i, t_sep, S[K.EV_SEPARATION], E, K.EV_SEPARATION)
        if chute:
            self._row_event_one("chute_deploy", i, t_cd, S[K.EV_CHUTE], E, K.EV_CHUTE)
            self.stages.chute_command(lane, np.array([t_cd]))
        if (sep or chute) and not in_one:
            events = events + self.timer.on_time(lane, t_last)
        if events:
            self._told(events, {(kind, i): t for kind, did, t in (("armed", armed, t_arm), ("separation", sep, t_sep),
                                                                  ("chute", chute, t_cd)) if did})

    def _row_event_one(self, name, i, t, st, E, row):
        """:meth:`_row_event` for one lane ``i``: the event at time ``t`` (a float) with its state
        ``st`` (len(STATE_FIELDS), 1), kept by the log entry, from the kernel's row ``E[row]``."""
        k = _EVENT_ROW[name]
        cur = self._ev_t_block[k, i]
        if cur != cur or cur == t:       # the first occurrence (the kernel wrote the separation time itself)
            self._ev_t_block[k, i] = t
            self._ev_state_block[k, :, i] = st[:, 0]
        self.log.append((np.array([i], np.intp), np.array([t]), name, "", EventState(st)))
        if self.record:
            self.rows[i].append(self._row_tuple(E[row]))

    def _row_event(self, name, idx, rows):
        """Log the event ``name`` of lanes idx from states the kernel recorded (rows: output layout)."""
        st = rows[:, _ROW_STATE].T.copy()
        t = rows[:, K.O_T].copy()
        # first occurrences (the kernel itself wrote the separation time, which its rules read)
        first = self._first_t(name)[idx]
        self._log_event(name, idx, t, "", st, np.isnan(first) | (first == t))
        if self.record:
            for i, row in zip(idx.tolist(), rows):
                self.rows[i].append(self._row_tuple(row))

    def _lateness(self, lanes, t_fire):
        late = self.t[lanes] - t_fire
        self.late_commands_s[lanes] = np.maximum(self.late_commands_s[lanes], np.where(late > 1e-9, late, 0.0))

    def apply_separation(self, lanes, t_fire):
        """Jettison of the aft section at the current time of ``lanes`` (commanded at t_fire)."""
        lanes = np.atleast_1d(np.asarray(lanes, dtype=np.intp))
        t_fire = np.broadcast_to(np.asarray(t_fire, float), lanes.shape)
        ok = self.stages.can_jettison(lanes) & ~self.done[lanes]
        lanes, t_fire = lanes[ok], t_fire[ok]
        if lanes.size == 0:
            return
        self._lateness(lanes, t_fire)
        self.stages.jettison(lanes)
        self.k1_ok[lanes] = False
        self._event(lanes, "separation", self.t[lanes].copy())
        if self.stop == "separation":
            self.done[lanes] = True

    def apply_chute(self, lanes, t_fire):
        """Chute command: the drogue's line stretch follows after the deployment lag."""
        lanes = np.atleast_1d(np.asarray(lanes, dtype=np.intp))
        t_fire = np.broadcast_to(np.asarray(t_fire, float), lanes.shape)
        ok = self.stages.can_deploy(lanes) & ~self.done[lanes]
        lanes, t_fire = lanes[ok], t_fire[ok]
        if lanes.size == 0:
            return
        self._lateness(lanes, t_fire)
        self._event(lanes, "chute_deploy", self.t[lanes].copy())
        self.stages.chute_command(lanes, self.t[lanes])
        self.k1_ok[lanes] = False
        if self.stop == "chute":
            self.done[lanes] = True

    def _chute_event(self, name, idx):
        t = self.t[idx]
        self.stages.canopy_event(name, idx, t, self.y[1, idx])
        self.k1_ok[idx] = False
        self._event(idx, name, t.copy())

    # ----------------------------------------------------------------- outputs
    def trajectory(self, lane=0) -> dict:
        """Recorded trajectory of one lane as a dict of arrays (record=True)."""
        cols = ("t_s", "altitude_m", "velocity_mps", "flight_path_angle_rad", "downrange_m", "mach",
                "reynolds_per_m", "q_pa", "ax_g", "ca", "ca_min", "ca_nom", "ca_max", "phase")
        rows = sorted(self.rows[lane], key=lambda r: r[0])
        arr = np.array(rows, float).reshape(-1, len(cols))
        return {c: arr[:, i] for i, c in enumerate(cols)}

    def events_of(self, lane=0) -> list[dict]:
        """The chronological event table of one lane (name, t_s, detail and the state)."""
        out = []
        for idx, tt, nm, det, st in self.log:
            for k in np.nonzero(idx == lane)[0]:
                out.append({"name": nm, "t_s": float(tt[k]), "detail": det, **{f: float(st[f][k]) for f in STATE_FIELDS}})
        return out
