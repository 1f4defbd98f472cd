"""``gaitopt batch``: every trial of a study, on all cores (or a Dask cluster), resumable.

::

    gaitopt batch PATH... --out OUT [--workers N] [--dask tcp://HOST:PORT] [--resume] [--timeout-s S]
                  [--static PATTERN] [--group-by folder|metadata] [run options]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from gaitopt.cli import cutoff_argument, height_m, mass_kg, positive_int
from gaitopt.errors import GaitoptError


class BatchUsageError(GaitoptError):
    """A ``gaitopt batch`` option cannot be used as given."""


def register(subparsers) -> None:
    """Add the ``batch`` sub-command."""
    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt.cli import positive_float

    p = subparsers.add_parser(
        "batch", help="run every C3D/TRC trial under some folders (grouped by subject, static trials paired) in parallel",
        description="Find the C3D/TRC trials under the folders, group them by subject (their folder, or the C3D's SUBJECTS "
                    "metadata), pair each subject's static trial, calibrate each subject once and run the pipeline on every "
                    "trial in parallel. Writes OUT/<subject>/<trial>/ exactly as 'gaitopt run', OUT/batch.csv, OUT/index.html "
                    "and, when the trials have gait cycles, OUT/cycles.csv, OUT/spatiotemporal.csv and OUT/cycles.svg. Exit status 1 when a trial failed, 2 for usage errors.")
    p.add_argument("paths", nargs="+", metavar="PATH", help="folders (searched recursively) or trial files")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="worker processes of the local pool (default: the CPU count); with --dask, trials kept in flight")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="submit to a running dask.distributed scheduler (tcp://HOST:PORT; needs pip install 'gaitopt[dask]'; "
                        "the workers must see the files and --out at the same paths)")
    p.add_argument("--resume", action="store_true",
                   help="skip trials whose outputs are complete and whose inputs and options are unchanged; re-run failed ones")
    p.add_argument("--timeout-s", type=positive_float, default=None, help="wall-time limit per trial, s (that trial is failed; on --dask checked as each stage starts)")
    p.add_argument("--static", default=None, metavar="PATTERN",
                   help="file-name glob of static trials, e.g. '*_st*.c3d' (default: the C3D's IS_STATIC flag or "
                        "'static'/'cal' starting a word of the name)")
    p.add_argument("--group-by", choices=("folder", "metadata"), default="folder",
                   help="subject = the folder holding the trial (default) or the C3D's SUBJECTS:NAMES")
    p.add_argument("--blas-threads", type=positive_int, default=1, help="BLAS threads per local worker (default 1)")
    g = p.add_argument_group("run options (as gaitopt run, for every trial)")
    _add_run_options(g)
    p.add_argument("--no-plots", action="store_true", help="skip the SVG figures (report.html without them)")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary line")
    p.set_defaults(func=_batch)


def _add_run_options(g) -> None:
    # gaitopt/cli/_run.py defines these inline: the same names, types (gaitopt.cli's checked types) and defaults.
    g.add_argument("--model", default=None, help="shipped model name (default humanoid) or an .osim/.sdf path used as is")
    g.add_argument("--markerset", default=None, help="marker set of the shipped model (default: matched by label)")
    g.add_argument("--grf", choices=("estimated", "measured", "both"), default="both",
                   help="ground reaction loads for inverse dynamics (default both when a trial has plates)")
    g.add_argument("--mass", type=mass_kg, default=None, help="subject mass, kg, for every trial (default: from the files)")
    g.add_argument("--height", type=height_m, default=None, help="subject stature, m, for every trial (default: from the files)")
    g.add_argument("--ik-setup", default=None, help="take the IK marker weights and coordinate tasks (default_value, manual_value) from an OpenSim IK setup .xml (its task set)")
    g.add_argument("--cutoff", type=cutoff_argument, default="auto",
                   help="kinematics low-pass cut-off: Hz, 'auto' (default: 8 x each trial's stride frequency) or 'none' (no "
                        "low-pass: for noise-free markers, not for measured kinetics)")
    g.add_argument("--keep-labels", action="store_true",
                   help="read the markers as the file labels them: no label repairs (two markers' exchanged labels undone, pieces of a trajectory that are another marker's read as missing; each warned when done)")
    g.add_argument("--no-calibrate", action="store_true", help="use the shipped model scaled to height only")
    g.add_argument("--no-replay", action="store_true", help="skip replay.html")
    g.add_argument("--ik", choices=("trajectory", "frame"), default="trajectory",
                   help="whole-trial smooth IK (default) or per-frame IK low-passed at --cutoff as OpenSim's ID tool does")
    g.add_argument("--outputs", choices=("all", "ik-id"), default="all",
                   help="all outputs (default) or only the IK, GRF, ID files and summary.json (no gait analysis, figures, report, replay)")
    g.add_argument("--consistent", action="store_true",
                   help="also the dynamically consistent reconstruction of every trial (as gaitopt run --consistent; "
                        "its residuals, marker RMS and kinematic change in batch.csv)")
    g.add_argument("--segment-masses", default=None, metavar="BODY[,BODY...]|all",
                   help="with --consistent (implied): also estimate a mass scale factor of these model bodies")


def options_from_args(args):
    """:class:`gaitopt.batch.RunOptions` from parsed ``gaitopt batch`` arguments."""
    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt.batch import RunOptions
    from gaitopt.errors import InputFileError

    for opt, val in (("--ik-setup", args.ik_setup), ("--model", args.model)):
        if val and (os.sep in val or Path(val).suffix) and not Path(val).is_file():
            raise InputFileError(f"{val}: no such file ({opt})")
    model = args.model
    if model and Path(model).is_file():
        model = str(Path(model).resolve())
    from gaitopt.cli._run import _consistent_options, consistent_outputs_problem

    problem = consistent_outputs_problem(args)
    if problem:
        raise BatchUsageError(problem)
    segments = (_consistent_options(args) or {}).get("segment_masses")
    return RunOptions(model=model, markerset=args.markerset, grf=args.grf, mass_kg=args.mass, height_m=args.height,
                      ik_setup=str(Path(args.ik_setup).resolve()) if args.ik_setup else None,
                      cutoff=None if args.cutoff == "none" else args.cutoff, calibrate=not args.no_calibrate,
                      replay=not args.no_replay, plots=not args.no_plots, ik=args.ik, outputs=args.outputs,
                      consistent=bool(args.consistent or segments is not None), segment_masses=segments, keep_labels=args.keep_labels)


def _batch(args) -> int:
    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt.batch import run_batch

    opts = options_from_args(args)
    if opts.model and not opts.is_shipped() and not Path(opts.model).is_file():
        from gaitopt._shipped import SHIPPED_NAMES

        raise BatchUsageError(f"--model {opts.model}: not a shipped model ({', '.join(SHIPPED_NAMES)}) nor a model file")
    executor = client = None
    if args.dask:
        try:
            from distributed import Client
        except ImportError:
            raise BatchUsageError("--dask needs the distributed package: pip install 'gaitopt[dask]'") from None
        try:
            client = Client(args.dask, timeout="20s")
        except (OSError, TimeoutError, ValueError) as e:
            raise BatchUsageError(f"--dask {args.dask}: cannot reach the scheduler ({e}); start one with 'dask scheduler' "
                                  "and give its tcp://HOST:PORT") from None
        executor = client.get_executor()
        if not args.quiet:
            try:
                threads = [int(w.get("nthreads", 1)) for w in client.scheduler_info().get("workers", {}).values()]
            except Exception:  # noqa: BLE001 - a scheduler that does not say: nothing to advise
                threads = []
            if any(n > 1 for n in threads):
                print(f"gaitopt batch: note: the Dask workers have {max(threads)} threads each; a worker process runs one "
                      "gaitopt trial at a time, so start them as 'dask worker ADDRESS --nthreads 1 --nworkers N' for N "
                      "trials at once", file=sys.stderr)
    try:
        # run_batch finds the trials (discover_trials) while its workers start
        res = run_batch(args.paths, args.out, options=opts, executor=executor, workers=args.workers, resume=args.resume,
                        timeout_s=args.timeout_s, static_pattern=args.static, group_by=args.group_by,
                        progress=not args.quiet, blas_threads=args.blas_threads)
    finally:
        if client is not None:
            client.close()
    if not args.quiet:
        print(f"{res.n_ok} ok, {res.n_failed} failed of {len(res.outcomes)} trials"
              + (f" ({res.n_resumed} unchanged, kept)" if res.n_resumed else "")
              + f" in {res.wall_s:.1f} s; {res.n_calibrations} subject calibration(s)")
        for o in res.outcomes:
            if o.status != "ok":
                print(f"  failed: {o.spec.key}: {o.error}", file=sys.stderr)
        dev = sorted(((float(o.row["cycles_deviation_deg"]), o.spec.key) for o in res.outcomes
                      if o.row.get("cycles_deviation_deg") not in (None, "")), reverse=True)
        if len(dev) >= 3:  # the trials to look at first in cycles.svg
            print("largest gait-cycle deviations from the other trials (cycles_deviation_deg): " + ", ".join(f"{k} {d:.1f} deg" for d, k in dev[:3]))
        extra = "".join(f", {f}" for f in ("cycles.csv", "spatiotemporal.csv", "cycles.svg") if (Path(args.out) / f).is_file())
        print(f"wrote {args.out}/ (batch.csv, index.html{extra}, <subject>/<trial>/)")
    return 1 if res.n_failed else 0
