"""OpenSim files: storage (.mot/.sto), markers (.trc), ExternalLoads and IK/ID setup .xml.

Units: OpenSim storage files are SI (s, m, N, N·m) except rotational coordinates, which are in
degrees when the header says ``inDegrees=yes``; :func:`read_storage` returns the numbers as stored
and records ``in_degrees`` (it cannot know which columns are angles). TRC files carry their own
length unit (``Units`` field, usually mm); :func:`read_trc` converts to metres.

Frames: OpenSim ground O is Y up, X forward (see :mod:`gaitopt.frames`). :func:`read_trc` and
:func:`read_grf_mot` return world-frame (Z up) arrays, rotating with ``R_WO`` unless told otherwise.
"""

from __future__ import annotations

import math
import os
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from gaitopt.errors import InputFileError, UnsupportedFileError
from gaitopt.frames import R_WO, apply_rotation, rotation_to_world
from gaitopt.io.files import atomic_write_text, check_readable
from gaitopt.io._plates import baseline_to_remove
from gaitopt.io._markers import anatomical_vertical, cloud_extent_per_axis, detect_lab_axes, merge_duplicate_labels, repair_labels, warn_all_missing
from gaitopt.io.trial import ForcePlate, Provenance, Trial
from gaitopt.signal import on_time_grid
from gaitopt.signal import resample, true_runs, within_sample_span

__all__ = [
    "Storage",
    "read_storage",
    "check_increasing_times",
    "write_storage",
    "read_trc",
    "write_trc",
    "ExternalForceSpec",
    "read_external_loads",
    "write_external_loads",
    "IKMarkerTask",
    "IKCoordinateTask",
    "IKSetup",
    "IDSetup",
    "read_ik_setup",
    "read_id_setup",
    "MeasuredLoad",
    "external_force_columns",
    "read_grf_mot",
    "plates_from_storage",
    "storage_force_groups",
    "trial_with_storage_plates",
]

_NAN_SPELLINGS = {"nan", "-nan", "+nan", "nan(ind)", "-nan(ind)", "1.#qnan", "-1.#qnan", "1.#ind", "-1.#ind", "na", ""}
_LENGTH_TO_M = {"mm": 1e-3, "m": 1.0, "cm": 1e-2, "dm": 0.1, "millimeters": 1e-3, "meters": 1.0, "metres": 1.0}


def _to_float(tok: str, path: Path, lineno: int) -> float:
    try:
        return float(tok)
    except ValueError:
        if tok.strip().lower() in _NAN_SPELLINGS:
            return math.nan
        raise InputFileError(f"{path}: line {lineno}: {tok!r} is not a number; fix or remove that row") from None


def _to_floats(toks, path: Path, lineno: int) -> list:
    """:func:`_to_float` of every token: one ``map(float)`` for a row of plain numbers (most rows), token by
    token (NaN spellings, errors) otherwise."""
    try:
        return list(map(float, toks))
    except ValueError:
        return [_to_float(t.strip(), path, lineno) for t in toks]


def _split(line: str) -> list[str]:
    """Split a data line on tabs when it has any, else on runs of white space; drop trailing empties."""
    line = line.rstrip("\r\n")
    if "\t" in line:
        toks = [t.strip() for t in line.split("\t")]
        while toks and toks[-1] == "":
            toks.pop()
        # Leading padding before the first value (fixed-width files with tabs)
        return toks
    return line.split()


def _read_text(path: Path, what: str) -> str:
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise InputFileError(f"{path}: cannot read {what}: {e.strerror}") from None
    if b"\x00" in raw[:4096]:
        raise InputFileError(f"{path}: looks binary, not a text {what}; check the file type")
    return raw.decode("utf-8", errors="replace")


# --------------------------------------------------------------------------------------------
# Storage (.mot / .sto)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Storage:
    """A table read from an OpenSim storage file (.mot or .sto).

    Attributes
    ----------
    times : ndarray, shape (T,)
        The ``time`` column, s.
    labels : tuple of str, length n
        Column labels, the time column excluded.
    data : ndarray, shape (T, n)
        Values as stored (SI; rotational coordinates in degrees when ``in_degrees``).
    in_degrees : bool
        The header's ``inDegrees`` flag (False when absent).
    header : dict
        Every ``key=value`` (or OpenSim 3 ``key value``) header line, values as strings.
    name : str
        The first header line (OpenSim's storage name), or the file stem.
    """

    times: np.ndarray
    labels: tuple
    data: np.ndarray
    in_degrees: bool = False
    header: dict = field(default_factory=dict)
    name: str = ""

    def __post_init__(self):
        T = len(self.times)
        if self.times.ndim != 1 or self.data.shape != (T, len(self.labels)):
            raise ValueError(f"Storage: data shape {self.data.shape} does not match ({T}, {len(self.labels)})")

    def column(self, label: str) -> np.ndarray:
        """Values of one column, shape (T,).

        Raises
        ------
        gaitopt.errors.InputFileError
            When no column has that label.
        """
        try:
            return self.data[:, self.labels.index(label)]
        except ValueError:
            raise InputFileError(
                f"storage {self.name!r}: no column {label!r}; columns are {', '.join(self.labels)}"
            ) from None

    def has(self, label: str) -> bool:
        """Whether a column with that label exists."""
        return label in self.labels


