"""``report.html``: one self-contained page for a person, leading with the gait results.

Order: headline (trial, subject, model, warnings in plain words, link to the 3D replay) → spatio-temporal
table beside the key gait-cycle plot → cycle-normalised kinematics and kinetics (left/right, mean ± SD) →
estimated vs measured GRF → gait events and how their sources agree → data quality (marker errors;
pelvis residuals against the Hicks et al. 2015 limits, pass/fail) → figures over time → the raw
``summary.json`` collapsed at the end.  Figures are inline SVG (or embedded PNG for older callers); the page
loads nothing from the network.
"""

from __future__ import annotations

import base64
import html
import json
import os
from pathlib import Path
from typing import Mapping, Sequence

from gaitopt.io.files import atomic_write_text
from gaitopt.plots import consistent_residuals_svg, cycles_svg

__all__ = ["write_report", "atomic_write_text", "plain_warnings"]
# ``atomic_write_text`` is re-exported from :mod:`gaitopt.io.files` (the one atomic writer) for older callers.

_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:0 auto;padding:0.6em 1.4em;max-width:1500px;color:#222}
h1{font-size:1.45em;margin:0.2em 0 0.3em}h2{font-size:1.15em;border-bottom:1px solid #ccc;margin-top:1.4em}
.headline{display:flex;flex-wrap:wrap;gap:0.3em 2em;align-items:baseline;font-size:14px;margin-bottom:0.4em}
.headline b{color:#555;font-weight:600}
.warn{background:#fff4e5;border-left:4px solid #f0a030;padding:0.3em 0.8em;margin:0.3em 0;font-size:13px}
.warn ul{margin:0.2em 0;padding-left:1.2em}
.ok{background:#eef8ee;border-left:4px solid #4a4;padding:0.3em 0.8em;margin:0.3em 0;font-size:13px}
.top{display:flex;flex-wrap:wrap;gap:1.2em;align-items:flex-start}
.top>div{flex:1 1 420px;min-width:380px}
table{border-collapse:collapse;margin:0.3em 0 1em}td,th{border:1px solid #bbb;padding:2px 7px;font-size:13px;vertical-align:top}
th{background:#eee;text-align:left}td.n{text-align:right;font-variant-numeric:tabular-nums}
.pass{color:#1a7f1a;font-weight:600}.fail{color:#b22;font-weight:600}
a.replay{display:inline-block;background:#1f77b4;color:#fff;padding:3px 10px;border-radius:4px;text-decoration:none;font-size:13px}
figure{margin:0.4em 0 1em}figcaption{font-size:12px;color:#555}img{max-width:100%;border:1px solid #ddd}
details{margin:1em 0}pre{font-size:11px;background:#f6f6f6;padding:0.6em;overflow:auto}
"""

_ST_ROWS = (
    ("cadence_steps_per_min", "Cadence", "steps/min", 1),
    ("walking_speed_m_s", "Gait speed", "m/s", 2),  # walking or running
    ("stride_time_s", "Stride time", "s", 2),
    ("step_time_s", "Step time", "s", 2),
    ("stride_length_m", "Stride length", "m", 2),
    ("step_length_m", "Step length", "m", 2),
    ("step_width_m", "Step width", "m", 3),
    ("stance_percent", "Stance", "% cycle", 1),
    ("swing_percent", "Swing", "% cycle", 1),
    ("double_support_percent", "Double support", "% cycle", 1),
)


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)) and all(isinstance(x, (int, float)) for x in v):
        return ", ".join(_fmt(x) for x in v)
    if isinstance(v, dict):
        return "<br>".join(f"{html.escape(str(k))}: {_fmt(x)}" for k, x in v.items())
    return html.escape(str(v))


def _table(rows: Sequence[Sequence], header: Sequence[str] | None = None, *, raw: bool = False) -> str:
    out = ["<table>"]
    if header:
        out.append("<tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr>")
    for r in rows:
        cells = []
        for c in r:
            if raw and isinstance(c, str):
                cells.append(f"<td>{c}</td>")
            elif isinstance(c, (int, float)) and not isinstance(c, bool):
                cells.append(f"<td class='n'>{_fmt(c)}</td>")
            else:
                cells.append(f"<td>{_fmt(c)}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _figure(path) -> str:
    """A figure file as inline HTML: SVG text inline, PNG as a base64 ``<img>``."""
    p = Path(path)
    cap = html.escape(p.stem.replace("_", " "))
    if p.suffix.lower() == ".svg":
        svg = p.read_text(encoding="utf-8")
        svg = svg[svg.find("<svg"):]
        return f"<figure id='fig-{html.escape(p.stem)}'>{svg}</figure>"
    data = base64.b64encode(p.read_bytes()).decode("ascii")
    return f"<h3>{cap}</h3><img alt='{html.escape(p.name)}' src='data:image/png;base64,{data}'>"


def _pm(m, sd, nd) -> str:
    if m is None:
        return "–"
    return f"{m:.{nd}f}" + (f" ± {sd:.{nd}f}" if sd is not None else "")


def plain_warnings(summary: Mapping) -> list:
    """What a reader should know about a run, in plain words (from ``summary.json`` content).

    Parameters
    ----------
    summary : mapping
        A run's summary (see the README's ``summary.json`` table).

    Returns
    -------
    list of str
    """
    w = []
    m = summary.get("model") or {}
    if m.get("mass_source"):
        w.append(f"The file gives no subject mass: {m.get('mass_kg', 0):.1f} kg was taken from the force plates. Forces and moments scale with it.")
    elif m.get("mass_unknown"):
        why = ("there are no plates" if m.get("mass_plates_frames") is None else
               f"the plates carry the whole body in too few frames to weigh it ({m['mass_plates_frames']})")
        w.append(f"The file gives no subject mass and {why}: the model's default mass is used, so every force and moment "
                 "is only as right as that guess (pass --mass).")
    ik = summary.get("ik") or {}
    if ik.get("trunk_held_upright"):
        w.append("No marker sees the trunk: it is held upright in space, not measured.")
    if ik.get("n_unsupported_frames"):
        w.append(f"{ik['n_unsupported_frames']} frames bridge marker gaps (pose interpolated there, left out of the residuals).")
    rms, mx = summary.get("marker_rms_m"), summary.get("marker_max_m")
    if isinstance(rms, (int, float)) and rms > 0.02:
        w.append(f"Mean marker error is {100 * rms:.1f} cm: the model fits the markers poorly (labels, marker set or calibration).")
    elif isinstance(mx, (int, float)) and mx > 0.04:
        w.append(f"The largest marker error is {100 * mx:.1f} cm (OpenSim's guidance for IK: below 4 cm): see marker_errors.sto "
                 "for the marker and the frames.")
    cyc = summary.get("cycles") or {}
    n = cyc.get("n_cycles") or {}
    if n and min(n.get("L", 0), n.get("R", 0)) == 0:
        miss = [s for s in ("L", "R") if not n.get(s)]
        if len(miss) == 2:
            w.append("No complete stride on either side: the gait-cycle curves and spatio-temporal parameters are missing.")
        else:
            w.append(f"No complete stride on the {'left' if miss == ['L'] else 'right'} side: its gait-cycle curves and "
                     "spatio-temporal parameters are missing.")
    measured = (summary.get("residuals") or {}).get("measured")
    if summary.get("grf") is None and measured is None:
        w.append("No force plates (or --grf estimated): ground reaction forces are estimated from the kinematics only and cannot be checked.")
    said = {"mass": bool(m.get("mass_source") or m.get("mass_unknown")), "gaps": bool(ik.get("n_unsupported_frames"))}
    for text in summary.get("warnings") or ():
        # the run's own words for what is said above in plain words
        if (said["mass"] and "no subject mass" in text) or (said["gaps"] and "bridg" in text and "gap" in text):
            continue
        w.append(text)
    return w


def _headline(summary: Mapping, results, title: str, replay: bool = True) -> str:
    src = Path(str(summary.get("source", "trial"))).name
    m = summary.get("model") or {}
    subj = None
    if results is not None and getattr(results.trial, "subject", None) is not None:
        subj = results.trial.subject
    parts = [f"<span><b>Trial</b> {html.escape(src)}</span>"]
    who = []
    if subj is not None and subj.name:
        who.append(html.escape(str(subj.name)))
    mass = m.get("mass_kg") or (subj.mass_kg if subj is not None else None)
    height = m.get("height_m") or (subj.height_m if subj is not None else None)
    if mass:
        who.append(f"{mass:.1f} kg" + (" (the model's default: no mass given)" if m.get("mass_unknown") else ""))
    if height:
        who.append(f"{height:.2f} m")
    parts.append(f"<span><b>Subject</b> {', '.join(who) or 'unknown'}</span>")
    model = html.escape(str(m.get("model", "?")))
    if m.get("calibrated"):
        model += f" (calibrated on {html.escape(Path(str(m.get('calibration_source', 'the trial'))).name)})"
    parts.append(f"<span><b>Model</b> {model}</span>")
    nf = summary.get("n_frames")
    tr = (summary.get("ik") or {}).get("time_range_s")
    if nf:
        parts.append(f"<span><b>Frames</b> {nf}" + (f" ({tr[0]:.2f}–{tr[1]:.2f} s)" if tr else "") + "</span>")
    if replay:  # the link only where the run writes replay.html (not with --no-replay)
        parts.append("<span><a class='replay' href='replay.html'>Open the 3D replay ▸</a></span>")
    out = [f"<h1>{html.escape(title)}</h1>", "<div class='headline'>" + "".join(parts) + "</div>"]
    w = plain_warnings(summary)
    failed = _failed_residuals(summary, _residual_limits(results))
    if failed:  # the rule for inverse dynamics of measured motion (OpenSim's ID on subject01: 56.7 N RMS, 158 N peak), so last
        then = ("the consistent reconstruction below solved for a motion and loads that agree" if summary.get("consistent") else
                "gaitopt run --consistent solves for a motion and loads that agree")
        w.append(f"The pelvis residuals of IK + ID with the {' and the '.join(failed)} GRF exceed the Hicks et al. (2015) limits, as "
                 f"inverse dynamics of measured motion usually does (OpenSim's ID too): the loads and the motion disagree; {then} "
                 "(see the residuals under data quality).")
    if w:
        out.append("<div class='warn'><b>Read this first</b><ul>" + "".join(f"<li>{html.escape(x)}</li>" for x in w) + "</ul></div>")
    else:
        out.append("<div class='ok'>No warnings: the run warned of nothing, the markers fit well and the residuals are within the "
                   "documented limits.</div>")
    return "\n".join(out)


def _spatiotemporal_table(st: Mapping | None) -> str:
    if not st:
        return "<p>No spatio-temporal parameters (no complete stride detected).</p>"
    n = st.get("n_strides", {})
    rows = []
    for key, label, unit, nd in _ST_ROWS:
        rows.append((f"{label} ({unit})", _pm(st["L"].get(key), st["L"].get(f"{key}_sd"), nd), _pm(st["R"].get(key), st["R"].get(f"{key}_sd"), nd),
                     _pm(st["overall"].get(key), None, nd)))
    head = ("parameter", f"left (n={n.get('L', 0)})", f"right (n={n.get('R', 0)})", "overall")
    return "<table id='spatiotemporal'>" + _table(rows, head)[len("<table>"):]


def _events_table(ev: Mapping | None) -> str:
    if not ev:
        return ""
    rows = []
    for pair, kinds in (ev.get("comparison") or {}).items():
        for kind, d in kinds.items():
            med = d.get("median_abs_dt_s")
            mx = d.get("max_abs_dt_s")
            mean = d.get("mean_dt_s")
            rows.append((pair, kind.replace("_", " "), f"{d.get('n_matched', 0)} / {d.get('n_reference', 0)}",
                         "–" if med is None else f"{1000 * med:.0f}", "–" if mx is None else f"{1000 * mx:.0f}",
                         "–" if mean is None else f"{1000 * mean:+.0f}"))
    counts = ", ".join(f"{s}: {v.get('n', 0)}" for s, v in (ev.get("by_source") or {}).items())
    out = [f"<p>Events per source: {html.escape(counts)}. Cycles are cut at {html.escape(str(ev.get('used_from', '')))}.</p>"]
    if rows:
        out.append(_table(rows, ("sources", "event", "paired", "median |Δt| (ms)", "max |Δt| (ms)", "mean Δt (ms)")))
    return "\n".join(out)


def _residual_limits(results) -> dict:
    """Hicks et al. (2015) pelvis residual limits per loads (``"estimated"``/``"measured"``: (force N, moment N·m))."""
    limits = {}
    if results is not None:
        for k, jl in (("estimated", results.id_estimated), ("measured", results.id_measured)):
            h = ((jl.info.get("residuals") or {}).get("hicks2015") if jl is not None else None) or {}
            if h.get("force_limit_n"):
                limits[k] = (h["force_limit_n"], h["moment_limit_nm"])
    return limits


def _limits_for(limits: dict, key: str):
    return limits.get("measured" if key == "measured" else "estimated") or limits.get("estimated") or limits.get("measured")


def _failed_residuals(summary: Mapping, limits: dict) -> list:
    """The loads (``"measured"``, ``"estimated"``) whose pelvis residual peaks exceed their limits."""
    out = []
    for k in ("measured", "estimated"):
        r, lim = (summary.get("residuals") or {}).get(k) or {}, _limits_for(limits, k)
        if lim and r.get("force_peak_n") is not None and (r["force_peak_n"] > lim[0] or r["moment_peak_nm"] > lim[1]):
            out.append(k)
    return out


def _quality(summary: Mapping, results) -> str:
    out = []
    rms, mx = summary.get("marker_rms_m"), summary.get("marker_max_m")
    if rms is not None:
        out.append(f"<p>Marker fit: mean RMS error <b>{100 * rms:.2f} cm</b>, largest single error {100 * (mx or 0):.2f} cm "
                   f"(OpenSim's guidance for IK: RMS below 2 cm, maximum below 4 cm).</p>")
    res = summary.get("residuals") or {}
    rows = []
    limits = _residual_limits(results)
    for k, label in (("estimated", "estimated GRF"), ("measured", "measured GRF (frames with every foot on a plate)"),
                     ("estimated_on_measured_frames", "estimated GRF, same frames")):
        r = res.get(k)
        if not r or r.get("force_rms_n") is None:
            continue
        lim = _limits_for(limits, k)
        cells = [label, r.get("n_frames")]
        for key, li in (("force_rms_n", 0), ("force_peak_n", 0), ("moment_rms_nm", 1), ("moment_peak_nm", 1)):
            v = r[key]
            if lim:
                ok = v <= lim[li]
                cells.append(f"{v:.1f} <span class='{'pass' if ok else 'fail'}'>{'pass' if ok else 'fail'}</span>")
            else:
                cells.append(f"{v:.1f}")
        rows.append(cells)
    if rows:
        lim = limits.get("estimated") or limits.get("measured")
        txt = (f" Limits: force {lim[0]:.1f} N (5 % of the peak external force), moment {lim[1]:.1f} N·m (1 % of CoM height × peak external force)."
               if lim else "")
        out.append("<p>Pelvis residuals (the external load the model needs but the GRF do not supply) against Hicks et al. (2015)." + txt + "</p>")
        out.append(_table(rows, ("loads", "frames", "force RMS (N)", "force peak (N)", "moment RMS (N·m)", "moment peak (N·m)"), raw=True))
    g = summary.get("grf")
    if g:
        grows = []
        for side in ("l", "r"):
            if side not in g:
                continue
            for ax, name in (("z", "vertical"), ("x", "anteroposterior"), ("y", "mediolateral")):
                d = g[side].get(ax) or {}
                grows.append(({"l": "left", "r": "right"}[side], name, d.get("rmse_n"), None if d.get("rmse_bw") is None else 100 * d["rmse_bw"], d.get("r")))
        out.append("<p>Estimated vs measured GRF while the measured foot is loaded:</p>")
        out.append(_table([[a, b, "–" if c is None else f"{c:.1f}", "–" if d is None else f"{d:.1f}", "–" if e is None else f"{e:.3f}"] for a, b, c, d, e in grows],
                          ("foot", "component", "RMSE (N)", "RMSE (%BW)", "Pearson r")))
    return "\n".join(out)


# ---- dynamically consistent reconstruction (``gaitopt run --consistent``): residuals before/after ---------------------------------

def _consistent_section(summary: Mapping, results) -> str:
    """The ``consistent`` block as a figure (residual magnitudes over time, plain IK vs consistent, with the
    Hicks et al. 2015 limits) and a before/after table; empty when the run has no such block."""
    c = summary.get("consistent")
    if not c:
        return ""
    out = ["<h2 id='consistent-reconstruction'>Dynamically consistent reconstruction</h2>",
           f"<p>Kinematics, contact forces and body parameters solved together (loads: {html.escape(str(c.get('loads', '?')))}); "
           "files <code>ik_consistent.mot</code>, <code>grf_consistent.mot</code>/<code>.xml</code>, <code>id_consistent.sto</code>. "
           f"Residual statistics over {html.escape(str(c.get('residual_frames', 'interior frames')))}.</p>"]
    before = after = None
    if results is not None and getattr(results, "consistent", None) is not None:
        after = results.consistent.joint_loads
        before = results.id_measured if results.id_measured is not None else results.id_estimated
    if before is not None and after is not None:
        h = (before.info.get("residuals") or {}).get("hicks2015") or {}
        lim = (h["force_limit_n"], h["moment_limit_nm"]) if h.get("force_limit_n") else None
        out.append(f"<figure id='fig-residuals_consistent'>{consistent_residuals_svg(before, after, limits=lim)}</figure>")
    res = c.get("residuals") or {}
    b, a = res.get("before") or {}, res.get("after") or {}

    def num(d, key, scale=1.0, nd=1):
        v = d.get(key)
        return "–" if v is None else f"{scale * v:.{nd}f}"

    rows = [("pelvis residual force RMS (N)", num(b, "force_rms_n"), num(a, "force_rms_n", nd=2)),
            ("pelvis residual force RMS (%BW)", num(b, "force_rms_percent_bw", nd=2), num(a, "force_rms_percent_bw", nd=3)),
            ("pelvis residual force peak (N)", num(b, "force_peak_n"), num(a, "force_peak_n", nd=2)),
            ("pelvis residual moment RMS (N·m)", num(b, "moment_rms_nm"), num(a, "moment_rms_nm", nd=2)),
            ("pelvis residual moment peak (N·m)", num(b, "moment_peak_nm"), num(a, "moment_peak_nm", nd=2))]
    mk = c.get("marker_rms_m") or {}
    rows.append(("marker RMS (mm)", num(mk, "before", 1000.0, 2), num(mk, "after", 1000.0, 2)))
    p = c.get("parameters") or {}
    tm = p.get("total_mass_kg") or {}
    rows.append((f"total mass (kg; mass scale {p.get('mass_scale', 1.0):.4f})", num(tm, "before", nd=2), num(tm, "after", nd=2)))
    c0, dc = p.get("trunk_com_before_m"), p.get("trunk_com_offset_m")
    if c0 is not None and dc is not None:
        rows.append((f"{p.get('trunk_body', 'trunk')} CoM in its body frame (mm)", ", ".join(f"{1000 * v:.1f}" for v in c0),
                     ", ".join(f"{1000 * (v + d):.1f}" for v, d in zip(c0, dc))))
    rows.append(("largest joint-angle RMS change from plain IK (deg)", "–", f"{c.get('max_rotation_rms_change_deg', float('nan')):.2f}"))
    st = c.get("solve_time_s")
    rows.append(("solve time (s)", "–", "–" if st is None else f"{st:.2f}"))
    rows.append(("converged (iterations)", "–", f"{'yes' if c.get('converged') else 'no'} ({c.get('iterations', '?')})"))
    out.append("<table id='consistent'>" + _table(rows, ("quantity", "plain IK", "consistent"))[len("<table>"):])
    return "\n".join(out)


def write_report(path, *, title: str, summary: Mapping, figures: Sequence[str | os.PathLike] = (), tables: Mapping[str, tuple] | None = None,
                 results=None, gait=None, replay: bool = True) -> Path:
    """Write ``report.html``: headline, spatio-temporal table, gait-cycle plots, GRF, events, data quality,
    figures over time, and the raw summary collapsed at the end.

    Parameters
    ----------
    path : path-like
        Output HTML file.
    title : str
    summary : mapping
        The run's ``summary.json`` content (with the ``spatiotemporal``, ``events`` and ``cycles`` blocks of
        :mod:`gaitopt.gait` when the run has them).
    figures : sequence of path-like
        ``.svg`` files (inlined; ``cycles_*`` ones go with the gait-cycle sections) or ``.png`` files
        (embedded as base64).
    tables : mapping, optional
        ``caption -> (header, rows)`` extra tables (e.g. the demo's accuracy against the truth).
    results : gaitopt.pipeline.Results, optional
        For the subject and the residual limits.
    gait : gaitopt.gait.GaitAnalysis, optional
        For the key cycle plot next to the spatio-temporal table.
    replay : bool
        Whether ``replay.html`` is written beside the report (the headline links to it only then).

    Returns
    -------
    pathlib.Path
    """
    figs = {Path(f).stem: Path(f) for f in figures}
    parts = ["<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
             "<meta name='viewport' content='width=device-width,initial-scale=1'>",
             f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style>", "</head><body>",
             _headline(summary, results, title, replay)]
    st = summary.get("spatiotemporal")
    key = ""
    if gait is not None:
        fo = {s: (st or {}).get(s, {}).get("stance_percent") for s in ("L", "R")}
        key = cycles_svg(gait.cycles, (("knee_angle", "knee angle (deg)"), ("hip_flexion", "hip flexion (deg)"),
                                       ("ankle_angle", "ankle angle (deg)"), ("grf_vertical", "vertical GRF (%BW)")),
                         title="Key curves over the gait cycle", ncols=2, foot_off=fo)
    parts.append("<div class='top'><div><h2 style='margin-top:0.3em'>Spatio-temporal parameters</h2>" + _spatiotemporal_table(st)
                 + "<p style='font-size:12px;color:#555'>Mean ± SD over complete strides (foot strike to foot strike of one side).</p></div>"
                 + (f"<div id='key-cycles'>{key}</div>" if key else "") + "</div>")
    for stem, heading in (("cycles_kinematics", "Kinematics over the gait cycle"), ("cycles_kinetics", "Kinetics over the gait cycle"),
                          ("cycles_grf", "Ground reaction forces: estimated vs measured")):
        if stem in figs:
            parts.append(f"<h2>{heading}</h2>" + _figure(figs.pop(stem)))
            if stem == "cycles_grf" and "grf" in figs:
                parts.append(_figure(figs.pop("grf")))
    cyc = summary.get("cycles")
    if cyc:
        parts.append(f"<p style='font-size:12px;color:#555'>Strides: left {cyc['n_cycles'].get('L', 0)}, right {cyc['n_cycles'].get('R', 0)}; "
                     f"left out as partial: left {cyc['n_partial'].get('L', 0)}, right {cyc['n_partial'].get('R', 0)} "
                     "(trial ends, or a stride with an undetected event). Every cycle is 101 points (0–100 %).</p>")
    if summary.get("events"):
        parts.append("<h2>Gait events</h2>" + _events_table(summary["events"]))
    parts.append("<h2>Data quality</h2>" + _quality(summary, results))
    if "marker_errors" in figs:
        parts.append(_figure(figs.pop("marker_errors")))
    if "residuals" in figs:
        parts.append(_figure(figs.pop("residuals")))
    parts.append(_consistent_section(summary, results))
    acc = summary.get("demo_accuracy")
    if isinstance(acc, dict) and acc:
        parts.append("<h2>Accuracy against the synthetic truth</h2>")
        parts.append(_table([(k, v) for k, v in acc.items() if not isinstance(v, (dict, list))], ("quantity", "RMS error")))
    for caption, (header, rows) in (tables or {}).items():
        parts.append(f"<h2>{html.escape(caption)}</h2>")
        parts.append(_table(rows, header))
    if figs:
        parts.append("<h2>Over time</h2>")
        for f in figs.values():
            parts.append(_figure(f))
    scalars = [(k, v) for k, v in summary.items() if not isinstance(v, (dict, list))]
    nested = [(k, v) for k, v in summary.items() if isinstance(v, dict) and k not in ("events", "cycles")]
    parts.append("<details id='raw-summary'><summary><h2 style='display:inline'>Summary: all numbers (summary.json)</h2></summary>")
    parts.append(_table(scalars, ("quantity", "value")))
    for k, v in nested:
        parts.append(f"<h3>{html.escape(str(k))}</h3>")
        parts.append(_table([(kk, vv) for kk, vv in v.items()], ("key", "value")))
    parts.append("<pre>" + html.escape(json.dumps(summary, indent=1, default=str)) + "</pre></details>")
    parts.append("</body></html>")
    return atomic_write_text(path, "\n".join(parts), create_parents=True)
