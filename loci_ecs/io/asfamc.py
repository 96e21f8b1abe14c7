"""ASF/AMC (Acclaim skeleton + motion, the CMU mocap format) loading to :class:`Mocap`.

Conventions (those of the CMU database and its reference viewer):

- A bone's ``axis a b c XYZ`` gives its local frame C in world coordinates at rest; an order
  string lists the axes in the order they are *applied* (fixed axes), so ``XYZ`` is
  ``C = Rz(c) @ Ry(b) @ Rx(a)``. An AMC line's rotation values follow the bone's ``dof`` order with
  the same rule (``rx ry rz`` -> ``M = Rz @ Ry @ Rx``); the root uses ``:root order``.
- Our skeleton has one joint per ASF bone, at the bone's start, plus the root. Rest frames are
  world-aligned (like BVH): a joint's local rotation is ``C M C^-1`` and its bind pose is the
  identity; a joint's rest offset is its parent bone's ``direction * length`` (zero under the root)
  and a leaf bone's own ``direction * length`` is its End Site.
- Lengths stay in ASF units (CMU: ``length 0.45``, i.e. file units of 1/0.45 inch); the AMC root
  translation is in the same units. Angles are converted from ``:units angle`` (deg or rad).
- AMC has no frame rate: ``frame_time`` defaults to 1/120 s (CMU).
- Bone translation/length dofs (``tx ty tz l`` on non-root bones) are read and ignored (warning).

Errors are :class:`AsfAmcError` with the file and 1-based line (column of the bad token); an
unexpected end of file points at the last line. Repeated axes (``dof rx rx``, ``:root order RX RX``)
and a bone listed twice in ``:hierarchy`` (two parents) are errors at the repeated word.

Limits and ranges, as for BVH: only regular files at most :data:`MAX_FILE_BYTES` (1 GiB) are read
(a FIFO or a device is refused after ``os.stat``, before opening); :data:`MAX_DEPTH` (10,000) bounds
how deep ``:hierarchy`` may nest; every number must lie within float32 range (|x| <= 3.4e38:
the runtime stores poses in float32), an error at the token otherwise.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from loci_ecs.io.errors import AsfAmcError
from loci_ecs.io.mocap import FLOAT32_MAX, Mocap, read_file_bytes
from loci_ecs.math import euler_to_quat, quat_conjugate, quat_multiply
from loci_ecs.motion.sampled import SampledClip
from loci_ecs.skeleton import Skeleton

__all__ = ["AsfAmcError", "load_asf_amc", "AsfSkeleton", "parse_asf", "MAX_FILE_BYTES", "MAX_DEPTH"]

MAX_FILE_BYTES = 1 << 30
MAX_DEPTH = 10_000
_AXES = "XYZ"


def _read_lines(path: str | os.PathLike) -> tuple[list[str], str]:
    data, p = read_file_bytes(path, AsfAmcError, MAX_FILE_BYTES)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    return text.splitlines(), p


def _end_of_file(lines: list[str], reason: str, path: str) -> AsfAmcError:
    """An error at the end of the file: its last line, just past its last character."""
    line = max(1, len(lines))
    return AsfAmcError(reason, line, len(lines[-1]) + 1 if lines else 1, path)


class _Line:
    """One significant line: its words, and errors that point at one of them."""

    def __init__(self, raw: str, number: int, path: str):
        self.raw = raw
        self.number = number
        self.path = path
        self.words = raw.split()

    def column(self, word: int | None) -> int | None:
        """1-based column of word number ``word`` (None when there is no such word)."""
        if word is None or not 0 <= word < len(self.words):
            return None
        return [m.start() + 1 for m in re.finditer(r"\S+", self.raw)][word]

    def error(self, reason: str, word: int | None = None) -> AsfAmcError:
        return AsfAmcError(reason, self.number, self.column(word), self.path)

    def numbers(self, start: int, count: int | None, what: str) -> list[float]:
        end = len(self.words) if count is None else start + count
        if end > len(self.words):
            raise self.error(f"expected {count} numbers for {what}, found {len(self.words) - start}", len(self.words) - 1)
        out = []
        for k in range(start, end):
            try:
                v = float(self.words[k])
            except ValueError:
                raise self.error(f"expected a number for {what}, found {self.words[k]!r}", k) from None
            if not np.isfinite(v):
                raise self.error(f"expected a finite number for {what}, found {self.words[k]!r}", k)
            if abs(v) > FLOAT32_MAX:
                raise self.error(f"expected a number within float32 range (|x| <= {FLOAT32_MAX:.7g}) for {what}, "
                                 f"found {self.words[k]!r}", k)
            out.append(v)
        return out


def _significant(lines: list[str], path: str) -> list[_Line]:
    out = []
    for i, raw in enumerate(lines):
        s = raw.split("#", 1)[0]
        if s.strip():
            out.append(_Line(s, i + 1, path))
    return out


def _fixed_axes_quat(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """Rotation applying ``order[0]`` first (fixed axes): intrinsic in the reversed order."""
    a = np.asarray(angles_deg, dtype=np.float64)
    return euler_to_quat(a[..., ::-1], order[::-1])


class AsfSkeleton:
    """The parsed ASF: bones in file order plus the root's data (angles in degrees)."""

    def __init__(self):
        self.length_unit = 1.0
        self.angle_scale = 1.0  # multiply file angles by this to get degrees
        self.root_order: list[str] = ["TX", "TY", "TZ", "RX", "RY", "RZ"]
        self.root_axis = "XYZ"
        self.root_position = np.zeros(3)
        self.root_orientation = np.zeros(3)
        self.bones: dict[str, dict] = {}
        self.children: dict[str, list[str]] = {}
        self.placed: dict[str, tuple[int, int | None]] = {}  # child bone -> (line, column) in :hierarchy
        self.path = ""


