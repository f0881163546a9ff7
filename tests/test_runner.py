"""The notebook runner (``python -m vsibf reproduce``): parameters, outputs, failures.

Small notebooks (fixture ``tiny_notebook``) are executed for real through papermill; the
real manifest's notebooks only where a check needs one (``-p`` on notebook 02).
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from vsibf.compendium import cli
from vsibf.compendium import reproduce as rp
from vsibf.compendium.manifest import MANIFEST, REPO_ROOT, NotebookEntry

ECHO = textwrap.dedent(
    """\
    import json
    import warnings
    from pathlib import Path

    from vsibf.core.atomic import write_text

    warnings.warn("a warning from the notebook")  # its file name carries the kernel's PID
    out = Path(tables_dir) / "echo.json"
    write_text(out, json.dumps({"label": label, "n": n, "values": values}))
    print(out.resolve())  # an absolute path in an output: normalised away
    """
)
ECHO_PARAMS = 'label = "default label"\nn = 1\nvalues = [1.0, 2.0]\n'


def echo_entry(make, name="echo", params=ECHO_PARAMS, **kw):
    return make(name, params, ECHO, outputs=("paper_tables/echo.json",), **kw)


def read_echo(out: Path) -> dict:
    return json.loads((out / "paper_tables" / "echo.json").read_text())


def executed_nb(out: Path, name: str, quick: bool = False) -> dict:
    return json.loads(rp.executed_path(NotebookEntry(name, "", ()), out, quick=quick).read_text())


@pytest.fixture
def no_execution(monkeypatch):
    """Fail the test if a notebook is executed (checks must come first)."""
    import papermill

    def boom(*a, **k):
        raise AssertionError("a notebook was executed before the bad input was reported")

    monkeypatch.setattr(papermill, "execute_notebook", boom)


# ----------------------------------------------------------------------------- -p parsing


@pytest.mark.parametrize(
    "text, value",
    [
        ("3", 3),
        ("2.5", 2.5),
        ("-1e-3", -1e-3),
        ("True", True),
        ("None", None),
        ("[3.0, 8.96]", [3.0, 8.96]),
        ("(1, 2)", [1, 2]),
        ("{'a': 1}", {"a": 1}),
        ("'quoted'", "quoted"),
        ("grbl", "grbl"),
        ("/dev/ttyUSB0", "/dev/ttyUSB0"),
        ("emulator", "emulator"),
        ("", ""),
        ("1,5", [1, 5]),
    ],
)
def test_parse_value_literal_or_bare_string(text, value):
    assert rp.parse_value(text) == value
    assert type(rp.parse_value(text)) is type(value)


@pytest.mark.parametrize("text", ["{1, 2}", "1j", "b'x'", "[1, {2}]"])
def test_parse_value_refuses_what_papermill_cannot_pass(text):
    with pytest.raises(rp.RunnerInputError, match="allowed"):
        rp.parse_value(text)


def test_parse_assignments():
    got = rp.parse_assignments(["port=/dev/ttyUSB0", "reference=grbl", "repetitions=3", "x=a=b"])
    assert got == {"port": "/dev/ttyUSB0", "reference": "grbl", "repetitions": 3, "x": "a=b"}
    assert rp.parse_assignments(None) == {}


@pytest.mark.parametrize(
    "items, match",
    [
        (["seed"], "expected NAME=VALUE"),
        (["=3"], "not a parameter name"),
        (["2x=3"], "not a parameter name"),
        (["a=1", "a=2"], "given twice"),
        (["figures_dir=/tmp"], "use --out"),
        (["tables_dir=x"], "use --out"),
    ],
)
def test_parse_assignments_errors(items, match):
    with pytest.raises(rp.RunnerInputError, match=match):
        rp.parse_assignments(items)


def test_parameter_checks_against_the_parameters_cell(tiny_notebook):
    e = echo_entry(tiny_notebook)
    rp.validate(e, {"label": "x", "n": 2, "values": [1, 2]})
    with pytest.raises(rp.RunnerInputError, match=r"unknown .*\['lable'\]"):
        rp.validate(e, {"lable": "x"})
    with pytest.raises(
        rp.RunnerInputError, match="n='abc' is a string, but its default 1 is an integer"
    ):
        rp.validate(e, {"n": "abc"})
    with pytest.raises(rp.RunnerInputError, match="n=1.5 is a number, but .* an integer"):
        rp.validate(e, {"n": 1.5})
    with pytest.raises(rp.RunnerInputError, match="values=1.5 is a number, but .* a list"):
        rp.validate(e, {"values": 1.5})


def test_runner_parameters_of_full_and_quick_runs():
    e = next(x for x in MANIFEST if x.name == "08_etch_rate_tuning")
    assert rp.run_parameters(e) == {"figures_dir": "figures", "tables_dir": "paper_tables"}
    assert rp.run_parameters(e, quick=True)["n_rates"] == e.quick["n_rates"]
    assert rp.run_parameters(e, quick=True, user={"n_rates": 5})["n_rates"] == 5
    assert "n_rates" not in rp.run_parameters(e, user={"pad_nm_s": 0.25})


def test_quick_override_must_exist_in_the_notebook(tiny_notebook, tmp_path, no_execution):
    e = echo_entry(tiny_notebook, quick={"no_such": 1})
    with pytest.raises(rp.RunnerInputError, match=r"quick override.*no_such"):
        rp.reproduce(quick=True, manifest=[e], out=tmp_path / "out")


def test_p_must_exist_in_every_selected_notebook(tiny_notebook, tmp_path, no_execution):
    a = echo_entry(tiny_notebook, "a")
    b = tiny_notebook("b", "other = 1\n", "print(other)")
    with pytest.raises(rp.RunnerInputError, match=r"-p label: not a parameter of .*\['b'\]"):
        rp.reproduce(manifest=[a, b], out=tmp_path / "out", parameters={"label": "x"})


# ----------------------------------------------------------------------------- -p reaches it


def test_full_run_uses_the_edited_parameters_cell(tiny_notebook, tmp_path):
    # The README scenario: a user edits the parameters cell and runs the notebook.
    e = echo_entry(tiny_notebook, params=ECHO_PARAMS.replace("default label", "edited by me"))
    out = tmp_path / "out"
    (r,) = rp.reproduce(manifest=[e], out=out, stream=open(os.devnull, "w"))
    assert read_echo(out) == {"label": "edited by me", "n": 1, "values": [1.0, 2.0]}
    meta = executed_nb(out, "echo")["metadata"]["papermill"]
    assert meta["parameters"] == rp.RUNNER_VALUES  # nothing else injected
    assert r.parameters == rp.RUNNER_VALUES


def test_p_reaches_the_notebook(tiny_notebook, tmp_path):
    e = echo_entry(tiny_notebook)
    out = tmp_path / "out"
    user = rp.parse_assignments(["label=from the command line", "n=3", "values=[0.5]"])
    rp.reproduce(manifest=[e], out=out, parameters=user, stream=open(os.devnull, "w"))
    assert read_echo(out) == {"label": "from the command line", "n": 3, "values": [0.5]}
    nb = executed_nb(out, "echo")
    injected = next(c for c in nb["cells"] if c["id"] == "injected-parameters")
    assert 'label = "from the command line"' in "".join(injected["source"])
    log = json.loads((out / rp.RUN_LOG).read_text())["notebooks"]["echo"]
    assert log["parameters"]["n"] == 3 and log["mode"] == "full"


@pytest.mark.notebooks
def test_cli_p_reaches_a_real_notebook(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["reproduce", "--quick", "--only", "02_removal_function", "--out", str(out)]
    assert cli.main([*argv, "-p", "grid_step_mm=4.0", "-p", "phi1_mm=12"]) == 0
    nb = executed_nb(out, "02_removal_function", quick=True)
    params = nb["metadata"]["papermill"]["parameters"]
    assert params["grid_step_mm"] == 4.0 and params["phi1_mm"] == 12
    printed = "".join(
        "".join(o.get("text", ""))
        for c in nb["cells"]
        if c["cell_type"] == "code"
        for o in c.get("outputs", [])
    )
    # The notebook prints the peak and its closed form phi1*phi2/phi0^2 = 12*36/36^2.
    assert "(expected phi1*phi2/phi0^2 = 0.3333)" in printed
    assert (out / "figures" / "fig02_removal_function.png").stat().st_size > 0


def test_quick_without_out_writes_to_build_quick(monkeypatch, tmp_path):
    assert rp.QUICK_OUT == REPO_ROOT / "build" / "quick"
    seen = []

    def fake_run(e, out_root, **kw):
        seen.append(Path(out_root))
        return rp.RunResult(e.name, 0.0, [], out_root / "x.ipynb")

    monkeypatch.setattr(rp, "QUICK_OUT", tmp_path / "quick")
    monkeypatch.setattr(rp, "run_notebook", fake_run)
    assert cli.main(["reproduce", "--quick", "--only", "01_ibf_schematic"]) == 0
    assert seen == [tmp_path / "quick"]


# ----------------------------------------------------------------------------- stable bytes


def test_executed_notebooks_are_byte_stable(tiny_notebook, tmp_path):
    e = echo_entry(tiny_notebook)
    devnull = open(os.devnull, "w")
    rp.reproduce(manifest=[e], out=tmp_path / "one", stream=devnull)
    rp.reproduce(manifest=[e], out=tmp_path / "two" / "deeper", stream=devnull)
    a = rp.executed_path(e, tmp_path / "one").read_bytes()
    b = rp.executed_path(e, tmp_path / "two" / "deeper").read_bytes()
    assert a == b
    text = a.decode()
    assert str(tmp_path) not in text and "ipykernel_" not in text
    assert "ipykernel/" in text  # the warning's cell file name, without the PID
    nb = json.loads(text)
    assert [c["id"] for c in nb["cells"]] == ["parameters", "injected-parameters", "c1"]
    assert nb["metadata"]["papermill"]["input_path"] == "echo.ipynb"
    assert nb["metadata"]["papermill"]["output_path"] == "build/notebooks/echo.ipynb"
    assert "start_time" not in nb["metadata"]["papermill"]
    assert "paper_tables/echo.json" in text  # the printed path, relative to the root
    log_a = (tmp_path / "one" / rp.RUN_LOG).read_bytes()
    assert log_a == (tmp_path / "two" / "deeper" / rp.RUN_LOG).read_bytes()


def test_normalise_makes_missing_and_repeated_ids_deterministic(tmp_path):
    import nbformat

    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell("1"), nbformat.v4.new_code_cell("2")]
    nb.cells[1]["id"] = nb.cells[0]["id"]
    rp.normalise_executed(
        nb, source=tmp_path / "x.ipynb", executed=tmp_path / "y", out_root=tmp_path
    )
    assert [c["id"] for c in nb.cells][1] == "cell-1"


def test_normalise_drops_progress_bars_and_keeps_the_rest(tmp_path):
    import nbformat

    def executed(rate: str, updates: int):
        nb = nbformat.v4.new_notebook()
        cell = nbformat.v4.new_code_cell("run()")
        cell["id"] = "c1"
        bars = [
            nbformat.v4.new_output(
                "stream", name="stderr", text=f"\rcase 1: {k}/3 [00:0{k}<00:00, {rate}it/s]"
            )
            for k in range(updates)
        ]
        cell.outputs = [
            *bars,
            nbformat.v4.new_output(
                "stream", name="stderr", text="\rdone 3/3 [00:02]\nwarning: x\n"
            ),
            nbformat.v4.new_output("stream", name="stdout", text="\rkept on stdout\n"),
        ]
        nb.cells = [cell]
        return rp.normalise_executed(
            nb, source=tmp_path / "x.ipynb", executed=tmp_path / "y", out_root=tmp_path
        )

    fast, slow = executed("36.41", 1), executed("19.42", 3)
    assert nbformat.writes(fast) == nbformat.writes(slow)
    assert [o["text"] for o in fast.cells[0].outputs] == ["\nwarning: x\n", "\rkept on stdout\n"]


def test_normalise_fixes_the_order_of_a_cells_two_streams(tmp_path):
    """The kernel flushes stdout and stderr apart: the same cell's outputs come in either
    order, and one stream's text in one or more pieces."""
    import nbformat

    def executed(*streams, display=False):
        nb = nbformat.v4.new_notebook()
        cell = nbformat.v4.new_code_cell("run()")
        cell["id"] = "c1"
        cell.outputs = [nbformat.v4.new_output("stream", name=n, text=t) for n, t in streams]
        if display:  # a figure ends a run of streams: what follows stays after it
            cell.outputs.append(nbformat.v4.new_output("display_data", data={"text/plain": "f"}))
            cell.outputs.append(nbformat.v4.new_output("stream", name="stdout", text="after\n"))
        nb.cells = [cell]
        return rp.normalise_executed(
            nb, source=tmp_path / "x.ipynb", executed=tmp_path / "y", out_root=tmp_path
        )

    a = executed(("stdout", "a\n"), ("stderr", "w\n"), ("stdout", "b\n"), display=True)
    b = executed(("stderr", "w\n"), ("stdout", "a\nb\n"), display=True)
    assert nbformat.writes(a) == nbformat.writes(b)
    outs = a.cells[0].outputs
    assert [(o.get("name"), o.get("text")) for o in outs] == [
        ("stderr", "w\n"),
        ("stdout", "a\nb\n"),
        (None, None),
        ("stdout", "after\n"),
    ]


