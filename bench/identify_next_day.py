"""Self-calibration on the twin, then the next day's open loop with the identified model and the nominal one.

1. identify (``cdpr.identify``) from a ``simulate --out DIR`` folder of one day (its measured poses,
   commanded lengths and load cells), against the twin's true values (the same seed);
2. the open loop of a window of the next day on the same twin (seed), once with the controller's
   nominal model and once with ``identified_model``: the position error p50/p95/max while tracking.

Usage (about 3 min of identification on 400 samples, then two open loops of the window):

    PYTHONPATH=src python bench/identify_next_day.py DIR --date 2026-06-22 --start 10:00 --hours 2

or the whole next day at 30 s steps (the open loop has no loop dynamics to resolve; the winches'
rate limits still apply): ``--step 30``. The run's calibration sweep (``simulate --calibration``)
adds up to ``--max-calibration-samples`` samples; ``--no-camera-errors`` leaves the cameras'
calibration errors (``pose.camera_pose_errors``) out of the fit.

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd


def _camera_figures(r, truth) -> dict:
    """The cameras' estimated calibration errors against the twin's: the largest error of a camera's
    centre [mm] and orientation [mrad], and of their sigmas."""
    j = r.indices("cam_")
    if not len(j):
        return {}
    e, sig = (r.estimate[j] - truth[j]).reshape(-1, 6), r.sigma[j].reshape(-1, 6)
    return {"camera_position_error_max_mm": round(float(1e3 * np.abs(e[:, 3:]).max()), 2),
            "camera_position_sigma_max_mm": round(float(1e3 * sig[:, 3:].max()), 2),
            "camera_rotation_error_max_mrad": round(float(1e3 * np.abs(e[:, :3]).max()), 3),
            "camera_rotation_sigma_max_mrad": round(float(1e3 * sig[:, :3].max()), 3),
            "camera_true_position_max_mm": round(float(1e3 * np.abs(truth[j].reshape(-1, 6)[:, 3:]).max()), 2)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("folder", type=Path)
    ap.add_argument("--date", default="2026-06-22")
    ap.add_argument("--start", default=None, help="local HH:MM (with --hours); default: the whole day")
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--max-samples", type=int, default=400)
    ap.add_argument("--save", type=Path, default=None, help="write the identification here (JSON)")
    ap.add_argument("--models", default="nominal,identified", help="which open loops to run")
    ap.add_argument("--max-calibration-samples", type=int, default=200)
    ap.add_argument("--no-camera-errors", action="store_true")
    ap.add_argument("--step", type=float, default=None, help="the open loops' control period [s] (default the plant's)")
    ap.add_argument("--load", type=Path, default=None, help="skip the fit: the identification of --save")
    a = ap.parse_args()

    from cabletrack.cdpr.identify import identified_model, identify
    from cabletrack.pose.sensitivity import camera_pose_errors
    from cabletrack.plant import load_plant
    from cabletrack.sim.identification import run_models, samples_from_run, true_parameters
    from cabletrack.sim.run_folder import read_run
    from cabletrack.sim.runner import run_day
    from cabletrack.sim.twin import TwinErrors, WindSpec

    run = read_run(a.folder)
    st, arrays = run.settings, run.closed
    plant = load_plant(st["plant"])
    kin, towers, nominal_towers = run_models(st)
    kw = dict(seed=int(st["seed"]), errors=TwinErrors(**st["errors"]), wind=WindSpec(**st["wind"]),
              kinematics=kin, towers=towers, nominal_towers=nominal_towers, closed_loop=False, step_s=a.step)
    if a.start is not None:
        kw.update(start=pd.Timestamp(f"{a.date} {a.start}").tz_localize(plant.site.timezone),
                  duration_s=a.hours * 3600)
    else:
        kw.update(date=a.date)
    if a.models == "nominal":  # the nominal model's open loop alone: no fit needed
        t0 = time.perf_counter()
        d = run_day(plant, **kw).summary()
        print(json.dumps({"open_loop_nominal": {**{k: d[k] for k in ("position_error_p50_m", "position_error_p95_m",
                                                                    "position_error_max_m", "tracking_steps", "steps")},
                                                "wall_s": round(time.perf_counter() - t0, 1)}}, indent=1))
        return
    s, idx = samples_from_run(plant, arrays, st, max_samples=a.max_samples,
                              max_calibration_samples=a.max_calibration_samples)
    t0 = time.perf_counter()
    if a.load:
        from cabletrack.cdpr.identify import Identification

        d = json.loads(a.load.read_text())
        r = Identification(d["names"], d["units"], np.array(d["estimate"]), np.array(d["covariance"]),
                           np.array(d["sigma"]), np.array(d["prior_sigma"]), np.array(d["singular_values"]),
                           d["weak"], d["info"])
    else:
        errors = None if a.no_camera_errors else camera_pose_errors(plant, s.T_W_R)
        r = identify(plant, s, kinematics=kin, towers=towers, pose_errors=errors)
    t_id = time.perf_counter() - t0
    if a.save:
        a.save.write_text(json.dumps({"names": r.names, "units": r.units, "estimate": r.estimate.tolist(),
                                      "sigma": r.sigma.tolist(), "prior_sigma": r.prior_sigma.tolist(),
                                      "covariance": r.covariance.tolist(),
                                      "singular_values": r.singular_values.tolist(),
                                      "weak": r.weak, "info": r.info}, indent=1))
    truth, _ = true_parameters(plant, st, arrays["times_utc"], camera_errors=len(r.indices("cam_")) > 0)
    m = len(plant.cables)
    p = len(truth)
    est, sig = r.estimate[:p], r.sigma[:p]
    tw = r.indices("tower[")
    e = (est - truth)[:7 * m].reshape(m, 7)
    S = sig[:7 * m].reshape(m, 7)
    z = (est - truth) / sig
    seen = sig < 0.5 * r.prior_sigma[:p]
    out = {"samples": int(s.n), "calibration_samples": int(np.sum(arrays["mode"][idx] == "calib")),
           "identify_s": round(t_id, 1), "chi2_per_dof": r.info["chi2_per_dof"],
           "rms_mm": r.info["rms_mm"], "pose_errors": r.info.get("pose_errors"),
           "exit_error_norm_mm": np.round(1e3 * np.linalg.norm(e[:, :3], axis=1), 1).tolist(),
           "exit_sigma_mm": np.round(1e3 * S[:, :3], 1).tolist(),
           "exit_z_max_per_cable": np.round(np.abs(z[:7 * m].reshape(m, 7)[:, :3]).max(axis=1), 2).tolist(),
           "ea_error_percent": np.round(100 * e[:, 3], 2).tolist(),
           "ea_sigma_percent": np.round(100 * S[:, 3], 2).tolist(),
           "offset_error_mm": np.round(1e3 * e[:, 5], 2).tolist(), "offset_sigma_mm": np.round(1e3 * S[:, 5], 2).tolist(),
           "drum_error_percent": np.round(100 * e[:, 6], 3).tolist(), "drum_sigma_percent": np.round(100 * S[:, 6], 3).tolist(),
           "mass_error_percent": np.round(100 * e[:, 4], 2).tolist(),
           "tower_error_percent": np.round(100 * (r.estimate[tw] - truth[tw]), 1).tolist(),
           "tower_sigma_percent": np.round(100 * r.sigma[tw], 1).tolist(),
           **_camera_figures(r, truth),
           "max_abs_error_sigmas": float(np.abs(z).max()),
           "within_sigma_fraction": {f"{k}": float(np.mean(np.abs(z) <= k)) for k in (1, 2, 3)},
           "worst": sorted([(r.names[j], round(float(z[j]), 2)) for j in range(p)], key=lambda q: -abs(q[1]))[:6],
           "determined": int(seen.sum()), "n_weak": len(r.weak),
           "weak": [{"sv": round(w["singular_value"], 2), **w["parameters"]} for w in r.weak][:12]}
    from cabletrack.control.nominal import home_lengths

    home = home_lengths(plant, kin, towers=towers)
    model = identified_model(plant, r, kinematics=kin, towers=towers, home_lengths_m=home)
    for name, mdl in (("nominal", None), ("identified", model)):
        if name not in a.models.split(","):
            continue
        t0 = time.perf_counter()
        d = run_day(plant, controller_model=mdl, **kw).summary()
        out[f"open_loop_{name}"] = {k: d[k] for k in ("position_error_p50_m", "position_error_p95_m",
                                                      "position_error_max_m", "tracking_steps")}
        out[f"open_loop_{name}"]["wall_s"] = round(time.perf_counter() - t0, 1)
        out[f"open_loop_{name}"]["steps"] = d["steps"]
        print(json.dumps(out, indent=1), flush=True)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
