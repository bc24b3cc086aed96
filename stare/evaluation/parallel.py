"""The policy x seed x clip runs of an evaluation, serially or across processes.

`run_units` plays every unit ``(policy, seed, clip index)`` through
`stare.evaluation.annotations.run_clip` (the function it is given) and returns the
results in the order of the units, whatever order they finished in. Every run is a pure
function of its arguments (its detector and random-policy seeds are derived from the seed
and the clip index, publish times come from a clock fixed at 0), so ``jobs=4`` returns
exactly what ``jobs=1`` does, number for number; tests/test_evaluate_parallel.py checks it.

Processes, not threads: the parser is pure Python and holds the GIL. The workers are
forked where the platform allows it (they inherit the loaded clips and compiled grammars
instead of reloading them), spawned elsewhere. The longest runs are submitted first so
that the last one to finish is a short one. Progress: each worker sends its step count
every few steps through a queue, so the bar (tqdm on stderr) and its time left are as
fine-grained as in a serial run.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

__all__ = ["Unit", "available_cores", "check_jobs", "describe", "run_units"]

#: One run: (policy, seed, clip index).
Unit = tuple[str, int, int]

# Worker steps between two progress messages: often enough for a smooth bar, rarely
# enough that the queue costs nothing beside a parser step (milliseconds).
_REPORT_EVERY = 20

_context: dict = {}


def available_cores() -> int:
    """The CPUs this process may run on (its affinity mask where the platform has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def check_jobs(jobs: object) -> int:
    """``jobs`` as a positive int (None: `available_cores`), else ValueError naming it."""
    if jobs is None:
        return available_cores()
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a positive number of processes, got {jobs!r}")
    return jobs


def describe(n_units: int, steps: int, jobs: int) -> str:
    """One line for stderr: how much work, on how many processes."""
    used = min(jobs, n_units)
    return (f"stare eval: {n_units} run(s), {steps:,} steps in all, on {used} "
            f"process{'es' if used != 1 else ''}")


def _run(unit: Unit, on_step: Callable[[], None] | None):
    policy, seed, k = unit
    ctx = _context
    return ctx["run"](ctx["clips"][k], k, ctx["compiled"], policy, seed,
                      steps=ctx["steps"][k], on_step=on_step, **ctx["options"])


def _init(context: dict, progress) -> None:
    _context.clear()
    _context.update(context)
    _context["progress"] = progress


def _worker(unit: Unit):
    progress = _context["progress"]
    pending = [0]

    def tick() -> None:
        pending[0] += 1
        if pending[0] >= _REPORT_EVERY:
            progress.put(pending[0])
            pending[0] = 0

    try:
        return _run(unit, tick)
    finally:
        if pending[0]:
            progress.put(pending[0])


def run_units(run: Callable, units: Sequence[Unit], clips: Sequence, compiled: Sequence,
              options: dict, *, jobs: int = 1, steps: Sequence | None = None,
              sizes: Sequence[int] | None = None,
              on_steps: Callable[[int], None] | None = None) -> list:
    """``run``'s ``(tracks, counts)`` for every unit, in the order of ``units``; ``run`` is
    `stare.evaluation.annotations.run_clip` (given, so that this module needs none of it).

    ``clips``/``compiled``: what run_clip is given (indexed by each unit's clip index);
    ``options``: its keyword arguments (budget, detector, beam, ...); ``steps``: per clip
    the `StepTracks` to play instead of the clip's own (a recording), or None. ``sizes``:
    per clip its number of steps (orders the work, longest first). ``on_steps(n)`` is
    called as steps are done (the progress bar).
    """
    jobs = check_jobs(jobs)
    context = {"run": run, "clips": list(clips), "compiled": list(compiled),
               "options": dict(options),
               "steps": list(steps) if steps is not None else [None] * len(clips)}
    if jobs == 1 or len(units) <= 1:
        _init(context, None)
        try:
            return [_run(u, (lambda: on_steps(1)) if on_steps else None) for u in units]
        finally:
            _context.clear()
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    mp = multiprocessing.get_context(method)
    progress = mp.Queue()
    order = sorted(range(len(units)),
                   key=lambda i: -(sizes[units[i][2]] if sizes is not None else 0))
    results: list = [None] * len(units)
    with ProcessPoolExecutor(max_workers=min(jobs, len(units)), mp_context=mp,
                             initializer=_init, initargs=(context, progress)) as pool:
        futures = {pool.submit(_worker, units[i]): i for i in order}
        pending = set(futures)
        try:
            while pending:
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                _drain(progress, on_steps)
                for future in done:
                    results[futures[future]] = future.result()
        except BaseException:
            for future in pending:
                future.cancel()
            raise
        _drain(progress, on_steps)
    return results


def _drain(progress, on_steps) -> None:
    while True:
        try:
            n = progress.get_nowait()
        except queue.Empty:
            return
        except (EOFError, OSError):  # a worker died mid-message: its future says why
            print("stare eval: lost a progress message", file=sys.stderr)
            return
        if on_steps is not None:
            on_steps(n)
