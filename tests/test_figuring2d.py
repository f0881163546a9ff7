import concurrent.futures as cf

import numpy as np
import pytest
import xarray as xr

from vsibf.core import (
    GAUSS_AREA_PER_FWHM,
    MachineLimits,
    beam_scanning_velocity,
    etching_time,
    normalized_removal_2d,
)
from vsibf.core.paper import PAPER_TABLE2
from vsibf.maps import random_rough_surface
from vsibf.pipeline import case as f2
from vsibf.pipeline.linejobs import LineOptimizationError, optimize_lines
from vsibf.prediction import SampledLine, SampledTrajectory
from vsibf.prediction.etchrate import etch_rate_closed_form, etch_rate_grid, grid_quadratic_optimum
from vsibf.prediction.predict import line_etching_profile, predict_programming, predicted_map
from vsibf.programming import scan as pg

# --------------------------------------------------------------------------- stand-in optimiser


def standin_optimize_line(
    s_mm,
    target_etching_time_s,
    *,
    phi2_mm,
    phi0_mm=None,
    limits=None,
    v_scan_mm_s=None,
    r=0.9,
    max_iter=240,
    start_mm=None,
    end_mm=None,
    direction=+1,
    dt_s=2.0,
):
    """Constant speed, ``phi1(s) = clip(sqrt(T v phi0^2 / (1.0645 phi2)))`` (plateau inverse)."""
    limits = MachineLimits() if limits is None else limits
    s = np.asarray(s_mm, float)
    T = np.asarray(target_etching_time_s, float)
    phi0 = limits.phi_max_mm if phi0_mm is None else phi0_mm
    v = beam_scanning_velocity(T, phi2_mm, phi0, r) if v_scan_mm_s is None else v_scan_mm_s
    start = s[0] - 30 if start_mm is None else start_mm
    end = s[-1] + 30 if end_mm is None else end_mm
    assert direction * (end - start) > 0
    L = abs(end - start)
    t = np.linspace(0, L / v, max(2, int(np.ceil(L / v / dt_s)) + 1))
    c = start + direction * v * t
    phi_s = np.clip(
        np.sqrt(T * v * phi0**2 / (GAUSS_AREA_PER_FWHM * phi2_mm)),
        limits.phi_min_mm,
        limits.phi_max_mm,
    )
    p = np.interp(c, s, phi_s)
    et = etching_time(s, t, c, p, phi2=phi2_mm, phi0=phi0)
    return SampledLine(t, c, p, rmsd_s=float(np.sqrt(np.mean((et - T) ** 2))))


def failing_optimizer(s_mm, target, **kw):
    if kw["direction"] == -1:
        raise RuntimeError("boom")
    return standin_optimize_line(s_mm, target, **kw)


def must_not_run(*a, **k):
    raise AssertionError("the optimiser must not be called")


class InlineExecutor(cf.Executor):
    """Runs jobs at submission (deterministic, no processes)."""

    def submit(self, fn, *args, **kwargs):
        f = cf.Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except Exception as exc:  # noqa: BLE001
            f.set_exception(exc)
        return f


@pytest.fixture(scope="module")
def surface():
    return random_rough_surface(30, 90.0, 3.0, 20.0, seed=4)


# --------------------------------------------------------------------------- prediction


def brute_force_removal(x1, x2, traj, *, along_x1, line_c, phi2, phi0, n=3001):
    """``integral over t of B_n(x1, x2; t) dt`` by a fine trapezoid rule (eq. 2 directly)."""
    t = np.linspace(traj.t_s[0], traj.t_s[-1], n)
    c = np.interp(t, traj.t_s, traj.center_mm)
    p = np.interp(t, traj.t_s, traj.phi1_mm)
    X1, X2 = np.meshgrid(x1, x2, indexing="ij")
    w = np.full(n, t[1] - t[0])
    w[0] = w[-1] = w[0] / 2
    out = np.zeros(X1.shape)
    for k in range(n):
        if along_x1:
            out += w[k] * normalized_removal_2d(X1, X2, c[k], line_c, p[k], phi2, phi0)
        else:  # crossed line: moves along x2 at x1 = line_c, variable aperture along x2
            out += w[k] * normalized_removal_2d(X2, X1, c[k], line_c, p[k], phi2, phi0)
    return out


