"""The embedded demo trial: deterministic synthetic walking from the shipped humanoid, with exact truth.

How the trial is made (everything deterministic; noise and gaps from a seeded generator):

1. **Foot and pelvis paths.** Each foot follows a stance/swing pattern in the world: heel strike with
   the toe up (rotation about the heel point, which stays planted), foot flat, heel rise (rotation
   about the metatarsophalangeal joint, toes flat on the floor), over its last part a toe rocker (the
   toes roll over their tip, the metatarsal heads rise), then a swing from toe-off to the next footprint
   (minimum-jerk interpolation plus a clearance bump).  Toe off is not a stop: the foot still pitches at
   the heel rise's mean rate and the toes roll at 1.5 times the rocker's mean rate when the toe leaves,
   and the swing starts with those rates and the mtp centre's velocity and acceleration (quintic
   profiles), so the motion is continuous through it.  Before, the heel rise and the swing were both
   minimum-jerk ramps meeting at rest: the whole foot, heel included, stood still (< 0.02 m/s) while the
   load ran out (15 N 12 ms before toe off) and stayed within 1 mm for 10 ms after it, a foot no
   kinematic rule can see leave (the GRF estimate's 20 N foot off was 55 ms after the true loads', now
   31 ms; ``studies/gait_events_study.py``, row ``estimated@20N raw``).  Still slower than real walking:
   the mtp centre leaves at 0.17 m/s and the toe's forward speed reaches the pelvis's about 50 ms after
   toe off, so Zeni's foot off stays 50 ms late against the truth, where it is 4-16 ms late against the
   plates on the real walking trials.  Nor is the strike a stop: the swing used to end at rest on the
   footprint (a quintic), so the heel hovered within 2 mm of its level, slower than any landing-speed
   threshold, for 40-50 ms before its load (which starts at the strike) reached 20 N: no foot lands like
   that, and the events study's marker landing put the synthetic strikes 42.5 / 50.1 ms early against the
   truth while every real trial was within 20 ms.  Now the foot reaches the floor moving (forward 0.6 times
   the walking speed, down 0.3 m/s; Winter 1992, McGorry et al. 2008: see ``_Gait``) and comes to rest
   40 ms later, the heel point 6 mm lower (the heel pad compressed: the sole points are the loaded
   surface, the unloaded pad reaches the floor 6 mm below them) and 11 mm further forward.  The load still
   starts at the strike, zero before it; no heel point goes below the floor.  This makes the reference's
   landing physical; the event rules are unchanged.  The pelvis moves forward at constant speed with published-size
   vertical, lateral and rotational oscillations.
2. **Poses** are solved from those paths frame by frame (a small damped Gauss-Newton on the sole
   points of each foot, independent of :mod:`gaitopt.kinematics`, so the IK stage is tested against
   data it did not make).  Planted points therefore do not slide.
3. **Derivatives** come from a quintic spline through the poses; the spline is the truth.
4. **Ground reaction forces** come from the model's own dynamics: the total external wrench that
   makes the root (pelvis) generalized forces vanish, from Drake inverse dynamics, split between the
   feet: all on the stance foot in single stance; in double stance the force moves from trailing to
   leading foot with a cosine ramp, and the two centres of pressure are the points nearest to the
   trailing toe and the leading heel that satisfy the moment balance exactly.
5. **Markers** are the model's markers at the true poses (optionally with Gaussian noise and gaps).
   The true per-foot loads are also stored as two virtual force plates (a split-belt treadmill:
   plate 1 under the right foot, plate 2 under the left).

Known limitation of the truth: the shipped humanoid lumps the arms into the torso, so nothing
counters the legs' angular momentum about the vertical; the true free moments reach about 60 N·m
in single stance (measured: 19.5 N·m RMS; real walking, with arm swing, stays within about ±5 N·m).
Sole friction (μ = 0.5 over five contact points) cannot produce all of it, so the GRF estimate
reports that part as unmatched yaw. Counter-rotating the trunk does not help (tried: lumbar rotation
from +10° to −15°: 55–62 N·m peak).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from gaitopt.errors import SolveError
from gaitopt.grf.types import ContactLoads
from gaitopt.grf.wrench import cop_from_wrench
from gaitopt.io.trial import Event, ForcePlate, Provenance, Subject, Trial
from gaitopt.kinematics.types import Kinematics
from gaitopt.model import load_model
from gaitopt.model.model import ExternalWrench, MarkerSpec

__all__ = ["SyntheticTrial", "make_treadmill_trial", "make_walking_trial", "total_external_wrench"]


@dataclass(frozen=True)
class SyntheticTrial:
    """A synthetic trial and its exact truth.

    Attributes
    ----------
    trial : gaitopt.io.trial.Trial
        Markers (T, M, 3) in m, world; two virtual plates with the true per-foot loads; events.
    model_name : str
        Shipped model the trial was made from (load it with the same height and mass).
    height_m, mass_kg : float
    markerset : str
    kinematics : gaitopt.kinematics.types.Kinematics
        True coordinates and derivatives.
    loads : gaitopt.grf.types.ContactLoads
        True per-foot ground reaction loads (``unmatched_W`` zero).
    wrench_W : ndarray, shape (T, 6)
        True total external wrench ``[moment about the world origin (N·m), force (N)]``, world.
    cop_inside_fraction : float
        Fraction of loaded foot-frames whose true CoP lies inside that foot's sole polygon.
    """

    trial: Trial
    model_name: str
    height_m: float
    mass_kg: float
    markerset: str
    kinematics: Kinematics
    loads: ContactLoads
    wrench_W: np.ndarray
    cop_inside_fraction: float


# --------------------------------------------------------------------------- paths
def _smooth(s):
    """Minimum-jerk ramp 0 -> 1 on s in [0, 1] (zero velocity and acceleration at both ends)."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def _hermite_start_rate(s):
    """Quintic on s in [0, 1] with unit slope at 0 and zero value, slope and curvature elsewhere at the ends."""
    s = np.clip(s, 0.0, 1.0)
    return s - 6 * s**3 + 8 * s**4 - 3 * s**5


def _hermite_start_accel(s):
    """Quintic on s in [0, 1] with unit curvature at 0 and zero value, slope and other curvature at the ends."""
    s = np.clip(s, 0.0, 1.0)
    return 0.5 * s**2 - 1.5 * s**3 + 1.5 * s**4 - 0.5 * s**5


