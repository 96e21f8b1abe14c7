"""Every demo runs headless for a few seconds and leaves a PNG with bone pixels in it."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.gl


def _args(module, argv):
    p = argparse.ArgumentParser()
    module.add_arguments(p)
    return p.parse_args(argv)


def bone_pixels(path: Path) -> int:
    """Saturated pixels: the floor and sky are grey, actors are tinted."""
    from PIL import Image

    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    sat = img.max(axis=2) - img.min(axis=2)
    return int(np.count_nonzero(sat > 60))


def actor_box(path: Path) -> tuple[int, int, int, int, int, int]:
    """(left, top, right, bottom, width, height) of the saturated (actor) pixels."""
    from PIL import Image

    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    sat = (img.max(axis=2) - img.min(axis=2)) > 60
    ys, xs = np.nonzero(sat)
    return int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max()), img.shape[1], img.shape[0]


def _last_png(folder: Path) -> Path:
    pngs = sorted(folder.glob("*.png"))
    assert pngs, f"no PNG written to {folder}"
    return pngs[-1]


@pytest.mark.parametrize("name,argv", [
    ("crowd", ["--actors", "30", "--seconds", "1.5", "--headless"]),
    ("prototype", ["--seconds", "2.5", "--fps", "20", "--headless", "--quiet"]),
    ("prototype", ["--terrain", "hills", "--seconds", "2", "--headless", "--quiet"]),
    ("montage", ["--seconds", "2", "--fps", "20", "--headless"]),
    ("events", ["--seconds", "1.5", "--fps", "20", "--headless"]),
    ("script", [str(Path(__file__).resolve().parent.parent / "demos" / "scripts" / "locomotion.xml"),
                "--seconds", "1.5", "--fps", "20", "--headless", "--cycle", "0.5"]),
])
def test_demo_runs_headless_and_draws_bones(egl, tmp_path, name, argv):
    import importlib

    module = importlib.import_module(f"loci_ecs.demos.{name}")
    args = _args(module, argv + ["--out", str(tmp_path)])
    assert module.run(args) == 0
    png = _last_png(tmp_path)
    assert bone_pixels(png) > 150, f"{name}: {png} shows no actor"
    left, top, right, bottom, w, h = actor_box(png)  # the actors (and their reflections) are in frame
    assert left > 1 and top > 1 and right < w - 2 and bottom < h - 2, (name, (left, top, right, bottom), (w, h))


def test_bone_pixel_check_can_fail(egl, tmp_path):
    """An empty scene through the same path has no bone pixels (so the check above means something)."""
    from loci_ecs.systems.simulation import Simulation
    from loci_ecs.systems.render import run_scene

    sim = Simulation()
    assert run_scene(sim, frames=2, headless=True, out_dir=tmp_path, size=(320, 180)) == 0
    assert bone_pixels(_last_png(tmp_path)) == 0


def test_montage_with_the_seed_files(egl, tmp_path, bvh_dir):
    from loci_ecs.demos import montage

    female = tmp_path / "clips" / "female"
    female.mkdir(parents=True)
    for f in bvh_dir.glob("accad_Female1_*.bvh"):
        (female / f.name.removeprefix("accad_")).symlink_to(f)
    args = _args(montage, ["--clips", str(tmp_path / "clips"), "--seconds", "2", "--fps", "15", "--headless",
                           "--out", str(tmp_path / "out")])
    assert montage.run(args) == 0
    assert bone_pixels(_last_png(tmp_path / "out")) > 150


def test_the_framing_check_can_fail(egl, tmp_path):
    """A camera pushed in onto one actor cuts it at the picture edge: the in-frame check sees that."""
    from loci_ecs.animtree import Clip, Tree
    from loci_ecs.procedural import humanoid, locomotion_clips
    from loci_ecs.systems.render import run_scene
    from loci_ecs.systems.simulation import Simulation

    skeleton = humanoid()
    sim = Simulation()
    sim.spawn_actor(skeleton, Tree(Clip("walk")), clips=locomotion_clips(skeleton))
    assert run_scene(sim, frames=1, headless=True, out_dir=tmp_path, size=(320, 180), zoom=0.15) == 0
    left, top, right, bottom, w, h = actor_box(_last_png(tmp_path))
    assert left <= 1 or top <= 1 or right >= w - 2 or bottom >= h - 2


def test_keep_in_view_follows_an_actor_that_walks_away(egl, tmp_path):
    """20 s of walking in a straight line: without keep-in-view the walker leaves the picture."""
    from loci_ecs.animtree import Clip, Tree
    from loci_ecs.procedural import humanoid, locomotion_clips
    from loci_ecs.systems.render import run_scene
    from loci_ecs.systems.simulation import Simulation

    skeleton = humanoid()
    for keep in (True, False):
        sim = Simulation()
        sim.spawn_actor(skeleton, Tree(Clip("run")), clips=locomotion_clips(skeleton), heading=1.2)
        out = tmp_path / str(keep)
        assert run_scene(sim, frames=240, dt=1 / 12, headless=True, out_dir=out, size=(320, 180),
                         keep_in_view=keep) == 0
        if keep:
            left, top, right, bottom, w, h = actor_box(_last_png(out))
            assert left > 1 and top > 1 and right < w - 2 and bottom < h - 2
        else:
            assert bone_pixels(_last_png(out)) < 50  # gone
