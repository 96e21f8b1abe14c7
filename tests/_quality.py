"""Motion-quality measurements from the public API (not collected: no test_ prefix).

Definitions (issue 11), all at human scale (numbers scaled to a 1.7 m figure):

* Record world joint positions (``sim.pose(e).model_positions``) with root motion on, at 60 Hz.
* A foot joint (ankle, toe, ... of :func:`loci_ecs.contacts.find_feet`) is *in contact* on a frame
  when its height is within 1.2% of the standing height of its own lowest height in the
  recording, and its ground-plane speed (backward difference) is under 0.5 m/s (scaled).
  A foot is in contact when any of its joints is.
* *Skate*: the ground-plane travel of a contacting joint over the frame, mm at 1.7 m.
* *Below floor*: how far a joint goes under ``floor`` (per joint: its lowest height in reference
  recordings, e.g. each leaf played alone), mm at 1.7 m.
* *Vertical pop*: per-frame vertical change of any joint, compared with the clip's own largest
  per-frame joint change.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from loci_ecs.contacts import find_feet, skeleton_size

HUMAN = 1.7
CONTACT_HEIGHT = 0.012  # of the standing height
CONTACT_SPEED = 0.5  # m/s at 1.7 m


@dataclass
class Recording:
    pos: np.ndarray  # (F, B, 3) world joint positions
    dt: float
    height: float  # standing height of the skeleton
    feet: list
    events: dict = field(default_factory=dict)  # foot bone -> (F,) bool "down" state from events


def record(sim, entity, skeleton, seconds=10.0, dt=1.0 / 60.0, events=True) -> Recording:
    """Step ``sim`` and keep the world joint positions of ``entity`` every frame."""
    feet = find_feet(skeleton)
    n = int(round(seconds / dt))
    pos = np.empty((n, skeleton.n_bones, 3))
    down = {f.bone: np.zeros(n, bool) for f in feet}
    state = {f.bone: False for f in feet}
    name_of = {f.bone: f.bone for f in feet}

    def on(kind):
        def handler(batch):
            for ev in batch.for_entity(entity):
                if ev.bone in name_of:
                    state[ev.bone] = kind == "foot_down"
        return handler

    handlers = [(k, on(k)) for k in ("foot_down", "foot_up")]
    if events:
        for k, h in handlers:
            sim.on_event(k, h)
    for i in range(n):
        sim.step(dt)
        pos[i] = sim.pose(entity).model_positions
        for b in state:
            down[b][i] = state[b]
    if events:
        for k, h in handlers:
            sim.off_event(k, h)
    return Recording(pos, dt, skeleton_size(skeleton), feet, down)


def contacts(rec: Recording, lowest: np.ndarray | None = None):
    """(joint contact (F, J) bool, foot contact {bone: (F,) bool}, joints (J,), skate (F, J) mm)."""
    joints = np.array([j for f in rec.feet for j in f.joints])
    y = rec.pos[:, joints, 1]
    low = y.min(axis=0) if lowest is None else lowest
    scale = HUMAN / rec.height
    xz = rec.pos[:, joints][:, :, [0, 2]]
    step = np.zeros(y.shape)
    step[1:] = np.linalg.norm(np.diff(xz, axis=0), axis=-1)
    speed = step / rec.dt * scale
    on = (y - low <= CONTACT_HEIGHT * rec.height) & (speed < CONTACT_SPEED)
    on[0] = False
    foot = {}
    k = 0
    for f in rec.feet:
        foot[f.bone] = on[:, k:k + len(f.joints)].any(axis=1)
        k += len(f.joints)
    return on, foot, joints, step * scale * 1000.0


def skate_stats(rec: Recording):
    """(mean skate mm, p95 skate mm, contact fraction of foot-frames)."""
    on, foot, _, skate = contacts(rec)
    s = skate[on]
    frac = float(np.mean([v.mean() for v in foot.values()]))
    return (float(s.mean()) if s.size else 0.0, float(np.percentile(s, 95)) if s.size else 0.0, frac)


def below_floor_mm(rec: Recording, floor: np.ndarray) -> float:
    """Largest depth of any foot joint under ``floor`` (J,), mm at 1.7 m (<= 0: never below)."""
    joints = np.array([j for f in rec.feet for j in f.joints])
    return float((floor[None] - rec.pos[:, joints, 1]).max() * HUMAN / rec.height * 1000.0)


def foot_floor(rec: Recording) -> np.ndarray:
    joints = np.array([j for f in rec.feet for j in f.joints])
    return rec.pos[:, joints, 1].min(axis=0)


def event_agreement(rec: Recording) -> float:
    """Fraction of foot-frames where the event state ("down" between foot_down and foot_up)
    equals the measured contact (first second skipped: no event has set the state yet)."""
    _, foot, _, _ = contacts(rec)
    skip = int(round(1.0 / rec.dt))
    return float(np.mean([np.mean(rec.events[b][skip:] == foot[b][skip:]) for b in foot]))


def vertical_pops(rec: Recording) -> np.ndarray:
    """Largest per-frame vertical change over all joints, per frame (F - 1,), metres."""
    return np.abs(np.diff(rec.pos[:, :, 1], axis=0)).max(axis=1)
