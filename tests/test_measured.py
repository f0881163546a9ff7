"""Figuring a measured part: masked, non-square maps, piston/tilt, the machine as a parameter."""

import numpy as np
import pytest
import xarray as xr
from test_figuring2d import InlineExecutor, must_not_run, standin_optimize_line

from vsibf.core import (
    GAUSS_AREA_PER_FWHM,
    NUDT_2025,
    fastest_move,
    full_range_time_s,
    limits_full_range_in,
)
from vsibf.core.machines import TABLE1_MACHINE
from vsibf.maps import (
    APERTURE_COORD,
    circular_mask,
    masked_rough_surface,
    random_rough_surface,
    rms,
)
from vsibf.maps.aperture import fit_plane
from vsibf.pipeline import case as f2
from vsibf.pipeline import (
    measured_maps,
    measured_table,
    moves_table,
    programs_table,
    synthetic_measured_map,
)
from vsibf.pipeline.casefiles import load_unit_maps, save_case_maps
from vsibf.pipeline.measured import MEASURED_COLUMNS
from vsibf.prediction.etchrate import etch_rate_closed_form, etch_rate_grid
from vsibf.prediction.predict import predict_programming, predicted_map
from vsibf.programming import scan as pg


def run(surface, spec, settings, optimizer=standin_optimize_line):
    return f2.run_case(
        surface, spec, settings, optimizer=optimizer, executor=InlineExecutor(), progress=False
    )


NUDT_8MM = f2.FiguringSettings(limits=NUDT_2025, phi0_mm=8.0, pad_mm=8.0, remove_piston_tilt=True)


@pytest.fixture(scope="module")
def round_part():
    # 40 mm disc in a 44 mm field, 1 mm pixels, with a planted alignment tilt.
    return synthetic_measured_map(
        2, diameter_mm=40.0, field_mm=44.0, pixel_mm=1.0, rms_nm=5.0, corr_length_mm=10.0,
        piston_nm=7.0, tilt_x1_urad=0.3, tilt_x2_urad=-0.2,
    )  # fmt: skip


@pytest.fixture(scope="module")
def round_result(round_part):
    return run(round_part, f2.CaseSpec("round", 2, 8.0, crossed=True, margin_mm=8.0), NUDT_8MM)


# --------------------------------------------------------------------------- masked round part


def test_masked_round_part_metrics_on_the_aperture_only(round_part, round_result):
    res = round_result
    ap = res.aperture
    # The programmed grid is the aperture's bounding box padded by pad_mm = 8 mm.
    assert res.desired.shape == (40 + 16, 40 + 16)
    assert ap.sum() == np.isfinite(round_part.values).sum()
    pred = res.predicted.transpose("x1", "x2").values
    assert np.isfinite(pred[ap]).all() and np.isfinite(res.desired.values).all()
    err = res.error
    assert APERTURE_COORD in err.coords
    # A measured part's predicted and error maps are NaN off the clear aperture (issue 18).
    assert (~ap).sum() > 0
    assert np.isnan(pred[~ap]).all() and np.isnan(err.transpose("x1", "x2").values[~ap]).all()
    # The unit maps keep the whole programmed grid (the etch-rate fit needs them).
    assert np.isfinite(res.unit_maps[0].values).all()
    m = res.metrics()
    e = err.values[ap]
    assert m["rms_whole_nm"] == pytest.approx(np.std(e), rel=1e-12)
    assert m["pv_whole_nm"] == pytest.approx(np.ptp(e), rel=1e-12)
    # Whatever happens outside the aperture does not count.
    spoiled = res.desired.copy(data=np.where(ap, res.desired.values, 1e6))
    from dataclasses import replace

    assert replace(res, desired=spoiled).metrics() == m
    # Default centre of a masked part: the aperture eroded by 0.1 x its extent (4 mm).
    assert res.centre_size_mm is None and res.centre_margin_mm == pytest.approx(4.0)
    # Figuring helps on the aperture (stand-in optimiser: constant speed, plateau inverse).
    assert m["rms_whole_nm"] < 0.7 * res.initial_metrics()["rms_whole_nm"]


