"""Dynamically consistent reconstruction vs plain IK + ID vs OpenSim RRA, on the shared trials with plates.

Usage::

    python studies/consistency_study.py --out DIR [--trials subject01_walk1 run] [--no-opensim] [--no-rra] [--scaling] [--no-plates] [--skip-main]
    python studies/consistency_study.py --out DIR --c3d [PiG_Motion3_FF gait-pig Vicon_analysis] --skip-main
    python studies/consistency_study.py --out DIR --c3d --no-plates --trials --skip-main   # held-out no-plate scoring
    python studies/consistency_study.py --out DIR --c3d --no-plates --skip-main --no-plate-options '{"marker_sd_m": 1e-4}'

Method
------
Trials: OpenSim's ``gait2392_subject01/subject01_walk1`` (TRC, two plates, the scaled ``subject01_simbody.osim``
and its IK task weights) and the Rajagopal running trial (``rajagopal_running``: ``ExpData/motion_capture_run.trc``,
``grf_run.mot``, ``Scale/subject_scaled_run.osim``, IK weights of ``IK/ik_setup_run.xml``) on the window of its RRA setup
(0.833–1.546 s).  For each trial:

1. gaitopt's pipeline (trajectory IK at 6 Hz, measured plates assigned to the feet, Drake ID) gives the plain
   residuals;
2. :func:`gaitopt.reconstruct.reconstruct` from that IK with the measured plates, twice: with the body parameters
   estimated (the result a user gets) and with them fixed (``estimate_parameters=False``, so that the unchanged
   ``.osim`` is the model OpenSim can check);
3. **independent check**: OpenSim 4.6's ID tool (``$GAITOPT_OPENSIM_PYTHON``, no low-pass filter) on
   ``ik_consistent.mot`` of the fixed-parameter solve with ``grf_consistent.xml`` and the original ``.osim``: its
   pelvis residuals (the six ``pelvis_*`` columns) are compared with those gaitopt reports for the same file;
4. OpenSim RRA (pass 1 of the shipped setup, running trial only) on a writable copy of ``RRA/run`` with OpenSim's own
   IK output (``reference_opensim46/ik_run.mot``) as desired kinematics, timed in the same run.

Residuals are pelvis residual force / moment magnitudes over the interior frames where every foot in contact stands
on a plate.  Targets of issue #14: force RMS <= 1 %BW, peak <= 5 % of the peak external force, moment RMS <= 1 % of
(1 m x peak external force); marker RMS <= plain IK + 5 mm; joint angles within 5 deg RMS of plain IK; >= 10x faster than RRA.
The tables (markdown and CSV) are printed and written to ``--out``.

``--scaling``: the solve (plates, parameters estimated) on the first 1/4, 1/2 and all frames of each trial, time per
frame and per frame and iteration (cost linear in frames: constant).  ``--no-plates``: per-foot loads of today's split
(the pipeline's grf estimate) and of the consistent reconstruction without plates in each ``no_plate_loads`` mode
(``free``: free point forces only; ``split``: the split's per-foot loads as the feet's known loads), each
against the plates per plate window (a foot's contiguous frames above 20 N): vertical, AP, ML force RMSE in %BW and
the CoP error (frames above 10 % BW), median over windows, and the error of both feet's total force over the frames where
every foot the split puts in contact stands on a loaded plate (what the motion decides, apart from the share between the
feet) (``consistency_extra.json``); for each consistent row also its pelvis residuals before (IK + the split) and after
over the interior frames, marker RMS, largest coordinate change and iterations, and on the OpenSim trials OpenSim's ID
(no filter) on the split mode's ``ik_consistent.mot`` + ``grf_consistent.xml`` (written to ``--out``/NAME_no_plates_split).

``--c3d [NAME ...]``: trials this project has not tuned on, the shared C3D walking trials with plates (:data:`C3D_TRIALS`:
``PiG_Motion3_FF`` with its static ``PiG_Calibration-FlatFoot-One``, ``gait-pig``, ``Vicon_analysis``; default all), as
``gaitopt run TRIAL [--static STATIC] --consistent`` runs them: the shipped humanoid calibrated to the subject, trajectory
IK, the plates assigned to the feet (``grf="both"``), then :func:`gaitopt.reconstruct.reconstruct` with the measured
loads (parameters estimated, free point forces for feet off the plates).  Per trial, over the frames where every foot
in contact stands on a plate (the pipeline's ``summary.json`` frames): residual force RMS in %BW, its peak in % of the
peak external force, the moment RMS in % of (1 m x peak external force), before (IK + measured loads) and after;
marker RMS before/after, the largest coordinate RMS change from IK, mass and trunk CoM offset, iterations, active-set
solves, solve time (s, and ms per frame and iteration), and whether each of the issue's with-plates targets is met
(<= 1 %BW, <= 5 %, <= 1 %, marker <= IK + 5 mm, angles within 5 deg).  A trial that fails says why in its row
(``consistency_c3d.md`` / ``.json``).  With ``--no-plates`` as well, each C3D trial also gets the split and the
consistent solve with its plates hidden (``measured=None``), scored against the plates as above, and the issue's
held-out no-plate target over all their plate windows pooled (median vertical <= 6 %BW, none above 12, AP <= 3, ML <= 2
%BW, CoP <= 25 mm); a bare ``--trials`` leaves the OpenSim trials out.

``--no-plate-options JSON``: keyword arguments of :func:`gaitopt.reconstruct.reconstruct` for the no-plate consistent
rows only (e.g. ``'{"marker_sd_m": 1e-4}'``, the kinematics nearly frozen); the with-plates rows and the split are not
affected.  The rows' label then carries the options.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(os.environ.get("GAITOPT_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
OSIM_PY = os.environ.get("GAITOPT_OPENSIM_PYTHON", str(Path(__file__).resolve().parents[2] / "venv-osim" / "bin" / "python"))

TRIALS = {
    "subject01_walk1": {"dir": "opensim/gait2392_subject01", "trc": "subject01_walk1.trc", "grf": "subject01_walk1_grf.mot",
                        "osim": "subject01_simbody.osim", "ik_setup": "subject01_Setup_IK.xml", "window": None},
    "run": {"dir": "opensim/rajagopal_running", "trc": "ExpData/motion_capture_run.trc", "grf": "ExpData/grf_run.mot",
            "osim": "Scale/subject_scaled_run.osim", "ik_setup": "IK/ik_setup_run.xml", "window": (0.833, 1.546)},
}

#: Shared C3D walking trials with plates (``c3d/walking/``) for ``--c3d``: file and static calibration trial.
C3D_TRIALS = {
    "PiG_Motion3_FF": {"c3d": "c3d/walking/PiG_Motion3_FF.c3d", "static": "c3d/walking/PiG_Calibration-FlatFoot-One.c3d"},
    "gait-pig": {"c3d": "c3d/walking/gait-pig.c3d", "static": None},
    "Vicon_analysis": {"c3d": "c3d/walking/Vicon_analysis.c3d", "static": None},
}
#: Issue #14's with-plates targets.
TARGETS = {"force_rms_percent_bw": 1.0, "force_peak_percent_peak_external": 5.0, "moment_rms_percent_peak_external_x_1m": 1.0,
           "marker_increase_mm": 5.0, "max_rotation_change_deg": 5.0}

OSIM_ID = r'''
import sys, opensim as osim
model, mot, xml, out = sys.argv[1:5]
tool = osim.InverseDynamicsTool()
tool.setModelFileName(model)
tool.setCoordinatesFileName(mot)
tool.setExternalLoadsFileName(xml)
tool.setLowpassCutoffFrequency(-1)
sto = osim.Storage(mot)
tool.setStartTime(sto.getFirstTime()); tool.setEndTime(sto.getLastTime())
tool.setResultsDir(out); tool.setOutputGenForceFileName("id.sto")
tool.run()
'''

OSIM_RRA = r'''
import sys, time, opensim as osim
setup = sys.argv[1]
t = time.perf_counter(); tool = osim.RRATool(setup); tool.run(); print("RRA_WALL", time.perf_counter() - t)
'''


def _trial(name):
    from gaitopt.io import plates_from_storage
    from gaitopt.io import read_ik_setup, read_trial

    spec = TRIALS[name]
    d = ROOT / spec["dir"]
    trial = read_trial(d / spec["trc"])
    trial = dataclasses.replace(trial, forceplates=tuple(plates_from_storage(d / spec["grf"], times=trial.times)))
    if spec["window"]:
        a, b = spec["window"]
        keep = (trial.times >= a - 1e-9) & (trial.times <= b + 1e-9)
        trial = dataclasses.replace(trial, times=trial.times[keep], p_WM=trial.p_WM[keep])
    return trial, d / spec["osim"], read_ik_setup(d / spec["ik_setup"]).marker_weights


def _opensim_residuals(osim_model, mot, xml, workdir):
    """OpenSim ID (no filter) pelvis residual columns, or None without OpenSim."""
    if not Path(OSIM_PY).exists():
        return None
    script = Path(workdir) / "osim_id.py"
    script.write_text(OSIM_ID)
    # run in the files' folder: the ExternalLoads file names its data file relative to itself
    subprocess.run([OSIM_PY, str(script), str(osim_model), Path(mot).name, Path(xml).name, str(workdir)], check=True, capture_output=True,
                   timeout=900, cwd=Path(mot).parent)
    from gaitopt.io import read_storage

    s = read_storage(Path(workdir) / "id.sto")
    cols = {c: np.asarray(s.column(c), float) for c in s.labels if c.startswith("pelvis_")}
    return s.times, cols


def _stats(v):
    return float(np.sqrt(np.mean(v**2))), float(np.max(np.abs(v)))


def run_trial(name, out, *, opensim=True):
    from gaitopt.pipeline import run
    from gaitopt.reconstruct import consistent_summary, reconstruct, write_consistent

    trial, osim_path, w = _trial(name)
    t0 = time.perf_counter()
    res = run(trial, model=str(osim_path), grf="measured", marker_weights=w, progress=False)
    t_pipe = time.perf_counter() - t0
    from gaitopt.grf import detect_contacts

    # Frames where every foot the kinematics put on the floor is loaded on a plate (as the pipeline's summary).
    meas = res.grf_measured
    cs = detect_contacts(res.model, res.kinematics, plates=trial.forceplates)
    loaded = meas.f_W[:, :, 2] > 20.0
    need = np.column_stack([cs.in_contact[:, cs.sides.index(s)] if s in cs.sides else np.zeros(len(loaded), bool) for s in meas.sides])
    full = np.all(loaded | ~need, axis=1) & loaded.any(axis=1)
    rows = {}
    for label, est in (("estimated parameters", True), ("fixed parameters", False)):
        t0 = time.perf_counter()
        rec = reconstruct(res.model, trial, res.kinematics, measured=res.grf_measured, marker_weights=w, estimate_parameters=est)
        wall = time.perf_counter() - t0
        summ = consistent_summary(rec, before=res.id_measured, frames=full)
        rows[label] = {"summary": summ, "wall_s": wall, "recon": rec}
    d = Path(out) / name
    d.mkdir(parents=True, exist_ok=True)
    rec = rows["fixed parameters"]["recon"]
    write_consistent(rec, d)
    check = None
    if opensim:
        with tempfile.TemporaryDirectory() as tmp:
            try:
                r = _opensim_residuals(osim_path, d / "ik_consistent.mot", d / "grf_consistent.xml", tmp)
            except (subprocess.SubprocessError, OSError) as e:
                r, check = None, {"error": f"OpenSim ID failed: {type(e).__name__}: {e}"}
        if r is not None:
            t_os, cols = r
            # the frames gaitopt's reported residuals use: every foot in contact on a plate, end frames left out
            sel = full.copy()
            sel[[0, -1]] = False
            inner = np.zeros(len(t_os), bool)
            inner[np.searchsorted(t_os, rec.kinematics.times[sel] - 1e-6)] = True
            F = np.sqrt(sum(cols[c][inner] ** 2 for c in cols if c.endswith("_force")))
            M = np.sqrt(sum(cols[c][inner] ** 2 for c in cols if c.endswith("_moment")))
            check = {"opensim_force_rms_n": _stats(F)[0], "opensim_force_peak_n": _stats(F)[1],
                     "opensim_moment_rms_nm": _stats(M)[0], "opensim_moment_peak_nm": _stats(M)[1],
                     "gaitopt_reported": rows["fixed parameters"]["summary"]["residuals"]["after"]}
    return {"trial": name, "pipeline_s": t_pipe, "rows": {k: {"summary": v["summary"], "wall_s": v["wall_s"]} for k, v in rows.items()},
            "opensim_check": check}


def _first_frames(x, n):
    """A frozen time-first result (Kinematics, ContactLoads) cut to its first ``n`` frames."""
    T = len(x.times)
    ch = {f.name: getattr(x, f.name)[:n] for f in dataclasses.fields(x)
          if isinstance(getattr(x, f.name), np.ndarray) and getattr(x, f.name).ndim and getattr(x, f.name).shape[0] == T}
    return dataclasses.replace(x, **ch)


def frames_scaling(name, fractions=(0.25, 0.5, 1.0)):
    """Solve time of the consistent reconstruction (measured plates, parameters estimated) on the first 1/4, 1/2 and
    all frames of a trial: linear cost means a constant time per frame (and per frame and iteration)."""
    from gaitopt.pipeline import run
    from gaitopt.reconstruct import reconstruct

    trial, osim_path, w = _trial(name)
    res = run(trial, model=str(osim_path), grf="measured", marker_weights=w, progress=False)
    rows = []
    T = len(res.kinematics.times)
    for fr in fractions:
        n = max(12, int(round(fr * T)))
        kin, meas = _first_frames(res.kinematics, n), _first_frames(res.grf_measured, n)
        t0 = time.perf_counter()
        try:
            rec = reconstruct(res.model, trial, kin, measured=meas, marker_weights=w)
            it, err = rec.info["iterations"], None
        except Exception as e:  # the row says why
            it, err = None, f"{type(e).__name__}: {e}"
        wall = time.perf_counter() - t0
        rows.append({"trial": name, "fraction": fr, "frames": n, "wall_s": wall, "iterations": it, "s_per_frame": wall / n,
                     "s_per_frame_iteration": wall / n / it if it else None, "error": err})
    return rows


def _windows(mask):
    """Contiguous runs of True: list of index arrays."""
    idx = np.flatnonzero(mask)
    if not len(idx):
        return []
    return np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)


def grf_vs_plates(est, meas, ap_xy, bw, total_frames=None):
    """Per-foot errors of estimated loads against the plates, per plate window (a foot's contiguous frames above
    20 N on its plate): vertical / AP / ML force RMSE in %BW and CoP error (mm, frames above 10 % BW), each the
    median over windows (and the worst vertical window).  AP is the walking direction ``ap_xy`` (2,) (world
    horizontal, :func:`gaitopt.gait.events.walking_direction`), ML is z x AP.  ``total_frames`` (T,) bool: the frames
    of the both-feet total (default every frame a plate is loaded; on hybrid trials, where a foot may stand beside the
    plates, the frames where every foot in contact stands on one)."""
    ap = np.r_[np.asarray(ap_xy, float) / np.linalg.norm(ap_xy), 0.0]
    ml = np.cross([0.0, 0.0, 1.0], ap)
    out = {"vertical": [], "AP": [], "ML": [], "CoP_mm": []}
    for k, side in enumerate(meas.sides):
        if side not in est.sides:
            continue
        j = est.sides.index(side)
        for win in _windows(meas.f_W[:, k, 2] > 20.0):
            if len(win) < 5:
                continue
            e = est.f_W[win, j] - meas.f_W[win, k]
            out["vertical"].append(100 * np.sqrt(np.mean(e[:, 2] ** 2)) / bw)
            out["AP"].append(100 * np.sqrt(np.mean((e @ ap) ** 2)) / bw)
            out["ML"].append(100 * np.sqrt(np.mean((e @ ml) ** 2)) / bw)
            heavy = win[(meas.f_W[win, k, 2] > 0.1 * bw) & np.all(np.isfinite(est.p_WCp[win, j, :2]), axis=1)]
            if len(heavy):
                ec = np.linalg.norm(est.p_WCp[heavy, j, :2] - meas.p_WCp[heavy, k, :2], axis=1)
                out["CoP_mm"].append(1000 * float(np.median(ec)))
    summ = {f"{key}_median": (float(np.median(v)) if v else None) for key, v in out.items()}
    # both feet together over the frames a plate is loaded: what the motion (m·a of the CoM) and the split's fit decide,
    # apart from the share between the feet
    on = meas.f_W[:, :, 2].sum(axis=1) > 20.0
    if total_frames is not None:
        on &= np.asarray(total_frames, bool)
    e = est.f_W.sum(axis=1)[on] - meas.f_W.sum(axis=1)[on]
    summ["total_rmse_percent_bw"] = {"vertical": float(100 * np.sqrt(np.mean(e[:, 2] ** 2)) / bw), "AP": float(100 * np.sqrt(np.mean((e @ ap) ** 2)) / bw),
                                     "ML": float(100 * np.sqrt(np.mean((e @ ml) ** 2)) / bw)}
    summ["vertical_max"] = float(np.max(out["vertical"])) if out["vertical"] else None
    summ["n_windows"] = len(out["vertical"])
    summ["per_window"] = {k: [float(x) for x in v] for k, v in out.items()}
    return summ


#: Row label prefix of the consistent solve without plates (:func:`_no_plate_rows`, :func:`held_out_medians`); the
#: row names its ``no_plate_loads`` mode: "free" point forces or the "split"'s per-foot loads as known loads.
NO_PLATE_ROW = "consistent (no plates"
#: The no-plate modes of :func:`gaitopt.reconstruct.reconstruct` compared (``no_plate_loads``).
NO_PLATE_MODES = ("free", "split")


def without_plates(name, options=None, out=None, opensim=True):
    """Per-foot GRF without plates: today's split (the pipeline's grf estimate) and the consistent reconstruction
    without plates in each ``no_plate_loads`` mode (``measured=None``; extra ``options`` for
    :func:`gaitopt.reconstruct.reconstruct`), all against the plates of the same trial; with ``out`` and OpenSim, its
    ID tool (no low-pass filter) on the split-loads solve's ``ik_consistent.mot`` + ``grf_consistent.xml`` with the
    trial's ``.osim`` (the parameters are not estimated without plates: the model is unchanged)."""
    from gaitopt.pipeline import run

    trial, osim_path, w = _trial(name)
    res = run(trial, model=str(osim_path), grf="both", marker_weights=w, progress=False)
    recs = {}
    rows = _no_plate_rows(res, trial, marker_weights=w, options=options, recons=recs)
    out_row = {"trial": name, "rows": rows}
    if out is not None and opensim and "split" in recs:
        from gaitopt.reconstruct import write_consistent

        d = Path(out) / f"{name}_no_plates_split"
        d.mkdir(parents=True, exist_ok=True)
        rec = recs["split"]
        write_consistent(rec, d)
        with tempfile.TemporaryDirectory() as tmp:
            try:
                r = _opensim_residuals(osim_path, d / "ik_consistent.mot", d / "grf_consistent.xml", tmp)
            except (subprocess.SubprocessError, OSError) as e:
                r = None
                out_row["opensim_check_split"] = {"error": f"OpenSim ID failed: {type(e).__name__}: {e}"}
        if r is not None:
            t_os, cols = r
            inner = np.zeros(len(t_os), bool)
            inner[np.searchsorted(t_os, rec.kinematics.times[1:-1] - 1e-6)] = True  # interior frames, as gaitopt reports
            F = np.sqrt(sum(cols[c][inner] ** 2 for c in cols if c.endswith("_force")))
            M = np.sqrt(sum(cols[c][inner] ** 2 for c in cols if c.endswith("_moment")))
            label = [k for k in rows if k.startswith(NO_PLATE_ROW) and "split" in k][0]
            out_row["opensim_check_split"] = {"opensim_force_rms_n": _stats(F)[0], "opensim_force_peak_n": _stats(F)[1],
                                              "opensim_moment_rms_nm": _stats(M)[0], "opensim_moment_peak_nm": _stats(M)[1],
                                              "gaitopt_reported": rows[label]["consistent"]["residuals"]["after"]}
    return out_row


