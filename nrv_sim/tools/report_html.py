"""The post-flight report as one self-contained HTML page (``nrv analyze`` writes it beside
report.md): every figure embedded as a base64 PNG, the style inline, no script, no link to
anything outside the file, so it opens in any browser with no network.

Content = the Markdown report (the same tables: events, criteria, opening load, C_A check,
settings/design, provenance; with two bags the differences) rendered as HTML, plus an event
timeline figure and the paper's values next to the deployment window. Pure: numpy/matplotlib,
no rclpy.
"""
from __future__ import annotations

import base64
import html
import re
from pathlib import Path

import numpy as np

from nrv_sim import units as u
from nrv_sim.outputs import write_text
from nrv_sim.tools.recorded import criteria

#: the paper's values (nrv_sim/paper.py: its four C_A cases at its design point)
def _paper():
    # lazy: keeps numba (the flight kernel) off start-up
    from nrv_sim.paper import PAPER_CASES, PAPER_DEPLOY_ALTITUDE_FT, PAPER_DESIGN
    qs = [c[2] for c in PAPER_CASES]
    return {"q_min_psf": min(qs), "q_max_psf": max(qs), "deploy_altitude_ft": PAPER_DEPLOY_ALTITUDE_FT,
            **PAPER_DESIGN}


_STYLE = """
body{font-family:system-ui,-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:0 auto;max-width:1100px;
padding:1em 2em;color:#1b1b1b;line-height:1.4}
h1{border-bottom:3px solid #334;padding-bottom:.2em}h2{border-bottom:1px solid #99a;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}th,td{border:1px solid #bbc;padding:.25em .6em;
text-align:right}th{background:#eef}td:first-child,th:first-child{text-align:left}
td.pass{background:#d8f5d8;font-weight:600}td.fail{background:#f9d4d4;font-weight:600}
.badge{display:inline-block;padding:.2em .7em;border-radius:.4em;font-weight:700;color:#fff}
.badge.pass{background:#2a8a2a}.badge.fail{background:#b02525}
figure{margin:1em 0;text-align:center}figure img{max-width:100%;border:1px solid #dde}
figcaption{font-size:.85em;color:#555}code{background:#f3f3f6;padding:0 .25em;border-radius:.2em}
nav a{margin-right:1em}.note{color:#555;font-size:.9em}
"""

_INLINE = [(re.compile(r"`([^`]+)`"), r"<code>\1</code>"),
           (re.compile(r"\*\*([^*]+)\*\*"), r"<strong>\1</strong>"),
           (re.compile(r"(?<![\w])_([^_]+)_(?![\w])"), r"<em>\1</em>")]
_IMG = re.compile(r"^!\[([^\]]*)\]\(([^)]+)\)$")


def _inline(text: str) -> str:
    s = html.escape(text, quote=False)
    for rx, rep in _INLINE:
        s = rx.sub(rep, s)
    return s


