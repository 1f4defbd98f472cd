"""Figures of the stage results as SVG, drawn directly from the data (no plotting library).

Each ``plot_*`` function takes stage results, writes one ``.svg`` file atomically and returns its path; the
same text is embedded inline in ``report.html`` (vector, self-contained, readable offline).  Drawing is
string formatting of polylines: the eight figures of a run on ``PiG_Motion3_FF.c3d`` (293 frames) take
about 0.5 s (profiled on the shared 2-core machine), where the matplotlib PNGs with tight bounding boxes
took most of the ~20 s ``gaitopt run`` spent writing outputs (issue #16).

:func:`svg_panels` is the one drawing primitive: a grid of small panels, each with lines (solid or dashed)
and optional shaded bands (mean ± SD of gait cycles), shared colours and a legend.
"""

from __future__ import annotations

import html
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from gaitopt.frames import STANDARD_GRAVITY
from gaitopt._files import atomic_write_text  # the standard-library base of gaitopt.io.files: a batch parent draws its study figure without the readers

__all__ = [
    "Series", "Panel", "svg_panels", "write_svg", "plot_joint_angles", "plot_grf", "plot_joint_moments", "plot_residuals",
    "plot_marker_errors", "plot_cycles", "cycles_svg", "study_cycles_svg", "STUDY_LINES", "write_figures", "consistent_residuals_svg", "SIDE_COLOURS", "CYCLE_KINEMATICS", "CYCLE_KINETICS", "CYCLE_GRF",
]

SIDE_COLOURS = {"L": "#d62728", "R": "#2ca02c"}
"""Gait-lab convention: left red, right green."""

_PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")
_DASHES = ("", "6,3", "2,2", "8,3,2,3")

_KEY_COORDS = ("hip_flexion", "hip_adduction", "hip_rotation", "knee_angle", "ankle_angle", "subtalar_angle")


@dataclass(frozen=True)
class Series:
    """One line of a panel, optionally with a shaded band.

    Attributes
    ----------
    x, y : ndarray, shape (N,)
        Data coordinates (NaN breaks the line).
    colour : str
        CSS colour.
    label : str
        Legend text (empty: not in the legend).
    dash : str
        SVG ``stroke-dasharray`` ("" solid).
    band : tuple of ndarray or None
        ``(low, high)``, each shape (N,), drawn as a translucent area (e.g. mean ± SD).
    width : float
        Line width, px.
    opacity : float
        Line opacity (1 opaque).
    tip : str
        Text shown when the pointer rests on the line (SVG ``<title>``; empty: none).
    """

    x: np.ndarray
    y: np.ndarray
    colour: str = "#1f77b4"
    label: str = ""
    dash: str = ""
    band: tuple | None = None
    width: float = 1.6
    opacity: float = 1.0
    tip: str = ""


@dataclass(frozen=True)
class Panel:
    """One small chart.

    Attributes
    ----------
    title : str
    series : tuple of Series
    xlabel, ylabel : str
    marks : tuple of (float, str)
        Vertical marker lines ``(x, colour)`` (e.g. mean foot off, % of the cycle).
    """

    title: str
    series: tuple
    xlabel: str = ""
    ylabel: str = ""
    marks: tuple = field(default_factory=tuple)


def _nice_ticks(lo: float, hi: float, n: int = 4) -> list:
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return []
    if hi <= lo:
        hi = lo + 1.0
    raw = (hi - lo) / n
    mag = 10 ** math.floor(math.log10(raw))
    step = min((m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw), default=10 * mag)
    start = math.ceil(lo / step) * step
    return [start + k * step for k in range(int((hi - start) / step + 1e-9) + 1)]


def _fmt_tick(v: float) -> str:
    if v == 0:
        return "0"
    return f"{v:.3g}"


def _range(panel: Panel) -> tuple:
    xs, ys = [], []
    for s in panel.series:
        xs.append(np.asarray(s.x, float))
        ys.append(np.asarray(s.y, float))
        if s.band is not None:
            ys += [np.asarray(b, float) for b in s.band]
    x = np.concatenate(xs) if xs else np.zeros(0)
    y = np.concatenate(ys) if ys else np.zeros(0)
    x, y = x[np.isfinite(x)], y[np.isfinite(y)]
    if not len(x):
        return 0.0, 1.0, 0.0, 1.0
    x0, x1 = float(x.min()), float(x.max())
    y0, y1 = (float(y.min()), float(y.max())) if len(y) else (0.0, 1.0)
    if y1 - y0 < 1e-9:
        y0, y1 = y0 - 1.0, y1 + 1.0
    pad = 0.05 * (y1 - y0)
    return x0, x1 if x1 > x0 else x0 + 1.0, y0 - pad, y1 + pad


