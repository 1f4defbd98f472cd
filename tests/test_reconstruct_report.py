"""``gaitopt run --consistent`` outputs: the report's before/after residual figure and table."""

from __future__ import annotations

import json
from html.parser import HTMLParser

import numpy as np
import pytest


@pytest.fixture(scope="module")
def consistent_run(tmp_path_factory):
    """The short synthetic trial of tests/test_reconstruct.py (1.2 s, plates) run with consistent=True, written out."""
    from gaitopt.model import load_model
    from gaitopt.pipeline import run
    from gaitopt.synthetic import make_walking_trial

    syn = make_walking_trial(duration_s=1.2, n_balance_iterations=2)
    model = load_model(syn.model_name, height_m=syn.height_m, mass_kg=syn.mass_kg, markerset=syn.markerset)
    res = run(syn.trial, model=model, consistent=True, progress=False)
    out = res.write(tmp_path_factory.mktemp("consistent") / "run", replay=False)
    return res, out


class _Doc(HTMLParser):
    """Elements by id: the figure's SVG texts and paths, and the table's rows of cell texts."""

    def __init__(self):
        super().__init__()
        self.stack, self.ids = [], {}
        self.rows, self.cell, self.texts, self.paths = {}, None, {}, {}

    def _in(self):
        return [i for i in self.stack if i]

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        i = a.get("id")
        if tag not in ("br", "meta", "line", "rect", "path", "img"):
            self.stack.append(i)
        if i:
            self.ids[i] = tag
        inside = self._in()
        if tag == "tr" and inside:
            self.rows.setdefault(inside[-1], []).append([])
        if tag in ("td", "th"):
            self.cell = []
        if tag == "path" and inside:
            self.paths.setdefault(inside[-1], []).append(a)

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self.cell is not None and self._in():
            self.rows[self._in()[-1]][-1].append("".join(self.cell).strip())
            self.cell = None
        if tag not in ("br", "meta", "line", "rect", "path", "img") and self.stack:
            self.stack.pop()

    def handle_data(self, data):
        if self.cell is not None:
            self.cell.append(data)
        inside = self._in()
        if inside and data.strip():
            self.texts.setdefault(inside[-1], []).append(data.strip())


def test_report_has_consistent_residual_figure_and_table(consistent_run):
    res, out = consistent_run
    summary = json.loads((out / "summary.json").read_text())
    c = summary["consistent"]
    doc = _Doc()
    doc.feed((out / "report.html").read_text(encoding="utf-8"))
    # The figure: both magnitudes over time, plain IK and consistent, and the Hicks et al. (2015) limits.
    assert doc.ids.get("fig-residuals_consistent") == "figure"
    texts = doc.texts["fig-residuals_consistent"]
    for t in ("|residual force|", "|residual moment|", "plain IK", "consistent", "Hicks et al. 2015 limit"):
        assert t in texts, t
    lines = [p for p in doc.paths["fig-residuals_consistent"] if p.get("fill") == "none"]
    assert len(lines) == 6  # 2 panels x (plain IK, consistent, limit)
    # Each panel draws the interior frames only (first and last left out): one sub-path of T-2 points per data series.
    T = res.kinematics.n_frames
    data = [p for p in lines if p.get("stroke") != "#777"]
    assert [p["d"].count("L") + 1 for p in data] == [T - 2] * 4
    # The consistent curve lies under the plain-IK one (the residuals it removes): its mean y pixel is lower on screen.
    def mean_y(d):
        return np.mean([float(seg.split(",")[1]) for seg in d.replace("M", "L").split("L")[1:]])
    (fb, fa), (mb, ma) = [(mean_y(data[2 * k]["d"]), mean_y(data[2 * k + 1]["d"])) for k in range(2)]
    assert fa > fb and ma > mb  # SVG y grows downwards
    # The table: before/after from the summary's consistent block, with the same numbers.
    rows = {r[0]: r[1:] for r in doc.rows["consistent"]}
    assert rows["quantity"] == ["plain IK", "consistent"]
    r = c["residuals"]
    assert float(rows["pelvis residual force RMS (N)"][0]) == pytest.approx(r["before"]["force_rms_n"], abs=0.05)
    assert float(rows["pelvis residual force RMS (N)"][1]) == pytest.approx(r["after"]["force_rms_n"], abs=0.005)
    assert float(rows["pelvis residual moment peak (N·m)"][0]) == pytest.approx(r["before"]["moment_peak_nm"], abs=0.05)
    assert float(rows["pelvis residual moment peak (N·m)"][1]) == pytest.approx(r["after"]["moment_peak_nm"], abs=0.005)
    # measured 0.57 N (0.08 %BW) vs 36.9 N on this trial, its markers' scale estimated from the IK fit (1.2 mm; with a
    # fixed 1 cm, 0.036 N)
    assert r["after"]["force_rms_n"] < 0.02 * r["before"]["force_rms_n"]
    mk = [float(v) for v in rows["marker RMS (mm)"]]
    assert mk == pytest.approx([1000 * c["marker_rms_m"]["before"], 1000 * c["marker_rms_m"]["after"]], abs=0.006)
    mass = next(v for k, v in rows.items() if k.startswith("total mass (kg"))
    assert [float(v) for v in mass] == pytest.approx([c["parameters"]["total_mass_kg"]["before"], c["parameters"]["total_mass_kg"]["after"]], abs=0.006)
    assert float(mass[1]) == pytest.approx(res.consistent.model.total_mass, abs=0.006)
    com = rows["torso CoM in its body frame (mm)"]
    after_com = [float(v) for v in com[1].split(",")]
    assert after_com == pytest.approx(1000 * res.consistent.model.body_inertia("torso")[1], abs=0.06)
    assert float(rows["solve time (s)"][1]) == pytest.approx(c["solve_time_s"], abs=0.006)
    assert rows["converged (iterations)"][1] == f"yes ({c['iterations']})"


