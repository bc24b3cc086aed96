"""The pieces of the service loop that need no Zenoh: bounded inboxes, latency, log limits.

Queue policy (`Inbox`): Zenoh callbacks must never block (a blocked callback
back-pressures the whole session, heartbeats included), so every subscription has its own
bounded queue and ``put`` never waits:

* droppable kinds (frames, previews, crops, stats, heartbeats): a short queue; when full
  the *oldest* item is dropped, so the handler always gets the freshest data. Counted in
  ``dropped``.
* reliable kinds (tracks, attention, actions, beliefs, ...): a long queue; when full the
  *new* item is refused (the queued ones are older and due first), counted in ``dropped``
  and in ``overflow``, and logged loudly: the service is not keeping up and its output is
  now incomplete.
* blocking queues (the recorder's lossless kinds only): when full, ``put`` waits for room,
  so the back-pressure reaches the publisher through Zenoh's blocking congestion control
  instead of anything being dropped (`Inbox.release` ends the waits, at close).

One consumer (the service thread) takes items across all queues in arrival order.

`Fault` is the fault-injection test hook of `stare.services.runtime.shell` (``STARE_FAULT``).
"""

from __future__ import annotations

import collections
import itertools
import logging
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from stare.services.runtime.config import ConfigError

Outcome = Literal["queued", "waited", "dropped_oldest", "overflow", "closed"]
FAULT_ENV = "STARE_FAULT"
log = logging.getLogger("stare.services.runtime")


@dataclass(eq=False)
class Queue:
    """One subscription's bounded queue of ``(seq, item)``; use through `Inbox`."""

    name: str
    capacity: int
    droppable: bool
    items: collections.deque = field(default_factory=collections.deque)
    blocking: bool = False


class Inbox:
    """Per-subscription bounded queues drained by one consumer in arrival order."""

    def __init__(self) -> None:
        lock = threading.Lock()
        self._cond = threading.Condition(lock)  # items came
        self._space = threading.Condition(lock)  # a blocking queue has room
        self._queues: list[Queue] = []
        self._seq = itertools.count()
        self._closed = False
        self._released = False

    def queue(self, name: str, capacity: int, droppable: bool, blocking: bool = False
              ) -> Queue:
        """A new queue; ``blocking``: `put` waits for room when it is full."""
        if capacity < 1:
            raise ValueError(f"queue capacity must be >= 1, got {capacity}")
        q = Queue(name, capacity, droppable and not blocking, blocking=blocking)
        with self._cond:
            self._queues.append(q)
        return q

    def put(self, q: Queue, item: Any) -> Outcome:
        """Queue ``item``; say what happened (see the module doc). Only a blocking queue
        waits (``"waited"``), until there is room or `release` or `close`."""
        with self._cond:
            if self._closed:
                return "closed"
            outcome: Outcome = "queued"
            if len(q.items) >= q.capacity:
                if q.blocking:
                    while len(q.items) >= q.capacity and not (self._closed or self._released):
                        self._space.wait()
                    if self._closed:
                        return "closed"
                    outcome = "waited"
                elif not q.droppable:
                    return "overflow"
                else:
                    q.items.popleft()
                    outcome = "dropped_oldest"
            q.items.append((next(self._seq), item))
            self._cond.notify()
            return outcome

    def release(self) -> None:
        """End every wait of `put` for good: blocking queues take items past their
        capacity from now on (a closing consumer drains them)."""
        with self._cond:
            self._released = True
            self._space.notify_all()

    def get(self, timeout: float = 0.0) -> tuple[Queue, Any] | None:
        """The oldest item of any queue, waiting up to ``timeout`` s; None if none came."""
        with self._cond:
            if timeout > 0 and not self._closed and not any(q.items for q in self._queues):
                self._cond.wait(timeout)
            best = None
            for q in self._queues:
                if q.items and (best is None or q.items[0][0] < best.items[0][0]):
                    best = q
            if best is None:
                return None
            if best.blocking:
                self._space.notify_all()
            return best, best.items.popleft()[1]

    def close(self) -> int:
        """Refuse further items; return how many queued ones are discarded."""
        with self._cond:
            self._closed = True
            left = sum(len(q.items) for q in self._queues)
            for q in self._queues:
                q.items.clear()
            self._cond.notify_all()
            self._space.notify_all()
            return left

    def __len__(self) -> int:
        with self._cond:
            return sum(len(q.items) for q in self._queues)


class LatencyWindow:
    """Percentiles (ms) over the last ``size`` observations."""

    def __init__(self, size: int = 1024) -> None:
        self._values: collections.deque[float] = collections.deque(maxlen=size)

    def add(self, ms: float) -> None:
        self._values.append(max(0.0, ms))

    def percentiles(self) -> tuple[float | None, float | None]:
        """(p50, p99) by nearest rank, or (None, None) before any observation."""
        if not self._values:
            return None, None
        ordered = sorted(self._values)
        n = len(ordered)

        return (ordered[max(0, math.ceil(0.50 * n) - 1)],
                ordered[max(0, math.ceil(0.99 * n) - 1)])


class RateLimitedLog:
    """Log the first event of each key at once, then at most one line per ``interval`` s
    saying how many were suppressed meanwhile."""

    def __init__(self, logger: logging.Logger, interval: float = 10.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._log = logger
        self._interval = interval
        self._clock = clock
        self._state: dict[Any, list] = {}  # key -> [next allowed time, suppressed count]
        self._lock = threading.Lock()

    def __call__(self, key: Any, level: int, msg: str, *args: Any, **kwargs: Any) -> bool:
        """Log ``msg % args`` for ``key`` unless rate-limited; True if it was logged.

        ``kwargs`` go to `logging.Logger.log` (``exc_info=True``)."""
        now = self._clock()
        with self._lock:
            state = self._state.get(key)
            if state is not None and now < state[0]:
                state[1] += 1
                return False
            suppressed = state[1] if state is not None else 0
            self._state[key] = [now + self._interval, 0]
        if suppressed:
            msg += " (%d more since the last report)"
            args = (*args, suppressed)
        self._log.log(level, msg, *args, **kwargs)
        return True


@dataclass(frozen=True)
class Fault:
    """The test hook of `FAULT_ENV` for one service (see the module docstring).

    ``@ONCE_FILE``: fire once across restarts: the hook creates the file when it fires
    and is off in a process that finds it already there.
    """

    hang_after_step: int | None = None
    delay_s: float = 0.0
    once_file: str | None = None

    @classmethod
    def from_env(cls, service: str, environ: dict[str, str] | None = None) -> Fault | None:
        text = (os.environ if environ is None else environ).get(FAULT_ENV, "")
        target, _, spec = text.partition(":")
        if not text or target != service:
            return None
        spec, _, once = spec.partition("@")
        kind, _, value = spec.partition(":")
        try:
            if kind == "hang_after_step":
                fault = cls(hang_after_step=int(value), once_file=once or None)
            elif kind == "delay_ms":
                fault = cls(delay_s=float(value) / 1000.0, once_file=once or None)
            else:
                raise ValueError(kind)
        except ValueError:
            raise ConfigError(f"{FAULT_ENV}={text!r}: expected SERVICE:hang_after_step:N or "
                              "SERVICE:delay_ms:D, optionally @ONCE_FILE (a test hook)") from None
        if fault.once_file and os.path.exists(fault.once_file):
            return None
        log.warning("%s: test hook %s=%s is on", service, FAULT_ENV, text)
        return fault

    def fire(self) -> None:
        if self.once_file:
            with open(self.once_file, "a"):
                pass
