"""The deterministic numbers the docs quote, generated: ``python -m nrv_design.tools.docnumbers``.

``make docs-figures`` runs it. It computes the numbers README.md and docs/*.md quote about the
paper's reproduction -- the four paper cases, the speed at 100 kft from the paper's 300 kft state,
the ``--method paper`` design and its basins, the default certified design and its certified worst
case -- writes them to ``docs/generated/numbers.json`` (each entry: value, unit, how it was
computed, the tolerance a recomputation must meet), and rewrites every generated block of the
docs from that file::

    <!-- numbers:NAME -->
    ...rendered from numbers.json by RENDER[NAME]...
    <!-- /numbers -->

``--render-only`` rewrites the blocks from the committed JSON without computing anything (seconds).
``tests/test_docs_numbers.py`` holds every block equal to what this module renders from the JSON
(so a hand-edited number fails ``make test``) and recomputes the cheap entries within their
tolerance. Benchmark figures (wall times) are not quoted here: they depend on the machine.
"""
from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from nrv_ros.args import ArgumentParser
from nrv_sim import units as u
from nrv_sim.batch import Flight
from nrv_sim.config import load_mission
from nrv_sim.errors import run_cli
from nrv_sim.outputs import write_text
from nrv_sim.paper import PAPER_CASES, PAPER_DESIGN, PAPER_ENTRY, PAPER_TABLE3, fly_paper_cases

ROOT = Path(__file__).resolve().parents[2]
NUMBERS = ROOT / "docs" / "generated" / "numbers.json"
SCHEMA = "nrv-doc-numbers/1"
#: the documents whose generated blocks this module owns
DOCS = ("README.md", "docs/design.md")
BLOCK = re.compile(r"<!-- numbers:(?P<name>[a-z0-9_]+) -->\n(?P<body>.*?)<!-- /numbers -->", re.S)
#: the 300 kft state of the paper (text): 300 kft, 19,080.5 ft/s
V300_FPS = 19080.5


# ------------------------------------------------------------------ computing
def paper_cases(mission) -> dict:
    """The four C_A histories at the paper's design point (``nrv_sim.paper.fly_paper_cases``, rtol 1e-10)."""
    q, h, r = fly_paper_cases(mission, rtol=1e-10)
    st = r.state("chute_deploy")
    delay = r.t_s("peak_q") - r.t_s("armed")
    rows = [{"before": b, "after": a, "paper_q_psf": qp, "q_psf": round(float(u.pa_to_psf(qi)), 3),
             "h_deploy_ft": round(float(u.m_to_ft(hi)), 2), "mach": round(float(mi), 4),
             "peak_q_delay_s": round(float(di), 5)}
            for (b, a, qp, _), qi, hi, mi, di in zip(PAPER_CASES, q, h, st["mach"], delay)]
    return {"value": rows, "unit": "psf, ft, -, s",
            "how": "nrv_sim.paper.fly_paper_cases(load_mission(), rtol=1e-10): q, altitude and Mach at chute "
                   "deployment, peak-q time minus arming time, per C_A history (before/after separation)",
            "tolerance": {"q_psf": 0.05, "h_deploy_ft": 0.5, "mach": 0.001, "peak_q_delay_s": 0.001}}


def v100_from_300kft(mission) -> dict:
    """The speed at 100 kft from the paper's 300 kft state, at the 300 kft angle that gives the
    paper's -27.55 deg at 100 kft (secant; as tests/test_physics.py computes it)."""
    h100 = u.ft_to_m(PAPER_ENTRY["altitude_ft"])
    target = PAPER_DESIGN["gamma0_deg"]

    def at_100kft(g300):
        fl = Flight(mission, 1, altitude0_m=u.ft_to_m(300000.0), velocity0_mps=u.fps_to_mps(V300_FPS),
                    gamma0_rad=math.radians(g300), record=True)
        fl.run(t_until=40.0)
        tr = fl.trajectory(0)
        h = tr["altitude_m"][::-1]
        return (float(np.interp(h100, h, tr["velocity_mps"][::-1])),
                math.degrees(float(np.interp(h100, h, tr["flight_path_angle_rad"][::-1]))))

    g_a, g_b = -25.5, -26.0
    f_a, f_b = at_100kft(g_a)[1] - target, at_100kft(g_b)[1] - target
    for _ in range(8):
        g_c = g_b - f_b * (g_b - g_a) / (f_b - f_a)
        g_a, f_a, g_b = g_b, f_b, g_c
        v, gam = at_100kft(g_b)
        f_b = gam - target
        if abs(f_b) < 1e-6:
            break
    return {"value": {"v100_fps": round(u.mps_to_fps(v), 3), "gamma300_deg": round(g_b, 5),
                      "paper_v100_fps": PAPER_ENTRY["velocity_fps"]},
            "unit": "ft/s, deg",
            "how": "nrv_sim.batch.Flight from 300 kft at 19,080.5 ft/s, nominal C_A, the 300 kft angle found by "
                   "secant so that the path angle at 100 kft is -27.55 deg; the speed interpolated at 100 kft",
            "tolerance": {"v100_fps": 0.05, "gamma300_deg": 1e-3}}


