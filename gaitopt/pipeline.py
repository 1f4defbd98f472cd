"""End to end: trial -> model -> IK -> GRF (estimated and/or measured) -> inverse dynamics -> Results.

Each stage is a plain function of the previous stage's output (see the stage packages); this module
only chains them, times them, scores them against plates when the trial has them, and writes the
outputs.  A user can run every stage alone with the same calls.
"""

from __future__ import annotations

import functools
import json
import logging
import os
import shutil
import tempfile
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Literal

import numpy as np

from gaitopt import plots as P
from gaitopt._files import check_results_folder, publish_mode
from gaitopt._shipped import SHIPPED_NAMES
from gaitopt._progress import FrameProgress
from gaitopt.dynamics import JointLoads, inverse_dynamics, write_id_storage
from gaitopt.errors import InputFileError, MissingDataError, SolveError, merge_warnings, recording_warnings
from gaitopt.frames import STANDARD_GRAVITY
from gaitopt.gait import write_gait_outputs
from gaitopt.grf import (ContactLoads, assign_plates_to_feet, beside_plates, detect_contacts, estimate_grf, has_outline,
                         plate_timing_offset, warn_if_no_contact, write_grf)
from gaitopt.grf.contact import walking_direction
from gaitopt.io import read_trial
from gaitopt.io.files import atomic_write_text
from gaitopt.io.trial import Trial, source_name
from gaitopt.kinematics import DEFAULT_CUTOFF_HZ, Calibration, Kinematics, calibrate_for_trial, run_info, solve_ik, solve_trajectory
from gaitopt.kinematics.filtering import MIN_SAMPLES as FILTER_MIN_SAMPLES
from gaitopt.kinematics.filtering import derivatives_like_opensim
from gaitopt.kinematics.trajectory import MIN_FRAMES as TRAJECTORY_MIN_FRAMES
from gaitopt.kinematics.ik import coordinate_tasks_from_setup
from gaitopt.kinematics.io import write_ik_outputs
from gaitopt.kinematics.trunk import unobserved_trunk_coordinates, upright_trunk
from gaitopt.model.model import Model
from gaitopt.replay import write_replay
from gaitopt.report import write_report
from gaitopt.signal import away_from_ends, spline_derivatives, stride_harmonic_cutoff

if TYPE_CHECKING:  # the reconstruct stage is imported only when a run asks for it (start-up time)
    from gaitopt.reconstruct import Reconstruction

__all__ = ["Results", "run", "build_summary", "grf_scores", "mass_from_plates", "write_results"]

_log = logging.getLogger(__name__)

GrfMode = Literal["estimated", "measured", "both"]


@dataclass(frozen=True)
class Results:
    """Everything one run produced.

    Attributes
    ----------
    trial : gaitopt.io.trial.Trial
    model : gaitopt.model.model.Model
    kinematics : gaitopt.kinematics.types.Kinematics
        Coordinates (T, nq) and derivatives, marker errors.
    calibration : gaitopt.kinematics.Calibration or None
        The subject calibration of a shipped model (saved with the outputs), None otherwise.
    grf_estimated : gaitopt.grf.types.ContactLoads or None
        Per-foot loads estimated from the kinematics (T, 2, 3) N, CoP m, free moment N·m.
    grf_measured : gaitopt.grf.types.ContactLoads or None
        The trial's plates assigned to the feet, at the kinematics times.
    id_estimated, id_measured : gaitopt.dynamics.types.JointLoads or None
        Generalized forces (T, nq) with the estimated / measured loads, residuals.
    timings_s : dict
        Wall time per stage, s, and ``total``.
    stages_run : tuple of str
    summary : dict
        The content of ``summary.json`` (see the README for the keys) but the gait analysis's ``events``, ``cycles`` and
        ``spatiotemporal`` blocks, which :func:`write_results` computes and writes with it (``gait=True``; or
        :func:`gaitopt.gait.analyse_gait` on these results).
    """

    trial: Trial
    model: Model
    kinematics: Kinematics
    calibration: Calibration | None = None
    grf_estimated: ContactLoads | None = None
    grf_measured: ContactLoads | None = None
    id_estimated: JointLoads | None = None
    id_measured: JointLoads | None = None
    timings_s: dict = field(default_factory=dict)
    stages_run: tuple = ()
    summary: dict = field(default_factory=dict)
    consistent: Reconstruction | None = None  # set by run(..., consistent=True)

    def write(self, out_dir, *, plots: bool = True, report: bool = True, replay: bool = True, gait: bool = True,
              extra: dict | None = None) -> Path:
        """Write every output file into ``out_dir`` (see :func:`write_results`)."""
        return write_results(self, out_dir, plots=plots, report=report, replay=replay, gait=gait, extra=extra)


def _resolve_model(trial, model, static, *, markerset, calibrate: bool, height_m=None, mass_kg=None, warn: bool = True):
    """The model to fit: a Model as given, a Calibration as given (reused, e.g. a subject's for each of its trials),
    a model file as is, or a shipped model calibrated to the subject
    (on the static trial when given, else on the dynamic trial itself); specs are resolved by
    :func:`gaitopt.kinematics.calibrate_for_trial` (:func:`gaitopt.kinematics.load_model_spec`)."""
    if isinstance(model, Model):
        return model, None, {"model": model.name, "calibrated": False, "mass_kg": float(model.total_mass),
                             "locked_coordinates": [c for c, lk in zip(model.coordinate_names, model.locked) if lk]}
    given = isinstance(model, Calibration)
    spec = model.base_model if given else str(model or "humanoid")
    unknown = _mass_unknown(spec, trial, static, mass_kg)
    if unknown and warn and not trial.forceplates:
        warnings.warn(f"{source_name(trial)}: the file gives no subject mass; the shipped model's default mass is used and every force "
                      "and moment scales with it: pass the subject's mass (gaitopt run --mass KG)", stacklevel=3)
    cal = model if given else calibrate_for_trial(spec, trial, static=static, markerset=markerset, height_m=height_m, mass_kg=mass_kg,
                                                  fit=calibrate)
    info = model_summary(spec, trial, static, cal, mass_kg=mass_kg)
    return cal.model, cal, info


def _mass_unknown(spec: str, trial, static, mass_kg) -> bool:
    """Whether neither the caller, the trial nor the static trial gives the subject's mass for a shipped model."""
    known = mass_kg or trial.subject.mass_kg or (static.subject.mass_kg if static is not None else None)
    return not known and Path(spec).suffix.lower() not in (".osim", ".sdf", ".urdf", ".json")


