"""The keyboard prototype on terrain (demos/prototype.py ``--terrain`` / ``--ik``), without a renderer.

The scripted run (idle, walk, turn, a jump at 2 s) on hills with IK is checked against the same
script on today's flat floor without IK: in every frame where a foot is in contact, its ankle's
height above the terrain must match its height above the flat floor within 2 cm (the feet stand
on the surface), and the head must aim at the camera point. ``--ik off`` (ground following only,
no solve) is the negative control: its ankles miss the surface by several cm and its head looks
straight ahead.
"""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from loci_ecs.demos import prototype
from loci_ecs.math import quat_rotate

FPS = 30.0
SECONDS = 3.5
CAMERA = np.array([6.0, 1.7, 8.0])  # ahead and to the left of the walk, inside the look-at cone


def _record(argv: list[str]):
    """(ankle world positions (T, 2, 3), contact flags (T, 2) or None, head forward (T, 3),
    head positions (T, 3), terrain or None) of the scripted run with ``argv``."""
    p = argparse.ArgumentParser()
    prototype.add_arguments(p)
    args = p.parse_args(argv + ["--no-render", "--quiet"])
    proto = prototype.Prototype(verbose=False)
    demo_ik = prototype.attach_terrain(proto, args, proto.scripted_step)
    step = proto.scripted_step
    if demo_ik is not None:
        demo_ik.ik.camera[:] = CAMERA  # what the renderer's eye does each frame in the window / headless
        step = demo_ik.step
    sk = proto.skeleton
    feet = [sk.index("LeftFoot"), sk.index("RightFoot")]
    head = sk.index("Head")
    pose = proto.sim.pose(proto.actor)
    frames = int(SECONDS * FPS)
    ankle = np.empty((frames, 2, 3))
    contact = np.zeros((frames, 2), bool)
    fwd = np.empty((frames, 3))
    head_pos = np.empty((frames, 3))
    for i in range(frames):
        step(1.0 / FPS)
        ankle[i] = pose.model_positions[feet]
        head_pos[i] = pose.model_positions[head]
        fwd[i] = quat_rotate(pose.model_rotations[head], np.array([0.0, 0.0, 1.0]))  # the rig's forward: +Z
        if demo_ik is not None:
            contact[i] = proto.sim.field(proto.actor, "ik_contact")
    return ankle, contact, fwd, head_pos, None if demo_ik is None else demo_ik.terrain


@pytest.fixture(scope="module")
def flat():
    return _record([])


def _ankle_error(run, flat_run):
    ankle, contact, _, _, terrain = run
    above = ankle[..., 1] - terrain.height(ankle.reshape(-1, 3)).reshape(ankle.shape[:2])
    err = np.abs(above - flat_run[0][..., 1])
    assert contact.sum() > 60  # the walk has contact phases on both feet
    return float(err[contact].max())


def _head_angle(run):
    _, _, fwd, head_pos, _ = run
    want = CAMERA - head_pos
    want /= np.linalg.norm(want, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(fwd * want, axis=1), -1.0, 1.0)))


def test_prototype_on_hills_plants_feet_and_looks_at_the_camera(flat):
    on = _record(["--terrain", "hills"])
    off = _record(["--terrain", "hills", "--ik", "off"])
    assert np.all(np.isfinite(on[0]))
    # the base follows the hills in both (the terrain is not flat where the character walks)
    h = on[4].height(on[0].reshape(-1, 3))
    assert np.ptp(h) > 0.05
    # feet on the surface: the ankle stays at its flat-floor height above the terrain
    assert _ankle_error(on, flat) < 0.02
    assert _ankle_error(off, flat) > 0.03  # without the solve the planted feet float or sink
    # the head turns toward the camera point (after the first second: the look-at eases in)
    a_on, a_off = _head_angle(on)[int(FPS):], _head_angle(off)[int(FPS):]
    assert a_on.max() < 5.0
    assert a_off.mean() > a_on.mean() + 15.0


def test_no_terrain_is_todays_prototype(flat):
    """Without --terrain there is no IK stage: nothing moves the character off the flat floor."""
    ankle = flat[0]
    assert flat[4] is None
    assert abs(ankle[..., 1].min() - 0.065) < 0.01  # the ankle's rest height above y = 0 (sole on the floor)
