"""Where the GRF split's per-foot errors come from, per plate window: phase, contact timing, total wrench, CoP.

Usage::

    python studies/split_diagnosis.py --out DIR [--trials PiG_Motion3_FF gait-pig Vicon_analysis] [--trials FILE.c3d ...] [--drop-markers M1,M2]

``--trials`` takes names of :data:`consistency_study.C3D_TRIALS` or paths to any other C3D file with plates (run as
``gaitopt run FILE`` runs it: no static trial).

Method
------
Each trial (default: the held-out C3D trials of ``studies/consistency_study.py``, :data:`C3D_TRIALS` there) runs
through :func:`gaitopt.pipeline.run` with ``grf="both"`` as ``gaitopt run`` does (shipped humanoid calibrated to the
subject, trajectory IK, the split of :func:`gaitopt.grf.estimate_grf` with the plates hidden, the plates assigned to
the feet).  The split's loads (``grf_estimated``) are compared with the plates per plate window, the windows and
thresholds of :func:`consistency_study.grf_vs_plates` (a foot's contiguous frames above 20 N; the CoP on frames above
10 %BW), so that the numbers add up to the held-out line that study prints.

Per window:

- contact timing: the estimate's first / last contact frame of that foot minus the window's (ms; negative = early);
- phase of every frame from the estimate's contacts: ``DS1`` (the other foot also in contact, first half of the
  window: this foot leading), ``SS`` (single support), ``DS2`` (the other foot in contact, second half: this foot
  trailing), ``off`` (the plate loaded, the estimate not in contact); per phase the vertical and AP force RMSE and
  mean error (%BW), the share of the window's squared error, and the CoP error (median, mm, and its median AP and ML
  components);
- in single support the per-foot force *is* the total wrench of the kinematics, so its error there is not the
  split's.

Pooled over the windows: each phase's share of the squared vertical / AP error and its median CoP error; and in single
support (one foot in contact for both the estimate and the plates) the error of the kinematics' zero-moment point (the
CoP the whole-body wrench implies, which the split follows wherever it lies inside the foot) with the kinematics'
force and with the plates' force and the kinematics' moment about the CoM: the part of the CoP error that the
horizontal force error of the kinematics causes through the CoM height.  Last, the horizontal shift of the model's CoM
that best explains the plates' moment about it (least squares over the frames where every foot in contact is on a
plate): a consistent shift is a body-parameter error the split cannot see.  And in the loading response (each window's first frames in double support) the plate's
and the estimate's CoP relative to the foot's active sole points: a CoP the plates put outside those points bounds what
any split of the wrench over them can reach.

Whether the plate is a fair per-foot reference, per window (column "unfit reference", :func:`window_flags`, from the
trial's own data): part of the foot beside the plates (:func:`gaitopt.grf.beside_plates`: an active sole point more
than 20 mm outside every loaded plate's outline in more than a tenth of the window's frames: the plate then measures
part of the foot's load), both feet on one plate, a plate CoP outside its outline, or a plate left out because it
pulls (:func:`gaitopt.grf.measured.plate_pulls`) under the foot.  The pooled line is printed over all windows (the
held-out line's statistics) and over the windows with a fit reference; nothing is excluded from the former.  Per
window, over its frames where every foot in contact stands on a plate: the error of the same split given the plates'
summed wrench instead of the kinematics' (what is left is the split's share and timing error) and the kinematics'
total against the plates' (RMSE and mean: the mean is mostly the model's mass).  Per trial, the mass the plates
imply over the frames where every foot in contact stands wholly on a plate (a diagnosis of the model's mass, not an
estimate the pipeline makes), the IK marker RMS and cut-off.  The bandwidth floor (:func:`bandwidth_floor`): the
plates' own per-foot forces low-passed at the trial's IK cut-off, scored against the raw plates as the estimate is
(what any estimate from kinematics of that bandwidth could reach at best), and the kinematics' total against the
low-passed plates' total (RMSE, gain, offset).

Findings on the shared files with plates outside the held-out three (``python studies/split_diagnosis.py --out DIR
--trials PiG_Motion3_FF gait-pig Vicon_analysis $D/walking/pc_real.c3d $D/walking/walking2.c3d $D/edge/Eb015pi.c3d
$D/edge/TYPE-3.c3d $D/edge/gait-pig-nz.c3d``, D = the shared ``c3d`` folder; branch wide):

- given the plates' total, the split's per-foot vertical error is 0.2-4.0 %BW in every window with a fit reference
  but one (TYPE-3 left 2.58 s: 12.4, its left forefoot points rest 84-109 mm up, see below): on these trials the
  per-foot error is the kinematics' total, not the share;
- gait-pig-nz.c3d: plates 1 and 3 pull (-100 / -72 N, cross-talk of plate 2: fixed CoP, |F_h|/F_z 0.4) and are left
  out (before: plate 3 added up to +127 N to the right foot, plate 1 made a 39 N 'window' under the left foot, 33.6
  %BW); the file has no mass and the plates carry the whole body 0.375 s, less than ``mass_from_plates``' 0.5 s, so
  the model keeps the default 75 kg where the plates imply 64.0: total vertical mean +13.9 of 14.2 %BW RMSE
  (``gaitopt run --mass 64``: right window 13.0 -> 5.9 %BW); the missing unlabeled markers ``*5``, ``*10`` are not
  foot markers;
- walking2.c3d: the left heel lands up to 108 mm behind plate 2's edge (101 of 128 frames): that window (30.4 %BW,
  contact 72 ms 'early') is an artefact; the same frames make ``mass_from_plates`` 60.1 kg where the frames with every
  foot wholly on a plate imply 64.6 (right window 10.8 -> 6.3 %BW at 64.6 kg);
- TYPE-3.c3d: the right foot's heel stands up to 138 mm behind plate 2 (33.2 %BW window, artefact), the left heel
  up to 25 mm behind plate 3 (16.6); mass 65.0 kg from plates (those frames included) against 68.8 without them;
  the remaining windows (13.7, 17.6 %BW) carry a total error of 14-16 %BW RMS (60 Hz, marker RMS 7.7 mm, ZMP 121 mm
  from the plates' CoP) and a left forefoot resting 84-109 mm above the floor: the calibration moved the foot
  markers far from their Plug-in Gait placements (LTOE 127 mm, RANK 114 mm, RTOE 89 mm; on the other trials no foot
  marker moves more than 62 mm), the labels of this lab's set (RANK and RLMA both, RTRC, RMKN, RTUB) do not follow the
  protocol they were matched to;
- Eb015pi.c3d (clusters only, the feet placed from the data): only the right foot lands on the plates; the left
  foot's heel points rest 113-130 mm above the floor (the model's left foot is pitched against its cluster), so its
  contact opens about 200 ms after it starts to take load (plate unloading from 4.56 s, contact 4.76 s): the right
  foot keeps too much at the end of its stance (+12 / +18 %BW in DS2) and takes too little at its start (-14 %BW,
  DS1, 1 s long in this slow gait); mass 82.7 kg from the file;
- pc_real.c3d: 5.4 / 9.2 %BW, 50 Hz, the left window's error at loading (DS1, 5 frames, -13 %BW mean); the total
  is 10.4 %BW RMS there (mean -2).

Findings (``python studies/split_diagnosis.py --out DIR`` on main at 1d7e6ef; the split then scores median vertical
5.9 %BW, worst window 13.0, AP 3.3, ML 1.8, CoP 33.1 mm over the 8 plate windows):

- vertical: 43 % of the pooled squared error is in the trailing foot's double support (DS2, 21 % of the frames: the
  trailing foot keeps too much load, up to +21.6 %BW mean on gait-pig's right foot, the worst window), 38 % in single
  support (the kinematics' own total force: gait-pig 11.1 %BW RMS there), 17 % at loading (DS1);
- AP: 41 % single support (the kinematics' total), 29 % DS1, 30 % DS2; in double support the split shares the AP
  force by minimum norm, too little braking on the leading and too little propulsion on the trailing foot;
- contact timing: on PiG_Motion3_FF and Vicon_analysis the estimate's contacts open 25-42 ms before the plates load
  and close 0-10 ms early (gait-pig, 50 Hz: open 0 / 20 ms late, close 20 ms late / early);
- CoP: median over windows 38 mm in DS1, 35 in SS, 13 in DS2.  In single support the split's CoP is the kinematics'
  ZMP wherever that lies inside the foot, and the ZMP's error comes mostly from the kinematics' horizontal force times
  the CoM height: median 74 / 82 / 21 mm (PiG_Motion3_FF / gait-pig / Vicon_analysis), 31 / 33 / 15 mm with the
  plates' force and the kinematics' moment about the CoM; the ZMP lags the plates' CoP in early and mid stance
  (AP bias -38 / -25 / +1 mm).  The plates put the CoM 20 / 27 / 5 mm ahead of the model's (the moment about it).  In
  the loading response the plates' CoP lies 38-50 mm medial of the active sole points' centroid, beyond the points'
  reach (25-33 mm either side), while the split, whose minimum-norm regularisation centres the CoP on the active
  points where the wrench does not place it, stays 5-8 mm medial of it.

Bandwidth floor (session 12, same command): median vertical 2.3 %BW, worst 3.0, AP 1.0, ML 0.5 over the 8
windows, against the split's 5.9 / 13.0 / 3.3 / 1.8: most of the split's error is not the cut-off.  The kinematics'
total against the low-passed plates': vertical RMSE 4.3 / 9.2 / 3.5 %BW with gains 0.82 / 0.77 / 0.98
(PiG_Motion3_FF / gait-pig / Vicon_analysis: the two trials without trunk markers swing 18-23 % less than their
plates), AP RMSE 2.8 / 3.1 / 2.5 %BW with gains 0.87 / 0.93 / 0.91: the AP total's error is neither lag nor gain.

The unobserved trunk (session 18, ``--trials Vicon_analysis`` without and with ``--drop-markers
C7,T10,CLAV,STRN,LSHO,RSHO``, its six trunk and shoulder markers, so that its trunk is held upright as PiG_Motion3_FF's
and gait-pig's are): the split's CoP median 25.1 -> 38.9 mm, its single-support ZMP against the plates' CoP 21 -> 64 mm
(AP bias +1 -> -26 mm; with the plates' force 15 -> 31 mm), the plates' CoM ahead of the model's by 5 -> 13 mm; but
vertical 5.2 -> 5.3 %BW, worst window 5.3 -> 5.6, AP 2.9 -> 2.8, and the kinematics' total against the low-passed plates
vertical RMSE 3.5 -> 4.1 %BW (gain 0.98 -> 0.97), AP 2.5 -> 2.8 (gain 0.91 -> 0.97).  So the held-out CoP error is
largely the trunk the two lower-body marker sets do not see (their ZMP errors, 74 / 82 mm, are those of Vicon_analysis
without its trunk markers), not the forces; and the low vertical gains of PiG_Motion3_FF and gait-pig (0.82 / 0.77)
are not the held trunk's.

Tried on the split and not kept (held-out pooled median vertical / worst / AP / ML / CoP against 5.93 / 12.97 /
3.27 / 1.78 / 33.1; "grf_study rows" the per-foot rows of ``studies/grf_study.py``'s trials):

- a CoP prior along the walking direction, ``λ Σ (F_z,foot (x_CoP - x_prior))² / (mg L)²`` (moment units, as the
  matching term), ``x_prior`` linear in time from the first-loaded to the last-loaded sole points of each detected
  contact: λ = 0.1: 5.97 / 12.00 / 3.21 / 1.83 / 27.9; λ = 1: 5.91 / 11.18 / 3.23 / 1.88 / 25.4; but grf_study rows
  worse (λ = 1, CoP mm: subject01 right 31.4 -> 40.1, Vicon_analysis 26.4 -> 29.2 and 16.9 -> 23.4, walking2 13.6 ->
  23.8, pc_real 24.0 -> 32.3 and 31.7 -> 37.2, synthetic-ik left 19.1 -> 26.1; synthetic vertical 1.6 -> 2.1 %BW): the
  true progression is fast in early stance, and where the ZMP is good (Vicon_analysis) the prior is worse than it;
- the same prior in double support only (where the wrench does not place the CoPs): λ = 0.1: 5.94 / 12.34 / 3.28 /
  1.80 / 32.1 (grf_study rows within 0.1 %BW and 0.9 mm, a few worse: gait-pig right CoP 31.7 -> 32.5); λ = 1: 5.88 /
  11.63 / 3.28 / 1.83 / 28.2 (synthetic vertical 1.6 -> 2.1, subject01 right 3.8 -> 4.0 %BW);
- a rocker-shaped prior (heel points until foot flat, linear to the forefoot until heel-off, forefoot after, from the
  detected active points): λ = 0.1: 5.78 / 12.30 / 3.59 / 1.85 / 24.0, but AP worse and synthetic-ik CoP 18 -> 41 mm,
  subject01 31 -> 35 mm; the centroid of the active points: λ = 0.1: 6.29 / 12.88 / 3.38 / 1.72 / 40.0;
- each foot's force through one point in double support (the target's line of action at CoM height, a virtual-pivot
  model; soft, sagittal moment only, weight 1): 5.86 / 12.86 / 3.55 / 2.36 / 32.9 (all components: ML 3.2): it
  shares the double-support AP force as the plates do (PiG_Motion3_FF 8.95 s: trailing/leading 21.6 / -8.5 %BW,
  plates 21.9 / -2.8, today 14.9 / -1.8) but the windows' AP does not improve and ML worsens;
- yaw moment weight 0.1 in the least-squares matching: 5.92 / 13.02 / 3.35 / 1.79 / 32.9; horizontal force weight
  (h/L)² = 13: 7.58 / 13.07 / 3.55 / 1.70 / 36.9 (with the linear prior, λ = 1: 6.90 / 9.12 / 3.26 / 1.68 / 26.3);
  across-foot prior at the active points' centroid in double support, λ = 1: 6.05 / 12.56 / 3.23 / 1.90 / 33.7;
- the smooth-transition baseline on the same wrench and contacts: 13.91 / 19.63 / 7.11 / 3.30 / 67.9.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from consistency_study import C3D_TRIALS, ROOT, _windows  # noqa: E402

PHASES = ("DS1", "SS", "DS2", "off")


def _phases(est, j, win):
    """Phase label of each frame of ``win`` for foot ``j`` of the estimate (see the module docstring)."""
    ic = np.asarray(est.in_contact, bool)
    other = ic[win][:, [k for k in range(ic.shape[1]) if k != j]].any(axis=1)
    first_half = (win - win[0]) < 0.5 * (win[-1] - win[0])
    lab = np.where(other & first_half, "DS1", np.where(other, "DS2", "SS"))
    return np.where(ic[win, j], lab, "off")


def window_rows(name, est, meas, ap_xy, bw):
    """One row per plate window: timing, per-phase force errors and CoP errors."""
    ap = np.r_[np.asarray(ap_xy, float) / np.linalg.norm(ap_xy), 0.0]
    ml = np.cross([0.0, 0.0, 1.0], ap)
    t = est.times
    dt = float(np.median(np.diff(t)))
    rows = []
    for k, side in enumerate(meas.sides):
        if side not in est.sides:
            continue
        j = est.sides.index(side)
        ic = np.asarray(est.in_contact[:, j], bool)
        for win in _windows(meas.f_W[:, k, 2] > 20.0):
            if len(win) < 5:
                continue
            a, b = win[0], win[-1]
            # the estimate's contact run overlapping the window
            on = np.flatnonzero(ic)
            near = on[(on >= a - int(0.3 / dt)) & (on <= b + int(0.3 / dt))]
            run = near
            if len(near):
                # contiguous run containing the frame nearest the window's middle
                mid = near[np.argmin(np.abs(near - (a + b) // 2))]
                splits = np.split(near, np.flatnonzero(np.diff(near) > 1) + 1)
                run = next(r for r in splits if mid in r)
            e = est.f_W[win, j] - meas.f_W[win, k]
            ph = _phases(est, j, win)
            heavy = (meas.f_W[win, k, 2] > 0.1 * bw) & np.all(np.isfinite(est.p_WCp[win, j, :2]), axis=1)
            dc = est.p_WCp[win, j, :2] - meas.p_WCp[win, k, :2]
            row = {"trial": name, "side": side, "t0": float(t[a]), "t1": float(t[b]), "frames": int(len(win)),
                   "onset_ms": float(1000 * (run[0] - a) * dt) if len(run) else None,
                   "offset_ms": float(1000 * (run[-1] - b) * dt) if len(run) else None,
                   "vertical": float(100 * np.sqrt(np.mean(e[:, 2] ** 2)) / bw), "AP": float(100 * np.sqrt(np.mean((e @ ap) ** 2)) / bw),
                   "CoP_mm": float(1000 * np.median(np.linalg.norm(dc[heavy], axis=1))) if heavy.any() else None, "phases": {}}
            for p in PHASES:
                m = ph == p
                if not m.any():
                    continue
                hp = m & heavy
                row["phases"][p] = {
                    "frames": int(m.sum()),
                    "vertical_rmse": float(100 * np.sqrt(np.mean(e[m, 2] ** 2)) / bw), "vertical_mean": float(100 * np.mean(e[m, 2]) / bw),
                    "vertical_sq_share": float(np.sum(e[m, 2] ** 2) / max(np.sum(e[:, 2] ** 2), 1e-12)),
                    "AP_rmse": float(100 * np.sqrt(np.mean((e[m] @ ap) ** 2)) / bw), "AP_mean": float(100 * np.mean(e[m] @ ap) / bw),
                    "AP_sq_share": float(np.sum((e[m] @ ap) ** 2) / max(np.sum((e @ ap) ** 2), 1e-12)),
                    "CoP_mm": float(1000 * np.median(np.linalg.norm(dc[hp], axis=1))) if hp.any() else None,
                    "CoP_AP_mm": float(1000 * np.median(dc[hp] @ ap[:2])) if hp.any() else None,
                    "CoP_ML_mm": float(1000 * np.median(dc[hp] @ ml[:2])) if hp.any() else None,
                }
            rows.append(row)
    return rows


def zmp_single_support(est, meas, ap_xy, bw):
    """Single-support frames (one foot in contact for the estimate and loaded on its plate, the other plate unloaded):
    the kinematics' ZMP against the plate CoP, with the kinematics' force and with the plates' force (moment about the
    CoM from the kinematics either way).  Returns median distance and AP bias / RMS, mm."""
    from gaitopt.grf.wrench import cop_from_wrench

    w, com, z0 = est.info["required_wrench_W"], est.info["p_WCom"], est.info["floor_height"]
    ap = np.asarray(ap_xy, float) / np.linalg.norm(ap_xy)
    single = np.asarray(est.in_contact, bool).sum(axis=1) == 1
    out = {}
    for lab, F in (("kinematics' force", w[:, 3:]), ("plates' force", meas.f_W.sum(axis=1))):
        p, _ = cop_from_wrench(F, w[:, :3] + np.cross(com, F), z0)
        d, dap = [], []
        for k, side in enumerate(meas.sides):
            j = est.sides.index(side)
            others = [i for i in range(len(meas.sides)) if i != k]
            m = single & est.in_contact[:, j] & (meas.f_W[:, k, 2] > 0.1 * bw) & np.all(meas.f_W[:, others, 2] < 20.0, axis=1)
            e = p[m, :2] - meas.p_WCp[m, k, :2]
            d.append(np.linalg.norm(e, axis=1))
            dap.append(e @ ap)
        d, dap = np.concatenate(d), np.concatenate(dap)
        out[lab] = {"frames": int(len(d)), "median_mm": float(1000 * np.median(d)) if len(d) else None,
                    "AP_bias_mm": float(1000 * np.median(dap)) if len(d) else None, "AP_rms_mm": float(1000 * np.sqrt(np.mean(dap**2))) if len(d) else None}
    return out


def heel_strike_cop(est, meas, contacts, ap_xy, bw, n_frames=8):
    """Over each window's first ``n_frames`` frames where the other foot is also in contact (the estimate's) and the
    plate carries more than 10 %BW: the plate's and the estimate's CoP relative to the centroid of the foot's active
    sole points, along the walking direction (AP, mm) and across it (``medial``, mm, positive towards the other
    foot), and the active points' own half-width across the walking direction (mm)."""
    ap = np.asarray(ap_xy, float) / np.linalg.norm(ap_xy)
    left = np.array([-ap[1], ap[0]])
    out = []
    for k, side in enumerate(meas.sides):
        j = contacts.sides.index(side)
        sgn = 1.0 if side == "r" else -1.0  # medial: to the left for a right foot
        P = contacts.p_WC[j][:, :, :2]
        for win in _windows(meas.f_W[:, k, 2] > 20.0):
            if len(win) < 5:
                continue
            fr = [i for i in win[:n_frames] if est.in_contact[i, 1 - j] and meas.f_W[i, k, 2] > 0.1 * bw]
            for i in fr:
                act = contacts.point_active[j][i]
                if not act.any():
                    continue
                c = P[i, act].mean(axis=0)
                half = 0.5 * float(np.ptp(P[i, act] @ left))
                out.append([1000 * (meas.p_WCp[i, k, :2] - c) @ ap, 1000 * sgn * (meas.p_WCp[i, k, :2] - c) @ left,
                            1000 * (est.p_WCp[i, j, :2] - c) @ ap, 1000 * sgn * (est.p_WCp[i, j, :2] - c) @ left, 1000 * half])
    o = np.array(out) if out else np.full((0, 5), np.nan)
    keys = ("plate_AP_mm", "plate_medial_mm", "estimate_AP_mm", "estimate_medial_mm", "points_half_width_mm")
    return {"frames": int(len(o)), **{k: (float(np.median(o[:, i])) if len(o) else None) for i, k in enumerate(keys)}}


