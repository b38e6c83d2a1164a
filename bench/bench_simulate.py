"""A whole day of the twin in fast mode at 5 s steps (mosaic-30m, summer solstice, closed loop).

Ours: wall time of ``run_day`` against the real time it simulates (the baseline: the aim is 1000
times faster than real time). Measured in the same run, to say where the time goes: the share of one
step spent in the pose measurement (``PoseSensor.measure``: simulate the blobs, identify, solve), the
true plant's equilibrium (``TruePlant.settle``) and the controller (``TrackingController.step``),
timed on 200 steps of the same day.
"""

from __future__ import annotations

import time

import numpy as np


def _component_times(plant, n: int = 200) -> dict:
    from cabletrack.control.controller import TrackingController
    from cabletrack.control.safety import stow_pose
    from cabletrack.optics import day_trajectory
    from cabletrack.sim.sensor import PoseSensor
    from cabletrack.sim.twin import TruePlant, TwinErrors

    _, a = day_trajectory(plant, "2026-06-21", "5s")
    T = a.T_W_R[len(a) // 3: len(a) // 3 + n]
    rng = np.random.default_rng(0)
    twin = TruePlant(plant, TwinErrors(), rng)
    sensor = PoseSensor(plant, twin.camera_T_C_W, rng)
    ctrl = TrackingController(plant, check_lengths=False)
    for k in range(40):  # slew to the trajectory first
        cmd = ctrl.step(k * 5.0, T[0], True, None, np.zeros(3))
    T_true = stow_pose(plant)
    res, _ = twin.settle(cmd.lengths_m, 20.0, np.zeros(3), cmd.T_cmd)
    t_ctrl = t_fk = t_pose = 0.0
    meas = None
    for k in range(len(T)):
        t0 = time.perf_counter()
        cmd = ctrl.step(200 + k * 5.0, T[k], True, meas, np.array([5.0, 0.0, 0.0]), res.tensions_n)
        t1 = time.perf_counter()
        res, _ = twin.settle(cmd.lengths_m, 20.0, np.array([5.0, 0.0, 0.0]), res.T_W_R)
        t2 = time.perf_counter()
        meas, _ = sensor.measure(res.T_W_R, cmd.T_cmd)
        t3 = time.perf_counter()
        t_ctrl, t_fk, t_pose = t_ctrl + t1 - t0, t_fk + t2 - t1, t_pose + t3 - t2
    return {"controller_ms_per_step": 1e3 * t_ctrl / n, "true_plant_fk_ms_per_step": 1e3 * t_fk / n,
            "pose_measurement_ms_per_step": 1e3 * t_pose / n}


def run() -> dict:
    from cabletrack.plant import load_plant
    from cabletrack.sim.runner import run_day

    plant = load_plant("mosaic-30m")
    closed = run_day(plant, "2026-06-21", step_s=5.0, mode="fast", seed=0, closed_loop=True)
    sc = closed.summary()
    out = {
        "steps": sc["steps"],
        "simulated_time_s": sc["simulated_time_s"],
        "closed_loop_wall_time_s": sc["wall_time_s"],
        "closed_loop_realtime_factor": round(sc["realtime_factor"], 1),
        "closed_loop_ms_per_step": round(1e3 * sc["wall_time_s"] / sc["steps"], 3),
        "baseline_real_time_s": sc["simulated_time_s"],
        "aim_realtime_factor": 1000,
        "position_error_p95_m": sc["position_error_p95_m"],
    }
    out.update({k: round(v, 3) for k, v in _component_times(plant).items()})
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
