"""sim._kernels.camera_blobs, one camera's fast-mode blobs, on cases with an evident answer."""

import numpy as np

from cabletrack.sim._kernels import camera_blobs


def test_camera_blobs_noise_free_spurious_near_and_far_and_the_image_edge():
    uv = np.array([[100.0, 50.0], [np.nan, np.nan], [300.0, 150.0], [-10.0, 20.0]])
    idx = np.array([0, 2, 3])  # LED 3's image lies left of the image: dropped
    noise = np.zeros((3, 2))
    # two spurious blobs: the first near the LEDs' mean image (u finite: LEDs 0, 2, 3), the second
    # uniform at (5000, 7) and clipped into the 640 x 480 image
    far_r = np.array([0.9, 0.1])
    sx, sy = np.array([1.0, 5000.0]), np.array([2.0, 7.0])
    off = np.array([[10.0, -5.0], [0.0, 0.0]])
    pts, truth = camera_blobs(uv, idx, noise, far_r, sx, sy, off, 640, 480)
    mean = np.array([(100 + 300 - 10) / 3, (50 + 150 + 20) / 3])
    np.testing.assert_array_equal(truth, [0, 2, -1, -1])
    np.testing.assert_allclose(pts, [[100, 50], [300, 150], mean + [10, -5], [639, 7]], rtol=0, atol=1e-12)


def test_camera_blobs_without_projectable_leds_puts_every_spurious_blob_uniform():
    uv = np.full((2, 2), np.nan)
    pts, truth = camera_blobs(uv, np.zeros(0, np.int64), np.zeros((0, 2)), np.array([0.9]), np.array([3.0]),
                              np.array([4.0]), np.zeros((0, 2)), 640, 480)
    np.testing.assert_array_equal(truth, [-1])
    np.testing.assert_array_equal(pts, [[3.0, 4.0]])
