"""The OPC UA address space's pure parts: engineering units (UNECE codes as OPC UA UnitIds), the
receiver axis' azimuth and elevation, and a Snapshot's values (missing ones are None: BadNoData)."""

from __future__ import annotations

import datetime as dt
import math

import numpy as np
import pytest

from cabletrack.runtime.opcua.space import STAGES, VARIABLES, az_el_deg, values_from_snapshot
from cabletrack.runtime.opcua.units import UNECE_NAMESPACE, UNITS, eu_information, unit_id
from cabletrack.runtime.states import Action, Health
from cabletrack.runtime.status import CameraStatus, Snapshot
from cabletrack.sun.position import sun_vector_from_angles

T0 = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)


def test_unit_ids_are_the_published_ones():
    # OPC Foundation's UNECE_to_OPCUA.csv (UnitId column), as PLC vendors' unit enums carry them:
    # metre MTR 5067858, millimetre MMT 5066068, degree DD 17476
    assert (unit_id("MTR"), unit_id("MMT"), unit_id("DD")) == (5067858, 5066068, 17476)
    assert unit_id("C81") == 0x433831  # OPC 10000-8, 5.6.3: one ASCII byte a character, the last lowest
    eu = eu_information("N")
    assert (eu.NamespaceUri, eu.UnitId, eu.DisplayName.Text) == (UNECE_NAMESPACE, unit_id("NEW"), "N")
    assert {v.unit for v in VARIABLES} - {None} <= set(UNITS)
    with pytest.raises(ValueError, match="unknown unit 'mm'"):
        eu_information("mm")


def test_azimuth_elevation_invert_the_sun_vector():
    rng = np.random.default_rng(15)
    az = rng.uniform(0, 2 * np.pi, 200)
    el = rng.uniform(-np.pi / 2 + 1e-6, np.pi / 2 - 1e-6, 200)
    v = sun_vector_from_angles(az, el)
    got = np.array([az_el_deg(x) for x in v])
    np.testing.assert_allclose(got[:, 1], np.degrees(el), atol=1e-9)
    d = (got[:, 0] - np.degrees(az) + 180) % 360 - 180
    np.testing.assert_allclose(d, 0, atol=1e-9)
    assert az_el_deg([1, 0, 0]) == pytest.approx((90.0, 0.0))  # east
    assert az_el_deg([0, 0, 1])[1] == pytest.approx(90.0)  # the zenith


def test_snapshot_values_and_missing_ones():
    T = np.eye(4)
    T[:3, 3] = [1.0, -2.0, 9.0]
    T[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # +z_R toward -y (south)
    cov = np.diag([1e-6, 1e-6, 1e-6, 4e-6, 9e-6, 36e-6])
    s = Snapshot(cycle=3, time=T0, state="HOLD", state_reason="camera n-low lost", target_T_W_R=T,
                 measured_T_W_R=T, measured_valid=False, covariance=cov, tension_bounds_n=(500.0, 30000.0),
                 latency_s={"pose": 0.012}, health=(Health("camera n-low", False, Action.HOLD, "lost"),),
                 cameras=(CameraStatus("n-low", frames=10, frame_rate_hz=float("nan"), ok=False, reason="lost"),))
    v = values_from_snapshot(s)
    assert v["Target.Position"] == [1.0, -2.0, 9.0]
    assert v["Target.Axis"] == [0.0, -1.0, 0.0]
    assert v["Target.Azimuth"] == pytest.approx(180.0) and v["Target.Elevation"] == pytest.approx(0.0)
    # an invalid measurement publishes nothing of its pose (BadNoData), but says it is invalid
    assert v["Measured.Valid"] is False
    assert all(v[p] is None for p in ("Measured.Position", "Measured.Covariance", "Measured.PositionSigma",
                                      "Errors.Position", "Cables.Tensions", "Wind.Speed"))
    assert (v["Cables.TensionMin"], v["Cables.TensionMax"]) == (500.0, 30000.0)
    assert v["Latency.Pose"] == 0.012 and all(v[f"Latency.{x.capitalize()}"] is None for x in STAGES if x != "pose")
    assert (v["Health.camera n-low.Ok"], v["Health.camera n-low.Action"]) == (False, "HOLD")
    assert v["Cameras.n-low.FrameRate"] is None and v["Cameras.n-low.Frames"] == 10
    valid = values_from_snapshot(Snapshot(cycle=4, time=T0, state="TRACKING", target_T_W_R=T, measured_T_W_R=T,
                                          measured_valid=True, covariance=cov))
    assert valid["Measured.PositionSigma"] == pytest.approx(math.sqrt(49e-6))
    assert np.asarray(valid["Measured.Covariance"]).shape == (6, 6)
