"""The package's shape: imports follow the data flow, no private names cross modules.

The layers (``vsibf/__init__.py`` and CONTRIBUTING.md say the same):
core <- maps <- programming <- prediction <- pipeline <- judge; ``line`` needs only core;
``conventional`` core and maps; ``hardware`` only core; nothing imports ``figures`` or
``compendium`` except those two themselves (and the package's ``__main__``).
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "vsibf"

#: Which subpackages each subpackage may import (besides itself).
ALLOWED: dict[str, set[str]] = {
    "core": set(),
    "maps": {"core"},
    "programming": {"core", "maps"},
    "line": {"core"},
    "prediction": {"core", "maps", "programming"},
    "conventional": {"core", "maps"},
    "pipeline": {"core", "maps", "programming", "line", "prediction"},
    "judge": {"core", "maps", "programming", "line", "prediction", "pipeline", "conventional"},
    # a lab job is compiled from a finished plan (vsibf.hardware.job)
    "hardware": {"core", "maps", "programming", "line", "prediction", "pipeline"},
    "figures": {
        "core",
        "maps",
        "programming",
        "line",
        "prediction",
        "conventional",
        "pipeline",
        "judge",
        "hardware",
    },
    "compendium": {"core", "figures"},
}
SUBPACKAGES = sorted(ALLOWED)


def _modules() -> list[Path]:
    return sorted(p for p in PKG.rglob("*.py") if "__pycache__" not in p.parts)


def _subpackage(path: Path) -> str | None:
    rel = path.relative_to(PKG)
    return rel.parts[0] if len(rel.parts) > 1 else None


def _imports(path: Path):
    """Yield ``(node, absolute module, names, inside_function)`` for every vsibf import."""
    tree = ast.parse(path.read_text())
    rel = path.relative_to(PKG.parent).with_suffix("")
    pkg = list(rel.parts[:-1])

    def visit(node, in_fn):
        for child in ast.iter_child_nodes(node):
            fn = in_fn or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if isinstance(child, ast.ImportFrom):
                if child.level:
                    base = pkg[: len(pkg) - (child.level - 1)]
                    mod = ".".join(base + ([child.module] if child.module else []))
                else:
                    mod = child.module or ""
                if mod == "vsibf" or mod.startswith("vsibf."):
                    yield child, mod, [a.name for a in child.names], fn
            elif isinstance(child, ast.Import):
                for a in child.names:
                    if a.name.startswith("vsibf"):
                        yield child, a.name, [], fn
            yield from visit(child, fn)

    yield from visit(tree, False)


def _target_subpackage(mod: str, names: list[str]) -> set[str]:
    parts = mod.split(".")
    if len(parts) >= 2:
        return {parts[1]}
    # ``from vsibf import core`` style
    return {n for n in names if n in ALLOWED}


def test_every_subpackage_is_known():
    found = {p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert found == set(SUBPACKAGES)


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PKG)))
def test_imports_follow_the_data_flow(path):
    own = _subpackage(path)
    bad = []
    for node, mod, names, _ in _imports(path):
        for target in _target_subpackage(mod, names):
            if own is None:
                ok = path.name in ("__init__.py", "__main__.py") and target == "compendium"
            else:
                ok = target == own or target in ALLOWED[own]
            if not ok:
                bad.append(f"line {node.lineno}: {mod} ({own or 'vsibf'} -> {target})")
    assert not bad, "imports against the data flow:\n" + "\n".join(bad)


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PKG)))
def test_no_private_name_crosses_modules(path):
    bad = []
    for node, mod, names, _ in _imports(path):
        last = mod.rsplit(".", 1)[-1]
        if last.startswith("_") and last not in ("__init__",):
            # a private module of the same subpackage (e.g. figures._style) is fine
            if _subpackage(path) != _target_subpackage(mod, names).pop():
                bad.append(f"line {node.lineno}: private module {mod}")
        for n in names:
            if n.startswith("_") and not n.startswith("__"):
                # a private module of one's own subpackage (``from . import _checks``) is fine
                sub_module = PKG.parent / (mod.replace(".", "/") + f"/{n}.py")
                if sub_module.exists() and _subpackage(sub_module) == _subpackage(path):
                    continue
                bad.append(f"line {node.lineno}: private name {n} from {mod}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PKG)))
def test_no_import_inside_a_function(path):
    """An import inside a function only hides a circle; the layers make them unneeded."""
    bad = [f"line {node.lineno}: {mod}" for node, mod, _, in_fn in _imports(path) if in_fn]
    assert not bad, "imports inside functions:\n" + "\n".join(bad)


@pytest.mark.parametrize("sub", SUBPACKAGES)
def test_each_subpackage_has_a_small_public_api(sub):
    mod = importlib.import_module(f"vsibf.{sub}")
    names = getattr(mod, "__all__", None)
    assert names is not None, f"vsibf.{sub} has no __all__"
    assert len(names) == len(set(names))
    for n in names:
        assert hasattr(mod, n), f"vsibf.{sub}.__all__ names {n}, which it lacks"
    assert len(names) <= 60, f"vsibf.{sub} exports {len(names)} names"


def test_notebooks_import_from_subpackages_only():
    """Notebooks use the subpackages' public API (``from vsibf.maps import ...``)."""
    bad = []
    for nb in sorted((PKG.parent / "notebooks").glob("*.py")):
        for node in ast.walk(ast.parse(nb.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("vsibf."):
                parts = node.module.split(".")
                if len(parts) > 2 and parts[1] not in ("figures", "hardware"):
                    bad.append(f"{nb.name}:{node.lineno}: {node.module}")
    assert not bad, "\n".join(bad)


#: Defaults that live once: a public signature with one of these parameters takes the
#: named constant (or None), never a retyped number (``None`` = the caller's or the case's).
_ONE_DEFAULT = {
    "margin_mm": ("vsibf.programming.scan", "DEFAULT_MARGIN_MM"),
    "regularization": ("vsibf.programming.scan", "DEFAULT_REGULARIZATION"),
}


def _public_callables():
    import inspect
    import pkgutil

    import vsibf

    for m in pkgutil.walk_packages(vsibf.__path__, "vsibf."):
        if m.name.endswith("__main__"):
            continue
        mod = importlib.import_module(m.name)
        for name, obj in vars(mod).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != m.name:
                continue
            if inspect.isfunction(obj) or inspect.isclass(obj):
                yield f"{m.name}.{name}", obj


def test_shared_defaults_are_the_named_constants_not_retyped():
    import inspect

    bad, seen = [], 0
    for qual, obj in _public_callables():
        try:
            params = inspect.signature(obj).parameters
        except (TypeError, ValueError):
            continue
        for pname, (mod, const) in _ONE_DEFAULT.items():
            p = params.get(pname)
            if p is None or p.default is inspect.Parameter.empty or p.default is None:
                continue
            seen += 1
            if p.default is not getattr(importlib.import_module(mod), const):
                bad.append(f"{qual}({pname}={p.default!r}): use {mod}.{const}")
    assert seen >= 8, f"only {seen} signatures checked: the scan found too little"
    assert not bad, "\n".join(bad)


def test_notebook_09_leaves_the_traverse_defaults_to_traverse_config():
    """A parameter named like a `TraverseConfig` field holds None (the config's default).

    Otherwise the notebook retypes the default and a change in the config would not reach
    `make reproduce`.
    """
    import dataclasses
    import json

    from vsibf.hardware.calibration import TraverseConfig

    path = PKG.parent / "notebooks" / "09_hardware_calibration.ipynb"
    cell = next(
        c
        for c in json.loads(path.read_text())["cells"]
        if "parameters" in c.get("metadata", {}).get("tags", [])
    )
    values = {
        t.id: ast.literal_eval(node.value)
        for node in ast.parse("".join(cell["source"])).body
        if isinstance(node, ast.Assign)
        for t in node.targets
        if isinstance(t, ast.Name)
    }
    defaulted = {
        f.name for f in dataclasses.fields(TraverseConfig) if f.default is not dataclasses.MISSING
    }
    shared = sorted(defaulted & set(values))
    assert len(shared) >= 5, f"only {shared} shared with TraverseConfig: the scan found too little"
    retyped = {n: values[n] for n in shared if values[n] is not None}
    assert not retyped, f"notebook 09 retypes TraverseConfig defaults: {retyped}"