def model_summary(spec: str, trial, static, cal, *, mass_kg: float | None = None) -> dict:
    """``summary.json['model']`` for a trial fitted with calibration ``cal`` of model ``spec``.

    One definition for ``gaitopt run`` and :mod:`gaitopt.batch` (which calibrates a subject once
    and reuses it).

    Parameters
    ----------
    spec : str
        The model as the user named it (shipped name or path).
    trial, static : Trial, Trial or None
    cal : gaitopt.kinematics.Calibration
    mass_kg : float, optional
        The mass the user gave, kg.

    Returns
    -------
    dict
    """
    m = cal.model
    info = {"model": spec, "calibrated": bool(cal.calibrated), "mass_unknown": _mass_unknown(spec, trial, static, mass_kg),
            "source": source_name(trial), "mass_kg": float(m.total_mass),  # the model's, whatever its origin
            "locked_coordinates": [c for c, lk in zip(m.coordinate_names, m.locked) if lk],
            "locked_values_rad": {k: float(v) for k, v in (m.metadata.get("locked_values") or {}).items()}}
    if cal.calibrated:
        info.update({"calibration_source": cal.source, "calibration_marker_rms_m": float(cal.marker_rms_m),
                     "height_m": float(cal.height_m), "mass_kg": float(cal.mass_kg),
                     "marker_protocol": cal.info.get("protocol"), "marker_labels_mapped": dict(cal.info.get("label_map") or {})})
    return info


#: Shortest time the plates must carry the whole body for :func:`mass_from_plates` to weigh it, s (about one step).
MIN_PLATE_MASS_DURATION_S = 0.5


def mass_from_plates(model, kin, trial, *, min_duration_s: float = MIN_PLATE_MASS_DURATION_S, contacts=None, measured=None):
    """Subject mass implied by the force plates: ``Σ F_z / Σ (g + z̈_CoM)`` over the frames where
    every foot the kinematics put on the floor stands on a plate.

    Parameters
    ----------
    model : gaitopt.model.model.Model
    kin : gaitopt.kinematics.types.Kinematics
    trial : gaitopt.io.trial.Trial
        With force plates.
    min_duration_s : float
        Shortest total duration of such frames for an estimate, s (default :data:`MIN_PLATE_MASS_DURATION_S`).
    contacts, measured : optional
        The feet's contacts (:func:`gaitopt.grf.detect_contacts`) and the plates assigned to them
        (:func:`gaitopt.grf.assign_plates_to_feet`) on ``kin``'s frames, when already at hand; found here otherwise.

    Returns
    -------
    mass_kg : float or None
        None when the plates carry the whole body for too short a time.
    n_frames : int
        Frames used.
    """
    contacts = detect_contacts(model, kin, plates=trial.forceplates) if contacts is None else contacts
    if measured is None:
        with warnings.catch_warnings():  # how a plate's load is shared between the feet does not change its total:
            warnings.simplefilter("ignore")  # the run's own assignment says it, once
            measured = assign_plates_to_feet(trial, model, kin.q, times=kin.times)
    meas = measured
    full = _fully_measured(contacts, meas)
    dt = float(np.median(np.diff(kin.times))) if kin.n_frames > 1 else 0.0
    if full.sum() * dt < min_duration_s:
        return None, int(full.sum())
    z = model.com_position(kin.q)[:, 2]
    zdd = np.gradient(np.gradient(z, kin.times), kin.times)
    g = float(np.linalg.norm(model.gravity_W))
    return float(meas.f_W[full, :, 2].sum() / np.sum(g + zdd[full])), int(full.sum())


def feet_beside_plates(model, kin, trial, measured, *, contacts=None) -> list:
    """Feet that stand partly on a plate: loaded on it, with active sole points beyond the loaded plates' outlines
    (:func:`gaitopt.grf.beside_plates`).

    There a plate reads only part of the foot's load: the per-foot GRF scores, the measured-GRF residuals and a
    consistent solve with the plates' loads are all off on those frames.  (A foot wholly beside the plates carries no
    plate load and is not counted: on a hybrid trial its load is simply not measured.)

    Parameters
    ----------
    model, kin, trial
        As :func:`mass_from_plates`.
    measured : gaitopt.grf.types.ContactLoads
        The plates assigned to the feet (:func:`gaitopt.grf.assign_plates_to_feet`), on the kinematics' frames.
    contacts : gaitopt.grf.contact.ContactState, optional
        The feet's contacts (:func:`gaitopt.grf.detect_contacts`), when already at hand.

    Returns
    -------
    list of dict
        Per flagged foot: ``side``, ``frames`` (flagged), ``stance_frames`` (in contact), ``max_distance_m`` (the
        farthest active sole point beyond the loaded plates' outlines), ``first_s``/``last_s`` and ``text`` (one line).
    """
    if not any(has_outline(p.corners_W) for p in trial.forceplates):
        return []  # plates without outlines (an OpenSim GRF file) are taken to cover the feet
    contacts = detect_contacts(model, kin, plates=trial.forceplates) if contacts is None else contacts
    beside, dist = beside_plates(contacts, trial.forceplates)
    out = []
    for j, side in enumerate(contacts.sides):
        on_plate = (measured.f_W[:, measured.sides.index(side), 2] > 20.0) if side in measured.sides else np.zeros(len(beside), bool)
        k = np.flatnonzero(beside[:, j] & on_plate)
        if not len(k):
            continue
        n_stance = int(np.sum(contacts.in_contact[:, j]))
        d = float(np.nanmax(dist[k, j]))
        t0, t1 = float(contacts.times[k[0]]), float(contacts.times[k[-1]])
        name = {"r": "right", "l": "left"}.get(side, side)
        out.append({"side": side, "frames": int(len(k)), "stance_frames": n_stance, "max_distance_m": d, "first_s": t0, "last_s": t1,
                    "text": f"the {name} foot stands up to {1000 * d:.0f} mm beside the loaded plates in {len(k)} of its {n_stance} "
                            f"frames in contact ({t0:.2f}-{t1:.2f} s): the plates read only part of its load there"})
    return out


def _mass_origin(model, trial, static, mass_kg) -> str:
    """Where a run's model mass comes from, in words (for messages)."""
    if isinstance(model, Model):
        return "the model given"
    if mass_kg:
        return "given: --mass"
    if getattr(trial.subject, "mass_kg", None):
        return f"from {Path(source_name(trial)).name}"
    if static is not None and getattr(static.subject, "mass_kg", None):
        return f"from the static trial {Path(source_name(static)).name}"
    if isinstance(model, Calibration):
        return "the subject's calibration"
    return "the model file's own" if str(model or "humanoid") not in SHIPPED_NAMES else "the shipped model's default"


def _mass_from_the_plates(model_info: dict) -> bool:
    """Whether the run took the subject's mass from the plates (:func:`_apply_plate_mass`)."""
    return str(model_info.get("mass_source") or "").startswith("force plates")


def _out_of_sync_text(sync: dict, *, mass_from_plates: bool) -> str:
    """The warning of plates whose loading is offset from the feet's contact (:func:`gaitopt.grf.plate_timing_offset`)."""
    ms = 1000 * sync["offset_s"]
    hurt = ("the subject mass taken from the plates, " if mass_from_plates else "") + "the measured-GRF residuals and scores"
    return (f"the plates load {abs(ms):.0f} ms {'later' if ms > 0 else 'earlier'} than the feet touch the floor by the markers "
            f"(median over {sync['windows']} plate window(s); a kinematic foot strike or foot off is within about "
            f"{1000 * sync['tolerance_s']:.0f} ms of the plates'): plates and markers look out of sync, and {hurt} are off "
            "(the gait events and cycles leave the plates out). "
            f"Check that the force data and the markers share one time origin (a GRF file's time column against the TRC's, "
            f"an analog offset in the C3D): moving the force data's times by about {-sync['offset_s']:+.3f} s lines them up")


