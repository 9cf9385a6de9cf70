"""Figure of a design's certified worst cases: ``python -m nrv_design.tools.worst_figures --design FILE --out PNG``.

Re-flies the design file's worst-case histories (``worst_case.max``, ``.min`` and, in certified
designs, ``.hmin``, the lowest deployment) with the exact-event integrator and draws, against
time from the start at 100 kft: the band fraction f = (C_A - C_A_min) / (C_A_max - C_A_min) the
adversary chose, A_x with the g-switch level, q and the altitude with the 800-2400 psf window and
the 1500 ft floor at deployment. The constrained arc (A_x riding the threshold: within 0.01 g of
it before arming) is shaded on each flight, taken from the flown trajectory, not from the
optimiser's report.
"""
from __future__ import annotations

import sys

import numpy as np

from nrv_ros.args import ArgumentParser
from nrv_sim import units as u
from nrv_sim.designfile import design_point
from nrv_sim.errors import InputError, run_cli
from nrv_design.history_ext import stack
from nrv_sim.config import DEFAULT_MISSION, load_mission
from nrv_sim.designfile import load_design

LABELS = {"max": "q_max worst case", "min": "q_min worst case", "hmin": "lowest deployment"}
COLORS = {"max": "tab:red", "min": "tab:blue", "hmin": "tab:green"}
RIDE_TOL_G = 0.01


def fly_worst_cases(mission, doc) -> dict:
    """sense -> (trajectory dict, events {armed, separation, chute_deploy}, worst-case record)."""
    from nrv_design.core import Design, fly  # lazy: keeps numba (the flight kernel) off start-up
    from nrv_design.worstcase import fly_args, parse_worst_case  # lazy: keeps numba (the flight kernel) off start-up
    wcs = doc.get("worst_case")
    if not isinstance(wcs, dict):
        raise InputError(None, "worst_case", None, "the design file carries no worst-case histories")
    senses = [s for s in ("max", "min", "hmin") if s in wcs]
    parsed = {s: parse_worst_case(wcs[s], "design file", s) for s in senses}
    d = Design.of(doc)
    fl = fly(mission, stack([parsed[s][0] for s in senses]), rtol=1e-10, stop="chute", record=True,
             max_step_s=0.02, **fly_args(mission, d, [parsed[s][1] for s in senses]))
    out = {}
    for i, s in enumerate(senses):
        ev = {k: float(fl.t_s(k)[i]) for k in ("armed", "separation", "chute_deploy")}
        out[s] = (fl.trajectory(i), ev, wcs[s])
    return out


def riding_arcs(tr, t_arm, threshold_g, tol_g=RIDE_TOL_G):
    """[(t0, t1)] where A_x is within tol_g of the threshold before arming."""
    t, ax = np.asarray(tr["t_s"]), np.asarray(tr["ax_g"])
    o = np.argsort(t, kind="stable")
    t, ax = t[o], ax[o]
    on = (t < t_arm) & (ax >= threshold_g - tol_g)
    arcs, start = [], None
    for k in range(t.size):
        if on[k] and start is None:
            start = t[k]
        if start is not None and (not on[k] or k == t.size - 1):
            arcs.append((float(start), float(t[k])))
            start = None
    return [(a, b) for a, b in arcs if b - a > 0.05]


