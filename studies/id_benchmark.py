"""Inverse dynamics: agreement with OpenSim 4.6 and speed against its ID tool on the same setup.

Method
------
Data: OpenSim's ``Gait2392_Simbody`` example, subject01 walk1 (``shared data/opensim/gait2392_subject01``):
the scaled ``subject01_simbody.osim``, OpenSim's own IK coordinates (``reference_opensim46/subject01_walk1_ik.mot``),
the measured GRF of two plates applied to ``calcn_r``/``calcn_l`` by ``subject01_walk1_grf.xml``, and
``subject01_Setup_InverseDynamics.xml`` (0.4–1.6 s, 6 Hz low-pass on the coordinates).

1. gaitopt runs the same setup through its ID stage: the model imported into Drake
   (:func:`gaitopt.model.load_model`), coordinates filtered and differentiated as OpenSim's tool does
   (:func:`gaitopt.dynamics.kinematics_from_storage`), the ExternalLoads sampled as OpenSim's
   ``ExternalForce`` does (:func:`gaitopt.dynamics.external_wrenches`), Drake's ``CalcInverseDynamics``
   (:func:`gaitopt.dynamics.inverse_dynamics`).
2. OpenSim's ``InverseDynamicsTool`` runs the same setup, in the same run of this script, in a separate
   Python (``/work/venv-osim/bin/python`` or ``$GAITOPT_OPENSIM_PYTHON``).
3. Agreement: per coordinate RMS and max difference of the generalized forces against
   ``reference_opensim46/subject01_walk1_id.sto`` (N·m and N·m/kg; criterion 0.02 N·m/kg RMS for hip, knee,
   ankle and lumbar coordinates) and of the six pelvis residual columns (criteria 5 N and 2 N·m RMS).
   Residuals in world (about the pelvis origin) and the Hicks et al. (2015) verdict for both tools,
   OpenSim's columns being converted with the same pelvis Jacobian.
4. The knee: gait2392's knee translates along a spline of its flexion angle; gaitopt imports the spline as
   a coupled joint.  Its weight in the result is measured by running gaitopt's ID again with the
   translations frozen at their value at full extension: the change in knee (and other) moments is an upper
   bound on what an approximation of the coupling can cost.
5. Speed: frames per second of (a) the whole tool run after the model is loaded (read coordinates, filter,
   loads, ID, residuals) and (b) the ID solve alone, for gaitopt and for OpenSim (its ``run()`` and the solve
   time it logs), best of ``--repeats`` runs; printed as ratios, never asserted.
6. The closed-form baseline (the thesis' 2D and 3D Newton-Euler leg moments, :mod:`gaitopt.baseline.thesis`) on
   the same trial and GRF: RMS differences to Drake and to OpenSim in N·m/kg (see :func:`thesis_comparison`).

Usage::

    python studies/id_benchmark.py --out results/id_benchmark [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import OPENSIM_PYTHON  # noqa: E402  ($GAITOPT_OPENSIM_PYTHON or /work/venv-osim/bin/python)

GROUPS = ("hip", "knee", "ankle", "lumbar")

OSIM_SCRIPT = r"""
import json, sys, time, io, contextlib, re
import opensim as osim
setup, model, coords, loads, out_dir, repeats = sys.argv[1:7]
res = {"run_s": [], "solve_s": []}
osim.Logger.setLevelString("info")
log_path = out_dir + "/opensim_id.log"
osim.Logger.removeFileSink()
osim.Logger.addFileSink(log_path)
for k in range(int(repeats)):
    tool = osim.InverseDynamicsTool(setup)
    tool.setModelFileName(model)
    tool.setCoordinatesFileName(coords)
    tool.setExternalLoadsFileName(loads)
    tool.setResultsDir(out_dir)
    tool.setOutputGenForceFileName("opensim_id.sto")
    t = time.perf_counter()
    tool.run()
    res["run_s"].append(time.perf_counter() - t)
