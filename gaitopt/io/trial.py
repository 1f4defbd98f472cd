"""The trial data model: markers, force plates, events, subject and provenance.

All arrays are time-first and SI, expressed in the gaitopt world frame W (Z up, X the
walking direction, see :mod:`gaitopt.frames`) unless a field's name says otherwise.
Instances are frozen; shapes are checked in ``__post_init__``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from gaitopt.errors import MissingDataError
from gaitopt.signal import true_runs

__all__ = ["Trial", "ForcePlate", "Event", "Subject", "Provenance", "source_name"]


def source_name(trial, default: str | None = "trial") -> str | None:
    """The file a trial was read from (``trial.provenance.source``), for messages and summaries.

    Parameters
    ----------
    trial : Trial or any object with an optional ``provenance``
    default : str or None
        Returned when the trial records no source (default ``"trial"``).

    Returns
    -------
    str or None
    """
    prov = getattr(trial, "provenance", None)
    return (prov.source if prov is not None else None) or default


def _check(name: str, a: np.ndarray, shape: tuple) -> None:
    if a.ndim != len(shape):
        raise ValueError(f"{name}: expected {len(shape)} dimensions {shape}, got shape {a.shape}")
    for n, s in zip(a.shape, shape):
        if s is not None and n != s:
            raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")


@dataclass(frozen=True)
class Event:
    """A gait event.

    Attributes
    ----------
    time_s : float
        Time of the event, s, on the trial's time axis.
    side : {"L", "R"}
    kind : {"foot_strike", "foot_off"}
    """

    time_s: float
    side: Literal["L", "R"]
    kind: Literal["foot_strike", "foot_off"]

    def __post_init__(self):
        if self.side not in ("L", "R"):
            raise ValueError(f"Event.side must be 'L' or 'R', got {self.side!r}")
        if self.kind not in ("foot_strike", "foot_off"):
            raise ValueError(f"Event.kind must be 'foot_strike' or 'foot_off', got {self.kind!r}")


@dataclass(frozen=True)
class Subject:
    """Subject data carried by the file (None where unknown).

    Attributes
    ----------
    mass_kg : float or None
    height_m : float or None
    name : str or None
    """

    mass_kg: float | None = None
    height_m: float | None = None
    name: str | None = None


@dataclass(frozen=True)
class ForcePlate:
    """One force plate, at its native analog rate and resampled to the marker rate.

    Attributes
    ----------
    index : int
        1-based plate number, as in the file.
    plate_type : int
        C3D FORCE_PLATFORM:TYPE (1, 2, 3 or 4); 0 for plates read from OpenSim files.
    rate_hz : float
        Native (analog) sample rate, Hz.
    times : ndarray, shape (Ta,)
        Native sample times, s, on the trial's time axis.
    f_W : ndarray, shape (Ta, 3)
        Force applied by the plate on the body, N, world frame.
    p_WCp : ndarray, shape (Ta, 3)
        Centre of pressure, m, world frame; NaN while the vertical force is below the
        plate's threshold.
    free_moment : ndarray, shape (Ta,)
        Free moment about the world vertical (+z) at the CoP, N·m (scalar per sample).
    corners_W : ndarray, shape (4, 3)
        Plate corners, m, world frame (NaN when the file does not give them).
    f_W_resampled, p_WCp_resampled : ndarray, shape (T, 3)
        The same resampled to the marker times (anti-aliasing low-pass, then decimation or
        interpolation); NaN CoP where unloaded.
    free_moment_resampled : ndarray, shape (T,)
        ``free_moment`` resampled the same way, N·m.
    threshold_n : float
        Vertical force below which the CoP is undefined (NaN), N.
    baseline_W : ndarray, shape (6,) or None
        Unloaded offset removed from the plate's wrench, ``[force (N), moment about the plate
        centre (N·m)]`` in world frame, sign as in ``f_W``; None when nothing was removed.
    m_W : ndarray, shape (Ta, 3) or None
        Moment of the plate's wrench about the plate's surface centre (mean of the corners), N·m,
        world frame (with ``f_W`` it is the full wrench; CoP and free moment derive from it).
    """

    index: int
    plate_type: int
    rate_hz: float
    times: np.ndarray
    f_W: np.ndarray
    p_WCp: np.ndarray
    free_moment: np.ndarray
    corners_W: np.ndarray
    f_W_resampled: np.ndarray
    p_WCp_resampled: np.ndarray
    free_moment_resampled: np.ndarray
    threshold_n: float = 20.0
    baseline_W: np.ndarray | None = None
    m_W: np.ndarray | None = None

    def __post_init__(self):
        Ta = len(self.times)
        if self.m_W is not None:
            _check("ForcePlate.m_W", self.m_W, (Ta, 3))
        _check("ForcePlate.times", self.times, (Ta,))
        _check("ForcePlate.f_W", self.f_W, (Ta, 3))
        _check("ForcePlate.p_WCp", self.p_WCp, (Ta, 3))
        _check("ForcePlate.free_moment", self.free_moment, (Ta,))
        _check("ForcePlate.corners_W", self.corners_W, (4, 3))
        T = len(self.f_W_resampled)
        _check("ForcePlate.f_W_resampled", self.f_W_resampled, (T, 3))
        _check("ForcePlate.p_WCp_resampled", self.p_WCp_resampled, (T, 3))
        _check("ForcePlate.free_moment_resampled", self.free_moment_resampled, (T,))

    def native_between(self, t0: float, t1: float) -> "ForcePlate":
        """The plate with its native samples cut to ``t0``-``t1`` (s, inclusive; the resampled rows are kept).

        Parameters
        ----------
        t0, t1 : float
            Start and end, s (e.g. the first and last marker frames' times).

        Returns
        -------
        ForcePlate
        """
        eps = 1e-9 * max(1.0, abs(t0), abs(t1))
        keep = (self.times >= t0 - eps) & (self.times <= t1 + eps)
        return replace(self, times=self.times[keep], f_W=self.f_W[keep], p_WCp=self.p_WCp[keep], free_moment=self.free_moment[keep],
                       m_W=None if self.m_W is None else self.m_W[keep])

    def contact_intervals(self, threshold_n: float | None = None) -> list[tuple[float, float]]:
        """Intervals ``[(t0, t1), ...]`` (s, native rate) where the vertical force exceeds the threshold.

        Parameters
        ----------
        threshold_n : float, optional
            Defaults to ``self.threshold_n`` (N).

        Returns
        -------
        list of (float, float)
        """
        thr = self.threshold_n if threshold_n is None else threshold_n
        loaded = np.nan_to_num(self.f_W[:, 2], nan=0.0) > thr
        return [(float(self.times[a]), float(self.times[b - 1])) for a, b in true_runs(loaded)]


@dataclass(frozen=True)
class Provenance:
    """Where a trial came from and what was done to it on reading.

    Attributes
    ----------
    source : str
        Path of the file read.
    units : dict
        Units found in the file, e.g. ``{"points": "mm", "force": "N", "moment": "Nmm"}``.
    lab_vertical_axis : str
        Lab axis found (or given) to point up, e.g. ``"+z"``.
    R_WL : ndarray, shape (3, 3)
        Rotation applied to every lab-frame vector: ``v_W = R_WL @ v_L``.
    notes : tuple of str
        Anything else done (baselines removed, labels renamed, ...).
    """

    source: str
    units: dict
    lab_vertical_axis: str
    R_WL: np.ndarray
    notes: tuple = ()


@dataclass(frozen=True)
class Trial:
    """A motion-capture trial in the gaitopt world frame, SI units.

    Attributes
    ----------
    times : ndarray, shape (T,)
        Marker sample times, s (first frame's time may be non-zero).
    marker_names : tuple of str, length M
        Unique marker labels.
    p_WM : ndarray, shape (T, M, 3)
        Marker positions, m, world frame; NaN where missing.
    rate_hz : float
        Marker sample rate, Hz.
    forceplates : tuple of ForcePlate
    events : tuple of Event
    subject : Subject
    provenance : Provenance
    model_outputs : dict
        Non-marker "points" a capture program stored in the file (e.g. Plug-in Gait angles, moments,
        powers), ``{kind: {label: ndarray (T, 3)}}`` with kind ``"angles"``, ``"forces"``,
        ``"moments"``, ``"powers"``, ``"scalars"`` or ``"reactions"``; **as stored**: lab frame and
        the file's units (degrees, N·mm/kg...), for reference only.
    """

    times: np.ndarray
    marker_names: tuple
    p_WM: np.ndarray
    rate_hz: float
    forceplates: tuple = ()
    events: tuple = ()
    subject: Subject = field(default_factory=Subject)
    provenance: Provenance | None = None
    model_outputs: dict = field(default_factory=dict)

    def __post_init__(self):
        T = len(self.times)
        M = len(self.marker_names)
        _check("Trial.times", self.times, (T,))
        _check("Trial.p_WM", self.p_WM, (T, M, 3))
        if len(set(self.marker_names)) != M:
            raise ValueError("Trial.marker_names must be unique")

    @property
    def n_frames(self) -> int:
        """Number of marker frames T."""
        return len(self.times)

    def require_markers(self, names, *, min_fraction: float = 0.0) -> list[int]:
        """Indices of the markers a stage needs; a clear error when some are absent or never seen.

        Parameters
        ----------
        names : sequence of str
        min_fraction : float
            Minimum fraction of frames in which each marker must be present (default 0: at
            least one frame).

        Returns
        -------
        list of int
            Column of each name in ``marker_names`` / ``p_WM``.

        Raises
        ------
        gaitopt.errors.MissingDataError
            Naming the markers not in the trial, and those missing in every frame (or in more
            than ``1 - min_fraction`` of them).
        """
        src = source_name(self)
        absent = [n for n in names if n not in self.marker_names]
        if absent:
            raise MissingDataError(
                f"{src}: markers {', '.join(absent)} are not in the trial (it has {', '.join(self.marker_names) or 'none'}); "
                "check the marker set or rename the labels"
            )
        idx = [self.marker_names.index(n) for n in names]
        seen = np.isfinite(self.p_WM[:, idx, :]).all(axis=2).mean(axis=0) if self.n_frames else np.zeros(len(idx))
        too_few = (lambda f: f == 0.0) if min_fraction <= 0 else (lambda f: f < min_fraction)
        bad = [f"{n} ({100 * f:.0f} % of frames)" for n, f in zip(names, seen) if too_few(f)]
        if bad:
            raise MissingDataError(
                f"{src}: markers missing in (almost) every frame: {', '.join(bad)}; gap-fill or relabel them in the "
                "capture software, or drop them from the marker set"
            )
        return idx

    def marker(self, name: str) -> np.ndarray:
        """Positions of one marker, shape (T, 3), m, world frame.

        Raises
        ------
        gaitopt.errors.MissingDataError
            If the trial has no marker of that name.
        """
        try:
            i = self.marker_names.index(name)
        except ValueError:
            src = source_name(self)
            raise MissingDataError(f"{src}: no marker named {name!r}; markers are {', '.join(self.marker_names)}") from None
        return self.p_WM[:, i, :]

    def window(self, t0: float, t1: float) -> "Trial":
        """The part of the trial from ``t0`` to ``t1`` (s, inclusive, on the trial's own time axis).

        Marker frames, the plates' native samples and their resampled rows, events and the stored model
        outputs are cut to the same interval; nothing is resampled.  The provenance notes the cut.

        Parameters
        ----------
        t0, t1 : float
            Start and end, s, ``t0 < t1``.

        Returns
        -------
        Trial

        Raises
        ------
        gaitopt.errors.MissingDataError
            When fewer than two marker frames fall inside the interval.
        """
        if not t0 < t1:
            raise ValueError(f"window: t0 must be before t1, got {t0!r}, {t1!r}")
        times = np.asarray(self.times, float)
        eps = 1e-9 * max(1.0, abs(t0), abs(t1))
        sel = (times >= t0 - eps) & (times <= t1 + eps)
        if sel.sum() < 2:
            raise MissingDataError(f"{source_name(self)}: {int(sel.sum())} frame(s) from {t0:g} to {t1:g} s (the trial spans "
                                   f"{times[0]:.3f}-{times[-1]:.3f} s at {self.rate_hz:g} Hz); give a range with at least two frames")
        a, b = times[sel][0], times[sel][-1]
        plates = [replace(fp.native_between(a, b), f_W_resampled=fp.f_W_resampled[sel], p_WCp_resampled=fp.p_WCp_resampled[sel],
                          free_moment_resampled=fp.free_moment_resampled[sel]) for fp in self.forceplates]
        outputs = {kind: {k: np.asarray(v)[sel] for k, v in d.items()} for kind, d in self.model_outputs.items()}
        prov = self.provenance
        if prov is not None:
            prov = replace(prov, notes=tuple(prov.notes) + (f"cut to {a:.6g}-{b:.6g} s ({int(sel.sum())} of {len(times)} frames)",))
        return replace(self, times=times[sel], p_WM=self.p_WM[sel], forceplates=tuple(plates),
                       events=tuple(e for e in self.events if a - eps <= e.time_s <= b + eps), model_outputs=outputs, provenance=prov)