def test_separable_prediction_equals_brute_force_2d_quadrature():
    z = random_rough_surface(12, 48.0, 2.0, 16.0, seed=1)
    d = z - float(z.min()) + 1.0
    lim = MachineLimits()
    for crossed in (False, True):
        progs = pg.program(d, 24.0, 2, crossed=crossed, margin_mm=12.0)
        for prog in progs:
            trajs = [
                standin_optimize_line(
                    pg.map_coords(prog.depth)[0],
                    prog.target_etching_time_s.values[ln.index],
                    phi2_mm=24.0,
                    limits=lim,
                    v_scan_mm_s=2.0,
                    start_mm=ln.start_mm,
                    end_mm=ln.end_mm,
                    direction=ln.direction,
                    dt_s=0.1,
                )
                for ln in prog.path.lines
            ]
            got = predict_programming(prog, trajs, 36.0)
            x1, x2 = d.x1.values, d.x2.values
            ref = np.zeros((x1.size, x2.size))
            for ln, tr in zip(prog.path.lines, trajs):
                if not prog.rotated:
                    ref += brute_force_removal(
                        x1, x2, tr, along_x1=True, line_c=ln.center_mm, phi2=24.0, phi0=36.0
                    )
                else:
                    # Turned frame: u1 = x2 (along the line), u2 = L - x1 (the line's position).
                    ref += brute_force_removal(
                        x1, x2, tr, along_x1=False, line_c=48.0 - ln.center_mm, phi2=24.0, phi0=36.0
                    )
            np.testing.assert_allclose(got.transpose("x1", "x2").values, ref, rtol=2e-4)


# --------------------------------------------------------------------------- cases


def test_flat_map_figures_to_flat_residual():
    z = random_rough_surface(16, 64.0, 1.0, 16.0, seed=0) * 0.0
    st = f2.FiguringSettings(piston_nm=10.0)
    for crossed in (False, True):
        spec = f2.CaseSpec("flat", 2, 20.0, crossed=crossed, margin_mm=80.0)
        res = f2.run_case(
            z, spec, st, optimizer=standin_optimize_line, executor=InlineExecutor(), progress=False
        )
        err = res.error.values
        np.testing.assert_allclose(res.desired.values, 10.0)
        assert np.ptp(err) < 1e-4 * 10.0
        assert abs(err.mean()) < 0.02 * 10.0  # stand-in meets plateau times up to clipping
        assert res.metrics()["rms_whole_nm"] < 1e-4


def test_run_case_row_time_and_columns(surface):
    spec = f2.CaseSpec("c", 2, 24.0, crossed=True, margin_mm=30.0)
    res = f2.run_case(
        surface, spec, optimizer=standin_optimize_line, executor=InlineExecutor(), progress=False
    )
    row = res.row()
    assert list(row) == list(f2.TABLE2_COLUMNS)
    assert row["crossed"] is True and row["layers"] == 2
    v = np.concatenate(res.v_scan_mm_s)
    assert np.allclose(v, v[0])  # global speed
    paths = np.concatenate([p.path.path_lengths_mm for p in res.programmings])
    assert row["total_time_min"] == pytest.approx(np.sum(paths / v) / 60)
    assert paths[0] == pytest.approx(90.0 + 60.0)
    # Eq. 6 speed from the largest programmed target of both programmings.
    tmax = max(float(p.target_etching_time_s.max()) for p in res.programmings)
    assert v[0] == pytest.approx(0.9 * GAUSS_AREA_PER_FWHM * 24.0 / tmax)
    assert 0 < row["rms_centre_nm"] < 3.0
    ds = res.to_dataset()
    assert {"unit_map_1_nm", "unit_map_2_nm", "predicted_nm"} <= set(ds.data_vars)
    np.testing.assert_allclose(
        ds.predicted_nm.values, (ds.unit_map_1_nm + ds.unit_map_2_nm).values, rtol=1e-5
    )


