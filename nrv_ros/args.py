"""argparse with one-line errors for every command and node of the project (floor 1: the
process layer; stdlib only, no NRV import)."""
from __future__ import annotations

import argparse


class ArgumentParser(argparse.ArgumentParser):
    """``prog: error: argument --x: invalid float value: 'a' (see --help)`` and exit status 2
    (the usage text only with ``--help``). Subparsers inherit it."""

    def error(self, message):
        msg = " ".join(str(message).split())
        self.exit(2, f"{self.prog}: error: {msg} (see --help)\n")
