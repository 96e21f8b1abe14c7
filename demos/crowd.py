"""Crowd demo: N procedural humanoids steer through a scene with ORCA, blending idle/walk/run by
speed and turning with root motion; footstep events drive a counter.

``loci-ecs crowd --actors N --seconds S [--scenario wander|circle|crossing|bottleneck]`` runs it. It renders in a window when a display exists,
headless through EGL otherwise (``--headless`` / ``--window`` force either; ``--no-render`` only
simulates), writes ``--out`` PNGs when headless, and prints a per-frame timing summary.
Pass ``--clips DIR`` to use a folder of BVH clips instead (see README). ``--character model.glb``
makes every actor that glTF character, skinned on the GPU: the locomotion clips are retargeted
onto its skin (:meth:`loci_ecs.character.SkinnedCharacter.retarget`); a skin no humanoid table
fits (e.g. the Fox) plays its own animations, given roles by their names. ``--draw`` picks mesh,
bones or both.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from loci_ecs.demos.ik import add_ik_arguments, attach_demo_ik
from loci_ecs.demos.options import add_render_options, headless_choice
from loci_ecs.demos.sound import beeper

__all__ = ["SCENARIOS", "Crowd", "build_crowd", "add_arguments", "run"]

GAITS = (0.0, 1.0, 2.0)  # the "speed" parameter's blend-space points: idle, walk, run


def crowd_tree():
    """``speed`` (0 idle, 1 walk, 2 run) picks the gait in a 1-D blend space; ``turn`` weights
    straight / left / right. Gait levels rather than m/s, so BVH folders in any unit work."""
    from loci_ecs.animtree import Blend, BlendSpace1D, Clip, Tree

    loco = BlendSpace1D("speed", (Clip("idle", start="phase"), Clip("walk", start="phase"), Clip("run", start="phase")),
                        thresholds=GAITS)
    return Tree(Blend((loco, Clip("turn_left", start="phase"), Clip("turn_right", start="phase")), weights="turn"),
                params={"speed": 1.0, "phase": 0.0, "turn": (1.0, 0.0, 0.0)})


SCENARIOS = ("wander", "circle", "crossing", "bottleneck")


def character_clips(character, content) -> tuple[dict, str]:
    """The crowd's roles (idle, walk, run, turn_left, turn_right) on ``character``'s skin: the
    locomotion clips retargeted onto it, or, for a skin no humanoid convention fits, the
    character's own animations given roles by name (missing roles fall back to walk / any)."""
    from loci_ecs.demos.content import ROLES, role_of
    from loci_ecs.errors import LociLookupError

    try:
        return character.retarget(content.skeleton, content.clips), "retargeted " + next(iter(content.sources.values()))
    except (LociLookupError, LookupError):
        pass
    own = dict(character.clips)
    if not own:
        raise LociLookupError("The character fits no humanoid convention and has no animations of its own.")
    clips = {}
    for name, clip in own.items():
        role = role_of(name) or ("idle" if name.lower() in ("survey", "look", "idle") else None)
        if role is not None and role not in clips:
            clips[role] = clip
    first = next(iter(own.values()))
    for role in ROLES:
        if role not in clips:
            clips[role] = clips.get("walk", clips.get("run", first))
    return clips, "the file's own animations"


