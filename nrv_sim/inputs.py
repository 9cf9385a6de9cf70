"""Reading user input files with limits (pure module): a missing file, a directory, a device
(``/dev/zero`` would never end), a file larger than the limit or an unreadable one is one
:class:`~nrv_sim.errors.InputError` naming the file, before anything is parsed."""
from __future__ import annotations

import json
import os
import re
import stat
from pathlib import Path

import numpy as np
import yaml

from .errors import InputError


def check_input(path, max_bytes: int, kind: str = "file") -> Path:
    """Stat-only check of an input file (see the module doc); returns the Path."""
    p = Path(path)
    if str(path) == "":
        raise InputError(None, kind, "", "empty file name")
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise InputError(p, None, None, f"{kind} not found") from None
    except OSError as e:
        raise InputError(p, None, None, f"cannot read {kind} ({e.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(p, None, None, f"is a directory ({kind} expected)")
    if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode):
        raise InputError(p, None, None, f"is a device ({kind} expected)")
    if stat.S_ISREG(st.st_mode) and st.st_size > max_bytes:
        raise InputError(p, None, None, f"file too large ({st.st_size} bytes; at most {max_bytes} for a {kind})")
    return p


def read_input(path, max_bytes: int, kind: str = "file") -> bytes:
    """The bytes of an input file, at most ``max_bytes`` (a longer stream is refused)."""
    p = check_input(path, max_bytes, kind)
    try:
        with open(p, "rb") as f:
            raw = f.read(max_bytes + 1)
    except OSError as e:
        raise InputError(p, None, None, f"cannot read {kind} ({e.strerror})") from None
    if len(raw) > max_bytes:
        raise InputError(p, None, None, f"file too large (at most {max_bytes} bytes for a {kind})")
    return raw


# ----------------------------------------------------------------------------- documents
# Every YAML and JSON document the project reads from a user (mission, vehicle, chute, dispersion
# and design files, flight specifications, a bag's embedded copies of them) is parsed here, with
# caps checked while it is parsed, before any validation walks it: the bytes (the caller's limit),
# the nesting depth and, for YAML, the size of the document with its aliases expanded (a "billion
# laughs" document is a few hundred bytes whose aliases expand to 10^9 nodes; PyYAML shares the
# aliased objects, but every walk over the result would visit them all).

#: deepest nesting of mappings/sequences a document may have (the project's files use <= 6)
MAX_DOC_DEPTH = 32
#: most nodes a YAML document may have with its aliases expanded (the project's files: < 2,000)
MAX_DOC_NODES = 100_000


class _DocumentCap(Exception):
    """A cap passed while composing (carried out of the loader, reported as an InputError)."""


def _capped_loader():
    class CappedLoader(yaml.SafeLoader):
        """SafeLoader that counts the depth and the expanded size of the nodes it composes."""

        def __init__(self, stream):
            super().__init__(stream)
            self._level = 0
            self._sizes: dict[int, int] = {}

        def compose_node(self, parent, index):
            if self.check_event(yaml.AliasEvent):
                return super().compose_node(parent, index)      # an anchored node, sized already
            self._level += 1
            if self._level > MAX_DOC_DEPTH:
                raise _DocumentCap(f"nested too deeply (more than {MAX_DOC_DEPTH} levels)")
            node = super().compose_node(parent, index)
            self._level -= 1
            v = node.value
            kids = [x for kv in v for x in kv] if isinstance(v, list) and v and isinstance(v[0], tuple) else \
                (v if isinstance(v, list) else [])
            size = 1 + sum(self._sizes.get(id(k), 1) for k in kids)
            if size > MAX_DOC_NODES:
                raise _DocumentCap(f"too large with its aliases expanded (more than {MAX_DOC_NODES:,} nodes)")
            self._sizes[id(node)] = size
            return node

    return CappedLoader


def parse_yaml_document(raw: bytes, path, kind: str = "YAML document"):
    """The YAML document in ``raw`` (a file's bytes; ``path`` names it in errors), parsed with the
    caps above: one-line InputError for bad UTF-8, bad YAML or a cap passed."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(path, None, None, f"not valid YAML ({e})") from None
    loader = _capped_loader()(text)
    try:
        return loader.get_single_data()
    except _DocumentCap as e:
        raise InputError(path, None, None, f"{kind} {e}") from None
    except yaml.YAMLError as e:
        msg = " ".join(str(e).split())[:160] if str(e) else type(e).__name__
        raise InputError(path, None, None, f"not valid YAML ({msg})") from None
    except RecursionError:
        raise InputError(path, None, None, f"{kind} nested too deeply (more than {MAX_DOC_DEPTH} levels)") from None
    finally:
        loader.dispose()


def _json_depth(text: str) -> int:
    """The deepest nesting of [ and { in a JSON text (strings left out), in numpy: linear, no recursion."""
    bare = re.sub(r'"(?:[^"\\]|\\.)*"', "", text).encode("utf-8", "replace")
    a = np.frombuffer(bare, np.uint8)
    step = np.isin(a, (0x5B, 0x7B)).astype(np.int32) - np.isin(a, (0x5D, 0x7D)).astype(np.int32)
    return int(np.cumsum(step).max(initial=0))


def parse_json_document(raw, path, kind: str = "JSON document"):
    """The JSON document in ``raw`` (bytes or str), parsed with the depth cap: one-line InputError."""
    try:
        text = raw.decode("utf-8") if isinstance(raw, (bytes, bytearray)) else raw
    except UnicodeDecodeError as e:
        raise InputError(path, None, None, f"cannot read {kind} ({e})") from None
    if _json_depth(text) > MAX_DOC_DEPTH:      # before parsing: a deep document never reaches the parser
        raise InputError(path, None, None, f"{kind} nested too deeply (more than {MAX_DOC_DEPTH} levels)")
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(path, None, None, f"not valid JSON (line {e.lineno}: {e.msg})") from None


def load_yaml_document(path, max_bytes: int, kind: str = "file"):
    """A YAML file read with :func:`read_input`'s limits and parsed with the caps."""
    return parse_yaml_document(read_input(path, max_bytes, kind), path, kind)


def load_json_document(path, max_bytes: int, kind: str = "file"):
    """A JSON file read with :func:`read_input`'s limits and parsed with the depth cap."""
    return parse_json_document(read_input(path, max_bytes, kind), path, kind)
