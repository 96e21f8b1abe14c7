"""Error types for motion-capture files: one ``ValueError`` subclass per format, carrying where.

Every failure while reading a BVH or ASF/AMC file is one of these, never a bare ``IndexError`` or
``UnicodeDecodeError``. ``line`` and ``column`` are 1-based; either is None when the failure is
not about a place in the text (a file that cannot be opened).
"""

from __future__ import annotations

__all__ = ["MocapFileError", "BvhError", "AsfAmcError"]


class MocapFileError(ValueError):
    """A motion-capture file could not be read.

    Attributes
    ----------
    reason : str
        What was expected and what was found, without the location prefix.
    line, column : int or None
        1-based position of the offending token.
    path : str or None
        The file, when it came from one.
    """

    def __init__(self, reason: str, line: int | None = None, column: int | None = None, path: str | None = None):
        self.reason = reason
        self.line = line
        self.column = column
        self.path = None if path is None else str(path)
        super().__init__(self._format())

    def _format(self) -> str:
        where = []
        if self.path is not None:
            where.append(self.path)
        if self.line is not None:
            where.append(f"line {self.line}" + (f", column {self.column}" if self.column is not None else ""))
        return (": ".join(where) + ": " if where else "") + self.reason

    def with_path(self, path: str | None) -> "MocapFileError":
        """The same error, naming ``path`` (used when a text parse turns out to come from a file)."""
        if path is None or self.path is not None:
            return self
        return type(self)(self.reason, self.line, self.column, path)

    def __reduce__(self):
        return (type(self), (self.reason, self.line, self.column, self.path))


class BvhError(MocapFileError):
    """A BVH file is malformed (or could not be read)."""


class AsfAmcError(MocapFileError):
    """An ASF skeleton or AMC motion file is malformed (or could not be read)."""
