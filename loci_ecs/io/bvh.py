"""BVH files: tokeniser, parse tree (:class:`BvhDocument`), compiler to :class:`Mocap`, writer.

Reading is two steps. ``BvhDocument.parse`` turns text into a parse tree that keeps what the file
says (joints in hierarchy order with name, OFFSET, CHANNELS in file order and End Sites; the
declared frame count; the Frame Time text; the motion matrix) and writes back out with
``to_text``. ``BvhDocument.compile`` turns the tree into a :class:`Mocap` (skeleton + quaternion
clip). ``load_bvh`` / ``save_bvh`` are the one-call forms.

Text
    Tokens are separated by any whitespace and braces; line ends may be LF, CRLF, CR-only or
    mixed (nothing depends on them except the line numbers in messages, where CRLF, CR and LF
    each end one line). Bytes are decoded as UTF-8 (a BOM is dropped), falling back to latin-1.
    Keywords are matched case-insensitively; ``Frames:12`` and ``Frames: 12`` both work. A joint
    name may contain spaces (the tokens up to ``{`` are joined by one space).

Semantics
    Rotation channels are intrinsic Euler angles in degrees in the order the channels are listed
    (``Zrotation Xrotation Yrotation`` is Rz @ Rx @ Ry), per joint, so orders may be mixed. A joint
    listing fewer than three rotation axes gets the missing ones (angle 0) appended. Position
    channels REPLACE the OFFSET of their joint, for the root (``root_positions``) and for any other
    joint (``clip.translations``, the bvhio/Blender convention); axes without a channel keep the
    OFFSET's value. ``clip.translations`` is None when no non-root joint has position channels.

Bind pose
    By default the skeleton's bind rotations are the identity and its rest offsets are the
    OFFSETs. With ``first_frame_as_bind_pose=True`` frame 0 becomes the bind pose: bind rotations
    are frame 0's local rotations and joints with position channels (the root included) take
    frame 0's translation as their rest offset. The clip keeps every frame, frame 0 included, and
    its rotations stay absolute local rotations (not relative to the bind pose), so forward
    kinematics is the same either way. ``Mocap.offsets`` keeps the file's OFFSETs for saving.

Motion block policy (each tolerated case adds a message to ``warnings``)
    - ``Frames:`` larger than the complete frames present: keep the complete frames. In a file
      with no channels at all a frame is a line (empty, as the writer puts it), so such a file keeps
      at most one frame per line after ``Frame Time:`` (at least one).
    - more values than ``Frames:`` x channels: keep the declared frames, ignore the rest (trailing
      rows of any width, free text).
    - a trailing partial frame at the end of the data, or free text that starts a new line or a new
      frame: drop it and what follows, keep the complete frames before it.
    - a non-numeric (or non-finite) token inside a declared frame, on the same line as the values
      before it: :class:`BvhError` with its line, column, frame and channel.
    - no complete frame at all while ``Frames:`` > 0: :class:`BvhError`.
    - ``Frames: 0`` or no MOTION section: warning; the clip holds one rest-pose frame (a
      :class:`SampledClip` needs at least one), and such a document writes back without rows.
    Blank lines anywhere are fine. Duplicate joint names are renamed ``name.1``, ``name.2`` (warning)
    because skeleton bone names are unique. Multiple ROOTs are a :class:`BvhError`.

Limits (module constants, read at each call; raise them by assigning e.g. ``bvh.MAX_DEPTH = ...``)
    Every limit gives a :class:`BvhError` naming the place, never a hang or an unbounded allocation.

    - :data:`MAX_FILE_BYTES` (1 GiB): larger files, and texts or streams longer than that, are
      refused before they are read. Only regular files are read: a FIFO, a device or a directory is
      refused (after ``os.stat``, before opening) instead of blocking or reading forever.
    - :data:`MAX_DEPTH` (10,000 nested joints): the hierarchy may not nest deeper (real skeletons
      nest 5-40 deep; parsing, the skeleton and forward kinematics are linear in the joint count,
      but FK runs one depth level at a time).
    - :data:`MAX_FRAME_VALUES` (2**26 = 67M): kept frames x max(channels, joints) may not exceed it;
      this bounds the motion matrix and the (frames, joints, 4) rotations alike. The check uses the
      most frames the file could hold (a value takes at least two bytes, a frame of a file with no
      channels at least one line), so a small file that merely declares ``Frames: 10000000000`` is
      not refused (it keeps the frames it has, as the policy above says) and allocates nothing big.
    - A ``Frames:`` or ``CHANNELS`` count longer than 18 digits is an error at that token.

Values beyond float32 (errors, not warnings: the runtime stores poses in float32, so such a value
would turn into inf/NaN after loading with nothing to point at it)
    - any OFFSET or End Site value, or any motion value, with magnitude above 3.4028235e38
      (:data:`~loci_ecs.io.mocap.FLOAT32_MAX`): :class:`BvhError` at the token (for motion values
      also naming the frame and channel);
    - offsets and positions whose sum along the skeleton could exceed that range (model-space
      positions would overflow): :class:`BvhError` at the joint contributing most;
    - a ``Frame Time`` outside [1.2e-38, 3.4e38] seconds: :class:`BvhError` at the value.
    Rotation angles are converted to quaternions in float64, so any float32-range angle is fine.

Speed
    Parsing and compiling are linear in the file size. The MOTION block is converted in one ``np.loadtxt`` call (one row per frame, the usual layout)
    or else one ``np.array(text.split(), dtype=float64)``; the token-by-token path only runs to
    locate an error or apply the policy above.
"""

