"""Model core on a tiny hand-written SDF: kinematics, Jacobian, ID against closed forms."""

import numpy as np
import pytest

from gaitopt.model.model import ContactSpec, Coordinate, DependentDof, ExternalWrench, MarkerSpec, Model

SDF = """<?xml version="1.0"?>
<sdf version="1.9"><model name="m">
<link name="a"><inertial><mass>0</mass><inertia><ixx>0</ixx><iyy>0</iyy><izz>0</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial></link>
<link name="c"><inertial><mass>0</mass><inertia><ixx>0</ixx><iyy>0</iyy><izz>0</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial></link>
<link name="b"><pose>0 0 -1 0 0 0</pose><inertial><mass>2</mass><inertia><ixx>0.1</ixx><iyy>0.1</iyy><izz>0.1</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial></link>
<joint name="jx" type="prismatic"><parent>world</parent><child>a</child><axis><xyz>1 0 0</xyz><limit><lower>-1e9</lower><upper>1e9</upper></limit></axis></joint>
<joint name="jz" type="prismatic"><parent>a</parent><child>c</child><axis><xyz>0 0 1</xyz><limit><lower>-1e9</lower><upper>1e9</upper></limit></axis></joint>
<joint name="jy" type="revolute"><parent>c</parent><child>b</child><pose relative_to="c">0 0 0 0 0 0</pose><axis><xyz>0 1 0</xyz><limit><lower>-3</lower><upper>3</upper></limit></axis></joint>
</model></sdf>"""


def make(coupled=False):
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(SDF, "sdf")
    plant.Finalize()
    coords = [Coordinate("x", "jx", "m"), Coordinate("th", "jy", "rad")]
    deps = []
    if coupled:  # z = 0.1 * th**2 follows the angle
        deps = [DependentDof("jz", "th", lambda t: 0.1 * t**2, lambda t: 0.2 * t, lambda t: 0.2 + 0 * t)]
    else:
        coords.insert(1, Coordinate("z", "jz", "m"))
    return Model(plant, coordinates=coords, dependents=deps, markers=[MarkerSpec("M1", "b", np.zeros(3))])


def test_marker_fk_and_jacobian_closed_form():
    m = make()
    q = np.array([0.3, 0.05, 0.2])
    p, J = m.marker_positions_and_jacobian(q)
    assert np.allclose(p[0], [0.3 - np.sin(0.2), 0, 0.05 - np.cos(0.2)], atol=1e-14)
    assert np.allclose(J[0, :, 2], [-np.cos(0.2), 0, np.sin(0.2)], atol=1e-14)
    assert np.allclose(m.marker_positions(q[None])[0], p)


def test_contact_positions_all_sides_in_one_pass_match_each_side_alone():
    # Points of each side interleaved over bodies (b, a, b / c, b): the one-pass grouping must put every
    # point back in its side's order, and give the positions points_positions gives that side alone.
    m = make()
    r = ContactSpec("r", "b", ("r0", "r1", "r2"), ("b", "a", "b"), np.array([[0.1, 0, 0], [0, 0.2, 0], [0, 0, 0.3]]))
    l = ContactSpec("l", "b", ("l0", "l1"), ("c", "b"), np.array([[0.4, 0, 0.1], [-0.1, 0.5, 0]]))
    m = m.with_contacts([r, l])
    q = np.array([[0.3, 0.05, 0.2], [-0.1, 0.2, -1.1], [0.0, 0.0, 0.0]])
    pos = m.contact_positions(q)
    assert set(pos) == {"r", "l"}
    for c in (r, l):
        alone = m.points_positions(q, c.point_bodies, c.p_BC)
        assert pos[c.side].shape == (3, len(c.point_bodies), 3)
        assert np.array_equal(pos[c.side], alone)
        for i, (b, p) in enumerate(zip(c.point_bodies, c.p_BC)):  # each point by itself
            assert np.allclose(pos[c.side][:, i], m.points_positions(q, [b], p[None])[:, 0], atol=1e-14)
    # at q = 0 body b's origin is at (0, 0, -1): its point (0, 0, 0.3) is at (0, 0, -0.7)
    assert np.allclose(pos["r"][2, 2], [0.0, 0.0, -1.0 + 0.3], atol=1e-14)
    assert np.array_equal(m.contact_positions(q[0])["l"], pos["l"][:1])
    # points given out of body order come back in C order (the layout decides which loops numpy runs on them)
    assert m.points_positions(q, r.point_bodies, r.p_BC).flags.c_contiguous
    assert all(v.flags.c_contiguous for v in pos.values())


