"""Inverse-dynamics stage: Drake ID vs independent Newton-Euler, residual wrench, static stance, OpenSim agreement."""

from __future__ import annotations

import numpy as np
import pytest

from _cli import the_error_line
from gaitopt.dynamics import JointLoads, inverse_dynamics, residual_summary
from gaitopt.grf.types import ContactLoads
from gaitopt.kinematics.types import Kinematics
from gaitopt.model.model import Coordinate, ExternalWrench, Model

G = 9.81

# ----------------------------------------------------------------------------- model builders


def _inertial(m, c=(0, 0, 0), I=(0, 0, 0)):
    return (
        f"<inertial><pose>{c[0]} {c[1]} {c[2]} 0 0 0</pose><mass>{m}</mass><inertia><ixx>{I[0]}</ixx><iyy>{I[1]}</iyy>"
        f"<izz>{I[2]}</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>"
    )


def _link(name, pose=(0, 0, 0), **inertial):
    return f'<link name="{name}"><pose>{pose[0]} {pose[1]} {pose[2]} 0 0 0</pose>{_inertial(**inertial) if inertial else _inertial(0)}</link>'


def _joint(name, kind, parent, child, axis):
    lim = "<limit><lower>-1e9</lower><upper>1e9</upper></limit>"
    return f'<joint name="{name}" type="{kind}"><parent>{parent}</parent><child>{child}</child><axis><xyz>{axis}</xyz>{lim}</axis></joint>'


def _build(links, joints, coords, floating):
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    sdf = '<?xml version="1.0"?><sdf version="1.9"><model name="m">' + "".join(links) + "".join(joints) + "</model></sdf>"
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(sdf, "sdf")
    plant.mutable_gravity_field().set_gravity_vector([0, 0, -G])
    plant.Finalize()
    return Model(plant, coordinates=[Coordinate(n, j, u) for n, j, u in coords], floating_coordinates=floating, name="test")


# Planar chain: floating base (x, z, pitch) + hip + knee, all pitch about +y.
MB, MT, MS = 10.0, 7.0, 3.5
CB, CT, CS = np.array([0.02, 0, 0.1]), np.array([0.01, 0, -0.18]), np.array([-0.01, 0, -0.2])
IB, IT, IS = (0.3, 0.25, 0.2), (0.12, 0.11, 0.03), (0.05, 0.045, 0.01)
D_HIP = np.array([0.0, 0.0, -0.1])
L_THIGH = np.array([0.0, 0.0, -0.42])


def planar_model():
    hip, knee = D_HIP, D_HIP + L_THIGH
    links = [
        _link("ax"), _link("az"),
        _link("base", m=MB, c=CB, I=IB),
        _link("thigh", hip, m=MT, c=CT, I=IT),
        _link("shank", knee, m=MS, c=CS, I=IS),
    ]
    joints = [
        _joint("jx", "prismatic", "world", "ax", "1 0 0"),
        _joint("jz", "prismatic", "ax", "az", "0 0 1"),
        _joint("jp", "revolute", "az", "base", "0 1 0"),
        _joint("jh", "revolute", "base", "thigh", "0 1 0"),
        _joint("jk", "revolute", "thigh", "shank", "0 1 0"),
    ]
    coords = [("x", "jx", "m"), ("z", "jz", "m"), ("pitch", "jp", "rad"), ("hip", "jh", "rad"), ("knee", "jk", "rad")]
    return _build(links, joints, coords, ())


def Ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def planar_newton_euler(q, qd, qdd, f_ext, p_ext):
    """Independent recursive Newton-Euler for the planar chain (external force on the shank at p_ext)."""
    x, z, pb, ph, pk = q
    y = np.array([0.0, 1.0, 0.0])
    g = np.array([0, 0, -G])
    phis = np.cumsum([pb, ph, pk])
    phid = np.cumsum(qd[2:])
    phidd = np.cumsum(qdd[2:])
    R = [Ry(p) for p in phis]
    w = [d * y for d in phid]
    al = [d * y for d in phidd]

    def acc(a0, i, r):  # acceleration of a point at r (world) from joint point on link i
        return a0 + np.cross(al[i], r) + np.cross(w[i], np.cross(w[i], r))

    p_b = np.array([x, 0, z])
    a_b = np.array([qdd[0], 0, qdd[1]])
    r_h = R[0] @ D_HIP
    p_h, a_h = p_b + r_h, acc(a_b, 0, r_h)
    r_k = R[1] @ L_THIGH
    p_k, a_k = p_h + r_k, acc(a_h, 1, r_k)
    rc = [R[0] @ CB, R[1] @ CT, R[2] @ CS]
    ac = [acc(a_b, 0, rc[0]), acc(a_h, 1, rc[1]), acc(a_k, 2, rc[2])]
    m = [MB, MT, MS]
    Iy = [IB[1], IT[1], IS[1]]
    # shank
    Fs = m[2] * (ac[2] - g) - f_ext
    Ms = Iy[2] * al[2] + np.cross(rc[2], m[2] * (ac[2] - g)) - np.cross(p_ext - p_k, f_ext)
    Ft = m[1] * (ac[1] - g) + Fs
    Mt = Iy[1] * al[1] + np.cross(rc[1], m[1] * (ac[1] - g)) + np.cross(p_k - p_h, Fs) + Ms
    Fb = m[0] * (ac[0] - g) + Ft
    Mb = Iy[0] * al[0] + np.cross(rc[0], m[0] * (ac[0] - g)) + np.cross(p_h - p_b, Ft) + Mt
    return np.array([Fb[0], Fb[2], Mb @ y, Mt @ y, Ms @ y]), p_k + R[2] @ np.array([0.05, 0, -0.43])


def motion(times, n, seed):
    rng = np.random.default_rng(seed)
    A, w, ph = rng.uniform(0.2, 0.8, n), rng.uniform(2, 9, n), rng.uniform(0, 6, n)
    t = times[:, None]
    return A * np.sin(w * t + ph), A * w * np.cos(w * t + ph), -A * w**2 * np.sin(w * t + ph)


def kinematics(model, times, q, qd, qdd):
    return Kinematics(times=times, coordinate_names=model.coordinate_names, q=q, qd=qd, qdd=qdd, derivative_method="analytic")


# ----------------------------------------------------------------------------- tests


def test_drake_id_matches_independent_newton_euler_planar_chain():
    model = planar_model()
    times = np.linspace(0, 1, 7)
    q, qd, qdd = motion(times, 5, 1)
    f_ext = np.array([40.0, 0.0, 300.0])
    tau_ne, p_ext = [], []
    for t in range(len(times)):
        # the application point: a point fixed on the shank, as a foot contact
        _, pe = planar_newton_euler(q[t], qd[t], qdd[t], np.zeros(3), np.zeros(3))
        tn, _ = planar_newton_euler(q[t], qd[t], qdd[t], f_ext, pe)
        tau_ne.append(tn)
        p_ext.append(pe)
    tau_ne, p_ext = np.array(tau_ne), np.array(p_ext)
    w = ExternalWrench("shank", p_ext, np.tile(f_ext, (len(times), 1)), np.zeros((len(times), 3)))
    out = inverse_dynamics(model, kinematics(model, times, q, qd, qdd), [w])
    assert isinstance(out, JointLoads)
    scale = np.max(np.abs(tau_ne))
    assert np.max(np.abs(out.tau - tau_ne)) <= 1e-9 * scale
    assert np.allclose(out.tau_per_kg, out.tau / (MB + MT + MS), rtol=1e-14)
    assert np.allclose(out.power, out.tau * qd, rtol=1e-14)
    # without a floating base there are no residuals, and they are not pretended to be zero
    assert np.all(np.isnan(out.residual_force_W)) and out.info["residuals"] is None


# OpenSim-like pelvis: translations along world axes, then body-fixed rotations Z, X, Y.
MP, CP, IP = 11.0, np.array([-0.05, 0.01, 0.08]), (0.10, 0.09, 0.08)


