"""bench/results.json: the benchmarks' last figures, each with the machine and the date.

A benchmark calls ``record(name, figures)`` after it has printed them; the entry ``name`` of
bench/results.json is replaced by ``{"figures": ..., "machine": ..., "date_utc": ...}`` (the file is
written to a temporary and renamed). The docs quote no per-run benchmark figure: they point here,
because the figures depend on the machine and its load. Run alone it prints the file.

    python bench/results.py
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results.json"


def machine() -> dict:
    """What the figures depend on: the platform, the CPUs, the load when the figures were taken."""
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    return {"platform": platform.platform(), "machine": platform.machine(), "processor": platform.processor(),
            "cpus": os.cpu_count(), "python": platform.python_version(), "load_average_1_5_15": load}


def record(name: str, figures: dict, path: Path = RESULTS) -> Path:
    doc = json.loads(path.read_text()) if path.exists() else {}
    doc[name] = {"figures": figures, "machine": machine(),
                 "date_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)
    print(f"results: {name} written to {path}")
    return path


if __name__ == "__main__":
    print(RESULTS.read_text() if RESULTS.exists() else f"{RESULTS}: no results yet", end="")
    sys.exit(0)
