"""Closed-form baseline II (thesis): D-H IK/FK, Newton-Euler vs Drake, 2D statics, ZMP, landmarks, regression."""

import numpy as np
import pytest

from gaitopt.baseline.thesis.joint_centres import harrington_hip_centres, joint_centres_from_markers
from gaitopt.baseline.thesis.newton_euler3d import (
    LinkInertia,
    dh_forward_kinematics,
    dh_transform,
    leg_dh_table,
    leg_inverse_kinematics,
    recursive_newton_euler,
)
from gaitopt.baseline.thesis.planar2d import cross2, differentiate, fourier_fit, newton_2d
from gaitopt.baseline.thesis.regression import fit_grf_regression, lasso_fit, ridge_fit
from gaitopt.baseline.thesis.segments import scaled_segments, thesis_segments
from gaitopt.baseline.thesis.zmp import PHASE_DOUBLE, com_zmp_grf, gait_phases, lagrangian_zmp_grf
from gaitopt.errors import MissingDataError
from gaitopt.frames import STANDARD_GRAVITY as G
from gaitopt.io.trial import Trial

L_T, L_S, L_F = 0.4418, 0.4033, 0.2035


def _random_q(rng, n, with_foot):
    q = np.zeros((n, 9 if with_foot else 7))
    q[:, :3] = rng.normal(size=(n, 3))
    q[:, 3] = rng.uniform(-np.pi, np.pi, n)
    q[:, 4] = rng.uniform(0.05, np.pi - 0.05, n)  # arccos range
    q[:, 5] = rng.uniform(-np.pi, np.pi, n)
    q[:, 6] = rng.uniform(-1.5, 1.5, n)  # arcsin range
    if with_foot:
        q[:, 7] = rng.uniform(-np.pi, np.pi, n)
        q[:, 8] = rng.uniform(-1.5, 1.5, n)
    return q


@pytest.mark.parametrize("with_foot", [False, True])
def test_closed_form_ik_inverts_dh_fk(with_foot):
    rng = np.random.default_rng(3)
    q = _random_q(rng, 200, with_foot)
    table = leg_dh_table(L_T, L_S, L_F if with_foot else None)
    p = dh_forward_kinematics(table, q)[:, :, :3, 3]
    # the three prismatic joints put the hip at (x_h, y_h, z_h) = (q1, q2, q0)
    assert np.allclose(p[:, 3], q[:, [1, 2, 0]], atol=1e-14)
    # eq. 3.24-3.26: the knee
    x_k = q[:, 1] - L_T * np.sin(q[:, 4]) * np.cos(q[:, 3])
    z_k = q[:, 0] - L_T * np.cos(q[:, 4])
    assert np.allclose(p[:, 6, 0], x_k, atol=1e-14) and np.allclose(p[:, 6, 2], z_k, atol=1e-14)
    qi = leg_inverse_kinematics(p[:, 3], p[:, 6], p[:, 7], p[:, 9] if with_foot else None, L_t=L_T, L_s=L_S, L_f=L_F if with_foot else None)
    d = np.angle(np.exp(1j * (qi - q)))
    assert np.max(np.abs(d)) < 1e-9


def test_dh_transform_matches_eq_3_21_composition():
    # T = Rz(phi) Tz(d) Tx(a) Rx(beta)
    phi, d, a, b = 0.3, 0.2, -0.1, 0.7
    Rz = np.eye(4)
    Rz[:2, :2] = [[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]]
    Rx = np.eye(4)
    Rx[1:3, 1:3] = [[np.cos(b), -np.sin(b)], [np.sin(b), np.cos(b)]]
    Tz, Tx = np.eye(4), np.eye(4)
    Tz[2, 3], Tx[0, 3] = d, a
    assert np.allclose(dh_transform(phi, d, a, b), Rz @ Tz @ Tx @ Rx, atol=1e-15)