def _ramp_end_rate(s, rate):
    """Ramp 0 -> 1 on s in [0, 1] starting at rest (zero slope and curvature) and ending with slope ``rate``
    (zero curvature): the minimum-jerk ramp plus ``rate`` times the mirrored :func:`_hermite_start_rate`."""
    return _smooth(s) - rate * _hermite_start_rate(1.0 - np.clip(s, 0.0, 1.0))


def _Ry_pitch(p):
    """Rotation (3, 3) pitching the foot toe-up by angle p (rad) about the world's lateral axis."""
    c, s = np.cos(p), np.sin(p)
    # Toe up: the forward axis +X rotates toward +Z, i.e. a rotation of -p about +Y.
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


@dataclass(frozen=True)
class _Gait:
    period_s: float = 1.1
    speed_mps: float = 1.2
    toe_off: float = 0.62  # fraction of the cycle (published normal walking: ~60-62 %)
    heel_rocker_end: float = 0.10
    heel_rise_start: float = 0.40
    pitch_strike: float = np.radians(15.0)
    pitch_forefoot: float = np.radians(10.0)  # toe down at a forefoot strike
    pitch_toe_off: float = np.radians(25.0)
    clearance_m: float = 0.05
    # Toe off is not a stop: the foot still rotates at its mean heel-rise rate when the toe leaves (the foot's
    # angular velocity peaks around toe off in walking), and over the last part of the heel rise the toes roll
    # over their tip (toe rocker: the metatarsal heads rise before the toe leaves the floor).
    heel_rise_end_rate: float = 1.0  # foot pitch rate at toe off, in units of the heel rise's mean rate
    toe_rocker_start: float = 0.55  # fraction of the cycle
    pitch_toe_rocker: float = np.radians(10.0)  # toes pitched tip-down about their tip at toe off
    toe_rocker_end_rate: float = 1.5  # toes pitch rate at toe off, in units of the rocker's mean rate
    # The strike is not a stop: the foot reaches the floor moving, forward at ``landing_forward`` times the walking
    # speed and down at ``landing_down_mps``, and comes to rest ``landing_s`` later, the heel pad compressed and the heel
    # slid forward (constant-deceleration distances, v * landing_s / 2).  Winter (1992, Phys Ther 72:45) measured the
    # heel's horizontal velocity at heel contact 0.87 m/s at natural cadence (vertical negligible on his heel marker);
    # McGorry et al. (2008, Appl Ergon 39:678), at 1.5 m/s: the heel slides forward 12.6 +/- 10.7 mm after heel strike
    # and stops within 40 ms; the heel pad's compression decelerates the landing foot (Ker et al. 1989,
    # Proc Inst Mech Eng H 203:191).
    landing_forward: float = 0.6  # forward heel speed at contact / walking speed (Winter's 0.87 m/s at ~1.4 m/s)
    landing_down_mps: float = 0.3  # downward speed at contact, m/s
    landing_s: float = 0.04  # time from contact to rest, s (McGorry et al. 2008: within 40 ms)


def _foot_paths(times, g, *, side_offset, strike="heel"):
    """Per-sample foot motion for one foot whose cycle is shifted by ``side_offset`` (cycles).

    ``strike="heel"``: the foot lands toe up and rolls about the heel; ``"forefoot"``: it lands toe
    down (``g.pitch_forefoot`` below horizontal, toes flat on the floor) and the heel comes down about
    the metatarsophalangeal joint.

    Returns
    -------
    pitch, toe, kind, s, k : ndarray, shape (T,)
        Foot pitch (rad, toe up +), toe pitch relative to the foot (rad), the phase kind (0 heel
        rocker, 1 flat, 2 heel rise, 3 swing), the progress within the phase, the footprint index.
    """
    c = times / g.period_s - side_offset
    k = np.floor(c).astype(int)
    ph = c - k
    pitch = np.zeros_like(ph)
    toe = np.zeros_like(ph)
    kind = np.ones(len(ph), dtype=int)
    s = np.zeros_like(ph)
    sign = 1.0 if strike == "heel" else -1.0  # forefoot strike: toe down at contact
    a = g.pitch_strike if strike == "heel" else g.pitch_forefoot
    m = ph < g.heel_rocker_end
    s[m] = ph[m] / g.heel_rocker_end
    pitch[m] = sign * a * (1 - _smooth(s[m]))
    if strike != "heel":
        toe[m] = a * (1 - _smooth(s[m]))
    kind[m] = 0
    m = (ph >= g.heel_rise_start) & (ph < g.toe_off)
    s[m] = (ph[m] - g.heel_rise_start) / (g.toe_off - g.heel_rise_start)
    pitch[m] = -g.pitch_toe_off * _ramp_end_rate(s[m], g.heel_rise_end_rate)
    psi = _toes_pitch_rocker(ph, g)  # toes' own pitch in the world (0: flat)
    toe[m] = psi[m] - pitch[m]
    kind[m] = 2
    m = ph >= g.toe_off
    s[m] = (ph[m] - g.toe_off) / (1 - g.toe_off)
    e = _smooth(s[m])
    h = _hermite_start_rate(s[m])
    r = _toe_off_rates(g)
    pitch[m] = -g.pitch_toe_off + (g.pitch_toe_off + sign * a) * e + r["pitch"] * h
    psi_end = a if strike == "heel" else 0.0
    psi[m] = -g.pitch_toe_rocker + (psi_end + g.pitch_toe_rocker) * e + r["toes"] * h
    toe[m] = psi[m] - pitch[m]
    kind[m] = 3
    return pitch, toe, kind, s, k


def _toes_pitch_rocker(ph, g):
    """World pitch of the toes (rad, 0 flat, negative tip-down) over the stance: flat until
    ``g.toe_rocker_start``, then rolling over the tip to ``-g.pitch_toe_rocker`` at toe off."""
    psi = np.zeros_like(ph)
    m = (ph >= g.toe_rocker_start) & (ph < g.toe_off)
    u = (ph[m] - g.toe_rocker_start) / (g.toe_off - g.toe_rocker_start)
    psi[m] = -g.pitch_toe_rocker * _ramp_end_rate(u, g.toe_rocker_end_rate)
    return psi


