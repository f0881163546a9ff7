"""The compiled kernels: Gaussian sums against dense numpy, kinematics bit for bit."""

import warnings

import numpy as np
import pytest

from vsibf.core import etching_time, motion
from vsibf.core.kernels import (
    RESEED,
    even_spacing,
    gaussian_aperture_jacobian,
    gaussian_window_sum,
)
from vsibf.core.removal import FOUR_LN2

CUT = 3.0


def _nodes(n=361, seed=1):
    rng = np.random.default_rng(seed)
    c = np.sort(rng.uniform(-30.0, 330.0, n))
    phi = rng.uniform(1.5, 36.0, n)
    w = rng.uniform(0.1, 2.0, n)
    return c, phi, w


def _dense_sum(s, c, phi, w):
    """The truncated sum, one exponential per pair (numpy)."""
    d = s[None, :] - c[:, None]
    q = FOUR_LN2 * d * d / (phi[:, None] ** 2)
    inside = np.abs(d) <= CUT * phi[:, None]
    return (w[:, None] * np.where(inside, np.exp(-q), 0.0)).sum(axis=0)


@pytest.mark.parametrize("even", [True, False])
def test_window_sum_matches_a_dense_sum(even):
    s = np.arange(300.0)
    if not even:  # an uneven grid takes the one-exponential-per-pair branch
        s = s + 0.3 * np.sin(s)
    c, phi, w = _nodes()
    h = even_spacing(s)
    assert (h == pytest.approx(1.0, rel=1e-15)) if even else h == 0.0
    j0, vals = gaussian_window_sum(s, c, phi, w, CUT, FOUR_LN2, h)
    ref = _dense_sum(s, c, phi, w)
    got = np.zeros_like(ref)
    got[j0 : j0 + vals.size] = vals
    # The recurrence's round-off: measured 5e-15 of the largest value at RESEED = 32.
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13 * ref.max())
    assert RESEED >= 2


def test_window_sum_is_zero_where_no_node_reaches_and_handles_no_nodes():
    s = np.arange(100.0)
    j0, vals = gaussian_window_sum(
        s, np.array([10.0]), np.array([2.0]), np.array([1.0]), CUT, FOUR_LN2, 1.0
    )
    assert j0 == 4 and vals.size == 13  # |s - 10| <= 6
    assert vals[6] == pytest.approx(1.0, rel=1e-15)  # the node's own position
    j0, vals = gaussian_window_sum(s, np.zeros(0), np.zeros(0), np.zeros(0), CUT, FOUR_LN2, 1.0)
    assert vals.size == 0


@pytest.mark.parametrize("h_even", [True, False])
def test_aperture_jacobian_is_the_derivative_of_the_sum(h_even):
    s = np.arange(200.0) * 0.5
    h = even_spacing(s) if h_even else 0.0
    rng = np.random.default_rng(4)
    c = np.linspace(-10.0, 110.0, 121)
    phi = rng.uniform(4.0, 20.0, c.size)
    w = rng.uniform(0.5, 1.5, c.size)
    dphi = np.zeros((6, c.size))
    for k in range(c.size):  # each node moves with two of the six coordinates
        dphi[rng.choice(6, 2, replace=False), k] = rng.normal(size=2)
    Jt = np.zeros((6, s.size))
    gaussian_aperture_jacobian(s, c, phi, w, dphi, CUT, FOUR_LN2, h, Jt)

    def T(z):  # the sum with weights w * phi, at apertures phi + dphi^T z
        p = phi + dphi.T @ z
        return _dense_sum(s, c, p, w * p)

    eps = 1e-6
    fd = np.array([(T(eps * e) - T(-eps * e)) / (2 * eps) for e in np.eye(6)])
    # Central differences (error ~eps^2) of a sum truncated at a moving cutoff.
    np.testing.assert_allclose(Jt, fd, rtol=0, atol=1e-7 * np.abs(fd).max())


