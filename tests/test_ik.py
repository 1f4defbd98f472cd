"""Marker IK: fast kinematics vs Drake, synthetic exact answers, noise, gaps, bounds, OpenSim's reference."""

from __future__ import annotations

import numpy as np
import pytest

from _mini_humanoid import mini_humanoid, random_poses
from gaitopt.io.trial import Trial
from gaitopt.kinematics import CoordinateTask, solve_ik, solve_trajectory, summarize
from gaitopt.kinematics._fastfk import KinematicTree

S01 = "opensim/gait2392_subject01"


@pytest.fixture(scope="module")
def mini():
    return mini_humanoid()


def smooth_motion(model, T=120, rate=100.0, seed=0):
    """A smooth walking-like motion inside the limits (q of shape (T, nq)) and its times."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / rate
    q = np.tile(model.default_q, (T, 1))
    for i, (n, u) in enumerate(zip(model.coordinate_names, model.coordinate_units)):
        if n == "pelvis_tx":
            q[:, i] = 1.2 * t
        elif n == "pelvis_tz":
            q[:, i] = 0.95 + 0.02 * np.sin(2 * np.pi * t)
        elif u == "rad" and not model.locked[i]:
            lo, hi = max(model.lower[i], -0.6), min(model.upper[i], 0.6)
            mid, amp = 0.5 * (lo + hi), 0.4 * (hi - lo)
            q[:, i] = mid + amp * np.sin(2 * np.pi * 0.9 * t + rng.uniform(0, 2 * np.pi))
    return t, q


def make_trial(model, t, p):
    rate = float(1 / np.median(np.diff(t))) if len(t) > 1 else 100.0
    return Trial(times=t, marker_names=model.marker_names, p_WM=p, rate_hz=rate)


def check_tree_against_drake(model, q):
    kt = KinematicTree(model)
    kt.drake_max_batch = 0  # force the numpy path
    slots = np.array([kt.body_slot(m.body) for m in model.markers])
    p_BM = np.array([m.p_BM for m in model.markers])
    p, J = kt.points(q, slots, p_BM)
    for t in range(len(q)):
        p_d, J_d = model.marker_positions_and_jacobian(q[t])
        np.testing.assert_allclose(p[t], p_d, atol=1e-12, rtol=0)
        np.testing.assert_allclose(J[t], J_d, atol=1e-12, rtol=0)


def test_fast_kinematics_matches_drake_mini(mini):
    q = random_poses(mini, 6, np.random.default_rng(3), spread=1.0)
    check_tree_against_drake(mini, q)


def test_fast_kinematics_matches_drake_imported_osim(shared):
    from gaitopt.model.osim import load_osim

    model = load_osim(shared(f"{S01}/subject01_simbody.osim"))
    rng = np.random.default_rng(0)
    q = np.clip(model.default_q + rng.uniform(-0.6, 0.6, (4, model.nq)), model.lower, model.upper)
    check_tree_against_drake(model, q)


def test_exact_markers_recover_coordinates(mini):
    t, q = smooth_motion(mini)
    kin = solve_ik(mini, make_trial(mini, t, mini.marker_positions(q)))
    assert np.all(kin.info["converged"])
    np.testing.assert_allclose(kin.q, q, atol=1e-6)
    assert np.nanmax(kin.marker_max) < 1e-6


def test_random_poses_recovered_from_automatic_initialisation(mini):
    """Unrelated random poses (no temporal continuity): every frame relies on the initialisation + repair."""
    rng = np.random.default_rng(7)
    q = random_poses(mini, 3, rng, spread=0.5)
    for k in range(3):
        kin = solve_ik(mini, make_trial(mini, np.array([0.0]), mini.marker_positions(q[k : k + 1])))
        np.testing.assert_allclose(kin.q[0], q[k], atol=1e-6)


def test_noise_gives_marker_rms_at_noise_level(mini):
    t, q = smooth_motion(mini, T=100)
    sigma = 0.005
    rng = np.random.default_rng(1)
    p = mini.marker_positions(q) + rng.normal(0, sigma, (len(t), len(mini.markers), 3))
    kin = solve_ik(mini, make_trial(mini, t, p))
    M = len(mini.markers)
    # Least-squares residual of 3M noisy coordinates fitted with nq parameters.
    expected = sigma * np.sqrt(3) * np.sqrt(1 - mini.nq / (3 * M))
    rms = np.sqrt(np.mean(kin.marker_rms**2))
    assert rms == pytest.approx(expected, rel=0.05)
    # Model markers recomputed independently by Drake FK reproduce the reported errors.
    d = np.linalg.norm(mini.marker_positions(kin.q) - p, axis=2)
    np.testing.assert_allclose(kin.marker_error, d, atol=1e-12)


def test_missing_markers_dropped_per_frame(mini):
    t, q = smooth_motion(mini, T=80)
    p = mini.marker_positions(q)
    rng = np.random.default_rng(2)
    gone = rng.random(p.shape[:2]) < 0.2
    p[gone] = np.nan
    kin = solve_ik(mini, make_trial(mini, t, p))
    assert np.all(kin.info["converged"])
    assert np.nanmax(kin.marker_max) < 1e-6
    assert np.all(np.isnan(kin.marker_error[gone]))
    # Pelvis and thighs keep >= 3 markers in most frames: their coordinates are recovered there.
    i = mini.coordinate_index("hip_flexion_r")
    np.testing.assert_allclose(np.median(np.abs(kin.q[:, i] - q[:, i])), 0, atol=1e-6)


def test_bounds_locked_and_coordinate_tasks(mini):
    t, q = smooth_motion(mini, T=20)
    ik_ = mini.coordinate_index("knee_angle_r")
    q[:, ik_] = -0.5  # beyond the knee's lower limit -0.2: markers pull past the bound
    p = mini.marker_positions(q)
    kin = solve_ik(mini, make_trial(mini, t, p))
    assert np.all(kin.q[:, ik_] >= mini.lower[ik_] - 1e-12)
    np.testing.assert_allclose(kin.q[:, ik_], mini.lower[ik_], atol=1e-9)
    # A heavy coordinate task holds a coordinate at its target against the markers.
    ia = mini.coordinate_index("lumbar_extension")
    kin2 = solve_ik(mini, make_trial(mini, t, p), coordinate_tasks=[CoordinateTask("lumbar_extension", 1e8, 0.123)])
    np.testing.assert_allclose(kin2.q[:, ia], 0.123, atol=1e-4)


def test_weights_select_markers_and_report(mini):
    t, q = smooth_motion(mini, T=10)
    p = mini.marker_positions(q)
    w = {n: 1.0 for n in mini.marker_names}
    w["C7"] = 0.0
    kin = solve_ik(mini, make_trial(mini, t, p), marker_weights=w)
    assert "C7" not in kin.marker_names
    s = summarize(kin)
    assert s["frames"] == 10 and s["mean_rms_m"] < 1e-6 and s["worst_marker"] in kin.marker_names


def test_trajectory_mode_smooths_and_reports_cost(mini):
    t, q = smooth_motion(mini, T=100)
    rng = np.random.default_rng(4)
    p = mini.marker_positions(q) + rng.normal(0, 0.005, (len(t), len(mini.markers), 3))
    trial = make_trial(mini, t, p)
    per_frame = solve_ik(mini, trial)
    traj = solve_trajectory(mini, trial, initial=per_frame)
    rot = np.array([u == "rad" for u in mini.coordinate_units])
    qdd_true = np.gradient(np.gradient(q, t, axis=0), t, axis=0)
    inner = slice(5, -5)
    err_pf = np.sqrt(np.mean((per_frame.qdd - qdd_true)[inner][:, rot] ** 2))
    err_tr = np.sqrt(np.mean((traj.qdd - qdd_true)[inner][:, rot] ** 2))
    assert err_tr < 0.2 * err_pf
    assert np.sqrt(np.mean((traj.q - q)[:, rot] ** 2)) < np.sqrt(np.mean((per_frame.q - q)[:, rot] ** 2))
    assert traj.derivative_method == "trajectory-ik"
    inc = traj.info["smoothing_rms_increase_m"]
    assert inc >= 0 and inc == pytest.approx(np.nanmean(traj.marker_rms) - np.nanmean(per_frame.marker_rms), abs=1e-12)


# Agreement with OpenSim 4.6's IK on subject01 (121 frames), measured: rotational coordinates at most 0.033 deg
# RMS (lumbar_rotation; the others 0.015 deg or less) and 0.12 deg at any frame; pelvis translations at most
# 1.1e-5 m RMS and 5.1e-5 m at any frame.  Tolerances: a small margin above, on every coordinate.
IK_DEG_RMS, IK_DEG_MAX = 0.05, 0.2
IK_M_RMS, IK_M_MAX = 3e-5, 1e-4


def _assert_like_opensim_ik(model, coordinate, ref):
    """Every coordinate of the model against OpenSim's IK output ``ref`` (degrees and metres)."""
    assert set(model.coordinate_names) <= set(ref.labels)
    bad = {}
    for n, u in zip(model.coordinate_names, model.coordinate_units):
        got = np.rad2deg(coordinate(n)) if u == "rad" else coordinate(n)
        d = got - ref.column(n)
        rms, mx = float(np.sqrt(np.mean(d**2))), float(np.abs(d).max())
        lim = (IK_DEG_RMS, IK_DEG_MAX) if u == "rad" else (IK_M_RMS, IK_M_MAX)
        if not (rms <= lim[0] and mx <= lim[1]):
            bad[n] = (rms, mx)
    assert not bad, f"coordinates off OpenSim's IK (RMS, max): {bad}"


