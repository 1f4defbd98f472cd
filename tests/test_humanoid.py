"""The shipped humanoid (issue 5 items 1 and 5): generator, tables, anatomy, statics, marker sets."""

from __future__ import annotations

import json
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from gaitopt.errors import ModelError
from gaitopt.frames import R_WO, STANDARD_GRAVITY
from gaitopt.numfmt import SIGNIFICANT_DIGITS, same_numbers
from gaitopt.model import anthropometry, humanoid, markersets
from gaitopt.model.model import ExternalWrench

GENERIC = "opensim/gait2392_subject01/gait2392_generic.osim"
MARKERSET_XML = "opensim/gait2392_subject01/gait2392_Scale_MarkerSet.xml"


@pytest.fixture(scope="module")
def male():
    return humanoid.load_shipped()


@pytest.fixture(scope="module")
def generic():
    """The humanoid at gait2392's generic size, to compare with gait2392 itself."""
    return humanoid.load_shipped(height_m=humanoid.GENERIC_STATURE_M, mass_kg=75.1646)


def _body_mass(model, name):
    return model.plant.GetBodyByName(name).default_mass()


def _body_com_and_central_inertia(model, name):
    b = model.plant.GetBodyByName(name)
    M = b.default_spatial_inertia()  # about Bo, expressed in B
    p = np.array(M.get_com())
    return p, M.Shift(p).CalcRotationalInertia().CopyToFullMatrix3()


# ---------------------------------------------------------------------------- generator
@pytest.mark.parametrize("name", humanoid.SHIPPED_NAMES)
def test_checked_in_file_is_the_generator_output(name):
    v = humanoid.VARIANTS[name]
    path = humanoid.shipped_path(name)
    assert path.is_file(), f"{path} missing: run python -m gaitopt.model.humanoid --write"
    same, why = same_numbers(path.read_text(), humanoid.generate_sdf(height_m=v["height_m"], mass_kg=v["mass_kg"], sex=v["sex"], name=name))
    assert same, f"{path} is stale ({why}): run python -m gaitopt.model.humanoid --write"


def test_generated_numbers_have_fixed_digits_and_exact_zeros():
    """No number carries more than the fixed significant digits, and no inertia entry is rounding noise."""
    import re

    text = humanoid.generate_sdf(height_m=1.8, mass_kg=80.0, sex="female")
    for tok in re.findall(r"[-+]?\d+\.\d+(?:e[-+]?\d+)?", text):
        assert len(tok.lstrip("-+").split("e")[0].replace(".", "").lstrip("0")) <= SIGNIFICANT_DIGITS, tok
    for tag in ("ixy", "ixz", "iyz", "ixx", "iyy", "izz"):
        for v in re.findall(rf"<{tag}>([^<]*)</{tag}>", text):
            assert float(v) == 0.0 or abs(float(v)) > 1e-12, (tag, v)


def test_same_numbers_tolerates_last_digit_noise_only():
    assert same_numbers("<a>1.00000000001</a> x 2", "<a>1.00000000002</a> x 2")[0]
    assert not same_numbers("<a>1.0001</a>", "<a>1.0002</a>")[0]
    assert not same_numbers("<a>1</a>", "<b>1</b>")[0]
    assert not same_numbers("1\n2", "1")[0]


def test_generated_file_cites_the_tables():
    text = humanoid.generate_sdf(height_m=1.8, mass_kg=80.0)
    assert "de Leva" in text and "1223-1230" in text and "gait2392" in text


