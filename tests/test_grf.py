"""GRF from kinematics on a small free-floating biped whose true ground loads are known.

The biped (pelvis on six floating coordinates, two legs with hip and ankle, box-like feet with four sole
points) moves along analytic trajectories, so ``q, q̇, q̈`` are exact.  True per-foot loads are prescribed
(a split and a CoP path in double stance) and checked against Drake's inverse dynamics, which is an
independent computation from the momentum route under test.
"""

import warnings
from dataclasses import replace

import numpy as np
import pytest

from gaitopt.grf import (
    ContactState,
    assign_plates_to_feet,
    detect_contacts,
    estimate_grf,
    plate_wrench,
    required_wrench,
    smooth_transition_split,
    split_measured_wrench,
    split_wrench,
    write_grf,
)
from gaitopt.kinematics.types import Kinematics
from gaitopt.model.model import ContactSpec, Coordinate, ExternalWrench, Model

G = 9.80665


def _link(name, mass=0.0, inertia=(0, 0, 0), com=(0, 0, 0), pose="0 0 0 0 0 0"):
    ix, iy, iz = inertia
    return (
        f'<link name="{name}"><pose>{pose}</pose><inertial><pose>{com[0]} {com[1]} {com[2]} 0 0 0</pose><mass>{mass}</mass><inertia>'
        f"<ixx>{ix}</ixx><iyy>{iy}</iyy><izz>{iz}</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial></link>"
    )


def _joint(name, kind, parent, child, axis):
    """A joint whose frame is the child link's frame (SDFormat's default)."""
    lim = "<limit><lower>-1e9</lower><upper>1e9</upper></limit>"
    return f'<joint name="{name}" type="{kind}"><parent>{parent}</parent><child>{child}</child><axis><xyz>{axis}</xyz>{lim}</axis></joint>'


COORDS = [
    ("pelvis_tx", "j_tx", "m"), ("pelvis_ty", "j_ty", "m"), ("pelvis_tz", "j_tz", "m"),
    ("pelvis_rotation", "j_rz", "rad"), ("pelvis_list", "j_rx", "rad"), ("pelvis_tilt", "j_ry", "rad"),
    ("hip_flexion_r", "hip_r", "rad"), ("hip_adduction_r", "hipx_r", "rad"), ("ankle_angle_r", "ankle_r", "rad"), ("subtalar_angle_r", "sub_r", "rad"),
    ("hip_flexion_l", "hip_l", "rad"), ("hip_adduction_l", "hipx_l", "rad"), ("ankle_angle_l", "ankle_l", "rad"), ("subtalar_angle_l", "sub_l", "rad"),
]  # fmt: skip
SOLE = np.array([[-0.05, -0.04, -0.07], [-0.05, 0.04, -0.07], [0.17, -0.05, -0.07], [0.17, 0.05, -0.07]])
STAND_Z = 0.97  # pelvis height with both soles on z = 0


def make_biped():
    """The test biped (60.4 kg); soles on z = 0 when the pelvis is at STAND_Z and the legs vertical."""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    L = [_link(n) for n in ("b_tx", "b_ty", "b_tz", "b_rz", "b_rx")] + [_link("pelvis", 40.0, (1.5, 1.2, 0.9), (0.0, 0.0, 0.1))]
    J = [
        _joint("j_tx", "prismatic", "world", "b_tx", "1 0 0"), _joint("j_ty", "prismatic", "b_tx", "b_ty", "0 1 0"),
        _joint("j_tz", "prismatic", "b_ty", "b_tz", "0 0 1"), _joint("j_rz", "revolute", "b_tz", "b_rz", "0 0 1"),
        _joint("j_rx", "revolute", "b_rz", "b_rx", "1 0 0"), _joint("j_ry", "revolute", "b_rx", "pelvis", "0 1 0"),
    ]  # fmt: skip
    for s, y in (("r", -0.1), ("l", 0.1)):
        L += [
            _link(f"hipl_{s}", pose=f"0 {y} 0 0 0 0"),
            _link(f"thigh_{s}", 9.0, (0.15, 0.15, 0.03), (0, 0, -0.45), f"0 {y} 0 0 0 0"),
            _link(f"tal_{s}", pose=f"0 {y} -0.9 0 0 0"),
            _link(f"calcn_{s}", 1.2, (0.002, 0.006, 0.006), (0.05, 0, -0.03), f"0 {y} -0.9 0 0 0"),
        ]
        J += [
            _joint(f"hip_{s}", "revolute", "pelvis", f"hipl_{s}", "0 1 0"), _joint(f"hipx_{s}", "revolute", f"hipl_{s}", f"thigh_{s}", "1 0 0"),
            _joint(f"ankle_{s}", "revolute", f"thigh_{s}", f"tal_{s}", "0 1 0"), _joint(f"sub_{s}", "revolute", f"tal_{s}", f"calcn_{s}", "1 0 0"),
        ]  # fmt: skip
    sdf = '<?xml version="1.0"?><sdf version="1.9"><model name="biped">' + "".join(L + J) + "</model></sdf>"
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(sdf, "sdf")
    plant.Finalize()
    contacts = [ContactSpec(s, f"calcn_{s}", tuple(f"{s}{i}" for i in range(4)), (f"calcn_{s}",) * 4, SOLE) for s in ("r", "l")]
    return Model(
        plant,
        coordinates=[Coordinate(n, j, u) for n, j, u in COORDS],
        contacts=contacts,
        floating_coordinates=[c[0] for c in COORDS[:6]],
        name="biped",
    )


@pytest.fixture(scope="module")
def biped():
    return make_biped()


def pose(**values):
    """Coordinate vector (nq,) from keyword values; others zero, pelvis_tz defaults to STAND_Z."""
    q = np.zeros(len(COORDS))
    values.setdefault("pelvis_tz", STAND_Z)
    for k, v in values.items():
        q[[c[0] for c in COORDS].index(k)] = v
    return q


def sine_kin(model, times, amp, freq, offset, phase=None):
    """Analytic q = offset + amp sin(2π f t + φ) with exact derivatives."""
    n = model.nq
    w = 2 * np.pi * np.broadcast_to(np.asarray(freq, float), (n,))
    ph = np.arange(n) * 0.7 if phase is None else phase
    arg = np.outer(times, w) + ph
    amp = np.broadcast_to(np.asarray(amp, float), (n,))
    return Kinematics(times, model.coordinate_names, offset + amp * np.sin(arg), amp * w * np.cos(arg), -amp * w**2 * np.sin(arg), "analytic")


GENTLE = np.array([0.01, 0.01, 0.003, 0.01, 0.01, 0.01] + [0.01] * 8)
FREQ = np.array([1.0, 0.7, 1.3, 0.5, 0.9, 1.1, 1.0, 0.8, 1.2, 0.6, 0.9, 1.1, 0.7, 1.3])


