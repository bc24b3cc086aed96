"""``stare bench recording``: recorder and replay throughput through a real router.

This prints figures; it is not a test and asserts nothing about speed.

Per case and repeat a router (``stare router`` on a free 127.0.0.1 port) and a fresh
recorder process (``python -m stare.services.recorder``, default settings: zstd chunks,
1 s flushes) start; a client session of this process publishes ``messages`` copies of one
encoded message as fast as Zenoh takes them (reliable, ``CongestionControl.BLOCK``, so
nothing is lost on the way), and the recorder's `ServiceStats` (every 0.05 s) say when
it has written them all. Then the file is replayed with ``python -m stare.services.replay
--speed max --keys <the case's key>`` through the same router while a subscriber of this
process counts what arrives.

Cases: ``tracks``, `StepTracks` of 10 people (the loop's messages, ~0.6 KB);
``frames``, 256 KB `Image` payloads on ``keys.frames`` (raw bgr8 noise, which zstd
cannot shrink: the disk-bound case).

Figures per case, medians over ``--repeat`` repeats (default 3; ``--quick`` 1 repeat and
fewer messages):

* recorder: messages/s and MB/s (payload bytes) from the first publish until the stats
  report every message written (so within 0.05 s), the file size per payload byte, and
  messages the recorder did not get or dropped (``lost``);
* replay: messages/s and MB/s as the replay reports them (reading, decoding and
  publishing the file, after its start-up), the messages this process received from it,
  and what the replay counted as dropped.
"""

from __future__ import annotations

import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import TextIO

from benchmarks.bench_loop import ROOT, _spawn, child_env, machine_facts, start_router, stop

CAMERA = "bench-rec"
RECORDER = "bench-recorder"
STATS_INTERVAL = 0.05
CASES = {  # name: (messages, quick messages)
    "tracks": (20_000, 2_000),
    "frames": (400, 60),
}


def payloads(case: str, messages: int) -> tuple[str, list[bytes]]:
    """(key, encoded messages): every one different, as a live stream's are (identical
    payloads would let zstd squeeze the file to nothing)."""
    import numpy as np

    from stare.schemas import codec, keys
    from stare.schemas.messages import Image, StepTracks, TrackBox

    rng = np.random.default_rng(0)
    if case == "tracks":
        out = []
        for i in range(messages):
            xy = rng.uniform(0, 1200, (10, 2))
            out.append(codec.encode(StepTracks(
                camera_id=CAMERA, step=i, t_ns=time.time_ns(), frame_start=15 * i,
                frame_end=15 * i + 15,
                tracks=[TrackBox(track_id=100 + j, bbox_xywh_px=(float(x), float(y), 40.0, 90.0),
                                 position_std_px=float(rng.uniform(0, 5)))
                        for j, (x, y) in enumerate(xy)])))
        return keys.tracks(CAMERA), out
    w, h = 256, 341  # 256 x 341 x 3 = 261,888 bytes
    distinct = [rng.integers(0, 256, (h, w, 3), dtype=np.uint8).tobytes() for _ in range(16)]
    return keys.frames(CAMERA), [codec.encode(Image(
        camera_id=CAMERA, step=i, t_ns=time.time_ns(), frame_index=i,
        region_xywh_px=(0.0, 0.0, float(w), float(h)), width_px=w, height_px=h,
        encoding="bgr8", data=distinct[i % len(distinct)], zoom=1.0)) for i in range(messages)]


class _Counter:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.n = 0
        self.last: float | None = None

    def __call__(self, _sample) -> None:
        with self.lock:
            self.n += 1
            self.last = time.monotonic()


