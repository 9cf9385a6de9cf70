"""Monte Carlo campaigns in chunks: each chunk a pure function of (design, dispersion model, seed).

Sampling: the flights are numbered 0..N-1 and grouped in blocks of :data:`BLOCK` flights; block
b draws its standard normals from ``numpy.random.SeedSequence(seed).spawn(...)[b]`` (built
directly as ``SeedSequence(seed, spawn_key=(b,))``, which is the same child). A chunk is a run
of whole blocks, so the inputs of flight i do not depend on the chunk size, on the number of
workers or on the order in which chunks run; with the same chunk size the statistics are the
same bit for bit (exact merge, :mod:`.stats`).

Per-flight results can be written as one Parquet file per chunk (``chunk-000012.parquet``, written
by the worker that flew it, atomically) in a directory that reads as one dataset
(``pyarrow.dataset.dataset(DIR)``), with ``_campaign.json`` naming the campaign; ``resume``
re-reads the chunk files already there instead of flying them again (same numbers). Pure
module: no rclpy, no matplotlib.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nrv_sim import units as u
from nrv_sim.errors import InputError
from . import dispersions as dsp
from .stats import CampaignStats, Hist, wilson
from nrv_sim.hardware import HardwareModel
from nrv_sim.outputs import check_output_dir, write_text, write_with

BLOCK = 1000
SCHEMA = "nrv-campaign/1"
CHUNK_RE = re.compile(r"^chunk-(\d{6})\.parquet$")


def criteria_names(to_touchdown: bool) -> tuple:
    c = ("no_deployment", "q_below_window", "q_above_window", "deployment_below_floor")
    return c + (("touchdown_too_fast",) if to_touchdown else ()) + ("any",)


def quantity_names(to_touchdown: bool) -> tuple:
    return ("q_deploy_psf", "h_deploy_ft") + (("touchdown_fps",) if to_touchdown else ())


@dataclass
class Spec:
    """Everything a chunk needs (sent to the workers; plain data + the Mission)."""
    mission: object
    settings: dict            # threshold_g, t_sep_s, t_cd_s, gamma0_deg (design / options)
    model: dict               # dispersion model (dispersions.check_model)
    n: int
    seed: int
    chunk_size: int
    to_touchdown: bool = False
    rtol: float = 1e-8
    parquet_dir: str | None = None
    resume: bool = False
    extra: dict = field(default_factory=dict)

    @property
    def n_chunks(self) -> int:
        return -(-self.n // self.chunk_size)

    def chunk_range(self, i: int) -> tuple[int, int]:
        a = i * self.chunk_size
        return a, min(self.n, a + self.chunk_size)

    def ident(self) -> dict:
        """What defines the campaign's numbers (resume refuses a directory of another campaign)."""
        return {"schema": SCHEMA, "n": self.n, "seed": self.seed, "chunk_size": self.chunk_size, "block": BLOCK,
                "settings": {k: self.settings[k] for k in ("threshold_g", "t_sep_s", "t_cd_s", "gamma0_deg")},
                "model": {k: self.model[k] for k in ("sigmas", "correlation", "ca")},
                "to_touchdown": self.to_touchdown, "rtol": self.rtol, "mission_data_hash": self.mission.data_hash()}

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.ident(), sort_keys=True).encode()).hexdigest()[:16]


def draw_u(spec: Spec, a: int, b: int) -> np.ndarray:
    """Standard normals (b - a, dim) of flights a..b-1 (whole blocks, or the campaign's end)."""
    d = dsp.dim(spec.model)
    out = np.empty((b - a, d))
    for blk in range(a // BLOCK, -(-b // BLOCK)):
        lo, hi = blk * BLOCK, min(spec.n, (blk + 1) * BLOCK)
        rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(blk,)))
        z = rng.standard_normal((BLOCK, d))[: hi - lo]
        s, e = max(lo, a), min(hi, b)
        out[s - a:e - a] = z[s - lo:e - lo]
    return out


def fly_u(mission, settings: dict, model: dict, U: np.ndarray, to_touchdown: bool = False, rtol: float = 1e-8) -> dict:
    """Fly the flights with standard normals U as one batch; the per-flight table (SI + flags)."""
    from nrv_sim.batch import gc_paused  # lazy: keeps numba (the flight kernel) off start-up
    with gc_paused():
        return _fly_u(mission, settings, model, U, to_touchdown, rtol)


