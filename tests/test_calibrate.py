"""Calibration of the shipped humanoid: synthetic ground truth, save/load, marker-set detection, real PiG data."""

from __future__ import annotations

import numpy as np
import pytest

from gaitopt.io.trial import Provenance, Subject, Trial
from gaitopt.kinematics import calibrate, detect_marker_set, load_calibrated, moved_markers, solve_ik, summarize
from gaitopt.kinematics.calibrate import _calibrated_sdf, _model_from_sdf

TRUE_REL = {"pelvis": 1.04, "femur_r": 1.06, "tibia_r": 0.95, "femur_l": 1.05, "tibia_l": 0.96, "torso": 1.0,
            "talus_r": 1.02, "calcn_r": 1.02, "toes_r": 1.02, "talus_l": 1.02, "calcn_l": 1.02, "toes_l": 1.02}


def gait_like(model, T=60, rate=100.0):
    t = np.arange(T) / rate
    q = np.tile(model.default_q, (T, 1))
    ph = 2 * np.pi * t / (T / rate)
    set_ = lambda n, v: q.__setitem__((slice(None), model.coordinate_index(n)), v)  # noqa: E731
    set_("pelvis_tx", 1.2 * t)
    set_("pelvis_rotation", np.deg2rad(5) * np.sin(ph))
    set_("pelvis_list", np.deg2rad(4) * np.sin(2 * ph))
    for side, sh in (("r", 0.0), ("l", np.pi)):
        set_(f"hip_flexion_{side}", np.deg2rad(10 + 25 * np.sin(ph + sh)))
        set_(f"hip_adduction_{side}", np.deg2rad(5 * np.sin(ph + sh + 1)))
        set_(f"hip_rotation_{side}", np.deg2rad(8 * np.sin(ph + sh + 2)))
        set_(f"knee_angle_{side}", -np.deg2rad(30 + 30 * np.sin(ph + sh - 1)))
        set_(f"ankle_angle_{side}", np.deg2rad(12 * np.sin(ph + sh + 0.5)))
    set_("lumbar_extension", np.deg2rad(-5 + 3 * np.sin(2 * ph)))
    return t, q


@pytest.fixture(scope="module")
def truth():
    """A 'subject': the shipped humanoid with segments rescaled and Plug-in Gait markers offset."""
    from gaitopt.model import humanoid

    h, m = 1.80, 80.0
    base = humanoid.load_shipped("humanoid", height_m=h, mass_kg=m, markerset="plugin_gait")
    rng = np.random.default_rng(5)
    pos = {mk.name: (mk.body, np.asarray(mk.p_BM) * TRUE_REL.get(mk.body, 1.0) + rng.normal(0, 0.01, 3)) for mk in base.markers}
    sdf = _calibrated_sdf("humanoid", h, m, "male", TRUE_REL, pos, ("plugin_gait",))
    subject = _model_from_sdf(sdf, "humanoid", ("plugin_gait",), metadata={"height_m": h, "mass_kg": m})
    return subject, h, m


def trial_from(model, t, q, *, name="synthetic", height_m=None, mass_kg=None):
    p = model.marker_positions(q)
    return Trial(times=t, marker_names=model.marker_names, p_WM=p, rate_hz=100.0,
                 subject=Subject(mass_kg=mass_kg, height_m=height_m), provenance=Provenance(name, {}, "+z", np.eye(3)))


