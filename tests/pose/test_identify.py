"""Tests of the identification (cabletrack.pose.blobs, association, symmetry, cold_start) and estimate_pose:
tracking, cold start, symmetry, bad input."""

import math

import numpy as np
import pytest

from cabletrack.optics import year_trajectory
from cabletrack.pose import LedLayout, Observations, estimate_pose, pose_error, symmetry_rotations
from cabletrack.geometry import exp_so3
from cabletrack.sim.observations import simulate_observations


@pytest.fixture(scope="module")
def year_poses(mosaic):
    _, a = year_trajectory(mosaic, step="3h")
    return a.T_W_R


def equivalent_error(T_est, T_true, rots, layout):
    """Smallest pose error over the layout's symmetric equivalents of the truth."""
    c = layout.positions_m.mean(axis=0)
    best = None
    for S in rots:
        T = T_true.copy()
        T[:3, :3] = T_true[:3, :3] @ S
        T[:3, 3] = T_true[:3, 3] + T_true[:3, :3] @ c - T[:3, :3] @ c
        e = pose_error(T_est, T)
        if best is None or e["rotation_rad"] < best["rotation_rad"]:
            best = e
    return best


def test_symmetry_of_regular_rings_and_of_a_broken_layout(symmetric_layout):
    layout = symmetric_layout
    rots = symmetry_rotations(layout)
    assert len(rots) == 16  # 8 turns about the axis and 8 end-swapping half turns
    assert sum(abs(S[2, 2] - 1) < 1e-9 for S in rots) == 8
    P = layout.positions_m.copy()
    P[0] = [0.50, 0.20, 2.1]  # one LED moved: no symmetry left
    lay = LedLayout(P, layout.directions, layout.half_angle_rad, layout.ids)
    assert len(symmetry_rotations(lay)) == 1


def test_the_preset_has_no_symmetry_and_a_regular_proxy(layout, make_rings):
    """mosaic-30m's 32 LEDs: irregular rings (no symmetry); the cold start's proxy is the two
    regular rings of 16 nearest them, symmetric under 32 rotations, each LED moved along its ring
    by its offset (at most 3 degrees)."""
    from cabletrack.pose.symmetry import regular_proxy

    assert len(layout.ids) == 32
    assert len(symmetry_rotations(layout)) == 1
    proxy, rots = regular_proxy(layout)
    assert len(rots) == 32 and len(symmetry_rotations(proxy)) == 32
    assert sum(abs(S[2, 2] - 1) < 1e-9 for S in rots) == 16
    # each ring's LEDs move by their offset from the regular 22.5 degree steps, less the ring's
    # mean offset (the proxy's phase is the circular mean)
    th = np.degrees(np.arctan2(layout.positions_m[:, 1], layout.positions_m[:, 0]))
    thp = np.degrees(np.arctan2(proxy.positions_m[:, 1], proxy.positions_m[:, 0]))
    for ring in (slice(0, 16), slice(16, 32)):
        off = (th[ring] - th[ring][0] + 180.0) % 22.5
        off = np.where(off > 11.25, off - 22.5, off)
        moved = (thp[ring] - th[ring] + 180.0) % 360.0 - 180.0
        np.testing.assert_allclose(moved, -(off - off.mean()), atol=1e-3)
        assert 1.0 < np.abs(off - off.mean()).max() < 22.5 / 4
    np.testing.assert_allclose(proxy.positions_m[:, 2], layout.positions_m[:, 2])
    np.testing.assert_allclose(np.linalg.norm(proxy.positions_m[:, :2], axis=1), 0.55, atol=1e-4)
    # offsets beyond a quarter step (5.6 degrees for rings of 16): no proxy
    off = np.zeros(32)
    off[3] = 1.0
    assert len(regular_proxy(make_rings(n=16, offsets_deg=off))[1]) == 32
    off[3] = 6.0
    assert regular_proxy(make_rings(n=16, offsets_deg=off)) is None
    assert regular_proxy(make_rings(n=16)) is None  # already symmetric


def test_tracking_with_spurious_blobs_identifies_every_led(cams, layout, year_poses):
    rng = np.random.default_rng(21)
    for T in year_poses[::25]:
        obs = simulate_observations(cams, layout, T, rng, noise_px=0.2, spurious=3.0)
        prior = T.copy()
        prior[:3, 3] += rng.normal(0, 0.05, 3)
        prior[:3, :3] = exp_so3(rng.normal(0, 0.01, 3)) @ T[:3, :3]
        res, info = estimate_pose(cams, None, obs, prior, layout=layout, sigma_px=0.2)
        assert res.valid, res.reason
        assert info["mode"] == "tracking"
        truth = np.concatenate([obs.truth_led[c.name] for c in cams])
        assigned = truth[res.blob_index]
        # no spurious blob, no swap among the blobs the pose uses; with 32 LEDs a spurious blob can
        # fall within the 4 px gate of an LED predicted at its cone's edge but not seen: the solve
        # must then reject it as an outlier
        np.testing.assert_array_equal(assigned[res.inlier], res.led_index[res.inlier])
        assert (~res.inlier).sum() <= 2
        assert res.inlier.sum() >= 0.9 * (truth >= 0).sum()
        assert pose_error(res.T_W_R, T)["position_m"] < 5 * math.sqrt(np.trace(res.covariance[3:, 3:]))


