"""runtime.resume: the restart's first period on the run's grid (the whole restart, on real
`cabletrack run` processes killed with -9, is tests/runtime/test_faults.py's)."""

import datetime as dt

from cabletrack.runtime.resume import resume_time

T0 = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)


def test_resume_time_is_the_next_period_on_the_grid():
    at = lambda s: T0 + dt.timedelta(seconds=s)  # noqa: E731
    assert resume_time(T0, 5.0, at(35)) == (8, at(40))  # a cycle on the grid: the next one
    assert resume_time(T0, 5.0, at(37.2)) == (8, at(40))  # a late cycle: the next period after it
    assert resume_time(T0, 5.0, at(-20)) == (0, T0)  # a run started later than the last cycle: its start
