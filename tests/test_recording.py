"""`stare.services.mcap_io.reader` and `stare recording info/check` on in-process MCAP files."""

from __future__ import annotations

import pytest
from mcap.reader import make_reader

from stare.cli.main import main
from stare.schemas import codec, keys
from stare.schemas.messages import BeliefsDone, Heartbeat
from stare.services.mcap_io.reader import info, iter_messages, scan
from stare.services.recorder import McapFile, publish_time


def _write(path, n: int, flush_every: int | None = None, finish: bool = True):
    f = McapFile(path, chunk_bytes=1024 * 1024)
    msgs = []
    for i in range(n):
        msg = BeliefsDone(camera_id="c", step=i, t_ns=1_000 + i)
        key = keys.beliefs_done("c")
        if i % 3 == 0:
            msg = Heartbeat(service="s", instance="i", t_ns=1_000 + i, pid=1, step=i)
            key = keys.heartbeat("s", "i")
        data = codec.encode(msg)
        f.write(key, data, 2_000_000_000 + i * 1_000_000, publish_time(data, 0))
        msgs.append((key, msg))
        if flush_every and (i + 1) % flush_every == 0:
            f.flush()
    if finish:
        f.finish()
    else:
        f.flush()
        f._stream.close()
    return msgs


def test_info_of_a_finished_file(tmp_path, capsys):
    path = tmp_path / "a.mcap"
    _write(path, 9)
    rec = info(path)
    assert rec.whole and rec.messages == 9
    by_topic = {c.topic: c for c in rec.channels}
    assert by_topic[keys.beliefs_done("c")].messages == 6
    assert by_topic[keys.heartbeat("s", "i")].schema == "Heartbeat"
    assert by_topic[keys.heartbeat("s", "i")].schema_encoding == "jsonschema"
    assert by_topic[keys.heartbeat("s", "i")].message_encoding == "msgpack"
    assert rec.duration_s == pytest.approx(0.008)
    assert main(["recording", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "messages: 9 on 2 channels" in out
    assert "BeliefsDone (jsonschema)" in out and "0.008 s" in out
    assert main(["recording", "check", str(path)]) == 0
    assert "whole" in capsys.readouterr().out


def test_messages_read_back_as_written(tmp_path):
    path = tmp_path / "a.mcap"
    written = _write(path, 7)
    got = [(topic, codec.decode_for_key(topic, m.data)) for topic, m in iter_messages(path)]
    assert got == written
    assert [m.publish_time for _, m in iter_messages(path)] == [1_000 + i for i in range(7)]


def _chunk_ends(path) -> list[int]:
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    return sorted(c.chunk_start_offset + c.chunk_length for c in summary.chunk_indexes)


@pytest.mark.parametrize("chunk", [0, 1, 2])
def test_check_recovers_the_whole_chunks_of_a_truncated_file(tmp_path, capsys, chunk):
    path = tmp_path / "t.mcap"
    _write(path, 30, flush_every=10)  # 3 chunks of 10 messages
    end = _chunk_ends(path)[chunk]
    path.write_bytes(path.read_bytes()[: end - 1])  # cut inside chunk `chunk`
    rec = scan(path)
    assert not rec.whole and rec.messages == 10 * chunk
    assert 0 < rec.stopped_at <= end
    assert main(["recording", "check", str(path)]) == 1
    out = capsys.readouterr().out
    assert f"recovered: {10 * chunk} messages" in out
    assert "the last good record ends at byte" in out
    assert info(path).messages == 10 * chunk  # info falls back to a scan
    assert main(["recording", "info", str(path)]) == 0
    assert "damaged" in capsys.readouterr().out


def test_check_of_an_unfinished_but_flushed_file(tmp_path, capsys):
    path = tmp_path / "u.mcap"
    _write(path, 12, flush_every=4, finish=False)
    assert main(["recording", "check", str(path)]) == 1
    assert "recovered: 12 messages" in capsys.readouterr().out


def test_check_skips_a_corrupted_chunk_and_resumes_at_the_next(tmp_path, capsys):
    path = tmp_path / "c.mcap"
    _write(path, 30, flush_every=10)
    data = bytearray(path.read_bytes())
    data[_chunk_ends(path)[1] - 20] ^= 0xFF  # inside the second chunk's compressed data
    path.write_bytes(bytes(data))
    rec = scan(path)
    # chunks 1 and 3 and the footer are read; chunk 2 is one damaged stretch
    assert not rec.whole and rec.messages == 20 and rec.footer
    assert len(rec.damage) == 1 and rec.damage[0].resumed
    assert main(["recording", "check", str(path)]) == 1
    captured = capsys.readouterr()
    assert "recovered: 20 messages" in captured.out
    assert "skipped, resumed at the next good record" in captured.out
    assert "Traceback" not in captured.err
    # the messages of the chunks either side, in order
    steps = [codec.decode_for_key(t, m.data).step for t, m in iter_messages(path)]
    assert steps == list(range(10)) + list(range(20, 30))


def test_check_of_garbage_and_of_a_missing_file(tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    assert main(["recording", "check", str(junk)]) == 2
    assert main(["recording", "check", str(tmp_path / "missing.mcap")]) == 2
    assert main(["recording", "info", str(tmp_path / "missing.mcap")]) == 2
    assert "missing.mcap" in capsys.readouterr().err
