"""Run every ```python snippet of README.md, in order, in one namespace (the tutorial must work)."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def snippets() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), flags=re.S)


def test_readme_has_the_tutorial_snippets():
    text = "\n".join(snippets())
    for needed in ("load_bvh", "Tree(", "spawn_actor", "on_event", "load_script"):
        assert needed in text, f"README tutorial lacks a snippet using {needed}"


def test_readme_snippets_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # an empty folder: the tutorial makes its own walk.bvh
    namespace: dict = {}
    for k, code in enumerate(snippets()):
        exec(compile(code, f"README.md snippet {k + 1}", "exec"), namespace)
    sim = namespace["sim"]
    assert sum(namespace["steps"].values()) > 0
    assert sim.activity(namespace["actor"]) == "tour"
    assert namespace["world"].shape[1:] == (31, 3)


def test_readme_commands_are_marked():
    text = README.read_text(encoding="utf-8")
    assert "<!-- main-command -->" in text and "<!-- test-command -->" in text
