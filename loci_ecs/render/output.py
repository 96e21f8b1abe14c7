"""Writing what the renderer drew: PNG screenshots, numbered PNG sequences, and MP4/GIF.

PNG goes through Pillow when it is installed, else pyglet's own image codecs. A sequence can also
be encoded: ``.mp4`` with ``ffmpeg`` (on PATH, else the binary shipped by imageio-ffmpeg), and
``.gif`` with Pillow. :func:`encoders` says which of these this machine has.
"""

from __future__ import annotations

from loci_ecs.errors import LociRuntimeError, LociValueError
import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

__all__ = ["save_png", "frame_path", "encoders", "encode_video", "record"]


def save_png(path, pixels: np.ndarray) -> Path:
    """Save ``pixels`` (ndarray, shape (H, W, 3 or 4), uint8, first row at the top) as a PNG."""
    path = Path(path)
    pixels = np.asarray(pixels)
    if pixels.ndim != 3 or pixels.shape[2] not in (3, 4) or pixels.dtype != np.uint8:
        raise LociValueError(f"Expected `pixels` as uint8 (H, W, 3|4), got {pixels.dtype} {pixels.shape}.")
    path.parent.mkdir(parents=True, exist_ok=True)
    rgb = np.ascontiguousarray(pixels[..., :3])
    try:
        from PIL import Image

        Image.fromarray(rgb, "RGB").save(path, optimize=True)
    except ImportError:
        import pyglet.image

        h, w = rgb.shape[:2]
        img = pyglet.image.ImageData(w, h, "RGB", rgb[::-1].tobytes())
        img.save(str(path))
    return path


def frame_path(pattern: str, index: int) -> Path:
    """``pattern`` with the frame number: ``"out/f_{:05d}.png"`` or ``"out/f_%05d.png"`` styles."""
    if "%" in pattern:
        return Path(pattern % index)
    if "{" in pattern:
        return Path(pattern.format(index))
    raise LociValueError(f"Expected a numbered pattern like 'frame_%05d.png' or 'frame_{{:05d}}.png', got {pattern!r}.")


def ffmpeg_exe() -> str | None:
    """The ffmpeg to run: the one on PATH, else the binary the imageio-ffmpeg package ships (a
    dependency, so MP4 works on a fresh machine), else None."""
    found = shutil.which("ffmpeg")
    if found:
        return found
    if importlib.util.find_spec("imageio_ffmpeg"):
        try:
            import imageio_ffmpeg

            return imageio_ffmpeg.get_ffmpeg_exe()
        except (RuntimeError, OSError):
            return None
    return None


def encoders() -> dict[str, str | None]:
    """Which encoder serves each container here: {'mp4': ffmpeg path | None, 'gif': 'pillow' | None}."""
    gif = "pillow" if importlib.util.find_spec("PIL") else None
    return {"mp4": ffmpeg_exe(), "gif": gif}


def encode_video(frames: Sequence[Path], path, fps: float = 30.0) -> Path:
    """Encode PNG ``frames`` into ``path`` (.mp4 or .gif). Raises ValueError naming what is missing."""
    path = Path(path)
    kind = path.suffix.lower().lstrip(".")
    have = encoders()
    if kind not in have:
        raise LociValueError(f"Expected a .mp4 or .gif output, got {path.name!r}.")
    if have[kind] is None:
        need = "ffmpeg on PATH or the imageio-ffmpeg package" if kind == "mp4" else "Pillow"
        raise LociValueError(f"Cannot write {path.name}: no {kind} encoder ({need}) is installed.")
    path.parent.mkdir(parents=True, exist_ok=True)
    if have[kind] == "pillow":
        from PIL import Image

        images = [Image.open(f).convert("RGB") for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0)
    else:
        listing = path.with_suffix(".frames.txt")
        listing.write_text("".join(f"file '{Path(f).resolve()}'\nduration {1.0 / fps}\n" for f in frames))
        done = subprocess.run([have[kind], "-y", "-loglevel", "error", "-f", "concat", "-safe", "0", "-i", str(listing),
                               "-pix_fmt", "yuv420p", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-r", str(fps),
                               "-frames:v", str(len(frames)), str(path)], capture_output=True, text=True)
        listing.unlink()
        if done.returncode != 0:
            raise LociRuntimeError(f"ffmpeg could not write {path}: {done.stderr.strip()[-500:]}")
    return path


def record(renderer: Any, path_pattern: str, frames: int, update: Callable[[int], None] | None = None,
           video: str | Path | None = None, fps: float = 30.0, progress: bool | None = None) -> list[Path]:
    """Draw and save ``frames`` numbered PNGs; optionally encode them into ``video`` (.mp4/.gif).

    update : called with the frame index before each frame is drawn (advance the simulation and
        submit batches there); when it draws itself (e.g. through a RenderSystem) it is not drawn twice.
    progress : print a progress line to stderr every 10 % (default: when frames >= 30).
    Returns the PNG paths.
    """
    frames = int(frames)
    if frames < 0:
        raise LociValueError(f"Expected frames >= 0, got {frames}.")
    show = frames >= 30 if progress is None else bool(progress)
    paths: list[Path] = []
    step = max(frames // 10, 1)
    for i in range(frames):
        before = renderer.frames_drawn
        if update is not None:
            update(i)
        if renderer.frames_drawn == before:
            renderer.draw()
        paths.append(save_png(frame_path(path_pattern, i), renderer.read_pixels()))
        if show and ((i + 1) % step == 0 or i + 1 == frames):
            print(f"recording: {i + 1}/{frames} frames ({100 * (i + 1) // frames}%)", file=sys.stderr, flush=True)
    if video is not None and paths:
        encode_video(paths, video, fps)
    return paths