def read_storage(path: str | os.PathLike) -> Storage:
    """Read an OpenSim .mot/.sto file (OpenSim 3 and 4 headers, tab or space separated).

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    Storage
        ``times`` (T,) s, ``labels`` (n,), ``data`` (T, n) as stored, ``in_degrees``.

    Raises
    ------
    gaitopt.errors.InputFileError
        Missing/empty file, no ``endheader`` line, no time column, ragged or non-numeric rows, a time
        column that does not increase (:func:`check_increasing_times`).
    """
    path = check_readable(path, what="storage file")
    lines = _read_text(path, "storage file").splitlines()
    end = None
    for i, line in enumerate(lines):
        if line.strip().lower() == "endheader":
            end = i
            break
    if end is None:
        raise InputFileError(f"{path}: no 'endheader' line; not an OpenSim .mot/.sto file")
    header: dict = {}
    name = ""
    for i, line in enumerate(lines[:end]):
        s = line.strip()
        if not s:
            continue
        if "=" in s:
            k, v = s.split("=", 1)
            header[k.strip()] = v.strip()
        elif i == 0:
            parts = s.split(None, 1)
            if len(parts) == 2 and parts[0].lower() == "name":
                name = parts[1].strip()
            else:
                name = s
        else:
            parts = s.split(None, 1)
            if len(parts) == 2 and parts[0].lower() in ("datacolumns", "datarows", "range", "name"):
                header[parts[0]] = parts[1].strip()
    j = end + 1
    while j < len(lines) and not lines[j].strip():
        j += 1
    if j >= len(lines):
        raise InputFileError(f"{path}: no column labels after 'endheader'")
    labels = [t for t in _split(lines[j]) if t]  # labels are never blank: repeated tabs are one separator
    if not labels or labels[0].lower() != "time":
        raise InputFileError(f"{path}: first column must be 'time', found {labels[:1]}; not an OpenSim storage table")
    rows = []
    for k in range(j + 1, len(lines)):
        if not lines[k].strip():
            continue
        toks = lines[k].rstrip("\r\n").split("\t")
        if len(toks) == 1 or not toks[-1].strip():
            toks = _split(lines[k])  # space separated, or trailing empty fields; float() strips the others' white space
        if len(toks) != len(labels) and len(lines[k].split()) == len(labels):
            toks = lines[k].split()  # values separated by repeated tabs or spaces
        if len(toks) != len(labels):
            raise InputFileError(
                f"{path}: line {k + 1} has {len(toks)} values but there are {len(labels)} columns; fix the file"
            )
        rows.append(_to_floats(toks, path, k + 1))
    arr = np.array(rows, dtype=float).reshape(len(rows), len(labels))
    times = arr[:, 0].copy()
    if np.isnan(times).any():
        raise InputFileError(f"{path}: the time column has non-numeric entries")
    check_increasing_times(path, times, column="time column")
    for key, n in (("nRows", len(rows)), ("nColumns", len(labels)), ("datarows", len(rows)), ("datacolumns", len(labels))):
        if key in header:
            try:
                declared = int(float(header[key]))
            except ValueError:
                continue
            if declared != n:
                warnings.warn(f"{path}: header says {key}={declared} but the file has {n}; using the data", stacklevel=2)
    in_deg = header.get("inDegrees", "no").strip().lower() in ("yes", "true", "1")
    return Storage(
        times=times,
        labels=tuple(labels[1:]),
        data=arr[:, 1:].copy(),
        in_degrees=in_deg,
        header=header,
        name=name or path.stem,
    )


def write_storage(
    path: str | os.PathLike,
    times: np.ndarray,
    labels,
    data: np.ndarray,
    *,
    in_degrees: bool,
    name: str | None = None,
    kind: Literal["mot", "sto"] = "mot",
) -> Path:
    """Write an OpenSim storage file atomically (readable by OpenSim 3 and 4).

    Values are written with the shortest repr that round-trips exactly.

    Parameters
    ----------
    path : str or path-like
    times : ndarray, shape (T,)
        s.
    labels : sequence of str, length n
        Column labels (without ``time``).
    data : ndarray, shape (T, n)
    in_degrees : bool
        Written as ``inDegrees=yes/no``.
    name : str, optional
        First header line; defaults to the file stem.
    kind : {"mot", "sto"}
        ``"sto"`` adds ``DataType=double`` as OpenSim 4 .sto files do; both keep ``version=1``.

    Returns
    -------
    pathlib.Path
    """
    times = np.asarray(times, dtype=float).reshape(-1)
    data = np.asarray(data, dtype=float)
    labels = [str(s) for s in labels]
    if data.ndim != 2 or data.shape != (len(times), len(labels)):
        raise ValueError(f"write_storage: data shape {data.shape} must be ({len(times)}, {len(labels)})")
    if kind not in ("mot", "sto"):
        raise ValueError(f"write_storage: kind must be 'mot' or 'sto', got {kind!r}")
    if any(("\t" in s or not s) for s in labels):
        raise ValueError("write_storage: labels must be non-empty and contain no tabs")
    path = Path(path)
    head = [name or path.stem, "version=1", f"nRows={len(times)}", f"nColumns={len(labels) + 1}",
            f"inDegrees={'yes' if in_degrees else 'no'}"]
    if kind == "sto":
        head.append("DataType=double")
    head.append("endheader")
    out = ["\n".join(head), "\t".join(["time"] + labels)]
    full = np.column_stack([times, data]) if len(times) else np.zeros((0, len(labels) + 1))
    for row in full.tolist():  # Python floats, whose repr is the shortest text that round-trips
        out.append("\t".join(map(repr, row)))
    return atomic_write_text(path, "\n".join(out) + "\n")


# --------------------------------------------------------------------------------------------
# TRC
# --------------------------------------------------------------------------------------------


