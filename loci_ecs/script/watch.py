"""Hot reload: poll a script file once per frame and hand back a new ActorScript when it changes.

No threads: the frame loop calls :meth:`ScriptWatcher.poll`, which costs one ``stat`` of the script
(and of its clip files) when nothing changed. A broken edit never replaces the running script:
the watcher keeps the last good version, records the error in ``last_error``, reports it once
(to ``stream``), and tries again on the next change.

Only a regular file is read: a path that is (or becomes) a FIFO, a device or a directory is
reported as a :class:`ScriptError` naming the path, checked with ``os.stat`` before opening (and
the file is then opened non-blocking and checked again), so ``poll()`` never blocks the frame loop.
"""

from __future__ import annotations

import hashlib
import os
import stat
import sys
from pathlib import Path
from typing import Sequence, TextIO

from loci_ecs.io.mocap import read_file_bytes
from loci_ecs.script.clips import ClipLoader, DefaultClipLoader
from loci_ecs.script.errors import ScriptError
from loci_ecs.script.parser import ActorScript, load_script

__all__ = ["ScriptWatcher"]

_MAX_SCRIPT_BYTES = 1 << 30  # a runaway file is refused rather than read into memory


def _stat(path: Path) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_mtime_ns, st.st_size


class ScriptWatcher:
    """Watches ``path`` (and the clip files its last good version used).

    path : str or Path
        The script file.
    search_paths, clip_loader :
        As for :func:`~loci_ecs.script.load_script`. One default loader is kept across reloads,
        so unchanged BVH files are not parsed again.
    stream : text stream or None
        Where a broken edit is reported (once per distinct broken version); None: silent.

    ``poll()`` returns the script the first time it loads, then a new one after each change that
    parses; otherwise None. ``current`` is the last good script (None until one has loaded).
    """

    def __init__(self, path: str | Path, search_paths: Sequence[str | Path] = (), clip_loader: ClipLoader | None = None,
                 *, stream: TextIO | None = sys.stderr):
        self.path = Path(path)
        self.search_paths = tuple(search_paths)
        self.clip_loader = clip_loader or DefaultClipLoader()
        self.stream = stream
        self.current: ActorScript | None = None
        self.last_error: ScriptError | None = None
        self.reloads = 0  # successful loads so far
        self._signature: tuple | None = None
        self._key: tuple | None = None

    def _watched(self) -> list[Path]:
        files = [self.path]
        if self.current is not None:
            files += [Path(s) for s in self.current.clip_sources.values() if not s.startswith("procedural:")]
        return files

    def poll(self) -> ActorScript | None:
        """A new :class:`ActorScript` when the file changed and parses; None otherwise (see class doc)."""
        signature = tuple(_stat(p) for p in self._watched())
        if signature == self._signature:
            return None
        self._signature = signature
        try:
            mode = os.stat(self.path).st_mode
        except OSError:
            mode = None  # reported by the read below
        if mode is not None and not stat.S_ISREG(mode):
            # reading a FIFO or a device would block the frame loop: refuse, and look again when it changes
            self._report(ScriptError("Cannot read the script: not a regular file (a FIFO, a device or a "
                                     "directory).", self.path))
            return None
        try:
            data, _ = read_file_bytes(self.path, ScriptError, _MAX_SCRIPT_BYTES)
        except ScriptError as exc:  # e.g. mid-save by an editor that replaces the file: try again next frame
            self._signature = None
            self._report(ScriptError(f"Cannot read the script: {exc.message}.", self.path))
            return None
        # Same bytes and same clip files (a mere touch): nothing to do.
        key = (hashlib.sha1(data).digest(), signature[1:])
        if key == self._key:
            return None
        self._key = key
        try:
            script = load_script(self.path, self.search_paths, self.clip_loader)
        except ScriptError as exc:
            self._report(exc)
            return None
        self.current = script
        self.last_error = None
        self.reloads += 1
        # The new version may use other clip files: watch those from now on.
        self._signature = tuple(_stat(p) for p in self._watched())
        self._key = (key[0], self._signature[1:])
        return script

    def _report(self, exc: ScriptError) -> None:
        if self.last_error is not None and str(self.last_error) == str(exc):
            return
        self.last_error = exc
        if self.stream is not None:
            kept = "keeping the previous version" if self.current is not None else "no version loaded yet"
            print(f"script reload failed ({kept}): {exc}", file=self.stream)
