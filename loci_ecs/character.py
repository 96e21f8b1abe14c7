"""Skinned characters: a glTF skin, its meshes and clips, ready to spawn as actors and draw on the GPU.

A :class:`SkinnedCharacter` is a shared asset (like a clip library): the skin's
:class:`~loci_ecs.skeleton.Skeleton` (actors of this character are spawned on it), the inverse
bind matrices in bone order, the accumulated rest scale of every bone, the skinned mesh parts
(one :class:`SkinnedPart` per glTF primitive: skinning tables, triangles, base colour) and a dict
of clips (the file's animations, or motions retargeted onto the skin with
:func:`SkinnedCharacter.retarget`).

    character = load_character("CesiumMan.glb")          # clips: the file's animations
    walkers = character.retarget(humanoid(), locomotion_clips(humanoid()))   # or retargeted ones
    sim.spawn_actors(character.skeleton, tree, 100, clips=walkers)

Per frame a palette per actor is ``model(bone) @ inverse_bind(bone)`` (world space, since the
banks' model poses already include each actor's position and heading); :meth:`palettes` writes
it in the GPU layout of :func:`loci_ecs.skinning.bone_palette`. The ECS side
(``loci_ecs.systems.skinning``) stores it in a per-bone actor field and hands it to the renderer.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from loci_ecs.errors import LociLookupError, LociValueError
from loci_ecs.meshlod import MeshLods, build_lods
from loci_ecs.motion.sampled import SampledClip
from loci_ecs.skeleton import Skeleton
from loci_ecs.skinning import SkinMesh, bone_palette, skin_mesh, skin_vertices

__all__ = ["SkinnedPart", "SkinnedCharacter", "load_character", "load_characters"]


@dataclass(frozen=True)
class SkinnedPart:
    """One skinned mesh primitive.

    mesh : SkinMesh — positions, normals (zeros when the file has none), joints (bone indices of
        the character's Skeleton), weights (rows sum to 1); 4 or 8 influences
    indices : ndarray, shape (n_indices,), uint32 — triangle list
    base_color : ndarray, shape (4,), float32 — material RGBA (multiplied by each actor's tint)
    has_normals : bool — False: the renderer shades with the triangles' own (flat) normals
    name : str
    lods : MeshLods — levels of detail (built from ``mesh`` and ``indices`` when not given; see
        :mod:`loci_ecs.meshlod`), level 0 the full mesh
    """

    mesh: SkinMesh
    indices: np.ndarray
    base_color: np.ndarray
    has_normals: bool
    name: str = ""
    lods: MeshLods | None = None

    def __post_init__(self) -> None:
        if self.lods is None:  # once per part, at load: simplified levels over the same vertices
            object.__setattr__(self, "lods", build_lods(self.mesh, self.indices))

    @property
    def n_vertices(self) -> int:
        return int(self.mesh.positions.shape[0])

    @property
    def n_triangles(self) -> int:
        return int(self.indices.size // 3)


@dataclass(eq=False)
class SkinnedCharacter:
    """A skin, its mesh parts and its clips (shared by every actor of the character).

    skeleton : Skeleton — the skin's joints in depth-first order (scene world space, +Y up)
    inverse_bind : ndarray, shape (n_bones, 4, 4), float64 — row-major, bone order
    bone_scales : ndarray, shape (n_bones,), float64 — accumulated uniform rest scale of each bone
        (the Skeleton folds scale into offsets; the palette needs it back in the rotation part)
    parts : tuple of SkinnedPart
    clips : dict of str -> SampledClip — clips on ``skeleton``
    name : str; source : the file it came from, or None
    """

    skeleton: Skeleton
    inverse_bind: np.ndarray
    bone_scales: np.ndarray
    parts: tuple[SkinnedPart, ...]
    clips: dict[str, SampledClip] = field(default_factory=dict)
    name: str = ""
    source: str | None = None

    def __post_init__(self) -> None:
        b = self.skeleton.n_bones
        self.inverse_bind = np.ascontiguousarray(self.inverse_bind, dtype=np.float64)
        self.bone_scales = np.ascontiguousarray(self.bone_scales, dtype=np.float64)
        if self.inverse_bind.shape != (b, 4, 4):
            raise LociValueError(f"Expected `inverse_bind` of shape ({b}, 4, 4), got {self.inverse_bind.shape}.")
        if self.bone_scales.shape != (b,):
            raise LociValueError(f"Expected `bone_scales` of shape ({b},), got {self.bone_scales.shape}.")
        if not self.parts:
            raise LociValueError("A skinned character needs at least one mesh part.")
        for p in self.parts:
            if p.mesh.joints.size and int(p.mesh.joints.max()) >= b:
                raise LociValueError(f"Part {p.name!r} uses bone {int(p.mesh.joints.max())}; the skin has {b}.")

    @property
    def n_bones(self) -> int:
        return self.skeleton.n_bones

    def palettes(self, model_rotations: np.ndarray, model_positions: np.ndarray, out: np.ndarray) -> np.ndarray:
        """GPU palettes of n actors: ``out`` (n, n_bones, 3, 4) float32, from world poses
        (n, n_bones, 4) / (n, n_bones, 3) float32 (see :func:`loci_ecs.skinning.bone_palette`)."""
        return bone_palette(model_rotations, model_positions, self.inverse_bind, out, self.bone_scales)

    def skin(self, model_rotations: np.ndarray, model_positions: np.ndarray, part: int = 0) -> np.ndarray:
        """CPU-skinned vertices of one part for n actors: shape (n, n_vertices, 3), float32."""
        n = model_rotations.shape[0]
        pal = np.zeros((n, self.n_bones, 4, 4), dtype=np.float32)
        self.palettes(np.ascontiguousarray(model_rotations, dtype=np.float32),
                      np.ascontiguousarray(model_positions, dtype=np.float32), pal[:, :, :3, :])
        pal[:, :, 3, 3] = 1.0
        return skin_vertices(pal, self.parts[part].mesh)

    def retarget(self, source: Skeleton, clips: Mapping[str, SampledClip],
                 mapping: Mapping[str, str] | None = None) -> dict[str, SampledClip]:
        """``clips`` of ``source`` retargeted onto this character (:class:`loci_ecs.retarget.Retargeter`,
        joints paired by the built-in name conventions plus ``mapping``); markers are kept, their
        bone renamed to the paired target bone (None where the bone has no pair).

        Raises LociLookupError when the two skeletons share no joints (e.g. a quadruped)."""
        import dataclasses

        from loci_ecs.retarget import Retargeter

        r = Retargeter(source, self.skeleton, mapping)
        rename = {source.names[s]: self.skeleton.names[t] for s, t in r.canonical.values()}
        rename.update(mapping or {})
        out = {}
        for name, clip in clips.items():
            moved = r.clip(clip)
            markers = [dataclasses.replace(m, bone=rename.get(m.bone)) if m.bone is not None else m
                       for m in moved.markers]
            out[name] = dataclasses.replace(moved, markers=markers)
        return out


def _bone_scales(skin) -> np.ndarray:
    uni = np.asarray(skin.rest_scales, dtype=np.float64).mean(axis=-1)
    parents = skin.skeleton.parents
    acc = np.empty(skin.n_bones)
    for b in range(skin.n_bones):  # load time, once per bone
        acc[b] = (skin.world_scale if parents[b] < 0 else acc[parents[b]]) * uni[b]
    return acc


def load_characters(path: str | os.PathLike, rate: float | None = None) -> list[SkinnedCharacter]:
    """Every skin of a glTF file that has a skinned mesh, as a :class:`SkinnedCharacter` each.

    Each character's clips are the file's animations resampled onto its skin
    (:meth:`loci_ecs.io.gltf.GltfAsset.sampled_clip`, at ``rate`` fps or the keys' own spacing),
    named by the animation name (``animation<i>`` when unnamed).
    Raises GltfError for a bad file and LociLookupError when no mesh is skinned.
    """
    from loci_ecs.io.gltf import load_gltf

    asset = load_gltf(path)
    out = []
    for s, skin in enumerate(asset.skins):
        parts = []
        for m in asset.meshes:
            if m.skin != s or m.joints is None:
                continue
            tables = skin_mesh(m, n_bones=skin.n_bones)
            color = np.asarray(m.base_color, dtype=np.float32).reshape(4)
            parts.append(SkinnedPart(tables, np.ascontiguousarray(m.indices, dtype=np.uint32), color,
                                     m.normals is not None, m.name))
        if not parts:
            continue
        clips = {}
        for i, anim in enumerate(asset.animations):
            if not set(anim.nodes) & set(int(n) for n in skin.joint_nodes):
                continue
            name = anim.name or f"animation{i}"
            clips[name] = asset.sampled_clip(anim, s, rate)
        out.append(SkinnedCharacter(skin.skeleton, skin.inverse_bind_matrices, _bone_scales(skin), tuple(parts),
                                    clips, skin.name, asset.source))
    if not out:
        raise LociLookupError(f"{path}: no skinned mesh (a skin with JOINTS_0/WEIGHTS_0) in this file.")
    return out


def load_character(path: str | os.PathLike, skin: int = 0, rate: float | None = None) -> SkinnedCharacter:
    """The ``skin``-th skinned character of a glTF file (see :func:`load_characters`)."""
    chars = load_characters(path, rate)
    if not 0 <= skin < len(chars):
        raise LociLookupError(f"{path}: skinned character {skin} requested, the file has {len(chars)}.")
    return chars[skin]
