"""Study: gaitopt's optimisation pipeline vs the thesis' closed forms vs OpenSim, on every shared trial.

Usage::

    python studies/optimisation_vs_closed_form.py --out DIR [--trials subject01_walk1 PiG_Motion3_FF ...] [--no-opensim]

Writes ``DIR/table.md`` and ``DIR/table.csv`` (one table: rows IK, GRF, ID, timings; the CSV holds one
number per line), ``DIR/figures/*.png`` with the CSV of every plotted series next to each figure, and
prints the table.  Every number comes from this one command.

Method
------
Trials: OpenSim's ``gait2392_subject01/subject01_walk1`` (TRC + two plates in ``subject01_walk1_grf.mot``)
and every C3D file of ``c3d/walking`` read with ``gaitopt.io.read_trial``; a trial that cannot be used
(no C3D reader yet, no plates, a static calibration trial, missing landmarks) gets a row saying why.

Models: subject01 with the scaled ``subject01_simbody.osim`` imported into Drake; the C3D trials with the
shipped humanoid, scaled to the file's subject and calibrated by :func:`gaitopt.pipeline.run` (from the
session's static trial when the data README names one, ``PiG_Calibration-FlatFoot-One`` for
``PiG_Motion3_FF``; otherwise from the walking trial itself).

1. **IK.**  gaitopt's trajectory IK (:func:`gaitopt.pipeline.run`: all model markers found in the trial,
   weight 1, acceleration penalty equivalent to a 6 Hz low-pass); on subject01 also gaitopt's per-frame IK
   on OpenSim's own IK setup (:func:`gaitopt.kinematics.solve_ik_setup`: same weights, coordinate tasks and
   time range) and OpenSim 4.6's result (``reference_opensim46``).  Marker error per frame = RMS over the
   markers present (OpenSim's ``marker_error_RMS``); the table gives its mean and max over frames and the
   largest single marker error.  Joint angles: RMS difference (deg) of hip/knee/ankle flexion to OpenSim's
   IK where that reference exists (subject01), on OpenSim's frames.  The closed-form baseline: the thesis'
   landmarks (Table 2.1) from markers when the marker set has them, else the joint centres of gaitopt's
   fitted model (said in the row); its sagittal segment angles (eq. 3.9-3.11) give the knee flexion
   ``θ1-θ2``, the thigh inclination ``θ1-π`` (compared with ``pelvis_tilt + hip_flexion``, the thesis
   having no pelvis segment) and the foot-shank angle ``θ3-θ2`` (compared with ``ankle_angle`` after
   removing its mean offset, which depends on where the foot markers sit; the offset is reported).  On
   C3D trials the closed-form angles are compared with gaitopt's IK (no OpenSim reference exists) and the
   marker-derived joint centres with the fitted model's (mm).
2. **GRF** (trials with plates; plates used only to score).  Four estimates from kinematics on the same
   frames: gaitopt's QP (:func:`gaitopt.grf.estimate_grf`, inside ``pipeline.run``), the smooth-transition
   split (:func:`gaitopt.grf.smooth_transition_grf`) and the thesis' 3D CoM+ZMP split
   (:func:`gaitopt.baseline.thesis.com_zmp_grf`) -- these three from the same gaitopt kinematics, CoM and
   detected contacts -- and the thesis' own pipeline: 3D CoM+ZMP and 2D Lagrangian+ZMP
   (:func:`gaitopt.baseline.thesis.lagrangian_zmp_grf`) on the thesis' landmarks and segment table (Winter,
   scaled to the model's mass and the measured landmark lengths), gait phases from the file's events or,
   without events, from kinematics (Zeni et al. 2008).  Reference: the plates assigned to the nearest foot
   (:func:`gaitopt.grf.assign_plates_to_feet`).  Scores (:func:`gaitopt.pipeline.grf_scores`) per foot and
   world axis (x anteroposterior, y mediolateral, z vertical) over the frames where that foot's plate load
   exceeds 20 N and every estimate exists: RMSE (N, %BW), Pearson r, median horizontal CoP error (mm).
3. **ID** with measured GRF: hip/knee/ankle flexion moments, RMS differences (N·m/kg).  On subject01,
   (a) on OpenSim's IK coordinates: Drake (:func:`gaitopt.dynamics.inverse_dynamics` on OpenSim's ID setup:
   6 Hz, 0.4-1.6 s, ExternalLoads) and the thesis' 2D (section 3.1, Fourier derivatives) and 3D (section
   3.3, closed-form IK + recursive Newton-Euler) on the model's joint centres posed by those coordinates,
   each vs OpenSim 4.6's ID and the thesis vs Drake; (b) the whole gaitopt chain (gaitopt IK, Drake ID with
   the plates, and with gaitopt's estimated GRF) vs OpenSim, and the thesis on gaitopt's fit vs Drake.  On
   C3D trials: the thesis vs Drake on the same trial (no OpenSim reference), and Drake with estimated vs
   with measured GRF.
4. **Timings**: wall time of each method in this run (s, frames/s); OpenSim 4.6's IK and ID tools run on
   their setups in a subprocess (``/work/venv-osim`` or ``$GAITOPT_OPENSIM_PYTHON``) when installed, and
   the ratio gaitopt / OpenSim is printed (never asserted).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
import traceback
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

S01 = "opensim/gait2392_subject01"
C3D_DIR = "c3d/walking"
SUBJECT01 = "subject01_walk1"
STATIC_OF = {"PiG_Motion3_FF": "PiG_Calibration-FlatFoot-One"}
"""Static calibration trial of a walking trial's session, as the shared data README documents them."""
JOINTS = ("hip_flexion", "knee_angle", "ankle_angle")
SIDES = ("r", "l")
AXES = (("z", "vertical"), ("x", "AP"), ("y", "ML"))
GRF_METHODS = (
    ("qp", "gaitopt QP (OSQP)"),
    ("smooth", "smooth transition (Ren 2008 style)"),
    ("zmp_same", "thesis 3D CoM+ZMP split, gaitopt CoM + contacts"),
    ("zmp3d", "thesis 3D CoM+ZMP (thesis landmarks, segments, phases)"),
    ("lag2d", "thesis 2D Lagrangian+ZMP (thesis landmarks, segments, phases)"),
)
STAGES = ("IK", "GRF", "ID", "timing")


# ======================================================================================== table
@dataclass
class Row:
    """One row of the study table: values {quantity: (value, unit)}; ``note`` says why a value is missing."""

    stage: str
    trial: str
    method: str
    values: dict = field(default_factory=dict)
    foot: str = ""
    reference: str = ""
    frames: int | None = None
    note: str = ""


