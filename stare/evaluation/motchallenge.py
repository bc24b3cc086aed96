"""MOTChallenge sequences: ``seqinfo.ini``, ``gt/gt.txt`` (or any result file) and frames.

A sequence directory holds ``seqinfo.ini`` (``[Sequence]``: name, frameRate, seqLength,
imWidth, imHeight, imDir, imExt), ``gt/gt.txt`` and the frames, as ``imDir/000001.jpg``
... or, as in ``../shared/data/mot15``, one video ``NAME.mp4`` next to ``seqinfo.ini``.

Box files have one line per box: ``frame, id, left, top, width, height, conf, x, y, z``
(frames from 1; MOT16/17 ground truth has ``class, visibility`` in place of ``x, y, z``).
Reading never fails on content, as the VIRAT reader (`stare.virat`): a malformed line
(too few fields, a non-number, a frame below 1, a negative size, an id repeated within a
frame) becomes an `AnnotationIssue` naming the file and line, is skipped, and the rest is
read. Ground-truth lines with ``conf`` 0 are the benchmark's "ignore" marks (MOT16+) and
are not boxes to find; they are left out without an issue.

In memory frames are counted from 0, as the video decoder counts them: line frame ``f``
is frame index ``f - 1``. `write_boxes` writes ``frame,id,left,top,width,height,conf,
-1,-1,-1`` (frame index + 1), the result format the benchmark's tools score.
"""

from __future__ import annotations

import configparser
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from stare.virat import AnnotationIssue

__all__ = ["MotBoxes", "MotSequence", "is_sequence", "load_sequence", "parse_boxes",
           "read_boxes", "write_boxes"]

_FIELDS = "frame, id, left, top, width, height[, conf, ...]"
_VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov")

Box = tuple[float, float, float, float]


@dataclass
class MotBoxes:
    """The boxes of one file, by frame index (from 0): ``frames[i]`` lists ``(id, box)``;
    ``issues``: the lines skipped."""

    frames: dict[int, list[tuple[int, Box]]] = field(default_factory=dict)
    issues: list[AnnotationIssue] = field(default_factory=list)

    @property
    def track_ids(self) -> list[int]:
        return sorted({i for boxes in self.frames.values() for i, _ in boxes})

    def boxes_at(self, frame_index: int) -> list[tuple[int, Box]]:
        """``(id, (left, top, width, height))`` of frame ``frame_index`` (from 0)."""
        return list(self.frames.get(frame_index, ()))


