"""``loci-ecs play FILE``: play a BVH take, or a glTF character's animations, in a window or headless.

A ``.glb`` / ``.gltf`` file is loaded as a skinned character (:func:`loci_ecs.character.load_character`)
and spawned as one actor of a Simulation playing ``--animation`` (default: the first) on loop,
drawn skinned on the GPU (``--draw mesh``), as bones (``--draw bones``) or both.

The take's world poses are computed once (local-to-model over all frames); each shown frame
submits one pose to the renderer. The camera is framed from the take's own extent, so files in
centimetres, inches or metres all fit, and the floor sits under the lowest joint of the take.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from loci_ecs.demos.options import add_render_options
from loci_ecs.fk import local_to_model


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="BVH file, ASF skeleton (then give the AMC too), or glTF (.glb/.gltf) to play")
    parser.add_argument("amc", nargs="?", default=None, help="the AMC motion when FILE is an .asf skeleton")
    parser.add_argument("--draw", choices=("bones", "mesh", "both"), default="mesh",
                        help="glTF: draw the skinned mesh, the bones, or both (default mesh)")
    parser.add_argument("--animation", default=None, help="glTF: animation name or index (default: the first)")
    add_render_options(parser, "play")
    parser.add_argument("--seconds", type=float, default=None, help="seconds to play (default: the whole take)")
    parser.add_argument("--frames", type=int, default=None, help="frames to play (default: the whole take)")
    parser.add_argument("--record", "--video", dest="record", default=None,
                        help="headless: encode every frame into this .mp4 (bundled ffmpeg) or .gif (Pillow)")
    parser.add_argument("--speed", type=float, default=1.0, help="playback speed in the window (default 1)")
    parser.add_argument("--joints", action="store_true", help="draw joint spheres")
    parser.add_argument("--no-reflection", action="store_true", help="do not draw the mirrored figure")
    parser.add_argument("--no-floor", action="store_true", help="do not draw the checker floor")
    parser.add_argument("--follow", action="store_true",
                        help="keep the camera on the motion root (automatic when the take travels far)")
    parser.add_argument("--motion-root", default=None,
                        help="joint that carries the travelling motion (default: the first joint whose translation moves)")
    parser.add_argument("--file-units", action="store_true",
                        help="BVH: keep the file's units (default: metres when the unit is recognised)")


def _load(path: str, amc: str | None, scale="auto"):
    from loci_ecs.io import load_asf_amc, load_bvh

    if Path(path).suffix.lower() == ".asf":
        if amc is None:
            raise FileNotFoundError(f"{path} is an ASF skeleton: give its AMC motion too (play 01.asf 01_01.amc)")
        return load_asf_amc(path, amc)
    return load_bvh(path, scale=scale)


def _size(args: argparse.Namespace) -> tuple[int, int]:
    return int(args.width), int(args.height)


def run(args: argparse.Namespace) -> int:
    from loci_ecs.systems.render import Renderer, RenderError, Viewer

    if not Path(args.file).is_file():
        print(f"loci-ecs play: no such file: {args.file}", file=sys.stderr)
        return 2
    if Path(args.file).suffix.lower() in (".glb", ".gltf"):
        return _play_gltf(args)
    try:
        mocap = _load(args.file, args.amc, 1.0 if getattr(args, "file_units", False) else "auto")
    except (ValueError, FileNotFoundError) as err:  # the loaders' own errors say file, line and column
        print(f"loci-ecs play: {err}", file=sys.stderr)
        return 2
    skel, clip = mocap.skeleton, mocap.clip
    if args.no_render:
        print(f"{Path(args.file).name}: {skel.n_bones} joints, {clip.n_frames} frames (nothing drawn: --no-render)",
              file=sys.stderr)
        return 0
    from loci_ecs.motion.library import ClipLibrary

    try:
        lib = ClipLibrary(skel, {"take": clip}, root_motion=False, motion_root=getattr(args, "motion_root", None))
    except (KeyError, ValueError) as err:
        print(f"loci-ecs play: {err}", file=sys.stderr)
        return 2
    mroot, stretch = lib.motion_root, lib.translated_bones
    hide = (mroot,) if mroot else ()  # the link from a static top joint down to the moving motion root
    body_joints = np.ones(skel.n_bones, dtype=bool)  # the figure: not the static joints above the motion root
    b = int(skel.parents[mroot])
    while b >= 0:
        body_joints[b] = False
        b = int(skel.parents[b])
    rot, pos = local_to_model(skel, clip.rotations, clip.translations, clip.root_positions)
    rot = np.ascontiguousarray(rot, dtype=np.float32)
    pos = np.ascontiguousarray(pos, dtype=np.float32)
    n_frames = rot.shape[0]
    tint = np.array([[0.85, 0.55, 0.35]], dtype=np.float32)
    mode = "headless" if args.headless else "window" if args.window else "auto"
    width, height = _size(args)
    try:
        renderer = Renderer(width, height, mode, reflection=not args.no_reflection, floor=not args.no_floor,
                            joints=args.joints, title=f"loci-ecs play {Path(args.file).name}")
    except RenderError as err:
        print(f"loci-ecs play: {err}", file=sys.stderr)
        return 1

    def show(frame: int) -> None:
        f = frame % n_frames
        renderer.clear()
        renderer.submit(skel, rot[f:f + 1], pos[f:f + 1], tint, stretch, hide)
        if args.follow:
            target = pos[f, mroot].astype(np.float64)
            target[1] = renderer.camera.target[1]  # follow over the ground, not the hips' bob
            renderer.camera.target = target

    # Frame the whole take (not just frame 0), so a walk stays in view.
    # (frame the figure only: a static top joint above the motion root may sit metres away)
    frame_pos = pos.copy()
    frame_pos[:, ~body_joints] = pos[:, mroot:mroot + 1]
    renderer.submit(skel, rot, frame_pos, np.repeat(tint, n_frames, axis=0), stretch, hide)
    renderer.frame_scene()
    # A take that travels far (a walk) is followed; one that stays put (a dance) is framed whole.
    fig = pos[0][body_joints]
    body = float(np.max(fig.max(axis=0) - fig.min(axis=0)))
    travel = float(np.max(np.ptp(pos[:, mroot, [0, 2]], axis=0)))
    args.follow = args.follow or travel > 1.5 * body
    if args.follow:
        lo, hi = fig.min(axis=0), fig.max(axis=0)
        lo[1] = renderer.floor_height
        renderer.camera.frame(lo, hi, aspect=width / height, margin=1.6)
    print(f"{Path(args.file).name}: {skel.n_bones} joints, {n_frames} frames at {1.0 / clip.frame_time:.1f} fps, "
          f"{renderer.mode} mode", file=sys.stderr)
    frames = n_frames
    if args.seconds is not None:
        frames = max(1, int(round(args.seconds / clip.frame_time)))
    if args.frames is not None:
        frames = max(1, int(args.frames))
    try:
        if renderer.mode == "headless":
            _play_headless(renderer, show, frames, args, fps=1.0 / clip.frame_time)
        else:
            state = {"t": 0.0}

            def step(dt: float) -> None:
                state["t"] += dt * args.speed
                show(int(state["t"] / clip.frame_time))

            show(0)
            Viewer(renderer, step, follow=lambda a: pos[int(state["t"] / clip.frame_time) % n_frames, mroot],
                   fixed_dt=clip.frame_time).run()
    finally:
        renderer.close()
    return 0


def _play_headless(renderer, show, frames: int, args: argparse.Namespace, fps: float) -> None:
    """Render only what is kept: the last frame (default), every ``--every``-th frame, or every
    frame when ``--record`` encodes a video (through a temporary folder of PNGs)."""
    import tempfile

    from loci_ecs.systems.render import encode_video, save_png

    out = Path(args.out)
    every = max(int(args.every), 0)
    keep = [i for i in range(frames) if (every and i % every == 0) or i == frames - 1]
    drawn = range(frames) if args.record else keep
    video_dir = tempfile.TemporaryDirectory(prefix="loci-play-") if args.record else None
    video_frames, written = [], 0
    step = max(len(drawn) // 10, 1)
    keep_set = set(keep)
    for k, i in enumerate(drawn):
        show(i)
        renderer.draw()
        pixels = renderer.read_pixels()
        if i in keep_set:
            save_png(out / f"frame_{i:05d}.png", pixels)
            written += 1
        if video_dir is not None:
            video_frames.append(save_png(Path(video_dir.name) / f"v_{i:05d}.png", pixels))
        if len(drawn) >= 30 and ((k + 1) % step == 0 or k + 1 == len(drawn)):
            print(f"play: {k + 1}/{len(drawn)} frames ({100 * (k + 1) // len(drawn)}%)", file=sys.stderr, flush=True)
    if video_dir is not None:
        encode_video(video_frames, args.record, fps)
        video_dir.cleanup()
    print(f"play: wrote {written} PNG frame(s) to {out}/" + (f" and {args.record}" if args.record else ""),
          file=sys.stderr)


def _play_gltf(args: argparse.Namespace) -> int:
    from loci_ecs.animtree import Clip, Tree
    from loci_ecs.character import load_character
    from loci_ecs.errors import LociError
    from loci_ecs.systems.simulation import Simulation
    from loci_ecs.systems.skinning import spawn_characters
    from loci_ecs.systems.render import run_scene

    try:
        character = load_character(args.file)
    except (LociError, ValueError, LookupError) as err:
        print(f"loci-ecs play: {err}", file=sys.stderr)
        return 2
    names = list(character.clips)
    if not names:
        print(f"loci-ecs play: {args.file} has no animation for its skin", file=sys.stderr)
        return 2
    pick = args.animation
    if pick is None:
        name = names[0]
    elif pick in names:
        name = pick
    elif pick.isdigit() and int(pick) < len(names):
        name = names[int(pick)]
    else:
        print(f"loci-ecs play: no animation {pick!r}; the file has {names}", file=sys.stderr)
        return 2
    clip = character.clips[name]
    sim = Simulation()
    spawn_characters(sim, character, Tree(Clip(name)), 1, clips={name: clip},
                     tints=[[0.85, 0.55, 0.35]])
    frames = clip.n_frames if args.frames is None else int(args.frames)
    if args.seconds is not None and args.frames is None:
        frames = max(1, int(round(args.seconds / clip.frame_time)))
    width, height = _size(args)
    print(f"{Path(args.file).name}: {character.n_bones} joints, {sum(p.n_triangles for p in character.parts)} "
          f"triangles in {len(character.parts)} part(s), animation {name!r} ({clip.duration:.2f} s); "
          f"animations: {names}", file=sys.stderr)
    mode = True if args.headless else (False if args.window else None)
    return run_scene(sim, frames=frames, dt=clip.frame_time / max(args.speed, 1e-6), headless=mode,
                     out_dir=args.out, every=args.every, size=(width, height), title=f"loci-ecs play {Path(args.file).name}",
                     follow=0 if args.follow else None, draw=args.draw, reflection=not args.no_reflection,
                     floor=not args.no_floor, joints=args.joints)
