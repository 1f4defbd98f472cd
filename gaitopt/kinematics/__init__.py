"""Kinematics stage: marker inverse kinematics (per frame and trajectory) and subject calibration.

- :func:`solve_ik` -- per-frame bounded Levenberg-Marquardt on weighted marker residuals.
- :func:`solve_trajectory` -- all frames jointly with an acceleration penalty (smooth q, q̇, q̈).
- :func:`solve_ik_setup` -- run an OpenSim IK setup file as it is.
- :func:`calibrate` -- segment scales and marker offsets for the shipped models.
- :func:`prepare_kinematics` -- filter, differentiate and select frames as OpenSim's ID tool does;
  :func:`kinematics_from_storage` reads an OpenSim coordinates file that way.
- :func:`upright_trunk` -- a locked, unobserved trunk held at its mean world orientation (before the GRF);
  :func:`upright_trunk_values` -- the same assumption as constant locked values, for calibration.
"""

import importlib
from typing import TYPE_CHECKING

# Public names and the module that defines each. They are imported when first used (PEP 562), so that
# a command needing only per-frame IK (gaitopt ik --setup) does not pay for calibration, the trunk step
# and trajectory IK (pydrake, scipy.sparse): about 0.4 s of a 1.5 s process.
_SOURCES = {
    "gaitopt.kinematics.ik": ("KEYFRAME_SPACING_S", "CoordinateTask", "IKProblem", "coordinate_tasks_from_setup", "marker_errors",
                              "pose_support", "run_info", "solve_ik", "solve_ik_setup", "summarize"),
    "gaitopt.kinematics.calibrate": ("Calibration", "calibrate", "calibrate_for_trial", "detect_marker_set", "is_calibration_file",
                                     "load_calibrated", "load_model_spec", "moved_markers"),
    "gaitopt.kinematics.filtering": ("prepare_kinematics",),
    "gaitopt.kinematics.io": ("kinematics_from_storage", "write_ik_outputs"),
    "gaitopt.kinematics.trunk": ("trunk_coordinates", "unobserved_trunk_coordinates", "upright_trunk", "upright_trunk_values"),
    "gaitopt.kinematics.trajectory": ("DEFAULT_CUTOFF_HZ", "acceleration_weights", "solve_trajectory"),
    "gaitopt.kinematics.types": ("Kinematics",),
}
_MODULE_OF = {name: module for module, names in _SOURCES.items() for name in names}

if TYPE_CHECKING:  # for type checkers and readers: the same names, imported eagerly
    from gaitopt.kinematics.calibrate import (Calibration, calibrate, calibrate_for_trial, detect_marker_set,  # noqa: F401
                                              is_calibration_file, load_calibrated, load_model_spec, moved_markers)
    from gaitopt.kinematics.filtering import prepare_kinematics  # noqa: F401
    from gaitopt.kinematics.ik import (KEYFRAME_SPACING_S, CoordinateTask, IKProblem, coordinate_tasks_from_setup,  # noqa: F401
                                       marker_errors, pose_support, run_info, solve_ik, solve_ik_setup, summarize)
    from gaitopt.kinematics.io import kinematics_from_storage, write_ik_outputs  # noqa: F401
    from gaitopt.kinematics.trajectory import DEFAULT_CUTOFF_HZ, acceleration_weights, solve_trajectory  # noqa: F401
    from gaitopt.kinematics.trunk import (trunk_coordinates, unobserved_trunk_coordinates, upright_trunk,  # noqa: F401
                                          upright_trunk_values)
    from gaitopt.kinematics.types import Kinematics  # noqa: F401


def __getattr__(name: str):
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'gaitopt.kinematics' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_MODULE_OF))


__all__ = [
    "Kinematics",
    "CoordinateTask",
    "IKProblem",
    "solve_ik",
    "solve_ik_setup",
    "solve_trajectory",
    "coordinate_tasks_from_setup",
    "marker_errors",
    "summarize",
    "pose_support",
    "run_info",
    "acceleration_weights",
    "DEFAULT_CUTOFF_HZ",
    "KEYFRAME_SPACING_S",
    "Calibration",
    "calibrate",
    "calibrate_for_trial",
    "load_calibrated",
    "load_model_spec",
    "is_calibration_file",
    "detect_marker_set",
    "moved_markers",
    "write_ik_outputs",
    "prepare_kinematics",
    "kinematics_from_storage",
    "trunk_coordinates",
    "unobserved_trunk_coordinates",
    "upright_trunk",
    "upright_trunk_values",
]
