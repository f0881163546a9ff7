import numpy as np
import pytest

from vsibf.core import GAUSS_AREA_PER_FWHM
from vsibf.maps import random_rough_surface
from vsibf.programming import scan as pg


@pytest.fixture(scope="module")
def depth():
    z = random_rough_surface(48, 96.0, 3.0, 12.0, seed=5)
    return z - float(z.min())


@pytest.mark.parametrize(
    "width, layers, crossed",
    [(24.0, 2, False), (24.0, 4, False), (10.0, 2, True), (17.0, 6, False), (12.0, 2, True)],
)
def test_belt_programming_conserves_volume(depth, width, layers, crossed):
    progs = pg.program(depth, width, layers, crossed=crossed, margin_mm=20.0)
    prog = pg.programmed_map(progs)
    assert float(prog.mean()) == pytest.approx(float(depth.mean()), rel=1e-12)
    # Every single belt-like surface conserves it too (layers tile the part).
    for p in progs:
        belts = pg.belt_maps(p.depth, p.path)
        np.testing.assert_allclose(
            belts.mean(dim=("x1", "x2")).values, float(p.depth.mean()), rtol=1e-12
        )
    assert float(np.abs(prog - depth).mean()) > 1e-3  # not a copy of the map


def test_flat_map_programs_to_flat(depth):
    flat = depth * 0 + 7.5
    for crossed in (False, True):
        prog = pg.programmed_map(pg.program(flat, 24.0, 2, crossed=crossed))
        np.testing.assert_allclose(prog.values, 7.5, rtol=1e-12)
        p = pg.program(flat, 24.0, 2, crossed=crossed)[0]
        expected = 7.5 * (0.5 if crossed else 1.0) / (GAUSS_AREA_PER_FWHM * 2)
        np.testing.assert_allclose(p.target_etching_time_s.values, expected, rtol=1e-12)


@pytest.mark.parametrize("layers", [1, 3, 0, -2, 2.0, True])
def test_layers_must_be_positive_even(depth, layers):
    with pytest.raises(ValueError, match="layers"):
        pg.raster(depth, 24.0, layers)
    with pytest.raises(ValueError, match="layers"):
        pg.program(depth, 24.0, layers)


def test_width_larger_than_part_and_small_margin_rejected(depth):
    with pytest.raises(ValueError, match="width_mm"):
        pg.raster(depth, 97.0, 2)
    with pytest.raises(ValueError, match="margin_mm"):
        pg.raster(depth, 24.0, 2, margin_mm=11.0)


def test_raster_geometry(depth):
    path = pg.raster(depth, 24.0, 4, margin_mm=30.0)
    c = path.centers_mm
    assert path.pitch_mm == pytest.approx(6.0)
    np.testing.assert_allclose(np.diff(c), 6.0)
    assert c[0] <= -30.0 + 6.0 and c[-1] >= 96.0 + 30.0 - 6.0  # out to the margin in x2
    np.testing.assert_allclose(c + c[::-1], 96.0)  # symmetric about the part's centre
    dirs = [ln.direction for ln in path.lines]
    assert all(a == -b for a, b in zip(dirs, dirs[1:]))  # boustrophedon
    assert [ln.layer for ln in path.lines[:9]] == [0, 1, 2, 3, 0, 1, 2, 3, 0]
    for ln in path.lines:
        assert {ln.start_mm, ln.end_mm} == {-30.0, 126.0}
        assert (ln.end_mm - ln.start_mm) * ln.direction > 0
    np.testing.assert_allclose(path.path_lengths_mm, 156.0)
    assert path.path_length_mm == pytest.approx(156.0 * len(path.lines))
    # Lines of one layer are W apart and their bands tile the part.
    x1, x2 = pg.map_coords(depth)
    A = pg.band_overlaps(x2, c, 24.0)
    for k in range(4):
        sel = [ln.layer == k for ln in path.lines]
        np.testing.assert_allclose(A[sel].sum(axis=0), x2[1] - x2[0], rtol=1e-12)


def test_cross_profiles_sum_to_1_0645_times_2n(depth):
    for layers in (2, 4):
        path = pg.raster(depth, 24.0, layers, margin_mm=60.0)
        x2 = np.linspace(0, 96, 97)
        s = pg.line_cross_profiles(x2, path).sum(axis=0)
        np.testing.assert_allclose(s, GAUSS_AREA_PER_FWHM * layers, rtol=2e-6)


