"""The static report (``python -m vsibf report``): content, links, determinism, a real browser."""

from __future__ import annotations

import csv
import html
import json
import os
import re
import shutil
import textwrap
from collections import Counter
from pathlib import Path

import nbformat
import pytest
from _browser import broken_links, image_pixels, image_report, offline_page

from vsibf.compendium import cli
from vsibf.compendium import report as rpt
from vsibf.compendium import reproduce as rp
from vsibf.compendium.manifest import MANIFEST
from vsibf.figures import CAPTIONS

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
        {"case": ["case 1"], "quantity": ["rms_whole_nm"], "ours": [1.0], "paper": [2.0],
         "ratio": [0.5]}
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
    # Table 2 in the paper's layout: cases as columns, ours next to the paper's.
    t2 = index[index.index("id='table2'") : index.index("id='contents'")]
    assert "<th colspan='2' scope='colgroup'>case 1" in t2
    assert re.search(
        r"RMS/PV in the whole area \(nm\)</th><td class='num'>1\.00/\u2013</td>"
        r"<td class='num'>2\.00/\u2013</td>",
        t2,
    )
    # ... and the full table with ratios further down.
    assert re.search(r"<th>ours</th><th>paper</th><th>ratio</th>", index)
    # The figure, copied, linked to the cell that saved it.
    assert (site / "figures" / "fig90_tiny.png").read_bytes() == (
        run / "figures" / "fig90_tiny.png"
    ).read_bytes()
    assert "src='figures/fig90_tiny.png'" in index
    assert 'href="notebooks/tiny_fig.html#cell-id=c2"' in index
    # The parameters it ran with: the -p value, the runner's, their defaults.
    row = re.search(
        r"<td>amplitude</td><td[^>]*>([^<]*)</td><td[^>]*>([^<]*)</td><td[^>]*>([^<]*)</td>", index
    )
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
    with offline_page(browser, viewport={"width": 1400, "height": 900}) as page:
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


# ----------------------------------------------------------------------------- committed outputs

REPO = rp.REPO_ROOT
CLAIMS = REPO / "paper_tables" / "claims.csv"


