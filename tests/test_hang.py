"""A hung service under ``stare run``: alive, but its loop blocked; found and restarted.

The parser gets the runtime's test hook ``STARE_FAULT=parser:hang_after_step:5@FILE``:
once it has finished step 5 its loop blocks for good (process alive, liveliness token
still declared, no more heartbeats); ``@FILE`` makes it fire once, so the restarted
parser runs normally. ``stare run --hang-timeout 3`` must notice the missing heartbeats,
kill and restart the parser, and the run must finish, while the other services, idle
for seconds in lockstep waiting for the parser, are left alone.
"""

from __future__ import annotations

import re
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import zenoh_fixtures
from zenoh_fixtures import ROOT, child_env, stop_process, wait_for

from stare.schemas import codec, keys
from stare.schemas.messages import BeliefsDone

router = zenoh_fixtures.router
zsession = zenoh_fixtures.zsession

PIPELINE = ROOT / "pipelines" / "virat-annotations.yaml"
CAMERA = "cam0"
HANG_AFTER = 5


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory) -> Path:
    from stare.synth.annotations import make_annotation_set

    out = tmp_path_factory.mktemp("clip")
    make_annotation_set(out, 1, people_at_once=3, seconds=10.0, seed=0)
    return out


def test_a_hung_parser_is_detected_by_its_heartbeats_and_restarted(
        router, zsession, clip_dir, tmp_path):
    from stare.loop.handlers import AnnotationSourceHandler
    from stare.services.annotations import load_source_clip

    n_steps = AnnotationSourceHandler(load_source_clip(str(clip_dir)), CAMERA).n_steps
    done: list[int] = []
    sub = zsession.declare_subscriber(
        keys.beliefs_done(CAMERA),
        lambda s: done.append(codec.decode(s.payload, BeliefsDone).step))
    once = tmp_path / "hung-once"
    lines: list[str] = []
    proc = subprocess.Popen(
        [sys.executable, "-m", "stare", "run", str(PIPELINE), "--connect", router,
         "--hang-timeout", "3", "--set", f"annotations.annotations={clip_dir}",
         "--set", "annotations.step_timeout=3"],
        cwd=ROOT, env=child_env(STARE_FAULT=f"parser:hang_after_step:{HANG_AFTER}@{once}"),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    try:
        rc = proc.wait(60)
        reader.join(5)
        text = "".join(lines)
        # the restarted parser missed the messages sent before it came: status 3, named
        assert rc == 3, text
        assert "report: parser/parser-cam0-0 (incarnation 2): missed" in text, text
        wait_for(lambda: n_steps - 1 in done, 5, "the BeliefsDone of the last step")
    finally:
        stop_process(proc)
        if proc.stdout:
            proc.stdout.close()
        sub.undeclare()
    assert once.exists()  # the hook fired
    assert f"hanging after step {HANG_AFTER} (test hook)" in text, text
    hung = [line for line in text.splitlines() if "is alive but hung" in line]
    assert len(hung) == 1, text
    assert "parser is alive but hung: no heartbeat for" in hung[0]
    # The last heartbeat may predate step 5 (lockstep is fast): any step up to it.
    last = re.search(r"\(last step (none yet|[0-9]+)\); killing it", hung[0])
    assert last and (last[1] == "none yet" or int(last[1]) <= HANG_AFTER), hung[0]
    assert "parser exited with -9; restart in 0.5 s" in text, text
    assert "restarting parser (1/3)" in text, text
    assert "annotations finished: end of stream" in text, text
    assert "report: parser: 1 exit(s) [-9], 1 hang(s), 1 restart(s)" in text, text
    for other in ("annotations", "attention", "simdetector"):  # idle, not hung
        assert f"report: {other}:" not in text, text
    # Before the hang and after the restart the loop went on: steps on both sides.
    assert HANG_AFTER - 1 in done and max(done) == n_steps - 1
