"""Shared helpers: the design point, batched flights of many lanes, counters."""
from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass

import numpy as np

from nrv_sim import units as u
from nrv_sim.designfile import design_point
from nrv_sim.flight import FlightResults, code_version, fly_lanes
from nrv_sim.paper import PAPER_DESIGN

Q_REF_PA = u.psf_to_pa(1000.0)       # objective scale of the inner problems
Q_D_PSF = 2000.0                     # the paper's desired q at deployment
#: the worst-case senses of the inner problems: max / min of q at deployment, and the lowest
#: deployment altitude (the second recovery criterion)
SENSES = ("max", "min", "hmin")


@dataclass
class Design:
    gamma0_deg: float
    t_sep_s: float
    t_cd_s: float
    threshold_g: float = 35.0

    def as_dict(self):
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def of(cls, doc: dict) -> "Design":
        """The design point of a loaded design file (its flight specification's)."""
        return cls(**design_point(doc))


PAPER = Design(**PAPER_DESIGN)   # the paper's design point (nrv_sim.paper, the one source)


class Stats:
    """Global counters (trajectories flown, batches, wall time per phase)."""
    trajectories = 0
    batches = 0
    phases: dict = {}

    @classmethod
    def reset(cls):
        cls.trajectories, cls.batches, cls.phases = 0, 0, {}


class Progress:
    """A one-line progress display on stderr (only when enabled)."""

    def __init__(self, enabled=True, stream=None):
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self._len = 0

    def __call__(self, msg):
        if not self.enabled:
            return
        line = f"[{time.perf_counter() - self.t0:6.1f} s] {msg}"
        tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        if tty:
            self.stream.write("\r" + line.ljust(self._len) + "")
            self._len = len(line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def done(self):
        if self.enabled and self._len and self.stream.isatty():
            self.stream.write("\n")
            self.stream.flush()


def fly(m, history, *, gamma0_deg, t_sep_s, t_cd_s, threshold_g, n=None, rtol=1e-7, record=False,
        stop="chute", hardware=None, density_scale=1.0, mass_scale=1.0, velocity0_mps=None,
        max_step_s=None) -> FlightResults:
    """Fly n lanes (per-lane design arrays or scalars) as one batch to chute deployment
    (:func:`nrv_sim.flight.fly_lanes`), counted in :class:`Stats`."""
    r = fly_lanes(m, n, history=history, gamma0_deg=gamma0_deg, t_sep_s=t_sep_s, t_cd_s=t_cd_s,
                  threshold_g=threshold_g, hardware=hardware, density_scale=density_scale, mass_scale=mass_scale,
                  velocity0_mps=velocity0_mps, stop=stop, rtol=rtol, record=record, max_step_s=max_step_s)
    Stats.trajectories += r.n
    Stats.batches += 1
    return r


class Timer:
    """with Timer('phase'): ... accumulates wall time into Stats.phases."""

    def __init__(self, name):
        self.name = name

    def __enter__(self):
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *a):
        self.dt = time.perf_counter() - self.t0
        Stats.phases[self.name] = Stats.phases.get(self.name, 0.0) + self.dt


def classify_fraction(tr, t_end=None):
    """Which bound C_A sits on before / after separation, found from a flown (recorded) history.

    Returns {"before": "max"|"min"|"mixed", "after": ..., "frac_before": time-mean of the bound
    fraction f = (C_A - C_min)/(C_max - C_min) before separation, "frac_after": ...}."""
    t = tr["t_s"]
    span = np.maximum(tr["ca_max"] - tr["ca_min"], 1e-12)
    f = np.clip((tr["ca"] - tr["ca_min"]) / span, 0, 1)
    out = {}
    for name, sel in (("before", tr["phase"] == 0), ("after", tr["phase"] == 1)):
        tt, ff = t[sel], f[sel]
        if tt.size < 2:
            out[name], out["frac_" + name] = "none", float("nan")
            continue
        dt = np.diff(tt)
        fm = 0.5 * (ff[1:] + ff[:-1])
        tot = dt.sum()
        on_max = dt[fm > 0.95].sum() / tot
        on_min = dt[fm < 0.05].sum() / tot
        out["frac_" + name] = float((fm * dt).sum() / tot)
        out[name] = "max" if on_max >= 0.95 else "min" if on_min >= 0.95 else "mixed"
    return out


def provenance(m, args) -> dict:
    """What a design file records of how it was made: data hashes, code version, options."""
    import datetime as _dt
    return {"hashes": m.hashes(), "data_hash": m.data_hash(), "code_version": code_version(),
            "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(args).items()},
            "mission_file": m.path}
