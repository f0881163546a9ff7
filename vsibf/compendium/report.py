"""A static report a reviewer reads without running anything (``python -m vsibf report``).

Built from the executed notebooks of the last run (``<build>/build/notebooks/``, chosen
through ``<build>/build/run-log.json``, which :mod:`vsibf.compendium.reproduce` writes;
``<build>`` is the run's output root) into ``build/report/``::

    index.html              claims ledger, Table 2 next to the paper's, then every
                            figure and table of the manifest, each linking to the
                            notebook page (and cell) that made it, with its parameters
    notebooks/NAME.html     each executed notebook (nbconvert, JupyterLab look)
    figures/  tables/       copies of the figures and tables (CSV, Markdown, LaTeX)
    _static/                one stylesheet shared by the notebook pages

The pages load nothing from the network: nbconvert's ``lab`` template is used without
its require.js, MathJax, Mermaid and widget scripts (all from CDNs); its stylesheet is
written once under ``_static/`` without its comments; math in Markdown cells is turned
into MathML (``latex2mathml``), which browsers render natively; images are local files or
``data:`` URIs.  :func:`external_references` lists any reference that would load a
remote resource, and the build fails if there is one.

Deterministic: no timestamps, absolute paths or kernel ids (the runner normalises the
executed notebooks, and the report writes only paths relative to the run's root), so two
builds from the same run are byte-identical.  The folder is built next to the target and
swapped into place, so a failed build leaves the previous report as it was.
"""

from __future__ import annotations

import csv
import hashlib
import html
import os
import re
import shutil
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import unquote

from . import reproduce
from .manifest import MANIFEST, REPO_ROOT, NotebookEntry

#: Rows of a table shown in the index (the full table is linked).
MAX_TABLE_ROWS = 40
_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".svg", ".gif")
_TABLE_SUFFIXES = (".csv", ".md", ".tex")


#: Where the report goes unless ``--out`` is given.
REPORT_OUT = REPO_ROOT / "build" / "report"


class ReportError(RuntimeError):
    """The report cannot be built (no executed notebooks, unreadable files, remote assets)."""


@dataclass
class Executed:
    """One executed notebook found for a manifest entry."""

    entry: NotebookEntry
    path: Path
    mode: str  # "full" or "quick"
    parameters: list[tuple[str, str, str, str]]  # (name, value, default, source)


# ----------------------------------------------------------------------------- finding the run


def _mode(path: Path) -> str:
    return "quick" if path.name.endswith(".quick.ipynb") else "full"


def last_run_root() -> Path:
    """The repository or ``build/quick/``: whichever has the newer run log (repository if none)."""

    roots = [r for r in (REPO_ROOT, reproduce.QUICK_OUT) if (r / reproduce.RUN_LOG).is_file()]
    return (
        max(roots, key=lambda r: (r / reproduce.RUN_LOG).stat().st_mtime_ns) if roots else REPO_ROOT
    )


def find_executed(build: Path, manifest: Sequence[NotebookEntry] = MANIFEST) -> list[Executed]:
    """The executed notebook of the last run of each entry under ``build`` (if any).

    The run log names it; without a log, ``NAME.ipynb`` (full) is preferred to
    ``NAME.quick.ipynb``.
    """

    log = reproduce.read_run_log(build).get("notebooks", {})
    found: list[Executed] = []
    for e in manifest:
        rec = log.get(e.name)
        candidates = [build / rec["executed"]] if rec and rec.get("executed") else []
        candidates += [
            build / reproduce.EXECUTED_DIR / f"{e.name}.ipynb",
            build / reproduce.EXECUTED_DIR / f"{e.name}.quick.ipynb",
        ]
        path = next((p for p in candidates if p.is_file()), None)
        if path is not None:
            found.append(Executed(e, path, _mode(path), parameters_of(path, e)))
    return found


