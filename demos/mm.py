"""``loci-ecs mm ACTION``: motion-matching tools and demos.

- ``mm build DIR -o db.npz [--scheduler ADDRESS]``: build a database from BVH files. The clips'
  features are computed in a local process pool (default), serially (``--scheduler serial``) or
  on a Dask cluster (``--scheduler tcp://host:8786``); see :func:`loci_ecs.matching.build_database`.
  Prints a one-line summary and the file written.
- ``mm prototype``: a keyboard-driven character whose every frame comes from motion matching
  (no blend tree). W walks, Shift+W runs, S stops, A / D turn the desired facing left / right;
  the keys set the actor's ``desired_velocity`` / ``desired_yaw`` fields and the matching stage
  (:mod:`loci_ecs.systems.matching`) picks the frames. Headless, a scripted key sequence drives it.
- ``mm crowd``: ``--actors`` agents, each walking to a random goal in a square arena by motion
  matching; a goal is redrawn when its agent arrives. Prints arrivals per second at the end.

Both draw through :func:`loci_ecs.systems.render.run_scene` (a window when a display exists,
``--headless`` writes PNGs, ``--no-render`` only simulates) and use the procedural locomotion
database unless ``--database db.npz`` names one built from the same procedural skeleton.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from loci_ecs.demos.options import add_render_options
from loci_ecs.errors import LociError, LociValueError

__all__ = ["MMPrototype", "MMCrowd", "procedural_content", "add_arguments", "run"]

WALK, RUN = 1.4, 3.5
TURN_RATE = 2.0  # rad/s of desired facing while A or D is held
# headless script: (start s, end s, keys held); "W" is Shift+W
SCRIPT = ((0.0, 0.8, ""), (0.8, 3.0, "w"), (3.0, 4.5, "wa"), (4.5, 6.0, "W"), (6.0, 7.0, "Wd"), (7.0, 8.0, "w"),
          (8.0, 9.0, "s"), (9.0, 99.0, "w"))


def procedural_content(database: str | Path | None = None):
    """(skeleton, clips, database) for the demos: the procedural humanoid and its locomotion cycles,
    with their database built here (serially, about a second) or loaded from ``database``.

    The trajectory positions weigh double: the procedural cycles have no start clips, so from
    idle only the trajectory can outweigh the standing pose's feet; with weight 1 a start takes
    0.9 s, with 2 it takes 0.35 s (and the 1 s tracking error of the procedural paths halves).
    On the ACCAD takes, which have starts, weight 2 made turns worse, so the library keeps 1."""
    from loci_ecs.matching import MatchingDatabase, build_database
    from loci_ecs.procedural import humanoid, locomotion_clips

    skeleton = humanoid()
    clips = locomotion_clips(skeleton)
    if database is not None:
        db = MatchingDatabase.load(database)
    else:
        db = build_database(clips, skeleton, scheduler="serial", weights={"trajectory_position": 2.0})
    return skeleton, clips, db


class MMPrototype:
    """One keyboard-driven motion-matching character and its simulation.

    keys : the held keys ("w", "a", "s", "d"; "W" while Shift+W); speed, yaw : the desired speed
    (m/s, eased) and facing (rad) the keys made; log : footstep lines.
    """

    def __init__(self, database: str | Path | None = None, verbose: bool = True):
        from loci_ecs.systems.matching import attach_motion_matching
        from loci_ecs.systems.simulation import Simulation

        self.skeleton, clips, db = procedural_content(database)
        self.sim = Simulation()
        self.mm = attach_motion_matching(self.sim, db, self.skeleton, clips)
        self.actor = int(self.mm.spawn(1)[0])
        self.keys: set[str] = set()
        self.speed = 0.0
        self.yaw = 0.0
        self.time = 0.0
        self.log: list[str] = []
        self.verbose = verbose
        self.key_handler: Any = None  # the window's key handler object (install_keys)
        self.sim.on_event("foot_down", self._on_step)   # the playing clip's own footstep markers

    def _on_step(self, batch) -> None:
        for event in batch.for_entity(self.actor):
            line = f"{self.sim.time:6.2f}s foot_down {event.bone or '?'} ({event.clip})"
            self.log.append(line)
            if self.verbose:
                print(line)

    def step(self, dt: float) -> None:
        target = RUN if "W" in self.keys else (WALK if "w" in self.keys else 0.0)
        if "s" in self.keys:
            target = 0.0
        self.speed += float(np.clip(target - self.speed, -4.0 * dt, 4.0 * dt))
        self.yaw += TURN_RATE * dt * (("a" in self.keys) - ("d" in self.keys))
        self.yaw = float(np.angle(np.exp(1j * self.yaw)))
        self.sim.field(self.actor, "desired_velocity")[:] = (self.speed * np.sin(self.yaw),
                                                              self.speed * np.cos(self.yaw))
        self.sim.field(self.actor, "desired_yaw")[...] = self.yaw
        self.sim.step(dt)
        self.time += dt

    def scripted_step(self, dt: float) -> None:
        """Headless driver: hold the keys of SCRIPT."""
        keys = next(k for a, b, k in SCRIPT if a <= self.time < b)
        self.keys = {c.lower() for c in keys} | ({"W"} if "W" in keys else set())
        self.step(dt)

    def position(self) -> np.ndarray:
        """(3,) float64 -- the character's world position."""
        return self.sim.actor(self.actor).bank.position[self.sim.actor(self.actor).index].copy()


