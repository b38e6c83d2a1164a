"""The 1:15 bench's procedure: calibrate the fisheye network from a wand and the surveyed frame,
then measure the glowing tube at the tripod settings the plant's sun path needs.

Two sources of frames, one procedure (:func:`run_bench`):

- :class:`RenderedBench`, the twin: the bench as built (:func:`make_bench`: the preset's cameras
  with mounting and lens errors drawn from a seed, the survey with its errors), its frames
  rendered on demand: a single LED moved through the volume (one spot per frame,
  ``sim.render.spots``), the frame's targets lit, the tube on its tripod (``sim.render.tube``);
- :class:`RecordedBench`, a folder of recorded images (layout in docs/lab.md, written for the twin
  by :func:`write_recording`).

The procedure: detect the LED and the targets (``vision.detect``), name the targets by the
nominal cameras' projection of the survey, self-calibrate the network with the fisheye models
and fix its datum on the survey (``calibration.survey``), then for every tripod setting detect
the tube in each camera (``vision.tube``) and solve its axis and centre from all of them
(``pose.cylinder``), against the set pose.

Tripod settings (:func:`tripod_settings`): the receiver's aim over a day (``optics.day_trajectory``
of the bench's plant, whose mirror and aim are the full plant's scaled by 1/15): the tube's centre
at the aim's centre, its axis at the aim's azimuth and elevation.
"""

from __future__ import annotations

import csv
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cabletrack.calibration.errors import CalibrationError
from cabletrack.calibration.observations import ObservationSet
from cabletrack.calibration.survey import calibrate_with_survey, targets_from_plant
from cabletrack.camera import CameraModel, cameras_from_plant
from cabletrack.exchange.targets import Targets, read_targets, write_targets
from cabletrack.geometry.transforms import R_from_rvec
from cabletrack.pose.cylinder import CylinderPose, solve_cylinder
from cabletrack.sim.render.models import SensorModel
from cabletrack.sim.render.readout import read_out
from cabletrack.sim.render.spots import add_spot
from cabletrack.sim.render.tube import Tube, render_tube_view
from cabletrack.vision.detect import detect_leds, load_frame
from cabletrack.vision.tube import detect_tube

__all__ = ["TripodSetting", "Bench", "make_bench", "tripod_settings", "RenderedBench", "RecordedBench",
           "bench_observations", "run_bench", "BenchResult", "write_recording", "binned", "unbinned",
           "measure_setting", "azimuth_elevation_deg"]

WAND_ID = "wand"


@dataclass(frozen=True)
class TripodSetting:
    """A set pose of the tube: name, azimuth_deg (east of north), elevation_deg [deg] of its axis,
    centre_m (3,) in W [m], time (the sun-path instant it stands for, ISO text or '')."""

    name: str
    azimuth_deg: float
    elevation_deg: float
    centre_m: tuple
    time: str = ""

    @property
    def axis(self) -> np.ndarray:
        az, el = math.radians(self.azimuth_deg), math.radians(self.elevation_deg)
        return np.array([math.cos(el) * math.sin(az), math.cos(el) * math.cos(az), math.sin(el)])


