"""Hostile and damaged MCAP files: size limits, resynchronisation, header damage.

The bombs are built small on the fly: a zstd stream of zeros fed in 1 MiB pieces, so the
test never holds the expanded data either; memory is measured with tracemalloc (every
bytes object the reader could build goes through Python's allocator)."""

from __future__ import annotations

import struct
import tracemalloc
import zlib

import pytest
import zstandard
from test_recording import _chunk_ends, _write

from stare.cli.main import main
from stare.schemas import codec, keys
from stare.services.mcap_io.reader import info, iter_messages, read_tracks, scan
from stare.services.mcap_io.walk import DEFAULT_MAX_BYTES, LIMIT_VARIABLE, MAGIC

MIB = 1 << 20


def _record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


def _string(text: str) -> bytes:
    return struct.pack("<I", len(text)) + text.encode()


def bomb(path, expands_to: int, claims: int | None = None) -> int:
    """An MCAP file of one zstd chunk holding one message of ``expands_to`` zero bytes;
    its header claims ``claims`` bytes (default: the truth). Returns the chunk's offset."""
    message_head = struct.pack("<BQHIQQ", 5, 22 + expands_to, 1, 0, 1, 1)
    size = len(message_head) + expands_to
    compressor = zstandard.ZstdCompressor(level=1).compressobj()
    parts, crc, zeros = [compressor.compress(message_head)], zlib.crc32(message_head), bytes(MIB)
    for _ in range(expands_to // MIB):
        parts.append(compressor.compress(zeros))
        crc = zlib.crc32(zeros, crc)
    parts.append(compressor.flush())
    data = b"".join(parts)
    chunk = (struct.pack("<QQQI", 1, 1, size if claims is None else claims, crc)
             + _string("zstd") + struct.pack("<Q", len(data)) + data)
    head = MAGIC + _record(1, _string("stare") + _string("test"))
    tail = _record(15, struct.pack("<I", 0))
    tail += _record(2, struct.pack("<QQI", 0, 0, 0)) + MAGIC
    path.write_bytes(head + _record(6, chunk) + tail)
    return len(head)


def _peak(fn, *args):
    tracemalloc.start()
    try:
        result = fn(*args)
        return result, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_a_chunk_expanding_past_the_limit_is_refused_before_decompressing(tmp_path, capsys):
    path = tmp_path / "bomb.mcap"
    offset = bomb(path, DEFAULT_MAX_BYTES + MIB)
    assert path.stat().st_size < 64 * 1024  # about 25 KB on disk
    rec, peak = _peak(scan, path)
    assert peak < 8 * MIB
    assert rec.messages == 0 and not rec.whole and rec.footer
    reason = rec.damage[0].reason
    assert f"at byte {offset}" in reason and f"limit of {DEFAULT_MAX_BYTES} bytes" in reason
    assert LIMIT_VARIABLE in reason
    assert main(["recording", "check", str(path)]) == 1  # the header and footer were read
    out = capsys.readouterr().out
    assert "damaged:" in out and f"limit of {DEFAULT_MAX_BYTES}" in out
    assert main(["recording", "info", str(path)]) == 0
    assert "damaged:" in capsys.readouterr().out


def test_a_chunk_lying_about_its_size_is_read_no_further_than_it_claims(tmp_path):
    path = tmp_path / "liar.mcap"
    offset = bomb(path, 64 * MIB, claims=1000)
    rec, peak = _peak(scan, path)
    assert peak < 4 * MIB  # not 64 MiB: refused, or read to 1001 bytes and dropped
    assert rec.messages == 0
    # zstd refuses a frame whose window (512 KiB here) exceeds what 1000 bytes need
    assert rec.damage[0].reason == (f"chunk at byte {offset}: cannot decompress (zstd "
                                    "decompress error: Frame requires too much memory for "
                                    "decoding)")


def test_a_chunk_whose_stream_outgrows_its_claimed_size_is_cut_there(tmp_path):
    path = tmp_path / "liar.mcap"
    offset = bomb(path, 64 * MIB, claims=MIB)  # the window (512 KiB) fits 1 MiB
    rec, peak = _peak(scan, path)
    assert peak < 4 * MIB
    assert rec.damage[0].reason == (f"chunk at byte {offset}: decompresses to more than "
                                    f"{MIB + 1} bytes, its header says {MIB}")


def test_eval_recording_of_a_bomb_says_it_is_damaged(tmp_path):
    path = tmp_path / "bomb.mcap"
    bomb(path, DEFAULT_MAX_BYTES + MIB)
    from stare.evaluation.inputs import EvaluationError

    with pytest.raises(EvaluationError):  # no usable tracks: refused, not a crash
        read_tracks(path)


def test_the_limit_is_configurable_for_a_genuine_big_chunk(tmp_path, monkeypatch):
    path = tmp_path / "a.mcap"
    _write(path, 30, flush_every=10)
    assert scan(path).whole
    monkeypatch.setenv(LIMIT_VARIABLE, "100")  # smaller than every chunk
    rec = scan(path)
    assert rec.messages == 0 and "limit of 100 bytes" in rec.error
    monkeypatch.setenv(LIMIT_VARIABLE, "lots")
    assert main(["recording", "check", str(path)]) == 2


def test_losing_the_chunk_with_the_channel_records_keeps_the_later_messages(tmp_path):
    path = tmp_path / "c.mcap"
    written = _write(path, 30, flush_every=10)  # both channels are defined in chunk 1
    data = bytearray(path.read_bytes())
    data[_chunk_ends(path)[0] - 20] ^= 0x01  # one flipped bit in chunk 1
    path.write_bytes(bytes(data))
    got = [(topic, codec.decode_for_key(topic, m.data)) for topic, m in iter_messages(path)]
    assert got == written[10:]  # the summary's channel records name the rest
    rec = scan(path)
    assert rec.messages == 20 and len(rec.damage) == 1
    assert {c.topic for c in rec.channels} == {keys.beliefs_done("c"), keys.heartbeat("s", "i")}


def test_two_damaged_chunks_are_two_stretches(tmp_path, capsys):
    path = tmp_path / "c.mcap"
    _write(path, 50, flush_every=10)
    ends = _chunk_ends(path)
    data = bytearray(path.read_bytes())
    for chunk in (1, 3):
        data[ends[chunk] - 20] ^= 0x10
    path.write_bytes(bytes(data))
    rec = scan(path)
    assert rec.messages == 30 and [d.resumed for d in rec.damage] == [True, True]
    assert main(["recording", "check", str(path)]) == 1
    assert capsys.readouterr().out.count("skipped, resumed at the next good record") == 2


def test_info_does_not_call_a_file_with_a_corrupted_header_whole(tmp_path, capsys):
    path = tmp_path / "h.mcap"
    _write(path, 9)
    assert info(path).whole
    data = bytearray(path.read_bytes())
    data[len(MAGIC) + 9 + 4] ^= 0x20  # the first letter of the header's profile
    path.write_bytes(bytes(data))
    rec = info(path)
    assert not rec.whole and rec.messages == 9
    assert "CRC" in rec.error
    assert main(["recording", "info", str(path)]) == 0
    assert "damaged: bytes 0.." in capsys.readouterr().out


def test_info_of_a_file_without_its_leading_magic(tmp_path):
    path = tmp_path / "m.mcap"
    _write(path, 9)
    data = bytearray(path.read_bytes())
    data[1] ^= 0xFF
    path.write_bytes(bytes(data))
    rec = info(path)
    assert not rec.whole and rec.error == "no leading MCAP magic"
    assert rec.messages == 9  # the chunk after the broken header was found


def test_view_save_of_a_damaged_file_exits_non_zero(tmp_path, capsys):
    path = tmp_path / "v.mcap"
    _write(path, 30, flush_every=10)
    data = bytearray(path.read_bytes())
    data[_chunk_ends(path)[1] - 20] ^= 0xFF
    path.write_bytes(bytes(data))
    out = tmp_path / "v.rrd"
    assert main(["view", str(path), "--save", str(out)]) == 1
    captured = capsys.readouterr()
    assert out.is_file()
    assert "is damaged" in captured.out and "skipped" in captured.out
    assert "the view is incomplete" in captured.err