def window_flags(meas, contacts, plates, bw):
    """Per plate window (the windows of :func:`window_rows`, same order): what makes the plate an unfit reference for
    that foot, from the trial's own data.

    - ``off_plate``: frames where one of the foot's active sole points (:func:`gaitopt.grf.detect_contacts`, the points
      the split may load) lies beyond the margin of every loaded plate (:func:`gaitopt.grf.beside_plates`, margin
      :data:`gaitopt.grf.measured.BESIDE_PLATE_MARGIN_M`), and the largest such distance (mm): part of the foot stands on
      the floor beside the plates, which then measure part of its load;
    - ``shared``: frames where the other foot's active points lie over a plate this foot's active points are over
      (both feet on one plate: the per-foot reference is then the assignment's split, in the estimate's proportion);
    - ``cop_outside``: frames where a loaded plate under the foot has its CoP outside its own outline (a wrong
      calibration or origin);
    - ``rejected``: plates left out by :func:`gaitopt.grf.measured.loads_from_plates` (they pull: cross-talk or a wrong
      zero) whose outline holds one of this foot's active points during the window.
    """
    from gaitopt.grf import beside_plates
    from gaitopt.grf.measured import over_plate

    beside, dist = beside_plates(contacts, plates)
    rejected = {r["plate"] for r in meas.info.get("rejected_plates", [])}
    t = meas.times
    fz = [np.interp(t, pl.times, np.nan_to_num(pl.f_W[:, 2])) for pl in plates]
    outline = [np.asarray(pl.corners_W, float) for pl in plates]
    known = [c.shape == (4, 3) and np.isfinite(c).all() for c in outline]
    out = []
    for k, side in enumerate(meas.sides):
        j = contacts.sides.index(side)
        P, act = contacts.p_WC[j][:, :, :2], contacts.point_active[j]
        Po, acto = contacts.p_WC[1 - j][:, :, :2], contacts.point_active[1 - j]
        for win in _windows(meas.f_W[:, k, 2] > 20.0):
            if len(win) < 5:
                continue
            n_shared, n_cop, rej = 0, 0, set()
            for i in win:
                pts, ptso = P[i][act[i]], Po[i][acto[i]]
                if not len(pts):
                    continue
                under = [ip for ip, pl in enumerate(plates) if known[ip] and over_plate(outline[ip], pts).any()]
                used = [ip for ip in under if plates[ip].index not in rejected and fz[ip][i] > 20.0]
                n_shared += bool(len(ptso) and any(over_plate(outline[ip], ptso).any() for ip in used))
                cops = [_interp_cop(plates[ip], t[i]) for ip in used]
                n_cop += any(np.isfinite(c).all() and not over_plate(outline[ip], c)[0] for ip, c in zip(used, cops))
                rej |= {int(plates[ip].index) for ip in under if plates[ip].index in rejected}
            d = dist[win, j]
            out.append({"off_plate_frames": int(beside[win, j].sum()),
                        "off_plate_max_mm": float(1000 * np.nanmax(d)) if np.isfinite(d).any() else 0.0,
                        "shared_frames": int(n_shared), "cop_outside_frames": int(n_cop),
                        "rejected_plates_under_foot": sorted(rej), "frames": int(len(win))})
    return out


