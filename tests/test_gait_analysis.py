"""Gait events, cycles and spatio-temporal parameters (gaitopt.gait) against exact and independent answers.

Synthetic trial (gaitopt.synthetic): the generator's own events are the truth (stored as the trial's file
events, source ``c3d``), its true per-foot loads are virtual plates, the gait period and speed are known.
Shared C3D trials: the plates, the file's own events, the pelvis markers' speed and the spacing of
consecutive foot strikes are the independent references.
"""

from __future__ import annotations

import csv
import importlib
import inspect
import io
import json
import warnings

import numpy as np
import pytest

from gaitopt.gait import (
    GaitEvent, analyse_gait, compare_events, cut_cycles, estimated_events, kinematic_events, threshold_crossings,
)

PERIOD_S, SPEED = 1.1, 0.95


@pytest.fixture(scope="module")
def synth_run():
    """The synthetic trial (3.5 s: two complete strides per side) with its true kinematics, the GRF estimated
    from them, the true loads assigned as plates and inverse dynamics: every input of the gait analysis."""
    from _synthetic_results import synthetic_results

    s, m, res = synthetic_results(source="synthetic", period_s=PERIOD_S, speed_mps=SPEED)
    kin, est, meas, ide = res.kinematics, res.grf_estimated, res.grf_measured, res.id_estimated
    ga = analyse_gait(s.trial, m, kin, grf_estimated=est, grf_measured=meas, id_estimated=ide)
    return s, m, res, ga


def test_threshold_crossings_are_interpolated_and_skip_the_ends():
    t = np.arange(6) * 0.01
    x = np.array([50.0, 0.0, 10.0, 30.0, 30.0, 0.0])
    up, down = threshold_crossings(t, x, 20.0)
    # 10 -> 30 crosses 20 half-way between 0.02 and 0.03; 30 -> 0 crosses it a third of the way after 0.04.
    assert up == pytest.approx([0.025])
    assert down == pytest.approx([0.00 + 0.01 * 30 / 50, 0.04 + 0.01 / 3])
    # Loaded at the first sample: the down crossing is real, but no strike is invented at t = 0.
    assert len(up) == 1


def test_events_of_every_source_on_the_synthetic_trial(synth_run):
    s, m, res, ga = synth_run
    ev = ga.events
    assert set(ev.by_source) == {"plates", "estimated", "kinematics", "c3d"}
    assert all(e.source == src for src, evs in ev.by_source.items() for e in evs)
    truth = ev.by_source["c3d"]
    cmp = ev.comparison()
    # Plates (20 N on the true loads, which ramp in and out) are within 20 ms of the generator's instants.
    for kind in ("foot_strike", "foot_off"):
        c = cmp["plates vs c3d"][kind] if "plates vs c3d" in cmp else compare_events(ev.by_source["plates"], truth)[kind]
        assert c["n_matched"] >= 5 and c["median_abs_dt_s"] < 0.020, (kind, c)
    # The targets: estimated vs plates <= 20 ms at foot strike (<= 30 ms at foot off: tested on the real trials
    # below).  The generator's toe leaves the floor from rest (minimum-jerk swing, no push-off): for ~50 ms after
    # its toe-off instant the foot is still on the floor and still, so every kinematic source (the contact
    # detection under the estimate, Zeni) is late there by what that takes; bounded at what is achieved.
    # Here the markers are exact: the landing rule's vertical-speed limit (3 sigma of the noise of points at rest) is
    # then ~0 and the landing waits until the heel has stopped, which the synthetic heel does _Gait.landing_s (40 ms)
    # after its contact (it lands moving), while the plates' 20 N comes 12-20 ms after contact: the strike is
    # ~27 ms late (measured 27.3 ms; with 1 mm marker noise, studies/gait_events_study.py, 1.4 ms).
    ep = compare_events(ev.by_source["estimated"], ev.by_source["plates"])
    assert ep["foot_strike"]["n_matched"] >= 5 and ep["foot_strike"]["median_abs_dt_s"] <= 0.035, ep
    assert ep["foot_off"]["n_matched"] >= 5 and 0.0 < ep["foot_off"]["mean_dt_s"] and ep["foot_off"]["median_abs_dt_s"] <= 0.065, ep
    # Against the generator's instants the synthetic load ramps in with a cosine over the whole double support
    # (no heel-strike transient): the plates' 20 N crossing is 12 ms late.
    # On these exact markers the strike is where the heel stops, ~40 ms after the generator's contact (above;
    # measured 39.2 ms).
    et = compare_events(ev.by_source["estimated"], truth)
    assert et["foot_strike"]["median_abs_dt_s"] <= 0.045, et
    # Zeni's kinematic events find every stride (timing compared in the study, not bounded here) but near the trial's
    # ends: an extreme needs the signal to fall by the rule's prominence after it, and the heel, landing moving, keeps
    # up with the pelvis longer (measured: the right strike at 3.3 s of 3.5 s is missed).
    kz = compare_events(ev.by_source["kinematics"], truth, window_s=0.1)
    for kind in ("foot_strike", "foot_off"):
        assert kz[kind]["n_matched"] == kz[kind]["n_reference"] - _at_ends(truth, kind, res.kinematics.times, margin_s=0.25 if kind == "foot_strike" else 0.1), kz
    # Summary block: every source listed with its events, comparisons JSON-ready.
    block = json.loads(json.dumps(ga.summary()["events"]))
    assert {"used", "by_source", "comparison", "methods"} <= set(block)
    assert {e["source"] for e in block["used"]} <= {"plates", "estimated"}