def test_per_line_speed_cuts_time_and_piston_keeps_targets_reachable(surface):
    st = f2.FiguringSettings()
    g = f2.CaseSpec("g", 2, 24.0)
    pl = f2.CaseSpec("p", 2, 24.0, speed="per_line")
    rg = f2.run_case(
        surface, g, st, optimizer=standin_optimize_line, executor=InlineExecutor(), progress=False
    )
    rp = f2.run_case(
        surface, pl, st, optimizer=standin_optimize_line, executor=InlineExecutor(), progress=False
    )
    assert rp.total_time_s < rg.total_time_s
    for res in (rg, rp):
        T = res.programmings[0].target_etching_time_s.values
        ref = T.max() if res.spec.speed == "global" else T.max(axis=1, keepdims=True)
        assert np.all(T >= st.floor_ratio * ref * (1 - 1e-9))
        assert res.piston_nm >= 0


def test_deconvolution_case_beats_belt_programming(surface):
    belt = f2.build_programmings(surface, f2.CaseSpec("b", 2, 24.0), f2.FiguringSettings())
    dec = f2.build_programmings(
        surface, f2.CaseSpec("d", 2, 24.0, method="deconvolution"), f2.FiguringSettings()
    )
    x1, x2 = pg.map_coords(belt[0])
    sup = pg.superpose_lines(belt[1][0].target_etching_time_s.values, x2, belt[1][0].path, 1.0)
    e_belt = np.sqrt(np.mean((sup - belt[0].values) ** 2))
    e_dec = np.sqrt(np.mean((dec[1][0].programmed.values - dec[0].values) ** 2))
    assert e_dec < 0.5 * e_belt


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"layers": 3}, "layers"),
        ({"width_mm": 120.0}, "width_mm"),
        ({"margin_mm": 5.0}, "margin_mm"),
    ],
)
def test_bad_input_rejected_before_optimising(surface, kw, name):
    args = {"name": "bad", "layers": 2, "width_mm": 24.0, "margin_mm": 30.0} | kw
    with pytest.raises(ValueError, match=name):
        spec = f2.CaseSpec(**args)
        f2.run_case(
            surface, spec, optimizer=must_not_run, executor=InlineExecutor(), progress=False
        )
    with pytest.raises(ValueError, match=name):
        specs = [f2.CaseSpec("ok", 2, 24.0), f2.CaseSpec(**args)]
        f2.run_cases(
            surface, specs, optimizer=must_not_run, executor=InlineExecutor(), progress=False
        )


# --------------------------------------------------------------------------- parallel lines


def _jobs(surface):
    desired, progs, _ = f2.build_programmings(
        surface, f2.CaseSpec("j", 2, 24.0), f2.FiguringSettings()
    )
    return f2.line_jobs(
        progs,
        f2._speeds(progs, f2.CaseSpec("j", 2, 24.0), f2.FiguringSettings()),
        f2.FiguringSettings(),
    )


def test_process_pool_threads_and_inline_agree(surface):
    jobs = _jobs(surface)
    inline = optimize_lines(
        jobs, optimizer=standin_optimize_line, executor=InlineExecutor(), progress=False
    )
    with cf.ThreadPoolExecutor(2) as ex:
        threads = optimize_lines(jobs, optimizer=standin_optimize_line, executor=ex, progress=False)
    pool = optimize_lines(
        jobs, optimizer=standin_optimize_line, progress=False
    )  # default process pool
    assert set(inline) == set(pool) == {j.key for j in jobs}
    for k in inline:
        np.testing.assert_array_equal(inline[k].phi1_mm, threads[k].phi1_mm)
        np.testing.assert_array_equal(inline[k].phi1_mm, pool[k].phi1_mm)


