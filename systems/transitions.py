"""Inertialized activity switches: ``sim.set_activity(e, name, transition="inertial")``.

Instead of crossfading two activities (both sampled for ``fade_ms``), the switch is instant and
the jump is hidden by decaying offsets (:mod:`loci_ecs.kernels.inertial`): the new activity is the
only one sampled from the first frame, and the pose keeps its position and velocity across the
switch. :class:`InertialSwitchSystem` runs after the "blend" slot on the banks that carry its
fields, which the simulation registers, scoped to those banks' templates (``add_field(...,
templates=...)``), the first time one of their actors switches this way:

    inert_shown (B, 4) f32, inert_shown_w (B, 3) f32, inert_offset (B, 3) f32,
    inert_offset_v (B, 3) f32, inert_height (4,) f32, inert_pending () bool,
    inert_halflife () f32 (s, default 0.1), inert_ready () bool

Banks whose pose another system claimed (``bank.pose_source``) are skipped.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from loci_ecs.kernels.inertial import SwitchState, inertialize_blended
from loci_ecs.systems.base import BankSystem

__all__ = ["InertialSwitchSystem", "DEFAULT_SWITCH_HALFLIFE", "switch_fields"]

DEFAULT_SWITCH_HALFLIFE = 0.1


def switch_fields(n_bones: int) -> dict[str, tuple[tuple[int, ...], Any, Any]]:
    """name -> (per-actor shape, dtype, default) of the fields the system reads."""
    b = n_bones
    return {
        "inert_shown": ((b, 4), np.float32, np.array([0.0, 0.0, 0.0, 1.0])),
        "inert_shown_w": ((b, 3), np.float32, 0.0), "inert_offset": ((b, 3), np.float32, 0.0),
        "inert_offset_v": ((b, 3), np.float32, 0.0), "inert_height": ((4,), np.float32, 0.0),
        "inert_pending": ((), np.bool_, False), "inert_halflife": ((), np.float32, DEFAULT_SWITCH_HALFLIFE),
        "inert_ready": ((), np.bool_, False),
    }


class InertialSwitchSystem(BankSystem):
    """Applies pending and decaying switch offsets to the blended pose (see the module docstring)."""

    def enable(self, bank) -> None:
        """Give ``bank`` (its template's banks) the fields; its live actors start from what they show now."""
        first = "inert_shown" not in bank.fields
        for name, (shape, dtype, default) in switch_fields(bank.skeleton.n_bones).items():
            self.sim.add_field(name, shape, dtype, default, templates=(bank.template,))
        if first and bank.n:
            n = bank.n
            bank.fields["inert_shown"][:n] = bank.local_rotations[:n]
            bank.fields["inert_height"][:n, 0] = bank.root_positions[:n, 1]
            bank.fields["inert_ready"][:n] = True

    def process_bank(self, bank, dt: float) -> None:
        if bank.pose_source is not None or "inert_shown" not in bank.fields or bank.n == 0:
            return
        v = bank.field
        state = SwitchState(v("inert_shown"), v("inert_shown_w"), v("inert_offset"), v("inert_offset_v"),
                            v("inert_height"), v("inert_pending"), v("inert_halflife"), v("inert_ready"))
        inertialize_blended(state, bank.local_rotations, bank.root_positions, bank.n, float(dt))
