"""``loci-ecs play FILE.bvh``: play a BVH take in a window, or write PNG frames when headless.

The take's world poses are computed once (local-to-model over all frames); each shown frame
submits one pose to the renderer. The camera is framed from the take's own extent, so files in
centimetres, inches or metres all fit, and the floor sits under the lowest joint of the take.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from loci_ecs.fk import local_to_model


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="BVH file to play")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--headless", action="store_true", help="render offscreen (EGL) and write PNG frames")
    mode.add_argument("--window", action="store_true", help="force a window even without DISPLAY")
    parser.add_argument("--frames", type=int, default=None, help="frames to write headless (default: the whole take)")
    parser.add_argument("--out", default="play_frames", help="folder for headless PNG frames (default: play_frames)")
    parser.add_argument("--video", default=None, help="also encode the frames to this .mp4 (ffmpeg) or .gif (Pillow)")
    parser.add_argument("--size", default="1280x720", help="image or window size WxH (default 1280x720)")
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


def _load(path: str, scale="auto"):
    try:
        from loci_ecs.io import load_bvh
    except ImportError:  # the io package front door not there yet: use the BVH module itself
        from loci_ecs.io.bvh import load_bvh
    return load_bvh(path, scale=scale)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise SystemExit(f"loci-ecs play: expected --size WxH like 1280x720, got {text!r}") from None
    return w, h


def run(args: argparse.Namespace) -> int:
    from loci_ecs.systems.render import Renderer, RenderError, Viewer

    if not Path(args.file).is_file():
        print(f"loci-ecs play: no such file: {args.file}", file=sys.stderr)
        return 2
    try:
        mocap = _load(args.file, 1.0 if getattr(args, "file_units", False) else "auto")
    except ValueError as err:  # the loaders' own errors say file, line and column
        print(f"loci-ecs play: {err}", file=sys.stderr)
        return 2
    skel, clip = mocap.skeleton, mocap.clip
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
    width, height = _size(args.size)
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
    try:
        if renderer.mode == "headless":
            frames = n_frames if args.frames is None else int(args.frames)
            out = Path(args.out)
            paths = renderer.record(str(out / "frame_%05d.png"), frames, update=show, video=args.video,
                                    fps=1.0 / clip.frame_time)
            print(f"wrote {len(paths)} frames to {out}/" + (f" and {args.video}" if args.video else ""),
                  file=sys.stderr)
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
