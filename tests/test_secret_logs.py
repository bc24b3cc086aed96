"""No secret in zenoh's logs, whatever RUST_LOG says (`capped_rust_log`).

zenoh 1.10 dumps its session config, the usrpwd password in plain text, at debug level.
Each case opens a real session in a child process with a password file and RUST_LOG at
debug or trace, and looks for the password in everything the child printed; the control
case (the raw zenoh call, without the cap) shows the check would see the leak."""

from __future__ import annotations

import subprocess
import sys

import pytest
from zenoh_fixtures import ROOT, child_env

from stare.services.launcher.run import Launcher
from stare.services.runtime.shell import CONFIG_LOG_TARGET, capped_rust_log

SCRIPT = """
import sys
from stare.services.runtime.config import SessionConfig
from stare.services.runtime.session import open_session
if sys.argv[1] == "stare":
    from stare.services.runtime.shell import configure_logging
    configure_logging("info")
else:  # the control: zenoh's own call on the raw RUST_LOG
    import zenoh
    zenoh.try_init_log_from_env()
config = SessionConfig(mode="peer", listen=("tcp/127.0.0.1:0",), scouting=False,
                       user="alice", password_file=sys.argv[2])
open_session(config).close()
print("opened")
"""


def _run(tmp_path, how: str, rust_log: str) -> str:
    password = tmp_path / "alice.password"
    password.write_text("S3cret-in-the-file\n")
    password.chmod(0o600)
    run = subprocess.run([sys.executable, "-c", SCRIPT, how, str(password)], cwd=ROOT,
                         env=child_env(RUST_LOG=rust_log), capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0 and "opened" in run.stdout, run.stdout + run.stderr
    return run.stdout + run.stderr


def test_the_control_shows_zenoh_logging_the_password(tmp_path):
    assert "S3cret-in-the-file" in _run(tmp_path, "raw", "debug")


@pytest.mark.parametrize("rust_log", ["debug", "trace", "zenoh=trace",
                                      f"info,{CONFIG_LOG_TARGET}=trace",
                                      "warn,zenoh::api=debug,zenoh::net=trace"])
def test_a_stare_process_never_logs_the_password(tmp_path, rust_log):
    out = _run(tmp_path, "stare", rust_log)
    assert "S3cret-in-the-file" not in out
    if "trace" in rust_log and "zenoh::net" in rust_log:
        assert "TRACE" in out  # the rest of what was asked for is still logged


def test_the_cap_keeps_every_other_directive():
    assert capped_rust_log("debug") == f"debug,{CONFIG_LOG_TARGET}=info"
    assert capped_rust_log(f"zenoh=trace, {CONFIG_LOG_TARGET}=trace,x[span]=trace") == (
        f"zenoh=trace,{CONFIG_LOG_TARGET}=info")


def test_stare_run_children_get_the_capped_variable(monkeypatch):
    monkeypatch.setenv("RUST_LOG", "debug")
    from stare.services.pipeline import load_pipeline

    launcher = Launcher(load_pipeline(ROOT / "pipelines" / "virat-annotations.yaml"))
    assert launcher.env["RUST_LOG"] == f"debug,{CONFIG_LOG_TARGET}=info"
