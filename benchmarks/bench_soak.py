"""``stare bench soak``: memory and per-step latency of the loop over a long session.

This prints figures; it is not a test and asserts nothing (the verdict is printed).

A synthetic clip (`stare.synth.annotations.make_annotation_set`, 30 fps, 15 frames per step) of
``--minutes`` simulated minutes (default 20) with ``--tracks`` people at once (default
40) is written: people come and go all the time (each one does one activity and leaves),
so tracks appear and end continuously, about 4,000 of them over 20 minutes and ~96,000
track-steps. Then a router and the four loop services run as separate processes over
Zenoh on 127.0.0.1, as `stare bench loop` starts them, in lockstep: one parser shard with
the three VIRAT grammars and ``--max-states 64`` (so a long run takes minutes, not
hours), attention mmia with budget 1, the simulated detector and the annotation source.

A client session of this process stamps every ``BeliefsDone`` and ``AttentionDecision``
on arrival. After each simulated minute (120 steps) it prints one line:

* track-steps of the minute (the live tracks of each step's ``BeliefsDone``);
* per-step latency: the time between consecutive ``BeliefsDone`` (one whole turn of the
  loop), p50 and p99 over the minute, and p50 per track-step;
* decision latency p50: ``BeliefsDone(t)`` -> ``AttentionDecision(t + 1)``;
* the parser's CPU time per step over the minute (user + system, from /proc): the work
  per step, which unlike the wall-clock latency does not depend on what else the machine
  is doing;
* resident memory (VmRSS from /proc, MB) of every process, sampled when the minute ends.

The verdict compares the last minute with the first: the growth of each process' RSS
and of the per-step latency p50 (per track-step, so that the number of people in view,
which varies a little, does not count), each "flat" when within 10 %.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import TextIO

from benchmarks.bench_loop import (
    GRAMMARS,
    _spawn,
    cpu_seconds,
    machine_facts,
    percentile,
    start_router,
    stop,
)

CAMERA = "bench-soak"
FPS = 30
STEP_FRAMES = 15
STEPS_PER_MINUTE = 60 * FPS // STEP_FRAMES
GROWTH_LIMIT = 0.10
SERVICES = ("parser", "attention", "simdetector", "annotations")


def rss_mb(pid: int) -> float | None:
    """Resident memory of a live process in MB (VmRSS), None if it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


class Arrivals:
    """Arrival times (monotonic s) of BeliefsDone (with its track count) and decisions."""

    def __init__(self, session) -> None:
        from stare.schemas import codec, keys
        from stare.schemas.messages import AttentionDecision, BeliefsDone

        self.lock = threading.Lock()
        self.done: dict[int, tuple[float, int]] = {}
        self.decided: dict[int, float] = {}

        def on_done(sample) -> None:
            now = time.monotonic()
            msg = codec.decode(sample.payload, BeliefsDone)
            with self.lock:
                self.done.setdefault(msg.step, (now, len(msg.track_ids)))

        def on_decision(sample) -> None:
            now = time.monotonic()
            msg = codec.decode(sample.payload, AttentionDecision)
            with self.lock:
                self.decided.setdefault(msg.step, now)

        self.subs = [session.declare_subscriber(keys.beliefs_done(CAMERA), on_done),
                     session.declare_subscriber(keys.attention(CAMERA), on_decision)]

    def have(self, step: int) -> bool:
        with self.lock:
            return step in self.done

    def minute(self, k: int) -> dict:
        """The figures of simulated minute ``k`` (from 0) from the arrivals so far."""
        first, last = k * STEPS_PER_MINUTE, (k + 1) * STEPS_PER_MINUTE
        with self.lock:
            done = dict(self.done)
            decided = dict(self.decided)
        periods, per_track, decisions, track_steps = [], [], [], 0
        for s in range(first, last):
            if s not in done:
                continue
            track_steps += done[s][1]
            if s - 1 in done:
                period = (done[s][0] - done[s - 1][0]) * 1000
                periods.append(period)
                per_track.append(period / max(1, done[s][1]))
            if s + 1 in decided:
                decisions.append((decided[s + 1] - done[s][0]) * 1000)
        return {"minute": k + 1, "steps": sum(s in done for s in range(first, last)),
                "track_steps": track_steps,
                "step_ms_p50": percentile(periods, 50), "step_ms_p99": percentile(periods, 99),
                "step_ms_per_track_p50": percentile(per_track, 50),
                "decision_ms_p50": percentile(decisions, 50)}

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()


