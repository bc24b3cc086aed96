"""The end-to-end accounting in one process: `Origin` stamps, the consumer's `Ledger`, the
launcher's report lines (services/runtime/accounting.py, services/launcher/report.py)."""

from __future__ import annotations

from stare.schemas import codec, keys
from stare.schemas.messages import Origin, ServiceStats, StepTracks, StreamSeen
from stare.services.launcher import report as lr
from stare.services.runtime.accounting import Ledger, Stamper, checked


def _o(seq: int, epoch: int = 1, publisher: str = "annotations/a") -> Origin:
    return Origin(publisher, epoch, seq)


def test_per_track_keys_are_one_stream_and_telemetry_is_not_checked():
    assert keys.stream(keys.belief("cam0", 7)) == keys.belief_all("cam0")
    assert keys.stream(keys.tracks("cam0")) == keys.tracks("cam0")
    assert keys.stream(keys.stats("belief", "12")) == keys.stats("belief", "12")
    assert not checked(keys.heartbeat("parser", "p")) and checked(keys.tracks("cam0"))


def test_the_stamper_numbers_each_stream_from_zero():
    stamper = Stamper("parser/p", epoch=5)
    got = [stamper.stamp(s) for s in ("a", "a", "b", "a")]
    assert [(o.seq, o.epoch, o.publisher) for o in got] == [
        (0, 5, "parser/p"), (1, 5, "parser/p"), (0, 5, "parser/p"), (2, 5, "parser/p")]
    assert stamper.sent() == {"a": 3, "b": 1}


def test_the_origin_travels_in_the_message_and_old_messages_have_none():
    msg = StepTracks(camera_id="c", step=0, t_ns=0, frame_start=0, frame_end=1, tracks=[],
                     origin=_o(3))
    assert codec.decode(codec.encode(msg), StepTracks).origin == _o(3)
    old = {"camera_id": "c", "step": 0, "t_ns": 0, "frame_start": 0, "frame_end": 1,
           "tracks": []}
    assert codec.from_builtins(old, StepTracks).origin is None


def test_the_ledger_counts_gaps_late_joins_duplicates_restarts_and_refusals():
    ledger = Ledger()
    s = "stare/c/tracks"
    missing = [ledger.check(s, _o(n), step=n) for n in (2, 3, 7, 7, 3, 8)]
    assert missing == [2, 0, 3, 0, 0, 0]
    assert ledger.check(s, _o(0, epoch=2)) == 0  # restarted: its own stream from 0
    assert ledger.check(s, _o(9, epoch=1)) == 0  # a straggler of the old epoch
    assert ledger.check(s, _o(2, epoch=2)) == 1
    assert ledger.check(s, None) == 0
    ledger.refuse(s, None, "foreign", step=100)
    (loss, unknown), n = ledger.losses()
    assert n == 2 and ledger.sequenced == 9 and ledger.unsequenced == 1
    assert (loss.stream, loss.publisher, loss.missed, loss.gaps, loss.joined_at,
            loss.duplicates, loss.step) == (s, "annotations/a", 6, 3, 2, 3, 7)
    assert (unknown.publisher, unknown.refused, unknown.step) == ("unknown", {"foreign": 1}, 100)
    assert ledger.seen() == [StreamSeen(s, "annotations/a", 2, 3)]


def test_a_late_arrival_fills_its_gap_so_missed_is_exactly_what_never_came():
    ledger = Ledger()
    s = "stare/c/tracks"
    # joined at 3; then 4, a jump to 9; then 1, 6, 5 and 7 of the old session, late; 6 again
    for n in (3, 4, 9, 1, 6, 5, 7, 6):
        ledger.check(s, _o(n))
    (loss,), _ = ledger.losses()
    never = {0, 2, 8}  # of 0..9
    assert (loss.missed, loss.gaps, loss.joined_at, loss.duplicates) == (len(never), 3, 1, 1)
    for n in (0, 2, 8):
        ledger.check(s, _o(n))
    (loss,), _ = ledger.losses()
    assert (loss.missed, loss.gaps, loss.joined_at, loss.duplicates) == (0, 0, None, 1)
    assert ledger.seen() == [StreamSeen(s, "annotations/a", 1, 10)]


def _stats(service: str, epoch: int, **fields) -> tuple[tuple, ServiceStats]:
    msg = ServiceStats(camera_id="c", service=service, instance=service, t_ns=0,
                       uptime_s=1.0, origin=Origin(f"{service}/{service}", epoch, 0), **fields)
    return (service, service, epoch), msg


def test_the_report_names_gaps_lost_tails_and_unproven_services():
    ledger = Ledger()
    ledger.check("stare/c/tracks", _o(0, publisher="src/src"))
    ledger.check("stare/c/tracks", _o(4, publisher="src/src"), step=4)
    losses, n = ledger.losses()
    stats = dict([
        _stats("src", 1, sent={"stare/c/tracks": 9}, final=True),
        _stats("rec", 1, losses=losses, loss_streams=n, seen=ledger.seen(),
               subscribed=["stare/**"], final=True),
        _stats("viewer", 1, subscribed=["stare/c/tracks"]),
    ])
    lines = lr.loss_lines(stats)
    assert len(lines) == 1 and lines[0].startswith(
        "rec/rec: missed 3 message(s) in 1 gap(s) of stare/c/tracks from src/src, noticed ")
    assert lines[0].endswith(" UTC, the last before step 4")
    assert lr.tail_lines(stats) == [
        "rec/rec: never received the last 4 of 9 message(s) of stare/c/tracks from src/src",
        "viewer/viewer: received none of the 9 message(s) of stare/c/tracks from src/src"]
    assert lr.tail_lines(stats, [("viewer", "viewer")]) == lr.tail_lines(stats)[:1]
    assert lr.unproven(stats, [("rec", "rec"), ("viewer", "viewer"), ("gone", "gone")]) == [
        ("gone", "gone"), ("viewer", "viewer")]


