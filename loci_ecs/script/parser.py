"""Actor scripts: XML -> validated -> :class:`ActorScript` (anim-tree specs, params, clips, markers).

A script describes one actor (see ``loci.rng`` for the whole vocabulary)::

    <actor>
      <params><param name="speed" default="0"/></params>
      <events><event name="hit" clip="punch.bvh" time="0.4" bone="RightHand"/></events>
      <define id="locomotion">
        <blendspace param="speed" thresholds="0 1.4 3.5"> <clip .../> <clip .../> <clip .../> </blendspace>
      </define>
      <activities default="walk" fade="250">
        <activity id="walk"><use ref="locomotion"/></activity>
        <activity id="montage" fade="500">
          <sequence loop="true"><stage overlap="500"><clip name="a.bvh"/></stage> ...</sequence>
        </activity>
      </activities>
    </actor>

Parsing is: well-formedness (lxml) -> schema (RelaxNG, with precise messages) -> clip loading
(search paths, one skeleton topology per actor) -> node compilation (values checked: finite,
in range, declared parameters, known bones; ``<use>`` cycles) -> markers attached to clips.
Every problem raises a :class:`~loci_ecs.script.errors.ScriptError` at its line and column.

Units: ``overlap``, stage ``duration``, stage ``halflife`` and ``fade`` are milliseconds
(``Stage.duration`` holds seconds); event ``time`` and clip ``start`` are seconds. Finally every activity goes through the
anim-tree compiler (:func:`loci_ecs.animtree.template.compile_tree`) so that what the run time
would reject (e.g. overlaps longer than a stage) is reported here, at the offending element.
Limits (:mod:`loci_ecs.limits`): a script is at most ``SCRIPT_MAX_BYTES`` long with at most
``SCRIPT_MAX_ELEMENTS`` elements and ``SCRIPT_MAX_CHILDREN`` children per element (these keep
validation linear in the file's size); an activity's tree is at most ``SCRIPT_MAX_DEPTH`` nodes deep
and all activities together at most ``SCRIPT_MAX_NODES`` nodes large once ``<use>`` references are
expanded (so a chain or a
doubling of defines is an error at the node where it goes over, not a RecursionError or an
exponential compile). Speeds, scales, weights, thresholds and parameter defaults lie within
``±PARAM_LIMIT``; fades, overlaps and durations within ``[0, MAX_FADE_MS]`` milliseconds. A
DOCTYPE is refused before parsing, at its own position, so no entity is ever declared or expanded.

Defaults: a clip loops (``loop="true"``) except when it is directly a ``<stage>``'s node, where it
plays once; a sequence does not loop; ``speed``, ``scale`` and ``weight`` are 1; ``overlap`` and
``fade`` are 0; a stage's ``transition`` is ``crossfade`` (``inertial``: an instant change hidden by
offsets that decay with ``halflife`` ms, default 100, and no overlap); the default activity is the
first one.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence, Union

from lxml import etree

from loci_ecs.errors import LociKeyError
from loci_ecs.limits import (MAX_FADE_MS, PARAM_LIMIT, SCRIPT_MAX_BYTES, SCRIPT_MAX_CHILDREN, SCRIPT_MAX_DEPTH,
                             SCRIPT_MAX_ELEMENTS, SCRIPT_MAX_NODES)

from loci_ecs.animtree.spec import Additive, Blend, BlendSpace1D, Clip, Mask, Node, Sequence as SequenceNode
from loci_ecs.animtree.spec import MAX_STAGE_HALFLIFE_MS, Stage, TimeScale, Tree
from loci_ecs.motion.markers import Marker
from loci_ecs.motion.sampled import SampledClip
from loci_ecs.script.clips import ClipLoader, DefaultClipLoader, LoadedClip, as_loaded_clip
from loci_ecs.script.errors import (ScriptCycleError, ScriptError, ScriptSyntaxError,
                                    ScriptValueError, SkeletonMismatchError)
from loci_ecs.script.schema import validate
from loci_ecs.script.source import SourceMap, is_element
from loci_ecs.skeleton import Skeleton

__all__ = ["ActorScript", "load_script", "parse_script"]

ParamValue = Union[float, tuple[float, ...]]


@dataclass(frozen=True)
class ActorScript:
    """A compiled actor script.

    activities : dict str -> Tree
        Each activity's anim tree (node specs of :mod:`loci_ecs.animtree.spec`). Every tree's
        ``params`` holds all of the actor's parameters with their defaults.
    fade_ms : dict str -> float
        Crossfade time in milliseconds for switching *into* each activity at run time.
    default_activity : str
        The activity an actor starts in.
    params : dict str -> float or tuple of float
        Parameters declared in ``<params>`` with their defaults (a tuple for vector parameters).
    clips : dict str -> SampledClip
        Every clip the script references, keyed by the name as written (the key that
        ``Clip.clip`` and ``Additive.reference`` use), with the script's markers attached.
    skeleton : Skeleton
        The skeleton all clips share.
    events : dict str -> tuple of Marker
        The markers the script itself declared, per clip name (already included in ``clips``).
    clip_sources : dict str -> str
        Where each clip came from (resolved file path, or ``procedural:<name>``); hot reload
        watches these files too.
    source : Path or None
        The script file (None for text parsed without a file).
    name : str or None
        The actor's ``name`` attribute.
    """

    activities: dict[str, Tree]
    fade_ms: dict[str, float]
    default_activity: str
    params: dict[str, ParamValue]
    clips: dict[str, SampledClip]
    skeleton: Skeleton
    events: dict[str, tuple[Marker, ...]] = field(default_factory=dict)
    clip_sources: dict[str, str] = field(default_factory=dict)
    source: Path | None = None
    name: str | None = None
    ik: Any = None  # IKSettings from an <ik> element (loci_ecs/script/ik.py), or None

    def tree(self, activity: str | None = None) -> Tree:
        """The Tree of ``activity`` (the default activity when None); KeyError names the choices."""
        key = self.default_activity if activity is None else activity
        try:
            return self.activities[key]
        except KeyError:
            raise LociKeyError(f"No activity {key!r}; activities are {sorted(self.activities)}.") from None


def load_script(path: str | Path, search_paths: Sequence[str | Path] = (), clip_loader: ClipLoader | None = None
                ) -> ActorScript:
    """Read, validate and compile the script at ``path``.

    Clip names resolve against the script's folder first, then ``search_paths`` in order.
    ``clip_loader`` replaces the default BVH/procedural loader (see :mod:`loci_ecs.script.clips`).
    Raises :class:`ScriptError` (with ``.path``, ``.line``, ``.column``) for every problem.
    """
    from loci_ecs.io.mocap import read_file_bytes  # regular files only: a FIFO or a device never blocks

    path = Path(path)
    data, _ = read_file_bytes(path, _read_error, SCRIPT_MAX_BYTES)
    return parse_script(data, base_dir=path.parent, search_paths=search_paths, clip_loader=clip_loader, source=path)


def parse_script(text: str | bytes, *, base_dir: str | Path, search_paths: Sequence[str | Path] = (),
                 clip_loader: ClipLoader | None = None, source: str | Path | None = None) -> ActorScript:
    """Validate and compile script ``text``; clip names resolve against ``base_dir`` then ``search_paths``.

    ``source`` labels errors (and becomes ``ActorScript.source``); it defaults to none (``<script>``).
    """
    dirs = (Path(base_dir), *(Path(p) for p in search_paths))
    return _Compiler(text, dirs, clip_loader or DefaultClipLoader(), source).run()


# --- implementation ----------------------------------------------------------------------------------


def _read_error(reason: str, path: str) -> ScriptError:
    return ScriptError(f"Cannot read the script: {reason}.", path)


_SPACE = re.compile(r"\s+")


def _prolog_doctype(text: str) -> int | None:
    """Offset of a DOCTYPE in the prolog of ``text`` (after a byte-order mark, an XML declaration,
    white space, comments and processing instructions), or None. One linear scan, no backtracking."""
    i, n = (1 if text.startswith("\ufeff") else 0), len(text)
    while i < n:
        if text[i].isspace():
            i = _SPACE.match(text, i).end()
        elif text.startswith("<!--", i):
            end = text.find("-->", i + 4)
            if end < 0:
                return None
            i = end + 3
        elif text.startswith("<?", i):
            end = text.find("?>", i + 2)
            if end < 0:
                return None
            i = end + 2
        else:
            return i if text.startswith("<!DOCTYPE", i) else None
    return None


# lxml reports an unclosed element only in its own message text ("... in tag NAME line N"); this
# is the one place we read a third-party message, to say which element is left open
_PREMATURE_END = re.compile(r"Premature end of data in tag (\S+) line (\d+)")


class _Compiler:
    def __init__(self, text, dirs: tuple[Path, ...], loader: ClipLoader, source):
        # str input is encoded here as UTF-8, whatever its XML declaration says
        self.encoding = "utf-8" if isinstance(text, str) else None
        self.data = text.encode("utf-8") if isinstance(text, str) else bytes(text)
        if len(self.data) > SCRIPT_MAX_BYTES:
            raise ScriptValueError(f"The script has {len(self.data)} bytes, more than the limit of {SCRIPT_MAX_BYTES} "
                                   f"bytes (loci_ecs.limits.SCRIPT_MAX_BYTES).", source)
        self.dirs = dirs
        self.loader = loader
        self.source = None if source is None else Path(source)
        self.path = None if source is None else str(source)

    # errors -----------------------------------------------------------------------------------

    def _at(self, el, attr: str | None = None) -> tuple[int | None, int | None]:
        return self.smap.attribute(el, attr) if attr else self.smap.element(el)

    def fail(self, cls, message: str, el, attr: str | None = None) -> ScriptError:
        line, col = self._at(el, attr)
        return cls(message, self.path, line, col)

    # pipeline ---------------------------------------------------------------------------------

    def run(self) -> ActorScript:
        root = self._parse_xml()
        self.smap = SourceMap(self._text(), root)
        self._check_sizes(root)  # before RelaxNG, whose cost grows with the square of a sibling run
        validate(root, self.smap, self.path)
        self.root = root
        self.params = self._params()
        self.bodies = self._ids()
        self.loaded: dict[str, LoadedClip] = {}
        self.skeleton: Skeleton | None = None
        self._first_clip: tuple[str, Any] | None = None
        for el, attr in self._clip_refs():
            self._load(el.get(attr), el, attr)
        self.compiled: dict[str, Node] = {}
        self.height: dict[int, int] = {}  # id(spec node) -> nodes from it to its deepest leaf (1: a leaf)
        self.size: dict[int, int] = {}  # id(spec node) -> nodes below and including it, <use> expanded
        self.elements: dict[int, Any] = {}  # id(spec object) -> the element it came from
        activities_el = root.find("activities")
        activities = {}
        fades = {}
        default_fade = self._number(activities_el, "fade", 0.0, lo=0.0, hi=MAX_FADE_MS, unit=" ms")
        trees_params = dict(self.params)
        total = 0
        for act in activities_el.findall("activity"):
            node = self._compile_body(("activity", act.get("id")), act, (), 1)
            total += self.size[id(node)]
            if total > SCRIPT_MAX_NODES:  # spawning compiles all activities into one template
                raise self.fail(ScriptValueError, f"With this activity the script's activities expand to {total} "
                                                  f"anim-tree nodes, more than the limit of {SCRIPT_MAX_NODES} "
                                                  f"(loci_ecs.limits.SCRIPT_MAX_NODES).", act)
            activities[act.get("id")] = Tree(root=node, params=dict(trees_params))
            fades[act.get("id")] = self._number(act, "fade", default_fade, lo=0.0, hi=MAX_FADE_MS, unit=" ms")
        for key, (kind, el) in self.bodies.items():  # unused defines are still checked
            if kind == "define":
                self._compile_body((kind, key), el, (), 1)
        if self.skeleton is None:  # only <use> references, and no cycle among them: impossible, kept as a guard
            raise ScriptValueError("The script references no clips.", self.path, 1)
        default = activities_el.get("default")
        if default is None:
            default = activities_el.find("activity").get("id")
        elif default not in activities:
            raise self.fail(ScriptValueError, f"Default activity {default!r} is not defined; activities are "
                                              f"{sorted(activities)}.", activities_el, "default")
        events = self._events()
        clips = {}
        for name, lc in self.loaded.items():
            extra = events.get(name, ())
            clips[name] = dataclasses.replace(lc.clip, markers=[*lc.clip.markers, *extra]) if extra else lc.clip
        self._check_with_the_tree_compiler(activities, clips, activities_el)
        return ActorScript(
            activities=activities, fade_ms=fades, default_activity=default, params=dict(self.params), clips=clips,
            skeleton=self.skeleton, events={k: tuple(v) for k, v in events.items()},
            clip_sources={k: v.source for k, v in self.loaded.items()}, source=self.source, name=root.get("name"),
            ik=_ik_settings(root, self.fail))

    def _text(self) -> str:
        """The script as text for positions: its encoding when it has a BOM for one, else UTF-8."""
        data = self.data
        if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
            return data.decode("utf-16", errors="replace")
        return data.decode("utf-8", errors="replace")

    def _refuse_doctype(self) -> None:
        """A DOCTYPE (and with it every entity declaration) is refused where it stands, before lxml
        parses anything, so no entity can expand (amplify) and the error has the DOCTYPE's position."""
        text = self._text()
        i = _prolog_doctype(text)
        if i is None:
            return
        line = text.count("\n", 0, i) + 1
        col = i - (text.rfind("\n", 0, i) + 1) + 1 - (1 if line == 1 and text.startswith("\ufeff") else 0)
        raise ScriptSyntaxError("A DOCTYPE is not allowed in actor scripts (nor entity declarations).", self.path,
                                line, col)

    def _parse_xml(self):
        self._refuse_doctype()
        parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False, huge_tree=False,
                                 encoding=self.encoding)
        try:
            root = etree.fromstring(self.data, parser)
        except etree.XMLSyntaxError as exc:
            line, col = exc.position if exc.position else (exc.lineno, None)
            last = exc.error_log.last_error if len(exc.error_log) else None
            msg = (last.message if last is not None else (exc.msg or str(exc))).strip()  # no position suffix
            m = _PREMATURE_END.match(msg) if last is not None and last.type_name == "ERR_TAG_NOT_FINISHED" else None
            if m:
                msg = f"the script ends before <{m.group(1)}> (opened on line {m.group(2)}) is closed"
            line, col = self._clamp_to_content(line or 1, col)
            raise ScriptSyntaxError(f"Malformed XML: {msg}.", self.path, line, col) from None
        if root.getroottree().docinfo.doctype:  # a prolog the scan above did not read (another encoding)
            text = self._text()
            i = max(text.find("<!DOCTYPE"), 0)
            line = text.count("\n", 0, i) + 1
            raise ScriptSyntaxError("A DOCTYPE is not allowed in actor scripts (nor entity declarations).", self.path,
                                    line, i - (text.rfind("\n", 0, i) + 1) + 1)
        return root

    def _check_sizes(self, root) -> None:
        """At most SCRIPT_MAX_ELEMENTS elements and SCRIPT_MAX_CHILDREN children per element (one pass)."""
        count = 0
        for el in root.iter():
            if not is_element(el):
                continue
            count += 1
            if count > SCRIPT_MAX_ELEMENTS:
                raise self.fail(ScriptValueError, f"The script has more than {SCRIPT_MAX_ELEMENTS} elements "
                                                  f"(loci_ecs.limits.SCRIPT_MAX_ELEMENTS); this is one too many.", el)
            if len(el) > SCRIPT_MAX_CHILDREN:
                kids = [c for c in el if is_element(c)]
                if len(kids) > SCRIPT_MAX_CHILDREN:
                    raise self.fail(ScriptValueError, f"<{el.tag}> has {len(kids)} child elements, more than the "
                                                      f"limit of {SCRIPT_MAX_CHILDREN} children per element "
                                                      f"(loci_ecs.limits.SCRIPT_MAX_CHILDREN); this is the first "
                                                      f"one too many.", kids[SCRIPT_MAX_CHILDREN])

    def _clamp_to_content(self, line: int, col: int | None) -> tuple[int, int | None]:
        """Positions past the last non-blank character (end of data) move back onto it."""
        text = self.data.decode("utf-8", errors="replace")
        body = text.rstrip()
        last_line = body.count("\n") + 1
        last_col = len(body) - (body.rfind("\n") + 1) + 1  # just after the last character
        if line > last_line or (line == last_line and col is not None and col > last_col):
            return last_line, last_col
        return line, col

    # params and ids ---------------------------------------------------------------------------

    def _params(self) -> dict[str, ParamValue]:
        out: dict[str, ParamValue] = {}
        first: dict[str, Any] = {}
        params_el = self.root.find("params")
        for p in (params_el.findall("param") if params_el is not None else ()):
            name = p.get("name")
            if name in out:
                line, _ = self._at(first[name])
                raise self.fail(ScriptValueError, f"Parameter {name!r} is declared twice (first on line {line}).",
                                p, "name")
            values = self._numbers(p, "default", lo=-PARAM_LIMIT, hi=PARAM_LIMIT)
            out[name] = values[0] if len(values) == 1 else values
            first[name] = p
        return out

    def _ids(self) -> dict[str, tuple[str, Any]]:
        bodies: dict[str, tuple[str, Any]] = {}
        els = [("define", d) for d in self.root.findall("define")]
        els += [("activity", a) for a in self.root.find("activities").findall("activity")]
        els.sort(key=lambda kv: self._at(kv[1]))
        for kind, el in els:
            key = el.get("id")
            if key in bodies:
                other_kind, other = bodies[key]
                line, _ = self._at(other)
                raise self.fail(ScriptValueError, f"Id {key!r} is used twice: this {kind} and the {other_kind} on line "
                                                  f"{line} (activities and defines share one namespace).", el, "id")
            bodies[key] = (kind, el)
        return bodies

    # clips ------------------------------------------------------------------------------------

    def _clip_refs(self):
        """(element, attribute) of every clip name, in document order."""
        for el in self.root.iter():
            if not is_element(el):
                continue
            if el.tag == "clip":
                yield el, "name"
            elif el.tag == "additive":
                yield el, "reference"

    def _load(self, name: str, el, attr: str) -> LoadedClip:
        hit = self.loaded.get(name)
        if hit is not None:
            return hit
        try:
            lc = as_loaded_clip(self.loader(name, self.dirs), name)
        except ScriptError as exc:
            line, col = self._at(el, attr)
            raise exc.located(self.path, line, col) from None
        except Exception as exc:  # a loader or file problem: report it where the clip is named
            raise self.fail(ScriptValueError, f"Cannot load clip {name!r}: {exc}", el, attr) from None
        if self.skeleton is None:
            self.skeleton = lc.skeleton
            self._first_clip = (name, el, lc)
        elif not self.skeleton.same_topology(lc.skeleton):
            first_name, first_el, first_lc = self._first_clip
            line, _ = self._at(first_el)
            raise self.fail(SkeletonMismatchError,
                            f"Clip {name!r} ({lc.source}) has a different skeleton from clip {first_name!r} "
                            f"({first_lc.source}, line {line}): {_topology_difference(self.skeleton, lc.skeleton)}."
                            f" All clips of one actor must share one skeleton.", el, attr)
        self.loaded[name] = lc
        return lc

    # node compilation ---------------------------------------------------------------------------

    def _compile_body(self, key: tuple[str, str], el, stack: tuple, depth: int) -> Node:
        """The node of an activity or define, compiled once; ``depth`` is where its root sits (1: a root)."""
        if key[1] in self.compiled:
            return self.compiled[key[1]]
        node = self._node(_only_node_child(el), stack + (key,), depth)
        self.compiled[key[1]] = node
        return node

    def _node(self, el, stack: tuple, depth: int, loop_default: bool = True) -> Node:
        """Compile node element ``el`` at ``depth`` (1: an activity's root), bounded by SCRIPT_MAX_DEPTH
        and SCRIPT_MAX_NODES; ``stack`` is the chain of bodies being compiled (for <use> cycles)."""
        if depth > SCRIPT_MAX_DEPTH:
            raise self.fail(ScriptValueError, f"This <{el.tag}> is {depth} anim-tree nodes deep (counted from the "
                                              f"activity's root through <use> references), more than the limit of "
                                              f"{SCRIPT_MAX_DEPTH} (loci_ecs.limits.SCRIPT_MAX_DEPTH).", el)
        node = self._build(el, stack, loop_default, depth)
        self.elements.setdefault(id(node), el)
        if id(node) not in self.height:  # a new node (a <use> hands back a body already measured)
            kids = _spec_children(node)
            self.height[id(node)] = 1 + max((self.height[id(k)] for k in kids), default=0)
            size = 1 + sum(self.size[id(k)] for k in kids)
            if size > SCRIPT_MAX_NODES:
                raise self.fail(ScriptValueError, f"This <{el.tag}> expands to {size} anim-tree nodes once its <use> "
                                                  f"references are expanded, more than the limit of "
                                                  f"{SCRIPT_MAX_NODES} nodes (loci_ecs.limits.SCRIPT_MAX_NODES).", el)
            self.size[id(node)] = size
        return node

    def _build(self, el, stack: tuple, loop_default: bool, depth: int) -> Node:
        tag = el.tag
        nid = el.get("id")
        if tag == "clip":
            name = el.get("name")
            clip = self.loaded[name].clip
            start = self._number_or_param(el, "start", 0.0, lo=0.0, hi=clip.duration, unit=" s")
            return Clip(clip=name, speed=self._number_or_param(el, "speed", 1.0, lo=-PARAM_LIMIT, hi=PARAM_LIMIT), loop=self._flag(el, "loop", loop_default),
                        start=start, name=nid)
        if tag == "blend":
            children = self._children(el, stack, depth)
            has_w, has_p = el.get("weights") is not None, el.get("param") is not None
            if has_w == has_p:
                raise self.fail(ScriptValueError, "<blend> needs exactly one of weights=\"w1 w2 ...\" (constants) or "
                                                  "param=\"name\" (a vector parameter), "
                                                  f"got {'both' if has_w else 'neither'}.", el)
            if has_w:
                weights = self._numbers(el, "weights", lo=0.0, hi=PARAM_LIMIT)
                if len(weights) != len(children):
                    raise self.fail(ScriptValueError, f"<blend> has {len(children)} children but {len(weights)} "
                                                      f"weights.", el, "weights")
                if sum(weights) <= 0.0:
                    raise self.fail(ScriptValueError, "<blend> weights must not all be zero.", el, "weights")
                return Blend(children=children, weights=weights, name=nid, sync=self._flag(el, "sync", True))
            param = self._param_ref(el, "param", vector_len=len(children))
            return Blend(children=children, weights=param, name=nid, sync=self._flag(el, "sync", True))
        if tag == "blendspace":
            children = self._children(el, stack, depth)
            thresholds = self._numbers(el, "thresholds", lo=-PARAM_LIMIT, hi=PARAM_LIMIT)
            if len(thresholds) != len(children):
                raise self.fail(ScriptValueError, f"<blendspace> has {len(children)} children but {len(thresholds)} "
                                                  f"thresholds.", el, "thresholds")
            if any(b <= a for a, b in zip(thresholds, thresholds[1:])):
                raise self.fail(ScriptValueError, f"<blendspace> thresholds must increase strictly, got "
                                                  f"{' '.join(f'{t:g}' for t in thresholds)}.", el, "thresholds")
            return BlendSpace1D(param=self._param_ref(el, "param"), children=children, thresholds=thresholds, name=nid,
                                sync=self._flag(el, "sync", True))
        if tag == "mask":
            base = self._node(_only_node_child(el.find("base")), stack, depth + 1)
            layer = self._node(_only_node_child(el.find("layer")), stack, depth + 1)
            bones = el.findall("bone")
            subtree = el.get("subtree")
            if (subtree is None) == (not bones):
                raise self.fail(ScriptValueError, "<mask> needs exactly one of subtree=\"Bone\" or <bone name=... "
                                                  f"weight=.../> children, got {'both' if bones else 'neither'}.", el)
            weights = None
            if subtree is not None:
                self._bone(el, "subtree")
            else:
                weights = {}
                for b in bones:
                    name = self._bone(b, "name")
                    if name in weights:
                        raise self.fail(ScriptValueError, f"Bone {name!r} appears twice in this <mask>.", b, "name")
                    weights[name] = self._number(b, "weight", 1.0, lo=0.0, hi=1.0)
            return Mask(base=base, layer=layer, bone_weights=weights, subtree=subtree,
                        weight=self._number_or_param(el, "weight", 1.0, lo=0.0, hi=1.0), name=nid)
        if tag == "additive":
            base = self._node(_only_node_child(el.find("base")), stack, depth + 1)
            delta = self._node(_only_node_child(el.find("delta")), stack, depth + 1)
            return Additive(base=base, delta=delta, reference=el.get("reference"),
                            weight=self._number_or_param(el, "weight", 1.0, lo=-PARAM_LIMIT, hi=PARAM_LIMIT), name=nid)
        if tag == "sequence":
            stages = []
            for s in el.findall("stage"):
                duration = self._number(s, "duration", None, lo=0.0, hi=MAX_FADE_MS, unit=" ms")
                if duration == 0.0:
                    raise self.fail(ScriptValueError, "Expected 'duration' on <stage> to be > 0 ms.", s, "duration")
                transition, halflife = self._stage_transition(s)
                # A clip that is a stage's whole node plays once (loop="false" unless written otherwise).
                stage = Stage(node=self._node(_only_node_child(s), stack, depth + 1, loop_default=False),
                              overlap_ms=self._number(s, "overlap", 0.0, lo=0.0, hi=MAX_FADE_MS, unit=" ms"),
                              duration=None if duration is None else duration / 1000.0,
                              transition=transition, halflife_ms=halflife)
                self.elements[id(stage)] = s
                stages.append(stage)
            return SequenceNode(stages=tuple(stages), loop=self._flag(el, "loop", False), name=nid)
        if tag in ("speed", "timescale"):
            return TimeScale(child=self._node(_only_node_child(el), stack, depth + 1),
                             scale=self._number_or_param(el, "scale", 1.0, lo=-PARAM_LIMIT, hi=PARAM_LIMIT), name=nid)
        if tag == "use":
            ref = el.get("ref")
            target = self.bodies.get(ref)
            if target is None:
                raise self.fail(ScriptValueError, f"<use ref={ref!r}> names no activity or define; known ids: "
                                                  f"{', '.join(sorted(self.bodies)) or 'none'}.", el, "ref")
            key = (target[0], ref)
            if key in stack:
                chain = " -> ".join(f"{k} {i!r}" for k, i in stack[stack.index(key):] + (key,))
                raise self.fail(ScriptCycleError, f"Cycle of <use> references: {chain}.", el, "ref")
            if len(stack) > SCRIPT_MAX_DEPTH:
                raise self.fail(ScriptValueError, f"More than {SCRIPT_MAX_DEPTH} <use> references nested "
                                                  f"(loci_ecs.limits.SCRIPT_MAX_DEPTH); this one goes on to {ref!r}.",
                                el, "ref")
            cached = self.compiled.get(ref)
            if cached is not None:
                deepest = depth + self.height[id(cached)] - 1
                if deepest > SCRIPT_MAX_DEPTH:
                    raise self.fail(ScriptValueError, f"Through this <use ref={ref!r}> the tree is {deepest} anim-tree"
                                                      f" nodes deep, more than the limit of {SCRIPT_MAX_DEPTH} "
                                                      f"(loci_ecs.limits.SCRIPT_MAX_DEPTH).", el)
                return cached
            return self._compile_body(key, target[1], stack, depth)
        raise self.fail(ScriptValueError, f"<{tag}> is not an anim-tree node.", el)  # the schema rules this out

    def _stage_transition(self, s) -> tuple[str, float | None]:
        """``transition`` and ``halflife`` (ms) of a <stage>: an inertial stage takes no overlap, and
        only an inertial one takes a half-life (see :class:`~loci_ecs.animtree.spec.Stage`)."""
        transition = (s.get("transition") or "crossfade").strip()
        halflife = self._number(s, "halflife", None, lo=0.0, hi=MAX_STAGE_HALFLIFE_MS, unit=" ms")
        if halflife is not None and transition != "inertial":
            raise self.fail(ScriptValueError, "'halflife' on <stage> is for transition=\"inertial\" only; this "
                                              "stage crossfades over its 'overlap'.", s, "halflife")
        if halflife == 0.0:
            raise self.fail(ScriptValueError, "Expected 'halflife' on <stage> to be > 0 ms.", s, "halflife")
        if transition == "inertial" and self._number(s, "overlap", 0.0) != 0.0:
            raise self.fail(ScriptValueError, "An inertial <stage> changes at once and takes no 'overlap' (its "
                                              "decay is 'halflife', in ms); remove the overlap.", s, "overlap")
        return transition, halflife

    def _children(self, el, stack, depth: int) -> tuple[Node, ...]:
        return tuple(self._node(c, stack, depth + 1) for c in el if is_element(c))

    def _check_with_the_tree_compiler(self, activities: dict[str, Tree], clips: dict[str, SampledClip],
                                      activities_el) -> None:
        try:
            from loci_ecs.animtree.template import TreeError, compile_tree
            from loci_ecs.motion.library import ClipLibrary
        except ImportError:  # the run-time compiler is optional for parsing
            return
        try:
            library = ClipLibrary(self.skeleton, clips)
        except ValueError as exc:
            raise self.fail(ScriptValueError, f"The clips cannot be packed into one library: {exc}",
                            activities_el) from None
        by_id = {a.get("id"): a for a in activities_el.findall("activity")}
        for key, tree in activities.items():
            try:
                compile_tree(tree, library)
            except TreeError as exc:
                el = self.elements.get(id(exc.node)) if exc.node is not None else None
                el = by_id[key] if el is None else el
                raise self.fail(ScriptValueError, f"Activity {key!r} cannot run: {exc}", el) from None

    # events -----------------------------------------------------------------------------------

    def _events(self) -> dict[str, list[Marker]]:
        out: dict[str, list[Marker]] = {}
        seen: set = set()
        found = []
        events_el = self.root.find("events")
        if events_el is not None:
            for ev in events_el.findall("event"):
                name = ev.get("clip")
                if name not in self.loaded:
                    raise self.fail(ScriptValueError, f"<event> names clip {name!r}, which no <clip> in this script "
                                                      f"plays; clips: {', '.join(sorted(self.loaded))}.", ev, "clip")
                found.append((name, ev))
        for c in self.root.iter("clip"):
            found += [(c.get("name"), ev) for ev in c.findall("event")]
        for clip_name, ev in found:
            clip = self.loaded[clip_name].clip
            t = self._number(ev, "time", None, lo=0.0, hi=clip.duration, unit=" s")
            bone = self._bone(ev, "bone") if ev.get("bone") is not None else None
            name = ev.get("name")
            if not name.strip():  # the schema takes any text here; a marker needs a name to be dispatched by
                raise self.fail(ScriptValueError, "Expected a non-empty event name on <event>.", ev, "name")
            marker = Marker(name=name, time=t, bone=bone, payload=ev.get("payload"))
            if (clip_name, marker) in seen:
                continue  # the same clip element reached twice (e.g. a define used twice) declares it once
            seen.add((clip_name, marker))
            out.setdefault(clip_name, []).append(marker)
        for markers in out.values():
            markers.sort(key=lambda m: m.time)
        return out

    # values -----------------------------------------------------------------------------------

    def _bone(self, el, attr: str) -> str:
        name = el.get(attr)
        if name not in self.skeleton.names:
            close = difflib.get_close_matches(name, self.skeleton.names, n=3, cutoff=0.6)
            hint = f" Did you mean {', '.join(map(repr, close[:3]))}?" if close else ""
            raise self.fail(ScriptValueError, f"No bone named {name!r} in the skeleton "
                                              f"({self.skeleton.n_bones} bones, root {self.skeleton.names[0]!r}).{hint}",
                            el, attr)
        return name

    def _float(self, el, attr: str, text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise self.fail(ScriptValueError, f"Bad number for {attr!r} on <{el.tag}>: {text!r}.", el, attr) from None
        if not math.isfinite(v):
            raise self.fail(ScriptValueError, f"Expected a finite number for {attr!r} on <{el.tag}>, got {text!r}.",
                            el, attr)
        return v

    def _range(self, el, attr, v, lo, hi, unit=""):
        if (lo is not None and v < lo) or (hi is not None and v > hi + 1e-9):
            span = (f"between {lo:g} and {hi:g}" if lo is not None and hi is not None
                    else f">= {lo:g}" if lo is not None else f"<= {hi:g}")
            raise self.fail(ScriptValueError, f"Expected {attr!r} on <{el.tag}> to be {span}{unit}, got {v:g}{unit}.",
                            el, attr)
        return v

    def _number(self, el, attr, default, lo=None, hi=None, unit=""):
        text = el.get(attr)
        if text is None:
            return default
        return self._range(el, attr, self._float(el, attr, text.strip()), lo, hi, unit)

    def _numbers(self, el, attr, lo=None, hi=None) -> tuple[float, ...]:
        tokens = el.get(attr).split()
        if not tokens:
            raise self.fail(ScriptValueError, f"Expected at least one number in {attr!r} on <{el.tag}>.", el, attr)
        return tuple(self._range(el, attr, self._float(el, attr, t), lo, hi) for t in tokens)

    def _number_or_param(self, el, attr, default, lo=None, hi=None, unit=""):
        text = el.get(attr)
        if text is None:
            return default
        text = text.strip()
        if text[:1].isalpha() or text[:1] == "_":
            if text not in ("INF", "NaN"):
                return self._param_ref(el, attr)
        return self._range(el, attr, self._float(el, attr, text), lo, hi, unit)

    def _param_ref(self, el, attr, vector_len: int | None = None) -> str:
        name = el.get(attr).strip()
        if name not in self.params:
            declared = ", ".join(sorted(self.params)) or "none"
            raise self.fail(ScriptValueError, f"{attr!r} on <{el.tag}> names parameter {name!r}, which is not declared "
                                              f"in <params> (declared: {declared}).", el, attr)
        default = self.params[name]
        if vector_len is None and isinstance(default, tuple):
            raise self.fail(ScriptValueError, f"Parameter {name!r} is a vector of {len(default)} values; {attr!r} on "
                                              f"<{el.tag}> needs a single number.", el, attr)
        if vector_len is not None:
            n = len(default) if isinstance(default, tuple) else 1
            if n != vector_len:
                raise self.fail(ScriptValueError, f"Parameter {name!r} has {n} default value(s) but this <{el.tag}> has "
                                                  f"{vector_len} children (one weight each).", el, attr)
        return name

    def _flag(self, el, attr, default: bool) -> bool:
        text = el.get(attr)
        return default if text is None else text.strip() in ("true", "1")


def _spec_children(node: Node) -> tuple[Node, ...]:
    """The child node specs of ``node`` (what the anim-tree compiler will visit)."""
    if isinstance(node, (Blend, BlendSpace1D)):
        return tuple(node.children)
    if isinstance(node, Mask):
        return (node.base, node.layer)
    if isinstance(node, Additive):
        return (node.base, node.delta)
    if isinstance(node, SequenceNode):
        return tuple(s.node for s in node.stages)
    if isinstance(node, TimeScale):
        return (node.child,)
    return ()


def _only_node_child(el):
    kids = [c for c in el if is_element(c) and c.tag != "event"]
    return kids[0]  # the schema guarantees exactly one


def _topology_difference(a: Skeleton, b: Skeleton) -> str:
    if a.n_bones != b.n_bones:
        return f"{a.n_bones} bones against {b.n_bones}"
    for i, (na, nb) in enumerate(zip(a.names, b.names)):
        if na != nb:
            return f"bone {i} is {na!r} against {nb!r}"
    i = int(next(i for i in range(a.n_bones) if a.parents[i] != b.parents[i]))
    return f"bone {a.names[i]!r} has parent index {int(a.parents[i])} against {int(b.parents[i])}"


def _ik_settings(root, fail):
    """The script's ``<ik>`` settings (kept apart: loci_ecs/script/ik.py owns the element)."""
    from loci_ecs.script.ik import parse_ik

    return parse_ik(root.find("ik"), fail)