class _Stats:
    """The recorder's latest ServiceStats and when it came."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.recorded = 0.0
        self.dropped = 0.0
        self.at_ns: int | None = None

    def __call__(self, sample) -> None:
        from stare.schemas import codec
        from stare.schemas.messages import ServiceStats

        msg = codec.decode(sample.payload, ServiceStats)
        with self.lock:
            self.recorded = msg.extra.get("recorded", 0.0)
            self.dropped = msg.extra.get("queue_dropped", 0.0) + msg.extra.get("overflow", 0.0)
            self.at_ns = msg.t_ns


def _wait(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise RuntimeError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.01)


def run_once(case: str, messages: int, work: Path) -> dict:
    import zenoh

    from stare.schemas import keys
    from stare.services.runtime.config import SessionConfig
    from stare.services.runtime.session import open_session

    key, data = payloads(case, messages)
    total = sum(map(len, data))
    router, endpoint = start_router(work / "router.log")
    procs = [router]
    try:
        out = work / "rec"
        recorder = _spawn([sys.executable, "-m", "stare.services.recorder", "--connect", endpoint,
                           "--out", str(out), "--keys", key, "--instance", RECORDER,
                           "--camera", CAMERA,
                           "--stats-interval", str(STATS_INTERVAL)], work / "recorder.log")
        procs.insert(0, recorder)
        with open_session(SessionConfig(connect=(endpoint,), connect_timeout=10.0)) as s:
            stats = _Stats()
            stats_sub = s.declare_subscriber(keys.stats("recorder", RECORDER), stats)
            _wait(lambda: stats.at_ns is not None, 30, "the recorder's first stats")
            time.sleep(0.2)  # its subscriptions have reached the router with its stats
            pub = s.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                      reliability=zenoh.Reliability.RELIABLE)
            started_ns = time.time_ns()
            for payload in data:
                pub.put(payload)
            published_s = (time.time_ns() - started_ns) / 1e9
            _wait(lambda: stats.recorded + stats.dropped >= messages, 120,
                  f"{messages} recorded messages")
            record_s = (stats.at_ns - started_ns) / 1e9
            pub.undeclare()
            stats_sub.undeclare()
            lost = messages - int(stats.recorded)
            stop([recorder])
            files = sorted(out.glob("stare-*.mcap"))
            size = sum(f.stat().st_size for f in files)

            got = _Counter()
            sub = s.declare_subscriber(key, got)
            time.sleep(0.2)
            replay = subprocess.run(
                [sys.executable, "-m", "stare.services.replay", "--connect", endpoint,
                 *(a for f in files for a in ("--recording", str(f))), "--speed", "max",
                 "--keys", key, "--wait-for", "", "--camera", CAMERA],
                cwd=ROOT, env=child_env(),
                capture_output=True, text=True, timeout=300)
            _wait(lambda: got.n >= messages or time.monotonic() - (got.last or 0) > 2, 30,
                  "the replayed messages")
            sub.undeclare()
    finally:
        stop(procs)
    line = re.search(r"sent (\d+) messages .* in ([0-9.]+) s .* dropped (\d+)", replay.stdout)
    if replay.returncode != 0 or not line:
        raise RuntimeError(f"the replay failed ({replay.returncode}): {replay.stdout}"
                           f"{replay.stderr[-2000:]}")
    sent, replay_s, dropped = int(line[1]), float(line[2]), int(line[3])
    mb = total / 1e6
    return {
        "messages": messages, "payload_bytes": total / messages, "file_bytes": size,
        "publish_s": published_s, "record_s": record_s,
        "record_msg_per_s": messages / record_s, "record_mb_per_s": mb / record_s,
        "file_per_payload": size / total, "record_lost": lost,
        "replay_s": replay_s, "replay_msg_per_s": sent / replay_s if replay_s else None,
        "replay_mb_per_s": total / messages * sent / 1e6 / replay_s if replay_s else None,
        "replay_sent": sent, "replay_received": got.n, "replay_dropped": dropped,
    }


def _median(runs: list[dict], key: str):
    values = [r[key] for r in runs if r[key] is not None]
    return statistics.median(values) if values else None


def format_table(report: dict) -> str:
    head = ["case", "messages", "payload", "record msg/s", "record MB/s", "file/payload",
            "lost", "replay msg/s", "replay MB/s", "received", "dropped"]
    rows = [head]
    for case in report["cases"]:
        m = case["median"]
        rows.append([case["case"], f"{m['messages']:.0f}", f"{m['payload_bytes']:.0f} B",
                     f"{m['record_msg_per_s']:,.0f}", f"{m['record_mb_per_s']:.1f}",
                     f"{m['file_per_payload']:.2f}", f"{m['record_lost']:.0f}",
                     f"{m['replay_msg_per_s']:,.0f}", f"{m['replay_mb_per_s']:.1f}",
                     f"{m['replay_received']:.0f}", f"{m['replay_dropped']:.0f}"])
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = ["  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in
                       enumerate(zip(r, widths, strict=True))) for r in rows]
    lines.insert(1, "-" * len(lines[0]))
    lines.append(f"medians of {report['repeat']} repeat(s); {report['machine']['cpus']} CPUs")
    return "\n".join(lines)


def run(*, quick: bool = False, repeat: int | None = None, cases=None,
        json_path: str | os.PathLike | None = None, out: TextIO | None = None) -> dict:
    out = sys.stdout if out is None else out
    repeat = repeat or (1 if quick else 3)
    names = list(cases or CASES)
    unknown = [c for c in names if c not in CASES]
    if unknown:
        raise ValueError(f"unknown case {unknown[0]!r}; cases: {', '.join(CASES)}")
    report = {"suite": "recording", "quick": quick, "repeat": repeat,
              "machine": machine_facts(), "cases": []}
    for name in names:
        messages = CASES[name][1 if quick else 0]
        runs = []
        for i in range(repeat):
            with tempfile.TemporaryDirectory(prefix=f"bench-rec-{name}-") as tmp:
                runs.append(run_once(name, messages, Path(tmp)))
            r = runs[-1]
            print(f"{name} {i + 1}/{repeat}: record {r['record_msg_per_s']:,.0f} msg/s, "
                  f"replay {r['replay_msg_per_s']:,.0f} msg/s", file=sys.stderr, flush=True)
        report["cases"].append({"case": name, "runs": runs,
                                "median": {k: _median(runs, k) for k in runs[0]}})
    print(format_table(report), file=out, flush=True)
    if json_path is not None:
        Path(json_path).write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    return report