# ----------------------------------------------------------------------------- failures


def test_failed_notebook_keeps_the_last_good_run(tiny_notebook, tmp_path):
    devnull = open(os.devnull, "w")
    e = echo_entry(tiny_notebook)
    out = tmp_path / "out"
    rp.reproduce(manifest=[e], out=out, stream=devnull)
    good = rp.executed_path(e, out).read_bytes()
    e = tiny_notebook(
        "echo", ECHO_PARAMS, ECHO, "raise ValueError('planted failure')", outputs=e.outputs
    )
    with pytest.raises(rp.ReproduceError) as err:
        rp.reproduce(manifest=[e], out=out, stream=devnull)
    msg = str(err.value)
    assert "failed in cell 3" in msg and "ValueError: planted failure" in msg
    assert "echo.failed.ipynb" in msg and "paper_tables/echo.json" in msg  # what was kept
    assert rp.executed_path(e, out).read_bytes() == good
    failed = json.loads((out / rp.EXECUTED_DIR / "echo.failed.ipynb").read_text())
    assert failed["metadata"]["papermill"]["exception"] is True
    leftovers = [p.name for p in (out / rp.EXECUTED_DIR).iterdir() if p.name.startswith(".")]
    assert leftovers == []


def test_dead_kernel_is_one_line_and_exit_1(tiny_notebook, tmp_path, monkeypatch, capfd):
    e = tiny_notebook("dies", "", "import os, signal\nos.kill(os.getpid(), signal.SIGKILL)")
    monkeypatch.setattr(rp, "MANIFEST", (e,))
    assert cli.main(["reproduce", "--out", str(tmp_path / "out")]) == cli.EXIT_FAILED
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and "its kernel died" in err and "dies" in err
    assert "Traceback" not in err and "Kernel died while" not in err  # kernel log, not here
    assert (tmp_path / "out" / rp.EXECUTED_DIR / "dies.log").exists()


