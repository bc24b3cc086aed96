"""Real Zenoh processes on loopback for tests: a router fixture and helpers.

Import the fixtures into a test module (``from zenoh_fixtures import router, zsession``).
Only 127.0.0.1 endpoints are used; every process is terminated (SIGTERM, then kill after
5 s) and every session closed, so no test leaves anything running.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from stare.services.launcher.run import free_port, port_accepts  # noqa: F401 - tests import them from here

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent


def child_env(**extra: str) -> dict[str, str]:
    """The environment for child processes: no STARE_*/RUST_LOG/ZENOH_* leaking in from
    the developer's shell, the source tree importable."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("STARE_", "ZENOH_")) and k != "RUST_LOG"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env


def wait_for(predicate: Callable[[], object], timeout: float, what: str,
             interval: float = 0.02) -> object:
    """Poll ``predicate`` until it returns something truthy; fail the test after
    ``timeout`` seconds saying ``what`` was awaited."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for {what}")
        time.sleep(interval)


def stop_process(proc: subprocess.Popen, timeout: float = 5.0) -> int:
    """SIGTERM, wait up to ``timeout`` s, else SIGKILL; the exit status."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.returncode


def start_router(port: int) -> subprocess.Popen:
    """``stare router --listen tcp/127.0.0.1:<port>`` as a subprocess, once it accepts."""
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "stare", "router", "--listen", endpoint],
        cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 10
    while not port_accepts(port):
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"stare router exited with {proc.returncode}:\n{out}\n{err}")
        if time.monotonic() > deadline:
            stop_process(proc)
            pytest.fail(f"stare router did not listen on {endpoint} within 10 s")
        time.sleep(0.02)
    return proc


@pytest.fixture(scope="module")
def router() -> Iterator[str]:
    """A running ``stare router`` on a free loopback port; yields its endpoint."""
    port = free_port()
    proc = start_router(port)
    try:
        yield f"tcp/127.0.0.1:{port}"
    finally:
        stop_process(proc)
        proc.communicate()


@pytest.fixture(scope="module")
def zsession(router: str):
    """A client session of the test process connected to `router` (closed afterwards)."""
    from stare.services.runtime.config import SessionConfig
    from stare.services.runtime.session import open_session

    with open_session(SessionConfig(connect=(router,), connect_timeout=5.0)) as session:
        yield session
