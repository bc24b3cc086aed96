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
router's ``--security FILE``) into Zenoh config entries with this module's helpers.
This module does not import zenoh.
"""

from __future__ import annotations

import dataclasses
import logging
import re
import stat
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stare.schemas import keys

log = logging.getLogger("stare.services.runtime.security")

_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")
#: Every message kind Zenoh's ACL knows (all allowed on ``stare`` keys to known names).
ACL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")
#: What a role alone may send on its own keys (`Acl.roles`).
_SENDING = frozenset({"put", "delete", "liveliness_token"})
#: Kinds that carry samples (liveliness tokens are not published).
KINDS = tuple(k.value for k in keys.Kind if keys.MESSAGE_TYPE[k] is not None)
_TLS_KEYS = ("root_ca_certificate", "listen_certificate", "listen_private_key",
             "connect_certificate", "connect_private_key", "enable_mtls")
_SUBJECT_KEYS = ("usernames", "cert_common_names", "interfaces")
TLS_CONFIG = "transport/link/tls/"
USRPWD_CONFIG = "transport/auth/usrpwd/"


class SecurityError(ValueError):
    """A bad ``security:`` section or an unreadable secret; the message says where."""


@dataclass(frozen=True)
class Tls:
    root_ca_certificate: str | None = None
    listen_certificate: str | None = None
    listen_private_key: str | None = None
    connect_certificate: str | None = None
    connect_private_key: str | None = None
    enable_mtls: bool = False


@dataclass(frozen=True)
class Credentials:
    user: str
    password_file: str


@dataclass(frozen=True)
class Auth:
    dictionary_file: str
    users: Mapping[str, Credentials] = field(default_factory=dict)  # node id -> credentials


@dataclass(frozen=True)
class Acl:
    subscribe: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    publish: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    subjects: Mapping[str, Mapping[str, tuple[str, ...]]] = field(default_factory=dict)
    #: ``roles: nodes``: name -> the key expressions it alone may put (filled from the
    #: pipeline's nodes by `with_roles`); None: no roles
    roles: Mapping[str, tuple[str, ...]] | None = None


@dataclass(frozen=True)
class Security:
    tls: Tls | None = None
    auth: Auth | None = None
    acl: Acl | None = None
    where: str = "security"

    @property
    def scheme(self) -> str:
        """The endpoint scheme the pipeline's router listens with."""
        return "tls" if self.tls is not None else "tcp"

    def names(self) -> list[str]:
        """Every name the ACL knows (sorted)."""
        out = set()
        if self.auth is not None:
            out |= {c.user for c in self.auth.users.values()}
        if self.acl is not None:
            out |= set(self.acl.subjects)
            for table in (self.acl.subscribe, self.acl.publish):
                for names in table.values():
                    out |= set(names)
            out |= set(self.acl.roles or ())
        return sorted(out)

    def resolved(self, base: Path) -> Security:
        """Relative paths made absolute against ``base`` (the pipeline file's directory)."""
        def fix(path: str | None) -> str | None:
            return None if path is None else str((base / path).resolve())

        tls = self.tls and dataclasses.replace(self.tls, **{
            k: fix(getattr(self.tls, k)) for k in _TLS_KEYS if k != "enable_mtls"})
        auth = self.auth and Auth(fix(self.auth.dictionary_file), {
            n: Credentials(c.user, fix(c.password_file)) for n, c in self.auth.users.items()})
        return dataclasses.replace(self, tls=tls, auth=auth)

    def check_nodes(self, node_ids: Iterable[str]) -> None:
        """With auth, every node has credentials and no credentials name a missing node."""
        if self.auth is None:
            return
        ids = list(node_ids)
        for node_id in self.auth.users:
            if node_id not in ids:
                raise SecurityError(f"{self.where}.auth.users: {node_id!r} is not a node id "
                                    f"(nodes: {', '.join(ids)})")
        missing = [n for n in ids if n not in self.auth.users]
        if missing:
            raise SecurityError(
                f"{self.where}.auth.users: node {missing[0]!r} has no credentials; with "
                "auth the router refuses every session without a user and password")

    def check_files(self) -> None:
        """Every certificate and secret is readable, and each node's password is the one
        in the dictionary (checked before anything starts: a refused session only shows
        as a connect timeout)."""
        if self.tls is not None:
            for name in _TLS_KEYS[:-1]:
                path = getattr(self.tls, name)
                if path is not None:
                    read_text(path, f"{self.where}.tls.{name}")
        if self.auth is None:
            return
        table = read_dictionary(self.auth.dictionary_file, f"{self.where}.auth.dictionary_file")
        for node_id, cred in self.auth.users.items():
            where = f"{self.where}.auth.users.{node_id}"
            password = read_password(cred.password_file, f"{where}.password_file")
            if cred.user not in table:
                raise SecurityError(f"{where}: user {cred.user!r} is not in the dictionary "
                                    f"{self.auth.dictionary_file}")
            if table[cred.user] != password:
                raise SecurityError(f"{where}: the password in {cred.password_file} is not "
                                    f"the one for {cred.user!r} in {self.auth.dictionary_file}")

    def node_argv(self, node_id: str) -> list[str]:
        """The flags that give node ``node_id`` its credentials and certificates."""
        argv: list[str] = []
        if self.auth is not None and node_id in self.auth.users:
            cred = self.auth.users[node_id]
            argv += ["--user", cred.user, "--password-file", cred.password_file]
        tls = self.tls
        if tls is not None:
            for flag, value in (("--tls-root-ca", tls.root_ca_certificate),
                                ("--tls-certificate", tls.connect_certificate),
                                ("--tls-private-key", tls.connect_private_key)):
                if value is not None:
                    argv += [flag, value]
            if tls.enable_mtls:
                argv.append("--tls-mtls")
        return argv

    def router_entries(self, check: bool = True) -> list[tuple[str, Any]]:
        """Zenoh config entries of a router applying this section (the services'
        ``connect_*`` certificate is not the router's: see ``--tls-certificate``); with
        ``check``, the files it names must be readable (``dictionary_file`` parsed)."""
        out: list[tuple[str, Any]] = []
        if self.tls is not None:
            for name in _TLS_KEYS[:3]:
                value = getattr(self.tls, name)
                if value is not None:
                    if check:
                        read_text(value, f"{self.where}.tls.{name}")
                    out.append((TLS_CONFIG + name, value))
            out.append((TLS_CONFIG + "enable_mtls", self.tls.enable_mtls))
        if self.auth is not None:
            if check:
                read_dictionary(self.auth.dictionary_file, f"{self.where}.auth.dictionary_file")
            out.append((USRPWD_CONFIG + "dictionary_file", self.auth.dictionary_file))
        if self.acl is not None:
            out.append(("access_control", acl_config(self)))
        return out