@pytest.mark.slow
def test_cold_start_succeeds_on_99_percent_with_spurious_blobs(cams, layout, year_poses):
    """Random poses of the year, 2 spurious blobs per camera on average, up to 20 % of the LEDs
    missed: a valid pose must be the truth (modulo the layout's symmetry, axis pointing up)."""
    rng = np.random.default_rng(22)
    rots = symmetry_rotations(layout)
    idx = rng.choice(len(year_poses), 100, replace=False)
    ok = wrong_valid = seen4 = 0
    for i in idx:
        T = year_poses[i]
        obs = simulate_observations(cams, layout, T, rng, noise_px=0.2, spurious=2.0,
                                    drop_probability=rng.uniform(0, 0.2))
        n_leds = sum(int((t >= 0).sum()) for t in obs.truth_led.values())
        if n_leds < 4:
            continue
        seen4 += 1
        res, info = estimate_pose(cams, None, obs, None, layout=layout, sigma_px=0.2)
        if not res.valid:
            continue
        e = equivalent_error(res.T_W_R, T, rots, layout)
        right = e["position_m"] < 0.01 and e["rotation_rad"] < 0.005 and pose_error(res.T_W_R, T)["axis_rad"] < 0.005
        ok += right
        wrong_valid += not right
    assert wrong_valid == 0
    assert ok >= 0.99 * seen4, f"seed 22: {ok} of {seen4}"


def test_cold_start_with_few_leds_in_one_camera(cams, layout, year_poses):
    """Only one camera's blobs (4 or more LEDs) plus spurious blobs: recovered in one frame."""
    rng = np.random.default_rng(23)
    T = year_poses[40]
    obs = simulate_observations(cams, layout, T, rng, noise_px=0.2, spurious=2.0)
    name = max(obs.truth_led, key=lambda n: (obs.truth_led[n] >= 0).sum())
    one = Observations(uv={name: obs.uv[name]}, sigma_px={name: obs.sigma_px[name]})
    res, info = estimate_pose(cams, None, one, None, layout=layout, sigma_px=0.2)
    assert res.valid, res.reason
    e = equivalent_error(res.T_W_R, T, symmetry_rotations(layout), layout)
    assert e["position_m"] < 5 * math.sqrt(np.trace(res.covariance[3:, 3:]))
    assert info["spin_ambiguity_rad"] == 0.0  # the preset's irregular rings: no symmetry


def test_spin_reference_resolves_the_symmetry(cams, layout, year_poses):
    rng = np.random.default_rng(24)
    T = year_poses[10]
    obs = simulate_observations(cams, layout, T, rng, noise_px=0.2, spurious=1.0)
    ref = exp_so3(np.radians(15) * T[:3, 2]) @ T[:3, :3]  # the spin known to 15 degrees
    res, info = estimate_pose(cams, None, obs, None, layout=layout, sigma_px=0.2, spin_reference=ref)
    assert res.valid
    e = pose_error(res.T_W_R, T)
    assert e["rotation_rad"] < 0.005 and info["spin_ambiguity_rad"] == 0.0


def test_a_wrong_prior_never_gives_a_wrong_valid_pose(cams, layout, year_poses):
    """Priors spun by 10 to 35 degrees about the axis (LEDs assigned to their neighbours): the
    result is invalid, or right modulo the layout's symmetry."""
    rng = np.random.default_rng(25)
    rots = symmetry_rotations(layout)
    for k, ang in enumerate(np.radians([10, 15, 20, 22.5, 25, 30, 35])):
        T = year_poses[5 + 7 * k]
        obs = simulate_observations(cams, layout, T, rng, noise_px=0.2, spurious=1.0)
        prior = T.copy()
        prior[:3, :3] = exp_so3(ang * T[:3, 2]) @ T[:3, :3]
        res, _ = estimate_pose(cams, None, obs, prior, layout=layout, sigma_px=0.2, cold_start_on_failure=False)
        if res.valid:
            e = equivalent_error(res.T_W_R, T, rots, layout)
            assert e["position_m"] < 0.01 and e["rotation_rad"] < 0.005, f"{np.degrees(ang)} deg"