def parse_asf(path: str | os.PathLike) -> AsfSkeleton:
    lines, p = _read_lines(path)
    asf = AsfSkeleton()
    asf.path = p
    section = None
    bone: dict | None = None
    in_hier = False
    for ln in _significant(lines, p):
        w = ln.words
        if w[0].startswith(":"):
            section = w[0].lower()
            if section == ":units" and len(w) > 1:
                raise ln.error("expected ':units' alone on its line", 1)
            continue
        key = w[0].lower()
        if section == ":units":
            if key == "angle":
                if len(w) < 2 or w[1].lower() not in ("deg", "rad"):
                    raise ln.error(f"expected 'deg' or 'rad' after angle, found {w[1] if len(w) > 1 else 'nothing'!r}", 1)
                asf.angle_scale = 1.0 if w[1].lower() == "deg" else 180.0 / np.pi
            elif key == "length":
                asf.length_unit = ln.numbers(1, 1, "length")[0]
        elif section == ":root":
            if key == "order":
                order = [t.upper() for t in w[1:]]
                for k, t in enumerate(order, start=1):
                    if t not in ("TX", "TY", "TZ", "RX", "RY", "RZ"):
                        raise ln.error(f"expected root order channels among TX TY TZ RX RY RZ, found {w[k]!r}", k)
                    if t in order[: k - 1]:
                        raise ln.error(f"expected each root order channel once, found {w[k]!r} twice", k)
                asf.root_order = order
            elif key == "axis":
                if len(w) < 2 or sorted(w[1].upper()) != ["X", "Y", "Z"]:
                    raise ln.error("expected an axis order like XYZ", 1)
                asf.root_axis = w[1].upper()
            elif key == "position":
                asf.root_position = np.array(ln.numbers(1, 3, "root position"))
            elif key == "orientation":
                asf.root_orientation = np.array(ln.numbers(1, 3, "root orientation"))
        elif section == ":bonedata":
            if key == "begin":
                bone = {"name": None, "direction": np.zeros(3), "length": 0.0, "axis": np.zeros(3),
                        "axis_order": "XYZ", "dof": [], "line": ln.number}
            elif key == "end":
                if bone is None or bone["name"] is None:
                    raise ln.error("expected 'begin' and a bone name before 'end'", 0)
                if bone["name"] in asf.bones or bone["name"] == "root":
                    raise ln.error(f"expected unique bone names, found {bone['name']!r} twice", 0)
                asf.bones[bone["name"]] = bone
                bone = None
            elif bone is None:
                if key.startswith("(") or key[0].isdigit() or key[0] in "-+.":
                    continue  # a continuation of limits
                raise ln.error(f"expected 'begin' in :bonedata, found {w[0]!r}", 0)
            elif key == "name":
                if len(w) < 2:
                    raise ln.error("expected a bone name after 'name'", 0)
                bone["name"] = w[1]
            elif key == "direction":
                bone["direction"] = np.array(ln.numbers(1, 3, "direction"))
            elif key == "length":
                bone["length"] = ln.numbers(1, 1, "length")[0]
            elif key == "axis":
                bone["axis"] = np.array(ln.numbers(1, 3, "axis"))
                order = w[4].upper() if len(w) > 4 else "XYZ"
                if sorted(order) != ["X", "Y", "Z"]:
                    raise ln.error(f"expected an axis order like XYZ, found {order!r}", 4)
                bone["axis_order"] = order
            elif key == "dof":
                dof = [t.lower() for t in w[1:]]
                for k, t in enumerate(dof, start=1):
                    if t not in ("rx", "ry", "rz", "tx", "ty", "tz", "l"):
                        raise ln.error(f"expected dof among rx ry rz tx ty tz l, found {w[k]!r}", k)
                    if t in dof[: k - 1]:
                        raise ln.error(f"expected each dof once, found {w[k]!r} twice", k)
                bone["dof"] = dof
            # id, limits, bodymass, cofmass: not needed
        elif section == ":hierarchy":
            if key == "begin":
                in_hier = True
            elif key == "end":
                in_hier = False
            elif in_hier:
                parent = w[0]
                if parent != "root" and parent not in asf.bones:
                    raise ln.error(f"expected a known bone as parent, found {parent!r}", 0)
                for k, child in enumerate(w[1:], start=1):
                    if child not in asf.bones:
                        raise ln.error(f"expected a bone from :bonedata, found {child!r}", k)
                    if child in asf.placed:
                        first = asf.placed[child][0]
                        raise ln.error(f"expected each bone once in :hierarchy, found {child!r} again "
                                       f"(first at line {first}: two parents)", k)
                    asf.placed[child] = (ln.number, ln.column(k))
                    asf.children.setdefault(parent, []).append(child)
    if bone is not None:
        raise _end_of_file(lines, f"expected 'end' for the bone begun at line {bone['line']}, found end of file", p)
    return asf


