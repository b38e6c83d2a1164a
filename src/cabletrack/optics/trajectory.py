"""The receiver's target trajectory over a day or a year."""

from __future__ import annotations

import pandas as pd

from cabletrack.sun import as_utc_index, day_times, sun_vectors

from .aim import AimResult, aim


def trajectory(plant, times, *, trackable_only: bool = True) -> tuple[pd.DatetimeIndex, AimResult]:
    """Aim results at the given timezone-aware times (UTC out); only the trackable ones by default."""
    idx = as_utc_index(times)
    result = aim(plant, sun_vectors(idx, plant.site))
    if trackable_only:
        return idx[result.trackable], result.subset(result.trackable)
    return idx, result


def day_trajectory(plant, date, step: str = "10min", *, trackable_only: bool = True):
    """(times, AimResult) over a local calendar day at the plant's site; see trajectory."""
    return trajectory(plant, day_times(date, plant.site.timezone, step), trackable_only=trackable_only)


def year_trajectory(plant, step: str = "15min", year: int = 2026, *, trackable_only: bool = True):
    """(times, AimResult) over a calendar year at the site, at ``step``; see trajectory."""
    tz = plant.site.timezone
    start = pd.Timestamp(f"{year}-01-01").tz_localize(tz)
    end = pd.Timestamp(f"{year + 1}-01-01").tz_localize(tz)
    times = pd.date_range(start, end, freq=pd.Timedelta(step), inclusive="left")
    return trajectory(plant, times, trackable_only=trackable_only)
