"""Command line: ``python -m vsibf reproduce [--quick] [--only NAME] [--out DIR] [--list]``."""

from __future__ import annotations

import argparse
import sys

from .manifest import MANIFEST


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vsibf", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    rep = sub.add_parser(
        "reproduce", help="run the notebooks and regenerate figures/ and paper_tables/"
    )
    rep.add_argument(
        "--quick", action="store_true", help="small, fast parameters (as in the tests)"
    )
    rep.add_argument(
        "--only", action="append", metavar="NAME", help="run only this notebook (repeatable)"
    )
    rep.add_argument("--out", metavar="DIR", help="output root (default: the repository)")
    rep.add_argument(
        "--list", action="store_true", help="list the notebooks and their outputs, then exit"
    )
    rep.add_argument(
        "--cell-timeout", type=int, default=1800, metavar="S", help="per-cell timeout, s"
    )
    args = parser.parse_args(argv)

    if args.list:
        for e in MANIFEST:
            print(
                f"{e.name}  (~{e.est_minutes:g} "
                f"min){'  [hardware; emulator by default]' if e.optional else ''}"
            )
            print(f"    {e.description}")
            for o in e.outputs:
                print(f"    -> {o}")
        return 0
    from .reproduce import ReproduceError, reproduce

    try:
        reproduce(quick=args.quick, only=args.only, out=args.out, cell_timeout_s=args.cell_timeout)
    except (ReproduceError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0
