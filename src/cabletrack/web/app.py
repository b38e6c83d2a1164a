"""The operator's page as an ASGI application (Starlette): live from a running service, or a recording.

Routes::

    GET  /               the page                  GET  /static/...   its scripts, styles, libraries
    GET  /api/scene      the plant (cabletrack.web.scene) and the mode (live | recorded)
    GET  /api/history    a recording's history (recorded); the kept rows (live)
    WS   /ws             live: the kept rows, then one message per cycle and the cameras' views
    GET  /api/session    the logged-in user, role and CSRF token (user null without a session)
    POST /api/login      {name, password} -> a session cookie (HttpOnly, SameSite=Strict) and the CSRF token
    POST /api/logout
    POST /api/command    {command}: needs the session, its CSRF token (X-CSRF-Token), a same-origin
                         request, and a role that may give it (403 otherwise); queued on the operator channel

Every answer carries a Content-Security-Policy that allows this server only (scripts, styles,
connections): the page loads nothing from anywhere else, and nothing it shows can run as a script.
"""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from cabletrack.runtime.states import Command

from .auth import COOKIE, CSRF_HEADER, Sessions, may_command
from .page import STATIC, page_html

__all__ = ["make_app"]

CSP = ("default-src 'none'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
       "connect-src 'self'; font-src 'self'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'")
_HEADERS = {"Content-Security-Policy": CSP, "X-Content-Type-Options": "nosniff", "Referrer-Policy": "no-referrer",
            "X-Frame-Options": "DENY", "Cache-Control": "no-store"}


def _json(data, status: int = 200) -> Response:
    return Response(json.dumps(data, allow_nan=False, separators=(",", ":")), status_code=status,
                    media_type="application/json", headers=_HEADERS)


def _same_origin(request) -> bool:
    """Whether a request's Origin (when the browser sends one) is this server's own."""
    origin = request.headers.get("origin")
    if origin is None:
        return True  # not a browser's cross-site request (those always carry Origin for POST and WebSockets)
    host = request.headers.get("host", "")
    return origin in (f"http://{host}", f"https://{host}")


def make_app(scene: dict, *, users=None, operator=None, feed=None, history: dict | None = None) -> Starlette:
    """The page's application. scene: ``scene_dict(plant)``; users: the Users who may log in (None:
    nobody); live: ``operator`` (OperatorChannel) and ``feed`` (LiveFeed); recorded: ``history``."""
    live = feed is not None
    sessions = Sessions(users)
    mode = "live" if live else "recorded"
    index = page_html(mode=mode, title=f"cabletrack: {scene['plant']}")

    def session_of(request):
        return sessions.get(request.cookies.get(COOKIE))

    async def home(request: Request):
        return HTMLResponse(index, headers=_HEADERS)

    async def api_scene(request: Request):
        return _json({**scene, "mode": mode, "logins": users is not None and len(users) > 0})

    async def api_history(request: Request):
        if live:
            return _json(feed.snapshot())
        return _json({"type": "history", "history": history, "last": None})

    async def api_session(request: Request):
        s = session_of(request)
        if s is None:
            return _json({"user": None})
        return _json({"user": s.user, "role": s.role, "csrf": s.csrf})

    async def login(request: Request):
        if not _same_origin(request):
            return _json({"error": "cross-site login refused"}, 403)
        if users is None:
            return _json({"error": "no users file: this page shows, nobody commands (run.toml [web] users)"}, 403)
        try:
            body = await request.json()
            name, password = str(body["name"]), str(body["password"])
        except (ValueError, KeyError, TypeError):
            return _json({"error": "expected JSON {name, password}"}, 400)
        s = await asyncio.get_running_loop().run_in_executor(None, sessions.login, name, password)
        if s is None:
            return _json({"error": "wrong name or password"}, 401)
        r = _json({"user": s.user, "role": s.role, "csrf": s.csrf})
        r.set_cookie(COOKIE, s.token, httponly=True, samesite="strict", path="/")
        return r

    async def logout(request: Request):
        sessions.logout(request.cookies.get(COOKIE))
        r = _json({"ok": True})
        r.delete_cookie(COOKIE, path="/", httponly=True, samesite="strict")
        return r

    async def command(request: Request):
        s = session_of(request)
        if s is None:
            return _json({"error": "log in to give commands"}, 401)
        if not _same_origin(request):
            return _json({"error": "cross-site command refused"}, 403)
        if not Sessions.csrf_ok(s, request.headers.get(CSRF_HEADER)):
            return _json({"error": "missing or wrong CSRF token (X-CSRF-Token)"}, 403)
        try:
            body = await request.json()
            c = Command(str(body["command"]).strip().lower())
        except (ValueError, KeyError, TypeError):
            return _json({"error": "expected JSON {command}: one of " + ", ".join(x.value for x in Command)}, 400)
        if not may_command(s.role, c):
            return _json({"error": f"{s.user} ({s.role}) may not give {c.value}"}, 403)
        if operator is None:
            return _json({"error": "a recording: there is no service to command"}, 409)
        req = operator.submit(c, user=s.user, source="web")
        return _json({"id": req.id, "command": c.value, "user": s.user}, 202)

    async def ws(websocket: WebSocket):
        if not live or not _same_origin(websocket):
            await websocket.close(code=1008)
            return
        await websocket.accept()
        q = feed.subscribe()
        try:
            await websocket.send_text(json.dumps(feed.snapshot(), allow_nan=False))
            while (msg := await q.get()) is not None:  # None: the feed has ended
                await websocket.send_text(json.dumps(msg, allow_nan=False))
            await websocket.close(code=1001)
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            feed.unsubscribe(q)

    async def favicon(request: Request):
        return Response(status_code=204)

    routes = [Route("/", home), Route("/favicon.ico", favicon), Route("/index.html", home), Route("/api/scene", api_scene),
              Route("/api/history", api_history), Route("/api/session", api_session),
              Route("/api/login", login, methods=["POST"]), Route("/api/logout", logout, methods=["POST"]),
              Route("/api/command", command, methods=["POST"]), WebSocketRoute("/ws", ws),
              Mount("/static", StaticFiles(directory=str(STATIC)), name="static")]
    return Starlette(routes=routes)
