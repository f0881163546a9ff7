"""What makes floating point differ between x86-64 machines, pinned in one place.

The runner (:mod:`vsibf.compendium.reproduce`), ``python -m vsibf`` and the test suite
(``tests/conftest.py``) call :func:`pin_environment` before numpy is imported in the
processes they start (kernels, pool workers and test processes inherit ``os.environ``):

- ``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS``, ``MKL_NUM_THREADS`` = 1: a BLAS
  reduction split over threads sums in another order; line jobs and ensemble members get
  their parallelism from a process pool instead;
- ``OPENBLAS_CORETYPE`` = ``Haswell`` (only on a CPU with AVX2 and FMA, which Haswell's
  kernels need): numpy's and scipy's OpenBLAS (DYNAMIC_ARCH builds) otherwise choose
  SkylakeX kernels on an AVX-512 CPU and Haswell or Zen kernels elsewhere;
- ``NPY_DISABLE_CPU_FEATURES`` = the AVX-512 groups of numpy's runtime dispatch
  (``X86_V4 AVX512_ICL AVX512_SPR``): numpy's AVX-512 loops (exp, log, sums) round
  differently from its AVX2 (``X86_V3``) loops.

A value the user (or the machine) already set is kept and reported, never overridden:
some machines set ``OPENBLAS_CORETYPE`` because older OpenBLAS builds fail on their CPU.
:func:`platform_record` reports what a kernel started with these settings really uses.

This module imports nothing from numpy or vsibf at import time (it must run first).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from collections.abc import MutableMapping

#: Thread counts pinned to 1 (the pools give the parallelism).
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: OpenBLAS kernel family: Haswell kernels run on every x86-64 CPU with AVX2 and FMA.
OPENBLAS_CORETYPE = "Haswell"
#: numpy's AVX-512 dispatch groups (numpy >= 2.4 names; unknown names are ignored by numpy).
NPY_DISABLED = "X86_V4 AVX512_ICL AVX512_SPR"


def _cpu_flags() -> set[str]:
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def pinned_values(machine: str | None = None, flags: set[str] | None = None) -> dict[str, str]:
    """The environment variables to pin on this machine (name -> value).

    Parameters
    ----------
    machine : str, optional
        ``platform.machine()`` (default: this machine's).
    flags : set of str, optional
        The CPU's flags (default: read from ``/proc/cpuinfo``).
    """
    machine = platform.machine() if machine is None else machine
    values = dict.fromkeys(THREAD_VARIABLES, "1")
    if machine.lower() in ("x86_64", "amd64"):
        flags = _cpu_flags() if flags is None else flags
        if {"avx2", "fma"} <= flags:
            values["OPENBLAS_CORETYPE"] = OPENBLAS_CORETYPE
        values["NPY_DISABLE_CPU_FEATURES"] = NPY_DISABLED
    return values


def pin_environment(environ: MutableMapping[str, str] | None = None) -> dict[str, str]:
    """Set the pins in ``environ`` (default ``os.environ``) where they are not set yet.

    Returns
    -------
    dict
        Every pinned variable and the value now in force (the user's where they set one).
    """
    env = os.environ if environ is None else environ
    for name, value in pinned_values().items():
        env.setdefault(name, value)
    return {name: env[name] for name in pinned_values()}


_PROBE = r"""
import json, platform, sys
import numpy, scipy, scipy.linalg, threadpoolctl
from numpy._core._multiarray_umath import __cpu_baseline__, __cpu_dispatch__, __cpu_features__
libs = threadpoolctl.threadpool_info()
print(json.dumps({
    "python": platform.python_version(),
    "machine": platform.machine(),
    "numpy": numpy.__version__,
    "scipy": scipy.__version__,
    "numpy_simd_baseline": list(__cpu_baseline__),
    "numpy_simd_dispatch_in_use": [f for f in __cpu_dispatch__ if __cpu_features__.get(f)],
    "blas": [
        {"library": l.get("prefix"), "api": l.get("internal_api"), "version": l.get("version"),
         "kernel": l.get("architecture"), "threads": l.get("num_threads")}
        # numpy and scipy each load an OpenBLAS of the same prefix: order by file name too
        for l in sorted(libs, key=lambda l: (str(l.get("prefix")), str(l.get("version")),
                                             str(l.get("filepath")).rsplit("/", 1)[-1]))
    ],
}, sort_keys=True))
"""


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def platform_record(python: str | None = None) -> dict:
    """What a pinned kernel uses: versions, SIMD dispatch, BLAS kernels and threads.

    Runs ``python`` (default: this interpreter) in a subprocess with the pinned
    environment, so the record is what a notebook kernel sees whatever this process
    imported before.  No host name, no time: the record is the same on machines of one
    class.
    """
    env = dict(os.environ)
    pins = pin_environment(env)
    out = subprocess.run(
        [python or sys.executable, "-c", _PROBE],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    record = json.loads(out.stdout)
    record["cpu"] = _cpu_model()
    record["pins"] = pins
    return record


def platform_markdown(record: dict) -> str:
    """The record as a short Markdown page (``paper_tables/PLATFORM.md``)."""
    lines = [
        "# Platform of the committed outputs",
        "",
        "Written by `python -m vsibf reproduce` (a full run into the repository). A run on a",
        "machine of the same class (same SIMD dispatch and BLAS kernels, same versions) gives",
        "byte-identical figures and tables; elsewhere `make verify` compares, number by",
        "number, within measured tolerances.",
        "",
        "| what | value |",
        "|---|---|",
        f"| CPU | {record['cpu']} ({record['machine']}) |",
        f"| Python | {record['python']} |",
        f"| numpy | {record['numpy']} |",
        f"| scipy | {record['scipy']} |",
        f"| numpy SIMD baseline | {' '.join(record['numpy_simd_baseline'])} |",
        f"| numpy SIMD dispatch in use | {' '.join(record['numpy_simd_dispatch_in_use'])} |",
    ]
    for lib in record["blas"]:
        lines.append(
            f"| BLAS `{lib['library']}` | {lib['api']} {lib['version']}, kernel "
            f"{lib['kernel']}, {lib['threads']} thread(s) |"
        )
    for name, value in sorted(record["pins"].items()):
        lines.append(f"| `{name}` | `{value}` |")
    return "\n".join(lines) + "\n"
