"""The network's world frame and scale from surveyed named targets, and how well the cameras agree
with the survey.

The bench's frame carries targets (``F-NE-00``, ...) measured by an industrial photogrammetry
system or a laser tracker, each with its standard deviation. :func:`calibrate_with_survey` runs
the network self-calibration (``calibration.network.calibrate_network``: the wand's points and the
targets seen by the cameras) and fixes its datum on the targets, each weighted by its survey
sigma (Umeyama's similarity with its covariance, ``calibration.datum``). :func:`survey_agreement`
then says, per target and per camera, how far the calibrated cameras are from the survey:

- ``px``: the surveyed position projected by the calibrated camera against where the camera saw the
  target (the reprojection residual of the survey, not of the network's own estimate);
- ``mm``: the distance of the surveyed position from the camera's back-projected ray through the
  observed pixel (the same residual at the target's range, in the frame's units);
- per target, the network's triangulated position minus the survey [mm] (the datum's residual).

Bad input is reported, not raised, where the calibration can go on: observed target ids that the
survey does not hold, surveyed targets that no camera saw, cameras that see no surveyed target
(their pose comes from the wand alone). Fewer than three surveyed targets seen by two cameras or
more cannot fix a datum: :class:`~cabletrack.calibration.errors.CalibrationError` with the ids.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cabletrack.calibration.errors import CalibrationError
from cabletrack.calibration.network import NetworkCalibration, calibrate_network
from cabletrack.calibration.observations import ObservationSet
from cabletrack.exchange.targets import Targets, id_key

__all__ = ["SurveyCheck", "SurveyAgreement", "check_survey", "calibrate_with_survey", "survey_agreement",
           "targets_from_plant"]


def targets_from_plant(plant) -> Targets:
    """The plant's ``reference_targets`` as :class:`Targets` (ids, positions [m], sigma [m])."""
    rt = plant.reference_targets
    return Targets(np.array([str(t.id) for t in rt], dtype=str), np.array([t.position_m for t in rt], float).reshape(-1, 3),
                   np.array([t.sigma_m for t in rt], float))


@dataclass
class SurveyCheck:
    """What the observations and the survey have in common.

    used : surveyed ids seen by two or more cameras (the datum's targets); unsurveyed : observed
    static ids missing from the survey; unseen : surveyed ids no camera saw (or only one);
    cameras_without_target : cameras that see no surveyed target; problems : one sentence each.
    """

    used: list
    unsurveyed: list
    unseen: list
    cameras_without_target: list
    problems: list = field(default_factory=list)


def check_survey(obs: ObservationSet, survey: Targets) -> SurveyCheck:
    """Compare the observed static targets with the survey (module docstring)."""
    static = np.flatnonzero(obs.point_frame < 0)
    sid = set(str(i) for i in survey.ids)
    seen_by: dict[str, set] = {}
    for p in static:
        cams = set(obs.cam[obs.point == p].tolist())
        seen_by.setdefault(str(obs.point_id[p]), set()).update(cams)
    observed = sorted(seen_by, key=id_key)
    unsurveyed = [i for i in observed if i not in sid]
    used = [i for i in observed if i in sid and len(seen_by[i]) >= 2]
    unseen = [i for i in sorted(sid, key=id_key) if i not in used]
    with_t = set().union(*[seen_by[i] for i in observed if i in sid]) if observed else set()
    no_t = [obs.camera_names[c] for c in range(obs.n_cameras) if c not in with_t]
    problems = []
    if unsurveyed:
        problems.append(f"targets {unsurveyed} were seen but are missing from the survey: not used for the datum")
    if unseen:
        problems.append(f"surveyed targets {unseen} were seen by fewer than two cameras: not used for the datum")
    for n in no_t:
        problems.append(f"camera {n!r} sees no surveyed target: its pose comes from the wand alone")
    return SurveyCheck(used, unsurveyed, unseen, no_t, problems)


@dataclass
class SurveyAgreement:
    """How well the calibrated cameras agree with the survey (module docstring).

    rows : one dict per (target, camera) sighting: target, camera, px (reprojection of the survey
    [px]), mm (survey's distance from the back-projected ray [mm]); targets : per target, the
    network's position minus the survey dx, dy, dz and their norm [mm], and its survey sigma [mm];
    per_camera : camera -> n, rms_px, max_px, rms_mm, max_mm (NaN where the camera sees none);
    rms_px, rms_mm : over every sighting; target_rms_mm : rms of the targets' 3D residuals.
    """

    rows: list
    targets: list
    per_camera: dict
    rms_px: float
    rms_mm: float
    target_rms_mm: float

    def to_dict(self) -> dict:
        return {"rms_px": self.rms_px, "rms_mm": self.rms_mm, "target_rms_mm": self.target_rms_mm,
                "per_camera": self.per_camera, "targets": self.targets, "sightings": self.rows}


