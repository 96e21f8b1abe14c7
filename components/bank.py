"""Actor banks: the structure-of-arrays storage behind every component.

One bank per anim-tree template (a template belongs to one skeleton and one clip library), so
every system makes one batched call per bank. Live actors always occupy rows ``[0, n)``: a
despawn moves the last row into the hole (swap-remove), and capacity doubles when full. Arrays
are allocated up front; a steady-state frame allocates nothing that grows with the actor count.

A :class:`Row` is the one mutable cell a handle holds: the bank rewrites ``row.index`` when it
moves an actor and sets it to -1 on despawn, so a stale handle raises instead of silently
reading another actor's data.

Per-actor arrays (first axis = row, capacity ``cap``; B = bones, L = leaves):
    local_rotations (cap, B, 4) f32, root_positions (cap, 3) f32 (in-place root: height only),
    model_rotations (cap, B, 4) f32 and model_positions (cap, B, 3) f32 (world space, for the
    renderer), position (cap, 3) f64, heading (cap,) f64, linear_velocity (cap, 3) f32,
    yaw_rate (cap,) f32, world_pos32 (cap, 3) f32 / world_yaw32 (cap,) f32 (kernel copies),
    tints (cap, 3) f32, entity (cap,) i64, root_delta (cap, 3) f64 (root-motion scratch), plus the
    template's AnimState rows. Only when the library has translation tracks (6-channel joints,
    ``library.n_translated = T > 0``): local_translations (cap, T, 3) f32, the local translations of
    ``library.translated_bones`` (the other bones use the rest offsets); a 3-channel skeleton's bank
    has ``local_translations = None`` and no extra per-actor bytes.

User fields (``Simulation.add_field``) live in ``bank.fields[name]``, shape (cap, *field.shape):
they grow and swap-remove with every other row array, and ``bank.field(name)`` is the live view
``[:n]``. A per-bone field (shape naming :data:`BONES`) has this bank's bone count there. Parameters have the same batched access: ``bank.params["speed"]`` is the view (n,) (or
(n, width) for a vector parameter) into the anim-tree state.

Pose source: ``bank.pose_source`` is None (the bank's anim tree makes its pose) or the system
that claimed the bank's pose (set by that system, e.g. motion matching). A claimed bank's local
pose (``local_rotations``, ``root_positions``), root motion (``position``, ``heading``,
``linear_velocity``, ``yaw_rate``) and anim events are that system's job: the built-in blend,
root-motion and anim-event stages skip it (playheads still advance; world pose still runs).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from loci_ecs.errors import LociKeyError, LociLookupError, LociValueError
from loci_ecs.animtree.steps import build_step_shifts
from loci_ecs.events import MarkerTable, footstep_slots, no_shifts
from loci_ecs.animtree.compiler import ROLE_BLEND_WEIGHTS
from loci_ecs.limits import PARAM_LIMIT, check_blend_weights, check_bounded
from loci_ecs.rootmotion import RootTracks

__all__ = ["ActorBank", "BONES", "FieldSpec", "ParamViews", "Row", "StaleHandleError"]

# name -> (per-row shape as a function of (n_bones,), dtype)
_FIELDS: dict[str, tuple[Any, Any]] = {
    "local_rotations": (lambda b: (b, 4), np.float32),
    "root_positions": (lambda b: (3,), np.float32),
    "model_rotations": (lambda b: (b, 4), np.float32),
    "model_positions": (lambda b: (b, 3), np.float32),
    "position": (lambda b: (3,), np.float64),
    "heading": (lambda b: (), np.float64),
    "linear_velocity": (lambda b: (3,), np.float32),
    "yaw_rate": (lambda b: (), np.float32),
    "world_pos32": (lambda b: (3,), np.float32),
    "world_yaw32": (lambda b: (), np.float32),
    "tints": (lambda b: (3,), np.float32),
    "entity": (lambda b: (), np.int64),
    "root_delta": (lambda b: (3,), np.float64),
}


BONES = "bones"
"""Stands for the bank's bone count in a field shape: ``sim.add_field("palette", (BONES, 3, 4))``."""


