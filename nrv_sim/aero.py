"""Axial-force-coefficient tables with uncertainty bounds.

A table is a CSV file with a provenance header::

    # nrv-aero-table: 1
    # name: full_vehicle
    # abscissa: m_over_sqrt_re_per_ft
    # provenance: free text, may repeat
    m_over_sqrt_re_per_ft,ca_min,ca_nom,ca_max
    0.00025,0.2051,0.2279,0.2507
    ...

``abscissa`` is ``m_over_sqrt_re_per_ft`` (Mach / sqrt(Reynolds number per ft),
the paper's Fig. 1 abscissa, used before separation) or ``mach`` (the paper's
Fig. 2, the nose section after separation). Rows are strictly increasing in the
abscissa; ``0 < ca_min <= ca_nom <= ca_max`` everywhere. Between rows the
coefficients are linear; outside the table they are held at the end values.
Users may fly their own tables in this format.
"""
from __future__ import annotations

import csv
import functools
import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .inputs import read_input

ABSCISSAE = ("m_over_sqrt_re_per_ft", "mach")
COLUMNS = ("ca_min", "ca_nom", "ca_max")
CA_LIMIT = 5.0


@dataclass(frozen=True)
class AeroTable:
    name: str
    abscissa: str
    x: np.ndarray
    ca_min: np.ndarray
    ca_nom: np.ndarray
    ca_max: np.ndarray
    header: dict = field(default_factory=dict)
    sha256: str = ""
    path: str = ""

    def bounds(self, x):
        """(ca_min, ca_nom, ca_max) at abscissa values ``x`` (any shape)."""
        return (np.interp(x, self.x, self.ca_min),
                np.interp(x, self.x, self.ca_nom),
                np.interp(x, self.x, self.ca_max))

    @functools.cached_property
    def kernel_table(self) -> np.ndarray:
        """Rows x, ca_min, ca_nom, ca_max and the kink strength (5, rows) for the compiled kernel.

        The kink strength of a row is how far the bounds leave the straight continuation of the
        segment before it over one row spacing, relative to their value (the largest of the three
        columns; beyond the ends the bounds are held): the kernel ends its steps only at rows with
        a kink above a threshold (``nrv_sim.kernel.tables.kink_times``)."""
        x = np.asarray(self.x, float)
        cols = np.vstack([self.ca_min, self.ca_nom, self.ca_max]).astype(float)
        dx = np.diff(x)
        slope = np.diff(cols, axis=1) / dx
        pad = np.zeros((3, 1))
        s_l = np.hstack([pad, slope])          # slope left of each row (0 beyond the first)
        s_r = np.hstack([slope, pad])          # slope right of each row (0 beyond the last)
        span = np.minimum(np.hstack([dx[:1], dx]), np.hstack([dx, dx[-1:]]))
        kink = (np.abs(s_r - s_l) * span / np.maximum(np.abs(cols), 1e-300)).max(axis=0)
        return np.ascontiguousarray(np.vstack([x, cols, kink]), dtype=float)

    def to_csv_text(self) -> str:
        lines = ["# nrv-aero-table: 1", f"# name: {self.name}", f"# abscissa: {self.abscissa}"]
        for k, v in self.header.items():
            if k in ("nrv-aero-table", "name", "abscissa"):
                continue
            for item in (v if isinstance(v, list) else [v]):
                lines.append(f"# {k}: {item}")
        lines.append(",".join((self.abscissa,) + COLUMNS))
        for row in zip(self.x, self.ca_min, self.ca_nom, self.ca_max):
            lines.append(",".join(f"{v:.8g}" for v in row))
        return "\n".join(lines) + "\n"


def _fail(path, field, value, reason):
    raise InputError(path, field, value, reason)


#: an aero table larger than this is refused before it is read (the shipped ones are ~10 kB)
MAX_TABLE_BYTES = 16 * 1024 * 1024


def load_table(path, expect_abscissa: str | None = None) -> AeroTable:
    """Read and validate an aero table; raises InputError naming file/field/value."""
    path = Path(path)
    raw = read_input(path, MAX_TABLE_BYTES, "aero table")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        _fail(path, None, None, "aero table is not UTF-8 text")
    header: dict = {}
    body = []
    for lineno, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            key, sep, val = s[1:].partition(":")
            if sep:
                key, val = key.strip(), val.strip()
                if key in header:
                    prev = header[key]
                    header[key] = (prev if isinstance(prev, list) else [prev]) + [val]
                else:
                    header[key] = val
            continue
        body.append((lineno, line))
    if header.get("nrv-aero-table") != "1":
        _fail(path, "nrv-aero-table", header.get("nrv-aero-table"), "missing or unsupported format header (expected '# nrv-aero-table: 1')")
    abscissa = header.get("abscissa")
    if abscissa not in ABSCISSAE:
        _fail(path, "abscissa", abscissa, f"must be one of {', '.join(ABSCISSAE)}")
    if expect_abscissa and abscissa != expect_abscissa:
        _fail(path, "abscissa", abscissa, f"this table must be tabulated against {expect_abscissa}")
    if not body:
        _fail(path, None, None, "aero table has no column header row")
    rows = list(csv.reader([l for _, l in body]))
    cols = [c.strip() for c in rows[0]]
    want = [abscissa, *COLUMNS]
    for c in cols:
        if c not in want:
            _fail(path, "column", c, f"unknown column (expected {','.join(want)})")
    for c in want:
        if c not in cols:
            _fail(path, "column", c, "missing column")
    if len(cols) != len(set(cols)):
        _fail(path, "column", cols, "duplicate column")
    idx = {c: cols.index(c) for c in want}
    data = {c: [] for c in want}
    for (lineno, _), row in zip(body[1:], rows[1:]):
        if len(row) != len(cols):
            _fail(f"{path}:{lineno}", "row", ",".join(row), f"expected {len(cols)} values")
        for c in want:
            s = row[idx[c]].strip()
            try:
                v = float(s)
            except ValueError:
                _fail(f"{path}:{lineno}", c, s, "not a number")
            if not math.isfinite(v):
                _fail(f"{path}:{lineno}", c, s, "not finite")
            if v < 0 or (c != abscissa and v == 0):
                _fail(f"{path}:{lineno}", c, s, "must be positive")
            if c != abscissa and v > CA_LIMIT:
                _fail(f"{path}:{lineno}", c, s, f"implausible axial force coefficient (> {CA_LIMIT})")
            data[c].append(v)
    if len(data[abscissa]) < 2:
        _fail(path, "rows", len(data[abscissa]), "need at least two rows")
    x = np.array(data[abscissa])
    lo, nom, hi = (np.array(data[c]) for c in COLUMNS)
    bad = np.nonzero(np.diff(x) <= 0)[0]
    if bad.size:
        i = int(bad[0]) + 1
        _fail(path, abscissa, float(x[i]), f"abscissa not strictly increasing at data row {i + 1}")
    for name_a, a, name_b, b in (("ca_min", lo, "ca_nom", nom), ("ca_nom", nom, "ca_max", hi)):
        bad = np.nonzero(a > b)[0]
        if bad.size:
            i = int(bad[0])
            _fail(path, name_a, float(a[i]), f"bounds out of order at {abscissa} = {x[i]:g}: {name_a} > {name_b} ({b[i]:g})")
    return AeroTable(name=str(header.get("name", path.stem)), abscissa=abscissa, x=x,
                     ca_min=lo, ca_nom=nom, ca_max=hi, header=header,
                     sha256=hashlib.sha256(raw).hexdigest(), path=str(path))
