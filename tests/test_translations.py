"""Per-bone translation tracks (6-channel joints) through the ECS path, and the motion root.

References are independent of the run-time kernels: ``loci_ecs.forward_kinematics`` on the loaded
file (numpy FK of the file's own channels), and a plain per-bone Python loop with scipy rotations
for blends and additives.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loci_ecs import forward_kinematics
from loci_ecs.animtree import Additive, Blend, Clip, Tree
from loci_ecs.contacts import skeleton_size
from loci_ecs.errors import LociKeyError, LociValueError
from loci_ecs.io import load_bvh
from loci_ecs.motion import ClipLibrary
from loci_ecs.motion.library import detect_motion_root
from loci_ecs.systems.simulation import Simulation

# files whose non-root position channels leave the OFFSETs (swat_namespaced_6ch repeats its OFFSETs)
SIX_CHANNEL = ("bandai_dataset-2_walk_normal_001.bvh", "truebones_elephant_idle1_6ch.bvh",
               "cmu_motorcycle_noEndSite.bvh")
B1_BYTES_PER_ACTOR = 1567  # the B1 figure before translation tracks (and sync groups) existed


def _frames(n: int) -> list[int]:
    return sorted({0, n // 3, (2 * n) // 3, n - 1})


def _world(sim: Simulation, e: int, t: float) -> np.ndarray:
    sim.seek(e, t)
    sim.step(0.0)
    return np.array(sim.pose(e).model_positions, dtype=np.float64)


def test_every_corpus_file_plays_like_forward_kinematics(bvh_dir):
    """One actor per file through the real Simulation (root motion off) == FK of the file."""
    files = sorted(bvh_dir.glob("*.bvh"))
    assert len(files) > 50
    worst = {}
    for path in files:
        mocap = load_bvh(path)
        sk, clip = mocap.skeleton, mocap.clip
        sim = Simulation()
        sim.add_clips(sk, {"c": clip}, root_motion=False, detect_footsteps=False)
        e = sim.spawn_actor(sk, Tree(Clip("c", loop=False)))
        h = skeleton_size(sk)
        frames = _frames(clip.n_frames)
        ref = forward_kinematics(mocap, frames)
        err = max(np.abs(_world(sim, e, k * clip.frame_time) - ref[i]).max() for i, k in enumerate(frames)) / h
        worst[path.name] = err
        sim.close()
    bad = {k: v for k, v in worst.items() if v > 1e-4}
    assert not bad, bad


def test_rest_offsets_would_fail_on_six_channel_files(bvh_dir):
    """Negative control: FK with the rest offsets (what the ECS did before) misses the 1e-4 x height bar."""
    for name in SIX_CHANNEL:
        mocap = load_bvh(bvh_dir / name)
        clip = mocap.clip
        from loci_ecs.fk import local_to_model

        frames = _frames(clip.n_frames)
        _, rest_pos = local_to_model(mocap.skeleton, clip.rotations[frames], None, clip.root_positions[frames])
        err = np.abs(rest_pos - forward_kinematics(mocap, frames)).max() / skeleton_size(mocap.skeleton)
        assert err > 1e-4, name  # the acceptance bar of the corpus test above


def test_three_channel_skeletons_pay_nothing():
    """B1's per-actor bytes do not grow; no translation buffer, no translated bones."""
    from loci_ecs.demos.bench import build_b1

    sim, skel, _ = build_b1(8)
    bank = sim.banks[0]
    assert bank.library.n_translated == 0 and bank.local_translations is None
    # the only growth is the blend's sync-group state (a float64 phase per group, the event stage's
    # last weights), not translations
    t = bank.template
    assert bank.bytes_per_actor() == B1_BYTES_PER_ACTOR + (8 * t.n_sync + 4 * t.n_leaves if t.n_sync else 0)


def test_channels_that_repeat_the_offsets_get_no_track(bvh_dir):
    m = load_bvh(bvh_dir / "swat_namespaced_6ch.bvh")
    assert m.clip.translations is not None
    assert ClipLibrary(m.skeleton, {"c": m.clip}).n_translated == 0


def test_six_channel_bank_grows_by_its_tracks_only(bvh_dir):
    mocap = load_bvh(bvh_dir / "truebones_elephant_idle1_6ch.bvh")
    sim = Simulation()
    lib = sim.add_clips(mocap.skeleton, {"c": mocap.clip}, root_motion=False, detect_footsteps=False)
    e = sim.spawn_actor(mocap.skeleton, Tree(Clip("c")))
    bank = sim.actor(e).bank
    t = lib.n_translated
    assert 0 < t < mocap.skeleton.n_bones
    assert bank.local_translations.shape[1:] == (t, 3)
    stripped = load_bvh(bvh_dir / "truebones_elephant_idle1_6ch.bvh").clip
    stripped.translations = None
    sim2 = Simulation()
    sim2.add_clips(mocap.skeleton, {"c": stripped}, root_motion=False, detect_footsteps=False)
    e2 = sim2.spawn_actor(mocap.skeleton, Tree(Clip("c")))
    assert bank.bytes_per_actor() - sim2.actor(e2).bank.bytes_per_actor() == t * 12


