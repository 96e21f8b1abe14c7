"""XML actor scripts: every element compiles to the anim-tree spec written out by hand, params,
activities and fades, events as clip markers, clip resolution order, loader contracts, hot reload,
and the shipped example scripts. Clips are synthetic (no data files needed)."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import pytest

from loci_ecs.animtree import Additive, Blend, BlendSpace1D, Clip, Mask, Sequence, Stage, TimeScale, Tree
from loci_ecs.motion import Marker, SampledClip
from loci_ecs.script import (SCHEMA_FILE, ClipNotFoundError, LoadedClip, ScriptError, ScriptSchemaError,
                             ScriptWatcher, allowed_attributes, allowed_children, load_script, parse_script,
                             resolve_clip_path)
from loci_ecs.skeleton import Skeleton

REPO = Path(__file__).resolve().parent.parent
BONES = ["Hips", "Spine", "Spine1", "Head", "RightShoulder", "RightHand", "LeftFoot"]
SKEL = Skeleton(BONES, [-1, 0, 1, 2, 2, 4, 0], np.ones((len(BONES), 3)))


def make_clip(frames: int, seed: int, markers=()) -> SampledClip:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(frames, len(BONES), 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return SampledClip(1 / 30, q, rng.normal(size=(frames, 3)), markers=list(markers))


class Loader:
    """Synthetic clips by name (durations differ per name); records every call."""

    def __init__(self, clips=None):
        self.clips = clips or {}
        self.calls = []

    def __call__(self, name, dirs):
        self.calls.append((name, dirs))
        if name not in self.clips:
            self.clips[name] = make_clip(61 + 7 * len(self.clips), seed=len(self.clips))  # 2 s and longer
        return SKEL, self.clips[name]


def parse(text, loader=None, **kw):
    return parse_script(text, base_dir="/scripts", clip_loader=loader or Loader(), **kw)


RICH = """<actor name="hero">
  <params>
    <param name="speed" default="1.5"/>
    <param name="mix" default="0.25 0.75"/>
    <param name="rate" default="2"/>
  </params>
  <events>
    <event name="hit" clip="punch.bvh" time="0.25" bone="RightHand" payload="heavy"/>
  </events>
  <define id="loco">
    <blendspace id="bs" param="speed" thresholds="0 1.4 3.5" sync="true">
      <clip name="idle.bvh"/>
      <clip name="walk.bvh" speed="rate" start="0.1">
        <event name="foot" time="0.5" bone="LeftFoot"/>
      </clip>
      <clip name="run.bvh" loop="false"/>
    </blendspace>
  </define>
  <activities default="move" fade="200">
    <activity id="move" fade="350"><use ref="loco"/></activity>
    <activity id="upper">
      <mask weight="0.5">
        <bone name="RightShoulder" weight="1"/>
        <bone name="RightHand" weight="0.25"/>
        <layer><clip name="punch.bvh"/></layer>
        <base><use ref="loco"/></base>
      </mask>
    </activity>
    <activity id="sub"><mask subtree="Spine1" weight="speed"><base><clip name="idle.bvh"/></base><layer><clip name="punch.bvh"/></layer></mask></activity>
    <activity id="add">
      <additive reference="idle.bvh" weight="0.5">
        <base><blend weights="0.3 0.7"><clip name="idle.bvh"/><clip name="walk.bvh"/></blend></base>
        <delta><blend param="mix" sync="false"><clip name="punch.bvh"/><clip name="run.bvh"/></blend></delta>
      </additive>
    </activity>
    <activity id="tour">
      <sequence id="seq" loop="true">
        <stage><clip name="walk.bvh"/></stage>
        <stage overlap="250"><speed scale="1.5"><clip name="run.bvh"/></speed></stage>
        <stage overlap="125.5" duration="1500"><clip name="idle.bvh" loop="true"/></stage>
      </sequence>
    </activity>
    <activity id="slow"><timescale scale="rate"><use ref="move"/></timescale></activity>
  </activities>