def _at_ends(events, kind, times, margin_s=0.1):
    """Events within ``margin_s`` of the trial's ends (a Zeni extreme there is not interior)."""
    return sum(1 for e in events if e.kind == kind and (e.time_s - times[0] < margin_s or times[-1] - e.time_s < margin_s))


def test_estimated_events_need_a_valid_fraction(synth_run):
    with pytest.raises(ValueError):
        estimated_events(synth_run[2].grf_estimated, peak_fraction=1.5)
    assert kinematic_events(synth_run[1], synth_run[2].kinematics)  # runs on any model with contacts


def test_cycles_have_101_points_and_partial_strides_are_counted(synth_run):
    s, m, res, ga = synth_run
    cyc = ga.cycles
    assert cyc.percent.shape == (101,) and cyc.percent[0] == 0 and cyc.percent[-1] == 100
    # Right strikes at 0, 1.1, 2.2, 3.3 s (the first found 13 ms in), left at 0.55, 1.65, 2.75 s.
    assert (cyc.n_cycles("R"), cyc.n_cycles("L")) == (3, 2)
    for side in ("L", "R"):
        assert cyc.n_partial[side] == 2  # the fragments before the first and after the last strike
        for var in cyc.variables:
            v = cyc.get(var, side)
            assert v.shape[1] == 101
    # Sample p of cycle k is the series at t0 + p/100 (t1 - t0) of that stride (deg).
    knee = cyc.get("knee_angle", "R")
    q = np.degrees(res.kinematics.coordinate("knee_angle_r"))
    for k, (a, _, b) in enumerate(cyc.strides["R"]):
        for p in (0, 37, 100):
            assert knee[k, p] == pytest.approx(np.interp(a + p / 100 * (b - a), res.kinematics.times, q), abs=1e-9)
    # Kinetics per kg and per-foot GRF in %BW: vertical GRF peaks near 100-130 %BW in stance, zero in swing.
    gz = cyc.get("grf_vertical", "R")
    assert 90 < np.max(np.mean(gz, axis=0)) < 140
    assert np.all(np.abs(gz[:, 75:95]) < 2.0)
    assert cyc.units["knee_angle_moment"] == "N·m/kg" and cyc.units["grf_vertical"] == "%BW"
    # A stride with an undetected foot off is left out and counted.
    ev = list(ga.events.used)
    first_r = min(cyc.strides["R"])
    drop = next(e for e in ev if e.side == "R" and e.kind == "foot_off" and first_r[0] < e.time_s < first_r[2])
    cut = cut_cycles([e for e in ev if e is not drop], kinematics=res.kinematics, model=m, id_estimated=res.id_estimated)
    assert cut.n_cycles("R") == 2 and cut.n_partial["R"] == 3 and cut.n_cycles("L") == 2
    # Long form: one row per sample, header as documented.
    long = cyc.to_long()
    n_rows = sum(v.shape[0] * 101 for v in cyc.values.values())
    assert all(len(long[k]) == n_rows for k in ("variable", "side", "cycle", "percent", "value"))
    rows = list(csv.reader(io.StringIO(cyc.to_csv())))
    assert rows[0] == ["variable", "side", "cycle", "percent", "value"] and len(rows) == n_rows + 1
    mean, sd = cyc.mean_sd("hip_flexion", "L")
    assert mean.shape == sd.shape == (101,) and np.all(sd >= 0)


def test_analyse_gait_shares_the_contact_points_with_steps_that_compute_their_own(synth_run, monkeypatch):
    """analyse_gait computes the sole points once and hands them to every step: each step called alone, computing
    its own from the coordinates, gives the same events, cycles and parameters, and the steps ask the model once."""
    from gaitopt.gait import detect_events, spatiotemporal_parameters

    s, m, res, ga = synth_run
    kin, est, meas = res.kinematics, res.grf_estimated, res.grf_measured
    ev = detect_events(s.trial, m, kin, estimated=est, measured=meas)
    assert ev.by_source == ga.events.by_source and ev.used == ga.events.used
    plates = {}
    for e in ev.by_source["plates"]:
        plates.setdefault((e.side, e.kind), []).append(e.time_s)
    cyc = cut_cycles(ev.used, kinematics=kin, model=m, grf_estimated=est, grf_measured=meas, id_estimated=res.id_estimated,
                     plate_event_times=plates)
    assert cyc.to_csv() == ga.cycles.to_csv() and cyc.strides == ga.cycles.strides
    assert spatiotemporal_parameters(ev.used, cyc.strides, model=m, kinematics=kin) == ga.spatiotemporal
    # Calls on the trial's coordinates (heel_toe_points asks for the default pose, one frame): the analysis' own,
    # and sole_points_from_markers' (gaitopt.grf.contact, the landing on the markers), against 6 before.
    calls = []
    original = type(m).contact_positions

    def counting(self, q):
        calls.append(len(np.atleast_2d(q)))
        return original(self, q)

    monkeypatch.setattr(type(m), "contact_positions", counting)
    analyse_gait(s.trial, m, kin, grf_estimated=est, grf_measured=meas, id_estimated=res.id_estimated)
    assert sum(n == len(kin.times) for n in calls) <= 2, calls


