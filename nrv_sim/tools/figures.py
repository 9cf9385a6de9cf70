"""Documentation figures: ``python -m nrv_sim.tools.figures [--out docs/figures]``.

- aero_full_vehicle.png: C_A nominal and bounds against M/sqrt(Re per ft) (the paper's Fig. 1 analogue)
- aero_nose.png: nose-section C_A and bounds against Mach (Fig. 2 analogue)
- paper_cases.png: the paper's four check cases at its design point (q, h against time)
- flight_nominal.png: the default flight (h, V, q, A_x, C_A with bounds, events)
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from nrv_sim import units as u
from nrv_sim.paper import PAPER_CASES, PAPER_DESIGN
from nrv_sim.config import load_mission
from nrv_sim.flight import fly
from nrv_sim.errors import run_cli
from nrv_ros.args import ArgumentParser
from nrv_sim.outputs import check_output_dir
from nrv_sim.tools.plots import plot_flight, plt, save, use_file_backend

ROOT = Path(__file__).resolve().parents[2]


def aero_figures(m, out: Path):
    t = m.aero_full
    fig, ax = plt.subplots(figsize=(8, 4.2))
    ax.fill_between(t.x, t.ca_min, t.ca_max, color="0.85", label="bounds [C_A_min, C_A_max]")
    ax.plot(t.x, t.ca_nom, "k", label="nominal")
    ax.plot(t.x, t.ca_min, "C0", lw=0.8, label="C_A_min (late transition 58.7 kft)")
    ax.plot(t.x, t.ca_max, "C3", lw=0.8, label="C_A_max (early transition 72.3 kft)")
    # the altitude along the nominal trajectory on a secondary axis: mark 100/72.3/65.5/58.7/40 kft
    r = fly(m, record=True, stop="separation")
    tr = r.trajectory()
    xs = tr["mach"] / np.sqrt(u.per_m_to_per_ft(tr["reynolds_per_m"]))
    for hk in (100, 72.3, 65.5, 58.7, 40, 30):
        xi = np.interp(u.ft_to_m(hk * 1000), tr["altitude_m"][::-1], xs[::-1])
        ax.axvline(xi, color="0.6", lw=0.6, ls=":")
        ax.text(xi, 0.108, f"{hk:g} kft", rotation=90, fontsize=7, va="top", ha="right", color="0.4")
    ax.set_xscale("log")
    ax.set_xlim(xs.min() * 0.9, xs.max() * 1.1)
    ax.set_ylim(0.05, 0.11)
    ax.set_xlabel("M / sqrt(Re per ft)")
    ax.set_ylabel("C_A (full vehicle)")
    ax.set_title("Full vehicle C_A before separation (engineering build-up, calibrated): Fig. 1 analogue", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    save(fig, out / "aero_full_vehicle.png")
    t = m.aero_nose
    fig, ax = plt.subplots(figsize=(8, 4.2))
    ax.fill_between(t.x, t.ca_min, t.ca_max, color="0.85", label="bounds")
    ax.plot(t.x, t.ca_nom, "k", label="nominal")
    ax.set_xscale("log")
    ax.set_xlabel("Mach")
    ax.set_ylabel("C_A (nose section)")
    ax.set_title("Nose section C_A after separation (engineering build-up, calibrated): Fig. 2 analogue", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    save(fig, out / "aero_nose.png")


def paper_cases_figure(m, out: Path):
    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for (b, a, qp, _), c in zip(PAPER_CASES, ("C0", "C1", "C3", "C2")):
        r = fly(m, ca_before=b, ca_after=a, gamma0_deg=PAPER_DESIGN["gamma0_deg"], stop="touchdown")
        tr = r.trajectory()
        d = r.summary["deployment"]
        sel = tr["t_s"] <= d["t_s"] + 1.0
        axs[0].plot(tr["t_s"][sel], u.pa_to_psf(tr["q_pa"][sel]), c, label=f"C_A {b} before / {a} after: {d['q_psf']:.0f} psf (paper {qp:.0f})")
        axs[1].plot(tr["t_s"][sel], u.m_to_ft(tr["altitude_m"][sel]) / 1000, c)
        axs[0].plot(d["t_s"], d["q_psf"], "o", color=c)
        axs[1].plot(d["t_s"], d["h_ft"] / 1000, "o", color=c)
    axs[0].axhspan(800, 2400, color="g", alpha=0.08, label="deployment window 800-2400 psf")
    axs[0].set_yscale("log")
    axs[0].set_ylabel("q [psf]")
    axs[1].set_ylabel("h [kft]")
    axs[1].set_xlabel("t since 100 kft [s]")
    axs[0].legend(fontsize=7)
    axs[0].set_title("The paper's four C_A histories at its design point (gamma0 -27.55 deg, t_sep 2.5 s, t_cd 8.14 s)", fontsize=9)
    for ax in axs:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save(fig, out / "paper_cases.png")


def main(argv=None):
    ap = ArgumentParser(prog="python -m nrv_sim.tools.figures", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "figures"))
    a = ap.parse_args(argv)
    return run_cli(_run, a, prog="nrv_sim.tools.figures")


def _run(a) -> int:
    out = check_output_dir(a.out, "--out")      # before any work
    use_file_backend()
    out.mkdir(exist_ok=True)
    m = load_mission()
    aero_figures(m, out)
    paper_cases_figure(m, out)
    plot_flight(fly(m), out / "flight_nominal.png")
    print(f"figures written to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