osim.Logger.removeFileSink()
text = open(log_path).read()
for m in re.finditer(r"InverseDynamicsTool: (\d+) time frames in ([0-9.]+) ?(millisecond|second)", text):
    v = float(m.group(2)) * (1e-3 if m.group(3).startswith("milli") else 1.0)
    res["solve_s"].append(v)
    res["n_frames"] = int(m.group(1))
print("JSON" + json.dumps(res))
"""


def rms(x) -> float:
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x**2)))


def run_opensim(setup, model, coords, loads, out_dir: Path, repeats: int) -> dict:
    """Run OpenSim's ID tool in its own Python; returns timings and the path of its output."""
    if not Path(OPENSIM_PYTHON).exists():
        return {"error": f"OpenSim python not found at {OPENSIM_PYTHON}"}
    script = out_dir / "_run_opensim_id.py"
    script.write_text(OSIM_SCRIPT)
    cmd = [OPENSIM_PYTHON, str(script), str(setup), str(model), str(coords), str(loads), str(out_dir), str(repeats)]
    t = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=str(Path(setup).parent))
    wall = time.perf_counter() - t
    line = [s for s in p.stdout.splitlines() if s.startswith("JSON")]
    if p.returncode != 0 or not line:
        return {"error": (p.stderr or p.stdout)[-2000:]}
    res = json.loads(line[-1][4:])
    res["process_wall_s"] = wall
    res["output"] = str(out_dir / "opensim_id.sto")
    return res


def gaitopt_run(model, setup, coords_path):
    """The ID stage on the setup, after the model is loaded; returns (loads, kin, timings)."""
    from gaitopt.dynamics import external_wrenches, inverse_dynamics, kinematics_from_storage

    t0 = time.perf_counter()
    kin = kinematics_from_storage(coords_path, model, lowpass_hz=setup.lowpass_cutoff_hz, time_range=setup.time_range)
    t1 = time.perf_counter()
    wr = external_wrenches(setup.external_loads_file, kin.times, model=model, q=kin.q)
    t2 = time.perf_counter()
    loads = inverse_dynamics(model, kin, wr, loads_source="ExternalLoads")
    t3 = time.perf_counter()
    return loads, kin, wr, {"coordinates_s": t1 - t0, "loads_s": t2 - t1, "id_and_residuals_s": t3 - t2,
                            "solve_s": loads.info["wall_time_s"], "total_s": t3 - t0}


def align(ref_times, times, values):
    """Values on the reference times: exact when the time axes agree, else a cubic spline (reported)."""
    if len(ref_times) == len(times) and np.allclose(ref_times, times, atol=5e-6):
        return values, True
    from scipy.interpolate import CubicSpline

    return CubicSpline(times, values, axis=0)(ref_times), False


def agreement_table(model, loads, ref) -> tuple[list[dict], bool]:
    mass = loads.body_mass_kg
    tau, exact = align(ref.times, loads.times, loads.tau)
    rows = []
    for j, (c, u) in enumerate(zip(model.coordinate_names, model.coordinate_units)):
        label = f"{c}_{'moment' if u == 'rad' else 'force'}"
        if not ref.has(label):
            continue
        r = ref.column(label)
        d = tau[:, j] - r
        group = next((g for g in GROUPS if c.startswith(g)), "pelvis" if c.startswith("pelvis") else "other")
        row = {"coordinate": c, "column": label, "group": group, "unit": "N·m" if u == "rad" else "N",
               "rms_diff": rms(d), "max_diff": float(np.max(np.abs(d))), "rms_diff_per_kg": rms(d) / mass,
               "ref_rms": rms(r)}
        if group in GROUPS:
            row["criterion"] = "≤ 0.02 N·m/kg"
            row["pass"] = row["rms_diff_per_kg"] <= 0.02
        elif group == "pelvis":
            lim = 5.0 if u == "m" else 2.0
            row["criterion"] = f"≤ {lim:g} {row['unit']}"
            row["pass"] = row["rms_diff"] <= lim
        rows.append(row)
    return rows, exact


