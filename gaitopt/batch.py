"""A lab's whole study in one call: every C3D/TRC trial under some folders, on all cores, resumable.

::

    from concurrent.futures import ProcessPoolExecutor
    import gaitopt.batch as B

    trials = B.discover_trials(["study/"])                   # TrialSpec per dynamic trial, static paired
    result = B.run_batch(trials, "out/", workers=2)          # or executor=Client(addr).get_executor()
    result.n_failed, result.outcomes[0].row["marker_rms_m"]

What it does, per study:

- **Discovery** (:func:`discover_trials`): ``.c3d`` and ``.trc`` files under the given folders
  (recursively). A trial's *subject* is the folder that holds it (``group_by="folder"``), or the
  C3D's ``SUBJECTS:NAMES`` (``group_by="metadata"``; the folder when the file has none). A file is
  a *static* trial when the C3D says so (``SUBJECTS:IS_STATIC`` = 1), when its name matches
  ``static_pattern`` (a glob such as ``"*_st.c3d"``), or, without a pattern, when its stem contains
  ``static``, ``calib`` or ``cal`` as a word part (``Static1``, ``PiG_Calibration``, ``s01_cal``; not ``calf_raise``). Each subject's static
  trial (the first by name if several) is paired with every dynamic trial of the subject. A TRC
  trial ``X.trc`` with an ``X_grf.mot`` beside it gets those measured loads (as
  ``gaitopt run X.trc --forces X_grf.mot``).
- **Calibration once per subject**: with a shipped model and a static trial, the static trial is
  calibrated once (``gaitopt.kinematics.calibrate``, as ``gaitopt run --static`` does first) and each
  trial of the subject goes through ``gaitopt.kinematics.calibrate_for_trial(...,
  static_calibration=...)``: the subject's calibration as is, or refined on the trial when markers
  moved relative to the static trial or are unknown to it, exactly as ``gaitopt run --static``; then
  ``gaitopt.pipeline.run(trial, model=calibration)`` (the plate mass taken as ``gaitopt run`` does when
  no file gives one). A trial whose calibration inputs differ from the subject's (another marker set
  detected, another stature or mass) is calibrated on its own. Model files (``.osim``...) are loaded
  once per worker. Subject calibrations are queued first and a subject's trials as soon as its
  calibration is back; trials that need none start at once, longest first.
- **Outputs**: ``OUT/<subject>/<trial>/`` written by ``gaitopt.pipeline.write_results`` (the same
  files as ``gaitopt run``, written atomically), ``OUT/batch.csv`` (one row per trial, see
  :data:`CSV_COLUMNS`), ``OUT/index.html`` (every report with its status), ``OUT/cycles.csv`` (the
  trials' ``cycles.csv`` files concatenated, with ``trial`` and ``subject`` columns) when any trial
  folder has one, and ``OUT/.batch/`` (per-trial state for ``resume``).
- **Faults**: a trial that raises (corrupt or unsupported file, solver failure), exceeds
  ``timeout_s``, or whose worker process dies, is ``failed`` with a one-line error; the others go
  on. When a worker dies while one trial runs, that trial failed; when several were running, they
  are re-run one at a time and a trial whose worker dies again is failed. A pool this module
  created is recreated after a worker death.
- **Resume**: a trial is skipped when its state file records ``ok`` with the same content hash
  (trial, static, forces, IK setup and model files, the options, the gaitopt version) and every
  output file it lists still exists; failed trials are re-run.
- **Determinism**: workers pin BLAS to one thread (environment variables before numpy loads in a
  spawned worker, and OpenBLAS' own ``set_num_threads`` when it is already loaded), so outputs do
  not depend on the number of workers or on the executor.
"""

from __future__ import annotations

import csv
import fnmatch
import hashlib
import html
import io
import json
import math
import os
import re
import signal
import sys
import tempfile
import threading
import time
import traceback
import warnings
from concurrent.futures import FIRST_COMPLETED, Executor, wait
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable, Literal, Sequence

import gaitopt
from gaitopt import _c3d_spawn
from gaitopt._blas import BLAS_ENV_VARS, pin_blas_threads
from gaitopt._shipped import HEIGHT_RANGE_M, MASS_RANGE_KG, SHIPPED_NAMES
from gaitopt.errors import GaitoptError, InputFileError, MissingDataError, merge_warnings, warning_texts

__all__ = [
    "RunOptions",
    "TrialSpec",
    "TrialOutcome",
    "BatchResult",
    "CSV_COLUMNS",
    "discover_trials",
    "run_batch",
    "local_executor",
    "pin_blas_threads",
]

TRIAL_SUFFIXES = (".c3d", ".trc")
_STATIC_WORD = re.compile(r"(^|[^a-z])(static|cal(ib|[^a-z]|$))", re.IGNORECASE)  # Static1, PiG_Calibration, s01_cal; not calf_raise

CSV_COLUMNS = (
    "trial", "subject", "status", "error", "source", "static", "n_frames",
    "marker_rms_m", "marker_max_m",
    "grf_r_x_rmse_bw", "grf_r_y_rmse_bw", "grf_r_z_rmse_bw", "grf_r_z_r",
    "grf_l_x_rmse_bw", "grf_l_y_rmse_bw", "grf_l_z_rmse_bw", "grf_l_z_r",
    "residual_force_rms_n_estimated", "residual_moment_rms_nm_estimated",
    "residual_force_rms_n_measured", "residual_moment_rms_nm_measured",
    "consistent_loads", "consistent_residual_force_rms_n", "consistent_residual_moment_rms_nm", "consistent_marker_rms_m",
    "consistent_max_rotation_change_deg", "consistent_mass_kg", "consistent_iterations",
    "cycles_deviation_deg", "cycles_deviation_subject_deg", "calibration", "time_model_s", "time_ik_s", "time_grf_s", "time_id_s", "time_consistent_s", "time_write_s", "time_total_s",
    "worker", "worker_max_rss_mb", "resumed", "warnings",
)
"""Columns of ``batch.csv``: marker RMS/max (m), GRF RMSE (fraction of body weight) and Pearson r per
foot (``r``/``l``) and axis (x anteroposterior, y mediolateral, z vertical; empty without plates),
pelvis residual RMS (N, N·m) with estimated and measured GRF; with ``--consistent``, the consistent reconstruction's
loads (``measured`` or ``estimated``), its pelvis residual RMS (N, N·m), marker RMS (m), largest coordinate RMS change from
IK (deg), total mass after (kg) and iterations; ``cycles_deviation_deg``, the trial's kinematic deviation from the study's
other trials (:func:`cycle_deviations`; empty without gait cycles), ``cycles_deviation_subject_deg`` from its subject's
other trials (:func:`subject_cycle_deviations`); stage wall times (s), how the model was
calibrated, the worker's host:pid and its peak resident memory so far (MB), whether the row was carried over by ``resume``, and the warnings
the trial raised (`` | `` separated)."""


# ----------------------------------------------------------------------------- options and specs
@dataclass(frozen=True)
class RunOptions:
    """The ``gaitopt run`` options applied to every trial of a batch.

    Attributes
    ----------
    model : str or None
        Shipped model name (default ``"humanoid"``) or an ``.osim``/``.sdf``/``.urdf`` path used as is.
    markerset : str or None
    grf : {"estimated", "measured", "both"}
        ``both`` becomes ``estimated`` for a trial without plates (as ``gaitopt run``).
    mass_kg, height_m : float or None
        Subject mass (kg) and stature (m) for every trial (default: from the files).
    ik_setup : str or None
        OpenSim IK setup whose task-set weights are used.
    cutoff : float, "auto" or None
        Kinematics cut-off, Hz; default ``"auto"`` (8 x each trial's stride frequency, as ``gaitopt run``); None for no low-pass.
    calibrate : bool
        Calibrate the shipped model (default True).
    replay : bool
        Write ``replay.html`` (default True).
    plots : bool
        Write the SVG figures (default True; about half the write time of a short trial).
    ik : {"trajectory", "frame"}
        Whole-trial smooth IK (default) or per-frame IK low-passed as OpenSim's ID tool does
        (``gaitopt.pipeline.run(ik=...)``).
    outputs : {"all", "ik-id"}
        Every output of ``gaitopt run`` (default), or only the IK, GRF and ID files and ``summary.json``
        (no gait analysis, figures, report or replay: what OpenSim's IK and ID tools write).
    consistent : bool
        Also run the dynamically consistent reconstruction (``gaitopt run --consistent``; default False).
    segment_masses : tuple of str, "all" or None
        With ``consistent`` (implied): bodies whose mass scale factors are estimated (``--segment-masses``).
    keep_labels : bool
        Read the markers as the files label them, without the readers' label repairs (``--keep-labels``; default False).
    """

    model: str | None = None
    markerset: str | None = None
    grf: str = "both"
    mass_kg: float | None = None
    height_m: float | None = None
    ik_setup: str | None = None
    cutoff: float | str | None = "auto"
    calibrate: bool = True
    replay: bool = True
    plots: bool = True
    ik: str = "trajectory"
    outputs: str = "all"
    consistent: bool = False
    segment_masses: tuple | str | None = None
    keep_labels: bool = False

    def __post_init__(self):
        for name, allowed in (("grf", ("estimated", "measured", "both")), ("ik", ("trajectory", "frame")), ("outputs", ("all", "ik-id"))):
            if getattr(self, name) not in allowed:
                raise ValueError(f"RunOptions.{name} must be one of {', '.join(map(repr, allowed))}, got {getattr(self, name)!r}")
        c = self.cutoff
        if not (c is None or c == "auto" or (isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) and c > 0)):
            raise ValueError(f"RunOptions.cutoff must be a positive number of Hz, 'auto' or None, got {c!r}")
        (m0, m1), (h0, h1) = MASS_RANGE_KG, HEIGHT_RANGE_M  # the CLI's --mass and --height ranges
        for name, ok, rule in (("mass_kg", lambda v: m0 < v <= m1, f"above {m0:g} and at most {m1:g} kg"),
                               ("height_m", lambda v: h0 <= v <= h1, f"between {h0:g} and {h1:g} m")):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool) and ok(v)):
                raise ValueError(f"RunOptions.{name} must be {rule}, got {v!r}")
        if self.outputs == "ik-id" and (self.consistent or self.segment_masses is not None):
            raise ValueError("consistent / segment_masses with outputs='ik-id': ik-id writes the IK and ID files only, "
                             "not the consistent reconstruction's; use outputs='all'")
        if not self.is_shipped():
            given = [n for n, v in (("mass_kg", self.mass_kg), ("height_m", self.height_m), ("markerset", self.markerset)) if v is not None]
            if given:  # they size and calibrate a shipped model; a model file is used as it is
                raise InputFileError(f"{self.model}: a model file is used as it is (its own segments and masses), so "
                                     f"{', '.join(given)} would not be used; drop them, or scale the model (OpenSim's Scale tool)")
        if isinstance(self.segment_masses, list):  # from asdict() through a worker's JSON-like payload
            object.__setattr__(self, "segment_masses", tuple(self.segment_masses))

    def consistent_run(self) -> tuple[bool, dict | None]:
        """``(consistent, consistent_options)`` as :func:`gaitopt.pipeline.run` takes them."""
        if self.segment_masses is not None:
            return True, {"segment_masses": self.segment_masses}
        return bool(self.consistent), None

    def model_spec(self) -> str:
        """The model argument as ``gaitopt run`` passes it on (``"humanoid"`` by default)."""
        return str(self.model or "humanoid")

    def is_shipped(self) -> bool:
        """True for a shipped model name (calibrated per subject)."""
        return self.model_spec() in SHIPPED_NAMES


