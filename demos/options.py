"""Command-line options every rendering demo shares, and what they mean for ``run_scene``.

Every demo takes ``--headless/--window/--no-render``, ``--out DIR``, ``--every K``,
``--screenshot FILE``, ``--width/--height`` and ``--threads N`` from here (plus its own
``--seconds``); ``loci-ecs --version`` is answered by the CLI. The CLI applies ``--threads`` before
a demo runs and copies the last PNG to ``--screenshot`` after it.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

__all__ = ["add_render_options", "headless_choice", "size_of", "apply_threads", "save_screenshot"]


def add_render_options(p: argparse.ArgumentParser, name: str) -> None:
    """The shared options (see the module docstring)."""
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--headless", action="store_true", help="force headless EGL rendering")
    mode.add_argument("--window", action="store_true", help="force a window")
    mode.add_argument("--no-render", action="store_true", help="simulate only")
    p.add_argument("--out", type=Path, default=Path("out") / name, help="headless: folder for PNG frames")
    p.add_argument("--every", type=int, default=0, help="headless: save every k-th frame (default: last only)")
    p.add_argument("--screenshot", type=Path, default=None, help="headless: also copy the last frame to this PNG")
    p.add_argument("--width", type=int, default=1280, help="image or window width (default 1280)")
    p.add_argument("--height", type=int, default=720, help="image or window height (default 720)")
    p.add_argument("--threads", type=int, default=1,
                   help="numba threads for the batched kernels (default 1: on a busy or small machine the "
                        "parallel kernels can cost more than they save; try 2+ for 10,000+ actors)")


def headless_choice(args: argparse.Namespace) -> bool | None:
    """True / False when forced, None to choose by whether a display exists."""
    return True if args.headless else (False if args.window else None)


def size_of(args: argparse.Namespace) -> tuple[int, int]:
    """(width, height) from the options."""
    return int(args.width), int(args.height)


def apply_threads(args: argparse.Namespace, label: str) -> None:
    """Use ``--threads`` numba threads and say so."""
    from loci_ecs.threads import set_threads

    got = set_threads(args.threads)
    print(f"{label}: {got} numba thread{'s' if got != 1 else ''}"
          + (f" (asked for {args.threads}; numba started with fewer)" if got != args.threads else ""),
          file=sys.stderr)


def save_screenshot(args: argparse.Namespace, label: str) -> None:
    """Copy the newest PNG the demo wrote under ``--out`` to ``--screenshot``."""
    if getattr(args, "screenshot", None) is None:
        return
    pngs = sorted(Path(args.out).glob("*.png"), key=lambda p: p.stat().st_mtime)
    if not pngs:
        print(f"{label}: no frame was written, so no screenshot", file=sys.stderr)
        return
    args.screenshot.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(pngs[-1], args.screenshot)
    print(f"{label}: screenshot {args.screenshot}", file=sys.stderr)
