"""Sections 3.4-3.5 of the thesis: ground reaction forces without force plates.

**2D whole-body Lagrangian with contact multipliers + ZMP** (section 3.4, eq. 3.64-3.101).
Nine DoF ``q = [x1, y1, θ1..θ7]`` (trunk+pelvis CoM and the absolute angles of trunk, right/left
thigh, shank and foot, measured from the horizontal, x forward and y up).  The CoM positions
are eq. 3.73-3.84; the equations of motion ``d/dt ∂L/∂q̇ - ∂L/∂q = 0`` of eq. 3.85-3.88 are

    Σ_i m_i (∂p_i/∂q)ᵀ (p̈_i + g ŷ) + Σ_i MI_i θ̈_i ∂θ_i/∂q = B τ + (∂h/∂q)ᵀ λ        (9 rows)

with the six joint torques ``τ2..τ7`` (``W_ext`` of eq. 3.88: τ_k acts on link k from its parent,
counter-clockwise) and four contact multipliers ``λ = [λ_n1, λ_n2, λ_t1, λ_t2]`` (normal along
+y, tangential along +x).  The ZMP equation (eq. 3.98-3.99, ZMP = ground projection of the CoM)
is the tenth row::

    Σ_k (x_ck - x_ZMP) λ_nk = Σ_i [(x_i - x_ZMP) m_i (g + ÿ_i) - y_i m_i ẍ_i] + Σ_i MI_i θ̈_i

(the thesis writes ``h_{n,k} - x_ZMP`` for the lever arm; the x coordinate of contact k, ``h_{t,k}``,
is meant).  Contacts: in double stance each foot is a roller with one point; in single stance
the stance foot is a triangle touching at two points (heel and forefoot vertices, eq. 3.93-3.96).
The foot-fixed contact points are placed from the markers: the vertices at the median position
of the heel and forefoot landmarks in the foot frame (ankle, direction θ_foot), the roller at
their midpoint (the thesis' ``L_6`` along the foot line; ``r_6b, r_6f, γ`` from its Fig. 3.30).

The 10×10 coefficient matrix is singular when the two contact points are at the same height
(the tangential multipliers then only enter through their sum) -- so the split of ``GRF_x``
is ill-conditioned whenever both contacts touch the floor; the thesis saw this between 0.8 and
0.9 s.  The condition number of every frame is returned.

**3D CoM + ZMP** (section 3.5, eq. 3.112-3.124): segment CoMs from the joint centres (thigh,
shank, foot rods and the trunk), ``m_tot a_CoM = ΣF - m_tot g``; in single stance the stance
foot carries it all; in double stance the two ZMP equations ``v_ML^R F_x^R + v_ML^L F_x^L = 0`` and
``v_x^R F_z^R + v_x^L F_z^L = 0`` (v: ZMP -> foot centre) split the AP and vertical forces, and
the ML force is neglected (the thesis' assumption "GRF_z negligible").

Gait phases come from events (:func:`contacts_from_events`) or from kinematics with the
coordinate-based method of Zeni et al. (2008, Gait Posture 27:710): heel strike at the maxima of
the heel's forward distance from the pelvis centre, toe off at the minima of the forefoot's
(:func:`contacts_from_kinematics`), never from the plates.
"""

from __future__ import annotations

import numpy as np

from gaitopt.baseline.thesis.joint_centres import progression_rotation
from gaitopt.baseline.thesis.planar2d import differentiate, segment_angles_2d, to_sagittal
from gaitopt.errors import MissingDataError
from gaitopt.frames import STANDARD_GRAVITY
from gaitopt.grf.types import ContactLoads
from gaitopt.signal import true_runs

__all__ = [
    "PHASE_NONE",
    "PHASE_SINGLE_R",
    "PHASE_SINGLE_L",
    "PHASE_DOUBLE",
    "contacts_from_events",
    "contacts_from_kinematics",
    "gait_phases",
    "lagrangian_zmp_grf",
    "com_zmp_grf",
    "segment_coms_3d",
    "near_singular_intervals",
]

PHASE_NONE, PHASE_SINGLE_R, PHASE_SINGLE_L, PHASE_DOUBLE = 0, 1, 2, 3


