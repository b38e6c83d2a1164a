"""The cable robot: cable models (straight, elastic, elastic catenary), inverse and forward
kinematics with sag, statics and tension distribution, stiffness and workspace."""

from .catenary import (CatenaryResult, catenary_from_tension_b, catenary_spans, elastic_catenary,
                       straight_elastic_length, straight_elastic_tension, straight_inextensible)

__all__ = ["CatenaryResult", "catenary_from_tension_b", "catenary_spans", "elastic_catenary",
           "straight_elastic_length", "straight_elastic_tension", "straight_inextensible"]
