"""The renderer through headless EGL, asserted on pixels (marker ``gl``).

A single headless renderer serves the whole session (pyglet picks headless or window once per
process); if no EGL context can be made, every test here skips with the reason.
"""

from __future__ import annotations

import numpy as np
import pytest

from loci_ecs.fk import local_to_model
from loci_ecs.render.camera import project_points
from loci_ecs.skeleton import BonePose, Skeleton, SkeletonBuilder

pytestmark = pytest.mark.gl

W, H = 320, 240
RED = np.array([1.0, 0.1, 0.1], np.float32)


@pytest.fixture(scope="session")
def _session_renderer():
    from loci_ecs.render import RenderError
    from loci_ecs.render.renderer import Renderer

    try:
        r = Renderer(W, H, "headless")
    except RenderError as err:
        pytest.skip(f"no headless OpenGL 3.3 context (EGL): {err}")
    yield r
    r.close()


@pytest.fixture
def renderer(_session_renderer):
    """The session renderer reset to a known state: empty, floor and reflection on, fixed camera."""
    r = _session_renderer
    r.clear()
    r.reflection, r.floor, r.joints = True, True, False
    r.floor_height = 0.0
    r.floor_tile = None
    r.set_scale(1.0)
    cam = r.camera
    cam.target = np.array([0.0, 0.9, 0.0])
    cam.yaw, cam.pitch, cam.distance, cam.fov_y, cam.near, cam.far = 0.0, 10.0, 4.0, 45.0, 0.1, 100.0
    return r


def _figure() -> Skeleton:
    """A stick figure standing on y = 0 in a T-pose: hips at 1.0, feet at 0.0."""
    b = SkeletonBuilder("hips", BonePose(offset=(0, 1.0, 0)))
    sp = b.add_bone(b.root(), "spine", BonePose(offset=(0, 0.5, 0)))
    b.add_bone(sp, "head", BonePose(offset=(0, 0.3, 0)))
    for s in (-1, 1):
        th = b.add_bone(b.root(), f"thigh{s}", BonePose(offset=(0.15 * s, -0.5, 0)))
        b.add_bone(th, f"shin{s}", BonePose(offset=(0, -0.5, 0)))
        b.add_bone(sp, f"arm{s}", BonePose(offset=(0.6 * s, 0.0, 0)))
    return b.build()


def _pose(skel: Skeleton, roots) -> tuple[np.ndarray, np.ndarray]:
    roots = np.asarray(roots, np.float64).reshape(-1, 3)
    rot = np.zeros((roots.shape[0], skel.n_bones, 4))
    rot[..., 3] = 1.0
    mr, mp = local_to_model(skel, rot, None, roots)
    return mr.astype(np.float32), mp.astype(np.float32)


def _is_red(px: np.ndarray) -> np.ndarray:
    p = px[..., :3].astype(np.int32)
    return (p[..., 0] > 60) & (p[..., 0] > p[..., 1] + 40) & (p[..., 0] > p[..., 2] + 40)


def _project(r, pts):
    return project_points(pts, r.camera.view_matrix(), r.camera.projection_matrix(W / H), W, H)[0]


def _segments(skel, pos, fractions):
    """World points at ``fractions`` along every bone of actor 0: (n_bones - 1, len(fractions), 3)."""
    par = skel.parents[1:]
    a, b = pos[0, par].astype(np.float64), pos[0, 1:].astype(np.float64)
    f = np.asarray(fractions)[None, :, None]
    return a[:, None] + f * (b - a)[:, None]


def _near(mask: np.ndarray, xy, radius: int = 1) -> bool:
    x, y = int(np.floor(xy[0])), int(np.floor(xy[1]))
    win = mask[max(y - radius, 0): y + radius + 1, max(x - radius, 0): x + radius + 1]
    return bool(win.any())


# ----------------------------------------------------------------------------- invalid inputs first
def test_submit_rejects_bad_shapes(renderer):
    from loci_ecs.render import RenderError

    skel = _figure()
    rot, pos = _pose(skel, [0, 1, 0])
    with pytest.raises(RenderError, match=r"`rotations` to have shape \(n, 9, 4\)"):
        renderer.submit(skel, rot[:, :3], pos)
    with pytest.raises(RenderError, match=r"`positions` to have shape \(1, 9, 3\)"):
        renderer.submit(skel, rot, pos[:, :, :2])
    with pytest.raises(RenderError, match=r"`tints` to have shape \(1, 3\)"):
        renderer.submit(skel, rot, pos, np.zeros((2, 3), np.float32))


