"""GPU skinning against an independent CPU reference, on every skinned Khronos model (marker ``gl``).

The reference reads each file with json + struct only (``RefDoc`` of test_gltf: its own accessor
decoding, scipy TRS, a parent walk per node), skins the file's own POSITION / JOINTS_0 /
WEIGHTS_0 with plain numpy over its joint world matrices at time t, projects the vertices with
the renderer's camera matrices (``project_points``) and fills the triangles with a small numpy edge-function rasteriser. The render
goes through the runtime path only: load_character -> resampled clip -> local_to_model ->
palettes -> ``submit_skinned`` -> vertex shader. The two coverage masks must agree within 1 px.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from test_gltf import RefDoc

from loci_ecs.character import load_characters
from loci_ecs.fk import local_to_model
from loci_ecs.render.camera import project_points

pytestmark = pytest.mark.gl

W, H = 320, 240
SKINNED = ["CesiumMan/CesiumMan.glb", "RiggedFigure/RiggedFigure.glb", "RiggedSimple/RiggedSimple.glb",
           "SimpleSkin/SimpleSkin.gltf", "Fox/Fox.glb", "RecursiveSkeletons/RecursiveSkeletons.glb"]


@pytest.fixture(scope="module")
def renderer():
    from loci_ecs.render import RenderError
    from loci_ecs.render.renderer import Renderer

    try:
        r = Renderer(W, H, "headless", reflection=False, floor=False)
    except RenderError as err:
        pytest.skip(f"no headless OpenGL 3.3 context (EGL): {err}")
    r.lod_tolerance = 0.0  # full detail: the exactness tests compare the file's own triangles
    yield r
    r.close()


def _reference_vertices(ref: RefDoc, skin: int, t: float, cache: dict | None = None
                        ) -> list[tuple[np.ndarray, np.ndarray]]:
    """(world vertices (V, 3), triangles (T, 3)) of every primitive skinned by ``skin``, at time t
    (``cache``: node world matrices at that t, shared between skins)."""
    doc = ref.doc
    rs = doc["skins"][skin]
    ibm = np.array(ref.accessor(rs["inverseBindMatrices"])).reshape(-1, 4, 4).transpose(0, 2, 1)
    anim = doc["animations"][0] if doc.get("animations") else None
    cache = {} if cache is None else cache
    joints = np.array([ref.world(j, anim, t, cache) for j in rs["joints"]]) @ ibm
    out = []
    for node in doc["nodes"]:
        if node.get("skin") != skin or "mesh" not in node:
            continue
        for prim in doc["meshes"][node["mesh"]]["primitives"]:
            a = prim["attributes"]
            pos = np.array(ref.accessor(a["POSITION"]))
            slots = np.array(ref.accessor(a["JOINTS_0"]), dtype=int)
            w = np.array(ref.accessor(a["WEIGHTS_0"]))
            w /= w.sum(1, keepdims=True)
            hom = np.concatenate([pos, np.ones((len(pos), 1))], axis=1)
            v = np.einsum("vk,vkij,vj->vi", w, joints[slots], hom)[:, :3]
            idx = (np.array(ref.accessor(prim["indices"]), dtype=int).reshape(-1, 3) if "indices" in prim
                   else np.arange(len(pos)).reshape(-1, 3))
            out.append((v, idx))
    return out


def _fill(pixels: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Coverage mask (H, W) of triangles given in pixel coordinates from the top-left corner:
    a pixel is covered when its centre is inside a triangle (edge functions, either winding)."""
    mask = np.zeros((H, W), bool)
    for a, b, c in pixels[tris]:
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and np.all(np.isfinite(c))):
            continue
        lo = np.floor(np.minimum(np.minimum(a, b), c)).astype(int)
        hi = np.ceil(np.maximum(np.maximum(a, b), c)).astype(int)
        x0, y0 = max(lo[0], 0), max(lo[1], 0)
        x1, y1 = min(hi[0], W), min(hi[1], H)
        if x0 >= x1 or y0 >= y1:
            continue
        px, py = np.meshgrid(np.arange(x0, x1) + 0.5, np.arange(y0, y1) + 0.5)
        e = [(q[0] - p[0]) * (py - p[1]) - (q[1] - p[1]) * (px - p[0]) for p, q in ((a, b), (b, c), (c, a))]
        inside = ((e[0] >= 0) & (e[1] >= 0) & (e[2] >= 0)) | ((e[0] <= 0) & (e[1] <= 0) & (e[2] <= 0))
        mask[y0:y1, x0:x1] |= inside
    return mask