def read_trc(
    path: str | os.PathLike,
    *,
    vertical_axis: str | None = None,
    forward_axis: str | None = None,
    fix_swaps: bool = True,
    drop_misplaced: bool = True,
) -> Trial:
    """Read an OpenSim/Motion Analysis .trc marker file into a world-frame Trial.

    Parameters
    ----------
    path : str or path-like
    vertical_axis, forward_axis : str, optional
        Lab axes pointing up and along the walking direction. Default: the OpenSim convention
        ``"+y"``/``"+x"`` (then ``R_WL`` equals :data:`gaitopt.frames.R_WO`), unless the markers
        clearly contradict it: then both axes are detected as for C3D files
        (:func:`gaitopt.io.detect_lab_axes`) and a warning says so.  What decides: when the labels name
        foot markers and pelvis/trunk/head markers (:func:`gaitopt.io._markers.anatomical_vertical`), the
        direction in which the upper markers stand above the feet (gravity's ordering of the body); Y up is
        kept when that is +y, whatever the marker cloud's extent (a long walk or stray, unlabeled markers
        metres away stretch the cloud along a horizontal axis).  Only without such labels, the cloud's
        extent: another axis at least 1.5 times the extent along y (e.g. a Z-up lab exported to TRC).
    fix_swaps, drop_misplaced : bool
        The label repairs (:func:`gaitopt.io._markers.repair_labels`, each warned; default True): two markers' labels
        exchanged for some frames undone, pieces of a trajectory between gaps that are not where the marker's rigid
        neighbours put it read as missing.

    Returns
    -------
    Trial
        ``p_WM`` (T, M, 3) in m, world frame, NaN where a marker is blank/missing; no plates.

    Raises
    ------
    gaitopt.errors.InputFileError
        Missing or malformed header, unknown units, ragged rows.
    """
    path = check_readable(path, what="TRC file")
    raw = _read_text(path, "TRC file")
    lines = raw.splitlines()
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise InputFileError(f"{path}: not a TRC file (first line must start with 'PathFileType')")
    meta = _trc_header(lines[1], lines[2])
    try:
        rate = float(meta.get("DataRate") or meta["CameraRate"])
    except (KeyError, ValueError):
        raise InputFileError(f"{path}: TRC header has no valid DataRate") from None
    units = (meta.get("Units") or "mm").strip()
    if units.lower() not in _LENGTH_TO_M:
        raise InputFileError(f"{path}: unknown TRC Units {units!r}; expected mm, cm or m")
    scale = _LENGTH_TO_M[units.lower()]
    name_line = lines[3].rstrip("\r\n")
    name_toks = [t.strip() for t in (name_line.split("\t") if "\t" in name_line else name_line.split()) if t.strip()]
    if len(name_toks) < 2 or name_toks[0].lower() not in ("frame#", "frame"):
        raise InputFileError(f"{path}: line 4 must start with 'Frame#\\tTime'")
    names = name_toks[2:]
    try:
        n_declared = int(float(meta.get("NumMarkers", len(names))))
    except ValueError:
        n_declared = len(names)
    if n_declared != len(names):
        warnings.warn(f"{path}: header says NumMarkers={n_declared} but {len(names)} labels found; using the labels",
                      stacklevel=2)
    M = len(names)
    rows = []
    for k in range(5, len(lines)):
        line = lines[k].rstrip("\r\n")
        if not line.strip():
            continue
        toks = line.split("\t") if "\t" in line else line.split()
        toks = [t.strip() for t in toks]
        vals_ = toks[2:2 + 3 * M]
        if len(toks) < 2:
            raise InputFileError(f"{path}: line {k + 1} has no frame/time")
        vals_ += [""] * (3 * M - len(vals_))
        if any(t for t in toks[2 + 3 * M:]):
            raise InputFileError(f"{path}: line {k + 1} has more values than {M} markers x 3")
        rows.append(_to_floats([toks[1], *vals_], path, k + 1))
    if not rows:
        raise InputFileError(f"{path}: TRC file has no data rows")
    try:
        n_frames_declared = int(float(meta["NumFrames"]))
    except (KeyError, ValueError):
        n_frames_declared = None
    if n_frames_declared is not None and len(rows) < n_frames_declared:
        raise InputFileError(f"{path}: the header declares NumFrames={n_frames_declared} but the file has only {len(rows)} "
                             "data rows: it is truncated; copy or export it again")
    last = lines[-1].rstrip("\r\n")
    last_toks = last.split("\t") if "\t" in last else last.split()
    if not raw.endswith(("\n", "\r")) and len(last_toks) < 2 + 3 * M:
        raise InputFileError(f"{path}: the last line ({len(lines)}) stops part-way through a row: the file is truncated; "
                             "copy or export it again")
    arr = np.array(rows, dtype=float)
    times = arr[:, 0]
    p_LM = arr[:, 1:].reshape(len(rows), M, 3) * scale
    names, p_LM = merge_duplicate_labels(names, p_LM, path)
    notes = [f"converted {units} -> m"]
    times = check_increasing_times(path, times)
    rate = _rate_from_times(path, times, rate, notes)
    if vertical_axis is None:
        vertical_axis = "+y"
        if forward_axis is None:
            forward_axis = "+x"
            anat = anatomical_vertical(p_LM, names)
            if anat is not None:
                # the labelled body decides: it is the evidence a stray marker or a long walk cannot fake
                contradicts = (anat[0], anat[1]) != (1, 1.0)
                why = f"pelvis/trunk markers {anat[2]:.2f} m above the foot markers along {'+-'[anat[1] < 0]}{'xyz'[anat[0]]}"
            else:
                ext = cloud_extent_per_axis(p_LM)
                contradicts = ext is not None and ext.argmax() != 1 and ext.max() > 1.5 * ext[1]
                why = None if ext is None else f"marker cloud {ext.max():.2f} m along {'xyz'[int(ext.argmax())]}, {ext[1]:.2f} m along y"
            if contradicts:
                vertical_axis, forward_axis, how = detect_lab_axes(p_LM, marker_names=names, source=str(path))
                warnings.warn(f"{path}: markers are not Y-up as OpenSim files usually are ({why}); detected vertical "
                              f"{vertical_axis}, forward {forward_axis} (pass vertical_axis= to override)", stacklevel=2)
                notes.extend(how)
            else:
                notes.append("OpenSim convention: Y up, X forward" + (f" ({why})" if anat is not None else ""))
    if forward_axis is None:
        _, forward_axis, how = detect_lab_axes(p_LM, vertical_axis=vertical_axis, marker_names=names, source=str(path))
        notes.extend(how)
    R_WL = rotation_to_world(vertical_axis, forward_axis)
    p_WM = apply_rotation(R_WL, p_LM)
    warn_all_missing(names, p_WM, path)
    p_WM, label_notes = repair_labels(names, p_WM, times, path, fix_swaps=fix_swaps, drop_misplaced=drop_misplaced)
    notes.extend(label_notes)
    return Trial(
        times=times,
        marker_names=tuple(names),
        p_WM=p_WM,
        rate_hz=rate,
        provenance=Provenance(
            source=str(path), units={"points": units}, lab_vertical_axis=_axis_str(vertical_axis), R_WL=R_WL,
            notes=tuple(notes),
        ),
    )


def check_increasing_times(source, times, *, column: str = "Time column") -> np.ndarray:
    """``times`` (a file's time column), which must increase: a repeated or out-of-order row is refused, naming it.

    One rule for every time-stamped file gaitopt reads (TRC markers, coordinate and GRF storages). No repair is
    tried: a duplicated row cannot be told from times printed too coarsely for the rate (milliseconds at 2000 Hz
    repeat values) once the print resolution exceeds a frame, so either is sent back to the exporter.

    Parameters
    ----------
    source : str or path-like
        The file, named in the error.
    times : array_like
        Its time column, s.
    column : str
        How the error names the column.

    Returns
    -------
    numpy.ndarray
        ``times`` as a float array.

    Raises
    ------
    InputFileError
        At the first data row (1-based) whose time is not above the one before.
    """
    times = np.asarray(times, float)
    if len(times) < 2 or np.all(np.diff(times) > 0):
        return times
    i = int(np.flatnonzero(~(np.diff(times) > 0))[0]) + 1
    raise InputFileError(f"{source}: the {column} does not increase at data row {i + 1} ({times[i - 1]:.6g} then {times[i]:.6g} s): "
                         "a repeated or out-of-order row, or times printed too coarsely for the rate; remove the row or export "
                         "the file again with finer times")


def _rate_from_times(path, times: np.ndarray, header_rate: float, notes: list) -> float:
    """The TRC's sample rate, Hz: the header's ``DataRate``, unless the Time column steps at another rate.

    OpenSim's tools use the Time column, and a file whose frames were decimated or re-timed after export often keeps
    the header of the original (OpenSim's own ``std_walking2_markers.trc``: DataRate 250 with times 0.04 s apart).
    The header is kept when it agrees within 1 % with the mean step over the record (files print times rounded, 60 Hz
    as 0.016/0.017 s, an error far smaller over the whole record) or over its regular steps (those within a tenth of
    the median step: a file may end on a shorter step); otherwise the rate is that of the regular steps.
    """
    if len(times) < 2 or not np.all(np.isfinite(times)) or times[-1] <= times[0]:
        return header_rate
    if abs((len(times) - 1) / float(times[-1] - times[0]) - header_rate) <= 0.01 * header_rate:
        return header_rate
    _, on = on_time_grid(times)  # an odd last step does not count
    from_times = 1.0 / float(np.mean(np.diff(times)[on]))
    if abs(from_times - header_rate) <= 0.01 * header_rate:
        return header_rate
    warnings.warn(f"{path}: the header says DataRate {header_rate:g} Hz but the Time column steps at {from_times:.6g} Hz "
                  f"({1.0 / from_times:.6g} s): using the rate of the times, as OpenSim does (fix the header to "
                  "silence this)", stacklevel=3)
    notes.append(f"rate {from_times:.6g} Hz from the Time column (header DataRate {header_rate:g} Hz)")
    return from_times


