"""Measured ground reaction forces as per-foot :class:`ContactLoads`: the one producer of measured loads.

Measured loads score the estimates and feed inverse dynamics. Two sources:

- force plates (:class:`gaitopt.io.trial.ForcePlate`, from a C3D or :func:`gaitopt.io.plates_from_storage`):
  :func:`loads_from_plates` assigns a plate's load frame by frame to the foot whose sole polygon is
  nearest (horizontally) to the plate's centre of pressure — so a foot crossing onto the other belt of a
  split-belt treadmill takes its load with it — splits it where both feet stand on the plate (by the
  estimate when given), and reports the assignment in ``info["assignment"]``; :func:`assign_plates_to_feet`
  does the same for a :class:`gaitopt.io.trial.Trial`'s plates;
- loads already given per body (an OpenSim GRF ``.mot`` with its ExternalLoads ``.xml``, read by
  :func:`gaitopt.io.read_grf_mot`): :func:`measured_contact_loads`.
"""

from __future__ import annotations

import warnings
from typing import Sequence

import numpy as np

from gaitopt.errors import InputFileError, MissingDataError, ModelError
from gaitopt.grf.types import ContactLoads
from gaitopt.model.model import Model
from gaitopt.signal import true_runs, within_sample_span
from gaitopt.io.trial import source_name

__all__ = ["assign_plates_to_feet", "beside_plates", "has_outline", "loaded_plate_distance", "loads_from_plates", "measured_contact_loads",
           "over_plate", "plate_pulls", "plate_timing_offset", "within_plate_samples"]

#: How far a foot's active sole point may lie outside a plate's outline and still count as on it, m: the model's sole
#: points stand for the real foot's contact area to about this (their placement from the markers, the shoe's sole).
BESIDE_PLATE_MARGIN_M = 0.02

#: A plate's resonance (ringing after an impact or a toe-off) lies above about 300 Hz on plates fit for gait (a cycle
#: of a few ms); a vertical force below minus the loaded threshold for longer than this is not ringing, s.
PULL_MIN_DURATION_S = 0.010


def plate_pulls(plate, threshold_n: float | None = None) -> float:
    """How long a plate reads a vertical force below minus its loaded threshold without a break, s (the longest run).

    A foot pushes on a plate and never pulls: a plate that reads ``f_z < -threshold`` for longer than its
    ringing (:data:`PULL_MIN_DURATION_S`) has a wrong zero or carries another plate's signal (cross-talk), and
    its "loads" are not a foot's.

    Parameters
    ----------
    plate : gaitopt.io.trial.ForcePlate
    threshold_n : float, optional
        Loaded threshold, N (default the plate's ``threshold_n``).

    Returns
    -------
    float
        The longest run of consecutive native samples below ``-threshold``, s (not their total: a long trial's many
        short ringing spikes, one per impact, add up but are each ringing).
    """
    thr = plate.threshold_n if threshold_n is None else threshold_n
    fz = np.asarray(plate.f_W, float)[:, 2]
    runs = true_runs(np.nan_to_num(fz, nan=0.0) < -thr)
    return float(max((b - a for a, b in runs), default=0) / plate.rate_hz)


def _unsure_text(index: int, unsure: list) -> str:
    """One warning for a plate's stretches assigned to a foot while the other foot was about as near its CoP (each
    ``(t0, t1, side, assigned foot's median distance, other foot's)``, m): the first three and how many more.  A
    stretch's frames go to the foot whose sole the CoP lies under, frame by frame, and the frames under neither take
    their neighbours' foot: over a stretch the other foot can then be the nearer on median, said as such."""
    parts = []
    for t0, t1, side, d_in, d_out in unsure[:3]:
        rel = "nearly as close" if d_out >= d_in else "nearer on median"
        parts.append(f"{t0:.3f}-{t1:.3f} s to foot {side!r}, the other foot {rel} (median distance from the centre of "
                     f"pressure {d_in:.3f} m against {d_out:.3f} m)")
    more = f"; and {len(unsure) - 3} more such stretches" if len(unsure) > 3 else ""
    return (f"force plate {index}: the load was assigned to a foot while the other foot was about as near the centre of "
            f"pressure: {'; '.join(parts)}{more} (frames whose CoP lies under neither sole take the foot of the nearest "
            "frame under one; check the plate's CoP, its noise at light loads, or a foot standing across two plates)")


def assign_plates_to_feet(trial, model, q: np.ndarray, *, times: np.ndarray | None = None, threshold_n: float | None = None,
                          estimate: ContactLoads | None = None):
    """Assign a trial's force plates to the feet, frame by frame (see :func:`loads_from_plates`).

    :func:`loads_from_plates` for the plates of a :class:`~gaitopt.io.trial.Trial`.

    Parameters
    ----------
    trial : gaitopt.io.trial.Trial
    model : gaitopt.model.model.Model
        With contacts for both feet.
    q : ndarray, shape (T, nq)
        Coordinates at ``times``.
    times : ndarray, shape (T,), optional
        Times of ``q``, s (default ``trial.times``).
    threshold_n : float, optional
        Vertical force above which a plate is loaded, N (default each plate's ``threshold_n``).
    estimate : gaitopt.grf.types.ContactLoads, optional
        Estimated loads at ``times``: where both feet stand on one plate its load is split between
        them in the estimate's proportion.

    Returns
    -------
    gaitopt.grf.types.ContactLoads
        ``source="measured"``.

    Raises
    ------
    gaitopt.errors.MissingDataError
        If the trial has no force plates.
    """
    if not trial.forceplates:
        src = source_name(trial)
        raise MissingDataError(f"{src}: no force plates; measured loads cannot be assigned to the feet")
    t = np.asarray(trial.times if times is None else times, float)
    return loads_from_plates(model, q, t, trial.forceplates, threshold_n=threshold_n, estimate=estimate)


