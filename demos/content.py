"""Where demos get their clips: the built-in procedural set, or a folder of real BVH files.

``locomotion(clips_dir=None)`` returns a skeleton and a dict with the roles the demos use
(``idle``, ``walk``, ``run``, ``turn_left``, ``turn_right``). From a folder, the BVH files of the
most common skeleton are loaded and given roles by their file names (``Stand``/``Idle`` -> idle,
``Walk`` -> walk, ``Run`` -> run, ``TurnLeft``/``turn-left`` -> turn_left, ...; files are loaded in
metres (``load_bvh(scale="auto")``, units detected from the standing height); transitions such
as ``WalkToRun`` are skipped). A folder without an idle or a walk clip is refused with the reason;
missing run or turn clips are stood in for by the walk, and the choice for every role is reported. Clips with no markers get ``foot_down``/``foot_up`` when the simulation
registers them (``Simulation.add_clips`` runs foot-contact detection), so footsteps need no authoring.
"""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path

__all__ = ["ROLES", "Locomotion", "locomotion", "role_of"]

ROLES = ("idle", "walk", "run", "turn_left", "turn_right")
_PATTERNS = {
    "turn_left": re.compile(r"turn[\W_]*left|left[\W_]*turn", re.I),
    "turn_right": re.compile(r"turn[\W_]*right|right[\W_]*turn", re.I),
    "run": re.compile(r"run|jog|dash", re.I),
    "walk": re.compile(r"walk", re.I),
    "idle": re.compile(r"idle|stand", re.I),
}


def role_of(name: str) -> str | None:
    """The locomotion role a file name suggests, or None (transitions and others)."""
    stem = Path(name).stem
    if re.search(r"[a-z0-9]To[A-Z]|[_\-]to[_\-]", stem) or re.search(r"back|jump|leap|strafe|side|around", stem, re.I):
        return None
    for role in ("turn_left", "turn_right", "run", "walk", "idle"):
        if _PATTERNS[role].search(stem):
            return role
    return None


class Locomotion:
    """skeleton, clips (role -> SampledClip), sources (role -> file or 'procedural'), scale
    (skeleton size / 1.75 m, size as :func:`loci_ecs.contacts.skeleton_size`: ~1 for metres, ~100 for cm)."""

    def __init__(self, skeleton, clips, sources, scale):
        self.skeleton = skeleton
        self.clips = clips
        self.sources = sources
        self.scale = scale


def locomotion(clips_dir: str | Path | None = None) -> Locomotion:
    if clips_dir is None:
        from loci_ecs.procedural import humanoid, locomotion_clips

        skel = humanoid()
        return Locomotion(skel, dict(locomotion_clips(skel)), {r: "procedural" for r in ROLES}, 1.0)
    from loci_ecs.contacts import skeleton_size
    from loci_ecs.io import BvhError, load_bvh

    folder = Path(clips_dir)
    if not folder.exists():
        raise FileNotFoundError(f"The clips folder {folder} does not exist.")
    if not folder.is_dir():
        raise FileNotFoundError(f"--clips expects a folder of .bvh files; {folder} is a file.")
    files = sorted(p for p in folder.rglob("*") if p.suffix.lower() == ".bvh")
    if not files:
        raise FileNotFoundError(f"No .bvh files under {folder}.")
    loaded = []
    for path in files:
        role = role_of(path.name)
        if role is None:
            continue
        try:
            loaded.append((role, path, load_bvh(path, scale="auto")))
        except BvhError as err:
            print(f"skipping {path}: {err}")
    if not loaded:
        raise FileNotFoundError(f"No idle/walk/run/turn BVH files (by name) under {folder}.")
    topo = Counter((m.skeleton.names, tuple(m.skeleton.parents)) for _, _, m in loaded).most_common(1)[0][0]
    chosen = [(r, p, m) for r, p, m in loaded if (m.skeleton.names, tuple(m.skeleton.parents)) == topo]
    skeleton = chosen[0][2].skeleton
    clips, sources, files = {}, {}, {}
    other_skeletons = len(loaded) - len(chosen)
    for role in ROLES:
        candidates = [(p, m) for r, p, m in chosen if r == role]
        if not candidates:
            continue
        path, mocap = candidates[0]
        clips[role] = mocap.clip
        why = f"its name says {role.replace('_', ' ')}"
        if len(candidates) > 1:
            why += f"; first in name order of {len(candidates)} candidates"
        files[role] = path.name
        sources[role] = f"{path.name} ({why})"
    missing = [r for r in ("idle", "walk") if r not in clips]
    if missing:
        found = ", ".join(f"{r}: {s}" for r, s in sources.items()) or "none"
        raise FileNotFoundError(
            f"{folder} has no {' or '.join(missing)} clip of the main skeleton (file names with "
            f"{' / '.join(_PATTERNS[m].pattern for m in missing)}); found {found}"
            + (f"; {other_skeletons} file(s) of other skeletons ignored" if other_skeletons else "")
            + ". The crowd will not stand still with a walk or walk with an idle.")
    for role in ROLES:  # idle and walk are there: a missing run or turn is stood in for by the walk
        if role not in clips:
            clips[role] = clips["walk"]
            sources[role] = f"{files['walk']} (no {role.replace('_', ' ')} clip: the walk stands in)"
    if other_skeletons:
        print(f"clips: {other_skeletons} file(s) with another skeleton ignored (the most common skeleton is used)")
    return Locomotion(skeleton, clips, sources, skeleton_size(skeleton) / 1.75)