def search_at_paper_point() -> dict:
    """``python -m nrv_design.certify`` at the paper's point (size 800, seed 0: the defaults)."""
    d = _command("nrv_design.certify", "--gamma0-deg", str(PAPER_DESIGN["gamma0_deg"]), "--t-sep-s",
                 str(PAPER_DESIGN["t_sep_s"]), "--t-cd-s", str(PAPER_DESIGN["t_cd_s"]), "--json", "--quiet")
    return {"value": {"size": d["size"], "seed": d["seed"],
                      "q_max_psf": round(d["max"]["q_psf"], 3), "q_max_family": d["max"]["family"],
                      "q_min_psf": round(d["min"]["q_psf"], 3), "q_min_family": d["min"]["family"]},
            "unit": "psf",
            "how": "python -m nrv_design.certify --gamma0-deg -27.55 --t-sep-s 2.5 --t-cd-s 8.14 --json "
                   "(the independent worst-case search, default size 800, seed 0; extremes re-flown at rtol 1e-10)",
            "tolerance": {"q_psf": 0.05}}


def _command(module, *args) -> dict:
    r = subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, capture_output=True, text=True, check=False)
    if r.returncode != 0:
        raise RuntimeError(f"{module} {' '.join(args)} failed:\n{r.stderr[-2000:]}")
    return json.loads(r.stdout)


def _optimize(*args) -> dict:
    return _command("nrv_design.optimize", "--json", "--quiet", *args)


def _design(d) -> dict:
    return {k: round(float(d[k]), 8) for k in ("gamma0_deg", "t_sep_s", "t_cd_s")}


def paper_method(out_dir: Path) -> dict:
    """``python -m nrv_design.optimize --method paper --no-certify --json``: its design and basins."""
    d = _optimize("--method", "paper", "--no-certify", "--out", str(out_dir / "design_paper.json"))
    pm = d["methods"]["paper"]
    grid = pm["outer_search"]["grid"]
    basins = [{"design": _design(b["design"]), "G": round(b["G"], 1), "q_max_psf": round(b["q_max_psf"], 3),
               "q_min_psf": round(b["q_min_psf"], 3), "h_deploy_q_max_ft": round(b["h_deploy_q_max_ft"], 2),
               "h_deploy_q_min_ft": round(b["h_deploy_q_min_ft"], 2), "peak_q_delay_s": round(b["peak_q_delay_s"], 4),
               "active_constraints": b["active_constraints"], "grid_points": b["grid_points"],
               "grid_minima": b["grid_minima"], "starts": b["starts"], "chosen": b["chosen"]}
              for b in d["basins"]]
    return {"value": {"design": _design(d), "q_max_psf": round(pm["q_max_psf"], 3), "q_min_psf": round(pm["q_min_psf"], 3),
                      "G": round(pm["G"], 1), "grid_designs": grid["designs"],
                      "grid_feasible_columns": grid["feasible_columns"], "basins": basins},
            "unit": "deg, s, s, psf, ft, psf^2",
            "how": "python -m nrv_design.optimize --method paper --no-certify --json: the design, methods.paper "
                   "(the boundary structure's q and G), basins, methods.paper.outer_search.grid",
            "tolerance": {"design": 0.01, "q_psf": 0.5, "G_rel": 1e-3},
            "held_by": "tests/test_basins.py (BASIN_1, BASIN_2)"}