def test_spatiotemporal_parameters_equal_the_generator(synth_run):
    s, m, res, ga = synth_run
    # With the generator's own events: exact cadence and stance, speed and stride length of the prescription.
    truth = ga.events.by_source["c3d"]
    cyc = cut_cycles(truth, kinematics=res.kinematics, model=m)
    from gaitopt.gait import spatiotemporal_parameters

    st = spatiotemporal_parameters(truth, cyc.strides, model=m, kinematics=res.kinematics)
    o = st["overall"]
    assert o["cadence_steps_per_min"] == pytest.approx(120 / PERIOD_S, rel=1e-6)
    assert o["stride_time_s"] == pytest.approx(PERIOD_S, rel=1e-6)
    assert o["walking_speed_m_s"] == pytest.approx(SPEED, rel=0.01)
    assert o["stride_length_m"] == pytest.approx(SPEED * PERIOD_S, rel=0.01)
    assert o["step_length_m"] == pytest.approx(SPEED * PERIOD_S / 2, rel=0.03)
    assert o["stance_percent"] == pytest.approx(62.0, abs=0.01)  # _Gait.toe_off
    assert o["double_support_percent"] == pytest.approx(2 * (62.0 - 50.0), abs=0.01)
    assert o["stance_percent"] + o["swing_percent"] == pytest.approx(100.0)
    # With the detected events, against independent computations: pelvis-marker speed, consecutive strikes.
    got = ga.spatiotemporal["overall"]
    assert got["walking_speed_m_s"] == pytest.approx(_pelvis_marker_speed(s.trial, ga), rel=0.05)
    assert got["cadence_steps_per_min"] == pytest.approx(_cadence_from_strikes(truth), rel=0.03)


def _pelvis_marker_speed(trial, ga) -> float:
    """Mean horizontal speed of the pelvis markers' centroid between the first and last used foot strike."""
    names = [n for n in trial.marker_names if n.upper().endswith(("ASI", "PSI", "SACR"))]
    assert len(names) >= 3, trial.marker_names
    p = np.nanmean(np.stack([trial.marker(n) for n in names]), axis=0)[:, :2]
    strikes = sorted(e.time_s for e in ga.events.used if e.kind == "foot_strike")
    a, b = strikes[0], strikes[-1]
    pa = np.array([np.interp(a, trial.times, p[:, k]) for k in range(2)])
    pb = np.array([np.interp(b, trial.times, p[:, k]) for k in range(2)])
    return float(np.linalg.norm(pb - pa) / (b - a))


def _cadence_from_strikes(events) -> float:
    """Steps per minute from consecutive foot strikes of either foot."""
    t = sorted(e.time_s for e in events if e.kind == "foot_strike")
    return 60.0 * (len(t) - 1) / (t[-1] - t[0])


def test_write_results_writes_gait_outputs_and_a_report_for_people(synth_run, tmp_path):
    s, m, res, ga = synth_run
    out = res.write(tmp_path / "out", replay=False)
    rows = list(csv.reader(open(out / "cycles.csv")))
    assert rows[0] == ["variable", "side", "cycle", "percent", "value"]
    assert {r[3] for r in rows[1:]} == {str(p) for p in range(101)}
    st_rows = list(csv.DictReader(open(out / "spatiotemporal.csv")))
    cad = [r for r in st_rows if r["parameter"] == "cadence_steps_per_min" and r["side"] == "overall"][0]
    assert float(cad["mean"]) == pytest.approx(120 / PERIOD_S, rel=0.03)
    summ = json.loads((out / "summary.json").read_text())
    assert {"events", "spatiotemporal", "cycles"} <= set(summ)
    assert summ["cycles"]["n_cycles"] == {"L": 2, "R": 3}
    page = (out / "report.html").read_text()
    # Headline, spatio-temporal table and key cycle plot come before everything else; raw numbers collapsed last.
    i_head, i_st, i_key = page.index("class='headline'"), page.index("id='spatiotemporal'"), page.index("id='key-cycles'")
    i_raw = page.index("<details id='raw-summary'>")
    assert i_head < i_st < i_key < i_raw
    assert "href='replay.html'" not in page and "Cadence" in page  # no replay written: no link to it
    assert page.count("<svg") >= 5 and "<img" not in page
    assert "http://" not in page.replace("http://www.w3.org/2000/svg", "") and "https://" not in page
    for f in ("cycles_kinematics.svg", "cycles_kinetics.svg", "cycles_grf.svg", "joint_angles.svg", "grf.svg"):
        assert (out / f).read_text().lstrip().startswith("<?xml")


@pytest.mark.parametrize("module", ["gaitopt.gait", "gaitopt.gait.events", "gaitopt.gait.cycles", "gaitopt.gait.spatiotemporal"])
def test_gait_public_names_have_numpydoc(module):
    mod = importlib.import_module(module)
    missing = []
    for n in mod.__all__:
        obj = getattr(mod, n)
        if inspect.isfunction(obj):
            doc = inspect.getdoc(obj) or ""
            if not doc or (inspect.signature(obj).parameters and "Parameters" not in doc):
                missing.append(n)
        elif inspect.isclass(obj) and not inspect.getdoc(obj):
            missing.append(n)
    assert not missing