def grf_scores(estimated, measured, *, body_weight_n: float, ap_direction_W=None) -> dict:
    """Estimated vs measured GRF per foot and axis over the frames where the measured foot is loaded.

    Parameters
    ----------
    estimated, measured : gaitopt.grf.types.ContactLoads
        Same times and sides.
    body_weight_n : float
        For the %BW errors.
    ap_direction_W : array_like, shape (2,), optional
        Horizontal direction of progression, world frame (:func:`gaitopt.grf.contact.walking_direction`): ``x`` is
        scored along it and ``y`` across it (to the left), whatever the lab's axes; default the world x and y.

    Returns
    -------
    dict
        ``{side: {axis: {"rmse_n", "rmse_bw", "r", "n_frames"}}, "cop_median_error_m": {side: ...}}``
        with axes ``x`` (anteroposterior), ``y`` (mediolateral), ``z`` (vertical).  In a lab whose axes are not along
        the walk (a walkway at 37° to them), the world's x and y mix both: ``gaitopt run`` passes the walking direction.
    """
    if ap_direction_W is not None:
        u = np.asarray(ap_direction_W, float)[:2]
        u = u / np.linalg.norm(u)
        R = np.array([[u[0], u[1], 0.0], [-u[1], u[0], 0.0], [0.0, 0.0, 1.0]])  # world -> (along, left, up)
        estimated = replace(estimated, f_W=estimated.f_W @ R.T)
        measured = replace(measured, f_W=measured.f_W @ R.T)
    out = {}
    cop = {}
    for j, side in enumerate(measured.sides):
        if side not in estimated.sides:
            continue
        k = estimated.sides.index(side)
        stance = measured.f_W[:, j, 2] > 20.0
        row = {}
        for c, axis in enumerate("xyz"):
            e = estimated.f_W[stance, k, c]
            m = measured.f_W[stance, j, c]
            if len(m) < 3:
                row[axis] = {"rmse_n": None, "rmse_bw": None, "r": None, "n_frames": int(len(m))}
                continue
            rmse = float(np.sqrt(np.mean((e - m) ** 2)))
            r = float(np.corrcoef(e, m)[0, 1]) if np.std(e) > 0 and np.std(m) > 0 else None
            row[axis] = {"rmse_n": rmse, "rmse_bw": rmse / body_weight_n, "r": r, "n_frames": int(len(m))}
        out[side] = row
        both = stance & np.all(np.isfinite(estimated.p_WCp[:, k, :2]), axis=1) & np.all(np.isfinite(measured.p_WCp[:, j, :2]), axis=1)
        d = np.linalg.norm(estimated.p_WCp[both, k, :2] - measured.p_WCp[both, j, :2], axis=1)
        cop[side] = float(np.median(d)) if len(d) else None
    out["cop_median_error_m"] = cop
    return out


def _residuals(jl, frames: np.ndarray | None = None) -> dict:
    """Pelvis residual magnitudes (RMS and peak, N and N·m) over ``frames`` (bool mask, default all)."""
    sel = np.ones(len(jl.times), dtype=bool) if frames is None else np.asarray(frames, dtype=bool)
    out = {"n_frames": int(sel.sum())}
    if not sel.any():
        return {**out, "force_rms_n": None, "force_peak_n": None, "moment_rms_nm": None, "moment_peak_nm": None}
    F = np.linalg.norm(jl.residual_force_W[sel], axis=1)
    M = np.linalg.norm(jl.residual_moment_W[sel], axis=1)
    return {
        **out,
        "force_rms_n": float(np.sqrt(np.mean(F**2))),
        "force_peak_n": float(np.max(F)),
        "moment_rms_nm": float(np.sqrt(np.mean(M**2))),
        "moment_peak_nm": float(np.max(M)),
    }


def _fully_measured(est, meas, threshold_n: float = 20.0) -> np.ndarray:
    """Frames where every foot the kinematics put on the floor is loaded on a plate (T,) bool.

    ``est``: the feet's contacts (``sides``, ``in_contact``: estimated loads or a contact state), or None for any plate
    loaded.

    Elsewhere a foot stands beside the plates, the measured loads are incomplete and their
    residuals say nothing about the model.
    """
    loaded = meas.f_W[:, :, 2] > threshold_n
    if est is None:
        return loaded.any(axis=1)
    need = np.zeros_like(loaded)
    for j, side in enumerate(meas.sides):
        if side in est.sides:
            need[:, j] = est.in_contact[:, est.sides.index(side)]
    return np.all(loaded | ~need, axis=1) & loaded.any(axis=1)


