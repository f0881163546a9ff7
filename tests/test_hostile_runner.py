"""The runner under hostile input (issue 21): no lost record, no stray file, no path outside.

- ``build/run-log.json``: two processes recording 150 entries each keep all 300 (a lock);
  a corrupt log is kept aside, never overwritten.
- Working files of runs killed with SIGKILL (``.NAME.runningPID.ipynb``,
  ``.NAME.log.tmpPID``, atomic ``.STEM.tmpPID.SUFFIX``) are removed on the next run when
  their process is dead; nothing else is touched.
- Notebook parameters are range-checked from the manifest before any kernel starts
  (``-p phi1_mm=1e300`` exits 2 at once).
- Every path the runner reads or writes stays inside its output root.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from vsibf.compendium import cli
from vsibf.compendium import manifest as mf
from vsibf.compendium import reproduce as rp

USAGE = cli.EXIT_USAGE


@pytest.fixture
def no_execution(monkeypatch):
    import papermill

    def boom(*a, **k):
        raise AssertionError("a notebook was executed before the bad input was reported")

    monkeypatch.setattr(papermill, "execute_notebook", boom)


# --------------------------------------------------------------------------- the run log


def _record_many(out: str, tag: str, n: int) -> None:
    for i in range(n):
        rp.record_in_run_log(Path(out), f"{tag}-{i:03d}", {"mode": "quick", "i": i, "tag": tag})


@pytest.mark.deadline(120)
def test_two_processes_keep_all_300_entries(tmp_path, deadline):
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=_record_many, args=(str(tmp_path), t, 150)) for t in "ab"]
    for p in procs:
        p.start()
    for p in procs:
        p.join(100)
        assert p.exitcode == 0
    log = json.loads((tmp_path / rp.RUN_LOG).read_text())
    names = set(log["notebooks"])
    assert len(names) == 300
    assert names == {f"{t}-{i:03d}" for t in "ab" for i in range(150)}
    assert log["notebooks"]["b-149"] == {"mode": "quick", "i": 149, "tag": "b"}


def test_record_keeps_earlier_entries(tmp_path):
    rp.record_in_run_log(tmp_path, "one", {"mode": "full"})
    rp.record_in_run_log(tmp_path, "two", {"mode": "quick"})
    rp.record_in_run_log(tmp_path, "one", {"mode": "quick"})
    log = rp.read_run_log(tmp_path)
    assert log["notebooks"] == {"one": {"mode": "quick"}, "two": {"mode": "quick"}}


@pytest.mark.parametrize("garbage", ["{ not json", "[1, 2]", '{"notebooks": 3}', "\x00\x01"])
def test_corrupt_run_log_is_kept_aside_not_overwritten(tmp_path, garbage, capsys):
    log = tmp_path / rp.RUN_LOG
    log.parent.mkdir(parents=True)
    log.write_text(garbage)
    rp.record_in_run_log(tmp_path, "nb", {"mode": "full"})
    aside = tmp_path / "build" / "run-log.corrupt-1.json"
    assert aside.read_text() == garbage
    assert rp.read_run_log(tmp_path)["notebooks"] == {"nb": {"mode": "full"}}
    assert "kept as run-log.corrupt-1.json" in capsys.readouterr().err


def test_a_second_corrupt_log_gets_the_next_counter(tmp_path):
    log = tmp_path / rp.RUN_LOG
    log.parent.mkdir(parents=True)
    for n, text in enumerate(("first", "second"), 1):
        log.write_text(text)
        rp.record_in_run_log(tmp_path, f"nb{n}", {"mode": "full"})
    assert (tmp_path / "build" / "run-log.corrupt-1.json").read_text() == "first"
    assert (tmp_path / "build" / "run-log.corrupt-2.json").read_text() == "second"


def test_symlinked_run_log_is_refused(tmp_path):
    victim = tmp_path / "victim.json"
    victim.write_text('{"notebooks": {}}')
    (tmp_path / "out" / "build").mkdir(parents=True)
    os.symlink(victim, tmp_path / "out" / rp.RUN_LOG)
    with pytest.raises(rp.RunnerInputError, match="is a symbolic link"):
        rp.record_in_run_log(tmp_path / "out", "nb", {"mode": "full"})
    assert victim.read_text() == '{"notebooks": {}}'


# --------------------------------------------------------------------------- stale files


@pytest.fixture(scope="module")
def dead_pid() -> int:
    """The id of a process that has exited."""
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _touch(p: Path) -> Path:
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text("x")
    return p


STALE = [
    "build/notebooks/.02_removal_function.running{pid}.ipynb",
    "build/notebooks/.02_removal_function.quick.running{pid}.ipynb",
    "build/notebooks/.07_figuring_2d.log.tmp{pid}",
    "build/notebooks/.07_figuring_2d.quick.log.tmp{pid}",
    "figures/.fig01_ibf_diaphragm.tmp{pid}.png",
    "paper_tables/.maps_case1.tmp{pid}.nc",
    "paper_tables/.table1_parameters.tmp{pid}.csv",
]
KEPT = [
    "build/notebooks/02_removal_function.ipynb",
    "build/notebooks/02_removal_function.log",
    "build/notebooks/.not_a_notebook.running{pid}.ipynb",  # not a manifest notebook
    "build/notebooks/.02_removal_function.running{pid}.ipynb.bak",
    "build/notebooks/.02_removal_function.runningX.ipynb",
    "figures/.my_own_figure.tmp{pid}.png",  # not a manifest output
    "figures/fig01_ibf_diaphragm.png",
    "paper_tables/notes.txt",
    "thesis/.02_removal_function.running{pid}.ipynb",  # outside build/notebooks
]


@pytest.mark.parametrize("rel", STALE)
def test_stale_file_of_a_dead_process_is_removed(tmp_path, dead_pid, rel):
    p = _touch(tmp_path / rel.format(pid=dead_pid))
    removed = rp.clean_stale_files(tmp_path)
    assert removed == [p]
    assert not p.exists()


@pytest.mark.parametrize("rel", STALE)
def test_working_file_of_a_live_process_is_kept(tmp_path, rel):
    p = _touch(tmp_path / rel.format(pid=os.getpid()))
    assert rp.clean_stale_files(tmp_path) == []
    assert p.exists()


@pytest.mark.parametrize("rel", KEPT)
def test_other_files_are_never_removed(tmp_path, dead_pid, rel):
    p = _touch(tmp_path / rel.format(pid=dead_pid))
    assert rp.clean_stale_files(tmp_path) == []
    assert p.read_text() == "x"


def test_stale_symlink_is_removed_but_not_its_target(tmp_path, dead_pid):
    target = _touch(tmp_path / "precious.txt")
    link = tmp_path / f"build/notebooks/.02_removal_function.running{dead_pid}.ipynb"
    link.parent.mkdir(parents=True)
    os.symlink(target, link)
    assert rp.clean_stale_files(tmp_path) == [link]
    assert target.read_text() == "x" and not link.is_symlink()


def test_stale_files_are_cleaned_on_the_next_run(tiny_notebook, tmp_path, dead_pid):
    e = tiny_notebook("echo", "", "print('hi')")
    out = tmp_path / "out"
    work = _touch(out / f"build/notebooks/.echo.running{dead_pid}.ipynb")
    log = _touch(out / f"build/notebooks/.echo.log.tmp{dead_pid}")
    rp.run_notebook(e, out, manifest=(e,))
    assert not work.exists() and not log.exists()
    assert (out / "build" / "notebooks" / "echo.ipynb").is_file()
    assert "echo" in rp.read_run_log(out)["notebooks"]


# --------------------------------------------------------------------------- ranges


def _run(argv, tmp_path, capsys):
    code = cli.main(["reproduce", *argv, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return code, err


RANGE_CASES = {
    "phi1 huge": ("01_ibf_schematic", "phi1_mm=1e300", r"phi1_mm=1e\+300: .*outside 3 <= value"),
    "phi1 negative": ("01_ibf_schematic", "phi1_mm=-18", r"phi1_mm=-18: -18 is outside 3 <="),
    "phi1 zero": ("01_ibf_schematic", "phi1_mm=0", r"outside 3 <= value <= 36 mm"),
    "phi1 above the machine": ("01_ibf_schematic", "phi1_mm=36.5", r"36.5 is outside 3 <="),
    "phi1 infinite": ("01_ibf_schematic", "phi1_mm=1e999", r"inf is not finite"),
    "phi0 huge": ("01_ibf_schematic", "phi0_mm=1e6", r"phi0_mm=1000000.0: .*outside"),
    "phi2 negative": ("02_removal_function", "phi2_mm=-36", r"phi2_mm=-36"),
    "grid step tiny": ("02_removal_function", "grid_step_mm=1e-9", r"outside 0.01 <= value"),
    "pitch zero": ("04_spatiotemporal", "pitch_mm=0", r"pitch_mm=0: .*outside"),
    "rl iterations 0": ("04_spatiotemporal", "rl_iterations=0", r"outside 1 <= integer"),
    "r above 1": ("05_trajectory_optimisation", "r=1.5", r"r=1.5: .*0 < value <= 1"),
    "n_cells huge": ("07_figuring_2d", "n_cells=1000000000", r"outside 8 <= integer <= 2000"),
    "seed negative": ("07_figuring_2d", "seed=-1", r"seed=-1"),
    "workers negative": ("07_figuring_2d", "workers=-2", r"workers=-2"),
    "n_rates 1": ("08_etch_rate_tuning", "n_rates=1", r"n_rates=1"),
    "seeds element": ("10_robustness", "seeds=[3, -1]", r"element \[1\]: -1 is outside"),
    "corr lengths element": ("10_robustness", "corr_lengths_mm=[30.0, 0.0]", r"element \[1\]"),
    "pixel negative": ("11_measured_surface", "pixel_mm=-1", r"pixel_mm=-1: .*outside"),
    "pixel tiny": ("11_measured_surface", "pixel_mm=1e-320", r"pixel_mm=1e-320"),
    "pixel string": ("11_measured_surface", "pixel_mm='big'", r"'big' is not a number"),
    "floors negative": ("12_variable_vs_conventional", "dwell_floors_s=[-1.0]", r"element \[0\]"),
    "gear absurd": ("09_hardware_calibration", "planted_gear=1e9", r"planted_gear=1000000000.0"),
}


@pytest.mark.parametrize("case", list(RANGE_CASES), ids=list(RANGE_CASES))
def test_out_of_range_parameter_exits_2_before_running(case, tmp_path, capsys, no_execution):
    name, assignment, pattern = RANGE_CASES[case]
    code, err = _run(["--only", name, "-p", assignment], tmp_path, capsys)
    assert code == USAGE
    assert f"notebook {name!r}" in err
    assert re.search(pattern, err), err


def test_in_range_value_passes_the_check():
    e = mf.entry("01_ibf_schematic")
    rp.check_ranges(e, {"phi1_mm": 3.0, "phi2_mm": 36.0, "phi0_mm": 20})  # no error


def test_out_of_range_quick_override_is_refused(tiny_notebook, tmp_path, no_execution):
    e = tiny_notebook("nb", "phi1_mm = 18.0\n", quick={"phi1_mm": 100.0})
    e = dataclasses.replace(e, ranges={"phi1_mm": mf.APERTURE_MM})
    with pytest.raises(rp.RunnerInputError, match=r"quick override phi1_mm=100.0: .*outside"):
        rp.reproduce(quick=True, out=tmp_path / "out", manifest=(e,))


@pytest.mark.parametrize(
    "rule, value, ok",
    [
        (mf.Range(lo=0, lo_open=True), 0.0, False),
        (mf.Range(lo=0, lo_open=True), 1e-300, True),
        (mf.Range(lo=0), 0, True),
        (mf.Range(hi=1, hi_open=True), 1.0, False),
        (mf.Range(integer=True), 2.5, False),
        (mf.Range(integer=True), 3, True),
        (mf.Range(lo=1), True, False),  # a bool is not a number here
        (mf.Range(lo=1), None, True),  # None: the notebook's own default
        (mf.Range(lo=1), [1, 2, [3]], True),
        (mf.Range(lo=1), [1, [0]], False),
        (mf.Range(), float("nan"), False),
    ],
)
def test_range_rule(rule, value, ok):
    assert (rule.problem(value) is None) is ok


@pytest.mark.parametrize("e", mf.MANIFEST, ids=[e.name for e in mf.MANIFEST])
def test_manifest_ranges_fit_the_notebook(e):
    """Each range names a parameter; the notebook's defaults and quick overrides are inside."""
    known = rp.notebook_parameters(e.path)
    assert set(e.ranges) <= set(known), sorted(set(e.ranges) - set(known))
    for name, rule in e.ranges.items():
        default = rp._default_value(known[name])
        if default is not ...:
            assert rule.problem(default) is None, (name, default)
    for name, value in e.quick.items():
        if name in e.ranges:
            assert e.ranges[name].problem(value) is None, (name, value)