def parameters_of(path: Path, e: NotebookEntry) -> list[tuple[str, str, str, str]]:
    """``(name, value, default, source)`` of every parameter an executed notebook ran with.

    ``default`` is the notebook's parameters cell; ``value`` is what papermill injected
    (else the default); ``source`` is ``default``, ``runner`` (``figures_dir``,
    ``tables_dir``), ``quick`` (the manifest's quick override) or ``-p`` (the user's).
    """
    import nbformat

    try:
        nb = nbformat.read(path, as_version=4)
    except Exception as exc:
        raise ReportError(f"cannot read executed notebook {path.name}: {exc}") from None
    injected = dict(nb.metadata.get("papermill", {}).get("parameters", {}))
    quick = _mode(path) == "quick"
    rows = []
    for name, spec in reproduce.notebook_parameters(path).items():
        default = str(spec.get("default", ""))
        if name in injected:
            value = (
                repr(injected[name])
                if not isinstance(injected[name], str)
                else (f'"{injected[name]}"')
            )
            if name in reproduce.RUNNER_PARAMETERS:
                source = "runner"
            elif quick and name in e.quick and e.quick[name] == injected[name]:
                source = "quick"
            else:
                source = "-p"
        else:
            value, source = default, "default"
        rows.append((name, value, default, source))
    return rows


# ----------------------------------------------------------------------------- notebook pages

_PAGE_TEMPLATE = """{%- extends 'lab/index.html.j2' -%}
{%- block html_head_js -%}{%- endblock html_head_js -%}
{% block jupyter_widgets %}{% endblock jupyter_widgets %}
{%- block html_head_js_mathjax -%}{%- endblock html_head_js_mathjax -%}
{%- block html_head_js_mermaidjs -%}{%- endblock html_head_js_mermaidjs -%}
{%- block body_header -%}
{{ super() }}
{{ resources.vsibf_header }}
{%- endblock body_header -%}
"""


def _exporter():
    from jinja2 import DictLoader, pass_context
    from latex2mathml.converter import convert
    from nbconvert import HTMLExporter
    from nbconvert.filters.markdown_mistune import IPythonRenderer, MarkdownWithMath

    def mathml(tex: str, display: str) -> str:
        try:
            out = convert(tex, display=display)
        except Exception:  # latex2mathml raises its own types on TeX it does not know
            return f'<code class="tex">{html.escape(tex)}</code>'
        return out.replace(' xmlns="http://www.w3.org/1998/Math/MathML"', "")

    class MathMLRenderer(IPythonRenderer):
        """nbconvert's Markdown renderer with math as MathML (no MathJax needed)."""

        def block_math(self, body: str) -> str:
            return mathml(body, "block")

        def inline_math(self, body: str) -> str:
            if "`" in body:  # "$100 ... `$110`": GRBL settings in code spans, not math
                return html.escape(f"${body}$")
            return mathml(body, "inline")

        def latex_environment(self, name: str, body: str) -> str:
            return mathml(f"\\begin{{{name}}}{body}\\end{{{name}}}", "block")

    class ReportExporter(HTMLExporter):
        @pass_context
        def markdown2html(self, context, source):
            cell = context.get("cell", {})
            renderer = MathMLRenderer(
                escape=False,
                attachments=cell.get("attachments", {}),
                embed_images=self.embed_images,
                path="",
                anchor_link_text=self.anchor_link_text,
                exclude_anchor_links=self.exclude_anchor_links,
                **self.lexer_options,
            )
            return MarkdownWithMath(renderer=renderer).render(source)

    return ReportExporter(
        template_name="lab",
        extra_loaders=[DictLoader({"vsibf_page.html.j2": _PAGE_TEMPLATE})],
        template_file="vsibf_page.html.j2",
    )


_STYLE = re.compile(r"<style[^>]*>(.*?)</style>", re.S)
_CSS_COMMENT = re.compile(r"/\*.*?\*/", re.S)


def _split_css(page: str) -> tuple[str, str]:
    """Move the ``<style>`` blocks of a page's ``<head>`` out; returns (page, css)."""
    head_end = page.index("</head>")
    head, rest = page[:head_end], page[head_end:]
    css = "\n".join(_CSS_COMMENT.sub("", m.group(1)).strip() for m in _STYLE.finditer(head))
    css = re.sub(r"\n\s*\n+", "\n", css)
    return _STYLE.sub("", head) + "{{CSS_LINK}}\n" + rest, css + "\n"


# ----------------------------------------------------------------------------- HTML pieces

