"""MP4 and GIF encoding of PNG frames: an ffmpeg is always available (PATH or imageio-ffmpeg's)."""

from __future__ import annotations

import numpy as np
import pytest

from loci_ecs.render.output import encode_video, encoders, save_png


def _frames(tmp_path, n=12):
    paths = []
    for i in range(n):
        img = np.zeros((48, 64, 3), np.uint8)
        img[:, (i * 5) % 64:(i * 5) % 64 + 8] = (255, 128, 0)  # a bar that moves
        paths.append(save_png(tmp_path / f"f_{i:03d}.png", img))
    return paths


def test_an_ffmpeg_is_available_on_a_fresh_install():
    assert encoders()["mp4"] is not None


def test_mp4_has_every_frame(tmp_path):
    import imageio_ffmpeg

    out = encode_video(_frames(tmp_path), tmp_path / "clip.mp4", fps=12)
    n_frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert n_frames == 12 and seconds == pytest.approx(1.0, abs=0.1)


def test_gif_and_bad_suffix(tmp_path):
    frames = _frames(tmp_path, 4)
    from PIL import Image

    gif = encode_video(frames, tmp_path / "clip.gif", fps=10)
    assert Image.open(gif).n_frames == 4
    from loci_ecs.errors import LociValueError

    with pytest.raises(LociValueError, match=".mp4 or .gif"):
        encode_video(frames, tmp_path / "clip.avi")
