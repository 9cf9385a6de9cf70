"""The kernel's numbers shared by its units: phase, return-reason and rule codes, and the layouts
of the arrays Python and the compiled code exchange (the auxiliary vector of one evaluation point,
the constants vector, an output row, the lane's parameter tuple), and whether the compiled code
can be cached. Nothing here is compiled."""
from __future__ import annotations

# ---------------------------------------------------------------------------- codes
PH_FULL, PH_NOSE, PH_DROGUE, PH_MAIN, PH_LANDED = 0, 1, 2, 3, 4

#: why a lane came back from advance()
#: (R_SAMPLE: an accelerometer sample that is not the kernel's to take, kernel.sampling)
R_RUNNING, R_TIME, R_GSWITCH, R_TOUCHDOWN, R_PEAK_Q, R_JUMP, R_BUFFER, R_DONE, R_ERROR, R_COMMAND, R_SAMPLE = range(11)
REASONS = ("running", "time", "gswitch", "touchdown", "peak_q", "jump", "buffer", "done", "error", "command", "sample")

# the events the kernel handles itself and records (kernel.staging): bits of ev_flag, rows of evbuf:
# the timer's committed commands, the peak dynamic pressure, and an arming at a located crossing
# (the timer's arming protocol as data, kernel.timing)
EV_SEPARATION, EV_CHUTE, EV_PEAK_Q, EV_ARMED = 0, 1, 2, 3
N_EV = 4
# what ends a flight (constant C_STOP): touchdown, the chute command, the separation
STOP_TOUCHDOWN, STOP_CHUTE, STOP_SEPARATION = 0.0, 1.0, 2.0

# history kinds (nrv_sim.kernel_rules writes them; K_PY: a rule only Python can express, called
# back per evaluation, see rules.python_rule)
K_BOUNDS, K_SIN2, K_PWF, K_TAB, K_PHASE, K_BANG, K_PY = 0, 1, 2, 3, 4, 5, 6

# aux vector layout (one evaluation point)
A_Q, A_MACH, A_RE, A_AX, A_CA, A_CMIN, A_CNOM, A_CMAX, A_QDOT = range(9)
N_AUX = 9

# constants vector layout
(C_RTOL, C_MAX_STEP, C_ATOL0, C_ATOL1, C_ATOL2, C_ATOL3, C_G, C_GROUND, C_CDS_D, C_J_D, C_CDS_M, C_J_M, C_OUT_DT, C_OUT_INTERP, C_RECORD, C_T_UNTIL, C_ATM_FLOOR, C_ATM_S0, C_ATM_INV_STEP, C_ATM_TOP, C_ATM_ZMIN, C_GRAZE, C_KINK_STEPS, C_S_NOSE, C_STOP) = range(25)
N_CONST = 25

# output row layout: t, h, V, gamma, x, phase, then the aux vector
O_T, O_H, O_V, O_GAM, O_X, O_PHASE = range(6)
N_OUT = 6 + N_AUX

# lane parameter tuple fields (physics.lane_params)
L_PHASE, L_MASS, L_AREA, L_DSCALE, L_TDLS, L_TDFILL, L_TMLS, L_TMFILL, L_TARM, L_TSEP, L_LEVEL, L_KIND, L_OFF = range(13)

# the per-lane blocks of a flight (nrv_sim.batch.Flight: one allocation each, a row per lane
# quantity), which the entry points take whole and read by row (four array arguments instead of
# forty: numba unboxes each array argument of a call, ~0.1 us apiece): floats ...
(F_T, F_H, F_DSCALE, F_T_OUT, F_C_AX, F_C_QDOT, F_LATE, F_MAX_Q, F_CLIPPED, F_LEVEL, F_T_STOP, F_CMD_SEP,
 F_CMD_CD) = range(13)
#: ... then the state (4 rows), k1 (4), the peak A_x per phase (4) and the canopy's share (4), the
#: arming plan's clock constants (4), the sampling plan's floats (4), and the first occurrence of
#: each event (nrv_sim.batch.EVENT_NAMES: "armed" is its row 1, "separation" its row 3)
F_Y, F_K1, F_MAX_AX, F_MAX_AX_CANOPY, F_TCLK, F_SFLT, F_EV = 13, 17, 21, 25, 29, 33, 37
F_T_ARM, F_T_SEP = F_EV + 1, F_EV + 3
#: ... integers (the sampling plan's 4 rows last) ...
I_OUT_K, I_DIREC, I_REASON, I_EV_FLAG, I_ARM_MODE, I_STEPS, I_RHS, I_OUT_N, I_REC_N, I_SINT = range(10)
#: ... flags ...
B_DONE, B_K1_OK, B_PEAK = range(3)
#: ... and the staging floats (nrv_sim.staging.Stages)
S_M_FULL, S_M_NOSE, S_MASS, S_AREA, S_T_DLS, S_T_DFILL, S_T_MLS, S_T_MFILL, S_FILL_STEP = range(9)

ROOT_TOL_S = 1e-10
TIME_TOL_S = 1e-12
NEVER = 1e300
# the atmosphere table's altitude coordinate: geopotential below Z_UPPER_M, shifted geometric above
R0_M = 6_356_766.0
Z_UPPER_M = 90_000.0
Z_SHIFT_M = 1_000.0


def _cache_usable() -> bool:
    """Whether numba has a writable place to cache the kernel's machine code (beside these
    sources, ``NUMBA_CACHE_DIR``, or the user-wide cache directory). With none, ``cache=True``
    would not compile at all (numba refuses the function when it is decorated), so the kernel is
    then compiled uncached in each process, which says so (``nrv_sim.batch``)."""
    try:
        from numba.core.caching import FunctionCache
        FunctionCache(_cache_usable)
        return True
    except (RuntimeError, OSError):
        return False


#: numba can cache the kernel somewhere (else every process compiles it)
CACHE_OK = _cache_usable()
#: the options of every compiled function (cached on disk, no GIL, numpy's float semantics)
JIT = dict(cache=CACHE_OK, nogil=True, error_model="numpy", fastmath=False)
