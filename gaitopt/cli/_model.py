"""``gaitopt model info NAME_OR_PATH``: what a model contains (bodies, coordinates, markers, mass)."""

from __future__ import annotations

import json
import math
import sys

from gaitopt.cli import height_m, mass_kg


def register(subparsers) -> None:
    """Add the ``model`` sub-command (``info``)."""
    p = subparsers.add_parser("model", help="inspect models (shipped names, .osim, .sdf, .urdf)",
                              description="Inspect models: `gaitopt model info NAME_OR_PATH [--json]`.")
    sub = p.add_subparsers(dest="model_command", metavar="ACTION")
    info = sub.add_parser("info", help="print bodies, coordinates (units, ranges), markers, contacts and mass",
                          description="Print the bodies, coordinates (units, ranges, defaults), markers, foot contacts and "
                                      "mass of a shipped model (humanoid, humanoid_female) or of any .osim/.sdf/.urdf file.")
    info.add_argument("model", metavar="NAME_OR_PATH", help="shipped model name or model file")
    info.add_argument("--height", type=height_m, default=None, help="body height in m (shipped models)")
    info.add_argument("--mass", type=mass_kg, default=None, help="body mass in kg (shipped models)")
    info.add_argument("--json", action="store_true", help="print one JSON document (SI units) instead of text")
    info.set_defaults(func=_info)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def model_summary(model) -> dict:
    """A JSON-ready description of a model, SI units (rad, m, kg).

    Parameters
    ----------
    model : gaitopt.model.Model

    Returns
    -------
    dict
    """
    from pydrake.multibody.tree import BodyIndex

    plant = model.plant
    bodies = []
    for name in model.body_names:
        b = plant.GetBodyByName(name)
        bodies.append({"name": name, "mass_kg": float(b.default_mass())})

    def num(x):
        x = float(x)
        return x if math.isfinite(x) else (None if math.isnan(x) else ("inf" if x > 0 else "-inf"))

    coords = [
        {
            "name": c.name,
            "unit": c.unit,
            "lower": num(c.lower),
            "upper": num(c.upper),
            "default": num(c.default),
            "locked": bool(c.locked),
            "clamped": bool(getattr(c, "clamped", False)),
            "floating": c.name in model.floating_coordinates,
        }
        for c in model.coordinates
    ]
    coupled = model.metadata.get("coupled_coordinates", {})
    markers = [{"name": m.name, "body": m.body, "p_BM_m": [float(v) for v in m.p_BM], "fixed": bool(m.fixed)} for m in model.markers]
    contacts = [
        {"side": s, "body": c.body, "points": [{"name": n, "body": b, "p_BC_m": [float(v) for v in p]} for n, b, p in zip(c.point_names, c.point_bodies, c.p_BC)]}
        for s, c in model.contacts.items()
    ]
    jc = model.joint_centers(model.default_q)
    return {
        "name": model.name,
        "source": model.source,
        "total_mass_kg": float(model.total_mass),
        "gravity_W_m_s2": [float(v) for v in model.gravity_W],
        "n_coordinates": model.nq,
        "n_drake_dofs": int(model.nq_drake),
        "bodies": bodies,
        "coordinates": coords,
        "floating_coordinates": list(model.floating_coordinates),
        "coupled_coordinates": {d: v["independent"] for d, v in coupled.items()},
        "markers": markers,
        "contacts": contacts,
        "joint_centers_default_pose_W_m": {k: [float(x) for x in v] for k, v in jc.items()},
        "com_default_pose_W_m": [float(v) for v in model.com_position(model.default_q)],
    }


def _fmt_range(c):
    if c["unit"] == "rad":
        f = lambda x: "-inf" if x == "-inf" else ("inf" if x == "inf" else f"{math.degrees(x):.1f}")  # noqa: E731
        return f"[{f(c['lower'])}, {f(c['upper'])}] deg", f"{math.degrees(c['default']):.2f} deg"
    f = lambda x: x if isinstance(x, str) else f"{x:.3f}"  # noqa: E731
    return f"[{f(c['lower'])}, {f(c['upper'])}] m", f"{c['default']:.4f} m"


def _info(args) -> int:
    import numpy as np

    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt.model import load_model

    model = load_model(args.model, height_m=args.height, mass_kg=args.mass)
    s = model_summary(model)
    if args.json:
        json.dump(s, sys.stdout, indent=1)
        sys.stdout.write("\n")
        return 0
    out = []
    w = out.append
    w(f"model {s['name']}  ({s['source']})")
    w(f"total mass {s['total_mass_kg']:.3f} kg   gravity (world, Z up) {np.round(s['gravity_W_m_s2'], 5).tolist()} m/s²")
    w(f"{s['n_coordinates']} coordinates over {s['n_drake_dofs']} Drake single-DoF joints; floating: {', '.join(s['floating_coordinates']) or '-'}")
    if s["coupled_coordinates"]:
        w("coupled (eliminated) coordinates: " + ", ".join(f"{d} <- f({i})" for d, i in s["coupled_coordinates"].items()))
    w("")
    w(f"bodies ({len(s['bodies'])}):")
    for b in s["bodies"]:
        w(f"  {b['name']:<24s} {b['mass_kg']:9.4f} kg")
    w("")
    w(f"coordinates ({len(s['coordinates'])}):")
    w(f"  {'name':<24s} {'unit':<4s} {'range':<26s} {'default':<14s} flags")
    for c in s["coordinates"]:
        rng, d = _fmt_range(c)
        flags = ",".join(f for f, on in (("locked", c["locked"]), ("clamped", c["clamped"]), ("floating", c["floating"])) if on)
        w(f"  {c['name']:<24s} {c['unit']:<4s} {rng:<26s} {d:<14s} {flags}")
    w("")
    w(f"markers ({len(s['markers'])}):")
    for m in s["markers"]:
        p = m["p_BM_m"]
        w(f"  {m['name']:<20s} on {m['body']:<14s} at [{p[0]: .4f} {p[1]: .4f} {p[2]: .4f}] m{'  fixed' if m['fixed'] else ''}")
    w("")
    w(f"contacts ({len(s['contacts'])} feet):")
    for c in s["contacts"]:
        w(f"  {c['side']}: " + ", ".join(f"{p['name']}@{p['body']}" for p in c["points"]))
    w("")
    w("joint centres at the default pose (world, m):")
    for k, v in s["joint_centers_default_pose_W_m"].items():
        w(f"  {k:<20s} [{v[0]: .4f} {v[1]: .4f} {v[2]: .4f}]")
    print("\n".join(out))
    return 0
