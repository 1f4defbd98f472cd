"""Moved to :mod:`gaitopt.kinematics.filtering` (a step that changes Kinematics lives in kinematics); this name keeps old imports working."""

from gaitopt.kinematics.filtering import *  # noqa: F401,F403
from gaitopt.kinematics.filtering import __all__  # noqa: F401