def _skeleton_order(asf: AsfSkeleton) -> tuple[list[str], list[int]]:
    names, parents = ["root"], [-1]
    seen = {"root"}
    depth = [0]
    stack = [(c, 0) for c in reversed(asf.children.get("root", []))]
    while stack:
        name, par = stack.pop()
        line, col = asf.placed.get(name, (None, None))
        if name in seen:  # parse_asf refuses two parents, so only "root" listed as a child gets here
            raise AsfAmcError(f"bone {name!r} appears twice in :hierarchy (a cycle or two parents)", line, col,
                              asf.path)
        if depth[par] + 1 > MAX_DEPTH:
            raise AsfAmcError(f"expected bones nested at most {MAX_DEPTH} deep in :hierarchy "
                              f"(loci_ecs.io.asfamc.MAX_DEPTH), found {name!r} deeper", line, col, asf.path)
        seen.add(name)
        names.append(name)
        parents.append(par)
        depth.append(depth[par] + 1)
        idx = len(names) - 1
        stack.extend((c, idx) for c in reversed(asf.children.get(name, [])))
    return names, parents


def load_asf_amc(asf_path: str | os.PathLike, amc_path: str | os.PathLike, *, frame_time: float = 1.0 / 120.0) -> Mocap:
    """Read an ASF skeleton and an AMC motion into a :class:`Mocap` (see the module docstring).

    Raises :class:`AsfAmcError` (file, line, column) on bad input.
    """
    asf = parse_asf(asf_path)
    names, parents = _skeleton_order(asf)
    warnings: list[str] = []
    unused = set(asf.bones) - set(names)
    if unused:
        warnings.append(f"bones not in :hierarchy were skipped: {sorted(unused)}")
    B = len(names)
    index = {n: i for i, n in enumerate(names)}
    vec = np.zeros((B, 3))  # each bone's direction * length, world rest coordinates
    axis_q = np.zeros((B, 4))
    dofs: list[list[str]] = [[] for _ in range(B)]
    axis_q[0] = _fixed_axes_quat(asf.root_orientation * asf.angle_scale, asf.root_axis)
    dofs[0] = [t.lower() for t in asf.root_order]
    for i, n in enumerate(names[1:], start=1):
        b = asf.bones[n]
        d = b["direction"]
        norm = np.linalg.norm(d)
        vec[i] = (d / norm if norm > 0 else d) * b["length"]
        axis_q[i] = _fixed_axes_quat(b["axis"] * asf.angle_scale, b["axis_order"])
        dofs[i] = b["dof"]
        if any(t in ("tx", "ty", "tz", "l") for t in b["dof"]):
            warnings.append(f"bone {n!r}: translation/length dofs are ignored")
    offsets = np.zeros((B, 3))
    offsets[0] = asf.root_position
    par = np.array(parents)
    offsets[1:] = vec[par[1:]]
    offsets[1:][par[1:] == 0] = 0.0

    values = _parse_amc(amc_path, index, dofs, warnings)  # list per bone of (F, n_dof)
    F = values[0].shape[0]
    rotations = np.zeros((F, B, 4))
    rotations[..., 3] = 1.0
    root_positions = np.repeat(offsets[None, 0], F, axis=0)
    for i in range(B):  # load-time loop over bones; each step is vectorised over frames
        dof = dofs[i]
        rot_cols = [k for k, t in enumerate(dof) if t.startswith("r")]
        if i == 0:
            for k, t in enumerate(dof):
                if t.startswith("t"):
                    root_positions[:, _AXES.index(t[1].upper())] = values[0][:, k]
        if not rot_cols:
            continue
        order = "".join(dof[k][1].upper() for k in rot_cols)
        ang = values[i][:, rot_cols] * asf.angle_scale  # AMC angles use the ASF's unit
        if len(order) < 3:
            missing = [a for a in _AXES if a not in order]
            ang = np.concatenate([ang, np.zeros((F, len(missing)))], axis=1)
            order += "".join(missing)
        m = _fixed_axes_quat(ang, order)
        c = np.broadcast_to(axis_q[i], m.shape)
        rotations[:, i] = quat_multiply(quat_multiply(c, m), quat_conjugate(c))
    try:
        skeleton = Skeleton(names, parents, offsets)
    except ValueError as exc:  # keep the contract: every failure is an AsfAmcError
        raise AsfAmcError(f"cannot build the skeleton: {exc}", path=asf.path) from None
    clip = SampledClip(frame_time, rotations, root_positions, None, name=Path(os.fspath(amc_path)).stem)
    end_sites = {i: vec[i].copy() for i in range(1, B) if not asf.children.get(names[i])}
    return Mocap(skeleton=skeleton, clip=clip, end_sites=end_sites, warnings=warnings, source=os.fspath(amc_path))


