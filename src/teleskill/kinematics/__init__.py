"""Universal Robots kinematics: DH parameters, forward/analytic inverse kinematics, Jacobian."""

from teleskill.kinematics.ur_model import URModel, ur_model
from teleskill.kinematics.ur_params import PAPER_TCP_OFFSET_M, UR_PARAMS, URParams

__all__ = ["PAPER_TCP_OFFSET_M", "UR_PARAMS", "URModel", "URParams", "ur_model"]
