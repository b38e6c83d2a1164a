"""Solar position through pvlib's implementation of NREL's SPA, and sun vectors in the plant frame.

References
----------
[1] I. Reda and A. Andreas, "Solar position algorithm for solar radiation applications",
    Solar Energy 76(5), 577-589, 2004. doi:10.1016/j.solener.2003.12.003
[2] W. F. Holmgren, C. W. Hansen, M. A. Mikofski, "pvlib python: a python package for modeling
    solar energy systems", J. Open Source Software 3(29), 884, 2018. doi:10.21105/joss.00884
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import pvlib


@dataclass(frozen=True)
class Location:
    """Where the sun is observed from.

    latitude_deg: north positive. [deg]; longitude_deg: east positive. [deg]; altitude_m: [m];
    pressure_pa: [Pa]; temperature_c: [degC] (both for the refraction correction).
    """

    latitude_deg: float
    longitude_deg: float
    altitude_m: float = 0.0
    pressure_pa: float = 101325.0
    temperature_c: float = 12.0

    def __post_init__(self):
        if not -90 <= self.latitude_deg <= 90:
            raise ValueError(f"latitude_deg must be in [-90, 90], got {self.latitude_deg}")
        if not -180 <= self.longitude_deg <= 180:
            raise ValueError(f"longitude_deg must be in [-180, 180], got {self.longitude_deg}")
        if not 30_000 <= self.pressure_pa <= 110_000:
            raise ValueError(f"pressure_pa must be in pascals (30000 to 110000), got {self.pressure_pa}"
                             + (" - that looks like hPa: multiply by 100" if 300 <= self.pressure_pa <= 1100 else ""))
        if not -90 <= self.temperature_c <= 60:  # the recorded extremes of air temperature are -89 and +57 degC
            raise ValueError(f"temperature_c must be in degrees Celsius (-90 to 60), got {self.temperature_c}"
                             + (" - that looks like Fahrenheit: (F - 32) / 1.8" if 60 < self.temperature_c <= 140
                                else ""))
        if not -500 <= self.altitude_m <= 9000:
            raise ValueError(f"altitude_m must be in metres (-500 to 9000), got {self.altitude_m}")


def location_from_site(site) -> Location:
    """A Location from a plant's ``site`` table (cabletrack.plant.Site)."""
    return Location(site.latitude_deg, site.longitude_deg, site.altitude_m, site.pressure_pa, site.temperature_c)


def _as_location(where) -> Location:
    if isinstance(where, Location):
        return where
    if hasattr(where, "latitude_deg") and hasattr(where, "pressure_pa"):
        return location_from_site(where)
    raise ValueError(f"expected a Location or a plant site, got {type(where).__name__}")


def as_utc_index(times) -> pd.DatetimeIndex:
    """Times as a UTC DatetimeIndex. Naive times are refused: a solar position needs a time zone."""
    if isinstance(times, (str, pd.Timestamp)) or hasattr(times, "tzinfo") and not hasattr(times, "__len__"):
        times = [times]
    idx = pd.DatetimeIndex(pd.to_datetime(list(times) if not isinstance(times, pd.DatetimeIndex) else times))
    if idx.tz is None:
        raise ValueError("times must carry a time zone (e.g. 2026-06-21T12:00:00+02:00 or ...Z); got naive times")
    return idx.tz_convert("UTC")


def solar_position(times, where, *, delta_t_s: float | None = None) -> pd.DataFrame:
    """Apparent solar position for an array of times.

    Parameters
    ----------
    times : sequence of timezone-aware times, or a DatetimeIndex with a time zone
    where : Location or a plant ``site`` (latitude, longitude, altitude, pressure [Pa], temperature [degC])
    delta_t_s : TT - UT1 [s]; default pvlib's estimate for the date (about 69 s in 2026)

    Returns
    -------
    DataFrame indexed by UTC time with columns ``zenith_deg``, ``elevation_deg`` (both apparent, i.e.
    refraction corrected [1] Eq. 42-43), ``azimuth_deg`` (east of north) [deg], and
    ``zenith_true_deg`` (geometric, without refraction) [deg].
    """
    loc = _as_location(where)
    idx = as_utc_index(times)
    # pvlib takes pressure in Pa and temperature in degC.
    sp = pvlib.solarposition.get_solarposition(
        idx, loc.latitude_deg, loc.longitude_deg, altitude=loc.altitude_m,
        pressure=loc.pressure_pa, temperature=loc.temperature_c, method="nrel_numpy",
        **({} if delta_t_s is None else {"delta_t": delta_t_s}))
    return pd.DataFrame({
        "zenith_deg": sp["apparent_zenith"].to_numpy(),
        "azimuth_deg": sp["azimuth"].to_numpy(),
        "elevation_deg": sp["apparent_elevation"].to_numpy(),
        "zenith_true_deg": sp["zenith"].to_numpy(),
    }, index=idx)


def sun_vector_from_angles(azimuth, elevation) -> np.ndarray:
    """Unit vectors toward the sun in W (x east, y north, z up), shape (..., 3).

    azimuth: east of north [rad]; elevation: above the horizon [rad].
    """
    az = np.asarray(azimuth, dtype=float)
    el = np.asarray(elevation, dtype=float)
    ce = np.cos(el)
    return np.stack([np.sin(az) * ce, np.cos(az) * ce, np.sin(el)], axis=-1)


def sun_vectors(times, where) -> np.ndarray:
    """Unit sun vectors (n, 3) in W for an array of times (apparent position); see solar_position."""
    sp = solar_position(times, where)
    return sun_vector_from_angles(np.radians(sp["azimuth_deg"].to_numpy()), np.radians(sp["elevation_deg"].to_numpy()))


def day_times(date, timezone: str, step: str = "10min") -> pd.DatetimeIndex:
    """Times from local midnight to the next midnight (exclusive) of a calendar date at the site, in UTC.

    date: 'YYYY-MM-DD' or a date; timezone: IANA name; step: pandas frequency ('10min', '5s').
    """
    try:
        start = pd.Timestamp(str(date)).tz_localize(timezone)
    except (ValueError, TypeError) as err:
        raise ValueError(f"date must be YYYY-MM-DD, got {date!r} ({err})") from None
    try:
        delta = pd.Timedelta(step)
    except ValueError:
        raise ValueError(f"step must be a duration such as 10min, 5s or 1h, got {step!r}") from None
    if delta <= pd.Timedelta(0):
        raise ValueError(f"step must be positive, got {step!r}")
    end = (start + pd.Timedelta(days=1)).normalize()
    return pd.date_range(start, end, freq=delta, inclusive="left").tz_convert("UTC")
