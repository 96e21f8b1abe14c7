"""``loci-ecs info FILE``: print a BVH or ASF/AMC file's skeleton tree, frames, rate, channel orders,
loop seam, foot skate and warnings."""

from __future__ import annotations

import argparse
import sys
from collections import Counter

from loci_ecs.io import MocapFileError, load_asf_amc, load_bvh
from loci_ecs.motion.seams import measure_seam


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="a .bvh file, or an .asf skeleton (with --amc for its motion)")
    parser.add_argument("--amc", help="AMC motion for an .asf skeleton")
    parser.add_argument("--bind-first-frame", action="store_true", help="BVH: use frame 0 as the bind pose")


def _units_lines(mocap) -> list[str]:
    """Detected length unit, scale to metres, standing height, motion root and animated translations."""
    from loci_ecs.io.units import detect_unit
    from loci_ecs.motion.library import ClipLibrary

    g = detect_unit(mocap)
    if g.unit == "unknown":
        unit = (f"units: unknown (standing height {g.height:.4g} file units fits no usual unit as a human; "
                f"load_bvh(scale='auto') keeps file units)")
    else:
        unit = (f"units: detected {g.unit} (scale {g.scale:.6g} to metres; standing height {g.height:.4g} "
                f"file units = {g.height_m:.2f} m)")
    lib = ClipLibrary(mocap.skeleton, {"take": mocap.clip}, root_motion=False)
    sk = mocap.skeleton
    moving = ", ".join(sk.names[int(b)] for b in lib.translated_bones[:8]) + (" ..." if lib.n_translated > 8 else "")
    return [unit, f"motion root: {sk.names[lib.motion_root]} (bone {lib.motion_root})",
            f"joints with animated translations: {lib.n_translated}" + (f" ({moving})" if lib.n_translated else "")]


def seam_line(clip) -> str:
    """How the clip loops, measured as the library packs it for root motion (heading and planar
    travel removed; see :mod:`loci_ecs.motion.seams`)."""
    import numpy as np

    from loci_ecs.math import quat_normalize
    from loci_ecs.motion.library import remove_root_heading

    q = quat_normalize(np.asarray(clip.rotations, dtype=np.float64))
    q[:, 0] = remove_root_heading(q[:, 0])
    rep = measure_seam(q, clip.root_positions)
    advice = "; play it looped with loop_seams to cross-fade the seam" if rep.bad() else ""
    return rep.describe() + advice


def feet_line(mocap) -> str:
    """Foot skate of the planted feet and the capture floor's rise (:mod:`loci_ecs.motion.footskate`)."""
    from loci_ecs.contacts import find_feet, skeleton_size
    from loci_ecs.motion.footskate import floor_rise, foot_skate

    sk, clip = mocap.skeleton, mocap.clip
    if not find_feet(sk) or clip.n_frames < 4:
        return "no feet found"
    mm = 1700.0 / skeleton_size(sk)  # clip units -> mm at 1.7 m
    skate, rise = foot_skate(sk, clip) * mm, floor_rise(sk, clip) * mm
    advice = "; add_clips(pin_feet=True) pins them and levels the floor" if skate > 1.0 or abs(rise) > 8.5 else ""
    return f"planted feet slide {skate:.2f} mm per 60 Hz frame, the floor rises {rise:.0f} mm over the take (at 1.7 m){advice}"


def describe(mocap) -> list[str]:
    """The report lines for a loaded Mocap (also used by tests)."""
    sk, clip = mocap.skeleton, mocap.clip
    orders = Counter(o or "-" for o in mocap.rotation_orders())
    n_pos = sum(1 for c in mocap.channels[1:] if any(ch.lower().endswith("position") for ch in c))
    lines = [f"file: {mocap.source}",
             f"bones: {sk.n_bones} (+{len(mocap.end_sites)} End Sites), depth {len(sk.levels)}",
             f"frames: {clip.n_frames}, frame time {clip.frame_time:g} s ({clip.frame_rate:.3f} fps), "
             f"duration {clip.duration:.3f} s",
             "rotation orders: " + ", ".join(f"{o} x{n}" for o, n in orders.most_common()),
             f"non-root joints with position channels: {n_pos}",
             *_units_lines(mocap),
             f"loop: {seam_line(clip)}",
             f"feet: {feet_line(mocap)}",
             "skeleton:"]
    lines += ["  " + s for s in sk.tree_lines()]
    lines.append(f"warnings: {len(mocap.warnings)}")
    lines += ["  " + w for w in mocap.warnings]
    return lines


def run(args: argparse.Namespace) -> int:
    try:
        if args.file.lower().endswith(".asf"):
            if not args.amc:
                from loci_ecs.io.asfamc import parse_asf
                asf = parse_asf(args.file)
                print(f"file: {args.file}\nASF skeleton: {len(asf.bones)} bones (give --amc for the motion)")
                return 0
            mocap = load_asf_amc(args.file, args.amc)
        else:
            mocap = load_bvh(args.file, first_frame_as_bind_pose=args.bind_first_frame)
    except MocapFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print("\n".join(describe(mocap)))
    return 0