def _path(px: np.ndarray, py: np.ndarray) -> str:
    """SVG path data through the finite points (NaN starts a new sub-path)."""
    ok = np.isfinite(px) & np.isfinite(py)
    out, pen = [], False
    # Python floats: formatting a numpy scalar converts it to one first, at twice the cost
    for a, b, k in zip(np.asarray(px, float).tolist(), np.asarray(py, float).tolist(), ok.tolist()):
        if not k:
            pen = False
            continue
        out.append(f"{'L' if pen else 'M'}{a:.1f},{b:.1f}")
        pen = True
    return "".join(out)


def svg_panels(panels: Sequence[Panel], *, ncols: int = 3, panel_w: int = 300, panel_h: int = 190, title: str = "",
               legend: Sequence[tuple] | None = None) -> str:
    """A grid of line charts as one SVG element (text).

    Parameters
    ----------
    panels : sequence of Panel
    ncols : int
        Panels per row.
    panel_w, panel_h : int
        Size of one panel, px.
    title : str
        Figure title (top, left).
    legend : sequence of (label, colour, dash), optional
        One shared legend under the title (default: the first panel's labelled series).

    Returns
    -------
    str
        ``<svg ...>...</svg>`` with a ``viewBox`` (it scales to its container).
    """
    n = max(len(panels), 1)
    ncols = max(1, min(ncols, n))
    nrows = int(math.ceil(n / ncols))
    top = 44 if (title or legend or any(s.label for p in panels[:1] for s in p.series)) else 8
    W, H = ncols * panel_w, top + nrows * panel_h
    ml, mr, mt, mb = 46, 8, 20, 30
    o = [f"<svg xmlns='http://www.w3.org/2000/svg' viewBox='0 0 {W} {H}' width='100%' style='max-width:{W}px' "
         f"font-family='sans-serif' font-size='11' role='img'>"]
    if title:
        o.append(f"<text x='4' y='16' font-size='14' font-weight='bold'>{html.escape(title)}</text>")
    if legend is None:
        legend = [(s.label, s.colour, s.dash) for p in panels[:1] for s in p.series if s.label]
    lx = 8
    for label, colour, dash in legend:
        o.append(f"<line x1='{lx}' y1='32' x2='{lx + 22}' y2='32' stroke='{colour}' stroke-width='2.5'"
                 + (f" stroke-dasharray='{dash}'" if dash else "") + "/>")
        o.append(f"<text x='{lx + 26}' y='36'>{html.escape(label)}</text>")
        lx += 34 + 7 * len(label)
    for k, p in enumerate(panels):
        r, c = divmod(k, ncols)
        X0, Y0 = c * panel_w + ml, top + r * panel_h + mt
        w, h = panel_w - ml - mr, panel_h - mt - mb
        x0, x1, y0, y1 = _range(p)

        def sx(x):
            return X0 + (np.asarray(x, float) - x0) / (x1 - x0) * w

        def sy(y):
            return Y0 + h - (np.asarray(y, float) - y0) / (y1 - y0) * h

        o.append(f"<g><rect x='{X0}' y='{Y0}' width='{w}' height='{h}' fill='#fff' stroke='#999' stroke-width='0.8'/>")
        o.append(f"<text x='{X0 + w / 2:.0f}' y='{Y0 - 6}' text-anchor='middle' font-weight='bold'>{html.escape(p.title)}</text>")
        for v in _nice_ticks(y0, y1):
            yy = float(sy(v))
            o.append(f"<line x1='{X0}' y1='{yy:.1f}' x2='{X0 + w}' y2='{yy:.1f}' stroke='#e4e4e4'/>"
                     f"<text x='{X0 - 4}' y='{yy + 4:.1f}' text-anchor='end'>{_fmt_tick(v)}</text>")
        for v in _nice_ticks(x0, x1, 5):
            xx = float(sx(v))
            o.append(f"<text x='{xx:.1f}' y='{Y0 + h + 13}' text-anchor='middle'>{_fmt_tick(v)}</text>")
        if y0 < 0 < y1:
            o.append(f"<line x1='{X0}' y1='{float(sy(0)):.1f}' x2='{X0 + w}' y2='{float(sy(0)):.1f}' stroke='#888' stroke-width='0.6'/>")
        for xm, colour in p.marks:
            if np.isfinite(xm) and x0 <= xm <= x1:
                o.append(f"<line x1='{float(sx(xm)):.1f}' y1='{Y0}' x2='{float(sx(xm)):.1f}' y2='{Y0 + h}' stroke='{colour}' "
                         "stroke-width='1' stroke-dasharray='3,3'/>")
        for s in p.series:
            if s.band is not None:
                lo, hi = (np.asarray(b, float) for b in s.band)
                ok = np.isfinite(lo) & np.isfinite(hi)
                if ok.sum() > 1:
                    xs = np.asarray(s.x, float)
                    pts = np.concatenate([np.column_stack([sx(xs[ok]), sy(hi[ok])]), np.column_stack([sx(xs[ok]), sy(lo[ok])])[::-1]])
                    d = "M" + "L".join(f"{a:.1f},{b:.1f}" for a, b in pts.tolist()) + "Z"
                    o.append(f"<path d='{d}' fill='{s.colour}' fill-opacity='0.18' stroke='none'/>")
        for s in p.series:
            d = _path(sx(s.x), sy(s.y))
            if d:
                o.append(f"<path d='{d}' fill='none' stroke='{s.colour}' stroke-width='{s.width:g}'"
                         + (f" stroke-dasharray='{s.dash}'" if s.dash else "")
                         + (f" stroke-opacity='{s.opacity:g}'" if s.opacity < 1 else "")
                         + (f"><title>{html.escape(s.tip)}</title></path>" if s.tip else "/>"))
        if p.xlabel:
            o.append(f"<text x='{X0 + w / 2:.0f}' y='{Y0 + h + 26}' text-anchor='middle' fill='#555'>{html.escape(p.xlabel)}</text>")
        if p.ylabel:
            o.append(f"<text transform='translate({X0 - 36},{Y0 + h / 2:.0f}) rotate(-90)' text-anchor='middle' fill='#555'>"
                     f"{html.escape(p.ylabel)}</text>")
        o.append("</g>")
    o.append("</svg>")
    return "".join(o)


