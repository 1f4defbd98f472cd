"""External loads for inverse dynamics from OpenSim ExternalLoads files.

Two routes lead to the wrenches :func:`gaitopt.dynamics.inverse_dynamics` applies:

- :func:`external_wrenches`: an OpenSim ExternalLoads ``.xml`` (read by
  :func:`gaitopt.io.opensim.read_external_loads`) and its ``.mot`` data, sampled at the kinematics
  times the way OpenSim's ``ExternalForce`` does (interpolating natural cubic spline — OpenSim's
  ``GCVSpline`` of degree 3 with zero error variance — for four or more samples, piecewise linear for
  two or three, constant for one), forces and points rotated from the file's ground into world.  The
  loads are applied as the file gives them (no threshold), as OpenSim's ID tool does.
- per-foot :class:`gaitopt.grf.types.ContactLoads` (estimated, or measured plates assigned to the feet by
  :mod:`gaitopt.grf.measured`), turned into wrenches by :func:`gaitopt.dynamics.wrenches_from_contact_loads`.
"""

from __future__ import annotations

import os
import warnings
from typing import Sequence

import numpy as np

from gaitopt.errors import InputFileError, MissingDataError, ModelError
from gaitopt.frames import R_WO
from gaitopt.io.opensim import ExternalForceSpec, Storage, external_force_columns, read_external_loads, read_storage
from gaitopt.model.model import ExternalWrench, Model
from gaitopt.signal import within_sample_span

__all__ = ["ExternalForceSpec", "read_external_loads", "external_wrenches", "sample_like_opensim", "loads_on_the_other_foot"]


