"""glTF 2.0 (.gltf / .glb): skinned characters and their animations in and out.

Reading keeps what the file says, complete, in this module's own classes, and converts to the
project's runtime types where that is exact:

- :class:`GltfAsset` — every node (name, parent, rest TRS; ``matrix`` nodes decomposed), every
  skin as a :class:`GltfSkin`, every animation as a :class:`GltfAnimation` (keyed channels, exact
  LINEAR / STEP / CUBICSPLINE evaluation) and every skinned primitive as a :class:`GltfMesh`.
- :class:`GltfSkin` — the skin's joints as a :class:`~loci_ecs.skeleton.Skeleton` in depth-first
  order (``joint_nodes`` maps bone -> node index), the rest pose as local translation, rotation
  and scale, the inverse bind matrices (reordered to bone order) and the world transform of the
  node above the skeleton root. Its Skeleton lives in *scene world space*: the rest world
  transform of the nodes above the root (e.g. CesiumMan's ``Z_UP`` node) is folded into the
  root, so +Y is up wherever the file's own scene says so.
- :meth:`GltfAsset.sampled_clip` — an animation resampled at a rate onto a skin, as a
  :class:`~loci_ecs.motion.sampled.SampledClip` (rotations, root positions, per-joint
  translations). Joint scales cannot be carried by the runtime clip: uniform scales are folded
  into the child translations (exact for joint positions), anything else is reported in
  ``warnings``. The exact, scale-aware path is :meth:`GltfAsset.node_world_matrices`.

Writing (:func:`save_gltf`) stores one node per bone, a skin over all bones, one animation per
clip (LINEAR keys at the clip's frames: rotation on every bone, translation on the root and on
every bone with a translation track) and optionally one skinned mesh. ``.glb`` is binary; a
``.gltf`` gets its buffer as an embedded data URI.

Errors: every failure is a :class:`GltfError` naming the file and the JSON pointer of the
offending object (``/animations/0/channels/3``), never a bare ``struct.error`` or ``KeyError``.
pygltflib reads the JSON object model; buffers, GLB chunks and accessors are decoded here with
numpy (every component type, normalized integers, ``byteStride``, matrix column padding, sparse
accessors, data URIs, external ``.bin`` files).
"""

from __future__ import annotations

from loci_ecs.errors import LociKeyError, LociTypeError, LociValueError
import base64
import json
import os
import struct
import urllib.parse
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from loci_ecs.fk import local_to_model
from loci_ecs.io.errors import MocapFileError
from loci_ecs.math import quat_from_matrix, quat_multiply, quat_normalize, quat_rotate, quat_slerp, quat_to_matrix
from loci_ecs.motion.sampled import SampledClip
from loci_ecs.skeleton import Skeleton

__all__ = [
    "GltfError", "GltfAsset", "GltfSkin", "GltfAnimation", "GltfChannel", "GltfMesh",
    "load_gltf", "save_gltf", "trs_to_matrix",
]

_GLB_MAGIC = 0x46546C67
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942

_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NORM_DIV = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_TYPE_SHAPE = {"SCALAR": (1,), "VEC2": (2,), "VEC3": (3,), "VEC4": (4,), "MAT2": (2, 2), "MAT3": (3, 3), "MAT4": (4, 4)}
_PATH_WIDTH = {"translation": 3, "rotation": 4, "scale": 3}
_INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")


class GltfError(MocapFileError):
    """A glTF file is malformed or uses something this reader does not support.

    pointer : str
        JSON pointer (RFC 6901) of the offending object, e.g. ``/animations/0/channels/3``;
        ``""`` is the whole document (a broken GLB header, unreadable JSON).
    """

    def __init__(self, reason: str, pointer: str = "", path: str | None = None):
        self.pointer = str(pointer)
        self.detail = str(reason)
        super().__init__(f"{self.pointer or '/'}: {reason}", None, None, path)


# ----------------------------------------------------------------------------------------------
# data classes