def _outside_distance(corners_W: np.ndarray, p_xy: np.ndarray) -> np.ndarray:
    """Horizontal distance of points to a plate's outline, m: 0 over the plate (see :func:`over_plate`)."""
    c = np.asarray(corners_W, float)[:, :2]
    cen = c.mean(axis=0)
    c = c[np.argsort(np.arctan2(c[:, 1] - cen[1], c[:, 0] - cen[0]))]
    p = np.atleast_2d(np.asarray(p_xy, float))
    d = np.full(len(p), np.inf)
    for a in range(4):
        A, B = c[a], c[(a + 1) % 4]
        u = np.clip(((p - A) @ (B - A)) / max(float((B - A) @ (B - A)), 1e-12), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(p - (A + u[:, None] * (B - A)), axis=1))
    d[over_plate(np.asarray(corners_W, float), p)] = 0.0
    return d


def within_plate_samples(times, plate) -> np.ndarray:
    """Which of ``times`` lie within the plate's own samples (their span, widened by half a sample interval), (T,) bool.

    Outside it the plate measured nothing: its loads are not extended there (a linear interpolation would hold the
    first or last sample, inventing a load; a GRF file shorter than the trial is the case,
    :func:`gaitopt.io.plates_from_storage`).

    Parameters
    ----------
    times : ndarray, shape (T,)
        s.
    plate : gaitopt.io.trial.ForcePlate

    Returns
    -------
    ndarray of bool, shape (T,)
    """
    return within_sample_span(times, plate.times, 1.0 / plate.rate_hz if plate.rate_hz > 0 else 0.0)


def has_outline(corners_W) -> bool:
    """Whether a plate's corners are known (four finite points): plates read from an OpenSim GRF file have none.

    Parameters
    ----------
    corners_W : array_like, shape (4, 3)
        Plate corners, m, world frame (``ForcePlate.corners_W``).

    Returns
    -------
    bool
    """
    c = np.asarray(corners_W, float)
    return c.shape == (4, 3) and bool(np.isfinite(c).all())


def loaded_plate_distance(times, p_xy, plates: Sequence, *, threshold_n: float | None = None) -> np.ndarray:
    """Horizontal distance of points to the nearest plate loaded at their frame.

    Parameters
    ----------
    times : ndarray, shape (T,)
        The points' frames, s.
    p_xy : ndarray, shape (T, P, 2)
        Horizontal point positions, m, world frame.
    plates : sequence of gaitopt.io.trial.ForcePlate
        Plates that pull (:func:`plate_pulls`) are left out, as the measured loads leave them out; a loaded plate
        without an outline (:func:`has_outline`) is taken to cover every point (distance 0).
    threshold_n : float, optional
        Vertical force above which a plate is loaded, N (default each plate's ``threshold_n``).

    Returns
    -------
    ndarray, shape (T, P)
        m: 0 over a loaded plate, ``inf`` at frames where no plate is loaded.
    """
    t = np.asarray(times, float)
    p = np.asarray(p_xy, float)
    d = np.full(p.shape[:2], np.inf)
    for pl in plates:
        thr = pl.threshold_n if threshold_n is None else threshold_n
        if plate_pulls(pl, thr) > PULL_MIN_DURATION_S:
            continue
        if not len(pl.times):
            continue
        on = (np.interp(t, pl.times, np.nan_to_num(np.asarray(pl.f_W, float)[:, 2])) > thr) & within_plate_samples(t, pl)
        if not on.any():
            continue
        if has_outline(pl.corners_W):
            dk = _outside_distance(pl.corners_W, p[on].reshape(-1, 2)).reshape(int(on.sum()), p.shape[1])
        else:
            dk = 0.0
        d[on] = np.minimum(d[on], dk)
    return d


