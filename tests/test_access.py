"""User/password authentication and the ACL of a pipeline's ``security:`` section, on a
real ``stare router --security FILE`` process and real client sessions on loopback.

The section lets only eptz, detector and recorder receive frames, crops and previews,
and only attention publish decisions. Every assertion that something does *not* arrive
is made after something sent later on the same route did arrive.
"""

from __future__ import annotations

import itertools
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from zenoh_fixtures import ROOT, child_env, free_port, port_accepts, stop_process, wait_for

from stare.schemas import codec, keys
from stare.schemas.messages import AttentionDecision
from stare.services.runtime.config import ServiceConfig, SessionConfig
from stare.services.runtime.security import SecurityError, acl_config, parse_security
from stare.services.runtime.session import SessionError, open_session, zenoh_config

CAMERA = "acl-cam"
PIXEL_USERS = ["eptz", "detector", "recorder"]
USERS = [*PIXEL_USERS, "viewer", "attention", "annotations"]
#: Logs in fine but is named nowhere in the section: the ACL gives it nothing.
STRANGER = "stranger"


def write_secrets(directory: Path, users=(*USERS, STRANGER)) -> dict[str, Path]:
    """A dictionary file and one 0600 password file per user; user -> password file."""
    directory.mkdir(parents=True, exist_ok=True)
    files = {}
    lines = []
    for user in users:
        password = f"{user}-{os.urandom(6).hex()}"
        path = directory / f"{user}.password"
        path.write_text(password + "\n", encoding="utf-8")
        path.chmod(0o600)
        files[user] = path
        lines.append(f"{user}:{password}")
    dictionary = directory / "users.txt"
    dictionary.write_text("\n".join(lines) + "\n", encoding="utf-8")
    dictionary.chmod(0o600)
    files["dictionary"] = dictionary
    return files


def acl_section() -> dict:
    pixels = {kind: list(PIXEL_USERS) for kind in ("frames", "crops", "preview")}
    return {"subscribe": pixels, "publish": {"attention": ["attention"]},
            "subjects": {u: {"usernames": [u]} for u in USERS}}