def _drake_id(table, links, q, qd, qdd, f_B, p_load, g):
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.math import SpatialForce
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import FixedOffsetFrame, MultibodyForces, PrismaticJoint, RevoluteJoint, RotationalInertia, SpatialInertia

    plant = MultibodyPlant(0.0)
    parent = plant.world_frame()
    bodies = []
    for i, (j, L) in enumerate(zip(table, links)):
        X_MB = dh_transform(j.phi, j.d, j.a, j.beta)  # pose of body i in the joint's moving frame at q = 0
        r_i = np.array([j.a, j.d * np.sin(j.beta), j.d * np.cos(j.beta)])
        I = L.inertia
        M = SpatialInertia.MakeFromCentralInertia(L.mass_kg, L.r_com - r_i, RotationalInertia(I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]))
        b = plant.AddRigidBody(f"b{i}", M)
        X = RigidTransform(RotationMatrix(X_MB[:3, :3]), X_MB[:3, 3])
        fm = plant.AddFrame(FixedOffsetFrame(f"m{i}", b.body_frame(), X.inverse()))
        J = RevoluteJoint if j.kind == "R" else PrismaticJoint
        plant.AddJoint(J(f"j{i}", parent, fm, [0.0, 0.0, 1.0]))
        parent = b.body_frame()
        bodies.append(b)
    plant.mutable_gravity_field().set_gravity_vector(g)
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    out = []
    j = table[-1]
    r_n = np.array([j.a, j.d * np.sin(j.beta), j.d * np.cos(j.beta)])
    for t in range(len(q)):
        plant.SetPositions(ctx, q[t])
        plant.SetVelocities(ctx, qd[t])
        forces = MultibodyForces(plant)
        plant.CalcForceElementsContribution(ctx, forces)
        R_WB = bodies[-1].EvalPoseInWorld(ctx).rotation().matrix()
        bodies[-1].AddInForce(ctx, R_WB @ (p_load[t] - r_n), SpatialForce(np.zeros(3), f_B[t]), plant.world_frame(), forces)
        out.append(plant.CalcInverseDynamics(ctx, qdd[t], forces))
    return np.array(out)


@pytest.mark.parametrize("with_foot", [False, True])
def test_newton_euler_matches_drake_inverse_dynamics(with_foot):
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(11)
    table = leg_dh_table(L_T, L_S, L_F if with_foot else None)
    links = []
    for i in range(len(table)):  # every link massive, full inertia tensors: a stricter test than the thesis' rods
        m = rng.uniform(0.5, 5.0)
        a, b, c = rng.uniform(0.05, 0.5, 3)
        R = Rotation.random(random_state=i).as_matrix()
        I = R @ np.diag([m * (b * b + c * c), m * (a * a + c * c), m * (a * a + b * b)]) / 12 @ R.T
        links.append(LinkInertia(m, rng.normal(size=3) * 0.2, I))
    n = 6
    q = _random_q(rng, n, with_foot)
    qd, qdd = rng.normal(size=q.shape) * 3, rng.normal(size=q.shape) * 20
    f = rng.normal(size=(n, 3)) * 400
    p_load = rng.normal(size=(n, 3)) * 0.1
    g = np.array([0.0, -G, 0.0])
    tau = recursive_newton_euler(table, links, q, qd, qdd, f_load_B=f, p_load=p_load, gravity_B=g)
    ref = _drake_id(table, links, q, qd, qdd, f, p_load, g)
    assert np.max(np.abs(tau - ref)) < 1e-9


def test_2d_newton_zero_velocity_is_statics():
    rng = np.random.default_rng(5)
    T = 7
    q = np.column_stack([rng.normal(size=T), 0.9 + 0.1 * rng.normal(size=T), np.pi + rng.normal(size=(T, 3)) * 0.5])
    z = np.zeros_like(q)
    grf = np.column_stack([rng.normal(size=T) * 100, 500 + rng.normal(size=T) * 100])
    cop = np.column_stack([rng.normal(size=T) * 0.2, np.zeros(T)])
    L1, L2, r1, r2, r3 = 0.44, 0.40, 0.19, 0.17, 0.05
    m, I = (7.4, 3.4, 1.1), (0.1, 0.06, 0.01)
    tau, F, p_com = newton_2d(q, z, z, grf, cop, L1=L1, L2=L2, r1=r1, r2=r2, r3=r3, m=m, I=I)
    e = np.stack([-np.sin(q[:, 2:5]), np.cos(q[:, 2:5])], axis=-1)
    hip = q[:, :2]
    knee = hip + L1 * e[:, 0]
    ankle = knee + L2 * e[:, 1]
    com = [hip + r1 * e[:, 0], knee + r2 * e[:, 1], ankle + r3 * e[:, 2]]
    w = [np.column_stack([np.zeros(T), -mi * G * np.ones(T)]) for mi in m]
    # static equilibrium of the distal sub-chain about each joint: T_j + Σ r × F_ext = 0
    for j, (P, segs) in enumerate(((hip, (0, 1, 2)), (knee, (1, 2)), (ankle, (2,)))):
        ext = cross2(cop - P, grf) + sum(cross2(com[k] - P, w[k]) for k in segs)
        assert np.allclose(tau[:, j], -ext, atol=1e-9)
    assert np.allclose(F[:, 0], -(grf + sum(w)), atol=1e-9)


