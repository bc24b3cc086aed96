"""``--serve`` listens on 127.0.0.1 unless asked otherwise (`stare.services.rerun_serve`).

The listening sockets are read from /proc/net/tcp (Linux): the local address of each
port tells which interface it was bound to, whatever the machine's other interfaces."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest
from test_recording import _write
from zenoh_fixtures import ROOT, child_env, free_port, wait_for

from stare.services.rerun_serve import _url_host, check_bind

pytestmark = pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="Linux only")

LISTEN = "0A"


def listening(port: int) -> set[str]:
    """The IPv4 addresses listening on ``port`` (dotted), from /proc/net/tcp."""
    found = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        address, hexport = local.split(":")
        if state == LISTEN and int(hexport, 16) == port:
            found.add(".".join(str(int(address[i:i + 2], 16)) for i in (6, 4, 2, 0)))
    return found


def _serve(path, grpc: int, web: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "stare", "view", str(path), "--serve", "--grpc-port",
         str(grpc), "--web-port", str(web), *extra],
        cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)


def _ready(proc: subprocess.Popen) -> list[str]:
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if "serving until Ctrl-C" in line:
            return lines
    pytest.fail("stare view --serve ended early:\n" + "".join(lines))


def test_view_serve_binds_loopback_by_default(tmp_path):
    path = tmp_path / "a.mcap"
    _write(path, 9)
    grpc, web = free_port(), free_port()
    proc = _serve(path, grpc, web)
    try:
        lines = _ready(proc)
        assert listening(grpc) == {"127.0.0.1"} and listening(web) == {"127.0.0.1"}
        assert any(f"http://127.0.0.1:{web}/?url=" in line for line in lines)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
    assert proc.returncode == 0
    # the web viewer child went with it
    wait_for(lambda: not listening(web), 10, "the web viewer to stop")


def test_view_serve_binds_every_interface_only_when_asked(tmp_path):
    path = tmp_path / "a.mcap"
    _write(path, 9)
    grpc, web = free_port(), free_port()
    proc = _serve(path, grpc, web, "--bind", "0.0.0.0")
    try:
        _ready(proc)
        assert listening(grpc) == {"0.0.0.0"} and listening(web) == {"0.0.0.0"}
    finally:
        proc.send_signal(signal.SIGTERM)  # handled like Ctrl-C: the child is stopped too
        proc.communicate(timeout=30)
    wait_for(lambda: not listening(web), 10, "the web viewer to stop")


def test_bind_addresses_are_checked():
    assert check_bind("127.0.0.1") == "127.0.0.1"
    assert _url_host("0.0.0.0") == "127.0.0.1" and _url_host("::") == "[::1]"
    with pytest.raises(ValueError, match="not an IP address"):
        check_bind("localhost; rm")
    from stare.cli.main import main

    assert main(["view", "x.mcap", "--serve", "--bind", "nowhere"]) == 2


def test_the_live_viewer_refuses_a_bad_bind():
    from stare.services.runtime.config import ConfigError, load_config
    from stare.services.viewer import ViewerConfig

    assert load_config(ViewerConfig, ["--serve"], {}).bind == "127.0.0.1"
    with pytest.raises((ConfigError, ValueError), match="not an IP address"):
        load_config(ViewerConfig, ["--serve", "--bind", "example.org"], {})
