"""``gaitopt grf``: ground reaction forces from kinematics alone (no force plates needed).

::

    gaitopt grf --model NAME|PATH --coordinates IK.mot [--out DIR] [--lowpass HZ] [--floor-height M]
                [--mu MU] [--matching exact|least-squares] [--name NAME]

The coordinates are low-pass filtered and differentiated as OpenSim's ID tool does (default 6 Hz, the
cut-off OpenSim practice uses for walking kinematics); the total ground wrench is the rate of change of
the whole-body spatial momentum minus gravity; contacts come from the sole points' heights and speeds;
one OSQP quadratic program splits the wrench over the feet (``--matching``: ``least-squares`` for
coordinates from markers, the default; ``exact`` for coordinates known without error, e.g. synthetic,
where the QP reproduces every part of the wrench the soles can produce).  Written to ``--out`` (default: current
folder):

- ``grf_estimated.mot``: ``ground_force_r_vx/vy/vz``, ``ground_force_r_px/py/pz``, ``ground_torque_r_x/y/z``
  and the same with ``_l_`` (N, m, N·m, OpenSim ground frame, Y up);
- ``grf_estimated.xml``: an ExternalLoads file applying them to the feet, for OpenSim's ID tool;
- ``grf_estimated_unmatched.sto``: the part of the required wrench the contacts could not produce (N, N·m
  about the CoM, ground frame): the model/kinematics inconsistency, frame by frame;
- ``grf_estimated_summary.json``: contact intervals, thresholds, solver statistics, unmatched wrench.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from gaitopt.cli import finite_float, nonnegative_float, positive_float
from gaitopt.errors import InputFileError

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``grf`` sub-command."""
    p = subparsers.add_parser("grf", help="estimate ground reaction forces from kinematics (OSQP)", description=__doc__.split("\n\n")[0])
    p.add_argument("--model", required=True, help="model: .osim, .sdf, a shipped model name, or a gaitopt calibration .json")
    p.add_argument("--coordinates", required=True, type=Path, help="coordinates .mot/.sto (e.g. IK output)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: current folder)")
    p.add_argument("--lowpass", type=nonnegative_float, default=6.0, help="low-pass cut-off of the coordinates, Hz (default 6; 0 for none)")
    p.add_argument("--floor-height", type=finite_float, default=None, help="floor height in the OpenSim ground frame (Y), m (default: from the feet)")
    p.add_argument("--mu", type=positive_float, default=None, help="friction coefficient (default 0.5)")
    p.add_argument("--matching", choices=("exact", "least-squares"), default=None,
                   help="how the QP matches the required wrench (default: least-squares; exact for error-free coordinates)")
    p.add_argument("--name", type=file_stem, default="grf_estimated", help="stem of the output files (default grf_estimated)")
    p.set_defaults(func=run)


def file_stem(text: str) -> str:
    """``argparse`` type for ``--name``: a plain file-name stem (no folder part), so every file lands in ``--out``."""
    import argparse

    if not text or text in (".", "..") or Path(text).name != text or "/" in text or "\\" in text:
        raise argparse.ArgumentTypeError(f"{text!r} is not a plain file name; give a name without folders (use --out for the folder)")
    return text


def _rate_hz(times) -> float:
    import numpy as np

    d = np.diff(np.asarray(times, dtype=float))
    d = d[d > 0]
    return float(1.0 / np.median(d)) if len(d) else float("inf")


def _load_model(spec: str):
    """A shipped name, a model file, or a gaitopt calibration (``.json``, or the ``.sdf`` saved beside one)."""
    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt.kinematics import load_model_spec

    return load_model_spec(spec)


def _intervals(times, mask):
    """``[[t_first, t_last], ...]`` (s) of the runs of True in ``mask``."""
    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt.signal import true_runs

    return [[float(times[a]), float(times[b - 1])] for a, b in true_runs(mask)]