# ---------------------------------------------------------------------------- phases
def contacts_from_events(times: np.ndarray, events) -> np.ndarray:
    """Foot contact per frame from foot-strike / foot-off events.

    Parameters
    ----------
    times : ndarray, shape (T,)
        s.
    events : sequence of gaitopt.io.trial.Event

    Returns
    -------
    ndarray of bool, shape (T, 2)
        Columns right, left. Before a side's first event the foot is in contact if that
        event is a foot off; after its last event if that is a foot strike.

    Raises
    ------
    MissingDataError
        If a side has no event.
    """
    t = np.asarray(times, float)
    out = np.zeros((len(t), 2), bool)
    for col, side in enumerate(("R", "L")):
        ev = sorted((e.time_s, e.kind) for e in events if e.side == side)
        if not ev:
            raise MissingDataError(f"contacts_from_events: no events for side {side}")
        state = ev[0][1] == "foot_off"
        k = 0
        for i, ti in enumerate(t):
            while k < len(ev) and ev[k][0] <= ti + 1e-9:
                state = ev[k][1] == "foot_strike"
                k += 1
            out[i, col] = state
    return out


def contacts_from_kinematics(jc, *, R_HW: np.ndarray | None = None, shortest_stride_s: float = 0.8) -> np.ndarray:
    """Foot contact per frame by Zeni et al. (2008) from heel, forefoot and pelvis centre.

    Parameters
    ----------
    jc : JointCentres
        Needs ``hip_r, hip_l, heel_<s>, forefoot_<s>``.
    R_HW : ndarray, shape (3, 3), optional
        Heading rotation (default from the pelvis progression).
    shortest_stride_s : float
        Shortest stride expected for walking, s (default 0.8): peaks of one kind on one foot
        closer than half of it are merged.

    Returns
    -------
    ndarray of bool, shape (T, 2)
        Right, left.
    """
    from scipy.signal import find_peaks

    t = jc.times
    pel = 0.5 * (jc["hip_r"] + jc["hip_l"])
    R_HW = progression_rotation(pel) if R_HW is None else R_HW
    fs = 1.0 / float(np.median(np.diff(t)))
    dist = max(1, int(0.5 * shortest_stride_s * fs))
    out = np.zeros((len(t), 2), bool)
    for col, s in enumerate(("r", "l")):
        xh = ((jc[f"heel_{s}"] - pel) @ R_HW.T)[:, 0]
        xt = ((jc[f"forefoot_{s}"] - pel) @ R_HW.T)[:, 0]
        xh, _, _ = differentiate(t, xh, method="butterworth", max_frequency_hz=min(6.0, 0.4 * fs))
        xt, _, _ = differentiate(t, xt, method="butterworth", max_frequency_hz=min(6.0, 0.4 * fs))
        hs, _ = find_peaks(np.nan_to_num(xh, nan=-np.inf), distance=dist)
        to, _ = find_peaks(np.nan_to_num(-xt, nan=-np.inf), distance=dist)
        ev = sorted([(i, True) for i in hs] + [(i, False) for i in to])
        if not ev:
            raise MissingDataError(f"contacts_from_kinematics: no heel strike or toe off found on side {s}")
        state = not ev[0][1]
        k = 0
        for i in range(len(t)):
            while k < len(ev) and ev[k][0] <= i:
                state = ev[k][1]
                k += 1
            out[i, col] = state
    return out


def gait_phases(contact: np.ndarray) -> np.ndarray:
    """Phase code per frame from contact flags.

    Parameters
    ----------
    contact : ndarray of bool, shape (T, 2)
        Right, left.

    Returns
    -------
    ndarray of int, shape (T,)
        :data:`PHASE_NONE`, :data:`PHASE_SINGLE_R`, :data:`PHASE_SINGLE_L` or :data:`PHASE_DOUBLE`.
    """
    c = np.asarray(contact, bool)
    ph = np.full(len(c), PHASE_NONE)
    ph[c[:, 0] & ~c[:, 1]] = PHASE_SINGLE_R
    ph[~c[:, 0] & c[:, 1]] = PHASE_SINGLE_L
    ph[c[:, 0] & c[:, 1]] = PHASE_DOUBLE
    return ph


