"""``gaitopt ik``: marker inverse kinematics, as a drop-in for OpenSim's IK tool or from a C3D/TRC.

Two forms::

    gaitopt ik --setup Setup_IK.xml [--out DIR]
    gaitopt ik TRIAL [--model NAME|PATH] [--static STATIC] [--out DIR]

The first runs an OpenSim ``InverseKinematicsTool`` setup as it is (model, marker file, task
weights, time range) and writes the coordinates ``.mot`` (degrees, OpenSim column names) and the
marker-error ``.sto`` (``time``, ``total_squared_error``, ``marker_error_RMS``,
``marker_error_max``).  The second fits a shipped model (calibrated automatically to the subject
from the static trial, or from the trial itself) or a given ``.osim``/``.sdf`` model.
"""

from __future__ import annotations

import time
from pathlib import Path

from gaitopt.cli import TimeRange, cutoff_argument, finite_float, height_m, mass_kg
from gaitopt.errors import InputFileError


def register(subparsers) -> None:
    """Add the ``ik`` sub-command."""
    p = subparsers.add_parser(
        "ik",
        help="marker inverse kinematics (OpenSim IK setup, or a C3D/TRC trial with a shipped model)",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("trial", nargs="?", help="C3D or TRC marker file (omit with --setup)")
    p.add_argument("--setup", help="OpenSim IK setup .xml to run as it is (its model, markers, weights and time range)")
    p.add_argument("--model", default=None, help="shipped model name, a saved calibration (.json from an earlier run), or a .osim/.sdf file (default: the shipped humanoid, calibrated)")
    p.add_argument("--markerset", default=None, help="marker set of the shipped model (default: detected from the trial's labels)")
    p.add_argument("--static", default=None, help="static (standing) trial for calibration; default: calibrate on the trial itself")
    p.add_argument("--no-calibrate", action="store_true", help="use the model as it is (no segment scaling or marker offsets)")
    p.add_argument("--height", type=height_m, default=None, help="subject height, m (default: from the file metadata or the markers)")
    p.add_argument("--mass", type=mass_kg, default=None, help="subject mass, kg (default: from the file metadata)")
    p.add_argument("--time-range", type=finite_float, nargs=2, action=TimeRange, metavar=("T0", "T1"), default=None,
                   help="solve only this time range, s (TRIAL form; with --setup the setup's <time_range> is used)")
    p.add_argument("--trajectory", action="store_true", help="also solve all frames jointly with an acceleration penalty (smooth q, q̇, q̈)")
    p.add_argument("--cutoff", type=cutoff_argument, default=None,
                   help="trajectory mode: equivalent low-pass cut-off, Hz, or 'auto' (default: chosen from the markers by "
                        "8 x the stride frequency, as gaitopt run)")
    p.add_argument("--out", default=None, help="output folder (default: the setup's results_directory, or the trial's folder)")
    p.set_defaults(func=run)


# options of the TRIAL form that a setup file fixes itself: refused with --setup rather than ignored
_TRIAL_ONLY = (("model", "--model", "its <model_file>"), ("markerset", "--markerset", None), ("static", "--static", None),
               ("no_calibrate", "--no-calibrate", None), ("height", "--height", None), ("mass", "--mass", None),
               ("time_range", "--time-range", "its <time_range>"))


def _print_summary(kin, solve_s: float, files) -> None:
    import numpy as np

    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt.kinematics.ik import summarize

    s = summarize(kin)
    n_markers = len(kin.marker_names)
    print(f"IK: {s['frames']} frames, {n_markers} markers, model {kin.model_name!r}")
    print(f"  marker RMS: mean {1000 * s['mean_rms_m']:.2f} mm, largest {1000 * s['max_rms_m']:.2f} mm")
    print(f"  largest marker error: {1000 * s['max_error_m']:.2f} mm ({s['worst_marker']} at t = {s['worst_frame_time_s']:.3f} s)")
    worst = sorted(s["per_marker_rms_m"].items(), key=lambda kv: -kv[1])[:3]
    print("  worst markers (RMS over the trial): " + ", ".join(f"{n} {1000 * v:.1f} mm" for n, v in worst))
    conv = np.asarray(kin.info.get("converged", np.ones(kin.n_frames, bool)))
    solved = np.isfinite(np.asarray(kin.info.get("cost", np.zeros(kin.n_frames)), float))
    n_bad = int((~conv & solved).sum())
    if n_bad:
        print(f"  WARNING: {n_bad} frame(s) stopped at the iteration limit")
    if (~solved).any():
        print(f"  WARNING: {int((~solved).sum())} frame(s) with fewer than 3 markers were interpolated, not fitted")
    if "smoothing_rms_increase_m" in kin.info:
        print(f"  trajectory mode: smoothing raised the mean marker RMS by {1000 * kin.info['smoothing_rms_increase_m']:.2f} mm")
    print(f"  solve wall time: {solve_s:.3f} s ({s['frames'] / solve_s:.0f} frames/s)")
    for f in files:
        print(f"  wrote {f}")


def _trajectory_cutoff(cutoff, trial) -> float:
    """``--cutoff`` in Hz: as given, or (``auto``, the default) 8 x the stride frequency of the trial's markers."""
    from gaitopt.pipeline import choose_cutoff

    return choose_cutoff(trial, "auto" if cutoff is None else cutoff)[0]


def run(args) -> int:
    """Run ``gaitopt ik``."""
    if args.setup and args.trial:
        raise InputFileError("give either --setup SETUP.xml or a TRIAL file, not both")
    if args.cutoff is not None and not args.trajectory:
        raise InputFileError("--cutoff sets the smoothing of --trajectory; add --trajectory, or leave out --cutoff")
    if args.cutoff == "none":
        raise InputFileError("--cutoff none: trajectory IK always smooths; give a cut-off in Hz or 'auto', or leave out --trajectory")
    if args.setup:
        return _run_setup(args)
    if not args.trial:
        raise InputFileError("give a TRIAL file (C3D or TRC) or --setup SETUP.xml")
    return _run_trial(args)


def _run_setup(args) -> int:
    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt._progress import FrameProgress
    from gaitopt.io.files import check_output_folder, check_readable, output_folder
    from gaitopt.io.opensim import read_ik_setup

    for dest, opt, what in _TRIAL_ONLY:
        if getattr(args, dest) not in (None, False):
            raise InputFileError(f"{opt} does not apply to --setup, which runs the setup as it is"
                                 + (f" ({what} is used)" if what else "") + f"; edit {args.setup}, or give a TRIAL file instead of --setup")
    check_readable(args.setup, what="IK setup file (--setup)")
    setup = read_ik_setup(args.setup)
    out = check_output_folder(args.out if args.out else setup.results_directory)
    from gaitopt.kinematics.ik import solve_ik_setup
    from gaitopt.kinematics.io import write_ik_outputs

    bar = FrameProgress("IK")
    t0 = time.perf_counter()
    try:
        kin, setup, model = solve_ik_setup(args.setup, progress=bar)
    finally:
        bar.close()
    mot_name = setup.output_motion_file.name if setup.output_motion_file else f"{setup.name}_ik.mot"
    mot = out / mot_name
    sto = out / f"{setup.name}_ik_marker_errors.sto"
    files = [mot, sto] if setup.report_errors else [mot]
    solve_s = float(kin.info["wall_time_s"])
    tk = None
    if args.trajectory:
        from gaitopt.io.opensim import read_trc
        from gaitopt.kinematics.ik import coordinate_tasks_from_setup
        from gaitopt.kinematics.trajectory import solve_trajectory

        tasks, from_file = coordinate_tasks_from_setup(setup, model)
        if from_file:
            raise InputFileError(f"{setup.source}: --trajectory does not support from_file coordinate tasks ({', '.join(from_file)}); "
                                 "run without --trajectory, or give the tasks as manual_value")
        bar = FrameProgress("trajectory IK")
        try:
            markers = read_trc(setup.marker_file)
            tk = solve_trajectory(model, markers, marker_weights=setup.marker_weights if setup.marker_tasks else None,
                                  coordinate_tasks=tasks, time_range=setup.time_range, initial=kin,
                                  cutoff_hz=_trajectory_cutoff(args.cutoff, markers), progress=bar)
        finally:
            bar.close()
        tmot, tsto = out / f"{mot.stem}_trajectory.mot", out / f"{setup.name}_ik_trajectory_marker_errors.sto"
    with output_folder(out) as tmp:
        write_ik_outputs(kin, model, tmp / mot.name, tmp / sto.name)
        if not setup.report_errors:
            (tmp / sto.name).unlink()
        if tk is not None:
            write_ik_outputs(tk, model, tmp / tmot.name, tmp / tsto.name)
    if tk is not None:
        print("Per-frame IK:")
        _print_summary(kin, solve_s, files)
        print("Trajectory IK (all frames jointly, acceleration penalty):")
        _print_summary(tk, float(tk.info["wall_time_s"]), [tmot, tsto])
    else:
        _print_summary(kin, solve_s, files)
    print(f"  total wall time (model import, files, solve): {time.perf_counter() - t0:.3f} s")
    return 0


def _run_trial(args) -> int:
    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt.cli import check_below_nyquist, check_time_range
    from gaitopt.io.files import check_output_folder, check_readable, output_folder

    trial_path = Path(args.trial)
    check_readable(trial_path, what="trial file")
    if args.static:
        check_readable(args.static, what="static trial (--static)")
    out = check_output_folder(args.out if args.out else trial_path.resolve().parent)
    trial = _read_trial(trial_path)
    check_below_nyquist(args.cutoff, trial.rate_hz, option="--cutoff", what=trial_path, rate_name="marker rate")
    check_time_range(args.time_range, trial.times, what=str(trial_path))
    time_range = tuple(args.time_range) if args.time_range else None

    from gaitopt._progress import FrameProgress
    from gaitopt.kinematics.ik import solve_ik
    from gaitopt.kinematics.io import write_ik_outputs

    t_all = time.perf_counter()
    model, calibration, model_stem = _model_for_trial(args, trial)
    bar = FrameProgress("IK")
    try:
        kin = solve_ik(model, trial, time_range=time_range, progress=bar)
    finally:
        bar.close()
    solve_s = float(kin.info["wall_time_s"])
    stem = trial_path.stem
    mot, sto = out / f"{stem}_ik.mot", out / f"{stem}_ik_marker_errors.sto"
    tk = None
    if args.trajectory:
        from gaitopt.kinematics.trajectory import solve_trajectory

        bar = FrameProgress("trajectory IK")
        try:
            tk = solve_trajectory(model, trial, time_range=time_range, initial=kin,
                                  cutoff_hz=_trajectory_cutoff(args.cutoff, trial), progress=bar)
        finally:
            bar.close()
        tmot, tsto = out / f"{stem}_ik_trajectory.mot", out / f"{stem}_ik_trajectory_marker_errors.sto"
    with output_folder(out) as tmp:
        model_files = [out / p.name for p in calibration.save(tmp / f"{model_stem}_calibrated")] if calibration is not None else []
        write_ik_outputs(kin, model, tmp / mot.name, tmp / sto.name)
        if tk is not None:
            write_ik_outputs(tk, model, tmp / tmot.name, tmp / tsto.name)
    files = model_files + [mot, sto]
    if tk is not None:
        files += [tmot, tsto]
        print("Per-frame IK:")
        _print_summary(kin, solve_s, [])
        print("Trajectory IK (all frames jointly, acceleration penalty):")
        _print_summary(tk, float(tk.info["wall_time_s"]), files)
    else:
        _print_summary(kin, solve_s, files)
    print(f"  total wall time (reading, calibration, solve, files): {time.perf_counter() - t_all:.3f} s")
    return 0


def _read_trial(path: Path):
    suffix = path.suffix.lower()
    if suffix == ".trc":
        # deferred: building the parser (gaitopt --help) must not load numpy or Drake
        from gaitopt.io.opensim import read_trc

        return read_trc(path)
    try:
        from gaitopt.io import read_trial
    except ImportError:
        read_trial = None
    if read_trial is not None:
        return read_trial(path)
    if suffix == ".c3d":
        from gaitopt.io.c3d import read_c3d

        return read_c3d(path)
    raise InputFileError(f"{path}: unknown trial format {suffix!r}; give a .c3d or .trc file")


def _model_for_trial(args, trial):
    """Model for the trial form: a given .osim as it is, or a shipped model / calibration calibrated to the subject.

    Returns ``(model, calibration or None, stem)``: the calibration is saved as ``<stem>_calibrated.{sdf,json}``
    with the other outputs, only when everything has been computed.
    """
    spec = args.model or "humanoid"
    p = Path(spec)
    if p.suffix.lower() == ".osim":
        given = [opt for opt, v in (("--static", args.static), ("--height", args.height), ("--mass", args.mass),
                                    ("--markerset", args.markerset)) if v is not None]
        if given:  # they calibrate a shipped model; an .osim is used as it is (scaled by OpenSim's Scale tool)
            raise InputFileError(f"--model {spec}: an .osim model is used as it is, so {', '.join(given)} would not be used; "
                                 "drop them, or scale the model with OpenSim's Scale tool")
        # deferred: building the parser (gaitopt --help) must not load numpy or Drake
        from gaitopt.model.osim import load_osim

        return load_osim(p), None, None
    from gaitopt.kinematics.calibrate import calibrate_for_trial

    result = calibrate_for_trial(
        spec,
        trial,
        static=_read_trial(Path(args.static)) if args.static else None,
        markerset=args.markerset,
        height_m=args.height,
        mass_kg=args.mass,
        fit=not args.no_calibrate,
    )
    if not result.calibrated:
        return result.model, None, None
    stem = Path(args.static).stem if args.static else Path(args.trial).stem
    print(f"Calibration ({result.source}): marker RMS {1000 * result.marker_rms_m:.2f} mm, "
          f"height {result.height_m:.3f} m, mass {result.mass_kg:.1f} kg")
    locked = result.model.metadata.get("locked_coordinates", ())
    if locked:
        print(f"  coordinates not measured by these markers, locked at default: {', '.join(locked)}")
    att = {n: r["body"] for n, r in result.info.get("attached_markers", {}).items() if r.get("body")}
    if att:
        print("  markers of no shipped set attached to segments: " + ", ".join(f"{n}->{b}" for n, b in att.items()))
    return result.model, result, stem