def paper_bangbang(out_dir: Path) -> dict:
    """``python -m nrv_design.optimize --method paper --no-certify --bangbang --json`` and its design
    file: the boundary structure's numbers, the between check, the bang-bang and sin^2 extremals."""
    out = out_dir / "design_paper_bangbang.json"
    d = _optimize("--method", "paper", "--no-certify", "--bangbang", "--out", str(out))
    f = json.loads(out.read_text())
    pm, bc = d["methods"]["paper"], f["verification"]["between_check"]
    sin2 = {s: {"q_psf": round(f["extremals"][s]["q_psf"], 3), "before": f["extremals"][s]["before"],
                "after": f["extremals"][s]["after"], "iterations": f["extremals"][s]["iterations"]}
            for s in ("max", "min")}
    r = lambda x: None if x is None else round(x, 3)  # noqa: E731
    return {"value": {"design": _design(d), "q_max_psf": round(pm["q_max_psf"], 3), "q_min_psf": round(pm["q_min_psf"], 3),
                      "h_deploy_q_max_ft": round(pm["h_deploy_q_max_ft"], 2), "h_deploy_q_min_ft": round(pm["h_deploy_q_min_ft"], 2),
                      "G": round(pm["G"], 1), "peak_q_delay_s": round(d["basins"][0]["peak_q_delay_s"], 4),
                      "between_all_min_psf": r(bc["q_all_min_psf"]), "between_all_max_psf": r(bc["q_all_max_psf"]),
                      "bang_bang_q_max_psf": round(pm["bang_bang"]["max"]["q_psf"], 3),
                      "bang_bang_q_min_psf": round(pm["bang_bang"]["min"]["q_psf"], 3), "sin2": sin2},
            "unit": "deg, s, s, psf, ft, psf^2",
            "how": "python -m nrv_design.optimize --method paper --no-certify --bangbang --json --out FILE: "
                   "methods.paper (boundary structure, bang_bang), the design file's verification.between_check "
                   "and extremals (sin^2)",
            "tolerance": {"design": 0.01, "q_psf": 0.5, "G_rel": 1e-3}}


def certified_method(out_dir: Path) -> dict:
    """``python -m nrv_design.optimize --json`` (the default, certified): design, certified worst case."""
    d = _optimize("--out", str(out_dir / "design_certified.json"))
    mc = d["methods"]["certified"]
    own = mc.get("q_max_psf"), mc.get("q_min_psf")
    return {"value": {"design": _design(d), "q_max_psf": round(d["q_max_psf"], 3), "q_min_psf": round(d["q_min_psf"], 3),
                      "G": round(d["G"], 1),
                      "ocp_q_max_psf": None if own[0] is None else round(own[0], 3),
                      "ocp_q_min_psf": None if own[1] is None else round(own[1], 3),
                      "h_deploy_min_ft": round(d["h_deploy_min_ft"], 2),
                      "h_deploy_min_source": d.get("h_deploy_min_source"),
                      "ocp_h_deploy_min_ft": _ocp_hmin(mc)},
            "unit": "deg, s, s, psf, ft, psf^2",
            "how": "python -m nrv_design.optimize --json (method certified): the design, its certified worst case "
                   "(top level), the optimal control's own q (methods.certified), the lowest deployment",
            "tolerance": {"design": 1e-3, "q_psf": 0.1, "h_ft": 1.0, "G_rel": 1e-3},
            "held_by": "tests/test_design.py (CERTIFIED)"}


def _ocp_hmin(mc):
    for k in ("h_deploy_min_ft", "ocp_h_deploy_min_ft"):
        if isinstance(mc.get(k), (int, float)):
            return round(mc[k], 2)
    return None


def compute(expensive: bool = True) -> dict:
    m = load_mission()
    old = load() if NUMBERS.exists() else {"entries": {}}
    e = dict(old["entries"])
    e["paper_cases"] = paper_cases(m)
    e["v100_from_300kft"] = v100_from_300kft(m)
    e["search_at_paper_point"] = search_at_paper_point()
    if expensive:
        with tempfile.TemporaryDirectory() as tmp:
            e["paper_method"] = paper_method(Path(tmp))
            e["paper_bangbang"] = paper_bangbang(Path(tmp))
            e["certified_method"] = certified_method(Path(tmp))
    return {"schema": SCHEMA, "generated_by": "make docs-figures (python -m nrv_design.tools.docnumbers)",
            "entries": e}


def load(path: Path = NUMBERS) -> dict:
    doc = json.loads(Path(path).read_text())
    if doc.get("schema") != SCHEMA:
        raise ValueError(f"{path}: schema {doc.get('schema')!r}, expected {SCHEMA}")
    return doc