def near_singular_intervals(times: np.ndarray, cond: np.ndarray, threshold: float) -> list[tuple[float, float, float]]:
    """Intervals where the condition number exceeds ``threshold``.

    Parameters
    ----------
    times : ndarray, shape (T,)
    cond : ndarray, shape (T,)
    threshold : float

    Returns
    -------
    list of (t_start, t_end, max_cond)
    """
    bad = np.nan_to_num(cond, nan=0.0) > threshold
    return [(float(times[a]), float(times[b - 1]), float(np.max(cond[a:b]))) for a, b in true_runs(bad)]


# ----------------------------------------------------------------------- 2D Lagrangian
def _u(a):
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def _du(a):
    return np.stack([-np.sin(a), np.cos(a)], axis=-1)


class _Point:
    """p = (x1, y1) + Σ ℓ_k u(θ_{j_k} + off_k); j indexes q (2..8 are θ1..θ7)."""

    def __init__(self, terms):
        self.terms = list(terms)

    def eval(self, q, qd, qdd):
        T = len(q)
        p = q[:, 0:2].copy()
        a = qdd[:, 0:2].copy()
        J = np.zeros((T, 2, 9))
        J[:, 0, 0] = 1.0
        J[:, 1, 1] = 1.0
        for j, ln, off in self.terms:
            ang = q[:, j] + off
            p += ln * _u(ang)
            d = _du(ang)
            J[:, :, j] += ln * d
            a += ln * (d * qdd[:, j : j + 1] - _u(ang) * (qd[:, j : j + 1] ** 2))
        return p, J, a


def _foot_point(p_ankle, theta_foot, p_target):
    """Median (distance, angle offset) of p_target from the ankle in the foot frame."""
    v = p_target - p_ankle
    ok = np.all(np.isfinite(v), axis=1) & np.isfinite(theta_foot)
    if not ok.any():
        raise MissingDataError("lagrangian_zmp_grf: foot landmarks never visible")
    rho = np.median(np.linalg.norm(v[ok], axis=1))
    gam = np.angle(np.median(np.exp(1j * (np.arctan2(v[ok, 1], v[ok, 0]) - theta_foot[ok]))))
    return float(rho), float(gam)