def test_failed_lines_are_named_and_finished_ones_kept(surface, tmp_path):
    jobs = _jobs(surface)
    part = tmp_path / "build" / "partial_case.nc"
    with pytest.raises(LineOptimizationError, match=r"line 1: RuntimeError: boom") as info:
        optimize_lines(
            jobs,
            optimizer=failing_optimizer,
            executor=InlineExecutor(),
            progress=False,
            partial_path=part,
            desc="case x",
        )
    assert str(part) in str(info.value)
    ds = xr.open_dataset(part, engine="scipy")
    n_ok = sum(j.direction == 1 for j in jobs)
    assert ds.sizes["line"] == n_ok and sorted(info.value.failed) == [
        j.key for j in jobs if j.direction == -1
    ]
    assert set(ds.line_index.values.tolist()) == {j.key[1] for j in jobs if j.direction == 1}
    ds.close()


# --------------------------------------------------------------------------- etch-rate tuning


def test_closed_form_etch_rate_equals_grid_optimum():
    rng = np.random.default_rng(3)
    x = np.arange(40.0)
    m1 = pg.make_map(rng.uniform(5, 10, (40, 40)), x, x, "m1")
    m2 = pg.make_map(0.6 * m1.values + rng.uniform(0, 4, (40, 40)), x, x, "m2")
    desired = 1.3 * m1 + 0.8 * m2 + pg.make_map(rng.normal(0, 0.2, (40, 40)), x, x, "n")
    rates, rmsd = etch_rate_closed_form(desired, [m1, m2])
    assert rates == pytest.approx([1.3, 0.8], abs=0.05)
    g = etch_rate_grid(desired, m1, m2, np.linspace(1.0, 1.6, 31), np.linspace(0.5, 1.1, 25))
    i, j = np.unravel_index(int(np.argmin(g.values)), g.shape)
    assert 0 < i < g.shape[0] - 1 and 0 < j < g.shape[1] - 1  # inside the grid
    step1, step2 = 0.02, 0.025
    assert (
        abs(g.rate1_nm_s.values[i] - rates[0]) <= 2 * step1
        and abs(g.rate2_nm_s.values[j] - rates[1]) <= 2 * step2
    )
    assert rmsd <= float(g.min()) + 1e-12
    q1, q2, qr = grid_quadratic_optimum(g)
    assert (q1, q2) == pytest.approx(tuple(rates), rel=1e-6)
    assert qr == pytest.approx(rmsd, rel=1e-6)
    # Direct evaluation at one grid point.
    res = desired - g.rate1_nm_s.values[3] * m1 - g.rate2_nm_s.values[5] * m2
    assert float(g.values[3, 5]) == pytest.approx(float(np.sqrt((res**2).mean())), rel=1e-12)


def test_fine_tune_never_worse_than_programmed_rate(surface):
    st = f2.FiguringSettings()
    a = f2.run_case(
        surface,
        f2.CaseSpec("a", 2, 24.0, crossed=True),
        st,
        optimizer=standin_optimize_line,
        executor=InlineExecutor(),
        progress=False,
    )
    b = f2.run_case(
        surface,
        f2.CaseSpec("b", 2, 24.0, crossed=True, fine_tune=True),
        st,
        optimizer=standin_optimize_line,
        executor=InlineExecutor(),
        progress=False,
    )
    rmsd = lambda r: float(np.sqrt((r.error**2).mean()))  # noqa: E731
    assert rmsd(b) <= rmsd(a) + 1e-12
    assert b.total_time_s == pytest.approx(a.total_time_s)
    # Refitting the rates of a finished case gives the same as fine-tuning while running.
    c = f2.fine_tuned(a)
    assert c.spec.name == "a fine-tuned" and np.all(c.rates_nm_s >= 0)
    np.testing.assert_allclose(c.rates_nm_s, b.rates_nm_s, rtol=1e-9)
    np.testing.assert_allclose(c.predicted.values, b.predicted.values, rtol=1e-9)
    assert c.total_time_s == a.total_time_s and a.spec.name == "a"


