"""Mirror geometry, the focal line, the receiver's aim pose, and its trajectories over a day or a year."""

from .aim import AimResult, aim
from .mirror import (cos_incidence, field_height, focal_distance, inward_normals, reflect, surface_points,
                     useful_fractions, zone_plan_samples)
from .trajectory import day_trajectory, trajectory, year_trajectory

__all__ = ["AimResult", "aim", "cos_incidence", "field_height", "focal_distance", "inward_normals", "reflect",
           "surface_points", "useful_fractions", "zone_plan_samples", "day_trajectory", "trajectory", "year_trajectory"]
