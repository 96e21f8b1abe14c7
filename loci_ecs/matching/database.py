"""The motion-matching database: merged per-clip features, normalisation, tags, search bounds, .npz file.

Frames of all clips are packed end to end (clip ``c`` occupies ``clip_offset[c] : clip_offset[c] +
clip_n_frames[c]``). Features are normalised per group as in Holden's Motion-Matching code: every
column of a group shares one scale, the square root of the group's mean per-column variance,
divided by the group's user weight; ``normalised = (raw - mean) / scale``. The search cost is the
squared Euclidean distance between normalised rows.

Tags: a per-frame ``uint64`` bit mask; bit ``k`` is ``tag_names[k]``. A frame that is not searchable
(no future, or a loop's seam frame) has mask 0, so one test ``frame_tags[i] & query_mask`` covers
both. Search bounds (axis-aligned boxes over the normalised features of the searchable frames of
each block of :data:`BLOCK` = 128 frames, with each block's tag union) are derived on build and on
load, never stored. The blocks are not runs of consecutive database frames: :func:`search_tables`
lays the searchable frames out in a search order (grouped by tag mask, then a k-d split of each
group down to whole blocks), so a block holds frames that are close in feature space, whatever
clip or tiled copy they come from, and its box is tight. ``block_frame`` maps that order back to frames.

The .npz holds the packed arrays, the clip list (names, loop flags, rates) and a content hash of
the inputs (skeleton, clips, loop flags, tags, feature weights). :meth:`MatchingDatabase.load`
given the clips it should match refuses a stale file with :class:`~loci_ecs.errors.LociValueError`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np
from numba import njit

from loci_ecs.errors import LociValueError
from loci_ecs.matching.features import GROUP_SIZES, GROUPS, N_FEATURES, ClipFeatures, group_slices

__all__ = [
    "BLOCK", "ALL_TAGS", "FORMAT_VERSION", "SearchTables", "PlaybackTables",
    "MatchingDatabase", "normalise_weights", "search_order", "search_tables",
]

BLOCK = 128   # frames per search block (one box bound, one SIMD scan; 64 and 256 measured slower)
ALL_TAGS = np.uint64(0xFFFFFFFFFFFFFFFF)
FORMAT_VERSION = 1


class SearchTables(NamedTuple):
    """What the search kernel reads (F database frames, D features, S slots of the search order, a
    multiple of W = :data:`BLOCK`, in NB = S / W blocks).

    features : (F, D) float32 normalised ; frame_tags : (F,) uint64 (0 = not searchable) -- database order
    feature_order : (D,) int64 -- the feature column stored at row ``k`` of the blocks and boxes
        (features by decreasing variance, so a partial sum over the first rows grows fast)
    block_features : (NB, D, W) float32 -- slot ``W b + j`` holds feature ``feature_order[k]`` at
        ``block_features[b, k, j]`` (feature-major, so one feature of a block's W frames is one
        contiguous run the SIMD loop reads)
    block_tags : (S,) uint64 ; block_frame : (S,) int32 -- each slot's tags and database frame
        (padding slots: tag 0, frame -1, features 0)
    block_min, block_max : (D, NB) float32 -- each block's box, rows in ``feature_order``, feature-major
    block_union : (NB,) uint64 -- the tags of a block's frames (one mask, or 0 for an empty block)
    Empty blocks have boxes (inf, -inf) and tag 0.
    """

    features: np.ndarray
    frame_tags: np.ndarray
    feature_order: np.ndarray
    block_features: np.ndarray
    block_tags: np.ndarray
    block_frame: np.ndarray
    block_min: np.ndarray
    block_max: np.ndarray
    block_union: np.ndarray


class PlaybackTables(NamedTuple):
    """What the playback / inertialization kernels read (F frames, B bones, C clips).

    rotations : (F, B, 4) float32 — local rotations, root heading removed
    angular_velocity : (F, B, 3) float32 ; root_height : (F,) float32
    root_velocity : (F, 3) float32 — (vx, vz) heading frame, yaw rate
    frame_clip : (F,) int32 ; clip_offset, clip_n_frames : (C,) int64 ; clip_loop : (C,) bool
    clip_frame_time : (C,) float64
    """

    rotations: np.ndarray
    angular_velocity: np.ndarray
    root_height: np.ndarray
    root_velocity: np.ndarray
    frame_clip: np.ndarray
    clip_offset: np.ndarray
    clip_n_frames: np.ndarray
    clip_loop: np.ndarray
    clip_frame_time: np.ndarray


def normalise_weights(weights: Mapping[str, float] | None) -> np.ndarray:
    """Per-group weights in :data:`GROUPS` order (missing groups weigh 1); shape (n_groups,), float64."""
    w = dict.fromkeys(GROUPS, 1.0)
    for k, v in (weights or {}).items():
        if k not in w:
            raise LociValueError(f"Unknown feature group {k!r}; groups are {list(GROUPS)}.")
        v = float(v)
        if not (np.isfinite(v) and v >= 0.0):
            raise LociValueError(f"Expected a finite weight >= 0 for group {k!r}, got {v!r}.")
        w[k] = v
    return np.array([w[g] for g in GROUPS])


def _block_bounds(features: np.ndarray, tags: np.ndarray, size: int):
    f, d = features.shape
    nb = (f + size - 1) // size
    pad = nb * size - f
    feat = np.concatenate([features, np.zeros((pad, d), features.dtype)])
    t = np.concatenate([tags, np.zeros(pad, tags.dtype)]).reshape(nb, size)
    ok = (t != 0)[..., None]
    blocks = feat.reshape(nb, size, d)
    lo = np.where(ok, blocks, np.inf).min(axis=1).astype(np.float32)
    hi = np.where(ok, blocks, -np.inf).max(axis=1).astype(np.float32)
    union = np.bitwise_or.reduce(t, axis=1).astype(np.uint64)
    return np.ascontiguousarray(lo), np.ascontiguousarray(hi), np.ascontiguousarray(union)


@njit(cache=True)
def _principal_projection(x, iterations=6):
    """Projections ``(n,)`` float64 of rows ``x (n, D)`` float32 on their principal direction, by
    power iteration from the widest feature's axis (deterministic; a loop, as numpy's small BLAS
    calls and temporaries cost more than the arithmetic here)."""
    n, d = x.shape
    mean = np.zeros(d)
    lo = np.full(d, np.inf)
    hi = np.full(d, -np.inf)
    for i in range(n):
        for k in range(d):
            v = np.float64(x[i, k])
            mean[k] += v
            lo[k] = min(lo[k], v)
            hi[k] = max(hi[k], v)
    mean /= n
    u = np.zeros(d)
    u[np.argmax(hi - lo)] = 1.0
    proj = np.empty(n)
    for it in range(iterations + 1):
        for i in range(n):
            t = 0.0
            for k in range(d):
                t += (x[i, k] - mean[k]) * u[k]
            proj[i] = t
        if it == iterations:
            break
        v = np.zeros(d)
        for i in range(n):
            for k in range(d):
                v[k] += (x[i, k] - mean[k]) * proj[i]
        norm = np.sqrt((v * v).sum())
        if norm <= 0.0:
            break   # all rows equal: any order is a median split
        u = v / norm
    return proj


def _kd_order(features: np.ndarray, rows: np.ndarray) -> list[np.ndarray]:
    """``rows`` split recursively at the median of their projection on their principal direction
    (blocks more compact than splits on one feature: -5 to -14 % search time measured), cut at a
    multiple of :data:`BLOCK` slots, so every aligned run of ``BLOCK`` slots is one subtree
    (leaves of at most ``BLOCK`` rows, in order; only a subtree's last leaf is short)."""
    out: list[np.ndarray] = []
    stack = [rows]
    while stack:
        r = stack.pop()
        if r.size <= BLOCK:
            out.append(r)
            continue
        r = r[np.argsort(_principal_projection(features[r]), kind="stable")]
        cut = max(BLOCK, (r.size // BLOCK + 1) // 2 * BLOCK)
        if cut >= r.size:
            cut = (r.size - 1) // BLOCK * BLOCK
        stack.append(r[cut:])   # popped after the first half: the halves stay in order
        stack.append(r[:cut])
    return out


def search_order(features: np.ndarray, frame_tags: np.ndarray) -> np.ndarray:
    """Search-order slots -> database frame (-1 for padding), shape (S,) int32, S a multiple of :data:`BLOCK`.

    Searchable frames only, grouped by tag mask (each group padded to whole blocks, so a block's
    tag union is one mask and tag tests skip whole groups), each group in k-d order.
    """
    parts = []
    for t in np.unique(frame_tags[frame_tags != 0]):
        rows = np.flatnonzero(frame_tags == t)
        leaves = _kd_order(features, rows)
        parts.append(np.concatenate([np.concatenate([lf, np.full(BLOCK - lf.size, -1)]) for lf in leaves]))
    if not parts:
        return np.full(BLOCK, -1, np.int32)
    return np.concatenate(parts).astype(np.int32)


def search_tables(features: np.ndarray, frame_tags: np.ndarray) -> SearchTables:
    """Search tables over normalised ``features (F, D)`` and ``frame_tags (F,) uint64``."""
    feat = np.ascontiguousarray(features, dtype=np.float32)
    tags = np.ascontiguousarray(frame_tags, dtype=np.uint64)
    if feat.ndim != 2 or tags.shape != (feat.shape[0],):
        raise LociValueError(f"Expected features (F, D) and frame_tags (F,), got {feat.shape} and {tags.shape}.")
    d = feat.shape[1]
    order = search_order(feat, tags)
    real = order >= 0
    live = feat[tags != 0].astype(np.float64)
    # decreasing variance: the partial sums the kernel tests after each chunk of rows grow fastest
    var = live.var(axis=0) if live.shape[0] else np.zeros(d)
    forder = np.argsort(-var, kind="stable").astype(np.int64)
    bfeat = np.zeros((order.size, d), np.float32)
    bfeat[real] = feat[order[real]][:, forder]
    btags = np.zeros(order.size, np.uint64)
    btags[real] = tags[order[real]]
    lo, hi, union = _block_bounds(bfeat, btags, BLOCK)
    c = np.ascontiguousarray
    return SearchTables(feat, tags, forder, c(bfeat.reshape(-1, BLOCK, d).transpose(0, 2, 1)), btags, order,
                        c(lo.T), c(hi.T), union)


class MatchingDatabase:
    """Packed frames of all clips, ready to search and play (F frames, B bones, C clips, D = 27).

    raw_features : (F, D) float64 ; features : (F, D) float32 normalised ; mean, scale : (D,) float64
    weights : (n_groups,) float64 (``GROUPS`` order) ; frame_tags : (F,) uint64 ; tag_names : list[str]
    searchable : (F,) bool ; contacts : (F, 2) bool ; root_xz : (F, 2), root_yaw : (F,) float64
    clip_names : tuple[str] ; clip_loop : (C,) bool ; plus the :class:`PlaybackTables` arrays.
    bone_names : tuple[str] ; content_hash : str
    """

    def __init__(self, bone_names: Sequence[str], clip_names: Sequence[str], clip_loop, clip_frame_time,
                 per_clip: Sequence[ClipFeatures], frame_tag_bits: Sequence[np.ndarray], tag_names: Sequence[str],
                 weights: np.ndarray, content_hash_: str, mean: np.ndarray | None = None,
                 scale: np.ndarray | None = None):
        self.bone_names = tuple(bone_names)
        self.clip_names = tuple(clip_names)
        self.clip_loop = np.asarray(clip_loop, dtype=bool)
        self.clip_frame_time = np.asarray(clip_frame_time, dtype=np.float64)
        self.clip_n_frames = np.array([c.features.shape[0] for c in per_clip], dtype=np.int64)
        self.clip_offset = np.zeros(len(per_clip), dtype=np.int64)
        np.cumsum(self.clip_n_frames[:-1], out=self.clip_offset[1:])
        self.tag_names = list(tag_names)
        self.weights = np.asarray(weights, dtype=np.float64)
        self.content_hash = str(content_hash_)
        cat = np.concatenate
        self.raw_features = cat([c.features for c in per_clip]).astype(np.float64)
        self.searchable = cat([c.searchable for c in per_clip])
        self.frame_tags = np.where(self.searchable, cat(frame_tag_bits).astype(np.uint64), np.uint64(0))
        self.rotations = np.ascontiguousarray(cat([c.rotations for c in per_clip]), dtype=np.float32)
        self.angular_velocity = np.ascontiguousarray(cat([c.angular_velocity for c in per_clip]), dtype=np.float32)
        self.root_height = np.ascontiguousarray(cat([c.root_height for c in per_clip]), dtype=np.float32)
        self.root_velocity = np.ascontiguousarray(cat([c.root_velocity for c in per_clip]), dtype=np.float32)
        self.root_xz = cat([c.root_xz for c in per_clip])
        self.root_yaw = cat([c.root_yaw for c in per_clip])
        self.contacts = cat([c.contacts for c in per_clip])
        self.frame_clip = np.repeat(np.arange(len(per_clip), dtype=np.int32), self.clip_n_frames)
        if mean is None or scale is None:
            mean, scale = self._normalisation()
        self.mean = np.asarray(mean, dtype=np.float64)
        self.scale = np.asarray(scale, dtype=np.float64)
        self.features = np.ascontiguousarray((self.raw_features - self.mean) / self.scale, dtype=np.float32)
        self.search = search_tables(self.features, self.frame_tags)
        self.playback = PlaybackTables(self.rotations, self.angular_velocity, self.root_height, self.root_velocity,
                                       self.frame_clip, self.clip_offset, self.clip_n_frames, self.clip_loop,
                                       self.clip_frame_time)

    def _normalisation(self) -> tuple[np.ndarray, np.ndarray]:
        x = self.raw_features[self.searchable]
        if x.shape[0] == 0:
            raise LociValueError("No searchable frame: every clip is shorter than the 1 s future and none loops.")
        mean = x.mean(axis=0)
        scale = np.empty(N_FEATURES)
        for (g, sl), w in zip(group_slices().items(), self.weights):
            std = float(np.sqrt(np.mean(x[:, sl].var(axis=0))))
            std = std if std > 1e-8 else 1.0
            scale[sl] = std / w if w > 0 else np.inf  # weight 0: the group drops out of the cost
        return mean, scale

    # -- sizes and lookups ------------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return int(self.features.shape[0])

    @property
    def n_bones(self) -> int:
        return len(self.bone_names)

    @property
    def n_features(self) -> int:
        return N_FEATURES

    def tag_mask(self, *names: str) -> np.uint64:
        """The query mask that selects frames carrying any of ``names`` (no names: every tag)."""
        if not names:
            return ALL_TAGS
        m = 0
        for n in names:
            if n not in self.tag_names:
                raise LociValueError(f"Unknown tag {n!r}; this database has {self.tag_names}.")
            m |= 1 << self.tag_names.index(n)
        return np.uint64(m)

    def clip_frames(self, name: str) -> slice:
        """Packed frame range of clip ``name``."""
        if name not in self.clip_names:
            raise LociValueError(f"No clip {name!r} in this database; clips: {list(self.clip_names)}.")
        c = self.clip_names.index(name)
        return slice(int(self.clip_offset[c]), int(self.clip_offset[c] + self.clip_n_frames[c]))

    def normalise(self, raw: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``(raw - mean) / scale`` for query rows ``raw (..., D)``, float32."""
        res = (np.asarray(raw, dtype=np.float64) - self.mean) / self.scale
        if out is None:
            return res.astype(np.float32)
        out[...] = res
        return out

    def __repr__(self) -> str:
        return (f"MatchingDatabase({len(self.clip_names)} clips, {self.n_frames} frames, "
                f"{int(self.searchable.sum())} searchable, tags {self.tag_names})")

    # -- file -----------------------------------------------------------------------------
    _PER_FRAME = ("raw_features", "searchable", "frame_tags", "rotations", "angular_velocity", "root_height",
                  "root_velocity", "root_xz", "root_yaw", "contacts")

    def save(self, path: str | Path) -> Path:
        """Write one .npz (arrays, clip list, tag names, weights, normalisation, content hash)."""
        path = Path(path)
        arrays = {k: getattr(self, k) for k in self._PER_FRAME}
        np.savez(path, format_version=np.int64(FORMAT_VERSION), bone_names=np.array(self.bone_names),
                 clip_names=np.array(self.clip_names), clip_loop=self.clip_loop,
                 clip_frame_time=self.clip_frame_time, clip_n_frames=self.clip_n_frames,
                 tag_names=np.array(self.tag_names, dtype=str), weights=self.weights, mean=self.mean,
                 scale=self.scale, content_hash=np.array(self.content_hash), **arrays)
        return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")

    @classmethod
    def load(cls, path: str | Path, expect_hash: str | None = None, **expect: Any) -> "MatchingDatabase":
        """Read a .npz written by :meth:`save`.

        expect_hash : the hash the caller's inputs give (see :func:`loci_ecs.matching.build.expected_hash`), or None.
        expect : alternatively the inputs themselves, passed to :func:`loci_ecs.matching.build.expected_hash`
            (``clips=..., skeleton=..., loop=..., tags=..., weights=...``).
        A file whose hash differs (its clips changed) raises :class:`LociValueError`.
        """
        path = Path(path)
        try:
            z = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise LociValueError(f"{path}: not a matching database ({exc}).") from None
        with z:
            if "format_version" not in z or int(z["format_version"]) != FORMAT_VERSION:
                raise LociValueError(f"{path}: not a matching database of format {FORMAT_VERSION}.")
            stored = str(z["content_hash"])
            if expect:
                from loci_ecs.matching.build import expected_hash

                expect_hash = expected_hash(**expect)
            if expect_hash is not None and expect_hash != stored:
                raise LociValueError(f"{path}: stale matching database: it was built from other clips or settings "
                                     f"(hash {stored[:12]}, the given inputs hash to {expect_hash[:12]}); rebuild it.")
            n = z["clip_n_frames"]
            cuts = np.cumsum(n)[:-1]
            split = {k: np.split(z[k], cuts) for k in cls._PER_FRAME}
            per_clip = [ClipFeatures(features=split["raw_features"][c], searchable=split["searchable"][c],
                                     rotations=split["rotations"][c], root_height=split["root_height"][c],
                                     root_xz=split["root_xz"][c], root_yaw=split["root_yaw"][c],
                                     root_velocity=split["root_velocity"][c],
                                     angular_velocity=split["angular_velocity"][c], contacts=split["contacts"][c])
                        for c in range(n.size)]
            db = cls(tuple(str(s) for s in z["bone_names"]), tuple(str(s) for s in z["clip_names"]), z["clip_loop"],
                     z["clip_frame_time"], per_clip, split["frame_tags"], [str(s) for s in z["tag_names"]],
                     z["weights"], stored, mean=z["mean"], scale=z["scale"])
        return db


assert len(GROUPS) == len(GROUP_SIZES)
