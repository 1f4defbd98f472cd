"""Signal processing for time-first arrays: zero-lag filtering, gap filling, resampling, derivatives.

Every function takes arrays shaped ``(T, ...)`` (time first) and works column by column over the
trailing dimensions. Rates are in Hz, times in s.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

# scipy.signal takes about half a second to import (it imports scipy.stats), scipy.interpolate a fifth: neither is
# imported by the low-pass filter (its Butterworth design and forward-backward pass are below, in numpy and LAPACK's
# banded triangular solve), and scipy.interpolate only where a gap is really bridged by a spline, so that reading a
# file (``gaitopt inspect``) and a trial's pipeline in every batch worker do not pay for them.

__all__ = [
    "butter_filtfilt",
    "fill_gaps",
    "nan_runs",
    "true_runs",
    "within_sample_span",
    "away_from_ends",
    "resample",
    "spline_derivatives",
    "central_difference",
    "residual_analysis_cutoff",
    "stride_frequency",
    "stride_harmonic_cutoff",
    "STRIDE_HARMONICS",
    "moving_mean",
    "on_time_grid",
]


def _as2d(x: np.ndarray):
    x = np.asarray(x, dtype=float)
    shape = x.shape
    return x.reshape(shape[0], -1), shape


def _lowpass_sos(rate_hz: float, cutoff_hz: float, order: int):
    """Second-order sections of the single-pass Butterworth whose forward-backward use is -3 dB at ``cutoff_hz``."""
    if not (rate_hz > 0 and 0 < cutoff_hz < rate_hz / 2):
        raise ValueError(f"butter_filtfilt: need 0 < cutoff_hz ({cutoff_hz}) < rate_hz/2 ({rate_hz / 2})")
    if order < 1:
        raise ValueError("butter_filtfilt: order must be >= 1")
    # Correction for the double pass: |H|^2 of an order-n Butterworth at fc' gives -3 dB at fc.
    c = (2.0 ** 0.5 - 1.0) ** (1.0 / (2.0 * order))
    wc = np.tan(np.pi * cutoff_hz / rate_hz) / c  # pre-warped analog frequency
    wn = 2.0 * np.arctan(wc) / np.pi  # back to a digital frequency, 1 = Nyquist
    if not 0 < wn < 1:
        raise ValueError(f"butter_filtfilt: cut-off {cutoff_hz} Hz too close to Nyquist for rate {rate_hz} Hz")
    return _butter_lowpass_sos(order, wn)


def _butter_lowpass_sos(order: int, wn: float) -> np.ndarray:
    """``scipy.signal.butter(order, wn, "low", output="sos")`` in numpy: the analog prototype's poles on the unit
    circle scaled to the pre-warped cut-off, the bilinear transform (every zero at z = -1), conjugate pairs as
    sections ordered from the unit circle's farthest pole to its nearest with the gain in the first, as scipy
    orders them; for an odd order the real pole's section comes first with a single zero (scipy moves that zero
    between sections with ``wn``: the same transfer function).  ``tests/test_signal.py`` compares them."""
    warped = 4.0 * np.tan(np.pi * wn / 2.0)  # bilinear transform at fs = 2 (wn: 1 = Nyquist)
    m = np.arange(-order + 1, order, 2)
    p = -np.exp(1j * np.pi * m / (2 * order)) * warped
    pd = (4.0 + p) / (4.0 - p)
    gain = warped ** order * float(np.real(1.0 / np.prod(4.0 - p)))
    real = np.abs(pd.imag) <= 1e-14 * np.abs(pd)
    pairs = sorted(pd[~real & (pd.imag > 0)], key=abs)
    sos = [[1.0, 1.0, 0.0, 1.0, -float(q.real), 0.0] for q in pd[real]]
    sos += [[1.0, 2.0, 1.0, 1.0, -2.0 * q.real, abs(q) ** 2] for q in pairs]
    sos = np.array(sos)
    sos[0, :3] *= gain
    return sos


def _sos_section(row: np.ndarray, u: np.ndarray) -> np.ndarray:
    """One second-order section over the columns of ``u`` (T, n), started in its steady state for ``u[0]``.

    With ``A`` and ``B`` the section's denominator and numerator as banded lower-triangular Toeplitz matrices, the
    output is ``g u₀ + A⁻¹ B (u - u₀)`` (``g`` its DC gain): the response of a linear filter that starts at rest
    for the constant ``u₀`` is ``g u₀`` plus its zero-state response to the rest, which is exactly
    ``scipy.signal.sosfilt`` with ``zi = sosfilt_zi(sos) · x₀`` in a cascade (each section's first output is
    ``g u₀``).  ``A⁻¹`` by LAPACK's banded triangular solve (forward substitution, every column at once).
    """
    from scipy.linalg import lapack

    b0, b1, b2, _, a1, a2 = (float(v) for v in row)
    u0 = u[0]
    d = u - u0
    r = b0 * d
    r[1:] += b1 * d[:-1]
    r[2:] += b2 * d[:-2]
    ab = np.empty((3, u.shape[0]))
    ab[0], ab[1], ab[2] = 1.0, a1, a2
    y, info = lapack.dtbtrs(ab, r, uplo="L")
    if info != 0:  # pragma: no cover - a unit diagonal is never singular
        raise FloatingPointError(f"banded triangular solve failed (LAPACK info {info})")
    return y + ((b0 + b1 + b2) / (1.0 + a1 + a2)) * u0


def _sosfiltfilt(sos: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``scipy.signal.sosfiltfilt(sos, x, axis=0)`` (odd extension, its default pad length) in numpy and LAPACK.

    Agrees with scipy to about 1e-11 of the signal's magnitude (``tests/test_signal.py``).
    """
    x = np.asarray(x, dtype=float)
    flat = x.reshape(x.shape[0], -1)
    zeros = min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    pad = 3 * (2 * len(sos) + 1 - zeros)
    if flat.shape[0] <= pad:
        raise ValueError(f"sosfiltfilt: need more than {pad} samples, got {flat.shape[0]}")
    y = np.concatenate([2 * flat[0] - flat[pad:0:-1], flat, 2 * flat[-1] - flat[-2:-pad - 2:-1]])
    for row in sos:
        y = _sos_section(row, y)
    y = y[::-1]
    for row in sos:
        y = _sos_section(row, y)
    return np.ascontiguousarray(y[::-1][pad:-pad]).reshape(x.shape)


