"""The closed-loop controller, its model of the cable robot, and the safety limits.

- ``TrackingController`` (controller.py): target pose -> nominal IK -> rate-limited cable commands;
  the measured pose closes the loop on position and axis (PI with anti-windup), measurement gating,
  a null-space tension loop, stow at sunset and in high wind.
- ``CableRobotModel``, ``Loads``, ``wind_drag`` (plant_model.py): straight elastic cables, IK, FK,
  analytic stiffness.
- ``check_pose``, ``clamp_to_safe``, ``stow_pose`` (safety.py): the safe set and how a command stays in it.
"""

from .controller import Command, Event, Measurement, TrackingController, axis_error_vector
from .plant_model import CableRobotModel, FKResult, IKResult, Loads, air_density, pose_from_center_axis, wind_drag
from .safety import SafetyCheck, check_pose, clamp_to_safe, interpolate_pose, stow_pose

__all__ = ["Command", "Event", "Measurement", "TrackingController", "axis_error_vector", "CableRobotModel",
           "FKResult", "IKResult", "Loads", "air_density", "pose_from_center_axis", "wind_drag", "SafetyCheck",
           "check_pose", "clamp_to_safe", "interpolate_pose", "stow_pose"]
