"""Total external (ground) wrench a motion requires, computed two independent ways with Drake.

The only external loads in walking are gravity and the ground, so the ground must supply

.. math::  W_{ground} = \\dot L - W_{gravity},

where ``L`` is the whole-body spatial momentum about a fixed world point.  :func:`required_wrench`
computes it

- ``method="momentum"``: body by body, ``d/dt`` of the spatial momentum from Drake's spatial
  accelerations (``CalcSpatialAccelerationsFromVdot``) and each body's spatial inertia
  (exact for the given ``q, q̇, q̈``, no numerical differentiation), minus the weight applied at the
  centre of mass;
- ``method="inverse-dynamics"``: the generalized forces on the six floating (pelvis) coordinates of
  Drake's inverse dynamics with gravity and no external loads, mapped to a spatial wrench through
  the pelvis' 6×6 spatial-velocity Jacobian with respect to those coordinates (virtual work:
  ``τ_float = J_floatᵀ W``; every body moves rigidly with the floating coordinates, so any body and
  point give the same map).

Both return ``[moment (3, N·m), force (3, N)]`` expressed in world W about a stated point.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from gaitopt.errors import ModelError

__all__ = ["required_wrench", "shift_wrench", "floating_base_body", "cop_from_wrench"]


def shift_wrench(w_W: np.ndarray, p_WA: np.ndarray, p_WB: np.ndarray) -> np.ndarray:
    """Re-express wrenches given about point A as wrenches about point B (same world frame).

    ``M_B = M_A + (p_A − p_B) × F``.

    Parameters
    ----------
    w_W : ndarray, shape (T, 6)
        ``[moment about A (N·m), force (N)]``, world frame.
    p_WA, p_WB : ndarray, shape (3,) or (T, 3)
        Old and new reference points, m, world frame.

    Returns
    -------
    ndarray, shape (T, 6)
    """
    w = np.array(w_W, dtype=float, copy=True)
    r = np.broadcast_to(np.asarray(p_WA, float) - np.asarray(p_WB, float), w[:, 3:].shape)
    w[:, :3] += np.cross(r, w[:, 3:])
    return w


def floating_base_body(model) -> str:
    """Name of the body carried by the model's floating (root) coordinates, e.g. ``"pelvis"``.

    Parameters
    ----------
    model : gaitopt.model.model.Model

    Returns
    -------
    str

    Raises
    ------
    gaitopt.errors.ModelError
        If the model does not declare six floating coordinates.
    """
    if len(model.floating_coordinates) != 6:
        raise ModelError(
            f"{model.source or model.name}: the GRF stage needs six floating (root) coordinates, "
            f"the model declares {len(model.floating_coordinates)} ({', '.join(model.floating_coordinates) or 'none'})"
        )
    return model.floating_base_body()


def _about_points(about, T: int, com: np.ndarray | None) -> np.ndarray:
    if isinstance(about, str):
        if about == "origin":
            return np.zeros((T, 3))
        if about == "com":
            return com
        raise ValueError(f"about must be 'com', 'origin' or an array of points, got {about!r}")
    p = np.asarray(about, dtype=float)
    if p.shape not in ((3,), (T, 3)):
        raise ValueError(f"about: expected shape (3,) or ({T}, 3), got {p.shape}")
    return np.broadcast_to(p, (T, 3)).copy()


def _momentum_rate_about_origin(model, q, qd, qdd) -> np.ndarray:
    """d/dt of the spatial momentum about the world origin, shape (T, 6), [N·m, N].

    Drake gives each body's pose, angular velocity and spatial acceleration frame by frame; the
    momentum rates are then evaluated for all frames and bodies at once, with the same operations
    as the body-by-body sum (bitwise equal to it): each body's rotation is stored as Drake returns
    it (column-major, so ``R @ c`` takes the same BLAS path), the CoM acceleration is
    ``a_Bo + (α × p + ω × (ω × p))`` as in Drake's ``SpatialAcceleration.Shift``, and the bodies are
    summed in order (not by numpy's pairwise reduction).
    """
    plant = model.plant
    q_d, v_d, a_d = model.drake_state(q, qd, qdd)
    # the model's own context (its masses and inertias, which a model from with_body_inertias changes: the plant's
    # defaults are another model's), cloned: the frames below are set on the copy
    ctx = model.set_coordinates(np.asarray(q, float).reshape(-1, model.nq)[0]).Clone()
    from pydrake.multibody.tree import BodyIndex

    world = plant.world_body().index()
    bodies = [plant.get_body(BodyIndex(i)) for i in range(plant.num_bodies()) if BodyIndex(i) != world]
    T = len(q_d)
    # Mass, CoM and central inertia per body depend on the model's parameters only, not on the state: once.
    massive, m, c, I_cm_B = [], [], [], []
    for b in bodies:
        M = b.CalcSpatialInertiaInBodyFrame(ctx)
        mass = M.get_mass()
        if mass == 0.0:
            continue
        I_Bo_B = M.CalcRotationalInertia().CopyToFullMatrix3()
        com = M.get_com()
        massive.append((b, int(b.index())))
        m.append(mass)
        c.append(com)
        I_cm_B.append(I_Bo_B - mass * (np.dot(com, com) * np.eye(3) - np.outer(com, com)))
    nb = len(massive)
    m, c, I_cm_B = np.array(m), np.array(c).reshape(nb, 3), np.array(I_cm_B).reshape(nb, 3, 3)
    R_BW = np.empty((T, nb, 3, 3))  # R_WB transposed: each R_WB column-major in memory, as Drake returns it
    p_WBo, w_WB, alpha_WB, a_WBo = (np.empty((T, nb, 3)) for _ in range(4))
    for t in range(T):
        plant.SetPositions(ctx, q_d[t])
        plant.SetVelocities(ctx, v_d[t])
        A = plant.CalcSpatialAccelerationsFromVdot(ctx, a_d[t])
        for k, (b, bi) in enumerate(massive):
            X = b.EvalPoseInWorld(ctx)
            R_BW[t, k] = X.rotation().matrix().T
            p_WBo[t, k] = X.translation()
            w_WB[t, k] = b.EvalSpatialVelocityInWorld(ctx).rotational()
            alpha_WB[t, k] = A[bi].rotational()
            a_WBo[t, k] = A[bi].translational()
    R = R_BW.swapaxes(-1, -2)
    p_BoBcm_W = (R @ c[None, :, :, None])[..., 0]
    a_cm = a_WBo + (np.cross(alpha_WB, p_BoBcm_W) + np.cross(w_WB, np.cross(w_WB, p_BoBcm_W)))
    I_cm_W = R @ I_cm_B[None] @ R.swapaxes(-1, -2)
    p_cm = p_WBo + p_BoBcm_W
    hdot_cm = (I_cm_W @ alpha_WB[..., None])[..., 0] + np.cross(w_WB, (I_cm_W @ w_WB[..., None])[..., 0])
    ma_cm = m[None, :, None] * a_cm
    moment = hdot_cm + np.cross(p_cm, ma_cm)
    out = np.zeros((T, 6))
    for k in range(nb):
        out[:, :3] += moment[:, k]
        out[:, 3:] += ma_cm[:, k]
    return out


def required_wrench(
    model,
    kin,
    *,
    method: Literal["momentum", "inverse-dynamics"] = "momentum",
    about: str | np.ndarray = "com",
) -> np.ndarray:
    """Total external wrench (ground on body) that the motion requires under gravity.

    Parameters
    ----------
    model : gaitopt.model.model.Model
        Must have six floating coordinates (for ``method="inverse-dynamics"``).
    kin : gaitopt.kinematics.types.Kinematics
        ``q, qd, qdd`` of shape (T, nq) in the model's coordinate order; ``kin.derivative_method``
        says how the derivatives were obtained.
    method : {"momentum", "inverse-dynamics"}
        Rate of change of spatial momentum minus gravity (default), or the floating-base
        generalized forces of inverse dynamics with no external loads.
    about : {"com", "origin"} or ndarray, shape (3,) or (T, 3)
        Point about which the moment is taken, world frame, m: the whole-body centre of mass at
        each frame (default), the world origin, or given points.

    Returns
    -------
    ndarray, shape (T, 6)
        ``[moment (3, N·m), force (3, N)]``, world frame, about ``about``.

    Raises
    ------
    gaitopt.errors.ModelError
        If the kinematics' coordinates are not the model's.
    """
    if tuple(kin.coordinate_names) != tuple(model.coordinate_names):
        raise ModelError(
            f"{model.source or model.name}: kinematics coordinates do not match the model's "
            f"(first differences: {[a for a, b in zip(kin.coordinate_names, model.coordinate_names) if a != b][:3]}); "
            "reorder with gaitopt.kinematics or load the matching model"
        )
    q, qd, qdd = np.asarray(kin.q, float), np.asarray(kin.qd, float), np.asarray(kin.qdd, float)
    T = len(q)
    com = model.com_position(q) if (isinstance(about, str) and about == "com") else None
    if method == "momentum":
        Ldot = _momentum_rate_about_origin(model, q, qd, qdd)
        if com is None:
            com = model.com_position(q)
        mg = model.total_mass * np.asarray(model.gravity_W, float)
        w_O = Ldot.copy()
        w_O[:, 3:] -= mg
        w_O[:, :3] -= np.cross(com, mg)
    elif method == "inverse-dynamics":
        w_O = _floating_generalized_forces_to_wrench(model, q, qd, qdd)
    else:
        raise ValueError(f"method must be 'momentum' or 'inverse-dynamics', got {method!r}")
    return shift_wrench(w_O, np.zeros(3), _about_points(about, T, com))


def _floating_generalized_forces_to_wrench(model, q, qd, qdd) -> np.ndarray:
    from pydrake.multibody.tree import JacobianWrtVariable

    tau = model.inverse_dynamics(q, qd, qdd)
    fi = np.array([model.coordinate_index(c) for c in model.floating_coordinates])
    body = model.plant.GetBodyByName(floating_base_body(model))
    frame = body.body_frame()
    W = model.plant.world_frame()
    out = np.empty((len(q), 6))
    for t in range(len(q)):
        ctx = model.set_coordinates(q[t])
        X = body.EvalPoseInWorld(ctx)
        p_BoO_B = X.rotation().matrix().T @ (-X.translation())
        Jd = model.plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, frame, p_BoO_B, W, W)
        J = (Jd @ model.drake_map_jacobian(q[t]))[:, fi]  # (6, 6): V_WO = J q̇_float
        out[t] = np.linalg.solve(J.T, tau[t, fi])
    return out


def cop_from_wrench(F: np.ndarray, M_O: np.ndarray, z0: float, *, min_force: float = 1.0):
    """Centre of pressure on the floor and free moment of a ground wrench.

    Parameters
    ----------
    F : ndarray, shape (T, 3)
        Force on the body, N, world frame.
    M_O : ndarray, shape (T, 3)
        Moment about the world origin, N·m, world frame.
    z0 : float
        Floor height, m.
    min_force : float
        Vertical force (N) below which the CoP is undefined (NaN) and the free moment 0.

    Returns
    -------
    p_WCp : ndarray, shape (T, 3)
        CoP on the plane z = z0, m; NaN where unloaded.
    tau : ndarray, shape (T,)
        Free moment about the vertical at the CoP, N·m.
    """
    F = np.asarray(F, dtype=float)
    M_O = np.asarray(M_O, dtype=float)
    T = len(F)
    p = np.full((T, 3), np.nan)
    tau = np.zeros(T)
    ok = F[:, 2] > min_force
    Fz = np.where(ok, F[:, 2], 1.0)
    px = (z0 * F[:, 0] - M_O[:, 1]) / Fz
    py = (M_O[:, 0] + z0 * F[:, 1]) / Fz
    p[ok, 0], p[ok, 1], p[ok, 2] = px[ok], py[ok], z0
    tau[ok] = (M_O[:, 2] - (px * F[:, 1] - py * F[:, 0]))[ok]
    return p, tau