def _interp_cop(pl, ti):
    """The plate's CoP (1, 2) at the native sample nearest after ``ti`` (NaN where unloaded)."""
    i = int(np.clip(np.searchsorted(pl.times, ti), 0, len(pl.times) - 1))
    return np.asarray(pl.p_WCp, float)[i, :2][None]


def com_offset(est, meas, full, ap_xy):
    """Horizontal shift (AP, ML; m) of the model's CoM that best explains the plates' moment about it over ``full``."""
    from gaitopt.grf import plate_wrench

    w, com = est.info["required_wrench_W"], est.info["p_WCom"]
    wp = plate_wrench(meas.f_W, meas.p_WCp, meas.free_moment, com)
    F, dM = wp[full, 3:], wp[full, :3] - w[full, :3]
    A = np.zeros((2 * len(F), 2))
    A[0::2, 1], A[1::2, 0] = F[:, 2], -F[:, 2]  # (δ × F)_x = δ_y F_z, (δ × F)_y = -δ_x F_z
    b = np.empty(2 * len(F))
    b[0::2], b[1::2] = dM[:, 0], dM[:, 1]
    d = np.linalg.lstsq(A, b, rcond=None)[0]
    ap = np.asarray(ap_xy, float) / np.linalg.norm(ap_xy)
    return {"AP_mm": float(1000 * d @ ap), "ML_mm": float(1000 * d @ np.array([-ap[1], ap[0]])), "frames": int(full.sum())}


