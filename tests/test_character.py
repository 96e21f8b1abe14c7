"""Skinned characters as actors: per-bone fields, SkinningSystem palettes against skinning.bone_matrices."""

from __future__ import annotations

import numpy as np
import pytest

from loci_ecs.animtree import Clip, Tree
from loci_ecs.character import load_character
from loci_ecs.components import BONES
from loci_ecs.procedural import humanoid, locomotion_clips
from loci_ecs.skinning import bone_matrices
from loci_ecs.systems.simulation import Simulation
from loci_ecs.systems.skinning import PALETTE_FIELD, spawn_characters


@pytest.fixture(scope="module")
def cesium(shared_data):
    path = shared_data / "gltf" / "CesiumMan" / "CesiumMan.glb"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    return load_character(path)


def test_per_bone_field_takes_each_banks_bone_count_and_moves_with_its_actor(cesium):
    sim = Simulation()
    sim.add_field("w", (BONES, 2), np.float32, 0.5)
    sk = humanoid()
    clips = dict(locomotion_clips(sk))
    a = sim.spawn_actors(sk, Tree(Clip("walk")), 3, clips=clips,
                         fields={"w": np.arange(3 * sk.n_bones * 2, dtype=np.float32).reshape(3, sk.n_bones, 2)})
    name = next(iter(cesium.clips))
    spawn_characters(sim, cesium, Tree(Clip(name)), 2)
    shapes = sorted(b.field("w").shape for b in sim.banks)
    assert shapes == sorted([(3, sk.n_bones, 2), (2, cesium.n_bones, 2)])
    want = sim.field(int(a[2]), "w").copy()
    sim.despawn(int(a[0]))  # swap-remove moves actor 2 into row 0
    np.testing.assert_array_equal(sim.field(int(a[2]), "w"), want)
    with pytest.raises(ValueError):
        sim.spawn_actors(sk, Tree(Clip("walk")), 1, clips=clips, fields={"w": np.zeros((5, 2))})
    sim.close()


def test_skinning_system_palettes_equal_bone_matrices(cesium):
    sim = Simulation()
    rng = np.random.default_rng(3)
    name = next(iter(cesium.clips))
    spawn_characters(sim, cesium, Tree(Clip(name, start="phase"), params={"phase": 0.0}), 5,
                     positions=rng.uniform(-2, 2, (5, 2)), headings=rng.uniform(-3, 3, 5),
                     params={"phase": rng.uniform(0, 1.5, 5)})
    for _ in range(4):
        sim.step(1 / 30)
    (bank,) = sim.banks
    got = bank.field(PALETTE_FIELD)
    want = bone_matrices(bank.model_rotations[:5], bank.model_positions[:5], cesium.inverse_bind,
                         out=np.empty((5, cesium.n_bones, 4, 4)))
    np.testing.assert_allclose(got, want[:, :, :3, :], atol=1e-5)
    assert np.abs(got[0] - got[1]).max() > 1e-2  # actors differ: not one palette broadcast
    sim.close()


def test_retargeted_clips_keep_markers_on_target_bones(cesium):
    sk = humanoid()
    clips = cesium.retarget(sk, dict(locomotion_clips(sk)))
    names = set(cesium.skeleton.names)
    bones = {m.bone for c in clips.values() for m in c.markers if m.bone is not None}
    assert bones and bones <= names
