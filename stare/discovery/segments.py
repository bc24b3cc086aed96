"""Reading unlabelled segment vectors grouped into demonstrations.

Two formats, one segment per row, in the order performed within each demonstration:

* CSV: a header, a ``sequence`` column naming each row's demonstration (any text),
  every other column a number of the segment's vector; an optional ``truth`` column
  (the segment's true symbol) is not used for discovery, only to score it. Rows of a
  demonstration need not be contiguous; demonstrations keep the order of their first
  row.
* ``.npz`` (read with ``allow_pickle=False``): ``vectors`` (n x d numbers), ``sequence``
  (n demonstration ids, numbers or text) and optionally ``truth`` (n texts).

Errors name the file, and the line or key, and what to change.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True, eq=False)
class Segments:
    """Per demonstration (``names[i]``), its segment vectors ``vectors[i]`` (n_i x d) and,
    when the file gave them, their true symbols ``truth[i]``."""

    names: list[str]
    vectors: list[np.ndarray]
    truth: list[tuple[str, ...]] | None
    columns: tuple[str, ...]


def _grouped(where: str, ids: list[str], rows: np.ndarray, truth: list[str] | None,
             columns: tuple[str, ...]) -> Segments:
    order: dict[str, list[int]] = {}
    for i, name in enumerate(ids):
        order.setdefault(name, []).append(i)
    if not order:
        raise ValueError(f"{where}: no segments")
    names = list(order)
    return Segments(names, [rows[order[n]] for n in names],
                    None if truth is None else [tuple(truth[i] for i in order[n])
                                                for n in names], columns)


def read_csv(path: str | os.PathLike) -> Segments:
    where = str(path)
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if not header:
            raise ValueError(f"{where}: empty file: give a header with a 'sequence' column")
        header = [h.strip() for h in header]
        if "sequence" not in header:
            raise ValueError(f"{where}:1: no 'sequence' column in the header: add one naming "
                             "each row's demonstration")
        seq = header.index("sequence")
        has_truth = "truth" in header
        tcol = header.index("truth") if has_truth else -1
        feature = [i for i, h in enumerate(header) if i not in (seq, tcol)]
        if not feature:
            raise ValueError(f"{where}:1: no feature columns besides 'sequence'")
        ids, rows, truth = [], [], []
        for line, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise ValueError(f"{where}:{line}: {len(row)} fields, the header has "
                                 f"{len(header)}")
            try:
                values = [float(row[i]) for i in feature]
            except ValueError:
                bad = next(header[i] for i in feature if not _is_number(row[i]))
                raise ValueError(f"{where}:{line}: column {bad!r} is not a number") from None
            if not np.isfinite(values).all():
                raise ValueError(f"{where}:{line}: a NaN or infinite value")
            ids.append(row[seq].strip())
            rows.append(values)
            if has_truth:
                truth.append(row[tcol].strip())
    if not rows:
        raise ValueError(f"{where}: no segment rows after the header")
    return _grouped(where, ids, np.array(rows), truth if has_truth else None,
                    tuple(header[i] for i in feature))


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_npz(path: str | os.PathLike) -> Segments:
    where = str(path)
    try:
        data = np.load(path, allow_pickle=False)
    except ValueError as error:
        raise ValueError(f"{where}: not a readable .npz without pickle ({error})") from None
    with data:
        for key in ("vectors", "sequence"):
            if key not in data:
                raise ValueError(f"{where}: key {key!r} is missing (keys: "
                                 f"{', '.join(data.files) or 'none'})")
        vectors = data["vectors"]
        sequence = data["sequence"]
        truth = data["truth"] if "truth" in data else None
    if vectors.ndim != 2 or not np.issubdtype(vectors.dtype, np.number):
        raise ValueError(f"{where}: key 'vectors' must be an n x d array of numbers, got "
                         f"shape {vectors.shape} of {vectors.dtype}")
    if not np.isfinite(vectors).all():
        raise ValueError(f"{where}: key 'vectors' holds a NaN or infinite value")
    n = len(vectors)
    for key, arr in (("sequence", sequence), ("truth", truth)):
        if arr is not None and arr.shape != (n,):
            raise ValueError(f"{where}: key {key!r} must hold one value per row of "
                             f"'vectors' ({n}), got shape {arr.shape}")
    return _grouped(where, [str(s) for s in sequence.tolist()], vectors.astype(float),
                    None if truth is None else [str(t) for t in truth.tolist()],
                    tuple(f"x{i}" for i in range(vectors.shape[1])))


def read_segments(path: str | os.PathLike) -> Segments:
    """Segments from a ``.csv`` or ``.npz`` file (by its suffix)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".csv":
        return read_csv(path)
    if suffix == ".npz":
        return read_npz(path)
    raise ValueError(f"{path}: give a .csv or .npz file of segment vectors")


def write_npz(path: str | os.PathLike, segments: Segments) -> None:
    """Write segments in the ``.npz`` format above."""
    ids = np.array([n for n, v in zip(segments.names, segments.vectors, strict=True)
                    for _ in range(len(v))])
    arrays = {"vectors": np.concatenate(segments.vectors), "sequence": ids}
    if segments.truth is not None:
        arrays["truth"] = np.array([t for ts in segments.truth for t in ts])
    np.savez(path, **arrays)
