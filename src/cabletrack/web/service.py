"""What the command line starts: the live page beside ``cabletrack run``, a recording's page.

:func:`start_live` binds the port, starts the feed and the server and returns a :class:`LivePage`
to stop after the safe state; :func:`start_recorded` serves a history. Both raise
:class:`~cabletrack.web.server.WebError` (a port in use, a users file that cannot be read) before
anything runs, so that a service never starts half of itself.
"""

from __future__ import annotations

from dataclasses import dataclass

from .app import make_app
from .live import LiveFeed
from .scene import scene_dict
from .server import WebError, WebServer

__all__ = ["LivePage", "start_live", "start_recorded", "load_users_or_none", "WebError"]


def load_users_or_none(path):
    """The Users of ``path`` (None: no file given). WebError names a file that cannot be used."""
    if path is None:
        return None
    from cabletrack.runtime.users import UsersError, load_users

    try:
        return load_users(path)
    except UsersError as err:
        raise WebError(f"web.users: {err}") from None


@dataclass
class LivePage:
    server: WebServer
    feed: LiveFeed

    @property
    def url(self) -> str:
        return self.server.url

    def stop(self) -> None:
        self.feed.stop()  # the pages' streams close first, then the server
        self.server.stop()


def start_live(web, plant, board, operator, *, kinematics: str = "catenary") -> LivePage:
    """Serve the live page for a run: ``web`` is the run configuration's [web] section (host, port,
    users); board: the StatusBoard the cycle publishes on; operator: the OperatorChannel it takes from."""
    users = load_users_or_none(web.users)
    feed = LiveFeed(board, plant, kinematics=kinematics)
    server = WebServer(make_app(scene_dict(plant), users=users, operator=operator, feed=feed), web.host, web.port)
    server.start()  # the port is bound first: a port in use raises here, before the feed starts
    feed.start()
    return LivePage(server, feed)


def start_recorded(history: dict, plant, *, host: str = "127.0.0.1", port: int = 8765) -> WebServer:
    """Serve a recording's page (``data.load_history``'s history)."""
    return WebServer(make_app(scene_dict(plant), history=history), host, port).start()