def test_etching_time_still_integrates_a_plateau():
    # A constant-aperture scan at constant speed over a long path: T = phi2/phi0^2 *
    # phi * integral of the Gaussian / v in the middle (paper eq. 4), whatever the kernel.
    v, phi, phi2, phi0 = 2.0, 12.0, 24.0, 36.0
    t = np.linspace(0.0, 200.0, 2001)
    s = np.linspace(150.0, 250.0, 101)
    T = etching_time(s, t, v * t, phi, phi2=phi2, phi0=phi0)
    expect = phi2 / phi0**2 * phi * phi * np.sqrt(np.pi / FOUR_LN2) / v
    np.testing.assert_allclose(T, expect, rtol=1e-9)


# --------------------------------------------------------------------------- kinematics


def _numpy_phases(D, v_peak, a, d):
    """The array formulas of trapezoid_phases' docstring (numpy, errors ignored)."""
    D = np.abs(D)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.minimum(v_peak, np.sqrt(2.0 * D * a * d / (a + d)))
        ta, td = v / a, v / d
        tc = np.maximum(0.0, (D - 0.5 * v * (ta + td)) / v)
    return tuple(np.where(D == 0, 0.0, x) for x in (v, ta, tc, td))


def _numpy_travel(u, D, v, ta, tc, td, a, d):
    ua = np.clip(u, 0.0, ta)
    uc = np.clip(u - ta, 0.0, tc)
    ud = np.clip(u - ta - tc, 0.0, td)
    return np.minimum(0.5 * a * ua * ua + v * uc + v * ud - 0.5 * d * ud * ud, D)


def test_compiled_kinematics_are_bit_for_bit_the_numpy_formulas():
    rng = np.random.default_rng(0)
    n = 100_000
    D = rng.uniform(-300.0, 300.0, n)
    D[::37] = 0.0  # holds
    vp = rng.uniform(1.0, 600.0, n)
    a = rng.uniform(1.0, 100.0, n)
    d = rng.uniform(1.0, 100.0, n)
    u = rng.uniform(-2.0, 40.0, n)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no spurious "invalid value" from a compiled branch
        got = motion.trapezoid_phases(D, vp, a, d)
        travel = motion.trapezoid_distance(u, D, vp, a, d)
    ref = _numpy_phases(D, vp, a, d)
    for g, r in zip(got, ref, strict=True):
        assert np.array_equal(g, r)
    assert np.array_equal(travel, _numpy_travel(u, np.abs(D), *ref, a, d))
    # Broadcasting and 0-d results, as numpy ufuncs give them.
    assert motion.trapezoid_distance(np.linspace(0, 1, 5), 10.0, 5.0, 2.0).shape == (5,)
    assert motion.trapezoid_phases(0.0, 600.0, 30.0) == (0.0, 0.0, 0.0, 0.0)


def test_compiled_shaped_trapezoid_is_the_numpy_formula():
    rng = np.random.default_rng(2)
    n = 50_000
    D = rng.uniform(-2000.0, 2000.0, n)
    D[::41] = 0.0
    T = rng.uniform(0.5, 60.0, n)
    sg = rng.uniform(-0.2, 1.2, n)  # clipped to [0, 1]
    om = rng.uniform(-0.2, 1.2, n)
    v_max, a_max = 600.0, 30.0
    v, acc, dec = motion.shaped_trapezoid(D, T, sg, om, v_max, a_max)
    # The array formulas (fa29521's shaped_trapezoid).
    Da = np.abs(D)
    sgc, omc = np.clip(sg, 0.0, 1.0), np.clip(om, 0.0, 1.0)
    s_min = 2.0 / a_max
    tri = T * T / (2.0 * np.maximum(Da, 1e-12))
    s_max = np.where(2.0 * Da <= v_max * T, tri, 2.0 * (v_max * T - Da) / v_max**2)
    s_max = np.maximum(s_max * (1 - 1e-9), s_min)
    S = s_min + sgc * (s_max - s_min)
    inv_acc = 0.5 * s_min + omc * (S - s_min)
    root = 2.0 * Da / (T + np.sqrt(np.maximum(T * T - 2.0 * S * Da, 0.0)))
    hold = Da == 0
    with np.errstate(divide="ignore"):  # a hold's huge S: its ramps are not used
        acc_ref, dec_ref = 1.0 / inv_acc, 1.0 / (S - inv_acc)
    assert np.array_equal(v, np.where(hold, 0.0, np.minimum(root, v_max)))
    assert np.array_equal(acc, np.where(hold, a_max, np.minimum(acc_ref, a_max)))
    assert np.array_equal(dec, np.where(hold, a_max, np.minimum(dec_ref, a_max)))


