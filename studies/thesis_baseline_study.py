"""Study: the thesis' closed-form inverse dynamics and plate-free GRF (Manhas 2022), on the shared trials with plates.

Usage::

    python studies/thesis_baseline_study.py --out DIR

Method
------
1. Trials with force plates: OpenSim's ``gait2392_subject01/subject01_walk1`` (TRC + GRF .mot) and the
   C3D walking trials (``c3d/walking/*.c3d``, read with ``gaitopt.io``).  Landmarks (thesis Table 2.1)
   by the marker-set rules of :mod:`gaitopt.baseline.thesis.joint_centres`; the gait2392 marker set has
   no epicondyle/malleolus markers, so subject01's hip, knee and ankle centres come from the fitted
   subject01 model (gaitopt's import of ``subject01_simbody.osim`` posed by OpenSim 4.6's IK,
   ``reference_opensim46/subject01_walk1_ik.mot``; a second row uses gaitopt's own IK of the same setup);
   heel, forefoot and trunk from its markers.
   Trials lacking a landmark the thesis needs are listed with the missing markers and skipped.
2. Segment parameters: Winter (2009) Table 4.1 fractions of the subject's mass (file or model; when the
   file has none, the plates' vertical impulse of one stance per foot / (g T_stride), which gives 72.5 and
   72.3 kg for the two trials whose mass is known, 72.6 and 74 kg) with segment lengths measured from the
   landmarks (median distances); the thesis' own values (73.9 kg subject) as a row.
3. Section 3.1 (2D Newton, both legs, plates) with Fourier-series derivatives (thesis) and with a
   zero-lag Butterworth + spline (option), both at 6 Hz; sections 3.2 (D-H leg without foot) and 3.3
   (with foot) with the closed-form IK and recursive Newton-Euler.  Joint-moment RMS difference to
   OpenSim 4.6's ID (``subject01_walk1_id.sto``), N·m/kg, over the frames both cover.
4. GRF without plates: gait phases from the file's events, else from kinematics (Zeni et al. 2008);
   the 2D 9-DoF Lagrangian with contact multipliers + ZMP (section 3.4) and the 3D CoM + ZMP estimate
   (section 3.5).  Errors against the plates per foot and axis (AP, ML, vertical of the walking
   direction): RMSE in N and % body weight and Pearson r, on the frames where that foot loads a plate.
   Condition number of the 10×10 coefficient matrix per frame; near-singular intervals are those above
   2× the trial's median stance value.
5. Ridge and lasso (eq. 3.102-3.107): leave one trial out across every usable trial with plates: the
   near-singular frames of the held-out trial get GRF_x and GRF_y from a linear model of [q̇, q̈]
   trained on the other trials' near-singular frames (ψ by inner leave-one-trial-out).
6. Joint moments with the plate-free GRF (2D Newton fed with the 3D CoM+ZMP and the corrected
   Lagrangian estimates), against the same reference.

Outputs in DIR: ``summary_moments.csv``, ``summary_grf.csv``, ``conditioning.csv``, ``trials.csv``,
per-trial ``<trial>_series.csv`` and PNG figures (angles, joint moments, GRF estimated vs measured,
condition number).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gaitopt.baseline.thesis import joint_centres as jcm  # noqa: E402
from gaitopt.baseline.thesis.newton_euler3d import leg_inverse_dynamics_3d  # noqa: E402
from gaitopt.baseline.thesis.planar2d import planar_leg_inverse_dynamics  # noqa: E402
from gaitopt.baseline.thesis.regression import apply_correction, fit_grf_regression, near_singular_mask, regression_features  # noqa: E402
from gaitopt.baseline.thesis.segments import scaled_segments, thesis_segments  # noqa: E402
from gaitopt.baseline.thesis.zmp import (  # noqa: E402
    PHASE_DOUBLE,
    com_zmp_grf,
    contacts_from_events,
    contacts_from_kinematics,
    lagrangian_zmp_grf,
    near_singular_intervals,
    segment_coms_3d,
)
from gaitopt.datasets import shared_data_dir  # noqa: E402
from gaitopt.errors import GaitoptError, MissingDataError  # noqa: E402
from gaitopt.frames import STANDARD_GRAVITY  # noqa: E402
from gaitopt.grf.types import ContactLoads  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

S01 = "opensim/gait2392_subject01/"
C3D_DIR = "c3d/walking"
MOMENT_NAMES = ("hip_flexion", "knee_angle", "ankle_angle")
COND_FACTOR = 2.0


# ------------------------------------------------------------------------------ helpers
def rms(a):
    a = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a**2))) if a.size else float("nan")


def pearson(a, b):
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.std(a[ok]) == 0 or np.std(b[ok]) == 0:
        return float("nan")
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


def subset_trial(trial, idx):
    return replace(trial, times=trial.times[idx], p_WM=trial.p_WM[idx], forceplates=())


def plates_to_feet(trial, jc, threshold_n=20.0) -> ContactLoads:
    """Measured per-foot loads: each loaded interval of each plate goes to the foot (heel-forefoot
    midpoint) nearest to its mean CoP (horizontal distance), as most gait software assigns plates."""
    T = trial.n_frames
    f = np.zeros((T, 2, 3))
    m_cop = np.zeros((T, 2, 3))
    tz = np.zeros((T, 2))
    foot = {s: 0.5 * (jc[f"heel_{s}"] + jc[f"forefoot_{s}"]) for s in ("r", "l")}
    log = []
    for pl in trial.forceplates:
        F, P = pl.f_W_resampled, pl.p_WCp_resampled
        loaded = np.nan_to_num(F[:, 2]) > threshold_n
        idx = np.flatnonzero(loaded)
        if idx.size == 0:
            continue
        for run in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
            cop = np.nanmean(P[run, :2], axis=0)
            d = {s: np.nanmean(np.linalg.norm(foot[s][run, :2] - cop, axis=1)) for s in foot}
            d = {s: (v if np.isfinite(v) else np.inf) for s, v in d.items()}
            s = min(d, key=d.get)
            if not np.isfinite(d[s]):
                log.append(f"plate {pl.index} {trial.times[run[0]]:.2f}-{trial.times[run[-1]]:.2f}s: no foot visible, dropped")
                continue
            k = 0 if s == "r" else 1
            f[run, k] += F[run]
            m_cop[run, k] += np.nan_to_num(P[run]) * F[run, 2:3]
            tz[run, k] += np.nan_to_num(pl.free_moment_resampled[run])
            log.append(f"plate {pl.index} {trial.times[run[0]]:.2f}-{trial.times[run[-1]]:.2f}s -> {s} ({d[s]*100:.0f} cm)")
    in_c = f[:, :, 2] > threshold_n
    with np.errstate(invalid="ignore", divide="ignore"):
        cop = m_cop / f[:, :, 2:3]
    cop[~in_c] = np.nan
    f[~in_c] = 0.0
    return ContactLoads(trial.times, ("r", "l"), ("foot_r", "foot_l"), f, cop, tz, in_c, None, "measured", {"assignment": log})


def mass_from_plates(grf, min_stance_s=0.3):
    """Body mass from the vertical impulse of one complete stance of each foot on the plates.

    Over one stride the vertical impulse of the ground equals ``m g T_stride`` (the CoM returns to
    its height), and each foot has one stance per stride, so ``m = (I_r + I_l) / (g T_stride)``.
    ``T_stride`` is the time between two strikes of one foot on the plates, or twice the time
    between the right and left strikes when each foot strikes once (symmetric gait).
    Returns ``(mass_kg, description)`` or ``(None, reason)``.
    """
    t = grf.times
    stances = {}
    for k, s in enumerate(grf.sides):
        c = grf.in_contact[:, k]
        idx = np.flatnonzero(c)
        if idx.size == 0:
            continue
        for run in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
            if run[0] == 0 or run[-1] == len(t) - 1 or t[run[-1]] - t[run[0]] < min_stance_s:
                continue  # incomplete stance
            imp = float(np.trapezoid(grf.f_W[run[0] - 1 : run[-1] + 2, k, 2], t[run[0] - 1 : run[-1] + 2]))
            stances.setdefault(s, []).append((float(t[run[0]]), imp))
    if len(stances) < 2:
        return None, "fewer than two feet with a complete stance on the plates"
    same = [np.diff([st[0] for st in v]) for v in stances.values() if len(v) > 1]
    if same and len(np.concatenate(same)):
        T = float(np.median(np.concatenate(same)))
        how = "stride between two strikes of one foot"
    else:
        T = 2.0 * abs(stances["r"][0][0] - stances["l"][0][0])
        how = "stride = 2 x right-left step (symmetric gait)"
    I = np.mean([st[1] for st in stances["r"]]) + np.mean([st[1] for st in stances["l"]])
    return float(I / (STANDARD_GRAVITY * T)), f"plates: vertical impulse of one stance per foot / (g T_stride), {how}, T = {T:.3f} s"


def measured_lengths(jc, sl):
    def med(a, b):
        d = np.linalg.norm(jc[a][sl] - jc[b][sl], axis=1)
        return float(np.nanmedian(d))

    L = {}
    L["thigh"] = 0.5 * (med("hip_r", "knee_r") + med("hip_l", "knee_l"))
    L["shank"] = 0.5 * (med("knee_r", "ankle_r") + med("knee_l", "ankle_l"))
    L["foot"] = 0.5 * (med("ankle_r", "forefoot_r") + med("ankle_l", "forefoot_l"))
    c = []
    for s in ("r", "l"):
        cen = (jc[f"ankle_{s}"] + jc[f"heel_{s}"] + jc[f"forefoot_{s}"])[sl] / 3.0
        c.append(np.nanmedian(np.linalg.norm(jc[f"ankle_{s}"][sl] - cen, axis=1)))
    L["foot_ankle_to_com"] = float(np.mean(c))
    pel = 0.5 * (jc["hip_r"] + jc["hip_l"])[sl]
    if jc.has("trunk"):
        L["hip_to_shoulder"] = float(np.nanmedian(np.linalg.norm(jc["trunk"][sl] - pel, axis=1)))
    else:
        L["hip_to_shoulder"] = 0.288 / 0.245 * L["thigh"]  # Winter's ratio when no trunk marker
    return L


# ------------------------------------------------------------------------------ loading
def load_subject01(ik_source="opensim"):
    """subject01_walk1 with hip/knee/ankle centres of the scaled gait2392 model posed by OpenSim 4.6's
    reference IK (``ik_source="opensim"``) or by gaitopt's IK run on the same setup (``"gaitopt"``)."""
    from gaitopt.grf import measured_contact_loads
    from gaitopt.io import read_grf_mot, read_storage, read_trc
    from gaitopt.model import load_model

    d = shared_data_dir() / S01
    trial = read_trc(d / "subject01_walk1.trc")
    if ik_source == "opensim":
        model = load_model(d / "subject01_simbody.osim")
        ik = read_storage(d / "reference_opensim46/subject01_walk1_ik.mot")
        times = ik.times
        q = np.zeros((len(ik.times), model.nq))
        for k, n in enumerate(model.coordinate_names):
            v = ik.column(n)
            q[:, k] = np.radians(v) if (model.coordinate_units[k] == "rad" and ik.in_degrees) else v
        desc, name = "OpenSim 4.6 IK (reference_opensim46/subject01_walk1_ik.mot)", "subject01_walk1"
    else:
        from gaitopt.kinematics import solve_ik_setup

        kin, _, model = solve_ik_setup(d / "subject01_Setup_IK.xml")
        times, q = kin.times, kin.q
        desc, name = f"gaitopt IK of subject01_Setup_IK.xml (median marker RMS {1000 * np.nanmedian(kin.marker_rms):.1f} mm)", "subject01_walk1_gaitoptIK"
    idx = np.array([int(np.argmin(np.abs(trial.times - t))) for t in times])
    tr = subset_trial(trial, idx)
    jc = jcm.joint_centres_from_model(model, q, times, trial=tr, fit_description=desc)
    grf = measured_contact_loads(read_grf_mot(d / "subject01_walk1_grf.mot", d / "subject01_walk1_grf.xml"), times=jc.times)
    ref = read_storage(d / "reference_opensim46/subject01_walk1_id.sto")
    return dict(name=name, trial=tr, jc=jc, grf=grf, mass=model.total_mass, mass_src="scaled model", ref=ref,
                jc_src=f"model: gait2392 subject01 posed by {desc}", events=(), loto=ik_source == "opensim")