def test_bad_input(cams, layout, year_poses):
    T = year_poses[3]
    obs = simulate_observations(cams, layout, T, np.random.default_rng(26), noise_px=0.2)
    bad = Observations(uv={**obs.uv, "no-such-camera": np.zeros((2, 2))})
    with pytest.raises(ValueError, match="no-such-camera"):
        estimate_pose(cams, None, bad, T, layout=layout)
    # NaN and outside-the-image blobs are dropped and counted; the pose is still right
    name = cams[0].name
    uv = np.vstack([obs.uv[name], [[np.nan, 5.0], [-40.0, 10.0], [1e5, 3.0]]])
    mixed = Observations(uv={**obs.uv, name: uv})
    res, info = estimate_pose(cams, None, mixed, T, layout=layout, sigma_px=0.2)
    assert res.valid and info["rejected_blobs"] == {"not finite": 1, "outside the image": 2}
    # an empty frame is an invalid result with its reason
    res, info = estimate_pose(cams, None, Observations(uv={c.name: np.zeros((0, 2)) for c in cams}), T, layout=layout)
    assert not res.valid and "empty frame" in res.reason
    res, info = estimate_pose(cams, None, Observations(uv={}), None, layout=layout)
    assert not res.valid and res.reason.startswith("too few LEDs")
    # all blobs NaN: invalid, and the reason says why
    res, _ = estimate_pose(cams, None, Observations(uv={name: np.full((5, 2), np.nan)}), None, layout=layout)
    assert not res.valid and "not finite" in res.reason
    with pytest.raises(ValueError, match="prior"):
        estimate_pose(cams, None, obs, np.eye(3), layout=layout)


def test_cold_start_with_two_blobs_per_camera(cams, layout, year_poses):
    """No camera holds 3 blobs (2 in each of 3 cameras, the others blinded): generalised P3P across
    cameras. A valid result is consistent with its covariance (modulo symmetry); otherwise it says
    why: ambiguous, a partial fit (most of the LEDs the pose predicts are missing, as here), or a
    wrong identification caught by the residual test."""
    rng = np.random.default_rng(27)
    rots = symmetry_rotations(layout)
    n_valid = n_invalid = 0
    for i in (11, 47, 83, 119, 155):
        T = year_poses[i]
        obs = simulate_observations(cams, layout, T, rng, noise_px=0.2)
        names = [n for n in obs.uv if len(obs.uv[n]) >= 2]
        pick = rng.choice(names, 3, replace=False)
        few = Observations(uv={n: obs.uv[n][:2] for n in pick}, sigma_px={n: obs.sigma_px[n][:2] for n in pick})
        res, info = estimate_pose(cams, None, few, None, layout=layout, sigma_px=0.2)
        assert info.get("generalised")
        if res.valid:
            n_valid += 1
            e = equivalent_error(res.T_W_R, T, rots, layout)
            sig = np.sqrt(np.trace(res.covariance[3:, 3:]))
            assert e["position_m"] < 5 * sig, f"seed 27, pose {i}"
        else:
            # (with 32 LEDs the hypotheses come from the regular proxy: a wrong equivalent is
            # caught by the residual test)
            assert res.reason.split(":")[0] in ("ambiguous identification", "no identification hypothesis explains the blobs",
                                                "inconsistent identification", "residuals too high"), res.reason
            n_invalid += 1
    assert n_valid + n_invalid == 5


def test_an_irregular_layout_fixes_the_spin(cams, symmetric_layout, year_poses):
    """Rings with irregular spacing (the regular rings of 8, each LED moved by up to 8.6 degrees):
    no symmetry, the cold start gives the full rotation."""
    layout = symmetric_layout
    P = layout.positions_m.copy()
    D = layout.directions.copy()
    rng = np.random.default_rng(28)
    for k in range(16):
        th = np.arctan2(P[k, 1], P[k, 0]) + rng.uniform(-0.15, 0.15)
        P[k, :2] = 0.55 * np.array([np.cos(th), np.sin(th)])
        D[k] = [np.cos(th), np.sin(th), 0.0]
    lay = LedLayout(P, D, layout.half_angle_rad, layout.ids, layout.body_radius_m, layout.body_half_length_m)
    assert len(symmetry_rotations(lay)) == 1
    T = year_poses[60]
    obs = simulate_observations(cams, lay, T, rng, noise_px=0.2, spurious=1.0)
    res, info = estimate_pose(cams, None, obs, None, layout=lay, sigma_px=0.2)
    assert res.valid and info["spin_ambiguity_rad"] == 0.0
    e = pose_error(res.T_W_R, T)
    assert e["rotation_rad"] < 0.005 and e["position_m"] < 0.005