def contact_state(model, kin, active_r, active_l, floor=0.0):
    """A ContactState with prescribed per-frame activity of all points of each foot."""
    p = model.contact_positions(kin.q)
    T = len(kin.times)
    ar = np.broadcast_to(np.asarray(active_r, bool)[:, None] if np.ndim(active_r) else np.full((T, 1), bool(active_r)), (T, 4)).copy()
    al = np.broadcast_to(np.asarray(active_l, bool)[:, None] if np.ndim(active_l) else np.full((T, 1), bool(active_l)), (T, 4)).copy()
    return ContactState(
        times=kin.times, sides=("r", "l"), bodies=("calcn_r", "calcn_l"), p_WC=(p["r"], p["l"]), point_active=(ar, al),
        in_contact=np.column_stack([ar.any(1), al.any(1)]), floor_height=floor, floor_source="given", rest_offset=(np.zeros(4), np.zeros(4)),
        height_on=0.01, height_off=0.015, speed_on=0.2, speed_off=0.3,
    )  # fmt: skip


def true_double_stance_loads(model, kin):
    """Prescribed split alpha(t) (right share of the force) and left CoP path; right CoP and free moments solved."""
    t = kin.times
    com = model.com_position(kin.q)
    w = required_wrench(model, kin, about=com)
    F = w[:, 3:]
    M_O = w[:, :3] + np.cross(com, F)
    alpha = 0.5 + 0.3 * np.sin(2 * np.pi * t / (t[-1] - t[0] + 1e-9))
    F_r, F_l = alpha[:, None] * F, (1 - alpha)[:, None] * F
    p_l = np.column_stack([0.02 + 0.05 * t, 0.1 + 0.005 * np.cos(3 * t), np.zeros_like(t)])
    tau_l = 0.3 * np.sin(2 * t)
    M_l = np.cross(p_l, F_l) + np.column_stack([0 * t, 0 * t, tau_l])
    M_r = M_O - M_l
    # CoP of the right foot on z = 0 from its moment about the origin.
    px = -M_r[:, 1] / F_r[:, 2]
    py = M_r[:, 0] / F_r[:, 2]
    p_r = np.column_stack([px, py, np.zeros_like(t)])
    tau_r = M_r[:, 2] - (px * F_r[:, 1] - py * F_r[:, 0])
    return w, com, (F_r, p_r, tau_r), (F_l, p_l, tau_l)


def test_required_wrench_two_ways_agree_and_match_finite_differences(biped):
    m = biped
    t = np.linspace(0.0, 1.0, 41)
    amp = np.array([0.2, 0.1, 0.05, 0.3, 0.2, 0.25, 0.6, 0.2, 0.4, 0.2, 0.5, 0.2, 0.3, 0.1])
    off = pose()
    kin = sine_kin(m, t, amp, FREQ, off)
    w_mom = required_wrench(m, kin, about="origin")
    w_id = required_wrench(m, kin, method="inverse-dynamics", about="origin")
    scale = np.abs(w_mom).max()
    assert np.abs(w_mom - w_id).max() <= 1e-9 * scale
    # Independent: force = m (a_com - g), moment about origin = dL/dt - p_com x m g, by central differences.
    h = 1e-4
    kp, km = sine_kin(m, t + h, amp, FREQ, off), sine_kin(m, t - h, amp, FREQ, off)
    c0, cp, cm = m.com_position(kin.q), m.com_position(kp.q), m.com_position(km.q)
    F_fd = m.total_mass * ((cp - 2 * c0 + cm) / h**2 - m.gravity_W)
    assert np.abs(F_fd - w_mom[:, 3:]).max() <= 1e-5 * np.abs(F_fd).max()
    Ldot = (m.spatial_momentum(kp.q, kp.qd) - m.spatial_momentum(km.q, km.qd)) / (2 * h)
    M_fd = Ldot[:, :3] - np.cross(c0, m.total_mass * m.gravity_W)
    assert np.abs(M_fd - w_mom[:, :3]).max() <= 1e-5 * np.abs(M_fd).max()
    # About the CoM: the same wrench shifted.
    w_c = required_wrench(m, kin)
    assert np.allclose(w_c[:, :3], w_mom[:, :3] - np.cross(c0, w_mom[:, 3:]), rtol=0, atol=1e-9 * scale)
    # A model with other masses (with_body_inertias, as the consistent reconstruction's): both ways use its own (the
    # momentum way took the plant's defaults and was 92 N off on a doubled torso)
    b = m.body_names[-1]
    mb, cb, Ib = m.body_inertia(b)
    m2 = m.with_body_inertias({b: (2.0 * mb, cb, 2.0 * Ib)})
    w2_mom, w2_id = required_wrench(m2, kin, about="origin"), required_wrench(m2, kin, method="inverse-dynamics", about="origin")
    assert np.abs(w2_mom - w2_id).max() <= 1e-9 * np.abs(w2_id).max()
    assert np.abs(w2_mom - w_mom).max() > 1e-3 * scale


def test_prescribed_true_loads_satisfy_inverse_dynamics_and_total_is_recovered(biped):
    m = biped
    t = np.linspace(0.0, 1.5, 151)
    kin = sine_kin(m, t, GENTLE, FREQ, pose())
    w, com, (F_r, p_r, tau_r), (F_l, p_l, tau_l) = true_double_stance_loads(m, kin)
    ez = np.array([0.0, 0.0, 1.0])
    wr = [ExternalWrench("calcn_r", p_r, F_r, tau_r[:, None] * ez), ExternalWrench("calcn_l", p_l, F_l, tau_l[:, None] * ez)]
    tau = m.inverse_dynamics(kin.q, kin.qd, kin.qdd, wr)
    fi = [m.coordinate_index(c) for c in m.floating_coordinates]
    # With the true ground loads applied, the pelvis needs no residual (1e-6 of body weight, N and N·m).
    assert np.abs(tau[:, fi]).max() <= 1e-6 * m.total_mass * G
    # The total wrench from kinematics equals the sum of the true loads (independent code path), 1e-6 relative.
    w_true = plate_wrench(np.stack([F_r, F_l], 1), np.stack([p_r, p_l], 1), np.column_stack([tau_r, tau_l]), com)
    assert np.abs(w - w_true).max() <= 1e-6 * np.abs(w_true).max()


def _check_constraints(loads, mu):
    # The solver's raw answer (before the final projection onto the cone) satisfies the constraints to
    # its tolerance: a QP built without the friction or unilateral rows would fail here.
    assert loads.info["raw_constraint_violation"] <= loads.info["raw_constraint_tolerance"]
    f = loads.info["point_forces_W"]
    assert f[..., 2].min() >= 0.0
    n = loads.info["n_facets"]
    lim = mu * np.cos(np.pi / n) * f[..., 2]
    a = loads.info["facet_heading_rad"] + 2 * np.pi * np.arange(n) / n  # the pyramid turns with the walk
    for d in np.column_stack([np.cos(a), np.sin(a)]):
        assert np.all(f[..., :2] @ d <= lim + 1e-12)
    assert np.all(np.linalg.norm(f[..., :2], axis=-1) <= mu * f[..., 2] + 1e-12)  # inside the Coulomb cone too
    assert loads.info["constraint_violation"] <= 1e-12