def test_subject01_matches_opensim_reference(shared):
    from gaitopt.io.opensim import read_storage
    from gaitopt.kinematics import solve_ik_setup

    kin, setup, model = solve_ik_setup(shared(f"{S01}/subject01_Setup_IK.xml"))
    ref = read_storage(shared(f"{S01}/reference_opensim46/subject01_walk1_ik.mot"))
    err = read_storage(shared(f"{S01}/reference_opensim46/subject01_ik_marker_errors.sto"))
    assert kin.n_frames == len(ref.times) == 121
    _assert_like_opensim_ik(model, kin.coordinate, ref)
    # The same minimum: per frame the marker RMS is OpenSim's (measured: at most 8.9e-6 m above it, and on
    # average 1.6e-6 m below it).
    ref_rms = err.column("marker_error_RMS")
    assert np.all(kin.marker_rms <= ref_rms + 2e-5)
    assert np.mean(kin.marker_rms) <= np.mean(ref_rms)


def test_cli_setup_writes_opensim_files(shared, tmp_path, capsys):
    from gaitopt.cli import main
    from gaitopt.io.opensim import read_storage

    rc = main(["ik", "--setup", str(shared(f"{S01}/subject01_Setup_IK.xml")), "--out", str(tmp_path)])
    assert rc == 0
    mot = read_storage(tmp_path / "subject01_walk1_ik.mot")
    ref = read_storage(shared(f"{S01}/reference_opensim46/subject01_walk1_ik.mot"))
    assert mot.labels == ref.labels and mot.in_degrees
    np.testing.assert_allclose(mot.times, ref.times, atol=1e-6)
    # the file holds the solution: OpenSim's, within the same tolerances (degrees on disk)
    from gaitopt.model import load_model

    model = load_model(shared(f"{S01}/subject01_simbody.osim"))
    units = dict(zip(model.coordinate_names, model.coordinate_units))
    _assert_like_opensim_ik(model, lambda n: np.deg2rad(mot.column(n)) if units[n] == "rad" else mot.column(n), ref)
    sto = read_storage(tmp_path / "subject01_ik_marker_errors.sto")
    assert sto.labels == ("total_squared_error", "marker_error_RMS", "marker_error_max")
    assert np.all(sto.column("marker_error_max") >= sto.column("marker_error_RMS"))
    out = capsys.readouterr().out
    assert "wall time" in out and "marker RMS" in out


