"""Observations of the receiver's LEDs through the plant's cameras, for tests, benchmarks and the twin.

Fast mode (``simulate_observations``): project the LEDs that a camera can see, add Gaussian
centroid noise, add spurious blobs (glints). An LED is seen by a camera when it is in front of the
camera, projects inside the image, the camera lies within the LED's emission half angle, and the
segment from the LED to the camera's centre does not cross the receiver's cylindrical body (a
ray-cylinder test, caps included). Image mode: ``render_observations`` renders every camera's frame
with ``cabletrack.sim.render`` and detects the blobs with ``cabletrack.vision``
(``observations_from_images`` does the detection alone, for real frames).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from cabletrack.geometry.transforms import invert
from cabletrack.camera.models import camera_set as projector_for


@dataclass
class LedLayout:
    """The receiver's LEDs and body, in R.

    positions_m (m, 3) [m], directions (m, 3) unit, half_angle_rad (m,) [rad], ids (m,) int,
    body_radius_m and body_half_length_m: the cylinder (axis z_R, centred on the origin) that
    occludes [m]; zero radius for no occlusion.
    """

    positions_m: np.ndarray
    directions: np.ndarray
    half_angle_rad: np.ndarray
    ids: np.ndarray
    body_radius_m: float = 0.0
    body_half_length_m: float = 0.0

    @classmethod
    def from_plant(cls, plant) -> "LedLayout":
        leds = plant.receiver.leds
        return cls(positions_m=plant.led_positions_m, directions=plant.led_directions,
                   half_angle_rad=np.radians([l.half_angle_deg for l in leds]),
                   ids=plant.led_ids, body_radius_m=plant.receiver.diameter_m / 2,
                   body_half_length_m=plant.receiver.length_m / 2)


def as_layout(layout_or_plant) -> "LedLayout":
    """A ``LedLayout`` from itself or from a plant (``LedLayout.from_plant``)."""
    if isinstance(layout_or_plant, LedLayout):
        return layout_or_plant
    if hasattr(layout_or_plant, "receiver") and hasattr(layout_or_plant, "led_positions_m"):
        return LedLayout.from_plant(layout_or_plant)
    raise ValueError(f"expected a LedLayout or a Plant, got {type(layout_or_plant).__name__}")


@dataclass
class Observations:
    """The blobs of one frame, per camera name (no identities unless ``ids`` given).

    uv: name -> (k, 2) blob centres [px]; sigma_px: name -> (k,) per-axis sigma [px] (NaN: unknown);
    ids: name -> (k,) LED index (-1 unknown) when identities are known; time: ISO-8601 or None;
    truth_led: name -> (k,) the true LED index of simulated blobs (-1 spurious); not used by the
    estimator and not written to files.
    """

    uv: dict[str, np.ndarray]
    sigma_px: dict[str, np.ndarray] = field(default_factory=dict)
    ids: dict[str, np.ndarray] = field(default_factory=dict)
    time: str | None = None
    truth_led: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_blobs(self) -> int:
        return int(sum(len(v) for v in self.uv.values()))


def segment_hits_cylinder(a, b, radius: float, half_length: float, eps: float = 1e-9) -> np.ndarray:
    """Whether segments from ``a`` to ``b`` (..., 3) cross a solid cylinder (axis z, centred at 0).

    The cylinder is x^2 + y^2 <= radius^2, |z| <= half_length [m]; endpoints touching it do not count.
    Returns (...,) bool.
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    d = b - a
    # Clip the segment parameter range to the slab |z| <= h.
    dz = d[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half_length - a[..., 2]) / dz
        t2 = (half_length - a[..., 2]) / dz
    inside_slab = np.abs(a[..., 2]) <= half_length
    tz_lo = np.where(np.abs(dz) > 1e-15, np.minimum(t1, t2), np.where(inside_slab, -np.inf, np.inf))
    tz_hi = np.where(np.abs(dz) > 1e-15, np.maximum(t1, t2), np.where(inside_slab, np.inf, -np.inf))
    # Infinite cylinder: |a_xy + t d_xy|^2 <= r^2.
    A = d[..., 0] ** 2 + d[..., 1] ** 2
    B = 2 * (a[..., 0] * d[..., 0] + a[..., 1] * d[..., 1])
    C = a[..., 0] ** 2 + a[..., 1] ** 2 - radius**2
    disc = B * B - 4 * A * C
    sq = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        tc_lo = np.where(A > 1e-15, (-B - sq) / (2 * A), np.where(C <= 0, -np.inf, np.inf))
        tc_hi = np.where(A > 1e-15, (-B + sq) / (2 * A), np.where(C <= 0, np.inf, -np.inf))
    tc_lo = np.where((A > 1e-15) & (disc < 0), np.inf, tc_lo)
    tc_hi = np.where((A > 1e-15) & (disc < 0), -np.inf, tc_hi)
    lo = np.maximum.reduce([tz_lo, tc_lo, np.full_like(A, eps)])
    hi = np.minimum.reduce([tz_hi, tc_hi, np.full_like(A, 1 - eps)])
    return lo < hi


def camera_centres_W(cameras: Sequence) -> np.ndarray:
    """(c, 3) projection centres of cameras in W [m]."""
    return np.array([invert(np.asarray(c.T_C_W, float))[:3, 3] for c in cameras])


