"""A static report a reviewer reads without running anything (``python -m vsibf report``).

Built from the executed notebooks of the last run (``<build>/build/notebooks/``, chosen
through ``<build>/build/run-log.json``, which :mod:`vsibf.compendium.reproduce` writes;
``<build>`` is the run's output root) into ``build/report/``.  On a fresh clone, with no
run, it is built at once from the committed outputs (``figures/``, ``paper_tables/``),
labelled "committed outputs, not re-run on this machine" (with ``paper_tables/PLATFORM.md``
if present)::

    index.html              first screen: the tally by verdict, the one-paragraph
                            verdict, three key findings linked to their evidence;
                            the claims ledger (colour and text verdicts, filterable by
                            section); Table 2 in the paper's layout; then every figure
                            (``<figure>``: what it shows, our numbers, the paper's
                            caption and numbers) and table of the manifest, each
                            linking to the notebook page (and cell) that made it
    notebooks/NAME.html     each executed notebook (nbconvert, JupyterLab look)
    figures/  tables/       copies of the figures and tables (CSV, Markdown, LaTeX)
    _static/                one stylesheet shared by the notebook pages

The pages load nothing from the network: nbconvert's ``lab`` template is used without
its require.js, MathJax, Mermaid and widget scripts (all from CDNs); its stylesheet is
written once under ``_static/`` without its comments; math in Markdown cells is turned
into MathML (``latex2mathml``), which browsers render natively; images are local files or
``data:`` URIs.  :func:`external_references` lists any reference that would load a
remote resource, and the build fails if there is one.

Safe with hostile input: every path (from the run log or the manifest) is confined to its
root and symbolic links are refused, so nothing outside the run is read or published;
Markdown cells and ``text/html`` outputs are sanitised with ``nh3`` (an allow-list of the
few tags the pages need; scripts and JavaScript outputs are dropped); ``--out`` is written
only if it is new, empty or a folder the report made (marker file :data:`MARKER`), and
never if it is, or holds, an input or the repository.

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
import tempfile
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import unquote

from ..core.paper import PAPER_TABLE2
from ..core.paths import confined as _confined
from ..figures.captions import FigureCaption, caption_for
from . import reproduce
from .manifest import MANIFEST, REPO_ROOT, NotebookEntry

#: Rows of a table shown in the index (the full table is linked).
MAX_TABLE_ROWS = 40
_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".svg", ".gif")
_TABLE_SUFFIXES = (".csv", ".md", ".tex")


#: Where the report goes unless ``--out`` is given.
REPORT_OUT = REPO_ROOT / "build" / "report"

#: The file that marks a folder as made by the report (only such a folder is replaced).
MARKER = ".vsibf-report"

#: How outputs are labelled when no notebook was executed on this machine.
COMMITTED_LABEL = "committed outputs, not re-run on this machine"

#: The claims of the ledger shown first, as the three findings a reviewer must know: the
#: paper's main conclusion, its ordering of the three cases, and "a promising alternative".
#: (Claim ids; their numbers and verdicts are read from the run's ledger.)
KEY_CLAIMS = ("C31", "C25", "C32")

#: Verdicts of the ledger, in tally order, with a symbol shown next to the text label.
#: The ledger's verdicts (``vsibf.judge.claims.VERDICTS``) and their symbols (decoration: the
#: words are the label).
VERDICTS = {
    "reproduced": "\u2714",
    "partly": "\u25d0",
    "not reproduced": "\u2718",
    "undecided": "?",
    "not testable": "\u2013",
}


class ReportError(RuntimeError):
    """The report cannot be built (no executed notebooks, unreadable files, remote assets)."""


class ReportOutRefused(ReportError):
    """``--out`` names a folder the report may not write (a usage error: exit 2)."""


@dataclass
class Executed:
    """One executed notebook found for a manifest entry."""

    entry: NotebookEntry
    path: Path
    mode: str  # "full" or "quick"
    parameters: list[tuple[str, str, str, str]]  # (name, value, default, source)


# ----------------------------------------------------------------------------- confinement


def confined(root: Path, rel: str | Path, *, what: str = "path") -> Path:
    """``root / rel`` inside the run's root (:func:`vsibf.core.paths.confined`).

    Raises :class:`ReportError` for an absolute path, a ``..``, a symbolic link in any
    component under ``root`` or a path resolving outside it; the message names the path,
    never what the file holds.
    """
    return _confined(
        root, rel, what=what, error=ReportError, why=" (the report reads nothing outside it)"
    )


_REPORT_ENTRIES = {"index.html", "notebooks", "figures", "tables", "files", "_static", MARKER}
_REPORT_TITLE = "<title>vsibf: variable-spot ion beam figuring"


def made_by_report(site: Path) -> bool:
    """Whether folder ``site`` is a report (its marker, or a report from before the marker:
    only the report's own entries and an ``index.html`` with the report's title)."""
    if (site / MARKER).is_file():
        return True
    index = site / "index.html"
    if not index.is_file() or index.is_symlink():
        return False
    if not {p.name for p in site.iterdir()} <= _REPORT_ENTRIES:
        return False
    with open(index, encoding="utf-8", errors="replace") as fh:
        return _REPORT_TITLE in fh.read(4096)


def check_out(site: Path, roots: Iterable[Path], folders: Iterable[Path] = ()) -> None:
    """Refuse a report folder that would overwrite anything the report did not make.

    ``site`` must be new, empty, or a folder a previous report made (it holds
    :data:`MARKER`); it must not be, or hold, any of ``roots`` (the run's root, the
    repository) or ``folders`` (``figures/``, ``paper_tables/``, the executed notebooks),
    nor lie inside one of ``folders``.

    Raises
    ------
    ReportOutRefused
        Naming ``--out``, its value and what is allowed.
    """
    if site.is_symlink():
        raise ReportOutRefused(f"--out {site}: a symbolic link; give a real folder")
    site = site.resolve()
    folders = [f.resolve() for f in folders]
    for root in [*(r.resolve() for r in roots), *folders]:
        if site == root or root.is_relative_to(site):
            raise ReportOutRefused(
                f"--out {site}: is or holds an input of the report ({root}); give a new or "
                "empty folder outside the run's inputs (e.g. the default build/report)"
            )
    for folder in folders:
        if site.is_relative_to(folder):
            raise ReportOutRefused(
                f"--out {site}: inside an input folder of the report ({folder}); give a new "
                "or empty folder outside the run's inputs"
            )
    if site.exists():
        if not site.is_dir():
            raise ReportOutRefused(f"--out {site}: is a file, not a folder")
        if any(site.iterdir()) and not made_by_report(site):
            raise ReportOutRefused(
                f"--out {site}: not empty and not made by the report (no {MARKER} in it); "
                "give a new or empty folder, the report never replaces other files"
            )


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

    The run log names it (confined to ``build``: see :func:`confined`); without a log,
    ``NAME.ipynb`` (full) is preferred to ``NAME.quick.ipynb``.
    """

    confined(build, reproduce.RUN_LOG, what="run log")
    log = reproduce.read_run_log(build).get("notebooks", {})
    if not isinstance(log, dict):
        raise ReportError("run log: 'notebooks' is not a mapping; the log is damaged")
    found: list[Executed] = []
    executed_dir = Path(reproduce.EXECUTED_DIR)
    for e in manifest:
        rec = log.get(e.name)
        candidates = []
        if isinstance(rec, dict) and rec.get("executed"):
            candidates.append(confined(build, str(rec["executed"]), what="run log entry"))
        candidates += [
            confined(build, executed_dir / f"{e.name}.ipynb", what="executed notebook"),
            confined(build, executed_dir / f"{e.name}.quick.ipynb", what="executed notebook"),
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
    except Exception as exc:  # the message may quote the file: name its type only
        raise ReportError(
            f"cannot read executed notebook {path.name}: not a notebook ({type(exc).__name__})"
        ) from None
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


# ----------------------------------------------------------------------------- sanitising

#: Tags a Markdown cell or an ``text/html`` output may keep (everything else is stripped;
#: ``script``, ``style`` and friends are dropped with their content).
ALLOWED_TAGS = frozenset(
    "a abbr b blockquote br caption code col colgroup dd del details div dl dt em figcaption "
    "figure h1 h2 h3 h4 h5 h6 hr i img ins kbd li mark ol p pre q s samp small span strong "
    "sub summary sup table tbody td tfoot th thead tr u ul "
    # MathML (what latex2mathml writes)
    "math semantics annotation mrow mi mn mo ms mtext mspace msup msub msubsup mfrac msqrt "
    "mroot mover munder munderover mtable mtr mtd mstyle menclose mpadded mphantom".split()
)
_MATH_ATTRS = set(
    "display mathvariant stretchy fence separator lspace rspace accent accentunder "
    "columnalign rowalign columnspacing rowspacing displaystyle scriptlevel width height "
    "depth linethickness form minsize maxsize movablelimits symmetric encoding notation".split()
)
ALLOWED_ATTRIBUTES = {
    "*": {"class", "id", "title", "lang", "dir", "aria-label", "aria-hidden"},
    "a": {"href", "name"},
    "img": {"src", "alt", "width", "height"},
    "td": {"colspan", "rowspan", "align"},
    "th": {"colspan", "rowspan", "align", "scope"},
    "ol": {"start"},
    **{t: _MATH_ATTRS for t in ALLOWED_TAGS if t.startswith("m") and t != "mark"},
    "math": _MATH_ATTRS,
}


def _attribute_filter(tag: str, attr: str, value: str) -> str | None:
    """Keep ``data:`` URIs only for images (``img src="data:image/png..."``)."""
    if attr in ("href", "src") and value.strip().lower().startswith("data:"):
        return value if tag == "img" and value.strip().lower().startswith("data:image/") else None
    return value


def sanitise(fragment: str) -> str:
    """``fragment`` with only :data:`ALLOWED_TAGS` and :data:`ALLOWED_ATTRIBUTES` (``nh3``).

    Scripts, styles, event handlers, ``javascript:`` URLs, forms, frames and embedded
    objects are removed; text is kept.
    """
    import nh3

    return nh3.clean(
        fragment,
        tags=set(ALLOWED_TAGS),
        attributes={k: set(v) for k, v in ALLOWED_ATTRIBUTES.items()},
        clean_content_tags={"script", "style", "iframe", "object", "embed", "noscript"},
        url_schemes={"http", "https", "mailto", "data"},
        link_rel="noopener noreferrer",
        strip_comments=True,
        attribute_filter=_attribute_filter,
    )


#: Output types a notebook page shows as they are only after sanitising, or never.
_DROPPED_MIME = ("application/javascript", "text/javascript", "application/x-javascript")


def sanitise_notebook(nb) -> None:
    """Sanitise a notebook's outputs in place before it is rendered.

    ``text/html`` outputs go through :func:`sanitise`; JavaScript outputs, widget views and
    SVG (which may carry scripts) are dropped, a PNG or the text form staying in their place.
    """
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            data = out.get("data")
            if not data:
                continue
            for mime in list(data):
                if mime in _DROPPED_MIME or mime.startswith("application/vnd.jupyter.widget"):
                    del data[mime]
                elif mime == "image/svg+xml":
                    del data[mime]
                elif mime == "text/html":
                    value = data[mime]
                    data[mime] = sanitise("".join(value) if isinstance(value, list) else value)
            if not data:
                data["text/plain"] = "(output removed by the report: scripts are not published)"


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
    from nbconvert.preprocessors import TagRemovePreprocessor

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
            return sanitise(MarkdownWithMath(renderer=renderer).render(source))

    exporter = ReportExporter(
        template_name="lab",
        extra_loaders=[DictLoader({"vsibf_page.html.j2": _PAGE_TEMPLATE})],
        template_file="vsibf_page.html.j2",
    )
    # Cells tagged hide-input (the teaching notebook's code) show their outputs only.
    exporter.register_preprocessor(
        TagRemovePreprocessor(remove_input_tags={"hide-input"}), enabled=True
    )
    return exporter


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
body { font-family: "DejaVu Sans", Arial, sans-serif; max-width: 1340px; margin: .8em auto;
       padding: 0 1.2em; color: #222; line-height: 1.4; font-size: 15px; }
h1 { font-size: 1.45em; margin: .2em 0 .3em; }
h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; margin-top: 1.6em; }
table { border-collapse: collapse; margin: .5em 0 1em; font-size: .86em; max-width: 100%; }
table.wide { font-size: .74em; }
th, td { border: 1px solid #ccc; padding: .2em .45em; text-align: left; vertical-align: top;
       overflow-wrap: break-word; }
table.wide th, table.wide td { overflow-wrap: anywhere; }
#ledger td:first-child, #ledger td.verdict, td.verdict { white-space: nowrap; }
#ledger td:nth-child(2) { min-width: 6em; }
th { background: #f2f2f2; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
figure { margin: 1em 0 2.2em; border-top: 1px solid #eee; padding-top: .6em; }
figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: .9em; color: #333; max-width: 1100px; }
figcaption .paper { background: #f4f6fb; border-left: 4px solid #5470c6; padding: .3em .7em; }
.meta { font-size: .86em; color: #555; }
code { background: #f6f6f6; padding: 0 .2em; }
.note { background: #fff8e1; border-left: 4px solid #f0c000; padding: .4em .9em; }
.provenance { margin: .2em 0 .5em; padding: .3em .8em; font-size: .9em; }
.provenance p { margin: .2em 0; }
#verdict .paragraph { margin: .5em 0; font-size: .93em; }
#verdict ol { margin: .4em 0; padding-left: 1.4em; font-size: .93em; }
#verdict li { margin: .25em 0; }
.tally { display: flex; gap: .6em; flex-wrap: wrap; align-items: center; margin: .3em 0; }
.chip, td.verdict { border-radius: .3em; padding: .1em .5em; font-weight: bold; }
.chip { display: inline-block; }
.v-reproduced { background: #d8f0d8; color: #14532d; }
.v-partly { background: #fdf0c4; color: #713f12; }
.v-not-reproduced { background: #f9d4d4; color: #7f1d1d; }
.v-undecided { background: #dbe4f3; color: #1e3a8a; }
.v-not-testable { background: #eeeeee; color: #333; }
.v-other { background: #e5e7eb; color: #111; }
.filters { display: flex; gap: 1.2em; align-items: center; font-size: .9em; }
table.table2 td, table.table2 th { text-align: center; }
table.table2 td:first-child, table.table2 th:first-child { text-align: left; }
"""
_NAV_CSS = """
nav.vsibf { font: 14px "DejaVu Sans", Arial, sans-serif; background: #f6f8fa;
       border-bottom: 1px solid #ddd; padding: .8em 1.2em; margin-bottom: 1em; }
nav.vsibf table { border-collapse: collapse; font-size: 12px; margin: .4em 0; }
nav.vsibf th, nav.vsibf td { border: 1px solid #ccc; padding: .15em .4em; text-align: left;
       overflow-wrap: anywhere; }
"""

#: Inline script of the index (no network): filter the ledger by section and verdict.
_LEDGER_JS = """
(function () {
  var sec = document.getElementById('ledger-section');
  var ver = document.getElementById('ledger-verdict');
  var count = document.getElementById('ledger-count');
  function apply() {
    var rows = document.querySelectorAll('#ledger tbody tr'), shown = 0;
    rows.forEach(function (r) {
      var ok = (!sec.value || r.dataset.sections.split('|').indexOf(sec.value) >= 0) &&
               (!ver.value || r.dataset.verdict === ver.value);
      r.hidden = !ok; if (ok) { shown += 1; }
    });
    count.textContent = shown + ' of ' + rows.length + ' claims shown';
  }
  sec.addEventListener('change', apply); ver.addEventListener('change', apply); apply();
})();
"""

_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def _esc(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _table(rows: list[list[str]], *, max_rows: int | None = None, cls: str = "") -> str:
    """An HTML table (first row the header) that wraps its cells instead of scrolling."""
    if not rows:
        return "<p><em>(empty table)</em></p>"
    head, body = rows[0], rows[1:]
    shown = body if max_rows is None else body[:max_rows]
    classes = " ".join(c for c in (cls, "wide" if len(head) > 9 else "") if c)
    out = [f'<table class="{classes}">' if classes else "<table>", "<thead><tr>"]
    out += [f"<th>{_esc(h)}</th>" for h in head]
    out.append("</tr></thead><tbody>")
    for r in shown:
        out.append(
            "<tr>"
            + "".join(
                f"<td class='num'>{_esc(c)}</td>" if _NUMBER.match(c) else f"<td>{_esc(c)}</td>"
                for c in r
            )
            + "</tr>"
        )
    out.append("</tbody></table>")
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
    sanitise_notebook(nb)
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


def _copy(src: Path, dest: Path) -> None:
    """Copy a confined, non-link file into the site (a link is never followed)."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dest, follow_symlinks=False)


def _exists(build: Path, rel: str) -> bool:
    """Whether ``build / rel`` exists (a link counts: it is refused later, not skipped)."""
    return os.path.lexists(build / rel)


# ----------------------------------------------------------------------------- the ledger


def _ledger(build: Path) -> tuple[list[str], list[dict[str, str]]] | None:
    """Header and rows of ``paper_tables/claims.csv`` (None if the run has none)."""
    path = confined(build, "paper_tables/claims.csv", what="claims ledger")
    if not path.is_file():
        return None
    rows = _read_csv(path)
    if not rows:
        return [], []
    head = rows[0]
    return head, [dict(zip(head, r)) for r in rows[1:]]


def _verdict_class(verdict: str) -> str:
    return (
        "v-" + re.sub(r"[^a-z]+", "-", verdict.lower()).strip("-")
        if verdict in VERDICTS
        else ("v-other")
    )


def _verdict_html(verdict: str, tag: str = "span") -> str:
    """A verdict as colour and text: the symbol is decoration, the words are the label."""
    sym = VERDICTS.get(verdict, "?")
    cls = "verdict " if tag == "td" else "chip "
    return (
        f"<{tag} class='{cls}{_verdict_class(verdict)}'><span aria-hidden='true'>{sym}</span> "
        f"{_esc(verdict)}</{tag}>"
    )


_EVIDENCE_FILE = re.compile(r"\b([A-Za-z0-9_]+\.(?:csv|md|tex|nc|png))\b")
_EVIDENCE_FIG = re.compile(r"\b(fig\d{2}[a-z]?)\b")


def _evidence_anchors(manifest: Sequence[NotebookEntry]) -> dict[str, str]:
    """File name (and ``figNN``) -> the index anchor of that output."""
    anchors: dict[str, str] = {}
    for e in manifest:
        for rel in e.outputs:
            name = Path(rel).name
            anchors.setdefault(name, _anchor(rel))
            m = re.match(r"(fig\d{2}[a-z]?)_", name)
            if m:
                anchors.setdefault(m.group(1), _anchor(rel))
    return anchors


def _linked_evidence(text: str, anchors: dict[str, str]) -> str:
    """Escaped evidence text with each named output linked to its place in the index."""

    def link(m: re.Match) -> str:
        a = anchors.get(m.group(1))
        return f"<a href='#{a}'>{m.group(1)}</a>" if a else m.group(1)

    escaped = _esc(text)
    escaped = _EVIDENCE_FILE.sub(link, escaped)
    return _EVIDENCE_FIG.sub(link, escaped)


def _sections_of(section: str) -> list[str]:
    """``"5.2.1, Table 2"`` -> ``["5.2.1", "Table 2"]``: the filter values of a ledger row."""
    return [t.strip() for t in re.split(r"[,;]", section) if t.strip()]


def _section_key(token: str) -> tuple:
    nums = re.findall(r"\d+", token)
    return (0 if re.match(r"^\d", token) else 1, [int(n) for n in nums], token)


def _ledger_html(ledger, anchors: dict[str, str], site: Path, build: Path) -> str:
    if ledger is None:
        return (
            "<p class='note'>No claims ledger in this run (<code>paper_tables/claims.csv</code> "
            "does not exist yet).</p>"
        )
    _copy(confined(build, "paper_tables/claims.csv"), site / "tables" / "claims.csv")
    head, rows = ledger
    link = "<p class='meta'><a href='tables/claims.csv'>claims.csv</a></p>"
    if "verdict" not in head or "claim" not in head:
        return _table([head, *[[r.get(h, "") for h in head] for r in rows]]) + link
    sections = sorted(
        {t for r in rows for t in _sections_of(r.get("section", ""))}, key=_section_key
    )
    verdicts = [v for v in VERDICTS if any(r["verdict"] == v for r in rows)]
    verdicts += sorted({r["verdict"] for r in rows} - set(verdicts))
    filters = (
        "<div class='filters'><label>Section or figure of the paper "
        "<select id='ledger-section'><option value=''>all</option>"
        + "".join(f"<option value='{_esc(t)}'>{_esc(t)}</option>" for t in sections)
        + "</select></label><label>Verdict <select id='ledger-verdict'>"
        "<option value=''>all</option>"
        + "".join(f"<option value='{_esc(v)}'>{_esc(v)}</option>" for v in verdicts)
        + "</select></label><span id='ledger-count' class='meta' aria-live='polite'></span>"
        "</div>"
    )
    cols = [
        ("claim_id", "claim"),
        ("section", "section"),
        ("claim", "what the paper says"),
        ("paper_value", "paper"),
        ("ours", "ours"),
        ("verdict", "verdict"),
        ("evidence", "evidence"),
    ]
    cols = [(k, label) for k, label in cols if k in head]
    out = [filters, "<table id='ledger'><thead><tr>"]
    out += [f"<th scope='col'>{_esc(label)}</th>" for _, label in cols]
    out.append("</tr></thead><tbody>")
    for r in rows:
        cid = r.get("claim_id", "")
        data = "|".join(_sections_of(r.get("section", "")))
        cells = []
        for k, _ in cols:
            v = r.get(k, "")
            if k == "verdict":
                cells.append(_verdict_html(v, "td"))
            elif k == "evidence":
                cells.append(f"<td>{_linked_evidence(v, anchors)}</td>")
            elif _NUMBER.match(v):
                cells.append(f"<td class='num'>{_esc(v)}</td>")
            else:
                cells.append(f"<td>{_esc(v)}</td>")
        rid = f" id='claim-{_esc(cid)}'" if cid else ""
        out.append(
            f"<tr{rid} data-sections='{_esc(data)}' data-verdict='{_esc(r['verdict'])}'>"
            + "".join(cells)
            + "</tr>"
        )
    out.append("</tbody></table>")
    return "".join(out) + link + f"<script>{_LEDGER_JS}</script>"


def _tally_html(rows: list[dict[str, str]]) -> str:
    counts = Counter(r.get("verdict", "") for r in rows)
    order = [v for v in VERDICTS if counts.get(v)] + sorted(set(counts) - set(VERDICTS))
    chips = "".join(
        f"<span class='chip {_verdict_class(v)}'><span aria-hidden='true'>"
        f"{VERDICTS.get(v, '?')}</span> {_esc(v)}: {counts[v]}</span>"
        for v in order
    )
    return (
        f"<div class='tally' role='status'><strong>{len(rows)} claims of the paper:</strong>"
        f"{chips}<a href='#claims'>the ledger</a></div>"
    )


def _readme_paragraph() -> str | None:
    """The README's one-paragraph verdict (``**In one paragraph.** ...``), as safe HTML."""
    import mistune

    readme = REPO_ROOT / "README.md"
    if readme.is_symlink() or not readme.is_file():
        return None
    text = readme.read_text(encoding="utf-8")
    m = re.search(r"^\*\*In one paragraph\.\*\*.*?(?=\n\s*\n|\Z)", text, re.S | re.M)
    if not m:
        return None
    return sanitise(mistune.html(m.group(0)))


def _verdict_html_block(build: Path, ledger, anchors: dict[str, str]) -> str:
    """The first screen: tally, one-paragraph verdict, three key findings."""
    rows = ledger[1] if ledger and "verdict" in ledger[0] else []
    if not rows:
        why = (
            "no claims ledger in this run"
            if ledger is None
            else "the claims ledger has no verdict column"
        )
        return (
            f"<section id='verdict'><p class='note'>No verdict to show: {why} (notebook "
            "13_claims_ledger writes <code>paper_tables/claims.csv</code>).</p></section>"
        )
    paragraph = _readme_paragraph() if build.resolve() == REPO_ROOT.resolve() else None
    if paragraph:
        source = "<p class='meta'>From README.md (the committed full run's verdict).</p>"
    else:
        counts = Counter(r["verdict"] for r in rows)
        parts = [f"{counts[v]} {v}" for v in VERDICTS if counts.get(v)]
        paragraph = (
            f"<p>Of the paper's {len(rows)} checked claims in this run's ledger, "
            f"{', '.join(parts)}. The findings below are the ones a reviewer must know; every "
            "claim, with its numbers and evidence, is in the ledger.</p>"
        )
        source = ""
    by_id = {r.get("claim_id"): r for r in rows}
    key = [by_id[c] for c in KEY_CLAIMS if c in by_id]
    for v in ("not reproduced", "partly", "reproduced"):
        if len(key) >= 3:
            break
        key += [r for r in rows if r["verdict"] == v and r not in key][: 3 - len(key)]
    items = []
    for r in key[:3]:
        cid = r.get("claim_id", "")
        paper = f"paper {_esc(r['paper_value'])}, " if r.get("paper_value") else ""
        items.append(
            f"<li>{_verdict_html(r['verdict'])} {_esc(r.get('claim', ''))}: {paper}"
            f"ours {_esc(r.get('ours', ''))}. <a href='#claim-{_esc(cid)}'>ledger {_esc(cid)}"
            f"</a>; evidence: {_linked_evidence(r.get('evidence', ''), anchors)}</li>"
        )
    return (
        f"<section id='verdict' aria-label='verdict'>{_tally_html(rows)}"
        f"<div class='paragraph'>{paragraph}</div>{source}"
        f"<h2 id='findings' style='margin-top:.6em'>Three findings to know</h2>"
        f"<ol class='findings'>{''.join(items)}</ol></section>"
    )


# ----------------------------------------------------------------------------- Table 2

_T2_ROWS = (
    ("RMS/PV in the whole area (nm)", "rms_whole_nm", "pv_whole_nm"),
    ("RMS/PV in the centre 240 x 240 mm (nm)", "rms_centre_nm", "pv_centre_nm"),
    ("RMS/PV in the margin (nm)", "rms_margin_nm", "pv_margin_nm"),
    ("Total time (min)", "total_time_min", None),
)


def _fmt(text: str, digits: int = 2) -> str:
    if not text:
        return "\u2013"
    try:
        return f"{float(text):.{digits}f}"
    except ValueError:
        return text


def table2_layout(rows: list[list[str]]) -> list[list[str]] | None:
    """Table 2 in the paper's layout from ``table2_vs_paper.csv`` rows (header first).

    Returns the body rows ``[label, case 1 ours, case 1 paper, case 2 ours, ...]`` (RMS/PV
    as ``"rms/pv"``, times in min), or None if the table lacks ``case, quantity, ours,
    paper``.
    """
    if not rows or not {"case", "quantity", "ours", "paper"} <= set(rows[0]):
        return None
    head = rows[0]
    recs = [dict(zip(head, r)) for r in rows[1:]]
    cases = list(dict.fromkeys(r["case"] for r in recs))
    val = {(r["case"], r["quantity"]): (r["ours"], r["paper"]) for r in recs}
    known = {q for _, a, b in _T2_ROWS for q in (a, b) if q}
    if not known & {q for _, q in val}:
        return None
    body = []
    for label, a, b in _T2_ROWS:
        row = [label]
        for c in cases:
            for i in (0, 1):
                first = val.get((c, a), ("", ""))[i]
                if b is None:
                    row.append(_fmt(first, 1))
                else:
                    second = val.get((c, b), ("", ""))[i]
                    row.append(f"{_fmt(first)}/{_fmt(second)}")
        body.append(row)
    return [["", *[f"{c} {w}" for c in cases for w in ("ours", "paper")]], *body]


def _table2_html(build: Path, found: dict[str, Executed]) -> str:
    path = confined(build, "paper_tables/table2_vs_paper.csv", what="table")
    if not path.is_file():
        return (
            "<p class='note'>No Table 2 comparison in this run "
            "(<code>paper_tables/table2_vs_paper.csv</code> is written by 07_figuring_2d).</p>"
        )
    rows = _read_csv(path)
    layout = table2_layout(rows)
    producer = next(
        (x for x in found.values() if "paper_tables/table2_vs_paper.csv" in x.entry.outputs), None
    )
    link = (
        f" &mdash; made by <a href='notebooks/{producer.entry.name}.html'>"
        f"{producer.entry.name}</a> ({producer.mode} run)"
        if producer
        else ""
    )
    if layout is None:
        return _table(rows) + f"<p class='meta'>table2_vs_paper{link}</p>"
    cases = list(dict.fromkeys(h.rsplit(" ", 1)[0] for h in layout[0][1:]))
    head1 = ["<tr><th rowspan='2' scope='col'>the paper's Table 2</th>"]
    for c in cases:
        p = PAPER_TABLE2.get(c)
        setup = (
            f"<br><span class='meta'>2n = {p['layers']}, W = {p['width_mm']:g} mm"
            f"{' (crossed)' if p.get('crossed') else ''}</span>"
            if p
            else ""
        )
        head1.append(f"<th colspan='2' scope='colgroup'>{_esc(c)}{setup}</th>")
    head1.append("</tr><tr>" + "<th>ours</th><th>paper</th>" * len(cases) + "</tr>")
    body = "".join(
        f"<tr><th scope='row'>{_esc(r[0])}</th>"
        + "".join(f"<td class='num'>{_esc(v)}</td>" for v in r[1:])
        + "</tr>"
        for r in layout[1:]
    )
    return (
        "<p>Cases as columns, as in the paper; each cell <em>ours</em> next to the "
        "<em>paper</em>'s (RMS/PV in nm; times in min), on the one surface notebook "
        "07_figuring_2d figures; the ledger's verdicts (C01-C21) use the ensemble of "
        "surfaces instead.</p>"
        f"<table class='table2'><thead>{''.join(head1)}</thead><tbody>{body}</tbody></table>"
        f"<p class='meta'>the full comparison with ratios: "
        f"<a href='#{_anchor('paper_tables/table2_vs_paper.csv')}'>table2_vs_paper</a>{link}</p>"
    )


# ----------------------------------------------------------------------------- figures


def _caption_numbers(cap: FigureCaption, build: Path, by_id: dict[str, dict[str, str]]) -> str:
    parts = []
    claims = [by_id[c] for c in cap.claims if c in by_id]
    if claims:
        rows = "".join(
            f"<tr><td><a href='#claim-{_esc(r.get('claim_id', ''))}'>"
            f"{_esc(r.get('claim_id', ''))}</a></td><td>{_esc(r.get('claim', ''))}</td>"
            f"<td class='num'>{_esc(r.get('paper_value', ''))}</td>"
            f"<td class='num'>{_esc(r.get('ours', ''))}</td>"
            f"{_verdict_html(r.get('verdict', ''), 'td')}"
            "</tr>"
            for r in claims
        )
        parts.append(
            "<p class='meta'>the ledger's verdicts (numbers as its evidence says):</p>"
            "<table class='claims'><thead><tr><th>claim</th><th>what the paper says</th>"
            f"<th>paper</th><th>ours</th><th>verdict</th></tr></thead><tbody>{rows}</tbody>"
            "</table>"
        )
    if cap.table:
        path = confined(build, cap.table, what="caption table")
        if path.is_file():
            rows = _read_csv(path)
            if rows:
                head = rows[0]
                keep = [i for i, h in enumerate(head) if not cap.columns or h in cap.columns]
                body = [
                    r
                    for r in rows[1:]
                    if all(dict(zip(head, r)).get(k) == v for k, v in cap.where.items())
                ]
                if body:
                    parts.append(
                        "<p class='meta'>this figure's run "
                        f"(<code>{_esc(Path(cap.table).name)}</code>):</p>"
                        + _table(
                            [[head[i] for i in keep], *[[r[i] for i in keep] for r in body]],
                            max_rows=12,
                        )
                    )
    return "".join(parts)


def _figure_html(rel: str, src_name: str, made_by: str, build: Path, by_id) -> str:
    stem = Path(rel).stem
    cap = caption_for(stem)
    which = f"the paper's fig. {cap.paper_figure}" if cap.paper_figure else "ours only"
    parts = [f"<p><strong>{_esc(stem)}</strong> ({which}). {_esc(cap.what)}</p>"]
    numbers = _caption_numbers(cap, build, by_id)
    if numbers:
        parts.append(
            "<div class='ours'><strong>Our numbers, the paper's beside them</strong>"
            f"{numbers}</div>"
        )
    if cap.paper_caption:
        paper_nums = (
            f"<br><strong>The paper's numbers:</strong> {_esc(cap.paper_numbers)}"
            if cap.paper_numbers
            else ""
        )
        parts.append(
            f"<p class='paper'><strong>The paper's caption (fig. {cap.paper_figure}):</strong> "
            f"{_esc(cap.paper_caption)}{paper_nums}</p>"
        )
    parts.append(f"<p class='meta'><code>{_esc(rel)}</code> &mdash; {made_by}</p>")
    return (
        f"<figure id='{_anchor(rel)}'><img src='figures/{_esc(src_name)}' alt='{_esc(stem)}: "
        f"{_esc(cap.what)}'><figcaption>{''.join(parts)}</figcaption></figure>"
    )


def _outputs_html(ex: Executed | None, e: NotebookEntry, build: Path, site: Path, nb, by_id) -> str:
    """Figures, tables and grids of one entry, copied into the site."""
    parts: list[str] = []
    page = f"notebooks/{e.name}.html"
    done: set[str] = set()
    for rel in e.outputs:
        if rel in done:
            continue
        stem = Path(rel).stem
        anchor = _cell_anchor(nb, stem) if nb is not None else ""
        made_by = (
            f'made by <a href="{page}{anchor}">{_esc(e.name)}</a>'
            if ex is not None
            else f"made by {_esc(e.name)} ({COMMITTED_LABEL})"
        )
        src = confined(build, rel, what="output")
        if not src.is_file():
            parts.append(f"<p id='{_anchor(rel)}' class='note'>{_esc(rel)}: missing</p>")
            done.add(rel)
            continue
        suffix = src.suffix.lower()
        if suffix in _IMAGE_SUFFIXES:
            _copy(src, site / "figures" / src.name)
            parts.append(_figure_html(rel, src.name, made_by, build, by_id))
            done.add(rel)
        elif suffix in _TABLE_SUFFIXES:
            siblings = [
                r for r in e.outputs if Path(r).stem == stem and Path(r).suffix in _TABLE_SUFFIXES
            ]
            links = []
            for r in siblings:
                sib = confined(build, r, what="output")
                if sib.is_file():
                    _copy(sib, site / "tables" / Path(r).name)
                    links.append(
                        f"<a href='tables/{_esc(Path(r).name)}'>{_esc(Path(r).suffix[1:])}</a>"
                    )
            csv_rel = next((r for r in siblings if r.endswith(".csv")), None)
            csv_path = confined(build, csv_rel, what="output") if csv_rel else None
            table = (
                _table(_read_csv(csv_path), max_rows=MAX_TABLE_ROWS)
                if csv_path is not None and csv_path.is_file()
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
            _copy(src, site / "files" / src.name)
            parts.append(
                f"<p id='{_anchor(rel)}'><a href='files/{_esc(src.name)}'>{_esc(rel)}</a> "
                f"&mdash; {made_by}</p>"
            )
            done.add(rel)
    return "".join(parts)


# ----------------------------------------------------------------------------- building the site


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
        (``--quick``), by the date of their run logs.  With no executed notebook there,
        the report shows the committed outputs of that root (labelled so).
    out : path, optional
        Report folder; default ``build/report/`` in the repository.  It must be new,
        empty or made by the report (:data:`MARKER`), and must not be or hold an input.

    Raises
    ------
    ReportError
        Nothing to report, a refused path (outside the root, a symbolic link), a refused
        ``--out``, an unreadable file, or a page that would load a remote resource.
    """
    build = Path(build).resolve() if build is not None else last_run_root()
    site = Path(os.path.abspath(out)) if out is not None else REPORT_OUT
    if not build.is_dir():
        raise ReportError(f"--build {build}: not a folder")
    found_list = find_executed(build, manifest)
    if not found_list and not any(_exists(build, o) for e in manifest for o in e.outputs):
        raise ReportError(
            f"no executed notebooks under {build / 'build' / 'notebooks'} and no committed "
            f"outputs (figures/, paper_tables/) under {build}: run "
            "`make reproduce` (or python -m vsibf reproduce) first"
        )
    found = {x.entry.name: x for x in found_list}
    check_out(
        site,
        roots=[build, REPO_ROOT],
        folders=[build / "figures", build / "paper_tables", build / reproduce.EXECUTED_DIR],
    )
    try:
        site.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{site.name}.tmp", dir=site.parent))
    except OSError as exc:
        raise ReportError(f"--out {site}: cannot create it: {exc.strerror}") from None
    try:
        _build_into(tmp, build, manifest, found)
        (tmp / MARKER).write_text(
            "Made by python -m vsibf report; the next build replaces this folder.\n",
            encoding="utf-8",
        )
        problems = check_site(tmp)
        if problems:
            raise ReportError(f"the report has {len(problems)} problem(s): {problems[:5]}")
        _swap(tmp, site)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return site


def _swap(tmp: Path, site: Path) -> None:
    """Put the new folder in place; the old one (made by the report) is removed after."""
    if site.exists():
        if any(site.iterdir()) and not made_by_report(site):  # changed since check_out
            raise ReportError(f"--out {site}: not empty and not made by the report; refused")
        old = Path(tempfile.mkdtemp(prefix=f".{site.name}.old", dir=site.parent))
        os.replace(site, old)
        os.replace(tmp, site)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, site)


def _where(build: Path) -> str:
    """The run's root as the page names it (never an absolute path)."""
    if build.resolve() == REPO_ROOT.resolve():
        return "the repository"
    if build.resolve().is_relative_to(REPO_ROOT.resolve()):
        return build.resolve().relative_to(REPO_ROOT.resolve()).as_posix() + "/"
    return build.name + "/"


def _provenance_html(build: Path, manifest, found: dict[str, Executed]) -> str:
    platform_path = confined(build, "paper_tables/PLATFORM.md", what="platform file")
    platform = ""
    if platform_path.is_file():
        import mistune

        md = platform_path.read_text(encoding="utf-8", errors="replace")
        platform = (
            "<details open><summary>the platform they came from "
            "(<code>paper_tables/PLATFORM.md</code>)</summary>"
            f"{sanitise(mistune.html(md))}</details>"
        )
    if not found:
        minutes = sum(e.est_minutes for e in manifest)
        return (
            "<div class='note provenance' id='provenance'><p><strong>Committed outputs, not "
            f"re-run on this machine.</strong> The figures and tables of {_where(build)} "
            "(<code>figures/</code>, <code>paper_tables/</code>) as committed; no notebook ran "
            f"here. <code>make reproduce</code> regenerates them (about {minutes:.0f} min), "
            f"then <code>make report</code> shows that run.</p>{platform}</div>"
        )
    modes = sorted({x.mode for x in found.values()})
    missing = [e.name for e in manifest if e.name not in found]
    rest = (
        f" The other {len(missing)} are shown from their committed outputs ({COMMITTED_LABEL})."
        if missing
        else ""
    )
    quick = (
        " These are <strong>quick</strong> runs (small parameters for the tests): the numbers "
        "are not the paper's."
        if "quick" in modes
        else ""
    )
    cls = "note provenance" if quick or missing else "provenance meta"
    return (
        f"<div class='{cls}' id='provenance'><p>From the executed notebooks of the run in "
        f"{_esc(_where(build))}: {len(found)} of {len(manifest)} notebooks "
        f"({' and '.join(modes)} run).{rest}{quick}</p>{platform}</div>"
    )


def _build_into(
    site: Path, build: Path, manifest: Sequence[NotebookEntry], found: dict[str, Executed]
) -> None:
    exporter = _exporter() if found else None
    css_files: dict[str, str] = {}
    sections: list[str] = []
    toc: list[str] = []
    ledger = _ledger(build)
    by_id = {r.get("claim_id", ""): r for r in ledger[1]} if ledger else {}
    anchors = _evidence_anchors(manifest)
    for e in manifest:
        ex = found.get(e.name)
        nb = None
        if ex is not None:
            page, nb = _notebook_page(exporter, ex, css_files)
            _write(site / "notebooks" / f"{e.name}.html", page)
        toc.append(
            f"<li><a href='#{_esc(e.name)}'>{_esc(e.name)}</a>: {_esc(e.description)}"
            f"{'' if ex else f' <em>({COMMITTED_LABEL})</em>'}</li>"
        )
        head = (
            f"<p class='meta'>executed notebook: <a href='notebooks/{_esc(e.name)}.html'>"
            f"{_esc(e.name)}</a> ({ex.mode} run)</p><details><summary>parameters it ran "
            f"with</summary>{_params_table(ex)}</details>"
            if ex
            else f"<p class='meta'>{COMMITTED_LABEL}; source <code>notebooks/{_esc(e.name)}.py"
            "</code> (the defaults of its parameters cell).</p>"
        )
        sections.append(
            f"<section id='{_esc(e.name)}'><h2>{_esc(e.name)}: {_esc(e.description)}</h2>"
            f"{head}{_outputs_html(ex, e, build, site, nb, by_id)}</section>"
        )
    for name, css in css_files.items():
        _write(site / "_static" / name, css)
    index = (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        "<title>vsibf: variable-spot ion beam figuring, the compendium's results</title>"
        f"<style>{_INDEX_CSS}</style></head><body>"
        "<h1>Variable-spot ion beam figuring (Wu, Qiu, Fu): does the paper hold?</h1>"
        f"{_provenance_html(build, manifest, found)}"
        f"{_verdict_html_block(build, ledger, anchors)}"
        "<h2 id='claims'>Claims ledger</h2>"
        f"{_ledger_html(ledger, anchors, site, build)}"
        "<section id='table2-section'><h2 id='table2'>Table 2: ours next to the paper's</h2>"
        f"{_table2_html(build, found)}</section>"
        f"<h2 id='contents'>Notebooks, their figures and tables</h2><ul>{''.join(toc)}</ul>"
        f"{''.join(sections)}</body></html>\n"
    )
    _write(site / "index.html", index)


def iter_pages(site: Path) -> Iterable[Path]:
    """The HTML pages of a built report (index first)."""
    yield site / "index.html"
    yield from sorted((site / "notebooks").glob("*.html"))