_INDEX_CSS = """
body { font-family: "DejaVu Sans", Arial, sans-serif; max-width: 1100px; margin: 2em auto;
       padding: 0 1em; color: #222; line-height: 1.45; }
h1 { font-size: 1.7em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; }
table { border-collapse: collapse; margin: .6em 0 1.2em; font-size: .88em; }
th, td { border: 1px solid #ccc; padding: .25em .5em; text-align: left; vertical-align: top; }
th { background: #f2f2f2; }
figure { margin: 1em 0 2em; } figure img { max-width: 100%; height: auto;
       border: 1px solid #eee; }
figcaption, .meta { font-size: .88em; color: #555; }
code { background: #f6f6f6; padding: 0 .2em; }
.scroll { overflow-x: auto; max-width: 100%; }
.note { background: #fff8e1; border-left: 4px solid #f0c000; padding: .5em 1em; }
"""
_NAV_CSS = """
nav.vsibf { font: 14px "DejaVu Sans", Arial, sans-serif; background: #f6f8fa;
       border-bottom: 1px solid #ddd; padding: .8em 1.2em; margin-bottom: 1em; }
nav.vsibf .scroll { overflow-x: auto; }
nav.vsibf table { border-collapse: collapse; font-size: 12px; margin: .4em 0; }
nav.vsibf th, nav.vsibf td { border: 1px solid #ccc; padding: .15em .4em; text-align: left; }
"""