def write_svg(svg: str, path: str | os.PathLike) -> Path:
    """Write SVG text to ``path`` atomically (with an XML declaration).

    Parameters
    ----------
    svg : str
        ``<svg>`` element.
    path : path-like
        Destination ``.svg``.

    Returns
    -------
    pathlib.Path
    """
    return atomic_write_text(Path(path), "<?xml version='1.0' encoding='UTF-8'?>\n" + svg + "\n", create_parents=True)


def _series_labels(items: Sequence, labels: Sequence[str] | None, attr: str, prefix: str = "") -> list[str]:
    """``labels`` as given, else each item's ``attr`` (e.g. its source), else ``f"{prefix}{i}"``."""
    if labels is not None:
        return list(labels)
    return [getattr(x, attr) or f"{prefix}{i}" for i, x in enumerate(items)]


def _pick_sided(names: Sequence[str], stems: Sequence[str]):
    """Pairs (stem, right index or None, left index or None) for coordinate stems present in names."""
    out = []
    for s in stems:
        r = names.index(f"{s}_r") if f"{s}_r" in names else None
        l = names.index(f"{s}_l") if f"{s}_l" in names else None
        if r is not None or l is not None:
            out.append((s, r, l))
    return out


def plot_joint_angles(kin, path, *, reference=None, title: str = "Joint angles over time") -> Path:
    """Hip, knee, ankle (and other sided) angles in degrees over time, right and left, optionally with a reference.

    Parameters
    ----------
    kin : gaitopt.kinematics.types.Kinematics
    path : path-like
        Output ``.svg``.
    reference : Kinematics, optional
        Truth or OpenSim's coordinates on the same names (dashed).
    title : str

    Returns
    -------
    pathlib.Path
    """
    names = list(kin.coordinate_names)
    panels = []
    for stem, r, l in _pick_sided(names, _KEY_COORDS):
        ser = []
        for idx, side in ((r, "R"), (l, "L")):
            if idx is None:
                continue
            ser.append(Series(kin.times, np.degrees(kin.q[:, idx]), SIDE_COLOURS[side], side))
            if reference is not None and names[idx] in reference.coordinate_names:
                j = reference.coordinate_names.index(names[idx])
                ser.append(Series(reference.times, np.degrees(reference.q[:, j]), SIDE_COLOURS[side], f"{side} reference", "5,3"))
        panels.append(Panel(stem, tuple(ser), "time (s)", "deg"))
    for n in names:
        if n.startswith(("pelvis_tilt", "pelvis_list", "pelvis_rotation", "lumbar_")):
            ser = [Series(kin.times, np.degrees(kin.q[:, names.index(n)]), _PALETTE[0], "")]
            if reference is not None and n in reference.coordinate_names:
                j = reference.coordinate_names.index(n)
                ser.append(Series(reference.times, np.degrees(reference.q[:, j]), _PALETTE[0], "", "5,3"))
            panels.append(Panel(n, tuple(ser), "time (s)", "deg"))
    return write_svg(svg_panels(panels, title=title), path)


