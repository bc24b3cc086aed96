"""Malformed payloads on every subscribed key of every running service, through a router.

Each service runs as its own process on a camera of its own (so the counts do not mix)
with ``--max-payload-bytes 4096`` and stats every 0.2 s. On each key it subscribes to,
the test publishes three bad payloads: garbage bytes, a payload over the size limit and
a message from a future schema version. The service's `ServiceStats` must count each as a
decode error (``decode_errors`` and ``extra["decode_<reason>"]``) and it must keep
working: alive, heartbeating, and a valid message afterwards is received and decoded.
The recorder records every payload raw (that is its job) and counts the ones whose
``t_ns`` cannot be read (garbage, oversized) as ``undecodable``.
"""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import msgspec
import pytest
import zenoh_fixtures
from test_schemas import _EXAMPLES
from zenoh_fixtures import ROOT, child_env, stop_process, wait_for

from stare.schemas import codec, keys
from stare.schemas.messages import SCHEMA_VERSION, Heartbeat, ServiceStats

router = zenoh_fixtures.router
zsession = zenoh_fixtures.zsession

GRAMMARS = ROOT / "pipelines" / "virat" / "grammars"
LIMIT = 4096


def _keys(service: str, cam: str) -> list[str]:
    """The keys ``service`` subscribes to on camera ``cam`` (one track for the per-track)."""
    return {
        "annotations": [keys.beliefs_done(cam)],
        "simdetector": [keys.tracks(cam), keys.attention(cam)],
        "parser": [keys.tracks(cam), keys.attention(cam), keys.actions(cam, 7)],
        "attention": [keys.tracks(cam), keys.belief(cam, 7)],
        "viewer": [keys.tracks(cam), keys.attention(cam), keys.belief(cam, 7),
                   keys.track_ended(cam)],
        "recorder": [keys.tracks(cam), keys.attention(cam), keys.belief(cam, 7),
                     keys.beliefs_done(cam), keys.frames(cam)],
    }[service]


def _argv(service: str, cam: str, clip_dir: Path, work: Path) -> list[str]:
    flags = {
        # Waits (polling its subscriptions) for a parser that never comes.
        "annotations": ["--annotations", str(clip_dir), "--wait-for", "parser",
                        "--start-timeout", "120"],
        "simdetector": ["--annotations", str(clip_dir)],
        "parser": ["--grammars", str(GRAMMARS)],
        "attention": [],
        "viewer": ["--save", str(work / "view.rrd")],
        "recorder": ["--out", str(work / "rec"), "--keys", keys.camera_all(cam)],
    }[service]
    return [sys.executable, "-m", f"stare.services.{service}", "--camera", cam, "--instance",
            f"fz-{service}", "--stats-interval", "0.2", "--heartbeat-interval", "0.2",
            "--max-payload-bytes", str(LIMIT), *flags]


def bad_payloads(key: str) -> dict[str, bytes]:
    """reason -> payload: garbage, oversized, from a future schema version."""
    example = _EXAMPLES[keys.message_type_for(key)]
    future = msgspec.msgpack.decode(codec.encode(example))
    future["schema"] = SCHEMA_VERSION + 1
    future["added_later"] = {"x": 1}
    return {"malformed": b"\xc1 not msgpack \xff\x00",
            "oversized": codec.encode(example) + b"\x00" * LIMIT,
            "version": msgspec.msgpack.encode(future)}


class Watch:
    """The latest stats and heartbeat count of every fz-* instance."""

    def __init__(self, session) -> None:
        self.lock = threading.Lock()
        self.stats: dict[str, ServiceStats] = {}
        self.beats: dict[str, int] = {}
        self.subs = [session.declare_subscriber(keys.stats_all(), self._stats),
                     session.declare_subscriber(keys.heartbeat_all(), self._beat)]

    def _stats(self, sample) -> None:
        msg = codec.decode(sample.payload, ServiceStats)
        with self.lock:
            self.stats[msg.instance] = msg

    def _beat(self, sample) -> None:
        msg = codec.decode(sample.payload, Heartbeat)
        with self.lock:
            self.beats[msg.instance] = self.beats.get(msg.instance, 0) + 1

    def get(self, instance: str) -> tuple[ServiceStats | None, int]:
        with self.lock:
            return self.stats.get(instance), self.beats.get(instance, 0)

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()