def start_secure_router(security_file: Path, endpoint: str, *flags: str) -> subprocess.Popen:
    """``stare router --listen ENDPOINT --security FILE`` once it accepts connections."""
    port = int(endpoint.rsplit(":", 1)[1])
    proc = subprocess.Popen(
        [sys.executable, "-m", "stare", "router", "--listen", endpoint,
         "--security", str(security_file), *flags],
        cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 10
    while not port_accepts(port):
        if proc.poll() is not None or time.monotonic() > deadline:
            stop_process(proc)
            out, err = proc.communicate()
            pytest.fail(f"secure router did not start ({proc.returncode}):\n{out}\n{err}")
        time.sleep(0.02)
    return proc


@pytest.fixture(scope="module")
def secrets(tmp_path_factory) -> dict[str, Path]:
    return write_secrets(tmp_path_factory.mktemp("secrets"))


@pytest.fixture(scope="module")
def secure_router(secrets, tmp_path_factory):
    section = {"auth": {"dictionary_file": str(secrets["dictionary"])}, "acl": acl_section()}
    path = tmp_path_factory.mktemp("pipeline") / "secure.yaml"
    path.write_text(yaml.safe_dump({"security": section}), encoding="utf-8")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_secure_router(path, endpoint)
    try:
        yield endpoint
    finally:
        stop_process(proc)
        proc.communicate()


def login(router: str, secrets, user: str | None, timeout: float = 3.0):
    config = SessionConfig(connect=(router,), connect_timeout=timeout, user=user,
                           password_file=None if user is None else str(secrets[user]))
    return open_session(config)


class Inbox:
    """The key of every sample a subscriber of ``key`` receives."""

    def __init__(self, session, key: str) -> None:
        self.got: list[str] = []
        self.sub = session.declare_subscriber(key, lambda s: self.got.append(str(s.key_expr)))


def test_a_client_without_credentials_is_refused(secure_router):
    start = time.monotonic()
    with pytest.raises(SessionError, match="no Zenoh router reachable"):
        login(secure_router, {}, None, timeout=1.0).close()
    assert time.monotonic() - start < 5


def test_a_wrong_password_is_refused(secure_router, secrets, tmp_path):
    wrong = tmp_path / "wrong.password"
    wrong.write_text("not-the-password\n")
    wrong.chmod(0o600)
    config = SessionConfig(connect=(secure_router,), connect_timeout=1.0, user="eptz",
                           password_file=str(wrong))
    with pytest.raises(SessionError, match="--user/--password-file"):
        open_session(config).close()


def _deliver(sender, put_keys, done, what: str) -> None:
    """Put once on every key of ``put_keys`` per round until ``done()`` (the allowed
    receivers have enough), then wait a little for samples still in flight."""
    counter = itertools.count()

    def sent_enough():
        n = next(counter)
        for key in put_keys:
            sender.put(key, b"%d" % n)
        return done()

    wait_for(sent_enough, 15, what, interval=0.05)
    time.sleep(0.3)


def test_only_the_pixel_users_receive_frames_and_crops(secure_router, secrets):
    pixel_keys = [keys.frames(CAMERA), keys.crops(CAMERA, 3), keys.preview(CAMERA)]
    sessions = {u: login(secure_router, secrets, u)
                for u in ["eptz", "annotations", "viewer", "detector", "recorder", STRANGER]}
    try:
        inbox = {}
        for user, session in sessions.items():
            inbox[user] = {
                "exact": [Inbox(session, k) for k in pixel_keys],
                "wild": Inbox(session, keys.camera_all(CAMERA)),  # stare/<camera>/** too
                "tracks": Inbox(session, keys.tracks(CAMERA)),
            }
        time.sleep(0.3)  # declarations reach the router
        def allowed_have_enough() -> bool:
            boxes = [inbox[u]["tracks"] for u in ("viewer", "annotations")]
            for user in ("detector", "recorder"):
                boxes += [*inbox[user]["exact"], inbox[user]["wild"]]
            return all(len(box.got) >= 5 for box in boxes)

        # eptz sends (its own subscribers would get its samples without the router)
        _deliver(sessions["eptz"], [*pixel_keys, keys.tracks(CAMERA)], allowed_have_enough,
                 "every allowed receiver to get samples of every key")
        everything = {*pixel_keys, keys.tracks(CAMERA)}
        for user in ("detector", "recorder"):
            assert set(inbox[user]["wild"].got) == everything, user
        for user in ("viewer", "annotations"):  # tracks, even through stare/<camera>/**
            assert [len(box.got) for box in inbox[user]["exact"]] == [0, 0, 0], user
            assert set(inbox[user]["wild"].got) == {keys.tracks(CAMERA)}, user
        # Known to the dictionary but not to the ACL: default deny, nothing at all.
        assert not inbox[STRANGER]["tracks"].got and not inbox[STRANGER]["wild"].got
    finally:
        for session in sessions.values():
            session.close()


def test_the_viewer_cannot_publish_attention_decisions(secure_router, secrets):
    def decision(step: int, reason: str) -> bytes:
        return codec.encode(AttentionDecision(
            camera_id=CAMERA, step=step, t_ns=time.time_ns(), policy="mmia", budget=1,
            chosen_track_ids=[step], reason=reason))

    with (login(secure_router, secrets, "annotations") as listener,
          login(secure_router, secrets, "viewer") as viewer,
          login(secure_router, secrets, "attention") as attention):
        got: list[AttentionDecision] = []
        sub = listener.declare_subscriber(keys.attention(CAMERA), lambda s: got.append(
            codec.decode(s.payload, AttentionDecision)))
        try:
            time.sleep(0.3)
            steps = itertools.count()

            def both_published():
                step = next(steps)
                viewer.put(keys.attention(CAMERA), decision(step, "viewer"))
                attention.put(keys.attention(CAMERA), decision(step, "attention"))
                return sum(d.reason == "attention" for d in got) >= 5

            wait_for(both_published, 10, "the attention service's decisions", interval=0.05)
            time.sleep(0.3)
            assert {d.reason for d in got} == {"attention"}
        finally:
            sub.undeclare()


# --- configuration (no network) ---------------------------------------------------------


def test_the_acl_is_default_deny_and_built_from_schema_keys():
    section = parse_security({"auth": {"dictionary_file": "u.txt"}, "acl": acl_section()})
    acl = acl_config(section)
    assert acl["default_permission"] == "deny" and acl["enabled"] is True
    allow = acl["rules"][0]
    assert allow["permission"] == "allow"
    assert set(allow["key_exprs"]) == {*keys.everything(), keys.liveliness_all()}
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["receive-frames"]["key_exprs"] == [keys.kind_all("frames")] == ["stare/*/frames"]
    assert rules["receive-crops"]["key_exprs"] == ["stare/*/crops/*"]
    policies = {p["id"]: p for p in acl["policies"]}
    assert sorted(policies["p-receive-frames"]["subjects"]) == [
        "s-annotations", "s-attention", "s-viewer"]
    assert sorted(policies["p-publish-attention"]["subjects"]) == [
        "s-annotations", "s-detector", "s-eptz", "s-recorder", "s-viewer"]


@pytest.mark.parametrize(("section", "message"), [
    ({"auth": {"dictionary_file": "u", "user": "x"}}, "security.auth: unknown key 'user'"),
    ({"acl": {"subscribe": {"frame": ["eptz"]}}}, "unknown key 'frame' (valid: tracks"),
    ({"acl": {"subscribe": {"frames": ["eptz"]}}}, "nothing identifies 'eptz'"),
    ({"acl": {"subjects": {"eptz": {}}}}, "an empty subject would match everyone"),
    ({"auth": {"users": {}}}, "dictionary_file is required"),
    ({"tls": {"listen_certificate": "c.pem", "listen_private_key": "k"}},
     "root_ca_certificate is required"),
    ({"tls": {"root_ca_certificate": "ca", "listen_certificate": "c.pem"}}, "its private key"),
    ({"tls": {"root_ca_certificate": "ca", "listen_certificate": "c", "listen_private_key": "k",
              "enable_mtls": True}}, "enable_mtls needs connect_certificate"),
    ({"firewall": True}, "unknown key 'firewall' (valid: tls, auth, acl)"),
    ({}, "empty"),
])
def test_bad_sections_name_the_key(section, message):
    with pytest.raises(SecurityError, match=message.replace("(", r"\(").replace(")", r"\)")):
        parse_security(section)


def test_every_node_needs_credentials_with_auth():
    section = {"dictionary_file": "u.txt",
               "users": {"a": {"user": "a", "password_file": "a.pw"}}}
    with pytest.raises(SecurityError, match="node 'b' has no credentials"):
        parse_security({"auth": section}, node_ids=["a", "b"])
    with pytest.raises(SecurityError, match="'c' is not a node id"):
        parse_security({"auth": {**section, "users": {**section["users"], "c": {
            "user": "c", "password_file": "c.pw"}}}}, node_ids=["a"])


def test_the_password_never_reaches_argv(secrets):
    section = parse_security({"auth": {"dictionary_file": str(secrets["dictionary"]), "users": {
        "viewer": {"user": "viewer", "password_file": str(secrets["viewer"])}}}})
    section.check_files()
    argv = section.node_argv("viewer")
    password = secrets["viewer"].read_text().strip()
    assert argv == ["--user", "viewer", "--password-file", str(secrets["viewer"])]
    assert not any(password in a for a in argv)
    assert not hasattr(ServiceConfig, "password")  # no --password flag or STARE_PASSWORD


def test_check_files_catches_a_password_that_does_not_match(secrets, tmp_path):
    other = tmp_path / "other.password"
    other.write_text("something-else\n")
    section = parse_security({"auth": {"dictionary_file": str(secrets["dictionary"]), "users": {
        "viewer": {"user": "viewer", "password_file": str(other)}}}})
    with pytest.raises(SecurityError, match="is not the one for 'viewer'"):
        section.check_files()


def _listening_inodes() -> dict[int, str]:
    """inode -> local address of every TCP socket in LISTEN state (IPv4 and IPv6)."""
    out = {}
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            parts = line.split()
            if parts[3] == "0A":
                out[int(parts[9])] = parts[1]
    return out


def _own_sockets() -> set[int]:
    inodes = set()
    for fd in Path("/proc/self/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(int(target[8:-1]))
    return inodes


def test_default_endpoints_are_loopback_only():
    def listen(config):
        return zenoh_config(config).get_json("listen/endpoints")

    from stare.services.router import RouterConfig

    assert listen(RouterConfig()) == '["tcp/127.0.0.1:7447"]'
    assert listen(ServiceConfig(mode="peer")) == '["tcp/127.0.0.1:0"]'  # a peer
    assert listen(ServiceConfig()) == "[]"  # a client of the local router
    assert listen(ServiceConfig(connect=("tcp/127.0.0.1:1",))) == "[]"  # a client
    if not Path("/proc/net/tcp").exists():
        pytest.skip("no /proc/net/tcp to check the real sockets")
    before = _own_sockets()
    with open_session(ServiceConfig(mode="peer")):  # a real peer, default listening
        ours = {i: a for i, a in _listening_inodes().items()
                if i in _own_sockets() - before}
    assert ours, "the peer listens somewhere"
    loopback = socket.inet_aton("127.0.0.1")[::-1].hex().upper()  # /proc's byte order
    assert all(addr.startswith(loopback + ":") for addr in ours.values()), ours


def test_a_service_process_logs_in_without_its_password_in_argv_or_environ(
        secure_router, secrets, tmp_path):
    password = secrets["attention"].read_text().strip()
    log = tmp_path / "attention.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "stare.services.attention", "--connect", secure_router,
             "--camera", CAMERA, "--user", "attention",
             "--password-file", str(secrets["attention"])],
            cwd=ROOT, env=child_env(), stdout=out, stderr=subprocess.STDOUT)
    try:
        with login(secure_router, secrets, "annotations") as session:
            def live():
                replies = session.liveliness().get(keys.liveliness_all("attention"),
                                                   timeout=0.5)
                return [r for r in replies if r.ok is not None]
            wait_for(live, 15, "the attention service's liveliness token", interval=0.2)
        for name in ("cmdline", "environ"):
            text = Path(f"/proc/{proc.pid}/{name}").read_bytes()
            assert password.encode() not in text, name
        assert proc.poll() is None
    finally:
        stop_process(proc)
    assert password not in log.read_text()


def test_the_router_rejects_a_bad_security_file_with_2(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({"security": {"acl": {"publish": {"frames": ["x"]},
                                                         "subjects": {"x": {"owner": ["y"]}}}}}))
    result = subprocess.run(
        [sys.executable, "-m", "stare", "router", "--listen", f"tcp/127.0.0.1:{free_port()}",
         "--security", str(path)],
        cwd=ROOT, env=child_env(), capture_output=True, text=True, timeout=20)
    assert result.returncode == 2, result.stderr
    assert "security.acl.subjects.x: unknown key 'owner'" in result.stderr
    assert "Traceback" not in result.stderr