def _fmt(value, spec: str = ".1f") -> str:
    return "-" if value is None else format(value, spec)


def _line(m: dict, names: list[str]) -> str:
    rss = "  ".join(f"{_fmt(m['rss_mb'].get(n), '7.1f')}" for n in names)
    return (f"{m['minute']:>6}  {m['steps']:>5}  {m['track_steps']:>11}  "
            f"{_fmt(m['step_ms_p50'], '8.1f')}  {_fmt(m['step_ms_p99'], '8.1f')}  "
            f"{_fmt(m['step_ms_per_track_p50'], '9.2f')}  {_fmt(m['decision_ms_p50'], '8.1f')}"
            f"  {_fmt(m['parser_cpu_ms_per_step'], '8.1f')}  {rss}")


def growth(first: float | None, last: float | None) -> float | None:
    if first is None or last is None or first <= 0:
        return None
    return (last - first) / first


def verdict(minutes: list[dict], names: list[str]) -> dict:
    """Growth of the last minute over the first, per process RSS and step latency."""
    if len(minutes) < 2:
        return {"flat": None, "growth": {}}
    a, b = minutes[0], minutes[-1]
    out = {f"rss:{n}": growth(a["rss_mb"].get(n), b["rss_mb"].get(n)) for n in names}
    out["step_ms_per_track_p50"] = growth(a["step_ms_per_track_p50"],
                                          b["step_ms_per_track_p50"])
    out["step_ms_p50"] = growth(a["step_ms_p50"], b["step_ms_p50"])
    out["parser_cpu_ms_per_step"] = growth(a["parser_cpu_ms_per_step"],
                                           b["parser_cpu_ms_per_step"])
    judged = [v for k, v in out.items() if k != "step_ms_p50"]
    flat = all(v is not None and v <= GROWTH_LIMIT for v in judged)
    return {"flat": flat, "growth": out}


