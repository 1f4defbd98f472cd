"""End to end: the synthetic trial's truth, `gaitopt demo`, `gaitopt run` on shared trials."""

from __future__ import annotations

import json

import numpy as np
import pytest

from _cli import the_error_line
from gaitopt.cli import main
from gaitopt.io import read_storage


@pytest.fixture(scope="module")
def synth():
    from gaitopt.synthetic import make_walking_trial

    return make_walking_trial()


def test_synthetic_truth_is_dynamically_consistent(synth):
    from gaitopt.dynamics import inverse_dynamics
    from gaitopt.model import load_model

    m = load_model(synth.model_name, height_m=synth.height_m, mass_kg=synth.mass_kg, markerset=synth.markerset)
    jl = inverse_dynamics(m, synth.kinematics, synth.loads, loads_source="truth")
    bw = m.total_mass * 9.80665
    # The true per-foot loads balance the motion exactly: no residual force or moment.
    assert np.max(np.abs(jl.residual_force_W)) < 1e-6 * bw
    assert np.max(np.abs(jl.residual_moment_W)) < 1e-6 * bw
    # Loads are unilateral, only on stance feet, and their CoPs lie under the feet.
    f = synth.loads.f_W
    assert np.all(f[:, :, 2] >= -1e-9)
    assert np.all(np.linalg.norm(f[~synth.loads.in_contact], axis=-1) == 0)
    assert synth.cop_inside_fraction == 1.0
    # At least two strides and double stance.
    strikes = [e for e in synth.trial.events if e.kind == "foot_strike" and e.side == "R"]
    assert len(strikes) >= 3
    assert synth.loads.in_contact.all(axis=1).sum() > 20


def test_synthetic_stance_feet_do_not_slide(synth):
    from gaitopt.model import load_model

    m = load_model(synth.model_name, height_m=synth.height_m, mass_kg=synth.mass_kg, markerset=synth.markerset)
    c = m.contact_positions(synth.kinematics.q)
    dt = np.diff(synth.kinematics.times)[:, None]
    for j, side in enumerate(synth.loads.sides):
        # During foot-flat (all calcaneus points on the floor) the points do not move.
        p = c[side][:, :4]
        flat = np.all(np.abs(p[:, :, 2]) < 1e-6, axis=1)
        both = flat[1:] & flat[:-1]
        v = np.linalg.norm(np.diff(p, axis=0), axis=2) / dt
        assert both.sum() > 20
        assert np.max(v[both]) < 1e-6


def test_synthetic_heel_lands_moving_and_loads_at_contact(synth):
    """The truth's landing: the load starts when the heel reaches the floor, the heel arrives moving (not at rest
    above its footprint) and comes to rest within tens of ms as the heel pad compresses, never below the floor."""
    from gaitopt.model import load_model
    from gaitopt.synthetic import _Gait

    g = _Gait()
    depth = 0.5 * g.landing_down_mps * g.landing_s  # heel pad compression: heel height at contact above its rest
    m = load_model(synth.model_name, height_m=synth.height_m, mass_kg=synth.mass_kg, markerset=synth.markerset)
    c = m.contact_positions(synth.kinematics.q)
    t = synth.kinematics.times
    dt = float(t[1] - t[0])
    n_strikes = 0
    for j, side in enumerate(synth.loads.sides):
        heel = [i for i, n in enumerate(m.contacts[side].point_names) if "heel" in n]
        z_heel = c[side][:, heel, 2].min(axis=1)
        assert z_heel.min() > -1e-9  # the heel never goes through the floor
        fz = synth.loads.f_W[:, j, 2]
        on = synth.loads.in_contact[:, j]
        # Loaded only when a sole point is within the heel pad's compression of the floor.
        assert np.all(c[side][fz > 0, :, 2].min(axis=1) < depth + 1e-6)
        for i in np.flatnonzero(on[1:] & ~on[:-1]) + 1:
            n_strikes += 1
            assert np.all(fz[max(i - 5, 0) : i] == 0) and fz[i + 1] > 0  # unloaded before contact, loaded right after it
            # At contact the heel is still above its rest height and moving down and forward ...
            assert z_heel[i] > 0.5 * depth
            v = (c[side][i + 1, heel] - c[side][i, heel]).mean(axis=0) / dt
            assert v[2] < -0.05 and v[0] > 0.2
            # ... and it is at rest on the floor within 60 ms.
            k = i + int(round(0.06 / dt))
            assert z_heel[k] < 1e-6
            assert np.max(np.linalg.norm(c[side][k + 1, heel] - c[side][k, heel], axis=1)) / dt < 1e-3
    assert n_strikes >= 3


