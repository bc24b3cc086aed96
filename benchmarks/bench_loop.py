"""``stare bench loop``: decision latency and loop throughput of the services over Zenoh.

This prints figures; it is not a test and asserts nothing about speed.

For each track count N (``--tracks``, default 10, 100, 500, 1000) a synthetic clip with N
people at once is written (`stare.synth.annotations.make_annotation_set`, 30 fps, 15 frames per
step, as long as ``--steps`` steps), then a router (``stare router`` on a free
127.0.0.1 port) and the four services start as separate processes: one parser shard
with the three learnt-duration VIRAT grammars (pipelines/virat/grammars-durations, the
pipelines' grammars; default beam), attention with policy mmia and budget 1, the simulated
detector and the annotation source in lockstep. A client session of this process
subscribes to the beliefs, the BeliefsDone markers and the decisions and stamps each
sample on arrival (``time.monotonic_ns``; payloads are decoded after the run).

Figures per track count:

* ``steps``: steps whose BeliefsDone arrived (``planned`` in the JSON);
* ``steps/s``: (steps - 1) / (time from the first to the last BeliefsDone);
* decision latency: for each step t + 1, the arrival of its AttentionDecision minus
  the last arrival of a belief or the BeliefsDone of step t (so it covers the source
  seeing BeliefsDone(t), publishing StepTracks(t + 1) and attention deciding), p50 and
  p99 over the run;
* decision cost (`benchmarks/decision_cost.py`): each policy's attention decision alone,
  in process, median µs and the ratio to mmia's;
* parser CPU: user + system time of the parser process from ``/proc/PID/stat`` just
  before it is stopped (total seconds, start-up included), and per step from the
  first BeliefsDone on (start-up left out; sampled every 10 ms, so about).

``--shards 1,2`` runs every track count once per parser shard count: ``--shard i/S``
processes share the tracks by id hash and the source waits for all S BeliefsDone markers
(on this 2-core machine two shards are the most that can run in parallel).

Default steps: 50, but 20 for 500 or more tracks (the clip has to be generated and
loaded twice, and one step of 500 tracks takes the single parser process a while);
``--steps`` sets all, ``--quick`` 10. A run still going ``budget`` seconds after its
clip is written (default 300; --quick 60) is stopped and reported on the steps it
reached (``*``).
Every process is stopped with SIGTERM, then SIGKILL after 5 s.
"""

from __future__ import annotations

import json
import math
import os
import platform
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

from stare.services.launcher.run import free_port, port_accepts

ROOT = Path(__file__).resolve().parents[1]
# The learnt-duration grammars: what the pipelines run (pipelines/*.yaml).
GRAMMARS = ROOT / "pipelines" / "virat" / "grammars-durations"
CAMERA = "bench-loop"
FPS = 30
STEP_FRAMES = 15
DEFAULT_TRACKS = (10, 100, 500, 1000)
STOP_GRACE_S = 5.0


def default_steps(tracks: int, quick: bool) -> int:
    if quick:
        return 10
    return 20 if tracks >= 500 else 50


# --- processes ------------------------------------------------------------------------




def child_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("STARE_", "ZENOH_")) and k != "RUST_LOG"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _spawn(argv: list[str], log: Path) -> subprocess.Popen:
    with log.open("w") as out:  # the child keeps its own copy of the descriptor
        return subprocess.Popen(argv, cwd=ROOT, env=child_env(), stdin=subprocess.DEVNULL,
                                stdout=out, stderr=subprocess.STDOUT)


def stop(procs: Sequence[subprocess.Popen], grace: float = STOP_GRACE_S) -> None:
    """SIGTERM to each process still running, SIGKILL to those alive ``grace`` s later."""
    live = [p for p in procs if p.poll() is None]
    for p in live:
        p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace
    for p in live:
        try:
            p.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


