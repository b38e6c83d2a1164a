"""Pose per frame on mosaic-30m (8 cameras, the preset's 32 LEDs): tracking and cold start, against PoseLib.

Frames: receiver poses of the year's trajectory, 0.2 px centroid noise, 1 spurious blob per camera
on average. Ours: ``estimate_pose`` with a prior (the truth moved by 5 cm and 10 mrad per axis:
identification + solve) and without (cold start), and ``solve_pose`` with the identities known.
Baseline, same frames: PoseLib's generalised absolute pose (``estimate_generalized_absolute_pose``:
LO-RANSAC over gP3P minimal samples + refinement) and its refinement alone
(``refine_generalized_absolute_pose`` from the same prior), both given the true identities (PoseLib
does not identify LEDs) and with the spurious blobs removed. The receiver frame plays PoseLib's
"world" and the plant frame W its "rig", so its pose is T_W_R.
"""

from __future__ import annotations

import time

import numpy as np


def _frames(n: int, seed: int = 0):
    from cabletrack.camera import cameras_from_plant
    from cabletrack.optics import year_trajectory
    from cabletrack.plant import load_plant
    from cabletrack.geometry import exp_so3
    from cabletrack.pose import LedLayout
    from cabletrack.sim.observations import simulate_observations

    plant = load_plant("mosaic-30m")
    cams = cameras_from_plant(plant)
    layout = LedLayout.from_plant(plant)
    _, a = year_trajectory(plant, step="1h")
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(a.T_W_R), n, replace=False)
    frames = []
    for i in idx:
        T = a.T_W_R[i]
        obs = simulate_observations(cams, layout, T, rng, noise_px=0.2, spurious=1.0)
        prior = T.copy()
        prior[:3, :3] = exp_so3(rng.normal(0, 0.01, 3)) @ T[:3, :3]
        prior[:3, 3] += rng.normal(0, 0.05, 3)
        frames.append((T, prior, obs))
    return plant, cams, layout, frames


def _pl_pose(poselib, R, t):
    """A poselib.CameraPose (quaternion w, x, y, z) from a rotation matrix and translation."""
    from scipy.spatial.transform import Rotation

    p = poselib.CameraPose()
    p.q = np.roll(Rotation.from_matrix(R).as_quat(), 1)
    p.t = np.asarray(t, float)
    return p


def _time(fn, frames, repeat: int = 1):
    """Results, and (wall, CPU) seconds per call for each frame: the CPU time of this process is
    the fairer number on a shared machine."""
    out, ts, cs = [], [], []
    for f in frames:
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(repeat):
            r = fn(f)
        ts.append((time.perf_counter() - t0) / repeat)
        cs.append((time.process_time() - c0) / repeat)
        out.append(r)
    return out, (np.array(ts), np.array(cs))


def _ms(tc) -> dict:
    ts, cs = tc
    return {"median_ms": round(1e3 * float(np.median(ts)), 3), "p95_ms": round(1e3 * float(np.percentile(ts, 95)), 3),
            "cpu_mean_ms": round(1e3 * float(np.mean(cs)), 3)}


