"""Sections 3.2-3.3 of the thesis: D-H leg chain, closed-form IK, recursive Newton-Euler.

Base frame B of the thesis: x along the walking direction (AP), y up (longitudinal), z to
the right (ML) -- the axes of OpenSim's ground. World points map to B through the heading
frame H of :func:`~gaitopt.baseline.thesis.joint_centres.progression_rotation`:
``p_B = (x_H, z_H, -y_H)`` (:func:`world_to_base`).

The chain (Tables 3.1 and 3.2, link transform eq. 3.21, Schilling's D-H convention) is three
prismatic joints bringing the hip to ``(x_h, y_h, z_h)`` (joints 1-3, along z, x, y of B),
three intersecting revolute joints at the hip (θ1 flexion/extension, θ2 abduction/adduction,
θ3 internal/external rotation), the knee hinge θ4 and, in section 3.3, the ankle θ5
(dorsi/plantarflexion) and θ6 (inversion/eversion); the foot is a rod of length ``L_f`` from
the ankle to the forefoot (the thesis places the ankle at the heel).

:func:`leg_inverse_kinematics` is the closed form of eq. 3.24-3.33 and 3.60-3.62;
:func:`recursive_newton_euler` is Algorithms 2 (outward: ω, α, linear accelerations) and 3
(inward: forces, moments, joint torques ``T_i = z · R^{i-1}_i τ_i``, eq. 3.51).

Sign of the external load: Algorithm 3 starts from ``f_{n+1} = GRF``, the force the last link
exerts on what lies beyond it.  With the measured GRF (the ground's force *on* the foot) that
is ``f_{n+1} = -GRF`` by Newton's third law, which is what this module uses (and what the
test against Drake's inverse dynamics confirms).  The load acts at the end of the chain: the
ankle in section 3.2 (no foot; the CoP moment arm is lost, as in the thesis) and, in section
3.3, at the CoP projected on the foot axis (``d_COP`` from the ankle, ``r_{10,c9} = [r_f - d_COP, 0, 0]``);
the free moment and the CoP's offset from the foot axis are ignored, as in the thesis.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gaitopt.baseline.hak import dh_transform  # the link transform T^{i-1}_i of eq. 3.21 (phi=theta, beta=alpha)
from gaitopt.baseline.thesis.joint_centres import progression_rotation
from gaitopt.baseline.thesis.planar2d import differentiate
from gaitopt.errors import MissingDataError
from gaitopt.frames import STANDARD_GRAVITY

__all__ = [
    "DHJoint",
    "LinkInertia",
    "leg_dh_table",
    "leg_links",
    "dh_transform",
    "dh_forward_kinematics",
    "leg_inverse_kinematics",
    "recursive_newton_euler",
    "world_to_base",
    "R_BH",
    "Leg3DLoads",
    "leg_inverse_dynamics_3d",
    "anatomical_signs",
]

R_BH = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""Heading frame H (x forward, y left, z up) -> thesis base frame B (x forward, y up, z right)."""


@dataclass(frozen=True)
class DHJoint:
    """One row of a D-H table (eq. 3.21): the variable replaces ``phi`` (revolute) or ``d`` (prismatic).

    Attributes
    ----------
    kind : {"R", "P"}
    phi, d, a, beta : float
        Joint angle (rad), joint distance (m), link length (m), link twist (rad).
    name : str
    """

    kind: str
    phi: float
    d: float
    a: float
    beta: float
    name: str = ""


@dataclass(frozen=True)
class LinkInertia:
    """Mass properties of link i in its D-H frame i.

    Attributes
    ----------
    mass_kg : float
    r_com : ndarray, shape (3,)
        ``r_{i,ci}``: from joint i (origin of frame i-1) to the link's CoM, expressed in frame i, m.
    inertia : ndarray, shape (3, 3)
        About the CoM, axes of frame i, kg·m².
    """

    mass_kg: float
    r_com: np.ndarray
    inertia: np.ndarray


