"""Inverse dynamics: generalized forces per coordinate, per kg, joint powers and pelvis residuals.

The stage is one function of its inputs::

    kin = gaitopt.kinematics.prepare_kinematics(kin, lowpass_hz=6.0, time_range=(0.4, 1.6))  # optional, as OpenSim's ID tool
    loads = inverse_dynamics(model, kin, contact_loads_or_wrenches)

:func:`inverse_dynamics` evaluates Drake's ``CalcInverseDynamics`` through
:meth:`gaitopt.model.model.Model.inverse_dynamics` at every frame of ``kin`` (``q``, ``q̇``, ``q̈``
are used as given), applies the external loads, and returns a :class:`JointLoads` holding

- ``tau`` (T, nq): the generalized force of every coordinate, N·m for rotational and N for
  translational coordinates, signed as OpenSim signs ``<coordinate>_moment`` / ``<coordinate>_force``
  (the force an ideal actuator on that coordinate must apply);
- ``tau_per_kg``: the same divided by the model's mass;
- ``power`` (T, nq): ``tau * q̇``, W;
- the pelvis residual force and moment in world (see :mod:`gaitopt.dynamics.residuals`), with
  RMS/peak summaries and the Hicks et al. (2015) verdict in ``info["residuals"]``.

OpenSim's ID tool, when its ``lowpass_cutoff_frequency_for_coordinates`` is set, pads, resamples and
low-pass filters the coordinates and differentiates a quintic spline of them;
:func:`gaitopt.kinematics.prepare_kinematics` reproduces that through
:func:`gaitopt.kinematics.filtering.derivatives_like_opensim`, so that the
results are comparable frame by frame.
"""

from __future__ import annotations

import warnings
from typing import Sequence

import numpy as np

from gaitopt.dynamics import residuals as _res
from gaitopt.dynamics.types import JointLoads
from gaitopt.errors import MissingDataError, ModelError
from gaitopt.grf.types import ContactLoads
from gaitopt.kinematics.types import Kinematics
from gaitopt.model.model import ExternalWrench, Model

__all__ = ["inverse_dynamics", "wrenches_from_contact_loads", "align_kinematics"]


def align_kinematics(model: Model, kin: Kinematics) -> Kinematics:
    """Return ``kin`` with its coordinates in the model's order.

    Coordinates the model has but ``kin`` lacks are held at the model's default value with zero
    rates (what OpenSim's ID tool does, ``"coordinate file does not contain coordinate ..."``) and a
    warning names them; coordinates ``kin`` has but the model lacks are dropped with a warning.

    Parameters
    ----------
    model : Model
    kin : Kinematics

    Returns
    -------
    Kinematics
        Same times, ``coordinate_names == model.coordinate_names``.
    """
    if tuple(kin.coordinate_names) == tuple(model.coordinate_names):
        return kin
    T = kin.n_frames
    src = {n: i for i, n in enumerate(kin.coordinate_names)}
    missing = [n for n in model.coordinate_names if n not in src]
    names = set(model.coordinate_names)
    extra = [n for n in kin.coordinate_names if n not in names]
    if len(missing) == model.nq:
        raise MissingDataError(
            f"kinematics ({kin.model_name or 'unnamed'}) share no coordinate with model {model.name!r}; "
            f"kinematics has {', '.join(kin.coordinate_names[:6])}..., model has {', '.join(model.coordinate_names[:6])}..."
        )
    if missing:
        warnings.warn(f"kinematics lack coordinates {', '.join(missing)}; holding them at the model's default values", stacklevel=3)
    if extra:
        warnings.warn(f"kinematics coordinates {', '.join(extra)} are not in model {model.name!r}; ignored", stacklevel=3)
    q = np.tile(model.default_q, (T, 1))
    qd = np.zeros((T, model.nq))
    qdd = np.zeros((T, model.nq))
    for j, n in enumerate(model.coordinate_names):
        i = src.get(n)
        if i is not None:
            q[:, j], qd[:, j], qdd[:, j] = kin.q[:, i], kin.qd[:, i], kin.qdd[:, i]
    return Kinematics(
        times=kin.times, coordinate_names=tuple(model.coordinate_names), q=q, qd=qd, qdd=qdd,
        derivative_method=kin.derivative_method, marker_names=kin.marker_names, marker_error=kin.marker_error,
        marker_rms=kin.marker_rms, marker_max=kin.marker_max, model_name=kin.model_name,
        info={**kin.info, "aligned_to_model": model.name, "missing_coordinates": missing},
    )


