"""Write estimated ground reaction loads in OpenSim's ExternalLoads form.

``grf_estimated.mot`` has, per foot side ``s`` (``r``, ``l``), the columns
``ground_force_s_vx/vy/vz`` (N), ``ground_force_s_px/py/pz`` (m, the CoP) and
``ground_torque_s_x/y/z`` (N·m, the free moment about the vertical at the CoP), all expressed in the
OpenSim ground frame O (Y up; converted from the gaitopt world with :data:`gaitopt.frames.R_OW`).
Unloaded frames have zero force and torque and a CoP of zero (OpenSim needs numbers there; a zero force
makes the point irrelevant).  The matching ``.xml`` applies each side's load to its foot body
(``calcn_r`` / ``calcn_l``), force and point expressed in ground, so OpenSim's own ID tool reads them.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from gaitopt.frames import R_OW, apply_rotation
from gaitopt.io.opensim import ExternalForceSpec, write_external_loads, write_storage

__all__ = ["grf_columns", "write_grf", "grf_labels", "write_unmatched"]


def grf_labels(side: str) -> list:
    """Column labels of one side, in file order (9 labels).

    Parameters
    ----------
    side : str
        ``"r"`` or ``"l"``.

    Returns
    -------
    list of str
    """
    return [f"ground_force_{side}_v{c}" for c in "xyz"] + [f"ground_force_{side}_p{c}" for c in "xyz"] + [f"ground_torque_{side}_{c}" for c in "xyz"]


def grf_columns(loads) -> tuple:
    """Labels and data of the OpenSim GRF storage for :class:`~gaitopt.grf.types.ContactLoads`.

    Parameters
    ----------
    loads : gaitopt.grf.types.ContactLoads

    Returns
    -------
    labels : list of str, length 9·F
    data : ndarray, shape (T, 9·F)
        N, m, N·m in OpenSim ground (Y up).
    """
    labels, cols = [], []
    T = len(loads.times)
    for k, side in enumerate(loads.sides):
        f = np.nan_to_num(np.asarray(loads.f_W[:, k], float))
        p = np.asarray(loads.p_WCp[:, k], float)
        loaded = np.all(np.isfinite(p), axis=1)
        p = np.where(loaded[:, None], p, 0.0)
        f = np.where(loaded[:, None], f, 0.0)
        tau = np.zeros((T, 3))
        tau[:, 2] = np.where(loaded, np.nan_to_num(np.asarray(loads.free_moment[:, k], float)), 0.0)
        labels += grf_labels(side)
        cols += [apply_rotation(R_OW, f), apply_rotation(R_OW, p), apply_rotation(R_OW, tau)]
    return labels, np.concatenate(cols, axis=1) if cols else np.zeros((T, 0))


def write_grf(loads, out_dir: str | os.PathLike, *, stem: str = "grf_estimated") -> tuple:
    """Write ``<stem>.mot`` and ``<stem>.xml`` (ExternalLoads) for OpenSim, atomically.

    Parameters
    ----------
    loads : gaitopt.grf.types.ContactLoads
    out_dir : str or path-like
        Folder (created if needed).
    stem : str
        File name without extension (default ``"grf_estimated"``).

    Returns
    -------
    (pathlib.Path, pathlib.Path)
        The storage and the ExternalLoads file.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    labels, data = grf_columns(loads)
    mot = write_storage(out / f"{stem}.mot", loads.times, labels, data, in_degrees=False, name=stem, kind="mot")
    specs = [
        ExternalForceSpec(
            name={"r": "right", "l": "left"}.get(side, side),
            applied_to_body=body,
            force_expressed_in_body="ground",
            point_expressed_in_body="ground",
            force_identifier=f"ground_force_{side}_v",
            point_identifier=f"ground_force_{side}_p",
            torque_identifier=f"ground_torque_{side}_",
        )
        for side, body in zip(loads.sides, loads.bodies)
    ]
    xml = write_external_loads(out / f"{stem}.xml", specs, data_file=mot.name, name=stem)
    return mot, xml


def write_unmatched(loads, path: str | os.PathLike) -> Path:
    """Write the unmatched wrench (what the contacts could not produce) as an OpenSim storage, atomically.

    Columns ``unmatched_force_x/y/z`` (N) and ``unmatched_moment_x/y/z`` (N·m, about the whole-body CoM),
    OpenSim ground frame (Y up).

    Parameters
    ----------
    loads : gaitopt.grf.types.ContactLoads
        With ``unmatched_W`` (T, 6).
    path : str or path-like

    Returns
    -------
    pathlib.Path

    Raises
    ------
    ValueError
        If ``loads.unmatched_W`` is None (measured loads).
    """
    if loads.unmatched_W is None:
        raise ValueError("write_unmatched: these loads carry no unmatched wrench (measured loads)")
    u = np.asarray(loads.unmatched_W, float)
    data = np.concatenate([apply_rotation(R_OW, u[:, 3:]), apply_rotation(R_OW, u[:, :3])], axis=1)
    labels = [f"unmatched_force_{c}" for c in "xyz"] + [f"unmatched_moment_{c}" for c in "xyz"]
    return write_storage(path, loads.times, labels, data, in_degrees=False, name="unmatched ground wrench (ground frame, moments about the CoM)", kind="sto")
