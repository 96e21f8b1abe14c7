"""ActivitySystem: advances activity crossfades (see loci_ecs/activity.py) before sampling."""

from __future__ import annotations

import esper

from loci_ecs.activity import (
    ACTIVITY_CLOCK, ACTIVITY_FADE, ACTIVITY_FROM, ACTIVITY_TO, ACTIVITY_WEIGHTS, crossfade_weights,
)

__all__ = ["ActivitySystem", "activity_columns"]


def activity_columns(template) -> tuple[int, int, int, int, int, int] | None:
    """(weights, from, to, clock, fade, width) parameter columns, or None for a one-activity tree."""
    try:
        w = template.param_slice(ACTIVITY_WEIGHTS)
    except (KeyError, ValueError):
        return None
    cols = [template.param_slice(name).start for name in (ACTIVITY_FROM, ACTIVITY_TO, ACTIVITY_CLOCK, ACTIVITY_FADE)]
    return (w.start, *cols, w.stop - w.start)


class ActivitySystem(esper.Processor):
    def __init__(self, sim):
        self.sim = sim

    def process(self, dt: float) -> None:
        for bank in self.sim.banks:
            cols = bank.activity_cols
            if cols is not None and bank.n:
                crossfade_weights(bank.state.params, bank.n, *cols, float(dt))