_TRC_KEYS = ("DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate", "OrigDataStartFrame", "OrigNumFrames")


def _trc_header(key_line: str, value_line: str) -> dict:
    """The TRC header's keyword -> value, matched by keyword, not by column position.

    The keyword and value rows may separate their fields by single or repeated tabs or spaces
    (OpenSim's own example files do both); keywords and values never contain white space, so the
    rows are split on runs of white space.  When a value is left blank (fewer values than
    keywords), the tab-separated fields are paired instead.
    """
    keys, vals = key_line.split(), value_line.split()
    if len(vals) != len(keys) and "\t" in key_line and "\t" in value_line:
        k2 = [k.strip() for k in key_line.rstrip("\r\n").split("\t")]
        v2 = [v.strip() for v in value_line.rstrip("\r\n").split("\t")]
        pairs = [(k, v) for k, v in zip(k2, v2) if k]
        if len(pairs) >= min(len(keys), 1):
            keys, vals = [k for k, _ in pairs], [v for _, v in pairs]
    canon = {k.lower(): k for k in _TRC_KEYS}
    return {canon.get(k.lower(), k): v for k, v in zip(keys, vals)}


def _axis_str(a: str) -> str:
    a = a.strip().lower()
    return a if len(a) == 2 else "+" + a


def write_trc(
    path: str | os.PathLike,
    times: np.ndarray,
    marker_names,
    positions: np.ndarray,
    *,
    units: str = "mm",
    rate_hz: float | None = None,
    first_frame: int = 1,
) -> Path:
    """Write a .trc marker file atomically (tab separated, ``NaN`` where missing, as OpenSim reads it).

    Parameters
    ----------
    path : str or path-like
    times : ndarray, shape (T,)
        s.
    marker_names : sequence of str, length M
    positions : ndarray, shape (T, M, 3)
        Marker positions in **metres**, in the frame the file should use (convert before: e.g.
        ``apply_rotation(R_OW, trial.p_WM)`` for OpenSim's Y-up ground).
    units : {"mm", "m", "cm"}
        Length unit written (default ``"mm"``, what OpenSim expects from labs).
    rate_hz : float, optional
        Defaults to ``1 / median(diff(times))``.
    first_frame : int
        Number of the first frame (default 1).

    Returns
    -------
    pathlib.Path
    """
    times = np.asarray(times, dtype=float).reshape(-1)
    P = np.asarray(positions, dtype=float)
    names = [str(n) for n in marker_names]
    T, M = len(times), len(names)
    if P.shape != (T, M, 3):
        raise ValueError(f"write_trc: positions shape {P.shape} must be ({T}, {M}, 3)")
    if units.lower() not in _LENGTH_TO_M:
        raise ValueError(f"write_trc: unknown units {units!r}")
    if rate_hz is None:
        rate_hz = 1.0 / float(np.median(np.diff(times))) if T > 1 else 1.0
    Pu = P / _LENGTH_TO_M[units.lower()]
    path = Path(path)
    rate_s = repr(float(rate_hz))
    out = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{rate_s}\t{rate_s}\t{T}\t{M}\t{units}\t{rate_s}\t{first_frame}\t{T}",
        "\t".join(["Frame#", "Time"] + [f"{n}\t\t" for n in names]).rstrip("\t"),
        "\t".join(["", ""] + [f"X{i}\tY{i}\tZ{i}" for i in range(1, M + 1)]),
        "",
    ]
    flat = Pu.reshape(T, 3 * M)
    for t in range(T):
        vals = ["NaN" if not math.isfinite(v) else repr(v) for v in flat[t].tolist()]
        out.append("\t".join([str(first_frame + t), repr(float(times[t]))] + vals))
    return atomic_write_text(path, "\n".join(out) + "\n")


# --------------------------------------------------------------------------------------------
# XML helpers
# --------------------------------------------------------------------------------------------


def _parse_xml(path, what: str) -> ET.Element:
    path = check_readable(path, what=what)
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as e:
        raise InputFileError(f"{path}: not valid XML ({e}); fix the {what}") from None


def _text(el: ET.Element | None, tag: str, default: str | None = None) -> str | None:
    if el is None:
        return default
    c = el.find(tag)
    if c is None or c.text is None:
        return default
    s = c.text.strip()
    return s if s else default


def _floats(s: str | None) -> tuple:
    if not s:
        return ()
    return tuple(float(x) for x in s.split())


def _bool(s: str | None, default: bool) -> bool:
    if s is None:
        return default
    return s.strip().lower() in ("true", "1", "yes")


def _resolve(base: Path, s: str | None) -> Path | None:
    if not s or s.strip().lower() in ("unassigned", ""):
        return None
    p = Path(s.strip())
    return p if p.is_absolute() else (base / p)


def _find_tool(root: ET.Element, tag: str, path) -> ET.Element:
    if root.tag == tag:
        return root
    el = root.find(f".//{tag}")
    if el is None:
        raise InputFileError(f"{path}: no <{tag}> element; is this the right setup file?")
    return el


# --------------------------------------------------------------------------------------------
# ExternalLoads
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ExternalForceSpec:
    """One ``<ExternalForce>`` of an OpenSim ExternalLoads file.

    Attributes
    ----------
    name : str
    applied_to_body : str
        Body the load acts on (e.g. ``"calcn_r"``).
    force_expressed_in_body, point_expressed_in_body : str
        Frames of the force and point columns (``"ground"`` for lab data).
    force_identifier, point_identifier, torque_identifier : str
        Column prefixes; the columns are ``<identifier>x``, ``y``, ``z`` (empty identifier: absent).
    data_file : pathlib.Path or None
        The storage file, resolved against the xml's folder (the ``<datafile>`` of the
        ExternalLoads, overriding ``data_source_name`` as OpenSim does).
    """

    name: str
    applied_to_body: str
    force_expressed_in_body: str = "ground"
    point_expressed_in_body: str = "ground"
    force_identifier: str = ""
    point_identifier: str = ""
    torque_identifier: str = ""
    data_file: Path | None = None


