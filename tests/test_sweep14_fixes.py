"""Fixes from the session-14 sweeps (invariance, degraded data, vendor files against synthetic truth): each test failed
before its fix."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

S01 = "opensim/gait2392_subject01/"


def test_a_cut_trial_gets_no_plate_samples_from_outside_its_range(shared):
    # gaitopt run --time-range 0.5 2.0 --forces FILE: the plates kept the file's whole span, and the gait analysis took
    # plate events at 0.465 and 2.017 s from outside the processed range (a step length and width the cut file lacks)
    from gaitopt.io import read_trial, trial_with_storage_plates

    trial = read_trial(shared(S01 + "subject01_walk1.trc")).window(0.5, 2.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cut = trial_with_storage_plates(trial, shared(S01 + "subject01_walk1_grf.mot"))
    t0, t1 = trial.times[0], trial.times[-1]
    assert len(cut.forceplates) == 2
    for fp in cut.forceplates:
        assert fp.times[0] >= t0 - 1e-9 and fp.times[-1] < t1 + 1.0 / trial.rate_hz and len(fp.times) > 100
        assert all(t0 - 1e-9 <= a and b < t1 + 1.0 / trial.rate_hz for a, b in fp.contact_intervals())
        assert len(fp.f_W_resampled) == len(trial.times)


def test_the_walking_direction_on_the_spot_is_where_the_pelvis_faces():
    # a treadmill trial recorded facing world -x (a TRC turned 180°) read as walking +x, backwards: its Zeni strikes
    # and offs swapped, its per-cycle AP force inverted
    from gaitopt.gait.events import walking_direction
    from gaitopt.model import load_model

    model = load_model("humanoid")
    q = np.repeat(model.default_q[None], 30, axis=0)
    yaw = model.coordinate_index("pelvis_rotation")
    for angle in (0.0, np.pi, 0.6):
        q[:, yaw] = angle
        u = walking_direction(model, q)
        x = model.body_pose(q[0], model.floating_base_body())[:2, 0]
        np.testing.assert_allclose(u, x / np.linalg.norm(x), atol=1e-9)
    q[:, yaw] = np.pi
    np.testing.assert_allclose(walking_direction(model, q), [-1.0, 0.0], atol=1e-9)


def test_grf_scores_are_along_and_across_the_walk_in_any_lab():
    # summary.json's grf 'x (anteroposterior)' and 'y (mediolateral)' were the world's axes: a walkway at 37° to them
    # mixed both (PiG_Motion3_FF right foot AP 3.4 -> 2.8 %BW, ML 1.8 -> 2.7 with the lab turned)
    from gaitopt.grf import ContactLoads
    from gaitopt.pipeline import grf_scores

    rng = np.random.default_rng(0)
    T = 200
    f = np.zeros((T, 2, 3))
    f[:, :, 2] = 400 + 300 * rng.random((T, 2))
    f[:, :, 0] = 80 * rng.standard_normal((T, 2))
    f[:, :, 1] = 20 * rng.standard_normal((T, 2))
    err = np.zeros_like(f)
    err[:, :, 0] = 30 * rng.standard_normal((T, 2))  # errors in AP only
    p = np.zeros((T, 2, 3))

    def loads(F):
        return ContactLoads(times=np.arange(T) / 100.0, sides=("r", "l"), bodies=("calcn_r", "calcn_l"), f_W=F, p_WCp=p,
                            free_moment=np.zeros((T, 2)), in_contact=np.ones((T, 2), bool), source="x")

    ref = grf_scores(loads(f + err), loads(f), body_weight_n=700.0)
    a = np.radians(37.0)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    turned = grf_scores(loads((f + err) @ R.T), loads(f @ R.T), body_weight_n=700.0, ap_direction_W=R[:2, 0])
    mixed = grf_scores(loads((f + err) @ R.T), loads(f @ R.T), body_weight_n=700.0)
    for side in ("r", "l"):
        for axis in "xyz":
            assert turned[side][axis]["rmse_n"] == pytest.approx(ref[side][axis]["rmse_n"], rel=1e-9)
        assert ref[side]["y"]["rmse_n"] < 1e-9 and mixed[side]["y"]["rmse_n"] > 10.0


def test_the_friction_pyramid_turns_with_the_walk():
    # the split's 4 facets sat at world x/y: on a walkway at 37° to the lab's axes the estimate, and the hip moments
    # with it, differed from the same trial in a lab along the walk by up to 4 N and 3.5 N·m
    from gaitopt.grf.split import _pyramid

    h = np.radians(37.0)
    R = np.array([[np.cos(h), -np.sin(h)], [np.sin(h), np.cos(h)]])
    base, turned = _pyramid(4, 0.5), _pyramid(4, 0.5, h)
    np.testing.assert_allclose(turned[:, :2], base[:, :2] @ R.T, atol=1e-12)
    np.testing.assert_allclose(turned[:, 2], base[:, 2])


def test_a_label_on_two_markers_is_used_for_neither_and_split_labels_are_merged():
    # PiG with its heel marker renamed LTOE: the first copy (the heel) was used as the toe, left vertical GRF error
    # 6.5 -> 44 %BW, with no word but "duplicate marker labels renamed"
    from gaitopt.io._markers import merge_duplicate_labels

    T = 50
    t = np.linspace(0, 1, T)
    toe = np.column_stack([t, np.full(T, 0.1), np.full(T, 0.02)])
    heel = toe - [0.2, 0.0, -0.03]
    p = np.stack([toe, heel, toe + 0.5], axis=1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        names, q = merge_duplicate_labels(["LTOE", "LTOE", "LKNE"], p, "x.c3d")
    assert names == ["LTOE_dup1", "LTOE_dup2", "LKNE"] and q.shape == (T, 3, 3)
    assert any("LTOE (2 copies, 202 mm apart in 50 frames)" in str(w.message) and "none of them is used" in str(w.message)
               for w in caught)
    # a labelling split (the copies never in one frame) is one marker
    a, b = toe.copy(), toe.copy()
    a[25:] = np.nan
    b[:25] = np.nan
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        names, q = merge_duplicate_labels(["LTOE", "LKNE", "LTOE"], np.stack([a, toe + 0.5, b], axis=1), "x.c3d")
    assert names == ["LTOE", "LKNE"]
    np.testing.assert_allclose(q[:, 0], toe)
    assert any("merged into one trajectory" in str(w.message) for w in caught)


@pytest.mark.parametrize("heading_deg", [180.0, 37.0, -90.0])
def test_cycles_pelvis_angles_are_relative_to_the_walking_direction(heading_deg):
    # the cycles' pelvis tilt, list and rotation were the floating base's coordinates, which turn about the lab's axes
    # first: a treadmill TRC facing world -x showed tilt and obliquity inverted and a rotation 180° off
    from gaitopt.gait.cycles import _pelvis_angles_along_walk
    from gaitopt.model import load_model

    model = load_model("humanoid")
    T = 40
    q = np.repeat(model.default_q[None], T, axis=0)
    ph = np.linspace(0, 2 * np.pi, T)
    truth = {"pelvis_tilt": np.radians(8 + 3 * np.sin(ph)), "pelvis_list": np.radians(4 * np.sin(ph + 1)),
             "pelvis_rotation": np.radians(5 * np.cos(ph))}
    for n, v in truth.items():
        q[:, model.coordinate_index(n)] = v
    h = np.radians(heading_deg)
    c, s = np.cos(h), np.sin(h)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    # the same motion in a lab turned by h: its coordinates are the angles of R_z(h) R relative to a walk along -h
    turned = _pelvis_angles_along_walk(model, q, np.array([np.cos(-h), np.sin(-h)]))
    qt = q.copy()
    for n, v in turned.items():
        qt[:, model.coordinate_index(n)] = v
    base = model.floating_base_body()
    for t in (0, 17, T - 1):  # (checked against the model's own poses, not the function)
        np.testing.assert_allclose(model.body_pose(qt[t], base)[:3, :3], Rz @ model.body_pose(q[t], base)[:3, :3], atol=1e-9)
    if heading_deg == 180.0:  # the raw coordinates of the turned trial: tilt and obliquity inverted
        assert np.allclose(qt[:, model.coordinate_index("pelvis_tilt")], -truth["pelvis_tilt"], atol=1e-6)
    back = _pelvis_angles_along_walk(model, qt, np.array([c, s]))
    for n, v in truth.items():
        np.testing.assert_allclose(back[n], v, atol=1e-9)
    along_x = _pelvis_angles_along_walk(model, q, np.array([1.0, 0.0]))
    for n, v in truth.items():
        np.testing.assert_allclose(along_x[n], v, atol=1e-12)


def test_an_unsure_plate_assignment_is_one_warning_that_says_which_foot_is_nearer():
    # plate noise gave one warning per stretch (25 lines on PiG_Motion3_FF with 50 N of noise), each saying the other
    # foot was "nearly as close" also where its median distance was the smaller
    from gaitopt.grf.measured import _unsure_text

    runs = [(1.0, 1.1, "r", 0.10, 0.15), (2.0, 2.1, "l", 0.30, 0.20)] + [(3.0 + k, 3.1 + k, "r", 0.1, 0.12) for k in range(4)]
    text = _unsure_text(2, runs)
    assert text.startswith("force plate 2:") and text.count(" s to foot ") == 3 and "and 3 more such stretches" in text
    assert "1.000-1.100 s to foot 'r', the other foot nearly as close" in text
    assert "2.000-2.100 s to foot 'l', the other foot nearer on median (median distance from the centre of pressure 0.300 m against 0.200 m)" in text
