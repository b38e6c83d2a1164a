"""Tests of cabletrack.sim.render.view (render_view): bad inputs, the spots of a fisheye frame at the projected LEDs."""

from __future__ import annotations

import numpy as np
import pytest

from cabletrack.sim.render import render_view


def test_bad_inputs_raise(mosaic):
    with pytest.raises(ValueError, match="T_W_R"):
        render_view(mosaic, "e-low", np.eye(3), None)
    with pytest.raises(ValueError, match="unknown camera"):
        render_view(mosaic, "nope", np.eye(4), None)
    with pytest.raises(ValueError, match="unit vector"):
        render_view(mosaic, "e-low", np.eye(4), [0.0, 0.0, 2.0])


@pytest.mark.parametrize("plant_name", ["mosaic-30m", "lab-1to15"])
def test_spots_are_centred_on_the_projected_leds(plant_name, mosaic, lab):
    """Physical truth of a frame: in the dark, noiseless, at 16 bit and without the PSF's wide wing,
    the centroid of every LED spot (8 px or more from the others) is the LED's projection through
    the camera model (lens distortion included; the lab's cameras are fisheye), computed here
    independently of the renderer, to 0.01 px. The lab's receiver is moved halfway to each camera,
    where its LEDs lie 8 to 13 px apart (at the stow pose they merge)."""
    from cabletrack.camera import camera_from_plant
    from cabletrack.sim.render import SceneModel, SensorModel

    plant = {"mosaic-30m": mosaic, "lab-1to15": lab}[plant_name]
    dark = SceneModel(glints=False, receiver_suns=0.0, sky_radiance_w_m2_sr_nm=0.0)
    sensor = SensorModel(hot_pixels=0, black_level_dn=0.0, bit_depth=16, halo_fraction=0.0,
                         exposure_s=20e-6 if plant_name == "mosaic-30m" else 2e-7)
    checked = 0
    for pc in plant.cameras:
        cam = camera_from_plant(pc)
        T = np.eye(4)
        T[:3, 3] = plant.receiver.stow_position_m
        if plant_name == "lab-1to15":
            T[:3, 3] = 0.5 * (T[:3, 3] + np.asarray(pc.position_m))
        r = render_view(plant, cam, T, None, sensor=sensor, scene=dark, noise=False)
        L = r.leds
        uv_true, _ = cam.project(plant.led_positions_m @ T[:3, :3].T + T[:3, 3])
        vis = np.flatnonzero(L.visible)
        for i in vis:
            others = uv_true[vis[vis != i]]
            u, v = np.round(uv_true[i]).astype(int)
            if (len(others) and np.min(np.hypot(*(others - uv_true[i]).T)) < 8) or L.saturated[i] \
                    or not (3 <= u < cam.width - 3 and 3 <= v < cam.height - 3):
                continue
            yy, xx = np.mgrid[v - 3:v + 4, u - 3:u + 4]
            w = r.image[v - 3:v + 4, u - 3:u + 4].astype(float)
            assert (w * xx).sum() / w.sum() == pytest.approx(uv_true[i, 0], abs=0.01)
            assert (w * yy).sum() / w.sum() == pytest.approx(uv_true[i, 1], abs=0.01)
            checked += 1
    assert checked >= 8