def plot_grf(loads: Sequence, path, *, labels: Sequence[str] | None = None, body_weight_n: float | None = None,
             title: str = "Ground reaction forces over time") -> Path:
    """GRF per foot and component over time (rows: feet; columns: anteroposterior X, mediolateral Y, vertical Z).

    Parameters
    ----------
    loads : sequence of gaitopt.grf.types.ContactLoads
        E.g. ``[estimated, measured]``; drawn on the same axes.
    path : path-like
    labels : sequence of str, optional
        Legend labels (default: each ``source``).
    body_weight_n : float, optional
        When given, forces are drawn in %BW.
    title : str

    Returns
    -------
    pathlib.Path
    """
    sides = list(loads[0].sides)
    scale = 100.0 / body_weight_n if body_weight_n else 1.0
    unit = "%BW" if body_weight_n else "N"
    labels = _series_labels(loads, labels, "source", "loads ")
    panels = []
    for side in sides:
        for c, comp in enumerate(("X (AP)", "Y (ML)", "Z (vertical)")):
            ser = [Series(ld.times, ld.f_W[:, ld.sides.index(side), c] * scale, _PALETTE[k % 6], labels[k], _DASHES[k % 4])
                   for k, ld in enumerate(loads) if side in ld.sides]
            panels.append(Panel(f"{side.upper()} foot {comp}", tuple(ser), "time (s)", unit))
    return write_svg(svg_panels(panels, title=title), path)


def plot_joint_moments(loads: Sequence, path, *, labels: Sequence[str] | None = None,
                       title: str = "Joint moments over time (positive along each coordinate's positive direction, as OpenSim's ID)") -> Path:
    """Hip, knee, ankle, subtalar moments per kg (N·m/kg) over time, right and left, for one or more JointLoads.

    Parameters
    ----------
    loads : sequence of gaitopt.dynamics.types.JointLoads
    path : path-like
    labels : sequence of str, optional
    title : str

    Returns
    -------
    pathlib.Path
    """
    names = list(loads[0].coordinate_names)
    labels = _series_labels(loads, labels, "loads_source")
    panels = []
    for stem, r, l in _pick_sided(names, _KEY_COORDS):
        for idx in (r, l):
            if idx is None:
                continue
            ser = [Series(ld.times, ld.tau_per_kg[:, ld.coordinate_names.index(names[idx])], _PALETTE[s % 6], labels[s], _DASHES[s % 4])
                   for s, ld in enumerate(loads) if names[idx] in ld.coordinate_names]
            panels.append(Panel(f"{names[idx]} moment", tuple(ser), "time (s)", "N·m/kg"))
    return write_svg(svg_panels(panels, ncols=4, panel_w=240, title=title), path)


def plot_residuals(loads: Sequence, path, *, labels: Sequence[str] | None = None, title: str = "Pelvis residuals over time") -> Path:
    """Pelvis residual force (N) and moment (N·m) components in world, for one or more JointLoads.

    Parameters
    ----------
    loads : sequence of gaitopt.dynamics.types.JointLoads
    path : path-like
    labels : sequence of str, optional
    title : str

    Returns
    -------
    pathlib.Path
    """
    labels = _series_labels(loads, labels, "loads_source")
    panels = []
    for what, attr, unit in (("force", "residual_force_W", "N"), ("moment", "residual_moment_W", "N·m")):
        for c, ax in enumerate("XYZ"):
            ser = [Series(ld.times, getattr(ld, attr)[:, c], _PALETTE[s % 6], labels[s], _DASHES[s % 4]) for s, ld in enumerate(loads)]
            panels.append(Panel(f"{what} {ax}", tuple(ser), "time (s)", unit))
    return write_svg(svg_panels(panels, title=title), path)


