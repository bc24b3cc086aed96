"""Several hosts, on loopback: two ``stare router`` processes on different ports, the
second connected to the first, and the lockstep pipeline split between them
(annotations and attention on router 1, simdetector and parser on router 2) through
``stare run --connect R1 --set NODE.connect=R2``. Every step's decision, detections and
beliefs cross the router link both ways, so the loop only closes if routing works; the
final posteriors must equal the in-process evaluator's.

Secured, the same topology needs each router to recognise the link to the other: the
second router logs in to the first (``--user``) with its own certificate, and the first
router is recognised by the second through its certificate's common name (mTLS).
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
import yaml
from test_access import start_secure_router, write_secrets
from test_services import Listener, _assert_same_posteriors, _in_process_results
from zenoh_fixtures import ROOT, child_env, free_port, port_accepts, stop_process, wait_for

from stare.schemas.messages import TrackEnded
from stare.services.runtime.config import SessionConfig
from stare.services.runtime.session import open_session

PIPELINE = ROOT / "pipelines" / "virat-annotations.yaml"
CAMERA = "cam0"  # the pipeline file's


def _router(port: int, *flags: str) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-m", "stare", "router", "--listen", f"tcp/127.0.0.1:{port}", *flags],
        cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 10
    while not port_accepts(port):
        if proc.poll() is not None or time.monotonic() > deadline:
            stop_process(proc)
            pytest.fail(f"router on {port} did not start: {proc.communicate()}")
        time.sleep(0.02)
    return proc


@pytest.fixture(scope="module")
def two_routers():
    p1, p2 = free_port(), free_port()
    first = _router(p1)
    second = None
    try:
        second = _router(p2, "--connect", f"tcp/127.0.0.1:{p1}")
        yield f"tcp/127.0.0.1:{p1}", f"tcp/127.0.0.1:{p2}"
    finally:
        for proc in (second, first):
            if proc is not None:
                stop_process(proc)
                proc.communicate()


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory):
    from stare.synth.annotations import make_annotation_set

    out = tmp_path_factory.mktemp("clip")
    make_annotation_set(out, 1, people_at_once=3, seconds=10.0, seed=0)
    return out


def test_a_sample_crosses_the_router_link(two_routers):
    from stare.schemas import keys

    r1, r2 = two_routers
    with (open_session(SessionConfig(connect=(r1,))) as one,
          open_session(SessionConfig(connect=(r2,))) as two):
        got = []
        sub = one.declare_subscriber(keys.tracks("topo"), got.append)
        try:
            def crossed():
                two.put(keys.tracks("topo"), b"x")
                return got
            wait_for(crossed, 5, "a sample from router 2's client at router 1's", 0.1)
        finally:
            sub.undeclare()


def test_the_loop_closes_across_two_routers(two_routers, clip_dir):
    r1, r2 = two_routers
    with open_session(SessionConfig(connect=(r1,))) as session:
        listener = Listener(session, CAMERA)
        try:
            proc = subprocess.run(
                [sys.executable, "-m", "stare", "run", str(PIPELINE), "--connect", r1,
                 "--set", f"annotations.annotations={clip_dir}",
                 "--set", f"simdetector.connect={r2}", "--set", f"parser.connect={r2}"],
                cwd=ROOT, env=child_env(), capture_output=True, text=True, timeout=90)
            assert proc.returncode == 0, proc.stdout + proc.stderr
            assert "end of stream after 20 steps" in proc.stdout
            assert "restarting" not in proc.stdout and "Traceback" not in proc.stdout
            assert "no BeliefsDone" not in proc.stdout  # no step waited out its timeout
            parser = next(n for n in yaml.safe_load(PIPELINE.read_text())["nodes"]
                          if n["id"] == "parser")
            results = _in_process_results(clip_dir, parser["parameters"]["observation"],
                                          PIPELINE.parent / parser["parameters"]["grammars"])
            wait_for(lambda: len(listener[TrackEnded]) >= len(results), 10,
                     "a TrackEnded of every track at router 1")
            _assert_same_posteriors(listener[TrackEnded], results)
        finally:
            listener.close()


def test_two_secured_routers_enforce_the_acl_across_the_link(tmp_path):
    """mTLS + auth + ACL on both routers (one security file): the detector on router 2
    receives router 1's frames, the viewer on router 2 only their tracks."""
    import shutil

    from test_tls import make_ca, make_cert

    from stare.schemas import keys

    if shutil.which("openssl") is None:
        pytest.skip("the openssl CLI is needed to make test certificates")
    certs = tmp_path / "certs"
    certs.mkdir()
    make_ca(certs, "ca")
    for name in ("router1", "router2", "node"):
        make_cert(certs, name, "ca")
    users = ["eptz", "detector", "viewer", "router2"]
    secrets = write_secrets(tmp_path / "secrets", users)
    section = {
        "tls": {"root_ca_certificate": str(certs / "ca.pem"),
                "listen_certificate": str(certs / "router1.pem"),
                "listen_private_key": str(certs / "router1.key"),
                "connect_certificate": str(certs / "node.pem"),
                "connect_private_key": str(certs / "node.key"), "enable_mtls": True},
        "auth": {"dictionary_file": str(secrets["dictionary"])},
        "acl": {"subscribe": {"frames": ["eptz", "detector", "router1", "router2"]},
                "subjects": {"router1": {"cert_common_names": ["router1"]},
                             "viewer": {"usernames": ["viewer"]}}},  # named: may log in
    }
    path = tmp_path / "security.yaml"
    path.write_text(yaml.safe_dump({"security": section}))
    e1, e2 = (f"tls/127.0.0.1:{free_port()}" for _ in range(2))
    first = start_secure_router(path, e1)
    second = None
    try:
        second = start_secure_router(
            path, e2, "--connect", e1, "--user", "router2",
            "--password-file", str(secrets["router2"]), "--tls-certificate",
            str(certs / "router2.pem"), "--tls-private-key", str(certs / "router2.key"),
            "--tls-mtls")

        def login(endpoint: str, user: str):
            return open_session(SessionConfig(
                connect=(endpoint,), connect_timeout=5.0, user=user,
                password_file=str(secrets[user]), tls_root_ca=str(certs / "ca.pem"),
                tls_certificate=str(certs / "node.pem"),
                tls_private_key=str(certs / "node.key"), tls_mtls=True))

        with (login(e1, "eptz") as eptz, login(e2, "detector") as detector,
              login(e2, "viewer") as viewer):
            got: dict[str, list] = {"detector": [], "viewer": [], "viewer tracks": []}
            subs = [detector.declare_subscriber(keys.frames("topo"), got["detector"].append),
                    viewer.declare_subscriber(keys.frames("topo"), got["viewer"].append),
                    viewer.declare_subscriber(keys.tracks("topo"), got["viewer tracks"].append)]
            try:
                def crossed():
                    eptz.put(keys.frames("topo"), b"f")
                    eptz.put(keys.tracks("topo"), b"t")
                    return len(got["detector"]) >= 3 and len(got["viewer tracks"]) >= 3
                wait_for(crossed, 10, "frames at the detector and tracks at the viewer, "
                                      "both behind router 2", interval=0.05)
                time.sleep(0.3)
                assert got["viewer"] == []
            finally:
                for sub in subs:
                    sub.undeclare()
    finally:
        for proc in (second, first):
            if proc is not None:
                stop_process(proc)
                proc.communicate()
