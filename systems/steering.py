"""Crowd steering as systems: ORCA chooses velocities, locomotion follows them, reconciliation closes the gap.

Built on the public extension contract only (``sim.add_field``, ``sim.add_system``,
``sim.params(bank)``, ``bank.field(name)``), as a user would build it:

    from loci_ecs.systems.steering import attach_steering
    steering = attach_steering(sim, obstacles=[wall_polygon])
    sim.spawn_actors(skel, tree, n, positions=p, fields={"steer_goal": goals})
    for _ in range(600):
        sim.step(1 / 60)
    print(steering.corrections.mean_mm, steering.corrections.max_mm)

Per-actor fields (names with the ``prefix``, default ``steer_``; float64 unless said):

    radius ()            body radius, m (the solver adds ``margin`` of personal space)
    pref_speed ()        cruising speed, m/s
    max_speed ()         fastest the solver may choose, m/s
    goal (2,)            goal (x, z), m
    arrival_time ()      s > 0; slows down over the last ``pref_speed * arrival_time`` m
    use_flow () bool     follow the flow field where it is defined
    time_horizon ()      s > 0; how far ahead other agents are avoided
    time_horizon_obst () s > 0; how far ahead obstacles are avoided
    velocity (2,)        the chosen (x, z) velocity, m/s (written every frame)
    lag (2,)             the steering's intended position minus the actual one, m
    correction ()        how far reconciliation moved the actor this frame, m

Three systems, in this order:

- :class:`SteeringSystem` (before "playheads"): gathers every live actor of every bank (crowds
  span banks) — world x, z from ``bank.position``, the current velocity (last frame's choice,
  or ``bank.linear_velocity`` with ``root_velocity=True``) and the fields — into contiguous buffers, runs one
  :class:`~loci_ecs.steering.CrowdSteering` step and writes ``velocity`` back;
- :class:`LocomotionSystem` (before "playheads", after the first): per bank whose tree has the
  gait and turn parameters, :func:`~loci_ecs.steering.locomotion.follow_velocity` turns the
  velocity into the gait blend parameter, the turn weights and a bounded heading turn, so root
  motion walks where the solver says;
- :class:`ReconcileSystem` (after "root_motion"): :func:`~loci_ecs.steering.locomotion.reconcile`
  nudges each actor toward the steering's intended position by at most
  ``max_correction_speed * dt`` and records how far (``corrections``).

Buffers are sized to the live actor count and doubled when it outgrows them; a steady-state frame
allocates nothing that scales with the number of actors. The solver's inputs are checked on the
first frame and whenever the actor count changes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import esper
import numpy as np

from loci_ecs.errors import LociValueError
from loci_ecs.steering import Agents, CrowdSteering, FlowField, Goals, build_obstacles
from loci_ecs.steering.locomotion import (
    ReconcileParams, follow_velocity, locomotion_table, measured_clip_motion, reconcile, sync_rates,
)
from loci_ecs.systems.base import BankSystem
from loci_ecs.threads import parallel_rows

__all__ = ["FIELDS", "Gaits", "CorrectionStats", "Steering", "SteeringSystem", "LocomotionSystem", "ReconcileSystem",
           "attach_steering"]

# field -> (per-actor shape, dtype); defaults come from attach_steering's arguments
FIELDS = {
    "radius": ((), np.float64), "pref_speed": ((), np.float64), "max_speed": ((), np.float64),
    "goal": ((2,), np.float64), "arrival_time": ((), np.float64), "use_flow": ((), np.bool_),
    "time_horizon": ((), np.float64), "time_horizon_obst": ((), np.float64),
    "velocity": ((2,), np.float64), "lag": ((2,), np.float64), "correction": ((), np.float64),
}


@dataclass(frozen=True)
class Gaits:
    """How a crowd tree walks: which parameters and clips the locomotion system drives.

    speed_param : the gait blend parameter (a 1-D blend space over ``gait_clips``).
    gait_clips, gait_levels : its clips, slowest first, and the parameter value of each.
    turn_param : a 3-wide weight parameter (straight, left, right), or None.
    turn_clips : (left, right) clips the turn weights blend in.
    turn_gain, max_turn_rate, max_turn_weight, min_speed : see
        :func:`~loci_ecs.steering.locomotion.locomotion_table`.
    """

    speed_param: str = "speed"
    gait_clips: tuple[str, ...] = ("idle", "walk", "run")
    gait_levels: tuple[float, ...] = (0.0, 1.0, 2.0)
    turn_param: str | None = "turn"
    turn_clips: tuple[str, str] = ("turn_left", "turn_right")
    turn_gain: float = 6.0
    max_turn_rate: float = 5.0
    max_turn_weight: float = 0.8
    min_speed: float = 0.05


class CorrectionStats:
    """Running totals of reconciliation: how far actors were moved beyond their root motion.

    frames : steps seen; actor_frames : sum over steps of live actors; total_m : sum of every
    correction; max_m : the largest single correction; last_mean_m / last_max_m : the last step's.
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.frames = 0
        self.actor_frames = 0
        self.total_m = 0.0
        self.max_m = 0.0
        self.last_mean_m = 0.0
        self.last_max_m = 0.0
        self._frame_sum = 0.0
        self._frame_n = 0
        self._frame_max = 0.0

    def _add(self, total: float, biggest: float, n: int) -> None:
        self._frame_sum += total
        self._frame_n += n
        self._frame_max = max(self._frame_max, biggest)

    def _end_frame(self) -> None:
        self.frames += 1
        self.actor_frames += self._frame_n
        self.total_m += self._frame_sum
        self.max_m = max(self.max_m, self._frame_max)
        self.last_mean_m = self._frame_sum / self._frame_n if self._frame_n else 0.0
        self.last_max_m = self._frame_max
        self._frame_sum = 0.0
        self._frame_n = 0
        self._frame_max = 0.0

    @property
    def mean_mm(self) -> float:
        """Mean correction per actor per frame, mm."""
        return 1e3 * self.total_m / self.actor_frames if self.actor_frames else 0.0

    @property
    def max_mm(self) -> float:
        """Largest correction of any actor in any frame, mm."""
        return 1e3 * self.max_m

    def __repr__(self) -> str:
        return f"CorrectionStats(frames={self.frames}, mean={self.mean_mm:.3f} mm, max={self.max_mm:.3f} mm)"


