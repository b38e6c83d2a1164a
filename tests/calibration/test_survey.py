"""The datum from surveyed named targets and the cameras' agreement with the survey, on the bench's
twin (projected points with noise: the rendered run is in tests/sim/test_lab.py); bad input."""

import numpy as np
import pytest

from cabletrack.calibration.errors import CalibrationError
from cabletrack.calibration.observations import ObservationSet
from cabletrack.calibration.survey import calibrate_with_survey, check_survey, survey_agreement
from cabletrack.exchange.targets import Targets
from cabletrack.sim.lab import make_bench

NOISE_PX = 0.05


def _observations(bench, n_wand=60, seed=3, drop_targets_of=()):
    """The wand (one LED per frame) and the frame's targets through the true cameras, with noise."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array(bench.plant.workspace.min_m), np.array(bench.plant.workspace.max_m)
    X = rng.uniform(lo + 0.15 * (hi - lo), hi - 0.15 * (hi - lo), (n_wand, 3))
    ids = [str(i) for i in bench.survey.ids]
    P = np.vstack([X, bench.targets_true_m])
    cam, point, uv = [], [], []
    for c, tc in enumerate(bench.true):
        u, ok = tc.project(P, within_image=True)
        for p in np.flatnonzero(ok):
            if p >= n_wand and tc.name in drop_targets_of:
                continue
            cam.append(c), point.append(p), uv.append(u[p] + rng.normal(0, NOISE_PX, 2))
    pf = list(range(n_wand)) + [-1] * len(ids)
    pid = ["wand"] * n_wand + ids
    return ObservationSet([c.name for c in bench.true], [[c.width, c.height] for c in bench.true], cam, point,
                          np.array(uv), np.full(len(cam), NOISE_PX), pf, np.array(pid, dtype=str))


@pytest.fixture(scope="module")
def bench(lab):
    return make_bench(lab, seed=5)


def _centre_errors_mm(cal, bench):
    return np.array([np.linalg.norm(c - t.centre_W) for c, t in zip(cal.centres, bench.true)]) * 1e3


def test_datum_from_the_survey_and_the_agreement(bench):
    obs = _observations(bench)
    cal, info = calibrate_with_survey(obs, bench.nominal, bench.survey)
    assert cal.frame == "world" and [c.model for c in cal.cameras] == ["fisheye"] * 4
    assert np.all(_centre_errors_mm(cal, bench) < 1.0)
    # the survey's sigmas weight the datum: each used, and named
    assert sorted(cal.datum["targets"]) == sorted(info["survey"].used) and "F-NE-00" in cal.datum["targets"]
    a = info["agreement"]
    assert set(a.per_camera) == {"ne", "nw", "sw", "se"}
    for n, pc in a.per_camera.items():
        assert pc["n"] >= 6
        # the survey's own error (0.2 mm per axis at 1 to 2 m: ~0.05 px) plus the pixel noise
        assert pc["rms_px"] < 0.2 and pc["rms_mm"] < 1.0
    # the network's targets against the survey: at the survey's sigma
    assert a.target_rms_mm < 3 * 0.2 * np.sqrt(3)
    # px and mm are the same residual at the target's range (an independent reprojection)
    row = a.rows[0]
    cam = [c.with_pose(T) for c, T in zip(cal.cameras, cal.T_C_W)][cal.camera_names.index(row["camera"])]
    X = bench.survey.by_id()[row["target"]][0]
    k = np.flatnonzero((cal.observations.point_id[cal.observations.point] == row["target"])
                       & (cal.observations.cam == cal.camera_names.index(row["camera"])))[0]
    assert np.linalg.norm(cam.project(X)[0] - cal.observations.uv[k]) == pytest.approx(row["px"], rel=1e-9)


def test_targets_missing_from_the_survey_and_a_camera_without_targets(bench):
    obs = _observations(bench, drop_targets_of=("se",))
    keep = [i != "F-NE-00" for i in bench.survey.ids]
    survey = Targets(bench.survey.ids[keep], bench.survey.positions_m[keep], bench.survey.sigma_m[keep])
    chk = check_survey(obs, survey)
    assert chk.unsurveyed == ["F-NE-00"] and chk.cameras_without_target == ["se"]
    assert any("missing from the survey" in p for p in chk.problems)
    assert any("camera 'se' sees no surveyed target" in p for p in chk.problems)
    cal, info = calibrate_with_survey(obs, bench.nominal, survey)
    assert "F-NE-00" not in cal.datum["targets"]
    assert info["agreement"].per_camera["se"]["n"] == 0
    # se is placed by the wand alone; with 11 targets seen by three cameras the datum is weaker
    assert np.all(_centre_errors_mm(cal, bench) < 2.0)


def test_too_few_surveyed_targets(bench):
    obs = _observations(bench, n_wand=30)
    survey = Targets(bench.survey.ids[:2], bench.survey.positions_m[:2], bench.survey.sigma_m[:2])
    with pytest.raises(CalibrationError, match=r"only 2 surveyed targets .* the datum needs at least 3"):
        calibrate_with_survey(obs, bench.nominal, survey)


def test_agreement_needs_the_world_frame(bench):
    from cabletrack.calibration.network import calibrate_network

    obs = _observations(bench, n_wand=40)
    cal, _ = calibrate_network(obs, intrinsics={c.name: c for c in bench.nominal})
    with pytest.raises(ValueError, match="world frame"):
        survey_agreement(cal, bench.survey)


def test_omnidir_cameras_keep_their_model(bench):
    """The same bench with Scaramuzza (omnidir) cameras whose polynomial is the equidistant lens'
    (rho / tan rho = 1 - rho^2 / 3 - rho^4 / 45 ...): the bundle adjustment keeps the model and the
    centres land within 1 mm of the truth."""
    import dataclasses

    from cabletrack.camera import CameraModel

    def omni(c):
        return CameraModel(c.name, "omnidir", c.width, c.height, c.K, [-1 / 3, 0.0, -1 / 45], c.T_C_W)

    b = dataclasses.replace(bench, nominal=[omni(c) for c in bench.nominal], true=[omni(c) for c in bench.true])
    cal, info = calibrate_with_survey(_observations(b), b.nominal, b.survey)
    assert [c.model for c in cal.cameras] == ["omnidir"] * 4
    assert np.all(_centre_errors_mm(cal, b) < 1.0)
    assert max(pc["rms_px"] for pc in info["agreement"].per_camera.values()) < 0.2
