"""Parallel advance/weights kernels (loci_ecs.kernels.parallel_tree) against the serial ones."""

from __future__ import annotations

import numpy as np
import pytest

from loci_ecs.animtree import Additive, Blend, Clip, Mask, Sequence, Stage, TimeScale, Tree, compile_tree
from loci_ecs.kernels.animtree import advance_rows, weights_rows
from loci_ecs.kernels.parallel_tree import advance_rows_parallel, weights_rows_parallel
from loci_ecs.motion import ClipLibrary
from loci_ecs.procedural import humanoid, locomotion_clips
from loci_ecs.threads import set_threads

FIELDS = ("time", "prev_time", "seq_time", "weight", "term_w", "term_on", "term_bw", "group_on", "add_alpha")


def _template():
    skel = humanoid()
    lib = ClipLibrary(skel, locomotion_clips(skel))
    tree = Tree(
        Additive(
            Mask(Blend((Clip("walk", start="p"), TimeScale(Clip("run"), scale="k")), weights="mix"),
                 Sequence((Stage(Clip("idle")), Stage(Clip("walk"), overlap_ms=200.0)), loop=True),
                 subtree="Spine", weight="m"),
            Clip("turn_left"), reference="idle", weight="a"),
        params={"p": 0.0, "k": 1.0, "mix": (0.5, 0.5), "m": 0.5, "a": 0.5})
    return compile_tree(tree, lib)


def _state(tpl, n, rng):
    s = tpl.new_state(n)
    for name, lo, hi in (("p", 0.0, 2.0), ("k", -1.5, 2.0), ("mix", 0.0, 1.0), ("m", 0.0, 1.0), ("a", -0.2, 1.0)):
        cols = tpl.param_slice(name)
        s.params[:, cols] = rng.uniform(lo, hi, s.params[:, cols].shape)
    s.restart_rows(np.arange(n))
    return s


def _run(tpl, s, n, dt, parallel):
    adv, wts = (advance_rows_parallel, weights_rows_parallel) if parallel else (advance_rows, weights_rows)
    for _ in range(5):
        adv(s._rows, n, dt, s.tables, tpl.program, tpl.sequences, tpl.scratch)
        wts(s._rows, n, s.tables, tpl.program, tpl.sequences, tpl.scratch)
    return {f: getattr(s, f).copy() for f in FIELDS}


@pytest.mark.parametrize("n", [1, 7, 300])
def test_parallel_advance_and_weights_match_serial_bit_for_bit(n):
    set_threads(2)
    tpl = _template()
    serial = _run(tpl, _state(tpl, n, np.random.default_rng(3)), n, 0.37, parallel=False)
    par = _run(tpl, _state(tpl, n, np.random.default_rng(3)), n, 0.37, parallel=True)
    for f in FIELDS:
        assert np.array_equal(serial[f], par[f]), f
    # negative control: a different step is seen by the comparison
    other = _run(tpl, _state(tpl, n, np.random.default_rng(3)), n, 0.38, parallel=True)
    assert not np.array_equal(serial["time"], other["time"])
