"""Runs the Khronos glTF-Validator (npm package ``gltf-validator``) on written files, when available.

The package is looked for in ``$LOCI_GLTF_VALIDATOR`` (a ``node_modules`` folder, or a folder
holding one), then in ``/tmp/gltfv/node_modules``; ``node`` must be on PATH. Install it outside
the repository, e.g. ``npm install --prefix /tmp/gltfv gltf-validator``. Tests skip without it.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

_SCRIPT = r"""
const fs = require('fs'), path = require('path');
const validator = require(process.argv[1]);
(async () => {
  const out = {};
  for (const f of process.argv.slice(2)) {
    const r = await validator.validateBytes(new Uint8Array(fs.readFileSync(f)), {
      uri: path.basename(f), maxIssues: 50,
      externalResourceFunction: (uri) => Promise.resolve(
        new Uint8Array(fs.readFileSync(path.resolve(path.dirname(f), decodeURIComponent(uri))))),
    });
    out[f] = r.issues;
  }
  console.log(JSON.stringify(out));
})().catch((e) => { console.error(String(e)); process.exit(2); });
"""


def validator_module() -> Path | None:
    """The gltf-validator package folder, or None when it (or node) is missing."""
    if shutil.which("node") is None:
        return None
    env = os.environ.get("LOCI_GLTF_VALIDATOR")
    roots = [Path(env)] if env else []
    roots.append(Path("/tmp/gltfv/node_modules"))
    for r in roots:
        for cand in (r / "gltf-validator", r / "node_modules" / "gltf-validator"):
            if (cand / "package.json").is_file():
                return cand
    return None


def validate(paths: list[str | os.PathLike]) -> dict[str, dict]:
    """Issue summary per file (``numErrors``, ``numWarnings``, ``messages``); needs :func:`validator_module`."""
    mod = validator_module()
    assert mod is not None
    res = subprocess.run(["node", "-e", _SCRIPT, str(mod), *map(str, paths)], capture_output=True, text=True,
                         timeout=120)
    if res.returncode != 0:
        raise RuntimeError(f"gltf-validator failed: {res.stderr.strip()}")
    return json.loads(res.stdout)