def _toe_off_rates(g):
    """Foot and toes pitch rates at toe off, in units of the swing's phase progress (rad per swing)."""
    t_swing = (1 - g.toe_off) * g.period_s
    t_rise = (g.toe_off - g.heel_rise_start) * g.period_s
    t_rocker = (g.toe_off - g.toe_rocker_start) * g.period_s
    return {"pitch": -g.pitch_toe_off * g.heel_rise_end_rate / t_rise * t_swing,
            "toes": -g.pitch_toe_rocker * g.toe_rocker_end_rate / t_rocker * t_swing}


def _dRy_pitch(p):
    """First and second derivatives of :func:`_Ry_pitch` with respect to the angle."""
    c, s = np.cos(p), np.sin(p)
    d1 = np.array([[-s, 0.0, -c], [0.0, 0.0, 0.0], [c, 0.0, -s]])
    d2 = np.array([[-c, 0.0, s], [0.0, 0.0, 0.0], [-s, 0.0, -c]])
    return d1, d2


def _foot_targets(p0, on_toes, heel0, mtp0, paths, offsets_x, stride, g, *, offsets_y=None, offsets_y_next=None, strike="heel", tip0=None):
    """World targets (T, P, 3) of foot points whose flat-foot default positions are ``p0`` (P, 3).

    ``offsets_x[t]`` is the X offset of the current footprint from the default foot position;
    ``offsets_y[t]`` / ``offsets_y_next[t]`` the lateral (Y) offsets of the current and the next
    footprint (default 0).  ``tip0``: the toe tip's default position (the toes roll over it at the end of
    the stance, :func:`_toes_pitch_rocker`); None: a foot without toes, no rocker.
    """
    pitch, toe, kind, s, _ = paths
    T = len(pitch)
    psi = pitch + toe  # the toes' world pitch
    phi = g.pitch_toe_rocker if tip0 is not None else 0.0
    tip0 = mtp0 if tip0 is None else np.asarray(tip0, float)
    # The mtp centre at toe off, its velocity and acceleration (per swing progress): rolling about the tip.
    d1, d2 = _dRy_pitch(-phi)
    rate = _toe_off_rates(g)["toes"] if phi else 0.0
    mtp_rel_off = _Ry_pitch(-phi) @ (mtp0 - tip0)
    v_off, a_off = (d1 @ (mtp0 - tip0)) * rate, (d2 @ (mtp0 - tip0)) * rate**2
    # The landing: at contact the foot is ``c_land`` from where it comes to rest, moving at ``v_land`` (m, m/s, world).
    v_land = np.array([g.landing_forward * g.speed_mps, 0.0, -g.landing_down_mps])
    c_land = -0.5 * v_land * g.landing_s
    t_swing = (1 - g.toe_off) * g.period_s
    dy = np.zeros(T) if offsets_y is None else np.asarray(offsets_y, float)
    dy_next = dy if offsets_y_next is None else np.asarray(offsets_y_next, float)
    out = np.empty((T,) + p0.shape)
    R2 = _Ry_pitch(g.pitch_strike if strike == "heel" else -g.pitch_strike)
    for t in range(T):
        p = p0.copy()
        if toe[t] != 0.0:  # toes pitch about the mtp centre relative to the foot
            p[on_toes] = mtp0 + (p0[on_toes] - mtp0) @ _Ry_pitch(toe[t]).T
        R = _Ry_pitch(pitch[t])
        off = np.array([offsets_x[t], dy[t], 0.0])
        if kind[t] == 0:
            # Heel strike: the foot rolls about the heel; forefoot strike: about the mtp centre while the heel comes
            # down.  Over the first ``landing_s`` the whole foot also comes to rest from its landing velocity
            # (quintic: position c_land, velocity v_land at contact; at rest, zero acceleration at landing_s).
            pivot = heel0 if strike == "heel" else mtp0
            tr = pivot + off - R @ pivot
            u = s[t] * g.heel_rocker_end * g.period_s / g.landing_s
            if u < 1.0:
                tr = tr + c_land * (1.0 - _smooth(u)) + v_land * g.landing_s * _hermite_start_rate(u)
        elif kind[t] == 1:
            tr = off
        elif kind[t] == 2:
            # Heel rise about the mtp centre, which rolls about the toe tip once the toes pitch (toe rocker).
            m = tip0 + off + _Ry_pitch(psi[t] if phi else 0.0) @ (mtp0 - tip0)
            tr = m - R @ mtp0
        else:
            # Swing: the mtp centre moves from its toe-off position to its heel-strike position
            # (plus a clearance bump) while the foot pitches about it, leaving with the rocker's velocity
            # and acceleration (quintic: continuous through toe off, at rest at the strike).
            e = _smooth(s[t])
            m1 = tip0 + off + mtp_rel_off
            step = np.array([stride, dy_next[t] - dy[t], 0.0])
            m2 = (heel0 + off + step + R2 @ (mtp0 - heel0)) if strike == "heel" else (mtp0 + off + step)
            m = ((1 - e) * m1 + e * m2 + v_off * _hermite_start_rate(s[t]) + a_off * _hermite_start_accel(s[t])
                 + np.array([0.0, 0.0, g.clearance_m * np.sin(np.pi * s[t]) ** 2])
                 + c_land * e - v_land * t_swing * _hermite_start_rate(1.0 - s[t]))
            tr = m - R @ mtp0
        out[t] = p @ R.T + tr
    return out


def _gauss_newton(model, q, target, groups, free_idx, lo, hi, *, tol, max_iter):
    """Bounded damped Gauss-Newton from ``q``; returns (q, worst point miss in m)."""
    lam = 1e-6
    p, J = model.marker_positions_and_jacobian(q, groups)
    cost = np.sum((p - target) ** 2)
    for _ in range(max_iter):
        A = J.reshape(-1, model.nq)[:, free_idx]
        r = (p - target).ravel()
        H = A.T @ A
        step = np.linalg.solve(H + lam * (np.diag(np.diag(H)) + 1e-9 * np.eye(len(free_idx))), -A.T @ r)
        qn = q.copy()
        qn[free_idx] = np.clip(q[free_idx] + step, lo, hi)
        pn, Jn = model.marker_positions_and_jacobian(qn, groups)
        cn = np.sum((pn - target) ** 2)
        if cn < cost:
            q, p, J, cost = qn, pn, Jn, cn
            lam = max(lam / 10, 1e-12)
            if np.max(np.abs(step)) < tol:
                break
        else:
            lam *= 10
            if lam > 1e8:
                break
    return q, float(np.max(np.linalg.norm(p - target, axis=1)))