def test_cell_timeout(tiny_notebook, tmp_path, capfd):
    e = tiny_notebook("sleeps", "", "import time\ntime.sleep(60)")
    t0 = time.monotonic()
    with pytest.raises(rp.ReproduceError, match="longer than --cell-timeout 1 s"):
        rp.reproduce(manifest=[e], out=tmp_path, cell_timeout_s=1, stream=open(os.devnull, "w"))
    assert time.monotonic() - t0 < 40
    assert "Traceback" not in capfd.readouterr().err


def test_default_cell_timeout_scales_with_the_notebooks_expected_time():
    """A long notebook's cells get HUNG_FACTOR x its expected time; a user's value is kept."""
    by_name = {e.name: e for e in rp.MANIFEST}
    ensemble = by_name["10_robustness"]
    assert rp.cell_timeout_for(ensemble) == rp.HUNG_FACTOR * 60.0 * ensemble.est_minutes
    # the ensemble cell on a host 3.6x slower than the estimate, in a slow hour (1.5x)
    assert rp.cell_timeout_for(ensemble) > 3.6 * 1.5 * 60.0 * ensemble.est_minutes
    assert rp.cell_timeout_for(by_name["02_removal_function"]) == rp.DEFAULT_CELL_TIMEOUT_S
    assert rp.cell_timeout_for(ensemble, 5) == 5.0  # what the user set, even if shorter
    with pytest.raises(rp.RunnerInputError, match="-1.*positive"):
        rp.cell_timeout_for(ensemble, -1)