def azimuth_elevation_deg(axis) -> tuple[float, float]:
    """(azimuth east of north, elevation) of a direction (3,) in W [deg]."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return float(np.degrees(np.arctan2(a[0], a[1])) % 360.0), float(np.degrees(np.arcsin(np.clip(a[2], -1, 1))))


def tripod_settings(plant, date: str = "2026-06-21", step: str = "60min") -> list[TripodSetting]:
    """The tube's set poses over a day of the plant's sun path (module docstring)."""
    from cabletrack.optics import day_trajectory

    times, aim = day_trajectory(plant, date, step)
    out = []
    for k, t in enumerate(times):
        az, el = azimuth_elevation_deg(aim.axis[k])
        out.append(TripodSetting(f"S{k:02d}", az, el, tuple(float(v) for v in aim.center_m[k]), t.isoformat()))
    return out


def binned(cam: CameraModel, n: int) -> CameraModel:
    """The camera read out with n x n binning: pixels n times larger (pixel centres' convention:
    the top-left pixel's centre at (0, 0)), the same lens and pose."""
    if n == 1:
        return cam
    K = cam.K.copy()
    K[:2, :2] /= n
    K[:2, 2] = (K[:2, 2] + 0.5) / n - 0.5
    return CameraModel(cam.name, cam.model, cam.width // n, cam.height // n, K, cam.dist, cam.T_C_W)


def unbinned(cam: CameraModel, n: int) -> CameraModel:
    """The full-resolution camera of one calibrated at n x n binning (the inverse of :func:`binned`)."""
    if n == 1:
        return cam
    K = cam.K.copy()
    K[:2, :2] *= n
    K[:2, 2] = (K[:2, 2] + 0.5) * n - 0.5
    return CameraModel(cam.name, cam.model, cam.width * n, cam.height * n, K, cam.dist, cam.T_C_W)


@dataclass
class Bench:
    """The bench as built: nominal cameras (the preset), true cameras (mounted and made with
    errors), the survey (named targets as measured) and the targets' true positions [m], the tube's
    size [m]."""

    plant: object
    nominal: list
    true: list
    survey: Targets
    targets_true_m: np.ndarray
    tube_length_m: float
    tube_diameter_m: float
    info: dict = field(default_factory=dict)


def make_bench(plant, *, seed: int = 0, mount_m: float = 0.003, mount_deg: float = 0.3, focal_rel: float = 0.003,
               centre_px: float = 1.5) -> Bench:
    """The bench's twin: the preset's cameras with mounting errors (position sigma ``mount_m`` [m] and
    rotation sigma ``mount_deg`` [deg] per axis), lens errors (focal length relative sigma
    ``focal_rel``, principal point sigma ``centre_px`` [px]); the targets' true positions are the
    survey's plus the survey's own error (its sigma per axis)."""
    if not plant.cameras:
        raise ValueError(f"plant {plant.name!r} has no cameras")
    if not plant.reference_targets:
        raise ValueError(f"plant {plant.name!r} has no surveyed reference targets")
    rng = np.random.default_rng(seed)
    nominal = cameras_from_plant(plant)
    true = []
    for c in nominal:
        T = c.T_C_W.copy()
        dR = R_from_rvec(rng.normal(0, math.radians(mount_deg), 3))
        C = c.centre_W + rng.normal(0, mount_m, 3)
        R = dR @ T[:3, :3]
        T[:3, :3], T[:3, 3] = R, -R @ C
        K = c.K.copy()
        K[0, 0] *= 1 + rng.normal(0, focal_rel)
        K[1, 1] = K[0, 0] * c.K[1, 1] / c.K[0, 0]
        K[:2, 2] += rng.normal(0, centre_px, 2)
        true.append(CameraModel(c.name, c.model, c.width, c.height, K, c.dist, T))
    survey = targets_from_plant(plant)
    X = survey.positions_m + rng.normal(size=survey.positions_m.shape) * survey.sigma_m[:, None]
    rc = plant.receiver
    return Bench(plant, nominal, true, survey, X, rc.length_m, rc.diameter_m, {"seed": seed})


def _spots_frame(cam: CameraModel, X, sensor: SensorModel, rng, *, intensity_e_m2: float = 2.0e4,
                 background_e: float = 20.0) -> np.ndarray:
    """A dark frame with point sources at X (n, 3) in W: flux intensity_e_m2 / d^2 [e-] each."""
    img = np.full((cam.height, cam.width), background_e, np.float32)
    uv, ok = cam.project(np.atleast_2d(X), within_image=True)
    d = np.linalg.norm(np.atleast_2d(X) - cam.centre_W, axis=1)
    for k in np.flatnonzero(ok):
        add_spot(img, uv[k, 0], uv[k, 1], intensity_e_m2 / d[k] ** 2, sensor.psf_sigma_px,
                 halo_fraction=sensor.halo_fraction, halo_sigma=sensor.halo_sigma_px)
    return read_out(img, sensor, rng, True)


class RenderedBench:
    """The twin's frames of the bench (module docstring). ``wand_positions_m`` (n, 3) [m]; the
    settings; ``occluders``: setting name -> opaque spheres (centre, radius [m]) in W;
    ``hidden``: setting name -> camera names that look away from the tube (out of view);
    ``binning``: the wand's and the targets' frames are read out n x n binned (the calibration's
    frames are smaller; the tube's are at full resolution)."""

    def __init__(self, bench: Bench, *, n_wand: int = 150, settings=None, target_frames: int = 3, seed: int = 0,
                 sensor: SensorModel | None = None, occluders=None, hidden=None, binning: int = 1):
        self.bench = bench
        self.binning = int(binning)
        self._cal_cams = [binned(c, self.binning) for c in bench.true]
        self.sensor = sensor or SensorModel(hot_pixels=0)
        rng = np.random.default_rng(seed + 1)
        lo, hi = np.array(bench.plant.workspace.min_m), np.array(bench.plant.workspace.max_m)
        span = hi - lo
        self.wand_positions_m = rng.uniform(lo + 0.15 * span, hi - 0.15 * span, (n_wand, 3))
        self.settings = list(settings) if settings is not None else tripod_settings(bench.plant)
        self.n_target_frames = target_frames
        self.seed = seed
        self.occluders = occluders or {}
        self.hidden = hidden or {}
        self.camera_names = [c.name for c in bench.nominal]

    def wand_frames(self):
        """Yields {camera: image} per wand position."""
        for f, X in enumerate(self.wand_positions_m):
            rng = np.random.default_rng([self.seed, 1, f])
            yield {c.name: _spots_frame(c, X, self.sensor, rng) for c in self._cal_cams}

    def target_frames(self):
        """Yields {camera: image} with the frame's targets lit."""
        for f in range(self.n_target_frames):
            rng = np.random.default_rng([self.seed, 2, f])
            yield {c.name: _spots_frame(c, self.bench.targets_true_m, self.sensor, rng) for c in self._cal_cams}

    def tube_frames(self, setting: TripodSetting) -> dict:
        """{camera: image} of the tube at a setting (the truth: the set pose)."""
        b = self.bench
        tube = Tube.make(setting.centre_m, setting.axis, b.tube_length_m, b.tube_diameter_m)
        out = {}
        for k, c in enumerate(b.true):
            if c.name in self.hidden.get(setting.name, ()):
                c = c.with_pose(_look_away(c.T_C_W))
            s = int(np.random.default_rng([self.seed, 3, k, zlib.crc32(setting.name.encode())]).integers(1 << 30))
            out[c.name] = render_tube_view(c, tube, sensor=self.sensor, occluders=self.occluders.get(setting.name, ()),
                                           seed=s)[0]
        return out


def _look_away(T):
    """The camera turned half a turn about its y axis (the tube out of its view)."""
    T = T.copy()
    Ry = R_from_rvec([0.0, math.pi, 0.0])
    T[:3, :3], T[:3, 3] = Ry @ T[:3, :3], Ry @ T[:3, 3]
    return T


class RecordedBench:
    """Recorded frames in a folder (layout in docs/lab.md): survey.csv, wand/<camera>/*.png,
    targets/<camera>/*.png, tube/settings.csv and tube/<setting>/<camera>.png."""

    def __init__(self, folder, camera_names):
        self.folder = Path(folder)
        self.camera_names = list(camera_names)
        if not self.folder.is_dir():
            raise ValueError(f"no recording folder {str(folder)!r}")
        for sub in ("wand", "targets"):
            for n in self.camera_names:
                d = self.folder / sub / n
                if not d.is_dir() or not any(d.glob("*.png")):
                    raise ValueError(f"{d}: no frames (*.png) of camera {n!r}; expected the layout of docs/lab.md")
        self.settings = _read_settings(self.folder / "tube" / "settings.csv")

    def survey(self) -> Targets:
        return read_targets(self.folder / "survey.csv")

    def _frames(self, sub):
        lists = {n: sorted((self.folder / sub / n).glob("*.png")) for n in self.camera_names}
        names = {n: [p.name for p in v] for n, v in lists.items()}
        common = sorted(set.intersection(*[set(v) for v in names.values()]))
        for f in common:
            yield {n: load_frame(self.folder / sub / n / f) for n in self.camera_names}

    def wand_frames(self):
        return self._frames("wand")

    def target_frames(self):
        return self._frames("targets")

    def tube_frames(self, setting: TripodSetting) -> dict:
        d = self.folder / "tube" / setting.name
        return {n: load_frame(d / f"{n}.png") for n in self.camera_names if (d / f"{n}.png").is_file()}


def _read_settings(path: Path) -> list[TripodSetting]:
    if not path.is_file():
        raise ValueError(f"no tripod settings file {str(path)!r} (columns name,azimuth_deg,elevation_deg,x_m,y_m,z_m)")
    out = []
    with path.open(newline="") as fh:
        r = csv.DictReader(fh)
        need = {"name", "azimuth_deg", "elevation_deg", "x_m", "y_m", "z_m"}
        if not need <= set(r.fieldnames or []):
            raise ValueError(f"{path}: the header must hold {sorted(need)}, got {r.fieldnames}")
        for k, row in enumerate(r, start=2):
            try:
                out.append(TripodSetting(row["name"].strip(), float(row["azimuth_deg"]), float(row["elevation_deg"]),
                                         (float(row["x_m"]), float(row["y_m"]), float(row["z_m"])),
                                         (row.get("time") or "").strip()))
            except ValueError:
                raise ValueError(f"{path}, line {k}: expected numbers in azimuth_deg, elevation_deg, x_m, y_m, z_m, "
                                 f"got {row}") from None
    return out


def write_recording(folder, source: RenderedBench, *, survey: Targets | None = None) -> Path:
    """Write a source's frames in the recorded layout (docs/lab.md): what a user's folder looks like."""
    import cv2

    folder = Path(folder)
    bench = source.bench
    for sub, frames in (("wand", source.wand_frames()), ("targets", source.target_frames())):
        for f, imgs in enumerate(frames):
            for n, img in imgs.items():
                (folder / sub / n).mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(folder / sub / n / f"{f:05d}.png"), img)
    (folder / "tube").mkdir(parents=True, exist_ok=True)
    with (folder / "tube" / "settings.csv").open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["name", "azimuth_deg", "elevation_deg", "x_m", "y_m", "z_m", "time"])
        for s in source.settings:
            w.writerow([s.name, f"{s.azimuth_deg:.6f}", f"{s.elevation_deg:.6f}", *(f"{v:.6f}" for v in s.centre_m), s.time])
            (folder / "tube" / s.name).mkdir(exist_ok=True)
            for n, img in source.tube_frames(s).items():
                cv2.imwrite(str(folder / "tube" / s.name / f"{n}.png"), img)
    sv = survey or bench.survey
    write_targets(folder / "survey.csv", sv.ids, sv.positions_m, sv.sigma_m)
    return folder