def beside_plates(contacts, plates: Sequence, *, threshold_n: float | None = None, margin_m: float = BESIDE_PLATE_MARGIN_M):
    """Where a foot in contact stands partly or wholly beside the loaded plates: its measured load is then partial.

    At each frame, the largest horizontal distance of a foot's active sole points (``contacts.point_active``, the points
    that may carry its load) to the nearest plate loaded at that frame (outline from the plate's corners).  A foot
    whose heel lands behind a plate's edge (the shared walking2.c3d and TYPE-3.c3d) loads the plate only with its
    forefoot: the plate reads part of the foot's load, so neither the per-foot loads, nor the whole-body total (the
    mass it implies, the residuals of inverse dynamics) are measured there.

    Parameters
    ----------
    contacts : gaitopt.grf.contact.ContactState
        Sole points and their activity on the kinematics' frames.
    plates : sequence of gaitopt.io.trial.ForcePlate
        Plates without corners (e.g. from an OpenSim GRF file) are not tested (distance 0 on them).
    threshold_n : float, optional
        Vertical force above which a plate is loaded, N (default each plate's ``threshold_n``).
    margin_m : float
        Distance beyond the outline still counted as on the plate, m (default :data:`BESIDE_PLATE_MARGIN_M`).

    Returns
    -------
    beside : ndarray of bool, shape (T, F)
        The foot is in contact and an active point lies farther than ``margin_m`` from every loaded plate.
    distance : ndarray, shape (T, F)
        That largest distance, m (NaN where the foot has no active point or no plate is loaded).
    """
    t = np.asarray(contacts.times, float)
    T, F = len(t), len(contacts.sides)
    dist = np.full((T, F), np.nan)
    for j in range(F):
        P = np.asarray(contacts.p_WC[j], float)[:, :, :2]
        act = np.asarray(contacts.point_active[j], bool)
        rows = np.flatnonzero(act.any(axis=1) & np.asarray(contacts.in_contact[:, j], bool))
        if not len(rows):
            continue
        d = loaded_plate_distance(t[rows], P[rows], plates, threshold_n=threshold_n)
        d = np.where(act[rows], d, -np.inf)  # only the active points count
        ok = ~np.any(np.isposinf(d), axis=1)  # every active point has a loaded plate at its frame
        dist[rows[ok], j] = d[ok].max(axis=1)
    return np.nan_to_num(dist, nan=0.0) > margin_m, dist


def _sole_distance(p_xy: np.ndarray, pts_xy: np.ndarray):
    """Horizontal distance of points to the convex hull of a foot's sole points, per frame.

    Parameters
    ----------
    p_xy : ndarray, shape (T, 2)
    pts_xy : ndarray, shape (T, C, 2)

    Returns
    -------
    dist : ndarray, shape (T,)
        0 inside the hull, else the distance to its nearest edge (or point), m.
    nearest : ndarray, shape (T, 2)
        The nearest point of the hull (``p_xy`` itself inside).
    """
    T, C, _ = pts_xy.shape
    best = np.full(T, np.inf)
    near = np.array(pts_xy[:, 0])
    # the hull's edges are among the segments between point pairs, its interior among their triangles
    for a in range(C):
        for b in range(a, C):
            A, B = pts_xy[:, a], pts_xy[:, b]
            AB = B - A
            L2 = np.einsum("ij,ij->i", AB, AB)
            u = np.where(L2 > 0, np.einsum("ij,ij->i", p_xy - A, AB) / np.where(L2 > 0, L2, 1.0), 0.0)
            X = A + np.clip(u, 0.0, 1.0)[:, None] * AB
            d = np.linalg.norm(p_xy - X, axis=1)
            better = d < best
            best[better] = d[better]
            near[better] = X[better]
    inside = np.zeros(T, dtype=bool)
    for a in range(C):
        for b in range(a + 1, C):
            for c in range(b + 1, C):
                A, B, Cc = pts_xy[:, a], pts_xy[:, b], pts_xy[:, c]
                s1 = _cross2(B - A, p_xy - A)
                s2 = _cross2(Cc - B, p_xy - B)
                s3 = _cross2(A - Cc, p_xy - Cc)
                inside |= ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))
    best[inside] = 0.0
    near[inside] = p_xy[inside]
    return best, near


def _cross2(a, b):
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


def over_plate(corners_W: np.ndarray, p_xy: np.ndarray, *, margin: float = 0.0) -> np.ndarray | None:
    """Whether horizontal points lie over a plate: the convex quadrilateral of its corners, grown by ``margin``.

    Parameters
    ----------
    corners_W : ndarray, shape (4, 3)
        Plate corners, m, world frame, in any order.
    p_xy : ndarray, shape (N, 2) or (2,)
        Horizontal points, m, world frame.
    margin : float
        Outward growth of the outline, m (scaled about the plate centre).

    Returns
    -------
    ndarray of bool, shape (N,), or None
        Inside or on the outline; None when the corners are unknown (OpenSim files, virtual plates).
    """
    if not has_outline(corners_W):
        return None
    c = np.asarray(corners_W, float)[:, :2]
    centre = c.mean(axis=0)
    if margin:
        c = centre + (c - centre) * (1.0 + margin / max(np.linalg.norm(c - centre, axis=1).min(), 1e-9))
    c = c[np.argsort(np.arctan2(c[:, 1] - centre[1], c[:, 0] - centre[0]))]
    p = np.atleast_2d(np.asarray(p_xy, float))
    side = np.column_stack([_cross2(np.broadcast_to(c[(k + 1) % 4] - c[k], p.shape), p - c[k]) for k in range(4)])
    return (side >= 0).all(axis=1) | (side <= 0).all(axis=1)