def test_rotation_is_a_quarter_turn_and_inverts(depth):
    r = pg.rotate_quarter(depth)
    np.testing.assert_array_equal(pg.unrotate_quarter(r).values, depth.values)
    # A ramp along x1 becomes a ramp along the turned frame's x2 (decreasing: u2 = L - x1).
    ramp = depth * 0 + depth.x1
    rr = pg.rotate_quarter(ramp)
    np.testing.assert_allclose(rr.values, np.broadcast_to(96.0 - rr.x2.values, rr.shape))
    assert pg.rotate_quarter(pg.rotate_quarter(depth)).values[0, 0] == depth.values[-1, -1]


def test_crossing_equals_superposition_of_the_two_programmings(depth):
    crossed = pg.programmed_map(pg.program(depth, 24.0, 2, crossed=True, margin_mm=20.0))
    a = pg.program_belt(depth / 2, 24.0, 2, margin_mm=20.0)
    rot = pg.rotate_quarter(depth / 2)
    b = pg.program_belt(rot, 24.0, 2, margin_mm=20.0)
    manual = a.programmed + pg.unrotate_quarter(b.programmed)
    np.testing.assert_allclose(crossed.values, manual.values, rtol=1e-13)
    # The second programming's lines run along the workpiece's x2.
    progs = pg.program(depth, 24.0, 2, crossed=True, margin_mm=20.0)
    assert progs[1].rotated and not progs[0].rotated
    np.testing.assert_allclose(progs[1].depth.values, rot.values)


def test_belt_profile_is_the_band_average(depth):
    path = pg.raster(depth, 16.0, 2, margin_mm=8.0)
    prof = pg.belt_profiles(depth, path)
    x2 = depth.x2.values
    j = len(path.lines) // 2
    c = path.lines[j].center_mm
    inside = np.abs(x2 - c) < 8.0  # 2 mm cells, band edges on cell edges
    np.testing.assert_allclose(prof.values[j], depth.values[:, inside].mean(axis=1), rtol=1e-12)


def test_deconvolution_recovers_line_times_and_respects_floor(depth):
    path = pg.raster(depth, 24.0, 2, margin_mm=36.0)
    x1, x2 = pg.map_coords(depth)
    rng = np.random.default_rng(0)
    T_true = 5 + rng.uniform(0, 3, size=(len(path.lines), 1)) * (1 + 0.1 * np.sin(x1 / 20))[None, :]
    m = pg.make_map(pg.superpose_lines(T_true, x2, path, 1.0), x1, x2, "m")
    p = pg.program_deconvolution(m, 24.0, 2, margin_mm=36.0, regularization=0.0)
    np.testing.assert_allclose(p.programmed.values, m.values, rtol=1e-6, atol=1e-6)
    d = depth + 2.0  # a piston, so the floor is reachable
    p2 = pg.program_deconvolution(d, 24.0, 2, floor_s=0.3, regularization=1e-4)
    assert float(p2.target_etching_time_s.min()) >= 0.3 - 1e-12
    # Better than belt averaging at reproducing the map through the lines' Gaussians.
    b = pg.program_belt(d, 24.0, 2)
    sup_belt = pg.superpose_lines(b.target_etching_time_s.values, x2, b.path, 1.0)
    err_belt = np.sqrt(np.mean((sup_belt - d.values) ** 2))
    err_dec = np.sqrt(np.mean((pg.programmed_map([p2]).values - d.values) ** 2))
    assert err_dec < 0.5 * err_belt


def test_programming_rmsd_falls_with_more_layers_and_narrower_width():
    z = random_rough_surface(120, 120.0, 5.0, 20.0, seed=2)
    d = z - float(z.min())
    wide = pg.programming_rmsd(d, 24.0, 2)
    assert pg.programming_rmsd(d, 12.0, 2) < wide
    assert pg.programming_rmsd(d, 24.0, 8) < wide
    assert pg.programming_rmsd(d, 24.0, 2, crossed=True) < wide


# --------------------------------------------------------------------------- masked maps

from vsibf.maps import aperture_mask, circular_mask, extend_map  # noqa: E402