def cpu_seconds(pid: int) -> float | None:
    """utime + stime of a live process from /proc (None where /proc is not there)."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def start_router(log: Path) -> tuple[subprocess.Popen, str]:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = _spawn([sys.executable, "-m", "stare", "router", "--listen", endpoint], log)
    deadline = time.monotonic() + 10.0
    while not port_accepts(port):
        if proc.poll() is not None or time.monotonic() > deadline:
            stop([proc])
            raise RuntimeError(f"stare router did not listen on {endpoint}: "
                               + log.read_text(errors="replace")[-2000:])
        time.sleep(0.02)
    return proc, endpoint


# --- measuring client -----------------------------------------------------------------


class Recorder:
    """Arrival times (monotonic ns) and raw payloads of beliefs, BeliefsDone, decisions."""

    def __init__(self, session) -> None:
        from stare.schemas import keys

        self.lock = threading.Lock()
        self.raw: dict[str, list[tuple[int, bytes]]] = {"belief": [], "done": [],
                                                        "attention": []}
        self.subs = [
            session.declare_subscriber(keys.belief_all(CAMERA), self._cb("belief")),
            session.declare_subscriber(keys.beliefs_done(CAMERA), self._cb("done")),
            session.declare_subscriber(keys.attention(CAMERA), self._cb("attention")),
        ]

    def _cb(self, kind: str):
        target = self.raw[kind]

        def on_sample(sample) -> None:
            now = time.monotonic_ns()
            payload = sample.payload.to_bytes()
            with self.lock:
                target.append((now, payload))
        return on_sample

    def count(self, kind: str) -> int:
        with self.lock:
            return len(self.raw[kind])

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()

    def decoded(self) -> dict[str, list[tuple[int, object]]]:
        from stare.schemas import codec
        from stare.schemas.messages import ActivityBelief, AttentionDecision, BeliefsDone

        types = {"belief": ActivityBelief, "done": BeliefsDone, "attention": AttentionDecision}
        with self.lock:
            raw = {k: list(v) for k, v in self.raw.items()}
        return {k: [(t, codec.decode(p, types[k])) for t, p in v] for k, v in raw.items()}


def percentile(values: Sequence[float], q: float) -> float | None:
    """The ``q``-th percentile (0-100) by linear interpolation; None when empty."""
    if not values:
        return None
    ordered = sorted(values)
    pos = (len(ordered) - 1) * q / 100.0
    lo, hi = math.floor(pos), math.ceil(pos)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (pos - lo)


def summarise(got: dict[str, list[tuple[int, object]]]) -> dict:
    """Throughput and decision latencies from the decoded arrivals."""
    ready: dict[int, int] = {}  # step -> last arrival of a belief / BeliefsDone of the step
    done_at: dict[int, int] = {}
    for t, msg in got["belief"]:
        ready[msg.step] = max(ready.get(msg.step, t), t)
    for t, msg in got["done"]:
        ready[msg.step] = max(ready.get(msg.step, t), t)
        done_at[msg.step] = max(done_at.get(msg.step, t), t)
    decided = {}
    for t, msg in got["attention"]:
        decided.setdefault(msg.step, t)
    latencies = [(decided[s + 1] - ready[s]) / 1e6 for s in sorted(ready) if s + 1 in decided]
    steps = len(done_at)
    span_s = (max(done_at.values()) - min(done_at.values())) / 1e9 if steps > 1 else 0.0
    return {
        "steps": steps,
        "decisions": len(decided),
        "beliefs": len(got["belief"]),
        "steps_per_s": (steps - 1) / span_s if span_s > 0 else None,
        "latency_ms_p50": percentile(latencies, 50),
        "latency_ms_p99": percentile(latencies, 99),
        "latency_ms_max": max(latencies) if latencies else None,
        "latency_samples": len(latencies),
    }


# --- one run --------------------------------------------------------------------------


def run_case(tracks: int, steps: int, work: Path, budget: float,
             progress: TextIO, shards: int = 1) -> dict:
    """Generate the clip, run the loop over Zenoh for ``steps`` steps, return the figures."""
    from stare.services.runtime.config import SessionConfig
    from stare.services.runtime.session import open_session
    from stare.synth.annotations import make_annotation_set

    case_dir = work / f"tracks{tracks}-shards{shards}"
    clip_dir = case_dir / "clip"
    started = time.monotonic()
    make_annotation_set(clip_dir, 1, people_at_once=tracks,
                        seconds=steps * STEP_FRAMES / FPS, fps=FPS, seed=0)
    written = time.monotonic()
    progress.write(f"  clip written in {written - started:.1f} s\n")
    progress.flush()
    py = sys.executable
    router, endpoint = start_router(case_dir / "router.log")
    procs: dict[str, subprocess.Popen] = {}
    result: dict = {"tracks": tracks, "shards": shards, "planned_steps": steps}
    try:
        with open_session(SessionConfig(connect=(endpoint,), connect_timeout=5.0)) as session:
            recorder = Recorder(session)
            common = ["--connect", endpoint, "--camera", CAMERA]
            # Shard instances are parser-CAMERA-I, the names the source waits for.
            parsers = [f"parser{i}" if i else "parser" for i in range(shards)]
            for i, name in enumerate(parsers):
                instance = ["--instance", f"parser-{CAMERA}-{i}"] if shards > 1 else []
                procs[name] = _spawn(
                    [py, "-m", "stare.services.parser", *common, "--grammars", str(GRAMMARS),
                     "--shard", f"{i}/{shards}", *instance], case_dir / f"{name}.log")
            procs["attention"] = _spawn(
                [py, "-m", "stare.services.attention", *common, "--policy", "mmia", "--budget", "1",
                 "--seed", "0"], case_dir / "attention.log")
            procs["simdetector"] = _spawn(
                [py, "-m", "stare.services.simdetector", *common, "--annotations", str(clip_dir),
                 "--seed", "0"], case_dir / "simdetector.log")
            procs["annotations"] = _spawn(
                [py, "-m", "stare.services.annotations", *common, "--annotations", str(clip_dir),
                 "--step-frames", str(STEP_FRAMES), "--lockstep", "--parser-shards", str(shards),
                 "--start-timeout", "120", "--step-timeout", "120"],
                case_dir / "annotations.log")
            # The budget is the loop's: writing a 1,000-person clip alone takes minutes.
            deadline = written + budget
            source = procs["annotations"]
            truncated = False
            parser_cpu_at_first = None
            while source.poll() is None:
                if parser_cpu_at_first is None and recorder.count("done") >= shards:
                    parser_cpu_at_first = _parser_cpu(procs, parsers)
                if time.monotonic() > deadline:
                    truncated = True
                    break
                time.sleep(0.01)
            # The source exits after the last BeliefsDone; let the last samples arrive.
            settle = time.monotonic() + 2.0
            while time.monotonic() < settle and recorder.count("done") < steps * shards:
                time.sleep(0.02)
            cpu = {name: cpu_seconds(p.pid) for name, p in procs.items()}
            parser_cpu = _parser_cpu(procs, parsers)
            recorder.close()
            got = recorder.decoded()
    finally:
        stop(list(procs.values()))
        stop([router])
    result.update(summarise(got))
    result["truncated"] = truncated or result["steps"] < steps
    result["source_status"] = source.returncode
    result["parser_cpu_s"] = parser_cpu
    # Per step: from (about) the first BeliefsDone on, so start-up is left out; summed
    # over the shards (the work, not the wall time).
    result["parser_cpu_ms_per_step"] = (
        (parser_cpu - parser_cpu_at_first) * 1000 / (result["steps"] - 1)
        if None not in (parser_cpu, parser_cpu_at_first) and result["steps"] > 1 else None)
    result["cpu_s"] = cpu
    result["step_timeouts"] = (case_dir / "annotations.log").read_text(
        errors="replace").count("no BeliefsDone(")
    result["seconds"] = time.monotonic() - started
    return result


def _parser_cpu(procs: dict[str, subprocess.Popen], names: Sequence[str]) -> float | None:
    values = [cpu_seconds(procs[n].pid) for n in names]
    return None if None in values else sum(values)


# --- report ---------------------------------------------------------------------------


def _version(distribution: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(distribution)
    except PackageNotFoundError:
        return "?"


def machine_facts() -> dict:
    facts = {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "zenoh": _version("eclipse-zenoh"),
    }
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                facts["cpu_model"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return facts


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def format_table(report: dict) -> str:
    head = ("tracks", "shards", "steps", "steps/s", "decision p50 ms", "p99 ms", "parser CPU s",
            "parser CPU ms/step")
    rows = []
    for r in report["cases"]:
        rows.append((
            str(r["tracks"]),
            str(r.get("shards", 1)),
            f"{r['steps']}{'*' if r['truncated'] else ''}",
            _fmt(r["steps_per_s"], ".2f"),
            _fmt(r["latency_ms_p50"], ".2f"),
            _fmt(r["latency_ms_p99"], ".2f"),
            _fmt(r["parser_cpu_s"], ".2f"),
            _fmt(r["parser_cpu_ms_per_step"], ".1f"),
        ))
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(head)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(head, widths, strict=True)),
             "  ".join("-" * w for w in widths)]
    lines += ["  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)) for row in rows]
    m = report["machine"]
    lines += ["", "* stopped short of the planned steps (budget or step time-out)",
              "parser CPU s: whole process incl. start-up; ms/step: from the first step on",
              "decision latency: last belief/BeliefsDone of step t -> AttentionDecision of "
              "t + 1; 3 duration grammars, mmia, budget 1, lockstep; parser CPU summed over shards",
              f"machine: {m.get('cpu_model', m['machine'])}, {m['cpus']} CPU(s), "
              f"{m['platform']}, Python {m['python']}, zenoh {m['zenoh']}"]
    return "\n".join(lines) + "\n"


def run(*, tracks: Sequence[int] | None = None, steps: int | None = None, quick: bool = False,
        shards: Sequence[int] | None = None,
        json_path: str | os.PathLike | None = None, budget: float | None = None,
        out: TextIO | None = None, progress: TextIO | None = None, **_ignored) -> dict:
    """Run the benchmark, print its table on ``out`` (default stdout), return the figures."""
    tracks = tuple(DEFAULT_TRACKS if not tracks else tracks)
    if any(isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in tracks):
        raise ValueError(f"track counts must be positive integers, got {tracks!r}")
    shards = tuple(shards or (1,))
    if any(isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in shards):
        raise ValueError(f"shard counts must be positive integers, got {shards!r}")
    if steps is not None and steps < 2:
        raise ValueError(f"steps must be at least 2, got {steps}")
    budget = (60.0 if quick else 300.0) if budget is None else float(budget)
    out = sys.stdout if out is None else out
    progress = sys.stderr if progress is None else progress
    report = {"suite": "loop", "quick": quick, "budget_s": budget, "machine": machine_facts(),
              "cases": []}
    with tempfile.TemporaryDirectory(prefix="stare-bench-loop-") as work:
        cases = [(n, s) for n in tracks for s in shards]
        for k, (n, s) in enumerate(cases, 1):
            planned = steps if steps is not None else default_steps(n, quick)
            progress.write(f"[{k}/{len(cases)}] {n} tracks, {s} parser shard(s), "
                           f"{planned} steps: running\n")
            progress.flush()
            report["cases"].append(run_case(n, planned, Path(work), budget, progress, s))
    from benchmarks.decision_cost import decision_costs, format_decisions

    report["decision_cost"] = decision_costs(tracks)
    out.write(format_table(report) + format_decisions(report["decision_cost"]))
    out.flush()
    if json_path is not None:
        Path(json_path).write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    return report
