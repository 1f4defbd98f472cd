"""Force-plate signals, shared by the plate readers (C3D, OpenSim GRF storage): the unloaded baseline.

The readers of :mod:`gaitopt.io.c3d` and :mod:`gaitopt.io.opensim` both call these; they live here so
neither reader imports the other.
"""

from __future__ import annotations

import numpy as np

from gaitopt.signal import moving_mean

__all__ = ["baseline_to_remove", "unloaded_baseline"]


def unloaded_baseline(v: np.ndarray, rate_hz: float, threshold_n: float):
    """Samples where the plate is unloaded, when the data show them; ``None`` otherwise.

    Rule (from the data only, no per-file tuning):

    1. In 50 ms windows the vertical force of an unloaded plate is flat (electrical noise) while a
       foot makes it vary: windows whose standard deviation is below ``3 × noise + 1 N`` are
       *quiet* (noise: 10th percentile of the window standard deviations).
    2. The unloaded level is the most common quiet level (mode of a histogram of the quiet
       samples, bins of ``threshold_n / 4``): a plate in a walking trial is unloaded most of the time.
       The unloaded samples are the quiet ones within ``threshold_n / 2`` of it.
    3. It is accepted (at least 50 ms of samples) when the plate is loaded elsewhere in the trial
       (its force rises more than ``5 × threshold_n`` above the level) or when the level is
       negative (a downward pull, impossible under a foot), and only if the level is below
       ``5 × threshold_n``: a plate that mostly reads one clearly positive level (someone
       standing on it) is never "corrected".

    Parameters
    ----------
    v : ndarray, shape (Ta,)
        Vertical force, reaction sign (positive when loaded), N.
    rate_hz : float
        Analog rate, Hz.
    threshold_n : float
        The CoP threshold, N.

    Returns
    -------
    ndarray of bool, shape (Ta,), or None
    """
    n = len(v)
    w = max(5, int(round(0.05 * rate_hz)))
    if n < 2 * w or not np.isfinite(v).all():
        return None
    mu = moving_mean(v, w)  # numpy: scipy.ndimage costs about a second to import
    var = moving_mean(v * v, w) - mu * mu
    sd = np.sqrt(np.maximum(var, 0.0))
    noise = float(np.percentile(sd, 10))
    quiet = sd < 3.0 * noise + 1.0
    if quiet.sum() < w:
        return None
    width = max(threshold_n / 4.0, 0.5)
    vq = v[quiet]
    edges = np.arange(vq.min() - width, vq.max() + 2 * width, width)
    hist, edges = np.histogram(vq, bins=edges)
    k = int(np.argmax(hist))
    level = float(np.median(vq[(vq >= edges[k]) & (vq <= edges[k + 1])]))
    unloaded = quiet & (np.abs(v - level) < threshold_n / 2.0)
    if unloaded.sum() < w:
        return None
    base = float(np.median(v[unloaded]))
    if base >= 5.0 * threshold_n:
        return None
    if float(np.max(v)) - base > 5.0 * threshold_n or base < 0.0:
        return unloaded
    return None


def baseline_to_remove(f: np.ndarray, up: np.ndarray, rate_hz: float, threshold_n: float):
    """The unloaded samples and the force offset to remove from a plate's force, or ``None`` when there is none.

    The offset is the median force over the unloaded samples (:func:`unloaded_baseline`); it is removed only when it
    stands out of the unloaded samples' noise (more than 3 sds of their vertical force, and at least 0.5 N): a plate
    zeroed by its lab (exact zeros while unloaded, as most processed OpenSim GRF files are) has none.

    Parameters
    ----------
    f : ndarray, shape (Ta, 3)
        Force, reaction sign (the vertical component positive when loaded), N.
    up : ndarray, shape (3,)
        The vertical unit vector in ``f``'s frame.
    rate_hz, threshold_n : float
        Sample rate (Hz) and the CoP threshold (N).

    Returns
    -------
    tuple (ndarray of bool, shape (Ta,); ndarray, shape (3,)) or None
    """
    unl = unloaded_baseline(f @ up, rate_hz, threshold_n)
    if unl is None:
        return None
    b = np.median(f[unl], axis=0)
    noise = float(np.std(f[unl] @ up)) + 1e-9
    if np.linalg.norm(b) <= max(3.0 * noise, 0.5):
        return None
    return unl, b