def test_structure_follows_gait2392(male):
    m = male
    assert m.coordinate_names == humanoid.COORDINATE_NAMES
    assert m.coordinate_names[:6] == ("pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx", "pelvis_ty", "pelvis_tz")
    assert m.floating_coordinates == m.coordinate_names[:6]
    assert m.coordinate_units == ("rad",) * 3 + ("m",) * 3 + ("rad",) * 17
    for c in m.coordinates:  # one Drake joint per coordinate, named after it
        assert c.joint == c.name
        assert m.plant.GetJointByName(c.name).num_positions() == 1
    for b in humanoid.BODY_NAMES:
        assert m.plant.HasBodyNamed(b)
    assert m.plant.num_positions() == 23 and m.plant.num_actuators() == 0
    assert np.array_equal(m.gravity_W, [0.0, 0.0, -STANDARD_GRAVITY])
    assert m.metadata["height_m"] == 1.75 and m.metadata["mass_kg"] == 75.0


def test_rejects_bad_requests():
    with pytest.raises(ModelError, match="no shipped model"):
        humanoid.load_shipped("gait2392")
    with pytest.raises(ModelError, match="height"):
        humanoid.load_shipped(height_m=175.0)
    with pytest.raises(ModelError, match="mass"):
        humanoid.load_shipped(mass_kg=-1.0)
    with pytest.raises(ModelError, match="unknown marker set"):
        humanoid.load_shipped(markerset="helen_hayes")


# ---------------------------------------------------------------------- anthropometry
def test_de_leva_tables_are_complete():
    # The published male fractions add to 100.00 %, the female ones to 99.99 % (rounding).
    for sex, total in (("male", 1.0), ("female", 0.9999)):
        t = anthropometry.de_leva(sex)
        two = ("upper_arm", "forearm", "hand", "thigh", "shank", "foot")
        assert sum(p.mass_fraction * (2 if n in two else 1) for n, p in t.items()) == pytest.approx(total, abs=1e-9)
        f = anthropometry.mass_fractions(sex)
        assert sum(v * (2 if n in two else 1) for n, v in f.items()) == pytest.approx(1.0, abs=1e-12)
    assert anthropometry.de_leva("male")["thigh"].com_fraction == pytest.approx(0.4095)
    with pytest.raises(ValueError):
        anthropometry.de_leva("other")


@pytest.mark.parametrize("name,height,mass", [("humanoid", 1.82, 81.0), ("humanoid_female", 1.60, 55.0)])
def test_segment_masses_equal_the_table_fractions(name, height, mass):
    m = humanoid.load_shipped(name, height_m=height, mass_kg=mass)
    f = anthropometry.mass_fractions(humanoid.VARIANTS[name]["sex"])
    assert m.total_mass == pytest.approx(mass, rel=1e-12)
    for side in ("r", "l"):
        assert _body_mass(m, f"femur_{side}") / mass == pytest.approx(f["thigh"], rel=1e-12)
        assert _body_mass(m, f"tibia_{side}") / mass == pytest.approx(f["shank"], rel=1e-12)
        foot = sum(_body_mass(m, f"{b}_{side}") for b in ("talus", "calcn", "toes"))
        assert foot / mass == pytest.approx(f["foot"], rel=1e-12)
    assert _body_mass(m, "pelvis") / mass == pytest.approx(f["lower_trunk"], rel=1e-12)
    torso = f["head"] + f["upper_trunk"] + f["middle_trunk"] + 2 * (f["upper_arm"] + f["forearm"] + f["hand"])
    assert _body_mass(m, "torso") / mass == pytest.approx(torso, rel=1e-12)
    # Intermediate links of the multi-DoF joints are massless.
    for c in m.coordinate_names:
        link = f"{c}_link"
        if m.plant.HasBodyNamed(link):
            assert _body_mass(m, link) == 0.0


