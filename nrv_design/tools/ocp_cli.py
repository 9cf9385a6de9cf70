"""``python -m nrv_design.tools.ocp_cli``: the optimal-control inner problems (nrv_design.ocp) as
a command: q_max / q_min at a design, step-table CSVs of the optimal histories, JSON."""
from __future__ import annotations

from pathlib import Path

from nrv_sim.errors import InputError, run_cli

from nrv_design import ocp as _ocp
from nrv_design.core import Design
from nrv_timers.core import TimerSettings
from nrv_timers.options import add_timer_options
from nrv_design.outer import add_uncertainty_options, uncertainty_from_options
from nrv_design.ocp import solve_inner_ocp, summary_text, write_step_csv
from nrv_sim.config import DEFAULT_MISSION, load_mission
from nrv_ros.args import ArgumentParser


def main(argv=None) -> int:
    import json

    ap = ArgumentParser(prog="python -m nrv_design.tools.ocp_cli", description=_ocp.__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(DEFAULT_MISSION))
    ap.add_argument("--gamma0-deg", type=float, default=-27.55)
    add_timer_options(ap, TimerSettings())
    ap.add_argument("--sense", choices=("max", "min", "hmin", "both", "all"), default="both",
                    help="max / min of q at deployment, hmin: the lowest deployment altitude; both: max and min (default); all: the three")
    add_uncertainty_options(ap)
    ap.add_argument("--smooth-compare", action="store_true", help="also solve on smooth B-spline tables and re-fly")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--csv-out", default=None, help="directory for ocp_q_max.csv / ocp_q_min.csv / ocp_h_min.csv (step tables)")

    def run(a):
        m = load_mission(a.mission)
        d = Design(a.gamma0_deg, a.t_sep_s, a.t_cd_s, a.threshold_g)
        unc = {k: v for k, v in uncertainty_from_options(a).items() if v}
        senses = {"both": ("max", "min"), "all": ("max", "min", "hmin")}.get(a.sense, (a.sense,))
        if a.csv_out and not Path(a.csv_out).is_dir():
            raise InputError(None, "--csv-out", a.csv_out, "not a directory")
        out = {s: solve_inner_ocp(m, d, s, corners=unc, smooth_compare=a.smooth_compare and s != "hmin") for s in senses}
        if a.csv_out:
            dd = Path(a.csv_out)
            for s, r in out.items():
                write_step_csv(dd / ("ocp_h_min.csv" if s == "hmin" else f"ocp_q_{s}.csv"), r)
        if a.json:
            print(json.dumps({"schema": "nrv-ocp-result/1", **{s: r.as_dict() for s, r in out.items()}}, indent=1))
        else:
            for r in out.values():
                print(summary_text(r))
        return 0

    return run_cli(run, ap.parse_args(argv), prog="nrv_design.tools.ocp_cli")


if __name__ == "__main__":
    raise SystemExit(main())
