"""Export a Trial to OpenSim files (markers .trc, plates _grf.mot, ExternalLoads .xml) and summarise files."""

from __future__ import annotations

import math
import os
import re
import warnings
from pathlib import Path
from typing import Literal

import numpy as np

from gaitopt.errors import InputFileError
from gaitopt.frames import R_OW, apply_rotation
from gaitopt.io.opensim import ExternalForceSpec, Storage, read_storage, write_external_loads, write_storage, write_trc
from gaitopt.io.trial import Trial, source_name
from gaitopt.io._read import read_trial

__all__ = ["frame_rotation", "grf_table", "export_opensim", "summarize_file", "summarize_trial"]

Frame = Literal["lab", "world", "opensim"]


def frame_rotation(trial: Trial, frame: Frame) -> np.ndarray:
    """Rotation ``R_FW`` from world to the requested output frame.

    Parameters
    ----------
    trial : Trial
    frame : {"lab", "world", "opensim"}
        ``lab``: the file's own axes (``R_LW = R_WL.T`` from the provenance); ``world``: gaitopt's
        Z-up frame; ``opensim``: Y up, X forward (OpenSim ground).

    Returns
    -------
    ndarray, shape (3, 3)
    """
    if frame == "world":
        return np.eye(3)
    if frame == "opensim":
        return R_OW.copy()
    if frame == "lab":
        if trial.provenance is None:
            raise InputFileError("trial has no provenance: its lab frame is unknown")
        return np.asarray(trial.provenance.R_WL, dtype=float).T
    raise ValueError(f"frame must be 'lab', 'world' or 'opensim', got {frame!r}")


def grf_table(trial: Trial, frame: Frame = "opensim"):
    """Plate data as an OpenSim GRF table at the plates' native rate.

    Columns, for plate i = 1, 2, ...: ``ground_force_{i}_vx/vy/vz`` (N, force on the subject),
    ``ground_force_{i}_px/py/pz`` (m, centre of pressure), ``ground_torque_{i}_x/y/z`` (N·m, free
    moment at the CoP: the vertical free moment along the up axis), all in ``frame``. While a plate
    is below its threshold the force and torque are written as 0 and the point as the plate centre
    (OpenSim cannot apply a NaN point).

    Parameters
    ----------
    trial : Trial
    frame : {"lab", "world", "opensim"}

    Returns
    -------
    times : ndarray, shape (Ta,)
    labels : list of str
    data : ndarray, shape (Ta, 9 * n_plates)
    """
    plates = trial.forceplates
    if not plates:
        raise InputFileError("trial has no force plates: no GRF table to write")
    rates = {p.rate_hz for p in plates}
    lengths = {len(p.times) for p in plates}
    if len(rates) != 1 or len(lengths) != 1:
        raise InputFileError("plates have different rates or lengths; cannot write one GRF table")
    R = frame_rotation(trial, frame)
    up_F = R @ np.array([0.0, 0.0, 1.0])
    times = plates[0].times
    cols, labels = [], []
    for p in plates:
        i = p.index
        loaded = p.f_W[:, 2] > p.threshold_n
        f = np.where(loaded[:, None], p.f_W, 0.0)
        centre = p.corners_W.mean(axis=0)
        cop = np.where(loaded[:, None], np.nan_to_num(p.p_WCp), centre)
        tq = np.where(loaded, p.free_moment, 0.0)[:, None] * up_F[None, :]
        cols += [apply_rotation(R, f), apply_rotation(R, cop), tq]
        labels += [f"ground_force_{i}_v{c}" for c in "xyz"] + [f"ground_force_{i}_p{c}" for c in "xyz"]
        labels += [f"ground_torque_{i}_{c}" for c in "xyz"]
    return times.copy(), labels, np.column_stack(cols)