def leg_dh_table(L_t: float, L_s: float, L_f: float | None = None) -> tuple:
    """D-H table of the leg: Table 3.1 (``L_f`` None, 7 joints) or Table 3.2 (9 joints).

    Parameters
    ----------
    L_t, L_s : float
        Thigh and shank length, m.
    L_f : float, optional
        Foot length (ankle -> forefoot), m.

    Returns
    -------
    tuple of DHJoint
    """
    h = 0.5 * np.pi
    rows = [
        DHJoint("P", h, 0.0, 0.0, h, "z_h"),
        DHJoint("P", h, 0.0, 0.0, h, "x_h"),
        DHJoint("P", h, 0.0, 0.0, h, "y_h"),
        DHJoint("R", 0.0, 0.0, 0.0, -h, "theta1_hip_flexion"),
        DHJoint("R", 0.0, 0.0, 0.0, -h, "theta2_hip_abduction"),
        DHJoint("R", 0.0, L_t, 0.0, -h, "theta3_hip_rotation"),
        DHJoint("R", 0.0, 0.0, L_s, 0.0, "theta4_knee"),
    ]
    if L_f is not None:
        rows += [DHJoint("R", 0.0, 0.0, 0.0, -h, "theta5_ankle_flexion"), DHJoint("R", 0.0, 0.0, L_f, h, "theta6_ankle_inversion")]
    return tuple(rows)


def leg_links(segments, *, with_foot: bool = True) -> tuple:
    """Link inertias of the thesis' chain: only thigh (link 6), shank (7) and foot (9) have mass.

    Thigh: ``r_{6,c6} = [0, -r_t, 0]``, inertia ``diag(I, I_long, I)``; shank:
    ``r_{7,c7} = [r_s, 0, 0]``, ``diag(I_long, I, I)``; foot: ``r_{9,c9} = [r_f, 0, 0]``,
    ``diag(I_long, I, I)`` (section 3.2-3.3).

    Parameters
    ----------
    segments : gaitopt.baseline.thesis.segments.SegmentSet
    with_foot : bool

    Returns
    -------
    tuple of LinkInertia, length 7 or 9
    """
    z3, Z = np.zeros(3), np.zeros((3, 3))
    th, sh, ft = segments.thigh, segments.shank, segments.foot
    links = [LinkInertia(0.0, z3, Z)] * 5
    links.append(LinkInertia(th.mass_kg, np.array([0.0, -th.com_m, 0.0]), np.diag([th.inertia_transverse, th.inertia_long, th.inertia_transverse])))
    links.append(LinkInertia(sh.mass_kg, np.array([sh.com_m, 0.0, 0.0]), np.diag([sh.inertia_long, sh.inertia_transverse, sh.inertia_transverse])))
    if with_foot:
        links.append(LinkInertia(0.0, z3, Z))
        links.append(LinkInertia(ft.mass_kg, np.array([ft.com_m, 0.0, 0.0]), np.diag([ft.inertia_long, ft.inertia_transverse, ft.inertia_transverse])))
    return tuple(links)


def _joint_params(table, q):
    q = np.atleast_2d(np.asarray(q, float))
    out = []
    for i, j in enumerate(table):
        if j.kind == "R":
            out.append((j.phi + q[:, i], np.full(len(q), j.d), j.a, j.beta))
        else:
            out.append((np.full(len(q), j.phi), j.d + q[:, i], j.a, j.beta))
    return out


def dh_forward_kinematics(table, q: np.ndarray) -> np.ndarray:
    """Frames ``T^0_i`` of the chain, i = 0..n.

    Parameters
    ----------
    table : sequence of DHJoint, length n
    q : ndarray, shape (T, n)
        Joint variables (m for prismatic, rad for revolute).

    Returns
    -------
    ndarray, shape (T, n + 1, 4, 4)
        ``[..., 0, :, :]`` is the identity; the origin of frame 6 is the knee, of frame 7 the
        ankle, of frame 9 the forefoot.
    """
    params = _joint_params(table, q)
    Tn = params[0][0].shape[0]
    out = np.empty((Tn, len(table) + 1, 4, 4))
    out[:, 0] = np.eye(4)
    for i, (phi, d, a, b) in enumerate(params):
        out[:, i + 1] = out[:, i] @ dh_transform(phi, d, a, b)
    return out


