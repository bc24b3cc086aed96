"""``acl: {roles: nodes}``: each node of a pipeline may send only what its ``writes:`` list
names and its own service's heartbeat, stats and liveliness keys, on a real ``stare
router --security PIPELINE`` (the router the launcher starts reads the same file).

The forger logs in with the simulated detector's own credentials and tries to publish a
belief and the parser's heartbeat; a receiver logged in as the recorder gets neither,
although it gets the detector's own actions sent after them (so the route works and the
refused samples had every chance to arrive), and the parser's real belief and heartbeat.
"""

from __future__ import annotations

import time

import pytest
import yaml
from test_access import login, start_secure_router, write_secrets
from zenoh_fixtures import free_port, stop_process, wait_for

from stare.schemas import keys
from stare.services.runtime.security import acl_config, load_security_file

CAMERA = "cam0"
NODES = [
    {"id": "annotations", "service": "annotations", "writes": ["stare/cam0/tracks"]},
    {"id": "simdetector", "service": "simdetector", "writes": ["stare/cam0/actions/*"]},
    {"id": "parser", "service": "parser",
     "writes": ["stare/cam0/belief/*", "stare/cam0/ended", "stare/cam0/beliefs-done"]},
    {"id": "recorder", "service": "recorder"},
]


@pytest.fixture(scope="module")
def secured(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("roles")
    secrets = write_secrets(tmp / "secrets", [n["id"] for n in NODES])
    users = {n["id"]: {"user": n["id"], "password_file": str(secrets[n["id"]])}
             for n in NODES}
    path = tmp / "pipeline.yaml"
    path.write_text(yaml.safe_dump({
        "camera": CAMERA, "source": "annotations", "nodes": NODES,
        "security": {"auth": {"dictionary_file": str(secrets["dictionary"]), "users": users},
                     "acl": {"roles": "nodes"}}}), encoding="utf-8")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_secure_router(path, endpoint)
    try:
        yield endpoint, secrets, path
    finally:
        stop_process(proc)
        proc.communicate()


def test_roles_come_from_the_nodes_writes(secured):
    _, _, path = secured
    config = acl_config(load_security_file(path))
    rules = {r["id"]: r for r in config["rules"]}
    assert rules["role-parser"]["key_exprs"] == [
        "stare/cam0/belief/*", "stare/cam0/ended", "stare/cam0/beliefs-done",
        keys.heartbeat_all("parser"), keys.stats_all("parser"), keys.liveliness_all("parser")]
    assert rules["role-recorder"]["key_exprs"] == [
        keys.heartbeat_all("recorder"), keys.stats_all("recorder"),
        keys.liveliness_all("recorder")]
    assert "put" not in rules["stare-keys-in"]["messages"]  # sending is each role's own
    assert {p["id"]: p["subjects"] for p in config["policies"]}["p-role-parser"] == ["s-parser"]


def test_a_detector_cannot_forge_beliefs_nor_the_parsers_heartbeat(secured):
    endpoint, secrets, _ = secured
    forger = login(endpoint, secrets, "simdetector")
    parser = login(endpoint, secrets, "parser")
    receiver = login(endpoint, secrets, "recorder")
    got: list[tuple[str, bytes]] = []
    try:
        subs = [receiver.declare_subscriber(k, lambda x: got.append(
                    (str(x.key_expr), x.payload.to_bytes())))
                for k in (keys.belief_all(CAMERA), keys.heartbeat_all(), keys.actions_all(CAMERA))]
        forged_beat = keys.heartbeat("parser", "parser-cam0-0")
        own_beat = keys.heartbeat("simdetector", "simdetector-cam0")
        wanted = {(keys.actions(CAMERA, 3), b"allowed"), (own_beat, b"allowed"),
                  (keys.belief(CAMERA, 4), b"real"), (forged_beat, b"real")}

        def all_routes_work() -> bool:
            forger.put(keys.belief(CAMERA, 3), b"forged")
            forger.put(forged_beat, b"forged")
            forger.put(keys.actions(CAMERA, 3), b"allowed")
            forger.put(own_beat, b"allowed")
            parser.put(keys.belief(CAMERA, 4), b"real")
            parser.put(forged_beat, b"real")
            return wanted <= set(got)

        wait_for(all_routes_work, 15, "the allowed samples on every route", interval=0.05)
        time.sleep(0.3)  # anything still in flight behind them
        assert [k for k, data in got if data == b"forged"] == []
        for sub in subs:
            sub.undeclare()
    finally:
        for session in (forger, parser, receiver):
            session.close()


def test_roles_name_their_only_value():
    from stare.services.runtime.security import SecurityError, parse_security

    with pytest.raises(SecurityError, match=r"acl\.roles: the only value is `nodes`"):
        parse_security({"acl": {"roles": "everyone", "subjects": {"a": {"usernames": ["a"]}}}})