def read_external_loads(path: str | os.PathLike) -> list[ExternalForceSpec]:
    """Read an OpenSim ExternalLoads .xml.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    list of ExternalForceSpec
        Enabled external forces only (``isDisabled``/``appliesForce`` honoured), in file order.

    Raises
    ------
    gaitopt.errors.InputFileError
        Not XML, no ``<ExternalLoads>``, or a force without ``applied_to_body``.
    """
    path = Path(path)
    root = _parse_xml(path, "ExternalLoads file")
    el = _find_tool(root, "ExternalLoads", path)
    base = path.resolve().parent
    datafile = _resolve(base, _text(el, "datafile"))
    out = []
    for ef in el.iter("ExternalForce"):
        if _bool(_text(ef, "isDisabled"), False) or not _bool(_text(ef, "appliesForce"), True):
            continue
        name = ef.get("name", f"ExternalForce_{len(out) + 1}")
        body = _text(ef, "applied_to_body")
        if not body:
            raise InputFileError(f"{path}: ExternalForce {name!r} has no applied_to_body; name the body it acts on")
        ds = _text(ef, "data_source_name")
        out.append(ExternalForceSpec(
            name=name,
            applied_to_body=body,
            force_expressed_in_body=_text(ef, "force_expressed_in_body", "ground"),
            point_expressed_in_body=_text(ef, "point_expressed_in_body", "ground"),
            force_identifier=_text(ef, "force_identifier", "") or "",
            point_identifier=_text(ef, "point_identifier", "") or "",
            torque_identifier=_text(ef, "torque_identifier", "") or "",
            data_file=datafile if datafile is not None else _resolve(base, ds),
        ))
    return out


def write_external_loads(
    path: str | os.PathLike,
    specs,
    *,
    data_file: str,
    name: str = "externalloads",
) -> Path:
    """Write an OpenSim 4 ExternalLoads .xml atomically.

    Parameters
    ----------
    path : str or path-like
    specs : sequence of ExternalForceSpec
    data_file : str
        The ``<datafile>`` written (relative to the xml's folder, e.g. ``"trial_grf.mot"``).
    name : str

    Returns
    -------
    pathlib.Path
    """
    from html import escape  # & < > and quotes (names sit in attributes); xml.sax.saxutils imports urllib and ssl

    parts = ['<?xml version="1.0" encoding="UTF-8" ?>', '<OpenSimDocument Version="40000">',
             f'\t<ExternalLoads name="{escape(name)}">', "\t\t<objects>"]
    for s in specs:
        parts += [
            f'\t\t\t<ExternalForce name="{escape(s.name)}">',
            "\t\t\t\t<appliesForce>true</appliesForce>",
            f"\t\t\t\t<applied_to_body>{escape(s.applied_to_body)}</applied_to_body>",
            f"\t\t\t\t<force_expressed_in_body>{escape(s.force_expressed_in_body)}</force_expressed_in_body>",
            f"\t\t\t\t<point_expressed_in_body>{escape(s.point_expressed_in_body)}</point_expressed_in_body>",
            f"\t\t\t\t<force_identifier>{escape(s.force_identifier)}</force_identifier>",
            f"\t\t\t\t<point_identifier>{escape(s.point_identifier)}</point_identifier>",
            f"\t\t\t\t<torque_identifier>{escape(s.torque_identifier)}</torque_identifier>",
            f"\t\t\t\t<data_source_name>{escape(Path(data_file).name)}</data_source_name>",
            "\t\t\t</ExternalForce>",
        ]
    parts += ["\t\t</objects>", "\t\t<groups />", f"\t\t<datafile>{escape(str(data_file))}</datafile>",
              "\t</ExternalLoads>", "</OpenSimDocument>"]
    return atomic_write_text(path, "\n".join(parts) + "\n")


# --------------------------------------------------------------------------------------------
# IK / ID setups
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class IKMarkerTask:
    """One ``<IKMarkerTask>``: marker name, whether applied, weight (dimensionless)."""

    name: str
    apply: bool = True
    weight: float = 1.0


@dataclass(frozen=True)
class IKCoordinateTask:
    """One ``<IKCoordinateTask>``.

    Attributes
    ----------
    name : str
        Coordinate name.
    apply : bool
    weight : float
    value_type : {"default_value", "manual_value", "from_file"}
    value : float
        Target for ``manual_value``, as in the file: the coordinate's own units (radians for rotational
        coordinates, as OpenSim's IK tool reads it).
    """

    name: str
    apply: bool = True
    weight: float = 1.0
    value_type: str = "default_value"
    value: float = 0.0


@dataclass(frozen=True)
class IKSetup:
    """An OpenSim InverseKinematicsTool setup; paths resolved against the setup file's folder.

    Attributes
    ----------
    name : str
    source : pathlib.Path
    model_file, marker_file, coordinate_file : pathlib.Path or None
    output_motion_file : pathlib.Path or None
        Resolved against ``results_directory``.
    results_directory : pathlib.Path
    time_range : tuple of float or None
        ``(t0, t1)``, s.
    marker_tasks : tuple of IKMarkerTask
    coordinate_tasks : tuple of IKCoordinateTask
    constraint_weight : float or None
        ``None`` for OpenSim's infinite (strict) constraint weight.
    accuracy : float
    report_errors : bool
    """

    name: str
    source: Path
    model_file: Path | None
    marker_file: Path | None
    coordinate_file: Path | None
    output_motion_file: Path | None
    results_directory: Path
    time_range: tuple | None
    marker_tasks: tuple = ()
    coordinate_tasks: tuple = ()
    constraint_weight: float | None = None
    accuracy: float = 1e-5
    report_errors: bool = True

    @property
    def marker_weights(self) -> dict:
        """``{marker: weight}`` of the applied marker tasks."""
        return {t.name: t.weight for t in self.marker_tasks if t.apply}


@dataclass(frozen=True)
class IDSetup:
    """An OpenSim InverseDynamicsTool setup; paths resolved against the setup file's folder.

    Attributes
    ----------
    name : str
    source : pathlib.Path
    model_file, coordinates_file, external_loads_file : pathlib.Path or None
    output_gen_force_file : pathlib.Path or None
        Resolved against ``results_directory``.
    results_directory : pathlib.Path
    time_range : tuple of float or None
        s.
    lowpass_cutoff_hz : float or None
        Low-pass cut-off for the coordinates, Hz; None when OpenSim would not filter
        (the file's negative value, default -1).
    forces_to_exclude : tuple of str
    """

    name: str
    source: Path
    model_file: Path | None
    coordinates_file: Path | None
    external_loads_file: Path | None
    output_gen_force_file: Path | None
    results_directory: Path
    time_range: tuple | None
    lowpass_cutoff_hz: float | None = None
    forces_to_exclude: tuple = ()


def _time_range(s: str | None, path) -> tuple | None:
    try:
        v = _floats(s)
    except ValueError:
        raise InputFileError(f"{path}: time_range {s!r} is not two numbers") from None
    if not v:
        return None
    if len(v) != 2 or not v[0] <= v[1]:
        raise InputFileError(f"{path}: time_range must be two increasing times, got {s!r}")
    if not all(math.isfinite(x) for x in v):
        return None
    return (v[0], v[1])


def _num(s: str | None, default, path, tag):
    if s is None:
        return default
    low = s.strip().lower()
    if low in ("inf", "infinity"):
        return math.inf
    try:
        return float(s)
    except ValueError:
        raise InputFileError(f"{path}: <{tag}> {s!r} is not a number") from None


def _dirs(path: Path, tool: ET.Element):
    base = path.resolve().parent
    inp = _text(tool, "input_directory")
    in_base = _resolve(base, inp) or base
    res = _resolve(base, _text(tool, "results_directory")) or base
    return in_base, res


