"""The trunk the markers do not see: held upright, a kinematics step between IK and the ground wrench.

With a lower-body marker set (Plug-in Gait lower body, Helen Hayes) the IK cannot resolve the lumbar
joint and holds it at its default (``kin.info["locked_coordinates"]``), so the trunk - about half the body
mass, its centre of mass ~0.3 m above the hip joints - turns rigidly with the pelvis.  In walking the
thorax does not follow the pelvis: it is stabilised in space, its frontal and transverse rotations are
smaller than the pelvis' and in counter-phase (pelvis-thorax counter-rotation; e.g. Crosbie, Vachalathiti &
Smith 1997, Gait Posture 5:6-12; Thorstensson et al. 1984).  A trunk locked to the pelvis therefore
swings its mass with every pelvic obliquity and rotation oscillation, and its acceleration, multiplied by
half the body mass, enters the whole-body wrench the ground must supply.

:func:`upright_trunk` returns kinematics in which the locked trunk coordinates counter-rotate the pelvis so
that the trunk keeps its mean world orientation: the limit of full trunk stabilisation, one physical
assumption with no parameter.  :func:`unobserved_trunk_coordinates` says when it applies: only when every
coordinate between the floating base and the heaviest body is locked by the IK (no trunk markers);
a model with trunk markers (OpenSim gait2392 / subject01, any full-body marker set) is left as it is.

Calibration needs the static version of the same assumption: :func:`upright_trunk_values` gives the
constant values of the locked trunk coordinates that make the trunk's long axis vertical on average, so
the calibrated model's locked trunk is not reclined with the pelvis frame.  The trunk is
:func:`trunk_body` (the heaviest body other than the floating base) and its chain to the floating base
:func:`trunk_coordinates`: no body or coordinate name is assumed.

Which axis is "vertical on average" (session 8, not the default)
-----------------------------------------------------------------
Walking studies report the trunk angle of the *thorax* as the markers define it (Plug-in Gait: from
mid(T10, xiphoid) to mid(C7, jugular notch)), either to the vertical ("global") or to the pelvis.  Chung,
Park, Lee, Kong & Lee (2010, J NeuroEng Rehabil 7:9; 20 adults, 1.2 m/s self-selected): thorax tilt mean
-0.2 ± 3.6° to the vertical (sd between subjects; range over the cycle 4.0°), -10.2 ± 5.5° to the pelvis -
so vertical on average, the pelvis-relative angle being the pelvis' own anterior tilt.  Thorstensson et al.
(1984, Acta Physiol Scand 121:9-22) and Krebs et al. (1992, Phys Ther 72:505-514) are cited for a forward
inclination that grows with speed (walking to running); their text was not available to this session, so
neither their numbers nor a speed law are used here.  Leteneur et al. (2009, Clin Biomech 24:190-195) split 25
men into natural forward and backward leaners: the sign of the mean lean differs between healthy subjects.
On the shared trials with thorax markers (``trial.marker`` C7/T10/CLAV/STRN, lean toward the pelvis'
walking direction): Vicon_analysis -4.4 ± 1.3° at 1.15 m/s, walking2 +4.0 ± 0.8° at 1.66 m/s - both within
1.2 sd of Chung's mean, and forward at the faster speed.

The model's trunk long axis is not that thorax axis: on the shipped humanoid the Plug-in Gait thorax
(:func:`thorax_axis`, from the shipped placements) lies 5.0° behind the torso frame's y axis, so a thorax
vertical on average puts the torso frame 5° forward and its centre of mass 0.32 m x sin 5° = 28 mm forward
of the long-axis-vertical trunk (the brief's Vicon_analysis torso, fitted to its trunk markers, leans
2.8°).  ``upright_trunk_values(..., axis_B=thorax_axis(model))`` does that; with it (in calibration, trials
without trunk markers; Vicon_analysis unchanged, it has them):

- the plates' CoM relative to the model's (``studies/split_diagnosis.py``): PiG_Motion3_FF +20 -> +9 mm,
  gait-pig +27 -> +16 mm; the consistent solve with plates (``consistency_study.py --c3d --skip-main``)
  puts the trunk CoM offset at 21 -> -1 mm (PiG) and 39 -> 18 mm (gait-pig), its residual moment before
  the solve 2.97 -> 2.67 and 3.12 -> 2.76 %, every with-plates target still met;
- the single-support ZMP with the plates' force: 31 -> 25 mm (PiG), 33 -> 26 mm (gait-pig);
- but the held-out split (``consistency_study.py --c3d --no-plates --skip-main``): median vertical 5.9 ->
  6.3 %BW, worst window 13.0 -> 12.5, AP 3.3 -> 3.2, ML 1.8 -> 1.8, CoP 33.1 -> 31.6 mm; ``grf_study.py``
  rows PiG_Motion3_FF vertical r/l 5.73 / 6.50 -> 6.22 / 7.00 %BW (AP 3.36 / 3.30 -> 3.23 / 3.12),
  gait-pig left AP 3.61 -> 3.69, CoP 36.2 -> 39.2 mm.  The vertical loss is in double support
  (PiG: the leading foot, whose contact the estimate opens 30-40 ms early, +1.9 -> +3.3 %BW mean error at
  loading; the trailing foot -4.2 -> -5.7): a forward CoM moves double-support load to the leading foot.
  The CoM is then nearer the plates', and the error it had been cancelling (contact timing, the split's
  double-support sharing) shows.  So the long axis stays the default until those are fixed.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from pydrake.multibody.tree import BodyIndex, JacobianWrtVariable, JointIndex

__all__ = ["thorax_axis", "trunk_body", "trunk_coordinates", "unobserved_trunk_coordinates", "upright_trunk", "upright_trunk_values"]

_THORAX_TOP = ("C7", "CLAV")  # Plug-in Gait thorax: long axis from mid(T10, STRN) to mid(C7, CLAV)
_THORAX_BOTTOM = ("T10", "STRN")


def trunk_body(model) -> str:
    """Name of the heaviest body other than the floating base (the trunk of a humanoid).

    Parameters
    ----------
    model : gaitopt.model.model.Model

    Returns
    -------
    str
    """
    plant = model.plant
    base = model.floating_base_body()
    best, mbest = None, -1.0
    for i in range(plant.num_bodies()):
        b = plant.get_body(BodyIndex(i))
        if b.index() == plant.world_body().index() or b.name() == base:
            continue
        m = model.body_inertia(b.name())[0]  # the model's own masses (with_body_inertias may change them)
        if m > mbest:
            best, mbest = b.name(), m
    return best


def thorax_axis(model, *, long_axis: int = 1):
    """Unit direction of the thorax long axis in the trunk body's frame, as gait analysis measures it.

    The Plug-in Gait thorax (the definition of the trunk angles that walking studies report) runs from the
    midpoint of T10 and the xiphoid (STRN) to the midpoint of C7 and the jugular notch (CLAV).  Its
    direction in :func:`trunk_body` is taken from the model's own markers of those names on that body, else
    from the shipped Plug-in Gait placements (:func:`gaitopt.model.markersets.marker_set`) when they are on a
    body of that name; else the body's ``long_axis``.  On the shipped humanoid the thorax axis is tilted
    5.0° backward of the torso frame's y axis (the sternum leans forward less than the spine's landmarks), so
    a thorax held vertical puts the torso frame 5° forward of vertical.

    Parameters
    ----------
    model : gaitopt.model.model.Model
    long_axis : int
        Index (0, 1, 2) of the trunk's long axis in its body frame, the fallback.

    Returns
    -------
    ndarray, shape (3,)
    """
    from gaitopt.model.markersets import marker_set

    body = trunk_body(model)
    own = {m.name: np.asarray(m.p_BM, float) for m in model.markers if m.body == body}
    need = _THORAX_TOP + _THORAX_BOTTOM
    if not all(n in own for n in need):
        own = {m.name: np.asarray(m.p_BM, float) for m in marker_set("plugin_gait") if m.body == body}
    if all(n in own for n in need):
        a = 0.5 * (own[_THORAX_TOP[0]] + own[_THORAX_TOP[1]]) - 0.5 * (own[_THORAX_BOTTOM[0]] + own[_THORAX_BOTTOM[1]])
        if np.linalg.norm(a) > 1e-6:
            return a / np.linalg.norm(a)
    return np.eye(3)[long_axis]


def _chain_coordinates(model, body_name: str) -> list:
    """Indices of the model coordinates on the joints between the floating base body and ``body_name``."""
    plant = model.plant
    by_child = {}
    for i, c in enumerate(model.coordinates):
        j = plant.GetJointByName(c.joint)
        by_child.setdefault(int(j.child_body().index()), []).append(i)
    base = plant.GetBodyByName(model.floating_base_body()).index()
    out, b = [], plant.GetBodyByName(body_name)
    # Walk up the tree through the Drake joints whose child is the current body.
    joint_of_child = {}
    for k in range(plant.num_joints()):
        j = plant.get_joint(JointIndex(k))
        joint_of_child[int(j.child_body().index())] = j
    while b.index() != base:
        j = joint_of_child.get(int(b.index()))
        if j is None:  # not below the floating base
            return []
        out += by_child.get(int(b.index()), [])
        b = j.parent_body()
    return sorted(out)


def trunk_coordinates(model) -> tuple:
    """Names of the coordinates on the joints between the floating base body and :func:`trunk_body`.

    Parameters
    ----------
    model : gaitopt.model.model.Model

    Returns
    -------
    tuple of str
        E.g. ``("lumbar_extension", "lumbar_bending", "lumbar_rotation")`` for the shipped humanoid.
    """
    return tuple(model.coordinate_names[i] for i in _chain_coordinates(model, trunk_body(model)))


def unobserved_trunk_coordinates(model, kin) -> tuple:
    """Coordinates between the floating base and the trunk, when the IK held every one of them locked.

    Parameters
    ----------
    model : gaitopt.model.model.Model
    kin : gaitopt.kinematics.types.Kinematics
        ``kin.info["locked_coordinates"]``: the coordinates the IK held at their default.  Kinematics
        read from a file do not say; then the model's locked coordinates (OpenSim ``locked`` flags and
        a calibrated model's ``metadata["locked_coordinates"]``) count, if constant over the trial.

    Returns
    -------
    tuple of str
        Empty when the markers resolve any of them (or nothing says they were locked).
    """
    info = kin.info or {}
    if "locked_coordinates" in info:
        locked = set(info.get("locked_coordinates") or ())
    else:
        held = {c.name for c in model.coordinates if c.locked} | set(model.metadata.get("locked_coordinates", ()) or ())
        q = np.asarray(kin.q, float)
        locked = {n for n in held if n in model.coordinate_names and np.ptp(q[:, model.coordinate_index(n)]) < 1e-9}
    if not locked or len(model.floating_coordinates) != 6:
        return ()
    names = trunk_coordinates(model)
    if not names or not all(n in locked for n in names):
        return ()
    return names


def _mean_rotation(R: np.ndarray) -> np.ndarray:
    """Chordal mean of rotation matrices (T, 3, 3): the rotation closest to their average."""
    U, _, Vt = np.linalg.svd(R.mean(axis=0))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def _vee_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix (3, 3)."""
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    th = np.arccos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return 0.5 * v if th < 1e-8 else th / (2.0 * np.sin(th)) * v