_SIDE = re.compile(r"^(?:(?P<a>l|r|left|right)[ _.:\-]?|.*[ _.:\-](?P<b>l|r|left|right)$)", re.I)
_FOOT = re.compile(r"hee|heel|toe|ank|mall|met|calc|foot|mtp|mt\d|fm\d|vmh|mh\d|cal", re.I)


def _side_of(name: str):
    if not _FOOT.search(name):
        return None
    m = _SIDE.match(name)
    if not m:
        if name[:1] in "lL" and name[1:2].isupper():
            return "l"
        if name[:1] in "rR" and name[1:2].isupper():
            return "r"
        return None
    s = (m.group("a") or m.group("b") or "").lower()
    return s[0] if s else None


def _assign_plates_by_events_and_markers(trial: Trial, *, margin_m: float = 0.02, ratio: float = 2.0,
                                         event_window_s: float = 0.05) -> dict:
    """Which foot loaded each plate (``"r"``, ``"l"`` or None), from the best evidence the trial has.

    Model-free (events and marker names/positions only), for ``gaitopt convert``'s ExternalLoads file;
    not to be confused with :func:`gaitopt.dynamics.assign_plates_to_feet`, which assigns each loaded
    interval to the nearer foot of a fitted model and returns per-foot ContactLoads.

    In order:

    1. **Events**: a foot-strike event within ``event_window_s`` of the start of a plate contact
       names the side (all such contacts of a plate must agree).
    2. **Foot markers named with a side** (heel, toe, ankle, malleolus, metatarsal, calcaneus...
       with an ``L``/``R`` prefix or suffix, ``Left``/``Right``): the side whose markers are nearer
       to the CoP over the loaded frames, by a factor ``ratio``.
    3. **Name-free**: in the world frame (Y to the left) the CoP lies to the left or right of the
       centroid of the markers above 0.5 m by more than ``margin_m`` (median over loaded frames).

    Parameters
    ----------
    trial : Trial
    margin_m : float
        Lateral offset needed by rule 3, m (default 0.02).
    ratio : float
        Distance ratio needed by rule 2 (default 2).
    event_window_s : float
        Rule 1 tolerance, s (default 0.05).

    Returns
    -------
    dict
        ``{plate index: "r" | "l" | None}`` (None: undecided, e.g. one plate under both feet).
    """
    sides = np.array([_side_of(n) for n in trial.marker_names], dtype=object)
    P = trial.p_WM
    strikes = [e for e in trial.events if e.kind == "foot_strike"]
    out = {}
    for p in trial.forceplates:
        loaded = np.isfinite(p.p_WCp_resampled).all(axis=1)
        side = None
        # 1. events
        votes = set()
        for t0, _ in p.contact_intervals():
            near = [e for e in strikes if abs(e.time_s - t0) <= event_window_s]
            if near:
                votes.add(min(near, key=lambda e: abs(e.time_s - t0)).side.lower())
        if len(votes) == 1:
            side = votes.pop()
        # 2. named foot markers
        if side is None and loaded.any() and (sides == "l").any() and (sides == "r").any():
            d = {}
            for s in ("l", "r"):
                m = P[loaded][:, sides == s, :2]
                dist = np.linalg.norm(m - p.p_WCp_resampled[loaded][:, None, :2], axis=2)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    near = np.nanmin(dist, axis=1)
                d[s] = float(np.nanmedian(near)) if np.isfinite(near).any() else math.inf
            if d["r"] * ratio < d["l"]:
                side = "r"
            elif d["l"] * ratio < d["r"]:
                side = "l"
        # 3. lateral position of the CoP
        if side is None and loaded.any() and P.shape[1]:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                Q = P[loaded]
                high = Q[..., 2] > 0.5
                yc = np.where(high.any(axis=1), np.nanmean(np.where(high, Q[..., 1], np.nan), axis=1),
                              np.nanmean(Q[..., 1], axis=1))
                off = float(np.nanmedian(p.p_WCp_resampled[loaded, 1] - yc))
            if off > margin_m:
                side = "l"
            elif off < -margin_m:
                side = "r"
        out[p.index] = side
    return out


