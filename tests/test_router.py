"""``stare router`` and ``stare status`` as real processes on loopback."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import zenoh_fixtures
from zenoh_fixtures import (
    ROOT,
    child_env,
    free_port,
    start_router,
    stop_process,
    wait_for,
)

from stare.schemas import codec, keys
from stare.schemas.messages import StepTracks
from stare.services.runtime.config import SessionConfig

# The shared fixtures: a real `stare router` and a client session of this process.
router = zenoh_fixtures.router
zsession = zenoh_fixtures.zsession


def stare(*args: str, timeout: float = 20) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "stare", *args], cwd=ROOT, env=child_env(),
                          capture_output=True, text=True, timeout=timeout)


def test_router_prints_endpoint_and_stops_on_sigterm():
    port = free_port()
    proc = start_router(port)
    try:
        line = proc.stdout.readline()
        assert line.strip() == f"listening on tcp/127.0.0.1:{port}"
        start = time.monotonic()
        code = stop_process(proc)
        assert code == 0 and time.monotonic() - start < 2.0
    finally:
        stop_process(proc)
        _, err = proc.communicate()
    assert "Traceback" not in err


def test_second_router_on_the_same_port_fails_clearly(router):
    result = stare("router", "--listen", router, timeout=10)
    assert result.returncode == 1
    assert "Address already in use" in result.stderr and "Traceback" not in result.stderr


def test_python_m_services_router_and_bad_settings():
    result = subprocess.run([sys.executable, "-m", "stare.services.router", "--listen-port", "1"],
                            cwd=ROOT, env=child_env(), capture_output=True, text=True,
                            timeout=20)
    assert result.returncode == 2
    assert "unknown argument '--listen-port'" in result.stderr and "--listen" in result.stderr
    result = stare("router", "--connect-timeout", "-1")
    assert result.returncode == 2 and "connect_timeout" in result.stderr


def test_router_routes_between_clients(router, zsession):
    from stare.services.runtime.session import open_session

    got: list[StepTracks] = []
    sub = zsession.declare_subscriber(
        keys.tracks("routed"), lambda s: got.append(codec.decode(s.payload, StepTracks)))
    try:
        with open_session(SessionConfig(connect=(router,))) as other:
            msg = StepTracks(camera_id="routed", step=4, t_ns=time.time_ns(), frame_start=0,
                             frame_end=1, tracks=[])

            def delivered():
                other.put(keys.tracks("routed"), codec.encode(msg))
                return got

            wait_for(delivered, 5, "a sample routed through the router", interval=0.1)
        assert got[0] == msg
    finally:
        sub.undeclare()


def test_status_without_router_says_so():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    result = stare("status", "--connect", endpoint, "--connect-timeout", "0.2")
    assert result.returncode == 1
    assert f"no Zenoh router reachable at {endpoint}" in result.stderr
    assert "stare router" in result.stderr and "Traceback" not in result.stderr


def test_status_lists_a_token_without_heartbeat(router, zsession):
    result = stare("status", "--connect", router, "--timeout", "0.3")
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("no live services")
    token = zsession.liveliness().declare_token(keys.liveliness("bare", "b1"))
    try:
        result = stare("status", "--connect", router, "--timeout", "0.3")
    finally:
        token.undeclare()
    assert result.returncode == 0, result.stderr
    head, row = result.stdout.splitlines()
    assert head.split() == ["SERVICE", "INSTANCE", "STEP", "PID", "HEARTBEAT"]
    assert row.split() == ["bare", "b1", "-", "-", "none"]


def test_status_waits_for_a_service_and_says_which_one_never_came(router, zsession):
    from stare.schemas.messages import Heartbeat

    token = zsession.liveliness().declare_token(keys.liveliness("late", "l1"))
    beat = Heartbeat(service="late", instance="l1", t_ns=time.time_ns(), step=3, pid=7)

    def beating() -> None:  # the service's heartbeat starts a little after its token
        time.sleep(0.5)
        while not stop.is_set():
            zsession.put(keys.heartbeat("late", "l1"), codec.encode(beat))
            stop.wait(0.1)

    stop = threading.Event()
    thread = threading.Thread(target=beating, daemon=True)
    thread.start()
    try:
        result = stare("status", "--connect", router, "--timeout", "0.3",
                       "--wait-for", "late", "--wait-timeout", "60")
        missing = stare("status", "--connect", router, "--timeout", "0.3",
                        "--wait-for", "late", "--wait-for", "nobody", "--wait-timeout", "0.5")
    finally:
        stop.set()
        thread.join()
        token.undeclare()
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[1].split()[:3] == ["late", "l1", "3"]
    assert missing.returncode == 1
    assert "not live after 0.5 s: nobody" in missing.stderr, missing.stderr


def test_importing_stare_does_not_import_zenoh():
    # The library and the CLI's start-up stay free of the I/O stacks; every stare module
    # is imported, and none may pull in zenoh, mcap or rerun.
    # (tests/test_layers.py checks the library's imports statically; this checks what
    # importing actually loads, the CLI included.)
    code = ("import sys, pkgutil, importlib, stare\n"
            "for m in pkgutil.walk_packages(stare.__path__, 'stare.'):\n"
            "    if not m.name.endswith('__main__'): importlib.import_module(m.name)\n"
            "bad = [n for n in ('zenoh', 'mcap', 'rerun') if n in sys.modules]\n"
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=child_env(), check=True,
                   timeout=20)
