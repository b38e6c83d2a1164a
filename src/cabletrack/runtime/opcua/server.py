"""The OPC UA server of the running service, in its own thread with its own asyncio event loop.

:class:`OpcuaServer` checks everything it needs (the users file, the certificates, the trusted
folder, a free port) before it starts, starts asyncua's server (about 3 s: the standard address
space), builds the tracker's address space (:mod:`.space`) and then writes each Snapshot the cycle
publishes on the :class:`~cabletrack.runtime.status.StatusBoard` as soon as it is published, with
its events (as OPC UA events of ``TrackerEventType`` on ``Tracker`` too). The methods submit to the
:class:`~cabletrack.runtime.operator.OperatorChannel` in the session's user's name after
:func:`~cabletrack.runtime.users.may_command` allowed it; a refused call is ``BadUserAccessDenied``.

The service starts it before the first cycle (:meth:`OpcuaServer.start` returns once clients can
connect, or raises :class:`OpcuaError` and leaves nothing running) and stops it after the safe state.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import threading
import time as _time
from pathlib import Path

from cabletrack.runtime.operator import OperatorChannel
from cabletrack.runtime.states import Command
from cabletrack.runtime.status import StatusBoard
from cabletrack.runtime.users import Users, UsersError, load_users, may_command

from .config import OpcuaConfig

__all__ = ["OpcuaError", "OpcuaServer", "check_port", "start_for_run"]

_log = logging.getLogger(__name__)
_POLL_S = 0.25  # how long one wait for a snapshot lasts: the stop's latency


class OpcuaError(ValueError):
    """The OPC UA server cannot start; the message says what was wrong and what was expected."""


def check_port(host: str, port: int) -> None:
    """Raise OpcuaError when ``host:port`` cannot be listened on (in use, or not an address here)."""
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server does
        try:
            s.bind((host, port))
        except OSError as err:
            raise OpcuaError(f"opcua: cannot listen on {host}:{port}: {err.strerror or err}; "
                             "is another server on that port? set [opcua] port (or host)") from None


class OpcuaServer:
    """The server for one service. config: the [opcua] section (paths already resolved); operator,
    status: the cycle's channel and board; cables, cameras: their names (the arrays' order and the
    camera objects); health_names: the watchdogs known at the start (others appear when published);
    users: the users (default: config.users loaded)."""

    def __init__(self, config: OpcuaConfig, *, operator: OperatorChannel, status: StatusBoard, cables=(),
                 cameras=(), health_names=(), users: Users | None = None):
        self.config, self.operator, self.status = config, operator, status
        self.cables, self.cameras, self.health_names = list(cables), list(cameras), list(health_names)
        self.users = users
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self.start_s = float("nan")  # wall time of the start-up [s]
        self.updates = 0  # snapshots written

    @property
    def endpoint(self) -> str:
        return self.config.endpoint

    # --- the caller's thread --------------------------------------------------------------------
    def _check(self) -> None:
        c = self.config
        if self.users is None and c.users is not None:
            try:
                self.users = load_users(c.users)
            except UsersError as err:
                raise OpcuaError(f"opcua.users: {err}") from None
        if self.users is not None and len(self.users) == 0 and not c.allow_anonymous:
            raise OpcuaError(f"opcua.users = {c.users!r} has no users: nobody could connect "
                             "(add one with `cabletrack users add FILE NAME --role operator`)")
        if c.security == "basic256sha256":
            for key in ("certificate", "private_key"):
                if not Path(getattr(c, key)).is_file():
                    raise OpcuaError(f"opcua.{key} = {getattr(c, key)!r}: no such file "
                                     "(`cabletrack opcua cert --out DIR` makes the server's certificate and key)")
            if not Path(c.trusted_clients).is_dir():
                raise OpcuaError(f"opcua.trusted_clients = {c.trusted_clients!r}: no such folder "
                                 "(the folder of the client certificates that may connect)")
        check_port(c.host, c.port)

    def start(self, timeout_s: float = 60.0) -> "OpcuaServer":
        """Check, start and return once clients can connect; OpcuaError (nothing left running) else."""
        self._check()
        if self.config.security == "none":
            _log.warning("OPC UA security = none: user passwords travel in clear; use basic256sha256 "
                         "unless the network is trusted")
        t0 = _time.perf_counter()
        self._thread = threading.Thread(target=self._thread_main, name="opcua-server", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s):
            self.stop()
            raise OpcuaError(f"opcua: the server did not start within {timeout_s:g} s")
        if self._error is not None:
            self._thread.join(10.0)
            err, self._error = self._error, None
            if isinstance(err, OpcuaError):
                raise err
            if isinstance(err, OSError):
                raise OpcuaError(f"opcua: cannot listen on {self.config.host}:{self.config.port}: "
                                 f"{err.strerror or err}; set [opcua] port (or host)") from None
            raise OpcuaError(f"opcua: the server failed to start: {type(err).__name__}: {err}") from None
        self.start_s = _time.perf_counter() - t0
        return self

    def stop(self, timeout_s: float = 15.0) -> None:
        """Stop serving (clients are disconnected) and end the thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # --- the server's thread ------------------------------------------------------------------
    def _thread_main(self) -> None:
        try:
            asyncio.run(self._serve())
        except BaseException as err:  # noqa: BLE001 - reported to start() or logged
            if not self._ready.is_set():
                self._error = err
                self._ready.set()
            else:
                _log.exception("the OPC UA server stopped on an error")

    async def _build(self):
        from asyncua import Server, ua

        from .security import Permissions, UsersManager, certificate_validator
        from .space import TrackerSpace

        c = self.config
        server = Server(user_manager=UsersManager(self.users, allow_anonymous=c.allow_anonymous))
        await server.init()
        server.set_endpoint(c.endpoint)
        server.set_server_name("cabletrack tracker")
        await server.set_application_uri(c.application_uri)
        policy = (ua.SecurityPolicyType.NoSecurity if c.security == "none"
                  else ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt)
        server.set_security_policy([policy], permission_ruleset=Permissions())
        tokens = [ua.UserNameIdentityToken] + ([ua.AnonymousIdentityToken] if c.allow_anonymous else [])
        server.set_identity_tokens(tokens)
        if c.security == "basic256sha256":
            await server.load_certificate(c.certificate)
            await server.load_private_key(c.private_key)
            server.set_certificate_validator(await certificate_validator(c.trusted_clients))
        space = TrackerSpace(server, cables=self.cables, cameras=self.cameras, health_names=self.health_names,
                             events_kept=c.events_kept)
        await space.build(self._method)
        return server, space

    async def _serve(self) -> None:
        server, space = await self._build()
        await server.start()
        try:
            loop = asyncio.get_running_loop()
            last_event = 0
            version, snap = self.status.wait_newer(-1, 0.0)  # the version and its snapshot, together
            self._ready.set()
            while not self._stop.is_set():
                if snap is not None:
                    events = self.status.events_since(last_event)
                    if events:
                        last_event = events[-1][0]
                    try:
                        await space.update(snap, events)
                        self.updates += 1
                    except Exception:  # noqa: BLE001 - one bad snapshot must not end the server
                        _log.exception("OPC UA: cycle %s could not be published", snap.cycle)
                v, s = await loop.run_in_executor(None, self.status.wait_newer, version, _POLL_S)
                snap = s if v > version else None
                version = v
        finally:
            await server.stop()

    def _method(self, command: str):
        from asyncua import ua

        from .security import session_user

        cmd = Command(command)

        async def call(parent, *args):
            user = session_user()
            if user is None or not may_command(user.cabletrack_role, cmd):
                return ua.StatusCode(ua.StatusCodes.BadUserAccessDenied)
            req = self.operator.submit(cmd, user=user.name or "", source="opcua")
            return [ua.Variant(req.id, ua.VariantType.UInt32),
                    ua.Variant(f"queued as request {req.id}: {req.describe()}; the next cycle takes it "
                               "(Tracker.State and the events show the verdict)", ua.VariantType.String)]

        return call


def start_for_run(cfg, operator: OperatorChannel, status: StatusBoard, *, cables=()) -> OpcuaServer | None:
    """The started server of a resolved RunConfig ``cfg`` (its [opcua] section), or None when it is
    not enabled. cables: the drives' cable names (the arrays' order). Raises OpcuaError."""
    c = cfg.opcua
    if not c.enabled:
        return None
    health = ([f"camera {n}" for n in cfg.cameras] + ["pose"]
              + (["drives"] if cfg.backend.drives != "none" else []) + ["cycle", "wind"])
    return OpcuaServer(c, operator=operator, status=status, cables=cables, cameras=cfg.cameras,
                       health_names=health).start()