def _solve_legs(model, frames, specs, free_idx, seed_q, *, warm=None, tol=1e-10, max_iter=60):
    """Match the foot points ``specs`` to their targets frame by frame, solving the leg coordinates.

    Warm-started from the previous frame; when that misses (a local minimum), restarted from the
    nominal flexed-leg seed ``seed_q``.  The knee is kept flexed (no hyperextension in walking).
    """
    groups = model.marker_groups(specs)
    T = len(frames)
    Q = np.empty((T, model.nq))
    lo, hi = model.lower[free_idx].copy(), model.upper[free_idx].copy()
    for k, i in enumerate(free_idx):
        if model.coordinate_names[i].startswith("knee_angle"):
            hi[k] = min(hi[k], np.radians(-1.0))
    worst = 0.0
    for t in range(T):
        target, prescribed = frames[t]
        best = None
        starts = ([warm[t]] if warm is not None else []) + ([Q[t - 1]] if t > 0 else []) + [seed_q]
        for start in starts:
            q = prescribed.copy()
            q[free_idx] = np.clip(start[free_idx], lo, hi)
            q, miss = _gauss_newton(model, q, target, groups, free_idx, lo, hi, tol=tol, max_iter=max_iter)
            if best is None or miss < best[1]:
                best = (q, miss)
            if miss < 1e-7:
                break
        Q[t] = best[0]
        worst = max(worst, best[1])
    return Q, worst


def total_external_wrench(model, q, qd, qdd):
    """Total external wrench on the body implied by the motion (Drake inverse dynamics).

    The root (floating) generalized forces are linear in an external wrench applied anywhere on the
    body: ``τ_root(W) = τ_root(0) − A W``.  The wrench that makes them vanish is the external wrench
    the ground must supply.

    Parameters
    ----------
    model : gaitopt.model.model.Model
    q, qd, qdd : ndarray, shape (T, nq)

    Returns
    -------
    ndarray, shape (T, 6)
        ``[moment about the world origin (N·m), force (N)]``, world frame.
    """
    root = [model.coordinate_index(n) for n in model.floating_coordinates]
    if len(root) != 6:
        raise SolveError(f"{model.name}: total wrench needs a 6-DoF floating root, found {len(root)} floating coordinates")
    T = len(q)
    body = model.floating_base_body()
    tau0 = model.inverse_dynamics(q, qd, qdd)[:, root]
    cols = []
    origin = np.zeros((T, 3))
    for k in range(6):
        m = np.zeros((T, 3))
        f = np.zeros((T, 3))
        (m if k < 3 else f)[:, k % 3] = 1.0
        tk = model.inverse_dynamics(q, qd, qdd, [ExternalWrench(body, origin, f, m)])[:, root]
        cols.append(tau0 - tk)  # A[:, k]
    A = np.stack(cols, axis=-1)  # (T, 6, 6)
    return np.linalg.solve(A, tau0[..., None])[..., 0]


def _split(wrench_W, stance, w_trail, trail_ref, lead_ref, sides):
    """Per-foot loads from the total wrench: force split by ``w_trail``, CoPs nearest to references."""
    T = len(wrench_W)
    M, F = wrench_W[:, :3], wrench_W[:, 3:]
    f = np.zeros((T, 2, 3))
    c = np.full((T, 2, 3), np.nan)
    tau = np.zeros((T, 2))
    for t in range(T):
        act = np.flatnonzero(stance[t])
        if len(act) == 1:
            j = act[0]
            f[t, j] = F[t]
            # CoP on the floor z = 0 from the horizontal moments: M = c x F + tau e_z.
            x = -M[t, 1] / F[t, 2]
            y = M[t, 0] / F[t, 2]
            c[t, j] = [x, y, 0.0]
            tau[t, j] = M[t, 2] - (x * F[t, 1] - y * F[t, 0])
        elif len(act) == 2:
            tr, ld = trail_ref[t][0], lead_ref[t][0]
            jt, jl = trail_ref[t][1], lead_ref[t][1]
            f[t, jt] = w_trail[t] * F[t]
            f[t, jl] = (1 - w_trail[t]) * F[t]
            fz = np.array([f[t, jt, 2], f[t, jl, 2]])
            # x: -sum x_i fz_i = M_y ; y: sum y_i fz_i = M_x; least change from the references.
            xr = np.array([tr[0], ld[0]])
            yr = np.array([tr[1], ld[1]])
            xs = xr + fz * (-M[t, 1] - fz @ xr) / (fz @ fz)
            ys = yr + fz * (M[t, 0] - fz @ yr) / (fz @ fz)
            for j, x, y, share in ((jt, xs[0], ys[0], w_trail[t]), (jl, xs[1], ys[1], 1 - w_trail[t])):
                c[t, j] = [x, y, 0.0]
            mz = M[t, 2] - sum(c[t, j, 0] * f[t, j, 1] - c[t, j, 1] * f[t, j, 0] for j in (jt, jl))
            tau[t, jt] = w_trail[t] * mz
            tau[t, jl] = (1 - w_trail[t]) * mz
    return f, c, tau


def _inside_polygon(p_xy, poly_xy):
    """True where the 2-D points (N, 2) lie inside the convex hull of ``poly_xy`` (K, 2)."""
    from scipy.spatial import Delaunay

    try:
        return Delaunay(poly_xy).find_simplex(p_xy) >= 0
    except Exception:  # degenerate polygon (collinear points)
        return np.zeros(len(p_xy), dtype=bool)


