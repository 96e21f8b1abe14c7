"""Events demo: the smallest useful anim-event subscriber. Copy this file to start your own.

Markers on clips (authored, scripted, or detected foot contacts on mocap) fire when a playhead
passes them; handlers get one batch per event name per step: ``batch.entity``, ``batch.time``
arrays for crowds, or ``for ev in batch`` (entity, name, time, bone, payload, clip) for one actor.

    python -m demos.events                  # procedural walker
    python -m demos.events --clip FILE.bvh  # a BVH: foot_down/foot_up detected automatically
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import loci_ecs as loci
from loci_ecs.demos.options import add_render_options, headless_choice, size_of
from loci_ecs.animtree import Clip, Tree

__all__ = ["build", "add_arguments", "run", "main"]


def build(clip_path: Path | None = None, verbose: bool = True):
    """A simulation with one walker whose footsteps print; returns (sim, counts)."""
    if clip_path is None:
        from loci_ecs.procedural import humanoid, locomotion_clips

        skeleton = humanoid()
        clips = {"walk": locomotion_clips(skeleton)["walk"]}
    else:  # a BVH take has no markers: the simulation detects foot contacts when it registers it
        mocap = loci.load_bvh(clip_path, scale="auto")
        skeleton, clips = mocap.skeleton, {"walk": mocap.clip}

    sim = loci.Simulation()
    real = clip_path is not None  # a take's loop seam is cross-faded, its planted feet kept off the floor
    sim.add_clips(skeleton, clips, loop_seams=real, floor_contact=real, pin_feet=real)
    sim.spawn_actor(skeleton, Tree(Clip("walk")))
    counts: dict[str, int] = {}

    @sim.on_event("foot_down")
    def on_foot_down(batch):  # one call per step with every actor's footsteps
        for ev in batch:
            counts[ev.bone] = counts.get(ev.bone, 0) + 1
            if verbose:
                print(f"t={sim.time:5.2f}s  actor {ev.entity}  {ev.bone} down (clip time {ev.time:.2f}s)")

    return sim, counts


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--clip", type=Path, default=None, help="a BVH file to play instead of the procedural walk")
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--fps", type=float, default=30.0)
    add_render_options(p, "events")


def run(args: argparse.Namespace) -> int:
    try:
        sim, counts = build(args.clip)
    except (OSError, ValueError) as err:
        print(f"events: {err}", file=sys.stderr)
        return 1
    frames = max(1, int(round(args.seconds * args.fps)))
    dt = 1.0 / args.fps
    if args.no_render:
        for _ in range(frames):
            sim.step(dt)
        rc = 0
    else:
        from loci_ecs.systems.render import run_scene

        rc = run_scene(sim, frames=frames, dt=dt, headless=headless_choice(args), out_dir=args.out,
                       every=args.every, title="events", follow=0, size=size_of(args))
    print(f"footsteps per foot: {counts}")
    return rc


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m demos.events", description="Subscribe to anim events.")
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
