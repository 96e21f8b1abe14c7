"""The error family: every error loci-ecs raises on purpose is a :class:`LociError`.

Each concrete class also derives from the built-in exception it stands for, so ``except
ValueError`` keeps working for code that does not know this package:

    LociError
    ├── LociValueError (ValueError)        bad values: out of range, wrong shape, NaN
    │   ├── LocatedError                   a place in a file: .path, .line, .column
    │   │   ├── MocapFileError -> BvhError, AsfAmcError, GltfError   (loci_ecs.io)
    │   │   └── ScriptError -> ScriptSyntaxError, ...                (loci_ecs.script)
    │   └── TreeError (.node_path)                                   (loci_ecs.animtree)
    ├── LociTypeError (TypeError)          an argument of the wrong kind
    ├── LociLookupError (LookupError)      StaleHandleError (despawned actor)
    │   └── LociKeyError (KeyError)        an unknown name: parameter, field, activity, entity
    └── LociRuntimeError (RuntimeError)    wrong state: a closed simulation, no GL context

Located errors all render as ``path:line:column: message`` (parts that are unknown are left
out, ``<input>`` stands for a text with no file), so editors and terminals can jump to them. The
location is data: code reads ``err.line``, never the message text.
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "LociError", "LociValueError", "LociTypeError", "LociLookupError", "LociKeyError", "LociRuntimeError", "LocatedError",
    "format_location",
]


class LociError(Exception):
    """Base of every error loci-ecs raises on purpose."""


class LociValueError(LociError, ValueError):
    """A value that loci-ecs cannot use (range, shape, finiteness)."""


class LociTypeError(LociError, TypeError):
    """An argument of the wrong kind; the message names the argument and what it accepts."""


class LociLookupError(LociError, LookupError):
    """A name, entity or handle that is not (or no longer) there."""

    def __str__(self) -> str:  # KeyError-style repr quoting is not wanted here
        return str(self.args[0]) if self.args else ""


class LociKeyError(LociLookupError, KeyError):
    """An unknown name (parameter, field, activity, clip, entity id)."""


class LociRuntimeError(LociError, RuntimeError):
    """An operation that the current state does not allow (a closed simulation, no GL context)."""


def format_location(path: str | None, line: int | None, column: int | None) -> str:
    """``path:line:column`` with unknown parts left out (``<input>`` when there is no path)."""
    parts = [path or "<input>"]
    if line is not None:
        parts.append(str(line))
        if column is not None:
            parts.append(str(column))
    return ":".join(parts)


class LocatedError(LociValueError):
    """A problem at a place in a file or text.

    message : str
        What went wrong, for a person, without the location prefix.
    path : str or None
        The file (or the label given for a text).
    line, column : int or None
        1-based position of the offending token, element or character.
    """

    def __init__(self, message: str, path: str | Path | None = None, line: int | None = None,
                 column: int | None = None):
        self.message = str(message)
        self.path = None if path is None else str(path)
        self.line = None if line is None else int(line)
        self.column = None if column is None else int(column)
        super().__init__(self._render())

    @property
    def location(self) -> str:
        """``path:line:column`` of this error."""
        return format_location(self.path, self.line, self.column)

    def _render(self) -> str:
        return f"{self.location}: {self.message}"

    def located(self, path: str | Path | None, line: int | None = None, column: int | None = None) -> "LocatedError":
        """A copy of this error (same class, same extra fields) placed at ``path:line:column``;
        a part given as None keeps the current value."""
        err = self.__class__.__new__(self.__class__)
        err.__dict__.update(self.__dict__)
        LocatedError.__init__(err, self.message, self.path if path is None else path,
                              self.line if line is None else line, self.column if column is None else column)
        return err

    def __reduce__(self):
        state = dict(self.__dict__)
        return (_rebuild_located, (type(self), state))


def _rebuild_located(cls: type, state: dict) -> LocatedError:
    err = cls.__new__(cls)
    err.__dict__.update(state)
    Exception.__init__(err, err._render())
    return err