@dataclass(frozen=True)
class TrialSpec:
    """One dynamic trial to run.

    Attributes
    ----------
    name : str
        Output folder name (the file stem; ``<stem>_<ext>`` when two files of a subject share a stem).
    subject : str
        Subject folder name.
    path : str
        The C3D/TRC file.
    static : str or None
        The subject's static trial.
    forces : str or None
        Measured loads for a TRC trial (``<stem>_grf.mot`` beside it).
    """

    name: str
    subject: str
    path: str
    static: str | None = None
    forces: str | None = None

    @property
    def key(self) -> str:
        """``<subject>/<trial>``: unique within a batch."""
        return f"{self.subject}/{self.name}"


@dataclass(frozen=True)
class TrialOutcome:
    """What happened to one trial.

    Attributes
    ----------
    spec : TrialSpec
    status : {"ok", "failed"}
    error : str
        One line; empty when ok.
    row : dict
        The trial's ``batch.csv`` row (keys :data:`CSV_COLUMNS`).
    out_dir : pathlib.Path
        ``OUT/<subject>/<trial>``.
    resumed : bool
        Skipped by ``resume`` (outputs of an earlier run kept).
    cycle_means : dict or None
        ``"variable|side" -> list of 101 floats``: the trial's ``cycles.csv`` averaged over its cycles for the study
        figure's variables, computed by the worker (:func:`study_curves` reads the file where it is None).
    """

    spec: TrialSpec
    status: str
    error: str
    row: dict
    out_dir: Path
    resumed: bool = False
    cycle_means: dict | None = None


@dataclass(frozen=True)
class BatchResult:
    """A finished batch.

    Attributes
    ----------
    out_dir : pathlib.Path
    outcomes : tuple of TrialOutcome
        In the order of the trial specs.
    wall_s : float
        Wall time of :func:`run_batch`, s.
    n_calibrations : int
        Subject calibrations run (not counting trials that had to calibrate on their own).
    """

    out_dir: Path
    outcomes: tuple
    wall_s: float
    n_calibrations: int = 0

    @property
    def n_ok(self) -> int:
        """Trials with status ok."""
        return sum(o.status == "ok" for o in self.outcomes)

    @property
    def n_failed(self) -> int:
        """Trials with status failed."""
        return sum(o.status != "ok" for o in self.outcomes)

    @property
    def n_resumed(self) -> int:
        """Trials skipped by resume."""
        return sum(o.resumed for o in self.outcomes)


# ----------------------------------------------------------------------------- discovery
def _c3d_flags(path: Path) -> dict:
    """``SUBJECTS:IS_STATIC`` from the C3D parameter section (pure Python, no ezc3d); {} when unreadable."""
    try:
        # standard library only (not gaitopt.io, which loads numpy): the parent of a batch finds the trials while
        # its workers start, and leaves the cores to them
        from gaitopt._c3d_check import check_c3d_structure

        return dict(check_c3d_structure(path).parameters)
    except Exception:  # a broken file is reported by its own trial
        return {}


def _c3d_subject_name(path: Path) -> str | None:
    try:
        # deferred: a spawned worker imports this module before _init_worker pins BLAS (numpy not loaded yet)
        from gaitopt.io import read_trial

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return read_trial(path).subject.name
    except Exception:
        return None


def _safe_name(s: str) -> str:
    """A subject or trial name as a folder name: letters (any script) and digits kept, other runs of characters ``_``."""
    s = re.sub(r"[^\w.-]+", "_", s.strip()).strip("._")
    return s or "subject"


def _folder_labels(folders) -> dict:
    """A subject name per trial folder: its own name, or with as many parent folders as it takes to tell it from the
    other folders of that name (``S01/day1`` and ``S02/day1`` are subjects ``S01_day1`` and ``S02_day1``, not one
    subject ``day1``), made safe for a file system (:func:`_safe_name`)."""
    folders = sorted(folders)
    depth = {f: 1 for f in folders}

    def label(f):
        return _safe_name("_".join(f.parts[-depth[f]:]))
    while True:
        names: dict = {}
        for f in folders:
            names.setdefault(label(f), []).append(f)
        clash = [f for group in names.values() if len(group) > 1 for f in group if depth[f] < len(f.parts)]
        if not clash:
            return {f: label(f) for f in folders}
        for f in clash:
            depth[f] += 1


def discover_trials(paths: Sequence[str | os.PathLike], *, static_pattern: str | None = None,
                    group_by: Literal["folder", "metadata"] = "folder") -> list:
    """Find the trials of a study, group them by subject and pair each subject's static trial.

    Parameters
    ----------
    paths : sequence of path-like
        Folders (searched recursively for ``.c3d``/``.trc``) or trial files.
    static_pattern : str, optional
        Glob on the file name marking static trials (e.g. ``"*_static*"``), instead of the default name rule
        (``static``/``cal`` starting a word of the stem); a C3D that flags itself static (``SUBJECTS:IS_STATIC``)
        is static either way.
    group_by : {"folder", "metadata"}
        Subject = the folder holding the file (default; named by the folder, with its parent folders where
        two trial folders share a name: ``S01/day1`` -> ``S01_day1``), or the C3D's ``SUBJECTS:NAMES`` (files
        without one: their folder's).

    Returns
    -------
    list of TrialSpec
        Dynamic trials, sorted by subject then name.

    Raises
    ------
    gaitopt.errors.InputFileError
        A path does not exist, or no trial file is found.
    """
    files: list[Path] = []
    for p in paths:
        p = Path(p)
        if not p.exists():
            raise InputFileError(f"{p}: no such file or folder; give folders holding C3D/TRC trials")
        if p.is_dir():
            found = [f for f in p.rglob("*") if f.suffix.lower() in TRIAL_SUFFIXES
                     and not any(part.startswith(".") for part in f.relative_to(p).parts)]
            broken = sorted(str(f) for f in found if f.is_symlink() and not f.exists())
            if broken:  # a trial on an unmounted share would vanish from the study without a row
                warnings.warn(f"{', '.join(broken)}: symbolic link(s) to no file (a moved file, an unmounted share): skipped", stacklevel=2)
            files += sorted(f for f in found if f.is_file())
        elif p.suffix.lower() in TRIAL_SUFFIXES:
            files.append(p)
        else:
            raise InputFileError(f"{p}: not a C3D or TRC trial; give folders or .c3d/.trc files")
    seen, unique = set(), []
    for f in files:
        # absolute (workers may run in another folder), symbolic links kept: a linked trial belongs to the
        # folder holding the link, and two links to one file are two trials
        r = Path(os.path.abspath(f))
        if r not in seen:
            seen.add(r)
            unique.append(r)
    if not unique:
        raise InputFileError(f"no .c3d or .trc files under {', '.join(map(str, paths))}")
    if group_by not in ("folder", "metadata"):
        raise ValueError(f"group_by must be 'folder' or 'metadata', not {group_by!r}")

    folder_names = _folder_labels({f.parent for f in unique})
    subjects: dict[str, dict] = {}
    for f in unique:
        is_c3d = f.suffix.lower() == ".c3d"
        subject = None
        if group_by == "metadata" and is_c3d:
            subject = _c3d_subject_name(f)
        subject = _safe_name(subject) if subject else folder_names[f.parent]
        flagged = bool(is_c3d and _c3d_flags(f).get("SUBJECTS:IS_STATIC") == 1)  # the file's own word counts always
        if static_pattern:
            static = flagged or fnmatch.fnmatch(f.name.lower(), static_pattern.lower())
        else:
            static = flagged or bool(_STATIC_WORD.search(f.stem))
        g = subjects.setdefault(subject, {"static": [], "dynamic": []})
        g["static" if static else "dynamic"].append(f)

    specs = []
    for subject in sorted(subjects):
        g = subjects[subject]
        if g["static"] and not g["dynamic"]:  # a static trial no dynamic trial shares a subject with would vanish unseen
            how = "SUBJECTS:NAMES" if group_by == "metadata" else "folder"
            warnings.warn(f"{', '.join(str(f) for f in sorted(g['static']))}: static trial of subject {subject!r} (its {how}), which "
                          "has no dynamic trials: not used; group the trials by folder (--group-by folder) or give the static "
                          "trial the subject's name", stacklevel=2)
        statics = sorted(g["static"], key=lambda x: x.name)
        static = str(statics[0]) if statics else None
        if len(statics) > 1 and g["dynamic"]:  # the others would go unused without a word
            warnings.warn(f"subject {subject!r} has {len(statics)} static trials: {statics[0].name} (the first by name) calibrates its "
                          f"trials; {', '.join(f.name for f in statics[1:])} not used (--static PATTERN chooses which files are static)",
                          stacklevel=2)
        stems = [f.stem for f in g["dynamic"]]
        for f in sorted(g["dynamic"], key=lambda x: (x.stem, x.suffix)):
            name = _safe_name(f.stem if stems.count(f.stem) == 1 else f"{f.stem}_{f.suffix[1:].lower()}")
            forces = None
            if f.suffix.lower() == ".trc":
                cand = f.with_name(f.stem + "_grf.mot")
                forces = str(cand) if cand.exists() else None
            specs.append(TrialSpec(name=name, subject=subject, path=str(f), static=static, forces=forces))
    return specs


