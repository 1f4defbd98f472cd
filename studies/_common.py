"""Small helpers shared by the study scripts (file writing, tables, statistics, OpenSim in a subprocess).

Nothing here computes a method: the methods are gaitopt's public functions.  These helpers only
select frames, score, tabulate and write files so that every study reports numbers the same way.
"""

from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

__all__ = [
    "OPENSIM_PYTHON",
    "atomic_csv",
    "atomic_png",
    "atomic_text",
    "md_table",
    "rms",
    "pearson",
    "uniform_times",
    "subset_loads",
    "longest_valid_window",
    "landmark_lengths",
    "opensim_python",
    "revision_source",
    "run_opensim",
    "shared_root",
]

OPENSIM_PYTHON = os.environ.get("GAITOPT_OPENSIM_PYTHON") or str(Path(sys.prefix).parent / "venv-osim" / "bin" / "python")
"""OpenSim's Python: ``$GAITOPT_OPENSIM_PYTHON``, else ``venv-osim`` next to this interpreter's venv (as the tests)."""
"""The separate Python in which OpenSim 4.6 is installed (never imported into gaitopt)."""


# ------------------------------------------------------------------------------------------ files
def atomic_text(path, text: str) -> Path:
    """Write text through a temporary file in the same folder, then rename (:func:`gaitopt.io.files.atomic_write_text`)."""
    from gaitopt.io.files import atomic_write_text

    return atomic_write_text(path, text, create_parents=True)


