"""``python -m nrv_sim.tools.buildup [--calibrate] [--force]``: rebuild the C_A tables from the build-up.

Builds ``aero_full_vehicle.csv`` and ``aero_nose.csv`` from ``data/aero_buildup.yaml`` with
:mod:`nrv_sim.aero_buildup`; ``--calibrate`` first re-fits the calibrated parameters to the
paper's four cases (:mod:`nrv_sim.tools.calibrate`) and rewrites them in the parameter file.

Where the output folder already holds both tables, built from the same parameters, and the
rebuild agrees with them to ``REPRODUCE_RTOL`` in every value, the tables are reproduced and left
as they are: their hashes are the mission's data hash, which every design file and bag records.
The build-up's fixed point is converged to 1e-6 and the tables are written to 8 significant
digits, so a rebuild in another environment (scipy, numpy, libm) moves their last digits; on this
machine the shipped tables come back within 7e-8. ``--force`` writes the rebuild anyway.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from nrv_sim.aero import AeroTable, load_table
from nrv_sim.aero_buildup import DATA_DIR, PARAMS_FILE, build_tables, load_params, write_tables
from nrv_sim.config import load_vehicle
from nrv_sim.errors import InputError, run_cli
from nrv_ros.args import ArgumentParser
from nrv_sim.outputs import check_target
from nrv_sim.paper import paper_initial
from nrv_sim.tools.calibrate import calibrate


def main(argv=None):
    ap = ArgumentParser(prog="python -m nrv_sim.tools.buildup", description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", default=str(PARAMS_FILE), help="build-up parameter file (YAML)")
    ap.add_argument("--out-dir", default=str(DATA_DIR), help="where to write aero_full_vehicle.csv and aero_nose.csv")
    ap.add_argument("--calibrate", action="store_true", help="re-fit the calibrated parameters to the paper's results first")
    ap.add_argument("--force", action="store_true",
                    help="write the rebuild even where it reproduces the tables already there")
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
    d = None if args.force else reproduced(Path(args.out_dir), full, nose)
    if d is not None and d <= REPRODUCE_RTOL:
        print(f"reproduced: {args.out_dir}/aero_full_vehicle.csv and aero_nose.csv agree with the rebuild to {d:.1e} "
              f"(the largest relative difference; tolerance {REPRODUCE_RTOL:g}); left as they are, so their hashes "
              f"(the data hash design files and bags record) stay; --force writes the rebuild")
        return 0
    write_tables(full, nose, args.out_dir)
    was = "" if d is None else f"; the tables there differed from it by up to {d:.1e} (relative)"
    print(f"wrote {args.out_dir}/aero_full_vehicle.csv ({full.x.size} rows) and aero_nose.csv ({nose.x.size} rows); "
          f"fixed point in {info['iterations']} iterations{was}")
    return 0


#: a rebuild reproduces tables already there when every value agrees to this relative difference
#: (the build-up's fixed point is converged to 1e-6)
REPRODUCE_RTOL = 1e-6


def reproduced(out_dir: Path, full: AeroTable, nose: AeroTable) -> float | None:
    """The largest relative difference between the tables in ``out_dir`` and the rebuild (the
    abscissa and the three C_A columns of both tables), or None where they cannot be compared: a
    table missing or unreadable, or built under other parameters (the ``params_sha256`` stamp),
    or with another abscissa or row count."""
    worst = 0.0
    for new, name in ((full, "aero_full_vehicle.csv"), (nose, "aero_nose.csv")):
        try:
            old = load_table(out_dir / name)
        except InputError:
            return None
        if (old.abscissa != new.abscissa or old.x.size != new.x.size
                or old.header.get("params_sha256") != new.header.get("params_sha256")):
            return None
        for a, b in ((old.x, new.x), (old.ca_min, new.ca_min), (old.ca_nom, new.ca_nom), (old.ca_max, new.ca_max)):
            worst = max(worst, float(np.max(np.abs(a - b) / np.abs(b))))
    return worst


if __name__ == "__main__":
    sys.exit(main())