def test_qp_double_stance_matches_total_and_respects_friction_exactly(biped):
    m = biped
    t = np.linspace(0.0, 1.49, 150)
    kin = sine_kin(m, t, GENTLE, FREQ, pose())
    w, com, *_ = true_double_stance_loads(m, kin)
    cs = contact_state(m, kin, True, True)
    mu = 0.5
    # A short smoothness time: the check is that a feasible target is matched (the default τ_s = 1/(2π 6 Hz)
    # deliberately trades matching of fast content for smooth forces).
    loads = split_wrench(t, w, com, cs, body_weight_n=m.total_mass * G, mu=mu, smoothness_time=0.001)
    assert loads.info["status"] == "solved"
    _check_constraints(loads, mu)
    # Feasible target: matched to 1e-3 of body weight at every frame.
    assert np.abs(loads.unmatched_W[:, 3:]).max() <= 1e-3 * m.total_mass * G
    assert np.allclose(loads.f_W.sum(1), w[:, 3:] - loads.unmatched_W[:, 3:], atol=1e-9)
    # CoP of each foot inside its support polygon (the sole points' hull, here a trapezoid's bounding box).
    for k, side in enumerate(("r", "l")):
        pts = m.contact_positions(kin.q)[side]
        assert np.all(loads.p_WCp[:, k, 0] >= pts[:, :, 0].min(1) - 1e-9) and np.all(loads.p_WCp[:, k, 0] <= pts[:, :, 0].max(1) + 1e-9)
        assert np.all(loads.p_WCp[:, k, 1] >= pts[:, :, 1].min(1) - 1e-9) and np.all(loads.p_WCp[:, k, 1] <= pts[:, :, 1].max(1) + 1e-9)
    # More facets: still exact.
    _check_constraints(split_wrench(t, w, com, cs, body_weight_n=m.total_mass * G, mu=0.3, n_facets=8), 0.3)


def test_measured_combined_wrench_is_split_between_the_feet(biped):
    m = biped
    t = np.linspace(0.0, 1.0, 101)
    kin = sine_kin(m, t, GENTLE, FREQ, pose())
    w, com, (F_r, p_r, tau_r), (F_l, p_l, tau_l) = true_double_stance_loads(m, kin)
    cs = contact_state(m, kin, True, True)
    # Both feet on one plate: the plate measures the combined force, CoP and free moment.
    w_true = plate_wrench(np.stack([F_r, F_l], 1), np.stack([p_r, p_l], 1), np.column_stack([tau_r, tau_l]), np.zeros(3))
    F = w_true[:, 3:]
    cop = np.column_stack([-w_true[:, 1] / F[:, 2], w_true[:, 0] / F[:, 2], np.zeros(len(t))])
    free = w_true[:, 2] - (cop[:, 0] * F[:, 1] - cop[:, 1] * F[:, 0])
    loads = split_measured_wrench(m, kin, F, cop, free, contacts=cs, smoothness_time=0.001)
    assert loads.source == "measured-split"
    assert np.abs(loads.f_W.sum(1) - F).max() <= 1e-3 * m.total_mass * G
    assert np.all(loads.f_W[:, :, 2] > 0)


def test_single_stance_puts_the_whole_wrench_on_the_stance_foot(biped):
    m = biped
    t = np.linspace(0.0, 1.0, 101)
    # Left leg swung forward and up, foot flat ~0.1 m above the floor.
    phi = 0.11  # right hip adducted so the right foot is under the pelvis, kept flat by the subtalar joint
    off = pose(pelvis_tz=STAND_Z - 0.9 * (1 - np.cos(phi)), hip_adduction_r=phi, subtalar_angle_r=-phi, hip_flexion_l=-0.5, ankle_angle_l=0.5)
    kin = sine_kin(m, t, GENTLE * 0.5, FREQ, off)
    cs = detect_contacts(m, kin, floor_height=0.0)
    assert cs.in_contact[:, 0].all() and not cs.in_contact[:, 1].any()
    loads = estimate_grf(m, kin, contacts=cs, smoothness_time=0.001)
    w = loads.info["required_wrench_W"]
    com = loads.info["p_WCom"]
    assert np.all(loads.f_W[:, 1] == 0.0) and np.all(np.isnan(loads.p_WCp[:, 1]))
    assert np.abs(loads.f_W[:, 0] - w[:, 3:]).max() <= 1e-3 * m.total_mass * G
    # The stance foot's CoP is then unique: the point on the floor where the wrench has no horizontal moment.
    M_O = w[:, :3] + np.cross(com, w[:, 3:])
    cop = np.column_stack([-M_O[:, 1] / w[:, 5], M_O[:, 0] / w[:, 5]])
    assert np.abs(loads.p_WCp[:, 0, :2] - cop).max() <= 1e-3
    _check_constraints(loads, 0.5)


def test_both_feet_in_the_air_while_accelerating_up_reports_unmatched_wrench(biped):
    m = biped
    t = np.linspace(0.0, 0.5, 51)
    off = pose(pelvis_tz=STAND_Z + 0.3)
    amp = 0.05 * (np.arange(m.nq) == 2)
    kin = sine_kin(m, t, amp, 1.0, off, phase=-np.pi / 2 * (np.arange(m.nq) == 2))  # z accelerating upward early
    cs = detect_contacts(m, kin, floor_height=0.0)
    assert not cs.in_contact.any()
    loads = estimate_grf(m, kin, contacts=cs)
    w = loads.info["required_wrench_W"]
    assert np.all(loads.f_W == 0.0) and not loads.in_contact.any()
    assert np.allclose(loads.unmatched_W, w, atol=1e-9)
    assert loads.info["no_contact_frames"] == len(t) and loads.info["unmatched_frames"] == len(t)
    assert w[0, 5] > m.total_mass * G  # the ground "should" push more than body weight: inconsistent input, reported


def test_contact_detection_with_hysteresis_on_a_rising_body(biped):
    m = biped
    t = np.linspace(0.0, 2.0, 201)
    # Standing, the whole body rises 3 cm in the middle second and comes back, slowly (feet slower than
    # the speed threshold).
    lift = np.where(np.abs(t - 1.0) < 0.5, 0.015 * (1 + np.cos(2 * np.pi * (t - 1.0))), 0.0)
    q = np.tile(pose(), (len(t), 1))
    q[:, 2] += lift
    kin = Kinematics(t, m.coordinate_names, q, np.gradient(q, t, axis=0), np.zeros_like(q), "test")
    cs = detect_contacts(m, kin, floor_height=0.0, height_on=0.01, release_rising=False)
    assert cs.height_off == pytest.approx(0.015) and cs.speed_on == pytest.approx(0.2)
    rising = np.gradient(lift, t) > 0
    on = cs.in_contact
    assert np.all(on[lift < 0.01]) and not np.any(on[lift > 0.015])
    # Hysteresis: between the two thresholds the state is held: on while rising, off while coming down.
    band = (lift > 0.0101) & (lift < 0.0149)
    assert np.all(on[band & rising]) and not np.any(on[band & ~rising])
    assert all(a.shape == (len(t), 4) for a in cs.point_active)
    # By default a sole point above its rest height and rising (faster than the vertical-velocity noise
    # of points at rest, zero here, floored at MIN_VERTICAL_SPEED_NOISE) has left the floor: the feet leave as soon
    # as the body lifts them.
    from gaitopt.grf.contact import MIN_VERTICAL_SPEED_NOISE

    cs1 = detect_contacts(m, kin, floor_height=0.0, height_on=0.01)
    assert cs1.info["vertical_speed_noise"] == MIN_VERTICAL_SPEED_NOISE
    assert not np.any(cs1.in_contact[rising & (lift > 1e-4)])
    assert np.all(cs1.in_contact[lift == 0.0]) and not np.any(cs1.in_contact[lift > 0.0101])
    # Default thresholds come from the data: the feet rest on the floor they define.
    cs2 = detect_contacts(m, kin)
    assert cs2.floor_source == "feet" and abs(cs2.floor_height) < 1e-3 and 0.01 <= cs2.height_on <= 0.05
    assert cs2.in_contact[0].all() and not cs2.in_contact[100].any()