def _continuous_branch(a: np.ndarray, b: np.ndarray, alt_a, alt_b) -> np.ndarray:
    """Per frame, True where the alternative (alt_a(a), alt_b(b)) is closer to the previous choice."""
    use = np.zeros(len(a), bool)
    prev = None
    for i in range(len(a)):
        if not (np.isfinite(a[i]) and np.isfinite(b[i])):
            continue
        cand = [(a[i], b[i]), (alt_a(a[i]), alt_b(b[i]))]
        if prev is None:
            prev = cand[0]
            continue
        d = [abs(np.angle(np.exp(1j * (c[0] - prev[0])))) + abs(np.angle(np.exp(1j * (c[1] - prev[1])))) for c in cand]
        use[i] = d[1] < d[0]
        prev = cand[int(use[i])]
    return use


def leg_inverse_kinematics(
    p_hip,
    p_knee,
    p_ankle,
    p_forefoot=None,
    *,
    L_t: float,
    L_s: float,
    L_f: float | None = None,
    branch: str = "principal",
) -> np.ndarray:
    """Closed-form IK of the thesis (eq. 3.24-3.33, and 3.60-3.62 for the foot).

    Parameters
    ----------
    p_hip, p_knee, p_ankle : ndarray, shape (T, 3)
        Landmarks in the base frame B, m.
    p_forefoot : ndarray, shape (T, 3), optional
        Forefoot in B, m (section 3.3).
    L_t, L_s : float
        Thigh and shank lengths of the model, m (the data need not match exactly: the
        arcsine/arccosine arguments are clipped to [-1, 1]).
    L_f : float, optional
        Foot length, m (needed with ``p_forefoot``).
    branch : {"principal", "continuous"}
        ``"principal"`` (the thesis): θ4 = arcsin, θ6 = arcsin, so ``cos θ4, cos θ6 ≥ 0``. Near a
        straight knee (θ4 → -π/2) noise flips the solution to its twin (θ3 + π, -π - θ4) with a
        jump in θ3 and θ5; ``"continuous"`` (not in the thesis) picks, frame by frame, whichever
        of the two solutions of each arcsine is closer to the previous frame.

    Returns
    -------
    q : ndarray, shape (T, 7) or (T, 9)
        ``[z_h, x_h, y_h, θ1, θ2, θ3, θ4(, θ5, θ6)]``: θ2 ∈ [0, π] (arccos), θ4, θ6 ∈ [-π/2, π/2]
        (arcsin) with the principal branch, the others from atan2.
    """
    if branch not in ("principal", "continuous"):
        raise ValueError(f"branch must be 'principal' or 'continuous', got {branch!r}")
    xh, yh, zh = (np.asarray(p_hip, float)[:, k] for k in range(3))
    xk, yk, zk = (np.asarray(p_knee, float)[:, k] for k in range(3))
    xa, ya, za = (np.asarray(p_ankle, float)[:, k] for k in range(3))
    th2 = np.arccos(np.clip((zh - zk) / L_t, -1.0, 1.0))  # eq. 3.27
    s2, c2 = np.sin(th2), np.cos(th2)
    th1 = np.arctan2((yh - yk) / (L_t * s2), (xh - xk) / (L_t * s2))  # eq. 3.28
    s1, c1 = np.sin(th1), np.cos(th1)
    s4 = (xa * s2 * c1 + ya * s1 * s2 + za * c2 - xk * s2 * c1 - yk * s1 * s2 - zk * c2) / L_s  # eq. 3.32
    th4 = np.arcsin(np.clip(s4, -1.0, 1.0))
    c4 = np.cos(th4)
    s3c4 = ((yk - ya) * c1 + xa * s1 - xk * s1) / L_s  # eq. 3.33
    c3c4 = (xa * c1 * c2 + ya * s1 * c2 - za * s2 - xk * c1 * c2 - yk * s1 * c2 + zk * s2) / L_s
    th3 = np.arctan2(s3c4 / c4, c3c4 / c4)
    if branch == "continuous":
        alt = _continuous_branch(th3, th4, lambda a: a + np.pi, lambda b: -np.pi - b)
        th3 = np.where(alt, th3 + np.pi, th3)
        th4 = np.where(alt, -np.pi - th4, th4)
    cols = [zh, xh, yh, th1, th2, th3, th4]
    if p_forefoot is not None:
        if L_f is None:
            raise ValueError("leg_inverse_kinematics: L_f is required with p_forefoot")
        q7 = np.stack(cols, axis=1)
        T07 = dh_forward_kinematics(leg_dh_table(L_t, L_s), q7)[:, 7]
        # eq. 3.60: p_f = p_7 + R^0_7 Rz(θ5) Rx(-π/2) [L_f c6, L_f s6, 0]  =>  R^7_0 (p_f - p_7) / L_f = [c5 c6, s5 c6, -s6]
        u = np.einsum("tji,tj->ti", T07[:, :3, :3], np.asarray(p_forefoot, float) - T07[:, :3, 3]) / L_f
        th6 = np.arcsin(np.clip(-u[:, 2], -1.0, 1.0))  # eq. 3.61
        c6 = np.cos(th6)
        th5 = np.arctan2(u[:, 1] / c6, u[:, 0] / c6)  # eq. 3.62
        if branch == "continuous":
            alt = _continuous_branch(th5, th6, lambda a: a + np.pi, lambda b: np.pi - b)
            th5 = np.where(alt, th5 + np.pi, th5)
            th6 = np.where(alt, np.pi - th6, th6)
        cols += [th5, th6]
    return np.stack(cols, axis=1)