def read_c3d_trial(path):
    try:
        from gaitopt.io import read_trial
    except ImportError:
        try:
            from gaitopt.io.c3d import read_c3d as read_trial
        except ImportError:
            raise MissingDataError("gaitopt.io has no C3D reader yet (read_trial / read_c3d)") from None
    return read_trial(path)


def load_c3d(path):
    trial = read_c3d_trial(path)
    if not trial.forceplates:
        raise MissingDataError(f"{path.name}: no force plates")
    jc = jcm.joint_centres_from_markers(trial)
    grf = plates_to_feet(trial, jc)
    # check of the Harrington (2007) regression against the file's own hip centres, when both exist
    harr = "n/a"
    try:
        mk = {n.rsplit(":", 1)[-1].upper(): trial.marker(n) for n in trial.marker_names}
        if all(k in mk for k in ("RASI", "LASI", "RPSI", "LPSI")) and "Harrington" not in jc.sources["hip_r"]:
            hr, hl = jcm.harrington_hip_centres(mk["RASI"], mk["LASI"], 0.5 * (mk["RPSI"] + mk["LPSI"]))
            d = np.concatenate([np.linalg.norm(hr - jc["hip_r"], axis=1), np.linalg.norm(hl - jc["hip_l"], axis=1)])
            harr = f"{1000 * np.nanmedian(d):.1f} mm from {jc.sources['hip_r'].split(': ')[-1]}"
    except (MissingDataError, KeyError):
        pass
    mass, src = trial.subject.mass_kg, "file"
    return dict(name=path.stem, trial=trial, jc=jc, grf=grf, mass=mass, mass_src=src, ref=None,
                jc_src="markers: " + "; ".join(f"{k}={v}" for k, v in jc.sources.items() if k.endswith("_r") or k == "trunk"), events=trial.events,
                harrington=harr)


