"""Montage demo: the seed's first XML script (a looping sequence of clips with 500 ms crossfades),
with hot reload: edit the XML while it plays and the change applies on the next frame.

    python -m demos.montage                       # built-in procedural clips
    python -m demos.montage --clips DIR           # the seed script verbatim; DIR holds female/*.bvh

With ``--clips`` the seed script ``demos/scripts/montage.xml`` is used as written; its clip names
(``female/Female1_D6_CartWheel.bvh`` ...) resolve against the script's folder, then DIR.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from loci_ecs.demos import script as script_demo

__all__ = ["add_arguments", "run", "main"]

SCRIPTS = Path(__file__).resolve().parent / "scripts"


def add_arguments(p: argparse.ArgumentParser) -> None:
    script_demo.add_arguments(p)
    for action in p._actions:
        if action.dest == "file":  # optional here: the default depends on --clips
            action.nargs = "?"
            action.default = None
    p.set_defaults(out=Path("out/montage"))


def run(args: argparse.Namespace) -> int:
    if args.file is None:
        args.file = SCRIPTS / ("montage.xml" if args.clips else "procedural_montage.xml")
    return script_demo.run(args, title="montage")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m demos.montage", description=__doc__.splitlines()[0])
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
