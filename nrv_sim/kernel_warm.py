"""Compile the flight kernel into its cache: ``python -m nrv_sim.kernel_warm`` (run by ``make``).

Flies a few lanes through every compiled entry point (the serial and the parallel stepper, the
auxiliary evaluation), so the first real run after set-up loads the machine code from the cache
(numba ``cache=True``: the ``__pycache__`` beside nrv_sim/kernel/, or numba's user-wide cache
when that is not writable) instead of compiling for ~25 s. Prints what it did, one line.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from .config import load_mission
from .history import BoundSelect


def warm() -> dict:
    from . import batch as B  # lazy: keeps numba (the flight kernel) off start-up
    from . import kernel as K  # lazy: keeps numba (the flight kernel) off start-up
    from .flight import fly_lanes  # lazy: keeps numba (the flight kernel) off start-up
    t0 = time.perf_counter()
    # compiling is what this does: no "compiled in this process" note per entry point (the one line
    # below says what happened)
    B.no_compile_note(K.DISPATCHERS)
    m = load_mission()
    class _PythonOnly(BoundSelect):
        """a rule without an encoding as data: the serial entry point (the Python-rule path)"""

    for n, rule in ((1, BoundSelect), (16, BoundSelect), (1, _PythonOnly)):
        fly_lanes(m, n, history=rule("nominal", "nominal"), stop="chute", output_dt_s=0.5, output_interpolate=True,
                  record=True)
    K.staging.jettison(np.zeros(1, np.int64), np.zeros(1, np.int8), np.ones(1), np.ones(1), np.ones(1), 1.0)
    K.staging.commit(np.zeros(1, np.int64), np.ones(1), np.ones(1), np.zeros(1, np.int8), np.zeros(K.N_CONST),
                     np.ones(1), np.ones(1))
    misses = sum(sum(d.stats.cache_misses.values()) for d in K.DISPATCHERS)
    hits = sum(sum(d.stats.cache_hits.values()) for d in K.DISPATCHERS)
    return {"seconds": time.perf_counter() - t0, "compiled": misses, "loaded": hits,
            "cache": K.advance.stats.cache_path}


def main() -> int:
    r = warm()
    what = f"compiled {r['compiled']} entry points" if r["compiled"] else f"loaded {r['loaded']} entry points"
    print(f"setup: flight kernel {what} in {r['seconds']:.1f} s (cache {r['cache']})")
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