def _img_tag(path: Path, alt: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{html.escape(alt)}</figcaption></figure>")


def _cell(text: str, tag: str) -> str:
    t = text.strip()
    cls = ' class="pass"' if t == "PASS" else ' class="fail"' if t == "FAIL" else ""
    return f"<{tag}{cls}>{_inline(t)}</{tag}>"


def markdown_to_html(lines: list[str], img_dir: Path) -> str:
    """The subset of Markdown analyze writes: headings, pipe tables, images, lists, paragraphs."""
    out: list[str] = []
    table: list[list[str]] = []
    items: list[str] = []

    def flush():
        nonlocal table, items
        if table:
            head, body = table[0], [r for r in table[1:] if not all(re.fullmatch(r"-+", c.strip()) for c in r)]
            out.append("<table><thead><tr>" + "".join(_cell(c, "th") for c in head) + "</tr></thead><tbody>"
                       + "".join("<tr>" + "".join(_cell(c, "td") for c in r) + "</tr>" for r in body)
                       + "</tbody></table>")
            table = []
        if items:
            out.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in items) + "</ul>")
            items = []

    for ln in lines:
        s = ln.rstrip()
        if s.startswith("|"):
            if items:
                flush()
            table.append([c for c in s.strip("|").split("|")])
            continue
        if s.startswith("- "):
            if table:
                flush()
            items.append(s[2:])
            continue
        flush()
        if not s:
            continue
        m = re.match(r"^(#{1,4}) (.*)$", s)
        if m:
            n = len(m.group(1))
            out.append(f"<h{n}>{_inline(m.group(2))}</h{n}>")
            continue
        m = _IMG.match(s)
        if m:
            p = img_dir / m.group(2)
            out.append(_img_tag(p, m.group(1)) if p.is_file() else f"<p>(missing figure {html.escape(m.group(2))})</p>")
            continue
        s2 = s.replace("**Overall: PASS**", '<span class="badge pass">Overall: PASS</span>')
        s2 = s2.replace("**Overall: FAIL**", '<span class="badge fail">Overall: FAIL</span>')
        out.append(f"<p>{_inline(s2) if s2 == s else s2}</p>")
    flush()
    return "\n".join(out)


def plot_timeline(flights, path: Path) -> None:
    """Event timeline of the entry (to 15 s after deployment; every event in the table below):
    altitude and dynamic pressure against sim time with the flight events marked and named, and
    the paper's design delays (t_sep after arming, t_cd after separation) shaded."""
    import matplotlib.pyplot as plt  # lazy: keeps matplotlib off start-up
    paper = _paper()
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    t_end = 0.0
    for j, fl in enumerate(flights):
        s, ev = fl.s, fl.events()
        name = Path(fl.bag).name
        ls = "-" if j == 0 else ":"
        axes[0].plot(s["t_s"], u.m_to_ft(s["altitude_m"]) / 1000, ls, lw=1.2, label=f"h: {name}")
        axes[1].plot(s["t_s"], u.pa_to_psf(s["q_pa"]), ls, lw=1.2, label=f"q: {name}")
        dep = ev.get("chute_deploy")
        t_end = max(t_end, (dep["t_s"] + 15) if dep else float(s["t_s"][-1]))
        for k, (en, e) in enumerate(ev.items()):
            for ax in axes:
                ax.axvline(e["t_s"], color=f"C{(k % 8) + 2}", ls="--" if j == 0 else ":", lw=0.8)
            if j == 0 and e["t_s"] <= t_end:
                axes[0].text(e["t_s"], 0.92 - 0.085 * (k % 10), f" {en} {e['t_s']:.2f} s",
                             transform=axes[0].get_xaxis_transform(), fontsize=7, color=f"C{(k % 8) + 2}")
        arm = ev.get("armed")
        if j == 0 and arm:
            t_sep = arm["t_s"] + paper["t_sep_s"]
            t_cd = t_sep + paper["t_cd_s"]
            for ax in axes:
                ax.axvspan(arm["t_s"], t_sep, color="tab:orange", alpha=0.08)
                ax.axvspan(t_sep, t_cd, color="tab:green", alpha=0.06)
            axes[1].text(t_sep, 0.02, f" paper t_sep {paper['t_sep_s']:g} s after arming",
                         transform=axes[1].get_xaxis_transform(), fontsize=7, color="tab:orange")
            axes[1].text(t_cd, 0.10, f" paper t_cd {paper['t_cd_s']:g} s after separation",
                         transform=axes[1].get_xaxis_transform(), fontsize=7, color="tab:green", ha="right")
    c = flights[0].criteria
    axes[1].axhspan(c["q_deploy_min_psf"], c["q_deploy_max_psf"], color="tab:green", alpha=0.15,
                    label=f"deployment window {c['q_deploy_min_psf']:g}-{c['q_deploy_max_psf']:g} psf")
    axes[1].set_yscale("log")
    axes[0].set_ylabel("altitude h [kft]")
    axes[1].set_ylabel("dynamic pressure q [psf]")
    axes[1].set_xlabel("sim time [s]")
    axes[1].set_xlim(0, t_end)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower left" if ax is axes[0] else "upper right")
    fig.subplots_adjust(left=0.08, right=0.98, top=0.98, bottom=0.08, hspace=0.06)   # tight_layout: seconds
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _paper_table(flights) -> str:
    p = _paper()
    head = ["quantity", "paper"] + [f"bag {i + 1}" for i in range(len(flights))]
    rows = []

    def dep(fl, key, conv):
        e = fl.events().get("chute_deploy")
        return conv(e[key]) if e else None
    rows.append(["q at deployment, worst-case window [psf]", f"{p['q_min_psf']:.0f} .. {p['q_max_psf']:.0f}"]
                + [dep(fl, "q_pa", u.pa_to_psf) for fl in flights])
    rows.append(["design's predicted [q_min, q_max] [psf]", f"{p['q_min_psf']:.0f} .. {p['q_max_psf']:.0f}"]
                + [f"{fl.q_pred[0]:.0f} .. {fl.q_pred[1]:.0f}" if fl.q_pred else "(no design attachment)"
                   for fl in flights])
    rows.append(["deployment altitude [ft]", f"~{p['deploy_altitude_ft']:.0f}"]
                + [dep(fl, "altitude_m", u.m_to_ft) for fl in flights])
    for key, unit in (("threshold_g", "g"), ("t_sep_s", "s"), ("t_cd_s", "s")):
        rows.append([f"{key} [{unit}]", p[key]] + [fl.settings_used().get(key) for fl in flights])

    def fmt(v):
        if isinstance(v, float):
            return f"{v:.4g}" if abs(v) < 1e5 else f"{v:.0f}"
        return "-" if v is None else str(v)
    return ("<table><thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr></thead><tbody>"
            + "".join("<tr>" + "".join(f"<td>{html.escape(fmt(c))}</td>" for c in r) + "</tr>" for r in rows)
            + "</tbody></table>")