# ------------------------------------------------------------------------------ analysis
def analyse(tr, out: Path, log):
    jc0 = tr["jc"]
    needed = [f"{lm}_{s}" for s in ("r", "l") for lm in jcm.LANDMARKS]
    jc, sl = C.longest_valid_window(jc0, needed)
    grf = tr["grf"]
    t = jc.times
    R_HW = jcm.progression_rotation(0.5 * (jc["hip_r"] + jc["hip_l"])[sl])
    trunk = "markers" if jc.has("trunk") and np.all(np.isfinite(jc["trunk"][sl])) else "vertical"
    # contacts: events, else kinematics (never the plates)
    if tr["events"]:
        contact, csrc = contacts_from_events(t, tr["events"]), "events"
    else:
        jk = replace(jc, times=t[sl], p_WJ=jc.p_WJ[sl])
        contact = np.zeros((len(t), 2), bool)
        contact[sl] = contacts_from_kinematics(jk, R_HW=R_HW)
        csrc = "kinematics (Zeni 2008)"
    # mass
    mass, msrc = tr["mass"], tr["mass_src"]
    m_imp, imp_src = mass_from_plates(grf)
    if not mass:
        if m_imp is None:
            raise MissingDataError(f"{tr['name']}: no subject mass in the file and none from the plates ({imp_src})")
        mass, msrc = m_imp, imp_src
    BW = mass * STANDARD_GRAVITY
    L = measured_lengths(jc, sl)
    seg = scaled_segments(mass, lengths_m=L, table="winter")
    seg_thesis = thesis_segments()
    info = dict(trial=tr["name"], frames=f"{t[sl.start]:.3f}-{t[sl.stop - 1]:.3f} s ({sl.stop - sl.start} frames)",
                mass_kg=round(mass, 2), mass_source=msrc, mass_from_plates_kg=round(m_imp, 2) if m_imp else imp_src, joint_centres=tr["jc_src"], contacts=csrc, trunk=trunk,
                harrington_hip_check=tr.get("harrington", "n/a"),
                plate_assignment=" | ".join(grf.info.get("assignment", [])) if grf.info.get("assignment") else "file (calcn_r/calcn_l)")
    win = np.zeros(len(t), bool)
    win[sl] = True
    agree = []
    for k, s in enumerate(("r", "l")):
        pl = grf.in_contact[:, k] & win
        if pl.any():
            agree.append(f"{s} {100 * np.mean(contact[pl, k]):.0f}%")
    info["contact_on_plate_loaded_frames"] = ", ".join(agree)
    res = dict(name=tr["name"], t=t, sl=sl, R_HW=R_HW, grf=grf, mass=mass, BW=BW, contact=contact, seg=seg, info=info)
    # ---- moments with plates
    mom = {}
    for s in ("r", "l"):
        for meth in ("fourier", "butterworth"):
            r2 = planar_leg_inverse_dynamics(jc, grf, seg, side=s, method=meth, R_HW=R_HW, frames=sl)
            mom[("2D plates " + meth, s)] = r2.tau
            if meth == "fourier":
                res[f"theta2d_{s}"] = r2.theta_measured
                res[f"q2d_{s}"] = r2.q
        r2t = planar_leg_inverse_dynamics(jc, grf, seg_thesis, side=s, method="fourier", R_HW=R_HW, frames=sl)
        mom[("2D plates fourier, thesis segments", s)] = r2t.tau
        for wf, lab in ((False, "3D (3.2, no foot)"), (True, "3D (3.3, foot)")):
            r3 = leg_inverse_dynamics_3d(jc, grf, seg, side=s, with_foot=wf, method="fourier", R_HW=R_HW, frames=sl)
            nm3 = r3.coordinate_names
            mom[(lab + " plates", s)] = np.column_stack(
                [r3.tau[:, nm3.index(f"{n}_{s}")] if f"{n}_{s}" in nm3 else np.full(len(t), np.nan) for n in MOMENT_NAMES])
            if wf:
                res[f"dh_{s}"] = (r3.dh_names, r3.q_measured, r3.q)
                res[f"tau3d_{s}"] = (r3.coordinate_names, r3.tau)
                for kw, lab2 in (({"branch": "continuous"}, "3D (3.3) + continuous IK branch"),
                                 ({"branch": "continuous", "load_point": "cop"}, "3D (3.3) + continuous branch + GRF at CoP")):
                    r3c = leg_inverse_dynamics_3d(jc, grf, seg, side=s, with_foot=True, method="fourier", R_HW=R_HW, frames=sl, **kw)
                    mom[(lab2 + " (not thesis)", s)] = np.column_stack([r3c.tau[:, r3c.coordinate_names.index(f"{n}_{s}")] for n in MOMENT_NAMES])
                    if kw.get("load_point") is None:
                        res[f"dhc_{s}"] = (r3c.dh_names, r3c.q_measured, r3c.q)
    res["moments"] = mom
    # ---- GRF without plates
    est2 = lagrangian_zmp_grf(jc, seg, contact, method="fourier", R_HW=R_HW, frames=sl, trunk=trunk)
    p3, ms = segment_coms_3d(jc, seg, trunk=trunk)
    com = np.einsum("tsk,s->tk", p3, ms) / ms.sum()
    feet = np.stack([0.5 * (jc["heel_r"] + jc["forefoot_r"]), 0.5 * (jc["heel_l"] + jc["forefoot_l"])], axis=1)
    est3 = com_zmp_grf(t, com, ms.sum(), feet, contact, method="fourier", R_HW=R_HW, frames=sl)
    res["est"] = {"2D Lagrangian+ZMP": est2, "3D CoM+ZMP": est3}
    res["singular"] = near_singular_mask(est2, factor=COND_FACTOR)
    res["jc"] = jc
    log(f"  {tr['name']}: window {info['frames']}, mass {mass:.1f} kg ({msrc}), contacts from {csrc}, trunk {trunk}")
    return res


