"""Cable robot geometry: the straight cable's tangent off its swivelling pulley."""

import numpy as np

from cabletrack.cdpr.geometry import horizontal_frame, pulley_exit, robot_from_plant, straight_tangent


def test_straight_tangent_is_the_fixed_point_and_touches_the_pulley(mosaic):
    """The closed form against the iteration it replaces (tangent = direction from the exit point to
    B, 60 passes) and against the circle: the line leaves the pulley at distance r from its centre."""
    robot = robot_from_plant(mosaic)
    rng = np.random.default_rng(20261218)
    B = rng.uniform([-8.0, -8.0, 2.0], [8.0, 8.0, 14.0], (50, 1, 3)) + np.zeros((1, robot.n_cables, 3))
    u = straight_tangent(robot, B)
    np.testing.assert_allclose(np.hypot(u[..., 0], u[..., 1]), 1.0, atol=1e-14)
    _, e_h = horizontal_frame(robot, B)
    t = np.stack([np.ones(B.shape[:-1]), np.zeros(B.shape[:-1])], -1)
    for _ in range(60):
        p, _ = pulley_exit(robot, e_h, t)
        v = B - p
        t = np.stack([np.sum(v * e_h, -1), v[..., 2]], -1) / np.linalg.norm(v, axis=-1)[..., None]
    np.testing.assert_allclose(u, t, atol=1e-12)
    # distance from the pulley's centre (exit + r e_h) to the line through the exit point along u
    p, _ = pulley_exit(robot, e_h, u)
    c = robot.exits_m + robot.pulley_radius_m[:, None] * e_h
    U = u[..., 0:1] * e_h + u[..., 1:2] * np.array([0.0, 0.0, 1.0])
    d = np.linalg.norm(np.cross(p - c, U), axis=-1)
    np.testing.assert_allclose(d, np.broadcast_to(robot.pulley_radius_m, d.shape), atol=1e-12)
    # and the radius to the exit point is perpendicular to the cable (a tangent, not a secant)
    np.testing.assert_allclose(np.sum((p - c) * U, -1), 0.0, atol=1e-12)
