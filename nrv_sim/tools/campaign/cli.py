"""The campaign options of ``python -m nrv_sim.montecarlo`` (tool layer: progress bar, plot).

Every run of the command is a campaign (chunks of flights, statistics merged exactly as the
chunks arrive; nothing of size N in this process). ``add_options(parser)`` adds the options;
``check(args)`` refuses bad values before any work; ``run(...)`` runs the Monte Carlo or the
subset simulation on the chosen runner (default: an embedded Dask LocalCluster on this
machine's cores, loopback only; ``--no-cluster`` in this process) and returns the ``--json``
document (the former in-memory Monte Carlo's keys, plus ``campaign`` and ``dispersions``).
"""
from __future__ import annotations

import sys
import time

import numpy as np

from nrv_sim.errors import InputError
from . import dispersions as dsp
from . import mc
from .runner import add_runner_options, check_runner_options, runner_from_options
from nrv_sim.rare import subset_simulation
from .stats import CampaignStats
from nrv_sim import units as u
from nrv_sim.outputs import check_output_dir
from .figure import convergence_figure

DEFAULT_CHUNK = 20_000
#: a default chunk size splits N into at least this many chunks (so the workers share a small N);
#: it never depends on the number of workers (the numbers do not either)
MIN_CHUNKS = 4
DEFAULT_RUNNER = "an embedded Dask LocalCluster of one worker per core (loopback only)"


def add_options(ap):
    g = ap.add_argument_group("campaigns (chunks of flights on Dask)")
    add_runner_options(g, DEFAULT_RUNNER)
    g.add_argument("--chunk-size", type=int, default=None,
                   help=f"flights per chunk, a multiple of {mc.BLOCK} (default: N / {MIN_CHUNKS} rounded up to "
                        f"{mc.BLOCK}, at most {DEFAULT_CHUNK})")
    g.add_argument("--parquet", default=None, metavar="DIR",
                   help="write every flight (inputs and outcome) as Parquet, one file per chunk, in DIR")
    g.add_argument("--resume", action="store_true", help="continue the campaign in --parquet DIR from its chunk files")
    g.add_argument("--method", choices=("mc", "subset"), default=None,
                   help="mc: plain Monte Carlo of N flights (default); subset: subset simulation "
                        "(Au & Beck 2001) per criterion, N flights per level")
    g.add_argument("--dispersions", default=None, metavar="YAML",
                   help="dispersion model file (nrv-dispersions/1; default nrv_sim/data/dispersions_nrv.yaml)")
    g.add_argument("--progress", action="store_true", help="progress bar on stderr even when it is not a terminal")


