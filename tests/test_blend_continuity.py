"""Continuity of blending across the quaternion hemisphere boundary (dot = 0).

A blend weight is swept slowly from clip A to clip B while the playhead also advances. In clip
B some bones rotate through 180 degrees away from clip A (so ``dot(a, b)`` crosses 0 during the
sweep), others stay within 120 degrees. The "ideal step" is the mean angular step of the bone over
the sweep (its path length / number of steps); the largest step must stay within a few times
that. The same sweep with a hard sign (``eps -> 0``) jumps by a large angle in one step.
"""

from __future__ import annotations

import numpy as np
import pytest

from loci_ecs.animtree import Blend, Clip, Tree, compile_tree, evaluate
from loci_ecs.math import quat_from_axis_angle
from loci_ecs.motion import ClipLibrary, SampledClip
from loci_ecs.skeleton import Skeleton

STEPS = 3000
# per bone: (start, end) angle of clip B's rotation in degrees (clip A is the identity)
SWEEPS = [(0.0, 0.0), (150.0, 210.0), (170.0, 190.0), (0.0, 120.0), (178.0, 182.0)]


def _setup(eps=None):
    b = len(SWEEPS)
    skel = Skeleton([f"b{i}" for i in range(b)], [-1] + [0] * (b - 1), np.ones((b, 3)))
    frames = 241
    ang = np.deg2rad(np.array([np.linspace(s, e, frames) for s, e in SWEEPS]).T)  # (F, B)
    axes = np.random.default_rng(0).normal(size=(b, 3))
    qb = quat_from_axis_angle(np.broadcast_to(axes, (frames, b, 3)), ang)
    qa = np.zeros((2, b, 4))
    qa[..., 3] = 1.0
    lib = ClipLibrary(skel, {"a": SampledClip(1.0, qa, np.zeros((2, 3))),
                             "b": SampledClip(1.0 / 60.0, qb, np.zeros((frames, 3)))}, root_motion=False)
    tpl = compile_tree(Tree(Blend((Clip("a", loop=False), Clip("b", loop=False)), "w"), {"w": (1.0, 0.0)}), lib)
    if eps is not None:
        tpl.hemisphere_eps = eps
    return lib, tpl


def sweep(eps=None):
    lib, tpl = _setup(eps)
    state = tpl.new_state(1)
    out = np.zeros((1, lib.n_bones, 4), np.float32)
    root = np.zeros((1, 3), np.float32)
    dur_b = float(lib.duration[1])
    dt = dur_b / STEPS
    poses = []
    for k in range(STEPS + 1):
        w = 0.25 + 0.5 * k / STEPS
        state.params[0, tpl.param_slice("w")] = (1.0 - w, w)
        evaluate(tpl, state, 1, dt if k else 0.0, out, root)
        poses.append(out[0].astype(np.float64).copy())
    poses = np.array(poses)
    d = np.abs(np.sum(poses[1:] * poses[:-1], -1)).clip(0.0, 1.0)
    steps = 2.0 * np.arccos(d)  # (STEPS, B) angular step per bone, radians
    return poses, steps


def _ratios(steps):
    mean = steps.mean(0)
    return np.where(mean > 1e-9, steps.max(0) / np.maximum(mean, 1e-12), 0.0)


def test_dot_really_crosses_zero_in_the_sweep():
    lib, _ = _setup()
    qb = lib.rotations[lib.frames("b")]
    d = qb[:, 1, 3]  # dot with the identity
    assert d.min() < -0.2 and d.max() > 0.2


def test_smooth_sign_blend_never_jumps():
    _, steps = sweep()
    ratios = _ratios(steps)
    assert np.all(ratios[1:] <= 4.0), ratios
    assert steps.max() < np.deg2rad(1.0)  # no step bigger than a degree over 3000 steps


def test_hard_sign_blend_fails_the_same_test():
    _, steps = sweep(eps=1e-12)
    ratios = _ratios(steps)
    crossing = [1, 2, 4]
    assert np.all(ratios[crossing] > 50.0), ratios
    assert steps[:, crossing].max() > np.deg2rad(60.0)
    assert ratios[3] <= 4.0  # the bone that never crosses is smooth either way


@pytest.mark.parametrize("eps,limit", [(0.05, 6.0), (0.2, 4.0)])
def test_continuity_holds_for_other_eps(eps, limit):
    # a narrower zone turns faster inside it (the swing through the boundary is ~1/eps steeper)
    _, steps = sweep(eps)
    assert np.all(_ratios(steps)[1:] <= limit)


def test_synced_blend_stays_continuous_while_its_weights_and_cycle_rate_change():
    """Synced looping leaves: the sweep also changes the group's rate; playheads and pose stay smooth."""
    lib, _ = _setup()
    tpl = compile_tree(Tree(Blend((Clip("a"), Clip("b")), "w"), {"w": (1.0, 0.0)}), lib)
    assert tpl.n_sync == 1
    state = tpl.new_state(1)
    out = np.zeros((1, lib.n_bones, 4), np.float32)
    root = np.zeros((1, 3), np.float32)
    dt = 1.0 / STEPS
    poses, times = [], []
    for k in range(STEPS + 1):
        w = 0.25 + 0.5 * k / STEPS
        state.params[0, tpl.param_slice("w")] = (1.0 - w, w)
        evaluate(tpl, state, 1, dt if k else 0.0, out, root)
        poses.append(out[0].astype(np.float64).copy())
        times.append(state.time[0].copy())
    times = np.array(times)
    assert times[-1, 1] < lib.duration[1]  # one pass of b, no loop wrap inside the sweep
    dur = lib.duration
    rate = np.diff(times, axis=0) / dt  # clip seconds per second, per leaf
    # both leaves advance at the group's rate times their own duration (one segment each: no markers)
    np.testing.assert_allclose(rate[:, 0] / dur[0], rate[:, 1] / dur[1], rtol=1e-6)
    assert np.abs(np.diff(rate, axis=0)).max() < 1e-2  # the rate changes smoothly with the weights
    poses = np.array(poses)
    d = np.abs(np.sum(poses[1:] * poses[:-1], -1)).clip(0.0, 1.0)
    steps = 2.0 * np.arccos(d)
    assert np.all(_ratios(steps)[1:] <= 4.0) and steps.max() < np.deg2rad(1.0)
