"""Pins of what makes floating point differ between machines, and the platform record."""

import json
import os
import socket

import threadpoolctl

from vsibf import platform_pins as P
from vsibf.compendium import reproduce as rp

AVX2 = {"avx2", "fma", "sse4_2"}


def test_pins_on_x86_with_and_without_avx2():
    v = P.pinned_values("x86_64", AVX2)
    assert v["OPENBLAS_CORETYPE"] == "Haswell"
    assert "X86_V4" in v["NPY_DISABLE_CPU_FEATURES"].split()
    assert all(v[n] == "1" for n in P.THREAD_VARIABLES)
    # Haswell kernels need AVX2 and FMA: never forced on a CPU without them.
    assert "OPENBLAS_CORETYPE" not in P.pinned_values("x86_64", {"sse4_2"})
    arm = P.pinned_values("aarch64", set())
    assert set(arm) == set(P.THREAD_VARIABLES)


def test_what_the_user_set_is_kept():
    env = {"OPENBLAS_CORETYPE": "Zen", "OMP_NUM_THREADS": "4"}
    got = P.pin_environment(env)
    assert env["OPENBLAS_CORETYPE"] == "Zen" and env["OMP_NUM_THREADS"] == "4"
    assert got["OPENBLAS_NUM_THREADS"] == "1" == env["OPENBLAS_NUM_THREADS"]


def test_the_test_process_itself_runs_pinned():
    """tests/conftest.py pins before numpy loads: one BLAS thread, the pinned kernel."""
    libs = [i for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]
    assert libs
    for lib in libs:
        if os.environ.get("OPENBLAS_NUM_THREADS") == "1":
            assert lib["num_threads"] == 1
        if lib["internal_api"] == "openblas" and os.environ.get("OPENBLAS_CORETYPE"):
            assert lib["architecture"].lower() == os.environ["OPENBLAS_CORETYPE"].lower()


def test_platform_record_and_page_hold_no_host_name():
    rec = P.platform_record()
    text = json.dumps(rec) + P.platform_markdown(rec)
    assert socket.gethostname() not in text
    assert rec["pins"]["OPENBLAS_NUM_THREADS"] == os.environ.get("OPENBLAS_NUM_THREADS", "1")
    assert all(lib["threads"] == 1 for lib in rec["blas"] if lib["api"] == "openblas")
    assert rec["numpy"] and rec["scipy"]


def test_platform_page_from_the_run_log(tmp_path):
    rec = P.platform_record()
    log = {"notebooks": {}}
    (tmp_path / "build").mkdir()
    (tmp_path / rp.RUN_LOG).write_text(json.dumps(log))
    assert rp.write_platform_page(tmp_path) is None  # no full run yet
    e = rp.MANIFEST[0]
    out = tmp_path / "figures" / "x.png"
    out.parent.mkdir()
    out.write_bytes(b"x")
    executed = tmp_path / "build" / "x.ipynb"
    executed.write_text("{}")
    rp._record_run(
        tmp_path, e, quick=False, params={}, executed=executed, outputs=[out], platform=rec
    )
    page = rp.write_platform_page(tmp_path)
    assert page == tmp_path / "paper_tables" / "PLATFORM.md"
    assert rec["numpy"] in page.read_text()
    first = page.read_bytes()
    rp.write_platform_page(tmp_path)
    assert page.read_bytes() == first  # no time, no host: byte-stable
