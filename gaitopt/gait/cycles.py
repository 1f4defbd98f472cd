"""Gait cycles: every series cut into strides per side and time-normalised to 0-100 % (101 points).

A stride of one side runs from a foot strike of that foot to its next foot strike.  It is kept only when
both strikes and the foot off between them were detected (exactly one foot off of that side in between)
and it lies inside the kinematics; the others (the fragments before the first and after the last strike,
and strides with a missing or doubled event) are left out and counted in ``GaitCycles.n_partial``.
Each kept stride is resampled at 101 equally spaced instants ``t0 + p/100 (t1 - t0)``, p = 0..100
(linear interpolation of the series' samples).

Series (``variable``, unit)
---------------------------
- joint angles ``<coordinate stem>`` (deg) for every rotational coordinate of a side (``hip_flexion`` of
  ``hip_flexion_r`` for side R) and the pelvis/trunk angles (``pelvis_tilt`` ..., cut at each side's strides);
  the pelvis' angles are those of its orientation relative to the walking direction (the model's own joint
  sequence, as the clinical pelvic angles are relative to the direction of progression), equal to the coordinates
  for a walk along world +x;
- joint moments ``<stem>_moment`` (N·m/kg) and powers ``<stem>_power`` (W/kg) from inverse dynamics with the
  estimated GRF (available over the whole trial), and ``<stem>_moment_measured``, ``<stem>_power_measured`` with the
  plates' loads for the strides whose stance was on plates;
- per-foot GRF ``grf_ap``, ``grf_ml``, ``grf_vertical`` (% body weight) estimated, and ``grf_measured_ap`` ...
  from the plates for the strides whose stance (strike to foot off) was on plates;
- centre of pressure ``cop_ap``, ``cop_ml`` (m) relative to the foot's heel point at its strike, along and across
  the walking direction (NaN in swing).
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field

import numpy as np

from gaitopt.gait.events import heel_toe_points, walking_direction

__all__ = ["GaitCycles", "cut_cycles", "N_POINTS", "stride_bounds"]

N_POINTS = 101
"""Samples per normalised cycle (0, 1, ..., 100 % of the stride)."""


@dataclass(frozen=True)
class GaitCycles:
    """Time-normalised strides per side.

    Attributes
    ----------
    percent : ndarray, shape (101,)
        0, 1, ..., 100 (% of the stride).
    variables : tuple of str
        Names of the series, in order (see the module docstring).
    units : dict
        ``variable -> unit`` (``"deg"``, ``"N·m/kg"``, ``"W/kg"``, ``"%BW"``, ``"m"``).
    values : dict
        ``(variable, side) -> ndarray (n_cycles, 101)`` with side ``"L"``/``"R"``; NaN where a series is
        undefined (CoP in swing).
    strides : dict
        ``side -> tuple of (t_strike, t_off, t_next_strike)`` (s) of the kept strides, in order.
    n_partial : dict
        ``side -> int`` strides left out (trial ends, missing or doubled events).
    info : dict
        Which loads the kinetics come from, why strides were left out.
    """

    percent: np.ndarray
    variables: tuple
    units: dict
    values: dict
    strides: dict
    n_partial: dict
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.percent.shape != (N_POINTS,):
            raise ValueError(f"GaitCycles.percent: expected ({N_POINTS},), got {self.percent.shape}")
        for key, v in self.values.items():
            if v.ndim != 2 or v.shape[1] != N_POINTS:
                raise ValueError(f"GaitCycles.values[{key}]: expected (n_cycles, {N_POINTS}), got {v.shape}")

    def n_cycles(self, side: str) -> int:
        """Strides kept for ``side`` (``"L"``/``"R"``)."""
        return len(self.strides.get(side.upper(), ()))

    def get(self, variable: str, side: str) -> np.ndarray:
        """The cycles of one series, shape (n_cycles, 101); empty (0, 101) when absent."""
        return self.values.get((variable, side.upper()), np.empty((0, N_POINTS)))

    def mean_sd(self, variable: str, side: str) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation over the strides, each shape (101,) (NaN without strides; SD 0 with one)."""
        v = self.get(variable, side)
        if len(v) == 0:
            nan = np.full(N_POINTS, np.nan)
            return nan, nan.copy()
        with np.errstate(all="ignore"), _quiet():
            m = np.nanmean(v, axis=0)
            s = np.nanstd(v, axis=0, ddof=1) if len(v) > 1 else np.zeros(N_POINTS)
        return m, s

    def to_long(self) -> dict:
        """Long form: ``{"variable", "side", "cycle", "percent", "value"}`` -> equal-length arrays
        (cycles numbered from 1 per side)."""
        cols = {"variable": [], "side": [], "cycle": [], "percent": [], "value": []}
        for var in self.variables:
            for side in ("L", "R"):
                v = self.values.get((var, side))
                if v is None:
                    continue
                n = len(v)
                cols["variable"] += [var] * (n * N_POINTS)
                cols["side"] += [side] * (n * N_POINTS)
                cols["cycle"].append(np.repeat(np.arange(1, n + 1), N_POINTS))
                cols["percent"].append(np.tile(self.percent, n))
                cols["value"].append(v.reshape(-1))
        out = {"variable": np.array(cols["variable"], dtype=object), "side": np.array(cols["side"], dtype=object)}
        for k in ("cycle", "percent", "value"):
            out[k] = np.concatenate(cols[k]) if cols[k] else np.zeros(0)
        out["cycle"] = out["cycle"].astype(int)
        return out

    def to_csv(self) -> str:
        """``cycles.csv`` text: header ``variable,side,cycle,percent,value``, one row per sample
        (values with 6 significant digits, empty where NaN)."""
        buf = io.StringIO()
        buf.write("variable,side,cycle,percent,value\n")
        for var in self.variables:
            for side in ("L", "R"):
                v = self.values.get((var, side))
                if v is None:
                    continue
                # Python floats and bools (tolist): format() converts a numpy scalar to a float at each call, and
                # np.isfinite per value is a ufunc call per value
                for c, (row, finite) in enumerate(zip(v.tolist(), np.isfinite(v).tolist()), start=1):
                    pre = f"{var},{side},{c},"
                    buf.write("".join(f"{pre}{p},{f'{x:.6g}' if ok else ''}\n" for p, x, ok in zip(range(N_POINTS), row, finite)))
        return buf.getvalue()