def test_thigh_and_shank_com_and_inertia_follow_de_leva(male):
    m, mass = male, 75.0
    table = anthropometry.de_leva("male")
    # Segment endpoints are the model's joint centres (femur: hip at origin -> knee; tibia: knee -> ankle).
    ctx = m.plant.CreateDefaultContext()
    for body, child, key in (("femur_r", "tibia_r", "thigh"), ("tibia_l", "talus_l", "shank")):
        p_end = m.plant.CalcRelativeTransform(ctx, m.body_frame(body), m.body_frame(child)).translation()
        L = np.linalg.norm(p_end)
        com, I = _body_com_and_central_inertia(m, body)
        assert np.allclose(com, table[key].com_fraction * p_end, atol=1e-12)
        seg_mass = anthropometry.mass_fractions("male")[key] * mass
        r = np.array([table[key].r_longitudinal, table[key].r_sagittal, table[key].r_transverse])
        assert np.allclose(np.sort(np.linalg.eigvalsh(I)), np.sort(seg_mass * (r * L) ** 2), rtol=1e-10)
        # The longitudinal axis is the segment axis.
        u = p_end / L
        assert u @ I @ u == pytest.approx(seg_mass * (table[key].r_longitudinal * L) ** 2, rel=1e-10)


def test_inertias_scale_with_mass_and_length_squared():
    a = humanoid.load_shipped(height_m=1.6, mass_kg=60.0)
    b = humanoid.load_shipped(height_m=1.92, mass_kg=90.0)  # x1.2 lengths, x1.5 mass
    for body in humanoid.BODY_NAMES:
        ca, Ia = _body_com_and_central_inertia(a, body)
        cb, Ib = _body_com_and_central_inertia(b, body)
        assert np.allclose(cb, 1.2 * ca, atol=1e-12)
        assert np.allclose(Ib, 1.5 * 1.44 * Ia, rtol=1e-9, atol=1e-15)
        assert np.linalg.eigvalsh(Ia).min() > 0


# -------------------------------------------------------------------------- anatomy
def test_default_pose_is_anatomically_sane(male):
    m, H = male, 1.75
    q = m.default_q
    p = dict(zip(m.marker_names, m.marker_positions(q)))
    asis = np.linalg.norm(p["LASI"] - p["RASI"])
    assert 0.20 <= asis <= 0.30
    assert np.linalg.norm(p["L_IAS"] - p["R_IAS"]) == pytest.approx(asis)
    for s in "LR":
        leg = p[f"{s}HJC"][2]  # hip joint centre height = leg length standing
        assert 0.49 * H <= leg <= 0.56 * H
        assert p[f"{s}HJC"][2] > p[f"{s}KJC"][2] > p[f"{s}AJC"][2] > 0.03 * H
        for heel in (f"{s}HEE", f"{s}_FCC", f"{s}.Heel"):
            assert 0.01 <= p[heel][2] <= 0.08, heel
        # pelvis markers above the hip centres, PSIS behind ASIS, knees and ankles near the leg line
        assert p[f"{s}ASI"][2] > p[f"{s}HJC"][2] and p[f"{s}PSI"][0] < p[f"{s}ASI"][0] - 0.1
    assert p["Top.Head"][2] == pytest.approx(H, abs=1e-9)  # the vertex is at the model's height
    assert p["C7"][2] > p["T10"][2] > p["SACR"][2]
    # Left is +Y in the world, right -Y.
    assert p["LASI"][1] > 0 > p["RASI"][1]
    assert all(v[2] > 0 for v in p.values())
    com = m.com_position(q)
    assert 0.53 * H <= com[2] <= 0.60 * H
    assert abs(com[1]) < 1e-9


def test_left_and_right_are_mirror_images(male):
    p = dict(zip(male.marker_names, male.marker_positions(male.default_q)))
    mirror = np.array([1.0, -1.0, 1.0])
    pairs = [(n, "R" + n[1:]) for n in p if n.startswith("L") and n[1:] and ("R" + n[1:]) in p and not n.startswith("L.")]
    assert len(pairs) >= 20
    for l, r in pairs:
        assert np.allclose(p[l], mirror * p[r], atol=1e-12), (l, r)


