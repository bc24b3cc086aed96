"""A service started with no network flags finds `stare router` on its well-known endpoint."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from zenoh_fixtures import ROOT, child_env, port_accepts, stop_process, wait_for

from stare.services.attention import AttentionConfig
from stare.services.router import RouterConfig
from stare.services.runtime.config import DEFAULT_ROUTER, SessionConfig
from stare.services.runtime.session import zenoh_config

PORT = int(DEFAULT_ROUTER.rsplit(":", 1)[1])


def test_a_service_connects_to_the_local_router_unless_told_otherwise():
    config = AttentionConfig()
    assert config.endpoints == (DEFAULT_ROUTER,) and config.session_mode == "client"
    assert json.loads(zenoh_config(config).get_json("connect/endpoints")) == [DEFAULT_ROUTER]
    given = AttentionConfig(connect=("tcp/127.0.0.1:9",))
    assert given.endpoints == ("tcp/127.0.0.1:9",)
    for alone in (AttentionConfig(listen=("tcp/127.0.0.1:0",)), AttentionConfig(mode="peer")):
        assert alone.endpoints == () and alone.session_mode == "peer"
    # The router and other plain sessions do not connect anywhere by themselves.
    assert RouterConfig().endpoints == () and SessionConfig().endpoints == ()


def test_a_service_without_flags_is_seen_by_stare_status(tmp_path):
    if port_accepts(PORT):
        pytest.skip(f"something already listens on {DEFAULT_ROUTER}, the default router port")
    env = child_env()
    log = tmp_path / "attention.log"
    router = subprocess.Popen([sys.executable, "-m", "stare", "router"], cwd=ROOT, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    service = None
    try:
        wait_for(lambda: port_accepts(PORT), 10, f"stare router on {DEFAULT_ROUTER}")
        with log.open("w") as out:
            service = subprocess.Popen([sys.executable, "-m", "stare.services.attention"],
                                       cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)

        def listed():
            status = subprocess.run([sys.executable, "-m", "stare", "status", "--json"],
                                    cwd=ROOT, env=env, capture_output=True, text=True,
                                    timeout=30)
            if status.returncode != 0:
                return None
            return [r for r in json.loads(status.stdout) if r["service"] == "attention"]

        rows = wait_for(listed, 20, "the attention service in `stare status`", interval=0.2)
        assert rows[0]["pid"] == service.pid
    finally:
        if service is not None:
            assert stop_process(service) == 0, log.read_text()
            assert f"connected to {DEFAULT_ROUTER}" in log.read_text(), log.read_text()
        stop_process(router)


def test_a_service_that_reaches_no_router_says_what_to_do():
    if port_accepts(PORT):
        pytest.skip(f"something already listens on {DEFAULT_ROUTER}, the default router port")
    done = subprocess.run([sys.executable, "-m", "stare.services.attention",
                           "--connect-timeout", "0.5"], cwd=ROOT, env=child_env(),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 1
    assert f"no Zenoh router reachable at {DEFAULT_ROUTER}" in done.stderr, done.stderr
    assert "start `stare router`, or give --connect ENDPOINT" in done.stderr
