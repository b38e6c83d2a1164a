"""A commissioning client for the tracker's OPC UA server (``cabletrack opcua browse|read|call``).

:func:`connect` makes an asyncua Client with a username and password and, for a Basic256Sha256
server, the client's certificate and key (its application URI is taken from the certificate) and
the server's certificate (pinned; without it the one the server offers is taken).
"""

from __future__ import annotations

import asyncio
import datetime as _dt
from dataclasses import dataclass
from pathlib import Path

from asyncua import Client, ua
from asyncua.crypto import uacrypto

from .space import NAMESPACE

__all__ = ["Login", "connect", "browse", "read", "call", "certificate_uri"]


@dataclass(frozen=True)
class Login:
    """How to log in. user/password: None for anonymous; certificate, private_key: the client's (for
    a Basic256Sha256 server); server_certificate: the server's, to pin it (optional)."""

    user: str | None = None
    password: str | None = None
    certificate: str | None = None
    private_key: str | None = None
    server_certificate: str | None = None


async def certificate_uri(path) -> str:
    """The application URI in a certificate's subject alternative names ('' when it has none)."""
    from cryptography import x509

    cert = await uacrypto.load_certificate(Path(path))
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        return ""
    uris = san.get_values_for_type(x509.UniformResourceIdentifier)
    return uris[0] if uris else ""


async def connect(url: str, login: Login = Login(), *, timeout_s: float = 10.0) -> Client:
    """A configured, not yet connected Client (``async with await connect(...) as c``)."""
    c = Client(url, timeout=timeout_s)
    c.session_timeout = 600_000  # [ms] asyncua servers' maximum: asking for more only draws a warning
    if login.user is not None:
        c.set_user(login.user)
        c.set_password(login.password or "")
    if login.certificate is not None:
        if login.private_key is None:
            raise ValueError("a client certificate needs its private key (--key)")
        uri = await certificate_uri(login.certificate)
        if uri:
            c.application_uri = uri
        from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

        await c.set_security(SecurityPolicyBasic256Sha256, login.certificate, login.private_key,
                             server_certificate=login.server_certificate, mode=ua.MessageSecurityMode.SignAndEncrypt)
    return c


def _plain(v):
    if isinstance(v, _dt.datetime):
        return v.isoformat()
    if isinstance(v, ua.EUInformation):
        return v.DisplayName.Text
    if isinstance(v, ua.Range):
        return [v.Low, v.High]
    if isinstance(v, list):
        return [_plain(x) for x in v]
    return v


async def _value(node):
    dv = await node.read_data_value(raise_on_bad_status=False)
    if not dv.StatusCode.is_good():
        return {"status": dv.StatusCode.name}
    return _plain(dv.Value.Value)


async def _walk(node, path, out, idx):
    for child in await node.get_children():
        cls = await child.read_node_class()
        name = (await child.read_browse_name()).Name
        p = f"{path}.{name}" if path else name
        if cls == ua.NodeClass.Object:
            await _walk(child, p, out, idx)
        elif cls == ua.NodeClass.Method:
            out.append({"path": p, "class": "Method"})
        elif cls == ua.NodeClass.Variable and name not in ("EngineeringUnits", "EURange", "OutputArguments", "InputArguments"):
            unit = None
            for prop in await child.get_properties():
                if (await prop.read_browse_name()).Name == "EngineeringUnits":
                    unit = _plain(await prop.read_value())
            out.append({"path": p, "class": "Variable", "unit": unit, "value": await _value(child)})


async def _browse(url, login):
    async with await connect(url, login) as c:
        idx = await c.get_namespace_index(NAMESPACE)
        out: list = []
        await _walk(c.get_node(ua.NodeId("Tracker", idx)), "", out, idx)
        return out


async def _read(url, paths, login):
    async with await connect(url, login) as c:
        idx = await c.get_namespace_index(NAMESPACE)
        return {p: await _value(c.get_node(ua.NodeId(f"Tracker.{p}", idx))) for p in paths}


async def _call(url, method, login):
    async with await connect(url, login) as c:
        idx = await c.get_namespace_index(NAMESPACE)
        res = await c.get_node(ua.NodeId("Tracker", idx)).call_method(ua.NodeId(f"Tracker.{method}", idx))
        return {"request_id": res[0], "status": res[1]}


def browse(url: str, login: Login = Login()) -> list[dict]:
    """Every variable under Tracker (path, unit, value or its status) and the methods."""
    return asyncio.run(_browse(url, login))


def read(url: str, paths, login: Login = Login()) -> dict:
    """The values of the variables at ``paths`` (e.g. 'State', 'Measured.Position'), or their status."""
    return asyncio.run(_read(url, list(paths), login))


def call(url: str, method: str, login: Login = Login()) -> dict:
    """Call a Tracker method (Track, Hold, Stow, EStop, ResetEStop); {request_id, status}."""
    return asyncio.run(_call(url, method, login))
