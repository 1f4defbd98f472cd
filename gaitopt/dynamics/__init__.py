"""Inverse dynamics: generalized forces per coordinate, joint powers, pelvis residuals and OpenSim files.

Public API
----------
- :func:`inverse_dynamics` (model, kinematics, loads) -> :class:`JointLoads`
- :func:`prepare_kinematics` and :func:`kinematics_from_storage` (re-exported from :mod:`gaitopt.kinematics`): filter and
  differentiate coordinates and select frames as OpenSim's ID tool does, read an OpenSim coordinates file
- :func:`wrenches_from_contact_loads`, :func:`align_kinematics`
- residuals: :func:`pelvis_body`, :func:`residual_wrench`, :func:`residual_columns`, :func:`residual_summary`
- external loads: :func:`external_wrenches` (OpenSim ExternalLoads .xml + .mot), :func:`sample_like_opensim`;
  :class:`ExternalForceSpec` and :func:`read_external_loads` re-exported from :mod:`gaitopt.io.opensim`.  Measured
  plates become per-foot loads in :mod:`gaitopt.grf.measured` (:func:`gaitopt.grf.assign_plates_to_feet`).
- files: :func:`write_id_storage`, :func:`write_power_storage`, :func:`write_residual_storage`, :func:`id_column_labels`
"""

from gaitopt.dynamics.external_loads import (
    ExternalForceSpec,
    external_wrenches,
    read_external_loads,
    sample_like_opensim,
)
from gaitopt.dynamics.inverse import align_kinematics, inverse_dynamics, wrenches_from_contact_loads
from gaitopt.dynamics.io import id_column_labels, write_id_storage, write_power_storage, write_residual_storage
from gaitopt.dynamics.residuals import pelvis_body, residual_columns, residual_summary, residual_wrench
from gaitopt.dynamics.types import JointLoads
from gaitopt.kinematics.filtering import prepare_kinematics
from gaitopt.kinematics.io import kinematics_from_storage

__all__ = [
    "JointLoads",
    "inverse_dynamics",
    "prepare_kinematics",
    "align_kinematics",
    "wrenches_from_contact_loads",
    "pelvis_body",
    "residual_wrench",
    "residual_columns",
    "residual_summary",
    "ExternalForceSpec",
    "read_external_loads",
    "external_wrenches",
    "sample_like_opensim",
    "write_id_storage",
    "write_power_storage",
    "write_residual_storage",
    "id_column_labels",
    "kinematics_from_storage",
]
