"""Bad input to ``python -m vsibf reproduce``: each a one-line message and an exit code.

Every case goes through the command line (``vsibf.compendium.cli.main``) and is found before any
notebook runs (papermill is replaced by a function that fails the test).  None may print
a traceback.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from vsibf.compendium import cli
from vsibf.compendium import reproduce as rp
from vsibf.compendium.manifest import REPO_ROOT

USAGE, FAILED = cli.EXIT_USAGE, cli.EXIT_FAILED
MAPS = REPO_ROOT / "paper_tables" / "maps_case1.nc"


def _file(tmp: Path) -> Path:
    f = tmp / "a_file"
    f.write_text("not a folder")
    return f


def _maps(tmp: Path, data: bytes | None = None) -> None:
    (tmp / "paper_tables").mkdir(parents=True, exist_ok=True)
    (tmp / "paper_tables" / "maps_case1.nc").write_bytes(
        MAPS.read_bytes() if data is None else data
    )


def _stale(tmp: Path) -> None:
    _maps(tmp)
    log = {
        "notebooks": {
            "07_figuring_2d": {"mode": "full", "outputs": {"paper_tables/maps_case1.nc": "0" * 64}}
        }
    }
    (tmp / "build").mkdir()
    (tmp / rp.RUN_LOG).write_text(json.dumps(log))


def _quick_made(tmp: Path) -> None:
    _maps(tmp)
    p = tmp / "paper_tables" / "maps_case1.nc"
    log = {
        "notebooks": {
            "07_figuring_2d": {
                "mode": "quick",
                "outputs": {"paper_tables/maps_case1.nc": rp.sha256(p)},
            }
        }
    }
    (tmp / "build").mkdir()
    (tmp / rp.RUN_LOG).write_text(json.dumps(log))


def _figures_is_a_file(tmp: Path) -> None:
    (tmp / "figures").write_text("oops")


ONLY02 = ["--only", "02_removal_function"]
ONLY08 = ["--only", "08_etch_rate_tuning"]
ONLY09 = ["--only", "09_hardware_calibration"]

# id: (setup(out) -> None, or a path to give as --out instead; argv; exit code; message)
CASES = {
    "out is a file": (_file, ONLY02, USAGE, r"--out .*a_file: is a file, not a folder"),
    "out under a file": (
        lambda t: _file(t) / "sub",
        ONLY02,
        USAGE,
        r"cannot create or write .*a_file/sub: Not a directory",
    ),
    "out uncreatable": (
        lambda t: Path("/proc/vsibf-no-such/out"),
        ONLY02,
        USAGE,
        r"--out /proc/vsibf-no-such/out: cannot create or write",
    ),
    "figures is a file": (
        _figures_is_a_file,
        ONLY02,
        USAGE,
        r"figures is a file, not a folder",
    ),
    "cell timeout negative": (None, [*ONLY02, "--cell-timeout", "-5"], USAGE, r"'-5'.*positive"),
    "cell timeout zero": (None, [*ONLY02, "--cell-timeout", "0"], USAGE, r"positive"),
    "cell timeout nan": (None, [*ONLY02, "--cell-timeout", "nan"], USAGE, r"positive"),
    "cell timeout word": (None, [*ONLY02, "--cell-timeout", "soon"], USAGE, r"positive"),
    "unknown notebook": (None, ["--only", "10_nope"], USAGE, r"--only '10_nope': no such"),
    "unknown option": (None, ["--fast"], USAGE, r"unrecognized arguments: --fast"),
    "-p without =": (None, [*ONLY02, "-p", "phi1_mm"], USAGE, r"expected NAME=VALUE"),
    "-p empty name": (None, [*ONLY02, "-p", "=3"], USAGE, r"not a parameter name"),
    "-p unknown name": (
        None,
        [*ONLY02, "-p", "phi3_mm=3"],
        USAGE,
        r"-p phi3_mm: not a parameter .*no notebook has it",
    ),
    "-p not in every notebook": (
        None,
        [*ONLY02, *ONLY09, "-p", "port=/dev/ttyUSB0"],
        USAGE,
        r"-p port: not a parameter of notebook\(s\) \['02_removal_function'\]; "
        r"it is a parameter of \['09_hardware_calibration'\]",
    ),
    "-p without --only": (None, ["-p", "port=/dev/ttyUSB0"], USAGE, r"select them with --only"),
    "-p wrong type": (
        None,
        [*ONLY08, "-p", "n_rates=many"],
        USAGE,
        r"n_rates='many' is a string, but its default 41 is an integer",
    ),
    "-p float for an integer": (None, [*ONLY08, "-p", "n_rates=4.5"], USAGE, r"is a number"),
    "-p bool for a number": (None, [*ONLY02, "-p", "phi1_mm=True"], USAGE, r"True/False"),
    "-p runner parameter": (None, [*ONLY02, "-p", "figures_dir=/tmp"], USAGE, r"use --out"),
    "-p twice": (
        None,
        [*ONLY02, "-p", "phi1_mm=1", "-p", "phi1_mm=2"],
        USAGE,
        r"given twice",
    ),
    "-p a set": (None, [*ONLY02, "-p", "phi1_mm={1, 2}"], USAGE, r"allowed: numbers"),
    "input missing": (
        None,
        ONLY08,
        USAGE,
        r"maps_case1.nc, which does not exist .*run "
        r"07_figuring_2d first",
    ),
    "input empty": (lambda t: _maps(t, b""), ONLY08, USAGE, r"maps_case1.nc, which is empty"),
    "input truncated": (
        lambda t: _maps(t, MAPS.read_bytes()[:1000]),
        ONLY08,
        USAGE,
        r"maps_case1.nc is not a readable netCDF file \(1000 bytes",
    ),
    "input not netcdf": (
        lambda t: _maps(t, b"x1,x2\n1,2\n"),
        ONLY08,
        USAGE,
        r"is not a readable netCDF",
    ),
    "input stale": (_stale, ONLY08, USAGE, r"changed after 07_figuring_2d wrote it"),
    "input from a quick run": (_quick_made, ONLY08, USAGE, r"a quick run of 07_figuring_2d"),
}


@pytest.fixture(autouse=True)
def _never_execute(monkeypatch):
    import papermill

    def boom(*a, **k):
        raise AssertionError("a notebook was executed before the bad input was reported")

    monkeypatch.setattr(papermill, "execute_notebook", boom)


@pytest.mark.parametrize("case", list(CASES), ids=list(CASES))
def test_bad_input_is_one_clear_line(case, tmp_path, capsys):
    setup, extra, code, pattern = CASES[case]
    out = tmp_path / "out"
    out.mkdir()
    replaced = setup(out) if setup else None
    argv = ["reproduce", *extra, "--out", str(replaced or out)]
    assert cli.main(argv) == code
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "Traceback" not in err
    assert re.search(pattern, err), err


def test_there_are_enough_cases():
    assert len(CASES) >= 15


@pytest.mark.parametrize("bad", [-5, 0, float("nan"), float("inf"), "x", True])
def test_api_refuses_bad_timeouts_too(bad, tmp_path):
    with pytest.raises(rp.RunnerInputError, match="positive number of seconds"):
        rp.reproduce(only=["02_removal_function"], out=tmp_path, cell_timeout_s=bad)


def test_unreadable_notebook_is_a_clear_error(tiny_notebook, tmp_path, capsys, monkeypatch):
    e = tiny_notebook("broken", "")
    e.path.write_text("{ not json")
    monkeypatch.setattr(rp, "MANIFEST", (e,))
    assert cli.main(["reproduce", "--out", str(tmp_path / "out")]) == USAGE
    err = capsys.readouterr().err
    assert "cannot read the parameters cell" in err and err.count("\n") == 1


def test_unexpected_error_is_one_line_without_traceback(monkeypatch, capsys):
    def bug(**kw):
        raise ZeroDivisionError("planted")

    monkeypatch.setattr(rp, "reproduce", bug)
    assert cli.main(["reproduce"]) == FAILED
    err = capsys.readouterr().err
    assert "unexpected ZeroDivisionError: planted" in err and "VSIBF_TRACEBACK" in err
    assert err.count("\n") == 1