def _no_plate_rows(res, trial, marker_weights=None, options=None, recons=None):
    """The split (``res.grf_estimated``) and the consistent reconstruction without plates in each ``no_plate_loads``
    mode (:data:`NO_PLATE_MODES`: free point forces, the split's loads as known loads; the plates hidden; ``options``:
    extra keyword arguments of the solve, named in the row's label), each scored against the plates
    (``res.grf_measured``) by :func:`grf_vs_plates`; each consistent row adds ``consistent``: its pelvis residuals
    before (IK + the split) and after over the interior frames, marker RMS, largest coordinate change, iterations and
    the split's contacts against the solve's.  ``recons`` (dict, optional) receives the reconstructions by mode."""
    from gaitopt.frames import STANDARD_GRAVITY
    from gaitopt.pipeline import _fully_measured
    from gaitopt.reconstruct import consistent_summary, reconstruct

    bw = res.model.total_mass * STANDARD_GRAVITY
    # both feet's total over the frames where every foot the split puts in contact is loaded on a plate (the same
    # frames for both rows)
    full = _fully_measured(res.grf_estimated, res.grf_measured)
    from gaitopt.gait.events import walking_direction

    # the pelvis' net horizontal displacement, world +X on a treadmill (the running trial); before, the pelvis_tx and
    # pelvis_ty coordinates (OpenSim's x and vertical y), which only gave the walking direction for walks along x
    xy = walking_direction(res.model, np.asarray(res.kinematics.q))
    rows = {"split (grf estimate)": grf_vs_plates(res.grf_estimated, res.grf_measured, xy, bw, total_frames=full)}
    options = dict(options or {})
    modes = (options.pop("no_plate_loads"),) if "no_plate_loads" in options else NO_PLATE_MODES
    for mode in modes:
        label = f"{NO_PLATE_ROW}, {mode})" + "".join(f", {k}={v}" for k, v in options.items())
        t0 = time.perf_counter()
        try:
            rec = reconstruct(res.model, trial, res.kinematics, measured=None, marker_weights=marker_weights, no_plate_loads=mode,
                              estimated=res.grf_estimated, **options)
            rows[label] = grf_vs_plates(rec.loads, res.grf_measured, xy, bw, total_frames=full)
            rows[label]["wall_s"] = time.perf_counter() - t0
            s = consistent_summary(rec, before=res.id_estimated)
            rows[label]["consistent"] = {"residuals": s["residuals"], "marker_rms_mm": {k: 1000 * v for k, v in s["marker_rms_m"].items()},
                                         "max_rotation_rms_change_deg": s["max_rotation_rms_change_deg"], "iterations": s["iterations"],
                                         "solve_time_s": s["solve_time_s"], "split_contacts": rec.info.get("split_contacts")}
            if recons is not None:
                recons[mode] = rec
        except Exception as e:  # the row says why
            rows[label] = {"error": f"{type(e).__name__}: {e}", "wall_s": time.perf_counter() - t0}
    return rows


