"""Design maps as campaign tasks: the grid of designs split into chunks, each chunk one batch
(:func:`nrv_design.tools.maps.grid_q`) run by any runner (in-process, embedded or external Dask).
Chunks are pure functions of (mission, designs of the chunk), reassembled in grid order, so the
map is the same whatever runs it."""
from __future__ import annotations

import numpy as np


def grid_task(job):
    from nrv_design.tools.maps import grid_q  # lazy: keeps matplotlib off start-up
    mission, designs, rtol = job
    return grid_q(mission, designs, rtol=rtol)


def grid_q_on(runner, mission, designs, chunk: int = 64, rtol: float = 1e-7):
    """nrv_design.tools.maps.grid_q over ``designs`` in chunks of ``chunk`` designs on ``runner``:
    (q [psf], h [ft]) arrays of shape (len(designs), 4), rows in the order of ``designs``."""
    designs = list(designs)
    parts = [designs[i:i + chunk] for i in range(0, len(designs), chunk)]
    res = [None] * len(parts)
    for i, r in runner.map(grid_task, [(mission, p, rtol) for p in parts]):
        res[i] = r
    return np.concatenate([r[0] for r in res]), np.concatenate([r[1] for r in res])
