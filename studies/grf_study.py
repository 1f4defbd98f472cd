"""Ground reaction forces from kinematics alone, scored against force plates (and exact synthetic truth).

Method
------
Trials (every shared trial with plates that gaitopt can reconstruct in this checkout):

- **synthetic**: :func:`gaitopt.synthetic.make_walking_trial` (shipped humanoid, exact kinematics and the
  true per-foot loads of the model's own dynamics).  The kinematics are the truth, so the score isolates
  the split: in double stance the split is not identifiable from kinematics and every method must guess.
- **synthetic-ik**: the same trial's markers with 2 mm Gaussian noise, through gaitopt's trajectory IK
  (6 Hz equivalent cut-off): the whole kinematics-to-GRF chain against exact truth.
- **subject01** (OpenSim ``Gait2392_Simbody`` example, an instrumented split-belt treadmill at 60 Hz):
  the imported ``subject01_simbody.osim`` and **OpenSim's own reference IK**
  (``reference_opensim46/subject01_walk1_ik.mot``), because this study scores the GRF stage, not IK.
  Plates from ``subject01_walk1_grf.mot`` (600 Hz).
- **C3D walking trials** (``c3d/walking``) with the shipped humanoid calibrated as ``gaitopt run`` does
  (:func:`gaitopt.kinematics.calibrate_for_trial`: on the session's static trial when the shared data has
  one, else on the trial itself) and trajectory IK (:func:`gaitopt.kinematics.solve_trajectory`) at the
  cut-off ``gaitopt run`` chooses by default (8 x the stride frequency found in the markers,
  :func:`gaitopt.pipeline.choose_cutoff`).

For each trial the kinematics (coordinates low-pass filtered at 6 Hz and differentiated as OpenSim's ID
tool does, or trajectory-IK derivatives) give

1. the total ground wrench, rate of change of whole-body spatial momentum minus gravity
   (:func:`gaitopt.grf.required_wrench`; the floating-base inverse-dynamics route is checked to agree),
   with a trunk the IK held locked (no trunk markers) at its mean world orientation
   (:func:`gaitopt.grf.upright_trunk`, as :func:`gaitopt.grf.estimate_grf` does by default);
2. contacts from sole-point heights and speeds (:func:`gaitopt.grf.detect_contacts`; the plates give only
   the floor height, never contact);
3. per-foot estimates *on the same frames, from the same wrench and contacts*:
   **QP** (:func:`gaitopt.grf.split_wrench`, OSQP, whole trial), **smooth transition** (Ren et al. 2008
   style, :func:`gaitopt.grf.smooth_transition_split`), **ZMP** (the thesis' 3D CoM + ZMP split,
   :func:`gaitopt.baseline.thesis.zmp.com_zmp_grf`, fed the same CoM and contacts), and the **plates**
   (assigned to the nearest foot, :func:`gaitopt.grf.assign_plates_to_feet`).  A fifth row,
   **measured-split**, runs the same QP on the plates' *summed* wrench (as for both feet on one plate or a
   single-belt treadmill): it scores the split alone, with a measured total.

Scores per foot over the plates' stance frames (vertical > 20 N): RMSE (N and %BW) and Pearson r of the
vertical, anteroposterior (AP, along the walking direction relative to the floor) and mediolateral (ML)
force; median CoP distance (mm, frames where both CoPs exist); detected foot strike / foot off minus the
plates' onsets/offsets (native rate) and the C3D events, in ms.  The reference is the raw plate signal
resampled to the kinematics' times (a table lists the feet that stand partly beside the plates,
:func:`gaitopt.grf.beside_plates`, where the plate measures part of the foot's load: walking2's left foot, its heel up to
108 mm behind plate 2 in 101 of 128 stance frames; nothing is excluded); a second table uses plates low-passed at the kinematics' cut-off (6 Hz,
or the trajectory IK's; same bandwidth, as OpenSim practice recommends when forces and kinematics are used together).

The QP for a 150-frame window is timed (best of 5) and printed as a ratio to the 0.1 s target.  When
OpenSim 4.6 is installed in ``/work/venv-osim`` (or ``$GAITOPT_OPENSIM_PYTHON``), OpenSim's own ID tool is
run on subject01 with gaitopt's ``grf_estimated.xml`` to show it reads the estimate.

Usage::

    python studies/grf_study.py --out results/grf_study
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
import traceback
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from gaitopt.io.files import atomic_output, atomic_write_text, jsonable

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import OPENSIM_PYTHON  # noqa: E402  ($GAITOPT_OPENSIM_PYTHON or /work/venv-osim/bin/python)

TARGETS = {  # component: (min r, max RMSE %BW)
    "vertical": (0.98, 6.0),
    "ap": (0.93, 3.0),
    "ml": (0.80, 2.0),
}
COP_TARGET_MM = 25.0
COMPONENTS = ("vertical", "ap", "ml")
def _mean_event_ms(trial: dict, source: str, kind: str) -> float | None:
    v = [x["error_ms"] for x in trial.get("events", {}).get(source, []) if x["kind"] == kind and x["error_ms"] is not None]
    return float(np.mean(v)) if v else None


def _span(values, fmt="{:.1f}") -> str:
    v = sorted(float(x) for x in values if x is not None and np.isfinite(x))
    if not v:
        return "-"
    return fmt.format(v[0]) if fmt.format(v[0]) == fmt.format(v[-1]) else f"{fmt.format(v[0])}-{fmt.format(v[-1])}"


def notes(report: dict) -> str:
    """The closing explanation of the study.  Every number in it is taken from this run's ``report``; a
    sentence about a trial that was not run (or not scored) is left out."""
    T = report["trials"]
    out = ["Why, and what would close the gaps:", ""]
    syn = T.get("synthetic")
    if syn:
        s = ("- *Synthetic*: the kinematics are exact, so the QP matches exactly (``matching=\"exact\"``) and leaves "
             f"{syn['unmatched_force_rms_percent_bw']:.2f} %BW RMS of the total force unmatched; every per-foot error is the "
             "split itself and contact timing.")
        fm = syn.get("truth_free_moment_peak_single_stance_nm")
        if fm is not None:
            s += (f"  The unmatched wrench is not zero, and it is the truth's: the synthetic's true loads put free moments of up "
                  f"to {fm:.0f} N·m on a single stance foot (its arms do not swing, so nothing cancels the legs' yaw momentum), "
                  "more than the sole's friction can resist about the CoP (an LP over the sole points confirms it frame by "
                  "frame, ``tests/test_grf.py``), and keep the CoP behind the forefoot points for a few frames after the heel "
                  "has lifted.  No sole force distribution produces those, so they, and only they, are left unmatched (yaw "
                  "moment and CoP columns of the matching-mode table) instead of being traded for force error as the "
                  "least-squares fit does (same table).")
        s += ("  In double stance the split is not identifiable from kinematics; the synthetic's truth moves the load with "
              "a cosine ramp and puts the CoPs at the trailing toe and leading heel, which is close to what the "
              "smooth-transition baseline assumes (so it can beat the QP there, ML and CoP in particular).")
        off = _mean_event_ms(syn, "truth events", "foot_off")
        if off is not None:
            s += ("  The synthetic ends a foot's load at its toe-off event while the toes are still on the floor and "
                  f"motionless, which kinematics cannot see (detected foot off {off:+.0f} ms on average).")
        out.append(s)
    s01 = T.get("subject01")
    if s01 and "qp" in s01["scores"]:
        qp = s01["scores"]["qp"]
        ap_feet = np.mean([qp[sd]["ap"]["rmse_pct_bw"] for sd in qp if "ap" in qp[sd]])
        ap_tot = s01["total_force_vs_plates_sum"]["ap"]["rmse_pct_bw"]
        s = (f"- *subject01*: per foot the AP error is {ap_feet:.2f} %BW RMSE (mean of the feet), against {ap_tot:.2f} %BW in "
             "the total AP force from the kinematics alone (total-force table: the bound no split can beat), i.e. in the "
             "60 Hz marker data and the 6 Hz filtering of the propulsive peak.")
        lp = (s01.get("scores_vs_lowpassed_plates") or {}).get("qp")
        if lp:
            ap_lp = np.mean([lp[sd]["ap"]["rmse_pct_bw"] for sd in lp if "ap" in lp[sd]])
            s += (f"  Against plates low-passed at the same 6 Hz it is {ap_lp:.2f} %BW (target {TARGETS['ap'][1]:g}: "
                  f"{'met' if ap_lp <= TARGETS['ap'][1] else 'not met'}).")
        bias = [abs(qp[sd][k]) / 10 for sd in qp for k in ("cop_bias_ap_mm", "cop_bias_ml_mm") if k in qp[sd]]
        s += (f"  The CoP errors carry a per-foot *bias* (column \"bias AP, ML\") of {_span(bias)} cm: the model's sole "
              "points are derived from foot markers and bone origins, not measured.  Calibrating the sole points on a "
              "static trial standing on a plate (CoP of each foot known) or on the first loaded frames would remove it.")
        out.append(s)
    c3d = {k: v for k, v in T.items() if "total_force_diagnosis" in v and k != "subject01"}
    if c3d:
        s = ("- *C3D trials* (shipped humanoid, gaitopt IK): the per-foot errors follow the total-force errors of the "
             "kinematics and of the model (table \"Where the total-force error comes from\").  With a lower-body marker set "
             "the IK locks the lumbar joint, and the trunk, about half the body mass, turns rigidly with every pelvic "
             "obliquity/rotation oscillation.  Walking stabilises the thorax in space, so the GRF stage holds an unobserved "
             "(locked) trunk at its mean world orientation (``estimate_grf(trunk=\"auto\")``)")
        held = [(k, v["total_force_diagnosis"]["trunk"]) for k, v in c3d.items() if v.get("trunk_held_upright")]
        if held:
            s += ": total force AP / ML %BW RMSE, trunk as given -> held: " + "; ".join(
                f"{k} {d['as given']['ap']:.1f} -> {d['default (upright if locked)']['ap']:.1f} / "
                f"{d['as given']['ml']:.1f} -> {d['default (upright if locked)']['ml']:.1f}" for k, d in held) + "."
        else:
            s += "."
        s += ("  What remains is partly fast (column \"> 1.5 Hz\": heel-strike transients and marker noise the 6 Hz "
              "kinematics cannot carry) and partly slow (\"< 1.5 Hz\"), mostly a mass bias and the CoM placement:")
        parts = []
        for k, v in c3d.items():
            dg = v["total_force_diagnosis"]
            m = dg.get("impulse_mass_kg") or []
            bias = (dg.get("bias") or {}).get("vertical")
            txt = f" {k}: plates' impulse implies {_span(m)} kg against the model's {v['model_mass_kg']:.1f} kg"
            if bias is not None:
                txt += f" ({bias:+.1f} %BW vertical bias)"
            if "com_offset_mm" in dg:
                txt += f", plates put the CoM {dg['com_offset_mm'][0]:+.0f} mm along the walking direction from the model's"
            parts.append(txt)
        s += ";".join(parts) + "."
        s += ("  Where the model's mass differs from the subject's (no mass in the file: ``gaitopt run --mass``), every "
              "vertical force is off by that ratio; a CoP bias along the walking direction in single stance, where the "
              "wrench alone fixes the CoP, is a CoM placement error of the model (segment masses, trunk lean, head and "
              "arms lumped into the trunk), not of the split; no rule for it is applied.  Trials with many missing markers "
              "(walking2; Vicon_analysis has no heel markers) have IK gaps that the trajectory IK interpolates; there the "
              "unmatched wrench (JSON) is large and says so.  What would close the gap: subject mass in the trial (or a "
              "one-frame plate weighing), calibrated segment masses, and contact points calibrated on a static trial on a plate.")
        out.append(s)
    out.append("- On a treadmill the floor moves: contact speeds are measured relative to the belt velocity, estimated "
               "from the feet (``ground_velocity`` in the JSON).")
    return "\n".join(out)


METHODS = ("qp", "smooth-transition", "zmp")
SENSITIVITY_TAUS = (0.001, 0.003, 0.01, 0.0265)


# ----------------------------------------------------------------------------------------- scoring
def heading(model, kin, contacts) -> np.ndarray:
    """Unit horizontal walking direction relative to the floor (world), from the CoM velocity."""
    com = model.com_position(kin.q)
    v = np.gradient(com, kin.times, axis=0)[:, :2].mean(axis=0) - contacts.info["ground_velocity"][:2]
    n = np.linalg.norm(v)
    return np.array([1.0, 0.0]) if n < 1e-6 else v / n


def components(f_W: np.ndarray, e_ap: np.ndarray) -> dict:
    """Vertical, AP, ML components (T,) of forces (T, 3)."""
    e_ml = np.array([-e_ap[1], e_ap[0]])
    return {"vertical": f_W[:, 2], "ap": f_W[:, :2] @ e_ap, "ml": f_W[:, :2] @ e_ml}


def score(est, ref, *, bw: float, e_ap: np.ndarray) -> dict:
    """Per-foot scores of ``est`` against ``ref`` (ContactLoads on the same times) on the ref's stance frames."""
    out = {}
    for k, side in enumerate(ref.sides):
        ke = est.sides.index(side)
        on = ref.in_contact[:, k]
        row = {"n_frames": int(on.sum())}
        if on.sum() < 3:
            out[side] = row
            continue
        ce, cr = components(est.f_W[on, ke], e_ap), components(ref.f_W[on, k], e_ap)
        for c in COMPONENTS:
            e = ce[c] - cr[c]
            rmse = float(np.sqrt(np.mean(e**2)))
            r = float(np.corrcoef(ce[c], cr[c])[0, 1]) if np.std(ce[c]) > 0 and np.std(cr[c]) > 0 else float("nan")
            row[c] = {"rmse_n": rmse, "rmse_pct_bw": 100 * rmse / bw, "r": r}
        dv = est.p_WCp[on, ke, :2] - ref.p_WCp[on, k, :2]
        d = np.linalg.norm(dv, axis=1)
        ok = np.isfinite(d)
        row["cop_median_mm"] = float(np.median(d[ok]) * 1000) if ok.any() else float("nan")
        e_ml = np.array([-e_ap[1], e_ap[0]])
        row["cop_bias_ap_mm"] = float(np.median(dv[ok] @ e_ap) * 1000) if ok.any() else float("nan")
        row["cop_bias_ml_mm"] = float(np.median(dv[ok] @ e_ml) * 1000) if ok.any() else float("nan")
        row["cop_coverage"] = float(ok.mean())
        out[side] = row
    return out


