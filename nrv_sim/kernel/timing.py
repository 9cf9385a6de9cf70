"""The timer's deadlines, compiled: the arming protocol as data.

A lane whose next rising crossing of the watch level arms the timer at that instant (a continuous
g-switch without dwell, open, and a SAFE timer: ``TimerBank.arming_plan``) is armed by the kernel
itself at the located crossing: its deadlines are :func:`nrv_timers.core.fire_times_s` of the
crossing time and the lane's deadline constants (clock factor, tick, t_sep, t_cd), the very
function :class:`nrv_timers.core.TimerLogic` arms with, compiled here (it is plain scalar
arithmetic for this). The separation and chute commands then run as the timer's committed
commands (:mod:`nrv_sim.kernel.staging`). Python tells the timer of the crossing afterwards
(``TimerBank.on_crossing`` at the recorded time), which arms the lane with the same deadlines:
:class:`nrv_sim.batch.Flight` checks that the timer fires exactly what the kernel executed.

The functions are inlined into their caller (no cache of their own); the kernel's cache
fingerprint covers nrv_timers/core.py (:func:`nrv_sim.kernel.sources_fingerprint`).
"""
from __future__ import annotations

import types

from numba import njit

from nrv_timers import core as _timer

from .layout import JIT

_INLINE = dict(JIT, cache=False, inline="always")


def inline_from(fn, **callees):
    """``fn`` (a plain scalar function: the timer logic's, the accelerometer's) compiled to be inlined into the kernel:
    the same code object, its calls of the functions named in ``callees`` bound to their compiled
    versions (also used by :mod:`.sampling`)."""
    if callees:
        fn = types.FunctionType(fn.__code__, dict(fn.__globals__, **callees), fn.__name__)
    return njit(**_INLINE)(fn)


#: :func:`nrv_timers.core.tick_ceil_s`, compiled
tick_ceil = inline_from(_timer.tick_ceil_s)
#: :func:`nrv_timers.core.fire_times_s`, compiled: its call of ``tick_ceil_s`` bound to the
#: compiled :data:`tick_ceil`
fire_times = inline_from(_timer.fire_times_s, tick_ceil_s=tick_ceil)

#: the timer-logic source compiled into the kernel (part of the cache fingerprint)
SOURCES = (_timer.__file__,)
