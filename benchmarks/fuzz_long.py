"""Long fuzz of the mocap readers and actor scripts: N BVH, M ASF/AMC and K script mutants, each
with a deadline.

Usage: python benchmarks/fuzz_long.py [--bvh 100000] [--asf 10000] [--script 10000] [--timeout 10]
                                      [--workers 2] [--seed 0] [--data ../shared/data] [--save DIR]

Every input runs in a worker process under an address-space limit (``--memory-mb``), so an
unbounded allocation shows up as a MemoryError escape instead of swapping the machine, and with a
per-input deadline: a worker that does not answer in ``--timeout`` seconds is killed and the input
counted as a hang; a worker that dies is a crash. Outcomes:

    ok        loaded; for BVH also: every array the runtime takes is finite in float32, and the
              clip has no more frames than the file has bytes; for scripts: the script also spawns
              (two actors), steps 12 random frames with random parameters and activity switches,
              and every pose stays finite
    located   a LociError (BvhError/AsfAmcError/ScriptError with a line) - the wanted failure
    unlocated a LociError without a line for an input that came from text (counted, listed)
    escape    any other exception (listed by type and message)
    bad       loaded, but values overflow float32 or the frame count exceeds the file; a script that
              parsed but then failed to spawn or step, or gave a non-finite pose (listed)
    hang      no answer within the deadline;  crash: the worker died

Script mutants start from demos/scripts/*.xml and a rich seed that uses every element, with clip
names served by a synthetic loader (procedural clips on the procedural humanoid, no files). They are
byte-mutated as above with hostile tokens (entities, DOCTYPEs, numbers beyond the limits), or
generated with a hostile shape: DOCTYPE + entity amplification, long ``<use>`` chains, doubling
defines, long sequences, deep nesting, numbers at and beyond every bound.

``--scaling`` instead prints load / FK times of BVH chains (1k to 10k deep, the MAX_DEPTH limit)
and Hierarchy build times of 100k / 300k chains (medians of 3), to show they grow linearly;
``--script-scaling`` prints script parse times of sequences of 1k stages x 1..9 activities (up to
the element limit) and of a long sequence past the children limit (refused).

Inputs are generated from (seed, index), so any listed input is reproduced by ``--only INDEX``;
with ``--save DIR`` the inputs behind escapes, hangs, crashes and bad loads are written there.
Mutants: corpus files truncated / spliced / byte-mutated / with hostile tokens inserted or parts
deleted, and files generated from scratch with hostile sizes and values (counts with thousands of
digits, CHANNELS 0 everywhere with huge Frames:, values beyond float32, deep nesting).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import tempfile
import time
import traceback
from collections import Counter
from multiprocessing import connection, get_context
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent

BVH_TOKENS = [b"{", b"}", b" ", b"\n", b"\r", b"\t", b"-", b".", b"e", b"1e999", b"nan", b"inf", b"End Site",
              b"JOINT x", b"OFFSET", b"CHANNELS 3", b"CHANNELS 9", b"CHANNELS 0", b"MOTION", b"Frames: 99999999",
              b"Frames: 1000000000000", b"Frame Time: -1", b"Frame Time: 1e300", b"ROOT", b"\xff\xfe", b"\x00",
              b"Xrotation", b"Yposition", b"abc", b"0", b"9" * 400, b"9" * 5000, b"CHANNELS " + b"9" * 5000,
              b"Frames: " + b"9" * 5000, b"1e308", b"-1e308", b"1e39", b"3.5e38", b"1e-320", b"JOINT a { OFFSET 0 0 0"]
ASF_TOKENS = [b":root", b":bonedata", b":hierarchy", b":units", b"begin", b"end", b"order tx ty qz", b"order RX RX",
              b"dof rx rx rx", b"dof", b"axis", b"XYZ", b"XXY", b"direction", b"length", b"name", b"root", b"lhumerus",
              b"1e308", b"1e39", b"nan", b"inf", b"9" * 5000, b"\n", b" ", b"#", b"\x00", b"\xff", b"angle rad",
              b"limits (-inf inf)", b"1", b"-", b"root root", b"lfemur lfemur"]
HUGE = ["1e308", "-1e308", "3.5e38", "-3.4028236e38", "3.4e38", "1e39", "1e-320", "1e38", "0", "7"]
COUNTS = ["0", "1", "3", "6", "7", "99999999999", "9" * 19, "9" * 5000, "000000000000000000003", "+2"]
CHANNELS = ["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"]
SCRIPT_TOKENS = [b"<", b">", b"/>", b"</stage>", b'"', b"'", b"=", b" ", b"\n", b"&", b"&amp;", b"&#0;", b"&#x10FFFF;",
                 b"&lol;", b"<!DOCTYPE actor>", b'<!DOCTYPE a [<!ENTITY e "x">]>', b"<![CDATA[x]]>", b"<!--", b"-->",
                 b"<?pi?>", b"\xff", b"\x00", b"1e308", b"-1e308", b"1e39", b"1e20", b"3.7e6", b"1e-320", b"NaN",
                 b"INF", b"-0", b"0", b"-1", b"9" * 400, b' fade="1e308"', b' speed="1e39"', b' overlap="1e300"',
                 b' scale="0"', b' weight="-5"', b' weights="0 0"', b' duration="0"', b' start="1e9"',
                 b'<use ref="locomotion"/>', b'<use ref="move"/>', b"<speed scale=\"2\">", b"</speed>",
                 b'<stage><clip name="procedural:walk"/></stage>', b'<clip name="missing.bvh"/>',
                 b'<param name="p" default="1e39"/>', b'<param name="speed" default="0 0"/>', b"id=", b"ref=",
                 b"<blend weights=\"1\">", b"</blend>", b"<mask subtree=\"Nope\">"]
SCRIPT_CLIPS = ["procedural:idle", "procedural:walk", "procedural:run", "procedural:turn_left", "procedural:turn_right"]
SCRIPT_RICH = """<actor name="rich">
  <params><param name="s" default="1"/><param name="w" default="0.5 0.5"/><param name="m" default="0.5"/></params>
  <events><event name="e" clip="procedural:walk" time="0.5"/></events>
  <define id="d"><blendspace param="s" thresholds="0 1.4 3.5"><clip name="procedural:idle"/>
    <clip name="procedural:walk"><event name="f" time="0" bone="LeftFoot"/></clip><clip name="procedural:run"/></blendspace></define>
  <activities default="x" fade="100">
    <activity id="x" fade="5"><speed scale="s"><use ref="d"/></speed></activity>
    <activity id="y"><mask subtree="Spine" weight="m"><base><use ref="d"/></base><layer><clip name="procedural:idle"/></layer></mask></activity>
    <activity id="z"><additive reference="procedural:idle" weight="m"><delta><clip name="procedural:idle"/></delta>
      <base><blend param="w"><clip name="procedural:walk"/><clip name="procedural:run"/></blend></base></additive></activity>
    <activity id="q"><sequence loop="true"><stage overlap="200"><clip name="procedural:walk"/></stage>
      <stage overlap="100" duration="800"><timescale scale="2"><clip name="procedural:run"/></timescale></stage>
      <stage><blend weights="1 2"><clip name="procedural:idle"/><clip name="procedural:turn_left"/></blend></stage></sequence></activity>
  </activities>
