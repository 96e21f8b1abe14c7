"""Skeletons as structure-of-arrays: hierarchy, cursors, builder and the immutable skeleton.

The hierarchy is one contiguous parent-index array in depth-first order (``parents[i] < i``,
the root is index 0 with parent -1). Navigation arrays (first child, next and previous sibling)
are derived once. A :class:`Cursor` is a small value that moves over them; stepping off the tree
gives an invalid cursor (``valid == False``, ``index == -1``) instead of raising.

``SkeletonBuilder`` is the mutable side: add bones under cursors, then ``build()`` an immutable
:class:`Skeleton` with names, parents, rest offsets, bind pose and depth levels.
"""

from __future__ import annotations

from loci_ecs.errors import LociKeyError, LociTypeError, LociValueError
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from loci_ecs.math import euler_to_quat, quat_normalize

__all__ = ["Hierarchy", "Cursor", "BonePose", "SkeletonBuilder", "Skeleton", "traverse", "traverse_with"]


def _readonly(a: np.ndarray) -> np.ndarray:
    # Always a private copy: freezing the caller's own array (or a view whose base stays
    # writeable) would either surprise the caller or leave the skeleton mutable through it.
    a = np.array(a, order="C", copy=True)
    a.setflags(write=False)
    return a


class Hierarchy:
    """A depth-first parent-index array and its derived navigation arrays.

    parents : ndarray, shape (n_bones,), int32
        ``parents[0] == -1`` and ``0 <= parents[i] < i`` for i > 0, in depth-first (pre-)order:
        every subtree is a contiguous index range.
    """

    __slots__ = ("parents", "first_child", "next_sibling", "prev_sibling", "subtree_end", "depth")

    def __init__(self, parents: Sequence[int] | np.ndarray):
        p = np.asarray(parents, dtype=np.int64)
        if p.ndim != 1 or p.size == 0:
            raise LociValueError(f"Expected `parents` to have shape (n_bones,) with n_bones >= 1, got {p.shape}.")
        if p[0] != -1:
            raise LociValueError(f"Expected parents[0] == -1 (the root), got {int(p[0])}.")
        idx = np.arange(p.size)
        bad = np.nonzero((p[1:] < 0) | (p[1:] >= idx[1:]))[0]
        if bad.size:
            i = int(bad[0]) + 1
            raise LociValueError(f"Expected 0 <= parents[i] < i, got parents[{i}] = {int(p[i])}.")
        n = p.size
        depth = np.zeros(n, dtype=np.int32)
        subtree_end = np.arange(1, n + 1)
        first_child = np.full(n, -1, dtype=np.int32)
        next_sib = np.full(n, -1, dtype=np.int32)
        prev_sib = np.full(n, -1, dtype=np.int32)
        last_child = np.full(n, -1, dtype=np.int64)
        for i in range(1, n):  # build-time only, once per skeleton
            par = p[i]
            depth[i] = depth[par] + 1
            if first_child[par] == -1:
                first_child[par] = i
            else:
                prev = last_child[par]
                next_sib[prev] = i
                prev_sib[i] = prev
            last_child[par] = i
        for i in range(n - 1, 0, -1):
            subtree_end[p[i]] = max(subtree_end[p[i]], subtree_end[i])
        # Depth-first (pre-)order, i.e. every subtree is contiguous ([i, subtree_end[i])), holds iff each
        # bone's parent is on the open path from the root to the bone before it. One pass with that
        # path as a stack: linear, where checking each subtree's range was quadratic on a long chain.
        path = [0]
        for i in range(1, n):
            par = int(p[i])
            while path[-1] != par:
                path.pop()
                if not path:
                    raise LociValueError(f"Expected depth-first order: the subtree of bone {par} is not contiguous "
                                     f"(bone {i} comes after it was left).")
            path.append(i)
        self.parents = _readonly(p.astype(np.int32))
        self.first_child = _readonly(first_child)
        self.next_sibling = _readonly(next_sib)
        self.prev_sibling = _readonly(prev_sib)
        self.subtree_end = _readonly(subtree_end.astype(np.int32))
        self.depth = _readonly(depth)

    def __len__(self) -> int:
        return int(self.parents.size)

    def root(self) -> "Cursor":
        return Cursor(self, 0)

    def cursor(self, index: int) -> "Cursor":
        return Cursor(self, index)

    def levels(self) -> tuple[np.ndarray, ...]:
        """Bone indices grouped by depth (level 0 is the root): parents always come a level earlier."""
        # one stable sort, not one scan per level (quadratic on a long chain)
        order = np.argsort(self.depth, kind="stable").astype(np.int32)
        cuts = np.cumsum(np.bincount(self.depth))[:-1]
        return tuple(_readonly(level) for level in np.split(order, cuts))