def butter_filtfilt(x: np.ndarray, rate_hz: float, cutoff_hz: float, order: int = 4) -> np.ndarray:
    """Zero-lag low-pass Butterworth filter (forward-backward, second-order sections).

    The forward-backward pass doubles the effective order and squares the magnitude response,
    so the -3 dB point of the combined filter lies below ``cutoff_hz``; this function corrects the
    cut-off (Winter, *Biomechanics and Motor Control of Human Movement*, 4th ed., §3.4.4.4) so that
    the *combined* response is -3 dB at ``cutoff_hz``. NaN runs are left NaN: each finite run is
    filtered on its own (runs too short to filter are returned unchanged).

    Parameters
    ----------
    x : ndarray, shape (T, ...)
    rate_hz : float
        Sample rate, Hz.
    cutoff_hz : float
        Cut-off of the combined (two-pass) filter, Hz; must be below ``rate_hz / 2``.
    order : int
        Order of the single-pass Butterworth filter (default 4; the two passes give order 8).

    Returns
    -------
    ndarray, same shape as ``x``
    """
    sos = _lowpass_sos(rate_hz, cutoff_hz, order)
    X, shape = _as2d(x)
    out = X.copy()
    padmin = 3 * (2 * len(sos) + 1)
    # Columns sharing a finite run (every column without gaps, a marker's x, y and z) are filtered in one
    # call along axis 0: each column's result is bit-identical to filtering it alone, and a call has a fixed
    # overhead whatever its width (with scipy's sosfiltfilt: a trial's 120 marker coordinates 1.2 s -> 0.03 s).
    by_run: dict = {}
    finite = np.isfinite(X)
    for j in np.flatnonzero(finite.all(axis=0)):
        by_run.setdefault((0, X.shape[0]), []).append(j)
    for j in np.flatnonzero(~finite.all(axis=0)):
        for a, b in _runs(finite[:, j]):
            by_run.setdefault((a, b), []).append(j)
    for (a, b), cols in by_run.items():
        if b - a > padmin:
            out[a:b, cols] = _sosfiltfilt(sos, X[a:b, cols])
    return out.reshape(shape)


def moving_mean(x: np.ndarray, width: int) -> np.ndarray:
    """Centred moving mean over ``width`` samples, ends extended with the end values.

    The same as ``scipy.ndimage.uniform_filter1d(x, width, axis=0, mode="nearest")`` (the window of
    sample ``i`` is ``i - width // 2 … i - width // 2 + width - 1``), in numpy alone.

    Parameters
    ----------
    x : ndarray, shape (T, ...)
    width : int
        Window length, samples (>= 1).

    Returns
    -------
    ndarray, same shape as ``x``
    """
    X, shape = _as2d(x)
    w = int(width)
    if w < 1:
        raise ValueError(f"moving_mean: width must be >= 1, not {width}")
    left, right = w // 2, w - 1 - w // 2
    Xp = np.concatenate([np.repeat(X[:1], left, axis=0), X, np.repeat(X[-1:], right, axis=0)])
    c = np.concatenate([np.zeros((1, X.shape[1])), np.cumsum(Xp, axis=0)])
    return ((c[w:] - c[:-w]) / w).reshape(shape)


