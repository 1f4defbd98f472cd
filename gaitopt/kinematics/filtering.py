"""Coordinate filtering and differentiation exactly as OpenSim's Inverse Dynamics tool does it.

OpenSim 4.x ``InverseDynamicsTool`` with ``lowpass_cutoff_frequency_for_coordinates >= 0`` (source:
``InverseDynamicsTool.cpp``, ``Storage::pad``, ``Storage::lowpassIIR``, ``Signal::LowpassIIR``,
``GCVSplineSet``) does, per coordinate column:

1. **Pad** by ``N // 2`` samples at each end with the odd reflection ``2 y₀ − y[k]`` (values and the
   time column alike), which keeps value and slope continuous at the ends.
2. **Resample** when the sampling is not uniform (``mean step − min step > 1e-15``; IK files with
   times printed to the millisecond are not): an interpolating natural quintic spline through the
   padded samples, evaluated at ``t₀ + k·dt_min`` (accumulated) while ``t ≤ t_last``.
3. **Low-pass**: a 3rd-order Butterworth IIR (bilinear transform with pre-warping) run forward then
   backward (zero phase, effective 6th order); the first three outputs of each pass are copies of the
   inputs.
4. **Differentiate**: an interpolating natural quintic spline (``GCVSpline`` of degree 5 with zero error
   variance) through the filtered samples gives ``q``, ``q̇``, ``q̈`` at any time.

The tool reports the frames of the (padded, resampled) grid whose times fall in its time range,
starting at the last grid time at or before the range start.  Without filtering (cut-off < 0) steps
1–3 are skipped and the spline goes through the file's own samples.

Angles may be filtered in degrees or radians alike (every step is linear).  :func:`prepare_kinematics`
applies the whole tool step to a :class:`Kinematics` (filter, differentiate, select the tool's frames).
"""

from __future__ import annotations

import math

import numpy as np

from gaitopt.errors import MissingDataError
from gaitopt.kinematics.types import Kinematics

__all__ = [
    "prepare_kinematics",
    "opensim_pad",
    "butterworth3_filtfilt",
    "opensim_lowpass",
    "derivatives_like_opensim",
    "opensim_output_times",
    "interpolating_spline",
    "MIN_SAMPLES",
]

_EPS = 2.220446049250313e-16  # SimTK::Eps

MIN_SAMPLES = 4
"""Fewest samples OpenSim's ID-tool filtering and spline derivatives take (:func:`opensim_lowpass`)."""


def opensim_pad(times: np.ndarray, y: np.ndarray, n: int):
    """Odd-reflection padding of OpenSim's ``Signal::Pad`` (times and values).

    Parameters
    ----------
    times : ndarray, shape (T,)
    y : ndarray, shape (T,) or (T, k)
    n : int
        Samples added at each end (``0 <= n < T``).

    Returns
    -------
    t_pad : ndarray, shape (T + 2n,)
    y_pad : ndarray, shape (T + 2n, ...)
    """
    times = np.asarray(times, dtype=float)
    y = np.asarray(y, dtype=float)
    if n == 0:
        return times.copy(), y.copy()
    if n >= len(times):
        raise ValueError(f"pad size {n} must be smaller than the number of samples {len(times)}")

    def pad(a):
        head = 2.0 * a[0] - a[n:0:-1]
        tail = 2.0 * a[-1] - a[-2 : -n - 2 : -1]
        return np.concatenate([head, a, tail], axis=0)

    return pad(times), pad(y)


def butterworth3_filtfilt(y: np.ndarray, dt: float, cutoff_hz: float) -> np.ndarray:
    """OpenSim's ``Signal::LowpassIIR``: 3rd-order Butterworth, forward and backward.

    Parameters
    ----------
    y : ndarray, shape (T,) or (T, k)
        Uniformly sampled signal(s), time first.
    dt : float
        Sample interval, s.
    cutoff_hz : float
        Cut-off, Hz (clamped to 0.49·fs as OpenSim does).

    Returns
    -------
    ndarray, same shape as ``y``
    """
    y = np.asarray(y, dtype=float)
    fs = 1.0 / dt
    fc = cutoff_hz if cutoff_hz < 0.5 * fs else 0.49 * fs
    wa = math.tan(2.0 * math.pi * fc * dt / 2.0)
    wa2, wa3 = wa * wa, wa * wa * wa
    den = (wa + 1.0) * (wa2 + wa + 1.0)
    a = np.array([wa3, 3 * wa3, 3 * wa3, wa3]) / den
    b1 = (3 * wa3 + 2 * wa2 - 2 * wa - 3) / den
    b2 = (3 * wa3 - 2 * wa2 - 2 * wa + 3) / den
    b3 = (wa - 1.0) * (wa2 - wa + 1.0) / den
    a0, a1, a2, a3 = (float(v) for v in a)

    def one_pass(x):
        # OpenSim's recursion: y[0..2] = x[0..2], then y[n] = Σ a_k x[n-k] − Σ b_k y[n-k] from n = 3 on, every
        # column at once (numpy; scipy.signal.lfilter would cost a second of import in every process)
        out = np.empty_like(x)
        out[:3] = x[:3]
        for n in range(3, len(x)):
            out[n] = a0 * x[n] + a1 * x[n - 1] + a2 * x[n - 2] + a3 * x[n - 3] - b1 * out[n - 1] - b2 * out[n - 2] - b3 * out[n - 3]
        return out

    flat = y.reshape(len(y), -1)
    res = one_pass(one_pass(flat)[::-1])[::-1]
    return np.ascontiguousarray(res).reshape(y.shape)


