"""Prototype demo: a keyboard-controlled character.

W walks (Shift+W runs), S slows down, A / D turn left / right: the keys set the ``speed`` and
``turn`` parameters of a blend space (idle / walk / run) under a turn blend, and root motion moves
the character. Space jumps: a procedural jump clip layered as an ADDITIVE on top of whatever the
legs are doing (``sim.seek`` restarts it). Foot and jump events print (and beep when audio is
available). Headless, a scripted key sequence drives it and the last frame is saved.

``--terrain hills|slope|stairs|flat`` puts the character on that ground with the IK stage
(systems/ik.py, through demos/ik.py): the base follows the surface, the feet plant on it and the
head looks at the camera (its eye, fed to the IK stage every frame). ``--ik off`` keeps the ground
following but skips the solve. Without ``--terrain`` there is no IK and the floor is flat.

    python -m demos.prototype             # window if there is a display
    python -m demos.prototype --headless --seconds 6
    python -m demos.prototype --terrain hills
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from loci_ecs.demos.ik import add_ik_arguments, attach_demo_ik
from loci_ecs.demos.options import add_render_options, size_of
from loci_ecs.demos.sound import beeper

__all__ = ["Prototype", "jump_clip", "add_arguments", "attach_terrain", "run", "main"]

JUMP_SECONDS = 0.9
# headless script: (start s, end s, keys held)
SCRIPT = ((0.0, 1.0, ""), (1.0, 2.5, "w"), (2.5, 3.5, "wa"), (3.5, 4.5, "W"), (4.5, 5.5, "Wd"), (5.5, 99.0, "w"))
JUMPS_AT = (2.0, 4.0)
TERRAIN_RADIUS = 12.0  # metres of terrain around the start (the scripted run stays within about 10 m)


def jump_clip(skeleton, frame_rate: float = 30.0):
    """A standing jump made from the idle pose: crouch, push off, flight (root rises), land, recover.

    Returns a SampledClip whose first and last frames are the idle pose, so as an additive
    (reference = its own first frame) it adds nothing before and after the jump.
    """
    from loci_ecs.math import euler_to_quat, quat_multiply
    from loci_ecs.motion import Marker, SampledClip
    from loci_ecs.procedural import make_cycle

    idle = make_cycle("idle", skeleton, frame_rate=frame_rate)
    n = int(round(JUMP_SECONDS * frame_rate)) + 1
    t = np.linspace(0.0, JUMP_SECONDS, n)
    # crouch depth: down before take-off and after landing, legs tucked a little in flight
    crouch = np.interp(t, [0, 0.25, 0.35, 0.45, 0.6, 0.7, 0.8, 0.9], [0, 1, 0.1, 0.35, 0.35, 0.9, 0.3, 0])
    lift = np.where((t > 0.35) & (t < 0.7), np.sin(np.pi * (t - 0.35) / 0.35), 0.0)
    rot = np.repeat(idle.rotations[:1], n, axis=0).copy()
    root = np.repeat(idle.root_positions[:1], n, axis=0).copy()
    hips = skeleton.rest_offsets[0, 1]
    root[:, 1] += 0.35 * hips * lift - 0.25 * hips * crouch
    bends = {"UpLeg": -55.0, "Leg": 100.0, "Foot": -45.0, "Arm": -40.0, "Spine": 15.0}
    for name, deg in bends.items():
        for side in ("Left", "Right", ""):
            bone = side + name
            if bone in skeleton.names:
                amount = crouch if name != "Arm" else (crouch - lift)
                angles = np.zeros((n, 3))
                angles[:, 0] = deg * amount
                i = skeleton.index(bone)
                rot[:, i] = quat_multiply(rot[:, i], euler_to_quat(angles, "XYZ"))
    markers = [Marker("jump", 0.35, bone="Hips"), Marker("land", 0.7, bone="Hips")]
    return SampledClip(1.0 / frame_rate, rot, root, name="jump", markers=markers)


class Prototype:
    """The controlled character, its input state and its simulation."""

    def __init__(self, sound: bool = False, verbose: bool = True):
        from loci_ecs.animtree import Additive, Blend, BlendSpace1D, Clip, Tree
        from loci_ecs.procedural import humanoid, locomotion_clips
        from loci_ecs.systems.simulation import Simulation

        self.skeleton = humanoid()
        clips = dict(locomotion_clips(self.skeleton))
        clips["jump"] = jump_clip(self.skeleton)
        loco = BlendSpace1D("speed", (Clip("idle"), Clip("walk"), Clip("run")), thresholds=(0.0, 1.4, 3.5))
        steer = Blend((loco, Clip("turn_left"), Clip("turn_right")), weights="turn")
        jump = Clip("jump", loop=False, start=clips["jump"].duration)  # parked at its end: adds nothing
        tree = Tree(Additive(steer, jump, reference="jump", weight=1.0),
                    params={"speed": 0.0, "turn": (1.0, 0.0, 0.0)})
        self.sim = Simulation()
        self.actor = self.sim.spawn_actor(self.skeleton, tree, clips=clips)
        self.keys: set[str] = set()
        self.speed = 0.0
        self.turn = 0.0
        self.time = 0.0
        self.log: list[str] = []
        self.verbose = verbose
        self.beep = beeper() if sound else None
        self.sim.on_event("anim_event", self._on_event)

    def _on_event(self, batch) -> None:
        for ev in batch:
            line = f"{self.sim.time:6.2f}s {ev.name:9s} {ev.bone or ''}"
            self.log.append(line)
            if self.verbose:
                print(line)
            if self.beep is not None:
                self.beep(ev.name)

    def jump(self) -> None:
        self.sim.seek(self.actor, 0.0, clip="jump")

    def step(self, dt: float) -> None:
        running = "W" in self.keys
        target = 3.5 if running else (1.4 if "w" in self.keys else 0.0)
        if "s" in self.keys:
            target = 0.0
        self.speed += np.clip(target - self.speed, -4.0 * dt, 4.0 * dt)
        want = (1.0 if "a" in self.keys else 0.0) - (1.0 if "d" in self.keys else 0.0)
        self.turn += np.clip(want - self.turn, -3.0 * dt, 3.0 * dt)
        x = self.turn * min(self.speed / 1.4, 1.0)
        self.sim.set_param(self.actor, "speed", self.speed)
        self.sim.set_param(self.actor, "turn", (1.0 - abs(x), max(x, 0.0), max(-x, 0.0)))
        self.sim.step(dt)
        self.time += dt

    def scripted_step(self, dt: float) -> None:
        """Headless driver: hold the keys of SCRIPT and press Space at JUMPS_AT."""
        keys = next(k for a, b, k in SCRIPT if a <= self.time < b)
        self.keys = {c.lower() for c in keys} | ({"W"} if "W" in keys else set())
        if any(self.time <= j < self.time + dt for j in JUMPS_AT):
            self.jump()
        self.step(dt)


def _install_keys(proto: Prototype):
    def setup(renderer) -> None:
        key = renderer.pyglet.window.key

        class Keys:
            def on_key_press(self, symbol, modifiers):
                if symbol == key.SPACE:
                    proto.jump()
                    return True  # Space jumps here instead of pausing the viewer
                ch = {key.W: "w", key.A: "a", key.S: "s", key.D: "d"}.get(symbol)
                if ch:
                    proto.keys.add(ch)
                    if ch == "w" and modifiers & key.MOD_SHIFT:
                        proto.keys.add("W")
                return None

            def on_key_release(self, symbol, modifiers):
                ch = {key.W: "w", key.A: "a", key.S: "s", key.D: "d"}.get(symbol)
                if ch:
                    proto.keys.discard(ch)
                    if ch == "w":
                        proto.keys.discard("W")
                return None

        # pyglet holds pushed handlers weakly: keep the object alive as long as the prototype
        proto.key_handler = Keys()
        renderer.window.push_handlers(proto.key_handler)

    return setup


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=None,
                   help="seconds to run (default: headless 6 s of the scripted run; a window until closed)")
    p.add_argument("--fps", type=float, default=30.0)
    add_render_options(p, "prototype")
    p.add_argument("--sound", action="store_true", help="beep on events when audio is available")
    p.add_argument("--quiet", action="store_true", help="do not print events")
    add_ik_arguments(p)


def attach_terrain(proto: Prototype, args: argparse.Namespace, step) -> Any:
    """``--terrain`` / ``--ik`` on ``proto``: the demo IK object (``.ik`` the IK stage, ``.step``
    feeding the renderer's camera eye to it before ``step``, ``.setup`` drawing the terrain), or
    None without ``--terrain``. With no renderer (``--no-render``) the camera point stays where
    the caller puts it (``.ik.camera``)."""
    return attach_demo_ik(proto.sim, args, step, TERRAIN_RADIUS)


def run(args: argparse.Namespace) -> int:
    proto = Prototype(sound=args.sound, verbose=not args.quiet)
    dt = 1.0 / args.fps
    frames = max(1, int(round((6.0 if args.seconds is None else args.seconds) * args.fps)))
    if args.no_render:
        demo_ik = attach_terrain(proto, args, proto.scripted_step)
        step = demo_ik.step if demo_ik else proto.scripted_step
        for _ in range(frames):
            step(dt)
        return 0
    from loci_ecs.systems.render import display_available
    from loci_ecs.systems.render import run_scene

    window = args.window or (not args.headless and display_available())
    step = proto.step if window else proto.scripted_step
    demo_ik = attach_terrain(proto, args, step)
    keys = _install_keys(proto) if window else None

    def setup(renderer) -> None:
        if demo_ik is not None:
            demo_ik.setup(renderer)  # draws the terrain; its step reads renderer.camera.eye from now on
        if keys is not None:
            keys(renderer)

    if window and args.seconds is None:
        frames = 0  # until the window is closed
    return run_scene(proto.sim, step=demo_ik.step if demo_ik else step, frames=frames, dt=dt, headless=not window,
                     out_dir=args.out, every=args.every, title="prototype", follow=0, setup=setup,
                     controls="W walk, Shift+W run, A/D turn, S stop, Space jump", size=size_of(args))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m demos.prototype", description="Keyboard-controlled character.")
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
