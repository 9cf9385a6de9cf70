"""PNG plots of flights (matplotlib). Importing this module leaves the backend alone: the command
entry points choose it (:func:`use_file_backend`)."""
from __future__ import annotations

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from nrv_sim import units as u
from nrv_sim.errors import InputError
from nrv_sim.outputs import write_with

def use_file_backend() -> None:
    """The non-interactive Agg backend (PNG files): called by the commands that write plots
    (``python -m nrv_sim fly``, the Monte Carlo, the figures, ``nrv analyze``, the optimiser)."""
    matplotlib.use("Agg")


EVENT_STYLE = {"armed": ("tab:orange", "arm"), "peak_q": ("tab:gray", "peak q"), "separation": ("tab:red", "sep"),
               "chute_deploy": ("tab:green", "chute"), "drogue_full_open": ("tab:olive", "drogue open"),
               "main_line_stretch": ("tab:purple", "main"), "touchdown": ("k", "touchdown")}


def _mark(ax, events):
    for e in events:
        if e["name"] in EVENT_STYLE:
            c, _ = EVENT_STYLE[e["name"]]
            ax.axvline(e["t_s"], color=c, lw=0.8, ls="--", alpha=0.8)


def flight_axes(fig_title, n=5):
    fig, axs = plt.subplots(n, 1, figsize=(9, 2.1 * n), sharex=True)
    fig.suptitle(fig_title, fontsize=10)
    return fig, axs


def draw_flight(axs, tr, events, label=None, color=None, t_end=None, bounds=True):
    t = tr["t_s"]
    sel = slice(None) if t_end is None else (t <= t_end)
    t = t[sel]
    axs[0].plot(t, u.m_to_ft(tr["altitude_m"][sel]) / 1000, color=color, label=label)
    axs[0].set_ylabel("h [kft]")
    axs[1].plot(t, u.mps_to_fps(tr["velocity_mps"][sel]) / 1000, color=color)
    axs[1].set_ylabel("V [kft/s]")
    axs[2].plot(t, u.pa_to_psf(tr["q_pa"][sel]), color=color)
    axs[2].set_ylabel("q [psf]")
    axs[2].set_yscale("log")
    axs[3].plot(t, tr["ax_g"][sel], color=color)
    axs[3].set_ylabel("A_x [g]")
    axs[4].plot(t, tr["ca"][sel], color=color or "C0", lw=1.4, label="C_A flown" if label is None else None)
    if bounds:
        axs[4].fill_between(t, tr["ca_min"][sel], tr["ca_max"][sel], color="0.85", label="[C_A_min, C_A_max]", step=None)
        axs[4].plot(t, tr["ca_nom"][sel], color="0.4", lw=0.8, ls=":", label="C_A nominal")
    axs[4].set_ylabel("C_A")
    axs[4].set_xlabel("t since 100 kft [s]")
    for ax in axs:
        _mark(ax, events)
        ax.grid(alpha=0.3)


def save(fig, path):
    """Write the figure as PNG atomically (nrv_sim.outputs: only over a regular file)."""
    try:
        write_with(path, lambda t: fig.savefig(t, dpi=110, format="png"))
    finally:
        plt.close(fig)


def plot_flight(res, path, t_end=None):
    tr = res.trajectory()
    s = res.summary
    ev = s["events"]
    d = s.get("deployment")
    title = (f"NRV flight, C_A {s['ca_history'].get('before', s['ca_history']['kind'])}/"
             f"{s['ca_history'].get('after', '')}; gamma0 {s['settings']['gamma0_deg']:.2f} deg"
             + (f"; q at deployment {d['q_psf']:.0f} psf at {d['h_ft']:.0f} ft" if d else ""))
    fig, axs = flight_axes(title)
    if t_end is None and d is not None:
        t_end = d["t_s"] + 6.0
    draw_flight(axs, tr, ev, t_end=t_end)
    if t_end is not None:
        axs[-1].set_xlim(0, t_end)
    axs[4].legend(loc="upper left", fontsize=7)
    ymax = np.nanmax(tr["ca_max"][tr["t_s"] <= (t_end or np.inf)])
    axs[4].set_ylim(0, min(1.0, 1.15 * ymax))
    handles = [plt.Line2D([], [], color=c, ls="--", lw=0.8, label=l) for c, l in EVENT_STYLE.values()]
    axs[0].legend(handles=handles, fontsize=7, ncol=4, loc="upper right")
    fig.tight_layout()
    save(fig, path)