def test_default_cell_timeout_message_says_how_to_allow_more(tiny_notebook, tmp_path, monkeypatch):
    e = dataclasses.replace(
        tiny_notebook("sleeps", "", "import time\ntime.sleep(60)"), est_minutes=0.05
    )
    monkeypatch.setattr(rp, "DEFAULT_CELL_TIMEOUT_S", 1.0)
    monkeypatch.setattr(rp, "HUNG_FACTOR", 1.0)  # 3 s for this notebook
    t0 = time.monotonic()
    with pytest.raises(rp.ReproduceError, match=r"default timeout 3 s .*--cell-timeout S"):
        rp.reproduce(manifest=[e], out=tmp_path, stream=open(os.devnull, "w"))
    assert 2.5 < time.monotonic() - t0 < 40


def test_output_netcdf_is_checked_after_the_run(tiny_notebook, tmp_path):
    e = tiny_notebook(
        "badnc",
        "",
        "from pathlib import Path\n(Path(tables_dir) / 'grid.nc').write_bytes(b'CDF\\x01junk')",
        outputs=("paper_tables/grid.nc",),
    )
    with pytest.raises(rp.ReproduceError, match="wrote .*grid.nc is not a readable netCDF"):
        rp.reproduce(manifest=[e], out=tmp_path, stream=open(os.devnull, "w"))


