"""Who may connect to the OPC UA server and what they may do; the server's and clients' certificates.

- :class:`UsersManager`: asyncua's user manager over a :class:`~cabletrack.runtime.users.Users` file
  (username and password; anonymous only when allowed, and then read-only);
- :class:`Permissions`: asyncua's permission ruleset: reads, browses, subscriptions and method calls
  for every session that was let in, no writes and no address-space changes; it records the
  session's user for the method that the request calls (:func:`session_user`), so that a command
  is checked against :func:`~cabletrack.runtime.users.may_command` and submitted in its name;
- :func:`make_certificate`: a self-signed application certificate (DER) and its key (PEM);
- :func:`certificate_validator`: client certificates must be in the trusted folder.
"""

from __future__ import annotations

import contextvars
import socket
from dataclasses import dataclass
from pathlib import Path

from asyncua import ua
from asyncua.crypto.permission_rules import SimpleRoleRuleset, User, UserRole

from cabletrack.runtime.users import Users

__all__ = ["SessionUser", "UsersManager", "Permissions", "session_user", "make_certificate",
           "certificate_validator"]

_SESSION_USER: contextvars.ContextVar["SessionUser | None"] = contextvars.ContextVar("opcua_session_user", default=None)


@dataclass
class SessionUser(User):
    """An asyncua user with cabletrack's role ('viewer' | 'operator'; None: anonymous, read-only)."""

    cabletrack_role: str | None = None


class UsersManager:
    """asyncua user manager: the users file's name and password, or anonymous when allowed."""

    def __init__(self, users: Users | None, *, allow_anonymous: bool = False):
        self.users, self.allow_anonymous = users, allow_anonymous

    def get_user(self, iserver, username=None, password=None, certificate=None):
        if username is None and password is None:
            return SessionUser(role=UserRole.User, name=None) if self.allow_anonymous else None
        if isinstance(password, bytes):
            password = password.decode("utf-8", "replace")
        u = None if self.users is None else self.users.authenticate(username, password)
        if u is None:
            return None  # the session is refused: BadUserAccessDenied
        return SessionUser(role=UserRole.User, name=u.name, cabletrack_role=u.role)


_WRITES = {ua.NodeId(i) for i in (ua.ObjectIds.WriteRequest_Encoding_DefaultBinary,
                                  ua.ObjectIds.HistoryUpdateRequest_Encoding_DefaultBinary)}


class Permissions(SimpleRoleRuleset):
    """The SimpleRoleRuleset without writes; remembers the request's user for the method it calls."""

    def check_validity(self, user, action_type_id, body):
        # The call's method runs in this same task right after this check (asyncua's uaprocessor):
        # the context variable carries the session's user to it.
        _SESSION_USER.set(user if isinstance(user, SessionUser) else None)
        if action_type_id in _WRITES:
            return False
        return super().check_validity(user, action_type_id, body)


def session_user() -> SessionUser | None:
    """The user of the request being processed (None: no session user, e.g. a server-side call)."""
    return _SESSION_USER.get()


async def make_certificate(out_dir, *, name: str = "server", application_uri: str = "urn:cabletrack:server",
                           host: str | None = None, client: bool = False) -> tuple[Path, Path]:
    """A self-signed certificate ``<name>-cert.der`` and its key ``<name>-key.pem`` in ``out_dir``
    (valid one year, RSA 2048, the application URI and the host in its subject alternative names;
    SERVER_AUTH, or CLIENT_AUTH with ``client``). Existing valid files are kept. Returns (cert, key)."""
    from asyncua.crypto.cert_gen import setup_self_signed_certificate
    from cryptography.x509.oid import ExtendedKeyUsageOID

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cert, key = out / f"{name}-cert.der", out / f"{name}-key.pem"
    host = host or socket.gethostname()
    use = [ExtendedKeyUsageOID.CLIENT_AUTH] if client else [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
    await setup_self_signed_certificate(key, cert, application_uri, host, use,
                                        {"commonName": f"cabletrack {name}", "organizationName": "cabletrack"})
    key.chmod(0o600)
    return cert, key


async def certificate_validator(trusted_dir):
    """A validator that accepts a client certificate only when it (or its issuer) is in ``trusted_dir``
    and it is valid now, for a client, with its application URI (asyncua's TRUSTED_VALIDATION)."""
    from asyncua.crypto.truststore import TrustStore
    from asyncua.crypto.validator import CertificateValidator, CertificateValidatorOptions as O

    store = TrustStore([Path(trusted_dir)], [])
    await store.load()
    return CertificateValidator(O.TRUSTED_VALIDATION | O.PEER_CLIENT, store)