def export_opensim(trial: Trial, out_dir: str | os.PathLike, stem: str, *, frame: Frame = "opensim") -> dict:
    """Write ``<stem>.trc`` (markers, mm), and with plates ``<stem>_grf.mot`` and ``<stem>_grf.xml``.

    Everything is computed before anything is written, and each file is written atomically.

    Parameters
    ----------
    trial : Trial
    out_dir : str or path-like
        Created if needed.
    stem : str
    frame : {"lab", "world", "opensim"}
        Axes of every written vector (default ``"opensim"``: Y up, X forward).

    Returns
    -------
    dict
        ``{"trc": Path, "grf": Path or None, "external_loads": Path or None, "assignment": {plate: side}}``.
    """
    out_dir = Path(out_dir)
    R = frame_rotation(trial, frame)
    p_FM = apply_rotation(R, trial.p_WM)
    grf = None
    specs = []
    assignment = {}
    if trial.forceplates:
        grf = grf_table(trial, frame)
        assignment = _assign_plates_by_events_and_markers(trial)
        for p in trial.forceplates:
            side = assignment.get(p.index)
            body = f"calcn_{side}" if side else f"UNASSIGNED_plate{p.index}"
            specs.append(ExternalForceSpec(
                name=f"plate{p.index}", applied_to_body=body, force_expressed_in_body="ground",
                point_expressed_in_body="ground", force_identifier=f"ground_force_{p.index}_v",
                point_identifier=f"ground_force_{p.index}_p", torque_identifier=f"ground_torque_{p.index}_",
            ))
    out_dir.mkdir(parents=True, exist_ok=True)
    first = int(round(trial.times[0] * trial.rate_hz)) + 1
    paths = {"trc": write_trc(out_dir / f"{stem}.trc", trial.times, trial.marker_names, p_FM, units="mm",
                              rate_hz=trial.rate_hz, first_frame=first),
             "grf": None, "external_loads": None, "assignment": assignment}
    if grf is not None:
        t, labels, data = grf
        paths["grf"] = write_storage(out_dir / f"{stem}_grf.mot", t, labels, data, in_degrees=False,
                                     name=f"{stem}_grf.mot", kind="mot")
        paths["external_loads"] = write_external_loads(out_dir / f"{stem}_grf.xml", specs,
                                                       data_file=f"{stem}_grf.mot", name=f"{stem}_loads")
    return paths


# --------------------------------------------------------------------------------------------
# Summaries (gaitopt inspect)
# --------------------------------------------------------------------------------------------


def summarize_trial(trial: Trial, *, threshold_n: float = 20.0) -> dict:
    """The ``gaitopt inspect`` summary of a trial (JSON-ready).

    Parameters
    ----------
    trial : Trial
    threshold_n : float
        Contact threshold of the plate intervals, N (default 20).

    Returns
    -------
    dict
        Keys ``n_frames``, ``marker_rate_hz``, ``marker_names``, ``missing_fraction``,
        ``vertical_axis`` (lab frame, e.g. ``"+z"``), ``forceplates``, ``events``, ``subject``
        (or None), plus ``source``, ``duration_s`` and ``time_range_s`` (first and last frame, s).
    """
    miss = np.isnan(trial.p_WM).any(axis=2).mean(axis=0) if trial.n_frames else np.zeros(len(trial.marker_names))
    plates = []
    for p in trial.forceplates:
        plates.append({
            "index": int(p.index), "type": int(p.plate_type), "rate_hz": float(p.rate_hz),
            "peak_vertical_force_n": round(float(np.nanmax(p.f_W[:, 2])), 3) if len(p.times) else None,
            "contacts": [[round(a, 6), round(b, 6)] for a, b in p.contact_intervals(threshold_n)],
        })
    s = trial.subject
    subject = None if (s.mass_kg is None and s.height_m is None) else {"mass_kg": s.mass_kg, "height_m": s.height_m}
    return {
        "source": source_name(trial, None),
        "n_frames": int(trial.n_frames),
        "marker_rate_hz": float(trial.rate_hz),
        "duration_s": float(trial.times[-1] - trial.times[0]) if trial.n_frames else 0.0,
        "time_range_s": [float(trial.times[0]), float(trial.times[-1])] if trial.n_frames else None,
        "marker_names": list(trial.marker_names),
        "missing_fraction": {n: round(float(m), 6) for n, m in zip(trial.marker_names, miss)},
        "vertical_axis": trial.provenance.lab_vertical_axis if trial.provenance else None,
        "forceplates": plates,
        "events": [{"time_s": round(e.time_s, 6), "side": e.side, "kind": e.kind} for e in trial.events],
        "subject": subject,
    }


