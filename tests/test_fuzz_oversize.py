"""Fuzzing the readers of inputs that could be sized to exhaust memory: MCAP recordings,
YAML settings files and model ``.npz`` files (`make fuzz` runs 10,000 inputs each).

Each input is read or refused with the reader's documented error, never a traceback, and
within a memory bound checked with tracemalloc: a mutated real recording (flipped bits,
lengths overwritten with huge values, cuts, inserted bytes), a zstd chunk whose header
claims any size at all, YAML built from anchors, aliases and brackets, and ``.npy``
headers declaring any shape."""

from __future__ import annotations

import io
import struct
import tracemalloc
import zipfile

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from mcap.records import Message
from test_fuzz_codec import fuzz_settings
from test_recording import _write
from test_recording_damage import bomb

from stare.services.mcap_io.reader import scan
from stare.services.mcap_io.walk import Limits, WalkState, walk
from stare.services.runtime import safe_yaml
from stare.vision.model_files import MAX_ARRAY_BYTES, ModelFileError, check_npz

MIB = 1 << 20
WRITTEN = 30


def _peak(fn, *args):
    tracemalloc.start()
    try:
        return fn(*args), tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("oversize")


@pytest.fixture(scope="module")
def recording(work) -> bytes:
    path = work / "seed.mcap"
    _write(path, WRITTEN, flush_every=10)
    return path.read_bytes()


def _mutate(data: bytes, edits) -> bytes:
    out = bytearray(data)
    for op, pos, value in edits:
        pos %= len(out) + 1
        if op == 0:  # flip one bit
            if pos < len(out):
                out[pos] ^= 1 << (value % 8)
        elif op == 1:  # a length field: 8 bytes of a huge or odd number
            out[pos:pos + 8] = struct.pack("<Q", value)
        elif op == 2:  # cut the file
            del out[pos:]
        else:  # insert bytes
            out[pos:pos] = struct.pack("<Q", value)[: 1 + value % 8]
    return bytes(out)


LENGTHS = st.sampled_from([0, 1, 9, 2**31, 2**32 - 1, 2**40, 2**63, 2**64 - 1]) | st.integers(
    0, 2**64 - 1)
EDITS = st.lists(st.tuples(st.integers(0, 3), st.integers(0, 1 << 16), LENGTHS),
                 min_size=1, max_size=6)


@fuzz_settings()
@given(edits=EDITS)
def test_fuzzed_recordings_are_scanned_within_limits(recording, work, edits):
    path = work / "fuzzed.mcap"
    path.write_bytes(_mutate(recording, edits))
    rec, peak = _peak(scan, path)
    assert rec.messages <= WRITTEN + 10  # an inserted copy at most, never invented
    assert peak < 16 * MIB
    if not rec.whole:
        assert rec.damage_lines()


@pytest.fixture(scope="module")
def chunk_bomb(work) -> tuple[bytes, int]:
    """A file of one zstd chunk of 2 MiB zeros (the limit below is 1 MiB) and the offset
    of the size its header claims."""
    path = work / "bomb.mcap"
    offset = bomb(path, 2 * MIB)
    return path.read_bytes(), offset + 9 + 16


@fuzz_settings()
@given(claims=LENGTHS)
def test_fuzzed_chunk_sizes_never_expand_past_the_limit(chunk_bomb, work, claims):
    data, at = chunk_bomb
    path = work / "claims.mcap"
    path.write_bytes(data[:at] + struct.pack("<Q", claims) + data[at + 8:])
    state = WalkState(limits=Limits(4 * MIB, MIB))
    records, peak = _peak(lambda: list(walk(path, state)))
    assert peak < 3 * MIB  # the 2 MiB message is never built, whatever the header says
    assert state.damage and state.footer
    assert not any(isinstance(r, Message) for r in records)


YAML_TOKENS = ["&a", "&b", "&c", "*a", "*b", "*c", "[", "]", "{", "}", ", ", ": ", "- ",
               "\n", "  ", "x", "1", "[*a, *a, *a, *a]", "&a [x, x, x, x]", "? ", "!!str",
               "<<: *a", "'", '"']


@fuzz_settings()
@given(text=st.lists(st.sampled_from(YAML_TOKENS), max_size=60).map("".join)
       | st.text(max_size=300))
def test_fuzzed_yaml_loads_or_is_refused_within_limits(text):
    def load():
        try:
            safe_yaml.load(text, "fuzzed.yaml")
        except safe_yaml.YamlLimitError as exc:
            assert str(exc).startswith("fuzzed.yaml: ")

    _, peak = _peak(load)
    assert peak < 32 * MIB


SHAPES = st.lists(st.integers(0, 2**40), max_size=4).map(tuple)
DTYPES = st.sampled_from(["<f8", "<f4", "<i8", "|u1", "<c16", "|O", "|V1000000"])


@fuzz_settings()
@given(shapes=st.lists(st.tuples(SHAPES, DTYPES), min_size=1, max_size=4))
def test_fuzzed_npz_headers_are_sized_before_loading(work, shapes):
    path = work / "fuzzed.npz"
    with zipfile.ZipFile(path, "w") as archive:
        for i, (shape, descr) in enumerate(shapes):
            header = io.BytesIO()
            np.lib.format.write_array_header_1_0(
                header, {"descr": descr, "fortran_order": False, "shape": shape})
            archive.writestr(f"a{i}.npy", header.getvalue())
    total = sum(int(np.prod(s, dtype=object)) * np.dtype(d).itemsize for s, d in shapes)
    objects = any(np.dtype(d).hasobject for _, d in shapes)
    try:
        _, peak = _peak(check_npz, path)
    except ModelFileError as exc:
        assert str(exc).startswith(str(path))
        assert objects or total > MAX_ARRAY_BYTES
    else:
        assert not objects and total <= MAX_ARRAY_BYTES and peak < MIB
