"""A real ``stare run`` for the chaos tests: the lockstep annotation pipeline plus a
recorder, on 127.0.0.1 only, with a 2 s Zenoh lease (so that a stall of a few seconds is
"past the lease" without making the tests long), and what the tests read back: the
launcher's report lines and the recording's sequence numbers."""

from __future__ import annotations

import re
import subprocess
import sys
import threading
from collections import defaultdict
from pathlib import Path

import yaml
from test_faults import _children
from zenoh_fixtures import ROOT, child_env, stop_process, wait_for

from stare.schemas import keys
from stare.services.runtime.accounting import checked

CAMERA = "cam0"
#: A lease of 2 s (keep-alives every 0.5 s) for every process of the run (Zenoh's wait
#: before it closes a blocked link is then cut to 1 s by
#: `stare.services.runtime.session.block_wait_under_lease`).
LEASE = "{ transport: { link: { tx: { lease: 2000, keep_alive: 4 } } } }\n"
NODES = ("annotations", "attention", "simdetector", "parser", "recorder")


def pipeline(tmp: Path, clip_dir: Path, *, step_timeout: float = 20.0,
             wait_also: tuple[str, ...] = ()) -> Path:
    """pipelines/virat-annotations.yaml with absolute paths, a recorder the source waits
    for (and the ``wait_also`` names: a test's observer session declaring a liveliness
    token, so that it sees step 0), and long step time-outs (a stall delays the loop; it
    does not change it)."""
    data = yaml.safe_load((ROOT / "pipelines" / "virat-annotations.yaml").read_text())
    params = {n["id"]: n["parameters"] for n in data["nodes"]}
    params["annotations"].update(annotations=str(clip_dir), step_timeout=step_timeout,
                                 start_timeout=60.0,
                                 wait_for=[*NODES[1:], *wait_also])
    params["parser"].update(grammars=str(ROOT / "pipelines" / "virat" / "grammars"),
                            step_timeout=step_timeout * 0.75)
    data["nodes"].append({"id": "recorder", "service": "recorder",
                          "parameters": {"out": str(tmp / "rec"), "flush_interval": 0.2}})
    path = tmp / "pipeline.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


class Run:
    """``stare run PIPELINE`` as a subprocess, its output collected line by line
    (``fault``: the ``STARE_FAULT`` test hook of its services, services/runtime/shell.py)."""

    def __init__(self, tmp: Path, path: Path, *args: str, file_limit: int | None = None,
                 fault: str | None = None) -> None:
        lease = tmp / "lease.json5"
        lease.write_text(LEASE)
        self.log = tmp / "run.log"  # the launcher's whole output, kept for a failure's reading
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "stare", "run", str(path), *args], cwd=ROOT,
            env=child_env(STARE_ZENOH_CONFIG=str(lease),
                          **({"STARE_FAULT": fault} if fault else {})),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True,
            preexec_fn=None if file_limit is None else _limit_files(file_limit))
        self._reader = threading.Thread(target=lambda: self.lines.extend(self.proc.stdout),
                                        daemon=True)
        self._reader.start()

    @property
    def text(self) -> str:
        return "".join(self.lines)

    def endpoint(self) -> str:
        found = wait_for(lambda: re.search(r"router on (tcp/127\.0\.0\.1:[0-9]+)", self.text),
                         30, "the launcher's router")
        return found[1]

    def pid(self, module: str) -> int:
        def one():
            found = [pid for pid, argv in _children(self.proc.pid)
                     if f"stare.services.{module}" in argv]
            return found[0] if len(found) == 1 else None
        return wait_for(one, 10, f"the {module}'s pid")

    def wait(self, timeout: float = 120.0) -> int:
        rc = self.proc.wait(timeout)
        self._reader.join(5)
        return rc

    def close(self) -> None:
        stop_process(self.proc)
        self._reader.join(5)
        if self.proc.stdout:
            self.proc.stdout.close()
        self.log.write_text(self.text)

    def report(self) -> list[str]:
        return [line.split("report: ", 1)[1].rstrip() for line in self.lines
                if line.startswith("launcher") and "report: " in line]


def _limit_files(limit: int):
    """For the run and every process it starts: a file may grow to ``limit`` bytes, and a
    write past it fails with EFBIG (SIGXFSZ ignored), as on a full disk. Only the recorder
    writes files (the others' output goes to the launcher's pipes)."""
    def apply() -> None:
        import resource
        import signal

        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    return apply