@pytest.mark.parametrize("name,markerset", [("humanoid", "plugin_gait"), ("humanoid", "isb"), ("humanoid", "gait2392"), ("humanoid_female", "plugin_gait")])
def test_shipped_models_exact_noise_and_gaps(name, markerset):
    from gaitopt.model import load_model

    model = load_model(name, markerset=markerset)
    t, q = smooth_motion(model, T=40)
    # Coordinates without a marker-observable effect on this set (e.g. toes without toe markers,
    # subtalar/mtp without enough foot markers) are identified only up to the solver's accuracy:
    # compare those the set observes (columns of the marker Jacobian with full rank at the pose).
    _, J = model.marker_positions_and_jacobian(q[0])
    J = J.reshape(-1, model.nq)
    observable = np.linalg.norm(J, axis=0) > 1e-9
    p = model.marker_positions(q)
    kin = solve_ik(model, make_trial(model, t, p))
    assert np.nanmax(kin.marker_max) < 1e-6
    np.testing.assert_allclose(kin.q[:, observable], q[:, observable], atol=1e-6)
    rng = np.random.default_rng(11)
    noisy = solve_ik(model, make_trial(model, t, p + rng.normal(0, 0.005, p.shape)))
    M = len(kin.marker_names)
    expected = 0.005 * np.sqrt(3) * np.sqrt(1 - observable.sum() / (3 * M))
    assert np.sqrt(np.mean(noisy.marker_rms**2)) == pytest.approx(expected, rel=0.1)
    gaps = p.copy()
    gaps[rng.random(p.shape[:2]) < 0.2] = np.nan
    gk = solve_ik(model, make_trial(model, t, gaps))
    assert np.all(gk.info["converged"]) and np.nanmax(gk.marker_max) < 1e-6