# ------------------------------------------------------------------ blends: plain-loop reference

def _sample(clip, t):
    """(rotations (B, 4), translations (B, 3), root (3,)) at time t, lerp/nlerp, clamped."""
    x = min(max(t, 0.0), clip.duration) / clip.frame_time
    i = min(int(np.floor(x)), clip.n_frames - 2)
    u = x - i
    q0, q1 = clip.rotations[i], clip.rotations[i + 1]
    q1 = np.where((q0 * q1).sum(-1, keepdims=True) < 0, -q1, q1)
    q = (1 - u) * q0 + u * q1
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    tr = (1 - u) * clip.translations[i] + u * clip.translations[i + 1]
    root = (1 - u) * clip.root_positions[i] + u * clip.root_positions[i + 1]
    return q, tr, root


def _fk_loop(skeleton, rot, trans, root):
    """Plain per-bone FK with scipy rotations."""
    n = skeleton.n_bones
    mr = [None] * n
    mp = np.zeros((n, 3))
    mr[0] = Rotation.from_quat(rot[0])
    mp[0] = root
    for b in range(1, n):
        p = int(skeleton.parents[b])
        mr[b] = mr[p] * Rotation.from_quat(rot[b])
        mp[b] = mp[p] + mr[p].apply(trans[b])
    return mp


def _pair(bvh_dir):
    a = load_bvh(bvh_dir / "bandai_dataset-2_walk_normal_001.bvh")
    b = load_bvh(bvh_dir / "bandai_dataset-2_run_normal_001.bvh")
    return a.skeleton, a.clip, b.clip


@pytest.mark.parametrize("t", [0.25, 1.01])
def test_blend_of_two_six_channel_clips_matches_reference(bvh_dir, t):
    sk, ca, cb = _pair(bvh_dir)
    w = (0.3, 0.7)
    sim = Simulation()
    lib = sim.add_clips(sk, {"a": ca, "b": cb}, root_motion=False, detect_footsteps=False)
    e = sim.spawn_actor(sk, Tree(Blend((Clip("a", loop=False), Clip("b", loop=False)), weights=w)))
    world = _world(sim, e, t)
    qa, ta, ra = _sample(ca, t)
    qb, tb, rb = _sample(cb, t)
    qb = np.where((qa * qb).sum(-1, keepdims=True) < 0, -qb, qb)
    q = w[0] * qa + w[1] * qb
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    tr = w[0] * ta + w[1] * tb
    root = w[0] * ra + w[1] * rb
    bank = sim.actor(e).bank
    np.testing.assert_allclose(bank.local_translations[0], tr[lib.translated_bones], atol=1e-3)
    ref = _fk_loop(sk, q, tr, root)
    assert np.abs(world - ref).max() < 1e-4 * skeleton_size(sk)
    # negative control: the same blend with rest offsets for the translated bones is far off
    rest = _fk_loop(sk, q, np.array(sk.rest_offsets), root)
    assert np.abs(world - rest).max() > 1e-2 * skeleton_size(sk)


def test_additive_of_six_channel_clips_matches_reference(bvh_dir):
    sk, ca, cb = _pair(bvh_dir)
    t, alpha = 0.6, 0.5
    sim = Simulation()
    sim.add_clips(sk, {"a": ca, "b": cb}, root_motion=False, detect_footsteps=False)
    tree = Tree(Additive(Clip("a", loop=False), Clip("b", loop=False), reference="b", weight=alpha))
    e = sim.spawn_actor(sk, tree)
    world = _world(sim, e, t)
    qa, ta, ra = _sample(ca, t)
    qb, tb, rb = _sample(cb, t)
    q0, t0, r0 = cb.rotations[0], cb.translations[0], cb.root_positions[0]
    rot = []
    for b in range(sk.n_bones):
        d = Rotation.from_quat(q0[b]).inv() * Rotation.from_quat(qb[b])
        rot.append((Rotation.from_quat(qa[b]) * Rotation.from_rotvec(alpha * d.as_rotvec())).as_quat())
    ref = _fk_loop(sk, np.array(rot), ta + alpha * (tb - t0), ra + alpha * (rb - r0))
    assert np.abs(world - ref).max() < 1e-4 * skeleton_size(sk)


