"""The static report (``python -m vsibf report``): content, links, determinism, a real browser."""

from __future__ import annotations

import os
import re
import textwrap
from pathlib import Path

import pytest
from _browser import broken_links, image_pixels, image_report, offline_page

from vsibf.compendium import cli
from vsibf.compendium import report as rpt
from vsibf.compendium import reproduce as rp
from vsibf.compendium.manifest import MANIFEST

TINY = textwrap.dedent(
    """\
    import matplotlib.pyplot as plt
    import numpy as np
    import pandas as pd

    from vsibf.figures import save_figure
    from vsibf.core.tables import write_table

    x = np.linspace(-1, 1, 50)
    fig, ax = plt.subplots(figsize=(4, 3))
    ax.fill_between(x, 0, amplitude * x**2)
    save_figure(fig, "fig90_tiny", figures_dir)
    df = pd.DataFrame(
        {"case": ["case 1"], "quantity": ["rms_nm"], "ours": [1.0], "paper": [2.0], "ratio": [0.5]}
    )
    write_table(df, "table2_vs_paper", tables_dir)
    """
)
TINY_OUTPUTS = (
    "figures/fig90_tiny.png",
    "paper_tables/table2_vs_paper.csv",
    "paper_tables/table2_vs_paper.md",
    "paper_tables/table2_vs_paper.tex",
)


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*") if p.is_file()}


@pytest.fixture
def tiny_run(tiny_notebook, tmp_path):
    md = ("md", "# Tiny\nA parabola $y = a x^2$, and $$\\int_0^1 x\\,dx = \\frac{1}{2}$$")
    e = tiny_notebook("tiny_fig", "amplitude = 1.0\n", md, TINY, outputs=TINY_OUTPUTS)
    run = tmp_path / "run"
    rp.reproduce(manifest=[e], out=run, parameters={"amplitude": 2.0}, stream=open(os.devnull, "w"))
    return e, run


def test_report_of_a_small_run(tiny_run, tmp_path):
    e, run = tiny_run
    site = rpt.build_report(run, tmp_path / "site", manifest=[e])
    index = (site / "index.html").read_text()
    assert "No claims ledger in this run" in index
    # Table 2 next to the paper's: our value, the paper's, their ratio, in one table.
    t2 = index[index.index("id='table2'") :]
    assert re.search(r"<th>ours</th><th>paper</th><th>ratio</th>", t2)
    assert re.search(r"<td>1\.0+</td><td>2\.0+</td><td>0\.50*</td>", t2)
    # The figure, copied, linked to the cell that saved it.
    assert (site / "figures" / "fig90_tiny.png").read_bytes() == (
        run / "figures" / "fig90_tiny.png"
    ).read_bytes()
    assert "src='figures/fig90_tiny.png'" in index
    assert 'href="notebooks/tiny_fig.html#cell-id=c2"' in index
    # The parameters it ran with: the -p value, the runner's, their defaults.
    row = re.search(r"<td>amplitude</td><td>([^<]*)</td><td>([^<]*)</td><td>([^<]*)</td>", index)
    assert row.groups() == ("2.0", "1.0", "-p")
    assert "<td>figures_dir</td><td>&quot;figures&quot;</td>" in index
    page = (site / "notebooks" / "tiny_fig.html").read_text()
    assert page.count("<math") == 2 and "$y = a x^2$" not in page  # MathML, not raw TeX
    assert rpt.check_site(site) == []
    for rel, data in _tree(site).items():
        text = data.decode("utf-8", errors="replace")
        assert str(tmp_path) not in text and "ipykernel_" not in text, rel
        assert rpt.external_references(text) == [], rel


def test_report_is_deterministic(tiny_run, tmp_path):
    e, run = tiny_run
    a = _tree(rpt.build_report(run, tmp_path / "a", manifest=[e]))
    b = _tree(rpt.build_report(run, tmp_path / "b" / "elsewhere", manifest=[e]))
    assert a == b and "index.html" in a


def test_claims_ledger_opens_the_index(tiny_run, tmp_path):
    e, run = tiny_run
    (run / "paper_tables" / "claims.csv").write_text("claim,status\nTable 2 within 10 %,holds\n")
    index = (rpt.build_report(run, tmp_path / "site", manifest=[e]) / "index.html").read_text()
    claims = index.index("<td>Table 2 within 10 %</td><td>holds</td>")
    assert index.index("id='claims'") < claims < index.index("id='table2'")
    assert "No claims ledger" not in index


