import matplotlib

matplotlib.use("Agg")

import pytest  # noqa: E402  (after the backend is chosen)


@pytest.fixture
def deadline(request):
    """Fail (never hang) a test that runs longer than its wall-time budget.

    The budget is 30 s unless the test is marked ``@pytest.mark.deadline(SECONDS)``.
    """
    import signal

    marker = request.node.get_closest_marker("deadline")
    seconds = int(marker.args[0]) if marker else 30

    def boom(*_):
        raise TimeoutError(f"test exceeded {seconds} s")

    old = signal.signal(signal.SIGALRM, boom)
    signal.alarm(seconds)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


@pytest.fixture(scope="session")
def quick_outputs(tmp_path_factory):
    """Run every manifest notebook once with quick parameters into a temporary root.

    Returns the output root (``figures/``, ``paper_tables/``, ``build/notebooks/``).
    """
    from vsibf.reproduce import reproduce

    out = tmp_path_factory.mktemp("quick")
    reproduce(quick=True, out=out)
    return out
