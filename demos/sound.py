"""Optional event sounds for the demos: a short synthesised tone per event name.

``beeper()`` returns a callable ``beep(event_name)`` when pyglet has a working audio driver, and
None when it has not (headless machines, CI): demos then stay silent instead of failing.
"""

from __future__ import annotations

import os
from typing import Callable

__all__ = ["beeper"]

TONES = {"foot_down": (0.04, 180), "jump": (0.08, 440), "land": (0.08, 260)}  # seconds, Hz


def beeper(tones: dict[str, tuple[float, float]] | None = None) -> Callable[[str], None] | None:
    # pyglet.media pulls in pyglet.gl, which needs a display unless headless was chosen first;
    # without a display there is no one to hear it anyway.
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return None
    try:
        import pyglet.media as media
        from pyglet.media.synthesis import Sine

        if media.get_audio_driver() is None:
            return None
        sources = {name: Sine(d, f) for name, (d, f) in (tones or TONES).items()}
    except Exception:  # no audio backend here: stay silent
        return None

    def beep(name: str) -> None:
        source = sources.get(name)
        if source is not None:
            source.play()

    return beep