def _one_blob(img):
    """The brightest blob of a frame: (uv (2,) [px], sigma [px]), or None."""
    det = detect_leds(img)
    if len(det.x) == 0:
        return None
    k = int(np.argmax(det.flux))
    return np.array([det.x[k], det.y[k]]), float(det.sigma_px[k])


def bench_observations(source, nominal, survey: Targets, *, match_px: float = 20.0) -> tuple[ObservationSet, dict]:
    """Detections of the wand (one point per frame, id 'wand', the brightest blob of each camera)
    and of the frame's targets (a blob and a survey target's projection through the nominal camera
    that are each other's nearest, within ``match_px``, name each other; other blobs are counted,
    not used).

    Returns (ObservationSet, info: frames, per-camera wand detections, unmatched target blobs).
    """
    names = [c.name for c in nominal]
    index = {n: i for i, n in enumerate(names)}
    cam, point, uv, sig, pf, pid = [], [], [], [], [], []
    n_wand = 0
    per_cam = {n: 0 for n in names}
    for f, imgs in enumerate(source.wand_frames()):
        n_wand += 1
        for n, img in imgs.items():
            b = _one_blob(img)
            if b is None:
                continue
            cam.append(index[n]), point.append(f), uv.append(b[0]), sig.append(max(b[1], 0.02))
            per_cam[n] += 1
        pf.append(f)
        pid.append(WAND_ID)
    tids = [str(i) for i in survey.ids]
    tpoint = {t: n_wand + j for j, t in enumerate(tids)}
    pf += [-1] * len(tids)
    pid += tids
    unmatched = {n: 0 for n in names}
    seen_targets = {n: set() for n in names}
    for imgs in source.target_frames():
        for n, img in imgs.items():
            c = nominal[index[n]]
            det = detect_leds(img)
            if len(det.x) == 0:
                continue
            blobs = np.stack([det.x, det.y], axis=1)
            puv, ok = c.project(survey.positions_m, within_image=True)
            used = set()
            js = np.flatnonzero(ok)
            if len(js):  # mutual nearest neighbours within match_px
                D = np.linalg.norm(blobs[None, :, :] - puv[js, None, :], axis=2)
                for a, j in enumerate(js):
                    k = int(np.argmin(D[a]))
                    if D[a, k] < match_px and int(np.argmin(D[:, k])) == a:
                        used.add(k)
                        cam.append(index[n]), point.append(tpoint[tids[j]]), uv.append(blobs[k])
                        sig.append(max(float(det.sigma_px[k]), 0.02))
                        seen_targets[n].add(tids[j])
            unmatched[n] += len(blobs) - len(used)
    sizes = [[c.width, c.height] for c in nominal]
    obs = ObservationSet(names, sizes, cam, point, np.array(uv, float).reshape(-1, 2), sig, pf, np.array(pid, dtype=str))
    return obs, {"wand_frames": n_wand, "wand_detections": per_cam, "unmatched_target_blobs": unmatched,
                 "targets_seen": {n: sorted(v) for n, v in seen_targets.items()}}