# --- parsing ----------------------------------------------------------------------------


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


# --- secrets ----------------------------------------------------------------------------


def read_text(path: str, where: str) -> str:
    """The text of ``path``; `SecurityError` naming ``where`` if it cannot be read."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or exc
        raise SecurityError(f"{where}: cannot read {path}: {reason}") from None


def read_password(path: str, where: str = "password_file") -> str:
    """The first line of ``path``, stripped (as Zenoh strips its dictionary entries);
    warns when the file is readable by group or others."""
    text = read_text(path, where)
    password = text.splitlines()[0].strip() if text.strip() else ""
    if not password:
        raise SecurityError(f"{where}: {path} is empty")
    try:
        if Path(path).stat().st_mode & (stat.S_IRWXG | stat.S_IRWXO):
            log.warning("%s: %s is readable by others (chmod 600 it)", where, path)
    except OSError:
        pass
    return password


def read_dictionary(path: str, where: str = "dictionary_file") -> dict[str, str]:
    """``user:password`` lines (blank lines skipped), as Zenoh reads them."""
    table = {}
    for number, line in enumerate(read_text(path, where).splitlines(), 1):
        if not line.strip():
            continue
        user, sep, password = line.partition(":")
        if not sep or not user.strip() or not password.strip():
            raise SecurityError(f"{path}:{number}: expected `user:password`")
        table[user.strip()] = password.strip()
    return table


# --- the Zenoh side ---------------------------------------------------------------------


def _allowed_keys() -> list[str]:
    return [*keys.everything(), keys.liveliness_all()]


def acl_config(security: Security) -> dict[str, Any]:
    """Zenoh's ``access_control`` object for the section (see the module docstring)."""
    acl = security.acl or Acl()
    names = security.names()
    subjects = [{"id": f"s-{n}", **{k: list(v) for k, v in
                                    acl.subjects.get(n, {"usernames": (n,)}).items()}}
                for n in names]
    everyone = [f"s-{n}" for n in names]
    if acl.roles is None:
        rules: list[dict[str, Any]] = [{
            "id": "stare-keys", "permission": "allow", "flows": ["ingress", "egress"],
            "messages": list(ACL_MESSAGES), "key_exprs": _allowed_keys()}]
        policies = [{"id": "p-stare-keys", "rules": ["stare-keys"],
                     "subjects": everyone}] if names else []
    else:  # sending is each role's own: the rest is everyone's
        sending = [m for m in ACL_MESSAGES if m in _SENDING]
        rules = [{"id": "stare-keys", "permission": "allow", "flows": ["egress"],
                  "messages": list(ACL_MESSAGES), "key_exprs": _allowed_keys()},
                 {"id": "stare-keys-in", "permission": "allow", "flows": ["ingress"],
                  "messages": [m for m in ACL_MESSAGES if m not in _SENDING],
                  "key_exprs": _allowed_keys()}]
        policies = [{"id": "p-stare-keys", "rules": ["stare-keys", "stare-keys-in"],
                     "subjects": everyone}] if names else []
        for name, key_exprs in sorted(acl.roles.items()):
            if name not in names:
                continue
            rules.append({"id": f"role-{name}", "permission": "allow", "flows": ["ingress"],
                          "messages": sending, "key_exprs": list(key_exprs)})
            policies.append({"id": f"p-role-{name}", "rules": [f"role-{name}"],
                             "subjects": [f"s-{name}"]})

    def deny(rule_id: str, flow: str, messages: list[str], kind: str, allowed) -> None:
        others = [f"s-{n}" for n in names if n not in allowed]
        rules.append({"id": rule_id, "permission": "deny", "flows": [flow],
                      "messages": messages, "key_exprs": [keys.kind_all(kind)]})
        if others:
            policies.append({"id": f"p-{rule_id}", "rules": [rule_id], "subjects": others})

    for kind, allowed in acl.subscribe.items():
        deny(f"subscribe-{kind}", "ingress", ["declare_subscriber", "query"], kind, allowed)
        deny(f"receive-{kind}", "egress", ["put", "reply"], kind, allowed)
    for kind, allowed in acl.publish.items():
        deny(f"publish-{kind}", "ingress", ["put", "delete", "declare_queryable", "reply"],
             kind, allowed)
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}
