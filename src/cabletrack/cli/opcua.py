"""`cabletrack opcua cert|browse|read|call`: the OPC UA server's certificate, and a client to
commission a running server (what it publishes, and a command as a given user)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer
from rich.markup import escape

from .common import console, fail, print_json

app = typer.Typer(no_args_is_help=True, help="The OPC UA server of `cabletrack run`: its certificate; browse, read "
                                             "and call a running server as a client.")

_URL = typer.Argument(..., help="The server's endpoint, e.g. opc.tcp://127.0.0.1:4840/cabletrack/")


def _endpoint(url: str) -> str:
    """The URL if it is an OPC UA endpoint (opc.tcp://HOST:PORT/...), else a clear error."""
    from urllib.parse import urlparse

    u = urlparse(url)
    try:
        port = u.port
    except ValueError:
        port = None
    if u.scheme != "opc.tcp" or not u.hostname or port is None:
        fail(f"endpoint {url!r}: expected opc.tcp://HOST:PORT/PATH, e.g. opc.tcp://127.0.0.1:4840/cabletrack/")
    return url


def _login(user, password_stdin, cert, key, server_cert):
    from cabletrack.runtime.opcua.client import Login

    password = None
    if user is not None:
        password = (sys.stdin.readline().rstrip("\r\n") if password_stdin
                    else typer.prompt(f"password of {user}", hide_input=True))
    for opt, p in (("--cert", cert), ("--key", key), ("--server-cert", server_cert)):
        if p is not None and not Path(p).is_file():
            fail(f"{opt} {p}: no such file")
    if (cert is None) != (key is None):
        fail("--cert and --key go together (the client's certificate and its private key)")
    return Login(user, password, None if cert is None else str(cert), None if key is None else str(key),
                 None if server_cert is None else str(server_cert))


def _client(fn, *args):
    """Run a client call; a connection or protocol failure is a clear error."""
    import asyncio

    from asyncua import ua

    try:
        return fn(*args)
    except ua.UaStatusCodeError as err:
        name = type(err).__name__
        hint = {"BadUserAccessDenied": "wrong user or password, or the user's role may not do that",
                "BadIdentityTokenRejected": "the server refuses this kind of login (anonymous?): give --user",
                "BadCertificateUntrusted": "the server does not trust this client certificate: put it in its "
                                           "trusted_clients folder",
                "BadNodeIdUnknown": "no such variable or method (`cabletrack opcua browse` lists them)"}.get(name, "")
        fail(f"the server answered {name}" + (f": {hint}" if hint else f": {err}"), 1)
    except (OSError, asyncio.TimeoutError, TimeoutError) as err:
        fail(f"cannot reach the server: {err or type(err).__name__}", 1)
    except (ua.UaError, ValueError) as err:
        if "No matching endpoints" in str(err):
            fail("the server offers no endpoint with this security: a Basic256Sha256 server needs --cert and --key "
                 "(a NoSecurity server: none)", 1)
        fail(f"OPC UA: {err}", 1)


_USER = typer.Option(None, "--user", help="The user name (the password is asked for).")
_STDIN = typer.Option(False, "--password-stdin", help="Read the password from the first line of stdin (scripts).")
_CERT = typer.Option(None, "--cert", help="The client's certificate (Basic256Sha256 servers).")
_KEY = typer.Option(None, "--key", help="The client's private key (PEM).")
_SCERT = typer.Option(None, "--server-cert", help="The server's certificate, to pin it (else the one offered).")
_JSON = typer.Option(False, "--json", help="Machine-readable output.")


@app.command()
def cert(out: Path = typer.Option(..., "--out", help="The folder for NAME-cert.der and NAME-key.pem."),
         name: str = typer.Option("server", "--name", help="The files' prefix."),
         uri: str = typer.Option(None, "--uri", help="The application URI (default urn:cabletrack:server, or "
                                                     "urn:cabletrack:client:NAME with --client)."),
         host: str = typer.Option(None, "--host", help="The host name in the certificate (default this machine's)."),
         client: bool = typer.Option(False, "--client", help="A client certificate (CLIENT_AUTH) instead."),
         json: bool = _JSON) -> None:
    """A self-signed certificate and its key (valid one year); existing valid files are kept."""
    import asyncio

    from cabletrack.runtime.opcua.security import make_certificate

    uri = uri or (f"urn:cabletrack:client:{name}" if client else "urn:cabletrack:server")
    try:
        c, k = asyncio.run(make_certificate(out, name=name, application_uri=uri, host=host, client=client))
    except OSError as err:
        fail(f"--out {out}: {err.strerror or err}")
    if json:
        print_json({"certificate": str(c), "private_key": str(k), "application_uri": uri})
    else:
        console.print(f"{escape(str(c))} and {escape(str(k))} ({uri})")


@app.command()
def browse(url: str = _URL, user: str = _USER, password_stdin: bool = _STDIN, cert: Path = _CERT, key: Path = _KEY,
           server_cert: Path = _SCERT, json: bool = _JSON) -> None:
    """Every variable under Tracker with its unit and value (or status), and the methods."""
    from cabletrack.runtime.opcua.client import browse as _browse

    rows = _client(_browse, _endpoint(url), _login(user, password_stdin, cert, key, server_cert))
    if json:
        print_json(rows)
        return
    for r in rows:
        unit = f" [{r['unit']}]" if r.get("unit") else ""
        val = "(method)" if r["class"] == "Method" else r["value"]
        console.print(f"{escape(r['path'])}{escape(unit)} = {escape(str(val))}", soft_wrap=True)


@app.command()
def read(url: str = _URL, paths: list[str] = typer.Argument(..., help="Variables under Tracker, e.g. State "
                                                                       "Measured.Position."),
         user: str = _USER, password_stdin: bool = _STDIN, cert: Path = _CERT, key: Path = _KEY,
         server_cert: Path = _SCERT, json: bool = _JSON) -> None:
    """The values of some variables (or their status, e.g. BadNoData)."""
    from cabletrack.runtime.opcua.client import read as _read

    values = _client(_read, _endpoint(url), paths, _login(user, password_stdin, cert, key, server_cert))
    if json:
        print_json(values)
        return
    for p, v in values.items():
        console.print(f"{escape(p)} = {escape(str(v))}", soft_wrap=True)


@app.command()
def call(url: str = _URL, method: str = typer.Argument(..., help="Track | Hold | Stow | EStop | ResetEStop."),
         user: str = _USER, password_stdin: bool = _STDIN, cert: Path = _CERT, key: Path = _KEY,
         server_cert: Path = _SCERT, json: bool = _JSON) -> None:
    """Give a command as a user (the server checks the user's role)."""
    from cabletrack.runtime.opcua.client import call as _call
    from cabletrack.runtime.opcua.space import METHODS

    names = [m[0] for m in METHODS]
    if method not in names:
        fail(f"method {method!r}: expected one of {', '.join(names)}")
    res = _client(_call, _endpoint(url), method, _login(user, password_stdin, cert, key, server_cert))
    if json:
        print_json(res)
    else:
        console.print(escape(res["status"]))