def test_repeated_contact_and_com_queries_give_fresh_equal_arrays():
    # Asked again for the same frames, a model answers from what it kept: equal values, arrays of the caller's.
    m = make().with_contacts([ContactSpec("r", "b", ("r0",), ("b",), np.array([[0.1, 0, 0]]))])
    q = np.array([[0.3, 0.05, 0.2], [-0.1, 0.2, -1.1]])
    c1, g1 = m.contact_positions(q), m.com_position(q)
    c1["r"][:] = 99.0
    g1[:] = 99.0
    c2, g2 = m.contact_positions(q.copy()), m.com_position(q.copy())
    assert not np.any(c2["r"] == 99.0) and not np.any(g2 == 99.0)
    assert np.array_equal(c2["r"], m.points_positions(q, ["b"], np.array([[0.1, 0, 0]])))
    assert np.allclose(g2, [[0.3 - np.sin(0.2), 0, 0.05 - np.cos(0.2)], [-0.1 - np.sin(-1.1), 0, 0.2 - np.cos(-1.1)]], atol=1e-14)
    q2 = q.copy()
    q2[1, 2] = 0.4  # other frames: computed, not the kept answer
    assert m.com_position(q2)[1, 0] == pytest.approx(-0.1 - np.sin(0.4), abs=1e-14)
    assert m.contact_positions(q2)["r"][1, 0, 0] == pytest.approx(-0.1 - np.sin(0.4) + 0.1 * np.cos(0.4), abs=1e-14)
    # a model with the mass elsewhere has its own centre of mass
    heavy = m.with_body_inertias({"b": (2.0, np.array([0.0, 0.0, 0.5]), 0.1 * np.eye(3))})
    assert not np.allclose(heavy.com_position(q), g2)


def test_coupled_jacobian_matches_finite_difference():
    m = make(coupled=True)
    q = np.array([0.1, 0.7])
    _, J = m.marker_positions_and_jacobian(q)
    h = 1e-6
    fd = (m.marker_positions(q + [0, h]) - m.marker_positions(q - [0, h])) / (2 * h)
    assert np.allclose(J[0, :, 1], fd[0], atol=1e-8)


def test_inverse_dynamics_pendulum_static_and_supported():
    m = make()
    q = np.array([[0.3, 0.0, 0.2]])
    z = np.zeros((1, 3))
    tau = m.inverse_dynamics(q, z, z)
    g = -m.gravity_W[2]
    # Hanging mass 2 kg at distance 1 m: gravity torque about the pin and weight on the vertical slider.
    assert tau[0, 2] == pytest.approx(2 * g * np.sin(0.2), rel=1e-12)
    assert tau[0, 1] == pytest.approx(2 * g, rel=1e-12)
    # Supporting the weight at the mass centre cancels everything.
    w = ExternalWrench("b", m.marker_positions(q)[:, 0], np.array([[0, 0, 2 * g]]), np.zeros((1, 3)))
    assert np.allclose(m.inverse_dynamics(q, z, z, [w]), 0, atol=1e-12)


def test_inverse_dynamics_frames_without_a_load_point_and_nan_components():
    # Frame by frame: a load whose point is NaN acts nowhere; NaN force or moment components count as 0.
    m = make()
    q = np.array([[0.3, 0.0, 0.2], [0.1, 0.0, -0.4], [0.0, 0.0, 0.5]])
    z = np.zeros_like(q)
    g = -m.gravity_W[2]
    p = m.marker_positions(q)[:, 0]
    p[1] = np.nan
    f = np.array([[np.nan, 0, 2 * g], [0, 0, 2 * g], [0, np.nan, 2 * g]])
    tau = m.inverse_dynamics(q, z, z, [ExternalWrench("b", p, f, np.array([[0, np.nan, 0], [0, 0, 0], [0, 0, 0]]))])
    free = m.inverse_dynamics(q, z, z)
    assert np.allclose(tau[[0, 2]], 0, atol=1e-12)  # supported at the mass centre
    assert np.array_equal(tau[1], free[1])  # no load point: gravity alone
    assert abs(free[1, 1]) > 1.0


def test_coupled_generalized_force_is_virtual_work_projection():
    m = make(coupled=True)
    q = np.array([[0.0, 0.5]])
    z = np.zeros((1, 2))
    tau = m.inverse_dynamics(q, z, z)
    g = -m.gravity_W[2]
    # Potential V = -m g (z_c - cos th) with z_c = 0.1 th^2 -> dV/dth = -m g (0.2 th - sin th) ... tau = dV/dth
    expected = 2 * g * (0.2 * 0.5) + 2 * g * np.sin(0.5)
    assert tau[0, 1] == pytest.approx(expected, rel=1e-12)


def test_threads_sharing_a_model_get_their_own_drake_state():
    """Two threads calling one model's Drake-backed methods at once (a Dask worker's threads, a user's pool) give each
    the numbers it gets alone: each thread has its own context (the constructing thread keeps the model's first)."""
    import sys
    import threading

    from gaitopt.model import load_model

    m = load_model("humanoid")
    rng = np.random.default_rng(0)
    T = 400
    qs = [m.default_q + rng.normal(0.0, 0.2, (T, m.nq)) for _ in range(2)]
    qd, qdd = rng.normal(0.0, 1.0, (T, m.nq)), rng.normal(0.0, 3.0, (T, m.nq))
    ref = [(m.inverse_dynamics(q, qd, qdd), m.com_position(q + 1e-3)) for q in qs]
    out = [None, None]

    def work(k):
        out[k] = (m.inverse_dynamics(qs[k], qd, qdd), m.com_position(qs[k] + 1e-3))

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-5)  # switch every 10 µs: between any two Drake calls
    try:
        for _ in range(2):
            m._memo.clear()
            threads = [threading.Thread(target=work, args=(k,)) for k in range(2)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            for k in range(2):
                np.testing.assert_array_equal(out[k][0], ref[k][0])
                np.testing.assert_array_equal(out[k][1], ref[k][1])
    finally:
        sys.setswitchinterval(interval)
    assert m.total_mass == pytest.approx(sum(m.body_inertia(b)[0] for b in m.body_names))
