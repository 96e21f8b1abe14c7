"""Building a matching database from clips or a BVH folder, locally or on a Dask cluster.

The unit of work is one clip: (load the file,) decide whether it loops, compute its features
(:func:`loci_ecs.matching.features.clip_features`) and its content digest. Jobs run

- in this process (``scheduler="serial"``),
- in a local process pool (``scheduler=None``, the default; ``concurrent.futures``), or
- on Dask (``scheduler="tcp://ADDRESS:PORT"`` or a ``distributed.Client``; the ``scale`` extra).

Results are merged in the input order (a mapping's order; a folder's files sorted by name), and
normalisation happens once after the merge, so every scheduler gives the same bytes.

Loops: ``loop=None`` detects them per clip: a clip loops when its last frame repeats its first
(local rotations with the root heading removed, and root height, within ``1e-4``), as the
procedural cycles do. Pass a bool, or a mapping name -> bool, to decide yourself.

Tags: ``tags`` maps a clip name to one tag for the whole clip (``"idle"``) or to ranges
``[("locomotion", start, stop), ...]`` of frames ``[start, stop)``; a frame may carry several.
Clips not named get the tag ``"default"``; frames of a named clip outside its ranges are not
searchable. At most 64 distinct tags.
"""

from __future__ import annotations

import glob
import hashlib
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from loci_ecs.errors import LociTypeError, LociValueError
from loci_ecs.math import quat_normalize
from loci_ecs.matching.database import FORMAT_VERSION, MatchingDatabase, normalise_weights
from loci_ecs.matching.features import N_FEATURES, clip_features, foot_bones
from loci_ecs.motion.library import remove_root_heading
from loci_ecs.motion.sampled import SampledClip
from loci_ecs.skeleton import Skeleton

__all__ = ["build_database", "expected_hash", "clip_loops", "clip_digest"]

DEFAULT_TAG = "default"


def clip_loops(clip: SampledClip, tol: float = 1e-4) -> bool:
    """True when the last frame repeats the first (root heading and ground position aside)."""
    if clip.n_frames < 3:
        return False
    q = quat_normalize(clip.rotations[[0, -1]])
    q[:, 0] = remove_root_heading(q[:, 0])
    dot = np.abs(np.sum(q[0] * q[1], axis=-1))
    height = abs(clip.root_positions[0, 1] - clip.root_positions[-1, 1])
    size = max(float(np.ptp(clip.root_positions[:, 1])), 1.0)
    return bool(np.all(dot > 1.0 - tol) and height <= tol * size)