def _split_two(f, p, tz, w0, ref0, ref1):
    """Split one plate's wrench between two feet: shares ``w0`` / ``1 - w0`` of force and free
    moment; CoPs nearest to ``ref0``/``ref1`` (T, 2) that keep the plate's moment exactly.

    Returns ``(f0, f1, p0, p1, tz0, tz1)`` with ``p`` (T, 3) at the plate CoP's height."""
    w = np.clip(w0, 0.0, 1.0)[:, None]
    f0, f1 = w * f, (1 - w) * f
    fz = np.column_stack([f0[:, 2], f1[:, 2]])
    nn = np.maximum(np.einsum("ij,ij->i", fz, fz), 1e-12)
    out = []
    for a in range(2):  # x then y: sum fz_i x_i = Fz x_cop
        r = np.column_stack([ref0[:, a], ref1[:, a]])
        target = f[:, 2] * p[:, a]
        r = r + fz * ((target - np.einsum("ij,ij->i", fz, r)) / nn)[:, None]
        out.append(r)
    p0 = np.column_stack([out[0][:, 0], out[1][:, 0], p[:, 2]])
    p1 = np.column_stack([out[0][:, 1], out[1][:, 1], p[:, 2]])
    # vertical moment about the origin: plate = both feet's (CoP x force)_z + free moments
    mz = tz + (p[:, 0] * f[:, 1] - p[:, 1] * f[:, 0]) - (p0[:, 0] * f0[:, 1] - p0[:, 1] * f0[:, 0]) - (p1[:, 0] * f1[:, 1] - p1[:, 1] * f1[:, 0])
    return f0, f1, p0, p1, w[:, 0] * mz, (1 - w[:, 0]) * mz