def grf_errors(res, est, label):
    rows = []
    R = res["R_HW"]
    meas_H = res["grf"].f_W @ R.T
    est_H = est.f_W @ R.T
    sl = res["sl"]
    win = np.zeros(len(res["t"]), bool)
    win[sl] = True
    for k, s in enumerate(("r", "l")):
        st = res["grf"].in_contact[:, k] & win & np.all(np.isfinite(est_H[:, k]), axis=1)
        for ax, an in ((0, "AP"), (1, "ML"), (2, "vertical")):
            if an == "ML" and est.source.startswith("thesis-2d"):
                continue  # the sagittal model does not estimate it
            e = est_H[st, k, ax] - meas_H[st, k, ax]
            rows.append([res["name"], label, s, an, int(st.sum()), rms(e), 100 * rms(e) / res["BW"], pearson(est_H[st, k, ax], meas_H[st, k, ax])])
    return rows


def moment_errors(res, ref, label, tau, side):
    rows = []
    t = res["t"]
    for j, n in enumerate(MOMENT_NAMES):
        col = f"{n}_{side}_moment"
        if not ref.has(col):
            continue
        r = np.interp(t, ref.times, ref.column(col), left=np.nan, right=np.nan)
        e = (tau[:, j] - r) / res["mass"]
        ok = np.isfinite(e)
        stance = ok & res["grf"].in_contact[:, 0 if side == "r" else 1]
        rows.append([res["name"], label, f"{n}_{side}", int(ok.sum()), rms(e), rms(e[stance]), rms(r[ok]) / res["mass"], pearson(tau[ok, j], r[ok])])
    return rows