def plate_events(meas, plates, times) -> list:
    """Reference strikes/offs (side, kind, t) from the plates' native-rate loaded intervals assigned to feet."""
    ev = []
    t_lo, t_hi = times[0], times[-1]
    for a in meas.info.get("assignment", []):
        plate = next(p for p in plates if p.index == a["plate"])
        best, ov = None, 0.0
        for t0, t1 in plate.contact_intervals():
            o = min(t1, a["t1"]) - max(t0, a["t0"])
            if o > ov:
                best, ov = (t0, t1), o
        if best is None:
            continue
        t0, t1 = best
        dt = np.median(np.diff(times))
        if t0 > t_lo + dt and t0 > plate.times[0] + 1e-9:
            ev.append((a["side"], "foot_strike", float(t0)))
        if t1 < t_hi - dt and t1 < plate.times[-1] - 1e-9:
            ev.append((a["side"], "foot_off", float(t1)))
    return ev


def event_errors(detected, reference, *, window_s: float = 0.15) -> list:
    """Detected minus reference event times, ms, matching each reference event to the nearest detected one."""
    out = []
    for side, kind, t in reference:
        cands = [e.time_s for e in detected if e.side.lower() == side.lower() and e.kind == kind]
        if not cands:
            out.append({"side": side, "kind": kind, "t_ref": t, "error_ms": None})
            continue
        tc = min(cands, key=lambda x: abs(x - t))
        out.append({"side": side, "kind": kind, "t_ref": t, "error_ms": 1000 * (tc - t) if abs(tc - t) <= window_s else None})
    return out


