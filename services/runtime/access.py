"""What a parsed ``security:`` section is (`Security`, with its `Tls`, `Auth` and `Acl`
parts) and the Zenoh side of it: a node's flags (`Security.node_argv`), a router's config
entries (`Security.router_entries`) and the ``access_control`` object (`acl_config`).

The section's keys and the ACL's rules are described in `stare.services.runtime.security`,
which parses the section and re-exports all of these. This module does not import zenoh.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stare.schemas import keys
from stare.services.runtime.secret_files import (
    SecurityError,
    read_dictionary,
    read_password,
    read_text,
)

#: Every message kind Zenoh's ACL knows (all allowed on ``stare`` keys to known names).
ACL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")
#: What a role alone may send on its own keys (`Acl.roles`).
_SENDING = frozenset({"put", "delete", "liveliness_token"})
_TLS_KEYS = ("root_ca_certificate", "listen_certificate", "listen_private_key",
             "connect_certificate", "connect_private_key", "enable_mtls")
TLS_CONFIG = "transport/link/tls/"
USRPWD_CONFIG = "transport/auth/usrpwd/"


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


# --- the Zenoh side ---------------------------------------------------------------------


def _allowed_keys() -> list[str]:
    return [*keys.everything(), keys.liveliness_all()]


def acl_config(security: Security) -> dict[str, Any]:
    """Zenoh's ``access_control`` object for the section (the rules: the docstring of
    `stare.services.runtime.security`)."""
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
