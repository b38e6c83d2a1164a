"""The page's server in a thread beside the service: uvicorn on a socket bound before it starts.

:class:`WebServer` binds its socket at once (so a port in use is a clear :class:`WebError` before
the service starts anything), runs uvicorn in a daemon thread, and :meth:`WebServer.stop` ends it
(the open pages' connections are closed) and joins the thread.
"""

from __future__ import annotations

import errno
import socket
import threading
import time as _time

__all__ = ["WebError", "WebServer"]


class WebError(RuntimeError):
    """The page's server cannot start; the message says why and what to change."""


def bind(host: str, port: int) -> socket.socket:
    """A listening TCP socket on host:port (port 0: any free one); WebError names a port in use."""
    try:
        info = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
    except socket.gaierror as err:
        raise WebError(f"web.host = {host!r}: not an address of this machine ({err})") from None
    sock = socket.socket(info[0], socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(info[4])
        sock.listen(64)
    except OSError as err:
        sock.close()
        if err.errno == errno.EADDRINUSE:
            raise WebError(f"web.port = {port}: the port is in use on {host}; stop what uses it or choose "
                           "another port ([web] port in run.toml, or --web-port)") from None
        raise WebError(f"web: cannot listen on {host}:{port}: {err.strerror}") from None
    sock.set_inheritable(True)
    return sock


class WebServer:
    """uvicorn serving ``app`` on host:port in a thread (module docstring)."""

    def __init__(self, app, host: str = "127.0.0.1", port: int = 8765):
        import uvicorn

        self.sock = bind(host, port)
        self.host, self.port = host, self.sock.getsockname()[1]
        config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off", ws="websockets-sansio",
                                timeout_graceful_shutdown=2)
        self.server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._serve, name="web-server", daemon=True)
        self._error: BaseException | None = None

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def _serve(self) -> None:
        try:
            self.server.run(sockets=[self.sock])
        except BaseException as err:  # noqa: BLE001 - reported by start()
            self._error = err

    def start(self, timeout_s: float = 10.0) -> "WebServer":
        """Start serving; returns when the server answers (WebError if it did not start)."""
        self._thread.start()
        t_end = _time.monotonic() + timeout_s
        while not self.server.started:
            if self._error is not None or not self._thread.is_alive():
                self.sock.close()
                raise WebError(f"web: the server did not start: {self._error}")
            if _time.monotonic() > t_end:
                self.stop()
                raise WebError(f"web: the server did not start within {timeout_s:g} s")
            _time.sleep(0.01)
        return self

    def stop(self) -> None:
        self.server.should_exit = True
        self._thread.join(timeout=10)
        self.sock.close()
