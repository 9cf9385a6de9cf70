"""nrv analyze's HTML report (issue 15): self-contained (figures embedded, nothing fetched),
opened in headless Chromium with no network: every image loads, no console error, a screenshot.

The browser part is skipped with the reason when Chromium or Node.js (its DevTools driver,
tests/js/report_check.js) is absent; CI installs both (scripts/install_test_tools.sh)."""
from __future__ import annotations

import base64
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from live_tools import JS_DIR, chromium_path, node_missing

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "default_flight"


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("html") / "rep"
    r = subprocess.run([sys.executable, "-m", "nrv.cli", "analyze", str(BAG), str(BAG), "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "report.html" in r.stdout
    return out / "report.html"


def test_html_is_self_contained(report):
    doc = report.read_text(encoding="utf-8")
    # nothing that would load from anywhere: no scripts, links, external src/href/url()
    assert "<script" not in doc and "<link" not in doc and "@import" not in doc
    assert not re.search(r"""(src|href)\s*=\s*["'](?!data:)""", doc), "a reference outside the file"
    assert "url(" not in doc
    imgs = re.findall(r'<img alt="([^"]*)" src="data:image/png;base64,([^"]+)"', doc)
    assert len(imgs) == 5, [a for a, _ in imgs]      # timeline, timeseries (entry, full), C_A check, deployment
    for alt, b64 in imgs:
        png = base64.b64decode(b64, validate=True)
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000, alt
    # the content a reader needs: events, criteria, the paper's values, differences, provenance
    for s in ("Event timeline", "<td>armed</td>", "<td>chute_deploy</td>", "<td>touchdown</td>",
              "Recovery criteria", "q at deployment", 'class="pass"', "Differences (bag 2 - bag 1)",
              "Deployment against the paper and the design", "730 .. 2460", "Provenance", "code_version",
              "C_A flight check (paper Fig. 1)", "Opening load", "Overall: PASS"):
        assert s in doc, s


@pytest.mark.skipif(chromium_path() is None or node_missing() is not None,
                    reason=("Chromium is not installed" if chromium_path() is None else str(node_missing()))
                    + " (CI installs it: bash scripts/install_test_tools.sh)")
def test_html_renders_in_headless_chromium_without_network(report, tmp_path):
    shot = tmp_path / "report.png"
    r = subprocess.run(["node", str(JS_DIR / "report_check.js"), chromium_path(), str(report), str(shot),
                        str(tmp_path / "chromium-profile")], cwd=JS_DIR, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert "error" not in res, res
    assert res["title"].startswith("NRV post-flight report")
    assert len(res["images"]) == 5
    broken = [i for i in res["images"] if not (i["complete"] and i["w"] > 100 and i["h"] > 100)]
    assert not broken, broken
    errors = ([c for c in res["console"] if c["type"] in ("error", "assert", "warning")]
              + [e for e in res["logEntries"] if e["level"] in ("error", "warning")] + res["exceptions"])
    assert not errors, errors
    # the page asked for nothing but itself (and its data: images)
    assert [u for u in res["requests"] if not u.startswith(("file://", "data:"))] == [], res["requests"]
    assert not res["failedRequests"], res["failedRequests"]
    assert res["tables"] >= 10 and res["text"] > 2000
    png = shot.read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 50_000
