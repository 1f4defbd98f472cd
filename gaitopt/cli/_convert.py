"""``gaitopt convert FILE.c3d --out DIR [--frame lab|world|opensim]``: C3D to OpenSim files.

Writes ``DIR/<stem>.trc`` (markers, mm), and when the file has force plates ``DIR/<stem>_grf.mot``
(per plate i: ``ground_force_{i}_vx/vy/vz`` N, ``ground_force_{i}_px/py/pz`` m,
``ground_torque_{i}_x/y/z`` N·m = the free moment at the CoP; zero force and torque, point at the
plate centre while unloaded) and ``DIR/<stem>_grf.xml`` (ExternalLoads: each plate applied to
``calcn_r``/``calcn_l`` from the nearest foot markers, force and point expressed in ground).
``--frame lab`` keeps the file's axes, ``world`` is gaitopt's Z-up frame, ``opensim`` (default) is
Y up, X forward.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

from gaitopt.cli import axis_argument, positive_float
from gaitopt.errors import GaitoptError, UnsupportedFileError


def register(subparsers) -> None:
    """Add the ``convert`` sub-command."""
    p = subparsers.add_parser("convert", help="convert a C3D file to OpenSim .trc, _grf.mot and ExternalLoads .xml",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("file", help="C3D file")
    p.add_argument("--out", required=True, help="output folder (created if needed)")
    p.add_argument("--frame", choices=("lab", "world", "opensim"), default="opensim",
                   help="axes of the written files (default opensim: Y up, X forward)")
    p.add_argument("--vertical-axis", type=axis_argument, default=None, help="override the lab's up axis, e.g. +y (a negative axis needs '=': --vertical-axis=-y)")
    p.add_argument("--forward-axis", type=axis_argument, default=None, help="override the lab's walking axis, e.g. +x (a negative axis needs '=': --forward-axis=-x)")
    p.add_argument("--threshold", type=positive_float, default=20.0, help="CoP force threshold, N (> 0, default 20)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Run ``gaitopt convert``."""
    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt.cli import start_reading_c3d

    start_reading_c3d(args.file)
    from gaitopt.io._export import export_opensim
    from gaitopt.io.files import check_output_folder, output_folder
    from gaitopt.io.c3d import read_c3d

    src = Path(args.file)
    if src.suffix.lower() != ".c3d":
        raise UnsupportedFileError(f"{src}: convert reads .c3d files (got {src.suffix or 'no suffix'})")
    if args.vertical_axis and args.forward_axis and args.vertical_axis[-1] == args.forward_axis[-1]:
        raise GaitoptError(f"--vertical-axis {args.vertical_axis} and --forward-axis {args.forward_axis} are the same lab axis; "
                           "give two different axes")
    out = check_output_folder(args.out)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        trial = read_c3d(src, vertical_axis=args.vertical_axis, forward_axis=args.forward_axis,
                         cop_threshold_n=args.threshold)
        from gaitopt.grf.measured import PULL_MIN_DURATION_S, plate_pulls

        for plate in trial.forceplates:  # named as run names it
            pull = plate_pulls(plate)
            if pull > PULL_MIN_DURATION_S:
                warnings.warn(f"force plate {plate.index}: vertical force below -{plate.threshold_n:.0f} N for {1000 * pull:.0f} ms: a foot "
                              "cannot pull on a plate (a wrong zero or another plate's cross-talk); the GRF file has 0 wherever the "
                              f"vertical force is below {plate.threshold_n:.0f} N (unloaded, as OpenSim's GRF files), so these "
                              "samples read as unloaded, and gaitopt run leaves this plate's loads out", stacklevel=1)
        with output_folder(out) as tmp:
            paths = export_opensim(trial, tmp, src.stem, frame=args.frame)
        paths = {k: (out / v.name if isinstance(v, Path) else v) for k, v in paths.items()}
    for w in rec:  # on stderr, as every command's warnings (stdout: what was written)
        print(f"gaitopt: warning: {w.message}", file=sys.stderr)
    print(f"lab vertical axis {trial.provenance.lab_vertical_axis}; written in the {args.frame} frame:")
    for key in ("trc", "grf", "external_loads"):
        if paths[key] is not None:
            print(f"  {paths[key]}")
    for idx, side in paths["assignment"].items():
        if side is None:
            print(f"gaitopt: warning: plate {idx} could not be assigned to a foot; edit applied_to_body in {paths['external_loads']}",
                  file=sys.stderr)
    sub = trial.subject
    given = [f"--{k} {v:g}" for k, v in (("mass", getattr(sub, "mass_kg", None)), ("height", getattr(sub, "height_m", None))) if v]
    if given and paths["trc"] is not None:  # a TRC has no field for them: say how to carry them on
        print(f"the C3D's subject ({' '.join(given)}) is not stored in a TRC: give gaitopt run {' '.join(given)}")
    return 0
