"""TLS and mutual TLS endpoints on loopback, with throwaway certificates made by the
``openssl`` CLI at test time; and a whole secured pipeline (mTLS + user/password + ACL)
through ``stare run``.
"""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from test_access import start_secure_router, write_secrets
from zenoh_fixtures import ROOT, child_env, free_port, stop_process, wait_for

from stare.schemas import keys
from stare.services.runtime.config import SessionConfig
from stare.services.runtime.session import SessionError, open_session

PIPELINE = ROOT / "pipelines" / "virat-annotations.yaml"
EXAMPLE = ROOT / "pipelines" / "secure-example.yaml"


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=30)


def make_ca(directory: Path, name: str) -> None:
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256",
             "-nodes", "-keyout", f"{name}.key", "-out", f"{name}.pem", "-days", "2",
             "-subj", f"/CN={name}", cwd=directory)


def make_cert(directory: Path, name: str, ca: str) -> None:
    """``name.pem``/``name.key`` signed by ``ca``, valid for 127.0.0.1 and localhost."""
    _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes",
             "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={name}",
             cwd=directory)
    (directory / f"{name}.ext").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
    _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key",
             "-CAcreateserial", "-out", f"{name}.pem", "-days", "2", "-extfile",
             f"{name}.ext", cwd=directory)
    (directory / f"{name}.key").chmod(0o600)


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    """ca (trusted) and rogue-ca; router and node signed by ca, rogue by rogue-ca."""
    if shutil.which("openssl") is None:
        pytest.skip("the openssl CLI is needed to make test certificates")
    out = tmp_path_factory.mktemp("certs")
    make_ca(out, "ca")
    make_ca(out, "rogue-ca")
    make_cert(out, "router", "ca")
    make_cert(out, "node", "ca")
    make_cert(out, "rogue", "rogue-ca")
    make_cert(out, "viewer", "ca")
    return out


def tls_section(certs: Path, mtls: bool = True) -> dict:
    section = {"root_ca_certificate": str(certs / "ca.pem"),
               "listen_certificate": str(certs / "router.pem"),
               "listen_private_key": str(certs / "router.key"),
               "enable_mtls": mtls}
    if mtls:
        section |= {"connect_certificate": str(certs / "node.pem"),
                    "connect_private_key": str(certs / "node.key")}
    return section


@pytest.fixture(scope="module")
def tls_router(certs, tmp_path_factory):
    path = tmp_path_factory.mktemp("tls") / "tls.yaml"
    path.write_text(yaml.safe_dump({"security": {"tls": tls_section(certs)}}))
    endpoint = f"tls/127.0.0.1:{free_port()}"
    proc = start_secure_router(path, endpoint)
    try:
        yield endpoint
    finally:
        stop_process(proc)
        proc.communicate()


def client(endpoint: str, certs: Path, *, ca: str = "ca", cert: str | None = "node",
           timeout: float = 3.0) -> SessionConfig:
    return SessionConfig(
        connect=(endpoint,), connect_timeout=timeout, tls_root_ca=str(certs / f"{ca}.pem"),
        tls_certificate=None if cert is None else str(certs / f"{cert}.pem"),
        tls_private_key=None if cert is None else str(certs / f"{cert}.key"),
        tls_mtls=cert is not None)


def test_the_right_certificates_connect_and_carry_data(tls_router, certs):
    with (open_session(client(tls_router, certs)) as a,
          open_session(client(tls_router, certs)) as b):
        got = []
        sub = b.declare_subscriber(keys.tracks("tls-cam"), lambda s: got.append(s))
        try:
            def routed():
                a.put(keys.tracks("tls-cam"), b"x")
                return got
            wait_for(routed, 5, "a sample over TLS", interval=0.1)
        finally:
            sub.undeclare()


@pytest.mark.parametrize(("ca", "cert", "what"), [
    ("ca", "rogue", "a client certificate from another CA"),
    ("ca", None, "no client certificate (mTLS)"),
    ("rogue-ca", "node", "a router certificate the client does not trust"),
])
def test_a_wrong_certificate_is_refused(tls_router, certs, ca, cert, what):
    with pytest.raises(SessionError, match="certificates"):
        open_session(client(tls_router, certs, ca=ca, cert=cert, timeout=1.0)).close()


def test_acl_subjects_by_certificate_common_name(certs, tmp_path):
    """Without auth, mTLS certificates identify the ACL's names: CN=node may receive
    frames, CN=viewer may not."""
    section = {"tls": tls_section(certs), "acl": {
        "subscribe": {"frames": ["detector"]},
        "subjects": {"detector": {"cert_common_names": ["node"]},
                     "viewer": {"cert_common_names": ["viewer"], "interfaces": ["lo"]}}}}
    path = tmp_path / "cn.yaml"
    path.write_text(yaml.safe_dump({"security": section}))
    endpoint = f"tls/127.0.0.1:{free_port()}"
    proc = start_secure_router(path, endpoint)
    try:
        with (open_session(client(endpoint, certs)) as sender,
              open_session(client(endpoint, certs)) as detector,
              open_session(client(endpoint, certs, cert="viewer")) as viewer):
            got: dict[str, list] = {"detector": [], "viewer": [], "viewer-tracks": []}
            subs = [detector.declare_subscriber(keys.frames("cn"), got["detector"].append),
                    viewer.declare_subscriber(keys.frames("cn"), got["viewer"].append),
                    viewer.declare_subscriber(keys.tracks("cn"), got["viewer-tracks"].append)]
            try:
                def delivered():
                    sender.put(keys.frames("cn"), b"f")
                    sender.put(keys.tracks("cn"), b"t")
                    return len(got["viewer-tracks"]) >= 3 and len(got["detector"]) >= 3
                wait_for(delivered, 10, "frames at the detector and tracks at the viewer",
                         interval=0.05)
                time.sleep(0.3)
                assert got["viewer"] == []
            finally:
                for sub in subs:
                    sub.undeclare()
    finally:
        stop_process(proc)
        proc.communicate()