# ------------------------------------------------------------------------------------------ shared C3D trials
SHARED_TRIALS = ["c3d/walking/PiG_Motion3_FF.c3d", "c3d/walking/gait-pig.c3d"]


@pytest.fixture(scope="module", params=SHARED_TRIALS)
def shared_run(request, shared):
    from gaitopt.io import read_trial
    from gaitopt.pipeline import run

    trial = read_trial(shared(request.param))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # The event bounds below were measured on 6 Hz walking kinematics (the default before the cut-off was
        # chosen from the data); with the default (12.5 Hz on PiG_Motion3_FF) the estimated foot strikes are
        # 18.2 ms from the plates' (38.2 ms without the landing delay) against 18.0 ms (28.7 ms) at 6 Hz
        # (studies/gait_events_study.py; studies/running_study.py discusses the cut-off).
        r = run(trial, progress=False, cutoff_hz=6.0)
    ga = analyse_gait(r.trial, r.model, r.kinematics, grf_estimated=r.grf_estimated, grf_measured=r.grf_measured,
                      id_estimated=r.id_estimated)
    return request.param, trial, r, ga


def test_shared_trials_events_against_plates_and_the_file(shared_run):
    name, trial, r, ga = shared_run
    ev = ga.events.by_source
    assert ev["plates"] and ev["c3d"], name
    ep = compare_events(ev["estimated"], ev["plates"])
    # Target 20 ms at foot strike.  PiG_Motion3_FF met it only with the strikes delayed to the heel's landing
    # (gaitopt.gait.events.landed_strikes: 18.0 ms, 28.7 ms without, the contact opening while the heel is
    # still descending 7 mm above its level); gait-pig 9.5 ms either way.
    assert ep["foot_strike"]["n_matched"] >= 2 and ep["foot_strike"]["median_abs_dt_s"] <= 0.020, (name, ep)
    assert ep["foot_off"]["n_matched"] >= 2 and ep["foot_off"]["median_abs_dt_s"] <= 0.030, (name, ep)
    ec = compare_events(ev["estimated"], ev["c3d"])
    for kind in ("foot_strike", "foot_off"):
        assert ec[kind]["n_matched"] >= 2 and ec[kind]["median_abs_dt_s"] <= 0.030, (name, kind, ec)


def test_shared_trials_spatiotemporal_against_independent_computations(shared_run):
    name, trial, r, ga = shared_run
    o = ga.spatiotemporal["overall"]
    assert o["walking_speed_m_s"] == pytest.approx(_pelvis_marker_speed(trial, ga), rel=0.05), name
    assert o["cadence_steps_per_min"] == pytest.approx(_cadence_from_strikes(ga.events.by_source["c3d"]), rel=0.03), name
    for side in ("L", "R"):
        assert 50 < ga.spatiotemporal[side]["stance_percent"] < 70, (name, side)


def test_shared_trial_report_has_data_quality_verdicts(shared_run, tmp_path):
    name, trial, r, ga = shared_run
    out = r.write(tmp_path / "out", replay=False)
    page = (out / "report.html").read_text()
    assert "Hicks et al. (2015)" in page and ("class='pass'" in page or "class='fail'" in page)
    assert "Estimated vs measured GRF" in page and "id='fig-cycles_grf'" in page
    assert page.index("id='spatiotemporal'") < page.index("Data quality") < page.index("<details id='raw-summary'>")


def test_combine_foot_off_averages_nearby_kinematic_events_only():
    from gaitopt.gait import combine_foot_off

    est = [GaitEvent(1.00, "R", "foot_off", "estimated"), GaitEvent(2.00, "R", "foot_off", "estimated"),
           GaitEvent(0.50, "R", "foot_strike", "estimated")]
    kin = [GaitEvent(1.04, "R", "foot_off", "kinematics"), GaitEvent(2.30, "R", "foot_off", "kinematics"),
           GaitEvent(1.01, "L", "foot_off", "kinematics"), GaitEvent(0.45, "R", "foot_strike", "kinematics")]
    out, n = combine_foot_off(est, kin, window_s=0.1)
    assert n == 1
    assert [(e.time_s, e.kind, e.source) for e in out] == [(0.50, "foot_strike", "estimated"), (pytest.approx(1.02), "foot_off", "estimated"),
                                                           (2.00, "foot_off", "estimated")]


def test_plate_contacts_shorter_than_a_stance_are_noise():
    from gaitopt.gait.events import MIN_CONTACT_S, _drop_short_contacts

    t = np.arange(0, 1.0, 0.001)
    f = np.where((t > 0.2) & (t < 0.6), 600.0, 0.0)
    f[(t > 0.70) & (t < 0.71)] = 25.0  # an unloaded plate's noise hovering at 20 N: 10 ms
    f[(t > 0.40) & (t < 0.41)] = 0.0  # a 10 ms drop-out inside the contact
    up, down = _drop_short_contacts(*threshold_crossings(t, f, 20.0), f[0] > 20.0, MIN_CONTACT_S)
    assert up == pytest.approx([0.2005], abs=1e-3) and down == pytest.approx([0.5995], abs=1e-3)