class _quiet:
    """Silence numpy's 'Mean of empty slice' warnings (all-NaN columns are expected: CoP in swing)."""

    def __enter__(self):
        import warnings

        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *a):
        return self._w.__exit__(*a)


def stride_bounds(events, side: str, time_range_s: tuple) -> tuple[list, int, list]:
    """Complete strides of one side from a list of events.

    Parameters
    ----------
    events : sequence of GaitEvent
        Any sources; only ``side``'s events are used.
    side : {"L", "R"}
    time_range_s : (float, float)
        Interval the series cover, s.

    Returns
    -------
    strides : list of (t_strike, t_off, t_next_strike)
        s.
    n_partial : int
        Strides left out: the fragments before the first and after the last strike (when the series
        extend there) and strike-to-strike intervals without exactly one foot off.
    reasons : list of str
    """
    side = side.upper()
    lo, hi = time_range_s
    fs = sorted(e.time_s for e in events if e.side == side and e.kind == "foot_strike" and lo <= e.time_s <= hi)
    fo = sorted(e.time_s for e in events if e.side == side and e.kind == "foot_off" and lo <= e.time_s <= hi)
    strides, reasons = [], []
    n_partial = 0
    if not fs:
        return [], (1 if hi > lo else 0), ["no foot strike detected"]
    if fs[0] > lo:
        n_partial += 1
        reasons.append(f"before the first foot strike ({fs[0]:.3f} s)")
    if fs[-1] < hi:
        n_partial += 1
        reasons.append(f"after the last foot strike ({fs[-1]:.3f} s)")
    for a, b in zip(fs[:-1], fs[1:]):
        offs = [t for t in fo if a < t < b]
        if len(offs) != 1:
            n_partial += 1
            reasons.append(f"{a:.3f}-{b:.3f} s: {len(offs)} foot offs detected")
            continue
        strides.append((a, offs[0], b))
    return strides, n_partial, reasons