def _row_rate(t: np.ndarray) -> float:
    """Mean row rate, Hz (robust to times rounded in the file)."""
    return float((len(t) - 1) / (t[-1] - t[0])) if len(t) > 1 and t[-1] > t[0] else 0.0


def _storage_plates(st: Storage, threshold_n: float) -> list:
    """Plates of an OpenSim GRF storage: columns ``<prefix>vx/vy/vz`` with ``<prefix>`` ending in 'v'."""
    out = []
    prefixes = [lb[:-1] for lb in st.labels if lb.endswith("vy") and lb[:-1] + "x" in st.labels]
    rate = _row_rate(st.times)
    for i, pre in enumerate(prefixes, start=1):
        fy = st.column(pre + "y")  # OpenSim ground: Y up
        loaded = np.nan_to_num(fy) > threshold_n
        ivs = []
        if loaded.any():
            d = np.diff(np.concatenate([[0], loaded.astype(int), [0]]))
            for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1):
                ivs.append([round(float(st.times[a]), 6), round(float(st.times[b]), 6)])
        out.append({"index": i, "type": 0, "rate_hz": rate, "columns_prefix": pre,
                    "peak_vertical_force_n": round(float(np.nanmax(fy)), 3), "contacts": ivs})
    return out


def summarize_file(path: str | os.PathLike, *, threshold_n: float = 20.0, **read_kw) -> dict:
    """Summary of a .c3d, .trc, .mot or .sto file for ``gaitopt inspect``.

    Parameters
    ----------
    path : str or path-like
    threshold_n : float
        Contact threshold for plate intervals, N.
    **read_kw
        Options of the trial reader (``vertical_axis=``...).

    Returns
    -------
    dict
        See :func:`summarize_trial`; for .mot/.sto, ``marker_names`` is empty, ``marker_rate_hz`` is
        the row rate, ``vertical_axis`` is ``"+y"`` (OpenSim convention), ``forceplates`` are the
        ``*_vx/vy/vz`` column groups, and ``columns``/``in_degrees`` are added.
    """
    p = Path(path)
    suf = p.suffix.lower()
    if suf in (".mot", ".sto"):
        st = read_storage(p)
        rate = _row_rate(st.times)
        plates = _storage_plates(st, threshold_n)
        return {
            "source": str(p), "n_frames": int(len(st.times)), "marker_rate_hz": rate,
            "duration_s": float(st.times[-1] - st.times[0]) if len(st.times) else 0.0,
            "time_range_s": [float(st.times[0]), float(st.times[-1])] if len(st.times) else None,
            # OpenSim's ground frame (y up) holds a GRF file's forces and points; a coordinate or ID table has no axes
            "marker_names": [], "missing_fraction": {}, "vertical_axis": "+y" if plates else None,
            "forceplates": plates, "events": [], "subject": None,
            "columns": list(st.labels), "in_degrees": st.in_degrees,
        }
    return summarize_trial(read_trial(p, **read_kw), threshold_n=threshold_n)