# ----------------------------------------------------------------------------- worker side
_WORKER: dict = {"models": {}, "calibrations": {}, "pinned": False}

#: Subject calibrations a worker keeps (least recently used dropped): a subject's trials are queued together once its
#: calibration is back, so a few cover the subjects in flight, and a study of hundreds of subjects does not keep a
#: model per subject in every worker (one rebuilt costs about 0.1 s).
WORKER_CALIBRATIONS = 4


def _init_worker(blas_threads: int = 1, model: str | None = "humanoid") -> None:
    """Process-pool initializer: pin BLAS, import Drake and the pipeline once, load the batch's model.

    ``model``: a shipped name (its generic model is loaded, as every calibration starts from it), a
    model file (loaded as the trials use it, :func:`_file_model`), or None for none.
    """
    pin_blas_threads(blas_threads)
    _WORKER["pinned"] = True
    import atexit

    atexit.register(_exit_worker)  # first registered, so it runs last of this process's atexit hooks
    warnings.simplefilter("ignore")
    import pydrake.multibody.plant  # noqa: F401  (the import is the slow part)

    # deferred: a spawned worker imports this module before _init_worker pins BLAS (numpy not loaded yet)
    import gaitopt.pipeline  # noqa: F401
    from gaitopt.model import load_model

    try:
        if model in SHIPPED_NAMES:
            load_model(model)
        elif model:
            _file_model(model)
    except Exception:  # a model that does not load fails each trial with its own one-line error
        pass


def _exit_worker() -> None:
    """Last exit hook of a local pool worker: stop its C3D reader child, flush, and end the process at once.

    A spawned worker otherwise ends with the interpreter's full teardown of Drake, numpy and scipy, 0.1–0.4 s
    during which the batch waits for it (``ProcessPoolExecutor.shutdown``) with every result already in.  The
    exit hooks registered after this one (by the worker's own code) have run by now; those before it belong to
    ``multiprocessing``, whose finalizers a pool worker does not need (its queues have no feeder thread on
    this side, and it starts no processes of its own but the reader child, stopped here).
    """
    try:
        _c3d_spawn.keep_reader(False)
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:  # noqa: BLE001 - a closed stream cannot be flushed; nothing is lost
                pass
        os._exit(0)


def _worker_id() -> str:
    import socket

    return f"{socket.gethostname()}:{os.getpid()}"


class TrialTimeout(GaitoptError):
    """A trial ran longer than the batch's ``timeout_s``."""


class _Deadline:
    """SIGALRM in the main thread of a process (the local pool); elsewhere checked at each stage start."""

    def __init__(self, timeout_s: float | None):
        self.timeout_s = timeout_s
        self.t0 = time.perf_counter()
        self.alarm = False

    def __enter__(self):
        if self.timeout_s and threading.current_thread() is threading.main_thread() and hasattr(signal, "setitimer"):
            def handler(signum, frame):
                raise TrialTimeout(f"timed out after {self.timeout_s:g} s (--timeout-s)")

            self._old = signal.signal(signal.SIGALRM, handler)
            signal.setitimer(signal.ITIMER_REAL, float(self.timeout_s))
            self.alarm = True
        return self

    def check(self, stage: str = "") -> None:
        if self.timeout_s and time.perf_counter() - self.t0 > self.timeout_s:
            raise TrialTimeout(f"timed out after {self.timeout_s:g} s (--timeout-s), before stage {stage!r}")

    def __exit__(self, *exc):
        if self.alarm:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, self._old)
        return False


def _one_line(e: BaseException) -> str:
    msg = str(e).strip().splitlines()
    text = msg[0] if msg else ""
    if isinstance(e, GaitoptError):
        return text or type(e).__name__
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def _subject_value(tr, attr):
    s = getattr(tr, "subject", None) if tr is not None else None
    v = getattr(s, attr, None) if s is not None else None
    return v if v else None


def _calibration_key(trial, static, opts: RunOptions) -> dict:
    """The inputs ``calibrate_for_trial`` derives from a (trial, static) pair: marker sets, stature, mass."""
    # deferred: a spawned worker imports this module before _init_worker pins BLAS (numpy not loaded yet)
    from gaitopt.kinematics import detect_marker_set

    src = getattr(getattr(trial, "provenance", None), "source", None) or "the trial"
    try:
        sets = (opts.markerset,) if opts.markerset else detect_marker_set(trial.marker_names, source=src)
    except MissingDataError:  # no protocol names the labels (clusters only): placed from the trial's own motion
        sets = ()
    h = opts.height_m or _subject_value(static, "height_m") or _subject_value(trial, "height_m")
    mk = opts.mass_kg or _subject_value(static, "mass_kg") or _subject_value(trial, "mass_kg")
    return {"sets": list(sets), "height_m": h, "mass_kg": mk}


def _read(path: str, keep_labels: bool = False):
    # deferred: a spawned worker imports this module before _init_worker pins BLAS (numpy not loaded yet)
    from gaitopt.io import read_trial

    p = Path(path)
    if not p.exists():
        raise InputFileError(f"{p}: no such file")
    return read_trial(p, fix_swaps=not keep_labels, drop_misplaced=not keep_labels)


def _calibrate_subject(job: dict) -> dict:
    """Worker task: calibrate the shipped model on a subject's static trial; plain data back."""
    # deferred: a spawned worker imports this module before _init_worker pins BLAS (numpy not loaded yet)
    from gaitopt.kinematics import calibrate
    from gaitopt.io.files import jsonable

    if not _WORKER["pinned"]:
        pin_blas_threads(job.get("blas_threads", 1))
        _WORKER["pinned"] = True
    opts = RunOptions(**job["options"])
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            trial = _read(job["first_trial"], opts.keep_labels)
            static = _read(job["static"], opts.keep_labels)
            key = _calibration_key(trial, static, opts)
            # As calibrate_for_trial calibrates on a static trial for gaitopt run --static (protocol matched by the
            # calibration itself unless the user named a marker set; unknown markers not attached in a standing trial).
            cal = calibrate(opts.model_spec(), static, static=True, markerset=(opts.markerset,) if opts.markerset else None,
                            height_m=key["height_m"], mass_kg=key["mass_kg"], attach_unknown=False)
        except Exception as e:
            return {"ok": False, "error": _one_line(e)}
    # plain Python only (the calibration's JSON as its file holds it): a numpy value would make the batch's parent import
    # numpy to unpickle the answer, 0.04-0.08 s during which both workers wait for their next trial
    return {"ok": True, "key": key, "sdf_text": cal.sdf_text, "json": json.loads(json.dumps(cal.to_json())),
            "fields": {"base_model": cal.base_model, "height_m": float(cal.height_m), "mass_kg": float(cal.mass_kg),
                       "marker_sets": list(cal.marker_sets), "segment_scales": {k: float(v) for k, v in cal.segment_scales.items()},
                       "marker_offsets": {k: [float(x) for x in v] for k, v in cal.marker_offsets.items()},
                       "marker_rms_m": float(cal.marker_rms_m), "source": cal.source, "frames_used": int(cal.frames_used),
                       "info": jsonable(cal.info)},
            "warnings": [str(w.message).splitlines()[0] for w in caught], "seconds": time.perf_counter() - t0}


def _calibration_from_payload(payload: dict):
    """Rebuild the subject's Calibration in this worker (cached by the SDF text's hash)."""
    import numpy as np

    # deferred: a spawned worker imports this module before _init_worker pins BLAS (numpy not loaded yet)
    from gaitopt.kinematics import Calibration, load_calibrated

    h = hashlib.sha256(payload["sdf_text"].encode()).hexdigest()
    kept = _WORKER["calibrations"]
    if h in kept:
        kept[h] = kept.pop(h)  # most recently used last
    else:
        while len(kept) >= WORKER_CALIBRATIONS:  # a study of many subjects: the least recently used goes
            kept.pop(next(iter(kept)))
        with tempfile.TemporaryDirectory(prefix="gaitopt-batch-cal-") as d:
            stem = Path(d) / "calibrated_model"
            js = dict(payload["json"], sdf=stem.with_suffix(".sdf").name)
            stem.with_suffix(".sdf").write_text(payload["sdf_text"])
            stem.with_suffix(".json").write_text(json.dumps(js))
            model = load_calibrated(stem.with_suffix(".json"))
        f = payload["fields"]
        _WORKER["calibrations"][h] = Calibration(
            model=model, base_model=f["base_model"], height_m=f["height_m"], mass_kg=f["mass_kg"], marker_sets=tuple(f["marker_sets"]),
            segment_scales=dict(f["segment_scales"]), marker_offsets={k: np.asarray(v) for k, v in f["marker_offsets"].items()},
            marker_rms_m=f["marker_rms_m"], source=f["source"], frames_used=f["frames_used"], sdf_text=payload["sdf_text"],
            info=dict(f["info"]), calibrated=True)
    return _WORKER["calibrations"][h]


def _file_model(spec: str):
    """A model file loaded once per worker (keyed by path and content)."""
    # deferred: a spawned worker imports this module before _init_worker pins BLAS (numpy not loaded yet)
    from gaitopt.kinematics import calibrate_for_trial

    p = Path(spec)
    key = (str(p.resolve()), _file_hash(p))
    if key not in _WORKER["models"]:
        # exactly what gaitopt run does with a model file (a saved calibration .json included); its warnings
        # are kept and repeated for every trial, as each gaitopt run of the file warns
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            cal = calibrate_for_trial(spec, None)
        _WORKER["models"][key] = (cal, [(w.message, w.category) for w in caught])
    cal, said = _WORKER["models"][key]
    for message, category in said:
        warnings.warn(message, category, stacklevel=2)
    return cal


