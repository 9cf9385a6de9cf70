"""Monte Carlo dispersion analysis: ``python -m nrv_sim.montecarlo``.

Flies N dispersed trajectories of one design and reports the distribution of the dynamic
pressure and altitude at chute deployment (and, with ``--to-touchdown``, the touchdown speed)
with the probability of failing each recovery criterion and its 95 % confidence interval
(Wilson score). Every run is a campaign (nrv_sim/tools/campaign, docs/campaigns.md): the
flights run in chunks (default: on an embedded Dask LocalCluster of one worker per core,
loopback only; ``--no-cluster`` in this process; ``--scheduler`` an existing cluster), the
statistics are merged exactly as the chunks arrive and nothing of size N is held here;
per-flight results go to ``--parquet DIR`` (``--csv`` is refused).

Dispersions (1-sigma, normal unless said; each can be set to 0; or a ``--dispersions`` file):
- C_A before and after separation: a constant fraction f of the way from C_A_min to C_A_max
  per segment, f ~ uniform(0, 1) independently for the two segments (the C_A band is the
  paper's uncertainty; the band itself still depends on Mach and Reynolds number);
- atmospheric density scale (``--density-sigma``), vehicle mass scale (``--mass-sigma``),
  entry speed (``--v0-sigma-fps``), entry angle (``--gamma0-sigma-deg``);
- timer hardware: clock drift (``--clock-sigma-ppm``) and g-switch threshold offset
  (``--threshold-sigma-g``).
Flight i draws its standard normals from ``SeedSequence(seed, spawn_key=(i // 1000,))``: the
same seed gives the same samples and the same answer on any runner and any number of workers.

``fly_dispersed`` (one in-memory batch, ``numpy.random.default_rng(seed)``) stays as a library
function for the tests that check a lane against the single flight.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import sys

import numpy as np

from nrv_sim import units as u
from nrv_sim.config import DEFAULT_MISSION, check_entry_angle, load_mission
from nrv_sim.designfile import design_point, load_design
from nrv_sim.errors import InputError, run_cli
from nrv_ros.args import ArgumentParser
from nrv_sim.flight import code_version, fly_lanes
from nrv_sim.history import Sin2Poly
from nrv_sim.outputs import Outputs
from nrv_sim.tools.campaign import cli as campaign_cli
from nrv_sim.hardware import HardwareModel
from nrv_timers.core import SettingsError, TimerSettings, validate_settings
from nrv_timers.options import TIMER_OPTIONS, add_timer_options

DEFAULTS = {"density_sigma": 0.03, "mass_sigma": 0.01, "v0_sigma_fps": 30.0, "gamma0_sigma_deg": 0.1,
            "clock_sigma_ppm": 100.0, "threshold_sigma_g": 0.5}
#: physical upper limits of the 1-sigma dispersions (inclusive; each may be 0). The entry speed
#: sigma is further limited to a sixth of the entry speed (no lane starts at a negative speed).
SIGMA_MAX = {"density_sigma": 0.25, "mass_sigma": 0.1, "v0_sigma_fps": 2000.0, "gamma0_sigma_deg": 5.0,
             "clock_sigma_ppm": 1e4, "threshold_sigma_g": 5.0}


def draw(n: int, seed: int, sig: dict, gamma0_deg: float, v0_mps: float) -> dict:
    """The dispersed inputs of n lanes (SI), in a fixed draw order."""
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((6, n))
    f = rng.random((2, n))
    return {
        "f_before": f[0], "f_after": f[1],
        "density_scale": np.clip(1.0 + sig["density_sigma"] * z[0], 0.5, 1.5),
        "mass_scale": np.clip(1.0 + sig["mass_sigma"] * z[1], 0.8, 1.2),
        "velocity0_mps": np.maximum(v0_mps + u.fps_to_mps(sig["v0_sigma_fps"]) * z[2], 0.1 * v0_mps),
        "gamma0_deg": np.clip(gamma0_deg + sig["gamma0_sigma_deg"] * z[3], -89.9, -1.0),
        "clock_drift_ppm": sig["clock_sigma_ppm"] * z[4],
        "threshold_offset_g": sig["threshold_sigma_g"] * z[5],
    }


def fly_dispersed(mission, n: int, seed: int, sig: dict, *, threshold_g, t_sep_s, t_cd_s, gamma0_deg,
                  to_touchdown=False, rtol=1e-8):
    """Fly the n dispersed lanes as one batch; returns (inputs, FlightResults)."""
    x = draw(n, seed, sig, gamma0_deg, mission.initial.velocity_mps)
    # a g-switch closes above 0 g in every lane (the sigma is at most a sixth of the threshold)
    x["threshold_offset_g"] = np.maximum(x["threshold_offset_g"], -0.9 * float(threshold_g))
    hw = [HardwareModel(clock_drift_ppm=float(d), threshold_offset_g=float(o))
          for d, o in zip(x["clock_drift_ppm"], x["threshold_offset_g"])]
    # C_A = Cmin + (Cmax - Cmin) sin^2 p with a constant p per segment: sin^2 p = f
    hist = Sin2Poly(np.arcsin(np.sqrt(x["f_before"]))[:, None], np.arcsin(np.sqrt(x["f_after"]))[:, None])
    return x, fly_lanes(mission, n, history=hist, gamma0_deg=x["gamma0_deg"], velocity0_mps=x["velocity0_mps"],
                        density_scale=x["density_scale"], mass_scale=x["mass_scale"], threshold_g=threshold_g,
                        t_sep_s=t_sep_s, t_cd_s=t_cd_s, hardware=hw, stop="touchdown" if to_touchdown else "chute",
                        rtol=rtol)


def build_parser():
    ap = ArgumentParser(prog="python -m nrv_sim.montecarlo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=2000, help="number of dispersed trajectories (default 2000)")
    ap.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    ap.add_argument("--mission", default=None, help="mission file (default: the paper's NRV)")
    ap.add_argument("--design", default=None, metavar="FILE", help="design file (nrv-design/2) whose timer settings and gamma0 to fly")
    add_timer_options(ap, default_text="the design file's, else the mission's")
    ap.add_argument("--gamma0-deg", type=float, default=None, help="nominal entry angle, deg")
    for k, v in DEFAULTS.items():
        ap.add_argument("--" + k.replace("_", "-"), type=float, default=v,
                        help=f"1-sigma (default {v:g}; 0 .. {SIGMA_MAX[k]:g})")
    ap.add_argument("--to-touchdown", action="store_true", help="fly every lane to touchdown (touchdown speed statistics; slower)")
    ap.add_argument("--json", action="store_true", help="print the result as JSON (schema nrv-montecarlo/1)")
    ap.add_argument("--csv", default=None, metavar="PATH",
                    help="refused: the flights run in chunks; per-flight results go to --parquet DIR")
    ap.add_argument("--plot", default=None, metavar="PATH",
                    help="write a PNG: P(fail) against the flights flown, and q at deployment's histogram with the window")
    campaign_cli.add_options(ap)      # issue 14: chunked campaigns on Dask (nrv_sim/tools/campaign)
    return ap


def _settings(args, mission):
    s = {"threshold_g": mission.timer.threshold_g, "t_sep_s": mission.timer.t_sep_s, "t_cd_s": mission.timer.t_cd_s,
         "gamma0_deg": u.rad_to_deg(mission.initial.flight_path_angle_rad), "design": None}
    if args.design:
        s.update(design_point(load_design(args.design, mission)))
        s["design"] = str(args.design)
    for k in ("threshold_g", "t_sep_s", "t_cd_s", "gamma0_deg"):
        if getattr(args, k) is not None:
            s[k] = float(getattr(args, k))
    return s


def _check(args):
    """Every option, before any work (InputError naming the option)."""
    if not 1 <= args.n <= 1_000_000:
        raise InputError(None, "--n", args.n, "must be within 1..1000000")
    if args.seed < 0:
        raise InputError(None, "--seed", args.seed, "must be >= 0")
    for k in DEFAULTS:
        v = getattr(args, k)
        if not (math.isfinite(v) and 0 <= v <= SIGMA_MAX[k]):
            raise InputError(None, "--" + k.replace("_", "-"), v, f"must be a finite sigma within [0, {SIGMA_MAX[k]:g}]")
    for k in ("threshold_g", "t_sep_s", "t_cd_s"):
        v = getattr(args, k)
        if v is not None and not math.isfinite(v):
            raise InputError(None, "--" + k.replace("_", "-"), v, "not finite")
    if args.gamma0_deg is not None:
        check_entry_angle(args.gamma0_deg, None, "--gamma0-deg")


def _check_v0_sigma(args, mission):
    v0_fps = u.mps_to_fps(mission.initial.velocity_mps)
    if args.v0_sigma_fps > v0_fps / 6:
        raise InputError(None, "--v0-sigma-fps", args.v0_sigma_fps,
                         f"must be <= a sixth of the entry speed ({v0_fps / 6:.0f} ft/s)")


def _check_timer(s):
    """The timer settings (mission, design or options) by the timer's own rules, before the flights."""
    try:
        validate_settings(TimerSettings(s["threshold_g"], s["t_sep_s"], s["t_cd_s"]))
    except SettingsError as e:
        raise InputError(None, TIMER_OPTIONS[e.field], e.value, e.reason) from None


