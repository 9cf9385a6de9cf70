"""Digests of everything a flight hands out, in 60 configurations: the tool behind "the same flights
bit for bit" when the Python around the kernel changes (issue 11). Not a speed figure.

Ten configurations (stop at separation, chute or touchdown; ideal hardware, a clock with drift and
tick, a biased and offset switch, a dwell, a sampled and noisy accelerometer; recorded steps,
time-event and interpolated outputs; bound, phase and riding C_A rules; t_sep_s = 0), each with 1,
3 and 12 lanes, each flown with the kernel executing the timer's commands and without
(``Flight.commit_commands``). A digest covers the per-lane event tables with their states, the
timer's events, recorded steps, interpolated outputs, the final state, staging, peak loads, the
first occurrence of every event, the log's order, late commands, counts and the timer's state; one
more covers the default flight's summary (``nrv_sim.flight.fly``, its creation time and code
version and the tree's paths left out).

    python bench/flight_digest.py --save /tmp/before.json        # in the old tree
    python bench/flight_digest.py --compare /tmp/before.json     # in the new: exit 1 on a difference
"""
from __future__ import annotations

import argparse
import hashlib
import json
import pickle
import re
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from test_kernel import CASES, COMMIT_CASES, _flight_record, _lanes, _rules  # noqa: E402 - the bit-identity test's helpers

from nrv_sim.batch import Flight  # noqa: E402
from nrv_sim.config import load_mission  # noqa: E402
from nrv_sim.flight import fly, make_timer  # noqa: E402
from nrv_sim.hardware import HardwareModel  # noqa: E402
from nrv_sim.history import BoundSelect  # noqa: E402

CONFIGS = COMMIT_CASES + [        # the bit-identity test's flights, and a sampled and a continuous dwell
    ("touchdown", HardwareModel(sample_rate_hz=500.0, dwell_s=0.01), {}),
    ("touchdown", HardwareModel(dwell_s=0.05), {"record": True}),
]


def digests() -> dict:
    m = load_mission()
    out = {}
    for k, (stop, hw, kw) in enumerate(CONFIGS):
        for n in (1, 3, 12):
            kw2 = dict(kw)
            rule, t_sep_zero = kw2.pop("rule", None), kw2.pop("t_sep_zero", False)
            g, ts, tc, case = _lanes(n, seed=5 + k)
            if t_sep_zero:
                ts = np.zeros(n)
            hist = BoundSelect([CASES[c][0] for c in case], [CASES[c][1] for c in case])
            if rule:
                hist = _rules(n, np.random.default_rng(3), m)[rule]
            for commit in (True, False):
                fl = Flight(m, n, timer=make_timer(m, n, t_sep_s=ts, t_cd_s=tc, hardware=hw), history=hist,
                            gamma0_rad=np.radians(g), stop=stop, **kw2)
                fl.commit_commands = commit
                fl.run()
                extra = ([(lanes.tolist(), t.tolist(), name, detail) for lanes, t, name, detail, _ in fl.log],
                         [tuple(e) for e in fl.timer.events], fl.late_commands_s.tolist(), fl.n_outputs,
                         fl.n_rhs_lanes, fl.timer.state.tolist(), fl.timer.next_time_s().tolist(),
                         fl.timer.t_arm_s.tolist())
                blob = pickle.dumps((_flight_record(fl), extra), protocol=4)
                out[f"config {k} ({stop}), {n} lanes, commit={commit}"] = hashlib.sha256(blob).hexdigest()
    summary = fly(m, record=True).summary
    summary.get("provenance", {}).pop("created_utc", None)
    summary.get("provenance", {}).pop("code_version", None)
    text = re.sub(r'"[^"]*/nrv_sim/data/', '"nrv_sim/data/', json.dumps(summary, sort_keys=True, default=str))
    out["default flight summary"] = hashlib.sha256(text.encode()).hexdigest()      # the tree's paths left out
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--save", help="write the digests to this JSON file")
    ap.add_argument("--compare", help="compare with the digests in this JSON file (exit 1 on a difference)")
    a, _ = ap.parse_known_args(argv)
    d = digests()
    whole = hashlib.sha256("".join(f"{k}={v}" for k, v in d.items()).encode()).hexdigest()
    print(f"{len(d)} digests; all together {whole}")
    if a.save:
        Path(a.save).write_text(json.dumps(d, indent=1) + "\n")
    if a.compare:
        ref = json.loads(Path(a.compare).read_text())
        diff = [k for k in sorted(set(ref) | set(d)) if ref.get(k) != d.get(k)]
        for k in diff:
            print(f"differs: {k}")
        print(f"{len(d) - len(diff)} of {len(d)} equal to {a.compare}")
        return 1 if diff else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