def test_sole_contact_points_lie_on_the_floor_at_the_default_pose(male):
    m = male
    assert set(m.contacts) == {"r", "l"}
    pos = m.contact_positions(m.default_q[None])
    for side, c in m.contacts.items():
        assert c.body == f"calcn_{side}"
        assert c.point_names == tuple(f"contact__{side}__{n}" for n in ("heel_medial", "heel_lateral", "meta1", "meta5", "toe"))
        assert c.point_bodies == (f"calcn_{side}",) * 4 + (f"toes_{side}",)
        z = pos[side][0, :, 2]
        assert np.allclose(z, 0.0, atol=1e-9)
        x = pos[side][0, :, 0]
        assert x[4] > max(x[2], x[3]) > x[0]  # toe ahead of the metatarsal heads ahead of the heel
        y = pos[side][0, :, 1]
        sign = 1.0 if side == "l" else -1.0  # lateral is +Y on the left foot
        assert sign * (y[1] - y[0]) > 0 and sign * (y[3] - y[2]) > 0  # lateral points are lateral


def test_lengths_scale_with_height():
    a = humanoid.load_shipped(height_m=1.55, mass_kg=50.0)
    b = humanoid.load_shipped(height_m=1.95, mass_kg=95.0)
    pa = a.marker_positions(a.default_q)
    pb = b.marker_positions(b.default_q)
    assert np.allclose(pb, pa * 1.95 / 1.55, atol=1e-12)
    assert b.default_q[b.coordinate_index("pelvis_ty")] == pytest.approx(a.default_q[4] * 1.95 / 1.55)


def test_default_pose_respects_joint_limits_and_limits_are_gait2392s(male, shared):
    m = male
    assert np.all(m.lower <= m.default_q) and np.all(m.default_q <= m.upper)
    assert np.all(np.isinf(m.lower[:6])) and np.all(np.isinf(m.upper[:6]))
    root = ET.parse(shared(GENERIC)).getroot()
    for c in root.iter("Coordinate"):
        name = c.get("name")
        if name.startswith("pelvis_"):
            continue
        lo, hi = (float(v) for v in c.findtext("range").split())
        i = m.coordinate_index(name)
        assert (m.lower[i], m.upper[i]) == pytest.approx((lo, hi), abs=1e-8), name


def test_joint_axes_and_locations_equal_gait2392(generic, shared):
    """Joint axes, joint locations and generic markers read from gait2392_generic.osim itself."""
    m = generic
    plant = m.plant
    ctx = plant.CreateDefaultContext()
    root = ET.parse(shared(GENERIC)).getroot()
    n_axes = n_loc = 0
    for j in root.iter("CustomJoint"):
        frames = {f.get("name"): f for f in j.find("frames")}
        parent = frames[j.findtext("socket_parent_frame")]
        child_body = frames[j.findtext("socket_child_frame")].findtext("socket_parent").split("/")[-1]
        parent_body = parent.findtext("socket_parent").split("/")[-1]
        p_PJ = np.array([float(v) for v in parent.findtext("translation").split()])
        if parent_body != "ground" and j.get("name") not in ("knee_r", "knee_l"):
            X = plant.CalcRelativeTransform(ctx, m.body_frame(parent_body), m.body_frame(child_body))
            assert np.allclose(X.translation(), p_PJ, atol=1e-12), j.get("name")
            n_loc += 1
        for ta in j.find("SpatialTransform"):
            coord = (ta.findtext("coordinates") or "").strip()
            if not coord or not ta.get("name").startswith("rotation"):
                continue
            a = np.array([float(v) for v in ta.findtext("axis").split()])
            drake_axis = plant.GetJointByName(coord).revolute_axis()
            assert np.allclose(drake_axis, a / np.linalg.norm(a), atol=1e-8), coord
            n_axes += 1
    assert n_axes == 20 and n_loc == 9
    # The knee sits where gait2392's translation splines put it at full extension.
    X = plant.CalcRelativeTransform(ctx, m.body_frame("femur_r"), m.body_frame("tibia_r"))
    assert np.allclose(X.translation(), [-0.0045, -0.39582, 0.0], atol=1e-5)
    # The gait2392 marker set sits at OpenSim's generic placements.
    g = {mk.name: mk for mk in m.markers}
    for mk in ET.parse(shared(MARKERSET_XML)).getroot().iter("Marker"):
        spec = g[mk.get("name")]
        assert spec.body == mk.findtext("body").strip()
        assert np.allclose(spec.p_BM, [float(v) for v in mk.findtext("location").split()], atol=1e-12)


