"""Section 3.1 of the thesis: 2D sagittal inverse dynamics of one leg with measured GRF.

Model (thesis Fig. 3.1-3.6): thigh (link 1), shank (link 2) and foot (link 3) in the sagittal
plane, 5 DoF ``q = [x_hip, y_hip, θ1, θ2, θ3]``; x forward (walking direction), y up.
Segment angles from the landmarks (eq. 3.9-3.11)::

    θ1 = π/2 + atan2(y_hip - y_knee, x_hip - x_knee)
    θ2 = π/2 + atan2(y_knee - y_ankle, x_knee - x_ankle)
    θ3 = π/2 + atan2(y_ankle - y3, x_ankle - x3)

with the foot CoM ``(x3, y3)`` the centroid of ankle, heel and forefoot (eq. 3.7-3.8).  The
CoM positions follow from q (eq. 3.1-3.6) and their accelerations are differentiated
analytically from the fitted ``q(t)``.  Newton's equations for foot, shank and thigh
(eq. 3.12-3.20) are then solved in sequence for the joint forces and the hip, knee and
ankle torques ``T1, T2, T3`` (counter-clockwise when x points forward and y up, i.e. about
the subject's right-pointing axis: the sign of OpenSim's ``hip_flexion``, ``knee_angle`` and
``ankle_angle`` generalized forces).

Derivatives (thesis: "a Fourier series is fit through them"): :func:`differentiate` with
``method="fourier"`` fits a linear trend plus a Fourier series whose period is the analysis
window and whose harmonics reach ``max_frequency_hz`` (default 6 Hz, the cut-off of the
OpenSim ID setup and Winter's recommendation for gait); ``method="butterworth"`` fills gaps up to 0.1 s,
applies a zero-lag 4th-order Butterworth low-pass (2nd order forward and backward, cut-off
corrected so that the combined response is -3 dB at the cut-off, Winter 2009 §3.4.4.4) and
differentiates an interpolating quintic spline through the result (:mod:`gaitopt.signal`).  The thesis does not state the
Fourier order or window (MATLAB's ``fourierN`` models stop at N = 8); ours is documented above.

Angles and positions of the 2D model are obtained from world-frame landmarks by a heading
frame H (:func:`gaitopt.baseline.thesis.joint_centres.progression_rotation`): ``x = x_H``,
``y = z_W``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from gaitopt.baseline.thesis.joint_centres import progression_rotation
from gaitopt.errors import MissingDataError
from gaitopt.frames import STANDARD_GRAVITY
from gaitopt.signal import butter_filtfilt, fill_gaps, spline_derivatives

__all__ = [
    "FourierSeries",
    "fourier_fit",
    "differentiate",
    "to_sagittal",
    "segment_angles_2d",
    "newton_2d",
    "PlanarLegLoads",
    "planar_leg_inverse_dynamics",
    "cross2",
]


def cross2(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """2D cross product ``u_x v_y - u_y v_x`` (the thesis' ⊗).

    Parameters
    ----------
    u, v : ndarray, shape (..., 2)

    Returns
    -------
    ndarray, shape (...)
    """
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


# --------------------------------------------------------------------------- derivatives
@dataclass(frozen=True)
class FourierSeries:
    """``y(t) = c0 + c1 (t - t0) + Σ_k a_k cos(k ω (t - t0)) + b_k sin(k ω (t - t0))``.

    Attributes
    ----------
    t0 : float
        s.
    omega : float
        Fundamental angular frequency, rad/s (2π / window length).
    coef : ndarray, shape (2 + 2K, C)
        ``[c0, c1, a_1, b_1, ..., a_K, b_K]`` for each of C channels.
    """

    t0: float
    omega: float
    coef: np.ndarray

    @property
    def n_harmonics(self) -> int:
        """Number of harmonics K."""
        return (self.coef.shape[0] - 2) // 2

    def __call__(self, t: np.ndarray, derivative: int = 0) -> np.ndarray:
        """Evaluate the series (or its 1st/2nd derivative) at ``t``, shape (T, C)."""
        return _fourier_basis(np.asarray(t, float) - self.t0, self.omega, self.n_harmonics, derivative) @ self.coef


def _fourier_basis(tau: np.ndarray, w: float, K: int, der: int) -> np.ndarray:
    cols = []
    if der == 0:
        cols += [np.ones_like(tau), tau]
    elif der == 1:
        cols += [np.zeros_like(tau), np.ones_like(tau)]
    else:
        cols += [np.zeros_like(tau), np.zeros_like(tau)]
    for k in range(1, K + 1):
        kw = k * w
        c, s = np.cos(kw * tau), np.sin(kw * tau)
        if der == 0:
            cols += [c, s]
        elif der == 1:
            cols += [-kw * s, kw * c]
        elif der == 2:
            cols += [-kw * kw * c, -kw * kw * s]
        else:
            raise ValueError("derivative must be 0, 1 or 2")
    return np.stack(cols, axis=-1)


def fourier_fit(t: np.ndarray, y: np.ndarray, *, max_frequency_hz: float = 6.0) -> FourierSeries:
    """Least-squares fit of a linear trend plus a Fourier series over the window of ``t``.

    Parameters
    ----------
    t : ndarray, shape (T,)
        s.
    y : ndarray, shape (T,) or (T, C)
        Samples; NaN samples are left out of the fit (per channel).
    max_frequency_hz : float
        Highest harmonic frequency, Hz (default 6). The period is the window length
        ``t[-1] - t[0]``, so the number of harmonics is ``floor(max_frequency_hz * window)``.

    Returns
    -------
    FourierSeries
    """
    t = np.asarray(t, float)
    Y = np.asarray(y, float).reshape(len(t), -1)
    P = float(t[-1] - t[0])
    if P <= 0:
        raise ValueError("fourier_fit needs at least two distinct times")
    K = max(1, int(math.floor(max_frequency_hz * P)))
    w = 2.0 * math.pi / P
    A = _fourier_basis(t - t[0], w, K, 0)
    coef = np.zeros((A.shape[1], Y.shape[1]))
    for c in range(Y.shape[1]):
        ok = np.isfinite(Y[:, c])
        if ok.sum() < A.shape[1]:
            coef[:, c] = np.nan
            continue
        coef[:, c] = np.linalg.lstsq(A[ok], Y[ok, c], rcond=None)[0]
    return FourierSeries(float(t[0]), w, coef)


def _butterworth(t, Y, cutoff_hz, max_gap_s):
    fs = 1.0 / float(np.median(np.diff(t)))
    Y = fill_gaps(Y, t, max_gap_s=max_gap_s)
    Yf = butter_filtfilt(Y, fs, cutoff_hz, order=2)
    out = [np.full_like(Y, np.nan) for _ in range(3)]
    for c in range(Y.shape[1]):
        idx = np.flatnonzero(np.isfinite(Yf[:, c]))
        if idx.size == 0:
            continue
        for r in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
            if len(r) < 10:  # too short for the filter's padding: left NaN rather than unfiltered
                continue
            d1, d2 = spline_derivatives(Yf[r, c], t[r])
            out[0][r, c], out[1][r, c], out[2][r, c] = Yf[r, c], d1, d2
    return out


def differentiate(
    t: np.ndarray,
    y: np.ndarray,
    *,
    method: str = "fourier",
    max_frequency_hz: float = 6.0,
    max_gap_s: float = 0.1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smoothed signal and its first two time derivatives.

    Parameters
    ----------
    t : ndarray, shape (T,)
        s.
    y : ndarray, shape (T,) or (T, C)
    method : {"fourier", "butterworth"}
        Thesis' Fourier-series fit (default) or zero-lag Butterworth + quintic spline.
    max_frequency_hz : float
        Highest Fourier harmonic, or Butterworth cut-off, Hz (default 6).
    max_gap_s : float
        Butterworth only: longest gap filled before filtering (default 0.1 s).

    Returns
    -------
    (y_s, yd, ydd) : tuple of ndarray, each shaped like ``y``
        Units of y, per s, per s². The Fourier fit covers the frames where every channel
        is finite between the first and last such frame; outside it the result is NaN.
    """
    t = np.asarray(t, float)
    Y = np.asarray(y, float).reshape(len(t), -1)
    if method == "fourier":
        ok = np.isfinite(Y).all(axis=1)
        if ok.sum() < 4:
            raise MissingDataError("differentiate: fewer than 4 frames where every channel is finite")
        i0, i1 = np.flatnonzero(ok)[[0, -1]]
        sl = slice(i0, i1 + 1)
        fs = fourier_fit(t[sl], Y[sl], max_frequency_hz=max_frequency_hz)
        out = [np.full_like(Y, np.nan) for _ in range(3)]
        for d in range(3):
            out[d][sl] = fs(t[sl], d)
    elif method == "butterworth":
        out = _butterworth(t, Y, max_frequency_hz, max_gap_s)
    else:
        raise ValueError(f"method must be 'fourier' or 'butterworth', got {method!r}")
    return tuple(o.reshape(np.shape(y)) for o in out)


# ------------------------------------------------------------------------------ geometry
def to_sagittal(p_W: np.ndarray, R_HW: np.ndarray) -> np.ndarray:
    """Sagittal coordinates ``(x, y) = (x_H, z_W)`` of world points.

    Parameters
    ----------
    p_W : ndarray, shape (..., 3)
        m, world frame.
    R_HW : ndarray, shape (3, 3)
        World -> heading rotation about the vertical.

    Returns
    -------
    ndarray, shape (..., 2), m.
    """
    p_H = np.asarray(p_W, float) @ R_HW.T
    return np.stack([p_H[..., 0], p_H[..., 2]], axis=-1)


def segment_angles_2d(hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray, heel: np.ndarray, forefoot: np.ndarray):
    """Segment angles of eq. 3.9-3.11 and the foot centroid of eq. 3.7-3.8.

    Parameters
    ----------
    hip, knee, ankle, heel, forefoot : ndarray, shape (T, 2)
        Sagittal coordinates, m.

    Returns
    -------
    theta : ndarray, shape (T, 3)
        θ1 (thigh), θ2 (shank), θ3 (foot), rad: angle of the proximal->distal direction from the
        upward vertical, counter-clockwise (π for a segment hanging straight down);
        unwrapped in time.
    foot_com : ndarray, shape (T, 2)
        Centroid of ankle, heel, forefoot, m.
    """
    c3 = (ankle + heel + forefoot) / 3.0
    th = np.stack([
        0.5 * np.pi + np.arctan2(hip[:, 1] - knee[:, 1], hip[:, 0] - knee[:, 0]),
        0.5 * np.pi + np.arctan2(knee[:, 1] - ankle[:, 1], knee[:, 0] - ankle[:, 0]),
        0.5 * np.pi + np.arctan2(ankle[:, 1] - c3[:, 1], ankle[:, 0] - c3[:, 0]),
    ], axis=1)
    for k in range(3):
        ok = np.isfinite(th[:, k])
        th[ok, k] = np.unwrap(th[ok, k])
    return th, c3


# ------------------------------------------------------------------------------ dynamics
def newton_2d(q, qd, qdd, f_grf, p_cop, *, L1, L2, r1, r2, r3, m, I, g=STANDARD_GRAVITY):
    """Newton's equations of foot, shank and thigh (eq. 3.12-3.20), solved in sequence.

    Parameters
    ----------
    q, qd, qdd : ndarray, shape (T, 5)
        ``[x_hip, y_hip, θ1, θ2, θ3]`` and derivatives (m, rad; per s, per s²).
    f_grf : ndarray, shape (T, 2)
        Ground reaction force on the foot ``(GRF_x, GRF_y)``, N (zero in swing).
    p_cop : ndarray, shape (T, 2)
        Centre of pressure, m; ignored where the GRF is zero (NaN allowed there).
    L1, L2 : float
        Thigh and shank lengths, m.
    r1, r2, r3 : float
        CoM distance from hip, knee, ankle, m.
    m, I : sequence of 3 floats
        Masses (kg) and moments of inertia about the CoM (kg·m²) of thigh, shank, foot.
    g : float
        Gravity, m/s² (default standard gravity).

    Returns
    -------
    T_joint : ndarray, shape (T, 3)
        Hip, knee, ankle torques ``T1, T2, T3``, N·m, counter-clockwise (on the distal segment).
    F_joint : ndarray, shape (T, 3, 2)
        ``F10`` (on the thigh at the hip), ``F21`` (on the shank at the knee), ``F32`` (on the
        foot at the ankle), N.
    p_com : ndarray, shape (T, 3, 2)
        CoM positions of eq. 3.1-3.6, m.
    """
    q, qd, qdd = (np.asarray(a, float) for a in (q, qd, qdd))
    th, thd, thdd = q[:, 2:5], qd[:, 2:5], qdd[:, 2:5]
    s, c = np.sin(th), np.cos(th)
    # unit vector from the proximal to the distal end of each segment (eq. 3.1-3.6): (-sin θ, cos θ)
    e = np.stack([-s, c], axis=-1)  # (T,3,2)
    dde = np.stack([-c, -s], axis=-1) * thdd[..., None] + np.stack([s, -c], axis=-1) * (thd**2)[..., None]
    hip, a_hip = q[:, 0:2], qdd[:, 0:2]
    # joint and CoM positions/accelerations (eq. 3.1-3.6): x_i = x_hip - ... = hip + Σ L e
    knee = hip + L1 * e[:, 0]
    ankle = knee + L2 * e[:, 1]
    p_com = np.stack([hip + r1 * e[:, 0], knee + r2 * e[:, 1], ankle + r3 * e[:, 2]], axis=1)
    a_knee = a_hip + L1 * dde[:, 0]
    a_ankle = a_knee + L2 * dde[:, 1]
    a_com = np.stack([a_hip + r1 * dde[:, 0], a_knee + r2 * dde[:, 1], a_ankle + r3 * dde[:, 2]], axis=1)
    gvec = np.array([0.0, g])
    f_grf = np.nan_to_num(np.asarray(f_grf, float))
    loaded = np.any(f_grf != 0.0, axis=1)
    cop = np.where(loaded[:, None], np.asarray(p_cop, float), ankle)  # arm irrelevant when F = 0
    joints = [hip, knee, ankle]
    Tn = len(q)
    T_out = np.zeros((Tn, 3))
    F_out = np.zeros((Tn, 3, 2))
    F_dist, p_dist, T_dist = f_grf, cop, np.zeros(Tn)  # load on this link from the distal neighbour (or ground)
    for k in (2, 1, 0):  # foot, shank, thigh
        pc = p_com[:, k]
        F_prox = m[k] * (a_com[:, k] + gvec) - F_dist  # eq. 3.12-3.13, 3.15-3.16, 3.18-3.19
        T_prox = I[k] * thdd[:, k] - cross2(joints[k] - pc, F_prox) - cross2(p_dist - pc, F_dist) - T_dist
        T_out[:, k], F_out[:, k] = T_prox, F_prox
        F_dist, p_dist, T_dist = -F_prox, joints[k], -T_prox
    return T_out, F_out, p_com


@dataclass(frozen=True)
class PlanarLegLoads:
    """Result of :func:`planar_leg_inverse_dynamics` (section 3.1).

    Attributes
    ----------
    times : ndarray, shape (T,)
        s.
    side : str
        ``"r"`` or ``"l"``.
    coordinate_names : tuple of str
        ``("hip_flexion_<s>", "knee_angle_<s>", "ankle_angle_<s>")``: the OpenSim coordinates
        whose generalized forces have the sign of ``T1, T2, T3``.
    tau : ndarray, shape (T, 3)
        Hip, knee, ankle torques, N·m.
    joint_force : ndarray, shape (T, 3, 2)
        Forces on the distal segment at hip, knee, ankle, N, sagittal (x forward, y up).
    q, qd, qdd : ndarray, shape (T, 5)
        ``[x_hip, y_hip, θ1, θ2, θ3]`` as fitted (m, rad) and derivatives.
    theta_measured : ndarray, shape (T, 3)
        Angles of eq. 3.9-3.11 before fitting, rad.
    R_HW : ndarray, shape (3, 3)
        World -> heading rotation used for the sagittal plane.
    method : str
        Differentiation method.
    info : dict
    """

    times: np.ndarray
    side: str
    coordinate_names: tuple
    tau: np.ndarray
    joint_force: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    theta_measured: np.ndarray
    R_HW: np.ndarray
    method: str
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        T = len(self.times)
        for name, shape in (("tau", (T, 3)), ("joint_force", (T, 3, 2)), ("q", (T, 5)), ("qd", (T, 5)), ("qdd", (T, 5)), ("theta_measured", (T, 3))):
            if getattr(self, name).shape != shape:
                raise ValueError(f"PlanarLegLoads.{name}: expected {shape}, got {getattr(self, name).shape}")


def planar_leg_inverse_dynamics(
    jc,
    grf,
    segments,
    *,
    side: str = "r",
    method: str = "fourier",
    max_frequency_hz: float = 6.0,
    R_HW: np.ndarray | None = None,
    frames: slice | None = None,
) -> PlanarLegLoads:
    """Thesis section 3.1 for one leg: angles, fitted derivatives, Newton's equations.

    Parameters
    ----------
    jc : gaitopt.baseline.thesis.joint_centres.JointCentres
        Must hold ``hip_<s>, knee_<s>, ankle_<s>, heel_<s>, forefoot_<s>``.
    grf : gaitopt.grf.types.ContactLoads
        Loads on the feet (measured plates or an estimate) on the same frames as ``jc``.
    segments : gaitopt.baseline.thesis.segments.SegmentSet
        ``thigh``, ``shank`` (length, CoM, mass, transverse inertia), ``foot`` (mass,
        inertia) and ``foot_ankle_to_com_m`` (r3).
    side : {"r", "l"}
    method : {"fourier", "butterworth"}
        Differentiation (see :func:`differentiate`).
    max_frequency_hz : float
        Highest Fourier harmonic / Butterworth cut-off, Hz (default 6).
    R_HW : ndarray, shape (3, 3), optional
        Heading rotation; default from the progression of the hip landmark.
    frames : slice, optional
        Analysis window (default all frames); outside it the results are NaN.

    Returns
    -------
    PlanarLegLoads
    """
    s = side
    names = [f"{n}_{s}" for n in ("hip", "knee", "ankle", "heel", "forefoot")]
    for n in names:
        if not jc.has(n):
            raise MissingDataError(f"planar_leg_inverse_dynamics: joint centres lack {n!r}")
    if s not in grf.sides:
        raise MissingDataError(f"planar_leg_inverse_dynamics: ContactLoads has no side {s!r} (sides {grf.sides})")
    if len(grf.times) != len(jc.times):
        raise ValueError("planar_leg_inverse_dynamics: ContactLoads and joint centres must share frames")
    if R_HW is None:
        R_HW = progression_rotation(jc[f"hip_{s}"])
    T = len(jc.times)
    sl = frames if frames is not None else slice(0, T)
    t = jc.times[sl]
    P = {n: to_sagittal(jc[n][sl], R_HW) for n in names}
    theta, _ = segment_angles_2d(*(P[n] for n in names))
    qm = np.concatenate([P[names[0]], theta], axis=1)
    qs, qd, qdd = differentiate(t, qm, method=method, max_frequency_hz=max_frequency_hz)
    k = grf.sides.index(s)
    f_W = grf.f_W[sl, k, :]
    f2 = to_sagittal(f_W, R_HW)
    cop2 = to_sagittal(grf.p_WCp[sl, k, :], R_HW)
    sp = segments
    tau, F, _ = newton_2d(
        qs, qd, qdd, f2, cop2,
        L1=sp.thigh.length_m, L2=sp.shank.length_m, r1=sp.thigh.com_m, r2=sp.shank.com_m, r3=sp.foot_ankle_to_com_m,
        m=(sp.thigh.mass_kg, sp.shank.mass_kg, sp.foot.mass_kg),
        I=(sp.thigh.inertia_transverse, sp.shank.inertia_transverse, sp.foot.inertia_transverse),
    )

    def full(a):
        out = np.full((T,) + a.shape[1:], np.nan)
        out[sl] = a
        return out

    loaded = np.linalg.norm(np.nan_to_num(f2), axis=1) > 0
    if np.any(loaded & ~np.all(np.isfinite(cop2), axis=1)):
        warnings.warn("planar_leg_inverse_dynamics: loaded frames without a centre of pressure; their moments are NaN", stacklevel=2)
    return PlanarLegLoads(
        times=np.asarray(jc.times, float), side=s,
        coordinate_names=(f"hip_flexion_{s}", f"knee_angle_{s}", f"ankle_angle_{s}"),
        tau=full(tau), joint_force=full(F), q=full(qs), qd=full(qd), qdd=full(qdd), theta_measured=full(theta),
        R_HW=R_HW, method=method,
        info={"segments": sp.source, "max_frequency_hz": max_frequency_hz, "grf_source": grf.source, "window_s": (float(t[0]), float(t[-1]))},
    )
