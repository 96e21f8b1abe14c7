"""What the IK stage reads from an actor bank each frame: foot contacts and the ground under the root.

* **Contacts from clip markers.** A clip's ``foot_down`` / ``foot_up`` markers (authored, or from
  :func:`loci_ecs.contacts.detect_foot_contacts`, which ``Simulation.add_clips`` runs on clips
  without markers) cut its timeline into contact windows per foot: at clip time ``t`` a foot is
  down when the last of its markers at or before ``t`` is a ``foot_down`` (looking back across the
  loop seam: before the first marker the clip's last marker rules). A clip with no markers for a
  foot has it down all the time (a standing clip such as ``idle``). An actor's foot is in contact
  when the blend weights of the leaves that have it down make at least half of the weight of all
  its non-additive leaves (additive deltas do not stand).
* **Ground under the root.** The actor's base height (``position[:, 1]``, the plane the animation
  stands on) follows the terrain height under its motion root, smoothed by a first-order filter
  of time constant ``tau``. The height is read ``tau`` seconds ahead along the root's velocity,
  so on a constant slope the filtered base has no lag, while a step edge is still spread over
  about ``3 tau``. A row whose ``ready`` flag is off snaps to the terrain (first frame after spawn).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Sequence

import numpy as np
from numba import njit

from loci_ecs.errors import LociValueError
from loci_ecs.terrain import terrain_height_normal

__all__ = ["ContactTable", "contact_table", "leaf_contacts", "follow_ground"]


class ContactTable(NamedTuple):
    """Foot markers of a clip library per (clip, foot), CSR layout (C clips, F feet, M markers).

    start : (C * F + 1,) int64 — markers of clip c, foot f are rows ``start[c*F+f]:start[c*F+f+1]``
    time : (M,) f64 — clip-local times, ascending within a run
    down : (M,) bool — True for ``foot_down``, False for ``foot_up``
    duration : (C,) f64 — clip durations (loop period)
    n_feet : int (F)
    """

    start: np.ndarray
    time: np.ndarray
    down: np.ndarray
    duration: np.ndarray
    n_feet: int


def contact_table(library: Any, feet: Sequence[str], down: str = "foot_down", up: str = "foot_up") -> ContactTable:
    """The :class:`ContactTable` of ``library`` (a :class:`~loci_ecs.motion.ClipLibrary`) for the
    feet named ``feet`` (bone names, e.g. ("LeftFoot", "RightFoot")); markers with other names or
    bones are ignored."""
    names = list(library.marker_names)
    bones = [library.skeleton.index(b) for b in feet]
    nf = len(bones)
    nc = library.n_clips
    d_id = names.index(down) if down in names else -2
    u_id = names.index(up) if up in names else -2
    runs: list[list[tuple[float, bool]]] = [[] for _ in range(nc * nf)]
    for k in range(library.n_markers):  # build time, a few markers per clip
        nid = int(library.marker_name_id[k])
        if nid not in (d_id, u_id):
            continue
        b = int(library.marker_bone[k])
        if b not in bones:
            continue
        runs[int(library.marker_clip[k]) * nf + bones.index(b)].append((float(library.marker_time[k]), nid == d_id))
    start = np.zeros(nc * nf + 1, np.int64)
    times, downs = [], []
    for i, run in enumerate(runs):
        run.sort(key=lambda r: r[0])
        times += [t for t, _ in run]
        downs += [d for _, d in run]
        start[i + 1] = start[i] + len(run)
    return ContactTable(start, np.array(times, np.float64), np.array(downs, np.bool_),
                        np.ascontiguousarray(library.duration, dtype=np.float64), nf)


@njit(cache=True, error_model="numpy")
def _foot_down(table, clip, foot, t):
    lo = table.start[clip * table.n_feet + foot]
    hi = table.start[clip * table.n_feet + foot + 1]
    if hi == lo:
        return True  # no markers for this foot: a standing clip
    k = hi - 1  # before the first marker: the last one rules (across the loop seam)
    for m in range(lo, hi):
        if table.time[m] <= t:
            k = m
        else:
            break
    return table.down[k]


@njit(cache=True, error_model="numpy")
def leaf_contacts(table, leaf_clip, leaf_loop, leaf_skip, time, weight, n, out):
    """Contact flags for rows [0, n) from the leaves' playheads and blend weights.

    leaf_clip (L,) int32, leaf_loop (L,) bool, leaf_skip (L,) bool (additive leaves);
    time (cap, L) f64 unwrapped playheads, weight (cap, L) blend weights; out (>= n, F) bool.
    """
    nl = leaf_clip.shape[0]
    nf = table.n_feet
    for a in range(n):
        for f in range(nf):
            total = 0.0
            down = 0.0
            for l in range(nl):
                w = weight[a, l]
                if w <= 0.0 or leaf_skip[l]:
                    continue
                c = leaf_clip[l]
                d = table.duration[c]
                t = time[a, l]
                if leaf_loop[l] and d > 0.0:
                    t = t - math.floor(t / d) * d
                else:
                    t = min(max(t, 0.0), d)
                total += w
                if _foot_down(table, c, f, t):
                    down += w
            out[a, f] = total > 0.0 and down >= 0.5 * total


@njit(cache=True, error_model="numpy")
def follow_ground(terrain, position, velocity, ready, dt, tau, n):
    """Smooth ``position[:n, 1]`` toward the terrain height under each root (module docstring).

    position (cap, 3) f64 (written: y); velocity (cap, 3) f32 world m/s; ready (>= n,) bool
    (written: True); dt, tau : seconds.
    """
    k = 1.0 - math.exp(-dt / tau) if tau > 0.0 else 1.0
    for a in range(n):
        x = position[a, 0]
        z = position[a, 2]
        if not ready[a]:
            h, _nx, _ny, _nz = terrain_height_normal(terrain, x, z)
            position[a, 1] = h
            ready[a] = True
            continue
        h, _nx, _ny, _nz = terrain_height_normal(terrain, x + velocity[a, 0] * tau, z + velocity[a, 2] * tau)
        position[a, 1] += (h - position[a, 1]) * k


def check_tau(tau: float) -> float:
    t = float(tau)
    if not (math.isfinite(t) and t >= 0.0):
        raise LociValueError(f"Expected a ground time constant >= 0 seconds, got {tau!r}.")
    return t