def _cross(a, b):
    return np.cross(a, b)


def recursive_newton_euler(
    table,
    links,
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
    *,
    f_load_B: np.ndarray | None = None,
    p_load: np.ndarray | None = None,
    gravity_B: np.ndarray | None = None,
) -> np.ndarray:
    """Algorithms 2 and 3 of the thesis: joint forces/torques of a D-H chain with a fixed base.

    Parameters
    ----------
    table : sequence of DHJoint, length n
    links : sequence of LinkInertia, length n
    q, qd, qdd : ndarray, shape (T, n)
    f_load_B : ndarray, shape (T, 3), optional
        External force applied *on the last link* (e.g. the GRF on the foot), base frame, N.
        Algorithm 3 starts from ``f_{n+1} = -f_load`` (module docstring). Default zero.
    p_load : ndarray, shape (T, 3) or (3,), optional
        Where it acts: vector from joint n (origin of frame n-1) to the point, in frame n, m.
        Default ``r_{n,n+1}`` (the origin of frame n, end of the chain).
    gravity_B : ndarray, shape (3,), optional
        Gravity in B, m/s²; default ``[0, -g, 0]`` (the thesis' G).

    Returns
    -------
    tau : ndarray, shape (T, n)
        Joint torques ``T_i`` (N·m, revolute) or forces (N, prismatic) applied by link i-1 on link i
        along/about ``Z^{i-1}``.
    """
    q, qd, qdd = (np.atleast_2d(np.asarray(a, float)) for a in (q, qd, qdd))
    Tn, n = q.shape
    G = np.array([0.0, -STANDARD_GRAVITY, 0.0]) if gravity_B is None else np.asarray(gravity_B, float)
    params = _joint_params(table, q)
    R = [dh_transform(*p)[:, :3, :3] for p in params]  # R^{i-1}_i, (T,3,3)
    r = [np.stack([np.full(Tn, p[2]), p[1] * np.sin(p[3]), p[1] * np.cos(p[3])], axis=1) for p in params]  # r_{i,i+1}
    ez = np.array([0.0, 0.0, 1.0])

    def tr(Ri, v):  # R^i_{i-1} v = Riᵀ v
        return np.einsum("tji,tj->ti", Ri, v)

    w = np.zeros((Tn, 3))
    al = np.zeros((Tn, 3))
    ae = np.zeros((Tn, 3))
    W, AL, AC = [], [], []
    R0 = np.broadcast_to(np.eye(3), (Tn, 3, 3)).copy()  # R^0_i
    R0s = []
    for i, j in enumerate(table):
        zqd, zqdd = ez * qd[:, i : i + 1], ez * qdd[:, i : i + 1]
        rc = np.broadcast_to(links[i].r_com, (Tn, 3))
        if j.kind == "R":
            w_new = tr(R[i], w + zqd)
            al_new = tr(R[i], al + _cross(w, zqd) + zqdd)
            base = tr(R[i], ae)
            ae_new = base + _cross(al_new, r[i]) + _cross(w_new, _cross(w_new, r[i]))
            ac = base + _cross(al_new, rc) + _cross(w_new, _cross(w_new, rc))
        else:
            w_new = tr(R[i], w)
            al_new = tr(R[i], al)
            base = tr(R[i], ae + zqdd) + 2.0 * _cross(w_new, tr(R[i], zqd))
            ae_new = base + _cross(al_new, r[i]) + _cross(w_new, _cross(w_new, r[i]))
            ac = base + _cross(al_new, rc) + _cross(w_new, _cross(w_new, rc))
        w, al, ae = w_new, al_new, ae_new
        R0 = R0 @ R[i]
        W.append(w), AL.append(al), AC.append(ac), R0s.append(R0)
    # Algorithm 3 (inward)
    f_next = np.zeros((Tn, 3)) if f_load_B is None else -tr(R0s[-1], np.asarray(f_load_B, float))
    p_next = r[-1] if p_load is None else np.broadcast_to(np.asarray(p_load, float), (Tn, 3))
    tau_next = np.zeros((Tn, 3))
    R_next = None
    out = np.zeros((Tn, n))
    for i in range(n - 1, -1, -1):
        L = links[i]
        rc = np.broadcast_to(L.r_com, (Tn, 3))
        if R_next is None:  # last link: f_{n+1} already in frame n
            f_in, t_in = f_next, tau_next
        else:
            f_in = np.einsum("tij,tj->ti", R_next, f_next)
            t_in = np.einsum("tij,tj->ti", R_next, tau_next)
        g_i = tr(R0s[i], np.broadcast_to(G, (Tn, 3)))
        f_i = f_in + L.mass_kg * AC[i] - L.mass_kg * g_i
        Iw = W[i] @ L.inertia.T
        tau_i = t_in + _cross(rc, f_i) - _cross(rc - p_next, f_in) + AL[i] @ L.inertia.T + _cross(W[i], Iw)
        vec = tau_i if table[i].kind == "R" else f_i
        out[:, i] = np.einsum("tij,tj->ti", R[i], vec)[:, 2]
        # the next (proximal) link sees this joint at r_{i-1,i}, from its own joint
        f_next, tau_next, R_next = f_i, tau_i, R[i]
        if i > 0:
            p_next = r[i - 1]
    return out


