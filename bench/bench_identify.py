"""The robot's self-calibration: one online fit's cost (150 samples of June 21's tracking, catenary,
compliant towers, 15 evaluations as control.OnlineIdentificationConfig has them) with the cameras'
calibration errors estimated alongside, against the same fit without them and the straight-cable
fit, measured in the same run. The samples are the lengths of a perturbed robot (length offsets
and EA off) at the aim poses, with the poses' and load cells' noise, so what is timed is the fit,
not a twin."""

from __future__ import annotations

import time

import numpy as np


def run() -> dict:
    import pandas as pd

    from cabletrack.cdpr.identify import Identification, Samples, identified_model, identify, parameter_names
    from cabletrack.control.nominal import home_lengths
    from cabletrack.geometry import R_from_rvec
    from cabletrack.optics import trajectory
    from cabletrack.plant import load_plant
    from cabletrack.pose.sensitivity import camera_pose_errors

    plant = load_plant("mosaic-30m")
    times = pd.date_range("2026-06-21T07:00Z", "2026-06-21T17:00Z", periods=150)
    _, a = trajectory(plant, times, trackable_only=True)
    T = a.T_W_R
    out = {"samples": int(len(T))}
    cov = np.diag([1e-7] * 3 + [1e-6] * 3)
    for kin in ("catenary", "straight"):
        names, units = parameter_names(plant, towers="compliant")
        x = np.zeros(len(names))
        m = len(plant.cables)
        x[5:7 * m:7] = np.linspace(0.002, -0.002, m)
        x[3:7 * m:7] = np.linspace(-0.05, 0.05, m)
        p = len(x)
        home = home_lengths(plant, kin, towers="compliant")
        truth = identified_model(plant, Identification(names, units, x, np.eye(p), np.ones(p), np.ones(p),
                                                       np.ones(p), [], {}), kinematics=kin, towers="compliant",
                                 home_lengths_m=home)
        ik = [truth.ik(t, np.zeros(3)) for t in T]
        # the measured poses with the noise their covariance says, the load cells with 1 % (a fit on
        # exact samples stops after a few Jacobians; a real one uses its evaluations)
        rng = np.random.default_rng(0)
        T_meas = T.copy()
        for i in range(len(T)):
            d = rng.multivariate_normal(np.zeros(6), cov)
            T_meas[i, :3, :3] = R_from_rvec(d[:3]) @ T[i, :3, :3]
            T_meas[i, :3, 3] += d[3:]
        F = np.array([r.tensions for r in ik]) * (1 + 0.01 * rng.standard_normal((len(T), m)))
        s = Samples(T_meas, [r.unstretched_lengths for r in ik], F, home,
                    pose_covariance=np.repeat(cov[None], len(T), axis=0))
        variants = (("cameras", True), ("no_cameras", False)) if kin == "catenary" else (("no_cameras", False),)
        for label, cams in variants:
            t0 = time.perf_counter()
            errors = camera_pose_errors(plant, s.T_W_R) if cams else None
            t1 = time.perf_counter()
            r = identify(plant, s, kinematics=kin, towers="compliant", max_nfev=15, pose_errors=errors)
            t2 = time.perf_counter()
            key = f"fit_{kin}_{label}"
            out[f"{key}_s"] = round(t2 - t1, 2)
            out[f"{key}_parameters"] = int(len(r.estimate))
            out[f"{key}_evaluations"] = int(r.info["iterations"])
            out[f"{key}_chi2_per_dof"] = round(float(r.info["chi2_per_dof"]), 3)
            out[f"{key}_rms_mm"] = round(float(r.info["rms_mm"]), 4)
            if cams:
                out["camera_sensitivity_s"] = round(t1 - t0, 2)
    out["baseline"] = ("the same fit without the cameras' errors (56 + 4 robot parameters only), and with "
                       "straight cables, in the same run")
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=1))