def _claims_rows() -> list[dict[str, str]]:
    with open(CLAIMS, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture
def committed(tmp_path):
    """A fresh clone's outputs: figures/ and paper_tables/ as committed, no run, a platform."""
    root = tmp_path / "clone"
    shutil.copytree(REPO / "figures", root / "figures")
    shutil.copytree(REPO / "paper_tables", root / "paper_tables")
    (root / "paper_tables" / "PLATFORM.md").write_text(
        "Regenerated on **Debian 13**, Python 3.13, 2 cores.\n<script>alert(1)</script>\n"
    )
    return root


def test_report_of_committed_outputs_needs_no_run(committed, tmp_path):
    site = rpt.build_report(committed, tmp_path / "site")
    index = (site / "index.html").read_text()
    assert "Committed outputs, not re-run on this machine" in index
    assert "Regenerated on <strong>Debian 13</strong>" in index and "alert(1)" not in index
    assert rpt.check_site(site) == []
    # Every committed figure is in the page, in a <figure> with a caption.
    figs = sorted(p.name for p in (committed / "figures").glob("*.png"))
    assert len(re.findall(r"<figure id=", index)) == len(figs) == index.count("<img ")
    for name in figs:
        assert (site / "figures" / name).read_bytes() == (committed / "figures" / name).read_bytes()


def test_first_screen_tally_paragraph_findings(committed, tmp_path):
    index = (rpt.build_report(committed, tmp_path / "site") / "index.html").read_text()
    rows = _claims_rows()
    counts = Counter(r["verdict"] for r in rows)
    first = index[: index.index("id='claims'")]
    for verdict, n in counts.items():
        assert f"</span> {verdict}: {n}</span>" in first, verdict
    assert f"{len(rows)} claims of the paper" in first
    # Not the repository: the verdict paragraph is made from the ledger's tally.
    assert f"Of the paper's {len(rows)} checked claims" in first
    findings = re.findall(r"<li>(.*?)</li>", first[first.index("class='findings'") :])
    assert len(findings) == 3
    by_id = {r["claim_id"]: r for r in rows}
    for cid, item in zip(rpt.KEY_CLAIMS, findings):
        assert f"href='#claim-{cid}'" in item and by_id[cid]["verdict"] in item
        assert by_id[cid]["ours"] in item
        assert re.search(r"evidence: .*<a href='#out-", item), item  # linked to its evidence
    for cid in rpt.KEY_CLAIMS:
        assert f"id='claim-{cid}'" in index


def test_repository_report_quotes_the_readme_verdict(tmp_path):
    index = (rpt.build_report(REPO, tmp_path / "site") / "index.html").read_text()
    first = index[: index.index("id='claims'")]
    assert "<strong>In one paragraph.</strong>" in first and "From README.md" in first


def test_ledger_verdicts_are_colour_and_text(committed, tmp_path):
    index = (rpt.build_report(committed, tmp_path / "site") / "index.html").read_text()
    rows = _claims_rows()
    ledger = index[index.index("<table id='ledger'>") :]
    ledger = ledger[: ledger.index("</table>")]
    cells = re.findall(
        r"<td class='verdict (v-[a-z-]+)'><span aria-hidden='true'>.</span> ([^<]+)<", ledger
    )
    assert [v for _, v in cells] == [r["verdict"] for r in rows]
    classes = {c: v for c, v in cells}
    assert classes == {rpt._verdict_class(v): v for v in {r["verdict"] for r in rows}}
    assert "v-other" not in classes  # every verdict of the ledger has its own colour
    sections = re.findall(r"data-sections='([^']*)'", ledger)
    assert sections[0].split("|") == [t.strip() for t in rows[0]["section"].split(",")]


def test_table2_in_the_papers_layout(committed, tmp_path):
    index = (rpt.build_report(committed, tmp_path / "site") / "index.html").read_text()
    t2 = index[index.index("id='table2'") : index.index("id='contents'")]
    with open(committed / "paper_tables" / "table2_vs_paper.csv", newline="") as fh:
        v = {(r["case"], r["quantity"]): r for r in csv.DictReader(fh)}
    cells = re.findall(r"<td class='num'>([^<]*)</td>", t2)
    assert len(cells) == 4 * 6  # 4 rows x (3 cases x ours, paper)
    c1 = v[("case 1", "rms_centre_nm")], v[("case 1", "pv_centre_nm")]
    assert cells[6] == f"{float(c1[0]['ours']):.2f}/{float(c1[1]['ours']):.2f}"
    assert cells[7] == f"{float(c1[0]['paper']):.2f}/{float(c1[1]['paper']):.2f}"
    assert cells[7] == "0.66/4.91"  # the paper's case 1 centre, typed from its Table 2
    assert cells[-1] == "791.2"  # the paper's case 3 total time
    assert t2.index("case 1") < t2.index("case 2") < t2.index("case 3")


def test_figure_captions_hold_the_papers_caption_and_numbers(committed, tmp_path):
    index = (rpt.build_report(committed, tmp_path / "site") / "index.html").read_text()
    for stem, cap in CAPTIONS.items():
        if not (committed / "figures" / f"{stem}.png").is_file():
            continue
        fig = index[index.index(f"<figure id='{rpt._anchor(f'figures/{stem}.png')}'") :]
        fig = fig[: fig.index("</figure>")]
        assert html.escape(cap.what, quote=False) in fig.replace("&#x27;", "'"), stem
        if cap.paper_figure:
            assert f"The paper's caption (fig. {cap.paper_figure})" in fig, stem
        for cid in cap.claims:
            assert f"href='#claim-{cid}'" in fig, (stem, cid)
    assert sorted(c.paper_figure for c in CAPTIONS.values() if c.paper_figure) == list(range(1, 12))
    fig07 = index[index.index("<figure id='out-figures-fig07_error_maps-png'") :]
    c01 = next(r for r in _claims_rows() if r["claim_id"] == "C01")
    want = f"{float(c01['paper_value']):.3f}</td><td class='num'>{float(c01['ours']):.3f}</td>"
    assert want in fig07[: fig07.index("</figure>")]


# ----------------------------------------------------------------------------- hostile input


def test_symlinked_figure_is_refused(committed, tmp_path):
    fig = committed / "figures" / "fig02_removal_function.png"
    fig.unlink()
    fig.symlink_to("/etc/passwd")
    with pytest.raises(rpt.ReportError, match=r"symbolic link; refused") as info:
        rpt.build_report(committed, tmp_path / "site")
    assert "root:" not in str(info.value)
    assert not (tmp_path / "site").exists()


def test_symlinked_table_folder_is_refused(committed, tmp_path):
    outside = tmp_path / "private"
    outside.mkdir()
    (outside / "claims.csv").write_text("claim_id,verdict\nSECRET,reproduced\n")
    shutil.rmtree(committed / "paper_tables")
    (committed / "paper_tables").symlink_to(outside)
    with pytest.raises(rpt.ReportError, match=r"paper_tables is a symbolic link"):
        rpt.build_report(committed, tmp_path / "site")


def _fake_run(tiny_notebook, tmp_path) -> tuple:
    """A run root whose log names an executed copy of a tiny notebook (nothing executed)."""
    e = tiny_notebook("tiny_fig", "amplitude = 1.0\n", "x = 1", outputs=())
    run = tmp_path / "run"
    executed = run / rp.EXECUTED_DIR / "tiny_fig.ipynb"
    executed.parent.mkdir(parents=True)
    shutil.copyfile(e.path, executed)
    log = {"notebooks": {"tiny_fig": {"executed": f"{rp.EXECUTED_DIR}/tiny_fig.ipynb"}}}
    (run / rp.RUN_LOG).write_text(json.dumps(log))
    return e, run


def test_a_fake_run_is_reported(tiny_notebook, tmp_path):
    e, run = _fake_run(tiny_notebook, tmp_path)
    assert [x.entry.name for x in rpt.find_executed(run, [e])] == ["tiny_fig"]


@pytest.mark.parametrize("entry", ["../outside/private.ipynb", "/etc/passwd", "build/../../x"])
def test_run_log_paths_are_confined(tiny_notebook, tmp_path, entry):
    e, run = _fake_run(tiny_notebook, tmp_path)
    outside = tmp_path / "outside"
    outside.mkdir()
    shutil.copyfile(e.path, outside / "private.ipynb")
    log = json.loads((run / rp.RUN_LOG).read_text())
    log["notebooks"]["tiny_fig"]["executed"] = entry
    (run / rp.RUN_LOG).write_text(json.dumps(log))
    with pytest.raises(rpt.ReportError, match=r"run log entry .*refused") as info:
        rpt.build_report(run, tmp_path / "site", manifest=[e])
    assert "root:" not in str(info.value)
    assert not (tmp_path / "site").exists()


def test_symlinked_executed_notebook_is_refused(tiny_notebook, tmp_path):
    e, run = _fake_run(tiny_notebook, tmp_path)
    executed = run / rp.EXECUTED_DIR / "tiny_fig.ipynb"
    executed.unlink()
    executed.symlink_to(e.path)
    with pytest.raises(rpt.ReportError, match=r"symbolic link"):
        rpt.build_report(run, tmp_path / "site", manifest=[e])


def test_unreadable_notebook_error_quotes_no_content(tiny_notebook, tmp_path):
    e, run = _fake_run(tiny_notebook, tmp_path)
    (run / rp.EXECUTED_DIR / "tiny_fig.ipynb").write_text("root:x:0:0:root:/root:/bin/sh\n")
    with pytest.raises(rpt.ReportError, match=r"not a notebook") as info:
        rpt.build_report(run, tmp_path / "site", manifest=[e])
    assert "root:x" not in str(info.value)


HOSTILE = textwrap.dedent(
    """\
    from IPython.display import HTML, Javascript, display

    png = "data:image/png;base64,iVBORw0KGgo="
    display(HTML(f"<b>bold</b><script>alert('html')</script><img src={png} onerror=alert(1)>"))
    display(Javascript("alert('js')"))
    """
)


def test_markdown_and_html_outputs_are_sanitised(tiny_notebook, tmp_path):
    md = (
        "md",
        "# Hostile\nA parabola $x^2$.\n\n<script>alert('md')</script> "
        "<a href=\"javascript:alert('a')\">x</a> "
        '<iframe src="https://evil.example"></iframe> and $x^2$',
    )
    e = tiny_notebook("hostile", "", md, HOSTILE, outputs=())
    run = tmp_path / "run"
    rp.reproduce(manifest=[e], out=run, stream=open(os.devnull, "w"))
    site = rpt.build_report(run, tmp_path / "site", manifest=[e])
    page = (site / "notebooks" / "hostile.html").read_text()
    assert "<b>bold</b>" in page and "<math" in page  # the allowed tags stay
    scripts = re.findall(r"<script\b[^>]*>(.*?)</script>", page, re.S)
    assert not [s for s in scripts if "alert" in s], scripts
    tags = re.findall(r"<[a-zA-Z][^>]*>", page)  # escaped source code is text, not tags
    assert not [t for t in tags if re.search(r"\bon\w+\s*=|javascript:|<iframe", t)]
    assert rpt.check_site(site) == []


def test_sanitise_keeps_images_and_math_only():
    out = rpt.sanitise(
        '<img src="data:image/png;base64,AAAA" onload="x()"><a href="data:text/html,<b>">d</a>'
        '<math display="block"><mi>x</mi></math><form><input></form><style>b{}</style>'
    )
    assert '<img src="data:image/png;base64,AAAA">' in out
    assert "data:text/html" not in out and "onload" not in out and "<form" not in out
    assert '<math display="block"><mi>x</mi></math>' in out and "<style" not in out


# ----------------------------------------------------------------------------- --out


def test_out_refuses_a_folder_it_did_not_make(committed, tmp_path):
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "chapter1.tex").write_text("years of work")
    with pytest.raises(rpt.ReportError, match=r"not empty and not made by the report"):
        rpt.build_report(committed, thesis)
    assert (thesis / "chapter1.tex").read_text() == "years of work"
    assert sorted(p.name for p in thesis.iterdir()) == ["chapter1.tex"]