def _fly_u(mission, settings, model, U, to_touchdown, rtol):
    from nrv_sim.flight import fly_lanes  # lazy: keeps numba (the flight kernel) off start-up
    n = len(U)
    x = dsp.inputs_from_u(model, U, settings["gamma0_deg"], mission.initial.velocity_mps, settings["threshold_g"])
    hw = [HardwareModel(clock_drift_ppm=float(d), threshold_offset_g=float(o))
          for d, o in zip(x["clock_drift_ppm"], x["threshold_offset_g"])]
    r = fly_lanes(mission, n, history=dsp.history_of(model, x), gamma0_deg=x["gamma0_deg"],
                  velocity0_mps=x["velocity0_mps"], density_scale=x["density_scale"], mass_scale=x["mass_scale"],
                  threshold_g=settings["threshold_g"], t_sep_s=settings["t_sep_s"], t_cd_s=settings["t_cd_s"],
                  hardware=hw, stop="touchdown" if to_touchdown else "chute", rtol=rtol)
    c = mission.criteria
    dep = r.happened("chute_deploy")
    t = {k: np.asarray(v, float) for k, v in x.items() if k != "f_segments"}
    t["deployed"] = dep
    t["q_deploy_pa"] = np.where(dep, r.state("chute_deploy")["q_pa"], np.nan)
    t["h_deploy_m"] = np.where(dep, r.state("chute_deploy")["altitude_m"] - c.ground_altitude_m, np.nan)
    if to_touchdown:
        td = r.happened("touchdown")
        t["landed"] = td
        t["v_touchdown_mps"] = np.where(td, r.state("touchdown")["velocity_mps"], np.nan)
    return t


def failures(mission, t: dict) -> dict:
    """Boolean failure arrays per criterion (the in-memory Monte Carlo's definitions)."""
    c = mission.criteria
    dep, q, h = t["deployed"], t["q_deploy_pa"], t["h_deploy_m"]
    with np.errstate(invalid="ignore"):
        f = {"no_deployment": ~dep, "q_below_window": dep & (q < c.q_deploy_min_pa),
             "q_above_window": dep & (q > c.q_deploy_max_pa), "deployment_below_floor": dep & (h < c.deploy_altitude_min_m)}
        if "v_touchdown_mps" in t:
            f["touchdown_too_fast"] = ~t["landed"] | (t["v_touchdown_mps"] > c.touchdown_speed_max_mps)
    f["any"] = np.logical_or.reduce(list(f.values()))
    return f


def margins(mission, t: dict) -> dict:
    """Continuous failure margins per criterion (> 0: failed), relative to the limit; for subset
    simulation. A flight that does not deploy has no margin of the deployment criteria (-1e9)
    and margin +1 of 'any'."""
    c = mission.criteria
    dep = t["deployed"]
    q, h = t["q_deploy_pa"], t["h_deploy_m"]
    nan = -1e9
    m = {"q_below_window": np.where(dep, (c.q_deploy_min_pa - q) / c.q_deploy_min_pa, nan),
         "q_above_window": np.where(dep, (q - c.q_deploy_max_pa) / c.q_deploy_max_pa, nan),
         "deployment_below_floor": np.where(dep, (c.deploy_altitude_min_m - h) / c.deploy_altitude_min_m, nan)}
    if "v_touchdown_mps" in t:
        m["touchdown_too_fast"] = np.where(t["landed"], (t["v_touchdown_mps"] - c.touchdown_speed_max_mps)
                                           / c.touchdown_speed_max_mps, 1.0)
    m["any"] = np.where(dep, np.max(np.vstack(list(m.values())), axis=0), 1.0)
    return m


def chunk_stats(spec: Spec, index: int, t: dict) -> CampaignStats:
    f = failures(spec.mission, t)
    st = CampaignStats(criteria_names(spec.to_touchdown), quantity_names(spec.to_touchdown))
    vals = {"q_deploy_psf": u.pa_to_psf(t["q_deploy_pa"]), "h_deploy_ft": u.m_to_ft(t["h_deploy_m"])}
    if spec.to_touchdown:
        vals["touchdown_fps"] = u.mps_to_fps(t["v_touchdown_mps"])
    return st.add_chunk(index, len(t["q_deploy_pa"]), {k: int(v.sum()) for k, v in f.items()}, vals)


def chunk_path(spec: Spec, i: int) -> Path:
    return Path(spec.parquet_dir) / f"chunk-{i:06d}.parquet"


def _write_parquet(path: Path, t: dict, a: int):
    import pyarrow as pa  # lazy: keeps pyarrow off start-up
    import pyarrow.parquet as pq  # lazy: keeps pyarrow off start-up
    cols = {"flight": np.arange(a, a + len(t["q_deploy_pa"]), dtype=np.int64), **t}
    table = pa.table({k: pa.array(np.asarray(v)) for k, v in cols.items()})
    write_with(path, lambda tmp: pq.write_table(table, tmp, compression="zstd"), None)


