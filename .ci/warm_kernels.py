"""CI helper: compile the slowest numba kernels on the machine's second core while the tests run
on the first (pytest is single-process), so the tests load them from numba's cache.

A cold test run spends most of its time compiling (about 14 of 19 minutes on the 2-core CI
machine); the two IK frame kernels alone take about 4 minutes. This only warms the cache: the
tests run the same code either way, and a kernel the tests reach first is simply compiled twice.
"""

from __future__ import annotations

import numpy as np

from loci_ecs.ik import IKPose, humanoid_rig, new_inputs, new_state, solve_ik
from loci_ecs.procedural import humanoid
from loci_ecs.systems.warmup import warm_up
from loci_ecs.terrain import FlatTerrain


def main() -> None:
    skel = humanoid()
    rig = humanoid_rig(skel)
    n = 2
    for reference in (False, True):  # the blocked kernel, then the per-actor reference
        pose = IKPose(np.tile(skel.bind_rotations.astype(np.float32), (n, 1, 1)), np.zeros((n, 3), np.float32),
                      np.zeros((n, 3), np.float32), np.zeros(n, np.float32))
        solve_ik(rig, FlatTerrain(), pose, new_inputs(rig, n), new_state(rig, n), 1.0 / 60.0, reference=reference)
    warm_up()  # the crowd frame's kernels


if __name__ == "__main__":
    main()
