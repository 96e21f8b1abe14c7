"""The ``<ik>`` element of actor scripts: look-at and foot-planting settings for the IK stage.

    <actor>
      <ik look-at="camera" weight="0.8"/>     <!-- or look-at="1.0, 1.6, 4.0" (a world point) -->
      <activities>...</activities>
    </actor>

Attributes (all optional): ``look-at`` — ``camera`` (follow the IK stage's camera) or ``x,y,z``
world metres; ``weight`` — look-at weight in [0, 1] (default 1); ``plant`` — foot-planting
weight in [0, 1] (default: the field's default, 1). The parser stores an :class:`IKSettings` as
``ActorScript.ik``; :meth:`loci_ecs.systems.ik.IKSystem.spawn_script` applies it at spawn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from loci_ecs.script.errors import ScriptValueError

__all__ = ["IKSettings", "parse_ik"]


@dataclass(frozen=True)
class IKSettings:
    """look_at : "camera", an (x, y, z) tuple, or None; weight : float; plant : float or None."""

    look_at: Any = None
    weight: float = 1.0
    plant: float | None = None


def parse_ik(el: Any, fail: Any) -> IKSettings | None:
    """IKSettings of an ``<ik>`` element (None when ``el`` is None); ``fail(cls, message, el,
    attr)`` makes the located error (the parser's ``_Compiler.fail``)."""
    if el is None:
        return None

    def unit(attr: str, default: float | None) -> float | None:
        text = el.get(attr)
        if text is None:
            return default
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not 0.0 <= v <= 1.0:
            raise fail(ScriptValueError, f"<ik {attr}> expects a number in [0, 1], got {text!r}.", el, attr)
        return v

    look = el.get("look-at")
    target: Any = None
    if look is not None:
        if look.strip() == "camera":
            target = "camera"
        else:
            parts = look.replace(",", " ").split()
            try:
                target = tuple(float(p) for p in parts)
            except ValueError:
                target = ()
            if len(target) != 3 or not all(math.isfinite(v) and abs(v) <= 1e6 for v in target):
                raise fail(ScriptValueError, f"<ik look-at> expects 'camera' or 'x,y,z' (metres), got {look!r}.",
                           el, "look-at")
    return IKSettings(look_at=target, weight=unit("weight", 1.0), plant=unit("plant", None))