def test_fourier_derivatives_exact_for_window_periodic_signal():
    t = np.linspace(0.0, 1.2, 121)
    w = 2 * np.pi / 1.2
    y = 0.3 + 0.5 * t + np.sin(2 * w * t) - 0.2 * np.cos(5 * w * t)
    ys, yd, ydd = differentiate(t, y, method="fourier", max_frequency_hz=6.0)
    assert np.allclose(ys, y, atol=1e-10)
    assert np.allclose(yd, 0.5 + 2 * w * np.cos(2 * w * t) + 5 * w * 0.2 * np.sin(5 * w * t), atol=1e-8)
    assert np.allclose(ydd, -(2 * w) ** 2 * np.sin(2 * w * t) + (5 * w) ** 2 * 0.2 * np.cos(5 * w * t), atol=1e-6)
    assert fourier_fit(t, y, max_frequency_hz=6.0).n_harmonics == 7
    # the Butterworth path agrees away from the ends for a slow signal
    ys2, yd2, _ = differentiate(t, np.sin(w * t), method="butterworth", max_frequency_hz=6.0)
    assert np.allclose(yd2[20:-20], w * np.cos(w * t[20:-20]), atol=0.05 * w)


def test_com_zmp_total_force_equals_m_g_plus_com_acceleration():
    t = np.linspace(0.0, 2.0, 201)
    w = 2 * np.pi / 2.0
    com = np.column_stack([1.2 * t + 0.02 * np.sin(2 * w * t), 0.03 * np.sin(w * t), 0.95 + 0.02 * np.cos(2 * w * t)])
    feet = np.stack([np.column_stack([1.2 * t + 0.3, -0.1 + 0 * t, 0.05 + 0 * t]), np.column_stack([1.2 * t - 0.3, 0.1 + 0 * t, 0.05 + 0 * t])], axis=1)
    contact = np.zeros((len(t), 2), bool)
    contact[:80, 0] = True
    contact[60:150, 1] = True
    contact[130:, 0] = True
    m = 70.0
    est = com_zmp_grf(t, com, m, feet, contact)
    a = est.info["a_WCom"]
    stance = contact.any(axis=1)
    total = est.f_W.sum(axis=1)
    assert np.allclose(total[stance, 2], m * (G + a[stance, 2]), rtol=0, atol=1e-9)
    assert np.allclose(total[stance, 0], m * a[stance, 0], rtol=0, atol=1e-9)
    # and the acceleration is the CoM's (exact Fourier fit of a window-periodic trajectory)
    assert np.allclose(a[:, 2], -0.02 * (2 * w) ** 2 * np.cos(2 * w * t), atol=1e-6)
    # double stance: the ZMP (CoM projection) balances the vertical forces: Σ v_x F_z = 0
    ds = gait_phases(contact) == PHASE_DOUBLE
    v = feet[ds] - np.column_stack([com[ds, :2], np.zeros(ds.sum())])[:, None, :]
    assert np.allclose(np.sum(v[:, :, 0] * est.f_W[ds, :, 2], axis=1), 0.0, atol=1e-8)


class _JC:
    """Minimal JointCentres stand-in built from sagittal poses (for the 2D Lagrangian)."""

    def __init__(self, times, pts):
        from gaitopt.baseline.thesis.joint_centres import JointCentres

        names = tuple(pts)
        self.jc = JointCentres(times, names, np.stack([pts[n] for n in names], axis=1))