def knee_coupling_effect(model, kin, wrenches, loads) -> dict:
    """Change of every moment when the knee's coupled translations are frozen at their q=0 value."""
    from gaitopt.dynamics import inverse_dynamics
    from gaitopt.model.model import DependentDof, Model

    deps = []
    n_frozen = 0
    for d in model.dependents:
        if d.independent is not None and d.independent.startswith("knee"):
            c = float(d.f(np.zeros(1))[0])
            deps.append(DependentDof(d.joint, None, lambda th, c=c: np.full_like(th, c, dtype=float), lambda th: 0 * th, lambda th: 0 * th))
            n_frozen += 1
        else:
            deps.append(d)
    if n_frozen == 0:
        return {"note": "the imported model has no knee-coupled joints"}
    frozen = Model(model.plant, coordinates=model.coordinates, dependents=deps, markers=model.markers, contacts=list(model.contacts.values()),
                   floating_coordinates=model.floating_coordinates, name=model.name + " (knee translations frozen)", source=model.source,
                   metadata=model.metadata)
    alt = inverse_dynamics(frozen, kin, wrenches)
    out = {"n_frozen_joints": n_frozen}
    for j, c in enumerate(model.coordinate_names):
        if any(c.startswith(g) for g in GROUPS):
            out[c] = rms(alt.tau[:, j] - loads.tau[:, j]) / loads.body_mass_kg
    return out