def c3d_trial(name, no_plates=False, no_plate_options=None):
    """The consistent reconstruction on one shared C3D trial with plates, as ``gaitopt run --consistent`` runs it
    (shipped humanoid, its static trial when there is one): the row of the ``--c3d`` table.  ``no_plates``: also
    the split and the consistent solve with the plates hidden (extra solve options ``no_plate_options``), scored
    against the plates (``row["without_plates"]``)."""
    import warnings

    from gaitopt.io import read_trial
    from gaitopt.pipeline import _fully_measured, run
    from gaitopt.reconstruct import consistent_summary, reconstruct

    spec = C3D_TRIALS[name]
    trial = read_trial(ROOT / spec["c3d"])
    static = read_trial(ROOT / spec["static"]) if spec["static"] else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the pipeline's notes on these files (trimmed ends, mass from plates) are not results
        t0 = time.perf_counter()
        res = run(trial, static=static, grf="both", progress=False)
        t_pipe = time.perf_counter() - t0
        t0 = time.perf_counter()
        try:
            rec = reconstruct(res.model, trial, res.kinematics, measured=res.grf_measured)
        except Exception as e:  # the row says why
            return {"trial": name, "error": f"{type(e).__name__}: {e}", "pipeline_s": t_pipe, "wall_s": time.perf_counter() - t0}
        wall = time.perf_counter() - t0
    full = _fully_measured(res.grf_estimated, res.grf_measured)
    s = consistent_summary(rec, before=res.id_measured, frames=full)
    b, a = s["residuals"]["before"], s["residuals"]["after"]
    mk = s["marker_rms_m"]
    T, it = rec.kinematics.n_frames, s["iterations"]
    row = {"trial": name, "frames": T, "residual_frames": a.get("n_frames"), "pipeline_s": t_pipe, "wall_s": wall,
           "solve_time_s": s["solve_time_s"], "iterations": it, "ms_per_frame_iteration": 1000 * wall / T / it,
           "active_set_solves": [h["active_set_solves"] for h in rec.info["history"]],
           "interior_point_iterations": [h.get("interior_point_iterations", 0) for h in rec.info["history"]],
           "before": b, "after": a, "marker_rms_mm": {k: 1000 * v for k, v in mk.items()},
           "max_rotation_rms_change_deg": s["max_rotation_rms_change_deg"],
           "mass_kg": s["parameters"]["total_mass_kg"], "trunk_com_offset_m": s["parameters"]["trunk_com_offset_m"],
           "held_coordinates": s["held_coordinates"], "n_point_force_variables": rec.info["n_point_force_variables"]}
    met = {k: (a.get(k) is not None and a[k] <= TARGETS[k]) for k in ("force_rms_percent_bw", "force_peak_percent_peak_external",
                                                                      "moment_rms_percent_peak_external_x_1m")}
    met["marker_increase_mm"] = 1000 * (mk["after"] - mk["before"]) <= TARGETS["marker_increase_mm"]
    met["max_rotation_change_deg"] = s["max_rotation_rms_change_deg"] <= TARGETS["max_rotation_change_deg"]
    row["targets_met"] = met
    if no_plates:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            row["without_plates"] = _no_plate_rows(res, trial, options=no_plate_options)
    return row