def test_lagrangian_standing_still_is_statics():
    """Zero velocity, double stance: the multipliers carry the weight and balance the moment about the ZMP."""
    T = 40
    t = np.linspace(0, 0.39, T)
    seg = thesis_segments()
    pts = {}
    for s, y in (("r", -0.1), ("l", 0.1)):
        dx = 0.15 if s == "r" else -0.12  # staggered stance: the two rollers at different heights
        ankle = np.array([dx, y, 0.08])
        pts[f"ankle_{s}"] = ankle
        pts[f"knee_{s}"] = ankle + [0.05, 0, seg.shank.length_m]
        pts[f"hip_{s}"] = pts[f"knee_{s}"] + [-0.05 - dx, 0, seg.thigh.length_m]
        pts[f"heel_{s}"] = ankle + [-0.06, 0, -0.06 + (0.02 if s == "r" else 0.0)]
        pts[f"forefoot_{s}"] = ankle + [0.15, 0, -0.06 + (0.0 if s == "r" else 0.03)]
    pts["trunk"] = 0.5 * (pts["hip_r"] + pts["hip_l"]) + [0, 0, 0.5]
    jc = _JC(t, {k: np.tile(v, (T, 1)) for k, v in pts.items()}).jc
    est = lagrangian_zmp_grf(jc, seg, np.ones((T, 2), bool), R_HW=np.eye(3))
    m_tot = seg.total_mass_kg
    assert np.allclose(est.f_W[:, :, 2].sum(axis=1), m_tot * G, rtol=1e-9)
    assert np.allclose(est.f_W[:, :, 0].sum(axis=1), 0.0, atol=1e-6)
    assert np.all(np.isfinite(est.info["cond"]))


def _trial(names, p):
    return Trial(np.arange(p.shape[0]) / 100.0, tuple(names), p, 100.0)


def test_landmarks_by_marker_set_and_missing_markers_named():
    rng = np.random.default_rng(0)
    thesis = ["SXS"] + [f"{s}_{c}" for s in "LR" for c in ("FTC", "FLE", "FME", "FAL", "TAM", "FCC", "FM2")]
    p = rng.normal(size=(5, len(thesis), 3))
    jc = joint_centres_from_markers(_trial(thesis, p))
    i = {n: k for k, n in enumerate(thesis)}
    assert np.allclose(jc["knee_r"], 0.5 * (p[:, i["R_FLE"]] + p[:, i["R_FME"]]))
    assert np.allclose(jc["ankle_l"], 0.5 * (p[:, i["L_FAL"]] + p[:, i["L_TAM"]]))
    assert np.allclose(jc["hip_r"], p[:, i["R_FTC"]]) and np.allclose(jc["trunk"], p[:, i["SXS"]])
    # walking2-style labels with a subject prefix and virtual joint centres
    w2 = ["S:RHJC", "S:RLFC", "S:RMFC", "S:RLMAL", "S:RMMAL", "S:RCAL", "S:RMT2", "S:RKJC"]
    p2 = rng.normal(size=(5, len(w2), 3))
    jc2 = joint_centres_from_markers(_trial(w2, p2), sides=("r",))
    assert np.allclose(jc2["knee_r"], 0.5 * (p2[:, 1] + p2[:, 2]))  # epicondyles preferred to the virtual KJC
    assert np.allclose(jc2["hip_r"], p2[:, 0]) and "RHJC" in jc2.sources["hip_r"]
    # no knee or ankle landmarks: the error names what was tried
    with pytest.raises(MissingDataError, match="knee_r.*RFLE"):
        joint_centres_from_markers(_trial(["RASI", "LASI", "RPSI", "LPSI", "RHEE", "RTOE"], rng.normal(size=(3, 6, 3))), sides=("r",))


def test_harrington_in_pelvis_frame():
    # pelvis frame = world axes: x anterior, z up(world) ... build ASIS along +Y/-Y (left/right) in a Z-up world
    RASI, LASI, PSIS = np.array([[0.0, -0.12, 1.0]]), np.array([[0.0, 0.12, 1.0]]), np.array([[-0.15, 0.0, 1.0]])
    r, l_ = harrington_hip_centres(RASI, LASI, PSIS)
    PW, PD = 240.0, 150.0
    # ISB pelvis: x anterior = world +X, y superior = world +Z, z right = world -Y
    exp_r = np.array([-0.24 * PD - 9.9, -(0.33 * PW + 7.3), -0.30 * PW - 10.9]) / 1000 + [0, 0, 1.0]
    assert np.allclose(r[0], exp_r, atol=1e-12)
    assert np.allclose(l_[0], exp_r * [1, -1, 1], atol=1e-12)