def test_plain_tcp_to_a_tls_router_is_refused(tls_router):
    endpoint = tls_router.replace("tls/", "tcp/")
    with pytest.raises(SessionError, match="no Zenoh router reachable"):
        open_session(SessionConfig(connect=(endpoint,), connect_timeout=1.0)).close()


def test_stare_run_secures_the_router_and_every_service(certs, tmp_path):
    """pipelines/secure-example.yaml as it is (mTLS + user/password + the ACL), with its
    ../secrets made here: the router and every service are secured and the loop closes."""
    from stare.synth.annotations import make_annotation_set

    clip = tmp_path / "clip"
    make_annotation_set(clip, 1, people_at_once=3, seconds=10.0, seed=0)
    (tmp_path / "pipelines").mkdir()
    path = tmp_path / "pipelines" / EXAMPLE.name
    shutil.copy(EXAMPLE, path)
    (tmp_path / "pipelines" / "virat").symlink_to(ROOT / "pipelines" / "virat")
    users = ["annotations", "attention", "detector", "parser"]
    secrets = write_secrets(tmp_path / "secrets", users)
    for name in ("ca.pem", "router.pem", "router.key", "node.pem", "node.key"):
        shutil.copy(certs / name, tmp_path / "secrets" / name)
    start = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "stare", "run", str(path),
         "--set", f"annotations.annotations={clip}"],
        cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out, _ = proc.communicate(timeout=90)
    finally:
        stop_process(proc)
    assert proc.returncode == 0, out
    assert re.search(r"launcher +\| router on tls/127\.0\.0\.1:\d+", out), out
    assert "end of stream after 20 steps" in out
    assert "restarting" not in out and "Traceback" not in out and "refused" not in out
    assert "no BeliefsDone" not in out  # no step waited out its timeout: nothing blocked
    for user in users:  # the logged settings name the file, never the password
        assert secrets[user].read_text().strip() not in out
    assert time.monotonic() - start < 90


def test_the_example_validates_and_names_its_missing_secrets(tmp_path):
    from stare.services.pipeline import apply_sets, check_keys, check_parameters, load_pipeline
    from stare.services.runtime.security import SecurityError

    pipeline = apply_sets(load_pipeline(EXAMPLE), [])
    check_parameters(pipeline)
    assert check_keys(pipeline) == []
    security = pipeline.security
    assert security.scheme == "tls" and security.tls.enable_mtls
    assert security.node_argv("simdetector")[:2] == ["--user", "detector"]
    if not (ROOT / "secrets").exists():
        with pytest.raises(SecurityError, match="security.tls.root_ca_certificate: cannot "
                                                "read .*secrets/ca.pem"):
            security.check_files()


def test_stare_run_stops_on_a_missing_secret(certs, tmp_path):
    data = yaml.safe_load(PIPELINE.read_text())
    data["security"] = {"tls": tls_section(certs) | {
        "connect_private_key": str(tmp_path / "missing.key")}}
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    proc = subprocess.run([sys.executable, "-m", "stare", "run", str(path)], cwd=ROOT,
                          env=child_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "security.tls.connect_private_key: cannot read" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_stare_router_flags_instead_of_a_section(certs, tmp_path):
    """--auth-dictionary and the --tls-* flags by hand: TLS and a login are both needed."""
    secrets = write_secrets(tmp_path / "secrets", ["viewer"])
    port = free_port()
    endpoint = f"tls/127.0.0.1:{port}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "stare", "router", "--listen", endpoint,
         "--auth-dictionary", str(secrets["dictionary"]), "--tls-root-ca", str(certs / "ca.pem"),
         "--tls-certificate", str(certs / "router.pem"),
         "--tls-private-key", str(certs / "router.key")],
        cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.strip() == f"listening on {endpoint}", proc.stderr.read()
        base = client(endpoint, certs, cert=None)
        with open_session(dataclasses.replace(base, user="viewer",
                                              password_file=str(secrets["viewer"]))):
            pass
        with pytest.raises(SessionError, match="--user/--password-file"):
            open_session(dataclasses.replace(base, connect_timeout=1.0)).close()
    finally:
        stop_process(proc)
        proc.communicate()


def test_a_missing_certificate_flag_file_is_named(tmp_path):
    config = SessionConfig(connect=("tls/127.0.0.1:1",), tls_root_ca=str(tmp_path / "no.pem"))
    with pytest.raises(SessionError, match="--tls-root-ca: cannot read .*no.pem"):
        open_session(config)