def pelvis_model(legs=()):
    """Pelvis on an OpenSim-like 6-DoF chain, with optional legs ("r" at y=-0.09, "l" at y=+0.09) and foot contacts."""
    from gaitopt.model.model import ContactSpec

    links = [_link(n) for n in ("t1", "t2", "t3", "r1", "r2")] + [_link("pelvis", m=MP, c=CP, I=IP)]
    joints = [
        _joint("jtx", "prismatic", "world", "t1", "1 0 0"),
        _joint("jty", "prismatic", "t1", "t2", "0 1 0"),
        _joint("jtz", "prismatic", "t2", "t3", "0 0 1"),
        _joint("jrz", "revolute", "t3", "r1", "0 0 1"),
        _joint("jrx", "revolute", "r1", "r2", "1 0 0"),
        _joint("jry", "revolute", "r2", "pelvis", "0 1 0"),
    ]
    coords = [("pelvis_tx", "jtx", "m"), ("pelvis_ty", "jty", "m"), ("pelvis_tz", "jtz", "m"),
              ("pelvis_tilt", "jrz", "rad"), ("pelvis_list", "jrx", "rad"), ("pelvis_rotation", "jry", "rad")]
    contacts = []
    for s in legs:
        y = -0.09 if s == "r" else 0.09
        hip, knee, ankle = np.array([0, y, -0.05]), np.array([0, y, -0.47]), np.array([0, y, -0.88])
        links += [_link(f"femur_{s}", hip, m=8.0, c=(0, 0, -0.17), I=(0.1, 0.1, 0.02)),
                  _link(f"tibia_{s}", knee, m=3.2, c=(0, 0, -0.18), I=(0.04, 0.04, 0.005)),
                  _link(f"foot_{s}", ankle, m=1.1, c=(0.06, 0, -0.03), I=(0.002, 0.005, 0.005))]
        joints += [_joint(f"jhip_{s}", "revolute", "pelvis", f"femur_{s}", "0 1 0"),
                   _joint(f"jknee_{s}", "revolute", f"femur_{s}", f"tibia_{s}", "0 1 0"),
                   _joint(f"jankle_{s}", "revolute", f"tibia_{s}", f"foot_{s}", "0 1 0")]
        coords += [(f"hip_flexion_{s}", f"jhip_{s}", "rad"), (f"knee_angle_{s}", f"jknee_{s}", "rad"), (f"ankle_angle_{s}", f"jankle_{s}", "rad")]
        contacts.append(ContactSpec(s, f"foot_{s}", ("heel", "toe"), (f"foot_{s}", f"foot_{s}"), np.array([[-0.05, 0, -0.06], [0.15, 0, -0.06]])))
    model = _build(links, joints, coords, [c[0] for c in coords[:6]])
    if contacts:
        model = Model(model.plant, coordinates=model.coordinates, contacts=contacts, floating_coordinates=model.floating_coordinates, name="test")
    return model


def test_residual_wrench_equals_newton_euler_of_the_pelvis():
    model = pelvis_model()
    times = np.linspace(0, 0.6, 5)
    q, qd, qdd = motion(times, 6, 3)
    f_ext = np.array([30.0, -20.0, 250.0])
    p_ext = np.array([0.3, 0.1, 0.0])
    tau_ext = np.array([0.0, 0.0, 2.5])
    w = ExternalWrench("pelvis", np.tile(p_ext, (5, 1)), np.tile(f_ext, (5, 1)), np.tile(tau_ext, (5, 1)))
    out = inverse_dynamics(model, kinematics(model, times, q, qd, qdd), [w])
    g = np.array([0, 0, -G])
    ez, ex, ey = np.eye(3)[2], np.eye(3)[0], np.eye(3)[1]
    for t in range(len(times)):
        tx, ty, tz, a, b, c = q[t]
        ad, bd, cd = qd[t, 3:]
        add, bdd, cdd = qdd[t, 3:]
        R = Rz(a) @ Rx(b) @ Ry(c)
        u2, u3 = Rz(a) @ ex, Rz(a) @ Rx(b) @ ey
        om = ad * ez + bd * u2 + cd * u3
        al = add * ez + bdd * u2 + bd * np.cross(ad * ez, u2) + cdd * u3 + cd * np.cross(ad * ez + bd * u2, u3)
        r = R @ CP
        a_c = qdd[t, :3] + np.cross(al, r) + np.cross(om, np.cross(om, r))
        I_W = R @ np.diag(IP) @ R.T
        p_o = np.array([tx, ty, tz])
        F = MP * (a_c - g) - f_ext
        M = I_W @ al + np.cross(om, I_W @ om) + np.cross(r, MP * (a_c - g)) - np.cross(p_ext - p_o, f_ext) - tau_ext
        assert np.allclose(out.residual_force_W[t], F, atol=1e-9 * np.abs(F).max())
        assert np.allclose(out.residual_moment_W[t], M, atol=1e-9 * np.abs(M).max())
        # OpenSim's columns: translations are ground-axis forces, rotations are axis projections of M
        cols = out.info["residual_columns"]
        assert np.allclose([cols["pelvis_tx_force"][t], cols["pelvis_ty_force"][t], cols["pelvis_tz_force"][t]], F, atol=1e-9 * np.abs(F).max())
        assert np.allclose([cols["pelvis_tilt_moment"][t], cols["pelvis_list_moment"][t], cols["pelvis_rotation_moment"][t]],
                           [M @ ez, M @ u2, M @ u3], atol=1e-9 * np.abs(M).max())


