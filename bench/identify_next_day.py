"""Self-calibration on the twin, then the next day's open loop with the identified model and the nominal one.

1. identify (``cdpr.identify``) from a ``simulate --out DIR`` folder of one day (its measured poses,
   commanded lengths and load cells), against the twin's true values (the same seed);
2. the open loop of a window of the next day on the same twin (seed), once with the controller's
   nominal model and once with ``identified_model``: the position error p50/p95/max while tracking.

Usage (about 3 min of identification on 400 samples, then two open loops of the window):

    PYTHONPATH=src python bench/identify_next_day.py DIR --date 2026-06-22 --start 10:00 --hours 2

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("folder", type=Path)
    ap.add_argument("--date", default="2026-06-22")
    ap.add_argument("--start", default=None, help="local HH:MM (with --hours); default: the whole day")
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--max-samples", type=int, default=400)
    ap.add_argument("--save", type=Path, default=None, help="write the identification here (JSON)")
    ap.add_argument("--models", default="nominal,identified", help="which open loops to run")
    a = ap.parse_args()

    from cabletrack.cdpr.identify import identified_model, identify
    from cabletrack.plant import load_plant
    from cabletrack.sim.identification import run_models, samples_from_run, true_parameters
    from cabletrack.sim.run_folder import read_run
    from cabletrack.sim.runner import run_day
    from cabletrack.sim.twin import TwinErrors, WindSpec

    run = read_run(a.folder)
    st, arrays = run.settings, run.closed
    plant = load_plant(st["plant"])
    s, idx = samples_from_run(plant, arrays, st, max_samples=a.max_samples)
    kin, towers, nominal_towers = run_models(st)
    t0 = time.perf_counter()
    r = identify(plant, s, kinematics=kin, towers=towers)
    t_id = time.perf_counter() - t0
    if a.save:
        a.save.write_text(json.dumps({"names": r.names, "estimate": r.estimate.tolist(), "sigma": r.sigma.tolist(),
                                      "weak": r.weak, "info": r.info}, indent=1))
    truth, _ = true_parameters(plant, st, arrays["times_utc"])
    m = len(plant.cables)
    e = (r.estimate - truth)[:7 * m].reshape(m, 7)
    z = (r.estimate - truth) / r.sigma
    out = {"samples": int(s.n), "identify_s": round(t_id, 1), "chi2_per_dof": r.info["chi2_per_dof"],
           "rms_mm": r.info["rms_mm"],
           "exit_error_norm_mm": np.round(1e3 * np.linalg.norm(e[:, :3], axis=1), 1).tolist(),
           "exit_sigma_mm": np.round(1e3 * r.sigma[:7 * m].reshape(m, 7)[:, :3], 1).tolist(),
           "ea_error_percent": np.round(100 * e[:, 3], 2).tolist(),
           "ea_sigma_percent": np.round(100 * r.sigma[:7 * m].reshape(m, 7)[:, 3], 2).tolist(),
           "tower_error_percent": np.round(100 * (r.estimate - truth)[7 * m:], 1).tolist(),
           "tower_sigma_percent": np.round(100 * r.sigma[7 * m:], 1).tolist(),
           "max_abs_error_sigmas": float(np.abs(z).max()), "n_weak": len(r.weak)}
    from cabletrack.control.nominal import nominal_model
    from cabletrack.control.safety import stow_pose

    home = nominal_model(plant, kin, towers=towers).ik(stow_pose(plant), np.zeros(3)).unstretched_lengths
    model = identified_model(plant, r, kinematics=kin, towers=towers, home_lengths_m=home)
    kw = dict(seed=int(st["seed"]), errors=TwinErrors(**st["errors"]), wind=WindSpec(**st["wind"]),
              kinematics=kin, towers=towers, nominal_towers=nominal_towers, closed_loop=False)
    if a.start is not None:
        kw.update(start=pd.Timestamp(f"{a.date} {a.start}").tz_localize(plant.site.timezone),
                  duration_s=a.hours * 3600)
    else:
        kw.update(date=a.date)
    for name, mdl in (("nominal", None), ("identified", model)):
        if name not in a.models.split(","):
            continue
        t0 = time.perf_counter()
        d = run_day(plant, controller_model=mdl, **kw).summary()
        out[f"open_loop_{name}"] = {k: d[k] for k in ("position_error_p50_m", "position_error_p95_m",
                                                      "position_error_max_m", "tracking_steps")}
        out[f"open_loop_{name}"]["wall_s"] = round(time.perf_counter() - t0, 1)
        print(json.dumps(out, indent=1), flush=True)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
