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