def c3d_table(rows):
    """Markdown table of the ``--c3d`` rows."""
    f = lambda x, d=2: "n/a" if x is None else f"{x:.{d}f}"
    head = ("| trial | frames (residual frames) | force RMS %BW before→after | peak % peak ext. after | moment RMS % (1 m·peak ext.) "
            "before→after | marker RMS mm before→after | max coord RMS change (deg) | mass kg before→after | trunk CoM offset (mm) | "
            "iterations (per QP: held-set solves/interior-point iterations) | solve (s) | ms/(frame·iteration) | targets met |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['trial']} | failed after {r['wall_s']:.0f} s: {r['error']} |")
            continue
        b, a, m = r["before"], r["after"], r["marker_rms_mm"]
        ok = [k for k, v in r["targets_met"].items() if not v]
        lines.append(f"| {r['trial']} | {r['frames']} ({r['residual_frames']}) | {f(b['force_rms_percent_bw'])}→{f(a['force_rms_percent_bw'])} | "
                     f"{f(a['force_peak_percent_peak_external'])} | {f(b['moment_rms_percent_peak_external_x_1m'])}→"
                     f"{f(a['moment_rms_percent_peak_external_x_1m'])} | {f(m['before'], 1)}→{f(m['after'], 1)} | "
                     f"{f(r['max_rotation_rms_change_deg'])} | {f(r['mass_kg']['before'], 1)}→{f(r['mass_kg']['after'], 1)} | "
                     + "/".join(f"{1000 * v:.0f}" for v in r["trunk_com_offset_m"]) + f" | {r['iterations']} ({'+'.join(_solves(r))}) | "
                     f"{r['wall_s']:.1f} | {r['ms_per_frame_iteration']:.0f} | " + ("all" if not ok else "not: " + ", ".join(ok)) + " |")
    return "\n".join(lines)