def _dilate(mask: np.ndarray) -> np.ndarray:
    out = mask.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            out |= np.roll(np.roll(mask, dy, 0), dx, 1)
    return out


def _rendered_mask(r) -> np.ndarray:
    img = r.read_pixels()[:, :, :3].astype(int)
    bg = np.round(np.array(r.background) * 255).astype(int)
    return np.abs(img - bg).max(axis=2) > 3


def _mismatch(rendered: np.ndarray, reference: np.ndarray) -> int:
    """Pixels of either mask farther than 1 px from the other mask."""
    return int(np.count_nonzero(rendered & ~_dilate(reference)) + np.count_nonzero(reference & ~_dilate(rendered)))


def _render_runtime(r, characters, frame_of, offsets):
    """Draw each character once per offset through the runtime path; returns nothing (GL state)."""
    r.clear()
    for c in characters:
        clip = next(iter(c.clips.values()))
        ks = [frame_of(clip) for _ in offsets]
        rot = clip.rotations[ks]
        tr = None if clip.translations is None else clip.translations[ks]
        mr, mp = local_to_model(c.skeleton, rot, tr, clip.root_positions[ks])
        mp = mp + np.asarray(offsets)[:, None, :]
        pal = np.zeros((len(offsets), c.n_bones, 3, 4), np.float32)
        c.palettes(np.ascontiguousarray(mr, np.float32), np.ascontiguousarray(mp, np.float32), pal)
        r.submit_skinned(c, pal, np.full((len(offsets), 3), [1.0, 0.2, 0.2], np.float32))


@pytest.mark.parametrize("model", SKINNED)
def test_gpu_skinning_matches_numpy_reference_within_one_pixel(renderer, gltf_dir, model):
    chars = load_characters(gltf_dir / model)
    ref = RefDoc(gltf_dir / model)
    skins = [s for s in range(len(ref.doc["skins"]))][: len(chars)]
    frame_of = lambda clip: clip.n_frames // 3
    clip0 = next(iter(chars[0].clips.values()))
    t = frame_of(clip0) * clip0.frame_time
    cache: dict = {}
    ref_parts = [p for s in skins for p in _reference_vertices(ref, s, t, cache)]
    allv = np.concatenate([v for v, _ in ref_parts])
    renderer.camera.yaw, renderer.camera.pitch = 35.0, 15.0
    renderer.camera.frame(allv.min(0), allv.max(0), aspect=W / H)
    _render_runtime(renderer, chars, frame_of, [np.zeros(3)])
    stats = renderer.draw()
    assert stats.draw_calls == sum(len(c.parts) for c in chars)
    got = _rendered_mask(renderer)
    view, proj = renderer.camera.view_matrix(), renderer.camera.projection_matrix(W / H)
    want = np.zeros((H, W), bool)
    for v, tris in ref_parts:
        want |= _fill(project_points(v, view, proj, W, H)[0], tris)
    assert want.sum() > 300, "the reference covers almost nothing: bad framing"
    bad = _mismatch(got, want)
    assert bad == 0, f"{model}: {bad} pixels off by more than 1 px (coverage {got.sum()} vs {want.sum()})"
    # negative control: the reference a third of the clip later, or at the bind pose, does not match
    worst = 0
    for t_other in (t + clip0.duration / 3, None):
        cache = {}
        other = np.zeros((H, W), bool)
        if t_other is None:
            ref.doc.setdefault("animations", [])
            saved, ref.doc["animations"] = ref.doc["animations"], []
        try:
            for v, tris in [p for s in skins for p in _reference_vertices(ref, s, t_other or 0.0, cache)]:
                other |= _fill(project_points(v, view, proj, W, H)[0], tris)
        finally:
            if t_other is None:
                ref.doc["animations"] = saved
        worst = max(worst, _mismatch(got, other))
    assert worst > 20