class Table:
    """Rows of the study, written as one markdown table per stage and one long CSV."""

    def __init__(self):
        self.rows: list[Row] = []

    def add(self, stage, trial, method, values=None, **kw) -> Row:
        r = Row(stage, trial, method, dict(values or {}), **kw)
        self.rows.append(r)
        return r

    def not_run(self, stage, trial, method, why, **kw) -> Row:
        return self.add(stage, trial, method, {}, note=f"not run: {why}", **kw)

    # ---------------------------------------------------------------- output
    def csv_rows(self):
        for r in self.rows:
            if not r.values:
                yield [r.stage, r.trial, r.method, r.foot, r.reference, "", None, "", r.frames, r.note]
            for q, (v, u) in r.values.items():
                yield [r.stage, r.trial, r.method, r.foot, r.reference, q, _num(v), u, r.frames, r.note]

    def markdown(self) -> str:
        out = []
        titles = {"IK": "IK: marker fit and joint angles", "GRF": "GRF from kinematics vs force plates (stance frames, same frames for every method)",
                  "ID": "ID with measured GRF: RMS differences of flexion moments (N·m/kg)", "timing": "Timings (this run)"}
        for st in STAGES:
            rows = [r for r in self.rows if r.stage == st]
            if not rows:
                continue
            out += [f"## {titles[st]}", ""]
            # one sub-table per family of quantities (rows whose first quantity is the same), then the rows that did not run
            groups: dict = {}
            for r in rows:
                if r.values:
                    groups.setdefault(next(iter(r.values)), []).append(r)
            for grows in groups.values():
                quantities = []
                for r in grows:
                    quantities += [q for q in r.values if q not in quantities]
                units = {q: u for r in grows for q, (_, u) in r.values.items()}
                has_foot = any(r.foot for r in grows)
                has_ref = any(r.reference for r in grows)
                header = ["trial", "method"] + (["foot"] if has_foot else []) + (["vs"] if has_ref else []) + ["frames"]
                header += [f"{q} ({units[q]})" if units[q] else q for q in quantities] + ["note"]
                body = []
                for r in grows:
                    line = [r.trial, r.method] + ([r.foot] if has_foot else []) + ([r.reference] if has_ref else [])
                    line.append("" if r.frames is None else r.frames)
                    line += [_fmt(r.values[q][0]) if q in r.values else "" for q in quantities]
                    line.append(r.note)
                    body.append(line)
                out += [C.md_table(header, body), ""]
            missing = [r for r in rows if not r.values]
            if missing:
                out += [f"{st}: methods that could not run, and why:", "", C.md_table(["trial", "method", "why"], [[r.trial, r.method, r.note] for r in missing]), ""]
        return "\n".join(out)


def _num(v):
    if v is None:
        return None
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return None if not math.isfinite(float(v)) else float(v)
    return v


def _fmt(v) -> str:
    v = _num(v)
    if v is None:
        return "n/a"
    if isinstance(v, float):
        a = abs(v)
        if a == 0:
            return "0"
        if a >= 100:
            return f"{v:.0f}"
        if a >= 1:
            return f"{v:.2f}"
        if a >= 0.01:
            return f"{v:.3f}"
        return f"{v:.1e}"
    return str(v)


# ======================================================================================== trials
@dataclass
class Case:
    """A trial ready for the study (or the reason it is not)."""

    name: str
    trial: object = None
    model: object = None
    static: object = None
    files: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    skip: str | None = None
    load_s: float = 0.0


@dataclass
class AngleRef:
    """Reference joint angles in gait2392's names and signs, deg: ``column(name)`` at ``times``.

    ``offsets`` True when the reference's segment axes differ from the model's (Plug-in Gait: pelvis
    from the ASIS/PSIS, foot from the heel-toe line): angles are then compared after removing the
    mean difference, which is reported as the offset.
    """

    label: str
    times: np.ndarray
    columns: dict
    offsets: bool = False

    def column(self, name):
        return self.columns[name]

    def has(self, name):
        return name in self.columns


def opensim_angle_ref(storage) -> AngleRef:
    """OpenSim IK coordinates (deg) as a reference."""
    cols = {n: np.asarray(storage.column(n), float) for n in storage.labels if n != "time"}
    return AngleRef("OpenSim 4.6 IK", np.asarray(storage.times, float), cols)


def plugin_gait_angle_ref(trial) -> AngleRef | None:
    """Plug-in Gait sagittal angles stored in a C3D (``Trial.model_outputs``) in gait2392 signs, or None.

    Plug-in Gait's first angle component is sagittal: hip flexion +, knee flexion +, ankle dorsiflexion +,
    pelvis anterior tilt +.  gait2392: hip_flexion +, knee_angle = -knee flexion, ankle_angle = dorsiflexion +,
    pelvis_tilt = -anterior tilt.  Samples stored as exact zeros (frames the lab software did not compute)
    are missing.
    """
    ang = (getattr(trial, "model_outputs", None) or {}).get("angles") or {}

    def find(stem):
        for lab in sorted(ang):
            if lab.upper().startswith(stem.upper()):
                a = np.array(ang[lab], float)[:, 0]
                a[np.all(np.asarray(ang[lab]) == 0, axis=1)] = np.nan
                return a
        return None

    cols = {}
    for s, S in (("r", "R"), ("l", "L")):
        for key, stem, sign in (("hip_flexion", "HipAngles", 1.0), ("knee_angle", "KneeAngles", -1.0), ("ankle_angle", "AnkleAngles", 1.0)):
            a = find(S + stem)
            if a is not None:
                cols[f"{key}_{s}"] = sign * a
    pel = find("RPelvisAngles")
    if pel is None:
        pel = find("LPelvisAngles")
    if pel is not None:
        cols["pelvis_tilt"] = -pel
    if not cols:
        return None
    return AngleRef("Plug-in Gait (file)", np.asarray(trial.times, float), cols, offsets=True)


def c3d_reader():
    """gaitopt's C3D reader, or raise MissingDataError saying it is not available."""
    from gaitopt.errors import MissingDataError

    try:
        from gaitopt.io import read_trial

        return read_trial
    except ImportError:
        pass
    try:
        from gaitopt.io.c3d import read_c3d

        return read_c3d
    except ImportError:
        raise MissingDataError("C3D reader not available (gaitopt.io has no read_trial / gaitopt.io.c3d.read_c3d in this checkout)") from None


def available_trials() -> list[str]:
    """Names of every shared trial: subject01 and the C3D walking files."""
    from gaitopt.datasets import shared_file

    names = []
    if shared_file(S01 + "/subject01_walk1.trc") is not None:
        names.append(SUBJECT01)
    d = shared_file(C3D_DIR)
    if d is not None:
        names += sorted(p.stem for p in d.glob("*.c3d"))
    return names


def load_case(name: str) -> Case:
    """Read a trial, its model choice, static trial and references."""
    from gaitopt.datasets import shared_file

    t0 = time.perf_counter()
    case = Case(name)
    if name == SUBJECT01:
        from gaitopt.io import plates_from_storage
        from gaitopt.io import read_trc
        from gaitopt.model import load_model

        d = shared_file(S01)
        files = {k: d / v for k, v in {
            "trc": "subject01_walk1.trc", "grf_mot": "subject01_walk1_grf.mot", "grf_xml": "subject01_walk1_grf.xml",
            "osim": "subject01_simbody.osim", "ik_setup": "subject01_Setup_IK.xml", "id_setup": "subject01_Setup_InverseDynamics.xml",
            "ref_ik": "reference_opensim46/subject01_walk1_ik.mot", "ref_id": "reference_opensim46/subject01_walk1_id.sto",
            "ref_err": "reference_opensim46/subject01_ik_marker_errors.sto"}.items()}
        trial = read_trc(files["trc"])
        trial, shift = C.uniform_times(trial)
        if shift:
            case.notes.append(f"TRC times printed to 1 ms: re-timed to the uniform {trial.rate_hz:g} Hz grid (largest shift {shift * 1e3:.2f} ms)")
        trial = replace(trial, forceplates=tuple(plates_from_storage(files["grf_mot"])))
        case.trial, case.files = trial, files
        t = time.perf_counter()
        case.model = load_model(str(files["osim"]))
        case.files["import_s"] = time.perf_counter() - t
        case.notes.append(f"model {files['osim'].name} imported ({case.model.total_mass:.1f} kg)")
    else:
        path = shared_file(f"{C3D_DIR}/{name}.c3d")
        if path is None:
            case.skip = "file not in the shared data"
            return case
        try:
            read = c3d_reader()
            trial = read(path)
        except Exception as e:  # reader missing or file unreadable: the row says which
            case.skip = f"{type(e).__name__}: {e}" if not type(e).__name__ == "MissingDataError" else str(e)
            return case
        if trial.n_frames < 10:
            case.skip = f"{trial.n_frames} frame(s): a static calibration trial, not a walking trial"
            if name in STATIC_OF.values():
                case.skip += f" (used as the static trial of {', '.join(k for k, v in STATIC_OF.items() if v == name)})"
            return case
        try:
            trial, shift = C.uniform_times(trial)
        except ValueError as e:
            case.skip = str(e)
            return case
        case.trial = trial
        case.model = "humanoid"
        if name in STATIC_OF:
            sp = shared_file(f"{C3D_DIR}/{STATIC_OF[name]}.c3d")
            if sp is not None:
                case.static = read(sp)
                case.notes.append(f"static trial {sp.name}")
        if not trial.forceplates:
            case.notes.append("no force plates")
    case.load_s = time.perf_counter() - t0
    return case