class FieldSpec:
    """A per-actor user field: its name, per-actor shape, dtype and the value new actors start with.

    ``shape`` may name the bank's bone count with :data:`BONES` (a *per-bone* field, e.g. a
    skinning palette): each bank resolves it with :meth:`shape_for`, so banks of different
    skeletons hold arrays of their own size. ``default`` is then given for one bone (it
    broadcasts along the bones axis).
    """

    __slots__ = ("name", "shape", "dtype", "default")

    def __init__(self, name: str, shape: tuple, dtype: Any, default: Any):
        self.name = name
        self.shape = tuple(BONES if d == BONES else int(d) for d in shape)
        self.dtype = np.dtype(dtype)
        one = tuple(1 if d == BONES else d for d in self.shape)
        self.default = np.broadcast_to(np.asarray(default, dtype=self.dtype), one).copy()

    @property
    def per_bone(self) -> bool:
        return BONES in self.shape

    def shape_for(self, n_bones: int) -> tuple[int, ...]:
        """The per-actor shape in a bank whose skeleton has ``n_bones`` bones."""
        return tuple(int(n_bones) if d == BONES else d for d in self.shape)

    def __repr__(self) -> str:
        return f"FieldSpec({self.name!r}, shape={self.shape}, dtype={self.dtype.name})"

    def coerce(self, values: Any, count: int, where: str, n_bones: int | None = None) -> np.ndarray:
        """``values`` for ``count`` actors as an array (count, *shape): one value for all, or one per actor.

        n_bones : resolves a per-bone shape (required for per-bone fields).
        Raises LociValueError naming ``where`` and the shapes when they do not fit, and for
        non-finite floats."""
        shape = self.shape_for(n_bones) if self.per_bone else self.shape
        try:
            v = np.asarray(values, dtype=self.dtype)
        except (TypeError, ValueError) as exc:
            raise LociValueError(f"{where}: field {self.name!r} expects {self.dtype.name} values, got {values!r} "
                                 f"({exc}).") from None
        if v.shape == shape:
            v = np.broadcast_to(v, (count,) + shape)
        if v.shape != (count,) + shape:
            raise LociValueError(f"{where}: expected field {self.name!r} values of shape {shape} (one for all) or "
                                 f"{(count,) + shape} (one per actor), got {v.shape}.")
        if v.dtype.kind == "f" and not np.all(np.isfinite(v)):
            raise LociValueError(f"{where}: field {self.name!r} values must be finite.")
        return v


class ParamViews:
    """Batched access to a bank's anim-tree parameters: ``views["speed"]`` is the live view of
    rows [0, n), shape (n,) for a scalar parameter and (n, width) for a vector one (writable)."""

    __slots__ = ("_bank",)

    def __init__(self, bank: "ActorBank"):
        self._bank = bank

    def __getitem__(self, name: str) -> np.ndarray:
        cols = self._bank._param_columns(name)
        block = self._bank.state.params[: self._bank.n, cols]
        return block[:, 0] if cols.stop - cols.start == 1 else block

    def __setitem__(self, name: str, values: Any) -> None:
        self._bank.set_param_rows(np.arange(self._bank.n), name, values)

    def __contains__(self, name: object) -> bool:
        return name in self._bank.template.param_names

    def __iter__(self):
        return iter(self._bank.template.param_names)

    def __len__(self) -> int:
        return len(self._bank.template.param_names)

    def keys(self) -> tuple[str, ...]:
        return tuple(self._bank.template.param_names)


class StaleHandleError(LociLookupError):
    """A component handle was used after its actor was despawned."""


class Row:
    """The current row of one actor in its bank (-1 once despawned)."""

    __slots__ = ("index", "entity")

    def __init__(self, index: int, entity: int):
        self.index = index
        self.entity = entity

    def get(self) -> int:
        i = self.index
        if i < 0:
            raise StaleHandleError(f"Actor {self.entity} has been despawned; its component handles are stale.")
        return i


