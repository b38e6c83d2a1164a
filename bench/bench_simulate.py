"""A whole day of the twin in fast mode at 5 s steps (mosaic-30m, summer solstice, closed loop).

Ours: wall time of ``run_day`` with the default cable model (``kinematics="catenary"``: cdpr's
elastic catenary with pulleys for the controller's nominal model and the true plant, per-cable EA and
linear mass) against the real time it simulates (the aim is 1000 times faster than real time).
Baseline, measured in the same run: the same day with straight elastic cables (``"straight"``:
cdpr's straight elastic cables with the pulleys, no sag, the previous default). To say where the time goes, the share of one step spent in the pose
measurement (``PoseSensor.measure``: simulate the blobs, identify, solve), the true plant's
equilibrium (``TruePlant.settle``) and the controller (``TrackingController.step``), timed on 200
steps of the same day for both models.

A full day takes about 2 min with the catenary and 2 to 3 min with the straight cables on the 2-core
machine (the catenary's kinematics are compiled, the straight mode's are numpy): this bench is
longer than the others because the whole day is the figure asked for. The machine is shared, so
read a figure with the load average of its run and against the straight baseline of the same run.
"""

from __future__ import annotations

import time

import numpy as np


def _component_times(plant, kinematics: str, n: int = 200) -> dict:
    from cabletrack.control.controller import TrackingController
    from cabletrack.control.nominal import nominal_model
    from cabletrack.optics import day_trajectory
    from cabletrack.sim.sensor import PoseSensor
    from cabletrack.sim.twin import TruePlant, TwinErrors

    _, a = day_trajectory(plant, "2026-06-21", "5s")
    T = a.T_W_R[len(a) // 3: len(a) // 3 + n]
    rng = np.random.default_rng(0)
    twin = TruePlant(plant, TwinErrors(), rng, kinematics=kinematics)
    sensor = PoseSensor(plant, twin.camera_T_C_W, rng)
    ctrl = TrackingController(plant, check_lengths=False, model=nominal_model(plant, kinematics))
    for k in range(40):  # slew to the trajectory first
        cmd = ctrl.step(k * 5.0, T[0], True, None, np.zeros(3))
    res, _, _ = twin.settle(cmd.lengths_m, 20.0, np.zeros(3), cmd.T_cmd)
    t_ctrl = t_fk = t_pose = 0.0
    meas = None
    for k in range(len(T)):
        t0 = time.perf_counter()
        cmd = ctrl.step(200 + k * 5.0, T[k], True, meas, np.array([5.0, 0.0, 0.0]), res.tensions)
        t1 = time.perf_counter()
        res, _, _ = twin.settle(cmd.lengths_m, 20.0, np.array([5.0, 0.0, 0.0]), res.T_W_R)
        t2 = time.perf_counter()
        meas, _ = sensor.measure(res.T_W_R, cmd.T_cmd)
        t3 = time.perf_counter()
        t_ctrl, t_fk, t_pose = t_ctrl + t1 - t0, t_fk + t2 - t1, t_pose + t3 - t2
    return {f"{kinematics}_controller_ms_per_step": 1e3 * t_ctrl / n,
            f"{kinematics}_true_plant_settle_ms_per_step": 1e3 * t_fk / n,
            f"{kinematics}_pose_measurement_ms_per_step": 1e3 * t_pose / n}


def run() -> dict:
    from cabletrack.plant import load_plant
    from cabletrack.sim.runner import run_day

    plant = load_plant("mosaic-30m")
    out = {}
    for kin in ("catenary", "straight"):
        sc = run_day(plant, "2026-06-21", step_s=5.0, mode="fast", seed=0, closed_loop=True,
                     kinematics=kin).summary()
        out.update({
            f"{kin}_steps": sc["steps"],
            f"{kin}_wall_time_s": sc["wall_time_s"],
            f"{kin}_realtime_factor": round(sc["realtime_factor"], 1),
            f"{kin}_ms_per_step": round(1e3 * sc["wall_time_s"] / sc["steps"], 3),
            f"{kin}_position_error_p95_m": sc["position_error_p95_m"],
        })
    out["simulated_time_s"] = sc["simulated_time_s"]
    out["real_time_s"] = sc["simulated_time_s"]
    out["aim_realtime_factor"] = 1000
    out["catenary_over_straight_time"] = round(out["catenary_wall_time_s"] / out["straight_wall_time_s"], 2)
    for kin in ("catenary", "straight"):
        out.update({k: round(v, 3) for k, v in _component_times(plant, kin).items()})
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