# ======================================================================================== helpers
def angle_diffs_deg(kin_times, q_of, ref: AngleRef, *, names, valid=None) -> tuple[dict, dict, int]:
    """RMS difference, deg, of coordinates ``names`` (``q_of(name)`` rad at kin_times) to a reference, on its frames inside kin's span.

    ``valid`` (bool, kin frames) restricts to frames the fit used markers on.  Against a reference with
    other segment axes (``ref.offsets``) the mean difference is removed first (returned in ``offsets``).
    """
    out, offs = {}, {}
    rt = ref.times
    inside = (rt >= kin_times[0] - 1e-9) & (rt <= kin_times[-1] + 1e-9)
    if valid is not None:
        inside &= np.interp(rt, kin_times, valid.astype(float)) > 0.5
    n_used = 0
    for n in names:
        if not ref.has(n):
            continue
        d = np.degrees(np.interp(rt[inside], kin_times, q_of(n))) - ref.column(n)[inside]
        if ref.offsets:
            offs[n] = float(np.nanmean(d))
            d = d - offs[n]
        out[n] = C.rms(d)
        n_used = max(n_used, int(np.isfinite(d).sum()))
    return out, offs, n_used


def thesis_sagittal(theta_by_side) -> dict:
    """Closed-form sagittal angles (rad): thigh inclination, knee flexion as knee_angle sign, foot-shank angle."""
    out = {}
    for s, th in theta_by_side.items():
        out[f"hip_{s}"] = th[:, 0] - np.pi  # thigh inclination, forward positive
        out[f"knee_{s}"] = th[:, 1] - th[:, 0]  # = -(θ1-θ2): gait2392 knee_angle is negative in flexion
        out[f"ankle_{s}"] = th[:, 2] - th[:, 1]  # foot relative to shank (offset removed when compared)
    return out


def sagittal_reference(q_of) -> dict:
    """The same quantities from model coordinates (rad)."""
    out = {}
    for s in SIDES:
        out[f"hip_{s}"] = q_of("pelvis_tilt") + q_of(f"hip_flexion_{s}")
        out[f"knee_{s}"] = q_of(f"knee_angle_{s}")
        out[f"ankle_{s}"] = q_of(f"ankle_angle_{s}")
    return out


def compare_sagittal(ta, A, tb, B) -> tuple[dict, dict, int]:
    """RMS differences (deg) of closed-form sagittal angles A (at ta, NaN outside its window) vs B (at tb)."""
    res, offs = {}, {}
    n = 0
    for k, a in A.items():
        ok = np.isfinite(a) & (ta >= tb[0] - 1e-9) & (ta <= tb[-1] + 1e-9)
        good = np.isfinite(B[k])
        b = np.interp(ta[ok], tb[good], B[k][good])
        d = np.degrees(a[ok] - b)
        if k.startswith("ankle"):
            offs[k] = float(np.mean(d))
            d = d - offs[k]
        res[k] = C.rms(d)
        n = max(n, int(ok.sum()))
    return res, offs, n


def moment_diffs(t, tau_of, ref_t, ref_of, mass) -> tuple[dict, int]:
    """RMS differences N·m/kg of the six flexion moments: ``tau_of(coord)`` at t vs ``ref_of(coord)`` at ref_t (interpolated onto t inside ref's span)."""
    out = {}
    n = 0
    for s in SIDES:
        for j in JOINTS:
            c = f"{j}_{s}"
            a = tau_of(c)
            r = np.interp(t, ref_t, ref_of(c), left=np.nan, right=np.nan)
            d = (a - r) / mass
            out[c] = C.rms(d)
            n = max(n, int(np.isfinite(d).sum()))
    return out, n


def moment_values(d: dict) -> dict:
    return {c: (d[c], "N·m/kg") for c in (f"{j}_{s}" for j in JOINTS for s in SIDES)}


def from_loads(jl):
    return lambda c: jl.tau[:, jl.coordinate_names.index(c)]


def thesis_tau(res_by_side):
    """tau_of for thesis results {side: PlanarLegLoads | Leg3DLoads}."""
    def f(c):
        s = c[-1]
        r = res_by_side[s]
        return r.tau[:, list(r.coordinate_names).index(c)]

    return f


def thesis_inputs(model, kin, trial, meas, *, fit_description):
    """Thesis landmarks, window, heading, segments, contacts and trunk choice for one set of kinematics.

    Landmarks from markers when the marker set has them (Table 2.1 rules); else the joint centres of
    ``model`` posed by ``kin.q`` with heel/forefoot/trunk from the markers.  Returns a dict or raises
    MissingDataError naming what is missing.
    """
    from gaitopt.baseline.thesis import joint_centres_from_markers, joint_centres_from_model, progression_rotation, scaled_segments
    from gaitopt.baseline.thesis.joint_centres import LANDMARKS
    from gaitopt.baseline.thesis.zmp import contacts_from_events, contacts_from_kinematics
    from gaitopt.errors import MissingDataError

    idx = np.array([int(np.argmin(np.abs(trial.times - t))) for t in kin.times])
    sub = replace(trial, times=np.asarray(kin.times, float), p_WM=trial.p_WM[idx], forceplates=())
    why_markers = None
    try:
        jc = joint_centres_from_markers(sub)
        src = "markers (" + "; ".join(f"{k}: {v}" for k, v in jc.sources.items() if k.endswith("_r")) + ")"
    except MissingDataError as e:
        why_markers = str(e)
        jc = joint_centres_from_model(model, kin.q, kin.times, trial=sub, fit_description=fit_description)
        src = f"joint centres of {model.name} posed by {fit_description}; heel/forefoot from markers"
    short = "landmarks from markers" if why_markers is None else f"joint centres of the model posed by {fit_description}"
    needed = [f"{lm}_{s}" for s in SIDES for lm in LANDMARKS]
    jc, win = C.longest_valid_window(jc, needed)
    pelvis = 0.5 * (jc["hip_r"] + jc["hip_l"])[win]
    R_HW = progression_rotation(pelvis)
    L = C.landmark_lengths(jc, win)
    seg = scaled_segments(model.total_mass, height_m=trial.subject.height_m, lengths_m=L, table="winter")
    trunk = "markers" if jc.has("trunk") and np.all(np.isfinite(jc["trunk"][win])) else "vertical"
    events = [e for e in trial.events if kin.times[0] <= e.time_s <= kin.times[-1]]
    if events and {e.side for e in events} == {"L", "R"}:
        contact, csrc = contacts_from_events(kin.times, events), "events of the file"
    else:
        jk = replace(jc, times=jc.times[win], p_WJ=jc.p_WJ[win])
        contact = np.zeros((len(jc.times), 2), bool)
        contact[win] = contacts_from_kinematics(jk, R_HW=R_HW)
        csrc = "kinematics (Zeni et al. 2008)"
    return {"jc": jc, "window": win, "R_HW": R_HW, "seg": seg, "trunk": trunk, "contact": contact, "contact_source": csrc,
            "jc_source": src, "jc_short": short, "why_not_markers": why_markers, "lengths": L, "trial_sub": sub}