def run(args) -> int:
    _check(args)
    campaign_cli.check(args, DEFAULTS)
    out = Outputs()          # outputs checked before any work, committed together at the end
    plot_tmp = out.add(args.plot, "--plot", suffix=".png") if args.plot is not None else None
    mission = load_mission(args.mission or DEFAULT_MISSION)
    _check_v0_sigma(args, mission)
    s = _settings(args, mission)
    sig = {k: float(getattr(args, k)) for k in DEFAULTS}
    _check_timer(s)
    if sig["threshold_sigma_g"] > s["threshold_g"] / 6:
        raise InputError(None, "--threshold-sigma-g", sig["threshold_sigma_g"],
                         f"must be <= a sixth of the threshold ({s['threshold_g'] / 6:g} g)")
    with out:                         # the chunked campaign; --plot committed only when it completes
        doc = campaign_cli.run(args, mission, s, sig, SIGMA_MAX, plot_tmp=plot_tmp)
    doc = {"schema": "nrv-montecarlo/1", **doc,
           "provenance": {"code_version": code_version(), "hashes": mission.hashes(), "data_hash": mission.data_hash(),
                          "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}}
    print(json.dumps(doc, indent=2) if args.json else report(doc) + campaign_cli.report_lines(doc))
    return 0


def report(doc: dict) -> str:
    s = doc["settings"]
    L = [f"Monte Carlo: {doc['n']} dispersed flights (seed {doc['seed']}) of threshold {s['threshold_g']:g} g, "
         f"t_sep {s['t_sep_s']:g} s, t_cd {s['t_cd_s']:g} s, gamma0 {s['gamma0_deg']:.3f} deg"
         + (f" (design {s['design']})" if s["design"] else ""),
         "dispersions (1-sigma): " + ", ".join(f"{k} {v:g}" for k, v in doc["sigmas"].items()) + "; C_A: " + doc["ca"], ""]
    for key, label, unit in (("q_deploy_psf", "q at deployment", "psf"), ("h_deploy_ft", "deployment altitude", "ft"),
                             ("touchdown_fps", "touchdown speed", "ft/s")):
        st = doc.get(key)
        if not st or not st.get("n"):
            continue
        L.append(f"{label:<20} mean {st['mean']:9.1f}  std {st['std']:8.1f}  min {st['min']:9.1f}  "
                 f"p1 {st['p1']:9.1f}  median {st['median']:9.1f}  p99 {st['p99']:9.1f}  max {st['max']:9.1f} {unit}")
    L.append("")
    L.append("probability of failing (95 % confidence interval):")
    for k, v in doc["failure_probability"].items():
        L.append(f"  {k:<24} {v['count']:6d}  {100 * v['p']:6.2f} %  [{100 * v['ci95'][0]:.2f}, {100 * v['ci95'][1]:.2f}] %")
    L.append(f"\n{doc['trajectories_per_s']:.0f} trajectories/s ({doc['wall_s']:.2f} s wall)")
    return "\n".join(L)


def main(argv=None) -> int:
    return run_cli(run, build_parser().parse_args(argv), prog="nrv_sim.montecarlo")


if __name__ == "__main__":
    sys.exit(main())