def test_report_without_consistent_block_has_no_section(consistent_run, tmp_path):
    from gaitopt.report import write_report

    res, out = consistent_run
    summary = json.loads((out / "summary.json").read_text())
    summary.pop("consistent")
    p = write_report(tmp_path / "report.html", title="t", summary=summary, results=res)
    doc = _Doc()
    doc.feed(p.read_text(encoding="utf-8"))
    assert "consistent" not in doc.ids and "fig-residuals_consistent" not in doc.ids


def test_consistent_without_plates_free_forces_say_which_forces_to_use():
    """``no_plate_loads="free"`` (not the default): free contact forces were measured further from plates than the split
    estimate on the held-out walks; the run says so, in summary.json (``consistent.note``) and as a warning."""
    from dataclasses import replace

    from gaitopt.model import load_model
    from gaitopt.pipeline import run
    from gaitopt.synthetic import make_walking_trial

    syn = make_walking_trial(duration_s=1.2, n_balance_iterations=2)
    model = load_model(syn.model_name, height_m=syn.height_m, mass_kg=syn.mass_kg, markerset=syn.markerset)
    with pytest.warns(UserWarning, match=r"--consistent without force plates: .* use grf_estimated\.mot for the forces themselves"):
        res = run(replace(syn.trial, forceplates=()), model=model, grf="estimated", consistent=True,
                  consistent_options={"no_plate_loads": "free"}, progress=False)
    block = res.summary["consistent"]
    assert block["loads"] == "estimated (free point forces)" and "grf_estimated.mot" in block["note"]


def test_consistent_without_plates_uses_the_runs_split_by_default():
    """Without plates ``--consistent`` takes the run's own split (grf_estimated) as the feet's known load (the default
    ``no_plate_loads="split"``), so the consistent loads are the estimated ones, and summary.json says so (no warning to
    prefer the split)."""
    import warnings
    from dataclasses import replace

    from gaitopt.model import load_model
    from gaitopt.pipeline import run
    from gaitopt.synthetic import make_walking_trial

    syn = make_walking_trial(duration_s=1.2, n_balance_iterations=2)
    model = load_model(syn.model_name, height_m=syn.height_m, mass_kg=syn.mass_kg, markerset=syn.markerset)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        res = run(replace(syn.trial, forceplates=()), model=model, grf="estimated", consistent=True, progress=False)
    block = res.summary["consistent"]
    assert "known loads" in block["loads"] and "grf_consistent.mot equals them" in block["note"]
    np.testing.assert_allclose(res.consistent.loads.f_W, res.grf_estimated.f_W, rtol=0, atol=1e-9)