</actor>
"""


def test_every_element_compiles_to_the_spec_written_by_hand():
    s = parse(RICH)
    params = {"speed": 1.5, "mix": (0.25, 0.75), "rate": 2.0}
    loco = BlendSpace1D(param="speed", name="bs", thresholds=(0.0, 1.4, 3.5), children=(
        Clip("idle.bvh"), Clip("walk.bvh", speed="rate", start=0.1), Clip("run.bvh", loop=False)))
    expected = {
        "move": loco,
        "upper": Mask(base=loco, layer=Clip("punch.bvh"), bone_weights={"RightShoulder": 1.0, "RightHand": 0.25},
                      weight=0.5),
        "sub": Mask(base=Clip("idle.bvh"), layer=Clip("punch.bvh"), subtree="Spine1", weight="speed"),
        "add": Additive(base=Blend(children=(Clip("idle.bvh"), Clip("walk.bvh")), weights=(0.3, 0.7)),
                        delta=Blend(children=(Clip("punch.bvh"), Clip("run.bvh")), weights="mix", sync=False),
                        reference="idle.bvh", weight=0.5),
        # a clip that is a stage's whole node plays once unless it says loop="true"
        "tour": Sequence(name="seq", loop=True, stages=(
            Stage(Clip("walk.bvh", loop=False), 0.0),
            Stage(TimeScale(child=Clip("run.bvh"), scale=1.5), 250.0),
            Stage(Clip("idle.bvh", loop=True), 125.5, duration=1.5))),
        "slow": TimeScale(child=loco, scale="rate"),
    }
    assert s.activities == {k: Tree(root=v, params=params) for k, v in expected.items()}
    assert s.params == params
    assert s.name == "hero" and s.default_activity == "move"
    assert s.fade_ms == {"move": 350.0, "upper": 200.0, "sub": 200.0, "add": 200.0, "tour": 200.0, "slow": 200.0}
    assert s.tree() is s.activities["move"] and s.tree("add") is s.activities["add"]
    with pytest.raises(KeyError, match="activities are"):
        s.tree("fly")
    assert set(s.clips) == {"idle.bvh", "walk.bvh", "run.bvh", "punch.bvh"}
    assert s.skeleton is SKEL


def test_defaults_first_activity_no_fade_sequence_does_not_loop():
    s = parse("<actor><activities><activity id='b'><sequence><stage><clip name='x'/></stage></sequence></activity>"
              "<activity id='a'><clip name='x'/></activity></activities></actor>")
    assert s.default_activity == "b" and s.fade_ms == {"b": 0.0, "a": 0.0} and s.params == {}
    assert s.activities["b"].root == Sequence(stages=(Stage(Clip("x", loop=False), 0.0),), loop=False)
    assert s.activities["a"].root == Clip("x", loop=True, speed=1.0, start=0.0)


def test_events_become_markers_on_the_right_clips_and_loader_clips_stay_untouched():
    own = Marker("authored", 0.1)
    loader = Loader({"walk.bvh": make_clip(31, 1, markers=[own])})
    original = loader.clips["walk.bvh"]
    s = parse(RICH, loader)
    assert s.clips["punch.bvh"].markers == [Marker("hit", 0.25, "RightHand", "heavy")]
    assert s.clips["walk.bvh"].markers == [own, Marker("foot", 0.5, "LeftFoot")]
    assert s.clips["idle.bvh"].markers == [] and s.clips["run.bvh"].markers == []
    assert s.events == {"punch.bvh": (Marker("hit", 0.25, "RightHand", "heavy"),),
                        "walk.bvh": (Marker("foot", 0.5, "LeftFoot"),)}
    assert original.markers == [own]  # the loader's (possibly cached) clip is not mutated
    np.testing.assert_array_equal(s.clips["walk.bvh"].rotations, original.rotations)


def test_each_clip_is_loaded_once_and_search_dirs_start_with_the_script_folder():
    loader = Loader()
    parse_script(RICH, base_dir="/here", search_paths=["/a", Path("/b")], clip_loader=loader)
    names = [n for n, _ in loader.calls]
    assert names == ["idle.bvh", "walk.bvh", "run.bvh", "punch.bvh"]  # document order, once each
    assert all(d == (Path("/here"), Path("/a"), Path("/b")) for _, d in loader.calls)


def test_resolve_clip_path_order(tmp_path):
    script_dir, first, second = (tmp_path / n for n in ("script", "first", "second"))
    for d in (script_dir, first, second):
        (d / "sub").mkdir(parents=True)
    (second / "sub" / "w.bvh").write_text("2")
    assert resolve_clip_path("sub/w.bvh", [script_dir, first, second]) == second / "sub" / "w.bvh"
    (first / "sub" / "w.bvh").write_text("1")
    assert resolve_clip_path("sub/w.bvh", [script_dir, first, second]) == first / "sub" / "w.bvh"
    (script_dir / "sub" / "w.bvh").write_text("0")
    assert resolve_clip_path("sub/w.bvh", [script_dir, first, second]) == script_dir / "sub" / "w.bvh"
    absolute = second / "sub" / "w.bvh"
    assert resolve_clip_path(str(absolute), []) == absolute
    with pytest.raises(ClipNotFoundError) as info:
        resolve_clip_path("nope.bvh", [script_dir, first])
    assert info.value.searched == (str(script_dir / "nope.bvh"), str(first / "nope.bvh"))


class _MocapLike:
    def __init__(self, skeleton, clip):
        self.skeleton, self.clip = skeleton, clip


@pytest.mark.parametrize("wrap", [lambda s, c: (s, c), lambda s, c: LoadedClip(s, c, "/data/x.bvh"), _MocapLike])
def test_loader_may_return_a_pair_a_loaded_clip_or_a_mocap(wrap):
    clip = make_clip(10, 3)
    s = parse("<actor><activities><activity id='a'><clip name='x.bvh'/></activity></activities></actor>",
              lambda name, dirs: wrap(SKEL, clip))
    assert s.clips["x.bvh"] is clip
    assert s.clip_sources["x.bvh"] in ("x.bvh", "/data/x.bvh")


def test_loader_returning_garbage_is_a_script_error():
    with pytest.raises(ScriptError, match="Cannot load clip 'x.bvh'"):
        parse("<actor><activities><activity id='a'><clip name='x.bvh'/></activity></activities></actor>",
              lambda name, dirs: 42)


def test_use_of_a_define_shares_the_compiled_node():
    s = parse(RICH)
    assert s.activities["upper"].root.base is s.activities["move"].root
    assert s.activities["slow"].root.child is s.activities["move"].root


def test_schema_ships_in_the_package_and_names_the_vocabulary():
    from importlib import resources
    assert resources.files("loci_ecs.script").joinpath(SCHEMA_FILE).is_file()
    assert allowed_children("actor") == ["activities", "define", "events", "ik", "params"]
    assert allowed_attributes("actor", "activities", "activity", "sequence", "stage") == {
        "duration": False, "halflife": False, "overlap": False, "transition": False}
    assert allowed_attributes("actor", "events", "event")["clip"] is True
    assert "clip" not in allowed_attributes("actor", "activities", "activity", "clip", "event")


def test_text_and_bytes_and_comments_and_utf8():
    text = ("<?xml version='1.0' encoding='UTF-8'?>\n<!-- c -->\n<actor name='Zoë'><!-- c --><activities>"
            "<activity id='a'><!-- c --><clip name='x'/></activity></activities></actor>")
    assert parse(text).name == "Zoë"
    assert parse(text.encode("utf-8")).name == "Zoë"
    latin = text.replace("UTF-8", "ISO-8859-1")
    assert parse(latin).name == "Zoë"  # a str is text already: its declaration cannot re-decode it
    assert parse(latin.encode("latin-1")).name == "Zoë"  # bytes follow their declaration


# --- hot reload -----------------------------------------------------------------------------------

SCRIPT = """<actor>
  <activities>
    <activity id="a">
      <sequence loop="true">
        <stage overlap="{overlap}"><clip name="x.bvh"/></stage>
        <stage overlap="{overlap}"><clip name="y.bvh"/></stage>
      </sequence>
    </activity>
  </activities>