def _esc(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _table(rows: list[list[str]], *, max_rows: int | None = None, cls: str = "") -> str:
    if not rows:
        return "<p><em>(empty table)</em></p>"
    head, body = rows[0], rows[1:]
    shown = body if max_rows is None else body[:max_rows]
    # Wide tables scroll inside their box instead of widening the page.
    out = ["<div class='scroll'>", f'<table class="{cls}">' if cls else "<table>", "<thead><tr>"]
    out += [f"<th>{_esc(h)}</th>" for h in head]
    out.append("</tr></thead><tbody>")
    for r in shown:
        out.append("<tr>" + "".join(f"<td>{_esc(c)}</td>" for c in r) + "</tr>")
    out.append("</tbody></table></div>")
    if len(shown) < len(body):
        out.append(f"<p class='meta'>first {len(shown)} of {len(body)} rows shown</p>")
    return "".join(out)


def _read_csv(path: Path) -> list[list[str]]:
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            return [row for row in csv.reader(fh)]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ReportError(f"cannot read table {path.name}: {exc}") from None


def _params_table(ex: Executed) -> str:
    rows = [["parameter", "value", "default (parameters cell)", "set by"]]
    rows += [[n, v, d, s] for n, v, d, s in ex.parameters]
    return _table(rows)


def _netcdf_summary(path: Path) -> str:
    import xarray as xr

    try:
        with xr.open_dataset(path, engine="scipy") as ds:
            items = []
            for name, var in ds.data_vars.items():
                dims = ", ".join(f"{d}: {n}" for d, n in zip(var.dims, var.shape))
                units = var.attrs.get("units", "")
                items.append(
                    f"<li><code>{_esc(name)}</code> ({_esc(dims)})"
                    f"{f' [{_esc(units)}]' if units else ''}</li>"
                )
            coords = ", ".join(
                f"{c} ({ds[c].size}{', ' + ds[c].attrs['units'] if 'units' in ds[c].attrs else ''})"
                for c in ds.coords
            )
    except Exception as exc:
        return f"<p class='note'>unreadable netCDF file: {_esc(type(exc).__name__)}</p>"
    return f"<ul>{''.join(items)}</ul><p class='meta'>coordinates: {_esc(coords) or 'none'}</p>"


def _cell_anchor(nb, needle: str) -> str:
    """``#cell-id=...`` of the first code cell whose source mentions ``needle``, else ``""``."""
    for cell in nb.cells:
        if cell.get("cell_type") == "code" and needle in cell.get("source", ""):
            return f"#cell-id={cell.get('id')}"
    return ""


# ----------------------------------------------------------------------------- checks


_RESOURCE = re.compile(
    r"""<(?:script|img|link|iframe|source|video|audio|embed|object)\b[^>]*?"""
    r"""\b(?:src|href|data)\s*=\s*["']([^"']*)["']""",
    re.I | re.S,
)
_CSS_URL = re.compile(r"""url\(\s*["']?([^"')]+)""", re.I)
_CSS_IMPORT = re.compile(r"""@import\s+["']([^"']+)""", re.I)


def external_references(text: str) -> list[str]:
    """URLs in an HTML or CSS text that a browser would fetch from the network.

    ``src``/``href`` of resource elements (script, img, link, iframe, ...), CSS ``url()``
    and ``@import``; ``data:`` URIs and relative paths are local.  Hyperlinks (``<a>``)
    are not fetched and are not listed.
    """
    refs = _RESOURCE.findall(text) + _CSS_URL.findall(text) + _CSS_IMPORT.findall(text)
    return sorted({r for r in refs if re.match(r"^\s*(?:[a-z][a-z0-9+.-]*:)?//", r, re.I)})


def local_references(page: str) -> list[str]:
    """Relative ``href``/``src`` targets of a page (no scheme, no ``data:``), fragments kept."""
    refs = re.findall(r"""\b(?:href|src)\s*=\s*["']([^"']+)["']""", page)
    return [r for r in refs if not re.match(r"^[a-z][a-z0-9+.-]*:", r, re.I)]


def _ids(page: str) -> set[str]:
    return {unquote(i) for i in re.findall(r"""\bid\s*=\s*["']([^"']+)["']""", page)}


def check_site(root: Path) -> list[str]:
    """Problems of a built site: remote references, local links to missing files or anchors."""
    problems: list[str] = []
    pages = sorted(root.rglob("*.html"))
    ids = {p.resolve(): _ids(p.read_text(encoding="utf-8")) for p in pages}
    for p in [*pages, *sorted(root.rglob("*.css"))]:
        text = p.read_text(encoding="utf-8")
        rel = p.relative_to(root).as_posix()
        problems += [f"{rel}: remote reference {u}" for u in external_references(text)]
        if p.suffix != ".html":
            continue
        for ref in local_references(text):
            target, _, frag = html.unescape(ref).partition("#")
            dest = (p.parent / unquote(target)).resolve() if target else p.resolve()
            if not dest.exists():
                problems.append(f"{rel}: link to missing {ref}")
            elif frag and unquote(frag) not in ids.get(dest, set()):
                problems.append(f"{rel}: link to missing anchor {ref}")
    return problems


# ----------------------------------------------------------------------------- building


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")


def _notebook_page(exporter, ex: Executed, css_files: dict[str, str]) -> tuple[str, Any]:
    import nbformat

    nb = nbformat.read(ex.path, as_version=4)
    e = ex.entry
    outs = "".join(
        f'<li><a href="../index.html#{_esc(_anchor(o))}">{_esc(o)}</a></li>' for o in e.outputs
    )
    header = (
        '<nav class="vsibf"><a href="../index.html">&larr; report index</a> &middot; '
        f"<strong>{_esc(e.name)}</strong> ({ex.mode} run): {_esc(e.description)}"
        f"<details><summary>parameters it ran with</summary>{_params_table(ex)}</details>"
        f"<details><summary>files it wrote</summary><ul>{outs}</ul></details></nav>"
    )
    body, _ = exporter.from_notebook_node(
        nb, resources={"vsibf_header": header, "metadata": {"name": e.name, "path": ""}}
    )
    page, css = _split_css(body)
    digest = hashlib.sha256(css.encode()).hexdigest()[:10]
    name = f"notebook-{digest}.css"
    css_files[name] = css
    extra = f"<style>{_NAV_CSS}</style>"
    page = page.replace(
        "{{CSS_LINK}}", f'<link rel="stylesheet" href="../_static/{name}">\n{extra}'
    )
    return page, nb


def _anchor(rel: str) -> str:
    return "out-" + re.sub(r"[^A-Za-z0-9_-]+", "-", rel)


def _outputs_html(ex: Executed | None, e: NotebookEntry, build: Path, site: Path, nb) -> str:
    """Figures, tables and grids of one entry, copied into the site."""
    parts: list[str] = []
    page = f"notebooks/{e.name}.html"
    done: set[str] = set()
    for rel in e.outputs:
        if rel in done:
            continue
        src = build / rel
        stem = Path(rel).stem
        anchor = _cell_anchor(nb, stem) if nb is not None else ""
        made_by = (
            f'made by <a href="{page}{anchor}">{_esc(e.name)}</a>'
            if ex is not None
            else "(notebook not run)"
        )
        if not src.is_file():
            parts.append(f"<p id='{_anchor(rel)}' class='note'>{_esc(rel)}: missing</p>")
            done.add(rel)
            continue
        suffix = src.suffix.lower()
        if suffix in _IMAGE_SUFFIXES:
            dest = site / "figures" / src.name
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dest)
            parts.append(
                f"<figure id='{_anchor(rel)}'><img src='figures/{_esc(src.name)}' "
                f"alt='{_esc(stem)}'><figcaption><code>{_esc(rel)}</code> &mdash; {made_by}"
                "</figcaption></figure>"
            )
            done.add(rel)
        elif suffix in _TABLE_SUFFIXES:
            siblings = [
                r for r in e.outputs if Path(r).stem == stem and Path(r).suffix in _TABLE_SUFFIXES
            ]
            links = []
            for r in siblings:
                if (build / r).is_file():
                    dest = site / "tables" / Path(r).name
                    dest.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(build / r, dest)
                    links.append(
                        f"<a href='tables/{_esc(Path(r).name)}'>{_esc(Path(r).suffix[1:])}</a>"
                    )
            csv_rel = next((r for r in siblings if r.endswith(".csv")), None)
            table = (
                _table(_read_csv(build / csv_rel), max_rows=MAX_TABLE_ROWS)
                if csv_rel and (build / csv_rel).is_file()
                else ""
            )
            ids = "".join(f"<span id='{_anchor(r)}'></span>" for r in siblings[1:])
            parts.append(
                f"<section id='{_anchor(siblings[0])}'>{ids}<h3><code>{_esc(stem)}</code></h3>"
                f"{table}<p class='meta'>{' &middot; '.join(links)} &mdash; {made_by}</p>"
                "</section>"
            )
            done.update(siblings)
        elif suffix == ".nc":
            parts.append(
                f"<section id='{_anchor(rel)}'><h3><code>{_esc(Path(rel).name)}</code> "
                f"(netCDF grid)</h3>{_netcdf_summary(src)}<p class='meta'>{made_by}</p>"
                "</section>"
            )
            done.add(rel)
        else:
            dest = site / "files" / src.name
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dest)
            parts.append(
                f"<p id='{_anchor(rel)}'><a href='files/{_esc(src.name)}'>{_esc(rel)}</a> "
                f"&mdash; {made_by}</p>"
            )
            done.add(rel)
    return "".join(parts)


