"""Where the GRF split's per-foot errors come from, per plate window: phase, contact timing, total wrench, CoP.

Usage::

    python studies/split_diagnosis.py --out DIR [--trials PiG_Motion3_FF gait-pig Vicon_analysis]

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


def diagnose(name):
    """Run the pipeline on one shared C3D trial and diagnose its split against the plates."""
    from gaitopt.frames import STANDARD_GRAVITY
    from gaitopt.grf import detect_contacts
    from gaitopt.gait.events import walking_direction
    from gaitopt.io import read_trial
    from gaitopt.pipeline import _fully_measured, run

    spec = C3D_TRIALS[name]
    trial = read_trial(ROOT / spec["c3d"])
    static = read_trial(ROOT / spec["static"]) if spec["static"] else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run(trial, static=static, grf="both", progress=False)
    est, meas = res.grf_estimated, res.grf_measured
    bw = res.model.total_mass * STANDARD_GRAVITY
    xy = walking_direction(res.model, np.asarray(res.kinematics.q))
    full = _fully_measured(est, meas) & (meas.f_W[:, :, 2].sum(axis=1) > 0.5 * bw)
    return {"trial": name, "windows": window_rows(name, est, meas, xy, bw), "zmp_single_support": zmp_single_support(est, meas, xy, bw),
            "com_offset": com_offset(est, meas, full, xy),
            "heel_strike_cop": heel_strike_cop(est, meas, detect_contacts(res.model, res.kinematics), xy, bw)}


def report(results) -> str:
    """Markdown: the per-window table, the pooled phase shares, the ZMP and CoM-offset lines."""
    f = lambda x, d=1: "n/a" if x is None else f"{x:.{d}f}"
    lines = ["| trial | foot | window (s) | onset / offset (ms) | vertical %BW | AP %BW | CoP mm | "
             + " | ".join(f"{p}: frames, vertical RMSE (mean), AP RMSE (mean), CoP mm (AP/ML)" for p in PHASES[:3]) + " |",
             "|" + "---|" * 10]
    rows = [r for res in results for r in res["windows"]]
    for r in rows:
        cells = []
        for p in PHASES[:3]:
            q = r["phases"].get(p)
            cells.append("-" if q is None else f"{q['frames']}, {f(q['vertical_rmse'])} ({q['vertical_mean']:+.1f}), {f(q['AP_rmse'])} "
                                               f"({q['AP_mean']:+.1f}), {f(q['CoP_mm'], 0)} ({f(q['CoP_AP_mm'], 0)}/{f(q['CoP_ML_mm'], 0)})")
        lines.append(f"| {r['trial']} | {r['side']} | {r['t0']:.2f}-{r['t1']:.2f} | {f(r['onset_ms'], 0)} / {f(r['offset_ms'], 0)} | "
                     f"{f(r['vertical'])} | {f(r['AP'])} | {f(r['CoP_mm'], 0)} | " + " | ".join(cells) + " |")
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
    ap.add_argument("--trials", nargs="*", default=list(C3D_TRIALS))
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    results = [diagnose(n) for n in a.trials]
    text = report(results)
    print(text)
    (a.out / "split_diagnosis.md").write_text(text + "\n")
    (a.out / "split_diagnosis.json").write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