def make_walking_trial(
    *,
    model_name: str = "humanoid",
    height_m: float = 1.75,
    mass_kg: float = 72.0,
    markerset: str = "plugin_gait",
    duration_s: float = 2.6,
    rate_hz: float = 100.0,
    speed_mps: float = 0.95,
    period_s: float = 1.1,
    noise_m: float = 0.0,
    gap_fraction: float = 0.0,
    seed: int = 0,
    n_balance_iterations: int = 4,
    strike: str = "heel",
) -> SyntheticTrial:
    """Generate the deterministic synthetic walking trial (at least two strides, with double stance).

    Parameters
    ----------
    model_name : str
        Shipped model to walk with (default ``"humanoid"``).
    height_m, mass_kg : float
        Subject size the model is scaled to.
    markerset : str
        Marker set whose markers are written to the trial (default Plug-in Gait).
    duration_s : float
        Trial length, s (default 2.6 s: more than two 1.1 s gait cycles).
    rate_hz : float
        Marker rate, Hz.
    speed_mps : float
        Walking speed, m/s.
    period_s : float
        Gait-cycle duration, s.
    noise_m : float
        Standard deviation of Gaussian marker noise, m (default 0: exact markers).
    gap_fraction : float
        Fraction of marker samples removed at random (set to NaN), in [0, 1).
    seed : int
        Seed of the noise and gap generator.
    n_balance_iterations : int
        Fixed-point iterations that shift the pelvis so the CoM follows the inverted-pendulum path
        of the reference ZMP (0: constant-speed pelvis, CoP often outside the feet).
    strike : {"heel", "forefoot"}
        Heel strike (default: toe up at contact, rolling about the heel) or forefoot strike (toe down
        at contact by the same angle, toes flat on the floor, the heel comes down about the
        metatarsophalangeal joint; the reference CoP starts under the forefoot).

    Returns
    -------
    SyntheticTrial

    Raises
    ------
    gaitopt.errors.SolveError
        If the prescribed paths cannot be reached by the model (the foot points miss their targets
        by more than 0.1 mm).
    """
    if strike not in ("heel", "forefoot"):
        raise ValueError(f"strike must be 'heel' or 'forefoot', got {strike!r}")
    checks = (("rate_hz", rate_hz, rate_hz > 0), ("duration_s", duration_s, duration_s * rate_hz >= 10),
              ("period_s", period_s, period_s > 0), ("noise_m", noise_m, noise_m >= 0),
              ("gap_fraction", gap_fraction, 0 <= gap_fraction < 1))
    for name, value, ok in checks:
        if not (np.isfinite(value) and ok):
            raise ValueError(f"{name} = {value!r} is out of range (rate_hz > 0, at least 10 frames of duration_s, period_s > 0, "
                             "noise_m >= 0, 0 <= gap_fraction < 1)")
    return _make_trial(model_name=model_name, height_m=height_m, mass_kg=mass_kg, markerset=markerset, duration_s=duration_s,
                       rate_hz=rate_hz, speed_mps=speed_mps, period_s=period_s, noise_m=noise_m, gap_fraction=gap_fraction,
                       seed=seed, n_balance_iterations=n_balance_iterations, strike=strike, lateral_steps=None)