def write_html(md_lines: list[str], out: Path, flights) -> Path:
    """Write ``out/report.html`` (self-contained) from the report's Markdown lines and flights."""
    out = Path(out)
    plot_timeline(flights, out / "timeline.png")
    verdicts = []
    for i, fl in enumerate(flights):
        ok = all(r["pass"] for r in criteria(fl))
        verdicts.append(f'<span class="badge {"pass" if ok else "fail"}">bag {i + 1} '
                        f'{html.escape(Path(fl.bag).name)}: {"PASS" if ok else "FAIL"}</span>')
    body = markdown_to_html(md_lines, out)
    # the timeline and the paper's values go right after the title block (before the figures)
    extra = ("<h2>Event timeline</h2>" + _img_tag(out / "timeline.png",
             "Event timeline: h and q against sim time, every flight event marked; shaded: the paper's "
             "t_sep after arming and t_cd after separation")
             + "<h2>Deployment against the paper and the design</h2>" + _paper_table(flights)
             + '<p class="note">The paper\'s window is the spread of its four C_A cases at its design point '
               "(nrv_sim/calibrate.py); the design's predicted window comes from the design file embedded in the bag.</p>")
    first_fig = body.find("<figure>")
    body = body[:first_fig] + extra + body[first_fig:] if first_fig >= 0 else body + extra
    title = "NRV post-flight report: " + ", ".join(Path(f.bag).name for f in flights)
    doc = (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
           f'<meta name="viewport" content="width=device-width,initial-scale=1">'
           f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head>\n<body>\n"
           f'<p>{" ".join(verdicts)}</p>\n{body}\n</body></html>\n')
    path = out / "report.html"
    write_text(path, doc)       # nrv_sim.outputs: only over a regular file, atomically
    return path