def test_regression_end_swap_is_never_valid(cams, symmetric_layout):
    """tests/data/pose/cold_start_end_swap.json: a frame whose correct fit narrowly fails the
    chi-square test, where a fit of one ring as the other (4.2 m along the axis) was once valid.
    (Recorded with the first mosaic-30m layout, the regular rings of 8.)"""
    layout = symmetric_layout
    import json
    from pathlib import Path

    from cabletrack.exchange.observations import observations_from_json

    doc = json.loads((Path(__file__).parents[1] / "data" / "pose" / "cold_start_end_swap.json").read_text())
    T = np.array(doc["T_W_R"])
    obs = observations_from_json(doc["observations"])
    res, info = estimate_pose(cams, None, obs, None, layout=layout, sigma_px=0.2)
    if res.valid:
        e = equivalent_error(res.T_W_R, T, symmetry_rotations(layout), layout)
        assert e["position_m"] < 0.01 and e["rotation_rad"] < 0.005
    else:
        assert res.reason.split(":")[0] in ("residuals too high", "inconsistent identification")


def test_common_shift_recovers_a_translation_of_the_predictions():
    """Blobs = predictions shifted by (6.5, -4) px (every LED seen, 10 px apart, plus a spurious
    blob): the shift is recovered to the mean of the noise; a zero shift stays zero."""
    from cabletrack.pose.association import _common_shift

    rng = np.random.default_rng(29)
    pred = np.stack([np.arange(12) * 10.0, np.zeros(12)], axis=1)
    shift = np.array([6.5, -4.0])
    blobs = np.vstack([pred + shift + rng.normal(0, 0.2, (12, 2)), [[300.0, 40.0]]])
    diff = blobs[:, None, :] - pred[None, :, :]
    np.testing.assert_allclose(_common_shift(diff, 20.0, 2.0), shift, atol=0.15)
    blobs0 = pred + rng.normal(0, 0.2, (12, 2))
    assert np.linalg.norm(_common_shift(blobs0[:, None, :] - pred[None], 20.0, 2.0)) < 0.15


def test_named_led_ids_read_from_a_file(tmp_path, cams, layout, year_poses):
    """LEDs named by strings (``led7``) or integers (``7``) identify the same blobs: the observations
    file's ids are matched to the layout's ids, whatever their order; an id not in the layout is
    rejected as an unknown LED."""
    from cabletrack.exchange.observations import read_observations, write_observations

    T = year_poses[len(year_poses) // 2]
    obs = simulate_observations(cams, layout, T, np.random.default_rng(8), noise_px=0.2)
    perm = np.random.default_rng(9).permutation(len(layout.ids))  # the file lists the LEDs in another order
    named = LedLayout(layout.positions_m[perm], layout.directions[perm], layout.half_angle_rad[perm],
                      np.array([f"led{i}" for i in layout.ids[perm]]), layout.body_radius_m, layout.body_half_length_m)
    results = []
    for lay, name_of in ((layout, lambda i: int(layout.ids[i])), (named, lambda i: f"led{layout.ids[i]}")):
        obs.ids = {n: np.array(["" if i < 0 else str(name_of(i)) for i in t]) for n, t in obs.truth_led.items()}
        p = tmp_path / "obs.json"
        write_observations(p, [obs])
        frame = read_observations(p)[0]
        res, info = estimate_pose(cams, None, frame, T, layout=lay, sigma_px=0.2)
        assert res.valid and info["mode"] == "known ids", info
        results.append(res.T_W_R)
    np.testing.assert_allclose(results[1], results[0], atol=1e-9)
    n = next(iter(frame.ids))
    frame.ids[n] = np.where(frame.ids[n] == "", "", "no-such-led")
    _, info = estimate_pose(cams, None, frame, T, layout=named, sigma_px=0.2)
    assert info["rejected_blobs"]["unknown LED id"] == int(np.sum(frame.ids[n] != ""))


def test_the_cold_start_search_is_bounded(cams, layout, pose_typical):
    """Blobs that are all wrong (a detector gone mad): the search gives up at its bound of P3P
    hypotheses, with the reason, instead of trying every triple (300k hypotheses, seconds); the
    same frame with its true blobs needs a small part of the bound."""
    rng = np.random.default_rng(3)
    obs = simulate_observations(cams, layout, pose_typical, rng, noise_px=0.2, spurious=0.5)
    res, info = estimate_pose(cams, None, obs, None, layout=layout, sigma_px=0.2)
    assert res.valid and info["hypotheses"] < 0.1 * 60_000
    for name in list(obs.uv):
        uv = np.asarray(obs.uv[name]).reshape(-1, 2)
        if len(uv):
            obs.uv[name] = rng.uniform(uv.min(0) - 300, uv.max(0) + 300, uv.shape)
    res, info = estimate_pose(cams, None, obs, None, layout=layout, sigma_px=0.2)
    assert not res.valid and "bound of 60000 hypotheses" in res.reason
    assert 60_000 < info["hypotheses"] < 61_000