def upright_trunk(model, kin, *, coordinates=None, iterations: int = 6):
    """Kinematics whose (locked) trunk coordinates keep the trunk at its mean world orientation.

    Parameters
    ----------
    model : gaitopt.model.model.Model
    kin : gaitopt.kinematics.types.Kinematics
    coordinates : sequence of str, optional
        Trunk coordinates to drive; default :func:`unobserved_trunk_coordinates` ``(model, kin)``.
        When empty, ``kin`` is returned unchanged.
    iterations : int
        Gauss-Newton iterations per frame on the trunk orientation (converges in 2-3).

    Returns
    -------
    gaitopt.kinematics.types.Kinematics
        Same times and other coordinates; the trunk coordinates' ``q`` solve ``R_WT(q) = R̄_WT`` (mean
        orientation of the trunk in the input), ``qd`` makes the trunk's angular velocity zero
        (``J_trunk q̇_trunk = −J_rest q̇_rest``, Drake's angular-velocity Jacobian) and ``qdd`` is the
        central difference of ``qd``.  ``info["trunk"]`` records the change.
    """
    names = tuple(unobserved_trunk_coordinates(model, kin) if coordinates is None else coordinates)
    if not names:
        return kin
    idx = np.array([model.coordinate_index(n) for n in names])
    rest = np.setdiff1d(np.arange(len(model.coordinate_names)), idx)
    plant = model.plant
    body = plant.GetBodyByName(trunk_body(model))
    W = plant.world_frame()
    q = np.array(kin.q, float, copy=True)
    qd = np.array(kin.qd, float, copy=True)
    T = len(q)
    R_in = np.empty((T, 3, 3))
    for t in range(T):
        R_in[t] = body.EvalPoseInWorld(model.set_coordinates(q[t])).rotation().matrix()
    R_bar = _mean_rotation(R_in)

    def jac(qt):
        ctx = model.set_coordinates(qt)
        J = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, body.body_frame(), np.zeros(3), W, W)
        return (J @ model.drake_map_jacobian(qt))[:3], body.EvalPoseInWorld(ctx).rotation().matrix()

    for t in range(T):
        for _ in range(iterations):
            Jw, R = jac(q[t])
            e = _vee_log(R_bar @ R.T)  # world-frame rotation still to apply
            q[t, idx] += np.linalg.lstsq(Jw[:, idx], e, rcond=None)[0]
            if np.linalg.norm(e) < 1e-10:
                break
        Jw, _ = jac(q[t])
        qd[t, idx] = -np.linalg.lstsq(Jw[:, idx], Jw[:, rest] @ qd[t, rest], rcond=None)[0]
    qdd = np.array(kin.qdd, float, copy=True)
    qdd[:, idx] = np.gradient(qd[:, idx], np.asarray(kin.times, float), axis=0)
    info = dict(kin.info or {})
    info["trunk"] = {"held": "mean world orientation", "coordinates": list(names), "body": body.name(),
                     "input_trunk_rotation_rms_deg": float(np.degrees(np.sqrt(np.mean([np.sum(_vee_log(R_bar @ r.T) ** 2) for r in R_in]))))}
    return replace(kin, q=q, qd=qd, qdd=qdd, info=info)