def _solves(r):
    """Per QP its factorisations: the held-set solves, and after a slash the interior point's iterations when it ran."""
    ip = r.get("interior_point_iterations") or [0] * len(r["active_set_solves"])
    return [f"{a}/{k}" if k else f"{a}" for a, k in zip(r["active_set_solves"], ip)]

def no_plate_table(results):
    """Markdown table of :func:`without_plates`-style results (``{"trial", "rows": {loads: grf_vs_plates(...)}}``)."""
    f = lambda x: "n/a" if x is None else f"{x:.1f}"
    g = lambda x: "n/a" if x is None else f"{x:.2f}"
    lines = ["| trial | loads | windows | vertical median (%BW) | vertical max | AP median | ML median | CoP median (mm) | "
             "both feet vertical / AP / ML RMSE (%BW) | residual force RMS %BW before→after (peak % peak ext.) | "
             "moment RMS % (1 m·peak ext.) before→after | marker RMS mm before→after | max coord RMS change (deg) | iterations | solve (s) |",
             "|" + "---|" * 15]
    for r in results:
        for k, v in r["rows"].items():
            if "error" in v:
                lines.append(f"| {r['trial']} | {k} | failed: {v['error']} |")
                continue
            tot = v["total_rmse_percent_bw"]
            c = v.get("consistent")
            if c:
                b, a, m = c["residuals"]["before"], c["residuals"]["after"], c["marker_rms_mm"]
                cons = (f"{g(b['force_rms_percent_bw'])}→{g(a['force_rms_percent_bw'])} ({g(a['force_peak_percent_peak_external'])}) | "
                        f"{g(b['moment_rms_percent_peak_external_x_1m'])}→{g(a['moment_rms_percent_peak_external_x_1m'])} | "
                        f"{f(m['before'])}→{f(m['after'])} | {g(c['max_rotation_rms_change_deg'])} | {c['iterations']}")
            else:
                cons = " | | | | "
            lines.append(f"| {r['trial']} | {k} | {v['n_windows']} | {f(v['vertical_median'])} | {f(v['vertical_max'])} | {f(v['AP_median'])} | "
                         f"{f(v['ML_median'])} | {f(v['CoP_mm_median'])} | {f(tot['vertical'])} / {f(tot['AP'])} / {f(tot['ML'])} | {cons} | "
                         f"{f(v.get('wall_s'))} |")
    for r in results:
        c = r.get("opensim_check_split")
        if c and "error" not in c:
            gr = c["gaitopt_reported"]
            lines.append(f"\n{r['trial']}, split loads: OpenSim ID (no filter) on ik_consistent.mot + grf_consistent.xml: force RMS "
                         f"{c['opensim_force_rms_n']:.2f} N (peak {c['opensim_force_peak_n']:.2f}), moment RMS {c['opensim_moment_rms_nm']:.2f} N·m "
                         f"(peak {c['opensim_moment_peak_nm']:.2f}); gaitopt reports {gr['force_rms_n']:.2f} N (peak {gr['force_peak_n']:.2f}) / "
                         f"{gr['moment_rms_nm']:.2f} N·m (peak {gr['moment_peak_nm']:.2f})")
        elif c:
            lines.append(f"\n{r['trial']}: {c['error']}")
    return "\n".join(lines)


