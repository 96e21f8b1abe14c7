"""A single character pose: root position, one local rotation per bone, optional extras.

Bone 0 is the skeleton root; its local rotation *is* the root rotation, so ``root_rotation`` is a
view of ``rotations[0]`` rather than a second copy that could disagree. ``translations`` exist
for 6-channel BVH joints (a per-bone translation that replaces the rest offset). Users attach
their own per-bone data as named channels at run time.
"""

from __future__ import annotations

from loci_ecs.errors import LociKeyError, LociValueError
from typing import TYPE_CHECKING

import numpy as np

from loci_ecs.math import quat_normalize

if TYPE_CHECKING:
    from loci_ecs.skeleton import Skeleton

__all__ = ["Pose"]


class Pose:
    """Local pose of one skeleton.

    root_position : ndarray, shape (3,), float64
        Model-space position of the root joint.
    rotations : ndarray, shape (n_bones, 4), float64
        Local joint rotations, unit quaternions (x, y, z, w); ``rotations[0]`` is the root's.
    translations : ndarray, shape (n_bones, 3), or None
        Local joint translations replacing ``skeleton.rest_offsets`` (None: use the rest offsets).
    channels : dict of str -> ndarray, shape (n_bones, ...)
        User data per bone.
    """

    def __init__(self, skeleton: "Skeleton", root_position=None, rotations=None, translations=None):
        n = skeleton.n_bones
        self.skeleton = skeleton
        self.root_position = np.array(skeleton.rest_offsets[0] if root_position is None else root_position, dtype=np.float64)
        if self.root_position.shape != (3,):
            raise LociValueError(f"Expected `root_position` to have shape (3,), got {self.root_position.shape}.")
        rot = skeleton.bind_rotations if rotations is None else np.asarray(rotations, dtype=np.float64)
        if rot.shape != (n, 4):
            raise LociValueError(f"Expected `rotations` to have shape ({n}, 4), got {rot.shape}.")
        self.rotations = quat_normalize(rot).copy()
        self.translations = None
        if translations is not None:
            t = np.array(translations, dtype=np.float64)
            if t.shape != (n, 3):
                raise LociValueError(f"Expected `translations` to have shape ({n}, 3), got {t.shape}.")
            self.translations = t
        self.channels: dict[str, np.ndarray] = {}

    @classmethod
    def bind(cls, skeleton: "Skeleton") -> "Pose":
        """The skeleton's bind pose."""
        return cls(skeleton)

    @property
    def root_rotation(self) -> np.ndarray:
        """View of ``rotations[0]``, shape (4,)."""
        return self.rotations[0]

    @root_rotation.setter
    def root_rotation(self, q) -> None:
        self.rotations[0] = quat_normalize(np.asarray(q, dtype=np.float64))

    def local_translations(self) -> np.ndarray:
        """Per-bone translations actually in force, shape (n_bones, 3)."""
        t = np.array(self.skeleton.rest_offsets if self.translations is None else self.translations)
        t[0] = self.root_position
        return t

    def add_channel(self, name: str, width: int = 1, dtype=np.float64, fill=0.0) -> np.ndarray:
        """Attach a user channel of shape (n_bones, width) and return it."""
        if name in self.channels:
            raise LociValueError(f"Channel {name!r} already exists on this pose.")
        if int(width) < 1:
            raise LociValueError(f"Expected channel width >= 1, got {width}.")
        arr = np.full((self.skeleton.n_bones, int(width)), fill, dtype=dtype)
        self.channels[name] = arr
        return arr

    def channel(self, name: str) -> np.ndarray:
        try:
            return self.channels[name]
        except KeyError:
            raise LociKeyError(f"No channel {name!r}; this pose has {sorted(self.channels)}.") from None

    def copy(self) -> "Pose":
        p = Pose(self.skeleton, self.root_position, self.rotations, self.translations)
        p.channels = {k: v.copy() for k, v in self.channels.items()}
        return p