def atomic_csv(path, header, rows, *, float_format: str = ".6g") -> Path:
    """Write a CSV atomically; floats formatted with ``float_format``, None as an empty cell.

    Parameters
    ----------
    path : path-like
    header : sequence of str
    rows : iterable of sequences
    float_format : str, default ".6g"
        Format spec for float cells (6 significant digits by default).
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(list(header))
    for r in rows:
        w.writerow(["" if x is None else (format(x, float_format) if isinstance(x, (float, np.floating)) else x) for x in r])
    return atomic_text(path, buf.getvalue())


def atomic_png(fig, path, *, dpi: int = 90) -> Path:
    """Save a matplotlib figure atomically and close it."""
    import matplotlib.pyplot as plt

    from gaitopt.io.files import atomic_output

    path = Path(path)
    try:
        with atomic_output(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)
    return path


def md_table(header, rows) -> str:
    """A GitHub markdown table (cells converted with ``str``; ``|`` escaped)."""
    def cell(x):
        return str(x).replace("|", "\\|").replace("\n", " ")

    out = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(cell(x) for x in r) + " |" for r in rows]
    return "\n".join(out)


# ------------------------------------------------------------------------------------------ statistics
def rms(x) -> float:
    """Root mean square over the finite entries (NaN when there are none)."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def pearson(a, b) -> float:
    """Pearson r over the frames where both are finite (NaN with < 3 frames or a constant series)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.std(a[ok]) == 0 or np.std(b[ok]) == 0:
        return float("nan")
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


# ------------------------------------------------------------------------------------------ frames
def uniform_times(trial):
    """The trial on the uniform grid ``t0 + k / rate_hz`` when its time column is that grid up to print rounding.

    OpenSim TRC files print times with a few decimals (subject01: 0.000, 0.017, 0.033, ... at 60 Hz),
    which whole-trial methods that assume a uniform step reject.  The grid is accepted when every
    time lies within a quarter of a sample of it (no dropped or repeated frames).

    Parameters
    ----------
    trial : gaitopt.io.trial.Trial

    Returns
    -------
    trial : Trial
        Same data, ``times`` replaced by the grid (or the input unchanged).
    max_shift_s : float
        Largest change of a time stamp, s.

    Raises
    ------
    ValueError
        The times are not a uniform grid at ``trial.rate_hz`` (gaps, jitter larger than a quarter sample).
    """
    t = np.asarray(trial.times, float)
    grid = t[0] + np.arange(len(t)) / float(trial.rate_hz)
    shift = float(np.max(np.abs(grid - t))) if len(t) else 0.0
    if shift > 0.25 / float(trial.rate_hz):
        raise ValueError(f"times are not a uniform {trial.rate_hz:g} Hz grid (largest deviation {shift * 1e3:.1f} ms)")
    return (replace(trial, times=grid), shift) if shift > 0 else (trial, 0.0)


def subset_loads(loads, index):
    """ContactLoads restricted to some frames (``index``: bool mask or integer indices over ``loads.times``)."""
    idx = np.asarray(index)
    return replace(loads, times=loads.times[idx], f_W=loads.f_W[idx], p_WCp=loads.p_WCp[idx], free_moment=loads.free_moment[idx],
                   in_contact=loads.in_contact[idx], unmatched_W=None if loads.unmatched_W is None else loads.unmatched_W[idx])


def longest_valid_window(jc, names, *, max_gap_s: float = 0.1, min_frames: int = 10):
    """Fill short landmark gaps (:func:`gaitopt.signal.fill_gaps`) and find the longest run of complete frames.

    Parameters
    ----------
    jc : gaitopt.baseline.thesis.joint_centres.JointCentres
    names : sequence of str
        Landmarks that must all be visible.
    max_gap_s : float
        Longest gap filled, s (default 0.1 s, as the baseline's own default).
    min_frames : int

    Returns
    -------
    jc : JointCentres
        With short gaps filled.
    window : slice
        Frames of the longest run in which every named landmark is finite.

    Raises
    ------
    gaitopt.errors.MissingDataError
        Fewer than ``min_frames`` such frames.
    """
    from gaitopt.errors import MissingDataError
    from gaitopt.signal import fill_gaps, true_runs

    p = fill_gaps(np.array(jc.p_WJ, float), jc.times, max_gap_s=max_gap_s)
    jc2 = replace(jc, p_WJ=p)
    ok = np.ones(len(jc.times), bool)
    for n in names:
        ok &= np.all(np.isfinite(jc2[n]), axis=1)
    n_ok = int(ok.sum())
    if n_ok < min_frames:
        raise MissingDataError(f"only {n_ok} frames in which every landmark ({', '.join(names)}) is visible; need {min_frames}")
    a, b = max(true_runs(ok), key=lambda r: r[1] - r[0])  # the first of the longest runs
    return jc2, slice(a, b)


def landmark_lengths(jc, window) -> dict:
    """Segment lengths measured between landmarks (median over the window, both legs averaged), m.

    Keys as :func:`gaitopt.baseline.thesis.segments.scaled_segments` takes them: ``thigh`` (hip-knee),
    ``shank`` (knee-ankle), ``foot`` (ankle-forefoot, the D-H foot link), ``foot_ankle_to_com``
    (ankle to the ankle-heel-forefoot centroid) and, when a trunk landmark exists, ``hip_to_shoulder``.
    """
    def med(a, b):
        return float(np.nanmedian(np.linalg.norm(jc[a][window] - jc[b][window], axis=1)))

    L = {
        "thigh": 0.5 * (med("hip_r", "knee_r") + med("hip_l", "knee_l")),
        "shank": 0.5 * (med("knee_r", "ankle_r") + med("knee_l", "ankle_l")),
        "foot": 0.5 * (med("ankle_r", "forefoot_r") + med("ankle_l", "forefoot_l")),
    }
    c = []
    for s in ("r", "l"):
        cen = (jc[f"ankle_{s}"] + jc[f"heel_{s}"] + jc[f"forefoot_{s}"])[window] / 3.0
        c.append(np.nanmedian(np.linalg.norm(jc[f"ankle_{s}"][window] - cen, axis=1)))
    L["foot_ankle_to_com"] = float(np.mean(c))
    if jc.has("trunk") and np.all(np.isfinite(jc["trunk"][window])):
        pel = 0.5 * (jc["hip_r"] + jc["hip_l"])[window]
        L["hip_to_shoulder"] = float(np.nanmedian(np.linalg.norm(jc["trunk"][window] - pel, axis=1)))
    return L


# ------------------------------------------------------------------------------------------ data and revisions
def shared_root() -> Path:
    """The shared data folder (``$GAITOPT_SHARED_DATA``, else ``../shared/data`` beside the checkout); exits when absent."""
    root = Path(os.environ.get("GAITOPT_SHARED_DATA") or Path(__file__).resolve().parents[1].parent / "shared" / "data")
    if not root.is_dir():
        sys.exit(f"shared data not found at {root} (set GAITOPT_SHARED_DATA)")
    return root


def revision_source(rev: str, dest: Path) -> Path:
    """gaitopt's package at git revision ``rev`` of this checkout, extracted under ``dest`` (``git archive``; emptied
    first): put ``dest`` on ``PYTHONPATH`` to run that revision beside this tree."""
    import shutil

    repo = Path(__file__).resolve().parents[1]
    shutil.rmtree(dest, ignore_errors=True)
    dest.mkdir(parents=True)
    arch = subprocess.run(["git", "-C", str(repo), "archive", rev, "gaitopt"], capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=arch, check=True)
    return dest


# ------------------------------------------------------------------------------------------ OpenSim
def opensim_python() -> str | None:
    """Path of the OpenSim Python when it exists and imports opensim, else None."""
    if not Path(OPENSIM_PYTHON).exists():
        return None
    r = subprocess.run([OPENSIM_PYTHON, "-c", "import opensim"], capture_output=True, text=True)
    return OPENSIM_PYTHON if r.returncode == 0 else None


_OSIM_TOOL = r"""
import json, sys, time
import opensim as osim
kind, setup, out_dir, coords = sys.argv[1:5]
try:
    osim.Logger.setLevelString("warn")
