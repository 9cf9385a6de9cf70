"""How fast this machine is right now, in two figures: the compiled right-hand side alone (the
kernel's own ``aux_at`` entry point over many lanes, one thread: the physics with no step
control, no events, no Python) and a fixed piece of plain Python (a loop of small function calls
and one-element numpy operations, the kind of work the Python around one flight is made of). The
Python loop does not depend on the project's code. The right-hand side does: it fell from ~131 to
~82 ns when session 18 took numba's reference counting out of it, so compare it only between runs
of the same kernel. This shared VM swings between fast and slow phases by
up to 2x (sessions 9-13); printed beside a benchmark's figures, these tell a change of the code
from a change of the machine. Prints figures; asserts nothing.

    python bench/machine_speed.py
"""
from __future__ import annotations

import time

import numpy as np


def rhs_ns(lanes: int = 200_000, repeats: int = 5) -> float:
    """ns per right-hand-side evaluation: the kernel's ``aux_at`` over ``lanes`` states spread
    along a 100 kft -> 20 kft entry (full vehicle, nominal C_A, one thread), median of
    ``repeats``."""
    import numba

    from nrv_sim import kernel as K
    from nrv_sim.batch import Flight
    from nrv_sim.config import load_mission
    m = load_mission()
    fl = Flight(m, lanes, stop="chute")
    idx = np.arange(lanes, dtype=np.int64)
    y = np.empty((4, lanes))
    y[0] = np.linspace(30480.0, 6096.0, lanes)
    y[1] = np.linspace(6900.0, 1500.0, lanes)
    y[2] = -0.4
    y[3] = 0.0
    te = np.zeros(lanes)
    dy = np.empty((4, lanes))
    out = np.empty((lanes, K.N_AUX))
    args = (idx, te, y, fl.phase, fl.mass, fl.area, fl.dscale, fl.t_dls, fl.t_dfill, fl.t_mls, fl.t_mfill,
            fl.ev_t["armed"], fl.ev_t["separation"], fl._level, fl._hkind, fl._hoff, fl._hP, fl._kconst, fl._katm,
            fl._kaero[0], fl._kaero[1], False, dy, out)
    prev = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        K.aux_at(*args)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            K.aux_at(*args)
            times.append(time.perf_counter() - t0)
    finally:
        numba.set_num_threads(prev)
    return 1e9 * float(np.median(times)) / lanes


def _step(a, i):
    a[0] = i * 0.5
    return a[0] + 1.0 if a[0] > 0.0 else 0.0


def python_ns(calls: int = 200_000, repeats: int = 5) -> float:
    """ns per iteration of a fixed plain-Python loop: a function call writing and reading one
    element of a small numpy array, a comparison and a float operation (median of ``repeats``)."""
    a = np.zeros(4)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        s = 0.0
        for i in range(calls):
            s += _step(a, i)
        times.append(time.perf_counter() - t0)
    return 1e9 * float(np.median(times)) / calls


def line() -> str:
    """The two figures as one line for a benchmark's output."""
    return (f"this machine now: the compiled right-hand side alone {rhs_ns():.0f} ns per evaluation (aux_at, one "
            f"thread); a fixed plain-Python loop {python_ns():.0f} ns per iteration (bench/machine_speed.py)")


if __name__ == "__main__":
    print(line())
