"""``report.html`` and ``replay.html`` open in headless Chromium and render something real.

The pages are built from stage results directly (no IK run), so the test stays fast.  Skipped only when no Chromium binary is installed.

- report (a real one, written by ``Results.write`` from the synthetic trial): in a 1280 x 900 window the
  headline, the replay link, the spatio-temporal table and the key gait-cycle plot all lie in the first
  screen (measured by the page's own layout), and the screenshot shows the left (red) and right (green)
  cycle curves there; PNG figures from older callers are embedded and displayed.
- replay: compared with an empty Meshcat scene rendered the same way, the screenshot has a
  grey skeleton (bones and joints) in the middle of the frame spanning most of the markers'
  height, green markers, and blue (estimated) and orange (measured) GRF arrows.
"""

from __future__ import annotations

import html
import re
import time

import numpy as np
import pytest

from _browser import find_chromium, read_png, run_chromium

CHROMIUM = find_chromium()
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no chromium/chrome binary on PATH (Debian: apt-get install chromium)")

W, H = 1280, 900


# --------------------------------------------------------------------------------------------- report

@pytest.fixture(scope="module")
def report_page(tmp_path_factory):
    """A real report: the synthetic trial's true kinematics, the GRF estimated from them, the true loads
    as plates, inverse dynamics, written by ``Results.write`` (gait analysis, SVG figures, report)."""
    from _synthetic_results import synthetic_results

    _, _, res = synthetic_results(source="synthetic_walk.c3d")
    out = res.write(tmp_path_factory.mktemp("report") / "out")  # with its replay: the headline links to it only then
    assert (out / "replay.html").exists()
    return out / "report.html"


_RECTS = """<script>
addEventListener('load', () => {
  const r = id => { const e = document.querySelector(id); if (!e) return null; const b = e.getBoundingClientRect();
                    return [b.left, b.top, b.right, b.bottom]; };
  document.body.setAttribute('data-rects', JSON.stringify({h1: r('h1'), headline: r('.headline'), table: r('#spatiotemporal'),
                                                             cycles: r('#key-cycles svg'), replay: r('a.replay')}));
});
</script>"""


def test_report_first_screen_shows_headline_spatiotemporal_table_and_a_cycle_plot(report_page, tmp_path):
    import json

    text = report_page.read_text(encoding="utf-8")
    assert not re.search(r"<(script|link|img|iframe)[^>]+(src|href)=[\'\"]?(https?:|//)", text), "report.html must be self-contained"
    # Where each part lands in a 1280 x 900 window (a copy of the page measures itself after layout).
    probe = tmp_path / "probe.html"
    probe.write_text(text.replace("</body>", _RECTS + "</body>"), encoding="utf-8")
    dom = run_chromium(CHROMIUM, probe, dump_dom=True, window=(W, H))
    m = re.search(r'data-rects="([^"]+)"', dom)
    assert m, "the probe script did not run"
    rects = json.loads(html.unescape(m.group(1)))
    for key in ("h1", "headline", "table", "cycles", "replay"):
        assert rects[key] is not None, f"{key} missing from the report"
        left, top, right, bottom = rects[key]
        assert 0 <= top and bottom <= H, f"{key} is not inside the first screen: {rects[key]}"
        assert right <= W + 1
    assert "<title>gaitopt: synthetic_walk.c3d</title>" in dom and "Cadence" in dom and "Gait speed" in dom

    # The screenshot: text, the table's grid, and the left (red) and right (green) cycle curves on screen.
    png = tmp_path / "report.png"
    run_chromium(CHROMIUM, report_page, screenshot=png, window=(W, H))
    a = read_png(png).astype(int)
    assert a.shape[:2] == (H, W)
    colours = len(np.unique(a.reshape(-1, 3), axis=0))
    assert colours > 50, f"report screenshot has only {colours} distinct colours (blank page?)"
    dark = np.all(a < 100, axis=2).mean()
    assert dark > 0.002, f"almost no dark (text) pixels: {dark:.4f}"
    x0, y0, x1, y1 = (int(v) for v in rects["cycles"])
    plot = a[max(y0, 0):min(y1, H), max(x0, 0):min(x1, W)]
    red = np.sum((plot[:, :, 0] > 180) & (plot[:, :, 1] < 90) & (plot[:, :, 2] < 90))
    green = np.sum((plot[:, :, 1] > 130) & (plot[:, :, 0] < 90) & (plot[:, :, 2] < 90))
    assert red > 300 and green > 300, f"left/right cycle curves not drawn in the key plot (red {red}, green {green} px)"


