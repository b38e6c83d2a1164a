"""Logins of the operator's page: sessions against the users file, and the rule for commands.

A login checks the name and password with :meth:`cabletrack.runtime.users.Users.authenticate` (the
same users and scrypt hashes as the OPC UA server) and opens a session: a random token (256 bits)
that the browser keeps in an ``HttpOnly; SameSite=Strict`` cookie (scripts cannot read it, and no
other site's page sends it), and a second random token, the CSRF token, that the page receives in
the login's answer and must send in the ``X-CSRF-Token`` header of every command. A command is then
accepted only with both, from a same-origin page, and only when
:func:`cabletrack.runtime.users.may_command` allows it for the session's role (a viewer's Stow is
refused by the server with 403). Sessions end at logout or after ``ttl_s`` without use.
"""

from __future__ import annotations

import hmac
import secrets
import threading
import time as _time
from dataclasses import dataclass

from cabletrack.runtime.users import Users, may_command

__all__ = ["Session", "Sessions", "COOKIE", "CSRF_HEADER", "may_command"]

COOKIE = "cabletrack_session"
CSRF_HEADER = "x-csrf-token"
SESSION_TTL_S = 8 * 3600.0  # a shift [s]


@dataclass
class Session:
    token: str
    csrf: str
    user: str
    role: str
    last_used: float


class Sessions:
    """The open sessions of one server (in memory: a restart logs everybody out)."""

    def __init__(self, users: Users | None, *, ttl_s: float = SESSION_TTL_S):
        self.users, self.ttl_s = users, float(ttl_s)
        self._by_token: dict[str, Session] = {}
        self._lock = threading.Lock()

    def login(self, name: str, password: str) -> Session | None:
        """A new session for a valid name and password, else None (no users file: always None)."""
        if self.users is None:
            return None
        u = self.users.authenticate(name, password)
        if u is None:
            return None
        s = Session(secrets.token_urlsafe(32), secrets.token_urlsafe(32), u.name, u.role, _time.monotonic())
        with self._lock:
            self._by_token[s.token] = s
        return s

    def get(self, token: str | None) -> Session | None:
        """The live session of a cookie's token (its use refreshes it), or None."""
        if not token:
            return None
        now = _time.monotonic()
        with self._lock:
            s = self._by_token.get(token)
            if s is None:
                return None
            if now - s.last_used > self.ttl_s:
                del self._by_token[token]
                return None
            s.last_used = now
            return s

    def logout(self, token: str | None) -> None:
        with self._lock:
            self._by_token.pop(token or "", None)

    @staticmethod
    def csrf_ok(session: Session, given: str | None) -> bool:
        """Whether the CSRF token sent with a command is the session's (constant-time comparison)."""
        return bool(given) and hmac.compare_digest(session.csrf.encode(), str(given).encode())
