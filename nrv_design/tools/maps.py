"""Sensitivity maps and the extremal-structure map over t_cd (figures for docs/design.md).

- ``sensitivity_maps``: q_max and q_min (paper's boundary structure) over (t_sep, t_cd) at the
  design's gamma0 and over (gamma0, t_cd) at its t_sep; all grid points x 2 extremals are lanes
  of ONE batch per map.
- ``structure_map``: for t_cd over a range, the inner max / min problems solved with bang-bang
  switch times (``bangbang``, all t_cd values batched together), the boundary and all-min /
  all-max cases, and the Pontryagin check of each bang-bang extremal (one recorded batch): where
  the post-separation structure stops being "the boundary jump".
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from nrv_sim import units as u
from nrv_sim.history import BoundSelect

from nrv_design.bangbang import BBProblem, solve_bangbang, verify_bangbang
from nrv_design.core import Design, fly


def grid_q(m, designs, rtol=1e-7):
    """q_max (max/min), q_min (min/max), all-min, all-max [psf] and deployment altitudes [ft] per design."""
    n = len(designs)
    codes = [("max", "min"), ("min", "max"), ("min", "min"), ("max", "max")]
    rep = lambda a: np.repeat(np.asarray(a, float), len(codes))  # noqa: E731
    fl = fly(m, BoundSelect([c[0] for c in codes] * n, [c[1] for c in codes] * n),
             gamma0_deg=rep([d.gamma0_deg for d in designs]), t_sep_s=rep([d.t_sep_s for d in designs]),
             t_cd_s=rep([d.t_cd_s for d in designs]), threshold_g=rep([d.threshold_g for d in designs]),
             rtol=rtol, n=n * len(codes))
    q = u.pa_to_psf(fl.state("chute_deploy")["q_pa"]).reshape(n, len(codes))
    h = u.m_to_ft(fl.state("chute_deploy")["altitude_m"] - m.criteria.ground_altitude_m).reshape(n, len(codes))
    return q, h


def sensitivity_maps(m, opt: Design, outdir, n=15, window=(800.0, 2400.0), tsep_range=(2.3, 4.5),
                     tcd_range=(3.0, 14.0), g0_range=(-30.0, -25.0)):
    """Write design_sensitivity_tsep_tcd.png and design_sensitivity_gamma0_tcd.png into outdir."""
    out = {}
    tcd = np.linspace(*tcd_range, n)
    for name, xs, xlabel, mk in (
            ("tsep_tcd", np.linspace(*tsep_range, n), "t_sep after arming [s]", lambda x, c: replace(opt, t_sep_s=x, t_cd_s=c)),
            ("gamma0_tcd", np.linspace(*g0_range, n), "gamma0 [deg]", lambda x, c: replace(opt, gamma0_deg=x, t_cd_s=c))):
        X, C = np.meshgrid(xs, tcd, indexing="ij")
        designs = [mk(x, c) for x, c in zip(X.ravel(), C.ravel())]
        q, h = grid_q(m, designs)
        qx, qn = q[:, 0].reshape(X.shape), q[:, 1].reshape(X.shape)
        fig, axs = plt.subplots(1, 2, figsize=(11, 4.6), sharey=True)
        for ax, Z, title in ((axs[0], qx, "q_max (C_A max before / min after separation)"),
                             (axs[1], qn, "q_min (C_A min before / max after separation)")):
            cs = ax.contourf(X, C, Z, levels=np.linspace(0, 5000, 21), cmap="viridis", extend="max")
            fig.colorbar(cs, ax=ax, label="q at chute deployment [psf]")
            cl = ax.contour(X, C, Z, levels=list(window), colors=["w", "r"], linewidths=2)
            ax.clabel(cl, fmt="%.0f psf")
            x0 = opt.t_sep_s if name == "tsep_tcd" else opt.gamma0_deg
            ax.plot([x0], [opt.t_cd_s], "r*", ms=14, mec="k", label="optimum (G)")
            ax.set_xlabel(xlabel)
            ax.set_title(title, fontsize=9)
            ax.legend(loc="upper right", fontsize=8)
        axs[0].set_ylabel("t_cd after separation [s]")
        ok = (qx <= window[1]) & (qn >= window[0])
        for ax in axs:
            ax.contourf(X, C, ok.astype(float), levels=[0.5, 1.5], colors="none", hatches=["//"])
        for ax in axs:
            ax.text(0.02, 0.02, "white area: no deployment (lands first)", transform=ax.transAxes, fontsize=7)
        fixed = f"gamma0 = {opt.gamma0_deg:.2f} deg" if name == "tsep_tcd" else f"t_sep = {opt.t_sep_s:.2f} s"
        fig.suptitle(f"Sensitivity of the worst-case q ({fixed}); hatched: both inside {window[0]:.0f}-{window[1]:.0f} psf",
                     fontsize=10)
        fig.tight_layout()
        p = Path(outdir) / f"design_sensitivity_{name}.png"
        p.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(p, dpi=110)
        plt.close(fig)
        out[name] = {"path": str(p), "x": xs.tolist(), "t_cd": tcd.tolist(), "q_max": qx.tolist(), "q_min": qn.tolist(),
                     "feasible_fraction": float(ok.mean())}
    return out


def structure_map(m, opt: Design, t_cds=(0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0), grid=7,
                  rounds=8, outpath=None, progress=None):
    """Inner problems over t_cd (bang-bang switch times, batched) and their Pontryagin checks."""
    designs = [replace(opt, t_cd_s=float(c)) for c in t_cds]
    probs = [BBProblem(d, s) for d in designs for s in ("max", "min")]
    res = solve_bangbang(m, probs, grid=grid, rounds=rounds, progress=progress)
    cs, _ = verify_bangbang(m, res, max_step_s=0.02)
    qb, _ = grid_q(m, designs)
    rows = []
    for i, c in enumerate(t_cds):
        rx, rn = res[2 * i], res[2 * i + 1]
        cx, cn = cs[2 * i], cs[2 * i + 1]
        row = {"t_cd_s": float(c), "q_max_bb_psf": rx.q_psf, "q_min_bb_psf": rn.q_psf,
               "q_max_boundary_psf": float(qb[i, 0]), "q_min_boundary_psf": float(qb[i, 1]),
               "q_all_min_psf": float(qb[i, 2]), "q_all_max_psf": float(qb[i, 3]),
               "max_switches_s": rx.switches_s.tolist(), "min_switches_s": rn.switches_s.tolist(),
               "max_t_arm_s": rx.t_arm_s, "max_t_sep_s": rx.t_sep_s, "min_t_arm_s": rn.t_arm_s, "min_t_sep_s": rn.t_sep_s,
               "pontryagin_max": cx.agreement, "pontryagin_min": cn.agreement,
               "pontryagin_after_max": cx.agreement_after, "pontryagin_after_min": cn.agreement_after,
               "sigma_zeros_after_sep_max": [s for s in cx.switches_s if s > cx.t_sep_s + 1e-6],
               "sigma_zeros_after_sep_min": [s for s in cn.switches_s if s > cn.t_sep_s + 1e-6]}
        # which boundary case is extreme: the boundary jump (max/min) vs no jump (all-min) for q_max
        row["boundary_jump_max"] = bool(qb[i, 0] >= qb[i, 2])
        row["boundary_jump_min"] = bool(qb[i, 1] <= qb[i, 3])
        # is the max-segment after arming still before separation (q_max), min-segment (q_min)?
        row["max_segment_s"] = float(max(0.0, min(rx.switches_s[1], rx.t_sep_s) - max(rx.switches_s[0], rx.t_arm_s)))
        rows.append(row)
    if outpath:
        _plot_structure(rows, opt, outpath)
    return rows


def _plot_structure(rows, opt, outpath):
    t = np.array([r["t_cd_s"] for r in rows])
    g = lambda k: np.array([r[k] for r in rows], float)  # noqa: E731
    fig, axs = plt.subplots(3, 1, figsize=(8, 9.5), sharex=True)
    ax = axs[0]
    ax.plot(t, g("q_max_bb_psf"), "r-o", label="q_max, bang-bang switch times (arming as control)")
    ax.plot(t, g("q_max_boundary_psf"), "r--s", label="q_max, boundary jump (C_A max / min)")
    ax.plot(t, g("q_all_min_psf"), "m:^", label="all C_A_min")
    ax.plot(t, g("q_min_bb_psf"), "b-o", label="q_min, bang-bang switch times")
    ax.plot(t, g("q_min_boundary_psf"), "b--s", label="q_min, boundary jump (C_A min / max)")
    ax.plot(t, g("q_all_max_psf"), "c:v", label="all C_A_max")
    ax.axvline(opt.t_cd_s, color="k", lw=0.8)
    ax.set_ylabel("q at chute deployment [psf]")
    ax.legend(fontsize=7)
    ax.set_title(f"Extremal structure over t_cd (gamma0 = {opt.gamma0_deg:.2f} deg, t_sep = {opt.t_sep_s:.2f} s)",
                 fontsize=10)
    ax = axs[1]
    for k, lab, c in (("max", "q_max", "r"), ("min", "q_min", "b")):
        sw = np.array([r[f"{k}_switches_s"] for r in rows])
        ta = g(f"{k}_t_arm_s")
        ts = g(f"{k}_t_sep_s")
        ax.plot(t, sw[:, 0] - ta, c + "-o", label=f"{lab}: first switch - t_arm")
        ax.plot(t, sw[:, 1] - ts, c + "--s", label=f"{lab}: second switch - t_sep")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_ylabel("switch time relative [s]")
    ax.legend(fontsize=7)
    ax = axs[2]
    ax.plot(t, 100 * g("pontryagin_after_max"), "r-o", label="q_max extremal, after separation")
    ax.plot(t, 100 * g("pontryagin_after_min"), "b-o", label="q_min extremal, after separation")
    ax.plot(t, 100 * g("pontryagin_max"), "r:", label="q_max, whole flight")
    ax.plot(t, 100 * g("pontryagin_min"), "b:", label="q_min, whole flight")
    ax.set_ylabel("Pontryagin agreement [%]")
    ax.set_xlabel("t_cd after separation [s]")
    ax.legend(fontsize=7)
    fig.tight_layout()
    Path(outpath).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(outpath, dpi=110)
    plt.close(fig)


def structure_table(rows) -> str:
    L = ["| t_cd [s] | q_max bb | q_max boundary | all-min | q_min bb | q_min boundary | all-max | "
         "q_max switches - (t_arm, t_sep) [s] | q_min switches - (t_arm, t_sep) [s] | Pontryagin after sep max / min [%] |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        sx, sn = r["max_switches_s"], r["min_switches_s"]
        L.append(f"| {r['t_cd_s']:.1f} | {r['q_max_bb_psf']:.0f} | {r['q_max_boundary_psf']:.0f} | {r['q_all_min_psf']:.0f} | "
                 f"{r['q_min_bb_psf']:.0f} | {r['q_min_boundary_psf']:.0f} | {r['q_all_max_psf']:.0f} | "
                 f"{sx[0] - r['max_t_arm_s']:+.3f}, {sx[1] - r['max_t_sep_s']:+.2f} | "
                 f"{sn[0] - r['min_t_arm_s']:+.3f}, {sn[1] - r['min_t_sep_s']:+.2f} | "
                 f"{100 * r['pontryagin_after_max']:.1f} / {100 * r['pontryagin_after_min']:.1f} |")
    return "\n".join(L)