def test_compiled_chain_positions_follow_each_move():
    t_div = np.array([0.0, 10.0, 25.0, 40.0])
    x_div = np.array([100.0, 400.0, 400.0, 50.0])
    v = np.array([60.0, 0.0, 40.0])
    acc = np.array([30.0, 30.0, 20.0])
    dec = np.array([15.0, 30.0, 20.0])
    t = np.linspace(-5.0, 45.0, 501)
    x = motion.chain_positions(t, t_div, x_div, v, acc, dec)
    ref = np.empty_like(t)
    for j, tj in enumerate(t):
        i = int(np.clip(np.searchsorted(t_div[1:-1], tj, side="right"), 0, 2))
        dist = x_div[i + 1] - x_div[i]
        u = np.clip(tj, t_div[0], t_div[-1]) - t_div[i]
        ref[j] = x_div[i] + np.sign(dist) * motion.trapezoid_distance(u, dist, v[i], acc[i], dec[i])
    assert np.array_equal(x, ref)
    assert x[0] == 100.0 and x[-1] == 50.0  # clamped to the ends
    # A batch of chains (leading dimension) gives each chain's positions.
    xb = motion.chain_positions(t, t_div, np.stack([x_div, x_div + 1.0]), v, acc, dec)
    assert xb.shape == (2, t.size)
    assert np.array_equal(xb[0], x) and np.allclose(xb[1], x + 1.0, rtol=0, atol=1e-12)


def test_kernels_give_the_same_bits_compiled_for_a_generic_cpu(tmp_path):
    # Compiled without fast-math, the code LLVM makes for this CPU (AVX2, FMA where it has
    # them) and for a baseline x86-64 must agree to the bit: no contraction into fused
    # multiply-adds, no reassociated sums.  A fast-math kernel fails here.
    import os
    import subprocess
    import sys

    script = tmp_path / "bits.py"
    script.write_text(
        "import sys, numpy as np\n"
        "from vsibf.core.kernels import gaussian_window_sum, gaussian_aperture_jacobian\n"
        "from vsibf.core import motion\n"
        "rng = np.random.default_rng(1)\n"
        "s = np.arange(300.0); c = np.linspace(-30, 330, 361)\n"
        "phi = rng.uniform(2, 36, 361); w = rng.uniform(0.1, 2, 361)\n"
        "dphi = rng.normal(size=(25, 361)) * (rng.uniform(size=(25, 361)) < 0.2)\n"
        "out = []\n"
        "for h in (1.0, 0.0):\n"
        "    out.append(gaussian_window_sum(s, c, phi, w, 3.0, 2.772588722239781, h)[1])\n"
        "    Jt = np.zeros((25, 300))\n"
        "    gaussian_aperture_jacobian(s, c, phi, w, dphi, 3.0, 2.772588722239781, h, Jt)\n"
        "    out.append(Jt)\n"
        "D = rng.uniform(-300, 300, 5000)\n"
        "out += list(motion.trapezoid_phases(D, 60.0, 30.0, 15.0))\n"
        "out += list(motion.shaped_trapezoid(D, 20.0, 0.3, 0.6, 600.0, 30.0))\n"
        "np.savez(sys.argv[1], *out)\n"
    )
    results = []
    for cpu in ("host", "generic"):
        env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / cpu))
        env.pop("NUMBA_CPU_NAME", None)
        if cpu == "generic":
            env["NUMBA_CPU_NAME"] = "generic"
        out = tmp_path / f"{cpu}.npz"
        subprocess.run([sys.executable, str(script), str(out)], check=True, env=env)
        results.append(np.load(out))
    host, generic = results
    for k in host.files:
        assert np.array_equal(host[k], generic[k]), k
