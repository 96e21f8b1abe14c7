"""Activities: several anim-trees of one actor, switched at run time with a crossfade.

An actor script may declare several activities (idle, walk, montage...). They are compiled into
ONE tree, an n-ary blend over the activities whose weights are the per-actor vector parameter
``ACTIVITY_WEIGHTS``, so all actors of a script share one template and one bank whatever
activity each is in. Switching writes a fade into four more parameters (from-weights, to-weights,
clock, fade length) and :func:`crossfade_weights` moves the weights linearly each frame; because
they are parameters they travel with the actor through swap-removes for free.
"""

from __future__ import annotations

from loci_ecs.errors import LociKeyError, LociValueError
from typing import Mapping

from numba import njit

from loci_ecs.animtree.spec import Blend, Tree

__all__ = ["ACTIVITY_WEIGHTS", "ACTIVITY_FROM", "ACTIVITY_TO", "ACTIVITY_CLOCK", "ACTIVITY_FADE",
           "activity_tree", "crossfade_weights"]

ACTIVITY_WEIGHTS = "__activity"
ACTIVITY_FROM = "__activity_from"
ACTIVITY_TO = "__activity_to"
ACTIVITY_CLOCK = "__activity_clock"
ACTIVITY_FADE = "__activity_fade"


def activity_tree(activities: Mapping[str, Tree], default: str) -> tuple[Tree, tuple[str, ...]]:
    """One tree blending every activity; returns it and the activity names in blend order.

    activities : name -> Tree (their ``params`` are merged; same name, same default expected).
    A single activity is returned as it is (no blend, no switching cost).
    """
    names = tuple(activities)
    if default not in activities:
        raise LociKeyError(f"Default activity {default!r} is not one of {list(names)}.")
    if len(names) == 1:
        return activities[default], names
    params: dict = {}
    for name, tree in activities.items():
        for key, value in tree.params.items():
            if key in params and params[key] != value:
                raise LociValueError(f"Activity {name!r} gives parameter {key!r} default {value!r}, "
                                 f"another activity gives {params[key]!r}.")
            params[key] = value
    one_hot = tuple(1.0 if n == default else 0.0 for n in names)
    params.update({ACTIVITY_WEIGHTS: one_hot, ACTIVITY_FROM: one_hot, ACTIVITY_TO: one_hot,
                   ACTIVITY_CLOCK: 0.0, ACTIVITY_FADE: 0.0})
    root = Blend(tuple(activities[n].root for n in names), weights=ACTIVITY_WEIGHTS, name="activities")
    return Tree(root, params), names


@njit(cache=True)
def crossfade_weights(params, n, col_weights, col_from, col_to, col_clock, col_fade, width, dt):
    """Advance every row's activity fade by ``dt`` and write the blended weights.

    params : (cap, n_param_values) float32; columns are the starts of the five activity parameters
    (the vector ones ``width`` wide). Weights = from + (to - from) * min(clock / fade, 1).
    """
    for r in range(n):
        clock = params[r, col_clock] + dt
        params[r, col_clock] = clock
        fade = params[r, col_fade]
        a = 1.0 if fade <= 0.0 else min(max(clock / fade, 0.0), 1.0)
        for k in range(width):
            f = params[r, col_from + k]
            params[r, col_weights + k] = f + (params[r, col_to + k] - f) * a
