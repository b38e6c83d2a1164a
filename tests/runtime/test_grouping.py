"""Frame sets across cameras: in order, out of order, a camera missing, a camera late beyond the
deadline, duplicated frame ids, clock jumps, by frame id and by timestamp. The truth is the trigger
each frame was made for: every released set holds only frames of one trigger, nothing is released
twice, and every frame is either in a set or counted as dropped."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest

from cabletrack.runtime.backends import Frame
from cabletrack.runtime.grouping import FrameGrouper

T0 = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)
CAMS = ("a", "b", "c")
PERIOD = 0.1


def at(s: float) -> dt.datetime:
    return T0 + dt.timedelta(seconds=s)


def frame(cam, k, jitter_s=0.0) -> Frame:
    return Frame(cam, k, at(k * PERIOD + jitter_s))


def run(g: FrameGrouper, frames, nows=None):
    out = []
    for i, f in enumerate(frames):
        out += g.add(f, None if nows is None else nows[i])
    return out


def accounted(g, sets, frames):
    """Every frame is in exactly one released set or counted dropped; each set is one trigger."""
    in_sets = sum(len(s.frames) for s in sets) + sum(len(s.frames) for s in g.flush())
    assert in_sets + sum(g.dropped.values()) == len(frames)
    for s in sets:
        assert len({f.frame_id for f in s.frames.values()}) == 1
        assert set(s.frames) | set(s.missing) == set(CAMS) and not set(s.frames) & set(s.missing)


@pytest.mark.parametrize("by", ["frame_id", "timestamp"])
def test_in_order(by):
    g = FrameGrouper(CAMS, by=by, tolerance_s=0.02, deadline_s=0.25)
    frames = [frame(c, k, 0.003 * i) for k in range(20) for i, c in enumerate(CAMS)]
    sets = run(g, frames)
    assert [next(iter(s.frames.values())).frame_id for s in sets] == list(range(20))
    assert all(s.complete and s.reason == "complete" for s in sets)
    assert sets[3].time == at(0.3) and list(sets[3].frames) == list(CAMS)
    assert not g.dropped and g.open_sets == 0
    accounted(g, sets, frames)


@pytest.mark.parametrize("by", ["frame_id", "timestamp"])
def test_out_of_order_across_cameras(by):
    """Each camera in order, cameras interleaved at random (within the deadline): every set complete."""
    rng = np.random.default_rng(7)
    frames = [frame(c, k, 0.004 * i) for k in range(30) for i, c in enumerate(CAMS)]
    arrival = [f.timestamp.timestamp() + rng.uniform(0, 0.15) for f in frames]  # up to 1.5 periods late
    order = np.argsort(arrival, kind="stable")
    # keep each camera's own order (a camera's link is FIFO)
    per_cam = {c: [f for f in frames if f.camera == c] for c in CAMS}
    seq = [per_cam[frames[i].camera].pop(0) for i in order]
    nows = [max(f.timestamp for f in seq[: j + 1]) for j in range(len(seq))]
    g = FrameGrouper(CAMS, by=by, tolerance_s=0.02, deadline_s=0.3)
    sets = run(g, seq, nows)
    assert all(s.complete for s in sets) and len(sets) == 30 and not g.dropped
    assert [next(iter(s.frames.values())).frame_id for s in sets] == list(range(30))
    accounted(g, sets, seq)


def test_reordered_within_one_camera_drops_the_late_frame():
    g = FrameGrouper(CAMS, deadline_s=0.25)
    frames = [frame("a", 0), frame("b", 0), frame("b", 1), frame("c", 1), frame("a", 1), frame("c", 0)]
    sets = run(g, frames)
    # a's frame 1 completes set 1, which releases set 0 without c; c's frame 0 then comes too late
    assert [(s.key, s.missing, s.reason) for s in sets] == [(0, ("c",), "superseded"), (1, (), "complete")]
    assert g.dropped == {"late": 1} and g.dropped_by_camera == {"c": 1}
    accounted(g, sets, frames)


@pytest.mark.parametrize("by", ["frame_id", "timestamp"])
def test_a_camera_missing_does_not_stall(by):
    """Camera c sends nothing: each set is released at its deadline, naming c, without waiting longer."""
    g = FrameGrouper(CAMS, by=by, tolerance_s=0.02, deadline_s=0.25)
    frames = [frame(c, k) for k in range(20) for c in ("a", "b")]
    sets = run(g, frames)
    assert all(s.missing == ("c",) for s in sets)
    # set k is released when the clock (the frames' time) reaches k * 0.1 + 0.25: at frame k + 3
    assert [next(iter(s.frames.values())).frame_id for s in sets] == list(range(17))
    assert all(s.reason == "deadline" for s in sets)
    assert g.open_sets == 3  # 17, 18, 19 still wait, none longer than the deadline
    accounted(g, sets, frames)


def test_a_camera_late_beyond_the_deadline():
    """c's frames arrive 0.4 s after their trigger (deadline 0.25 s): the sets go without c, and c's
    frames are dropped as late, counted."""
    g = FrameGrouper(CAMS, deadline_s=0.25)
    events = []
    for k in range(20):
        events += [(at(k * PERIOD), frame("a", k)), (at(k * PERIOD), frame("b", k)),
                   (at(k * PERIOD + 0.4), frame("c", k))]
    events.sort(key=lambda e: e[0])
    sets = run(g, [f for _, f in events], [t for t, _ in events])
    assert sets and all(s.missing == ("c",) for s in sets)
    assert g.dropped["late"] == sum(1 for _, f in events if f.camera == "c") - sum(
        1 for s in g.flush() if "c" in s.frames)


def test_a_camera_late_within_the_deadline_is_waited_for():
    g = FrameGrouper(CAMS, deadline_s=0.25)
    events = []
    for k in range(20):
        events += [(at(k * PERIOD), frame("a", k)), (at(k * PERIOD), frame("b", k)),
                   (at(k * PERIOD + 0.2), frame("c", k))]
    events.sort(key=lambda e: e[0])
    sets = run(g, [f for _, f in events], [t for t, _ in events])
    assert all(s.complete for s in sets) and len(sets) == 20 and not g.dropped


def test_duplicated_frame_ids():
    g = FrameGrouper(CAMS, deadline_s=0.25)
    frames = [frame("a", 0), frame("a", 0), frame("b", 0), frame("c", 0), frame("c", 0), frame("a", 1)]
    sets = run(g, frames)
    assert [(s.key, s.complete) for s in sets] == [(0, True)]
    assert g.dropped == {"duplicate": 1, "late": 1}  # the second c 0 comes after set 0 was released
    accounted(g, sets, frames)


def test_duplicate_in_timestamp_mode():
    g = FrameGrouper(CAMS, by="timestamp", tolerance_s=0.02, deadline_s=0.25)
    frames = [frame("a", 0), frame("a", 0, 0.01), frame("b", 0, 0.005), frame("c", 0, -0.01)]
    sets = run(g, frames)
    assert len(sets) == 1 and sets[0].complete and g.dropped == {"duplicate": 1}
    assert sets[0].time == at(-0.01) and sets[0].key == at(0)  # key: the first frame's time


def test_clock_jump_forward_releases_what_waited():
    """A gap of an hour in the recording: the set that waited for c is released at the first frame
    after the gap, naming c, and grouping goes on."""
    g = FrameGrouper(CAMS, deadline_s=0.25)
    before = [frame(c, 0) for c in CAMS] + [frame("a", 1), frame("b", 1)]
    after = [Frame(c, 2, at(3600.0)) for c in CAMS]
    sets = run(g, before + after)
    assert [(s.key, s.missing, s.reason) for s in sets] == [(0, (), "complete"), (1, ("c",), "deadline"),
                                                            (2, (), "complete")]


def test_clock_stepping_back_neither_stalls_nor_mixes():
    """The run's clock steps back an hour (now): sets still close at their deadline of the latest
    time seen; a camera whose timestamps step back (timestamp mode) is dropped as late, counted,
    and the other cameras' sets go on."""
    g = FrameGrouper(CAMS, deadline_s=0.25)
    sets = run(g, [frame("a", 0), frame("b", 0)], [at(0), at(0)])
    sets += g.add(frame("a", 1), at(0.3))  # releases set 0 at its deadline
    sets += g.add(frame("b", 1), at(-3600.0))  # the clock steps back: set 1 does not wait an hour
    sets += g.release_due(at(0.56))
    assert [(s.key, s.missing) for s in sets] == [(0, ("c",)), (1, ("c",))]

    g = FrameGrouper(CAMS, by="timestamp", tolerance_s=0.02, deadline_s=0.25)
    frames = []
    for k in range(10):
        frames += [frame("a", k), frame("b", k)]
        frames.append(frame("c", k) if k < 5 else Frame("c", k, at(k * PERIOD - 60.0)))  # c's clock steps back 60 s
    sets = run(g, frames)
    sets += g.flush()
    assert [len(s.frames) for s in sets] == [3] * 5 + [2] * 5 and all(s.missing == ("c",) for s in sets[5:])
    assert g.dropped == {"late": 5} and g.dropped_by_camera == {"c": 5}


def test_overflow_and_unknown_and_arguments():
    g = FrameGrouper(CAMS, deadline_s=100, max_open=4)
    sets = run(g, [frame("a", k) for k in range(6)] + [Frame("z", 0, T0)])
    assert [(s.key, s.reason) for s in sets] == [(0, "overflow"), (1, "overflow")]
    assert g.dropped == {"unknown camera": 1}
    with pytest.raises(ValueError, match="tolerance_s must be > 0"):
        FrameGrouper(CAMS, by="timestamp", deadline_s=1)
    with pytest.raises(ValueError, match="by must be"):
        FrameGrouper(CAMS, by="time", deadline_s=1)
    with pytest.raises(ValueError, match="unique"):
        FrameGrouper(["a", "a"], deadline_s=1)