def diagnose(name, drop_markers=()):
    """Run the pipeline on one shared C3D trial (a name of :data:`C3D_TRIALS`, or a path to any C3D file with plates,
    run as ``gaitopt run FILE`` would: no static trial) and diagnose its split against the plates.  ``drop_markers``:
    labels removed from the dynamic trial first (e.g. the trunk markers, so that the trunk is held upright as for a
    lower-body marker set)."""
    import dataclasses

    from consistency_study import grf_vs_plates

    from gaitopt.frames import STANDARD_GRAVITY
    from gaitopt.grf import detect_contacts
    from gaitopt.gait.events import walking_direction
    from gaitopt.io import read_trial
    from gaitopt.pipeline import _fully_measured, run

    if name in C3D_TRIALS:
        spec = C3D_TRIALS[name]
        trial = read_trial(ROOT / spec["c3d"])
        static = read_trial(ROOT / spec["static"]) if spec["static"] else None
    else:
        trial, static, name = read_trial(name), None, Path(name).name
    if drop_markers:
        keep = [i for i, n in enumerate(trial.marker_names) if n not in set(drop_markers)]
        trial = dataclasses.replace(trial, p_WM=trial.p_WM[:, keep], marker_names=tuple(trial.marker_names[i] for i in keep))
        name = f"{name} without {','.join(drop_markers)}"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = run(trial, static=static, grf="both", progress=False)
    est, meas = res.grf_estimated, res.grf_measured
    bw = res.model.total_mass * STANDARD_GRAVITY
    xy = walking_direction(res.model, np.asarray(res.kinematics.q))
    full = _fully_measured(est, meas) & (meas.f_W[:, :, 2].sum(axis=1) > 0.5 * bw)
    contacts = detect_contacts(res.model, res.kinematics)
    score = grf_vs_plates(est, meas, xy, bw, total_frames=_fully_measured(est, meas))
    rows = window_rows(name, est, meas, xy, bw)
    flags = window_flags(meas, contacts, trial.forceplates, bw)
    given = given_total_rows(res.model, res.kinematics, est, meas, contacts, xy, bw, _fully_measured(est, meas))
    for r, fl, v, a, m, g in zip(rows, flags, score["per_window"]["vertical"], score["per_window"]["AP"], score["per_window"]["ML"], given):
        r["flags"], r["ML"], r["given_total"] = fl, m, g
        assert abs(v - r["vertical"]) < 1e-9 and abs(a - r["AP"]) < 1e-9
    summ = res.summary if isinstance(getattr(res, "summary", None), dict) else {}
    floor = bandwidth_floor(est, meas, xy, bw, summ.get("cutoff", {}).get("cutoff_hz"), _fully_measured(est, meas))
    return {"trial": name, "bandwidth_floor": floor, "mass_kg": float(res.model.total_mass), "mass_source": summ.get("model", {}).get("mass_source"),
            "plates_mass_kg": plates_mass(est, meas, contacts, trial.forceplates),
            "marker_rms_mm": 1000 * float(summ.get("marker_rms_m", np.nan)), "cutoff_hz": summ.get("ik", {}).get("cutoff_hz"),
            "warnings": sorted({str(w.message)[:300] for w in caught}),
            "windows": rows, "zmp_single_support": zmp_single_support(est, meas, xy, bw),
            "com_offset": com_offset(est, meas, full, xy),
            "heel_strike_cop": heel_strike_cop(est, meas, contacts, xy, bw)}