from __future__ import annotations

from loci_ecs.errors import LociTypeError, LociValueError
import bisect
import itertools
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Union

import numpy as np

from loci_ecs.io.errors import BvhError
from loci_ecs.io.mocap import FLOAT32_MAX, Mocap, read_file_bytes
from loci_ecs.math import euler_to_quat, quat_to_euler
from loci_ecs.motion.sampled import SampledClip
from loci_ecs.skeleton import Skeleton

__all__ = ["BvhDocument", "BvhJoint", "BvhEndSite", "BvhError", "load_bvh", "save_bvh", "mocap_to_document", "apply_scale",
           "MAX_FILE_BYTES", "MAX_DEPTH", "MAX_FRAME_VALUES"]

MAX_FILE_BYTES = 1 << 30
MAX_DEPTH = 10_000
MAX_FRAME_VALUES = 1 << 26
_MAX_COUNT_DIGITS = 18  # int() of a 4,300-digit count raises Python's own ValueError
_FLOAT32_TINY = float(np.finfo(np.float32).tiny)

Source = Union[str, bytes, os.PathLike, IO]

_TOKEN = re.compile(r"[{}]|[^\s{}]+")
_WORD = re.compile(r"\S+")
_NEWLINE = re.compile(r"\r\n|\r|\n")
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?\Z")
_INTEGER = re.compile(r"[+]?\d+\Z")
_CHANNELS = {n.lower(): n for n in ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")}
_KEYWORDS = {"hierarchy", "root", "joint", "end", "offset", "channels", "motion", "{", "}"}
_AXIS = {"X": 0, "Y": 1, "Z": 2}
_MAX_CHANNELS = 6


def _show(tok: str | None) -> str:
    if tok is None:
        return "end of file"
    return repr(tok if len(tok) <= 40 else tok[:37] + "...")


class _Text:
    """Source text with lazily built line starts, for turning offsets into (line, column)."""

    def __init__(self, text: str, path: str | None):
        self.text = text
        self.path = path
        self._starts: list[int] | None = None

    def where(self, pos: int) -> tuple[int, int]:
        if self._starts is None:
            self._starts = [0] + [m.end() for m in _NEWLINE.finditer(self.text)]
        line = bisect.bisect_right(self._starts, pos)
        return line, pos - self._starts[line - 1] + 1

    def error(self, pos: int, reason: str) -> BvhError:
        line, col = self.where(pos)
        return BvhError(reason, line, col, self.path)


class _Lexer:
    """Header tokens (words and braces) with their offsets; ``None`` at end of file."""

    def __init__(self, src: _Text):
        self.src = src
        self._it = _TOKEN.finditer(src.text)
        self._peeked: tuple[str | None, int] | None = None
        self.end = 0  # offset just past the last token taken

    def peek(self) -> tuple[str | None, int]:
        if self._peeked is None:
            m = next(self._it, None)
            self._peeked = (None, len(self.src.text)) if m is None else (m.group(), m.start())
        return self._peeked

    def next(self) -> tuple[str | None, int]:
        tok = self.peek()
        self._peeked = None
        if tok[0] is not None:
            self.end = tok[1] + len(tok[0])
        return tok

    def number(self, what: str) -> float:
        tok, pos = self.next()
        if tok is None or not _NUMBER.match(tok):
            raise self.src.error(pos, f"expected a number for {what}, found {_show(tok)}")
        v = float(tok)
        if not np.isfinite(v):
            raise self.src.error(pos, f"expected a finite number for {what}, found {_show(tok)}")
        if abs(v) > FLOAT32_MAX:
            raise self.src.error(pos, f"expected a number within float32 range (|x| <= {FLOAT32_MAX:.7g}) "
                                      f"for {what}, found {_show(tok)}")
        return v

    def expect(self, word: str, context: str) -> int:
        tok, pos = self.next()
        if tok is None or tok.lower() != word.lower():
            raise self.src.error(pos, f"expected {word!r} {context}, found {_show(tok)}")
        return pos


@dataclass
class BvhEndSite:
    """An ``End Site`` block: a leaf point, not a bone. offset : ndarray (3,)."""

    offset: np.ndarray
    line: int = 0
    column: int = 0


@dataclass
class BvhJoint:
    """One ROOT or JOINT of the parse tree.

    offset : ndarray (3,) as written; channels : canonical channel names in file order;
    children : joints and End Sites in file order; parent : index in ``BvhDocument.joints`` (-1 root).
    """

    name: str
    offset: np.ndarray
    channels: list[str]
    children: list[Union["BvhJoint", BvhEndSite]] = field(default_factory=list)
    parent: int = -1
    line: int = 0
    column: int = 0

    @property
    def joints(self) -> list["BvhJoint"]:
        return [c for c in self.children if isinstance(c, BvhJoint)]

    @property
    def end_sites(self) -> list[BvhEndSite]:
        return [c for c in self.children if isinstance(c, BvhEndSite)]

    @property
    def rotation_order(self) -> str:
        """Rotation axes in file order, e.g. ``"ZXY"`` ('' when the joint has no rotation channels)."""
        return "".join(c[0] for c in self.channels if c.endswith("rotation"))


def _decode(data: bytes) -> str:
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def _read_path(path: str | os.PathLike) -> tuple[str, str]:
    data, p = read_file_bytes(path, BvhError, MAX_FILE_BYTES)
    return _decode(data), p


class BvhDocument:
    """The parse tree of one BVH file.

    root : BvhJoint
    joints : list of BvhJoint, hierarchy (depth-first) order; ``joints[0]`` is the root
    declared_frames : int or None
        The ``Frames:`` value as written (None: the file has no MOTION section).
    frame_time_text : str or None, frame_time : float
        ``Frame Time:`` as written and its value (1/30 when there is no MOTION section).
    motion : ndarray, shape (n_frames, n_channels), float64
        The kept frames (see the module docstring for the policy), channels in hierarchy order.
    warnings : list of str
    path : str or None
    """

    def __init__(self, root: BvhJoint, joints: list[BvhJoint], declared_frames: int | None,
                 frame_time_text: str | None, frame_time: float, motion: np.ndarray,
                 warnings: list[str] | None = None, path: str | None = None):
        self.root = root
        self.joints = joints
        self.declared_frames = declared_frames
        self.frame_time_text = frame_time_text
        self.frame_time = float(frame_time)
        self.motion = motion
        self.warnings = list(warnings or [])
        self.path = path

    # ----------------------------------------------------------------- reading
    @classmethod
    def parse(cls, source: Source, path: str | None = None) -> "BvhDocument":
        """Parse BVH from text (str containing a line break or starting with HIERARCHY), bytes,
        a path (str or PathLike) or a readable stream (text or binary)."""
        if isinstance(source, (bytes, bytearray, memoryview)):
            return cls.parse_text(_decode(bytes(source)), path)
        if isinstance(source, os.PathLike):
            return cls.parse_file(source)
        if isinstance(source, str):
            head = source.lstrip()[:9].upper()
            if "\n" in source or "\r" in source or head == "HIERARCHY" or not source.strip():
                return cls.parse_text(source, path)
            return cls.parse_file(source)
        read = getattr(source, "read", None)
        if read is None:
            raise LociTypeError(f"Expected BVH text, bytes, a path or a stream, got {type(source).__name__}.")
        try:
            data = read(MAX_FILE_BYTES + 1)
        except (OSError, UnicodeDecodeError) as exc:
            raise BvhError(f"cannot read stream: {exc}", path=path) from None
        name = getattr(source, "name", None)
        path = path if path is not None else (name if isinstance(name, str) else None)
        text = _decode(bytes(data)) if isinstance(data, (bytes, bytearray)) else str(data)
        return cls.parse_text(text, path)

    @classmethod
    def parse_file(cls, path: str | os.PathLike) -> "BvhDocument":
        text, p = _read_path(path)
        return cls.parse_text(text, p)

    @classmethod
    def parse_text(cls, text: str, path: str | None = None) -> "BvhDocument":
        if len(text) > MAX_FILE_BYTES:
            raise BvhError(f"text of {len(text)} characters is longer than the limit of {MAX_FILE_BYTES} "
                           f"(loci_ecs.io.bvh.MAX_FILE_BYTES)", path=None if path is None else str(path))
        src = _Text(text, None if path is None else str(path))
        try:
            return _parse(src)
        except RecursionError:  # not expected (the parser is iterative), but never escape
            raise BvhError("file too deeply nested", path=src.path) from None

    # ----------------------------------------------------------------- facts
    @property
    def n_channels(self) -> int:
        return sum(len(j.channels) for j in self.joints)

    @property
    def n_frames(self) -> int:
        return int(self.motion.shape[0])

    # ----------------------------------------------------------------- writing
    def to_text(self, precision: int | None = None) -> str:
        """The document as BVH text (tab indents, LF line ends).

        precision : digits after the point for motion values (``%.{precision}f``); None writes the
        shortest text that reads back to the same float64, so ``parse(doc.to_text())`` keeps the
        motion bit for bit.
        """
        out: list[str] = ["HIERARCHY"]
        stack: list[tuple[object, int]] = [(self.root, 0)]
        while stack:
            node, depth = stack.pop()
            ind = "\t" * depth
            if isinstance(node, str):
                out.append(ind + "}")
                continue
            if isinstance(node, BvhEndSite):
                out += [ind + "End Site", ind + "{", ind + "\tOFFSET " + " ".join(_fmt_exact(v) for v in node.offset),
                        ind + "}"]
                continue
            kw = "ROOT" if node is self.root else "JOINT"
            out += [f"{ind}{kw} {node.name}", ind + "{",
                    ind + "\tOFFSET " + " ".join(_fmt_exact(v) for v in node.offset)]
            out.append(ind + f"\tCHANNELS {len(node.channels)}" + "".join(" " + c for c in node.channels))
            stack.append(("}", depth))
            for child in reversed(node.children):
                stack.append((child, depth + 1))
        if self.declared_frames is not None or self.n_frames:
            out += ["MOTION", f"Frames: {self.n_frames}", f"Frame Time: {self.frame_time_text or repr(self.frame_time)}"]
            if self.motion.shape[1]:
                if precision is None:
                    out += [" ".join(map(repr, row)) for row in self.motion.tolist()]
                else:
                    row_fmt = " ".join([f"%.{int(precision)}f"] * self.motion.shape[1])
                    out += [row_fmt % tuple(row) for row in self.motion.tolist()]
            else:
                out += [""] * self.n_frames
        return "\n".join(out) + "\n"

    def write(self, path: str | os.PathLike, precision: int | None = None) -> None:
        Path(path).write_text(self.to_text(precision), encoding="utf-8", newline="\n")

    # ----------------------------------------------------------------- compiling
    def compile(self, first_frame_as_bind_pose: bool = False) -> Mocap:
        """Skeleton + quaternion clip; see the module docstring for semantics and the bind pose."""
        return _compile(self, first_frame_as_bind_pose)


def _fmt_exact(v: float) -> str:
    s = f"{v:.6f}"
    return s if float(s) == v else repr(float(v))


# --------------------------------------------------------------------------- parser

def _read_name(lx: _Lexer, kw: str) -> tuple[str, int]:
    parts: list[str] = []
    first_pos = lx.peek()[1]
    while True:
        tok, pos = lx.next()
        if tok == "{":
            if not parts:
                raise lx.src.error(pos, f"expected a joint name after {kw}, found '{{'")
            return " ".join(parts), first_pos
        if tok is None:
            raise lx.src.error(pos, f"expected a joint name after {kw}, found end of file" if not parts
                               else f"expected '{{' after {kw} name, found end of file")
        # the first word is the name whatever it says (files name joints 'End' or 'root');
        # a keyword after it means the '{' is missing
        if parts and tok.lower() in _KEYWORDS:
            raise lx.src.error(pos, f"expected '{{' after {kw} name, found {_show(tok)}")
        parts.append(tok)


def _read_offset(lx: _Lexer, owner: str) -> np.ndarray:
    return np.array([lx.number(f"OFFSET {a} of {owner}") for a in "XYZ"])


def _read_channels(lx: _Lexer, owner: str) -> list[str]:
    tok, pos = lx.next()
    if tok is None or not _INTEGER.match(tok):
        raise lx.src.error(pos, f"expected a channel count after CHANNELS in {owner}, found {_show(tok)}")
    n = int(tok) if len(tok) <= _MAX_COUNT_DIGITS else _MAX_CHANNELS + 1
    if n > _MAX_CHANNELS:
        raise lx.src.error(pos, f"expected at most {_MAX_CHANNELS} channels in {owner}, found {_show(tok)}")
    chans: list[str] = []
    for k in range(n):
        tok, pos = lx.next()
        name = _CHANNELS.get(tok.lower()) if tok is not None else None
        if name is None:
            if tok is None or tok.lower() in _KEYWORDS:
                raise lx.src.error(pos, f"expected {n} channel names after 'CHANNELS {n}' in {owner}, "
                                        f"found {k} then {_show(tok)}")
            raise lx.src.error(pos, f"expected a channel name (Xposition ... Zrotation) in {owner}, found {_show(tok)}")
        if name in chans:
            raise lx.src.error(pos, f"expected each channel once in {owner}, found {name} twice")
        chans.append(name)
    return chans


def _parse(src: _Text) -> BvhDocument:
    lx = _Lexer(src)
    lx.expect("HIERARCHY", "at the start of the file")
    tok, pos = lx.next()
    if tok is None or tok.lower() != "root":
        raise src.error(pos, f"expected 'ROOT' after HIERARCHY, found {_show(tok)}")
    joints: list[BvhJoint] = []

    def open_joint(kw: str, parent: int, kw_pos: int) -> BvhJoint:
        name, _ = _read_name(lx, kw)
        line, col = src.where(kw_pos)
        j = BvhJoint(name=name, offset=None, channels=None, parent=parent, line=line, column=col)  # type: ignore[arg-type]
        joints.append(j)
        return j

    root = open_joint("ROOT", -1, pos)
    stack: list[int] = [0]  # indices of open joints
    while stack:
        cur = joints[stack[-1]]
        owner = f"joint {cur.name!r}"
        tok, pos = lx.next()
        low = None if tok is None else tok.lower()
        if low == "offset":
            if cur.offset is not None:
                raise src.error(pos, f"expected one OFFSET in {owner}, found a second")
            cur.offset = _read_offset(lx, owner)
        elif low == "channels":
            if cur.channels is not None:
                raise src.error(pos, f"expected one CHANNELS line in {owner}, found a second")
            cur.channels = _read_channels(lx, owner)
        elif low == "joint":
            if len(stack) >= MAX_DEPTH:
                raise src.error(pos, f"expected joints nested at most {MAX_DEPTH} deep "
                                     f"(loci_ecs.io.bvh.MAX_DEPTH), found a deeper JOINT")
            child = open_joint("JOINT", stack[-1], pos)
            cur.children.append(child)
            stack.append(len(joints) - 1)
        elif low == "end":
            t2, p2 = lx.next()
            if t2 is None or t2.lower() != "site":
                raise src.error(p2, f"expected 'Site' after 'End' in {owner}, found {_show(t2)}")
            lx.expect("{", "after End Site")
            t3, p3 = lx.next()
            if t3 is None or t3.lower() != "offset":
                raise src.error(p3, f"expected OFFSET in End Site of {owner}, found {_show(t3)}")
            off = _read_offset(lx, f"End Site of {owner}")
            t4, p4 = lx.next()
            if t4 != "}":
                raise src.error(p4, f"expected '}}' to close End Site of {owner}, found {_show(t4)}")
            line, col = src.where(pos)
            cur.children.append(BvhEndSite(off, line, col))
        elif tok == "}":
            if cur.offset is None:
                raise src.error(pos, f"expected OFFSET in {owner} before '}}'")
            if cur.channels is None:
                cur.channels = []
            stack.pop()
        elif tok is None:
            raise src.error(pos, f"expected '}}' to close {owner} (opened at line {cur.line}), found end of file")
        else:
            raise src.error(pos, f"expected OFFSET, CHANNELS, JOINT, End Site or '}}' in {owner}, found {_show(tok)}")

    warnings: list[str] = []
    n_channels = sum(len(j.channels) for j in joints)
    tok, pos = lx.next()
    if tok is None:
        warnings.append("no MOTION section: the clip holds one rest-pose frame")
        return BvhDocument(root, joints, None, None, 1.0 / 30.0, np.zeros((0, n_channels)), warnings, src.path)
    if tok.lower() == "root":
        raise src.error(pos, "expected 'MOTION' after the hierarchy, found a second 'ROOT' (multiple roots are not supported)")
    if tok.lower() != "motion":
        raise src.error(pos, f"expected 'MOTION' after the hierarchy, found {_show(tok)}")
    frames_text = _keyword_value(lx, ("frames:",), "Frames:", integer=True)
    frames_pos = lx.end - len(frames_text)
    if len(frames_text.lstrip("+").lstrip("0")) > _MAX_COUNT_DIGITS:
        raise src.error(frames_pos, f"expected a frame count below 10**{_MAX_COUNT_DIGITS} after 'Frames:', "
                                    f"found a {len(frames_text)}-digit number")
    declared = int(frames_text)
    ft_text = _keyword_value(lx, ("frame", "time:"), "Frame Time:", integer=False)
    frame_time = float(ft_text)
    if not frame_time > 0.0:
        raise src.error(lx.end - len(ft_text), f"expected a Frame Time > 0 seconds, found {ft_text!r}")
    if not _FLOAT32_TINY <= frame_time <= FLOAT32_MAX:
        raise src.error(lx.end - len(ft_text), f"expected a Frame Time within float32 range "
                                               f"({_FLOAT32_TINY:.3g} to {FLOAT32_MAX:.7g} s), found {ft_text!r}")
    _check_motion_size(src, lx.end, declared, frames_pos, len(joints), n_channels)
    motion = _parse_motion(src, lx.end, declared, joints, n_channels, warnings)
    _check_motion_range(src, lx.end, motion, joints)
    return BvhDocument(root, joints, declared, ft_text, frame_time, motion, warnings, src.path)


def _keyword_value(lx: _Lexer, words: tuple[str, ...], label: str, integer: bool) -> str:
    """Read e.g. ``Frames: 12`` / ``Frames:12`` / ``Frame Time: .0083``; returns the value text."""
    for k, word in enumerate(words):
        tok, pos = lx.next()
        low = "" if tok is None else tok.lower()
        last = k == len(words) - 1
        if last and low.startswith(word) and len(low) > len(word):
            value, vpos = tok[len(word):], pos + len(word)
            break
        if low != word:
            # tolerate a detached colon: "Frames :"
            if last and low == word[:-1]:
                t2, p2 = lx.peek()
                if t2 == ":":
                    lx.next()
                    continue
            raise lx.src.error(pos, f"expected '{label}' after MOTION, found {_show(tok)}")
    else:
        value, vpos = lx.next()
    pattern = _INTEGER if integer else _NUMBER
    if value is None or not pattern.match(value):
        kind = "a whole number" if integer else "a number"
        raise lx.src.error(vpos, f"expected {kind} after '{label}', found {_show(value)}")
    if not integer and not np.isfinite(float(value)):
        raise lx.src.error(vpos, f"expected a finite number after '{label}', found {_show(value)}")
    return value


def _check_motion_size(src: _Text, start: int, declared: int, frames_pos: int, n_joints: int, n_channels: int) -> None:
    """Refuse, before anything is allocated, a motion block that could exceed MAX_FRAME_VALUES."""
    rest = len(src.text) - start
    if n_channels:
        most = min(declared, (rest + 1) // (2 * n_channels))  # a value is at least a digit and a separator
    else:
        most = min(declared, max(1, _count_lines(src.text, start)))
    width = max(n_channels, n_joints)
    if most * width > MAX_FRAME_VALUES:
        raise src.error(frames_pos, f"expected at most {MAX_FRAME_VALUES} motion values (frames x max(channels, "
                                    f"joints), loci_ecs.io.bvh.MAX_FRAME_VALUES), found room for {most} frames "
                                    f"x {width}")


def _count_lines(text: str, start: int) -> int:
    """Line ends after the line holding offset ``start`` (the Frame Time line): rows a file with no
    channels can hold, one empty line per frame as the writer puts them."""
    n = text.count("\n", start) + text.count("\r", start) - text.count("\r\n", start)
    return max(0, n - 1)


def _check_motion_range(src: _Text, start: int, motion: np.ndarray, joints: list[BvhJoint]) -> None:
    """A motion value beyond float32 range is an error at its token (it would load as inf)."""
    if motion.size == 0:
        return
    big = np.abs(motion) > FLOAT32_MAX
    if not big.any():
        return
    k = int(np.argmax(big.ravel()))
    C = motion.shape[1]
    pos = next(itertools.islice(_WORD.finditer(src.text, start), k, None)).start()
    raise src.error(pos, f"expected motion values within float32 range (|x| <= {FLOAT32_MAX:.7g}), found "
                         f"{_show(src.text[pos:pos + 40].split()[0])} in frame {k // C + 1} "
                         f"(channel {k % C + 1} of {C}, {_channel_label(joints, k % C)})")


def _channel_label(joints: list[BvhJoint], c: int) -> str:
    for j in joints:
        if c < len(j.channels):
            return f"{j.name} {j.channels[c]}"
        c -= len(j.channels)
    return "?"


def _parse_motion(src: _Text, start: int, declared: int, joints: list[BvhJoint], n_channels: int,
                  warnings: list[str]) -> np.ndarray:
    C = n_channels
    if C == 0:  # frames hold no values: believe 'Frames:' only as far as the file has rows for it
        rows = max(1, _count_lines(src.text, start))
        if declared > rows:
            warnings.append(f"'Frames: {declared}' but a file without channels has room for only {rows} "
                            f"frames (one line each); kept {rows}")
            declared = rows
    rest = src.text[start:]
    need = declared * C
    if need and rest and not rest.isspace():
        # the common case: one row per frame, exactly the declared frames (any line ends)
        try:
            vals = np.loadtxt(rest.splitlines(), dtype=np.float64, comments=None, ndmin=2)
        except ValueError:
            vals = None
        if vals is not None and vals.shape == (declared, C) and np.isfinite(vals).all():
            return vals
    toks = rest.split()
    if len(toks) == need:  # frames wrapped over several lines, or odd spacing
        try:
            vals = np.array(toks, dtype=np.float64)
        except ValueError:
            vals = None
        if vals is not None and np.isfinite(vals).all():
            return vals.reshape(declared, C)
    # careful path: find the numeric prefix, then apply the policy
    head = toks[:need]
    vals = None
    try:
        vals = np.array(head, dtype=np.float64)
        finite = np.isfinite(vals)
        n_ok = len(head) if finite.all() else int(np.argmin(finite))
    except ValueError:
        n_ok = len(head)
        for k, t in enumerate(head):
            try:
                ok = np.isfinite(float(t))
            except ValueError:
                ok = False
            if not ok:
                n_ok = k
                break
    def pos_of(k: int) -> int:
        """Offset of the k-th motion token (only called on the careful path)."""
        return next(itertools.islice(_WORD.finditer(src.text, start), k, None)).start()

    if n_ok >= need:
        if len(toks) > need:
            line, _ = src.where(pos_of(need))
            warnings.append(f"line {line}: {len(toks) - need} values after the declared {declared} frames "
                            f"(more rows than 'Frames:' says, or trailing text) were ignored")
        if vals is None or vals.size != need:
            vals = np.array([float(t) for t in head], dtype=np.float64)
        return vals.reshape(declared, C)
    complete = n_ok // C if C else declared
    if n_ok < len(toks):  # a bad token inside the declared range
        bad_pos = pos_of(n_ok)
        line, col = src.where(bad_pos)
        if n_ok % C:
            prev_line, _ = src.where(pos_of(n_ok - 1))
            if prev_line == line:
                raise BvhError(f"expected a number in frame {complete + 1} of {declared} "
                               f"(channel {n_ok % C + 1} of {C}, {_channel_label(joints, n_ok % C)}), "
                               f"found {_show(toks[n_ok])}", line, col, src.path)
            warnings.append(f"line {prev_line}: partial frame {complete + 1} ({n_ok % C} of {C} values) dropped")
        warnings.append(f"line {line}, column {col}: text after frame {complete} ignored: {_show(toks[n_ok])}")
    elif n_ok % C:
        line, _ = src.where(pos_of(n_ok - 1))
        warnings.append(f"line {line}: trailing partial frame {complete + 1} ({n_ok % C} of {C} values) dropped")
    if complete == 0:
        where = pos_of(n_ok) if n_ok < len(toks) else len(src.text)
        raise src.error(where, f"expected {declared} frames of {C} values after 'Frame Time:', found no complete frame")
    warnings.append(f"'Frames: {declared}' but only {complete} complete frames present; kept {complete}")
    if vals is None or vals.size < complete * C:
        vals = np.array([float(t) for t in head[: complete * C]], dtype=np.float64)
    return np.ascontiguousarray(vals[: complete * C]).reshape(complete, C)


# --------------------------------------------------------------------------- compiler

def _layout(joints: list[BvhJoint]):
    """Column indices: rotation groups by padded order, and position (joint, axis, column) triples."""
    rot_groups: dict[str, tuple[list[int], list[list[int]]]] = {}
    pos_j: list[int] = []
    pos_a: list[int] = []
    pos_c: list[int] = []
    col = 0
    for j, joint in enumerate(joints):
        axes: list[str] = []
        cols: list[int] = []
        for ch in joint.channels:
            axis = ch[0]
            if ch.endswith("rotation"):
                axes.append(axis)
                cols.append(col)
            else:
                pos_j.append(j)
                pos_a.append(_AXIS[axis])
                pos_c.append(col)
            col += 1
        if axes:
            missing = [a for a in "XYZ" if a not in axes]
            order = "".join(axes + missing)
            cols += [-1] * len(missing)
            js, cs = rot_groups.setdefault(order, ([], []))
            js.append(j)
            cs.append(cols)
    return rot_groups, np.array(pos_j, dtype=np.int64), np.array(pos_a, dtype=np.int64), np.array(pos_c, dtype=np.int64)


def _rest_row(joints: list[BvhJoint]) -> np.ndarray:
    row = []
    for joint in joints:
        for ch in joint.channels:
            row.append(joint.offset[_AXIS[ch[0]]] if ch.endswith("position") else 0.0)
    return np.array([row], dtype=np.float64).reshape(1, -1)


def _unique_names(joints: list[BvhJoint], warnings: list[str]) -> list[str]:
    names: list[str] = []
    seen: set[str] = set()
    for j in joints:
        name = j.name
        if name in seen:
            k = 1
            while f"{name}.{k}" in seen:
                k += 1
            new = f"{name}.{k}"
            warnings.append(f"line {j.line}: duplicate joint name {name!r} renamed {new!r}")
            name = new
        seen.add(name)
        names.append(name)
    return names


def _check_reach(doc: BvhDocument, offsets: np.ndarray, root_positions: np.ndarray,
                 translations: np.ndarray | None) -> None:
    """Refuse offsets/positions that could add up beyond float32 along the skeleton.

    Rotations keep lengths, so a model-space joint position is at most the root position plus the
    sum of every joint's largest offset (or translation) in norm; over ``FLOAT32_MAX`` the float32
    forward kinematics of the runtime could overflow to inf.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        per = np.abs(offsets).max(axis=1)
        if translations is not None:
            per = np.maximum(per, np.abs(translations).max(axis=(0, 2)))
        per[0] = max(per[0], float(np.abs(root_positions).max()))
        reach = float(per.sum()) * np.sqrt(3.0)
    if reach <= FLOAT32_MAX:
        return
    j = doc.joints[int(np.argmax(per))]
    raise BvhError(f"expected offsets and positions that add up to less than {FLOAT32_MAX:.7g} along the "
                   f"skeleton (float32 model-space positions would overflow), found joint {j.name!r} "
                   f"with |value| {per.max():.3g}", j.line or None, j.column or None, doc.path)


def _compile(doc: BvhDocument, first_frame_as_bind_pose: bool) -> Mocap:
    joints = doc.joints
    warnings = list(doc.warnings)
    B = len(joints)
    motion = doc.motion
    if motion.shape[0] == 0:
        if doc.declared_frames is not None:
            warnings.append("'Frames: 0': the clip holds one rest-pose frame")
        motion = _rest_row(joints)
    F = motion.shape[0]
    offsets = np.array([j.offset for j in joints], dtype=np.float64).reshape(B, 3)
    parents = np.array([j.parent for j in joints], dtype=np.int32)
    rot_groups, pos_j, pos_a, pos_c = _layout(joints)

    rotations = np.zeros((F, B, 4))
    rotations[..., 3] = 1.0
    padded = any((np.asarray(cs) < 0).any() for _, cs in rot_groups.values())
    src = np.concatenate([motion, np.zeros((F, 1))], axis=1) if padded else motion
    for order, (js, cs) in rot_groups.items():
        cols = np.asarray(cs, dtype=np.int64)
        cols[cols < 0] = src.shape[1] - 1
        rotations[:, js] = euler_to_quat(src[:, cols], order)

    root_positions = np.repeat(offsets[None, 0], F, axis=0)
    is_root = pos_j == 0
    root_positions[:, pos_a[is_root]] = motion[:, pos_c[is_root]]
    translations = None
    if (~is_root).any():
        translations = np.repeat(offsets[None], F, axis=0)
        translations[:, pos_j, pos_a] = motion[:, pos_c]
        translations[:, 0] = root_positions

    _check_reach(doc, offsets, root_positions, translations)
    rest = offsets.copy()
    bind = None
    if first_frame_as_bind_pose:
        bind = rotations[0].copy()
        if translations is not None:
            moved = np.unique(pos_j)
            rest[moved] = translations[0, moved]
        rest[0] = root_positions[0]

    names = _unique_names(joints, warnings)
    try:
        skeleton = Skeleton(names, parents, rest, bind)
    except ValueError as exc:  # e.g. a non-unit bind pose that normalises to NaN; keep the contract
        raise BvhError(f"cannot build the skeleton: {exc}", path=doc.path) from None
    clip = SampledClip(doc.frame_time, rotations, root_positions, translations,
                       name=Path(doc.path).stem if doc.path else "")
    end_sites: dict[int, np.ndarray] = {}
    for i, j in enumerate(joints):
        sites = j.end_sites
        if sites:
            end_sites[i] = np.array(sites[0].offset, dtype=np.float64)
            if len(sites) > 1:
                warnings.append(f"line {j.line}: joint {j.name!r} has {len(sites)} End Sites; only the first is kept")
    return Mocap(skeleton=skeleton, clip=clip, channels=tuple(tuple(j.channels) for j in joints), offsets=offsets,
                 end_sites=end_sites, warnings=warnings, source=doc.path)


# --------------------------------------------------------------------------- Mocap -> document

def mocap_to_document(mocap: Mocap) -> BvhDocument:
    """A parse tree that writes ``mocap`` out: each joint's own channel order, Euler angles from
    ``quat_to_euler`` in that order, positions from the root track / translations."""
    sk = mocap.skeleton
    clip = mocap.clip
    B, F = sk.n_bones, clip.n_frames
    joints: list[BvhJoint] = []
    for i in range(B):
        chans = []
        for c in mocap.channels[i]:
            if c.lower() not in _CHANNELS:
                raise LociValueError(f"Expected channel names among {sorted(_CHANNELS.values())}, got {c!r}.")
            chans.append(_CHANNELS[c.lower()])
        j = BvhJoint(name=sk.names[i], offset=np.array(mocap.offsets[i]), channels=chans,
                     parent=int(sk.parents[i]))
        joints.append(j)
        if i:
            joints[j.parent].children.append(j)
    for i, off in mocap.end_sites.items():
        joints[int(i)].children.append(BvhEndSite(np.asarray(off, dtype=np.float64)))
    rot_groups, pos_j, pos_a, pos_c = _layout(joints)
    C = sum(len(j.channels) for j in joints)
    motion = np.zeros((F, C + 1))  # last column soaks up the padded (unlisted) axes
    for order, (js, cs) in rot_groups.items():
        cols = np.asarray(cs, dtype=np.int64)
        cols[cols < 0] = C
        euler = quat_to_euler(clip.rotations[:, js], order)  # (F, k, 3)
        motion[:, cols] = euler
    if clip.translations is not None:
        trans = clip.translations
    else:
        trans = np.broadcast_to(mocap.offsets[None], (F, B, 3))
    values = trans[:, pos_j, pos_a]
    is_root = pos_j == 0
    values[:, is_root] = clip.root_positions[:, pos_a[is_root]]
    motion[:, pos_c] = values
    return BvhDocument(joints[0], joints, F, repr(float(clip.frame_time)), clip.frame_time,
                       np.ascontiguousarray(motion[:, :C]), [], mocap.source)


# --------------------------------------------------------------------------- one-call forms

def load_bvh(path: Source, *, first_frame_as_bind_pose: bool = False, scale: float | str = 1.0) -> Mocap:
    """Read a BVH file (path, text, bytes or stream) into a :class:`Mocap`; raises :class:`BvhError`.

    scale : multiply every length by this factor (e.g. 0.01 for a file in centimetres, to get
        metres), or ``"auto"``: detect the file's unit from the figure's standing height
        (:func:`loci_ecs.io.units.detect_unit`) and convert to metres; a take whose unit is not
        recognised (e.g. an elephant) stays in file units (``mocap.detected_unit == "unknown"``,
        ``mocap.unit is None``). ``mocap.scale`` records the factor applied.
    """
    mocap = BvhDocument.parse(path).compile(first_frame_as_bind_pose=first_frame_as_bind_pose)
    return apply_scale(mocap, scale)


def apply_scale(mocap: Mocap, scale: float | str) -> Mocap:
    """``mocap`` scaled by a factor, or converted to metres by ``"auto"`` (see :func:`load_bvh`)."""
    from loci_ecs.io.units import detect_unit

    if isinstance(scale, str):
        if scale != "auto":
            raise LociValueError(f"Expected `scale` as a number or 'auto', got {scale!r}.")
        guess = detect_unit(mocap)
        out = mocap.scaled(guess.scale) if guess.scale != 1.0 else mocap
        out.detected_unit = guess.unit
        out.unit = "m" if guess.unit != "unknown" else None
        return out
    try:
        f = float(scale)
    except (TypeError, ValueError):
        raise LociValueError(f"Expected `scale` as a number or 'auto', got {scale!r}.") from None
    return mocap if f == 1.0 else mocap.scaled(f)


def save_bvh(mocap_or_document: Mocap | BvhDocument, path: str | os.PathLike, precision: int = 6) -> None:
    """Write a :class:`Mocap` (each joint's own channel order, ``%.{precision}f`` values) or a
    :class:`BvhDocument` (as parsed; ``precision`` applies to its motion values too)."""
    doc = mocap_or_document if isinstance(mocap_or_document, BvhDocument) else mocap_to_document(mocap_or_document)
    doc.write(path, precision)
