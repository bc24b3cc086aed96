"""Fault injection under ``stare run``: SIGKILL each process in turn, the router included.

``stare run`` (its own router: the launcher's) runs the lockstep annotation pipeline of
pipelines/virat-annotations.yaml plus a recorder on a small synthetic clip (80 steps, 3
people at once) with short time-outs (the parser finishes a step 1.5 s after its tracks
at the latest, the source moves on 2 s after a step). Once the loop has finished step 10
the test SIGKILLs one process, found in /proc as the launcher's child running that
module. Every time: the launcher says what died and restarts it (the router on the same
endpoint: the services' sessions reconnect), the loop resumes and the run ends with
status 0 after the source's last step (3 when a consumer counted lost messages: a
restarted consumer misses what was sent before it came), and the final report says what
was lost. For the parser: the tracks whose state died with it end ``reinitialised``,
and the report lists them. For the router: the recorder keeps recording, losing only the outage.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
from test_faults import _children
from zenoh_fixtures import ROOT, child_env, stop_process, wait_for

from stare.schemas import codec, keys
from stare.schemas.messages import BeliefsDone, TrackEnded

CAMERA = "cam0"
KILL_AFTER_STEP = 10
VICTIMS = ("annotations", "attention", "simdetector", "parser", "recorder", "router")


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory) -> Path:
    from stare.synth.annotations import make_annotation_set

    out = tmp_path_factory.mktemp("clip")
    make_annotation_set(out, 1, people_at_once=3, seconds=40.0, seed=0)
    return out


def _pipeline(tmp: Path, clip_dir: Path) -> Path:
    """pipelines/virat-annotations.yaml with absolute paths, short time-outs, a recorder."""
    data = yaml.safe_load((ROOT / "pipelines" / "virat-annotations.yaml").read_text())
    params = {n["id"]: n["parameters"] for n in data["nodes"]}
    params["annotations"].update(annotations=str(clip_dir), step_timeout=2.0)
    params["parser"].update(grammars=str(ROOT / "pipelines" / "virat" / "grammars"),
                            step_timeout=1.5)
    data["nodes"].append({"id": "recorder", "service": "recorder",
                          "parameters": {"out": str(tmp / "rec"), "flush_interval": 0.2}})
    path = tmp / "pipeline.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _pid(launcher: int, module: str) -> int | None:
    found = [pid for pid, argv in _children(launcher) if f"stare.services.{module}" in argv]
    return found[0] if len(found) == 1 else None


def _recorded(out: Path) -> list[tuple[int, str]]:
    """(log time ns, topic) of every readable recorded message, in time order (a killed
    recorder leaves a file without its summary: read up to its last complete record)."""
    from stare.services.mcap_io.reader import iter_messages

    return sorted((m.log_time, topic) for path in sorted(out.glob("*.mcap"))
                  for topic, m in iter_messages(path))


@pytest.mark.parametrize("victim", VICTIMS)
def test_sigkill_during_a_run(victim, clip_dir, tmp_path):
    from stare.services.runtime.config import SessionConfig
    from stare.services.runtime.session import open_session

    lines: list[str] = []
    proc = subprocess.Popen(
        [sys.executable, "-m", "stare", "run", str(_pipeline(tmp_path, clip_dir)),
         "--hang-timeout", "0"],
        cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    done: dict[int, float] = {}
    ended: list[TrackEnded] = []
    try:
        found = wait_for(lambda: re.search(r"router on (tcp/127\.0\.0\.1:[0-9]+)",
                                           "".join(lines)), 20, "the launcher's router")
        with open_session(SessionConfig(connect=(found[1],), connect_timeout=5.0)) as s:
            subs = [s.declare_subscriber(keys.beliefs_done(CAMERA), lambda x: done.setdefault(
                        codec.decode(x.payload, BeliefsDone).step, time.monotonic())),
                    s.declare_subscriber(keys.track_ended(CAMERA), lambda x: ended.append(
                        codec.decode(x.payload, TrackEnded)))]
            wait_for(lambda: max(done, default=-1) >= KILL_AFTER_STEP, 40,
                     f"the BeliefsDone of step {KILL_AFTER_STEP}")
            pid = wait_for(lambda: _pid(proc.pid, victim), 5, f"the {victim}'s pid")
            os.kill(pid, signal.SIGKILL)
            killed_at = time.monotonic()
            rc = proc.wait(60)
            for sub in subs:
                sub.undeclare()
        reader.join(5)
    finally:
        stop_process(proc)
        if proc.stdout:
            proc.stdout.close()
    text = "".join(lines)
    print(f"{victim}: run ended {time.monotonic() - killed_at:.1f} s after the kill")
    # status 3 exactly when a consumer counted lost messages (a restarted consumer misses
    # what was sent before it came, a router restart what was sent meanwhile)
    counted = [line for line in text.splitlines() if "report: " in line and (
        " missed " in line or "received" in line or "refused" in line)]
    assert rc == (3 if counted else 0), text
    if victim not in ("annotations", "router"):
        assert f"report: {victim}/" in text and " (incarnation 2): missed" in text, text
    assert "annotations finished: end of stream" in text, text
    if victim == "router":
        assert "the router exited with -9; restart in 0.5 s" in text, text
        outage = float(re.search(r"the router is back after ([0-9.]+) s", text)[1])
        assert "report: router: 1 restart(s), outage" in text, text
    else:
        assert f"{victim} exited with -9; restart in 0.5 s" in text, text
        assert f"restarting {victim} (1/3)" in text, text
        assert f"report: {victim}: 1 exit(s) [-9], 1 restart(s)" in text, text
    last = max(done)
    assert last >= 79 or victim == "annotations", sorted(done)  # the source replays
    # The loop resumed: steps were finished after the kill.
    assert any(t > killed_at for t in done.values()), done
    if victim == "parser":
        lost = sorted(e.track_id for e in ended if e.reinitialised)
        assert lost, ended
        assert "report: tracks re-initialised (parser state lost" in text, text
        assert all(f"cam0/{t}" in text for t in lost), text
    # The recorder recorded before and after the fault; the longest silence in the
    # recording (heartbeats come every second) is at most the outage plus reconnecting.
    recorded = _recorded(tmp_path / "rec")
    topics = {t for _, t in recorded}
    assert keys.beliefs_done(CAMERA) in topics and keys.attention(CAMERA) in topics
    gaps = [(b - a) / 1e9 for (a, _), (b, _) in zip(recorded, recorded[1:], strict=False)]
    if victim == "router":
        print(f"router outage {outage:.1f} s, longest gap in the recording {max(gaps):.1f} s")
        assert max(gaps) <= outage + 5.0, (outage, max(gaps))
    elif victim != "recorder":
        assert max(gaps) <= 5.0, max(gaps)
