"""Conventional 2-D dwell time (vsibf.conventional.dwell2d): removal, solvers, stage realisation."""

import dataclasses
import math

import numpy as np
import pytest
import xarray as xr

from vsibf.conventional import (
    ROW_COLUMNS,
    DwellClippedWarning,
    StageLimits,
    conventional_rows,
    dwell_time_2d,
    realise_raster,
    removal_operator,
    rough_strip,
    spot_peak_rate_nm_s,
)
from vsibf.conventional.dwell2d import spot_profile, spot_volume_rate
from vsibf.core import GAUSS_AREA_PER_FWHM, MachineLimits, normalized_removal_2d
from vsibf.core.motion import min_move_time_s

F, Q = 4.0, 8.1  # the UDO beam: 4 mm FWHM, about 8.1 nm/s peak


def _map(values, h=0.5, x0=0.0, y0=0.0):
    v = np.asarray(values, float)
    x1 = x0 + (np.arange(v.shape[0]) + 0.5) * h
    x2 = y0 + (np.arange(v.shape[1]) + 0.5) * h
    return xr.DataArray(
        v,
        dims=("x1", "x2"),
        coords={"x1": ("x1", x1, {"units": "mm"}), "x2": ("x2", x2, {"units": "mm"})},
        attrs={"units": "nm"},
    )


def _smooth_positive_dwell(op) -> np.ndarray:
    """A known smooth positive dwell map (s) on an operator's dwell grid."""
    S1, S2 = np.meshgrid(op.s1_mm, op.s2_mm, indexing="ij")
    t = 0.5 + 0.2 * np.sin(2 * np.pi * S1 / 17.0) * np.cos(2 * np.pi * S2 / 11.0)
    t += 0.3 * np.exp(-((S1 - 8.0) ** 2 + (S2 - 5.0) ** 2) / 8.0)
    return np.where(op.support, t, 0.0)


# ----------------------------------------------------------------- the removal model


def test_point_spot_is_the_packages_removal_function():
    # A fixed spot of FWHM f on the variable-spot machine (phi0, r_etch_max) has peak rate
    # r_etch_max f^2/phi0^2, and one second of dwell removes r_etch_max * B_n (eq. 2).
    phi0, r_etch = 36.0, 1.3
    q = spot_peak_rate_nm_s(F, r_etch, phi0)
    assert q == pytest.approx(r_etch * F**2 / phi0**2)
    z = _map(np.zeros((24, 16)))
    op = removal_operator(z, fwhm_mm=F, peak_rate_nm_s=q, spot_model="point")
    t = np.zeros(op.support.shape)
    i, j = 9, 7
    t[i, j] = 1.0
    got = op.apply(t)
    X1, X2 = np.meshgrid(z.x1.values, z.x2.values, indexing="ij")
    s1, s2 = float(op.s1_mm[i]), float(op.s2_mm[j])
    want = r_etch * normalized_removal_2d(X1, X2, s1, s2, F, F, phi0)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * want.max())


def test_raster_profile_is_the_pixel_average():
    d = np.linspace(-9.0, 9.0, 37)
    pixel = 1.3
    u = (np.arange(2000) + 0.5) / 2000 - 0.5  # midpoint rule over the pixel
    brute = np.mean(spot_profile(d[:, None] - pixel * u[None, :], F), axis=1)
    np.testing.assert_allclose(spot_profile(d, F, pixel), brute, rtol=1e-6, atol=1e-12)


def test_prediction_equals_an_independent_direct_sum():
    # Brute force: loop over the dwell points, add q t_j times the pixel-averaged Gaussian
    # (averaged by Gauss-Legendre quadrature over the pixel, not by erf), no truncation.
    rng = np.random.default_rng(4)
    z = _map(rng.normal(0.0, 2.0, (30, 18)))
    sol = dwell_time_2d(z, fwhm_mm=F, peak_rate_nm_s=Q, method="rifta")
    X1, X2 = np.meshgrid(z.x1.values, z.x2.values, indexing="ij")
    d1 = sol.dwell_pitch_mm[0]
    u, w = np.polynomial.legendre.leggauss(24)  # Gauss-Legendre over the pixel
    u, w = 0.5 * u, 0.5 * w
    brute = np.zeros(X1.shape)
    T = sol.dwell_s.values
    for i, s1 in enumerate(sol.dwell_s.x1.values):
        for j, s2 in enumerate(sol.dwell_s.x2.values):
            if T[i, j] > 0:
                g1 = spot_profile(X1[..., None] - s1 - d1 * u, F) @ w
                brute += Q * T[i, j] * g1 * spot_profile(X2 - s2, F)
    np.testing.assert_allclose(sol.predicted_nm.values, brute, rtol=1e-9, atol=1e-9 * brute.max())
    np.testing.assert_allclose(
        sol.residual_nm.values, z.values + sol.piston_nm - brute, atol=1e-9 * brute.max()
    )