def _runs(mask: np.ndarray):
    """(start, stop) of the True runs of a boolean vector."""
    m = np.concatenate([[False], mask, [False]]).astype(int)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def on_time_grid(times: np.ndarray, tolerance: float = 0.1) -> tuple[float, np.ndarray]:
    """The record's time grid: its median step and which steps are on it.

    Files print times rounded (60 Hz as 0.016/0.017 s steps), so a step within ``tolerance`` of the median step is on
    the grid; a decimated export's odd last step is not.

    Parameters
    ----------
    times : array_like, shape (T,), T >= 2
        Sample times, s, increasing.
    tolerance : float
        Largest departure from the median step, as a fraction of it (default a tenth).

    Returns
    -------
    step_s : float
        The median step, s.
    on : ndarray of bool, shape (T - 1,)
        True for the steps on the grid.
    """
    steps = np.diff(np.asarray(times, float))
    med = float(np.median(steps))
    return med, np.abs(steps - med) <= tolerance * med


def away_from_ends(times, cutoff_hz: float | None) -> np.ndarray:
    """Frames farther than half a period of the low-pass cut-off from either end of the trial (always leaving out the
    first and last frame).

    A smoother's accelerations near the ends are set by its end conditions, not by the data: a penalty on the second
    derivative (trajectory IK, a smoothing spline) makes them zero at the ends, and a filter's padding makes them the
    padding's; that boundary layer decays within about π/(2π f_c) = 0.5/f_c (83 ms at 6 Hz, 43 ms at the running
    trial's 11.6 Hz).  Without a low-pass only the one-sided first and last frames are left out.

    Parameters
    ----------
    times : array_like, shape (T,)
        s.
    cutoff_hz : float or None

    Returns
    -------
    ndarray of bool, shape (T,)
    """
    t = np.asarray(times, float)
    keep = np.ones(len(t), bool)
    if len(t):
        keep[[0, -1]] = False
        if cutoff_hz:
            margin = 0.5 / float(cutoff_hz)
            keep &= (t - t[0] > margin) & (t[-1] - t > margin)
    return keep


