"""One namespace: everything installs under ``loci_ecs``, and a user's own modules never collide.

Two checks run in fresh processes, as a user would meet them:
- a game folder holding its own ``components.py``, ``systems.py`` and ``demos.py`` imports
  loci_ecs, builds a Simulation with a user field and a user system, and steps it;
- the project built as a wheel and installed (not editable) into a fresh virtual environment runs
  every command and demo from a folder outside the repository.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent

GAME = textwrap.dedent("""
    import numpy as np
    import components, systems, demos            # the user's own modules, same names as our folders
    import loci_ecs as loci
    from loci_ecs.procedural import humanoid, locomotion_clips
    from loci_ecs.animtree import Clip, Tree

    sim = loci.Simulation()
    sim.add_field("health", (), np.float32, default=components.Health.START)
    sim.add_system(systems.Regen(), before="playheads")
    skeleton = humanoid()
    ids = sim.spawn_actors(skeleton, Tree(Clip("walk")), 3, clips=locomotion_clips(skeleton),
                           fields={"health": [10.0, 20.0, 30.0]})
    for _ in range(5):
        sim.step(1 / 60)
    print(demos.NAME, [round(float(sim.field(e, "health")), 3) for e in ids])
""")


def _write_game(folder: Path) -> None:
    (folder / "components.py").write_text("class Health:\n    START = 100.0\n")
    (folder / "systems.py").write_text(textwrap.dedent("""
        import loci_ecs
        class Regen(loci_ecs.BankSystem):
            def process_bank(self, bank, dt):
                bank.fields["health"][:bank.n] += 1.0
    """))
    (folder / "demos.py").write_text("NAME = 'my-game'\n")
    (folder / "game.py").write_text(GAME)


def _clean_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def test_a_game_with_its_own_components_systems_and_demos_modules_runs(tmp_path):
    _write_game(tmp_path)
    done = subprocess.run([sys.executable, "game.py"], cwd=tmp_path, env=_clean_env(), capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip().splitlines()[-1] == "my-game [15.0, 25.0, 35.0]"


def test_every_package_folder_is_installed():
    """pyproject lists packages explicitly (three of them live outside loci_ecs/): none is forgotten."""
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {"loci_ecs." + ".".join(p.parent.relative_to(REPO / "loci_ecs").parts) if p.parent != REPO / "loci_ecs"
             else "loci_ecs" for p in (REPO / "loci_ecs").rglob("__init__.py")}
    found |= {f"loci_ecs.{top}" for top in ("components", "systems", "demos")}
    found |= {f"loci_ecs.{top}." + ".".join(p.parent.relative_to(REPO / top).parts)
              for top in ("components", "systems", "demos") for p in (REPO / top).rglob("__init__.py")
              if p.parent != REPO / top}
    assert found == listed, f"missing from pyproject: {sorted(found - listed)}; stale: {sorted(listed - found)}"


@pytest.fixture(scope="module")
def wheel_env(tmp_path_factory):
    """A fresh venv with the built wheel installed; dependencies come from this interpreter's
    site-packages through a .pth line (its .pth files, the editable install among them, stay unread)."""
    import site
    import sysconfig

    root = tmp_path_factory.mktemp("wheel")
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(root / "dist"),
                            str(REPO)], capture_output=True, text=True, timeout=600)
    if build.returncode != 0 and "Could not find a version" in build.stderr + build.stdout:
        pytest.skip("no network to fetch the build backend")
    assert build.returncode == 0, build.stderr[-3000:]
    wheel = next((root / "dist").glob("loci_ecs-*.whl"))
    venv = root / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    purelib = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    deps = [sysconfig.get_paths()["purelib"], *site.getsitepackages()]
    (Path(purelib) / "loci_deps.pth").write_text("\n".join(dict.fromkeys(deps)) + "\n")
    inst = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)],
                          capture_output=True, text=True, timeout=600)
    assert inst.returncode == 0, inst.stderr[-3000:]
    return venv, wheel


def test_the_wheel_installs_one_namespace(wheel_env):
    import zipfile

    _, wheel = wheel_env
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith((".dist-info", ".data"))}
    assert tops == {"loci_ecs"}, tops
    assert "loci_ecs/demos/scripts/montage.xml" in names
    assert "loci_ecs/script/loci.rng" in names


def test_every_command_runs_from_the_installed_wheel(wheel_env, tmp_path):
    venv, _ = wheel_env
    cli = str(venv / "bin" / "loci-ecs")
    env = _clean_env()
    work = tmp_path / "elsewhere"
    work.mkdir()
    make_bvh = ("import loci_ecs as l; from loci_ecs.procedural import humanoid, locomotion_clips; "
                "from loci_ecs.io import Mocap; s = humanoid(); l.save_bvh(Mocap(s, locomotion_clips(s)['walk']), 'walk.bvh')")
    steps = [
        [str(venv / "bin" / "python"), "-c", make_bvh],
        [cli, "--help"],
        [cli, "info", "walk.bvh"],
        [cli, "play", "walk.bvh", "--headless", "--frames", "3", "--out", "play"],
        [cli, "crowd", "--actors", "20", "--seconds", "0.5", "--no-render"],
        [cli, "montage", "--seconds", "0.5", "--no-render"],
        [cli, "events", "--seconds", "0.5", "--no-render"],
        [cli, "prototype", "--seconds", "0.5", "--no-render", "--quiet"],
        [cli, "bench", "--actors", "200", "--frames", "3", "--threads", "1"],
    ]
    for argv in steps:
        done = subprocess.run(argv, cwd=work, env=env, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, f"{argv[1:]} failed:\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
    script = work / "locomotion.xml"
    script.write_text((REPO / "demos" / "scripts" / "locomotion.xml").read_text())
    done = subprocess.run([cli, "script", str(script), "--seconds", "0.5", "--no-render"], cwd=work, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