def test_zeni_foot_off_is_averaged_in_double_support_only():
    """Walking (the other foot loaded at foot off) averages the estimate's foot off with Zeni's; running
    (flight phase: the other foot unloaded) keeps the estimate's."""
    from types import SimpleNamespace

    from gaitopt.gait.events import in_double_support

    t = np.arange(0, 2.0, 0.01)
    fz = np.zeros((len(t), 2, 3))
    fz[(t > 0.1) & (t < 0.7), 0, 2] = 700.0  # right stance
    fz[(t > 0.6) & (t < 1.2), 1, 2] = 700.0  # left stance overlapping: double support at 0.6-0.7 s
    fz[(t > 1.3) & (t < 1.6), 0, 2] = 700.0  # right stance after a flight phase
    est = SimpleNamespace(times=t, f_W=fz, sides=("r", "l"))
    assert in_double_support(est, GaitEvent(0.695, "R", "foot_off", "estimated"))
    assert not in_double_support(est, GaitEvent(1.195, "L", "foot_off", "estimated"))


def test_estimated_events_use_the_plates_threshold_and_skip_short_gaps():
    """The estimate's stance begins and ends at the plates' 20 N; a dip below it shorter than a contact
    (TYPE-3.c3d's estimate dropped for 7 ms inside a stance) neither ends the stance nor starts another."""
    from types import SimpleNamespace

    t = np.arange(0, 1.5, 0.01)
    fz = np.zeros((len(t), 1, 3))
    fz[:, 0, 2] = np.interp(t, [0.0, 0.2, 0.3, 0.8, 0.9, 1.5], [0.0, 0.0, 700.0, 700.0, 0.0, 0.0])
    fz[np.isclose(t, 0.5), 0, 2] = 10.0  # one-sample drop-out
    est = SimpleNamespace(times=t, f_W=fz, sides=("r",))
    ev = estimated_events(est)
    assert [(e.kind, round(e.time_s, 4)) for e in ev] == [("foot_strike", pytest.approx(0.2 + 0.1 * 20 / 700, abs=1e-4)),
                                                          ("foot_off", pytest.approx(0.9 - 0.1 * 20 / 700, abs=1e-4))]
    # The estimate unloads the trailing foot, then loads its toe again for 20 ms 0.1 s later: the end of
    # that stance (no foot swings in 0.1 s), not a stance of its own.
    fz[(t > 0.995) & (t < 1.015), 0, 2] = 100.0  # 20 ms
    ev = estimated_events(SimpleNamespace(times=t, f_W=fz, sides=("r",)))
    assert [e.kind for e in ev] == ["foot_strike", "foot_off"] and ev[1].time_s == pytest.approx(1.01 + 0.01 * 80 / 100, abs=1e-3)


def test_plate_contacts_of_part_of_a_foot_give_no_events():
    """A plate contact peaking below half the body weight (a foot's edge on the plate, an unloaded plate's
    drift) gives no foot strike or foot off; a whole foot's contact does."""
    from types import SimpleNamespace

    from gaitopt.gait import plate_events

    tn = np.arange(0, 2.0, 0.001)
    fz = np.interp(tn, [0, 0.2, 0.25, 0.8, 0.85, 1.2, 1.25, 1.6, 1.65, 2.0], [0, 0, 700, 700, 0, 0, 100, 100, 0, 0])
    f_W = np.zeros((len(tn), 3))
    f_W[:, 2] = fz
    plate = SimpleNamespace(index=1, times=tn, f_W=f_W, corners_W=np.full((4, 3), np.nan), rate_hz=1000.0)
    trial = SimpleNamespace(forceplates=(plate,))
    measured = SimpleNamespace(sides=("r",), info={"assignment": [{"side": "r", "plate": 1, "t0": 0.0, "t1": 2.0}]})
    t = np.arange(0, 2.0, 0.01)
    model = SimpleNamespace(total_mass=72.0, gravity_W=np.array([0.0, 0.0, -9.81]),
                            contact_positions=lambda q: {"r": np.zeros((len(q), 2, 3))})
    ev = plate_events(trial, measured, model, np.zeros((len(t), 1)), t)
    assert [(e.kind, round(e.time_s, 3)) for e in ev] == [("foot_strike", pytest.approx(0.2 + 0.05 * 20 / 700, abs=1e-3)),
                                                          ("foot_off", pytest.approx(0.85 - 0.05 * 20 / 700, abs=1e-3))]