# ----------------------------------------------------------------------------- pixels
def test_known_pose_lands_where_the_camera_maths_says(renderer):
    renderer.floor = renderer.reflection = False
    skel = _figure()
    rot, pos = _pose(skel, [0, 1, 0])
    renderer.submit(skel, rot, pos, RED[None])
    renderer.draw()
    red = _is_red(renderer.read_pixels())
    # Every bone is present at points along it, including close to both of its joints.
    for bone_points in _project(renderer, _segments(skel, pos, [0.12, 0.3, 0.5, 0.7, 0.88])):
        for xy in bone_points:
            assert _near(red, xy), f"no bone pixel near {xy}"
    # And the red area spans exactly the projected joints (bone tips end on the joints).
    joints = _project(renderer, pos[0].astype(np.float64))
    ys, xs = np.nonzero(red)
    lo, hi = joints.min(0), joints.max(0)
    assert abs(xs.min() - lo[0]) <= 3 and abs(xs.max() + 1 - hi[0]) <= 3
    assert abs(ys.min() - lo[1]) <= 3 and abs(ys.max() + 1 - hi[1]) <= 3
    # Between the legs, below the crotch, there is no bone.
    gap = _project(renderer, np.array([[0.0, 0.3, 0.0]]))[0]
    assert not _near(red, gap, radius=2)


def test_moving_the_actor_moves_the_pixels(renderer):
    renderer.floor = renderer.reflection = False
    skel = _figure()
    rot, pos = _pose(skel, [0.6, 1, 0])
    renderer.submit(skel, rot, pos, RED[None])
    renderer.draw()
    red = _is_red(renderer.read_pixels())
    left_of_centre = _project(renderer, np.array([[-0.6, 1.25, 0.0]]))[0]
    right = _project(renderer, np.array([[0.6, 1.25, 0.0]]))[0]
    assert _near(red, right) and not _near(red, left_of_centre, radius=3)


def test_floor_shows_a_checker(renderer):
    renderer.reflection = False
    renderer.floor_tile = 0.25
    renderer.draw()
    img = renderer.read_pixels()[..., :3].astype(np.float64)
    lum = img @ [0.299, 0.587, 0.114]
    row = lum[int(H * 0.9)]
    hi_level, lo_level = np.percentile(row, 90), np.percentile(row, 10)
    assert hi_level - lo_level > 40, "the two checker colours are not distinct"
    bright = row > (hi_level + lo_level) / 2
    runs = np.count_nonzero(np.diff(bright.astype(int)))
    assert runs >= 6, f"expected alternating tiles along the row, got {runs} transitions"
    # Above the horizon there is only the background.
    bg = np.array(renderer.background) * 255
    np.testing.assert_allclose(img[0].mean(0), bg, atol=2)


def test_reflection_is_mirrored_below_the_floor(renderer):
    skel = _figure()
    rot, pos = _pose(skel, [0, 1, 0])
    renderer.submit(skel, rot, pos, RED[None])
    renderer.reflection = False
    renderer.draw()
    without = renderer.read_pixels()[..., :3].astype(np.int32)
    renderer.reflection = True
    renderer.draw()
    with_ = renderer.read_pixels()[..., :3].astype(np.int32)
    diff = (with_[..., 0] - without[..., 0]) > 12  # the red reflection shows through the floor
    assert diff.any()
    mirrored = _segments(skel, pos, [0.3, 0.5, 0.7]).copy()
    mirrored[..., 1] = 2 * renderer.floor_height - mirrored[..., 1]
    xy = _project(renderer, mirrored.reshape(-1, 3))
    inside = xy[(xy[:, 0] >= 1) & (xy[:, 0] < W - 1) & (xy[:, 1] >= 1) & (xy[:, 1] < H - 1)]
    assert len(inside) >= 10
    hits = [_near(diff, p) for p in inside]
    assert np.mean(hits) > 0.9, f"reflection missing at {hits.count(False)} mirrored points"
    # Every changed pixel is below the floor line under the feet (the figure stands on the floor).
    feet_row = _project(renderer, pos[0, [skel.index("shin-1"), skel.index("shin1")]].astype(np.float64))[:, 1].min()
    ys, _ = np.nonzero(diff)
    assert ys.min() >= feet_row - 2
    # The actor itself is unchanged by the reflection.
    red_before = _is_red(without.astype(np.uint8))
    assert np.array_equal(red_before, _is_red(with_.astype(np.uint8)))


