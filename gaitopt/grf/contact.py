"""Foot–floor contact from kinematics: heights and speeds of the sole contact points, with hysteresis.

Method
------
1. Sole points ``p_WC`` (each foot's :class:`~gaitopt.model.model.ContactSpec`) by forward kinematics,
   their velocities by central differences of those positions (the coordinates are already smooth), taken
   relative to the floor's velocity: zero overground, the belt's on a treadmill (estimated from the feet,
   :func:`estimate_ground_velocity`, unless given; accepted only when the body's net horizontal velocity
   is less than half of it, i.e. when the body stays in place as on a treadmill).
2. Every sole point's *rest height*: the median of its height over the frames where it is slow (speed
   below the threshold below), i.e. where it bears load; a model sole point rarely sits exactly on the
   floor (marker placement, soft tissue, shoe sole), so heights are measured from it.  Rest heights are
   trusted within ``rest_tolerance`` (default 0.08 m) of the floor.
3. The floor height ``z_floor``: from the force plates when given (median height of their corners, or of
   their loaded centres of pressure), otherwise the lower of the feet's median point rest heights.
4. Thresholds come from the data, not from one trial:

   - speed: ``v_on = 0.5 · v_walk`` (``v_walk`` the median horizontal speed of the whole-body centre of
     mass), never below 0.2 m/s so that standing still still has a usable threshold;
   - height: ``h_on = 3 σ_rest`` where ``σ_rest`` is the median over the points of the robust spread
     (1.4826·MAD) of a point's height over its slow frames (the model/kinematics noise of a foot at rest),
     within [0.01 m, ``rest_tolerance``] (0.01 m is about the resolution of marker-based foot
     kinematics).

   Hysteresis: a point becomes active when its height is below ``h_on`` *and* its speed below ``v_on``;
   it stays active until its height exceeds ``h_off = 1.5 h_on`` or its speed ``v_off = 1.5 v_on``.
   A foot is in contact while any of its points is active; contacts shorter than ``min_duration`` (default
   0.03 s, shorter than any physiological stance) are dropped.
5. Contact is unilateral: a sole point on the floor cannot move away from it.  A foot has left the floor at
   the first frame where every one of its active points is above its rest height and rising faster than
   ``3 σ_vz`` (``σ_vz`` the median over the points of the robust spread of a point's vertical velocity over
   its slow frames: the vertical-velocity noise of a foot at rest), whatever the hysteresis would hold; it
   stays off for the rest of that contact (``release_rising``).  A point still at or below its rest height
   may rise while loaded (the sole and soft tissue decompress as the load leaves), and one point rising
   while others bear load is a foot rolling over (heel rise), so neither ends a contact.  Running needs
   this: the thresholds scale with the running speed (``v_off`` = 2.9 m/s, ``h_off`` = 49 mm for the
   shipped humanoid on the shared running trial at 3.8 m/s) and the toe leaves rising at 1.6 m/s, so the
   hysteresis alone held each contact 10-30 ms into the flight phase, where the smoothed kinematics'
   wrench then put up to 90 N on the foot (31 of 146 flight frames; none with the rule; per-foot
   vertical RMSE 13.7 / 10.1 %BW either way).  Where the model's foremost sole point lies behind the true
   last point of contact it rises before the foot leaves: on the same trial with the scaled Rajagopal model
   and its IK weights the contacts end 20-40 ms before the plates unload, and the per-foot vertical RMSE
   is 6.2 / 5.9 %BW against 5.9 / 5.5 without the rule (its flight phases are zero either way).
6. Rest heights per stance (``rest_per_stance``): after a first pass with one rest height per point, each
   stance gets its own (the median over that stance's slow frames; the trial's where a point has fewer
   than :data:`MIN_REST_FRAMES`), and the rule runs again (until the contacts settle, at most
   :data:`MAX_STANCE_PASSES` times).  A footprint's floor, the shoe's compression and the model's sole
   error differ from step to step (``walking2.c3d``: a point's levels in three stances spread by up to 17 mm); a swing
   is measured against the stance before it up to its middle and against the stance it lands in after.
   Off by default: on the shared and held-out trials it moves no foot strike (there the onset is decided
   by the speed threshold, see :mod:`gaitopt.gait.events`) and it moved PiG_Motion3_FF's right-foot CoP
   median error from 32.1 to 35.4 mm (``gaitopt run`` with its static trial); use it where the floor
   level changes between steps (a step down: ``tests/test_grf.py``).

7. Landing (``landing``, off by default; :func:`gaitopt.gait.detect_events` uses it for the foot strikes
   of the ``estimated`` source only): the mirror of item 5's release.  A point above its rest height and
   still descending faster than ``3 σ_vz`` has not landed, and does not open a contact (it may once it
   is at or below its rest height, or slower than that).  At a walking heel strike the low-passed heel
   enters the ``h_on`` band while still descending at its fastest (PiG_Motion3_FF: 7 mm above its level,
   0.31 m/s down, 33 ms before the plate reads 20 N) and reaches its level about when the plate loads.
   Measured with ``studies/gait_events_study.py --landing-grf`` (median |Δt| of the estimate's foot
   strikes against the plates', without -> with :func:`gaitopt.gait.events.landed_strikes`):
   PiG_Motion3_FF 38.2 -> 18.2 ms, Vicon_analysis 27.1 -> 5.1, pc_real 21.1 -> 12.8, synthetic at
   0.8 m/s 14.7 -> 12.0, the other trials within 0.2 ms; against the files' events gait-pig-nz 9.6 ->
   26.6 ms (its left heel is 10 mm above its level at the file's strikes).  Not used for the GRF
   estimate: there the total wrench of low-passed kinematics starts its heel-strike rise early, and a
   later opening puts that early rise on the trailing foot (GRF estimated on these contacts, per-foot
   RMSE against the plates: Vicon_analysis vertical 5.2 -> 7.7 %BW; CoP median error 2-4 mm larger on
   PiG_Motion3_FF, TYPE-3 and both running rows; better vertical on gait-pig, Eb015pi, gait-pig-nz).
   Two alternatives, measured on the study's kinematics outside the study: half the landing approach
   speed as the threshold (the half-way crossing of a low-passed velocity step lies at the step; the
   approach speed the fastest descent since the point last moved up, never below ``3 σ_vz``) gave
   Vicon_analysis 24 ms; the vertical motion alone cannot replace the speed condition, since on
   subject01 and gait-pig the heel is at its level and not descending 50-70 ms before the plate loads,
   skimming the floor at 1.4-2.4 m/s.

   Why the estimate's contacts open 25-42 ms before the plates load (session 8, the held-out trials of
   ``studies/split_diagnosis.py`` through :func:`gaitopt.pipeline.run` and this detection on its kinematics,
   every plate onset): at the opening frame the lowest sole point is 4-10 mm above its rest height and
   descending at 0.27-0.33 m/s, near its fastest; at the plate onset it is within 4 mm of its level (-3.9 to
   +2.6 mm) and still descending at 0.20-0.27 m/s, and its descent ends 30-60 ms after the plate loads, 6-12
   mm below its level (PiG_Motion3_FF cut-off 7.4 Hz, Vicon_analysis 7.7 Hz).  The kinematics spread the
   heel's arrest over their bandwidth, so a rule waiting for the downward velocity to be arrested would
   open 30-60 ms late.  The same bandwidth spreads
   the total wrench: 20-30 ms before the onset the kinematics' total vertical force is 9-15 %BW above the
   plates' sum (PiG_Motion3_FF right, 20 ms before: 118.8 vs 103.9 %BW; Vicon_analysis right, 17 ms
   before: 124.7 vs 110.0), and the plate of the landing foot low-passed at the kinematics' cut-off
   (2nd-order Butterworth, zero lag) carries 0.4-6 %BW at the opening frame and 13-17 %BW 8-10 ms before the raw
   onset.  At the kinematics' bandwidth the opening is not early; against the raw plates the early rise of
   the wrench lands on one foot or the other whichever frame opens the contact (a later opening puts it on
   the trailing foot: the landing rule above, and :func:`gaitopt.grf.split_wrench`'s
   ``landing_regularization``, measured there).  The opposite error, at 50 Hz: gait-pig's left foot,
   landing at 1.50 s beside no plate, is at its level (-1.4 mm) but moving at 1.21 m/s (``v_off`` 0.99) and
   opens at 1.54 s, while the right plate already unloads (105.6 %BW at 1.48 s, 72.2 at 1.54): that late
   opening is the right foot's +21.6 %BW in push-off double support, the held-out worst window.
8. Pressed points (``ContactState.pressed_in_contact``, always computed; :func:`gaitopt.gait.detect_events`
   uses it for the foot offs of the ``estimated`` source only): an active point more than ``h_on`` below its
   rest height (beyond the 3 σ noise of a point at rest) is pressed into the floor, and its speed does not
   release it (it still leaves above ``h_off`` and by item 5).  A rigid model foot rolling over its toes at
   push-off rotates its toe point into the floor, where it slides: ``Eb015pi.c3d`` (0.3 m/s), toe point
   45-52 mm below its level sliding at 0.3-0.4 m/s (> ``v_off``) while the plate still carries 77-79 N; its
   contacts closed 45-54 ms before the plate unloaded.  Not used for the GRF estimate: estimated on these
   contacts, Eb015pi's per-foot vertical RMSE goes 13.8 -> 14.5 %BW (the other trials' within 0.05 %BW),
   measured with ``studies/gait_events_study.py --landing-grf`` with the rule in the estimate's contacts.

9. Given points (``points``): the detection runs on sole point positions other than the fitted coordinates',
   e.g. :func:`sole_points_from_markers` (the foot moved with its measured markers, at their bandwidth), every
   threshold (rest heights, ``h_on``, the vertical-velocity noise) coming from those points; the speed
   threshold ``v_on`` stays the body's (from the fitted coordinates).  :func:`gaitopt.gait.detect_events`
   with ``marker_landing=True`` uses it for the landing only; the GRF estimate never does.

Nothing in the rule is specific to which part of the foot lands first: each sole point has its own rest
height, and the first point to come to rest starts the contact.  Checked (``tests/test_treadmill.py``) on
the synthetic walk with heel strikes and with forefoot strikes (the first active points are the heel
points, resp. forefoot points; strikes 30 ms early either way, the generator's minimum-jerk landings
being slow just before contact, and offs 38 ms late, its toe tip leaving from rest; 48 ms before the
generator kept the foot moving through toe off), on the synthetic split-belt treadmill (belt speed
found within 0.01 m/s; the same event times as overground) and on the shared treadmill running trial
(heel strikes at 3.8 m/s, OpenSim IK on the Rajagopal model: strikes 0-10 ms late, offs 20-40 ms early against
the plates, see item 5).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from gaitopt.errors import Finding, ModelError
from gaitopt.frames import skew
from gaitopt.io.trial import Event
from gaitopt.signal import true_runs

__all__ = ["ContactState", "detect_contacts", "warn_if_no_contact", "floor_height_from_plates", "contact_events", "walking_speed", "walking_direction", "walking_heading",
           "estimate_ground_velocity",
           "sole_points_from_markers"]


@dataclass(frozen=True)
class ContactState:
    """Contact of each foot and each of its sole points over a trial.

    Attributes
    ----------
    times : ndarray, shape (T,)
        s.
    sides : tuple of str, length F
    bodies : tuple of str, length F
        Body each foot's loads are applied to.
    p_WC : tuple of ndarray, each shape (T, C_f, 3)
        Sole point positions per foot, m, world frame.
    point_active : tuple of ndarray of bool, each shape (T, C_f)
        Points allowed to carry force.
    in_contact : ndarray of bool, shape (T, F)
    floor_height : float
        Floor height ``z_floor`` in world, m.
    floor_source : str
        ``"plates"``, ``"feet"`` or ``"given"``.
    rest_offset : tuple of ndarray, each shape (C_f,)
        Rest height of each sole point above the floor, m.
    height_on, height_off : float
        Height thresholds above the rest level, m.
    speed_on, speed_off : float
        Speed thresholds, m/s.
    info : dict
        ``walking_speed`` (m/s), ``rest_spread_median`` (m), ``ground_velocity`` (m/s), ``rest``
        (``"per stance"`` or ``"per trial"``), ``passes`` (detection passes run).
    rest_offset_t : tuple of ndarray, each shape (T, C_f), optional
        Rest height of each sole point above the floor at each frame, m: the rest height of the stance
        the frame belongs to (:func:`detect_contacts` with ``rest_per_stance``), else ``rest_offset``.
    landed_in_contact : ndarray of bool, shape (T, F), optional
        The feet in contact under the landing rule (module docstring, item 7), from the same detection
        (same positions, thresholds and rest heights): ``in_contact`` itself when detected with
        ``landing=True``.  :func:`gaitopt.gait.detect_events` delays the estimate's foot strikes to its
        openings.
    pressed_in_contact : ndarray of bool, shape (T, F), optional
        The feet in contact when a point pressed below its rest height is not released by its speed (module
        docstring, item 8), from the same detection (its release and landing rules included).
        :func:`gaitopt.gait.detect_events` delays the estimate's foot offs to its closings.
    """

    times: np.ndarray
    sides: tuple
    bodies: tuple
    p_WC: tuple
    point_active: tuple
    in_contact: np.ndarray
    floor_height: float
    floor_source: str
    rest_offset: np.ndarray
    height_on: float
    height_off: float
    speed_on: float
    speed_off: float
    info: dict = field(default_factory=dict)
    rest_offset_t: tuple | None = None
    landed_in_contact: np.ndarray | None = None
    pressed_in_contact: np.ndarray | None = None

    def __post_init__(self):
        T, F = len(self.times), len(self.sides)
        if self.in_contact.shape != (T, F):
            raise ValueError(f"ContactState.in_contact: expected {(T, F)}, got {self.in_contact.shape}")
        for name in ("landed_in_contact", "pressed_in_contact"):
            m = getattr(self, name)
            if m is not None and m.shape != (T, F):
                raise ValueError(f"ContactState.{name}: expected {(T, F)}, got {m.shape}")
        for p, a in zip(self.p_WC, self.point_active):
            if p.shape[0] != T or a.shape != p.shape[:2]:
                raise ValueError("ContactState: p_WC / point_active shapes disagree")


def floor_height_from_plates(plates) -> float | None:
    """Floor height from force plates, m (None if the plates give no usable height).

    Parameters
    ----------
    plates : sequence of gaitopt.io.trial.ForcePlate

    Returns
    -------
    float or None
        Median height of the plate corners; if no corner is finite, median height of the loaded CoPs.
    """
    z = [c[:, 2] for c in (np.asarray(p.corners_W, float) for p in plates) if np.isfinite(c[:, 2]).any()]
    if z:
        z = np.concatenate(z)
        return float(np.median(z[np.isfinite(z)]))
    zc = [np.asarray(p.p_WCp, float)[:, 2] for p in plates]
    zc = np.concatenate(zc) if zc else np.array([])
    zc = zc[np.isfinite(zc)]
    return float(np.median(zc)) if len(zc) else None


def walking_speed(model, q: np.ndarray, times: np.ndarray, *, ground_velocity=None) -> float:
    """Median horizontal speed of the whole-body centre of mass relative to the floor, m/s.

    Parameters
    ----------
    model : gaitopt.model.model.Model
    q : ndarray, shape (T, nq)
    times : ndarray, shape (T,), s
    ground_velocity : array_like, shape (2,) or (3,), optional
        Floor (treadmill belt) velocity, m/s, world frame; default zero.

    Returns
    -------
    float
    """
    if len(times) < 3:
        return 0.0
    com = model.com_position(q)
    v = np.gradient(com, times, axis=0)[:, :2]
    if ground_velocity is not None:
        v = v - np.asarray(ground_velocity, float).reshape(-1)[:2]
    return float(np.median(np.linalg.norm(v, axis=1)))


def walking_direction(model, q: np.ndarray) -> np.ndarray:
    """Horizontal unit vector of progression, world frame: the pelvis' net displacement over the trial, or, when it
    moves less than 0.2 m (a treadmill, walking on the spot), the direction the pelvis faces (its body x axis, the
    anterior axis of OpenSim-style models and the shipped humanoid, mean over the trial's horizontal projections).

    Without the heading a treadmill trial recorded facing world -x (a lab whose x axis points backwards, a TRC turned
    180°) read as walking backwards: its Zeni strikes and offs swapped, its per-cycle AP force and pelvis tilt
    inverted.  World +X only when the pelvis faces no horizontal direction on average (never in gait).

    Parameters
    ----------
    model : gaitopt.model.model.Model
    q : ndarray, shape (T, nq)

    Returns
    -------
    ndarray, shape (2,)
    """
    q = np.atleast_2d(q)
    base = model.floating_base_body()
    p = model.points_positions(q[[0, -1]], [base], np.zeros((1, 3)))[:, 0, :2]
    d = p[1] - p[0]
    n = float(np.linalg.norm(d))
    if n > 0.2:
        return d / n
    frames = q[np.unique(np.linspace(0, len(q) - 1, min(len(q), 50)).round().astype(int))]
    ends = model.points_positions(frames, [base, base], np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    x = ends[:, 1, :2] - ends[:, 0, :2]
    h = x.mean(axis=0)
    nh = float(np.linalg.norm(h))
    return h / nh if nh > 0.1 else np.array([1.0, 0.0])


def walking_heading(model, q: np.ndarray) -> float:
    """Heading of :func:`walking_direction`, rad about the vertical from world +x: where the friction pyramids of the
    split and of the consistent solve put their first facet (a pyramid along the lab's axes is another cone in a lab
    turned to the walk).

    Parameters
    ----------
    model : gaitopt.model.model.Model
    q : ndarray, shape (T, nq)

    Returns
    -------
    float
    """
    u = walking_direction(model, q)
    return float(np.arctan2(u[1], u[0]))


def estimate_ground_velocity(p_WC, v_WC) -> np.ndarray:
    """Horizontal velocity of the floor under the feet (zero overground, the belt on a treadmill), m/s.

    Over the frames where a foot is low (its lowest point below that point's 40th height percentile:
    in walking a foot is in stance about 60 % of the time, so those frames are stance), the median
    horizontal velocity of the lowest point, pooled over the feet.

    Parameters
    ----------
    p_WC : sequence of ndarray, each shape (T, C, 3)
        Sole points per foot, m.
    v_WC : sequence of ndarray, each shape (T, C, 3)
        Their velocities, m/s.

    Returns
    -------
    ndarray, shape (3,)
        ``[v_x, v_y, 0]``, m/s, world frame.
    """
    pooled = []
    for p, v in zip(p_WC, v_WC):
        if len(p) == 0:
            continue
        k = np.argmin(p[:, :, 2], axis=1)
        z = p[np.arange(len(p)), k, 2]
        low = z <= np.percentile(z, 40)
        pooled.append(v[np.arange(len(p)), k][low, :2])
    out = np.zeros(3)
    if pooled:
        out[:2] = np.median(np.concatenate(pooled), axis=0)
    return out


def sole_points_from_markers(model, kin, trial) -> dict | None:
    """Sole points moved, frame by frame, with their foot's measured markers: the markers' own bandwidth.

    The fitted coordinates are low-passed (trajectory IK at the pipeline's cut-off, 6 Hz on walking), which
    spreads a landing foot's deceleration over tens of ms.  Per frame and per foot, the small rigid motion
    (translation ``dp`` and rotation ``dθ`` about the markers' centroid) that best moves the model's markers
    on the foot's bodies onto the measured ones (linearised least squares, minimum norm: with two markers the
    rotation about the line through them is left zero) is applied to the foot's sole points, i.e. the foot
    at the raw markers' bandwidth, its pose about the fitted one.

    Parameters
    ----------
    model : gaitopt.model.model.Model
    kin : gaitopt.kinematics.types.Kinematics
        The fitted coordinates; its ``marker_names`` are the markers that may be used.
    trial : gaitopt.io.trial.Trial
        The measured markers; every frame of ``kin.times`` must be one of its frames.

    Returns
    -------
    dict or None
        ``side -> ndarray (T, C, 3)``, m, world frame, as :meth:`Model.contact_positions`; None when the
        trial's frames are not the kinematics' or a foot carries no measured marker (frames where a foot has
        none keep the fitted points).
    """
    t_k = np.asarray(kin.times, float)
    t_m = np.asarray(trial.times, float)
    # The kinematics may cover part of the trial (trimmed ends): its frames must be the trial's.
    rows = np.clip(np.searchsorted(t_m, t_k - 1e-6), 0, len(t_m) - 1) if len(t_m) else np.zeros(0, int)
    if not len(t_m) or not np.allclose(t_m[rows], t_k, atol=1e-6):
        return None
    q = np.asarray(kin.q, float)
    pos = model.contact_positions(q)
    used = set(kin.marker_names) if kin.marker_names else set(model.marker_names)
    p_model = None
    eye3 = np.eye(3)
    out = {}
    for side, c in model.contacts.items():
        bodies = set(c.point_bodies) | {c.body}
        idx = [(i, trial.marker_names.index(m.name)) for i, m in enumerate(model.markers)
               if m.body in bodies and m.name in used and m.name in trial.marker_names]
        if not idx:
            return None
        if p_model is None:
            p_model = model.marker_positions(q)
        mm = p_model[:, [i for i, _ in idx]]
        meas = np.asarray(trial.p_WM, float)[rows][:, [j for _, j in idx]]
        pc = np.array(pos[side], float)
        # per frame: the small rigid motion (dp, dθ) about the present markers' centroid, every frame at once (a
        # missing marker's rows are zero: they change neither the singular values nor the minimum-norm solution)
        ok = np.isfinite(meas).all(axis=2)  # (T, m)
        moved = ok.any(axis=1)
        okf = ok[..., None]
        ctr = np.where(okf, mm, 0.0).sum(axis=1) / np.maximum(ok.sum(axis=1), 1)[:, None]
        d = np.where(okf, mm - ctr[:, None], 0.0)
        A = np.zeros(d.shape[:2] + (3, 6))  # per marker: [I, -[d]x], the rows of the linearised rigid motion
        A[..., :3] = eye3 * okf[..., None]
        A[..., 3:] = -skew(d)
        b = np.where(okf, meas - mm, 0.0).reshape(len(t_k), -1, 1)
        # numpy's pinv cuts singular values at rcond x the largest, as lstsq(rcond=1e-6) did frame by frame
        x = (np.linalg.pinv(A.reshape(len(t_k), -1, 6), rcond=1e-6) @ b)[..., 0]
        x, ctr = x[moved, None], ctr[moved, None]
        pc[moved] = pc[moved] + x[..., :3] + np.cross(x[..., 3:], pc[moved] - ctr)
        out[side] = pc
    return out


def _hysteresis(on: np.ndarray, stay: np.ndarray) -> np.ndarray:
    """Boolean state that switches on where ``on`` and stays on while ``stay`` (both (T, ...))."""
    out = np.zeros_like(on)
    state = on[0].copy()
    out[0] = state
    for t in range(1, len(on)):
        state = np.where(state, stay[t], on[t])
        out[t] = state
    return out


def _drop_short(mask: np.ndarray, times: np.ndarray, min_duration: float) -> np.ndarray:
    mask = mask.copy()
    T = len(mask)
    t = 0
    while t < T:
        if mask[t]:
            s = t
            while t < T and mask[t]:
                t += 1
            # Intervals touching the trial ends are kept: they may be truncated stances.
            if s > 0 and t < T and times[t - 1] - times[s] < min_duration:
                mask[s:t] = False
        else:
            t += 1
    return mask


MAX_STANCE_PASSES = 3
"""Largest number of per-stance re-detections (each recomputes the stances' rest heights from the
previous pass's stances; they settle in one or two)."""

RISE_RELEASE_SIGMAS = 3.0
"""A point whose vertical velocity exceeds this many standard deviations of the vertical velocity of points at
rest is moving away from the floor (the same 3 σ as the height threshold ``h_on``)."""

MIN_VERTICAL_SPEED_NOISE = 1e-5
"""Floor of the vertical-velocity noise of points at rest, m/s (10 µm/s: a point rising that slowly takes 100 s to rise
1 mm).  Exact kinematics (the synthetic trial, noise-free markers) measure ~1e-7 m/s there, the IK solver's
tolerance, and 3 σ of that is numerical chance: a landed heel 'rising' at 3e-7 m/s ended its stance at once
(``gaitopt demo``: the last right stance lost, total GRF 25 %BW off the truth).  Marker data's noise is orders above it."""

MIN_REST_FRAMES = 3
"""Fewest slow frames of a point in one stance from which that stance's rest height of the point is
taken (a median needs a few samples); with fewer, the point keeps its whole-trial rest height."""


def _activity(P, speed, rest_t, z_floor, h_on, h_off, v_on, v_off, times, min_duration, vz=None, vz_release=np.inf, vz_land=None,
              pressed=False):
    """Active points (per foot, (T, C_f)) and feet in contact (T, F) for per-frame rest heights (T, C_f);
    with ``vz`` (per foot, (T, C_f), m/s) a contact ends where all its active points are above their rest
    heights and rise faster than ``vz_release``; with ``vz_land`` (m/s) too, a point above its rest height
    and descending faster than ``vz_land`` does not become active (it is still landing); with ``pressed``,
    an active point more than ``h_on`` below its rest height stays active whatever its speed (item 8)."""
    active = []
    for f, (p, s, r) in enumerate(zip(P, speed, rest_t)):
        h = p[:, :, 2] - z_floor - r
        on = (h < h_on) & (s < v_on)
        if vz is not None and vz_land is not None:
            on &= (h <= 0.0) | (vz[f] >= -vz_land)
        stay = (h < h_off) & ((s < v_off) | (h < -h_on)) if pressed else (h < h_off) & (s < v_off)
        act = _hysteresis(on, stay)
        if vz is not None:
            # The foot leaves at the first frame where every active point is above its rest height and
            # rising; it stays off for the rest of that contact interval.
            leaving = act.any(axis=1) & np.all(~act | ((vz[f] > vz_release) & (h > 0.0)), axis=1)
            for a, b in true_runs(act.any(axis=1)):
                k = np.flatnonzero(leaving[a:b])
                if len(k):
                    act[a + k[0]:b] = False
        active.append(act)
    in_contact = np.stack([a.any(axis=1) for a in active], axis=1)
    for f in range(len(P)):
        keep = _drop_short(in_contact[:, f], times, min_duration)
        active[f] = active[f] & keep[:, None]
        in_contact[:, f] = keep
    return active, in_contact


def _stance_rest(z: np.ndarray, slow: np.ndarray, contact: np.ndarray, rest_trial: np.ndarray) -> np.ndarray:
    """Per-frame rest heights (T, C) of one foot's sole points: those of the stance each frame belongs to.

    Each stance (an interval of ``contact``) gets, per point, the median height ``z`` (T, C) over its
    slow frames (``slow`` (T, C)) within that stance, or the whole-trial ``rest_trial`` (C,) when the
    point has fewer than :data:`MIN_REST_FRAMES` of them or the stance is cut by the trial's ends (it may
    hold only a landing or a push-off).  A swing belongs to the stance before it up to
    its middle and to the next stance after it, so that a foot landing is measured against the rest
    height of the stance it lands into and a foot leaving against that of the stance it leaves.
    """
    T, C = z.shape
    ivals = true_runs(contact)
    if not ivals:
        return np.broadcast_to(rest_trial[None, :], (T, C)).copy()
    out = np.empty((T, C))
    bounds = [0] + [int((b + a2) // 2) for (_, b), (a2, _) in zip(ivals, ivals[1:])] + [T]
    for k, (a, b) in enumerate(ivals):
        r = rest_trial.copy()
        for c in range(C if 0 < a and b < T else 0):  # a stance cut by the trial's ends may lack its rest phase
            m = slow[a:b, c]
            if m.sum() >= MIN_REST_FRAMES:
                r[c] = np.median(z[a:b, c][m])
        out[bounds[k]:bounds[k + 1]] = r
    return out


def detect_contacts(
    model,
    kin,
    *,
    plates=(),
    floor_height: float | None = None,
    height_on: float | None = None,
    speed_on: float | None = None,
    ground_velocity=None,
    hysteresis: float = 1.5,
    min_duration: float = 0.03,
    rest_tolerance: float = 0.08,
    rest_per_stance: bool = False,
    release_rising: bool = True,
    landing: bool = False,
    points: dict | None = None,
) -> ContactState:
    """Detect foot–floor contact from the sole points' heights and speeds.

    Parameters
    ----------
    model : gaitopt.model.model.Model
        Must define contacts (``model.contacts``) for each foot.
    kin : gaitopt.kinematics.types.Kinematics
        Coordinates (T, nq); only ``q`` and ``times`` are used.
    plates : sequence of gaitopt.io.trial.ForcePlate, optional
        Used only for the floor height (never for contact itself).
    floor_height : float, optional
        Floor height in world, m; overrides the plates and the estimate from the feet.
    height_on : float, optional
        Height above a point's rest height below which the point may become active, m
        (default: from the data, see the module docstring).
    speed_on : float, optional
        Speed below which a point may become active, m/s (default ``max(0.5 v_walk, 0.2)``).
    ground_velocity : array_like, shape (2,) or (3,), optional
        Horizontal velocity of the floor, m/s, world frame (a treadmill belt); speeds are measured
        relative to it.  Default: estimated from the feet (:func:`estimate_ground_velocity`); pass
        ``(0, 0)`` for overground walking to skip the estimate.
    hysteresis : float
        Ratio of the release thresholds to the activation thresholds (default 1.5, > 1).
    min_duration : float
        Shortest contact kept, s (default 0.03).
    rest_tolerance : float
        Largest offset between the model's sole at rest and the floor accepted as model/marker error, m
        (default 0.08: sole points derived from foot markers sit one marker radius plus a shoe sole, i.e.
        several cm, above the floor — about 4-5 cm for OpenSim's gait2392 subject01 feet); a foot resting
        higher than that is measured from ``rest_tolerance``, and ``h_on`` never exceeds it.  Such points never become
        active: a warning names them (``info["rest_above_tolerance"]``: side -> point names).
    rest_per_stance : bool
        Rest heights per stance rather than per trial (default False; module docstring, item 6).
    release_rising : bool
        End a foot's contact once all its active points are above their rest heights and rise faster
        than the vertical-velocity noise of points at rest allows (default True; module docstring, item 5).
    landing : bool
        A point above its rest height still descending faster than that noise does not open a contact
        (default False; module docstring, item 7).
    points : dict, optional
        ``side -> ndarray (T, C, 3)``: the sole points' positions to detect on instead of the fitted
        coordinates' (e.g. :func:`sole_points_from_markers`); every threshold comes from them.

    Returns
    -------
    ContactState

    Raises
    ------
    gaitopt.errors.ModelError
        If the model has no contact points.
    """
    if not model.contacts:
        raise ModelError(f"{model.source or model.name}: the model defines no sole contact points (ContactSpec); the GRF stage needs them")
    if hysteresis < 1.0:
        raise ValueError(f"hysteresis must be >= 1, got {hysteresis}")
    times = np.asarray(kin.times, float)
    q = np.asarray(kin.q, float)
    T = len(times)
    sides = tuple(model.contacts)
    bodies = tuple(model.contacts[s].body for s in sides)
    pos = model.contact_positions(q) if points is None else points
    P = tuple(np.asarray(pos[s], float) for s in sides)
    if T >= 3:
        vel = tuple(np.gradient(p, times, axis=0) for p in P)
    else:
        vel = tuple(np.zeros_like(p) for p in P)
    if ground_velocity is None:
        v_g = estimate_ground_velocity(P, vel)
        # Treadmill or overground?  On a treadmill the body stays in place while the stance feet move
        # with the belt; overground the stance feet are still and the body travels.  The stance-foot
        # velocity is taken as the floor's only when the body's net horizontal velocity is less than
        # half of it (otherwise it is kinematic error, e.g. interpolated gaps, and the floor is still).
        if T >= 2:
            com = model.com_position(q[[0, -1]])
            v_body = (com[1, :2] - com[0, :2]) / max(times[-1] - times[0], 1e-9)
            if np.linalg.norm(v_body) >= 0.5 * np.linalg.norm(v_g[:2]):
                v_g = np.zeros(3)
    else:
        v_g = np.zeros(3)
        v_g[:2] = np.asarray(ground_velocity, float).reshape(-1)[:2]
    speed = tuple(np.linalg.norm(v - v_g, axis=2) for v in vel)
    v_walk = walking_speed(model, q, times, ground_velocity=v_g)
    v_on = float(speed_on) if speed_on is not None else max(0.5 * v_walk, 0.2)
    # Rest height of every sole point: the median of its height over the frames where it is slow (it
    # bears load there); its noise: the robust spread (1.4826 MAD) over the same frames.
    rest_abs, spread = [], []
    for p, s in zip(P, speed):
        z = p[:, :, 2]
        slow = s < v_on
        r = np.array([np.median(z[slow[:, c], c]) if slow[:, c].any() else np.percentile(z[:, c], 5) for c in range(z.shape[1])])
        sp = [1.4826 * np.median(np.abs(z[slow[:, c], c] - r[c])) for c in range(z.shape[1]) if slow[:, c].sum() > 2]
        rest_abs.append(r)
        spread += sp
    h_on = float(height_on) if height_on is not None else float(np.clip(3.0 * np.median(spread) if spread else 0.0, 0.01, rest_tolerance))
    if floor_height is not None:
        z_floor, src = float(floor_height), "given"
    else:
        z_floor = floor_height_from_plates(plates) if plates else None
        src = "plates"
        if z_floor is None:
            # The lowest foot's median point rest height (a foot held up must not lift the floor).
            z_floor, src = float(min(np.median(r) for r in rest_abs)), "feet"
    lowest = float(min(np.min(r) for r in rest_abs))
    if z_floor - lowest > rest_tolerance:  # every sole point rests inside the floor: the floor is not where the feet are
        warnings.warn(Finding(f"the floor ({'given' if src == 'given' else 'from the ' + src}: z = {z_floor:.3f} m) is "
                              f"{z_floor - lowest:.2f} m above the feet's lowest resting sole point, more than rest_tolerance "
                              f"({1000 * rest_tolerance:.0f} mm): the feet stand in it and the CoP is put at its height; check "
                              "the floor height (--floor-height), the plates' position or the lab axes",
                              key="floor above the feet"), stacklevel=2)
    # Rest heights are trusted within rest_tolerance of the floor: a point resting higher is not on it.
    rest = tuple(np.clip(r - z_floor, -rest_tolerance, rest_tolerance) for r in rest_abs)
    names = {side: model.contacts[side].point_names for side in sides}
    high = {side: [(names[side][c] if c < len(names[side]) else f"point {c}", float(r[c] - z_floor)) for c in range(len(r))
                   if r[c] - z_floor > rest_tolerance]
            for side, r in zip(sides, rest_abs)}
    high = {k: v for k, v in high.items() if v}
    if high:
        warnings.warn(Finding("sole points resting (median height while slow) higher above the floor than rest_tolerance "
                      f"({1000 * rest_tolerance:.0f} mm) never become active: "
                      + "; ".join(f"foot {k}: " + ", ".join(f"{n} {1000 * h:.0f} mm" for n, h in v) for k, v in high.items())
                      + ".  The model's sole is misplaced relative to the foot's markers (its calibration, e.g. the pitch of a foot "
                        "seen only by a marker cluster, or its IK fit), or the foot never lands flat; the foot's contacts open late, "
                        "close early or not at all", key="sole points resting above rest_tolerance"), stacklevel=2)
    h_off, v_off = hysteresis * h_on, hysteresis * v_on
    # Vertical velocity noise of a point at rest: robust spread of its vertical velocity over its slow frames.
    vz_spread = [1.4826 * np.median(np.abs(v[sl, c, 2] - np.median(v[sl, c, 2]))) for v, s in zip(vel, speed) for c in range(v.shape[1])
                 if (sl := s[:, c] < v_on).sum() > 2]
    vz_noise = max(float(np.median(vz_spread)) if vz_spread else 0.0, MIN_VERTICAL_SPEED_NOISE)
    vz_land = RISE_RELEASE_SIGMAS * vz_noise if landing else None
    vz_t = tuple(v[:, :, 2] for v in vel)
    vz_release = RISE_RELEASE_SIGMAS * vz_noise if release_rising else np.inf
    gate = (vz_t, vz_release, vz_land) if (release_rising or landing) else ()
    # First pass: one rest height per sole point for the whole trial.
    rest_t = tuple(np.broadcast_to(r[None, :], p.shape[:2]) for p, r in zip(P, rest))
    active, in_contact = _activity(P, speed, rest_t, z_floor, h_on, h_off, v_on, v_off, times, min_duration, *gate)
    n_passes = 1
    if rest_per_stance:
        # Then per stance: each stance's own rest heights, from that stance's slow frames.
        for _ in range(MAX_STANCE_PASSES):
            rest_t = tuple(_stance_rest(p[:, :, 2], s < v_on, in_contact[:, f], r + z_floor) - z_floor
                           for f, (p, s, r) in enumerate(zip(P, speed, rest)))
            rest_t = tuple(np.clip(r, -rest_tolerance, rest_tolerance) for r in rest_t)
            active_new, in_new = _activity(P, speed, rest_t, z_floor, h_on, h_off, v_on, v_off, times, min_duration, *gate)
            n_passes += 1
            done = np.array_equal(in_new, in_contact)
            active, in_contact = active_new, in_new
            if done:
                break
    if landing:
        landed = in_contact
    else:
        # The landing rule's contacts from the same points, thresholds and rest heights (item 7).
        landed = _activity(P, speed, rest_t, z_floor, h_on, h_off, v_on, v_off, times, min_duration, vz_t, vz_release,
                           RISE_RELEASE_SIGMAS * vz_noise)[1]
    # The pressed-point rule's contacts (item 8), with this detection's own release and landing rules.
    pressed = _activity(P, speed, rest_t, z_floor, h_on, h_off, v_on, v_off, times, min_duration, *gate, pressed=True)[1]
    return ContactState(
        times=times,
        sides=sides,
        bodies=bodies,
        p_WC=P,
        point_active=tuple(active),
        in_contact=in_contact,
        floor_height=z_floor,
        floor_source=src,
        rest_offset=rest,
        height_on=h_on,
        height_off=h_off,
        speed_on=v_on,
        speed_off=v_off,
        info={"walking_speed": v_walk, "rest_spread_median": float(np.median(spread)) if spread else float("nan"), "ground_velocity": v_g,
              "rest": "per stance" if rest_per_stance else "per trial", "passes": n_passes, "vertical_speed_noise": vz_noise,
              "rise_release_speed": RISE_RELEASE_SIGMAS * vz_noise if release_rising else None,
              "landing_speed": vz_land, "rest_above_tolerance": {k: [n for n, _ in v] for k, v in high.items()}},
        rest_offset_t=tuple(np.ascontiguousarray(r) for r in rest_t),
        landed_in_contact=landed,
        pressed_in_contact=pressed,
    )


def contact_events(times: np.ndarray, in_contact: np.ndarray, sides) -> list:
    """Foot strikes and foot offs from a contact mask.

    Parameters
    ----------
    times : ndarray, shape (T,), s
    in_contact : ndarray of bool, shape (T, F)
    sides : sequence of str, length F (``"r"``/``"l"``)

    Returns
    -------
    list of gaitopt.io.trial.Event
        Strike at the first frame of each contact, off at the first frame after it (events at the
        trial's ends are not reported: the contact may have started or ended outside the trial).
    """
    ev = []
    for f, s in enumerate(sides):
        d = np.diff(np.asarray(in_contact[:, f], dtype=int))
        for i in np.flatnonzero(d == 1):
            ev.append(Event(float(times[i + 1]), s.upper(), "foot_strike"))
        for i in np.flatnonzero(d == -1):
            ev.append(Event(float(times[i + 1]), s.upper(), "foot_off"))
    return sorted(ev, key=lambda e: e.time_s)


def warn_if_no_contact(in_contact, source: str, hint: str) -> bool:
    """Warn that no foot touches the floor in any frame (every estimated ground force is then zero); True when so.

    Parameters
    ----------
    in_contact : array_like of bool, shape (T, F)
        A contact state's or a load estimate's ``in_contact``.
    source : str
        The file, named in the warning.
    hint : str
        What to check, for the warning.

    Returns
    -------
    bool
    """
    if np.asarray(in_contact, bool).any():
        return False
    warnings.warn(f"{source}: no foot is in contact with the floor in any frame, so every estimated ground force is zero "
                  f"(its residual is the body's weight): {hint}", stacklevel=3)
    return True
