"""Operator commands into a running service: one channel that every front end writes to.

The OPC UA server, the operator's web page and the CLI's signal handlers run in their own threads
(or event loops); the cycle runs in its own. They meet here: a front end :meth:`OperatorChannel.submit`s
a command with who gave it and through what, and the cycle :meth:`OperatorChannel.take`s at most one
per control period, before its state stage, and writes it as a ``command`` event (who, through what)
ahead of the state machine's verdict (a transition, or ``refused`` with the reason). Who may give
which command is :mod:`cabletrack.runtime.users`' business, checked by the front end before it submits.
"""

from __future__ import annotations

import queue
import threading
import time as _time
from dataclasses import dataclass, field

from .states import Command

__all__ = ["OperatorRequest", "OperatorChannel"]


@dataclass(frozen=True)
class OperatorRequest:
    """command; user: who gave it ('' for the service itself); source: through what ('opcua', 'web',
    'signal', 'cli', ...); wall_time: when it was submitted [s since the epoch]; id: a number unique
    in this channel (the front end may show it, and the result it gets back names it)."""

    command: Command
    user: str = ""
    source: str = ""
    wall_time: float = field(default_factory=_time.time)
    id: int = 0

    def describe(self) -> str:
        who = self.user or "service"
        return f"{self.command.value} by {who}" + (f" via {self.source}" if self.source else "")


class OperatorChannel:
    """A thread-safe queue of operator requests, first in first out.

    ``submit`` from any thread; ``take`` from the cycle. A request that waits behind others waits a
    control period each: operators do not give several commands a second."""

    def __init__(self) -> None:
        self._q: queue.SimpleQueue[OperatorRequest] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._next_id = 1

    def submit(self, command: Command | str, *, user: str = "", source: str = "") -> OperatorRequest:
        """Queue a command (a Command or its value: 'track', 'stow', 'idle', 'estop', 'reset');
        returns the request. A string that is no command raises ValueError naming the choices."""
        if not isinstance(command, Command):
            try:
                command = Command(str(command).strip().lower())
            except ValueError:
                raise ValueError(f"unknown operator command {command!r}; expected one of "
                                 + ", ".join(c.value for c in Command)) from None
        with self._lock:
            req = OperatorRequest(command, user, source, id=self._next_id)
            self._next_id += 1
        self._q.put(req)
        return req

    def take(self) -> OperatorRequest | None:
        """The oldest waiting request, or None."""
        try:
            return self._q.get_nowait()
        except queue.Empty:
            return None

    def pending(self) -> int:
        return self._q.qsize()