def bandwidth_floor(est, meas, ap_xy, bw, cutoff_hz, total_frames):
    """What kinematics low-passed at ``cutoff_hz`` could reach at best: the plates' own per-foot forces through a
    zero-lag 4th-order Butterworth at the cut-off (two passes of second order, -3 dB at ``cutoff_hz``, the usual
    kinematics filter), scored against the raw plates per window as :func:`consistency_study.grf_vs_plates` scores the
    estimate (forces only: the CoP is the plates'); and the kinematics' both-feet total against the low-passed plates'
    total over ``total_frames`` with a plate loaded: RMSE (%BW) and the least-squares gain and offset of the fit
    ``total_est ≈ gain · total_plates,lp + offset`` (a gain below 1: the kinematics' force swings less than the plates').
    None without a cut-off (an interpolating spline)."""
    import dataclasses

    from consistency_study import grf_vs_plates

    from gaitopt.signal import butter_filtfilt

    if not cutoff_hz:
        return None
    rate = 1.0 / float(np.median(np.diff(meas.times)))
    f_lp = butter_filtfilt(meas.f_W, rate, float(cutoff_hz), order=2)
    per = grf_vs_plates(dataclasses.replace(meas, f_W=f_lp), meas, ap_xy, bw)["per_window"]
    ap = np.r_[np.asarray(ap_xy, float) / np.linalg.norm(ap_xy), 0.0]
    on = np.asarray(total_frames, bool) & (meas.f_W[:, :, 2].sum(axis=1) > 20.0)
    total = {}
    for key, v in (("vertical", np.array([0.0, 0.0, 1.0])), ("AP", ap)):
        y, x = est.f_W.sum(axis=1)[on] @ v, f_lp.sum(axis=1)[on] @ v
        (gain, off), *_ = np.linalg.lstsq(np.c_[x, np.ones_like(x)], y, rcond=None)
        total[key] = {"rmse": float(100 * np.sqrt(np.mean((y - x) ** 2)) / bw), "gain": float(gain), "offset": float(100 * off / bw)}
    return {"per_window": {k: per[k] for k in ("vertical", "AP", "ML")}, "total_vs_lowpassed": total}