def run() -> dict:
    from cabletrack.pose import estimate_pose, pose_error, solve_pose, symmetry_rotations
    from cabletrack.sim.observations import identified_observations

    plant, cams, layout, frames = _frames(40)
    out = {"frames": len(frames), "cameras": len(cams), "leds": len(layout.positions_m),
           "noise_px": 0.2, "spurious_per_camera": 1.0}

    def ours_track(f):
        return estimate_pose(cams, None, f[2], f[1], layout=layout, sigma_px=0.2, cold_start_on_failure=False)[0]

    def ours_cold(f):
        return estimate_pose(cams, None, f[2], None, layout=layout, sigma_px=0.2)[0]

    ids = [identified_observations(cams, f[2]) for f in frames]

    def ours_known(k):
        ci, li, uv = ids[k]
        return solve_pose(cams, layout.positions_m, ci, li, uv, 0.2, frames[k][1])[0]

    for f in frames[:3]:  # warm-up (caches, imports)
        ours_track(f)
    res_t, t_t = _time(ours_track, frames, repeat=3)
    res_k, t_k = _time(ours_known, range(len(frames)), repeat=3)
    res_c, t_c = _time(ours_cold, frames)
    rots = symmetry_rotations(layout)

    def err(res_list, spin_free=False):
        pe, ae, re_, ok = [], [], [], 0
        for r, f in zip(res_list, frames):
            if not r.valid:
                continue
            ok += 1
            e = pose_error(r.T_W_R, f[0])
            pe.append(e["position_m"])
            ae.append(e["axis_rad"])
            re_.append(e["rotation_rad"])
        return {"valid": ok, "position_p95_mm": round(1e3 * float(np.percentile(pe, 95)), 3) if pe else None,
                "axis_p95_mrad": round(1e3 * float(np.percentile(ae, 95)), 3) if ae else None,
                "rotation_p95_mrad": round(1e3 * float(np.percentile(re_, 95)), 3) if re_ else None}

    out["ours_tracking"] = {**_ms(t_t), **err(res_t)}
    out["ours_solve_known_ids"] = {**_ms(t_k), **err(res_k)}
    out["ours_cold_start"] = {**_ms(t_c), **err(res_c), "symmetry_order": int(len(rots)),
                              "note": ("full rotation compared (no layout symmetry)" if len(rots) == 1 else
                                       f"spin known modulo {360 // sum(abs(S[2, 2] - 1) < 1e-6 for S in rots)} deg "
                                       "(layout symmetry): compare position and axis")}

    try:
        import poselib
    except ImportError:  # pragma: no cover - poselib is a dependency
        out["poselib"] = "not installed"
        return out
    pl_cams, pl_ext = [], []
    for c in cams:
        K, d = c.K, np.zeros(8)
        d[: c.dist.size] = c.dist
        pl_cams.append(poselib.Camera("FULL_OPENCV", [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *d], c.width, c.height))
        R, t = c.T_C_W[:3, :3], c.T_C_W[:3, 3]
        pl_ext.append(_pl_pose(poselib, R, t))

    def pl_inputs(k):
        ci, li, uv = ids[k]
        p2, p3, ce, cc = [], [], [], []
        for c in range(len(cams)):
            m = ci == c
            p2.append(uv[m])
            p3.append(layout.positions_m[li[m]])
            ce.append(pl_ext[c])
            cc.append(pl_cams[c])
        return p2, p3, ce, cc

    inputs = [pl_inputs(k) for k in range(len(frames))]
    ransac = {"max_reproj_error": 2.0, "max_iterations": 1000, "success_prob": 0.9999}

    def to_T(pose):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = pose.R, pose.t
        return T

    class _R:  # a result with the two fields err() needs
        def __init__(self, T):
            self.T_W_R, self.valid = T, True

    def pl_estimate(k):
        p2, p3, ce, cc = inputs[k]
        pose, info = poselib.estimate_generalized_absolute_pose(p2, p3, ce, cc, ransac, {})
        return _R(to_T(pose))

    def pl_refine(k):
        p2, p3, ce, cc = inputs[k]
        T0 = frames[k][1]
        pose, info = poselib.refine_generalized_absolute_pose(p2, p3, _pl_pose(poselib, T0[:3, :3], T0[:3, 3]), ce, cc, {})
        return _R(to_T(pose))

    res_pe, t_pe = _time(pl_estimate, range(len(frames)), repeat=3)
    res_pr, t_pr = _time(pl_refine, range(len(frames)), repeat=3)
    out["poselib_estimate_refine_known_ids"] = {**_ms(t_pe), **err(res_pe), "version": getattr(poselib, "__version__", "?")}
    out["poselib_refine_only_known_ids"] = {**_ms(t_pr), **err(res_pr)}
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