def test_numeric_parameters_of_the_key_notebooks_have_ranges():
    for name, params in {
        "01_ibf_schematic": ("phi1_mm", "phi2_mm", "phi0_mm"),
        "07_figuring_2d": ("n_cells", "length_mm", "max_iter", "seed"),
        "11_measured_surface": ("pixel_mm", "synthetic_pixel_mm", "diameter_mm"),
    }.items():
        assert set(params) <= set(mf.entry(name).ranges)


# --------------------------------------------------------------------------- confinement


@pytest.mark.parametrize("rel", ["/etc/passwd", "../outside/private.ipynb", "figures/../../x"])
def test_manifest_paths_must_stay_inside(rel):
    with pytest.raises(ValueError, match="must be a path inside the output root"):
        mf.NotebookEntry(name="x", description="x", outputs=(rel,))
    with pytest.raises(ValueError, match="must be a path inside the output root"):
        mf.NotebookEntry(name="x", description="x", outputs=(), inputs=(rel,))


@pytest.mark.parametrize("rel", ["/etc/passwd", "../x", "a/../../b"])
def test_confined_refuses_paths_leaving_the_root(tmp_path, rel):
    with pytest.raises(rp.RunnerInputError, match="not a path inside"):
        rp.confined(tmp_path, rel)


