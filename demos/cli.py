"""The ``loci-ecs`` command: one subcommand per demo or tool, each in its own module.

Each subcommand module defines ``add_arguments(parser)`` and ``run(args) -> int``; it is imported
only when chosen, so ``loci-ecs info`` never pays for numba or OpenGL start-up.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# subcommand -> (module, one-line help)
COMMANDS = {
    "info": ("loci_ecs.demos.info", "print a BVH or ASF/AMC file's skeleton, frames, rate, channel orders and warnings"),
    "play": ("loci_ecs.demos.play", "play a BVH file or a glTF character's animations (window, or PNG frames when headless)"),
    "crowd": ("loci_ecs.demos.crowd", "run the crowd demo (procedural humanoids blending idle/walk/run/turns)"),
    "bench": ("loci_ecs.demos.bench", "run the B1 crowd-frame benchmark through the real Simulation"),
    "script": ("loci_ecs.demos.script", "run an XML animation script (hot reload)"),
    "montage": ("loci_ecs.demos.montage", "the seed's XML montage (procedural clips, or --clips DIR for the seed files)"),
    "prototype": ("loci_ecs.demos.prototype", "a keyboard-controlled character (WASD, Shift, Space to jump)"),
    "convert": ("loci_ecs.demos.convert", "convert a BVH take to glTF (.glb/.gltf): skeleton, skin and animation"),
    "events": ("loci_ecs.demos.events", "the minimal anim-event subscriber"),
    "mm": ("loci_ecs.demos.mm", "motion matching: build a database, a keyboard prototype or a goal-seeking crowd"),
}


# commands that step a Simulation: their first frame would otherwise stall silently on a cold cache
WARM_UP = {"play", "crowd", "script", "montage", "prototype", "events"}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="loci-ecs", description="Human-figure animation as an ECS.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] in (["--version"], ["-V"]):
        from loci_ecs import __version__

        print(f"loci-ecs {__version__}")
        return 0
    if not argv or argv[0] not in COMMANDS:
        args = parser.parse_args(argv)  # prints help / errors for unknown commands
        parser.print_help()
        return 2
    module = importlib.import_module(COMMANDS[argv[0]][0])
    if argv[0] in WARM_UP and not any(a in ("-h", "--help") for a in argv[1:]):
        from loci_ecs.systems.warmup import warm_up

        warm_up()  # says "compiling kernels (first run only)" when numba's cache is cold
    sub_parser = argparse.ArgumentParser(prog=f"loci-ecs {argv[0]}", description=COMMANDS[argv[0]][1])
    module.add_arguments(sub_parser)
    args = sub_parser.parse_args(argv[1:])
    label = f"loci-ecs {argv[0]}"
    if isinstance(getattr(args, "threads", None), int):  # bench takes a list and sets its own
        from loci_ecs.demos.options import apply_threads

        apply_threads(args, label)
    try:
        rc = int(module.run(args) or 0)
        if rc == 0 and hasattr(args, "screenshot"):
            from loci_ecs.demos.options import save_screenshot

            save_screenshot(args, label)
        return rc
    except KeyboardInterrupt:  # Ctrl-C outside a scene loop (those report and return themselves)
        print(f"loci-ecs {argv[0]}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
