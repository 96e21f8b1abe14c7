"""BankSystem: the base class for batched systems, built-in and user-written alike.

A batched system sees whole actor banks, never single entities: ``process_bank(bank, dt)`` is
called once per bank that has live actors, and works on rows ``[0, bank.n)`` of the bank's
arrays (``bank.position``, ``bank.field("health")``, ``bank.params["speed"]``, ...). Place one
with ``sim.add_system(system, before="playheads")``; the slot names are the pipeline's stages
(:data:`loci_ecs.systems.pipeline.STAGES`).

    class Regen(loci_ecs.BankSystem):
        def process_bank(self, bank, dt):
            h = bank.field("health")
            np.minimum(h + 5.0 * dt, 100.0, out=h)

Per-entity logic is a plain ``esper.Processor``; esper runs it inside the simulation's world,
so ``esper.get_components(Transform, Health)`` works there.
"""

from __future__ import annotations

from typing import Any

import esper

__all__ = ["BankSystem"]


class BankSystem(esper.Processor):
    """A batched system: override :meth:`process_bank`.

    sim : the Simulation it was added to (set by ``sim.add_system``; None before).
    """

    sim: Any = None

    def process(self, dt: float) -> None:
        for bank in self.sim.banks:
            if bank.n:
                self.process_bank(bank, dt)

    def process_bank(self, bank: Any, dt: float) -> None:
        """Work on rows ``[0, bank.n)`` of ``bank`` for a step of ``dt`` seconds."""
        raise NotImplementedError(f"{type(self).__name__} must define process_bank(bank, dt)")