def test_report_accepts_png_figures(tmp_path):
    """Older callers pass PNG files: they are embedded as data URIs and displayed."""
    from gaitopt.report import write_report

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3), dpi=80)
    ax.plot(np.linspace(0, 1, 50), np.sin(np.linspace(0, 6, 50)), color="#ff0000", linewidth=6)
    fig.savefig(tmp_path / "legacy.png")
    plt.close(fig)
    summary = {"n_frames": 10, "marker_rms_m": 0.0123, "grf": None, "timings_s": {"total": 1.0}}
    page = write_report(tmp_path / "report.html", title="png figures", summary=summary, figures=[tmp_path / "legacy.png"],
                        tables={"Accuracy": (("quantity", "rms"), [("knee (deg)", 0.654)])})
    dom = run_chromium(CHROMIUM, page, dump_dom=True)
    assert 'src="data:image/png;base64,' in dom and "0.654" in dom and "Raw summary" not in dom
    png = tmp_path / "shot.png"
    run_chromium(CHROMIUM, page, screenshot=png, window=(W, 2400))
    a = read_png(png).astype(int)
    red = np.sum((a[:, :, 0] > 200) & (a[:, :, 1] < 80) & (a[:, :, 2] < 80))
    assert red > 500, f"the embedded PNG is not displayed ({red} red pixels)"


# --------------------------------------------------------------------------------------------- replay

def _replay_inputs():
    from gaitopt.grf.types import ContactLoads
    from gaitopt.model import load_model

    model = load_model("humanoid")
    T = 12
    times = np.arange(T) / 50.0
    q = np.tile(model.default_q, (T, 1))
    s = np.sin(np.linspace(0.0, np.pi, T))
    for name, amp in (("hip_flexion_r", 0.4), ("knee_angle_r", -0.6), ("hip_flexion_l", -0.3), ("lumbar_extension", -0.1)):
        q[:, model.coordinate_index(name)] += amp * s
    q[:, model.coordinate_index("pelvis_tx")] += 0.2 * times  # slow walk forward
    markers_W = model.marker_positions(q)
    markers_W[3:6, 0] = np.nan  # a gap: hidden, must not break the page
    sides, F = ("r", "l"), 2
    bw = model.total_mass * float(np.linalg.norm(model.gravity_W))
    f = np.zeros((T, F, 3))
    f[:, 0] = [0.05 * bw, 0.0, 0.6 * bw]
    f[:, 1] = [-0.05 * bw, 0.0, 0.4 * bw]
    p = np.zeros((T, F, 3))
    p[:, 0] = [0.15, -0.1, 0.0]
    p[:, 1] = [-0.15, 0.1, 0.0]

    def loads(scale, dp, source):
        return ContactLoads(times=times, sides=sides, bodies=("calcn_r", "calcn_l"), f_W=scale * f, p_WCp=p + dp,
                            free_moment=np.zeros((T, F)), in_contact=np.ones((T, F), bool), source=source)

    return model, times, q, markers_W, {"estimated": loads(1.0, 0.0, "estimated"), "measured": loads(1.1, np.array([0.03, 0.0, 0.0]), "measured")}


def _empty_meshcat_page(path):
    from pydrake.geometry import Meshcat

    m = Meshcat()
    try:
        path.write_text(m.StaticHtml(), encoding="utf-8")
    finally:
        del m
    return path


