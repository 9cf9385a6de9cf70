"""User-facing input errors: one line naming the file, the field and the value."""
from __future__ import annotations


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


def run_cli(command, args, prog: str = "") -> int:
    """Run a CLI command ``command(args) -> exit status``: bad input (InputError) is one line on
    stderr and exit status 2, Ctrl-C is exit status 130; never a traceback for either."""
    import sys
    prefix = f"{prog}: " if prog else ""
    try:
        return int(command(args) or 0)
    except InputError as e:
        print(f"{prefix}error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prefix}interrupted", file=sys.stderr)
        return 130


def _one_line_parser_class():
    import argparse

    class OneLineParser(argparse.ArgumentParser):
        """argparse with one-line errors: ``prog: error: argument --x: invalid float value: 'a'``
        and exit status 2 (the usage text only with ``--help``). Subparsers inherit it."""

        def error(self, message):
            msg = " ".join(str(message).split())
            self.exit(2, f"{self.prog}: error: {msg} (see --help)\n")

    return OneLineParser


#: ``ArgumentParser`` for every command of the project (one-line argparse errors, exit 2).
ArgumentParser = _one_line_parser_class()
