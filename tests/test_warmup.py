"""First-run message: a cold kernel cache is announced and each stage reported; a warm one is silent."""

from __future__ import annotations

from loci_ecs.systems import warmup


def test_warm_cache_is_silent():
    said = []
    warmup.warm_up(said.append)  # the suite has compiled everything by now, or this compiles it
    said.clear()
    assert warmup.kernels_cached()
    warmup.warm_up(said.append)
    assert said == []


def test_cold_cache_is_announced_with_each_stage(monkeypatch):
    monkeypatch.setattr(warmup, "kernels_cached", lambda: False)
    said = []
    warmup.warm_up(said.append)
    assert "first run only" in said[0]
    stages = [line.split()[0] for line in said[1:-1]]
    assert stages == ["spawn", "activities", "playheads", "blend", "root_motion", "events", "world_pose"]
    assert said[-1].startswith("loci-ecs: kernels ready in")


def test_cli_warms_up_before_a_demo(monkeypatch, capsys):
    from loci_ecs.demos import cli

    calls = []
    monkeypatch.setattr(warmup, "warm_up", lambda: calls.append(1))
    assert cli.main(["events", "--seconds", "0.1", "--no-render"]) == 0
    assert calls == [1]
