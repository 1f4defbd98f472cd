"""Quaternion forward kinematics baseline (issue 3): algebra, HAK, PHAK, Drake model, gait2392 mapping."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from gaitopt.baseline import hak, phak
from gaitopt.baseline import quaternion as qa
from gaitopt.errors import InputFileError, MissingDataError, ModelError
from gaitopt.frames import R_WO
from gaitopt.numfmt import same_numbers

OSIM = "opensim/gait2392_subject01/subject01_simbody.osim"
REPO = Path(__file__).resolve().parents[1]
LENGTHS = phak.SegmentLengths(0.0856, 0.454, 0.425, 0.139)


def _rng_angles(n, seed=0, scale=np.pi):
    return np.random.default_rng(seed).uniform(-scale, scale, (n, 8))


# --------------------------------------------------------------------------- algebra
def test_hamilton_rules():
    one, i, j, k = np.eye(4)
    m = qa.hamilton_product
    for a in (i, j, k):
        np.testing.assert_array_equal(m(a, a), -one)
    np.testing.assert_array_equal(m(m(i, j), k), -one)
    np.testing.assert_array_equal(m(i, j), k)
    np.testing.assert_array_equal(m(j, k), i)
    np.testing.assert_array_equal(m(k, i), j)
    np.testing.assert_array_equal(m(j, i), -k)
    np.testing.assert_array_equal(m(k, j), -i)
    np.testing.assert_array_equal(m(i, k), -j)


def test_product_is_eq8_and_vectorised():
    rng = np.random.default_rng(3)
    p, q = rng.normal(size=(50, 4)), rng.normal(size=(50, 4))
    a1, v1, a2, v2 = p[:, 0], p[:, 1:], q[:, 0], q[:, 1:]
    expect = np.column_stack(
        [a1 * a2 - np.sum(v1 * v2, axis=1), a1[:, None] * v2 + a2[:, None] * v1 + np.cross(v1, v2)]
    )
    np.testing.assert_allclose(qa.hamilton_product(p, q), expect, atol=1e-14)
    # broadcasting (T,4) with (4,), norm is multiplicative, conjugate reverses products
    np.testing.assert_allclose(qa.hamilton_product(p, q[0]), np.array([qa.hamilton_product(x, q[0]) for x in p]))
    np.testing.assert_allclose(qa.norm(qa.hamilton_product(p, q)), qa.norm(p) * qa.norm(q), rtol=1e-13)
    np.testing.assert_allclose(
        qa.conjugate(qa.hamilton_product(p, q)), qa.hamilton_product(qa.conjugate(q), qa.conjugate(p)), atol=1e-14
    )


def test_rotation_matches_rodrigues():
    rng = np.random.default_rng(4)
    u = rng.normal(size=(200, 3))
    th = rng.uniform(-4, 4, 200)
    v = rng.normal(size=(200, 3))
    Q = qa.axis_angle(u, th)
    np.testing.assert_allclose(qa.norm(Q), 1.0, atol=1e-15)
    n = u / np.linalg.norm(u, axis=1, keepdims=True)
    c, s = np.cos(th)[:, None], np.sin(th)[:, None]
    rod = v * c + np.cross(n, v) * s + n * np.sum(n * v, axis=1, keepdims=True) * (1 - c)
    np.testing.assert_allclose(qa.rotate(Q, v), rod, atol=1e-14)
    np.testing.assert_allclose(np.einsum("tij,tj->ti", qa.to_rotation_matrix(Q), v), rod, atol=1e-14)
    # scalar part of Q v Q̄ is zero
    full = qa.hamilton_product(qa.hamilton_product(Q, qa.pure(v)), qa.conjugate(Q))
    np.testing.assert_allclose(full[:, 0], 0.0, atol=1e-14)
    with pytest.raises(ValueError):
        qa.axis_angle([0, 0, 0], 1.0)


# --------------------------------------------------------------------------- HAK
def test_hak_three_methods_agree():
    q = np.random.default_rng(5).uniform(-np.pi, np.pi, (1000, 3))
    L = (0.45, 0.43, 0.14)
    g = hak.hak_geometric(q, L)
    assert g.shape == (1000, 4, 3)
    assert np.max(np.abs(hak.hak_denavit_hartenberg(q, L) - g)) <= 1e-12
    assert np.max(np.abs(hak.hak_quaternion(q, L) - g)) <= 1e-12
    # segments keep their lengths
    np.testing.assert_allclose(np.linalg.norm(np.diff(g, axis=1), axis=2), np.broadcast_to(L, (1000, 3)), atol=1e-12)


def test_hak_worked_example():
    ex = hak.worked_example()
    for key in ("geometric", "denavit_hartenberg", "quaternion"):
        np.testing.assert_allclose(ex[key], [1.0, -2.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(ex["correct_quaternion"], [0.0, 1.0, -2.0, 0.0], atol=1e-15)
    # the printed result [0, 2, -2j, 1] is not what any consistent reading gives
    assert not np.allclose(ex["printed"], ex["correct_quaternion"])
    # the printed parameters (u3 = i, +l2 j) contradict eq. (1)-(2)
    np.testing.assert_allclose(ex["quaternion_as_printed"], [1.0, 0.0, 0.0], atol=1e-15)
    q = np.random.default_rng(6).uniform(-1, 1, (20, 3))
    assert np.max(np.abs(hak.hak_quaternion(q, (1, 1, 1), as_printed=True) - hak.hak_geometric(q, (1, 1, 1)))) > 0.5


# --------------------------------------------------------------------------- PHAK equivalences
@pytest.mark.parametrize("order", ["opensim", "document"])
def test_phak_quaternion_dh_drake_agree(order):
    A = _rng_angles(300, seed=7)
    qp = phak.phak_quaternion(A, LENGTHS, pelvis_order=order)
    dh = phak.phak_denavit_hartenberg(A, LENGTHS, pelvis_order=order)
    drake = phak.PhakDrakeModel(phak.phak_sdf(LENGTHS, pelvis_order=order), is_text=True).positions(A)
    assert np.max(np.abs(qp.p_OJ - dh.p_OJ)) <= 1e-12
    assert np.max(np.abs(qp.p_OJ - drake.p_OJ)) <= 1e-12
    # home pose is the document's: hips at ±l1 k, legs hanging along -j, toes along +i
    home = phak.phak_quaternion(np.zeros((1, 8)), LENGTHS, pelvis_order=order)
    l1, l2, l3, l4 = LENGTHS.as_array()
    np.testing.assert_allclose(home.p_OJ_r[0], [[0, 0, 0], [0, 0, l1], [0, -l2, l1], [0, -l2 - l3, l1], [l4, -l2 - l3, l1]], atol=1e-15)
    np.testing.assert_allclose(home.p_OJ_l[0], home.p_OJ_r[0] * [1, 1, -1], atol=1e-15)


def test_phak_sagittal_reduces_to_hak():
    A = np.zeros((100, 8))
    rng = np.random.default_rng(8)
    A[:, 2:5] = rng.uniform(-2, 2, (100, 3))
    p = phak.phak_quaternion(A, LENGTHS)
    h = hak.hak_geometric(A[:, 2:5], LENGTHS.as_array()[1:])
    np.testing.assert_allclose(p.p_OJ_r[:, 1:, :2], h[:, :, :2], atol=1e-14)
    np.testing.assert_allclose(p.p_OJ_r[:, 1:, 2], LENGTHS.pelvis_half_width, atol=1e-14)


def test_pelvis_orders_differ_only_when_both_pelvis_angles_nonzero():
    A = _rng_angles(50, seed=9, scale=0.5)
    for zero in (0, 1):
        B = A.copy()
        B[:, zero] = 0.0
        d = phak.phak_quaternion(B, LENGTHS, pelvis_order="document").p_OJ - phak.phak_quaternion(B, LENGTHS).p_OJ
        assert np.max(np.abs(d)) < 1e-15
    d = phak.phak_quaternion(A, LENGTHS, pelvis_order="document").p_OJ - phak.phak_quaternion(A, LENGTHS).p_OJ
    assert np.max(np.abs(d)) > 1e-3
    with pytest.raises(ValueError):
        phak.phak_quaternion(A, LENGTHS, pelvis_order="xyz")


@pytest.mark.parametrize("geometry", ["document", "gait2392"])
def test_mirror_symmetry(geometry, shared):
    g = LENGTHS if geometry == "document" else phak.PhakGeometry.gait2392(shared(OSIM))
    A = _rng_angles(200, seed=10, scale=1.0)
    p = phak.phak_quaternion(A, g)
    m = phak.phak_quaternion(phak.mirror_angles(A), g)
    np.testing.assert_allclose(m.p_OJ_l, p.p_OJ_r @ phak.MIRROR, atol=1e-14)
    np.testing.assert_allclose(m.p_OJ_r, p.p_OJ_l @ phak.MIRROR, atol=1e-14)


def test_distances():
    A = _rng_angles(400, seed=11)
    p = phak.phak_quaternion(A, LENGTHS)
    d = phak.phak_distances(p)
    np.testing.assert_allclose(d.hip, 2 * LENGTHS.pelvis_half_width, atol=1e-14)
    for name in ("knee", "ankle", "toe"):
        arr = getattr(d, name)
        assert arr.shape == (400,) and np.all(arr >= 0)
        direct = np.linalg.norm(p.point("r", name) - p.point("l", name), axis=1)
        np.testing.assert_allclose(arr, direct, atol=1e-15)
    # all zero but the right hip: knee distance from the law of cosines in the sagittal plane
    B = np.zeros((5, 8))
    B[:, 2] = np.linspace(-1, 1, 5)
    dk = phak.phak_distances(phak.phak_quaternion(B, LENGTHS)).knee
    l1, l2 = LENGTHS.pelvis_half_width, LENGTHS.femur
    np.testing.assert_allclose(dk, np.sqrt((2 * l1) ** 2 + (2 * l2 * np.sin(B[:, 2] / 2)) ** 2), atol=1e-14)


def test_world_frame_and_validation():
    A = _rng_angles(3, seed=12)
    p = phak.phak_quaternion(A, LENGTHS)
    np.testing.assert_allclose(p.p_WJ, p.p_OJ @ R_WO.T)
    assert p.p_WJ[0, 0, 1, 1] == pytest.approx(-p.p_OJ[0, 0, 1, 2])  # right hip: z_O right = -y_W
    with pytest.raises(ValueError):
        phak.phak_quaternion(np.zeros((3, 7)), LENGTHS)
    with pytest.raises(ValueError):
        phak.SegmentLengths(-1, 1, 1, 1)
    with pytest.raises(ValueError):
        phak.phak_denavit_hartenberg(A, phak.PhakGeometry(p_PH=[0.1, 0, 0.1], p_FK=[0, -1, 0], p_TA=[0, -1, 0], p_AX=[1, 0, 0]))


def test_angles_from_storage():
    from gaitopt.io.opensim import Storage

    labels = ("time_unused",) + phak.PHAK_COORDINATES[::-1]
    data = np.arange(18, dtype=float).reshape(2, 9)
    st = Storage(times=np.array([0.0, 1.0]), labels=labels, data=data, in_degrees=True, name="m")
    a = phak.phak_angles_from_storage(st)
    for k, c in enumerate(phak.PHAK_COORDINATES):
        np.testing.assert_allclose(a[:, k], np.deg2rad(data[:, labels.index(c)]))
    st2 = Storage(times=np.array([0.0]), labels=("pelvis_list",), data=np.zeros((1, 1)), name="short")
    with pytest.raises(MissingDataError, match="hip_flexion_r"):
        phak.phak_angles_from_storage(st2)


# --------------------------------------------------------------------------- files
def test_osim_lengths_and_errors(shared, tmp_path):
    L = phak.segment_lengths_from_osim(shared(OSIM))
    assert L.pelvis_half_width == pytest.approx(0.0855522)  # hip_r pelvis_offset z
    assert L.tibia == pytest.approx(0.425065)  # ankle_r tibia_r_offset y
    # knee at knee angle 0: scale * SimmSpline(0) of the knee_r translations
    assert 0.45 < L.femur < 0.46
    assert 0.13 < L.foot < 0.15
    with pytest.raises(InputFileError, match="not found"):
        phak.segment_lengths_from_osim(tmp_path / "none.osim")
    bad = tmp_path / "bad.osim"
    bad.write_text("<OpenSimDocument><Model/></OpenSimDocument>")
    with pytest.raises(InputFileError, match="hip_r"):
        phak.segment_lengths_from_osim(bad)
    with pytest.raises(ModelError, match="knee translation"):
        phak.phak_sdf(phak.PhakGeometry.gait2392(shared(OSIM)))


def test_checked_in_sdf_is_current_and_matches(shared, tmp_path):
    L = phak.segment_lengths_from_osim(shared(OSIM))
    shipped = REPO / "models" / "phak8.sdf"
    same, why = same_numbers(shipped.read_text(), phak.phak_sdf(L))
    assert same, f"models/phak8.sdf is stale ({why}): regenerate with write_phak_sdf"
    out = phak.write_phak_sdf(tmp_path / "m.sdf", L)
    A = _rng_angles(100, seed=13)
    d = phak.PhakDrakeModel(out).positions(A)
    assert np.max(np.abs(d.p_OJ - phak.phak_quaternion(A, L).p_OJ)) <= 1e-12


# --------------------------------------------------------------------------- gait2392 mapping
def _mapping_angles():
    rng = np.random.default_rng(14)
    A = np.zeros((12, 8))
    A[:, :2] = rng.uniform(-0.4, 0.4, (12, 2))
    A[:, [2, 5]] = rng.uniform(-0.6, 1.2, (12, 2))
    A[:, [3, 6]] = rng.uniform(-2.0, 0.15, (12, 2))
    A[:, [4, 7]] = rng.uniform(-0.7, 0.5, (12, 2))
    return A


_BODIES = ("pelvis", "femur_r", "tibia_r", "talus_r", "toes_r", "femur_l", "tibia_l", "talus_l", "toes_l")

_OSIM_SCRIPT = r"""
import json, sys
import numpy as np
import opensim as osim
osim.Logger.setLevelString("error")
m = osim.Model(sys.argv[1]); s = m.initSystem()
cs = m.getCoordinateSet()
args = json.loads(sys.stdin.read())
out = []
for row in args["angles"]:
    for i in range(cs.getSize()):
        cs.get(i).setValue(s, 0.0, False)
    for name, v in zip(args["names"], row):
        cs.get(name).setValue(s, v, False)
    m.realizePosition(s)
    pts = []
    for b in args["bodies"]:
        p = m.getBodySet().get(b).getPositionInGround(s)
        pts.append([p.get(0), p.get(1), p.get(2)])
    out.append(pts)
