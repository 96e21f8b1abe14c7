"""Hot loops of the animation frame, compiled with numba (``@njit(cache=True, error_model="numpy")``).

One implementation each; every kernel writes into caller-owned buffers and is tested against a
plain numpy/scipy reference (the references live in the tests only).

* :mod:`~loci_ecs.kernels.tables` — the named tables (NamedTuples of arrays) the anim-tree kernels take.
* :mod:`~loci_ecs.kernels.sampling` — loop/clamp wrapping and frame pairs of packed clips.
* :mod:`~loci_ecs.kernels.blending` — weighted accumulation with smooth hemisphere alignment,
  per-bone weights, zero-weight skipping, normalisation with a rest-pose fill, additive layers,
  and the fused per-group blend the anim-tree templates run.
* :mod:`~loci_ecs.kernels.animtree` — playhead advance and weight propagation of a compiled
  anim-tree program, batched over actors.
* :mod:`~loci_ecs.kernels.fk` — batched local-to-model with the actor's world transform.
* :mod:`~loci_ecs.kernels.spring` — the critically damped spring offsets every inertializer shares
  (decay by half-life, rotation offset from source to destination pose, applying it).
* :mod:`~loci_ecs.kernels.inertial` — inertialized activity switches of the blended pose.
"""

from __future__ import annotations

from loci_ecs.kernels.blending import (
    HEMISPHERE_EPS,
    REST_FILL_WEIGHT,
    WEIGHT_EPS,
    additive_combine,
    additive_translations,
    blend_group,
    blend_group_parallel,
    smooth_sign,
)
from loci_ecs.kernels.fk import (
    local_to_model_kernel, local_to_model_kernel_parallel, local_to_model_translated_kernel,
    local_to_model_translated_kernel_parallel,
)
from loci_ecs.kernels.sampling import wrap_time

__all__ = [
    "HEMISPHERE_EPS", "REST_FILL_WEIGHT", "WEIGHT_EPS",
    "additive_combine", "additive_translations", "blend_group", "blend_group_parallel", "smooth_sign",
    "local_to_model_kernel", "local_to_model_kernel_parallel", "local_to_model_translated_kernel",
    "local_to_model_translated_kernel_parallel", "wrap_time",
]