def test_synthetic_is_deterministic(synth):
    from gaitopt.synthetic import make_walking_trial

    again = make_walking_trial()
    assert np.array_equal(again.trial.p_WM, synth.trial.p_WM)
    assert np.array_equal(again.loads.f_W, synth.loads.f_W)
    noisy1 = make_walking_trial(noise_m=0.002, gap_fraction=0.1, seed=3, duration_s=0.6, n_balance_iterations=0)
    noisy2 = make_walking_trial(noise_m=0.002, gap_fraction=0.1, seed=3, duration_s=0.6, n_balance_iterations=0)
    assert np.array_equal(noisy1.trial.p_WM, noisy2.trial.p_WM, equal_nan=True)
    assert 0.05 < np.isnan(noisy1.trial.p_WM[..., 0]).mean() < 0.15


def test_demo_end_to_end(demo_outputs):
    out = demo_outputs  # gaitopt demo --out DIR --quiet (tests/conftest.py), shared with test_report_structure.py
    for name in ("ik.mot", "marker_errors.sto", "grf_estimated.mot", "grf_estimated.xml", "id_estimated_grf.sto",
                 "id_measured_grf.sto", "summary.json", "report.html", "replay.html", "joint_angles.svg", "grf.svg",
                 "joint_moments.svg", "residuals.svg", "marker_errors.svg"):
        assert (out / name).is_file(), name
    s = json.loads((out / "summary.json").read_text())
    for key in ("n_frames", "marker_rms_m", "marker_max_m", "grf", "residuals", "timings_s", "stages_run", "demo_accuracy"):
        assert key in s, key
    acc = s["demo_accuracy"]
    assert acc["angle_rms_deg"] < 1.0
    assert acc["total_grf_rms_bw"] < 0.01
    ik = read_storage(out / "ik.mot")
    assert "knee_angle_r" in ik.labels and ik.in_degrees
    err = read_storage(out / "marker_errors.sto")
    assert list(err.labels) == ["total_squared_error", "marker_error_RMS", "marker_error_max"]
    ids = read_storage(out / "id_estimated_grf.sto")
    assert "knee_angle_r_moment" in ids.labels and "pelvis_tx_force" in ids.labels
    grf = read_storage(out / "grf_estimated.mot")
    assert {"ground_force_r_vx", "ground_force_l_vy", "ground_force_r_px", "ground_torque_l_y"} <= set(grf.labels)
    # Nothing left behind from the atomic write.
    assert [p.name for p in out.parent.iterdir()] == ["demo"]


def test_auto_cutoff_follows_the_motion_not_the_marker_noise():
    from gaitopt.pipeline import choose_cutoff
    from gaitopt.synthetic import make_walking_trial

    clean = make_walking_trial(n_balance_iterations=0, duration_s=1.5)
    noisy = make_walking_trial(n_balance_iterations=0, duration_s=1.5, noise_m=0.003, seed=1)
    fc_clean, info_clean = choose_cutoff(clean.trial, "auto")
    fc_noisy, info_noisy = choose_cutoff(noisy.trial, "auto")
    # 8 x the stride frequency (1 / 1.1 s) with or without 3 mm of marker noise (measured 7.24 / 7.25 Hz).
    assert fc_clean == pytest.approx(8 / 1.1, rel=0.02)
    assert fc_noisy == pytest.approx(fc_clean, rel=0.01)
    with pytest.raises(ValueError):
        choose_cutoff(clean.trial, 80.0)  # above Nyquist of 100 Hz markers


