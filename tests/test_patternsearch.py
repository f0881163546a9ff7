import numpy as np
import pytest

from vsibf.line import pattern_search
from vsibf.line.patternsearch import positive_spanning_set


def test_quadratic_converges_to_minimiser():
    c = np.array([1.3, -2.7, 0.4])

    def f(x):
        return float(np.sum((x - c) ** 2 * [1.0, 4.0, 0.5]))

    res = pattern_search(f, np.zeros(3), mesh_size=1.0, mesh_tol=1e-7, max_iter=5000)
    assert res.converged
    np.testing.assert_allclose(res.x, c, atol=1e-6)
    assert res.fun < 1e-11


@pytest.mark.parametrize("barrier", ["extreme", "project"])
def test_bounded_optimum_on_the_bound(barrier):
    def f(x):
        return (x[0] - 3.0) ** 2 + (x[1] + 1.0) ** 2

    res = pattern_search(
        f, [0.0, 0.0], lower=[-5, -5], upper=[2.0, 5], mesh_tol=1e-8, max_iter=5000, barrier=barrier
    )
    np.testing.assert_allclose(res.x, [2.0, -1.0], atol=1e-7)
    assert np.all(res.x <= 2.0)


@pytest.mark.parametrize("basis", ["2n", "n+1"])
@pytest.mark.parametrize("search", [None, "sweep"])
def test_bases_and_search(basis, search):
    def f(x):
        return float((x[0] - 0.5) ** 2 + 3 * (x[1] - 0.25) ** 2 + (x[2] + 1) ** 2)

    res = pattern_search(
        f, [2.0, 2.0, 2.0], poll_basis=basis, search=search, mesh_tol=1e-6, max_iter=10000
    )
    np.testing.assert_allclose(res.x, [0.5, 0.25, -1.0], atol=1e-5)


def test_history_monotone_and_mesh_updates():
    def f(x):
        return float(np.sum(np.abs(x - 0.3)))

    res = pattern_search(
        f, [5.0, -5.0], mesh_size=1.0, max_mesh_size=4.0, mesh_tol=1e-4, max_iter=500
    )
    h = res.history
    assert h["fun"].size == res.n_iter + 1
    assert np.all(np.diff(h["fun"]) <= 0)
    ratios = h["mesh_size"][1:] / h["mesh_size"][:-1]
    ok = np.isclose(ratios, 2.0) | np.isclose(ratios, 0.5) | np.isclose(ratios, 1.0)
    assert np.all(ok)
    # expansion only on success, contraction only on failure
    succ = h["success"][1:]
    assert np.all(ratios[~succ] == 0.5)
    assert np.all(ratios[succ] >= 1.0)


def test_max_iter_and_cache():
    calls = []

    def f(x):
        calls.append(tuple(x))
        return float(np.sum(x**2))

    res = pattern_search(f, [10.0, 10.0], max_iter=7)
    assert res.n_iter == 7 and not res.converged and "max_iter" in res.message
    assert res.n_evals == len(calls)
    assert len(set(calls)) == len(calls)  # the cache never re-evaluates a point


def test_positive_spanning_set_spans():
    for kind in ("2n", "n+1"):
        D = positive_spanning_set(4, kind)
        # positive spanning: every unit vector is a non-negative combination
        from scipy.optimize import nnls

        for i in range(4):
            e = np.eye(4)[i]
            coef, resid = nnls(D, e)
            assert resid < 1e-10


def test_infeasible_start_and_bad_input():
    with pytest.raises(ValueError, match="x0"):
        pattern_search(lambda x: np.inf, [0.0])
    with pytest.raises(ValueError, match="lower"):
        pattern_search(lambda x: 0.0, [0.0], lower=[1.0], upper=[0.0])
    with pytest.raises(ValueError, match="mesh_size"):
        pattern_search(lambda x: 0.0, [0.0], mesh_size=0.0)
    with pytest.raises(ValueError, match="poll_basis"):
        pattern_search(lambda x: 0.0, [0.0], poll_basis="3n")
