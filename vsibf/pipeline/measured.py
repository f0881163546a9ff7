"""Outputs of figuring a measured part: the before/after table, the maps and the programs.

A case run on a measured map (:func:`vsibf.pipeline.case.run_case` on what
:func:`vsibf.maps.io.read_surface` returns) gives a :class:`~vsibf.pipeline.case.CaseResult`
whose maps carry the clear aperture.  This module turns it into what an optician asks
for:

* :func:`measured_row`: RMS/PV on the clear aperture (CA) of the map as measured, of
  the map to figure (after the optional piston/tilt removal), and of the predicted
  residual, for the whole CA, its centre and its margin, with the piston/tilt removed,
  the scan and process times (:func:`vsibf.pipeline.process.time_columns`), the lines and the
  RMSD of their etching times;
* :func:`measured_maps`: the initial, predicted-removal and residual maps (nm) on the
  programmed grid with the ``aperture`` coordinate (NaN outside it in the residual);
* :func:`programs_table` (one row per line: where it runs, its speed and time, its
  aperture range and its motor program's size and feasibility) and :func:`moves_table`
  (every trapezoidal move of every line's motor program: what the controller runs).

RMS is about the mean over the region (a piston is not a figure error), PV is
``max - min`` (:mod:`vsibf.maps.metrics`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import xarray as xr

from ..core.validation import check_scalar
from ..maps.aperture import APERTURE_COORD, masked
from ..maps.surface import masked_rough_surface
from .process import time_columns

#: Columns of :func:`measured_row` (in order).
MEASURED_COLUMNS = (
    "case",
    "layers",
    "width_mm",
    "crossed",
    "aperture_cells",
    "piston_removed_nm",
    "tilt_x1_urad",
    "tilt_x2_urad",
    "tilt_removed_rms_nm",
    "rms_measured_nm",
    "pv_measured_nm",
    "rms_initial_nm",
    "pv_initial_nm",
    "rms_residual_nm",
    "pv_residual_nm",
    "rms_centre_initial_nm",
    "rms_centre_residual_nm",
    "rms_margin_initial_nm",
    "rms_margin_residual_nm",
    "lines",
    "line_rmsd_mean_s",
    "scan_time_min",
    "process_time_min",
)


def synthetic_measured_map(
    seed: int,
    *,
    diameter_mm: float = 50.0,
    field_mm: float = 56.0,
    pixel_mm: float = 0.5,
    rms_nm: float = 5.0,
    corr_length_mm: float = 12.0,
    piston_nm: float = 0.0,
    tilt_x1_urad: float = 0.0,
    tilt_x2_urad: float = 0.0,
) -> xr.DataArray:
    """A stand-in for an interferometer map of a round part (nm over ``x1, x2`` in mm).

    A random rough surface of RMS ``rms_nm`` (about its mean, on the disc) and
    correlation length ``corr_length_mm`` on a disc of ``diameter_mm`` centred in a
    square field of ``field_mm`` at ``pixel_mm`` (:func:`vsibf.maps.surface.masked_rough_surface`),
    NaN outside the disc, plus an alignment piston (nm) and tilt (urad = nm/mm, about the
    field's centre): what a shop measures before aligning the part.
    """

    p = check_scalar("pixel_mm", pixel_mm, lo=0, lo_open=True)
    f = check_scalar("field_mm", field_mm, lo=0, lo_open=True)
    n = int(round(f / p))
    if n < 8 or abs(n * p - f) > 1e-6 * f:
        raise ValueError(
            f"field_mm={field_mm!r} must be a whole number (>= 8) of pixel_mm={pixel_mm!r}"
        )
    z = masked_rough_surface(n, f, rms_nm, corr_length_mm, seed, diameter_mm=diameter_mm)
    c = 0.5 * f
    plane = (
        check_scalar("piston_nm", piston_nm)
        + check_scalar("tilt_x1_urad", tilt_x1_urad) * (z.x1 - c)
        + check_scalar("tilt_x2_urad", tilt_x2_urad) * (z.x2 - c)
    )
    out = (z + plane).transpose("x1", "x2")
    out.name, out.attrs = "height_nm", {**z.attrs, "units": "nm"}
    out.attrs.update(
        {"piston_nm": float(piston_nm), "tilt_x1_urad": tilt_x1_urad, "tilt_x2_urad": tilt_x2_urad}
    )
    return out


def measured_row(result, surface: xr.DataArray | None = None, **time_kwargs) -> dict:
    """One row of the measured-surface table (:data:`MEASURED_COLUMNS`), nm, urad, min.

    Parameters
    ----------
    result : vsibf.pipeline.case.CaseResult
        The finished case.
    surface : xarray.DataArray, optional
        The map as measured (nm, NaN outside the CA); default: the map figured.
    **time_kwargs
        Passed to :func:`vsibf.pipeline.process.time_columns` (stage speed and acceleration).
    """

    ini = result.initial_metrics()
    res = result.metrics()
    meas = result.region_metrics(surface) if surface is not None else ini
    pt = result.piston_tilt or {}
    spec = result.spec
    return {
        "case": spec.name,
        "layers": spec.layers,
        "width_mm": float(spec.width_mm),
        "crossed": bool(spec.crossed),
        "aperture_cells": int(result.aperture.sum()),
        "piston_removed_nm": float(pt.get("piston_nm", 0.0)),
        "tilt_x1_urad": float(pt.get("tilt_x1_urad", 0.0)),
        "tilt_x2_urad": float(pt.get("tilt_x2_urad", 0.0)),
        "tilt_removed_rms_nm": float(pt.get("removed_rms_nm", 0.0)),
        "rms_measured_nm": meas["rms_whole_nm"],
        "pv_measured_nm": meas["pv_whole_nm"],
        "rms_initial_nm": ini["rms_whole_nm"],
        "pv_initial_nm": ini["pv_whole_nm"],
        "rms_residual_nm": res["rms_whole_nm"],
        "pv_residual_nm": res["pv_whole_nm"],
        "rms_centre_initial_nm": ini["rms_centre_nm"],
        "rms_centre_residual_nm": res["rms_centre_nm"],
        "rms_margin_initial_nm": ini["rms_margin_nm"],
        "rms_margin_residual_nm": res["rms_margin_nm"],
        "lines": result.n_lines,
        "line_rmsd_mean_s": float(np.mean(result.line_rmsd_s)),
        **time_columns(result, **time_kwargs),
    }


def measured_table(results, surfaces=None, **time_kwargs) -> pd.DataFrame:
    """:func:`measured_row` of every case (``surfaces``: the measured maps, one per case)."""
    surfaces = [None] * len(results) if surfaces is None else list(surfaces)
    if len(surfaces) != len(results):
        raise ValueError(f"need one surface per result ({len(results)}), got {len(surfaces)}")
    rows = [measured_row(r, s, **time_kwargs) for r, s in zip(results, surfaces)]
    return pd.DataFrame(rows, columns=list(MEASURED_COLUMNS))


def measured_maps(result) -> xr.Dataset:
    """Initial (to figure), removal and residual maps (nm) with the clear aperture.

    ``initial_nm`` is the desired map less its mean over the CA (the figure error to
    remove), ``removal_nm`` the predicted removal, ``residual_nm`` = desired -
    predicted less its CA mean (NaN outside the CA; what the part would look like
    after the run).  The ``aperture`` coordinate is kept (netCDF: int8, read back as
    bool by xarray).
    """
    ap = result.aperture
    d = result.desired.transpose("x1", "x2")
    e = result.error
    ini = d - float(np.asarray(d.values)[ap].mean())
    res = masked(e - float(np.asarray(e.values)[ap].mean()))
    ds = xr.Dataset(
        {
            "initial_nm": ini.drop_vars(APERTURE_COORD, errors="ignore").astype(np.float32),
            "removal_nm": result.predicted.transpose("x1", "x2")
            .drop_vars(APERTURE_COORD, errors="ignore")
            .astype(np.float32),
            "residual_nm": res.astype(np.float32),
        }
    )
    ds["initial_nm"].attrs = {"units": "nm", "long_name": "figure error to remove (CA mean 0)"}
    ds["removal_nm"].attrs = {"units": "nm", "long_name": "predicted removal"}
    ds["residual_nm"].attrs = {"units": "nm", "long_name": "predicted residual on the CA"}
    ds = ds.assign_coords({APERTURE_COORD: (("x1", "x2"), ap)})
    ds.attrs = {
        "case": result.spec.name,
        "width_mm": float(result.spec.width_mm),
        "layers": int(result.spec.layers),
        "crossed": int(result.spec.crossed),
        "piston_nm": float(result.piston_nm),
        **{f"removed_{k}": float(v) for k, v in (result.piston_tilt or {}).items()},
    }
    return ds


def programs_table(result) -> pd.DataFrame:
    """One row per line, in machining order: geometry, speed, apertures, motor program.

    Columns: ``programming`` (1, or 2 for the crossed turn), ``rotated``, ``line``,
    ``center_mm`` (the line's transverse position in its frame), ``direction``,
    ``start_mm``, ``end_mm``, ``v_scan_mm_s``, ``duration_s``, ``phi1_min_mm``,
    ``phi1_max_mm``, ``phi1_start_mm``, ``phi1_end_mm``, ``moves`` (trapezoids of the
    motor program), ``feasible`` (the program respects the motor limits),
    ``rmsd_s`` and ``relative_rmsd`` (achieved vs programmed etching time).
    """
    rows = []
    for pi, (prog, trajs, speeds) in enumerate(
        zip(result.programmings, result.trajectories, result.v_scan_mm_s), 1
    ):
        for ln, tr, v in zip(prog.path.lines, trajs, speeds):
            mp = getattr(tr, "program", None)
            lim = getattr(tr, "limits", None) or result.limits
            span = float(np.ptp(tr.target_etching_time_s)) if hasattr(tr, "s_mm") else 0.0
            rows.append(
                {
                    "programming": pi,
                    "rotated": bool(prog.rotated),
                    "line": ln.index,
                    "center_mm": ln.center_mm,
                    "direction": ln.direction,
                    "start_mm": ln.start_mm,
                    "end_mm": ln.end_mm,
                    "v_scan_mm_s": float(v),
                    "duration_s": ln.path_length_mm / float(v),
                    "phi1_min_mm": float(np.min(tr.phi1_mm)),
                    "phi1_max_mm": float(np.max(tr.phi1_mm)),
                    "phi1_start_mm": float(tr.phi1_mm[0]),
                    "phi1_end_mm": float(tr.phi1_mm[-1]),
                    "moves": len(mp.moves) if mp is not None else 0,
                    "feasible": bool(mp.is_feasible(lim)) if mp is not None else False,
                    "rmsd_s": float(tr.rmsd_s),
                    "relative_rmsd": float(tr.rmsd_s) / span if span > 0 else float("nan"),
                }
            )
    return pd.DataFrame(rows)


def moves_table(result) -> pd.DataFrame:
    """Every trapezoidal move of every line's motor program (times s, steps, steps/s, steps/s^2).

    Columns ``programming, line`` then those of :meth:`vsibf.core.motion.MotorProgram.as_table`.
    Lines without a motor program (a stand-in optimiser) contribute no rows.
    """
    rows = []
    for pi, (prog, trajs) in enumerate(zip(result.programmings, result.trajectories), 1):
        for ln, tr in zip(prog.path.lines, trajs):
            mp = getattr(tr, "program", None)
            if mp is None:
                continue
            for k, m in enumerate(mp.as_table()):
                rows.append({"programming": pi, "line": ln.index, "move": k, **m})
    return pd.DataFrame(rows)


__all__ = [
    "MEASURED_COLUMNS",
    "synthetic_measured_map",
    "measured_maps",
    "measured_row",
    "measured_table",
    "moves_table",
    "programs_table",
]