</actor>
"""


def _write(path: Path, text: str, tick: list[int]) -> None:
    path.write_text(text)
    # Model time passing between edits: two writes inside one file-system timestamp tick would
    # otherwise look unchanged to a stat-based poll (editors never save that fast).
    tick[0] += 1_000_000_000
    os.utime(path, ns=(tick[0], tick[0]))


def test_watcher_applies_edits_and_keeps_the_last_good_version(tmp_path):
    path = tmp_path / "actor.xml"
    tick = [1_700_000_000_000_000_000]
    _write(path, SCRIPT.format(overlap=500), tick)
    loader = Loader()
    out = io.StringIO()
    w = ScriptWatcher(path, clip_loader=loader, stream=out)
    assert w.current is None
    first = w.poll()
    assert first is not None and first.activities["a"].root.stages[1].overlap_ms == 500.0
    assert w.poll() is None and w.poll() is None  # nothing changed
    calls = len(loader.calls)

    _write(path, SCRIPT.format(overlap=250), tick)
    second = w.poll()
    assert second is not None and second.activities["a"].root.stages[1].overlap_ms == 250.0
    assert w.current is second and w.last_error is None and w.reloads == 2
    assert len(loader.calls) == calls + 2

    _write(path, SCRIPT.format(overlap=250), tick)  # touched, same bytes
    assert w.poll() is None and len(loader.calls) == calls + 2

    broken = SCRIPT.format(overlap="soon")
    _write(path, broken, tick)
    assert w.poll() is None
    assert w.current is second  # the running version stays
    assert isinstance(w.last_error, ScriptSchemaError) and w.last_error.line == 5
    assert w.last_error.path == str(path)
    assert out.getvalue().count("script reload failed") == 1 and f"{path}:5:" in out.getvalue()
    assert w.poll() is None and out.getvalue().count("script reload failed") == 1  # reported once

    _write(path, broken.replace("<actor>", "<actor"), tick)  # now not even XML
    assert w.poll() is None and w.current is second and w.last_error.line == 2
    assert out.getvalue().count("script reload failed") == 2

    _write(path, SCRIPT.format(overlap=100), tick)
    third = w.poll()
    assert third is not None and third.activities["a"].root.stages[0].overlap_ms == 100.0
    assert w.last_error is None


def test_watcher_survives_a_missing_file_and_reloads_when_a_clip_file_changes(tmp_path):
    path = tmp_path / "actor.xml"
    clip_file = tmp_path / "x.bvh"
    clip_file.write_text("frames")
    tick = [1_700_000_000_000_000_000]
    calls = []

    def loader(name, dirs):
        calls.append(name)
        return LoadedClip(SKEL, make_clip(61, len(calls)), str(clip_file) if name == "x.bvh" else name)

    w = ScriptWatcher(path, clip_loader=loader, stream=None)
    assert w.poll() is None and w.last_error is not None and w.current is None  # no file yet
    _write(path, SCRIPT.format(overlap=500), tick)
    first = w.poll()
    assert first is not None and w.last_error is None
    assert w.poll() is None
    _write(clip_file, "other frames", tick)  # the clip changed on disk: reload picks it up
    second = w.poll()
    assert second is not None and second is not first
    assert not np.array_equal(second.clips["x.bvh"].rotations, first.clips["x.bvh"].rotations)
    path.unlink()
    assert w.poll() is None and w.current is second and "Cannot read" in w.last_error.message


# --- shipped examples ------------------------------------------------------------------------------

def _procedural_loader():
    try:
        from loci_ecs.procedural import humanoid
        skel = humanoid()
    except ImportError:  # the procedural package is optional for this test
        skel = Skeleton([*BONES, "Spine2"], [-1, 0, 1, 2, 2, 4, 0, 2], np.ones((len(BONES) + 1, 3)))
    cache = {}

    def loader(name, dirs):
        assert name.startswith("procedural:"), name
        if name not in cache:
            q = np.zeros((121, skel.n_bones, 4))  # 4 s, as long as the procedural idle
            q[..., 3] = 1.0
            cache[name] = SampledClip(1 / 30, q, np.zeros((121, 3)))
        return skel, cache[name]

    return loader


def test_locomotion_example_compiles():
    s = load_script(REPO / "demos" / "scripts" / "locomotion.xml", clip_loader=_procedural_loader())
    assert set(s.activities) == {"move", "idle", "wave_walk", "steer", "tour"}
    assert s.default_activity == "move"
    assert s.fade_ms == {"move": 250.0, "idle": 400.0, "wave_walk": 250.0, "steer": 250.0, "tour": 500.0}
    assert s.params == {"speed": 1.4, "rate": 1.0, "wave": 0.0, "turn": 0.0}
    move = s.activities["move"].root
    assert isinstance(move, TimeScale) and isinstance(move.child, BlendSpace1D)
    assert move.child.thresholds == (0.0, 1.4, 3.5)
    assert [m.name for m in s.clips["procedural:walk"].markers] == ["step"]
    assert s.clips["procedural:idle"].markers == [Marker("breathe", 2.0, "Spine2", "inhale")]


def test_locomotion_example_with_the_real_procedural_clips():
    procedural = pytest.importorskip("loci_ecs.procedural")
    if not hasattr(procedural, "locomotion_clips"):
        pytest.skip("loci_ecs.procedural.locomotion_clips is not there yet")
    names = set(procedural.locomotion_clips())
    if not {"idle", "walk", "run"} <= names:
        pytest.skip(f"procedural clips are {sorted(names)}")
    clips = procedural.locomotion_clips()
    s = load_script(REPO / "demos" / "scripts" / "locomotion.xml")
    assert s.skeleton.same_topology(procedural.humanoid())
    assert s.clip_sources["procedural:walk"] == "procedural:walk"
    # the script's markers come after the clip's own (foot contacts), which are kept
    assert s.clips["procedural:walk"].markers == [*clips["walk"].markers, Marker("step", 0.0, "LeftFoot")]
    np.testing.assert_array_equal(s.clips["procedural:run"].rotations, clips["run"].rotations)