def _parse_amc(path: str | os.PathLike, index: dict[str, int], dofs: list[list[str]], warnings: list[str]) -> list[np.ndarray]:
    lines, p = _read_lines(path)
    B = len(dofs)
    frames: list[list[list[float] | None]] = []
    cur: list | None = None
    missing_warned = False
    for ln in _significant(lines, p):
        w = ln.words
        if w[0].startswith(":"):
            continue
        if len(w) == 1 and w[0].isdigit():
            cur = [None] * B
            frames.append(cur)
            continue
        if cur is None:
            raise ln.error(f"expected a frame number before bone values, found {w[0]!r}", 0)
        i = index.get(w[0])
        if i is None:
            raise ln.error(f"expected a bone from the ASF, found {w[0]!r}", 0)
        n = len(dofs[i])
        if len(w) - 1 != n:
            raise ln.error(f"expected {n} values for {w[0]!r} (dof {' '.join(dofs[i]) or 'none'}), found {len(w) - 1}",
                           min(len(w) - 1, n + 1) if len(w) - 1 > n else len(w) - 1)
        cur[i] = ln.numbers(1, n, f"{w[0]!r}")
    if not frames:
        raise _end_of_file(lines, "expected at least one frame (a frame number line), found none", p)
    out = []
    for i in range(B):
        n = len(dofs[i])
        arr = np.zeros((len(frames), n))
        for f, fr in enumerate(frames):
            v = fr[i]
            if v is None:
                if n and not missing_warned:
                    warnings.append(f"frame {f + 1}: bone {list(index)[i]!r} has no values; zeros used")
                    missing_warned = True
                continue
            arr[f] = v
        out.append(arr)
    return out