# ------------------------------------------------------------------------------ figures
def figures(res, ref, out: Path):
    t, sl, name = res["t"], res["sl"], res["name"]
    ts = t[sl]
    # angles (thesis Fig. 3.3-3.5 and 3.11-3.14, 3.21-3.22)
    fig, ax = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for s, ls in (("r", "-"), ("l", "--")):
        for j, lab in enumerate(("θ1 thigh", "θ2 shank", "θ3 foot")):
            ax[0].plot(ts, np.degrees(res[f"theta2d_{s}"][sl, j]), ls, color=f"C{j}", lw=0.8, label=f"{lab} {s} (eq. 3.9-3.11)")
            ax[0].plot(ts, np.degrees(res[f"q2d_{s}"][sl, 2 + j]), ls, color=f"C{j}", lw=2, alpha=0.4)
    ax[0].set_ylabel("2D segment angle (deg)")
    ax[0].legend(fontsize=6, ncol=2)
    names, qm, qf = res["dh_r"]
    for j in range(3, len(names)):
        ax[1].plot(ts, np.degrees(qm[sl, j]), color=f"C{j}", lw=0.8, label=names[j])
        ax[1].plot(ts, np.degrees(qf[sl, j]), color=f"C{j}", lw=2, alpha=0.4)
    ax[1].set_ylabel("D-H angles, right (deg)")
    ax[1].set_xlabel("time (s)")
    ax[1].legend(fontsize=6, ncol=3)
    fig.suptitle(f"{name}: angles (thin: closed form, thick: Fourier fit)")
    C.atomic_png(fig, out / f"{name}_angles.png", dpi=110)
    # moments
    fig, ax = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    for c, s in enumerate(("r", "l")):
        for j, n in enumerate(MOMENT_NAMES):
            a = ax[j, c]
            for lab, st in (("2D plates fourier", "-"), ("2D plates butterworth", ":"), ("3D (3.3, foot) plates", "-."), ("2D with 3D CoM+ZMP GRF", "--")):
                if (lab, s) in res["moments"]:
                    a.plot(ts, res["moments"][(lab, s)][sl, j] / res["mass"], st, lw=1, label=lab)
            if ref is not None and ref.has(f"{n}_{s}_moment"):
                a.plot(ref.times, ref.column(f"{n}_{s}_moment") / res["mass"], "k", lw=1.5, label="OpenSim 4.6 ID")
            a.set_xlim(ts[0], ts[-1])
            a.set_ylabel(f"{n}_{s} (N·m/kg)")
    ax[0, 0].legend(fontsize=6)
    fig.suptitle(f"{name}: joint moments")
    C.atomic_png(fig, out / f"{name}_moments.png", dpi=110)
    # GRF
    R = res["R_HW"]
    meas = res["grf"].f_W @ R.T
    fig, ax = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    for c, s in enumerate(("r", "l")):
        for j, an in enumerate(("AP", "ML", "vertical")):
            a = ax[j, c]
            a.plot(ts, meas[sl, c, j], "k", lw=1.5, label="plates")
            for lab, e in res["est"].items():
                a.plot(ts, (e.f_W @ R.T)[sl, c, j], lw=1, label=lab)
            for lab, e in res.get("corrected", {}).items():
                a.plot(ts, (e.f_W @ R.T)[sl, c, j], lw=1, ls="--", label=lab)
            a.set_ylabel(f"GRF {an} {s} (N)")
            if j == 0:
                a.set_ylim(-0.6 * res["BW"], 0.6 * res["BW"])
            elif j == 2:
                a.set_ylim(-0.2 * res["BW"], 1.6 * res["BW"])
    ax[0, 0].legend(fontsize=6)
    fig.suptitle(f"{name}: GRF estimated without plates vs measured")
    C.atomic_png(fig, out / f"{name}_grf.png", dpi=110)
    # conditioning
    e2 = res["est"]["2D Lagrangian+ZMP"]
    fig, ax = plt.subplots(figsize=(9, 3.5))
    ax.semilogy(ts, e2.info["cond"][sl], "k", lw=1)
    ph = e2.info["phase"][sl]
    ax.fill_between(ts, 1, 1e6, where=ph == PHASE_DOUBLE, color="C1", alpha=0.2, label="double stance")
    ax.fill_between(ts, 1, 1e6, where=res["singular"][sl], color="C3", alpha=0.3, label=f"near-singular (> {COND_FACTOR:g}× median)")
    ax.set_ylim(np.nanmin(e2.info["cond"]) / 2, np.nanmax(e2.info["cond"]) * 2)
    ax.set_ylabel("cond(A), 10×10")
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=7)
    C.atomic_png(fig, out / f"{name}_conditioning.png", dpi=110)


