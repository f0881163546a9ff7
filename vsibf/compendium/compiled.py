"""Compile numba's cached kernels once, in one process, before processes run side by side.

numba's on-disk cache (``cache=True``, beside each module in ``__pycache__``) is not safe
for processes that compile the same functions at the same time: two processes compiling
the ``@guvectorize`` kernels together can leave cache files that do not match each other,
and every process that loads them afterwards crashes with a segmentation fault (numba
issue #10128, open; seen here with the pinned numba 0.68.1), and two processes compiling
new signatures of one function can swap their cache entries.  A fresh clone has no cache,
and ``make test`` (two pytest workers) and ``make reproduce`` (two notebooks at a time)
start processes that import the kernels at the same moment: a fresh-clone CI run crashed
this way.

:func:`vsibf.line.warmup.warm_compiled_kernels` imports the modules that compile at import
(the ufuncs and gufuncs of :mod:`vsibf.core.motion`) and solves a small line, which compiles
the lazily compiled kernels with the argument types the pipeline uses;
:func:`warm_in_subprocess` runs it in a child process (the runner imports no numba).  The
runner and the test suite call it before they start processes side by side: 25 s with an
empty cache, 2 s with a full one, here (15 s and 3 s before the compiled lm solver).
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Mapping

#: What the child runs (the runner itself imports no numerical code).
_CHILD = "from vsibf.line import warm_compiled_kernels; warm_compiled_kernels()"


#: The numba cache folders (``NUMBA_CACHE_DIR``, None: beside the modules) this process has
#: filled with its own environment: a cache once complete stays so, and the runner may be
#: called many times in one process.
_WARMED: set[str | None] = set()


def warm_in_subprocess(env: Mapping[str, str] | None = None, timeout_s: float = 600.0) -> None:
    """Run :func:`vsibf.line.warmup.warm_compiled_kernels` in a child (``sys.executable``).

    With the default ``env``, once per numba cache folder and process: a later call returns
    at once.  A given ``env`` always runs.

    Parameters
    ----------
    env : mapping, optional
        The child's environment (default ``os.environ``: the caller's pins apply).
    timeout_s : float
        Longest wait, s (an empty cache took 25 s here).

    Raises
    ------
    RuntimeError
        The child failed, could not start or took longer than ``timeout_s``; the message
        ends with its stderr.
    """
    own = env is None
    env = dict(os.environ if own else env)
    cache_dir = env.get("NUMBA_CACHE_DIR")
    if own and cache_dir in _WARMED:
        return
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _CHILD],
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout_s,
        )
    except (OSError, subprocess.SubprocessError) as exc:
        raise RuntimeError(f"compiling the numba kernels failed: {exc}") from exc
    if proc.returncode != 0:
        tail = "\n".join(proc.stderr.strip().splitlines()[-15:])
        raise RuntimeError(
            f"compiling the numba kernels failed (exit code {proc.returncode}):\n{tail}"
        )
    if own:
        _WARMED.add(cache_dir)


__all__ = ["warm_in_subprocess"]