def test_dynamic_calibration_recovers_subject(truth):
    subject, h, m = truth
    t, q = gait_like(subject)
    trial = trial_from(subject, t, q, height_m=h, mass_kg=m)
    cal = calibrate("humanoid", trial)
    assert cal.marker_sets == ("plugin_gait",)
    # Segment scales recovered within 2 % despite the priors pulling toward 1.
    for g, bodies in (("thigh_r", "femur_r"), ("shank_r", "tibia_r"), ("thigh_l", "femur_l"), ("shank_l", "tibia_l")):
        assert cal.segment_scales[g] == pytest.approx(TRUE_REL[bodies], abs=0.02), g
    assert cal.marker_rms_m < 0.002
    # Plug-in Gait has no marker on the toes segment: the mtp joint is not measured and is locked;
    # the measured joints are not.
    locked = cal.model.metadata["locked_coordinates"]
    assert "mtp_angle_r" in locked and "mtp_angle_l" in locked
    assert not {"knee_angle_r", "hip_flexion_l", "ankle_angle_r", "lumbar_extension"} & set(locked)
    kin = solve_ik(cal.model, trial)
    assert summarize(kin)["mean_rms_m"] < 0.002
    # Against the uncalibrated stature-scaled model the fit is far better.
    from gaitopt.model import humanoid

    plain = humanoid.load_shipped("humanoid", height_m=h, mass_kg=m, markerset="plugin_gait")
    assert summarize(solve_ik(plain, trial))["mean_rms_m"] > 5 * summarize(kin)["mean_rms_m"]


def test_stature_estimated_when_unknown(truth):
    subject, h, m = truth
    t, q = gait_like(subject, T=30)
    cal = calibrate("humanoid", trial_from(subject, t, q))  # no height in the file
    assert cal.info["height_estimated"]
    assert cal.height_m == pytest.approx(h, rel=0.05)


def test_save_and_reload_reproduce_the_model(truth, tmp_path):
    subject, h, m = truth
    t, q = gait_like(subject, T=20)
    cal = calibrate("humanoid", trial_from(subject, t, q, height_m=h, mass_kg=m), max_frames=10)
    sdf, js = cal.save(tmp_path / "s01_calibrated")
    assert sdf.exists() and js.exists()
    again = load_calibrated(js)
    assert again.marker_names == cal.model.marker_names
    np.testing.assert_allclose(again.marker_positions(q[:5]), cal.model.marker_positions(q[:5]), atol=1e-12)
    assert again.total_mass == pytest.approx(m, rel=1e-9)
    d = cal.to_json()
    assert set(d["segment_scales"]) >= {"pelvis", "thigh_r", "shank_l", "foot_r"}
    assert all(len(v) == 3 for v in d["marker_offsets_m"].values())


def test_marker_set_detection_and_moved_markers(truth):
    subject, h, m = truth
    assert detect_marker_set(["LASI", "RASI", "LPSI", "RPSI", "LKNE", "LANK", "X1"])[0] == "plugin_gait"
    assert detect_marker_set(["R.ASIS", "L.ASIS", "V.Sacral", "R.Heel"])[0] == "gait2392"
    t, q = gait_like(subject, T=10)
    a = trial_from(subject, t, q)
    p = a.p_WM.copy()
    p[:, a.marker_names.index("LTIB"), 2] += 0.05  # wand re-taped 5 cm higher
    b = Trial(times=t, marker_names=a.marker_names, p_WM=p, rate_hz=100.0)
    mv = moved_markers(subject, a, b)
    assert "LTIB" in mv and "RTIB" not in mv and "LASI" not in mv


def _read_c3d(path):
    try:
        from gaitopt.io import read_trial
    except ImportError:
        read_trial = None
    if read_trial is not None:
        return read_trial(path)
    import ezc3d  # the C3D reader of gaitopt.io is not in this tree yet: read the markers directly

    c = ezc3d.c3d(str(path))
    prm = c["parameters"]
    labels = prm["POINT"]["LABELS"]["value"]
    pts = c["data"]["points"][:3].transpose(2, 1, 0) / 1000.0
    pts[c["data"]["meta_points"]["residuals"][0].T < 0] = np.nan
    keep = [i for i, n in enumerate(labels) if not n.startswith("*")]
    rate = float(prm["POINT"]["RATE"]["value"][0])
    proc = prm.get("PROCESSING", {})
    h = float(proc["Height"]["value"][0]) / 1000 if "Height" in proc else 0.0
    mk = float(proc["Bodymass"]["value"][0]) if "Bodymass" in proc else 0.0
    return Trial(times=np.arange(pts.shape[0]) / rate, marker_names=tuple(labels[i] for i in keep), p_WM=pts[:, keep], rate_hz=rate,
                 subject=Subject(mass_kg=mk or None, height_m=h or None), provenance=Provenance(str(path), {"points": "mm"}, "+z", np.eye(3)))


