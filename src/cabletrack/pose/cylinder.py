"""The pose of a glowing cylinder from every camera at once: its axis (4 DOF line) and the position
along it (1 DOF), with their covariance, and no correspondence between cameras.

Each camera's centre-line rays (``cabletrack.vision.tube``) lie in the plane Pi_k through the camera
centre C_k and the axis, so each ray d gives one residual, its sine out of the model's plane::

    m_k = unit((c - C_k) x a),    r = m_k . d / sigma            (a line constraint, [1] ch. 8)

where c is the tube's centre and a its unit axis. Two cameras whose planes are not the same fix the
line; more over-determine it. The ends (where seen) fix c along the line: an end ray grazes the
extreme corner of the tube's section by Pi_k, ``Q = c +- (L/2) a +- (D/2) w_k`` (w_k the unit
normal to a in Pi_k, away from the camera): the far corner when the camera sees that end's cap,
the near one otherwise (whichever lies further along a as seen from C_k); its residual is the
angle between the end ray and the ray to Q about m_k, over its sigma. Which end of the axis an end
ray belongs to comes from its own camera's centre line (the first end of its slices lies toward -a
if the slices run along +a), so no end is matched across cameras either.

Unknowns: a (2, on the sphere, a tangent update), c (3); the spin about the axis is not a
parameter (a cylinder has none). Without any end the position along the line is unobservable:
the solve has 4 unknowns, c is the line's point closest to the cameras' centroid and the result
says so. Gauss-Newton on central-difference Jacobians (5 unknowns, a few dozen residuals); while the
worst residual is beyond ``gate`` sigmas (an end cut by an occluder that the detector took for the
end, a slice shifted by one) it is dropped and the solve repeated. Covariance: (J^T J)^-1 of the
whitened residuals at the solution, over
(axis tangent b1, b2 [rad], centre x, y, z [m]); it covers the measurement noise as the detector
reported it and, with ``camera_cov``, the cameras' pose uncertainty (first-order propagation:
cov += G Sigma_cam G^T, G = (J^T J)^-1 J^T dr/dcam). ``info['cov_measurements']`` keeps the first part.

References
----------
[1] R. Hartley and A. Zisserman, "Multiple View Geometry in Computer Vision", 2nd ed., Cambridge
    University Press, 2004 (planes back-projected from image lines; their intersection is the line).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["CylinderPose", "solve_cylinder", "tangent_basis"]


def tangent_basis(a) -> np.ndarray:
    """(2, 3) an orthonormal basis of the plane normal to the unit vector a (3,)."""
    a = np.asarray(a, float)
    b1 = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
    b1 /= np.linalg.norm(b1)
    return np.stack([b1, np.cross(a, b1)])


@dataclass
class CylinderPose:
    """Result of :func:`solve_cylinder`.

    valid : a line was found; reason : why not ('' when valid). centre_m (3,) [m] and axis (3,)
    unit in W (the axis' sign: toward the end that the first camera's slices end at);
    cov (5, 5): over (axis tangent ``basis`` b1, b2 [rad], centre x, y, z [m]); basis (2, 3);
    along_observable : whether an end was used (else the centre's component along the axis is
    arbitrary: the point of the line nearest the cameras' centroid, with no variance in ``cov``);
    cameras_used : names; ends_used : end rays kept; rejected :
    what the gate dropped (camera, kind, index, normalised residual); info : iterations, cost.
    """

    valid: bool
    reason: str = ""
    centre_m: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    axis: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    cov: np.ndarray = field(default_factory=lambda: np.full((5, 5), np.nan))
    basis: np.ndarray = field(default_factory=lambda: np.full((2, 3), np.nan))
    along_observable: bool = False
    cameras_used: list = field(default_factory=list)
    ends_used: int = 0
    rejected: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def axis_sigma_rad(self) -> float:
        """The axis' angular standard deviation, sqrt of the trace of its 2 x 2 block [rad]."""
        return float(np.sqrt(np.trace(self.cov[:2, :2])))

    @property
    def centre_sigma_m(self) -> np.ndarray:
        """(3,) standard deviations of the centre [m]."""
        return np.sqrt(np.diag(self.cov)[2:])

    def errors(self, centre_true, axis_true) -> dict:
        """Errors against a truth: axis angle [rad] (sign-free), centre distance [m], and the
        sigma-normalised squared error (NEES, chi2 with 5 degrees of freedom, or 4 without ends)."""
        at = np.asarray(axis_true, float) / np.linalg.norm(axis_true)
        a = self.axis if self.axis @ at >= 0 else -self.axis
        da = self.basis @ (at - a)  # small-angle tangent components [rad]
        dc = np.asarray(centre_true, float) - self.centre_m
        e = np.concatenate([da, dc])
        if self.along_observable:
            nees = float(e @ np.linalg.solve(self.cov, e))
        else:
            P = np.eye(3) - np.outer(a, a)
            e = np.concatenate([da, P @ dc])
            nees = float(e @ np.linalg.pinv(self._cov_perp()) @ e)
        return {"axis_rad": float(np.arctan2(np.linalg.norm(np.cross(a, at)), a @ at)),
                "centre_m": float(np.linalg.norm(dc)), "centre_perp_m": float(np.linalg.norm(dc - (dc @ a) * a)),
                "nees": nees}

    def _cov_perp(self):
        c = self.cov.copy()
        c[~np.isfinite(c)] = 0.0
        P = np.eye(5)
        P[2:, 2:] = np.eye(3) - np.outer(self.axis, self.axis)
        return P @ c @ P.T


def _world(cam, rays_C):
    return np.asarray(rays_C, float) @ cam.T_C_W[:3, :3]


def solve_cylinder(cameras, tubes, *, length_m: float, diameter_m: float, gate: float = 4.0,
                   min_plane_angle_deg: float = 2.0, iterations: int = 15, max_drops: int = 20,
                   camera_cov: dict | None = None) -> CylinderPose:
    """The tube's axis and centre from the centre lines and ends of every camera (module docstring).

    Parameters
    ----------
    cameras : sequence of CameraModel with their poses (W).
    tubes : sequence of ``TubeImage`` (``cabletrack.vision.tube.detect_tube``), matched to cameras
        by name; unseen ones are skipped.
    length_m, diameter_m : the tube's size [m] (the ends are modelled as its section's corners).
    gate : the worst residual above this many sigmas is dropped and the solve repeated, at most
        ``max_drops`` times [1].
    min_plane_angle_deg : the cameras' planes must differ by at least this (else the line lies
        near the line through the camera centres: not determined) [deg].
    camera_cov : camera name -> (6, 6) covariance of its T_C_W over (rotation vector, translation)
        with the rotation perturbation on the left (the network calibration's ``cov_pose``), or
        (names, (6 n, 6 n)) their joint covariance (the datum moves all cameras together: the
        blocks alone overstate what it does to the tube), or None: the result's covariance then
        covers the image measurements only.

    Returns
    -------
    CylinderPose; invalid with its reason when fewer than two cameras see the tube or their
    planes do not cross.
    """
    by_name = {c.name: c for c in cameras}
    unknown = [t.camera for t in tubes if t.camera not in by_name]
    if unknown:
        raise ValueError(f"solve_cylinder: tube images of cameras {unknown} not among the cameras "
                         f"{list(by_name)}")
    seen = [t for t in tubes if t.seen and len(t.centre_rays_C) >= 2]
    unseen = {t.camera: t.reason for t in tubes if not (t.seen and len(t.centre_rays_C) >= 2)}
    if len(seen) < 2:
        names = [t.camera for t in seen]
        return CylinderPose(False, f"the tube is seen by {len(seen)} camera{'s' if len(seen) != 1 else ''} "
                                   f"{names}; its axis needs two or more"
                                   + (" (not seen: " + "; ".join(f"{k}: {v}" for k, v in unseen.items()) + ")"
                                      if unseen else ""),
                            cameras_used=names, info={"unseen": unseen})
    cams = [by_name[t.camera] for t in seen]
    C = np.array([c.centre_W for c in cams])
    D = [_world(c, t.centre_rays_C) for c, t in zip(cams, seen)]
    S = [np.asarray(t.sigma_rad, float) for t in seen]
    # each camera's plane, then the line where they meet
    N = []
    for d in D:
        n = np.linalg.eigh(d.T @ d)[1][:, 0]
        N.append(n)
    N = np.array(N)
    sv = np.linalg.svd(N, compute_uv=False)
    if sv[1] / sv[0] < np.sin(np.radians(min_plane_angle_deg)):
        return CylinderPose(False, f"the planes of cameras {[t.camera for t in seen]} through the tube are "
                                   f"nearly the same (angle {np.degrees(np.arcsin(sv[1] / sv[0])):.2f} deg < "
                                   f"{min_plane_angle_deg} deg): the tube lies near the line of the camera centres",
                            cameras_used=[t.camera for t in seen])
    a = np.linalg.svd(N)[2][-1]
    A = np.vstack([N, a])
    b = np.concatenate([np.sum(N * C, axis=1), [a @ C.mean(0)]])
    c = np.linalg.lstsq(A, b, rcond=None)[0]
    # orient a along the first camera's slices (the slices run from its first end to its last)
    if (D[0][-1] - D[0][0]) @ a < 0:
        a = -a
    # the ends: which end of the axis each end ray is, from its own camera's slice order
    ends = []  # (camera k, ray (3,), sigma, side +-1)
    for k, (cm, t) in enumerate(zip(cams, seen)):
        d0, d1 = D[k][0], D[k][-1]
        run = np.sign(_along(C[k], d1, c, a) - _along(C[k], d0, c, a)) or 1.0
        for j in range(2):
            if t.end_seen[j]:
                ends.append((k, _world(cm, t.end_rays_C[j][None])[0], float(t.sigma_end_rad[j]),
                             run * (-1.0 if j == 0 else 1.0)))
    L, R = float(length_m), 0.5 * float(diameter_m)
    keep_c = [np.ones(len(d), bool) for d in D]
    keep_e = np.ones(len(ends), bool)
    if ends:  # along the line: the median of the ends' estimates; ends far from it start dropped
        s_est = np.array([_along(C[k], e, c, a) - side * 0.5 * L for k, e, _, side in ends])
        med = float(np.median(s_est))
        c = c + med * a
        keep_e = np.abs(s_est - med) < max(0.25 * L, 4 * R)
    rejected: list = []
    x_ref = c.copy()

    ci = np.concatenate([np.full(len(d), k) for k, d in enumerate(D)])
    Dall, Sall = np.vstack(D), np.concatenate(S)
    ek = np.array([e[0] for e in ends], int)
    E = np.array([e[1] for e in ends], float).reshape(-1, 3)
    Se = np.array([e[2] for e in ends], float)
    side = np.array([e[3] for e in ends], float)

    def residuals(a_, c_, C=C, Dall=Dall, E=E):
        kc = np.concatenate(keep_c)
        M = np.cross(c_ - C, a_)
        M /= np.linalg.norm(M, axis=1, keepdims=True)
        rc = np.sum(Dall[kc] * M[ci[kc]], axis=1) / Sall[kc]
        if not keep_e.any():
            return rc
        k = ek[keep_e]
        re = _end_residuals(C[k], E[keep_e], c_, a_, side[keep_e], L, R, M[k]) / Se[keep_e]
        return np.concatenate([rc, re])

    def unpack(x, a0, c0, B, along):
        an = _unit(a0 + x[0] * B[0] + x[1] * B[1])
        if along:
            return an, c0 + x[2:5]
        P = tangent_basis(a0)
        cn = c0 + x[2] * P[0] + x[3] * P[1]
        return an, cn

    n_iter, cost = 0, np.nan
    for _ in range(max_drops + 1):
        along = bool(keep_e.any())
        npar = 5 if along else 4
        for n_iter in range(1, iterations + 1):
            B = tangent_basis(a)
            r0 = residuals(a, c)
            J = _jacobian(residuals, unpack, a, c, B, along, npar)
            dx = np.linalg.lstsq(J, -r0, rcond=None)[0]
            a, c = unpack(dx, a, c, B, along)
            if np.max(np.abs(dx)) < 1e-10:  # [rad], [m]
                break
        if not along:  # c: the line's point nearest to the reference (the gauge)
            c = c + ((x_ref - c) @ a) * a
        r = residuals(a, c)
        cost = float(r @ r)
        # gate: drop the worst offender above the gate, then solve again
        i = int(np.argmax(np.abs(r))) if len(r) else 0
        if not len(r) or abs(r[i]) <= gate:
            break
        i0 = 0
        for k in range(len(cams)):
            nk = int(keep_c[k].sum())
            if i < i0 + nk:
                j = int(np.flatnonzero(keep_c[k])[i - i0])
                keep_c[k][j] = False
                rejected.append({"camera": seen[k].camera, "kind": "centre", "index": j, "normalised": float(abs(r[i]))})
                break
            i0 += nk
        else:
            e = int(np.flatnonzero(keep_e)[i - i0])
            keep_e[e] = False
            rejected.append({"camera": seen[ends[e][0]].camera, "kind": "end", "index": e,
                             "normalised": float(abs(r[i]))})
        if sum(int(k.sum()) for k in keep_c) < 4:
            break
    B = tangent_basis(a)
    along = bool(keep_e.any())
    npar = 5 if along else 4
    J = _jacobian(residuals, unpack, a, c, B, along, npar)
    cov_x = np.linalg.inv(J.T @ J)
    cov_noise = cov_x.copy()
    if camera_cov is not None:  # the cameras' pose uncertainty, propagated through the residuals
        Jc, Sc = _camera_jacobian(residuals, a, c, cams, seen, ci, ek, camera_cov)
        if Jc is not None:
            G = cov_x @ J.T @ Jc
            cov_x = cov_x + G @ Sc @ G.T
    cov = np.full((5, 5), np.nan)
    if along:
        cov = cov_x
    else:  # back to (b1, b2, x, y, z); the centre's component along a is the gauge (no variance)
        G = np.zeros((5, 4))
        G[:2, :2] = np.eye(2)
        G[2:, 2:] = tangent_basis(a).T
        cov = G @ cov_x @ G.T
    dof = len(r) - npar
    return CylinderPose(True, "", c, a, cov, B, along, [t.camera for t in seen], int(keep_e.sum()), rejected,
                        {"iterations": n_iter, "cost": cost, "dof": int(dof), "cov_measurements": cov_noise,
                         "rms_normalised": float(np.sqrt(cost / max(len(r), 1))), "unseen": unseen,
                         "ends_available": len(ends)})


def _unit(v):
    return v / np.linalg.norm(v)


def _jacobian(residuals, unpack, a, c, B, along, npar):
    """Central differences of the whitened residuals over the tangent update (the unknowns are 5)."""
    cols = []
    for p in range(npar):
        h = 1e-7 if p < 2 else 1e-7 * max(1.0, float(np.linalg.norm(c)))
        x = np.zeros(npar)
        x[p] = h
        rp = residuals(*unpack(x, a, c, B, along))
        x[p] = -h
        rm = residuals(*unpack(x, a, c, B, along))
        cols.append((rp - rm) / (2 * h))
    return np.stack(cols, axis=1)


def _along(Ck, d, c, a) -> float:
    """Coordinate along the line (c, a) of its point closest to the ray (Ck, d) [m]."""
    w = Ck - c
    b = d @ a
    den = 1 - b * b
    if den < 1e-12:
        return float(-w @ a)
    # closest points: c + s a and Ck + t d
    s = (w @ a - b * (w @ d)) / den
    return float(s)


def _camera_jacobian(residuals, a, c, cams, seen, ci, ek, camera_cov):
    """d(whitened residuals)/d(camera pose) (n, 6 m) by central differences, and the block-diagonal
    pose covariance (6 m, 6 m), over the cameras that have one."""
    from cabletrack.geometry.transforms import R_from_rvec

    if isinstance(camera_cov, dict):
        names, joint = list(camera_cov), None
    else:
        names, joint = list(camera_cov[0]), np.asarray(camera_cov[1], float)
    idx = [k for k, cm in enumerate(cams) if cm.name in names]
    if not idx:
        return None, None
    Rs = np.array([cm.T_C_W[:3, :3] for cm in cams])
    ts = np.array([cm.T_C_W[:3, 3] for cm in cams])
    DC = np.vstack([t.centre_rays_C for t in seen])
    EC = np.array([t.end_rays_C[j] for t in seen for j in range(2) if t.end_seen[j]]).reshape(-1, 3)

    def world(Rs_, ts_):
        C = -np.einsum("kji,kj->ki", Rs_, ts_)
        D = np.einsum("nj,nji->ni", DC, Rs_[ci])  # rows of d_C R: R^T d_C
        E = np.einsum("nj,nji->ni", EC, Rs_[ek]) if len(EC) else EC
        return C, D, E

    cols = []
    for k in idx:
        for p in range(6):
            out = []
            for h in (1e-7, -1e-7):
                R2, t2 = Rs.copy(), ts.copy()
                if p < 3:
                    dr = np.zeros(3)
                    dr[p] = h
                    R2[k] = R_from_rvec(dr) @ Rs[k]
                else:
                    t2[k, p - 3] += h
                C, D, E = world(R2, t2)
                out.append(residuals(a, c, C, D, E))
            cols.append((out[0] - out[1]) / 2e-7)
    if joint is None:
        S = np.zeros((6 * len(idx), 6 * len(idx)))
        for j, k in enumerate(idx):
            S[6 * j:6 * j + 6, 6 * j:6 * j + 6] = np.asarray(camera_cov[cams[k].name], float)
    else:  # the rows of the cameras used, in their order
        rows = np.concatenate([np.arange(6 * names.index(cams[k].name), 6 * names.index(cams[k].name) + 6)
                               for k in idx])
        S = joint[np.ix_(rows, rows)]
    return np.stack(cols, axis=1), S


def _end_residuals(Ck, e, c, a, side, L, R, m) -> np.ndarray:
    """(n,) angles about the planes' normals m (n, 3) between the end rays e (n, 3) from the camera
    centres Ck (n, 3) and the rays to their extreme corners (the one of the two further along
    side * a as the camera sees it: the larger side * (u . a)) [rad]."""
    P = c + (side * 0.5 * L)[:, None] * a
    v = c - Ck
    w = v - (v @ a)[:, None] * a
    w /= np.linalg.norm(w, axis=1, keepdims=True)  # away from the camera, normal to a in the plane
    q1 = P + R * w - Ck
    q2 = P - R * w - Ck
    q1 /= np.linalg.norm(q1, axis=1, keepdims=True)
    q2 /= np.linalg.norm(q2, axis=1, keepdims=True)
    best = np.where((side * (q1 @ a) >= side * (q2 @ a))[:, None], q1, q2)
    return np.arctan2(np.sum(np.cross(e, best) * m, axis=1), np.sum(e * best, axis=1))