def lagrangian_zmp_grf(
    jc,
    segments,
    contact: np.ndarray,
    *,
    method: str = "fourier",
    max_frequency_hz: float = 6.0,
    R_HW: np.ndarray | None = None,
    frames: slice | None = None,
    trunk: str = "markers",
    g: float = STANDARD_GRAVITY,
):
    """GRF of both feet from the 9-DoF 2D Lagrangian with contact multipliers and the ZMP (section 3.4).

    Parameters
    ----------
    jc : JointCentres
        Both legs' ``hip, knee, ankle, heel, forefoot`` and, unless ``trunk="vertical"``, ``trunk``.
    segments : SegmentSet
        Leg segments (thigh = links 2-3, shank = 4-5, foot = 6-7 with ``foot_ankle_to_com_m``
        as r6 = r7) and the trunk (m1, MI1, R2, R3, δ2, δ3).
    contact : ndarray of bool, shape (T, 2)
        Right/left foot contact (events or kinematics; :func:`gait_phases`).
    method : {"fourier", "butterworth"}
        Differentiation of q.
    max_frequency_hz : float
    R_HW : ndarray, shape (3, 3), optional
    frames : slice, optional
        Analysis window; NaN outside.
    trunk : {"markers", "vertical"}
        Trunk direction from the pelvis centre to the trunk landmark (default), or assumed
        vertical when the trial has no trunk marker (recorded in ``info``).
    g : float

    Returns
    -------
    gaitopt.grf.types.ContactLoads
        Sides ``("r", "l")``, world frame, ML force 0; CoP on the floor (z = 0) at the
        normal-force-weighted contact points. ``info`` holds ``cond`` (T,), ``phase`` (T,),
        ``lambda`` (T, 4), ``tau`` (T, 6) (hip, knee, ankle torques of right and left: τ2, τ4,
        τ6, τ3, τ5, τ7 reordered as ``tau_names``), ``q``, ``qd``, ``qdd`` (T, 9), ``R_HW``.
    """
    need = [f"{lm}_{s}" for s in ("r", "l") for lm in ("hip", "knee", "ankle", "heel", "forefoot")]
    if trunk == "markers":
        need.append("trunk")
    elif trunk != "vertical":
        raise ValueError(f"trunk must be 'markers' or 'vertical', got {trunk!r}")
    for nm in need:
        if not jc.has(nm):
            raise MissingDataError(f"lagrangian_zmp_grf: joint centres lack {nm!r}" + (" (pass trunk='vertical' to assume an upright trunk)" if nm == "trunk" else ""))
    Tn = len(jc.times)
    sl = frames if frames is not None else slice(0, Tn)
    t = jc.times[sl]
    pel_W = 0.5 * (jc["hip_r"] + jc["hip_l"])
    R_HW = progression_rotation(pel_W) if R_HW is None else R_HW
    P = {nm: to_sagittal(jc[nm][sl], R_HW) for nm in need}
    pel = 0.5 * (P["hip_r"] + P["hip_l"])  # eq. 3.65
    tr = segments.trunk
    Rm = 0.5 * (tr.hip_distance_r + tr.hip_distance_l)
    if trunk == "markers":
        d = P["trunk"] - pel
        d /= np.linalg.norm(d, axis=1, keepdims=True)
    else:
        d = np.tile([0.0, 1.0], (len(t), 1))
    p1 = pel + Rm * d  # trunk CoM
    th = {}
    th[1] = np.pi + np.arctan2(p1[:, 1] - pel[:, 1], p1[:, 0] - pel[:, 0])  # eq. 3.66
    ang_r, c6 = segment_angles_2d(P["hip_r"], P["knee_r"], P["ankle_r"], P["heel_r"], P["forefoot_r"])
    ang_l, c7 = segment_angles_2d(P["hip_l"], P["knee_l"], P["ankle_l"], P["heel_l"], P["forefoot_l"])
    # eq. 3.67-3.72 measure the proximal->distal direction from the horizontal: θ = θ(3.9-3.11) + π/2
    th[2], th[4], th[6] = (ang_r[:, k] + 0.5 * np.pi for k in range(3))
    th[3], th[5], th[7] = (ang_l[:, k] + 0.5 * np.pi for k in range(3))
    qm = np.column_stack([p1, np.unwrap(th[1])] + [th[k] for k in range(2, 8)])
    qs, qd, qdd = differentiate(t, qm, method=method, max_frequency_hz=max_frequency_hz)
    sp = segments
    L_th, L_sh = sp.thigh.length_m, sp.shank.length_m
    r_th, r_sh, r_ft = sp.thigh.com_m, sp.shank.com_m, sp.foot_ankle_to_com_m
    hipR = [(2, tr.hip_distance_r, -tr.hip_offset_r)]
    hipL = [(2, tr.hip_distance_l, tr.hip_offset_l)]
    # q index of θk is k + 1
    ankR = hipR + [(3, L_th, 0.0), (5, L_sh, 0.0)]
    ankL = hipL + [(4, L_th, 0.0), (6, L_sh, 0.0)]
    bodies = [
        _Point([]),  # 1 trunk: its CoM is (x1, y1)
        _Point(hipR + [(3, r_th, 0.0)]),
        _Point(hipL + [(4, r_th, 0.0)]),
        _Point(hipR + [(3, L_th, 0.0), (5, r_sh, 0.0)]),
        _Point(hipL + [(4, L_th, 0.0), (6, r_sh, 0.0)]),
        _Point(ankR + [(7, r_ft, 0.0)]),
        _Point(ankL + [(8, r_ft, 0.0)]),
    ]
    masses = np.array([tr.mass_kg, sp.thigh.mass_kg, sp.thigh.mass_kg, sp.shank.mass_kg, sp.shank.mass_kg, sp.foot.mass_kg, sp.foot.mass_kg])
    MI = np.array([tr.inertia, sp.thigh.inertia_transverse, sp.thigh.inertia_transverse, sp.shank.inertia_transverse,
                   sp.shank.inertia_transverse, sp.foot.inertia_transverse, sp.foot.inertia_transverse])
    # foot-fixed contact points from the markers, relative to the ankle in the foot frame
    foot_pts = {}
    for s, thf in (("r", th[6]), ("l", th[7])):
        heel = _foot_point(P[f"ankle_{s}"], thf, P[f"heel_{s}"])
        fore = _foot_point(P[f"ankle_{s}"], thf, P[f"forefoot_{s}"])
        mid_v = 0.5 * (heel[0] * np.exp(1j * heel[1]) + fore[0] * np.exp(1j * fore[1]))
        foot_pts[s] = {"heel": heel, "fore": fore, "roller": (float(abs(mid_v)), float(np.angle(mid_v)))}
    anc = {"r": (ankR, 7), "l": (ankL, 8)}

    def contact_point(s, which):
        terms, j = anc[s]
        rho, gam = foot_pts[s][which]
        return _Point(terms + [(j, rho, gam)])

    cp = {(s, w): contact_point(s, w) for s in ("r", "l") for w in ("heel", "fore", "roller")}
    ok = np.all(np.isfinite(qs), axis=1)
    n = len(t)
    lhs = np.zeros((n, 9))
    zmp_rhs = np.zeros(n)
    pos = []
    gy = np.array([0.0, g])
    for i, b in enumerate(bodies):
        p, J, a = b.eval(qs, qd, qdd)
        lhs += masses[i] * np.einsum("tcj,tc->tj", J, a + gy)
        lhs[:, i + 2] += MI[i] * qdd[:, i + 2]
        pos.append((p, a))
    m_tot = masses.sum()
    x_zmp = sum(masses[i] * pos[i][0][:, 0] for i in range(7)) / m_tot  # eq. 3.98
    for i in range(7):
        p, a = pos[i]
        zmp_rhs += (p[:, 0] - x_zmp) * masses[i] * (g + a[:, 1]) - p[:, 1] * masses[i] * a[:, 0] + MI[i] * qdd[:, i + 2]
    # B = ∂W_ext/∂q, columns τ2..τ7 (child θk, parent θ_parent)
    parent = {2: 1, 3: 1, 4: 2, 5: 3, 6: 4, 7: 5}
    B = np.zeros((9, 6))
    for c, k in enumerate(range(2, 8)):
        B[k + 1, c] += 1.0
        B[parent[k] + 1, c] -= 1.0
    phase_full = gait_phases(contact)
    phase = phase_full[sl]
    pts_eval = {k: v.eval(qs, qd, qdd) for k, v in cp.items()}
    lam = np.full((n, 4), np.nan)
    tau = np.full((n, 6), np.nan)
    cond = np.full(n, np.nan)
    f_H = np.full((n, 2, 3), np.nan)
    cop_x = np.full((n, 2), np.nan)
    for i in range(n):
        if not ok[i] or phase[i] == PHASE_NONE:
            continue
        if phase[i] == PHASE_DOUBLE:
            keys = [("r", "roller"), ("l", "roller")]
        elif phase[i] == PHASE_SINGLE_R:
            keys = [("r", "heel"), ("r", "fore")]
        else:
            keys = [("l", "heel"), ("l", "fore")]
        Jh = np.stack([pts_eval[keys[0]][1][i, 1], pts_eval[keys[1]][1][i, 1], pts_eval[keys[0]][1][i, 0], pts_eval[keys[1]][1][i, 0]])  # h_n1, h_n2, h_t1, h_t2
        xc = np.array([pts_eval[keys[0]][0][i, 0], pts_eval[keys[1]][0][i, 0]])
        A = np.zeros((10, 10))
        A[:9, :6] = B
        A[:9, 6:] = Jh.T
        A[9, 6:8] = xc - x_zmp[i]
        b = np.concatenate([lhs[i], [zmp_rhs[i]]])
        cond[i] = np.linalg.cond(A)
        try:
            x = np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            continue
        tau[i], lam[i] = x[:6], x[6:]
        ln, lt = lam[i, :2], lam[i, 2:]
        for s_i, s in enumerate(("r", "l")):
            sel = [k for k, key in enumerate(keys) if key[0] == s]
            if not sel:
                f_H[i, s_i] = 0.0
                continue
            fx, fz = lt[sel].sum(), ln[sel].sum()
            f_H[i, s_i] = [fx, 0.0, fz]
            w = ln[sel]
            cop_x[i, s_i] = float(np.sum(w * xc[sel]) / np.sum(w)) if abs(np.sum(w)) > 1e-9 else float(np.mean(xc[sel]))
    # back to world
    f_W = np.full((Tn, 2, 3), np.nan)
    f_W[sl] = f_H @ R_HW  # v_W = R_HWᵀ v_H
    p_W = np.full((Tn, 2, 3), np.nan)
    for s_i, s in enumerate(("r", "l")):
        ank_H = jc[f"ankle_{s}"][sl] @ R_HW.T
        cop_H = np.stack([cop_x[:, s_i], ank_H[:, 1], np.zeros(n)], axis=1)
        p_W[sl, s_i] = cop_H @ R_HW
    in_contact = np.zeros((Tn, 2), bool)
    in_contact[sl] = np.asarray(contact, bool)[sl] & ok[:, None]
    f_W[~in_contact] = 0.0
    p_W[~in_contact] = np.nan

    def full(a):
        out = np.full((Tn,) + a.shape[1:], np.nan)
        out[sl] = a
        return out

    tau_ord = tau[:, [0, 2, 4, 1, 3, 5]]
    info = {
        "cond": full(cond), "phase": phase_full, "lambda": full(lam), "tau": full(tau_ord),
        "tau_names": ("hip_flexion_r", "knee_angle_r", "ankle_angle_r", "hip_flexion_l", "knee_angle_l", "ankle_angle_l"),
        "q": full(qs), "qd": full(qd), "qdd": full(qdd), "q_measured": full(qm), "R_HW": R_HW,
        "trunk": trunk, "foot_points": foot_pts, "method": method, "segments": segments.source,
        "q_names": ("x1", "y1", "theta1_trunk", "theta2_thigh_r", "theta3_thigh_l", "theta4_shank_r", "theta5_shank_l", "theta6_foot_r", "theta7_foot_l"),
    }
    return ContactLoads(np.asarray(jc.times, float), ("r", "l"), ("foot_r", "foot_l"), f_W,
                        p_W, np.zeros((Tn, 2)), in_contact, None, "thesis-2d-lagrangian-zmp", info)