def test_a_foot_lifting_off_fast_leaves_the_floor_at_once_and_carries_no_force(biped):
    """A standing biped jumps: the body, and the feet with it, rise at 0.25 m/s, slower than the release
    speed (1.5 x 0.2 m/s) and, for 60 ms, lower than the release height (15 mm).  Contact is unilateral, so
    the feet are off the floor from the first frame they rise above their rest height, and the estimate puts
    no force on them there (the old height/speed hysteresis alone kept the contact, and loaded the feet,
    for 60 ms)."""
    m = biped
    t = np.linspace(0.0, 1.0, 201)  # 5 ms frames
    t0 = 0.5
    s = np.clip((t - t0) / 0.02, 0.0, 1.0)
    vz = 0.25 * s * s * (3 - 2 * s)  # velocity ramps up to 0.25 m/s in 20 ms (C1)
    lift = np.concatenate([[0.0], np.cumsum(0.5 * (vz[1:] + vz[:-1]) * np.diff(t))])
    q = np.tile(pose(), (len(t), 1))
    q[:, 2] += lift
    qd = np.zeros_like(q)
    qd[:, 2] = vz
    qdd = np.zeros_like(q)
    qdd[:, 2] = np.gradient(vz, t)
    kin = Kinematics(t, m.coordinate_names, q, qd, qdd, "test")
    up = lift > 1e-4
    old = detect_contacts(m, kin, floor_height=0.0, height_on=0.01, release_rising=False)
    assert old.in_contact[up & (lift < 0.015)].all()  # held by the hysteresis: fails without the rule below
    cs = detect_contacts(m, kin, floor_height=0.0, height_on=0.01)
    assert cs.in_contact[t < t0].all() and not cs.in_contact[up].any()
    loads = estimate_grf(m, kin, contacts=cs)
    assert np.all(loads.f_W[up] == 0.0)


def test_contact_rest_heights_are_per_stance():
    """Each stance is measured from its own rest heights (the median height of each sole point over its
    slow frames in that stance; here the second footprint sits 12 mm lower), a swing against the stance
    before it up to its middle and against the stance it lands in after that; a point with too few slow
    frames in a stance keeps its whole-trial rest height."""
    from gaitopt.grf.contact import _stance_rest

    T = 100
    contact = np.zeros(T, bool)
    contact[10:40] = True
    contact[60:90] = True
    z = np.full((T, 2), 0.10)
    z[10:40] = [0.020, 0.030]
    z[60:90] = [0.008, 0.018]
    slow = contact[:, None] & np.ones((T, 2), bool)
    slow[60:62, 1] = False
    r = _stance_rest(z, slow, contact, np.array([0.02, 0.03]))
    np.testing.assert_allclose(r[:50], [[0.020, 0.030]] * 50)
    np.testing.assert_allclose(r[50:], [[0.008, 0.018]] * 50)
    # A stance with fewer than MIN_REST_FRAMES slow frames of a point keeps the whole-trial value.
    slow2 = slow.copy()
    slow2[60:90, 0] = False
    r2 = _stance_rest(z, slow2, contact, np.array([0.02, 0.03]))
    np.testing.assert_allclose(r2[70], [0.02, 0.018])


def test_a_stance_on_a_lower_floor_opens_at_its_own_rest_height(biped):
    """The biped stands, lifts its feet 5 cm and comes down slowly onto a floor 12 mm lower (a step down, or
    a stance where the model's soles sit lower), stands, and steps back up, all slower than the speed
    threshold, so the heights decide.  Measured from one rest height per point for the trial (that of the
    upper level here), the lower contact opens 80 ms early, the feet still 21 mm above their new level
    (measured: 9.2 mm above the old one); from that stance's own rest heights it opens within ``h_on`` of
    it (measured: 9.3 mm above, at 1.86 s)."""
    m = biped
    t = np.linspace(0.0, 5.0, 501)

    def step(t0, a, b):  # from level a to level b over [t0, t0 + 1] s, with a 5 cm bump (peak 0.16 m/s)
        s = np.clip(t - t0, 0.0, 1.0)
        return 0.05 * np.sin(np.pi * s) ** 2 + a + (b - a) * s**3 * (10 - 15 * s + 6 * s**2)

    lift = np.where(t < 2.5, step(1.0, 0.0, -0.012), step(3.0, -0.012, 0.0))  # down at 1-2 s, back up at 3-4 s
    q = np.tile(pose(), (len(t), 1))
    q[:, 2] += lift
    kin = Kinematics(t, m.coordinate_names, q, np.gradient(q, t, axis=0), np.zeros_like(q), "test")
    k2 = np.flatnonzero((t > 1.5) & (t < 2.5))
    for per_stance, lo, hi in ((True, -0.012, -0.012 + 0.010 + 1e-3), (False, -0.0005, 0.02)):
        cs = detect_contacts(m, kin, floor_height=0.0, height_on=0.01, rest_per_stance=per_stance)
        on = k2[np.argmax(cs.in_contact[k2].all(axis=1))]  # the lower contact's first frame
        assert cs.in_contact[k2[-1]].all() and lo <= lift[on] <= hi, (per_stance, lift[on])
        if per_stance:
            np.testing.assert_allclose(cs.rest_offset_t[0][k2[-1]], -0.012, atol=1e-6)
    np.testing.assert_allclose(cs.rest_offset_t[0][k2[-1]], cs.rest_offset[0])  # per trial: the same at every frame


def test_smooth_transition_baseline_reproduces_total(biped):
    m = biped
    t = np.linspace(0.0, 1.0, 101)
    kin = sine_kin(m, t, GENTLE, FREQ, pose())
    com = m.com_position(kin.q)
    w = required_wrench(m, kin, about=com)
    r = t < 0.7
    l_ = t > 0.4
    cs = contact_state(m, kin, r, l_)
    st = smooth_transition_split(t, w, com, cs, end_fraction=0.01)
    assert np.allclose(st.f_W.sum(1), w[:, 3:], atol=1e-9)
    ds = (t > 0.4) & (t < 0.7)
    i0, i1 = np.flatnonzero(ds)[[0, -1]]
    # Right foot trails (its contact ends first): its share decays to end_fraction of its strike value.
    assert st.f_W[i1, 0, 2] == pytest.approx(0.01 * st.f_W[i0, 0, 2], rel=1e-9)
    assert np.all(st.f_W[~r, 0] == 0) and np.all(st.f_W[~l_, 1] == 0)