def test_empty_scene_has_no_bone_pixels(renderer):
    renderer.draw()
    assert not _is_red(renderer.read_pixels()).any()
    renderer.floor = False
    renderer.draw()
    img = renderer.read_pixels()
    bg = np.round(np.array(renderer.background) * 255)
    assert np.all(np.abs(img[..., :3].astype(int) - bg) <= 1)
    # Submitted then cleared: nothing drawn either.
    skel = _figure()
    rot, pos = _pose(skel, [0, 1, 0])
    renderer.submit(skel, rot, pos, RED[None])
    renderer.clear()
    stats = renderer.draw()
    assert stats.instances == 0 and not _is_red(renderer.read_pixels()).any()


def test_draw_calls_do_not_grow_with_actors(renderer):
    skel = _figure()
    counts = []
    for n in (1, 40):
        renderer.clear()
        rng = np.random.default_rng(n)
        rot, pos = _pose(skel, np.c_[rng.uniform(-2, 2, n), np.ones(n), rng.uniform(-2, 2, n)])
        renderer.submit(skel, rot, pos, np.tile(RED, (n, 1)))
        stats = renderer.draw()
        assert stats.actors == n and stats.instances == n * (skel.n_bones - 1)
        counts.append(stats.draw_calls)
    assert counts == [3, 3]
    renderer.reflection = False
    assert renderer.draw().draw_calls == 2


def test_joint_spheres_add_instances_not_draws(renderer):
    renderer.floor = renderer.reflection = False
    renderer.joints = True
    skel = _figure()
    rot, pos = _pose(skel, [0, 1, 0])
    renderer.submit(skel, rot, pos, RED[None])
    stats = renderer.draw()
    assert stats.instances == 2 * skel.n_bones - 1 and stats.draw_calls == 1
    # A joint sphere covers the hips joint's pixel (drawn darker than the bones).
    hips = _project(renderer, pos[0, :1].astype(np.float64))[0]
    px = renderer.read_pixels()[int(hips[1]), int(hips[0]), :3].astype(int)
    assert px[0] > px[1] + 20 and px[0] > px[2] + 20


def test_screenshot_and_record(renderer, tmp_path):
    from PIL import Image

    skel = _figure()
    rot, pos = _pose(skel, [0, 1, 0])
    renderer.submit(skel, rot, pos, RED[None])
    renderer.draw()
    pixels = renderer.screenshot(tmp_path / "shot.png")
    img = np.asarray(Image.open(tmp_path / "shot.png").convert("RGB"))
    assert img.shape == (H, W, 3)
    np.testing.assert_array_equal(img, pixels[..., :3])
    seen = []

    def update(i):
        seen.append(i)
        renderer.clear()
        p = pos.copy()
        p[..., 0] += 0.2 * i
        renderer.submit(skel, rot, p, RED[None])

    paths = renderer.record(str(tmp_path / "seq" / "f_%03d.png"), 3, update=update, video=tmp_path / "seq.gif",
                            progress=False)
    assert seen == [0, 1, 2] and [p.name for p in paths] == ["f_000.png", "f_001.png", "f_002.png"]
    frames = [np.asarray(Image.open(p).convert("RGB")) for p in paths]
    assert not np.array_equal(frames[0], frames[2])  # the actor moved
    gif = Image.open(tmp_path / "seq.gif")
    assert gif.n_frames == 3


class _FakeBank:
    """The actor-bank contract of systems/simulation.py: live rows [0, n) of capacity buffers."""

    def __init__(self, skel, roots, cap, tints):
        self.skeleton = skel
        self.n = len(roots)
        self.model_rotations = np.zeros((cap, skel.n_bones, 4), np.float32)
        self.model_positions = np.full((cap, skel.n_bones, 3), 0.0, np.float32)
        self.tints = np.zeros((cap, 3), np.float32)
        rot, pos = _pose(skel, roots)
        self.model_rotations[: self.n] = rot
        self.model_positions[: self.n] = pos
        self.tints[: self.n] = tints
        # Dead rows hold a full figure right in view: it must never be drawn.
        dead_rot, dead_pos = _pose(skel, [0.0, 1.0, 0.5])
        self.model_rotations[self.n:] = dead_rot
        self.model_positions[self.n:] = dead_pos
        self.tints[self.n:] = RED