def _sided_stems(names, suffixes=("_r", "_l")):
    stems = []
    for n in names:
        for s in suffixes:
            if n.endswith(s) and n[: -len(s)] not in stems:
                stems.append(n[: -len(s)])
    return stems


def cut_cycles(events, *, kinematics, model, grf_estimated=None, grf_measured=None, id_estimated=None, id_measured=None,
               plate_event_times: dict | None = None, walking_direction_W: np.ndarray | None = None,
               contact_positions: dict | None = None) -> GaitCycles:
    """Cut every series into strides per side and normalise them to 101 points.

    Parameters
    ----------
    events : sequence of GaitEvent
        The events to cut at (``GaitEvents.used``).
    kinematics : gaitopt.kinematics.types.Kinematics
    model : gaitopt.model.model.Model
        For the coordinate units, the body mass and the feet's heel points.
    grf_estimated, grf_measured : gaitopt.grf.types.ContactLoads, optional
        Per-foot loads at the kinematics times.
    id_estimated : gaitopt.dynamics.types.JointLoads, optional
        Moments and powers (estimated GRF).
    id_measured : gaitopt.dynamics.types.JointLoads, optional
        Moments and powers with the plates' loads: ``<stem>_moment_measured`` and ``<stem>_power_measured`` for the
        strides whose stance was on plates (as ``grf_measured_*``; a leg's joint moments need only its own foot's
        load, so the other foot off the plates does not spoil them).
    plate_event_times : dict, optional
        ``(side, kind) -> sorted times`` of plate events; measured-GRF cycles are made only for strides whose
        strike and foot off are plate events (within 1 ms).
    walking_direction_W : ndarray, shape (2,), optional
        Horizontal unit vector of progression for the CoP axes (default from the pelvis displacement).
    contact_positions : dict, optional
        ``model.contact_positions(kinematics.q)`` when the caller has it (the gait analysis reads it in several places);
        computed otherwise.

    Returns
    -------
    GaitCycles
    """
    kin = kinematics
    t = np.asarray(kin.times, float)
    rng = (float(t[0]), float(t[-1]))
    pct = np.arange(N_POINTS, dtype=float)
    names = list(kin.coordinate_names)
    units_of = dict(zip(model.coordinate_names, model.coordinate_units))
    rot = [n for n in names if units_of.get(n, "rad") in ("rad", "radians")]
    stems = [s for s in _sided_stems(rot) if not s.startswith("pelvis")]
    central = [n for n in rot if not n.endswith(("_r", "_l"))]
    mass = float(model.total_mass)
    bw = mass * float(np.linalg.norm(model.gravity_W))

    u = walking_direction(model, kin.q) if walking_direction_W is None else np.asarray(walking_direction_W, float)
    lat = np.array([-u[1], u[0]])
    q_central = {n: kin.q[:, names.index(n)] for n in central}
    q_central.update({n: v for n, v in _pelvis_angles_along_walk(model, kin.q, u).items() if n in q_central})
    pos = model.contact_positions(kin.q) if contact_positions is None else contact_positions
    heel = {s: pos[s][:, h] for s, (h, _) in heel_toe_points(model).items()}

    variables, units, values, strides, n_partial, why = [], {}, {}, {}, {}, {}

    def add(var, unit, side, rows):
        if var not in units:
            variables.append(var)
            units[var] = unit
        values[(var, side)] = np.array(rows, dtype=float).reshape(-1, N_POINTS)

    for side in ("R", "L"):
        s = side.lower()
        st, npart, reasons = stride_bounds(events, side, rng)
        strides[side] = tuple(st)
        n_partial[side] = npart
        why[side] = reasons
        grids = [a + pct / 100.0 * (b - a) for a, _, b in st]

        def cut(x):
            return [np.interp(g, t, x) for g in grids]

        for stem in stems:
            n = f"{stem}_{s}"
            if n in names:
                add(stem, "deg", side, cut(np.degrees(kin.q[:, names.index(n)])))
        for n in central:
            add(n, "deg", side, cut(np.degrees(q_central[n])))
        pe = plate_event_times or {}
        on_plates = [k for k, (a, o, _) in enumerate(st)  # strides whose stance, strike to foot off, was on plates
                     if _has(pe.get((side, "foot_strike"), ()), a) and _has(pe.get((side, "foot_off"), ()), o)]
        for jl, suffix, keep in ((id_estimated, "", range(len(st))), (id_measured, "_measured", on_plates)):
            if jl is None or not len(keep):
                continue
            jn = list(jl.coordinate_names)
            sub = [grids[k] for k in keep]
            for stem in stems:
                n = f"{stem}_{s}"
                if n in jn:
                    j = jn.index(n)
                    add(f"{stem}_moment{suffix}", "N·m/kg", side, [np.interp(g, t, jl.tau_per_kg[:, j]) for g in sub])
                    add(f"{stem}_power{suffix}", "W/kg", side, [np.interp(g, t, jl.power[:, j] / jl.body_mass_kg) for g in sub])
        for tag, loads in (("grf", grf_estimated), ("grf_measured", grf_measured)):
            if loads is None or s not in loads.sides:
                continue
            j = loads.sides.index(s)
            f = loads.f_W[:, j]
            keep = list(range(len(st)))
            if tag == "grf_measured":
                keep = on_plates
                if not keep:
                    continue
            sub = [grids[k] for k in keep]
            for comp, vec in (("ap", f[:, :2] @ u), ("ml", f[:, :2] @ lat), ("vertical", f[:, 2])):
                add(f"{tag}_{comp}", "%BW", side, [np.interp(g, t, 100.0 * vec / bw) for g in sub])
            if tag == "grf":
                p = loads.p_WCp[:, j, :2]
                rows_ap, rows_ml = [], []
                for g, (a, _, _) in zip(grids, st):
                    h = np.array([np.interp(a, t, heel[s][:, c]) for c in range(2)])
                    d = p - h
                    ok = np.isfinite(d).all(axis=1) & loads.in_contact[:, j]
                    ap, ml = np.where(ok, d @ u, np.nan), np.where(ok, d @ lat, np.nan)
                    rows_ap.append(_interp_nan(g, t, ap))
                    rows_ml.append(_interp_nan(g, t, ml))
                add("cop_ap", "m", side, rows_ap)
                add("cop_ml", "m", side, rows_ml)
    return GaitCycles(percent=pct, variables=tuple(variables), units=units, values=values, strides=strides, n_partial=n_partial,
                      info={"kinetics": "; ".join(k for k in (
                                "inverse dynamics with the estimated GRF" if id_estimated is not None else "",
                                "with the plates' loads (*_measured) for the strides whose stance was on plates"
                                if id_measured is not None and any(v.endswith("_measured") and "moment" in v for v in variables) else "")
                                if k) or None,
                            "partial_strides": why, "walking_direction_W": [float(u[0]), float(u[1])]})