class Crowd:
    """The crowd's simulation with ORCA steering (:func:`loci_ecs.systems.steering.attach_steering`).

    scenario : "wander" (random goals, redrawn on arrival), "circle" (everyone to the antipode),
    "crossing" (two blocks crossing at right angles) or "bottleneck" (a doorway in a wall).
    Lengths and speeds are scaled by the clips' size (``content.scale``), so BVH folders in
    centimetres steer the same crowd.
    """

    def __init__(self, n_actors: int, seed: int = 0, radius: float | None = None, clips_dir=None,
                 sound: bool = False, scenario: str = "wander", character=None):
        from loci_ecs import steering as st
        from loci_ecs.demos.content import locomotion
        from loci_ecs.systems.simulation import Simulation
        from loci_ecs.systems.steering import Gaits, attach_steering

        if scenario not in SCENARIOS:
            raise ValueError(f"Unknown scenario {scenario!r}; pick one of {list(SCENARIOS)}.")
        self.rng = np.random.default_rng(seed)
        content = locomotion(clips_dir)
        self.skeleton = content.skeleton
        self.clips = content.clips
        self.sources = content.sources
        self.scenario_name = scenario
        self.character = None
        scale = float(content.scale)
        if character is not None:
            from loci_ecs.contacts import skeleton_size

            self.character = character
            self.clips, how = character_clips(character, content)
            self.skeleton = character.skeleton
            self.sources = {role: how for role in self.clips}
            scale = skeleton_size(character.skeleton) / 1.75
        k = self.scale = scale
        if scenario == "circle":
            sc = st.circle(n_actors)
            sc.position = sc.position + self.rng.uniform(-0.05, 0.05, sc.position.shape)  # break the symmetry
        elif scenario == "crossing":
            sc = st.crossing(max(1, n_actors // 2), spacing=1.5, seed=seed)
        elif scenario == "bottleneck":
            sc = st.bottleneck(n_actors, seed=seed)
        else:
            sc = st.wander(n_actors, density=0.15, seed=seed)
            sc.pref_speed = self.rng.uniform(0.9, 1.5, sc.n)
        self.scenario = sc
        flow = None
        if sc.flow is not None:
            flow = st.FlowField(sc.flow.origin * k, sc.flow.cell_size * k, sc.flow.direction)
        self.sim = Simulation(adaptive_threads=True)  # with --threads 2+: one thread while a core is taken
        # real takes do not loop cleanly: cross-fade their seams when packing (procedural cycles do loop)
        real = clips_dir is not None
        self.sim.add_clips(self.skeleton, self.clips, loop_seams=real, floor_contact=real, pin_feet=real)
        self.steering = attach_steering(
            self.sim, obstacles=[np.asarray(p) * k for p in sc.obstacles], flow=flow,
            gaits=Gaits(min_speed=0.05 * k), radius=float(sc.radius[0]) * k, neighbour_dist=sc.neighbour_dist * k,
            k=sc.k, margin=0.05 * k, max_correction_speed=0.05 * k, max_lag=0.15 * k)
        self.sim.add_field("arrived_at", (), np.float64, default=np.nan)
        self.sim.add_field("gate_side", (), np.float64, default=-1.0)
        self.radius = radius or float(np.abs(sc.position).max()) * k
        position = sc.position * k
        goal = sc.goal * k
        heading = np.arctan2(goal[:, 0] - position[:, 0], goal[:, 1] - position[:, 1])
        fields = {"steer_goal": goal, "steer_pref_speed": sc.pref_speed * k, "steer_max_speed": sc.max_speed * k,
                  "steer_radius": sc.radius * k}
        if sc.gate is not None:
            gx, gz, nx, nz = sc.gate
            fields["gate_side"] = np.sign((sc.position[:, 0] - gx) * nx + (sc.position[:, 1] - gz) * nz)
        dur = self.clips["walk"].duration
        spawn = dict(positions=position, headings=heading, fields=fields,
                     params={"speed": 0.0, "phase": self.rng.uniform(0, dur, sc.n)})
        if self.character is not None:
            from loci_ecs.systems.skinning import spawn_characters

            spawn_characters(self.sim, self.character, crowd_tree(), sc.n, clips=self.clips, **spawn)
        else:
            self.sim.spawn_actors(self.skeleton, crowd_tree(), sc.n, **spawn)
        self.footsteps = 0
        self.goals_reached = 0
        self.gate_times: list[float] = []
        self.completed_at: float | None = None
        self.beep = beeper() if sound else None
        self.sim.on_event("foot_down", self._on_footstep)
        self.time = 0.0

    def _on_footstep(self, batch) -> None:
        self.footsteps += len(batch)
        if self.beep is not None and len(batch):
            self.beep("foot_down")  # one tick per step (frame), not one per foot: crowds are loud

    def _after_step(self) -> None:
        """Arrivals, wander goals redrawn, gate crossings (vectorised over each bank)."""
        sc = self.scenario
        k = self.scale
        done = True
        for bank in self.sim.banks:
            n = bank.n
            xz = bank.position[:n][:, [0, 2]]
            goal = bank.field("steer_goal")
            close = np.sum((xz - goal) ** 2, axis=1) < (bank.field("steer_radius")) ** 2
            arrived = bank.field("arrived_at")
            arrived[close & np.isnan(arrived)] = self.time
            if sc.wander_box is not None and close.any():
                self.goals_reached += int(close.sum())
                x0, z0, x1, z1 = (v * k for v in sc.wander_box)
                goal[close] = self.rng.uniform((x0, z0), (x1, z1), (int(close.sum()), 2))
            done = done and not np.isnan(arrived).any()
            if sc.gate is not None:
                gx, gz, nx, nz = sc.gate
                side = np.sign((xz[:, 0] - gx * k) * nx + (xz[:, 1] - gz * k) * nz)
                crossed = (bank.field("gate_side") < 0) & (side >= 0)
                self.gate_times.extend([self.time] * int(crossed.sum()))
                bank.field("gate_side")[:] = np.where(side >= 0, 1.0, -1.0)
        if done and sc.wander_box is None and self.completed_at is None:
            self.completed_at = self.time

    def step(self, dt: float) -> None:
        self.sim.step(dt)
        self.time += dt
        self._after_step()

    def report(self) -> list[str]:
        """Time to complete / throughput and reconciliation, as lines to print."""
        lines = []
        n = self.sim.n_actors
        if self.scenario.wander_box is not None:
            rate = 60.0 * self.goals_reached / self.time if self.time else 0.0
            lines.append(f"  wander: {self.goals_reached} goals reached in {self.time:.1f} s ({rate:.1f} per minute)")
        elif self.completed_at is not None:
            lines.append(f"  {self.scenario_name}: all {n} actors arrived after {self.completed_at:.2f} s")
        else:
            arrived = sum(int(np.count_nonzero(~np.isnan(b.field("arrived_at")))) for b in self.sim.banks)
            lines.append(f"  {self.scenario_name}: {arrived} of {n} actors arrived within {self.time:.2f} s")
        if self.scenario.gate is not None:
            g = np.asarray(self.gate_times)
            if g.size >= 2:
                lines.append(f"  doorway: {g.size} passed, {(g.size - 1) / (g[-1] - g[0]):.2f} per second "
                             f"(first {g[0]:.1f} s, last {g[-1]:.1f} s)")
            else:
                lines.append(f"  doorway: {g.size} passed")
        c = self.steering.corrections
        lines.append(f"  reconciliation: mean {c.mean_mm:.3f} mm, max {c.max_mm:.3f} mm per actor per frame "
                     f"(bound {1e3 * self.steering.reconcile.params.values[1] / 60:.3f} mm at 60 fps)")
        return lines


def build_crowd(n_actors: int, seed: int = 0, clips_dir=None, sound: bool = False, scenario: str = "wander",
                character=None) -> Crowd:
    """The crowd; ``character`` is a SkinnedCharacter or a path to a .glb/.gltf (None: bone figures)."""
    from loci_ecs.character import SkinnedCharacter, load_character

    if character is not None and not isinstance(character, SkinnedCharacter):
        character = load_character(character)
    return Crowd(n_actors, seed, clips_dir=clips_dir, sound=sound, scenario=scenario, character=character)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--actors", type=int, default=200, help="number of actors (default 200)")
    p.add_argument("--seconds", type=float, default=10.0, help="simulated seconds (default 10)")
    p.add_argument("--fps", type=float, default=60.0, help="simulation rate (default 60)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scenario", choices=SCENARIOS, default="wander",
                   help="wander (default): random goals; circle: to the antipode; crossing: two blocks; "
                        "bottleneck: a doorway")
    p.add_argument("--clips", type=Path, default=None,
                   help="folder of BVH clips (idle/walk/run/turn by file name) instead of the procedural set")
    p.add_argument("--character", type=Path, default=None,
                   help="glTF (.glb/.gltf) skinned character for every actor (clips retargeted onto it)")
    p.add_argument("--draw", choices=("bones", "mesh", "both"), default="mesh",
                   help="skinned characters: draw the mesh, the bones, or both (default mesh)")
    add_render_options(p, "crowd")
    p.add_argument("--sound", action="store_true", help="tick on footsteps when audio is available")
    add_ik_arguments(p)


def _summary(frame_ms: list[float], crowd: Crowd, label: str) -> None:
    a = np.asarray(frame_ms)
    print(f"{label}: {len(a)} frames, {crowd.sim.n_actors} actors, sim time {crowd.time:.2f} s")
    if a.size:
        print(f"  frame ms: median {np.median(a):.3f}  p90 {np.percentile(a, 90):.3f}  max {a.max():.3f}")
    print(f"  footsteps: {crowd.footsteps}")
    for line in crowd.report():
        print(line)


def run(args: argparse.Namespace) -> int:
    if args.actors < 1 or args.seconds <= 0 or args.fps <= 0:
        print("crowd: --actors, --seconds and --fps must be positive", file=sys.stderr)
        return 2
    try:
        crowd = build_crowd(args.actors, args.seed, args.clips, sound=args.sound, scenario=args.scenario,
                            character=args.character)
    except (FileNotFoundError, ValueError, LookupError) as err:
        print(f"crowd: {err}", file=sys.stderr)
        return 1
    if args.clips or args.character:
        for role, src in crowd.sources.items():
            print(f"crowd: {role:10s} <- {src}")
    dt = 1.0 / args.fps
    frames = max(1, int(round(args.seconds * args.fps)))
    demo_ik = attach_demo_ik(crowd.sim, args, crowd.step, crowd.radius)  # --terrain / --ik
    if not args.no_render:
        try:
            from loci_ecs.systems.render import run_scene
        except ImportError as exc:  # renderer not available in this install
            print(f"crowd: rendering unavailable ({exc}); simulating only", file=sys.stderr)
        else:
            rc = run_scene(crowd.sim, step=demo_ik.step if demo_ik else crowd.step, frames=frames, dt=dt,
                           headless=headless_choice(args), setup=demo_ik.setup if demo_ik else None,
                           out_dir=args.out, every=args.every,
                           size=(args.width, args.height), title="loci-ecs crowd",
                           on_finish=lambda ms: _summary(ms, crowd, "crowd"), zoom=0.6, draw=args.draw)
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