def _make_trial(*, model_name, height_m, mass_kg, markerset, duration_s, rate_hz, speed_mps, period_s, noise_m, gap_fraction,
                seed, n_balance_iterations, strike, lateral_steps):
    """:func:`make_walking_trial`; ``lateral_steps`` maps ``(side, footprint index)`` to a lateral offset (m)."""
    from scipy.interpolate import make_interp_spline

    model = load_model(model_name, height_m=height_m, mass_kg=mass_kg, markerset=markerset)
    g = _Gait(period_s=period_s, speed_mps=speed_mps)
    stride = g.speed_mps * g.period_s
    times = np.arange(int(round(duration_s * rate_hz)) + 1) / rate_hz
    T = len(times)
    q0 = model.default_q.copy()
    ix = model.coordinate_index

    # Default pose on the floor: lowest sole point at z = 0.
    pts0 = model.contact_positions(q0[None])
    z_floor = min(float(v[0, :, 2].min()) for v in pts0.values())
    q0[ix("pelvis_ty")] -= z_floor

    # Foot points (contact points of each foot plus the mtp centre) and their default positions.
    specs, per_side, tip0_by_side = [], {}, {}
    for side, c in model.contacts.items():
        bodies = list(c.point_bodies)
        p_B = list(np.asarray(c.p_BC, float))
        toes_body = f"toes_{side}"
        names = [f"{side}:{n}" for n in c.point_names]
        has_toes = model.plant.HasBodyNamed(toes_body)
        if has_toes:
            bodies.append(toes_body)
            p_B.append(np.zeros(3))
            names.append(f"{side}:mtp_centre")
        sp = [MarkerSpec(n, b, p) for n, b, p in zip(names, bodies, p_B) if b != toes_body or n.endswith("mtp_centre")]
        p_def = model.points_positions(q0, [s.body for s in sp], np.array([s.p_BM for s in sp]))
        on_toes = np.array([s.body == toes_body for s in sp])
        heel_pts = p_def[[i for i, s_ in enumerate(sp) if s_.body != toes_body]]
        heel0 = heel_pts[np.argsort(heel_pts[:, 0])[:2]].mean(axis=0)
        mtp0 = p_def[-1] if has_toes else heel_pts[np.argsort(heel_pts[:, 0])[-2:]].mean(axis=0)
        on_toe_body = [i for i, b in enumerate(c.point_bodies) if b == toes_body]
        if has_toes and on_toe_body:
            tips = model.points_positions(q0, [c.point_bodies[i] for i in on_toe_body], np.asarray(c.p_BC, float)[on_toe_body])
            tip0_by_side[side] = tips[np.argmax(tips[:, 0])]
        else:
            tip0_by_side[side] = None
        per_side[side] = (len(specs), len(sp), p_def, on_toes, heel0, mtp0)
        specs += sp

    # Prescribed pelvis and trunk coordinates.
    qs = np.tile(q0, (T, 1))
    phi = 2 * np.pi * times / g.period_s
    qs[:, ix("pelvis_tx")] = q0[ix("pelvis_tx")] + g.speed_mps * times
    qs[:, ix("pelvis_ty")] = q0[ix("pelvis_ty")] - 0.06 - 0.015 * np.cos(2 * phi)
    qs[:, ix("pelvis_tz")] = q0[ix("pelvis_tz")] + 0.02 * np.sin(phi - 0.35)
    qs[:, ix("pelvis_rotation")] = np.radians(4.0) * np.sin(phi)
    qs[:, ix("pelvis_list")] = np.radians(2.5) * np.sin(phi - 0.4)
    qs[:, ix("pelvis_tilt")] = np.radians(2.0) * np.cos(2 * phi)
    for n, a, ph in (("lumbar_rotation", -3.0, 0.0), ("lumbar_bending", -2.0, -0.4), ("lumbar_extension", 0.0, 0.0)):
        if n in model.coordinate_names:
            qs[:, ix(n)] = np.radians(a) * np.sin(phi + ph)

    # Foot targets: right heel strike at t = 0, left half a cycle later.
    alpha = 0.30 * stride  # the flat foot lies under the pelvis near mid-stance
    targets = np.empty((T, len(specs), 3))
    stance = np.zeros((T, 2), dtype=bool)
    sides = ("r", "l")
    events = []
    for j, side in enumerate(sides):
        shift = 0.0 if side == "r" else 0.5
        paths = _foot_paths(times, g, side_offset=shift, strike=strike)
        off_x = (paths[4] + shift) * stride + alpha
        dy = np.array([(lateral_steps or {}).get((side, int(k)), 0.0) for k in paths[4]])
        dy_next = np.array([(lateral_steps or {}).get((side, int(k) + 1), 0.0) for k in paths[4]])
        start, n, p_def, on_toes, heel0, mtp0 = per_side[side]
        targets[:, start : start + n] = _foot_targets(p_def, on_toes, heel0, mtp0, paths, off_x, stride, g,
                                                      offsets_y=dy, offsets_y_next=dy_next, strike=strike, tip0=tip0_by_side[side])
        mtp_name = f"mtp_angle_{side}"
        if mtp_name in model.coordinate_names:
            qs[:, ix(mtp_name)] = _toe_up_sign(model, q0, side) * paths[1]
        stance[:, j] = paths[2] != 3
        kcyc = np.arange(-2, int(duration_s / g.period_s) + 2)
        for kc in kcyc:
            for kind, frac in (("foot_strike", 0.0), ("foot_off", g.toe_off)):
                te = (kc + shift + frac) * g.period_s
                if times[0] <= te <= times[-1]:
                    events.append(Event(float(te), side.upper(), kind))
    events.sort(key=lambda e: e.time_s)

    free = np.array([i for i, n in enumerate(model.coordinate_names)
                     if n.endswith(("_r", "_l")) and not n.startswith(("pelvis", "mtp_angle")) and not model.locked[i]])
    q_seed = qs[0].copy()
    for n, deg in (("hip_flexion", 20.0), ("knee_angle", -40.0), ("ankle_angle", 5.0)):
        for side in sides:
            if f"{n}_{side}" in model.coordinate_names:
                q_seed[ix(f"{n}_{side}")] = np.radians(deg)

    # Reference centres of pressure: each foot's CoP runs from its heel to its mtp centre over its
    # stance; in double stance the load moves from the trailing to the leading foot (cosine ramp).
    w_trail, trail, cop_ref = _load_sharing(times, g, stance, targets, per_side, sides, alpha, strike=strike, lateral_steps=lateral_steps)
    zmp_ref = np.where(stance.all(axis=1)[:, None],
                       w_trail[:, None] * cop_ref[np.arange(T), trail] + (1 - w_trail[:, None]) * cop_ref[np.arange(T), 1 - trail],
                       cop_ref[np.arange(T), np.argmax(stance, axis=1)])

    # Balance: shift the pelvis horizontally until the ZMP of the full multibody dynamics follows
    # the reference (fixed-point iterations; the correction uses the inverted-pendulum sensitivity
    # ZMP ≈ x − ẍ/ω², and the legs are re-solved each time so the feet stay planted).
    Q = None
    zmp_err = np.inf
    for it in range(n_balance_iterations + 1):
        frames = [(targets[t], qs[t]) for t in range(T)]
        Q, worst = _solve_legs(model, frames, specs, free, q_seed, warm=Q)
        if worst > 1e-4:
            raise SolveError(f"synthetic walking: the {model_name} model cannot follow the prescribed foot paths "
                             f"(worst miss {worst * 1000:.2f} mm); change speed_mps/period_s")
        spline = make_interp_spline(times, Q, k=5)
        q, qd, qdd = spline(times), spline.derivative(1)(times), spline.derivative(2)(times)
        wrench = total_external_wrench(model, q, qd, qdd)
        zmp = np.column_stack([-wrench[:, 1] / wrench[:, 5], wrench[:, 0] / wrench[:, 5]])
        e = zmp - zmp_ref[:, :2]
        zmp_err = float(np.sqrt(np.mean(np.sum(e**2, axis=1))))
        if it == n_balance_iterations or zmp_err < 1e-3:
            break
        com = model.com_position(Q)
        d = _lipm_correction(times, com[:, 2], e, -float(model.gravity_W[2]))
        # pelvis_tx is along world X; pelvis_tz along OpenSim Z = world -Y.
        qs[:, ix("pelvis_tx")] += d[:, 0]
        qs[:, ix("pelvis_tz")] -= d[:, 1]

    kin = Kinematics(times=times, coordinate_names=model.coordinate_names, q=q, qd=qd, qdd=qdd,
                     derivative_method="exact (quintic spline of the generated poses)", model_name=model.name,
                     info={"generator": "gaitopt.synthetic", "foot_target_max_miss_m": worst, "zmp_rms_error_m": zmp_err})

    cpos = model.contact_positions(q)
    trail_ref = [(cop_ref[t, trail[t]], int(trail[t])) if stance[t].all() else None for t in range(T)]
    lead_ref = [(cop_ref[t, 1 - trail[t]], int(1 - trail[t])) if stance[t].all() else None for t in range(T)]
    f, cop, tau = _split(wrench, stance, w_trail, trail_ref, lead_ref, sides)
    loaded = np.linalg.norm(f, axis=2) > 0
    inside = []
    for j, side in enumerate(sides):
        for t in np.flatnonzero(loaded[:, j]):
            inside.append(bool(_inside_polygon(cop[t, j, :2][None], cpos[side][t, :, :2])[0]))
    bodies = tuple(model.contacts[s].body for s in sides)
    loads = ContactLoads(times=times, sides=sides, bodies=bodies, f_W=f, p_WCp=cop, free_moment=tau, in_contact=stance.copy(),
                         unmatched_W=np.zeros((T, 6)), source="truth", info={"split": "cosine ramp trailing->leading; CoP nearest trailing mtp / leading heel"})

    # Markers.
    p_WM = model.marker_positions(q)
    rng = np.random.default_rng(seed)
    if noise_m > 0:
        p_WM = p_WM + rng.normal(0.0, noise_m, p_WM.shape)
    if gap_fraction > 0:
        gaps = rng.random(p_WM.shape[:2]) < gap_fraction
        p_WM[gaps] = np.nan
    plates = []
    nan4 = np.full((4, 3), np.nan)
    for j in range(2):
        plates.append(ForcePlate(index=j + 1, plate_type=0, rate_hz=rate_hz, times=times, f_W=f[:, j], p_WCp=cop[:, j], free_moment=tau[:, j],
                                 corners_W=nan4, f_W_resampled=f[:, j].copy(), p_WCp_resampled=cop[:, j].copy(), free_moment_resampled=tau[:, j].copy(), threshold_n=20.0))
    prov = Provenance(source=f"gaitopt.synthetic.make_walking_trial(seed={seed}, noise_m={noise_m}, gap_fraction={gap_fraction})",
                      units={"points": "m", "force": "N", "moment": "Nm"}, lab_vertical_axis="+z", R_WL=np.eye(3),
                      notes=("synthetic: virtual split-belt plates, plate 1 right foot, plate 2 left foot",))
    trial = Trial(times=times, marker_names=model.marker_names, p_WM=p_WM, rate_hz=rate_hz, forceplates=tuple(plates), events=tuple(events),
                  subject=Subject(mass_kg=mass_kg, height_m=height_m, name="synthetic"), provenance=prov)
    return SyntheticTrial(trial=trial, model_name=model_name, height_m=height_m, mass_kg=mass_kg, markerset=markerset, kinematics=kin,
                          loads=loads, wrench_W=wrench, cop_inside_fraction=float(np.mean(inside)) if inside else 0.0)