def test_fast_kinematics_matches_drake_shipped_humanoid():
    from gaitopt.model import load_model

    model = load_model("humanoid")
    rng = np.random.default_rng(1)
    q = np.clip(model.default_q + rng.uniform(-0.6, 0.6, (4, model.nq)), model.lower, model.upper)
    check_tree_against_drake(model, q)


def test_cli_trial_form_calibrates_shipped_model(shared, tmp_path, capsys):
    """``gaitopt ik TRIAL``: shipped humanoid, marker set detected, calibrated on the trial itself."""
    from gaitopt.cli import main
    from gaitopt.io.opensim import read_storage
    from gaitopt.kinematics import load_calibrated

    rc = main(["ik", str(shared(f"{S01}/subject01_walk1.trc")), "--out", str(tmp_path), "--time-range", "0.5", "1.5"])
    assert rc == 0
    sto = read_storage(tmp_path / "subject01_walk1_ik_marker_errors.sto")
    assert np.mean(sto.column("marker_error_RMS")) < 0.015
    mot = read_storage(tmp_path / "subject01_walk1_ik.mot")
    assert "knee_angle_r" in mot.labels and mot.in_degrees
    model = load_calibrated(tmp_path / "subject01_walk1_calibrated.json")
    assert "R.ASIS" in model.marker_names
    assert "Calibration" in capsys.readouterr().out


@pytest.mark.parametrize("heading", [2.6, -1.9])
def test_initialisation_any_heading(heading):
    """The first frame is found automatically whatever the walking direction in the lab."""
    from gaitopt.model import load_model

    model = load_model("humanoid", markerset="isb")
    t, q = smooth_motion(model, T=30, seed=3)
    q[:, model.coordinate_index("pelvis_rotation")] += heading
    kin = solve_ik(model, make_trial(model, t, model.marker_positions(q)))
    assert np.nanmax(kin.marker_max) < 1e-6
    d = kin.coordinate("pelvis_rotation") - q[:, model.coordinate_index("pelvis_rotation")]
    np.testing.assert_allclose(np.mod(d + np.pi, 2 * np.pi) - np.pi, 0, atol=1e-6)


def _with_all_missing_ends(model, T=120, n0=30, n1=25, seed=5):
    t, q = smooth_motion(model, T=T, seed=seed)
    p = model.marker_positions(q).copy()
    p[:n0] = np.nan
    p[T - n1:] = np.nan
    return t, q, p


