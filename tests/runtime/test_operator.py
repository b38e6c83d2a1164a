"""The operator channel: first in first out across threads, commands by name, a clear error for others;
and through a running cycle: an operator's stow is a ``command`` event naming who gave it, then STOW."""

from __future__ import annotations

import threading

import pytest

from cabletrack.runtime.operator import OperatorChannel
from cabletrack.runtime.states import Command


def test_fifo_across_threads():
    ch = OperatorChannel()
    threads = [threading.Thread(target=lambda i=i: [ch.submit("track", user=f"u{i}")
                                                     for _ in range(50)]) for i in range(4)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    got = []
    while (r := ch.take()) is not None:
        got.append(r)
    assert len(got) == 200 and len({r.id for r in got}) == 200
    assert [r.id for r in got] == sorted(r.id for r in got)  # ids are handed out in queue order
    assert ch.take() is None


def test_names_and_errors():
    ch = OperatorChannel()
    r = ch.submit(" STOW ", user="alice", source="web")
    assert r.command is Command.STOW and r.describe() == "stow by alice via web"
    with pytest.raises(ValueError, match="unknown operator command 'park'.*track, hold, stow, idle, estop, reset"):
        ch.submit("park")
    assert ch.pending() == 1


def test_stow_through_a_running_cycle(tmp_path):
    from cabletrack.runtime.status import StatusBoard
    from cabletrack.runtime.telemetry import read_events
    import datetime as dt

    from cabletrack.runtime.backends import SourceClock
    from cabletrack.runtime.config import default_config, resolve
    from cabletrack.runtime.cycle import Backends, Cycle
    from cabletrack.runtime.telemetry import TelemetryWriter
    from cabletrack.runtime.twin import twin_backends

    start = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)
    cfg, plant = resolve(default_config("mosaic-30m", "twin", start_utc=start,
                                        end_utc=start + dt.timedelta(minutes=2), speed="max"))
    clock = SourceClock(start - dt.timedelta(minutes=5))
    frames, drives, weather, world = twin_backends(cfg, plant, clock, seed=0)
    writer = TelemetryWriter(tmp_path / "run.sqlite", cables=drives.cables)
    cycle = Cycle(cfg, plant, Backends(frames, drives, weather, clock, world.truth), writer,
                  operator=OperatorChannel(), status=StatusBoard())
    cycle.operator.submit("stow", user="alice", source="test")
    out = cycle.run()
    writer.close()
    ev = read_events(tmp_path / "run.sqlite")
    cmd = ev[ev["kind"] == "command"]
    assert list(cmd["reason"]) == ["stow by alice via test"]
    after = ev[ev.index > cmd.index[0]]
    assert (after["kind"] == "transition").any() and after[after["kind"] == "transition"]["to_state"].iloc[0] == "STOW"
    assert out.state == "STOW"
    snap = cycle.status.latest()
    assert snap is not None and snap.cycle == out.cycles - 1 and snap.state == "STOW"
    assert snap.tension_bounds_n[0] < snap.tension_bounds_n[1]
    assert [c.name for c in snap.cameras] == list(cycle.cameras) and all(c.frames > 0 for c in snap.cameras)
    kinds = [e.kind for _, e in cycle.status.events_since(0)]
    assert "command" in kinds and kinds.index("command") < len(kinds) - 1
