"""Error types for motion-capture files: one ``ValueError`` subclass per format, carrying where.

Every failure while reading a BVH or ASF/AMC file is one of these, never a bare ``IndexError`` or
``UnicodeDecodeError``. ``line`` and ``column`` are 1-based; either is None when the failure is
not about a place in the text (a file that cannot be opened). They render as
``path:line:column: message``, like every :class:`~loci_ecs.errors.LocatedError`.
"""

from __future__ import annotations

from loci_ecs.errors import LocatedError

__all__ = ["MocapFileError", "BvhError", "AsfAmcError"]


class MocapFileError(LocatedError):
    """A motion-capture file could not be read.

    Attributes
    ----------
    reason : str
        What was expected and what was found, without the location prefix (same as ``message``).
    line, column : int or None
        1-based position of the offending token.
    path : str or None
        The file, when it came from one.
    """

    def __init__(self, reason: str, line: int | None = None, column: int | None = None, path: str | None = None):
        super().__init__(reason, path, line, column)

    @property
    def reason(self) -> str:
        return self.message

    def with_path(self, path: str | None) -> "MocapFileError":
        """The same error, naming ``path`` (used when a text parse turns out to come from a file)."""
        if path is None or self.path is not None:
            return self
        return self.located(path)


class BvhError(MocapFileError):
    """A BVH file is malformed (or could not be read)."""


class AsfAmcError(MocapFileError):
    """An ASF skeleton or AMC motion file is malformed (or could not be read)."""