def given_total_rows(model, kin, est, meas, contacts, ap_xy, bw, full):
    """Per plate window (the order of :func:`window_rows`), over its frames where every foot in contact stands on a
    plate (``full``, where the plates' sum is the whole-body total): the vertical RMSE (%BW) of the split's foot, of
    the same split given the plates' summed wrench instead of the kinematics' (about the same CoM, same contacts, the
    split's default settings), and of the kinematics' total against the plates' (RMSE and mean).  What the split
    leaves with the true total is its share / timing error; the rest is the total's (mass, CoM acceleration).  A foot
    partly beside the plates still spoils the plates' sum (:func:`window_flags`)."""
    from gaitopt.grf import plate_wrench, smoothness_time_for, split_wrench

    com = est.info["p_WCom"]
    w = plate_wrench(meas.f_W, meas.p_WCp, meas.free_moment, com)
    alt = split_wrench(kin.times, w, com, contacts, body_weight_n=bw, smoothness_time=smoothness_time_for(kin), source="measured-split")
    ap = np.r_[np.asarray(ap_xy, float) / np.linalg.norm(ap_xy), 0.0]
    out = []
    for k, side in enumerate(meas.sides):
        j = alt.sides.index(side)
        for win in _windows(meas.f_W[:, k, 2] > 20.0):
            if len(win) < 5:
                continue
            win = win[full[win]]
            if not len(win):
                out.append({"frames": 0, "split": None, "vertical": None, "AP": None, "total_vertical": None, "total_vertical_mean": None})
                continue
            e = alt.f_W[win, j] - meas.f_W[win, k]
            es = est.f_W[win, est.sides.index(side)] - meas.f_W[win, k]
            et = est.f_W[win].sum(axis=1) - meas.f_W[win].sum(axis=1)
            rms = lambda x: float(100 * np.sqrt(np.mean(x**2)) / bw)
            out.append({"frames": int(len(win)), "split": rms(es[:, 2]), "vertical": rms(e[:, 2]), "AP": rms(e @ ap),
                        "total_vertical": rms(et[:, 2]), "total_vertical_mean": float(100 * np.mean(et[:, 2]) / bw)})
    return out


