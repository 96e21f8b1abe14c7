"""loci_ecs.skeleton: hierarchy validation, cursors, traversal, builder and the frozen skeleton.

Random trees come from hypothesis in two flavours: depth-first ones (each new bone hangs off
the path from the root to the previous bone, which is exactly the set of depth-first orders)
and arbitrary ``parents[i] < i`` ones, judged depth-first or not by an independent predicate.
References (children lists, recursive walks) are written here, not taken from the module.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from loci_ecs.skeleton import BonePose, Cursor, Hierarchy, Skeleton, SkeletonBuilder, traverse, traverse_with

SETTINGS = settings(max_examples=60, deadline=None)


@st.composite
def depth_first_parents(draw, max_bones=30):
    n = draw(st.integers(1, max_bones))
    parents = [-1]
    path = [0]  # root .. previous bone
    for i in range(1, n):
        k = draw(st.integers(0, len(path) - 1))
        parents.append(path[k])
        path = path[: k + 1] + [i]
    return parents


@st.composite
def any_parents(draw, max_bones=12):
    n = draw(st.integers(1, max_bones))
    return [-1] + [draw(st.integers(0, i - 1)) for i in range(1, n)]


def children_lists(parents):
    ch = [[] for _ in parents]
    for i, p in enumerate(parents):
        if p >= 0:
            ch[p].append(i)
    return ch


def recursive_walk(parents, start):
    ch = children_lists(parents)
    out = []

    def walk(i):
        out.append(i)
        for c in ch[i]:
            walk(c)

    walk(start)
    return out


def is_depth_first(parents):
    return recursive_walk(parents, 0) == list(range(len(parents)))


# ---------------------------------------------------------------- hierarchy validation (invalid first)

@pytest.mark.parametrize(
    "parents, match",
    [
        ([], r"\(0,\)"),
        ([[-1, 0]], r"\(1, 2\)"),
        ([0, 0], "parents\\[0\\] == -1"),
        ([-1, 1], r"parents\[1\] = 1"),
        ([-1, 0, 3, 0], r"parents\[2\] = 3"),
        ([-1, -1], r"parents\[1\] = -1"),
        ([-1, 0, 0, 1], "depth-first"),  # bone 3 (child of 1) after 1's sibling 2
    ],
)
def test_hierarchy_rejects(parents, match):
    with pytest.raises(ValueError, match=match):
        Hierarchy(parents)


@SETTINGS
@given(any_parents())
def test_hierarchy_accepts_exactly_the_depth_first_orders(parents):
    if is_depth_first(parents):
        h = Hierarchy(parents)
        np.testing.assert_array_equal(h.parents, parents)
        assert h.parents.dtype == np.int32
    else:
        with pytest.raises(ValueError, match="depth-first"):
            Hierarchy(parents)


@SETTINGS
@given(depth_first_parents())
def test_hierarchy_navigation_arrays(parents):
    h = Hierarchy(parents)
    ch = children_lists(parents)
    n = len(parents)
    assert len(h) == n
    for i in range(n):
        assert h.first_child[i] == (ch[i][0] if ch[i] else -1)
        sibs = ch[parents[i]] if parents[i] >= 0 else [i]
        k = sibs.index(i)
        assert h.next_sibling[i] == (sibs[k + 1] if k + 1 < len(sibs) else -1)
        assert h.prev_sibling[i] == (sibs[k - 1] if k > 0 else -1)
        assert h.subtree_end[i] == i + len(recursive_walk(parents, i))
        depth, j = 0, i
        while parents[j] >= 0:
            j, depth = parents[j], depth + 1
        assert h.depth[i] == depth
    for a in (h.parents, h.first_child, h.next_sibling, h.prev_sibling, h.subtree_end, h.depth):
        assert not a.flags.writeable


# ---------------------------------------------------------------- cursors

def _tree():
    #        0
    #      / | \
    #     1  4  5
    #    / \     \
    #   2   3     6
    return Hierarchy([-1, 0, 1, 1, 0, 0, 5])


def test_cursor_moves():
    h = _tree()
    root = h.root()
    assert root.valid and root.index == 0
    a = root.first_child()
    assert a.index == 1
    assert a.first_child().index == 2
    assert a.first_child().next_sibling().index == 3
    assert a.first_child().next_sibling().prev_sibling().index == 2
    assert a.next_sibling().index == 4 and a.next_sibling().next_sibling().index == 5
    assert h.cursor(6).parent().index == 5 and h.cursor(6).parent().parent().index == 0
    assert [c.index for c in root.children()] == [1, 4, 5]
    assert [c.index for c in h.cursor(2).children()] == []


@pytest.mark.parametrize(
    "start, move",
    [
        (0, "parent"),
        (0, "next_sibling"),
        (0, "prev_sibling"),
        (1, "prev_sibling"),
        (5, "next_sibling"),
        (3, "next_sibling"),
        (2, "first_child"),
        (6, "first_child"),
        (4, "first_child"),
    ],
)
def test_moving_off_the_tree_gives_invalid_cursor_and_it_stays_invalid(start, move):
    h = _tree()
    c = getattr(h.cursor(start), move)()
    assert c.valid is False and c.index == -1
    for m in ("parent", "first_child", "next_sibling", "prev_sibling"):
        d = getattr(c, m)()
        assert d.valid is False and d.index == -1
    assert list(c.children()) == []


@pytest.mark.parametrize("index", [-1, -5, 7, 100])
def test_out_of_range_cursor_is_invalid(index):
    c = Cursor(_tree(), index)
    assert not c.valid and c.index == -1
    seen = []
    traverse(c, seen.append)
    assert seen == []


@SETTINGS
@given(depth_first_parents())
def test_cursor_walk_reaches_every_bone_like_a_recursive_walk(parents):
    h = Hierarchy(parents)
    order = []

    def walk(c):
        order.append(c.index)
        for ch in c.children():
            assert ch.parent().index == c.index
            walk(ch)

    walk(h.root())
    assert order == recursive_walk(parents, 0) == list(range(len(parents)))


# ---------------------------------------------------------------- traversal

@SETTINGS
@given(depth_first_parents(), st.data())
def test_traverse_visits_subtree_depth_first(parents, data):
    h = Hierarchy(parents)
    start = data.draw(st.integers(0, len(parents) - 1))
    seen = []
    traverse(h.cursor(start), lambda c: seen.append(c.index))
    assert seen == recursive_walk(parents, start)


@SETTINGS
@given(depth_first_parents(), st.data())
def test_traverse_with_passes_the_items(parents, data):
    h = Hierarchy(parents)
    start = data.draw(st.integers(0, len(parents) - 1))
    items = [f"bone{i}" for i in range(len(parents))]
    seen = []
    traverse_with(h.cursor(start), items, lambda c, item: seen.append((c.index, item)))
    assert seen == [(i, f"bone{i}") for i in recursive_walk(parents, start)]


def test_traverse_with_rejects_short_items():
    h = _tree()
    with pytest.raises(ValueError, match="at least 7 entries, got 3"):
        traverse_with(h.root(), [1, 2, 3], lambda c, x: None)


def test_traverse_with_numpy_rows():
    h = _tree()
    rows = np.arange(14.0).reshape(7, 2)
    got = []
    traverse_with(h.cursor(1), rows, lambda c, r: got.append(r.tolist()))
    assert got == [[2.0, 3.0], [4.0, 5.0], [6.0, 7.0]]


# ---------------------------------------------------------------- builder

def test_seed_example():
    b = SkeletonBuilder("root", BonePose())
    parent = b.root()
    c = b.add_bone(parent, "test1", BonePose(rotation=(0, 0, 45), length=20))
    assert c.valid and c.name == "test1"
    skel = b.build()
    assert skel.names == ("root", "test1")
    np.testing.assert_array_equal(skel.parents, [-1, 0])
    np.testing.assert_allclose(skel.rest_offsets[1], [0.0, 20.0, 0.0])
    expected = Rotation.from_euler("z", 45, degrees=True).as_quat()
    np.testing.assert_allclose(skel.bind_rotations[1], expected, atol=1e-15)
    np.testing.assert_allclose(skel.bind_rotations[0], [0, 0, 0, 1])
    assert skel.bone_lengths()[1] == pytest.approx(20.0)


def test_bone_pose_variants():
    b = SkeletonBuilder("hips", BonePose(offset=(1, 90, 2)))
    b.add_bone("hips", "a", BonePose(rotation=(10, 20, 30), offset=(3, 4, 0)))
    b.add_bone("hips", "b", BonePose(rotation=(0.0, 0.0, 0.0, 2.0), length=5, axis=(1, 0, 0)))
    b.add_bone(0, "c", BonePose(length=3, axis=(0, 0, -2)))
    skel = b.build()
    np.testing.assert_allclose(skel.rest_offsets, [[1, 90, 2], [3, 4, 0], [5, 0, 0], [0, 0, -3]])
    # Euler triples in a BonePose are intrinsic XYZ degrees
    np.testing.assert_allclose(skel.bind_rotations[1], Rotation.from_euler("XYZ", [10, 20, 30], degrees=True).as_quat())
    np.testing.assert_allclose(skel.bind_rotations[2], [0, 0, 0, 1])  # quaternions are normalised
    np.testing.assert_allclose(skel.bone_lengths(), [0.0, 5.0, 5.0, 3.0])


def test_builder_reorders_depth_first():
    b = SkeletonBuilder("root")
    left = b.add_bone(b.root(), "left", BonePose(length=1))
    right = b.add_bone(b.root(), "right", BonePose(length=2))
    b.add_bone(left, "left_knee", BonePose(length=3))
    b.add_bone(right, "right_knee", BonePose(length=4))
    b.add_bone("left_knee", "left_foot", BonePose(length=5))
    b.add_bone(b.root(), "spine", BonePose(length=6))
    skel = b.build()
    assert skel.names == ("root", "left", "left_knee", "left_foot", "right", "right_knee", "spine")
    np.testing.assert_array_equal(skel.parents, [-1, 0, 1, 2, 0, 4, 0])
    np.testing.assert_allclose(skel.bone_lengths(), [0, 1, 3, 5, 2, 4, 6])


@SETTINGS
@given(any_parents(max_bones=20), st.randoms(use_true_random=False))
def test_builder_any_insertion_order_gives_a_valid_equivalent_skeleton(parents, rnd):
    # insert the bones of a random tree in a random topological order
    n = len(parents)
    ch = children_lists(parents)
    ready, order = list(ch[0]), []
    while ready:
        i = ready.pop(rnd.randrange(len(ready)))
        order.append(i)
        ready.extend(ch[i])
    b = SkeletonBuilder("b0")
    for i in order:
        b.add_bone(f"b{parents[i]}", f"b{i}", BonePose(offset=(i, 0, 0)))
    skel = b.build()
    assert sorted(skel.names) == sorted(f"b{i}" for i in range(n))
    assert is_depth_first(list(skel.parents))
    for k, name in enumerate(skel.names):
        i = int(name[1:])
        assert skel.rest_offsets[k, 0] == i
        if k:
            assert skel.names[skel.parents[k]] == f"b{parents[i]}"


def test_builder_rejects():
    b = SkeletonBuilder("root")
    b.add_bone(b.root(), "arm")
    with pytest.raises(ValueError, match="'arm' is already used"):
        b.add_bone(b.root(), "arm")
    with pytest.raises(ValueError, match="'root' is already used"):
        b.add_bone("arm", "root")
    with pytest.raises(ValueError, match="Unknown parent bone 'leg'"):
        b.add_bone("leg", "foot")
    with pytest.raises(ValueError, match="Invalid parent bone index 9"):
        b.add_bone(9, "foot")
    with pytest.raises(ValueError, match="non-empty bone name"):
        b.add_bone(0, "")
    with pytest.raises(ValueError, match="another builder"):
        b.add_bone(SkeletonBuilder("x").root(), "foot")
    with pytest.raises(TypeError, match="BonePose"):
        b.add_bone(0, "foot", (0, 0, 0))
    with pytest.raises(ValueError, match=r"\(2,\)"):
        b.add_bone(0, "foot", BonePose(rotation=(1, 2)))
    with pytest.raises(ValueError, match=r"\(4,\)"):
        b.add_bone(0, "foot", BonePose(offset=(1, 2, 3, 4)))
    assert len(b) == 2  # failed adds leave nothing behind
    assert b.build().names == ("root", "arm")


# ---------------------------------------------------------------- the frozen skeleton

def _skeleton():
    b = SkeletonBuilder("hips", BonePose(offset=(0, 1, 0)))
    spine = b.add_bone(b.root(), "spine", BonePose(length=0.3))
    b.add_bone(spine, "head", BonePose(length=0.2, rotation=(0, 30, 0)))
    lleg = b.add_bone(b.root(), "lleg", BonePose(offset=(0.1, -0.5, 0)))
    b.add_bone(lleg, "lfoot", BonePose(offset=(0, -0.4, 0.1)))
    return b.build()


def test_skeleton_arrays_are_read_only():
    s = _skeleton()
    for a in (s.parents, s.rest_offsets, s.bind_rotations, *s.levels):
        assert not a.flags.writeable
        with pytest.raises(ValueError):
            a[0] = 0
    assert isinstance(s.names, tuple)
    assert s.rest_offsets.dtype == np.float64 and s.rest_offsets.shape == (5, 3)
    assert s.bind_rotations.shape == (5, 4) and s.parents.dtype == np.int32


def test_skeleton_does_not_share_or_freeze_caller_arrays():
    offsets = np.zeros((3, 3))
    base = np.zeros((4, 4))
    rot = base[:3]  # a contiguous view: freezing it would leave `base` writeable
    rot[:, 3] = 1.0
    s = Skeleton(["a", "b", "c"], [-1, 0, 1], offsets, rot)
    assert offsets.flags.writeable and rot.flags.writeable
    offsets[:] = 9.0
    base[:] = 0.5
    np.testing.assert_array_equal(s.rest_offsets, 0.0)
    np.testing.assert_array_equal(s.bind_rotations[:, 3], 1.0)


def test_skeleton_levels_subtree_lengths_index():
    s = _skeleton()
    assert s.names == ("hips", "spine", "head", "lleg", "lfoot")
    assert s.n_bones == len(s) == 5
    assert [lv.tolist() for lv in s.levels] == [[0], [1, 3], [2, 4]]
    assert s.subtree("spine").tolist() == [1, 2]
    assert s.subtree(3).tolist() == [3, 4]
    assert s.subtree("hips").tolist() == [0, 1, 2, 3, 4]
    assert s.subtree("head").tolist() == [2]
    np.testing.assert_allclose(s.bone_lengths(), [0.0, 0.3, 0.2, np.hypot(0.1, 0.5), np.hypot(0.4, 0.1)])
    assert s.index("lfoot") == 4
    with pytest.raises(KeyError, match="No bone named 'tail'"):
        s.index("tail")
    assert s.cursor("lleg").first_child().index == 4
    assert s.root().index == 0
    assert s.tree_lines() == ["hips", "  spine", "    head", "  lleg", "    lfoot"]


@SETTINGS
@given(depth_first_parents())
def test_levels_group_by_depth(parents):
    s = Skeleton([f"j{i}" for i in range(len(parents))], parents, np.zeros((len(parents), 3)))
    seen = np.concatenate(s.levels)
    assert sorted(seen.tolist()) == list(range(len(parents)))
    for d, lv in enumerate(s.levels):
        for i in lv:
            depth, j = 0, int(i)
            while parents[j] >= 0:
                j, depth = parents[j], depth + 1
            assert depth == d


def test_skeleton_rejects():
    with pytest.raises(ValueError, match="Expected 2 bone names, got 1"):
        Skeleton(["a"], [-1, 0], np.zeros((2, 3)))
    with pytest.raises(ValueError, match="'a' appears more than once"):
        Skeleton(["a", "a"], [-1, 0], np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"\(2, 3\), got \(3, 3\)"):
        Skeleton(["a", "b"], [-1, 0], np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"\(2, 4\), got \(2, 3\)"):
        Skeleton(["a", "b"], [-1, 0], np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="finite"):
        Skeleton(["a", "b"], [-1, 0], [[0, 0, 0], [np.nan, 0, 0]])


def test_skeleton_equality():
    a, b = _skeleton(), _skeleton()
    assert a == b and a.same_topology(b)
    c = Skeleton(a.names, a.parents, a.rest_offsets + 1.0, a.bind_rotations)
    assert c != a and c.same_topology(a)
    d = Skeleton(a.names, a.parents, a.rest_offsets, -a.bind_rotations)  # q and -q: same rotations
    assert d == a