def read_ik_setup(path: str | os.PathLike) -> IKSetup:
    """Read an OpenSim IK setup .xml (InverseKinematicsTool), OpenSim 3 or 4.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    IKSetup
    """
    path = Path(path)
    root = _parse_xml(path, "IK setup file")
    tool = _find_tool(root, "InverseKinematicsTool", path)
    in_base, res = _dirs(path, tool)
    base = path.resolve().parent
    mtasks, ctasks = [], []
    roots = [tool]
    for ts in list(tool.iter("IKTaskSet")):
        # OpenSim's file= attribute: the task set is in another file, relative to this setup
        ref = ts.get("file")
        if ref and ref.strip().lower() != "unassigned":
            p = _resolve(base, ref)
            if not p.is_file():
                raise InputFileError(f'{path}: <IKTaskSet file="{ref}"> refers to {p}, which does not exist; '
                                     "put the task set file there or write the tasks into the setup")
            roots.append(_parse_xml(p, "IK task set file"))
    def weight(t):  # a task's weight: finite and >= 0 (OpenSim's tool rejects others too; 0 = not used)
        w = _num(_text(t, "weight"), 1.0, path, "weight")
        if not (math.isfinite(w) and w >= 0):
            raise InputFileError(f"{path}: <{t.tag} name=\"{t.get('name', '')}\"> has weight {w:g}; a weight must be a finite "
                                 "number >= 0 (0 leaves the task out)")
        return w

    for t in (t for r in roots for t in r.iter("IKMarkerTask")):
        mtasks.append(IKMarkerTask(t.get("name", ""), _bool(_text(t, "apply"), True), weight(t)))
    for t in (t for r in roots for t in r.iter("IKCoordinateTask")):
        ctasks.append(IKCoordinateTask(t.get("name", ""), _bool(_text(t, "apply"), True),
                                       weight(t),
                                       _text(t, "value_type", "default_value"),
                                       _num(_text(t, "value"), 0.0, path, "value")))
    cw = _num(_text(tool, "constraint_weight"), math.inf, path, "constraint_weight")
    return IKSetup(
        name=tool.get("name", path.stem),
        source=path.resolve(),
        model_file=_resolve(base, _text(tool, "model_file")),
        marker_file=_resolve(in_base, _text(tool, "marker_file")),
        coordinate_file=_resolve(in_base, _text(tool, "coordinate_file")),
        output_motion_file=_resolve(res, _text(tool, "output_motion_file")),
        results_directory=res,
        time_range=_time_range(_text(tool, "time_range"), path),
        marker_tasks=tuple(mtasks),
        coordinate_tasks=tuple(ctasks),
        constraint_weight=None if math.isinf(cw) else cw,
        accuracy=_num(_text(tool, "accuracy"), 1e-5, path, "accuracy"),
        report_errors=_bool(_text(tool, "report_errors"), True),
    )


def read_id_setup(path: str | os.PathLike) -> IDSetup:
    """Read an OpenSim inverse-dynamics setup .xml (InverseDynamicsTool).

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    IDSetup
        ``lowpass_cutoff_hz`` is None when the file's value is negative (OpenSim: no filtering).
    """
    path = Path(path)
    root = _parse_xml(path, "ID setup file")
    tool = _find_tool(root, "InverseDynamicsTool", path)
    in_base, res = _dirs(path, tool)
    base = path.resolve().parent
    fc = _num(_text(tool, "lowpass_cutoff_frequency_for_coordinates"), -1.0, path,
              "lowpass_cutoff_frequency_for_coordinates")
    fx = _text(tool, "forces_to_exclude")
    return IDSetup(
        name=tool.get("name", path.stem),
        source=path.resolve(),
        model_file=_resolve(base, _text(tool, "model_file")),
        coordinates_file=_resolve(in_base, _text(tool, "coordinates_file")),
        external_loads_file=_resolve(in_base, _text(tool, "external_loads_file")),
        output_gen_force_file=_resolve(res, _text(tool, "output_gen_force_file")),
        results_directory=res,
        time_range=_time_range(_text(tool, "time_range"), path),
        lowpass_cutoff_hz=fc if fc > 0 else None,
        forces_to_exclude=tuple(fx.split()) if fx else (),
    )


# --------------------------------------------------------------------------------------------
# Measured GRF from OpenSim storage + ExternalLoads
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MeasuredLoad:
    """One external load read from a GRF storage file, world frame, SI.

    Attributes
    ----------
    name : str
        The ExternalForce name.
    body : str
        Body it is applied to (e.g. ``"calcn_r"``).
    times : ndarray, shape (T,)
        s.
    f_W : ndarray, shape (T, 3)
        Force on the body, N, world frame.
    p_WP : ndarray, shape (T, 3)
        Point of application (the CoP for plate data), m, world frame.
    tau_W : ndarray, shape (T, 3)
        Torque applied at ``p_WP``, N·m, world frame (zeros without a torque identifier).
    """

    name: str
    body: str
    times: np.ndarray
    f_W: np.ndarray
    p_WP: np.ndarray
    tau_W: np.ndarray


def external_force_columns(storage: Storage, spec: ExternalForceSpec, what: Literal["force", "point", "torque"]) -> np.ndarray:
    """The ``<identifier>x/y/z`` columns an ExternalForce names for its force, point or torque.

    Parameters
    ----------
    storage : Storage
        The storage named by the ExternalLoads ``datafile``.
    spec : ExternalForceSpec
    what : {"force", "point", "torque"}
        Which identifier of ``spec`` to use (``spec.force_identifier`` etc.; must be non-empty).

    Returns
    -------
    ndarray, shape (T, 3)
        The three columns as stored (file frame and units: N, m or N·m).

    Raises
    ------
    gaitopt.errors.InputFileError
        A column is absent; the message names the storage, the ExternalForce, the identifier and the columns.
    """
    ident = getattr(spec, f"{what}_identifier")
    missing = [ident + c for c in "xyz" if not storage.has(ident + c)]
    if missing:
        raise InputFileError(
            f"{storage.name}: ExternalForce {spec.name!r} {what}_identifier {ident!r} needs columns "
            f"{', '.join(missing)}, which are absent; check the identifiers in the ExternalLoads file"
        )
    return np.column_stack([storage.column(ident + c) for c in "xyz"])


