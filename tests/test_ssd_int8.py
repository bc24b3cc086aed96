"""The SSDLite network in INT8 (stare.vision.tracking.ssd.int8, ``SsdConfig.model``,
``stare quantize-detector``): quantised on a few real frames it still finds the people
the float network finds; saved models that are not this network are refused by name."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stare.cli.main import main
from stare.vision.tracking.ssd import SsdConfig

SEQUENCE = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mot15" \
    / "TUD-Stadtmitte"


def _frames(count: int, step: int) -> list[np.ndarray]:
    import cv2

    cap = cv2.VideoCapture(str(SEQUENCE / "TUD-Stadtmitte.mp4"))
    out = []
    index = 0
    while len(out) < count:
        ok, frame = cap.read()
        assert ok
        if index % step == 0:
            out.append(frame)
        index += 1
    return out


def test_quantised_on_a_few_frames_it_finds_the_float_networks_people(tmp_path):
    if not (SEQUENCE / "seqinfo.ini").is_file():
        pytest.skip(f"real footage absent: {SEQUENCE.resolve()} (../shared/data/mot15)")
    import openvino as ov

    from stare.vision.tracking.assignment import iou_matrix
    from stare.vision.tracking.ssd import SsdPeople
    from stare.vision.tracking.ssd.int8 import calibration_tiles, quantize

    frames = _frames(2, 60)  # frames 0 and 60: calibration
    tiles = calibration_tiles(frames)
    assert len(tiles) == 4 and tiles[0].shape[:2] == (480, 341)
    path = tmp_path / "int8.xml"
    ov.save_model(quantize(tiles), str(path))
    assert path.with_suffix(".bin").stat().st_size < 6_000_000  # 8-bit weights: < half
    test = _frames(8, 20)[-1]  # frame 140: not calibrated on
    full = SsdPeople(SsdConfig(threads=1)).find(test, None)
    int8 = SsdPeople(SsdConfig(threads=1, model=str(path))).find(test, None)
    assert len(full) >= 3
    # most of the float network's people, at their place
    assert (iou_matrix(full, int8).max(axis=1) >= 0.7).mean() >= 0.7
    assert len(int8) <= len(full) + 1


def test_a_model_that_is_not_this_network_is_refused(tmp_path):
    import openvino as ov
    import openvino.opset13 as ops

    from stare.vision.tracking.ssd import SsdPeople

    with pytest.raises(FileNotFoundError, match="quantize-detector"):
        SsdPeople(SsdConfig(model=str(tmp_path / "absent.xml")))
    junk = tmp_path / "junk.xml"
    junk.write_text("<net>not a model</net>")
    with pytest.raises(ValueError, match="junk.xml: not an OpenVINO model"):
        SsdPeople(SsdConfig(model=str(junk)))
    x = ops.parameter([1, 4], np.float32, name="x")
    other = tmp_path / "other.xml"
    ov.save_model(ov.Model([ops.relu(x)], [x]), str(other))
    with pytest.raises(ValueError, match="other.xml: not a model of the SSDLite"):
        SsdPeople(SsdConfig(model=str(other)))
    with pytest.raises(ValueError, match="needs backend 'openvino'"):
        SsdConfig(model=str(other), backend="opencv")


def test_the_command_refuses_bad_input_with_one_line(tmp_path, capsys):
    assert main(["quantize-detector", str(tmp_path / "none.mp4"),
                 "--out", str(tmp_path / "m.xml")]) == 2
    assert "no video for clip" in capsys.readouterr().err
    assert main(["quantize-detector", "x.mp4", "--out", str(tmp_path / "m.bin")]) == 2
    assert "ends in .xml" in capsys.readouterr().err
    assert main(["quantize-detector", "x.mp4", "--out", str(tmp_path / "m.xml"),
                 "--tiles", "2by1"]) == 2
    assert "COLUMNSxROWS" in capsys.readouterr().err


def test_nncf_sends_no_usage_statistics():
    """Outside pytest (where NNCF turns them off itself) its import would start Google
    Analytics telemetry; the library's import turns it off first."""
    code = ("from stare.vision.tracking.ssd.int8 import import_nncf; import_nncf(); "
            "from nncf.telemetry import wrapper; "
            "print(isinstance(wrapper.telemetry, wrapper.NNCFTelemetry))")
    env = {k: v for k, v in os.environ.items() if k not in ("NNCF_CI", "NNCF_DEV")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, timeout=300, check=True).stdout
    assert out.split()[-1] == "False", out  # NNCF's stub, not its Google Analytics client
