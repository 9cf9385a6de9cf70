"""Reading user input files with limits (pure module): a missing file, a directory, a device
(``/dev/zero`` would never end), a file larger than the limit or an unreadable one is one
:class:`~nrv_sim.errors.InputError` naming the file, before anything is parsed."""
from __future__ import annotations

import os
import stat
from pathlib import Path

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