def lowpass_plates(plates, cutoff_hz: float):
    """Plates with force and free moment low-passed (zero-lag 2nd-order Butterworth, twice) at the cut-off."""
    from scipy.signal import butter, filtfilt

    out = []
    for p in plates:
        b, a = butter(2, cutoff_hz / (0.5 * p.rate_hz))
        f = filtfilt(b, a, np.nan_to_num(p.f_W), axis=0)
        out.append(replace(p, f_W=f))
    return out


# ----------------------------------------------------------------------------------------- trials
def split_wrench_like(kin, w, com, contacts, bw):
    """The QP with the study's settings on another target wrench."""
    from gaitopt.grf import smoothness_time_for, split_wrench

    return split_wrench(kin.times, w, com, contacts, body_weight_n=bw, smoothness_time=smoothness_time_for(kin), source="measured-split")


def zmp_baseline(model, kin, contacts):
    from gaitopt.baseline.thesis.zmp import com_zmp_grf

    feet = []
    for P in contacts.p_WC:
        c = P.mean(axis=1).copy()
        c[:, 2] = contacts.floor_height
        feet.append(c)
    return com_zmp_grf(kin.times, model.com_position(kin.q), model.total_mass, np.stack(feet, axis=1), contacts.in_contact,
                       max_frequency_hz=6.0)


def run_estimates(model, kin, plates, *, floor_from_plates=True, trunk="auto"):
    """Contacts, the required wrench about the CoM and the per-foot estimates, as ``estimate_grf(trunk=...)``.

    With ``trunk="auto"`` a trunk the IK held locked (no trunk markers) is held at its mean world
    orientation for the wrench (:func:`gaitopt.grf.upright_trunk`); every method gets the same wrench.
    """
    from gaitopt.grf import detect_contacts, matching_for, required_wrench, smooth_transition_split, smoothness_time_for, split_wrench, upright_trunk

    contacts = detect_contacts(model, kin, plates=plates if floor_from_plates else ())
    if trunk == "auto":
        kin = upright_trunk(model, kin)
    com = model.com_position(kin.q)
    w = required_wrench(model, kin, about=com)
    w_id = required_wrench(model, kin, method="inverse-dynamics", about=com)
    bw = model.total_mass * float(np.linalg.norm(model.gravity_W))
    qp = split_wrench(kin.times, w, com, contacts, body_weight_n=bw, smoothness_time=smoothness_time_for(kin), matching=matching_for(kin))
    st = smooth_transition_split(kin.times, w, com, contacts)
    est = {"qp": qp, "smooth-transition": st}
    try:
        est["zmp"] = zmp_baseline(model, kin, contacts)
    except Exception as e:  # the baseline is another engineer's module: report, do not hide
        warnings.warn(f"ZMP baseline failed: {e}")
    wrench_check = float(np.abs(w - w_id).max() / np.abs(w).max())
    return contacts, w, com, est, wrench_check


def trial_synthetic():
    from gaitopt.model import load_model
    from gaitopt.synthetic import make_walking_trial

    syn = make_walking_trial()
    model = load_model(syn.model_name, height_m=syn.height_m, mass_kg=syn.mass_kg)
    kin = syn.kinematics
    return {"name": "synthetic", "model": model, "kin": kin, "plates": syn.trial.forceplates, "events": syn.trial.events,
            "truth": syn.loads, "note": "shipped humanoid, exact kinematics; truth = the model's own dynamics with a prescribed split"}


def trial_synthetic_ik(noise_m: float = 0.002):
    from gaitopt.kinematics import solve_trajectory
    from gaitopt.model import load_model
    from gaitopt.synthetic import make_walking_trial

    syn = make_walking_trial(noise_m=noise_m, seed=1)
    model = load_model(syn.model_name, height_m=syn.height_m, mass_kg=syn.mass_kg)
    kin = solve_trajectory(model, syn.trial)
    return {"name": "synthetic-ik", "model": model, "kin": kin, "plates": syn.trial.forceplates, "events": syn.trial.events,
            "truth": syn.loads, "note": f"synthetic markers with {noise_m * 1000:.0f} mm Gaussian noise -> gaitopt trajectory IK (6 Hz) -> GRF"}


def trial_subject01():
    from gaitopt.datasets import shared_file
    from gaitopt.io import plates_from_storage
    from gaitopt.kinematics import kinematics_from_storage
    from gaitopt.model import load_model

    base = "opensim/gait2392_subject01/"
    osim, ik, grf = (shared_file(base + f) for f in ("subject01_simbody.osim", "reference_opensim46/subject01_walk1_ik.mot", "subject01_walk1_grf.mot"))
    if None in (osim, ik, grf):
        raise FileNotFoundError("subject01 files not in the shared data")
    model = load_model(str(osim))
    kin = kinematics_from_storage(ik, model, lowpass_hz=6.0)
    plates = plates_from_storage(grf)
    return {"name": "subject01", "model": model, "kin": kin, "plates": plates, "events": (),
            "note": "imported OpenSim model + OpenSim 4.6 reference IK (not gaitopt IK); split-belt treadmill, 60 Hz"}