def test_trajectory_trims_frames_without_markers_and_converges(mini):
    """All markers missing for the first 30 and last 25 frames: those frames are not reported as
    solved (the acceleration penalty alone would extrapolate them to the joint limits), the
    solve converges, the kept range is reported, and the kept frames are exact."""
    import warnings

    from gaitopt.kinematics import run_info

    t, q, p = _with_all_missing_ends(mini)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        traj = solve_trajectory(mini, make_trial(mini, t, p))
    assert traj.n_frames == 120 - 30 - 25
    np.testing.assert_allclose(traj.times, t[30:95])
    assert any("determine the pose only from" in str(r.message) for r in rec)
    assert not any("stopped after" in str(r.message) for r in rec)
    assert traj.info["gn_converged"] and bool(np.all(traj.info["pose_supported"]))
    info = run_info(traj)
    sr = info["support_range"]
    assert sr["trimmed"] and sr["frames_dropped_start"] == 30 and sr["frames_dropped_end"] == 25
    assert sr["time_range_s"] == pytest.approx([t[30], t[94]])
    assert info["n_frames"] == 65 and info["converged"]
    # The trimmed solve is the solve of the supported frames alone, and it stays on the motion.
    crop = solve_trajectory(mini, make_trial(mini, t[30:95], p[30:95]))
    np.testing.assert_allclose(traj.q, crop.q, atol=1e-6)
    rot = np.array([u == "rad" for u in mini.coordinate_units]) & ~mini.locked
    assert np.degrees(np.abs(traj.q[:, rot] - q[30:95][:, rot]).max()) < 5.0
    assert np.all((traj.q > mini.lower + 0.05) & (traj.q < mini.upper - 0.05))
    assert np.nanmax(traj.marker_max) < 0.02
    # The information-matrix penalty: exact 6 Hz response in coupled directions, less bias.
    tm = solve_trajectory(mini, make_trial(mini, t, p), coupling="matrix")
    assert tm.n_frames == 65 and tm.info["gn_converged"]
    em = np.degrees(np.abs(tm.q[:, rot] - q[30:95][:, rot]))
    assert em[5:-5].max() < 0.5 and np.nanmean(tm.marker_rms) < np.nanmean(traj.marker_rms)
    # Without trimming the ends are unsupported: flagged, never silently reported as solved.
    full = solve_trajectory(mini, make_trial(mini, t, p), trim_unsupported=False)
    assert full.n_frames == 120
    sup = full.info["pose_supported"]
    assert not sup[:30].any() and not sup[95:].any() and sup[30:95].all()


def test_per_frame_trim_and_interior_gap_flag(mini):
    """Per-frame IK trims the same ends on request; an interior stretch without markers stays in
    the range, bridged, and is flagged frame by frame."""
    t, q, p = _with_all_missing_ends(mini)
    p[60:66] = np.nan
    kin = solve_ik(mini, make_trial(mini, t, p), trim_unsupported=True)
    assert kin.n_frames == 65 and kin.times[0] == pytest.approx(t[30])
    sup = kin.info["pose_supported"]
    assert not sup[30:36].any() and sup[:30].all() and sup[36:].all()
    traj = solve_trajectory(mini, make_trial(mini, t, p))
    assert traj.n_frames == 65 and (~traj.info["pose_supported"]).sum() == 6
    rot = np.array([u == "rad" for u in mini.coordinate_units]) & ~mini.locked
    # The bridged frames stay near the truth (the smoother interpolates a 60 ms gap).
    assert np.degrees(np.abs(traj.q[30:36][:, rot] - q[60:66][:, rot]).max()) < 3.0


def test_no_supported_frame_is_a_clear_error(mini):
    from gaitopt.errors import MissingDataError

    t, q = smooth_motion(mini, T=20)
    p = mini.marker_positions(q).copy()
    # Four markers on one leg: enough to run IK, never enough to determine the whole pose.
    keep = [mini.marker_names.index(n) for n in ("RTHI", "RKNE", "RTIB", "RANK")]
    p[:, [i for i in range(p.shape[1]) if i not in keep]] = np.nan
    with pytest.raises(MissingDataError, match="determine the pose"):
        solve_trajectory(mini, make_trial(mini, t, p))


def test_locked_coordinates_reported():
    """Locked coordinates stay at their default, are excluded from the support test and are
    listed in Kinematics.info and run_info (summary.json ``ik``)."""
    from gaitopt.kinematics import run_info

    lk = ("ankle_angle_r", "lumbar_extension")
    model = mini_humanoid(locked=lk)
    t, q = smooth_motion(model, T=20)
    kin = solve_trajectory(model, make_trial(model, t, model.marker_positions(q)))
    assert tuple(kin.info["locked_coordinates"]) == lk
    assert run_info(kin)["locked_coordinates"] == list(lk)
    assert kin.n_frames == 20 and kin.info["pose_supported"].all()
    for n in lk:
        assert np.all(kin.coordinate(n) == 0.0)


