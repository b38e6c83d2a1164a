"""One parser per kind of quantity given on the command line: durations, times, dates, time zones, vectors.

Every parser takes the text and the option's name (``key``) and returns a value, or raises
:class:`BadValue` (a ``typer.BadParameter``) that names the option, the value and what was expected, so
that ``cli.common`` can print it as text or as the ``{"error": {...}}`` JSON of docs/cli.md.

Units: a duration always carries its unit (``10`` alone is refused: 10 s, 10 min or 10 ns?); an angle's
unit is in the option's name (``--lat`` [deg] is documented, ``--pose`` rotations are ``rx_deg``...).
"""

from __future__ import annotations

import datetime as _dt
import math
import re

import pandas as pd
import typer

__all__ = ["BadValue", "DURATION_UNITS", "parse_duration", "parse_time", "parse_date", "parse_timezone",
           "parse_floats", "duration_seconds"]


class BadValue(typer.BadParameter, ValueError):
    """A command-line value that cannot be used: which option (key), the text given (value), what was expected.

    Both a ``typer.BadParameter`` (usable as a typer parser's error) and a ``ValueError`` (for code that
    calls the parsers directly)."""

    def __init__(self, key: str, value, expected: str, message: str | None = None):
        self.key, self.value, self.expected = key, value, expected
        self.text = message or f"{key} {value!r}: expected {expected}"
        super().__init__(self.text, param_hint=key)

    def format_message(self) -> str:  # click prefixes "Invalid value for ..."; ours already names the key
        return self.text

    def as_dict(self) -> dict:
        return {"key": self.key, "value": self.value, "expected": self.expected, "message": self.text}