def test_static_stance_body_weight_under_com_gives_zero_residuals_and_ankle_moment():
    model = pelvis_model(legs=("r",))
    q = np.array([[0.2, -0.05, 0.93, 0.15, 0.05, -0.1, 0.3, -0.4, 0.12]])
    z = np.zeros_like(q)
    kin = kinematics(model, np.array([0.0]), q, z, z)
    p_com = model.com_position(q)[0]
    mg = model.total_mass * G
    cop = np.array([[[p_com[0], p_com[1], 0.0]]])
    loads = ContactLoads(times=np.array([0.0]), sides=("r",), bodies=("foot_r",), f_W=np.array([[[0, 0, mg]]]),
                         p_WCp=cop, free_moment=np.zeros((1, 1)), in_contact=np.ones((1, 1), bool), source="measured")
    out = inverse_dynamics(model, kin, loads)
    assert np.allclose(out.residual_force_W, 0, atol=1e-9 * mg)
    assert np.allclose(out.residual_moment_W, 0, atol=1e-9 * mg)
    # independent statics of the foot: tau_ankle = -axis . [(p_cop - p_ankle) x F + (p_cfoot - p_ankle) x m_f g]
    tx, ty, tz, a, b, c, h, k, an = q[0]
    Rp = Rz(a) @ Rx(b) @ Ry(c)
    p_hip = np.array([tx, ty, tz]) + Rp @ np.array([0, -0.09, -0.05])
    p_knee = p_hip + Rp @ Ry(h) @ np.array([0, 0, -0.42])
    p_ankle = p_knee + Rp @ Ry(h + k) @ np.array([0, 0, -0.41])
    p_cf = p_ankle + Rp @ Ry(h + k + an) @ np.array([0.06, 0, -0.03])
    axis = Rp @ np.array([0, 1, 0])
    expected = -axis @ (np.cross(cop[0, 0] - p_ankle, [0, 0, mg]) + np.cross(p_cf - p_ankle, [0, 0, -1.1 * G]))
    i = model.coordinate_index("ankle_angle_r")
    assert out.tau[0, i] == pytest.approx(expected, rel=1e-9)
    assert abs(expected) > 1.0  # the test would catch a zero ankle moment
    s = out.info["residuals"]
    assert s["hicks2015"]["met"] is True and s["force"]["peak"] < 1e-6


def test_contact_loads_are_resampled_to_kinematics_times():
    model = pelvis_model(legs=("r",))
    times = np.linspace(0, 0.2, 5)
    q = np.tile([0.0, 0.0, 0.93, 0, 0, 0, 0.1, -0.2, 0.1], (5, 1))
    z = np.zeros_like(q)
    lt = np.linspace(0, 0.2, 41)
    f = np.zeros((41, 1, 3))
    f[:, 0, 2] = 500 + 100 * lt  # linear in time: interpolation is exact
    p = np.tile([0.1, -0.09, 0.0], (41, 1, 1)).astype(float)
    contact = np.ones((41, 1), bool)
    contact[:4] = False
    p[:4] = np.nan
    f[:4] = 0
    loads = ContactLoads(times=lt, sides=("r",), bodies=("foot_r",), f_W=f, p_WCp=p, free_moment=np.zeros((41, 1)), in_contact=contact, source="measured")
    out = inverse_dynamics(model, kinematics(model, times, q, z, z), loads)
    ref = inverse_dynamics(model, kinematics(model, times, q, z, z), [
        ExternalWrench("foot_r", np.where(times[:, None] > 0.03, [0.1, -0.09, 0.0], np.nan), np.c_[0 * times, 0 * times, np.where(times > 0.03, 500 + 100 * times, 0)], np.zeros((5, 3)))])
    assert np.allclose(out.tau, ref.tau, atol=1e-9)
    assert out.loads_source == "measured"