STATIC_TRIALS = {"PiG_Motion3_FF.c3d": "PiG_Calibration-FlatFoot-One.c3d"}
"""Static calibration trial of the same session, when the shared data has one."""


def trial_c3d(fname):
    from gaitopt.datasets import shared_file
    from gaitopt.io.c3d import read_c3d  # raises ImportError when this checkout has no C3D reader
    from gaitopt.kinematics import calibrate_for_trial, solve_trajectory

    path = shared_file(f"c3d/walking/{fname}")
    if path is None:
        raise FileNotFoundError(fname)
    trial = read_c3d(path)
    if not trial.forceplates:
        raise ValueError("no force plates")
    static = None
    if fname in STATIC_TRIALS and shared_file(f"c3d/walking/{STATIC_TRIALS[fname]}") is not None:
        static = read_c3d(shared_file(f"c3d/walking/{STATIC_TRIALS[fname]}"))
    # As `gaitopt run` does: the shipped humanoid calibrated on the static trial, else on the trial itself,
    # trajectory IK at the cut-off chosen from the markers (the default, 8 x the stride frequency).
    from gaitopt.pipeline import choose_cutoff

    cal = calibrate_for_trial("humanoid", trial, static=static)
    model = cal.model
    fc, _ = choose_cutoff(trial, "auto")
    kin = solve_trajectory(model, trial, cutoff_hz=fc)
    src = f"calibrated on {'the static trial' if static is not None else 'the trial itself'}" if cal.calibrated else "not calibrated"
    return {"name": Path(fname).stem, "model": model, "kin": kin, "plates": trial.forceplates, "events": trial.events,
            "note": f"shipped humanoid ({src}), gaitopt trajectory IK at {fc:g} Hz (stride harmonics), {trial.rate_hz:.0f} Hz"}


def total_wrench_diagnosis(model, kin, w, ref, loaded, bw, e_ap, *, com=None, split_hz: float = 1.5) -> dict:
    """Where the total-force error of the kinematics comes from, on the frames the plates carry the body.

    - ``trunk``: total-force RMSE (%BW) with the trunk as the IK gave it vs held upright (the default
      when the IK locked it);
    - ``low`` / ``high``: the error (default wrench) split by a zero-lag low-pass at ``split_hz`` over the
      span of loaded frames (slow: mass, CoM placement; fast: marker noise, filtering, impacts);
    - ``com_offset_mm`` (AP, ML): the horizontal shift ``δ`` of the model's CoM (``com``, the one ``w`` is
      about) that best removes the mean error of the moment about it (least squares of
      ``δ × F_plates = M_plates − M_kin``): where the plates put the CoM relative to the model;
    - ``impulse_mass_kg``: per run of loaded frames, ``∫F_z dt / (g T + Δv_z)`` with the plates' force and
      the CoM velocity change of the kinematics: the mass the plates imply, independent of the phase
      (the plain mean of ``F_z`` is not: the CoM moves vertically).
    """
    from scipy.signal import butter, filtfilt

    from gaitopt.grf import required_wrench
    from gaitopt.signal import true_runs

    g = float(np.linalg.norm(model.gravity_W))
    t = kin.times
    dt = float(np.median(np.diff(t)))
    Fp = ref.f_W.sum(axis=1)
    out = {"trunk": {}}
    com0 = model.com_position(kin.q)
    w0 = required_wrench(model, kin, about=com0)
    for lab, ww in (("as given", w0), ("default (upright if locked)", w)):
        ck, cp = components(ww[:, 3:], e_ap), components(Fp, e_ap)
        out["trunk"][lab] = {c: float(100 * np.sqrt(np.mean((ck[c] - cp[c])[loaded] ** 2)) / bw) for c in COMPONENTS}
    idx = np.flatnonzero(loaded)
    if len(idx) > 12:
        sl = slice(idx[0], idx[-1] + 1)
        ck, cp = components(w[sl, 3:], e_ap), components(Fp[sl], e_ap)
        b, a = butter(2, split_hz / (0.5 / dt))
        L = loaded[sl]
        out["low"], out["high"], out["bias"] = {}, {}, {}
        ts = t[sl]
        for c in COMPONENTS:
            e = ck[c] - cp[c]
            # frames inside the span where a foot is off the plates: no reference; interpolate, do not filter them in
            e = np.interp(ts, ts[L], e[L])
            e_lo = filtfilt(b, a, e)
            out["low"][c] = float(100 * np.sqrt(np.mean(e_lo[L] ** 2)) / bw)
            out["high"][c] = float(100 * np.sqrt(np.mean((e - e_lo)[L] ** 2)) / bw)
            out["bias"][c] = float(100 * np.mean(e[L]) / bw)
    if com is not None and loaded.sum() > 3:
        from gaitopt.grf import plate_wrench

        wp = plate_wrench(ref.f_W, ref.p_WCp, ref.free_moment, com)
        eM, Fz = (w[:, :3] - wp[:, :3])[loaded], wp[loaded, 5]
        d = np.array([np.sum(eM[:, 1] * Fz), -np.sum(eM[:, 0] * Fz)]) / np.sum(Fz**2)  # δ_x = e_y/F_z, δ_y = −e_x/F_z
        e_ml = np.array([-e_ap[1], e_ap[0]])
        out["com_offset_mm"] = [float(1000 * d @ e_ap), float(1000 * d @ e_ml)]
    bb, aa = butter(2, min(6.0, 0.4 / dt) / (0.5 / dt))
    v = np.gradient(filtfilt(bb, aa, com0, axis=0), dt, axis=0)
    masses = []
    for i0, stop in true_runs(loaded):
        i1 = stop - 1
        if i1 - i0 < 10:
            continue
        T = t[i1] - t[i0]
        masses.append(float(np.trapezoid(Fp[i0:i1 + 1, 2], t[i0:i1 + 1]) / (g * T + v[i1, 2] - v[i0, 2])))
    out["impulse_mass_kg"] = masses
    return out


# ----------------------------------------------------------------------------------------- report
def plot_trial(path, name, kin, est, ref, e_ap, bw):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = kin.times
    fig, axes = plt.subplots(2, 4, figsize=(16, 7), sharex=True)
    styles = {"plates": ("k", "-", 2.0), "qp": ("tab:blue", "-", 1.4), "smooth-transition": ("tab:orange", "--", 1.1), "zmp": ("tab:green", ":", 1.1),
              "measured-split": ("tab:purple", "-.", 0.9)}
    for k, side in enumerate(ref.sides):
        series = {"plates": ref, **est}
        for name_m, L in series.items():
            ke = L.sides.index(side)
            c = components(L.f_W[:, ke], e_ap)
            col, ls, lw = styles[name_m]
            for j, comp in enumerate(COMPONENTS):
                axes[k, j].plot(t, 100 * c[comp] / bw, color=col, ls=ls, lw=lw, label=name_m)
            cop = L.p_WCp[:, ke, :2] @ e_ap
            axes[k, 3].plot(t, cop, color=col, ls=ls, lw=lw, label=name_m)
        for j, lab in enumerate(("vertical (%BW)", "anteroposterior (%BW)", "mediolateral (%BW)", "CoP along walking (m)")):
            axes[k, j].set_title(f"{side}: {lab}", fontsize=9)
    axes[0, 0].legend(fontsize=8)
    for a in axes[1]:
        a.set_xlabel("time (s)")
    fig.suptitle(f"{name}: estimated vs measured ground reaction (same frames)")
    fig.tight_layout()
    with atomic_output(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=80)
    plt.close(fig)