def test_plate_strike_needs_the_whole_foot_on_the_plate_and_foot_off_the_toe():
    """A forefoot coming down onto a plate behind which the heel has landed (walking2.c3d) gives no foot
    strike; its foot off, the toe leaving the plate, stands.  The same foot 0.2 m further on gives both."""
    from types import SimpleNamespace

    from gaitopt.gait import plate_events

    tn = np.arange(0, 1.0, 0.001)
    f_W = np.zeros((len(tn), 3))
    f_W[:, 2] = np.interp(tn, [0, 0.2, 0.25, 0.7, 0.75, 1.0], [0, 0, 700, 700, 0, 0])
    corners = np.array([[0.0, 0.0, 0.0], [0.6, 0.0, 0.0], [0.6, 0.5, 0.0], [0.0, 0.5, 0.0]])
    plate = SimpleNamespace(index=1, times=tn, f_W=f_W, corners_W=corners, rate_hz=1000.0)
    trial = SimpleNamespace(forceplates=(plate,))
    measured = SimpleNamespace(sides=("r",), info={"assignment": [{"side": "r", "plate": 1, "t0": 0.0, "t1": 1.0}]})
    t = np.arange(0, 1.0, 0.01)
    for dx, kinds in ((0.0, ["foot_off"]), (0.2, ["foot_strike", "foot_off"])):
        sole = np.array([[-0.1 + dx, 0.25, 0.0], [0.15 + dx, 0.25, 0.0]])  # heel, toe: standing still
        model = SimpleNamespace(total_mass=72.0, gravity_W=np.array([0.0, 0.0, -9.81]), default_q=np.zeros(1),
                                contact_positions=lambda q, sole=sole: {"r": np.broadcast_to(sole, (len(q), 2, 3)).copy()})
        ev = plate_events(trial, measured, model, np.zeros((len(t), 1)), t)
        assert [e.kind for e in ev] == kinds, dx


def test_landed_strikes_delay_only_strikes_whose_contact_opens_later_when_landed():
    """A strike before the foot's landing moves to the landed opening (keeping its place before its own
    opening frame); one whose landed contact is already open, opens beyond the window, or whose load rises
    after the landing, stays."""
    from types import SimpleNamespace

    from gaitopt.gait import landed_strikes

    t = np.arange(0, 2.0, 0.01)
    mask = np.zeros((len(t), 2), dtype=bool)
    land = np.zeros_like(mask)
    mask[(t >= 0.20) & (t < 0.80), 0] = True  # right: contact at 0.20 s, landed at 0.23 s
    land[(t >= 0.23) & (t < 0.80), 0] = True
    mask[(t >= 0.70) & (t < 1.30), 1] = True  # left: landed contact opens with it
    land[(t >= 0.70) & (t < 1.30), 1] = True
    mask[(t >= 1.40) & (t < 1.90), 0] = True  # right again: landed 0.3 s later (beyond the window)
    land[(t >= 1.70) & (t < 1.90), 0] = True
    mask[(t >= 1.20) & (t < 1.90), 1] = True  # left again: the load rises 40 ms after the opening, landed at 20 ms
    land[(t >= 1.22) & (t < 1.90), 1] = True
    landed = SimpleNamespace(times=t, sides=("r", "l"), in_contact=land)
    ev = [GaitEvent(0.195, "R", "foot_strike", "estimated"), GaitEvent(0.695, "L", "foot_strike", "estimated"),
          GaitEvent(0.80, "R", "foot_off", "estimated"), GaitEvent(1.24, "L", "foot_strike", "estimated"),
          GaitEvent(1.395, "R", "foot_strike", "estimated")]
    out, n = landed_strikes(ev, mask, landed)
    assert n == 1
    assert [(e.side, e.kind, round(e.time_s, 6)) for e in out] == [("R", "foot_strike", 0.225), ("L", "foot_strike", 0.695),
                                                                   ("R", "foot_off", 0.8), ("L", "foot_strike", 1.24),
                                                                   ("R", "foot_strike", 1.395)]
    assert all(e.source == "estimated" for e in out)


def test_double_support_strikes_move_to_the_landing_only_while_the_other_foot_is_loaded():
    """A strike whose estimated load rises more than a frame after the foot's landed contact opened moves
    back to that opening while the other foot carries the load (the split is not observable there); not
    after a flight phase, nor when the load rises within a frame of the opening."""
    from types import SimpleNamespace

    from gaitopt.gait import double_support_strikes

    t = np.round(np.arange(0, 2.0, 0.01), 10)
    land = np.zeros((len(t), 2), dtype=bool)
    fz = np.zeros((len(t), 2, 3))
    land[(t >= 0.20) & (t < 0.90), 0] = True  # right lands at 0.20 s, its load crosses 20 N at 0.345 s
    fz[(t >= 0.00) & (t < 0.50), 1, 2] = 500.0  # left loaded throughout the delay: double support
    land[(t >= 1.20) & (t < 1.60), 0] = True  # right lands at 1.20 s after a flight phase, load at 1.305 s
    land[(t >= 0.70) & (t < 1.10), 1] = True  # left lands at 0.70 s, load at 0.705 s (within a frame)
    fz[(t >= 0.70) & (t < 0.90), 0, 2] = 500.0
    landed = SimpleNamespace(times=t, sides=("r", "l"), in_contact=land)
    est = SimpleNamespace(times=t, sides=("r", "l"), f_W=fz)
    ev = [GaitEvent(0.345, "R", "foot_strike", "estimated"), GaitEvent(0.705, "L", "foot_strike", "estimated"),
          GaitEvent(1.305, "R", "foot_strike", "estimated"), GaitEvent(0.85, "R", "foot_off", "estimated")]
    out, n = double_support_strikes(ev, landed, est)
    assert n == 1
    assert [(e.side, e.kind, round(e.time_s, 6)) for e in out] == [("R", "foot_strike", 0.2), ("L", "foot_strike", 0.705),
                                                                   ("R", "foot_off", 0.85), ("R", "foot_strike", 1.305)]


