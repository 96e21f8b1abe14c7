"""Crowd demo: N procedural humanoids wander a plane, blending idle/walk/run by speed and
turning with root motion; footstep events drive a counter.

``loci-ecs crowd --actors N --seconds S`` runs it. It renders in a window when a display exists,
headless through EGL otherwise (``--headless`` / ``--window`` force either; ``--no-render`` only
simulates), writes ``--out`` PNGs when headless, and prints a per-frame timing summary.
Pass ``--clips DIR`` to use a folder of BVH clips instead (see README).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from loci_ecs.demos.options import add_render_options, headless_choice
from loci_ecs.demos.sound import beeper

__all__ = ["Crowd", "build_crowd", "add_arguments", "run"]

GAITS = (0.0, 1.0, 2.0)  # the "speed" parameter's blend-space points: idle, walk, run


def crowd_tree():
    """``speed`` (0 idle, 1 walk, 2 run) picks the gait in a 1-D blend space; ``turn`` weights
    straight / left / right. Gait levels rather than m/s, so BVH folders in any unit work."""
    from loci_ecs.animtree import Blend, BlendSpace1D, Clip, Tree

    loco = BlendSpace1D("speed", (Clip("idle", start="phase"), Clip("walk", start="phase"), Clip("run", start="phase")),
                        thresholds=GAITS)
    return Tree(Blend((loco, Clip("turn_left", start="phase"), Clip("turn_right", start="phase")), weights="turn"),
                params={"speed": 1.0, "phase": 0.0, "turn": (1.0, 0.0, 0.0)})


class Crowd:
    """The crowd's simulation plus its wandering behaviour (vectorised over the bank)."""

    def __init__(self, n_actors: int, seed: int = 0, radius: float | None = None, clips_dir=None,
                 sound: bool = False):
        from loci_ecs.demos.content import locomotion
        from loci_ecs.systems.simulation import Simulation

        self.rng = np.random.default_rng(seed)
        content = locomotion(clips_dir)
        self.skeleton = content.skeleton
        self.clips = content.clips
        self.sources = content.sources
        self.sim = Simulation()
        # real takes do not loop cleanly: cross-fade their seams when packing (procedural cycles do loop)
        real = clips_dir is not None
        self.sim.add_clips(self.skeleton, self.clips, loop_seams=real, floor_contact=real)
        tree = crowd_tree()
        self.radius = radius or max(4.0, 0.9 * np.sqrt(n_actors)) * content.scale
        dur = self.clips["walk"].duration
        r = self.radius * np.sqrt(self.rng.uniform(size=n_actors))
        a = self.rng.uniform(-np.pi, np.pi, n_actors)
        self.sim.spawn_actors(self.skeleton, tree, n_actors, positions=np.stack([r * np.cos(a), r * np.sin(a)], 1),
                              headings=self.rng.uniform(-np.pi, np.pi, n_actors),
                              params={"speed": self.rng.uniform(0.0, 2.0, n_actors),
                                      "phase": self.rng.uniform(0, dur, n_actors)})
        self.footsteps = 0
        self.beep = beeper() if sound else None
        self.sim.on_event("foot_down", self._on_footstep)
        self._next_change = np.zeros(0)
        self.time = 0.0

    def _on_footstep(self, batch) -> None:
        self.footsteps += len(batch)
        if self.beep is not None and len(batch):
            self.beep("foot_down")  # one tick per step (frame), not one per foot: crowds are loud

    def steer(self, dt: float) -> None:
        """Every few seconds an actor picks a new speed and turn; actors far out turn back home."""
        for bank in self.sim.banks:
            n = bank.n
            if self._next_change.size != n:
                self._next_change = self.rng.uniform(0, 4, n)
            self._next_change -= dt
            due = np.nonzero(self._next_change <= 0)[0]
            params = bank.state.params
            if due.size:
                params[due, bank.template.param_slice("speed")] = self.rng.choice(
                    [0.0, 0.7, 1.0, 1.0, 1.5, 2.0], size=(due.size, 1))
                self._next_change[due] = self.rng.uniform(2, 6, due.size)
                x = self.rng.uniform(-1, 1, due.size) * (self.rng.uniform(size=due.size) < 0.6)
                params[due, bank.template.param_slice("turn")] = np.stack(
                    [1 - np.abs(x), np.maximum(x, 0), np.maximum(-x, 0)], 1)
            # homing: actors outside the radius turn towards the centre
            pos = bank.position[:n]
            far = np.nonzero(pos[:, 0] ** 2 + pos[:, 2] ** 2 > self.radius**2)[0]
            if far.size:
                want = np.arctan2(-pos[far, 0], -pos[far, 2])
                err = (want - bank.heading[far] + np.pi) % (2 * np.pi) - np.pi
                x = np.clip(err, -1, 1)
                params[far, bank.template.param_slice("turn")] = np.stack(
                    [1 - np.abs(x), np.maximum(x, 0), np.maximum(-x, 0)], 1)

    def step(self, dt: float) -> None:
        self.steer(dt)
        self.sim.step(dt)
        self.time += dt