# ------------------------------------------------------------------ rendering
def _pct(a, b, nd=1):
    return f"{100.0 * (a / b - 1.0):+.{nd}f} %"


def _ft(x):
    return f"{x:,.0f}"


def _dz(d):
    return f"{d['gamma0_deg']:.3f} deg / {d['t_sep_s']:.3f} s / {d['t_cd_s']:.3f} s"


def _g6(x, nd=3):
    return f"{x / 1e6:.{nd}f}e6"


def _cases(e):
    return {(r["before"], r["after"]): r for r in e["paper_cases"]["value"]}


def _paper_point_G(e):
    c = _cases(e)
    return (c["max", "min"]["q_psf"] - 2000.0) ** 2 + (c["min", "max"]["q_psf"] - 2000.0) ** 2


def render_readme_v300(e):
    v = e["v100_from_300kft"]["value"]
    return (
        "**Table 1 (vehicle, entry state)** is used as printed (`nrv_sim/data/vehicle_nrv.yaml`,\n"
        "`mission_nrv.yaml`): S 0.775 ft^2 and W 102.9 lb, after the jettison 0.61978 ft^2 and 40.8 lb;\n"
        "h0 100 kft, V0 19,104 ft/s. The paper got V0 from 19,080.5 ft/s at 300 kft with a\n"
        "six-degree-of-freedom program; our flat-Earth point mass, started at 300 kft at the angle that\n"
        f"gives -27.55 deg at 100 kft, arrives at **{v['v100_fps']:,.1f} ft/s** "
        f"({_pct(v['v100_fps'], v['paper_v100_fps'], 2)}; the test holds 0.5 %:\n"
        "`test_start_at_300_kft_reaches_paper_velocity_at_100_kft`).\n")


def render_readme_paper_cases(e):
    label = {("min", "min"): "min / min", ("max", "max"): "max / max",
             ("max", "min"): "max / min (the paper's q_max)", ("min", "max"): "min / max (the paper's q_min)"}
    lines = ["| C_A before / after separation | paper: q at deployment | this model | deployment altitude | Mach |",
             "|---|---|---|---|---|"]
    for r in e["paper_cases"]["value"]:
        k = (r["before"], r["after"])
        alt = f"{_ft(r['h_deploy_ft'])} ft" + (" (paper ~6000)" if k in (("max", "min"), ("min", "max")) else "")
        lines.append(f"| {label[k]} | {r['paper_q_psf']:.0f} psf | {r['q_psf']:.1f} psf ({_pct(r['q_psf'], r['paper_q_psf'])}) "
                     f"| {alt} | {r['mach']:.2f} |")
    return "\n".join(lines) + "\n"


def render_readme_peak_q(e):
    c = _cases(e)
    return ("The paper's ordering holds: the all-min and all-max flights fall between the switching extremes.\n"
            f"Peak q comes {c['max', 'max']['peak_q_delay_s']:.3f} s after arming with C_A_max before separation and "
            f"{c['min', 'min']['peak_q_delay_s']:.3f} s with C_A_min, so\n"
            "t_sep = 2.5 s is just after peak q, as the paper's constraint requires.\n")


def render_readme_table3(e):
    p, c = e["paper_method"]["value"], e["certified_method"]["value"]
    b1 = p["basins"][0]
    ocp = (f"{c['ocp_q_max_psf']:.1f} / {c['ocp_q_min_psf']:.1f} psf (optimal control)"
           if c["ocp_q_max_psf"] is not None else "")
    hmin = f"**{c['h_deploy_min_ft']:.1f} ft**" + (f" (search; OCP {c['ocp_h_deploy_min_ft']:.1f})"
                                                   if c["ocp_h_deploy_min_ft"] is not None else "")
    t = PAPER_TABLE3
    return "\n".join([
        "| | paper | `--method paper` | certified (default) |",
        "|---|---|---|---|",
        f"| gamma0 / t_sep / t_cd | {t['gamma0_deg']} deg / {t['t_sep_s']} s / {t['t_cd_s']} s | **{_dz(p['design'])}** "
        f"| **{_dz(c['design'])}** |",
        f"| q_max / q_min, the method's own | {t['q_max_psf']:.0f} / {t['q_min_psf']:.0f} psf "
        f"| {p['q_max_psf']:.1f} / {p['q_min_psf']:.1f} psf (boundary structure) | {ocp} |",
        f"| G = (q_max - 2000)^2 + (q_min - 2000)^2 | 1.82e6 psf^2 | {_g6(p['G'])} psf^2 | {_g6(c['G'])} psf^2 (certified) |",
        f"| certified worst case, q_max / q_min | | not run (`--no-certify`) | **{c['q_max_psf']:.1f} / {c['q_min_psf']:.1f} psf** |",
        f"| lowest deployment, all admissible histories | | | {hmin} |",
        "| active constraints | t_sep on its bound | gamma0 = -25 deg; q_min extremal at 1500 ft "
        "| lowest deployment (1500 + 10 ft); t_sep = peak-q delay of the q_max worst case |",
    ]) + "\n"