def survey_agreement(cal: NetworkCalibration, survey: Targets, cameras=None) -> SurveyAgreement:
    """Residuals of the survey against the calibrated cameras (in the world frame).

    cal : a calibration in the world frame (``cal.frame == 'world'``) with its ``observations``.
    survey : the targets. cameras : the calibrated CameraModels in W (default: ``cal.cameras``
    posed by ``cal.T_C_W``).
    """
    if cal.frame != "world":
        raise ValueError("survey_agreement needs a calibration in the world frame (give the survey as reference)")
    obs = cal.observations
    if cameras is None:
        if cal.cameras is None:
            raise ValueError("survey_agreement needs the calibrated cameras (CameraModel intrinsics)")
        cameras = [c.with_pose(T) for c, T in zip(cal.cameras, cal.T_C_W)]
    by_id = survey.by_id()
    rows = []
    static = np.flatnonzero(obs.point_frame < 0)
    for p in static:
        tid = str(obs.point_id[p])
        if tid not in by_id:
            continue
        X = by_id[tid][0]
        for k in np.flatnonzero(obs.point == p):
            c = int(obs.cam[k])
            cam = cameras[c]
            uv, ok = cam.project(X)
            ray, rok = cam.unproject(obs.uv[k])
            d = ray @ cam.T_C_W[:3, :3]  # the ray in W
            v = X - cam.centre_W
            perp = v - (v @ d) * d
            rows.append({"target": tid, "camera": obs.camera_names[c],
                         "px": float(np.linalg.norm(uv - obs.uv[k])) if ok else float("nan"),
                         "mm": float(np.linalg.norm(perp) * 1e3) if rok else float("nan")})
    tg = []
    for tid in sorted({r["target"] for r in rows}, key=id_key):
        p = int(np.flatnonzero((obs.point_frame < 0) & (obs.point_id == tid))[0])
        d = (cal.X[p] - by_id[tid][0]) * 1e3
        tg.append({"target": tid, "dx_mm": float(d[0]), "dy_mm": float(d[1]), "dz_mm": float(d[2]),
                   "norm_mm": float(np.linalg.norm(d)), "survey_sigma_mm": by_id[tid][1] * 1e3})
    per = {}
    for n in obs.camera_names:
        px = np.array([r["px"] for r in rows if r["camera"] == n])
        mm = np.array([r["mm"] for r in rows if r["camera"] == n])
        rms = (lambda a: float(np.sqrt(np.nanmean(a ** 2))) if len(a) else float("nan"))
        mx = (lambda a: float(np.nanmax(a)) if len(a) else float("nan"))
        per[n] = {"n": int(len(px)), "rms_px": rms(px), "max_px": mx(px), "rms_mm": rms(mm), "max_mm": mx(mm)}
    allpx = np.array([r["px"] for r in rows])
    allmm = np.array([r["mm"] for r in rows])
    tn = np.array([t["norm_mm"] for t in tg])
    f = (lambda a: float(np.sqrt(np.nanmean(a ** 2))) if len(a) else float("nan"))
    return SurveyAgreement(rows, tg, per, f(allpx), f(allmm), f(tn))


def calibrate_with_survey(obs: ObservationSet, cameras, survey: Targets, *, free_intrinsics=("f", "cx", "cy"),
                          default_sigma_m: float = 0.001, **kwargs) -> tuple[NetworkCalibration, dict]:
    """Self-calibrate the network (the wand's points and the targets) and fix its datum on the survey.

    Parameters
    ----------
    obs : observations: moving points by frame, the frame's targets as static ids.
    cameras : sequence of CameraModel, the nominal cameras (any model: their intrinsics start the
        bundle adjustment, which keeps the model; the poses are not used).
    survey : the surveyed targets (named ids, positions in W [m], sigma [m], ``default_sigma_m``
        where the file gives none).
    free_intrinsics : intrinsics estimated per camera (each camera model's ``intrinsic_names``, and
        ``f`` for a common focal length).
    kwargs : passed to ``calibrate_network``.

    Returns
    -------
    (calibration in W, info) where info holds the ``SurveyCheck`` ('survey'), the agreement
    ('agreement', ``SurveyAgreement``) and the network's own record ('network').

    Raises
    ------
    CalibrationError when fewer than three surveyed targets are seen by two cameras or more (the
    datum needs three), or when the network cannot place a camera.
    """
    chk = check_survey(obs, survey)
    if len(chk.used) < 3:
        raise CalibrationError(f"only {len(chk.used)} surveyed targets ({chk.used}) are seen by two or more "
                               f"cameras; the datum needs at least 3. " + " ".join(chk.problems))
    ref = {i: v for i, v in survey.by_id(default_sigma_m).items() if i in chk.used}
    intr = {c.name: c for c in cameras}
    cal, info = calibrate_network(obs, intrinsics=intr, free_intrinsics=tuple(free_intrinsics), reference=ref, **kwargs)
    agree = survey_agreement(cal, survey)
    return cal, {"survey": chk, "agreement": agree, "network": info}
