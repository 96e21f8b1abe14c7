"""Numba kernels vs plain numpy/scipy references written here (per actor, per bone loops)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loci_ecs.kernels import (
    HEMISPHERE_EPS, additive_combine, local_to_model_kernel, smooth_sign, wrap_time,
)


def unit(rng, shape):
    q = rng.normal(size=shape + (4,))
    return (q / np.linalg.norm(q, axis=-1, keepdims=True))


def packed(rng, frames=(9, 5, 1), b=4):
    rot = np.concatenate([unit(rng, (f, b)) for f in frames]).astype(np.float32)
    root = rng.normal(size=(rot.shape[0], 3)).astype(np.float32)
    n_frames = np.array(frames, dtype=np.int64)
    offset = np.concatenate([[0], np.cumsum(frames)[:-1]]).astype(np.int64)
    ft = np.array([0.1, 0.25, 0.05])
    return rot, root, offset, n_frames, ft, (n_frames - 1) * ft


def test_wrap_time_loops_and_clamps():
    assert wrap_time(2.5, 1.0, True) == pytest.approx(0.5)
    assert wrap_time(-0.25, 1.0, True) == pytest.approx(0.75)
    assert wrap_time(3.0, 1.0, True) == 0.0
    assert wrap_time(-3.0, 1.0, False) == 0.0
    assert wrap_time(7.0, 1.0, False) == 1.0
    assert wrap_time(5.0, 0.0, True) == 0.0


def test_smooth_sign_is_continuous_and_hard_outside_eps():
    d = np.linspace(-1, 1, 20001)
    s = np.array([smooth_sign(x, 1.0, HEMISPHERE_EPS) for x in d])
    assert np.abs(np.diff(s)).max() <= (d[1] - d[0]) / HEMISPHERE_EPS + 1e-12
    assert np.all(s[d >= HEMISPHERE_EPS] == 1) and np.all(s[d <= -HEMISPHERE_EPS] == -1)
    assert smooth_sign(0.0, 0.0, HEMISPHERE_EPS) == 1.0  # empty accumulator
    assert smooth_sign(0.05, 4.0, 0.1) == pytest.approx(0.25)  # uses the normalised dot (|acc| = 2)


def ref_blend(samples, roots, weights, rest, rest_root, fill, eps):
    """Per actor, per bone loops: smooth sign, per-bone weights, skip <= 0, rest fill, normalise."""
    k, n, b, _ = samples.shape
    out = np.zeros((n, b, 4))
    out_root = np.zeros((n, 3))
    for a in range(n):
        racc = np.zeros(3)
        for j in range(b):
            acc = np.zeros(4)
            ws = 0.0
            for t in range(k):
                w = float(weights[t, a, j])
                if w <= 0:
                    continue
                q = samples[t, a, j].astype(float)
                n2 = acc @ acc
                s = 1.0 if n2 <= 1e-30 else float(np.clip((acc @ q) / (eps * math.sqrt(n2)), -1, 1))
                acc = acc + w * s * q
                ws += w
                if j == 0:
                    racc += w * roots[t, a]
            if ws < fill:
                n2 = acc @ acc
                s = 1.0 if n2 <= 1e-30 else float(np.clip((acc @ rest[j]) / (eps * math.sqrt(n2)), -1, 1))
                acc = acc + (fill - ws) * s * rest[j]
            out[a, j] = acc / np.linalg.norm(acc)
            if j == 0:
                w0 = max(ws, fill)
                out_root[a] = (racc + max(fill - ws, 0.0) * rest_root) / w0
    return out, out_root


def test_local_to_model_kernel_matches_scipy_per_actor():
    rng = np.random.default_rng(4)
    parents = np.array([-1, 0, 1, 2, 1, 4, 0], dtype=np.int32)
    b = parents.size
    n = 51  # odd: the last actor runs alone (the kernel pairs actors)
    offsets = rng.normal(size=(b, 3)).astype(np.float32)
    local = unit(rng, (n, b)).astype(np.float32)
    root = rng.normal(size=(n, 3)).astype(np.float32)
    wpos = rng.normal(size=(n, 3)).astype(np.float32) * 5
    wyaw = rng.uniform(-4, 4, n).astype(np.float32)
    mrot = np.zeros((n, b, 4), np.float32)
    mpos = np.zeros((n, b, 3), np.float32)
    local_to_model_kernel(parents, offsets, local, root, wpos, wyaw, mrot, mpos)
    for a in range(n):
        world = Rotation.from_rotvec([0.0, float(wyaw[a]), 0.0])
        rots = [None] * b
        pos = np.zeros((b, 3))
        for j in range(b):
            r = Rotation.from_quat(local[a, j].astype(float))
            if parents[j] < 0:
                rots[j] = world * r
                pos[j] = wpos[a] + world.apply(root[a].astype(float))
            else:
                p = parents[j]
                rots[j] = rots[p] * r
                pos[j] = pos[p] + rots[p].apply(offsets[j].astype(float))
            q = rots[j].as_quat()
            assert min(np.abs(mrot[a, j] - q).max(), np.abs(mrot[a, j] + q).max()) < 2e-5
        np.testing.assert_allclose(mpos[a], pos, atol=5e-5)
    # +Z turns towards +X under a positive yaw
    z = np.zeros((1, 1, 3), np.float32)
    one = np.array([[[0, 0, 0, 1]]], np.float32)
    p = np.zeros((1, 1, 3), np.float32)
    local_to_model_kernel(np.array([-1], np.int32), np.zeros((1, 3), np.float32), one,
                          np.array([[0, 0, 1]], np.float32), np.zeros((1, 3), np.float32),
                          np.array([np.pi / 2], np.float32), np.zeros((1, 1, 4), np.float32), p)
    np.testing.assert_allclose(p[0, 0], [1, 0, 0], atol=1e-6)
    del z


def test_translated_local_to_model_equals_the_plain_kernel_with_each_actors_offsets():
    """The translated kernel (actors paired like the plain one, an odd last actor alone) against
    the scipy-checked plain kernel run per actor, with that actor's translations as its offsets."""
    from loci_ecs.kernels import local_to_model_translated_kernel

    rng = np.random.default_rng(5)
    parents = np.array([-1, 0, 1, 2, 1, 4, 0], dtype=np.int32)
    b, n = parents.size, 7
    offsets = rng.normal(size=(b, 3)).astype(np.float32)
    slot = np.array([-1, 0, -1, 1, -1, -1, 2], np.int32)  # bones 1, 3 and 6 have translation tracks
    trans = rng.normal(size=(n, 3, 3)).astype(np.float32)
    local = unit(rng, (n, b)).astype(np.float32)
    root = rng.normal(size=(n, 3)).astype(np.float32)
    wpos = rng.normal(size=(n, 3)).astype(np.float32)
    wyaw = rng.uniform(-4, 4, n).astype(np.float32)
    mrot, mpos = np.zeros((n, b, 4), np.float32), np.zeros((n, b, 3), np.float32)
    local_to_model_translated_kernel(parents, offsets, slot, trans, local, root, wpos, wyaw, mrot, mpos)
    for a in range(n):
        own = offsets.copy()
        own[slot >= 0] = trans[a, slot[slot >= 0]]
        r1, p1 = np.zeros((1, b, 4), np.float32), np.zeros((1, b, 3), np.float32)
        local_to_model_kernel(parents, own, local[a:a + 1], root[a:a + 1], wpos[a:a + 1], wyaw[a:a + 1], r1, p1)
        np.testing.assert_array_equal(mrot[a], r1[0])
        np.testing.assert_array_equal(mpos[a], p1[0])