def _tree_and_markers(model):
    kt = KinematicTree(model)
    slots = np.array([kt.body_slot(m.body) for m in model.markers])
    p_BM = np.array([m.p_BM for m in model.markers])
    return kt, slots, p_BM


@pytest.mark.parametrize("kind", ["mini", "osim"])
def test_whole_tree_poses_match_joint_recursion_with_segment_scales(mini, shared, kind):
    """The vectorised pose evaluation (pointer jumping) equals the joint-by-joint recursion, also with
    per-body scales (which Drake cannot check), and a wrong pose of any body would show."""
    if kind == "mini":
        model = mini
    else:
        from gaitopt.model.osim import load_osim

        model = load_osim(shared(f"{S01}/subject01_simbody.osim"))
    kt = KinematicTree(model)
    rng = np.random.default_rng(5)
    q = np.clip(model.default_q + rng.uniform(-0.8, 0.8, (7, model.nq)), model.lower, model.upper)
    q_d, _ = kt.drake_positions_and_map(q)
    scale = rng.uniform(0.7, 1.3, (len(kt.body_names), 3))
    for bs in (None, scale):
        fast = kt.body_poses(q_d, bs)
        ref = kt.body_poses_reference(q_d, bs)
        for a, b in zip(fast, ref):
            assert a.shape == b.shape
            np.testing.assert_allclose(a, b, atol=1e-12, rtol=0)
    # scales matter (the comparison is not vacuous)
    assert np.abs(kt.body_poses(q_d, scale)[1] - kt.body_poses(q_d)[1]).max() > 1e-3


def test_numpy_tree_matches_drake_for_one_frame_and_batch_paths_agree(mini):
    """Batches of any size give the same positions and Jacobians (Drake's per-frame path for small
    batches, the numpy tree for larger ones)."""
    kt, slots, p_BM = _tree_and_markers(mini)
    q = random_poses(mini, 6, np.random.default_rng(9), spread=1.0)
    kt.drake_max_batch = 0
    one = [kt.points(q[t : t + 1], slots, p_BM) for t in range(len(q))]
    p_all, J_all = kt.points(q, slots, p_BM)
    kt.drake_max_batch = 100
    p_dr, J_dr = kt.points(q, slots, p_BM)
    for t, (p1, J1) in enumerate(one):
        np.testing.assert_allclose(p1[0], p_all[t], atol=1e-13, rtol=0)
        np.testing.assert_allclose(J1[0], J_all[t], atol=1e-13, rtol=0)
    np.testing.assert_allclose(p_all, p_dr, atol=1e-12, rtol=0)
    np.testing.assert_allclose(J_all, J_dr, atol=1e-12, rtol=0)


def test_small_batches_asked_again_get_equal_arrays_of_their_own(mini):
    """Drake's per-frame path keeps its last answers: asked again for the same coordinates it gives equal
    positions and Jacobians in new arrays (a caller weights its Jacobian in place), other coordinates computed."""
    kt, slots, p_BM = _tree_and_markers(mini)
    q = random_poses(mini, 2, np.random.default_rng(3), spread=0.5)
    p1, J1 = kt.points(q[:1], slots, p_BM)
    ref_p, ref_J = p1.copy(), J1.copy()
    J1 *= 0.0
    p1[:] = np.nan
    p2, J2 = kt.points(q[:1].copy(), slots, p_BM)
    assert np.array_equal(p2, ref_p) and np.array_equal(J2, ref_J)
    assert np.array_equal(kt.points(q[:1], slots, p_BM, jacobian=False), ref_p)
    p3, J3 = kt.points(q[1:], slots, p_BM)
    d_p, d_J = mini.marker_positions_and_jacobian(q[1])
    np.testing.assert_allclose(p3[0], d_p, atol=1e-13, rtol=0)
    np.testing.assert_allclose(J3[0], d_J, atol=1e-13, rtol=0)
    assert np.abs(p3 - ref_p).max() > 1e-3