def loads_from_plates(
    model: Model,
    q: np.ndarray,
    times: np.ndarray,
    plates: Sequence,
    *,
    threshold_n: float | None = None,
    estimate: ContactLoads | None = None,
) -> ContactLoads:
    """Measured force plates assigned to the feet in contact, frame by frame, as per-foot :class:`ContactLoads`.

    At every frame a plate is loaded (vertical force above the threshold) its wrench goes to the foot
    whose sole polygon (convex hull of its ``model.contacts`` points, horizontal) is nearest to the
    plate's CoP — a foot may cross from one plate (treadmill belt) onto another between steps and
    the assignment follows it.  A frame whose CoP lies under neither sole (farther than the margin
    below: light loads at the ends of a stance, a CoP running past the model's toes) takes the
    assignment of the nearest frame of the same loaded interval that is under a sole, and a loaded
    interval with no such frame goes wholly to the foot nearest over it (median distance).  *Both feet on one plate* is recognised where the CoP lies between the
    feet, farther than a margin from either sole (the CoP of one foot lies inside its sole), while both
    feet are down (their lowest sole points within the margin of their rest levels, the 5th percentile
    over the trial); the margin is a quarter of the foot's length (the largest distance between its
    sole points), which covers the model sole's misplacement relative to the real foot (at toe-off the
    CoP runs ahead of a model sole by about 0.1 m on the shared running trial, with the other foot up).  With ``estimate`` given, it is
    also recognised wherever the estimate puts both feet in contact over the plate (outline from its
    corners), unless one of them stands alone under another loaded plate's CoP at that frame; a plate
    without corners (e.g. from an OpenSim GRF ``.mot``) is split only on the CoP test, since a foot
    in contact may stand beside it.  Such frames are flagged and the plate's load is split between the feet: in the
    estimate's proportion of vertical force when ``estimate`` is given (CoPs nearest to the
    estimated ones), otherwise by the lever rule along the line joining the soles' nearest points;
    either way the two feet's wrenches sum to the plate's.  When two plates load one foot at once
    their wrenches are combined: summed force, CoP where the horizontal moment about the floor
    vanishes, residual vertical moment as free moment.  A plate that pulls (:func:`plate_pulls`: vertical force below
    minus its threshold for longer than :data:`PULL_MIN_DURATION_S`) is left out with a warning: a foot cannot pull,
    so its readings are a wrong zero or cross-talk, not a foot's load.

    Parameters
    ----------
    model : Model
        Must have ``contacts`` for both feet.
    q : ndarray, shape (T, nq)
        Coordinates at ``times`` (rad, m).
    times : ndarray, shape (T,)
        Kinematics times, s; plate data are linearly interpolated onto them from their native rate (no load at
        times outside a plate's samples, :func:`within_plate_samples`).
    plates : sequence of gaitopt.io.trial.ForcePlate
    threshold_n : float, keyword-only, optional
        Vertical force above which a plate is loaded, N; default each plate's ``threshold_n``.
    estimate : ContactLoads, keyword-only, optional
        Estimated loads on ``times`` (same sides), for splitting a plate both feet stand on.

    Returns
    -------
    ContactLoads
        ``source="measured"``; ``info["assignment"]`` lists per run of frames with one assignment:
        ``plate``, ``t0``, ``t1`` (s), ``side`` (``"both"`` for a split plate), ``body``,
        ``distance_m`` (median horizontal CoP-to-sole distance per side), ``ambiguous`` (the other foot
        was within 2x the distance of the chosen one, or the plate was split) and, for a split,
        ``share`` (median share of the first side) and ``split`` (``"estimate"`` or ``"lever"``);
        ``info["both_feet_on_one_plate"]`` (T,) bool; ``info["rejected_plates"]``: per plate left out, ``plate``
        (index), ``reason``, ``min_fz_n``, ``pull_s``.
    """
    if not plates:
        raise MissingDataError("no force plates to assign to feet")
    sides = [s for s in ("r", "l") if s in model.contacts]
    if len(sides) < 1:
        raise ModelError(f"{model.source or model.name}: model has no foot contacts; cannot assign plates to feet")
    times = np.asarray(times, float)
    q = np.atleast_2d(np.asarray(q, float))
    T = len(times)
    feet = model.contact_positions(q)  # side -> (T, C, 3)
    F = len(sides)
    est_fz = est_p = est_on = None
    if estimate is not None:
        if len(estimate.times) != T or not np.allclose(estimate.times, times):
            raise ValueError("loads_from_plates: estimate must be on the same times as q")
        ke = [estimate.sides.index(s) if s in estimate.sides else None for s in sides]
        if None not in ke:
            est_fz = np.column_stack([np.maximum(estimate.f_W[:, k, 2], 0.0) for k in ke])
            est_p = np.stack([estimate.p_WCp[:, k, :2] for k in ke], axis=1)
            est_on = np.column_stack([estimate.in_contact[:, k] for k in ke])
    q0 = model.default_q[None]
    p0 = model.contact_positions(q0)
    margin = {s: 0.25 * float(np.max(np.linalg.norm(p0[s][0, :, None, :2] - p0[s][0, None, :, :2], axis=2))) for s in sides}
    # height of each foot's lowest sole point above its rest level (5th percentile over the trial)
    low = np.column_stack([feet[s][:, :, 2].min(axis=1) for s in sides])
    lift = low - np.percentile(low, 5, axis=0)[None, :]
    f_sum = np.zeros((T, F, 3))
    m_sum = np.zeros((T, F, 3))  # moment about world origin
    n_plates = np.zeros((T, F), int)
    zc = [[] for _ in range(F)]
    both_any = np.zeros(T, dtype=bool)
    report = []
    ez = np.array([0.0, 0.0, 1.0])

    def add(k, sel, f, p, tz):
        f_sum[sel, k] += f
        m_sum[sel, k] += np.cross(p, f) + tz[:, None] * ez
        n_plates[sel, k] += 1
        zc[k].append(p[:, 2])

    mvec = np.array([margin[s] for s in sides])
    per_plate = []
    rejected = []
    for plate in plates:
        thr = plate.threshold_n if threshold_n is None else threshold_n
        pull = plate_pulls(plate, thr)
        if pull > PULL_MIN_DURATION_S:
            min_fz = float(np.nanmin(plate.f_W[:, 2]))
            rejected.append({"plate": int(plate.index), "reason": "pulls", "min_fz_n": min_fz, "pull_s": pull})
            warnings.warn(f"force plate {plate.index}: vertical force down to {min_fz:.0f} N, below -{thr:.0f} N for {1000 * pull:.0f} ms: "
                          "a foot cannot pull on a plate, so its zero is wrong or it carries another plate's signal (cross-talk); "
                          "its loads are not used", stacklevel=2)
            continue
        cop_ok = np.isfinite(plate.p_WCp).all(axis=1)
        if cop_ok.sum() == 0:
            continue
        # no load at frames outside the plate's samples (never the first or last sample held)
        inside = within_plate_samples(times, plate)
        f = np.column_stack([np.interp(times, plate.times, np.nan_to_num(plate.f_W[:, k])) for k in range(3)]) * inside[:, None]
        p = np.column_stack([np.interp(times, plate.times[cop_ok], plate.p_WCp[cop_ok, k]) for k in range(3)])
        tz = np.interp(times, plate.times, np.nan_to_num(plate.free_moment)) * inside
        near = np.clip(np.searchsorted(plate.times, times), 0, len(plate.times) - 1)
        loaded = (f[:, 2] > thr) & cop_ok[near] & inside
        if not loaded.any():
            continue
        dist = np.zeros((T, F))
        nearest = np.zeros((T, F, 2))
        for k, s in enumerate(sides):
            dist[:, k], nearest[:, k] = _sole_distance(p[:, :2], feet[s][:, :, :2])
        per_plate.append((plate, f, p, tz, loaded, dist, nearest))
    # A foot under the CoP of a plate (and the other foot not) stands on that plate: it is not a
    # candidate for sharing another plate's load at that frame.
    under = [loaded[:, None] & (dist <= mvec[None, :]) & ((dist <= mvec[None, :]).sum(axis=1) == 1)[:, None]
             for (_, _, _, _, loaded, dist, _) in per_plate]
    for ip, (plate, f, p, tz, loaded, dist, nearest) in enumerate(per_plate):
        elsewhere = np.zeros((T, F), dtype=bool)
        for jp in range(len(per_plate)):
            if jp != ip:
                elsewhere |= under[jp]
        best = np.argmin(dist, axis=1)
        if F == 2:
            # Both soles over the CoP (a swing foot passing over the stance foot, e.g. crossing onto
            # the other belt): the load is the lower foot's, heights taken above each foot's own rest
            # level (a model sole rarely sits exactly on the floor).
            tie = (dist[:, 0] <= margin[sides[0]]) & (dist[:, 1] <= margin[sides[1]])
            if tie.any():
                best[tie] = np.argmin(lift[tie], axis=1)
        # both feet on this plate?
        both = np.zeros(T, dtype=bool)
        lever = np.zeros(T, dtype=bool)
        if F == 2:
            a, b = nearest[:, 0], nearest[:, 1]
            ab = b - a
            L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
            lam = np.einsum("ij,ij->i", p[:, :2] - a, ab) / L2
            off_line = np.abs(_cross2(ab, p[:, :2] - a)) / np.sqrt(L2)
            between = (lam > 0) & (lam < 1) & (off_line < max(margin.values()))
            far = (dist[:, 0] > margin[sides[0]]) & (dist[:, 1] > margin[sides[1]])
            over = [over_plate(plate.corners_W, feet[s][:, :, :2].mean(axis=1)) for s in sides]
            over_both = np.ones(T, dtype=bool) if over[0] is None else (over[0] & over[1])
            # both feet must be down: their lowest sole points within the margin of their rest levels
            down = (lift[:, 0] < margin[sides[0]]) & (lift[:, 1] < margin[sides[1]])
            free = ~elsewhere.any(axis=1)
            lever = loaded & far & between & over_both & down & free
            both = lever.copy()
            if est_on is not None:
                by_est = loaded & est_on.all(axis=1) & (est_fz.sum(axis=1) > 0)
                # with the plate's outline, both feet in contact over it; without it only the CoP can
                # tell (a foot in contact may stand beside the plate): the geometric test above
                by_est &= (over_both & free) if over[0] is not None else lever
                both |= by_est
                lever &= ~by_est
        # Frames whose CoP lies under neither sole (light loads at the ends of a stance, a CoP running
        # past a model sole) take the assignment of the nearest frame of the same loaded interval that
        # is under a sole; an interval with no such frame goes wholly to the foot nearest over it
        # (median distance).
        sure = dist[np.arange(T), best] <= mvec[best]
        for i0, stop in true_runs(loaded):
            idx = np.arange(i0, stop)
            ok = idx[sure[idx] & ~both[idx]]
            vague = idx[~sure[idx] & ~both[idx]]
            if len(vague) == 0:
                continue
            if len(ok) == 0:
                best[vague] = int(np.argmin(np.median(dist[idx], axis=0)))
            else:
                nearest_ok = ok[np.clip(np.searchsorted(ok, vague), 0, len(ok) - 1)]
                prev_ok = ok[np.clip(np.searchsorted(ok, vague) - 1, 0, len(ok) - 1)]
                pick = np.where(np.abs(prev_ok - vague) <= np.abs(nearest_ok - vague), prev_ok, nearest_ok)
                best[vague] = best[pick]
        single = loaded & ~both
        for k in range(F):
            sel = single & (best == k)
            if sel.any():
                add(k, sel, f[sel], p[sel], tz[sel])
        share = np.full(T, np.nan)
        if both.any():
            w0 = np.zeros(T)
            ref0, ref1 = nearest[:, 0].copy(), nearest[:, 1].copy()
            w0[lever] = 1.0 - np.clip(lam[lever], 0.0, 1.0)
            est = both & ~lever
            if est.any():
                tot = est_fz[est].sum(axis=1)
                w0[est] = est_fz[est, 0] / tot
                for k, ref in ((0, ref0), (1, ref1)):
                    e = est_p[:, k]
                    ok = est & np.isfinite(e).all(axis=1)
                    ref[ok] = e[ok]
            sel = both
            f0, f1, q0_, q1_, t0_, t1_ = _split_two(f[sel], p[sel], tz[sel], w0[sel], ref0[sel], ref1[sel])
            add(0, sel, f0, q0_, t0_)
            add(1, sel, f1, q1_, t1_)
            share[sel] = w0[sel]
            both_any |= both
            warnings.warn(
                f"force plate {plate.index}: both feet on the plate in {int(both.sum())} frames "
                f"({times[both][0]:.3f}-{times[both][-1]:.3f} s); its load is split between them "
                f"({'by the estimate' if est.any() else 'by the lever rule'})", stacklevel=2)
        # report: runs of one assignment
        label = np.where(both, F, best)
        label[~loaded] = -1
        i = 0
        unsure = []  # (t0, t1, side, its median distance, the other foot's): one warning per plate
        while i < T:
            if label[i] < 0:
                i += 1
                continue
            j = i
            while j + 1 < T and label[j + 1] == label[i]:
                j += 1
            sl = slice(i, j + 1)
            d = {s: float(np.median(dist[sl, k])) for k, s in enumerate(sides)}
            if label[i] == F:
                report.append({"plate": int(plate.index), "t0": float(times[i]), "t1": float(times[j]), "side": "both",
                               "body": None, "distance_m": d, "ambiguous": True, "share": float(np.median(share[sl])),
                               "split": "lever" if lever[sl].any() else "estimate"})
            else:
                k = int(label[i])
                s_best = sides[k]
                others = [d[s] for s in sides if s != s_best]
                ambiguous = bool(others and min(others) < 2 * d[s_best])
                if ambiguous and (j - i + 1) >= 3:
                    unsure.append((times[i], times[j], s_best, d[s_best], min(others)))
                report.append({"plate": int(plate.index), "t0": float(times[i]), "t1": float(times[j]), "side": s_best,
                               "body": model.contacts[s_best].body, "distance_m": d, "ambiguous": ambiguous})
            i = j + 1
        if unsure:
            warnings.warn(_unsure_text(plate.index, unsure), stacklevel=2)
    p_out = np.full((T, F, 3), np.nan)
    tau_out = np.zeros((T, F))
    for k in range(F):
        on = n_plates[:, k] > 0
        if not on.any():
            continue
        z0 = float(np.mean(np.concatenate(zc[k])))
        Fx, Fy, Fz = f_sum[on, k].T
        Mx, My, Mz = m_sum[on, k].T
        x = (z0 * Fx - My) / Fz
        y = (Mx + z0 * Fy) / Fz
        p_out[on, k] = np.column_stack([x, y, np.full_like(x, z0)])
        tau_out[on, k] = Mz - (x * Fy - y * Fx)
    return ContactLoads(
        times=times, sides=tuple(sides), bodies=tuple(model.contacts[s].body for s in sides), f_W=f_sum, p_WCp=p_out,
        free_moment=tau_out, in_contact=n_plates > 0, source="measured",
        info={"assignment": report, "both_feet_on_one_plate": both_any, "rejected_plates": rejected,
              "method": "per frame: foot whose sole polygon is nearest to the CoP (horizontal); both feet on one plate split "
                        + ("by the estimate" if est_fz is not None else "by the lever rule")},
    )


