"""netCDF files of a 2-D case: its maps, and the trajectories of finished lines.

Every file is written atomically (:func:`vsibf.core.atomic.write_netcdf`, ``engine="scipy"``):
a crash or Ctrl-C never leaves a truncated file where a good one was expected.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import xarray as xr

from ..core.atomic import write_netcdf


class _HasDataset(Protocol):
    def to_dataset(self) -> xr.Dataset: ...


def save_case_maps(result: _HasDataset, path: str | Path) -> Path:
    """Write a case's maps (float32, nm over ``x1, x2`` in mm) to netCDF atomically."""
    return write_netcdf(result.to_dataset(), path)


def load_unit_maps(path: str | Path) -> tuple[xr.DataArray, list[xr.DataArray]]:
    """``(desired, [unit maps])`` (nm, float64) from a file written by :func:`save_case_maps`."""
    with xr.open_dataset(path, engine="scipy") as ds:
        names = sorted(v for v in ds.data_vars if v.startswith("unit_map_"))
        desired = ds["desired_nm"].astype(float).load()
        maps = [ds[v].astype(float).load() for v in names]
    return desired, maps


def trajectories_dataset(jobs: Sequence[Any], results: Mapping) -> xr.Dataset:
    """Finished trajectories as a dataset (ragged samples padded with NaN).

    ``jobs`` are :class:`vsibf.pipeline.linejobs.LineJob` (``key``, ``s_mm``,
    ``target_etching_time_s``); ``results`` maps a job's key to its trajectory
    (``t_s`` in s, ``center_mm``, ``phi1_mm`` in mm).
    """
    done = [j for j in jobs if j.key in results]
    n = max((np.size(results[j.key].t_s) for j in done), default=0)
    ns = max((j.s_mm.size for j in jobs), default=0)

    def pad(a, m):
        out = np.full(m, np.nan)
        out[: np.size(a)] = a
        return out

    data = {}
    for name in ("t_s", "center_mm", "phi1_mm"):
        data[name] = (
            ("line", "sample"),
            np.array([pad(getattr(results[j.key], name), n) for j in done]).reshape(len(done), n),
        )
    data["target_etching_time_s"] = (
        ("line", "s"),
        np.array([pad(j.target_etching_time_s, ns) for j in done]).reshape(len(done), ns),
    )
    return xr.Dataset(
        data,
        coords={
            "programming": ("line", [j.key[0] for j in done]),
            "line_index": ("line", [j.key[1] for j in done]),
        },
    )


def save_trajectories(jobs: Sequence[Any], results: Mapping, path: str | Path) -> Path:
    """Write the finished lines' trajectories (:func:`trajectories_dataset`) atomically."""
    return write_netcdf(trajectories_dataset(jobs, results), path)


__all__ = [
    "load_unit_maps",
    "save_case_maps",
    "save_trajectories",
    "trajectories_dataset",
]
