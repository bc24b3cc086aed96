"""ePTZ window proposal and cropping (stare.vision.windows)."""

from __future__ import annotations

import numpy as np
import pytest

from stare.vision.windows import Window, crop_window, propose_window

FRAME = (1280, 720)


def _inside(window: Window, frame=FRAME) -> bool:
    return (
        window.x_px >= 0
        and window.y_px >= 0
        and window.x_px + window.w_px <= frame[0]
        and window.y_px + window.h_px <= frame[1]
    )


def test_window_is_box_plus_margin_and_std_centred_on_the_box():
    window = propose_window((500, 200, 100, 300), 10.0, FRAME, margin=0.1, std_gain=2.0)
    # 100 * 1.2 + 2 * 20 = 160 wide, 300 * 1.2 + 40 = 400 high
    assert (window.w_px, window.h_px) == (160, 400)
    assert window.centre_xy == (550.0, 350.0)
    assert window.zoom == pytest.approx(128 / 400)
    assert _inside(window)


def test_larger_std_gives_larger_window_and_lower_zoom():
    sizes = [propose_window((600, 300, 60, 150), s, FRAME) for s in (0.0, 5.0, 20.0, 60.0)]
    heights = [w.h_px for w in sizes]
    zooms = [w.zoom for w in sizes]
    assert heights == sorted(heights) and len(set(heights)) == 4
    assert zooms == sorted(zooms, reverse=True)


def test_tiny_box_is_enlarged_to_the_output_size_never_upsampled():
    window = propose_window((640.5, 360.2, 3, 4), 0.0, FRAME)
    assert (window.w_px, window.h_px) == (128, 128)
    assert window.zoom == 1.0
    cx, cy = window.centre_xy
    assert abs(cx - 642) <= 1 and abs(cy - 362.2) <= 1


def test_zoom_never_exceeds_one_even_for_a_frame_smaller_than_the_output():
    window = propose_window((10, 10, 20, 30), 1.0, (64, 48))
    assert window.xywh == (0, 0, 64, 48)
    assert window.zoom == 1.0
    crop = crop_window(np.full((48, 64, 3), 200, np.uint8), window)
    assert crop.shape == (128, 128, 3)
    # pasted at native size in the middle, padded around it
    assert (crop[40:88, 32:96] == 200).all()
    assert crop[:40].sum() == 0 and crop[:, :32].sum() == 0


@pytest.mark.parametrize(
    "bbox",
    [(-30, -40, 80, 160), (1250, 690, 60, 80), (0, 300, 40, 100), (1240, 0, 40, 100)],
)
def test_box_at_the_border_is_shifted_inside_keeping_its_size(bbox):
    inner = propose_window((600, 300, bbox[2], bbox[3]), 4.0, FRAME)
    window = propose_window(bbox, 4.0, FRAME)
    assert _inside(window)
    assert (window.w_px, window.h_px) == (inner.w_px, inner.h_px)
    assert window.zoom == inner.zoom
    # the visible part of the person is inside the window
    vx0, vy0 = max(bbox[0], 0), max(bbox[1], 0)
    vx1, vy1 = min(bbox[0] + bbox[2], FRAME[0]), min(bbox[1] + bbox[3], FRAME[1])
    assert window.x_px <= vx0 and window.y_px <= vy0
    assert window.x_px + window.w_px >= vx1 and window.y_px + window.h_px >= vy1


def test_huge_std_gives_the_whole_frame():
    window = propose_window((600, 300, 50, 120), 1e9, FRAME)
    assert window.xywh == (0, 0, 1280, 720)
    assert window.zoom == pytest.approx(128 / 1280)


def test_non_square_output_size():
    window = propose_window((600, 300, 10, 10), 0.0, FRAME, out_size_wh=(64, 128))
    assert (window.w_px, window.h_px) == (64, 128)
    assert window.zoom == 1.0


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"bbox_xywh_px": (1, 2, 3)}, TypeError, "bbox_xywh_px"),
        ({"bbox_xywh_px": (1, 2, -3, 4)}, ValueError, r"bbox_xywh_px\[2\]"),
        ({"bbox_xywh_px": (float("nan"), 2, 3, 4)}, ValueError, r"bbox_xywh_px\[0\]"),
        ({"position_std_px": -1.0}, ValueError, "position_std_px"),
        ({"position_std_px": float("inf")}, ValueError, "position_std_px"),
        ({"position_std_px": "3"}, TypeError, "position_std_px"),
        ({"frame_size_wh": (0, 720)}, ValueError, "frame_size_wh"),
        ({"frame_size_wh": (1280.0, 720)}, ValueError, "frame_size_wh"),
        ({"out_size_wh": (128,)}, TypeError, "out_size_wh"),
        ({"margin": -0.1}, ValueError, "margin"),
        ({"std_gain": True}, TypeError, "std_gain"),
    ],
)
def test_bad_arguments_are_named(kwargs, error, match):
    args = {
        "bbox_xywh_px": (10, 10, 20, 40),
        "position_std_px": 1.0,
        "frame_size_wh": FRAME,
        **kwargs,
    }
    with pytest.raises(error, match=match):
        propose_window(**args)


def test_crop_keeps_aspect_with_padding_and_content():
    frame = np.zeros((720, 1280, 3), np.uint8)
    frame[100:500, 600:800] = (10, 20, 30)  # a 200 x 400 "person"
    window = Window(600, 100, 200, 400, zoom=128 / 400)
    crop = crop_window(frame, window)
    assert crop.shape == (128, 128, 3) and crop.dtype == np.uint8
    # 200 x 400 scaled by 0.32 is 64 x 128, centred: 32 px of padding left and right
    assert (crop[:, 32:96] == (10, 20, 30)).all()
    assert crop[:, :32].sum() == 0 and crop[:, 96:].sum() == 0


def test_crop_of_a_proposed_window_contains_the_person_at_the_centre():
    frame = np.zeros((720, 1280, 3), np.uint8)
    frame[300:420, 900:940] = 255
    window = propose_window((900, 300, 40, 120), 3.0, FRAME)
    crop = crop_window(frame, window)
    assert crop[64, 64].tolist() == [255, 255, 255]
    assert crop.shape == (128, 128, 3)


def test_crop_of_greyscale_frames_and_other_output_sizes():
    frame = np.arange(720 * 1280, dtype=np.uint32).reshape(720, 1280).astype(np.uint8)
    window = propose_window((100, 100, 300, 300), 0.0, FRAME, out_size_wh=(96, 64))
    crop = crop_window(frame, window, out_size_wh=(96, 64))
    assert crop.shape == (64, 96)


def test_crop_returns_a_fresh_array_not_a_view():
    frame = np.full((300, 300, 3), 7, np.uint8)
    crop = crop_window(frame, Window(0, 0, 128, 128, 1.0))
    crop[:] = 0
    assert (frame == 7).all()


@pytest.mark.parametrize(
    "window",
    [Window(-1, 0, 128, 128, 1.0), Window(1200, 0, 128, 128, 1.0), Window(0, 0, 0, 10, 1.0)],
)
def test_crop_rejects_windows_outside_the_frame(window):
    with pytest.raises(ValueError, match="not inside the 1280x720 frame"):
        crop_window(np.zeros((720, 1280, 3), np.uint8), window)


def test_crop_rejects_non_arrays_and_non_windows():
    with pytest.raises(TypeError, match="frame_bgr"):
        crop_window([[0]], Window(0, 0, 1, 1, 1.0))
    with pytest.raises(TypeError, match="window must be a Window"):
        crop_window(np.zeros((10, 10, 3), np.uint8), (0, 0, 1, 1))