def _pelvis_angles_along_walk(model, q: np.ndarray, u: np.ndarray) -> dict:
    """The floating base's rotational coordinates (pelvis tilt, list, rotation) of the pelvis' orientation relative
    to the walking direction: the same joint sequence and axes as the model's, of ``R_z(−h) R_WP`` with ``h`` the
    heading of ``u`` (rad about the vertical from world x), so that a walk along world +x keeps its coordinates.

    The coordinates themselves turn about the lab's axes first (OpenSim's pelvis: tilt about the ground's lateral axis,
    then list, then rotation): a lab whose walkway runs along -x or y gives tilt and obliquity inverted or mixed, and a
    rotation offset by the heading, where the clinical pelvic angles are relative to the direction of progression
    (Baker 2001, as Plug-in Gait reports them).

    Parameters
    ----------
    model : gaitopt.model.model.Model
    q : ndarray, shape (T, nq)
    u : ndarray, shape (2,)
        Horizontal unit vector of progression, world frame.

    Returns
    -------
    dict
        ``{coordinate name: ndarray (T,)}`` in rad, for the floating base's rotational coordinates (empty for a model
        without a floating base).
    """
    q = np.asarray(q, float)
    units = dict(zip(model.coordinate_names, model.coordinate_units))
    names = [c for c in model.floating_coordinates if units.get(c) in ("rad", "radians")]
    if len(names) != 3 or not len(q):
        return {}
    idx = np.array([model.coordinate_index(c) for c in names])
    base = model.floating_base_body()
    E = np.vstack([np.zeros(3), np.eye(3)])

    def R_of(qq):  # (T, 3, 3): the base's rotation, columns its axes in world
        p = model.points_positions(qq, [base] * 4, E)
        return np.swapaxes(p[:, 1:] - p[:, :1], 1, 2)

    h = float(np.arctan2(u[1], u[0]))
    c, s = np.cos(h), np.sin(h)
    Rz = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # R_z(-h)
    target = Rz @ R_of(q)
    x = q.copy()
    eps = 1e-6

    def vee(A):  # (T, 3, 3) -> (T, 3): the rotation vector of a near-identity A, from its skew part
        return 0.5 * np.stack([A[:, 2, 1] - A[:, 1, 2], A[:, 0, 2] - A[:, 2, 0], A[:, 1, 0] - A[:, 0, 1]], axis=1)

    def jacobian(xx, R):  # (T, 3, 3): column j the world axis the base turns about per radian of coordinate idx[j]
        J = np.empty((len(xx), 3, 3))
        for j, k in enumerate(idx):
            xp = xx.copy()
            xp[:, k] += eps
            J[:, :, j] = vee(np.einsum("tij,tkj->tik", R_of(xp), R)) / eps  # R(q+e) R(q)^T: a small rotation
        return J

    # start: the coordinate about the vertical turned by -h (found from the model: the one whose rotation axis is the
    # most vertical, median over the frames), the others as they are; then Gauss-Newton on the rotation still to go
    az = np.median(jacobian(x, R_of(x))[:, 2, :], axis=0)
    vert = int(np.argmax(np.abs(az)))
    x[:, idx[vert]] = np.mod(x[:, idx[vert]] - h * np.sign(az[vert]) + np.pi, 2 * np.pi) - np.pi
    for _ in range(20):
        R = R_of(x)
        err = vee(np.einsum("tij,tkj->tik", target, R))  # target R^T: the rotation still to go, world axes
        if np.max(np.abs(err)) < 1e-12:
            break
        x[:, idx] += np.linalg.solve(jacobian(x, R), err[..., None])[..., 0]
    return {n: x[:, k] for n, k in zip(names, idx)}


def _has(times, x, tol=1e-3) -> bool:
    return any(abs(v - x) <= tol for v in times)


def _interp_nan(g, t, x):
    """Linear interpolation that is NaN wherever either neighbouring sample is NaN."""
    ok = np.isfinite(x).astype(float)
    v = np.interp(g, t, np.nan_to_num(x))
    w = np.interp(g, t, ok)
    return np.where(w > 0.999, v, np.nan)