class _Buffers:
    """The solver's contiguous inputs and outputs for up to ``capacity`` agents."""

    def __init__(self, capacity: int):
        c = int(capacity)
        self.capacity = c
        self.position = np.zeros((c, 2))
        self.velocity = np.zeros((c, 2))
        self.pref_velocity = np.zeros((c, 2))
        self.radius = np.zeros(c)
        self.max_speed = np.zeros(c)
        self.time_horizon = np.ones(c)
        self.time_horizon_obst = np.ones(c)
        self.goal = np.zeros((c, 2))
        self.pref_speed = np.zeros(c)
        self.arrival_time = np.ones(c)
        self.use_flow = np.zeros(c, np.bool_)
        self.out = np.zeros((c, 2))


class SteeringSystem(esper.Processor):
    """One ORCA step over every live actor of ``sim``, all banks together (see the module docstring).

    sim : the Simulation; names : field name -> bank field name (with the prefix);
    obstacles : list of (v, 2) polygons; flow : FlowField or None; k, neighbour_dist : the
    solver's neighbour count and range (m); margin : m added to every radius for the solver only.
    root_velocity : take each agent's current velocity from ``bank.linear_velocity`` (the root
        motion's) instead of the velocity chosen last frame (RVO2's convention, the default: the
        root velocity wiggles with the gait's pelvis twist, and in a circle of 60 the crowd then
        took about 1.4x as long to clear the centre).
    """

    def __init__(self, sim: Any, names: dict[str, str], obstacles: Sequence[np.ndarray] = (),
                 flow: FlowField | None = None, k: int = 10, neighbour_dist: float = 5.0, margin: float = 0.0,
                 root_velocity: bool = False):
        self.sim = sim
        self.names = names
        self.obstacles = build_obstacles(list(obstacles))
        self.polygons = [np.asarray(p, dtype=np.float64) for p in obstacles]
        self.flow = flow
        self.k = int(k)
        self.neighbour_dist = float(neighbour_dist)
        self.margin = float(margin)
        self.root_velocity = bool(root_velocity)
        if not self.margin >= 0.0:
            raise LociValueError(f"Expected `margin` >= 0, got {margin}.")
        self.buffers = _Buffers(0)
        self.solver: CrowdSteering | None = None
        self._checked_n = -1
        self.n = 0

    def _reserve(self, n: int) -> None:
        if n > self.buffers.capacity or self.solver is None:
            cap = max(64, self.buffers.capacity)
            while cap < n:
                cap *= 2
            self.buffers = _Buffers(cap)
            self.solver = CrowdSteering(cap, self.k, self.neighbour_dist, self.obstacles)

    def process(self, dt: float) -> None:
        if not dt > 0.0:
            return
        banks = [bank for bank in self.sim.banks if bank.n]
        n = sum(bank.n for bank in banks)
        self.n = n
        if n == 0:
            return
        self._reserve(n)
        b = self.buffers
        f = self.names
        o = 0
        for bank in banks:
            m = bank.n
            hi = o + m
            np.copyto(b.position[o:hi, 0], bank.position[:m, 0])
            np.copyto(b.position[o:hi, 1], bank.position[:m, 2])
            if self.root_velocity:
                np.copyto(b.velocity[o:hi, 0], bank.linear_velocity[:m, 0], casting="same_kind")
                np.copyto(b.velocity[o:hi, 1], bank.linear_velocity[:m, 2], casting="same_kind")
            else:
                np.copyto(b.velocity[o:hi], bank.field(f["velocity"]))
            np.add(bank.field(f["radius"]), self.margin, out=b.radius[o:hi])
            np.copyto(b.max_speed[o:hi], bank.field(f["max_speed"]))
            np.copyto(b.time_horizon[o:hi], bank.field(f["time_horizon"]))
            np.copyto(b.time_horizon_obst[o:hi], bank.field(f["time_horizon_obst"]))
            np.copyto(b.goal[o:hi], bank.field(f["goal"]))
            np.copyto(b.pref_speed[o:hi], bank.field(f["pref_speed"]))
            np.copyto(b.arrival_time[o:hi], bank.field(f["arrival_time"]))
            np.copyto(b.use_flow[o:hi], bank.field(f["use_flow"]))
            o = hi
        agents = Agents(b.position[:n], b.velocity[:n], b.pref_velocity[:n], b.radius[:n], b.max_speed[:n],
                        b.time_horizon[:n], b.time_horizon_obst[:n])
        goals = Goals(b.goal[:n], b.pref_speed[:n], b.arrival_time[:n], b.use_flow[:n])
        validate = n != self._checked_n
        self.solver.step(agents, goals, float(dt), b.out[:n], flow=self.flow, parallel=parallel_rows(n),
                         validate=validate)
        self._checked_n = n
        o = 0
        for bank in banks:
            hi = o + bank.n
            np.copyto(bank.field(f["velocity"]), b.out[o:hi])
            o = hi