def _num(x):
    return "" if x is None else x


def _row_from_summary(s: dict) -> dict:
    row = {"n_frames": s.get("n_frames"), "marker_rms_m": s.get("marker_rms_m"), "marker_max_m": s.get("marker_max_m")}
    g = s.get("grf") or {}
    for side in ("r", "l"):
        for ax in "xyz":
            row[f"grf_{side}_{ax}_rmse_bw"] = ((g.get(side) or {}).get(ax) or {}).get("rmse_bw")
        row[f"grf_{side}_z_r"] = ((g.get(side) or {}).get("z") or {}).get("r")
    res = s.get("residuals") or {}
    for k in ("estimated", "measured"):
        row[f"residual_force_rms_n_{k}"] = (res.get(k) or {}).get("force_rms_n")
        row[f"residual_moment_rms_nm_{k}"] = (res.get(k) or {}).get("moment_rms_nm")
    t = s.get("timings_s") or {}
    row["time_model_s"] = t.get("model", 0.0) + t.get("mass_from_plates", 0.0)
    row["time_ik_s"] = t.get("ik")
    row["time_grf_s"] = t.get("grf_estimated", 0.0) + t.get("grf_measured", 0.0)
    row["time_id_s"] = t.get("id")
    c = s.get("consistent")
    if c:
        after = (c.get("residuals") or {}).get("after") or {}
        known = (c.get("options") or {}).get("known_loads")  # "measured" (plates), "split" or "free" (estimated)
        row.update({"consistent_loads": "measured" if known == "measured" else "estimated",
                    "consistent_residual_force_rms_n": after.get("force_rms_n"),
                    "consistent_residual_moment_rms_nm": after.get("moment_rms_nm"),
                    "consistent_marker_rms_m": (c.get("marker_rms_m") or {}).get("after"),
                    "consistent_max_rotation_change_deg": c.get("max_rotation_rms_change_deg"),
                    "consistent_mass_kg": ((c.get("parameters") or {}).get("total_mass_kg") or {}).get("after"),
                    "consistent_iterations": c.get("iterations"),
                    "time_consistent_s": t.get("consistent")})
    return row


#: One job at a time per process: a worker that runs tasks in several threads (a Dask worker started with more than
#: one thread, a thread pool given as the executor) would otherwise mix the trials' warnings (``warnings.catch_warnings``
#: is process-wide: a trial's row got another's warnings and lost its own) and share its models' caches.
_JOB_LOCK = threading.Lock()


def _run_job(job: dict) -> dict:
    """Worker task: a subject calibration or a trial (``job['kind']``), one at a time in this process (:data:`_JOB_LOCK`)."""
    with _JOB_LOCK:
        # one C3D reader child per worker for all its trials, not one per file (gaitopt._c3d_spawn.keep_reader)
        _c3d_spawn.keep_reader(True)
        return _calibrate_subject(job) if job.get("kind") == "calibration" else _run_trial(job)


def _run_trial(job: dict) -> dict:
    """Worker task: run one trial and write its folder; never raises for a trial's own failure."""
    t_start = time.perf_counter()
    if not _WORKER["pinned"]:
        pin_blas_threads(job.get("blas_threads", 1))
        _WORKER["pinned"] = True
    spec = TrialSpec(**job["spec"])
    opts = RunOptions(**job["options"])
    out_dir = Path(job["out_dir"])
    running = Path(job["running_dir"]) / f"{spec.subject}__{spec.name}.{os.getpid()}" if job.get("running_dir") else None
    base = {"trial": spec.name, "subject": spec.subject, "source": spec.path, "static": spec.static or "", "worker": _worker_id()}
    if running is not None:
        try:
            running.parent.mkdir(parents=True, exist_ok=True)
            running.write_text(f"{os.getpid()}\n")
        except OSError:
            running = None
    caught = []
    try:
        with warnings.catch_warnings(record=True) as caught, _Deadline(job.get("timeout_s")) as deadline:
            warnings.simplefilter("always")
            res, calibration_note = _pipeline_for(spec, opts, deadline, job.get("calibration"))
            # summary.json holds what gaitopt run's would: the subject calibration's and the reading's warnings too
            cal_warnings = (job.get("calibration") or {}).get("warnings", []) if calibration_note.startswith("subject") else []
            res = replace(res, summary={**res.summary, "warnings": merge_warnings(cal_warnings, warning_texts(caught),
                                                                                  res.summary.get("warnings", []))})
            deadline.check("write")
            t_w = time.perf_counter()
            # deferred: a spawned worker imports this module before _init_worker pins BLAS (numpy not loaded yet)
            from gaitopt.pipeline import write_results

            full = opts.outputs == "all"
            write_results(res, out_dir, plots=opts.plots and full, replay=opts.replay and full, report=full, gait=full)
            t_write = time.perf_counter() - t_w
        files = sorted(str(p.relative_to(out_dir)) for p in out_dir.rglob("*") if p.is_file())
        # the study figure's per-trial means, here in parallel (and kept for --resume), not in the parent at the end
        means = _cycle_means_payload(out_dir / "cycles.csv") if "cycles.csv" in files else None
        row = {**base, "status": "ok", "error": "", **_row_from_summary(res.summary), "calibration": calibration_note,
               "time_write_s": t_write, "time_total_s": time.perf_counter() - t_start, "worker_max_rss_mb": _max_rss_mb()}
        return {"status": "ok", "row": row, "files": files, "warnings": list(dict.fromkeys([*cal_warnings, *_warning_lines(caught)])),
                "cycle_means": means}
    except BaseException as e:  # noqa: BLE001 -- one trial's failure of any kind is that trial's row
        if isinstance(e, (KeyboardInterrupt, SystemExit)):
            raise
        err = _one_line(e)
        if not isinstance(e, GaitoptError):
            tb = traceback.extract_tb(e.__traceback__)
            if tb:
                err += f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})"
        return {"status": "failed", "row": {**base, "status": "failed", "error": err, "time_total_s": time.perf_counter() - t_start},
                "files": [], "warnings": _warning_lines(caught)}
    finally:
        if running is not None:
            try:
                running.unlink()
            except OSError:
                pass


def _max_rss_mb() -> float | None:
    try:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
    except (ImportError, OSError):
        return None


def _warning_lines(caught) -> list:
    out = []
    for w in caught or ():
        line = str(w.message).strip().splitlines()[0] if str(w.message).strip() else w.category.__name__
        if line not in out:
            out.append(line)
    return out


def _pipeline_for(spec: TrialSpec, opts: RunOptions, deadline: _Deadline, cal_payload: dict | None):
    """Read the trial as ``gaitopt run`` does and run the pipeline, reusing the subject's calibration when valid."""
    import numpy as np  # noqa: F401

    # deferred: a spawned worker imports this module before _init_worker pins BLAS (numpy not loaded yet)
    from gaitopt.pipeline import model_summary, run

    trial = _read(spec.path, opts.keep_labels)
    if spec.forces:
        from gaitopt.io import trial_with_storage_plates

        trial = trial_with_storage_plates(trial, spec.forces)
    if isinstance(opts.cutoff, float) and not opts.cutoff < trial.rate_hz / 2:
        raise InputFileError(f"{spec.path}: --cutoff {opts.cutoff:g} Hz is not below half the marker rate "
                             f"({trial.rate_hz / 2:g} Hz); choose a lower cut-off, 'auto' or 'none'")
    static = _read(spec.static, opts.keep_labels) if spec.static else None
    weights = setup = None
    if opts.ik_setup:
        from gaitopt.io import read_ik_setup

        setup = read_ik_setup(opts.ik_setup)
        weights = setup.marker_weights
        if not any(w > 0 and n in trial.marker_names for n, w in weights.items()):
            raise InputFileError(f"{opts.ik_setup}: none of the markers weighted in its IK task set is in {spec.path}; "
                                 "give an IK setup written for this trial's marker names, or leave out --ik-setup")
    grf = opts.grf
    if grf == "both" and not trial.forceplates:
        grf = "estimated"
    mdl_spec = opts.model_spec()
    consistent, consistent_options = opts.consistent_run()
    kw = dict(grf=grf, markerset=opts.markerset, ik=opts.ik, cutoff_hz=opts.cutoff, marker_weights=weights, height_m=opts.height_m,
              mass_kg=opts.mass_kg, calibrate=opts.calibrate, progress=False, on_stage=deadline.check, consistent=consistent,
              consistent_options=consistent_options, ik_setup=setup)

    if not opts.is_shipped():  # a model file loaded once per worker: summary['model'] names the file as gaitopt run does
        cal = _file_model(mdl_spec)
        res = run(trial, model=cal.model, static=static, **kw)
        summary = dict(res.summary, model=model_summary(mdl_spec, trial, static, cal, mass_kg=opts.mass_kg))
        return replace(res, calibration=cal, summary=summary), "none (model file)"
    if not (cal_payload and cal_payload.get("ok") and static is not None and opts.calibrate):
        note = "own (static trial)" if static is not None else "own (dynamic trial)"
        return run(trial, model=mdl_spec, static=static, **kw), (note if opts.calibrate else "none (height scaling only)")
    if _calibration_key(trial, static, opts) != cal_payload["key"]:
        return run(trial, model=mdl_spec, static=static, **kw), "own (marker set, stature or mass differ from the subject's)"
    # gaitopt run's calibration (kinematics.calibrate_for_trial) with the subject's static calibration computed once:
    # used as is, or refined on this trial when markers moved or are unknown to it, exactly as gaitopt run does
    from gaitopt.kinematics import calibrate_for_trial

    subject = _calibration_from_payload(cal_payload)
    cal = calibrate_for_trial(mdl_spec, trial, static=static, markerset=opts.markerset, height_m=opts.height_m, mass_kg=opts.mass_kg,
                              static_calibration=subject)
    note = f"subject ({Path(spec.static).name})"
    if cal is not subject:
        moved = cal.info.get("moved_markers") or ()
        note += ", refined on the trial" + (f" (markers {', '.join(moved)} moved)" if moved else "")
    return run(trial, model=cal, static=static, **kw), note


