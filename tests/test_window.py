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


def test_prototype_keyboard_drives_the_character_in_a_real_window(xvfb):
    """Real X key events (xdotool) into the prototype's window: W/Shift walks and runs, A turns,
    Space starts the jump (instead of pausing the viewer)."""
    if shutil.which("xdotool") is None:
        pytest.skip("xdotool is not installed (apt-get install xdotool to send real key events)")
    code = textwrap.dedent("""
        import numpy as np
        from loci_ecs.demos import prototype
        from loci_ecs.systems.render import run_scene
        proto = prototype.Prototype(verbose=False)
        trace = []
        def step(dt):
            proto.step(dt)
            anim = proto.sim.anim(proto.actor)
            tr = proto.sim.transform(proto.actor)
            trace.append((proto.speed, tr.heading, float(anim.playheads[-1])))
        # the window runs faster than real time; the test ends it with Esc (the frame bound is a safety net)
        rc = run_scene(proto.sim, step=step, frames=int(600 * 30), dt=1 / 30, headless=False, title="loci-proto-test",
                       setup=prototype._install_keys(proto), follow=0, controls="W walk, Space jump")
        sp = np.array(trace)
        jumped = any(line.split()[1] == "jump" for line in proto.log)  # the jump clip's own marker fired
        print("RESULT", rc, f"{sp[:, 0].max():.3f}", f"{abs(sp[-1, 1] - sp[0, 1]):.3f}", int(jumped), len(sp))
    """)
    env = dict(os.environ, DISPLAY=xvfb)
    env.pop("WAYLAND_DISPLAY", None)
    child = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    xdo = ["xdotool"]
    try:
        found = subprocess.run(xdo + ["search", "--sync", "--onlyvisible", "--name", "loci-proto-test"], env=env,
                               capture_output=True, text=True, timeout=120)
        win = found.stdout.split()[0] if found.stdout.split() else None
        if win is None:
            child.kill()
            pytest.skip(f"the prototype window did not appear: {child.communicate()[1][-500:]}")
        import time

        def keys(*args):
            subprocess.run(xdo + [*args], env=env, check=True, timeout=30)

        keys("windowfocus", "--sync", win)     # no window manager on Xvfb: focus, then XTEST key events
        keys("keydown", "shift+w")
        time.sleep(2.0)
        keys("keydown", "a")
        time.sleep(1.5)
        keys("keyup", "a")
        keys("key", "space")
        time.sleep(1.0)
        keys("keyup", "shift+w")
        keys("key", "Escape")                    # Esc closes the viewer
        out, err = child.communicate(timeout=180)
    finally:
        if child.poll() is None:
            child.kill()
    if child.returncode != 0 and ("GLX" in err or "context" in err.lower()):
        pytest.skip(f"no OpenGL 3.3 context on Xvfb: {err.strip().splitlines()[-1]}")
    assert child.returncode == 0, err[-3000:]
    _, rc, top_speed, turned, jumped, n = next(l for l in out.splitlines() if l.startswith("RESULT")).split()
    assert "controls:" in out and "Space jump" in out   # the controls are printed at start
    assert float(top_speed) > 2.0, out                  # Shift+W ran (walk is 1.4, run 3.5)
    assert float(turned) > 0.2, out                     # A turned the heading
    assert jumped == "1", out                           # Space restarted the jump clip