def run_thesis_id(th, grf):
    """Thesis 2D (Fourier) and 3D (section 3.3) leg moments per side with the given per-foot loads; (results, seconds)."""
    from gaitopt.baseline.thesis import leg_inverse_dynamics_3d, planar_leg_inverse_dynamics

    out = {"2D": {}, "3D": {}}
    t2 = t3 = 0.0
    for s in SIDES:
        t = time.perf_counter()
        out["2D"][s] = planar_leg_inverse_dynamics(th["jc"], grf, th["seg"], side=s, method="fourier", R_HW=th["R_HW"], frames=th["window"])
        t2 += time.perf_counter() - t
        t = time.perf_counter()
        out["3D"][s] = leg_inverse_dynamics_3d(th["jc"], grf, th["seg"], side=s, with_foot=True, method="fourier", R_HW=th["R_HW"], frames=th["window"])
        t3 += time.perf_counter() - t
    return out, {"2D": t2, "3D": t3}


# ======================================================================================== one trial
def study_trial(case: Case, tab: Table, figdir: Path, *, opensim: bool, log) -> dict:
    """All rows of one trial; returns the series for the summary figures."""
    from gaitopt import pipeline
    from gaitopt.frames import STANDARD_GRAVITY

    name = case.name
    series = {"name": name}
    trial = case.trial
    has_plates = len(trial.forceplates) > 0
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = pipeline.run(trial, model=case.model, static=case.static, grf="both" if has_plates else "estimated", cutoff_hz=6.0, progress=False)
    wall_pipeline = time.perf_counter() - t0
    model, kin = res.model, res.kinematics
    mass = model.total_mass
    bw = mass * STANDARD_GRAVITY
    T = kin.n_frames
    minfo = res.summary.get("model", {})
    cal = "calibrated" if minfo.get("calibrated") else "not calibrated"
    model_desc = f"{model.name}, {mass:.1f} kg" + (f", {cal}" if isinstance(case.model, str) else "")
    log(f"  {name}: {T} frames, model {model_desc}; pipeline {wall_pipeline:.1f} s")
    s01 = name == SUBJECT01
    if isinstance(case.model, str) and trial.subject.mass_kg is None:
        case.notes.append(f"the file gives no subject mass: the shipped model's {mass:.0f} kg scales the QP estimate and %BW")
    note_common = "; ".join(case.notes)

    # ------------------------------------------------------------------ IK
    ik_names = [f"{j}_{s}" for s in SIDES for j in JOINTS]
    ref_ik = None
    if s01:
        from gaitopt.io import read_storage

        ref_ik = opensim_angle_ref(read_storage(case.files["ref_ik"]))
        ref_err = read_storage(case.files["ref_err"])
    else:
        ref_ik = plugin_gait_angle_ref(trial)

    def ik_row(method, k, extra_note=""):
        vals = {"marker RMS mean": (1e3 * float(np.nanmean(k.marker_rms)), "mm"), "marker RMS max": (1e3 * float(np.nanmax(k.marker_rms)), "mm"),
                "largest marker error": (1e3 * float(np.nanmax(k.marker_max)), "mm")}
        # frames (with markers) where a flexion coordinate sits on its bound: a fit the limits, not the markers, decided
        lim = model.coordinate_limits()
        seen = np.isfinite(k.marker_rms) if k.marker_rms is not None else np.ones(k.n_frames, bool)
        at_any = np.zeros(k.n_frames, bool)
        which = []
        for c in ik_names:
            lo, hi = lim[c]
            qc = k.coordinate(c)
            at = seen & ((qc <= lo + 1e-3) | (qc >= hi - 1e-3))
            if at.any():
                which.append(f"{c} {100 * at.sum() / max(seen.sum(), 1):.1f}%")
            at_any |= at
        vals["frames with a flexion at its bound"] = (100 * at_any.sum() / max(seen.sum(), 1), "%")
        if which:
            extra_note = "; ".join(x for x in (extra_note, "at bound: " + ", ".join(which)) if x)
        ref = ""
        if ref_ik is not None:
            d, offs, _ = angle_diffs_deg(k.times, k.coordinate, ref_ik, names=ik_names, valid=seen)
            vals.update({c: (v, "deg") for c, v in d.items()})
            ref = ref_ik.label
            if offs:
                extra_note = "; ".join(x for x in (extra_note, "mean offsets removed (" + ", ".join(f"{c} {v:+.1f}°" for c, v in offs.items()) + ")") if x)
        tab.add("IK", name, method, vals, reference=ref, frames=k.n_frames, note=extra_note)

    ik_row("gaitopt trajectory IK (pipeline.run)", kin,
           f"{len(kin.marker_names)} markers weight 1; model {model_desc}" + (f"; {note_common}" if note_common else ""))
    kin_setup = None
    if s01:
        from gaitopt.kinematics import solve_ik_setup

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t = time.perf_counter()
            kin_setup, setup, _ = solve_ik_setup(case.files["ik_setup"], model=model)
            t_setup = time.perf_counter() - t
        ik_row("gaitopt per-frame IK on OpenSim's IK setup", kin_setup, "same marker weights, coordinate tasks, 0.5-2.5 s")
        from gaitopt.kinematics import coordinate_tasks_from_setup, solve_trajectory

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t = time.perf_counter()
            tasks, _ = coordinate_tasks_from_setup(setup, model)
            kin_tw = solve_trajectory(model, trial, cutoff_hz=6.0, marker_weights=setup.marker_weights, coordinate_tasks=tasks,
                                      time_range=setup.time_range)
            t_tw = time.perf_counter() - t
        ik_row("gaitopt trajectory IK, OpenSim setup's weights + tasks", kin_tw,
               "6 Hz-equivalent smoothing (OpenSim's IK is unfiltered); the weights, not the solver, explain the pipeline row's hip offset")
        tab.add("IK", name, "OpenSim 4.6 IK (reference file)", {
            "marker RMS mean": (1e3 * float(np.mean(ref_err.column("marker_error_RMS"))), "mm"),
            "marker RMS max": (1e3 * float(np.max(ref_err.column("marker_error_RMS"))), "mm"),
            "largest marker error": (1e3 * float(np.max(ref_err.column("marker_error_max"))), "mm")},
            reference="OpenSim 4.6 IK", frames=len(ref_err.times), note="the reference itself (angle differences 0 by definition)")

    # thesis landmarks, on gaitopt's fit
    th = None
    try:
        th = thesis_inputs(model, kin, trial, res.grf_measured, fit_description="gaitopt trajectory IK")
    except Exception as e:
        tab.not_run("IK", name, "thesis closed form (Table 2.1 landmarks)", f"{type(e).__name__}: {e}")
    if th is not None:
        if th["why_not_markers"]:
            tab.not_run("IK", name, "thesis landmarks from markers (Table 2.1)", th["why_not_markers"].split(". Add")[0])
        series["thesis_jc_source"] = th["jc_source"]

    # ------------------------------------------------------------------ GRF
    grf_series = {}
    if not has_plates:
        tab.not_run("GRF", name, "all GRF methods", "the trial has no force plates to score against")
    else:
        grf_series = study_grf(case, tab, res, th, bw, log)
    # thesis ID + angles with measured GRF on gaitopt's fit
    thesis_id = None
    t_thesis = {}
    if th is not None and res.grf_measured is not None:
        try:
            thesis_id, t_thesis = run_thesis_id(th, res.grf_measured)
        except Exception as e:
            tab.not_run("ID", name, "thesis 2D/3D on gaitopt's fit", f"{type(e).__name__}: {e}")
    if th is not None:
        # closed-form sagittal angles (eq. 3.9-3.11) need no GRF: use the thesis' own function via the 2D result when available
        if thesis_id is not None:
            theta = {s: thesis_id["2D"][s].theta_measured for s in SIDES}
        else:
            from gaitopt.baseline.thesis.planar2d import segment_angles_2d, to_sagittal

            theta = {}
            for s in SIDES:
                P = [to_sagittal(th["jc"][f"{lm}_{s}"], th["R_HW"]) for lm in ("hip", "knee", "ankle", "heel", "forefoot")]
                theta[s] = segment_angles_2d(*P)[0]
                mask = np.zeros(T, bool)
                mask[th["window"]] = True
                theta[s][~mask] = np.nan
        A = thesis_sagittal(theta)
        jc_note = th["jc_source"]
        if ref_ik is not None and all(ref_ik.has(c) for c in ("pelvis_tilt", *ik_names)):
            qref = lambda n: np.radians(ref_ik.column(n))  # noqa: E731
            d, offs, n = compare_sagittal(kin.times, A, ref_ik.times, sagittal_reference(qref))
            ref = ref_ik.label
        else:
            d, offs, n = compare_sagittal(kin.times, A, kin.times, sagittal_reference(kin.coordinate))
            ref = "gaitopt trajectory IK"
        vals = {f"{j}_{s}": (d[f"{j.split('_')[0]}_{s}"], "deg") for s in SIDES for j in JOINTS}
        tab.add("IK", name, "thesis sagittal angles (eq. 3.9-3.11)", vals, reference=ref, frames=n,
                note=f"hip = thigh inclination vs pelvis_tilt+hip_flexion; ankle offset removed ({', '.join(f'{k} {v:+.1f}°' for k, v in offs.items())}); "
                     f"landmarks: {jc_note}")
        series["angles_thesis"] = (kin.times, A)
        if th["why_not_markers"] is None:
            # marker-derived joint centres vs the fitted model's
            centres = model.joint_centers(kin.q)
            vals = {}
            for s in SIDES:
                for lm in ("hip", "knee", "ankle"):
                    jn = f"{lm}_{s}"
                    if jn in centres:
                        vals[f"{lm}_{s} centre"] = (1e3 * C.rms(np.linalg.norm(th["jc"][jn][th["window"]] - centres[jn][th["window"]], axis=1)), "mm")
            tab.add("IK", name, "thesis joint centres from markers vs fitted model's", vals, reference="gaitopt model joint centres",
                    frames=th["window"].stop - th["window"].start, note=jc_note)

    # ------------------------------------------------------------------ ID
    id_series = {}
    if has_plates:
        id_series = study_id(case, tab, res, th, thesis_id, mass, log)
    else:
        tab.not_run("ID", name, "ID with measured GRF", "the trial has no force plates")

    # ------------------------------------------------------------------ timings
    tm = res.timings_s
    if isinstance(case.model, str):
        tab.add("timing", name, "gaitopt model scaling + calibration", {"wall": (tm.get("model"), "s")}, note=cal)
    else:
        tab.add("timing", name, "gaitopt .osim import into Drake", {"wall": (case.files.get("import_s"), "s")})
    tab.add("timing", name, "gaitopt trajectory IK", {"wall": (tm.get("ik"), "s"), "frames/s": (T / tm["ik"], "")}, frames=T)
    if kin_setup is not None:
        tab.add("timing", name, "gaitopt trajectory IK (setup weights)", {"wall": (t_tw, "s"), "frames/s": (kin_tw.n_frames / t_tw, "")}, frames=kin_tw.n_frames)
        tab.add("timing", name, "gaitopt per-frame IK (setup)", {"wall": (t_setup, "s"), "frames/s": (kin_setup.n_frames / t_setup, "")}, frames=kin_setup.n_frames,
                note="includes reading the setup and TRC")
    if "grf_estimated" in tm:
        tab.add("timing", name, "gaitopt GRF QP (wrench + contacts + OSQP)", {"wall": (tm["grf_estimated"], "s"), "frames/s": (T / tm["grf_estimated"], "")}, frames=T)
    for k, (lab, secs) in grf_series.get("timings", {}).items():
        tab.add("timing", name, lab, {"wall": (secs, "s"), "frames/s": (T / secs if secs > 0 else None, "")}, frames=T)
    tab.add("timing", name, "gaitopt Drake ID (all ID runs of pipeline.run)", {"wall": (tm.get("id"), "s")}, frames=T)
    for k, secs in t_thesis.items():
        tab.add("timing", name, f"thesis {k} ID (both legs)", {"wall": (secs, "s"), "frames/s": (T / secs if secs > 0 else None, "")}, frames=T)
    for lab, secs, n, extra in id_series.get("timings", []):
        tab.add("timing", name, lab, {"wall": (secs, "s"), "frames/s": (n / secs if secs else None, ""), **extra}, frames=n)
    tab.add("timing", name, "gaitopt pipeline.run total", {"wall": (tm.get("total"), "s")}, frames=T)
    if s01 and opensim:
        opensim_timings(case, tab, t_setup, kin_setup.n_frames, id_series.get("drake_opensim_inputs"), case.files.get("import_s", 0.0), log)

    # ------------------------------------------------------------------ figures
    series.update({"grf": grf_series, "id": id_series, "kin": kin, "kin_setup": kin_setup, "ref_ik": ref_ik, "mass": mass, "bw": bw})
    figures_trial(series, figdir)
    return series


