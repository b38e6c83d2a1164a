"""The live feed: one thread that turns the status board's snapshots into the page's messages.

:class:`LiveFeed` waits on :meth:`StatusBoard.wait_newer` (in its own thread, so the cycle never
waits for a browser), builds each cycle's message once (the row of :mod:`cabletrack.web.data`,
the cables' shapes at the measured pose, the cycle's events, the health, the cameras and the
latencies), keeps the recent rows for pages that open later, and hands every message to the
connected pages' queues (``asyncio`` queues, filled through their event loop). The cameras'
frame views go out at most every ``view_period_s`` of wall time.
"""

from __future__ import annotations

import asyncio
import threading
import time as _time
from collections import deque

import numpy as np

from cabletrack.runtime.status import StatusBoard, event_dict

from .data import pose7, row_from_snapshot
from .scene import CableShapes
from .views import view_dict

__all__ = ["LiveFeed", "ROWS_KEPT"]

ROWS_KEPT = 20000  # rows a newly opened page receives (at 5 s a cycle: more than a day)
QUEUE_SIZE = 64  # messages waiting for a slow page before it is dropped


def _uncertainty(snap) -> list | None:
    """The measured position's 1-sigma ellipsoid: [radius along its axes (3) [m], orientation as a
    quaternion xyzw] from the covariance's position block, or None."""
    if not snap.measured_valid or snap.covariance is None:
        return None
    P = np.asarray(snap.covariance, float)[3:, 3:]
    if not np.all(np.isfinite(P)):
        return None
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    if np.linalg.det(V) < 0:
        V[:, 0] = -V[:, 0]
    T = np.eye(4)
    T[:3, :3] = V
    q = pose7(T)[3:]
    return [round(float(np.sqrt(max(x, 0.0))), 6) for x in w] + q


def status_message(snap, shapes, events) -> dict:
    """The page's message for one snapshot (type 'cycle')."""
    d = snap.to_dict()
    return {"type": "cycle", "row": row_from_snapshot(snap), "cables": shapes, "uncertainty": _uncertainty(snap),
            "events": events, "state_reason": d["state_reason"], "state_since": d["state_since"],
            "health": d["health"], "cameras": d["cameras"],
            "latency_s": {k: round(float(v), 5) for k, v in d["latency_s"].items()},
            "true_position_error_m": d["true_position_error_m"]}


class LiveFeed:
    """Snapshots -> messages for the pages (module docstring). plant: for the cables' shapes;
    kinematics: the cable model ('catenary': with sag)."""

    def __init__(self, board: StatusBoard, plant, *, kinematics: str = "catenary", view_period_s: float = 0.25):
        self.board, self.view_period_s = board, float(view_period_s)
        self.shapes = CableShapes(plant, kinematics=kinematics)
        self.rows: deque = deque(maxlen=ROWS_KEPT)
        self.events: deque = deque(maxlen=1000)
        self.last: dict | None = None
        self._clients: set[tuple[asyncio.AbstractEventLoop, asyncio.Queue]] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._event_id = 0
        self._thread = threading.Thread(target=self._run, name="web-feed", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """End the feed; every page's stream is told to close (None in its queue)."""
        self._stop.set()
        self._thread.join(timeout=5)
        self._send(None)

    # --- the pages' side ----------------------------------------------------------------------
    def subscribe(self) -> asyncio.Queue:
        """A queue of messages for one page (call from its event loop)."""
        q: asyncio.Queue = asyncio.Queue(maxsize=QUEUE_SIZE)
        with self._lock:
            self._clients.add((asyncio.get_running_loop(), q))
        return q

    def unsubscribe(self, q: asyncio.Queue) -> None:
        with self._lock:
            self._clients = {c for c in self._clients if c[1] is not q}

    def snapshot(self) -> dict:
        """What a page opening now receives first: the kept rows (as columns), events, the last message."""
        with self._lock:
            rows, events, last = list(self.rows), list(self.events), self.last
        from .data import ROW_FIELDS

        cols = {k: [r[k] for r in rows] for k in ROW_FIELDS}
        return {"type": "history", "history": {**cols, "events": events, "error_of": "measured",
                                               "sigma_of": "sqrt(trace) of the position covariance",
                                               "shapes": {"index": [], "cables": []}, "tables": []},
                "last": last}

    # --- the feed's thread ----------------------------------------------------------------------
    def _send(self, msg: dict) -> None:
        with self._lock:
            clients = list(self._clients)
        for loop, q in clients:
            def put(q=q):
                if q.full():  # a page that does not keep up loses its oldest message, not the others'
                    q.get_nowait()
                q.put_nowait(msg)
            try:
                loop.call_soon_threadsafe(put)
            except RuntimeError:  # its loop is closed
                self.unsubscribe(q)

    def _run(self) -> None:
        version, next_views = 0, 0.0
        while not self._stop.is_set():
            v, snap = self.board.wait_newer(version, 0.2)
            if v != version and snap is not None:
                version = v
                T = snap.measured_T_W_R if snap.measured_valid else None
                T = T if T is not None else (snap.true_T_W_R if snap.true_T_W_R is not None else snap.target_T_W_R)
                try:
                    shapes = self.shapes.at(T)
                except Exception:  # noqa: BLE001 - a model failure must not stop the feed; chords are drawn
                    shapes = None
                new = [event_dict(i, e) for i, e in self.board.events_since(self._event_id)]
                if new:
                    self._event_id = new[-1]["id"]
                msg = status_message(snap, shapes, new)
                with self._lock:
                    self.rows.append(msg["row"])
                    self.events.extend(new)
                    self.last = msg
                self._send(msg)
            now = _time.perf_counter()
            if now >= next_views:
                views = self.board.views()
                if views:
                    next_views = now + self.view_period_s
                    self._send({"type": "views", "views": [view_dict(x) for x in views.values()]})
