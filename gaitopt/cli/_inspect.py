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
    lines = [f"file:            {s['source']}",
             f"frames:          {s['n_frames']} at {s['marker_rate_hz']:g} Hz ({s['duration_s']:.3f} s)",
             f"vertical axis:   {s['vertical_axis']} (lab frame)"]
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
                 f"mass {sub['mass_kg'] if sub['mass_kg'] is not None else '?'} kg, "
                 f"height {sub['height_m'] if sub['height_m'] is not None else '?'} m"))
    for w in warns:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def run(args) -> int:
    """Run ``gaitopt inspect``."""
    from gaitopt.cli import start_reading_c3d

    start_reading_c3d(args.file)
    from gaitopt.io._export import summarize_file

    suffix = args.file.lower().rsplit(".", 1)[-1] if "." in args.file else ""
    if suffix not in ("c3d", "trc", "mot", "sto"):
        raise UnsupportedFileError(f"{args.file}: cannot inspect .{suffix or '?'} files; expected .c3d, .trc, .mot or .sto")
    kw = {"vertical_axis": args.vertical_axis} if args.vertical_axis and suffix in ("c3d", "trc") else {}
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