def study_grf(case, tab, res, th, bw, log) -> dict:
    """GRF rows of one trial; returns the plotted series and timings."""
    from gaitopt.baseline.thesis import com_zmp_grf, lagrangian_zmp_grf, segment_coms_3d
    from gaitopt.grf import detect_contacts, smooth_transition_grf
    from gaitopt.pipeline import grf_scores

    name = case.name
    model, kin, meas = res.model, res.kinematics, res.grf_measured
    est, notes, timings = {"qp": res.grf_estimated}, {}, {}
    contacts = detect_contacts(model, kin)
    t = time.perf_counter()
    est["smooth"] = smooth_transition_grf(model, kin, contacts=contacts)
    timings["smooth"] = ("smooth-transition split (wrench + split)", time.perf_counter() - t)
    t = time.perf_counter()
    feet = []
    for P in contacts.p_WC:
        c = P.mean(axis=1).copy()
        c[:, 2] = contacts.floor_height
        feet.append(c)
    est["zmp_same"] = com_zmp_grf(kin.times, model.com_position(kin.q), model.total_mass, np.stack(feet, axis=1), contacts.in_contact,
                                  max_frequency_hz=6.0)
    timings["zmp_same"] = ("thesis CoM+ZMP split on gaitopt CoM (incl. CoM by FK)", time.perf_counter() - t)
    if th is None:
        for key in ("zmp3d", "lag2d"):
            notes[key] = "no thesis landmarks (see IK rows)"
    else:
        try:
            t = time.perf_counter()
            p3, ms = segment_coms_3d(th["jc"], th["seg"], trunk=th["trunk"])
            com = np.einsum("tsk,s->tk", p3, ms) / ms.sum()
            jc = th["jc"]
            feet_t = np.stack([0.5 * (jc[f"heel_{s}"] + jc[f"forefoot_{s}"]) for s in SIDES], axis=1)
            est["zmp3d"] = com_zmp_grf(kin.times, com, ms.sum(), feet_t, th["contact"], method="fourier", R_HW=th["R_HW"], frames=th["window"])
            timings["zmp3d"] = ("thesis 3D CoM+ZMP (own pipeline)", time.perf_counter() - t)
        except Exception as e:
            notes["zmp3d"] = f"{type(e).__name__}: {e}"
        try:
            t = time.perf_counter()
            est["lag2d"] = lagrangian_zmp_grf(th["jc"], th["seg"], th["contact"], method="fourier", R_HW=th["R_HW"], frames=th["window"], trunk=th["trunk"])
            timings["lag2d"] = ("thesis 2D Lagrangian+ZMP", time.perf_counter() - t)
        except Exception as e:
            notes["lag2d"] = f"{type(e).__name__}: {e}"
    # same frames for every method: where each estimate is finite for both feet
    common = np.ones(kin.n_frames, bool)
    for k, L in est.items():
        ok = np.all(np.isfinite(L.f_W[:, :, [0, 2]]), axis=(1, 2))
        common &= ok
    n_common = int(common.sum())
    out = {"est": est, "meas": meas, "times": kin.times, "timings": {k: v for k, v in timings.items()}, "scores": {}}
    for key, label in GRF_METHODS:
        if key not in est:
            tab.not_run("GRF", name, label, notes.get(key, "not available"))
            continue
        sc = grf_scores(C.subset_loads(est[key], common), C.subset_loads(meas, common), body_weight_n=bw)
        out["scores"][key] = sc
        for s in SIDES:
            if s not in sc:
                continue
            vals = {}
            for ax, an in AXES:
                a = sc[s][ax]
                if key == "lag2d" and ax == "y":
                    continue
                vals[f"{an} RMSE"] = (a["rmse_n"], "N")
                vals[f"{an} RMSE %BW"] = (None if a["rmse_bw"] is None else 100 * a["rmse_bw"], "%BW")
                vals[f"{an} r"] = (a["r"], "")
            cop = sc["cop_median_error_m"].get(s)
            vals["CoP median error"] = (None if cop is None else 1e3 * cop, "mm")
            n = sc[s]["z"]["n_frames"]
            note = "ML not estimated (sagittal model)" if key == "lag2d" else ""
            if key in ("zmp3d", "lag2d") and th is not None:
                note = "; ".join(x for x in (note, f"phases from {th['contact_source']}", th["jc_short"]) if x)
            tab.add("GRF", name, label, vals, foot=s, reference="plates", frames=n, note=note)
    log(f"    GRF: {n_common} common frames; methods {', '.join(est)}")
    return out