def read_grf_mot(storage, external_loads, *, R_WG: np.ndarray | None = None) -> list[MeasuredLoad]:
    """Measured loads of an OpenSim GRF .mot, per ExternalForce, converted to the world frame.

    OpenSim GRF files are in N, m and N·m, expressed in ground (Y up); ``inDegrees`` does not apply
    to them.

    Parameters
    ----------
    storage : Storage or str or path-like
        The GRF storage (or its path).
    external_loads : sequence of ExternalForceSpec, or str/path of an ExternalLoads .xml
    R_WG : ndarray, shape (3, 3), optional
        Rotation from the file's ground frame to world; default :data:`gaitopt.frames.R_WO`.

    Returns
    -------
    list of MeasuredLoad

    Raises
    ------
    gaitopt.errors.InputFileError
        A column named by an identifier is missing.
    gaitopt.errors.UnsupportedFileError
        Force or point expressed in a body frame other than ground (needs the body's motion).
    """
    if isinstance(external_loads, (str, os.PathLike)):
        external_loads = read_external_loads(external_loads)
    if not isinstance(storage, Storage):
        storage = read_storage(storage)
    R = R_WO if R_WG is None else np.asarray(R_WG, dtype=float)
    T = len(storage.times)
    out = []

    for spec in external_loads:
        for what, frame in (("force", spec.force_expressed_in_body), ("point", spec.point_expressed_in_body)):
            if frame.strip().lower() != "ground":
                raise UnsupportedFileError(
                    f"ExternalForce {spec.name!r}: {what} expressed in body {frame!r}; only 'ground' is supported — "
                    "re-export the loads in ground"
                )
        f = external_force_columns(storage, spec, "force") if spec.force_identifier else np.zeros((T, 3))
        p = external_force_columns(storage, spec, "point") if spec.point_identifier else np.zeros((T, 3))
        tq = external_force_columns(storage, spec, "torque") if spec.torque_identifier else np.zeros((T, 3))
        out.append(MeasuredLoad(
            name=spec.name, body=spec.applied_to_body, times=storage.times.copy(),
            f_W=apply_rotation(R, f), p_WP=apply_rotation(R, p), tau_W=apply_rotation(R, tq),
        ))
    return out


def storage_force_groups(labels) -> list:
    """The force-plate column groups of a GRF storage: ``(force, point, torque)`` identifiers, in file order.

    A group is a force identifier ``F`` ending in ``v`` with columns ``Fx``, ``Fy``, ``Fz`` and the word ``force`` in
    it, its point identifier ``F`` with the final ``v`` replaced by ``p`` (columns ``…px/py/pz``, required) and its
    torque identifier ``F`` without the final ``v`` and with the last ``force`` replaced by ``torque`` (columns
    ``…x/y/z``; None when absent).  This covers OpenSim's layout, where the plate's prefix comes first
    (``ground_force_vx``, ``1_ground_force_px``, ``R_ground_torque_x``), and gaitopt's own, where the plate or foot
    sits after ``force_`` (``ground_force_1_vx`` from ``gaitopt convert``, ``ground_force_r_px`` /
    ``ground_torque_r_x`` in ``grf_estimated.mot``).

    Parameters
    ----------
    labels : sequence of str
        The storage's column labels.

    Returns
    -------
    list of (str, str, str or None)
        Force, point and torque identifiers (append ``x``/``y``/``z`` for the columns).
    """
    have = set(labels)
    out = []
    for lab in labels:
        if not lab.endswith("vx"):
            continue
        f = lab[:-1]
        if "force" not in f.lower() or f + "y" not in have or f + "z" not in have:
            continue
        p = f[:-1] + "p"
        if not all(p + a in have for a in "xyz"):
            continue
        base = f[:-1]
        i = base.lower().rfind("force")
        t = base[:i] + "torque" + base[i + len("force"):]
        out.append((f, p, t if all(t + a in have for a in "xyz") else None))
    return out


def _force_coverage(st_times: np.ndarray, rate: float, times: np.ndarray, src, times_source: str | None) -> np.ndarray:
    """Which of ``times`` the force data cover (within half a force sample); refuses no overlap, warns on a partial one."""
    t = np.asarray(times, float)
    if not len(t) or not len(st_times):
        return np.zeros(len(t), bool)
    s0, s1 = float(st_times[0]), float(st_times[-1])
    covered = within_sample_span(t, st_times, 1.0 / rate if rate > 0 else 0.0)
    trial = f"the trial{f' ({times_source})' if times_source else ''}"
    if not covered.any():
        raise InputFileError(f"{src}: the force data cover {s0:.3f}-{s1:.3f} s but {trial} spans {t[0]:.3f}-{t[-1]:.3f} s: "
                             "no frame of the trial has force data; give the GRF file recorded with this trial (or correct "
                             "its time column)")
    if not covered.all():
        runs = [f"{t[a]:.3f}-{t[b - 1]:.3f} s" for a, b in true_runs(~covered)]
        warnings.warn(f"{src}: the force data cover {s0:.3f}-{s1:.3f} s but {trial} spans {t[0]:.3f}-{t[-1]:.3f} s: "
                      f"no measured load at {', '.join(runs)} ({int((~covered).sum())} of {len(t)} frames); the plates read "
                      "nothing there, and those frames are left out of the measured-load figures", stacklevel=3)
    return covered