@pytest.mark.parametrize("kernels", ["dense", "sparse"])
def test_operator_matches_its_explicit_sparse_matrix(kernels, monkeypatch):
    from vsibf.conventional import dwell2d

    if kernels == "sparse":  # the path of kernels too large to keep dense
        monkeypatch.setattr(dwell2d, "DENSE_KERNEL_ENTRIES", 0)
    rng = np.random.default_rng(5)
    ca = np.ones((20, 14), bool)
    ca[:4, :5] = False  # an L-shaped aperture
    z = _map(np.where(ca, rng.normal(size=ca.shape), np.nan))
    op = removal_operator(z, fwhm_mm=F, peak_rate_nm_s=Q)
    assert (op._dense is None) == (kernels == "sparse")
    C = op.matrix()
    t = rng.uniform(size=op.n_unknowns)
    r = rng.normal(size=op.n_rows)
    np.testing.assert_allclose(op.matvec(t), C @ t, rtol=1e-12)
    np.testing.assert_allclose(op.rmatvec(r), C.T @ r, rtol=1e-12, atol=1e-12)
    # The adjoint identity <C t, r> = <t, C^T r>.
    assert op.matvec(t) @ r == pytest.approx(t @ op.rmatvec(r), rel=1e-12)


@pytest.mark.parametrize("spot_model", ["raster", "point"])
def test_removal_volume_is_dwell_times_kernel_volume(spot_model):
    rng = np.random.default_rng(6)
    z = _map(rng.normal(0.0, 1.0, (16, 12)))
    sol = dwell_time_2d(
        z, fwhm_mm=F, peak_rate_nm_s=Q, method="rl", n_iter=20, spot_model=spot_model
    )
    h = 0.25
    x1 = np.arange(-25.0, 33.0, h)
    x2 = np.arange(-25.0, 31.0, h)
    vol = float(sol.removal_nm(x1, x2).sum()) * h * h
    assert vol == pytest.approx(sol.total_dwell_s * spot_volume_rate(F, Q), rel=1e-9)
    assert spot_volume_rate(F, Q) == pytest.approx(Q * (GAUSS_AREA_PER_FWHM * F) ** 2)


# --------------------------------------------------------------------------- solvers


@pytest.mark.parametrize(
    # Least squares with a small regularisation sharpens the CA's edge with a ringing
    # dwell (wavelength ~0.7 FWHM, the filter's cut-off) that decays slowly inwards: 3 %
    # at 2 FWHM from the edge; the inverse filter of a flat extended target is flat.
    "method, max_dev, mean_dev",
    [("tikhonov", 0.05, 0.01), ("rifta", 1e-9, 1e-9), ("rl", 2e-3, 1e-3)],
)
def test_flat_map_gives_uniform_interior_dwell(method, max_dev, mean_dev):
    # A flat desired removal of 10 nm (piston 0: remove exactly that) on a 30 x 20 mm
    # rectangle: far from the edges (> 2 FWHM) the dwell is uniform,
    # 10 nm * pitch^2 / (q (1.0645 f)^2).
    z = _map(np.full((60, 40), 10.0))
    sol = dwell_time_2d(z, fwhm_mm=F, peak_rate_nm_s=Q, method=method, piston_nm=0.0)
    S1, S2 = np.meshgrid(sol.dwell_s.x1.values, sol.dwell_s.x2.values, indexing="ij")
    inner = (S1 > 2 * F) & (S1 < 30 - 2 * F) & (S2 > 2 * F) & (S2 < 20 - 2 * F)
    d1, d2 = sol.dwell_pitch_mm
    expected = 10.0 * d1 * d2 / spot_volume_rate(F, Q)
    rel = sol.dwell_s.values[inner] / expected - 1.0
    assert np.max(np.abs(rel)) < max_dev and abs(np.mean(rel)) < mean_dev
    assert sol.rms_ca_nm < 0.01 * 10.0 and sol.piston_nm == 0.0
    # With the piston free only the map's shape counts: a flat map needs (almost) nothing.
    free = dwell_time_2d(z, fwhm_mm=F, peak_rate_nm_s=Q, method="tikhonov")
    assert free.total_dwell_s < 1e-3 * sol.total_dwell_s