def study_id(case, tab, res, th, thesis_id, mass, log) -> dict:
    """ID rows; returns the plotted series and timings."""
    name = case.name
    kin = res.kinematics
    out = {"timings": [], "curves": {}}
    ref = None
    if name == SUBJECT01:
        from gaitopt.dynamics import external_wrenches, inverse_dynamics, kinematics_from_storage
        from gaitopt.io import read_storage
        from gaitopt.grf import measured_contact_loads
        from gaitopt.io.opensim import read_grf_mot, read_id_setup

        model = res.model
        ref = read_storage(case.files["ref_id"])
        ref_of = lambda c: ref.column(f"{c}_moment")  # noqa: E731
        setup = read_id_setup(case.files["id_setup"])
        # (a) OpenSim's IK coordinates
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t = time.perf_counter()
            kin_o = kinematics_from_storage(case.files["ref_ik"], model, lowpass_hz=setup.lowpass_cutoff_hz, time_range=setup.time_range)
            wr = external_wrenches(setup.external_loads_file, kin_o.times, model=model, q=kin_o.q)
            jl_o = inverse_dynamics(model, kin_o, wr, loads_source="ExternalLoads")
            t_o = time.perf_counter() - t
        out["timings"].append(("gaitopt ID tool on OpenSim's ID setup (filter + loads + Drake ID)", t_o, kin_o.n_frames, {}))
        out["drake_opensim_inputs"] = (t_o, kin_o.n_frames)
        d, n = moment_diffs(jl_o.times, from_loads(jl_o), ref.times, ref_of, mass)
        tab.add("ID", name, "Drake ID [OpenSim IK]", moment_values(d), reference="OpenSim 4.6 ID", frames=n,
                note="same inputs as OpenSim: ID setup, 6 Hz, ExternalLoads")
        out["curves"]["Drake [OpenSim IK]"] = (jl_o.times, from_loads(jl_o))
        out["curves"]["OpenSim 4.6 ID"] = (ref.times, ref_of)
        # thesis on the model posed by OpenSim's IK (unfiltered coordinates, as the thesis fits its own Fourier series)
        try:
            ik = read_storage(case.files["ref_ik"])
            from gaitopt.kinematics import Kinematics

            q = np.tile(model.default_q, (len(ik.times), 1))
            for j, (c, u) in enumerate(zip(model.coordinate_names, model.coordinate_units)):
                if ik.has(c):
                    q[:, j] = np.radians(ik.column(c)) if (ik.in_degrees and u == "rad") else ik.column(c)
            kin_ik = Kinematics(ik.times, tuple(model.coordinate_names), q, np.zeros_like(q), np.zeros_like(q), "none")
            grf_o = measured_contact_loads(read_grf_mot(case.files["grf_mot"], case.files["grf_xml"]), times=ik.times)
            th_o = thesis_inputs(model, kin_ik, case.trial, grf_o, fit_description="OpenSim 4.6 IK")
            th_res, _ = run_thesis_id(th_o, grf_o)
            for k, lab in (("2D", "thesis 2D (3.1) [OpenSim IK]"), ("3D", "thesis 3D (3.3) [OpenSim IK]")):
                f = thesis_tau(th_res[k])
                d, n = moment_diffs(ik.times, f, ref.times, ref_of, mass)
                tab.add("ID", name, lab, moment_values(d), reference="OpenSim 4.6 ID", frames=n,
                        note=f"vs Drake [OpenSim IK] the same to 1e-6 (Drake = OpenSim above); landmarks: {th_o['jc_source']}")
                out["curves"][lab] = (ik.times, f)
        except Exception as e:
            tab.not_run("ID", name, "thesis 2D/3D [OpenSim IK]", f"{type(e).__name__}: {e}")
    # (b) gaitopt chain
    jl_m, jl_e = res.id_measured, res.id_estimated
    base_ref = "OpenSim 4.6 ID" if ref is not None else None
    if jl_m is not None:
        out["curves"]["Drake [gaitopt IK, plates]"] = (jl_m.times, from_loads(jl_m))
    if jl_e is not None:
        out["curves"]["Drake [gaitopt IK, estimated GRF]"] = (jl_e.times, from_loads(jl_e))
    if ref is not None:
        for jl, lab in ((jl_m, "Drake ID [gaitopt IK, plates]"), (jl_e, "Drake ID [gaitopt IK, gaitopt QP GRF]")):
            if jl is not None:
                d, n = moment_diffs(jl.times, from_loads(jl), ref.times, ref_of, mass)
                tab.add("ID", name, lab, moment_values(d), reference=base_ref, frames=n, note="whole gaitopt chain" if "plates" in lab else "no plates used")
    if jl_e is not None and jl_m is not None:
        d, n = moment_diffs(jl_e.times, from_loads(jl_e), jl_m.times, from_loads(jl_m), mass)
        tab.add("ID", name, "Drake ID [gaitopt IK, gaitopt QP GRF]", moment_values(d), reference="Drake [gaitopt IK, plates]", frames=n,
                note="effect of estimating the GRF instead of measuring it")
    if thesis_id is None:
        why = "no thesis landmarks (see IK rows)" if th is None else "failed (see above)"
        if not any(r.stage == "ID" and r.trial == name and r.method.startswith("thesis 2D/3D on gaitopt") for r in tab.rows):
            tab.not_run("ID", name, "thesis 2D/3D [gaitopt IK]", why)
    else:
        for k, lab in (("2D", "thesis 2D (3.1) [gaitopt IK]"), ("3D", "thesis 3D (3.3) [gaitopt IK]")):
            f = thesis_tau(thesis_id[k])
            if ref is not None:
                d, n = moment_diffs(kin.times, f, ref.times, ref_of, mass)
                tab.add("ID", name, lab, moment_values(d), reference=base_ref, frames=n, note=f"landmarks: {th['jc_source']}")
            if jl_m is not None:
                d, n = moment_diffs(kin.times, f, jl_m.times, from_loads(jl_m), mass)
                tab.add("ID", name, lab, moment_values(d), reference="Drake [gaitopt IK, plates]", frames=n,
                        note="" if ref is not None else f"no OpenSim reference for this trial; landmarks: {th['jc_source']}")
            out["curves"][lab] = (kin.times, f)
    return out


