"""Spatio-temporal parameters per side and overall, from the gait events and the feet's kinematics.

Definitions (per stride of side X, from a foot strike of X to its next one; the contralateral side is Y):

- stride time ``T`` (s); cadence ``120 / T`` steps/min (two steps per stride); walking speed
  ``stride length / T`` (m/s);
- stride length: horizontal distance between X's heel point at the two strikes (m);
- step length: distance along the walking direction from Y's heel (at Y's last strike before X's) to
  X's heel at X's strike (m); step width: the same distance across the walking direction (m, positive);
- stance: X's strike to X's foot off; swing: the rest; double support: X's strike to Y's foot off plus Y's
  strike to X's foot off (all % of the stride);
- step time: Y's strike to X's strike (s).

Overall values average the two sides' stride means (cadence: over every stride of either side).  The heel
point is each foot's rearmost sole contact point (``model.contacts``), from the fitted coordinates.  On a
treadmill (:func:`floor_velocity`) positions are taken relative to the moving belt, so lengths and speed are
those of walking over the belt, and the walking direction is against the belt.
"""

from __future__ import annotations

import csv
import io

import numpy as np

from gaitopt.gait.events import heel_toe_points, walking_direction
from gaitopt.grf import estimate_ground_velocity

__all__ = ["spatiotemporal_parameters", "spatiotemporal_csv", "floor_velocity", "PARAMETERS"]

PARAMETERS = (
    ("cadence_steps_per_min", "steps/min"),
    ("walking_speed_m_s", "m/s"),
    ("stride_time_s", "s"),
    ("step_time_s", "s"),
    ("stride_length_m", "m"),
    ("step_length_m", "m"),
    ("step_width_m", "m"),
    ("stance_percent", "%"),
    ("swing_percent", "%"),
    ("double_support_percent", "%"),
)
"""(key, unit) of every parameter, in table order."""


def spatiotemporal_parameters(events, strides: dict, *, model, kinematics, contact_positions: dict | None = None) -> dict:
    """Spatio-temporal parameters of a trial.

    Parameters
    ----------
    events : sequence of GaitEvent
        The events the strides were cut at (``GaitEvents.used``).
    strides : dict
        ``side -> [(t_strike, t_off, t_next_strike), ...]`` (``GaitCycles.strides``).
    model : gaitopt.model.model.Model
    kinematics : gaitopt.kinematics.types.Kinematics
    contact_positions : dict, optional
        ``model.contact_positions(kinematics.q)`` when the caller has it (the gait analysis reads it in several places);
        computed otherwise.

    Returns
    -------
    dict
        ``{"L": {...}, "R": {...}, "overall": {...}, "n_strides": {"L", "R"}, "units": {...}, "definitions": str}``;
        each parameter the mean over that side's strides (None when it cannot be computed), with
        ``<key>_sd`` the standard deviation over strides (None with fewer than two).
    """
    t = np.asarray(kinematics.times, float)
    q = np.asarray(kinematics.q, float)
    pos = model.contact_positions(q) if contact_positions is None else contact_positions
    ht = heel_toe_points(model)
    heel = {s.upper(): pos[s][:, ht[s][0], :2] for s in pos}
    v_g = floor_velocity(model, kinematics, contact_positions=pos)
    u = walking_direction(model, q) if not np.any(v_g) else -v_g / np.linalg.norm(v_g)
    lat = np.array([-u[1], u[0]])

    def heel_at(side, tm):
        """Heel position at ``tm`` in a frame moving with the floor (a treadmill belt), m."""
        h = heel[side]
        return np.array([np.interp(tm, t, h[:, 0]), np.interp(tm, t, h[:, 1])]) - v_g * tm

    strikes = {s: sorted(e.time_s for e in events if e.side == s and e.kind == "foot_strike") for s in ("L", "R")}
    offs = {s: sorted(e.time_s for e in events if e.side == s and e.kind == "foot_off") for s in ("L", "R")}
    per_side, n = {}, {}
    all_stride_times = []
    for side in ("R", "L"):
        other = "L" if side == "R" else "R"
        rows = {k: [] for k, _ in PARAMETERS}
        for a, o, b in strides.get(side, ()):
            T = b - a
            if side in heel:
                L = float(np.linalg.norm(heel_at(side, b) - heel_at(side, a)))
            else:
                L = np.nan
            rows["stride_time_s"].append(T)
            rows["cadence_steps_per_min"].append(120.0 / T)
            rows["stride_length_m"].append(L)
            rows["walking_speed_m_s"].append(L / T)
            rows["stance_percent"].append(100.0 * (o - a) / T)
            rows["swing_percent"].append(100.0 * (b - o) / T)
            # Contralateral events inside the stride.
            y_off = [x for x in offs[other] if a < x < o]
            y_strike = [x for x in strikes[other] if a < x < b]
            if len(y_off) == 1 and len(y_strike) == 1 and y_strike[0] < o:
                rows["double_support_percent"].append(100.0 * ((y_off[0] - a) + (o - y_strike[0])) / T)
            else:
                rows["double_support_percent"].append(np.nan)
            prev = [x for x in strikes[other] if a - T < x < a]
            if prev and side in heel and other in heel:
                d = heel_at(side, a) - heel_at(other, prev[-1])
                rows["step_length_m"].append(float(d @ u))
                rows["step_width_m"].append(float(abs(d @ lat)))
                rows["step_time_s"].append(a - prev[-1])
            else:
                for k in ("step_length_m", "step_width_m", "step_time_s"):
                    rows[k].append(np.nan)
        all_stride_times += rows["stride_time_s"]
        n[side] = len(rows["stride_time_s"])
        per_side[side] = _stats(rows)
    overall = {}
    for k, _ in PARAMETERS:
        vals = [per_side[s][k] for s in ("R", "L") if per_side[s][k] is not None]
        overall[k] = float(np.mean(vals)) if vals else None
    if all_stride_times:
        overall["cadence_steps_per_min"] = float(np.mean([120.0 / x for x in all_stride_times]))
    return {"R": per_side["R"], "L": per_side["L"], "overall": overall, "n_strides": n,
            "units": dict(PARAMETERS), "walking_direction_W": [float(u[0]), float(u[1])], "floor_velocity_W": [float(v_g[0]), float(v_g[1])],
            "definitions": "per stride (foot strike to next foot strike of one side), mean over strides; see gaitopt.gait.spatiotemporal"}


