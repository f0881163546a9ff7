"""``python -m vsibf verify``: committed tables against a run's, within stated tolerances."""

import pandas as pd
import pytest

from vsibf.compendium import verify as V

TABLE = pd.DataFrame(
    {
        "case": ["case 1", "case 2"],
        "layers": [2, 4],
        "width_mm": [24.0, 24.0],
        "rms_centre_nm": [1.58, 1.50],
        "scan_time_min": [227.1, 224.3],
        "process_time_min": [244.8, 236.2],
    }
)


def _roots(tmp_path, run: pd.DataFrame, name="table2_three_cases.csv"):
    root, build = tmp_path / "repo", tmp_path / "run"
    for d in (root, build):
        (d / "paper_tables").mkdir(parents=True)
    TABLE.to_csv(root / "paper_tables" / name, index=False)
    run.to_csv(build / "paper_tables" / name, index=False)
    return root, build


def test_identical_tables_agree(tmp_path):
    root, build = _roots(tmp_path, TABLE)
    assert V.verify(build, root=root).empty


def test_residual_within_its_band_agrees_and_outside_fails(tmp_path):
    tol = V.TOLERANCES[V.column_kind("table2_three_cases.csv", "rms_centre_nm")]
    inside = TABLE.copy()
    inside.loc[0, "rms_centre_nm"] *= 1 + 0.5 * tol.rel
    root, build = _roots(tmp_path, inside)
    assert V.verify(build, root=root).empty
    outside = TABLE.copy()
    outside.loc[1, "rms_centre_nm"] *= 1 + 2 * tol.rel
    root, build = _roots(tmp_path / "b", outside)
    bad = V.verify(build, root=root)
    assert list(bad["column"]) == ["rms_centre_nm"] and list(bad["row"]) == [1]


def test_inputs_and_scan_times_must_not_move(tmp_path):
    run = TABLE.copy()
    run.loc[0, "scan_time_min"] += 1e-4  # 0.4 ppm: a scan time is deterministic
    run.loc[1, "layers"] = 6
    root, build = _roots(tmp_path, run)
    bad = V.verify(build, root=root)
    assert set(bad["column"]) == {"scan_time_min", "layers"}
    assert set(bad["kind"]) == {"exact"}


def test_text_cells_and_shape(tmp_path):
    run = TABLE.copy()
    run.loc[0, "case"] = "case 3"
    root, build = _roots(tmp_path, run)
    assert list(V.verify(build, root=root)["column"]) == ["case"]
    root, build = _roots(tmp_path / "s", TABLE.iloc[:1])
    assert list(V.verify(build, root=root)["column"]) == ["(shape)"]


def test_missing_table_and_missing_folder(tmp_path):
    root, build = _roots(tmp_path, TABLE)
    (build / "paper_tables" / "table2_three_cases.csv").unlink()
    assert list(V.verify(build, root=root)["run"]) == ["missing"]
    with pytest.raises(V.VerifyError, match="no paper_tables/"):
        V.verify(tmp_path / "nowhere", root=root)


def test_every_committed_column_has_a_kind_with_a_band():
    for path in sorted((V.REPO_ROOT / "paper_tables").glob("*.csv")):
        for col in pd.read_csv(path, nrows=1).columns:
            assert V.column_kind(path.name, col) in V.TOLERANCES


def test_the_committed_tables_agree_with_themselves(capsys):
    """The default mode (working tree against HEAD) on a clean checkout: exit 0."""
    if V.verify().empty:
        assert V.main() == 0
        assert "agree within tolerance" in capsys.readouterr().out
