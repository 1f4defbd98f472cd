"""``gaitopt run`` and ``gaitopt demo``: the whole chain from a trial file (or the embedded demo) to a report.

::

    gaitopt run TRIAL [--static STATIC] [--model NAME|PATH.osim] [--grf estimated|measured|both] [--out DIR]
    gaitopt demo [--out DIR] [--noise-mm MM] [--gaps FRACTION]
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

from gaitopt.cli import TimeRange, bounded_float, cutoff_argument, finite_float, height_m, mass_kg, nonnegative_float, nonnegative_int
from gaitopt.errors import InputFileError, merge_warnings, recording_warnings


def register(subparsers) -> None:
    """Add the ``run`` and ``demo`` sub-commands."""
    p = subparsers.add_parser("run", help="IK, GRF estimation and inverse dynamics on one trial, with plots and a report",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("trial", help="C3D or TRC trial")
    p.add_argument("--static", default=None, help="static (standing) trial for calibrating the shipped model")
    p.add_argument("--model", default=None, help="shipped model name (default humanoid) or an .osim/.sdf path used as is")
    p.add_argument("--markerset", default=None, help="marker set of the shipped model (default: matched by label)")
    p.add_argument("--grf", choices=("estimated", "measured", "both"), default="both",
                   help="ground reaction loads for inverse dynamics (default both when the trial has plates)")
    p.add_argument("--mass", type=mass_kg, default=None, help="subject mass, kg (default: from the file; needed for forces when the file has none)")
    p.add_argument("--height", type=height_m, default=None, help="subject stature, m (default: from the file, else estimated by calibration)")
    p.add_argument("--ik-setup", default=None, help="take the IK marker weights and coordinate tasks (default_value, manual_value) from an OpenSim IK setup .xml (its task set)")
    p.add_argument("--forces", default=None, help="measured GRF for a TRC trial: an OpenSim GRF .mot (plates found by column names)")
    p.add_argument("--keep-labels", action="store_true",
                   help="read the markers as the file labels them: no label repairs (two markers' exchanged labels undone, pieces of a trajectory that are another marker's read as missing; each warned when done)")
    p.add_argument("--cutoff", type=cutoff_argument, default="auto",
                   help="kinematics low-pass cut-off: Hz, 'auto' (default: 8 x the stride frequency found in the markers, "
                        "e.g. 11.6 Hz for running, 6.5 Hz for walking; 6 Hz when no stride is found) or 'none' (no low-pass: an "
                        "interpolating spline, whose accelerations carry the markers' noise: for noise-free markers, not for "
                        "measured kinetics)")
    p.add_argument("--no-calibrate", action="store_true", help="use the shipped model scaled to height only (no calibration fit)")
    p.add_argument("--time-range", type=finite_float, nargs=2, action=TimeRange, metavar=("T0", "T1"), default=None,
                   help="use only this part of the trial, s on its own time axis (markers, plates and events cut alike)")
    p.add_argument("--out", default=None, help="output folder (default: ./<trial stem>_gaitopt in the current folder; data folders are often read-only)")
    p.add_argument("--no-replay", action="store_true", help="skip replay.html")
    p.add_argument("--ik", choices=("trajectory", "frame"), default="trajectory",
                   help="whole-trial smooth IK (default) or per-frame IK low-passed at --cutoff as OpenSim's ID tool does")
    p.add_argument("--outputs", choices=("all", "ik-id"), default="all",
                   help="all outputs (default) or only the IK, GRF, ID files and summary.json (no gait analysis, figures, report, replay)")
    p.add_argument("--quiet", action="store_true", help="no progress bars or stage messages")
    p.add_argument("--consistent", action="store_true",
                   help="also solve kinematics, contact forces and body parameters together (dynamically consistent; "
                        "ik_consistent.mot, grf_consistent.mot/.xml, id_consistent.sto); without force plates the "
                        "estimated GRF (grf_estimated.mot) are the feet's known loads and the kinematics are made to obey them")
    p.add_argument("--segment-masses", default=None, metavar="BODY[,BODY...]|all",
                   help="with --consistent (implied): also estimate a mass scale factor of these model bodies (comma-separated "
                        "body names, or 'all'), reported per segment in summary.json")
    p.set_defaults(func=_run)

    d = subparsers.add_parser("demo", help="run the whole pipeline on the embedded synthetic walking trial and score it against the truth",
                              description="Generate the deterministic synthetic walking trial (shipped humanoid, two strides, known "
                                          "coordinates and per-foot GRF), run the pipeline with its force plates hidden, and print the "
                                          "accuracy against the truth.")
    d.add_argument("--out", default="gaitopt_demo", help="output folder (default ./gaitopt_demo)")
    d.add_argument("--noise-mm", type=nonnegative_float, default=0.0, help="Gaussian marker noise, mm (>= 0, default 0)")
    d.add_argument("--gaps", type=bounded_float(0.0, 1.0, "", high_open=True, hint="a fraction of the samples, e.g. 0.05"), default=0.0,
                   help="fraction of marker samples removed at random (0 <= F < 1, default 0)")
    d.add_argument("--seed", type=nonnegative_int, default=0, help="seed of noise and gaps (whole number >= 0)")
    d.add_argument("--cutoff", type=cutoff_argument, default=None,
                   help="kinematics cut-off: Hz, 'auto' or 'none' (default: 'none' for noise-free markers, else 'auto')")
    d.add_argument("--no-replay", action="store_true", help="skip replay.html")
    d.add_argument("--quiet", action="store_true", help="no progress bars or stage messages")
    d.set_defaults(func=_demo)


def check_run_folder(path) -> Path:
    """``--out`` of run/demo: the whole folder is replaced by the new results (atomically), so it must be
    new, empty, or an earlier gaitopt output (it has ``summary.json``); checked before any work is done.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    pathlib.Path
    """
    from gaitopt._files import check_results_folder

    return check_results_folder(path)


def _read_trial(path: str, what: str = "trial file", keep_labels: bool = False):
    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt.io.files import check_readable

    p = check_readable(path, what=what)
    from gaitopt.io import read_trial

    return read_trial(p, fix_swaps=not keep_labels, drop_misplaced=not keep_labels)


def _stage_printer(quiet):
    t0 = time.perf_counter()

    def on_stage(name):
        if not quiet:
            print(f"[{time.perf_counter() - t0:6.2f} s] {name}", file=sys.stderr, flush=True)

    return on_stage


def _print_summary(s: dict) -> None:
    print(f"frames: {s['n_frames']}   marker RMS: {1000 * s['marker_rms_m']:.2f} mm (mean)   max: {1000 * s['marker_max_m']:.1f} mm")
    sr = (s.get("ik") or {}).get("support_range") or {}
    if sr.get("trimmed"):
        (a, b), (a0, b0) = sr["time_range_s"], sr["input_time_range_s"]
        print(f"  solved {a:.3f}-{b:.3f} s of {a0:.3f}-{b0:.3f} s: {sr['frames_dropped_start']} + {sr['frames_dropped_end']} frames "
              "at the ends have markers too few to determine the pose (not used for GRF/ID)")
    if (s.get("ik") or {}).get("n_unsupported_frames"):
        print(f"  {s['ik']['n_unsupported_frames']} frame(s) inside that range lack markers enough for the pose: bridged by the smoother")
    if s.get("grf"):
        for side in ("r", "l"):
            if side in s["grf"]:
                row = s["grf"][side]
                parts = [f"{ax}: RMSE {100 * row[ax]['rmse_bw']:.1f} %BW " + (f"r={row[ax]['r']:.3f}" if row[ax]["r"] is not None else
                                                                             "r undefined (the estimate is constant)")
                         for ax in "xyz" if row[ax]["rmse_bw"] is not None]
                print(f"GRF {side.upper()} foot (estimated vs plates, stance):  " + ("   ".join(parts) or "no plate loaded by this foot"))
    for key, v in s.get("residuals", {}).items():
        k = {"estimated_on_measured_frames": "estimated, on the measured frames,"}.get(key, key)
        if v.get("force_rms_n") is None:  # no frame to score (e.g. a time range with no foot wholly on a plate)
            ends = v.get("frames_left_out_at_the_ends")
            why = v.get("frames") or "no frames"
            if ends:
                why += f"; {ends} frames near the trial's ends are left out (within half a cut-off period: their accelerations are the smoother's)"
            print(f"residuals ({k} GRF): none: no frame qualifies ({why})")
            continue
        print(f"residuals ({k} GRF): force RMS {v['force_rms_n']:.1f} N (peak {v['force_peak_n']:.1f}), moment RMS {v['moment_rms_nm']:.1f} N·m (peak {v['moment_peak_nm']:.1f})")
    c = s.get("consistent")
    if c:
        a, b = c["residuals"]["after"], c["residuals"].get("before") or {}

        def num(d, key):
            return "n/a" if d.get(key) is None else f"{d[key]:.1f}"
        if a.get("force_rms_n") is None:  # no interior frame to score (a window shorter than the solve's margins)
            res = f"residuals: none: no frame qualifies ({a.get('n_frames', 0)} scored frames)"
        else:
            res = (f"residual force RMS {num(b, 'force_rms_n')} -> {num(a, 'force_rms_n')} N, moment RMS "
                   f"{num(b, 'moment_rms_nm')} -> {num(a, 'moment_rms_nm')} N·m")
        print(f"consistent: {res}; marker RMS {1000 * c['marker_rms_m']['before']:.1f} -> {1000 * c['marker_rms_m']['after']:.1f} mm; "
              f"mass {c['parameters']['total_mass_kg']['after']:.1f} kg; {c['solve_time_s']:.1f} s")
    t = s.get("timings_s", {})
    print("timings: " + ", ".join(f"{k} {v:.2f} s" for k, v in t.items()))


def _run(args) -> int:
    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt.cli import start_reading_c3d

    problem = consistent_outputs_problem(args)
    if problem:
        raise InputFileError(problem)
    start_reading_c3d(args.trial)
    from gaitopt.io.files import check_readable

    for opt, f in (("--static", args.static), ("--forces", args.forces), ("--ik-setup", args.ik_setup)):
        if f is not None:
            check_readable(f, what=f"file ({opt})")
    out = check_run_folder(args.out if args.out else Path.cwd() / (Path(args.trial).stem + "_gaitopt"))
    with recording_warnings() as read_warnings:  # reading's warnings go into summary.json and the report with the run's
        trial, static, weights, setup = _run_inputs(args)
    from gaitopt.pipeline import run

    grf = args.grf
    if grf == "both" and not trial.forceplates:
        grf = "estimated"
    res = run(trial, model=args.model, static=static, grf=grf, markerset=args.markerset, ik=args.ik, cutoff_hz=None if args.cutoff == "none" else args.cutoff, marker_weights=weights, height_m=args.height, mass_kg=args.mass,
              calibrate=not args.no_calibrate, progress=not args.quiet, on_stage=_stage_printer(args.quiet),
              consistent=args.consistent or args.segment_masses is not None,
              consistent_options=_consistent_options(args), ik_setup=setup)
    res = replace(res, summary={**res.summary, "warnings": merge_warnings(read_warnings, res.summary.get("warnings", []))})
    full = args.outputs == "all"
    res.write(out, replay=not args.no_replay and full, plots=full, report=full, gait=full)
    _print_summary(res.summary)
    print(f"wrote {out}/ ({'report.html, ' if full else ''}summary.json, ...)")
    return 0


def _run_inputs(args):
    """The trial (windowed, with ``--forces``' plates), the static trial, and the IK setup's weights and setup."""
    from gaitopt.cli import check_below_nyquist, check_time_range

    keep = bool(getattr(args, "keep_labels", False))
    trial = _read_trial(args.trial, keep_labels=keep)
    if args.time_range is not None:
        check_time_range(args.time_range, trial.times, what=args.trial)
        trial = trial.window(*args.time_range)
    if args.forces:  # after the cut: the force file must cover the frames processed
        from gaitopt.io import trial_with_storage_plates

        trial = trial_with_storage_plates(trial, args.forces)
    check_below_nyquist(args.cutoff, trial.rate_hz, option="--cutoff", what=args.trial, rate_name="marker rate")
    static = _read_trial(args.static, "static trial (--static)", keep_labels=keep) if args.static else None
    weights = setup = None
    if args.ik_setup:
        from gaitopt.io import read_ik_setup

        setup = read_ik_setup(args.ik_setup)
        weights = setup.marker_weights
        used = sorted(n for n, w in weights.items() if w > 0 and n in trial.marker_names)
        if not weights:
            raise InputFileError(f"{args.ik_setup}: its IK task set has no marker tasks; give a setup with IKMarkerTask entries, "
                                 "or leave out --ik-setup")
        if not used:
            shown = ", ".join(sorted(weights)[:8]) + (", ..." if len(weights) > 8 else "")
            raise InputFileError(f"{args.ik_setup}: none of the markers weighted in its IK task set ({shown}) is in "
                                 f"{args.trial}; give an IK setup written for this trial's marker names, or leave out --ik-setup")
    return trial, static, weights, setup


def consistent_outputs_problem(args) -> str | None:
    """Why the ``--consistent``/``--segment-masses`` and ``--outputs`` options cannot go together, or None
    (``gaitopt run`` and ``gaitopt batch``).

    Parameters
    ----------
    args : argparse.Namespace

    Returns
    -------
    str or None
    """
    if args.outputs == "ik-id" and (args.consistent or args.segment_masses is not None):
        opt = "--consistent" if args.consistent else "--segment-masses"
        return (f"{opt} with --outputs ik-id: ik-id writes the IK and ID files only, not the consistent reconstruction; "
                "use --outputs all, or leave out " + opt)
    return None


def _consistent_options(args) -> dict | None:
    """Keyword arguments of :func:`gaitopt.reconstruct.reconstruct` from the run options (None: the defaults)."""
    if args.segment_masses is None:
        return None
    v = args.segment_masses.strip()
    names = "all" if v == "all" else tuple(n.strip() for n in v.split(",") if n.strip())
    if not names:
        raise InputFileError("--segment-masses: give comma-separated body names of the model, or 'all'")
    return {"segment_masses": names}


def demo_accuracy(truth, results) -> dict:
    """Accuracy of a pipeline run against the synthetic truth.

    Parameters
    ----------
    truth : gaitopt.synthetic.SyntheticTrial
    results : gaitopt.pipeline.Results

    Returns
    -------
    dict
        ``angle_rms_deg`` (rotational coordinates observed by markers), ``total_grf_rms_bw``,
        ``grf_rms_bw`` per foot and axis, ``moment_rms_nm_per_kg`` per hip/knee/ankle coordinate.
    """
    import numpy as np

    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt.dynamics import inverse_dynamics

    k, tk = results.kinematics, truth.kinematics
    rows = np.searchsorted(tk.times, k.times - 1e-9)
    m = results.model
    rot = [i for i, (n, u) in enumerate(zip(m.coordinate_names, m.coordinate_units)) if u == "rad" and not n.startswith("mtp")]
    e = k.q[:, rot] - tk.q[rows][:, rot]
    bw = m.total_mass * 9.80665
    out = {"angle_rms_deg": float(np.degrees(np.sqrt(np.mean(e**2)))),
           "angle_rms_deg_per_coordinate": {m.coordinate_names[i]: float(np.degrees(np.sqrt(np.mean(e[:, j] ** 2)))) for j, i in enumerate(rot)}}
    est = results.grf_estimated
    if est is not None:
        tl = truth.loads
        tot = est.f_W.sum(axis=1) - tl.f_W[rows].sum(axis=1)
        out["total_grf_rms_bw"] = float(np.sqrt(np.mean(np.sum(tot**2, axis=1))) / bw)
        out["grf_rms_bw"] = {side: {ax: float(np.sqrt(np.mean((est.f_W[:, j, c] - tl.f_W[rows, j, c]) ** 2)) / bw) for c, ax in enumerate("xyz")}
                             for j, side in enumerate(est.sides)}
        true_id = inverse_dynamics(m, tk, truth.loads, loads_source="truth")
        jl = results.id_estimated
        names = [n for n in jl.coordinate_names if n.startswith(("hip_flexion", "knee_angle", "ankle_angle", "hip_adduction"))]
        out["moment_rms_nm_per_kg"] = {n: float(np.sqrt(np.mean((jl.tau_per_kg[:, jl.coordinate_names.index(n)] - true_id.tau_per_kg[rows, true_id.coordinate_names.index(n)]) ** 2))) for n in names}
    return out


def _demo(args) -> int:
    from dataclasses import replace

    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt.kinematics.types import Kinematics
    from gaitopt.model import load_model
    from gaitopt.pipeline import run
    from gaitopt.synthetic import make_walking_trial

    out = check_run_folder(args.out)
    t0 = time.perf_counter()
    on_stage = _stage_printer(args.quiet)
    on_stage("synthetic trial")
    truth = make_walking_trial(noise_m=args.noise_mm / 1000.0, gap_fraction=args.gaps, seed=args.seed)
    model = load_model(truth.model_name, height_m=truth.height_m, mass_kg=truth.mass_kg, markerset=truth.markerset)
    cutoff = args.cutoff if args.cutoff is not None else ("auto" if (args.noise_mm > 0 or args.gaps > 0) else "none")
    cutoff = None if cutoff == "none" else cutoff
    res = run(truth.trial, model=model, grf="both", cutoff_hz=cutoff, progress=not args.quiet, on_stage=on_stage)
    acc = demo_accuracy(truth, res)
    res.write(out, replay=not args.no_replay, extra={"demo_accuracy": acc, "demo": {"noise_mm": args.noise_mm, "gaps": args.gaps, "seed": args.seed, "cutoff_hz": cutoff},
                                                                "_reference_kinematics": truth.kinematics})
    print("gaitopt demo: synthetic walking, shipped humanoid "
          f"({truth.height_m:.2f} m, {truth.mass_kg:.0f} kg), {truth.trial.n_frames} frames at {truth.trial.rate_hz:.0f} Hz, "
          f"marker noise {args.noise_mm:g} mm, gaps {100 * args.gaps:g} %; plates hidden from the estimate")
    _print_summary(res.summary)
    c = res.summary["cutoff"]
    print("kinematics cut-off: " + (f"{c['cutoff_hz']:g} Hz ({c['method']})" if c["cutoff_hz"] is not None else c["method"]))
    print(f"accuracy vs truth: joint angles RMS {acc['angle_rms_deg']:.3f} deg; total GRF RMS {100 * acc.get('total_grf_rms_bw', float('nan')):.2f} %BW")
    if "grf_rms_bw" in acc:
        for side, row in acc["grf_rms_bw"].items():
            print(f"  {side.upper()} foot GRF RMS vs truth: " + ", ".join(f"{ax} {100 * v:.2f} %BW" for ax, v in row.items()))
        print("  moments RMS vs truth (N·m/kg): " + ", ".join(f"{n} {v:.3f}" for n, v in acc["moment_rms_nm_per_kg"].items()))
    print(f"wrote {args.out}/ in {time.perf_counter() - t0:.1f} s")
    return 0