# unit -> seconds; "m" is refused on purpose (metre or minute?), as is a bare number.
DURATION_UNITS = {"ms": 1e-3, "s": 1.0, "sec": 1.0, "min": 60.0, "h": 3600.0, "D": 86400.0, "d": 86400.0}
_DURATION_EXPECTED = "a duration with its unit, such as 5s, 10min, 1h or 1D (units: ms, s, min, h, D)"
_DURATION_RE = re.compile(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*([A-Za-z]*)\s*")


def parse_duration(text, key: str = "--step", *, minimum_s: float | None = None,
                   maximum_s: float | None = None) -> pd.Timedelta:
    """A positive duration from '5s', '10min', '1.5h', '1D' -> ``pd.Timedelta`` (works as a pandas freq).

    minimum_s, maximum_s: optional bounds [s], inclusive; outside them the value is refused with the range.
    """
    s = str(text)
    m = _DURATION_RE.fullmatch(s)
    if not m or m.group(2) not in DURATION_UNITS:
        hint = ""
        if m and not m.group(2):
            hint = " (a number alone has no unit)"
        elif m and m.group(2) == "m":
            hint = " ('m' could be metres or minutes: write min)"
        raise BadValue(key, s, _DURATION_EXPECTED, f"{key} {s!r}: expected {_DURATION_EXPECTED}{hint}")
    seconds = float(m.group(1)) * DURATION_UNITS[m.group(2)]
    if not (math.isfinite(seconds) and seconds > 0):
        raise BadValue(key, s, "a positive duration", f"{key} {s!r}: expected a positive duration")
    lo, hi = minimum_s, maximum_s
    if (lo is not None and seconds < lo) or (hi is not None and seconds > hi):
        rng = (f"of at least {_fmt_s(lo)}" if hi is None else f"of at most {_fmt_s(hi)}" if lo is None
               else f"between {_fmt_s(lo)} and {_fmt_s(hi)}")
        raise BadValue(key, s, f"a duration {rng}", f"{key} {s!r}: expected a duration {rng}")
    return pd.Timedelta(seconds=seconds)


def duration_seconds(text, key: str = "--step", **bounds) -> float:
    """parse_duration as seconds [s]."""
    return parse_duration(text, key, **bounds).total_seconds()


def _fmt_s(seconds: float) -> str:
    for unit, f in (("D", 86400), ("h", 3600), ("min", 60)):
        if seconds >= f and seconds % f == 0:
            return f"{seconds / f:g}{unit}"
    return f"{seconds:g}s"


_TIME_EXPECTED = "an ISO-8601 time with a UTC offset (2026-06-21T12:00:00+02:00 or ...Z) or 'now'"


def parse_time(text, key: str = "--time") -> pd.Timestamp:
    """A UTC ``pd.Timestamp`` from ISO-8601 with an offset, or 'now'.

    A time without an offset is refused (local or UTC? the site's zone is not the machine's); a bare date
    is refused with a pointer to --date.
    """
    s = str(text).strip()
    if s.lower() == "now":
        return pd.Timestamp.now(tz="UTC")
    if re.fullmatch(r"\d{4}-\d{2}-\d{2}", s):
        raise BadValue(key, s, _TIME_EXPECTED, f"{key} {s!r} is a date: expected {_TIME_EXPECTED} "
                                               "(for a whole day, give --date)")
    try:
        ts = pd.Timestamp(s)
    except (ValueError, TypeError, OverflowError):
        raise BadValue(key, s, _TIME_EXPECTED) from None
    if ts is pd.NaT:
        raise BadValue(key, s, _TIME_EXPECTED)
    if ts.tzinfo is None:
        raise BadValue(key, s, _TIME_EXPECTED, f"{key} {s!r} has no UTC offset: expected {_TIME_EXPECTED}, "
                                               "so that the time is unambiguous")
    return ts.tz_convert("UTC")


def parse_date(text, key: str = "--date") -> _dt.date:
    """A calendar date from 'YYYY-MM-DD' (or 'today', in UTC)."""
    s = str(text).strip()
    if s.lower() == "today":
        return pd.Timestamp.now(tz="UTC").date()
    try:
        return _dt.date.fromisoformat(s)
    except ValueError:
        raise BadValue(key, s, "a date YYYY-MM-DD such as 2026-06-21") from None


def parse_timezone(text, key: str = "--tz") -> str:
    """An IANA time-zone name ('Europe/Madrid', 'UTC'), checked against the zone database."""
    from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

    s = str(text).strip()
    try:
        ZoneInfo(s)
    except (ZoneInfoNotFoundError, ValueError, TypeError):
        raise BadValue(key, s, "an IANA name such as Europe/Madrid",
                       f"unknown time zone {s!r}; expected an IANA name such as Europe/Madrid") from None
    return s


def parse_floats(text, key: str, *, counts: tuple[int, ...], what: str) -> list[float]:
    """Comma-separated finite numbers, as many as one of ``counts``; ``what`` describes them with units."""
    s = str(text)
    try:
        vals = [float(v) for v in s.replace(" ", "").split(",")]
    except ValueError:
        vals = None
    if vals is None or len(vals) not in counts or not all(math.isfinite(v) for v in vals):
        n = " or ".join(str(c) for c in counts)
        raise BadValue(key, s, f"{n} finite numbers: {what}")
    return vals


POSE_DEG = "x,y,z [m] then optionally rx,ry,rz, the rotation vector in degrees [deg]"


def parse_pose_deg(text, key: str = "--pose-deg", *, rotation_required: bool = False):
    """A receiver pose T_W_R (4, 4) from 'x,y,z[,rx,ry,rz]': position [m], rotation vector [deg]
    (axis times angle; omitted: the identity). Every command that takes a pose takes it this way
    (the option's name says the unit: ``--pose-deg``, ``--prior-deg``)."""
    from cabletrack.geometry import T_from_rvec_tvec

    vals = parse_floats(text, key, counts=(6,) if rotation_required else (3, 6), what=POSE_DEG)
    rv = [math.radians(v) for v in vals[3:]] if len(vals) == 6 else [0.0, 0.0, 0.0]
    return T_from_rvec_tvec(rv, vals[:3])


def renamed_option(old: str, new: str, what: str):
    """A BadValue for an option that was renamed so that its name says its unit."""
    return BadValue(old, None, f"{new} ({what})",
                    f"{old} was renamed {new}: the rotation is in degrees, as the name says ({what})")


def times_from_options(time, date, step, timezone: str) -> pd.DatetimeIndex:
    """UTC times from either ``--time`` (ISO-8601 with an offset, or 'now') or ``--date`` + ``--step``
    (the local day at the site, in ``timezone``, an IANA name)."""
    from cabletrack.sun import as_utc_index, day_times

    if (time is None) == (date is None):
        raise BadValue("--time/--date", None, "either --time (ISO-8601 with an offset, or now) or --date YYYY-MM-DD",
                       "give either --time ISO-8601 (with an offset, e.g. 2026-06-21T12:00:00+02:00, or now) "
                       "or --date YYYY-MM-DD, not both or neither")
    if time is not None:
        return as_utc_index([parse_time(time, "--time")])
    day = parse_date(date, "--date")
    delta = parse_duration(step, "--step", maximum_s=86400.0)
    return day_times(day.isoformat(), parse_timezone(timezone, "--tz"), delta)
