"""Command-line options every rendering demo shares, and what they mean for ``run_scene``."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_render_options", "headless_choice"]


def add_render_options(p: argparse.ArgumentParser, name: str) -> None:
    """--headless / --window / --no-render, --out DIR (PNG frames) and --every K."""
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--headless", action="store_true", help="force headless EGL rendering")
    mode.add_argument("--window", action="store_true", help="force a window")
    mode.add_argument("--no-render", action="store_true", help="simulate only")
    p.add_argument("--out", type=Path, default=Path("out") / name, help="headless: folder for PNG frames")
    p.add_argument("--every", type=int, default=0, help="headless: save every k-th frame (default: last only)")


def headless_choice(args: argparse.Namespace) -> bool | None:
    """True / False when forced, None to choose by whether a display exists."""
    return True if args.headless else (False if args.window else None)