# ----------------------------------------------------------------------------- hashing, state
def _file_hash(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _input_hash(spec: TrialSpec, opts: RunOptions) -> str:
    h = hashlib.sha256()
    h.update(json.dumps({"options": asdict(opts), "static": bool(spec.static), "forces": bool(spec.forces),
                         "version": getattr(gaitopt, "__version__", "")}, sort_keys=True, default=str).encode())
    for p in (spec.path, spec.static, spec.forces, opts.ik_setup, opts.model):
        if p and Path(p).is_file():
            h.update(_file_hash(p).encode())
        else:
            h.update(b"-")
    return h.hexdigest()


def _state_path(out: Path, spec: TrialSpec) -> Path:
    return out / ".batch" / "state" / spec.subject / f"{spec.name}.json"


def _resumable(out: Path, spec: TrialSpec, digest: str) -> dict | None:
    p = _state_path(out, spec)
    try:
        st = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if st.get("status") != "ok" or st.get("hash") != digest:
        return None
    d = out / spec.subject / spec.name
    if not st.get("files") or not all((d / f).is_file() for f in st["files"]):
        return None
    return st


def _write_state(out: Path, spec: TrialSpec, digest: str, result: dict) -> None:
    from gaitopt._files import atomic_write_text  # standard library only: the parent of a batch loads no numpy

    atomic_write_text(_state_path(out, spec), json.dumps({"hash": digest, "status": result["status"], "row": result["row"],
                                                          "files": result.get("files", []), "warnings": result.get("warnings", []),
                                                          "cycle_means": result.get("cycle_means")},
                                                         indent=1, default=str), create_parents=True)


# ----------------------------------------------------------------------------- executors
def _os_thread_count() -> int | None:
    """Threads of this process as the OS counts them (Linux ``/proc``; None elsewhere): Python's and native ones."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Threads:"):
                    return int(line.split()[1])
    except (OSError, ValueError):
        pass
    return None


def _start_method() -> str:
    """``"fork"`` on Linux while this process has a single thread, else ``"spawn"``.

    A forked worker starts as a copy of the batch's parent (the interpreter and the modules it has loaded, which
    ``gaitopt batch`` keeps to the standard library) instead of a new interpreter importing them again: 0.2–0.3 s less
    per worker before its first trial, and it ends without the interpreter's teardown.  Forking is safe only from a
    single-threaded process (a lock held by another thread stays locked in the child), so any other thread, Python's
    or native (an OpenBLAS pool, a notebook kernel's), means spawn; so does every other platform (macOS's system
    libraries are not fork-safe).
    """
    return "fork" if sys.platform.startswith("linux") and _os_thread_count() == 1 else "spawn"


def local_executor(workers: int | None = None, *, blas_threads: int = 1, model: str | None = "humanoid"):
    """A process pool of ``workers`` (default: the CPU count) workers with Drake loaded and BLAS pinned.

    The workers are forked where that is safe (:func:`_start_method`), else spawned; a forked pool starts its
    workers at once (they are forked before the pool's own thread exists), a spawned one at its first task.

    Parameters
    ----------
    workers : int, optional
    blas_threads : int
        BLAS threads per worker (default 1).
    model : str or None
        The model each worker loads when it starts: a shipped name (default ``"humanoid"``), a model
        file (``.osim``...: a batch with ``RunOptions(model=...)`` then loads no shipped model), or None.

    Returns
    -------
    concurrent.futures.ProcessPoolExecutor
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    n = int(workers or os.cpu_count() or 1)
    def pool(method):
        return ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context(method), initializer=_init_worker, initargs=(blas_threads, model))

    # Children inherit the environment at start: pin BLAS before numpy loads there too.
    with _SpawnEnv(blas_threads):
        method = _start_method()
        ex = pool(method)
        if method == "fork" and not hasattr(ex, "_safe_to_dynamically_spawn_children"):
            # a Python whose fork pool forks workers on demand, beside its own thread (before CPython gh-90622): spawn
            ex.shutdown(wait=False)
            method = "spawn"
            ex = pool(method)
        if method == "fork":
            # a fork pool forks all its workers at its first submit, just before it starts its manager thread: submit
            # now, while this process is still single-threaded (later, another thread of the caller's may exist)
            ex.submit(int)
    ex._gaitopt_workers = n  # noqa: SLF001 (read back by run_batch)
    ex._gaitopt_blas = blas_threads  # noqa: SLF001
    return ex


class _SpawnEnv:
    """Set the BLAS variables while a pool of ours starts its workers, forked or spawned (they read them before numpy loads)."""

    def __init__(self, n):
        self.n = n

    def __enter__(self):
        self.saved = {v: os.environ.get(v) for v in BLAS_ENV_VARS}
        for v in BLAS_ENV_VARS:
            os.environ[v] = str(self.n)

    def __exit__(self, *exc):
        for v, old in self.saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old
        return False


def _is_broken_pool(e: BaseException) -> bool:
    from concurrent.futures.process import BrokenProcessPool

    return isinstance(e, BrokenProcessPool)


def _drive(jobs: list, fn: Callable, get_executor: Callable, recreate: Callable | None, capacity: int, blas: int,
           on_result: Callable, env_ctx) -> None:
    """Submit ``fn(job)`` for every job with at most ``capacity`` in flight; survive worker deaths.

    ``on_result(job, result_or_None, error_or_None)`` is called once per job; the jobs it returns (a list,
    or None) join the queue (a subject's trials once its calibration is back), so no stage waits for
    another that it does not need.  The queue is kept in decreasing ``job["_cost"]`` (longest first, so
    that no long trial starts last while the other workers idle); jobs without one keep their order.
    """
    from collections import deque

    pending = deque(jobs)
    user_on_result = on_result

    def on_result(job, r, err):
        for j in user_on_result(job, r, err) or ():
            at = next((i for i, p in enumerate(pending) if p.get("_cost", 0) < j.get("_cost", 0)), len(pending))
            pending.insert(at, j)
    suspects: deque = deque()
    in_flight: dict = {}
    while pending or suspects or in_flight:
        # after a worker death with several trials running, the suspects run alone, one at a time
        isolating = bool(suspects) or any(j.get("_suspect") for j in in_flight.values())
        limit = 1 if isolating else capacity
        while len(in_flight) < limit and (suspects or pending):
            job = suspects.popleft() if suspects else pending.popleft()
            with env_ctx:
                try:
                    fut = get_executor().submit(fn, job)
                except BaseException as e:  # noqa: BLE001
                    # a pool that broke before this submit (a worker killed while starting, before any trial of ours
                    # ran on it) refuses new work at once: recreate it once and submit again
                    if recreate is None or not _is_broken_pool(e) or in_flight:
                        raise
                    recreate()
                    fut = get_executor().submit(fn, job)
            in_flight[fut] = job
        done, _ = wait(list(in_flight), return_when=FIRST_COMPLETED)
        broken = []
        for f in done:
            job = in_flight.pop(f)
            try:
                r = f.result()
            except BaseException as e:  # noqa: BLE001
                if isinstance(e, KeyboardInterrupt):
                    raise
                if _is_broken_pool(e):
                    broken.append(job)
                    continue
                on_result(job, None, _one_line(e))
                continue
            on_result(job, r, None)
        if broken:
            # the pool is gone: every other job in flight died with it
            for f, job in list(in_flight.items()):
                try:
                    r = f.result(timeout=60)
                    on_result(job, r, None)
                except BaseException as e:  # noqa: BLE001
                    if isinstance(e, KeyboardInterrupt):
                        raise
                    broken.append(job)
            in_flight.clear()
            if recreate is None:
                for job in broken:
                    on_result(job, None, "the executor's worker process died (killed, out of memory or crashed) while running this trial")
                for job in list(suspects) + list(pending):
                    on_result(job, None, "not run: the executor broke (a worker process died) and cannot be recreated")
                return
            recreate()
            if len(broken) == 1 or any(j.get("_suspect") for j in broken):
                for job in broken:
                    on_result(job, None, "worker process died (killed, out of memory or crashed) while running this trial")
            else:
                for job in broken:
                    job["_suspect"] = True
                    suspects.append(job)