def wrenches_from_contact_loads(loads: ContactLoads, times: np.ndarray | None = None) -> list[ExternalWrench]:
    """One :class:`ExternalWrench` per foot from :class:`ContactLoads`, optionally resampled.

    Parameters
    ----------
    loads : ContactLoads
        ``f_W`` (T, F, 3) N, ``p_WCp`` (T, F, 3) m (NaN when unloaded), ``free_moment`` (T, F)
        N·m, the free moment about the world vertical (+z) at the CoP.
    times : ndarray, shape (T2,), optional
        s. When given and different from ``loads.times``, forces and free moments are interpolated
        linearly and the CoP is interpolated where the foot is loaded at both neighbouring samples
        (NaN elsewhere). Times outside ``loads.times`` raise :class:`MissingDataError`.

    Returns
    -------
    list of ExternalWrench
        ``p_WP`` the CoP (NaN rows: no load), ``f_P_W`` the force, ``tau_W = [0, 0, free moment]``.
    """
    lt = np.asarray(loads.times, float)
    f, p, tz = loads.f_W, loads.p_WCp, loads.free_moment
    loaded = np.asarray(loads.in_contact, bool) & np.all(np.isfinite(p), axis=2)
    if times is not None:
        times = np.asarray(times, float)
        same = len(times) == len(lt) and np.allclose(times, lt, atol=1e-9, rtol=0)
        if not same:
            tol = 0.5 * float(np.min(np.diff(lt))) if len(lt) > 1 else 1e-9
            if times[0] < lt[0] - tol or times[-1] > lt[-1] + tol:
                raise MissingDataError(
                    f"external loads ({loads.source or 'contact loads'}) cover {lt[0]:g}-{lt[-1]:g} s, "
                    f"kinematics need {times[0]:g}-{times[-1]:g} s"
                )
            tt = np.clip(times, lt[0], lt[-1])
            F = len(loads.sides)
            f2 = np.empty((len(tt), F, 3))
            p2 = np.full((len(tt), F, 3), np.nan)
            tz2 = np.empty((len(tt), F))
            k = np.clip(np.searchsorted(lt, tt, side="right") - 1, 0, len(lt) - 2)
            w = ((tt - lt[k]) / (lt[k + 1] - lt[k]))[:, None]
            for s in range(F):
                fs = np.where(loaded[:, s, None], np.nan_to_num(f[:, s]), 0.0)
                f2[:, s] = (1 - w) * fs[k] + w * fs[k + 1]
                ts = np.where(loaded[:, s], np.nan_to_num(tz[:, s]), 0.0)
                tz2[:, s] = (1 - w[:, 0]) * ts[k] + w[:, 0] * ts[k + 1]
                both = loaded[k, s] & loaded[k + 1, s]
                ps = (1 - w) * np.nan_to_num(p[k, s]) + w * np.nan_to_num(p[k + 1, s])
                p2[both, s] = ps[both]
                # a sample exactly on a loaded frame keeps it even when the neighbour is not loaded
                exact = (w[:, 0] < 1e-12) & loaded[k, s] & ~both
                p2[exact, s] = p[k[exact], s]
            f, p, tz = f2, p2, tz2
            loaded = np.all(np.isfinite(p), axis=2)
    out = []
    for s, body in enumerate(loads.bodies):
        p_s = np.where(loaded[:, s, None], p[:, s], np.nan)
        tau = np.zeros((len(p_s), 3))
        tau[:, 2] = np.where(loaded[:, s], np.nan_to_num(tz[:, s]), 0.0)
        out.append(ExternalWrench(body=body, p_WP=p_s, f_P_W=np.where(loaded[:, s, None], np.nan_to_num(f[:, s]), 0.0), tau_W=tau))
    return out