def verdicts(scores_qp: dict, scores_base: dict) -> list:
    """Target checks of the QP per foot: list of (what, value, target, met, margin)."""
    out = []
    for side, row in scores_qp.items():
        if "vertical" not in row:
            continue
        for c, (rmin, emax) in TARGETS.items():
            r, e = row[c]["r"], row[c]["rmse_pct_bw"]
            out.append((f"{side} {c} r", r, f">= {rmin}", r >= rmin, r - rmin))
            out.append((f"{side} {c} RMSE %BW", e, f"<= {emax}", e <= emax, emax - e))
            for b, sb in scores_base.items():
                if side in sb and c in sb[side]:
                    better = (e < sb[side][c]["rmse_pct_bw"]) and (r > sb[side][c]["r"])
                    out.append((f"{side} {c} better than {b}", f"{e:.2f}/{r:.3f} vs {sb[side][c]['rmse_pct_bw']:.2f}/{sb[side][c]['r']:.3f}", "RMSE lower and r higher", better, None))
        cop = row["cop_median_mm"]
        out.append((f"{side} CoP median mm", cop, f"<= {COP_TARGET_MM}", cop <= COP_TARGET_MM, COP_TARGET_MM - cop))
        for b, sb in scores_base.items():
            if side in sb and "cop_median_mm" in sb[side]:
                out.append((f"{side} CoP better than {b}", f"{cop:.1f} vs {sb[side]['cop_median_mm']:.1f}", "lower", cop < sb[side]["cop_median_mm"], None))
    return out


def fmt_table(rows: list, header: list) -> str:
    w = [max(len(str(h)), *(len(str(r[i])) for r in rows)) for i, h in enumerate(header)] if rows else [len(h) for h in header]
    line = "| " + " | ".join(str(h).ljust(w[i]) for i, h in enumerate(header)) + " |"
    sep = "|" + "|".join("-" * (x + 2) for x in w) + "|"
    body = ["| " + " | ".join(str(r[i]).ljust(w[i]) for i in range(len(header))) + " |" for r in rows]
    return "\n".join([line, sep] + body)


def score_rows(trial, ref_name, scores) -> list:
    rows = []
    for method, sc in scores.items():
        for side, row in sc.items():
            if "vertical" not in row:
                continue
            rows.append([trial, ref_name, method, side, row["n_frames"],
                         *[f"{row[c]['rmse_n']:.1f} / {row[c]['rmse_pct_bw']:.2f} / {row[c]['r']:.3f}" for c in COMPONENTS],
                         f"{row['cop_median_mm']:.1f} ({row['cop_bias_ap_mm']:+.0f}, {row['cop_bias_ml_mm']:+.0f})"])
    return rows


def qp_timing(model, kin, contacts, w, com, *, n_frames=150, repeats=5):
    from gaitopt.grf import split_wrench
    from gaitopt.grf.contact import ContactState

    n = min(n_frames, len(kin.times))
    sl = slice(0, n)
    cs = ContactState(times=contacts.times[sl], sides=contacts.sides, bodies=contacts.bodies, p_WC=tuple(p[sl] for p in contacts.p_WC),
                      point_active=tuple(a[sl] for a in contacts.point_active), in_contact=contacts.in_contact[sl],
                      floor_height=contacts.floor_height, floor_source=contacts.floor_source, rest_offset=contacts.rest_offset,
                      height_on=contacts.height_on, height_off=contacts.height_off, speed_on=contacts.speed_on, speed_off=contacts.speed_off)
    bw = model.total_mass * float(np.linalg.norm(model.gravity_W))
    from gaitopt.grf import matching_for, smoothness_time_for

    res = {}
    tau = smoothness_time_for(kin)
    modes = [("as estimated", matching_for(kin))] + [(f"matching={m}", m) for m in ("exact", "least-squares") if m != matching_for(kin)]
    for label, mode in modes:
        best_total, best_solve = np.inf, np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            L = split_wrench(kin.times[sl], w[sl], com[sl], cs, body_weight_n=bw, smoothness_time=tau, matching=mode)
            best_total = min(best_total, time.perf_counter() - t0)
            best_solve = min(best_solve, L.info["solve_s"])
        res[label] = {"matching": mode, "smoothness_time_s": tau, "total_s": best_total, "solve_s": best_solve, "iterations": L.info["iterations"],
                      "n_variables": L.info["n_variables"], "ratio_to_0.1s": best_total / 0.1}
    return {"n_frames": n, "configs": res}


def opensim_reads_estimate(out: Path, loads, trial_files) -> dict | None:
    """Run OpenSim's ID tool on subject01 with gaitopt's estimate and with the plates; pelvis residual RMS."""
    py = OPENSIM_PYTHON
    if not Path(py).exists():
        return None
    from gaitopt.grf import write_grf
    from gaitopt.io.opensim import read_storage

    mot, xml = write_grf(loads, out / "subject01")
    osim, ik, grf_xml = trial_files
    res = {}
    for tag, ext in (("estimated", xml), ("plates", grf_xml)):
        setup = out / "subject01" / f"setup_id_{tag}.xml"
        setup.write_text(f"""<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000"><InverseDynamicsTool name="{tag}">
<results_directory>{out / 'subject01'}</results_directory><model_file>{osim}</model_file>
<time_range> 0.5 2.4</time_range><forces_to_exclude> Muscles</forces_to_exclude>
<external_loads_file>{ext}</external_loads_file><coordinates_file>{ik}</coordinates_file>
<lowpass_cutoff_frequency_for_coordinates>6</lowpass_cutoff_frequency_for_coordinates>
<output_gen_force_file>opensim_id_{tag}.sto</output_gen_force_file></InverseDynamicsTool></OpenSimDocument>
""")
        code = f"import opensim as o; t=o.InverseDynamicsTool(r'{setup}'); import sys; sys.exit(0 if t.run() else 1)"
        p = subprocess.run([py, "-c", code], capture_output=True, text=True, timeout=600)
        if p.returncode != 0:
            res[tag] = {"error": (p.stderr or p.stdout)[-300:]}
            continue
        st = read_storage(out / "subject01" / f"opensim_id_{tag}.sto")
        res[tag] = {c: float(np.sqrt(np.mean(st.column(c) ** 2))) for c in
                    ("pelvis_tx_force", "pelvis_ty_force", "pelvis_tz_force", "pelvis_tilt_moment", "pelvis_list_moment", "pelvis_rotation_moment")}
    return res