def test_write_grf_files_readable_as_opensim_external_loads(biped, tmp_path):
    from gaitopt.io.opensim import read_external_loads, read_grf_mot

    m = biped
    t = np.linspace(0.0, 0.5, 51)
    kin = sine_kin(m, t, GENTLE, FREQ, pose())
    loads = estimate_grf(m, kin, contacts=contact_state(m, kin, True, t < 0.3))
    mot, xml = write_grf(loads, tmp_path)
    assert mot.name == "grf_estimated.mot" and xml.name == "grf_estimated.xml"
    specs = read_external_loads(xml)
    assert {s.applied_to_body for s in specs} == {"calcn_r", "calcn_l"}
    back = {ld.body: ld for ld in read_grf_mot(mot, specs)}
    for k, body in enumerate(("calcn_r", "calcn_l")):
        on = np.isfinite(loads.p_WCp[:, k, 0])
        assert np.allclose(back[body].f_W[on], loads.f_W[on, k], atol=1e-9)
        assert np.allclose(back[body].p_WP[on], loads.p_WCp[on, k], atol=1e-12)
        assert np.allclose(back[body].tau_W[on, 2], loads.free_moment[on, k], atol=1e-9)
        assert np.all(back[body].f_W[~on] == 0)
    header = mot.read_text().splitlines()[:8]
    cols = next(h for h in header if h.startswith("time")).split("\t")
    assert cols[1:4] == ["ground_force_r_vx", "ground_force_r_vy", "ground_force_r_vz"] and "ground_torque_l_z" in cols
    # OpenSim ground is Y up: the vertical force is the vy column.
    data = np.loadtxt(mot, skiprows=header.index(next(h for h in header if h.startswith("time"))) + 1)
    assert np.allclose(data[:, 2], loads.f_W[:, 0, 2], atol=1e-9)


def _left_heel_plate(m):
    """Gentle sine kinematics of ``m`` (0.5 s at 100 Hz) and a plate without outline reading a constant load
    (5, 1, 300) N with its CoP under the left heel: ``(t, kin, p, f, plate)``."""
    from gaitopt.io.trial import ForcePlate

    t = np.linspace(0.0, 0.5, 51)
    kin = sine_kin(m, t, GENTLE, FREQ, pose())
    p = m.contact_positions(kin.q)["l"][:, 0].copy()  # under the left heel
    p[:, 2] = 0.0
    f = np.tile([5.0, 1.0, 300.0], (len(t), 1))
    plate = ForcePlate(1, 2, 100.0, t, f, p, np.zeros(len(t)), np.full((4, 3), np.nan), f, p, np.zeros(len(t)))
    return t, kin, p, f, plate


def test_plates_assigned_to_nearest_foot(biped):
    from gaitopt.io.trial import Trial

    m = biped
    t, kin, p, f, plate = _left_heel_plate(m)
    trial = Trial(t, (), np.zeros((len(t), 0, 3)), 100.0, forceplates=(plate,))
    loads = assign_plates_to_feet(trial, m, kin.q)
    assert loads.sides == ("r", "l") and np.allclose(loads.f_W[:, 1], f) and np.all(loads.f_W[:, 0] == 0)


def test_cli_grf_on_subject01_writes_opensim_files_consistent_with_body_weight(shared, tmp_path):
    """Real data: OpenSim's subject01 model and reference IK; the estimate carries the body's weight."""
    from gaitopt.cli import main
    from gaitopt.io.opensim import read_external_loads, read_grf_mot

    base = "opensim/gait2392_subject01/"
    osim, ik = shared(base + "subject01_simbody.osim"), shared(base + "reference_opensim46/subject01_walk1_ik.mot")
    assert main(["grf", "--model", str(osim), "--coordinates", str(ik), "--out", str(tmp_path)]) == 0
    assert (tmp_path / "grf_estimated_unmatched.sto").exists() and (tmp_path / "grf_estimated_summary.json").exists()
    loads = read_grf_mot(tmp_path / "grf_estimated.mot", read_external_loads(tmp_path / "grf_estimated.xml"))
    Fz = sum(ld.f_W[:, 2] for ld in loads)
    mass = 72.6  # subject01_simbody.osim
    # Averaged over whole gait cycles the vertical ground force equals the weight (within 3 %).
    assert abs(Fz.mean() / (mass * G) - 1.0) < 0.03
    assert all((ld.f_W[:, 2] > 0.5 * mass * G).any() and (ld.f_W[:, 2] == 0).any() for ld in loads)  # stance and swing per foot


def test_wrench_routes_agree_on_imported_osim_model_with_coupled_knee(shared):
    from gaitopt.kinematics import kinematics_from_storage
    from gaitopt.model import load_model

    base = "opensim/gait2392_subject01/"
    m = load_model(str(shared(base + "subject01_simbody.osim")))
    kin = kinematics_from_storage(shared(base + "reference_opensim46/subject01_walk1_ik.mot"), m, lowpass_hz=6.0)
    sl = slice(0, 20)
    k20 = Kinematics(kin.times[sl], kin.coordinate_names, kin.q[sl], kin.qd[sl], kin.qdd[sl], kin.derivative_method)
    a = required_wrench(m, k20, about="origin")
    b = required_wrench(m, k20, method="inverse-dynamics", about="origin")
    assert np.abs(a - b).max() <= 1e-8 * np.abs(a).max()


def test_shipped_humanoid_synthetic_walking_total_and_single_stance():
    """The shipped humanoid's synthetic walk (gaitopt.synthetic, truth from its own Drake ID code)."""
    from gaitopt.model import load_model
    from gaitopt.synthetic import make_walking_trial

    syn = make_walking_trial(duration_s=1.2, n_balance_iterations=2)
    m = load_model(syn.model_name, height_m=syn.height_m, mass_kg=syn.mass_kg)
    kin = syn.kinematics
    w = required_wrench(m, kin, about="origin")
    assert np.abs(w - syn.wrench_W).max() <= 1e-6 * np.abs(syn.wrench_W).max()
    # Tight tolerance and no smoothing: matching is then limited only by what the contacts can produce.  At this
    # tolerance (100x the default) OSQP needs more than its default 20000 iterations since the synthetic foot lands
    # moving (measured: solved in 21125).
    loads = estimate_grf(m, kin, plates=syn.trial.forceplates, eps=1e-6, smoothness_time=0.0, max_iter=60000)
    _check_constraints(loads, 0.5)
    bw = m.total_mass * G
    ref = syn.loads
    single = (ref.in_contact.sum(1) == 1) & (loads.in_contact == ref.in_contact).all(1)
    assert single.sum() > 0.3 * len(kin.times)
    k_st = np.argmax(ref.in_contact[single], axis=1)
    F_st = loads.f_W[single][np.arange(single.sum()), k_st]
    F_sw = loads.f_W[single][np.arange(single.sum()), 1 - k_st]
    total = syn.wrench_W[single, 3:]
    assert np.all(F_sw == 0.0)
    # The stance foot carries the whole wrench up to what it cannot produce (reported as unmatched).
    assert np.allclose(F_st + loads.unmatched_W[single, 3:], total, atol=1e-9 * bw)
    matched = np.linalg.norm(loads.unmatched_W[single, 3:], axis=1) < 1e-3 * bw
    assert matched.mean() > 0.5
    assert np.abs(F_st[matched] - ref.f_W[single][matched, :][np.arange(matched.sum()), k_st[matched]]).max() < 2e-3 * bw


