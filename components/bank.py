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
    template's AnimState rows.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from loci_ecs.errors import LociLookupError
from loci_ecs.events import MarkerTable
from loci_ecs.rootmotion import RootTracks

__all__ = ["ActorBank", "Row", "StaleHandleError"]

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

    def __init__(self, template: Any, capacity: int = 64):
        self.template = template
        self.library = template.library
        self.skeleton = self.library.skeleton
        self.n = 0
        self.capacity = 0
        self.rows: list[Row] = []
        self.state = template.new_state(max(1, int(capacity)))
        self._alloc(max(1, int(capacity)))
        # per-skeleton / per-library tables, built once
        self.parents32 = np.ascontiguousarray(self.skeleton.parents, dtype=np.int32)
        self.rest_offsets32 = np.ascontiguousarray(self.skeleton.rest_offsets, dtype=np.float32)
        self.root_tracks = RootTracks.from_library(self.library)
        self.leaf_moves = ~np.asarray(template.leaf_is_delta, dtype=np.bool_)  # additive deltas don't move the root
        self.markers = MarkerTable.from_library(self.library)
        self.activities = None  # an ActivitySet once Simulation.spawn_script fills this bank

    # -- storage -------------------------------------------------------------------------
    def _alloc(self, capacity: int) -> None:
        b = self.skeleton.n_bones
        for name, (shape, dtype) in _FIELDS.items():
            new = np.zeros((capacity,) + shape(b), dtype=dtype)
            old = getattr(self, name, None)
            if old is not None:
                new[: self.n] = old[: self.n]
            setattr(self, name, new)
        if self.capacity:
            self.state.grow(capacity)
        self.capacity = capacity

    def bytes_per_actor(self) -> int:
        """Bytes of per-actor state: bank arrays plus every AnimState array with a row axis (the
        actor axis is first, or second for stacked per-group scratch such as ``bufs``)."""
        total = sum(getattr(self, name).nbytes for name in _FIELDS) / self.capacity
        for arr in vars(self.state).values():
            if isinstance(arr, np.ndarray) and self.capacity in arr.shape[:2]:
                total += arr.nbytes / self.capacity
        return int(round(total))

    # -- lifecycle -------------------------------------------------------------------------
    def add_many(self, entities: np.ndarray, positions: np.ndarray, headings: np.ndarray, tints: np.ndarray,
                 params: dict[str, Any] | None) -> list[Row]:
        """Append ``k`` actors in one batch; returns their rows.

        entities (k,) int; positions (k, 3); headings (k,); tints (k, 3);
        params : name -> values of shape (k,) or (k, width), or one value for all.
        A bad parameter raises before anything is added.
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
            raise KeyError(f"Unknown parameter {name!r} for this anim-tree ({exc}).") from None

    def set_param(self, i: int, name: str, value: Any) -> None:
        """Set one actor's parameter (a float, or ``width`` floats for a vector parameter)."""
        cols = self._param_columns(name)
        width = cols.stop - cols.start
        v = np.asarray(value, dtype=np.float32).reshape(-1)
        if v.size != width:
            raise ValueError(f"Expected {width} value(s) for parameter {name!r}, got {v.size}.")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"Parameter {name!r} must be finite, got {value!r}.")
        self.state.params[i, cols] = v

    def set_param_rows(self, rows: np.ndarray, name: str, values: Any) -> None:
        """Set a parameter for many rows: ``values`` of shape (k,) / (k, width), or one value for all."""
        cols = self._param_columns(name)
        width = cols.stop - cols.start
        v = np.asarray(values, dtype=np.float32)
        k = len(rows)
        if v.ndim == 0 or (v.ndim == 1 and v.shape[0] == width and (width > 1 or k == 1)):
            v = np.broadcast_to(v.reshape(1, width), (k, width))  # one value for every row
        elif v.shape == (k,) and width == 1:
            v = v.reshape(k, 1)
        if v.shape != (k, width):
            raise ValueError(f"Expected parameter {name!r} values of shape ({k},) or ({k}, {width}), got {v.shape}.")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"Parameter {name!r} must be finite.")
        self.state.params[rows, cols] = v

    def check(self) -> None:
        """Invariants, for tests: rows are dense, each Row points at its own entity's row."""
        assert len(self.rows) == self.n
        for i, row in enumerate(self.rows):
            assert row.index == i, (row.index, i)
            assert self.entity[i] == row.entity, (self.entity[i], row.entity)
