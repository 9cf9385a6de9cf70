"""Campaign throughput and the cost of a small failure probability (issue 14).

Prints flights/s of the same Monte Carlo campaign (the paper's design, default dispersions)
in-process (--no-cluster), on the embedded LocalCluster with 1 and 2 workers, and on a separately
started `dask scheduler` + 2 `dask worker` on 127.0.0.1; the 1 -> 2 worker scaling efficiency;
checks that every configuration gives the same statistics; then the subset-simulation cost of
P(q at deployment > --subset-q-psf) (about 1e-6 at 2700 psf).

    python bench/bench_campaign.py                 # 1,000,000 flights per configuration (long)
    python bench/bench_campaign.py --n 20000 --json
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

PAPER = {"threshold_g": 35.0, "t_sep_s": 2.5, "t_cd_s": 8.14, "gamma0_deg": -27.55}


def _port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def timed(spec, runner):
    from nrv_sim.tools.campaign import mc
    t0 = time.perf_counter()
    st, info = mc.run_campaign(spec, runner)
    w = time.perf_counter() - t0
    timed.info = info
    return st, w


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--chunk-size", type=int, default=20_000)
    ap.add_argument("--subset-n", type=int, default=2000, help="flights per level of the subset simulation")
    ap.add_argument("--subset-q-psf", type=float, default=2700.0)
    ap.add_argument("--skip", default="", help="comma list of: nocluster,local1,local2,external,subset")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    from nrv_sim import units as u
    from nrv_sim.tools.campaign import dispersions as dsp
    from nrv_sim.tools.campaign import mc
    from nrv_sim.tools.campaign.runner import DaskRunner, InProcess
    from nrv_sim.config import load_mission
    m = load_mission()
    model = dsp.load_model()
    spec = mc.Spec(m, PAPER, model, a.n, 1, a.chunk_size)
    skip = set(a.skip.split(","))
    out = {"n": a.n, "chunk_size": a.chunk_size, "cpu_count": os.cpu_count(), "load_avg_start": os.getloadavg()}
    ref = None

    def record(name, st, wall, startup=0.0):
        nonlocal ref
        s = mc.report_dict(spec, st)
        same = None if ref is None else (s == ref)
        if ref is None:
            ref = s
        fc = timed.info["flights_per_task_cpu_s"]
        out[name] = {"wall_s": wall, "startup_s": startup, "flights_per_s": a.n / wall, "same_statistics": same,
                     "p_any": s["failure_probability"]["any"]["p"], "flights_per_task_cpu_s": fc,
                     "load_avg": os.getloadavg()[0]}
        print(f"{name:<22} {a.n / wall:9.0f} flights/s  ({wall:7.1f} s run, {startup:5.1f} s cluster start; "
              f"{fc:.0f} flights per task CPU second; load {os.getloadavg()[0]:.1f})"
              + ("" if same is None else f"  same statistics as the first: {same}"), flush=True)

    if "nocluster" not in skip:
        c0 = time.process_time()
        st, w = timed(spec, InProcess())
        cpu = time.process_time() - c0
        record("no-cluster", st, w)
        out["no-cluster"]["cpu_s"] = cpu
        out["no-cluster"]["flights_per_cpu_s"] = a.n / cpu
        print(f"{'':<22} {a.n / cpu:9.0f} flights per CPU second (the per-core rate, independent of other load)",
              flush=True)
    for k in (1, 2):
        if f"local{k}" in skip:
            continue
        t0 = time.perf_counter()
        r = DaskRunner(workers=k)
        t1 = time.perf_counter()
        try:
            st, w = timed(spec, r)
        finally:
            r.close()
        record(f"LocalCluster {k} worker", st, w, t1 - t0)
    if "local1" not in skip and "local2" not in skip:
        eff = out["LocalCluster 2 worker"]["flights_per_s"] / (2 * out["LocalCluster 1 worker"]["flights_per_s"])
        out["scaling_efficiency_1_to_2"] = eff
        print(f"scaling efficiency 1 -> 2 workers: {100 * eff:.0f} %", flush=True)
    if "external" not in skip:
        import tempfile
        from nrv_sim.tools.campaign.runner import WORKER_DASK_CONFIG
        port = _port()
        addr = f"tcp://127.0.0.1:{port}"
        cfg = tempfile.mkdtemp(prefix="nrv-dask-")
        Path(cfg, "nrv.yaml").write_text(WORKER_DASK_CONFIG)
        env = dict(os.environ, DASK_CONFIG=cfg)
        procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                   "--port", str(port), "--no-dashboard"], cwd=ROOT, env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
        procs += [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", addr, "--nthreads", "1",
                                    "--host", "127.0.0.1", "--no-dashboard", "--memory-limit", "0"], cwd=ROOT, env=env,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for _ in range(2)]
        try:
            t0 = time.perf_counter()
            r = DaskRunner(scheduler=addr, timeout_s=120)
            r.client.wait_for_workers(2, timeout=300)
            t1 = time.perf_counter()
            try:
                st, w = timed(spec, r)
            finally:
                r.close()
            record("external 2 workers", st, w, t1 - t0)
            if "LocalCluster 2 worker" in out:
                out["external_vs_embedded"] = out["external 2 workers"]["flights_per_s"] / out["LocalCluster 2 worker"]["flights_per_s"]
                print(f"external / embedded (2 workers): {out['external_vs_embedded']:.3f}", flush=True)
        finally:
            for p in procs:
                p.terminate()
            for p in procs:
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()
            import shutil
            shutil.rmtree(cfg, ignore_errors=True)
    if "subset" not in skip:
        from nrv_sim.tools.campaign.cli import eval_chunk
        from nrv_sim.rare import subset_simulation
        crit = dataclasses.replace(m.criteria, q_deploy_max_pa=u.psf_to_pa(a.subset_q_psf))
        m2 = dataclasses.replace(m, criteria=crit)
        s2 = mc.Spec(m2, PAPER, model, a.subset_n, 7, a.subset_n)
        r = DaskRunner(workers=2)
        try:
            def ev(U):
                parts = [U[i:i + 1000] for i in range(0, len(U), 1000)]
                res = dict(r.map(eval_chunk, [(s2, p) for p in parts]))
                import numpy as np
                return np.concatenate([res[i]["m_q_above_window"] for i in range(len(parts))])
            t0 = time.perf_counter()
            res = subset_simulation(ev, dsp.dim(model), a.subset_n, seed=7, max_levels=10)
            w = time.perf_counter() - t0
        finally:
            r.close()
        out["subset"] = {"q_psf": a.subset_q_psf, "p": res["p"], "cov": res["cov"], "ci95": res["ci95"],
                         "flights": res["flights"], "levels": len(res["levels"]), "wall_s": w,
                         "thresholds": [lv["threshold"] for lv in res["levels"]],
                         "plain_mc_flights_for_same_cov": (1 - res["p"]) / (res["p"] * res["cov"] ** 2) if res["p"] > 0 else None}
        print(f"subset simulation P(q > {a.subset_q_psf:g} psf) = {res['p']:.3g} (c.o.v. {res['cov']:.2f}, 95 % "
              f"[{res['ci95'][0]:.3g}, {res['ci95'][1]:.3g}]) from {res['flights']} flights in {len(res['levels'])} levels, "
              f"{w:.0f} s on 2 workers; plain Monte Carlo would need "
              f"{out['subset']['plain_mc_flights_for_same_cov']:.3g} flights for the same c.o.v.", flush=True)
    out["load_avg_end"] = os.getloadavg()
    if a.json:
        print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
