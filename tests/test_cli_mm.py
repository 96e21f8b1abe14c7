"""``loci-ecs mm build``: a database file from BVH files that loads back and matches its inputs."""

from __future__ import annotations

from loci_ecs.demos.cli import COMMANDS, main
from loci_ecs.matching import MatchingDatabase


def test_mm_build_writes_a_database_that_loads_and_is_not_stale(bvh_dir, tmp_path, capsys):
    assert "mm" in COMMANDS
    pattern = str(bvh_dir / "accad_Female1_C*_Run*.bvh")   # C03_Run, C04_RunToWalk1, C11_RunTurnLeft90
    out = tmp_path / "db.npz"
    assert main(["mm", "build", pattern, "-o", str(out), "--scheduler", "serial"]) == 0
    assert str(out) in capsys.readouterr().out
    files = sorted(bvh_dir.glob("accad_Female1_C*_Run*.bvh"))
    db = MatchingDatabase.load(out, clips=files)          # raises if it was built from other clips
    assert len(db.clip_names) == len(files) >= 2 and db.n_frames > 100


def test_mm_build_reports_a_missing_folder(tmp_path, capsys):
    assert main(["mm", "build", str(tmp_path / "nothing"), "-o", str(tmp_path / "x.npz"), "--scheduler", "serial"]) == 1
    assert "loci-ecs mm build" in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()