# ------------------------------------------------------------------------- 3D CoM + ZMP
def segment_coms_3d(jc, segments, *, trunk: str = "markers") -> tuple[np.ndarray, np.ndarray]:
    """Segment CoMs of the 7-link humanoid of section 3.5 from the joint centres.

    Thigh and shank CoMs at ``r/L`` of the hip->knee and knee->ankle segments, the foot CoM
    at ``r_f/L_f`` of ankle->forefoot (the thesis' foot rod, section 3.3), the trunk+pelvis CoM
    at the distance ``R`` (mean of R2, R3) from the pelvis centre towards the trunk landmark
    (or straight up with ``trunk="vertical"``).

    Parameters
    ----------
    jc : JointCentres
    segments : SegmentSet
    trunk : {"markers", "vertical"}

    Returns
    -------
    p_W : ndarray, shape (T, 7, 3)
        CoMs of trunk, thigh_r, shank_r, foot_r, thigh_l, shank_l, foot_l, m, world.
    masses : ndarray, shape (7,)
        kg.
    """
    sp = segments
    pel = 0.5 * (jc["hip_r"] + jc["hip_l"])
    if trunk == "markers":
        if not jc.has("trunk"):
            raise MissingDataError("segment_coms_3d: no trunk landmark (pass trunk='vertical' to assume an upright trunk)")
        d = jc["trunk"] - pel
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
    else:
        d = np.tile([0.0, 0.0, 1.0], (len(pel), 1))
    Rm = 0.5 * (sp.trunk.hip_distance_r + sp.trunk.hip_distance_l)
    out = [pel + Rm * d]
    for s in ("r", "l"):
        h, k, a, f = jc[f"hip_{s}"], jc[f"knee_{s}"], jc[f"ankle_{s}"], jc[f"forefoot_{s}"]
        out += [h + sp.thigh.com_m / sp.thigh.length_m * (k - h), k + sp.shank.com_m / sp.shank.length_m * (a - k),
                a + sp.foot.com_m / sp.foot.length_m * (f - a)]
    m = np.array([sp.trunk.mass_kg, sp.thigh.mass_kg, sp.shank.mass_kg, sp.foot.mass_kg, sp.thigh.mass_kg, sp.shank.mass_kg, sp.foot.mass_kg])
    return np.stack(out, axis=1), m


