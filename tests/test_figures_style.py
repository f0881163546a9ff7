"""Every figure function, rendered with small inputs: no clipped text, colour bars, one style.

Checks what can be checked on a rendered figure: every text artist (titles, labels, tick
labels, legends, annotations) lies inside the canvas (``fig.get_tightbbox`` and each text's
window extent); every colour-mapped image, mesh or filled contour has a colour bar and a
perceptual colour map; no axis label says ``um`` (the style writes µm).  Small synthetic
maps keep it fast; the calibration, ensemble and head-to-head tables are the committed
ones (a few kB, read only).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
import xarray as xr  # noqa: E402
from matplotlib.collections import Collection  # noqa: E402
from matplotlib.contour import ContourSet  # noqa: E402
from matplotlib.image import AxesImage  # noqa: E402
from matplotlib.text import Text  # noqa: E402

from vsibf.core import PAPER_TABLE2, TABLE1  # noqa: E402
from vsibf.figures import FIG_DPI  # noqa: E402
from vsibf.figures.explore import fig00_explore, fig00_scan_frame  # noqa: E402
from vsibf.figures.hardware import calibration_figure  # noqa: E402
from vsibf.figures.judge import (  # noqa: E402
    fig13_robustness,
    fig14_error_budget,
    fig16_vs_conventional,
)
from vsibf.figures.measured import fig15_measured_surface  # noqa: E402
from vsibf.figures.removal import fig02_removal_function  # noqa: E402
from vsibf.figures.schematic import fig01_ibf_diaphragm  # noqa: E402
from vsibf.figures.twod import (  # noqa: E402
    fig04_scan_path_programming,
    fig07_error_maps,
    fig08_error_distribution,
    fig09_programming_rmsd,
    fig10_centre_and_margin,
    fig11_etch_rate_tuning,
)
from vsibf.line import (  # noqa: E402
    fixed_spot_line,
    hand_set_line,
    line_problem,
    optimize_line,
)

TABLES = Path(__file__).resolve().parents[1] / "paper_tables"

#: Colour maps a figure may use: perceptually uniform sequential, or diverging about a centre.
PERCEPTUAL = {"viridis", "cividis", "magma", "inferno", "plasma", "RdBu_r", "RdBu", "gray"}


def _map(n: int = 41, size_mm: float = 300.0, seed: int = 0, amp_nm: float = 30.0):
    x = np.linspace(size_mm / (2 * n), size_mm - size_mm / (2 * n), n)
    rng = np.random.default_rng(seed)
    k = rng.normal(size=(4, 2)) * 2 * np.pi / size_mm
    X1, X2 = np.meshgrid(x, x, indexing="ij")
    z = sum(np.cos(a * X1 + b * X2 + i) for i, (a, b) in enumerate(k))
    z = amp_nm * (z - z.min()) / (z.max() - z.min())
    coords = {"x1": ("x1", x, {"units": "mm"}), "x2": ("x2", x, {"units": "mm"})}
    return xr.DataArray(z, dims=("x1", "x2"), coords=coords, attrs={"units": "nm"})


def _fig04():
    return fig04_scan_path_programming(_map(n=61), width_mm=24.0, layers=2, margin_mm=30.0)


def _fig07():
    d = _map()
    return fig07_error_maps(d, 0.97 * d, d - 0.1 * _map(seed=1), "case 1: 2n = 2, W = 24 mm")


def _fig08():
    return fig08_error_distribution({f"case {k}": 0.1 * _map(seed=k) for k in (1, 2, 3)})


def _fig09():
    rows = [
        (w, n, c, 0.01 * w * (1 + c) / n, 0.008 * w / n)
        for w in (6.0, 12.0, 24.0, 36.0)
        for n in (2, 4, 6, 8)
        for c in (False, True)
    ]
    df = pd.DataFrame(
        rows, columns=["width_mm", "layers", "crossed", "rmsd_programmed_nm", "rmsd_superposed_nm"]
    )
    cases = [("case 1", 24.0, 2, True), ("case 2", 24.0, 4, False), ("case 3", 12.0, 2, False)]
    return fig09_programming_rmsd(df, cases)


def _fig10():
    return fig10_centre_and_margin(0.1 * _map(seed=2) - 1.5, 240.0, "case 2")


def _fig11():
    r = np.linspace(-0.2, 2.4, 27)
    R1, R2 = np.meshgrid(r, r, indexing="ij")
    g = xr.DataArray(
        np.abs(R1 + R2 - 2.0) * 7 + 0.3 * (R1 - R2) ** 2 + 1.6,
        dims=("rate1_nm_s", "rate2_nm_s"),
        coords={"rate1_nm_s": r, "rate2_nm_s": r},
    )
    return fig11_etch_rate_tuning(g, (1.9, 0.1, 1.65), (1.6, 1.3))


def _fig12():
    with xr.open_dataset(TABLES / "calibration_traverse.nc", engine="scipy") as ds:
        return calibration_figure(ds.load())


def _fig13():
    return fig13_robustness(pd.read_csv(TABLES / "table2_ensemble_summary.csv"), PAPER_TABLE2)


def _fig14():
    return fig14_error_budget(pd.read_csv(TABLES / "error_budget.csv"))


def _fig15():
    with xr.open_dataset(TABLES / "measured_surface_maps.nc", engine="scipy") as ds:
        return fig15_measured_surface(
            ds.load(), "synthetic seed 3: W = 8 mm, 2n = 2, crossed\nmachine: phi 1-20 mm"
        )


def _fig16():
    return fig16_vs_conventional(pd.read_csv(TABLES / "vs_conventional_2d.csv"))


def _fig00():
    line = hand_set_line([12.0, 30.0, 18.0, 25.0], v_scan_mm_s=1.1, phi2_mm=24.0)
    return fig00_explore(line, target_nm=np.full(line.s_mm.size, 50.0))


def _fig00_optimised():
    line = hand_set_line([12.0, 30.0, 18.0, 25.0], v_scan_mm_s=1.1, phi2_mm=24.0)
    target = line.removal_nm * (1 + 0.1 * np.sin(line.s_mm / 40))
    sol = optimize_line(line_problem(line.s_mm, target, phi2_mm=24.0, v_scan_mm_s=1.1), max_iter=5)
    return fig00_explore(line, target_nm=target, solver=sol)


def _fig00_scan():
    line = hand_set_line([12.0, 30.0, 18.0, 25.0], v_scan_mm_s=1.1, phi2_mm=24.0)
    fixed = fixed_spot_line(
        line.s_mm, line.removal_nm, phi1_mm=36.0, phi2_mm=24.0, r_etch_nm_s=1.0, phi0_mm=36.0
    )
    return fig00_scan_frame(line, 0.4 * line.t_s[-1], fixed=fixed)


FIGURES: dict[str, Callable] = {
    "fig00_explore": _fig00,
    "fig00_explore_optimised": _fig00_optimised,
    "fig00_scan_frame": _fig00_scan,
    "fig01_ibf_diaphragm": lambda: fig01_ibf_diaphragm(18.0, 24.0, 36.0),
    "fig02_removal_function": lambda: fig02_removal_function(18.0, 36.0, 36.0, grid_step_mm=2.0),
    "fig04_scan_path_programming": _fig04,
    "fig07_error_maps": _fig07,
    "fig08_error_distribution": _fig08,
    "fig09_programming_rmsd": _fig09,
    "fig10_centre_margin": _fig10,
    "fig11_etch_rate_tuning": _fig11,
    "fig12_calibration": _fig12,
    "fig13_robustness": _fig13,
    "fig14_error_budget": _fig14,
    "fig15_measured_surface": _fig15,
    "fig16_vs_conventional": _fig16,
}


def _texts(fig) -> list[Text]:
    """Visible texts but tick labels (those of ticks outside the view are not drawn; the
    drawn ones are inside ``fig.get_tightbbox``, which is checked as a whole)."""
    ticks = {
        id(label)
        for ax in fig.axes
        for axis in (ax.xaxis, ax.yaxis, *([ax.zaxis] if hasattr(ax, "zaxis") else []))
        for tick in [*axis.get_major_ticks(), *axis.get_minor_ticks()]
        for label in (tick.label1, tick.label2)
    }
    out = []
    for t in fig.findobj(Text):
        if id(t) in ticks:
            continue
        if t.get_visible() and t.get_text().strip() and t.get_figure() is not None:
            out.append(t)
    return out


def _colour_mapped(fig):
    """(axes, artist) of every colour-mapped image, mesh or filled contour (not colour bars)."""
    found = []
    for ax in fig.axes:
        if hasattr(ax, "_colorbar"):  # the colour bar's own axes
            continue
        for a in [*ax.images, *ax.collections]:
            if isinstance(a, ContourSet) and not a.filled:
                continue
            if isinstance(a, (AxesImage, Collection)) and a.get_array() is not None:
                found.append((ax, a))
    return found


@pytest.fixture(params=sorted(FIGURES), scope="module")
def rendered(request):
    fig = FIGURES[request.param]()
    fig.set_dpi(FIG_DPI)  # as saved: layout and text metrics at the PNG's resolution
    fig.canvas.draw()
    yield request.param, fig
    plt.close(fig)


def test_no_text_is_clipped(rendered):
    name, fig = rendered
    renderer = fig.canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height
    tight = fig.get_tightbbox(renderer).transformed(fig.dpi_scale_trans)  # inches -> pixels
    tol = 1.0  # px
    assert tight.x0 >= -tol and tight.y0 >= -tol, (name, tight)
    assert tight.x1 <= W + tol and tight.y1 <= H + tol, (name, tight, W, H)
    for t in _texts(fig):
        bb = t.get_window_extent(renderer)
        inside = bb.x0 >= -tol and bb.y0 >= -tol and bb.x1 <= W + tol and bb.y1 <= H + tol
        assert inside, (name, t.get_text(), bb, W, H)


def test_every_colour_map_has_a_colour_bar_and_is_perceptual(rendered):
    name, fig = rendered
    mapped = _colour_mapped(fig)
    with_bar = [a for _, a in mapped if a.colorbar is not None]

    def scale(a):
        return a.get_cmap().name, round(float(a.norm.vmin), 9), round(float(a.norm.vmax), 9)

    for ax, artist in mapped:
        # its own colour bar, or the same colour map and limits as one that has a bar
        shared = any(scale(artist) == scale(b) for b in with_bar)
        assert artist.colorbar is not None or shared, (name, ax.get_title(), type(artist).__name__)
        assert artist.get_cmap().name in PERCEPTUAL, (name, artist.get_cmap().name)


def test_units_are_written_properly(rendered):
    name, fig = rendered
    for t in _texts(fig):
        words = t.get_text().replace("(", " ").replace(")", " ").split()
        assert "um" not in words, (name, t.get_text())


def test_legends_cover_no_data(rendered):
    """A legend inside an axes must not sit on the axes' lines or markers."""
    name, fig = rendered
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is None:
            continue
        box = leg.get_window_extent(renderer)
        for line in ax.get_lines():
            xy = line.get_transform().transform(np.column_stack(line.get_data()).astype(float))
            xy = xy[np.all(np.isfinite(xy), axis=1)]
            covered = (
                (xy[:, 0] > box.x0)
                & (xy[:, 0] < box.x1)
                & (xy[:, 1] > box.y0)
                & (xy[:, 1] < box.y1)
            )
            assert covered.mean() < 0.05 if xy.size else True, (name, ax.get_title(), line)