def world_to_base(p_W: np.ndarray, R_HW: np.ndarray) -> np.ndarray:
    """World points/vectors to the thesis' base frame B (x forward, y up, z right).

    Parameters
    ----------
    p_W : ndarray, shape (..., 3)
    R_HW : ndarray, shape (3, 3)

    Returns
    -------
    ndarray, shape (..., 3)
    """
    return np.asarray(p_W, float) @ (R_BH @ R_HW).T


ANATOMICAL = {  # (name, axis in B for the right side, for the left side)
    3: ("hip_flexion", (0, 0, 1), (0, 0, 1)),
    4: ("hip_adduction", (1, 0, 0), (-1, 0, 0)),
    5: ("hip_rotation", (0, 1, 0), (0, -1, 0)),
    6: ("knee_angle", (0, 0, 1), (0, 0, 1)),
    7: ("ankle_angle", (0, 0, 1), (0, 0, 1)),
    8: ("subtalar_angle", (1, 0, 0), (-1, 0, 0)),
}


def anatomical_signs(L_t: float, L_s: float, L_f: float | None, side: str) -> tuple[tuple, np.ndarray, np.ndarray]:
    """Map the D-H torques T4..T9 onto OpenSim-style anatomical coordinates.

    The D-H axes ``Z^{i-1}`` are evaluated at a standing pose (thigh and shank vertical with
    the knee flexed 5°, foot horizontal forward) and compared with OpenSim's gait2392 axes in
    B (flexion/knee/ankle about +z; right hip adduction and subtalar inversion about +x, right
    internal rotation about +y; left: x and y reversed).

    Parameters
    ----------
    L_t, L_s : float
    L_f : float or None
    side : {"r", "l"}

    Returns
    -------
    names : tuple of str
        e.g. ``("hip_flexion_r", ..., "subtalar_angle_r")``.
    signs : ndarray, shape (k,)
        ±1 multiplying T4.. to give the anatomical moment.
    alignment : ndarray, shape (k,)
        |cos| of the angle between D-H axis and anatomical axis at the standing pose.
    """
    k5 = np.radians(5.0)
    hip = np.array([[0.0, 1.0, 0.0]])
    knee = hip + L_t * np.array([[np.sin(k5 / 2), -np.cos(k5 / 2), 0.0]])
    ankle = knee + L_s * np.array([[-np.sin(k5 / 2), -np.cos(k5 / 2), 0.0]])
    ff = None if L_f is None else ankle + L_f * np.array([[1.0, 0.0, 0.0]])
    q = leg_inverse_kinematics(hip, knee, ankle, ff, L_t=L_t, L_s=L_s, L_f=L_f)
    table = leg_dh_table(L_t, L_s, L_f)
    T0 = dh_forward_kinematics(table, q)[0]
    names, signs, align = [], [], []
    for i in range(3, len(table)):
        nm, ax_r, ax_l = ANATOMICAL[i]
        z = T0[i, :3, 2]  # axis of joint i+1 is Z^{i}; joint index i (0-based) uses Z^{i}
        ax = np.array(ax_r if side == "r" else ax_l, float)
        d = float(z @ ax)
        names.append(f"{nm}_{side}")
        signs.append(1.0 if d >= 0 else -1.0)
        align.append(abs(d))
    return tuple(names), np.array(signs), np.array(align)