def visible_leds(cameras: Sequence, layout: LedLayout, T_W_R, *, occlusion: bool = True,
                 centres_W: np.ndarray | None = None):
    """Which LEDs each camera sees at a receiver pose, and where.

    Parameters
    ----------
    cameras : sequence of CameraModel (c of them).
    layout : the LEDs and the body.
    T_W_R : (4, 4) receiver pose.

    Returns
    -------
    uv (c, m, 2) [px] (NaN where not projectable), visible (c, m) bool.
    """
    T = np.asarray(T_W_R, float)
    R, t = T[:3, :3], T[:3, 3]
    P = layout.positions_m
    pW = P @ R.T + t
    centres = projector_for(cameras).centres if centres_W is None else centres_W
    c_R = (centres - t) @ R                               # camera centres in R (c, 3)
    to_cam = c_R[:, None, :] - P[None, :, :]              # (c, m, 3)
    dist = np.linalg.norm(to_cam, axis=-1)
    cosang = np.einsum("cmk,mk->cm", to_cam, layout.directions) / np.maximum(dist, 1e-12)
    emit = cosang >= np.cos(layout.half_angle_rad)[None, :]
    if occlusion and layout.body_radius_m > 0:
        hit = segment_hits_cylinder(np.broadcast_to(P[None], to_cam.shape),
                                    np.broadcast_to(c_R[:, None, :], to_cam.shape),
                                    layout.body_radius_m, layout.body_half_length_m)
        emit &= ~hit
    nc, m = len(cameras), len(P)
    ci = np.repeat(np.arange(nc), m)
    u, v = projector_for(cameras).project(ci, np.tile(pW, (nc, 1)), within_image=True)
    uv = u.reshape(nc, m, 2)
    vis = v.reshape(nc, m) & emit
    return uv, vis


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
    for k, cam in enumerate(cameras):
        keep = vis[k] & (rng.random(vis.shape[1]) >= drop_probability)
        idx = np.flatnonzero(keep)
        pts = uv[k, idx] + rng.normal(0.0, noise_px, (len(idx), 2))
        truth = idx.copy()
        ns = rng.poisson(spurious) if spurious > 0 else 0
        if ns:
            far = rng.random(ns) < 0.5
            W, H = cam.width, cam.height
            sp = np.column_stack([rng.uniform(0, W - 1, ns), rng.uniform(0, H - 1, ns)])
            finite = np.isfinite(uv[k, :, 0])
            if np.any(finite):
                centre = np.nanmean(uv[k, finite], axis=0)
                near = centre + rng.uniform(-spurious_near_px, spurious_near_px, (ns, 2))
                sp = np.where(far[:, None], sp, near)
            sp[:, 0] = np.clip(sp[:, 0], 0, W - 1)
            sp[:, 1] = np.clip(sp[:, 1], 0, H - 1)
            pts = np.vstack([pts, sp])
            truth = np.concatenate([truth, -np.ones(ns, int)])
        # Blobs pushed out of the image by noise are lost, as a detector would lose them.
        inside = (pts[:, 0] > -0.5) & (pts[:, 0] < cam.width - 0.5) & (pts[:, 1] > -0.5) & (pts[:, 1] < cam.height - 0.5)
        pts, truth = pts[inside], truth[inside]
        order = rng.permutation(len(pts))
        out.uv[cam.name] = pts[order]
        # the sigma the blobs carry: the noise added (unknown, NaN, for noise-free blobs)
        out.sigma_px[cam.name] = np.full(len(pts), float(noise_px) if noise_px > 0 else np.nan)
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


def observations_from_images(cameras: Sequence, images: dict, *, time: str | None = None,
                             **detect_kwargs) -> Observations:
    """Image mode: detect LED blobs with ``cabletrack.vision.detect_leds`` in one frame per camera.

    ``images`` maps a camera name to a frame (H, W) uint8/uint16 array or an image file path.
    Unknown camera names raise ``ValueError``; so do unreadable files and frames of the wrong size.
    """
    from cabletrack.vision import detect_leds, load_frame

    by_name = {c.name: c for c in cameras}
    out = Observations(uv={}, sigma_px={}, time=time)
    for name, img in images.items():
        if name not in by_name:
            raise ValueError(f"unknown camera {name!r}; the cameras are {sorted(by_name)}")
        cam = by_name[name]
        if not isinstance(img, np.ndarray):
            img = load_frame(img)
        det = detect_leds(img, expected_shape=(cam.height, cam.width), **detect_kwargs)
        out.uv[name] = np.column_stack([np.asarray(det.x, float), np.asarray(det.y, float)]).reshape(-1, 2)
        out.sigma_px[name] = np.asarray(det.sigma_px, float).reshape(-1)
    return out


def render_observations(plant, cameras: Sequence, T_W_R, *, sun_vector=None, seed: int = 0,
                        **render_kwargs) -> tuple[Observations, dict]:
    """Image mode end to end: render every camera's frame (``cabletrack.sim.render.render_view``),
    detect the blobs, and keep the truth: ``truth_led`` is the LED whose true image lies within
    1 px of each blob (-1 otherwise). Returns (Observations, {camera name: RenderResult})."""
    from cabletrack.sim.render import render_view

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
