"""What the page's 3D view and plots need of the plant: its fixed geometry, its limits, and the cables' shapes.

Everything is plain JSON data in the world frame W (x east, y north, z up [m]; docs/conventions.md):
the mirror field's rim, the towers, the pulley exits, the receiver's size and its cable attachments
in R, each camera's centre and the corners of its field of view at a given range, the tolerances
and bounds the plots draw, and the site's time zone (the plots' clock times).

The cables' shapes at a pose come from the cable robot model (``cdpr.CableRobotModel.ik``, the
elastic catenary of Irvine: see ``cabletrack.cdpr.catenary``), so the sag drawn is the model's.
"""

from __future__ import annotations

import numpy as np

__all__ = ["scene_dict", "axis_tolerance_rad", "CableShapes"]

FOV_RANGE_M = 6.0  # how far the drawn field-of-view pyramids reach from each camera [m]


def axis_tolerance_rad(plant) -> float:
    """The axis error whose tilt moves the receiver's ends by the position tolerance:
    2 * position_tolerance / receiver length [rad] (the plant states no axis requirement of its own)."""
    return 2.0 * plant.controller.position_tolerance_m / plant.receiver.length_m


def _fov_corners(cam, range_m: float) -> list:
    """(4, 3) points in W at ``range_m`` along the rays of the image corners [m]."""
    w, h = cam.width, cam.height
    uv = np.array([[0.0, 0.0], [w - 1.0, 0.0], [w - 1.0, h - 1.0], [0.0, h - 1.0]])
    rays, valid = cam.unproject(uv)
    if not np.all(valid):  # a fisheye's corners may lie outside its field: the edge midpoints instead
        uv = np.array([[w / 2, 0.0], [w - 1.0, h / 2], [w / 2, h - 1.0], [0.0, h / 2]])
        rays, valid = cam.unproject(uv)
    R_C_W = cam.T_C_W[:3, :3]
    rays = np.where(valid[:, None], rays, np.array([0.0, 0.0, 1.0]))
    rays_W = (rays / rays[:, 2:3]) @ R_C_W  # rows: R_C_W^T r, scaled to unit depth
    return (cam.centre_W + range_m * rays_W).tolist()


def scene_dict(plant) -> dict:
    """The plant's fixed geometry and limits as JSON data (module docstring)."""
    from cabletrack.camera import cameras_from_plant

    cams = []
    for c in cameras_from_plant(plant):
        cams.append({"name": c.name, "centre_m": np.asarray(c.centre_W, float).tolist(),
                     "fov_m": _fov_corners(c, FOV_RANGE_M), "width_px": int(c.width), "height_px": int(c.height)})
    zones = [{"name": z.name, "inner_radius_m": z.inner_radius_m, "outer_radius_m": z.outer_radius_m}
             for z in plant.mirror.zones]
    cable, ctl = plant.cable, plant.controller
    return {
        "plant": plant.name,
        "timezone": plant.site.timezone,
        "mirror": {"outer_radius_m": plant.mirror.outer_radius_m, "zones": zones},
        "towers": [{"name": t.name, "base_m": list(t.base_m), "height_m": t.height_m} for t in plant.towers],
        "cables": [c.name for c in plant.cables],
        "exits_m": plant.exit_points_m.tolist(),
        "attachments_R_m": plant.attachment_points_m.tolist(),
        "receiver": {"length_m": plant.receiver.length_m, "diameter_m": plant.receiver.diameter_m,
                     "stow_m": list(plant.receiver.stow_position_m)},
        "workspace": {"min_m": list(plant.workspace.min_m), "max_m": list(plant.workspace.max_m)},
        "cameras": cams,
        "limits": {"position_tolerance_m": ctl.position_tolerance_m,
                   "measurement_tolerance_m": ctl.measurement_tolerance_m,
                   "axis_tolerance_rad": axis_tolerance_rad(plant),
                   "tension_min_n": cable.tension_min_n, "tension_max_n": cable.tension_max_n,
                   "design_wind_m_s": plant.site.design_wind_m_s},
    }


class CableShapes:
    """The cables' shapes at receiver poses, from the cable robot model (warm-started along a path).

    plant: a Plant with cables; kinematics: 'catenary' (sag) or 'straight'; points: per cable."""

    def __init__(self, plant, *, kinematics: str = "catenary", points: int = 16):
        from cabletrack.cdpr.model import CableRobotModel

        self.model = CableRobotModel(plant, kinematics=kinematics) if plant.has_cable_robot else None
        self.points = int(points)

    def at(self, T_W_R) -> list | None:
        """(n_cables, points, 3) points from each pulley exit to its attachment at pose (4, 4) [m], as
        nested lists rounded to mm; None when there is no cable robot or no pose."""
        if self.model is None or T_W_R is None:
            return None
        T = np.asarray(T_W_R, float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            return None
        r = self.model.ik(T, np.zeros(3))
        s = np.asarray(r.cable_shapes(self.points), float)
        if not np.all(np.isfinite(s)):  # no equilibrium there: draw the chords
            a = plant_attachments_W(self.model.plant, T)
            t = np.linspace(0.0, 1.0, self.points)[:, None]
            s = np.stack([e + t * (b - e) for e, b in zip(self.model.plant.exit_points_m, a)])
        return np.round(s, 3).tolist()


def plant_attachments_W(plant, T_W_R) -> np.ndarray:
    """(n, 3) cable attachments in W at pose (4, 4) [m]."""
    T = np.asarray(T_W_R, float)
    return plant.attachment_points_m @ T[:3, :3].T + T[:3, 3]
