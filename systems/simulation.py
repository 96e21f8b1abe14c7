"""Simulation: the front door. Spawn actors, set parameters, step, subscribe to anim events.

    import loci_ecs as loci
    sim = loci.Simulation()
    a = sim.spawn_actor(skeleton, tree, position=(0, 0), heading=0.0, params={"speed": 1.0}, clips=clips)
    sim.on_event("foot_down", lambda batch: print(len(batch), "steps"))
    sim.step(1 / 60)

Each simulation owns a named esper world (so two simulations never collide) holding one entity
per actor with the components Actor, Pose, Velocity, AnimTree and Transform. Numbers live in
actor banks (components/bank.py), one bank per anim-tree template; the processors of
systems/pipeline.py run over the banks in the declared order.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from contextlib import contextmanager
from typing import Any, Callable, Iterator, Mapping

import esper
import numpy as np

from loci_ecs.components import Actor, ActorBank, AnimTree, Pose, Transform, Velocity
from loci_ecs.activity import ACTIVITY_CLOCK, ACTIVITY_FADE, ACTIVITY_FROM, ACTIVITY_TO, ACTIVITY_WEIGHTS, activity_tree
from loci_ecs.animtree import Tree, compile_tree
from loci_ecs.events import DEFAULT_WEIGHT_THRESHOLD
from loci_ecs.contacts import detect_foot_contacts
from loci_ecs.motion import ClipLibrary, SampledClip
from loci_ecs.skeleton import Skeleton
from loci_ecs.systems.activity import ActivitySet
from loci_ecs.systems.pipeline import PIPELINE, RENDER_PRIORITY, priority_of

__all__ = ["Simulation"]

_world_ids = itertools.count(1)
_COMPONENTS = (Actor, Pose, Velocity, AnimTree, Transform)
_DEFAULT_TINTS = np.array([[0.85, 0.55, 0.35], [0.35, 0.6, 0.85], [0.5, 0.8, 0.45], [0.85, 0.75, 0.35],
                           [0.7, 0.45, 0.8], [0.4, 0.75, 0.75]], dtype=np.float32)


def _with_footsteps(skeleton: Skeleton, clip: Any) -> Any:
    if not isinstance(clip, SampledClip) or clip.markers or clip.n_frames < 3:
        return clip
    markers = detect_foot_contacts(skeleton, clip)
    return dataclasses.replace(clip, markers=markers) if markers else clip


class Simulation:
    """A world of animated actors. See the module docstring for a tour.

    event_weight_threshold : float
        A leaf's markers fire only while its blend weight is at least this (default 0.25).
    """

    def __init__(self, name: str | None = None, *, event_weight_threshold: float = DEFAULT_WEIGHT_THRESHOLD):
        self.world = name or f"loci-sim-{next(_world_ids)}"
        if self.world in esper.list_worlds() and name is not None:
            raise ValueError(f"An esper world named {name!r} already exists; pick another simulation name.")
        self.event_weight_threshold = float(event_weight_threshold)
        self.banks: list[ActorBank] = []
        self._bank_of_template: dict[int, ActorBank] = {}
        # id(skeleton) -> (skeleton kept alive, its latest library, the clip objects it was packed from)
        self._libraries: dict[int, tuple[Skeleton, ClipLibrary, dict[str, Any]]] = {}
        self._templates: dict[tuple[int, int], Any] = {}
        self._handlers: list[tuple[str, Callable]] = []  # strong refs: esper keeps weak ones
        self._scripts: dict[int, tuple[Any, Tree, tuple[str, ...]]] = {}
        self._tint_counter = itertools.count()
        self.time = 0.0
        self.frame = 0
        with self._world():
            for stage in PIPELINE:
                esper.add_processor(stage(self), priority=priority_of(stage))

    # -- world plumbing ---------------------------------------------------------------------
    @contextmanager
    def _world(self) -> Iterator[None]:
        previous = esper.current_world
        esper.switch_world(self.world)
        try:
            yield
        finally:
            esper.switch_world(previous)

    def close(self) -> None:
        """Delete this simulation's esper world."""
        if self.world in esper.list_worlds():
            if esper.current_world == self.world:
                esper.switch_world("default")
            esper.delete_world(self.world)

    def add_system(self, processor: esper.Processor, priority: int = RENDER_PRIORITY) -> None:
        """Attach an extra processor (e.g. the RenderSystem); by default it runs after PoseSystem."""
        with self._world():
            esper.add_processor(processor, priority=priority)

    def get_system(self, kind: type):
        with self._world():
            return esper.get_processor(kind)

    # -- content ------------------------------------------------------------------------------
    def add_clips(self, skeleton: Skeleton, clips: Mapping[str, Any], *, root_motion: bool = True,
                  detect_footsteps: bool = True) -> ClipLibrary:
        """Register the clips that trees for ``skeleton`` may name; returns the packed library.

        detect_footsteps : sampled clips that carry no markers at all (typical BVH takes) get
            ``foot_down`` / ``foot_up`` markers from :func:`loci_ecs.contacts.detect_foot_contacts`
            (on a copy; the caller's clip is not changed), so footstep events need no authoring.
        """
        clips_in = clips
        if detect_footsteps:
            clips = {name: _with_footsteps(skeleton, clip) for name, clip in clips.items()}
        lib = ClipLibrary(skeleton, clips, root_motion=root_motion)
        self._libraries[id(skeleton)] = (skeleton, lib, dict(clips_in))
        return lib

    def template(self, skeleton: Skeleton, tree: Any, clips: Mapping[str, Any] | None = None):
        """The shared compiled template for ``tree`` (compiled once, reused by every actor)."""
        if not isinstance(tree, Tree):
            return tree  # already a compiled template
        entry = self._libraries.get(id(skeleton))
        if clips is not None:
            # reuse the packed library only when it was built from these very clip objects (a
            # reloaded script brings new ones under the same names)
            if entry is None or any(entry[2].get(name) is not clip for name, clip in clips.items()):
                entry = (skeleton, self.add_clips(skeleton, clips), None)
        elif entry is None:
            raise ValueError("No clips registered for this skeleton: pass clips=... or call sim.add_clips first.")
        lib = entry[1]
        key = (id(tree), id(lib))
        if key not in self._templates:
            self._templates[key] = (compile_tree(tree, lib), tree)  # keep tree alive so ids stay unique
        return self._templates[key][0]

    # -- actors --------------------------------------------------------------------------------
    def spawn_actor(self, skeleton: Skeleton, tree: Any, *, position=(0.0, 0.0, 0.0), heading: float = 0.0,
                    params: Mapping[str, Any] | None = None, tint=None, clips: Mapping[str, Any] | None = None) -> int:
        """Create an actor and return its entity id.

        skeleton : Skeleton the tree's clips belong to.
        tree : a :class:`~loci_ecs.animtree.Tree` spec (compiled once per simulation) or a compiled template.
        position : (x, z) or (x, y, z) world position; heading : radians about +Y.
        params : initial parameter values (others take the tree's defaults).
        tint : RGB in [0, 1] for the renderer (default: from a small palette).
        """
        pos = np.asarray(position, dtype=np.float64).reshape(1, -1)
        tints = None if tint is None else np.asarray(tint, dtype=np.float64).reshape(1, -1)
        ids = self.spawn_actors(skeleton, tree, 1, positions=pos, headings=[heading], tints=tints, clips=clips,
                                params={name: [value] for name, value in (params or {}).items()})
        return int(ids[0])

    def spawn_actors(self, skeleton: Skeleton, tree: Any, count: int, *, positions=None, headings=None,
                     params: Mapping[str, Any] | None = None, tints=None,
                     clips: Mapping[str, Any] | None = None) -> np.ndarray:
        """Create ``count`` actors sharing one tree in one batch; returns their entity ids, shape (count,).

        positions : (count, 2) x/z or (count, 3), default the origin; headings : (count,) radians;
        params : name -> (count,) or (count, width) values, or one value for all; tints : (count, 3).
        Nothing is created when any input is invalid.
        """
        count = int(count)
        if count < 1:
            raise ValueError(f"Expected count >= 1, got {count}.")
        template = self.template(skeleton, tree, clips)
        if template.library.skeleton is not skeleton and not template.library.skeleton.same_topology(skeleton):
            raise ValueError("The tree's clips belong to a different skeleton.")
        pos = np.zeros((count, 3)) if positions is None else np.asarray(positions, dtype=np.float64)
        if pos.ndim == 2 and pos.shape == (count, 2):
            pos = np.stack([pos[:, 0], np.zeros(count), pos[:, 1]], axis=1)
        if pos.shape != (count, 3) or not np.all(np.isfinite(pos)):
            raise ValueError(f"Expected finite positions of shape ({count}, 2) or ({count}, 3), got "
                             f"{np.shape(positions)}{'' if np.all(np.isfinite(pos)) else ' with non-finite values'}.")
        head = np.zeros(count) if headings is None else np.asarray(headings, dtype=np.float64).reshape(-1)
        if head.shape != (count,) or not np.all(np.isfinite(head)):
            raise ValueError(f"Expected {count} finite headings, got {np.shape(headings)}.")
        if tints is None:
            first = next(self._tint_counter)
            tint = _DEFAULT_TINTS[(first + np.arange(count)) % len(_DEFAULT_TINTS)]
            for _ in range(count - 1):
                next(self._tint_counter)
        else:
            tint = np.asarray(tints, dtype=np.float64)
            if tint.shape != (count, 3):
                raise ValueError(f"Expected tints of shape ({count}, 3), got {tint.shape}.")
        bank = self._bank_of_template.get(id(template))
        if bank is None:
            bank = ActorBank(template)
            self._bank_of_template[id(template)] = bank
            self.banks.append(bank)
        rows = bank.add_many(np.full(count, -1), pos, head, tint, dict(params or {}))
        ids = np.empty(count, dtype=np.int64)
        with self._world():
            for j, row in enumerate(rows):
                e = esper.create_entity(*(kind(bank, row) for kind in _COMPONENTS))
                row.entity = e
                ids[j] = e
        bank.entity[rows[0].index:rows[-1].index + 1] = ids
        return ids

    def spawn_script(self, script: Any, *, activity: str | None = None, position=(0.0, 0.0, 0.0),
                     heading: float = 0.0, params: Mapping[str, Any] | None = None, tint=None) -> int:
        """Spawn an actor from a loaded XML script (:func:`loci_ecs.script.load_script`).

        All its activities are compiled into one template (shared by every actor of the script);
        ``activity`` picks the starting one (default: the script's default).
        """
        entry = self._scripts.get(id(script))
        if entry is None:
            tree, names = activity_tree(script.activities, script.default_activity)
            entry = (script, tree, names)
            self._scripts[id(script)] = entry
        _, tree, names = entry
        entity = self.spawn_actor(script.skeleton, tree, position=position, heading=heading, params=params,
                                  tint=tint, clips=script.clips)
        bank = self.actor(entity).bank
        if bank.activities is None:
            bank.activities = ActivitySet.for_template(bank.template, names, script.fade_ms)
        if activity is not None:
            self.set_activity(entity, activity, fade_ms=0.0)
        return entity

    def set_activity(self, entity: int, name: str, fade_ms: float | None = None, restart: bool = True) -> None:
        """Crossfade an actor spawned from a script into activity ``name`` over ``fade_ms``
        (default: the script's fade for that activity). With ``restart`` (default) a different
        activity starts from its beginning (its clips at their start offsets, its sequences at the
        first stage) while the old one fades out where it is; no events fire for that jump."""
        actor = self.actor(entity)
        bank = actor.bank
        acts = bank.activities
        names = acts.names if acts is not None else ()
        if name not in names:
            raise KeyError(f"Unknown activity {name!r}; this actor has {list(names)}.")
        fade_ms = float(acts.fade_ms.get(name, 0.0) if fade_ms is None else fade_ms)
        if not (math.isfinite(fade_ms) and fade_ms >= 0.0):
            raise ValueError(f"Expected fade_ms >= 0, got {fade_ms!r}.")
        if acts.cols is None:  # a one-activity script: nothing to switch
            return
        row = actor.index
        t = bank.template
        if restart and self.activity(entity) != name:
            leaves, seqs = acts.leaves[names.index(name)]
            bank.state.restart_leaves(row, leaves, seqs)
        current = bank.state.params[row, t.param_slice(ACTIVITY_WEIGHTS)].copy()
        target = np.array([1.0 if n == name else 0.0 for n in names], dtype=np.float32)
        bank.set_param(row, ACTIVITY_FROM, current)
        bank.set_param(row, ACTIVITY_TO, target)
        bank.set_param(row, ACTIVITY_CLOCK, 0.0)
        bank.set_param(row, ACTIVITY_FADE, fade_ms / 1000.0)

    def activity(self, entity: int) -> str | None:
        """The activity an actor is in or fading into (None when not spawned from a script)."""
        actor = self.actor(entity)
        acts = actor.bank.activities
        if acts is None:
            return None
        if acts.cols is None:
            return acts.names[0]
        target = actor.bank.state.params[actor.index, actor.bank.template.param_slice(ACTIVITY_TO)]
        return acts.names[int(np.argmax(target))]

    def seek(self, entity: int, time: float, clip: str | None = None) -> None:
        """Move the playheads of an actor's free leaves (those not inside a sequence) to ``time``.

        clip : only leaves playing this clip (default: every free leaf). A seek is a jump, not a
        crossing: ``prev_time`` moves too, so no marker fires for it (and none at ``time`` itself
        until the playhead moves past it again)."""
        actor = self.actor(entity)
        bank = actor.bank
        t = bank.template
        lib = bank.library
        leaves = np.arange(t.n_leaves)
        if clip is not None:
            leaves = leaves[np.asarray(t.leaf_clip) == lib.clip_id(clip)]
        free = np.asarray(t.node_encl_seq)[np.asarray(t.leaf_node)] < 0  # sequence leaves follow their clock
        leaves = leaves[free[leaves]]
        if not math.isfinite(float(time)):
            raise ValueError(f"Expected a finite time, got {time!r}.")
        row = actor.index
        bank.state.time[row, leaves] = float(time)
        bank.state.prev_time[row, leaves] = float(time)

    def despawn(self, entity: int) -> None:
        """Remove an actor now (safe at any time, including inside an event handler)."""
        with self._world():
            actor = esper.try_component(entity, Actor)
            if actor is None:
                raise KeyError(f"No live actor with entity id {entity}.")
            actor.bank.remove(actor.row)
            esper.delete_entity(entity, immediate=True)

    def exists(self, entity: int) -> bool:
        with self._world():
            return esper.entity_exists(entity) and esper.has_component(entity, Actor)

    def _component(self, entity: int, kind: type):
        with self._world():
            c = esper.try_component(entity, kind)
        if c is None:
            raise KeyError(f"No live actor with entity id {entity}.")
        return c

    def actor(self, entity: int) -> Actor:
        return self._component(entity, Actor)

    def pose(self, entity: int) -> Pose:
        return self._component(entity, Pose)

    def transform(self, entity: int) -> Transform:
        return self._component(entity, Transform)

    def velocity(self, entity: int) -> Velocity:
        return self._component(entity, Velocity)

    def anim(self, entity: int) -> AnimTree:
        return self._component(entity, AnimTree)

    def set_param(self, entity: int, name: str, value: Any) -> None:
        """Set a per-actor anim-tree parameter (a float, or a vector for n-ary blend weights)."""
        self.anim(entity).set_param(name, value)

    @property
    def n_actors(self) -> int:
        return sum(b.n for b in self.banks)

    def entities(self) -> list[int]:
        return [int(e) for b in self.banks for e in b.entity[: b.n]]

    # -- events ------------------------------------------------------------------------------
    def on_event(self, name: str, callback: Callable[[Any], None] | None = None):
        """Call ``callback(batch)`` with an :class:`~systems.events.EventBatch` whenever markers named
        ``name`` fire ("anim_event" receives every batch). Returns the callback; without one it
        returns a decorator: ``@sim.on_event("foot_down")``."""
        if callback is None:
            return lambda fn: self.on_event(name, fn)
        if not callable(callback):
            raise TypeError(f"Expected a callable event handler, got {type(callback).__name__}.")
        self._handlers.append((name, callback))
        with self._world():
            esper.set_handler(name, callback)
        return callback

    def off_event(self, name: str, callback: Callable[[Any], None]) -> None:
        with self._world():
            esper.remove_handler(name, callback)
        self._handlers = [(n, c) for n, c in self._handlers if not (n == name and c is callback)]

    # -- stepping --------------------------------------------------------------------------------
    def step(self, dt: float) -> None:
        """Advance every actor by ``dt`` seconds through the whole pipeline."""
        dt = float(dt)
        if not math.isfinite(dt):
            raise ValueError(f"Expected a finite dt, got {dt!r}.")
        with self._world():
            esper.process(dt)
        self.time += dt
        self.frame += 1