def test_ctrl_c_with_a_fake(tiny_notebook, tmp_path, monkeypatch, capsys):
    import papermill

    e = echo_entry(tiny_notebook)
    out = tmp_path / "out"

    def interrupted(inp, outp, **kw):
        (out / "paper_tables" / "echo.json").write_text("{}")  # written before the Ctrl-C
        Path(outp).write_text(Path(inp).read_text())  # papermill's working copy
        raise KeyboardInterrupt

    monkeypatch.setattr(papermill, "execute_notebook", interrupted)
    with pytest.raises(rp.RunInterrupted) as err:
        rp.reproduce(manifest=[e], out=out, stream=open(os.devnull, "w"))
    msg = str(err.value)
    assert "'echo'" in msg and "kept: paper_tables/echo.json" in msg
    assert "echo.failed.ipynb" in msg
    monkeypatch.setattr(rp, "MANIFEST", (e,))
    assert cli.main(["reproduce", "--out", str(out)]) == cli.EXIT_INTERRUPTED
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "interrupted (Ctrl-C)" in err and "'echo'" in err


def test_ctrl_c_during_the_checks(monkeypatch, capsys):
    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(rp, "preflight", interrupted)
    assert cli.main(["reproduce", "--only", "01_ibf_schematic"]) == cli.EXIT_INTERRUPTED
    assert "before any notebook ran" in capsys.readouterr().err


@pytest.mark.slow
def test_real_sigint_stops_the_run_and_the_kernel(tiny_notebook, tmp_path):
    e = tiny_notebook(
        "long",
        "",
        "import os, time\nfrom pathlib import Path\n"
        "Path(tables_dir, 'first.txt').write_text(str(os.getpid()))\ntime.sleep(120)",
        outputs=("paper_tables/first.txt", "paper_tables/never.txt"),
    )
    out = tmp_path / "out"
    proc = _drive(tmp_path, [e], ["reproduce", "--out", str(out)])
    first = out / "paper_tables" / "first.txt"
    for _ in range(600):
        if first.exists() and first.read_text():
            break
        time.sleep(0.1)
    else:
        proc.kill()
        pytest.fail("the notebook never started")
    kernel_pid = int(first.read_text())
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.count("\n") == 1 and "'long'" in err and "kept: paper_tables/first.txt" in err
    assert "Traceback" not in err
    _gone(kernel_pid, "the kernel outlived the interrupted runner")  # it goes with the runner


def _gone(pid: int, failure: str) -> None:
    """Wait up to 10 s for process ``pid`` to end; else kill it (a kernel this test started)."""
    for _ in range(100):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.1)
    os.kill(pid, signal.SIGKILL)
    pytest.fail(failure)