def test_consistent_without_plates_falls_back_to_free_forces_when_the_split_cannot_be_balanced(monkeypatch):
    """Without plates and without an explicit ``no_plate_loads``, a split-loads solve that fails (no motion near the
    input kinematics balances the split's loads) is followed by the free-force solve, said in a warning and in
    summary.json; with ``no_plate_loads="split"`` given, the failure is raised."""
    from dataclasses import replace

    import gaitopt.reconstruct as rc
    from gaitopt.errors import SolveError
    from gaitopt.model import load_model
    from gaitopt.pipeline import run
    from gaitopt.synthetic import make_walking_trial

    real = rc.reconstruct
    modes = []

    def split_fails(*a, **kw):
        modes.append(kw.get("no_plate_loads", "split"))
        if modes[-1] == "split":
            raise SolveError("the consistent reconstruction did not converge in 60 iterations (a stand-in)")
        return real(*a, **kw)

    monkeypatch.setattr(rc, "reconstruct", split_fails)
    syn = make_walking_trial(duration_s=1.2, n_balance_iterations=2)
    model = load_model(syn.model_name, height_m=syn.height_m, mass_kg=syn.mass_kg, markerset=syn.markerset)
    trial = replace(syn.trial, forceplates=())
    with pytest.warns(UserWarning, match=r"cannot be balanced by a motion near the input kinematics .*a stand-in.*free contact forces"):
        res = run(trial, model=model, grf="estimated", consistent=True, progress=False)
    assert modes == ["split", "free"]
    block = res.summary["consistent"]
    assert block["loads"] == "estimated (free point forces)" and "a stand-in" in block["split_loads_attempt"]
    assert block["converged"] is True and "could not be balanced" in block["note"]
    with pytest.raises(SolveError, match="a stand-in"):
        run(trial, model=model, grf="estimated", consistent=True, consistent_options={"no_plate_loads": "split"}, progress=False)


def test_a_foot_partly_beside_its_plate_is_reported_and_named_in_a_failed_consistent_solve(monkeypatch):
    """A plate whose outline leaves the heel points of the foot it carries outside (here: moved 15 cm forward, so its
    loads are unchanged but they no longer cover the whole foot) reads part of the foot's load: the run warns, lists the
    foot in summary["feet_beside_plates"], and a consistent solve with the plates that fails names that cause."""
    from dataclasses import replace

    import gaitopt.reconstruct as rc
    from gaitopt.errors import SolveError
    from gaitopt.model import load_model
    from gaitopt.pipeline import run
    from gaitopt.synthetic import make_walking_trial

    syn = make_walking_trial(duration_s=1.2, n_balance_iterations=2)
    model = load_model(syn.model_name, height_m=syn.height_m, mass_kg=syn.mass_kg, markerset=syn.markerset)
    plain = run(syn.trial, model=model, grf="both", progress=False)
    assert plain.summary["feet_beside_plates"] == []
    # the synthetic plates have no outline (one per foot, under all its stances): give the first one a 4 cm square about
    # its median loaded CoP, so that the foot it carries has sole points beyond it (its readings stay those of the foot)
    pl = syn.trial.forceplates[0]
    on = pl.f_W[:, 2] > pl.threshold_n
    c = np.nanmedian(pl.p_WCp[on], axis=0)
    corners = np.array([[c[0] + dx, c[1] + dy, 0.0] for dx, dy in ((0.02, 0.02), (-0.02, 0.02), (-0.02, -0.02), (0.02, -0.02))])
    trial = replace(syn.trial, forceplates=(replace(pl, corners_W=corners), *syn.trial.forceplates[1:]))
    with pytest.warns(UserWarning, match=r"foot stands up to \d+ mm beside the loaded plates"):
        res = run(trial, model=model, grf="both", progress=False)
    flagged = res.summary["feet_beside_plates"]
    assert len(flagged) == 1 and flagged[0]["frames"] > 0 and flagged[0]["max_distance_m"] > 0.02

    def fails(*a, **kw):
        raise SolveError("the consistent reconstruction did not converge (a stand-in)")

    monkeypatch.setattr(rc, "reconstruct", fails)
    with pytest.raises(SolveError, match=r"a stand-in.*plates read only part of a foot's load: the \w+ foot stands up to"):
        run(trial, model=model, grf="both", consistent=True, progress=False)