def clip_digest(name: str, clip: SampledClip, loop: bool) -> str:
    """sha256 of one clip's name, rate, loop flag and data."""
    h = hashlib.sha256()
    h.update(f"{name}|{float(clip.frame_time)!r}|{bool(loop)}|".encode())
    h.update(np.ascontiguousarray(clip.rotations, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(clip.root_positions, dtype=np.float64).tobytes())
    if clip.translations is not None:
        h.update(np.ascontiguousarray(clip.translations, dtype=np.float64).tobytes())
    return h.hexdigest()


def _skeleton_digest(skeleton: Skeleton) -> str:
    h = hashlib.sha256()
    h.update("|".join(skeleton.names).encode())
    h.update(np.ascontiguousarray(skeleton.parents, dtype=np.int64).tobytes())
    h.update(np.ascontiguousarray(skeleton.rest_offsets, dtype=np.float64).tobytes())
    return h.hexdigest()


def _combine(skeleton_digest: str, clip_digests: Sequence[str], tags: Any, weights: np.ndarray, feet) -> str:
    h = hashlib.sha256()
    h.update(f"loci-matching v{FORMAT_VERSION} d{N_FEATURES}|{skeleton_digest}|{tuple(feet)}|".encode())
    for d in clip_digests:
        h.update(d.encode())
    h.update(repr(sorted((k, v if isinstance(v, str) else [tuple(r) for r in v]) for k, v in (tags or {}).items()))
             .encode())
    h.update(np.ascontiguousarray(weights, dtype=np.float64).tobytes())
    return h.hexdigest()


# -- inputs --------------------------------------------------------------------------------------
def _is_pathlike(x: Any) -> bool:
    return isinstance(x, (str, os.PathLike))


def _list_files(source: Any) -> list[Path]:
    if _is_pathlike(source):
        p = Path(source)
        files = sorted(p.glob("*.bvh")) if p.is_dir() else sorted(Path(f) for f in glob.glob(str(source)))
    else:
        files = [Path(f) for f in source]
    if not files:
        raise LociValueError(f"No BVH files found for {source!r}.")
    return files


def _loop_for(loop: Any, name: str) -> bool | None:
    if loop is None:
        return None
    if isinstance(loop, Mapping):
        v = loop.get(name)
        return None if v is None else bool(v)
    return bool(loop)


def _load(path: Path) -> tuple[Skeleton, SampledClip]:
    from loci_ecs.io import load_bvh

    m = load_bvh(path)
    return m.skeleton, m.clip


def _clip_job(job: tuple) -> tuple:
    """One unit of work: (name, clip or path, loop or None, skeleton or None, feet) -> results."""
    name, source, loop, skeleton, feet = job
    if isinstance(source, SampledClip):
        clip = source
    else:
        file_skeleton, clip = _load(Path(source))
        if skeleton is None:
            skeleton = file_skeleton
        elif not file_skeleton.same_topology(skeleton):
            raise LociValueError(f"{source}: its skeleton differs from the first file's; one database holds one "
                                 f"skeleton.")
    lp = clip_loops(clip) if loop is None else bool(loop)
    return name, lp, clip_digest(name, clip, lp), clip_features(skeleton, clip, lp, feet), float(clip.frame_time)


def _jobs(clips_or_dir: Any, skeleton: Skeleton | None, loop: Any, feet) -> tuple[Skeleton, list[tuple]]:
    if isinstance(clips_or_dir, Mapping):
        if not isinstance(skeleton, Skeleton):
            raise LociTypeError("build_database(clips: Mapping, skeleton=...) needs the clips' Skeleton.")
        jobs = []
        for name, clip in clips_or_dir.items():
            if not isinstance(clip, SampledClip):
                raise LociTypeError(f"Clip {name!r}: expected a SampledClip, got {type(clip).__name__}.")
            jobs.append((str(name), clip, _loop_for(loop, str(name)), skeleton, feet))
        if not jobs:
            raise LociValueError("Expected at least one clip.")
        return skeleton, jobs
    files = _list_files(clips_or_dir)
    if skeleton is None:
        skeleton, _ = _load(files[0])
    return skeleton, [(f.stem, str(f), _loop_for(loop, f.stem), skeleton, feet) for f in files]


def _check_tags(tags: Any, names: Sequence[str]) -> None:
    if tags is None:
        return
    if not isinstance(tags, Mapping):
        raise LociTypeError(f"Expected `tags` to be a mapping of clip name -> tag or ranges, got {type(tags).__name__}.")
    for k in tags:
        if k not in names:
            raise LociValueError(f"`tags` names clip {k!r}, which is not among the clips {list(names)}.")


def _tag_bits(tags: Any, names: Sequence[str], n_frames: Sequence[int]) -> tuple[list[str], list[np.ndarray]]:
    tag_names: list[str] = []

    def bit(t: str) -> np.uint64:
        if not isinstance(t, str) or not t:
            raise LociValueError(f"Expected non-empty string tags, got {t!r}.")
        if t not in tag_names:
            if len(tag_names) == 64:
                raise LociValueError("At most 64 distinct tags fit a frame's tag mask.")
            tag_names.append(t)
        return np.uint64(1) << np.uint64(tag_names.index(t))

    out = []
    for name, n in zip(names, n_frames):
        bits = np.zeros(n, dtype=np.uint64)
        spec = (tags or {}).get(name, DEFAULT_TAG)
        if isinstance(spec, str):
            bits |= bit(spec)
        else:
            for r in spec:
                try:
                    t, start, stop = r
                except (TypeError, ValueError):
                    raise LociValueError(f"Clip {name!r}: expected tag ranges (tag, start, stop), got {r!r}.") from None
                start, stop = int(start), int(stop)
                if not 0 <= start <= stop <= n:
                    raise LociValueError(f"Clip {name!r}: tag range [{start}, {stop}) is outside [0, {n}].")
                bits[start:stop] |= bit(t)
        out.append(bits)
    return tag_names, out


def _run(jobs: list[tuple], scheduler: Any, max_workers: int | None) -> list[tuple]:
    if scheduler == "serial" or (scheduler is None and len(jobs) == 1):
        return [_clip_job(j) for j in jobs]
    if scheduler is None:
        with ProcessPoolExecutor(max_workers=max_workers) as pool:
            return list(pool.map(_clip_job, jobs))
    if isinstance(scheduler, str):
        try:
            from distributed import Client
        except ImportError:  # pragma: no cover - depends on the extra
            raise LociValueError("scheduler=ADDRESS needs Dask: pip install 'loci-ecs[scale]'.") from None
        with Client(scheduler) as client:
            return client.gather(client.map(_clip_job, jobs, pure=False))
    if hasattr(scheduler, "map") and hasattr(scheduler, "gather"):
        return scheduler.gather(scheduler.map(_clip_job, jobs, pure=False))
    raise LociTypeError(f"Expected scheduler None, 'serial', a Dask scheduler address or a dask Client, got "
                        f"{scheduler!r}.")


def build_database(clips_or_dir: Mapping[str, SampledClip] | str | os.PathLike | Sequence[str | os.PathLike],
                   skeleton: Skeleton | None = None, *, loop: bool | Mapping[str, bool] | None = None,
                   tags: Mapping[str, Any] | None = None, weights: Mapping[str, float] | None = None,
                   feet: tuple[int | str, int | str] | None = None, scheduler: Any = None,
                   max_workers: int | None = None) -> MatchingDatabase:
    """A :class:`MatchingDatabase` from clips (a mapping name -> SampledClip, with their ``skeleton``) or
    BVH files (a folder, a glob pattern or a list of paths; one skeleton for all).

    weights : per feature group (see :data:`loci_ecs.matching.features.GROUPS`), default 1 each
    feet : (left, right) foot bones by name or index (default: found by name)
    scheduler : None (local process pool), ``"serial"``, a Dask address or a ``distributed.Client``
    """
    w = normalise_weights(weights)
    skel, jobs = _jobs(clips_or_dir, skeleton, loop, None)
    feet_idx = foot_bones(skel) if feet is None else tuple(skel.index(f) if isinstance(f, str) else int(f)
                                                          for f in feet)
    if len(feet_idx) != 2:
        raise LociValueError(f"Expected two feet (left, right), got {feet!r}.")
    jobs = [(n, s, lp, skel, feet_idx) for n, s, lp, _, _ in jobs]
    names = [j[0] for j in jobs]
    if len(set(names)) != len(names):
        raise LociValueError(f"Clip names must be unique, got {names}.")
    _check_tags(tags, names)
    results = _run(jobs, scheduler, max_workers)
    per_clip = [r[3] for r in results]
    loops = [r[1] for r in results]
    tag_names, bits = _tag_bits(tags, names, [c.features.shape[0] for c in per_clip])
    digest = _combine(_skeleton_digest(skel), [r[2] for r in results], tags, w, feet_idx)
    return MatchingDatabase(skel.names, names, loops, [r[4] for r in results], per_clip, bits, tag_names, w,
                            digest)


def expected_hash(clips: Any, skeleton: Skeleton | None = None, loop: Any = None, tags: Any = None,
                  weights: Mapping[str, float] | None = None, feet: Any = None) -> str:
    """The content hash :func:`build_database` would give for these inputs (computed serially)."""
    w = normalise_weights(weights)
    skel, jobs = _jobs(clips, skeleton, loop, None)
    feet_idx = foot_bones(skel) if feet is None else tuple(skel.index(f) if isinstance(f, str) else int(f)
                                                          for f in feet)
    digests = []
    for name, source, lp, _, _ in jobs:
        clip = source if isinstance(source, SampledClip) else _load(Path(source))[1]
        digests.append(clip_digest(name, clip, clip_loops(clip) if lp is None else lp))
    return _combine(_skeleton_digest(skel), digests, tags, w, feet_idx)