@dataclass(frozen=True)
class Leg3DLoads:
    """Result of :func:`leg_inverse_dynamics_3d` (sections 3.2-3.3).

    Attributes
    ----------
    times : ndarray, shape (T,)
    side : str
    dh_names : tuple of str, length n
    q, qd, qdd : ndarray, shape (T, n)
        D-H joint variables (m, rad) as fitted, and derivatives.
    q_measured : ndarray, shape (T, n)
        Closed-form IK before fitting.
    T_dh : ndarray, shape (T, n)
        Joint torques/forces about the D-H axes (N·m, N), Algorithm 3.
    coordinate_names : tuple of str
        Anatomical names of the revolute joints (``hip_flexion_<s>``, ...).
    tau : ndarray, shape (T, k)
        ``T_dh`` of the revolute joints with the signs of :func:`anatomical_signs`, N·m.
    axis_alignment : ndarray, shape (k,)
    method : str
    info : dict
    """

    times: np.ndarray
    side: str
    dh_names: tuple
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    q_measured: np.ndarray
    T_dh: np.ndarray
    coordinate_names: tuple
    tau: np.ndarray
    axis_alignment: np.ndarray
    method: str
    info: dict = field(default_factory=dict)


def leg_inverse_dynamics_3d(
    jc,
    grf,
    segments,
    *,
    side: str = "r",
    with_foot: bool = True,
    method: str = "fourier",
    max_frequency_hz: float = 6.0,
    R_HW: np.ndarray | None = None,
    frames: slice | None = None,
    load_point: str = "projected_cop",
    branch: str = "principal",
) -> Leg3DLoads:
    """Thesis sections 3.2 (``with_foot=False``) and 3.3: closed-form IK, fit, Newton-Euler.

    Parameters
    ----------
    jc : JointCentres
        Needs ``hip_<s>, knee_<s>, ankle_<s>`` (and ``forefoot_<s>`` with the foot).
    grf : gaitopt.grf.types.ContactLoads
        Loads on the feet on the same frames.
    segments : SegmentSet
        Lengths ``thigh.length_m`` (L_t), ``shank.length_m`` (L_s), ``foot.length_m`` (L_f,
        ankle -> forefoot), CoM distances and inertias.
    side : {"r", "l"}
    with_foot : bool
        Include the foot (section 3.3, default) or stop at the ankle (section 3.2).
    method : {"fourier", "butterworth"}
    max_frequency_hz : float
    R_HW : ndarray, shape (3, 3), optional
        Heading rotation (default from the hip's progression).
    frames : slice, optional
        Analysis window.
    load_point : {"projected_cop", "cop"}
        With the foot: apply the GRF at the CoP projected on the foot axis (``d_COP``, the
        thesis, default) or at the CoP itself (a diagnostic that removes that simplification).
    branch : {"principal", "continuous"}
        IK solution branch (:func:`leg_inverse_kinematics`; the thesis uses ``"principal"``).

    Returns
    -------
    Leg3DLoads
    """
    s = side
    need = [f"hip_{s}", f"knee_{s}", f"ankle_{s}"] + ([f"forefoot_{s}"] if with_foot else [])
    for nm in need:
        if not jc.has(nm):
            raise MissingDataError(f"leg_inverse_dynamics_3d: joint centres lack {nm!r}")
    if s not in grf.sides:
        raise MissingDataError(f"leg_inverse_dynamics_3d: ContactLoads has no side {s!r}")
    if R_HW is None:
        R_HW = progression_rotation(jc[f"hip_{s}"])
    T = len(jc.times)
    sl = frames if frames is not None else slice(0, T)
    t = jc.times[sl]
    P = {nm: world_to_base(jc[nm][sl], R_HW) for nm in need}
    L_t, L_s = segments.thigh.length_m, segments.shank.length_m
    L_f = segments.foot.length_m if with_foot else None
    qm = leg_inverse_kinematics(P[need[0]], P[need[1]], P[need[2]], P[need[3]] if with_foot else None, L_t=L_t, L_s=L_s, L_f=L_f,
                                branch=branch)
    for k in range(3, qm.shape[1]):
        ok = np.isfinite(qm[:, k])
        qm[ok, k] = np.unwrap(qm[ok, k])
    qs, qd, qdd = differentiate(t, qm, method=method, max_frequency_hz=max_frequency_hz)
    table = leg_dh_table(L_t, L_s, L_f)
    links = leg_links(segments, with_foot=with_foot)
    k = grf.sides.index(s)
    f_B = world_to_base(np.nan_to_num(grf.f_W[sl, k, :]), R_HW)
    p_load = None
    if with_foot:
        cop_B = world_to_base(grf.p_WCp[sl, k, :], R_HW)
        axis = P[need[3]] - P[need[2]]
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        if load_point == "projected_cop":
            d_cop = np.nan_to_num(np.sum((cop_B - P[need[2]]) * axis, axis=1))  # CoP projected on the foot axis
            p_load = np.stack([d_cop, np.zeros_like(d_cop), np.zeros_like(d_cop)], axis=1)
        elif load_point == "cop":
            T0 = dh_forward_kinematics(leg_dh_table(L_t, L_s, L_f), np.nan_to_num(qs))
            # vector from joint 9 (the model's ankle, origin of frame 8) to the CoP, in frame 9
            p_load = np.einsum("tji,tj->ti", T0[:, 9, :3, :3], np.nan_to_num(cop_B - T0[:, 8, :3, 3]))
        else:
            raise ValueError(f"load_point must be 'projected_cop' or 'cop', got {load_point!r}")
    good = np.all(np.isfinite(qs), axis=1)
    T_dh = np.full(qs.shape, np.nan)
    if good.any():
        T_dh[good] = recursive_newton_euler(table, links, qs[good], qd[good], qdd[good], f_load_B=f_B[good],
                                            p_load=None if p_load is None else p_load[good])
    names, signs, align = anatomical_signs(L_t, L_s, L_f, s)
    tau = T_dh[:, 3:] * signs

    def full(a):
        out = np.full((T,) + a.shape[1:], np.nan)
        out[sl] = a
        return out

    return Leg3DLoads(
        times=np.asarray(jc.times, float), side=s, dh_names=tuple(j.name for j in table),
        q=full(qs), qd=full(qd), qdd=full(qdd), q_measured=full(qm), T_dh=full(T_dh),
        coordinate_names=names, tau=full(tau), axis_alignment=align, method=method,
        info={"segments": segments.source, "with_foot": with_foot, "grf_source": grf.source, "load_point": load_point, "branch": branch},
    )