def plates_mass(est, meas, contacts, plates):
    """The mass the plates imply, ``Σ F_z / Σ (g + z̈_CoM)`` (the split's CoM), over the frames where every foot in
    contact stands wholly on a plate (:func:`gaitopt.pipeline._fully_measured` less :func:`gaitopt.grf.beside_plates`),
    however few: a diagnosis of the model's mass (kg, and the frames used), not an estimate the pipeline could make
    from so few frames."""
    from gaitopt.grf import beside_plates
    from gaitopt.pipeline import _fully_measured

    full = _fully_measured(est, meas) & ~beside_plates(contacts, plates)[0].any(axis=1)
    z, t = est.info["p_WCom"][:, 2], est.times
    zdd = np.gradient(np.gradient(z, t), t)
    if not full.any():
        return {"mass_kg": None, "frames": 0}
    return {"mass_kg": float(meas.f_W[full, :, 2].sum() / np.sum(9.80665 + zdd[full])), "frames": int(full.sum())}


def _given(g):
    if not g["frames"]:
        return "0"
    return f"{g['frames']}, {g['split']:.1f}, {g['vertical']:.1f}, {g['total_vertical']:.1f} ({g['total_vertical_mean']:+.1f})"


def unfit(row) -> str | None:
    """Why a window's plate is not a fair per-foot reference (None when it is): part of the foot beside the plates in
    more than a tenth of the window's frames, the other foot on the same plate in any frame, the plate's CoP outside
    its outline, or a pulling plate (left out) under the foot."""
    f = row["flags"]
    if f["rejected_plates_under_foot"]:
        return f"foot over plate(s) {f['rejected_plates_under_foot']} left out (they pull)"
    if f["off_plate_frames"] > 0.1 * f["frames"]:
        return f"foot partly beside the plates in {f['off_plate_frames']} of {f['frames']} frames (up to {f['off_plate_max_mm']:.0f} mm)"
    if f["shared_frames"]:
        return f"both feet on the plate in {f['shared_frames']} frames"
    if f["cop_outside_frames"]:
        return f"plate CoP outside its outline in {f['cop_outside_frames']} frames"
    return None


def pooled(results, exclude: bool):
    """Median vertical / AP / ML / CoP and worst vertical over the windows of ``results`` (fit windows only with
    ``exclude``), the held-out line's statistics."""
    rows = [r for res in results for r in res["windows"] if not (exclude and unfit(r))]
    if not rows:
        return {"n_windows": 0}
    cop = [r["CoP_mm"] for r in rows if r["CoP_mm"] is not None]
    return {"n_windows": len(rows), "vertical_median": float(np.median([r["vertical"] for r in rows])),
            "vertical_max": float(max(r["vertical"] for r in rows)), "AP_median": float(np.median([r["AP"] for r in rows])),
            "ML_median": float(np.median([r["ML"] for r in rows])), "CoP_mm_median": float(np.median(cop)) if cop else None}


