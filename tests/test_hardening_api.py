"""Hostile values through the Simulation API: refused at the boundary with a LociValueError, or
(for skeletons without feet) simply accepted; never a raw exception or a NaN later.

- a parameter that feeds a Blend's weights is a weight vector: each weight >= 0 and not all 0
  (the compiler records the role per parameter, Template.param_roles; set_param, set_param_rows
  and spawn check it; parameters with other roles still take negative values);
- a skeleton without feet (one bone, or bones that all coincide) spawns with default options and
  simply has no footstep markers;
- ``sim.step(1e20)`` (dt > MAX_DT) and a speed parameter of 1e20 (> PARAM_LIMIT) are refused and
  leave the simulation stepping normally.
"""

from __future__ import annotations

import numpy as np
import pytest

from loci_ecs.animtree import Blend, Clip, Tree, compile_tree
from loci_ecs.animtree.compiler import ROLE_BLEND_WEIGHTS, TreeError
from loci_ecs.contacts import detect_foot_contacts, find_feet
from loci_ecs.errors import LociValueError
from loci_ecs.limits import MAX_DT, PARAM_LIMIT, check_blend_weights
from loci_ecs.motion import SampledClip
from loci_ecs.procedural import humanoid, locomotion_clips
from loci_ecs.skeleton import Skeleton
from loci_ecs.systems.simulation import Simulation


@pytest.fixture(scope="module")
def content():
    skel = humanoid()
    return skel, locomotion_clips(skel)


def blend_tree():
    return Tree(Blend((Clip("walk", speed="speed"), Clip("run", speed="speed")), weights="w"),
                params={"w": (1.0, 0.0), "speed": 1.0})


def _finite_pose(sim):
    return all(np.all(np.isfinite(b.model_rotations[: b.n])) and np.all(np.isfinite(b.model_positions[: b.n]))
               and np.all(np.isfinite(b.position[: b.n])) for b in sim.banks if b.n)


# --- blend-weight vectors ---------------------------------------------------------------------------

def test_the_template_knows_which_parameters_are_blend_weights(content):
    skel, clips = content
    sim = Simulation()
    e = sim.spawn_actor(skel, blend_tree(), clips=clips)
    roles = sim.actor(e).bank.template.param_roles
    assert roles["w"] == {ROLE_BLEND_WEIGHTS}
    assert roles["speed"] == {"speed"}


@pytest.mark.parametrize("bad", [(0.0, 0.0), (-1.0, 2.0), (0.5, -1e-9), (-0.0, 0.0)])
def test_set_param_refuses_a_bad_weight_vector(content, bad):
    skel, clips = content
    sim = Simulation()
    e = sim.spawn_actor(skel, blend_tree(), clips=clips)
    with pytest.raises(LociValueError, match="blend-weight"):
        sim.set_param(e, "w", bad)
    np.testing.assert_array_equal(sim.anim(e).param("w"), [1.0, 0.0])  # unchanged
    sim.set_param(e, "w", (0.0, 3.0))  # a good one still goes in
    np.testing.assert_array_equal(sim.anim(e).param("w"), [0.0, 3.0])
    sim.step(1 / 30)
    assert _finite_pose(sim)


def test_other_parameters_still_take_negative_values(content):
    """Negative control: the check is by role, not on every parameter."""
    skel, clips = content
    sim = Simulation()
    e = sim.spawn_actor(skel, blend_tree(), clips=clips)
    sim.set_param(e, "speed", -1.0)
    sim.set_param(e, "speed", 0.0)
    assert sim.anim(e).param("speed")[0] == 0.0


def test_set_param_rows_checks_every_row_before_writing(content):
    skel, clips = content
    sim = Simulation()
    ids = sim.spawn_actors(skel, blend_tree(), 4, clips=clips)
    bank = sim.actor(int(ids[0])).bank
    rows = np.arange(4)
    before = bank.state.params[:4].copy()
    with pytest.raises(LociValueError, match="blend-weight"):
        bank.set_param_rows(rows, "w", [[1, 0], [0, 1], [0, 0], [1, 1]])
    np.testing.assert_array_equal(bank.state.params[:4], before)
    bank.set_param_rows(rows, "w", [[1, 0], [0, 1], [2, 0], [1, 1]])


def test_spawn_refuses_bad_weight_params_and_creates_nothing(content):
    skel, clips = content
    sim = Simulation()
    with pytest.raises(LociValueError, match="blend-weight"):
        sim.spawn_actors(skel, blend_tree(), 3, clips=clips, params={"w": [[1, 0], [-1, 2], [1, 1]]})
    with pytest.raises(LociValueError, match="blend-weight"):
        sim.spawn_actor(skel, blend_tree(), clips=clips, params={"w": (0, 0)})
    assert sim.n_actors == 0