def measured_contact_loads(loads, *, threshold_n: float = 20.0, times: np.ndarray | None = None):
    """Measured loads already given per foot (an OpenSim GRF .mot + ExternalLoads) as :class:`ContactLoads`.

    Parameters
    ----------
    loads : sequence of MeasuredLoad
        Bodies whose names end in ``_r``/``_l`` (or ``r``/``l``) give the sides.
    threshold_n : float
        Vertical force (N) above which a foot is in contact (default 20 N). Below it the CoP is
        NaN and force and free moment are set to zero, as ContactLoads specifies.
    times : ndarray, shape (T,), optional
        Sample onto these times, s, by linear interpolation of force, point and torque (no
        low-pass: like OpenSim, which interpolates the GRF storage at the coordinate times).

    Returns
    -------
    gaitopt.grf.types.ContactLoads
        ``free_moment`` is the vertical component of the measured torque at the CoP (N·m).

    Raises
    ------
    InputFileError
        ``times`` reaching beyond a load's samples (by more than half a sample interval).
    """
    if not loads:
        raise InputFileError("no measured loads to convert")
    t_src = loads[0].times
    t = t_src if times is None else np.asarray(times, dtype=float)
    for ld in loads:  # never hold the first or last sample beyond the data
        lt = np.asarray(ld.times, float)
        if len(t) and len(lt) and not within_sample_span(t[[0, -1]], lt).all():
            raise InputFileError(f"measured load {ld.name!r} covers {lt[0]:.3f}-{lt[-1]:.3f} s, but it is asked for at "
                                 f"{t[0]:.3f}-{t[-1]:.3f} s: crop the times to the load's span")
    sides, bodies, F, P, TZ, C = [], [], [], [], [], []
    for ld in loads:
        b = ld.body.lower()
        side = "r" if b.endswith("_r") else ("l" if b.endswith("_l") else b)
        sides.append(side)
        bodies.append(ld.body)
        f = np.column_stack([np.interp(t, ld.times, ld.f_W[:, k]) for k in range(3)])
        p = np.column_stack([np.interp(t, ld.times, ld.p_WP[:, k]) for k in range(3)])
        tz = np.interp(t, ld.times, ld.tau_W[:, 2])
        c = f[:, 2] > threshold_n
        p[~c] = np.nan
        f[~c] = 0.0
        tz = np.where(c, tz, 0.0)
        F.append(f), P.append(p), TZ.append(tz), C.append(c)
    return ContactLoads(
        times=t, sides=tuple(sides), bodies=tuple(bodies), f_W=np.stack(F, axis=1), p_WCp=np.stack(P, axis=1),
        free_moment=np.stack(TZ, axis=1), in_contact=np.stack(C, axis=1), source="measured",
        info={"threshold_n": threshold_n, "names": [ld.name for ld in loads]},
    )