# --------------------------------------------------------------------------- statics
def test_static_inverse_dynamics_supports_body_weight(male):
    m = male
    W = m.total_mass * STANDARD_GRAVITY
    z = np.zeros((1, m.nq))
    q = m.default_q[None]
    tau = m.inverse_dynamics(q, z, z)
    ty, tx, tz = (m.coordinate_index(n) for n in ("pelvis_ty", "pelvis_tx", "pelvis_tz"))
    assert tau[0, ty] == pytest.approx(W, rel=1e-12)
    assert abs(tau[0, tx]) < 1e-9 and abs(tau[0, tz]) < 1e-9
    # Body weight under the CoM on the right foot: no residual force or moment on the pelvis.
    com = m.com_position(q)
    w = ExternalWrench("calcn_r", np.array([[com[0, 0], com[0, 1], 0.0]]), np.array([[0.0, 0.0, W]]), np.zeros((1, 3)))
    tau = m.inverse_dynamics(q, z, z, [w])
    floating = [m.coordinate_index(n) for n in m.floating_coordinates]
    assert np.max(np.abs(tau[0, floating])) < 1e-9 * W
    # Half the weight on each foot, symmetric about the CoM: same.
    ws = [ExternalWrench(f"calcn_{s}", np.array([[com[0, 0], y, 0.0]]), np.array([[0.0, 0.0, W / 2]]), np.zeros((1, 3))) for s, y in (("r", -0.1), ("l", 0.1))]
    tau = m.inverse_dynamics(q, z, z, ws)
    assert np.max(np.abs(tau[0, floating])) < 1e-9 * W


def test_vertical_support_force_is_body_weight_at_any_static_pose(male):
    m = male
    rng = np.random.default_rng(7)
    q = m.default_q + rng.uniform(-0.4, 0.4, (4, m.nq))
    q[:, [m.coordinate_index("knee_angle_r"), m.coordinate_index("knee_angle_l")]] = -rng.uniform(0, 1.5, (4, 2))
    z = np.zeros_like(q)
    tau = m.inverse_dynamics(q, z, z)
    assert np.allclose(tau[:, m.coordinate_index("pelvis_ty")], m.total_mass * STANDARD_GRAVITY, rtol=1e-12)
    assert np.allclose(tau[:, [m.coordinate_index("pelvis_tx"), m.coordinate_index("pelvis_tz")]], 0.0, atol=1e-9)


# ------------------------------------------------------------------------ marker sets
def test_every_marker_set_resolves_and_the_sdf_carries_it(male):
    s = male.metadata["length_scale"]
    expected_union = []
    for set_name in markersets.SET_NAMES:
        m = humanoid.load_shipped(markerset=set_name)
        placements = markersets.marker_set(set_name, scale=s)
        assert m.marker_names == tuple(p.name for p in placements)
        for spec, pl in zip(m.markers, placements):
            assert spec.body == pl.body
            assert np.allclose(spec.p_BM, pl.p_BM, atol=1e-12)
            assert male.plant.GetFrameByName(f"marker__{set_name}__{pl.name}").body().name() == pl.body
        expected_union += [p.name for p in placements]
    assert male.marker_names == tuple(expected_union)
    assert len(set(male.marker_names)) == len(male.marker_names)  # unique across sets
    two = humanoid.load_shipped(markerset=["isb", "joint_centres"])
    assert two.marker_names == tuple(p.name for p in markersets.marker_set("isb") + markersets.marker_set("joint_centres"))