def build_crowd(n_actors: int, seed: int = 0, clips_dir=None, sound: bool = False) -> Crowd:
    return Crowd(n_actors, seed, clips_dir=clips_dir, sound=sound)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--actors", type=int, default=200, help="number of actors (default 200)")
    p.add_argument("--seconds", type=float, default=10.0, help="simulated seconds (default 10)")
    p.add_argument("--fps", type=float, default=60.0, help="simulation rate (default 60)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--clips", type=Path, default=None,
                   help="folder of BVH clips (idle/walk/run/turn by file name) instead of the procedural set")
    add_render_options(p, "crowd")
    p.add_argument("--sound", action="store_true", help="tick on footsteps when audio is available")
    p.add_argument("--screenshot", type=Path, default=None, help="headless: also save the last frame to this PNG")
    p.add_argument("--width", type=int, default=1280)
    p.add_argument("--height", type=int, default=720)


def _summary(frame_ms: list[float], crowd: Crowd, label: str) -> None:
    a = np.asarray(frame_ms)
    print(f"{label}: {len(a)} frames, {crowd.sim.n_actors} actors, sim time {crowd.time:.2f} s")
    if a.size:
        print(f"  frame ms: median {np.median(a):.3f}  p90 {np.percentile(a, 90):.3f}  max {a.max():.3f}")
    print(f"  footsteps: {crowd.footsteps}")


def run(args: argparse.Namespace) -> int:
    if args.actors < 1 or args.seconds <= 0 or args.fps <= 0:
        print("crowd: --actors, --seconds and --fps must be positive", file=sys.stderr)
        return 2
    try:
        crowd = build_crowd(args.actors, args.seed, args.clips, sound=args.sound)
    except (FileNotFoundError, ValueError) as err:
        print(f"crowd: {err}", file=sys.stderr)
        return 1
    if args.clips:
        for role, src in crowd.sources.items():
            print(f"crowd: {role:10s} <- {src}")
    dt = 1.0 / args.fps
    frames = max(1, int(round(args.seconds * args.fps)))
    if not args.no_render:
        try:
            from loci_ecs.systems.render import run_scene
        except ImportError as exc:  # renderer not available in this install
            print(f"crowd: rendering unavailable ({exc}); simulating only", file=sys.stderr)
        else:
            rc = run_scene(crowd.sim, step=crowd.step, frames=frames, dt=dt, headless=headless_choice(args),
                           out_dir=args.out, every=args.every,
                           size=(args.width, args.height), title="loci-ecs crowd",
                           on_finish=lambda ms: _summary(ms, crowd, "crowd"), zoom=0.6)
            pngs = sorted(Path(args.out).glob("frame_*.png"))
            if rc == 0 and args.screenshot is not None and pngs:
                args.screenshot.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(pngs[-1], args.screenshot)
                print(f"crowd: screenshot {args.screenshot}")
            if rc == 0 or args.headless or args.window:
                return rc
            # auto mode and no OpenGL here at all: the crowd still runs, just without pictures
            print("crowd: no renderer could start; simulating only", file=sys.stderr)
    frame_ms = []
    for _ in range(frames):
        t0 = time.perf_counter()
        crowd.step(dt)
        frame_ms.append((time.perf_counter() - t0) * 1e3)
    _summary(frame_ms, crowd, "crowd (simulation only)")
    return 0
