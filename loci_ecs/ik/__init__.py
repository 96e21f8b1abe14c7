"""Batched inverse kinematics on actor-bank poses: two-bone limbs, aim / look-at, foot planting.

* :mod:`~loci_ecs.ik.twobone` — analytic two-bone solve with pole vector, soft limit and weight;
* :mod:`~loci_ecs.ik.aim` — look-at spread over a joint chain inside a limit cone;
* :mod:`~loci_ecs.ik.footplant` — per-foot lock state, terrain following, pelvis drop;
* :mod:`~loci_ecs.ik.solver` — rig tables, state, inputs and the one frame kernel (:func:`solve_ik`).

The kernels read and write the bank's local rotations (and root height): run them after root
motion and before local-to-model, which then produces the solved pose.
"""

from __future__ import annotations

from loci_ecs.ik.solver import (
    SETTINGS, IKInputs, IKPose, IKRig, IKState, build_rig, humanoid_rig, ik_kernel, new_inputs, new_state,
    sole_points, solve_ik,
)

__all__ = [
    "SETTINGS", "IKInputs", "IKPose", "IKRig", "IKState", "build_rig", "humanoid_rig", "ik_kernel", "new_inputs",
    "new_state", "sole_points", "solve_ik",
]
