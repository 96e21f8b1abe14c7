"""ActivitySystem: advances activity crossfades (see loci_ecs/activity.py) before sampling."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from loci_ecs.systems.base import BankSystem
from loci_ecs.activity import (
    ACTIVITY_CLOCK, ACTIVITY_FADE, ACTIVITY_FROM, ACTIVITY_TO, ACTIVITY_WEIGHTS, crossfade_weights,
)

__all__ = ["ActivitySet", "ActivitySystem", "activity_columns", "activity_leaves"]

def activity_columns(template) -> tuple[int, int, int, int, int, int] | None:
    """(weights, from, to, clock, fade, width) parameter columns, or None for a one-activity tree."""
    try:
        w = template.param_slice(ACTIVITY_WEIGHTS)
    except (KeyError, ValueError):
        return None
    cols = [template.param_slice(name).start for name in (ACTIVITY_FROM, ACTIVITY_TO, ACTIVITY_CLOCK, ACTIVITY_FADE)]
    return (w.start, *cols, w.stop - w.start)


def activity_leaves(template, n_activities: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per activity: (its leaf indices, its sequence indices), read from the compiled node program
    (activity k is the subtree of child k of the activity blend at the root)."""
    owner = np.full(template.n_leaves, -1)
    if n_activities > 1:
        root = template.n_nodes - 1
        start = int(template.child_start[root])
        for k in range(int(template.child_count[root])):
            for node in template.subtree_nodes(int(template.children[start + k])):
                leaf = int(template.node_leaf[node])
                if leaf >= 0:
                    owner[leaf] = k
    else:
        owner[:] = 0
    seq_of_leaf = np.asarray(template.node_encl_seq)[np.asarray(template.leaf_node)]
    out = []
    for k in range(n_activities):
        leaves = np.nonzero(owner == k)[0]
        seqs = np.unique(seq_of_leaf[leaves][seq_of_leaf[leaves] >= 0])
        out.append((leaves, seqs))
    return out


@dataclass(frozen=True)
class ActivitySet:
    """What a bank built from a script knows about its activities, derived once from the template.

    names : activity names in blend order; fade_ms : name -> crossfade into it (ms)
    cols : parameter columns of the crossfade, or None for a one-activity script
    leaves : per activity, (leaf indices, sequence indices) to restart on a switch
    """

    names: tuple[str, ...]
    fade_ms: dict
    cols: tuple[int, int, int, int, int, int] | None
    leaves: list

    @classmethod
    def for_template(cls, template, names, fade_ms) -> "ActivitySet":
        names = tuple(names)
        return cls(names, dict(fade_ms), activity_columns(template), activity_leaves(template, len(names)))


class ActivitySystem(BankSystem):
    """Advances the activity crossfades of banks spawned from scripts."""

    def process_bank(self, bank, dt: float) -> None:
        cols = bank.activities.cols if bank.activities is not None else None
        if cols is not None:
            crossfade_weights(bank.state.params, bank.n, *cols, float(dt))
