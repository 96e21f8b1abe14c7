"""The motion-matching row of ``loci-ecs bench --mm``: its database and its measurement (small sizes)."""

from __future__ import annotations

import json

import numpy as np

from loci_ecs.demos import bench
from loci_ecs.demos.cli import main


def test_matching_database_is_retimed_copies():
    db = bench.matching_database(1000)
    assert db.n_frames >= 1000
    assert len(db.clip_names) > 5 and len(set(np.round(db.clip_frame_time, 9))) > 1   # copies at other rates
    # retimed copies are not duplicates: a copy's features differ from the original's
    walk = db.features[db.clip_frames("walk_0")]
    other = db.features[db.clip_frames("walk_1")]
    assert walk.shape == other.shape and not np.allclose(walk, other)


def test_measure_matching_row_fields():
    db = bench.matching_database(800)
    row = bench.measure_matching(db, 60, 3)
    assert row["actors"] == 60 and row["queries_per_frame"] == 10 and row["frames"] == db.n_frames
    assert row["ms_per_frame"] > 0 and np.isclose(row["us_per_query"], row["ms_per_frame"] * 100)


def test_bench_json_has_the_matching_rows(capsys, monkeypatch):
    monkeypatch.setattr(bench, "MM_FRAMES", (700,))
    monkeypatch.setattr(bench, "MM_ACTORS", (30, 60))
    assert main(["bench", "--actors", "32", "--frames", "2", "--threads", "1", "--channels", "3", "--no-steering",
                 "--mm", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    rows = data["matching"]
    assert [r["actors"] for r in rows] == [30, 60]
    for r in rows:
        assert r["frames"] >= 700 and r["queries_per_frame"] == r["actors"] // 6 and r["us_per_query"] > 0