@dataclass(frozen=True)
class Cursor:
    """A position in a :class:`Hierarchy`. Moving off the tree gives an invalid cursor."""

    hierarchy: Hierarchy = field(repr=False)
    index: int

    def __post_init__(self):
        if not (0 <= self.index < len(self.hierarchy)):
            object.__setattr__(self, "index", -1)

    @property
    def valid(self) -> bool:
        return self.index >= 0

    def _go(self, table: np.ndarray) -> "Cursor":
        return Cursor(self.hierarchy, int(table[self.index]) if self.valid else -1)

    def parent(self) -> "Cursor":
        return self._go(self.hierarchy.parents)

    def first_child(self) -> "Cursor":
        return self._go(self.hierarchy.first_child)

    def next_sibling(self) -> "Cursor":
        return self._go(self.hierarchy.next_sibling)

    def prev_sibling(self) -> "Cursor":
        return self._go(self.hierarchy.prev_sibling)

    def children(self) -> Iterator["Cursor"]:
        c = self.first_child()
        while c.valid:
            yield c
            c = c.next_sibling()


def traverse(cursor: Cursor, visitor: Callable[[Cursor], Any]) -> None:
    """Call ``visitor(c)`` for every bone of the subtree at ``cursor``, depth first (pre-order)."""
    if not cursor.valid:
        return
    h = cursor.hierarchy
    for i in range(cursor.index, int(h.subtree_end[cursor.index])):
        visitor(Cursor(h, i))


def traverse_with(cursor: Cursor, items: Sequence[Any], visitor: Callable[[Cursor, Any], Any]) -> None:
    """Like :func:`traverse`, also passing ``items[c.index]`` (e.g. a pose's rotations)."""
    if len(items) < len(cursor.hierarchy):
        raise LociValueError(f"Expected `items` to have at least {len(cursor.hierarchy)} entries, got {len(items)}.")
    traverse(cursor, lambda c: visitor(c, items[c.index]))


def _as_rotation(rotation) -> np.ndarray:
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape == (3,):
        return euler_to_quat(r, "XYZ")
    if r.shape == (4,):
        return quat_normalize(r)
    raise LociValueError(f"Expected a rotation of shape (3,) (Euler XYZ degrees) or (4,) (quaternion xyzw), got {r.shape}.")


@dataclass(frozen=True)
class BonePose:
    """Bind-pose description of one bone, as the builder takes it.

    rotation : (3,) intrinsic XYZ Euler degrees, or (4,) quaternion (x, y, z, w)
        The bone's bind (rest) local rotation.
    length : float
        Distance from the parent joint, along ``axis`` in the parent's frame, used when
        ``offset`` is not given.
    offset : (3,) or None
        Explicit rest translation from the parent joint, in the parent's frame (a BVH OFFSET).
    """

    rotation: Sequence[float] = (0.0, 0.0, 0.0)
    length: float = 0.0
    offset: Sequence[float] | None = None
    axis: Sequence[float] = (0.0, 1.0, 0.0)

    def rest_offset(self) -> np.ndarray:
        if self.offset is not None:
            off = np.asarray(self.offset, dtype=np.float64)
            if off.shape != (3,):
                raise LociValueError(f"Expected `offset` to have shape (3,), got {off.shape}.")
            return off
        ax = np.asarray(self.axis, dtype=np.float64)
        return ax / np.linalg.norm(ax) * float(self.length)