# ----------------------------------------------------------------------------- batch
def run_batch(trials: Sequence[TrialSpec] | Sequence[str | os.PathLike], out_dir, *, options: RunOptions | None = None,
              executor: Executor | None = None, workers: int | None = None, resume: bool = False,
              timeout_s: float | None = None, static_pattern: str | None = None, group_by: str = "folder",
              progress: bool = True, blas_threads: int = 1) -> BatchResult:
    """Run the pipeline on every trial of a study and write the batch outputs.

    Parameters
    ----------
    trials : sequence of TrialSpec, or of folders/files, or one folder/file
        Specs from :func:`discover_trials`, or paths passed to it (with ``static_pattern``, ``group_by``).
    out_dir : path-like
        ``OUT``: gets ``<subject>/<trial>/``, ``batch.csv``, ``index.html``, ``cycles.csv``, ``.batch/``.
    options : RunOptions, optional
        The ``gaitopt run`` options for every trial.
    executor : concurrent.futures.Executor, optional
        Where the work runs, e.g. ``distributed.Client(address).get_executor()`` (the workers must see
        the trial files and ``out_dir`` at the same paths). Default: :func:`local_executor` with
        ``workers`` processes, shut down at the end and recreated if a worker dies.
    workers : int, optional
        Local pool size (default: the CPU count), or the number of trials kept in flight on ``executor``
        (default 2 × its workers when known, else the CPU count).
    resume : bool
        Skip trials done earlier with the same inputs and options (see the module docstring).
    timeout_s : float, optional
        Wall-time limit per trial, s (a local pool stops the trial at the limit; another executor's threads are
        checked as each stage starts).
    static_pattern : str, optional
        Glob on file names marking static trials, with paths (see :func:`discover_trials`).
    group_by : {"folder", "metadata"}
        How paths are grouped into subjects (see :func:`discover_trials`).
    progress : bool
        One tqdm bar over trials on stderr (hidden when stderr is not a terminal).
    blas_threads : int
        BLAS threads per worker of the local pool (default 1).

    Returns
    -------
    BatchResult
    """
    t_all = time.perf_counter()
    # every argument is checked before a worker starts
    if isinstance(options, dict):
        options = RunOptions(**options)
    if options is not None and not isinstance(options, RunOptions):
        raise TypeError(f"options must be a RunOptions (or a dict of its fields), not {type(options).__name__}")
    opts = options or RunOptions()
    if isinstance(trials, (str, os.PathLike)):
        trials = [trials]  # one folder or file, not its characters
    if group_by not in ("folder", "metadata"):
        raise ValueError(f"group_by must be 'folder' or 'metadata', not {group_by!r}")
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be a whole number >= 1, got {workers!r}")
    own = executor is None
    holder = {"ex": executor}
    if own:
        capacity = int(workers or os.cpu_count() or 1)
        env_ctx = _SpawnEnv(blas_threads)
    else:
        capacity = int(workers or _executor_size(executor) or os.cpu_count() or 1)
        env_ctx = _NullCtx()

    def executor_now():
        # our pool is made when the first work is sent (a resumed batch may send none); this process has no other
        # thread then (the progress bar runs without its monitor thread), so its workers can be forked
        if holder["ex"] is None:
            holder["ex"] = local_executor(capacity, blas_threads=blas_threads, model=opts.model_spec())
        return holder["ex"]
    specs = list(trials)
    try:
        if specs and not isinstance(specs[0], TrialSpec):
            if own and not resume and all(Path(p).exists() for p in specs):
                # the workers start (Drake, the model: about 0.7 s each) while the trials are found; not for a
                # resumed batch (it may need none) or a mistyped path (its error comes at once)
                with env_ctx:
                    for _ in range(capacity):
                        executor_now().submit(int)
            specs = discover_trials(specs, static_pattern=static_pattern, group_by=group_by)
        keys = [s.key for s in specs]
        if len(set(keys)) != len(keys):
            k = sorted({k for k in keys if keys.count(k) > 1})[0]
            same = [s.path for s in specs if s.key == k]
            raise InputFileError(f"{' and '.join(same)} would both write the folder {k!r} (subject and trial names, made safe "
                                 "for a file system, coincide): rename one of the folders or files")
        if timeout_s is not None and not timeout_s > 0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s!r}")
        out = Path(os.path.abspath(out_dir))  # a worker of another executor (Dask) may run in another folder
        if out.exists() and not out.is_dir():
            raise InputFileError(f"{out}: a file, not a folder: the batch's output (--out) is a folder, created if missing; "
                                 "give another path")
        out.mkdir(parents=True, exist_ok=True)
        (out / ".batch").mkdir(exist_ok=True)
    except BaseException:
        if own and holder["ex"] is not None:
            holder["ex"].shutdown(wait=False, cancel_futures=True)
        raise

    def recreate():
        try:
            holder["ex"].shutdown(wait=False, cancel_futures=True)
        except Exception:
            pass
        holder["ex"] = None
        executor_now()

    digests = {s.key: _input_hash(s, opts) for s in specs}
    outcomes: dict[str, TrialOutcome] = {}
    todo = []
    for s in specs:
        st = _resumable(out, s, digests[s.key]) if resume else None
        if st is not None:
            row = {**{c: "" for c in CSV_COLUMNS}, **st["row"], "resumed": 1}
            outcomes[s.key] = TrialOutcome(s, "ok", "", row, out / s.subject / s.name, resumed=True, cycle_means=st.get("cycle_means"))
        else:
            todo.append(s)

    bar = None
    if progress:
        bar = _quiet_tqdm()(total=len(specs), desc="gaitopt batch", unit="trial", disable=None, initial=len(specs) - len(todo))
    n_cal = 0
    interrupted = False  # Ctrl-C during the trials: the finished ones are written up, then the interrupt goes on
    try:
        # 1. one calibration per subject that has a static trial (shipped model)
        payloads: dict[str, dict] = {}
        cal_jobs: list = []
        if opts.is_shipped() and opts.calibrate:
            by_subject: dict[str, TrialSpec] = {}
            for s in todo:
                if s.static and s.subject not in by_subject:
                    by_subject[s.subject] = s
            cal_jobs = [{"subject": subj, "first_trial": s.path, "static": s.static, "options": asdict(opts), "blas_threads": blas_threads}
                        for subj, s in by_subject.items()]

        def on_cal(job, r, err):
            payloads[job["subject"]] = r if r is not None else {"ok": False, "error": err}
        # 2. the trials: a subject's trials are queued when its calibration is back; the others start at once,
        # beside the calibrations (one queue: no worker waits for a calibration its trial does not need)
        running_dir = out / ".batch" / "running"

        def trial_job(s):
            return {"kind": "trial", "spec": asdict(s), "options": asdict(opts), "out_dir": str(out / s.subject / s.name),
                    "timeout_s": timeout_s, "calibration": payloads.get(s.subject), "running_dir": str(running_dir),
                    "blas_threads": blas_threads, "_key": s.key,
                    "_cost": _trial_cost(s, own_calibration=opts.is_shipped() and opts.calibrate and not s.static)}

        waiting = {j["subject"]: [s for s in todo if s.subject == j["subject"]] for j in cal_jobs}
        jobs = [dict(j, kind="calibration", _cost=float("inf")) for j in cal_jobs]
        jobs += sorted((trial_job(s) for s in todo if s.subject not in waiting), key=lambda j: -j["_cost"])
        if cal_jobs and bar is not None:
            bar.set_postfix_str(f"calibrating {len(cal_jobs)} subject(s)")
        by_key = {s.key: s for s in specs}
        counts = {"ok": sum(o.status == "ok" for o in outcomes.values()), "failed": 0}

        def on_trial(job, r, err):
            s = by_key[job["_key"]]
            if r is None:
                r = {"status": "failed", "row": _failed_row(s, err), "files": [], "warnings": []}
            row = {**{c: "" for c in CSV_COLUMNS}, **r["row"], "resumed": 0,
                   "warnings": " | ".join(r.get("warnings") or [])}
            outcomes[s.key] = TrialOutcome(s, r["status"], row.get("error", ""), row, out / s.subject / s.name,
                                           cycle_means=r.get("cycle_means") if r["status"] == "ok" else None)
            try:
                _write_state(out, s, digests[s.key], {**r, "row": row})
            except OSError:
                pass
            if r["status"] != "ok":
                _remove_stale_outputs(out / s.subject / s.name)
            counts[r["status"] if r["status"] == "ok" else "failed"] += 1
            if bar is not None:
                bar.set_postfix(ok=counts["ok"], failed=counts["failed"], refresh=False)
                bar.update(1)

        def on_job(job, r, err):
            if job.get("kind") == "calibration":
                on_cal(job, r, err)
                return [trial_job(s) for s in waiting.pop(job["subject"], ())]
            on_trial(job, r, err)
            return None

        if jobs:
            try:
                _drive(jobs, _run_job, executor_now, recreate if own else None, capacity, blas_threads, on_job, env_ctx)
            except KeyboardInterrupt:
                interrupted = True  # the finished trials are written up below, then the interrupt goes on
        n_cal = sum(1 for p in payloads.values() if p.get("ok"))
    finally:
        if bar is not None:
            bar.close()
        if own and holder["ex"] is not None:
            holder["ex"].shutdown(wait=not interrupted, cancel_futures=True)

    _remove_partial_folders(out, {s.subject for s in specs})
    if interrupted:
        for s in specs:
            if s.key not in outcomes:
                err = "interrupted before it finished; run the batch again with --resume"
                row = {**{c: "" for c in CSV_COLUMNS}, **_failed_row(s, err), "resumed": 0}
                outcomes[s.key] = TrialOutcome(s, "failed", err, row, out / s.subject / s.name)
    ordered = tuple(outcomes[s.key] for s in specs)
    result = BatchResult(out_dir=out, outcomes=ordered, wall_s=time.perf_counter() - t_all, n_calibrations=n_cal)
    # the study's view over the trials' cycles: an extra, so a fault in it costs the figure and column, not batch.csv.
    # A batch resumed whole (the same trials, inputs and options) keeps the figure and the deviations it had.
    study_state = out / ".batch" / "study.json"
    trials_now = sorted([s.key, digests[s.key]] for s in specs)
    kept = None
    if result.n_resumed == len(result.outcomes) and (out / "cycles.svg").is_file():
        try:
            st = json.loads(study_state.read_text())
            kept = st["deviations"] if st.get("trials") == trials_now and set(st["deviations"]) == {"study", "subject"} else None
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            kept = None
    curves, dev = {}, kept or {}
    if kept is None:
        try:
            curves = study_curves(result)
            dev = {"study": cycle_deviations(curves), "subject": subject_cycle_deviations(curves, result)} if curves else {}
        except Exception as e:  # noqa: BLE001
            warnings.warn(f"the study's gait-cycle deviations were not computed ({_one_line(e)})", stacklevel=2)
    if dev:  # each trial's kinematic deviation from the others (and from its subject's others): batch.csv, index.html
        result = replace(result, outcomes=tuple(replace(o, row={**o.row, "cycles_deviation_deg": dev["study"].get(o.spec.key, ""),
                                                                "cycles_deviation_subject_deg": dev["subject"].get(o.spec.key, "")})
                                                for o in result.outcomes))
    write_batch_csv(result, out / "batch.csv")
    if kept is None:
        try:
            study_state.unlink(missing_ok=True)
            if write_study_cycles(result, out / "cycles.svg", curves) is not None:
                from gaitopt._files import atomic_write_text

                atomic_write_text(study_state, json.dumps({"trials": trials_now, "deviations": dev}))
        except Exception as e:  # noqa: BLE001
            (out / "cycles.svg").unlink(missing_ok=True)  # not an earlier batch's figure in this one's index
            warnings.warn(f"{out / 'cycles.svg'} was not written ({_one_line(e)})", stacklevel=2)
    combine_cycles(result, out / "cycles.csv")
    combine_trial_csv(result, "spatiotemporal.csv", out / "spatiotemporal.csv")
    write_index(result, out / "index.html")  # last: it links the combined files that exist
    if interrupted:
        raise KeyboardInterrupt
    return result