#: Largest timing offset between the plates' loading and the feet's contact from the kinematics accepted as the
#: kinematic detection's own error, s: a kinematic foot strike or foot off lies within 16 ± 15 ms and 9 ± 15 ms of
#: the plates' (O'Connor et al. 2007, Gait Posture 25:469, 54 children), so beyond the mean + 2 SD, about 50 ms, an
#: offset common to a trial's plate windows is the plates' clock, not the detection.
SYNC_TOLERANCE_S = 0.050


def plate_timing_offset(contacts, plates: Sequence, *, threshold_n: float = 20.0, min_window_s: float = 0.03,
                        tolerance_s: float = SYNC_TOLERANCE_S) -> dict | None:
    """How far the plates' loading lags the feet's contact found from the markers: plates and markers out of sync.

    Each complete loaded window of a plate (vertical force above ``threshold_n`` for at least ``min_window_s``, at
    the plate's own rate, starting and ending inside the kinematics' span) is paired with a stance of a foot found
    from the markers alone (``contacts``): of the stances whose sole centroid lies within half a foot length of the
    window's median centre of pressure (overground, the one step that landed there; on a treadmill, every step of
    the feet), the one that overlaps the window most, else the nearest in time.  So overground a clock off by any
    time is read; on a treadmill, where the steps land in one place, only up to about half a step (a clock off by
    more reads as off by less, or by the other way).  The plates' assignment to the
    feet is not used: a late plate window assigned by where the feet are at its (wrong) times would be split
    between the feet or given to the other one.  The window's offset is the smaller in magnitude of its start
    and end offsets when both have the same sign, else 0: a plate clock that runs late or early moves both edges
    alike, while a foot that steps only partly onto the plate (heel or forefoot) moves one edge only, and a
    detection error moves each edge its own way.  The trial's offset is the median over the windows.

    Parameters
    ----------
    contacts : gaitopt.grf.contact.ContactState
        The feet's contact from the kinematics (:func:`gaitopt.grf.detect_contacts`).
    plates : sequence of gaitopt.io.trial.ForcePlate
        The trial's plates (native samples: ``times``, ``f_W``, ``p_WCp``).
    threshold_n : float
        A plate is loaded above this vertical force, N (default 20).
    min_window_s : float
        Shorter loaded windows are impacts or noise, not a stance, s (default 0.03, the shortest contact the
        kinematic detection keeps).
    tolerance_s : float
        Offsets up to this are the kinematic detection's error (default :data:`SYNC_TOLERANCE_S`).

    Returns
    -------
    dict or None
        None without a complete plate window.  Else ``offset_s`` (positive: the plates load later than the feet
        land), ``windows`` (count paired), ``per_window_s``, ``without_contact`` (windows no stance lies under),
        ``tolerance_s`` and ``out_of_sync`` (``|offset_s| > tolerance_s``).
    """
    t = np.asarray(contacts.times, float)
    if len(t) < 2:
        return None
    stances = []  # (foot, start s, end s, centroid xy)
    for j in range(len(contacts.sides)):
        P = np.asarray(contacts.p_WC[j], float)
        for a, b in true_runs(contacts.in_contact[:, j]):
            stances.append((j, t[a], t[b - 1], np.nanmean(P[a:b, :, :2], axis=(0, 1))))
    foot_length = max((_sole_length(contacts.p_WC[j]) for j in range(len(contacts.sides))), default=0.0)
    # a stance's CoP lies on its foot: its median within half a foot length of the sole's centroid (7-8 cm on the shared
    # trials, against 19 cm to the other foot beside it on subject01's treadmill)
    gate = 0.5 * (foot_length if foot_length > 0 else 0.25)
    per, lonely, windows = [], 0, 0
    for plate in plates:
        pt = np.asarray(plate.times, float)
        fz = np.nan_to_num(np.asarray(plate.f_W, float)[:, 2], nan=0.0)
        for a, b in true_runs(fz > threshold_n):
            w0, w1 = pt[a], pt[b - 1]
            if a == 0 or b == len(pt) or w1 - w0 < min_window_s or w0 <= t[0] or w1 >= t[-1]:
                continue  # cut by the plate's or the kinematics' ends, or too brief for a stance
            cop = np.asarray(plate.p_WCp, float)[a:b, :2]
            cop = cop[np.all(np.isfinite(cop), axis=1)]
            if not len(cop):
                continue
            windows += 1
            c = np.median(cop, axis=0)
            dist = [np.linalg.norm(xy - c) for _, _, _, xy in stances]
            if not stances or min(dist) > gate:
                lonely += 1
                continue
            near = [(s0, s1) for (_, s0, s1, _), d in zip(stances, dist) if d <= gate]
            overlap = [(min(w1, s1) - max(w0, s0), -abs(0.5 * (s0 + s1) - 0.5 * (w0 + w1)), s0, s1) for s0, s1 in near]
            _, _, s0, s1 = max(overlap, key=lambda o: (o[0] > 0, o[0] if o[0] > 0 else o[1]))
            d_on, d_off = w0 - s0, w1 - s1
            per.append(float(np.sign(d_on) * min(abs(d_on), abs(d_off))) if d_on * d_off > 0 else 0.0)
    if not per:
        return None if not windows else {"offset_s": None, "windows": 0, "per_window_s": [], "without_contact": lonely,
                                         "tolerance_s": float(tolerance_s), "out_of_sync": False}
    offset = float(np.median(per))
    return {"offset_s": offset, "windows": len(per), "per_window_s": per, "without_contact": lonely,
            "tolerance_s": float(tolerance_s), "out_of_sync": bool(abs(offset) > tolerance_s)}


def _sole_length(points) -> float:
    """A foot's length from its sole points (T, C, 3): the median over frames of their horizontal extent along the
    foot's long axis (heel to toe), m; 0 when fewer than two points are known."""
    P = np.asarray(points, float)[:, :, :2]
    out = []
    for xy in P[::max(1, len(P) // 50)]:  # 50 frames or so: the sole is rigid
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        if len(xy) >= 2:
            _, _, vt = np.linalg.svd(xy - xy.mean(axis=0))
            out.append(float(np.ptp(xy @ vt[0])))
    return float(np.median(out)) if out else 0.0