@pytest.mark.parametrize(
    "where", ["run", "parent of run", "run/figures", "run/figures/sub", "repository"]
)
def test_out_is_never_an_input_or_above_it(committed, tmp_path, where):
    run = committed
    out = {
        "run": run,
        "parent of run": tmp_path,
        "run/figures": run / "figures",
        "run/figures/sub": run / "figures" / "sub",
        "repository": rp.REPO_ROOT,
    }[where]
    before = _tree(run)
    with pytest.raises(rpt.ReportError, match=r"--out .*input"):
        rpt.build_report(run, out)
    assert _tree(run) == before


def test_out_replaces_only_its_own_report(committed, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    site = rpt.build_report(committed, empty)
    assert (site / rpt.MARKER).is_file() and (site / "index.html").is_file()
    (site / "stale.html").write_text("old")
    rpt.build_report(committed, site)  # made by the report: replaced
    assert not (site / "stale.html").exists() and (site / "index.html").is_file()


def test_cli_report_refusal_is_one_line(committed, tmp_path, capsys):
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "a.txt").write_text("keep")
    # a refused --out is a usage error (exit 2), not a failed build (1)
    assert cli.main(["report", "--build", str(committed), "--out", str(thesis)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not made by the report" in err
    assert (thesis / "a.txt").read_text() == "keep"


# ----------------------------------------------------------------------------- the browser


@pytest.mark.browser
def test_committed_report_first_screen_in_headless_chromium(browser, committed, tmp_path):
    site = rpt.build_report(committed, tmp_path / "site")
    rows = _claims_rows()
    with offline_page(browser, viewport={"width": 1400, "height": 900}) as page:
        page.goto((site / "index.html").as_uri(), wait_until="load")
        box = page.evaluate(
            """() => {
              const r = s => document.querySelector(s).getBoundingClientRect();
              return {tally: r('.tally').bottom, findings: r('ol.findings').bottom,
                      paragraph: r('#verdict .paragraph').bottom,
                      width: document.documentElement.clientWidth,
                      scroll: document.documentElement.scrollWidth};
            }"""
        )
        assert box["findings"] <= 900 and box["tally"] < box["paragraph"] < box["findings"], box
        assert box["scroll"] <= box["width"], box
        # No table is wider than the page or scrolls sideways inside a box.
        wide = page.evaluate(
            """() => Array.from(document.querySelectorAll('table')).filter(t => {
                 const r = t.getBoundingClientRect();
                 let p = t.parentElement, hidden = false;
                 while (p) {
                   if (p.scrollWidth > p.clientWidth + 1 &&
                       getComputedStyle(p).overflowX !== 'visible') hidden = true;
                   p = p.parentElement;
                 }
                 return r.right > document.documentElement.clientWidth + 1 || hidden;
               }).map(t => t.id || t.querySelector('th').textContent)"""
        )
        assert wide == []
        # Colour-coded verdicts: three different backgrounds, each with its text.
        colours = page.evaluate(
            """() => Object.fromEntries(Array.from(document.querySelectorAll('#ledger td.verdict'))
                 .map(td => [td.textContent.trim(), getComputedStyle(td).backgroundColor]))"""
        )
        verdicts = {r["verdict"] for r in _claims_rows()}
        assert len(set(colours.values())) == len(colours) == len(verdicts), colours
        # The section filter: 5.2.2 leaves exactly the ledger's 5.2.2 rows.
        page.select_option("#ledger-section", "5.2.2")
        shown = page.evaluate(
            "() => Array.from(document.querySelectorAll('#ledger tbody tr'))"
            ".filter(r => !r.hidden).map(r => r.id)"
        )
        want = [f"claim-{r['claim_id']}" for r in rows if "5.2.2" in _sections_list(r)]
        assert shown == want and want
        assert page.text_content("#ledger-count") == f"{len(want)} of {len(rows)} claims shown"
        page.select_option("#ledger-section", "")
        page.select_option("#ledger-verdict", "partly")
        shown = page.evaluate(
            "() => Array.from(document.querySelectorAll('#ledger tbody tr'))"
            ".filter(r => !r.hidden).length"
        )
        assert shown == sum(r["verdict"] == "partly" for r in rows)
        assert broken_links(page) == []
        assert page.blocked == []


def _sections_list(row: dict[str, str]) -> list[str]:
    return [t.strip() for t in re.split(r"[,;]", row["section"])]


def test_hide_input_cells_show_no_code(tiny_notebook, tmp_path):
    e, run = _fake_run(tiny_notebook, tmp_path)
    executed = run / rp.EXECUTED_DIR / "tiny_fig.ipynb"
    nb = nbformat.read(executed, as_version=4)
    hidden = nbformat.v4.new_code_cell("hidden_code_marker = 1")
    hidden.metadata["tags"] = ["hide-input"]
    hidden["id"] = "hidden"
    nb.cells.append(hidden)
    nbformat.write(nb, executed)
    site = rpt.build_report(run, tmp_path / "site", manifest=[e])
    page = (site / "notebooks" / "tiny_fig.html").read_text()
    assert "hidden_code_marker" not in page and "amplitude" in page


def test_a_report_from_before_the_marker_is_replaced(committed, tmp_path):
    old = tmp_path / "old-report"
    (old / "figures").mkdir(parents=True)
    (old / "index.html").write_text(
        "<!DOCTYPE html>\n<html><head><title>vsibf: variable-spot ion beam figuring, "
        "the compendium's results</title></head></html>\n"
    )
    site = rpt.build_report(committed, old)
    assert (site / rpt.MARKER).is_file()
    # ... but not a folder that merely holds an index.html of another kind, or more files.
    other = tmp_path / "site-of-mine"
    other.mkdir()
    (other / "index.html").write_text("<title>my homepage</title>")
    with pytest.raises(rpt.ReportError, match="not made by the report"):
        rpt.build_report(committed, other)
    (old / "thesis.tex").write_text("keep")
    with pytest.raises(rpt.ReportError, match="not made by the report"):
        (old / rpt.MARKER).unlink()
        rpt.build_report(committed, old)
    assert (old / "thesis.tex").read_text() == "keep"
