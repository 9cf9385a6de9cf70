"""User-facing input errors: one line naming the file, the field and the value."""
from __future__ import annotations

import sys

from nrv_bag.errors import BagError


class InputError(Exception):
    """Bad user input (data file, configuration, command-line value).

    ``str(err)`` is one line: ``<file>: <field> = <value>: <reason>``. The CLIs
    print it and exit with status 2, never a traceback.
    """

    def __init__(self, file: str | None, field: str | None, value, reason: str):
        self.file = str(file) if file is not None else None
        self.field = field
        self.value = value
        self.reason = reason
        parts = []
        if self.file:
            parts.append(self.file)
        if field is not None:
            parts.append(f"{field} = {value!r}" if value is not None else str(field))
        parts.append(reason)
        super().__init__(": ".join(parts))


def short_repr(v, limit: int = 60) -> str:
    """``repr(v)`` cut to ``limit`` characters: a value quoted in a one-line error."""
    s = repr(v)
    return s if len(s) <= limit else s[:limit - 3] + "..."


#: what a command reports as one line + exit status 2: bad input, and a bad bag (the bag
#: library's own error type; it knows nothing of this package)
USER_ERRORS = (InputError, BagError)


def run_cli(command, args, prog: str = "") -> int:
    """Run a CLI command ``command(args) -> exit status``: bad input (InputError) is one line on
    stderr and exit status 2, Ctrl-C is exit status 130; never a traceback for either."""
    prefix = f"{prog}: " if prog else ""
    try:
        return int(command(args) or 0)
    except USER_ERRORS as e:
        print(f"{prefix}error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prefix}interrupted", file=sys.stderr)
        return 130