def test_nonnegative_closed_form():
    x = np.arange(20.0)
    rng = np.random.default_rng(1)
    m1 = pg.make_map(rng.uniform(1, 2, (20, 20)), x, x, "m1")
    m2 = pg.make_map(rng.uniform(1, 2, (20, 20)), x, x, "m2")
    desired = 1.5 * m1 - 0.3 * m2
    free, _ = etch_rate_closed_form(desired, [m1, m2])
    assert free == pytest.approx([1.5, -0.3])
    nn, r_nn = etch_rate_closed_form(desired, [m1, m2], nonnegative=True)
    assert nn[1] == 0.0 and nn[0] > 0
    best1 = float((desired * m1).sum() / (m1 * m1).sum())  # 1-parameter least squares
    assert nn[0] == pytest.approx(best1)


def test_compare_with_paper_table():
    import pandas as pd

    t = pd.DataFrame(
        [
            {
                **{"case": "case 2"},
                **{
                    k: 2 * v if isinstance(v, float) else v
                    for k, v in PAPER_TABLE2["case 2"].items()
                },
            }
        ]
    )
    c = f2.compare_with_paper(t[list(f2.TABLE2_COLUMNS)])
    assert list(c.columns) == ["case", "quantity", "ours", "paper", "ratio"]
    np.testing.assert_allclose(c["ratio"], 2.0)


# --------------------------------------------------------------------------- jobs, executors


def test_line_job_passes_the_line_and_the_case_options(surface):
    import inspect

    from vsibf.line import DivisionOptions, line_problem, optimize_line
    from vsibf.pipeline.linejobs import LineOptions, optimize_line_job

    division = DivisionOptions(shoulder_slope_ratio=0.5)
    st = f2.FiguringSettings(optimizer_options={"division": division})
    jobs = f2.line_jobs(*_progs_speeds(surface, st), st)
    kw = jobs[0].kwargs()
    # Each keyword is a named one of the default optimiser's line part (line_problem's) or
    # optimize_line's: nothing is dropped or invented.
    line_part = set(inspect.signature(optimize_line_job).parameters) - {"solve_kwargs"}
    assert line_part <= set(inspect.signature(line_problem).parameters)
    assert set(kw) <= line_part | set(inspect.signature(optimize_line).parameters) - {"problem"}
    assert kw["division"] is division and kw["max_iter"] == st.max_iter
    assert kw["direction"] == jobs[0].direction and kw["v_scan_mm_s"] == jobs[0].v_scan_mm_s
    assert all(j.options is jobs[0].options for j in jobs)  # one options object per case
    with pytest.raises(ValueError, match="extra must not repeat"):
        LineOptions(extra={"max_iter": 3})


def _progs_speeds(surface, st):
    spec = f2.CaseSpec("j", 2, 24.0)
    _, progs, _ = f2.build_programmings(surface, spec, st)
    return progs, f2._speeds(progs, spec, st)


