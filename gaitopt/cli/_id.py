"""``gaitopt id``: inverse dynamics, a drop-in for OpenSim's ID tool and a stage of ``gaitopt run``.

Two forms::

    gaitopt id --setup Setup_InverseDynamics.xml [--coordinates IK.mot] [--out DIR]
    gaitopt id --model MODEL --coordinates IK.mot --grf measured|estimated|GRF.mot
               [--external-loads LOADS.xml] [--trial TRIAL.c3d] [--lowpass HZ] [--time-range T0 T1] [--out DIR]

The setup form reads model, coordinates, ExternalLoads, time range and coordinate cut-off from the
OpenSim setup file (paths relative to it, as OpenSim resolves them); ``--coordinates``/``--model``
override the file's.  Files written to ``--out`` (default: the setup's results directory, else
the current directory):

- ``<output_gen_force_file>`` (setup form) or ``<name>_id.sto``: OpenSim's columns ``<coordinate>_moment``/``_force``;
- ``<name>_id_per_kg.sto``, ``<name>_power.sto``, ``<name>_residuals.sto`` (pelvis wrench in world);
- ``<name>_id_summary.json``: residual RMS/peak (N, N·m, %BW), Hicks et al. (2015) verdict, plate assignment.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from gaitopt.cli import TimeRange, finite_float, nonnegative_float
from gaitopt.cli._grf import _rate_hz, file_stem
from gaitopt.errors import InputFileError, MissingDataError, UnsupportedFileError

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``id`` sub-command."""
    p = subparsers.add_parser("id", help="inverse dynamics (drop-in for OpenSim's ID tool)", description=__doc__.split("\n\n")[0])
    p.add_argument("--setup", type=Path, help="OpenSim Setup_InverseDynamics.xml")
    p.add_argument("--model", help="model (.osim, .sdf, a shipped model name, or a gaitopt calibration .json); overrides the setup's")
    p.add_argument("--coordinates", type=Path, help="coordinates .mot/.sto (e.g. IK output); overrides the setup's")
    p.add_argument("--grf", help="external loads: 'measured' (plates of --trial), 'estimated' (GRF stage) or a GRF .mot")
    p.add_argument("--external-loads", type=Path, help="OpenSim ExternalLoads .xml naming the bodies of the --grf .mot columns")
    p.add_argument("--trial", type=Path, help="C3D trial whose force plates are used with --grf measured")
    p.add_argument("--lowpass", type=nonnegative_float, help="low-pass cut-off for the coordinates, Hz (default: the setup's, else none; 0 for none)")
    p.add_argument("--time-range", type=finite_float, nargs=2, action=TimeRange, metavar=("T0", "T1"),
                   help="s (default: the setup's, else all frames)")
    p.add_argument("--out", type=Path, help="output folder")
    p.add_argument("--name", type=file_stem, help="prefix of the output files (default: setup or coordinates file name)")
    p.set_defaults(func=run)


def _load_model(path_or_name):
    # same rule as ``gaitopt grf --model``: a shipped name, a model file, or a gaitopt calibration .json
    from gaitopt.kinematics import load_model_spec

    return load_model_spec(str(path_or_name))


def _summary_lines(loads, name) -> list[str]:
    info = loads.info
    out = [f"{name}: {len(loads.times)} frames {loads.times[0]:.3f}-{loads.times[-1]:.3f} s, loads: {loads.loads_source}, "
           f"{info['frames_per_second']:.0f} frames/s"]
    s = info.get("residuals")
    if s:
        h = s["hicks2015"]
        out.append(f"  residual force  RMS {s['force']['rms']:.1f} N ({s['force']['rms_percent_bw']:.1f} %BW), peak {s['force']['peak']:.1f} N"
                   + (f"; limit {h['force_limit_n']:.1f} N" if h.get("force_limit_n") else ""))
        out.append(f"  residual moment RMS {s['moment']['rms']:.1f} N·m, peak {s['moment']['peak']:.1f} N·m"
                   + (f"; limit {h['moment_limit_nm']:.1f} N·m" if h.get("moment_limit_nm") else ""))
        if h.get("met") is not None:
            out.append(f"  Hicks et al. (2015): peaks {'within' if h['met'] else 'NOT within'} limits; RMS {'within' if h['met_rms'] else 'NOT within'} limits")
    for a in info.get("plate_assignment", []) or []:
        out.append(f"  plate {a['plate']} {a['t0']:.3f}-{a['t1']:.3f} s -> {a['body']}" + (" (ambiguous)" if a["ambiguous"] else ""))
    return out


