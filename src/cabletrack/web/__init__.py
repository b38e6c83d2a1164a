"""The operator's web page: the live plant in 3D, its time series, the cameras, the events and the
operator's commands, served by ``cabletrack run``; the same page for recorded runs (``cabletrack
view``) and as ``simulate``'s self-contained report.html. See docs/web.md.

Modules: ``scene`` (the plant's geometry and limits, the cables' shapes), ``data`` (the page's rows,
live and recorded), ``views`` (the cameras' thumbnails), ``live`` (the feed from the status board),
``auth`` (sessions and CSRF tokens over the users file), ``app`` (the ASGI application), ``page``
(the HTML, served or self-contained), ``server`` (uvicorn in a thread), ``service`` (what
``cabletrack run`` and ``cabletrack view`` start).
"""
