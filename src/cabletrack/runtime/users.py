"""Who may watch and who may command the running service: one users file for every front end.

The OPC UA server and the operator's web page authenticate against the same file and apply the same
rule (:func:`may_command`): a *viewer* reads everything and commands nothing; an *operator* gives every
command; an emergency stop may be given by any authenticated user (anyone who sees danger must be
able to stop the machine). Anonymous users are nobody: front ends refuse them by default.

Passwords are stored as scrypt hashes (RFC 7914; n=2**14, r=8, p=1, a 16-byte random salt), never
in clear: a file with a ``password`` key is refused, and ``cabletrack users add`` writes the hash.
The file (TOML)::

    [[user]]
    name = "alice"
    role = "operator"              # viewer | operator
    password_hash = "scrypt$16384$8$1$<salt, base64>$<hash, base64>"
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from .states import Command

__all__ = ["ROLES", "User", "Users", "UsersError", "hash_password", "verify_password", "may_command",
           "load_users", "write_users"]

ROLES = ("viewer", "operator")
_SCRYPT = (2 ** 14, 8, 1)  # n, r, p: about 50 ms and 16 MiB a check on this machine
_NAME = re.compile(r"^[A-Za-z0-9_.@-]{1,64}$")


class UsersError(ValueError):
    """A users file or entry that cannot be used; the message says what was wrong and what was expected."""


def hash_password(password: str, *, salt: bytes | None = None) -> str:
    """The stored form of ``password``: ``scrypt$n$r$p$salt$hash`` (base64 fields)."""
    if not isinstance(password, str) or len(password) < 8:
        raise UsersError("a password must have at least 8 characters")
    salt = os.urandom(16) if salt is None else salt
    n, r, p = _SCRYPT
    h = hashlib.scrypt(password.encode(), salt=salt, n=n, r=r, p=p, dklen=32)
    b64 = lambda b: base64.b64encode(b).decode()  # noqa: E731
    return f"scrypt${n}${r}${p}${b64(salt)}${b64(h)}"


def _parse_hash(stored: str) -> tuple[int, int, int, bytes, bytes]:
    parts = stored.split("$")
    if len(parts) != 6 or parts[0] != "scrypt":
        raise UsersError(f"password_hash must be scrypt$n$r$p$salt$hash (from `cabletrack users add`), "
                         f"got {stored[:16]!r}...")
    try:
        n, r, p = (int(x) for x in parts[1:4])
        return n, r, p, base64.b64decode(parts[4], validate=True), base64.b64decode(parts[5], validate=True)
    except ValueError as err:
        raise UsersError(f"password_hash is not a valid scrypt hash: {err}") from None


def verify_password(password: str, stored: str) -> bool:
    """Whether ``password`` matches ``stored`` (constant-time comparison)."""
    n, r, p, salt, h = _parse_hash(stored)
    got = hashlib.scrypt(str(password).encode(), salt=salt, n=n, r=r, p=p, maxmem=2 ** 26, dklen=len(h))
    return hmac.compare_digest(got, h)


def may_command(role: str | None, command: Command | str) -> bool:
    """The one rule: an operator gives every command, any authenticated user an emergency stop,
    a viewer (or nobody: role None) nothing else."""
    c = command if isinstance(command, Command) else Command(str(command).lower())
    if role is None:
        return False
    return role == "operator" or c is Command.ESTOP


@dataclass(frozen=True)
class User:
    name: str
    role: str
    password_hash: str


class Users:
    """The users of one file, by name."""

    def __init__(self, users: list[User], source: str = "<users>"):
        self.source = source
        self._by_name: dict[str, User] = {}
        for u in users:
            if u.name in self._by_name:
                raise UsersError(f"{source}: user {u.name!r} is listed twice")
            self._by_name[u.name] = u

    def __len__(self) -> int:
        return len(self._by_name)

    def __iter__(self):
        return iter(self._by_name.values())

    def get(self, name: str) -> User | None:
        return self._by_name.get(name)

    def authenticate(self, name: str | None, password: str | None) -> User | None:
        """The user if the name exists and the password matches, else None (anonymous: None)."""
        if not name or password is None:
            return None
        u = self._by_name.get(name)
        if u is None:
            # spend the same time as a wrong password, so that names cannot be probed by timing
            verify_password(password, hash_password("x" * 8, salt=b"\0" * 16))
            return None
        return u if verify_password(password, u.password_hash) else None

    def with_user(self, name: str, role: str, password: str) -> "Users":
        """A copy with ``name`` added (or replaced) with ``role`` and the hash of ``password``."""
        u = _user({"name": name, "role": role, "password_hash": hash_password(password)}, self.source, 0)
        rest = [x for x in self if x.name != name]
        return Users(rest + [u], self.source)


def _user(entry: dict, source: str, i: int) -> User:
    where = f"{source}: user {i + 1}"
    if not isinstance(entry, dict):
        raise UsersError(f"{where}: expected a table with name, role and password_hash")
    if "password" in entry:
        raise UsersError(f"{where}: a password in clear is refused; store its hash "
                         "(`cabletrack users add FILE NAME --role ROLE` writes it)")
    unknown = set(entry) - {"name", "role", "password_hash"}
    if unknown:
        raise UsersError(f"{where}: unknown keys {sorted(unknown)}; expected name, role, password_hash")
    name, role, h = entry.get("name"), entry.get("role"), entry.get("password_hash")
    if not isinstance(name, str) or not _NAME.match(name):
        raise UsersError(f"{where}: name = {name!r}; expected 1-64 letters, digits or _.@-")
    if role not in ROLES:
        raise UsersError(f"{where} ({name}): role = {role!r}; expected one of {', '.join(ROLES)}")
    if not isinstance(h, str):
        raise UsersError(f"{where} ({name}): password_hash missing; expected scrypt$n$r$p$salt$hash")
    _parse_hash(h)
    return User(name, role, h)


def load_users(path) -> Users:
    """Read and check a users file (module docstring); UsersError names what is wrong."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UsersError(f"users file {path} does not exist (create it with `cabletrack users add`)") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise UsersError(f"users file {path} is not valid UTF-8 TOML: {err}") from None
    unknown = set(data) - {"user"}
    if unknown:
        raise UsersError(f"{path}: unknown keys {sorted(unknown)}; expected [[user]] tables only")
    entries = data.get("user", [])
    if not isinstance(entries, list):
        raise UsersError(f"{path}: 'user' must be an array of tables ([[user]])")
    return Users([_user(e, str(path), i) for i, e in enumerate(entries)], str(path))


def write_users(users: Users, path) -> None:
    """Write the file atomically (a failed write leaves the old one), readable by its owner only."""
    from cabletrack.exchange.atomic import write_text

    lines = ["# cabletrack users: roles viewer | operator; passwords as scrypt hashes (cabletrack users add)", ""]
    for u in users:
        lines += ["[[user]]", f'name = "{u.name}"', f'role = "{u.role}"', f'password_hash = "{u.password_hash}"', ""]
    write_text(Path(path), "\n".join(lines))
    os.chmod(path, 0o600)