@dataclass
class BenchResult:
    """What :func:`run_bench` measured.

    calibration : the NetworkCalibration in W (None when it failed); cameras : the calibrated
    CameraModels in W; survey_check, agreement : ``calibration.survey``'s; rows : one dict per
    tripod setting (set and measured azimuth, elevation, centre; the errors and sigmas; valid and
    reason); poses : setting name -> CylinderPose; problems : sentences; info : counts and times.
    """

    calibration: object
    cameras: list
    survey_check: object
    agreement: object
    rows: list
    poses: dict
    problems: list
    info: dict

    def to_dict(self) -> dict:
        cal = self.calibration
        return {"calibration": None if cal is None else {
                    "cameras": [c.name for c in self.cameras],
                    "centres_m": {c.name: c.centre_W.tolist() for c in self.cameras},
                    "rms_reprojection_px": cal.stats["rms_reprojection_px"],
                    "per_camera_rms_px": dict(zip(cal.camera_names, cal.stats["per_camera_rms_px"])),
                    "datum": {k: v for k, v in (cal.datum or {}).items()}},
                "survey": None if self.agreement is None else self.agreement.to_dict(),
                "survey_problems": [] if self.survey_check is None else self.survey_check.problems,
                "settings": self.rows, "problems": self.problems, "info": self.info}


