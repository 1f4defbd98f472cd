"""gaitopt.signal: filter response, gap filling, anti-aliased resampling, derivatives (exact answers)."""

from __future__ import annotations

import numpy as np
import pytest

from gaitopt.signal import butter_filtfilt, central_difference, fill_gaps, nan_runs, resample, spline_derivatives

FS = 1000.0
T = np.arange(4000) / FS


def _amp(y):
    mid = y[1000:3000]
    return 0.5 * (mid.max() - mid.min())


@pytest.mark.parametrize("fc", [6.0, 15.0])
def test_butter_filtfilt_response(fc):
    at_fc = butter_filtfilt(np.sin(2 * np.pi * fc * T), FS, fc)
    assert _amp(at_fc) == pytest.approx(1 / np.sqrt(2), abs=0.005)  # -3 dB of the combined filter at fc
    low = butter_filtfilt(np.sin(2 * np.pi * fc / 4 * T), FS, fc)
    assert _amp(low) == pytest.approx(1.0, abs=0.005)
    high = butter_filtfilt(np.sin(2 * np.pi * fc * 4 * T), FS, fc)
    assert _amp(high) < 1e-3
    # zero lag: the filtered slow sine is in phase with the input
    x = np.sin(2 * np.pi * 2 * T)
    y = butter_filtfilt(x, FS, fc)
    np.testing.assert_allclose(y[500:3500], x[500:3500], atol=2e-3)


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5, 8])
def test_butterworth_design_and_forward_backward_pass_equal_scipys(order):
    # gaitopt designs the Butterworth and runs the forward-backward pass without scipy.signal (half a second of import
    # in every process); scipy is the reference: the same sections for even orders, the same output to rounding
    import scipy.signal

    from gaitopt.signal import _butter_lowpass_sos, _sosfiltfilt

    rng = np.random.default_rng(order)
    for wn in (0.004, 0.05, 0.3, 0.9):
        ref = scipy.signal.butter(order, wn, output="sos")
        sos = _butter_lowpass_sos(order, wn)
        if order % 2 == 0:
            np.testing.assert_allclose(sos, ref, rtol=1e-9, atol=1e-15)
        for n in (3 * (2 * len(ref) + 1) + 1, 700):
            x = np.cumsum(rng.normal(size=(n, 5)), axis=0) + 50.0  # a random walk with an offset: steady-state start
            want = scipy.signal.sosfiltfilt(ref, x, axis=0)
            np.testing.assert_allclose(_sosfiltfilt(sos, x), want, rtol=0, atol=1e-10 * np.abs(want).max())


