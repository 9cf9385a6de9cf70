"""Bag subcommands for ``nrv``: replay, analyze, salvage, check.

``add_subcommands(sub)`` registers all four on the ``nrv`` command's subparsers
(nrv/cli.py): ``nrv {replay,analyze,salvage,check} ...``. Every command: a bad
input is one line on stderr, exit status 2, no traceback (nrv_cli.main handles it).
"""
from __future__ import annotations

import argparse


def cmd_salvage(args) -> int:
    from nrv_bag.bagio import salvage  # lazy: keeps mcap off start-up
    rep = salvage(args.bag, args.out)
    print(rep)
    for p in rep.problems:
        print(f"  {p}")
    return 0


def cmd_check(args) -> int:
    from nrv_bag.bagio import check  # lazy: keeps mcap off start-up
    rep = check(args.bag)
    print(rep)
    return 0 if rep.valid else 1


def add_salvage_parser(sub) -> argparse.ArgumentParser:
    ap = sub.add_parser("salvage", help="recover every complete chunk of a truncated bag into a new bag",
                        description="Rewrite every message of every complete chunk of a (truncated, "
                                    "e.g. SIGKILLed) bag into a new valid bag; the source is only read.")
    ap.add_argument("bag", help="bag directory or .mcap file")
    ap.add_argument("--out", default=None, help="output bag directory (default BAG_salvaged)")
    ap.set_defaults(func=cmd_salvage)
    return ap


def add_check_parser(sub) -> argparse.ArgumentParser:
    ap = sub.add_parser("check", help="check a bag (exit 0 valid, 1 truncated/corrupt)")
    ap.add_argument("bag", help="bag directory or .mcap file")
    ap.set_defaults(func=cmd_check)
    return ap


def add_subcommands(sub) -> None:
    from nrv_sim.ros import replay  # lazy: keeps mcap off start-up
    from nrv_sim.tools import analyze  # lazy: keeps mcap off start-up
    replay.add_parser(sub)
    analyze.add_parser(sub)
    add_salvage_parser(sub)
    add_check_parser(sub)
