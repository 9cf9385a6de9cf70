"""nrv analyze on the default bag (target < 5 s, whole command incl. interpreter start)."""
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
with tempfile.TemporaryDirectory() as d:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "nrv.cli", "analyze",
                        str(ROOT / "bags" / "default_flight"), "--out", d], cwd=ROOT,
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
print(r.stdout.strip() or r.stderr.strip())
print(f"bench_analyze: nrv analyze bags/default_flight: {wall:.2f} s (target < 5 s) "
      f"{'OK' if wall < 5 and r.returncode == 0 else 'OVER'}")
sys.exit(0 if r.returncode == 0 else 1)
