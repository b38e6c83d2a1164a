"""The closed-loop controller and the safety limits (the cable robot model is cdpr's).

- ``TrackingController`` (controller.py): target pose -> nominal IK -> rate-limited cable commands;
  the measured pose closes the loop on position and axis (PI with anti-windup), measurement gating,
  a null-space tension loop, stow at sunset and in high wind.
- ``nominal_model`` (nominal.py): the one place that chooses the controller's model of the plant
  (``cabletrack.cdpr.CableRobotModel``, catenary by default).
- ``OnlineIdentifier`` (online_identification.py): the robot identified from its own tracking
  (cdpr.identify) and the controller's model replaced by it when it fits better.
- ``check_pose``, ``clamp_to_safe``, ``stow_pose`` (safety.py): the safe set and how a command stays in it.
"""

from .controller import Command, Event, Measurement, TrackingController, axis_error_vector
from .nominal import nominal_model
from .online_identification import OnlineIdentificationConfig, OnlineIdentifier, OnlineUpdate
from .safety import SafetyCheck, check_pose, clamp_to_safe, interpolate_pose, stow_pose

__all__ = ["Command", "Event", "Measurement", "TrackingController", "axis_error_vector", "nominal_model",
           "OnlineIdentificationConfig", "OnlineIdentifier", "OnlineUpdate",
           "SafetyCheck", "check_pose", "clamp_to_safe", "interpolate_pose", "stow_pose"]
