"""Source positions of elements and attributes in a script's text.

lxml gives an element only the line where its start tag *ends*, and libxml2's RelaxNG messages
carry no column, so errors would point at the wrong place for multi-line tags. This map scans
the text once for start tags (comments, CDATA, processing instructions and the DOCTYPE blanked
out), pairs them with the parsed elements in document order, and answers exact 1-based
``(line, column)`` positions for an element's ``<`` and for each of its attributes.
"""

from __future__ import annotations

import bisect
import re

from lxml import etree

__all__ = ["SourceMap"]

_BLANK = re.compile(r"<!--.*?-->|<!\[CDATA\[.*?\]\]>|<\?.*?\?>|<!DOCTYPE(?:[^\[>]|\[.*?\])*>", re.S)
_START_TAG = re.compile(r"<([A-Za-z_][\w.\-:]*)")
_ATTRIBUTE = re.compile(r"\s+([A-Za-z_][\w.\-:]*)\s*=\s*(?:\"[^\"]*\"|'[^']*')")


def _blank(m: re.Match) -> str:
    # Keep newlines so offsets and line numbers stay the same.
    return re.sub(r"[^\n]", " ", m.group(0))


class SourceMap:
    """Positions of the start tags of ``root``'s elements in ``text``.

    text : str
        The document text the tree was parsed from.
    root : lxml element
        The parsed root element.
    """

    def __init__(self, text: str, root):
        self.text = text
        self._line_starts = [0] + [m.end() for m in re.finditer("\n", text)]
        clean = _BLANK.sub(_blank, text)
        self._clean = clean
        starts = [m.start() for m in _START_TAG.finditer(clean)]
        # Keep the proxies alive so lxml hands back these same objects later (dict lookups work).
        self._elements = [el for el in root.iter() if isinstance(el.tag, str)]
        self._offset: dict = {}
        if len(starts) == len(self._elements):
            self._offset = {el: off for el, off in zip(self._elements, starts)}

    def position(self, offset: int) -> tuple[int, int]:
        """1-based ``(line, column)`` of a character offset."""
        i = bisect.bisect_right(self._line_starts, offset) - 1
        return i + 1, offset - self._line_starts[i] + 1

    def element(self, el) -> tuple[int | None, int | None]:
        """Where ``el``'s start tag begins; falls back to lxml's line with no column."""
        off = self._offset.get(el)
        if off is None:
            return getattr(el, "sourceline", None), None
        return self.position(off)

    def attribute(self, el, name: str) -> tuple[int | None, int | None]:
        """Where attribute ``name`` of ``el`` begins (or the element when it is not written)."""
        off = self._offset.get(el)
        if off is None:
            return self.element(el)
        pos = _START_TAG.match(self._clean, off).end()
        while True:  # walk the attributes one by one, so quoted values can never match
            m = _ATTRIBUTE.match(self._clean, pos)
            if m is None:
                return self.position(off)
            if m.group(1) == name:
                return self.position(m.start(1))
            pos = m.end()


def is_element(node) -> bool:
    """True for elements (not comments, processing instructions or entities)."""
    return isinstance(node, etree._Element) and isinstance(node.tag, str)