def test_landing_contacts_open_only_once_the_point_has_landed(synth_run):
    """detect_contacts(landing=True): every point that opens a contact is at or below its rest height or
    descends slower than the vertical-velocity noise (3 sigma); the contacts open no earlier than without
    the rule and close at the same frames."""
    from gaitopt.grf import detect_contacts

    s, m, res, ga = synth_run
    kin = res.kinematics
    c0 = detect_contacts(m, kin)
    c1 = detect_contacts(m, kin, landing=True)
    vz_land = c1.info["landing_speed"]
    assert vz_land == pytest.approx(3.0 * c1.info["vertical_speed_noise"]) and c0.info["landing_speed"] is None
    # One detection yields both: the landed contacts of the default detection are those of landing=True.
    assert np.array_equal(c0.landed_in_contact, c1.in_contact) and np.array_equal(c1.landed_in_contact, c1.in_contact)
    assert not np.array_equal(c0.landed_in_contact, c0.in_contact)
    t = c1.times
    n_later = 0
    for f in range(len(c1.sides)):
        on0 = np.flatnonzero(np.diff(c0.in_contact[:, f].astype(int)) == 1) + 1
        on1 = np.flatnonzero(np.diff(c1.in_contact[:, f].astype(int)) == 1) + 1
        off0 = np.flatnonzero(np.diff(c0.in_contact[:, f].astype(int)) == -1) + 1
        off1 = np.flatnonzero(np.diff(c1.in_contact[:, f].astype(int)) == -1) + 1
        assert len(on0) == len(on1) and np.all(on1 >= on0) and np.all(on1 - on0 <= 0.1 / np.median(np.diff(t)))
        assert np.array_equal(off0, off1)
        n_later += int(np.sum(on1 > on0))
        vz = np.gradient(c1.p_WC[f][:, :, 2], t, axis=0)
        h = c1.p_WC[f][:, :, 2] - c1.floor_height - c1.rest_offset[f][None]
        for k in on1:
            new = c1.point_active[f][k]
            assert np.all((h[k, new] <= 0.0) | (vz[k, new] >= -vz_land)), (f, k)
    # The generator's heels land descending: the rule delays some openings.
    assert n_later >= 2


def test_pressed_foot_offs_delay_only_offs_whose_pressed_contact_closes_later():
    """A foot off whose contact closed while the pressed-point contact was still open moves by the delay
    between the two closings; one whose pressed contact closes with it, or beyond the window, stays."""
    from types import SimpleNamespace

    from gaitopt.gait import pressed_foot_offs

    t = np.round(np.arange(0, 2.0, 0.01), 10)
    mask = np.zeros((len(t), 2), dtype=bool)
    held = np.zeros_like(mask)
    mask[(t >= 0.20) & (t < 0.80), 0] = True  # right: closes at 0.80 s, pressed at 0.84 s
    held[(t >= 0.20) & (t < 0.84), 0] = True
    mask[(t >= 0.70) & (t < 1.30), 1] = True  # left: both close together
    held[(t >= 0.70) & (t < 1.30), 1] = True
    mask[(t >= 1.00) & (t < 1.40), 0] = True  # right again: pressed 0.3 s later (beyond the window)
    held[(t >= 1.00) & (t < 1.70), 0] = True
    ev = [GaitEvent(0.2, "R", "foot_strike", "estimated"), GaitEvent(0.795, "R", "foot_off", "estimated"),
          GaitEvent(1.295, "L", "foot_off", "estimated"), GaitEvent(1.395, "R", "foot_off", "estimated")]
    out, n = pressed_foot_offs(ev, mask, SimpleNamespace(times=t, sides=("r", "l"), in_contact=held))
    assert n == 1
    assert [(e.side, e.kind, round(e.time_s, 6)) for e in out] == [("R", "foot_strike", 0.2), ("R", "foot_off", 0.835),
                                                                   ("L", "foot_off", 1.295), ("R", "foot_off", 1.395)]
    assert all(e.source == "estimated" for e in out)


def test_pressed_contacts_close_no_earlier_and_only_for_a_point_below_its_rest_height(synth_run):
    """ContactState.pressed_in_contact: the same openings as the contacts; a contact held open longer is
    held by a point more than h_on below its rest height."""
    from gaitopt.grf import detect_contacts

    s, m, res, ga = synth_run
    c = detect_contacts(m, res.kinematics)
    a, b = c.in_contact, c.pressed_in_contact
    assert b.shape == a.shape and np.all(b[a])  # never closes earlier (nor opens later)
    for f in range(len(c.sides)):
        on_a = np.flatnonzero(np.diff(a[:, f].astype(int)) == 1) + 1
        on_b = np.flatnonzero(np.diff(b[:, f].astype(int)) == 1) + 1
        assert np.array_equal(on_a, on_b)
        h = c.p_WC[f][:, :, 2] - c.floor_height - c.rest_offset[f][None]
        extra = np.flatnonzero(b[:, f] & ~a[:, f])
        # The first frame of each extension has a point pressed below -h_on.
        firsts = extra[np.r_[True, np.diff(extra) > 1]] if len(extra) else extra
        assert all((h[k] < -c.height_on).any() for k in firsts), firsts