def test_default_line_job_is_line_problem_then_optimize_line():
    from vsibf.line import DivisionOptions, line_problem, optimize_line
    from vsibf.pipeline.linejobs import LineJob, LineOptions, default_optimizer, run_line_job

    s = np.arange(0.0, 60.5, 1.0)
    T = 8.0 + 2.0 * np.cos(2 * np.pi * s / 60.0)
    division = DivisionOptions(shoulder_slope_ratio=0.5)
    solve_kw = {"method": "gps", "warn_relative_rmsd": 1.0}  # 3 iterations do not reach it
    options = LineOptions(max_iter=3, extra={"division": division, **solve_kw})
    job = LineJob((0, 1), s, T, 24.0, 1.5, -20.0, 80.0, 1, options)
    got = run_line_job(default_optimizer(), job)
    ref = optimize_line(
        line_problem(
            s, T, phi2_mm=24.0, v_scan_mm_s=1.5, start_mm=-20.0, end_mm=80.0, division=division
        ),
        max_iter=3,
        **solve_kw,
    )
    assert got.search.method == "gps" and got.search.nit <= 3
    # The same problem and solve: the same trajectory to the last bit.
    np.testing.assert_array_equal(got.phi1_mm, ref.phi1_mm)
    np.testing.assert_array_equal(got.search.x, ref.search.x)
    assert got.start_mm == pytest.approx(-20.0, abs=0) and got.end_mm == pytest.approx(80.0, abs=0)


def test_real_trajectory_is_a_sampled_trajectory():
    from vsibf.line import line_problem, optimize_line

    s = np.arange(0.0, 60.5, 1.0)
    tr = optimize_line(line_problem(s, np.full(s.size, 10.0), phi2_mm=24.0), max_iter=2)
    assert isinstance(tr, SampledTrajectory)
    line = SampledLine(tr.t_s, tr.center_mm, tr.phi1_mm)
    np.testing.assert_allclose(
        line_etching_profile(line, s, 24.0, 36.0), tr.etching_time_s, rtol=1e-12
    )
    with pytest.raises(ValueError, match="t_s must be strictly increasing"):
        SampledLine(tr.t_s[::-1], tr.center_mm, tr.phi1_mm)
    with pytest.raises(ValueError, match="rates_nm_s"):
        predicted_map([pg.make_map(np.ones((2, 2)), [0, 1], [0, 1], "m")], [1.0, 2.0])


def test_prediction_reuses_a_lines_own_etching_time_only_when_it_is_the_same_call():
    # A LineTrajectory carries eq. 4 on its grid; the prediction takes it (the same bits as
    # computing it again) where grid, apertures and cutoff are the prediction's, else computes.
    import dataclasses

    from vsibf.line import line_problem, optimize_line
    from vsibf.prediction.predict import _line_profile

    s = np.arange(0.0, 60.5, 1.0)
    tr = optimize_line(line_problem(s, np.full(s.size, 10.0), phi2_mm=24.0), max_iter=2)
    line = SampledLine(tr.t_s, tr.center_mm, tr.phi1_mm)
    fresh = line_etching_profile(line, s, 24.0, tr.phi0_mm)
    assert np.array_equal(fresh, tr.etching_time_s)  # the same call: the same bits
    assert np.array_equal(_line_profile(tr, s, 24.0, tr.phi0_mm), fresh)
    # Marked: another grid, width, beam or an unknown cutoff is computed, not taken.
    marked = dataclasses.replace(tr, etching_time_s=np.full(s.size, -1.0))
    assert np.all(_line_profile(marked, s, 24.0, tr.phi0_mm) == -1.0)
    for other in (
        _line_profile(marked, s + 0.5, 24.0, tr.phi0_mm),
        _line_profile(marked, s, 12.0, tr.phi0_mm),
        _line_profile(marked, s, 24.0, 2 * tr.phi0_mm),
        _line_profile(dataclasses.replace(marked, cutoff_fwhm=float("nan")), s, 24.0, tr.phi0_mm),
        _line_profile(line, s, 24.0, tr.phi0_mm),
    ):
        assert np.all(other >= 0.0)


