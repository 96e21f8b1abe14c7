"""Script errors: one ValueError subclass family carrying file, line and column.

Every problem with a script (malformed XML, a schema violation, a bad number, a clip that cannot
be found, a cycle of ``<use>`` references, clips with different skeletons) is reported as a
:class:`ScriptError` whose ``str()`` reads ``path:line:column: message``, so editors can jump to it.
Lines and columns are 1-based; either is None where it is not known.
"""

from __future__ import annotations

from loci_ecs.errors import LocatedError, format_location

from pathlib import Path
from typing import Sequence

__all__ = [
    "ScriptError", "ScriptSyntaxError", "ScriptSchemaError", "ScriptValueError", "ScriptCycleError",
    "ClipNotFoundError", "SkeletonMismatchError",
]


class ScriptError(LocatedError):
    """A problem in an actor script, located in its file.

    message : str
        What went wrong, for a person (no location prefix).
    path : str or None
        The script's file (or the ``source`` label given to :func:`parse_script`).
    line, column : int or None
        1-based position of the offending element, attribute or character.
    """

    def _render(self) -> str:
        return f"{format_location(self.path or '<script>', self.line, self.column)}: {self.message}"


class ScriptSyntaxError(ScriptError):
    """The file is not well-formed XML."""


class ScriptSchemaError(ScriptError):
    """The XML does not follow the schema (loci.rng): unknown element or attribute, missing one, bad type."""


class ScriptValueError(ScriptError):
    """A value the schema allows but the script cannot use: out of range, undeclared parameter, unknown bone."""


class ScriptCycleError(ScriptError):
    """``<use ref=...>`` references that loop back on themselves."""


class ClipNotFoundError(ScriptError):
    """A clip name that no search path (or procedural library) provides.

    name : str
        The clip name as written in the script.
    searched : tuple of str
        Every place that was tried, in order.
    """

    def __init__(self, name: str, searched: Sequence[str | Path] = (), detail: str = "", path=None, line=None,
                 column=None):
        self.name = name
        self.searched = tuple(str(s) for s in searched)
        self.detail = detail
        tried = "".join(f"\n  - {s}" for s in self.searched)
        msg = f"Clip {name!r} not found{': ' + detail if detail else ''}."
        if tried:
            msg += f" Searched:{tried}"
        super().__init__(msg, path, line, column)


class SkeletonMismatchError(ScriptError):
    """Two clips of one actor whose skeletons have different topologies."""
