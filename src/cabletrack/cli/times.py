"""Parsing the time options shared by `sun`, `aim` and others: --time or --date with --step."""

from __future__ import annotations

import pandas as pd

from .common import fail


def times_from_options(time: str | None, date: str | None, step: str, timezone: str) -> pd.DatetimeIndex:
    """UTC times from either ``--time`` (ISO-8601 with offset) or ``--date`` + ``--step`` (local day)."""
    from cabletrack.sun import as_utc_index, day_times

    if (time is None) == (date is None):
        fail("give either --time ISO-8601 (with an offset, e.g. 2026-06-21T12:00:00+02:00) or --date YYYY-MM-DD")
    try:
        if time is not None:
            try:
                ts = pd.Timestamp(time)
            except ValueError:
                fail(f"--time must be ISO-8601 such as 2026-06-21T12:00:00+02:00, got {time!r}")
            if ts.tzinfo is None:
                fail(f"--time {time!r} has no UTC offset; add one (e.g. +02:00 or Z) so the time is unambiguous")
            return as_utc_index([ts])
        return day_times(date, timezone, step)
    except ValueError as err:
        fail(str(err))