class ActorBank:
    """SoA storage for all actors that share one anim-tree template."""

    def __init__(self, template: Any, capacity: int = 64, fields: Any = ()):
        self.template = template
        self.field_specs: dict[str, FieldSpec] = {}
        self.fields: dict[str, np.ndarray] = {}
        self.library = template.library
        self.skeleton = self.library.skeleton
        self.n_translated = int(getattr(self.library, "n_translated", 0))
        self.local_translations: np.ndarray | None = None
        self.n = 0
        self.capacity = 0
        self.rows: list[Row] = []
        self.state = template.new_state(max(1, int(capacity)))
        self._alloc(max(1, int(capacity)))
        # per-skeleton / per-library tables, built once
        self.parents32 = np.ascontiguousarray(self.skeleton.parents, dtype=np.int32)
        self.rest_offsets32 = np.ascontiguousarray(self.skeleton.rest_offsets, dtype=np.float32)
        self.translation_slot32 = np.ascontiguousarray(getattr(self.library, "translation_slot",
                                                               np.full(self.skeleton.n_bones, -1)), dtype=np.int32)
        self.root_tracks = RootTracks.from_library(self.library)
        self.leaf_moves = ~np.asarray(template.leaf_is_delta, dtype=np.bool_)  # additive deltas don't move the root
        self.markers = MarkerTable.from_library(self.library)
        # where a sync group's blended feet step, per leader, marker row, partner (loci_ecs.animtree.steps)
        self.step_shifts = build_step_shifts(template, self.markers, self.library.marker_bone) if template.n_sync \
            else no_shifts()
        # each library marker's footstep kind and foot slot, and the leaves whose footsteps alternate
        self.footstep_kind, self.footstep_slot, _ = footstep_slots(self.library)
        self.footstep_synced = np.ascontiguousarray(np.asarray(template.leaf_sync) >= 0)
        self.activities = None  # an ActivitySet once Simulation.spawn_script fills this bank
        self.pose_source: Any = None  # the system that makes this bank's pose instead of its tree (module docstring)
        self.params = ParamViews(self)
        for spec in fields:
            self.add_field(spec)

    # -- user fields -----------------------------------------------------------------------
    def add_field(self, spec: FieldSpec) -> None:
        """Give every row (live and future) the field ``spec``; live rows take its default."""
        arr = np.empty((self.capacity,) + spec.shape_for(self.skeleton.n_bones), dtype=spec.dtype)
        arr[...] = spec.default
        self.field_specs[spec.name] = spec
        self.fields[spec.name] = arr

    def field(self, name: str) -> np.ndarray:
        """The live view of user field ``name`` over rows [0, n), shape (n, *field.shape)."""
        try:
            return self.fields[name][: self.n]
        except KeyError:
            raise LociLookupError(f"No field {name!r}; registered fields are {sorted(self.fields)}.") from None

    # -- storage -------------------------------------------------------------------------
    def _alloc(self, capacity: int) -> None:
        b = self.skeleton.n_bones
        for name, (shape, dtype) in _FIELDS.items():
            new = np.zeros((capacity,) + shape(b), dtype=dtype)
            old = getattr(self, name, None)
            if old is not None:
                new[: self.n] = old[: self.n]
            setattr(self, name, new)
        if self.n_translated:
            new = np.zeros((capacity, self.n_translated, 3), dtype=np.float32)
            if self.local_translations is not None:
                new[: self.n] = self.local_translations[: self.n]
            self.local_translations = new
        for name, old in getattr(self, "fields", {}).items():
            new = np.empty((capacity,) + old.shape[1:], dtype=old.dtype)
            new[: self.n] = old[: self.n]
            new[self.n:] = self.field_specs[name].default
            self.fields[name] = new
        if self.capacity:
            self.state.grow(capacity)
        self.capacity = capacity

    def bytes_per_actor(self) -> int:
        """Bytes of per-actor state: bank arrays plus every AnimState array with a row axis (the
        actor axis is first, or second for stacked per-group scratch such as ``bufs``)."""
        total = sum(getattr(self, name).nbytes for name in _FIELDS) / self.capacity
        if self.local_translations is not None:
            total += self.local_translations.nbytes / self.capacity
        total += sum(arr.nbytes for arr in self.fields.values()) / self.capacity
        for arr in vars(self.state).values():
            if isinstance(arr, np.ndarray) and self.capacity in arr.shape[:2]:
                total += arr.nbytes / self.capacity
        return int(round(total))

    # -- lifecycle -------------------------------------------------------------------------
    def add_many(self, entities: np.ndarray, positions: np.ndarray, headings: np.ndarray, tints: np.ndarray,
                 params: dict[str, Any] | None, fields: dict[str, np.ndarray] | None = None) -> list[Row]:
        """Append ``k`` actors in one batch; returns their rows.

        entities (k,) int; positions (k, 3); headings (k,); tints (k, 3);
        params : name -> values of shape (k,) or (k, width), or one value for all;
        fields : name -> values already coerced to (k, *shape) (see FieldSpec.coerce); the others
        take their defaults.
        """
        k = int(len(entities))
        while self.n + k > self.capacity:
            self._alloc(self.capacity * 2)
        lo, hi = self.n, self.n + k
        rows = np.arange(lo, hi)
        self.state.reset_rows(rows)
        for name, value in (params or {}).items():
            self.set_param_rows(rows, name, value)
        self.state.restart_rows(rows)  # start offsets may be per-actor parameters
        self.n = hi
        self.position[lo:hi] = positions
        self.heading[lo:hi] = headings
        self.tints[lo:hi] = tints
        self.entity[lo:hi] = entities
        self.linear_velocity[lo:hi] = 0.0
        self.yaw_rate[lo:hi] = 0.0
        self.local_rotations[lo:hi] = self.skeleton.bind_rotations
        self.root_positions[lo:hi] = self.skeleton.rest_offsets[0]
        if self.local_translations is not None:
            self.local_translations[lo:hi] = self.library.rest_translations
        for name, arr in self.fields.items():
            given = (fields or {}).get(name)
            arr[lo:hi] = self.field_specs[name].default if given is None else given
        new = [Row(i, int(e)) for i, e in zip(range(lo, hi), entities)]
        self.rows.extend(new)
        return new

    def remove(self, row: Row) -> None:
        """Swap-remove: the last actor moves into ``row``'s slot; ``row`` becomes stale."""
        i = row.get()
        last = self.n - 1
        if i != last:
            for name in _FIELDS:
                arr = getattr(self, name)
                arr[i] = arr[last]
            if self.local_translations is not None:
                self.local_translations[i] = self.local_translations[last]
            for arr in self.fields.values():
                arr[i] = arr[last]
            self.state.copy_row(last, i)
            moved = self.rows[last]
            moved.index = i
            self.rows[i] = moved
        self.rows.pop()
        self.n = last
        row.index = -1

    def _param_columns(self, name: str) -> slice:
        try:
            return self.template.param_slice(name)
        except (KeyError, ValueError) as exc:
            raise LociKeyError(f"Unknown parameter {name!r} for this anim-tree ({exc}).") from None

    def _check_role(self, name: str, v: np.ndarray) -> None:
        """Values of a parameter that feeds a Blend's weights must be a weight vector (>= 0, sum > 0)."""
        roles = getattr(self.template, "param_roles", {}).get(name, ())
        if ROLE_BLEND_WEIGHTS in roles:
            check_blend_weights(f"Parameter {name!r}", v)

    def set_param(self, i: int, name: str, value: Any) -> None:
        """Set one actor's parameter (a float, or ``width`` floats for a vector parameter; the
        weight vector of a Blend must be >= 0 with a positive sum)."""
        cols = self._param_columns(name)
        width = cols.stop - cols.start
        v = np.asarray(value, dtype=np.float64).reshape(-1)
        if v.size != width:
            raise LociValueError(f"Expected {width} value(s) for parameter {name!r}, got {v.size}.")
        v = check_bounded(f"Parameter {name!r}", v, PARAM_LIMIT)
        self._check_role(name, v)
        self.state.params[i, cols] = v

    def set_param_rows(self, rows: np.ndarray, name: str, values: Any) -> None:
        """Set a parameter for many rows: ``values`` of shape (k,) / (k, width), or one value for all."""
        cols = self._param_columns(name)
        width = cols.stop - cols.start
        v = np.asarray(values, dtype=np.float64)
        k = len(rows)
        if v.ndim == 0 or (v.ndim == 1 and v.shape[0] == width and (width > 1 or k == 1)):
            v = np.broadcast_to(v.reshape(1, width), (k, width))  # one value for every row
        elif v.shape == (k,) and width == 1:
            v = v.reshape(k, 1)
        if v.shape != (k, width):
            raise LociValueError(f"Expected parameter {name!r} values of shape ({k},) or ({k}, {width}), got {v.shape}.")
        v = check_bounded(f"Parameter {name!r}", v, PARAM_LIMIT)
        self._check_role(name, v)  # every row is checked before any is written
        self.state.params[rows, cols] = v

    def check(self) -> None:
        """Invariants, for tests: rows are dense, each Row points at its own entity's row."""
        assert len(self.rows) == self.n
        for i, row in enumerate(self.rows):
            assert row.index == i, (row.index, i)
            assert self.entity[i] == row.entity, (self.entity[i], row.entity)