def test_render_system_draws_live_rows_of_every_bank(renderer):
    import esper

    from loci_ecs.systems.render import RenderSystem

    renderer.floor = renderer.reflection = False
    skel = _figure()
    green = np.array([[0.1, 1.0, 0.1]], np.float32)
    blue = np.array([[0.1, 0.2, 1.0]], np.float32)
    sim = type("FakeSim", (), {})()
    sim.banks = [_FakeBank(skel, [[-1.2, 1.0, 0.0]], 4, green), _FakeBank(skel, [[1.2, 1.0, 0.0]], 3, blue)]
    esper.add_processor(RenderSystem(renderer, sim, frame_on_first=False))
    before = renderer.frames_drawn
    esper.process(1 / 60)
    assert renderer.frames_drawn == before + 1 and renderer.stats.actors == 2 and renderer.stats.draw_calls == 1
    img = renderer.read_pixels()[..., :3].astype(int)
    assert not _is_red(img.astype(np.uint8)).any(), "a dead bank row was drawn"
    g = _project(renderer, np.array([[-1.2, 1.25, 0.0]]))[0].astype(int)
    b = _project(renderer, np.array([[1.2, 1.25, 0.0]]))[0].astype(int)
    pg, pb = img[g[1], g[0]], img[b[1], b[0]]
    assert pg[1] > pg[0] + 40 and pb[2] > pb[0] + 40


def test_play_demo_writes_frames(renderer, bvh_dir, tmp_path):
    pytest.importorskip("loci_ecs.io.bvh")
    from loci_ecs.demos.cli import main

    out = tmp_path / "frames"
    rc = main(["play", str(bvh_dir / "accad_Female1_B03_Walk1.bvh"), "--headless", "--frames", "2",
               "--out", str(out), "--width", "160", "--height", "120", "--every", "1"])
    assert rc == 0
    pngs = sorted(out.glob("frame_*.png"))
    assert [p.name for p in pngs] == ["frame_00000.png", "frame_00001.png"]
    from PIL import Image

    img = np.asarray(Image.open(pngs[0]).convert("RGB")).astype(int)
    orange = (img[..., 0] > img[..., 2] + 60)  # the default tint is orange; the floor is grey
    assert orange.sum() > 30


def test_run_scene_headless_writes_frames(_session_renderer, tmp_path):
    from loci_ecs.systems.render import run_scene

    skel = _figure()

    class Sim:
        def __init__(self):
            self.banks = [_FakeBank(skel, [[0.0, 1.0, 0.0]], 2, np.array([[0.1, 1.0, 0.1]], np.float32))]
            self.systems = []

        def add_system(self, processor, at=None):
            self.systems.append(processor)

        def step(self, dt):
            self.banks[0].model_positions[0, :, 0] += 0.05
            for p in self.systems:
                p.process(dt)

    sim = Sim()
    times = []
    rc = run_scene(sim, frames=4, dt=0.1, headless=True, out_dir=tmp_path, every=2, size=(96, 64),
                   on_finish=times.extend)
    assert rc == 0 and len(times) == 4
    assert sorted(p.name for p in tmp_path.glob("*.png")) == ["frame_00000.png", "frame_00002.png", "frame_00003.png"]


def test_headless_play_keeps_the_last_frame_by_default_and_records_mp4(renderer, bvh_dir, shared_data, tmp_path):
    import imageio_ffmpeg

    from loci_ecs.demos.cli import main

    walk = str(bvh_dir / "accad_Female1_B03_Walk1.bvh")
    small = ["--width", "160", "--height", "120"]
    assert main(["play", walk, "--headless", "--out", str(tmp_path / "a"), *small]) == 0
    assert len(list((tmp_path / "a").glob("*.png"))) == 1          # the last frame only, not the whole take
    assert main(["play", walk, "--headless", "--frames", "25", "--every", "10", "--out", str(tmp_path / "b"),
                 "--record", str(tmp_path / "b.mp4"), *small]) == 0
    assert sorted(p.name for p in (tmp_path / "b").glob("*.png")) == \
        ["frame_00000.png", "frame_00010.png", "frame_00020.png", "frame_00024.png"]
    assert imageio_ffmpeg.count_frames_and_secs(str(tmp_path / "b.mp4"))[0] == 25
    asf = shared_data / "asfamc"
    assert main(["play", str(asf / "01.asf"), str(asf / "01_01.amc"), "--headless", "--frames", "2",
                 "--out", str(tmp_path / "c"), *small]) == 0
    assert main(["play", str(asf / "01.asf"), "--headless", "--out", str(tmp_path / "d"), *small]) == 2
