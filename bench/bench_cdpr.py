"""Cable robot: IK with sag (8 elastic catenaries) and FK per pose and batched over a day's
trajectory, against the straight-cable model measured in the same run."""

from __future__ import annotations

import time

import numpy as np


def _per_call(fn, items, repeat=1):
    t0 = time.perf_counter()
    for _ in range(repeat):
        for x in items:
            fn(x)
    return (time.perf_counter() - t0) / (repeat * len(items))


def run() -> dict:
    from cabletrack.cdpr import forward_kinematics, inverse_kinematics
    from cabletrack.optics import day_trajectory
    from cabletrack.plant import load_plant

    plant = load_plant("mosaic-30m")
    _, a = day_trajectory(plant, "2026-06-21", step="5min")
    T = a.T_W_R
    n = len(T)
    out = {"poses_in_day": n, "day": "2026-06-21 at 5 min steps"}
    some = T[:: max(1, n // 20)]
    for model in ("catenary", "straight", "elastic"):
        inverse_kinematics(plant, some[:2], model=model)  # warm up
        out[f"ik_{model}_per_pose_ms"] = 1e3 * _per_call(lambda x: inverse_kinematics(plant, x, model=model), some)
        t0 = time.perf_counter()
        r = inverse_kinematics(plant, T, model=model)
        out[f"ik_{model}_batched_day_s"] = time.perf_counter() - t0
        out[f"ik_{model}_batched_per_pose_ms"] = 1e3 * out[f"ik_{model}_batched_day_s"] / n
        out[f"ik_{model}_feasible_fraction"] = float(np.mean(r.feasible))
    ik = inverse_kinematics(plant, T)
    L = ik.unstretched_lengths
    # FK as the twin uses it: 5 s steps, each starting from the previous step's pose and state
    _, a5 = day_trajectory(plant, "2026-06-21", step="5s")
    T5 = a5.T_W_R[len(a5.T_W_R) // 2:][:120]
    L5 = inverse_kinematics(plant, T5).unstretched_lengths
    for model in ("catenary", "elastic"):
        Lm = L5 if model == "catenary" else inverse_kinematics(plant, T5, model="elastic").unstretched_lengths
        f, iters = None, []
        t0 = time.perf_counter()
        for i in range(1, len(T5)):
            f, info = forward_kinematics(plant, Lm[i], T5[i - 1] if f is None else f.T_W_R, model=model,
                                         warm_start=f)
            iters.append(int(info.iterations))
        out[f"fk_{model}_5s_steps_per_pose_ms"] = 1e3 * (time.perf_counter() - t0) / (len(T5) - 1)
        out[f"fk_{model}_5s_steps_mean_iterations"] = float(np.mean(iters))
    # FK per pose from the 5 min earlier pose (cold start), and batched over the day
    for model in ("catenary", "elastic"):
        Lm = L if model == "catenary" else inverse_kinematics(plant, T, model="elastic").unstretched_lengths
        idx = np.arange(1, n, max(1, n // 40))
        t0 = time.perf_counter()
        iters = []
        for i in idx:
            f, info = forward_kinematics(plant, Lm[i], T[i - 1], model=model)
            iters.append(int(info.iterations))
        out[f"fk_{model}_5min_prior_cold_per_pose_ms"] = 1e3 * (time.perf_counter() - t0) / len(idx)
        out[f"fk_{model}_5min_prior_mean_iterations"] = float(np.mean(iters))
        t0 = time.perf_counter()
        f, info = forward_kinematics(plant, Lm[1:], T[:-1], model=model)
        out[f"fk_{model}_batched_day_s"] = time.perf_counter() - t0
        out[f"fk_{model}_batched_converged_fraction"] = float(np.mean(info.converged))
        out[f"fk_{model}_round_trip_max_error_m"] = float(np.abs(f.T_W_R[:, :3, 3] - T[1:, :3, 3]).max())
    # what sag and stretch do to the lengths over the day
    st = inverse_kinematics(plant, T, model="straight").unstretched_lengths
    out["length_catenary_minus_straight_mm_range"] = [float(1e3 * (L - st).min()), float(1e3 * (L - st).max())]
    out["baseline"] = "straight inextensible cables (model='straight') for IK, straight elastic for FK"
    return out