def trial_makers(subset) -> list:
    """``(name, make)`` of every trial of the study (optionally a subset by name)."""
    makers = [("synthetic", trial_synthetic), ("synthetic-ik", trial_synthetic_ik), ("subject01", trial_subject01)]
    for f in ("PiG_Motion3_FF.c3d", "Vicon_analysis.c3d", "walking2.c3d", "gait-pig.c3d", "pc_real.c3d"):
        makers.append((Path(f).stem, lambda f=f: trial_c3d(f)))
    if subset:
        makers = [m for m in makers if m[0] in subset]
    return makers


TABLES = ("raw", "lp", "events", "checks", "totals", "sensitivity", "modes", "diagnosis", "beside")
"""The row lists the per-trial steps fill, one per table of the report."""


def references(model, kin, plates, tr):
    """The reference loads (synthetic truth, or the plates assigned to the feet) and the plates low-passed at 6 Hz."""
    from gaitopt.grf import loads_from_plates as assign_q

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if "truth" in tr:
            ref = tr["truth"]
        else:
            ref = assign_q(model, kin.q, kin.times, plates)
        ref_lp = assign_q(model, kin.q, kin.times, lowpass_plates(plates, kin.info.get("cutoff_hz") or 6.0)) if "truth" not in tr else None
    return ref, ref_lp


def total_force_rows(name, model, w, ref, contacts, bw, e_ap, rows):
    """The total force from kinematics against the sum of the plates (a floor no split can go below).

    Returns ``(total_diag, loaded, mass_plates)``; adds a row to ``rows["totals"]``.
    """
    tot_k, tot_p = components(w[:, 3:], e_ap), components(ref.f_W.sum(axis=1), e_ap)
    # Frames where the plates carry the whole body: some foot on a plate and no foot that the
    # kinematics put on the floor off the plates (overground trials have feet off the plates).
    loaded = ref.in_contact.any(axis=1) & ~np.any(contacts.in_contact & ~ref.in_contact, axis=1)
    if loaded.sum() < 3:
        loaded = ref.in_contact.any(axis=1)
    total_diag = {c: {"rmse_pct_bw": float(100 * np.sqrt(np.mean((tot_k[c] - tot_p[c])[loaded] ** 2)) / bw),
                      "r": float(np.corrcoef(tot_k[c][loaded], tot_p[c][loaded])[0, 1])} for c in COMPONENTS}
    # Body mass the plates imply: mean vertical force over the frames where the plates carry the body.
    mass_plates = float(np.mean(ref.f_W.sum(axis=1)[loaded, 2]) / np.linalg.norm(model.gravity_W)) if loaded.any() else float("nan")
    rows["totals"].append([name, *[f"{total_diag[c]['rmse_pct_bw']:.2f} / {total_diag[c]['r']:.3f}" for c in COMPONENTS],
                           f"{model.total_mass:.1f}", f"{mass_plates:.1f}"])
    return total_diag, loaded, mass_plates


def diagnosis_row(name, model, kin, w, ref, loaded, bw, e_ap, com, est, trunk_upright, rows):
    """Where the total-force error comes from (measured trials); adds a row to ``rows["diagnosis"]``."""
    dg = total_wrench_diagnosis(model, kin, w, ref, loaded, bw, e_ap, com=com)
    f3 = lambda d: " / ".join(f"{d[c]:.2f}" for c in COMPONENTS) if d else "-"
    rows["diagnosis"].append([name, f3(dg["trunk"]["as given"]), f3(dg["trunk"]["default (upright if locked)"]), f3(dg.get("low")),
                              f3(dg.get("high")), f3(dg.get("bias")), f"{model.total_mass:.1f}",
                              ", ".join(f"{m_:.1f}" for m_ in dg["impulse_mass_kg"]) or "-",
                              " / ".join(f"{v_:+.0f}" for v_ in dg["com_offset_mm"]) if "com_offset_mm" in dg else "-",
                              "upright" if isinstance(est["qp"].info.get("trunk"), dict) or trunk_upright else "as given"])
    return dg


def event_rows(name, tr, kin, contacts, ref, plates, rows) -> dict:
    """Detected contact events minus the truth, the plates' onsets and the C3D events; adds rows to ``rows["events"]``."""
    from gaitopt.grf import contact_events

    det = contact_events(kin.times, contacts.in_contact, contacts.sides)
    if "truth" in tr:
        ref_ev = [(e.side.lower(), e.kind, e.time_s) for e in tr["events"]]
        evs = {"truth events": event_errors(det, ref_ev)}
    else:
        evs = {"plates": event_errors(det, plate_events(ref, plates, kin.times))}
        if tr["events"]:
            evs["c3d events"] = event_errors(det, [(e.side.lower(), e.kind, e.time_s) for e in tr["events"]
                                                   if kin.times[0] < e.time_s < kin.times[-1]])
    for src, errs in evs.items():
        for kind in ("foot_strike", "foot_off"):
            v = [x["error_ms"] for x in errs if x["kind"] == kind and x["error_ms"] is not None]
            missed = sum(1 for x in errs if x["kind"] == kind and x["error_ms"] is None)
            rows["events"].append([name, src, kind, len(v), f"{np.mean(v):+.0f}" if v else "-", f"{np.mean(np.abs(v)):.0f}" if v else "-",
                                   f"{np.max(np.abs(v)):.0f}" if v else "-", missed])
    return evs


def sensitivity_rows(name, kin, w, com, contacts, bw, ref, e_ap, rows) -> None:
    """Sensitivity of the QP to its smoothness time scale (same wrench, contacts, reference)."""
    from gaitopt.grf import matching_for, split_wrench

    for tau in SENSITIVITY_TAUS:
        Ls = split_wrench(kin.times, w, com, contacts, body_weight_n=bw, smoothness_time=tau, matching=matching_for(kin))
        ss = score(Ls, ref, bw=bw, e_ap=e_ap)
        vals = [np.mean([ss[s][c]["rmse_pct_bw"] for s in ss if c in ss[s]]) for c in COMPONENTS]
        rs = [np.mean([ss[s][c]["r"] for s in ss if c in ss[s]]) for c in COMPONENTS]
        cop = np.mean([ss[s]["cop_median_mm"] for s in ss if "cop_median_mm" in ss[s]])
        rows["sensitivity"].append([name, f"{tau * 1e3:.1f}", *[f"{v:.2f} / {r:.3f}" for v, r in zip(vals, rs)], f"{cop:.1f}", Ls.info["iterations"]])


def mode_rows(name, kin, w, com, contacts, bw, ref, e_ap, est, rows) -> None:
    """Both matching modes on the same wrench and contacts; the unmatched wrench about the floor point
    under the contacts (one physical quantity per component: CoP x F_z, free moment, force)."""
    from gaitopt.grf import matching_for, smoothness_time_for, split_wrench

    for mode in ("exact", "least-squares"):
        Lm = est["qp"] if mode == matching_for(kin) else split_wrench(kin.times, w, com, contacts, body_weight_n=bw,
                                                                     smoothness_time=smoothness_time_for(kin), matching=mode)
        sm = score(Lm, ref, bw=bw, e_ap=e_ap)
        uq = np.sqrt(np.mean(Lm.info["unmatched_about_floor_W"] ** 2, axis=0))
        rows["modes"].append([name, mode + (" (default)" if mode == matching_for(kin) else ""),
                              *[" / ".join(f"{sm[sd][c]['rmse_pct_bw']:.2f}" for sd in sm if c in sm[sd]) for c in COMPONENTS],
                              " / ".join(f"{sm[sd]['cop_median_mm']:.0f}" for sd in sm if "cop_median_mm" in sm[sd]),
                              f"{100 * np.sqrt(np.mean(np.sum(Lm.unmatched_W[:, 3:] ** 2, axis=1))) / bw:.2f}",
                              " / ".join(f"{v:.1f}" for v in uq[:3]), " / ".join(f"{v:.1f}" for v in uq[3:]), Lm.info["iterations"]])