def series_csv(res, ref, out: Path):
    t, sl = res["t"], res["sl"]
    cols, data = ["time_s"], [t[sl]]
    for (lab, s), tau in res["moments"].items():
        for j, n in enumerate(MOMENT_NAMES):
            cols.append(f"{lab} {n}_{s} (N·m)")
            data.append(tau[sl, j])
    if ref is not None:
        for s in ("r", "l"):
            for n in MOMENT_NAMES:
                cols.append(f"OpenSim {n}_{s} (N·m)")
                data.append(np.interp(t[sl], ref.times, ref.column(f"{n}_{s}_moment"), left=np.nan, right=np.nan))
    R = res["R_HW"]
    srcs = {"plates": res["grf"], **res["est"], **res.get("corrected", {})}
    for lab, e in srcs.items():
        fH = e.f_W @ R.T
        for c, s in enumerate(("r", "l")):
            for j, an in enumerate(("AP", "ML", "vert")):
                cols.append(f"GRF {lab} {s} {an} (N)")
                data.append(fH[sl, c, j])
    cols += ["cond", "phase", "near_singular"]
    e2 = res["est"]["2D Lagrangian+ZMP"]
    data += [e2.info["cond"][sl], e2.info["phase"][sl], res["singular"][sl].astype(int)]
    C.atomic_csv(out / f"{res['name']}_series.csv", cols, zip(*data))


