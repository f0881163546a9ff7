# Pin what makes floating point differ between machines before numpy is imported
# (vsibf.platform_pins; the runner pins the kernels it starts the same way).
from vsibf.platform_pins import pin_environment

pin_environment()

import matplotlib

matplotlib.use("Agg")

import pytest  # noqa: E402  (after the backend is chosen)
from _browser import browser  # noqa: E402,F401  (headless Chromium fixture, tests/_browser.py)


def pytest_configure(config):
    """Compile numba's cache once before pytest-xdist starts its workers.

    Workers that import the kernels at the same moment on a fresh clone can corrupt the
    cache (a CI run crashed so; :mod:`vsibf.compendium.compiled`).  A worker skips it.
    """
    if not hasattr(config, "workerinput"):
        from vsibf.compendium.compiled import warm_in_subprocess

        warm_in_subprocess()


#: Marks of tests that take tens of seconds (a notebook run, a browser, a firmware build).
HEAVY_MARKS = ("slow", "browser", "notebooks")


def pytest_collection_modifyitems(config, items):
    """Order the modules for ``make test``'s workers: the heavy ones first, then the larger.

    pytest-xdist (``--dist loadscope --no-loadscope-reorder``) hands whole modules to the
    workers in this order; a long module left to the end keeps one worker busy while the
    other waits (the JupyterLab test, 80 s, came last when modules went by test count).
    A module is heavy if a test in it has a mark of :data:`HEAVY_MARKS` or reads the quick
    run of every notebook.  Tests keep their order within a module.
    """
    modules: dict[str, list] = {}
    for item in items:
        modules.setdefault(item.nodeid.split("::", 1)[0], []).append(item)

    def heavy(tests) -> bool:
        return any(
            "quick_outputs" in t.fixturenames or any(t.get_closest_marker(m) for m in HEAVY_MARKS)
            for t in tests
        )

    order = sorted(modules.values(), key=lambda tests: (not heavy(tests), -len(tests)))
    items[:] = [t for tests in order for t in tests]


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

    Returns the output root (``figures/``, ``paper_tables/``, ``build/notebooks/``,
    ``build/run-log.json``).

    Under pytest-xdist (``make test`` runs ``-n auto``) the workers share one run: the
    first to ask makes it under a lock in the session's common temporary folder, the
    others wait for it and read the same files (a run that failed is retried by the next
    worker, so each reports the failure).
    """
    import os

    from filelock import FileLock

    from vsibf.compendium.reproduce import reproduce

    if "PYTEST_XDIST_WORKER" not in os.environ:
        out = tmp_path_factory.mktemp("quick")
        reproduce(quick=True, out=out)
        return out
    common = tmp_path_factory.getbasetemp().parent  # the same folder for every worker
    out, done = common / "quick", common / "quick.done"
    with FileLock(common / "quick.lock"):
        if not done.is_file():
            reproduce(quick=True, out=out)
            done.touch()
    return out


@pytest.fixture
def tiny_notebook(tmp_path, monkeypatch):
    """Write small notebooks into a temporary ``notebooks/`` folder the manifest points at.

    ``make(name, parameters, *cells, outputs=(), inputs=(), quick=None)`` writes
    ``NAME.ipynb`` whose parameters cell holds ``figures_dir``, ``tables_dir`` and the
    assignments in ``parameters``, followed by ``cells`` (code; ``("md", text)`` for
    Markdown), and returns its :class:`~vsibf.compendium.manifest.NotebookEntry`.  Cell ids are
    ``parameters``, ``c1``, ``c2``...
    """
    import nbformat

    from vsibf.compendium import manifest

    nbdir = tmp_path / "notebooks"
    nbdir.mkdir()
    monkeypatch.setattr(manifest, "NOTEBOOK_DIR", nbdir)

    def make(name, parameters="", *cells, outputs=(), inputs=(), quick=None):
        nb = nbformat.v4.new_notebook()
        nb.metadata["kernelspec"] = {
            "name": "python3",
            "display_name": "Python 3",
            "language": "python",
        }
        p = nbformat.v4.new_code_cell(
            'figures_dir = "../figures"\ntables_dir = "../paper_tables"\n' + parameters
        )
        p.metadata["tags"] = ["parameters"]
        p["id"] = "parameters"
        nb.cells = [p]
        for i, c in enumerate(cells, 1):
            cell = (
                nbformat.v4.new_markdown_cell(c[1])
                if isinstance(c, tuple)
                else nbformat.v4.new_code_cell(c)
            )
            cell["id"] = f"c{i}"
            nb.cells.append(cell)
        nbformat.write(nb, nbdir / f"{name}.ipynb")
        return manifest.NotebookEntry(
            name,
            f"tiny notebook {name}",
            tuple(outputs),
            quick=dict(quick or {}),
            inputs=tuple(inputs),
        )

    return make
