"""Every demo runs headless for a few seconds and leaves a PNG with bone pixels in it."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.gl


@pytest.fixture(scope="module")
def egl():
    from loci_ecs.systems.render import RenderError, Renderer

    try:
        Renderer(64, 64, "headless").close()
    except RenderError as err:
        pytest.skip(f"no headless OpenGL 3.3 context (EGL): {err}")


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


def _last_png(folder: Path) -> Path:
    pngs = sorted(folder.glob("*.png"))
    assert pngs, f"no PNG written to {folder}"
    return pngs[-1]


@pytest.mark.parametrize("name,argv", [
    ("crowd", ["--actors", "30", "--seconds", "1.5", "--headless"]),
    ("prototype", ["--seconds", "2.5", "--fps", "20", "--headless", "--quiet"]),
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
