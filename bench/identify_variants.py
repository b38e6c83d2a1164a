"""Identification variants on a simulated day, against the twin's truth (the checks of docs/cdpr.md).

Usage: PYTHONPATH=src python bench/identify_variants.py DIR VARIANT OUT.json
VARIANT: ``all`` (the day's 400 samples and the sweep's 200, the cameras' calibration errors fitted),
``day-only`` (no sweep samples), ``true-poses`` (the twin's true centres and axes instead of the
measured ones; the measured spin about the axis kept with its covariance, the centre's covariance
scaled by 0.01; no camera errors). Writes the identification and prints the parameter table against
the truth.
"""
import json
import sys
import time

import numpy as np

from cabletrack.cdpr.identify import identify
from cabletrack.pose.sensitivity import camera_pose_errors
from cabletrack.control.controller import axis_error_vector
from cabletrack.geometry import R_from_rvec
from cabletrack.plant import load_plant
from cabletrack.sim.identification import run_models, samples_from_run, true_parameters
from cabletrack.sim.run_folder import read_run

run, variant, out = sys.argv[1], sys.argv[2], sys.argv[3]
p = load_plant("mosaic-30m")
folder = read_run(run)
st, a = folder.settings, folder.closed
kin, towers, _ = run_models(st)
s, idx = samples_from_run(p, a, st, max_samples=400, max_calibration_samples=0 if variant == "day-only" else 200)
if variant == "true-poses":
    T = s.T_W_R.copy()
    for k, j in enumerate(idx):
        T[k, :3, 3] = a["true_center_m"][j]
        T[k, :3, :3] = R_from_rvec(axis_error_vector(T[k, :3, 2], a["true_axis"][j])) @ T[k, :3, :3]
    s.T_W_R = T
    cov = s.pose_covariance.copy()
    cov[:, 3:, :] *= 0.1  # the centre's error is gone (1/10 of its sigma left); the rotation's (the spin) stays
    cov[:, :, 3:] *= 0.1
    s.pose_covariance = cov
t0 = time.perf_counter()
if variant == "true-poses":
    errors = None
else:
    errors = camera_pose_errors(p, s.T_W_R)
r = identify(p, s, kinematics=kin, towers=towers, pose_errors=errors)
json.dump({"names": r.names, "estimate": r.estimate.tolist(), "sigma": r.sigma.tolist(),
           "prior_sigma": r.prior_sigma.tolist(), "weak": r.weak, "info": r.info,
           "wall_s": time.perf_counter() - t0}, open(out, "w"))
truth, _ = true_parameters(p, st, a["times_utc"])
n = len(truth)
e, sig = r.estimate[:n] - truth, r.sigma[:n]
z = e / sig
E, S = e[:56].reshape(8, 7), sig[:56].reshape(8, 7)
print("info", {k: r.info[k] for k in ("chi2_per_dof", "rms_mm", "n_samples", "iterations")})
for i, c in enumerate(p.cables):
    print(f"{c.name:10s} exit {1e3 * np.linalg.norm(E[i, :3]):5.1f} mm (sigma {np.round(1e3 * S[i, :3], 1)}) "
          f"EA {100 * E[i, 3]:+6.2f} % ({100 * S[i, 3]:.2f}) offset {1e3 * E[i, 5]:+6.2f} mm ({1e3 * S[i, 5]:.2f}) "
          f"drum {100 * E[i, 6]:+.3f} % ({100 * S[i, 6]:.3f})")
for j in r.indices("tower["):
    print(r.names[j], f"{100 * e[j]:+.1f} % (sigma {100 * sig[j]:.1f})")
print({f"within {k} sigma": round(float(np.mean(np.abs(z) <= k)), 2) for k in (1, 2, 3)})
print("worst", [(r.names[j], round(float(z[j]), 1)) for j in np.argsort(-np.abs(z))[:6]])