def held_out_medians(results):
    """Issue #14's held-out no-plate target over the trials of ``results``, per loads: the median over all their plate
    windows (pooled) of vertical (<= 6 %BW), AP (<= 3), ML (<= 2) and CoP (<= 25 mm) errors, and the worst vertical
    window (<= 12 %BW)."""
    lines = []
    labels = ["split (grf estimate)"] + sorted({k for r in results for k in r["rows"] if k.startswith(NO_PLATE_ROW)})
    for k in labels:
        vs = [r["rows"][k] for r in results if k in r["rows"] and "error" not in r["rows"][k]]
        if not vs:
            continue
        pool = {key: [x for v in vs for x in v["per_window"][key]] for key in ("vertical", "AP", "ML", "CoP_mm")}
        med = {key: (float(np.median(x)) if x else float("nan")) for key, x in pool.items()}
        worst = max(pool["vertical"]) if pool["vertical"] else float("nan")
        ok = med["vertical"] <= 6 and worst <= 12 and med["AP"] <= 3 and med["ML"] <= 2 and med["CoP_mm"] <= 25
        lines.append(f"{k}, {len(pool['vertical'])} plate windows of {len(vs)} trials: median vertical {med['vertical']:.1f} %BW (target <= 6), "
                     f"worst window {worst:.1f} (<= 12), AP {med['AP']:.1f} (<= 3), ML {med['ML']:.1f} (<= 2), "
                     f"CoP {med['CoP_mm']:.1f} mm (<= 25): target {'met' if ok else 'not met'}")
    return "\n".join(lines)