def trial_entry(tr, kin, contacts, qp, bw, wcheck, scores, scores_lp, evs, wall, total_diag, model, mass_plates, trunk_upright) -> dict:
    """The trial's entry of ``grf_study.json``."""
    return {
        "note": tr["note"], "n_frames": len(kin.times), "rate_hz": float(1 / np.median(np.diff(kin.times))),
        "derivative_method": kin.derivative_method, "body_weight_n": bw,
        "wrench_momentum_vs_inverse_dynamics_max_rel": wcheck,
        "floor": {"height_m": contacts.floor_height, "source": contacts.floor_source},
        "contact_thresholds": {"height_on_m": contacts.height_on, "speed_on_m_s": contacts.speed_on,
                               "ground_velocity_m_s": contacts.info["ground_velocity"][:2].tolist(),
                               "walking_speed_m_s": contacts.info["walking_speed"]},
        "qp": {k: qp.info[k] for k in ("matching", "status", "iterations", "solve_s", "total_s", "n_variables", "unmatched_force_rms",
                                       "unmatched_moment_rms", "unmatched_frames", "constraint_violation", "smoothness_time")},
        "unmatched_force_rms_percent_bw": 100 * qp.info["unmatched_force_rms"] / bw,
        "scores": scores, "scores_vs_lowpassed_plates": scores_lp, "events": evs, "wall_s": wall,
        "total_force_vs_plates_sum": total_diag, "model_mass_kg": model.total_mass, "plates_implied_mass_kg": mass_plates,
        "trunk_held_upright": bool(isinstance(qp.info.get("trunk"), dict) or trunk_upright),
    }


def study_trial(name, tr, out, rows, report, timing):
    """Every per-trial step: estimates, scores, tables' rows, figure, JSON entry; returns the (first) QP timing."""
    from gaitopt.grf import plate_wrench, unobserved_trunk_coordinates

    model, kin, plates = tr["model"], tr["kin"], tr["plates"]
    bw = model.total_mass * float(np.linalg.norm(model.gravity_W))
    t0 = time.perf_counter()
    contacts, w, com, est, wcheck = run_estimates(model, kin, plates)
    wall = time.perf_counter() - t0
    ref, ref_lp = references(model, kin, plates, tr)
    e_ap = heading(model, kin, contacts)
    trunk_upright = bool(unobserved_trunk_coordinates(model, kin))
    # The same QP splitting the *measured* combined wrench (as if both feet were on one plate or a
    # single-belt treadmill): target from the plates' sum instead of the kinematics.
    w_meas = plate_wrench(ref.f_W, ref.p_WCp, ref.free_moment, com)
    est["measured-split"] = split_wrench_like(kin, w_meas, com, contacts, bw)
    scores = {m: score(L, ref, bw=bw, e_ap=e_ap) for m, L in est.items()}
    total_diag, loaded, mass_plates = total_force_rows(name, model, w, ref, contacts, bw, e_ap, rows)
    dg = None if "truth" in tr else diagnosis_row(name, model, kin, w, ref, loaded, bw, e_ap, com, est, trunk_upright, rows)
    rows["raw"] += score_rows(name, "truth" if "truth" in tr else "plates", scores)
    scores_lp = None
    if ref_lp is not None:
        scores_lp = {m: score(L, ref_lp, bw=bw, e_ap=e_ap) for m, L in est.items()}
        rows["lp"] += score_rows(name, "plates 6 Hz", scores_lp)
    beside_rows(name, contacts, ref, plates, rows)
    evs = event_rows(name, tr, kin, contacts, ref, plates, rows)
    sensitivity_rows(name, kin, w, com, contacts, bw, ref, e_ap, rows)
    mode_rows(name, kin, w, com, contacts, bw, ref, e_ap, est, rows)
    checks = verdicts(scores["qp"], {m: s for m, s in scores.items() if m in ("smooth-transition", "zmp")})
    rows["checks"] += [(name, *c) for c in checks]
    plot_trial(out / f"{name}_grf.png", name, kin, est, ref, e_ap, bw)
    qp = est["qp"]
    entry = report["trials"][name] = trial_entry(tr, kin, contacts, qp, bw, wcheck, scores, scores_lp, evs, wall, total_diag, model, mass_plates, trunk_upright)
    if dg is not None:
        entry["total_force_diagnosis"] = dg
    if "truth" in tr:
        single = ref.in_contact.sum(axis=1) == 1
        entry["truth_free_moment_peak_single_stance_nm"] = float(np.abs(ref.free_moment[single]).max()) if single.any() else None
    print(f"   {len(kin.times)} frames, wrench routes agree to {wcheck:.1e}; QP ({qp.info['matching']}) {qp.info['status']} {qp.info['iterations']} it "
          f"{qp.info['solve_s'] * 1e3:.0f} ms; unmatched {100 * qp.info['unmatched_force_rms'] / bw:.1f} %BW RMS")
    if timing is None and len(kin.times) >= 150:
        timing = qp_timing(model, kin, contacts, w, com)
        timing["trial"] = name
    if name == "subject01":
        from gaitopt.datasets import shared_file

        base = "opensim/gait2392_subject01/"
        files = tuple(str(shared_file(base + f)) for f in ("subject01_simbody.osim", "reference_opensim46/subject01_walk1_ik.mot", "subject01_walk1_grf.xml"))
        try:
            entry["opensim_id_pelvis_residual_rms"] = opensim_reads_estimate(out, qp, files)
        except Exception as e:
            entry["opensim_id_pelvis_residual_rms"] = {"error": str(e)}
    return timing


def beside_rows(name, contacts, ref, plates, rows):
    """Per foot: its stance frames (the reference's) where it stands partly beside the loaded plates
    (:func:`gaitopt.grf.beside_plates`): there the plate measures part of its load, and its row above scores a partial
    reference (nothing is excluded from the scores)."""
    from gaitopt.grf import beside_plates

    if not plates:
        return
    flag, dist = beside_plates(contacts, plates)
    for k, side in enumerate(ref.sides):
        j = contacts.sides.index(side)
        on = ref.in_contact[:, k]
        n = int((flag[:, j] & on).sum())
        if n:
            rows["beside"].append([name, side, f"{n} of {int(on.sum())}", f"{1000 * np.nanmax(dist[on, j]):.0f}"])


