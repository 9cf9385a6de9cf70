"""``python -m nrv_design.certify``: the independent worst-case search as a command (the search
itself is :mod:`nrv_design.search`, a pure core)."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from nrv_sim import units as u
from nrv_sim.errors import InputError, run_cli
from nrv_ros.args import ArgumentParser

from nrv_design.core import Design
from nrv_timers.core import SettingsError, TimerSettings
from nrv_timers.options import add_timer_options, settings_from_args
from nrv_design.outer import add_uncertainty_options, uncertainty_from_options
from nrv_design.search import *  # noqa: F401,F403 - the core's names, as before the split
from nrv_design.search import DEFAULT_SIZE, FAMILIES, SAMPLE_CHUNK, export_tables, format_report, search_worst_case
from nrv_sim.tools.campaign.runner import add_runner_options, check_runner_options, runner_from_options
from nrv_sim.designfile import load_design
from nrv_sim.config import DEFAULT_MISSION, load_mission

#: the default runner: the default --size is one chunk, which no cluster can share out, and an
#: embedded cluster's start (1-2 s, 7-15 s on a loaded machine) is as long as the whole search
DEFAULT_RUNNER = ("in this process (fastest for the default --size: one chunk; give --workers N or "
                  "--scheduler for large sizes)")


def build_parser():
    p = ArgumentParser(prog="python -m nrv_design.certify",
                                description="Worst-case search over admissible C_A histories (random families + batched "
                                            "refinement), independent of the optimiser.")
    p.add_argument("--design", default=None, metavar="FILE", help="design file (nrv-design/2, e.g. out/design.json)")
    p.add_argument("--gamma0-deg", type=float, default=None, help="design without a file: entry angle [deg]")
    add_timer_options(p, default_text="the design file's, else the paper's")
    p.add_argument("--mission", default=None, help="mission file (default: the paper's NRV)")
    p.add_argument("--size", type=int, default=DEFAULT_SIZE, help=f"random histories (default {DEFAULT_SIZE}, ~2-3 s)")
    p.add_argument("--seed", type=int, default=0, help="random seed (deterministic; default 0)")
    p.add_argument("--sense", choices=("both", "all", "max", "min", "hmin"), default="both",
                   help="both: max and min of q at deployment (default); hmin: the lowest deployment altitude; all: the three")
    p.add_argument("--refine-iters", type=int, default=3, help="compass-search iterations (default 3)")
    p.add_argument("--refine-top", type=int, default=2, help="best candidates refined per sense, besides the best ride and bang-bang ones (default 2)")
    g = p.add_argument_group("uncertainty corners (meaning as in python -m nrv_design.optimize)")
    add_uncertainty_options(g)
    r = p.add_argument_group("where the sampled histories fly (chunks as in python -m nrv_sim.montecarlo)")
    add_runner_options(r, DEFAULT_RUNNER)
    r.add_argument("--chunk-size", type=int, default=SAMPLE_CHUNK,
                   help=f"sampled histories per chunk (default {SAMPLE_CHUNK}); the result depends on it, "
                        "not on the runner or the number of workers")
    p.add_argument("--out", default=None, metavar="CSVDIR", help="write worst_q_max.csv / worst_q_min.csv step tables here")
    p.add_argument("--json", action="store_true", help="print the result (nrv-certify/1) as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return p


def _design_from_args(args, mission):
    if args.design:
        doc = load_design(args.design, mission)
        d = Design.of(doc)
    else:
        d = Design(-27.55, 2.5, 8.14, 35.0)
    for k in ("gamma0_deg", "t_sep_s", "t_cd_s", "threshold_g"):
        v = getattr(args, k)
        if v is not None:
            if not math.isfinite(v):
                raise InputError("command line", "--" + k.replace("_", "-"), v, "not finite")
            setattr(d, k, float(v))
    if not (-90 < d.gamma0_deg < 0):
        raise InputError("command line", "--gamma0-deg", d.gamma0_deg, "must be in (-90, 0)")
    try:
        settings_from_args(d, TimerSettings())       # the timer's own limits, named by their option
    except SettingsError as e:
        raise InputError("command line", e.field, e.value, e.reason) from None
    return d


def cmd(args) -> int:
    if args.size < len(FAMILIES) or args.size > 10 ** 6:
        raise InputError("command line", "--size", args.size, f"must be in [{len(FAMILIES)}, 1000000]")
    if args.refine_iters < 0 or args.refine_top < 1:
        raise InputError("command line", "--refine-iters/--refine-top", (args.refine_iters, args.refine_top), "must be >= 0 / >= 1")
    unc = uncertainty_from_options(args)
    for k, v in unc.items():
        if not (math.isfinite(v) and v >= 0):
            raise InputError("command line", k, v, "uncertainty must be finite and >= 0")
    if args.density_unc >= 0.5 or args.mass_unc >= 0.5:
        raise InputError("command line", "--density-unc/--mass-unc", max(args.density_unc, args.mass_unc), "must be < 0.5")
    if not 1 <= args.chunk_size <= 10 ** 6:
        raise InputError("command line", "--chunk-size", args.chunk_size, "must be in [1, 1000000]")
    check_runner_options(args)
    if args.out and not Path(args.out).is_dir():
        raise InputError(args.out, None, None, "output directory does not exist")
    mission = load_mission(args.mission or DEFAULT_MISSION)
    design = _design_from_args(args, mission)
    prog = None if args.quiet else (lambda msg: print(f"certify: {msg}", file=sys.stderr))
    with runner_from_options(args, "in-process") as r:
        res = search_worst_case(mission, design, sense=args.sense, size=args.size, seed=args.seed,
                                corners={k: v for k, v in unc.items() if v} or None, refine_top=args.refine_top,
                                refine_iters=args.refine_iters, progress=prog, runner=r, chunk=args.chunk_size)
    if args.out:
        export_tables(res, args.out, prog)
    if args.json:
        print(json.dumps(res.to_dict(), indent=2, allow_nan=False))
    else:
        print(format_report(res))
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return run_cli(cmd, args, "nrv_design.certify")


if __name__ == "__main__":
    sys.exit(main())
