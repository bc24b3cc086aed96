"""The launcher's supervision (`stare.services.launcher.run`): the state of each process it
runs (`_Running`), the loopback port checks, the poll loop that restarts exited nodes and
the router, the checks for hung nodes and for an unreachable router, and stopping process
groups.

`_Supervision` is a mix-in of `stare.services.launcher.run.Launcher`, whose module docstring
says what is restarted, when a node counts as hung and how everything stops.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the watch opens Zenoh sessions: imported where it is used
    from stare.services.launcher.watch import Progress, Silence

POLL_S = 0.05


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_accepts(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


@dataclass(eq=False)
class _Running:
    name: str
    argv: list[str]
    proc: subprocess.Popen | None = None
    restarts: int = 0
    restart_at: float | None = None
    done: bool = False
    hangs: int = 0
    exits: list[int] = field(default_factory=list)  # non-zero exit statuses
    down_since: float | None = None  # the router: when it went down
    readers: list[threading.Thread] = field(default_factory=list)


class _Supervision:
    """The poll loop and its checks; the state (``nodes``, ``router``, ``progress``,
    ``silence``, ...) is `stare.services.launcher.run.Launcher`'s."""

    nodes: dict[str, _Running]
    router: _Running | None
    progress: Progress | None
    silence: Silence

    def _router_tick(self, now: float) -> int | None:
        """Restart the router when it exits (see `run`); a status to stop."""
        r = self.router
        if r is None:
            return None
        if r.restart_at is not None:
            if now >= r.restart_at:
                self.say("launcher", f"restarting the router ({r.restarts}/"
                                     f"{self.max_restarts})")
                self._start(r)
            return None
        if r.down_since is not None:
            if r.proc.poll() is None and port_accepts(self.router_port):
                outage = now - r.down_since
                self.outages.append(outage)
                r.down_since = None
                self._watch_from = now
                self.say("launcher", f"the router is back after {outage:.1f} s")
                return None
        rc = r.proc.poll()
        if rc is None:
            return None
        r.exits.append(rc)
        if r.down_since is None:
            r.down_since = now
        return self._restart_later(r, "the router", rc, now)

    def _restart_later(self, run: _Running, name: str, rc: int, now: float) -> int | None:
        """Schedule the restart of a process that exited with ``rc``, with exponential
        backoff (0.5 s doubling, at most 10 s); 1 when its restarts are used up."""
        if run.restarts >= self.max_restarts:
            self.say("launcher", f"{name} exited with {rc} after {run.restarts} "
                                 "restart(s): giving up")
            return 1
        delay = min(10.0, 0.5 * 2 ** run.restarts)
        run.restarts += 1
        run.restart_at = now + delay
        self.say("launcher", f"{name} exited with {rc}; restart in {delay:g} s")
        return None

    def _outage_tick(self, now: float) -> None:
        """`watch.Silence`: every node silent at once is the router gone."""
        if self.progress is None:
            return
        armed = sum(1 for r in self.nodes.values() if r.proc is not None
                    and r.proc.poll() is None and self.progress.beat(r.proc.pid) is not None)
        line = self.silence.tick(now, self.progress.newest_beat, armed)
        if line is not None:
            self.say("launcher", line)
            if self.silence.since is None:  # it ended: hang checks count from now
                self._watch_from = now

    def _check_hung(self, name: str, run: _Running, now: float) -> None:
        """SIGKILL a live node whose heartbeats stopped while others' kept coming (it is
        then restarted)."""
        router_down = self.router is not None and self.router.down_since is not None
        if (self.progress is None or router_down or run.proc is None
                or not self.silence.others_beat(now, self.progress.newest_beat)):
            return  # nobody's heartbeats come: `_outage_tick` decides
        beat = self.progress.beat(run.proc.pid)
        if beat is None:  # not armed before the first heartbeat: start-up is not timed
            return
        # Silence on the clock of the others' heartbeats: while the router is frozen none
        # comes, so no node's silence grows and none is taken for hung.
        silent = self.progress.newest_beat - max(beat.at, self._watch_from)
        if silent > self.hang_timeout:
            run.hangs += 1
            step = "none yet" if beat.step is None else beat.step
            self.say("launcher", f"{name} is alive but hung: no heartbeat for "
                                 f"{now - beat.at:.1f} s while the others' kept coming "
                                 f"(last step {step}); killing it")
            _signal_group(run.proc, signal.SIGKILL)

    def _supervise(self) -> int:
        source = self.pipeline.source
        while not self._stop.wait(POLL_S):
            now = time.monotonic()
            status = self._router_tick(now)
            if status is not None:
                return status
            if self.progress is not None:
                self.progress.poll()
                self._outage_tick(now)
            for name, run in self.nodes.items():
                if run.done:
                    continue
                if run.restart_at is not None:
                    if now >= run.restart_at:
                        self.say("launcher", f"restarting {name} ({run.restarts}/"
                                             f"{self.max_restarts})")
                        self._start(run)
                    continue
                rc = run.proc.poll() if run.proc is not None else None
                if rc is None:
                    if self.hang_timeout:
                        self._check_hung(name, run, now)
                    continue
                if rc != 0:
                    run.exits.append(rc)
                if rc == 0:
                    run.done = True
                    if name == source:
                        self.say("launcher", f"{name} finished: end of stream")
                        return 0
                    self.say("launcher", f"{name} exited 0")
                    continue
                if rc == 2:
                    self.say("launcher", f"{name} exited with 2 (bad settings): stopping")
                    return 2
                if self._restart_later(run, name, rc, now) is not None:
                    return 1
        signum = self._signal
        if signum is not None:
            self.say("launcher", f"{signal.Signals(signum).name}: stopping")
            return 128 + signum
        return 0


def _signal_group(proc: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _terminate(runs: Sequence[_Running], grace: float,
               graces: Mapping[str, float] = {}) -> None:
    """SIGTERM every live process of ``runs`` at once; SIGKILL what still runs ``grace``
    s later (``graces``: longer ones by node name)."""
    live = [r for r in runs if r.proc is not None and r.proc.poll() is None]
    for run in live:
        _signal_group(run.proc, signal.SIGTERM)
    start = time.monotonic()
    for run in sorted(live, key=lambda r: graces.get(r.name, grace)):
        proc = run.proc
        try:
            proc.wait(max(0.0, start + graces.get(run.name, grace) - time.monotonic()))
        except subprocess.TimeoutExpired:
            _signal_group(proc, signal.SIGKILL)
            proc.wait(1.0)