def install_keys(proto: MMPrototype):
    """``run_scene`` setup: WASD + Shift handlers pushed onto the window (above the viewer's)."""
    def setup(renderer) -> None:
        key = renderer.pyglet.window.key
        names = {key.W: "w", key.A: "a", key.S: "s", key.D: "d"}

        class Keys:
            def on_key_press(self, symbol, modifiers):
                ch = names.get(symbol)
                if ch:
                    proto.keys.add(ch)
                    if ch == "w" and modifiers & key.MOD_SHIFT:
                        proto.keys.add("W")
                    return True
                return None

            def on_key_release(self, symbol, modifiers):
                ch = names.get(symbol)
                if ch:
                    proto.keys.discard(ch)
                    if ch == "w":
                        proto.keys.discard("W")
                    return True
                return None

        # pyglet holds pushed handlers' bound methods weakly: keep the object alive with the demo
        proto.key_handler = Keys()
        renderer.window.push_handlers(proto.key_handler)

    return setup


class MMCrowd:
    """``n`` motion-matching agents walking to random goals in a ``size`` m square; a goal is
    redrawn when its agent comes within ``arrive`` m. goals : (n, 2) ; arrivals : count so far."""

    def __init__(self, n: int, size: float = 20.0, seed: int = 0, database: str | Path | None = None,
                 speed: float = WALK, arrive: float = 0.6):
        from loci_ecs.systems.matching import attach_motion_matching
        from loci_ecs.systems.simulation import Simulation

        if int(n) < 1:
            raise LociValueError(f"Expected at least one agent, got {n!r}.")
        self.rng = np.random.default_rng(seed)
        self.size, self.speed, self.arrive = float(size), float(speed), float(arrive)
        self.skeleton, clips, db = procedural_content(database)
        self.sim = Simulation()
        self.mm = attach_motion_matching(self.sim, db, self.skeleton, clips)
        half = self.size / 2
        start = self.rng.uniform(-half, half, (n, 2))
        self.goals = self.rng.uniform(-half, half, (n, 2))
        d = self.goals - start
        self.ids = self.mm.spawn(n, positions=start, headings=np.arctan2(d[:, 0], d[:, 1]))
        self.bank = self.sim.actor(int(self.ids[0])).bank
        self.arrivals = 0
        self.time = 0.0

    def steer(self) -> None:
        """Desired velocity towards each goal (slowing inside 1.5 m), facing along it; new goals on arrival."""
        b = self.bank
        n = b.n
        xz = b.position[:n][:, [0, 2]]
        d = self.goals[:n] - xz
        dist = np.linalg.norm(d, axis=1)
        done = dist < self.arrive
        if done.any():
            half = self.size / 2
            self.goals[:n][done] = self.rng.uniform(-half, half, (int(done.sum()), 2))
            self.arrivals += int(done.sum())
            d = self.goals[:n] - xz
            dist = np.linalg.norm(d, axis=1)
        speed = self.speed * np.minimum(dist / 1.5, 1.0)
        direction = d / np.maximum(dist, 1e-9)[:, None]
        b.field("desired_velocity")[:] = direction * speed[:, None]
        b.field("desired_yaw")[:] = np.arctan2(direction[:, 0], direction[:, 1])

    def step(self, dt: float) -> None:
        self.steer()
        self.sim.step(dt)
        self.time += dt


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    b = sub.add_parser("build", help="build a database .npz from a folder (or glob) of BVH files")
    b.add_argument("source", help="a folder of .bvh files, or a glob pattern")
    b.add_argument("-o", "--output", required=True, help="the .npz to write")
    b.add_argument("--scheduler", default=None,
                   help="'serial', or a Dask scheduler address (default: a local process pool)")
    b.add_argument("--workers", type=int, default=None, help="process-pool size (default: the CPU count)")
    p = sub.add_parser("prototype", help="a WASD + Shift character driven by motion matching")
    p.add_argument("--seconds", type=float, default=10.0, help="headless: seconds of the scripted run")
    p.add_argument("--fps", type=float, default=60.0)
    p.add_argument("--database", default=None, help="a database .npz of the procedural skeleton")
    p.add_argument("--quiet", action="store_true", help="do not print footsteps")
    add_render_options(p, "mm_prototype")
    c = sub.add_parser("crowd", help="agents walking to random goals by motion matching")
    c.add_argument("--actors", type=int, default=100)
    c.add_argument("--size", type=float, default=None, help="arena side in m (default: grows with --actors)")
    c.add_argument("--seconds", type=float, default=10.0, help="headless / --no-render: seconds to run")
    c.add_argument("--fps", type=float, default=60.0)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--database", default=None, help="a database .npz of the procedural skeleton")
    add_render_options(c, "mm_crowd")