</actor>
"""


# ----------------------------------------------------------------------------- inputs

def mutate(rng: np.random.Generator, data: bytes, donors: list[bytes], tokens: list[bytes]) -> bytes:
    out = bytearray(data)
    for _ in range(int(rng.integers(1, 5))):
        op = rng.choice(["truncate", "splice", "mutate", "insert", "delete"])
        n = len(out)
        pos = int(rng.integers(0, max(n, 1)))
        if op == "truncate":
            del out[pos:]
        elif op == "splice":
            other = donors[int(rng.integers(len(donors)))]
            a = int(rng.integers(0, max(len(other), 1)))
            b = int(rng.integers(a, min(len(other), a + 3000) + 1))
            out[pos:pos + int(rng.integers(0, 3001))] = other[a:b]
        elif op == "mutate":
            for _ in range(int(rng.integers(1, 9))):
                if out:
                    out[int(rng.integers(len(out)))] = int(rng.integers(256))
        elif op == "insert":
            out[pos:pos] = tokens[int(rng.integers(len(tokens)))]
        else:
            del out[pos:pos + int(rng.integers(1, 51))]
    return bytes(out)


def generated_bvh(rng: np.random.Generator) -> bytes:
    """A BVH built from scratch with a few hostile counts and values among ordinary ones."""
    def number() -> str:
        return HUGE[int(rng.integers(len(HUGE)))] if rng.random() < 0.03 else repr(float(rng.uniform(-1e3, 1e3)))

    deep = rng.random() < 0.02
    n_joints = int(rng.integers(10_000, 10_003)) if deep else int(rng.integers(1, 8))
    lines = ["HIERARCHY"]
    n_channels = 0
    depth = 0
    for j in range(n_joints):
        lines += [("ROOT" if j == 0 else "JOINT") + f" j{j}", "{", "OFFSET " + " ".join(number() for _ in range(3))]
        k = 0 if deep or rng.random() < 0.2 else int(rng.integers(0, 7))
        count = COUNTS[int(rng.integers(len(COUNTS)))] if rng.random() < 0.05 else str(k)
        lines.append(f"CHANNELS {count} " + " ".join(list(rng.permutation(CHANNELS))[:k]))
        n_channels += k
        depth += 1
        if not deep and rng.random() < 0.5 and j < n_joints - 1:
            if rng.random() < 0.5:
                lines += ["End Site", "{", "OFFSET " + " ".join(number() for _ in range(3)), "}"]
            if depth > 1:
                lines.append("}")
                depth -= 1
    lines += ["}"] * depth
    frames = COUNTS[int(rng.integers(len(COUNTS)))] if rng.random() < 0.1 else str(int(rng.integers(0, 5)))
    ft = ["0.1", "0.1", "0.0083", "1e300", "1e-320"][int(rng.integers(5))] if rng.random() < 0.2 else "0.0333"
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {ft}"]
    for _ in range(int(rng.integers(0, 5))):
        lines.append(" ".join(number() for _ in range(n_channels)))
    return ("\n".join(lines) + "\n" * int(rng.integers(0, 6))).encode()


def generated_script(rng: np.random.Generator) -> bytes:
    """A script with one hostile shape (see the module docstring), sized around the limits."""
    from loci_ecs import limits

    def clip() -> str:
        return f'<clip name="{SCRIPT_CLIPS[int(rng.integers(len(SCRIPT_CLIPS)))]}"/>'

    def wrap(body: str, head: str = "") -> str:
        return f'<actor>{head}<activities><activity id="a">{body}</activity></activities></actor>'

    shape = int(rng.integers(8))
    if shape == 0:  # DOCTYPE and entity amplification, after a random prolog
        levels = int(rng.integers(1, 12))
        ents = '<!ENTITY a0 "lol">' + "".join(f'<!ENTITY a{i} "{("&a%d;" % (i - 1)) * 10}">' for i in range(1, levels))
        prolog = "".join(rng.choice(["", "\n", '<?xml version="1.0"?>\n', "<!-- c -->", "  "], size=3))
        return (prolog + f"<!DOCTYPE actor [{ents}]>\n" + wrap(clip()).replace("<actor>", f'<actor name="&a{levels - 1};">')).encode()
    if shape == 1:  # a <use> chain around the depth limit, with or without nodes in between
        n = int(rng.integers(limits.SCRIPT_MAX_DEPTH - 3, 3 * limits.SCRIPT_MAX_DEPTH))
        inner = ('<speed scale="1"><use ref="d{}"/></speed>' if rng.random() < 0.5 else '<use ref="d{}"/>')
        defs = "".join(f'<define id="d{i}">{inner.format(i + 1)}</define>' for i in range(n))
        return wrap('<use ref="d0"/>', defs + f'<define id="d{n}">{clip()}</define>').encode()
    if shape == 2:  # doubling defines
        n = int(rng.integers(5, 40))
        defs = "".join(f'<define id="d{i}"><blend weights="1 1"><use ref="d{i + 1}"/><use ref="d{i + 1}"/></blend>'
                       f'</define>' for i in range(n))
        return wrap('<use ref="d0"/>', defs + f'<define id="d{n}">{clip()}</define>').encode()
    if shape == 3:  # a long sequence around the children limit
        n = int(rng.integers(limits.SCRIPT_MAX_CHILDREN - 2, limits.SCRIPT_MAX_CHILDREN + 3))
        ov = rng.choice(["0", "10", "1e300", "3.6e6"])
        return wrap("<sequence>" + "".join(f'<stage overlap="{ov}">{clip()}</stage>' for _ in range(n))
                    + "</sequence>").encode()
    if shape == 4:  # deep nesting
        n = int(rng.integers(limits.SCRIPT_MAX_DEPTH - 2, 200))
        return wrap('<speed scale="1">' * n + clip() + "</speed>" * n).encode()
    if shape == 5:  # numbers at and beyond the bounds, anywhere a number goes
        def num() -> str:
            return str(rng.choice(["1e308", "-1e308", "1e39", "1e20", "1e6", "-1e6", "1000001", "3.6e6", "3600001",
                                   "1e-320", "0", "-0", "1", "0.5", "-1", "2"]))
        body = (f'<sequence loop="true"><stage overlap="{num()}" duration="{num()}"><clip name="procedural:walk" '
                f'speed="{num()}" start="{num()}"/></stage><stage overlap="{num()}"><timescale scale="{num()}">'
                f'<blend weights="{num()} {num()}"><clip name="procedural:run"/><clip name="procedural:idle"/>'
                f'</blend></timescale></stage><stage><blendspace param="p" thresholds="{num()} {num()}">{clip()}'
                f'{clip()}</blendspace></stage></sequence>')
        text = wrap(body, f'<params><param name="p" default="{num()}"/></params>')
        return text.replace("<activities>", f'<activities fade="{num()}">').encode()
    if shape == 6:  # many elements
        groups = int(rng.integers(1, 3 * limits.SCRIPT_MAX_ELEMENTS // (2 * limits.SCRIPT_MAX_CHILDREN) + 2))
        seq = "<sequence>" + f"<stage>{clip()}</stage>" * limits.SCRIPT_MAX_CHILDREN + "</sequence>"
        acts = "".join(f'<activity id="a{j}">{seq}</activity>' for j in range(groups))
        return f"<actor><activities>{acts}</activities></actor>".encode()
    # vector parameters feeding a blend, with hostile defaults
    w = " ".join(str(rng.choice(["0", "1", "-1", "0.5", "1e39"])) for _ in range(2))
    return wrap(f'<blend param="w">{clip()}{clip()}</blend>', f'<params><param name="w" default="{w}"/></params>').encode()


class Inputs:
    """Deterministic inputs by (kind, index)."""

    def __init__(self, data_dir: Path, seed: int):
        self.seed = seed
        bvh = sorted(p for p in (data_dir / "bvh").glob("*.bvh") if p.stat().st_size < 40_000)
        self.bvh = [p.read_bytes() for p in bvh]
        self.asf = []
        for asf in sorted((data_dir / "asfamc").glob("*.asf")):
            for amc in sorted((data_dir / "asfamc").glob(asf.stem + "_*.amc")):
                lines = amc.read_bytes().split(b"\n")
                # the header and the first 40 frames (a frame is a number line and one line per bone)
                cut = [i for i, ln in enumerate(lines) if ln.strip().isdigit()]
                end = cut[40] if len(cut) > 40 else len(lines)
                self.asf.append((asf.read_bytes(), b"\n".join(lines[:end]) + b"\n"))
        if not self.bvh:
            raise SystemExit(f"no BVH corpus under {data_dir / 'bvh'}")
        self.scripts = [p.read_bytes() for p in sorted((REPO / "demos" / "scripts").glob("*.xml"))]
        self.scripts.append(SCRIPT_RICH.encode())

    def rng(self, kind: int, index: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, kind, index])

    def bvh_input(self, index: int) -> bytes:
        rng = self.rng(0, index)
        if rng.random() < 0.35:
            return generated_bvh(rng)
        return mutate(rng, self.bvh[int(rng.integers(len(self.bvh)))], self.bvh, BVH_TOKENS)

    def script_input(self, index: int) -> bytes:
        rng = self.rng(2, index)
        if rng.random() < 0.25:
            return generated_script(rng)
        return mutate(rng, self.scripts[int(rng.integers(len(self.scripts)))], self.scripts, SCRIPT_TOKENS)

    def asf_input(self, index: int) -> tuple[bytes, bytes]:
        rng = self.rng(1, index)
        asf, amc = self.asf[int(rng.integers(len(self.asf)))]
        which = rng.integers(3)
        if which != 1:
            asf = mutate(rng, asf, [a for a, _ in self.asf], ASF_TOKENS)
        if which != 0:
            amc = mutate(rng, amc, [m for _, m in self.asf], ASF_TOKENS)
        return asf, amc


# ----------------------------------------------------------------------------- one input

def _what(exc: BaseException) -> str:
    """The message without the location (so equal failures group together), digits folded."""
    import re
    return re.sub(r"\d+", "N", getattr(exc, "message", str(exc)))[:160]


def judge_bvh(data: bytes) -> tuple[str, str]:
    from loci_ecs.errors import LociError
    from loci_ecs.fk import local_to_model
    from loci_ecs.io import BvhDocument

    try:
        mocap = BvhDocument.parse(data).compile()
    except LociError as exc:
        return ("located" if getattr(exc, "line", None) else "unlocated"), f"{type(exc).__name__}: {_what(exc)}"
    clip = mocap.clip
    f32 = [mocap.skeleton.rest_offsets, clip.root_positions, clip.rotations]
    if clip.translations is not None:
        f32.append(clip.translations)
    if not all(np.isfinite(np.asarray(a, dtype=np.float32)).all() for a in f32):
        return "bad", "loaded arrays overflow float32"
    if clip.n_frames > max(1, len(data)):
        return "bad", f"{clip.n_frames} frames from {len(data)} bytes"
    if mocap.skeleton.n_bones <= 64:  # float32 FK stays finite (deep files: the bound check covers it)
        t = None if clip.translations is None else clip.translations.astype(np.float32)
        pos = local_to_model(mocap.skeleton, clip.rotations.astype(np.float32), t,
                             clip.root_positions.astype(np.float32))[1]
        if not np.isfinite(pos).all():
            return "bad", "float32 forward kinematics overflows"
    return "ok", ""


def judge_asf(asf: bytes, amc: bytes, tmp: Path) -> tuple[str, str]:
    from loci_ecs.errors import LociError
    from loci_ecs.io import load_asf_amc

    (tmp / "f.asf").write_bytes(asf)
    (tmp / "f.amc").write_bytes(amc)
    try:
        mocap = load_asf_amc(tmp / "f.asf", tmp / "f.amc")
    except LociError as exc:
        return ("located" if getattr(exc, "line", None) else "unlocated"), f"{type(exc).__name__}: {_what(exc)}"
    clip = mocap.clip
    if not all(np.isfinite(np.asarray(a, dtype=np.float32)).all()
               for a in (mocap.skeleton.rest_offsets, clip.root_positions, clip.rotations)):
        return "bad", "loaded arrays overflow float32"
    return "ok", ""


class _ScriptLoader:
    """Every clip name is a procedural clip of the procedural humanoid (by hash), no files;
    names with "missing" are not found."""

    def __init__(self):
        from loci_ecs.procedural import humanoid, locomotion_clips

        self.skeleton = humanoid()
        self.clips = locomotion_clips(self.skeleton)
        self.names = sorted(self.clips)

    def __call__(self, name, dirs):
        from loci_ecs.script import ClipNotFoundError

        if "missing" in name:
            raise ClipNotFoundError(name, [str(d) for d in dirs])
        key = name.split(":", 1)[1] if name.startswith("procedural:") else None
        if key not in self.clips:
            key = self.names[sum(name.encode()) % len(self.names)]
        return self.skeleton, self.clips[key]


def judge_script(data: bytes, loader, rng: np.random.Generator) -> tuple[str, str]:
    from loci_ecs.errors import LociError
    from loci_ecs.script import parse_script
    from loci_ecs.systems.simulation import Simulation

    try:
        script = parse_script(data, base_dir="/nonexistent-fuzz-dir", clip_loader=loader, source="fuzz.xml")
    except LociError as exc:
        return ("located" if getattr(exc, "line", None) else "unlocated"), f"{type(exc).__name__}: {_what(exc)}"
    try:  # what parses must also run: spawn, random parameters and activity switches, finite poses
        sim = Simulation()
        ids = [sim.spawn_script(script) for _ in range(2)]
        names = list(script.activities)
        for _ in range(12):
            for e in ids:
                for name, default in script.params.items():
                    width = len(default) if isinstance(default, tuple) else 1
                    v = rng.uniform(0.0, 3.0, width)
                    sim.set_param(e, name, v if width > 1 else float(v[0]))
                if rng.random() < 0.3:
                    sim.set_activity(e, names[int(rng.integers(len(names)))])
            sim.step(float(rng.uniform(0.0, 0.5)))
        for b in sim.banks:
            if b.n and not (np.isfinite(b.model_rotations[: b.n]).all() and np.isfinite(b.position[: b.n]).all()):
                return "bad", "non-finite pose after stepping a parsed script"
        sim.close()
    except LociError as exc:
        return "bad", f"parsed, then {type(exc).__name__}: {_what(exc)}"
    return "ok", ""


def worker(conn, data_dir: str, seed: int, memory_mb: int) -> None:
    if memory_mb:
        limit = memory_mb << 20
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    inputs = Inputs(Path(data_dir), seed)
    tmp = Path(tempfile.mkdtemp(prefix="fuzz_long_"))
    script_loader = None
    while True:
        task = conn.recv()
        if task is None:
            return
        kind, index = task
        t0 = time.perf_counter()
        try:
            if kind == "bvh":
                outcome, detail = judge_bvh(inputs.bvh_input(index))
            elif kind == "script":
                if script_loader is None:
                    script_loader = _ScriptLoader()
                outcome, detail = judge_script(inputs.script_input(index), script_loader, inputs.rng(3, index))
            else:
                outcome, detail = judge_asf(*inputs.asf_input(index), tmp)
        except BaseException as exc:  # noqa: BLE001 - an escape is what we are counting
            tb = traceback.extract_tb(exc.__traceback__)[-1]
            outcome, detail = "escape", f"{type(exc).__name__}: {str(exc)[:160]} ({Path(tb.filename).name}:{tb.lineno})"
        conn.send((kind, index, outcome, detail, time.perf_counter() - t0))


# ----------------------------------------------------------------------------- driver

class Pool:
    """Workers with one task each at a time; a task past its deadline kills and replaces its worker."""

    def __init__(self, n: int, args: tuple):
        self.ctx = get_context("fork")
        self.args = args
        self.workers = [self._spawn() for _ in range(n)]

    def _spawn(self):
        parent, child = self.ctx.Pipe()
        proc = self.ctx.Process(target=worker, args=(child, *self.args), daemon=True)
        proc.start()
        child.close()
        return {"proc": proc, "conn": parent, "task": None, "since": 0.0}

    def run(self, tasks, timeout: float, on_result) -> None:
        tasks = iter(tasks)
        pending = True
        while True:
            for w in self.workers:
                if w["task"] is None and pending:
                    task = next(tasks, None)
                    if task is None:
                        pending = False
                    else:
                        w["task"], w["since"] = task, time.monotonic()
                        w["conn"].send(task)
            busy = [w for w in self.workers if w["task"] is not None]
            if not busy:
                return
            now = time.monotonic()
            wait = max(0.0, min(w["since"] + timeout - now for w in busy))
            ready = connection.wait([w["conn"] for w in busy], timeout=wait)
            for w in busy:
                if w["conn"] in ready:
                    try:
                        on_result(*w["conn"].recv())
                        w["task"] = None
                        continue
                    except (EOFError, OSError):
                        on_result(*w["task"], "crash", f"worker exit code {w['proc'].exitcode}", 0.0)
                elif time.monotonic() - w["since"] >= timeout:
                    on_result(*w["task"], "hang", f"no answer in {timeout} s", timeout)
                else:
                    continue
                self._replace(w)

    def _replace(self, w) -> None:
        if w["proc"].is_alive():
            w["proc"].kill()
        w["proc"].join()
        w["conn"].close()
        w.update(self._spawn())

    def close(self) -> None:
        for w in self.workers:
            try:
                w["conn"].send(None)
            except OSError:
                pass
            w["proc"].join(2)
            if w["proc"].is_alive():
                w["proc"].kill()


def scaling() -> None:
    from loci_ecs.fk import forward_kinematics
    from loci_ecs.io import BvhDocument
    from loci_ecs.skeleton import Hierarchy

    def median(fn, runs=3):
        out = []
        for _ in range(runs):
            t0 = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t0)
        return statistics.median(out)

    for depth in (1000, 2500, 5000, 10_000):
        text = "HIERARCHY\nROOT j0\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
        text += "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
                        for i in range(1, depth))
        text += "}\n" * depth + "MOTION\nFrames: 1\nFrame Time: 0.1\n" + " ".join(["1"] * (3 * depth)) + "\n"
        mocap = BvhDocument.parse(text).compile()
        load = median(lambda: BvhDocument.parse(text).compile())
        fk = median(lambda: forward_kinematics(mocap))
        print(f"BVH chain {depth:6d} deep: load {load * 1e3:8.1f} ms ({load / depth * 1e6:5.1f} us/joint), "
              f"FK {fk * 1e3:8.1f} ms ({fk / depth * 1e6:5.1f} us/level)")
    for n in (100_000, 300_000):
        parents = np.arange(-1, n - 1)
        t = median(lambda: Hierarchy(parents).levels())
        print(f"Hierarchy chain {n:7d}: build + levels {t * 1e3:8.1f} ms ({t / n * 1e6:5.2f} us/bone)")


def script_scaling() -> None:
    from loci_ecs import limits
    from loci_ecs.script import ScriptError, parse_script

    loader = _ScriptLoader()
    k = 1000
    seq = "<sequence>" + '<stage overlap="10"><clip name="procedural:walk"/></stage>' * k + "</sequence>"
    for groups in (1, 2, 4, 9):
        text = "<actor><activities>" + "".join(f'<activity id="a{j}">{seq}</activity>' for j in range(groups))
        text += "</activities></actor>"
        t = []
        for _ in range(3):
            t0 = time.perf_counter()
            parse_script(text, base_dir=".", clip_loader=loader)
            t.append(time.perf_counter() - t0)
        m = statistics.median(t)
        print(f"script {groups:3d} x {k} stages ({len(text) / 1e6:5.2f} MB, {groups * k * 2 + groups + 2} elements):"
              f" parse {m * 1e3:8.1f} ms ({m / (groups * k) * 1e6:6.1f} us/stage)")
    for n in (32_000, 100_000):
        text = ("<actor><activities><activity id='a'><sequence>" + '<stage><clip name="procedural:walk"/></stage>' * n
                + "</sequence></activity></activities></actor>")
        t0 = time.perf_counter()
        try:
            parse_script(text, base_dir=".", clip_loader=loader)
            what = "parsed"
        except ScriptError as exc:
            what = f"refused: {exc}"[:110]
        print(f"script sequence of {n} stages: {(time.perf_counter() - t0) * 1e3:8.1f} ms, {what}")
    print(f"limits: {limits.SCRIPT_MAX_BYTES} bytes, {limits.SCRIPT_MAX_ELEMENTS} elements, "
          f"{limits.SCRIPT_MAX_CHILDREN} children, depth {limits.SCRIPT_MAX_DEPTH}, {limits.SCRIPT_MAX_NODES} nodes")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bvh", type=int, default=100_000, help="BVH mutants (N)")
    ap.add_argument("--asf", type=int, default=10_000, help="ASF/AMC mutants (M)")
    ap.add_argument("--script", type=int, default=10_000, help="actor-script mutants (K)")
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds per input before it counts as a hang")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--memory-mb", type=int, default=2048, help="address-space limit per worker (0: none)")
    ap.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    ap.add_argument("--save", type=Path, default=None, help="write the inputs behind failures here")
    ap.add_argument("--only", type=int, default=None, help="run just this index (of --bvh, or of --asf with --asf-only)")
    ap.add_argument("--asf-only", action="store_true")
    ap.add_argument("--script-only", action="store_true", help="--only indexes the script mutants")
    ap.add_argument("--budget", type=float, default=None, help="stop feeding new inputs after this many seconds")
    ap.add_argument("--scaling", action="store_true", help="print load/FK times of deep chains and exit")
    ap.add_argument("--script-scaling", action="store_true", help="print script parse times and exit")
    args = ap.parse_args(argv)
    if args.scaling:
        scaling()
        return 0
    if args.script_scaling:
        sys.path.insert(0, str(REPO))
        script_scaling()
        return 0

    if args.only is not None:
        tasks = [("script" if args.script_only else "asf" if args.asf_only else "bvh", args.only)]
    else:
        tasks = ([("bvh", i) for i in range(args.bvh)] + [("asf", i) for i in range(args.asf)]
                 + [("script", i) for i in range(args.script)])
    t_start = time.monotonic()

    def feed():
        for t in tasks:
            if args.budget is not None and time.monotonic() - t_start > args.budget:
                return
            yield t

    counts = {"bvh": Counter(), "asf": Counter(), "script": Counter()}
    times = {"bvh": [], "asf": [], "script": []}
    listed: list[tuple] = []
    inputs = Inputs(args.data, args.seed) if args.save else None

    def on_result(kind, index, outcome, detail, seconds):
        counts[kind][outcome] += 1
        times[kind].append(seconds)
        if outcome in ("escape", "hang", "crash", "bad", "unlocated"):
            listed.append((kind, index, outcome, detail))
            if inputs is not None and outcome != "unlocated":
                args.save.mkdir(parents=True, exist_ok=True)
                if kind == "bvh":
                    (args.save / f"bvh_{index}.bvh").write_bytes(inputs.bvh_input(index))
                elif kind == "script":
                    (args.save / f"script_{index}.xml").write_bytes(inputs.script_input(index))
                else:
                    asf, amc = inputs.asf_input(index)
                    (args.save / f"asf_{index}.asf").write_bytes(asf)
                    (args.save / f"asf_{index}.amc").write_bytes(amc)
        done = sum(sum(c.values()) for c in counts.values())
        if done % 5000 == 0:
            print(f"  {done} inputs, {time.monotonic() - t_start:.0f} s", file=sys.stderr, flush=True)

    sys.path.insert(0, str(REPO))
    pool = Pool(args.workers, (str(args.data), args.seed, args.memory_mb))
    try:
        pool.run(feed(), args.timeout, on_result)
    finally:
        pool.close()
    wall = time.monotonic() - t_start

    print(f"fuzz_long: seed {args.seed}, timeout {args.timeout} s, {args.workers} workers, {wall:.0f} s wall")
    for kind in ("bvh", "asf", "script"):
        c = counts[kind]
        n = sum(c.values())
        if not n:
            continue
        med = statistics.median(times[kind]) * 1e3
        print(f"{kind.upper():6s} {n:7d} inputs: ok {c['ok']}, located errors {c['located']}, "
              f"unlocated {c['unlocated']}, escapes {c['escape']}, bad loads {c['bad']}, hangs {c['hang']}, "
              f"crashes {c['crash']}  (median {med:.2f} ms/input)")
    by_detail = Counter((k, o, d.split(" (")[0][:120]) for k, _, o, d in listed)
    for (kind, outcome, detail), n in by_detail.most_common(30):
        first = next(i for k, i, o, d in listed if (k, o) == (kind, outcome) and d.startswith(detail[:60]))
        print(f"  {kind} {outcome:9s} x{n:<6d} e.g. index {first}: {detail}")
    bad = sum(counts[k][o] for k in counts for o in ("escape", "hang", "crash", "bad"))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
