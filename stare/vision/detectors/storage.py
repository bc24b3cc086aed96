"""Model directories: plain JSON and arrays, nothing that can run code on load.

A model is a directory::

    models/NAME/model.json     format, version, detector kind, terminals, classes,
                               floor, feature settings, detector settings, the list
                               of arrays (shape and dtype), training summary
    models/NAME/arrays.npz     the arrays (numpy .npz, read with allow_pickle=False)
    models/NAME/confusion.csv  C[r, q] = P(report r | true q) on held-out clips, in
                               the CSV dialect of `stare parse --confusion`
                               (`stare.parsing.observations.read_confusion`)

Version 2 added the signed mean flow to the crop descriptors and the step vector
(`stare.vision.features.FeatureConfig` ``motion_cells``, ``segments``); a version-1 model
(bag of words only) still loads, with those settings off, and gives what it gave.

`load_detector` refuses, with a `ModelError` naming the file: a missing file, a
``format`` other than `FORMAT`, a ``version`` not in `READABLE`, terminals
other than the expected ones (the parser's alphabet, `stare.virat.TERMINALS` by
default), an unknown detector kind, missing or misshapen arrays, and object
arrays (which only pickle could read).
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from stare.vision.detectors.base import ActionDetector, ModelError
from stare.vision.features import FeatureConfig
from stare.vision.model_files import ModelFileError, check_npz, read_json

__all__ = ["FORMAT", "MODEL_FILE", "ARRAYS_FILE", "CONFUSION_FILE", "READABLE", "VERSION",
           "load_detector", "read_model_json", "save_detector"]

FORMAT = "stare-action-detector"
VERSION = 2
#: Versions `load_detector` reads, with the feature settings a version lacks (their
#: values in that version).
READABLE = {1: {"motion_cells": 0, "segments": 1}, 2: {}}
MODEL_FILE = "model.json"
ARRAYS_FILE = "arrays.npz"
CONFUSION_FILE = "confusion.csv"


def _kinds() -> dict[str, type[ActionDetector]]:
    from stare.vision.detectors.hmm import HmmDetector
    from stare.vision.detectors.svm import SvmDetector

    return {SvmDetector.kind: SvmDetector, HmmDetector.kind: HmmDetector}


def save_detector(detector: ActionDetector, directory: str | os.PathLike, *,
                  confusion: np.ndarray | None = None,
                  training: Mapping[str, Any] | None = None) -> Path:
    """Write ``detector`` (and its held-out ``confusion`` matrix, C[r, q]) to ``directory``
    (created if needed; existing model files are replaced). Returns the directory."""
    from stare.vision.detectors.evaluation import format_confusion

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    settings, arrays = detector.parameters()
    arrays = {name: np.ascontiguousarray(a) for name, a in arrays.items()}
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "detector": detector.kind,
        "terminals": list(detector.terminals),
        "classes": [detector.terminals[i] for i in detector.classes],
        "floor": detector.floor,
        "features": detector.features.to_json(),
        "settings": settings,
        "arrays": {n: {"shape": list(a.shape), "dtype": a.dtype.str} for n, a in arrays.items()},
        "training": dict(training or {}),
    }
    np.savez_compressed(out / ARRAYS_FILE, **arrays)
    if confusion is not None:
        (out / CONFUSION_FILE).write_text(format_confusion(confusion, detector.terminals),
                                          encoding="utf-8")
    (out / MODEL_FILE).write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")
    return out


def read_model_json(directory: str | os.PathLike) -> dict[str, Any]:
    """``model.json`` of a model directory, checked for format and version."""
    path = Path(directory) / MODEL_FILE
    if not path.is_file():
        hint = " (a model is a directory holding model.json and arrays.npz)"
        raise ModelError(f"{path}: model file not found{hint}; train one with "
                         "`stare train-detector`")
    try:
        meta = read_json(path)
    except (OSError, ValueError) as exc:  # bad JSON or UTF-8, nested too deeply
        raise ModelError(f"{path}: not a readable JSON model file: {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ModelError(f"{path}: not a {FORMAT} model (format "
                         f"{meta.get('format') if isinstance(meta, dict) else None!r})")
    version = meta.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version not in READABLE:
        readable = " and ".join(map(str, READABLE))
        raise ModelError(f"{path}: model format version {version!r}, but this "
                         f"stare reads versions {readable}: retrain it with "
                         "`stare train-detector`")
    return meta


def load_detector(directory: str | os.PathLike,
                  terminals: Sequence[str] | None = None) -> ActionDetector:
    """The detector stored in ``directory``; ``terminals`` (default
    `stare.virat.TERMINALS`) must equal the model's, in order."""
    from stare.virat import TERMINALS

    meta = read_model_json(directory)
    path = Path(directory) / MODEL_FILE
    expected = tuple(TERMINALS if terminals is None else terminals)
    stored = tuple(meta.get("terminals") or ())
    if stored != expected:
        raise ModelError(f"{path}: the model's terminals are {list(stored)} but the parser's "
                         f"are {list(expected)}: retrain it for these terminals")
    kinds = _kinds()
    kind = meta.get("detector")
    if kind not in kinds:
        raise ModelError(f"{path}: unknown detector {kind!r} (known: {', '.join(kinds)})")
    try:
        stored_features = meta.get("features")
        if isinstance(stored_features, Mapping):
            stored_features = {**READABLE[meta["version"]], **stored_features}
        features = FeatureConfig.from_json(stored_features, f"{path}: features")
        classes = [stored.index(c) for c in meta["classes"]]
        listed = dict(meta["arrays"])
        floor = float(meta["floor"])
        settings = dict(meta["settings"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"{path}: bad model description: {exc}") from None
    arrays = _read_arrays(Path(directory) / ARRAYS_FILE, listed)
    try:
        return kinds[kind].from_parameters(stored, features, classes, floor, settings, arrays)
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"{path}: the stored {kind} model is inconsistent: {exc}") from None


def _read_arrays(path: Path, listed: Mapping[str, Any]) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise ModelError(f"{path}: arrays file not found (it belongs next to model.json)")
    try:
        check_npz(path)  # sizes from the headers: nothing is loaded past the limit
    except ModelFileError as exc:
        raise ModelError(str(exc)) from None
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        # allow_pickle=False makes object arrays a ValueError here: never unpickled.
        raise ModelError(f"{path}: unreadable arrays file: {exc}") from None
    for name, spec in listed.items():
        if name not in arrays:
            raise ModelError(f"{path}: array {name!r} listed in model.json is missing")
        shape = tuple(spec.get("shape", ())) if isinstance(spec, dict) else None
        if arrays[name].shape != shape:
            raise ModelError(f"{path}: array {name!r} has shape {arrays[name].shape}, "
                             f"model.json says {shape}")
    extra = sorted(set(arrays) - set(listed))
    if extra:
        raise ModelError(f"{path}: array {extra[0]!r} is not listed in model.json")
    return arrays
