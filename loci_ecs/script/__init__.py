"""XML actor scripts: schema (loci.rng), parsing into anim-tree specs, clip resolution, hot reload.

>>> script = load_script("demos/scripts/locomotion.xml")        # doctest: +SKIP
>>> script.activities["walk"].root, script.fade_ms["walk"], script.params
"""

from __future__ import annotations

from loci_ecs.script.clips import (PROCEDURAL_PREFIX, ClipLoader, DefaultClipLoader, LoadedClip, as_loaded_clip,
                                   resolve_clip_path)
from loci_ecs.script.errors import (ClipNotFoundError, ScriptCycleError, ScriptError, ScriptSchemaError,
                                    ScriptSyntaxError, ScriptValueError, SkeletonMismatchError)
from loci_ecs.script.parser import ActorScript, load_script, parse_script
from loci_ecs.script.schema import SCHEMA_FILE, allowed_attributes, allowed_children, relaxng
from loci_ecs.script.watch import ScriptWatcher

__all__ = [
    "ActorScript", "load_script", "parse_script", "ScriptWatcher",
    "ScriptError", "ScriptSyntaxError", "ScriptSchemaError", "ScriptValueError", "ScriptCycleError",
    "ClipNotFoundError", "SkeletonMismatchError",
    "ClipLoader", "DefaultClipLoader", "LoadedClip", "as_loaded_clip", "resolve_clip_path", "PROCEDURAL_PREFIX",
    "SCHEMA_FILE", "allowed_attributes", "allowed_children", "relaxng",
]
