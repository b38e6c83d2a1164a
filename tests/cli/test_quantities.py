"""cli.quantities: each parser against a table of good values (with their independent truth) and of bad
ones (each message names the option, the value and what was expected)."""

from __future__ import annotations

import datetime as dt

import pandas as pd
import pytest
import typer

from cabletrack.cli.quantities import (BadValue, duration_seconds, parse_date, parse_duration, parse_floats,
                                       parse_time, parse_timezone, times_from_options)

GOOD_DURATIONS = [("5s", 5.0), ("10min", 600.0), ("1.5h", 5400.0), ("1D", 86400.0), ("2d", 172800.0),
                  ("250ms", 0.25), (" 30 s ", 30.0), ("1e1s", 10.0), ("3sec", 3.0)]


@pytest.mark.parametrize("text, seconds", GOOD_DURATIONS)
def test_durations(text, seconds):
    assert parse_duration(text).total_seconds() == pytest.approx(seconds, rel=1e-12)
    assert duration_seconds(text) == pytest.approx(seconds, rel=1e-12)


BAD = [
    (parse_duration, "10", "--step", ("'10'", "unit", "s, min, h, D")),
    (parse_duration, "2m", "--step", ("'2m'", "metres or minutes", "min")),
    (parse_duration, "fast", "--step", ("'fast'", "a duration")),
    (parse_duration, "0s", "--step", ("'0s'", "positive")),
    (parse_duration, "-5min", "--step", ("'-5min'", "a duration")),
    (parse_duration, "10 parsecs", "--period", ("--period", "'10 parsecs'")),
    (parse_time, "2026-06-21T12:00:00", "--time", ("'2026-06-21T12:00:00'", "offset")),
    (parse_time, "2026-06-21", "--time", ("'2026-06-21'", "is a date", "--date")),
    (parse_time, "noon", "--time", ("'noon'", "ISO-8601", "now")),
    (parse_time, "", "--time", ("''", "ISO-8601")),
    (parse_date, "2026-13-01", "--date", ("'2026-13-01'", "YYYY-MM-DD")),
    (parse_date, "21/06/2026", "--date", ("'21/06/2026'", "YYYY-MM-DD")),
    (parse_timezone, "Madrid", "--tz", ("unknown time zone 'Madrid'; expected an IANA name such as Europe/Madrid",)),
    (parse_timezone, "+02:00", "--tz", ("'+02:00'", "IANA")),
    (parse_timezone, "/etc/passwd", "--tz", ("'/etc/passwd'", "IANA")),
]


@pytest.mark.parametrize("parser, text, key, needles", BAD, ids=[f"{p.__name__}({t!r})" for p, t, _, _ in BAD])
def test_bad_values_name_the_value_and_what_was_expected(parser, text, key, needles):
    with pytest.raises(typer.BadParameter) as err:
        parser(text, key)
    e = err.value
    assert isinstance(e, BadValue) and e.key == key and e.value == text and e.expected
    for n in needles:
        assert n in e.format_message()
    assert e.as_dict() == {"key": key, "value": text, "expected": e.expected, "message": e.format_message()}


def test_duration_bounds():
    assert parse_duration("1D", maximum_s=86400).total_seconds() == 86400
    with pytest.raises(BadValue, match=r"'30D': expected a duration of at most 1D"):
        parse_duration("30D", maximum_s=86400)
    with pytest.raises(BadValue, match="of at least 1s"):
        parse_duration("100ms", minimum_s=1)


def test_times():
    t = parse_time("2026-06-21T12:00:00+02:00")
    assert t == pd.Timestamp("2026-06-21T10:00:00Z") and str(t.tz) == "UTC"
    assert parse_time("2026-06-21T10:00:00Z") == t
    before = pd.Timestamp.now(tz="UTC")
    now = parse_time("now")
    assert before <= now <= pd.Timestamp.now(tz="UTC")


def test_dates_and_zones():
    assert parse_date("2026-06-21") == dt.date(2026, 6, 21)
    assert parse_date("today") == pd.Timestamp.now(tz="UTC").date()
    for tz in ("Europe/Madrid", "UTC", "America/Argentina/Buenos_Aires"):
        assert parse_timezone(tz) == tz


def test_floats():
    assert parse_floats("1, 2,3", "--pose", counts=(3, 6), what="x,y,z [m]") == [1.0, 2.0, 3.0]
    for bad in ("1,2", "1,2,x", "1,2,inf", "1,2,3,4"):
        with pytest.raises(BadValue, match="3 or 6 finite numbers: x,y,z"):
            parse_floats(bad, "--pose", counts=(3, 6), what="x,y,z [m]")


def test_times_from_options():
    day = times_from_options(None, "2026-06-21", "1h", "Europe/Madrid")
    assert len(day) == 24 and day[0] == pd.Timestamp("2026-06-20T22:00:00Z")  # local midnight, CEST = UTC+2
    assert list(times_from_options("2026-06-21T12:00:00+02:00", None, "1h", "UTC")) == [pd.Timestamp("2026-06-21T10:00Z")]
    with pytest.raises(BadValue, match="either --time"):
        times_from_options(None, None, "1h", "UTC")
    with pytest.raises(BadValue, match="unknown time zone 'Madrid'"):
        times_from_options(None, "2026-06-21", "1h", "Madrid")
    with pytest.raises(BadValue, match="'10'"):
        times_from_options(None, "2026-06-21", "10", "UTC")
