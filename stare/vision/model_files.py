"""Model files read within limits: ``arrays.npz`` sized from its headers, JSON bounded.

An ``.npz`` is a zip of ``.npy`` files; `np.load` allocates whatever shape a member's
header declares and zip members decompress to whatever they claim, so a 2 MB file can
ask for gigabytes before any check of ours sees the arrays. `check_npz` reads only the
zip directory and each member's ``.npy`` header (a few hundred bytes) and refuses a file
whose arrays would take more than `MAX_ARRAY_BYTES` in all, or that holds object arrays
or too many members, before anything is loaded. The shipped models take under 1 MB.

`read_json` turns the RecursionError of a deeply nested document (``[[[[...``, 100,000
deep) into the same ValueError as any other unreadable file.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

MAX_ARRAY_BYTES = 64 * 1024 * 1024  # every array of one model file, loaded
MAX_MEMBERS = 256


class ModelFileError(ValueError):
    """A model file refused before loading: the message names the file and the limit."""


def check_npz(path: str | Path) -> None:
    """Raise `ModelFileError` unless every array in ``path`` is a plain (non-object)
    array and all of them together take at most `MAX_ARRAY_BYTES` once loaded."""
    path = Path(path)
    total = 0
    try:
        with zipfile.ZipFile(path) as archive:
            members = archive.infolist()
            if len(members) > MAX_MEMBERS:
                raise ModelFileError(f"{path}: {len(members)} arrays, more than the limit "
                                     f"of {MAX_MEMBERS}: not a model this stare wrote")
            for info in members:
                total += _member_bytes(path, archive, info)
                if total > MAX_ARRAY_BYTES:
                    raise ModelFileError(
                        f"{path}: its arrays would take more than {MAX_ARRAY_BYTES} bytes "
                        f"in memory (the limit; {info.filename!r} passes it): a damaged or "
                        "hostile file, not a model this stare wrote; retrain it")
    except ModelFileError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ModelFileError(f"{path}: unreadable arrays file: {exc}") from None


def _member_bytes(path: Path, archive: zipfile.ZipFile, info: zipfile.ZipInfo) -> int:
    """What member ``info`` takes once loaded, from its zip entry and .npy header."""
    if info.file_size > MAX_ARRAY_BYTES + 4096:  # the header is at most a few KB
        raise ModelFileError(f"{path}: {info.filename!r} expands to {info.file_size} bytes, "
                             f"more than the limit of {MAX_ARRAY_BYTES}")
    with archive.open(info) as member:
        version = np.lib.format.read_magic(member)
        if version == (1, 0):
            shape, _fortran, dtype = np.lib.format.read_array_header_1_0(member)
        else:
            shape, _fortran, dtype = np.lib.format.read_array_header_2_0(member)
    if dtype.hasobject:
        raise ModelFileError(f"{path}: {info.filename!r} holds Python objects (never "
                             "unpickled): not a model this stare wrote")
    return int(np.prod(shape, dtype=object)) * dtype.itemsize


def read_json(path: str | Path) -> Any:
    """The JSON document in ``path``; ValueError (or OSError) naming it if unreadable."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    try:
        return json.loads(text)
    except RecursionError:
        raise ValueError(f"nested too deeply for a model file ({path})") from None
