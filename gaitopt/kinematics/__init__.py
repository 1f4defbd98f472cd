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

from gaitopt.kinematics.ik import (
    KEYFRAME_SPACING_S,
    CoordinateTask,
    IKProblem,
    coordinate_tasks_from_setup,
    marker_errors,
    pose_support,
    run_info,
    solve_ik,
    solve_ik_setup,
    summarize,
)
from gaitopt.kinematics.calibrate import (
    Calibration,
    calibrate,
    calibrate_for_trial,
    detect_marker_set,
    is_calibration_file,
    load_calibrated,
    load_model_spec,
    moved_markers,
)
from gaitopt.kinematics.filtering import prepare_kinematics
from gaitopt.kinematics.io import kinematics_from_storage, write_ik_outputs
from gaitopt.kinematics.trunk import trunk_coordinates, unobserved_trunk_coordinates, upright_trunk, upright_trunk_values
from gaitopt.kinematics.trajectory import DEFAULT_CUTOFF_HZ, acceleration_weights, solve_trajectory
from gaitopt.kinematics.types import Kinematics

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
