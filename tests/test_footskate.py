"""Foot-skate cleanup at packing time (loci_ecs.motion.footskate), on real takes and the procedural walk.

Checked from outside: the issue's contact metric (tests/_quality.py) on 60 Hz playback with root
motion, and the cleaned clip itself (which joints changed, heights, the root track).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from _quality import record, skate_stats
from loci_ecs.animtree import Clip, Tree
from loci_ecs.contacts import detect_foot_contacts
from loci_ecs.errors import LociValueError
from loci_ecs.fk import local_to_model
from loci_ecs.motion.footskate import _legs, clean_foot_skate, foot_skate
from loci_ecs.motion.seams import trim_to_cycles
from loci_ecs.procedural import humanoid, locomotion_clips
from loci_ecs.systems.simulation import Simulation

TAKES = {"walk": "accad_Female1_B03_Walk1.bvh", "run": "accad_Female1_C03_Run.bvh"}


def _take(bvh_dir, name):
    from loci_ecs.io import load_bvh

    b = load_bvh(bvh_dir / TAKES[name])
    clip, _ = trim_to_cycles(dataclasses.replace(b.clip, markers=detect_foot_contacts(b.skeleton, b.clip)))
    return b.skeleton, clip


@pytest.mark.parametrize("name, gain", [("walk", 0.7), ("run", 0.85)])
def test_cleanup_changes_only_the_legs_and_cuts_the_slide(bvh_dir, name, gain):
    """The run gains less: its legs are nearly straight at landing, and pins out of reach are
    only followed as far as the bent leg reaches (the foot is never lifted)."""
    skel, clip = _take(bvh_dir, name)
    out, rep = clean_foot_skate(skel, clip, loop=True)
    assert rep.pins >= 2 and rep.after < gain * rep.before, rep
    assert foot_skate(skel, clip) == pytest.approx(rep.before)
    np.testing.assert_array_equal(out.root_positions[:, [0, 2]], clip.root_positions[:, [0, 2]])  # root motion
    lowered = out.root_positions[:, 1] - clip.root_positions[:, 1]  # the level floor: a line, or nothing
    np.testing.assert_allclose(np.diff(lowered, 2), 0.0, atol=1e-9)
    legs = {j for lg in _legs(skel) for j in (lg.hip, lg.knee, lg.ankle)}
    other = [b for b in range(skel.n_bones) if b not in legs]
    np.testing.assert_allclose(out.rotations[:, other], clip.rotations[:, other], atol=0)
    _, p0 = local_to_model(skel, clip.rotations, None, clip.root_positions)
    _, p1 = local_to_model(skel, out.rotations, None, out.root_positions)
    ankles = [lg.ankle for lg in _legs(skel)]
    # ankle heights follow the root's levelling only (targets keep the captured height and are
    # moved back within reach); 0.1 mm for the soft IK at full reach
    assert np.abs(p1[:, ankles, 1] - p0[:, ankles, 1] - lowered[:, None]).max() < 1e-4 * 150.0
    assert np.isfinite(out.rotations).all()
    np.testing.assert_allclose(np.linalg.norm(out.rotations, axis=-1), 1.0, atol=1e-9)


def test_cleaned_takes_skate_less_when_played(bvh_dir):
    """The issue's metric on 60 Hz playback: ACCAD walk 1.55 mm and run 3.73 mm per contact frame
    without the cleanup (loop seams and floor contact on in both cases; the library pins after
    resampling, so a 30 fps take's landings between its frames are pinned too)."""
    from loci_ecs.io import load_bvh

    w = load_bvh(bvh_dir / TAKES["walk"])
    r = load_bvh(bvh_dir / TAKES["run"])
    got = {}
    for pin in (False, True):
        for name in ("walk", "run"):
            sim = Simulation()
            sim.add_clips(w.skeleton, {"walk": w.clip, "run": r.clip}, loop_seams=True, floor_contact=True,
                          pin_feet=pin)
            e = sim.spawn_actor(w.skeleton, Tree(Clip(name)))
            got[pin, name] = skate_stats(record(sim, e, w.skeleton, 6.0, events=False))
            sim.close()
    # the bar for skate during contact is 1.5 mm per frame
    assert got[True, "walk"][0] < 0.6 and got[False, "walk"][0] > 1.2
    assert got[True, "run"][0] < 1.5 and got[False, "run"][0] > 3.0
    for name in ("walk", "run"):  # the feet still touch down as often (the levelled walk: twice as often)
        assert got[True, name][2] >= got[False, name][2] - 0.03
    assert got[True, "walk"][2] > 0.4 > got[False, "walk"][2]


def test_a_sloping_capture_floor_is_levelled(bvh_dir):
    """ACCAD's B03 walk: its planted feet rise over the take; after the cleanup the contact heights
    fit a flat line (and without ``level`` the root height is untouched)."""
    from loci_ecs.motion.footskate import _floor_slope  # noqa: F401  (the rule under test)

    skel, clip = _take(bvh_dir, "walk")

    def contact_rise(c):
        _, pos = local_to_model(skel, c.rotations, None, c.root_positions)
        y = pos[:, [lg.ankle for lg in _legs(skel)], 1]
        low = y <= y.min(axis=0) + 0.1 * (y.max(axis=0) - y.min(axis=0))  # roughly the stances
        t = np.nonzero(low)[0]
        return np.polyfit(t, y[low], 1)[0] * (c.n_frames - 1)

    out, _ = clean_foot_skate(skel, clip, loop=True)
    flat, _ = clean_foot_skate(skel, clip, loop=True, level=False)
    assert contact_rise(clip) > 3.0  # cm over the take
    assert abs(contact_rise(out)) < 1.0
    np.testing.assert_array_equal(flat.root_positions, clip.root_positions)


def test_a_clean_walk_stays_as_it_was():
    skel = humanoid()
    clip = locomotion_clips(skel)["walk"]
    out, rep = clean_foot_skate(skel, clip, loop=True)
    assert rep.before < 0.002 * 1.7 and rep.after <= rep.before + 1e-4
    _, p0 = local_to_model(skel, clip.rotations, None, clip.root_positions)
    _, p1 = local_to_model(skel, out.rotations, None, clip.root_positions)
    moved = np.linalg.norm(p1 - p0, axis=-1)
    assert moved.mean() < 0.002 and moved.max() < 0.05  # metres: pins sit within the small slide


def test_a_sliding_foot_is_pinned():
    """Negative control built by hand: the procedural walk with its root track stretched by 8%
    makes every planted foot slide; the cleanup takes most of it out again."""
    skel = humanoid()
    clip = locomotion_clips(skel)["walk"]
    root = clip.root_positions.copy()
    root[:, [0, 2]] *= 1.08
    sliding = dataclasses.replace(clip, root_positions=root)
    assert foot_skate(skel, sliding) > 2.5 * foot_skate(skel, clip)
    out, rep = clean_foot_skate(skel, sliding, loop=True)
    assert rep.after < 0.5 * rep.before, rep


def test_bad_input_is_refused():
    skel = humanoid()
    clip = locomotion_clips(skel)["walk"]
    with pytest.raises(LociValueError, match="SampledClip"):
        clean_foot_skate(skel, object())
    with pytest.raises(LociValueError, match="ramp"):
        clean_foot_skate(skel, clip, ramp=-1.0)


def test_info_reports_the_slide_and_the_floor(bvh_dir):
    import re

    from loci_ecs.demos.info import feet_line
    from loci_ecs.io import load_bvh

    walk = feet_line(load_bvh(bvh_dir / TAKES["walk"]))
    slide, rise = map(float, re.search(r"slide ([\d.]+) mm .* rises (-?\d+) mm", walk).groups())
    assert 1.0 < slide < 4.0 and 40 < rise < 100 and "pin_feet=True" in walk  # the floor climbs ~7 cm



@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), far=st.floats(0.0, 3.0))
def test_reachable_targets_keep_their_height_and_stay_within_the_bent_leg(seed, far):
    """_reachable: a target within reach comes back as is; one beyond is moved back along the
    ground towards the captured ankle until ``_REACH`` of the leg's length, never up or down."""
    from loci_ecs.motion.footskate import _REACH, _reachable

    rng = np.random.default_rng(seed)
    a = rng.normal(0, 1, 3)
    b = a + rng.normal(0, 1, 3) * [0.3, 1.0, 0.3] - [0, 0.45, 0]
    c = b + rng.normal(0, 1, 3) * [0.3, 1.0, 0.3] - [0, 0.45, 0]
    length = np.linalg.norm(b - a) + np.linalg.norm(c - b)
    d = rng.normal(0, 1, 2) * far * length
    at = np.array([c[0] + d[0], c[1], c[2] + d[1]])
    got = np.array(_reachable(tuple(a), tuple(b), tuple(c), tuple(at)))
    assert np.isfinite(got).all() and got[1] == c[1]
    r = _REACH * length
    if np.linalg.norm(at - a) <= r:
        np.testing.assert_array_equal(got, at)
    elif np.linalg.norm(c - a) >= r:
        np.testing.assert_array_equal(got, c)  # the captured leg is itself straight: leave it
    else:
        assert abs(np.linalg.norm(got - a) - r) < 1e-9 * max(1.0, r)
        s = np.dot(got - c, at - c) / np.dot(at - c, at - c)  # on the segment from c towards at
        assert 0.0 <= s <= 1.0 and np.linalg.norm(c + s * (at - c) - got) < 1e-9 * max(1.0, r)


def test_every_shared_take_packs_finite_and_never_slides_more(bvh_dir):
    """The whole BVH corpus through add_clips with every packing-time fix on: finite, and no take
    comes out sliding more than it went in (a cleanup that would is not kept)."""
    from loci_ecs.io import load_bvh

    checked = 0
    for path in sorted(bvh_dir.glob("*.bvh")):
        take = load_bvh(path)
        sim = Simulation()
        lib = sim.add_clips(take.skeleton, {"take": take.clip}, loop_seams=True, floor_contact=True, pin_feet=True)
        sim.close()
        assert np.isfinite(lib.rotations).all() and np.isfinite(lib.root_positions).all(), path.name
        rep = lib.skates[0]
        assert rep.after <= rep.before + 1e-12, (path.name, rep)
        checked += rep.pins > 0
    assert checked >= 50  # most takes have planted feet to pin