def test_confined_refuses_a_symlinked_folder(tmp_path):
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "root").mkdir()
    os.symlink(tmp_path / "elsewhere", tmp_path / "root" / "paper_tables")
    with pytest.raises(rp.RunnerInputError, match="paper_tables is a symbolic link"):
        rp.confined(tmp_path / "root", "paper_tables/maps_case1.nc")


def test_confined_accepts_a_real_path(tmp_path):
    assert rp.confined(tmp_path, "figures/a.png") == tmp_path.resolve() / "figures" / "a.png"


def test_symlinked_input_is_refused_before_running(tmp_path, capsys, no_execution):
    out = tmp_path / "out"
    (out / "paper_tables").mkdir(parents=True)
    secret = tmp_path / "private.nc"
    secret.write_bytes((mf.REPO_ROOT / "paper_tables" / "maps_case1.nc").read_bytes())
    os.symlink(secret, out / "paper_tables" / "maps_case1.nc")
    code, err = _run(["--only", "08_etch_rate_tuning"], tmp_path, capsys)
    assert code == USAGE
    assert "maps_case1.nc is a symbolic link" in err


@pytest.mark.parametrize("sub", ["figures", "paper_tables", "build"])
def test_symlinked_output_folder_is_refused(tmp_path, capsys, no_execution, sub):
    out = tmp_path / "out"
    out.mkdir()
    (tmp_path / "elsewhere").mkdir()
    os.symlink(tmp_path / "elsewhere", out / sub)
    code, err = _run(["--only", "03_table1_parameters"], tmp_path, capsys)
    assert code == USAGE
    assert "is a symbolic link" in err
    assert list((tmp_path / "elsewhere").iterdir()) == []