def render_readme_table3_reading(e):
    p, c = e["paper_method"]["value"], e["certified_method"]["value"]
    b1, b2 = p["basins"][0], p["basins"][1]
    return (
        "So `--method paper` does **not** end at the paper's Table 3 point, and not by accident of its start:\n"
        f"its global outer search (a batched grid of {p['grid_designs']:,} designs, every basin polished by SLSQP) finds two\n"
        f"local optima on the paper's boundary structure, {_dz(b1['design'])} (G {_g6(b1['G'])} psf^2;\n"
        f"the paper's point and the default start converge to it) and {_dz(b2['design'])} (G\n"
        f"{_g6(b2['G'])} psf^2: t_sep on its bound as in the paper, but gamma0 on its bound too). The paper's point\n"
        f"(G {_g6(_paper_point_G(e), 2)} psf^2 on the same structure) is not a local optimum with these tables: G still falls with\n"
        "later separation there; and neither optimum has gamma0 interior, where the paper found its optimum.\n"
        "The same design and basins come out from the three starts tested (`--outer-start`; `--json` lists\n"
        "`basins`). No design meets the window for every history: the paper's own q_min (730 psf) was below\n"
        f"800 psf, and the certified q_min here is {c['q_min_psf']:.1f} psf, with q_max {c['q_max_psf'] - 2400:.0f} psf above 2400. "
        "The design node\n"
        "refuses such a design unless `--force`. Findings beyond the paper (bang-bang extremals, the nested\n"
        "min-max, maps, uncertainty corners, the certified design): [docs/design.md](docs/design.md).\n")


def render_readme_table2(e):
    c, s = _cases(e), e["search_at_paper_point"]["value"]
    what = {"bang": "bang-bang: a C_A jump arms the switch", "ride": "rides the 35 g threshold"}
    return "\n".join([
        "| at the paper's point | q_max | q_min |",
        "|---|---|---|",
        f"| the paper's boundary structure | {c['max', 'min']['q_psf']:.1f} psf | {c['min', 'max']['q_psf']:.1f} psf |",
        f"| independent search, size {s['size']} | **{s['q_max_psf']:.2f} psf** ({what.get(s['q_max_family'], s['q_max_family'])}) "
        f"| **{s['q_min_psf']:.2f} psf** ({what.get(s['q_min_family'], s['q_min_family'])}) |",
        f"| the paper | {PAPER_TABLE3['q_max_psf']:.0f} psf | {PAPER_TABLE3['q_min_psf']:.0f} psf |",
    ]) + "\n"


