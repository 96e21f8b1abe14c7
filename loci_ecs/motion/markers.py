"""Clip markers: named events at clip-local times, optionally tied to a bone, with a payload.

A marker at time ``t`` fires each time a playhead passes ``t`` (see the anim-event system for the
exact rules). Markers are authored on clips (procedural content, scripts) or detected
(foot contacts in mocap).
"""

from __future__ import annotations

from loci_ecs.errors import LociValueError
from dataclasses import dataclass
from typing import Any

__all__ = ["Marker"]


@dataclass(frozen=True)
class Marker:
    """One named event on a clip.

    name : str
        Event name, e.g. ``"foot_down"``.
    time : float
        Clip-local time in seconds, ``0 <= time <= clip.duration``.
    bone : str or None
        Name of the bone the event belongs to (e.g. ``"LeftFoot"``), or None.
    payload : Any
        Free user data delivered with the event (keep it small and immutable).
    """

    name: str
    time: float
    bone: str | None = None
    payload: Any = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise LociValueError(f"Expected a non-empty marker name, got {self.name!r}.")
        t = float(self.time)
        if not (t == t and abs(t) != float("inf")):
            raise LociValueError(f"Expected a finite marker time, got {self.time!r}.")
        object.__setattr__(self, "time", t)
