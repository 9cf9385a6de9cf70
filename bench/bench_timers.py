"""The onboard timer bank's cost per call at 10,000 lanes (the figure tests/test_timers_core.py
used to hold as a timed assertion): next_time_s + watch_level_g, and the three calls that arm,
separate and command every lane.

    python bench/bench_timers.py
"""
from __future__ import annotations

import time

import numpy as np

from nrv_sim.hardware import HardwareModel
from nrv_sim.onboard import TimerBank
from nrv_timers.core import TimerSettings


def main() -> None:
    n = 10000
    b = TimerBank(n, TimerSettings(), HardwareModel(clock_tick_s=1e-3, dwell_s=0.01))
    t0 = time.perf_counter()
    for _ in range(2000):
        b.next_time_s()
        b.watch_level_g()
    per = (time.perf_counter() - t0) / 2000
    lanes = np.arange(n)
    t_c = np.random.default_rng(0).uniform(0.0, 10.0, n)
    t0 = time.perf_counter()
    b.on_crossing(lanes, t_c, +1)
    b.on_time(lanes, b.next_time_s(), 40.0)
    b.on_time(lanes, 1e3, 0.0)
    three = time.perf_counter() - t0
    print(f"timer bank, {n} lanes: next_time_s + watch_level_g {per * 1e6:.1f} us per pair; "
          f"arm + separate + command every lane {three * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