def _claims_html(build: Path, site: Path) -> str:
    csv_path, md_path = build / "paper_tables" / "claims.csv", build / "paper_tables" / "claims.md"
    if csv_path.is_file():
        (site / "tables").mkdir(parents=True, exist_ok=True)
        shutil.copyfile(csv_path, site / "tables" / "claims.csv")
        return _table(_read_csv(csv_path)) + (
            "<p class='meta'><a href='tables/claims.csv'>claims.csv</a></p>"
        )
    if md_path.is_file():
        (site / "tables").mkdir(parents=True, exist_ok=True)
        shutil.copyfile(md_path, site / "tables" / "claims.md")
        text = md_path.read_text(encoding="utf-8")
        return (
            f"<pre>{_esc(text)}</pre><p class='meta'><a href='tables/claims.md'>claims.md</a></p>"
        )
    return (
        "<p class='note'>No claims ledger in this run (<code>paper_tables/claims.csv</code> "
        "does not exist yet).</p>"
    )


def _table2_html(build: Path, found: dict[str, Executed]) -> str:
    path = build / "paper_tables" / "table2_vs_paper.csv"
    if not path.is_file():
        return (
            "<p class='note'>No Table 2 comparison in this run "
            "(<code>paper_tables/table2_vs_paper.csv</code> is written by 07_figuring_2d).</p>"
        )
    rows = _read_csv(path)
    producer = next(
        (x for x in found.values() if "paper_tables/table2_vs_paper.csv" in x.entry.outputs), None
    )
    link = (
        f" &mdash; made by <a href='notebooks/{producer.entry.name}.html'>"
        f"{producer.entry.name}</a> ({producer.mode} run)"
        if producer
        else ""
    )
    return (
        "<p>Each of our values (<em>ours</em>) next to the paper's (<em>paper</em>) and their "
        f"ratio.</p>{_table(rows)}<p class='meta'>"
        f"<a href='#{_anchor('paper_tables/table2_vs_paper.csv')}'>"
        f"table2_vs_paper</a>{link}</p>"
    )