def test_additive_combine_matches_scipy():
    rng = np.random.default_rng(5)
    n, b = 40, 6
    base = unit(rng, (n, b)).astype(np.float32)
    delta = unit(rng, (n, b)).astype(np.float32)
    ref = unit(rng, (b,)).astype(np.float32)
    base_root = rng.normal(size=(n, 3)).astype(np.float32)
    delta_root = rng.normal(size=(n, 3)).astype(np.float32)
    ref_root = rng.normal(size=3).astype(np.float32)
    alpha = rng.uniform(0, 1.5, n).astype(np.float32)
    group_on = np.ones((n, 3), np.uint8)
    group_on[3, 2] = 0  # delta off: base untouched
    out = base.copy()
    out_root = base_root.copy()
    additive_combine(n, 1, 2, group_on, alpha, ref, ref_root, out, out_root, delta, delta_root)
    for a in range(n):
        if a == 3:
            assert np.array_equal(out[a], base[a])
            continue
        d = (Rotation.from_quat(ref.astype(float)).inv() * Rotation.from_quat(delta[a].astype(float))).as_rotvec()
        want = (Rotation.from_quat(base[a].astype(float)) * Rotation.from_rotvec(alpha[a] * d)).as_quat()
        err = np.minimum(np.abs(out[a] - want).max(-1), np.abs(out[a] + want).max(-1))
        assert err.max() < 2e-5
        np.testing.assert_allclose(out_root[a], base_root[a] + alpha[a] * (delta_root[a] - ref_root), atol=2e-5)