def measure_setting(cameras, frames: dict, setting: TripodSetting, length_m: float, diameter_m: float,
                    camera_cov: dict | None = None) -> tuple[CylinderPose, dict]:
    """Detect the tube in every camera's frame and solve its pose (with the cameras' pose
    covariance when given); the row of the report."""
    by = {c.name: c for c in cameras}
    tubes = [detect_tube(img, by[n]) for n, img in frames.items() if n in by]
    pose = solve_cylinder(cameras, tubes, length_m=length_m, diameter_m=diameter_m, camera_cov=camera_cov)
    row = {"setting": setting.name, "time": setting.time, "set_azimuth_deg": setting.azimuth_deg,
           "set_elevation_deg": setting.elevation_deg, "set_centre_m": list(setting.centre_m),
           "valid": pose.valid, "reason": pose.reason, "cameras": pose.cameras_used,
           "not_seen": {t.camera: t.reason for t in tubes if not t.seen}}
    if pose.valid:
        e = pose.errors(setting.centre_m, setting.axis)
        a = pose.axis if pose.axis @ setting.axis >= 0 else -pose.axis
        az, el = azimuth_elevation_deg(a)
        row.update(azimuth_deg=az, elevation_deg=el, centre_m=pose.centre_m.tolist(),
                   axis_error_mrad=e["axis_rad"] * 1e3, centre_error_mm=e["centre_m"] * 1e3,
                   axis_sigma_mrad=pose.axis_sigma_rad * 1e3,
                   centre_sigma_mm=float(np.linalg.norm(pose.centre_sigma_m)) * 1e3, nees=e["nees"],
                   along_observable=pose.along_observable, ends_used=pose.ends_used)
    return pose, row