except Exception:
    pass
t0 = time.perf_counter()
if kind == "ik":
    tool = osim.InverseKinematicsTool(setup)
    tool.setResultsDir(out_dir)
    tool.setOutputMotionFileName(out_dir + "/opensim_ik.mot")
else:
    tool = osim.InverseDynamicsTool(setup)
    tool.setResultsDir(out_dir)
    tool.setOutputGenForceFileName("opensim_id.sto")
    if coords:
        tool.setCoordinatesFileName(coords)
t1 = time.perf_counter()
ok = tool.run()
t2 = time.perf_counter()
print("JSON" + json.dumps({"ok": bool(ok), "construct_s": t1 - t0, "run_s": t2 - t1}))
"""


def run_opensim(kind: str, setup, out_dir, *, coordinates=None) -> dict:
    """Run OpenSim 4.6's IK or ID tool on a setup file, unchanged except for its output folder, in a subprocess.

    Parameters
    ----------
    kind : {"ik", "id"}
    setup : path-like
        The setup ``.xml`` (relative paths in it resolve from its folder, where the tool runs).
    out_dir : path-like
        Where OpenSim writes (``opensim_ik.mot`` / ``opensim_id.sto``).
    coordinates : path-like, optional
        ID only: coordinates file replacing the setup's ``<coordinates_file>``.

    Returns
    -------
    dict
        ``run_s`` (``tool.run()``: the tool loads the model, reads its inputs, solves, writes),
        ``process_s`` (whole subprocess incl. ``import opensim``), ``output`` path; or ``error``.
    """
    py = opensim_python()
    if py is None:
        return {"error": f"OpenSim 4.6 Python not found at {OPENSIM_PYTHON} (set GAITOPT_OPENSIM_PYTHON)"}
    setup = Path(setup)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    p = subprocess.run([py, "-c", _OSIM_TOOL, kind, str(setup), str(out_dir), str(coordinates or "")], capture_output=True, text=True, cwd=str(setup.parent))
    wall = time.perf_counter() - t
    line = [s for s in p.stdout.splitlines() if s.startswith("JSON")]
    if p.returncode != 0 or not line:
        return {"error": ((p.stderr or "") + (p.stdout or ""))[-500:]}
    res = json.loads(line[-1][4:])
    if not res.get("ok"):
        return {"error": f"OpenSim {kind} tool returned failure"}
    res["process_s"] = wall
    res["output"] = str(out_dir / ("opensim_ik.mot" if kind == "ik" else "opensim_id.sto"))
    return res
