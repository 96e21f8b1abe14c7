"""Components: small handles whose properties are views into an actor bank's rows.

Each handle holds the bank and the actor's :class:`~components.bank.Row`; every property looks
the row up on access, so it follows the actor through swap-removes and raises
:class:`~components.bank.StaleHandleError` after a despawn. Views alias the bank: writing into
``pose.rotations[...]`` writes the actor's data. No per-frame logic lives here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from loci_ecs.components.bank import BONES, ActorBank, FieldSpec, ParamViews, Row, StaleHandleError

__all__ = ["ActorBank", "BONES", "FieldSpec", "ParamViews", "Row", "StaleHandleError", "Actor", "Pose", "Velocity", "AnimTree", "Transform"]


class _Handle:
    __slots__ = ("bank", "row")

    def __init__(self, bank: ActorBank, row: Row):
        self.bank = bank
        self.row = row

    @property
    def index(self) -> int:
        """The actor's current row in its bank (raises once despawned)."""
        return self.row.get()

    @property
    def alive(self) -> bool:
        return self.row.index >= 0

    def __repr__(self) -> str:
        return f"{type(self).__name__}(entity={self.row.entity}, row={self.row.index})"


class Actor(_Handle):
    """Identity of an animated actor: its bank (skeleton + template) and tint."""

    __slots__ = ()

    @property
    def skeleton(self):
        return self.bank.skeleton

    @property
    def template(self):
        return self.bank.template

    @property
    def tint(self) -> np.ndarray:
        """View, shape (3,), float32 RGB in [0, 1]."""
        return self.bank.tints[self.row.get()]


class Pose(_Handle):
    """The actor's blended local pose and its world-space model pose."""

    __slots__ = ()

    @property
    def rotations(self) -> np.ndarray:
        """Local joint rotations, view shape (n_bones, 4), float32 (x, y, z, w); [0] is the in-place root."""
        return self.bank.local_rotations[self.row.get()]

    @property
    def root_position(self) -> np.ndarray:
        """In-place root position (height only under root motion), view shape (3,), float32."""
        return self.bank.root_positions[self.row.get()]

    @property
    def model_rotations(self) -> np.ndarray:
        """World-space joint rotations, view shape (n_bones, 4), float32."""
        return self.bank.model_rotations[self.row.get()]

    @property
    def model_positions(self) -> np.ndarray:
        """World-space joint positions, view shape (n_bones, 3), float32."""
        return self.bank.model_positions[self.row.get()]


class Velocity(_Handle):
    """Root velocity from root motion: world linear velocity and yaw rate."""

    __slots__ = ()

    @property
    def linear(self) -> np.ndarray:
        """View, shape (3,), float32, m/s in world space (y is 0: motion is on the ground plane)."""
        return self.bank.linear_velocity[self.row.get()]

    @property
    def yaw_rate(self) -> float:
        """Heading change in rad/s (positive turns +Z towards +X)."""
        return float(self.bank.yaw_rate[self.row.get()])


class Transform(_Handle):
    """World position on the ground plane and heading about +Y."""

    __slots__ = ()

    @property
    def position(self) -> np.ndarray:
        """View, shape (3,), float64."""
        return self.bank.position[self.row.get()]

    @property
    def heading(self) -> float:
        """Radians about +Y."""
        return float(self.bank.heading[self.row.get()])

    @heading.setter
    def heading(self, value: float) -> None:
        self.bank.heading[self.row.get()] = float(value)


class AnimTree(_Handle):
    """The actor's anim-tree state: its template, parameters and per-leaf playheads."""

    __slots__ = ()

    @property
    def template(self):
        return self.bank.template

    @property
    def params(self) -> np.ndarray:
        """All parameter values, view shape (n_param_values,), float32."""
        return self.bank.state.params[self.row.get()]

    def param(self, name: str) -> np.ndarray:
        """One parameter's values (a copy)."""
        return np.array(self.bank.state.params[self.row.get(), self.bank.template.param_slice(name)])

    def set_param(self, name: str, value: Any) -> None:
        self.bank.set_param(self.row.get(), name, value)

    @property
    def playheads(self) -> np.ndarray:
        """Unwrapped clip-local time of each leaf, view shape (n_leaves,), float64."""
        return self.bank.state.time[self.row.get()]

    @property
    def leaf_weights(self) -> np.ndarray:
        """Effective leaf weights after the last update, view shape (n_leaves,), float32."""
        return self.bank.state.weight[self.row.get()]