def _number(token: str, position: int) -> float:
    try:
        value = float(token)
    except ValueError:
        shown = token if len(token) <= 20 else token[:20] + "..."
        raise ValueError(f"field {position} is not a number: {shown!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"field {position} is not finite: {token!r}")
    return value


def _integer(token: str, position: int) -> int:
    value = _number(token, position)
    if value != int(value):
        raise ValueError(f"field {position} is not an integer: {token!r}")
    return int(value)


def parse_boxes(text: str, path: str = "<text>", *, ground_truth: bool = False) -> MotBoxes:
    """The boxes of a MOTChallenge box file's ``text`` (see the module docstring);
    ``ground_truth``: drop the ``conf`` 0 lines (ignore marks)."""
    out = MotBoxes()
    seen: set[tuple[int, int]] = set()
    text = text.removeprefix("\ufeff").replace("\r\n", "\n").replace("\r", "\n")
    for number, raw in enumerate(text.split("\n"), start=1):
        line = raw.strip()
        if not line:
            continue
        # the benchmark's files use commas; some tools write spaces or tabs
        fields = [f.strip() for f in line.replace("\t", ",").replace(" ", ",").split(",")]
        fields = [f for f in fields if f]
        try:
            if len(fields) < 6:
                raise ValueError(f"{len(fields)} fields, expected at least 6 ({_FIELDS})")
            frame, track_id = _integer(fields[0], 1), _integer(fields[1], 2)
            box = tuple(_number(f, p) for p, f in enumerate(fields[2:6], start=3))
            conf = _number(fields[6], 7) if len(fields) > 6 else 1.0
            if frame < 1:
                raise ValueError(f"frame {frame}: frames are counted from 1")
            if box[2] <= 0 or box[3] <= 0:
                raise ValueError(f"width and height must be positive, got {box[2]:g} x "
                                 f"{box[3]:g}")
            if (frame, track_id) in seen:
                raise ValueError(f"id {track_id} appears twice in frame {frame}")
        except ValueError as error:
            out.issues.append(AnnotationIssue(path, number, str(error)))
            continue
        if ground_truth and conf == 0:
            continue
        seen.add((frame, track_id))
        out.frames.setdefault(frame - 1, []).append((track_id, box))  # type: ignore[arg-type]
    return out


def read_boxes(path: str | Path, *, ground_truth: bool = False) -> MotBoxes:
    """`parse_boxes` of a file (FileNotFoundError naming it if it is missing)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"MOTChallenge box file not found: {path}")
    return parse_boxes(path.read_text(encoding="utf-8", errors="replace"), str(path),
                       ground_truth=ground_truth)


def write_boxes(path: str | Path,
                frames: Iterable[tuple[int, Iterable[tuple[int, Box]]]],
                conf: float = 1.0) -> int:
    """Write ``(frame index from 0, [(id, box), ...])`` pairs as a MOTChallenge result file;
    the number of lines written. Objects with ``track_id`` and ``bbox_xywh_px``
    (`stare.vision.tracking.TrackState`) stand for ``(id, box)`` too."""
    lines = []
    for frame_index, boxes in frames:
        for item in boxes:
            if hasattr(item, "track_id"):
                track_id, box = item.track_id, item.bbox_xywh_px
            else:
                track_id, box = item
            x, y, w, h = (float(v) for v in box)
            lines.append(f"{int(frame_index) + 1},{int(track_id)},{x:.2f},{y:.2f},{w:.2f},"
                         f"{h:.2f},{conf:g},-1,-1,-1\n")
    Path(path).write_text("".join(lines), encoding="utf-8")
    return len(lines)


@dataclass(frozen=True)
class MotSequence:
    """One MOTChallenge sequence: its settings, ground truth and where its frames are
    (``frames``: a video file, or an OpenCV image-sequence pattern ``img1/%06d.jpg``
    that ``cv2.VideoCapture`` reads like a video)."""

    directory: Path
    name: str
    frame_rate: float
    length: int
    width: int
    height: int
    frames: str
    truth: MotBoxes


def is_sequence(path: str | Path) -> bool:
    return (Path(path) / "seqinfo.ini").is_file()


def _seqinfo(path: Path) -> configparser.SectionProxy:
    parser = configparser.ConfigParser(interpolation=None)
    try:
        parser.read_string(path.read_text(encoding="utf-8"), source=str(path))
    except configparser.Error as error:
        raise ValueError(f"{path}: not a valid seqinfo.ini: {error}") from None
    if "Sequence" not in parser:
        raise ValueError(f"{path}: no [Sequence] section")
    return parser["Sequence"]


def load_sequence(directory: str | Path) -> MotSequence:
    """The sequence in ``directory`` (ValueError / FileNotFoundError naming the file)."""
    directory = Path(directory)
    info_path = directory / "seqinfo.ini"
    if not info_path.is_file():
        raise FileNotFoundError(f"{directory}: not a MOTChallenge sequence (no seqinfo.ini)")
    info = _seqinfo(info_path)
    try:
        name = info.get("name", directory.name)
        frame_rate = float(info.get("frameRate", "0"))
        length = int(info.get("seqLength", "0"))
        width, height = int(info.get("imWidth", "0")), int(info.get("imHeight", "0"))
    except ValueError as error:
        raise ValueError(f"{info_path}: {error}") from None
    frames = _frames(directory, name, info.get("imDir", "img1"), info.get("imExt", ".jpg"))
    truth = read_boxes(directory / "gt" / "gt.txt", ground_truth=True)
    return MotSequence(directory, name, frame_rate, length, width, height, frames, truth)


def _frames(directory: Path, name: str, im_dir: str, im_ext: str) -> str:
    for suffix in _VIDEO_SUFFIXES:
        if (video := directory / f"{name}{suffix}").is_file():
            return str(video)
    images = directory / im_dir
    if (images / f"{1:06d}{im_ext}").is_file():
        return str(images / f"%06d{im_ext}")
    raise FileNotFoundError(f"{directory}: no frames: expected {name}.mp4 (or "
                            f"{', '.join(_VIDEO_SUFFIXES[1:])}) or {im_dir}/000001{im_ext}")
