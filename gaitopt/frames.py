"""Frames, the rotations between them, and the notation used everywhere in gaitopt.

Notation (Drake's monogram notation, see Drake's ``multibody_doxygen.h``):

- ``p_WM``: position of point M (e.g. a marker) measured from the origin of frame W,
  expressed in W. ``p_BM`` the same measured from and expressed in body frame B.
- ``R_WL``: rotation matrix taking vectors expressed in L to vectors expressed in W
  (``v_W = R_WL @ v_L``).  ``X_WB``: pose (rotation and translation) of B in W.
- ``R_WG``: from the ground frame G of a given OpenSim file to world (keyword of the GRF readers;
  :data:`R_WO` unless the file's ground is rotated).
- ``p_WCp``: centre of pressure in world; with it ``f_W`` the force at the CoP and ``free_moment`` the free
  moment about the world vertical (+z) there, a scalar per frame (N·m; per foot in
  :class:`gaitopt.grf.types.ContactLoads`, per plate in :class:`gaitopt.io.trial.ForcePlate`).
- ``tau_W``: a torque 3-vector (T, 3) expressed in W, N·m (``ExternalWrench``, the OpenSim
  ``ExternalForce`` loads); the free moment is its z component.
- ``p_WCom``: whole-body centre of mass in world (``a_WCom`` its acceleration); ``p_WQ`` a floor point
  under the active contacts.
- ``w_W``: a wrench ``[moment (N·m), force (N)]`` (T, 6) expressed in W, about the point its name or
  docstring gives.

Frames:

- **W**, the gaitopt world: Z up, gravity along -Z, X the main walking direction, Y to the
  left (right-handed). All arrays inside gaitopt are expressed in W unless the name says
  otherwise.
- **L**, a lab frame: the axes the file was recorded in (C3D files are often Z up, OpenSim
  files Y up). Readers convert L -> W once and record ``R_WL`` in the trial's provenance.
- **O**, the OpenSim ground frame: Y up, X forward, Z to the right. ``R_WO`` below.

Units inside gaitopt are SI: m, kg, s, rad, N, N·m. Conversion happens only in ``gaitopt.io``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["R_WO", "R_OW", "GRAVITY_W", "STANDARD_GRAVITY", "rotation_to_world", "apply_rotation", "cross3", "skew"]

STANDARD_GRAVITY = 9.80665
"""Standard acceleration of gravity, m/s²."""

GRAVITY_W = np.array([0.0, 0.0, -STANDARD_GRAVITY])
"""Gravity in the gaitopt world frame W, m/s²."""

# OpenSim ground O: X forward, Y up, Z right.  World W: X forward, Y left, Z up.
# x_W = x_O, y_W = -z_O, z_W = y_O  (a +90° rotation about X).
R_WO = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""Rotation taking OpenSim-ground-expressed vectors to world-expressed vectors."""
R_OW = R_WO.T
"""Rotation taking world-expressed vectors to OpenSim-ground-expressed vectors."""


def rotation_to_world(vertical_axis: str, forward_axis: str = "+x") -> np.ndarray:
    """Rotation ``R_WL`` for a lab frame L whose up and forward axes are given.

    Parameters
    ----------
    vertical_axis : str
        The lab axis that points up, e.g. ``"+z"``, ``"+y"``, ``"-z"``.
    forward_axis : str
        The lab axis along the main walking direction (default ``"+x"``). Must be
        perpendicular to ``vertical_axis``.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        ``R_WL`` such that ``v_W = R_WL @ v_L``.
    """

    def unit(spec: str) -> np.ndarray:
        spec = spec.strip().lower()
        if len(spec) == 1:
            spec = "+" + spec
        if len(spec) != 2 or spec[0] not in "+-" or spec[1] not in "xyz":
            raise ValueError(f"axis must look like '+x', '-z', got {spec!r}")
        e = np.zeros(3)
        e[" xyz".index(spec[1]) - 1] = 1.0 if spec[0] == "+" else -1.0
        return e

    z_L = unit(vertical_axis)
    x_L = unit(forward_axis)
    if abs(float(z_L @ x_L)) > 0.5:
        raise ValueError(f"forward axis {forward_axis!r} is parallel to vertical axis {vertical_axis!r}")
    y_L = np.cross(z_L, x_L)
    # Rows of R_WL are the world axes expressed in L.
    return np.vstack([x_L, y_L, z_L])


def apply_rotation(R_AB: np.ndarray, v_B: np.ndarray) -> np.ndarray:
    """Rotate time-first arrays of vectors: ``v_A[..., :] = R_AB @ v_B[..., :]``.

    Parameters
    ----------
    R_AB : numpy.ndarray, shape (3, 3)
    v_B : numpy.ndarray, shape (..., 3)
        NaN entries stay NaN.

    Returns
    -------
    numpy.ndarray, shape (..., 3)
    """
    return np.asarray(v_B, dtype=float) @ np.asarray(R_AB, dtype=float).T


def cross3(a, b) -> np.ndarray:
    """``numpy.cross`` of two 3-vectors: the same products and differences (bitwise equal), without its per-call
    axis handling (about 10x faster; for loops over frames and bodies).

    Parameters
    ----------
    a, b : array_like, shape (3,)

    Returns
    -------
    ndarray, shape (3,)
        ``a × b``.
    """
    a0, a1, a2 = (float(c) for c in a)
    b0, b1, b2 = (float(c) for c in b)
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def skew(v) -> np.ndarray:
    """Cross-product matrices ``[v]×`` of vectors: ``skew(a) @ b = a × b``.

    Parameters
    ----------
    v : array_like, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S
