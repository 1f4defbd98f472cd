"""Reconstruction layer: kinematics, contact forces and body parameters solved together.

Sits above :mod:`gaitopt.kinematics`, :mod:`gaitopt.grf` and :mod:`gaitopt.dynamics` (it uses their
public functions) and below :mod:`gaitopt.pipeline`.

- :func:`reconstruct` -- the dynamically consistent solve (see :mod:`gaitopt.reconstruct.consistent`).
- :class:`Reconstruction` -- its frozen result.
- :func:`write_consistent`, :func:`write_consistent_osim` -- its OpenSim files (and ``model_consistent.osim``).
"""

from gaitopt.reconstruct.consistent import (DEFAULT_COM_PRIOR_SD_M, DEFAULT_MASS_PRIOR_SD, DEFAULT_SEGMENT_PRIOR_SD, check_segment_masses,
                                            difference_operators, reconstruct)
from gaitopt.reconstruct.spline import SplineDerivatives
from gaitopt.reconstruct.io import consistent_summary, residual_stats, write_consistent, write_consistent_osim
from gaitopt.reconstruct.types import Reconstruction

__all__ = ["reconstruct", "check_segment_masses", "Reconstruction", "difference_operators", "SplineDerivatives", "write_consistent", "consistent_summary", "residual_stats", "write_consistent_osim",
           "DEFAULT_MASS_PRIOR_SD", "DEFAULT_COM_PRIOR_SD_M", "DEFAULT_SEGMENT_PRIOR_SD"]
