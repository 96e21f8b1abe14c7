"""``loci-ecs mm prototype`` and ``loci-ecs mm crowd``: they run headless and draw actors, the
scripted keys and the goals steer them, and the window path takes real key events under Xvfb."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from loci_ecs.demos import mm

from test_demos import _last_png, bone_pixels  # noqa: E402  (tests/ is on sys.path under pytest)


def _args(argv):
    p = argparse.ArgumentParser()
    mm.add_arguments(p)
    return p.parse_args(argv)


@pytest.mark.gl
@pytest.mark.parametrize("argv", [["prototype", "--seconds", "3", "--fps", "20", "--headless", "--quiet"],
                                  ["crowd", "--actors", "12", "--seconds", "1.5", "--fps", "20", "--headless"]])
def test_mm_demo_runs_headless_and_draws_actors(egl, tmp_path, argv):
    assert mm.run(_args(argv + ["--out", str(tmp_path)])) == 0
    png = _last_png(tmp_path)
    assert bone_pixels(png) > 150, f"{argv[0]}: {png} shows no actor"


def test_prototype_keys_move_the_character():
    """Scripted W walks it forward (+Z at yaw 0), A turns it left (towards +X); no key: it stands."""
    proto = mm.MMPrototype(verbose=False)
    for _ in range(int(4.4 * 60)):   # idle, walk from 0.8 s, turn left from 3 s
        proto.scripted_step(1 / 60)
    p = proto.position()
    assert p[2] > 1.5 and p[0] > 0.2, p
    assert len(proto.log) >= 3          # footsteps reached the demo through the standard foot_down events
    still = mm.MMPrototype(verbose=False)
    for _ in range(150):
        still.step(1 / 60)
    assert np.linalg.norm(still.position()[[0, 2]]) < 0.3


def test_crowd_agents_reach_their_goals_and_get_new_ones():
    crowd = mm.MMCrowd(8, size=8.0, seed=3)
    first = crowd.goals.copy()
    for _ in range(8 * 60):
        crowd.step(1 / 60)
    assert crowd.arrivals >= 8
    assert np.any(np.any(crowd.goals != first, axis=1))
    # everyone headed somewhere: desired speeds are the walk speed away from the goals
    b = crowd.bank
    far = np.linalg.norm(crowd.goals[:b.n] - b.position[:b.n][:, [0, 2]], axis=1) > 1.5
    np.testing.assert_allclose(np.linalg.norm(b.field("desired_velocity")[far], axis=1), mm.WALK)


def test_bad_arguments_fail_cleanly(capsys):
    assert mm.run(_args(["crowd", "--actors", "0", "--no-render"])) == 2
    assert mm.run(_args(["prototype", "--seconds", "0", "--no-render"])) == 2
    assert mm.run(_args(["prototype", "--database", "/nonexistent/db.npz", "--no-render"])) == 1
    assert "mm" in capsys.readouterr().err


@pytest.mark.gl
def test_prototype_window_takes_key_events(xvfb):
    """Shift+W pressed on the window itself (pyglet's event queue, through the demo's handlers above
    the viewer's) reaches the demo's key state and makes the character run forward."""
    code = textwrap.dedent("""
        import sys
        from loci_ecs.demos.mm import MMPrototype, install_keys
        from loci_ecs.systems.render import run_scene
        proto = MMPrototype(verbose=False)
        seen = {}
        def setup(renderer):
            install_keys(proto)(renderer)
            key = renderer.pyglet.window.key
            seen["mode"] = renderer.mode
            renderer.window.dispatch_event("on_key_press", key.W, key.MOD_SHIFT)  # queued until the loop runs
        def step(dt):
            proto.step(dt)
            if proto.keys:
                seen.setdefault("held", "".join(sorted(proto.keys)))
        rc = run_scene(proto.sim, step=step, frames=0, dt=1 / 60, headless=False, window_frames=180,
                       setup=setup, follow=0, size=(480, 320))
        p = proto.position()
        print("RESULT", rc, seen.get("mode"), seen.get("held"), f"{p[2]:.3f}", proto.sim.frame)
        sys.exit(rc)
    """)
    env = dict(os.environ, DISPLAY=xvfb)
    env.pop("WAYLAND_DISPLAY", None)
    try:
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=240)
    except subprocess.TimeoutExpired:
        pytest.fail("the windowed prototype did not finish 180 frames in 240 s")
    if out.returncode != 0 and ("GLX" in out.stderr or "context" in out.stderr.lower()):
        pytest.skip(f"no OpenGL 3.3 context on Xvfb: {out.stderr.strip().splitlines()[-1]}")
    assert out.returncode == 0, out.stderr
    line = next(l for l in out.stdout.splitlines() if l.startswith("RESULT"))
    _, rc, mode, held, z, frames = line.split()
    assert rc == "0" and mode == "window" and held == "Ww" and int(frames) >= 170
    assert float(z) > 2.0, f"the character did not run forward: z = {z}"
