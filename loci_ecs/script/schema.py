"""The script schema: RelaxNG validation and errors a person can act on.

``loci.rng`` (shipped in this package) is the vocabulary. lxml validates with it; libxml2's log
is terse and often points at the parent element ("Did not expect element clap there", column 0),
so when validation fails this module first walks the document against tables *derived from the
same schema* (allowed child elements, allowed and required attributes, value types, per
context) to name the exact element or attribute, the allowed alternatives and an exact
position. What that walk cannot see (how many children an element takes) is translated from
libxml2's log. Either way the result is one :class:`ScriptSchemaError`.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass, field
from importlib import resources

from lxml import etree

from loci_ecs.script.errors import ScriptSchemaError
from loci_ecs.script.source import SourceMap, is_element

__all__ = ["relaxng", "validate", "allowed_children", "allowed_attributes", "SCHEMA_FILE"]

SCHEMA_FILE = "loci.rng"
_RNG = "{http://relaxng.org/ns/structure/1.0}"


@functools.lru_cache(maxsize=1)
def _schema_doc():
    data = resources.files("loci_ecs.script").joinpath(SCHEMA_FILE).read_bytes()
    return etree.fromstring(data)


@functools.lru_cache(maxsize=1)
def relaxng() -> etree.RelaxNG:
    """The compiled schema (built once per process)."""
    return etree.RelaxNG(etree.ElementTree(_schema_doc()))


# --- tables derived from the schema ------------------------------------------------------------


@dataclass
class _Attr:
    required: bool
    pattern: object  # the rng pattern element of the value (None: any text)


@dataclass
class _Elem:
    name: str
    attributes: dict[str, _Attr] = field(default_factory=dict)
    children: dict[str, "_Elem"] = field(default_factory=dict)
    required: set[str] = field(default_factory=set)  # child elements that must appear (not in a choice)
    repeatable: set[str] = field(default_factory=set)  # child elements allowed more than once
    single_node: bool = False  # content holds exactly one anim-tree node (ref "node" outside repetition)
    needs_nodes: bool = False  # content holds one or more anim-tree nodes (ref "node" in oneOrMore)
    text: bool = False


class _Tables:
    """Element descriptions per context, read from the rng grammar."""

    def __init__(self, grammar):
        self.defines = {d.get("name"): d for d in grammar.iter(_RNG + "define")}
        self._by_pattern: dict = {}
        start = grammar.find(_RNG + "start")
        self.roots: dict[str, _Elem] = {}
        self._collect(start, self.roots, {}, optional=False, seen=set())
        node_elems: dict = {}
        for c in self.defines["node"]:
            self._collect(c, node_elems, {}, optional=False, seen=set())
        self.node_names = frozenset(node_elems)

    def _elem(self, pattern) -> _Elem:
        got = self._by_pattern.get(pattern)
        if got is None:
            got = _Elem(pattern.get("name"))
            self._by_pattern[pattern] = got  # before recursing: content may refer back to itself
            self._collect_content(pattern, got)
        return got

    def _collect_content(self, pattern, info: _Elem):
        for child in pattern:
            self._collect(child, info.children, info.attributes, optional=False, seen=set(), owner=info)

    def _collect(self, p, elems, attrs, optional, seen, owner=None, repeated=False):
        tag = p.tag.replace(_RNG, "") if isinstance(p.tag, str) else ""
        if tag == "element":
            elems.setdefault(p.get("name"), self._elem(p))
            if owner is not None and not optional:
                owner.required.add(p.get("name"))
            if owner is not None and repeated:
                owner.repeatable.add(p.get("name"))
        elif tag == "attribute":
            value = next((c for c in p if isinstance(c.tag, str)), None)
            prev = attrs.get(p.get("name"))
            attrs[p.get("name")] = _Attr(required=(not optional) and (prev is None or prev.required), pattern=value)
        elif tag == "ref":
            name = p.get("name")
            if name == "node" and owner is not None and not optional:
                if repeated:
                    owner.needs_nodes = True
                else:
                    owner.single_node = True
            if name not in seen:
                for c in self.defines[name]:
                    self._collect(c, elems, attrs, optional, seen | {name}, owner, repeated)
        elif tag in ("text", "mixed") and owner is not None:
            owner.text = True
            for c in p:
                self._collect(c, elems, attrs, optional, seen, owner, repeated)
        elif tag in ("optional", "zeroOrMore", "choice"):
            for c in p:
                self._collect(c, elems, attrs, True, seen, owner, repeated or tag == "zeroOrMore")
        elif tag in ("group", "interleave", "oneOrMore", "start"):
            for c in p:
                self._collect(c, elems, attrs, optional, seen, owner, repeated or tag == "oneOrMore")

    # value patterns: check and describe

    def check_value(self, pattern, value: str) -> bool:
        if pattern is None:
            return True
        tag = pattern.tag.replace(_RNG, "")
        if tag == "ref":
            return self.check_value(self._first(self.defines[pattern.get("name")]), value)
        if tag == "data":
            return _DATATYPES.get(pattern.get("type"), lambda v: True)(value)
        if tag == "choice":
            return any(self.check_value(c, value) for c in pattern if isinstance(c.tag, str))
        if tag == "list":
            item = self._first(self._first(pattern))  # <list><oneOrMore><data/></oneOrMore></list>
            tokens = value.split()
            return bool(tokens) and all(self.check_value(item, t) for t in tokens)
        if tag == "value":
            return value.strip() == (pattern.text or "").strip()
        return True  # <text/> and anything this walk does not model: libxml2 has the last word

    def describe(self, pattern) -> str:
        if pattern is None:
            return "any text"
        tag = pattern.tag.replace(_RNG, "")
        if tag == "ref":
            return self.describe(self._first(self.defines[pattern.get("name")]))
        if tag == "data":
            return _DESCRIPTIONS.get(pattern.get("type"), f"a value of type {pattern.get('type')}")
        if tag == "choice":
            return " or ".join(self.describe(c) for c in pattern if isinstance(c.tag, str))
        if tag == "list":
            return "a space-separated list of " + self.describe(self._first(self._first(pattern))).replace("a ", "", 1) + "s"
        if tag == "value":
            return repr((pattern.text or "").strip())
        return "text"

    @staticmethod
    def _first(p):
        return next(c for c in p if isinstance(c.tag, str))


_DOUBLE = re.compile(r"^\s*(?:[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?|[+-]?INF|NaN)\s*$")
_NCNAME = re.compile(r"^\s*[A-Za-z_][\w.\-]*\s*$")
_DATATYPES = {
    "double": lambda v: bool(_DOUBLE.match(v)),
    "boolean": lambda v: v.strip() in ("true", "false", "1", "0"),
    "NCName": lambda v: bool(_NCNAME.match(v)),
}
_DESCRIPTIONS = {
    "double": "a number",
    "boolean": "true or false",
    "NCName": "a name (a letter or _ then letters, digits, _ - .)",
}


@functools.lru_cache(maxsize=1)
def _tables() -> _Tables:
    return _Tables(_schema_doc())


def _element_path(names: tuple[str, ...]) -> _Elem | None:
    info = _tables().roots.get(names[0]) if names else None
    for n in names[1:]:
        if info is None:
            return None
        info = info.children.get(n)
    return info


def allowed_children(*path: str) -> list[str]:
    """Child element names the schema allows under the element at ``path`` (e.g. ``"actor", "activities"``)."""
    info = _element_path(path)
    return sorted(info.children) if info else []


def allowed_attributes(*path: str) -> dict[str, bool]:
    """Attribute name -> required, for the element at ``path``."""
    info = _element_path(path)
    return {k: a.required for k, a in sorted(info.attributes.items())} if info else {}


def _names(items) -> str:
    items = sorted(items)
    return ", ".join(f"<{n}>" for n in items) if items else "none"


# --- validation ----------------------------------------------------------------------------------


def validate(root, smap: SourceMap, path: str | None) -> None:
    """Raise :class:`ScriptSchemaError` at the first schema violation of ``root``; return when valid."""
    schema = relaxng()
    if schema.validate(etree.ElementTree(root)):
        return
    log = list(schema.error_log)
    found = _diagnose(root, smap, path)
    if found is not None:
        raise found
    raise _translate(log, root, smap, path)


def _diagnose(root, smap: SourceMap, path) -> ScriptSchemaError | None:
    tables = _tables()
    info = tables.roots.get(root.tag)
    if info is None:
        line, col = smap.element(root)
        return ScriptSchemaError(f"The root element must be {_names(tables.roots)}, got <{root.tag}>.", path, line, col)
    return _visit(root, info, tables, smap, path)


def _visit(el, info: _Elem, tables: _Tables, smap: SourceMap, path) -> ScriptSchemaError | None:
    for name, value in el.attrib.items():
        attr = info.attributes.get(name)
        if attr is None:
            line, col = smap.attribute(el, name)
            allowed = ", ".join(sorted(info.attributes)) or "none"
            return ScriptSchemaError(f"Unknown attribute {name!r} on <{el.tag}>; allowed attributes: {allowed}.",
                                     path, line, col)
        if not tables.check_value(attr.pattern, value):
            line, col = smap.attribute(el, name)
            return ScriptSchemaError(f"Bad value for {name!r} on <{el.tag}>: expected {tables.describe(attr.pattern)},"
                                     f" got {value!r}.", path, line, col)
    missing = [n for n, a in sorted(info.attributes.items()) if a.required and n not in el.attrib]
    if missing:
        line, col = smap.element(el)
        return ScriptSchemaError(f"<{el.tag}> is missing the required attribute {missing[0]!r}.", path, line, col)
    if not info.text and (el.text or "").strip():
        line, col = smap.element(el)
        return ScriptSchemaError(f"Unexpected text {el.text.strip()[:40]!r} inside <{el.tag}>; it takes only elements.",
                                 path, line, col)
    first_seen: dict[str, object] = {}
    for child in el:
        if not info.text and (child.tail or "").strip():
            line, col = smap.element(child)
            return ScriptSchemaError(f"Unexpected text {child.tail.strip()[:40]!r} inside <{el.tag}>;"
                                     f" it takes only elements.", path, line, col)
        if not is_element(child):
            continue
        sub = info.children.get(child.tag)
        if sub is None:
            line, col = smap.element(child)
            return ScriptSchemaError(f"Unknown element <{child.tag}> inside <{el.tag}>; allowed here: "
                                     f"{_names(info.children)}.", path, line, col)
        once = child.tag not in info.repeatable and not (info.single_node and child.tag in tables.node_names)
        if once and child.tag in first_seen:
            line, col = smap.element(child)
            first_line, _ = smap.element(first_seen[child.tag])
            return ScriptSchemaError(f"<{child.tag}> may appear only once inside <{el.tag}> (the first is on line "
                                     f"{first_line}).", path, line, col)
        first_seen.setdefault(child.tag, child)
        err = _visit(child, sub, tables, smap, path)
        if err is not None:
            return err
    if info.single_node:
        nodes = [c for c in el if is_element(c) and c.tag in tables.node_names]
        if not nodes:
            line, col = smap.element(el)
            return ScriptSchemaError(f"<{el.tag}> needs a child node element, one of {_names(tables.node_names)}.",
                                     path, line, col)
        if len(nodes) > 1:
            line, col = smap.element(nodes[1])
            return ScriptSchemaError(f"<{el.tag}> takes one node element, and this <{nodes[1].tag}> is a second one"
                                     f" (combine several with <blend>, <blendspace> or <sequence>).", path, line, col)
    if info.needs_nodes and not any(is_element(c) and c.tag in tables.node_names for c in el):
        line, col = smap.element(el)
        return ScriptSchemaError(f"<{el.tag}> needs at least one child node element, one of "
                                 f"{_names(tables.node_names)}.", path, line, col)
    present = {c.tag for c in el if is_element(c)}
    missing = sorted(info.required - present)
    if missing:
        line, col = smap.element(el)
        return ScriptSchemaError(f"<{el.tag}> is missing its <{missing[0]}> element.", path, line, col)
    return None


_NOELEM = re.compile(r"Expecting an element (\S+), got nothing")
_EXTRA = re.compile(r"Element (\S+) has extra content: (\S+)")
_WRONG = re.compile(r"Did not expect element (\S+) there")
_PRIORITY = ["RELAXNG_ERR_ELEMNAME", "RELAXNG_ERR_ELEMWRONG", "RELAXNG_ERR_INVALIDATTR", "RELAXNG_ERR_NOELEM",
             "RELAXNG_ERR_EXTRACONTENT", "RELAXNG_ERR_INTERSEQ"]


def _translate(log, root, smap: SourceMap, path) -> ScriptSchemaError:
    """Turn libxml2's most telling RelaxNG message into one located, readable error."""
    if not log:
        return ScriptSchemaError("The script does not follow the schema (no detail from the validator).", path, 1)
    rank = {t: i for i, t in enumerate(_PRIORITY)}
    # libxml2 also logs the parents' knock-on failures: prefer the most telling kind, then the deepest node
    entry = min(log, key=lambda e: (rank.get(e.type_name, len(rank)), -(e.path or "").count("/"), e.line))
    el = _node_at(root, entry.path)
    line, col = smap.element(el) if el is not None else (entry.line or None, None)
    tag = el.tag if el is not None else "?"
    msg = entry.message
    ctx = _context_of(el)
    if (m := _NOELEM.match(msg)) is not None:
        # libxml2 names only the first alternative of a choice: speak of the whole node choice.
        want = m.group(1)
        nodes = _tables().node_names
        text = (f"<{tag}> needs a child node element, one of {_names(nodes)}." if want in nodes
                else f"<{tag}> is missing its <{want}> element.")
        return ScriptSchemaError(text, path, line, col)
    if (m := _EXTRA.match(msg)) is not None:
        parent = el.getparent() if el is not None else None
        ptag = parent.tag if parent is not None else m.group(1)
        return ScriptSchemaError(f"<{ptag}> has one element too many: <{m.group(2)}> is not allowed here"
                                 f" (this element takes a single child node, or the order is wrong).", path, line, col)
    if entry.type_name == "RELAXNG_ERR_INTERSEQ":
        parent = el.getparent() if el is not None else None
        ptag = parent.tag if parent is not None else "?"
        return ScriptSchemaError(f"<{tag}> is repeated or missing a required sibling inside <{ptag}>; it takes "
                                 f"{_names(allowed_children(*ctx[:-1]))}, each once unless it may repeat.", path, line, col)
    if entry.type_name == "RELAXNG_ERR_ATTRVALID":
        return ScriptSchemaError(f"<{tag}> has a missing or invalid attribute; it takes: "
                                 f"{', '.join(allowed_attributes(*ctx)) or 'none'}.", path, line, col)
    return ScriptSchemaError(f"Schema violation at <{tag}>: {msg}.", path, line, col)


def _context_of(el) -> tuple[str, ...]:
    names = []
    while el is not None:
        names.append(el.tag)
        el = el.getparent()
    return tuple(reversed(names))


def _node_at(root, xpath: str | None):
    if not xpath:
        return None
    try:
        found = root.getroottree().xpath(xpath)
    except etree.XPathError:
        return None
    return found[0] if found and is_element(found[0]) else None
