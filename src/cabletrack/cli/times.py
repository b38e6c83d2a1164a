"""The time options shared by `sun`, `aim` and others (--time, or --date with --step), with a clean error.

The parsing itself lives in cli.quantities; this wrapper turns its BadValue into the CLI's error exit.
"""

from __future__ import annotations

import pandas as pd

from . import quantities
from .common import fail_bad


def times_from_options(time: str | None, date: str | None, step: str, timezone: str) -> pd.DatetimeIndex:
    """UTC times from either ``--time`` (ISO-8601 with offset, or now) or ``--date`` + ``--step`` (local day)."""
    try:
        return quantities.times_from_options(time, date, step, timezone)
    except quantities.BadValue as err:
        fail_bad(err)