def default_chunk(n: int) -> int:
    """Flights per chunk when --chunk-size is not given: N / MIN_CHUNKS in whole blocks, at most
    DEFAULT_CHUNK (a function of N only)."""
    per = -(-n // MIN_CHUNKS)
    return min(DEFAULT_CHUNK, max(mc.BLOCK, -(-per // mc.BLOCK) * mc.BLOCK))


def check(args, defaults: dict):
    """Campaign options, before any work (InputError naming the option)."""
    if args.csv is not None:
        raise InputError(None, "--csv", args.csv, "no longer written (the flights run in chunks): "
                         "per-flight results go to --parquet DIR")
    check_runner_options(args)
    if args.chunk_size is not None and (args.chunk_size < mc.BLOCK or args.chunk_size % mc.BLOCK
                                        or args.chunk_size > 1_000_000):
        raise InputError(None, "--chunk-size", args.chunk_size,
                         f"must be a multiple of {mc.BLOCK} within {mc.BLOCK}..1000000")
    if args.resume and args.parquet is None:
        raise InputError(None, "--resume", None, "needs --parquet DIR (the chunk files to continue from)")
    if (args.method or "mc") == "subset":
        if args.parquet is not None:
            raise InputError(None, "--parquet", args.parquet, "not with --method subset (plain Monte Carlo only)")
        if args.n < 100:
            raise InputError(None, "--n", args.n, "must be >= 100 with --method subset (flights per level)")
    if args.dispersions is not None:
        changed = [k for k, v in defaults.items() if getattr(args, k) != v]
        if changed:
            raise InputError(None, "--" + changed[0].replace("_", "-"), getattr(args, changed[0]),
                             "give the sigmas in the --dispersions file or as options, not both")
    if args.parquet is not None:
        check_output_dir(args.parquet, "--parquet")


def _progress(args, total):
    from tqdm import tqdm  # lazy: keeps tqdm off start-up
    return tqdm(total=total, unit="flight", unit_scale=True, file=sys.stderr, dynamic_ncols=True,
                disable=False if args.progress else None, desc="flights", smoothing=0.1)


def model_of(args, sig: dict, sigma_max: dict) -> dict:
    if args.dispersions is not None:
        return dsp.load_model(args.dispersions, sigma_max)
    return dsp.with_sigmas(dsp.load_model(None, sigma_max), sig)


def run(args, mission, settings: dict, sig: dict, sigma_max: dict, plot_tmp=None) -> dict:
    model = model_of(args, sig, sigma_max)
    if args.dispersions is not None:      # the CLI's sigma rules, for the file's sigmas
        ms = model["sigmas"]
        v0_fps = u.mps_to_fps(mission.initial.velocity_mps)
        if ms["v0_sigma_fps"] > v0_fps / 6:
            raise InputError(args.dispersions, "sigmas.v0_sigma_fps", ms["v0_sigma_fps"],
                             f"must be <= a sixth of the entry speed ({v0_fps / 6:.0f} ft/s)")
        if ms["threshold_sigma_g"] > settings["threshold_g"] / 6:
            raise InputError(args.dispersions, "sigmas.threshold_sigma_g", ms["threshold_sigma_g"],
                             f"must be <= a sixth of the threshold ({settings['threshold_g'] / 6:g} g)")
    method = args.method or "mc"
    chunk = args.chunk_size or (default_chunk(args.n) if method == "mc" else 2000)
    sets = {k: float(settings[k]) for k in ("threshold_g", "t_sep_s", "t_cd_s", "gamma0_deg")}
    spec = mc.Spec(mission, sets, model, args.n, args.seed, chunk, to_touchdown=args.to_touchdown,
                   parquet_dir=args.parquet, resume=bool(args.resume))
    if args.parquet is not None:
        mc.check_dir(spec)                # refuse a wrong directory before starting a cluster
    t0 = time.perf_counter()
    with runner_from_options(args, "cluster") as r:
        t_ready = time.perf_counter()
        if args.parquet is not None:      # written once the cluster is up (nothing when it cannot start)
            prepare = mc.prepare_dir(spec)
        if method == "mc":
            with _progress(args, spec.n) as bar:
                st, info = mc.run_campaign(spec, r, progress=bar.update)
            res = mc.report_dict(spec, st)
            flights = st.n
            conv = st.convergence()
            sus = None
        else:
            res, flights, sus, st = _subset(args, spec, r)
            conv = None
            info = {"chunks": None, "chunks_resumed": 0}
        wall = time.perf_counter() - t0
        camp = {"method": method, "runner": r.name, "workers": r.workers, "chunk_size": chunk,
                "block": mc.BLOCK, "flights": flights, "startup_s": t_ready - t0, **info,
                "parquet": args.parquet, "digest": spec.digest()}
    if args.parquet is not None:
        camp["chunk_files_before"] = prepare
    if sus is not None:
        camp["subset"] = sus
    doc = {"n": flights, "seed": args.seed, "settings": settings, "sigmas": dict(model["sigmas"]),
           "ca": dsp.describe_ca(model), **res, "wall_s": wall, "trajectories_per_s": flights / wall if wall > 0 else 0.0,
           "campaign": camp,
           "dispersions": {"file": str(args.dispersions or dsp.DEFAULT_FILE), "model": model["ca"]["model"],
                           "correlation": model["correlation"]}}
    if plot_tmp is not None:
        convergence_figure(mission, settings, doc, conv, st, plot_tmp)
    return doc


def report_lines(doc: dict) -> str:
    """The campaign's lines after the in-memory Monte Carlo's text report."""
    c = doc["campaign"]
    L = [f"campaign: {c['method']} on {c['runner']}, {c['flights']} flights"
         + (f" in {c['chunks']} chunks of {c['chunk_size']}" if c.get("chunks") else "")
         + (f" ({c['chunks_resumed']} read back from {c['parquet']})" if c.get("chunks_resumed") else "")
         + f"; cluster start {c['startup_s']:.1f} s; quantiles to the histogram bin (q 0.5 psf, h 2 ft)"]
    for k, v in (c.get("subset") or {}).items():
        L.append(f"  subset simulation {k:<24} p {v['p']:.3g}  c.o.v. {v['cov']:.2f}  95 % [{v['ci95'][0]:.3g}, "
                 f"{v['ci95'][1]:.3g}]  ({len(v['levels'])} levels)")
    return "\n" + "\n".join(L)


def _subset(args, spec, r):
    """Subset simulation per criterion; level 0 (plain Monte Carlo of N flights) shared."""
    d = dsp.dim(spec.model)
    crit = [k for k in mc.criteria_names(spec.to_touchdown) if k != "no_deployment"]
    flown = [0]
    bar = _progress(args, None)

    def evaluate_all(U):
        parts = [U[i:i + spec.chunk_size] for i in range(0, len(U), spec.chunk_size)]
        out = [None] * len(parts)
        for i, res in r.map(eval_chunk, [(spec, p) for p in parts]):
            out[i] = res
        flown[0] += len(U)
        bar.update(len(U))
        return {k: np.concatenate([o[k] for o in out]) for k in out[0]}

    ss = np.random.SeedSequence(spec.seed)
    s0, *s_crit = ss.spawn(1 + len(crit))
    U0 = np.random.default_rng(s0).standard_normal((spec.n, d))
    y0 = evaluate_all(U0)
    st = CampaignStats(mc.criteria_names(spec.to_touchdown), mc.quantity_names(spec.to_touchdown))
    vals = {"q_deploy_psf": u.pa_to_psf(y0["q_deploy_pa"]), "h_deploy_ft": u.m_to_ft(y0["h_deploy_m"])}
    if spec.to_touchdown:
        vals["touchdown_fps"] = u.mps_to_fps(y0["v_touchdown_mps"])
    fails0 = {k: int((y0["m_" + k] > 0).sum()) if k != "no_deployment" else int((~y0["deployed"]).sum())
              for k in mc.criteria_names(spec.to_touchdown)}
    st.add_chunk(0, spec.n, fails0, vals)
    res = mc.report_dict(spec, st)
    sus = {}
    for k, sk in zip(crit, s_crit):
        out = subset_simulation(lambda U, k=k: evaluate_all(U)["m_" + k], d, spec.n, seed=int(sk.generate_state(1)[0]),
                                first=(U0, y0["m_" + k]))
        fp = res["failure_probability"][k]
        fp.update({"method": "subset", "count_level0": fp["count"], "count_last_level": out["levels"][-1].get("count"),
                   "p": out["p"],
                   "ci95": out["ci95"], "cov": out["cov"], "flights": spec.n + out["flights"],
                   "levels": len(out["levels"])})
        sus[k] = {key: out[key] for key in ("p", "cov", "ci95", "flights", "n_per_level", "p0", "rho")}
        sus[k]["levels"] = [{a: b for a, b in lv.items()} for lv in out["levels"]]
    res["failure_probability"]["no_deployment"]["method"] = "mc (level 0: no continuous margin)"
    bar.close()
    return res, flown[0], sus, st


def eval_chunk(job) -> dict:
    """Task of subset simulation: fly the rows U of one chunk; margins and deployment values."""
    spec, U = job
    t = mc.fly_u(spec.mission, spec.settings, spec.model, U, spec.to_touchdown, spec.rtol)
    m = mc.margins(spec.mission, t)
    out = {"m_" + k: v for k, v in m.items()}
    out.update({k: t[k] for k in ("deployed", "q_deploy_pa", "h_deploy_m") + (("v_touchdown_mps",) if spec.to_touchdown else ())})
    return out