class LocomotionSystem(BankSystem):
    """Per bank: gait blend parameter, turn weights and heading from the chosen velocity.

    Banks whose tree lacks ``gaits.speed_param`` (or the turn parameter) are left alone: their
    actors still take part in avoidance, but nothing turns the velocity into their animation.
    """

    def __init__(self, names: dict[str, str], gaits: Gaits):
        self.names = names
        self.gaits = gaits
        self._tables: dict[int, Any] = {}  # id(bank) -> (bank, table or None)

    def _table(self, bank):
        entry = self._tables.get(id(bank))
        if entry is None or entry[0] is not bank:
            g = self.gaits
            params = self.sim.params(bank)
            ok = g.speed_param in params and (g.turn_param is None or g.turn_param in params)
            table = None
            if ok:
                turns = g.turn_clips if g.turn_param is not None else None
                if turns is not None:
                    left = measured_clip_motion(bank.library, turns[0])[1]
                    right = measured_clip_motion(bank.library, turns[1])[1]
                    if not left > 0.0 > right:  # stand-in "turn" clips that do not turn (a BVH folder
                        turns = None            # with no turns): the heading is turned directly instead
                table = locomotion_table(bank.library, g.gait_clips, g.gait_levels, turns,
                                         turn_gain=g.turn_gain, max_turn_rate=g.max_turn_rate,
                                         max_turn_weight=g.max_turn_weight, min_speed=g.min_speed,
                                         sync_rates=sync_rates(bank.template, g.gait_clips, turns))
            entry = (bank, table)
            self._tables[id(bank)] = entry
        return entry[1]

    def process_bank(self, bank, dt: float) -> None:
        table = self._table(bank)
        if table is None or not dt > 0.0:
            return
        n = bank.n
        params = self.sim.params(bank)
        gait = params[self.gaits.speed_param]
        turn = params[self.gaits.turn_param] if self.gaits.turn_param is not None else _NO_TURN
        follow_velocity(bank.field(self.names["velocity"]), table, float(dt), n, bank.heading[:n], gait, turn)


_NO_TURN = np.zeros((0, 3), np.float32)


