"""The numbers README.md and docs/*.md quote are generated (issue 32, item 2).

``make docs-figures`` (``python -m nrv_design.tools.docnumbers``) computes them into
docs/generated/numbers.json and renders the docs' ``<!-- numbers:NAME -->`` blocks from it. Here:

(a) every generated block is exactly what the generator renders from the committed JSON, and every
    block the generator knows is in its document: a hand-edited (or stale) number fails;
(b) the cheap entries (the four paper cases, the 300 kft row, the search at the paper's point) are
    recomputed and match the JSON within the tolerance the JSON states for them;
(c) the optimiser's entries (minutes to recompute) equal the values tests/test_design.py's
    end-to-end run and tests/test_basins.py assert, so those tests hold them.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from nrv_design.tools import docnumbers as dn

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.fixture(scope="module")
def numbers():
    return dn.load()


@pytest.fixture(scope="module")
def mission():
    from nrv_sim.config import load_mission
    return load_mission()


# ------------------------------------------------------------------ (a) the docs are the JSON rendered
@pytest.mark.parametrize("path", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_generated_blocks_match_the_numbers_file(path, numbers):
    text = path.read_text()
    rel = str(path.relative_to(ROOT))
    assert text.count("<!-- numbers:") == text.count("<!-- /numbers -->"), f"{rel}: unbalanced numbers markers"
    for name, body in dn.blocks(text):
        assert name in dn.RENDER, f"{rel}: unknown generated block {name!r}"
        assert dn.RENDER[name][0] == rel, f"{rel}: block {name!r} belongs in {dn.RENDER[name][0]}"
        want = dn.rendered(name, numbers)
        assert body == want, (f"{rel}: block {name!r} differs from docs/generated/numbers.json rendered "
                              f"(edit the JSON by `make docs-figures`, not the .md):\n--- in the doc\n{body}"
                              f"--- generated\n{want}")


def test_every_block_is_in_its_document():
    for name, (rel, _) in dn.RENDER.items():
        names = [n for n, _ in dn.blocks((ROOT / rel).read_text())]
        assert names.count(name) == 1, f"{rel}: generated block {name!r} appears {names.count(name)} times"


def test_every_entry_states_how_and_tolerance(numbers):
    for name, e in numbers["entries"].items():
        assert {"value", "unit", "how", "tolerance"} <= set(e), name


# ------------------------------------------------------------------ (b) the cheap entries recomputed
def _close(new, old, tol, where):
    for k, v in old.items():
        t = tol.get(k)
        if t is None or not isinstance(v, (int, float)) or isinstance(v, bool):
            assert new[k] == v, f"{where}.{k}: {new[k]!r} != {v!r}"
        else:
            assert abs(new[k] - v) <= t, f"{where}.{k}: recomputed {new[k]}, numbers.json {v} (tolerance {t})"


def test_paper_cases_recomputed(numbers, mission):
    e = numbers["entries"]["paper_cases"]
    new = dn.paper_cases(mission)
    assert len(new["value"]) == len(e["value"]) == 4
    for i, (a, b) in enumerate(zip(new["value"], e["value"])):
        _close(a, b, e["tolerance"], f"paper_cases[{i}]")


def test_300_kft_row_recomputed(numbers, mission):
    e = numbers["entries"]["v100_from_300kft"]
    _close(dn.v100_from_300kft(mission)["value"], e["value"], e["tolerance"], "v100_from_300kft")


def test_search_at_paper_point_recomputed(numbers):
    e = numbers["entries"]["search_at_paper_point"]
    new = dn.search_at_paper_point()["value"]
    _close(new, e["value"], {"q_max_psf": e["tolerance"]["q_psf"], "q_min_psf": e["tolerance"]["q_psf"]},
           "search_at_paper_point")


# ------------------------------------------------------------------ (c) the optimiser's entries
def test_certified_design_is_the_one_test_design_asserts(numbers):
    from test_design import CERTIFIED  # the end-to-end run of the default method holds these
    c = numbers["entries"]["certified_method"]["value"]
    got = {**c["design"], "q_max_psf": c["q_max_psf"], "q_min_psf": c["q_min_psf"]}
    for k, (value, tol) in CERTIFIED.items():
        assert got[k] == pytest.approx(value, abs=tol), k


def test_paper_method_answer_is_the_basin_test_basins_asserts(numbers):
    from test_basins import BASIN_1  # the search from three starts holds this
    p = numbers["entries"]["paper_method"]["value"]
    assert p["basins"][0]["chosen"] and p["basins"][0]["design"] == p["design"]
    for k, (value, tol) in BASIN_1.items():
        assert p["design"][k] == pytest.approx(value, abs=tol), k


# ------------------------------------------------------------------ benchmark figures: a results file
def test_bench_results_carry_machine_and_date():
    """Per-run benchmark figures are not quoted in the docs; the benches write them with the
    machine and the date into bench/results.json (bench/results.py), which the docs point to."""
    import json
    path = ROOT / "bench" / "results.json"
    assert path.exists(), "bench/results.json missing: run python bench/bench_design.py"
    for name, e in json.loads(path.read_text()).items():
        assert {"figures", "machine", "date_utc"} <= set(e), name
        assert e["machine"].get("platform") and e["machine"].get("cpus"), name
    assert "bench/results.json" in (ROOT / "docs" / "design.md").read_text()