def test_run_fails_cleanly_on_missing_file(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.c3d"), "--out", str(tmp_path / "o")]) == 2
    the_error_line(capsys.readouterr().err, "nope.c3d")
    assert not (tmp_path / "o").exists()


DOCUMENTED_FILES = ("ik.mot", "marker_errors.sto", "grf_estimated.mot", "grf_estimated.xml", "id_estimated_grf.sto",
                    "id_measured_grf.sto", "summary.json", "report.html", "joint_angles.svg", "grf.svg", "joint_moments.svg",
                    "residuals.svg", "marker_errors.svg", "cycles.csv", "spatiotemporal.csv", "events.csv")


# Kinematics-only per-foot GRF against the plates, over each foot's loaded frames.  Measured (2026-12, this
# branch): subject01 RMSE x 0.034/0.029, y 0.011/0.015, z 0.078/0.059 BW (r/l), CoP median 27/24 mm, r_x 0.97/0.96,
# r_z 0.97/0.98; Plug-in Gait x 0.036/0.036, y 0.018/0.017, z 0.053/0.059 BW, CoP 29/29 mm, r_x 0.95/0.94, r_z
# 0.98/0.98.  The same bounds for every trial, a margin above the worst of the two.
GRF_RMSE_BW = {"x": 0.045, "y": 0.025, "z": 0.10}
GRF_MIN_R = {"x": 0.9, "z": 0.95}  # mediolateral forces are small and noisy: bounded by their RMSE only
COP_MEDIAN_M = 0.035


def _check_grf_against_plates(grf):
    for side in ("r", "l"):
        for ax, lim in GRF_RMSE_BW.items():
            row = grf[side][ax]
            assert row["n_frames"] >= 30, (side, ax, row)
            assert row["rmse_bw"] <= lim, f"{side} {ax}: RMSE {row['rmse_bw']:.3f} BW > {lim}"
        for ax, lim in GRF_MIN_R.items():
            assert grf[side][ax]["r"] >= lim, f"{side} {ax}: r {grf[side][ax]['r']:.3f} < {lim}"
        assert grf["cop_median_error_m"][side] <= COP_MEDIAN_M, f"{side}: CoP median error {grf['cop_median_error_m'][side]:.3f} m"


def _check_run_outputs(out, model_coords):
    for name in DOCUMENTED_FILES:
        assert (out / name).is_file(), name
    s = json.loads((out / "summary.json").read_text())
    assert s["stages_run"] == ["model", "ik", "grf_estimated", "grf_measured", "id"]
    for side in ("r", "l"):
        for ax in "xyz":
            row = s["grf"][side][ax]
            assert set(row) >= {"rmse_n", "rmse_bw", "r"}
    _check_grf_against_plates(s["grf"])
    ik = read_storage(out / "ik.mot")
    assert set(model_coords) <= set(ik.labels)
    ids = read_storage(out / "id_measured_grf.sto")
    assert all(f"{c}_moment" in ids.labels or f"{c}_force" in ids.labels for c in model_coords)
    return s


def test_run_subject01_opensim_model(shared, tmp_path):
    d = "opensim/gait2392_subject01"
    out = tmp_path / "s01"
    rc = main(["run", str(shared(f"{d}/subject01_walk1.trc")), "--model", str(shared(f"{d}/subject01_simbody.osim")),
               "--forces", str(shared(f"{d}/subject01_walk1_grf.mot")), "--out", str(out), "--quiet", "--no-replay"])
    assert rc == 0
    s = _check_run_outputs(out, ["hip_flexion_r", "knee_angle_r", "ankle_angle_l", "pelvis_tx"])
    assert s["marker_rms_m"] < 0.03


def test_run_per_frame_ik_id_outputs_like_opensims_tools(shared, tmp_path):
    """--ik frame --outputs ik-id: OpenSim's IK tool then its ID tool (per-frame IK, 6 Hz low-pass, spline derivatives),
    writing only the IK, marker-error, ID files and summary.json; the IK agrees with OpenSim 4.6's own."""
    d = "opensim/gait2392_subject01"
    out = tmp_path / "s01f"
    rc = main(["run", str(shared(f"{d}/subject01_walk1.trc")), "--model", str(shared(f"{d}/subject01_simbody.osim")),
               "--ik-setup", str(shared(f"{d}/subject01_Setup_IK.xml")), "--forces", str(shared(f"{d}/subject01_walk1_grf.mot")),
               "--grf", "measured", "--ik", "frame", "--outputs", "ik-id", "--cutoff", "6",  # OpenSim's ID setup: 6 Hz
               "--out", str(out), "--quiet"])
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == ["id_measured_grf.sto", "ik.mot", "marker_errors.sto", "summary.json"]
    s = json.loads((out / "summary.json").read_text())
    assert s["derivatives"].startswith("per-frame IK") and "6 Hz" in s["derivatives"]
    ref, ik = read_storage(shared(f"{d}/reference_opensim46/subject01_walk1_ik.mot")), read_storage(out / "ik.mot")
    for c in ("hip_flexion_r", "knee_angle_r", "ankle_angle_r"):  # degrees; measured 0.6, 1.3, 1.9
        mine = np.interp(ref.times, ik.times, ik.data[:, ik.labels.index(c)])
        assert np.sqrt(np.mean((mine - ref.data[:, ref.labels.index(c)]) ** 2)) < 3.0, c


def test_run_c3d_with_static_calibration(shared, tmp_path):
    w = "c3d/walking"
    out = tmp_path / "pig"
    rc = main(["run", str(shared(f"{w}/PiG_Motion3_FF.c3d")), "--static", str(shared(f"{w}/PiG_Calibration-FlatFoot-One.c3d")),
               "--out", str(out), "--quiet", "--no-replay"])
    assert rc == 0
    s = _check_run_outputs(out, ["hip_flexion_r", "knee_angle_l", "ankle_angle_r"])
    assert s["model"]["calibrated"] is True
    assert (out / "calibrated_model.sdf").is_file() and (out / "calibrated_model.json").is_file()
    assert s["marker_rms_m"] < 0.015
    # The three plates, assigned with the run's own model and kinematics: each to the foot whose strike
    # (Vicon's events in the file, an independent record) starts its loading and whose foot-off ends it.
    import warnings

    from gaitopt.dynamics import kinematics_from_storage
    from gaitopt.grf import assign_plates_to_feet
    from gaitopt.io import read_c3d
    from gaitopt.kinematics import load_calibrated

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trial = read_c3d(shared(f"{w}/PiG_Motion3_FF.c3d"))
    model = load_calibrated(out / "calibrated_model.json")
    kin = kinematics_from_storage(out / "ik.mot", model)
    loads = assign_plates_to_feet(trial, model, kin.q, times=kin.times)
    got = {a["plate"]: a for a in loads.info["assignment"]}
    assert sorted(got) == [1, 2, 3] and len(loads.info["assignment"]) == 3  # one loaded interval per plate

    def nearest(kind, t):
        ev = min((e for e in trial.events if e.kind == kind), key=lambda e: abs(e.time_s - t))
        assert abs(ev.time_s - t) < 0.05, (kind, t, ev)
        return ev.side.lower()

    for a in got.values():
        assert a["side"] == nearest("foot_strike", a["t0"]) == nearest("foot_off", a["t1"]), a
        assert not a["ambiguous"] and a["distance_m"][a["side"]] < 0.1  # the CoP is under the chosen foot
    assert {k: a["side"] for k, a in got.items()} == {1: "l", 2: "r", 3: "l"}
    # The per-foot scores are over the frames those plates load that foot (>20 N): the left foot both of its plates.
    for j, side in enumerate(loads.sides):
        assert s["grf"][side]["z"]["n_frames"] == int((loads.f_W[:, j, 2] > 20.0).sum()) > 0
    assert s["grf"]["l"]["z"]["n_frames"] > 1.5 * s["grf"]["r"]["z"]["n_frames"]


def test_failed_write_leaves_no_partial_output(tmp_path, monkeypatch, synth):
    from gaitopt import plots
    from gaitopt.model import load_model
    from gaitopt.pipeline import run

    m = load_model(synth.model_name, height_m=synth.height_m, mass_kg=synth.mass_kg, markerset=synth.markerset)
    short = synth.trial.__class__(times=synth.trial.times[:60], marker_names=synth.trial.marker_names, p_WM=synth.trial.p_WM[:60],
                                  rate_hz=synth.trial.rate_hz, subject=synth.trial.subject, provenance=synth.trial.provenance)
    res = run(short, model=m, grf="estimated", cutoff_hz=None, progress=False)
    out = tmp_path / "out"
    out.mkdir()
    (out / "previous.txt").write_text("an earlier complete run")
    (out / "summary.json").write_text("{}")  # an earlier gaitopt output: write replaces it whole (a user's folder it refuses)

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(plots, "plot_marker_errors", boom)
    with pytest.raises(RuntimeError):
        res.write(out, replay=False)
    # The earlier folder is untouched and no temporary folder is left behind.
    assert sorted(p.name for p in out.iterdir()) == ["previous.txt", "summary.json"]
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
    assert res.summary["stages_run"] == ["model", "ik", "grf_estimated", "id"]


def test_mass_taken_from_plates_when_the_file_has_none(synth):
    from dataclasses import replace

    from gaitopt.io.trial import Subject
    from gaitopt.pipeline import run

    trial = replace(synth.trial, subject=Subject(mass_kg=None, height_m=synth.height_m))
    with pytest.warns(UserWarning, match="from the force plates"):
        res = run(trial, grf="both", progress=False)
    # Virtual plates under both feet: the plates' weight is the true 72 kg, not the shipped model's 75 kg.
    assert res.model.total_mass == pytest.approx(synth.mass_kg, rel=0.02)
    assert "force plates" in res.summary["model"]["mass_source"]
    assert "mass_from_plates" in res.stages_run


def test_auto_cutoff_survives_scattered_gaps():
    from gaitopt.pipeline import choose_cutoff
    from gaitopt.synthetic import make_walking_trial

    gappy = make_walking_trial(n_balance_iterations=0, duration_s=1.5, noise_m=0.002, gap_fraction=0.1, seed=2)
    fc, info = choose_cutoff(gappy.trial, "auto")
    assert fc == pytest.approx(8 / 1.1, rel=0.02)  # the stride is found through 10 % missing samples (measured 7.24 Hz)
    assert info["method"].startswith("stride harmonics")


def test_a_fit_that_misses_the_markers_by_decimetres_is_refused():
    """check_marker_fit: a median marker RMS above 10 cm is a SolveError naming the file and the labels read."""
    from types import SimpleNamespace

    from gaitopt.errors import SolveError
    from gaitopt.pipeline import MAX_MEDIAN_MARKER_RMS_M, check_marker_fit

    trial = SimpleNamespace(provenance=SimpleNamespace(source="lab/trial7.c3d"))
    good = SimpleNamespace(marker_rms=np.r_[np.full(50, 0.012), np.full(5, 0.4)], n_frames=55)
    check_marker_fit(good, trial)  # a few bad frames do not make the fit wrong
    bad = SimpleNamespace(marker_rms=np.full(55, 2 * MAX_MEDIAN_MARKER_RMS_M), n_frames=55)
    with pytest.raises(SolveError, match=r"lab/trial7\.c3d: the model does not fit the markers: median marker RMS 200 mm .*"
                                         r"read as r asis->RASI"):
        check_marker_fit(bad, trial, {"marker_labels_mapped": {"r asis": "RASI"}})
