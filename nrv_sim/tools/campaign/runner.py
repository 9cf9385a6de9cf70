"""Where the chunks run: in this process, on an embedded Dask LocalCluster, or on an existing
Dask cluster (``tcp://HOST:PORT``). One interface, :meth:`Runner.map`, for every campaign (Monte
Carlo chunks, subset-simulation batches, design-map grids): ``map(fn, items)`` yields
``(index, result)`` as results arrive; ``fn(item)`` must be a pure, importable function, so a
chunk lost with its worker simply runs again (Dask reschedules it) and the results do not
depend on which worker ran what. Memory stays bounded: at most ``window`` tasks are in flight.
"""
from __future__ import annotations

import contextlib
import os
import re
from typing import Callable, Iterable, Iterator

from nrv_sim.errors import InputError

MAX_WORKERS = 256
_SCHED_RE = re.compile(r"^(tcp|tls|inproc|ws|wss|ucx)://[^\s/]+(:\d{1,5})?/?$")


def cores() -> int:
    """The cores this process may run on (its CPU affinity; os.cpu_count() where that is unknown):
    the embedded cluster's default number of workers."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def add_runner_options(g, default: str):
    """``--scheduler``, ``--workers``, ``--no-cluster`` on the parser or group ``g`` (every command
    that runs chunks: ``python -m nrv_sim.montecarlo``, ``python -m nrv_design.certify``);
    ``default`` (help text) says what runs when none of them is given."""
    g.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run the chunks on an existing Dask cluster (a `dask scheduler` and its workers)")
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help="run the chunks on an embedded Dask LocalCluster (loopback) of N worker processes")
    g.add_argument("--no-cluster", action="store_true", help="run the chunks in this process (no Dask)")
    g.description = ((g.description + "; ") if getattr(g, "description", None) else "") + f"default: {default}"


def check_runner_options(args):
    """The three options, before any work (InputError naming the option)."""
    if args.scheduler is not None and not _SCHED_RE.match(args.scheduler):
        raise InputError(None, "--scheduler", args.scheduler, "must be a Dask address like tcp://127.0.0.1:8786")
    if sum([args.scheduler is not None, args.workers is not None, bool(args.no_cluster)]) > 1:
        raise InputError(None, "--scheduler/--workers/--no-cluster", None, "give at most one of them")
    if args.workers is not None and not 1 <= args.workers <= MAX_WORKERS:
        raise InputError(None, "--workers", args.workers, f"must be within 1..{MAX_WORKERS}")


def runner_from_options(args, default: str = "cluster"):
    """The runner (a context manager) the options ask for; with none of them, ``default``:
    "cluster" (the embedded LocalCluster on the cores) or "in-process"."""
    none_given = args.scheduler is None and args.workers is None and not args.no_cluster
    in_process = bool(args.no_cluster) or (none_given and default == "in-process")
    return runner(args.scheduler, args.workers, in_process)


class InProcess:
    name = "in-process"
    workers = 1

    def map(self, fn: Callable, items: Iterable, window: int | None = None) -> Iterator:
        for i, it in enumerate(items):
            yield i, fn(it)

    def close(self):
        pass


class DaskRunner:
    """A dask.distributed client: embedded LocalCluster (loopback, no dashboard) or an existing one."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None, timeout_s: float = 60.0):
        import dask  # lazy: keeps dask off start-up
        from distributed import Client, LocalCluster  # lazy: keeps dask off start-up
        self.cluster = None
        # a loaded machine makes the event loop tick late: no warnings for that; a chunk may be retried
        # MALLOC_TRIM_THRESHOLD_ (Dask sets 65536 in its workers) also switches off glibc's dynamic mmap
        # threshold: every large numpy temporary is then mmapped and faulted in again; measured 20 %
        # slower flights (bench/bench_campaign.py). Unset for the embedded workers; see docs/campaigns.md
        # for external ones (WORKER_DASK_CONFIG).
        # One core per worker process (threads_per_worker=1): the flight kernel's own threads
        # (numba prange, OpenMP) would oversubscribe the cores two workers already use.
        dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                         "distributed.nanny.pre-spawn-environ.NUMBA_NUM_THREADS": "1",
                         "distributed.nanny.pre-spawn-environ.OMP_NUM_THREADS": "1",
                         "distributed.admin.tick.limit": "30s",
                         "distributed.scheduler.allowed-failures": 5})
        try:
            if scheduler:
                self.client = Client(scheduler, timeout=timeout_s)
                self.name = f"dask {scheduler}"
            else:
                n = workers or cores()
                # The worker processes start with SIGINT ignored (inherited through exec): a terminal's
                # Ctrl-C reaches the whole process group, and only this client shall handle it (cancel,
                # close the cluster, exit 130) instead of every worker printing a traceback.
                import signal
                import threading
                main = threading.current_thread() is threading.main_thread()
                old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
                try:
                    self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                                dashboard_address=None, silence_logs=40, memory_limit=0)
                finally:
                    if main:
                        signal.signal(signal.SIGINT, old)
                self.client = Client(self.cluster, timeout=timeout_s)
                self.name = f"dask LocalCluster ({n} workers)"
        except (OSError, TimeoutError) as e:
            self.close()
            raise InputError(None, "--scheduler" if scheduler else "--workers", scheduler or workers,
                             f"cannot reach a Dask cluster ({' '.join(str(e).split())[:160]})") from None
        self.workers = max(1, len(self.client.scheduler_info()["workers"]))

    def map(self, fn: Callable, items: Iterable, window: int | None = None, key_prefix: str = "nrv-chunk") -> Iterator:
        import secrets
        from distributed import as_completed  # lazy: keeps dask off start-up
        items = list(items)
        key_prefix = f"{key_prefix}-{secrets.token_hex(4)}"
        window = window or max(2, 2 * self._nworkers())
        futs = {}
        ac = as_completed()
        nxt = 0
        try:
            while nxt < len(items) and len(futs) < window:
                f = self.client.submit(fn, items[nxt], key=f"{key_prefix}-{nxt}", pure=False, retries=2)
                futs[f.key] = (nxt, f)
                ac.add(f)
                nxt += 1
            for f in ac:
                i, _ = futs.pop(f.key)
                res = f.result()
                f.release()
                if nxt < len(items):
                    g = self.client.submit(fn, items[nxt], key=f"{key_prefix}-{nxt}", pure=False, retries=2)
                    futs[g.key] = (nxt, g)
                    ac.add(g)
                    nxt += 1
                yield i, res
        finally:
            if futs:
                with contextlib.suppress(Exception):
                    self.client.cancel([f for _, f in futs.values()])

    def _nworkers(self) -> int:
        with contextlib.suppress(Exception):
            return max(1, len(self.client.scheduler_info()["workers"]))
        return self.workers

    def close(self):
        c, cl = getattr(self, "client", None), self.cluster
        self.client, self.cluster = None, None
        if c is not None:
            with contextlib.suppress(Exception):
                c.close(timeout=20)
        if cl is not None:
            with contextlib.suppress(Exception):
                cl.close(timeout=20)


#: Dask configuration for the project's external workers (a YAML file in a DASK_CONFIG directory)
WORKER_DASK_CONFIG = """distributed:
  nanny:
    pre-spawn-environ:
      MALLOC_TRIM_THRESHOLD_: null
      NUMBA_NUM_THREADS: "1"
      OMP_NUM_THREADS: "1"
"""


def make_runner(scheduler: str | None = None, workers: int | None = None, no_cluster: bool = False):
    if no_cluster:
        return InProcess()
    return DaskRunner(scheduler, workers)


@contextlib.contextmanager
def runner(scheduler=None, workers=None, no_cluster=False):
    r = make_runner(scheduler, workers, no_cluster)
    try:
        yield r
    finally:
        r.close()