def plot_marker_errors(kin, path, *, title: str = "Marker errors") -> Path:
    """Per-frame RMS and max marker error (cm) over time, and each marker's mean error (cm).

    Parameters
    ----------
    kin : gaitopt.kinematics.types.Kinematics
    path : path-like
    title : str

    Returns
    -------
    pathlib.Path
    """
    p1 = Panel("per frame", (Series(kin.times, 100 * kin.marker_rms, _PALETTE[0], "RMS"),
                             Series(kin.times, 100 * kin.marker_max, _PALETTE[1], "max")), "time (s)", "cm")
    svg = svg_panels([p1], ncols=1, panel_w=600, panel_h=200, title=title)
    import warnings

    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = 100 * np.nanmean(kin.marker_error, axis=0) if kin.marker_error is not None and kin.marker_error.size else np.zeros(0)
    bars = _bar_chart(list(kin.marker_names), np.nan_to_num(mean), "mean error per marker (cm)")
    return write_svg(_stack([svg, bars]) if len(mean) else svg, path)


def _bar_chart(names: Sequence[str], values: np.ndarray, title: str, w: int = 900, h: int = 190) -> str:
    n = max(len(names), 1)
    ml, mb, mt = 40, 70, 22
    vmax = float(np.max(values)) if len(values) and np.max(values) > 0 else 1.0
    bw = (w - ml - 10) / n
    o = [f"<svg xmlns='http://www.w3.org/2000/svg' viewBox='0 0 {w} {h}' width='100%' style='max-width:{w}px' font-family='sans-serif' font-size='10'>",
         f"<text x='{ml}' y='14' font-weight='bold' font-size='11'>{html.escape(title)}</text>"]
    ph = h - mt - mb
    for v in _nice_ticks(0, vmax):
        yy = mt + ph - v / vmax * ph
        o.append(f"<line x1='{ml}' y1='{yy:.1f}' x2='{w - 10}' y2='{yy:.1f}' stroke='#e4e4e4'/><text x='{ml - 4}' y='{yy + 3:.1f}' text-anchor='end'>{_fmt_tick(v)}</text>")
    for i, (nm, v) in enumerate(zip(names, values)):
        x = ml + i * bw
        bh = v / vmax * ph
        o.append(f"<rect x='{x + 1:.1f}' y='{mt + ph - bh:.1f}' width='{max(bw - 2, 1):.1f}' height='{bh:.1f}' fill='{_PALETTE[0]}'/>")
        o.append(f"<text transform='translate({x + bw / 2 + 3:.1f},{mt + ph + 4}) rotate(-90)' text-anchor='end'>{html.escape(nm)}</text>")
    o.append("</svg>")
    return "".join(o)


def _stack(svgs: Sequence[str]) -> str:
    """Stack SVG elements vertically inside one (each keeps its own viewBox)."""
    import re

    sizes = [tuple(map(float, re.search(r"viewBox='0 0 ([\d.]+) ([\d.]+)'", s).groups())) for s in svgs]
    W = max(w for w, _ in sizes)
    H = sum(h for _, h in sizes)
    out = [f"<svg xmlns='http://www.w3.org/2000/svg' viewBox='0 0 {W:.0f} {H:.0f}' width='100%' style='max-width:{W:.0f}px'>"]
    y = 0.0
    for s, (w, h) in zip(svgs, sizes):
        inner = s.replace("<svg ", f"<svg x='0' y='{y:.0f}' width='{w:.0f}' height='{h:.0f}' ", 1)
        inner = inner.replace(" width='100%'", "", 1)
        out.append(inner)
        y += h
    out.append("</svg>")
    return "".join(out)