def _heel_world(targets_t, side_info):
    start, n, p_def, on_toes, heel0, mtp0 = side_info
    pts = targets_t[start : start + n]
    order = np.argsort(p_def[:, 0])[:2]
    return pts[order].mean(axis=0)


def _toe_up_sign(model, q0, side):
    """+1 if increasing ``mtp_angle_<side>`` lifts the toe tip, else -1 (from forward kinematics)."""
    c = model.contacts[side]
    k = [i for i, b in enumerate(c.point_bodies) if b.startswith("toes")]
    if not k:
        return 1.0
    q1 = q0.copy()
    q1[model.coordinate_index(f"mtp_angle_{side}")] += 0.1
    z0 = model.points_positions(q0, [c.point_bodies[k[0]]], c.p_BC[k[:1]])[0, 2]
    z1 = model.points_positions(q1, [c.point_bodies[k[0]]], c.p_BC[k[:1]])[0, 2]
    return 1.0 if z1 > z0 else -1.0


def _load_sharing(times, g, stance, targets, per_side, sides, alpha, *, strike="heel", lateral_steps=None):
    """Trailing-foot load share, trailing foot index and reference CoP per foot (T, 2, 3).

    Heel strike: the CoP runs from the heel to the mtp centre over the stance.  Forefoot strike: it
    starts at the mtp centre, moves back to mid-foot while the heel comes down, then forward again.
    """
    T = len(times)
    w = np.zeros(T)
    trail = np.zeros(T, dtype=int)
    cop = np.zeros((T, 2, 3))
    for j, side in enumerate(sides):
        shift = 0.0 if side == "r" else 0.5
        c = times / g.period_s - shift
        ph = c - np.floor(c)
        u = np.clip(ph / g.toe_off, 0.0, 1.0)
        start, n, p_def, on_toes, heel0, mtp0 = per_side[side]
        k = np.floor(c)
        dy = np.array([(lateral_steps or {}).get((side, int(kk)), 0.0) for kk in k])
        off = np.column_stack([(k + shift) * g.speed_mps * g.period_s + alpha, dy, np.zeros(T)])
        heel, mtp = heel0 + off, mtp0 + off
        if strike != "heel":
            r = g.heel_rocker_end / g.toe_off
            u = np.where(u < r, 1.0 - 0.5 * u / r, 0.5 + 0.5 * (u - r) / (1.0 - r))
        cop[:, j] = heel + u[:, None] * (mtp - heel)
        cop[:, j, 2] = 0.0
        # This foot trails while its phase is in [0.5, toe_off): the other foot has just struck.
        trailing = (ph >= 0.5) & (ph < g.toe_off)
        trail[trailing] = j
        prog = np.clip((ph - 0.5) / (g.toe_off - 0.5), 0, 1)
        w[trailing] = 0.5 * (1 + np.cos(np.pi * prog[trailing]))
    return w, trail, cop


def _lipm_correction(times, z_com, zmp_error_xy, g):
    """Horizontal CoM shift (T, 2) that moves the ZMP by ``-zmp_error_xy`` under the inverted pendulum.

    With ``ZMP = x − ẍ/ω²`` and ``ω² = (g + z̈)/z``, solves ``Δ − D²Δ/ω² = −e`` by regularised
    least squares (finite differences), so the shift stays small where the equation is indifferent.
    """
    from scipy.sparse import diags, identity, vstack
    from scipy.sparse.linalg import lsqr

    T = len(times)
    dt = float(np.mean(np.diff(times)))
    zdd = np.gradient(np.gradient(z_com, dt), dt)
    w2 = (g + zdd) / z_com
    D2 = diags([np.ones(T - 2), -2 * np.ones(T - 2), np.ones(T - 2)], [0, 1, 2], shape=(T - 2, T)) / dt**2
    A = identity(T, format="csr")[1:-1] - diags(1.0 / w2[1:-1]) @ D2
    M = vstack([A, 0.05 * identity(T)]).tocsr()
    out = np.empty((T, 2))
    for a in range(2):
        b = np.concatenate([-zmp_error_xy[1:-1, a], np.zeros(T)])
        out[:, a] = lsqr(M, b, atol=1e-12, btol=1e-12, iter_lim=20000)[0]
    return out