@pytest.mark.parametrize("method", ["tikhonov", "rifta", "rl"])
def test_dwell_is_non_negative_and_zero_off_the_grid(method):
    rng = np.random.default_rng(7)
    ca = np.hypot(*np.meshgrid(np.arange(40) - 19.5, np.arange(40) - 19.5, indexing="ij")) < 18
    z = _map(np.where(ca, rng.normal(0.0, 3.0, ca.shape), np.nan))
    sol = dwell_time_2d(z, fwhm_mm=F, peak_rate_nm_s=Q, method=method, min_dwell_s=0.01)
    t = sol.dwell_s.values
    sup = sol.operator.support
    assert np.all(t[sup] >= 0.01 - 1e-15) and np.all(t[~sup] == 0.0)
    assert (~sup).any()  # the disc's grid leaves out its bounding box's far corners
    assert np.all(np.isnan(sol.predicted_nm.values[~ca])) and np.all(
        np.isfinite(sol.residual_nm.values[ca])
    )
    m = sol.metrics()
    assert m["rms_edge_nm"] > 0 and m["rms_interior_nm"] > 0
    assert sol.edge.values.sum() < ca.sum() and not sol.edge.values[~ca].any()


@pytest.mark.parametrize("method, tol", [("tikhonov", 1e-3), ("rifta", 0.02), ("rl", 0.02)])
def test_reachable_target_is_recovered(method, tol):
    # z = C t_true exactly: the residual vanishes (tikhonov) or is small (rifta, rl).
    op = removal_operator(_map(np.zeros((48, 30))), fwhm_mm=F, peak_rate_nm_s=Q)
    t_true = _smooth_positive_dwell(op)
    z = _map(op.apply(t_true))
    sol = dwell_time_2d(z, fwhm_mm=F, peak_rate_nm_s=Q, method=method)
    assert sol.rms_ca_nm < tol * float(np.ptp(z.values))
    # The bump's dwell peak is where t_true's is (the psf2otf centring pitfall).
    i, j = np.unravel_index(np.argmax(t_true - 0.5), t_true.shape)
    win = sol.dwell_s.values[i - 3 : i + 4, j - 3 : j + 4]
    k, m = np.unravel_index(np.argmax(win), win.shape)
    assert abs(k - 3) <= 1 and abs(m - 3) <= 1


def test_rl_conserves_removal_volume_on_the_ca():
    rng = np.random.default_rng(9)
    ca = np.ones((30, 20), bool)
    ca[20:, 12:] = False
    z = _map(np.where(ca, rng.normal(0.0, 2.0, ca.shape), np.nan))
    for n_iter in (1, 7, 40):
        sol = dwell_time_2d(z, fwhm_mm=F, peak_rate_nm_s=Q, method="rl", n_iter=n_iter)
        target = z.values[ca] + sol.piston_nm
        assert np.sum(sol.predicted_nm.values[ca]) == pytest.approx(np.sum(target), rel=1e-10)


def test_tikhonov_piston_makes_every_dwell_feasible_and_bounded_step_saves_time():
    rng = np.random.default_rng(8)
    z = _map(rng.normal(0.0, 3.0, (24, 16)))
    kw = dict(fwhm_mm=F, peak_rate_nm_s=Q, min_dwell_s=0.02, eps=1e-2)
    step1 = dwell_time_2d(z, bounded=False, **kw)
    assert step1.dwell_s.values[step1.operator.support].min() == pytest.approx(0.02, rel=1e-9)
    full = dwell_time_2d(z, bounded=True, **kw)
    assert full.dwell_s.values[full.operator.support].min() >= 0.02
    assert full.total_dwell_s < step1.total_dwell_s
    assert full.info["piston_step1_nm"] == pytest.approx(step1.piston_nm)
    # A fixed piston is honoured.
    with pytest.warns(DwellClippedWarning, match="piston_nm=30.0"):
        fixed = dwell_time_2d(z, fwhm_mm=F, peak_rate_nm_s=Q, piston_nm=30.0)
    assert fixed.piston_nm == 30.0 and fixed.info["clipped_after_piston"] > 0


def test_clipping_is_warned():
    # A dwell grid only half a FWHM beyond the CA: some of its corner points get no dwell
    # from a uniform removal, so no piston lifts them; the clip is reported (the bounded
    # step's repair is measured in benchmarks/bench_dwell2d.py: it takes seconds).
    z = rough_strip((40.0, 15.7), 0.5, 6.32, 4.0, 1)
    with pytest.warns(DwellClippedWarning, match="bounded=True"):
        clipped = dwell_time_2d(z, fwhm_mm=F, peak_rate_nm_s=Q, extension_mm=2.0)
    assert clipped.info["clipped_after_piston"] > 0
    assert clipped.dwell_s.values[clipped.operator.support].min() >= 0.0