def _failed_row(spec: TrialSpec, error: str) -> dict:
    """The ``batch.csv`` fields of a trial that has no outcome of its own (its job failed, or the batch stopped first)."""
    return {"trial": spec.name, "subject": spec.subject, "source": spec.path, "static": spec.static or "", "status": "failed",
            "error": error}


def _quiet_tqdm():
    """tqdm without its monitor thread (which only retunes ``miniters`` for slow loops): the batch's parent stays
    single-threaded, so that its pool can fork (:func:`_start_method`)."""
    from tqdm import tqdm

    class _Bar(tqdm):
        monitor_interval = 0

    return _Bar


def _trial_cost(spec: TrialSpec, *, own_calibration: bool) -> float:
    """A trial's expected run time, in arbitrary units, for longest-first scheduling: its file size (frames ×
    markers), doubled when it calibrates the shipped model on itself (no static trial)."""
    try:
        size = float(os.path.getsize(spec.path))
    except OSError:
        return 0.0
    return size * (2.0 if own_calibration else 1.0)


def _remove_stale_outputs(folder: Path) -> None:
    """Remove a failed trial's folder left by an earlier run (of other inputs or options): its files would stand for
    results this run could not make.  Only a gaitopt output folder (with its ``summary.json``) is removed."""
    import shutil

    from gaitopt._files import is_results_folder  # standard library only: the parent of a batch loads no numpy

    if is_results_folder(folder):
        shutil.rmtree(folder, ignore_errors=True)


def _remove_partial_folders(out: Path, subjects) -> None:
    """Remove what a worker killed inside ``write_results`` left: hidden ``.<trial>.partial-*``/``.old-*`` folders."""
    import shutil

    for subj in subjects:
        d = out / subj
        if d.is_dir():
            for p in d.iterdir():
                if p.is_dir() and p.name.startswith(".") and (".partial-" in p.name or ".old-" in p.name):
                    shutil.rmtree(p, ignore_errors=True)


class _NullCtx:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def _executor_size(executor) -> int | None:
    n = getattr(executor, "_max_workers", None)
    if n:
        return int(n)
    client = getattr(executor, "_client", None)  # distributed.client.ClientExecutor
    if client is not None:
        try:
            info = client.scheduler_info()
            return max(1, sum(int(w.get("nthreads", 1)) for w in info.get("workers", {}).values()))
        except Exception:
            return None
    return None


# ----------------------------------------------------------------------------- batch files
def _fmt_cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def write_batch_csv(result: BatchResult, path) -> Path:
    """Write ``batch.csv`` (columns :data:`CSV_COLUMNS`, one row per trial) atomically."""
    from gaitopt._files import atomic_write_text  # standard library only: the parent of a batch loads no numpy

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for o in result.outcomes:
        w.writerow([_fmt_cell(o.row.get(c)) for c in CSV_COLUMNS])
    return atomic_write_text(path, buf.getvalue())


#: index.html's sorting: a click on a column heading sorts the rows by it (numbers as numbers, empty cells last; again
#: to reverse), and ``#sort=KEY`` / ``#sort=-KEY`` (largest first) in the address opens the page sorted.
_SORT_SCRIPT = """
(() => {
  const table = document.getElementById('trials');
  const heads = [...table.tHead.rows[0].cells];
  const value = td => { const t = td.textContent.trim(); const x = parseFloat(t);
                        return t === '' ? null : (/^-?[0-9.]/.test(t) && !isNaN(x) ? x : t.toLowerCase()); };
  const order = (a, b, desc) => (a[0] === null) - (b[0] === null)
    || (a[0] === null ? 0 : (a[0] < b[0] ? -1 : a[0] > b[0] ? 1 : 0) * (desc ? -1 : 1)) || a[1] - b[1];
  const sort = (k, desc) => {
    const body = table.tBodies[0];
    const rows = [...body.rows].map((r, i) => [value(r.cells[k]), i, r]);
    rows.sort((a, b) => order(a, b, desc));
    rows.forEach(r => body.appendChild(r[2]));
    heads.forEach((h, i) => { h.dataset.sorted = i === k ? (desc ? 'desc' : 'asc') : ''; });
  };
  heads.forEach((h, k) => { h.style.cursor = 'pointer';
                            h.addEventListener('click', () => sort(k, h.dataset.sorted === 'asc')); });
  const m = location.hash.match(/sort=(-?)([a-z_]+)/);
  const k = m ? heads.findIndex(h => h.dataset.key === m[2]) : -1;
  if (k >= 0) sort(k, m[1] === '-');
})();
"""


def write_index(result: BatchResult, path) -> Path:
    """Write ``index.html``: one line per trial with its status, a link to its report, frames, marker RMS, the
    estimated GRF's vertical error against the plates (where the trial has them), the residual force (with
    ``--consistent``, the consistent reconstruction's residual force, marker RMS and largest coordinate change), its run
    time, its warnings (folded) and its error."""
    from gaitopt._files import atomic_write_text  # standard library only: the parent of a batch loads no numpy

    out = Path(path).parent
    consistent = any(o.row.get("consistent_loads") for o in result.outcomes)
    deviation = any(o.row.get("cycles_deviation_deg") not in (None, "") for o in result.outcomes)
    rows = []
    for o in result.outcomes:
        rep = o.out_dir / "report.html"
        link = (f'<a href="{html.escape(os.path.relpath(rep, out))}">{html.escape(o.spec.name)}</a>'
                if o.status == "ok" and rep.exists() else html.escape(o.spec.name))
        r = o.row

        def num(key, fmt, scale=1.0):
            v = r.get(key)
            try:
                return fmt.format(scale * float(v)) if v not in (None, "") else ""
            except (TypeError, ValueError):
                return ""
        grf = " / ".join(x for x in (num("grf_r_z_rmse_bw", "{:.1f}", 100), num("grf_l_z_rmse_bw", "{:.1f}", 100)) if x)
        warns = [w for w in str(r.get("warnings") or "").split(" | ") if w]
        wcell = (f'<details><summary>{len(warns)}</summary>{"<br>".join(html.escape(w) for w in warns)}</details>' if warns else "")
        cls = "ok" if o.status == "ok" else "failed"
        rows.append(f'<tr class="{cls}"><td>{html.escape(o.spec.subject)}</td><td>{link}</td><td>{cls}</td>'
                    f'<td>{num("n_frames", "{:.0f}")}</td><td>{num("marker_rms_m", "{:.2f}", 1000)}</td><td>{grf}</td>'
                    f'<td>{num("residual_force_rms_n_estimated", "{:.1f}")}</td>'
                    + (f'<td>{num("consistent_residual_force_rms_n", "{:.2f}")}</td><td>{num("consistent_marker_rms_m", "{:.2f}", 1000)}</td>'
                       f'<td>{num("consistent_max_rotation_change_deg", "{:.1f}")}</td>' if consistent else "")
                    + (f'<td>{num("cycles_deviation_deg", "{:.1f}")}</td><td>{num("cycles_deviation_subject_deg", "{:.1f}")}</td>'
                       if deviation else "")
                    + f'<td>{num("time_total_s", "{:.1f}")}</td><td>{wcell}</td><td>{html.escape(str(r.get("error") or ""))}</td></tr>')
    consistent_head = ('<th data-key="consistent_residual" title="pelvis residual force RMS of the consistent reconstruction">'
                       'consistent residual (N)</th><th data-key="consistent_marker_rms">consistent marker RMS (mm)</th>'
                       '<th data-key="consistent_change" title="largest coordinate RMS change from IK">consistent change (deg)</th>'
                       if consistent else "")
    deviation_head = ('<th data-key="deviation" title="kinematic deviation of the trial\'s mean gait cycle from the other trials\' mean (Gait Profile '
                      'Score formula, Baker et al. 2009)">cycle deviation (deg)</th>'
                      '<th data-key="subject_deviation" title="the same from the other trials of its subject">within subject (deg)</th>'
                      if deviation else "")
    figure = out / "cycles.svg"
    cycles_link = "".join(f', <a href="{f}">{f}</a>' for f in ("cycles.csv", "spatiotemporal.csv") if (out / f).is_file())
    cycles_figure = ""
    if figure.is_file():
        # an <object>, not an <img>: the lines' names show when the pointer rests on them
        cycles_figure = '<object data="cycles.svg" type="image/svg+xml" style="width:100%;max-width:780px"></object>'
    doc = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>gaitopt batch: {html.escape(out.name)}</title>
