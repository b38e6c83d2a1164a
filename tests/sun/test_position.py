"""Solar position against published values."""

import numpy as np
import pandas as pd
import pytest

from cabletrack.sun import Location, day_times, solar_position, sun_vector_from_angles, sun_vectors


def test_spa_reference_example_of_reda_and_andreas():
    """Reda & Andreas (2004), Solar Energy 76(5) 577-589, Table A5.1 / section A.5 worked example:
    2003-10-17 12:30:30 local standard time (UTC-7), 39.742476 N, 105.1786 W, 1830.14 m, 820 mbar,
    11 C, delta T 67 s. Published: topocentric zenith 50.11162 deg (refraction corrected),
    topocentric azimuth 194.34024 deg (east of north). Stated accuracy of SPA: +-0.0003 deg."""
    where = Location(39.742476, -105.1786, 1830.14, pressure_pa=82_000.0, temperature_c=11.0)
    sp = solar_position(["2003-10-17T12:30:30-07:00"], where, delta_t_s=67.0)
    assert sp["zenith_deg"].iloc[0] == pytest.approx(50.11162, abs=3e-4)
    assert sp["azimuth_deg"].iloc[0] == pytest.approx(194.34024, abs=3e-4)
    assert sp.index[0] == pd.Timestamp("2003-10-17T19:30:30Z")


def test_pressure_matters_through_refraction_and_hpa_is_refused():
    where = Location(42.583, -1.283, 420, pressure_pa=96_400.0, temperature_c=13.0)
    low_sun = ["2026-06-21T21:30:00+02:00"]
    sp = solar_position(low_sun, where)
    # Near the horizon the refraction lifts the sun by about half a degree (Bennett 1982: 34' at 0 deg).
    lift = sp["zenith_true_deg"].iloc[0] - sp["zenith_deg"].iloc[0]
    assert 0.2 < lift < 0.7
    with pytest.raises(ValueError, match="hPa"):
        Location(42.583, -1.283, 420, pressure_pa=964.0)


def test_naive_times_are_refused():
    with pytest.raises(ValueError, match="time zone"):
        solar_position(["2026-06-21T12:00:00"], Location(0, 0))


def test_time_zone_is_applied():
    where = Location(42.583, -1.283, 420, 96_400.0, 13.0)
    a = solar_position(["2026-06-21T14:00:00+02:00"], where)
    b = solar_position(["2026-06-21T12:00:00Z"], where)
    np.testing.assert_allclose(a.to_numpy(), b.to_numpy())


def test_sun_vector_is_unit_and_points_by_azimuth():
    v = sun_vector_from_angles(np.radians([0, 90, 180, 270]), np.radians([0, 0, 30, 90]))
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0)
    np.testing.assert_allclose(v[0], [0, 1, 0], atol=1e-15)  # north
    np.testing.assert_allclose(v[1], [1, 0, 0], atol=1e-15)  # east
    np.testing.assert_allclose(v[2], [0, -np.cos(np.radians(30)), 0.5], atol=1e-15)
    np.testing.assert_allclose(v[3], [0, 0, 1], atol=1e-15)


def test_solar_noon_on_the_solstice_at_the_site(mosaic):
    """At solar noon the sun is due south and its elevation is 90 - lat + 23.44 deg (declination at
    the June solstice, Astronomical Almanac 2026: 23.436 deg), to within refraction (< 0.02 deg)."""
    times = day_times("2026-06-21", mosaic.site.timezone, "1min")
    sp = solar_position(times, mosaic.site)
    noon = sp["elevation_deg"].idxmax()
    assert sp.loc[noon, "azimuth_deg"] == pytest.approx(180.0, abs=0.3)
    assert sp.loc[noon, "elevation_deg"] == pytest.approx(90 - 42.583 + 23.436, abs=0.05)
    v = sun_vectors([noon], mosaic.site)[0]
    assert v[1] < 0 and abs(v[0]) < 0.01


def test_day_times_span_the_local_day_including_dst():
    t = day_times("2026-06-21", "Europe/Madrid", "1h")
    assert len(t) == 24 and t[0] == pd.Timestamp("2026-06-20T22:00Z")
    t = day_times("2026-03-29", "Europe/Madrid", "1h")  # spring forward: 23 hours
    assert len(t) == 23
    with pytest.raises(ValueError, match="step"):
        day_times("2026-06-21", "Europe/Madrid", "fast")
