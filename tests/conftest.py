"""Shared fixtures: the real test data (skipped when absent) and a clean esper world per test."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

REPO = Path(__file__).resolve().parent.parent


def _find_shared_data() -> Path | None:
    env = os.environ.get("LOCI_SHARED_DATA")
    candidates = [Path(env)] if env else []
    candidates += [REPO.parent / "shared" / "data", REPO / ".." / "shared" / "data"]
    for c in candidates:
        if c.is_dir():
            return c.resolve()
    return None


SHARED_DATA = _find_shared_data()

# CI replays a fixed set of examples (a red build must be reproducible); local runs keep exploring
# new ones, which is where new counterexamples get found and then pinned as plain tests.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` (BVH and ASF/AMC test corpus); skips the test when it is not there."""
    if SHARED_DATA is None:
        pytest.skip("../shared/data not found (set LOCI_SHARED_DATA to point at it)")
    return SHARED_DATA


@pytest.fixture(scope="session")
def bvh_dir(shared_data: Path) -> Path:
    d = shared_data / "bvh"
    if not d.is_dir():
        pytest.skip(f"{d} not found")
    return d


@pytest.fixture(scope="session")
def gltf_dir(shared_data: Path) -> Path:
    """``../shared/data/gltf`` (Khronos sample models); skips the test when it is not there."""
    d = shared_data / "gltf"
    if not d.is_dir():
        pytest.skip(f"{d} not found")
    return d


@pytest.fixture(scope="session")
def egl():
    """Skips the test when no headless OpenGL 3.3 context (EGL) can be made here."""
    from loci_ecs.systems.render import RenderError, Renderer

    try:
        Renderer(64, 64, "headless").close()
    except RenderError as err:
        pytest.skip(f"no headless OpenGL 3.3 context (EGL): {err}")


@pytest.fixture(scope="session")
def xvfb():
    """A virtual X display for real windows, as its DISPLAY name; skips without Xvfb."""
    import shutil
    import subprocess

    exe = shutil.which("Xvfb")
    if exe is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb to test window mode)")
    display = ":97"
    proc = subprocess.Popen([exe, display, "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    yield display
    proc.terminate()
    proc.wait(timeout=10)


@pytest.fixture(autouse=True)
def _reset_esper():
    """Each test starts and ends with an empty default esper world."""
    import esper

    esper.switch_world("default")
    esper.clear_database()
    yield
    esper.switch_world("default")
    esper.clear_database()
    for name in list(esper.list_worlds()):
        if name != "default":
            esper.delete_world(name)