def run_rra(out):
    """OpenSim RRA pass 1 of the running trial, timed; None without OpenSim."""
    if not Path(OSIM_PY).exists():
        return None
    src = ROOT / "opensim/rajagopal_running"
    with tempfile.TemporaryDirectory() as tmp:
        dst = Path(tmp) / "rajagopal_running"
        for sub in ("RRA", "Scale", "ExpData"):
            shutil.copytree(src / sub, dst / sub)
        (dst / "IK/results_run").mkdir(parents=True)
        shutil.copy(src / "reference_opensim46/ik_run.mot", dst / "IK/results_run/ik_output_run.mot")
        script = Path(tmp) / "rra.py"
        script.write_text(OSIM_RRA)
        p = subprocess.run([OSIM_PY, str(script), "rra_setup_run_1.xml"], cwd=dst / "RRA/run", capture_output=True, text=True, timeout=1800)
        wall = [float(line.split()[1]) for line in p.stdout.splitlines() if line.startswith("RRA_WALL")]
        return {"wall_s": wall[0] if wall else None, "returncode": p.returncode}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--trials", nargs="*", default=list(TRIALS), help="OpenSim trials (default both; none with a bare --trials)")
    ap.add_argument("--no-opensim", action="store_true")
    ap.add_argument("--no-rra", action="store_true")
    ap.add_argument("--scaling", action="store_true", help="also time 1/4, 1/2 and all frames of each trial (linear cost)")
    ap.add_argument("--no-plates", action="store_true", help="also compare per-foot GRF without plates (split vs consistent)")
    ap.add_argument("--c3d", nargs="*", choices=list(C3D_TRIALS), default=None,
                    help="also the shared C3D walking trials with plates (shipped humanoid; default all of them)")
    ap.add_argument("--skip-main", action="store_true", help="only the --scaling / --no-plates / --c3d parts")
    ap.add_argument("--no-plate-options", type=json.loads, default=None,
                    help='JSON keyword arguments of reconstruct for the no-plate consistent rows only, e.g. \'{"marker_sd_m": 1e-4}\'')
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    extra = {}
    if a.scaling:
        extra["scaling"] = [r for name in a.trials for r in frames_scaling(name)]
        print("| trial | fraction | frames | solve (s) | iterations | ms/frame | ms/(frame·iteration) |")
        for r in extra["scaling"]:
            print(f"| {r['trial']} | {r['fraction']} | {r['frames']} | {r['wall_s']:.1f} | {r['iterations']} | {1000 * r['s_per_frame']:.1f} | "
                  + (f"{1000 * r['s_per_frame_iteration']:.2f}" if r["s_per_frame_iteration"] else str(r["error"])) + " |")
    if a.no_plates and a.trials:
        extra["without_plates"] = [without_plates(name, a.no_plate_options, out=out, opensim=not a.no_opensim) for name in a.trials]
        print(no_plate_table(extra["without_plates"]))
    if a.c3d is not None:
        rows = []
        for name in a.c3d or list(C3D_TRIALS):
            rows.append(c3d_trial(name, no_plates=a.no_plates, no_plate_options=a.no_plate_options))
            print(c3d_table(rows[-1:]).splitlines()[-1], flush=True)  # each row as it is done (a trial takes minutes)
        md = c3d_table(rows)
        if a.no_plates:
            npl = [{"trial": r["trial"], "rows": r["without_plates"]} for r in rows if "without_plates" in r]
            md += "\n\nWithout plates (plates hidden from the solve, scored against them):\n\n" + no_plate_table(npl)
            md += "\n\n" + held_out_medians(npl)
        print(md)
        (out / "consistency_c3d.md").write_text(md + "\n")
        (out / "consistency_c3d.json").write_text(json.dumps(rows, indent=2, default=float))
    if extra:
        (out / "consistency_extra.json").write_text(json.dumps(extra, indent=2, default=float))
    if a.skip_main:
        return 0
    for name in a.trials:
        try:
            results.append(run_trial(name, out, opensim=not a.no_opensim))
        except Exception as e:  # the row says why
            results.append({"trial": name, "error": f"{type(e).__name__}: {e}"})
    rra = None if (a.no_rra or a.no_opensim or "run" not in a.trials) else run_rra(out)
    table = [["trial", "variant", "force RMS before→after (N)", "force peak after (N)", "moment RMS before→after (N·m)", "%BW force RMS",
              "marker RMS before→after (mm)", "max coord RMS change (deg)", "mass after (kg)", "solve (s)"]]
    for r in results:
        if "error" in r:
            table.append([r["trial"], "failed", r["error"]] + [""] * 7)
            continue
        for k, v in r["rows"].items():
            s = v["summary"]
            b, af = s["residuals"]["before"], s["residuals"]["after"]
            table.append([r["trial"], k, f"{b['force_rms_n']:.1f}→{af['force_rms_n']:.2f}", f"{af['force_peak_n']:.2f}",
                          f"{b['moment_rms_nm']:.1f}→{af['moment_rms_nm']:.2f}", f"{af['force_rms_percent_bw']:.2f}",
                          f"{1000 * s['marker_rms_m']['before']:.1f}→{1000 * s['marker_rms_m']['after']:.1f}",
                          f"{s['max_rotation_rms_change_deg']:.2f}", f"{s['parameters']['total_mass_kg']['after']:.2f}", f"{v['wall_s']:.1f}"])
    md = "\n".join("| " + " | ".join(map(str, row)) + " |" for row in table)
    print(md)
    for r in results:
        if r.get("opensim_check") and "error" not in r["opensim_check"]:
            c = r["opensim_check"]
            print(f"{r['trial']}: OpenSim ID on ik_consistent.mot: force RMS {c['opensim_force_rms_n']:.2f} N (peak {c['opensim_force_peak_n']:.2f}), "
                  f"moment RMS {c['opensim_moment_rms_nm']:.2f} N·m (peak {c['opensim_moment_peak_nm']:.2f}); gaitopt reports "
                  f"{c['gaitopt_reported']['force_rms_n']:.2f} N / {c['gaitopt_reported']['moment_rms_nm']:.2f} N·m")
    if rra:
        run_rows = [r for r in results if r.get("trial") == "run" and "rows" in r]
        ratio = (rra["wall_s"] / run_rows[0]["rows"]["estimated parameters"]["wall_s"]) if (run_rows and rra["wall_s"]) else None
        print(f"OpenSim RRA (running, pass 1): {rra['wall_s']} s; gaitopt consistent / RRA speed ratio: {ratio}")
    (out / "consistency_table.md").write_text(md + "\n")
    with open(out / "consistency_table.csv", "w", newline="") as f:
        csv.writer(f).writerows(table)
    (out / "consistency_results.json").write_text(json.dumps({"results": results, "rra": rra}, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