def render_design_basins(e):
    p = e["paper_method"]["value"]
    b1, b2 = p["basins"][0], p["basins"][1]
    t = PAPER_TABLE3
    feas = p["grid_feasible_columns"]

    def bound(b):
        return "upper bound" if b["design"]["gamma0_deg"] >= -25.0 - 1e-9 else "lower bound"

    def tsep(b):
        on = abs(b["design"]["t_sep_s"] - b["peak_q_delay_s"]) < 1e-3
        return (f"{b['design']['t_sep_s']:.3f} (= delay: **on its bound**)" if on
                else f"{b['design']['t_sep_s']:.3f} (delay {b['peak_q_delay_s']:.3f}: not active)")
    act = {"gamma0_deg at upper bound -25": "gamma0 = -25 deg", "gamma0_deg at lower bound -30": "gamma0 = -30 deg",
           "deployment altitude (q_min extremal) >= 1500 ft": "h(q_min extremal) = 1500 ft",
           "t_sep >= arming-to-peak-q": "t_sep = arming-to-peak-q delay"}
    return "\n".join([
        "| | paper, Table 3 | basin 1 (the answer) | basin 2 |",
        "|---|---|---|---|",
        f"| gamma0 [deg] | {t['gamma0_deg']} (interior) | {b1['design']['gamma0_deg']:.3f} ({bound(b1)}) "
        f"| {b2['design']['gamma0_deg']:.3f} ({bound(b2)}) |",
        f"| t_sep [s] | {t['t_sep_s']} (on its bound) | {tsep(b1)} | {tsep(b2)} |",
        f"| t_cd [s] | {t['t_cd_s']} | {b1['design']['t_cd_s']:.3f} | {b2['design']['t_cd_s']:.3f} |",
        f"| q_max / q_min [psf] | {t['q_max_psf']:.0f} / {t['q_min_psf']:.0f} | {b1['q_max_psf']:.1f} / {b1['q_min_psf']:.1f} "
        f"| {b2['q_max_psf']:.1f} / {b2['q_min_psf']:.1f} |",
        f"| h deploy q_max / q_min [ft] | ~6000 | {b1['h_deploy_q_max_ft']:.0f} / {b1['h_deploy_q_min_ft']:.0f} (active) "
        f"| {b2['h_deploy_q_max_ft']:.0f} / {b2['h_deploy_q_min_ft']:.0f} |",
        f"| G [psf^2] | 1.82e6 (ours at that point: {_g6(_paper_point_G(e))}) | **{_g6(b1['G'], 4)}** "
        f"| {_g6(b2['G'], 4)} ({_pct(b2['G'], b1['G'])}) |",
        f"| active constraints | t_sep bound | {', '.join(act.get(a, a) for a in b1['active_constraints'])} "
        f"| {', '.join(act.get(a, a) for a in b2['active_constraints'])} |",
        f"| grid columns descending to it | | {b1['grid_points']} of {feas} feasible ({b1['grid_minima']} grid minima, "
        f"all along the altitude constraint) | {b2['grid_points']} |",
        "| starts ending in it | | the Table 3 point = the default start; (-25.5, 4.0, 7.0) | (-29.5, 2.4, 9.0) |",
    ]) + "\n"


def render_design_certified(e):
    c = e["certified_method"]["value"]
    t = PAPER_TABLE3
    ocp = (f"{c['ocp_q_max_psf']:.1f} / {c['ocp_q_min_psf']:.1f}" if c["ocp_q_max_psf"] is not None else "")
    hmin = (f"{c['ocp_h_deploy_min_ft']:.1f} ft (OCP); {c['h_deploy_min_ft']:.1f} ft (search)"
            if c["ocp_h_deploy_min_ft"] is not None else f"{c['h_deploy_min_ft']:.1f} ft")
    return "\n".join([
        "| | paper, Table 3 | certified basin (the only one found) |",
        "|---|---|---|",
        f"| gamma0 / t_sep / t_cd | {t['gamma0_deg']} deg / {t['t_sep_s']} s / {t['t_cd_s']} s | **{_dz(c['design'])}** |",
        f"| q_max / q_min, optimal control [psf] | {t['q_max_psf']:.0f} / {t['q_min_psf']:.0f} (boundary structure) | {ocp} |",
        f"| certified worst case q_max / q_min [psf] | | {c['q_max_psf']:.1f} / {c['q_min_psf']:.1f} |",
        f"| G, certified [psf^2] | 1.82e6 | {_g6(c['G'])} |",
        f"| lowest deployment, all admissible histories | | {hmin} |",
        "| active constraints | t_sep on its bound | lowest deployment = 1500 + 10 ft; t_sep = peak-q delay of the q_max worst case |",
    ]) + "\n"