# ------------------------------------------------------------------------------ main
def load_and_analyse(out: Path, log):
    """Steps 1-4 per trial (:func:`analyse`); returns ``(trials, skipped)``."""
    trials, skipped = [], []
    loaders = [("subject01_walk1", load_subject01), ("subject01_walk1_gaitoptIK", lambda: load_subject01("gaitopt"))]
    cdir = shared_data_dir() / C3D_DIR
    for p in sorted(cdir.glob("*.c3d")):
        loaders.append((p.stem, lambda p=p: load_c3d(p)))
    for name, fn in loaders:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                tr = fn()
                trials.append(analyse(tr, out, log))
                trials[-1]["ref"] = tr["ref"]
                trials[-1]["loto"] = tr.get("loto", True)
        except GaitoptError as e:
            skipped.append((name, str(e)))
            log(f"  {name}: skipped: {e}")
    return trials, skipped


def loto_corrections(trials: list, log) -> None:
    """Step 5: leave-one-trial-out ridge / lasso on the near-singular frames; fills ``res["corrected"]``."""
    Xs, Y, G = [], [], []
    for gi, res in enumerate(trials):
        if not res["loto"]:
            continue  # the same walk as another entry: not an independent trial
        e2 = res["est"]["2D Lagrangian+ZMP"]
        R = res["R_HW"]
        mH = res["grf"].f_W @ R.T
        for k, s in enumerate(("r", "l")):
            rows = res["singular"] & res["grf"].in_contact[:, k] & e2.in_contact[:, k]
            Xs.append(regression_features(e2, s)[rows])
            Y.append(mH[rows, k][:, [0, 2]])
            G.append(np.full(rows.sum(), gi))
    Xs, Y, G = np.concatenate(Xs), np.concatenate(Y), np.concatenate(G)
    for gi, res in enumerate(trials):
        res["corrected"] = {}
        if not res["loto"]:
            continue  # its walk is in the pool under another entry: a held-out test would leak
        tr_rows = G != gi
        n_other = len({int(g) for g in G[tr_rows]})
        if n_other < 1 or tr_rows.sum() < Xs.shape[1] + 1:
            log(f"  ridge/lasso: not run for {res['name']}: {tr_rows.sum()} training rows from {n_other} other trial(s)")
            continue
        for kind in ("ridge", "lasso"):
            models = {ax: fit_grf_regression(Xs[tr_rows], Y[tr_rows, c], kind=kind, groups=G[tr_rows]) for c, ax in enumerate(("x", "z"))}
            res["corrected"][f"2D Lagrangian+ZMP + {kind} (LOTO)"] = apply_correction(res["est"]["2D Lagrangian+ZMP"], models, res["singular"])


def plate_free_moments(trials: list) -> None:
    """Step 6: 2D Newton joint moments fed with the plate-free GRF; added to ``res["moments"]``."""
    for res in trials:
        jc = res["jc"]
        for lab, e in (("2D with 3D CoM+ZMP GRF", res["est"]["3D CoM+ZMP"]), ("2D with 2D Lagrangian+ridge GRF", res["corrected"].get("2D Lagrangian+ZMP + ridge (LOTO)"))):
            if e is None:
                continue
            for s in ("r", "l"):
                r2 = planar_leg_inverse_dynamics(jc, e, res["seg"], side=s, method="fourier", R_HW=res["R_HW"], frames=res["sl"])
                res["moments"][(lab, s)] = r2.tau


def conditioning_rows(res: dict) -> list:
    """Condition-number rows of one trial: per gait phase, near-singular and corrected intervals."""
    crows = []
    e2 = res["est"]["2D Lagrangian+ZMP"]
    cond, ph = e2.info["cond"], e2.info["phase"]
    med = float(np.nanmedian(cond))
    for code, pn in ((1, "single R"), (2, "single L"), (3, "double")):
        c = cond[ph == code]
        c = c[np.isfinite(c)]
        if c.size:
            crows.append([res["name"], "phase", pn, int(c.size), float(np.median(c)), float(np.max(c)), ""])
    for a, b, cm in near_singular_intervals(res["t"], cond, COND_FACTOR * med):
        crows.append([res["name"], f"cond > {COND_FACTOR:g}x median ({COND_FACTOR * med:.0f})", f"{a:.3f}-{b:.3f} s", "", "", cm, ""])
    mcond = np.where(res["singular"], cond, 0.0)
    for a, b, cm in near_singular_intervals(res["t"], mcond, 0.5):
        crows.append([res["name"], "corrected (near-singular or outside friction cone)", f"{a:.3f}-{b:.3f} s", "", "", cm, ""])
    return crows


