"""Access control: the ``security:`` section of a pipeline file, and the Zenoh config it
turns into (user/password authentication, an ACL on the router, TLS endpoints).

::

    security:
      tls:                                   # tls/ endpoints instead of tcp/
        root_ca_certificate: certs/ca.pem    # every certificate is signed by this CA
        listen_certificate: certs/router.pem # the router's (SAN: the address it listens on)
        listen_private_key: certs/router.key
        connect_certificate: certs/node.pem  # the services' (needed with enable_mtls)
        connect_private_key: certs/node.key
        enable_mtls: true                    # the router refuses clients without one
      auth:                                  # Zenoh transport/auth/usrpwd
        dictionary_file: secrets/users.txt   # the router's `user:password` lines
        users:                               # node id -> its user and password file
          annotations: {user: annotations, password_file: secrets/annotations.password}
      acl:                                   # Zenoh access_control on the router
        subscribe: {frames: [eptz, detector, recorder]}   # kind -> the only receivers
        publish: {attention: [attention]}                 # kind -> the only senders
        roles: nodes                         # each node sends only what it `writes:`
        subjects:                            # optional: name -> how Zenoh recognises it
          detector: {usernames: [detector], cert_common_names: [detector.example]}

Relative paths are relative to the pipeline file. Unknown keys are errors. Kinds are the
values of `stare.schemas.keys.Kind`; the rules cover every camera (`stare.schemas.keys.kind_all`).

The ACL is default-deny: every name in the section (auth users, subjects, the lists)
may use every ``stare`` key (`stare.schemas.keys.everything` and the liveliness tokens) except
that a kind under ``subscribe`` is not delivered to (egress put/reply) nor subscribable
by (ingress declare_subscriber/query) any name not listed for it, and a kind under
``publish`` cannot be put by any name not listed for it. A session Zenoh cannot match to
a subject gets nothing at all. A name without a ``subjects`` entry is the user name.

``roles: nodes`` makes every pipeline node a role (its auth user, or its node id): it
may put (and delete, and declare liveliness tokens) only on the keys of its ``writes:``
list and on its own service's ``@heartbeat``, ``@stats`` and ``@live`` keys; names that
are no node may put nothing. So only the parser publishes beliefs and the parser's
heartbeat, and a detector's credentials cannot forge either (`Acl.roles`).

`stare.services.runtime.session.security_entries` turns a `SessionConfig`'s flags (and a
router's ``--security FILE``) into Zenoh config entries with the helpers of
`stare.services.runtime.access` (what the section is, and its Zenoh side) and
`stare.services.runtime.secret_files` (reading the secrets), re-exported here; this module
parses the section. It does not import zenoh.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from stare.schemas import keys
from stare.services.runtime.access import (  # noqa: F401
    _TLS_KEYS,
    ACL_MESSAGES,
    TLS_CONFIG,
    USRPWD_CONFIG,
    Acl,
    Auth,
    Credentials,
    Security,
    Tls,
    acl_config,
)
from stare.services.runtime.secret_files import (  # noqa: F401
    SecurityError,
    read_dictionary,
    read_password,
    read_text,
)

_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")
#: Kinds that carry samples (liveliness tokens are not published).
KINDS = tuple(k.value for k in keys.Kind if keys.MESSAGE_TYPE[k] is not None)
_SUBJECT_KEYS = ("usernames", "cert_common_names", "interfaces")


def _mapping(value: Any, where: str, valid: Iterable[str] | None = None) -> dict:
    if not isinstance(value, dict):
        raise SecurityError(f"{where}: expected a mapping, got {type(value).__name__}")
    if valid is not None:
        valid = list(valid)
        bad = sorted(str(k) for k in value if k not in valid)
        if bad:
            raise SecurityError(f"{where}: unknown key {bad[0]!r} (valid: {', '.join(valid)})")
    return value


def _text(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise SecurityError(f"{where}: expected a non-empty string, got {value!r}")
    return value


def _name(value: Any, where: str) -> str:
    if not isinstance(value, str) or not _NAME.fullmatch(value):
        raise SecurityError(f"{where}: {value!r} is not a name (1-64 of [A-Za-z0-9_-])")
    return value


def _names(value: Any, where: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not value:
        raise SecurityError(f"{where}: expected a non-empty list of names")
    return tuple(_name(v, f"{where}[{i}]") for i, v in enumerate(value))


def _texts(value: Any, where: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not value:
        raise SecurityError(f"{where}: expected a non-empty list of strings")
    return tuple(_text(v, f"{where}[{i}]") for i, v in enumerate(value))


def _kind_table(value: Any, where: str) -> dict[str, tuple[str, ...]]:
    table = _mapping(value, where, KINDS)
    return {kind: _names(names, f"{where}.{kind}") for kind, names in table.items()}


def _parse_tls(data: Any, where: str) -> Tls:
    raw = _mapping(data, where, _TLS_KEYS)
    mtls = raw.get("enable_mtls", False)
    if not isinstance(mtls, bool):
        raise SecurityError(f"{where}.enable_mtls: expected true or false")
    tls = Tls(**{k: _text(v, f"{where}.{k}") for k, v in raw.items() if k != "enable_mtls"},
              enable_mtls=mtls)
    if tls.root_ca_certificate is None:
        raise SecurityError(f"{where}: root_ca_certificate is required (the CA the "
                            "router's and services' certificates are checked against)")
    if (tls.listen_certificate is None) != (tls.listen_private_key is None) or (
            tls.connect_certificate is None) != (tls.connect_private_key is None):
        raise SecurityError(f"{where}: a certificate needs its private key and the other "
                            "way round")
    if tls.listen_certificate is None:
        raise SecurityError(f"{where}: listen_certificate is required (the router's)")
    if tls.enable_mtls and tls.connect_certificate is None:
        raise SecurityError(f"{where}: enable_mtls needs connect_certificate and "
                            "connect_private_key (the services' certificate)")
    return tls


def _parse_auth(data: Any, where: str) -> Auth:
    raw = _mapping(data, where, ("dictionary_file", "users"))
    if "dictionary_file" not in raw:
        raise SecurityError(f"{where}: dictionary_file is required (the router's "
                            "`user:password` lines)")
    users = {}
    for node_id, cred in _mapping(raw.get("users") or {}, f"{where}.users").items():
        at = f"{where}.users.{node_id}"
        cred = _mapping(cred, at, ("user", "password_file"))
        if set(cred) != {"user", "password_file"}:
            raise SecurityError(f"{at}: needs both user and password_file")
        users[str(node_id)] = Credentials(_name(cred["user"], f"{at}.user"),
                                          _text(cred["password_file"], f"{at}.password_file"))
    return Auth(_text(raw["dictionary_file"], f"{where}.dictionary_file"), users)


def _parse_acl(data: Any, where: str) -> Acl:
    raw = _mapping(data, where, ("subscribe", "publish", "subjects", "roles"))
    if raw.get("roles", "nodes") != "nodes":
        raise SecurityError(f"{where}.roles: the only value is `nodes` (each node may "
                            "publish only its `writes:` keys and its own service's keys)")
    subjects = {}
    for name, subject in _mapping(raw.get("subjects") or {}, f"{where}.subjects").items():
        at = f"{where}.subjects.{name}"
        subject = _mapping(subject, at, _SUBJECT_KEYS)
        if not subject:
            raise SecurityError(f"{at}: give usernames, cert_common_names and/or "
                                "interfaces (an empty subject would match everyone)")
        subjects[_name(name, at)] = {k: _texts(v, f"{at}.{k}") for k, v in subject.items()}
    return Acl(_kind_table(raw.get("subscribe") or {}, f"{where}.subscribe"),
               _kind_table(raw.get("publish") or {}, f"{where}.publish"), subjects,
               {} if "roles" in raw else None)


#: A node as `with_roles` reads it: (node id, service, key expressions it writes).
NodeRole = tuple[str, str, tuple[str, ...]]


def with_roles(security: Security, nodes: Iterable[NodeRole]) -> Security:
    """``security`` with `Acl.roles` filled from the pipeline's nodes (``roles: nodes``);
    unchanged without it."""
    acl = security.acl
    if acl is None or acl.roles is None:
        return security
    roles: dict[str, tuple[str, ...]] = {}
    users = security.auth.users if security.auth is not None else {}
    for node_id, service, writes in nodes:
        name = users[node_id].user if node_id in users else node_id
        own = (keys.heartbeat_all(service), keys.stats_all(service),
               keys.liveliness_all(service))
        roles[name] = tuple(dict.fromkeys([*roles.get(name, ()), *writes, *own]))
    return dataclasses.replace(security, acl=dataclasses.replace(acl, roles=roles))


def _node_roles(data: Any, where: str) -> list[NodeRole]:
    """The nodes of a pipeline file's raw YAML, as far as `with_roles` needs them."""
    out = []
    for i, item in enumerate(data if isinstance(data, list) else []):
        if not isinstance(item, dict):
            continue
        node_id, service = item.get("id"), item.get("service")
        writes = item.get("writes") or []
        if not (isinstance(node_id, str) and isinstance(service, str)
                and isinstance(writes, list) and all(isinstance(w, str) for w in writes)):
            raise SecurityError(f"{where}[{i}]: a node needs an id, a service and a list "
                                "of `writes:` key expressions for `acl.roles: nodes`")
        out.append((_name(node_id, f"{where}[{i}].id"), _name(service, f"{where}[{i}]"),
                    tuple(writes)))
    return out


