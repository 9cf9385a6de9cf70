"""Campaigns in chunks (issue 14): exact merge, Dask runners, killed worker, resume, subset
simulation vs plain Monte Carlo, bounded memory, the C_A-only extremes."""
from __future__ import annotations

import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import time
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from nrv_sim.tools.campaign import dispersions as dsp
from nrv_sim.tools.campaign import mc
from nrv_sim.tools.campaign.runner import InProcess, cores
from nrv_sim.tools.campaign.stats import Hist, msum
from nrv_sim.config import load_mission
from nrv_sim.errors import InputError

ROOT = Path(__file__).resolve().parent.parent
PAPER = {"threshold_g": 35.0, "t_sep_s": 2.5, "t_cd_s": 8.14, "gamma0_deg": -27.55}
N, CHUNK = 4000, 1000
STAT_KEYS = ("q_deploy_psf", "h_deploy_ft", "failure_probability")


def _cli(*args, timeout=400, **kw):
    return subprocess.run([sys.executable, "-m", "nrv_sim.montecarlo", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout, **kw)


def _stats(doc):
    return {k: doc[k] for k in STAT_KEYS}


# --- pure parts -------------------------------------------------------------------------------

def test_exact_merge_is_order_independent():
    rng = np.random.default_rng(5)
    v = np.concatenate([rng.normal(1400, 390, 5000), rng.normal(1e-3, 1e-9, 10), [1e12, -1e12]])
    parts = np.array_split(v, 17)
    ref = None
    for trial in range(4):
        order = list(range(len(parts)))
        random.Random(trial).shuffle(order)
        h = Hist("q_deploy_psf")
        for i in order:
            h.merge(Hist("q_deploy_psf").add(parts[i]))
        d = h.summary()
        if ref is None:
            ref = d
        assert d == ref                                    # bit for bit
    exact_mean = sum(Fraction(float(x)) for x in v) / len(v)
    assert ref["mean"] == float(exact_mean)
    w = v[np.abs(v) < 1e6]
    h = Hist("q_deploy_psf").add(w)
    for p in (1, 50, 99):
        assert abs(h.quantile(p) - np.percentile(w, p)) <= h.w
    assert math.fsum(msum([], v.tolist())) == math.fsum(v.tolist())


def test_default_dispersion_file_is_the_montecarlo_defaults_and_bad_files_are_one_line(tmp_path):
    from nrv_sim.tools.montecarlo import DEFAULTS, SIGMA_MAX
    m = dsp.load_model(None, SIGMA_MAX)
    assert m["sigmas"] == DEFAULTS and m["ca"]["model"] == "per_segment" and "assumption" in m["sources"]["mass_sigma"]
    bad = tmp_path / "d.yaml"
    bad.write_text("format: nrv-dispersions/1\nsigmas: {density_sigma: 0.03, mass_sigma: 0.01, v0_sigma_fps: 30,"
                   " gamma0_sigma_deg: 0.1, clock_sigma_ppm: 100, threshold_sigma_g: 0.5}\n"
                   "correlations: [{a: density_sigma, b: mass_sigma, rho: 1.5}]\n")
    with pytest.raises(InputError, match="rho"):
        dsp.load_model(bad, SIGMA_MAX)
    # the time-correlated C_A model: f uniform at every instant, correlated between segments
    m2 = dict(m, ca={"model": "correlated_in_time", "correlation_time_s": 5.0, "segment_s": 2.0, "t_end_s": 40.0})
    U = np.random.default_rng(1).standard_normal((4000, dsp.dim(m2)))
    x = dsp.inputs_from_u(m2, U, -27.55, 3000.0, 35.0)
    f = x["f_segments"]
    assert abs(f.mean() - 0.5) < 0.02 and abs(np.corrcoef(f[:, 0], f[:, 1])[0, 1] - math.exp(-2 / 5)) < 0.06


def test_cli_refuses_bad_campaign_options(tmp_path):
    for args, word in ((["--chunk-size", "1500"], "--chunk-size"), (["--resume"], "--resume"),
                       (["--workers", "2", "--no-cluster"], "at most one"),
                       (["--scheduler", "http://x"], "--scheduler"), (["--no-cluster", "--csv", str(tmp_path / "a.csv")], "--csv")):
        r = _cli("--n", "100", *args, timeout=120)
        assert r.returncode == 2 and word in r.stderr and len(r.stderr.strip().splitlines()) == 1, (args, r.stderr)
    assert not (tmp_path / "a.csv").exists()


def test_subset_simulation_on_a_known_probability():
    from scipy.stats import norm
    from nrv_sim.rare import subset_simulation
    beta = 4.265                                   # P = 1e-5
    inside, ps = 0, []
    for s in range(30):
        r = subset_simulation(lambda U: (U[:, 0] - U[:, 2]) / math.sqrt(2) - beta, 8, 1000, seed=s)
        ps.append(r["p"])
        inside += r["ci95"][0] <= norm.sf(beta) <= r["ci95"][1]
    assert abs(np.mean(ps) / norm.sf(beta) - 1) < 0.25 and inside >= 22     # ~85 % coverage measured


# --- flights ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    """--no-cluster run (CLI, with the convergence plot): the reference statistics."""
    png = tmp_path_factory.mktemp("mc") / "conv.png"
    r = _cli("--n", str(N), "--chunk-size", str(CHUNK), "--no-cluster", "--json", "--plot", str(png))
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["schema"] == "nrv-montecarlo/1" and d["n"] == N and d["campaign"]["chunks"] == N // CHUNK
    assert png.stat().st_size > 10_000
    return d


def test_embedded_cluster_is_the_default_and_gives_the_same_numbers(baseline):
    r = _cli("--n", str(N), "--chunk-size", str(CHUNK), "--json")       # no runner option: the default
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["campaign"]["runner"].startswith("dask LocalCluster") and d["campaign"]["workers"] == cores()
    assert _stats(d) == _stats(baseline)


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(procs):
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=10)