SERVICES = ("annotations", "simdetector", "parser", "attention", "viewer", "recorder")


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory) -> Path:
    from stare.synth.annotations import make_annotation_set

    out = tmp_path_factory.mktemp("clip")
    make_annotation_set(out, 1, people_at_once=2, seconds=4.0, seed=0)
    return out


def test_every_service_counts_bad_payloads_on_every_key_and_keeps_working(
        router, zsession, clip_dir, tmp_path):
    watch = Watch(zsession)
    procs: dict[str, subprocess.Popen] = {}
    logs = {s: tmp_path / f"{s}.log" for s in SERVICES}
    try:
        for service in SERVICES:
            with logs[service].open("w") as out:
                procs[service] = subprocess.Popen(
                    [*_argv(service, f"fz-{service}", clip_dir, tmp_path), "--connect",
                     router], cwd=ROOT, env=child_env(), stdout=out, stderr=subprocess.STDOUT)
        for service in SERVICES:  # live: subscriptions declared, first stats sent
            wait_for(lambda s=service: watch.get(f"fz-{s}")[0], 60, f"{service}'s stats")
        before = {s: watch.get(f"fz-{s}")[0] for s in SERVICES}
        publishers = []
        for service in SERVICES:
            for key in _keys(service, f"fz-{service}"):
                pub = zsession.declare_publisher(key)
                publishers.append(pub)
                for payload in bad_payloads(key).values():
                    pub.put(payload)
        for service in SERVICES:
            n = len(_keys(service, f"fz-{service}"))
            instance = f"fz-{service}"
            old = before[service]
            if service == "recorder":
                def counted(i=instance, n=n):
                    stats = watch.get(i)[0]
                    return stats.extra.get("recorded", 0) >= 3 * n and stats
            else:
                def counted(i=instance, n=n, old=old):
                    stats = watch.get(i)[0]
                    return stats.decode_errors - old.decode_errors >= 3 * n and stats
            stats = wait_for(counted, 20, f"{service} counting {3 * n} bad payloads")
            if service == "recorder":  # all recorded; the future version's t_ns reads
                assert stats.extra["recorded"] == 3 * n, stats
                assert stats.extra["undecodable"] == 2 * n, stats
                continue
            assert stats.decode_errors - old.decode_errors == 3 * n, stats
            for reason in ("malformed", "oversized", "version"):
                assert stats.extra.get(f"decode_{reason}", 0) == n, (service, stats.extra)
            assert stats.received - old.received >= 3 * n
        # Still working: alive, heartbeating, and a valid message is received and decoded.
        for service in SERVICES:
            instance = f"fz-{service}"
            assert procs[service].poll() is None, logs[service].read_text()
            stats, beats = watch.get(instance)
            wait_for(lambda i=instance, b=beats: watch.get(i)[1] > b + 1, 10,
                     f"{service}'s heartbeats after the bad payloads")
            key = _keys(service, instance)[0]
            zsession.put(key, codec.encode(_EXAMPLES[keys.message_type_for(key)]))
            field = "recorded" if service == "recorder" else None

            def took_it(i=instance, old=stats, field=field):
                new = watch.get(i)[0]
                if field:
                    return new.extra.get(field, 0) > old.extra.get(field, 0)
                return new.received > old.received and new.decode_errors == old.decode_errors
            wait_for(took_it, 10, f"{service} taking a valid message after the bad ones")
        for pub in publishers:
            pub.undeclare()
    finally:
        for proc in procs.values():
            stop_process(proc)
        watch.close()
    for service in SERVICES:
        text = logs[service].read_text()
        assert "Traceback" not in text, text