def test_residual_summary_hicks_limits():
    F = np.zeros((4, 3))
    F[:, 2] = [10, 20, 30, 40]
    M = np.zeros((4, 3))
    M[:, 0] = 5.0
    s = residual_summary(F, M, body_weight_n=700.0, peak_external_force_n=1000.0, com_height_m=1.0)
    assert s["force"]["peak"] == pytest.approx(40.0) and s["force"]["rms"] == pytest.approx(np.sqrt(750.0))
    assert s["force"]["peak_percent_bw"] == pytest.approx(100 * 40 / 700)
    h = s["hicks2015"]
    assert h["force_limit_n"] == pytest.approx(50.0) and h["moment_limit_nm"] == pytest.approx(10.0)
    assert h["met"] is True
    s2 = residual_summary(F * 1.5, M, body_weight_n=700.0, peak_external_force_n=1000.0, com_height_m=1.0)
    assert s2["hicks2015"]["force_peak_ok"] is False and s2["hicks2015"]["force_rms_ok"] is True and s2["hicks2015"]["met"] is False


def test_plates_are_assigned_to_the_nearest_foot():
    from gaitopt.grf import loads_from_plates
    from gaitopt.io.trial import ForcePlate

    model = pelvis_model(legs=("r", "l"))
    T = 7
    times = np.linspace(0, 0.6, T)
    q = np.zeros((T, model.nq))
    q[:, 2] = 0.94
    feet = model.contact_positions(q)

    def plate(index, side, frames):
        f = np.zeros((T, 3))
        f[frames, 2] = 400.0
        f[frames, 0] = 25.0
        p = np.full((T, 3), np.nan)
        p[frames] = feet[side][frames].mean(axis=1) * [1, 1, 0]
        tz = np.zeros(T)
        tz[frames] = 1.5
        return ForcePlate(index=index, plate_type=2, rate_hz=10.0, times=times, f_W=f, p_WCp=p, free_moment=tz, corners_W=np.full((4, 3), np.nan),
                          f_W_resampled=f, p_WCp_resampled=p, free_moment_resampled=tz)

    # plate 1 under the left foot early, plate 2 under the right foot late, double stance in the middle
    loads = loads_from_plates(model, q, times, [plate(1, "l", slice(0, 5)), plate(2, "r", slice(3, 7))])
    rep = {(a["plate"], a["side"]) for a in loads.info["assignment"]}
    assert rep == {(1, "l"), (2, "r")}
    r, l = loads.sides.index("r"), loads.sides.index("l")
    assert loads.in_contact[:, l].tolist() == [True] * 5 + [False] * 2
    assert loads.in_contact[:, r].tolist() == [False] * 3 + [True] * 4
    assert np.allclose(loads.f_W[4, r], [25, 0, 400]) and np.allclose(loads.f_W[4, l], [25, 0, 400])
    assert np.allclose(loads.p_WCp[4, l, :2], feet["l"][4].mean(axis=0)[:2], atol=1e-12)
    assert np.allclose(loads.free_moment[4], 1.5, atol=1e-12)
    out = inverse_dynamics(model, kinematics(model, times, q, 0 * q, 0 * q), loads)
    assert out.info["plate_assignment"] == loads.info["assignment"]


def test_external_loads_xml_and_mot_sampled_and_rotated_to_world(tmp_path):
    from gaitopt.dynamics import external_wrenches
    from gaitopt.frames import R_WO
    from gaitopt.io.opensim import ExternalForceSpec, write_external_loads, write_storage

    model = pelvis_model(legs=("r",))
    ts = np.linspace(0, 1, 11)
    labels = ["F_vx", "F_vy", "F_vz", "F_px", "F_py", "F_pz", "T_x", "T_y", "T_z", "B_px", "B_py", "B_pz"]
    data = np.column_stack([10 + 5 * ts, 700 + 0 * ts, -3 * ts, 0.2 + 0.1 * ts, 0 * ts, 0.05 + 0 * ts, 0 * ts, 2 * ts, 0 * ts,
                            0.1 + 0 * ts, 0 * ts, -0.06 + 0 * ts])
    write_storage(tmp_path / "grf.mot", ts, labels, data, in_degrees=False)
    specs = [ExternalForceSpec("g", "foot_r", "ground", "ground", "F_v", "F_p", "T_"),
             ExternalForceSpec("b", "foot_r", "ground", "foot_r", "F_v", "B_p", "")]
    write_external_loads(tmp_path / "loads.xml", specs, data_file="grf.mot")
    t = np.array([0.25, 0.5, 0.73])
    q = np.zeros((3, model.nq))
    q[:, 2] = 0.9
    q[:, model.coordinate_index("ankle_angle_r")] = [0.1, 0.2, 0.3]
    w = external_wrenches(tmp_path / "loads.xml", t, model=model, q=q)
    f_O = np.column_stack([10 + 5 * t, 700 + 0 * t, -3 * t])
    assert np.allclose(w[0].f_P_W, f_O @ R_WO.T, atol=1e-9)  # linear data: the natural spline is exact
    assert np.allclose(w[0].p_WP, np.column_stack([0.2 + 0.1 * t, 0 * t, 0.05 + 0 * t]) @ R_WO.T, atol=1e-9)
    assert np.allclose(w[0].tau_W, np.column_stack([0 * t, 2 * t, 0 * t]) @ R_WO.T, atol=1e-9)
    # point fixed on the foot: world position by forward kinematics
    p_ref = model.points_positions(q, ["foot_r"], np.array([[0.1, 0.0, -0.06]]))[:, 0]
    assert np.allclose(w[1].p_WP, p_ref, atol=1e-12) and np.allclose(w[1].tau_W, 0)


