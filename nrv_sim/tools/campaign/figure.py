"""The convergence picture of a campaign (tool layer: matplotlib).

Left: P(fail) of each criterion and its 95 % Wilson interval against the flights flown (chunks
cumulated in index order), with the subset-simulation estimates and intervals when there are
some. Right: the histogram of q at deployment (the campaign's fixed bins, regrouped), the
800-2400 psf window and the paper-structure extremes [q_min, q_max] of the design (C_A at its
bounds before / after separation, everything else nominal): with only C_A dispersed no flight
may fall outside them.
"""
from __future__ import annotations

import numpy as np

from nrv_sim import units as u

from .stats import wilson
from nrv_sim.history import BoundSelect


def certified_q_psf(mission, settings: dict) -> tuple[float, float]:
    """(q_min, q_max) at deployment of the design's boundary-structure extremals, psf."""
    from nrv_sim.flight import fly_lanes  # lazy: keeps numba (the flight kernel) off start-up
    r = fly_lanes(mission, 2, history=BoundSelect(["max", "min"], ["min", "max"]), gamma0_deg=settings["gamma0_deg"],
                  threshold_g=settings["threshold_g"], t_sep_s=settings["t_sep_s"], t_cd_s=settings["t_cd_s"],
                  stop="chute", rtol=1e-9)
    q = u.pa_to_psf(r.state("chute_deploy")["q_pa"])
    return float(q[1]), float(q[0])


def convergence_figure(mission, settings, doc, conv, st, path):
    from nrv_sim.tools.plots import plt, save  # lazy: keeps matplotlib off start-up
    c = mission.criteria
    fig, axs = plt.subplots(1, 2, figsize=(12, 4.6))
    ax = axs[0]
    fp = doc["failure_probability"]
    for j, k in enumerate(k for k in fp if k != "no_deployment"):
        col = f"C{j}"
        if conv is not None and len(conv[0]):
            n, cnt = conv
            p = cnt[k] / n
            lo_hi = np.array([wilson(int(a), int(b)) for a, b in zip(cnt[k], n)])
            ax.plot(n, p, color=col, label=f"{k}: {fp[k]['p']:.2e}")
            ax.fill_between(n, lo_hi[:, 0], lo_hi[:, 1], color=col, alpha=0.15)
        if fp[k].get("method") == "subset":
            ax.errorbar([fp[k]["flights"]], [fp[k]["p"]], yerr=[[fp[k]["p"] - fp[k]["ci95"][0]],
                        [fp[k]["ci95"][1] - fp[k]["p"]]], fmt="o", color=col, capsize=4,
                        label=f"{k} (subset): {fp[k]['p']:.2e}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("flights flown")
    ax.set_ylabel("P(fail) with 95 % interval")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    ax = axs[1]
    h = st.h["q_deploy_psf"]
    span = (h.max - h.min) if h.n > 1 else 100.0
    group = max(1, int(round(max(span / 80.0, 5.0) / h.w)))     # ~80 bars over the occupied range
    inner = h.counts[1:-1]
    nb = len(inner) // group
    cnt = inner[:nb * group].reshape(nb, group).sum(axis=1)
    edges = h.lo + np.arange(nb + 1) * h.w * group
    nz = np.flatnonzero(cnt)
    if nz.size:
        a, b = max(0, nz[0] - 5), min(nb, nz[-1] + 6)
        ax.stairs(cnt[a:b], edges[a:b + 1], fill=True, alpha=0.6, label=f"{h.n} flights")
    for v, lab in ((c.q_deploy_min_pa, "window"), (c.q_deploy_max_pa, None)):
        ax.axvline(u.pa_to_psf(v), color="C3", ls="--", label=lab)
    qmin, qmax = certified_q_psf(mission, settings)
    ax.axvspan(qmin, qmax, color="g", alpha=0.08, label=f"C_A extremes [{qmin:.0f}, {qmax:.0f}] psf")
    ax.set_xlabel("q at chute deployment [psf]")
    ax.set_ylabel(f"flights per {group * h.w:g} psf")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.suptitle(f"{doc['campaign']['method']} campaign, {doc['n']} flights ({doc['campaign']['runner']}): "
                 f"P(any) = {fp['any']['p']:.2e} [{fp['any']['ci95'][0]:.2e}, {fp['any']['ci95'][1]:.2e}]", fontsize=10)
    fig.tight_layout()
    save(fig, path)