def sample_like_opensim(t_src: np.ndarray, y_src: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Evaluate data columns at new times as OpenSim's ``ExternalForce`` does.

    Parameters
    ----------
    t_src : ndarray, shape (N,)
        Sample times, s (increasing).
    y_src : ndarray, shape (N, k)
        Values; NaN samples are bridged by linear interpolation of the finite ones and the result is
        NaN where a NaN sample is the nearest neighbour.
    t : ndarray, shape (T,)
        Times to evaluate, s.

    Returns
    -------
    ndarray, shape (T, k)
        Natural cubic spline interpolation (N >= 4), piecewise linear (N = 2, 3), constant (N = 1).
    """
    from gaitopt.kinematics._bspline import InterpolatingSpline  # scipy's natural CubicSpline, without its 0.2 s import

    t_src = np.asarray(t_src, float)
    y_src = np.asarray(y_src, float).reshape(len(t_src), -1)
    t = np.asarray(t, float)
    out = np.empty((len(t), y_src.shape[1]))
    whole = np.isfinite(y_src).all(axis=0) & (len(t_src) >= 4)
    if whole.any():  # the complete columns share one collocation system: one solve for all of them
        out[:, whole] = InterpolatingSpline(t_src, y_src[:, whole], 3)(t)
    for k in np.flatnonzero(~whole):
        y = y_src[:, k]
        ok = np.isfinite(y)
        if ok.all():
            out[:, k] = np.interp(t, t_src, y) if len(y) > 1 else y[0]
        elif ok.sum() == 0:
            out[:, k] = np.nan
        elif ok.sum() == 1:
            out[:, k] = y[ok][0]
        else:
            out[:, k] = np.interp(t, t_src[ok], y[ok])
        if not ok.all():
            nearest = np.clip(np.searchsorted(t_src, t), 0, len(t_src) - 1)
            prev = np.clip(nearest - 1, 0, len(t_src) - 1)
            use = np.where(np.abs(t_src[prev] - t) < np.abs(t_src[nearest] - t), prev, nearest)
            out[~ok[use], k] = np.nan
    return out


def external_wrenches(
    external_loads: str | os.PathLike | Sequence[ExternalForceSpec],
    times: np.ndarray,
    *,
    storage: Storage | str | os.PathLike | None = None,
    model: Model | None = None,
    q: np.ndarray | None = None,
    R_WG: np.ndarray | None = None,
) -> list[ExternalWrench]:
    """External wrenches of an OpenSim ExternalLoads set, sampled at ``times``, in world.

    Parameters
    ----------
    external_loads : path or sequence of ExternalForceSpec
        The ExternalLoads ``.xml`` (or its parsed forces).
    times : ndarray, shape (T,)
        Times to sample, s (the kinematics frames).
    storage : Storage or path, keyword-only, optional
        The load data; default the ``<datafile>`` named in the ExternalLoads file.
    model : Model, keyword-only, optional
        Needed when a force/point is expressed in a body, when a force has no point (applied at the
        body origin, as OpenSim does), and to check body names.
    q : ndarray, shape (T, nq), keyword-only, optional
        Coordinates at ``times`` (rad, m), with ``model``.
    R_WG : ndarray, shape (3, 3), keyword-only, optional
        Rotation from the file's ground to world; default ``model.metadata["R_WG"]`` when the model
        records one, else :data:`gaitopt.frames.R_WO` (OpenSim ground, Y up).

    Returns
    -------
    list of ExternalWrench
        One per enabled ExternalForce: ``p_WP`` (T, 3) m, ``f_P_W`` (T, 3) N, ``tau_W`` (T, 3) N·m
        (the torque column, a pure torque on the body), all world frame.

    Raises
    ------
    gaitopt.errors.InputFileError
        Missing data file or columns.
    gaitopt.errors.MissingDataError
        ``times`` entirely outside the data's time span (with a partial overlap, the frames beyond the data carry no
        load, with a warning; OpenSim's ID tool extrapolates its splines there).
    gaitopt.errors.ModelError
        A body-expressed load or a force without point given without ``model``/``q``, or an unknown body.
    """
    specs = read_external_loads(external_loads) if isinstance(external_loads, (str, os.PathLike)) else list(external_loads)
    times = np.asarray(times, float)
    T = len(times)
    if R_WG is None:
        R_WG = np.asarray(model.metadata.get("R_WG", R_WO), float) if model is not None else R_WO
    cache: dict = {}

    def data_for(spec):
        """The load data of ``spec`` and the name to call them by (the file given, else the storage's name)."""
        src = storage if storage is not None else spec.data_file
        if src is None:
            raise InputFileError(f"ExternalForce {spec.name!r}: no data file (neither <datafile> nor data_source_name); pass storage=")
        if isinstance(src, Storage):
            return src, src.name
        key = str(src)
        if key not in cache:
            cache[key] = read_storage(src)
        return cache[key], key

    def body_pose(body):
        if model is None or q is None:
            raise ModelError(f"external loads expressed in (or applied at the origin of) body {body!r} need the model and coordinates")
        fr = model.body_frame(body)
        R = np.empty((T, 3, 3))
        p = np.empty((T, 3))
        for t in range(T):
            ctx = model.set_coordinates(np.asarray(q[t], float))
            X = fr.CalcPoseInWorld(ctx)
            R[t], p[t] = X.rotation().matrix(), X.translation()
        return R, p

    out = []
    for spec in specs:
        st, label = data_for(spec)
        span = (st.times[0], st.times[-1])
        if T and (times[-1] < span[0] or times[0] > span[1]):
            raise MissingDataError(
                f"{label}: external load data cover {span[0]:g}-{span[1]:g} s, outside the coordinates' "
                f"{times[0]:g}-{times[-1]:g} s; check the time range and the files"
            )
        # Frames beyond the data carry no load.  OpenSim's ID tool extrapolates its splines there, which a few tenths of a
        # second out gives kilonewtons from nothing (a GRF file 0.3 s late: 108 kN residual); gaitopt does not.
        beyond = ~within_sample_span(times, st.times, float(np.min(np.diff(st.times))) if len(st.times) > 1 else 0.0)
        if beyond.any():
            warnings.warn(
                f"{label}: external load data cover {span[0]:g}-{span[1]:g} s but the coordinates span "
                f"{times[0]:g}-{times[-1]:g} s: {int(beyond.sum())} frame(s) beyond the data carry no load there "
                "(OpenSim's ID tool would extrapolate its splines)", stacklevel=2)
        if model is not None:
            try:
                model.body_frame(spec.applied_to_body)
            except ModelError as e:
                raise ModelError(f"ExternalForce {spec.name!r}: {e}") from None

        def sampled(ident, what):
            return sample_like_opensim(st.times, external_force_columns(st, spec, what), times) if ident else None

        f = sampled(spec.force_identifier, "force")
        p = sampled(spec.point_identifier, "point")
        tq = sampled(spec.torque_identifier, "torque")
        if f is None and tq is None:
            raise InputFileError(f"ExternalForce {spec.name!r}: neither force_identifier nor torque_identifier given")
        f = np.zeros((T, 3)) if f is None else np.nan_to_num(f)
        tq = np.zeros((T, 3)) if tq is None else np.nan_to_num(tq)
        f[beyond], tq[beyond] = 0.0, 0.0
        if p is not None:
            p = p.copy()
            p[beyond] = np.nan
        fb = spec.force_expressed_in_body.strip()
        if fb.lower() == "ground":
            f_W, tq_W = f @ R_WG.T, tq @ R_WG.T
        else:
            R, _ = body_pose(fb)
            f_W, tq_W = np.einsum("tij,tj->ti", R, f), np.einsum("tij,tj->ti", R, tq)
        pb = spec.point_expressed_in_body.strip()
        if p is None:
            _, p_W = body_pose(spec.applied_to_body)
        elif pb.lower() == "ground":
            p_W = p @ R_WG.T
        else:
            R, o = body_pose(pb)
            p_W = o + np.einsum("tij,tj->ti", R, p)
        bad = ~np.all(np.isfinite(p_W), axis=1)
        p_W[bad] = np.nan
        out.append(ExternalWrench(body=spec.applied_to_body, p_WP=p_W, f_P_W=f_W, tau_W=tq_W))
    return out


def loads_on_the_other_foot(model, q, wrenches, *, min_fraction_bw: float = 0.1) -> list:
    """Foot loads that lie under the other foot: left and right swapped in a GRF file or its ExternalLoads.

    A ground reaction acts under the foot it is applied to.  For each wrench applied to a foot's body (a
    :class:`~gaitopt.model.model.ContactSpec` ``body``), over the frames where it carries more than ``min_fraction_bw``
    of body weight (where a CoP is reliable) and both feet's sole points are known: the horizontal distance from its point
    to the nearest sole point of its own foot and of the other.  Nearer the other foot in more than half of those frames
    means the load is the other foot's.  No distance threshold: the two feet's distances are compared with each other.

    Parameters
    ----------
    model : gaitopt.model.model.Model
        With contacts for both feet.
    q : ndarray, shape (T, nq)
    wrenches : sequence of gaitopt.model.model.ExternalWrench
        On the frames of ``q``, world frame.
    min_fraction_bw : float
        Loaded frames: vertical force above this fraction of body weight (default 0.1).

    Returns
    -------
    list of str
        One message per load on the other foot (empty when none, or without two feet's contacts).
    """
    contacts = getattr(model, "contacts", None) or {}
    side_of = {c.body: s for s, c in contacts.items()}
    if len(contacts) < 2 or not any(w.body in side_of for w in wrenches):
        return []
    pos = model.contact_positions(np.asarray(q, float))
    bw = model.total_mass * float(np.linalg.norm(model.gravity_W))
    out = []
    for w in wrenches:
        side = side_of.get(w.body)
        if side is None:
            continue
        other = next(s for s in contacts if s != side)
        on = (np.asarray(w.f_P_W)[:, 2] > min_fraction_bw * bw) & np.isfinite(w.p_WP).all(axis=1)
        if on.sum() < 3:
            continue
        d_own = np.min(np.linalg.norm(pos[side][on][:, :, :2] - w.p_WP[on, None, :2], axis=2), axis=1)
        d_other = np.min(np.linalg.norm(pos[other][on][:, :, :2] - w.p_WP[on, None, :2], axis=2), axis=1)
        nearer = d_other < d_own
        if nearer.mean() > 0.5:
            out.append(f"the load applied to {w.body} lies nearer the {other} foot than its own in {int(nearer.sum())} of its "
                       f"{int(on.sum())} loaded frames (median {np.median(d_other):.2f} m from the {other} foot's sole, "
                       f"{np.median(d_own):.2f} m from its own): are the left and right columns, or the bodies in the "
                       "ExternalLoads file, swapped?")
    return out