def test_piston_and_tilt_removed_and_reported(round_part, round_result):
    info = round_result.piston_tilt
    # Linear: the fitted plane is the planted one plus the random surface's own plane.
    z0 = synthetic_measured_map(
        2, diameter_mm=40.0, field_mm=44.0, pixel_mm=1.0, rms_nm=5.0, corr_length_mm=10.0
    )
    own = fit_plane(z0)
    assert info["tilt_x1_urad"] == pytest.approx(own["tilt_x1_per_mm"] + 0.3, abs=1e-9)
    assert info["tilt_x2_urad"] == pytest.approx(own["tilt_x2_per_mm"] - 0.2, abs=1e-9)
    assert info["piston_nm"] == pytest.approx(own["piston"] + 7.0, abs=1e-9)
    # The map figured has no tilt left on the aperture.
    d = round_result.desired.where(round_result.desired[APERTURE_COORD])
    left = fit_plane(d)
    assert abs(left["tilt_x1_per_mm"]) < 1e-9 and abs(left["tilt_x2_per_mm"]) < 1e-9
    row = measured_table([round_result], [round_part]).iloc[0]
    assert list(measured_table([round_result]).columns) == list(MEASURED_COLUMNS)
    assert row["tilt_x1_urad"] == pytest.approx(info["tilt_x1_urad"])
    assert row["rms_measured_nm"] > row["rms_initial_nm"]  # the tilt was part of the measurement
    assert row["rms_residual_nm"] < row["rms_initial_nm"]
    assert row["process_time_min"] >= row["scan_time_min"] > 0
    ds = round_result.to_dataset()
    assert ds.attrs["removed_tilt_x1_urad"] == pytest.approx(info["tilt_x1_urad"])


def test_without_tilt_removal_nothing_is_reported(round_part):
    st = f2.FiguringSettings(limits=NUDT_2025, phi0_mm=8.0)
    res = f2.build_programmings(round_part, f2.CaseSpec("r", 2, 8.0, margin_mm=8.0), st)
    # Without removal the desired map keeps the tilt: its plane is the fitted one.
    d = res[0].where(res[0][APERTURE_COORD])
    assert fit_plane(d)["tilt_x1_per_mm"] == pytest.approx(fit_plane(round_part)["tilt_x1_per_mm"])
    # The desired map's minimum over the aperture is the piston.
    assert float(d.min()) == pytest.approx(res[2])


def test_case_maps_round_trip_with_the_aperture(round_result, tmp_path):
    p = save_case_maps(round_result, tmp_path / "maps.nc")
    with xr.open_dataset(p, engine="scipy") as ds:
        ap = ds[APERTURE_COORD].transpose("x1", "x2").values
        assert ap.dtype == bool
        np.testing.assert_array_equal(ap, round_result.aperture)
        desired, maps = load_unit_maps(p)
    assert len(maps) == 2 and APERTURE_COORD in desired.coords
    mp = measured_maps(round_result)
    f = tmp_path / "m.nc"
    mp.to_netcdf(f, engine="scipy")
    with xr.open_dataset(f, engine="scipy") as back:
        res = back["residual_nm"].values
        assert np.isnan(res[~round_result.aperture]).all()
        assert np.isfinite(res[round_result.aperture]).all()
        assert abs(np.nanmean(res)) < 1e-4  # CA mean removed


def test_programs_table_lists_every_line(round_result):
    t = programs_table(round_result)
    assert len(t) == round_result.n_lines and set(t["programming"]) == {1, 2}
    assert (t["phi1_min_mm"] >= 1.0 - 1e-12).all() and (t["phi1_max_mm"] <= 8.0 + 1e-12).all()
    assert t["duration_s"].sum() == pytest.approx(round_result.total_time_s)
    assert moves_table(round_result).empty  # the stand-in has no motor program


def test_aperture_only_etch_rate_fit(round_result):
    # Values outside the aperture do not move the closed form; inside they do.
    d = round_result.desired
    ap = round_result.aperture
    rates, rmsd = etch_rate_closed_form(d, round_result.unit_maps)
    spoiled = d.copy(data=np.where(ap, d.values, -50.0))
    assert np.allclose(etch_rate_closed_form(spoiled, round_result.unit_maps)[0], rates)
    A = np.stack([m.transpose("x1", "x2").values[ap] for m in round_result.unit_maps], axis=1)
    ref = np.linalg.lstsq(A, d.values[ap], rcond=None)[0]
    np.testing.assert_allclose(rates, ref, rtol=1e-8)
    g = etch_rate_grid(spoiled, *round_result.unit_maps, [rates[0]], [rates[1]])
    assert float(g.values[0, 0]) == pytest.approx(rmsd, rel=1e-9)


# --------------------------------------------------------------------------- full maps unchanged


