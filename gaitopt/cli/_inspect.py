"""``gaitopt inspect FILE [--json]``: what a .c3d, .trc, .mot or .sto file holds.

Prints frames, marker rate, marker names with their missing fraction, the lab's vertical axis,
force plates (type, rate, peak vertical force, contact intervals above 20 N), events and subject
mass/height. ``--json`` prints the same as one JSON object (keys documented in the README).
"""

from __future__ import annotations

import json
import warnings

from gaitopt.cli import axis_argument, positive_float
from gaitopt.errors import UnsupportedFileError


def register(subparsers) -> None:
    """Add the ``inspect`` sub-command."""
    p = subparsers.add_parser("inspect", help="summarise a .c3d/.trc/.mot/.sto file",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("file", help=".c3d, .trc, .mot or .sto file")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--threshold", type=positive_float, default=20.0, help="plate contact threshold, N (> 0, default 20)")
    p.add_argument("--vertical-axis", type=axis_argument, default=None, help="override the lab's up axis, e.g. +y (a negative axis needs '=': --vertical-axis=-y)")
    p.set_defaults(func=run)


def _text(s: dict, warns: list) -> str:
    span = s.get("time_range_s")
    lines = [f"file:            {s['source']}",
             f"frames:          {s['n_frames']} at {s['marker_rate_hz']:g} Hz ({s['duration_s']:.3f} s"
             + (f", {span[0]:.3f}-{span[1]:.3f} s)" if span else ")")]
    if s.get("vertical_axis"):
        lines.append(f"vertical axis:   {s['vertical_axis']} (lab frame)")
    if "columns" in s:
        lines.append(f"columns:         {len(s['columns'])} (inDegrees={'yes' if s['in_degrees'] else 'no'}): "
                     + ", ".join(s["columns"][:12]) + (" ..." if len(s["columns"]) > 12 else ""))
    if s["marker_names"]:
        lines.append(f"markers:         {len(s['marker_names'])}")
        for n in s["marker_names"]:
            lines.append(f"  {n:<24s} missing {100 * s['missing_fraction'][n]:5.1f} %")
    lines.append(f"force plates:    {len(s['forceplates'])}")
    for p in s["forceplates"]:
        iv = ", ".join(f"[{a:.3f}, {b:.3f}]" for a, b in p["contacts"]) or "none"
        lines.append(f"  plate {p['index']}: type {p['type']}, {p['rate_hz']:g} Hz, peak vertical "
                     f"{p['peak_vertical_force_n']:.1f} N, contacts {iv}")
    lines.append(f"events:          {len(s['events'])}")
    for e in s["events"]:
        lines.append(f"  {e['time_s']:8.3f} s  {e['side']}  {e['kind']}")
    sub = s["subject"]
    lines.append("subject:         " + ("unknown" if sub is None else
                 f"mass {format(sub['mass_kg'], '.1f') if sub['mass_kg'] is not None else '?'} kg, "
                 f"height {format(sub['height_m'], '.3f') if sub['height_m'] is not None else '?'} m"))
    for w in warns:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def run(args) -> int:
    """Run ``gaitopt inspect``."""
    suffix = args.file.lower().rsplit(".", 1)[-1] if "." in args.file else ""
    if suffix not in ("c3d", "trc", "mot", "sto"):
        raise UnsupportedFileError(f"{args.file}: cannot inspect .{suffix or '?'} files; expected .c3d, .trc, .mot or .sto")
    kw = {"vertical_axis": args.vertical_axis} if args.vertical_axis and suffix in ("c3d", "trc") else {}
    if suffix == "c3d":
        s, warns = _summarize_c3d_in_child(args.file, args.threshold, kw)
    else:
        # deferred: building the parser (gaitopt --help) must not load numpy or Drake
        from gaitopt.io._export import summarize_file

        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            s = summarize_file(args.file, threshold_n=args.threshold, **kw)
        warns = [str(w.message) for w in rec]
    if args.json:
        s = dict(s, warnings=warns)
        print(json.dumps(s, indent=2))
    else:
        print(_text(s, warns))
    return 0


def _summarize_c3d_in_child(path: str, threshold_n: float, kw: dict):
    """Summarise a C3D file entirely in the guarded child process (memory limit, timeout, crash = one-line error).

    The child imports numpy, ezc3d and the reader, reads and summarises; this process only starts it and
    prints, so ``gaitopt inspect`` costs one Python start more than reading the file with ezc3d itself.
    The same checks and messages as :func:`gaitopt.io.read_c3d` (which runs ezc3d in a child of its own).
    """
    import os
    import subprocess
    import sys
    import tempfile

    from pathlib import Path

    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt import _c3d_spawn
    from gaitopt import errors as E

    p = Path(path)  # the checks of gaitopt.io.files.check_readable, without importing gaitopt.io (numpy)
    if not p.exists():
        raise E.InputFileError(f"{p}: C3D file not found; check the path")
    if p.is_dir():
        raise E.InputFileError(f"{p}: is a folder, expected a C3D file")
    if p.stat().st_size == 0:
        raise E.InputFileError(f"{p}: C3D file is empty (0 bytes); re-export it from the capture software")
    timeout, mem = _c3d_spawn.limits(p.stat().st_size)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    with tempfile.TemporaryDirectory(prefix="gaitopt_inspect_") as td:
        out = os.path.join(td, "summary.json")
        args = [sys.executable, "-m", "gaitopt.cli._inspect", str(p), repr(float(threshold_n)), kw.get("vertical_axis") or "", out, str(mem)]
        try:
            proc = subprocess.run(args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=timeout, env=env)
        except subprocess.TimeoutExpired:
            raise E.InputFileError(f"{p}: reading this C3D file took more than {timeout:.0f} s and was stopped; the file is "
                                   "probably corrupt") from None
        if proc.returncode < 0:
            raise E.InputFileError(f"{p}: the C3D reader (ezc3d) crashed on this file (signal {-proc.returncode}); the file is "
                                   "corrupt or non-standard: re-export it from the capture software")
        if proc.returncode != 0 or not os.path.exists(out):
            tail = proc.stderr.decode("utf-8", "replace").strip().splitlines()[-1:] or ["no message"]
            raise E.InputFileError(f"{p}: the C3D reader failed (exit {proc.returncode}): {tail[0]}")
        with open(out, encoding="utf-8") as f:
            result = json.load(f)
    if "error" in result:
        cls = getattr(E, result["error"], None)
        raise (cls if isinstance(cls, type) and issubclass(cls, E.GaitoptError) else E.InputFileError)(result["message"])
    return result["ok"], result["warnings"]


def _child_main(argv: list) -> int:
    """Child side of :func:`_summarize_c3d_in_child`: ``FILE THRESHOLD AXIS OUT.json MEM_LIMIT``."""
    path, threshold, axis, out, mem = argv
    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt.io._c3d_child import _limit_memory

    _limit_memory(int(mem))
    from gaitopt.errors import GaitoptError
    from gaitopt.io._export import summarize_file

    try:
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            s = summarize_file(path, threshold_n=float(threshold), isolate=False, **({"vertical_axis": axis} if axis else {}))
        result = {"ok": s, "warnings": [str(w.message) for w in rec]}
    except GaitoptError as e:
        result = {"error": type(e).__name__, "message": str(e)}
    except MemoryError:
        result = {"error": "InputFileError", "message": f"{path}: corrupt C3D file: it declares more data than can be read "
                                                        "(out of memory); re-export it from the capture software"}
    with open(out + ".part", "w", encoding="utf-8") as f:
        json.dump(result, f)
    import os

    os.replace(out + ".part", out)
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(_child_main(sys.argv[1:]))