def report(results) -> str:
    """Markdown: the per-window table, the pooled phase shares, the ZMP and CoM-offset lines."""
    f = lambda x, d=1: "n/a" if x is None else f"{x:.{d}f}"
    lines = ["| trial | foot | window (s) | onset / offset (ms) | vertical %BW | AP %BW | CoP mm | "
             + " | ".join(f"{p}: frames, vertical RMSE (mean), AP RMSE (mean), CoP mm (AP/ML)" for p in PHASES[:3]) + " | frames with every foot in contact on a plate: n, vertical %BW: split, split given the plates' total, total (mean) | unfit reference |",
             "|" + "---|" * 12]
    rows = [r for res in results for r in res["windows"]]
    for r in rows:
        cells = []
        for p in PHASES[:3]:
            q = r["phases"].get(p)
            cells.append("-" if q is None else f"{q['frames']}, {f(q['vertical_rmse'])} ({q['vertical_mean']:+.1f}), {f(q['AP_rmse'])} "
                                               f"({q['AP_mean']:+.1f}), {f(q['CoP_mm'], 0)} ({f(q['CoP_AP_mm'], 0)}/{f(q['CoP_ML_mm'], 0)})")
        lines.append(f"| {r['trial']} | {r['side']} | {r['t0']:.2f}-{r['t1']:.2f} | {f(r['onset_ms'], 0)} / {f(r['offset_ms'], 0)} | "
                     f"{f(r['vertical'])} | {f(r['AP'])} | {f(r['CoP_mm'], 0)} | " + " | ".join(cells)
                     + f" | {_given(r['given_total'])} | {unfit(r) or '-'} |")
    lines.append("")
    for ex in (False, True):
        p = pooled(results, ex)
        if p["n_windows"]:
            lines.append(("windows with a fit reference" if ex else "all windows") + f" ({p['n_windows']}): median vertical "
                         f"{p['vertical_median']:.1f} %BW, worst {p['vertical_max']:.1f}, AP {p['AP_median']:.1f}, ML {p['ML_median']:.1f}, "
                         f"CoP {f(p['CoP_mm_median'])} mm")
    fl = [res["bandwidth_floor"] for res in results if res.get("bandwidth_floor")]
    if fl:
        pool = {k: [x for f_ in fl for x in f_["per_window"][k]] for k in ("vertical", "AP", "ML")}
        lines.append(f"bandwidth floor ({len(pool['vertical'])} windows: the plates' own forces low-passed at each trial's IK cut-off "
                     f"against the raw plates): median vertical {np.median(pool['vertical']):.1f} %BW, worst {max(pool['vertical']):.1f}, "
                     f"AP {np.median(pool['AP']):.1f}, ML {np.median(pool['ML']):.1f}")
        for res in results:
            t = (res.get("bandwidth_floor") or {}).get("total_vs_lowpassed")
            if t:
                lines.append(f"{res['trial']}: the kinematics' total against the low-passed plates': "
                             + "; ".join(f"{k} RMSE {v['rmse']:.1f} %BW, gain {v['gain']:.2f}, offset {v['offset']:+.1f} %BW" for k, v in t.items()))
    for res in results:
        pm = res["plates_mass_kg"]
        lines.append(f"{res['trial']}: model mass {res['mass_kg']:.1f} kg ({res['mass_source'] or 'file or default'}); the plates imply "
                     f"{f(pm['mass_kg'])} kg over the {pm['frames']} frames where every foot in contact stands wholly on a plate; "
                     f"IK marker RMS {res['marker_rms_mm']:.1f} mm, cut-off {f(res['cutoff_hz'], 2)} Hz")
    lines.append("")
    for key in ("vertical", "AP"):
        tot = sum(q[f"{key}_sq_share"] * r[key] ** 2 * r["frames"] for r in rows for q in r["phases"].values())
        share = {p: sum(r["phases"][p][f"{key}_sq_share"] * r[key] ** 2 * r["frames"] for r in rows if p in r["phases"]) / max(tot, 1e-12)
                 for p in PHASES}
        frames = {p: sum(r["phases"][p]["frames"] for r in rows if p in r["phases"]) for p in PHASES}
        lines.append(f"pooled squared {key} error by phase (share of frames): "
                     + ", ".join(f"{p} {100 * share[p]:.0f} % ({frames[p]} frames)" for p in PHASES))
    cop = {p: [r["phases"][p]["CoP_mm"] for r in rows if p in r["phases"] and r["phases"][p]["CoP_mm"] is not None] for p in PHASES}
    lines.append("median over windows of the per-phase CoP error (mm): " + ", ".join(f"{p} {np.median(v):.0f}" for p, v in cop.items() if v))
    lines.append("")
    for res in results:
        z = res["zmp_single_support"]
        c = res["com_offset"]
        lines.append(f"{res['trial']}: single-support ZMP vs plate CoP ({z[next(iter(z))]['frames']} frames): "
                     + "; ".join(f"with the {k} median {f(v['median_mm'], 0)} mm, AP bias {f(v['AP_bias_mm'], 0)}, AP RMS {f(v['AP_rms_mm'], 0)}"
                                 for k, v in z.items())
                     + f".  Plates' CoM relative to the model's: AP {c['AP_mm']:+.0f} mm, ML {c['ML_mm']:+.0f} mm ({c['frames']} frames)")
        h = res["heel_strike_cop"]
        if h["frames"]:
            lines.append(f"{res['trial']}: loading response ({h['frames']} frames), CoP relative to the active sole points' centroid (median): "
                         f"plate AP {h['plate_AP_mm']:+.0f} mm, medial {h['plate_medial_mm']:+.0f} mm; estimate AP {h['estimate_AP_mm']:+.0f}, "
                         f"medial {h['estimate_medial_mm']:+.0f}; the active points reach {h['points_half_width_mm']:.0f} mm either side")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--trials", nargs="*", default=list(C3D_TRIALS),
                    help="names of consistency_study.C3D_TRIALS or paths to other C3D files with plates")
    ap.add_argument("--drop-markers", default="", metavar="M1,M2,...",
                    help="remove these labels from every dynamic trial first (e.g. C7,T10,CLAV,STRN,LSHO,RSHO: the trunk unobserved)")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    drop = tuple(m for m in a.drop_markers.split(",") if m)
    results = [diagnose(n, drop) for n in a.trials]
    text = report(results)
    for res in results:
        for r in res["windows"]:
            r["unfit"] = unfit(r)
    pj = {"all": pooled(results, False), "fit": pooled(results, True)}
    print(text)
    (a.out / "split_diagnosis.md").write_text(text + "\n")
    (a.out / "split_diagnosis.json").write_text(json.dumps({"trials": results, "pooled": pj}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
