"""Bundle adjustment timing: cabletrack's Schur-complement LM against scipy's least_squares
(finite differences over ``jac_sparsity``, the analytic sparse Jacobian, and a plain dense
solve), in the same run.

1. The real LED-wand set (../shared/data/led-wand-4cam): the final bundle adjustment of the
   self-calibration (poses, points, f, cx, cy, k1, k2 per camera) from the same initialisation.
2. A simulated mosaic-30m set: 8 cameras, 5000 frames of the receiver's 16 LEDs (a day's
   trajectory, each aim pose repeated with fresh spin and position), 0.2 px noise; the bundle
   adjustment from the truth perturbed (1 cm, 1 mrad cameras; 1 cm points), as points (3 unknowns
   per LED and frame) and as rigid bodies (6 per frame, the layout known).
The dense baseline cannot hold the big problems (a dense Jacobian of 10^5 x 10^5): it runs on a
subset, which is said in the output, with cabletrack's solver timed on the same subset.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "led-wand-4cam"


def _restrict(prob, n_points: int):
    """The same problem on its first n_points points (the first frames)."""
    from cabletrack.calibration.bundle import BundleProblem

    k = prob.point < n_points
    return BundleProblem(prob.cam[k], prob.point[k], prob.uv[k], prob.sigma_px[k], prob.rvec, prob.tvec,
                         prob.X[:n_points], prob.q, prob.aspect, prob.free_intrinsics, prob.fixed_cameras,
                         prob.scale_camera)


def _wand_problem(n_frames: int | None = None):
    from cabletrack.calibration.bundle import BundleProblem
    from cabletrack.calibration.initialise import initialise_network
    from cabletrack.calibration.observations import read_mcsc

    o = read_mcsc(SHARED)
    if n_frames is not None:
        o = o.subset(o.point_frame[o.point] < n_frames)
    init = initialise_network(o, threshold_px=10.0)
    m = init.inlier & np.isfinite(init.X[o.point, 0])
    used, pidx = np.unique(o.point[m], return_inverse=True)
    sc = init.placed[1]
    return BundleProblem(o.cam[m], pidx.ravel(), o.uv[m], np.ones(int(m.sum())), init.rvec, init.tvec, init.X[used],
                         init.q, init.aspect, ("f", "cx", "cy", "k1", "k2"), (init.placed[0],),
                         (sc, int(np.argmax(np.abs(init.tvec[sc])))))


def _timed(prob, **kw):
    from cabletrack.calibration.bundle import bundle_adjust

    t0 = time.perf_counter()
    r, info = bundle_adjust(prob, covariance=False, **kw)
    dt = time.perf_counter() - t0
    e = r.error_px
    return {"time_s": round(dt, 3), "iterations": info.iterations, "mean_px": round(float(e.mean()), 5),
            "cost": float(info.chi2) / 2, "message": info.stop}


def _mosaic_problems(n_frames: int, seed: int = 0):
    from cabletrack.calibration.bundle import BundleProblem, intrinsics_from_K
    from cabletrack.calibration.synthetic import simulate_receiver_observations
    from cabletrack.geometry.transforms import R_from_rvec, rvec_from_R, rvec_tvec_from_T
    from cabletrack.plant import load_plant

    plant = load_plant("mosaic-30m")
    reps = int(np.ceil(n_frames / 144))
    sim = simulate_receiver_observations(plant, step="5min", frames_per_pose=reps, seed=seed, outlier_fraction=0.0)
    o = sim.obs
    keep = (o.point_frame[o.point] < n_frames)
    o = o.subset(keep).merge_repeated()
    Xtrue = sim.X_W[np.unique(sim.obs.point[keep])]
    rng = np.random.default_rng(seed)
    rv, tv = rvec_tvec_from_T(sim.T_C_W)
    rv0 = rvec_from_R(R_from_rvec(rng.normal(scale=1e-3, size=rv.shape)) @ R_from_rvec(rv))
    tv0 = tv + rng.normal(scale=0.01, size=tv.shape)
    rv0[0], tv0[0] = rv[0], tv[0]
    ax = int(np.argmax(np.abs(tv[1])))
    tv0[1, ax] = tv[1, ax]
    qs, asp = zip(*[intrinsics_from_K(sim.intrinsics[n].K, sim.intrinsics[n].dist) for n in o.camera_names])
    q, asp = np.array(qs), np.array(asp)
    nv = o.views_per_point()
    k = nv[o.point] >= 2
    used, pidx = np.unique(o.point[k], return_inverse=True)
    pts = BundleProblem(o.cam[k], pidx.ravel(), o.uv[k], o.sigma_px[k], rv0, tv0,
                        Xtrue[used] + rng.normal(scale=0.01, size=(len(used), 3)), q, asp, (), (0,), (1, ax))
    # rigid bodies: one per frame (the receiver), the targets as points
    led = o.point_frame >= 0
    frames = np.unique(o.point_frame[led])
    fmap = -np.ones(int(frames.max()) + 1, int)
    fmap[frames] = np.arange(len(frames))
    st = np.flatnonzero(~led)
    smap = -np.ones(o.n_points, int)
    smap[st] = len(frames) + np.arange(len(st))
    s_of = np.where(led[o.point], fmap[np.maximum(o.point_frame[o.point], 0)], smap[o.point])
    T_W_R = _frame_poses(sim, plant, frames)
    tb = np.concatenate([T_W_R[:, :3, 3] + rng.normal(scale=0.01, size=(len(frames), 3)), Xtrue[st]])
    rb = np.zeros((len(tb), 3))
    rb[:len(frames)] = rvec_from_R(R_from_rvec(rng.normal(scale=1e-3, size=(len(frames), 3))) @ T_W_R[:, :3, :3])
    lay = plant.led_positions_m
    num = o.point_id.astype(int)  # the simulation's ids are integers: LED rows, targets from 1000
    local = np.where(led[o.point][:, None], lay[np.clip(num[o.point], 0, len(lay) - 1)], 0.0)
    body = np.zeros(len(tb), bool)
    body[:len(frames)] = True
    bod = BundleProblem(o.cam, s_of, o.uv, o.sigma_px, rv0, tv0, tb, q, asp, (), (0,), None, body=body, body_rvec=rb,
                        local=local)
    return pts, bod, {"frames": int(len(frames)), "observations": int(o.n_obs), "points": int(len(used))}


def _frame_poses(sim, plant, frames):
    """True T_W_R per frame, recovered from the simulated LED positions (Umeyama on the layout)."""
    from cabletrack.calibration.datum import umeyama

    o = sim.obs
    L = plant.led_positions_m
    out = np.zeros((len(frames), 4, 4))
    num = o.point_id.astype(int)  # the simulation's ids are integers
    for j, f in enumerate(frames):
        p = np.flatnonzero((o.point_frame == f) & (num < len(L)))
        _, R, t = umeyama(L[num[p]], sim.X_W[p], with_scale=False)
        out[j, :3, :3], out[j, :3, 3], out[j, 3, 3] = R, t, 1.0
    return out


def run() -> dict:
    out: dict = {}
    if SHARED.is_dir():
        prob = _wand_problem()
        out["led_wand_4cam"] = {
            "n_obs": int(len(prob.cam)), "n_points": int(len(prob.X)),
            "schur_lm": _timed(prob, loss="huber", f_scale=1.5, max_iter=300),
            "scipy_jac_sparsity_fd": _timed(prob, loss="huber", f_scale=1.5, solver="scipy-sparse-fd", max_iter=300),
            "scipy_analytic_sparse": _timed(prob, loss="huber", f_scale=1.5, solver="scipy", max_iter=300),
        }
        small = _restrict(prob, 40)
        out["led_wand_4cam_subset_for_dense"] = {
            "note": "first 40 frames only: the dense finite-difference baseline is too slow on the whole set",
            "n_obs": int(len(small.cam)), "n_points": int(len(small.X)),
            "schur_lm": _timed(small, loss="huber", f_scale=1.5, max_iter=300),
            "scipy_dense": _timed(small, loss="huber", f_scale=1.5, solver="scipy-dense", max_iter=20),
        }
    else:
        out["led_wand_4cam"] = {"skipped": f"{SHARED} is absent"}
    pts, bod, size = _mosaic_problems(5000)
    out["mosaic_8cam_5000_frames"] = {
        **size,
        "schur_lm_points": _timed(pts, loss="huber", f_scale=3.0, max_iter=30),
        "schur_lm_rigid_bodies": _timed(bod, loss="huber", f_scale=3.0, max_iter=30),
        "scipy_analytic_sparse_points": _timed(pts, loss="huber", f_scale=3.0, solver="scipy", max_iter=10),
        "note": "scipy stopped after 10 function evaluations (a time budget); compare its cost with the Schur LM's",
    }
    pts_s, _, size_s = _mosaic_problems(10, seed=1)
    out["mosaic_8cam_subset_for_dense"] = {
        **size_s, "note": "10 frames only: the dense baseline holds a (2 n_obs x n_params) dense Jacobian",
        "schur_lm_points": _timed(pts_s, loss="huber", f_scale=3.0, max_iter=30),
        "scipy_jac_sparsity_fd_points": _timed(pts_s, loss="huber", f_scale=3.0, solver="scipy-sparse-fd", max_iter=100),
        "scipy_dense_points": _timed(pts_s, loss="huber", f_scale=3.0, solver="scipy-dense", max_iter=15),
    }
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