class SkeletonBuilder:
    """Mutable skeleton under construction.

    >>> b = SkeletonBuilder("root", BonePose())
    >>> hip = b.add_bone(b.root(), "test1", BonePose(rotation=(0, 0, 45), length=20))
    >>> skel = b.build()

    Bones may be added under any existing bone in any order; ``build()`` reorders them depth first.
    """

    def __init__(self, root_name: str, root_pose: BonePose | None = None):
        self._names: list[str] = []
        self._parents: list[int] = []
        self._poses: list[BonePose] = []
        self._hier_cache: Hierarchy | None = None
        self._add(-1, root_name, root_pose or BonePose())

    def _add(self, parent: int, name: str, pose: BonePose) -> int:
        if not isinstance(name, str) or not name:
            raise LociValueError(f"Expected a non-empty bone name, got {name!r}.")
        if name in self._names:
            raise LociValueError(f"Bone name {name!r} is already used.")
        if not isinstance(pose, BonePose):
            raise LociTypeError(f"Expected a BonePose for bone {name!r}, got {type(pose).__name__}.")
        pose.rest_offset()
        _as_rotation(pose.rotation)
        self._names.append(name)
        self._parents.append(parent)
        self._poses.append(pose)
        self._hier_cache = None
        return len(self._names) - 1

    def root(self) -> "BuilderCursor":
        return BuilderCursor(self, 0)

    def add_bone(self, parent: "BuilderCursor | int | str", name: str, bone_pose: BonePose | None = None) -> "BuilderCursor":
        """Add ``name`` under ``parent`` (a cursor from this builder, an index or a name); returns its cursor."""
        if isinstance(parent, BuilderCursor):
            if parent.builder is not self:
                raise LociValueError("The parent cursor belongs to another builder.")
            p = parent.index
        elif isinstance(parent, str):
            if parent not in self._names:
                raise LociValueError(f"Unknown parent bone {parent!r}.")
            p = self._names.index(parent)
        else:
            p = int(parent)
        if not (0 <= p < len(self._names)):
            raise LociValueError(f"Invalid parent bone index {p} (have {len(self._names)} bones).")
        return BuilderCursor(self, self._add(p, name, bone_pose or BonePose()))

    def __len__(self) -> int:
        return len(self._names)

    def build(self) -> "Skeleton":
        """Freeze into an immutable depth-first :class:`Skeleton`."""
        n = len(self._names)
        children: list[list[int]] = [[] for _ in range(n)]
        for i in range(1, n):
            children[self._parents[i]].append(i)
        order: list[int] = []
        stack = [0]
        while stack:
            i = stack.pop()
            order.append(i)
            stack.extend(reversed(children[i]))
        new_index = {old: k for k, old in enumerate(order)}
        parents = [-1 if self._parents[o] < 0 else new_index[self._parents[o]] for o in order]
        offsets = np.array([self._poses[o].rest_offset() for o in order]).reshape(n, 3)
        rots = np.array([_as_rotation(self._poses[o].rotation) for o in order]).reshape(n, 4)
        return Skeleton([self._names[o] for o in order], parents, offsets, rots)


@dataclass(frozen=True)
class BuilderCursor:
    """A cursor into a :class:`SkeletonBuilder` (insertion order)."""

    builder: SkeletonBuilder = field(repr=False)
    index: int

    @property
    def valid(self) -> bool:
        return 0 <= self.index < len(self.builder)

    @property
    def name(self) -> str:
        return self.builder._names[self.index]