def write_tables(trials: list, skipped: list, out: Path):
    """The CSV tables (moments, GRF, conditioning, trials, skipped) and each trial's figures and series; returns the rows."""
    mrows, grows, crows = [], [], []
    for res in trials:
        ref = res["ref"]
        if ref is not None:
            for (lab, s), tau in res["moments"].items():
                mrows += moment_errors(res, ref, lab, tau, s)
        for lab, e in {**res["est"], **res["corrected"]}.items():
            grows += grf_errors(res, e, lab)
        crows += conditioning_rows(res)
        figures(res, ref, out)
        series_csv(res, ref, out)
    C.atomic_csv(out / "summary_moments.csv", ["trial", "method", "coordinate", "frames", "rms_diff_Nm_per_kg", "rms_diff_stance_Nm_per_kg", "ref_rms_Nm_per_kg", "pearson_r"], mrows)
    C.atomic_csv(out / "summary_grf.csv", ["trial", "method", "foot", "axis", "stance_frames", "rmse_N", "rmse_pct_BW", "pearson_r"], grows)
    C.atomic_csv(out / "conditioning.csv", ["trial", "kind", "what", "frames", "median_cond", "max_cond", "note"], crows)
    C.atomic_csv(out / "trials.csv", list(trials[0]["info"].keys()), [list(r["info"].values()) for r in trials])
    C.atomic_csv(out / "skipped.csv", ["trial", "reason"], skipped)
    return mrows, grows, crows


def log_moment_table(log, mrows: list) -> None:
    """Console/report: joint-moment RMS difference to OpenSim's ID per trial and method."""
    log("\nJoint-moment RMS difference to OpenSim 4.6 ID, N·m/kg, all frames of the window (stance-only in summary_moments.csv)")
    coords = [f"{n}_{s}" for s in ("r", "l") for n in MOMENT_NAMES]
    log(f"  {'trial':26s} {'method':58s} " + " ".join(f"{c:>13s}" for c in coords))
    keyed = {(r[0], r[1], r[2]): r for r in mrows}
    for tname in dict.fromkeys(r[0] for r in mrows):
        for meth in dict.fromkeys(r[1] for r in mrows if r[0] == tname):
            vals = [keyed.get((tname, meth, c)) for c in coords]
            log(f"  {tname:26s} {meth:58s} " + " ".join(f"{v[4]:13.3f}" if v and np.isfinite(v[4]) else f"{'-':>13s}" for v in vals))
    first = {}
    for r in mrows:
        first.setdefault(r[2], r[6])
    log("  (RMS of the reference itself: " + ", ".join(f"{c} {v:.3f}" for c, v in first.items()) + ")")


def log_grf_table(log, grows: list) -> None:
    """Console/report: GRF error against the plates per trial, method, foot and axis."""
    log("\nGRF error vs plates on each foot's plate-loaded frames: RMSE %BW (Pearson r)")
    heads = [f"{s} {a}" for s in ("r", "l") for a in ("AP", "ML", "vertical")]
    log(f"  {'trial':26s} {'method':44s} " + " ".join(f"{h:>15s}" for h in heads))
    gk = {(r[0], r[1], r[2], r[3]): r for r in grows}
    for tname in dict.fromkeys(r[0] for r in grows):
        for meth in dict.fromkeys(r[1] for r in grows if r[0] == tname):
            cells = []
            for h in heads:
                sd, ax = h.split()
                r = gk.get((tname, meth, sd, ax))
                cells.append(f"{r[6]:6.1f} ({r[7]:+.2f})" if r else f"{'-':>15s}")
            log(f"  {tname:26s} {meth:44s} " + " ".join(f"{c:>15s}" for c in cells))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    args = ap.parse_args(argv)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    if shared_data_dir() is None:
        print("shared data not found (set GAITOPT_SHARED_DATA)")
        return 2
    lines = []

    def log(msg):
        print(msg)
        lines.append(msg)

    log("Thesis baseline study (Manhas 2022, closed-form ID and plate-free GRF)")
    trials, skipped = load_and_analyse(out, log)
    if not trials:
        log("no usable trial")
        return 1
    loto_corrections(trials, log)
    plate_free_moments(trials)
    mrows, grows, crows = write_tables(trials, skipped, out)
    log_moment_table(log, mrows)
    log_grf_table(log, grows)
    log("\nCondition number of the 2D Lagrangian coefficient matrix")
    for r in crows:
        log("  " + "  ".join(str(x if not isinstance(x, float) else f"{x:.0f}") for x in r[:6]))
    for name, why in skipped:
        log(f"skipped {name}: {why}")
    log(f"\nwall time {time.perf_counter() - t_start:.1f} s")
    C.atomic_text(out / "report.txt", "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
