"""Choosing and creating the GL context: a pyglet window, or a headless EGL surface.

pyglet is imported here, lazily, and only when a renderer is created: ``pyglet.options['headless']``
must be set BEFORE ``pyglet.window`` / ``pyglet.gl`` are first imported (importing ``pyglet.gl``
creates a hidden shadow window on the current platform), so the choice is made exactly once per
process.
"""

from __future__ import annotations

import os
import sys
from typing import Any

from loci_ecs.errors import LociValueError

__all__ = ["RenderError", "display_available", "resolve_mode", "create_window"]


class RenderError(LociValueError):
    """The renderer cannot do what was asked (no GL context, bad mode, bad inputs)."""


def display_available() -> bool:
    """True when a windowing system is reachable (DISPLAY or WAYLAND_DISPLAY set, or macOS/Windows)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def resolve_mode(mode: str = "auto") -> str:
    """``"auto"`` -> ``"window"`` when a display exists, else ``"headless"``; the others pass through."""
    if mode not in ("auto", "window", "headless"):
        raise RenderError(f"Expected mode 'auto', 'window' or 'headless', got {mode!r}.")
    if mode == "auto":
        return "window" if display_available() else "headless"
    return mode


def _pyglet(headless: bool) -> Any:
    already = "pyglet.window" in sys.modules or "pyglet.gl" in sys.modules
    import pyglet

    if already and bool(pyglet.options["headless"]) != headless:
        raise RenderError(
            f"pyglet was already imported in {'headless' if pyglet.options['headless'] else 'window'} mode; "
            f"cannot switch to {'headless' if headless else 'window'} mode in the same process."
        )
    if not already:
        pyglet.options["headless"] = headless
        pyglet.options["shadow_window"] = False
    import pyglet.gl  # noqa: F401
    import pyglet.window  # noqa: F401

    return pyglet


def create_window(width: int, height: int, mode: str = "auto", title: str = "loci-ecs") -> tuple[Any, Any, str]:
    """Create the window (visible, resizable) or a hidden headless surface of ``width x height``.

    Returns (pyglet module, window, resolved mode). Raises RenderError when no context can be made.
    """
    if int(width) <= 0 or int(height) <= 0:
        raise RenderError(f"Expected a positive size, got {width}x{height}.")
    mode = resolve_mode(mode)
    headless = mode == "headless"
    try:
        pyglet = _pyglet(headless)
        gl = pyglet.gl
        # Ask for 8 bits per channel explicitly: without it EGL may hand out an RGB565 surface.
        configs = [gl.Config(double_buffer=True, depth_size=24, red_size=8, green_size=8, blue_size=8,
                             alpha_size=8, major_version=3, minor_version=3, forward_compatible=True),
                   gl.Config(double_buffer=True, depth_size=24, red_size=8, green_size=8, blue_size=8), None]
        last: Exception | None = None
        for config in configs:
            try:
                kw = dict(width=int(width), height=int(height), caption=title, config=config)
                if headless:
                    window = pyglet.window.Window(visible=False, **kw)
                else:
                    window = pyglet.window.Window(resizable=True, vsync=False, **kw)
                break
            except Exception as err:  # a config the platform refuses: try the default one
                last = err
        else:
            raise last  # type: ignore[misc]
    except RenderError:
        raise
    except Exception as err:
        what = "a headless EGL context" if headless else "a window"
        raise RenderError(f"Cannot create {what} for OpenGL 3.3: {type(err).__name__}: {err}") from err
    version = gl.gl_info.get_version()
    if tuple(version[:2]) < (3, 3):
        window.close()
        raise RenderError(f"Expected OpenGL >= 3.3, got {gl.gl_info.get_version_string()}.")
    return pyglet, window, mode