def plot_cycles(cycles, variables: Sequence[tuple], path, *, title: str, ncols: int = 3, foot_off: dict | None = None,
                compare: Sequence[tuple] = ()) -> Path:
    """Gait-cycle panels: left and right mean ± SD over strides against % of the stride.

    Parameters
    ----------
    cycles : gaitopt.gait.cycles.GaitCycles
    variables : sequence of (variable, panel title)
        Variables of ``cycles`` to draw, one panel each (absent ones are skipped).
    path : path-like
        Output ``.svg``.
    title : str
    ncols : int
    foot_off : dict, optional
        ``side -> mean foot off (% of stride)``, drawn as dashed vertical lines in the side's colour.
    compare : sequence of (variable, other variable, label)
        Also draw ``other`` (e.g. measured GRF) dashed in the same panel as ``variable``.

    Returns
    -------
    pathlib.Path
    """
    return write_svg(cycles_svg(cycles, variables, title=title, ncols=ncols, foot_off=foot_off, compare=compare), path)


def cycles_svg(cycles, variables: Sequence[tuple], *, title: str, ncols: int = 3, foot_off: dict | None = None,
               compare: Sequence[tuple] = ()) -> str:
    """The SVG text of :func:`plot_cycles`.

    Parameters
    ----------
    cycles : gaitopt.gait.cycles.GaitCycles
    variables : sequence of (variable, panel title)
    title : str
    ncols : int
    foot_off : dict, optional
        ``side -> mean foot off (% of stride)``.
    compare : sequence of (variable, other variable, label)

    Returns
    -------
    str
        ``<svg>`` element, or ``""`` when none of ``variables`` has a cycle.
    """
    pct = cycles.percent
    cmp = {v: (o, lab) for v, o, lab in compare}
    panels = []
    legend = []
    for var, label in variables:
        if not any(len(cycles.get(var, s)) for s in ("L", "R")):
            continue
        ser = []
        for side in ("L", "R"):
            v = cycles.get(var, side)
            if not len(v):
                continue
            m, sd = cycles.mean_sd(var, side)
            ser.append(Series(pct, m, SIDE_COLOURS[side], f"{side} (n={len(v)})", "", (m - sd, m + sd)))
            if var in cmp:
                o, lab = cmp[var]
                vo = cycles.get(o, side)
                if len(vo):
                    mo, _ = cycles.mean_sd(o, side)
                    ser.append(Series(pct, mo, SIDE_COLOURS[side], f"{side} {lab} (n={len(vo)})", "5,3"))
        marks = tuple((foot_off[s], SIDE_COLOURS[s]) for s in ("L", "R") if foot_off and foot_off.get(s) is not None)
        panels.append(Panel(label, tuple(ser), "% of stride", cycles.units.get(var, ""), marks))
        for s in ser:
            if (s.label, s.colour, s.dash) not in legend and s.label:
                legend.append((s.label, s.colour, s.dash))
    if not panels:
        return ""
    legend = legend + [("mean ± SD; dashed vertical: foot off", "#777", "3,3")]
    return svg_panels(panels, ncols=ncols, panel_w=260, panel_h=180, title=title, legend=legend)


CYCLE_KINEMATICS = (
    ("pelvis_tilt", "pelvic tilt"), ("pelvis_list", "pelvic obliquity"), ("pelvis_rotation", "pelvic rotation"),
    ("hip_flexion", "hip flexion"), ("hip_adduction", "hip adduction"), ("hip_rotation", "hip rotation"),
    ("knee_angle", "knee angle"), ("ankle_angle", "ankle angle"), ("subtalar_angle", "subtalar inversion"),
)
CYCLE_KINETICS = (
    ("hip_flexion_moment", "hip flexion moment"), ("hip_adduction_moment", "hip adduction moment"), ("hip_rotation_moment", "hip rotation moment"),
    ("knee_angle_moment", "knee moment"), ("ankle_angle_moment", "ankle moment"), ("subtalar_angle_moment", "subtalar moment"),
    ("hip_flexion_power", "hip power"), ("knee_angle_power", "knee power"), ("ankle_angle_power", "ankle power"),
)
CYCLE_GRF = (("grf_vertical", "vertical GRF"), ("grf_ap", "anteroposterior GRF"), ("grf_ml", "mediolateral GRF"))


#: Thin lines per side and panel of :func:`study_cycles_svg`: beyond it, the trials farthest from the mean (RMS over the
#: cycle) are drawn, so that a study of hundreds of trials keeps a figure of a few MB that shows its outliers.
STUDY_LINES = 40