def floor_velocity(model, kinematics, *, contact_positions: dict | None = None) -> np.ndarray:
    """Horizontal velocity of the floor: a treadmill belt's, zero overground, m/s, world frame.

    The stance feet's velocity (:func:`gaitopt.grf.estimate_ground_velocity`), accepted as the floor's only
    when the body's net horizontal velocity is less than half of it (the body stays in place, as on a
    treadmill); the same test as the contact detection's.

    Parameters
    ----------
    model : gaitopt.model.model.Model
    kinematics : gaitopt.kinematics.types.Kinematics
    contact_positions : dict, optional
        ``model.contact_positions(kinematics.q)`` when the caller has it (the gait analysis reads it in several places);
        computed otherwise.

    Returns
    -------
    ndarray, shape (2,)
    """
    t = np.asarray(kinematics.times, float)
    q = np.asarray(kinematics.q, float)
    if len(t) < 3:
        return np.zeros(2)
    pos = model.contact_positions(q) if contact_positions is None else contact_positions
    P = [pos[s] for s in pos]
    v_g = estimate_ground_velocity(P, [np.gradient(p, t, axis=0) for p in P])[:2]
    pel = model.points_positions(q[[0, -1]], [model.floating_base_body()], np.zeros((1, 3)))[:, 0, :2]
    v_body = (pel[1] - pel[0]) / max(t[-1] - t[0], 1e-9)
    if np.linalg.norm(v_g) < 0.1 or np.linalg.norm(v_body) >= 0.5 * np.linalg.norm(v_g):
        return np.zeros(2)
    return v_g


def _stats(rows: dict) -> dict:
    out = {}
    for k, v in rows.items():
        a = np.asarray(v, float)
        a = a[np.isfinite(a)]
        out[k] = float(a.mean()) if len(a) else None
        out[f"{k}_sd"] = float(a.std(ddof=1)) if len(a) > 1 else None
    return out


def spatiotemporal_csv(st: dict) -> str:
    """``spatiotemporal.csv`` text: ``parameter,unit,side,mean,sd,n_strides`` with side ``L``, ``R``, ``overall``.

    Parameters
    ----------
    st : dict
        :func:`spatiotemporal_parameters` output.

    Returns
    -------
    str
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["parameter", "unit", "side", "mean", "sd", "n_strides"])
    for k, unit in PARAMETERS:
        for side in ("L", "R", "overall"):
            row = st[side]
            m = row.get(k)
            sd = row.get(f"{k}_sd")
            ns = st["n_strides"].get(side, sum(st["n_strides"].values()))
            w.writerow([k, unit, side, "" if m is None else f"{m:.6g}", "" if sd is None else f"{sd:.6g}", ns])
    return buf.getvalue()