def test_parallel_kernels_match_serial_bit_for_bit():
    """The *_parallel variants split rows over threads; results must not depend on it."""
    import numba

    from loci_ecs.animtree import Blend, Clip, Tree, compile_tree
    from loci_ecs.kernels import local_to_model_kernel, local_to_model_kernel_parallel
    from loci_ecs.motion import ClipLibrary, SampledClip
    from loci_ecs.skeleton import Skeleton
    from loci_ecs.threads import set_threads

    rng = np.random.default_rng(11)
    b, n = 9, 2000
    parents = np.array([-1, 0, 1, 2, 0, 4, 0, 6, 7], np.int32)
    skel = Skeleton([f"j{i}" for i in range(b)], parents, rng.normal(size=(b, 3)))
    def clip():
        q = rng.normal(size=(20, b, 4))
        return SampledClip(1 / 30, q / np.linalg.norm(q, axis=-1, keepdims=True), rng.normal(size=(20, 3)))
    lib = ClipLibrary(skel, {"a": clip(), "b": clip()})
    t = compile_tree(Tree(Blend((Clip("a", start="p"), Clip("b")), weights="w"), params={"p": 0.0, "w": (0.5, 0.5)}),
                     lib)
    outs = []
    for threads in (1, 2):
        set_threads(threads)
        st = t.new_state(n)
        st.params[:, t.param_slice("p")] = rng.uniform(0, 0.6, (n, 1)) if threads == 1 else outs[0][2]
        st.params[:, t.param_slice("w")] = [0.3, 0.7]
        st.restart_rows(np.arange(n))
        rot = np.zeros((n, b, 4), np.float32)
        root = np.zeros((n, 3), np.float32)
        t.advance(st, n, 1 / 60)
        t.update_weights(st, n)
        t.blend(st, n, rot, root)
        outs.append((rot, root, st.params[:, t.param_slice("p")].copy()))
    set_threads(numba.config.NUMBA_NUM_THREADS)
    np.testing.assert_array_equal(outs[0][0], outs[1][0])
    np.testing.assert_array_equal(outs[0][1], outs[1][1])
    args = (parents, skel.rest_offsets.astype(np.float32), outs[0][0], outs[0][1],
            rng.normal(size=(n, 3)).astype(np.float32), rng.uniform(-3, 3, n).astype(np.float32))
    r1, p1 = np.zeros((n, b, 4), np.float32), np.zeros((n, b, 3), np.float32)
    r2, p2 = np.zeros_like(r1), np.zeros_like(p1)
    local_to_model_kernel(*args, r1, p1)
    local_to_model_kernel_parallel(*args, r2, p2)
    np.testing.assert_array_equal(r1, r2)
    np.testing.assert_array_equal(p1, p2)


@pytest.mark.parametrize("b", [9, 16])
def test_vectorised_clip_blend_matches_the_per_bone_reference_in_and_out_of_the_fade_zone(b):
    """The template's clip-term fast path (component-major, bones padded to 8, hard sign in the
    vector loop and fade-zone bones redone one by one) against ref_blend on nlerped samples."""
    from loci_ecs.animtree import Blend, Clip, Tree, compile_tree
    from loci_ecs.kernels.sampling import frame_pair
    from loci_ecs.motion import ClipLibrary, SampledClip
    from loci_ecs.skeleton import Skeleton

    rng = np.random.default_rng(b)
    n = 1500
    parents = np.array([-1] + [0] * (b - 1), np.int32)
    skel = Skeleton([f"j{i}" for i in range(b)], parents, rng.normal(size=(b, 3)))
    lib = ClipLibrary(skel, {nm: SampledClip(1 / 30, unit(rng, (13, b)), rng.normal(size=(13, 3))) for nm in "ab"})
    tpl = compile_tree(Tree(Blend((Clip("a", start="p"), Clip("b", start="q")), weights="w"),
                            params={"p": 0.0, "q": 0.0, "w": (0.5, 0.5)}), lib)
    st = tpl.new_state(n)
    dur = float(lib.duration[0])
    st.params[:, tpl.param_slice("p")] = rng.uniform(0, dur, (n, 1))
    st.params[:, tpl.param_slice("q")] = rng.uniform(0, dur, (n, 1))
    x = rng.uniform(0.05, 0.95, n)
    st.params[:, tpl.param_slice("w")] = np.stack([1 - x, x], 1)
    st.restart_rows(np.arange(n))
    tpl.update_weights(st, n)
    rot = np.zeros((n, b, 4), np.float32)
    root = np.zeros((n, 3), np.float32)
    tpl.blend(st, n, rot, root)
    samples = np.zeros((2, n, b, 4))
    roots = np.zeros((2, n, 3))
    for leaf in range(2):
        c = int(tpl.leaf_clip[leaf])
        o = int(lib.offset[c])
        for a in range(n):
            i0, i1, u = frame_pair(st.time[a, leaf], lib.duration[c], True, lib.n_frames[c], lib.frame_time[c])
            q = (1 - u) * lib.rotations[o + i0].astype(float) + u * lib.rotations[o + i1].astype(float)
            samples[leaf, a] = q / np.linalg.norm(q, axis=-1, keepdims=True)
            roots[leaf, a] = (1 - u) * lib.root_positions[o + i0] + u * lib.root_positions[o + i1]
    weights = np.broadcast_to(st.term_w[:n, :2].T[:, :, None], (2, n, b))
    want, want_root = ref_blend(samples, roots, weights, lib.rest_rotations.astype(float), lib.rest_root, 1e-3,
                                HEMISPHERE_EPS)
    err = np.minimum(np.abs(rot - want).max(-1), np.abs(rot + want).max(-1))
    assert err.max() < 1e-6, err.max()
    np.testing.assert_allclose(root, want_root, atol=1e-5)
    acc = weights[0, :, :, None] * samples[0]  # the accumulator before the second term
    d = np.einsum("abk,abk->ab", acc, samples[1])
    fade = np.abs(d) < HEMISPHERE_EPS * np.linalg.norm(acc, axis=-1)
    assert fade.sum() > 20  # the second pass ran for some bones
