"""Window mode for real: the viewer runs under a virtual X display (Xvfb) when one can be started.

Skips when Xvfb is not installed (CI machines without it) or no GL context can be made on it.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.gl


@pytest.fixture(scope="module")
def xvfb():
    exe = shutil.which("Xvfb")
    if exe is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb to test window mode)")
    display = ":97"
    proc = subprocess.Popen([exe, display, "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    yield display
    proc.terminate()
    proc.wait(timeout=10)


def test_crowd_viewer_runs_in_a_window(xvfb):
    # a child process: pyglet chooses window vs headless once per process, at import
    code = textwrap.dedent("""
        import sys
        from loci_ecs.demos.crowd import build_crowd
        from loci_ecs.systems.render import run_scene
        crowd = build_crowd(12)
        seen = {}
        def setup(renderer):
            seen["mode"] = renderer.mode
            key = renderer.pyglet.window.key
            renderer.window.dispatch_event("on_key_press", key.F, 0)  # follow an actor
        rc = run_scene(crowd.sim, step=crowd.step, frames=0, headless=False, window_frames=25, setup=setup)
        print("RESULT", rc, seen.get("mode"), crowd.sim.frame)
        sys.exit(rc)
    """)
    env = dict(os.environ, DISPLAY=xvfb)
    env.pop("WAYLAND_DISPLAY", None)
    try:
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=180)
    except subprocess.TimeoutExpired:
        pytest.fail("the windowed viewer did not finish 25 frames in 180 s")
    if out.returncode != 0 and ("GLX" in out.stderr or "context" in out.stderr.lower()):
        pytest.skip(f"no OpenGL 3.3 context on Xvfb: {out.stderr.strip().splitlines()[-1]}")
    assert out.returncode == 0, out.stderr
    line = next(l for l in out.stdout.splitlines() if l.startswith("RESULT"))
    _, rc, mode, frames = line.split()
    assert rc == "0" and mode == "window" and int(frames) >= 20