def test_udo_like_strip_beats_the_anchor():
    # A shorter strip (40 x 15.7 mm) with the UDO map's statistics (6.32 nm RMS); the full
    # 92.3 x 15.7 mm strip over seeds is in benchmarks/bench_dwell2d.py.
    for seed in (1, 2):
        z = rough_strip((40.0, 15.7), 0.5, 6.32, 4.0, seed)
        assert float(z.std()) == pytest.approx(6.32, rel=1e-12)
        sol = dwell_time_2d(z, fwhm_mm=F, peak_rate_nm_s=Q, bounded=False)
        m = sol.metrics()
        assert m["rms_ca_nm"] <= 0.05 and m["pv_edge_nm"] <= 0.5
        assert m["rms_interior_nm"] < m["rms_edge_nm"]


def test_rough_strip_is_reproducible_and_exact():
    a = rough_strip((30.0, 10.0), 0.5, 2.0, 3.0, 3)
    b = rough_strip((30.0, 10.0), 0.5, 2.0, 3.0, 3)
    c = rough_strip((30.0, 10.0), 0.5, 2.0, 3.0, 4)
    assert a.shape == (60, 20) and a.x1.attrs["units"] == "mm"
    np.testing.assert_array_equal(a.values, b.values)
    assert not np.allclose(a.values, c.values)
    assert float(a.mean()) == pytest.approx(0.0, abs=1e-12) and float(a.std()) == pytest.approx(2.0)
    # Neighbouring cells are correlated as exp(-r^2/cl^2) (0.5 mm of a 3 mm length: 0.97).
    v = a.values - a.values.mean()
    lag1 = np.mean(v[1:] * v[:-1]) / np.mean(v * v)
    assert lag1 == pytest.approx(math.exp(-((0.5 / 3.0) ** 2)), abs=0.03)


# ------------------------------------------------------------------------ realisation


@pytest.fixture(scope="module")
def strip_solution():
    z = rough_strip((30.0, 12.0), 0.5, 4.0, 4.0, 2)
    return dwell_time_2d(z, fwhm_mm=F, peak_rate_nm_s=Q, bounded=False, min_dwell_s=1e-4)


def test_unlimited_stage_reproduces_the_prediction(strip_solution):
    sol = strip_solution
    fast = StageLimits(v_max_mm_s=1e4, a_max_mm_s2=math.inf)  # 1e-4 s per 1 mm pixel
    r = realise_raster(sol, fast, shutter=True, samples_per_segment=32)
    pred = sol.predicted_nm.values
    diff = np.nanmax(np.abs(r.realised_nm.values - pred))
    assert diff < 2e-5 * np.nanmax(pred)
    assert r.process_time_s == pytest.approx(sol.total_dwell_s, rel=1e-9, abs=1e-2)
    assert r.rms_ca_nm == pytest.approx(sol.rms_ca_nm, rel=0.01)


def test_slow_stage_is_worse_slower_and_within_its_limits(strip_solution):
    sol = strip_solution
    fast = realise_raster(sol, StageLimits(1e4, math.inf))
    previous = fast.rms_ca_nm
    for lim in (StageLimits(200.0, 20.0), StageLimits(20.0, 2.0), StageLimits(5.0, 0.5)):
        for shutter in (False, True):
            r = realise_raster(sol, lim, shutter=shutter)
            assert r.process_time_s >= r.line_time_s >= sol.total_dwell_s * (1 - 1e-12)
            assert r.turnaround_time_s > 0
            assert r.v_peak_mm_s <= lim.v_max_mm_s * (1 + 1e-9)
            assert r.a_peak_mm_s2 <= lim.a_max_mm_s2 * (1 + 1e-6) and r.respects_limits
            assert r.a_peak_mm_s2 == pytest.approx(lim.a_max_mm_s2, rel=1e-6)  # active
        assert r.rms_ca_nm > previous
        previous = r.rms_ca_nm


def test_turnarounds_remove_when_the_beam_stays_on(strip_solution):
    lim = StageLimits(20.0, 2.0)
    on = realise_raster(strip_solution, lim)
    off = realise_raster(strip_solution, lim, shutter=True)
    extra = on.realised_nm.values - off.realised_nm.values
    assert np.nanmin(extra) >= 0 and np.nanmax(extra) > 0
    assert on.process_time_s == off.process_time_s