def upright_trunk_values(model, q, locked, *, marker_bodies, long_axis: int = 1, axis_B=None, lean: float = 0.0,
                         forward_axis: int = 0, iterations: int = 8) -> dict:
    """Constant values of the locked trunk coordinates that make the trunk's long axis (or ``axis_B``) vertical on average.

    For calibration, when no marker is on the trunk (otherwise the fit already placed it).  The mean
    world-up direction in the floating base's frame over (up to 12 of) the frames ``q`` is found, and
    the locked trunk coordinates that tilt the trunk's long axis are solved (Gauss-Newton, finite
    differences, clipped to the coordinate ranges) so that the long axis points along it.  A trunk
    coordinate that turns the trunk about its own long axis (lumbar rotation) cannot tilt it and keeps
    its default.  Walking trunks lean only a few degrees from vertical; the pelvis frame of the shipped
    model is 10-15° reclined in walking, and a trunk locked at zero lumbar angles would follow it,
    shifting the centre of mass backwards.

    Parameters
    ----------
    model : gaitopt.model.model.Model
    q : ndarray, shape (F, nq)
        Fitted frames (rad, m).
    locked : collection of str
        Coordinates held locked; only trunk coordinates among them are set.
    marker_bodies : collection of str
        Bodies carrying markers; nothing is done when the trunk is one of them.
    long_axis : int
        Index (0, 1, 2 = x, y, z) of the trunk's long axis in its body frame (y in OpenSim-style models).
    axis_B : array_like, shape (3,), optional
        The trunk axis to hold vertical (plus ``lean``), in the trunk body's frame; default the
        ``long_axis``.  :func:`thorax_axis` gives the thorax axis walking studies measure (see the module
        docstring for what it changes).
    lean : float
        Forward tilt (rad) of ``axis_B`` from the mean vertical, toward the floating base's
        ``forward_axis`` levelled in the world; default 0 (Chung et al. 2010: thorax -0.2 ± 3.6°).
    forward_axis : int
        Index of the floating base's forward axis in its body frame (x in OpenSim-style models); used only
        when ``lean`` is not 0.
    iterations : int
        Gauss-Newton iterations (converges in 3-4).

    Returns
    -------
    dict
        Coordinate name -> value (rad); empty when nothing applies.
    """
    if len(model.floating_coordinates) != 6:
        return {}
    body = trunk_body(model)
    parent = model.floating_base_body()
    candidates = [c for c in trunk_coordinates(model) if c in locked]
    if not candidates or body in marker_bodies:
        return {}
    q = np.asarray(q, float)
    frames = q[np.linspace(0, len(q) - 1, min(len(q), 12)).round().astype(int)]
    a_B = np.eye(3)[long_axis] if axis_B is None else np.asarray(axis_B, float) / np.linalg.norm(axis_B)
    up_P, fwd_P = np.zeros(3), np.zeros(3)
    for qf in frames:
        R_WP = model.body_pose(qf, parent)[:3, :3]
        up_P += R_WP.T @ np.array([0.0, 0.0, 1.0])
        fwd_P += R_WP.T @ np.r_[R_WP[:2, forward_axis], 0.0]  # the base's forward axis, level in the world
    up_P /= np.linalg.norm(up_P)
    fwd_P -= (fwd_P @ up_P) * up_P
    if lean and np.linalg.norm(fwd_P) > 1e-9:
        up_P = np.cos(lean) * up_P + np.sin(lean) * fwd_P / np.linalg.norm(fwd_P)
    q0 = frames[len(frames) // 2].copy()

    def axis_of(idx, a=a_B):
        def axis(x):
            qq = q0.copy()
            qq[idx] = x
            R_WP = model.body_pose(qq, parent)[:3, :3]
            R_WT = model.body_pose(qq, body)[:3, :3]
            return R_WP.T @ R_WT @ a
        return axis

    # Keep the coordinates that tilt the long axis (a rotation about it leaves it unchanged).
    e_long = np.eye(3)[long_axis]
    a0 = axis_of([model.coordinate_index(c) for c in candidates], e_long)(q0[[model.coordinate_index(c) for c in candidates]])
    names = []
    for c in candidates:
        k = model.coordinate_index(c)
        if np.linalg.norm(axis_of([k], e_long)(q0[[k]] + 1e-6) - a0) > 1e-9:
            names.append(c)
    if not names:
        return {}
    idx = [model.coordinate_index(c) for c in names]
    axis = axis_of(idx)
    x = np.zeros(len(idx))
    for _ in range(iterations):
        r = axis(x) - up_P
        J = np.column_stack([(axis(x + 1e-6 * e) - axis(x)) / 1e-6 for e in np.eye(len(idx))])
        dx = np.linalg.lstsq(J, -r, rcond=None)[0]
        x = np.clip(x + dx, model.lower[idx], model.upper[idx])
        if np.abs(dx).max() < 1e-9:
            break
    return {c: float(v) for c, v in zip(names, x)}