def plates_from_storage(storage: Storage | str | os.PathLike, *, R_WG: np.ndarray | None = None, threshold_n: float = 20.0,
                        times: np.ndarray | None = None, times_source: str | None = None, remove_baseline: bool = True) -> list:
    """Force plates from an OpenSim GRF ``.mot`` without an ExternalLoads file.

    Plates are found by the column names (:func:`storage_force_groups`): every ``<prefix>force_vx/vy/vz`` with
    ``<prefix>force_px/py/pz`` (and ``<prefix>torque_x/y/z`` when present), e.g. ``ground_``, ``1_ground_``,
    ``R_ground_``, and gaitopt's own ``ground_force_<i>_vx`` / ``ground_force_<i>_px`` / ``ground_torque_<i>_x``
    (``gaitopt convert``'s ``_grf.mot``, ``gaitopt run``'s ``grf_estimated.mot``).

    Time span: with ``times``, the trial's frames farther than half a force sample interval outside the file's time
    span have no force data.  When no frame is covered the file cannot belong to the trial (or its time column is
    off) and it is refused.  When some are, the covered frames are real measurements and are kept; the others get
    no measured load, as the library treats a foot beside the plates: the ``*_resampled`` fields are NaN there, the
    plates read nothing there when assigned to the feet (:func:`gaitopt.grf.loads_from_plates` never extends a
    plate's samples past their span), so those frames drop out of every figure made on measured loads, and a warning
    names the uncovered span.  No minimum overlap is imposed: any fraction would be arbitrary, and the warning
    gives the numbers to judge by.  The last sample is never held.

    Unloaded offset: a plate that reads a non-zero force while unloaded (a plate not zeroed before the trial, or drift)
    would add that force to every frame, and to the subject mass taken from the plates.  It is found and removed, with a
    warning, by the C3D reader's rule (:func:`gaitopt.io._plates.unloaded_baseline`: the most common quiet level, only
    when the plate is loaded elsewhere); the torque columns lose their median over the same samples.  The CoP columns are
    kept as the file gives them (they are a measurement of where the load acts; without the plate's moments the CoP cannot
    be recomputed).  A file zeroed by its lab (exact zeros while unloaded) is unchanged.

    Parameters
    ----------
    storage : Storage or path
    R_WG : ndarray, shape (3, 3), keyword-only, optional
        Ground-to-world rotation; default :data:`gaitopt.frames.R_WO`.
    threshold_n : float, keyword-only
        Vertical force below which the CoP is undefined (NaN), N (default 20 N).
    times : ndarray, shape (T,), keyword-only, optional
        Marker times of the trial the plates belong to: the ``*_resampled`` fields are then the
        loads resampled onto them (anti-aliasing low-pass, :func:`gaitopt.signal.resample`), NaN at
        frames outside the file's time span.  Without it they repeat the native samples.
    times_source : str, keyword-only, optional
        The file ``times`` come from, named in the time-span error and warning.
    remove_baseline : bool, keyword-only
        Remove an unloaded offset (above; default True).

    Returns
    -------
    list of gaitopt.io.trial.ForcePlate
        World frame, SI; ``free_moment`` the vertical (world z) component of the torque column.

    Raises
    ------
    gaitopt.errors.InputFileError
        No force-plate columns; or ``times`` wholly outside the file's time span.
    """
    st = storage if isinstance(storage, Storage) else read_storage(storage)
    src = storage if not isinstance(storage, Storage) else st.name
    R = R_WO if R_WG is None else np.asarray(R_WG, float)
    groups = storage_force_groups(st.labels)
    if not groups:
        raise InputFileError(f"{src}: no force-plate columns found (expected <prefix>force_vx/vy/vz and <prefix>force_px/py/pz, "
                             "or ground_force_<i>_vx/.../ground_force_<i>_px/...): rename the columns so, or with gaitopt id give the "
                             "ExternalLoads .xml that names them (--external-loads)")
    rate = 1.0 / float(np.median(np.diff(st.times))) if len(st.times) > 1 else 0.0
    covered = None if times is None else _force_coverage(st.times, rate, times, src, times_source)
    plates = []
    for k, (fid, pid, tid) in enumerate(groups):
        f = np.column_stack([st.column(fid + a) for a in "xyz"]) @ R.T
        p = np.column_stack([st.column(pid + a) for a in "xyz"]) @ R.T
        tq = np.column_stack([st.column(tid + a) for a in "xyz"]) @ R.T if tid is not None else np.zeros_like(f)
        gap = ~np.isfinite(f).all(axis=1)
        if gap.any():  # read as no force there, which a stance foot's plate did not measure: say so
            runs = true_runs(gap)
            a, b = runs[0]
            warnings.warn(f"{src}: force plate {k + 1} ({fid}*) has no values (NaN) in {int(gap.sum())} row(s), first at "
                          f"{st.times[a]:.3f}-{st.times[b - 1]:.3f} s ({len(runs)} run(s)): read as no load there; fill the gap "
                          "or crop the trial (--time-range) if a foot stood on the plate then", stacklevel=2)
        baseline = None
        found = baseline_to_remove(f, np.array([0.0, 0.0, 1.0]), rate, threshold_n) if remove_baseline and rate > 0 else None
        if found is not None:  # the rule of the C3D reader: a plate reading an offset while unloaded (gaitopt.io._plates)
            unl, bf = found
            baseline = np.concatenate([bf, np.median(tq[unl], axis=0)])
            f, tq = f - bf, tq - baseline[3:]
            warnings.warn(f"{src}: force plate {k + 1} ({fid}*) reads {np.linalg.norm(bf):.1f} N (world {np.round(bf, 1).tolist()} N) "
                          f"while unloaded ({int(unl.sum())} samples): that offset is removed from its force and torque; "
                          "zero the plate before exporting (the library's plates_from_storage(..., remove_baseline=False) keeps it)", stacklevel=2)
        p = np.where((np.nan_to_num(f[:, 2]) > threshold_n)[:, None], p, np.nan)
        if times is None:
            fr, pr, tr = f, p, tq[:, 2]
        else:
            fr = resample(f, rate, times, t0=float(st.times[0]))
            pr = resample(np.where(np.isfinite(p), p, np.nan), rate, times, t0=float(st.times[0]))
            pr = np.where((np.nan_to_num(fr[:, 2]) > threshold_n)[:, None], pr, np.nan)
            tr = resample(tq[:, 2], rate, times, t0=float(st.times[0]))
            fr[~covered], pr[~covered], tr[~covered] = np.nan, np.nan, np.nan
        plates.append(ForcePlate(index=k + 1, plate_type=0, rate_hz=rate, times=st.times.copy(), f_W=f, p_WCp=p, free_moment=tq[:, 2],
                                 corners_W=np.full((4, 3), np.nan), f_W_resampled=fr, p_WCp_resampled=pr, free_moment_resampled=tr,
                                 threshold_n=threshold_n, baseline_W=baseline))
    return plates


def trial_with_storage_plates(trial: Trial, storage: Storage | str | os.PathLike, *, threshold_n: float = 20.0) -> Trial:
    """The trial with the force plates of an OpenSim GRF storage (``gaitopt run --forces``), resampled onto its frames.

    The plates' native samples are cut to the trial's frames, as :meth:`Trial.window` cuts a trial's own plates: a
    trial cut with ``--time-range`` gets no plate load, contact or event from outside its range.  A trial that has
    plates of its own (a C3D) gets the storage's instead, with a warning naming both files.  The
    storage's vectors are rotated to world as a TRC trial's markers were (its ``provenance.R_WL``: the GRF file is in
    its markers' frame), else from OpenSim's ground (y up).

    Parameters
    ----------
    trial : Trial
    storage : Storage or path
        The GRF storage (:func:`plates_from_storage`; its time span checked against the trial's frames there).
    threshold_n : float, keyword-only
        Vertical force below which the CoP is undefined, N (default 20 N).

    Returns
    -------
    Trial

    Raises
    ------
    gaitopt.errors.InputFileError
        As :func:`plates_from_storage`.
    """
    from dataclasses import replace

    from gaitopt.io.trial import source_name

    name = source_name(trial)
    # A GRF file is in its markers' ground frame (OpenSim's rule for a TRC and its GRF .mot): a TRC read with another
    # vertical axis than OpenSim's y (gaitopt convert --frame world/lab writes z up) rotates its plates the same way.
    # A C3D's own lab frame says nothing of an OpenSim file given for it, which keeps OpenSim's ground.
    prov = getattr(trial, "provenance", None)
    R_WG = prov.R_WL if prov is not None and str(prov.source).lower().endswith(".trc") else None
    plates = plates_from_storage(storage, R_WG=R_WG, threshold_n=threshold_n, times=trial.times, times_source=name)
    if trial.forceplates:
        src = storage.name if isinstance(storage, Storage) else storage
        warnings.warn(f"{name}: its own {len(trial.forceplates)} force plate(s) are replaced by the {len(plates)} of {src} "
                      "(--forces); leave out --forces to use the trial's plates", stacklevel=2)
    # to the end of the last frame's interval, as a C3D's analog samples run (ratio - 1 of them after its last frame)
    t = np.asarray(trial.times, float)
    dt = 1.0 / float(trial.rate_hz) if trial.rate_hz else 0.0
    return replace(trial, forceplates=tuple(fp.native_between(t[0], t[-1] + 0.999 * dt) for fp in plates))
