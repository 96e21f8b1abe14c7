"""SkinningSystem: per-actor bone palettes of skinned characters, for the renderer's GPU skinning.

A client of the extension contract: the palettes live in a per-bone user field,
``sim.add_field("skin_palette", (BONES, 3, 4), np.float32)`` (each bank resolves ``BONES`` to its
own bone count), and the system is a :class:`~loci_ecs.systems.base.BankSystem` placed
``after="world_pose"``, so it sees the final world pose of the step. Each bank whose skeleton is
a registered character's gets one kernel call, ``character.palettes(model_rotations[:n],
model_positions[:n], out=palette[:n])``; banks of other skeletons are skipped.

    skinning = enable_skinning(sim)                      # field + system, once per simulation
    ids = spawn_characters(sim, character, tree, 100)    # = sim.spawn_actors(character.skeleton, ...)
    sim.step(1 / 60)                                     # bank.field("skin_palette") is filled

Note: the field is registered in every bank of the simulation (the contract has no per-bank
fields), so bone-only banks of a skinned simulation carry 48 B per bone per actor unused.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from loci_ecs.character import SkinnedCharacter
from loci_ecs.components import BONES
from loci_ecs.errors import LociTypeError
from loci_ecs.systems.base import BankSystem

__all__ = ["PALETTE_FIELD", "SkinningSystem", "enable_skinning", "spawn_characters", "skinned_character"]

PALETTE_FIELD = "skin_palette"
"""Name of the per-bone field holding each actor's palette: shape (n, B, 3, 4), float32."""


class SkinningSystem(BankSystem):
    """Writes ``bank.field("skin_palette")`` for every bank of a registered character.

    characters : SkinnedCharacters to register now (more with :meth:`add_character`).
    """

    def __init__(self, characters: Any = ()):
        super().__init__()
        self._by_skeleton: dict[int, SkinnedCharacter] = {}
        for c in characters:
            self.add_character(c)

    def add_character(self, character: SkinnedCharacter) -> SkinnedCharacter:
        if not isinstance(character, SkinnedCharacter):
            raise LociTypeError(f"Expected a SkinnedCharacter, got {type(character).__name__}.")
        self._by_skeleton[id(character.skeleton)] = character
        return character

    def character_of(self, bank: Any) -> SkinnedCharacter | None:
        """The character whose skeleton ``bank`` animates, or None."""
        c = self._by_skeleton.get(id(bank.skeleton))
        return c if c is not None and c.skeleton is bank.skeleton else None

    def process_bank(self, bank: Any, dt: float) -> None:
        character = self.character_of(bank)
        if character is None:
            return
        n = bank.n
        character.palettes(bank.model_rotations[:n], bank.model_positions[:n], bank.fields[PALETTE_FIELD][:n])


def enable_skinning(sim: Any) -> SkinningSystem:
    """The simulation's SkinningSystem, created on first call (registers the palette field and
    places the system ``after="world_pose"``)."""
    system = getattr(sim, "_skinning_system", None)
    if system is None:
        if PALETTE_FIELD not in sim.fields:
            sim.add_field(PALETTE_FIELD, (BONES, 3, 4), np.float32, 0.0)
        system = sim.add_system(SkinningSystem(), after="world_pose")
        sim._skinning_system = system
    return system


def skinned_character(sim: Any, bank: Any) -> SkinnedCharacter | None:
    """The character drawn for ``bank`` (None: not skinned, or skinning never enabled)."""
    system = getattr(sim, "_skinning_system", None)
    return None if system is None else system.character_of(bank)


def spawn_characters(sim: Any, character: SkinnedCharacter, tree: Any, count: int, *,
                     clips: Mapping[str, Any] | None = None, **spawn: Any) -> np.ndarray:
    """Spawn ``count`` actors of ``character`` playing ``tree``; returns their entity ids.

    clips : the clips ``tree`` names (default: ``character.clips``, the file's animations);
    other keywords go to :meth:`Simulation.spawn_actors` (positions, headings, params, tints, fields).
    Enables skinning on ``sim`` and registers the character on first use.
    """
    enable_skinning(sim).add_character(character)
    return sim.spawn_actors(character.skeleton, tree, count, clips=dict(character.clips if clips is None else clips),
                            **spawn)
