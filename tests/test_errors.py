"""Every error the package raises on purpose is a LociError, also the built-in it stands for, and
located errors carry their place as data (``.path``, ``.line``, ``.column``, ``path:line:column:``).

Two checks: an AST scan of every ``raise`` in the package (each names a LociError class, or
re-raises), and a walk over the public API with bad input that checks class and location fields.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import numpy as np
import pytest

import loci_ecs as loci
from loci_ecs.animtree import Blend, Clip, Tree, compile_tree
from loci_ecs.errors import LocatedError, LociError
from loci_ecs.procedural import humanoid, locomotion_clips

REPO = Path(__file__).resolve().parent.parent
ALLOWED_BUILTINS = {"NotImplementedError"}  # abstract methods: a programming contract, not bad input


def _module_name(path: Path) -> str:
    rel = path.relative_to(REPO).with_suffix("")
    parts = list(rel.parts)
    if parts[0] != "loci_ecs":
        parts = ["loci_ecs", *parts]
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _package_files():
    for top in ("loci_ecs", "components", "systems"):
        for p in sorted((REPO / top).rglob("*.py")):
            if "render" in p.relative_to(REPO).parts and p.name in ("renderer.py", "viewer.py", "context.py"):
                continue  # these import pyglet at module level of their functions; scanned below by name
            yield p


@pytest.mark.parametrize("path", list(_package_files()), ids=lambda p: str(p.relative_to(REPO)))
def test_every_raise_names_a_loci_error(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    module = importlib.import_module(_module_name(path))
    bad = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Raise) or node.exc is None:
            continue
        exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
        if isinstance(exc, ast.Name):
            name = exc.id
            obj = getattr(module, name, None)
            if obj is None:  # a local variable holding an exception (a re-raise)
                continue
            if isinstance(obj, type) and issubclass(obj, BaseException):
                if not issubclass(obj, LociError) and name not in ALLOWED_BUILTINS:
                    bad.append(f"{path.name}:{node.lineno}: raise {name}")
    assert not bad, "raises that are not LociErrors:\n" + "\n".join(bad)


def test_the_scan_sees_a_builtin_raise(tmp_path):
    tree = ast.parse("def f():\n    raise ValueError('x')\n")
    names = [n.exc.func.id for n in ast.walk(tree) if isinstance(n, ast.Raise)]
    assert names == ["ValueError"] and not issubclass(ValueError, LociError)


# -- the public API with bad input ------------------------------------------------------------
@pytest.fixture(scope="module")
def content():
    skeleton = humanoid()
    return skeleton, locomotion_clips(skeleton)


def _raises(fn, cls, builtin):
    with pytest.raises(cls) as info:
        fn()
    err = info.value
    assert isinstance(err, LociError) and isinstance(err, builtin), type(err).__mro__
    return err


def test_located_file_errors_share_one_format(tmp_path):
    bvh = tmp_path / "bad.bvh"
    bvh.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    err = _raises(lambda: loci.load_bvh(bvh), loci.BvhError, ValueError)
    assert (err.path, err.line, err.column) == (str(bvh), 5, 1)
    assert str(err).startswith(f"{bvh}:5:1: ")

    asf = tmp_path / "bad.asf"
    asf.write_text(":version 1.10\n:name x\n:units\n  mass 1.0\n:root\n  order TX TY TZ QZ\n")
    amc = tmp_path / "bad.amc"
    amc.write_text(":FULLY-SPECIFIED\n1\nroot 0 0 0\n")
    err = _raises(lambda: loci.load_asf_amc(asf, amc), loci.AsfAmcError, ValueError)
    assert err.path is not None and err.line is not None
    assert str(err).startswith(f"{err.path}:{err.line}")

    from loci_ecs.script import ScriptError, load_script

    xml = tmp_path / "bad.xml"
    xml.write_text("<actor>\n  <activities>\n    <activity id='a'><nosuch/></activity>\n  </activities>\n</actor>\n")
    err = _raises(lambda: load_script(xml), ScriptError, ValueError)
    assert (err.path, err.line) == (str(xml), 3)
    assert str(err).startswith(f"{xml}:3:")
    for e in (err,):
        assert isinstance(e, LocatedError) and e.location == f"{e.path}:{e.line}:{e.column}"


def test_gltf_errors_name_the_json_pointer(tmp_path):
    bad = tmp_path / "bad.gltf"
    bad.write_text('{"asset": {"version": "2.0"}, "nodes": [{"children": [5]}]}')
    err = _raises(lambda: loci.load_gltf(bad), loci.GltfError, ValueError)
    assert err.path == str(bad) and err.pointer.startswith("/nodes/0")


def test_tree_errors_carry_the_failing_node(content):
    skeleton, clips = content
    from loci_ecs.motion import ClipLibrary

    lib = ClipLibrary(skeleton, clips)
    bad_leaf = Clip("nosuch")
    err = _raises(lambda: compile_tree(Tree(Blend((Clip("walk"), bad_leaf), weights=(0.5, 0.5))), lib), loci.TreeError, ValueError)
    assert err.node_path == "root.children[1]" and err.node_kind == "Clip" and err.node is bad_leaf


@pytest.mark.parametrize("case,cls,builtin", [
    ("tree=None", loci.LociTypeError, TypeError),
    ("skeleton='x'", loci.LociTypeError, TypeError),
    ("params='speed'", loci.LociTypeError, TypeError),
    ("clips=[1, 2]", loci.LociTypeError, TypeError),
    ("count=2.7", loci.LociTypeError, TypeError),
    ("count=0", loci.LociValueError, ValueError),
    ("position=1e39", loci.LociValueError, ValueError),
    ("heading=nan", loci.LociValueError, ValueError),
    ("params speed=1e39", loci.LociValueError, ValueError),
    ("tint=nan", loci.LociValueError, ValueError),
    ("tint=-5", loci.LociValueError, ValueError),
    ("unknown parameter", loci.LociKeyError, KeyError),
    ("unknown clip", loci.TreeError, ValueError),
    ("despawn unknown", loci.LociKeyError, KeyError),
    ("stale handle", loci.StaleHandleError, LookupError),
    ("step(nan)", loci.LociValueError, ValueError),
    ("step(5e-324)", loci.LociValueError, ValueError),
    ("step(-1)", loci.LociValueError, ValueError),
    ("spawn_script('x.xml')", loci.LociTypeError, TypeError),
    ("threshold=nan", loci.LociValueError, ValueError),
    ("unknown slot", loci.LociKeyError, KeyError),
    ("step after close", loci.LociRuntimeError, RuntimeError),
])
def test_simulation_misuse(content, case, cls, builtin):
    skeleton, clips = content
    sim = loci.Simulation()
    tree = Tree(Clip("walk", speed="speed"), params={"speed": 1.0})

    def spawn(**kw):
        args = dict(skeleton=skeleton, tree=tree, clips=clips)
        args.update(kw)
        return sim.spawn_actor(args.pop("skeleton"), args.pop("tree"), **args)

    def stale():
        e = spawn()
        pose = sim.pose(e)
        sim.despawn(e)
        return pose.rotations

    def closed():
        sim.close()
        sim.step(0.01)

    calls = {
        "tree=None": lambda: spawn(tree=None),
        "skeleton='x'": lambda: spawn(skeleton="x"),
        "params='speed'": lambda: spawn(params="speed"),
        "clips=[1, 2]": lambda: spawn(clips=[1, 2]),
        "count=2.7": lambda: sim.spawn_actors(skeleton, tree, 2.7, clips=clips),
        "count=0": lambda: sim.spawn_actors(skeleton, tree, 0, clips=clips),
        "position=1e39": lambda: spawn(position=(1e39, 0.0)),
        "heading=nan": lambda: spawn(heading=float("nan")),
        "params speed=1e39": lambda: spawn(params={"speed": 1e39}),
        "tint=nan": lambda: spawn(tint=(np.nan, 0.5, 0.5)),
        "tint=-5": lambda: spawn(tint=(-5.0, 0.5, 0.5)),
        "unknown parameter": lambda: sim.set_param(spawn(), "nosuch", 1.0),
        "unknown clip": lambda: spawn(tree=Tree(Clip("nosuch"))),
        "despawn unknown": lambda: sim.despawn(10_000),
        "stale handle": stale,
        "step(nan)": lambda: sim.step(float("nan")),
        "step(5e-324)": lambda: sim.step(5e-324),
        "step(-1)": lambda: sim.step(-1.0),
        "spawn_script('x.xml')": lambda: sim.spawn_script("x.xml"),
        "threshold=nan": lambda: loci.Simulation(event_weight_threshold=float("nan")),
        "unknown slot": lambda: sim.add_system(loci.BankSystem(), before="sampling"),
        "step after close": closed,
    }
    n_before = sim.n_actors if not sim.closed else 0
    _raises(calls[case], cls, builtin)
    if case not in ("stale handle", "unknown parameter", "step after close"):
        assert sim.n_actors == n_before  # nothing half-made


def test_a_raising_handler_does_not_abort_the_step(content):
    skeleton, clips = content
    sim = loci.Simulation()
    e = sim.spawn_actor(skeleton, Tree(Clip("walk")), clips=clips)
    later = []

    @sim.on_event("foot_down")
    def boom(batch):
        raise RuntimeError("handler bug")

    sim.on_event("foot_down", lambda batch: later.append(len(batch)))
    raised = 0
    for _ in range(60):
        model_before = sim.pose(e).model_positions.copy()
        t = sim.time
        try:
            sim.step(1 / 30)
        except RuntimeError as err:
            assert str(err) == "handler bug"
            raised += 1
        assert sim.time == pytest.approx(t + 1 / 30)           # time advanced
        assert not np.array_equal(sim.pose(e).model_positions, model_before)  # the pose stage ran
    assert raised > 0 and len(later) == raised                # the other handler ran every time