def test_pig_motion_with_static_calibration(shared):
    """PiG_Motion3_FF with the shipped model calibrated from the static trial (no hand-edited setup)."""
    import warnings

    from gaitopt.kinematics import calibrate_for_trial

    dyn = _read_c3d(shared("c3d/walking/PiG_Motion3_FF.c3d"))
    sta = _read_c3d(shared("c3d/walking/PiG_Calibration-FlatFoot-One.c3d"))
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        cal = calibrate_for_trial("humanoid", dyn, static=sta)
    kin = solve_ik(cal.model, dyn)
    s = summarize(kin)
    assert s["mean_rms_m"] <= 0.015
    assert np.percentile(kin.marker_max, 95) <= 0.04
    # the static fit done once for the subject (gaitopt batch) gives the same calibration, refined on the trial alike
    assert cal.info["moved_markers"]  # this trial takes the refinement path
    h, m = (getattr(sta.subject, a, None) or getattr(dyn.subject, a, None) for a in ("height_m", "mass_kg"))  # as calibrate_for_trial
    subject = calibrate("humanoid", sta, static=True, height_m=h, mass_kg=m, attach_unknown=False)
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        again = calibrate_for_trial("humanoid", dyn, static=sta, static_calibration=subject)
    assert again.sdf_text == cal.sdf_text and again.info["moved_markers"] == cal.info["moved_markers"]


def test_trial_of_another_protocol_than_its_static_is_calibrated_on_its_own_markers(shared):
    """walking2 (gait2392/Cleveland labels) beside a Plug-in Gait static (a batch folder holding both): 32 of its 44
    markers are unknown to the static's calibration. Refining that calibration on the trial locked every leg joint
    (pelvis residual force 591 N RMS); it is calibrated on its own markers, with the static's stature, as when run alone."""
    from gaitopt.kinematics import calibrate_for_trial

    dyn = _read_c3d(shared("c3d/walking/walking2.c3d"))
    sta = _read_c3d(shared("c3d/walking/PiG_Calibration-FlatFoot-One.c3d"))
    with pytest.warns(UserWarning, match=r"walking2\.c3d: only 12 of its 44 markers are among the static trial's calibrated markers"):
        cal = calibrate_for_trial("humanoid", dyn, static=sta)
    locked = set(cal.model.metadata.get("locked_coordinates", ()))
    assert not locked & {"hip_flexion_r", "knee_angle_r", "ankle_angle_r", "hip_flexion_l", "knee_angle_l", "ankle_angle_l"}


def test_unknown_cluster_markers_are_attached(truth, tmp_path):
    """Markers of no shipped set (a thigh and a shank cluster) are attached to their segments."""
    from gaitopt.model.model import MarkerSpec

    subject, h, m = truth
    cluster = [MarkerSpec("RTH1", "femur_r", np.array([0.05, -0.20, 0.09])), MarkerSpec("RTH2", "femur_r", np.array([-0.03, -0.22, 0.10])),
               MarkerSpec("RSK1", "tibia_r", np.array([0.04, -0.18, 0.06])), MarkerSpec("RSK2", "tibia_r", np.array([-0.02, -0.25, 0.07]))]
    subj2 = subject.with_markers(cluster, replace=False)
    t, q = gait_like(subj2, T=40)
    trial = trial_from(subj2, t, q, height_m=h, mass_kg=m)
    cal = calibrate("humanoid", trial)
    att = cal.info["attached_markers"]
    assert att["RTH1"]["body"] == "femur_r" and att["RSK2"]["body"] == "tibia_r"
    assert "auto" in cal.marker_sets and "RTH2" in cal.model.marker_names
    kin = solve_ik(cal.model, trial)
    assert summarize(kin)["mean_rms_m"] < 0.002
    _, js = cal.save(tmp_path / "with_clusters")
    assert "RSK1" in load_calibrated(js).marker_names