def test_instances_get_their_own_palettes(renderer, gltf_dir):
    """Three actors of one batch at different places: gl_InstanceID picks each one's palette."""
    (c,) = load_characters(gltf_dir / "RiggedFigure/RiggedFigure.glb")
    ref = RefDoc(gltf_dir / "RiggedFigure/RiggedFigure.glb")
    clip = next(iter(c.clips.values()))
    k = clip.n_frames // 2
    offsets = [np.array([-0.9, 0.0, 0.0]), np.zeros(3), np.array([0.9, 0.0, 0.3])]
    ((v, tris),) = _reference_vertices(ref, 0, k * clip.frame_time)
    allv = np.concatenate([v + o for o in offsets])
    renderer.camera.yaw, renderer.camera.pitch = 0.0, 10.0
    renderer.camera.frame(allv.min(0), allv.max(0), aspect=W / H)
    _render_runtime(renderer, [c], lambda cl: k, offsets)
    assert renderer.draw().draw_calls == 1
    got = _rendered_mask(renderer)
    view, proj = renderer.camera.view_matrix(), renderer.camera.projection_matrix(W / H)
    want = np.zeros((H, W), bool)
    for o in offsets:
        want |= _fill(project_points(v + o, view, proj, W, H)[0], tris)
    assert _mismatch(got, want) == 0
    only_first = _fill(project_points(v + offsets[0], view, proj, W, H)[0], tris)
    assert _mismatch(got, only_first) > 100  # control: one figure is not three


def test_draw_calls_do_not_depend_on_the_actor_count(renderer, gltf_dir):
    from loci_ecs.animtree import Clip, Tree
    from loci_ecs.systems.render import submit_banks
    from loci_ecs.systems.simulation import Simulation
    from loci_ecs.systems.skinning import spawn_characters

    (c,) = load_characters(gltf_dir / "CesiumMan/CesiumMan.glb")
    name = next(iter(c.clips))
    calls = {}
    for n in (1, 40):
        sim = Simulation()
        rng = np.random.default_rng(n)
        spawn_characters(sim, c, Tree(Clip(name)), n, positions=rng.uniform(-3, 3, (n, 2)))
        sim.step(1 / 30)
        renderer.reflection = renderer.floor = True
        for mode in ("mesh", "both"):
            submit_banks(renderer, sim.banks, mode, sim)
            calls[n, mode] = renderer.draw().draw_calls
        renderer.reflection = renderer.floor = False
        sim.close()
    assert calls[1, "mesh"] == calls[40, "mesh"] == 1 + 2 * len(c.parts)
    assert calls[1, "both"] == calls[40, "both"] == 3 + 2 * len(c.parts)