def test_failed_build_keeps_the_previous_report(tiny_run, tmp_path, monkeypatch):
    e, run = tiny_run
    site = rpt.build_report(run, tmp_path / "site", manifest=[e])
    before = _tree(site)

    def broken(*a, **k):
        raise rpt.ReportError("planted")

    monkeypatch.setattr(rpt, "_build_into", broken)
    with pytest.raises(rpt.ReportError, match="planted"):
        rpt.build_report(run, site, manifest=[e])
    assert _tree(site) == before
    assert [p.name for p in site.parent.iterdir() if p.name.startswith(".")] == []


def test_report_without_a_run_is_a_clear_error(tmp_path, capsys):
    assert cli.main(["report", "--build", str(tmp_path), "--out", str(tmp_path / "r")]) == 1
    err = capsys.readouterr().err
    assert "no executed notebooks" in err and "make reproduce" in err and err.count("\n") == 1


def test_external_references():
    page = (
        '<script src="https://cdn.example/require.js"></script><img src="figures/a.png">'
        '<link rel="stylesheet" href="//fonts.example/x.css"><a href="https://doi.org/1">doi</a>'
        '<img src="data:image/png;base64,AAAA"><style>@import "http://x/y.css"; '
        "b { background: url(https://x/z.png) }</style>"
    )
    assert rpt.external_references(page) == [
        "//fonts.example/x.css",
        "http://x/y.css",
        "https://cdn.example/require.js",
        "https://x/z.png",
    ]


# ----------------------------------------------------------------------------- the real run


@pytest.fixture(scope="module")
def quick_report(quick_outputs, tmp_path_factory):
    return rpt.build_report(quick_outputs, tmp_path_factory.mktemp("report") / "report")


IMAGES = [o for e in MANIFEST for o in e.outputs if o.endswith(".png")]


@pytest.mark.notebooks
def test_report_of_the_quick_run_has_every_output(quick_report):
    index = (quick_report / "index.html").read_text()
    for e in MANIFEST:
        assert (quick_report / "notebooks" / f"{e.name}.html").is_file(), e.name
        for o in e.outputs:
            assert f"id='{rpt._anchor(o)}'" in index, o
    assert index.count("<img ") == len(IMAGES)
    assert "These are <strong>quick</strong> runs" in index
    assert "<td>case 1</td>" in index[index.index("id='table2'") :]
    assert rpt.check_site(quick_report) == []


@pytest.mark.notebooks
@pytest.mark.browser
def test_report_in_headless_chromium(browser, quick_report, tmp_path):  # skip before running
    with offline_page(browser, viewport={"width": 1200, "height": 900}) as page:
        page.goto((quick_report / "index.html").as_uri(), wait_until="load")
        imgs = image_report(page)
        assert len(imgs) == len(IMAGES)
        assert all(i["complete"] and i["naturalWidth"] > 0 and i["width"] > 0 for i in imgs), imgs
        for s in image_pixels(page):
            # A rendered figure has ink and contrast (a blank one has ~0 of both; a sparse line
            # plot such as the quick convergence figure has about 4 % ink).
            assert s["nonwhite"] > 0.02 and s["std"] > 10, s
        assert broken_links(page) == []
        page.screenshot(path=str(tmp_path / "index.png"), full_page=True)
        assert page.blocked == []

        page.goto((quick_report / "notebooks" / "02_removal_function.html").as_uri())
        imgs = image_report(page)
        assert imgs and all(i["naturalWidth"] > 0 for i in imgs), imgs
        assert all(s["nonwhite"] > 0.05 and s["std"] > 10 for s in image_pixels(page))
        widths = page.evaluate(
            "() => Array.from(document.querySelectorAll('math'), "
            "m => m.getBoundingClientRect().width)"
        )
        assert widths and min(widths) > 0  # MathML laid out by the browser
        assert broken_links(page) == []
        page.get_by_text("report index").click()
        assert page.url.endswith("/index.html")
        assert page.blocked == []
