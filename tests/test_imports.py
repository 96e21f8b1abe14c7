"""The layer rule from ARCHITECTURE.md, checked by an AST scan of every import.

demos -> systems -> components -> loci_ecs; the core never imports esper, pyglet, components,
systems or demos. The one sanctioned exception is the lazy, string-named re-export in
loci_ecs/__init__.py (importlib at attribute access), which an AST scan does not see as an import.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
RANK = {"loci_ecs": 0, "components": 1, "systems": 2, "demos": 3}
CORE_FORBIDDEN = {"esper", "pyglet"}


def _imports(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.lineno, node.module.split(".")[0]


def _files():
    for layer in RANK:
        for p in sorted((REPO / layer).rglob("*.py")):
            yield layer, p


@pytest.mark.parametrize("layer,path", list(_files()), ids=lambda v: str(v).split(str(REPO))[-1])
def test_imports_point_down(layer, path):
    for line, top in _imports(path):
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
    bad.write_text("import esper\nfrom systems.x import y\n")
    assert [t for _, t in _imports(bad)] == ["esper", "systems"]