def _min_l1_unmatched(pts, active, w_Q, p_Q, weights, mu, n_facets, bw, L):
    """Per frame, the smallest weighted L1 norm of the wrench the active points cannot produce (scipy LP).

    An independent check of the QP's exact matching: scaled as the QP scales (forces / bw, moments /
    (bw L)), friction pyramid rows as in :func:`gaitopt.grf.split_wrench`.
    """
    from scipy.optimize import linprog

    a = 2 * np.pi * np.arange(n_facets) / n_facets
    D = np.column_stack([np.cos(a), np.sin(a), np.full(n_facets, -mu * np.cos(np.pi / n_facets))])
    out = np.zeros(len(w_Q))
    for t in range(len(w_Q)):
        k = np.flatnonzero(active[t])
        if len(k) == 0:
            out[t] = np.sum(weights * np.abs(np.r_[w_Q[t, :3] / (bw * L), w_Q[t, 3:] / bw]))
            continue
        r = pts[t, k] - p_Q[t]
        nv = 3 * len(k)
        G = np.zeros((6, nv))
        for i, ri in enumerate(r):
            G[:3, 3 * i : 3 * i + 3] = np.array([[0, -ri[2], ri[1]], [ri[2], 0, -ri[0]], [-ri[1], ri[0], 0]]) / L
            G[3:, 3 * i : 3 * i + 3] = np.eye(3)
        b = np.r_[w_Q[t, :3] / (bw * L), w_Q[t, 3:] / bw]
        # variables [f (nv), e+ (6), e- (6)]: G f - e+ + e- = b
        A_eq = np.hstack([G, -np.eye(6), np.eye(6)])
        A_ub = np.zeros((n_facets * len(k), nv + 12))
        for i in range(len(k)):
            A_ub[n_facets * i : n_facets * (i + 1), 3 * i : 3 * i + 3] = D
        c = np.r_[np.zeros(nv), weights, weights]
        res = linprog(c, A_ub=A_ub, b_ub=np.zeros(len(A_ub)), A_eq=A_eq, b_eq=b, bounds=[(None, None)] * nv + [(0, None)] * 12, method="highs")
        assert res.status == 0
        out[t] = res.fun
    return out


def test_exact_kinematics_qp_recovers_the_synthetic_total_and_leaves_only_the_infeasible_part():
    """Exact kinematics of the shipped humanoid's synthetic walk: the QP reproduces the true total force
    (the truth carries free moments beyond the soles' torsional friction and CoPs behind a lifted heel,
    which no sole force distribution produces: those, and only those, are left unmatched)."""
    from gaitopt.model import load_model
    from gaitopt.synthetic import make_walking_trial

    syn = make_walking_trial(duration_s=1.2, n_balance_iterations=2)
    m = load_model(syn.model_name, height_m=syn.height_m, mass_kg=syn.mass_kg)
    kin = syn.kinematics
    bw = m.total_mass * G
    cs = detect_contacts(m, kin, plates=syn.trial.forceplates)
    loads = estimate_grf(m, kin, contacts=cs)
    info = loads.info
    assert info["matching"] == "exact" and info["status"] == "solved"
    _check_constraints(loads, 0.5)
    err = loads.f_W.sum(axis=1) - syn.loads.f_W.sum(axis=1)
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < 1e-3 * bw  # RMS < 0.1 %BW (the old QP: ~2 %BW)
    assert np.abs(err).max() < 5e-3 * bw
    u = info["unmatched_about_floor_W"]
    assert np.abs(u[:, 3:]).max() < 2e-3 * bw  # nothing infeasible in the force itself
    # The residual is the infeasible part: per frame at most what the best point-force distribution must
    # leave (independent LP), and zero where that is zero.
    L, yaw = info["moment_length"], info["yaw_weight"]
    wts = np.array([1.0, 1.0, yaw, 1.0, 1.0, 1.0])
    pts = np.concatenate(cs.p_WC, axis=1).copy()
    pts[:, :, 2] = cs.floor_height
    active = np.concatenate(cs.point_active, axis=1)
    p_Q = info["p_WQ"]
    w_Q = info["required_wrench_W"].copy()
    w_Q[:, :3] += np.cross(info["p_WCom"] - p_Q, w_Q[:, 3:])
    best = _min_l1_unmatched(pts, active, w_Q, p_Q, wts, 0.5, info["n_facets"], bw, L)
    got = np.abs(np.c_[u[:, :3] / (bw * L), u[:, 3:] / bw]) @ wts
    feasible = best < 1e-9
    assert feasible.sum() > 0.3 * len(best) and (~feasible).sum() > 0  # both kinds of frames occur
    assert got[feasible].max() < 5e-3
    assert got.sum() <= best.sum() * 1.02 + 5e-3 * len(best)
    assert np.all(got <= best + 0.01)


def test_qp_raises_solve_error_when_osqp_does_not_report_solved(biped, monkeypatch):
    """A solve OSQP does not report as solved (here: its answer relabelled "maximum iterations reached") is an
    error naming the status, not a result; how many iterations OSQP needs is OSQP's business, not the test's."""
    import copy

    import osqp

    from gaitopt.errors import SolveError

    m = biped
    t = np.linspace(0.0, 0.5, 51)
    kin = sine_kin(m, t, GENTLE, FREQ, pose())
    cs = contact_state(m, kin, True, True)
    real_solve = osqp.OSQP.solve
    for matching in ("exact", "least-squares"):
        assert estimate_grf(m, kin, contacts=cs, matching=matching).info["status"] == "solved"

        def not_solved(self, *a, **k):
            res = copy.copy(real_solve(self, *a, **k))
            res.info = copy.copy(res.info)
            res.info.status, res.info.status_val = "maximum iterations reached", -2  # OSQP_MAX_ITER_REACHED
            return res

        with monkeypatch.context() as mp:
            mp.setattr(osqp.OSQP, "solve", not_solved)
            with pytest.raises(SolveError, match="OSQP returned 'maximum iterations reached'"):
                estimate_grf(m, kin, contacts=cs, matching=matching)