def test_cluster_only_marker_set_is_a_one_line_actionable_error():
    from gaitopt.errors import MissingDataError

    labels = [f"{s}{seg}{i}" for s in "RL" for seg in ("FT", "SK", "TH", "PV") for i in (1, 2, 3)]
    with pytest.raises(MissingDataError) as e:
        detect_marker_set(labels, source="clusters.c3d")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("clusters.c3d: ")
    assert "--model" in msg and ".osim" in msg and "LASI" in msg and "(24 labels)" in msg


def test_unobserved_trunk_is_held_upright():
    """A lower-body marker set leaves the trunk unobserved: its locked lumbar angles are chosen so
    that the trunk's long axis is vertical on average, not reclined with the pelvis frame."""
    from gaitopt.kinematics.trunk import upright_trunk_values as _upright_trunk
    from gaitopt.model import humanoid

    model = humanoid.load_shipped("humanoid", markerset="plugin_gait")
    q = np.tile(model.default_q, (5, 1))
    q[:, model.coordinate_index("pelvis_tilt")] = np.deg2rad([12, 13, 14, 15, 16])
    q[:, model.coordinate_index("pelvis_list")] = np.deg2rad(3.0)
    q[:, model.coordinate_index("pelvis_rotation")] = np.deg2rad(40.0)
    lock = ("lumbar_extension", "lumbar_bending", "lumbar_rotation")
    vals = _upright_trunk(model, q, lock, marker_bodies={"pelvis", "femur_r"})
    assert set(vals) == {"lumbar_extension", "lumbar_bending"}
    qq = q.copy()
    for c, v in vals.items():
        qq[:, model.coordinate_index(c)] = v
    up = np.array([model.body_pose(x, "torso")[:3, 1] for x in qq])  # trunk long axis in world
    mean_up = up.mean(axis=0) / np.linalg.norm(up.mean(axis=0))
    assert np.degrees(np.arccos(mean_up[2])) < 0.1  # vertical on average (the pelvis tilt spans ±2°)
    assert np.degrees(np.arccos(up[:, 2])).max() < 2.5
    assert abs(np.degrees(vals["lumbar_extension"])) > 10  # it did have to compensate the pelvis
    # A marker on the trunk: the fit placed it, nothing is changed; nothing locked: nothing to do.
    assert _upright_trunk(model, q, lock, marker_bodies={"torso"}) == {}
    assert _upright_trunk(model, q, (), marker_bodies=set()) == {}


_CALIBRATE_SCRIPT = """
import json, sys, warnings
warnings.simplefilter("ignore")
from gaitopt.io import read_trial
from gaitopt.kinematics import calibrate
cal = calibrate("humanoid", read_trial(sys.argv[1]))
print(json.dumps({"scales": cal.segment_scales, "iterations": list(cal.info["iterations"]),
                  "offsets": {k: [float(x) for x in v] for k, v in cal.marker_offsets.items()}}))
"""


def test_dynamic_calibration_converges_and_does_not_depend_on_blas_threads(shared):
    """Vicon_analysis.c3d has no heel markers: in some frames its subtalar angle is barely seen.  Without the
    dynamic pose prior the fit stopped at its iteration limit unconverged and its scales moved by 2e-5 between
    one and two OpenBLAS threads (outputs of gaitopt run by 7.6e-4); it must now converge and agree to 1e-8."""
    import json
    import os
    import subprocess
    import sys

    path = str(shared("c3d/walking/Vicon_analysis.c3d"))
    procs = [subprocess.Popen([sys.executable, "-c", _CALIBRATE_SCRIPT, path], stdout=subprocess.PIPE, text=True,
                              env={**os.environ, "OPENBLAS_NUM_THREADS": str(n), "OMP_NUM_THREADS": str(n)}) for n in (1, 2)]
    outs = [json.loads(p.communicate(timeout=600)[0].strip().splitlines()[-1]) for p in procs]
    assert all(p.returncode == 0 for p in procs)
    one, two = outs
    assert one["iterations"][1] < 40, one["iterations"]  # the full stage converged before its limit (40)
    for k, v in one["scales"].items():
        assert abs(v - two["scales"][k]) <= 1e-8 * abs(v), (k, v, two["scales"][k])
    for k, v in one["offsets"].items():
        assert np.max(np.abs(np.subtract(v, two["offsets"][k]))) <= 1e-9, k  # m