def test_ridge_and_lasso():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(200, 5))
    y = 3.0 + X @ np.array([1.0, -2.0, 0.0, 0.5, 0.0]) + 0.01 * rng.normal(size=200)
    c0, c = ridge_fit(X, y, 0.0)
    ls = np.linalg.lstsq(np.column_stack([np.ones(200), X]), y, rcond=None)[0]
    assert np.allclose([c0, *c], ls, atol=1e-10)
    # lasso on an orthogonal design is soft thresholding of the least-squares coefficients
    Q, _ = np.linalg.qr(rng.normal(size=(200, 5)))
    Q -= Q.mean(axis=0)
    Q, _ = np.linalg.qr(Q)
    Q -= Q.mean(axis=0)
    beta = np.array([2.0, -1.0, 0.3, 0.0, 0.05])
    yy = Q @ beta
    c0l, cl = lasso_fit(Q, yy, 0.4)
    b_ls = np.linalg.lstsq(Q, yy - yy.mean(), rcond=None)[0]
    G_ = np.diag(Q.T @ Q)
    soft = np.sign(Q.T @ (yy - yy.mean())) * np.maximum(np.abs(Q.T @ (yy - yy.mean())) - 0.2, 0) / G_
    assert np.allclose(cl, soft, atol=1e-6)
    assert cl[3] == 0.0 and abs(cl[4]) < abs(b_ls[4])
    m = fit_grf_regression(X, y, kind="lasso", groups=np.repeat([0, 1, 2, 3], 50))
    assert np.sqrt(np.mean((m.predict(X) - y) ** 2)) < 0.1


def test_scaled_segments_tables():
    w = scaled_segments(80.0, height_m=1.8)
    d = scaled_segments(80.0, height_m=1.8, table="deleva")
    assert w.total_mass_kg == pytest.approx(80.0) and d.total_mass_kg == pytest.approx(80.0)
    assert w.thigh.mass_kg == pytest.approx(8.0) and w.thigh.length_m == pytest.approx(0.245 * 1.8)
    assert thesis_segments().total_mass_kg == pytest.approx(73.94)
    with pytest.raises(ValueError, match="height_m"):
        scaled_segments(80.0)


def test_gait2392_markers_lack_thesis_landmarks(shared):
    from gaitopt.io import read_trc

    tr = read_trc(shared("opensim/gait2392_subject01/subject01_walk1.trc"))
    with pytest.raises(MissingDataError, match="knee_r"):
        joint_centres_from_markers(tr)


def test_ik_principal_branch_flips_near_straight_knee_continuous_does_not():
    t = np.linspace(0, 2, 201)
    q = np.zeros((len(t), 9))
    q[:, 1] = 1.2 * t
    q[:, 2] = 0.9
    q[:, 3] = 0.5 * np.pi + 0.4 * np.sin(3 * t)
    q[:, 4] = 0.5 * np.pi + 0.05 * np.sin(2 * t)
    q[:, 5] = 0.3 + 0.1 * np.sin(t)
    q[:, 6] = -0.5 * np.pi + 0.3 * np.sin(4 * t + 0.1)  # crosses the straight knee (θ4 = -π/2)
    q[:, 7] = -0.4 + 0.2 * np.sin(3 * t)
    q[:, 8] = 0.1 * np.sin(5 * t)
    table = leg_dh_table(L_T, L_S, L_F)
    p = dh_forward_kinematics(table, q)[:, :, :3, 3]
    kw = dict(L_t=L_T, L_s=L_S, L_f=L_F)
    qp = leg_inverse_kinematics(p[:, 3], p[:, 6], p[:, 7], p[:, 9], **kw)
    qc = leg_inverse_kinematics(p[:, 3], p[:, 6], p[:, 7], p[:, 9], branch="continuous", **kw)
    for qi in (qp, qc):  # both reproduce the landmarks
        pi = dh_forward_kinematics(table, qi)[:, :, :3, 3]
        assert np.allclose(pi[:, [6, 7, 9]], p[:, [6, 7, 9]], atol=1e-9)
    jump = lambda a: np.max(np.abs(np.angle(np.exp(1j * np.diff(a[:, 3:], axis=0)))))  # noqa: E731
    assert jump(qp) > 1.0
    assert jump(qc) < 0.2
    assert np.allclose(np.angle(np.exp(1j * (qc - q))), 0, atol=1e-9)


def test_contacts_from_events():
    from gaitopt.baseline.thesis.zmp import contacts_from_events
    from gaitopt.io.trial import Event

    t = np.arange(0, 2.0, 0.01)
    ev = [Event(0.5, "R", "foot_off"), Event(1.0, "R", "foot_strike"), Event(0.2, "L", "foot_strike"), Event(1.2, "L", "foot_off")]
    c = contacts_from_events(t, ev)
    assert c[t < 0.495, 0].all() and not c[(t > 0.505) & (t < 0.995), 0].any() and c[t > 1.005, 0].all()
    assert not c[t < 0.195, 1].any() and c[(t > 0.205) & (t < 1.195), 1].all() and not c[t > 1.205, 1].any()
    assert gait_phases(c)[int(0.3 / 0.01)] == PHASE_DOUBLE
    with pytest.raises(MissingDataError, match="side R"):
        contacts_from_events(t, ev[2:])


