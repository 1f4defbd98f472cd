"""Measured ground reaction forces as per-foot :class:`ContactLoads`: the one producer of measured loads.

Measured loads score the estimates and feed inverse dynamics. Two sources:

- force plates (:class:`gaitopt.io.trial.ForcePlate`, from a C3D or :func:`gaitopt.io.plates_from_storage`):
  :func:`loads_from_plates` assigns each loaded interval of a plate to the foot in contact — the foot whose
  sole contact point is nearest (horizontally) to the plate's centre of pressure over that interval —
  and reports the assignment in ``info["assignment"]``; :func:`assign_plates_to_feet` does the same for a
  :class:`gaitopt.io.trial.Trial`'s plates;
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
from gaitopt.signal import true_runs
from gaitopt.io.trial import source_name

__all__ = ["assign_plates_to_feet", "loads_from_plates", "measured_contact_loads"]


def assign_plates_to_feet(trial, model, q: np.ndarray, *, times: np.ndarray | None = None, threshold_n: float | None = None):
    """Assign a trial's force plates to the feet (nearest foot to the CoP while loaded).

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
    return loads_from_plates(model, q, t, trial.forceplates, threshold_n=threshold_n)


def loads_from_plates(
    model: Model,
    q: np.ndarray,
    times: np.ndarray,
    plates: Sequence,
    *,
    threshold_n: float | None = None,
) -> ContactLoads:
    """Measured force plates assigned to the foot in contact, as per-foot :class:`ContactLoads`.

    Each plate's loaded intervals (vertical force above the threshold) are assigned, interval by
    interval, to the foot whose nearest sole contact point (``model.contacts``) is horizontally
    closest to the plate's CoP (median over the interval).  When two plates load one foot at once their
    wrenches are combined: summed force, CoP where the horizontal moment about the floor vanishes,
    residual vertical moment as free moment.

    Parameters
    ----------
    model : Model
        Must have ``contacts`` for both feet.
    q : ndarray, shape (T, nq)
        Coordinates at ``times`` (rad, m).
    times : ndarray, shape (T,)
        Kinematics times, s; plate data are linearly interpolated onto them from their native rate.
    plates : sequence of gaitopt.io.trial.ForcePlate
    threshold_n : float, keyword-only, optional
        Vertical force above which a plate is loaded, N; default each plate's ``threshold_n``.

    Returns
    -------
    ContactLoads
        ``source="measured"``; ``info["assignment"]`` lists per loaded interval: ``plate``, ``t0``,
        ``t1`` (s), ``side``, ``body``, ``distance_m`` (median horizontal CoP-to-foot distance per side)
        and ``ambiguous`` (the other foot was within 2x the distance of the chosen one).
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
    f_sum = np.zeros((T, F, 3))
    m_sum = np.zeros((T, F, 3))  # moment about world origin
    n_plates = np.zeros((T, F), int)
    zc = [[] for _ in range(F)]
    report = []
    for plate in plates:
        thr = plate.threshold_n if threshold_n is None else threshold_n
        f = np.column_stack([np.interp(times, plate.times, np.nan_to_num(plate.f_W[:, k])) for k in range(3)])
        cop_ok = np.isfinite(plate.p_WCp).all(axis=1)
        if cop_ok.sum() == 0:
            continue
        p = np.column_stack([np.interp(times, plate.times[cop_ok], plate.p_WCp[cop_ok, k]) for k in range(3)])
        tz = np.interp(times, plate.times, np.nan_to_num(plate.free_moment))
        near = np.clip(np.searchsorted(plate.times, times), 0, len(plate.times) - 1)
        loaded = (f[:, 2] > thr) & cop_ok[near]
        for i0, stop in true_runs(loaded):
            i1 = stop - 1  # last loaded frame
            sl = slice(i0, i1 + 1)
            dist = {}
            for s in sides:
                d = np.linalg.norm(feet[s][sl, :, :2] - p[sl, None, :2], axis=2).min(axis=1)
                dist[s] = float(np.median(d))
            order = sorted(dist, key=dist.get)
            best = order[0]
            ambiguous = len(order) > 1 and dist[order[1]] < 2 * dist[best]
            if ambiguous:
                warnings.warn(
                    f"force plate {plate.index}: {times[i0]:.3f}-{times[i1]:.3f} s assigned to foot {best!r} but the other "
                    f"foot is nearly as close ({dist[order[1]]:.3f} m vs {dist[best]:.3f} m)", stacklevel=2)
            k = sides.index(best)
            f_sum[sl, k] += f[sl]
            m_sum[sl, k] += np.cross(p[sl], f[sl])
            m_sum[sl, k, 2] += tz[sl]
            n_plates[sl, k] += 1
            zc[k].append(p[sl, 2])
            report.append({"plate": int(plate.index), "t0": float(times[i0]), "t1": float(times[i1]), "side": best,
                           "body": model.contacts[best].body, "distance_m": dist, "ambiguous": bool(ambiguous)})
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
        info={"assignment": report, "method": "nearest foot (horizontal CoP distance to sole points, median per loaded interval)"},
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
    """
    if not loads:
        raise InputFileError("no measured loads to convert")
    t_src = loads[0].times
    t = t_src if times is None else np.asarray(times, dtype=float)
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