def test_external_cluster_and_a_killed_worker_change_nothing(baseline, tmp_path):
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    env = dict(os.environ, DASK_DISTRIBUTED__ADMIN__TICK__LIMIT="30s")
    procs = []
    try:
        procs.append(subprocess.Popen(dask + ["--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                                      cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        workers = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", addr, "--nthreads", "1",
                                     "--no-nanny", "--host", "127.0.0.1", "--no-dashboard", "--memory-limit", "0"],
                                    cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                   for _ in range(2)]
        procs += workers
        from distributed import Client
        with Client(addr, timeout=120) as c:
            c.wait_for_workers(2, timeout=180)
        r = _cli("--n", str(N), "--chunk-size", str(CHUNK), "--scheduler", addr, "--json")
        assert r.returncode == 0, r.stderr
        d = json.loads(r.stdout)
        assert d["campaign"]["runner"] == f"dask {addr}" and _stats(d) == _stats(baseline)
        # the same campaign, one worker killed (SIGKILL) while chunks are in flight
        out = tmp_path / "pq"
        camp = subprocess.Popen([sys.executable, "-m", "nrv_sim.montecarlo", "--n", str(N), "--chunk-size", str(CHUNK),
                                 "--scheduler", addr, "--json", "--parquet", str(out)], cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(camp)
        t_end = time.monotonic() + 300
        while time.monotonic() < t_end and camp.poll() is None and not list(out.glob("chunk-*.parquet")):
            time.sleep(0.05)
        n_done = len(list(out.glob("chunk-*.parquet")))
        assert camp.poll() is None and n_done < N // CHUNK, "campaign ended before the kill: no test"
        workers[0].kill()
        so, se = camp.communicate(timeout=400)
        assert camp.returncode == 0, se
        d2 = json.loads(so)
        assert _stats(d2) == _stats(baseline)
    finally:
        _stop(procs)


def _as_from_a_terminal():
    """preexec_fn: the campaign gets SIGINT as a terminal's foreground job does, at its default
    disposition AND unblocked. Both are inherited through fork and exec: pytest started as a
    background job of a non-interactive shell (`make test &`, `(...) &`, nohup scripts) has SIGINT
    ignored (POSIX), and a launcher's thread may have it blocked; the campaign then never sees
    the Ctrl-C, finishes and exits 0 (the old flake: resetting the disposition alone missed the mask)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _sigint_state(pid) -> dict:
    """SIGINT's bit in the process's ignored / blocked / caught masks (Linux /proc)."""
    st = dict(line.split(":\t", 1) for line in Path(f"/proc/{pid}/status").read_text().splitlines() if ":\t" in line)
    bit = 1 << (signal.SIGINT - 1)
    return {k: bool(int(st[k], 16) & bit) for k in ("SigIgn", "SigBlk", "SigCgt")}


def test_resume_after_ctrl_c_gives_the_uninterrupted_result(baseline, tmp_path):
    out = tmp_path / "pq"
    args = ["--n", str(N), "--chunk-size", str(CHUNK), "--no-cluster", "--json", "--parquet", str(out)]
    p = subprocess.Popen([sys.executable, "-m", "nrv_sim.montecarlo", *args], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, preexec_fn=_as_from_a_terminal)
    try:
        t_end = time.monotonic() + 300
        while time.monotonic() < t_end and p.poll() is None and not list(out.glob("chunk-*.parquet")):
            time.sleep(0.05)
        assert p.poll() is None, "campaign ended before the interrupt: no test"
        # the campaign (Python's handler installed) will see the signal: caught, neither ignored nor blocked
        assert _sigint_state(p.pid) == {"SigIgn": False, "SigBlk": False, "SigCgt": True}
        p.send_signal(signal.SIGINT)
        so, se = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=10)
    assert p.returncode == 130 and "interrupted" in se and so == "", (p.returncode, se[-600:], so[-300:])
    done = sorted(out.glob("chunk-*.parquet"))
    assert 1 <= len(done) < N // CHUNK
    r = _cli(*args)
    assert r.returncode == 2 and "--resume" in r.stderr            # never overwritten silently
    r = _cli(*args, "--resume")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["campaign"]["chunks_resumed"] == len(done) and _stats(d) == _stats(baseline)
    import pyarrow.dataset as ds
    t = ds.dataset(str(out)).to_table(columns=["flight", "q_deploy_pa"])
    assert t.num_rows == N and sorted(t.column("flight").to_pylist()) == list(range(N))


def test_subset_simulation_agrees_with_plain_monte_carlo_at_p_1e_3():
    from nrv_sim.tools.campaign.cli import eval_chunk
    from nrv_sim.tools.campaign.stats import wilson
    from nrv_sim.rare import subset_simulation
    m = load_mission()
    model = dsp.load_model()
    spec = mc.Spec(m, PAPER, model, 12000, 11, 4000)
    st, _ = mc.run_campaign(spec, InProcess())
    k = st.fail["q_above_window"]
    lo, hi = wilson(k, st.n)
    assert 10 <= k <= 80                                  # p around 1e-3 .. 5e-3
    res = subset_simulation(lambda U: eval_chunk((spec, U))["m_q_above_window"], dsp.dim(model), 1000, seed=3)
    assert len(res["levels"]) >= 3 and res["flights"] < 4000
    assert res["ci95"][0] <= hi and lo <= res["ci95"][1], (res["p"], res["ci95"], k / st.n, (lo, hi))


def test_memory_stays_flat_when_n_grows_10x():
    code = ("import resource, sys; from nrv_sim.montecarlo import main; "
            "rc = main(sys.argv[1:] + ['--json']); "
            "print('RSS', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr); sys.exit(rc)")
    rss = {}
    for n in (1000, 10000):
        r = subprocess.run([sys.executable, "-c", code, "--n", str(n), "--chunk-size", "1000", "--no-cluster"],
                           capture_output=True, text=True, cwd=ROOT, timeout=400)
        assert r.returncode == 0, r.stderr
        rss[n] = int(r.stderr.split("RSS")[-1].split()[0]) / 1024        # MiB
        assert json.loads(r.stdout)["n"] == n
    assert rss[10000] < 1.10 * rss[1000] + 10, rss


def test_ca_only_campaign_stays_inside_the_c_a_extremes():
    from nrv_sim.tools.campaign.figure import certified_q_psf
    m = load_mission()
    model = dsp.with_sigmas(dsp.load_model(), {k: 0.0 for k in dsp.NORMALS})
    st, _ = mc.run_campaign(mc.Spec(m, PAPER, model, 1000, 2, 1000), InProcess())
    qmin, qmax = certified_q_psf(m, PAPER)
    h = st.h["q_deploy_psf"]
    assert h.n == 1000 and qmin * (1 - 1e-6) <= h.min and h.max <= qmax * (1 + 1e-6)
    assert h.max - h.min > 0.5 * (qmax - qmin)            # the band is really explored


def test_design_map_in_chunks_is_the_one_batch_map():
    from nrv_design.core import Design
    from nrv_design.tools.maps import grid_q
    from nrv_design.tools.campaign_maps import grid_q_on
    m = load_mission()
    designs = [Design(-27.55, 2.5, t, 35.0) for t in (6.0, 8.14, 10.0)]
    q, h = grid_q_on(InProcess(), m, designs, chunk=2)
    q1, h1 = grid_q(m, designs)
    assert q.shape == (3, 4) and np.allclose(q, q1, rtol=1e-9) and np.allclose(h, h1, rtol=1e-9)