def _sole_motion(model, pos, side, theta, c, t):
    """``pos`` with the foot landmarks of ``side`` (markers on calcn/toes, the malleolus marker on the tibia) moved by
    the sole-plane motion ``p -> R(θ)(p - c) + c + t`` on calcaneus (x, z) coordinates at the zero pose."""
    q0 = model.default_q
    X_c = model.body_pose(q0, f"calcn_{side}")
    R = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    out = dict(pos)
    for name, (body, p) in pos.items():
        if body not in (f"calcn_{side}", f"tibia_{side}") or (body.startswith("tibia") and not name.endswith("ANK")):
            continue
        X_b = model.body_pose(q0, body)
        p_c = (np.linalg.inv(X_c) @ X_b @ np.r_[p, 1.0])[:3]  # in calcn coordinates
        p_c[[0, 2]] = R @ (p_c[[0, 2]] - c) + c + t
        out[name] = (body, (np.linalg.inv(X_b) @ X_c @ np.r_[p_c, 1.0])[:3])
    return out


def _contacts_in_calcn(model, side):
    q0 = model.default_q
    X_c = model.body_pose(q0, f"calcn_{side}")
    spec = model.contacts[side]
    return np.array([(np.linalg.inv(X_c) @ model.body_pose(q0, b) @ np.r_[p, 1.0])[:3] for b, p in zip(spec.point_bodies, spec.p_BC)])


def test_sole_points_follow_the_foot_landmarks():
    """Synthetic truth: foot markers moved by a known rigid motion of the sole plane carry the contact points with them."""
    from gaitopt.model import humanoid

    h, m = 1.80, 80.0
    base = humanoid.load_shipped("humanoid", height_m=h, mass_kg=m, markerset="plugin_gait")
    rel = {b: 1.0 for b in humanoid.BODY_NAMES}
    pos = {mk.name: (mk.body, np.asarray(mk.p_BM, float)) for mk in base.markers}
    theta, c, t = np.deg2rad(12.0), np.array([0.08, 0.0]), np.array([0.006, -0.035])
    moved = _sole_motion(base, pos, "r", theta, c, t)
    R = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    before = {s: _contacts_in_calcn(base, s) for s in ("r", "l")}
    placement = {}
    on = _model_from_sdf(_calibrated_sdf("humanoid", h, m, "male", rel, moved, ("plugin_gait",), placement, soles=True), "humanoid",
                         ("plugin_gait",), metadata={"height_m": h, "mass_kg": m})
    off = _model_from_sdf(_calibrated_sdf("humanoid", h, m, "male", rel, moved, ("plugin_gait",)), "humanoid", ("plugin_gait",),
                          metadata={"height_m": h, "mass_kg": m})
    want = before["r"].copy()
    want[:, [0, 2]] = (want[:, [0, 2]] - c) @ R.T + c + t
    np.testing.assert_allclose(_contacts_in_calcn(on, "r"), want, atol=1e-9)
    np.testing.assert_allclose(_contacts_in_calcn(on, "l"), before["l"], atol=1e-9)  # its markers did not move
    np.testing.assert_allclose(_contacts_in_calcn(off, "r"), before["r"], atol=1e-9)  # off: the generic points
    assert placement["r"]["landmarks"] == 3 and placement["r"]["yaw_deg"] == pytest.approx(12.0, abs=1e-6)
    # A shift alone where the landmarks do not span the foot (the malleolus marker only).
    only_ank = {k: v for k, v in moved.items() if k not in ("RHEE", "RTOE")}
    one = _model_from_sdf(_calibrated_sdf("humanoid", h, m, "male", rel, only_ank, ("plugin_gait",), soles=True), "humanoid",
                          ("plugin_gait",), metadata={"height_m": h, "mass_kg": m})
    d = _contacts_in_calcn(one, "r") - before["r"]
    np.testing.assert_allclose(d, np.broadcast_to(d[0], d.shape), atol=1e-9)  # every point shifted alike
    assert np.linalg.norm(d[0]) > 0.02