def run(args) -> int:
    """Run the ``id`` sub-command; returns the exit status."""
    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt.dynamics import (
        external_wrenches,
        inverse_dynamics,
        write_id_storage,
        write_power_storage,
        write_residual_storage,
    )
    import numpy as np

    from gaitopt.cli import check_below_nyquist, check_time_range
    from gaitopt.grf import loads_from_plates
    from gaitopt.io import plates_from_storage, read_storage
    from gaitopt.io.files import atomic_write_text, check_output_folder, check_readable, jsonable, output_folder
    from gaitopt.kinematics import kinematics_from_storage

    t_start = time.perf_counter()
    setup = None
    if args.setup is not None:
        from gaitopt.io.opensim import read_id_setup

        check_readable(args.setup, what="ID setup file (--setup)")
        setup = read_id_setup(args.setup)
    model_src = args.model or (setup.model_file if setup else None)
    coords_path = args.coordinates or (setup.coordinates_file if setup else None)
    if model_src is None:
        raise InputFileError("no model; give --model or a --setup whose <model_file> is set")
    if coords_path is None:
        raise InputFileError("no coordinates; give --coordinates or a --setup whose <coordinates_file> is set")
    lowpass = args.lowpass if args.lowpass is not None else (setup.lowpass_cutoff_hz if setup else None)
    if lowpass is not None and lowpass <= 0:
        lowpass = None  # 0 here, a negative value in an OpenSim setup: no filtering
    time_range = tuple(args.time_range) if args.time_range else (setup.time_range if setup else None)
    if args.coordinates is None and setup is not None and not Path(coords_path).exists():
        raise InputFileError(f"{coords_path}: the <coordinates_file> of {args.setup} does not exist; "
                             "run IK first or give --coordinates IK.mot")
    check_readable(coords_path, what="coordinates file (--coordinates)")
    for opt, f in (("--external-loads", args.external_loads), ("--trial", args.trial)):
        if f is not None:
            check_readable(f, what=f"file ({opt})")
    if args.grf not in (None, "measured", "estimated"):
        check_readable(args.grf, what="GRF file (--grf)")
    out = check_output_folder(args.out or (setup.results_directory if setup else Path.cwd()))
    storage = read_storage(coords_path)
    check_time_range(time_range, storage.times, what=str(coords_path),
                     option="--time-range" if args.time_range else f"the <time_range> of {args.setup}")
    check_below_nyquist(lowpass, _rate_hz(storage.times), option="--lowpass", what=coords_path)

    model = _load_model(model_src)
    kin = kinematics_from_storage(storage, model, lowpass_hz=lowpass, time_range=time_range, source=str(coords_path))

    grf = args.grf
    if args.external_loads and grf in ("estimated", "measured"):
        raise InputFileError(f"--external-loads {args.external_loads} applies a GRF file's loads, which --grf {grf} replaces: give "
                             "one of them (--external-loads, with --grf FILE.mot to override its <datafile>)")
    if args.trial is not None and grf != "measured":
        print(f"gaitopt id: warning: --trial {args.trial} gives the force plates for --grf measured only; with --grf "
              f"{grf or '(the setup)'} it is not used", file=sys.stderr)
    xml = args.external_loads or (setup.external_loads_file if setup and grf is None else None)
    if xml is not None:
        data = Path(grf) if grf not in (None, "measured", "estimated") else None
        loads_in = external_wrenches(xml, kin.times, storage=data, model=model, q=kin.q)
        source = f"ExternalLoads {Path(xml).name}"
        from gaitopt.dynamics.external_loads import loads_on_the_other_foot

        for msg in loads_on_the_other_foot(model, kin.q, loads_in):
            print(f"gaitopt id: warning: {data or xml}: {msg}", file=sys.stderr)
    elif grf is None:
        raise InputFileError("no external loads; give --grf measured|estimated|FILE.mot (or a setup with <external_loads_file>)")
    elif grf == "estimated":
        from gaitopt.grf import estimate_grf

        loads_in = estimate_grf(model, kin)
        source = "estimated"
        if not np.any(loads_in.in_contact):
            print("gaitopt id: warning: the GRF estimate found no foot contact; the residuals carry the whole ground reaction", file=sys.stderr)
    elif grf == "measured":
        if args.trial is not None and Path(args.trial).suffix.lower() != ".c3d":
            raise InputFileError(f"--trial {args.trial}: --grf measured reads the force plates of a C3D trial, and this is a "
                                 f"{Path(args.trial).suffix or 'file without extension'}; give its GRF .mot as --grf FILE.mot")
        if args.trial is None:
            raise MissingDataError("--grf measured needs --trial TRIAL.c3d (the force plates), or give the GRF .mot as --grf FILE.mot")
        try:
            from gaitopt.io.c3d import read_c3d
        except ImportError:
            raise UnsupportedFileError(f"{args.trial}: this gaitopt has no C3D reader (gaitopt.io.c3d); export the plates to an "
                                       "OpenSim GRF .mot and pass it as --grf FILE.mot") from None
        trial = read_c3d(args.trial)
        if not trial.forceplates:
            raise MissingDataError(f"{args.trial}: no force plates in the trial")
        loads_in = loads_from_plates(model, kin.q, kin.times, trial.forceplates)
        source = f"measured ({Path(args.trial).name})"
    else:
        path = Path(grf)
        if not path.exists():
            raise InputFileError(f"--grf {grf!r} is neither 'measured', 'estimated' nor an existing file")
        if path.suffix.lower() == ".xml":
            raise InputFileError(f"{path}: --grf takes the GRF .mot itself; pass an ExternalLoads .xml as --external-loads "
                                 "(with --grf GRF.mot to override its <datafile>)")
        R_WG = model.metadata.get("R_WG") if model.metadata else None
        plates = plates_from_storage(path, R_WG=R_WG, times=kin.times, times_source=str(coords_path))
        loads_in = loads_from_plates(model, kin.q, kin.times, plates)
        source = f"{path.name} (its force columns assigned to the feet)"

    loads = inverse_dynamics(model, kin, loads_in, loads_source=source)

    name = args.name or (setup.name if setup else Path(coords_path).stem)
    units = model.coordinate_units
    main = out / (setup.output_gen_force_file.name if setup and setup.output_gen_force_file else f"{name}_id.sto")
    written = [main, out / f"{name}_id_per_kg.sto", out / f"{name}_power.sto"]
    with_residuals = bool(np.isfinite(loads.residual_force_W).all())
    if with_residuals:
        written.append(out / f"{name}_residuals.sto")
    written.append(out / f"{name}_id_summary.json")
    summary = {
        "model": str(model_src), "coordinates": str(coords_path), "loads": source, "lowpass_hz": lowpass,
        "time_range": time_range, "n_frames": len(loads.times), "body_mass_kg": loads.body_mass_kg,
        "derivative_method": kin.derivative_method, "residuals": loads.info.get("residuals"),
        "plate_assignment": loads.info.get("plate_assignment"), "frames_per_second": loads.info["frames_per_second"],
        "wall_time_s": time.perf_counter() - t_start,
    }
    with output_folder(out) as tmp:
        write_id_storage(tmp / main.name, loads, units)
        write_id_storage(tmp / f"{name}_id_per_kg.sto", loads, units, per_kg=True)
        write_power_storage(tmp / f"{name}_power.sto", loads)
        if with_residuals:
            write_residual_storage(tmp / f"{name}_residuals.sto", loads)
        atomic_write_text(tmp / f"{name}_id_summary.json", json.dumps(jsonable(summary), indent=2) + "\n")
    for line in _summary_lines(loads, name):
        print(line)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