def opensim_timings(case, tab, t_ik, n_ik, drake_id, t_import, log):
    """OpenSim 4.6's IK and ID tools on subject01's setups, timed in a subprocess; ratio rows."""
    with tempfile.TemporaryDirectory() as tmp:
        for kind, setup, lab in (("ik", case.files["ik_setup"], "OpenSim 4.6 IK tool run()"), ("id", case.files["id_setup"], "OpenSim 4.6 ID tool run()")):
            r = C.run_opensim(kind, setup, Path(tmp) / kind, coordinates=case.files["ref_ik"] if kind == "id" else None)
            if "error" in r:
                tab.not_run("timing", case.name, lab, r["error"].strip().splitlines()[-1][:200] if r["error"].strip() else "failed")
                continue
            n = n_ik if kind == "ik" else (drake_id[1] if drake_id else None)
            ours = t_ik if kind == "ik" else (drake_id[0] if drake_id else None)
            vals = {"wall": (r["run_s"], "s")}
            if n:
                vals["frames/s"] = (n / r["run_s"], "")
            if ours:
                vals["speed-up: OpenSim s / gaitopt s"] = (r["run_s"] / ours, "")
                vals["same, gaitopt incl. model import"] = (r["run_s"] / (ours + t_import), "")
            tab.add("timing", case.name, lab, vals, frames=n,
                    note=("vs gaitopt per-frame IK on the same setup" if kind == "ik" else "vs gaitopt ID tool on the same setup")
                    + f"; run() includes its model load; subprocess {r['process_s']:.1f} s")
            log(f"    OpenSim {kind}: run() {r['run_s']:.2f} s")


