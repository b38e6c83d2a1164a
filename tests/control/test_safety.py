"""Safe set and clamping."""

import numpy as np

from cabletrack.control.nominal import nominal_model
from cabletrack.control.safety import check_pose, clamp_to_safe, interpolate_pose, stow_pose


def test_stow_is_safe_and_a_pose_outside_the_box_is_not(mosaic):
    m, loads = nominal_model(mosaic), np.zeros(3)
    assert check_pose(m, stow_pose(mosaic), loads, check_lengths=False).safe
    T = stow_pose(mosaic)
    T[:3, 3] = [0.0, 0.0, mosaic.workspace.max_m[2] + 1.0]
    chk = check_pose(m, T, loads, check_lengths=False)
    assert not chk.safe and "workspace" in chk.reason


def test_clamp_stops_at_the_boundary(mosaic):
    m, loads = nominal_model(mosaic), np.zeros(3)
    A = stow_pose(mosaic)
    B = A.copy()
    zmax = mosaic.workspace.max_m[2]
    B[:3, 3] = [0.0, 0.0, zmax + 4.0]  # straight up, leaves the box at z = zmax
    T, s, chk = clamp_to_safe(m, A, B, loads, check_lengths=False, iterations=20)
    assert not chk.safe
    s_boundary = (zmax - A[2, 3]) / (B[2, 3] - A[2, 3])
    # the safe set may end earlier (tensions), never later than the box
    assert s <= s_boundary + 1e-6
    assert check_pose(m, T, loads, check_lengths=False).safe
    assert not check_pose(m, interpolate_pose(A, B, s + 2e-3), loads, check_lengths=False).safe


def test_interpolate_endpoints(mosaic):
    A = stow_pose(mosaic)
    B = A.copy()
    B[:3, :3] = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])
    B[:3, 3] += [1, 2, 3]
    assert np.allclose(interpolate_pose(A, B, 0.0), A)
    assert np.allclose(interpolate_pose(A, B, 1.0), B)
    mid = interpolate_pose(A, B, 0.5)
    ang = np.degrees(np.arccos((np.trace(mid[:3, :3]) - 1) / 2))
    assert abs(ang - 45.0) < 1e-9


def test_lengths_out_of_the_drums_range_are_safe_only_without_the_length_check(mosaic):
    """A pose whose only fault is a cable longer than the drums hold: unsafe with check_lengths,
    safe without (the runner's setting; the drum range is a plant geometry question)."""
    from cabletrack.plant import plant_from_dict

    d = mosaic.model_dump()
    d["cable"]["length_max_m"] = 28.0  # the stow pose needs 26.8 m, 3 m toward the south-west 29.3 m
    short = plant_from_dict(d)
    m = nominal_model(short)
    T = stow_pose(short)
    T[:3, 3] += [-3.0, -3.0, 2.0]
    chk = check_pose(m, T, np.zeros(3), check_lengths=True)
    assert not chk.safe and "longer than length_max" in chk.reason
    assert check_pose(m, T, np.zeros(3), check_lengths=False).safe
