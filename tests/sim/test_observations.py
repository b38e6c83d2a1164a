"""Tests of cabletrack.sim.observations: simulated centroid noise and truth labels."""

import numpy as np

from cabletrack.pose import visible_leds
from cabletrack.sim.observations import simulate_observations


def test_simulated_noise_and_truth(cams, layout, pose_typical):
    rng = np.random.default_rng(13)
    uv_true, vis = visible_leds(cams, layout, pose_typical)
    res = []
    for _ in range(50):
        obs = simulate_observations(cams, layout, pose_typical, rng, noise_px=0.3, spurious=1.0)
        for k, cam in enumerate(cams):
            t = obs.truth_led[cam.name]
            assert set(t[t >= 0]) <= set(np.flatnonzero(vis[k]))
            res.append(obs.uv[cam.name][t >= 0] - uv_true[k, t[t >= 0]])
    res = np.vstack(res)
    assert abs(res.std() - 0.3) < 0.02 and abs(res.mean()) < 0.02


def test_rendered_observations_sit_on_the_predicted_leds(mosaic, cams, layout):
    """Image mode end to end, at night (no sun): every blob labelled with an LED lies within 0.1 px of
    that LED's projection as the pose measurement predicts it (``visible_leds``, the fast-mode rule
    with the half-intensity cone: image mode may see more LEDs, at the edge of their beam, never one
    that projects elsewhere), and no blob is spurious."""
    from cabletrack.sim.observations import render_observations

    T = np.eye(4)
    T[:3, 3] = [1.0, -2.0, 9.0]
    two = cams[:2]
    obs, frames = render_observations(mosaic, two, T, seed=3)
    uv_pred, vis = visible_leds(two, layout, T)
    for k, cam in enumerate(two):
        lab = obs.truth_led[cam.name]
        assert len(lab) and np.all(lab >= 0)
        d = np.hypot(*(obs.uv[cam.name] - uv_pred[k, lab]).T)
        assert np.all(d < 0.1)
        assert set(np.flatnonzero(vis[k])) - set(lab) <= set(np.flatnonzero(~frames[cam.name].leds.well_exposed))
