"""Run a pipeline: a router and one OS process per node (``stare run PIPELINE.yaml``).

* Starts ``python -m services.router`` on a free loopback port (unless ``connect`` names
  an existing router) and waits until it accepts connections.
* Starts every node as ``python -m services.SERVICE --connect ROUTER <parameters as
  flags>`` in its own process group; each output line (stdout and stderr) is printed
  prefixed with the node id.
* A node that exits non-zero is restarted after a back-off of 0.5 s, 1 s, 2 s, ... (at
  most 10 s), at most ``max_restarts`` times; then the run fails (status 1). Exit status
  2 (bad settings) is not retried: the run fails with 2.
* The run ends when the source node exits 0 (end of stream): status 0.
* SIGINT/SIGTERM (and any other way out) stop everything: SIGTERM to every process, then
  SIGKILL to whatever is still running 4 s later, the router last; status 128 + signal.

The parameters are validated before anything starts (`services.pipeline`).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from .pipeline import Node, Pipeline, node_argv

ROOT = Path(__file__).resolve().parents[1]
STOP_GRACE_S = 4.0
ROUTER_GRACE_S = 1.0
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
    readers: list[threading.Thread] = field(default_factory=list)


class Launcher:
    """See the module docstring; ``out`` receives the prefixed output lines."""

    def __init__(self, pipeline: Pipeline, *, connect: str | None = None,
                 max_restarts: int = 3, out: IO[str] | None = None,
                 python: str = sys.executable, env: dict[str, str] | None = None) -> None:
        self.pipeline = pipeline
        self.connect = connect
        self.max_restarts = max_restarts
        self.out = sys.stdout if out is None else out
        self.python = python
        base = dict(os.environ if env is None else env)
        base["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), base.get("PYTHONPATH")]))
        base["PYTHONUNBUFFERED"] = "1"
        self.env = base
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._signal: int | None = None
        self.router: _Running | None = None
        self.nodes: dict[str, _Running] = {}
        self.width = max(len(n.id) for n in pipeline.nodes)

    # --- output -------------------------------------------------------------------------

    def say(self, name: str, line: str) -> None:
        with self._lock:
            try:
                self.out.write(f"{name:<{self.width}} | {line.rstrip()}\n")
                self.out.flush()
            except (ValueError, OSError):  # closed output: keep running
                pass

    def _pump(self, name: str, stream: IO[str]) -> None:
        for line in stream:
            self.say(name, line)
        stream.close()

    def _start(self, run: _Running) -> None:
        run.proc = subprocess.Popen(
            run.argv, env=self.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, text=True, errors="replace", start_new_session=True)
        reader = threading.Thread(target=self._pump, args=(run.name, run.proc.stdout),
                                  daemon=True)
        reader.start()
        run.readers.append(reader)
        run.restart_at = None

    # --- lifecycle ----------------------------------------------------------------------

    def _on_signal(self, signum: int, _frame) -> None:
        self._signal = signum
        self._stop.set()

    def stop(self) -> None:
        self._stop.set()

    def run(self) -> int:
        """Start everything, supervise, stop everything; the exit status."""
        old = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                old[sig] = signal.signal(sig, self._on_signal)
        try:
            endpoint = self.connect or self._start_router()
            if endpoint is None:
                return 1
            for node in self.pipeline.nodes:
                run = _Running(node.id, self._node_argv(node, endpoint))
                self.nodes[node.id] = run
                self._start(run)
            return self._supervise()
        finally:
            self._stop_all()
            for sig, handler in old.items():
                signal.signal(sig, handler)

    def _node_argv(self, node: Node, endpoint: str) -> list[str]:
        return [self.python, "-m", node.module, "--connect", endpoint,
                *node_argv(node, self.pipeline.camera)]

    def _start_router(self) -> str | None:
        port = free_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        self.router = _Running("router", [self.python, "-m", "services.router",
                                          "--listen", endpoint])
        self._start(self.router)
        deadline = time.monotonic() + 10.0
        while not port_accepts(port):
            if self.router.proc is not None and self.router.proc.poll() is not None:
                self.say("launcher", f"the router exited with {self.router.proc.returncode}")
                return None
            if time.monotonic() > deadline or self._stop.is_set():
                self.say("launcher", f"the router did not listen on {endpoint} within 10 s")
                return None
            time.sleep(0.02)
        self.say("launcher", f"router on {endpoint}")
        return endpoint

    def _supervise(self) -> int:
        source = self.pipeline.source
        while not self._stop.wait(POLL_S):
            now = time.monotonic()
            if self.router is not None and self.router.proc.poll() is not None:
                self.say("launcher", f"the router exited with {self.router.proc.returncode}")
                return 1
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
                    continue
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
                if run.restarts >= self.max_restarts:
                    self.say("launcher", f"{name} exited with {rc} after {run.restarts} "
                                         "restart(s): giving up")
                    return 1
                delay = min(10.0, 0.5 * 2 ** run.restarts)
                run.restarts += 1
                run.restart_at = now + delay
                self.say("launcher", f"{name} exited with {rc}; restart in {delay:g} s")
        signum = self._signal
        if signum is not None:
            self.say("launcher", f"{signal.Signals(signum).name}: stopping")
            return 128 + signum
        return 0

    def _stop_all(self) -> None:
        procs = [r for r in self.nodes.values() if r.proc is not None]
        _terminate(procs, STOP_GRACE_S)
        if self.router is not None and self.router.proc is not None:
            _terminate([self.router], ROUTER_GRACE_S)
        for run in [*procs, *([self.router] if self.router else [])]:
            for reader in run.readers:
                reader.join(1.0)


def _signal_group(proc: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _terminate(runs: Sequence[_Running], grace: float) -> None:
    live = [r.proc for r in runs if r.proc is not None and r.proc.poll() is None]
    for proc in live:
        _signal_group(proc, signal.SIGTERM)
    deadline = time.monotonic() + grace
    for proc in live:
        try:
            proc.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            _signal_group(proc, signal.SIGKILL)
            proc.wait(1.0)


def launch(pipeline: Pipeline, **options) -> int:
    """``Launcher(pipeline, **options).run()``."""
    return Launcher(pipeline, **options).run()