def run_bench(source, nominal, survey: Targets, *, length_m: float, diameter_m: float,
              free_intrinsics=("f", "cx", "cy"), settings=None, binning: int = 1) -> BenchResult:
    """The bench's procedure (module docstring) on a source of frames (rendered or recorded).

    nominal : the full-resolution nominal cameras; binning : the wand's and targets' frames are
    n x n binned (the calibration runs on the binned cameras and is scaled back for the tube).

    The calibration failing (too few surveyed targets seen, a camera that cannot be placed) gives
    a result with no calibration and the reason in ``problems``, and no tube measurement.
    """
    cal_nominal = [binned(c, binning) for c in nominal]
    obs, oinfo = bench_observations(source, cal_nominal, survey)
    problems = []
    try:
        cal, cinfo = calibrate_with_survey(obs, cal_nominal, survey, free_intrinsics=free_intrinsics)
    except CalibrationError as e:
        from cabletrack.calibration.survey import check_survey

        chk = check_survey(obs, survey)
        return BenchResult(None, [], chk, None, [], {}, [f"calibration failed: {e}"], {"observations": oinfo})
    cams = [unbinned(c.with_pose(T), binning) for c, T in zip(cal.cameras, cal.T_C_W)]
    chk = cinfo["survey"]
    problems += chk.problems
    rows, poses = [], {}
    joint = cal.world.info.get("cov_pose_joint") if cal.world is not None else None
    if joint is not None:
        ccov = (list(cal.camera_names), joint)
    else:
        ccov = {n: cal.cov_pose[i] for i, n in enumerate(cal.camera_names)} if cal.cov_pose is not None else None
    for s in (settings if settings is not None else source.settings):
        pose, row = measure_setting(cams, source.tube_frames(s), s, length_m, diameter_m, ccov)
        rows.append(row)
        poses[s.name] = pose
        if not pose.valid:
            problems.append(f"setting {s.name}: {pose.reason}")
    return BenchResult(cal, cams, chk, cinfo["agreement"], rows, poses, problems,
                       {"observations": oinfo, "network": {"passes": len(cinfo["network"]["passes"])}})
