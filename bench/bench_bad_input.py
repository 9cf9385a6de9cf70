"""How fast the commands refuse documents past the loader's caps (issue 32, item 4): an alias
bomb (9^9 nodes expanded), a 10,000-deep nesting and a 100 MB file, each given to the command
that reads that kind of file. Prints the wall time of each whole command (process start included)
and its one-line error. Not a test: the figure depends on the machine.

    python bench/bench_bad_input.py
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from test_inputs import BOMB  # noqa: E402 - the test's own bomb

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        (t / "bomb.yaml").write_text("format: nrv-mission/1\n" + BOMB)
        (t / "deep.yaml").write_text("format: nrv-mission/1\nfiles: " + "[" * 10000 + "]" * 10000 + "\n")
        (t / "deep.json").write_text("[" * 10000 + "]" * 10000)
        for name in ("big.yaml", "big.json"):
            with open(t / name, "wb") as f:
                f.truncate(100 * 1024 * 1024)
        cases = [("alias bomb, mission", ["-m", "nrv_sim", "fly", "--mission", str(t / "bomb.yaml")]),
                 ("alias bomb, dispersions", ["-m", "nrv_sim.montecarlo", "--n", "10", "--no-cluster", "--dispersions", str(t / "bomb.yaml")]),
                 ("10,000 deep, mission", ["-m", "nrv_sim", "fly", "--mission", str(t / "deep.yaml")]),
                 ("10,000 deep, design file", ["-m", "nrv_design.certify", "--design", str(t / "deep.json")]),
                 ("100 MB, mission", ["-m", "nrv_sim", "fly", "--mission", str(t / "big.yaml")]),
                 ("100 MB, design file", ["-m", "nrv_design.certify", "--design", str(t / "big.json")])]
        worst = 0
        for what, argv in cases:
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, *argv], cwd=ROOT, capture_output=True, text=True, timeout=120)
            wall = time.perf_counter() - t0
            lines = r.stderr.strip().splitlines()
            print(f"{what:26s} exit {r.returncode}  {wall:5.2f} s  {len(lines)} line: {lines[-1][:110] if lines else ''}")
            worst = max(worst, r.returncode != 2 or len(lines) != 1)
        return int(worst)


if __name__ == "__main__":
    sys.exit(main())
