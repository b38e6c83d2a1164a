"""Simulated observations of the receiver's LEDs through the plant's cameras, for tests, benchmarks,
studies and the twin.

Fast mode (``simulate_observations``): project the LEDs that a camera can see
(``cabletrack.pose.visibility.visible_leds``), add Gaussian centroid noise, add spurious blobs
(glints). Image mode (``render_observations``): render every camera's frame with
``cabletrack.sim.render`` and detect the blobs with ``cabletrack.vision``
(``cabletrack.pose.layout.observations_from_images``).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from cabletrack.exchange.observations import Observations
from cabletrack.pose.layout import LedLayout, as_layout, observations_from_images
from cabletrack.pose.visibility import visible_leds
from cabletrack.sim._kernels import camera_blobs

_NONE1, _NONE2 = np.empty(0), np.empty((0, 2))


def simulate_observations(cameras: Sequence, layout: LedLayout, T_W_R, rng: np.random.Generator, *,
                          noise_px: float = 0.2, spurious: float = 0.0, spurious_near_px: float = 150.0,
                          occlusion: bool = True, drop_probability: float = 0.0,
                          time: str | None = None) -> Observations:
    """Fast-mode observations of the receiver at ``T_W_R`` through ``cameras``.

    Parameters
    ----------
    cameras : sequence of CameraModel.
    layout : LedLayout (``LedLayout.from_plant(plant)``), or the plant itself.
    T_W_R : (4, 4) true receiver pose.
    rng : numpy Generator (seeded by the caller).
    noise_px : per-axis Gaussian centroid noise [px].
    spurious : mean number of spurious blobs per camera (Poisson); half uniform over the image,
        half within ``spurious_near_px`` of the LEDs' image (the hard case).
    drop_probability : chance that a visible LED is missed anyway (detector misses).

    Returns
    -------
    Observations with ``truth_led`` set. Blobs are shuffled per camera.
    """
    layout = as_layout(layout)
    uv, vis = visible_leds(cameras, layout, T_W_R, occlusion=occlusion)
    out = Observations(uv={}, sigma_px={}, truth_led={}, time=time)
    # The draws are made camera by camera, in this order (the streams of seeded runs depend on it):
    # drops, noise, the number of spurious blobs, their kind, x, y (and offset), the shuffle; the
    # arithmetic around them is compiled (``sim._kernels.camera_blobs``: this runs 8 times a step
    # in the twin, and its numpy calls were most of the pose measurement's time).
    random, normal, uniform, permutation = rng.random, rng.normal, rng.uniform, rng.permutation
    nl = vis.shape[1]
    sigma = float(noise_px) if noise_px > 0 else np.nan
    projectable = np.isfinite(uv[:, :, 0]).any(axis=1).tolist() if spurious > 0 else None
    for k, cam in enumerate(cameras):
        idx = (vis[k] & (random(nl) >= drop_probability)).nonzero()[0]
        noise = normal(0.0, noise_px, (len(idx), 2))
        ns = rng.poisson(spurious) if spurious > 0 else 0
        W, H = cam.width, cam.height
        if ns:
            far_r = random(ns)
            sx, sy = uniform(0, W - 1, ns), uniform(0, H - 1, ns)
            off = uniform(-spurious_near_px, spurious_near_px, (ns, 2)) if projectable[k] else _NONE2
        else:
            far_r = sx = sy = _NONE1
            off = _NONE2
        pts, truth = camera_blobs(uv[k], idx, noise, far_r, sx, sy, off, W, H)
        order = permutation(len(pts))
        out.uv[cam.name] = pts[order]
        # the sigma the blobs carry: the noise added (unknown, NaN, for noise-free blobs)
        out.sigma_px[cam.name] = np.full(len(pts), sigma)
        out.truth_led[cam.name] = truth[order]
    return out


def identified_observations(cameras: Sequence, obs: Observations):
    """The true LED blobs of simulated observations, flattened: camera_index (n,), led_index (n,),
    uv (n, 2) [px] (spurious blobs left out), ready for ``solve_pose`` or ``crb_covariance``."""
    names = {c.name: i for i, c in enumerate(cameras)}
    ci, li, uv = [np.zeros(0, int)], [np.zeros(0, int)], [np.zeros((0, 2))]
    for n, u in obs.uv.items():
        m = obs.truth_led[n] >= 0
        ci.append(np.full(int(m.sum()), names[n]))
        li.append(obs.truth_led[n][m])
        uv.append(u[m])
    return np.concatenate(ci), np.concatenate(li), np.vstack(uv)


def simulate_trajectory(cameras: Sequence, layout: LedLayout, T_W_R_seq, rng: np.random.Generator,
                        *, times=None, **kwargs) -> list[Observations]:
    """Observations along a sequence of poses (n, 4, 4); ``kwargs`` as ``simulate_observations``."""
    T = np.asarray(T_W_R_seq, float)
    out = []
    for i in range(len(T)):
        ti = None if times is None else (times[i].isoformat() if hasattr(times[i], "isoformat") else str(times[i]))
        out.append(simulate_observations(cameras, layout, T[i], rng, time=ti, **kwargs))
    return out


def render_observations(plant, cameras: Sequence, T_W_R, *, sun_vector=None, seed: int = 0,
                        **render_kwargs) -> tuple[Observations, dict]:
    """Image mode end to end: render every camera's frame (``cabletrack.sim.render.render_view``),
    detect the blobs, and keep the truth: ``truth_led`` is the LED whose true image lies within
    1 px of each blob (-1 otherwise). Returns (Observations, {camera name: RenderResult})."""
    from cabletrack.sim.render import render_view  # cv2 and the scene: only image mode pays for them

    frames = {}
    for k, cam in enumerate(cameras):
        frames[cam.name] = render_view(plant, cam, T_W_R, sun_vector, seed=seed + k, **render_kwargs)
    obs = observations_from_images(cameras, {n: f.image for n, f in frames.items()})
    for name, f in frames.items():
        uv = obs.uv[name]
        tu = np.where(f.leds.visible[:, None], f.leds.uv, np.nan)
        if len(uv) and np.any(np.isfinite(tu[:, 0])):
            D = np.linalg.norm(uv[:, None, :] - tu[None, :, :], axis=-1)
            D = np.where(np.isfinite(D), D, np.inf)
            j = np.argmin(D, axis=1)
            obs.truth_led[name] = np.where(D[np.arange(len(uv)), j] < 1.0, j, -1)
        else:
            obs.truth_led[name] = np.full(len(uv), -1)
    return obs, frames
