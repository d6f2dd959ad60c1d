"""The layer map of docs/architecture.md, checked on the source: which way the imports go.

Layers, lowest first (a module may import from its own layer's package and from lower
layers; a module-level import never points to the same layer's other packages, so there are
no import circles between packages; function-level imports may reach across one layer, as
``evaluation -> envs`` does for ``evaluate(task_id)``):

0. ``keys``, ``_compat``, ``_deprecated``: key names, the private TorchRL/tensordict API and
   the old import paths of moved names;
1. ``geometry``, ``risk``: pure torch mathematics (no TorchRL, no tensordict);
2. ``transforms``, ``modules``, ``objectives``: the TorchRL components; ``exact``: finite MDPs
   and their exact solvers (pure torch, no TorchRL), the lattice models of the tasks among them:
   they read the tasks' layouts from ``geometry`` (``geometry.terrain``), never an env;
3. ``envs``, ``evaluation``: tasks and their measurement;
4. ``recipes``, ``plots``: training graphs and figures;
5. ``cli``, ``cost_demo``: entry points (they may import each other; ``make demo`` is
   ``firl demo``, whose recipe is ``recipes.demo``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import firl_torchrl

ROOT = Path(firl_torchrl.__file__).parent
LAYERS = {
    "keys": 0,
    "_compat": 0,
    "_deprecated": 0,
    "geometry": 1,
    "risk": 1,
    "exact": 2,
    "transforms": 2,
    "modules": 2,
    "objectives": 2,
    "envs": 3,
    "evaluation": 3,
    "recipes": 4,
    "plots": 4,
    "cli": 5,
    "cost_demo": 5,
}


def _unit(module: str) -> str:
    """``firl_torchrl.recipes.graph`` -> ``recipes``; entry points keep their dotted name."""
    parts = module.split(".")[1:]
    if ".".join(parts[:2]) in LAYERS:
        return ".".join(parts[:2])
    return parts[0] if parts else ""


def _imports(path: Path):
    """(module-level?, imported firl_torchrl unit) for every import in ``path``."""
    tree = ast.parse(path.read_text())
    top = {id(node) for node in tree.body}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module] if node.module != "firl_torchrl" else None
            names = names or [f"firl_torchrl.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            if name.startswith("firl_torchrl."):
                yield id(node) in top, _unit(name)


SOURCES = sorted(p for p in ROOT.rglob("*.py") if p.name != "__init__.py" or p.parent != ROOT)


def _own_unit(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    return _unit("firl_torchrl." + ".".join(rel.parts))


def test_every_package_has_a_layer():
    units = {_own_unit(p) for p in SOURCES}
    assert units <= set(LAYERS), sorted(units - set(LAYERS))


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_point_down_the_layers(path):
    own = _own_unit(path)
    bad = []
    for module_level, unit in _imports(path):
        if unit == own or unit not in LAYERS:
            continue
        lower = LAYERS[unit] < LAYERS[own]
        same = LAYERS[unit] == LAYERS[own]
        entry = LAYERS[own] == max(LAYERS.values())  # entry points may call each other
        if not (lower or (same and (entry or not module_level))):
            kind = "module-level" if module_level else "function-level"
            bad.append(f"{kind} import of {unit} (layer {LAYERS[unit]})")
    assert not bad, f"{path.relative_to(ROOT)} (layer {LAYERS[own]}, {own}): {bad}"


@pytest.mark.parametrize("package", ["geometry", "risk", "exact"])
def test_pure_math_imports_no_torchrl(package):
    for path in (ROOT / package).rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            mods = (
                [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else []
            )
            for mod in mods:
                assert not mod.startswith(("torchrl", "tensordict")), (path, mod)


@pytest.mark.parametrize("package", ["geometry", "risk", "exact"])
def test_the_ground_truth_never_imports_an_env(package):
    """No import of ``envs`` below it, at any level (a function-level one included): the lattice
    models read the task layouts (``geometry.terrain``), the env simulates the same objects."""
    for path in sorted((ROOT / package).rglob("*.py")):
        units = {unit for _, unit in _imports(path)}
        assert not units & {"envs", "evaluation", "recipes", "cli"}, (path.name, sorted(units))