def _build(args: argparse.Namespace) -> int:
    from loci_ecs.matching import build_database

    t = time.perf_counter()
    try:
        db = build_database(args.source, scheduler=args.scheduler, max_workers=args.workers)
        path = db.save(Path(args.output))
    except (LociError, OSError) as exc:
        print(f"loci-ecs mm build: {exc}", file=sys.stderr)
        return 1
    print(f"{db!r} in {time.perf_counter() - t:.1f} s -> {path}")
    return 0


def _scene(args: argparse.Namespace, sim: Any, step, scripted, title: str, **kw: Any) -> int:
    dt = 1.0 / args.fps
    frames = max(1, int(round(args.seconds * args.fps)))
    if args.no_render:
        for _ in range(frames):
            scripted(dt)
        return 0
    from loci_ecs.systems.render import display_available, run_scene

    window = args.window or (not args.headless and display_available())
    return run_scene(sim, step=step if window else scripted, frames=frames, dt=dt, headless=not window,
                     out_dir=args.out, every=args.every, title=title, **kw)


def run(args: argparse.Namespace) -> int:
    if args.action == "build":
        return _build(args)
    if args.fps <= 0 or args.seconds <= 0:
        print(f"loci-ecs mm {args.action}: --fps and --seconds must be > 0", file=sys.stderr)
        return 2
    try:
        if args.action == "prototype":
            proto = MMPrototype(args.database, verbose=not args.quiet)
            window = args.window or (not args.headless and not args.no_render and _has_display())
            return _scene(args, proto.sim, proto.step, proto.scripted_step, "mm prototype", follow=0,
                          setup=install_keys(proto) if window else None)
        if args.actors < 1:
            print("loci-ecs mm crowd: --actors must be >= 1", file=sys.stderr)
            return 2
        size = args.size if args.size is not None else max(10.0, 2.0 * float(np.sqrt(args.actors)))
        crowd = MMCrowd(args.actors, size=size, seed=args.seed, database=args.database)
        t0 = time.perf_counter()
        rc = _scene(args, crowd.sim, crowd.step, crowd.step, "mm crowd")
        wall = time.perf_counter() - t0
        print(f"mm crowd: {args.actors} agents, {crowd.arrivals} arrivals in {crowd.time:.1f} s simulated "
              f"({crowd.arrivals / max(crowd.time, 1e-9):.2f}/s), {wall:.1f} s wall")
        return rc
    except (LociError, OSError) as exc:
        print(f"loci-ecs mm {args.action}: {exc}", file=sys.stderr)
        return 1


def _has_display() -> bool:
    from loci_ecs.systems.render import display_available

    return display_available()
