"""`stare.vision.previews`: the previews every consumer makes the way the ingest does."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stare.vision.previews import PreviewSettings, preview_of, previewed, previews


def test_every_step_starts_with_a_preview():
    assert [i for i in range(32) if previewed(i, 15, 2)] == \
        [0, 2, 4, 6, 8, 10, 12, 14, 15, 17, 19, 21, 23, 25, 27, 29, 30]
    assert all(previewed(i, 15, 1) for i in range(20))


def test_preview_of_shrinks_and_round_trips():
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 255, (72, 128, 3), dtype=np.uint8)
    raw, scale = preview_of(frame, 0.5, None)
    assert raw.shape == (36, 64, 3) and scale == 0.5
    np.testing.assert_array_equal(raw, cv2.resize(frame, (64, 36), interpolation=cv2.INTER_AREA))
    jpeg, _ = preview_of(frame, 0.5, 50)
    assert jpeg.shape == raw.shape and not np.array_equal(jpeg, raw)


def test_previews_of_a_video(tmp_path):
    path = tmp_path / "v.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30, (64, 48))
    for k in range(20):
        writer.write(np.full((48, 64, 3), 10 * k, np.uint8))
    writer.release()
    got = list(previews(path, PreviewSettings(scale=0.5, every=3, step_frames=10,
                                              jpeg_quality=None), max_frames=18))
    assert [i for i, _, _ in got] == [0, 3, 6, 9, 10, 13, 16]
    assert all(p.shape == (24, 32, 3) and s == 0.5 for _, p, s in got)
    with pytest.raises(ValueError, match="cannot open"):
        next(previews(tmp_path / "missing.mp4", PreviewSettings()))