def test_full_square_map_gives_todays_table2_rows():
    # Rows computed with the pipeline before this change (same stand-in optimiser).
    z = random_rough_surface(40, 80.0, 3.0, 20.0, seed=4)
    today = {
        "c1": (1.7529502915195347, 8.668774504207327, 1.8590090783001196, 8.668774504207327,
               1.4746637860824268, 6.697707842813651, 6.6724563923310445),
        "d": (0.9184134172364283, 5.042994741424316, 1.0174104106858946, 5.042994741424316,
              0.7088374853620052, 3.178278799398687, 10.40768487223725),
    }  # fmt: skip
    specs = [
        f2.CaseSpec("c1", 2, 24.0, crossed=True),
        f2.CaseSpec("d", 2, 24.0, method="deconvolution", fine_tune=True, crossed=True),
    ]
    for spec in specs:
        row = run(z, spec, f2.FiguringSettings(), standin_optimize_line).row()
        got = tuple(row[k] for k in f2.TABLE2_COLUMNS[4:])
        np.testing.assert_allclose(got, today[spec.name], rtol=1e-10)


# --------------------------------------------------------------------------- non-square maps


def test_crossed_prediction_keeps_every_row_on_a_non_binary_pitch():
    # 100 x 100 cells of 0.52 mm: turning a quarter and back rounds the coordinates, and
    # xarray then silently drops misaligned rows when the maps are added (30 of 100 lost).
    z = random_rough_surface(100, 52.0, 2.0, 12.0, seed=1)
    d = z - float(z.min()) + 1.0
    progs = pg.program(d, 8.0, 2, crossed=True, margin_mm=8.0)
    turned = pg.unrotate_quarter(pg.rotate_quarter(d))
    lost = (d + turned).sizes["x1"] * (d + turned).sizes["x2"]
    assert lost < d.size  # the rounding this guards against is real on this grid
    maps = []
    for p in progs:
        x1 = pg.map_coords(p.depth)[0]
        trajs = [
            standin_optimize_line(
                x1, p.target_etching_time_s.values[ln.index], phi2_mm=8.0, v_scan_mm_s=2.0,
                start_mm=ln.start_mm, end_mm=ln.end_mm, direction=ln.direction, dt_s=0.5,
            )
            for ln in p.path.lines
        ]  # fmt: skip
        maps.append(predict_programming(p, trajs, 36.0))
    for m in maps:
        np.testing.assert_array_equal(m.x1.values, d.x1.values)
        np.testing.assert_array_equal(m.x2.values, d.x2.values)
    total = predicted_map(maps, [1.0, 1.0])
    assert total.shape == (100, 100) and np.isfinite(total.values).all()


@pytest.mark.parametrize("crossed", [False, True])
def test_non_square_full_and_masked_maps_run(crossed):
    z = random_rough_surface(30, 60.0, 2.0, 15.0, seed=5).isel(x2=slice(0, 22))  # 60 x 44 mm
    st = f2.FiguringSettings(piston_nm=2.0)
    spec = f2.CaseSpec("ns", 2, 12.0, crossed=crossed, margin_mm=12.0)
    res = run(z, spec, st, standin_optimize_line)
    assert res.predicted.shape == (30, 22) and np.isfinite(res.predicted.values).all()
    assert res.metrics()["rms_whole_nm"] < rms(z.values)
    # An elliptical aperture on a non-square grid.
    x1, x2 = z.x1.values, z.x2.values
    ell = ((x1[:, None] - 30) / 26) ** 2 + ((x2[None, :] - 22) / 18) ** 2 <= 1
    zm = z.where(xr.DataArray(ell, dims=("x1", "x2"), coords={"x1": x1, "x2": x2}))
    res = run(zm, spec, f2.FiguringSettings(pad_mm=12.0), standin_optimize_line)
    ap = res.aperture
    assert ap.sum() == ell.sum()
    assert np.isfinite(res.predicted.values[ap]).all()
    assert res.metrics()["rms_whole_nm"] < rms(zm.values)


def test_non_square_crossed_too_wide_fails_up_front():
    # 60 x 20 mm strip: W = 24 fits along x1 but not along x2 (nor, crossed, along x1's turn).
    z = random_rough_surface(30, 60.0, 2.0, 15.0, seed=5).isel(x2=slice(0, 10))
    for crossed in (False, True):
        with pytest.raises(ValueError, match="width_mm=24.0 is larger than the part"):
            run(z, f2.CaseSpec("w", 2, 24.0, crossed=crossed), f2.FiguringSettings(), must_not_run)
    # Crossed on a 60 x 30 mm part with W = 40: fits neither way round -> names x2 first;
    # with W = 28 on a 30 x 60 part crossed it fails along x1 (the turned frame).
    z2 = random_rough_surface(30, 60.0, 2.0, 15.0, seed=5).isel(x1=slice(0, 14))  # 28 x 60
    with pytest.raises(ValueError, match="along x1.*crossed"):
        run(z2, f2.CaseSpec("w", 2, 36.0, crossed=True), f2.FiguringSettings(), must_not_run)
    with pytest.raises(ValueError, match="width_mm"):
        f2.run_cases(
            z2,
            [f2.CaseSpec("ok", 2, 12.0), f2.CaseSpec("w", 2, 36.0, crossed=True)],
            optimizer=must_not_run,
            executor=InlineExecutor(),
            progress=False,
        )