print(json.dumps(out))
"""


def test_gait2392_mapping_against_opensim(shared, opensim_python):
    """With every other coordinate zero, PHAK (gait2392 geometry) = OpenSim 4.6 joint centres."""
    py = opensim_python
    osim_path = shared(OSIM)
    A = _mapping_angles()
    res = subprocess.run(
        [py, "-c", _OSIM_SCRIPT, str(osim_path)],
        input=json.dumps({"angles": A.tolist(), "names": list(phak.PHAK_COORDINATES), "bodies": list(_BODIES)}),
        capture_output=True, text=True, timeout=120,
    )
    if res.returncode != 0 and "No module named 'opensim'" in res.stderr:
        pytest.skip("opensim not importable in the OpenSim python")
    assert res.returncode == 0, res.stderr[-2000:]
    ref = np.array(json.loads(res.stdout.strip().splitlines()[-1]))  # (T, 9, 3) in OpenSim ground
    p = phak.phak_quaternion(A, phak.PhakGeometry.gait2392(osim_path))
    assert np.max(np.abs(p.p_OJ_r - ref[:, :5])) <= 1e-9
    assert np.max(np.abs(p.p_OJ_l - ref[:, [0, 5, 6, 7, 8]])) <= 1e-9
    # femur length = OpenSim's hip–knee distance at the home pose
    home = phak.phak_quaternion(np.zeros((1, 8)), phak.PhakGeometry.gait2392(osim_path))
    assert np.linalg.norm(home.p_OJ_r[0, 2] - home.p_OJ_r[0, 1]) == pytest.approx(phak.segment_lengths_from_osim(osim_path).femur)


def test_gait2392_mapping_against_imported_model(shared):
    """Same check against gaitopt's own OpenSim importer (the Drake Model), in world axes."""
    try:
        from gaitopt.model import load_model
    except ImportError:
        pytest.skip("gaitopt.model.load_model (OpenSim import issue) is not in the tree yet")
    osim_path = shared(OSIM)
    model = load_model(osim_path)
    A = _mapping_angles()
    q = np.zeros((len(A), model.nq))
    for k, name in enumerate(phak.PHAK_COORDINATES):
        q[:, model.coordinate_index(name)] = A[:, k]
    p_W = model.points_positions(q, list(_BODIES), np.zeros((len(_BODIES), 3)))
    p = phak.phak_quaternion(A, phak.PhakGeometry.gait2392(osim_path))
    p_W = p_W - p_W[:, :1]  # pelvis origin (the pelvis does not translate in PHAK)
    assert np.max(np.abs(p.p_WJ[:, 0] - p_W[:, :5])) <= 1e-9
    assert np.max(np.abs(p.p_WJ[:, 1] - p_W[:, [0, 5, 6, 7, 8]])) <= 1e-9


def test_asymmetric_model_warns(shared, tmp_path):
    text = Path(shared(OSIM)).read_text()
    left_hip = "-0.072437600000000005 -0.067724500000000007 -0.085552199999999995"
    assert text.count(left_hip) == 1
    p = tmp_path / "asym.osim"
    p.write_text(text.replace(left_hip, "-0.0724376 -0.0677245 -0.095"))
    with pytest.warns(UserWarning, match="hip_l is not the mirror image of hip_r"):
        phak.PhakGeometry.gait2392(p)
