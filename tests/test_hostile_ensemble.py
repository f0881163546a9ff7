"""The ensemble's write-as-you-go log under kills and damage (issue 21): no lost or doubled member.

The figuring itself is replaced by a fast fake (each member's rows are a known function of
its seed and correlation length), so every test is about the log: a member is done only
when all its case rows are logged; a row logged twice counts once; a stale log is kept
aside with a counter; a corrupt log is a clear error that changes nothing.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pytest

from vsibf.judge import ensemble as en

CASES = ("case 1", "case 2", "case 3")


@dataclass(frozen=True)
class FakeSpec:
    name: str


@dataclass(frozen=True)
class FakeSettings:
    max_iter: int = 4


SPECS = [FakeSpec(c) for c in CASES]


def _value(case: str, seed: int, cl: float) -> float:
    return 1.0 + CASES.index(case) + 0.01 * seed + 0.001 * cl


@pytest.fixture
def fake(monkeypatch):
    """Replace the surface, the figuring and the rows; return the list of members run."""
    ran: list[tuple[float, int]] = []

    class Surface:
        attrs = {"pv_method": "cubic stretch"}

    def surface(seed, cl, **kw):
        ran.append((float(cl), int(seed)))
        return Surface()

    def run_cases(z, specs, settings, **kw):
        return [sp.name for sp in specs]

    def member_rows(results, *, seed, corr_length_mm, pv_method="", surface_family="gaussian"):
        rows = []
        for case in results:
            v = _value(case, seed, corr_length_mm)
            row = {"surface_family": surface_family, "seed": int(seed)}
            row |= {"corr_length_mm": float(corr_length_mm), "case": case}
            row |= {q: v for q in en.SUMMARY_QUANTITIES}
            row["pv_method"] = pv_method
            rows.append(row)
        return rows

    monkeypatch.setattr(en, "ensemble_surface", surface)
    monkeypatch.setattr(en, "run_cases", run_cases)
    monkeypatch.setattr(en, "member_rows", member_rows)
    return ran


def _run(log, seeds=(3, 7), cls=(16.0, 24.0), settings=FakeSettings(), progress=None):
    return en.run_ensemble(list(seeds), list(cls), SPECS, settings, log_path=log, progress=progress)


def _lines(log) -> list[str]:
    return log.read_text().splitlines()


def test_full_run_logs_every_row_once(tmp_path, fake):
    rows = _run(tmp_path / "rows.csv")
    assert len(fake) == 4 and len(rows) == 12
    assert len(_lines(tmp_path / "rows.csv")) == 13  # header + 12 rows
    assert not rows.duplicated(subset=list(en.ROW_KEYS)).any()


def test_resume_runs_nothing_when_complete(tmp_path, fake):
    log = tmp_path / "rows.csv"
    first = _run(log)
    fake.clear()
    again = _run(log)
    assert fake == []
    pd.testing.assert_frame_equal(first, again)


@pytest.mark.parametrize("kept_rows", [1, 2])
def test_member_killed_between_rows_is_run_again(tmp_path, fake, kept_rows):
    log = tmp_path / "rows.csv"
    first = _run(log)
    lines = _lines(log)
    # The last member (cl 24, seed 7) lost its last rows: a kill between rows.
    log.write_text("\n".join(lines[: len(lines) - (3 - kept_rows)]) + "\n")
    fake.clear()
    again = _run(log)
    assert fake == [(24.0, 7)]
    pd.testing.assert_frame_equal(first, again)


def test_partial_member_rerun_is_counted_once_in_the_summary(tmp_path, fake):
    log = tmp_path / "rows.csv"
    _run(log)
    lines = _lines(log)
    log.write_text("\n".join(lines[:-1]) + "\n")  # cl 24 seed 7 has 2 of 3 rows
    rows = _run(log)
    s = en.summarise(rows)
    assert set(s["n"]) == {2}  # 2 seeds per (case, cl), never 3


def test_duplicated_rows_in_the_log_are_dropped(tmp_path, fake):
    log = tmp_path / "rows.csv"
    first = _run(log)
    lines = _lines(log)
    log.write_text("\n".join([*lines, *lines[1:4]]) + "\n")  # a member appended twice
    again = _run(log)
    assert len(again) == 12
    pd.testing.assert_frame_equal(first, again)


def test_summary_counts_duplicated_rows_once():
    rows = pd.DataFrame(
        [
            {"case": "case 1", "corr_length_mm": 16.0, "seed": s, **dict.fromkeys(q, 1.0 * s)}
            for s in (3, 7, 7, 7)
            for q in [en.SUMMARY_QUANTITIES]
        ]
    )
    s = en.summarise(rows)
    assert set(s["n"]) == {2}
    assert float(s["mean"].iloc[0]) == pytest.approx(5.0, abs=1e-12)


def test_torn_last_line_is_dropped_and_rerun(tmp_path, fake):
    log = tmp_path / "rows.csv"
    first = _run(log)
    text = log.read_text()
    log.write_text(text[: text.rfind("\n", 0, len(text) - 1) + 1] + "24.0,7,case 3,1.0")
    fake.clear()
    again = _run(log)
    assert fake == [(24.0, 7)]
    pd.testing.assert_frame_equal(first, again)


def test_stale_log_is_kept_with_a_counter(tmp_path, fake):
    log = tmp_path / "rows.csv"
    _run(log, settings=FakeSettings(1))
    one = log.read_text()
    _run(log, settings=FakeSettings(2))
    two = log.read_text()
    _run(log, settings=FakeSettings(3))
    assert (tmp_path / "rows.stale.csv").read_text() == one
    assert (tmp_path / "rows.stale-2.csv").read_text() == two
    assert json.loads((tmp_path / "rows.stale.json").read_text())["settings"] == repr(
        FakeSettings(1)
    )
    assert json.loads((tmp_path / "rows.stale-2.json").read_text())["settings"] == repr(
        FakeSettings(2)
    )
    assert json.loads((tmp_path / "rows.json").read_text())["settings"] == repr(FakeSettings(3))


def test_stale_log_message_says_where_it_went(tmp_path, fake):
    log = tmp_path / "rows.csv"
    _run(log, settings=FakeSettings(1))
    said: list[str] = []
    _run(log, settings=FakeSettings(2), progress=said.append)
    assert any("kept as rows.stale.csv" in m for m in said)


def test_log_without_its_parameters_is_kept_aside(tmp_path, fake):
    log = tmp_path / "rows.csv"
    _run(log)
    (tmp_path / "rows.json").unlink()
    before = log.read_text()
    fake.clear()
    _run(log)
    assert (tmp_path / "rows.stale.csv").read_text() == before
    assert len(fake) == 4


CORRUPT_CSV = {
    "ragged": "seed,corr_length_mm,case\n3,16.0,case 1\n3,16.0,case 2,9,9,9\n",
    "no case column": "seed,corr_length_mm,x\n3,16.0,1\n7,16.0,2\n",
    "seed not numeric": "seed,corr_length_mm,case\nthree,16.0,case 1\n7,16.0,case 1\n",
    "seed fractional": "seed,corr_length_mm,case\n3.5,16.0,case 1\n7,16.0,case 1\n",
    "cl infinite": "seed,corr_length_mm,case\n3,inf,case 1\n7,16.0,case 1\n",
    "binary": "\x00\xff\xfe garbage\n\x01\x02\n",
}


@pytest.mark.parametrize("case", list(CORRUPT_CSV), ids=list(CORRUPT_CSV))
def test_corrupt_csv_log_is_a_clear_error_and_is_kept(tmp_path, fake, case):
    log = tmp_path / "rows.csv"
    _run(log)  # writes the parameters file
    data = CORRUPT_CSV[case].encode("latin-1") if case == "binary" else CORRUPT_CSV[case].encode()
    log.write_bytes(data)
    meta = (tmp_path / "rows.json").read_bytes()
    fake.clear()
    with pytest.raises(en.EnsembleLogError, match=r"ensemble log rows\.csv: .*nothing was changed"):
        _run(log)
    assert log.read_bytes() == data and (tmp_path / "rows.json").read_bytes() == meta
    assert fake == []


def test_corrupt_csv_error_names_the_kept_files(tmp_path, fake):
    log = tmp_path / "rows.csv"
    _run(log)
    log.write_text(CORRUPT_CSV["ragged"])
    with pytest.raises(ValueError) as info:
        _run(log)
    assert str(log) in str(info.value) and str(tmp_path / "rows.json") in str(info.value)


@pytest.mark.parametrize("text", ["{ not json", "", "\x00"])
def test_corrupt_json_parameters_are_a_clear_error_and_kept(tmp_path, fake, text):
    log = tmp_path / "rows.csv"
    _run(log)
    rows = log.read_bytes()
    (tmp_path / "rows.json").write_text(text)
    with pytest.raises(en.EnsembleLogError, match=r"its parameters rows\.json are not JSON"):
        _run(log)
    assert log.read_bytes() == rows
    assert (tmp_path / "rows.json").read_text() == text


def test_complete_members():
    rows = pd.DataFrame(
        {"corr_length_mm": [16.0] * 4, "seed": [3, 3, 3, 7], "case": [*CASES, "case 1"]}
    ).assign(surface_family="gaussian")
    g = "gaussian"
    assert en.complete_members(rows, CASES) == {(g, 16.0, 3)}
    assert en.complete_members(rows, ["case 1"]) == {(g, 16.0, 3), (g, 16.0, 7)}
    assert en.complete_members(None, CASES) == set()


def test_values_survive_the_round_trip(tmp_path, fake):
    rows = _run(tmp_path / "rows.csv")
    got = rows.set_index(list(en.ROW_KEYS))["rms_centre_nm"]
    for (_family, cl, seed, case), v in got.items():
        assert v == pytest.approx(_value(case, seed, cl), abs=1e-12)
    assert np.isfinite(rows["rms_centre_nm"]).all()


@pytest.mark.parametrize("which", ["rows.csv", "rows.json"])
def test_symlinked_log_is_refused_and_its_target_untouched(tmp_path, fake, which):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (tmp_path / which).symlink_to(victim)
    with pytest.raises(en.EnsembleLogError, match="is a symbolic link"):
        _run(tmp_path / "rows.csv")
    assert victim.read_text() == "precious" and fake == []


def test_members_on_a_pool_give_the_serial_rows(tmp_path, fake):
    import concurrent.futures as cf

    serial = _run(tmp_path / "serial.csv")
    with cf.ThreadPoolExecutor(max_workers=2) as pool:
        pooled = en.run_ensemble(
            [3, 7],
            [16.0, 24.0],
            SPECS,
            FakeSettings(),
            log_path=tmp_path / "pool.csv",
            executor=pool,
            progress=None,
        )
    # The log holds members in the order they finished; the returned rows are sorted.
    pd.testing.assert_frame_equal(pooled, serial)


def test_a_failed_member_on_a_pool_keeps_the_finished_ones(tmp_path, fake, monkeypatch):
    import concurrent.futures as cf

    real = en.run_cases

    def run_cases(z, specs, settings, **kw):
        if len(fake) == 3:  # the third member to start fails
            raise FloatingPointError("boom")
        return real(z, specs, settings, **kw)

    monkeypatch.setattr(en, "run_cases", run_cases)
    log = tmp_path / "rows.csv"
    with cf.ThreadPoolExecutor(max_workers=1) as pool:
        with pytest.raises(en.EnsembleMemberError) as err:
            en.run_ensemble(
                [3, 7],
                [16.0, 24.0],
                SPECS,
                FakeSettings(),
                log_path=log,
                executor=pool,
                progress=None,
            )
    msg = str(err.value)
    assert "seed 3" in msg and "24 mm" in msg and "FloatingPointError: boom" in msg
    # The pool may start the fourth member before the failure is seen: the message counts
    # what finished, and exactly those are logged; nothing else ran.
    n = int(re.search(r"the (\d+) member\(s\) that finished", msg).group(1))
    assert n in (2, 3) and str(log) in msg
    assert len(_lines(log)) == 1 + n * len(CASES) and len(fake) == n + 1
    monkeypatch.setattr(en, "run_cases", real)
    rows = _run(log)
    assert len(fake) == n + 1 + (4 - n) and len(rows) == 4 * len(CASES)