def thesis_comparison(model, loads, ref, base: Path) -> dict:
    """The thesis' closed-form 2D (section 3.1) and 3D (section 3.3) leg moments vs Drake vs OpenSim.

    Inputs of the closed forms: joint centres = origins of femur/tibia/talus of the imported model posed by
    OpenSim's IK (unfiltered), heel and forefoot from the trial's markers, the measured GRF per foot
    (ExternalLoads assignment, 20 N threshold), segment parameters from Winter's tables scaled to the
    model's mass with the leg lengths measured between those joint centres and the stature taken as the
    median height of the ``Top.Head`` marker.  Compared on the IK frames inside the ID time range, Drake's
    and OpenSim's moments interpolated to them (cubic spline).
    """
    from dataclasses import replace

    from scipy.interpolate import CubicSpline

    try:
        from gaitopt.baseline.thesis.joint_centres import joint_centres_from_model
        from gaitopt.baseline.thesis.newton_euler3d import leg_inverse_dynamics_3d
        from gaitopt.baseline.thesis.planar2d import planar_leg_inverse_dynamics
        from gaitopt.baseline.thesis.segments import scaled_segments
    except ImportError as e:  # the baseline is another engineer's and may not have landed
        return {"note": f"closed-form baseline not available ({e})"}
    from gaitopt.grf import measured_contact_loads
    from gaitopt.io.opensim import read_grf_mot, read_storage, read_trc

    ik = read_storage(base / "reference_opensim46" / "subject01_walk1_ik.mot")
    t_ik = ik.times
    q = np.tile(model.default_q, (len(t_ik), 1))
    for j, (c, u) in enumerate(zip(model.coordinate_names, model.coordinate_units)):
        if ik.has(c):
            q[:, j] = np.deg2rad(ik.column(c)) if (ik.in_degrees and u == "rad") else ik.column(c)
    trial = read_trc(base / "subject01_walk1.trc")
    idx = np.array([int(np.argmin(np.abs(trial.times - t))) for t in t_ik])
    if np.max(np.abs(trial.times[idx] - t_ik)) > 1e-3:
        return {"note": "IK frames do not coincide with the trial's marker frames"}
    sub = replace(trial, times=t_ik, p_WM=trial.p_WM[idx], forceplates=())
    jc = joint_centres_from_model(model, q, t_ik, trial=sub, fit_description="OpenSim IK (reference_opensim46)")
    grf = measured_contact_loads(read_grf_mot(base / "subject01_walk1_grf.mot", base / "subject01_walk1_grf.xml"), times=t_ik)
    head = sub.marker("Top.Head")[:, 2]
    height = float(np.nanmedian(head))
    lengths = {
        "thigh": np.mean([jc.median_distance(f"hip_{s}", f"knee_{s}") for s in "rl"]),
        "shank": np.mean([jc.median_distance(f"knee_{s}", f"ankle_{s}") for s in "rl"]),
        "foot": np.mean([jc.median_distance(f"heel_{s}", f"forefoot_{s}") for s in "rl"]),
    }
    seg = scaled_segments(model.total_mass, height_m=height, lengths_m=lengths)
    t0, t1 = max(loads.times[0], t_ik[0]), min(loads.times[-1], t_ik[-1])
    win = np.flatnonzero((t_ik >= t0) & (t_ik <= t1))
    sl = slice(int(win[0]), int(win[-1]) + 1)
    tt = t_ik[sl]
    mass = model.total_mass
    drake = {c: CubicSpline(loads.times, loads.tau[:, j])(tt) for j, c in enumerate(model.coordinate_names)}
    osim = {c: CubicSpline(ref.times, ref.column(f"{c}_moment"))(tt) for c in model.coordinate_names if ref.has(f"{c}_moment")}
    out = {"frames": len(tt), "window_s": [float(tt[0]), float(tt[-1])], "stature_m": height, "lengths_m": lengths,
           "segments": seg.source, "rows": []}
    for s in "rl":
        results = {}
        try:
            results["2D"] = planar_leg_inverse_dynamics(jc, grf, seg, side=s, frames=sl)
        except Exception as e:  # report, do not hide
            out.setdefault("errors", []).append(f"2D {s}: {type(e).__name__}: {e}")
        try:
            results["3D"] = leg_inverse_dynamics_3d(jc, grf, seg, side=s, frames=sl)
        except Exception as e:
            out.setdefault("errors", []).append(f"3D {s}: {type(e).__name__}: {e}")
        for c in (f"hip_flexion_{s}", f"knee_angle_{s}", f"ankle_angle_{s}"):
            row = {"coordinate": c, "drake_vs_opensim": rms(drake[c] - osim[c]) / mass}
            for key, res in results.items():
                if c in res.coordinate_names:
                    v = res.tau[sl, list(res.coordinate_names).index(c)]
                    ok = np.isfinite(v)
                    row[f"{key}_vs_drake"] = rms(v[ok] - drake[c][ok]) / mass
                    row[f"{key}_vs_opensim"] = rms(v[ok] - osim[c][ok]) / mass
            out["rows"].append(row)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)

    from gaitopt.datasets import shared_file
    from gaitopt.dynamics import residual_summary, residual_wrench
    from gaitopt.io.opensim import read_id_setup, read_storage
    from gaitopt.model import load_model

    base = shared_file("opensim/gait2392_subject01")
    if base is None:
        print("shared data opensim/gait2392_subject01 not found (set GAITOPT_SHARED_DATA)", file=sys.stderr)
        return 2
    setup_path = base / "subject01_Setup_InverseDynamics.xml"
    coords_path = base / "reference_opensim46" / "subject01_walk1_ik.mot"
    ref_path = base / "reference_opensim46" / "subject01_walk1_id.sto"
    model_path = base / "subject01_simbody.osim"
    setup = read_id_setup(setup_path)
    args.out.mkdir(parents=True, exist_ok=True)

    t = time.perf_counter()
    model = load_model(str(model_path))
    t_model = time.perf_counter() - t
    runs = [gaitopt_run(model, setup, coords_path) for _ in range(max(1, args.repeats))]
    loads, kin, wrenches, _ = runs[-1]
    best = {k: min(r[3][k] for r in runs) for k in runs[0][3]}
    n = len(loads.times)

    ref = read_storage(ref_path)
    rows, exact_times = agreement_table(model, loads, ref)

    with tempfile.TemporaryDirectory() as tmp:
        osr = run_opensim(setup_path, model_path, coords_path, setup.external_loads_file, Path(tmp), args.repeats)
        fresh_rows = None
        if "error" not in osr and Path(osr["output"]).exists():
            fresh = read_storage(osr["output"])
            fresh_rows, _ = agreement_table(model, loads, fresh)
            osr["fresh_vs_reference_max_abs"] = float(max(np.max(np.abs(fresh.column(r["column"]) - ref.column(r["column"]))) for r in rows))

    # Residuals in world for both tools, through the same pelvis Jacobian.
    ours = loads.info["residuals"]
    tau_ref, _ = align(loads.times, ref.times, np.column_stack([ref.column(r["column"]) for r in rows]))
    tau_full = loads.tau.copy()
    for k, r in enumerate(rows):
        tau_full[:, model.coordinate_index(r["coordinate"])] = tau_ref[:, k]
    F_os, M_os, _ = residual_wrench(model, kin.q, tau_full)
    theirs = residual_summary(F_os, M_os, body_weight_n=ours["body_weight_n"], peak_external_force_n=ours["peak_external_force_n"],
                              com_height_m=ours["com_height_m"])
    world_diff = {"force_rms_diff_n": rms(np.linalg.norm(loads.residual_force_W - F_os, axis=1)),
                  "moment_rms_diff_nm": rms(np.linalg.norm(loads.residual_moment_W - M_os, axis=1))}

    knee = knee_coupling_effect(model, kin, wrenches, loads)
    thesis = thesis_comparison(model, loads, ref, base)

    # ------------------------------------------------------------------ report
    lines = ["# Inverse dynamics: gaitopt (Drake) vs OpenSim 4.6, subject01 walk1", ""]
    lines.append(f"Model {model_path.name} ({model.total_mass:.2f} kg, {model.nq} coordinates, loaded in {t_model:.2f} s); "
                 f"{n} frames {loads.times[0]:.3f}-{loads.times[-1]:.3f} s; time axes {'identical' if exact_times else 'DIFFERENT (spline-aligned)'}.")
    lines += ["", "## Agreement with reference_opensim46/subject01_walk1_id.sto", "",
              "| column | RMS diff | max diff | RMS diff (per kg) | reference RMS | criterion | pass |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['column']} | {r['rms_diff']:.2e} {r['unit']} | {r['max_diff']:.2e} | {r['rms_diff_per_kg']:.2e} | {r['ref_rms']:.2f} | "
                     f"{r.get('criterion', '')} | {'yes' if r.get('pass') else ('NO' if 'pass' in r else '')} |")
    crit = [r for r in rows if "pass" in r]
    lines.append("")
    lines.append(f"All criteria met: {all(r['pass'] for r in crit)} ({sum(r['pass'] for r in crit)}/{len(crit)}).")
    lines += ["", "## Residuals (world, about the pelvis origin)", "",
              "| tool | force RMS N | force peak N | force RMS %BW | moment RMS N·m | moment peak N·m | Hicks 2015 (peaks) | Hicks 2015 (RMS) |",
              "|---|---|---|---|---|---|---|---|"]
    for name, s in (("gaitopt", ours), ("OpenSim", theirs)):
        h = s["hicks2015"]
        lines.append(f"| {name} | {s['force']['rms']:.2f} | {s['force']['peak']:.2f} | {s['force']['rms_percent_bw']:.2f} | {s['moment']['rms']:.2f} | "
                     f"{s['moment']['peak']:.2f} | {h['met']} | {h['met_rms']} |")
    lines.append(f"\nLimits: force {ours['hicks2015']['force_limit_n']:.1f} N (5 % of peak external force {ours['peak_external_force_n']:.0f} N), "
                 f"moment {ours['hicks2015']['moment_limit_nm']:.1f} N·m (1 % × CoM height {ours['com_height_m']:.3f} m × peak force). "
                 f"World-frame difference gaitopt − OpenSim: force {world_diff['force_rms_diff_n']:.2e} N RMS, moment {world_diff['moment_rms_diff_nm']:.2e} N·m RMS.")
    lines += ["", "## Knee coupling", ""]
    if "n_frozen_joints" in knee:
        lines.append(f"Freezing the {knee['n_frozen_joints']} knee-coupled translations changes the moments by (N·m/kg RMS): " +
                     ", ".join(f"{c} {v:.4f}" for c, v in knee.items() if c != "n_frozen_joints"))
    else:
        lines.append(knee["note"])
    lines += ["", "## Speed (best of %d)" % args.repeats, ""]
    g_tool = n / best["total_s"]
    g_solve = n / best["solve_s"]
    lines.append(f"gaitopt: tool (coordinates+filter+loads+ID+residuals) {best['total_s'] * 1e3:.1f} ms = {g_tool:.0f} frames/s; "
                 f"ID solve {best['solve_s'] * 1e3:.1f} ms = {g_solve:.0f} frames/s.")
    if "error" in osr:
        lines.append(f"OpenSim: not run ({osr['error'][:300]})")
    else:
        o_run = osr["n_frames"] / min(osr["run_s"]) if osr.get("n_frames") else n / min(osr["run_s"])
        o_solve = osr["n_frames"] / min(osr["solve_s"]) if osr.get("solve_s") else float("nan")
        lines.append(f"OpenSim: InverseDynamicsTool.run() {min(osr['run_s']) * 1e3:.1f} ms = {o_run:.0f} frames/s (includes its model load); "
                     f"logged solve {min(osr['solve_s']) * 1e3:.1f} ms = {o_solve:.0f} frames/s; fresh run vs reference file max |diff| "
                     f"{osr.get('fresh_vs_reference_max_abs', float('nan')):.2e}.")
        lines.append(f"Ratio gaitopt/OpenSim frames/s: tool {g_tool / o_run:.2f} (OpenSim's run() includes model loading; gaitopt's model load "
                     f"{t_model:.2f} s excluded), solve {g_solve / o_solve:.2f}; with gaitopt's model load: {(n / (best['total_s'] + t_model)) / o_run:.2f}.")
    lines += ["", "## Closed-form baseline (thesis) vs Drake vs OpenSim, RMS differences in N·m/kg", ""]
    if "rows" in thesis:
        lines.append(f"{thesis['frames']} IK frames {thesis['window_s'][0]:.3f}-{thesis['window_s'][1]:.3f} s; segments: {thesis['segments']}, "
                     f"stature {thesis['stature_m']:.3f} m.")
        lines += ["", "| coordinate | Drake vs OpenSim | 2D vs Drake | 2D vs OpenSim | 3D vs Drake | 3D vs OpenSim |", "|---|---|---|---|---|---|"]
        f = lambda r, k: f"{r[k]:.3f}" if k in r else "n/a"  # noqa: E731
        for r in thesis["rows"]:
            lines.append(f"| {r['coordinate']} | {r['drake_vs_opensim']:.1e} | {f(r, '2D_vs_drake')} | {f(r, '2D_vs_opensim')} | "
                         f"{f(r, '3D_vs_drake')} | {f(r, '3D_vs_opensim')} |")
        for e in thesis.get("errors", []):
            lines.append(f"- error: {e}")
    else:
        lines.append(thesis.get("note", str(thesis)))
    text = "\n".join(lines) + "\n"
    print(text)
    (args.out / "id_benchmark.md").write_text(text)
    summary = {"rows": rows, "fresh_opensim_rows": fresh_rows, "exact_times": exact_times, "residuals_gaitopt": ours, "residuals_opensim": theirs,
               "residual_world_diff": world_diff, "knee": knee, "timing_gaitopt_best": best, "model_load_s": t_model, "opensim": osr,
               "thesis": thesis}
    (args.out / "id_benchmark.json").write_text(json.dumps(summary, indent=1, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
