"""The seed's first script runs as written, against the real ACCAD Female1 BVH files.

A temporary ``female/`` folder of symlinks to ``shared/data/bvh/accad_Female1_*.bvh`` under their
original names (the ``accad_`` prefix stripped) stands in for the seed's clip folder. Skips when
the shared data is absent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from loci_ecs.animtree import Clip, Sequence, Stage, Tree
from loci_ecs.io import load_bvh
from loci_ecs.script import ClipNotFoundError, SkeletonMismatchError, load_script, parse_script

REPO = Path(__file__).resolve().parent.parent

SEED = """<actor>
  <activities>
    <activity id="montage">
        <sequence loop="true">
          <stage overlap="500"><clip name="female/Female1_D6_CartWheel.bvh"        /></stage>
          <stage overlap="500"><clip name="female/Female1_B01_StandToWalk.bvh"     /></stage>
          <stage overlap="500"><clip name="female/Female1_C05_WalkToRun.bvh"       /></stage>
          <stage overlap="500"><clip name="female/Female1_C11_RunTurnLeft90.bvh"   /></stage>
          <stage overlap="500"><clip name="female/Female1_C20_RunToJumpToWalk.bvh" /></stage>
        </sequence>
    </activity>
  </activities>
</actor>
"""
SEED_FILES = ["Female1_D6_CartWheel.bvh", "Female1_B01_StandToWalk.bvh", "Female1_C05_WalkToRun.bvh",
              "Female1_C11_RunTurnLeft90.bvh", "Female1_C20_RunToJumpToWalk.bvh"]


@pytest.fixture()
def female_root(bvh_dir, tmp_path) -> Path:
    """A folder holding ``female/`` with symlinks named as in the seed."""
    root = tmp_path / "clips"
    (root / "female").mkdir(parents=True)
    found = sorted(bvh_dir.glob("accad_Female1_*.bvh"))
    if not found:
        pytest.skip(f"no accad_Female1_*.bvh in {bvh_dir}")
    for f in found:
        (root / "female" / f.name[len("accad_"):]).symlink_to(f)
    missing = [n for n in SEED_FILES if not (root / "female" / n).exists()]
    if missing:
        pytest.skip(f"seed clips missing from the corpus: {missing}")
    return root


def _check_seed(script, bvh_dir: Path):
    assert set(script.activities) == {"montage"} and script.default_activity == "montage"
    tree = script.activities["montage"]
    seq = tree.root
    assert isinstance(seq, Sequence) and seq.loop is True and len(seq.stages) == 5
    assert [s.overlap_ms for s in seq.stages] == [500.0] * 5
    # each stage plays its clip once (a clip directly under a stage defaults to loop="false")
    assert tree == Tree(root=Sequence(stages=tuple(Stage(Clip(f"female/{n}", loop=False), 500.0) for n in SEED_FILES),
                                      loop=True), params={})
    assert list(script.clips) == [f"female/{n}" for n in SEED_FILES]
    assert script.fade_ms == {"montage": 0.0} and script.params == {}
    # the clips are the files, loaded independently here
    for n in SEED_FILES:
        ref = load_bvh(bvh_dir / f"accad_{n}")
        got = script.clips[f"female/{n}"]
        assert got.n_frames == ref.clip.n_frames and got.frame_time == pytest.approx(ref.clip.frame_time)
        np.testing.assert_array_equal(got.rotations, ref.clip.rotations)
        np.testing.assert_array_equal(got.root_positions, ref.clip.root_positions)
        assert script.skeleton.same_topology(ref.skeleton)
    assert script.skeleton.n_bones == 22 and script.skeleton.names[0] == "Hips"


def test_seed_script_verbatim_next_to_its_clips(female_root, bvh_dir):
    path = female_root / "montage.xml"
    path.write_text(SEED)
    script = load_script(path)
    _check_seed(script, bvh_dir)
    assert script.source == path
    assert script.clip_sources["female/Female1_D6_CartWheel.bvh"] == str(female_root / "female" / SEED_FILES[0])


def test_shipped_montage_is_the_seed_and_runs_through_a_search_path(female_root, bvh_dir):
    shipped = REPO / "demos" / "scripts" / "montage.xml"
    assert shipped.read_text() == SEED
    # the shipped script's own folder has no female/; the user's search path supplies it
    _check_seed(load_script(shipped, search_paths=[female_root]), bvh_dir)


def test_without_the_clip_folder_the_error_lists_the_paths_searched(female_root, tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    with pytest.raises(ClipNotFoundError) as info:
        parse_script(SEED, base_dir=elsewhere, search_paths=[tmp_path], source="montage.xml")
    err = info.value
    assert (err.line, err.column) == (5, 38)
    assert err.searched == (str(elsewhere / "female" / SEED_FILES[0]), str(tmp_path / "female" / SEED_FILES[0]))


def test_clips_with_different_skeletons_name_both_files(female_root, bvh_dir):
    cmu = bvh_dir / "cmu_01_01_full.bvh"
    if not cmu.exists():
        pytest.skip("cmu_01_01_full.bvh not in the corpus")
    text = SEED.replace('<clip name="female/Female1_C05_WalkToRun.bvh"       />', f'<clip name="{cmu}"/>')
    with pytest.raises(SkeletonMismatchError) as info:
        parse_script(text, base_dir=female_root, source="mixed.xml")
    err = info.value
    assert err.line == 7
    assert str(cmu) in err.message and "female/Female1_D6_CartWheel.bvh" in err.message
    assert str(female_root / "female" / SEED_FILES[0]) in err.message
