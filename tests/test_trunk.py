"""The unobserved trunk's static posture: which trunk axis is held vertical (gaitopt.kinematics.trunk)."""

import numpy as np

from gaitopt.kinematics.trunk import thorax_axis, upright_trunk_values
from gaitopt.model import humanoid

LOCK = ("lumbar_extension", "lumbar_bending", "lumbar_rotation")


def _walking_frames(model):
    q = np.tile(model.default_q, (5, 1))
    q[:, model.coordinate_index("pelvis_tilt")] = np.deg2rad([12, 13, 14, 15, 16])
    q[:, model.coordinate_index("pelvis_list")] = np.deg2rad(3.0)
    q[:, model.coordinate_index("pelvis_rotation")] = np.deg2rad(40.0)  # walking direction not along world x
    return q


def _world_thorax(model, q, vals):
    """Thorax long axis in the world from the model's own C7/CLAV/T10/STRN marker positions (not thorax_axis)."""
    qq = q.copy()
    for c, v in vals.items():
        qq[:, model.coordinate_index(c)] = v
    p = {m.name: m for m in model.markers}
    out = []
    for x in qq:
        X = {n: model.body_pose(x, p[n].body) for n in ("C7", "CLAV", "T10", "STRN")}
        w = {n: X[n][:3, :3] @ np.asarray(p[n].p_BM) + X[n][:3, 3] for n in X}
        out.append(0.5 * (w["C7"] + w["CLAV"]) - 0.5 * (w["T10"] + w["STRN"]))
    a = np.array(out)
    return a / np.linalg.norm(a, axis=1, keepdims=True), qq


def test_thorax_axis_of_the_shipped_humanoid_is_behind_its_torso_frame():
    model = humanoid.load_shipped("humanoid", markerset="plugin_gait")
    a = thorax_axis(model)
    assert abs(np.linalg.norm(a) - 1) < 1e-12 and abs(a[2]) < 1e-12
    back = np.degrees(np.arctan2(-a[0], a[1]))
    assert 3.0 < back < 7.0  # the spine's landmarks sit further back at the top than the sternum's
    other = humanoid.load_shipped("humanoid", markerset="isb")  # no C7/T10/CLAV/STRN: the shipped placements
    assert not {"C7", "T10", "CLAV", "STRN"} & set(other.marker_names)
    assert np.allclose(thorax_axis(other), a, atol=1e-9)


def test_thorax_is_held_vertical_or_leaning_toward_the_walking_direction():
    model = humanoid.load_shipped("humanoid", markerset="plugin_gait")
    q = _walking_frames(model)
    long_vals = upright_trunk_values(model, q, LOCK, marker_bodies={"pelvis"})
    vals = upright_trunk_values(model, q, LOCK, marker_bodies={"pelvis"}, axis_B=thorax_axis(model))
    a, qq = _world_thorax(model, q, vals)
    mean = a.mean(axis=0) / np.linalg.norm(a.mean(axis=0))
    assert np.degrees(np.arccos(mean[2])) < 0.1  # the measured thorax axis is vertical on average
    a_long, _ = _world_thorax(model, q, long_vals)
    m_long = a_long.mean(axis=0) / np.linalg.norm(a_long.mean(axis=0))
    assert np.degrees(np.arccos(m_long[2])) > 3.0  # holding the torso frame upright leaves the thorax reclined
    # Held by its long axis, the thorax reclines by the angle thorax_axis makes with it, in the walking direction.
    fwd = np.array([np.cos(np.deg2rad(40.0)), np.sin(np.deg2rad(40.0)), 0.0])
    tilt = lambda v: np.degrees(np.arctan2(v @ fwd, v[2]))
    assert abs(tilt(m_long) + np.degrees(np.arctan2(-thorax_axis(model)[0], thorax_axis(model)[1]))) < 1.0
    # A forward lean of 4°: the thorax tilts 4° toward the walking direction, not sideways.
    lean = np.deg2rad(4.0)
    v4 = upright_trunk_values(model, q, LOCK, marker_bodies={"pelvis"}, axis_B=thorax_axis(model), lean=lean)
    a4, _ = _world_thorax(model, q, v4)
    m4 = a4.mean(axis=0) / np.linalg.norm(a4.mean(axis=0))
    assert abs(tilt(m4) - 4.0) < 0.1
    side = np.cross([0.0, 0.0, 1.0], fwd)
    assert abs(np.degrees(np.arcsin(m4 @ side))) < 0.1
    assert "lumbar_rotation" not in v4  # a turn about the long axis is still not used to tilt it


def test_trunk_body_is_the_heaviest_by_the_models_own_masses():
    """The trunk is the heaviest body but the floating base, by the model's masses (a with_body_inertias model's
    changed ones, not the plant's defaults)."""
    from gaitopt.kinematics.trunk import trunk_body
    from gaitopt.model import load_model

    m = load_model("humanoid")
    assert trunk_body(m) == "torso"
    _, c, I = m.body_inertia("femur_r")
    assert trunk_body(m.with_body_inertias({"femur_r": (2.0 * m.body_inertia("torso")[0], c, I)})) == "femur_r"