@dataclass
class GltfChannel:
    """One animated property of one node, as keyed in the file.

    node : int — target node index
    path : "translation" | "rotation" | "scale"
    interpolation : "LINEAR" | "STEP" | "CUBICSPLINE"
    times : ndarray, shape (n_keys,), float64 — strictly increasing seconds
    values : ndarray, shape (n_keys, width) (LINEAR, STEP) or (n_keys, 3, width) (CUBICSPLINE:
        in-tangent, value, out-tangent), float64; width is 3, or 4 for rotations (x, y, z, w)
    """

    node: int
    path: str
    interpolation: str
    times: np.ndarray
    values: np.ndarray

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """Values at times ``t`` (shape (n,)) -> (n, width), clamped to the first/last key (glTF rules)."""
        t = np.asarray(t, dtype=np.float64)
        times = self.times
        k = times.size
        cubic = self.interpolation == "CUBICSPLINE"
        vals = self.values[:, 1] if cubic else self.values
        if k == 1:
            out = np.repeat(vals[:1], t.size, axis=0)
            return quat_normalize(out) if self.path == "rotation" else out
        tc = np.clip(t, times[0], times[-1])
        i = np.clip(np.searchsorted(times, tc, side="right") - 1, 0, k - 2)
        t0, t1 = times[i], times[i + 1]
        dt = t1 - t0
        u = ((tc - t0) / dt)[:, None]
        if self.interpolation == "STEP":
            out = np.where(tc[:, None] >= t1[:, None], vals[i + 1], vals[i])
        elif cubic:
            p0, m0 = self.values[i, 1], self.values[i, 2] * dt[:, None]
            p1, m1 = self.values[i + 1, 1], self.values[i + 1, 0] * dt[:, None]
            u2, u3 = u * u, u * u * u
            out = ((2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * m0
                   + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * m1)
        elif self.path == "rotation":
            out = quat_slerp(quat_normalize(vals[i]), quat_normalize(vals[i + 1]), u[:, 0])
        else:
            out = (1.0 - u) * vals[i] + u * vals[i + 1]
        return quat_normalize(out) if self.path == "rotation" else out


@dataclass
class GltfAnimation:
    """One glTF animation: its channels, keyed as in the file.

    ``start`` / ``end`` are the first and last key time over all channels; a resampled clip runs
    from time 0 (glTF time 0) to ``end``, holding the first keys before ``start``.
    """

    name: str
    channels: list[GltfChannel]

    @property
    def start(self) -> float:
        return float(min((c.times[0] for c in self.channels), default=0.0))

    @property
    def end(self) -> float:
        return float(max((c.times[-1] for c in self.channels), default=0.0))

    @property
    def nodes(self) -> tuple[int, ...]:
        return tuple(sorted({c.node for c in self.channels}))

    def key_interval(self) -> float | None:
        """The smallest median key spacing over the channels (None with no multi-key channel)."""
        d = [float(np.median(np.diff(c.times))) for c in self.channels if c.times.size > 1]
        return min(d) if d else None


@dataclass
class GltfMesh:
    """One skinned (or plain) mesh primitive, ready to skin.

    positions : ndarray, shape (n_vertices, 3), float32 — mesh-space bind positions
    normals : ndarray, shape (n_vertices, 3), float32, or None
    joints : ndarray, shape (n_vertices, n_influences), uint16, or None — **bone indices of the
        skin's Skeleton** (the file's skin-joint slots remapped through ``GltfSkin.bone_of_slot``);
        n_influences is 4 (JOINTS_0) or 8 (JOINTS_0 + JOINTS_1)
    weights : ndarray, shape (n_vertices, n_influences), float32, or None — as stored (not renormalised)
    indices : ndarray, shape (n_indices,), uint32 — triangle list (generated 0..n-1 when absent)
    base_color : ndarray, shape (4,), float64 — material baseColorFactor (RGBA), white without material
    skin : int or None — index into ``GltfAsset.skins``
    node, mesh, primitive : int — where it came from (node -1 for a mesh no node instances)
    """

    positions: np.ndarray
    indices: np.ndarray
    normals: np.ndarray | None = None
    joints: np.ndarray | None = None
    weights: np.ndarray | None = None
    base_color: np.ndarray = field(default_factory=lambda: np.ones(4))
    skin: int | None = None
    node: int = -1
    mesh: int = 0
    primitive: int = 0
    name: str = ""

    @property
    def n_vertices(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_influences(self) -> int:
        return 0 if self.joints is None else int(self.joints.shape[1])


@dataclass
class GltfSkin:
    """A skin: its joints as a depth-first Skeleton, with everything a renderer needs.

    skeleton : Skeleton — bone i is node ``joint_nodes[i]``; names are the node names (made
        unique); ``rest_offsets[0]`` / ``bind_rotations[0]`` include the rest world transform above
        the root (``above_root``), other bones' are their node's rest translation / rotation
    joint_nodes : ndarray, shape (n_bones,), int32 — node index of each bone
    bone_of_slot : ndarray, shape (n_slots,), int32 — bone index of each entry of the file's
        ``skin.joints`` (the numbering JOINTS_0 uses)
    rest_translations, rest_rotations, rest_scales : ndarray, shapes (n_bones, 3), (n_bones, 4),
        (n_bones, 3) — the nodes' own local rest TRS, as in the file
    inverse_bind_matrices : ndarray, shape (n_bones, 4, 4), float64 — row-major, bone order
        (identity where the file gives none)
    above_root : ndarray, shape (4, 4) — rest world transform of the root bone's parent node
    root_parent : int — node index of that parent (-1 when the root is a scene root)
    world_scale : float — uniform scale folded into the Skeleton (1 unless a node above scales)
    """

    name: str
    skeleton: Skeleton
    joint_nodes: np.ndarray
    bone_of_slot: np.ndarray
    rest_translations: np.ndarray
    rest_rotations: np.ndarray
    rest_scales: np.ndarray
    inverse_bind_matrices: np.ndarray
    above_root: np.ndarray
    root_parent: int
    world_scale: float = 1.0
    warnings: list[str] = field(default_factory=list)

    @property
    def n_bones(self) -> int:
        return self.skeleton.n_bones


@dataclass
class GltfAsset:
    """A loaded glTF file.

    node_names : tuple of str, length n_nodes (unique; ``node<i>`` for unnamed nodes)
    node_parents : ndarray, shape (n_nodes,), int32 — -1 for roots
    node_order : ndarray, shape (n_nodes,), int32 — parents before children
    rest_translations, rest_rotations, rest_scales : ndarray, shapes (n_nodes, 3/4/3) — local rest
        TRS (``matrix`` nodes decomposed; ``node_matrices`` keeps their exact matrices)
    node_matrices : dict of int -> ndarray (4, 4) — nodes given by ``matrix`` (never animated)
    skins, animations, meshes : lists of GltfSkin, GltfAnimation, GltfMesh
    """

    node_names: tuple[str, ...]
    node_parents: np.ndarray
    node_order: np.ndarray
    rest_translations: np.ndarray
    rest_rotations: np.ndarray
    rest_scales: np.ndarray
    node_matrices: dict[int, np.ndarray]
    skins: list[GltfSkin]
    animations: list[GltfAnimation]
    meshes: list[GltfMesh]
    source: str | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def n_nodes(self) -> int:
        return len(self.node_names)

    def animation(self, which: int | str) -> GltfAnimation:
        if isinstance(which, str):
            for a in self.animations:
                if a.name == which:
                    return a
            raise LociKeyError(f"No animation named {which!r}; animations are {[a.name for a in self.animations]}.")
        return self.animations[int(which)]

    def node_trs(self, animation: int | str | GltfAnimation | None, times) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Local TRS of every node at ``times`` (shape (n_times,)).

        Returns translations (n_times, n_nodes, 3), rotations (n_times, n_nodes, 4), scales
        (n_times, n_nodes, 3); unanimated nodes hold their rest values.
        """
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        n = t.size
        tr = np.repeat(self.rest_translations[None], n, axis=0)
        rot = np.repeat(self.rest_rotations[None], n, axis=0)
        sc = np.repeat(self.rest_scales[None], n, axis=0)
        if animation is not None:
            anim = animation if isinstance(animation, GltfAnimation) else self.animation(animation)
            target = {"translation": tr, "rotation": rot, "scale": sc}
            for ch in anim.channels:
                target[ch.path][:, ch.node] = ch.evaluate(t)
        return tr, rot, sc

    def node_world_matrices(self, animation: int | str | GltfAnimation | None, times) -> np.ndarray:
        """World matrices of every node at ``times``: shape (n_times, n_nodes, 4, 4), row-major."""
        tr, rot, sc = self.node_trs(animation, times)
        local = trs_to_matrix(tr, rot, sc)
        for i, m in self.node_matrices.items():
            local[:, i] = m
        world = np.empty_like(local)
        for level in self._levels():  # parents are one level up: a loop over depth, not nodes
            par = self.node_parents[level]
            top = par < 0
            world[:, level[top]] = local[:, level[top]]
            world[:, level[~top]] = world[:, par[~top]] @ local[:, level[~top]]
        return world

    def _levels(self) -> list[np.ndarray]:
        levels = self.__dict__.get("_level_cache")
        if levels is None:
            depth = np.zeros(self.n_nodes, dtype=np.int64)
            for i in self.node_order:
                p = self.node_parents[i]
                depth[i] = 0 if p < 0 else depth[p] + 1
            levels = [np.nonzero(depth == d)[0] for d in range(int(depth.max(initial=0)) + 1)]
            self.__dict__["_level_cache"] = levels
        return levels

    def joint_world_matrices(self, skin: int, animation: int | str | GltfAnimation | None, times) -> np.ndarray:
        """World matrices of a skin's bones (bone order): shape (n_times, n_bones, 4, 4)."""
        return self.node_world_matrices(animation, times)[:, self.skins[skin].joint_nodes]

    def sample_times(self, animation: int | str | GltfAnimation, rate: float | None = None) -> np.ndarray:
        """Frame times used by :meth:`sampled_clip`: 0 .. end inclusive, evenly spaced.

        rate : frames per second; None takes the animation's own key spacing (30 fps when it has
            no multi-key channel). The frame count is ``round(end * rate) + 1`` and the spacing is
            adjusted so the last frame lands exactly on the last key.
        """
        anim = animation if isinstance(animation, GltfAnimation) else self.animation(animation)
        if rate is None:
            dt = anim.key_interval()
            rate = 30.0 if not dt else 1.0 / dt
        rate = float(rate)
        if not (np.isfinite(rate) and rate > 0.0):
            raise LociValueError(f"Expected `rate` > 0 frames per second, got {rate!r}.")
        end = anim.end
        n = max(int(round(end * rate)) + 1, 1)
        if n == 1:
            return np.zeros(1)
        return np.linspace(0.0, end, n)

    def joint_tracks(self, animation: int | str | GltfAnimation, skin: int = 0, rate: float | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The complete resampled local TRS of a skin's bones (bone order), nothing folded in.

        Returns times (n_frames,), translations (n_frames, n_bones, 3), rotations
        (n_frames, n_bones, 4), scales (n_frames, n_bones, 3).
        """
        times = self.sample_times(animation, rate)
        tr, rot, sc = self.node_trs(animation, times)
        nodes = self.skins[skin].joint_nodes
        return times, tr[:, nodes], rot[:, nodes], sc[:, nodes]

    def mocap(self, animation: int | str | GltfAnimation = 0, skin: int = 0, rate: float | None = None):
        """A :class:`~loci_ecs.io.mocap.Mocap` (skin Skeleton + :meth:`sampled_clip`) for the BVH-shaped pipeline."""
        from loci_ecs.io.mocap import Mocap

        return Mocap(self.skins[skin].skeleton, self.sampled_clip(animation, skin, rate), source=self.source,
                     warnings=list(self.skins[skin].warnings))

    def sampled_clip(self, animation: int | str | GltfAnimation, skin: int = 0, rate: float | None = None) -> SampledClip:
        """An animation resampled onto a skin's Skeleton (see the module docstring for scales).

        Returns a SampledClip with rotations (n_frames, n_bones, 4), root_positions (n_frames, 3)
        (world space, the nodes above the root applied per frame) and translations
        (n_frames, n_bones, 3) whenever a bone's translation differs from its rest offset.
        """
        anim = animation if isinstance(animation, GltfAnimation) else self.animation(animation)
        sk = self.skins[skin]
        times = self.sample_times(anim, rate)
        ft = float(times[1] - times[0]) if times.size > 1 else 1.0 / 30.0
        tr, rot, sc = self.node_trs(anim, times)
        nodes = sk.joint_nodes
        rot_b = rot[:, nodes].copy()
        tr_b = tr[:, nodes].copy()
        sc_b = sc[:, nodes]
        # Above the root: its world transform per frame (nodes above may be animated, e.g. nested skins).
        if sk.root_parent >= 0:
            # memoised per (animation, times): a file with many skins (RecursiveSkeletons: 84)
            # would otherwise evaluate the whole node hierarchy once per skin
            memo = self.__dict__.setdefault("_world_memo", {})
            key = (id(anim), times.tobytes())
            if key not in memo:
                memo.clear()
                memo[key] = (anim, self.node_world_matrices(anim, times))
            above = memo[key][1][:, sk.root_parent]
        else:
            above = np.repeat(np.eye(4)[None], times.size, axis=0)
        a_rot, a_scale, a_pos = _rigid_part(above)
        acc = np.empty(sc_b.shape[:2])  # accumulated uniform scale per bone
        uni = sc_b.mean(axis=-1)
        if np.any(np.abs(sc_b - uni[..., None]) > 1e-6):
            msg = f"Animation {anim.name!r} scales a joint non-uniformly; the clip uses the mean scale."
            if msg not in sk.warnings:
                sk.warnings.append(msg)
        parents = sk.skeleton.parents
        root_pos = a_pos + a_scale[:, None] * quat_rotate(a_rot, tr_b[:, 0])
        rot_b[:, 0] = quat_multiply(a_rot, rot_b[:, 0])
        acc[:, 0] = a_scale * uni[:, 0]
        for level in sk.skeleton.levels[1:]:
            par = parents[level]
            acc[:, level] = acc[:, par] * uni[:, level]
            tr_b[:, level] *= acc[:, par][..., None]
        tr_b[:, 0] = root_pos
        moved = np.abs(tr_b[:, 1:] - sk.skeleton.rest_offsets[None, 1:]).max(initial=0.0) > 1e-9
        return SampledClip(ft, quat_normalize(rot_b), root_pos, tr_b if moved else None, name=anim.name)


def trs_to_matrix(translation: np.ndarray, rotation: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """4x4 row-major matrices T * R * S from (..., 3), (..., 4) xyzw, (..., 3): shape (..., 4, 4)."""
    translation = np.asarray(translation, dtype=np.float64)
    lead = translation.shape[:-1]
    m = np.zeros(lead + (4, 4))
    m[..., :3, :3] = quat_to_matrix(np.asarray(rotation, dtype=np.float64)) * np.asarray(scale, dtype=np.float64)[..., None, :]
    m[..., :3, 3] = translation
    m[..., 3, 3] = 1.0
    return m


def _decompose(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """TRS of one affine 4x4 matrix (a negative determinant flips the x scale)."""
    a = m[:3, :3]
    s = np.linalg.norm(a, axis=0)
    if np.linalg.det(a) < 0:
        s[0] = -s[0]
    r = a / np.where(s == 0, 1.0, s)
    return m[:3, 3].copy(), quat_from_matrix(r), s


def _rigid_part(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotation (n, 4), uniform scale (n,) and translation (n, 3) of matrices (n, 4, 4)."""
    a = m[:, :3, :3]
    s = np.cbrt(np.linalg.det(a))
    s = np.where(np.abs(s) < 1e-12, 1.0, s)
    r = a / s[:, None, None]
    return quat_from_matrix(r), s, m[:, :3, 3].copy()


# ----------------------------------------------------------------------------------------------
# reading


class _Reader:
    """Decodes one document: buffers, buffer views and accessors, with JSON-pointer errors."""

    def __init__(self, gltf: Any, path: Path, glb_bin: bytes | None):
        self.g = gltf
        self.path = path
        self.glb_bin = glb_bin
        self._buffers: dict[int, bytes] = {}
        self._accessors: dict[int, np.ndarray] = {}

    def err(self, pointer: str, reason: str) -> GltfError:
        return GltfError(reason, pointer, str(self.path))

    def item(self, table: str, i: Any, pointer: str) -> Any:
        items = getattr(self.g, table) or []
        if not isinstance(i, int) or isinstance(i, bool) or not (0 <= i < len(items)):
            raise self.err(pointer, f"Expected an index into /{table} (0..{len(items) - 1}), got {i!r}.")
        return items[i]

    def buffer(self, i: int, pointer: str) -> bytes:
        if i in self._buffers:
            return self._buffers[i]
        buf = self.item("buffers", i, pointer)
        bp = f"/buffers/{i}"
        uri = buf.uri
        if uri is None:
            if i != 0 or self.glb_bin is None:
                raise self.err(bp, "Buffer has no uri and there is no GLB BIN chunk for it.")
            data = self.glb_bin
        elif uri.startswith("data:"):
            head, _, payload = uri.partition(",")
            try:
                data = base64.b64decode(payload, validate=True) if head.endswith(";base64") else urllib.parse.unquote_to_bytes(payload)
            except ValueError as e:
                raise self.err(bp, f"Cannot decode the data URI: {e}.") from None
        else:
            f = self.path.parent / urllib.parse.unquote(uri)
            try:
                data = f.read_bytes()
            except OSError as e:
                raise self.err(bp, f"Cannot read external buffer {str(f)!r}: {e.strerror or e}.") from None
        n = buf.byteLength
        if not isinstance(n, int) or n < 0 or len(data) < n:
            raise self.err(bp, f"Expected byteLength {n!r} <= the {len(data)} bytes present.")
        self._buffers[i] = data
        return data

    def view(self, i: int, pointer: str) -> tuple[bytes, int, int, int | None]:
        """(buffer bytes, view start, view length, byteStride) after bounds checks."""
        bv = self.item("bufferViews", i, pointer)
        vp = f"/bufferViews/{i}"
        data = self.buffer(bv.buffer, vp + "/buffer")
        off = bv.byteOffset or 0
        length = bv.byteLength
        if not isinstance(length, int) or off < 0 or length < 0 or off + length > len(data):
            raise self.err(vp, f"View [{off}, {off}+{length}) runs past its buffer of {len(data)} bytes.")
        return data, off, length, bv.byteStride

    def accessor(self, i: Any, pointer: str) -> np.ndarray:
        """Decoded accessor, shape (count, *type shape), float64 when float or normalized, else int64.

        Matrix accessors come back row-major (the file is column-major).
        """
        acc = self.item("accessors", i, pointer)
        if i in self._accessors:
            return self._accessors[i]
        ap = f"/accessors/{i}"
        ct = acc.componentType
        if ct not in _COMPONENT:
            raise self.err(ap + "/componentType", f"Unknown componentType {ct!r}.")
        if acc.type not in _TYPE_SHAPE:
            raise self.err(ap + "/type", f"Unknown accessor type {acc.type!r}.")
        shape = _TYPE_SHAPE[acc.type]
        count = acc.count
        if not isinstance(count, int) or count < 1:
            raise self.err(ap + "/count", f"Expected count >= 1, got {count!r}.")
        dt = np.dtype(_COMPONENT[ct]).newbyteorder("<")
        cs = dt.itemsize
        if len(shape) == 2:  # matrix columns start on 4-byte boundaries
            col = shape[0] * cs
            col_stride = (col + 3) // 4 * 4
            elem = col_stride * shape[1]
        else:
            col_stride = 0
            elem = shape[0] * cs
        normalized = bool(acc.normalized)
        if acc.bufferView is None:
            raw = np.zeros((count,) + shape, dtype=dt)
        else:
            data, voff, vlen, stride = self.view(acc.bufferView, ap + "/bufferView")
            stride = stride or elem
            off = acc.byteOffset or 0
            need = off + stride * (count - 1) + elem
            if off < 0 or need > vlen:
                raise self.err(ap, f"Accessor needs {need} bytes of bufferView {acc.bufferView}, which has {vlen} "
                                   f"(count {count}, stride {stride}, element {elem} bytes).")
            if (voff + off) % cs:
                raise self.err(ap + "/byteOffset", f"Offset {voff + off} is not a multiple of the component size {cs}.")
            if len(shape) == 2:
                raw = np.ndarray((count, shape[1], shape[0]), dtype=dt, buffer=data, offset=voff + off,
                                 strides=(stride, col_stride, cs)).transpose(0, 2, 1)
            else:
                raw = np.ndarray((count, shape[0]), dtype=dt, buffer=data, offset=voff + off, strides=(stride, cs))
            raw = np.array(raw)
        if acc.sparse is not None:
            raw = self._sparse(acc.sparse, raw, dt, shape, count, ap + "/sparse")
        if dt.kind == "f":
            out = raw.astype(np.float64)
        elif normalized:
            out = np.maximum(raw.astype(np.float64) / _NORM_DIV[ct], -1.0)
        else:
            out = raw.astype(np.int64)
        if len(shape) == 1 and shape[0] >= 1:
            out = out.reshape(count, shape[0])
        if dt.kind == "f" and not np.all(np.isfinite(out)):
            raise self.err(ap, "Accessor holds NaN or infinite values.")
        self._accessors[i] = out
        return out

    def _sparse(self, sp: Any, raw: np.ndarray, dt: np.dtype, shape: tuple, count: int, pointer: str) -> np.ndarray:
        n = sp.count
        if not isinstance(n, int) or not (1 <= n <= count):
            raise self.err(pointer + "/count", f"Expected 1 <= sparse count <= {count}, got {n!r}.")
        ict = sp.indices.componentType
        if ict not in (5121, 5123, 5125):
            raise self.err(pointer + "/indices/componentType", f"Sparse indices must be unsigned, got {ict!r}.")
        idt = np.dtype(_COMPONENT[ict]).newbyteorder("<")
        data, voff, vlen, _ = self.view(sp.indices.bufferView, pointer + "/indices/bufferView")
        off = sp.indices.byteOffset or 0
        if off + n * idt.itemsize > vlen:
            raise self.err(pointer + "/indices", "Sparse indices run past their bufferView.")
        idx = np.frombuffer(data, dtype=idt, count=n, offset=voff + off).astype(np.int64)
        if np.any(idx >= count) or np.any(np.diff(idx) <= 0):
            raise self.err(pointer + "/indices", f"Sparse indices must be strictly increasing and < {count}.")
        data, voff, vlen, _ = self.view(sp.values.bufferView, pointer + "/values/bufferView")
        off = sp.values.byteOffset or 0
        k = int(np.prod(shape))
        if len(shape) == 2:
            raise self.err(pointer, "Sparse matrix accessors are not supported.")
        if off + n * k * dt.itemsize > vlen:
            raise self.err(pointer + "/values", "Sparse values run past their bufferView.")
        vals = np.frombuffer(data, dtype=dt, count=n * k, offset=voff + off).reshape((n,) + shape)
        raw = raw.copy()
        raw[idx] = vals
        return raw


def _read_document(path: Path) -> tuple[Any, bytes | None]:
    import pygltflib

    p = str(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise GltfError(f"Cannot read the file: {e.strerror or e}.", "", p) from None
    glb_bin = None
    if data[:4] == b"glTF":
        if len(data) < 20:
            raise GltfError(f"Truncated GLB: {len(data)} bytes, a header and JSON chunk need at least 20.", "", p)
        _, version, length = struct.unpack_from("<III", data, 0)
        if version != 2:
            raise GltfError(f"Expected GLB version 2, got {version}.", "", p)
        if length != len(data):
            raise GltfError(f"Truncated or padded GLB: the header says {length} bytes, the file has {len(data)}.", "", p)
        pos = 12
        chunks: list[tuple[int, bytes]] = []
        while pos < length:
            if pos + 8 > length:
                raise GltfError(f"Truncated GLB chunk header at byte {pos}.", "", p)
            clen, ctype = struct.unpack_from("<II", data, pos)
            if pos + 8 + clen > length:
                raise GltfError(f"GLB chunk at byte {pos} claims {clen} bytes; only {length - pos - 8} remain.", "", p)
            chunks.append((ctype, data[pos + 8: pos + 8 + clen]))
            pos += 8 + clen
        if not chunks or chunks[0][0] != _CHUNK_JSON:
            raise GltfError("The first GLB chunk must be JSON.", "", p)
        text = chunks[0][1]
        glb_bin = next((c for t, c in chunks[1:] if t == _CHUNK_BIN), None)
    else:
        text = data
    try:
        doc = json.loads(text.decode("utf-8-sig"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise GltfError(f"The JSON cannot be read: {e}.", "", p) from None
    if not isinstance(doc, dict):
        raise GltfError("The JSON document must be an object.", "", p)
    version = str((doc.get("asset") or {}).get("version", ""))
    if not version.startswith("2"):
        raise GltfError(f"Expected glTF asset version 2.x, got {version!r}.", "/asset/version", p)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # dataclasses_json warns about optional fields left out
            gltf = pygltflib.GLTF2.from_json(json.dumps(doc))
    except Exception as e:  # pygltflib's dataclass decoding: any malformed field lands here
        raise GltfError(f"The JSON does not match the glTF schema: {e}.", "", p) from None
    return gltf, glb_bin


def _unique(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for s in names:
        base = s
        k = seen.get(base, 0)
        while s in seen:
            k += 1
            s = f"{base}.{k}"
        seen[base] = k
        seen[s] = 0
        out.append(s)
    return out


def load_gltf(path: str | os.PathLike) -> GltfAsset:
    """Load a .gltf or .glb file: nodes, skins, animations, meshes (see :class:`GltfAsset`)."""
    path = Path(path)
    gltf, glb_bin = _read_document(path)
    rd = _Reader(gltf, path, glb_bin)
    try:
        return _build_asset(rd)
    except GltfError:
        raise
    except (TypeError, ValueError, KeyError, IndexError, AttributeError, struct.error) as e:
        # A schema shape the checks above did not foresee: still report it as a file error.
        raise GltfError(f"Malformed document ({type(e).__name__}: {e}).", "", str(path)) from None


def _build_asset(rd: _Reader) -> GltfAsset:
    g = rd.g
    nodes = g.nodes or []
    n = len(nodes)
    parents = np.full(n, -1, dtype=np.int32)
    tr = np.zeros((n, 3))
    rot = np.zeros((n, 4))
    rot[:, 3] = 1.0
    sc = np.ones((n, 3))
    matrices: dict[int, np.ndarray] = {}
    for i, nd in enumerate(nodes):
        np_ = f"/nodes/{i}"
        for j, c in enumerate(nd.children or []):
            rd.item("nodes", c, f"{np_}/children/{j}")
            if parents[c] >= 0 or c == i:
                raise rd.err(f"{np_}/children/{j}", f"Node {c} has more than one parent (or is its own child).")
            parents[c] = i
        if nd.matrix is not None:
            m = np.asarray(nd.matrix, dtype=np.float64)
            if m.shape != (16,) or not np.all(np.isfinite(m)):
                raise rd.err(np_ + "/matrix", "Expected 16 finite numbers.")
            m = m.reshape(4, 4).T  # column-major in the file
            matrices[i] = m
            tr[i], rot[i], sc[i] = _decompose(m)
        else:
            for key, arr, w in (("translation", tr, 3), ("rotation", rot, 4), ("scale", sc, 3)):
                v = getattr(nd, key)
                if v is not None:
                    v = np.asarray(v, dtype=np.float64)
                    if v.shape != (w,) or not np.all(np.isfinite(v)):
                        raise rd.err(f"{np_}/{key}", f"Expected {w} finite numbers, got {getattr(nd, key)!r}.")
                    arr[i] = v
            rot[i] = quat_normalize(rot[i]) if np.linalg.norm(rot[i]) > 0 else np.array([0, 0, 0, 1.0])
    # Topological order (and a cycle check: a node reachable from itself never gets ordered).
    children = [[] for _ in range(n)]
    for i in range(n):
        if parents[i] >= 0:
            children[parents[i]].append(i)
    order: list[int] = []
    stack = [i for i in range(n - 1, -1, -1) if parents[i] < 0]
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(reversed(children[i]))
    if len(order) != n:
        bad = sorted(set(range(n)) - set(order))[0]
        raise rd.err(f"/nodes/{bad}", "The node hierarchy has a cycle.")
    names = _unique([nd.name if isinstance(nd.name, str) and nd.name else f"node{i}" for i, nd in enumerate(nodes)])
    asset = GltfAsset(tuple(names), parents, np.asarray(order, dtype=np.int32), tr, rot, sc, matrices,
                      [], [], [], str(rd.path))
    for a, anim in enumerate(g.animations or []):
        asset.animations.append(_read_animation(rd, a, anim, matrices))
    rest_world = asset.node_world_matrices(None, [0.0])[0] if g.skins else None
    for s, skin in enumerate(g.skins or []):
        asset.skins.append(_read_skin(rd, asset, s, skin, children, rest_world))
    for i, nd in enumerate(nodes):
        if nd.mesh is not None:
            rd.item("meshes", nd.mesh, f"/nodes/{i}/mesh")
            if nd.skin is not None:
                rd.item("skins", nd.skin, f"/nodes/{i}/skin")
            asset.meshes.extend(_read_mesh(rd, asset, i, nd.mesh, nd.skin))
    return asset


def _read_animation(rd: _Reader, a: int, anim: Any, matrices: dict) -> GltfAnimation:
    base = f"/animations/{a}"
    channels = []
    samplers = anim.samplers or []
    for c, ch in enumerate(anim.channels or []):
        cp = f"{base}/channels/{c}"
        tgt = ch.target
        if tgt is None or tgt.path is None:
            raise rd.err(cp + "/target", "Channel has no target path.")
        if tgt.path == "weights":
            continue  # morph-target weights: not a skeleton property
        if tgt.path not in _PATH_WIDTH:
            raise rd.err(cp + "/target/path", f"Unknown path {tgt.path!r}.")
        if tgt.node is None:
            continue  # targets an extension object; nothing to animate here
        rd.item("nodes", tgt.node, cp + "/target/node")
        if tgt.node in matrices:
            raise rd.err(cp + "/target/node", f"Node {tgt.node} is given by a matrix and cannot be animated.")
        if not isinstance(ch.sampler, int) or not (0 <= ch.sampler < len(samplers)):
            raise rd.err(cp + "/sampler", f"Expected a sampler index 0..{len(samplers) - 1}, got {ch.sampler!r}.")
        sp = f"{base}/samplers/{ch.sampler}"
        smp = samplers[ch.sampler]
        interp = smp.interpolation or "LINEAR"
        if interp not in _INTERPOLATIONS:
            raise rd.err(sp + "/interpolation", f"Unknown interpolation {interp!r}.")
        times = rd.accessor(smp.input, sp + "/input")
        if times.shape[1] != 1:
            raise rd.err(sp + "/input", f"Expected a SCALAR time accessor, got width {times.shape[1]}.")
        times = times[:, 0]
        if np.any(np.diff(times) <= 0) or times[0] < 0:
            raise rd.err(sp + "/input", "Key times must be >= 0 and strictly increasing.")
        vals = rd.accessor(smp.output, sp + "/output")
        w = _PATH_WIDTH[tgt.path]
        k = times.size
        per_key = 3 if interp == "CUBICSPLINE" else 1
        if vals.shape[1:] != (w,) or vals.shape[0] != k * per_key:
            raise rd.err(sp + "/output", f"Expected {k * per_key} values of width {w} for {k} {interp} keys of "
                                         f"{tgt.path} (channel {cp}), got {vals.shape[0]} of width {vals.shape[1]}.")
        if interp == "CUBICSPLINE":
            vals = vals.reshape(k, 3, w)
        channels.append(GltfChannel(int(tgt.node), tgt.path, interp, times, vals))
    return GltfAnimation(anim.name if isinstance(anim.name, str) else f"animation{a}", channels)


def _read_skin(rd: _Reader, asset: GltfAsset, s: int, skin: Any, children: list[list[int]],
               rest_world: np.ndarray) -> GltfSkin:
    sp = f"/skins/{s}"
    joints = list(skin.joints or [])
    if not joints:
        raise rd.err(sp + "/joints", "A skin needs at least one joint.")
    for j, node in enumerate(joints):
        rd.item("nodes", node, f"{sp}/joints/{j}")
    if len(set(joints)) != len(joints):
        raise rd.err(sp + "/joints", "A node is listed twice.")
    par = asset.node_parents
    # Bones: the joints plus any non-joint nodes between them and their lowest common ancestor.
    chains = []
    for node in joints:
        chain = [node]
        while par[chain[-1]] >= 0:
            chain.append(int(par[chain[-1]]))
        chains.append(chain[::-1])
    lca_depth = 0
    while all(len(c) > lca_depth for c in chains) and len({c[lca_depth] for c in chains}) == 1:
        lca_depth += 1
    if lca_depth == 0:
        raise rd.err(sp + "/joints", "The joints have no common root node.")
    root = chains[0][lca_depth - 1]
    members = {root}
    for c in chains:
        members.update(c[lca_depth - 1:])
    order = []
    stack = [root]
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(ch for ch in reversed(children[i]) if ch in members)
    bone_of = {node: b for b, node in enumerate(order)}
    b_parents = [-1] + [bone_of[int(par[i])] for i in order[1:]]
    nodes = np.asarray(order, dtype=np.int32)
    ibm = np.repeat(np.eye(4)[None], len(order), axis=0)
    if skin.inverseBindMatrices is not None:
        m = rd.accessor(skin.inverseBindMatrices, sp + "/inverseBindMatrices")
        if m.shape[1:] != (4, 4) or m.shape[0] != len(joints):
            raise rd.err(sp + "/inverseBindMatrices", f"Expected {len(joints)} MAT4 values, got shape {m.shape}.")
        for j, node in enumerate(joints):
            ibm[bone_of[node]] = m[j]
    root_parent = int(par[root])
    above = rest_world[root_parent] if root_parent >= 0 else np.eye(4)
    a_rot, a_scale, a_pos = _rigid_part(above[None])
    warnings = []
    if not np.allclose(quat_to_matrix(a_rot[0]) * a_scale[0], above[:3, :3], atol=1e-6):
        warnings.append("The nodes above the skeleton shear or scale non-uniformly; the Skeleton keeps their rigid part.")
    t = asset.rest_translations[nodes].copy()
    r = asset.rest_rotations[nodes].copy()
    sc = asset.rest_scales[nodes]
    uni = sc.mean(axis=-1)
    if np.any(np.abs(sc - uni[:, None]) > 1e-6):
        warnings.append("A joint's rest scale is non-uniform; the Skeleton uses the mean scale.")
    acc = np.empty(len(order))
    acc[0] = a_scale[0] * uni[0]
    for b in range(1, len(order)):
        acc[b] = acc[b_parents[b]] * uni[b]
    offsets = t * np.concatenate([[a_scale[0]], acc[b_parents[1:]]])[:, None]
    offsets[0] = a_pos[0] + a_scale[0] * quat_rotate(a_rot[0], t[0])
    r[0] = quat_multiply(a_rot[0], r[0])
    skel = Skeleton([asset.node_names[i] for i in order], b_parents, offsets, r)
    return GltfSkin(skin.name if isinstance(skin.name, str) else f"skin{s}", skel, nodes,
                    np.asarray([bone_of[j] for j in joints], dtype=np.int32),
                    asset.rest_translations[nodes].copy(), asset.rest_rotations[nodes].copy(), sc.copy(),
                    ibm, above, root_parent, float(a_scale[0]), warnings)


def _read_mesh(rd: _Reader, asset: GltfAsset, node: int, m: int, skin: int | None) -> list[GltfMesh]:
    mesh = rd.g.meshes[m]
    out = []
    for p, prim in enumerate(mesh.primitives or []):
        pp = f"/meshes/{m}/primitives/{p}"
        attrs = prim.attributes
        if prim.mode not in (None, 4):
            continue  # points and lines are not characters
        if attrs is None or attrs.POSITION is None:
            raise rd.err(pp + "/attributes", "A primitive needs POSITION.")
        pos = rd.accessor(attrs.POSITION, pp + "/attributes/POSITION")
        if pos.shape[1:] != (3,):
            raise rd.err(pp + "/attributes/POSITION", f"Expected VEC3, got width {pos.shape[1:]}.")
        nv = pos.shape[0]

        def attr(name: str, width: int) -> np.ndarray | None:
            idx = getattr(attrs, name, None)
            if idx is None:
                return None
            a = rd.accessor(idx, f"{pp}/attributes/{name}")
            if a.shape != (nv, width):
                raise rd.err(f"{pp}/attributes/{name}", f"Expected {nv} values of width {width} (the POSITION count), "
                                                       f"got {a.shape[0]} of width {a.shape[1] if a.ndim > 1 else 1}.")
            return a

        normals = attr("NORMAL", 3)
        j0, w0 = attr("JOINTS_0", 4), attr("WEIGHTS_0", 4)
        j1, w1 = attr("JOINTS_1", 4), attr("WEIGHTS_1", 4)
        joints = weights = None
        if (j0 is None) != (w0 is None) or (j1 is None) != (w1 is None) or (j1 is not None and j0 is None):
            raise rd.err(pp + "/attributes", "JOINTS_n and WEIGHTS_n must come in pairs, starting at 0.")
        if j0 is not None:
            joints = j0 if j1 is None else np.concatenate([j0, j1], axis=1)
            weights = w0 if w1 is None else np.concatenate([w0, w1], axis=1)
            if skin is None:
                raise rd.err(f"/nodes/{node}", "A mesh with JOINTS_0 is instanced by a node without a skin.")
            slots = asset.skins[skin].bone_of_slot
            if joints.min() < 0 or joints.max() >= slots.size:
                raise rd.err(pp + "/attributes/JOINTS_0", f"Joint indices must be < the skin's {slots.size} joints.")
            joints = slots[joints].astype(np.uint16)
            weights = weights.astype(np.float32)
        if prim.indices is not None:
            ind = rd.accessor(prim.indices, pp + "/indices")
            if ind.shape[1:] != (1,) or ind.min() < 0 or ind.max() >= nv:
                raise rd.err(pp + "/indices", f"Expected SCALAR indices < {nv}.")
            ind = ind[:, 0].astype(np.uint32)
        else:
            ind = np.arange(nv, dtype=np.uint32)
        color = np.ones(4)
        if prim.material is not None:
            mat = rd.item("materials", prim.material, pp + "/material")
            pbr = mat.pbrMetallicRoughness
            if pbr is not None and pbr.baseColorFactor is not None:
                color = np.asarray(pbr.baseColorFactor, dtype=np.float64)
        out.append(GltfMesh(pos.astype(np.float32), ind, None if normals is None else normals.astype(np.float32),
                            joints, weights, color, skin, node, m, p, mesh.name or f"mesh{m}"))
    return out


# ----------------------------------------------------------------------------------------------
# writing


class _Blob:
    """The single buffer being written: 4-byte aligned views and accessors with min/max."""

    def __init__(self):
        self.parts: list[bytes] = []
        self.size = 0
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, a: np.ndarray, type_: str, component: int, target: int | None = None,
            minmax: bool = False, normalized: bool = False) -> int:
        a = np.ascontiguousarray(a, dtype=np.dtype(_COMPONENT[component]).newbyteorder("<"))
        data = a.tobytes()
        pad = -self.size % 4
        if pad:
            self.parts.append(b"\0" * pad)
            self.size += pad
        view = {"buffer": 0, "byteOffset": self.size, "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.views.append(view)
        self.parts.append(data)
        self.size += len(data)
        acc = {"bufferView": len(self.views) - 1, "componentType": component, "count": int(a.shape[0]), "type": type_}
        if normalized:
            acc["normalized"] = True
        if minmax:
            flat = a.reshape(a.shape[0], -1)
            acc["min"] = [v.item() for v in flat.min(axis=0)]
            acc["max"] = [v.item() for v in flat.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def bytes(self) -> bytes:
        return b"".join(self.parts) + b"\0" * (-self.size % 4)


def _as_clip(c: Any) -> SampledClip:
    return c.clip if hasattr(c, "clip") and isinstance(c.clip, SampledClip) else c


def save_gltf(path: str | os.PathLike, skeleton: Skeleton, clips: Sequence[SampledClip] | SampledClip = (),
              mesh: GltfMesh | None = None) -> None:
    """Write a skeleton, clips and optionally a skinned mesh as .glb (binary) or .gltf (embedded buffer).

    skeleton : Skeleton — one node per bone (rest offsets as translations, bind rotations as rotations);
        a Mocap stands for its skeleton and clip (``save_gltf("walk.glb", load_bvh("walk.bvh"))``)
    clips : SampledClip or sequence of them (a Mocap is taken for its clip) — each becomes an
        animation with LINEAR keys at ``k * frame_time``: rotations on every bone, the root's
        translation from ``root_positions``, and translations on every bone whose
        ``translations`` track differs from its rest offset
    mesh : GltfMesh or None — ``joints`` are bone indices of ``skeleton``; 4 or 8 influences
    """
    path = Path(path)
    if hasattr(skeleton, "skeleton") and hasattr(skeleton, "clip"):  # save_gltf(path, mocap)
        skeleton, clips = skeleton.skeleton, (skeleton.clip if not clips else clips)
    if not isinstance(skeleton, Skeleton):
        raise LociTypeError(f"save_gltf expects a Skeleton (or a Mocap), got {type(skeleton).__name__}.")
    if isinstance(clips, SampledClip) or hasattr(clips, "clip"):
        clips = [clips]
    clips = [_as_clip(c) for c in clips]
    n = skeleton.n_bones
    for c in clips:
        if not isinstance(c, SampledClip) or c.n_bones != n:
            raise LociValueError(f"Expected SampledClips with {n} bones, got {type(c).__name__} "
                             f"with {getattr(c, 'n_bones', '?')}.")
    blob = _Blob()
    parents = skeleton.parents
    nodes: list[dict] = []
    for i in range(n):
        nd: dict[str, Any] = {"name": skeleton.names[i]}
        if np.any(skeleton.rest_offsets[i] != 0):
            nd["translation"] = [float(v) for v in skeleton.rest_offsets[i]]
        q = quat_normalize(skeleton.bind_rotations[i])
        if not np.allclose(q, [0, 0, 0, 1]):
            nd["rotation"] = [float(v) for v in q]
        kids = [int(k) for k in np.nonzero(parents == i)[0]]
        if kids:
            nd["children"] = kids
        nodes.append(nd)
    # Inverse bind matrices: inverse of each bone's rest world matrix.
    wr, wp = local_to_model(skeleton, skeleton.bind_rotations)
    world = trs_to_matrix(wp, wr, np.ones((n, 3)))
    ibm = np.linalg.inv(world)
    ibm_acc = blob.add(ibm.transpose(0, 2, 1).reshape(n, 16), "MAT4", 5126)
    doc: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": "loci-ecs"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": nodes,
        "skins": [{"joints": list(range(n)), "inverseBindMatrices": ibm_acc, "skeleton": 0}],
    }
    if mesh is not None:
        doc["meshes"], doc["materials"] = _write_mesh(blob, mesh, n)
        nodes.append({"name": mesh.name or "mesh", "mesh": 0, "skin": 0})
        doc["scenes"][0]["nodes"].append(n)
    animations = []
    for ci, c in enumerate(clips):
        times = c.key_times.astype(np.float32)
        t_acc = blob.add(times[:, None], "SCALAR", 5126, minmax=True)
        samplers, channels = [], []

        def channel(node: int, path_: str, values: np.ndarray, type_: str) -> None:
            samplers.append({"input": t_acc, "output": blob.add(values, type_, 5126), "interpolation": "LINEAR"})
            channels.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": path_}})

        rot = quat_normalize(c.rotations)
        channel(0, "translation", c.root_positions, "VEC3")
        for b in range(n):
            channel(b, "rotation", rot[:, b], "VEC4")
        if c.translations is not None:
            for b in range(1, n):
                if np.abs(c.translations[:, b] - skeleton.rest_offsets[b]).max() > 0:
                    channel(b, "translation", c.translations[:, b], "VEC3")
        animations.append({"name": c.name or f"clip{ci}", "samplers": samplers, "channels": channels})
    if animations:
        doc["animations"] = animations
    binary = blob.bytes()
    doc["accessors"] = blob.accessors
    doc["bufferViews"] = blob.views
    if path.suffix.lower() == ".glb":
        doc["buffers"] = [{"byteLength": len(binary)}]
        js = json.dumps(doc, separators=(",", ":")).encode("utf-8")
        js += b" " * (-len(js) % 4)
        total = 12 + 8 + len(js) + 8 + len(binary)
        out = struct.pack("<III", _GLB_MAGIC, 2, total) + struct.pack("<II", len(js), _CHUNK_JSON) + js
        out += struct.pack("<II", len(binary), _CHUNK_BIN) + binary
        path.write_bytes(out)
    else:
        doc["buffers"] = [{"byteLength": len(binary),
                           "uri": "data:application/octet-stream;base64," + base64.b64encode(binary).decode("ascii")}]
        path.write_text(json.dumps(doc, indent=1), encoding="utf-8")


def _write_mesh(blob: _Blob, mesh: GltfMesh, n_bones: int) -> tuple[list, list]:
    pos = np.asarray(mesh.positions, dtype=np.float32)
    nv = pos.shape[0]
    attrs = {"POSITION": blob.add(pos, "VEC3", 5126, target=34962, minmax=True)}
    if mesh.normals is not None:
        attrs["NORMAL"] = blob.add(mesh.normals, "VEC3", 5126, target=34962)
    if mesh.joints is not None:
        j = np.asarray(mesh.joints)
        w = np.asarray(mesh.weights, dtype=np.float32)
        if j.shape != (nv, j.shape[1]) or j.shape[1] not in (4, 8) or w.shape != j.shape:
            raise LociValueError(f"Expected joints and weights of shape ({nv}, 4 or 8), got {j.shape} and {w.shape}.")
        if j.min() < 0 or j.max() >= n_bones:
            raise LociValueError(f"Expected joint indices in 0..{n_bones - 1}, got {j.min()}..{j.max()}.")
        for k in range(j.shape[1] // 4):
            attrs[f"JOINTS_{k}"] = blob.add(j[:, 4 * k:4 * k + 4].astype(np.uint16), "VEC4", 5123, target=34962)
            attrs[f"WEIGHTS_{k}"] = blob.add(w[:, 4 * k:4 * k + 4], "VEC4", 5126, target=34962)
    prim: dict[str, Any] = {"attributes": attrs, "material": 0}
    if mesh.indices is not None:
        prim["indices"] = blob.add(np.asarray(mesh.indices, dtype=np.uint32)[:, None], "SCALAR", 5125, target=34963)
    color = [float(v) for v in np.asarray(mesh.base_color, dtype=np.float64).reshape(4)]
    return [{"name": mesh.name or "mesh", "primitives": [prim]}], [{"pbrMetallicRoughness": {"baseColorFactor": color}}]
