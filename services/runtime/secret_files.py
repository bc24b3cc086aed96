"""Reading the secrets a ``security:`` section names: certificates and other files
(`read_text`), password files (`read_password`) and the router's ``user:password``
dictionary (`read_dictionary`); every failure is a `SecurityError` naming where the path
came from. Re-exported by `stare.services.runtime.security`.
"""

from __future__ import annotations

import logging
import stat
from pathlib import Path

log = logging.getLogger("stare.services.runtime.security")


class SecurityError(ValueError):
    """A bad ``security:`` section or an unreadable secret; the message says where."""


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