def test_figures_with_colour_maps_are_found():
    """The checks above would pass vacuously if no colour-mapped artist were found."""
    fig = _fig07()
    try:
        found = _colour_mapped(fig)
        assert len(found) == 4 and all(a.colorbar is not None for _, a in found)
    finally:
        plt.close(fig)


def test_the_papers_reference_values_are_drawn():
    fig = _fig11()
    try:
        labels = [t.get_text() for t in fig.legends[0].get_texts()]
        assert any("2.9 nm/s" in t for t in labels) and any("0.9 nm" in t for t in labels)
    finally:
        plt.close(fig)
    fig = _fig08()
    try:
        labels = [t.get_text() for t in fig.legends[0].get_texts()]
        for case, row in PAPER_TABLE2.items():
            assert any(
                f"{case}:" in t and f"paper {row['rms_whole_nm']:.2f} nm" in t for t in labels
            )
    finally:
        plt.close(fig)
    fig = _fig10()
    try:
        titles = [ax.get_title() for ax in fig.axes]
        p = PAPER_TABLE2["case 2"]
        assert any(
            f"paper {p['rms_centre_nm']:.2f}/{p['pv_centre_nm']:.2f} nm" in t for t in titles
        )
        assert any(
            f"paper {p['rms_margin_nm']:.2f}/{p['pv_margin_nm']:.2f} nm" in t for t in titles
        )
    finally:
        plt.close(fig)
    assert TABLE1.limits.phi_max_mm > 0  # the machine the figures draw against exists


def test_fig10_needs_exactly_one_centre_region():
    # no hidden 240 mm square: the case's own region, one of the two
    z = 0.1 * _map(seed=2) - 1.5
    with pytest.raises(ValueError, match="exactly one"):
        fig10_centre_and_margin(z, title="case 2")
    with pytest.raises(ValueError, match="exactly one"):
        fig10_centre_and_margin(z, 240.0, "case 2", centre_margin_mm=30.0)
