"""Every name a parameters cell assigns is a parameter papermill sees (and `-p` takes)."""

import ast
import json
import warnings
from pathlib import Path

import papermill
import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_papermill_sees_every_parameter(path):
    nb = json.loads(path.read_text())
    cells = [c for c in nb["cells"] if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert len(cells) == 1, f"{path.name}: one parameters cell"
    tree = ast.parse("".join(cells[0]["source"]))
    names = {t.id for node in tree.body if isinstance(node, ast.Assign) for t in node.targets
             if isinstance(t, ast.Name)}  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seen = set(papermill.inspect_notebook(str(path)))
    # a value papermill cannot parse (e.g. "emulator://?seed=1") drops the parameter silently
    assert names == seen, f"{path.name}: not seen by papermill: {sorted(names - seen)}"
