"""Command line of the compendium.

``python -m vsibf reproduce [--quick] [--only NAME]... [-p NAME=VALUE]... [--out DIR]
[--cell-timeout S] [--jobs N] [--list]`` runs the notebooks (:mod:`vsibf.compendium.reproduce`);
``reproduce --estimate [--only NAME]...`` prints their expected times on this host
(:mod:`vsibf.compendium.calibrate`);
``python -m vsibf report [--build DIR] [--out DIR]`` builds the static report
(:mod:`vsibf.compendium.report`).

Exit codes: 0 done; 1 a notebook failed or the report could not be built; 2 bad input
(arguments, parameters, output folder, input files), found before anything ran;
130 interrupted (Ctrl-C).  Every error is one line on stderr, never a traceback (set
``VSIBF_TRACEBACK=1`` to see one for an unexpected error).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence

from . import calibrate, report, reproduce, verify
from .manifest import MANIFEST

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (and exit code 2)."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a positive number of seconds")
    return value


def _at_least_one(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a whole number >= 1")
    return value


def _parser() -> _Parser:
    parser = _Parser(
        prog="python -m vsibf",
        description="Run the compendium's notebooks; build the report.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    rep = sub.add_parser(
        "reproduce",
        help="run the notebooks and regenerate figures/ and paper_tables/",
        description="Run the notebooks (manifest order) with papermill. A full run uses the "
        "defaults of each notebook's parameters cell; -p overrides them.",
    )
    rep.add_argument(
        "--quick",
        action="store_true",
        help="small, fast parameters (as in the tests); writes to build/quick/ unless --out",
    )
    rep.add_argument(
        "--only",
        action="append",
        metavar="NAME",
        help="run only this notebook (repeatable); a unique prefix (e.g. 11) and the .ipynb "
        "suffix are accepted",
    )
    rep.add_argument(
        "-p",
        "--parameter",
        action="append",
        metavar="NAME=VALUE",
        dest="parameters",
        help="set a notebook parameter (repeatable); VALUE is a Python literal or a bare "
        "string, e.g. -p port=/dev/ttyUSB0 -p repetitions=3; it must be a parameter of every "
        "selected notebook",
    )
    rep.add_argument(
        "--out",
        metavar="DIR",
        help="output root (default: the repository; build/quick/ with --quick)",
    )
    rep.add_argument(
        "--list", action="store_true", help="list the notebooks and their outputs, then exit"
    )
    rep.add_argument(
        "--estimate",
        action="store_true",
        help="time notebook 10's reference member here (on its pool; about 30 s) and print "
        "each selected notebook's expected time on this host, then exit (runs no notebook)",
    )
    rep.add_argument(
        "-j",
        "--jobs",
        type=_at_least_one,
        default=reproduce.DEFAULT_JOBS,
        metavar="N",
        help=f"notebooks run at once, each after those it reads (default "
        f"{reproduce.DEFAULT_JOBS}; 1: one by one in manifest order)",
    )
    rep.add_argument(
        "--cell-timeout",
        type=_positive_seconds,
        default=None,
        metavar="S",
        help=f"per-cell timeout, s (default: the larger of {reproduce.DEFAULT_CELL_TIMEOUT_S:g} s "
        f"and {reproduce.HUNG_FACTOR:g} x the notebook's expected time)",
    )
    rpt = sub.add_parser(
        "report",
        help="build the static HTML report from the last run",
        description="Build a static site (index.html + executed notebook pages) from the "
        "executed notebooks of the last run, or from the committed figures/ and paper_tables/ "
        "when nothing ran (labelled so).",
    )
    rpt.add_argument(
        "--build",
        metavar="DIR",
        help="output root of the run to report on (what reproduce --out was; default: the "
        "repository)",
    )
    rpt.add_argument(
        "--out",
        metavar="DIR",
        help="report folder (default: build/report in the repository); it must be new, empty "
        "or made by the report, and must not be or hold an input",
    )
    ver = sub.add_parser(
        "verify",
        help="compare a run's tables with the committed ones, within measured tolerances",
        description="Compare every committed paper_tables/*.csv with the same table of a run, "
        "cell by cell (tolerances per quantity: vsibf.compendium.verify). Exit 0: all agree; "
        "1: cells outside tolerance (listed); 2: cannot compare.",
    )
    ver.add_argument(
        "--build",
        metavar="DIR",
        help="output root of the run (what reproduce --out was); default: the working tree "
        "against git HEAD",
    )
    return parser


def _list() -> int:
    for e in MANIFEST:
        hw = "  [hardware; emulator by default]" if e.optional else ""
        print(f"{e.name}  (~{e.est_minutes:g} min){hw}")
        print(f"    {e.description}")
        for i in e.inputs:
            print(f"    <- {i}")
        for o in e.outputs:
            print(f"    -> {o}")
        if e.quick:
            quick = ", ".join(f"{k}={v!r}" for k, v in e.quick.items())
            print(f"    --quick: {quick}")
    return EXIT_OK


def _estimate(args: argparse.Namespace) -> int:
    """``reproduce --estimate``: the expected times here (:mod:`vsibf.compendium.calibrate`)."""
    given = [
        flag
        for flag, used in (
            ("--quick", args.quick),
            ("-p", bool(args.parameters)),
            ("--out", args.out is not None),
            ("--list", args.list),
            ("--cell-timeout", args.cell_timeout is not None),
            ("--jobs", args.jobs != reproduce.DEFAULT_JOBS),
        )
        if used
    ]
    if given:
        print(
            f"python -m vsibf: error: --estimate scales the expected times of a full run "
            f"with every default (--only selects notebooks); it takes no {', '.join(given)}",
            file=sys.stderr,
        )
        return EXIT_USAGE
    try:
        calibrate.estimate(args.only)
    except reproduce.ReproduceError:
        raise  # a bad --only: main's exit code 2
    except RuntimeError as exc:  # the child that compiles or times failed
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _space_separated_parameter(argv: Sequence[str]) -> str | None:
    """The message for ``-p NAME VALUE`` (a space instead of ``=``), else ``None``.

    argparse would only say "unrecognized arguments: VALUE"; the user meant ``NAME=VALUE``.
    """
    for i in range(len(argv) - 2):
        if argv[i] in ("-p", "--parameter"):
            name, value = argv[i + 1], argv[i + 2]
            if "=" not in name and not value.startswith("-"):
                return (
                    f"-p {name} {value}: write the parameter as one word NAME=VALUE, "
                    f"-p {name}={value} (a space ends the option)"
                )
    return None


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code (see the module docstring)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    spaced = _space_separated_parameter(argv)
    if spaced is not None:
        print(
            f"python -m vsibf: error: {spaced} (see python -m vsibf reproduce --help)",
            file=sys.stderr,
        )
        return EXIT_USAGE
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # --help, or a usage error already printed
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_USAGE

    try:
        if args.command == "verify":
            return verify.main(args.build)
        if args.command == "reproduce":
            if args.list:
                return _list()
            if args.estimate:
                return _estimate(args)

            reproduce.reproduce(
                quick=args.quick,
                only=args.only,
                out=args.out,
                parameters=reproduce.parse_assignments(args.parameters),
                cell_timeout_s=args.cell_timeout,
                jobs=args.jobs,
            )
        else:
            try:
                path = report.build_report(build=args.build, out=args.out)
            except report.ReportOutRefused as exc:
                print(f"error: {_one_line(exc)}", file=sys.stderr)
                return EXIT_USAGE
            except report.ReportError as exc:
                print(f"error: {_one_line(exc)}", file=sys.stderr)
                return EXIT_FAILED
            print(f"report: {path / 'index.html'}")
    except reproduce.RunInterrupted as exc:
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:
        what = (
            "before any notebook ran; no output was written"
            if args.command == "reproduce"
            else "while building the report; the previous report is kept"
        )
        print(f"error: interrupted (Ctrl-C) {what}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except reproduce.RunnerInputError as exc:
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except reproduce.ReproduceError as exc:
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_FAILED
    except Exception as exc:
        if os.environ.get("VSIBF_TRACEBACK"):
            raise
        print(
            f"error: unexpected {type(exc).__name__}: {_one_line(exc)} "
            "(set VSIBF_TRACEBACK=1 to see the traceback)",
            file=sys.stderr,
        )
        return EXIT_FAILED
    return EXIT_OK