def test_blend_output_buffer_is_required_with_tracks(bvh_dir):
    sk, ca, _ = _pair(bvh_dir)
    from loci_ecs.animtree import compile_tree

    lib = ClipLibrary(sk, {"a": ca}, root_motion=False)
    tpl = compile_tree(Tree(Clip("a")), lib)
    st = tpl.new_state(2)
    with pytest.raises(LociValueError, match="out_translations"):
        tpl.blend(st, 2, np.zeros((2, sk.n_bones, 4), np.float32), np.zeros((2, 3), np.float32))


# ------------------------------------------------------------------ motion root

def test_motion_root_detected_below_a_static_top_joint(bvh_dir):
    for name in ("bandai_dataset-2_walk_normal_001.bvh", "bandai_dataset-1_walk_normal_001.bvh",
                 "bandai_dataset-2_walk-turn-left_normal_001.bvh"):
        m = load_bvh(bvh_dir / name)
        assert m.skeleton.names[0] == "joint_Root"
        assert detect_motion_root(m.skeleton, m.clip) == m.skeleton.index("Hips"), name
        lib = ClipLibrary(m.skeleton, {"c": m.clip})
        assert lib.motion_root == m.skeleton.index("Hips")
    for name in ("accad_Female1_B03_Walk1.bvh", "mixamo_Standard_Walk.bvh", "xia_rest_1frame.bvh"):
        m = load_bvh(bvh_dir / name)
        assert detect_motion_root(m.skeleton, m.clip) == 0, name


def test_motion_root_can_be_named(bvh_dir):
    m = load_bvh(bvh_dir / "bandai_dataset-2_walk_normal_001.bvh")
    lib = ClipLibrary(m.skeleton, {"c": m.clip}, motion_root="Hips")
    assert lib.motion_root == 1
    assert ClipLibrary(m.skeleton, {"c": m.clip}, motion_root=0).motion_root == 0
    with pytest.raises(LociKeyError, match="Hip"):
        ClipLibrary(m.skeleton, {"c": m.clip}, motion_root="Hipz")
    with pytest.raises(LociValueError):
        ClipLibrary(m.skeleton, {"c": m.clip}, motion_root=99)


def _root_motion_run(mocap, motion_root, frames):
    sk, clip = mocap.skeleton, mocap.clip
    sim = Simulation()
    sim.add_clips(sk, {"c": clip}, detect_footsteps=False, motion_root=motion_root)
    e = sim.spawn_actor(sk, Tree(Clip("c", loop=False)))
    sim.step(0.0)
    out = [np.array(sim.pose(e).model_positions, dtype=np.float64)]
    pos = [np.array(sim.transform(e).position, dtype=np.float64)]
    for _ in range(frames):
        sim.step(clip.frame_time)
        out.append(np.array(sim.pose(e).model_positions, dtype=np.float64))
        pos.append(np.array(sim.transform(e).position, dtype=np.float64))
    return np.array(out), np.array(pos)


def test_root_motion_follows_the_motion_root(bvh_dir):
    """In place + root motion on the Hips reproduces the file's world motion (moved to start at the
    origin facing +Z); with the static joint_Root as motion root the actor's Transform would not
    travel (the Hips would walk away from it)."""
    m = load_bvh(bvh_dir / "bandai_dataset-2_walk_normal_001.bvh")
    sk, clip = m.skeleton, m.clip
    k = 60
    got, pos = _root_motion_run(m, None, k)
    lib = ClipLibrary(sk, {"c": clip})
    hips = lib.motion_root
    # in place: the Hips' model x, z are 0 in every packed frame
    slot = lib.translation_slot[hips]
    np.testing.assert_allclose(lib.translations[:, slot, [0, 2]], 0.0, atol=1e-3)
    ref = forward_kinematics(m, np.arange(k + 1))
    xz0, yaw0 = lib.root_xz[0], lib.root_yaw[0]
    c, s = np.cos(yaw0), np.sin(yaw0)
    dx, dz = ref[..., 0] - xz0[0], ref[..., 2] - xz0[1]
    exp = np.stack([c * dx - s * dz, ref[..., 1], s * dx + c * dz], axis=-1)
    h = skeleton_size(sk)
    below = np.arange(hips, sk.n_bones)  # the static joint_Root above stays at the actor's origin
    assert np.abs(got[:, below] - exp[:, below]).max() < 1e-4 * h
    travel = np.linalg.norm(exp[-1, hips, [0, 2]] - exp[0, hips, [0, 2]])
    assert travel > 0.3 * h
    np.testing.assert_allclose(pos[:, [0, 2]], got[:, hips, [0, 2]], atol=1e-3 * h)  # the Transform is the Hips
    _, static = _root_motion_run(m, 0, k)
    assert np.linalg.norm(static[-1, [0, 2]] - static[0, [0, 2]]) < 0.05 * travel
