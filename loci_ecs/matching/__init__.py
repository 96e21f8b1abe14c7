"""Motion matching: a feature database built from clips, a batched exact search, inertialized
switches and a spring-damper trajectory controller, as plain kernels over per-actor arrays.

- :mod:`~loci_ecs.matching.features` -- per-frame features of one clip (heading frame)
- :mod:`~loci_ecs.matching.database` -- the packed, normalised database, tags, search bounds, .npz
- :mod:`~loci_ecs.matching.build` -- building it serially, in a process pool or on Dask
- :mod:`~loci_ecs.matching.search` -- the batched search kernel and the switch rule
- :mod:`~loci_ecs.matching.inertialize` -- offsets stored at a switch, decayed every frame
- :mod:`~loci_ecs.matching.sampling` -- the database pose at each playhead, offsets applied in the same pass
- :mod:`~loci_ecs.matching.trajectory` -- desired velocity/facing -> predicted trajectory -> queries
- :mod:`~loci_ecs.matching.player` -- :class:`MatchingPlayer`, the whole loop for N actors
"""

from __future__ import annotations

from loci_ecs.matching.build import build_database, clip_loops, expected_hash
from loci_ecs.matching.database import ALL_TAGS, MatchingDatabase, PlaybackTables, SearchTables, search_tables
from loci_ecs.matching.features import GROUPS, N_FEATURES, clip_features, group_slices, horizon_frames
from loci_ecs.matching.inertialize import (DEFAULT_HALFLIFE, InertialState, PoseBuffers, inertial_state,
                                           inertialize_transition, inertialize_update, pose_buffers)
from loci_ecs.matching.player import (DEFAULT_SYNC, MatchingPlayer, SyncParams, sample_frames, sync_character,
                                      sync_params)
from loci_ecs.matching.sampling import sample_inertialized, shown_rates
from loci_ecs.matching.search import brute_force_search, search_frames, switch_needed
from loci_ecs.matching.trajectory import (HORIZON_SECONDS, QueryTables, TrajectoryState, build_queries,
                                          predict_trajectory, trajectory_state, trajectory_update)

__all__ = [
    "ALL_TAGS", "DEFAULT_HALFLIFE", "DEFAULT_SYNC", "SyncParams", "sync_character", "sync_params", "GROUPS", "HORIZON_SECONDS", "InertialState", "MatchingDatabase",
    "MatchingPlayer", "N_FEATURES", "PlaybackTables", "PoseBuffers", "QueryTables", "SearchTables",
    "TrajectoryState", "brute_force_search", "build_database", "build_queries", "clip_features", "clip_loops",
    "expected_hash", "group_slices", "horizon_frames", "inertial_state", "inertialize_transition",
    "inertialize_update", "pose_buffers", "predict_trajectory", "sample_frames", "sample_inertialized", "search_frames", "search_tables", "shown_rates",
    "switch_needed", "trajectory_state", "trajectory_update",
]