def _read_parquet(path: Path, a: int, b: int) -> dict | None:
    """The table of a chunk file, or None when it is unreadable or not this chunk's."""
    import pyarrow.parquet as pq  # lazy: keeps pyarrow off start-up
    try:
        tb = pq.read_table(path)
    except Exception:  # noqa: BLE001 - a torn or foreign file: fly the chunk again
        return None
    d = {k: tb.column(k).to_numpy() for k in tb.column_names}
    fl = d.pop("flight", None)
    if fl is None or len(fl) != b - a or fl[0] != a or fl[-1] != b - 1:
        return None
    return d


def run_chunk(job) -> dict:
    """The task: (spec, chunk index) -> its statistics (a small dict). Pure: a re-run gives the
    same result; with resume, an existing chunk file is read instead of flown."""
    import time
    spec, i = job
    c0 = time.process_time()
    a, b = spec.chunk_range(i)
    t = None
    resumed = False
    if spec.parquet_dir and spec.resume and chunk_path(spec, i).is_file():
        t = _read_parquet(chunk_path(spec, i), a, b)
        resumed = t is not None
    if t is None:
        t = fly_u(spec.mission, spec.settings, spec.model, draw_u(spec, a, b), spec.to_touchdown, spec.rtol)
        if spec.parquet_dir:
            _write_parquet(chunk_path(spec, i), t, a)
    st = chunk_stats(spec, i, t)
    return {"index": i, "n": b - a, "resumed": resumed, "stats": _stats_to_dict(st),
            "cpu_s": time.process_time() - c0}


def _stats_to_dict(st: CampaignStats) -> dict:
    return {"n": st.n, "fail": st.fail, "h": {k: h.to_dict() for k, h in st.h.items()}, "per_chunk": st.per_chunk}


def _stats_from_dict(d: dict, criteria, quantities) -> CampaignStats:
    st = CampaignStats(criteria, quantities)
    st.n = int(d["n"])
    st.fail = {k: int(d["fail"][k]) for k in criteria}
    st.h = {k: Hist.from_dict(d["h"][k]) for k in quantities}
    st.per_chunk = {int(k): tuple(v) for k, v in d["per_chunk"].items()}
    return st


def check_dir(spec: Spec) -> None:
    """The checks of :func:`prepare_dir`, writing nothing (before the cluster starts)."""
    prepare_dir(spec, write=False)


def prepare_dir(spec: Spec, write: bool = True) -> int:
    """Create/check the Parquet directory and its _campaign.json; the number of chunk files there."""
    d = check_output_dir(spec.parquet_dir, "--parquet")
    man = d / "_campaign.json"
    have = [p for p in d.iterdir() if CHUNK_RE.match(p.name)] if d.is_dir() else []
    if spec.resume:
        if not man.is_file():
            raise InputError(None, "--resume", str(d), "no _campaign.json there: nothing to resume")
        try:
            old = json.loads(man.read_text())
        except (OSError, ValueError):
            raise InputError(None, "--resume", str(man), "unreadable _campaign.json") from None
        if old.get("digest") != spec.digest():
            raise InputError(None, "--resume", str(d), "holds another campaign (design, dispersions, n, seed, "
                             "chunk size or mission differ)")
        return len(have)
    if have or man.exists():
        raise InputError(None, "--parquet", str(d), "already holds a campaign (use --resume, or an empty directory)")
    if not write:
        return 0
    d.mkdir(exist_ok=True)
    write_text(man, json.dumps({"digest": spec.digest(), **spec.ident()}, indent=2) + "\n", "--parquet")
    return 0


def run_campaign(spec: Spec, runner, progress=None) -> tuple[CampaignStats, dict]:
    """Run every chunk on ``runner``; the merged statistics and run facts. ``progress(n_done)``
    is called as chunks arrive (the CLI's progress bar)."""
    crit, qty = criteria_names(spec.to_touchdown), quantity_names(spec.to_touchdown)
    total = CampaignStats(crit, qty)
    resumed, cpu, flown = 0, 0.0, 0
    for _, r in runner.map(run_chunk, ((spec, i) for i in range(spec.n_chunks))):
        total.merge(_stats_from_dict(r["stats"], crit, qty))
        resumed += int(r["resumed"])
        if not r["resumed"]:
            cpu += r["cpu_s"]
            flown += r["n"]
        if progress:
            progress(r["n"])
    # the per-core rate: flights per CPU second inside the tasks (independent of other load)
    return total, {"chunks": spec.n_chunks, "chunks_resumed": resumed, "task_cpu_s": cpu,
                   "flights_per_task_cpu_s": flown / cpu if cpu > 0 else None}


def report_dict(spec: Spec, st: CampaignStats) -> dict:
    """The statistics in the in-memory Monte Carlo's --json shape."""
    out = {k: st.h[k].summary() for k in st.h}
    out["failure_probability"] = {k: {"count": c, "p": c / st.n if st.n else 0.0, "ci95": list(wilson(c, st.n))}
                                  for k, c in st.fail.items()}
    return out
