"""C3D reader (through ezc3d, isolated in a child process) producing a world-frame :class:`Trial`.

What :func:`read_c3d` does, in order:

1. **Structure check** in pure Python (:mod:`gaitopt._c3d_check`): empty, truncated, MIPS and
   structurally corrupt files get a clean error before ezc3d sees them.
2. **ezc3d in a child process** (``isolate=True``, the default), with a memory limit and a timeout.
   Measured on 400 deterministic mutations of ``pc_real.c3d``: ezc3d 1.7 without
   ``ignore_bad_formatting`` (never used here) still segfaulted on one and hung on another, so a
   corrupt file must not be parsed inside the user's interpreter. The child costs about 0.1 s.
   If force-platform extraction fails, the file is re-read without it: markers load and a
   warning names the parameter ezc3d complained about.
3. **Markers**: ``POINT:UNITS`` (mm, cm, m; inferred from the size of the marker cloud when the
   parameter is missing, or, in a file with plates and no markers, from the plates' size:
   :func:`_unit_from_plate_span`; a warning says which) to metres; residual < 0, NaN and exact ``(0, 0, 0)`` samples become NaN;
   labels are stripped of the subject prefix, made unique (``LABEL``, ``LABEL_2``) with a
   warning; points listed in ``POINT:ANGLES/FORCES/MOMENTS/POWERS/SCALARS/REACTIONS`` are model
   outputs, not markers (kept in ``Trial.model_outputs``). Time of frame k is
   ``(first_frame - 1 + k) / rate`` (C3D frames are 1-based).
4. **Lab axes**: the vertical is the axis of the plates' normals (from their corners) or, without
   plates, the axis along which the marker cloud is tallest; its sign puts the markers above the
   floor (plate surface, else the lab origin). The walking direction is the horizontal axis of the
   markers' net displacement (over-ground) or, when the subject stays in place (treadmill), the
   axis along which the lowest markers (feet) move most, signed by the skew of their velocity
   (swing is fast and forward). Both can be overridden.
5. **Plates** (types 1-4 through ezc3d's extraction): force and moment about the plate centre are
   put in reaction convention (the force on the subject points up when loaded, decided from the
   sample of largest vertical magnitude); an unloaded baseline is removed per plate when the plate
   reads a non-zero offset while unloaded (rule in :func:`gaitopt.io._plates.unloaded_baseline`); CoP and free moment
   about the vertical are computed from the wrench, NaN/0 below ``cop_threshold_n``; the wrench is
   resampled to the marker times with an anti-aliasing filter (:func:`gaitopt.signal.resample`)
   and CoP/free moment recomputed from the resampled wrench.
6. **Events** from the ``EVENT`` group (contexts Left/Right, labels Foot Strike/Foot Off), subject
   mass and height from ``PROCESSING:Bodymass/Height``, ``SUBJECTS``/``SUBJECT``.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

from gaitopt import _c3d_spawn
from gaitopt.errors import InputFileError, UnsupportedFileError
from gaitopt.frames import apply_rotation, rotation_to_world
from gaitopt._c3d_check import check_c3d_structure, integer_analog_offsets
from gaitopt.io._c3d_child import _extract, plate_rotation
from gaitopt.io.files import check_readable
from gaitopt.io._plates import baseline_to_remove
from gaitopt.io._markers import cloud_extent, detect_lab_axes, merge_duplicate_labels, repair_labels, warn_all_missing
from gaitopt.io.trial import Event, ForcePlate, Provenance, Subject, Trial
from gaitopt.signal import resample, true_runs

__all__ = ["read_c3d", "detect_lab_axes"]

_CHILD = Path(__file__).with_name("_c3d_child.py")
_LEN = {"mm": 1e-3, "m": 1.0, "cm": 1e-2, "dm": 0.1, "in": 0.0254, "inch": 0.0254, "inches": 0.0254}
_MODEL_KINDS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS")


# --------------------------------------------------------------------------------------------
# Raw reading (child process)
# --------------------------------------------------------------------------------------------


def _clean_msg(msg: str) -> str:
    msg = msg.replace("If you want to ignore this error, set ignoreBadFormatting to true", "")
    msg = msg.replace(": iostream error", "").replace("\n", " ").strip()
    return msg.rstrip(". ") or "unknown error"


def _raw_error(path: Path, kind: str, msg: str) -> InputFileError:
    m = _clean_msg(msg)
    if "MIPS" in m:
        return UnsupportedFileError(
            f"{path}: unsupported processor type MIPS (SGI) C3D; convert it to Intel format and try again"
        )
    if kind == "MemoryError" or "bad_alloc" in m or "length_error" in kind or "out of memory" in m:
        return InputFileError(f"{path}: corrupt C3D file: it declares more data than can be read ({m}); "
                              "re-export it from the capture software")
    if "OFFSET" in m or "SCALE" in m or "parameter" in m.lower():
        return InputFileError(f"{path}: C3D parameter problem, ezc3d says: {m}; fix that parameter "
                              "(e.g. in Mokka) or re-export the file")
    return InputFileError(f"{path}: cannot read this C3D file, ezc3d says: {m}; the file is probably corrupt "
                          "or non-standard: re-export it from the capture software")


def _read_raw(path: Path, *, isolate: bool, timeout_s: float | None) -> dict:
    """ezc3d's reading of ``path`` (:func:`_read_raw_once`); a file whose ``ANALOG:OFFSET`` is stored as floats, which
    ezc3d refuses, is read from a copy with them as the integers they hold (:func:`gaitopt._c3d_check.integer_analog_offsets`),
    its ``parameter_note`` saying so."""
    try:
        return _read_raw_once(path, isolate=isolate, timeout_s=timeout_s)
    except InputFileError as e:
        if "OFFSET parameter is not an INT" not in str(e):
            raise
        data = path.read_bytes()
        fixed = integer_analog_offsets(data, check_c3d_structure(path, data))
        if fixed is None:
            raise
        import tempfile

        # ezc3d reads files, not bytes: the patched copy in a folder of its own, removed once read
        with tempfile.TemporaryDirectory(prefix="gaitopt_c3d_offset_") as d:
            copy = Path(d) / path.name
            copy.write_bytes(fixed[0])
            raw = _read_raw_once(copy, isolate=isolate, timeout_s=timeout_s)
        return {**raw, "parameter_note": fixed[1]}


def _read_raw_once(path: Path, *, isolate: bool, timeout_s: float | None, _retried: bool = False) -> dict:
    size = path.stat().st_size
    if not isolate:
        try:
            return _extract(str(path))
        except Exception as e:  # noqa: BLE001 - ezc3d raises bare RuntimeError/OSError/ValueError
            raise _raw_error(path, type(e).__name__, str(e)) from None

    timeout = timeout_s if timeout_s is not None else _c3d_spawn.limits(size)[0]
    default = Path(_CHILD).resolve() == Path(_c3d_spawn.CHILD).resolve()
    if default and _c3d_spawn.serving():
        # a batch worker's long-lived reader child; a file it did not read cleanly is read again by a
        # child of its own below (same errors as without it), except a timeout, which is final
        result = _c3d_spawn.read_served(path, timeout)
        if isinstance(result, dict) and "ok" in result:
            return result["ok"]
        if result == ("timeout", None):
            raise InputFileError(
                f"{path}: reading this C3D file took more than {timeout:.0f} s and was stopped; the file is "
                "probably corrupt (pass timeout_s= to allow longer)"
            )
    # a child the command line started early (gaitopt.cli.start_reading_c3d), else a new one
    started = (_c3d_spawn.take(path) if default and not _retried else None) or _c3d_spawn.spawn(path, script=_CHILD)
    proc, _, out = started
    try:
        try:
            _, stderr = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise InputFileError(
                f"{path}: reading this C3D file took more than {timeout:.0f} s and was stopped; the file is "
                "probably corrupt (pass timeout_s= to allow longer)"
            ) from None
        if proc.returncode < 0:
            raise InputFileError(
                f"{path}: the C3D reader (ezc3d) crashed on this file (signal {-proc.returncode}); the file is "
                "corrupt or non-standard: re-export it from the capture software"
            )
        if proc.returncode != 0 or not os.path.exists(out):
            tail = stderr.decode("utf-8", "replace").strip().splitlines()[-1:] or ["no message"]
            raise InputFileError(f"{path}: the C3D reader failed (exit {proc.returncode}): {tail[0]}")
        with open(out, "rb") as f:
            result = pickle.load(f)  # written by our own child process
    finally:
        _c3d_spawn.discard(started)
    if "error" in result and result["error"] in ("ImportError", "ModuleNotFoundError"):
        # the reader's own environment failed (seen once, not reproduced, with two runs starting together), not the
        # file: read it once more in a new child, and if that fails too, say what failed
        if not _retried:
            return _read_raw_once(path, isolate=isolate, timeout_s=timeout_s, _retried=True)
        raise InputFileError(f"{path}: not read: the C3D reader's child process could not import its reader ({result['message']}), "
                             "twice; check that ezc3d is installed for this Python (python -m pip install ezc3d)")
    if "error" in result:
        raise _raw_error(path, result["error"], result["message"])
    return result["ok"]


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------


def _p(params: dict, group: str, name: str, default=None):
    g = params.get(group)
    if g is None:
        return default
    v = g.get(name)
    return default if v is None else v


def _first_num(v, default=None):
    try:
        a = np.asarray(v, dtype=float).ravel()
    except (TypeError, ValueError):
        return default
    return float(a[0]) if a.size else default


def _strings(v) -> list[str]:
    if v is None:
        return []
    if isinstance(v, str):
        return [v]
    return [str(s) for s in np.asarray(v, dtype=object).ravel(order="F")] if not isinstance(v, list) else [str(s) for s in v]


def _labels(params: dict, n: int) -> list[str]:
    labels = _strings(_p(params, "POINT", "LABELS"))
    k = 2
    while len(labels) < n and _p(params, "POINT", f"LABELS{k}") is not None:
        labels += _strings(_p(params, "POINT", f"LABELS{k}"))
        k += 1
    labels = [s.strip() for s in labels[:n]]
    labels += [""] * (n - len(labels))
    return [s if s else f"unlabeled_{i + 1}" for i, s in enumerate(labels)]


# --------------------------------------------------------------------------------------------
# Plates
# --------------------------------------------------------------------------------------------


def _firm_load_n(threshold_n: float) -> float:
    """A firm load on a plate, N: the load whose CoP the plate checks judge (5 × the CoP threshold, at least 100 N)."""
    return max(5.0 * threshold_n, 100.0)


def _cop_outside_fraction(p, firm, corners, c, n_up) -> float:
    """Fraction of the firmly loaded samples whose CoP lies outside the plate outline by more than 5 cm."""
    e1 = corners[0] - corners[1]
    e1 = e1 / np.linalg.norm(e1)
    e2 = np.cross(n_up, e1)
    E = np.column_stack([e1, e2])
    half = np.abs((corners - c) @ E).max(axis=0)
    with np.errstate(invalid="ignore"):
        out = (np.abs((p[firm] - c) @ E) > half + 0.05).any(axis=1) | ~np.isfinite(p[firm]).all(axis=1)
    return float(np.mean(out))


#: A plate's CoP this many plate half-diagonals from its centre (median over the firmly loaded samples) is not a misplaced
#: plate or a foot beside it (those put it tens of cm off) but moments read 1000 times too large: N·mm channels in a
#: file whose points are in metres (its points rescaled, its analog channels not).  Between the two: a factor of 100.
MOMENT_UNITS_OFF_PLATE = 100.0


def _moment_units_from_cop(F, M, pf, corners, c, n_up, scale_len, threshold_n, idx, path, notes):
    """The plate's moment about its centre, its channels read in N·mm when the CoP says the file's unit is 1000× off.

    C3D moment channels are in the force unit times the point unit (``POINT:UNITS``); a file whose points were rescaled
    to metres without its moment channels (still N·mm) puts every CoP tens of metres off the plate.  The CoP of a firm
    load lies on the plate (physics, not a tolerance of this reader): when, with the file's unit, the CoP's median
    distance from the plate centre is more than :data:`MOMENT_UNITS_OFF_PLATE` plate half-diagonals, and with the
    channels read in N·mm at most 1 % of the firmly loaded samples fall 5 cm outside the plate, they are read in N·mm,
    with a warning.  (The reverse, moments 1000× too small, puts the CoP at the plate centre, which no check on its
    place can tell from a foot there; it is not corrected.)  Only the channels' part of the moment is rescaled: the
    transducer-origin term ``F × ORIGIN`` is in the point unit already.
    """
    firm = (F @ n_up) > _firm_load_n(threshold_n)
    if firm.sum() < 10:
        return M
    p1 = _cop_free_moment(F, M, c, n_up, threshold_n)[0]
    half = float(np.max(np.linalg.norm(corners - c, axis=1)))
    off = float(np.median(np.linalg.norm(p1[firm] - c, axis=1)))
    if not off > MOMENT_UNITS_OFF_PLATE * half:
        return M
    R = plate_rotation(np.asarray(pf["corners"], dtype=float).T)  # the axes the child moved the moment to (its origin's)
    o = np.asarray(pf.get("origin", np.zeros(3)), dtype=float).ravel()[:3]
    if o.shape != (3,) or not np.isfinite(o).all():
        return M
    FxO = np.cross(F, R @ o * scale_len)  # the origin's part of M (the channels' moment is M - FxO)
    Mk = 1e-3 * (M - FxO) + FxO
    if _cop_outside_fraction(_cop_free_moment(F, Mk, c, n_up, threshold_n)[0], firm, corners, c, n_up) > 0.01:
        return M
    unit = str(pf.get("unit_moment", "")).strip() or "the point unit"
    warnings.warn(f"{path}: force plate {idx}: with its moment channels in {unit} (the force unit × POINT:UNITS) the CoP of "
                  f"its loads lies {off:.0f} m from the plate's centre (median), with them in N·mm on the plate: read in N·mm; "
                  "fix the file's units (its points were probably rescaled without its analog channels)", stacklevel=4)
    notes.append(f"plate {idx}: moment channels read in N·mm (in {unit} the CoP lies {off:.0f} m off the plate)")
    return Mk


def _cop_free_moment(f: np.ndarray, m: np.ndarray, c: np.ndarray, n_up: np.ndarray, threshold_n: float):
    """CoP and free moment from a wrench (f, m about c) on a plane through c with normal n_up."""
    fn = f @ n_up
    loaded = fn > threshold_n
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.cross(n_up, m) / fn[:, None]
    r[~loaded] = np.nan
    p = c + r
    tau = np.einsum("ij,j->i", m - np.cross(np.nan_to_num(r), f), n_up)
    tau[~loaded] = 0.0
    return p, tau, loaded


def _param_corners(params: dict, scale: float) -> list:
    """Plate corners (4, 3) in the lab frame (m) from FORCE_PLATFORM:CORNERS, whatever the analog data."""
    n = int(_first_num(_p(params, "FORCE_PLATFORM", "USED"), 0) or 0)
    try:
        c = np.asarray(_p(params, "FORCE_PLATFORM", "CORNERS", []), dtype=float)
    except (TypeError, ValueError):
        return []
    if c.size < 12 or n <= 0:
        return []
    c = c.reshape(-1, order="F")
    out = []
    for i in range(min(n, c.size // 12)):
        k = c[12 * i:12 * (i + 1)].reshape(4, 3) * scale
        if np.isfinite(k).all() and np.linalg.norm(np.cross(k[0] - k[1], k[0] - k[3])) > 1e-8:
            out.append(k)
    return out


def _corner_span(params: dict) -> float | None:
    """Largest corner-to-corner distance of any plate in FORCE_PLATFORM:CORNERS, in file units (None if none)."""
    n = int(_first_num(_p(params, "FORCE_PLATFORM", "USED"), 0) or 0)
    try:
        c = np.asarray(_p(params, "FORCE_PLATFORM", "CORNERS", []), dtype=float).reshape(-1, order="F")
    except (TypeError, ValueError):
        return None
    spans = []
    for i in range(min(n, c.size // 12)):
        k = c[12 * i:12 * (i + 1)].reshape(4, 3)
        if np.isfinite(k).all():
            d = float(np.max(np.linalg.norm(k[:, None] - k[None], axis=2)))
            if d > 0:
                spans.append(d)
    return max(spans) if spans else None


def _unit_from_plate_span(span: float) -> tuple:
    """Length unit of a C3D without POINT:UNITS and without markers, from the plates' size.

    A force plate or an instrumented treadmill belt measures 0.3-2.5 m a side, so its corner-to-corner
    span is about 0.42-2.6 m: 420-2600 in mm, 42-260 in cm, 0.42-2.6 in m.  The ranges do not overlap;
    the cuts are put between them (above 300: mm; above 10: cm; else m).

    Returns
    -------
    (float, str)
        Metres per file unit and a phrase for the warning.
    """
    if span > 300:
        return 1e-3, f"inferred mm from the force plates' size ({span:.0f} corner to corner)"
    if span > 10:
        return 1e-2, f"inferred cm from the force plates' size ({span:.1f} corner to corner)"
    return 1.0, f"inferred m from the force plates' size ({span:.2f} corner to corner)"


#: Shortest run of one exact value at a channel's extreme, while its plate is loaded, read as saturation: 20 ms.  A
#: working channel passes its peak in a few ms within one ADC step (gait's vertical force curves by about 1e5 N/s² at
#: its peaks: one 0.5 N step lasts about 3 ms there); an amplifier or converter at its limit holds the value as long as
#: the load exceeds it (tens to hundreds of ms).
CLIPPED_RUN_S = 0.02


def _channel_faults(channels, labels, loaded: np.ndarray, rate_hz: float, t0: float) -> list:
    """What a plate's own analog channels (N, k) show that no working channel can: a channel that reads one exact value
    over every loaded sample (dead, unplugged, or zeroed in the file), or one held at its extreme for at least
    :data:`CLIPPED_RUN_S` while loaded (saturated).  ``loaded`` (N,) the samples the plate's force exceeds
    ``max(5 × threshold, 100 N)``, from all its channels (a dead vertical channel leaves the horizontal ones).
    Returns one sentence per fault (its first clause, up to ':', names it)."""
    if channels is None or labels is None:
        return []
    ch = np.asarray(channels, dtype=float)
    if ch.ndim != 2 or ch.shape[0] != len(loaded) or int(loaded.sum()) < max(10, int(0.05 * rate_hz)):
        return []
    idx = np.flatnonzero(loaded)
    span = f"{t0 + idx[0] / rate_hz:.2f}-{t0 + idx[-1] / rate_hz:.2f} s"
    out = []
    for k in range(ch.shape[1]):
        x = ch[loaded, k]
        name = labels[k] if k < len(labels) else f"channel {k + 1}"
        if not np.isfinite(x).all():
            continue
        if np.ptp(x) == 0.0:
            out.append(f"analog channel {name} reads a constant ({x[0]:g}) over all {len(x)} loaded samples ({span}): "
                       "a dead or unplugged channel, or one zeroed in the file; this plate's forces, CoP and moments "
                       "are wrong (check the amplifier and cables, or export the trial again)")
            continue
        for ext, word in ((x.max(), "largest"), (x.min(), "smallest")):
            if ext == 0.0:
                continue
            n = max((b - a for a, b in true_runs(loaded & (ch[:, k] == ext))), default=0)
            if n >= max(5, CLIPPED_RUN_S * rate_hz):
                out.append(f"analog channel {name} holds its {word} value ({ext:g}) for {1e3 * n / rate_hz:.0f} ms while "
                           f"the plate is loaded ({span}): the amplifier or converter saturated (clipped), so this "
                           "plate's load is cut off there (re-record with a lower amplifier gain or range)")
                break
    return out


def _plates(raw: dict, params: dict, *, scale_len: float, t0: float, analog_rate: float, times: np.ndarray,
            R_WL: np.ndarray, up_L: np.ndarray, threshold_n: float, remove_baseline: bool, path: Path,
            notes: list) -> tuple:
    types = [int(x) for x in np.asarray(_p(params, "FORCE_PLATFORM", "TYPE", []), dtype=float).ravel()]
    poly = _p(params, "FORCE_PLATFORM", "FPCOPPOLY")
    out = []
    # One sign for the whole file (one lab, one convention): the sample of largest vertical magnitude
    # over all plates is a loaded one, and the force on the subject then points up.
    peak, sgn = 0.0, 1.0
    for pf in raw["platforms"]:
        F = np.asarray(pf["force"], dtype=float).T
        if F.shape[0] and np.isfinite(F).all():
            v = F @ up_L
            k = int(np.argmax(np.abs(v)))
            if abs(v[k]) > abs(peak):
                peak = float(v[k])
    if peak < -5 * threshold_n:
        sgn = -1.0
        notes.append("plate forces sign flipped to reaction convention (the loaded force points up)")
    for i, pf in enumerate(raw["platforms"]):
        idx = i + 1
        F = np.asarray(pf["force"], dtype=float).T
        M = np.asarray(pf["moment"], dtype=float).T
        if F.shape[0] == 0:
            warnings.warn(f"{path}: force plate {idx} has no analog samples (FORCE_PLATFORM/ANALOG parameters "
                          "list no channels for it); plate skipped", stacklevel=3)
            continue
        corners = np.asarray(pf["corners"], dtype=float).T * scale_len  # (4, 3)
        if corners.shape != (4, 3) or not np.isfinite(corners).all() or \
                np.linalg.norm(np.cross(corners[0] - corners[1], corners[0] - corners[3])) < 1e-8:
            warnings.warn(f"{path}: force plate {idx} has no usable FORCE_PLATFORM:CORNERS; plate skipped",
                          stacklevel=3)
            continue
        if not np.isfinite(F).all() or not np.isfinite(M).all():
            warnings.warn(f"{path}: force plate {idx} gives non-finite forces; plate skipped", stacklevel=3)
            continue
        ptype = types[i] if i < len(types) else 0
        funit = str(pf.get("unit_force", "N")).strip() or "N"
        fscale = {"N": 1.0, "kN": 1e3, "n": 1.0}.get(funit)
        if fscale is None:
            warnings.warn(f"{path}: FORCE_PLATFORM:UNITS {funit!r} not recognised; assuming N", stacklevel=3)
            fscale = 1.0
        c = corners.mean(axis=0)
        nrm = np.cross(corners[0] - corners[1], corners[0] - corners[3])
        n_up = nrm / np.linalg.norm(nrm)
        if n_up @ up_L < 0:
            n_up = -n_up
        F = F * fscale
        if ptype == 1:
            cop = np.asarray(pf["center_of_pressure"], dtype=float).T * scale_len
            tz = np.asarray(pf["Tz"], dtype=float).T * fscale * scale_len
            M = np.cross(cop - c, F) + (tz @ n_up)[:, None] * n_up
        else:
            M = M * fscale * scale_len
        if ptype == 3 and poly is not None and np.any(np.asarray(poly, dtype=float) != 0):
            notes.append(f"plate {idx}: FORCE_PLATFORM:FPCOPPOLY CoP correction not applied")
        F, M = sgn * F, sgn * M
        if ptype in (2, 4):
            M = _moment_units_from_cop(F, M, pf, corners, c, n_up, scale_len, threshold_n, idx, path, notes)
        baseline = None
        if remove_baseline:
            found = baseline_to_remove(F, up_L, analog_rate, threshold_n)
            if found is not None:
                unl, bf = found
                baseline = np.concatenate([bf, np.median(M[unl], axis=0)])
                F = F - baseline[:3]
                M = M - baseline[3:]
                notes.append(f"plate {idx}: unloaded baseline removed (force {np.round(bf, 1).tolist()} N, "
                             f"from {int(unl.sum())} unloaded samples)")
        p, tau, _ = _cop_free_moment(F, M, c, n_up, threshold_n)
        firm_n = _firm_load_n(threshold_n)
        firm = (F @ n_up) > firm_n
        if firm.sum() >= 10:
            # plate-frame check: CoP within the plate outline (+5 cm) while firmly loaded
            out_frac = _cop_outside_fraction(p, firm, corners, c, n_up)
            if out_frac > 0.1:
                warnings.warn(f"{path}: the CoP of force plate {idx} falls outside the plate in {100 * out_frac:.0f} % "
                              "of its loaded samples; check FORCE_PLATFORM:ORIGIN/CORNERS and the moment units",
                              stacklevel=3)
                notes.append(f"plate {idx}: CoP outside the plate in {100 * out_frac:.0f} % of loaded samples")
        for text in _channel_faults(pf.get("channels"), pf.get("channel_labels"), np.linalg.norm(F, axis=1) > firm_n,
                                    analog_rate, t0):
            warnings.warn(f"{path}: force plate {idx}: {text}", stacklevel=3)
            notes.append(f"plate {idx}: {text.split(':')[0]}")
        ta = t0 + np.arange(F.shape[0]) / analog_rate
        # resample the wrench (linear, smooth) and recompute CoP at the marker times
        W = resample(np.column_stack([F, M]), analog_rate, times, t0=t0)
        Fr, Mr = W[:, :3], W[:, 3:]
        pr, taur, _ = _cop_free_moment(np.nan_to_num(Fr), np.nan_to_num(Mr), c, n_up, threshold_n)
        rot = lambda a: apply_rotation(R_WL, a)  # noqa: E731
        out.append(ForcePlate(
            index=idx, plate_type=ptype, rate_hz=float(analog_rate), times=ta, f_W=rot(F), p_WCp=rot(p),
            free_moment=tau, corners_W=rot(corners), f_W_resampled=rot(Fr), p_WCp_resampled=rot(pr),
            free_moment_resampled=taur, threshold_n=float(threshold_n),
            baseline_W=None if baseline is None else np.concatenate([rot(baseline[:3]), rot(baseline[3:])]),
            m_W=rot(M),
        ))
    return tuple(out)


# --------------------------------------------------------------------------------------------
# Events and subject
# --------------------------------------------------------------------------------------------


def _events(params: dict, notes: list) -> tuple:
    ev = params.get("EVENT")
    if not ev:
        return ()
    contexts = _strings(ev.get("CONTEXTS"))
    labels = _strings(ev.get("LABELS"))
    times = np.asarray(ev.get("TIMES", []), dtype=float)
    if times.ndim != 2 or times.shape[0] < 2:
        return ()
    n = min(len(contexts), len(labels), times.shape[1])
    used = _first_num(ev.get("USED"), n)
    n = min(n, int(used)) if used is not None else n
    out, skipped = [], 0
    for i in range(n):
        ctx, lab = contexts[i].strip().lower(), labels[i].strip().lower()
        side = "L" if ctx.startswith("l") else ("R" if ctx.startswith("r") else None)
        kind = "foot_strike" if ("strike" in lab or "contact" in lab) else ("foot_off" if "off" in lab else None)
        if side is None or kind is None:
            skipped += 1
            continue
        out.append(Event(time_s=float(60.0 * times[0, i] + times[1, i]), side=side, kind=kind))
    if skipped:
        notes.append(f"{skipped} EVENT entries that are not Left/Right foot strike/off ignored")
    return tuple(sorted(out, key=lambda e: e.time_s))


def _height_m(h):
    if h is None or not h > 0:
        return None
    if h > 300:
        return h / 1000.0  # mm (Plug-in Gait stores mm)
    if h > 3:
        return h / 100.0  # cm
    return h


def _subject(params: dict) -> Subject:
    mass = _first_num(_p(params, "PROCESSING", "Bodymass"))
    height = _first_num(_p(params, "PROCESSING", "Height"))
    names = _strings(_p(params, "SUBJECTS", "NAMES"))
    sub = params.get("SUBJECT", {})
    lower = {k.upper(): v for k, v in sub.items()}
    if not (mass and mass > 0):
        mass = _first_num(lower.get("WEIGHT")) or _first_num(lower.get("MASS"))
    if not (height and height > 0):
        height = _first_num(lower.get("HEIGHT"))
    name = names[0].strip() if names and names[0].strip() else None
    if name is None and lower.get("NAME") is not None:
        nm = _strings(lower.get("NAME"))
        name = nm[0].strip() if nm and nm[0].strip() else None
    return Subject(mass_kg=float(mass) if mass and mass > 0 else None, height_m=_height_m(height), name=name)


# --------------------------------------------------------------------------------------------
# Public reader
# --------------------------------------------------------------------------------------------


#: Median frame-to-frame marker speed (m/s, over markers and frames) above which a file's frames are taken to be misread:
#: a sprinter's body moves at about 10 m/s and a walking or running trial's median marker speed is 1-4 m/s.
MAX_MEDIAN_MARKER_SPEED = 10.0


def _median_marker_speed(p_WM: np.ndarray, rate_hz: float) -> float | None:
    """Median over markers and frames of the frame-to-frame marker speed, m/s (None with fewer than 2 frames or no data)."""
    if p_WM.shape[0] < 2 or p_WM.shape[1] == 0 or not rate_hz:
        return None
    d = np.linalg.norm(np.diff(p_WM, axis=0), axis=2)
    d = d[np.isfinite(d)]
    return float(np.median(d) * rate_hz) if d.size else None


def read_c3d(
    path: str | os.PathLike,
    *,
    vertical_axis: str | None = None,
    forward_axis: str | None = None,
    cop_threshold_n: float = 20.0,
    remove_baseline: bool = True,
    fix_swaps: bool = True,
    drop_misplaced: bool = True,
    isolate: bool = True,
    timeout_s: float | None = None,
) -> Trial:
    """Read a C3D file into a world-frame, SI :class:`Trial` (markers, plates, events, subject).

    Parameters
    ----------
    path : str or path-like
    vertical_axis : str, optional
        Lab axis pointing up (``"+z"``, ``"+y"``...). Default: detected (see module notes).
    forward_axis : str, optional
        Lab axis of the walking direction. Default: detected.
    cop_threshold_n : float
        Vertical force below which the CoP is NaN and the free moment 0 (default 20 N).
    remove_baseline : bool
        Remove each plate's unloaded offset when the data show one (default True).
    fix_swaps, drop_misplaced : bool
        The label repairs (:func:`gaitopt.io._markers.repair_labels`, each warned; default True): two markers' labels
        exchanged for some frames undone, pieces of a trajectory between gaps that are not where the marker's rigid
        neighbours put it read as missing.
    isolate : bool
        Parse with ezc3d in a child process (default True). False is faster by ~0.1 s but a corrupt
        file can then crash or hang the interpreter.
    timeout_s : float, optional
        Time limit of the child process, s (default 60 s + 2 s per MB).

    Returns
    -------
    Trial
        ``p_WM`` (T, M, 3) m; plates in N, m, N·m; times in s from frame 1 of the capture.

    Raises
    ------
    gaitopt.errors.UnsupportedFileError
        MIPS (SGI) files.
    gaitopt.errors.InputFileError
        Missing, empty, truncated, corrupt or zero-frame files.
    """
    path = check_readable(path, what="C3D file")
    if cop_threshold_n < 0:
        raise ValueError("cop_threshold_n must be >= 0")
    check_c3d_structure(path)
    raw = _read_raw(path, isolate=isolate, timeout_s=timeout_s)
    params = raw["parameters"]
    hdr = raw["header"]
    notes: list = []
    P = np.asarray(raw["points"], dtype=float)  # (3, M, T)
    res = np.asarray(raw["residuals"], dtype=float)
    M, T = P.shape[1], P.shape[2]
    rate = _first_num(_p(params, "POINT", "RATE")) or hdr["point_rate"]
    if T == 0:
        raise InputFileError(f"{path}: C3D file has 0 frames: nothing to read; check the export settings")
    if not rate or rate <= 0:
        raise InputFileError(f"{path}: C3D file has no valid POINT:RATE ({rate}); fix the parameter")
    # markers
    missing = ~np.isfinite(P).all(axis=0)
    if res.shape == (1, M, T):
        missing |= res[0] < 0
    zeros = (P == 0).all(axis=0) & ~missing
    if zeros.any():
        notes.append(f"{int(zeros.sum())} exact (0, 0, 0) point samples treated as missing")
    missing |= zeros
    p_LM = np.transpose(P, (2, 1, 0)).copy()  # (T, M, 3)
    p_LM[missing.T] = np.nan
    labels = _labels(params, M)
    uses_prefix = _first_num(_p(params, "SUBJECTS", "USES_PREFIXES"), 0)
    prefixes = [s for s in _strings(_p(params, "SUBJECTS", "LABEL_PREFIXES")) if s.strip()]
    if uses_prefix and prefixes:
        pre = prefixes[0]
        if any(lb.startswith(pre) for lb in labels):
            labels = [lb[len(pre):] if lb.startswith(pre) else lb for lb in labels]
            notes.append(f"subject prefix {pre!r} removed from labels")
    model_sets = {}
    for kind in _MODEL_KINDS:
        names = [s.strip() for s in _strings(_p(params, "POINT", kind))]
        if uses_prefix and prefixes:
            names = [s[len(prefixes[0]):] if s.startswith(prefixes[0]) else s for s in names]
        model_sets[kind.lower()] = set(s for s in names if s)
    is_model = [any(lb in s for s in model_sets.values()) for lb in labels]
    model_outputs: dict = {}
    for j, lb in enumerate(labels):
        if is_model[j]:
            kind = next(k for k, s in model_sets.items() if lb in s)
            model_outputs.setdefault(kind, {})[lb] = np.transpose(P[:, j, :]).copy()
    keep = [j for j in range(M) if not is_model[j]]
    p_LM = p_LM[:, keep, :]
    labels = [labels[j] for j in keep]
    # units
    units = _strings(_p(params, "POINT", "UNITS"))
    unit = units[0].strip().lower() if units and units[0].strip() else ""
    if unit in _LEN:
        scale = _LEN[unit]
    else:
        ext = cloud_extent(p_LM)
        span = _corner_span(params)
        if ext is None and span is not None:
            scale, how = _unit_from_plate_span(span)
        elif ext is None:
            scale, how = 1e-3, "assumed mm (no POINT:UNITS, no markers and no plate corners to judge)"
        elif ext > 100:
            scale, how = 1e-3, f"inferred mm from the marker cloud's size ({ext:.0f})"
        elif ext > 10:
            scale, how = 1e-2, f"inferred cm from the marker cloud's size ({ext:.1f})"
        else:
            scale, how = 1.0, f"inferred m from the marker cloud's size ({ext:.2f})"
        warnings.warn(f"{path}: POINT:UNITS is {unit or 'missing'}; {how}", stacklevel=2)
        notes.append(f"point units {how}")
        unit = {1e-3: "mm", 1e-2: "cm", 1.0: "m"}[scale]
    p_LM = p_LM * scale
    ext_m = cloud_extent(p_LM)
    if ext_m is not None and not 0.2 < ext_m < 5.0:
        warnings.warn(f"{path}: with POINT:UNITS {unit!r} the marker cloud is {ext_m:.3g} m across (median over "
                      "frames); check the units or the labelling", stacklevel=2)
        notes.append(f"marker cloud {ext_m:.3g} m across: units suspicious")
    labels, p_LM = merge_duplicate_labels(labels, p_LM, path)
    if raw.get("parameter_note"):
        warnings.warn(f"{path}: {raw['parameter_note']}; re-export the file to store them as the standard does", stacklevel=2)
        notes.append(raw["parameter_note"])
    if raw.get("layout_note"):
        warnings.warn(f"{path}: {raw['layout_note']}; force plates not loaded", stacklevel=2)
        notes.append(raw["layout_note"])
    # plates geometry first (for the axes)
    if raw.get("plate_error"):
        msg = _clean_msg(raw["plate_error"])
        param = next((w for w in msg.replace(",", " ").split() if w.startswith("FORCE_PLATFORM:")), "FORCE_PLATFORM")
        warnings.warn(f"{path}: force plates not loaded ({param} problem: {msg}); markers loaded without plates",
                      stacklevel=2)
        notes.append(f"force plates not loaded: {msg}")
    corners_L = _param_corners(params, scale)
    v_ax, f_ax, axis_notes = detect_lab_axes(p_LM, corners_L, vertical_axis=vertical_axis, forward_axis=forward_axis,
                                              marker_names=labels, source=str(path))
    notes.extend(axis_notes)
    R_WL = rotation_to_world(v_ax, f_ax)
    up_L = R_WL[2]
    first0 = int(hdr["first_frame"])  # ezc3d: 0-based index of the first frame
    t0 = first0 / rate
    times = t0 + np.arange(T) / rate
    analog_rate = _first_num(_p(params, "ANALOG", "RATE")) or hdr.get("analog_rate") or 0.0
    plates = ()
    n_samples = [np.asarray(pf["force"]).shape[-1] for pf in raw["platforms"]]
    if raw["platforms"] and (analog_rate <= 0 or max(n_samples) == 0):
        a_used = _first_num(_p(params, "ANALOG", "USED"), 0)
        warnings.warn(f"{path}: FORCE_PLATFORM lists {len(n_samples)} plates but the file has no analog samples "
                      f"(ANALOG:USED={a_used:.0f}, rate {analog_rate:g} Hz): no analog, plates not loaded", stacklevel=2)
        notes.append("force plates listed but no analog data")
    elif raw["platforms"]:
        plates = _plates(raw, params, scale_len=scale, t0=t0, analog_rate=analog_rate, times=times, R_WL=R_WL,
                         up_L=up_L, threshold_n=cop_threshold_n, remove_baseline=remove_baseline, path=path,
                         notes=notes)
    p_WM = apply_rotation(R_WL, p_LM)
    warn_all_missing(labels, p_WM, path)
    speed = _median_marker_speed(p_WM, rate)
    if speed is not None and speed > MAX_MEDIAN_MARKER_SPEED:
        warnings.warn(f"{path}: the markers move {speed:.3g} m/s from frame to frame (median over markers and frames), "
                      "faster than any part of a running person: the frames are probably misread; check the file in its "
                      "capture software or re-export it", stacklevel=2)
        notes.append(f"median marker speed {speed:.3g} m/s: frames suspicious")
    else:  # (misread frames jump everywhere: no swap or misplaced piece is told from them)
        p_WM, label_notes = repair_labels(labels, p_WM, times, path, fix_swaps=fix_swaps, drop_misplaced=drop_misplaced)
        notes.extend(label_notes)
    if p_WM.shape[1] == 0 and not plates:
        warnings.warn(f"{path}: no markers and no force plates in this file", stacklevel=2)
    funits = [pf.get("unit_force", "N") for pf in raw["platforms"]]
    return Trial(
        times=times,
        marker_names=tuple(labels),
        p_WM=p_WM,
        rate_hz=float(rate),
        forceplates=plates,
        events=_events(params, notes),
        subject=_subject(params),
        provenance=Provenance(
            source=str(path),
            units={"points": unit, "force": funits[0] if funits else "N",
                   "moment": (funits[0] if funits else "N") + unit},
            lab_vertical_axis=v_ax,
            R_WL=R_WL,
            notes=tuple(notes),
        ),
        model_outputs=model_outputs,
    )
