"""The compiled flight kernel: per-lane Dormand-Prince 5(4) with exact events (numba).

One lane = one trajectory. :func:`advance` steps every selected lane, in parallel over the
lanes (``prange``: each lane is independent, so the result is the same bit for bit for any
number of threads), until the lane reaches something only Python may handle:

- its stop time ``t_stop`` (the caller's: timer deadlines and the accelerometer samples the
  kernel does not take, canopy line stretch and full open, output instants when they are time
  events, t_max, t_until);
- an accelerometer sample that is not quiet (it starts a run or closes the switch: ``sampling``);
- a located state event: the g-switch crossing of the timer's watch level (with the graze
  check inside a step), touchdown, peak dynamic pressure;
- a jump of A_x through the watch level at a C_A history breakpoint;
- a full output or record buffer.

The units, split the way scipy's solve_ivp is (``_ivp/rk.py`` for the tableau and the dense
output, ``ivp.py`` for the events), each compiled with ``@njit(cache=True)``:

==============  ===========================================================================
``layout``      codes and array layouts shared with Python (nothing compiled)
``tableau``     the Dormand-Prince 5(4) coefficients, continuous extension, error norm and
                step-size controller (no physics)
``step``        one step of one lane: the tableau's stages through the right-hand side
``tables``      ``np.interp`` for one value, the C_A bounds tables, the atmosphere's node tables
                (and the prefetch of the rows a step will read)
``rules``       the C_A rules from their data (and the callback of a rule only Python can express)
``parachute``   the canopy drag area (Knacke's filling-time law)
``physics``     the right-hand side: the paper's Eq. (1) with the atmosphere, aero, rule, canopy
``events``      the event functions, the graze samples, the Illinois location to 1e-10 s
``outputs``     the dense outputs within a step, the per-phase peak loads, the recorded step
``staging``     the jettison, and the timer's committed commands executed in the kernel
``timing``      the timer's deadlines (``nrv_timers.core.fire_times_s`` compiled): the arming
                of a lane at a located crossing, the arming protocol as data
``sampling``    the accelerometer's quiet samples (``nrv_sim.accelerometer.quiet_sample``
                compiled): the sensor model as data
``lane``        the per-lane loop and the entry points ``advance``, ``advance_serial``, ``aux_at``
==============  ===========================================================================

Staging (the canopy schedule, the chute command of a flight that flies on), the timer protocol
and the event table are Python, between kernel calls: :mod:`nrv_sim.staging`,
:mod:`nrv_timers.core`, :class:`nrv_sim.batch.Flight`; the kernel executes what the timer gives
it as data: its watch level, the arming at a crossing (with the timer's own deadline function,
``timing``) and its committed commands (``staging``). Nothing here imports rclpy.

numba checks a cached function against its own source file only, so machine code compiled with a
callee from another unit would be loaded stale after that unit changed. The package therefore
keeps a fingerprint of all its sources (and of :mod:`nrv_sim.units`, whose constants are compiled
in) beside the cache and flushes every unit's cache when it differs (:func:`ensure_fresh_cache`).
"""
from __future__ import annotations

import hashlib
import sys
import warnings
from pathlib import Path

from numba.core.errors import NumbaWarning

from ..errors import InputError
from ..outputs import write_text

# the K_PY branch's object-mode block takes the GIL when a Python rule is called back; numba says
# so at compile time for every entry point. Python-rule flights step on the serial entry point;
# every other lane never enters the block and runs in parallel as before.
warnings.filterwarnings("ignore", message="Code running in object mode won't allow parallel execution",
                        category=NumbaWarning)

from . import events, lane, layout, outputs, parachute, physics, rules, sampling, staging, step, tableau, tables, timing  # noqa: E402
from .lane import advance, advance_serial, aux_at  # noqa: E402,F401
from .layout import *  # noqa: E402,F401,F403
from .rules import python_rule  # noqa: E402,F401

#: the compiled units, in dependency order (their sources make the cache fingerprint)
UNITS = (layout, tableau, tables, rules, parachute, physics, step, events, outputs, staging, timing, sampling, lane)
#: the compiled entry points Python calls (kernel_warm compiles them; Flight notes a compilation)
DISPATCHERS = (advance, advance_serial, aux_at, staging.jettison, staging.commit)
#: the fingerprint file beside the cache of the entry points
STAMP_NAME = "nrv_kernel_sources.sha256"


def dispatchers() -> list:
    """Every compiled function of the units."""
    from numba.core.registry import CPUDispatcher
    out = []
    for m in UNITS:
        out.extend(v for k, v in vars(m).items() if isinstance(v, CPUDispatcher) and v.__module__ == m.__name__)
    return out


def sources_fingerprint() -> str:
    """sha256 of the units' sources, of nrv_sim/units.py (constants compiled into the code), of
    the timer logic's deadlines (nrv_timers/core.py, compiled in by :mod:`timing`) and of the
    accelerometer's sample rule (nrv_sim/accelerometer.py, compiled in by :mod:`sampling`)."""
    h = hashlib.sha256()
    for p in ([Path(m.__file__) for m in UNITS] + [Path(__file__).resolve().parent.parent / "units.py"]
              + [Path(f) for f in timing.SOURCES + sampling.SOURCES]):
        h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def ensure_fresh_cache() -> bool:
    """Flush the cache of every unit when the sources' fingerprint is not the one the cache was
    written with; returns True when it flushed. A cache folder that cannot be written is left as
    it is (numba then compiles in the process, as for any unusable cache)."""
    cache = getattr(advance, "_cache", None)
    path = getattr(cache, "_cache_path", None)
    if not path:
        return False
    stamp = Path(path) / STAMP_NAME
    want = sources_fingerprint()
    try:
        if stamp.read_text().strip() == want:
            return False
    except (OSError, UnicodeDecodeError):
        pass
    try:
        for d in dispatchers():
            d._cache.flush()          # numba's own index writer: an empty index, entries recompiled
        # after the flush (atomically): a process that sees the new stamp sees no stale entry
        write_text(stamp, want + "\n", "the kernel cache's source fingerprint")
    except (OSError, InputError):
        return False
    return True


ensure_fresh_cache()

_CACHE_BROKEN: list = []


def call(entry, *args):
    """Call a compiled entry point; an unreadable cache (truncated or foreign files) is not an
    error: say so once on stderr, drop the cache of every kernel function and compile."""
    try:
        return entry(*args)
    except Exception as e:  # noqa: BLE001 - numba's cache loader raises whatever unpickling raises
        if _CACHE_BROKEN or not _is_cache_error(e):
            raise
        _CACHE_BROKEN.append(e)
        from numba.core.caching import NullCache
        print(f"nrv_sim: the flight kernel's cache ({entry.stats.cache_path}) is unreadable "
              f"({type(e).__name__}: {e}); compiling without it", file=sys.stderr)
        for v in dispatchers():
            v._cache = NullCache()
        return entry(*args)


def _is_cache_error(e) -> bool:
    import pickle
    tb = e.__traceback__
    while tb is not None:
        if tb.tb_frame.f_code.co_filename.endswith("caching.py"):
            return True
        tb = tb.tb_next
    return isinstance(e, (pickle.UnpicklingError, EOFError))