# --------------------------------------------------------------------------- the machine


def test_full_range_limits_take_the_stated_time():
    lim = limits_full_range_in(0.45, 1.0, 20.0)
    assert (lim.phi_min_mm, lim.phi_max_mm) == (1.0, 20.0)
    # The motion module's minimum-time move over the full range (at the limits).
    move = fastest_move(0.0, 0.0, lim.mm_to_steps(19.0), lim)
    assert move.move_time_s >= 0.45 * (1 - 1e-9)  # never faster than the trapezoid assumed
    assert full_range_time_s(lim) == pytest.approx(0.45, rel=1e-12)
    assert full_range_time_s(NUDT_2025) == pytest.approx(0.45, rel=1e-12)
    assert full_range_time_s(TABLE1_MACHINE) == pytest.approx(75.0, rel=1e-12)
    tri = limits_full_range_in(2.0, 3.0, 7.0, cruise_fraction=0.0)
    # Triangular: peak speed 2 D / t, acceleration 4 D / t^2 (mm).
    assert tri.v_max_mm_s == pytest.approx(4.0) and tri.a_max_mm_s2 == pytest.approx(4.0)
    with pytest.raises(ValueError, match="phi_max_mm"):
        limits_full_range_in(0.45, 5.0, 5.0)


@pytest.mark.parametrize(
    "settings_kw, spec_kw, name",
    [
        ({"phi0_mm": 25.0}, {}, "phi0_mm=25.0"),
        ({"phi0_mm": 1.0}, {}, "phi0_mm=1.0"),
        ({"phi0_mm": 8.0}, {"width_mm": 10.0}, "width_mm=10.0.*phi0_mm=8"),
        ({"phi0_mm": 8.0}, {"width_mm": 0.8}, "width_mm=0.8.*aperture range"),
        ({"phi0_mm": 8.0, "pad_mm": 9.0}, {}, "pad_mm=9.0"),
        ({"phi0_mm": 8.0, "extension": "cubic"}, {}, "extension"),
        ({"phi0_mm": 8.0, "centre_margin_mm": 30.0}, {}, "centre region"),
        ({"phi0_mm": 8.0, "centre_margin_mm": 3.0, "centre_size_mm": 20.0}, {}, "not both"),
    ],
)
def test_machine_and_case_checked_before_any_line(round_part, settings_kw, spec_kw, name):
    args = {"name": "bad", "layers": 2, "width_mm": 8.0, "margin_mm": 8.0} | spec_kw
    with pytest.raises(ValueError, match=name):
        st = f2.FiguringSettings(limits=NUDT_2025, **settings_kw)
        run(round_part, f2.CaseSpec(**args), st, must_not_run)


def test_an_8mm_beam_on_a_1_to_20mm_device(round_part, round_result):
    st = NUDT_8MM
    assert st.phi0_eff_mm == 8.0 and st.line_limits.phi_max_mm == 8.0
    assert st.floor_ratio == pytest.approx(1.5 * (1 / 8) ** 2 / 0.9)
    assert round_result.limits.phi_max_mm == 8.0  # what the lines were optimised with
    for ts in round_result.trajectories:
        for tr in ts:
            assert tr.phi1_mm.min() >= 1.0 - 1e-12 and tr.phi1_mm.max() <= 8.0 + 1e-12
    # Eq. 6 with phi0 = 8 mm: the speed follows the largest target of the case.
    tmax = max(float(p.target_etching_time_s.max()) for p in round_result.programmings)
    v = np.concatenate(round_result.v_scan_mm_s)
    assert v[0] == pytest.approx(0.9 * GAUSS_AREA_PER_FWHM * 8.0 / tmax, rel=1e-12)
    # Every programmed target stays above the reachable floor of the 1 mm aperture.
    T = np.concatenate([p.target_etching_time_s.values.ravel() for p in round_result.programmings])
    assert T.min() >= st.floor_ratio * tmax * (1 - 1e-9)
    # The default (Table 1) machine is unchanged: phi0 = 36 mm.
    assert f2.FiguringSettings().phi0_eff_mm == 36.0


def test_masked_disc_mask_matches_circular_mask():
    z = masked_rough_surface(44, 44.0, 5.0, 10.0, 2, diameter_mm=40.0)
    np.testing.assert_array_equal(
        np.isfinite(z.values), circular_mask(z.x1.values, z.x2.values, 40.0)
    )
