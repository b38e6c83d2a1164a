"""Pose per frame on mosaic-30m (8 cameras, the preset's 32 LEDs): tracking and cold start, against PoseLib;
and the cold start on an independent irregular 12-LED layout seen by 6 cameras (``irregular_layout``).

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


IRREGULAR_CAMERAS = ("e-low", "e-high", "n-low", "w-low", "w-high", "s-high")


def irregular_layout(layout, seed: int = 17):
    """An independent irregular layout of 12 LEDs on the preset's receiver (seeded): 6 near each end
    at random angles, heights z = +-2.2 m moved by up to 0.3 m, radius 0.55 m, pointing outward,
    60 degree half angle; the receiver's body occludes. No symmetry and no regular proxy (the
    heights differ), so the cold start's hypotheses come from all its LED triples."""
    from cabletrack.pose import LedLayout

    rng = np.random.default_rng(seed)
    th = rng.uniform(0, 2 * np.pi, 12)
    z = np.concatenate([np.full(6, 2.2), np.full(6, -2.2)]) + rng.uniform(-0.3, 0.3, 12)
    P = np.stack([0.55 * np.cos(th), 0.55 * np.sin(th), z], axis=1)
    D = np.stack([np.cos(th), np.sin(th), np.zeros(12)], axis=1)
    return LedLayout(P, D, np.full(12, np.radians(60.0)), [f"x{i}" for i in range(12)], layout.body_radius_m,
                     layout.body_half_length_m)


def _irregular_frames(cams, layout, n: int, seed: int = 1):
    """The 12-LED layout seen by 6 of the 8 cameras, 0.2 px, 1 spurious blob per camera on average."""
    from cabletrack.optics import year_trajectory
    from cabletrack.plant import load_plant
    from cabletrack.sim.observations import simulate_observations

    lay = irregular_layout(layout)
    sub = [c for c in cams if c.name in IRREGULAR_CAMERAS]
    _, a = year_trajectory(load_plant("mosaic-30m"), step="1h")
    rng = np.random.default_rng(seed)
    frames = []
    for i in rng.choice(len(a.T_W_R), n, replace=False):
        obs = simulate_observations(sub, lay, a.T_W_R[i], rng, noise_px=0.2, spurious=1.0)
        if sum(int((t >= 0).sum()) for t in obs.truth_led.values()) >= 4:
            frames.append((a.T_W_R[i], None, obs))
    return sub, lay, frames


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
            "cpu_mean_ms": round(1e3 * float(np.mean(cs)), 3), "cpu_median_ms": round(1e3 * float(np.median(cs)), 3),
            "cpu_p95_ms": round(1e3 * float(np.percentile(cs, 95)), 3)}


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
    ours_cold(frames[0])  # warm-up (the compiled kernels load from their cache)
    res_c, t_c = _time(ours_cold, frames)
    rots = symmetry_rotations(layout)
    sub, lay12, frames12 = _irregular_frames(cams, layout, 20)

    def ours_cold12(f):
        return estimate_pose(sub, None, f[2], None, layout=lay12, sigma_px=0.2)[0]

    ours_cold12(frames12[0])
    res_12, t_12 = _time(ours_cold12, frames12)

    def err(res_list, spin_free=False, frames=frames):
        pe, ae, re_, ok, wrong = [], [], [], 0, 0
        for r, f in zip(res_list, frames):
            if not r.valid:
                continue
            ok += 1
            e = pose_error(r.T_W_R, f[0])
            wrong += not (e["position_m"] < 0.01 and e["rotation_rad"] < 0.005)
            pe.append(e["position_m"])
            ae.append(e["axis_rad"])
            re_.append(e["rotation_rad"])
        return {"valid": ok, "wrong_valid": wrong, "position_p95_mm": round(1e3 * float(np.percentile(pe, 95)), 3) if pe else None,
                "axis_p95_mrad": round(1e3 * float(np.percentile(ae, 95)), 3) if ae else None,
                "rotation_p95_mrad": round(1e3 * float(np.percentile(re_, 95)), 3) if re_ else None}

    out["ours_tracking"] = {**_ms(t_t), **err(res_t)}
    out["ours_solve_known_ids"] = {**_ms(t_k), **err(res_k)}
    out["ours_cold_start"] = {**_ms(t_c), **err(res_c), "symmetry_order": int(len(rots)),
                              "note": ("full rotation compared (no layout symmetry)" if len(rots) == 1 else
                                       f"spin known modulo {360 // sum(abs(S[2, 2] - 1) < 1e-6 for S in rots)} deg "
                                       "(layout symmetry): compare position and axis")}

    out["ours_cold_start_irregular12"] = {**_ms(t_12), **err(res_12, frames=frames12), "frames": len(frames12),
                                          "cameras": len(sub), "leds": 12,
                                          "note": "12 LEDs at random angles and heights (seed 17), 6 cameras, "
                                                  "1 spurious blob per camera; wrong_valid: a valid pose off "
                                                  "by more than 10 mm or 5 mrad"}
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
    pr, pe = out["poselib_refine_only_known_ids"]["cpu_mean_ms"], out["poselib_estimate_refine_known_ids"]["cpu_mean_ms"]
    row = lambda k: {key: out[k][key] for key in ("cpu_mean_ms", "cpu_median_ms", "cpu_p95_ms", "median_ms", "p95_ms")}
    # the table (issue 17), CPU ms per frame, each with its baseline from this run
    out["table"] = [
        {"figure": "pose, tracking (identify + solve), 8 cam x 32 LEDs", **row("ours_tracking"),
         "baseline": "PoseLib refine, known ids", "baseline_cpu_mean_ms": pr, "goal": "<= 2x baseline",
         "ratio": round(out["ours_tracking"]["cpu_mean_ms"] / pr, 2)},
        {"figure": "pose, solve with known ids", **row("ours_solve_known_ids"),
         "baseline": "PoseLib refine, known ids", "baseline_cpu_mean_ms": pr, "goal": "<= baseline",
         "ratio": round(out["ours_solve_known_ids"]["cpu_mean_ms"] / pr, 2)},
        {"figure": "cold start (no prior) on mosaic-30m", **row("ours_cold_start"),
         "baseline": "PoseLib RANSAC (gP3P LO-RANSAC + refine), known ids", "baseline_cpu_mean_ms": pe,
         "goal": "<= 20 ms"},
        {"figure": "cold start, independent irregular 12-LED layout, 6 cameras, spurious blobs",
         **row("ours_cold_start_irregular12"), "wrong_valid": out["ours_cold_start_irregular12"]["wrong_valid"],
         "valid": f'{out["ours_cold_start_irregular12"]["valid"]} of {len(frames12)}',
         "goal": "<= 50 ms, never a wrong valid pose"},
    ]
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
