"""Run a call in a forked child with a deadline, so a test of "this terminates" fails instead of hanging.

Not collected (no test_ prefix). The child inherits the parent's compiled numba kernels, so the
deadline measures the call, not compilation (warm the kernel in the parent first).
"""

from __future__ import annotations

import multiprocessing as mp
import pickle
import traceback

__all__ = ["Hung", "call_bounded"]


class Hung(AssertionError):
    """The call did not return within its deadline."""


def _child(conn, fn, args, kwargs):
    try:
        result = ("ok", fn(*args, **kwargs))
    except BaseException as exc:  # noqa: BLE001 - shipped back and re-raised in the parent
        result = ("raised", exc, traceback.format_exc())
    try:
        conn.send(result)
    except (pickle.PicklingError, TypeError, AttributeError):
        conn.send(("raised", AssertionError(f"unpicklable result: {result[1]!r}"), ""))
    conn.close()


def call_bounded(fn, *args, timeout: float = 30.0, **kwargs):
    """``fn(*args, **kwargs)`` in a forked child; its result, its exception re-raised, or :class:`Hung`."""
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(child, fn, args, kwargs), daemon=True)
    proc.start()
    child.close()
    try:
        if not parent.poll(timeout):
            raise Hung(f"{getattr(fn, '__name__', fn)} did not return within {timeout} s")
        result = parent.recv()
    except EOFError:
        raise AssertionError(f"{getattr(fn, '__name__', fn)}: the child died (exit code {proc.exitcode})") from None
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join()
        parent.close()
    if result[0] == "raised":
        raise result[1]
    return result[1]
