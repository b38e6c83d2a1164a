"""LED detector: synthetic spots with analytic truth, the filters, ROI mode, bad frames, and the
acceptance test on rendered frames of mosaic-30m across the working volume and the day."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.special import erf

from cabletrack.vision import DetectorConfig, check_frame, detect_leds, load_frame


def _spot(shape, u, v, flux, sigma):
    """Pixel-integrated Gaussian (independent of the renderer's code): (H, W) [DN]."""
    H, W = shape
    x = np.arange(W)
    y = np.arange(H)
    px = 0.5 * (erf((x + 0.5 - u) / (np.sqrt(2) * sigma)) - erf((x - 0.5 - u) / (np.sqrt(2) * sigma)))
    py = 0.5 * (erf((y + 0.5 - v) / (np.sqrt(2) * sigma)) - erf((y - 0.5 - v) / (np.sqrt(2) * sigma)))
    return flux * np.outer(py, px)


def _frame(rng, truth, flux, sigma=1.0, bg=6.0, noise=1.2, shape=(400, 500), bits=8):
    img = np.full(shape, bg, float)
    for (u, v), f in zip(truth, np.broadcast_to(flux, len(truth))):
        img += _spot(shape, u, v, f, sigma)
    img += rng.normal(0, noise, shape)
    return np.clip(np.rint(img), 0, 2 ** bits - 1).astype(np.uint8 if bits == 8 else np.uint16)


def _match(det, truth, tol=1.5):
    d = np.hypot(det.x[:, None] - truth[None, :, 0], det.y[:, None] - truth[None, :, 1])
    j = np.argmin(d, axis=0) if len(det) else np.zeros(len(truth), int)
    ok = d[j, np.arange(len(truth))] < tol if len(det) else np.zeros(len(truth), bool)
    return j, ok


def _grid_truth(rng, n=12, shape=(400, 500)):
    gx, gy = np.meshgrid(np.linspace(40, shape[1] - 40, 4), np.linspace(40, shape[0] - 40, 3))
    return np.stack([gx.ravel(), gy.ravel()], -1)[:n] + rng.uniform(-0.5, 0.5, (n, 2))


def test_centroid_and_uncertainty_on_analytic_spots():
    rng = np.random.default_rng(1)
    errs, sig = [], []
    for _ in range(6):
        truth = _grid_truth(rng)
        det = detect_leds(_frame(rng, truth, 1500.0), config=DetectorConfig(electrons_per_dn=1e9))
        j, ok = _match(det, truth)
        assert ok.all(), "every spot is found"
        assert len(det) == len(truth), "no extra blob on a clean frame"
        errs.append(np.stack([det.x[j] - truth[:, 0], det.y[j] - truth[:, 1]], -1))
        sig.append(det.sigma_px[j])
    e = np.concatenate(errs)
    s = np.concatenate(sig)
    rms = np.sqrt(np.mean(e ** 2))
    assert rms < 0.05
    # The reported sigma agrees with the scatter (read noise only: no shot term with g = 1e9).
    z = np.sqrt(np.mean((e / s[:, None]) ** 2))
    assert 0.6 < z < 1.6, f"normalised error RMS {z:.2f}"


def test_error_falls_with_snr_and_matches_the_reported_sigma():
    """The curve of centroid error against signal-to-noise (numbers, not a plot)."""
    rng = np.random.default_rng(7)
    rows = []
    for flux in (120.0, 250.0, 500.0, 900.0, 1500.0):  # 1500 peaks at ~230 DN, below saturation
        e, s, snr = [], [], []
        for _ in range(4):
            truth = _grid_truth(rng)
            det = detect_leds(_frame(rng, truth, flux, noise=1.5, bg=10.0),
                              config=DetectorConfig(electrons_per_dn=1e9))
            j, ok = _match(det, truth)
            e.append(np.hypot(det.x[j] - truth[:, 0], det.y[j] - truth[:, 1])[ok] / np.sqrt(2))
            s.append(det.sigma_px[j][ok])
            snr.append(det.snr[j][ok])
        e, s, snr = map(np.concatenate, (e, s, snr))
        rows.append((np.median(snr), np.sqrt(np.mean(e ** 2)), np.sqrt(np.mean(s ** 2)), len(e)))
    rows = np.array(rows)
    assert np.all(np.diff(rows[:, 0]) > 0)
    assert rows[-1, 1] < rows[0, 1] / 3, f"error must fall with SNR: {rows[:, :2].round(4).tolist()}"
    # Error within a factor 2 of the reported sigma at every SNR (bias small against noise).
    ratio = rows[:, 1] / rows[:, 2]
    assert np.all((ratio > 0.5) & (ratio < 2.0)), rows.round(4).tolist()
    assert rows[-1, 1] < 0.02


def test_empty_and_noise_only_frames_give_no_blob():
    rng = np.random.default_rng(3)
    assert len(detect_leds(np.zeros((64, 80), np.uint8))) == 0
    assert len(detect_leds(np.full((64, 80), 255, np.uint8))) == 0  # all saturated: one extended component
    noise = np.clip(np.rint(rng.normal(20, 2, (480, 640))), 0, 255).astype(np.uint8)
    det = detect_leds(noise)
    assert len(det) == 0
    assert det.info.noise_dn == pytest.approx(2.0, rel=0.25)
    assert det.info.background_dn == pytest.approx(20.0, abs=1.0)


def test_filters_reject_sun_glint_smear_and_hot_pixels():
    rng = np.random.default_rng(5)
    shape = (400, 500)
    img = np.full(shape, 6.0)
    yy, xx = np.mgrid[:shape[0], :shape[1]]
    img[(xx - 100) ** 2 + (yy - 100) ** 2 < 9 ** 2] = 400  # sun disk, saturated
    img += 300 / (1 + ((xx - 100) ** 2 + (yy - 100) ** 2) / 12 ** 2) ** 1.5  # its glare
    img[:, 95:106] += 12  # column smear
    ang = np.radians(30)
    du, dv = xx - 350, yy - 300
    img[((du * np.cos(ang) + dv * np.sin(ang)) / 20) ** 2 + ((-du * np.sin(ang) + dv * np.cos(ang)) / 3) ** 2 < 1] = 400
    img[50:53, 300:360] += 80  # a thin glint line on a cable
    for u, v in [(200, 350), (420, 40), (30, 380)]:
        img[v, u] += 150  # hot pixels
    led = np.array([[260.3, 180.6], [420.8, 160.2]])
    for u, v in led:
        img += _spot(shape, u, v, 1200, 1.0)
    img += rng.normal(0, 1.0, shape)
    frame = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    det = detect_leds(frame)
    assert len(det) == 2
    j, ok = _match(det, led, tol=0.2)
    assert ok.all()
    reasons = set(det.rejected_reason.tolist())
    assert "saturated_extended" in reasons and "hot_pixel" in reasons
    # Nothing reported within 40 px of the sun, the glint or the line.
    for u, v in [(100, 100), (350, 300), (330, 51)]:
        assert np.all(np.hypot(det.x - u, det.y - v) > 40)


def test_saturated_led_is_kept_and_flagged():
    rng = np.random.default_rng(11)
    truth = np.array([[100.2, 80.7]])
    det = detect_leds(_frame(rng, truth, 5000.0, shape=(160, 200)))
    assert len(det) == 1 and det.saturated[0]
    assert np.hypot(det.x[0] - 100.2, det.y[0] - 80.7) < 0.1


def test_twelve_bit_frames():
    rng = np.random.default_rng(2)
    truth = _grid_truth(rng)
    frame = _frame(rng, truth, 1500.0 * 16, bg=96.0, noise=16.0, bits=12)
    assert frame.dtype == np.uint16 and frame.max() <= 4095
    det = detect_leds(frame, bit_depth=12)
    j, ok = _match(det, truth)
    assert ok.all() and len(det) == len(truth)
    assert det.info.saturation_dn == 4095
    assert np.sqrt(np.mean((det.x[j] - truth[:, 0]) ** 2 + (det.y[j] - truth[:, 1]) ** 2) / 2) < 0.05


def test_roi_mode_matches_full_frame():
    rng = np.random.default_rng(4)
    truth = _grid_truth(rng)
    frame = _frame(rng, truth, 1500.0)
    full = detect_leds(frame)
    pred = truth + rng.uniform(-3, 3, truth.shape)
    roi = detect_leds(frame, rois=pred, roi_radius_px=15)
    assert roi.info.mode == "roi" and len(roi) == len(truth)
    jf, _ = _match(full, truth)
    jr, ok = _match(roi, truth)
    assert ok.all()
    np.testing.assert_allclose(roi.x[jr], full.x[jf], atol=0.02)
    np.testing.assert_allclose(roi.y[jr], full.y[jf], atol=0.02)
    # Overlapping windows give each blob once; a window that cuts a spot rejects it.
    assert len(detect_leds(frame, rois=np.repeat(pred[:1], 3, 0) + [[0, 0], [2, 0], [0, 2]], roi_radius_px=15)) == 1
    cut = detect_leds(frame, rois=truth[:1] + [7.0, 0.0], roi_radius_px=6)
    assert len(cut) == 0 and "roi_edge" in cut.rejected_reason.tolist()
    assert len(detect_leds(frame, rois=np.zeros((0, 2)))) == 0
    assert len(detect_leds(frame, rois=[[-500.0, -500.0]])) == 0


def test_bad_frames_raise_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="numpy array"):
        detect_leds([[0, 1], [2, 3]])
    with pytest.raises(ValueError, match="uint8 or uint16"):
        detect_leds(np.zeros((64, 64), np.float32))
    with pytest.raises(ValueError, match="2-D"):
        detect_leds(np.zeros((64, 64, 3), np.uint8))
    with pytest.raises(ValueError, match="too small"):
        detect_leds(np.zeros((4, 64), np.uint8))
    with pytest.raises(ValueError, match="2448 x 2048"):
        detect_leds(np.zeros((100, 120), np.uint8), expected_shape=(2048, 2448))
    with pytest.raises(ValueError, match="12-bit"):
        check_frame(np.full((32, 32), 5000, np.uint16), bit_depth=12)
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n not really")
    with pytest.raises(ValueError, match="cannot decode"):
        load_frame(bad)
    with pytest.raises(ValueError, match="no image file"):
        load_frame(tmp_path / "missing.png")
    with pytest.raises(ValueError, match="threshold_sigma"):
        detect_leds(np.zeros((64, 64), np.uint8), config=DetectorConfig(threshold_sigma=-1))