_LOST = (
    re.compile(r"^(?P<who>\S+?)(?: \(incarnation \d+\))?: missed (?P<n>\d+) message\(s\)"
               r".* of (?P<stream>\S+) from (?P<pub>\S+),"),
    re.compile(r"^(?P<who>\S+): never received the last (?P<n>\d+) of \d+ message\(s\) of "
               r"(?P<stream>\S+) from (?P<pub>\S+)$"),
    re.compile(r"^(?P<who>\S+): received none of the (?P<n>\d+) message\(s\) of "
               r"(?P<stream>\S+) from (?P<pub>\S+)$"),
    re.compile(r"^(?P<who>\S+): the recording misses (?P<n>\d+) of \d+ message\(s\) of "
               r"(?P<stream>\S+) from (?P<pub>\S+) \(read back"),
)


def reported_lost(report: list[str], who: str) -> dict[tuple[str, str], int]:
    """(stream, publisher) -> messages ``who`` (service/instance) was reported to have
    missed, gaps and lost tails together (or, for a recorder whose final counts never
    came, what the launcher found its files miss)."""
    out: dict[tuple[str, str], int] = defaultdict(int)
    for line in report:
        for pattern in _LOST:
            m = pattern.match(line)
            if m and m["who"] == who:
                out[(m["stream"], m["pub"])] += int(m["n"])
    return dict(out)


def count_origins(items) -> tuple[dict[tuple[str, str], int], int]:
    """(stream, publisher) -> distinct sequence numbers among ``(key, message)`` items
    (data streams only), and how many carry no origin."""
    seen: dict[tuple[str, str], set[tuple[int, int]]] = defaultdict(set)
    unsequenced = 0
    for key, msg in items:
        if not checked(key):
            continue
        if msg.origin is None:
            unsequenced += 1
            continue
        seen[(keys.stream(key), msg.origin.publisher)].add((msg.origin.epoch, msg.origin.seq))
    return {pair: len(seqs) for pair, seqs in seen.items()}, unsequenced


def recorded(out: Path) -> list[tuple[str, object]]:
    """(topic, decoded message) of every recorded message."""
    from stare.schemas import codec
    from stare.services.mcap_io.reader import iter_messages

    return [(topic, codec.decode_for_key(topic, m.data))
            for path in sorted(out.glob("*.mcap")) for topic, m in iter_messages(path)]


class Observer:
    """A healthy consumer of a run, never stalled: a session of the test on the run's
    router that keeps (key, message) of every message of the camera (``truth``), the steps
    whose `BeliefsDone` came (``done``: any shard's) and each service's last stats
    (``stats``, by ``service/instance``), and declares the liveliness token of a service
    ``observer`` (a source with ``observer`` in its ``wait_for`` waits for it, so that it
    sees step 0)."""

    def __init__(self, endpoint: str) -> None:
        from stare.schemas import codec
        from stare.schemas.messages import BeliefsDone, ServiceStats
        from stare.services.annotations import instance_for
        from stare.services.runtime.config import SessionConfig
        from stare.services.runtime.session import open_session

        self.truth: list[tuple[str, object]] = []
        self.done: set[int] = set()
        self.stats: dict[str, ServiceStats] = {}
        self._lock = threading.Lock()

        def on_data(x) -> None:
            key = str(x.key_expr)
            msg = codec.decode_for_key(key, x.payload)
            with self._lock:
                self.truth.append((key, msg))
                if isinstance(msg, BeliefsDone):
                    self.done.add(msg.step)

        def on_stats(x) -> None:
            msg = codec.decode(x.payload, ServiceStats)
            with self._lock:
                self.stats[f"{msg.service}/{msg.instance}"] = msg

        self.session = open_session(SessionConfig(connect=(endpoint,), connect_timeout=5.0))
        self._subs = [self.session.declare_subscriber(keys.camera_all(CAMERA), on_data),
                      self.session.declare_subscriber(keys.stats_all(), on_stats)]
        self._token = self.session.liveliness().declare_token(
            keys.liveliness("observer", instance_for("observer", CAMERA)))

    def alive(self, service: str, instance: str) -> bool:
        """Whether the router holds ``service/instance``'s liveliness token (its session)."""
        replies = self.session.liveliness().get(keys.liveliness(service, instance),
                                                timeout=0.5)
        return any(r.ok is not None for r in replies)

    def close(self) -> None:
        self._token.undeclare()
        for sub in self._subs:
            sub.undeclare()
        self.session.close()