def test_public_names_are_documented():
    import inspect

    from gaitopt.baseline.thesis import joint_centres, newton_euler3d, planar2d, regression, segments, zmp

    for mod in (joint_centres, newton_euler3d, planar2d, regression, segments, zmp):
        for name in mod.__all__:
            obj = getattr(mod, name)
            if inspect.isfunction(obj) or inspect.isclass(obj):
                doc = inspect.getdoc(obj) or ""
                assert doc, f"{mod.__name__}.{name} has no docstring"
                if inspect.isfunction(obj) and inspect.signature(obj).parameters:
                    assert "Parameters" in doc and "Returns" in doc, f"{mod.__name__}.{name}: numpydoc Parameters/Returns missing"


def test_lagrangian_multipliers_carry_the_total_momentum_rate():
    """Moving body: Σλ_t = Σ m_i ẍ_i and Σλ_n = Σ m_i (ÿ_i + g), with CoMs of eq. 3.73-3.84 recomputed here."""
    T = 120
    t = np.linspace(0, 1.19, T)
    w = 2 * np.pi / 1.19
    seg = thesis_segments()
    pts = {}
    for s, y, ph in (("r", -0.1, 0.0), ("l", 0.1, np.pi)):
        hip = np.column_stack([1.1 * t, np.full(T, y), 0.92 + 0.02 * np.sin(2 * w * t)])
        a1 = 0.3 * np.sin(w * t + ph)
        a2 = a1 - 0.3 * (1 + np.sin(w * t + ph + 1.0))
        knee = hip + seg.thigh.length_m * np.column_stack([np.sin(a1), 0 * t, -np.cos(a1)])
        ankle = knee + seg.shank.length_m * np.column_stack([np.sin(a2), 0 * t, -np.cos(a2)])
        pts.update({f"hip_{s}": hip, f"knee_{s}": knee, f"ankle_{s}": ankle,
                    f"heel_{s}": ankle + [-0.05, 0, -0.06], f"forefoot_{s}": ankle + [0.15, 0, -0.05]})
    pts["trunk"] = 0.5 * (pts["hip_r"] + pts["hip_l"]) + np.column_stack([0.05 * np.sin(w * t), 0 * t, 0.5 + 0 * t])
    contact = np.zeros((T, 2), bool)
    contact[:70, 0] = True
    contact[50:, 1] = True
    jc = _JC(t, pts).jc
    est = lagrangian_zmp_grf(jc, seg, contact, R_HW=np.eye(3))
    q, qd, qdd = est.info["q"], est.info["qd"], est.info["qdd"]
    tr, th, sh = seg.trunk, seg.thigh, seg.shank
    E = lambda k: np.exp(1j * q[:, k])  # noqa: E731
    A = lambda k, off=0.0: (1j * qdd[:, k] - qd[:, k] ** 2) * np.exp(1j * (q[:, k] + off))  # noqa: E731
    a = {1: qdd[:, 0] + 1j * qdd[:, 1]}
    for side, (kt, ks, kf, off, R) in {"r": (3, 5, 7, -tr.hip_offset_r, tr.hip_distance_r), "l": (4, 6, 8, tr.hip_offset_l, tr.hip_distance_l)}.items():
        base = a[1] + R * A(2, off)
        a[f"th{side}"] = base + th.com_m * A(kt)
        a[f"sh{side}"] = base + th.length_m * A(kt) + sh.com_m * A(ks)
        a[f"ft{side}"] = base + th.length_m * A(kt) + sh.length_m * A(ks) + seg.foot_ankle_to_com_m * A(kf)
    del E
    m = {1: tr.mass_kg, "thr": th.mass_kg, "thl": th.mass_kg, "shr": sh.mass_kg, "shl": sh.mass_kg, "ftr": seg.foot.mass_kg, "ftl": seg.foot.mass_kg}
    P = sum(m[k] * a[k] for k in m)
    stance = contact.any(axis=1)
    F = est.f_W.sum(axis=1)
    assert np.allclose(F[stance, 0], P.real[stance], atol=1e-8)
    assert np.allclose(F[stance, 2], P.imag[stance] + sum(m.values()) * G, atol=1e-8)
    assert np.all(est.info["cond"][stance] > 1) and np.all(np.isnan(est.info["cond"][~stance]))