def com_zmp_grf(
    times: np.ndarray,
    p_WCom: np.ndarray,
    mass_kg: float,
    p_Wfoot: np.ndarray,
    contact: np.ndarray,
    *,
    method: str = "fourier",
    max_frequency_hz: float = 6.0,
    R_HW: np.ndarray | None = None,
    frames: slice | None = None,
    g: float = STANDARD_GRAVITY,
):
    """GRF per foot from the whole-body CoM and the ZMP (section 3.5, eq. 3.112-3.124).

    Parameters
    ----------
    times : ndarray, shape (T,)
    p_WCom : ndarray, shape (T, 3)
        Whole-body CoM, m, world.
    mass_kg : float
        Total mass m_tot, kg.
    p_Wfoot : ndarray, shape (T, 2, 3)
        Centres of the right and left foot (e.g. heel-forefoot midpoints), m, world.
    contact : ndarray of bool, shape (T, 2)
    method, max_frequency_hz
        Differentiation of the CoM (see :func:`~gaitopt.baseline.thesis.planar2d.differentiate`).
    R_HW : ndarray, shape (3, 3), optional
        Heading rotation defining AP and ML (default from the CoM's progression).
    frames : slice, optional
    g : float

    Returns
    -------
    gaitopt.grf.types.ContactLoads
        Sides ``("r", "l")``; sum of vertical forces ``m (g + z̈_CoM)`` in every stance frame;
        CoP at the ZMP (CoM projection) in single stance and at the foot centres on the floor in
        double stance. ``info``: ``a_WCom`` (T, 3) m/s², ``phase``, ``p_WCom`` (T, 3) m.
    """
    t = np.asarray(times, float)
    Tn = len(t)
    sl = frames if frames is not None else slice(0, Tn)
    R_HW = progression_rotation(p_WCom) if R_HW is None else R_HW
    c_s, _, a_s = differentiate(t[sl], np.asarray(p_WCom, float)[sl], method=method, max_frequency_hz=max_frequency_hz)
    c_H, a_H = c_s @ R_HW.T, a_s @ R_HW.T
    feet_H = np.asarray(p_Wfoot, float)[sl] @ R_HW.T
    F = mass_kg * (a_H + np.array([0.0, 0.0, g]))  # total GRF, eq. 3.115-3.120
    ph = gait_phases(contact)[sl]
    n = len(F)
    f_H = np.zeros((n, 2, 3))
    cop_H = np.full((n, 2, 3), np.nan)
    zmp = np.stack([c_H[:, 0], c_H[:, 1], np.zeros(n)], axis=1)
    for s_i, code in ((0, PHASE_SINGLE_R), (1, PHASE_SINGLE_L)):
        m = ph == code
        f_H[m, s_i] = F[m]
        cop_H[m, s_i] = zmp[m]
    m = ph == PHASE_DOUBLE
    v = feet_H[m] - zmp[m][:, None, :]  # ZMP -> foot centres
    vR, vL = v[:, 0], v[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        # v_ML^R Fx^R + v_ML^L Fx^L = 0 (eq. 3.123); v_x^R Fz^R + v_x^L Fz^L = 0 (eq. 3.124)
        dy = vL[:, 1] - vR[:, 1]
        dx = vL[:, 0] - vR[:, 0]
        f_H[m, 0, 0] = F[m, 0] * vL[:, 1] / dy
        f_H[m, 1, 0] = -F[m, 0] * vR[:, 1] / dy
        f_H[m, 0, 2] = F[m, 2] * vL[:, 0] / dx
        f_H[m, 1, 2] = -F[m, 2] * vR[:, 0] / dx
    cop_H[m] = np.concatenate([feet_H[m][..., :2], np.zeros((m.sum(), 2, 1))], axis=2)
    f_W = np.zeros((Tn, 2, 3))
    p_W = np.full((Tn, 2, 3), np.nan)
    f_W[sl] = f_H @ R_HW
    p_W[sl] = cop_H @ R_HW
    in_contact = np.zeros((Tn, 2), bool)
    in_contact[sl] = np.asarray(contact, bool)[sl]
    a_full = np.full((Tn, 3), np.nan)
    a_full[sl] = a_s
    c_full = np.full((Tn, 3), np.nan)
    c_full[sl] = c_s
    nan_rows = ~np.all(np.isfinite(a_full), axis=1)
    f_W[nan_rows] = np.nan
    return ContactLoads(t, ("r", "l"), ("foot_r", "foot_l"), f_W, p_W, np.zeros((Tn, 2)), in_contact, None, "thesis-3d-com-zmp",
                        {"a_WCom": a_full, "p_WCom": c_full, "phase": gait_phases(contact), "R_HW": R_HW, "mass_kg": mass_kg,
                         "ml_double_stance": "zero (thesis: GRF_z negligible)"})
