"""No hidden length: the paper's case 2 scaled in every length figures the same (issue 18).

Every length of a case is divided by 6 and by 2: the map's extent and pixel, the
apertures, ``W``, the margin, the centre region, the motor's gear (mm/step); times,
depths and step counts are kept.  Physics has no preferred length, so the residuals must
agree within the optimiser's noise and the scan time to 1e-6.  The paper's own defaults
must be exactly today's values on the paper's machine (so committed outputs stay).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from vsibf.core import PAPER_MACHINE, TABLE1
from vsibf.line.problem import (
    COINCIDE_PER_PHI0,
    DivisionOptions,
    LinePattern,
    default_min_segment_mm,
    line_problem,
    smoothing_lambda,
)
from vsibf.maps import random_rough_surface
from vsibf.pipeline import case as f2
from vsibf.pipeline.linejobs import default_executor
from vsibf.programming.scan import DEFAULT_MARGIN_MM

#: Coarse map (5 mm pixels on the paper's 300 mm) and a short optimisation: small runtime.
N_CELLS, MAX_ITER = 60, 40
#: Largest relative difference of a residual RMS between scales (the issue's bound).
RMS_RTOL = 0.03


def test_paper_defaults_are_todays_values_exactly():
    phi0 = TABLE1.limits.phi_max_mm
    assert phi0 == 36.0
    # Shortest S-curve, margin: derived from phi0, equal to the paper's 15 mm and 30 mm.
    assert default_min_segment_mm(phi0) == 15.0
    assert f2.default_margin_mm(phi0) == DEFAULT_MARGIN_MM == 30.0
    spec = f2.resolve_spec(f2.CaseSpec("c", 4, 24.0), f2.FiguringSettings())
    assert spec.margin_mm == 30.0
    assert f2.FiguringSettings.for_machine(PAPER_MACHINE) == f2.FiguringSettings()
    # Division centres closer than 1e-9 mm coincide (as before) on the 36 mm machine.
    assert phi0 * COINCIDE_PER_PHI0[0] / COINCIDE_PER_PHI0[1] == 1e-9
    # The spline's lambda on the paper's 1 mm grid: the former h (lc / 2 pi)^4.
    assert smoothing_lambda(1.0, 15.0) == 1.0 * (0.5 * 15.0 / (2 * np.pi)) ** 4
    # The optimiser's units: 1 mm of aperture and 2 mm of path on the 36 mm machine.
    pat = LinePattern(3, 3.0, 36.0, np.zeros(2), 0.5)
    np.testing.assert_array_equal(pat.scale(), pat.pack(1.0, 0.1, 0.1, np.full(2, 2.0 / 0.5)))
    # A line's division points with the derived default equal those with 15 mm given.
    s = np.arange(0.0, 301.0)
    T = 60 + 20 * np.sin(2 * np.pi * s / 70.0)
    a = line_problem(s, T, phi2_mm=24.0)
    b = line_problem(s, T, phi2_mm=24.0, division=DivisionOptions(min_segment_mm=15.0))
    np.testing.assert_array_equal(a.division_center_mm, b.division_center_mm)


def test_line_lengths_scale_with_the_machine():
    """A line scaled by 1/6 has its division points at 1/6 of the positions."""
    s = np.arange(0.0, 301.0)
    T = 60 + 20 * np.sin(2 * np.pi * s / 70.0) + 5 * np.cos(2 * np.pi * s / 23.0)
    k = 1.0 / 6.0
    lim = PAPER_MACHINE.scaled(k).diaphragm
    a = line_problem(s, T, phi2_mm=24.0)
    b = line_problem(s * k, T, phi2_mm=24.0 * k, limits=lim)
    np.testing.assert_allclose(b.division_center_mm, a.division_center_mm * k, rtol=1e-9)
    np.testing.assert_allclose(b.v_scan_mm_s, a.v_scan_mm_s * k, rtol=1e-12)
    # The optimiser's units: apertures (mm) scale, shape numbers and time shifts (s) do not.
    unit = a.pattern.pack(k, 1.0, 1.0, np.ones(a.pattern.n_moves - 1))
    np.testing.assert_allclose(b.pattern.scale(), a.pattern.scale() * unit, rtol=1e-9)


def _case2(k: float, surface, executor):
    z = surface.assign_coords(x1=surface.x1 * k, x2=surface.x2 * k)
    machine = PAPER_MACHINE.scaled(k)
    settings = f2.FiguringSettings.for_machine(machine, max_iter=MAX_ITER)
    # margin and centre are derived (5/6 phi0; 0.8 x the square's extent): they scale too.
    spec = f2.CaseSpec("case 2", 4, 24.0 * k)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return f2.run_case(z, spec, settings, executor=executor, progress=False)


@pytest.fixture(scope="module")
def scaled_runs():
    surface = random_rough_surface(N_CELLS, 300.0, 12.9, 50.0, 3, pv_nm=60.0)
    ex = default_executor()
    try:
        return {k: _case2(k, surface, ex) for k in (1.0, 1.0 / 6.0, 0.5)}
    finally:
        ex.shutdown()


@pytest.mark.parametrize("k", [1.0 / 6.0, 0.5])
def test_case2_scaled_figures_the_same(scaled_runs, k):
    ref, got = scaled_runs[1.0], scaled_runs[k]
    assert got.spec.margin_mm == pytest.approx(30.0 * k, rel=1e-12)
    assert got.centre_size_mm == pytest.approx(240.0 * k, rel=1e-12)
    assert math.isclose(got.total_time_s, ref.total_time_s, rel_tol=1e-6)
    m0, m1 = ref.metrics(), got.metrics()
    for q in ("rms_centre_nm", "rms_whole_nm"):
        assert m1[q] == pytest.approx(m0[q], rel=RMS_RTOL), (q, m0[q], m1[q])
    # Depths are depths: the desired map (piston included) is the same in nm.
    np.testing.assert_allclose(got.desired.values, ref.desired.values, rtol=1e-9)