def parse_security(data: Any, where: str = "security",
                   node_ids: Iterable[str] | None = None) -> Security:
    """A `Security` from the parsed section; `SecurityError` naming the bad key. With
    ``node_ids``, also `Security.check_nodes`."""
    data = _mapping(data, where, ("tls", "auth", "acl"))
    if not data:
        raise SecurityError(f"{where}: empty; give tls, auth and/or acl (or leave it out)")
    security = Security(
        _parse_tls(data["tls"], f"{where}.tls") if "tls" in data else None,
        _parse_auth(data["auth"], f"{where}.auth") if "auth" in data else None,
        _parse_acl(data["acl"], f"{where}.acl") if "acl" in data else None, where)
    if security.acl is not None and security.auth is None:
        unknown = [n for n in security.names() if n not in security.acl.subjects]
        if unknown:
            raise SecurityError(f"{where}.acl: nothing identifies {unknown[0]!r}: without "
                                "auth a name needs an acl.subjects entry (cert_common_names "
                                "or interfaces)")
    if node_ids is not None:
        security.check_nodes(node_ids)
    return security


def load_security_file(path: str | Path) -> Security:
    """The ``security:`` section of a pipeline (or any YAML) file, paths resolved."""
    from stare.services.runtime import safe_yaml

    try:
        data = safe_yaml.load(Path(path).read_text(encoding="utf-8"), str(path))
    except OSError as exc:
        raise SecurityError(f"cannot read {path}: {exc.strerror or exc}") from None
    except (safe_yaml.YamlLimitError, UnicodeDecodeError) as exc:
        raise SecurityError(str(exc)) from None
    if not isinstance(data, dict) or "security" not in data:
        raise SecurityError(f"{path}: no top-level `security:` section")
    security = parse_security(data["security"], f"{path}: security")
    security = with_roles(security, _node_roles(data.get("nodes"), f"{path}: nodes"))
    return security.resolved(Path(path).resolve().parent)