def test_replay_renders(tmp_path):
    from gaitopt.replay import write_replay

    t0 = time.perf_counter()
    model, times, q, markers_W, loads = _replay_inputs()
    page = write_replay(tmp_path / "replay.html", model, times, q, markers_W=markers_W, loads=loads)
    text = page.read_text(encoding="utf-8")
    assert "<script" in text
    assert not re.search(r"<(script|link|img)[^>]+(src|href)=[\'\"]?(https?:|//)", text), "replay.html must be self-contained"
    empty = _empty_meshcat_page(tmp_path / "empty.html")

    shots = {}
    for name, src in (("replay", page), ("empty", empty)):
        shots[name] = tmp_path / f"{name}.png"
        run_chromium(CHROMIUM, src, screenshot=shots[name], window=(W, H))
    a = read_png(shots["replay"]).astype(int)
    b = read_png(shots["empty"]).astype(int)
    assert a.shape == b.shape == (H, W, 3)

    colours = len(np.unique(a.reshape(-1, 3), axis=0))
    assert colours > 200, f"replay screenshot has only {colours} distinct colours"
    assert np.unique(b.reshape(-1, 3), axis=0).shape[0] > 20, "the empty Meshcat scene did not render (no WebGL?)"

    # What the replay added to the empty scene.
    # Software rendering is deterministic: outside what the replay added, the two frames are identical.
    drawn = np.abs(a - b).max(axis=2) > 12
    r, g, bl = a[:, :, 0], a[:, :, 1], a[:, :, 2]
    sat = a.max(axis=2) - a.min(axis=2)
    grey = drawn & (sat < 35)  # bones (light grey) and joints (dark grey)
    green = drawn & (g > r + 50) & (g > bl + 50)  # markers
    blue = drawn & (bl > r + 80) & (bl > g + 40)  # estimated GRF
    orange = drawn & (r > bl + 100) & (r > g + 40)  # measured GRF
    counts = {k: int(v.sum()) for k, v in (("drawn", drawn), ("grey", grey), ("green", green), ("blue", blue), ("orange", orange))}
    assert counts["drawn"] > 2000, f"the replay drew almost nothing over the empty scene: {counts}"
    assert counts["grey"] > 800, f"no skeleton drawn: {counts}"
    assert counts["green"] > 100, f"no markers drawn: {counts}"
    assert counts["blue"] > 100 and counts["orange"] > 100, f"GRF arrows missing: {counts}"

    # The skeleton is in the middle of the frame, and it is drawn over most of the upper half of
    # the marker cloud (the trunk, not only the legs: bones ~6 px wide, so >= 3 grey px per row).
    ys, xs = np.nonzero(grey)
    yg, _ = np.nonzero(green)
    assert W / 4 < np.median(xs) < 3 * W / 4 and H / 6 < np.median(ys) < 5 * H / 6, "skeleton not in the middle of the frame"
    top, mid = yg.min(), (yg.min() + yg.max()) // 2
    upper = grey[top:mid].sum(axis=1) >= 3
    assert upper.mean() > 0.5, f"skeleton covers {upper.mean():.0%} of the rows of the upper half of the markers: trunk missing"
    # Visible with -s: wall time and what was found.
    print(f"replay browser check: {time.perf_counter() - t0:.1f} s, pixel counts {counts}, skeleton rows in upper marker half {upper.mean():.0%}")


# --------------------------------------------------------------------------------------------- batch index

def test_batch_index_sorts_by_a_column_and_shows_the_study_figure(tmp_path):
    """``index.html`` of a batch: ``#sort=-deviation`` opens it sorted by the cycle deviation, largest first, empty
    cells last; the embedded ``cycles.svg`` is drawn (left red, right green curves in the screenshot)."""
    from gaitopt.batch import BatchResult, TrialOutcome, TrialSpec, write_index, write_study_cycles

    pct = np.arange(101)
    outs = []
    for name, dev in (("near", "4.0"), ("far", "19.5"), ("none", ""), ("mid", "7.25")):
        d = tmp_path / "S" / name
        d.mkdir(parents=True)
        knee = -60 * np.sin(np.pi * pct / 100) ** 2 + (float(dev) if dev else 0.0)
        (d / "cycles.csv").write_text("variable,side,cycle,percent,value\n" + "".join(
            f"knee_angle,{side},1,{p},{v:.6g}\n" for side in ("L", "R") for p, v in zip(pct, knee)))
        outs.append(TrialOutcome(TrialSpec(name, "S", str(d / "x.c3d")), "ok", "", {"cycles_deviation_deg": dev}, d))
    res = BatchResult(tmp_path, tuple(outs), 0.0)
    assert write_study_cycles(res, tmp_path / "cycles.svg") is not None
    page = write_index(res, tmp_path / "index.html")
    dom = run_chromium(CHROMIUM, page, dump_dom=True, fragment="sort=-deviation", timeout=60)
    body = dom.split("<tbody>", 1)[1].split("</tbody>", 1)[0]
    order = re.findall(r"<tr[^>]*><td>S</td><td>(\w+)</td>", body)
    assert order == ["far", "mid", "near", "none"], order
    dom = run_chromium(CHROMIUM, page, dump_dom=True, fragment="sort=deviation", timeout=60)
    body = dom.split("<tbody>", 1)[1].split("</tbody>", 1)[0]
    assert re.findall(r"<tr[^>]*><td>S</td><td>(\w+)</td>", body) == ["near", "mid", "far", "none"]
    shot = tmp_path / "index.png"
    run_chromium(CHROMIUM, page, screenshot=shot, window=(W, H), timeout=60)
    img = read_png(shot)
    red = np.sum((img[:, :, 0] > 180) & (img[:, :, 1] < 90) & (img[:, :, 2] < 90))
    green = np.sum((img[:, :, 1] > 130) & (img[:, :, 0] < 90) & (img[:, :, 2] < 90))
    assert red > 100 and green > 100, f"study figure not drawn (red {red}, green {green} px)"
