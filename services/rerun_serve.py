"""Serving a rerun stream on one address only (``--serve`` of the live and offline viewers).

rerun-sdk 0.41's ``serve_grpc`` and ``serve_web_viewer`` bind every interface (0.0.0.0)
and take no address: ``--serve`` would hand camera pixels to anyone on the network,
without authentication. Here the gRPC server is the SDK's `GrpcServerSink`, which takes
``bind_ip``, and the web viewer (static HTML and Wasm; the data comes over gRPC) is a
child ``rerun --serve-web --bind HOST URL`` process, the CLI's way to bind the same
address. The default is 127.0.0.1; another address must be asked for (``--bind``).
"""

from __future__ import annotations

import ipaddress
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from urllib.parse import quote

DEFAULT_BIND = "127.0.0.1"
START_TIMEOUT = 30.0  # seconds for the web viewer to listen


def check_bind(text: str) -> str:
    """``text`` if it is an IP address to listen on; ValueError otherwise."""
    try:
        ipaddress.ip_address(text)
    except ValueError:
        raise ValueError(f"--bind {text!r}: not an IP address (127.0.0.1 for this machine "
                         "only, 0.0.0.0 for every interface)") from None
    return text


def _url_host(bind: str) -> str:
    """Where a browser on this machine reaches a server bound to ``bind``."""
    address = ipaddress.ip_address(bind)
    if address.is_unspecified:
        return "127.0.0.1" if address.version == 4 else "[::1]"
    return bind if address.version == 4 else f"[{bind}]"


@dataclass
class Served:
    grpc: str
    web: str
    process: subprocess.Popen

    def urls(self) -> list[str]:
        return [f"gRPC: {self.grpc}", f"web viewer: {self.web}"]

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


def rerun_binary() -> str:
    """The rerun CLI itself, not ``python -m rerun`` (a wrapper that runs it as its own
    child, which a terminate of the wrapper would leave listening)."""
    import os
    from pathlib import Path

    import rerun_cli

    override = os.environ.get("RERUN_CLI_PATH")
    path = Path(override) if override else Path(rerun_cli.__file__).parent / "rerun"
    if sys.platform.startswith("win") and path.suffix != ".exe":
        path = path.with_suffix(".exe")
    if not path.exists():
        raise RuntimeError(f"no rerun CLI at {path} (reinstall rerun-sdk)")
    return str(path)


def _die_with_parent() -> None:
    """In the child, before exec (Linux): SIGTERM when the viewer process dies, even by
    SIGKILL, so no web viewer is left listening behind it."""
    import ctypes
    import signal

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _wait_listening(process: subprocess.Popen, host: str, port: int, log) -> None:
    deadline = time.monotonic() + START_TIMEOUT
    while time.monotonic() < deadline:
        if process.poll() is not None:
            log.seek(0)
            tail = log.read().decode("utf-8", "replace").strip().splitlines()[-3:]
            raise RuntimeError(f"the rerun web viewer exited with {process.returncode} "
                               f"(port {port} in use?): {' / '.join(tail)}")
        with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
            s.settimeout(0.5)
            if s.connect_ex((host.strip("[]"), port)) == 0:
                return
        time.sleep(0.05)
    process.kill()
    raise RuntimeError(f"the rerun web viewer did not listen on port {port} within "
                       f"{START_TIMEOUT:.0f} s")


def serve_rerun(rec, *, bind: str, grpc_port: int, web_port: int, default_blueprint,
                open_browser: bool = False, server_memory_limit: str = "1GiB",
                newest_first: bool = False) -> Served:
    """Serve ``rec`` over gRPC on ``bind``:``grpc_port`` and the web viewer on
    ``bind``:``web_port``; `Served.close` stops the web viewer. The server keeps up to
    ``server_memory_limit`` of history for viewers that join later, and sends them the
    newest first when ``newest_first``."""
    import rerun as rr

    sink = rr.GrpcServerSink(bind_ip=check_bind(bind), port=grpc_port,
                             server_memory_limit=server_memory_limit,
                             newest_first=newest_first)
    rec.set_sinks(sink)
    rec.send_blueprint(default_blueprint, make_active=False, make_default=True)
    host = _url_host(bind)
    grpc = f"rerun+http://{host}:{grpc_port}/proxy"
    log = tempfile.TemporaryFile()
    process = subprocess.Popen(
        [rerun_binary(), "--serve-web", "--bind", bind,
         "--web-viewer-port", str(web_port), grpc],
        stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
        preexec_fn=_die_with_parent if sys.platform == "linux" else None)
    try:
        _wait_listening(process, host, web_port, log)
    finally:
        log.close()
    web = f"http://{host}:{web_port}/?url={quote(grpc, safe='')}"
    if open_browser:
        import webbrowser

        webbrowser.open(web)
    return Served(grpc, web, process)
