"""Inverse-dynamics results as OpenSim storage files.

:func:`write_id_storage` writes what OpenSim's ID tool writes (``inverse_dynamics.sto``): header
``Inverse Dynamics Generalized Forces`` / ``version=1`` / ``nRows`` / ``nColumns`` / ``inDegrees=no``,
then ``time`` and one ``<coordinate>_moment`` (N·m, rotational) or ``<coordinate>_force`` (N,
translational) column per coordinate.  The same file divided by body mass, the joint powers and the
pelvis residuals in world are written by :func:`write_id_storage` (``per_kg=True``),
:func:`write_power_storage` and :func:`write_residual_storage`.  All writes are atomic
(:func:`gaitopt.io.opensim.write_storage`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np

from gaitopt.dynamics.types import JointLoads
from gaitopt.io.opensim import write_storage

__all__ = ["id_column_labels", "write_id_storage", "write_power_storage", "write_residual_storage", "ID_STORAGE_NAME"]

ID_STORAGE_NAME = "Inverse Dynamics Generalized Forces"
"""First header line of OpenSim's generalized-force storage."""


def id_column_labels(coordinate_names: Sequence[str], units: Sequence[str], *, suffix: str = "") -> list[str]:
    """OpenSim ID column labels.

    Parameters
    ----------
    coordinate_names : sequence of str, length n
    units : sequence of {"rad", "m"}, length n
        Rotational coordinates get ``_moment``, translational ``_force``.
    suffix : str, keyword-only
        Appended to every label (default none).

    Returns
    -------
    list of str, length n
    """
    if len(coordinate_names) != len(units):
        raise ValueError("coordinate_names and units must have the same length")
    return [f"{c}_{'moment' if u == 'rad' else 'force'}{suffix}" for c, u in zip(coordinate_names, units)]


def _order(loads: JointLoads, column_order):
    if column_order is None:
        return list(range(len(loads.coordinate_names)))
    idx = {n: i for i, n in enumerate(loads.coordinate_names)}
    missing = [c for c in column_order if c not in idx]
    if missing:
        raise ValueError(f"column_order names coordinates the results do not have: {', '.join(missing)}")
    return [idx[c] for c in column_order]


def write_id_storage(
    path: str | os.PathLike,
    loads: JointLoads,
    units: Sequence[str],
    *,
    per_kg: bool = False,
    column_order: Sequence[str] | None = None,
) -> Path:
    """Write generalized forces as OpenSim's ID tool does.

    Parameters
    ----------
    path : str or path-like
        Output ``.sto``.
    loads : JointLoads
    units : sequence of {"rad", "m"}
        Unit of each coordinate of ``loads.coordinate_names`` (``Model.coordinate_units``).
    per_kg : bool, keyword-only
        Write ``tau_per_kg`` (N·m/kg, N/kg) instead of ``tau`` (default False); the header name says so.
    column_order : sequence of str, keyword-only, optional
        Coordinates in the order to write (e.g. an OpenSim reference file's order); default the
        results' order.

    Returns
    -------
    pathlib.Path
    """
    idx = _order(loads, column_order)
    labels = id_column_labels([loads.coordinate_names[i] for i in idx], [units[i] for i in idx])
    data = (loads.tau_per_kg if per_kg else loads.tau)[:, idx]
    name = ID_STORAGE_NAME + (" per kg of body mass" if per_kg else "")
    return write_storage(path, loads.times, labels, data, in_degrees=False, name=name, kind="mot")


def write_power_storage(path: str | os.PathLike, loads: JointLoads, *, column_order: Sequence[str] | None = None) -> Path:
    """Write joint powers ``tau * q̇`` (W), one ``<coordinate>_power`` column per coordinate.

    Parameters
    ----------
    path : str or path-like
    loads : JointLoads
    column_order : sequence of str, keyword-only, optional

    Returns
    -------
    pathlib.Path
    """
    idx = _order(loads, column_order)
    labels = [f"{loads.coordinate_names[i]}_power" for i in idx]
    return write_storage(path, loads.times, labels, loads.power[:, idx], in_degrees=False, name="Joint Powers", kind="mot")


def write_residual_storage(path: str | os.PathLike, loads: JointLoads) -> Path:
    """Write the pelvis residual wrench in world: ``residual_F{x,y,z}`` (N), ``residual_M{x,y,z}`` (N·m).

    The moment is about the pelvis origin; world axes are gaitopt's (Z up).

    Parameters
    ----------
    path : str or path-like
    loads : JointLoads

    Returns
    -------
    pathlib.Path
    """
    labels = [f"residual_F{a}" for a in "xyz"] + [f"residual_M{a}" for a in "xyz"]
    data = np.column_stack([loads.residual_force_W, loads.residual_moment_W])
    return write_storage(path, loads.times, labels, data, in_degrees=False, name="Pelvis Residuals (world, about pelvis origin)", kind="mot")
