"""The bench's procedure on its twin's rendered images: the fisheye network from the wand and the
surveyed frame (camera centres within 1 mm of the truth), then the tube at the tripod settings of
the sun path (axis within 1 mrad, centre within 1 mm, against their predicted covariance); the
tube partly occluded, out of one camera's view, seen by one camera only."""

import numpy as np
import pytest
from scipy.stats import chi2

from cabletrack.sim.lab import RenderedBench, make_bench, measure_setting, run_bench, tripod_settings, unbinned, binned

WAND_FRAMES = 40
BINNING = 2


@pytest.fixture(scope="module")
def bench(lab):
    return make_bench(lab, seed=0)


@pytest.fixture(scope="module")
def run(bench, lab):
    settings = tripod_settings(lab, step="150min")
    src = RenderedBench(bench, n_wand=WAND_FRAMES, binning=BINNING, settings=settings)
    return src, run_bench(src, bench.nominal, bench.survey, length_m=bench.tube_length_m,
                          diameter_m=bench.tube_diameter_m, binning=BINNING)


def test_tripod_settings_follow_the_sun_path(lab):
    from cabletrack.optics import day_trajectory

    s = tripod_settings(lab, step="60min")
    _, aim = day_trajectory(lab, "2026-06-21", "60min")
    assert len(s) == len(aim)
    for k, st in enumerate(s):
        np.testing.assert_allclose(st.axis, aim.axis[k], atol=1e-12)
        np.testing.assert_allclose(st.centre_m, aim.center_m[k], atol=1e-12)
    # the tube's centres lie inside the frame
    lo, hi = np.array(lab.workspace.min_m), np.array(lab.workspace.max_m)
    assert all(np.all((np.array(x.centre_m) > lo) & (np.array(x.centre_m) < hi)) for x in s)


def test_binning_round_trip(bench):
    c = bench.true[0]
    b = unbinned(binned(c, 2), 2)
    np.testing.assert_allclose(b.K, c.K, atol=1e-12)
    X = np.array([[0.1, 0.2, 0.4]])
    np.testing.assert_allclose((binned(c, 2).project(X)[0] + 0.5) * 2 - 0.5, c.project(X)[0], atol=1e-9)


def test_network_camera_centres_within_1mm(run, bench):
    _, res = run
    assert res.calibration is not None, res.problems
    assert [c.model for c in res.cameras] == ["fisheye"] * 4
    err = np.array([np.linalg.norm(c.centre_W - t.centre_W) for c, t in zip(res.cameras, bench.true)])
    assert np.all(err < 1e-3), err
    # every camera detected the single LED in every wand frame, and the targets were all named
    assert all(v == WAND_FRAMES for v in res.info["observations"]["wand_detections"].values())
    assert sorted(res.calibration.datum["targets"]) == sorted(str(i) for i in bench.survey.ids)
    # the survey's agreement, per camera, in px and mm
    for pc in res.agreement.per_camera.values():
        assert pc["n"] >= 6 and pc["rms_px"] < 0.1 and pc["rms_mm"] < 1.0


def test_tube_within_1mrad_and_1mm_against_its_covariance(run):
    _, res = run
    assert len(res.rows) >= 4
    q = chi2.ppf(0.999, 5)
    for row in res.rows:
        assert row["valid"], row["reason"]
        assert row["axis_error_mrad"] < 1.0 and row["centre_error_mm"] < 1.0, row
        assert row["ends_used"] >= 4 and row["nees"] < q, row
        assert abs(row["azimuth_deg"] - row["set_azimuth_deg"]) < 0.2
        assert abs(row["elevation_deg"] - row["set_elevation_deg"]) < 0.2


def test_occluded_out_of_view_and_one_camera(run, bench):
    src, res = run
    s = src.settings[1]
    q = np.array(s.centre_m) + 0.25 * bench.tube_length_m * s.axis
    cam0 = res.cameras[0]
    occ = {s.name: [(cam0.centre_W + 0.7 * (q - cam0.centre_W), 0.02)]}
    # partly occluded in ne, out of se's view
    src2 = RenderedBench(bench, n_wand=0, settings=[s], occluders=occ, hidden={s.name: ("se",)})
    frames = src2.tube_frames(s)
    pose, row = measure_setting(res.cameras, frames, s, bench.tube_length_m, bench.tube_diameter_m)
    assert row["valid"] and row["cameras"] == ["ne", "nw", "sw"] and "se" in row["not_seen"]
    assert row["axis_error_mrad"] < 1.0 and row["centre_error_mm"] < 1.0
    # one camera only: a clear result with its reason
    pose, row = measure_setting(res.cameras, {"nw": frames["nw"]}, s, bench.tube_length_m, bench.tube_diameter_m)
    assert not row["valid"] and "seen by 1 camera ['nw']" in row["reason"]


def test_tube_covariance_with_the_true_cameras(run, bench):
    """With the true cameras the errors are the images' alone: the detector's sigmas predict them
    (NEES, chi2 with 5 dof: mean 5; over the settings here within a factor 2, none beyond the
    99.9 % quantile)."""
    src, _ = run
    nees = []
    for s in src.settings:
        _, row = measure_setting(bench.true, src.tube_frames(s), s, bench.tube_length_m, bench.tube_diameter_m)
        assert row["valid"] and row["axis_error_mrad"] < 1.0 and row["centre_error_mm"] < 1.0
        nees.append(row["nees"])
    assert 2.5 < np.mean(nees) < 10 and max(nees) < chi2.ppf(0.999, 5), nees
