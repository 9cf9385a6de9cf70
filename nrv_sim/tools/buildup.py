"""``python -m nrv_sim.tools.buildup [--calibrate]``: rebuild the C_A tables from the build-up.

Builds ``aero_full_vehicle.csv`` and ``aero_nose.csv`` from ``data/aero_buildup.yaml`` with
:mod:`nrv_sim.aero_buildup`; ``--calibrate`` first re-fits the calibrated parameters to the
paper's four cases (:mod:`nrv_sim.tools.calibrate`) and rewrites them in the parameter file.
"""
from __future__ import annotations

import sys
from pathlib import Path

from nrv_sim.aero_buildup import DATA_DIR, PARAMS_FILE, build_tables, load_params, write_tables
from nrv_sim.config import load_vehicle
from nrv_sim.errors import run_cli
from nrv_ros.args import ArgumentParser
from nrv_sim.outputs import check_target
from nrv_sim.paper import paper_initial
from nrv_sim.tools.calibrate import calibrate


def main(argv=None):
    ap = ArgumentParser(prog="python -m nrv_sim.tools.buildup", description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", default=str(PARAMS_FILE), help="build-up parameter file (YAML)")
    ap.add_argument("--out-dir", default=str(DATA_DIR), help="where to write aero_full_vehicle.csv and aero_nose.csv")
    ap.add_argument("--calibrate", action="store_true", help="re-fit the calibrated parameters to the paper's results first")
    return run_cli(_run, ap.parse_args(argv), prog="nrv_sim.tools.buildup")


def _run(args) -> int:
    for name in ("aero_full_vehicle.csv", "aero_nose.csv"):     # before any work
        check_target(Path(args.out_dir) / name, "--out-dir")
    params = load_params(args.params)
    vehicle = load_vehicle(DATA_DIR / "vehicle_nrv.yaml")
    ini = paper_initial()
    if args.calibrate:
        params = calibrate(params, vehicle, ini, args.params)
    full, nose, info = build_tables(params["parameters"], vehicle, ini)
    write_tables(full, nose, args.out_dir)
    print(f"wrote {args.out_dir}/aero_full_vehicle.csv ({full.x.size} rows) and aero_nose.csv ({nose.x.size} rows); "
          f"fixed point in {info['iterations']} iterations")
    return 0


if __name__ == "__main__":
    sys.exit(main())
