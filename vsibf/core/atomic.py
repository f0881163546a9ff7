"""Atomic file output: write to a temporary file in the same folder, then rename into place.

Every table, figure, netCDF and JSON file the package writes goes through
:func:`atomic_path`, so a crash or a kill mid-write never leaves a truncated file where a
good one was expected: either the old file or the complete new one is there.  The temporary
file lives in the destination folder (``os.replace`` is atomic only within one file
system) and keeps the destination's suffix, so libraries that pick a format from the
extension (matplotlib, xarray) still do.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import xarray as xr


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success it replaces ``path`` atomically.

    On an exception (including ``KeyboardInterrupt``) the temporary file is removed and
    ``path`` is left as it was.  The parent folder is created if missing.

    Nothing is written through a symbolic link: a file or link already at the temporary
    name (planted there, or left by a killed process with the same id) is removed before
    the caller writes, the temporary file must be a regular file when it is renamed, and
    the rename replaces a link at ``path`` itself, never the file it points at.  The
    temporary name is ``.STEM.tmpPID.SUFFIX`` (the runner cleans those of dead processes).

    Examples
    --------
    >>> with atomic_path("table.csv") as tmp:  # doctest: +SKIP
    ...     df.to_csv(tmp)
    """
    dest = Path(path)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.stem}.tmp{os.getpid()}{dest.suffix}")
    if tmp.is_symlink() or tmp.exists():
        tmp.unlink()
    try:
        yield tmp
        if tmp.is_symlink() or not tmp.is_file():
            raise OSError(f"{tmp} is not a regular file after writing; {dest} is left as it was")
        # Flush the data to disk before the rename, so the rename cannot outlive it.
        fd = os.open(tmp, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, dest)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_netcdf(ds, path: str | Path, **kwargs) -> Path:
    """The one netCDF writer: ``ds.to_netcdf`` to ``path`` atomically; returns the path.

    ``engine="scipy"`` (netCDF3, byte-stable, no extra dependency) unless given.  A crash
    mid-write leaves the previous file (or none), never a truncated one.  ``ds`` must be
    an ``xarray.Dataset`` or ``DataArray`` (else ``ValueError``).
    """
    if not isinstance(ds, (xr.Dataset, xr.DataArray)):
        raise ValueError(f"ds must be an xarray.Dataset, got {type(ds).__name__}")
    kwargs.setdefault("engine", "scipy")
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, **kwargs)
    return Path(path)
