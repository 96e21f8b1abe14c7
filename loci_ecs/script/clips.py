"""Clip resolution and loading for scripts: search paths, BVH files and procedural clips.

A script names clips as written (``"female/Female1_B03_Walk1.bvh"``, ``"procedural:walk"``). A
*clip loader* turns such a name into a skeleton and a :class:`~loci_ecs.motion.SampledClip`:

    loader(name: str, search_paths: tuple[Path, ...]) -> LoadedClip | Mocap-like | (Skeleton, SampledClip)

``search_paths`` is the script's folder first, then the user's paths. A loader that cannot find a
name raises :class:`ClipNotFoundError` listing what it tried; any other exception it raises is
reported as a :class:`ScriptError` at the clip's element. Tests pass their own loader to use
synthetic clips; :class:`DefaultClipLoader` is the real one.
"""

from __future__ import annotations

from loci_ecs.errors import LociTypeError, LociValueError
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from loci_ecs.motion.sampled import SampledClip
from loci_ecs.script.errors import ClipNotFoundError
from loci_ecs.skeleton import Skeleton

__all__ = ["LoadedClip", "ClipLoader", "DefaultClipLoader", "resolve_clip_path", "as_loaded_clip", "PROCEDURAL_PREFIX"]

PROCEDURAL_PREFIX = "procedural:"


@dataclass(frozen=True)
class LoadedClip:
    """One loaded clip: its skeleton, its frames, and where it came from (a file path or ``procedural:x``)."""

    skeleton: Skeleton
    clip: SampledClip
    source: str


ClipLoader = Callable[[str, "tuple[Path, ...]"], Any]


def as_loaded_clip(result: Any, name: str) -> LoadedClip:
    """Normalise what a loader returned: a LoadedClip, an object with ``.skeleton`` and ``.clip`` (a Mocap),
    or a ``(skeleton, clip)`` pair."""
    if isinstance(result, LoadedClip):
        return result
    if isinstance(result, tuple) and len(result) == 2:
        skeleton, clip = result
        source = name
    elif hasattr(result, "skeleton") and hasattr(result, "clip"):
        skeleton, clip = result.skeleton, result.clip
        source = str(getattr(result, "source", None) or getattr(result, "path", None) or name)
    else:
        raise LociTypeError(f"Expected the clip loader to return a LoadedClip, a Mocap or a (Skeleton, SampledClip) pair"
                        f" for {name!r}, got {type(result).__name__}.")
    if not isinstance(skeleton, Skeleton):
        raise LociTypeError(f"Expected a Skeleton for clip {name!r}, got {type(skeleton).__name__}.")
    if not isinstance(clip, SampledClip):
        raise LociTypeError(f"Expected a SampledClip for clip {name!r}, got {type(clip).__name__}.")
    if clip.n_bones != skeleton.n_bones:
        raise LociValueError(f"Clip {name!r} animates {clip.n_bones} bones but its skeleton has {skeleton.n_bones}.")
    return LoadedClip(skeleton, clip, source)


def resolve_clip_path(name: str, search_paths: Sequence[str | Path]) -> Path:
    """The first existing file ``dir / name`` over ``search_paths`` (in order); absolute names stand alone.

    Raises :class:`ClipNotFoundError` listing every candidate tried.
    """
    p = Path(name).expanduser()
    candidates = [p] if p.is_absolute() else [Path(d) / p for d in search_paths]
    for c in candidates:
        if c.is_file():
            return c
    if not candidates:
        raise ClipNotFoundError(name, (), detail="no search paths were given")
    raise ClipNotFoundError(name, [str(c) for c in candidates])


class DefaultClipLoader:
    """Loads ``.bvh`` files (through :func:`loci_ecs.io.load_bvh`) and ``procedural:<name>`` clips.

    Files are cached by resolved path, size and modification time, so a hot-reloaded script that
    keeps its clips does not parse them again; procedural clips are built once per loader.
    """

    SUFFIXES = (".bvh",)

    def __init__(self):
        self._files: dict[Path, tuple[int, int, LoadedClip]] = {}
        self._procedural: tuple[Skeleton, dict[str, SampledClip]] | None = None

    def __call__(self, name: str, search_paths: tuple[Path, ...]) -> LoadedClip:
        if name.startswith(PROCEDURAL_PREFIX):
            return self._load_procedural(name)
        path = resolve_clip_path(name, search_paths)
        if path.suffix.lower() not in self.SUFFIXES:
            raise LociValueError(f"Clip {name!r} ({path}) has an unsupported file type; supported: "
                             f"{', '.join(self.SUFFIXES)} and {PROCEDURAL_PREFIX}<name>.")
        real = path.resolve()
        st = os.stat(real)
        hit = self._files.get(real)
        if hit is not None and hit[0] == st.st_mtime_ns and hit[1] == st.st_size:
            return hit[2]
        from loci_ecs.io import load_bvh  # the io package is optional until a BVH is actually named

        loaded = as_loaded_clip(load_bvh(path), name)
        loaded = LoadedClip(loaded.skeleton, loaded.clip, str(path))
        self._files[real] = (st.st_mtime_ns, st.st_size, loaded)
        return loaded

    def _load_procedural(self, name: str) -> LoadedClip:
        key = name[len(PROCEDURAL_PREFIX):]
        if self._procedural is None:
            try:
                from loci_ecs.procedural import humanoid, locomotion_clips
            except ImportError as exc:
                raise ClipNotFoundError(name, (), detail=f"procedural clips are unavailable ({exc})") from None
            skel = humanoid()
            skel = getattr(skel, "skeleton", skel)  # a Skeleton, or a model object holding one
            self._procedural = (skel, dict(locomotion_clips()))
        skel, clips = self._procedural
        if key not in clips:
            raise ClipNotFoundError(name, [f"{PROCEDURAL_PREFIX}{k}" for k in sorted(clips)],
                                    detail="no such procedural clip")
        return LoadedClip(skel, clips[key], name)