def test_lowpass_does_not_import_scipy_signal():
    # the point of the numpy filter: a trial's cut-off choice and filtering do not pay scipy.signal's import
    import subprocess
    import sys

    code = ("import sys, numpy as np; from gaitopt.signal import butter_filtfilt, stride_frequency; "
            "t = np.arange(600) / 100.0; x = np.sin(2 * np.pi * 1.0 * t)[:, None] * [1.0, 2.0]; x[200:203, 0] = np.nan; "
            "butter_filtfilt(x, 100.0, 6.0); stride_frequency(x, 100.0); "
            "print(sorted(m for m in ('scipy.signal', 'scipy.stats') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_butter_filtfilt_shapes_and_nan_runs():
    x = np.stack([np.sin(2 * np.pi * 3 * T), np.cos(2 * np.pi * 3 * T)], axis=1)[:, None, :]  # (T, 1, 2)
    x[1500:1510, 0, 0] = np.nan
    y = butter_filtfilt(x, FS, 10.0)
    assert y.shape == x.shape
    assert np.isnan(y[1500:1510, 0, 0]).all() and np.isfinite(y[:1500]).all()
    assert nan_runs(y[:, 0, 0]) == [(1500, 1510)]
    with pytest.raises(ValueError):
        butter_filtfilt(x, FS, 600.0)


def test_fill_gaps_short_only():
    t = np.arange(200) / 100.0
    x = np.sin(2 * np.pi * 0.7 * t)
    y = x.copy()
    y[50:55] = np.nan  # 0.05 s gap: filled
    y[100:130] = np.nan  # 0.3 s gap: kept
    y[:3] = np.nan  # leading gap: kept
    f = fill_gaps(y, t, max_gap_s=0.1)
    np.testing.assert_allclose(f[50:55], x[50:55], atol=1e-4)
    assert np.isnan(f[100:130]).all() and np.isnan(f[:3]).all()
    np.testing.assert_array_equal(f[60:90], x[60:90])


def test_resample_antialiases_integer_and_fractional_ratios():
    fs = 2000.0
    t = np.arange(8000) / fs
    slow = np.sin(2 * np.pi * 5 * t)
    x = slow + 0.5 * np.sin(2 * np.pi * 300 * t)  # 300 Hz would alias to 50 Hz at 250 Hz
    t_out = np.arange(1000) / 250.0
    y = resample(x, fs, t_out)
    truth = np.sin(2 * np.pi * 5 * t_out)
    assert np.abs(y - truth)[20:-20].max() < 5e-3
    naive = x[::8]
    assert np.abs(naive - truth).max() > 0.3  # what plain decimation would give
    t2 = np.arange(700) / 173.0
    y2 = resample(x, fs, t2)
    ok = np.isfinite(y2)
    assert np.abs(y2 - np.sin(2 * np.pi * 5 * t2))[ok][20:-20].max() < 1e-2
    # time offset of the input is honoured
    y3 = resample(slow, fs, t_out + 1.0, t0=1.0)
    assert np.abs(y3 - truth)[20:-20].max() < 1e-3


def test_spline_and_central_derivatives():
    t = np.linspace(0, 2, 401)
    x = np.stack([np.sin(3 * t), t ** 2], axis=1)
    v, a = spline_derivatives(x, t)
    np.testing.assert_allclose(v[5:-5, 0], 3 * np.cos(3 * t[5:-5]), atol=1e-6)
    np.testing.assert_allclose(a[5:-5, 0], -9 * np.sin(3 * t[5:-5]), atol=1e-4)
    np.testing.assert_allclose(a[:, 1], 2.0, atol=1e-6)
    np.testing.assert_allclose(central_difference(x[:, 1], t), 2 * t, atol=1e-12)
    with pytest.raises(ValueError, match="NaN"):
        spline_derivatives(np.full(5, np.nan), np.arange(5.0))


def test_public_io_and_signal_names_are_documented():
    import inspect

    import gaitopt.io
    import gaitopt.signal

    for mod in (gaitopt.io, gaitopt.signal):
        for name in mod.__all__:
            obj = getattr(mod, name)
            doc = inspect.getdoc(obj) or ""
            assert doc, f"{mod.__name__}.{name} has no docstring"
            if inspect.isfunction(obj):
                params = [p for p in inspect.signature(obj).parameters if p not in ("self",)]
                if params:
                    assert "Parameters" in doc, f"{mod.__name__}.{name}: docstring lacks a Parameters section"
                assert "Returns" in doc or "Raises" in doc, f"{mod.__name__}.{name}: docstring lacks Returns"


def test_residual_analysis_estimates_white_noise_and_lowers_cutoff():
    from gaitopt.signal import residual_analysis_cutoff

    rate = 100.0
    t = np.arange(400) / rate
    clean = np.column_stack([np.sin(2 * np.pi * f * t) for f in (0.9, 1.8, 2.7)])
    rng = np.random.default_rng(0)
    fc0, d0 = residual_analysis_cutoff(clean, rate)
    fc1, d1 = residual_analysis_cutoff(clean + rng.normal(0, 0.01, clean.shape), rate)
    assert np.median(d1["noise_rms"]) == pytest.approx(0.01, rel=0.15)
    assert np.median(d0["noise_rms"]) < 1e-3
    assert 2.7 < fc1 < fc0
    with pytest.raises(ValueError):
        residual_analysis_cutoff(np.full((50, 2), np.nan), rate)


def test_numpy_resampler_and_moving_mean_equal_scipy():
    """The numpy versions that keep scipy.signal/scipy.ndimage off the file-reading path compute what scipy does."""
    import scipy.signal
    from scipy.ndimage import uniform_filter1d

    from gaitopt.signal import _resample_poly_line, moving_mean

    rng = np.random.default_rng(3)
    for n, up, down in [(3000, 1, 10), (1000, 1, 8), (500, 2, 3), (700, 3, 2), (101, 1, 5), (40, 1, 3)]:
        x = rng.normal(size=(n, 4)).cumsum(axis=0) + np.linspace(0.0, 50.0, n)[:, None]
        ref = scipy.signal.resample_poly(x, up, down, axis=0, padtype="line")
        got = _resample_poly_line(x, up, down)
        assert got.shape == ref.shape
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    for n, w in [(100, 5), (100, 6), (3000, 50), (7, 9)]:
        v = rng.normal(size=n) * 100 + 500
        np.testing.assert_allclose(moving_mean(v, w), uniform_filter1d(v, w, mode="nearest"), rtol=0, atol=1e-9)
