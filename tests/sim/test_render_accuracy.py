"""Detector accuracy against the renderer's truth over LED brightness (the error-vs-SNR curve)."""

import numpy as np

from cabletrack.sim.render import receiver_pose, sun_vector_at
from cabletrack.sim.render_accuracy import centroid_error_vs_snr


def test_error_vs_snr_on_rendered_frames(mosaic):
    s = sun_vector_at(mosaic, "2026-02-21T09:00:00Z")
    T, note = receiver_pose(mosaic, s)
    assert note == ""
    res = centroid_error_vs_snr(mosaic, "n-high", T, s, scales=[0.03, 0.1, 0.3, 1.0], n_seeds=2, seed=3)
    snr, found, err, sig = res["snr"], res["found"], res["error_px"], res["sigma_px"]
    good = snr >= 20
    assert good.sum() >= 10
    assert found[good].all(), "every clean LED with SNR >= 20 is found"
    rms = np.sqrt(np.mean(err[good] ** 2))
    assert rms < 0.05
    # Error falls with SNR; the reported sigma is never overconfident (a blob next to structure gets a
    # noisier ring and a conservative sigma, up to about 2x on this view).
    rows = [b for b in res["bins"] if b[0] >= 20 and b[2] >= 4]
    assert len(rows) >= 2
    for lo, hi, n, frac, e, r in rows:
        assert 0.3 < e / r < 1.5, (lo, hi, e, r)
    populated = [b for b in res["bins"] if b[2] >= 4 and b[3] > 0.5]
    assert populated[0][0] < 20 and populated[-1][4] < 0.6 * populated[0][4]
