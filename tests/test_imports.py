"""The layer rule from ARCHITECTURE.md, checked by an AST scan of every import.

Within the one namespace: loci_ecs.demos -> loci_ecs.systems -> loci_ecs.components -> the core
(every other loci_ecs module); the core never imports esper, pyglet, components, systems or
demos, and nothing imports the old top-level names. The one sanctioned exception is the lazy, string-named re-export in
loci_ecs/__init__.py (importlib at attribute access), which an AST scan does not see as an import.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
RANK = {"loci_ecs": 0, "components": 1, "systems": 2, "demos": 3}  # repo folder -> layer
CORE_FORBIDDEN = {"esper", "pyglet"}
OLD_TOP_LEVEL = {"components", "systems", "demos"}


def _layer_of(module: str) -> str:
    """The layer a module name belongs to: ``loci_ecs.systems.x`` -> "systems", ``loci_ecs.io`` -> "loci_ecs"."""
    parts = module.split(".")
    if parts[0] == "loci_ecs" and len(parts) > 1 and parts[1] in OLD_TOP_LEVEL:
        return parts[1]
    return parts[0]


def _imports(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.lineno, node.module


def _files():
    for layer in RANK:
        for p in sorted((REPO / layer).rglob("*.py")):
            yield layer, p


@pytest.mark.parametrize("layer,path", list(_files()), ids=lambda v: str(v).split(str(REPO))[-1])
def test_imports_point_down(layer, path):
    for line, module in _imports(path):
        assert module.split(".")[0] not in OLD_TOP_LEVEL, f"{path}:{line}: imports top-level {module!r}; use loci_ecs.{module}"
        top = _layer_of(module)
        if top in RANK:
            assert RANK[top] <= RANK[layer], f"{path}:{line}: layer {layer!r} imports higher layer {top!r}"
        # The renderer's GL code may live in loci_ecs.render, which only systems import.
        if layer == "loci_ecs" and top in CORE_FORBIDDEN and "render" not in path.relative_to(REPO).parts:
            pytest.fail(f"{path}:{line}: the core imports {top!r}")


def _full_modules(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.lineno, node.module


def test_only_systems_import_the_render_package():
    for layer, p in _files():
        if layer == "systems" or "render" in p.relative_to(REPO).parts:
            continue
        for line, mod in _full_modules(p):
            assert not mod.startswith("loci_ecs.render"), f"{p}:{line}: only systems/ may import loci_ecs.render"


def test_scan_sees_a_violation(tmp_path):
    bad = tmp_path / "m.py"
    bad.write_text("import esper\nfrom loci_ecs.systems.x import y\nimport loci_ecs.io\n")
    assert [_layer_of(m) for _, m in _imports(bad)] == ["esper", "systems", "loci_ecs"]