def build_report(
    build: str | Path | None = None,
    out: str | Path | None = None,
    *,
    manifest: Sequence[NotebookEntry] = MANIFEST,
) -> Path:
    """Build the static report; returns its folder (see the module docstring).

    Parameters
    ----------
    build : path, optional
        Output root of the run (what ``reproduce --out`` was); default the last run of
        the two default roots, the repository (``make reproduce``) and ``build/quick/``
        (``--quick``), by the date of their run logs.
    out : path, optional
        Report folder; default ``build/report/`` in the repository.
    """
    build = Path(build).resolve() if build is not None else last_run_root()
    site = Path(out).resolve() if out is not None else REPORT_OUT
    if not build.is_dir():
        raise ReportError(f"--build {build}: not a folder")
    found_list = find_executed(build, manifest)
    if not found_list:
        raise ReportError(
            f"no executed notebooks under {build / 'build' / 'notebooks'}: run "
            "`make reproduce` (or python -m vsibf reproduce) first"
        )
    found = {x.entry.name: x for x in found_list}
    if site.exists() and not site.is_dir():
        raise ReportError(f"--out {site}: is a file, not a folder")
    try:
        site.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReportError(f"--out {site}: cannot create it: {exc.strerror}") from None
    tmp = site.with_name(f".{site.name}.tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        _build_into(tmp, build, manifest, found)
        problems = check_site(tmp)
        if problems:
            raise ReportError(f"the report has {len(problems)} problem(s): {problems[:5]}")
        _swap(tmp, site)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return site


def _swap(tmp: Path, site: Path) -> None:
    """Put the new folder in place; the old one is removed only after the rename."""
    old = site.with_name(f".{site.name}.old{os.getpid()}")
    if site.exists():
        os.replace(site, old)
    os.replace(tmp, site)
    shutil.rmtree(old, ignore_errors=True)


def _build_into(
    site: Path, build: Path, manifest: Sequence[NotebookEntry], found: dict[str, Executed]
) -> None:
    exporter = _exporter()
    css_files: dict[str, str] = {}
    sections: list[str] = []
    toc: list[str] = []
    for e in manifest:
        ex = found.get(e.name)
        nb = None
        if ex is not None:
            page, nb = _notebook_page(exporter, ex, css_files)
            _write(site / "notebooks" / f"{e.name}.html", page)
        toc.append(
            f"<li><a href='#{_esc(e.name)}'>{_esc(e.name)}</a>: {_esc(e.description)}"
            f"{'' if ex else ' <em>(not run)</em>'}</li>"
        )
        head = (
            f"<p class='meta'>executed notebook: <a href='notebooks/{_esc(e.name)}.html'>"
            f"{_esc(e.name)}</a> ({ex.mode} run)</p><details><summary>parameters it ran "
            f"with</summary>{_params_table(ex)}</details>"
            if ex
            else "<p class='note'>not run in this build: no executed notebook.</p>"
        )
        sections.append(
            f"<section id='{_esc(e.name)}'><h2>{_esc(e.name)}: {_esc(e.description)}</h2>"
            f"{head}{_outputs_html(ex, e, build, site, nb)}</section>"
        )
    for name, css in css_files.items():
        _write(site / "_static" / name, css)
    modes = sorted({x.mode for x in found.values()})
    mode_note = (
        "<p class='note'>These are <strong>quick</strong> runs (small parameters for the "
        "tests): the numbers are not the paper's.</p>"
        if "quick" in modes
        else ""
    )
    index = (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        "<title>vsibf: variable-spot ion beam figuring, the compendium's results</title>"
        f"<style>{_INDEX_CSS}</style></head><body>"
        "<h1>Variable-spot ion beam figuring: the compendium's results</h1>"
        "<p>Every figure and table of the compendium as the last run made them, each linked "
        "to the executed notebook that made it, with the parameters it ran with. Built by "
        "<code>make report</code> from the executed notebooks of <code>make reproduce</code>."
        f"</p>{mode_note}"
        "<h2 id='claims'>Claims ledger</h2>"
        f"{_claims_html(build, site)}"
        "<h2 id='table2'>Table 2: ours next to the paper's</h2>"
        f"{_table2_html(build, found)}"
        f"<h2 id='contents'>Notebooks</h2><ul>{''.join(toc)}</ul>"
        f"{''.join(sections)}</body></html>\n"
    )
    _write(site / "index.html", index)


def iter_pages(site: Path) -> Iterable[Path]:
    """The HTML pages of a built report (index first)."""
    yield site / "index.html"
    yield from sorted((site / "notebooks").glob("*.html"))
