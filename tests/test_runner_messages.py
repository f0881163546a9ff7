"""Runner messages: notebook names by prefix or file name, "did you mean", ``-p NAME VALUE``."""

from __future__ import annotations

import re

import pytest

from vsibf.compendium import cli
from vsibf.compendium import reproduce as rp
from vsibf.compendium.manifest import MANIFEST

NAMES = [e.name for e in MANIFEST]


@pytest.mark.parametrize(
    "given, meant",
    [
        ("02_removal_function", "02_removal_function"),
        ("02_removal_function.ipynb", "02_removal_function"),
        ("notebooks/02_removal_function.ipynb", "02_removal_function"),
        ("02_removal_function.py", "02_removal_function"),
        ("02", "02_removal_function"),
        ("02_rem", "02_removal_function"),
        ("11_measured", "11_measured_surface"),
    ],
)
def test_a_unique_prefix_or_the_file_name_selects_the_notebook(given, meant):
    assert meant in NAMES
    assert [e.name for e in rp.select([given])] == [meant]


def test_an_ambiguous_prefix_lists_the_matches():
    with pytest.raises(rp.RunnerInputError, match=r"ambiguous.*'0\d_") as info:
        rp.select(["0"])
    # every notebook starting with 0 is named, none other
    listed = re.findall(r"'(\d\d_\w+)'", str(info.value))
    assert sorted(listed) == sorted(n for n in NAMES if n.startswith("0"))


@pytest.mark.parametrize("given", ["02_removal_functoin", "removal"])
def test_an_unknown_notebook_gets_a_did_you_mean(given, capsys):
    assert cli.main(["reproduce", "--only", given]) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "did you mean '02_removal_function'" in err, err


def test_a_misspelt_parameter_gets_a_did_you_mean(capsys):
    argv = ["reproduce", "--only", "02", "-p", "phi1_nm=3", "--out", "/nonexistent/x"]
    assert cli.main(argv) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert "-p phi1_nm: not a parameter" in err and "did you mean 'phi1_mm'" in err, err


def test_a_misspelt_quick_override_in_validate_gets_a_did_you_mean():
    e = next(e for e in MANIFEST if e.name == "02_removal_function")
    with pytest.raises(rp.RunnerInputError, match=r"did you mean 'phi1_mm'"):
        rp.validate(e, {"phi1_m": 3.0})


@pytest.mark.parametrize("option", ["-p", "--parameter"])
def test_a_space_instead_of_equals_is_explained(option, capsys, monkeypatch):
    def boom(*a, **k):
        raise AssertionError("ran despite the bad -p")

    monkeypatch.setattr(rp, "reproduce", boom)
    assert cli.main(["reproduce", "--only", "02", option, "phi1_mm", "8"]) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unrecognized" not in err, err
    assert "-p phi1_mm=8" in err and "NAME=VALUE" in err, err


def test_a_correct_equals_parameter_is_not_mistaken_for_a_space(monkeypatch):
    seen = {}

    def fake(**kw):
        seen.update(kw)

    monkeypatch.setattr(rp, "reproduce", fake)
    argv = ["reproduce", "--only", "02", "-p", "phi1_mm=8", "--quick"]
    assert cli.main(argv) == cli.EXIT_OK
    assert seen["parameters"] == {"phi1_mm": 8} and seen["only"] == ["02"]
