"""Centroid accuracy of the LED detector against the renderer's truth, as a function of SNR.

The LEDs' intensity is scaled over a range so that the same view gives spots from barely detectable
to nearly saturated; each level is rendered with several noise seeds, detected, and matched to the
truth. Only LEDs that are visible, unsaturated and free of clutter enter the statistics (the others
measure the scene, not the detector).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .render import SceneModel, SensorModel, render_view


def centroid_error_vs_snr(plant, camera, T_W_R, sun_vector=None, *, scales=None, n_seeds: int = 2,
                          sensor: SensorModel | None = None, scene: SceneModel | None = None, config=None,
                          match_px: float = 1.5, seed: int = 0) -> dict:
    """Detector error against the truth over a range of LED brightness.

    plant, camera, T_W_R, sun_vector: as for :func:`render_view`. scales: (k,) factors on the LED
    intensity [1] (default 0.01 to 1.5, log spaced). n_seeds: noise realisations per level.
    config: DetectorConfig. match_px: largest distance for a detection to count as the LED [px].

    Returns a dict of arrays over the clean LED observations (m,): ``snr`` (truth peak SNR),
    ``error_px`` (m, 2) detection minus truth [px] (NaN if missed), ``sigma_px`` reported sigma
    [px], ``found`` bool, ``scale``; and ``bins``: rows (snr_lo, snr_hi, n, found_fraction,
    rms_error_px per axis, rms_reported_sigma_px).
    """
    from cabletrack.vision import detect_leds

    sensor = sensor or SensorModel()
    scene = scene or SceneModel()
    scales = np.geomspace(0.01, 1.5, 9) if scales is None else np.asarray(scales, float)
    snr, err, sig, found, sc = [], [], [], [], []
    for k, f in enumerate(scales):
        sc_scene = replace(scene, led_intensity_w_sr=scene.led_intensity_w_sr * float(f))
        for j in range(n_seeds):
            r = render_view(plant, camera, T_W_R, sun_vector, sensor=sensor, scene=sc_scene,
                            seed=seed + 1000 * k + j)
            det = detect_leds(r.image, config=config)
            L = r.leds
            for i in np.flatnonzero(L.visible & ~L.saturated & (L.clutter == "") & (L.snr > 0)):
                d = np.hypot(det.x - L.uv[i, 0], det.y - L.uv[i, 1]) if len(det) else np.array([np.inf])
                m = int(np.argmin(d))
                ok = bool(d[m] < match_px)
                snr.append(L.snr[i])
                found.append(ok)
                err.append([det.x[m] - L.uv[i, 0], det.y[m] - L.uv[i, 1]] if ok else [np.nan, np.nan])
                sig.append(det.sigma_px[m] if ok else np.nan)
                sc.append(f)
    snr, err, sig, found, sc = (np.asarray(snr), np.asarray(err).reshape(-1, 2), np.asarray(sig), np.asarray(found, bool),
                                np.asarray(sc))
    edges = np.array([0, 5, 10, 20, 40, 80, 160, 1e9])
    bins = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (snr >= lo) & (snr < hi)
        if not sel.any():
            continue
        fs = sel & found
        rms = float(np.sqrt(np.nanmean(err[fs] ** 2))) if fs.any() else float("nan")
        rs = float(np.sqrt(np.nanmean(sig[fs] ** 2))) if fs.any() else float("nan")
        bins.append((float(lo), float(hi), int(sel.sum()), float(found[sel].mean()), rms, rs))
    return {"snr": snr, "error_px": err, "sigma_px": sig, "found": found, "scale": sc, "bins": bins}


def detection_scan(plant, times, cameras=None, *, sensor: SensorModel | None = None, scene: SceneModel | None = None,
                   config=None, seed: int = 0, match_px: float = 1.0, false_px: float = 1.5) -> dict:
    """Render every camera at every time (receiver at its target pose, or stowed), detect, compare.

    times: sequence of UTC times; cameras: names (default all). Returns a dict: ``frames``,
    ``sun_frames`` (sun in view), ``glint_frames``, ``well_exposed`` (LEDs the truth calls well
    exposed), ``missed`` (those without a detection within ``match_px``), ``false_blobs`` (blobs
    farther than ``false_px`` from every visible LED: sun, bloom, glints...), ``errors_px`` (k, 2)
    detection minus truth for the found well-exposed LEDs, ``rms_px`` per axis, and ``cases``: a
    list of (time, camera, kind, x, y) for each miss and false blob.
    """
    import pandas as pd

    from cabletrack.sun import sun_vectors
    from cabletrack.vision import detect_leds

    from .render import receiver_pose

    times = pd.DatetimeIndex(times)
    names = list(cameras) if cameras is not None else [c.name for c in plant.cameras]
    S = sun_vectors(times, plant.site)
    out = dict(frames=0, sun_frames=0, glint_frames=0, well_exposed=0, missed=0, false_blobs=0)
    errs, cases = [], []
    for k, (t, s) in enumerate(zip(times, S)):
        T, _ = receiver_pose(plant, s)
        for name in names:
            r = render_view(plant, name, T, s, sensor=sensor, scene=scene, seed=seed + k)
            det = detect_leds(r.image, config=config)
            L = r.leds
            out["frames"] += 1
            out["sun_frames"] += r.sun_uv is not None
            out["glint_frames"] += len(r.glints_uv) > 0
            for i in np.flatnonzero(L.well_exposed):
                out["well_exposed"] += 1
                d = np.hypot(det.x - L.uv[i, 0], det.y - L.uv[i, 1]) if len(det) else np.array([np.inf])
                j = int(np.argmin(d))
                if d[j] < match_px:
                    errs.append([det.x[j] - L.uv[i, 0], det.y[j] - L.uv[i, 1]])
                else:
                    out["missed"] += 1
                    cases.append((t.isoformat(), name, f"missed LED {L.ids[i]}", *L.uv[i]))
            uv = L.uv[L.visible]
            for x, y in det.xy:
                if not len(uv) or np.min(np.hypot(uv[:, 0] - x, uv[:, 1] - y)) > false_px:
                    out["false_blobs"] += 1
                    cases.append((t.isoformat(), name, "false blob", x, y))
    e = np.asarray(errs, float).reshape(-1, 2)
    out.update(errors_px=e, rms_px=float(np.sqrt(np.mean(e ** 2))) if len(e) else float("nan"), cases=cases)
    return out