def test_symlinked_output_file_is_refused(tmp_path, capsys, no_execution):
    out = tmp_path / "out"
    (out / "figures").mkdir(parents=True)
    victim = tmp_path / "thesis.png"
    victim.write_bytes(b"my thesis")
    os.symlink(victim, out / "figures" / "fig01_ibf_diaphragm.png")
    code, err = _run(["--only", "01_ibf_schematic"], tmp_path, capsys)
    assert code == USAGE
    assert "fig01_ibf_diaphragm.png is a symbolic link" in err
    assert victim.read_bytes() == b"my thesis"


@pytest.mark.parametrize("name", ["echo.log", "echo.failed.ipynb"])
def test_symlinked_working_file_is_refused(tiny_notebook, tmp_path, name):
    e = tiny_notebook("echo", "", "print('hi')")
    out = tmp_path / "out"
    (out / "build" / "notebooks").mkdir(parents=True)
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    os.symlink(victim, out / "build" / "notebooks" / name)
    with pytest.raises(rp.RunnerInputError, match=rf"{re.escape(name)} is a symbolic link"):
        rp.run_notebook(e, out, manifest=(e,))
    assert victim.read_text() == "precious"


def test_planted_links_at_our_temporary_names_are_not_followed(tiny_notebook, tmp_path):
    e = tiny_notebook("echo", "", "import sys\nprint('to stderr', file=sys.stderr)")
    out = tmp_path / "out"
    nbdir = out / "build" / "notebooks"
    nbdir.mkdir(parents=True)
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    for planted in (f".echo.log.tmp{os.getpid()}", f".echo.running{os.getpid()}.ipynb"):
        os.symlink(victim, nbdir / planted)
    rp.run_notebook(e, out, manifest=(e,))
    assert victim.read_text() == "precious"
    assert (nbdir / "echo.ipynb").is_file() and not (nbdir / "echo.log").is_symlink()