def run(*, tracks: int = 40, minutes: int = 20, max_states: int = 64, quick: bool = False,
        json_path: str | os.PathLike | None = None, budget: float | None = None,
        out: TextIO | None = None, progress: TextIO | None = None, **_ignored) -> dict:
    """Run the soak, print a line per simulated minute and the verdict; return the figures."""
    if quick:
        tracks, minutes = min(tracks, 10), min(minutes, 2)
    for name, value in (("tracks", tracks), ("minutes", minutes), ("max_states", max_states)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if minutes < 2:
        raise ValueError("minutes must be at least 2 (the verdict compares first and last)")
    budget = 3 * 3600.0 if budget is None else float(budget)
    out = sys.stdout if out is None else out
    progress = sys.stderr if progress is None else progress
    report: dict = {"suite": "soak", "tracks": tracks, "minutes_planned": minutes,
                    "max_states": max_states, "machine": machine_facts(), "minutes": []}
    with tempfile.TemporaryDirectory(prefix="stare-bench-soak-") as work:
        report.update(_run(Path(work), tracks, minutes, max_states, budget, out, progress,
                           report["minutes"]))
    if json_path is not None:
        Path(json_path).write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    return report


def _run(work: Path, tracks: int, minutes: int, max_states: int, budget: float,
         out: TextIO, progress: TextIO, rows: list[dict]) -> dict:
    from stare.services.runtime.config import SessionConfig
    from stare.services.runtime.session import open_session
    from stare.synth.annotations import make_annotation_set

    started = time.monotonic()
    clip_dir = work / "clip"
    make_annotation_set(clip_dir, 1, people_at_once=tracks, seconds=minutes * 60.0, fps=FPS,
                        seed=0)
    progress.write(f"clip of {minutes} min, {tracks} people at once, written in "
                   f"{time.monotonic() - started:.0f} s; the services load it...\n")
    progress.flush()
    py = sys.executable
    router, endpoint = start_router(work / "router.log")
    procs: dict[str, subprocess.Popen] = {"router": router}
    names = ["router", *SERVICES]
    n_steps = minutes * STEPS_PER_MINUTE
    truncated = False
    try:
        with open_session(SessionConfig(connect=(endpoint,), connect_timeout=5.0)) as session:
            arrivals = Arrivals(session)
            common = ["--connect", endpoint, "--camera", CAMERA]
            procs["parser"] = _spawn(
                [py, "-m", "stare.services.parser", *common, "--grammars", str(GRAMMARS),
                 "--shard", "0/1", "--max-states", str(max_states)], work / "parser.log")
            procs["attention"] = _spawn(
                [py, "-m", "stare.services.attention", *common, "--policy", "mmia", "--budget", "1",
                 "--seed", "0"], work / "attention.log")
            procs["simdetector"] = _spawn(
                [py, "-m", "stare.services.simdetector", *common, "--annotations", str(clip_dir),
                 "--seed", "0"], work / "simdetector.log")
            procs["annotations"] = _spawn(
                [py, "-m", "stare.services.annotations", *common, "--annotations", str(clip_dir),
                 "--step-frames", str(STEP_FRAMES), "--lockstep", "--parser-shards", "1",
                 "--start-timeout", "600", "--step-timeout", "120"],
                work / "annotations.log")
            out.write(f"{'minute':>6}  {'steps':>5}  {'track-steps':>11}  "
                      f"{'step p50':>8}  {'step p99':>8}  {'ms/track':>9}  {'decide':>8}  "
                      f"{'parser':>8}  " + "  ".join(f"{n[:7]:>7}" for n in names) + "\n")
            out.write(f"{'':>6}  {'':>5}  {'':>11}  {'ms':>8}  {'ms':>8}  {'step p50':>9}  "
                      f"{'p50 ms':>8}  {'ms/step':>8}  "
                      + "  ".join(f"{'RSS MB':>7}" for _ in names) + "\n")
            out.flush()
            source = procs["annotations"]
            k = 0
            cpu_before = None
            while k < minutes:
                if cpu_before is None and arrivals.have(0):  # start-up left out
                    cpu_before = cpu_seconds(procs["parser"].pid)
                last_step = min(n_steps, (k + 1) * STEPS_PER_MINUTE) - 1
                if arrivals.have(last_step):
                    row = arrivals.minute(k)
                    row["rss_mb"] = {n: rss_mb(p.pid) for n, p in procs.items()}
                    cpu = cpu_seconds(procs["parser"].pid)
                    row["parser_cpu_ms_per_step"] = (
                        (cpu - cpu_before) * 1000 / row["steps"]
                        if None not in (cpu, cpu_before) and row["steps"] else None)
                    cpu_before = cpu
                    rows.append(row)
                    out.write(_line(row, names) + "\n")
                    out.flush()
                    k += 1
                    continue
                if source.poll() is not None or time.monotonic() - started > budget:
                    truncated = True
                    break
                time.sleep(0.05)
            arrivals.close()
    finally:
        stop([p for n, p in procs.items() if n != "router"])
        stop([router])
    figures = verdict(rows, names)
    total = sum(r["track_steps"] for r in rows)
    summary = {"track_steps": total, "steps": sum(r["steps"] for r in rows),
               "truncated": truncated, "seconds": time.monotonic() - started,
               "source_status": procs["annotations"].returncode, **figures}
    out.write(f"\n{summary['steps']} steps, {total} track-steps in "
              f"{summary['seconds']:.0f} s wall{' (stopped short)' if truncated else ''}\n")
    for key, value in figures["growth"].items():
        out.write(f"growth last vs first minute, {key}: "
                  f"{'-' if value is None else f'{value * 100:+.1f} %'}\n")
    flat = figures["flat"]
    out.write("verdict: " + ("-" if flat is None else "FLAT (every growth <= 10 %)" if flat
                             else "GROWTH above 10 %") + "\n")
    m = machine_facts()
    out.write(f"machine: {m.get('cpu_model', m['machine'])}, {m['cpus']} CPU(s), "
              f"Python {m['python']}, zenoh {m['zenoh']}; parser --max-states {max_states}\n")
    out.flush()
    return summary