<style>body{{font-family:sans-serif}} table{{border-collapse:collapse}} td,th{{border:1px solid #ccc;padding:2px 6px}}
tr.failed td{{background:#fdd}} tr.ok td:nth-child(3){{color:#070}}</style></head>
<body><h1>gaitopt batch</h1>
<p>{result.n_ok} ok, {result.n_failed} failed of {len(result.outcomes)} trials ({result.n_resumed} kept from an earlier run);
<a href="batch.csv">batch.csv</a>{cycles_link}</p>
<table id="trials"><thead><tr><th data-key="subject">subject</th><th data-key="trial">trial</th><th data-key="status">status</th>
<th data-key="frames">frames</th><th data-key="marker_rms">marker RMS (mm)</th>
<th data-key="grf" title="estimated vs measured vertical GRF, stance on plates">GRF vertical RMSE R / L (%BW)</th>
<th data-key="residual" title="pelvis residual force RMS with the estimated GRF">residual force (N)</th>{consistent_head}{deviation_head}<th data-key="time">time (s)</th><th data-key="warnings">warnings</th><th data-key="error">error</th></tr></thead>
<tbody>
{chr(10).join(rows)}
</tbody></table>
<p style="color:#666">Click a column heading to sort by it (again to reverse); <code>index.html#sort=-deviation</code> opens the
page sorted by a column's key (<code>-</code>: largest first).</p>
{cycles_figure}
<script>{_SORT_SCRIPT}</script>
</body></html>
"""
    return atomic_write_text(path, doc)


def _cycle_unit(variable: str) -> str:
    """The unit of a ``cycles.csv`` variable (as :func:`gaitopt.gait.cycles.cut_cycles` writes them) from its name."""
    if variable.startswith(("grf_", "grf_measured_")):
        return "%BW"
    if "_moment" in variable:
        return "N·m/kg"
    if "_power" in variable:
        return "W/kg"
    return "m" if variable.startswith("cop_") else "deg"


def _trial_cycle_means(path: Path, variables: set) -> dict:
    """``(variable, side) -> ndarray (N_POINTS,)``: a trial's ``cycles.csv`` averaged over its cycles, for ``variables``."""
    import numpy as np

    # the samples per cycle cycles.csv is written with: gaitopt.gait.cycles.N_POINTS, not imported (it loads Drake, 0.24 s
    # of the batch parent's end for one number)
    N_POINTS = 101
    sums: dict = {}
    with open(path, newline="") as f:
        next(f, None)  # header: variable,side,cycle,percent,value
        for line in f:
            parts = line.rstrip("\r\n").split(",")
            if len(parts) != 5 or parts[0] not in variables or not parts[4]:
                continue
            acc = sums.get((parts[0], parts[1]))
            if acc is None:
                acc = sums[(parts[0], parts[1])] = (np.zeros(N_POINTS), np.zeros(N_POINTS))
            k = int(parts[3])
            if 0 <= k < N_POINTS:
                acc[0][k] += float(parts[4])
                acc[1][k] += 1.0
    with np.errstate(invalid="ignore", divide="ignore"):
        return {key: np.where(n > 0, v / n, np.nan) for key, (v, n) in sums.items()}


def _study_variables() -> tuple:
    """The (variable, title) pairs of the study figure: the key kinematics, kinetics and GRF (gaitopt.plots)."""
    # deferred: numpy and the figures once the workers are done (the parent loads neither while they run)
    from gaitopt.plots import CYCLE_GRF, CYCLE_KINEMATICS, CYCLE_KINETICS

    return CYCLE_KINEMATICS + CYCLE_KINETICS + CYCLE_GRF


def study_curves(result: BatchResult) -> dict:
    """``(variable, side) -> [(trial key, mean cycle ndarray (101,)), ...]`` over the ok trials' ``cycles.csv`` files,
    for the variables of the study figure (:func:`write_study_cycles`); a trial whose file cannot be read is left out."""
    import numpy as np

    wanted = {v for v, _ in _study_variables()}
    curves: dict = {}
    for o in result.outcomes:
        f = o.out_dir / "cycles.csv"
        if o.status != "ok" or not f.is_file():
            continue
        if o.cycle_means is not None:  # the worker's (or the earlier run's, resumed)
            means = {tuple(k.split("|", 1)): np.array(v, dtype=float) for k, v in o.cycle_means.items()}
        else:
            try:
                means = _trial_cycle_means(f, wanted)
            except (OSError, ValueError):
                continue
        for key, y in means.items():
            curves.setdefault(key, []).append((o.spec.key, y))
    return curves


def _cycle_means_payload(path: Path) -> dict | None:
    """:func:`_trial_cycle_means` of the study figure's variables as plain Python (``"variable|side" -> 101 floats``,
    NaN where no cycle has the sample), for the parent, which unpickles it without numpy; None when unreadable."""
    try:
        means = _trial_cycle_means(path, {v for v, _ in _study_variables()})
    except (OSError, ValueError):
        return None
    return {f"{var}|{side}": [float(x) for x in y.tolist()] for (var, side), y in means.items()}


#: The kinematic variables of :func:`cycle_deviations`, with the side each is taken from (None: both): those of the
#: Gait Profile Score (Baker et al. 2009: pelvis once, from the left cycles; hip, knee and ankle per side), less its foot
#: progression angle, which ``cycles.csv`` does not hold.
DEVIATION_VARIABLES = (("pelvis_tilt", "L"), ("pelvis_list", "L"), ("pelvis_rotation", "L"), ("hip_flexion", None),
                       ("hip_adduction", None), ("hip_rotation", None), ("knee_angle", None), ("ankle_angle", None))


def cycle_deviations(curves: dict) -> dict:
    """Each trial's kinematic deviation from the other trials of the study, deg: the Gait Profile Score's formula (Baker
    et al. 2009: the RMS over the variables of each variable's RMS difference over the cycle from a reference mean), its
    reference the mean cycle of all the other trials (leave-one-out, so a single outlier does not pull its own
    reference), over :data:`DEVIATION_VARIABLES` as far as the trial has them.  ``{trial key: deg}``; a study of one
    trial has none.
    """
    import numpy as np

    sq: dict = {}
    for var, only in DEVIATION_VARIABLES:
        for side in ("L", "R") if only is None else (only,):
            rows = curves.get((var, side)) or []
            if len(rows) < 2:
                continue
            Y = np.array([y for _, y in rows], dtype=float)
            ok = np.isfinite(Y)
            S, N = np.where(ok, Y, 0.0).sum(axis=0), ok.sum(axis=0)
            with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # a trial without the variable anywhere: NaN, left out
                ref = np.where(ok, (S - np.where(ok, Y, 0.0)) / (N - 1), (S / N)[None])  # the others' mean
                gvs2 = np.nanmean(np.where(ok & (N > 1), (Y - ref) ** 2, np.nan), axis=1)
            for (key, _), g in zip(rows, gvs2.tolist()):
                if np.isfinite(g):
                    sq.setdefault(key, []).append(g)
    return {key: float(np.sqrt(np.mean(v))) for key, v in sq.items()}


def subject_cycle_deviations(curves: dict, result: BatchResult) -> dict:
    """:func:`cycle_deviations` within each subject: a trial's deviation from its own subject's other trials (a trial
    unlike them: relabelled markers, another subject's file, a wrong static trial), where the study's deviation mixes in
    how the subjects differ.  ``{trial key: deg}`` for subjects of two or more trials with cycles."""
    subject_of = {o.spec.key: o.spec.subject for o in result.outcomes}
    out: dict = {}
    for subj in sorted(set(subject_of.values())):
        mine = {k: [(key, y) for key, y in rows if subject_of.get(key) == subj] for k, rows in curves.items()}
        out.update(cycle_deviations({k: v for k, v in mine.items() if v}))
    return out


def write_study_cycles(result: BatchResult, path, curves: dict | None = None) -> Path | None:
    """Write ``cycles.svg``: every ok trial's mean gait cycle of the key kinematics, kinetics and GRF, one thin line per
    trial and side (its name shown when the pointer rests on it), with the trials' mean ± SD per side
    (:func:`gaitopt.plots.study_cycles_svg`): the study at a glance, where a trial unlike the others (a relabelled
    marker, a wrong static trial) stands out.  ``curves``: :func:`study_curves` of ``result`` when already read.
    Nothing is written (and an old figure removed) without any cycle."""
    p = Path(path)
    curves = study_curves(result) if curves is None else curves
    svg = ""
    if curves:
        from gaitopt.plots import study_cycles_svg

        variables = _study_variables()
        n = len({name for rows in curves.values() for name, _ in rows})
        svg = study_cycles_svg(curves, variables=variables, units={v: _cycle_unit(v) for v, _ in variables},
                               title=f"Gait cycles of {n} trial{'s' if n != 1 else ''}")
    if not svg:
        if p.exists():
            p.unlink()
        return None
    from gaitopt.plots import write_svg

    return write_svg(svg, p)


def combine_cycles(result: BatchResult, path) -> Path | None:
    """Concatenate every ok trial's ``cycles.csv`` into ``path`` with ``trial`` and ``subject`` first
    (:func:`combine_trial_csv`)."""
    return combine_trial_csv(result, "cycles.csv", path)


def combine_trial_csv(result: BatchResult, name: str, path) -> Path | None:
    """Concatenate every ok trial's CSV file ``name`` (``cycles.csv``, ``spatiotemporal.csv``) into ``path`` with
    ``trial`` and ``subject`` first.

    Columns are the union over the files (in first-seen order); a file without a column leaves it
    empty. Nothing is written (and an old combined file removed) when no trial folder has one; trials
    whose file has no cycle (a header only) add their columns and no row.

    Returns
    -------
    pathlib.Path or None
    """
    from gaitopt._files import atomic_output  # standard library only: the parent of a batch loads no numpy

    files = [(o, o.out_dir / name) for o in result.outcomes if o.status == "ok" and (o.out_dir / name).is_file()]
    p = Path(path)
    if not files:
        if p.exists():
            p.unlink()
        return None
    # two passes, one file in memory at a time: the headers (the union of the columns), then the rows, streamed into
    # the file (a study of 500 trials' files is about 450 MB of text, which the parent held three times over)
    heads, header = [], []
    for _, f in files:
        with open(f, encoding="utf-8", newline="") as fh:
            head = next(csv.reader([fh.readline().rstrip("\r\n")]), [])
        heads.append(head)
        header += [k for k in head if k not in header and k not in ("trial", "subject")]
    with atomic_output(p) as tmp, open(tmp, "w", encoding="utf-8", newline="") as out:
        w = csv.writer(out, lineterminator="\n")
        w.writerow(["trial", "subject", *header])
        for (o, f), head in zip(files, heads):
            prefix = io.StringIO()
            csv.writer(prefix, lineterminator="").writerow([o.spec.name, o.spec.subject])
            lead = prefix.getvalue()
            text = f.read_text(encoding="utf-8")
            body = text.split("\n", 1)[1] if "\n" in text else ""
            if head == header and '"' not in text and "\r" not in text:
                # the common case (every trial has the same columns, plain numbers and names): prefix each line as is
                lines = [ln for ln in body.split("\n") if ln]
                if lines:
                    out.write("\n".join(f"{lead},{ln}" for ln in lines) + "\n")
                continue
            for r in csv.DictReader(io.StringIO(text)):
                w.writerow([o.spec.name, o.spec.subject, *(r.get(k) if r.get(k) is not None else "" for k in header)])
    return p


def read_batch_csv(path) -> list:
    """Rows of a ``batch.csv`` as dicts of strings (for tests and studies)."""
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


