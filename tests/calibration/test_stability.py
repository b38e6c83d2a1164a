"""Stability study: projection differences between sessions against analytic cases."""

import numpy as np
import pytest

from cabletrack.calibration.stability import (Session, compare_sessions, plant_points_for_camera, read_sessions,
                                              stability_study)
from cabletrack.camera import CameraModel, camera_from_plant, write_camera_file

REF = CameraModel("c", "pinhole", 640, 480, [[500.0, 0, 320.0], [0, 500.0, 240.0], [0, 0, 1]], [])


def _points(seed=0, n=500):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-0.4, 0.4, n), rng.uniform(1.5, 3.0, n)])


def test_focal_change_moves_points_by_df_x_over_z():
    p = _points()
    df = 0.3
    K = REF.K.copy()
    K[0, 0] += df
    res = compare_sessions(REF, [Session("same", REF, None, 20.0), Session("warm", REF.replace(K=K), None, 50.0)], p,
                           np.eye(4))
    inside = REF.project(p, within_image=True)[1]
    dx = df * p[inside, 0] / p[inside, 2]  # u = fx X / Z + cx: du = dfx X / Z, dv = 0
    assert res.max_dx_px[0] == 0 and res.rms_dy_px[0] == 0
    assert res.max_dx_px[1] == pytest.approx(np.max(np.abs(dx)), rel=1e-9)
    assert res.rms_dx_px[1] == pytest.approx(np.sqrt(np.mean(dx ** 2)), rel=1e-9)
    assert res.max_dy_px[1] < 1e-12 and res.n_points[1] == inside.sum()


def test_image_size_mismatch_is_an_error():
    other = CameraModel("c", "pinhole", 800, 600, REF.K, [])
    with pytest.raises(ValueError, match="image size"):
        compare_sessions(REF, [Session("x", other, None, 20.0)], _points(), np.eye(4))


def test_led_points_follow_the_trajectory(mosaic):
    pc = mosaic.cameras[0]
    pts, T_C_W, n_times = plant_points_for_camera(mosaic, pc.name, step="6h")
    n_leds = len(mosaic.led_positions_m)
    assert pts.shape == (n_times * n_leds, 3)
    assert np.allclose(T_C_W, pc.T_C_W)
    # rigid: the distances between the LEDs of one time are those of the layout
    leds = mosaic.led_positions_m
    first = pts[:n_leds]
    assert np.allclose(np.linalg.norm(first - first[0], axis=1), np.linalg.norm(leds - leds[0], axis=1), atol=1e-9)


def test_sessions_csv_and_the_study(mosaic, tmp_path):
    pc = mosaic.cameras[1]
    ref = camera_from_plant(pc).replace(T_C_W=None)
    write_camera_file(tmp_path / "ref.yaml", ref)
    d = ref.dist.copy()
    d[0] += 0.001
    write_camera_file(tmp_path / "hot.yaml", ref.replace(dist=d))
    (tmp_path / "s.csv").write_text("path,time,housing_temperature_c\nref.yaml,2026-05-01T10:00Z,20\n"
                                    "hot.yaml,2026-08-01T14:00:00+02:00,56\n")
    s = read_sessions(tmp_path / "s.csv")
    assert [x.name for x in s] == ["ref", "hot"] and str(s[1].time) == "2026-08-01 12:00:00+00:00"
    res = stability_study(tmp_path / "ref.yaml", tmp_path / "s.csv", mosaic, pc.name, step="6h")
    assert res.max_dx_px[0] == 0 and res.max_dx_px[1] > 0 and res.max_dy_px[1] > 0
    assert res.info["points_in_reference_image"] > 0


@pytest.mark.parametrize("text,match", [("path,time\nx.yaml,\n", "lacks the columns"),
                                        ("path,time,housing_temperature_c\n", "no session"),
                                        ("path,time,housing_temperature_c\nref.yaml,soon,20\n", "not ISO-8601"),
                                        ("path,time,housing_temperature_c\nref.yaml,2026-05-01 10:00,20\n",
                                         "'2026-05-01 10:00' has no UTC offset"),
                                        ("path,time,housing_temperature_c\nref.yaml,,hot\n", "not a number"),
                                        ("path,time,housing_temperature_c\nmissing.yaml,,20\n", "does not exist")])
def test_bad_sessions_files(tmp_path, text, match):
    write_camera_file(tmp_path / "ref.yaml", REF)
    (tmp_path / "s.csv").write_text(text)
    with pytest.raises(ValueError, match=match):
        read_sessions(tmp_path / "s.csv")
