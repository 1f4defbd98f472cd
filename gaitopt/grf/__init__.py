"""Ground reaction forces from kinematics.

Pipeline (each a plain function of its inputs)::

    w = required_wrench(model, kin)                  # (T, 6) total ground wrench about the CoM, world
    contacts = detect_contacts(model, kin)           # which sole points touch the floor
    loads = split_wrench(kin.times, w, com, contacts, body_weight_n=m*g)   # OSQP, whole trial
    # or, in one call:
    loads = estimate_grf(model, kin)                 # ContactLoads per foot: F, CoP, free moment, unmatched
    write_grf(loads, out_dir)                        # grf_estimated.mot + .xml for OpenSim

Baselines on the same frames: :func:`smooth_transition_grf` (Ren et al. 2008 style); measured loads as
the same ContactLoads through :func:`assign_plates_to_feet` / :func:`loads_from_plates` (force plates) and
:func:`measured_contact_loads` (an OpenSim GRF file), all in :mod:`gaitopt.grf.measured`.
"""

from gaitopt.grf.contact import (
    ContactState,
    contact_events,
    detect_contacts,
    estimate_ground_velocity,
    floor_height_from_plates,
    sole_points_from_markers,
    walking_speed,
    warn_if_no_contact,
)
from gaitopt.grf.io import grf_columns, grf_labels, write_grf, write_unmatched
from gaitopt.grf.measured import (assign_plates_to_feet, beside_plates, has_outline, loads_from_plates, measured_contact_loads,
                                  plate_timing_offset)
from gaitopt.grf.smooth_transition import smooth_transition_grf, smooth_transition_split
from gaitopt.grf.split import (
    DEFAULT_FRICTION,
    DEFAULT_SMOOTHNESS_TIME,
    DEFAULT_YAW_WEIGHT,
    estimate_grf,
    foot_loads_from_point_forces,
    matching_for,
    plate_wrench,
    smoothness_time_for,
    split_measured_wrench,
    split_wrench,
)
from gaitopt.grf.types import ContactLoads
from gaitopt.grf.wrench import floating_base_body, required_wrench, shift_wrench
from gaitopt.kinematics.trunk import trunk_coordinates, unobserved_trunk_coordinates, upright_trunk  # re-exported: the step lives in kinematics

__all__ = [
    "ContactLoads",
    "ContactState",
    "DEFAULT_FRICTION",
    "DEFAULT_SMOOTHNESS_TIME",
    "DEFAULT_YAW_WEIGHT",
    "assign_plates_to_feet",
    "beside_plates",
    "has_outline",
    "contact_events",
    "detect_contacts",
    "estimate_grf",
    "estimate_ground_velocity",
    "floating_base_body",
    "floor_height_from_plates",
    "foot_loads_from_point_forces",
    "loads_from_plates",
    "matching_for",
    "measured_contact_loads",
    "plate_timing_offset",
    "grf_columns",
    "grf_labels",
    "plate_wrench",
    "required_wrench",
    "shift_wrench",
    "smooth_transition_grf",
    "sole_points_from_markers",
    "smooth_transition_split",
    "smoothness_time_for",
    "split_measured_wrench",
    "split_wrench",
    "trunk_coordinates",
    "unobserved_trunk_coordinates",
    "upright_trunk",
    "walking_speed",
    "warn_if_no_contact",
    "write_grf",
    "write_unmatched",
]
