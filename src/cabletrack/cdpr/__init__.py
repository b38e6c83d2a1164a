"""The cable robot: cable models (straight, elastic, elastic catenary), inverse and forward
kinematics with sag, statics and tension distribution, stiffness and workspace.

Main entry points (all batch over poses (..., 4, 4); SI units; frames docs/conventions.md):

- ``elastic_catenary(dx, dz, unstretched_length, ea, weight_per_length)`` one cable (Irvine).
- ``inverse_kinematics(plant, T_W_R, external_wrench=None, wind_velocity=None, model="catenary")``
  -> IKResult (tensions, unstretched lengths, drum angles, shapes, feasibility with reason).
- ``forward_kinematics(plant, unstretched_lengths, prior_T_W_R=None, external_wrench=None,
  wind_velocity=None, warm_start=None)`` -> (FKResult, FKInfo) (equilibrium pose, tensions; and
  converged/iterations/residual/reason; pass the previous step's FKResult as warm_start).
- ``stiffness(plant, T_W_R, unstretched_lengths=None)`` -> StiffnessResult (6x6 K).
- ``load_wrench``, ``distribute_tensions``, ``wrench_feasible`` (workspace.py).
- ``RobotModel`` (the interface of one pose at a time that the controller and the twin use) and
  ``CableRobotModel(plant, kinematics="catenary" | "straight")``, its implementation (model.py).
"""

from .catenary import (CatenaryResult, catenary_from_tension_b, catenary_spans, elastic_catenary,
                       straight_elastic_length, straight_elastic_tension, straight_inextensible)
from .fk import FKInfo, FKResult, forward_kinematics, geometric_prior
from .geometry import CableRobot, robot_from_plant
from .ik import IKResult, inverse_kinematics
from .model import KINEMATICS, CableRobotModel, RobotModel
from .statics import TensionResult, distribute_tensions, load_wrench, structure_matrix, wind_force
from .stiffness import StiffnessResult, stiffness
from .workspace import FeasibilityResult, wrench_feasible, year_check

__all__ = ["CatenaryResult", "catenary_from_tension_b", "catenary_spans", "elastic_catenary",
           "straight_elastic_length", "straight_elastic_tension", "straight_inextensible",
           "FKInfo", "FKResult", "forward_kinematics", "geometric_prior", "CableRobot", "robot_from_plant", "IKResult", "inverse_kinematics",
           "KINEMATICS", "CableRobotModel", "RobotModel",
           "TensionResult", "distribute_tensions", "load_wrench", "structure_matrix", "wind_force",
           "StiffnessResult", "stiffness", "FeasibilityResult", "wrench_feasible", "year_check"]