def md_score_tables(rows) -> list:
    """Report: per-foot scores (raw and low-passed plates), totals, their diagnosis."""
    header = ["trial", "reference", "method", "foot", "frames", "vertical RMSE N / %BW / r", "AP RMSE N / %BW / r", "ML RMSE N / %BW / r", "CoP median mm (bias AP, ML)"]
    md = ["## Per-foot scores on stance frames (reference: raw plates or synthetic truth)", "", fmt_table(rows["raw"], header), ""]
    if rows["beside"]:
        md += ["Feet standing partly beside the plates (an active sole point more than 20 mm outside every loaded plate, "
               "``gaitopt.grf.beside_plates``): on those stance frames the plate measures part of the foot's load, and the "
               "foot's rows score a partial reference (not excluded).", "",
               fmt_table(rows["beside"], ["trial", "foot", "stance frames beside the plates", "largest distance mm"]), ""]
    if rows["lp"]:
        md += ["## Same, reference plates low-passed at 6 Hz (the kinematics' bandwidth)", "", fmt_table(rows["lp"], header), ""]
    md += ["## Total force from kinematics vs the sum of the plates: %BW RMSE / r", "",
           "Frames where the plates carry the whole body (no foot detected on the floor off the plates).", "",
           "At every frame the feet's errors add up to this error of the total: no split removes it.", "",
           fmt_table(rows["totals"], ["trial", "vertical", "AP", "ML", "model mass kg", "mass implied by plates kg"]), ""]
    if rows["diagnosis"]:
        md += ["## Where the total-force error comes from (frames the plates carry the body; %BW RMSE vertical / AP / ML)", "",
               "*trunk as given* vs *default*: the required total force with the trunk as the IK gave it and as the GRF stage "
               "uses it (held at its mean world orientation when the IK locked it: no trunk markers).  *< 1.5 Hz* / *> 1.5 Hz*: "
               "the default's error split by a zero-lag low-pass (slow: mass, CoM placement; fast: noise, filtering, impacts "
               "the 6 Hz kinematics cannot carry).  *bias*: mean error.  *impulse mass*: ∫F_z dt / (g T + Δv_z) per run of "
               "loaded frames, the plates' force and the kinematics' CoM velocity: the mass the plates imply.  *CoM offset*: the horizontal shift of the model's CoM that best removes the mean "
               "error of the moment about it, along / across the walking direction: where the plates put the CoM "
               "relative to the model.", "",
               fmt_table(rows["diagnosis"], ["trial", "trunk as given", "default", "< 1.5 Hz", "> 1.5 Hz", "bias", "model mass kg",
                                             "impulse mass kg", "CoM offset AP / ML mm", "trunk"]), ""]
    return md


def md_qp_tables(rows, timing) -> list:
    """Report: matching modes, smoothness sensitivity, contact timing, targets, QP timing."""
    md = ["## QP matching modes on the same wrench and contacts (per-foot RMSE %BW r / l; unmatched RMS)", "",
          "``exact`` (default for exact kinematics): L1 exact penalty about a floor point, reproduces every part of the "
          "wrench the contacts can produce; ``least-squares`` (default for measured kinematics): quadratic fit about the "
          "CoM traded against smoothness.  Unmatched moment/force about the floor point under the contacts, x / y / z.", "",
          fmt_table(rows["modes"], ["trial", "matching", "vertical", "AP", "ML", "CoP mm", "unmatched force %BW", "unmatched M N·m",
                                    "unmatched F N", "iterations"]), ""]
    md += ["## Sensitivity of the QP to the smoothness time scale τ_s (mean of the two feet; %BW RMSE / r)", "",
           fmt_table(rows["sensitivity"], ["trial", "τ_s ms", "vertical", "AP", "ML", "CoP mm", "iterations"]), ""]
    md += ["## Contact timing (detected minus reference, ms)", "",
           fmt_table(rows["events"], ["trial", "reference", "event", "n matched", "mean", "mean |err|", "max |err|", "unmatched"]), ""]
    chk = [[c[0], c[1], f"{c[2]:.3f}" if isinstance(c[2], float) else c[2], c[3], "yes" if c[4] else "NO",
            "" if c[5] is None else f"{c[5]:+.3f}"] for c in rows["checks"]]
    md += ["## Targets (QP, raw plates / truth)", "", fmt_table(chk, ["trial", "check", "value", "target", "met", "margin"]), ""]
    if timing:
        md += [f"## QP timing: first {timing['n_frames']} frames of {timing['trial']}, best of 5 (2 shared cores)", ""]
        for label, c in timing["configs"].items():
            md.append(f"- {label} (matching {c['matching']}, τ_s = {c['smoothness_time_s'] * 1e3:.1f} ms): {c['total_s'] * 1e3:.1f} ms total including the build "
                      f"({c['solve_s'] * 1e3:.1f} ms OSQP solve, {c['iterations']} iterations, {c['n_variables']} variables); "
                      f"ratio to the 0.1 s target: {c['ratio_to_0.1s']:.2f}")
        md.append("")
    return md


def md_closing(report, rows) -> list:
    """Report: OpenSim's ID reading the estimate, the missed targets, the notes, the skipped trials."""
    md = []
    osr = report["trials"].get("subject01", {}).get("opensim_id_pelvis_residual_rms")
    if osr:
        md += ["## OpenSim 4.6 ID tool reading gaitopt's grf_estimated.xml (subject01, 0.5-2.4 s): pelvis residual RMS", "",
               "```", json.dumps(osr, indent=1), "```", ""]
    checks_all = rows["checks"]
    missed = [c for c in checks_all if not c[4]]
    md += ["## Closing note", ""]
    if not missed:
        md.append("Every target is met on every scored trial.")
    else:
        md.append(f"{len(missed)} of {len(checks_all)} checks missed:")
        md += [f"- {c[0]}: {c[1]} = {c[2] if not isinstance(c[2], float) else round(c[2], 3)} (target {c[3]}"
               + (f", missed by {abs(c[5]):.3f})" if c[5] is not None else ")") for c in missed]
    md += ["", notes(report), ""]
    if report["skipped"]:
        md += ["## Skipped trials", ""] + [f"- {k}: {v}" for k, v in report["skipped"].items()] + [""]
    return md


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--trials", nargs="*", default=None, help="subset: synthetic subject01 PiG_Motion3_FF ...")
    args = ap.parse_args(argv)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    report = {"trials": {}, "skipped": {}}
    rows = {k: [] for k in TABLES}
    timing = None
    for name, make in trial_makers(args.trials):
        print(f"== {name}", flush=True)
        try:
            tr = make()
        except Exception as e:
            msg = f"{type(e).__name__}: {e}"
            print(f"   skipped: {msg}")
            report["skipped"][name] = msg
            continue
        try:
            timing = study_trial(name, tr, out, rows, report, timing)
        except Exception as e:
            traceback.print_exc()
            report["skipped"][name] = f"failed: {type(e).__name__}: {e}"
    md = ["# GRF from kinematics: QP vs smooth transition vs ZMP vs plates", ""]
    md += md_score_tables(rows) + md_qp_tables(rows, timing) + md_closing(report, rows)
    report["timing"] = timing
    text = "\n".join(md)
    print(text)
    atomic_write_text(out / "grf_study.md", text + "\n")
    atomic_write_text(out / "grf_study.json", json.dumps(jsonable(report), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