@pytest.mark.slow
def test_on_rendered_frames_across_volume_and_day(mosaic):
    """Acceptance (issue 5): on rendered frames of mosaic-30m (winter, February and equinox days, the
    sun in view in some), centroid RMS below 0.05 px for well-exposed LEDs, every such LED found,
    and no blob that is not an LED (sun, bloom, smear, glints, hot pixels). The full scan over three
    days and eight cameras is `cabletrack render scan` (docs/vision.md)."""
    from cabletrack.sim.render_accuracy import detection_scan

    # n-low faces south (the winter sun in view, glints of the field near noon), e-low west (the
    # equinox sun in view late in the afternoon): the sun is in 3 of these frames, glints in 4.
    times = pd.DatetimeIndex(["2026-12-21 10:00", "2026-12-21 12:00", "2026-02-21 12:00", "2026-03-21 14:00",
                              "2026-03-21 16:00"], tz="UTC")
    res = detection_scan(mosaic, times, ["n-low", "e-low"], seed=100)
    assert res["sun_frames"] >= 3 and res["glint_frames"] >= 3 and res["well_exposed"] >= 25, res
    assert res["missed"] == 0, res["cases"]
    assert res["false_blobs"] == 0, res["cases"]
    assert res["rms_px"] < 0.05


def test_a_frame_full_of_spots_is_bounded():
    """Thousands of compact spots (not an NIR LED scene): at most max_candidates are measured, the
    rest are reported as unmeasured, and each measured one is still a correct centroid."""
    rng = np.random.default_rng(9)
    shape = (600, 800)
    img = np.full(shape, 5.0)
    gx, gy = np.meshgrid(np.arange(10, 790, 12.0), np.arange(10, 590, 12.0))
    truth = np.stack([gx.ravel(), gy.ravel()], -1) + rng.uniform(-0.5, 0.5, (gx.size, 2))
    for u, v in truth:
        x0, y0 = int(u) - 4, int(v) - 4
        img[y0:y0 + 9, x0:x0 + 9] += _spot((9, 9), u - x0, v - y0, 800.0, 0.9)
    frame = np.clip(np.rint(img + rng.normal(0, 1, shape)), 0, 255).astype(np.uint8)
    det = detect_leds(frame, config=DetectorConfig(max_candidates=500))
    n_unmeasured = int(np.sum(det.rejected_reason == "unmeasured"))
    assert len(truth) > 2500 and n_unmeasured >= len(truth) - 500 - 50
    assert 400 <= len(det) <= 500
    d = np.hypot(det.x[:, None] - truth[None, :, 0], det.y[:, None] - truth[None, :, 1]).min(axis=1)
    assert np.sqrt(np.mean(d ** 2) / 2) < 0.05


@pytest.mark.parametrize("scale, bits", [(1, 8), (256, 8)])
def test_8_bit_data_in_a_16_bit_file_is_read_as_8_bit(scale, bits):
    """8-bit frames saved as 16 bit (as is, or shifted left by 8) give the 8-bit frame's detections, with a note."""
    rng = np.random.default_rng(3)
    truth = _grid_truth(rng)
    f8 = _frame(rng, truth, 1500.0)
    ref = detect_leds(f8)
    det = detect_leds(f8.astype(np.uint16) * scale)
    assert det.info.bit_depth == bits and len(det.info.warnings) == 1 and "8-bit" in det.info.warnings[0]
    np.testing.assert_array_equal(det.x, ref.x)
    assert ref.info.warnings == ()
    # an explicit bit depth is taken as given, without a note
    assert detect_leds(f8.astype(np.uint16) * 16, bit_depth=12).info.warnings == ()
