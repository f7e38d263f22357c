"""Frame-exact video access (issue #17): seeks checked by timestamp on a variable-frame-rate file."""

from __future__ import annotations

from fractions import Fraction

import cv2
import numpy as np
import pytest

from pipeline.core.errors import InputError
from pipeline.io.session import _VideoReader

av = pytest.importorskip("av")  # PyAV writes the file with the timestamps we choose

N_FRAMES = 150
BITS = 8


def _code(bgr: np.ndarray) -> int:
    """The frame number painted into the frame as 8 vertical bars."""
    return sum(1 << b for b in range(BITS) if bgr[bgr.shape[0] // 2, b * 8 + 4, 2] > 127)


@pytest.fixture(scope="module")
def vfr_video(tmp_path_factory):
    """150 H.264 frames whose spacing alternates between 20 ms and 50 ms every 10 frames."""
    path = tmp_path_factory.mktemp("vfr") / "vfr.mp4"
    out = av.open(str(path), "w")
    stream = out.add_stream("libx264", rate=30)
    stream.width, stream.height, stream.pix_fmt = 64, 48, "yuv420p"
    stream.codec_context.time_base = Fraction(1, 1000)
    stream.codec_context.gop_size = 25
    t = 0
    for i in range(N_FRAMES):
        img = np.zeros((48, 64, 3), np.uint8)
        for b in range(BITS):
            img[:, b * 8 : (b + 1) * 8, 0] = 255 if (i >> b) & 1 else 0
        frame = av.VideoFrame.from_ndarray(img, format="rgb24")
        frame.pts, frame.time_base = t, Fraction(1, 1000)
        for packet in stream.encode(frame):
            out.mux(packet)
        t += 20 if (i // 10) % 2 == 0 else 50
    for packet in stream.encode():
        out.mux(packet)
    out.close()
    return path


def test_plain_seek_is_inexact_on_this_file(vfr_video):
    # the premise: OpenCV's frame seek lands elsewhere on a variable-frame-rate file
    wrong = 0
    for target in (30, 80, 121):
        cap = cv2.VideoCapture(str(vfr_video), cv2.CAP_FFMPEG)
        cap.set(cv2.CAP_PROP_POS_FRAMES, target)
        ok, bgr = cap.read()
        cap.release()
        wrong += int(not ok or _code(bgr) != target)
    assert wrong >= 1


def test_reader_returns_the_frame_asked_for_in_any_order(vfr_video):
    reader = _VideoReader(vfr_video)
    rng = np.random.default_rng(0)
    order = [0, 1, 120, 30, 31, 80, 149, 5, 60, 59] + rng.integers(0, N_FRAMES, 20).tolist()
    try:
        for index in order:
            assert _code(reader.read(index)) == index
        assert len(reader.timestamps()) == N_FRAMES
        with pytest.raises(InputError, match="the video has 150 frames"):
            reader.read(400)
    finally:
        reader.close()