@pytest.mark.parametrize(
    "record", ["a string", 3, ["outputs"], {"outputs": ["paper_tables/maps_case1.nc"]}]
)
def test_mistyped_run_log_record_is_a_clear_error(tmp_path, capsys, no_execution, record):
    out = tmp_path / "out"
    (out / "paper_tables").mkdir(parents=True)
    (out / "paper_tables" / "maps_case1.nc").write_bytes(
        (mf.REPO_ROOT / "paper_tables" / "maps_case1.nc").read_bytes()
    )
    (out / "build").mkdir()
    log = json.dumps({"notebooks": {"07_figuring_2d": record}})
    (out / rp.RUN_LOG).write_text(log)
    code, err = _run(["--only", "08_etch_rate_tuning"], tmp_path, capsys)
    assert code == USAGE
    assert "malformed record for 07_figuring_2d" in err
    assert (out / rp.RUN_LOG).read_text() == log


def test_platforms_are_kept_across_records(tmp_path):
    rp.record_in_run_log(tmp_path, "a", {"platform": "p1"}, platforms={"p1": {"cpu": "x"}})
    rp.record_in_run_log(tmp_path, "b", {"platform": "p2"}, platforms={"p2": {"cpu": "y"}})
    log = rp.read_run_log(tmp_path)
    assert log["platforms"] == {"p1": {"cpu": "x"}, "p2": {"cpu": "y"}}
    assert set(log["notebooks"]) == {"a", "b"}