def interpolating_spline(times: np.ndarray, y: np.ndarray, degree: int = 5):
    """Interpolating natural spline of odd degree through samples (OpenSim ``GCVSpline``, zero variance).

    ``scipy.interpolate.make_interp_spline(times, y, k=degree, bc_type=...)`` with the derivatives of orders
    ``(degree+1)/2 … degree−1`` zero at both ends, computed without importing ``scipy.interpolate``
    (:mod:`gaitopt.kinematics._bspline`; equal to scipy's to 1e-13, ``tests/test_bspline.py``).

    Parameters
    ----------
    times : ndarray, shape (T,), increasing
    y : ndarray, shape (T,) or (T, k)
    degree : {1, 3, 5, 7}

    Returns
    -------
    gaitopt.kinematics._bspline.InterpolatingSpline
        Call it with ``nu=0, 1, 2`` for value and derivatives.
    """
    from gaitopt.kinematics._bspline import InterpolatingSpline

    return InterpolatingSpline(np.asarray(times, float), np.asarray(y, float), degree)


def opensim_lowpass(times: np.ndarray, q: np.ndarray, cutoff_hz: float):
    """Pad, resample (if non-uniform) and low-pass like OpenSim's ID tool (steps 1–3 of the module doc).

    Parameters
    ----------
    times : ndarray, shape (T,), s
    q : ndarray, shape (T,) or (T, n)
        Coordinates (any linear unit).
    cutoff_hz : float

    Returns
    -------
    t_grid : ndarray, shape (G,)
        The padded (and resampled) times, s.
    q_filtered : ndarray, shape (G, ...) on ``t_grid``.
    """
    times = np.asarray(times, dtype=float)
    q = np.asarray(q, dtype=float)
    if len(times) < MIN_SAMPLES:
        raise ValueError(f"need at least {MIN_SAMPLES} samples to filter, got {len(times)}")
    t, y = opensim_pad(times, q, len(times) // 2)
    dtmin = float(np.min(np.diff(t)))
    if dtmin < _EPS:
        raise ValueError("coordinate times must be strictly increasing")
    avg = (t[-1] - t[0]) / (len(t) - 1)
    if avg - dtmin > _EPS:
        spl = interpolating_spline(t, y, 5)
        grid = [t[0]]
        x = t[0]
        while True:
            x += dtmin
            if x > t[-1]:
                break
            grid.append(x)
        t = np.array(grid)
        y = spl(t)
    return t, butterworth3_filtfilt(y, dtmin, cutoff_hz)


def opensim_output_times(times: np.ndarray, cutoff_hz: float | None, time_range: tuple | None = None) -> np.ndarray:
    """Times at which OpenSim's ID tool reports, for coordinate samples at ``times``.

    Parameters
    ----------
    times : ndarray, shape (T,), s
    cutoff_hz : float or None
        ``None`` or negative: no filtering (the file's own times).
    time_range : (float, float), optional
        The tool's ``time_range``; default all.

    Returns
    -------
    ndarray, shape (K,), s
    """
    times = np.asarray(times, dtype=float)
    if cutoff_hz is not None and cutoff_hz >= 0:
        grid, _ = opensim_lowpass(times, np.zeros(len(times)), cutoff_hz)
    else:
        grid = times
    if time_range is None:
        return grid.copy()
    t0, t1 = time_range
    i0 = max(int(np.searchsorted(grid, t0, side="right")) - 1, 0)
    i1 = max(int(np.searchsorted(grid, t1, side="right")) - 1, 0)
    return grid[i0 : i1 + 1].copy()


def derivatives_like_opensim(times: np.ndarray, q: np.ndarray, cutoff_hz: float | None, *, at: np.ndarray | None = None):
    """Filtered coordinates and their first two time derivatives as OpenSim's ID tool computes them.

    Parameters
    ----------
    times : ndarray, shape (T,), s
    q : ndarray, shape (T, n) or (T,)
        Coordinates (rad and m, or degrees: the result keeps the unit).
    cutoff_hz : float or None
        Low-pass cut-off, Hz; ``None`` or negative for no filtering.
    at : ndarray, shape (K,), optional
        Evaluation times, s (default: :func:`opensim_output_times` over the whole record).

    Returns
    -------
    q, qd, qdd : ndarray, shape (K, n) (or (K,))
        Values, first and second derivatives (unit, unit/s, unit/s²).
    """
    times = np.asarray(times, dtype=float)
    q = np.asarray(q, dtype=float)
    if cutoff_hz is not None and cutoff_hz >= 0:
        t, y = opensim_lowpass(times, q, cutoff_hz)
    else:
        t, y = times, q
    spl = interpolating_spline(t, y, 5)
    if at is None:
        at = opensim_output_times(times, cutoff_hz)
    at = np.asarray(at, dtype=float)
    return spl(at), spl(at, 1), spl(at, 2)


def prepare_kinematics(
    kin: Kinematics,
    *,
    lowpass_hz: float | None = None,
    time_range: tuple[float, float] | None = None,
    differentiate: bool = False,
) -> Kinematics:
    """Filter and differentiate coordinates as OpenSim's ID tool does, and select its frames.

    With ``lowpass_hz`` set, ``kin.q`` is passed to
    :func:`derivatives_like_opensim` (reflective padding, resampling to the
    smallest time step, IIR low-pass, quintic spline derivatives); ``kin.qd``/``kin.qdd``
    are discarded.  Without it the coordinates are not filtered, and their derivatives are kept unless
    ``differentiate`` asks for OpenSim's quintic-spline derivatives of the unfiltered coordinates.

    The frames kept are OpenSim's: from the last sample at or before ``max(t0, first time)`` to the
    last sample at or before ``min(t1, last time)``.

    Parameters
    ----------
    kin : Kinematics
    lowpass_hz : float or None, keyword-only
        Low-pass cut-off, Hz (OpenSim ``lowpass_cutoff_frequency_for_coordinates``); None (default)
        for no filtering.  Must be positive when given.
    differentiate : bool, keyword-only
        Without ``lowpass_hz``: recompute ``qd``, ``qdd`` from ``q`` as OpenSim does (quintic spline
        through the samples) instead of keeping ``kin``'s (default False).
    time_range : (float, float) or None, keyword-only
        s; None (default) keeps all frames.

    Returns
    -------
    Kinematics
        ``derivative_method`` records what was done.
    """
    times, q, qd, qdd = np.asarray(kin.times, float), kin.q, kin.qd, kin.qdd
    method = kin.derivative_method
    if time_range is not None:
        t0, t1 = float(time_range[0]), float(time_range[1])
        if t1 < t0:
            raise ValueError(f"time_range must be (start, end) with start <= end, got {time_range!r}")
        if t1 < times[0] or t0 > times[-1]:
            raise MissingDataError(f"time range {t0:g}-{t1:g} s selects no frame of the coordinates ({times[0]:g}-{times[-1]:g} s)")
    if lowpass_hz is not None and not (np.isfinite(lowpass_hz) and lowpass_hz > 0):
        raise ValueError(f"lowpass_hz must be a positive frequency in Hz or None, got {lowpass_hz!r}")
    sel = slice(None)
    if lowpass_hz is not None or differentiate:
        # OpenSim reports the frames of its (padded, resampled) grid inside the time range — which may
        # reach into the padding, as OpenSim's does; without a time range, those of the record itself.
        tr = (t0, t1) if time_range is not None else (times[0], times[-1])
        at = opensim_output_times(times, lowpass_hz, tr)
        q, qd, qdd = (np.asarray(a, float) for a in derivatives_like_opensim(times, np.asarray(q, float), lowpass_hz, at=at))
        if lowpass_hz is not None:
            method = f"OpenSim ID-tool filter: pad, resample, IIR low-pass {lowpass_hz:g} Hz, quintic spline derivatives"
        else:
            method = "OpenSim ID tool without filter: quintic spline derivatives"
        resampled = not (len(at) <= len(times) and np.all(np.isin(np.round(at, 9), np.round(times, 9))))
        times = np.asarray(at, float)
    else:
        resampled = False
        if time_range is not None:
            start, final = max(times[0], t0), min(times[-1], t1)
            sel = slice(_find_index(times, start), _find_index(times, final) + 1)
    marker_error = kin.marker_error
    if marker_error is not None and (resampled or len(marker_error) != len(times)):
        marker_error = None
    keep_markers = marker_error is not None
    return Kinematics(
        times=times[sel], coordinate_names=tuple(kin.coordinate_names), q=np.asarray(q)[sel], qd=np.asarray(qd)[sel],
        qdd=np.asarray(qdd)[sel], derivative_method=method,
        marker_names=kin.marker_names if keep_markers else (),
        marker_error=marker_error[sel] if keep_markers else None,
        marker_rms=kin.marker_rms[sel] if keep_markers and kin.marker_rms is not None else None,
        marker_max=kin.marker_max[sel] if keep_markers and kin.marker_max is not None else None,
        model_name=kin.model_name,
        info={**kin.info, "lowpass_hz": lowpass_hz, "time_range": time_range},
    )


def _find_index(times: np.ndarray, t: float) -> int:
    """OpenSim ``Storage::findIndex``: index of the last sample at or before ``t`` (1e-9 s tolerance)."""
    i = int(np.searchsorted(times, t + 1e-9, side="right")) - 1
    return min(max(i, 0), len(times) - 1)
