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

The extension contract (what users and the package's own features build on):
- ``sim.world`` is the esper world: ``with sim.world: esper.add_component(e, Health())``; during
  ``sim.step`` every processor and event handler already runs inside it;
- ``sim.add_field(name, shape, dtype, default)`` gives every actor a user array that moves with
  it (``fields={...}`` at spawn, ``sim.field(e, name)``, ``bank.field(name)`` for a whole bank);
  ``templates=(t, ...)`` gives it to the banks of those compiled templates only;
- ``sim.params(bank)["speed"]`` is the batched view of a parameter;
- ``sim.add_system(system, before="playheads" | after="root_motion" | ...)`` places a
  :class:`~loci_ecs.systems.base.BankSystem` or a plain esper processor by slot name;
- a system that makes a bank's pose itself claims it with ``bank.pose_source = system``: the
  built-in blend, root-motion and anim-event stages then skip that bank (components/bank.py);
  a pose source that plays clips itself reports their markers with a method
  ``find_crossings(bank, out_row, out_marker, out_time) -> (found, dropped)`` and they go out in
  the standard event batches (systems/events.py);
- handlers given to ``sim.on_event`` are held strongly (esper alone holds weak references).
"""

from __future__ import annotations

from loci_ecs.errors import LociKeyError, LociRuntimeError, LociTypeError, LociValueError
import dataclasses
import inspect
import itertools
import math
from time import perf_counter
import weakref
from typing import Any, Callable, Mapping

import esper
import numba
import numpy as np

from loci_ecs.components import BONES, Actor, ActorBank, AnimTree, FieldSpec, Pose, Transform, Velocity
from loci_ecs.activity import ACTIVITY_CLOCK, ACTIVITY_FADE, ACTIVITY_FROM, ACTIVITY_TO, ACTIVITY_WEIGHTS, activity_tree
from loci_ecs.animtree import Tree, compile_tree
from loci_ecs.events import DEFAULT_WEIGHT_THRESHOLD
from loci_ecs.contacts import detect_foot_contacts
from loci_ecs.motion import ClipLibrary, SampledClip
from loci_ecs.animtree.template import Template
from loci_ecs.limits import HEADING_LIMIT, PARAM_LIMIT, WORLD_LIMIT, check_bounded, check_dt
from loci_ecs.skeleton import Skeleton
from loci_ecs.threads import ThreadGovernor
from loci_ecs.systems.activity import ActivitySet
from loci_ecs.systems.base import BankSystem
from loci_ecs.systems.pipeline import STAGES, slot_priority, stage_priority

__all__ = ["Simulation", "World"]

_world_ids = itertools.count(1)
_COMPONENTS = (Actor, Pose, Velocity, AnimTree, Transform)
_DEFAULT_TINTS = np.array([[0.85, 0.55, 0.35], [0.35, 0.6, 0.85], [0.5, 0.8, 0.45], [0.85, 0.75, 0.35],
                           [0.7, 0.45, 0.8], [0.4, 0.75, 0.75]], dtype=np.float32)


def _with_footsteps(skeleton: Skeleton, clip: Any) -> Any:
    if not isinstance(clip, SampledClip) or clip.markers or clip.n_frames < 3:
        return clip
    markers = detect_foot_contacts(skeleton, clip)
    return dataclasses.replace(clip, markers=markers) if markers else clip


def _check_mappings(**arguments: Any) -> None:
    """LociTypeError naming the first spawn argument that is given but is not a mapping."""
    for arg, value in arguments.items():
        if value is not None and not isinstance(value, Mapping):
            raise LociTypeError(f"spawn: `{arg}` expects a mapping of name -> value(s), got "
                                f"{type(value).__name__} {value!r:.60}.")


class _Handler:
    """What ``sim.on_event`` hands esper: calls the user's handler (held strongly, or weakly with
    ``weak=True``) and records what it raises, so one failing handler cannot abort the step."""

    def __init__(self, sim: "Simulation", callback: Callable[[Any], None], weak: bool):
        self.sim = sim
        if weak:
            self.target = weakref.WeakMethod(callback) if inspect.ismethod(callback) else weakref.ref(callback)
        else:
            self.target = lambda: callback

    def __call__(self, batch: Any) -> None:
        fn = self.target()
        if fn is None:
            return
        try:
            fn(batch)
        except Exception as exc:  # re-raised by Simulation.step once the step is complete
            self.sim.handler_errors.append(exc)


class World:
    """A simulation's esper world. ``with sim.world:`` makes it esper's current world (re-entrant;
    the previous world comes back on exit), so plain ``esper.add_component``, ``get_components``,
    ``set_handler`` and ``add_processor`` act on the simulation's entities.

    name : the esper world's name.
    """

    def __init__(self, name: str):
        self.name = name
        self._previous: list[str] = []

    def __enter__(self) -> "World":
        self._previous.append(esper.current_world)
        esper.switch_world(self.name)
        return self

    def __exit__(self, *exc: Any) -> None:
        esper.switch_world(self._previous.pop())

    def __repr__(self) -> str:
        return f"World({self.name!r})"


class Simulation:
    """A world of animated actors. See the module docstring for a tour.

    event_weight_threshold : float
        A leaf's markers fire only while its blend weight is at least this (default 0.25).
    adaptive_threads : bool
        Run each step on whichever of one numba thread and the count in force when the simulation
        is made was faster lately (:class:`~loci_ecs.threads.ThreadGovernor`,
        ``sim.thread_governor``): on a machine where another process takes a core, a parallel frame
        waits for its slowest worker. The caller's thread count is put back after each step. Off by
        default (the thread count is then numba's, as :func:`~loci_ecs.threads.set_threads` set it).
    """

    def __init__(self, name: str | None = None, *, event_weight_threshold: float = DEFAULT_WEIGHT_THRESHOLD,
                 adaptive_threads: bool = False):
        world_name = name or f"loci-sim-{next(_world_ids)}"
        if world_name in esper.list_worlds() and name is not None:
            raise LociValueError(f"An esper world named {name!r} already exists; pick another simulation name.")
        self.world = World(world_name)
        try:
            threshold = float(event_weight_threshold)
        except (TypeError, ValueError):
            threshold = math.nan
        if not (0.0 <= threshold <= 1.0):
            raise LociValueError(f"Expected event_weight_threshold within [0, 1], got {event_weight_threshold!r}.")
        self.event_weight_threshold = threshold
        if not isinstance(adaptive_threads, (bool, np.bool_)):
            raise LociValueError(f"Expected adaptive_threads to be True or False, got {adaptive_threads!r}.")
        self.thread_governor = ThreadGovernor(numba.get_num_threads()) if adaptive_threads else None
        self.closed = False
        self.handler_errors: list[BaseException] = []  # errors raised by event handlers in the last step
        self._field_specs: dict[str, FieldSpec] = {}
        self._field_scope: dict[str, tuple[Any, ...] | None] = {}  # name -> templates whose banks carry it (None: all)
        self._switcher: Any = None  # the InertialSwitchSystem, added by the first inertial set_activity
        self._placed: dict[tuple[str, str], int] = {}  # (side, slot) -> user systems placed there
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
        with self.world:
            for slot, stage in STAGES:
                system = stage()
                system.sim = self
                esper.add_processor(system, priority=stage_priority(slot))

    # -- world plumbing ---------------------------------------------------------------------
    def close(self) -> None:
        """Delete this simulation's esper world; stepping or spawning afterwards raises."""
        self.closed = True
        name = self.world.name
        if name in esper.list_worlds():
            if esper.current_world == name:
                esper.switch_world("default")
            esper.delete_world(name)

    def add_system(self, system: esper.Processor, *, before: str | None = None, after: str | None = None,
                   at: str | None = None) -> esper.Processor:
        """Run ``system`` every step at a named pipeline slot; returns it.

        system : a :class:`~loci_ecs.systems.base.BankSystem` (batched, ``process_bank(bank, dt)``;
            its ``sim`` is set to this simulation) or any plain ``esper.Processor``.
        before, after : a slot name from :data:`~loci_ecs.systems.pipeline.SLOT_NAMES`
            ("activities", "playheads", "blend", "root_motion", "events", "world_pose", "render").
            Systems placed on the same side of a slot run in the order they were added. Neither:
            after "world_pose" (the pose of this step is final), before any renderer.
        at : "render" only: the stage slot itself (used by the renderer, which runs last).
        """
        if not isinstance(system, esper.Processor):
            raise LociTypeError(f"Expected an esper.Processor (or loci_ecs.BankSystem) instance, got "
                                f"{type(system).__name__}.")
        if at is not None:
            if at != "render" or before is not None or after is not None:
                raise LociValueError(f"at= takes only 'render' and no before=/after=, got at={at!r}.")
            priority = stage_priority("render")
        else:
            for slot in (before, after):
                if slot is not None:
                    stage_priority(slot)  # unknown names raise, listing the slots
            side, slot = ("before", before) if before is not None else ("after", after or "world_pose")
            nth = self._placed.get((side, slot), 0)
            priority = slot_priority(before, after, nth)
            self._placed[(side, slot)] = nth + 1
        if isinstance(system, BankSystem):
            system.sim = self
        with self.world:
            esper.add_processor(system, priority=priority)
        return system

    def remove_system(self, system: esper.Processor) -> None:
        """Stop running ``system`` (the pipeline's own stages stay)."""
        with self.world:
            procs = esper._processors  # esper removes by type only; remove this very instance
            if system in procs:
                procs.remove(system)

    def get_system(self, kind: type):
        with self.world:
            return esper.get_processor(kind)

    # -- user fields ---------------------------------------------------------------------------
    def add_field(self, name: str, shape: tuple[int, ...] | int = (), dtype: Any = np.float32,
                  default: Any = 0, *, templates: Any = None) -> FieldSpec:
        """Register a per-actor user field in every bank (now and later); returns its spec.

        shape : per-actor shape (``()`` for a scalar, ``(3,)`` for a vector; ``"bones"``
            (:data:`~loci_ecs.components.BONES`) in it stands for each bank's bone count, so
            ``(BONES, 3, 4)`` is a per-bone field such as a skinning palette); dtype : numpy dtype;
        default : the value actors start with unless ``fields={name: ...}`` is given at spawn.
        templates : None (every bank) or compiled templates (``sim.template(...)``): only the
            banks of those templates, now and later, carry the field, so a feature's state costs
            nothing on other actors. Their actors refuse it: ``sim.field`` and ``fields=`` at
            spawn raise LociKeyError, ``bank.field`` LociLookupError. Registering a scoped field
            again with the same shape, dtype and default and more templates widens its scope.
        The field grows with the bank and moves with its actor on swap-remove; read and write it
        through ``sim.field(entity, name)`` (a view of one actor's value) or ``bank.field(name)``
        (the view over all live rows, shape (n, *shape)).
        """
        if not isinstance(name, str) or not name.isidentifier():
            raise LociValueError(f"Expected a field name that is a Python identifier, got {name!r}.")
        if name in self._field_specs and not (templates is not None and self._field_scope.get(name) is not None):
            raise LociValueError(f"Field {name!r} is already registered ({self._field_specs[name]}).")
        if isinstance(shape, str):
            shape_t = (shape,)
        else:
            shape_t = (int(shape),) if isinstance(shape, (int, np.integer)) else tuple(shape)
        if any(d != BONES and (not isinstance(d, (int, np.integer)) or int(d) < 1) for d in shape_t):
            raise LociValueError(f"Expected a field shape of positive sizes, got {shape!r}.")
        try:
            spec = FieldSpec(name, shape_t, dtype, default)
        except (TypeError, ValueError) as exc:
            raise LociValueError(f"Field {name!r}: default {default!r} does not fit shape {shape_t} and dtype "
                                 f"{dtype!r} ({exc}).") from None
        if templates is not None:
            templates = (templates,) if isinstance(templates, Template) else tuple(templates)
            bad = [t for t in templates if not isinstance(t, Template)]
            if bad or not templates:
                raise LociTypeError(f"add_field(templates=...) expects compiled templates (sim.template(skeleton, "
                                    f"tree, clips)), got {bad[0] if bad else templates!r:.60}.")
        old = self._field_specs.get(name)
        if old is not None:  # a scoped field registered again, identically: widen its scope
            if (old.shape, old.dtype) != (spec.shape, spec.dtype) or not np.array_equal(old.default, spec.default):
                raise LociValueError(f"Field {name!r} is already registered as {old}; a scoped field may only be "
                                     "registered again with the same shape, dtype and default.")
            new = [t for t in templates if not self._field_applies(name, t)]
            self._field_scope[name] = self._field_scope[name] + tuple(new)
            for bank in self.banks:
                if any(t is bank.template for t in new):
                    bank.add_field(old)
            return old
        self._field_specs[name] = spec
        self._field_scope[name] = templates
        for bank in self.banks:
            if self._field_applies(name, bank.template):
                bank.add_field(spec)
        return spec

    def _field_applies(self, name: str, template: Any) -> bool:
        scope = self._field_scope.get(name)
        return scope is None or any(t is template for t in scope)

    @property
    def fields(self) -> dict[str, FieldSpec]:
        """The registered user fields, name -> spec."""
        return dict(self._field_specs)

    def field(self, entity: int, name: str) -> np.ndarray:
        """One actor's value of user field ``name``: a writable view of shape ``spec.shape``."""
        actor = self.actor(entity)
        arr = actor.bank.fields.get(name)
        if arr is None:
            if name in self._field_specs:
                raise LociKeyError(f"Field {name!r} is registered for other templates' actors only "
                                   f"(add_field(templates=...)); actor {entity} has none.")
            raise LociKeyError(f"No field {name!r}; registered fields are {sorted(self._field_specs)}.")
        i = actor.index
        return arr[i:i + 1].reshape(arr.shape[1:])

    def set_field(self, entity: int, name: str, value: Any) -> None:
        """Write one actor's value of user field ``name``."""
        view = self.field(entity, name)
        view[...] = self._field_specs[name].coerce(value, 1, f"set_field(entity={entity})",
                                                   self.actor(entity).bank.skeleton.n_bones)[0]

    def params(self, bank: ActorBank) -> Any:
        """Batched parameter views of ``bank``: ``sim.params(bank)["speed"]`` has shape (n,) (or
        (n, width)) and writes go straight into the anim-tree state."""
        if bank not in self.banks:
            raise LociValueError("That bank does not belong to this simulation.")
        return bank.params

    # -- content ------------------------------------------------------------------------------
    def add_clips(self, skeleton: Skeleton, clips: Mapping[str, Any], *, root_motion: bool = True,
                  detect_footsteps: bool = True, motion_root: int | str | None = None, loop_seams: Any = False,
                  seam_window: float = 0.2, floor_contact: bool = False, pin_feet: bool = False) -> ClipLibrary:
        """Register the clips that trees for ``skeleton`` may name; returns the packed library.

        root_motion : store clips in place and drive each actor's Transform from the root track
            (False: clips play as stored, the actor's Transform stays put).
        motion_root : the joint that carries the travelling motion (bone name or index; None:
            detected, the first joint whose translation moves, see
            :func:`loci_ecs.motion.library.detect_motion_root`). Root motion, in-place storage and
            ``library.motion_root`` (followed by cameras) use it.

        detect_footsteps : sampled clips that carry no markers at all (typical BVH takes) get
            ``foot_down`` / ``foot_up`` markers from :func:`loci_ecs.contacts.detect_foot_contacts`
            (on a copy; the caller's clip is not changed), so footstep events need no authoring.
        loop_seams, seam_window : clips to be played looped (True: all) whose loop seam is bad get it
            cross-faded over ``seam_window`` seconds at packing time (:mod:`loci_ecs.motion.seams`);
            every clip's seam is measured either way (``library.seam(name)``).
        floor_contact : resample clips whose planted feet would dip under their recorded height
            between frames (:mod:`loci_ecs.motion.plant`; ``library.dips`` reports before/after).
        pin_feet : hold planted foot joints still where they landed, removing capture foot skate
            (:mod:`loci_ecs.motion.footskate`; ``library.skates`` reports before/after).
        """
        clips_in = clips
        if detect_footsteps:
            clips = {name: _with_footsteps(skeleton, clip) for name, clip in clips.items()}
        lib = ClipLibrary(skeleton, clips, root_motion=root_motion, motion_root=motion_root, loop_seams=loop_seams,
                          seam_window=seam_window, floor_contact=floor_contact, pin_feet=pin_feet)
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
            raise LociValueError("No clips registered for this skeleton: pass clips=... or call sim.add_clips first.")
        lib = entry[1]
        key = (id(tree), id(lib))
        if key not in self._templates:
            self._templates[key] = (compile_tree(tree, lib), tree)  # keep tree alive so ids stay unique
        return self._templates[key][0]

    # -- actors --------------------------------------------------------------------------------
    def spawn_actor(self, skeleton: Skeleton, tree: Any, *, position=(0.0, 0.0, 0.0), heading: float = 0.0,
                    params: Mapping[str, Any] | None = None, tint=None, clips: Mapping[str, Any] | None = None,
                    fields: Mapping[str, Any] | None = None) -> int:
        """Create an actor and return its entity id.

        skeleton : Skeleton the tree's clips belong to.
        tree : a :class:`~loci_ecs.animtree.Tree` spec (compiled once per simulation) or a compiled template.
        position : (x, z) or (x, y, z) world position; heading : radians about +Y.
        params : initial parameter values (others take the tree's defaults).
        tint : RGB in [0, 1] for the renderer (default: from a small palette).
        fields : user field values (see :meth:`add_field`); the others take their defaults.
        """
        _check_mappings(params=params, fields=fields)
        pos = np.asarray(position, dtype=np.float64).reshape(1, -1)
        tints = None if tint is None else np.asarray(tint, dtype=np.float64).reshape(1, -1)
        ids = self.spawn_actors(skeleton, tree, 1, positions=pos, headings=[heading], tints=tints, clips=clips,
                                params={name: [value] for name, value in (params or {}).items()},
                                fields={name: np.asarray(value)[None] for name, value in (fields or {}).items()})
        return int(ids[0])

    def spawn_actors(self, skeleton: Skeleton, tree: Any, count: int, *, positions=None, headings=None,
                     params: Mapping[str, Any] | None = None, tints=None,
                     clips: Mapping[str, Any] | None = None, fields: Mapping[str, Any] | None = None) -> np.ndarray:
        """Create ``count`` actors sharing one tree in one batch; returns their entity ids, shape (count,).

        positions : (count, 2) x/z or (count, 3), default the origin; headings : (count,) radians;
        params : name -> (count,) or (count, width) values, or one value for all; tints : (count, 3).
        fields : name -> (count, *shape) values, or one value for all (see :meth:`add_field`).
        Nothing is created when any input is invalid.
        """
        self._check_open()
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)):
            raise LociTypeError(f"spawn_actors: expected an integer count, got {count!r}.")
        count = int(count)
        if count < 1:
            raise LociValueError(f"Expected count >= 1, got {count}.")
        if not isinstance(skeleton, Skeleton):
            raise LociTypeError(f"spawn: `skeleton` expects a loci_ecs.Skeleton, got {type(skeleton).__name__}.")
        if not isinstance(tree, (Tree, Template)):
            raise LociTypeError(f"spawn: `tree` expects a loci_ecs.animtree.Tree (or a compiled Template), got "
                                f"{type(tree).__name__}.")
        _check_mappings(params=params, clips=clips, fields=fields)
        for name, value in (params or {}).items():
            try:
                check_bounded(f"Parameter {name!r}", value, PARAM_LIMIT)
            except (TypeError, ValueError) as exc:
                if isinstance(exc, LociValueError):
                    raise
                raise LociValueError(f"Parameter {name!r}: expected numbers, got {value!r:.60}.") from None
        template = self.template(skeleton, tree, clips)
        if template.library.skeleton is not skeleton and not template.library.skeleton.same_topology(skeleton):
            raise LociValueError("The tree's clips belong to a different skeleton.")
        pos = np.zeros((count, 3)) if positions is None else np.asarray(positions, dtype=np.float64)
        if pos.ndim == 2 and pos.shape == (count, 2):
            pos = np.stack([pos[:, 0], np.zeros(count), pos[:, 1]], axis=1)
        if pos.shape != (count, 3):
            raise LociValueError(f"Expected positions of shape ({count}, 2) or ({count}, 3), got {np.shape(positions)}.")
        check_bounded("positions", pos, WORLD_LIMIT)
        head = np.zeros(count) if headings is None else np.asarray(headings, dtype=np.float64).reshape(-1)
        if head.shape != (count,):
            raise LociValueError(f"Expected {count} headings, got shape {np.shape(headings)}.")
        head = np.angle(np.exp(1j * check_bounded("headings", head, HEADING_LIMIT)))  # wrapped to (-pi, pi]
        if tints is None:
            first = next(self._tint_counter)
            tint = _DEFAULT_TINTS[(first + np.arange(count)) % len(_DEFAULT_TINTS)]
            for _ in range(count - 1):
                next(self._tint_counter)
        else:
            tint = np.asarray(tints, dtype=np.float64)
            if tint.shape != (count, 3):
                raise LociValueError(f"Expected tints of shape ({count}, 3), got {tint.shape}.")
            if not np.all((tint >= 0.0) & (tint <= 1.0)):  # NaN fails too
                raise LociValueError(f"Expected tints (RGB) within [0, 1], got {tint.reshape(-1)[:6].tolist()}.")
        given = dict(fields or {})
        unknown = sorted(set(given) - set(self._field_specs))
        if unknown:
            raise LociKeyError(f"Unknown field(s) {unknown}; registered fields are {sorted(self._field_specs)} "
                               "(sim.add_field registers one).")
        elsewhere = sorted(name for name in given if not self._field_applies(name, template))
        if elsewhere:
            raise LociKeyError(f"Field(s) {elsewhere} are registered for other templates' actors only "
                               "(add_field(templates=...)).")
        field_values = {name: self._field_specs[name].coerce(v, count, "spawn", skeleton.n_bones)
                        for name, v in given.items()}
        bank = self._bank_of_template.get(id(template))
        if bank is None:
            bank = ActorBank(template, fields=[spec for name, spec in self._field_specs.items()
                                               if self._field_applies(name, template)])
            self._bank_of_template[id(template)] = bank
            self.banks.append(bank)
        rows = bank.add_many(np.full(count, -1), pos, head, tint, dict(params or {}), field_values)
        ids = np.empty(count, dtype=np.int64)
        with self.world:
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
        from loci_ecs.script import ActorScript

        if not isinstance(script, ActorScript):
            raise LociTypeError(f"spawn_script expects a script from loci_ecs.script.load_script(path), got "
                                f"{type(script).__name__} {script!r:.60}.")
        if activity is not None and activity not in script.activities:
            raise LociKeyError(f"Unknown activity {activity!r}; this script has {list(script.activities)}.")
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

    def set_activity(self, entity: int, name: str, fade_ms: float | None = None, restart: bool = True,
                     transition: str = "crossfade", halflife: float | None = None) -> None:
        """Crossfade an actor spawned from a script into activity ``name`` over ``fade_ms``
        (default: the script's fade for that activity). With ``restart`` (default) a different
        activity starts from its beginning (its clips at their start offsets, its sequences at the
        first stage) while the old one fades out where it is; no events fire for that jump.

        transition : "crossfade" (the above) or "inertial": switch at once (``fade_ms`` ignored)
            and hide the jump with offsets that decay with ``halflife`` s (default 0.1), so only
            the new activity is sampled (systems/transitions.py). The pose's velocity is tracked
            from the first inertial call on the actor's bank (its fields are added then), so that
            bank's first switch starts its offsets at rest; ``set_activity(e, its current activity,
            transition="inertial")`` starts tracking without switching."""
        if transition not in ("crossfade", "inertial"):
            raise LociValueError(f"Expected transition 'crossfade' or 'inertial', got {transition!r}.")
        if transition == "inertial":
            h = 0.1 if halflife is None else float(halflife)
            if not (math.isfinite(h) and 0.0 < h <= 10.0):
                raise LociValueError(f"Expected a halflife in (0, 10] seconds, got {halflife!r}.")
        actor = self.actor(entity)
        bank = actor.bank
        acts = bank.activities
        names = acts.names if acts is not None else ()
        if name not in names:
            raise LociKeyError(f"Unknown activity {name!r}; this actor has {list(names)}.")
        fade_ms = float(acts.fade_ms.get(name, 0.0) if fade_ms is None else fade_ms)
        if not (math.isfinite(fade_ms) and fade_ms >= 0.0):
            raise LociValueError(f"Expected fade_ms >= 0, got {fade_ms!r}.")
        if acts.cols is None:  # a one-activity script: nothing to switch
            return
        if transition == "inertial":
            from loci_ecs.systems.transitions import InertialSwitchSystem

            if self._switcher is None:
                self._switcher = self.add_system(InertialSwitchSystem(), after="blend")
            self._switcher.enable(bank)
            fade_ms = 0.0
            if self.activity(entity) != name:
                bank.fields["inert_pending"][actor.index] = True
                bank.fields["inert_halflife"][actor.index] = h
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
            raise LociValueError(f"Expected a finite time, got {time!r}.")
        row = actor.index
        bank.state.time[row, leaves] = float(time)
        bank.state.prev_time[row, leaves] = float(time)

    def despawn(self, entity: int) -> None:
        """Remove an actor now (safe at any time, including inside an event handler)."""
        with self.world:
            actor = esper.try_component(entity, Actor)
            if actor is None:
                raise LociKeyError(f"No live actor with entity id {entity}.")
            actor.bank.remove(actor.row)
            esper.delete_entity(entity, immediate=True)

    def exists(self, entity: int) -> bool:
        with self.world:
            return esper.entity_exists(entity) and esper.has_component(entity, Actor)

    def _component(self, entity: int, kind: type):
        with self.world:
            c = esper.try_component(entity, kind)
        if c is None:
            raise LociKeyError(f"No live actor with entity id {entity}.")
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
    def on_event(self, name: str, callback: Callable[[Any], None] | None = None, *, weak: bool = False):
        """Call ``callback(batch)`` with an :class:`~loci_ecs.systems.events.EventBatch` whenever
        markers named ``name`` fire ("anim_event" receives every batch). Returns the callback;
        without one it returns a decorator: ``@sim.on_event("foot_down")``.

        The simulation holds the callback strongly, so an inline lambda keeps firing; pass
        ``weak=True`` for esper's own weak reference (the handler goes when its owner does)."""
        if callback is None:
            return lambda fn: self.on_event(name, fn, weak=weak)
        if not callable(callback):
            raise LociTypeError(f"Expected a callable event handler, got {type(callback).__name__}.")
        # esper keeps a weak reference to what it is given (and its clean-up of dead references
        # only looks in the current world), so we always hand it an object we hold ourselves
        handler = _Handler(self, callback, weak)
        self._handlers.append((name, handler))
        with self.world:
            esper.set_handler(name, handler)
        return callback

    def off_event(self, name: str, callback: Callable[[Any], None]) -> None:
        """Stop calling ``callback`` for ``name``."""
        keep = []
        for n, h in self._handlers:
            if n == name and h.target() is callback:
                with self.world:
                    esper.remove_handler(name, h)
            else:
                keep.append((n, h))
        self._handlers = keep

    # -- stepping --------------------------------------------------------------------------------
    def step(self, dt: float) -> None:
        """Advance every actor by ``dt`` seconds through the whole pipeline.

        dt : 0, or within [:data:`~loci_ecs.limits.MIN_DT`, :data:`~loci_ecs.limits.MAX_DT`] seconds.

        Event handlers that raise do not abort the step: every other handler still runs, the
        rest of the pipeline finishes, ``time`` and ``frame`` advance, and then the first error is
        re-raised (all of them are in ``sim.handler_errors``), so the world stays consistent.
        """
        self._check_open()
        dt = check_dt(dt)
        self.handler_errors = []
        governor = self.thread_governor
        if governor is not None:
            outside = numba.get_num_threads()  # the caller's count, put back after the frame
            governor.begin()
            t0 = perf_counter()
        try:
            with self.world:
                esper.process(dt)
        finally:
            if governor is not None:
                governor.end(perf_counter() - t0)
                numba.set_num_threads(outside)
        self.time += dt
        self.frame += 1
        if self.handler_errors:
            raise self.handler_errors[0]

    def _check_open(self) -> None:
        if self.closed:
            raise LociRuntimeError("This simulation has been closed; make a new Simulation.")
