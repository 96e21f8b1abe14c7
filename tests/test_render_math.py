"""Camera and instance maths of the renderer, without GL: checked against independent references
(scipy Rotation, per-actor Python loops, the textbook gluPerspective / gluLookAt definitions)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loci_ecs.fk import local_to_model
from loci_ecs.render.camera import OrbitCamera, look_at, perspective, project_points
from loci_ecs.render.instances import FLOATS_PER_INSTANCE, JOINT_DARKEN, build_bone_geometry, write_instances
from loci_ecs.skeleton import BonePose, Skeleton, SkeletonBuilder


def _chain_skeleton() -> Skeleton:
    b = SkeletonBuilder("hips", BonePose(offset=(0, 1.0, 0)))
    sp = b.add_bone(b.root(), "spine", BonePose(offset=(0, 0.5, 0)))
    b.add_bone(sp, "head", BonePose(offset=(0.0, 0.3, 0.1)))
    b.add_bone(sp, "arm", BonePose(offset=(0.4, 0.0, 0.0)))
    b.add_bone(b.root(), "marker", BonePose(offset=(0.0, 0.0, 0.0)))  # zero length: not drawn
    th = b.add_bone(b.root(), "thigh", BonePose(offset=(0.1, -0.45, 0.02)))
    b.add_bone(th, "shin", BonePose(offset=(0.0, -0.45, -0.03)))
    return b.build()


# ----------------------------------------------------------------------------- invalid inputs first
def test_bad_camera_arguments_are_named():
    with pytest.raises(ValueError, match="fov_y_deg"):
        perspective(0.0, 1.0, 0.1, 10.0)
    with pytest.raises(ValueError, match="near < far"):
        perspective(45.0, 1.0, 1.0, 0.5)
    with pytest.raises(ValueError, match="differ"):
        look_at((1, 2, 3), (1, 2, 3))
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 3\)"):
        project_points(np.zeros((2, 2)), np.eye(4), np.eye(4), 10, 10)


def test_bad_instance_inputs_are_named():
    skel = _chain_skeleton()
    geo = build_bone_geometry(skel)
    B = skel.n_bones
    rot = np.zeros((2, B, 4), np.float32)
    pos = np.zeros((2, B, 3), np.float32)
    tints = np.zeros((2, 3), np.float32)
    out = np.zeros((2 * geo.per_actor, FLOATS_PER_INSTANCE), np.float32)
    with pytest.raises(ValueError, match=r"`positions` to have shape \(2, 7, 3\)"):
        write_instances(geo, rot, pos[:1], tints, out)
    with pytest.raises(ValueError, match=r"`tints` to have shape \(2, 3\)"):
        write_instances(geo, rot, pos, tints[:, :2], out)
    with pytest.raises(ValueError, match="C-contiguous float32"):
        write_instances(geo, rot, pos, tints, out.astype(np.float64))
    with pytest.raises(ValueError, match="C-contiguous float32"):
        write_instances(geo, rot, pos, tints, out[:-1])
    with pytest.raises(ValueError, match="thickness"):
        build_bone_geometry(skel, thickness=0.0)


# ----------------------------------------------------------------------------- camera
def test_perspective_matches_glu_definition():
    fov, aspect, near, far = 60.0, 1.5, 0.5, 80.0
    P = perspective(fov, aspect, near, far)
    # A point on the near plane at the top edge of the field of view maps to NDC (0, 1, -1).
    top = near * math.tan(math.radians(fov / 2))
    clip = P @ np.array([0.0, top, -near, 1.0])
    np.testing.assert_allclose(clip[:3] / clip[3], [0.0, 1.0, -1.0], atol=1e-12)
    right = far * math.tan(math.radians(fov / 2)) * aspect
    clip = P @ np.array([right, 0.0, -far, 1.0])
    np.testing.assert_allclose(clip[:3] / clip[3], [1.0, 0.0, 1.0], atol=1e-12)


def test_look_at_is_a_rigid_transform_putting_target_ahead():
    rng = np.random.default_rng(3)
    for _ in range(20):
        eye, target = rng.normal(size=3) * 5, rng.normal(size=3)
        V = look_at(eye, target)
        np.testing.assert_allclose(V[:3, :3] @ V[:3, :3].T, np.eye(3), atol=1e-12)
        assert np.linalg.det(V[:3, :3]) == pytest.approx(1.0)
        np.testing.assert_allclose(V @ np.append(eye, 1), [0, 0, 0, 1], atol=1e-12)
        t = V @ np.append(target, 1)
        np.testing.assert_allclose(t[:3], [0, 0, -np.linalg.norm(target - eye)], atol=1e-9)
        # World up stays up on screen (camera's y axis has positive world-Y component).
        assert V[1, 1] >= 0


def test_project_points_against_a_hand_pinhole():
    w, h = 320, 200
    cam = OrbitCamera(target=np.array([0.0, 1.0, 0.0]), yaw=0.0, pitch=0.0, distance=4.0, fov_y=50.0)
    V, P = cam.view_matrix(), cam.projection_matrix(w / h)
    np.testing.assert_allclose(cam.eye, [0.0, 1.0, 4.0], atol=1e-12)
    pts = np.array([[0.0, 1.0, 0.0], [0.5, 1.5, 0.0], [-1.0, 0.2, 1.0]])
    px, depth = project_points(pts, V, P, w, h)
    f = (h / 2) / math.tan(math.radians(25.0))  # focal length in pixels
    for p, got in zip(pts, px):
        z = 4.0 - p[2]  # distance in front of the camera
        expect = (w / 2 + f * p[0] / z, h / 2 - f * (p[1] - 1.0) / z)
        np.testing.assert_allclose(got, expect, atol=1e-9)
    assert np.all((depth > -1) & (depth < 1))
    behind, _ = project_points(np.array([[0.0, 1.0, 10.0]]), V, P, w, h)
    assert np.all(np.isnan(behind))


def test_orbit_camera_controls():
    cam = OrbitCamera(target=np.array([1.0, 0.0, -2.0]), yaw=90.0, pitch=30.0, distance=10.0)
    np.testing.assert_allclose(np.linalg.norm(cam.eye - cam.target), 10.0)
    assert cam.eye[0] > cam.target[0]  # yaw 90: camera on +X
    assert cam.eye[1] == pytest.approx(10 * math.sin(math.radians(30)))
    cam.orbit(10.0, 100.0)
    assert cam.yaw == pytest.approx(100.0) and cam.pitch == pytest.approx(89.0)
    near, far = cam.near, cam.far
    cam.zoom(0.5)
    assert cam.distance == pytest.approx(5.0) and cam.near == pytest.approx(near / 2) and cam.far == pytest.approx(far / 2)
    before = cam.target.copy()
    right = cam.view_matrix()[0, :3]
    cam.pan(0.1, 0.0)
    np.testing.assert_allclose(cam.target - before, 0.1 * 5.0 * right, atol=1e-12)


@pytest.mark.parametrize("unit", [0.01, 1.0, 100.0, 2.54])
def test_frame_fits_any_unit(unit):
    rng = np.random.default_rng(7)
    pts = (rng.uniform(-1, 1, size=(200, 3)) * [3, 1, 2] + [5, 1, -4]) * unit
    w, h = 1280, 720
    cam = OrbitCamera(yaw=35.0, pitch=25.0)
    cam.frame(pts.min(0), pts.max(0), aspect=w / h)
    px, depth = project_points(pts, cam.view_matrix(), cam.projection_matrix(w / h), w, h)
    assert np.all((px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h))
    assert np.all((depth > -1) & (depth < 1))  # inside near/far too
    span = px.max(0) - px.min(0)
    assert span.max() > 0.25 * min(w, h)  # and not a speck in the middle


# ----------------------------------------------------------------------------- bone geometry
def test_bone_geometry_spheroid_touches_both_joints():
    skel = _chain_skeleton()
    geo = build_bone_geometry(skel, thickness=0.3)
    assert skel.names[0] not in [skel.names[b] for b in geo.bones]
    assert skel.index("marker") not in geo.bones  # zero-length offset skipped
    np.testing.assert_array_equal(geo.bone_parents, skel.parents[geo.bones])
    for k, b in enumerate(geo.bones):
        off = skel.rest_offsets[b]
        L = np.linalg.norm(off)
        A, c = geo.local[k, :, :3].astype(np.float64), geo.local[k, :, 3].astype(np.float64)
        np.testing.assert_allclose(A @ [1, 0, 0] + c, off, atol=1e-6)  # tip at the child joint
        np.testing.assert_allclose(A @ [-1, 0, 0] + c, 0.0, atol=1e-6)  # tail at the parent joint
        s = np.linalg.svd(A, compute_uv=False)
        np.testing.assert_allclose(np.sort(s), np.sort([L / 2, 0.15 * L, 0.15 * L]), rtol=1e-5)


def _reference_instances(skel, geo, rot, pos, tints):
    """Plain per-actor, per-bone loops with scipy rotations."""
    n = rot.shape[0]
    out = np.zeros((n * geo.per_actor, 16))
    for a in range(n):
        for k, (b, p) in enumerate(zip(geo.bones, geo.bone_parents)):
            R = Rotation.from_quat(rot[a, p].astype(np.float64)).as_matrix()
            A = R @ geo.local[k, :, :3]
            c = pos[a, p] + R @ geo.local[k, :, 3]
            row = a * geo.per_actor + k
            out[row, :12] = np.hstack([A, c[:, None]]).ravel()
            out[row, 12:] = [*tints[a], 1.0]
        for jj, j in enumerate(geo.joints):
            row = a * geo.per_actor + len(geo.bones) + jj
            out[row, :12] = np.hstack([np.eye(3) * geo.joint_radius[jj], pos[a, j][:, None]]).ravel()
            out[row, 12:] = [*(tints[a] * JOINT_DARKEN), 1.0]
    return out


@pytest.mark.parametrize("joints", [False, True])
def test_write_instances_matches_scipy_per_actor_loop(joints):
    rng = np.random.default_rng(11)
    skel = _chain_skeleton()
    geo = build_bone_geometry(skel, joints=joints)
    n, B = 9, skel.n_bones
    rot = Rotation.random(n * B, random_state=5).as_quat().reshape(n, B, 4).astype(np.float32)
    pos = rng.normal(size=(n, B, 3)).astype(np.float32)
    tints = rng.uniform(size=(n, 3)).astype(np.float32)
    out = np.full((n * geo.per_actor, FLOATS_PER_INSTANCE), np.nan, np.float32)
    got = write_instances(geo, rot, pos, tints, out)
    assert got is out
    np.testing.assert_allclose(out, _reference_instances(skel, geo, rot, pos, tints), atol=2e-5)


def test_instances_follow_forward_kinematics():
    """With a real FK pose, each bone's tip lands on its child joint (rest-length offsets)."""
    rng = np.random.default_rng(2)
    skel = _chain_skeleton()
    geo = build_bone_geometry(skel)
    n, B = 5, skel.n_bones
    local = Rotation.random(n * B, random_state=9).as_quat().reshape(n, B, 4)
    mr, mp = local_to_model(skel, local, None, rng.normal(size=(n, 3)) * 10)
    out = np.empty((n * geo.per_actor, 16), np.float32)
    write_instances(geo, mr.astype(np.float32), mp.astype(np.float32), np.ones((n, 3), np.float32), out)
    m = out.reshape(n, geo.per_actor, 16)[:, : geo.bones.size, :12].reshape(n, -1, 3, 4).astype(np.float64)
    tip = m[..., :3] @ np.array([1.0, 0, 0]) + m[..., 3]
    tail = m[..., :3] @ np.array([-1.0, 0, 0]) + m[..., 3]
    np.testing.assert_allclose(tip, mp[:, geo.bones], atol=1e-4)
    np.testing.assert_allclose(tail, mp[:, geo.bone_parents], atol=1e-4)


def test_write_instances_into_a_slice_leaves_the_rest():
    skel = _chain_skeleton()
    geo = build_bone_geometry(skel)
    n, B = 3, skel.n_bones
    rot = np.zeros((n, B, 4), np.float32)
    rot[..., 3] = 1
    big = np.full((10 + n * geo.per_actor, 16), -7.0, np.float32)
    write_instances(geo, rot, np.zeros((n, B, 3), np.float32), np.ones((n, 3), np.float32), big[10:])
    assert np.all(big[:10] == -7.0) and not np.any(big[10:] == -7.0)
    empty = np.zeros((0, 16), np.float32)
    assert write_instances(geo, rot[:0], np.zeros((0, B, 3), np.float32), np.zeros((0, 3), np.float32), empty) is empty
