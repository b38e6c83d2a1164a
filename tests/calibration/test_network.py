"""End to end: the real LED-wand set against MultiCamSelfCal's published result, the simulated
mosaic-30m network against its truth, the CLI."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from cabletrack.calibration.network import CalibrationError, calibrate_network
from cabletrack.calibration.observations import read_mcsc
from cabletrack.exchange.observations import write_observations
from cabletrack.calibration.synthetic import ring_rig, simulate_receiver_observations
from cabletrack.geometry.transforms import R_from_rvec, rvec_from_R

# Svoboda, Martinec, Pajdla, PRESENCE 14(4), 2005: the toolbox's result on this very set
# (strawlab/test-data/DATA20100906_134124), quoted in ../shared/data/led-wand-4cam/SOURCE.md.
PUBLISHED_MEAN_PX = 0.62
PUBLISHED_PER_CAMERA_PX = [0.69, 0.70, 0.78, 0.53]


@pytest.fixture(scope="module")
def wand(shared_data):
    obs = read_mcsc(shared_data / "led-wand-4cam")
    return obs, calibrate_network(obs)[0]


def test_led_wand_beats_multicamselfcal(wand):
    obs, res = wand
    st = res.stats
    assert st["mean_reprojection_px"] < PUBLISHED_MEAN_PX
    assert np.all(np.array(st["per_camera_mean_px"]) < PUBLISHED_PER_CAMERA_PX)
    # every camera placed, and nearly every frame kept (the toolbox kept 522 of 523 frames)
    assert np.all(np.isfinite(res.rvec)) and len(res.camera_names) == 4
    assert st["points"] > 0.98 * obs.n_points
    assert st["observations_used"] > 0.95 * obs.n_obs
    # self-calibrated focal lengths within their 3-sigma of the mean of the four (same model
    # of camera and lens: 752 x 480 at about 1000 px is a plausible 6 mm lens on a 1/3" sensor)
    f = res.K[:, 0, 0]
    assert np.all(np.abs(f - np.median(f)) < 0.25 * np.median(f))


def test_led_wand_errors_reproduce(wand):
    """The reported errors are the reprojection errors of the returned cameras and points
    (projected independently by cabletrack.camera's model, one camera at a time)."""
    from cabletrack.camera import CameraModel
    from cabletrack.geometry import T_from_rvec_tvec

    obs, res = wand
    m = obs.merge_repeated()
    for c in range(m.n_cameras):
        k = np.flatnonzero(res.used & (m.cam == c))
        cam = CameraModel("c", "pinhole", 752, 480, res.K[c], res.dist[c], T_from_rvec_tvec(res.rvec[c], res.tvec[c]))
        uv, _ = cam.project(res.X[m.point[k]])
        e = np.linalg.norm(uv - m.uv[k], axis=1)
        np.testing.assert_allclose(e, res.error_px[k], rtol=1e-9, atol=1e-9)
    assert np.nanmean(res.error_px[res.used]) == pytest.approx(res.stats["mean_reprojection_px"])


def _mosaic_run(plant, seed, step="5min"):
    sim = simulate_receiver_observations(plant, step=step, seed=seed)
    ref = {int(i): (sim.targets_surveyed_W[k], 0.001) for k, i in enumerate(sim.target_ids)}
    layout = {int(i): x for i, x in zip(plant.led_ids, plant.led_positions_m)}
    res, _ = calibrate_network(sim.obs, reference=ref, layout=layout)
    C_true = -np.einsum("nji,nj->ni", sim.T_C_W[:, :3, :3], sim.T_C_W[:, :3, 3])
    dC = res.centres - C_true
    dR = rvec_from_R(R_from_rvec(res.rvec) @ np.swapaxes(sim.T_C_W[:, :3, :3], 1, 2))
    return sim, res, dC, dR


def test_mosaic_network_within_5mm_and_0p1mrad(mosaic):
    """8 cameras, 16 receiver LEDs over a day (0.2 px, 1 % outliers), 12 surveyed targets (1 mm)."""
    sim, res, dC, dR = _mosaic_run(mosaic, seed=0)
    assert res.frame == "world"
    assert np.linalg.norm(dC, axis=1).max() < 0.005
    assert np.linalg.norm(dR, axis=1).max() < 1e-4
    # the injected gross errors on LED observations are all rejected, few good ones are
    o, m = sim.obs, res.observations
    key = o.point * o.n_cameras + o.cam
    mkey = m.point * m.n_cameras + m.cam
    led = o.point_frame[o.point] >= 0
    pos = np.searchsorted(mkey, key[led])  # merged observations are sorted by key
    assert np.array_equal(mkey[pos], key[led])
    bad_used = res.used[pos[sim.outlier[led]]]
    assert not bad_used.any()
    good = pos[~sim.outlier[led]]
    assert res.used[good].mean() > 0.9  # the rest: frames whose body could not be placed
    assert 0.15 < res.stats["mean_reprojection_px"] < 0.3  # 0.2 px noise: Rayleigh mean 0.25


@pytest.mark.slow
def test_mosaic_reported_std_consistent_monte_carlo(mosaic):
    """Normalised errors of the camera centres over seeds: chi^2 with 3 dof per camera."""
    d2, rot = [], []
    for seed in (1, 2, 3):
        _, res, dC, dR = _mosaic_run(mosaic, seed=seed)
        for c in range(len(dC)):
            d2.append(dC[c] @ np.linalg.solve(res.world.cov_centre[c], dC[c]))
            rot.append(dR[c] @ np.linalg.solve(res.world.cov_pose[c][:3, :3], dR[c]))
    # 24 draws, strongly correlated through the shared datum: a loose band around 3
    assert 1.0 < np.mean(d2) < 6.0, np.mean(d2)
    assert 1.0 < np.mean(rot) < 6.0, np.mean(rot)


def _isolate(o, cam, keep=0):
    """Give camera ``cam``'s observations (all but the first ``keep``) points of their own."""
    k = np.flatnonzero(o.cam == cam)[keep:]
    o.point[k] = o.n_points + np.arange(len(k))
    o.point_frame = np.concatenate([o.point_frame, 10_000 + np.arange(len(k))])
    o.point_id = np.concatenate([o.point_id, np.full(len(k), "0")])
    return o


def test_unplaced_camera_is_named():
    rig = ring_rig(n_cameras=4, n_points=150, seed=3)
    o = _isolate(rig.obs, 3)  # camera 3 sees points of its own only
    with pytest.raises(CalibrationError, match="cam3") as err:
        calibrate_network(o, intrinsics=rig.intrinsics)
    assert err.value.unplaced == ["cam3"]


def test_cli_extrinsic(shared_data, tmp_path):
    from cabletrack.camera import read_camera_file
    from cabletrack.cli.main import app

    out = tmp_path / "net.yaml"
    png = tmp_path / "net.png"
    r = CliRunner().invoke(app, ["calib", "extrinsic", "--observations", str(shared_data / "led-wand-4cam"),
                                 "-o", str(out), "--json", "--plot", str(png)])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    for key in ("cameras", "mean_reprojection_px", "rms_reprojection_px", "per_camera_mean_px", "points",
                "observations_used", "outliers"):
        assert key in d
    assert d["mean_reprojection_px"] < PUBLISHED_MEAN_PX
    cams = read_camera_file(out)
    assert [c.name for c in cams] == d["cameras"] and all(c.pose_known for c in cams)
    assert png.stat().st_size > 10_000
    good = out.read_bytes()
    # a failing run (a camera with no overlap) names the camera and leaves the good file alone
    o = _isolate(ring_rig(n_cameras=3, n_points=60, seed=1).obs, 2)
    bad = tmp_path / "bad.jsonl"
    write_observations(bad, o.to_frames())
    r = CliRunner().invoke(app, ["calib", "extrinsic", "--observations", str(bad), "-o", str(out)])
    assert r.exit_code != 0
    assert "cam2" in r.output and "Traceback" not in r.output
    assert out.read_bytes() == good


def test_too_little_overlap_is_named():
    rig = ring_rig(n_cameras=4, n_points=150, seed=3)
    o = _isolate(rig.obs, 3, keep=5)  # camera 3 keeps only 5 of its points in common with the others
    with pytest.raises(CalibrationError, match=r"\['cam3'\] could not be placed") as err:
        calibrate_network(o, intrinsics=rig.intrinsics)
    assert err.value.unplaced == ["cam3"]


def test_cli_world_frame_from_jsonl(mosaic, tmp_path):
    """The CLI path with JSON Lines, intrinsics file, reference CSV and the plant's LED layout."""
    from cabletrack.camera import cameras_from_plant, read_camera_file, write_camera_file
    from cabletrack.cli.main import app

    sim = simulate_receiver_observations(mosaic, step="10min", seed=5)
    obs_path, intr, tg = tmp_path / "day.jsonl", tmp_path / "cams.yaml", tmp_path / "targets.csv"
    write_observations(obs_path, sim.obs.to_frames())
    write_camera_file(intr, cameras_from_plant(mosaic))
    tg.write_text("id,x_m,y_m,z_m,sigma_m\n" + "".join(
        f"{i},{x[0]:.6f},{x[1]:.6f},{x[2]:.6f},0.001\n" for i, x in zip(sim.target_ids, sim.targets_surveyed_W)))
    out = tmp_path / "net.yaml"
    r = CliRunner().invoke(app, ["calib", "extrinsic", "--observations", str(obs_path), "--intrinsics", str(intr),
                                 "--reference", str(tg), "--plant", "mosaic-30m", "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["frame"] == "world"
    cams = read_camera_file(out)
    C = np.array([-c.T_C_W[:3, :3].T @ c.T_C_W[:3, 3] for c in cams])
    C_true = -np.einsum("nji,nj->ni", sim.T_C_W[:, :3, :3], sim.T_C_W[:, :3, 3])
    err = np.linalg.norm(C - C_true, axis=1)
    std = np.linalg.norm(np.array([d["centre_std_m"][c.name] for c in cams]), axis=1)
    assert err.max() < 0.005 and np.all(err < 4 * std)
    assert (cams[0].width, cams[0].height) == (mosaic.cameras[0].image_width, mosaic.cameras[0].image_height)


def test_lab_fisheye_network_end_to_end(lab):
    """calibrate_network with lab-1to15's fisheye cameras given as camera models (initialisation
    on unprojected rays, bundle adjustment with the fisheye model, the wand as a rigid body of
    known layout): mean reprojection error at the noise level, and after the best rigid fit of
    the network frame to the truth (Kabsch) the camera centres within 1 mm."""
    from cabletrack.calibration.observations import ObservationSet
    from cabletrack.camera import cameras_from_plant

    cams = cameras_from_plant(lab)
    rng = np.random.default_rng(21)
    local = np.array([[-0.25, 0.0, 0.0], [0.0, 0.0, 0.0], [0.15, 0.08, 0.0]])
    lo, hi = np.array(lab.workspace.min_m), np.array(lab.workspace.max_m)
    cam, point, uv = [], [], []
    n_frames = 200
    for f in range(n_frames):
        X = local @ R_from_rvec(rng.normal(size=3)).T + rng.uniform(lo + 0.1, hi - 0.1)
        for c, cm in enumerate(cams):
            u, ok = cm.project(X, within_image=True)
            for k in np.flatnonzero(ok):
                cam.append(c), point.append(3 * f + k), uv.append(u[k])
    uv = np.array(uv) + rng.normal(scale=0.15, size=(len(uv), 2))
    obs = ObservationSet([c.name for c in cams], [[c.width, c.height] for c in cams], cam, point, uv,
                         np.full(len(cam), 0.15), np.repeat(np.arange(n_frames), 3), np.tile(np.arange(3), n_frames))
    res, _ = calibrate_network(obs, intrinsics={c.name: c for c in cams}, layout=dict(enumerate(local)))
    assert [c.model for c in res.cameras] == ["fisheye"] * 4
    assert res.stats["mean_reprojection_px"] < 0.25
    est = res.centres
    true = np.array([c.centre_W for c in cams])
    a, b = est - est.mean(0), true - true.mean(0)
    U, _, Vt = np.linalg.svd(a.T @ b)
    D = np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))])
    fit = a @ (U @ D @ Vt) + true.mean(0)
    assert np.max(np.linalg.norm(fit - true, axis=1)) < 1e-3