def test_public_api_is_documented():
    import inspect

    import gaitopt.grf as g

    for name in g.__all__:
        obj = getattr(g, name)
        if not callable(obj):
            continue
        doc = inspect.getdoc(obj) or ""
        assert doc, f"gaitopt.grf.{name} has no docstring"
        if inspect.isfunction(obj) and inspect.signature(obj).parameters:
            assert "Parameters" in doc and "Returns" in doc, f"gaitopt.grf.{name}: numpydoc Parameters/Returns missing"
        if inspect.isclass(obj):
            assert "Attributes" in doc, f"gaitopt.grf.{name}: Attributes section missing"


def test_locked_trunk_is_held_at_its_mean_world_orientation_only_when_unobserved():
    """A lumbar joint the IK held locked: the GRF stage's kinematics keep the trunk upright in the world."""
    from gaitopt.grf import trunk_coordinates, unobserved_trunk_coordinates, upright_trunk
    from gaitopt.kinematics.trunk import trunk_body
    from pydrake.multibody.tree import JacobianWrtVariable

    m = load_model_humanoid()
    names = list(m.coordinate_names)
    trunk = trunk_coordinates(m)
    assert trunk_body(m) == "torso" and set(trunk) == {"lumbar_extension", "lumbar_bending", "lumbar_rotation"}
    times = np.arange(0.0, 1.0, 0.01)
    amp = np.zeros(len(names))
    for c, a in (("pelvis_tilt", 0.05), ("pelvis_list", 0.06), ("pelvis_rotation", 0.08), ("hip_flexion_r", 0.4)):
        amp[names.index(c)] = a
    offset = np.array([c.default for c in m.coordinates], float)
    offset[names.index("lumbar_extension")] = -0.2
    w = 2 * np.pi * 1.0
    q = offset + amp * np.sin(w * times)[:, None]
    kin = Kinematics(times=times, coordinate_names=tuple(names), q=q, qd=amp * w * np.cos(w * times)[:, None],
                     qdd=-amp * w**2 * np.sin(w * times)[:, None], derivative_method="analytic")
    # Not said to be locked: nothing changes.
    assert unobserved_trunk_coordinates(m, kin) == () and upright_trunk(m, kin) is kin
    # One trunk coordinate resolved by markers: nothing changes either.
    part = replace(kin, info={"locked_coordinates": ("lumbar_extension", "lumbar_bending")})
    assert upright_trunk(m, part) is part
    locked = replace(kin, info={"locked_coordinates": tuple(trunk) + ("mtp_angle_r",)})
    up = upright_trunk(m, locked)
    assert up.info["trunk"]["coordinates"] == list(trunk) and up.info["trunk"]["input_trunk_rotation_rms_deg"] > 1.0
    other = [i for i, n in enumerate(names) if n not in trunk]
    assert np.array_equal(up.q[:, other], kin.q[:, other]) and np.array_equal(up.qdd[:, other], kin.qdd[:, other])
    torso = m.plant.GetBodyByName("torso")
    R = []
    for t in range(len(times)):
        ctx = m.set_coordinates(up.q[t])
        R.append(torso.EvalPoseInWorld(ctx).rotation().matrix())
        J = m.plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, torso.body_frame(), np.zeros(3),
                                                m.plant.world_frame(), m.plant.world_frame())
        assert np.linalg.norm((J @ m.drake_map_jacobian(up.q[t]))[:3] @ up.qd[t]) < 1e-9  # no trunk angular velocity
    R = np.array(R)
    assert np.abs(R - R[0]).max() < 1e-8
    # The counter-rotation is, to first order, the pelvis' oscillation with the opposite sign.
    for p, l in (("pelvis_list", "lumbar_bending"), ("pelvis_rotation", "lumbar_rotation")):
        dp = kin.q[:, names.index(p)] - kin.q[:, names.index(p)].mean()
        assert np.corrcoef(up.q[:, names.index(l)], dp)[0, 1] < -0.95
    # estimate_grf applies it by default and says so; "as-is" does not.
    assert isinstance(_trunk_info(m, locked, "auto"), dict) and _trunk_info(m, locked, "as-is") == "as given"
    # Kinematics read from a file do not say what the IK locked: a calibrated model's locked coordinates
    # count, when constant over the trial.
    m.metadata["locked_coordinates"] = tuple(trunk)
    assert set(unobserved_trunk_coordinates(m, kin)) == set(trunk)
    moving = kin.q.copy()
    moving[:, names.index("lumbar_bending")] += 0.01 * np.sin(w * times)
    assert unobserved_trunk_coordinates(m, replace(kin, q=moving)) == ()


def load_model_humanoid():
    from gaitopt.model import load_model

    return load_model("humanoid")


def _trunk_info(m, kin, trunk):
    from gaitopt.grf.split import estimate_grf as est

    return est(m, kin, trunk=trunk).info["trunk"]


def test_a_point_pressed_below_its_rest_height_is_not_released_by_its_speed():
    """contact._activity(pressed=True): a sole point more than h_on below its rest height (a rigid model toe
    rotated into the floor) stays active while it slides faster than v_off; it is released once it is back
    within h_on of its level (then by its speed), and without the rule its speed ends the contact at once."""
    from gaitopt.grf.contact import _activity

    t = np.round(np.arange(0.0, 1.0, 0.01), 10)
    T = len(t)
    P = np.zeros((T, 2, 3))
    P[:, :, 2] = 0.2  # swing
    P[(t >= 0.2) & (t < 0.5), 0, 2] = 0.0  # heel on the floor, then up
    P[(t >= 0.2) & (t < 0.6), 1, 2] = 0.0  # toe at rest ...
    P[(t >= 0.6) & (t < 0.75), 1, 2] = -0.03  # ... then pressed 30 mm into the floor
    P[(t >= 0.75) & (t < 0.8), 1, 2] = -0.005  # back within h_on of its level, still sliding
    speed = np.where(P[:, :, 2] > 0.1, 2.0, 0.05)
    speed[(t >= 0.6) & (t < 0.8), 1] = 1.0  # sliding faster than v_off
    rest = (np.zeros((T, 2)),)
    args = (0.0, 0.01, 0.015, 0.3, 0.45, t, 0.03)
    _, plain = _activity((P,), (speed,), rest, *args)
    _, held = _activity((P,), (speed,), rest, *args, pressed=True)
    on = lambda m: (float(t[np.flatnonzero(m[:, 0])[0]]), float(t[np.flatnonzero(m[:, 0])[-1]]))  # noqa: E731
    assert on(plain) == (0.2, 0.59)
    assert on(held) == (0.2, 0.74)