def _recording_warnings(fn):
    """Run ``fn`` (:func:`run`) recording its warnings: each is passed on to the caller as it would have been
    (category, file and line kept; once per text and line, as Python's default filter shows them) and the texts go into
    the result's ``summary["warnings"]``, for the report and ``summary.json`` to show what the command line printed."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with recording_warnings() as texts:
            res = fn(*args, **kwargs)
        # kept with their keys (not written), so that a later stage's text of the same finding is not added (write_results)
        return replace(res, summary={**res.summary, "warnings": texts})

    return wrapper


@_recording_warnings
def run(
    trial,
    *,
    model=None,
    static=None,
    grf: GrfMode = "both",
    markerset: str | None = None,
    ik: Literal["trajectory", "frame"] = "trajectory",
    cutoff_hz: float | str | None = "auto",
    marker_weights: dict | None = None,
    height_m: float | None = None,
    mass_kg: float | None = None,
    calibrate: bool = True,
    progress: bool = True,
    on_stage: Callable[[str], None] | None = None,
    consistent: bool = False,
    consistent_options: dict | None = None,
    ik_setup=None,
) -> Results:
    """Run the whole chain on one trial.

    Parameters
    ----------
    trial : gaitopt.io.trial.Trial, or str or path
        Markers in world, m; plates when measured GRF are wanted.  A path is read with
        :func:`gaitopt.io.read_trial` (C3D or TRC); a TRC's plates come from its GRF .mot with
        ``gaitopt.io.trial_with_storage_plates(read_trial(trc), grf_mot)`` (``gaitopt run --forces``).
    model : Model, Calibration, str or path, optional
        A :class:`gaitopt.model.model.Model`, a :class:`gaitopt.kinematics.Calibration` (its model is
        used and it is saved with the outputs as if :func:`run` had calibrated: a subject's calibration
        reused for its trials), an ``.osim``/``.sdf`` path (used as is), or a shipped
        name (default ``"humanoid"``, scaled to the trial's subject and calibrated when calibration
        is available).
    static : Trial, or str or path, optional
        Static trial for calibrating the shipped model (a path is read as ``trial``).
    grf : {"estimated", "measured", "both"}
        Which ground reaction loads feed inverse dynamics (default both; ``measured`` needs plates).
    markerset : str, optional
        Marker set of the shipped model (default: all sets, matched by name).
    ik : {"trajectory", "frame"}
        Whole-trial smooth IK (default), or per-frame IK low-passed at ``cutoff_hz`` and differentiated as
        OpenSim's ID tool does (:func:`gaitopt.kinematics.filtering.derivatives_like_opensim`, at the IK's frames):
        OpenSim's IK tool then its ID tool.
    cutoff_hz : float, "auto" or None
        Low-pass cut-off of the kinematics, Hz.  Default ``"auto"``: 8 × the stride frequency found in
        the markers (:func:`gaitopt.signal.stride_harmonic_cutoff`), so that a running trial keeps its
        faster motion (11.6 Hz on the shared running trial, stride 1.45 Hz) and a walking trial gets its
        own (6.5 Hz on subject01's walk, stride 0.81 Hz), whatever the sample rate; a trial whose markers
        show no periodic gait falls back to 6 Hz (OpenSim's walking practice) with a warning.  A number
        is used as given; None applies no low-pass at all (per-frame IK, interpolating
        quintic-spline derivatives: for noise-free data only).
    marker_weights : dict, optional
        IK weight per marker name (e.g. an OpenSim IK task set's, ``read_ik_setup(xml).marker_weights``);
        default 1 for every marker the model and the trial share.
    height_m, mass_kg : float, optional
        Subject stature (m) and mass (kg) for a shipped model; default from the trial's (or the
        static trial's) metadata, else the shipped model's defaults (with a warning for the mass).
    calibrate : bool
        Calibrate a shipped model to the subject (segment scales, marker offsets); default True.
    progress : bool
        Show progress bars.
    on_stage : callable, optional
        Called with each stage's name as it starts (for CLIs).
    consistent : bool
        Also run the dynamically consistent reconstruction (:func:`gaitopt.reconstruct.reconstruct`)
        from the IK and, with ``grf="measured"|"both"``, the measured plates; written as
        ``ik_consistent.mot``, ``grf_consistent.mot``/``.xml``, ``id_consistent.sto`` and summary key ``consistent``.
        Without plates the run's ``grf_estimated`` are the feet's known loads (``no_plate_loads="split"``); when the
        solve with them does not converge (no motion near the input kinematics balances them), it is solved again with
        free contact forces (``no_plate_loads="free"``), with a warning and ``consistent.split_loads_attempt`` in the
        summary, unless ``consistent_options`` names ``no_plate_loads`` (then its mode alone, raising on failure).
    consistent_options : dict, optional
        Keyword arguments of :func:`gaitopt.reconstruct.reconstruct` (e.g. ``{"segment_masses": ("femur_r",)}``).
    ik_setup : gaitopt.io.opensim.IKSetup or path, optional
        An OpenSim IK setup (``gaitopt run --ik-setup``): its coordinate tasks (``default_value``, ``manual_value``)
        join the IK objective as in OpenSim's IK tool (gait2392's setup holds subtalar and mtp at 0 with weight 1000),
        and its marker weights are used when ``marker_weights`` is not given.  Tasks ``from_file`` are refused: they
        need the setup's own coordinate file (``gaitopt ik --setup`` runs the setup as it is).  The consistent
        reconstruction does not take them.

    Returns
    -------
    Results

    Raises
    ------
    gaitopt.errors.MissingDataError
        ``grf="measured"`` on a trial without plates.
    """
    if grf not in ("estimated", "measured", "both"):
        raise ValueError(f"grf must be 'estimated', 'measured' or 'both', got {grf!r}")
    if isinstance(trial, (str, os.PathLike)):
        trial = read_trial(trial)
    if isinstance(static, (str, os.PathLike)):
        static = read_trial(static)
    if ik not in MIN_MOTION_FRAMES:
        raise ValueError(f"ik must be 'trajectory' or 'frame', got {ik!r}")
    if consistent and consistent_options:
        # checked now, not after IK, the GRF and the inverse dynamics
        import inspect

        from gaitopt.reconstruct import reconstruct

        params = inspect.signature(reconstruct).parameters
        known = set(params) - {"model", "trial", "kinematics", "measured", "marker_weights", "estimated", "progress"}
        unknown = sorted(set(consistent_options) - known)
        if unknown and not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):  # a wrapper's: cannot tell
            raise ValueError(f"consistent_options: {', '.join(unknown)} not options of gaitopt.reconstruct.reconstruct; "
                             f"its options are {', '.join(sorted(known))}")
    check_motion_frames(trial, ik)
    if ik_setup is not None:
        from gaitopt.io import read_ik_setup

        if not hasattr(ik_setup, "coordinate_tasks"):
            ik_setup = read_ik_setup(ik_setup)
        if marker_weights is None:
            marker_weights = ik_setup.marker_weights
        from_file = sorted(t.name for t in ik_setup.coordinate_tasks if t.apply and t.weight > 0 and t.value_type == "from_file")
        if from_file:
            raise InputFileError(f"{ik_setup.source}: coordinate tasks {', '.join(from_file)} take their values from the setup's "
                                 "coordinate file, which gaitopt run does not read: set them to default_value or manual_value, or "
                                 "run the setup as it is with gaitopt ik --setup")
    has_plates = len(trial.forceplates) > 0
    if grf == "measured" and not has_plates:
        raise MissingDataError(f"{source_name(trial)}: --grf measured needs force plates and this trial has none; use --grf estimated")
    timings = {}
    stages = []
    t_all = time.perf_counter()

    def stage(name):
        if on_stage:
            on_stage(name)
        stages.append(name)
        return time.perf_counter()

    # 1. The model: as given, or a shipped model calibrated to the subject.
    t0 = stage("model")
    mdl, calibration, model_info = _resolve_model(trial, model, static, markerset=markerset, calibrate=calibrate,
                                                  height_m=height_m, mass_kg=mass_kg)
    timings["model"] = time.perf_counter() - t0
    if consistent and (consistent_options or {}).get("segment_masses") is not None:
        # refused now, not after IK, the GRF and the inverse dynamics: a mistyped body, or no plates to estimate them with
        from gaitopt.reconstruct import check_segment_masses

        check_segment_masses(mdl, consistent_options["segment_masses"], measured=has_plates and grf in ("measured", "both"))

    # 2. Kinematics: IK at the chosen cut-off, then a trunk no marker sees held upright.
    t0 = stage("ik")
    fc, cutoff_info = choose_cutoff(trial, cutoff_hz)
    check_window_for_cutoff(trial, fc)
    tasks = coordinate_tasks_from_setup(ik_setup, mdl)[0] if ik_setup is not None else ()
    kin = _solve_kinematics(mdl, trial, fc, ik=ik, marker_weights=marker_weights, coordinate_tasks=tasks, progress=progress)
    check_marker_fit(kin, trial, model_info)
    # A trunk no marker sees was held locked to the pelvis by the IK; a walking trunk is stabilised in
    # space instead (Crosbie et al. 1997): hold it at its mean world orientation, for GRF and ID alike.
    trunk = unobserved_trunk_coordinates(mdl, kin)
    if trunk:
        kin = upright_trunk(mdl, kin, coordinates=trunk)
    timings["ik"] = time.perf_counter() - t0

    # 3. No mass in the file, but plates: every force scales with the mass, so take it from the plates.
    # The mass changes no length, so the calibrated geometry and the kinematics solved on it are kept, and so are the
    # feet's contacts found from the markers, found once here for the plates' checks (mass, sync, feet beside them).
    weigh = calibration is not None and has_plates and model_info.get("mass_unknown")
    contacts = (detect_contacts(mdl, kin, plates=trial.forceplates)
                if has_plates and (weigh or grf in ("measured", "both")) else None)
    if weigh:
        t0 = stage("mass_from_plates")
        mdl, calibration = _apply_plate_mass(mdl, calibration, kin, trial, model_info, contacts=contacts)
        timings["mass_from_plates"] = time.perf_counter() - t0

    # 4. Ground reaction loads: estimated from the kinematics, measured plates assigned to the feet.
    est = meas = None
    partial: list = []  # feet standing partly beside the loaded plates (feet_beside_plates)
    sync = None  # the plates' timing against the feet's contact (gaitopt.grf.plate_timing_offset)
    if grf in ("estimated", "both"):
        t0 = stage("grf_estimated")
        est = estimate_grf(mdl, kin, trunk="as-is")  # the trunk step is done above
        warn_if_no_contact(est.in_contact, source_name(trial), (
            f"the trial spans {float(kin.times[-1] - kin.times[0]):.2f} s, too short to show a stride, and the contact detection "
            "takes the feet's rest heights and the floor's (a treadmill belt's) speed from the motion: analyse at least a "
            "stride" if "no stride found" in str((cutoff_info or {}).get("method", "")) else
            "check the floor height and the model's sole points against the foot markers"))
        timings["grf_estimated"] = time.perf_counter() - t0
    if has_plates and grf in ("measured", "both"):
        t0 = stage("grf_measured")
        meas = assign_plates_to_feet(trial, mdl, kin.q, times=kin.times, estimate=est)
        if not weigh:  # a mass given, in the file or the model's: do the plates agree?
            check_mass_against_plates(mdl, kin, trial, model_info, contacts=contacts, measured=meas,
                                      origin=_mass_origin(model, trial, static, mass_kg))
        partial = feet_beside_plates(mdl, kin, trial, meas, contacts=contacts)
        for p in partial:
            warnings.warn(f"{source_name(trial)}: {p['text']}", stacklevel=2)
        sync = plate_timing_offset(contacts, trial.forceplates)
        if sync is not None and sync["out_of_sync"]:
            warnings.warn(f"{source_name(trial)}: {_out_of_sync_text(sync, mass_from_plates=_mass_from_the_plates(model_info))}", stacklevel=2)
        timings["grf_measured"] = time.perf_counter() - t0

    # 5. Inverse dynamics with each set of loads.
    id_est = id_meas = None
    t0 = stage("id")
    if est is not None:
        id_est = inverse_dynamics(mdl, kin, est, loads_source="estimated")
    if meas is not None:
        id_meas = inverse_dynamics(mdl, kin, meas, loads_source="measured")
    timings["id"] = time.perf_counter() - t0

    # ---- dynamically consistent reconstruction (gaitopt.reconstruct), optional
    recon = consistent_block = None
    if consistent:
        # deferred: the optional --consistent stage (a large module) costs nothing to runs without it
        from gaitopt.reconstruct import consistent_summary, reconstruct

        t0 = stage("consistent")
        # without plates, no_plate_loads="split" (the default) takes this run's split (grf_estimated.mot) as the feet's
        # known loads; when no motion near the input kinematics balances them (the solve does not converge: on 6 of the
        # 16 readable shared files with their plates hidden, Eb015pi and its three variants, TYPE-3 and 561xxa01), free
        # contact forces are solved for instead, and the summary and a warning say so (an explicit no_plate_loads raises)
        options = dict(consistent_options or {})
        fallback = meas is None and "no_plate_loads" not in options
        split_attempt = None
        bar = FrameProgress("consistent", enabled=progress, unit="iteration")  # a hybrid trial's QP takes seconds each
        try:
            try:
                recon = reconstruct(mdl, trial, kin, measured=meas, marker_weights=marker_weights, estimated=est if meas is None else None,
                                    progress=bar, **options)
            except SolveError as e:
                if meas is not None and sync is not None and sync["out_of_sync"]:  # the likeliest causes the data show: name them
                    raise SolveError(f"{e}; {_out_of_sync_text(sync, mass_from_plates=_mass_from_the_plates(model_info))}") from e
                if meas is not None and partial:
                    raise SolveError(f"{e}; the plates read only part of a foot's load: "
                                     + "; ".join(p["text"] for p in partial)) from e
                if not fallback:
                    raise
                split_attempt = str(e).strip().splitlines()[0]
                warnings.warn(f"{source_name(trial)}: --consistent without force plates: the estimated GRF (grf_estimated.mot) "
                              f"cannot be balanced by a motion near the input kinematics ({split_attempt}); solving for free contact "
                              "forces instead", stacklevel=2)
                recon = reconstruct(mdl, trial, kin, measured=None, marker_weights=marker_weights, progress=bar,
                                    **{**options, "no_plate_loads": "free"})
        finally:
            bar.close()
        full = _fully_measured(est, meas) if meas is not None else None
        consistent_block = consistent_summary(recon, before=id_meas if meas is not None else id_est, frames=full)
        split_loads = recon.info["options"].get("known_loads") == "split"
        consistent_block["loads"] = ("measured plates (free point forces off the plates)" if meas is not None else
                                     "estimated: the split's per-foot loads (grf_estimated.mot) as known loads" if split_loads else
                                     "estimated (free point forces)")
        if split_loads:
            consistent_block["note"] = ("without measured loads the split's per-foot loads (grf_estimated.mot) are the feet's known loads: "
                                        "grf_consistent.mot equals them and ik_consistent.mot obeys the equations of motion with them")
            consistent_block["split_contacts"] = recon.info.get("split_contacts")
        elif meas is None:
            # Measured, not assumed: studies/consistency_study.py --c3d --no-plates (README, "Without plates ...").
            consistent_block["note"] = ("without measured loads the consistent contact forces obey the equations of motion with "
                                        "ik_consistent.mot, but on walks this project was not tuned on they were further from force "
                                        "plates than grf_estimated.mot: use grf_estimated.mot for the forces themselves")
            if split_attempt is not None:
                consistent_block["split_loads_attempt"] = split_attempt
                consistent_block["note"] = ("the estimated GRF (grf_estimated.mot) could not be balanced by a motion near the input "
                                            "kinematics (split_loads_attempt), so free contact forces were solved for; "
                                            + consistent_block["note"])
            warnings.warn(f"{source_name(trial)}: --consistent without force plates: {consistent_block['note']}", stacklevel=2)
        timings["consistent"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_all

    results = Results(trial=trial, model=mdl, calibration=calibration, kinematics=kin, grf_estimated=est, grf_measured=meas,
                      id_estimated=id_est, id_measured=id_meas, timings_s=timings, stages_run=tuple(stages), consistent=recon)
    summary = build_summary(results, model_info=model_info, cutoff_info=cutoff_info, trunk=trunk)
    if meas is not None:
        summary["feet_beside_plates"] = [{k: v for k, v in p.items() if k != "text"} for p in partial]
        summary["plate_timing"] = sync
    if consistent_block is not None:
        summary["consistent"] = consistent_block
    return replace(results, summary=summary)


#: Median marker error (m) beyond which a fit does not describe the pose: skin markers move on the bone they track by up
#: to 2-4 cm (soft-tissue artefact, thigh the worst: Leardini et al. 2005, Gait Posture 21:212), so a fit whose typical
#: frame misses the markers by more than twice the largest of these is fitting something else (labels, units, frames).
MAX_MEDIAN_MARKER_RMS_M = 0.1


def check_marker_fit(kin, trial, model_info: dict | None = None) -> None:
    """Refuse kinematics whose markers the model does not fit (median per-frame RMS above :data:`MAX_MEDIAN_MARKER_RMS_M`).

    Parameters
    ----------
    kin : gaitopt.kinematics.Kinematics
    trial : gaitopt.io.Trial
        For the message (the file).
    model_info : dict, optional
        The run's model record: its ``marker_labels_mapped`` (file label -> model marker) is named in the message.

    Raises
    ------
    gaitopt.errors.SolveError
    """
    if kin.marker_rms is None or not np.isfinite(kin.marker_rms).any():
        return
    med = float(np.nanmedian(kin.marker_rms))
    if med <= MAX_MEDIAN_MARKER_RMS_M:
        return
    mapped = (model_info or {}).get("marker_labels_mapped") or {}
    shown = ", ".join(f"{a}->{b}" for a, b in list(mapped.items())[:6]) + (", ..." if len(mapped) > 6 else "")
    raise SolveError(f"{source_name(trial)}: the model does not fit the markers: median marker RMS {med * 1e3:.0f} mm over "
                     f"{kin.n_frames} frames, where skin markers stay within a few cm of the model's; check the marker labels"
                     + (f" (read as {shown})" if mapped else "") + ", the units and that the frames read sensibly "
                     "(gaitopt inspect FILE)")


def _solve_kinematics(mdl, trial, fc, *, ik, marker_weights, coordinate_tasks=(), progress):
    """IK at cut-off ``fc`` (Hz; None: per-frame IK with interpolating-spline derivatives)."""
    bar = FrameProgress("IK", enabled=progress)
    try:
        if fc is None:
            return _unfiltered_kinematics(solve_ik(mdl, trial, marker_weights=marker_weights, coordinate_tasks=coordinate_tasks, trim_unsupported=True, progress=bar))
        if ik == "trajectory":
            return solve_trajectory(mdl, trial, cutoff_hz=fc, marker_weights=marker_weights, coordinate_tasks=coordinate_tasks, progress=bar)
        # per frame, then low-passed and differentiated as OpenSim's ID tool does (its IK tool + ID tool), at the IK's frames
        kin = solve_ik(mdl, trial, marker_weights=marker_weights, coordinate_tasks=coordinate_tasks, trim_unsupported=True, progress=bar)
        q, qd, qdd = derivatives_like_opensim(kin.times, kin.q, fc, at=kin.times)
        return replace(kin, q=q, qd=qd, qdd=qdd, derivative_method=f"per-frame IK; OpenSim ID-tool filter: pad, IIR low-pass {fc:g} Hz, "
                                                                     "quintic spline derivatives")
    finally:
        bar.close()


#: Largest relative difference between the mass used and the plates' weighing of the subject taken as the weighing's own
#: error: a scale reads to < 1 %, clothes and shoes add 1-3 %, and the plates' estimate (:func:`mass_from_plates`) came within
#: 0.7-2.7 % of the files' masses on the 5 shared trials that give both; 10 % off is another mass (a typo, pounds, another
#: subject's file), and every force and moment of the model scales with it.
MASS_PLATES_TOLERANCE = 0.10


def check_mass_against_plates(mdl, kin, trial, model_info: dict | None = None, *, contacts=None, measured=None,
                              origin: str | None = None) -> float | None:
    """Warn when the plates weigh the subject more than :data:`MASS_PLATES_TOLERANCE` away from the model's mass.

    Parameters
    ----------
    mdl : gaitopt.model.model.Model
    kin : gaitopt.kinematics.types.Kinematics
    trial : gaitopt.io.trial.Trial
        With force plates.
    model_info : dict, optional
        Gets ``mass_from_plates_kg``; its ``mass_source`` (if any) is named in the warning.
    contacts, measured : optional
        As :func:`mass_from_plates`.
    origin : str, optional
        Where the model's mass came from, for the warning (e.g. ``"given: --mass"``).

    Returns
    -------
    float or None
        The plates' mass, kg (None when they carry the whole body too briefly to weigh it).
    """
    m_plates, _ = mass_from_plates(mdl, kin, trial, contacts=contacts, measured=measured)
    if m_plates is None:
        return None
    if model_info is not None:
        model_info["mass_from_plates_kg"] = float(m_plates)
    m = float(mdl.total_mass)
    if abs(m - m_plates) > MASS_PLATES_TOLERANCE * m_plates:
        src = origin or (model_info or {}).get("mass_source") or "given, from the file or the model file"
        warnings.warn(f"{source_name(trial)}: the force plates weigh the subject at {m_plates:.1f} kg, but the model's mass is {m:.1f} kg "
                      f"({src}): every force and moment of the model scales with its mass, so the measured-GRF residuals are "
                      "off; check the mass (kg, not lb) and that the trial and plates are this subject's", stacklevel=3)
    return float(m_plates)


def _apply_plate_mass(mdl, calibration, kin, trial, model_info, *, contacts=None):
    """The model at the mass the plates imply (:func:`mass_from_plates`), same geometry; ``model_info`` updated."""
    m_est, n_used = mass_from_plates(mdl, kin, trial, contacts=contacts)
    if m_est is None:
        dt = float(np.median(np.diff(kin.times))) if kin.n_frames > 1 else 0.0
        model_info["mass_plates_frames"] = n_used
        warnings.warn(f"{source_name(trial)}: the file gives no subject mass and the force plates carry the whole body in only "
                      f"{n_used} frames ({n_used * dt:.2f} s, less than the {MIN_PLATE_MASS_DURATION_S:g} s an estimate needs): the shipped model's default "
                      f"mass {mdl.total_mass:.1f} kg is used and every force and moment scales with it: pass the subject's mass "
                      "(gaitopt run --mass KG)", stacklevel=3)
        return mdl, calibration
    calibration = calibration.with_mass(m_est)
    mdl = calibration.model
    model_info["mass_unknown"] = False
    model_info["mass_kg"] = float(mdl.total_mass)
    model_info["mass_source"] = f"force plates ({n_used} frames with every foot in contact on a plate)"
    warnings.warn(f"{source_name(trial)}: no subject mass in the file: {mdl.total_mass:.1f} kg from the force plates "
                  f"({n_used} frames); pass --mass to override", stacklevel=3)
    return mdl, calibration


#: Fewest frames of a motion trial, as the IK mode's own stage takes them: trajectory IK's second differences
#: (:data:`gaitopt.kinematics.trajectory.MIN_FRAMES`, ``ik="trajectory"``), OpenSim's ID-tool filtering
#: (:data:`gaitopt.kinematics.filtering.MIN_SAMPLES`, ``ik="frame"``).
MIN_MOTION_FRAMES = {"trajectory": TRAJECTORY_MIN_FRAMES, "frame": FILTER_MIN_SAMPLES}


def check_motion_frames(trial, ik: str = "trajectory") -> None:
    """Refuse a trial with too few frames for a motion (a static trial, or a time range a few frames long).

    Parameters
    ----------
    trial : gaitopt.io.trial.Trial
    ik : {"trajectory", "frame"}
        The IK mode (:data:`MIN_MOTION_FRAMES`).

    Raises
    ------
    InputFileError
        Fewer frames than the mode needs; a one-frame file is named as a static trial.
    MissingDataError
        No marker has a position in any frame.
    """
    n, need = len(trial.times), MIN_MOTION_FRAMES.get(ik, 3)
    p = np.asarray(trial.p_WM, float)
    if n and (p.size == 0 or not np.isfinite(p).all(axis=-1).any()):
        raise MissingDataError(f"{source_name(trial)}: no marker has a position in any of its {n} frames ({p.shape[1] if p.ndim == 3 else 0} "
                               "marker labels, every sample missing): there is nothing to fit; export the file again with its "
                               "reconstructed markers")
    if n >= need:
        return
    why = (f"OpenSim's ID-tool filter and spline derivatives, --ik frame, need {need} samples" if ik == "frame" else
           f"inverse dynamics needs accelerations, a second difference of {need} frames")
    hint = ("; a one-frame file is a static (calibration) trial: give it as the static trial (--static)" if n == 1 else
            "; give a longer --time-range")
    raise InputFileError(f"{source_name(trial)}: {n} frame{'s' if n != 1 else ''}, a motion needs at least {need} ({why}){hint}")


def build_summary(results: Results, *, model_info: dict, cutoff_info: dict, trunk=()) -> dict:
    """The content of ``summary.json`` for a run (keys in the README).

    Parameters
    ----------
    results : Results
        The run's stage outputs and timings (``summary`` is not read).
    model_info : dict
        What :func:`run` recorded about the model (``model`` key).
    cutoff_info : dict
        From :func:`choose_cutoff` (``cutoff`` key).
    trunk : sequence of str
        Trunk coordinates held upright after the IK.

    Returns
    -------
    dict
    """
    r = results
    kin, est, meas = r.kinematics, r.grf_estimated, r.grf_measured
    bw = r.model.total_mass * STANDARD_GRAVITY
    return {
        "source": source_name(r.trial, ""),
        "trial_time_range_s": [float(r.trial.times[0]), float(r.trial.times[-1])] if len(r.trial.times) else None,
        "n_frames": int(kin.n_frames),
        "model": model_info,
        "marker_rms_m": float(np.nanmean(kin.marker_rms)) if kin.marker_rms is not None else None,
        "marker_max_m": float(np.nanmax(kin.marker_max)) if kin.marker_max is not None else None,
        "derivatives": kin.derivative_method,
        "ik": {**run_info(kin), "trunk_held_upright": list(trunk)},
        "cutoff": cutoff_info,
        "grf": (grf_scores(est, meas, body_weight_n=bw, ap_direction_W=walking_direction(r.model, np.asarray(kin.q)))
                if (est is not None and meas is not None) else None),
        "residuals": _residual_summary(est, meas, r.id_estimated, r.id_measured, supported=kin.info.get("pose_supported"),
                                       interior=away_from_ends(kin.times, (cutoff_info or {}).get("cutoff_hz"))),
        "timings_s": r.timings_s,
        "stages_run": list(r.stages_run),
    }


def _residual_summary(est, meas, id_est, id_meas, supported=None, interior=None) -> dict:
    """Residual summaries; frames whose pose the markers do not determine (bridged gaps, ``supported`` False) and
    frames near the trial's ends (``interior`` False: :func:`gaitopt.signal.away_from_ends`, where the smoothed
    accelerations are the smoother's end conditions) are left out of every figure."""
    out = {}
    sup = None if supported is None else np.asarray(supported, dtype=bool)
    if interior is not None:
        sup = np.asarray(interior, bool) if sup is None else sup & np.asarray(interior, bool)
    if id_est is not None:
        out["estimated"] = _residuals(id_est, sup)
    if id_meas is not None:
        full = _fully_measured(est, meas)
        if sup is not None:
            full = full & sup
        out["measured"] = _residuals(id_meas, full)
        out["measured"]["frames"] = "frames where every foot in contact is on a plate" + (", away from the trial's ends" if interior is not None else "")
        if id_est is not None:
            out["estimated_on_measured_frames"] = _residuals(id_est, full)
    if interior is not None:
        for block in out.values():
            block["frames_left_out_at_the_ends"] = int(np.sum(~np.asarray(interior, bool)))
    return out


def choose_cutoff(trial, cutoff_hz) -> tuple:
    """Resolve the kinematics cut-off: a number as given, ``"auto"`` from the stride frequency, None for none.

    Parameters
    ----------
    trial : gaitopt.io.trial.Trial
    cutoff_hz : float, "auto" or None

    Returns
    -------
    cutoff : float or None
        Hz.
    info : dict
        ``{"cutoff_hz", "method"}`` and, for ``"auto"``, ``stride_hz`` (the stride frequency found in the
        markers, Hz), ``stride_correlation`` and ``harmonics``
        (:func:`gaitopt.signal.stride_harmonic_cutoff`).  Winter's residual analysis
        (:func:`gaitopt.signal.residual_analysis_cutoff`, the default before) is no longer used: its
        cut-off rises with the sample rate for the same motion.

    Notes
    -----
    ``"auto"`` on a trial whose markers show no periodic gait (too short for one stride, or not
    repeating) warns and uses :data:`gaitopt.kinematics.DEFAULT_CUTOFF_HZ` (6 Hz, walking practice);
    ``info["method"]`` says so.
    """
    if cutoff_hz is None:
        return None, {"cutoff_hz": None, "method": "none (interpolating spline)"}
    if isinstance(cutoff_hz, str):
        if cutoff_hz != "auto":
            raise ValueError(f"cutoff_hz must be a number, 'auto' or None, got {cutoff_hz!r}")
        try:
            fc, d = stride_harmonic_cutoff(trial.p_WM, trial.rate_hz)
        except ValueError as e:
            fc = min(DEFAULT_CUTOFF_HZ, 0.25 * trial.rate_hz)
            warnings.warn(f"{source_name(trial)}: the kinematics cut-off cannot be chosen from the markers ({e}); "
                          f"using {fc:g} Hz (give --cutoff HZ to choose)", stacklevel=3)
            return fc, {"cutoff_hz": fc, "method": f"{fc:g} Hz default: no stride found in the markers ({e})"}
        method = f"stride harmonics ({d['harmonics']:g} x the stride frequency)"
        if d.get("capped_at_quarter_rate"):
            method += f", capped at a quarter of the {trial.rate_hz:g} Hz marker rate"
        return fc, {"cutoff_hz": fc, "method": method, **d}
    fc = float(cutoff_hz)
    if not 0 < fc < trial.rate_hz / 2:
        raise ValueError(f"cutoff_hz {fc:g} must be above 0 and below half the marker rate ({trial.rate_hz / 2:g} Hz); "
                         "None for no low-pass")
    return fc, {"cutoff_hz": fc, "method": "given"}


def check_window_for_cutoff(trial, cutoff_hz: float | None) -> bool:
    """Warn when the trial is shorter than one period of the kinematics' cut-off; True when it is.

    A motion low-passed at ``f_c`` varies on time scales of ``1/f_c`` and longer: within a shorter window its
    accelerations are set by the filter's ends rather than by the markers (a flight phase's free fall, 9.81 m/s²,
    comes out near zero), so the forces and residuals derived from them are not the motion's.

    Parameters
    ----------
    trial : gaitopt.io.trial.Trial
    cutoff_hz : float or None
        None (no low-pass) is never too short.

    Returns
    -------
    bool
    """
    if not cutoff_hz or len(trial.times) < 2:
        return False
    span = float(trial.times[-1] - trial.times[0])
    if span >= 1.0 / cutoff_hz:
        return False
    warnings.warn(f"{source_name(trial)}: the trial spans {span:.3f} s, less than one period of the kinematics cut-off "
                  f"({cutoff_hz:g} Hz: {1 / cutoff_hz:.3f} s): the low-passed motion cannot follow the accelerations within it "
                  "(a flight phase's free fall comes out near zero), so its forces and residuals are not the motion's; analyse a "
                  f"window of at least {1 / cutoff_hz:.2f} s, or give --cutoff none", stacklevel=3)
    return True


def _unfiltered_kinematics(kin):
    """Per-frame IK with derivatives from an interpolating quintic spline (no low-pass)."""
    qd, qdd = spline_derivatives(kin.q, kin.times)
    return replace(kin, qd=qd, qdd=qdd, derivative_method="per-frame IK, interpolating quintic spline (no low-pass)")


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def write_results(results: Results, out_dir, *, plots: bool = True, report: bool = True, replay: bool = True, gait: bool = True,
                  extra: dict | None = None) -> Path:
    """Write a run's files into ``out_dir`` atomically: everything goes to a temporary sibling
    folder first, which replaces ``out_dir`` only when every file is written.

    Files: ``ik.mot``, ``marker_errors.sto``, ``grf_estimated.mot`` + ``.xml``, ``id_estimated_grf.sto``,
    ``id_measured_grf.sto`` (when plates exist), the consistent reconstruction's files (``model_consistent.osim`` for an
    ``.osim`` model), ``cycles.csv``, ``spatiotemporal.csv``, ``events.csv`` (:mod:`gaitopt.gait`),
    ``summary.json``, SVG figures, ``report.html``, ``replay.html``.

    Parameters
    ----------
    results : Results
    out_dir : path-like
    plots, report, replay : bool
        Write the figures / ``report.html`` / ``replay.html`` (default all).
    gait : bool
        Run the gait analysis and write ``events.csv``, ``cycles.csv``, ``spatiotemporal.csv`` (default True).
    extra : dict, optional
        Extra entries merged into ``summary.json`` (e.g. the demo's accuracy against the truth).

    Returns
    -------
    pathlib.Path
        ``out_dir``.

    Raises
    ------
    InputFileError
        ``out_dir`` is an existing file, or a folder holding other files that is not an earlier gaitopt output (no
        ``summary.json``): the results replace the whole folder.
    """
    out_dir = check_results_folder(out_dir, option="out_dir")  # never a user's file or a folder of other files
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.partial-", dir=out_dir.parent))
    try:
        r = results
        units = list(r.model.coordinate_units)
        write_ik_outputs(r.kinematics, r.model, tmp / "ik.mot", tmp / "marker_errors.sto")
        if r.calibration is not None and r.calibration.calibrated:
            r.calibration.save(tmp / "calibrated_model")
        if r.grf_estimated is not None:
            write_grf(r.grf_estimated, tmp, stem="grf_estimated")
        if r.id_estimated is not None:
            write_id_storage(tmp / "id_estimated_grf.sto", r.id_estimated, units)
        if r.id_measured is not None:
            write_id_storage(tmp / "id_measured_grf.sto", r.id_measured, units)
        if r.consistent is not None:
            # deferred: the optional --consistent stage (a large module) costs nothing to runs without it
            from gaitopt.reconstruct import write_consistent, write_consistent_osim

            write_consistent(r.consistent, tmp)
            if (r.model.metadata or {}).get("format") == "osim" and r.model.source:
                write_consistent_osim(r.model.source, r.consistent.model, tmp / "model_consistent.osim")
        summary = dict(r.summary)
        if extra:
            summary.update(extra)
        # Gait analysis (gaitopt.gait): events, cycles, spatio-temporal parameters -> CSV files and summary blocks.
        analysis = None
        if gait:
            with recording_warnings() as gait_warnings:  # the gait analysis's own findings join the run's in summary.json
                analysis, gait_summary = write_gait_outputs(tmp, r)
            summary.update(gait_summary)
            summary["warnings"] = merge_warnings(summary.get("warnings") or [], gait_warnings)
        figures = []
        if plots:
            figures = P.write_figures(tmp, r, gait=analysis, reference=(extra or {}).get("_reference_kinematics"))
        summary = {k: v for k, v in summary.items() if not k.startswith("_")}
        atomic_write_text(tmp / "summary.json", json.dumps(summary, indent=2, default=_json_default))
        if report:
            write_report(tmp / "report.html", title=f"gaitopt: {Path(str(summary.get('source', 'trial'))).name}", summary=json.loads(json.dumps(summary, default=_json_default)), figures=figures,
                         results=r, gait=analysis, replay=replay)
        if replay:
            loads = {k: v for k, v in (("estimated", r.grf_estimated), ("measured", r.grf_measured)) if v is not None}
            idx = _trial_rows(r.trial.times, r.kinematics.times)
            write_replay(tmp / "replay.html", r.model, r.kinematics.times, r.kinematics.q, markers_W=r.trial.p_WM[idx], loads=loads)
        # Swap in atomically: the old folder (if any) is removed only after the new one is complete.
        publish_mode(tmp)
        if out_dir.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.old-", dir=out_dir.parent))
            os.replace(out_dir, old / out_dir.name)
            os.replace(tmp, out_dir)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def _trial_rows(trial_times, kin_times):
    """Row of the trial nearest to each kinematics time (kinematics may cover a sub-range)."""
    trial_times = np.asarray(trial_times)
    idx = np.searchsorted(trial_times, kin_times)
    idx = np.clip(idx, 0, len(trial_times) - 1)
    prev = np.clip(idx - 1, 0, len(trial_times) - 1)
    better = np.abs(trial_times[prev] - kin_times) < np.abs(trial_times[idx] - kin_times)
    return np.where(better, prev, idx)
