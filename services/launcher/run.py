"""Run a pipeline: a router and one OS process per node (``stare run PIPELINE.yaml``).

* Starts ``python -m stare.services.router`` on a free loopback port (unless ``connect`` names
  an existing router) and waits until it accepts connections.
* Starts every node as ``python -m stare.services.SERVICE --connect ROUTER <parameters as
  flags>`` in its own process group (with the pipeline's ``security:`` section, the
  router gets ``--security PIPELINE`` and listens on ``tls/`` when it has ``tls``, and
  each node its ``--user``/``--password-file``/``--tls-*`` flags); a node whose
  parameters name its own ``connect`` router gets that instead. Each output line
  (stdout and stderr) is printed prefixed with the node id.
* A node that exits non-zero is restarted after a back-off of 0.5 s, 1 s, 2 s, ... (at
  most 10 s), at most ``max_restarts`` times; then the run fails (status 1). Exit status
  2 (bad settings) is not retried: the run fails with 2.
* The run ends when the source node exits 0 (end of stream): status 0.
* The router this launcher started is restarted the same way (same endpoint, same
  back-off and limit) when it exits: the services' client sessions reconnect by
  themselves, so a router restart costs the outage and no more.
* Hung nodes (``hang_timeout`` s, ``--hang-timeout``; 0: off): a node whose process is
  alive but whose `Heartbeat` (published by its loop every ``heartbeat_interval``, idle
  or not, see `stare.services.runtime.shell`) has not arrived for ``hang_timeout`` s is SIGKILLed
  and restarted like a crashed one (logged with its last step). The watch starts at the
  node's first heartbeat (start-up, such as loading a clip, is not timed) and pauses
  while the router is down. A node is hung only when other nodes' heartbeats kept coming
  for ``hang_timeout`` s after its last (so a pipeline of one node is never taken for
  hung): when none has come from any of two or more live nodes for ``ALL_SILENT_S`` (a
  frozen router, a cut network), the launcher says the router is unreachable, kills
  nobody, waits for heartbeats to come back and reports the silence.
* At the end (every node stopped first, so that each sends its final counts; SIGKILL
  after 4 s, after 15 s for a recorder, which may still be writing what was sent to it:
  `stare.services.recorder_drain`) a report
  says what was lost: restarts and hangs per node, router outages and silences, every
  consumer's missed, doubled and refused messages per stream and publisher, with when
  and up to which step (`stare.services.launcher.report`), and the tracks that ended
  ``reinitialised`` (their parser state was lost). "nothing lost" only when every node's
  final counts prove it; a run that reached its end of stream but lost messages exits
  with status 3 (``LOST_STATUS``).
* SIGINT/SIGTERM (and any other way out) stop everything: SIGTERM to every process, then
  SIGKILL to whatever is still running 4 s later, the router last; status 128 + signal.

The parameters are validated before anything starts (`stare.services.pipeline`). The poll
loop, its restart and hang checks and the process handling are
`stare.services.launcher.supervise`; the end-of-run report is `stare.services.launcher.report`.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO

from stare.services.launcher.report import _RunReport

# The supervision's names stay importable from here.
from stare.services.launcher.supervise import (  # noqa: F401
    POLL_S,
    _Running,
    _signal_group,
    _Supervision,
    _terminate,
    free_port,
    port_accepts,
)
from stare.services.pipeline import Node, Pipeline, node_argv

ROOT = Path(__file__).resolve().parents[2]
STOP_GRACE_S = 4.0
ROUTER_GRACE_S = 1.0
#: A recorder's stop grace: it may still be writing what was sent to it before the stop
#: (a slow disk behind a lossless recording; `stare.services.recorder_drain`).
RECORDER_GRACE_S = 15.0
HANG_TIMEOUT_S = 60.0
WATCH_CONNECT_S = 3.0
#: No heartbeat from any node for this long: the router is unreachable (`_outage_tick`).
ALL_SILENT_S = 4.0
#: The exit status of a run that reached its end of stream but lost messages.
LOST_STATUS = 3


class Launcher(_Supervision, _RunReport):
    """See the module docstring; ``out`` receives the prefixed output lines."""

    def __init__(self, pipeline: Pipeline, *, connect: str | None = None,
                 max_restarts: int = 3, out: IO[str] | None = None,
                 python: str = sys.executable, env: dict[str, str] | None = None,
                 hang_timeout: float = HANG_TIMEOUT_S) -> None:
        if not hang_timeout >= 0:
            raise ValueError(f"hang_timeout must be >= 0 (0: off), got {hang_timeout}")
        self.pipeline = pipeline
        self.hang_timeout = hang_timeout
        self.progress = None  # watch.Progress once the router is up
        self.outages: list[float] = []
        self._watch_from = 0.0  # hang checks count from here (the router's last return)
        self._started_ns = time.time_ns()  # this run's processes have later epochs
        from stare.services.launcher.watch import Silence

        self.silence = Silence(min(ALL_SILENT_S, hang_timeout * 0.75) if hang_timeout
                               else ALL_SILENT_S)
        self.router_port = 0
        self._closing = False
        self._watch_thread: threading.Thread | None = None
        self.connect = connect
        self.max_restarts = max_restarts
        self.out = sys.stdout if out is None else out
        self.python = python
        base = dict(os.environ if env is None else env)
        base["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), base.get("PYTHONPATH")]))
        base["PYTHONUNBUFFERED"] = "1"
        if base.get("RUST_LOG", "").strip():  # children log into the run log: no secrets
            from stare.services.runtime.shell import capped_rust_log

            base["RUST_LOG"] = capped_rust_log(base["RUST_LOG"])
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
            self._watch(endpoint)
            for node in self.pipeline.nodes:
                run = _Running(node.id, self._node_argv(node, endpoint))
                self.nodes[node.id] = run
                self._start(run)
            status = self._supervise()
            self._stop_nodes()  # each sends its final counts as it stops
            lost = self._report()
            self._summary()
            if lost and status == 0:
                self.say("launcher", "exit status 3: the run finished but lost messages "
                                     "(see the report)")
                return LOST_STATUS
            return status
        finally:
            self._stop_all()
            if self._watch_thread is not None:  # Zenoh must not be mid-open at exit
                self._watch_thread.join(WATCH_CONNECT_S + 1.0)
            with self._lock:
                self._closing = True
                progress, self.progress = self.progress, None
            if progress is not None:
                progress.close()
            for sig, handler in old.items():
                signal.signal(sig, handler)

    def _node_argv(self, node: Node, endpoint: str) -> list[str]:
        # credentials and certificates: stare.services.runtime.security
        security = self.pipeline.security
        # A node with its own `connect` parameter meets the others through that router
        # (several hosts: one router each, connected to each other).
        connect = [] if node.parameters.get("connect") else ["--connect", endpoint]
        return [self.python, "-m", node.module, *connect,
                *(security.node_argv(node.id) if security else ()),
                *node_argv(node, self.pipeline.camera)]

    def _start_router(self) -> str | None:
        port = free_port()
        security = self.pipeline.security  # the router reads the file's security section
        endpoint = f"{security.scheme if security else 'tcp'}/127.0.0.1:{port}"
        self.router = _Running("router", [self.python, "-m", "stare.services.router",
                                          "--listen", endpoint,
                                          *(["--security", self.pipeline.path] if security
                                            else [])])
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
        self.router_port = port
        return endpoint

    def _watch(self, endpoint: str) -> None:
        """Open the watch (`stare.services.launcher.watch`): heartbeats for the hang checks and
        re-initialised tracks for the report; without it, neither. Opened on a thread of
        its own so that an unreachable router does not hold up the nodes' start."""
        from stare.services.runtime.config import ConfigError, SessionConfig, load_config

        security = self.pipeline.security
        # Under access control the watch logs in as a node that may read heartbeats.
        ids = [n.id for n in self.pipeline.nodes]
        who = "recorder" if "recorder" in ids else self.pipeline.source
        argv = ["--connect", endpoint, "--connect-timeout", str(WATCH_CONNECT_S),
                *(security.node_argv(who) if security else ())]
        try:
            config = load_config(SessionConfig, argv, {})
        except ConfigError as exc:
            self.say("launcher", f"no hang detection or lost-track report: {exc}")
            return
        self._watch_thread = threading.Thread(target=self._open_watch, args=(config,),
                                              daemon=True)
        self._watch_thread.start()

    def _open_watch(self, config) -> None:
        from stare.services.launcher.watch import Progress
        from stare.services.runtime.session import SessionError

        try:
            progress = Progress(config, self._started_ns)
        except SessionError as exc:
            self.say("launcher", f"no hang detection or lost-track report (cannot watch "
                                 f"heartbeats): {exc}")
            return
        with self._lock:
            if not self._closing:
                self.progress = progress
                return
        progress.close()  # the run ended while the session was opening

    def _stop_nodes(self) -> None:
        """SIGTERM every node (SIGKILL 4 s later, a recorder 15 s later), the router left
        running."""
        recorders = {n.id: RECORDER_GRACE_S for n in self.pipeline.nodes
                     if n.service == "recorder"}
        _terminate([r for r in self.nodes.values() if r.proc is not None], STOP_GRACE_S,
                   recorders)

    def _stop_all(self) -> None:
        procs = [r for r in self.nodes.values() if r.proc is not None]
        _terminate(procs, STOP_GRACE_S)
        if self.router is not None and self.router.proc is not None:
            _terminate([self.router], ROUTER_GRACE_S)
        for run in [*procs, *([self.router] if self.router else [])]:
            for reader in run.readers:
                reader.join(1.0)


def launch(pipeline: Pipeline, **options) -> int:
    """``Launcher(pipeline, **options).run()``."""
    return Launcher(pipeline, **options).run()
