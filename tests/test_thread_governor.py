"""ThreadGovernor: picks the faster of one and several threads from frame times, reacts to a taken core.

The policy tests drive the governor with synthetic frame times (a function of the thread count it
chose), so they test the choices, not this machine's speed.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest

from loci_ecs.errors import LociValueError
from loci_ecs.threads import ThreadGovernor, set_threads

needs_two = pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="numba started with one thread")


@pytest.fixture(autouse=True)
def _restore_threads():
    before = numba.get_num_threads()
    yield
    numba.set_num_threads(before)


def _drive(gov, frames, cost):
    """Run ``frames`` frames whose time is ``cost(threads, frame)``; returns the thread count of each."""
    used = []
    for f in range(frames):
        k = gov.begin()
        assert numba.get_num_threads() == k
        used.append(k)
        gov.end(cost(k, f))
    return np.array(used)


@needs_two
def test_keeps_several_threads_when_they_are_faster():
    gov = ThreadGovernor(2, probe=6, recheck=100)
    used = _drive(gov, 300, lambda k, f: 0.010 if k == 1 else 0.006)
    assert gov.keep == 2
    assert (used == 1).sum() <= 3 * 6  # the first probe and one re-probe per 100 frames
    assert np.all(used[-30:] == 2) or gov.since < 6


@needs_two
def test_chooses_one_thread_when_a_taken_core_makes_two_slower():
    gov = ThreadGovernor(2, probe=6, recheck=100)
    used = _drive(gov, 200, lambda k, f: 0.009 if k == 1 else 0.0105)
    assert gov.keep == 1
    assert (used == 2).mean() < 0.2


@needs_two
def test_two_threads_must_beat_one_by_the_margin():
    gov = ThreadGovernor(2, probe=6, recheck=1000, margin=0.9)
    _drive(gov, 40, lambda k, f: 0.0100 if k == 1 else 0.0095)  # 5% faster is not enough
    assert gov.keep == 1


@needs_two
def test_a_core_taken_mid_run_switches_to_one_thread_within_a_few_frames():
    gov = ThreadGovernor(2, probe=8, recheck=10_000)
    taken = 100
    used = _drive(gov, 200, lambda k, f: 0.009 if k == 1 else (0.006 if f < taken else 0.024))
    assert np.all(used[60:taken] == 2)
    first_single = taken + int(np.argmax(used[taken:] == 1))
    assert first_single - taken <= 4  # probe // 2 slow frames in a row
    assert np.all(used[first_single:] == 1)


@needs_two
def test_a_freed_core_is_found_again_at_the_next_recheck():
    gov = ThreadGovernor(2, probe=6, recheck=50)
    freed = 80
    used = _drive(gov, 300, lambda k, f: 0.009 if k == 1 else (0.012 if f < freed else 0.005))
    assert gov.keep == 2
    back = freed + int(np.argmax(used[freed:] == 2))
    assert back - freed <= 50 + 6
    assert (used[back + 10:] == 1).mean() <= 6 / 50 + 0.02  # only the re-probes of one thread (6 every 50)


def test_one_thread_only_is_a_no_op():
    gov = ThreadGovernor(1)
    used = _drive(gov, 20, lambda k, f: 0.01)
    assert np.all(used == 1) and gov.switches == 0


@pytest.mark.parametrize("kwargs", [dict(threads=0), dict(probe=1), dict(probe=10, recheck=5), dict(margin=0.0),
                                    dict(margin=1.5), dict(spike=0.5), dict(spike=float("nan"))])
def test_bad_settings_are_refused(kwargs):
    with pytest.raises(LociValueError, match="Expected threads >= 1"):
        ThreadGovernor(**kwargs)


@needs_two
def test_adaptive_simulation_gives_the_same_poses_as_a_fixed_one():
    from loci_ecs.demos.bench import build_b1

    set_threads(2)
    fixed, _, _ = build_b1(600, seed=4)
    auto, _, _ = build_b1(600, seed=4, adaptive_threads=True)
    gov = auto.thread_governor
    gov.probe, gov.recheck = 2, 4  # switch often: both counts run during the check
    for _ in range(30):
        fixed.step(1 / 60)
        auto.step(1 / 60)
    assert gov.switches + len(gov.times[1]) > 0  # one thread did run
    a, b = fixed.banks[0], auto.banks[0]
    assert np.array_equal(a.model_rotations[:a.n], b.model_rotations[:b.n])
    assert np.array_equal(a.model_positions[:a.n], b.model_positions[:b.n])
    gov.keep = gov.current = 1  # the governor runs the next frame on one thread ...
    auto.step(1 / 60)
    assert numba.get_num_threads() == 2  # ... and the caller's count is back after it
    fixed.close()
    auto.close()


def test_adaptive_threads_must_be_a_bool():
    from loci_ecs.systems.simulation import Simulation

    with pytest.raises(LociValueError, match="adaptive_threads"):
        Simulation(adaptive_threads="yes")