def _masked(n1=60, n2=44, dx=1.0, diameter=36.0, seed=4):
    z = random_rough_surface(max(n1, n2), max(n1, n2) * dx, 3.0, 10.0, seed=seed)
    z = z.isel(x1=slice(0, n1), x2=slice(0, n2))
    d = z - float(z.min()) + 2.0
    ap = circular_mask(d.x1.values, d.x2.values, diameter)
    return d, ap, d.where(pg.make_map(ap, d.x1, d.x2, "a").astype(bool))


@pytest.mark.parametrize("crossed", [False, True])
@pytest.mark.parametrize("extension", ["zero", "nearest", "gerchberg"])
def test_belt_conserves_volume_over_the_aperture(crossed, extension):
    _, ap, dm = _masked()
    progs = pg.program(dm, 12.0, 2, crossed=crossed, margin_mm=8.0, extension=extension)
    prog = pg.programmed_map(progs)
    np.testing.assert_array_equal(aperture_mask(prog), ap)
    assert float(prog.values[ap].sum()) == pytest.approx(float(dm.values[ap].sum()), rel=1e-12)
    # Every belt map of every programming conserves it column by column (own frame).
    for p in progs:
        a = p.aperture
        belts = pg.belt_maps(p.depth, p.path).values
        want = np.where(a, p.depth.values, 0).sum(axis=1)
        for b in belts:
            np.testing.assert_allclose(np.where(a, b, 0).sum(axis=1), want, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("crossed", [False, True])
def test_flat_map_inside_a_circle_programs_flat_inside_the_circle(crossed):
    _, ap, dm = _masked()
    flat = dm * 0 + 4.0  # NaN outside the circle stays NaN
    for ext in ("zero", "gerchberg"):
        prog = pg.programmed_map(pg.program(flat, 12.0, 2, crossed=crossed, extension=ext))
        np.testing.assert_allclose(prog.values[ap], 4.0, rtol=1e-12)
    # Deconvolution (nearly exact: ridge-regularised), planned from the plane extension.
    dec = pg.programmed_map(
        pg.program(flat, 12.0, 2, crossed=crossed, method="deconvolution", margin_mm=12.0)
    )
    np.testing.assert_allclose(dec.values[ap], 4.0, rtol=2e-3)


def test_nan_holes_do_not_spread():
    d, _, _ = _masked()
    holes = d.copy()
    cols = [10, 11, 30]
    holes.values[cols[0], 5:8] = np.nan
    holes.values[cols[1], 20:23] = np.nan
    holes.values[cols[2], 30:33] = np.nan
    assert int(np.isnan(holes.values).sum()) == 9
    for method in ("belt", "deconvolution"):
        ref = pg.programmed_map(pg.program(d, 12.0, 2, method=method, margin_mm=8.0))
        got = pg.programmed_map(pg.program(holes, 12.0, 2, method=method, margin_mm=8.0))
        assert np.isfinite(got.values).all()
        changed = np.flatnonzero(np.any(np.abs(got.values - ref.values) > 1e-9, axis=1))
        assert set(changed) <= set(cols)  # only the x1 columns holding a hole move
    assert np.isfinite(pg.programming_rmsd(holes, 12.0, 2, margin_mm=8.0))


def test_raster_covers_the_aperture_plus_margins():
    _, ap, dm = _masked(n1=60, n2=44, diameter=30.0)
    (lo1, hi1), (lo2, hi2) = pg.aperture_bounds(dm)
    assert hi1 - lo1 == pytest.approx(30.0) and hi2 - lo2 == pytest.approx(30.0)
    path = pg.raster(dm, 12.0, 2, margin_mm=8.0)
    assert path.x1_extent_mm == (lo1, hi1) and path.x2_extent_mm == (lo2, hi2)
    for ln in path.lines:
        assert {ln.start_mm, ln.end_mm} == {lo1 - 8.0, hi1 + 8.0}
    c = path.centers_mm
    assert c.min() <= lo2 - 8.0 + path.pitch_mm and c.max() >= hi2 + 8.0 - path.pitch_mm
    np.testing.assert_allclose(c + c[::-1], lo2 + hi2)


@pytest.mark.parametrize("method", ["belt", "deconvolution"])
def test_non_square_masked_map_crossed(method):
    _, ap, dm = _masked(n1=70, n2=40, diameter=34.0)
    progs = pg.program(dm, 10.0, 2, crossed=True, method=method, margin_mm=8.0)
    assert progs[0].depth.shape == (70, 40) and progs[1].depth.shape == (40, 70)
    prog = pg.programmed_map(progs)
    assert prog.shape == (70, 40) and np.isfinite(prog.values).all()
    lo, hi = pg.profile_extremes(progs)
    assert lo.size == hi.size == sum(len(p.path.lines) for p in progs) and np.all(lo <= hi)
    r = pg.programming_rmsd(dm, 10.0, 2, crossed=True, margin_mm=8.0)
    e = (dm.values - prog.values)[ap] if method == "belt" else None
    if e is not None:
        assert r == pytest.approx(float(np.sqrt(np.mean(e * e))), rel=1e-12)


def test_full_map_with_an_all_true_aperture_is_the_square_case(depth):
    tagged = extend_map(depth, "zero")  # no NaN: the aperture coordinate is all True
    for crossed in (False, True):
        for method in ("belt", "deconvolution"):
            a = pg.programmed_map(pg.program(depth, 24.0, 2, crossed=crossed, method=method))
            b = pg.programmed_map(pg.program(tagged, 24.0, 2, crossed=crossed, method=method))
            assert np.array_equal(a.values, b.values)


def test_deconvolution_outside_weight_fits_the_aperture():
    d, ap, dm = _masked()
    errs = {}
    for w in (0.0, 0.1, 1.0):
        p = pg.programmed_map(
            pg.program(dm, 12.0, 2, method="deconvolution", margin_mm=8.0, outside_weight=w)
        )
        errs[w] = float(np.sqrt(np.mean((p.values - dm.values)[ap] ** 2)))
    assert errs[0.0] <= errs[0.1] <= errs[1.0]
    with pytest.raises(ValueError, match="outside_weight"):
        pg.program(dm, 12.0, 2, method="deconvolution", outside_weight=2.0)


def test_check_case_geometry():
    _, ap, dm = _masked(n1=60, n2=44, diameter=30.0)
    info = pg.check_case_geometry(dm, 12.0, 2, margin_mm=8.0, crossed=True, centre_margin_mm=3.0)
    assert not info["full"] and info["aperture_cells"] == int(ap.sum())
    assert info["cells"] == (60, 44) and info["aperture_x1_mm"][1] - info["aperture_x1_mm"][0] == 30
    with pytest.raises(ValueError, match="width_mm=32.0 is larger than the clear aperture"):
        pg.check_case_geometry(dm, 32.0, 2, margin_mm=16.0)
    with pytest.raises(ValueError, match="margin_mm"):
        pg.check_case_geometry(dm, 12.0, 2, margin_mm=5.0)
    with pytest.raises(ValueError, match="centre region .* is empty"):
        pg.check_case_geometry(dm, 12.0, 2, margin_mm=8.0, centre_margin_mm=16.0)
    with pytest.raises(ValueError, match="two pixels"):
        pg.check_case_geometry(dm, 1.5, 2, margin_mm=8.0)


def test_crossed_maps_keep_exact_workpiece_coordinates():
    # A pitch that is not a binary fraction: turning back rounds coordinates in the last
    # bits, which would make xarray drop misaligned cells when maps are added.
    z = random_rough_surface(50, 26.0, 2.0, 6.0, seed=1)  # 0.52 mm pixels
    d = z - float(z.min()) + 1.0
    back = pg.unrotate_quarter(pg.rotate_quarter(d))
    assert not np.array_equal(back.x1.values, d.x1.values)  # the rounding exists
    for method in ("belt", "deconvolution"):
        progs = pg.program(d, 6.0, 2, crossed=True, method=method, margin_mm=4.0)
        for p in progs:
            assert np.array_equal(p.programmed.x1.values, d.x1.values)
            assert np.array_equal(p.programmed.x2.values, d.x2.values)
        prog = pg.programmed_map(progs)
        assert prog.shape == d.shape and np.isfinite(prog.values).all()
        m = progs[1].to_workpiece(np.ones(progs[1].depth.shape), "ones")
        assert (d - m).shape == d.shape
    assert np.isfinite(pg.programming_rmsd(d, 6.0, 2, crossed=True, margin_mm=4.0, superposed=True))