def draw(mission, doc, path):
    from nrv_sim.tools.plots import plt, save, use_file_backend  # lazy: keeps matplotlib off start-up
    use_file_backend()
    flown = fly_worst_cases(mission, doc)
    d = design_point(doc)
    thr = d["threshold_g"]
    c = mission.criteria
    fig, axs = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    fig.suptitle(f"certified worst cases: gamma0 {d['gamma0_deg']:.3f} deg, t_sep {d['t_sep_s']:.3f} s, "
                 f"t_cd {d['t_cd_s']:.3f} s (shaded: A_x riding {thr:g} g before arming)", fontsize=10)
    t_end = 0.0
    for s, (tr, ev, wc) in flown.items():
        col = COLORS[s]
        ts = np.asarray(tr["t_s"])
        o = np.argsort(ts, kind="stable")
        ts = ts[o]
        span = np.maximum(np.asarray(tr["ca_max"])[o] - np.asarray(tr["ca_min"])[o], 1e-12)
        f = np.clip((np.asarray(tr["ca"])[o] - np.asarray(tr["ca_min"])[o]) / span, 0, 1)
        lab = (f"{LABELS[s]}: q {wc['q_psf']:.1f} psf, h {wc['altitude_ft']:.0f} ft ({wc['source']})")
        axs[0].step(ts, f, where="post", color=col, lw=1.0, label=lab)
        axs[1].plot(ts, np.asarray(tr["ax_g"])[o], color=col, lw=1.0)
        axs[2].plot(ts, u.pa_to_psf(np.asarray(tr["q_pa"])[o]), color=col, lw=1.0)
        axs[3].plot(ts, u.m_to_ft(np.asarray(tr["altitude_m"])[o]) / 1000.0, color=col, lw=1.0)
        for a, b in riding_arcs(tr, ev["armed"], thr):
            for ax in axs[:2]:
                ax.axvspan(a, b, color=col, alpha=0.12, lw=0)
        for k, mk in (("armed", "o"), ("separation", "s"), ("chute_deploy", "v")):
            i = int(np.argmin(np.abs(ts - ev[k])))
            axs[2].plot(ts[i], u.pa_to_psf(np.asarray(tr["q_pa"])[o][i]), mk, color=col, ms=5)
        t_end = max(t_end, ev["chute_deploy"])
    axs[0].set_ylabel("band fraction f")
    axs[0].legend(fontsize=7, loc="upper right")
    axs[1].axhline(thr, color="k", lw=0.7, ls="--")
    axs[1].set_ylabel("A_x [g]")
    axs[1].set_ylim(0, max(60.0, thr * 1.6))
    lo, hi = u.pa_to_psf(c.q_deploy_min_pa), u.pa_to_psf(c.q_deploy_max_pa)
    axs[2].axhspan(lo, hi, color="0.9", lw=0)
    axs[2].set_yscale("log")
    axs[2].set_ylabel("q [psf] (o arm, s sep, v chute;\nshaded: 800-2400 psf)", fontsize=8)
    axs[3].axhline(u.m_to_ft(c.ground_altitude_m + c.deploy_altitude_min_m) / 1000.0, color="k", lw=0.7, ls="--")
    axs[3].set_ylabel("altitude [kft]")
    axs[3].set_xlabel("t [s] since 100 kft")
    axs[3].set_xlim(0, t_end + 1.0)
    for ax in axs:
        ax.grid(alpha=0.3)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    save(fig, path)
    return flown


def main(argv=None) -> int:
    ap = ArgumentParser(prog="python -m nrv_design.tools.worst_figures", description=__doc__.splitlines()[0])
    ap.add_argument("--design", required=True, help="design file (nrv_design.optimize --out)")
    ap.add_argument("--out", required=True, help="PNG to write")
    ap.add_argument("--mission", default=None)

    def run(a):
        m = load_mission(a.mission or DEFAULT_MISSION)
        doc = load_design(a.design, m)
        flown = draw(m, doc, a.out)
        for s, (tr, ev, wc) in flown.items():
            arcs = riding_arcs(tr, ev["armed"], design_point(doc)["threshold_g"])
            print(f"{LABELS[s]}: q {wc['q_psf']:.1f} psf, h {wc['altitude_ft']:.1f} ft, arming {ev['armed']:.3f} s, "
                  f"riding arc {', '.join(f'[{x:.2f}, {y:.2f}]' for x, y in arcs) or 'none'}")
        print(f"wrote {a.out}")
        return 0

    return run_cli(run, ap.parse_args(argv), prog="nrv_design.tools.worst_figures")


if __name__ == "__main__":
    sys.exit(main())