class Skeleton:
    """An immutable skeleton: names, hierarchy, rest offsets and bind pose.

    names : tuple of str, length n_bones
    parents : ndarray, shape (n_bones,), int32 — depth first, ``parents[i] < i``
    rest_offsets : ndarray, shape (n_bones, 3), float64
        Translation of each joint from its parent joint in the parent's frame (the root's is its
        bind position in model space).
    bind_rotations : ndarray, shape (n_bones, 4), float64
        Bind-pose local rotations (x, y, z, w).
    levels : tuple of ndarray
        Bone indices by depth; local-to-model runs level by level.
    """

    def __init__(self, names: Sequence[str], parents, rest_offsets, bind_rotations=None):
        self.hierarchy = Hierarchy(parents)
        n = len(self.hierarchy)
        names = tuple(str(s) for s in names)
        if len(names) != n:
            raise LociValueError(f"Expected {n} bone names, got {len(names)}.")
        if len(set(names)) != n:
            dup = next(s for s in names if names.count(s) > 1)
            raise LociValueError(f"Bone name {dup!r} appears more than once.")
        off = np.asarray(rest_offsets, dtype=np.float64)
        if off.shape != (n, 3):
            raise LociValueError(f"Expected `rest_offsets` to have shape ({n}, 3), got {off.shape}.")
        if bind_rotations is None:
            rot = np.zeros((n, 4))
            rot[:, 3] = 1.0
        else:
            rot = np.asarray(bind_rotations, dtype=np.float64)
            if rot.shape != (n, 4):
                raise LociValueError(f"Expected `bind_rotations` to have shape ({n}, 4), got {rot.shape}.")
            rot = quat_normalize(rot)
        if not (np.all(np.isfinite(off)) and np.all(np.isfinite(rot))):
            raise LociValueError("Skeleton rest offsets and bind rotations must be finite.")
        self.names = names
        self.parents = self.hierarchy.parents
        self.rest_offsets = _readonly(off)
        self.bind_rotations = _readonly(rot)
        self.levels = self.hierarchy.levels()
        self._index = {s: i for i, s in enumerate(names)}

    @property
    def n_bones(self) -> int:
        return len(self.names)

    def __len__(self) -> int:
        return len(self.names)

    def __repr__(self) -> str:
        return f"Skeleton({self.n_bones} bones, depth {len(self.levels)}, root {self.names[0]!r})"

    def index(self, name: str) -> int:
        """Bone index by name; raises KeyError naming the closest choices."""
        try:
            return self._index[name]
        except KeyError:
            raise LociKeyError(f"No bone named {name!r}; bones are {list(self.names)}.") from None

    def root(self) -> Cursor:
        return Cursor(self.hierarchy, 0)

    def cursor(self, bone: int | str) -> Cursor:
        return Cursor(self.hierarchy, self.index(bone) if isinstance(bone, str) else int(bone))

    def subtree(self, bone: int | str) -> np.ndarray:
        """Indices of ``bone`` and all its descendants (a contiguous range)."""
        i = self.index(bone) if isinstance(bone, str) else int(bone)
        return np.arange(i, int(self.hierarchy.subtree_end[i]))

    def bone_lengths(self) -> np.ndarray:
        """Length of each bone's rest offset, shape (n_bones,) (the root's is 0)."""
        lengths = np.linalg.norm(self.rest_offsets, axis=1)
        lengths[0] = 0.0
        return lengths

    def same_topology(self, other: "Skeleton") -> bool:
        return self.names == other.names and np.array_equal(self.parents, other.parents)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Skeleton):
            return NotImplemented
        return (self.same_topology(other) and np.allclose(self.rest_offsets, other.rest_offsets, atol=1e-6)
                and np.allclose(np.abs(np.sum(self.bind_rotations * other.bind_rotations, -1)), 1.0, atol=1e-9))

    __hash__ = object.__hash__

    def tree_lines(self) -> list[str]:
        """One indented line per bone, for printing."""
        return [("  " * int(self.hierarchy.depth[i])) + self.names[i] for i in range(self.n_bones)]
