"""Trial input/output: C3D (through ezc3d) and OpenSim files (.trc, .mot/.sto, setup and ExternalLoads .xml).

Everything returned is SI and, for trials, in the gaitopt world frame (Z up, X forward); see
:mod:`gaitopt.io.trial` for the data model.
"""

from gaitopt.io._export import export_opensim, frame_rotation, grf_table, summarize_file, summarize_trial
from gaitopt.io._read import read_trial
from gaitopt.io.c3d import detect_lab_axes, read_c3d
from gaitopt.io.opensim import (
    ExternalForceSpec,
    IDSetup,
    IKCoordinateTask,
    IKMarkerTask,
    IKSetup,
    MeasuredLoad,
    Storage,
    plates_from_storage,
    read_external_loads,
    read_grf_mot,
    read_id_setup,
    read_ik_setup,
    read_storage,
    read_trc,
    storage_force_groups,
    trial_with_storage_plates,
    write_external_loads,
    write_storage,
    write_trc,
)
from gaitopt.io.trial import Event, ForcePlate, Provenance, Subject, Trial

__all__ = [
    "Trial",
    "ForcePlate",
    "Event",
    "Subject",
    "Provenance",
    "read_trial",
    "read_c3d",
    "detect_lab_axes",
    "export_opensim",
    "grf_table",
    "frame_rotation",
    "summarize_file",
    "summarize_trial",
    "Storage",
    "read_storage",
    "write_storage",
    "read_trc",
    "write_trc",
    "ExternalForceSpec",
    "read_external_loads",
    "write_external_loads",
    "IKMarkerTask",
    "IKCoordinateTask",
    "IKSetup",
    "IDSetup",
    "read_ik_setup",
    "read_id_setup",
    "MeasuredLoad",
    "read_grf_mot",
    "plates_from_storage",
    "storage_force_groups",
    "trial_with_storage_plates",
]