# ======================================================================================== figures
def figures_trial(S, figdir: Path):
    """Per-trial figures (GRF, angles, moments) with the CSV of the plotted series."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    name = S["name"]
    g = S["grf"]
    if g:
        t = g["times"]
        cols, data = ["time_s"], [t]
        fig, ax = plt.subplots(2, 3, figsize=(14, 7), sharex=True)
        for i, s in enumerate(SIDES):
            for j, (axis, an) in enumerate(AXES):
                c = "xyz".index(axis)
                a = ax[i, j]
                m = g["meas"]
                y = 100 * m.f_W[:, m.sides.index(s), c] / S["bw"]
                a.plot(t, y, "k", lw=2, label="plates")
                cols.append(f"plates {s} {an} %BW")
                data.append(y)
                for k, (key, lab) in enumerate(GRF_METHODS):
                    if key not in g["est"] or (key == "lag2d" and axis == "y"):
                        continue
                    L = g["est"][key]
                    y = 100 * L.f_W[:, L.sides.index(s), c] / S["bw"]
                    a.plot(t, y, lw=1, color=f"C{k}", label=lab)
                    cols.append(f"{key} {s} {an} %BW")
                    data.append(y)
                a.set_title(f"{s} {an}", fontsize=9)
                a.set_ylabel("%BW")
                # axis range from the plates and the QP so that a diverging baseline does not hide the rest
                ref_vals = np.concatenate([100 * m.f_W[:, m.sides.index(s), c] / S["bw"],
                                           100 * g["est"]["qp"].f_W[:, g["est"]["qp"].sides.index(s), c] / S["bw"]])
                ref_vals = ref_vals[np.isfinite(ref_vals)]
                if ref_vals.size:
                    lo, hi = float(ref_vals.min()), float(ref_vals.max())
                    pad = 0.3 * max(hi - lo, 5.0)
                    a.set_ylim(lo - pad, hi + pad)
        ax[0, 0].legend(fontsize=6)
        for a in ax[1]:
            a.set_xlabel("time (s)")
        fig.suptitle(f"{name}: GRF from kinematics vs plates")
        fig.tight_layout()
        C.atomic_png(fig, figdir / f"{name}_grf.png")
        C.atomic_csv(figdir / f"{name}_grf.csv", cols, zip(*data))
    # angles
    kin = S["kin"]
    fig, ax = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    cols, data = [], []

    def put(label, t, y):
        cols.extend([f"{label} time_s", label])
        data.extend([t, y])

    thesis = S.get("angles_thesis")
    for i, j in enumerate(JOINTS):
        for c, s in enumerate(SIDES):
            a = ax[i, c]
            n = f"{j}_{s}"
            if S["ref_ik"] is not None and S["ref_ik"].has(n):
                y = S["ref_ik"].column(n)
                a.plot(S["ref_ik"].times, y, "k", lw=2, label=S["ref_ik"].label)
                put(f"{S['ref_ik'].label} {n} deg", S["ref_ik"].times, y)
            y = np.degrees(kin.coordinate(n))
            a.plot(kin.times, y, "C0", lw=1, label="gaitopt trajectory IK")
            put(f"gaitopt trajectory {n} deg", kin.times, y)
            if S["kin_setup"] is not None:
                y = np.degrees(S["kin_setup"].coordinate(n))
                a.plot(S["kin_setup"].times, y, "C1--", lw=1, label="gaitopt per-frame IK (setup)")
                put(f"gaitopt per-frame {n} deg", S["kin_setup"].times, y)
            if thesis is not None and j != "hip_flexion":
                y = np.degrees(thesis[1][f"{j.split('_')[0]}_{s}"])
                if j == "ankle_angle":
                    y = y - np.nanmean(y) + np.nanmean(np.degrees(kin.coordinate(n)))
                a.plot(thesis[0], y, "C2:", lw=1.5, label="thesis sagittal (ankle: offset removed)")
                put(f"thesis {n} deg", thesis[0], y)
            a.set_ylabel(f"{n} (deg)")
    ax[0, 0].legend(fontsize=6)
    fig.suptitle(f"{name}: joint angles")
    fig.tight_layout()
    C.atomic_png(fig, figdir / f"{name}_angles.png")
    _ragged_csv(figdir / f"{name}_angles.csv", cols, data)
    # moments
    cur = S["id"].get("curves", {}) if S["id"] else {}
    if cur:
        fig, ax = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
        cols, data = [], []
        for i, j in enumerate(JOINTS):
            for c, s in enumerate(SIDES):
                a = ax[i, c]
                n = f"{j}_{s}"
                for k, (lab, (t, f)) in enumerate(cur.items()):
                    y = f(n) / S["mass"]
                    a.plot(t, y, "k" if lab.startswith("OpenSim") else f"C{k}", lw=2 if lab.startswith("OpenSim") else 1, label=lab)
                    put(f"{lab} {n} N·m/kg", t, y)
                a.set_ylabel(f"{n} moment (N·m/kg)")
        ax[0, 0].legend(fontsize=6)
        tmin = min(t[0] for t, _ in cur.values())
        tmax = max(t[-1] for t, _ in cur.values())
        ax[0, 0].set_xlim(tmin, tmax)
        fig.suptitle(f"{name}: joint moments (measured GRF unless stated)")
        fig.tight_layout()
        C.atomic_png(fig, figdir / f"{name}_moments.png")
        _ragged_csv(figdir / f"{name}_moments.csv", cols, data)


def _ragged_csv(path, cols, data):
    n = max((len(d) for d in data), default=0)
    padded = [np.concatenate([np.asarray(d, float), np.full(n - len(d), np.nan)]) for d in data]
    C.atomic_csv(path, cols, zip(*padded))


def figures_summary(tab: Table, figdir: Path):
    """Bar charts of the table's GRF RMSE %BW and ID RMS differences vs OpenSim, with their CSVs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grf = [r for r in tab.rows if r.stage == "GRF" and r.values]
    if grf:
        labels = sorted({f"{r.trial} {r.foot}" for r in grf})
        methods = [lab for _, lab in GRF_METHODS]
        fig, ax = plt.subplots(1, 3, figsize=(15, 4.5))
        rows = []
        for a, (_, an) in zip(ax, AXES):
            w = 0.8 / len(methods)
            for k, m in enumerate(methods):
                ys = []
                for lab in labels:
                    r = next((r for r in grf if f"{r.trial} {r.foot}" == lab and r.method == m), None)
                    v = None if r is None else _num(r.values.get(f"{an} RMSE %BW", (None,))[0])
                    ys.append(np.nan if v is None else v)
                    rows.append([an, lab, m, None if v is None else v])
                a.bar(np.arange(len(labels)) + k * w, ys, w, label=m, color=f"C{k}")
            a.set_xticks(np.arange(len(labels)) + 0.4 - w / 2)
            a.set_xticklabels(labels, rotation=30, fontsize=7)
            a.set_title(f"{an} RMSE (%BW), stance")
            a.set_yscale("log")
        ax[0].legend(fontsize=6)
        fig.tight_layout()
        C.atomic_png(fig, figdir / "summary_grf_rmse.png")
        C.atomic_csv(figdir / "summary_grf_rmse.csv", ["axis", "trial foot", "method", "rmse_pct_bw"], rows)
    idr = [r for r in tab.rows if r.stage == "ID" and r.values]
    if idr:
        keys = [f"{r.trial}: {r.method} vs {r.reference}" for r in idr]
        coords = [f"{j}_{s}" for j in JOINTS for s in SIDES]
        fig, ax = plt.subplots(figsize=(12, 0.35 * len(keys) + 2))
        w = 0.8 / len(coords)
        rows = []
        for k, c in enumerate(coords):
            ys = [_num(r.values.get(c, (None,))[0]) for r in idr]
            ax.barh(np.arange(len(keys)) + k * w, [np.nan if y is None else y for y in ys], w, label=c, color=f"C{k}")
            rows += [[key, c, y] for key, y in zip(keys, ys)]
        ax.set_yticks(np.arange(len(keys)) + 0.4 - w / 2)
        ax.set_yticklabels(keys, fontsize=6)
        ax.set_xlabel("RMS difference (N·m/kg)")
        ax.legend(fontsize=6)
        fig.tight_layout()
        C.atomic_png(fig, figdir / "summary_id_rms.png")
        C.atomic_csv(figdir / "summary_id_rms.csv", ["comparison", "coordinate", "rms_diff_Nm_per_kg"], rows)


# ======================================================================================== main
def run_study(out: Path, *, trials=None, opensim: bool = True, log=print) -> Table:
    """Run the study on the named trials (default: every shared trial) and write its outputs into ``out``.

    Parameters
    ----------
    out : pathlib.Path
    trials : sequence of str, optional
        Trial names (``subject01_walk1`` and C3D file stems); default all.
    opensim : bool
        Time OpenSim's tools in a subprocess when installed (default True).
    log : callable

    Returns
    -------
    table : Table
    text : str
        The markdown written to ``out/table.md``.
    """
    from gaitopt.datasets import shared_data_dir

    if shared_data_dir() is None:
        raise SystemExit("shared data not found (set GAITOPT_SHARED_DATA)")
    t_all = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    figdir = out / "figures"
    figdir.mkdir(exist_ok=True)
    names = available_trials()
    if trials:
        unknown = [t for t in trials if t not in names]
        if unknown:
            raise SystemExit(f"unknown trial(s) {', '.join(unknown)}; available: {', '.join(names)}")
        names = [n for n in names if n in trials]
    tab = Table()
    for name in names:
        log(f"== {name}")
        try:
            case = load_case(name)
        except Exception as e:
            traceback.print_exc()
            case = Case(name, skip=f"could not read: {type(e).__name__}: {e}")
        if case.skip:
            for st in ("IK", "GRF", "ID"):
                tab.not_run(st, name, "all methods", case.skip)
            log(f"   skipped: {case.skip}")
            continue
        try:
            study_trial(case, tab, figdir, opensim=opensim, log=log)
        except Exception as e:
            from gaitopt.errors import GaitoptError

            if not isinstance(e, GaitoptError):
                traceback.print_exc()
            for st in ("IK", "GRF", "ID"):
                tab.not_run(st, name, "all methods", f"gaitopt pipeline failed: {type(e).__name__}: {e}")
    figures_summary(tab, figdir)
    wall = time.perf_counter() - t_all
    tab.add("timing", "all", "whole study (this command)", {"wall": (wall, "s")})
    md = ["# Optimisation (gaitopt) vs closed form (thesis) vs OpenSim", "",
          f"Regenerate: `python studies/optimisation_vs_closed_form.py --out {out}`"
          + (f" --trials {' '.join(trials)}" if trials else "") + ". Method: see the script's docstring.", "",
          "Angles in deg; moments in N·m/kg; GRF axes in the world frame (x anteroposterior, y mediolateral, z vertical); "
          "[brackets] name the kinematics a method was fed.", "", tab.markdown()]
    text = "\n".join(md) + "\n"
    C.atomic_text(out / "table.md", text)
    C.atomic_csv(out / "table.csv", ["stage", "trial", "method", "foot", "reference", "quantity", "value", "unit", "frames", "note"], tab.csv_rows())
    return tab, text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--trials", nargs="+", default=None, help="subset of trials (subject01_walk1 and C3D file stems)")
    ap.add_argument("--no-opensim", action="store_true", help="do not time OpenSim's tools")
    args = ap.parse_args(argv)
    _, text = run_study(args.out, trials=args.trials, opensim=not args.no_opensim, log=lambda m: print(m, flush=True))
    print()
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
