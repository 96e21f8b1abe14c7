"""The loci-ecs command: every subcommand is wired, and the benchmark's JSON has the promised fields."""

from __future__ import annotations

import json

import pytest

from loci_ecs.demos.cli import COMMANDS, main


def test_help_lists_every_command(capsys):
    assert main([]) == 2
    out = capsys.readouterr().out
    for name in COMMANDS:
        assert name in out


def test_unknown_command_is_an_error():
    with pytest.raises(SystemExit):
        main(["nope"])


def test_bench_json_has_the_b1_fields(capsys):
    assert main(["bench", "--actors", "64", "--frames", "3", "--threads", "1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    row = data["results"][0]
    assert data["benchmark"] == "B1" and data["joints"] == 31
    for key in ("median_ms", "ns_per_joint", "actors_in_16_7ms", "bytes_per_actor", "threads"):
        assert key in row
    assert row["actors"] == 64 and 0 < row["bytes_per_actor"] < 2048


def test_bench_contended_rows_run_beside_a_busy_core(capsys):
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba started with one thread")
    assert main(["bench", "--actors", "64", "--frames", "3", "--threads", "1", "2", "--channels", "3",
                 "--no-steering", "--contended", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["results"]
    busy = [r for r in rows if r.get("contended")]
    assert [(r["threads"] if not r["adaptive"] else "auto") for r in busy] == [1, 2, "auto"]
    assert busy[2]["threads_chosen"] in (1, 2) and busy[0]["threads_chosen"] is None
    assert all(r["median_ms"] > 0 for r in busy)


def test_crowd_without_rendering_prints_a_summary(capsys):
    assert main(["crowd", "--actors", "20", "--seconds", "1", "--no-render"]) == 0
    out = capsys.readouterr().out
    assert "footsteps:" in out and "frame ms" in out


def test_info_reports_a_broken_file(tmp_path, capsys):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    assert main(["info", str(bad)]) == 1
    captured = capsys.readouterr()
    message = captured.err + captured.out
    assert "bad.bvh" in message and "bad.bvh:5:1:" in message and "OFFSET Z" in message, message


def test_crowd_falls_back_to_simulation_when_no_renderer_starts(monkeypatch, capsys):
    import loci_ecs.systems.render as render

    def broken(*args, **kwargs):
        raise render.RenderError("no EGL here (test)")

    monkeypatch.setattr(render, "Renderer", broken)
    assert main(["crowd", "--actors", "5", "--seconds", "0.5"]) == 0  # auto mode: still runs
    captured = capsys.readouterr()
    assert "simulating only" in captured.err and "footsteps:" in captured.out
    assert main(["crowd", "--actors", "5", "--seconds", "0.5", "--headless"]) == 1  # forced: an error


def test_version(capsys):
    from loci_ecs import __version__

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"loci-ecs {__version__}"


def test_clips_folder_messages(tmp_path, capsys, bvh_dir):
    assert main(["crowd", "--clips", str(tmp_path / "nosuch"), "--no-render"]) == 1
    assert "does not exist" in capsys.readouterr().err
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for name in ("accad_Female1_B03_Walk1.bvh", "accad_Female1_C03_Run.bvh"):
        (mixed / name).symlink_to(bvh_dir / name)
    assert main(["crowd", "--clips", str(mixed), "--no-render", "--seconds", "0.1"]) == 1
    err = capsys.readouterr().err
    assert "no idle clip" in err and "B03_Walk1.bvh (its name says walk)" in err  # refuses, and says why
    (mixed / "accad_Female1_A01_Stand.bvh").symlink_to(bvh_dir / "accad_Female1_A01_Stand.bvh")
    assert main(["crowd", "--clips", str(mixed), "--no-render", "--seconds", "0.1", "--actors", "3"]) == 0
    out = capsys.readouterr().out
    assert "idle       <- accad_Female1_A01_Stand.bvh (its name says idle)" in out
    assert "turn_left  <- accad_Female1_B03_Walk1.bvh (no turn left clip: the walk stands in)" in out


def test_a_script_error_prints_once_and_no_phantom_reloads(tmp_path, capsys):
    bad = tmp_path / "bad.xml"
    bad.write_text("<actor>\n  <activities>\n    <activity id='a'><nosuch/></activity>\n  </activities>\n</actor>\n")
    assert main(["script", str(bad), "--no-render", "--seconds", "0.1"]) == 1
    err = capsys.readouterr().err
    assert err.count("bad.xml:3") == 1 and "no version loaded yet" not in err, err
    good = tmp_path / "good.xml"
    good.write_text("<actor><activities><activity id='a'><clip name='procedural:walk'/></activity></activities>"
                    "</actor>")
    assert main(["script", str(good), "--no-render", "--seconds", "0.2"]) == 0
    assert "reload" not in capsys.readouterr().out