def test_marker_sets_carry_the_published_labels(male):
    names = set(male.marker_names)
    pig = "LASI RASI LPSI RPSI SACR LTHI LKNE LTIB LANK LHEE LTOE RTHI RKNE RTIB RANK RHEE RTOE C7 T10 CLAV STRN RBAK LSHO RSHO LFHD RFHD LBHD RBHD"
    isb = "SXS CV7 " + " ".join(f"{s}_{n}" for s in "LR" for n in "IAS IPS FTC FLE FME FAX TTC FAL TAM FCC FM1 FM2 FM5".split())
    jc = "LHJC RHJC LKJC RKJC LAJC RAJC"
    for label in (pig + " " + isb + " " + jc).split():
        assert label in names, label
    assert len(markersets.marker_set("gait2392")) == 39


# ------------------------------------------------------------------ against OpenSim itself
_OSIM_SCRIPT = r"""
import json, sys
import numpy as np
import opensim as osim
osim.Logger.setLevelString("error")
m = osim.Model(sys.argv[1])
m.updateMarkerSet(osim.MarkerSet(sys.argv[2]))
s = m.initSystem()
args = json.loads(sys.stdin.read())
cs = m.getCoordinateSet()
ms = m.getMarkerSet()
out = []
for row in args["q"]:
    for name, v in zip(args["names"], row):
        cs.get(name).setValue(s, v, False)
    m.realizePosition(s)
    out.append([[ms.get(n).getLocationInGround(s).get(i) for i in range(3)] for n in args["markers"]])
print(json.dumps(out))
"""


def test_marker_kinematics_equal_opensim_gait2392_with_straight_knees(generic, shared, opensim_python):
    """At random poses (knees straight: the shipped knee has no spline translation), the
    generic-size humanoid's gait2392 markers are where OpenSim 4.6 puts them."""
    py = opensim_python
    m = generic
    rng = np.random.default_rng(3)
    q = m.default_q + rng.uniform(-0.6, 0.6, (6, m.nq))
    q[:, [m.coordinate_index("knee_angle_r"), m.coordinate_index("knee_angle_l")]] = 0.0
    names = [p.name for p in markersets.marker_set("gait2392")]
    res = subprocess.run(
        [py, "-c", _OSIM_SCRIPT, str(shared(GENERIC)), str(shared(MARKERSET_XML))],
        input=json.dumps({"q": q.tolist(), "names": list(m.coordinate_names), "markers": names}),
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    if res.returncode != 0 and "No module named 'opensim'" in res.stderr:
        pytest.skip("opensim not importable in the OpenSim python")
    assert res.returncode == 0, res.stderr[-2000:]
    ref_O = np.array(json.loads(res.stdout.strip().splitlines()[-1]))
    p = m.marker_positions(q)[:, [m.marker_index(n) for n in names]]
    assert np.max(np.linalg.norm(p - ref_O @ R_WO.T, axis=2)) < 1e-7


def test_plugin_gait_marker_heights_match_a_real_static_trial(male, shared):
    """Standing heights of the Plug-in Gait markers against a real Plug-in Gait static trial
    (BTKData PiG_Calibration-FlatFoot-One), the model scaled to the subject's ASIS height.
    Heights hardly depend on posture; 5 cm is about 3 % of stature."""
    ezc3d = pytest.importorskip("ezc3d")
    c = ezc3d.c3d(str(shared("c3d/walking/PiG_Calibration-FlatFoot-One.c3d")))
    assert c["parameters"]["POINT"]["UNITS"]["value"][0] == "mm"
    real = dict(zip(c["parameters"]["POINT"]["LABELS"]["value"], c["data"]["points"][2, :, 0] / 1000.0))
    p = dict(zip(male.marker_names, male.marker_positions(male.default_q)[:, 2]))
    k = (real["LASI"] + real["RASI"]) / (p["LASI"] + p["RASI"])
    common = [n for n in (p_.name for p_ in markersets.marker_set("plugin_gait")) if n in real]
    assert len(common) >= 25  # the trial has all but SACR (PSIS markers instead)
    dz = {n: k * p[n] - real[n] for n in common}
    assert max(abs(v) for v in dz.values()) < 0.05, dz