def test_calibration_places_the_sole_points_of_a_subject_with_moved_foot_landmarks():
    """End to end: a subject whose foot sits turned and shifted against the generic chain (its foot markers and
    sole points moved together); calibrating with sole_landmarks recovers its sole points, without it they stay generic."""
    from gaitopt.model import humanoid

    h, m = 1.80, 80.0
    base = humanoid.load_shipped("humanoid", height_m=h, mass_kg=m, markerset="plugin_gait")
    pos = {mk.name: (mk.body, np.asarray(mk.p_BM) * TRUE_REL.get(mk.body, 1.0)) for mk in base.markers}
    pos = _sole_motion(base, pos, "r", np.deg2rad(15.0), np.array([0.08, 0.0]), np.array([0.0, -0.04]))
    pos = _sole_motion(base, pos, "l", np.deg2rad(-15.0), np.array([0.08, 0.0]), np.array([0.0, 0.04]))
    sdf = _calibrated_sdf("humanoid", h, m, "male", TRUE_REL, pos, ("plugin_gait",), soles=True)
    subject = _model_from_sdf(sdf, "humanoid", ("plugin_gait",), metadata={"height_m": h, "mass_kg": m})
    t, q = gait_like(subject, T=40)
    trial = trial_from(subject, t, q, height_m=h, mass_kg=m)
    cal = calibrate("humanoid", trial, max_frames=20, sole_landmarks=True)
    plain = calibrate("humanoid", trial, max_frames=20)
    # Where the sole points are in the lab over the trial (the fit may turn the foot with its joints instead of
    # moving the markers on it: the world positions are what the contact detection and the split use).
    truth_W = subject.contact_positions(q)
    on_W = cal.model.contact_positions(solve_ik(cal.model, trial).q)
    off_W = plain.model.contact_positions(solve_ik(plain.model, trial).q)
    for side in ("r", "l"):
        err_on = np.linalg.norm(on_W[side] - truth_W[side], axis=2).max(axis=0)
        err_off = np.linalg.norm(off_W[side] - truth_W[side], axis=2).max(axis=0)
        # heel points (the first two): 4 cm shift and 15° turn recovered to < 1 cm; the generic ones stay > 2 cm off
        assert err_on[:2].max() < 0.01 and err_on.max() < 0.015, (side, err_on)
        assert err_off[:2].min() > 0.02, (side, err_off)
    assert cal.info["sole_placement"]["r"]["yaw_deg"] > 3 and plain.info["sole_placement"] is None  # part of the turn goes to the joints
    # The placement survives a change of mass (the SDF is generated again).
    heavy = cal.with_mass(90.0)
    np.testing.assert_allclose(_contacts_in_calcn(heavy.model, "r"), _contacts_in_calcn(cal.model, "r"), atol=1e-9)


def test_cluster_markers_beside_the_statics_landmarks_keep_the_static_calibration(shared):
    """The running trial: 14 landmarks, all in its static trial's calibration, and 28 cluster markers. Counting the clusters
    as another protocol's markers calibrated it on its own markers instead (its right-foot vertical GRF 17.7 -> 22.2 %BW
    from the plates); the clusters are attached from the motion to the static's calibrated model."""
    import warnings

    from gaitopt.io import read_trial
    from gaitopt.kinematics import calibrate_for_trial

    run = "opensim/rajagopal_running/ExpData/"
    dyn, sta = read_trial(shared(run + "motion_capture_run.trc")), read_trial(shared(run + "static_run.trc"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cal = calibrate_for_trial("humanoid", dyn, static=sta)
    assert not [w for w in caught if "among the static trial's calibrated markers" in str(w.message)]
    assert {"RTH1", "RTH2", "LTB2", "LTB3"} <= set(cal.model.marker_names)  # leg clusters attached
    assert "static_run" in cal.source