def render_design_table23(e):
    p = e["paper_bangbang"]["value"]
    t, z = PAPER_TABLE3, p["design"]
    mn = ("no deployment (the all-min flight lands before its chute)" if p["between_all_min_psf"] is None
          else f"{p['between_all_min_psf']:.0f}")
    mx = "no deployment" if p["between_all_max_psf"] is None else f"{p['between_all_max_psf']:.0f}"
    s2 = p["sin2"]
    return "\n".join([
        "| | paper | ours (boundary structure, decomposition, global search) |",
        "|---|---|---|",
        f"| gamma0 [deg] | {t['gamma0_deg']} (interior) | {z['gamma0_deg']:.3f}"
        + (" (on its upper bound) |" if z["gamma0_deg"] >= -25.0 - 1e-9 else " |"),
        f"| t_sep after A_x = 35 g [s] | {t['t_sep_s']} (on its bound) | {z['t_sep_s']:.3f} (bound = arming-to-peak-q delay "
        f"{p['peak_q_delay_s']:.3f} s" + (": NOT active) |" if z["t_sep_s"] - p["peak_q_delay_s"] > 1e-3 else ": active) |"),
        f"| t_cd after separation [s] | {t['t_cd_s']} | {z['t_cd_s']:.3f} |",
        f"| q_max / q_min [psf] | {t['q_max_psf']:.0f} / {t['q_min_psf']:.0f} | {p['q_max_psf']:.1f} / {p['q_min_psf']:.1f} |",
        f"| h deploy q_max / q_min [ft] | ~6000 / ~6000 | {p['h_deploy_q_max_ft']:.0f} / "
        + (f"**{p['h_deploy_q_min_ft']:.0f}** (active) |" if abs(p["h_deploy_q_min_ft"] - 1500.0) < 0.5
           else f"{p['h_deploy_q_min_ft']:.0f} |"),
        f"| G [psf^2] | 1.82e6 | {_g6(p['G'], 4)} |",
        f"| between-check all-min / all-max [psf] | 1920 / 1060 | {mn} / {mx} |",
        f"| TRUE worst case (bang-bang) at this design | | q {p['bang_bang_q_min_psf']:.1f} / {p['bang_bang_q_max_psf']:.1f} psf "
        f"({_pct(p['bang_bang_q_min_psf'], p['q_min_psf'])} / {_pct(p['bang_bang_q_max_psf'], p['q_max_psf'])} vs the boundary structure) |",
        f"| sin^2 (Eq. 2-5) at the optimum | a0 = 1.57 / a3 = 1.57, rest 0 | max {s2['max']['q_psf']:.1f} "
        f"({s2['max']['before']}/{s2['max']['after']}), min {s2['min']['q_psf']:.1f} ({s2['min']['before']}/{s2['min']['after']}): "
        f"{s2['max']['iterations']} BFGS iterations |",
    ]) + "\n"


#: block name -> (document, renderer)
RENDER = {
    "readme_v300": ("README.md", render_readme_v300),
    "readme_paper_cases": ("README.md", render_readme_paper_cases),
    "readme_peak_q": ("README.md", render_readme_peak_q),
    "readme_table2": ("README.md", render_readme_table2),
    "readme_table3": ("README.md", render_readme_table3),
    "readme_table3_reading": ("README.md", render_readme_table3_reading),
    "design_table23": ("docs/design.md", render_design_table23),
    "design_basins": ("docs/design.md", render_design_basins),
    "design_certified": ("docs/design.md", render_design_certified),
}


def rendered(name: str, doc: dict) -> str:
    return RENDER[name][1](doc["entries"])


def blocks(text: str) -> list[tuple[str, str]]:
    """(name, body) of every generated block in a document's text."""
    return [(m["name"], m["body"]) for m in BLOCK.finditer(text)]


def rewrite(text: str, doc: dict) -> str:
    return BLOCK.sub(lambda m: f"<!-- numbers:{m['name']} -->\n{rendered(m['name'], doc)}<!-- /numbers -->", text)


def write_docs(doc: dict) -> list[str]:
    changed = []
    for rel in DOCS:
        p = ROOT / rel
        old = p.read_text()
        new = rewrite(old, doc)
        if new != old:
            write_text(p, new, rel)
            changed.append(rel)
    return changed


def main(argv=None) -> int:
    ap = ArgumentParser(prog="python -m nrv_design.tools.docnumbers", description=__doc__.split("\n")[0])
    ap.add_argument("--render-only", action="store_true", help="rewrite the docs' blocks from the committed JSON only")
    ap.add_argument("--cheap", action="store_true", help="recompute only the cheap entries (no optimiser runs)")
    return run_cli(run, ap.parse_args(argv), prog="nrv_design.tools.docnumbers")


def run(a) -> int:
    if a.render_only:
        doc = load()
    else:
        doc = compute(expensive=not a.cheap)
        NUMBERS.parent.mkdir(parents=True, exist_ok=True)
        write_text(NUMBERS, json.dumps(doc, indent=1, sort_keys=True) + "\n", str(NUMBERS.relative_to(ROOT)))
        print(f"docnumbers: wrote {NUMBERS.relative_to(ROOT)}")
    changed = write_docs(doc)
    print(f"docnumbers: {len(changed)} document(s) rewritten{': ' + ', '.join(changed) if changed else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
