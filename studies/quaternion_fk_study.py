"""Study: quaternion forward kinematics of the lower limbs (González-Islas et al. 2020), reproduced and measured.

Usage::

    python studies/quaternion_fk_study.py --out DIR [--speed-samples 1000000] [--drake-samples 20000]

Method
------
1. Segment lengths ``l1 … l4`` (pelvis half-width, femur, tibia, foot) from the joint locations of the
   scaled gait2392 subject01 model; the 8 PHAK angles (``pelvis_rotation``, ``pelvis_list``,
   ``hip_flexion``, ``knee_angle``, ``ankle_angle`` per side) from the gait2392 motions ``normal``,
   ``crouch1`` (mild crouch) and ``crouch4`` (severe crouch), as the document does (its Table 3).
2. PHAK positions by quaternions (eq. 16–17) with the document's straight segments; stick figures in
   the sagittal, frontal and transverse planes at 0, 20 … 100 % of the cycle (its Figures 5–7),
   sagittal traces of hip, knee, ankle and toe per side (Figures 8–9), right–left distances of knees,
   ankles and toes (eq. 18–20, Figure 10). PNG + CSV of every plotted number.
3. Equivalence: HAK geometric vs D-H vs quaternion; PHAK quaternion vs D-H vs Drake (the SDF
   ``models/phak8.sdf`` chain), on the motions and on random angles.
4. The 8-DoF vs 23-DoF claim: joint centres (child-body origins of hip, knee, ankle, MTP joints) of
   the full gait2392 model driven by every coordinate of the same motion file, with the pelvis
   translation removed; compared with (a) the document's PHAK and (b) PHAK with gait2392's exact
   8-DoF geometry (which isolates the effect of the 15 missing DoF), both with a common origin.
   The full model is gaitopt's OpenSim import (``gaitopt.model.load_model``); OpenSim 4.6 itself,
   when its python is available, is a cross-check.
5. The computational-cost claim: samples/s of quaternion, D-H matrices (both vectorised numpy, the
   same chunks) and Drake FK (one ``SetPositions`` + frame poses per sample, measured on a subset
   and extrapolated) for 10⁶ PHAK samples, interleaved chunk by chunk, printed as ratios from one run.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gaitopt.baseline import hak, phak  # noqa: E402
from gaitopt.datasets import shared_file  # noqa: E402
from gaitopt.numfmt import same_numbers  # noqa: E402
from gaitopt.frames import R_OW  # noqa: E402
from gaitopt.io.opensim import read_storage  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OSIM_REL = "opensim/gait2392_subject01/subject01_simbody.osim"
MOTIONS = (("normal", "N", "normal"), ("crouch1", "MC", "mild crouch"), ("crouch4", "SC", "severe crouch"))
PERCENTS = (0, 20, 40, 60, 80, 100)
JOINTS = ("hip", "knee", "ankle", "toe")
FULL_BODIES = {"pelvis": "pelvis", "hip": "femur", "knee": "tibia", "ankle": "talus", "toe": "toes"}
COLORS = {"N": "tab:green", "MC": "tab:orange", "SC": "tab:red"}


# ----------------------------------------------------------------------------- small utilities
def percent_indices(times: np.ndarray) -> list[int]:
    frac = (times - times[0]) / (times[-1] - times[0])
    return [int(np.argmin(np.abs(frac - p / 100))) for p in PERCENTS]


def centred(p_OJ: np.ndarray) -> np.ndarray:
    """Positions (T, 2, 5, 3) moved to the hip-midpoint origin (the document's Σ0)."""
    mid = 0.5 * (p_OJ[:, 0, 1] + p_OJ[:, 1, 1])
    return p_OJ - mid[:, None, None, :]


# ----------------------------------------------------------------------------- the full model
def full_model_coordinates(st, names, units):
    """(T, nq) coordinates of the full model from a motion table (rad/m), pelvis translation zero."""
    q = np.zeros((len(st.times), len(names)))
    for k, (n, u) in enumerate(zip(names, units)):
        if n in ("pelvis_tx", "pelvis_ty", "pelvis_tz") or n not in st.labels:
            continue
        v = st.column(n)
        q[:, k] = np.deg2rad(v) if (st.in_degrees and u == "rad") else v
    return q


def full_model_gaitopt(osim: Path, storages: dict):
    """Joint centres of gaitopt's imported full model, frame O, pelvis origin removed; or (None, why)."""
    try:
        from gaitopt.model import load_model
    except ImportError:
        return None, "gaitopt.model.load_model (the OpenSim-import issue) is not in the tree yet"
    model = load_model(osim)
    bodies = [f"{FULL_BODIES[p]}_{s}" if p != "pelvis" else "pelvis" for s in ("r", "l") for p in phak.PHAK_POINTS]
    out = {}
    for key, st in storages.items():
        q = full_model_coordinates(st, model.coordinate_names, model.coordinate_units)
        p_W = model.points_positions(q, bodies, np.zeros((len(bodies), 3)))
        p_O = p_W @ R_OW.T
        p_O = p_O - p_O[:, :1]
        out[key] = p_O.reshape(len(q), 2, 5, 3)
    return out, f"gaitopt.model.load_model({osim.name}) (Drake), all {model.nq} coordinates"


_OSIM_SCRIPT = r"""
import json, sys
import numpy as np
import opensim as osim
osim.Logger.setLevelString("error")
m = osim.Model(sys.argv[1]); s = m.initSystem()
cs = m.getCoordinateSet()
job = json.loads(sys.stdin.read())
res = {}
for key, mot in job["motions"].items():
    rows = []
    for row in mot["data"]:
        for i in range(cs.getSize()):
            cs.get(i).setValue(s, 0.0, False)
        for name, v in zip(mot["labels"], row):
            if name in ("pelvis_tx", "pelvis_ty", "pelvis_tz") or not cs.contains(name):
                continue
            c = cs.get(name)
            rot = c.getMotionType() == osim.Coordinate.Rotational
            c.setValue(s, np.deg2rad(v) if (rot and mot["in_degrees"]) else v, False)
        m.realizePosition(s)
        pts = []
        for b in job["bodies"]:
            p = m.getBodySet().get(b).getPositionInGround(s)
            pts.append([p.get(0), p.get(1), p.get(2)])
        rows.append(pts)
    res[key] = rows
print(json.dumps(res))
"""


def full_model_opensim(osim: Path, storages: dict):
    """Joint centres from OpenSim 4.6 itself (separate python), frame O; or (None, why)."""
    py = C.OPENSIM_PYTHON
    if not Path(py).exists():
        return None, "OpenSim python not found (set GAITOPT_OPENSIM_PYTHON)"
    bodies = [f"{FULL_BODIES[p]}_{s}" if p != "pelvis" else "pelvis" for s in ("r", "l") for p in phak.PHAK_POINTS]
    job = {
        "bodies": bodies,
        "motions": {k: {"labels": list(st.labels), "data": st.data.tolist(), "in_degrees": st.in_degrees} for k, st in storages.items()},
    }
    try:
        r = subprocess.run([py, "-c", _OSIM_SCRIPT, str(osim)], input=json.dumps(job), capture_output=True, text=True, timeout=300)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return None, f"OpenSim run failed: {exc}"
    if r.returncode != 0:
        return None, "OpenSim run failed: " + r.stderr.strip().splitlines()[-1] if r.stderr.strip() else "OpenSim run failed"
    res = json.loads(r.stdout.strip().splitlines()[-1])
    out = {}
    for k, rows in res.items():
        a = np.array(rows)
        a = a - a[:, :1]
        out[k] = a.reshape(len(a), 2, 5, 3)
    return out, f"OpenSim 4.6 ({py}), all coordinates"


def restrict(st, keep):
    """A copy of a motion table with only the columns in ``keep``."""
    from gaitopt.io.opensim import Storage

    cols = [i for i, l in enumerate(st.labels) if l in keep]
    return Storage(times=st.times, labels=tuple(st.labels[i] for i in cols), data=st.data[:, cols], in_degrees=st.in_degrees, name=st.name)


def distance_stats(p_a: np.ndarray, p_b: np.ndarray) -> dict:
    """Per joint (pooled over both sides): RMS and max of |p_a − p_b|, mm."""
    d = np.linalg.norm(p_a - p_b, axis=-1) * 1000.0  # (T, 2, 5)
    out = {}
    for j in JOINTS:
        k = phak.PHAK_POINTS.index(j)
        x = d[:, :, k].ravel()
        out[j] = {"rms_mm": float(np.sqrt(np.mean(x**2))), "max_mm": float(np.max(x))}
    return out


# ----------------------------------------------------------------------------- plots
def plot_stick_figures(out: Path, pos: dict, full: dict | None, idx: dict) -> list[list]:
    """Figures 5–7: the three planes, rows = gaits, columns = % of cycle. Returns CSV rows."""
    planes = {
        "sagittal": (0, 1, "x forward [m]", "y up [m]", 5),
        "frontal": (2, 1, "z right [m]", "y up [m]", 6),
        "transverse": (2, 0, "z right [m]", "x forward [m]", 7),
    }
    rows = []
    for key, _, _ in MOTIONS:
        for pct, t in zip(PERCENTS, idx[key]):
            for s, side in enumerate(("r", "l")):
                for k, pname in enumerate(phak.PHAK_POINTS):
                    p = pos[key][t, s, k]
                    f = full[key][t, s, k] if full is not None else (np.nan,) * 3
                    rows.append([key, pct, t, side, pname, *p, *f])
    for plane, (h, v, hl, vl, fign) in planes.items():
        fig, axes = plt.subplots(len(MOTIONS), len(PERCENTS), figsize=(2.3 * len(PERCENTS), 2.6 * len(MOTIONS)), sharex=True, sharey=True)
        for r, (key, short, long) in enumerate(MOTIONS):
            for c, (pct, t) in enumerate(zip(PERCENTS, idx[key])):
                ax = axes[r, c]
                for s, color in ((0, "tab:red"), (1, "tab:blue")):
                    if full is not None:
                        fp = full[key][t, s]
                        ax.plot(fp[1:, h], fp[1:, v], "-", color="0.6", lw=2.5, zorder=1)
                        if s == 0:
                            hh = full[key][t, :, 1]
                            ax.plot(hh[:, h], hh[:, v], "-", color="0.6", lw=2.5, zorder=1)
                    p = pos[key][t, s]
                    ax.plot(p[:, h], p[:, v], "o-", color=color, ms=2.5, lw=1.2, zorder=2)
                ax.set_aspect("equal")
                ax.grid(alpha=0.3)
                if r == 0:
                    ax.set_title(f"{pct} %")
                if c == 0:
                    ax.set_ylabel(f"{short}\n{vl}")
                if r == len(MOTIONS) - 1:
                    ax.set_xlabel(hl)
        note = " (grey: full 23-DoF gait2392)" if full is not None else ""
        fig.suptitle(f"Figure {fign}: {plane} plane, PHAK quaternion FK (red right, blue left){note}")
        fig.tight_layout()
        C.atomic_png(fig, out / f"fig{fign}_stick_{plane}.png", dpi=110)
    C.atomic_csv(
        out / "fig5-7_stick_figures.csv",
        ["motion", "percent", "sample", "side", "point", "x_O", "y_O", "z_O", "full_x_O", "full_y_O", "full_z_O"],
        rows,
        float_format=".9g",
    )
    return rows


def plot_traces(out: Path, pos: dict, times: dict) -> None:
    """Figures 8–9: sagittal (x, y) traces of hip, knee, ankle, toe per side."""
    rows = []
    for s, side, fign in ((0, "right", 8), (1, "left", 9)):
        fig, axes = plt.subplots(1, 4, figsize=(14, 3.8))
        for a, j in enumerate(JOINTS):
            k = phak.PHAK_POINTS.index(j)
            ax = axes[a]
            for key, short, _ in MOTIONS:
                p = pos[key][:, s, k]
                ax.plot(p[:, 0], p[:, 1], "-", color=COLORS[short], label=short)
                ax.plot(p[0, 0], p[0, 1], "o", color=COLORS[short], ms=3)
                for t in range(len(p)):
                    rows.append([side, j, key, 100 * times[key][t], p[t, 0], p[t, 1]])
            ax.set_title(f"{'abcd'[a]}) {j}")
            ax.set_xlabel("x forward [m]")
            ax.set_ylabel("y up [m]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        fig.suptitle(f"Figure {fign}: {side} joint positions in the sagittal plane (origin: hip midpoint Σ0)")
        fig.tight_layout()
        C.atomic_png(fig, out / f"fig{fign}_sagittal_{side}.png", dpi=110)
    C.atomic_csv(out / "fig8-9_sagittal_traces.csv", ["side", "point", "motion", "percent", "x_O", "y_O"], rows, float_format=".9g")


def plot_distances(out: Path, dist: dict, times: dict) -> None:
    """Figure 10: knee, ankle, toe right–left distances."""
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    rows = []
    for a, j in enumerate(("knee", "ankle", "toe")):
        ax = axes[a]
        for key, short, _ in MOTIONS:
            ax.plot(100 * times[key], getattr(dist[key], j), color=COLORS[short], label=short)
        ax.set_title(f"{'abc'[a]}) {j}s (eq. {18 + a})")
        ax.set_xlabel("gait cycle [%]")
        ax.set_ylabel("distance [m]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for key, _, _ in MOTIONS:
        d = dist[key]
        for t in range(len(times[key])):
            rows.append([key, 100 * times[key][t], d.hip[t], d.knee[t], d.ankle[t], d.toe[t]])
    fig.suptitle("Figure 10: right–left Euclidean distances")
    fig.tight_layout()
    C.atomic_png(fig, out / "fig10_distances.png", dpi=110)
    C.atomic_csv(out / "fig10_distances.csv", ["motion", "percent", "hip_m", "knee_m", "ankle_m", "toe_m"], rows, float_format=".9g")


# ----------------------------------------------------------------------------- speed
def benchmark(lengths, n: int, n_drake: int, chunk: int = 100_000, seed: int = 0) -> dict:
    """Samples/s of the three FK methods, interleaved chunk by chunk so machine load hits all alike.

    The n samples are split into chunks; for each chunk the quaternion and D-H methods process the
    whole chunk and Drake an equal share of ``n_drake`` samples, one after the other. Totals give
    the rates; ``best_samples_per_s`` is the fastest chunk (least disturbed by other processes).
    """
    rng = np.random.default_rng(seed)
    A = rng.uniform(-np.pi, np.pi, (n, 8))
    g = phak.PhakGeometry.from_lengths(lengths)
    model = phak.PhakDrakeModel(REPO / "models" / "phak8.sdf")
    fns = {
        "quaternion": lambda a: phak.phak_quaternion(a, g),
        "dh": lambda a: phak.phak_denavit_hartenberg(a, lengths),
        "drake": model.positions,
    }
    for fn in fns.values():  # warm-up
        fn(A[:200])
    starts = list(range(0, n, chunk))
    per_drake = max(1, min(n_drake, n) // len(starts))
    times = {k: [] for k in fns}
    counts = {k: [] for k in fns}
    for s0 in starts:
        for name, fn in fns.items():
            a = A[s0 : s0 + (per_drake if name == "drake" else chunk)]
            t0 = time.perf_counter()
            fn(a)
            times[name].append(time.perf_counter() - t0)
            counts[name].append(len(a))
    res = {}
    for name in fns:
        sec, cnt = float(np.sum(times[name])), int(np.sum(counts[name]))
        res[name] = {
            "samples": cnt,
            "seconds": sec,
            "samples_per_s": cnt / sec,
            "best_samples_per_s": float(np.max(np.array(counts[name]) / np.array(times[name]))),
        }
    res["drake"]["extrapolated_seconds"] = res["drake"]["seconds"] * n / res["drake"]["samples"]
    return res


# ----------------------------------------------------------------------------- main
def load_inputs():
    """Segment lengths, document and gait2392 geometries and the three motions; ``None`` without the shared data."""
    osim = shared_file(OSIM_REL)
    if osim is None:
        print(f"shared data file {OSIM_REL} not found (set GAITOPT_SHARED_DATA)", file=sys.stderr)
        return None
    storages, angles, times = {}, {}, {}
    for key, _, _ in MOTIONS:
        p = shared_file(f"opensim/gait2392_motions/{key}.mot")
        if p is None:
            print(f"motion {key}.mot not found in the shared data", file=sys.stderr)
            return None
        st = read_storage(p)
        storages[key] = st
        angles[key] = phak.phak_angles_from_storage(st)
        times[key] = (st.times - st.times[0]) / (st.times[-1] - st.times[0])
    lengths = phak.segment_lengths_from_osim(osim)
    return {"osim": osim, "lengths": lengths, "g_doc": phak.PhakGeometry.from_lengths(lengths), "g_ex": phak.PhakGeometry.gait2392(osim),
            "storages": storages, "angles": angles, "times": times}


def equivalence_table(out: Path, angles: dict, lengths, g_doc) -> dict:
    """Step 3: HAK geometric vs D-H vs quaternion, PHAK quaternion vs D-H vs Drake; ``equivalence_max_abs_m.csv``."""
    rng = np.random.default_rng(42)
    A_rand = rng.uniform(-np.pi, np.pi, (2000, 8))
    sets = dict(angles)
    sets["random (2000, ±π)"] = A_rand
    drake = phak.PhakDrakeModel(REPO / "models" / "phak8.sdf")
    sdf_current = same_numbers((REPO / "models" / "phak8.sdf").read_text(), phak.phak_sdf(lengths))[0]  # by value, not text
    C.atomic_text(out / "phak8.sdf", phak.phak_sdf(lengths))
    L3 = lengths.as_array()[1:]
    equiv = []
    for name, A in sets.items():
        q = phak.phak_quaternion(A, g_doc).p_OJ
        dh = phak.phak_denavit_hartenberg(A, lengths).p_OJ
        dr = drake.positions(A).p_OJ
        hq = np.concatenate([hak.hak_quaternion(A[:, c], L3) for c in (slice(2, 5), slice(5, 8))])
        hg = np.concatenate([hak.hak_geometric(A[:, c], L3) for c in (slice(2, 5), slice(5, 8))])
        hd = np.concatenate([hak.hak_denavit_hartenberg(A[:, c], L3) for c in (slice(2, 5), slice(5, 8))])
        equiv.append(
            {
                "angles": name,
                "samples": len(A),
                "HAK quaternion − geometric": float(np.max(np.abs(hq - hg))),
                "HAK D-H − geometric": float(np.max(np.abs(hd - hg))),
                "PHAK quaternion − D-H": float(np.max(np.abs(q - dh))),
                "PHAK quaternion − Drake": float(np.max(np.abs(q - dr))),
                "PHAK D-H − Drake": float(np.max(np.abs(dh - dr))),
            }
        )
    equiv_cols = [c for c in equiv[0] if c not in ("angles", "samples")]
    worst = max(r[c] for r in equiv for c in equiv_cols)
    C.atomic_csv(out / "equivalence_max_abs_m.csv", ["angles", "samples"] + equiv_cols, [[r["angles"], r["samples"]] + [r[c] for c in equiv_cols] for r in equiv], float_format=".9g")
    return {"rows": equiv, "cols": equiv_cols, "worst": worst, "sdf_current": sdf_current}


OMITTED_GROUPS = {
    "pelvis_tilt": ("pelvis_tilt",),
    "hip_adduction_r/l": ("hip_adduction_r", "hip_adduction_l"),
    "hip_rotation_r/l": ("hip_rotation_r", "hip_rotation_l"),
    "lumbar (3)": ("lumbar_bending", "lumbar_rotation", "lumbar_extension"),
}
"""The groups of coordinates PHAK omits, added one at a time to the 8 in step 4 (which omitted coordinates make the gap)."""


def full_model_table(out: Path, osim, storages: dict, pos: dict, pos_ex: dict, pos_docorder: dict) -> dict:
    """Step 4: the 8-DoF vs 23-DoF comparison per joint centre; ``phak_vs_full_model_mm.csv`` when a full model is available."""
    full_g, full_g_src = full_model_gaitopt(osim, storages)
    full_o, full_o_src = full_model_opensim(osim, storages)
    full = full_g if full_g is not None else full_o
    approx_rows, approx = [], {}

    def add(cname, key, a, b):
        stats = distance_stats(a, b)
        approx.setdefault(cname, {})[key] = stats
        approx_rows.append([cname, key] + [stats[j][m] for j in JOINTS for m in ("rms_mm", "max_mm")])

    if full is not None:
        for key, short, _ in MOTIONS:
            comps = {
                "document PHAK vs 23-DoF (hip-midpoint origin)": (centred(pos[key]), centred(full[key])),
                "gait2392-geometry PHAK (8 DoF) vs 23-DoF": (pos_ex[key], full[key]),
                "document PHAK vs gait2392-geometry PHAK (hip-midpoint origin)": (centred(pos[key]), centred(pos_ex[key])),
                "pelvis order: eq. (16) as printed vs OpenSim order": (pos_docorder[key], pos[key]),
            }
            if full_g is not None and full_o is not None:
                comps["gaitopt import vs OpenSim 4.6 (23 DoF)"] = (full_g[key], full_o[key])
            for cname, (a, b) in comps.items():
                add(cname, key, a, b)
        # which omitted coordinates make the gap: the full model with the 8 PHAK coordinates plus one group
        sub = {}
        for key, _, _ in MOTIONS:
            for gname, cols in OMITTED_GROUPS.items():
                sub[f"{key}|{gname}"] = restrict(storages[key], phak.PHAK_COORDINATES + cols)
        part = full_model_gaitopt(osim, sub)[0] if full_g is not None else full_model_opensim(osim, sub)[0]
        for gname in OMITTED_GROUPS:
            for key, _, _ in MOTIONS:
                add(f"8 DoF + {gname} vs 8 DoF (full model)", key, part[f"{key}|{gname}"], pos_ex[key])
        C.atomic_csv(
            out / "phak_vs_full_model_mm.csv",
            ["comparison", "motion"] + [f"{j}_{m}" for j in JOINTS for m in ("rms_mm", "max_mm")],
            approx_rows,
            float_format=".9g",
        )
    full_src = full_g_src if full_g is not None else (full_o_src if full_o is not None else None)
    return {"approx": approx, "full": full, "full_src": full_src, "full_g": full_g, "full_g_src": full_g_src, "full_o_src": full_o_src}


def figures(out: Path, storages: dict, pos: dict, full, dist: dict, times: dict) -> None:
    """Step 2: stick figures (Figures 5–7), sagittal traces (8–9), right–left distances (10)."""
    idx = {k: percent_indices(storages[k].times) for k in storages}
    plot_stick_figures(out, {k: centred(p) for k, p in pos.items()}, None if full is None else {k: centred(f) for k, f in full.items()}, idx)
    plot_traces(out, pos, times)
    plot_distances(out, dist, times)


def md_inputs(P, osim, angles, lengths, ex) -> None:
    """Report: model and motions, segment lengths, the worked example."""
    P("# Quaternion forward kinematics of the lower limbs — reproduction (González-Islas et al. 2020)")
    P("")
    P(f"Model: `{osim.name}`; motions: " + ", ".join(f"`{k}` ({s}, {len(angles[k])} samples)" for k, s, _ in MOTIONS) + ".")
    P("")
    P("## Segment lengths (from the subject01 joint locations)")
    P("")
    P("| l1 pelvis half-width | l2 femur | l3 tibia | l4 foot (ankle→MTP) |")
    P("|---|---|---|---|")
    P(f"| {lengths.pelvis_half_width:.4f} m | {lengths.femur:.4f} m | {lengths.tibia:.4f} m | {lengths.foot:.4f} m |")
    P("")
    P("## Worked example (q = 0, l = 1)")
    P("")
    P(f"- geometric eq. (1)–(3): toe = {ex['geometric'].tolist()}; D-H (Table 2): {ex['denavit_hartenberg'].tolist()}; quaternion eq. (15): {ex['quaternion'].tolist()}.")
    P("- The document prints `OΣ3Rf = [0, 2, −2j, 1]`; the correct value is **`[0, 1i, −2j, 0k]`** = (x, y, z) = (1, −2, 0): "
      "the toe is one foot-length ahead of and two segment-lengths below the hip (x3 = l3 cos 0, y3 = −l1 − l2, z3 = 0).")
    P(f"- With the quaternion parameters exactly as printed (`u3R = i`, `OΣ2R = +l2 j`) eq. (15) gives {ex['quaternion_as_printed'].tolist()}: "
      "those two parameters are misprints too (the ankle axis must be `k`, the tibia `−l2 j`, as in eq. (1)–(2) and the PHAK section).")
    P("")


def md_equivalence(P, eq: dict) -> None:
    """Report: the maximum differences between implementations."""
    equiv_cols, worst = eq["cols"], eq["worst"]
    P("## Maximum |difference| between implementations (m)")
    P("")
    P("| angles | samples | " + " | ".join(equiv_cols) + " |")
    P("|---|---|" + "---|" * len(equiv_cols))
    for r in eq["rows"]:
        P(f"| {r['angles']} | {r['samples']} | " + " | ".join(f"{r[c]:.1e}" for c in equiv_cols) + " |")
    P("")
    P(f"Worst case {worst:.1e} m ({'≤' if worst <= 1e-12 else '>'} 1e-12 m). Drake FK uses `models/phak8.sdf` "
      f"({'identical to' if eq['sdf_current'] else 'DIFFERENT from — regenerate it —'} what `write_phak_sdf` produces now).")
    P("")


def md_full_model(P, fm: dict) -> None:
    """Report: 8-DoF PHAK vs the full 23-DoF model."""
    approx, full_g = fm["approx"], fm["full_g"]
    P("## 8-DoF PHAK vs the full 23-DoF gait2392 (per joint centre, both sides pooled; mm)")
    P("")
    if fm["full"] is None:
        P(f"Not available: {fm['full_g_src']}; {fm['full_o_src']}.")
        P("")
        return
    P(f"Full model: {fm['full_src']}. Cross-check: {fm['full_o_src'] if full_g is not None else fm['full_g_src']}.")
    P("")
    P("| comparison | motion | " + " | ".join(f"{j} RMS / max" for j in JOINTS) + " |")
    P("|---|---|" + "---|" * len(JOINTS))
    for cname, per in approx.items():
        for key, st in per.items():
            P(f"| {cname} | {key} | " + " | ".join(f"{st[j]['rms_mm']:.1f} / {st[j]['max_mm']:.1f}" for j in JOINTS) + " |")
    P("")
    P("'document PHAK' uses straight segments of lengths l1…l4 from the hip midpoint Σ0; the full model's joint centres are "
      "moved to their own hip midpoint. 'gait2392-geometry PHAK' is the same 8-DoF chain with the model's exact offsets, "
      "oblique ankle axis and knee splines (origin: pelvis origin), so its difference is due only to the 15 coordinates "
      "PHAK leaves out (pelvis tilt, hip adduction/rotation, lumbar — which does not move the legs — and the subtalar/MTP "
      "angles, zero in these files). Pelvis translations are removed, as in the document. "
      "The rows '8 DoF + X vs 8 DoF' drive the full model with the 8 PHAK coordinates plus only the group X, and compare with "
      "the 8 alone (which equals gait2392-geometry PHAK to round-off): the share of the gap each omitted group causes.")
    P("")
    for key, _, long in MOTIONS:
        gap = approx["document PHAK vs 23-DoF (hip-midpoint origin)"][key]
        shares = {g: approx[f"8 DoF + {g} vs 8 DoF (full model)"][key]["ankle"]["rms_mm"] for g in OMITTED_GROUPS}
        top = max(shares, key=shares.get)
        P(f"- `{key}` ({long}): document PHAK ankle RMS {gap['ankle']['rms_mm']:.0f} mm (max {gap['ankle']['max_mm']:.0f} mm); "
          f"largest single omitted group: `{top}` (ankle RMS {shares[top]:.0f} mm on its own).")
    P("")


def md_speed(P, speed: dict, n_samples: int) -> None:
    """Report: the computational-cost table and its ratios."""
    q_rate = speed["quaternion"]["samples_per_s"]
    P(f"## Computational cost ({n_samples:,} PHAK samples, both legs, 10 points per sample)")
    P("")
    q_best = speed["quaternion"]["best_samples_per_s"]
    P("| method | samples timed | s | samples/s | relative to quaternion | best chunk samples/s | best relative |")
    P("|---|---|---|---|---|---|---|")
    for name, label in (("quaternion", "quaternion (numpy, vectorised)"), ("dh", "D-H matrices (numpy, vectorised)"), ("drake", "Drake FK (per-sample loop)")):
        s = speed[name]
        P(f"| {label} | {s['samples']:,} | {s['seconds']:.3f} | {s['samples_per_s']:,.0f} | {s['samples_per_s'] / q_rate:.3f} "
          f"| {s['best_samples_per_s']:,.0f} | {s['best_samples_per_s'] / q_best:.3f} |")
    P("")
    P(f"Drake was timed on {speed['drake']['samples']:,} samples and extrapolated to {speed['drake']['extrapolated_seconds']:.1f} s for "
      f"{n_samples:,}. Ratios: quaternion / D-H = {q_rate / speed['dh']['samples_per_s']:.2f}, "
      f"quaternion / Drake = {q_rate / speed['drake']['samples_per_s']:.1f}. The three methods run interleaved, chunk by chunk (100,000 samples for the numpy methods, an equal share of the Drake subset), so that load from other processes affects all of them alike; 'best chunk' is the fastest chunk of each. "
      "Quaternions use eq. (11) literally (two Hamilton products per rotated vector); D-H time is dominated by numpy's batched "
      "4×4 matrix products. One run on a shared 2-core machine: absolute rates vary with load, the ratios less so.")
    P("")


def md_mapping_and_files(P) -> None:
    """Report: the mapping to gait2392, the document's ambiguities (from the phak docstring) and the files."""
    P("## Mapping to gait2392 and the document's ambiguities")
    P("")
    P("| document symbol | axis (frame D: x forward, y up, z right) | gait2392 coordinate | sign |")
    P("|---|---|---|---|")
    for sym, axis, coord, sign in phak.PHAK_MAPPING:
        P(f"| {sym}{'' if sym in ('q1', 'q2') else ' R/L'} | {axis} | `{coord}{'' if sym in ('q1', 'q2') else '_r/_l'}` | {sign:+d} |")
    P("")
    doc = phak.__doc__
    body = doc.split("=====\n\n", 1)[1].split("Where the document is ambiguous")[0].strip()
    amb = doc.split("Where the document is ambiguous, and what is chosen here")[1].split("\n", 2)[2].strip()
    P(body.replace("``", "`"))
    P("")
    P("### Ambiguities and choices (from `gaitopt.baseline.phak`)")
    P("")
    P(amb.replace("``", "`").replace(":meth:", "").replace(":func:", ""))
    P("")
    P("## Files")
    P("")
    P("- `fig5_stick_sagittal.png`, `fig6_stick_frontal.png`, `fig7_stick_transverse.png` + `fig5-7_stick_figures.csv` (Figures 5–7)")
    P("- `fig8_sagittal_right.png`, `fig9_sagittal_left.png` + `fig8-9_sagittal_traces.csv` (Figures 8–9)")
    P("- `fig10_distances.png` + `fig10_distances.csv` (Figure 10, eq. 18–20)")
    P("- `equivalence_max_abs_m.csv`, `phak_vs_full_model_mm.csv`, `speed.csv`, `summary.json`, `phak8.sdf`")
    P("")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, type=Path, help="output folder (created)")
    ap.add_argument("--speed-samples", type=int, default=1_000_000, help="PHAK samples for the speed test (default 10^6)")
    ap.add_argument("--drake-samples", type=int, default=20_000, help="subset timed for the Drake per-sample loop (default 20000)")
    args = ap.parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    inp = load_inputs()
    if inp is None:
        return 2
    lengths, g_doc, g_ex, angles = inp["lengths"], inp["g_doc"], inp["g_ex"], inp["angles"]

    # --- PHAK (document geometry), equivalence, 8 vs 23 DoF, figures, speed -----------------------
    pos = {k: phak.phak_quaternion(a, g_doc).p_OJ for k, a in angles.items()}
    pos_docorder = {k: phak.phak_quaternion(a, g_doc, pelvis_order="document").p_OJ for k, a in angles.items()}
    pos_ex = {k: phak.phak_quaternion(a, g_ex).p_OJ for k, a in angles.items()}
    dist = {k: phak.phak_distances(phak.PhakPositions(p[:, 0], p[:, 1])) for k, p in pos.items()}
    eq = equivalence_table(out, angles, lengths, g_doc)
    fm = full_model_table(out, inp["osim"], inp["storages"], pos, pos_ex, pos_docorder)
    figures(out, inp["storages"], pos, fm["full"], dist, inp["times"])
    speed = benchmark(lengths, args.speed_samples, args.drake_samples)
    q_rate = speed["quaternion"]["samples_per_s"]
    ex = hak.worked_example()

    # --- print + markdown -----------------------------------------------------------------------
    lines = []
    P = lines.append
    md_inputs(P, inp["osim"], angles, lengths, ex)
    md_equivalence(P, eq)
    md_full_model(P, fm)
    md_speed(P, speed, args.speed_samples)
    md_mapping_and_files(P)
    P(f"Run time {time.perf_counter() - t_start:.1f} s.")
    text = "\n".join(lines) + "\n"
    C.atomic_text(out / "README.md", text)
    C.atomic_csv(
        out / "speed.csv",
        ["method", "samples_timed", "seconds", "samples_per_s", "relative_to_quaternion", "best_chunk_samples_per_s"],
        [[k, v["samples"], v["seconds"], v["samples_per_s"], v["samples_per_s"] / q_rate, v["best_samples_per_s"]] for k, v in speed.items()],
        float_format=".9g",
    )
    summary = {
        "lengths_m": lengths.as_array().tolist(),
        "worked_example_toe": ex["quaternion"].tolist(),
        "equivalence_max_abs_m": eq["rows"],
        "approximation_mm": fm["approx"],
        "full_model_source": fm["full_src"],
        "speed": speed,
        "distances_range_m": {k: {j: [float(getattr(d, j).min()), float(getattr(d, j).max())] for j in ("hip", "knee", "ankle", "toe")} for k, d in dist.items()},
    }
    C.atomic_text(out / "summary.json", json.dumps(summary, indent=2))
    # console: the tables only
    start = text.index("## Segment lengths")
    end = text.index("## Mapping to gait2392")
    print(text[start:end].rstrip())
    print(f"\nWrote {out} in {time.perf_counter() - t_start:.1f} s.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