def study_cycles_svg(curves: dict, *, title: str, variables: Sequence[tuple] = CYCLE_KINEMATICS + CYCLE_KINETICS + CYCLE_GRF,
                     units: dict | None = None, ncols: int = 3, max_lines: int = STUDY_LINES) -> str:
    """A study's gait cycles at a glance: per variable, each trial's mean cycle as a thin line (its name shown when the
    pointer rests on it; at most ``max_lines`` per side, the trials farthest from the mean when there are more) and,
    per side, the mean ± SD of the trials' means.

    Parameters
    ----------
    curves : dict
        ``(variable, side) -> list of (label, ndarray (101,))``: per trial its mean over its cycles, % of the stride.
    title : str
    variables : sequence of (variable, panel title)
        Drawn in this order where ``curves`` has them.
    units : dict, optional
        ``variable -> unit`` for the axis labels.
    ncols : int
    max_lines : int
        Thin lines per side and panel (default :data:`STUDY_LINES`).

    Returns
    -------
    str
        ``<svg>`` element, or ``""`` when no variable has a curve.
    """
    import warnings

    units = units or {}
    panels = []
    n_trials = {"L": set(), "R": set()}
    for var, label in variables:
        ser, means = [], []
        for side in ("L", "R"):
            rows = curves.get((var, side)) or []
            if not rows:
                continue
            Y = np.array([y for _, y in rows], dtype=float)
            pct = np.linspace(0.0, 100.0, Y.shape[1])
            with np.errstate(invalid="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # a trial without the variable anywhere: NaN, not drawn
                ok = np.isfinite(Y)
                n = ok.sum(axis=0)
                m = np.where(n > 0, np.where(ok, Y, 0.0).sum(axis=0) / np.maximum(n, 1), np.nan)
                sd = np.sqrt(np.where(n > 1, (np.where(ok, Y - m, 0.0) ** 2).sum(axis=0) / np.maximum(n - 1, 1), np.nan))
                dev = np.sqrt(np.nanmean(np.where(ok, (Y - m) ** 2, np.nan), axis=1))
            shown = range(len(rows)) if len(rows) <= max_lines else np.argsort(-np.nan_to_num(dev, nan=-1.0))[:max_lines]
            for i in sorted(shown):
                name, _ = rows[i]
                # every second percent: the thin lines are the bulk of the figure
                ser.append(Series(pct[::2], Y[i, ::2], SIDE_COLOURS[side], width=0.8, opacity=0.45, tip=f"{name} ({side})"))
            n_trials[side].update(name for name, _ in rows)
            means.append(Series(pct, m, SIDE_COLOURS[side], band=(m - sd, m + sd), width=2.4, tip=f"{side}: mean ± SD of {len(rows)} trials"))
        if ser:
            panels.append(Panel(label, tuple(ser + means), "% of stride", units.get(var, "")))
    if not panels:
        return ""
    legend = [(f"{s} ({len(n_trials[s])} trials)", SIDE_COLOURS[s], "") for s in ("L", "R") if n_trials[s]]
    capped = any(len(v) > max_lines for v in n_trials.values())
    legend.append((f"thin: a trial's mean cycle{f' ({max_lines} farthest shown)' if capped else ''}; thick: mean ± SD", "#777", ""))
    return svg_panels(panels, ncols=ncols, panel_w=260, panel_h=180, title=title, legend=legend)


def write_figures(out_dir, results, *, gait=None, reference=None) -> list:
    """Every figure of a run as ``.svg`` files in ``out_dir``.

    Parameters
    ----------
    out_dir : path-like
    results : gaitopt.pipeline.Results
    gait : gaitopt.gait.GaitAnalysis, optional
        When given, the gait-cycle figures too (``cycles_kinematics.svg``, ``cycles_kinetics.svg``, ``cycles_grf.svg``).
    reference : Kinematics, optional
        Drawn dashed with the joint angles (the demo's truth).

    Returns
    -------
    list of pathlib.Path
        Cycle figures first, then the figures over time (``joint_angles``, ``grf``, ``joint_moments``,
        ``residuals``, ``marker_errors``).
    """
    out = Path(out_dir)
    r = results
    figs = []
    if gait is not None:
        cyc = gait.cycles
        st = gait.spatiotemporal
        fo = {s: (st[s] or {}).get("stance_percent") for s in ("L", "R")}
        # kinetics with the estimated GRF, the plates' (strides whose stance was on plates) dashed; the plates' alone
        # without an estimate (--grf measured)
        if any(v in cyc.variables for v, _ in CYCLE_KINETICS):
            kin_vars, kin_cmp = CYCLE_KINETICS, tuple((v, f"{v}_measured", "plates") for v, _ in CYCLE_KINETICS)
            kin_title = "Kinetics over the gait cycle (N·m/kg, W/kg): estimated GRF solid, plates dashed"
        else:
            kin_vars, kin_cmp = tuple((f"{v}_measured", lab) for v, lab in CYCLE_KINETICS), ()
            kin_title = "Kinetics over the gait cycle (N·m/kg, W/kg): the plates' loads, strides on plates"
        for name, vars_, title, cmp in (
            ("cycles_kinematics", CYCLE_KINEMATICS, "Kinematics over the gait cycle (deg)", ()),
            ("cycles_kinetics", kin_vars, kin_title, kin_cmp),
            ("cycles_grf", CYCLE_GRF, "Ground reaction force over the gait cycle (%BW): estimated solid, measured dashed",
             tuple((v, v.replace("grf_", "grf_measured_"), "measured") for v, _ in CYCLE_GRF)),
        ):
            svg = cycles_svg(cyc, vars_, title=title, foot_off=fo, compare=cmp)
            if svg:
                figs.append(write_svg(svg, out / f"{name}.svg"))
    bw = r.model.total_mass * STANDARD_GRAVITY
    figs.append(plot_joint_angles(r.kinematics, out / "joint_angles.svg", reference=reference))
    loads = [x for x in (r.grf_estimated, r.grf_measured) if x is not None]
    if loads:
        figs.append(plot_grf(loads, out / "grf.svg", labels=[x.source or "?" for x in loads], body_weight_n=bw))
    jls = [x for x in (r.id_estimated, r.id_measured) if x is not None]
    if jls:
        figs.append(plot_joint_moments(jls, out / "joint_moments.svg", labels=[f"{x.loads_source} GRF" for x in jls]))
        figs.append(plot_residuals(jls, out / "residuals.svg", labels=[f"{x.loads_source} GRF" for x in jls]))
    if r.kinematics.marker_rms is not None:
        figs.append(plot_marker_errors(r.kinematics, out / "marker_errors.svg"))
    return figs


# ---- dynamically consistent reconstruction (gaitopt.reconstruct): residuals before/after --------------------------------------

def consistent_residuals_svg(before, after, *, limits: tuple | None = None,
                             title: str = "Pelvis residuals: plain IK vs dynamically consistent") -> str:
    """Pelvis residual force (N) and moment (N·m) magnitudes over time, before and after the consistent reconstruction.

    The first and last frame are left out (their accelerations are one-sided and the reconstruction does not
    constrain them), as in the summary's ``consistent.residuals``.

    Parameters
    ----------
    before : gaitopt.dynamics.types.JointLoads
        Inverse dynamics of the plain IK with the same loads source.
    after : gaitopt.dynamics.types.JointLoads
        ``Reconstruction.joint_loads``.
    limits : tuple of float, optional
        ``(force limit N, moment limit N·m)`` (Hicks et al. 2015), drawn as dashed grey lines.
    title : str

    Returns
    -------
    str
        One ``<svg>`` element with two panels (``force``, ``moment``).
    """
    panels = []
    for k, (what, attr, unit) in enumerate((("|residual force|", "residual_force_W", "N"), ("|residual moment|", "residual_moment_W", "N·m"))):
        ser = []
        for ld, colour, label, dash in ((before, _PALETTE[1], "plain IK", "6,3"), (after, _PALETTE[0], "consistent", "")):
            y = np.linalg.norm(np.asarray(getattr(ld, attr), float), axis=1)
            y[[0, -1]] = np.nan
            ser.append(Series(np.asarray(ld.times, float), y, colour, label, dash))
        if limits is not None and limits[k] is not None and np.isfinite(limits[k]):
            t = np.asarray(after.times, float)[[0, -1]]
            ser.append(Series(t, np.full(2, float(limits[k])), "#777", "Hicks et al. 2015 limit", "2,2"))
        panels.append(Panel(what, tuple(ser), "time (s)", unit))
    return svg_panels(panels, ncols=2, panel_w=450, panel_h=220, title=title)
