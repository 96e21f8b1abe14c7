"""Inverse kinematics as an ECS stage: per-actor fields plus one :class:`IKSystem`.

    from loci_ecs.systems.ik import attach_ik
    from loci_ecs.terrain import hills
    ik = attach_ik(sim, hills())                      # before spawning or after: fields reach every bank
    sim.field(e, "look_target")[:] = (0.0, 1.6, 5.0)   # world point
    sim.field(e, "look_weight")[...] = 1.0
    ik.look_at_camera([e])                             # or: follow ik.camera every frame
    sim.step(1 / 60)

Built on the public contract only (systems/simulation.py's module docstring):

- per-actor state and inputs are user fields (``sim.add_field``), so they move with their actor
  on swap-remove and can be set at spawn (``fields={...}``): see :data:`FIELDS` (F feet, R reach
  chains of the rig). Inputs: ``ik_plant_weight``, ``look_target`` / ``look_weight`` /
  ``look_mode`` (0: the ``look_target`` field, 1: the system's ``camera``), ``reach_target`` /
  ``reach_pole`` / ``reach_weight``, ``ik_contact`` (written every frame from the clip markers
  unless ``contacts="field"``, then it is yours). State: ``ik_locked``, ``ik_lock``,
  ``ik_alpha``, ``ik_pivot``, ``ik_drop``, ``ik_lift``, ``ik_prev_ankle``, ``ik_ground_ready``;
- the system is a :class:`~loci_ecs.systems.base.BankSystem` placed ``after="root_motion"``
  (so before ``events`` and ``world_pose``): it moves the actor's base height onto the terrain
  (``bank.position[:, 1]``, :func:`loci_ecs.ik.drive.follow_ground`), computes the contact flags
  (:func:`loci_ecs.ik.drive.leaf_contacts`) and runs :func:`loci_ecs.ik.ik_kernel` on the bank's
  local pose, which the world-pose stage then turns into the solved world pose.

Setting targets: from code (``sim.field`` / ``bank.field`` views, or :meth:`IKSystem.look_at` /
:meth:`IKSystem.reach` for many entities at once), from event handlers (the same calls on
``batch.entity``), and from actor scripts (an ``<ik look-at="camera|x,y,z" weight="..."/>``
element, applied by :meth:`IKSystem.spawn_script`; see loci_ecs/script/ik.py).
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np

from loci_ecs.errors import LociTypeError, LociValueError
from loci_ecs.ik import IKInputs, IKPose, IKRig, IKState, humanoid_rig, solve_ik
from loci_ecs.ik.drive import check_tau, contact_table, follow_ground, leaf_contacts
from loci_ecs.limits import WORLD_LIMIT, check_bounded
from loci_ecs.skeleton import Skeleton
from loci_ecs.terrain import FlatTerrain, Terrain
from loci_ecs.systems.base import BankSystem

__all__ = ["attach_ik", "IKSystem", "FIELDS", "LOOK_FIELD", "LOOK_CAMERA", "show_terrain"]

LOOK_FIELD = 0   # look_mode: aim at the look_target field
LOOK_CAMERA = 1  # look_mode: aim at IKSystem.camera


def FIELDS(n_feet: int, n_reach: int) -> dict[str, tuple[tuple[int, ...], Any, Any]]:
    """name -> (per-actor shape, dtype, default) of the fields :func:`attach_ik` registers."""
    f, r = int(n_feet), int(n_reach)
    fields = {
        "ik_plant_weight": ((), np.float32, 1.0),
        "look_target": ((3,), np.float32, 0.0), "look_weight": ((), np.float32, 0.0),
        "look_mode": ((), np.int8, LOOK_FIELD),
        "ik_ground_ready": ((), np.bool_, False), "ik_drop": ((), np.float32, 0.0),
    }
    if f:
        fields.update({"ik_contact": ((f,), np.bool_, False), "ik_locked": ((f,), np.uint8, 0),
                       "ik_lock": ((f, 3), np.float64, 0.0), "ik_alpha": ((f,), np.float32, 0.0),
                       "ik_pivot": ((f,), np.int32, 0), "ik_lift": ((f,), np.float32, 0.0),
                       "ik_prev_ankle": ((f, 3), np.float32, 0.0)})
    if r:
        fields.update({"reach_target": ((r, 3), np.float32, 0.0), "reach_pole": ((r, 3), np.float32, 0.0),
                       "reach_weight": ((r,), np.float32, 0.0)})
    return fields


class IKSystem(BankSystem):
    """Ground following, contact flags and the IK solve, one batched call each per bank.

    terrain : the :class:`~loci_ecs.terrain.Terrain` actors stand on.
    rig_for : skeleton -> :class:`~loci_ecs.ik.IKRig` (built once per skeleton; every rig must
        have the feet and reach chains the fields were sized for).
    feet : the foot bone names whose markers give the contact flags (rig leg order).
    contacts : "markers" (from the clips every frame) or "field" (``ik_contact`` is set by you).
    ground_time : time constant (s) of the base height's filter (0: no smoothing); ``follow_ground``
        False leaves ``position[:, 1]`` alone.
    solve : False skips the IK kernel (ground following and contacts still run): the no-IK view.
    camera : (3,) f32 world point that actors with ``look_mode == 1`` look at (set it per frame).
    """

    def __init__(self, terrain: Terrain, rig_for: Callable[[Skeleton], IKRig], n_feet: int, n_reach: int,
                 feet: Sequence[str], contacts: str, ground_time: float, follow: bool):
        self.terrain = terrain
        self.rig_for = rig_for
        self.n_feet = n_feet
        self.n_reach = n_reach
        self.feet = tuple(feet)
        self.contacts = contacts
        self.ground_time = check_tau(ground_time)
        self.follow_ground = bool(follow)
        self.solve = True
        self.camera = np.zeros(3, np.float32)
        self._rigs: dict[int, tuple[Skeleton, IKRig]] = {}
        self._tables: dict[int, tuple[Any, Any, np.ndarray]] = {}  # id(bank) -> (library, table, leaf_skip)

    # -- per-bank tables, built once ---------------------------------------------------------
    def rig(self, skeleton: Skeleton) -> IKRig:
        """The rig used for ``skeleton`` (built on first use)."""
        entry = self._rigs.get(id(skeleton))
        if entry is None:
            rig = self.rig_for(skeleton)
            if not isinstance(rig, IKRig):
                raise LociTypeError(f"rig_for must return a loci_ecs.ik.IKRig, got {type(rig).__name__}.")
            if rig.n_feet != self.n_feet or rig.chains.shape[0] - rig.n_feet != self.n_reach:
                raise LociValueError(f"The rig for this skeleton has {rig.n_feet} legs and "
                                     f"{rig.chains.shape[0] - rig.n_feet} reach chains; the IK fields were sized for "
                                     f"{self.n_feet} and {self.n_reach}.")
            entry = (skeleton, rig)
            self._rigs[id(skeleton)] = entry
        return entry[1]

    def _table(self, bank: Any):
        entry = self._tables.get(id(bank))
        if entry is None or entry[0] is not bank.library:
            skip = np.ascontiguousarray(bank.template.leaf_is_delta, dtype=np.bool_)
            entry = (bank.library, contact_table(bank.library, self.feet), skip)
            self._tables[id(bank)] = entry
        return entry[1], entry[2]

    # -- the stage -------------------------------------------------------------------------------
    def process_bank(self, bank: Any, dt: float) -> None:
        n = bank.n
        table = self.terrain.table
        if self.follow_ground:
            follow_ground(table, bank.position, bank.linear_velocity, bank.field("ik_ground_ready"), float(dt),
                          self.ground_time, n)
        if self.n_feet and self.contacts == "markers" and bank.pose_source is None:
            ct, skip = self._table(bank)
            t = bank.template
            s = bank.state
            leaf_contacts(ct, t.leaf_clip, t.leaf_loop, skip, s.time, s.weight, n, bank.fields["ik_contact"])
        if not self.solve:
            return
        mode = bank.field("look_mode")
        if mode.any():
            bank.field("look_target")[mode == LOOK_CAMERA] = self.camera
        np.copyto(bank.world_pos32[:n], bank.position[:n], casting="same_kind")
        np.copyto(bank.world_yaw32[:n], bank.heading[:n], casting="same_kind")
        rig = self.rig(bank.skeleton)
        pose = IKPose(bank.local_rotations[:n], bank.root_positions[:n], bank.world_pos32[:n], bank.world_yaw32[:n])
        f = bank.field
        nf, nr = self.n_feet, self.n_reach
        empty_f = np.zeros((n, 0), np.float32)
        inputs = IKInputs(
            contact=f("ik_contact") if nf else np.zeros((n, 0), np.bool_), plant_weight=f("ik_plant_weight"),
            look_target=f("look_target"), look_weight=f("look_weight"),
            reach_target=f("reach_target") if nr else np.zeros((n, 0, 3), np.float32),
            reach_pole=f("reach_pole") if nr else np.zeros((n, 0, 3), np.float32),
            reach_weight=f("reach_weight") if nr else empty_f)
        state = IKState(
            locked=f("ik_locked") if nf else np.zeros((n, 0), np.uint8),
            lock=f("ik_lock") if nf else np.zeros((n, 0, 3)),
            alpha=f("ik_alpha") if nf else empty_f,
            pivot=f("ik_pivot") if nf else np.zeros((n, 0), np.int32), drop=f("ik_drop"),
            lift=f("ik_lift") if nf else empty_f, prev=f("ik_prev_ankle") if nf else np.zeros((n, 0, 3), np.float32))
        solve_ik(rig, table, pose, inputs, state, float(dt))

    # -- setting targets ---------------------------------------------------------------------------
    def _rows(self, entities: Any):
        """(bank, rows) groups of ``entities`` (one small loop over banks, not actors)."""
        ids = np.asarray(entities, dtype=np.int64).reshape(-1)
        out = []
        for bank in self.sim.banks:
            live = bank.entity[: bank.n]
            sel = np.flatnonzero(np.isin(live, ids))
            if sel.size:
                out.append((bank, sel))
        return out

    def look_at(self, entities: Any, target: Any, weight: float = 1.0) -> None:
        """Aim ``entities`` at world point ``target`` ((3,), or (len(entities), 3) in entity
        order is not supported: use the fields for per-actor targets) with ``weight`` in [0, 1]."""
        tgt = check_bounded("look-at target", np.asarray(target, dtype=np.float64).reshape(3), WORLD_LIMIT)
        w = _weight(weight)
        for bank, rows in self._rows(entities):
            bank.field("look_target")[rows] = tgt
            bank.field("look_weight")[rows] = w
            bank.field("look_mode")[rows] = LOOK_FIELD

    def look_at_camera(self, entities: Any, weight: float = 1.0) -> None:
        """Make ``entities`` follow :attr:`camera` with ``weight``."""
        w = _weight(weight)
        for bank, rows in self._rows(entities):
            bank.field("look_weight")[rows] = w
            bank.field("look_mode")[rows] = LOOK_CAMERA

    def reach(self, entities: Any, chain: int, target: Any, weight: float = 1.0, pole: Any = (0.0, 0.0, 0.0)) -> None:
        """Reach chain ``chain`` (0-based among the rig's reach chains) of ``entities`` for world
        point ``target`` with ``weight``; ``pole`` a world direction for the bend (zero: keep the
        animated bend plane)."""
        if not 0 <= int(chain) < self.n_reach:
            raise LociValueError(f"Expected a reach chain in [0, {self.n_reach}), got {chain!r}.")
        tgt = check_bounded("reach target", np.asarray(target, dtype=np.float64).reshape(3), WORLD_LIMIT)
        pl = check_bounded("reach pole", np.asarray(pole, dtype=np.float64).reshape(3), WORLD_LIMIT)
        w = _weight(weight)
        for bank, rows in self._rows(entities):
            bank.field("reach_target")[rows, int(chain)] = tgt
            bank.field("reach_pole")[rows, int(chain)] = pl
            bank.field("reach_weight")[rows, int(chain)] = w

    def spawn_script(self, script: Any, **kwargs: Any) -> int:
        """``sim.spawn_script(script, **kwargs)``, then the script's ``<ik>`` settings
        (``script.ik``, a :class:`loci_ecs.script.ik.IKSettings` or None) applied to the actor."""
        entity = self.sim.spawn_script(script, **kwargs)
        settings = getattr(script, "ik", None)
        if settings is not None:
            self.apply(entity, settings)
        return entity

    def apply(self, entity: int, settings: Any) -> None:
        """Apply :class:`loci_ecs.script.ik.IKSettings` (from an ``<ik>`` element) to ``entity``."""
        if settings.look_at == "camera":
            self.look_at_camera([entity], settings.weight)
        elif settings.look_at is not None:
            self.look_at([entity], settings.look_at, settings.weight)
        if settings.plant is not None:
            self.sim.set_field(entity, "ik_plant_weight", settings.plant)


def _weight(weight: Any) -> float:
    w = float(weight)
    if not (0.0 <= w <= 1.0):
        raise LociValueError(f"Expected an IK weight within [0, 1], got {weight!r}.")
    return w


def attach_ik(sim: Any, terrain: Terrain | None = None, rig_for: Callable[[Skeleton], IKRig] = humanoid_rig, *,
              n_feet: int = 2, n_reach: int = 2, feet: Sequence[str] = ("LeftFoot", "RightFoot"),
              contacts: str = "markers", ground_time: float = 0.1, follow_ground: bool = True) -> IKSystem:
    """Register the IK fields on ``sim`` and add an :class:`IKSystem` after ``root_motion``; returns it.

    terrain : the ground (default flat at 0); rig_for : skeleton -> rig (default
    :func:`loci_ecs.ik.humanoid_rig`, for the procedural humanoid and skeletons with its bone
    names); n_feet / n_reach : legs and reach chains of every rig; other arguments as
    :class:`IKSystem`.
    """
    terrain = FlatTerrain() if terrain is None else terrain
    if not isinstance(terrain, Terrain):
        raise LociTypeError(f"Expected a loci_ecs.terrain.Terrain, got {type(terrain).__name__}.")
    if contacts not in ("markers", "field"):
        raise LociValueError(f"Expected contacts='markers' or 'field', got {contacts!r}.")
    if len(feet) != n_feet:
        raise LociValueError(f"Expected {n_feet} foot bone names, got {list(feet)}.")
    for name, (shape, dtype, default) in FIELDS(n_feet, n_reach).items():
        sim.add_field(name, shape, dtype, default)
    system = IKSystem(terrain, rig_for, n_feet, n_reach, feet, contacts, ground_time, follow_ground)
    return sim.add_system(system, after="root_motion")


def show_terrain(renderer: Any, terrain: Any, **kwargs: Any) -> Any:
    """Draw ``terrain`` in ``renderer`` instead of the flat floor (no reflection):
    :func:`loci_ecs.render.terrain.set_terrain` (demos reach the render package through systems)."""
    from loci_ecs.render.terrain import set_terrain

    return set_terrain(renderer, terrain, **kwargs)