def test_a_tree_whose_weight_default_is_all_zero_does_not_compile(content):
    skel, clips = content
    sim = Simulation()
    tree = Tree(Blend((Clip("walk"), Clip("run")), weights="w"), params={"w": (0.0, 0.0)})
    with pytest.raises(TreeError, match="blend-weight"):
        sim.spawn_actor(skel, tree, clips=clips)


@pytest.mark.parametrize("w,ok", [((1, 0), True), ((0, 0), False), ((-1, 2), False), ((1e-300, 0), True),
                                  ((np.inf, 1), True), ((0,), False), ((3,), True)])
def test_check_blend_weights_reference(w, ok):
    # independent reference: every weight >= 0 and their sum > 0 (finiteness is check_bounded's job)
    assert (min(w) >= 0 and sum(w) > 0) == ok
    if ok:
        check_blend_weights("w", w)
    else:
        with pytest.raises(LociValueError):
            check_blend_weights("w", w)


# --- skeletons without feet ---------------------------------------------------------------------

def _one_bone():
    skel = Skeleton(["Root"], [-1], np.zeros((1, 3)))
    q = np.zeros((40, 1, 4))
    q[..., 3] = 1.0
    clip = SampledClip(1 / 30, q, np.cumsum(np.full((40, 3), 0.01), axis=0))
    return skel, clip


def test_a_one_bone_skeleton_spawns_with_default_options():
    skel, clip = _one_bone()
    sim = Simulation()  # before: "Expected a skeleton with some extent" from foot-contact detection
    e = sim.spawn_actor(skel, Tree(Clip("a")), clips={"a": clip})
    for _ in range(5):
        sim.step(0.1)
    assert _finite_pose(sim)
    assert sim.actor(e).bank.template.library.marker_clip.size == 0  # no footstep markers


def test_a_skeleton_without_feet_gets_no_footstep_markers():
    skel, clip = _one_bone()
    assert find_feet(skel) == []
    assert detect_foot_contacts(skel, clip) == []
    flat = Skeleton(["A", "B", "C"], [-1, 0, 1], np.zeros((3, 3)))  # bones that all coincide
    q = np.zeros((40, 3, 4))
    q[..., 3] = 1.0
    assert detect_foot_contacts(flat, SampledClip(1 / 30, q, np.zeros((40, 3)))) == []


def test_explicit_feet_on_a_skeleton_without_extent_still_raise():
    """Negative control: asking for contacts of named feet that cannot be judged is an error."""
    skel, clip = _one_bone()
    with pytest.raises(LociValueError):
        detect_foot_contacts(skel, clip, feet=["Root"])


def test_a_humanoid_still_finds_two_feet(content):
    skel, clips = content
    assert len(find_feet(skel)) == 2
    assert detect_foot_contacts(skel, clips["walk"])


# --- dt and parameters at the float32 boundary ------------------------------------------------

@pytest.mark.parametrize("dt", [1e20, MAX_DT * 1.0001, -1e-3, float("inf"), float("nan")])
def test_step_refuses_dt_beyond_the_limits(content, dt):
    skel, clips = content
    sim = Simulation()
    sim.spawn_actor(skel, blend_tree(), clips=clips)
    with pytest.raises(LociValueError, match="dt"):
        sim.step(dt)
    assert sim.frame == 0
    sim.step(MAX_DT)  # the bound itself is accepted
    sim.step(1 / 30)
    assert _finite_pose(sim)


@pytest.mark.parametrize("speed", [1e20, -1e20, PARAM_LIMIT * 1.01])
def test_a_speed_parameter_beyond_param_limit_is_refused(content, speed):
    skel, clips = content
    sim = Simulation()
    e = sim.spawn_actor(skel, blend_tree(), clips=clips)
    with pytest.raises(LociValueError, match="speed"):
        sim.set_param(e, "speed", speed)
    with pytest.raises(LociValueError, match="speed"):
        sim.spawn_actor(skel, blend_tree(), clips=clips, params={"speed": speed})
    sim.set_param(e, "speed", PARAM_LIMIT)  # at the limit: accepted, and the pose stays finite
    sim.step(1 / 30)
    assert _finite_pose(sim)


def test_a_tree_default_beyond_param_limit_does_not_compile(content):
    skel, clips = content
    lib_tree = Tree(Clip("walk", speed="s"), params={"s": 1e39})  # would be inf in the float32 table
    sim = Simulation()
    with pytest.raises(TreeError, match="PARAM_LIMIT"):
        sim.spawn_actor(skel, lib_tree, clips=clips)
    with pytest.raises(TreeError):
        compile_tree(lib_tree, sim.add_clips(skel, clips))
