"""Stiffness of the receiver at a pose: how far a small extra load moves it.

With the cables' unstretched lengths held (the winches still), the restoring wrench of a small
pose change x = (dr, dt) (left perturbation in W, docs/conventions.md) is -K x, where

    K = -d(w_cables + w_load) / dx,

ordered so that rows are (moment [N m], force [N]) and columns (rotation vector [rad],
translation [m]): a small extra load (dM, dF) moves the receiver by dx = K^-1 (dM, dF). K holds
the cables' own stiffness (each elastic catenary's d(end force)/d(end position), with its sag
and the swivelling pulley), the geometric stiffness of the tensions turning with the pose, and
that of the weight and hoses about the receiver's origin. It is symmetric up to the load terms
(the hose and weight moments are not conservative in the rotation-vector chart).

Reference: S. Behzadipour, A. Khajepour, "Stiffness of cable-based parallel manipulators with
application to stability analysis", ASME J. Mech. Design 128(1), 303-310, 2006; Irvine 1981
(catenary flexibility).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .fk import _load_terms, cable_state, wrench_jacobian
from .geometry import attachment_points_world, robot_from_plant


@dataclass
class StiffnessResult:
    """K (..., 6, 6): rows (moment, force), columns (rotation vector, translation) [N m/rad, N m/m; N/rad, N/m].

    translational (..., 3, 3) [N/m]: the force block alone; min_eigenvalue_n_m (...,) of its
    symmetric part (positive: stable for translations).
    """

    K: np.ndarray
    translational: np.ndarray
    min_eigenvalue_n_m: np.ndarray

    def displacement(self, force_n=None, moment_nm=None) -> np.ndarray:
        """Pose change (..., 6) = (rotation vector [rad], translation [m]) under a small extra load."""
        shape = self.K.shape[:-2] + (3,)
        F = np.zeros(shape) if force_n is None else np.broadcast_to(np.asarray(force_n, float), shape)
        M = np.zeros(shape) if moment_nm is None else np.broadcast_to(np.asarray(moment_nm, float), shape)
        return np.linalg.solve(self.K, np.concatenate([M, F], -1)[..., None])[..., 0]


def stiffness(plant, T_W_R, unstretched_lengths=None, *, model: str = "catenary", ik_result=None, ea_n=None,
              linear_mass_kg_per_m=None) -> StiffnessResult:
    """6x6 stiffness of the receiver at poses T_W_R (..., 4, 4).

    unstretched_lengths (..., m) [m]: the cables' lengths; by default those of the inverse
    kinematics at T_W_R (the robot holding that pose). ik_result: an IKResult to take them from.
    ea_n (m,) [N], linear_mass_kg_per_m (m,) [kg/m]: optional per-cable properties overriding
    the plant's (as in inverse_kinematics / forward_kinematics).
    """
    from .ik import inverse_kinematics

    robot = robot_from_plant(plant, ea_n=ea_n, linear_mass_kg_per_m=linear_mass_kg_per_m)
    T = np.asarray(T_W_R, dtype=float)
    batch = T.shape[:-2]
    Tf = T.reshape(-1, 4, 4)
    n = Tf.shape[0]
    if unstretched_lengths is None:
        ik = ik_result if ik_result is not None else inverse_kinematics(plant, Tf, model=model, ea_n=ea_n,
                                                                           linear_mass_kg_per_m=linear_mass_kg_per_m)
        L = np.asarray(ik.unstretched_lengths).reshape(n, -1)
    else:
        L = np.broadcast_to(np.asarray(unstretched_lengths, float), batch + (robot.n_cables,)).reshape(n, -1)
    from .geometry import chord_tangent

    B = attachment_points_world(robot, Tf)
    b = B - Tf[:, None, :3, 3]
    tangent = chord_tangent(robot, B)
    t_exit = np.zeros(L.shape)
    st = cable_state(robot, B, L, tangent, t_exit, model=model)
    for _ in range(3):
        init = None if st.catenary is None else (st.catenary.horizontal_force, st.catenary.vertical_force_a)
        st = cable_state(robot, B, L, st.tangent, st.tension_exit, model=model, init=init)
    forces, arms = _load_terms(plant, Tf[:, :3, :3])
    J = wrench_jacobian(st, b, forces, arms)  # rows (force, moment)
    K = -np.concatenate([J[:, 3:], J[:, :3]], axis=1)  # rows (moment, force)
    Kt = K[:, 3:, 3:]
    ev = np.linalg.eigvalsh(0.5 * (Kt + np.swapaxes(Kt, -1, -2)))[:, 0]
    return StiffnessResult(K=K.reshape(batch + (6, 6)), translational=Kt.reshape(batch + (3, 3)),
                           min_eigenvalue_n_m=ev.reshape(batch))
