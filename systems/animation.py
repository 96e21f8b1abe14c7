"""The animation stages as batched systems: playheads, blend, root motion, world pose.

Blend and root motion skip a bank whose ``pose_source`` is set (a system that claimed its pose;
see components/bank.py).

Each is thin: one batched call per bank over rows [0, n). The maths lives in loci_ecs.
(Anim events have their own module, systems/events.py, because they also dispatch.)
"""

from __future__ import annotations

import numpy as np

from loci_ecs.kernels import (
    local_to_model_kernel, local_to_model_kernel_parallel, local_to_model_translated_kernel,
    local_to_model_translated_kernel_parallel,
)
from loci_ecs.rootmotion import integrate_root_motion, integrate_root_motion_parallel, root_deltas, root_deltas_parallel
from loci_ecs.systems.base import BankSystem
from loci_ecs.threads import LIGHT_PARALLEL_MIN_ROWS, parallel_rows

__all__ = ["PlayheadSystem", "BlendSystem", "RootMotionSystem", "WorldPoseSystem"]


class PlayheadSystem(BankSystem):
    """Advances every leaf's playhead by ``dt`` x its speed and updates the leaf weights."""

    def process_bank(self, bank, dt: float) -> None:
        bank.template.advance_and_update_weights(bank.state, bank.n, dt)


class BlendSystem(BankSystem):
    """Samples the active leaves and accumulates their weighted contributions into ONE local pose."""

    def process_bank(self, bank, dt: float) -> None:
        if bank.pose_source is not None:  # another system makes this bank's pose
            return
        bank.template.blend(bank.state, bank.n, bank.local_rotations, bank.root_positions, bank.local_translations)


class RootMotionSystem(BankSystem):
    """Blends the leaves' root deltas with the pose weights and integrates them into Transform."""

    def process_bank(self, bank, dt: float) -> None:
        if bank.pose_source is not None:  # another system moves this bank's roots
            return
        tr = bank.root_tracks
        t = bank.template
        s = bank.state
        par = parallel_rows(bank.n, LIGHT_PARALLEL_MIN_ROWS)
        kernel = root_deltas_parallel if par else root_deltas
        kernel(tr.offset, tr.n_frames, tr.frame_time, tr.duration, tr.cycle, tr.root_xz, tr.root_yaw, tr.root_cs,
               t.leaf_clip, t.leaf_loop, bank.leaf_moves, s.prev_time, s.time, s.weight, bank.n, bank.root_delta)
        integrate = integrate_root_motion_parallel if par else integrate_root_motion
        integrate(bank.root_delta, float(dt), bank.n, bank.position, bank.heading, bank.linear_velocity, bank.yaw_rate)


class WorldPoseSystem(BankSystem):
    """Local-to-model with the world transform applied: world-space joints for the renderer."""

    def process_bank(self, bank, dt: float) -> None:
        n = bank.n
        np.copyto(bank.world_pos32[:n], bank.position[:n], casting="same_kind")
        np.copyto(bank.world_yaw32[:n], bank.heading[:n], casting="same_kind")
        if bank.local_translations is not None:  # 6-channel joints: their animated translations
            kernel = local_to_model_translated_kernel_parallel if parallel_rows(n) else local_to_model_translated_kernel
            kernel(bank.parents32, bank.rest_offsets32, bank.translation_slot32, bank.local_translations[:n],
                   bank.local_rotations[:n], bank.root_positions[:n], bank.world_pos32[:n], bank.world_yaw32[:n],
                   bank.model_rotations[:n], bank.model_positions[:n])
            return
        kernel = local_to_model_kernel_parallel if parallel_rows(n) else local_to_model_kernel
        kernel(bank.parents32, bank.rest_offsets32, bank.local_rotations[:n],
               bank.root_positions[:n], bank.world_pos32[:n], bank.world_yaw32[:n],
               bank.model_rotations[:n], bank.model_positions[:n])
