"""``loci-ecs script FILE.xml --clips DIR``: run an XML actor script, with hot reload.

The script is polled once per frame (:class:`loci_ecs.script.ScriptWatcher`): saving the file
re-applies it on the next frame (the actors are respawned from the new version where they
stood); a broken edit prints its error and the last good version keeps playing.
``--cycle SECONDS`` walks through the script's activities, crossfading by each one's fade.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from loci_ecs.demos.options import add_render_options, headless_choice, size_of

__all__ = ["ScriptRunner", "add_arguments", "run"]


class ScriptRunner:
    """Actors driven by one hot-reloaded script inside a Simulation."""

    def __init__(self, path: str | Path, search_paths=(), actors: int = 1, spacing: float = 2.5,
                 activity: str | None = None, cycle: float = 0.0, stream=sys.stderr):
        from loci_ecs.script import ScriptWatcher
        from loci_ecs.systems.simulation import Simulation

        # the first load's error is raised (and printed once, by the caller); later ones are printed
        self.watcher = ScriptWatcher(path, search_paths=tuple(search_paths), stream=None)
        self.script = self.watcher.poll()
        if self.script is None:  # the first load failed: there is no good version to play
            raise self.watcher.last_error
        self.watcher.stream = stream
        self.sim = Simulation()
        self.n = int(actors)
        self.spacing = float(spacing)
        self.activity = activity
        self.cycle = float(cycle)
        self.entities: list[int] = []
        self.events: dict[str, int] = {}
        self.sim.on_event("anim_event", self._count)
        self._clock = 0.0
        self._spawn()

    def _count(self, batch) -> None:
        self.events[batch.name] = self.events.get(batch.name, 0) + len(batch)

    def _spawn(self, keep=None) -> None:
        keep = keep or [((i - (self.n - 1) / 2) * self.spacing, 0.0, 0.0, 0.0) for i in range(self.n)]
        self.entities = [self.sim.spawn_script(self.script, activity=self.activity, position=p[:3], heading=p[3])
                         for p in keep]

    def reload(self, script) -> None:
        """Replace every actor by one made from ``script``, where the old one stood."""
        keep = []
        for e in self.entities:
            tr = self.sim.transform(e)
            keep.append((*tr.position, tr.heading))
            self.sim.despawn(e)
        self.script = script
        self._spawn(keep)

    def step(self, dt: float) -> None:
        new = self.watcher.poll()
        if new is not None:
            self.reload(new)
        if self.cycle > 0:
            self._clock += dt
            if self._clock >= self.cycle:
                self._clock = 0.0
                names = list(self.script.activities)
                for e in self.entities:
                    current = self.sim.activity(e)
                    self.sim.set_activity(e, names[(names.index(current) + 1) % len(names)])
        self.sim.step(dt)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", type=Path, help="the XML actor script")
    p.add_argument("--clips", type=Path, action="append", default=[], help="folder to search for clips (repeatable)")
    p.add_argument("--actors", type=int, default=1)
    p.add_argument("--activity", default=None, help="starting activity (default: the script's)")
    p.add_argument("--cycle", type=float, default=0.0, help="switch to the next activity every SECONDS")
    p.add_argument("--seconds", type=float, default=10.0, help="headless: seconds to run")
    p.add_argument("--fps", type=float, default=30.0)
    add_render_options(p, "script")


def run(args: argparse.Namespace, title: str = "loci-ecs script") -> int:
    from loci_ecs.script import ScriptError

    try:
        runner = ScriptRunner(args.file, args.clips, actors=args.actors, activity=args.activity, cycle=args.cycle)
    except (ScriptError, OSError) as err:
        print(f"{title}: {err}", file=sys.stderr)
        return 1
    dt = 1.0 / args.fps
    frames = max(1, int(round(args.seconds * args.fps)))

    def summary(_ms) -> None:
        reloads = runner.watcher.reloads - 1  # the first load is not a reload
        print(f"{title}: {runner.sim.frame} frames" + (f", {reloads} reload(s)" if reloads > 0 else "")
              + f", events {runner.events}")

    if not args.no_render:
        from loci_ecs.systems.render import run_scene

        return run_scene(runner.sim, step=runner.step, frames=frames, dt=dt, headless=headless_choice(args),
                         out_dir=args.out,
                         every=args.every, title=title, on_finish=summary, follow=0 if args.actors == 1 else None,
                         size=size_of(args))
    for _ in range(frames):
        runner.step(dt)
    summary(None)
    return 0
