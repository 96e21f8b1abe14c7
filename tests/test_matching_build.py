"""Building a database serially, in a local process pool and on a local Dask cluster gives the same bytes."""

from __future__ import annotations

import pytest

from loci_ecs.errors import LociTypeError
from loci_ecs.matching import build_database
from loci_ecs.procedural import humanoid, locomotion_clips

_ARRAYS = ("raw_features", "features", "mean", "scale", "frame_tags", "rotations", "angular_velocity",
           "root_height", "root_velocity", "root_xz", "root_yaw", "contacts", "clip_offset", "clip_loop")


def _same(a, b):
    for k in _ARRAYS:
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), k
    assert a.content_hash == b.content_hash and a.clip_names == b.clip_names and a.tag_names == b.tag_names


@pytest.fixture(scope="module")
def inputs():
    s = humanoid()
    return s, locomotion_clips(s), {"idle": "idle", "turn_left": [("turn", 0, 20)]}


def test_process_pool_equals_serial(inputs):
    s, clips, tags = inputs
    serial = build_database(clips, s, tags=tags, scheduler="serial")
    pooled = build_database(clips, s, tags=tags, max_workers=2)
    _same(serial, pooled)


def test_dask_local_cluster_equals_serial(inputs):
    distributed = pytest.importorskip("distributed")
    s, clips, tags = inputs
    serial = build_database(clips, s, tags=tags, scheduler="serial")
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            on_client = build_database(clips, s, tags=tags, scheduler=client)
        on_address = build_database(clips, s, tags=tags, scheduler=cluster.scheduler_address)
    _same(serial, on_client)
    _same(serial, on_address)


def test_changed_input_changes_the_bytes(inputs):
    """Negative control for the comparison above: a different weight gives different features."""
    s, clips, tags = inputs
    a = build_database(clips, s, tags=tags, scheduler="serial")
    b = build_database(clips, s, tags=tags, scheduler="serial", weights={"foot_position": 0.5})
    assert a.features.tobytes() != b.features.tobytes() and a.content_hash != b.content_hash


def test_bad_inputs(inputs):
    s, clips, _ = inputs
    with pytest.raises(LociTypeError, match="Skeleton"):
        build_database(clips)
    with pytest.raises(LociTypeError, match="scheduler"):
        build_database(clips, s, scheduler=42)
    with pytest.raises(LociTypeError, match="SampledClip"):
        build_database({"x": 3}, s)
