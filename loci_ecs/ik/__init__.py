"""Batched inverse kinematics on actor-bank poses: two-bone limbs, aim / look-at, foot planting.

* :mod:`~loci_ecs.ik.twobone` — analytic two-bone solve with pole vector, soft limit and weight;
* :mod:`~loci_ecs.ik.aim` — look-at spread over a joint chain inside a limit cone;
* :mod:`~loci_ecs.ik.footplant` — per-foot lock state, terrain following, pelvis drop;
* :mod:`~loci_ecs.ik.solver` — rig tables, state, inputs, :func:`solve_ik` and the per-actor
  reference kernel;
* :mod:`~loci_ecs.ik.fast` — the frame kernel :func:`solve_ik` runs: blocks of actors side by
  side, the leg, aim and local-to-world maths vectorised over them (:mod:`~loci_ecs.ik._lane`).

The kernels read and write the bank's local rotations (and root height): run them after root
motion and before local-to-model, which then produces the solved pose.
"""

from __future__ import annotations

from loci_ecs.ik.solver import (
    SETTINGS, IKInputs, IKPose, IKRig, IKState, build_rig, humanoid_rig, ik_kernel, ik_kernel_reference, new_inputs,
    new_state, sole_points, solve_ik,
)

__all__ = [
    "SETTINGS", "IKInputs", "IKPose", "IKRig", "IKState", "build_rig", "humanoid_rig", "ik_kernel",
    "ik_kernel_reference", "new_inputs", "new_state", "sole_points", "solve_ik",
]