def test_finished_lines_are_streamed_and_kept_on_failure(surface, tmp_path):
    from vsibf.pipeline.linejobs import lines_folder

    jobs = _jobs(surface)
    part = tmp_path / "partial_case.nc"
    with pytest.raises(LineOptimizationError):
        optimize_lines(
            jobs,
            optimizer=failing_optimizer,
            executor=InlineExecutor(),
            progress=False,
            partial_path=part,
        )
    streamed = sorted(lines_folder(part).glob("*.nc"))
    assert len(streamed) == sum(j.direction == 1 for j in jobs)
    with xr.open_dataset(streamed[0], engine="scipy") as ds:
        assert ds.sizes["line"] == 1 and np.isfinite(ds.phi1_mm.values).any()
    assert not list(tmp_path.rglob(".*tmp*"))  # atomic writes leave no temporary files
    # A complete run returns its lines and removes the stream.
    done = optimize_lines(
        jobs,
        optimizer=standin_optimize_line,
        executor=InlineExecutor(),
        progress=False,
        partial_path=tmp_path / "ok.nc",
    )
    assert len(done) == len(jobs) and not lines_folder(tmp_path / "ok.nc").exists()


@pytest.mark.deadline(120)
def test_lines_run_on_a_dask_distributed_executor(surface, deadline):
    distributed = pytest.importorskip("distributed", reason="dask.distributed not installed")
    jobs = _jobs(surface)[:6]
    inline = optimize_lines(
        jobs, optimizer=standin_optimize_line, executor=InlineExecutor(), progress=False
    )
    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        got = optimize_lines(
            jobs, optimizer=standin_optimize_line, executor=client.get_executor(), progress=False
        )
    assert set(got) == set(inline)
    for k in inline:
        np.testing.assert_array_equal(got[k].phi1_mm, inline[k].phi1_mm)


def test_ctrl_c_keeps_the_finished_lines(surface, tmp_path, monkeypatch, capsys):
    import vsibf.pipeline.linejobs as lj

    real = lj.cf.as_completed

    def interrupted_after_three(fs, timeout=None):
        for i, f in enumerate(real(fs)):
            if i == 3:
                raise KeyboardInterrupt
            yield f

    monkeypatch.setattr(lj.cf, "as_completed", interrupted_after_three)
    part = tmp_path / "partial_case.nc"
    with pytest.raises(KeyboardInterrupt):
        optimize_lines(
            _jobs(surface),
            optimizer=standin_optimize_line,
            executor=InlineExecutor(),
            progress=False,
            partial_path=part,
        )
    with xr.open_dataset(part, engine="scipy") as ds:
        assert ds.sizes["line"] == 3
    assert len(list(lj.lines_folder(part).glob("*.nc"))) == 3
    assert "3 of" in capsys.readouterr().out


def test_paper_surface_is_the_recipe_and_a_given_value_replaces_its_own():
    from vsibf.maps.metrics import default_region, pv, rms
    from vsibf.pipeline import PAPER_SURFACE, paper_surface

    r = PAPER_SURFACE
    ref = random_rough_surface(
        r["n_cells"], r["length_mm"], r["rms_nm"], r["corr_length_mm"], r["seed"], pv_nm=r["pv_nm"]
    )
    z = paper_surface()
    assert np.array_equal(z.values, ref.values) and z.attrs == ref.attrs
    assert rms(z) == pytest.approx(12.9, rel=1e-9) and pv(z) == pytest.approx(60.0, rel=1e-9)
    # The notebooks' centre (None) is the map's own: the paper's 240 mm on its part...
    assert default_region(z) == {"centre_size_mm": pytest.approx(240.0, rel=1e-12)}
    # ... and follows a teacher's smaller part (a fixed 240 mm would not fit in 96 mm).
    small = paper_surface(n_cells=32, length_mm=96.0, seed=1)
    assert small.shape == (32, 32) and float(small.x1[-1] - small.x1[0]) == pytest.approx(93.0)
    assert rms(small) == pytest.approx(12.9, rel=1e-9)
    assert default_region(small) == {"centre_size_mm": pytest.approx(76.8, rel=1e-12)}
    assert not np.array_equal(small.values, paper_surface(n_cells=32, length_mm=96.0).values)