class ReconcileSystem(BankSystem):
    """After root motion: nudge actors toward the steering's intended position (bounded), record it.

    gain : 1/s, the fraction of the lag corrected per second; max_correction_speed : m/s, the
    most an actor is moved beyond its root motion; max_lag : m, the most the intended position
    may run ahead or behind before it is dragged along.
    """

    def __init__(self, names: dict[str, str], gain: float = 2.0, max_correction_speed: float = 0.05,
                 max_lag: float = 0.3):
        if not (gain > 0.0 and max_correction_speed >= 0.0 and max_lag >= 0.0):
            raise LociValueError("Expected gain > 0, max_correction_speed >= 0 and max_lag >= 0.")
        self.names = names
        self.params = ReconcileParams(np.array([gain, max_correction_speed, max_lag], dtype=np.float64))
        self.stats = CorrectionStats()

    def process(self, dt: float) -> None:
        if not dt > 0.0:
            return
        super().process(dt)
        self.stats._end_frame()

    def process_bank(self, bank, dt: float) -> None:
        f = self.names
        n = bank.n
        total, biggest = reconcile(bank.field(f["velocity"]), bank.linear_velocity, float(dt), n, self.params,
                                   bank.position, bank.field(f["lag"]), bank.field(f["correction"]))
        self.stats._add(total, biggest, n)


class Steering:
    """What :func:`attach_steering` added: the three systems and the field names.

    names : field -> bank field name (``steering.names["goal"] == "steer_goal"``);
    steering, locomotion, reconcile : the systems; corrections : the reconcile statistics.
    """

    def __init__(self, names, steering, locomotion, reconcile):
        self.names = names
        self.steering = steering
        self.locomotion = locomotion
        self.reconcile = reconcile

    @property
    def corrections(self) -> CorrectionStats:
        return self.reconcile.stats

    def field(self, name: str) -> str:
        """The bank field name of steering field ``name`` (e.g. "goal" -> "steer_goal")."""
        return self.names[name]


def attach_steering(sim: Any, *, obstacles: Sequence[np.ndarray] = (), flow: FlowField | None = None,
                    gaits: Gaits | None = Gaits(), radius: float = 0.3, pref_speed: float = 1.3,
                    max_speed: float = 1.6, arrival_time: float = 0.5, time_horizon: float = 2.0,
                    time_horizon_obst: float = 1.0, k: int = 10, neighbour_dist: float = 5.0,
                    margin: float = 0.05, reconcile_gain: float = 0.5, max_correction_speed: float = 0.05,
                    max_lag: float = 0.15, root_velocity: bool = False, prefix: str = "steer_") -> Steering:
    """Register the steering fields on ``sim`` and add the three systems; returns a :class:`Steering`.

    obstacles : (v, 2) (x, z) polygons (see :func:`~loci_ecs.steering.build_obstacles`);
    flow : a FlowField for actors with ``use_flow``; gaits : the crowd tree's locomotion
    parameters (None: no locomotion system, velocities are only chosen and reconciled);
    radius ... time_horizon_obst : the fields' defaults (actors spawned without a value get them;
    a ``goal`` defaults to the origin, so give goals at spawn); k, neighbour_dist, margin : the
    solver's; root_velocity : see :class:`SteeringSystem`; reconcile_gain, max_correction_speed,
    max_lag : :class:`ReconcileSystem`'s; prefix : put before every field name.
    Call it before spawning, or set the fields of actors already there.
    """
    defaults = {"radius": radius, "pref_speed": pref_speed, "max_speed": max_speed, "goal": (0.0, 0.0),
                "arrival_time": arrival_time, "use_flow": flow is not None, "time_horizon": time_horizon,
                "time_horizon_obst": time_horizon_obst, "velocity": (0.0, 0.0), "lag": (0.0, 0.0), "correction": 0.0}
    for name in ("arrival_time", "time_horizon", "time_horizon_obst"):
        if not float(defaults[name]) > 0.0:
            raise LociValueError(f"Expected `{name}` > 0, got {defaults[name]}.")
    names = {name: prefix + name for name in FIELDS}
    for name, (shape, dtype) in FIELDS.items():
        sim.add_field(names[name], shape, dtype, default=defaults[name])
    steer = sim.add_system(SteeringSystem(sim, names, obstacles, flow, k, neighbour_dist, margin, root_velocity), before="playheads")
    loco = None
    if gaits is not None:
        loco = sim.add_system(LocomotionSystem(names, gaits), before="playheads")
    rec = sim.add_system(ReconcileSystem(names, reconcile_gain, max_correction_speed, max_lag), after="root_motion")
    return Steering(names, steer, loco, rec)