def run(args) -> int:
    """Run ``gaitopt grf`` with parsed arguments; returns the exit status."""
    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt.kinematics import kinematics_from_storage
    from gaitopt.grf import detect_contacts, estimate_grf, warn_if_no_contact, write_grf, write_unmatched
    from gaitopt.io.files import atomic_write_text, jsonable

    import numpy as np

    from gaitopt.cli import check_below_nyquist
    from gaitopt.io import read_storage
    from gaitopt.io.files import check_output_folder, check_readable, output_folder

    t0 = time.perf_counter()
    check_readable(args.coordinates, what="coordinates file (--coordinates)")
    out = check_output_folder(args.out if args.out is not None else Path.cwd())
    storage = read_storage(args.coordinates)
    lowpass = args.lowpass if args.lowpass else None
    check_below_nyquist(lowpass, _rate_hz(storage.times), option="--lowpass", what=args.coordinates)
    model = _load_model(str(args.model))
    kin = kinematics_from_storage(storage, model, lowpass_hz=lowpass, source=str(args.coordinates))
    floor = None
    if args.floor_height is not None:
        floor = float(args.floor_height)  # OpenSim Y up = world Z
    contacts = detect_contacts(model, kin, floor_height=floor)
    warn_if_no_contact(contacts.in_contact, args.coordinates, "check that the coordinates belong to this model (its names, "
                       "units and the motion's floor), and --floor-height")
    options = {} if args.mu is None else {"mu": float(args.mu)}
    if getattr(args, "matching", None):
        options["matching"] = args.matching
    loads = estimate_grf(model, kin, contacts=contacts, **options)
    mot, xml = out / f"{args.name}.mot", out / f"{args.name}.xml"
    unm, js = out / f"{args.name}_unmatched.sto", out / f"{args.name}_summary.json"
    info = loads.info
    bw = model.total_mass * float(np.linalg.norm(model.gravity_W))
    summary = {
        "model": str(args.model),
        "coordinates": str(args.coordinates),
        "n_frames": len(loads.times),
        "derivative_method": kin.derivative_method,
        "wrench_method": info["wrench_method"],
        "body_weight_n": bw,
        "contacts": {s: _intervals(loads.times, loads.in_contact[:, k]) for k, s in enumerate(loads.sides)},
        "floor_height_m": contacts.floor_height,
        "floor_source": contacts.floor_source,
        "contact_thresholds": {"height_on_m": contacts.height_on, "height_off_m": contacts.height_off,
                               "speed_on_m_s": contacts.speed_on, "speed_off_m_s": contacts.speed_off,
                               "ground_velocity_m_s": contacts.info["ground_velocity"][:2].tolist()},
        "solver": {k: info[k] for k in ("matching", "status", "iterations", "solve_s", "total_s", "n_variables", "n_constraints", "mu", "n_facets",
                                         "regularization", "smoothness_time", "constraint_violation")},
        "unmatched": {"force_rms_n": info["unmatched_force_rms"], "force_rms_percent_bw": 100 * info["unmatched_force_rms"] / bw,
                      "moment_rms_nm": info["unmatched_moment_rms"], "frames": info["unmatched_frames"],
                      "about_floor_rms": {"moment_nm": np.sqrt(np.mean(info["unmatched_about_floor_W"][:, :3] ** 2, axis=0)).tolist(),
                                          "force_n": np.sqrt(np.mean(info["unmatched_about_floor_W"][:, 3:] ** 2, axis=0)).tolist()},
                      "no_contact_frames": info["no_contact_frames"]},
        "files": [str(mot), str(xml), str(unm)],
        "wall_s": time.perf_counter() - t0,
    }
    with output_folder(out) as tmp:
        write_grf(loads, tmp, stem=args.name)
        write_unmatched(loads, tmp / unm.name)
        atomic_write_text(tmp / js.name, json.dumps(jsonable(summary), indent=2) + "\n")
    print(f"gaitopt grf: {len(loads.times)} frames {loads.times[0]:.3f}-{loads.times[-1]:.3f} s, model {model.name} ({model.total_mass:.1f} kg)")
    print(f"  derivatives: {kin.derivative_method}")
    for s, iv in summary["contacts"].items():
        print(f"  contact {s}: " + (", ".join(f"{a:.3f}-{b:.3f} s" for a, b in iv) or "none"))
    print(f"  QP ({info['matching']} matching): {info['status']}, {info['iterations']} iterations, {info['solve_s'] * 1e3:.0f} ms; unmatched force RMS "
          f"{info['unmatched_force_rms']:.1f} N ({summary['unmatched']['force_rms_percent_bw']:.1f} %BW)")
    for p in (mot, xml, unm, js):
        print(f"  wrote {p}")
    return 0