def test_id_storage_has_opensim_header_and_columns(tmp_path):
    from gaitopt.dynamics import write_id_storage
    from gaitopt.io.opensim import read_storage

    model = pelvis_model(legs=("r",))
    times = np.linspace(0, 0.3, 4)
    q, qd, qdd = motion(times, model.nq, 5)
    q[:, 2] += 0.9
    out = inverse_dynamics(model, kinematics(model, times, q, qd, qdd))
    path = write_id_storage(tmp_path / "id.sto", out, model.coordinate_units)
    lines = path.read_text().splitlines()
    assert lines[:6] == ["Inverse Dynamics Generalized Forces", "version=1", "nRows=4", f"nColumns={model.nq + 1}", "inDegrees=no", "endheader"]
    st = read_storage(path)
    assert st.labels[:4] == ("pelvis_tx_force", "pelvis_ty_force", "pelvis_tz_force", "pelvis_tilt_moment")
    assert "knee_angle_r_moment" in st.labels
    assert np.array_equal(st.data, out.tau) and np.array_equal(st.times, times)
    # without external loads the residuals carry the whole dynamics: the vertical residual holds the weight
    assert np.all(out.residual_force_W[:, 2] > 0) and out.info["residuals"]["hicks2015"]["met"] is None


# ----------------------------------------------------------------------------- OpenSim agreement (shared data)

SUBJ = "opensim/gait2392_subject01/"
# OpenSim writes its .sto with 8 decimals: rounding alone gives an RMS difference of 1e-8/sqrt(12) = 2.9e-9 N·m
# (N for the pelvis forces).  Measured through the setup route: at most 3.3e-9 N·m (4.6e-11 N·m/kg, mtp_angle_r),
# pelvis 2.9e-9 N / 3.0e-9 N·m.  Tolerance 10x that rounding floor: anything the implementation gets wrong fails.
ID_ROUNDING_TOL = 3e-8  # N·m or N, RMS over the 76 frames
# Coordinates no foot load reaches (distal to the calcaneus, or the trunk above the pelvis): the loads route
# changes nothing there.
LOAD_FREE = ("mtp_angle", "lumbar_")


def _agreement(tmp_dir, ref):
    from gaitopt.io.opensim import read_storage

    got = read_storage(next(p for p in tmp_dir.iterdir() if p.name.endswith(".sto") and "per_kg" not in p.name
                            and "power" not in p.name and "residual" not in p.name))
    assert np.allclose(got.times, ref.times, atol=5e-6), "frames must be OpenSim's (resampled, time range)"
    assert set(ref.labels) <= set(got.labels)
    per = {}
    for lab in ref.labels:
        per[lab] = float(np.sqrt(np.mean((got.column(lab) - ref.column(lab)) ** 2)))
    return got, per


@pytest.fixture(scope="module")
def subject01(shared):
    from gaitopt.io.opensim import read_storage

    return {
        "setup": shared(SUBJ + "subject01_Setup_InverseDynamics.xml"),
        "ik": shared(SUBJ + "reference_opensim46/subject01_walk1_ik.mot"),
        "model": shared(SUBJ + "subject01_simbody.osim"),
        "grf": shared(SUBJ + "subject01_walk1_grf.mot"),
        "ref": read_storage(shared(SUBJ + "reference_opensim46/subject01_walk1_id.sto")),
    }