def test_raster_time_of_a_uniform_dwell_is_analytic():
    # Uniform dwell t per pixel: each line at v = d/t, then per line change a ramp v/a,
    # a rest-to-rest step of one pitch in x2 (min_move_time_s) and a ramp v/a; plus the
    # first run-up and the last overrun.
    z = _map(np.full((40, 16), 5.0))
    sol = dwell_time_2d(z, fwhm_mm=F, peak_rate_nm_s=Q, method="rl", n_iter=1)
    t = 0.2
    T = np.where(sol.operator.support, t, 0.0)
    sol = dataclasses.replace(sol, dwell_s=sol.dwell_s.copy(data=T))
    lim = StageLimits(v_max_mm_s=10.0, a_max_mm_s2=0.5)
    r = realise_raster(sol, lim, shutter=True)
    d1, d2 = sol.dwell_pitch_mm
    v = d1 / t
    sup = sol.operator.support
    rows = [k for k in range(sup.shape[1]) if sup[:, k].any()]
    n_pix = [int(np.ptp(np.flatnonzero(sup[:, k]))) + 1 for k in rows]
    assert r.line_time_s == pytest.approx(t * sum(n_pix), rel=1e-12)
    step = MachineLimits(v_max_steps_s=10.0, a_max_steps_s2=0.5, mm_per_step=1.0)
    # Rows of unequal length (the grid's rounded corners) add an x1 move: it runs
    # simultaneously with the x2 step, so the move lasts the longer of the two.
    moves = 0.0
    ends = []
    for n, k in enumerate(rows):
        j = np.flatnonzero(sup[:, k])
        s = sol.dwell_s.x1.values
        lo, hi = s[j[0]] - d1 / 2, s[j[-1]] + d1 / 2
        ramp = v * v / (2 * 0.5)
        start, end = (lo - ramp, hi + ramp) if n % 2 == 0 else (hi + ramp, lo - ramp)
        ends.append((start, end))
    for (_, e0), (s1, _) in zip(ends[:-1], ends[1:]):
        moves += max(float(min_move_time_s(abs(s1 - e0), step)), float(min_move_time_s(d2, step)))
    expected = r.line_time_s + 2 * len(rows) * v / 0.5 + moves
    assert r.process_time_s == pytest.approx(expected, rel=1e-9)
    assert r.peaks["a_peak_x2_mm_s2"] == 0.5 and r.peaks["v_peak_x1_mm_s"] == pytest.approx(v)


def test_conventional_rows_schema_and_selection():
    z = rough_strip((24.0, 10.0), 0.5, 3.0, 4.0, 5)
    stages = [StageLimits(200.0, 20.0), StageLimits(20.0, 2.0)]
    kw = dict(fwhm_mm=F, peak_rate_nm_s=Q, surface="strip", bounded=False)
    rows = conventional_rows(z, stages=stages, dwell_floors_s=(0.0, 0.1, 0.3), **kw)
    assert [r["process"] for r in rows] == ["conventional, ideal dwell"] + [
        "conventional, raster"
    ] * 2
    for r in rows:
        assert set(ROW_COLUMNS) <= set(r) and r["surface"] == "strip"
    every = conventional_rows(
        z, stages=stages, dwell_floors_s=(0.0, 0.1, 0.3), select="all", include_ideal=False, **kw
    )
    assert len(every) == 6
    for k, lim in enumerate(stages):
        mine = [r for r in every if r["stage_v_max_mm_s"] == lim.v_max_mm_s]
        assert rows[1 + k]["rms_ca_nm"] == min(r["rms_ca_nm"] for r in mine)
        assert all(r["process_time_min"] * 60 >= rows[0]["process_time_min"] * 60 for r in mine)
    # Raising the floor costs time.
    t = [r["process_time_min"] for r in every[:3]]
    assert t[0] < t[1] < t[2]
    front = conventional_rows(
        z, stages=stages, dwell_floors_s=(0.0, 0.1, 0.3), select="pareto", include_ideal=False, **kw
    )
    for lim in stages:
        mine = [r for r in front if r["stage_v_max_mm_s"] == lim.v_max_mm_s]
        times = [r["process_time_min"] for r in mine]
        rms_ = [r["rms_ca_nm"] for r in mine]
        assert times == sorted(times) and rms_ == sorted(rms_, reverse=True)
        # The front's last point is the best row's.
        best = [r for r in rows if r["stage_v_max_mm_s"] == lim.v_max_mm_s][0]
        assert rms_[-1] == best["rms_ca_nm"]
