"""Markers placed on segments from the data (gaitopt.kinematics.segments): rigid clusters, SCoRE joints, chain topology."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from gaitopt.io.trial import Provenance, Subject, Trial
from gaitopt.kinematics.segments import assign_segments, cluster_poses, joint_centre

# Technical clusters (no anatomical landmark): 4 markers on plates standing 2-4 cm off the skin.
_PLATES = {"THIGH": ("femur", (0.02, -0.22, 0.10)), "SHANK": ("tibia", (0.02, -0.20, 0.08)), "FOOT": ("calcn", (0.10, 0.06, 0.03))}
_LOCAL = np.array([[0.03, 0.03, 0.0], [-0.03, 0.03, 0.0], [0.03, -0.03, 0.01], [-0.03, -0.03, 0.01]])


def _cluster_specs():
    from gaitopt.model.model import MarkerSpec

    specs = []
    for side, sgn in (("R", 1.0), ("L", -1.0)):
        for seg, (body, c) in _PLATES.items():
            for k, d in enumerate(_LOCAL[: 3 if seg == "FOOT" else 4]):
                p = np.array(c) + (d[[0, 1, 2]] if seg != "FOOT" else d[[0, 2, 1]])
                p[2] *= sgn
                specs.append(MarkerSpec(f"{side}_{seg}_{k + 1}", f"{body}_{side.lower()}", p))
    for k, d in enumerate(_LOCAL):  # sacral plate
        specs.append(MarkerSpec(f"PELVIS_{k + 1}", "pelvis", np.array([-0.19, 0.06, 0.0]) + d[[2, 1, 0]]))
    return specs


@pytest.fixture(scope="module")
def clusters_trial():
    from gaitopt.model import humanoid

    from tests.test_calibrate import gait_like

    base = humanoid.load_shipped("humanoid", height_m=1.75, mass_kg=75.0, markerset="plugin_gait")
    subject = base.with_markers(_cluster_specs())
    t, q = gait_like(subject, T=80)
    p = subject.marker_positions(q) + np.random.default_rng(3).normal(0, 0.001, (len(t), len(subject.markers), 3))
    tr = Trial(times=t, marker_names=subject.marker_names, p_WM=p, rate_hz=100.0, subject=Subject(mass_kg=75.0, height_m=1.75),
               provenance=Provenance("clusters.c3d", {}, "+z", np.eye(3)))
    return subject, q, tr


def test_score_recovers_a_known_joint_centre():
    rng = np.random.default_rng(0)
    T = 50
    c_true = np.array([0.1, -0.2, 0.05])
    RA = np.tile(np.eye(3), (T, 1, 1))
    oA = np.zeros((T, 3))
    ang = rng.uniform(-0.6, 0.6, (T, 3))
    from scipy.spatial.transform import Rotation

    RB = Rotation.from_rotvec(ang).as_matrix()
    cB = np.array([0.0, 0.3, 0.0])
    oB = c_true - np.einsum("fij,j->fi", RB, cB)
    a, b, rms = joint_centre(RA, oA, RB, oB)
    np.testing.assert_allclose(a, c_true, atol=1e-9)
    np.testing.assert_allclose(b, cB, atol=1e-9)
    assert rms < 1e-9


def test_cluster_pose_with_missing_markers():
    rng = np.random.default_rng(1)
    from scipy.spatial.transform import Rotation

    shape = np.array([[0.05, 0, 0], [0, 0.04, 0], [0, 0, 0.03], [0.02, 0.02, 0.02]])
    R = Rotation.from_rotvec(rng.normal(0, 0.5, (20, 3))).as_matrix()
    o = rng.normal(0, 1, (20, 3))
    P = np.einsum("fij,kj->fki", R, shape) + o[:, None]
    P[3, 1] = np.nan
    Rc, oc, sh = cluster_poses(P)
    rec = np.einsum("fij,kj->fki", Rc, sh) + oc[:, None]
    np.testing.assert_allclose(rec[np.isfinite(P)], P[np.isfinite(P)], atol=1e-9)
    np.testing.assert_allclose(rec[3, 1], np.einsum("ij,j->i", R[3], shape[1]) + o[3], atol=1e-9)


def test_clusters_are_assigned_to_their_segments(clusters_trial):
    subject, q, tr = clusters_trial
    a = assign_segments(tr)
    body = {m.name: m.body for m in subject.markers}
    expect = {"pelvis": "pelvis", "thigh_r": "femur_r", "shank_r": "tibia_r", "foot_r": "calcn_r", "thigh_l": "femur_l",
              "shank_l": "tibia_l", "foot_l": "calcn_l"}
    assert set(a.segments) == set(expect)
    for seg, names in a.segments.items():
        assert {body[n] for n in names} == {expect[seg]}, seg
    assert a.missing == ("torso",)
    # the SCoRE hip centre lies on the model's hip joint
    p_hip = np.array([subject.body_pose(qf, "femur_r")[:3, 3] for qf in q])
    assert np.sqrt(np.mean(np.sum((a.joints["hip_r"] - p_hip) ** 2, axis=1))) < 0.01


def test_relabelled_cluster_names_do_not_matter(clusters_trial):
    """The assignment uses the data, not the names: stems that say nothing (C1_1, C2_3...) give the same segments."""
    subject, q, tr = clusters_trial
    stems = {}
    names = []
    for n in tr.marker_names:
        stem, k = n.rsplit("_", 1)
        stems.setdefault(stem, f"C{len(stems) + 1}")
        names.append(f"{stems[stem]}_{k}")
    tr2 = Trial(times=tr.times, marker_names=tuple(names), p_WM=tr.p_WM, rate_hz=tr.rate_hz, subject=tr.subject, provenance=tr.provenance)
    a = assign_segments(tr2)
    inv = {v: k for k, v in stems.items()}
    assert inv[a.segments["thigh_l"][0].split("_")[0]] == "L_THIGH" and inv[a.segments["pelvis"][0].split("_")[0]] == "PELVIS"


def test_cluster_only_trial_calibrates_and_tracks(clusters_trial):
    from gaitopt.kinematics import calibrate, solve_ik, summarize

    subject, q, tr = clusters_trial
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        cal = calibrate("humanoid", tr)
    line = [str(x.message) for x in w if "placed from the data" in str(x.message)]
    assert len(line) == 1 and "\n" not in line[0] and "no markers on torso" in line[0]
    assert cal.info["protocol"] == "clusters placed from the data"
    kin = solve_ik(cal.model, tr)
    assert summarize(kin)["mean_rms_m"] < 0.005
    # the joint angles follow the truth (the coordinates the clusters see)
    for c in ("hip_flexion_r", "knee_angle_r", "knee_angle_l"):
        i = subject.coordinate_index(c)
        err = np.rad2deg(np.sqrt(np.mean((kin.q[:, i] - q[:, i]) ** 2)))
        assert err < 5.0, (c, err)


def test_unplaceable_markers_are_one_line_error():
    from gaitopt.errors import MissingDataError
    from gaitopt.kinematics import calibrate

    rng = np.random.default_rng(0)
    T = 30
    p = rng.normal(0, 0.3, (T, 6, 3)) + [0, 0, 1.0]
    tr = Trial(times=np.arange(T) / 100.0, marker_names=tuple(f"M{i}" for i in range(6)), p_WM=p, rate_hz=100.0,
               provenance=Provenance("noise.trc", {}, "+z", np.eye(3)))
    with pytest.raises(MissingDataError) as e:
        calibrate("humanoid", tr)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("noise.trc: ") and "placed from the data" in msg and "--model" in msg


def test_pc_real_cluster_file_runs_with_the_shipped_model(shared):
    """pc_real.c3d (3-marker clusters on pelvis, trunk, thighs, shanks, feet, arms; no landmarks)."""
    from gaitopt.io import read_trial
    from gaitopt.kinematics import calibrate_for_trial, solve_ik, summarize

    tr = read_trial(shared("c3d/walking/pc_real.c3d"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = calibrate_for_trial("humanoid", tr)
    segs = cal.info["segments_from_data"]
    assert segs["thigh_r"] == ["RTH1", "RTH2", "RTH3"] and segs["pelvis"] == ["RPV1", "RPV2", "RPV3"]
    assert segs["torso"] == ["RTA1", "RTA2", "RTA3"] and "RAR1" not in cal.model.marker_names
    kin = solve_ik(cal.model, tr)
    assert summarize(kin)["mean_rms_m"] <= 0.015


def test_landmarks_only_in_the_static_trial(clusters_trial):
    """CAST-style session: the static trial has the anatomical landmarks and the clusters, the
    dynamic trial only the clusters: the stature comes from the static, the clusters from the motion."""
    from gaitopt.kinematics import calibrate_for_trial, solve_ik, summarize
    from gaitopt.model import humanoid

    subject, q, tr = clusters_trial
    pig = humanoid.load_shipped("humanoid", height_m=1.75, mass_kg=75.0, markerset="plugin_gait")
    both = subject.with_markers(list(pig.markers), replace=False)
    q0 = np.tile(both.default_q, (5, 1))
    sta = Trial(times=np.arange(5) / 100.0, marker_names=both.marker_names, p_WM=both.marker_positions(q0), rate_hz=100.0,
                subject=Subject(mass_kg=75.0), provenance=Provenance("static.c3d", {}, "+z", np.eye(3)))
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        cal = calibrate_for_trial("humanoid", tr, static=sta)
    assert any("placed from its own motion" in str(x.message) for x in w)
    assert abs(cal.height_m - 1.75) < 0.05
    assert summarize(solve_ik(cal.model, tr))["mean_rms_m"] < 0.005
