"""The bag library's one error type (light: no mcap import)."""
from __future__ import annotations

from typing import Any


class BagError(Exception):
    """A bag/MCAP file problem. ``str(err)`` is one line: ``<file>: <what is wrong>``.

    Carries the same fields as the applications' input errors (``file``, ``field``, ``value``,
    ``reason``) so a command can report both alike (``nrv_sim.errors.USER_ERRORS``)."""

    def __init__(self, path: Any, reason: str):
        self.path = str(path) if path is not None else None
        self.file, self.field, self.value, self.reason = self.path, None, None, reason
        super().__init__(": ".join(([self.path] if self.path else []) + [reason]))