def within_sample_span(times, sample_times, step: float | None = None) -> np.ndarray:
    """Which of ``times`` lie within the span of ``sample_times``, widened by half a sample step at each end, (T,) bool.

    The one rule for data that end before or begin after the frames asked of them (a GRF file shorter than its trial):
    outside the span the data measured nothing, and neither holding the first or last sample nor extrapolating may
    invent it.

    Parameters
    ----------
    times : array_like, shape (T,)
        s.
    sample_times : array_like, shape (N,)
        The data's sample times, s (increasing).
    step : float, optional
        Sample interval, s (default the median step of ``sample_times``; 0 for a single sample).

    Returns
    -------
    ndarray of bool, shape (T,)
        All False when there are no samples.
    """
    t = np.asarray(times, float)
    st = np.asarray(sample_times, float)
    if not len(st):
        return np.zeros(len(t), bool)
    if step is None:
        step = float(np.median(np.diff(st))) if len(st) > 1 else 0.0
    tol = 0.5 * step
    return (t >= st[0] - tol) & (t <= st[-1] + tol)


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Runs of True samples of a boolean vector.

    Parameters
    ----------
    mask : array_like of bool, shape (T,)

    Returns
    -------
    list of (start, stop)
        Half-open index ranges ``mask[start:stop]`` that are all True, in order.
    """
    return [(int(a), int(b)) for a, b in _runs(np.asarray(mask, dtype=bool))]


def nan_runs(x: np.ndarray) -> list[tuple[int, int]]:
    """Runs of missing samples of a 1-D signal.

    Parameters
    ----------
    x : ndarray, shape (T,)

    Returns
    -------
    list of (start, stop)
        Half-open index ranges where ``x`` is NaN.
    """
    return _runs(~np.isfinite(np.asarray(x, dtype=float)))


def fill_gaps(x: np.ndarray, times: np.ndarray, *, max_gap_s: float = 0.1, method: str = "cubic") -> np.ndarray:
    """Fill interior NaN gaps no longer than ``max_gap_s`` by interpolation.

    Gaps at the start or end (no data on one side) and longer gaps stay NaN: extrapolating
    marker trajectories invents data.

    Parameters
    ----------
    x : ndarray, shape (T, ...)
    times : ndarray, shape (T,)
        s.
    max_gap_s : float
        Longest gap filled, s (default 0.1 s, a common gait-lab limit).
    method : {"cubic", "linear"}
        Cubic: a C² cubic spline through all valid samples of the column.

    Returns
    -------
    ndarray, same shape as ``x``
    """
    t = np.asarray(times, dtype=float)
    X, shape = _as2d(x)
    if len(t) != X.shape[0]:
        raise ValueError("fill_gaps: times and x must have the same length")
    out = X.copy()
    for j in range(X.shape[1]):
        col = X[:, j]
        good = np.isfinite(col)
        if good.all() or good.sum() < 2:
            continue
        gaps = [(a, b) for a, b in _runs(~good) if a > 0 and b < len(col) and t[b] - t[a - 1] <= max_gap_s + 1e-12]
        if not gaps:
            continue
        if method == "cubic" and good.sum() >= 4:
            import scipy.interpolate  # deferred: only where a gap is bridged (about 0.2 s of import)

            f = scipy.interpolate.CubicSpline(t[good], col[good])
        else:
            f = lambda tt, tg=t[good], cg=col[good]: np.interp(tt, tg, cg)  # noqa: E731
        for a, b in gaps:
            out[a:b, j] = f(t[a:b])
    return out.reshape(shape)


def resample(
    x: np.ndarray,
    rate_hz: float,
    times_out: np.ndarray,
    *,
    t0: float = 0.0,
    cutoff_hz: float | None = None,
) -> np.ndarray:
    """Resample a uniformly sampled signal onto new times, low-passing first when downsampling.

    When the rate ratio is a ratio of small integers (e.g. 2000 Hz -> 250 Hz) a polyphase FIR
    anti-aliasing filter is used (that of ``scipy.signal.resample_poly``, linear end padding, zero phase);
    otherwise a zero-lag Butterworth low-pass at ``cutoff_hz`` followed by linear interpolation.
    NaN samples are linearly bridged before filtering and set back to NaN afterwards (nearest output sample).

    Parameters
    ----------
    x : ndarray, shape (Ta, ...)
        Samples at ``t0 + k / rate_hz``.
    rate_hz : float
        Input rate, Hz.
    times_out : ndarray, shape (T,)
        Output times, s (same clock as ``t0``).
    t0 : float
        Time of the first input sample, s.
    cutoff_hz : float, optional
        Anti-aliasing cut-off; default 0.4 × the output rate (80 % of its Nyquist frequency).

    Returns
    -------
    ndarray, shape (T, ...)
    """
    X, shape = _as2d(x)
    tout = np.asarray(times_out, dtype=float)
    Ta = X.shape[0]
    if Ta == 0:
        return np.full((len(tout),) + shape[1:], np.nan)
    tin = t0 + np.arange(Ta) / rate_hz
    rate_out = 1.0 / float(np.median(np.diff(tout))) if len(tout) > 1 else rate_hz
    bad = ~np.isfinite(X)
    Xf = X.copy()
    for j in np.flatnonzero(bad.any(axis=0)):
        g = ~bad[:, j]
        Xf[:, j] = np.interp(tin, tin[g], X[g, j]) if g.any() else 0.0
    if rate_out < rate_hz * 0.999:
        frac = Fraction(rate_out / rate_hz).limit_denominator(64)
        exact = abs(float(frac) - rate_out / rate_hz) < 1e-9 * (rate_out / rate_hz)
        if exact and cutoff_hz is None and Ta > 8 * frac.denominator:
            Y = _resample_poly_line(Xf, frac.numerator, frac.denominator)
            ty = t0 + np.arange(Y.shape[0]) / (rate_hz * float(frac))
        else:
            fc = 0.4 * rate_out if cutoff_hz is None else cutoff_hz
            Y = butter_filtfilt(Xf, rate_hz, min(fc, 0.45 * rate_hz)) if Ta > 30 else Xf
            ty = tin
    else:
        Y, ty = Xf, tin
    out = np.column_stack([np.interp(tout, ty, Y[:, j], left=np.nan, right=np.nan) for j in range(Y.shape[1])]) \
        if Y.shape[1] else np.zeros((len(tout), 0))
    # allow tiny clock mismatches at the ends
    eps = 0.5 / rate_hz
    for k in (0, -1):
        if len(tout) and np.isnan(out[k]).any():
            if ty[0] - eps <= tout[k] <= ty[-1] + eps:
                out[k] = Y[0] if k == 0 and tout[k] <= ty[0] else (Y[-1] if tout[k] >= ty[-1] else out[k])
    if bad.any():
        idx = np.clip(np.rint((tout - t0) * rate_hz).astype(int), 0, Ta - 1)
        out[bad[idx]] = np.nan
    return out.reshape((len(tout),) + shape[1:])


def _resample_poly_line(x: np.ndarray, up: int, down: int) -> np.ndarray:
    """``scipy.signal.resample_poly(x, up, down, axis=0, padtype="line")`` in numpy alone.

    The same Kaiser-windowed (beta 5) sinc FIR of ``20 max(up, down) + 1`` taps, cut-off
    ``1 / max(up, down)`` of Nyquist, the same sample alignment and the same end extension (the
    line through the first and last samples); numpy only, so that reading a C3D file with force
    plates does not import ``scipy.signal`` (about a second). Agrees with scipy to rounding
    (``tests/test_signal.py``).

    Parameters
    ----------
    x : ndarray, shape (N, C)
    up, down : int
        Positive; the output rate is ``up / down`` times the input rate.

    Returns
    -------
    ndarray, shape (ceil(N up / down), C)
    """
    from math import gcd

    g = gcd(up, down)
    up, down = up // g, down // g
    x = np.asarray(x, dtype=float)
    n_in = x.shape[0]
    if up == down == 1:
        return x.copy()
    n_out = -(-n_in * up // down)
    max_rate = max(up, down)
    f_c = 1.0 / max_rate
    half_len = 10 * max_rate
    numtaps = 2 * half_len + 1
    m = np.arange(numtaps) - 0.5 * (numtaps - 1)
    h = f_c * np.sinc(f_c * m) * np.kaiser(numtaps, 5.0)
    h = h / h.sum() * up
    n_pre_pad = down - half_len % down
    n_pre_remove = (half_len + n_pre_pad) // down
    h = np.concatenate([np.zeros(n_pre_pad), h])
    # extend the input by the line through its end samples, far enough that the filter never sees past it
    e = -(-len(h) // up) + 1
    slope = (x[-1] - x[0]) / (n_in - 1) if n_in > 1 else np.zeros_like(x[0])
    k = np.arange(1, e + 1, dtype=float)[:, None]
    xe = np.concatenate([x[0] - k[::-1] * slope, x, x[-1] + k * slope])
    xu = np.zeros(((xe.shape[0] - 1) * up + 1, x.shape[1]))
    xu[::up] = xe
    # y_full[j] = sum_i h[i] xu[j down - i] (zero-based on the unextended signal) = z[j down + e up]
    idx = (np.arange(n_pre_remove, n_pre_remove + n_out) * down + e * up)
    out = np.empty((n_out, x.shape[1]))
    for c in range(x.shape[1]):
        z = np.convolve(xu[:, c], h)
        out[:, c] = z[idx]
    return out


def spline_derivatives(x: np.ndarray, times: np.ndarray, *, orders=(1, 2), smoothing: float | None = None) -> tuple:
    """Derivatives of each column from a quintic smoothing spline (or an interpolating one).

    Parameters
    ----------
    x : ndarray, shape (T, ...)
        No NaN allowed (fill or trim first).
    times : ndarray, shape (T,)
        s, strictly increasing.
    orders : tuple of int
        Derivative orders returned (default ``(1, 2)``: velocity and acceleration).
    smoothing : float, optional
        ``s`` of :func:`scipy.interpolate.make_splrep`-style smoothing as the sum of squared
        residuals per column; None (default) interpolates exactly.

    Returns
    -------
    tuple of ndarray
        One array of the shape of ``x`` per requested order (units of x per s^order).
    """
    import scipy.interpolate

    t = np.asarray(times, dtype=float)
    X, shape = _as2d(x)
    if not np.isfinite(X).all():
        raise ValueError("spline_derivatives: x contains NaN; fill gaps or trim first")
    if len(t) != X.shape[0] or len(t) < 2 or np.any(np.diff(t) <= 0):
        raise ValueError("spline_derivatives: times must be strictly increasing and match x")
    k = min(5, len(t) - 1)
    outs = [np.empty_like(X) for _ in orders]
    for j in range(X.shape[1]):
        if smoothing is None:
            spl = scipy.interpolate.make_interp_spline(t, X[:, j], k=k)
        else:
            tck = scipy.interpolate.splrep(t, X[:, j], k=k, s=smoothing)
            spl = scipy.interpolate.BSpline(*tck)
        for i, o in enumerate(orders):
            outs[i][:, j] = spl.derivative(o)(t) if o > 0 else spl(t)
    return tuple(o.reshape(shape) for o in outs)


def central_difference(x: np.ndarray, times: np.ndarray) -> np.ndarray:
    """First derivative by second-order finite differences (``numpy.gradient``, non-uniform times).

    Parameters
    ----------
    x : ndarray, shape (T, ...)
    times : ndarray, shape (T,)
        s.

    Returns
    -------
    ndarray, same shape as ``x``, units of x per s
    """
    return np.gradient(np.asarray(x, dtype=float), np.asarray(times, dtype=float), axis=0, edge_order=2)


def residual_analysis_cutoff(
    x: np.ndarray,
    rate_hz: float,
    *,
    f_min_hz: float = 1.0,
    f_max_hz: float | None = None,
    step_hz: float = 0.5,
    min_run_s: float = 1.0,
) -> tuple[float, dict]:
    """Low-pass cut-off chosen from the data by Winter's residual analysis.

    For each channel, the RMS residual ``R(fc)`` between the signal and its zero-lag Butterworth
    filtered version is computed over a grid of cut-offs. At high cut-offs ``R`` is dominated by
    noise and falls linearly; the line fitted there, extrapolated to 0 Hz, estimates the noise RMS.
    The cut-off is the lowest ``fc`` whose residual does not exceed that estimate (Winter,
    *Biomechanics and Motor Control of Human Movement*, 4th ed., §3.4.4.3). The trial's cut-off
    is the median over channels. Noise-free signals give the top of the grid.

    Parameters
    ----------
    x : ndarray, shape (T, ...)
        Uniformly sampled channels (e.g. markers ``(T, M, 3)``); NaN gaps allowed: gaps up to 0.1 s are
        bridged (:func:`fill_gaps`), then each channel's longest finite run is used when it lasts at
        least ``min_run_s``.
    rate_hz : float
        Sample rate, Hz.
    f_min_hz, f_max_hz, step_hz : float
        Grid of cut-offs, Hz (default 1 Hz to a quarter of the sample rate, step 0.5 Hz).
    min_run_s : float
        Shortest usable finite run, s.

    Returns
    -------
    cutoff_hz : float
    details : dict
        ``per_channel_hz`` (ndarray), ``noise_rms`` (ndarray, same unit as ``x``), ``grid_hz``,
        ``n_channels``.

    Raises
    ------
    ValueError
        When no channel has a finite run of ``min_run_s``.
    """
    X, _ = _as2d(x)
    f_max = 0.25 * rate_hz if f_max_hz is None else float(f_max_hz)
    grid = np.arange(f_min_hz, f_max + 1e-9, step_hz)
    if len(grid) < 4:
        raise ValueError(f"residual_analysis_cutoff: grid {f_min_hz}-{f_max} Hz too small")
    n_min = int(round(min_run_s * rate_hz))
    fit = grid >= grid[0] + 0.6 * (grid[-1] - grid[0])  # the noise-dominated end of the grid
    times = np.arange(X.shape[0]) / rate_hz
    # Each usable channel's longest finite run; channels sharing a run are filtered together (one
    # filter design per cut-off, one filtfilt call per run and cut-off).
    groups: dict = {}
    for j in range(X.shape[1]):
        col = X[:, j]
        if not np.isfinite(col).all():
            # Short gaps (≤ 0.1 s) are bridged first, as gap filling would before filtering.
            col = fill_gaps(col, times, max_gap_s=0.1)
        runs = _runs(np.isfinite(col))
        if not runs:
            continue
        a, b = max(runs, key=lambda r: r[1] - r[0])
        seg = col[a:b]
        if len(seg) < max(n_min, 30) or np.ptp(seg) == 0:
            continue
        groups.setdefault((int(a), int(b)), []).append((j, seg))
    if not groups:
        raise ValueError(f"residual_analysis_cutoff: no channel has {min_run_s} s of finite samples")
    cols, R = [], []
    blocks = [(np.array([j for j, _ in g]), np.column_stack([s for _, s in g])) for g in groups.values()]
    sos = [_lowpass_sos(rate_hz, fc, 4) for fc in grid]
    for idx, S in blocks:
        cols.append(idx)
        R.append(np.array([np.sqrt(np.mean((S - _sosfiltfilt(f, S)) ** 2, axis=0)) for f in sos]))  # (G, n)
    order = np.argsort(np.concatenate(cols))
    R = np.concatenate(R, axis=1)[:, order]  # (G, channels), channels in input order
    chosen, noise = [], []
    for Rj in R.T:
        slope, intercept = np.polyfit(grid[fit], Rj[fit], 1)
        a0 = max(float(intercept), 0.0)
        below = np.flatnonzero(Rj <= a0)
        chosen.append(float(grid[below[0]]) if len(below) else float(grid[-1]))
        noise.append(a0)
    per = np.array(chosen)
    return float(np.median(per)), {"per_channel_hz": per, "noise_rms": np.array(noise), "grid_hz": grid, "n_channels": len(per)}


def _xcorr_sum(a: np.ndarray, b: np.ndarray, n_lags: int) -> np.ndarray:
    """``sum_c sum_t a[t, c] b[t + k, c]`` for ``k = 0 … n_lags - 1`` (FFT, zero padding)."""
    n = a.shape[0] + n_lags
    nfft = 1 << int(np.ceil(np.log2(max(n, 2))))
    fa = np.fft.rfft(a, nfft, axis=0)
    fb = np.fft.rfft(b, nfft, axis=0)
    return np.fft.irfft(np.sum(np.conj(fa) * fb, axis=1), nfft)[:n_lags]


def stride_frequency(
    x: np.ndarray,
    rate_hz: float,
    *,
    f_min_hz: float = 0.4,
    f_max_hz: float = 2.5,
    min_overlap: float = 0.25,
    min_correlation: float = 0.5,
) -> tuple[float, dict]:
    """Stride (gait-cycle) frequency of a marker recording, from the periodicity of the marker velocities.

    The marker velocities (each coordinate low-passed at ``2 f_max_hz`` — a band fixed in Hz, so the
    result does not depend on the sample rate —, differentiated, mean removed, which removes a steady
    progression or a treadmill's belt speed) are correlated with themselves at every lag; the
    normalised correlation summed over channels (each sample pair counted where both are finite) is
    dominated by the feet and shanks, which move most and repeat once per stride (their lag of half a
    stride pairs a foot's swing with its stance).  The stride period is the lag of the highest local
    maximum between ``1 / f_max_hz`` and ``1 / f_min_hz`` (refined by a parabola through the peak and its
    neighbours).

    Parameters
    ----------
    x : ndarray, shape (T, ...)
        Uniformly sampled positions (e.g. markers ``(T, M, 3)``, any length unit); NaN allowed (gaps up
        to 0.1 s are bridged by :func:`fill_gaps`, longer ones are left out of the correlation).
    rate_hz : float
        Sample rate, Hz.
    f_min_hz, f_max_hz : float
        Range of stride frequencies searched, Hz (default 0.4-2.5 Hz: slow walking to sprinting).
    min_overlap : float
        Shortest overlap of the record with its shifted copy, as a fraction of the record (default
        0.25): the longest lag searched is ``(1 - min_overlap) T``.
    min_correlation : float
        The peak's normalised correlation below which the motion is not taken as periodic (default 0.5).

    Returns
    -------
    stride_hz : float
    details : dict
        ``period_s`` (the stride's), ``correlation`` (at the peak, in [-1, 1]), ``source`` (``"stride"``:
        the velocities' period; ``"step"``: twice the steps'), ``n_channels``, ``lags_s`` and
        ``correlation_by_lag`` (ndarray).

    Raises
    ------
    ValueError
        When the record is too short for one step in the range, or neither the strides nor the steps
        correlate at ``min_correlation`` (no periodic gait in the markers).
    """
    X, _ = _as2d(x)
    T = X.shape[0]
    times = np.arange(T) / rate_hz
    smooth_hz = min(2.0 * f_max_hz, 0.4 * rate_hz)
    if not np.isfinite(X).all():
        X = fill_gaps(X, times, max_gap_s=0.1)
    keep = [j for j in range(X.shape[1]) if np.isfinite(X[:, j]).sum() >= 4 and np.nanmax(X[:, j]) > np.nanmin(X[:, j])]
    if not keep:
        raise ValueError("stride_frequency: no channel has finite, moving samples")
    V = np.gradient(butter_filtfilt(X[:, keep], rate_hz, smooth_hz), 1.0 / rate_hz, axis=0)
    m = np.isfinite(V)
    V = np.where(m, V, 0.0)
    cnt = m.sum(axis=0)
    V = np.where(m, V - V.sum(axis=0) / np.maximum(cnt, 1), 0.0)
    M = m.astype(float)
    try:
        period, corr, c = _period(V, M, rate_hz, 1.0 / f_max_hz, 1.0 / f_min_hz, min_overlap, min_correlation, "stride")
        source = "stride"
    except ValueError as e_stride:
        # A record shorter than a stride and a quarter: the steps.  The markers' summed squared speed peaks
        # once per step (each foot's swing), whatever the foot; half a stride.
        present = M.sum(axis=1)
        ok = present >= 0.5 * V.shape[1]
        sp = np.where(ok, (V * V).sum(axis=1) / np.maximum(present, 1.0), 0.0)
        sp = np.where(ok, sp - sp[ok].mean(), 0.0) if ok.any() else sp
        try:
            step, corr, c = _period(sp[:, None], ok[:, None].astype(float), rate_hz, 0.5 / f_max_hz, 0.5 / f_min_hz, min_overlap,
                                    min_correlation, "step")
        except ValueError as e_step:
            raise ValueError(f"{e_stride}; {e_step}") from None
        period, source = 2.0 * step, "step"
    return 1.0 / period, {"period_s": period, "correlation": corr, "n_channels": len(keep), "source": source,
                          "lags_s": np.arange(len(c)) / rate_hz, "correlation_by_lag": c}


def _period(V: np.ndarray, M: np.ndarray, rate_hz: float, lag_min_s: float, lag_max_s: float, min_overlap: float,
            min_correlation: float, what: str) -> tuple[float, float, np.ndarray]:
    """Period (s) of channels ``V`` (zero where ``M`` is 0) by their normalised autocorrelation summed over channels.

    The shortest lag in ``[lag_min_s, lag_max_s]`` (and at most ``(1 - min_overlap)`` of the record) with a
    local maximum within 0.1 of the highest one, refined by a parabola; returns ``(period_s, correlation,
    correlation_by_lag)``.  Raises ValueError (naming ``what``) when the record is too short or the peak
    correlates below ``min_correlation``.
    """
    T = V.shape[0]
    lag_lo = int(np.floor(lag_min_s * rate_hz))
    lag_hi = min(int(np.ceil(lag_max_s * rate_hz)), int((1.0 - min_overlap) * T))
    if lag_hi <= lag_lo + 2:
        raise ValueError(f"stride_frequency: {T / rate_hz:.2f} s of markers is too short to see a {what} "
                         f"(one of {lag_min_s:.2f} s or more needs {lag_min_s / (1 - min_overlap):.2f} s)")
    n_lags = lag_hi + 2
    num = _xcorr_sum(V, V, n_lags)
    a = _xcorr_sum(V * V, M, n_lags)  # sum of v(t)^2 over pairs with both samples present
    b = _xcorr_sum(M, V * V, n_lags)  # sum of v(t + k)^2 over the same pairs
    with np.errstate(invalid="ignore", divide="ignore"):
        c = num / np.sqrt(a * b)
    c = np.where(np.isfinite(c), c, -1.0)
    peaks = [k for k in range(lag_lo, lag_hi + 1) if c[k] >= c[k - 1] and c[k] > c[k + 1]]
    if not peaks:
        raise ValueError(f"stride_frequency: no {what} period between {lag_min_s:.2f} and {lag_hi / rate_hz:.2f} s in the markers")
    # A steady gait correlates as well at two or three periods as at one: the shortest lag whose peak is
    # within ``0.1`` of the best one is the period.
    best = max(c[i] for i in peaks)
    k = next(i for i in peaks if c[i] >= best - 0.1)
    if c[k] < min_correlation:
        raise ValueError(f"stride_frequency: the markers do not repeat as {what}s (best correlation {c[k]:.2f} at "
                         f"{k / rate_hz:.2f} s, below {min_correlation:g}): no periodic gait")
    y0, y1, y2 = c[k - 1], c[k], c[k + 1]
    den = y0 - 2.0 * y1 + y2
    shift = 0.5 * (y0 - y2) / den if den < 0 else 0.0
    return (k + float(np.clip(shift, -0.5, 0.5))) / rate_hz, float(c[k]), c


#: Stride harmonics kept by :func:`stride_harmonic_cutoff`: the cut-off sits at the 8th harmonic of the stride
#: frequency, so the first seven harmonics (the band that holds a walking trajectory's power, Winter, Sidwall &
#: Hobson 1974; the origin of walking's 6 Hz) pass nearly unattenuated while the -3 dB point lies above them.
STRIDE_HARMONICS = 8


def stride_harmonic_cutoff(x: np.ndarray, rate_hz: float, *, harmonics: float = STRIDE_HARMONICS) -> tuple[float, dict]:
    """Kinematics low-pass cut-off from the motion itself: a multiple of the stride frequency.

    Gait is periodic, and its kinematics are carried by the first harmonics of the stride frequency; the
    published per-activity cut-offs (about 6 Hz for walking, 10-12 Hz for running) are that band for
    those activities' stride rates.  The cut-off is ``harmonics`` × the stride frequency found in the
    markers (:func:`stride_frequency`).  It depends on the motion only: the same trial resampled (or
    recorded at another rate) gets the same cut-off, and more marker noise does not move it — unlike
    Winter's residual analysis (:func:`residual_analysis_cutoff`), whose knee follows the noise floor
    per sample and so rises with the sample rate (23.5 Hz on a 250 Hz walk), which is optimal for the
    positions but not for the accelerations that inverse dynamics needs (Yu et al. 1999; Challis 1999).

    Parameters
    ----------
    x : ndarray, shape (T, ...)
        Uniformly sampled positions (markers ``(T, M, 3)``); NaN allowed.
    rate_hz : float
        Sample rate, Hz.
    harmonics : float
        Stride harmonics below the cut-off (default :data:`STRIDE_HARMONICS`).

    Returns
    -------
    cutoff_hz : float
        Rounded to 0.01 Hz, capped at a quarter of the sample rate.
    details : dict
        ``stride_hz``, ``stride_correlation``, ``stride_from`` (``"stride"`` or ``"step"``, see
        :func:`stride_frequency`), ``harmonics`` and ``capped_at_quarter_rate`` (the harmonics' frequency was above a
        quarter of the sample rate, which was used instead).

    Raises
    ------
    ValueError
        When the markers show no periodic gait (:func:`stride_frequency`).
    """
    f, d = stride_frequency(x, rate_hz)
    capped = harmonics * f > 0.25 * rate_hz
    return round(float(min(harmonics * f, 0.25 * rate_hz)), 2), {"stride_hz": float(f), "stride_correlation": d["correlation"],
                                                                  "stride_from": d["source"], "harmonics": harmonics,
                                                                  "capped_at_quarter_rate": bool(capped)}