def _drive(tmp_path: Path, entries, argv: list[str]) -> subprocess.Popen:
    """Run ``cli.main(argv)`` on ``entries`` in a fresh process that takes SIGINT by default."""
    script = tmp_path / "drive.py"
    specs = ", ".join(f"manifest.NotebookEntry({e.name!r}, 'long', {e.outputs!r})" for e in entries)
    script.write_text(
        textwrap.dedent(
            f"""\
            import sys
            from pathlib import Path
            from vsibf.compendium import cli, manifest, reproduce
            manifest.NOTEBOOK_DIR = Path({str(entries[0].path.parent)!r})
            reproduce.MANIFEST = ({specs},)
            sys.exit(cli.main({argv!r}))
            """
        )
    )
    return subprocess.Popen(
        [sys.executable, str(script)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


# ----------------------------------------------------------------------------- side by side

STAMP = (
    "import time\nfrom pathlib import Path\nt0 = time.time()\ntime.sleep({sleep})\n"
    "_ = Path(tables_dir, '{name}.txt').write_text(f'{{t0}} {{time.time()}}')\n"
)


def _span(out: Path, name: str) -> tuple[float, float]:
    t0, t1 = (out / "paper_tables" / f"{name}.txt").read_text().split()
    return float(t0), float(t1)


def _three(make, *, fail_a: bool = False):
    # a and b are independent; c reads a's output, so it must wait for a.
    a = make(
        "a",
        "",
        STAMP.format(sleep=3, name="a") + ("raise ValueError('planted')" if fail_a else ""),
        outputs=("paper_tables/a.txt",),
    )
    b = make("b", "", STAMP.format(sleep=0, name="b"), outputs=("paper_tables/b.txt",))
    c = make(
        "c",
        "",
        STAMP.format(sleep=0, name="c"),
        outputs=("paper_tables/c.txt",),
        inputs=("paper_tables/a.txt",),
    )
    return a, b, c


def test_side_by_side_runs_a_reader_after_its_writer(tiny_notebook, tmp_path):
    entries = _three(tiny_notebook)
    devnull = open(os.devnull, "w")
    two = rp.reproduce(manifest=entries, out=tmp_path / "two", jobs=2, stream=devnull)
    assert [r.name for r in two] == ["a", "b", "c"]  # manifest order, whatever finished first
    a, b, c = (_span(tmp_path / "two", n) for n in "abc")
    assert b[0] < a[1]  # b ran while a slept: two at once
    assert c[0] >= a[1]  # c started only after a had written what it reads
    log = rp.read_run_log(tmp_path / "two")["notebooks"]
    assert sorted(log) == ["a", "b", "c"]
    # One by one gives the same executed notebooks, byte for byte.
    rp.reproduce(manifest=entries, out=tmp_path / "one", jobs=1, stream=devnull)
    for e in entries:
        assert (
            rp.executed_path(e, tmp_path / "one").read_bytes()
            == rp.executed_path(e, tmp_path / "two").read_bytes()
        )


def test_side_by_side_failure_lets_the_others_finish(tiny_notebook, tmp_path):
    entries = _three(tiny_notebook, fail_a=True)
    with pytest.raises(rp.ReproduceError) as err:
        rp.reproduce(manifest=entries, out=tmp_path, jobs=2, stream=open(os.devnull, "w"))
    msg = str(err.value)
    assert "notebook 'a' failed" in msg and "ValueError: planted" in msg
    assert "notebooks completed: b (their outputs are kept); not started: c" in msg
    assert (tmp_path / "paper_tables" / "a.txt").exists()  # written before the failure
    assert (tmp_path / "paper_tables" / "b.txt").exists()
    assert not (tmp_path / "paper_tables" / "c.txt").exists()


def test_pool_notebooks_run_alone_in_a_full_run(tiny_notebook, tmp_path):
    import dataclasses

    p, q = (
        dataclasses.replace(
            tiny_notebook(n, "", STAMP.format(sleep=2, name=n), outputs=(f"paper_tables/{n}.txt",)),
            pool=True,
        )
        for n in "pq"
    )
    s = tiny_notebook("s", "", STAMP.format(sleep=0, name="s"), outputs=("paper_tables/s.txt",))
    devnull = open(os.devnull, "w")
    rp.reproduce(manifest=[p, q, s], out=tmp_path / "full", jobs=2, stream=devnull)
    spans = sorted(_span(tmp_path / "full", n) for n in "pqs")
    assert all(later[0] >= earlier[1] for earlier, later in zip(spans, spans[1:]))  # one by one
    # A quick run is small: the same notebooks pair up.
    rp.reproduce(manifest=[p, q, s], out=tmp_path / "quick", quick=True, jobs=2, stream=devnull)
    (p0, p1), (q0, q1) = (_span(tmp_path / "quick", n) for n in "pq")
    assert q0 < p1 and p0 < q1


def test_side_by_side_inputs_in_a_loop_are_refused_not_skipped(
    tiny_notebook, tmp_path, monkeypatch
):
    # u reads v's output and v reads u's: neither can start; the run must say so, not
    # return as if all had run.
    u = tiny_notebook("u", "", "", outputs=("paper_tables/u.txt",), inputs=("paper_tables/v.txt",))
    v = tiny_notebook("v", "", "", outputs=("paper_tables/v.txt",), inputs=("paper_tables/u.txt",))
    monkeypatch.setattr(rp, "preflight", lambda *a, **k: None)  # it would refuse u first
    with pytest.raises(rp.ReproduceError, match=r"\['u', 'v'\] could not start"):
        rp.reproduce(manifest=[u, v], out=tmp_path, jobs=2, stream=open(os.devnull, "w"))


def _two_running(make, tmp_path: Path, names: str) -> tuple[subprocess.Popen, Path, list[int]]:
    """Two long notebooks started side by side by a runner in its own process: the runner,
    the output root and the two kernels' PIDs, once both notebooks are running."""
    long = (
        "import os, time\nfrom pathlib import Path\n"
        "Path(tables_dir, '{n}.pid').write_text(str(os.getpid()))\ntime.sleep(120)"
    )
    entries = [make(n, "", long.format(n=n), outputs=(f"paper_tables/{n}.pid",)) for n in names]
    out = tmp_path / "out"
    proc = _drive(tmp_path, entries, ["reproduce", "--out", str(out), "--jobs", "2"])
    pids = [out / "paper_tables" / f"{n}.pid" for n in names]
    for _ in range(900):
        if all(p.exists() and p.read_text() for p in pids):
            break
        time.sleep(0.1)
    else:
        proc.kill()
        pytest.fail("the notebooks never both started")
    return proc, out, [int(p.read_text()) for p in pids]


@pytest.mark.slow
def test_a_killed_runner_takes_its_notebooks_with_it(tiny_notebook, tmp_path):
    proc, out, kernels = _two_running(tiny_notebook, tmp_path, "vw")
    proc.kill()  # SIGKILL: no handler runs in the runner
    proc.communicate(timeout=30)
    for pid in kernels:
        _gone(pid, "a kernel outlived its killed runner")
    for n in "vw":  # each child stopped as on Ctrl-C: the partial notebook kept
        assert (out / rp.EXECUTED_DIR / f"{n}.failed.ipynb").exists()


def _sends_a_large_outcome(job, conn):
    conn.send(("ok", "x" * 1_000_000))  # far more than a pipe holds: blocks until read
    conn.close()


@pytest.mark.deadline(20)
def test_a_child_with_a_large_outcome_is_read_while_it_ends(monkeypatch, deadline):
    from types import SimpleNamespace

    monkeypatch.setattr(rp, "_child", _sends_a_large_outcome)  # forked: the child runs it
    child = rp._Child(rp._context(), {"e": SimpleNamespace(name="big")}, 1)
    assert child.result() == ("ok", "x" * 1_000_000)
    assert child.proc.exitcode == 0


@pytest.mark.parametrize("jobs", [0, -1, 1.5, True, "2"])
def test_jobs_must_be_a_whole_number_at_least_one(jobs, tmp_path):
    with pytest.raises(rp.RunnerInputError, match=f"jobs={jobs!r}: must be a whole number"):
        rp.reproduce(only=["02"], out=tmp_path, jobs=jobs)
    assert not (tmp_path / "figures").exists()  # refused before anything ran


@pytest.mark.parametrize("text", ["0", "-2", "two"])
def test_cli_jobs_must_be_at_least_one(text, capsys):
    assert cli.main(["reproduce", "--jobs", text]) == cli.EXIT_USAGE
    assert f"{text!r}: must be a whole number >= 1" in capsys.readouterr().err


@pytest.mark.slow
def test_real_sigint_stops_notebooks_running_side_by_side(tiny_notebook, tmp_path):
    proc, _, kernels = _two_running(tiny_notebook, tmp_path, "xy")
    proc.send_signal(signal.SIGINT)  # the runner only: it passes the interrupt on
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "interrupted" in err and "'x'" in err and "'y'" in err
    for pid in kernels:  # each kernel goes with its notebook
        _gone(pid, "a kernel outlived the interrupted runner")


# ----------------------------------------------------------------------------- input files


def _grid(path: Path) -> Path:
    ds = xr.Dataset(
        {"desired_nm": (("x1", "x2"), np.arange(12.0).reshape(3, 4))},
        coords={"x1": ("x1", [0.0, 1.0, 2.0], {"units": "mm"}), "x2": np.arange(4.0)},
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    ds.to_netcdf(path, engine="scipy")
    return path


PRODUCER = NotebookEntry("07_maker", "makes", ("paper_tables/maps.nc",))
CONSUMER = NotebookEntry("08_user", "reads", ("figures/x.png",), inputs=("paper_tables/maps.nc",))


def _log(out: Path, mode: str, sha: str) -> None:
    (out / rp.RUN_LOG).parent.mkdir(parents=True, exist_ok=True)
    (out / rp.RUN_LOG).write_text(
        json.dumps(
            {"notebooks": {"07_maker": {"mode": mode, "outputs": {"paper_tables/maps.nc": sha}}}}
        )
    )


def test_input_netcdf_good(tmp_path):
    path = _grid(tmp_path / "paper_tables" / "maps.nc")
    rp.check_inputs(CONSUMER, tmp_path, quick=False, manifest=[PRODUCER, CONSUMER])
    _log(tmp_path, "full", rp.sha256(path))
    rp.check_inputs(CONSUMER, tmp_path, quick=False, manifest=[PRODUCER, CONSUMER])


@pytest.mark.parametrize(
    "damage, match",
    [
        ("missing", "does not exist .*run 07_maker first"),
        ("empty", "is empty"),
        ("truncated", "is not a readable netCDF"),
        ("not netcdf", "is not a readable netCDF"),
        ("stale", "changed after 07_maker wrote it"),
        ("quick product", "a quick run of 07_maker wrote"),
    ],
)
def test_input_netcdf_damage_is_found_before_running(tmp_path, damage, match):
    path = _grid(tmp_path / "paper_tables" / "maps.nc")
    good = path.read_bytes()
    if damage == "missing":
        path.unlink()
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "truncated":
        path.write_bytes(good[: len(good) - 40])
    elif damage == "not netcdf":
        path.write_text("desired_nm\n1,2,3\n")
    elif damage == "stale":
        _log(tmp_path, "full", "0" * 64)
    elif damage == "quick product":
        _log(tmp_path, "quick", rp.sha256(path))
    with pytest.raises(rp.RunnerInputError, match=match):
        rp.check_inputs(CONSUMER, tmp_path, quick=False, manifest=[PRODUCER, CONSUMER])


def test_truncated_maps_case1_stops_notebook_08_before_it_runs(tmp_path, no_execution):
    good = (REPO_ROOT / "paper_tables" / "maps_case1.nc").read_bytes()
    (tmp_path / "paper_tables").mkdir()
    (tmp_path / "paper_tables" / "maps_case1.nc").write_bytes(good[: len(good) // 2])
    with pytest.raises(rp.RunnerInputError, match=r"08_etch_rate_tuning.*maps_case1.nc is not"):
        rp.reproduce(only=["08_etch_rate_tuning"], out=tmp_path)


def test_input_written_earlier_in_the_same_run_is_not_required_up_front(tmp_path, no_execution):
    # 07 writes maps_case1.nc for 08: selecting both must not fail on the missing file.
    entries = rp.select(["07_figuring_2d", "08_etch_rate_tuning"])
    rp.preflight(entries, tmp_path)
    with pytest.raises(rp.RunnerInputError, match="run 07_figuring_2d first"):
        rp.preflight(rp.select(["08_etch_rate_tuning"]), tmp_path)


def test_side_by_side_compiles_numba_once_first_and_goes_on_if_that_fails(
    tiny_notebook, tmp_path, monkeypatch
):
    # Notebooks that start together must find numba's cache compiled (compiled.py).
    order = []
    real_parallel = rp._run_parallel

    def parallel(*args, **kw):
        order.append("notebooks")
        return real_parallel(*args, **kw)

    monkeypatch.setattr(rp._compiled, "warm_in_subprocess", lambda: order.append("warm"))
    monkeypatch.setattr(rp, "_run_parallel", parallel)
    entries = _three(tiny_notebook)
    log = io.StringIO()
    rp.reproduce(manifest=entries, out=tmp_path / "two", jobs=2, stream=log)
    assert order == ["warm", "notebooks"]
    assert "numba kernels compiled or loaded from the cache" in log.getvalue()
    # One by one nothing starts together: no warm-up.
    rp.reproduce(manifest=entries, out=tmp_path / "one", jobs=1, stream=io.StringIO())
    assert order == ["warm", "notebooks"]

    def broken():
        raise RuntimeError("compiling the numba kernels failed (exit code 1):\nplanted")

    monkeypatch.setattr(rp._compiled, "warm_in_subprocess", broken)
    log = io.StringIO()
    results = rp.reproduce(manifest=entries, out=tmp_path / "again", jobs=2, stream=log)
    assert [r.name for r in results] == ["a", "b", "c"]
    assert "warning: compiling the numba kernels failed" in log.getvalue()
    assert "planted; running the notebooks anyway" in log.getvalue()