def test_draw_calls_with_levels_of_detail_stay_under_a_bound_free_of_the_actor_count(renderer, gltf_dir):
    """With levels of detail each (pass, part, level) is one draw: at most 1 + 2 * levels draws,
    for 1 actor or 400."""
    pytest.importorskip("meshoptimizer", reason="meshoptimizer (a declared dependency) builds the levels")
    (c,) = load_characters(gltf_dir / "CesiumMan/CesiumMan.glb")
    clip = next(iter(c.clips.values()))
    levels = sum(p.lods.n_levels for p in c.parts)
    seen = {}
    renderer.reflection = renderer.floor = True
    renderer.lod_tolerance = 1.0
    try:
        for n in (1, 400):
            side = int(np.ceil(np.sqrt(n)))
            xz = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * 1.5
            offsets = np.zeros((n, 3))
            offsets[:, 0], offsets[:, 2] = xz[:, 0], xz[:, 1]
            _render_runtime(renderer, [c], lambda cl: cl.n_frames // 2, offsets)
            renderer.frame_scene()
            stats = renderer.draw()
            seen[n] = stats
            assert 2 <= stats.draw_calls <= 1 + 2 * levels
        assert seen[400].triangles < 400 * 2 * c.parts[0].n_triangles // 4  # far actors drew coarse levels
    finally:
        renderer.reflection = renderer.floor = False
        renderer.lod_tolerance = 0.0


def _cesium_pose(c, offsets, frame):
    clip = next(iter(c.clips.values()))
    mr, mp = local_to_model(c.skeleton, clip.rotations[[frame] * len(offsets)],
                            None if clip.translations is None else clip.translations[[frame] * len(offsets)],
                            clip.root_positions[[frame] * len(offsets)])
    return mr, mp + np.asarray(offsets)[:, None, :]


def test_levels_of_detail_stay_within_their_pixel_bound(renderer, gltf_dir):
    """A small far figure drawn at the level chosen for 1 px of error covers the same pixels as the
    full mesh within 2 px (1 px of error + 1 px of rasterisation); the coarsest level does not."""
    pytest.importorskip("meshoptimizer", reason="meshoptimizer (a declared dependency) builds the levels")
    (c,) = load_characters(gltf_dir / "CesiumMan/CesiumMan.glb")
    clip = next(iter(c.clips.values()))
    k = clip.n_frames // 3
    offsets = [np.array([x, 0.0, z]) for x in (-1.0, 0.0, 1.0) for z in (0.0, 1.2)]
    mr, mp = _cesium_pose(c, offsets, k)
    renderer.camera.yaw, renderer.camera.pitch = 30.0, 12.0
    renderer.camera.frame(mp.reshape(-1, 3).min(0), mp.reshape(-1, 3).max(0), aspect=W / H)
    masks, stats = {}, {}
    try:
        for tol in (0.0, 1.0, 1e9):
            renderer.lod_tolerance = tol
            _render_runtime(renderer, [c], lambda cl: k, offsets)
            stats[tol] = renderer.draw()
            masks[tol] = _rendered_mask(renderer)
    finally:
        renderer.lod_tolerance = 0.0
    assert stats[1.0].triangles < stats[0.0].triangles  # a coarser level was drawn
    assert masks[0.0].sum() > 500

    def far(a, b):  # pixels of a farther than 2 px from b
        grown = _dilate(_dilate(b))
        return int(np.count_nonzero(a & ~grown))

    assert far(masks[1.0], masks[0.0]) == 0 and far(masks[0.0], masks[1.0]) == 0
    assert far(masks[1e9], masks[0.0]) + far(masks[0.0], masks[1e9]) > 20  # control: the coarsest is off


def test_culling_changes_no_pixel(renderer, gltf_dir):
    """Frustum culling of actors (main and mirrored pass) and back-face culling of closed parts
    draw exactly the same image as drawing everything, with fewer instances."""
    (c,) = load_characters(gltf_dir / "CesiumMan/CesiumMan.glb")
    rng = np.random.default_rng(5)
    n = 60
    offsets = np.zeros((n, 3))
    offsets[:, [0, 2]] = rng.uniform(-12.0, 12.0, (n, 2))
    renderer.reflection = renderer.floor = True
    renderer.camera.yaw, renderer.camera.pitch = 20.0, 18.0
    renderer.camera.target, renderer.camera.distance = np.array([0.0, 0.8, 0.0]), 6.0
    renderer.floor_height = 0.0
    images, stats = {}, {}
    try:
        for cull in (False, True):
            renderer.cull_instances = renderer.cull_back_faces = cull
            _render_runtime(renderer, [c], lambda cl: cl.n_frames // 4, offsets)
            stats[cull] = renderer.draw()
            images[cull] = renderer.read_pixels()
    finally:
        renderer.reflection = renderer.floor = False
        renderer.cull_instances = renderer.cull_back_faces = True
    assert stats[False].skinned_instances == 2 * n
    assert 0 < stats[True].skinned_instances < n  # most actors are out of view
    assert _colourful_pixels(images[True]) > 200
    assert np.array_equal(images[True], images[False])


def _colourful_pixels(img: np.ndarray) -> int:
    rgb = img[:, :, :3].astype(int)
    return int(np.count_nonzero(rgb.max(axis=2) - rgb.min(axis=2) > 60))


@pytest.fixture
def _clean_args():
    def parse(module, argv):
        p = argparse.ArgumentParser()
        module.add_arguments(p)
        return p.parse_args(argv)
    return parse


def _colourful(path: Path) -> int:
    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    return int(np.count_nonzero(img.max(axis=2) - img.min(axis=2) > 60))


def test_play_crowd_and_convert_commands_headless(renderer, gltf_dir, bvh_dir, tmp_path):
    from loci_ecs.demos.cli import main

    glb = gltf_dir / "CesiumMan/CesiumMan.glb"
    assert main(["play", str(glb), "--headless", "--frames", "2", "--out", str(tmp_path / "p"),
                 "--width", "320", "--height", "180"]) == 0
    assert _colourful(sorted((tmp_path / "p").glob("*.png"))[-1]) > 100
    assert main(["crowd", "--character", str(glb), "--actors", "4", "--seconds", "0.1", "--headless",
                 "--width", "320", "--height", "180", "--out", str(tmp_path / "c")]) == 0
    assert _colourful(sorted((tmp_path / "c").glob("*.png"))[-1]) > 100
    bvh = sorted(bvh_dir.glob("*Walk*.bvh"))[0]
    out = tmp_path / "walk.glb"
    assert main(["convert", str(bvh), str(out), "--validate"]) == 0
    assert main(["play", str(out), "--headless", "--frames", "1", "--draw", "bones", "--out", str(tmp_path / "b"),
                 "--width", "160", "--height", "90"]) == 2  # a skeleton-only glTF has no skinned mesh to play
    assert main(["play", str(bvh), "--headless", "--frames", "1", "--out", str(tmp_path / "v"),
                 "--width", "160", "--height", "90"]) == 0  # BVH play still works
