"""The numba warm-up (vsibf.compendium.compiled) compiles every cached kernel the pipeline calls.

Processes that start together (pytest-xdist workers, notebooks side by side) must find the
cache complete, or they compile into it together and can corrupt it (numba issue #10128).
"""

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

from vsibf.compendium.compiled import warm_in_subprocess

PKG = Path(__file__).resolve().parents[1] / "vsibf"
NUMBA_DECORATORS = {"njit", "jit", "vectorize", "guvectorize"}

#: A small case end to end (programming, line jobs, prediction), in a new process.
CASE = """
import warnings
warnings.simplefilter("ignore")
from vsibf.judge import ensemble as en
from vsibf.pipeline import InlineExecutor, paper_cases
from vsibf.pipeline import case as f2
z = en.ensemble_surface(3, 16.0, n_cells=32, length_mm=96.0)
settings = f2.FiguringSettings(centre_size_mm=72.0, max_iter=2)
f2.run_cases(z, paper_cases(15.0)[1:2], settings, executor=InlineExecutor(), progress=False)
"""


def _cached_kernels() -> set[str]:
    """``module.function`` of every function in vsibf under a numba decorator."""
    names = set()
    for path in PKG.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef):
                for dec in node.decorator_list:
                    target = dec.func if isinstance(dec, ast.Call) else dec
                    if isinstance(target, ast.Attribute) and target.attr in NUMBA_DECORATORS:
                        names.add(f"{path.stem}.{node.name}")
    return names


@pytest.mark.slow
def test_warm_up_leaves_nothing_for_a_case_to_compile(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    warm_in_subprocess(env)
    found = {p.name.removeprefix("guf-").split("-")[0] for p in (tmp_path / "numba").rglob("*.nbi")}
    expected = _cached_kernels()
    assert len(expected) >= 15  # the scan found the kernels
    assert expected <= found, f"not compiled by the warm-up: {sorted(expected - found)}"
    # A case in a new process loads everything from the cache and saves nothing.
    proc = subprocess.run(
        [sys.executable, "-c", CASE],
        env={**env, "NUMBA_DEBUG_CACHE": "1"},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "[cache] index loaded" in proc.stdout
    saved = [ln for ln in proc.stdout.splitlines() if "saved to" in ln]
    assert saved == [], saved


def test_a_failed_warm_up_says_why(tmp_path):
    env = {**os.environ, "PYTHONHOME": str(tmp_path / "nothing")}  # the child cannot start
    with pytest.raises(RuntimeError, match=r"compiling the numba kernels failed \(exit code 1\)"):
        warm_in_subprocess(env)


def test_the_default_environment_is_warmed_once_per_process(monkeypatch):
    from vsibf.compendium import compiled

    calls = []

    def run(*args, **kw):
        calls.append(kw["env"].get("NUMBA_CACHE_DIR"))
        return subprocess.CompletedProcess(args, 0, "", "")

    monkeypatch.setattr(compiled, "_WARMED", set())
    monkeypatch.setattr(compiled.subprocess, "run", run)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    compiled.warm_in_subprocess()
    compiled.warm_in_subprocess()  # the cache is complete: nothing to run
    compiled.warm_in_subprocess({"NUMBA_CACHE_DIR": "elsewhere"})  # a given env always runs
    monkeypatch.setenv("NUMBA_CACHE_DIR", "other")
    compiled.warm_in_subprocess()  # another folder
    assert calls == [None, "elsewhere", "other"]