def test_cli_setup_matches_opensim_reference(subject01, tmp_path, capsys):
    from gaitopt.cli import main

    assert main(["id", "--setup", str(subject01["setup"]), "--coordinates", str(subject01["ik"]), "--out", str(tmp_path)]) == 0
    assert "Hicks" in capsys.readouterr().out
    got, per = _agreement(tmp_path, subject01["ref"])
    assert len(per) == 23  # every coordinate, pelvis residuals included
    bad = {lab: r for lab, r in per.items() if not r <= ID_ROUNDING_TOL}
    assert not bad, f"RMS difference from OpenSim above {ID_ROUNDING_TOL:g} (N·m or N): {bad}"


def test_cli_grf_mot_assigns_plates_like_the_external_loads_file(subject01, tmp_path):
    import json

    from gaitopt.cli import main
    from gaitopt.model import load_model

    argv = ["id", "--model", str(subject01["model"]), "--coordinates", str(subject01["ik"]), "--grf", str(subject01["grf"]),
            "--lowpass", "6", "--time-range", "0.4", "1.6", "--out", str(tmp_path), "--name", "walk1"]
    assert main(argv) == 0
    summary = json.loads((tmp_path / "walk1_id_summary.json").read_text())
    # the xml applies plate 1 (ground_*) to calcn_r and plate 2 (1_ground_*) to calcn_l
    assert {(a["plate"], a["body"]) for a in summary["plate_assignment"]} == {(1, "calcn_r"), (2, "calcn_l")}
    mass = load_model(str(subject01["model"])).total_mass
    _, per = _agreement(tmp_path, subject01["ref"])
    # Thresholded plates and the vertical free moment only: close to, not equal to, OpenSim's raw loads.
    # Measured: joints at most 0.0133 N·m/kg (hip_flexion_l), pelvis residuals at most 2.6 N (ty) and 1.05 N·m (tilt).
    for lab, r in per.items():
        if lab.startswith(LOAD_FREE):
            assert r <= ID_ROUNDING_TOL, f"{lab}: no foot load reaches it, yet RMS difference {r:.3g}"
        elif lab.startswith("pelvis") and lab.endswith("_force"):
            assert r <= 4.0, f"{lab}: RMS difference {r:.2f} N"
        elif lab.startswith("pelvis"):
            assert r <= 1.5, f"{lab}: RMS difference {r:.2f} N·m"
        else:
            assert r / mass <= 0.02, f"{lab}: RMS difference {r / mass:.4f} N·m/kg"


def test_coordinates_file_degrees_and_states_labels(tmp_path):
    from gaitopt.dynamics import kinematics_from_storage
    from gaitopt.io.opensim import write_storage

    model = pelvis_model(legs=("r",))
    times = np.linspace(0, 1, 101)
    q, qd, qdd = motion(times, model.nq, 7)
    deg = np.where(np.array(model.coordinate_units) == "rad", np.rad2deg(q), q)
    write_storage(tmp_path / "ik.mot", times, model.coordinate_names, deg, in_degrees=True)
    kin = kinematics_from_storage(tmp_path / "ik.mot", model, time_range=(0.2, 0.8))
    inner = (times >= 0.2 - 1e-9) & (times <= 0.8 + 1e-9)
    assert np.allclose(kin.times, times[inner]) and np.allclose(kin.q, q[inner], atol=1e-12)
    assert np.allclose(kin.qd, qd[inner], atol=1e-4 * np.abs(qd).max())  # quintic spline through 100 Hz samples
    assert np.allclose(kin.qdd, qdd[inner], atol=1e-2 * np.abs(qdd).max())
    labels = [f"/jointset/{c.joint}/{c.name}/value" for c in model.coordinates] + [f"/jointset/{model.coordinates[0].joint}/x/speed"]
    write_storage(tmp_path / "states.sto", times, labels, np.column_stack([q, qd[:, 0]]), in_degrees=False, kind="sto")
    kin2 = kinematics_from_storage(tmp_path / "states.sto", model, time_range=(0.2, 0.8))
    assert np.allclose(kin2.q, kin.q, atol=1e-12)


def test_cli_reports_missing_inputs_as_one_line_errors(tmp_path, capsys):
    from gaitopt.cli import main

    assert main(["id", "--coordinates", str(tmp_path / "ik.mot")]) == 2
    the_error_line(capsys.readouterr().err, "no model")