def test_a_plate_that_pulls_is_left_out_and_a_ringing_one_kept(biped):
    """A plate reading below minus its threshold for longer than its ringing (cross-talk from the loaded plate, as on
    the shared gait-pig-nz.c3d's plates 1 and 3) carries no foot's load: it is left out with a warning, so it adds
    nothing to the foot nearest its CoP.  A 2 ms negative spike (ringing) does not reject a plate."""
    from gaitopt.io.trial import ForcePlate, Trial

    m = biped
    t, kin, p, f, real = _left_heel_plate(m)
    # cross-talk: a scaled copy of a signal that swings -60 .. +60 N, its CoP fixed under the same heel
    ta = np.linspace(0.0, 0.5, 501)  # 1 kHz
    fz = 60.0 * np.sin(2 * np.pi * 4 * ta)
    fx = np.column_stack([0.3 * fz, fz, fz])
    px = np.tile(p[0], (len(ta), 1))
    px[fz < 20.0] = np.nan
    ghost = ForcePlate(2, 2, 1000.0, ta, fx, px, np.zeros(len(ta)), np.full((4, 3), np.nan), fx[::10], px[::10], np.zeros(len(t)))
    trial = Trial(t, (), np.zeros((len(t), 0, 3)), 100.0, forceplates=(real, ghost))
    with pytest.warns(UserWarning, match="force plate 2: .* cannot pull"):
        loads = assign_plates_to_feet(trial, m, kin.q)
    assert np.allclose(loads.f_W[:, 1], f) and np.all(loads.f_W[:, 0] == 0)
    assert [r["plate"] for r in loads.info["rejected_plates"]] == [2]
    # ringing: 2 ms below -threshold after the load; the plate is kept
    fr = np.tile([5.0, 1.0, 300.0], (len(ta), 1))
    fr[300:302, 2] = -40.0
    pr = np.tile(p[0], (len(ta), 1))
    pr[300:302] = np.nan
    ring = ForcePlate(1, 2, 1000.0, ta, fr, pr, np.zeros(len(ta)), np.full((4, 3), np.nan), f, p, np.zeros(len(t)))
    loads = assign_plates_to_feet(Trial(t, (), np.zeros((len(t), 0, 3)), 100.0, forceplates=(ring,)), m, kin.q)
    assert loads.info["rejected_plates"] == [] and np.median(loads.f_W[:, 1, 2]) == pytest.approx(300.0)


def test_a_foot_whose_heel_stands_behind_the_plate_is_flagged_beside_it(biped):
    """beside_plates flags the frames where a foot in contact has an active sole point beyond the margin of every
    loaded plate (heel behind the plate's edge, as on walking2.c3d's left step), and only those."""
    from gaitopt.grf import beside_plates
    from gaitopt.io.trial import ForcePlate

    m = biped
    t = np.linspace(0.0, 0.5, 51)
    q = np.tile(pose(), (len(t), 1))
    kin = Kinematics(t, m.coordinate_names, q, np.zeros_like(q), np.zeros_like(q), "test")
    cs = contact_state(m, kin, True, True)
    P = m.contact_positions(q)
    x_r, x_l = P["r"][0, :, 0], P["l"][0, :, 0]
    y_r, y_l = P["r"][0, :, 1], P["l"][0, :, 1]

    def plate(x0, x1, y0, y1, idx):
        c = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], float)
        f = np.tile([0.0, 0.0, 300.0], (len(t), 1))
        p = np.tile([0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.0], (len(t), 1))
        return ForcePlate(idx, 2, 100.0, t, f, p, np.zeros(len(t)), c, f, p, np.zeros(len(t)))

    ry = (y_r.min() - 0.1, y_r.max() + 0.1)
    ly = (y_l.min() - 0.1, y_l.max() + 0.1)
    # the right foot's heel 5 cm behind its plate's edge; the left heel 1 cm behind its plate's, within the margin
    heel_off = plate(x_r.min() + 0.05, x_r.max() + 0.2, *ry, 1)
    near = plate(x_l.min() + 0.01, x_l.max() + 0.2, *ly, 2)
    beside, d = beside_plates(cs, (heel_off, near))
    assert beside[:, 0].all() and not beside[:, 1].any()
    assert np.allclose(d[:, 0], 0.05, atol=1e-9) and np.allclose(d[:, 1], 0.01, atol=1e-9)
    # a foot off the floor is never flagged
    cs_up = contact_state(m, kin, False, True)
    assert not beside_plates(cs_up, (heel_off, near))[0][:, 0].any()


def test_sole_points_resting_beyond_the_rest_tolerance_are_named_in_a_warning(biped):
    """A sole point whose rest height (median while slow) is farther above the floor than rest_tolerance never becomes
    active (as the left heel points of the shared Eb015pi.c3d, 113-130 mm up: the model's foot is pitched toe-down
    against its marker cluster); detect_contacts says so instead of silently opening the foot's contacts late."""
    from gaitopt.model.model import ContactSpec

    m = biped
    t = np.linspace(0.0, 1.0, 101)
    q = np.tile(pose(), (len(t), 1))
    kin = Kinematics(t, m.coordinate_names, q, np.zeros_like(q), np.zeros_like(q), "test")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cs = detect_contacts(m, kin, floor_height=0.0)
    assert cs.info["rest_above_tolerance"] == {} and cs.in_contact.all()
    c = m.contacts["l"]
    p = np.array(c.p_BC, float)
    heel = [i for i in range(len(p)) if p[i, 0] < 0]  # the two points behind the ankle
    up = np.zeros(3)
    up[2] = 0.12
    p[heel] += up  # in the foot frame of the biped z is up
    raised = m.with_contacts([m.contacts["r"], ContactSpec(c.side, c.body, c.point_names, c.point_bodies, p)])
    assert np.allclose(raised.contact_positions(q)["l"][0, heel, 2], 0.12, atol=1e-6)
    with pytest.warns(UserWarning, match="never become active: foot l"):
        cs = detect_contacts(raised, kin, floor_height=0.0)
    assert cs.info["rest_above_tolerance"] == {"l": [c.point_names[i] for i in heel]}
    assert not cs.point_active[1][:, heel].any() and cs.in_contact.all()


def test_a_plates_many_short_ringing_spikes_are_not_a_pull():
    """plate_pulls is the longest unbroken run below minus the threshold: 40 ringing spikes of 2 ms each (one per
    impact of a long treadmill trial, 80 ms in total) are not a pull; one 20 ms run is."""
    from gaitopt.grf.measured import PULL_MIN_DURATION_S, plate_pulls
    from gaitopt.io.trial import ForcePlate

    rate = 1000.0
    t = np.arange(0.0, 20.0, 1.0 / rate)
    fz = np.full(len(t), 600.0)
    for k in range(40):
        i = int(0.5 * rate * k) + 100
        fz[i:i + 2] = -50.0
    f = np.column_stack([np.zeros(len(t)), np.zeros(len(t)), fz])
    p = np.zeros((len(t), 3))
    plate = ForcePlate(1, 2, rate, t, f, p, np.zeros(len(t)), np.full((4, 3), np.nan), f, p, np.zeros(len(t)))
    assert plate_pulls(plate) == pytest.approx(0.002) and plate_pulls(plate) < PULL_MIN_DURATION_S
    fz2 = fz.copy()
    fz2[5000:5020] = -50.0
    f2 = np.column_stack([np.zeros(len(t)), np.zeros(len(t)), fz2])
    plate2 = ForcePlate(1, 2, rate, t, f2, p, np.zeros(len(t)), np.full((4, 3), np.nan), f2, p, np.zeros(len(t)))
    assert plate_pulls(plate2) == pytest.approx(0.020)
