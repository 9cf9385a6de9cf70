"""One trajectory at a time (issue 11's single-trajectory figure), measured steadily: the lanes of
bench_flight one by one (100 kft to chute deployment, rtol 1e-8, the timer bank and the Flight
built per flight, as ``bench_kernel.batch`` does), 5 blocks of ``--flights`` flights, the median
block and the blocks' range printed, then the Python function calls per flight (cProfile, a
figure that does not depend on the machine), the kernel call repeated hot and how fast the machine
is right now (``machine_speed``: the compiled right-hand side alone, a fixed Python loop). Prints figures;
asserts nothing about time.

Side by side with another version of the code: check it out (``git worktree add /tmp/old REV``),
warm its kernel cache once, and run this file from that tree with its sources first on the path:

    (cd /tmp/old && PYTHONPATH=/tmp/old:$PYTHONPATH python /path/to/bench/bench_one.py --bench /tmp/old/bench)
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=300, help="flights per block (default 300)")
    ap.add_argument("--bench", default=str(Path(__file__).resolve().parent),
                    help="the bench folder whose bench_kernel.batch flies (default: this one)")
    a = ap.parse_args(argv)
    sys.path.insert(0, a.bench)
    from bench_kernel import batch  # noqa: E402 - the tree's own bench helpers
    import nrv_sim
    from nrv_sim.config import load_mission
    m = load_mission()
    for r in range(100):                  # load the kernel, warm the interpreter
        batch(m, 1, 1e-8, seed=1 + r)
    sys.path.append(str(Path(__file__).resolve().parent))   # machine_speed: an older tree's bench may lack it
    from machine_speed import line, python_ns  # noqa: E402
    rates, kernel, py_ns = [], 0.0, []
    for b in range(5):
        py_ns.append(python_ns(50_000, 3))  # the machine's phase during this block (it swings up to 2x)
        t = 0.0
        for r in range(a.flights):
            fl, dt, _ = batch(m, 1, 1e-8, seed=1 + r + a.flights * b)
            t += dt
            kernel += fl.kernel_s
        rates.append(a.flights / t)
    med = float(np.median(rates))
    print(f"{Path(nrv_sim.__file__).parent.parent}: one trajectory {1e3 / med:.3f} ms (median of 5 blocks, "
          f"{med:.0f}/s; blocks {min(rates):.0f}-{max(rates):.0f}/s); in the kernel {1e3 * kernel / (5 * a.flights):.3f} ms")
    print("  blocks (ms per flight @ the fixed Python loop's ns per iteration just before it): "
          + ", ".join(f"{1e3 / r:.3f} @ {p:.0f}" for r, p in zip(rates, py_ns)))
    print(f"  Python function calls per flight (cProfile over 1,000 flights, the bench's lane drawing "
          f"included; machine-independent): {calls_per_flight(batch, m):.0f}")
    hot = hot_kernel_s(batch, m)
    if hot is not None:
        print(f"  the same lane's kernel call repeated back to back (on copies of its arrays, median of 300): "
              f"{1e3 * hot:.3f} ms (the flights above call it cold, after the Python between them)")
    print("  " + line())


def calls_per_flight(batch, m, flights=1000):
    """Python function calls (cProfile's count, builtins included) per flight of ``batch``."""
    import cProfile
    import pstats
    pr = cProfile.Profile()
    pr.enable()
    for r in range(flights):
        batch(m, 1, 1e-8, seed=1 + r)
    pr.disable()
    return pstats.Stats(pr).total_calls / flights


def hot_kernel_s(batch, m):
    """The kernel call of one lane's flight, repeated back to back on copies of its arrays (the
    caches warm), on the entry point the flight used (the serial one since session 14, the
    parallel one before): median seconds; None where the tree's kernel has no such entry point."""
    from nrv_sim import kernel as K
    if not hasattr(K, "advance") or not hasattr(K, "call"):
        return None
    calls, orig = [], K.call

    def capture(fn, *args):
        if fn is K.advance or fn is getattr(K, "advance_serial", None):
            calls.append((fn, [x.copy() if isinstance(x, np.ndarray) else x for x in args]))
        return orig(fn, *args)
    K.call = capture
    try:
        batch(m, 1, 1e-8, seed=7)
    finally:
        K.call = orig
    if not calls:
        return None
    import numba
    prev = numba.get_num_threads()
    numba.set_num_threads(1)          # as an older tree's Flight ran a lone lane on the parallel entry
    try:
        times = []
        for _ in range(300):
            fn, args = calls[0][0], [x.copy() if isinstance(x, np.ndarray) else x for x in calls[0][1]]
            t0 = time.perf_counter()
            fn(*args)
            times.append(time.perf_counter() - t0)
    finally:
        numba.set_num_threads(prev)
    return float(np.median(times))


if __name__ == "__main__":
    main()