def test_the_report_gives_what_each_recorder_got_of_what_was_sent():
    ledger = Ledger()
    for n in (0, 1, 4, 2):  # 3 never came; 2 came late
        ledger.check("stare/c/preview", _o(n, publisher="ingest/ingest"))
    losses, n = ledger.losses()
    stats = dict([
        _stats("ingest", 1, sent={"stare/c/preview": 6, "stare/c/frames": 9}, final=True),
        _stats("recorder", 1, losses=losses, loss_streams=n, seen=ledger.seen(),
               subscribed=["stare/c/preview"], final=True),
    ])
    assert lr.recorded_lines(stats) == ["recorder/recorder: stare/c/preview 4 of 6"]


def test_a_recorder_without_final_counts_is_accounted_from_its_files(tmp_path):
    from stare.services.launcher.readback import readback_lines
    from stare.services.recorder import McapFile

    out = McapFile(tmp_path / "a.mcap", 1024 * 1024)
    for seq, epoch in ((0, 1), (1, 1), (3, 1), (3, 1), (5, 0)):  # 2 and 4 missing; epoch 0
        msg = StepTracks(camera_id="c", step=seq, t_ns=1, frame_start=0, frame_end=1,
                         tracks=[], origin=_o(seq, epoch, "src/src"))  # is another run's
        out.write("stare/c/tracks", codec.encode(msg), 1, 1)
    out.finish()
    stats = dict([_stats("src", 1, sent={"stare/c/tracks": 5}, final=True),
                  _stats("rec", 1, subscribed=["stare/**"])])  # no final stats
    assert readback_lines("rec/rec", tmp_path, stats) == [
        f"rec/rec: the recording misses 2 of 5 message(s) of stare/c/tracks from src/src "
        f"(read back from 1 file(s) in {tmp_path}: its final counts never came)"]
    stats[("src", "src", 1)] = _stats("src", 1, sent={"stare/c/tracks": 2}, final=True)[1]
    assert readback_lines("rec/rec", tmp_path, stats) == []  # it holds all there was
    # in the launcher's report: the files' account replaces the recorder's stale counts
    stats[("src", "src", 1)] = _stats("src", 1, sent={"stare/c/tracks": 5}, final=True)[1]
    stale = Ledger()
    stale.check("stare/c/tracks", _o(1, publisher="src/src"))
    losses, n = stale.losses()
    stats[("rec", "rec", 1)] = _stats("rec", 1, subscribed=["stare/**"], losses=losses,
                                      loss_streams=n, seen=stale.seen())[1]

    class Watch:
        def __init__(self):
            self.stats, self.recorder_stats = stats, {}

        def beat(self, pid):
            from stare.services.launcher.watch import Beat

            return Beat(0.0, None, *{1: ("src", "src"), 2: ("rec", "rec")}[pid])

        def wait_final(self, names): pass
        def settle(self): pass
        def reinitialised_tracks(self): return []

    counted, unknown, _, _ = lr.counts(Watch(), {"src": 1, "rec": 2}, (),
                                       {"rec": str(tmp_path)})
    assert counted == readback_lines("rec/rec", tmp_path, stats) and unknown == []
    counted, unknown, _, _ = lr.counts(Watch(), {"src": 1, "rec": 2})
    assert counted[0].startswith("rec/rec: missed 1 ") and "no final counts" in unknown[0]


def test_the_report_names_queue_drops_and_undecodable_payloads():
    stats = dict([_stats("viewer", 1, dropped=3, decode_errors=2, unsequenced=4,
                         extra={"dropped_preview": 2.0, "overflow": 1.0}),
                  _stats("parser", 1),
                  _stats("recorder", 1, unsequenced=1, extra={"overflow": 5.0})])
    lost, noted = lr.dropped_lines(stats)
    assert lost == ["viewer/viewer: 1 message(s) refused by a full reliable queue "
                    "(overflow): never handled"]  # the recorder's: in recording_losses
    unchecked = "message(s) without a sequence number (not sent by a stare service): " \
                "not checked"
    assert noted == [
        f"recorder/recorder: 1 {unchecked}",
        "viewer/viewer: dropped the oldest of its droppable queues by design (preview 2): "
        "never handled",
        "viewer/viewer: 2 payload(s) that did not decode, dropped",
        f"viewer/viewer: 4 {unchecked}"]


def test_a_silence_of_every_node_is_the_router_not_hangs():
    from stare.services.launcher.watch import Silence

    silence = Silence(limit_s=2.0)
    assert silence.tick(10.0, newest=9.0, armed=3) is None and silence.others_beat(10.0, 9.0)
    assert silence.tick(12.0, newest=9.0, armed=1) is None  # one node: it may just be hung
    assert "the router is unreachable" in silence.tick(12.0, newest=9.0, armed=3)
    assert not silence.others_beat(12.5, 9.0) and silence.spans(13.0) == [4.0]
    assert silence.tick(14.0, newest=9.0, armed=3) is None  # still silent
    assert "heartbeats are back after 6.0 s" in silence.tick(15.0, newest=14.9, armed=3)
    assert silence.others_beat(15.0, 14.9) and silence.spans(20.0) == [6.0]