def test_extrapolated_lm_reaches_the_reference_minimum(mini):
    """The LM with step extrapolation ends where the plain LM ends (exact markers: at the true pose;
    noisy markers: the same least-squares minimum), from warm starts 0.25 s away."""
    from gaitopt.kinematics import ik as IKm

    t, q = smooth_motion(mini, T=60)
    p = mini.marker_positions(q)
    prob = IKm.IKProblem(mini, mini.marker_names)
    rng = np.random.default_rng(2)
    for noise in (0.0, 0.01):
        tg, w = prob.targets(p + rng.normal(0, noise, p.shape))
        start = q[np.maximum(np.arange(len(q)) - 25, 0)]
        kw = dict(x_tol=1e-9, f_tol=1e-15, max_iterations=200)
        qa, ca, ia, cva = IKm._lm(prob, start, tg, w, extrapolate=True, **kw)
        qb, cb, ib, cvb = IKm._lm(prob, start, tg, w, extrapolate=False, **kw)
        assert cva.all() and cvb.all()
        np.testing.assert_allclose(qa, qb, atol=1e-6)
        np.testing.assert_allclose(ca, cb, rtol=1e-9, atol=1e-18)
        if noise == 0.0:
            np.testing.assert_allclose(qa[:, ~mini.locked], q[:, ~mini.locked], atol=1e-7)
        assert ia.sum() <= ib.sum()


def test_continued_lm_keeps_its_damping(mini):
    """A solve continued with the damping it ended with (mu0) equals one uninterrupted solve."""
    from gaitopt.kinematics import ik as IKm

    t, q = smooth_motion(mini, T=20)
    prob = IKm.IKProblem(mini, mini.marker_names)
    tg, w = prob.targets(mini.marker_positions(q))
    start = q[np.maximum(np.arange(len(q)) - 10, 0)]
    q1, _, _, _, mu1 = IKm._lm(prob, start, tg, w, x_tol=1e-3, f_tol=1e-6, max_iterations=100, return_mu=True)
    assert np.all(mu1 < 1e-3)  # damping went down on the way
    q2, c2, _, cv2 = IKm._lm(prob, q1, tg, w, x_tol=1e-5, f_tol=1e-8, max_iterations=100, mu0=mu1)
    assert cv2.all()
    np.testing.assert_allclose(q2[:, ~mini.locked], q[:, ~mini.locked], atol=1e-6)


def test_trajectory_ik_leaves_out_end_frames_off_the_time_grid(shared, tmp_path):
    """An export that ends on a shorter step (std_walking2_markers.trc: ... 4.92, 4.96, 4.992 s) runs, without its last
    frame and with a warning; an irregular step inside the record is still refused, saying where and what to do."""
    from types import SimpleNamespace

    from gaitopt.errors import InputFileError
    from gaitopt.kinematics.trajectory import _uniform_part, _uniform_step

    tr = SimpleNamespace(provenance=SimpleNamespace(source="x.trc"))
    t = np.r_[np.arange(10) * 0.04, 0.392]
    with pytest.warns(UserWarning, match=r"x\.trc: frame\(s\) at 0\.392 s are off the 0\.04 s time grid"):
        assert _uniform_part(tr, t) == slice(0, 10)
    t2 = np.r_[-0.01, np.arange(10) * 0.04]
    with pytest.warns(UserWarning, match=r"frame\(s\) at -0\.01 s"):
        assert _uniform_part(tr, t2) == slice(1, 11)
    inside = np.r_[np.arange(5) * 0.04, 0.17 + np.arange(5) * 0.04]
    assert _uniform_part(tr, inside) == slice(0, 10)
    with pytest.raises(InputFileError, match=r"the first from 0\.16 to 0\.17 s\); keep a uniformly sampled part with --time-range"):
        _uniform_step(tr, inside)
    rounded = np.round(np.arange(20) / 60, 3)  # 60 Hz printed to the millisecond: all on the grid
    assert _uniform_part(tr, rounded) == slice(0, 20)
    out = tmp_path / "w2"
    from gaitopt.cli import main

    assert main(["run", str(shared("c3d/walking/std_walking2_markers.trc")), "--outputs", "ik-id", "--quiet", "--out", str(out)]) == 0