def make_treadmill_trial(
    *,
    model_name: str = "humanoid",
    height_m: float = 1.75,
    mass_kg: float = 72.0,
    markerset: str = "plugin_gait",
    duration_s: float = 3.4,
    rate_hz: float = 100.0,
    speed_mps: float = 0.95,
    period_s: float = 1.1,
    noise_m: float = 0.0,
    gap_fraction: float = 0.0,
    seed: int = 0,
    n_balance_iterations: int = 4,
    strike: str = "heel",
    crossover_steps=(("r", 1), ("l", 2)),
    crossover_m: float = 0.15,
    belt_length_m: float = 2.0,
    belt_width_m: float = 0.5,
) -> SyntheticTrial:
    """Synthetic walking on an instrumented split-belt treadmill, with exact truth.

    The walk of :func:`make_walking_trial` seen from a frame moving forward with the subject at the
    walking speed ``v`` (a Galilean change of frame, so the dynamics and the loads are exactly the
    same): the subject stays in place while each stance foot moves backwards with the belt at
    ``-v``.  Two long plates lie side by side, their border on the line ``y = 0`` between the feet:
    plate 1 is the right belt (``y < 0``), plate 2 the left belt.  On the footprints listed in
    ``crossover_steps`` the foot lands ``crossover_m`` towards the other side, wholly on the other
    belt, so that a plate is loaded by either foot and, in double stance, by both at once.  Each plate
    reads the summed wrench of the feet standing on it.

    Parameters
    ----------
    model_name, height_m, mass_kg, markerset, duration_s, rate_hz, speed_mps, period_s, noise_m, gap_fraction, seed, n_balance_iterations, strike
        As :func:`make_walking_trial` (``speed_mps`` is the belt speed).
    crossover_steps : sequence of (str, int)
        ``(side, footprint index)`` of the steps that land on the other belt (footprint 0 of the
        right foot is its strike at t = 0; the left foot's footprint k strikes at ``(k + 0.5) period``).
    crossover_m : float
        Lateral shift of those footprints towards the other side, m (default 0.15: the humanoid's
        sole points lie 0.064-0.128 m from the midline, so the shifted foot is wholly across it).
    belt_length_m, belt_width_m : float
        Plate size, m (default 2.0 x 0.5).

    Returns
    -------
    SyntheticTrial
        ``loads`` are the true per-foot loads; ``trial.forceplates`` the two belts; the belt velocity
        ``[-v, 0, 0]`` (m/s, world) is ``kinematics.info["belt_velocity_W"]`` and the belt under each
        foot per frame (0 right belt, 1 left belt, -1 in swing), shape (T, 2), is
        ``kinematics.info["foot_plate"]`` and ``loads.info["foot_plate"]``.

    Raises
    ------
    gaitopt.errors.SolveError
        As :func:`make_walking_trial`, and when a stance foot would straddle the two belts.
    """
    if strike not in ("heel", "forefoot"):
        raise ValueError(f"strike must be 'heel' or 'forefoot', got {strike!r}")
    lateral = {}
    for side, k in crossover_steps:
        if side not in ("r", "l"):
            raise ValueError(f"crossover_steps: side must be 'r' or 'l', got {side!r}")
        lateral[(side, int(k))] = crossover_m if side == "r" else -crossover_m
    syn = _make_trial(model_name=model_name, height_m=height_m, mass_kg=mass_kg, markerset=markerset, duration_s=duration_s,
                      rate_hz=rate_hz, speed_mps=speed_mps, period_s=period_s, noise_m=noise_m, gap_fraction=gap_fraction,
                      seed=seed, n_balance_iterations=n_balance_iterations, strike=strike, lateral_steps=lateral)
    model = load_model(model_name, height_m=height_m, mass_kg=mass_kg, markerset=markerset)
    return _to_treadmill(syn, model, speed_mps, belt_length_m=belt_length_m, belt_width_m=belt_width_m)


def _to_treadmill(syn: SyntheticTrial, model, v: float, *, belt_length_m: float, belt_width_m: float) -> SyntheticTrial:
    """Express an overground synthetic trial in the frame moving at ``v`` along +X, on two belt plates."""
    kin, loads, trial = syn.kinematics, syn.loads, syn.trial
    t = kin.times
    T = len(t)
    shift = np.zeros((T, 3))
    shift[:, 0] = v * t
    ix = model.coordinate_index("pelvis_tx")
    q, qd = kin.q.copy(), kin.qd.copy()
    q[:, ix] -= v * t
    qd[:, ix] -= v
    x_mid = float(np.mean(model.com_position(q)[:, 0]))
    # Which belt each foot stands on (0 right, 1 left; -1 in swing), from its sole points.
    cpos = model.contact_positions(q)
    foot_plate = np.full((T, 2), -1, dtype=int)
    for j, side in enumerate(loads.sides):
        y = cpos[side][:, :, 1]
        st = loads.in_contact[:, j]
        right, left = (y < 0).all(axis=1), (y > 0).all(axis=1)
        if np.any(st & ~right & ~left):
            raise SolveError(f"synthetic treadmill: the {side} stance foot straddles the two belts; change crossover_m")
        foot_plate[st & right, j] = 0
        foot_plate[st & left, j] = 1
    p_cop = loads.p_WCp - shift[:, None, :]
    new_loads = dataclasses.replace(loads, p_WCp=p_cop, info={**loads.info, "foot_plate": foot_plate})
    M = syn.wrench_W[:, :3] - np.cross(shift, syn.wrench_W[:, 3:])  # moment about the new origin
    wrench = np.column_stack([M, syn.wrench_W[:, 3:]])
    plates = []
    hw, hl = belt_width_m, belt_length_m / 2
    for k, (y0, y1) in enumerate(((-hw, 0.0), (0.0, hw))):
        on = foot_plate == k  # (T, 2)
        f = np.where(on[:, :, None], loads.f_W, 0.0).sum(axis=1)
        m = np.zeros((T, 3))
        for j in range(2):
            pj = np.nan_to_num(p_cop[:, j])
            m += np.where(on[:, j, None], np.cross(pj, loads.f_W[:, j]) + loads.free_moment[:, j, None] * np.array([0.0, 0.0, 1.0]), 0.0)
        cop, tau = cop_from_wrench(f, m, 0.0, min_force=1e-9)
        corners = np.array([[x_mid + hl, y1, 0.0], [x_mid + hl, y0, 0.0], [x_mid - hl, y0, 0.0], [x_mid - hl, y1, 0.0]])
        plates.append(ForcePlate(index=k + 1, plate_type=0, rate_hz=trial.rate_hz, times=t, f_W=f, p_WCp=cop, free_moment=tau,
                                 corners_W=corners, f_W_resampled=f.copy(), p_WCp_resampled=cop.copy(), free_moment_resampled=tau.copy(),
                                 threshold_n=20.0))
    v_g = np.array([-v, 0.0, 0.0])
    new_kin = dataclasses.replace(kin, q=q, qd=qd, info={**kin.info, "belt_velocity_W": v_g, "foot_plate": foot_plate})
    prov = dataclasses.replace(trial.provenance, source=trial.provenance.source.replace("make_walking_trial", "make_treadmill_trial"),
                               notes=(f"synthetic split-belt treadmill: belt speed {v:g} m/s; plate 1 right belt (y < 0), plate 2 left belt (y > 0)",))
    new_trial = dataclasses.replace(trial, p_WM=trial.p_WM - shift[:, None, :], forceplates=tuple(plates), provenance=prov)
    return dataclasses.replace(syn, trial=new_trial, kinematics=new_kin, loads=new_loads, wrench_W=wrench)