def inverse_dynamics(
    model: Model,
    kin: Kinematics,
    loads: ContactLoads | Sequence[ExternalWrench] | None = None,
    *,
    gravity: bool = True,
    loads_source: str | None = None,
    floor_height_m: float | None = None,
) -> JointLoads:
    """Generalized forces, joint powers and pelvis residuals over a trial.

    Parameters
    ----------
    model : Model
    kin : Kinematics
        ``q``, ``qd``, ``qdd`` (T, nq) used as they are (filter them first with
        :func:`prepare_kinematics` to match OpenSim's ID tool).  Coordinates are matched by name
        (:func:`align_kinematics`).
    loads : ContactLoads or sequence of ExternalWrench or None
        External loads. :class:`ContactLoads` (estimated or measured, per foot) are resampled to
        ``kin.times`` when needed; :class:`ExternalWrench` series must already be sampled at
        ``kin.times`` (shape (T, 3) each, NaN application point = no load). None: no external load
        (the residuals then carry the whole ground reaction).
    gravity : bool, keyword-only
        Include gravity (default True).
    loads_source : str, keyword-only, optional
        Recorded in ``JointLoads.loads_source``; defaults to ``loads.source`` for ContactLoads,
        ``"external wrenches"`` for a list, ``"none"`` without loads.
    floor_height_m : float, keyword-only, optional
        Floor height (world z, m) from which the CoM height of the Hicks et al. (2015) moment criterion
        is measured. Default: the median height of the loaded application points, or 0 without loads.

    Returns
    -------
    JointLoads
        ``tau`` (T, nq) N·m or N, ``tau_per_kg`` (T, nq) N·m/kg or N/kg, ``power`` (T, nq) W,
        ``residual_force_W`` (T, 3) N and ``residual_moment_W`` (T, 3) N·m about the pelvis origin
        in world (NaN when the model has no floating base).  ``info`` holds ``"residuals"`` (see
        :func:`gaitopt.dynamics.residuals.residual_summary`), ``"residual_columns"`` (OpenSim's
        per-coordinate residual names), ``"peak_external_force_n"``, ``"com_height_m"``,
        ``"derivative_method"``, ``"frames_per_second"`` and any plate-assignment report carried by
        the loads.
    """
    import time as _time

    kin = align_kinematics(model, kin)
    T = kin.n_frames
    times = np.asarray(kin.times, float)
    info: dict = {"derivative_method": kin.derivative_method}
    if loads is None:
        wrenches: list[ExternalWrench] = []
        source = loads_source or "none"
    elif isinstance(loads, ContactLoads):
        wrenches = wrenches_from_contact_loads(loads, times)
        source = loads_source or loads.source or "contact loads"
        for key in ("assignment", "plate_assignment", "assignment_report"):
            if key in loads.info:
                info["plate_assignment"] = loads.info[key]
    else:
        wrenches = list(loads)
        source = loads_source or "external wrenches"
        for w in wrenches:
            for name in ("p_WP", "f_P_W", "tau_W"):
                if np.shape(getattr(w, name)) != (T, 3):
                    raise ValueError(f"ExternalWrench on {w.body!r}: {name} has shape {np.shape(getattr(w, name))}, expected {(T, 3)} (one row per kinematics frame)")
    for w in wrenches:
        try:
            model.body_frame(w.body)
        except ModelError as e:
            raise ModelError(f"external load applied to body {w.body!r}: {e}") from None

    t0 = _time.perf_counter()
    tau = model.inverse_dynamics(kin.q, kin.qd, kin.qdd, wrenches, gravity=gravity)
    wall = _time.perf_counter() - t0
    info["wall_time_s"] = wall
    info["frames_per_second"] = T / wall if wall > 0 else float("inf")

    mass = float(model.total_mass)
    power = tau * kin.qd

    # External-load magnitudes for the residual criteria.
    f_ext = np.zeros((T, 3))
    heights = []
    for w in wrenches:
        ok = np.all(np.isfinite(w.p_WP), axis=1)
        f_ext[ok] += np.nan_to_num(w.f_P_W[ok])
        heights.append(w.p_WP[ok, 2])
    peak_ext = float(np.max(np.linalg.norm(f_ext, axis=1))) if wrenches else 0.0
    if floor_height_m is None:
        h = np.concatenate(heights) if heights else np.empty(0)
        floor_height_m = float(np.median(h)) if h.size else 0.0
    com_h = float(np.mean(model.com_position(kin.q)[:, 2]) - floor_height_m)
    info.update(peak_external_force_n=peak_ext, com_height_m=com_h, floor_height_m=floor_height_m)

    if model.floating_coordinates:
        F_W, M_W, p_WPo = _res.residual_wrench(model, kin.q, tau)
        info["residual_moment_about"] = "pelvis origin"
        info["pelvis_body"] = _res.pelvis_body(model)
        cols = _res.residual_columns(model, tau)
        info["residual_columns"] = cols
        info["residuals"] = _res.residual_summary(
            F_W, M_W, cols, body_weight_n=mass * float(np.linalg.norm(model.gravity_W)),
            peak_external_force_n=peak_ext, com_height_m=com_h,
        )
    else:
        F_W = np.full((T, 3), np.nan)
        M_W = np.full((T, 3), np.nan)
        info["residuals"] = None
        info["residual_moment_about"] = "no floating base: no residuals"

    return JointLoads(
        times=times, coordinate_names=tuple(model.coordinate_names), tau=tau, tau_per_kg=tau / mass,
        power=power, residual_force_W=F_W, residual_moment_W=M_W, body_mass_kg=mass, loads_source=source, info=info,
    )