def test_sole_points_from_markers_follow_the_measured_foot_markers(synth_run):
    """The sole points moved with the foot's measured markers: the fitted points where the measured markers are
    the model's, moved by a foot's markers' rigid translation (that foot only), None on other frames."""
    from dataclasses import replace

    from gaitopt.grf import sole_points_from_markers

    s, m, res, ga = synth_run
    kin = res.kinematics
    fitted = m.contact_positions(kin.q)
    names = [n for n in m.marker_names if n in s.trial.marker_names and (not kin.marker_names or n in kin.marker_names)]
    p = np.full((len(kin.times), len(names), 3), np.nan)
    p[:] = m.marker_positions(kin.q)[:, [m.marker_names.index(n) for n in names]]
    exact = replace(s.trial, times=np.asarray(kin.times, float), marker_names=tuple(names), p_WM=p, forceplates=(), events=())
    pts = sole_points_from_markers(m, kin, exact)
    for side in fitted:
        np.testing.assert_allclose(pts[side], fitted[side], atol=1e-9)
    # The right foot's markers 10 mm higher and 5 mm forward on frames 20-40: its points follow, the left foot's stay.
    r_bodies = set(m.contacts["r"].point_bodies) | {m.contacts["r"].body}
    cols = [i for i, n in enumerate(names) if m.markers[m.marker_names.index(n)].body in r_bodies]
    assert len(cols) >= 2
    moved = p.copy()
    moved[20:41, cols] += np.array([0.005, 0.0, 0.010])
    pts = sole_points_from_markers(m, kin, replace(exact, p_WM=moved))
    np.testing.assert_allclose(pts["r"][20:41] - fitted["r"][20:41], np.broadcast_to([0.005, 0.0, 0.010], fitted["r"][20:41].shape), atol=1e-9)
    np.testing.assert_allclose(pts["r"][:20], fitted["r"][:20], atol=1e-9)
    np.testing.assert_allclose(pts["l"], fitted["l"], atol=1e-9)
    # Frames that are not the trial's: no points.
    assert sole_points_from_markers(m, kin, replace(exact, times=exact.times + 0.003)) is None


def test_detect_contacts_on_given_points_uses_them(synth_run):
    """detect_contacts(points=...): the fitted points give the default contacts; a foot held 0.3 m up is never
    in contact (floor given), the other foot's contacts unchanged."""
    from gaitopt.grf import detect_contacts

    s, m, res, ga = synth_run
    kin = res.kinematics
    c0 = detect_contacts(m, kin, floor_height=0.0)
    pos = m.contact_positions(kin.q)
    c1 = detect_contacts(m, kin, floor_height=0.0, points=pos)
    assert np.array_equal(c0.in_contact, c1.in_contact) and np.array_equal(c0.landed_in_contact, c1.landed_in_contact)
    up = dict(pos, r=pos["r"] + np.array([0.0, 0.0, 0.3]))
    c2 = detect_contacts(m, kin, floor_height=0.0, points=up)
    f_r, f_l = c2.sides.index("r"), c2.sides.index("l")
    assert c0.in_contact[:, f_r].any() and not c2.in_contact[:, f_r].any()
    assert np.array_equal(c2.in_contact[:, f_l], c0.in_contact[:, f_l])


def test_landed_strikes_earlier_moves_a_strike_back_to_an_earlier_landing():
    """landed_strikes(earlier=True): a strike whose landed contact opened before its own contact moves back by
    the difference (within the window); later landings still delay it; without ``earlier`` it stays."""
    from types import SimpleNamespace

    from gaitopt.gait import landed_strikes

    t = np.round(np.arange(0, 2.0, 0.01), 10)
    mask = np.zeros((len(t), 2), dtype=bool)
    land = np.zeros_like(mask)
    mask[(t >= 0.30) & (t < 0.80), 0] = True  # right: contact at 0.30 s, landed at 0.27 s
    land[(t >= 0.27) & (t < 0.80), 0] = True
    mask[(t >= 0.70) & (t < 1.30), 1] = True  # left: landed at 0.73 s (later)
    land[(t >= 0.73) & (t < 1.30), 1] = True
    mask[(t >= 1.60) & (t < 1.90), 0] = True  # right again: landed 0.3 s before (beyond the window)
    land[(t >= 1.30) & (t < 1.90), 0] = True
    landed = SimpleNamespace(times=t, sides=("r", "l"), in_contact=land)
    ev = [GaitEvent(0.295, "R", "foot_strike", "estimated"), GaitEvent(0.695, "L", "foot_strike", "estimated"),
          GaitEvent(1.595, "R", "foot_strike", "estimated")]
    out, n = landed_strikes(ev, mask, landed, earlier=True)
    assert n == 2
    assert [(e.side, round(e.time_s, 6)) for e in out] == [("R", 0.265), ("L", 0.725), ("R", 1.595)]
    out, n = landed_strikes(ev, mask, landed)
    assert n == 1 and [round(e.time_s, 6) for e in out] == [0.295, 0.725, 1.595]
