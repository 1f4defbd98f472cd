"""OpenSim .osim import: agreement with OpenSim itself (FK, marker errors of its IK, inverse dynamics).

Ground truth:
- ``tests/data_osim/opensim_fk_*.json``: OpenSim 4.6's own body poses, joint centres, markers, CoM and
  total mass at the default and random poses (``tests/data_osim/make_opensim_reference.py``, run with the
  ``opensim`` package);
- the shared gait2392 subject01 folder: OpenSim 4.6's IK solution, its marker errors and its ID output;
- when ``import opensim`` works in the test interpreter, OpenSim is also asked directly.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gaitopt.errors import InputFileError, UnsupportedFileError
from gaitopt.frames import R_WO
from gaitopt.model import DependentDof, ExternalWrench, load_model
from gaitopt.model import _spline as fn

DATA = Path(__file__).parent / "data_osim"
S01 = "opensim/gait2392_subject01/"
ID_ROUNDING_TOL = 3e-8  # N·m or N RMS: 10x the rounding of OpenSim's 8-decimal .sto (1e-8/sqrt(12) = 2.9e-9)


# ------------------------------------------------------------------ helpers / fixtures
def _compare_fk(model, ref, tol=1e-9):
    assert model.total_mass == pytest.approx(ref["mass"], abs=1e-3)  # 1 g
    assert model.metadata["opensim_motion_types"] == ref["motion_types"]  # decides which .mot columns are degrees
    worst = 0.0
    for pose in ref["poses"]:
        q = np.array([pose["q"][n] for n in model.coordinate_names])
        P = model.marker_positions(q)
        for k, v in pose["markers"].items():
            worst = max(worst, np.linalg.norm(P[model.marker_index(k)] - R_WO @ np.array(v)))
        jc = model.joint_centers(q)
        assert set(jc) == set(pose["joint_centers"])
        for k, v in pose["joint_centers"].items():
            worst = max(worst, np.linalg.norm(jc[k] - R_WO @ np.array(v)))
        for b, d in pose["bodies"].items():
            X = model.body_pose(q, b)
            worst = max(worst, np.linalg.norm(X[:3, 3] - R_WO @ np.array(d["p"])), np.abs(X[:3, :3] - R_WO @ np.array(d["R"])).max())
        worst = max(worst, np.linalg.norm(model.com_position(q) - R_WO @ np.array(pose["com"])))
    assert worst < tol, worst
    return worst


@pytest.fixture(scope="module")
def s01_model(shared):
    return load_model(shared(S01 + "subject01_simbody.osim"))


@pytest.fixture(scope="module")
def s01_ik(shared, s01_model):
    """OpenSim's IK solution in the model's coordinate order, radians/metres."""
    from gaitopt.io.opensim import read_storage

    ik = read_storage(shared(S01 + "reference_opensim46/subject01_walk1_ik.mot"))
    assert ik.in_degrees
    q = np.column_stack([ik.column(n) for n in s01_model.coordinate_names])
    rot = np.array([u == "rad" for u in s01_model.coordinate_units])
    q[:, rot] = np.deg2rad(q[:, rot])
    return ik.times, q


def _plain_knee(model):
    """The same model with the knee translations frozen at their full-extension values (a plain pin knee)."""
    deps = []
    for d in model.dependents:
        if d.joint.startswith("knee_"):
            c = float(d.f(np.zeros(1))[0])
            f = fn.Constant(c)
            deps.append(DependentDof(d.joint, None, f.f, f.df, f.d2f, f.scalar3))
        else:
            deps.append(d)
    return model.with_dependents(deps)


# ------------------------------------------------------------------ FK against OpenSim
@pytest.mark.parametrize("osim, ref", [("coupler_knee_40000.osim", "opensim_fk_coupler_knee_40000.json"), ("leg_30000.osim", "opensim_fk_leg_30000.json")])
def test_handwritten_models_match_opensim_fk(osim, ref):
    """Every joint type, 3.x and 4.x formats, splines, offsets, couplers: OpenSim's poses to 1e-9 m."""
    _compare_fk(load_model(DATA / osim), json.loads((DATA / ref).read_text()))


def test_subject01_fk_mass_and_joint_centres_match_opensim(s01_model):
    ref = json.loads((DATA / "opensim_fk_subject01.json").read_text())
    _compare_fk(s01_model, ref)
    assert s01_model.total_mass == pytest.approx(72.6, abs=1e-3)
    assert np.allclose(s01_model.gravity_W, [0, 0, -9.80665])
    jc0 = s01_model.joint_centers(s01_model.default_q)
    # default pose: pelvis origin at pelvis_ty (1.015 m) above ground, hips symmetric about the midline
    assert np.allclose(jc0["ground_pelvis"], [0, 0, 1.015], atol=1e-12)
    assert jc0["hip_r"][1] == pytest.approx(-jc0["hip_l"][1]) and jc0["hip_r"][1] < 0  # right is -Y in W


def test_live_opensim_agrees_when_installed(tmp_path):
    osim = pytest.importorskip("opensim")
    path = DATA / "coupler_knee_40000.osim"
    m = osim.Model(str(path))
    s = m.initSystem()
    model = load_model(path)
    rng = np.random.default_rng(3)
    cs = m.getCoordinateSet()
    q = {}
    for i in range(cs.getSize()):
        c = cs.get(i)
        if c.getName() in model.coordinate_names and not c.get_locked(0):
            q[c.getName()] = float(rng.uniform(max(c.getRangeMin(), -1), min(c.getRangeMax(), 1)))
            c.setValue(s, q[c.getName()], False)
    m.assemble(s)
    m.realizePosition(s)
    qa = np.array([cs.get(n).getValue(s) for n in model.coordinate_names])
    P = model.marker_positions(qa)
    for mk in m.getMarkerSet():
        assert np.allclose(P[model.marker_index(mk.getName())], R_WO @ mk.getLocationInGround(s).to_numpy(), atol=1e-9)


# ------------------------------------------------------------------ import details
def test_coordinates_units_ranges_flags_round_trip():
    m = load_model(DATA / "coupler_knee_40000.osim")
    c = {x.name: x for x in m.coordinates}
    assert "knee_angle_r_beta" not in c  # eliminated by the CoordinateCouplerConstraint
    assert m.metadata["coupled_coordinates"]["knee_angle_r_beta"]["independent"] == "knee_angle_r"
    beta = m.eliminated_coordinates(np.array([[0.0] * m.nq, [0.0] * m.nq]) + 0.0)["knee_angle_r_beta"]
    assert beta.shape == (2,) and np.allclose(beta, 0.0)  # the coupler spline passes through (0, 0)
    q = m.default_q.copy()
    q[m.coordinate_index("knee_angle_r")] = 1.0
    assert m.eliminated_coordinates(q)["knee_angle_r_beta"] == pytest.approx(0.95)  # a knot of the coupler spline
    assert c["pelvis_tx"].unit == "m" and c["knee_angle_r"].unit == "rad" and c["el_tx"].unit == "m"
    assert c["hip_flexion_r"].clamped and c["hip_flexion_r"].default == pytest.approx(0.1)
    assert c["mtp_twist_r"].locked and not c["mtp_angle_r"].locked
    assert m.coordinate_limits()["knee_angle_r"] == pytest.approx((0.0, 2.0944))
    assert m.floating_coordinates == ("pelvis_rx", "pelvis_ry", "pelvis_rz", "pelvis_tx", "pelvis_ty", "pelvis_tz")
    assert {mk.name: mk.fixed for mk in m.markers}["KNEE"] is True
    leg = load_model(DATA / "leg_30000.osim")
    assert leg.coordinate_names == ("pelvis_tilt", "pelvis_tx", "pelvis_ty", "hip_flexion_r", "hip_adduction_r", "knee_angle_r", "ankle_angle_r")
    assert dict(zip(leg.coordinate_names, leg.coordinate_units))["pelvis_ty"] == "m"
    assert leg.locked[leg.coordinate_index("ankle_angle_r")]


def test_coupled_patella_jacobian_is_chain_rule():
    """The patella follows f(g(θ)) (joint spline of the coupler spline): J equals finite differences."""
    m = load_model(DATA / "coupler_knee_40000.osim")
    q = m.default_q.copy()
    k = m.coordinate_index("knee_angle_r")
    q[k] = 0.8
    pat = m.marker_index("PAT")
    _, J = m.marker_positions_and_jacobian(q)
    h = 1e-6
    dq = np.zeros(m.nq)
    dq[k] = h
    fd = (m.marker_positions(q + dq) - m.marker_positions(q - dq)) / (2 * h)
    assert np.linalg.norm(fd[pat]) > 1e-3
    assert np.allclose(J[:, :, k], fd, atol=1e-8)
    # all coordinates at once
    rng = np.random.default_rng(0)
    q = m.default_q + rng.uniform(-0.3, 0.3, m.nq)
    _, J = m.marker_positions_and_jacobian(q)
    for i in range(m.nq):
        dq = np.zeros(m.nq)
        dq[i] = h
        fd = (m.marker_positions(q + dq) - m.marker_positions(q - dq)) / (2 * h)
        assert np.allclose(J[:, :, i], fd, atol=1e-7), m.coordinate_names[i]


def test_static_inverse_dynamics_matches_opensim_solver():
    """OpenSim's InverseDynamicsSolver at a random static pose, every joint type of the hand-written model.

    Coupled knee: OpenSim ignores the constraint and reports τ_θ and τ_β apart; gaitopt reports their
    virtual-work sum τ_θ + g'(θ) τ_β.  Ball/Free rotations: OpenSim reports the moment in the parent
    frame, :meth:`Model.to_opensim_generalized_forces` converts.
    """
    ref = json.loads((DATA / "opensim_fk_coupler_knee_40000.json").read_text())["static_id"]
    m = load_model(DATA / "coupler_knee_40000.osim")
    q = np.array([ref["q"][n] for n in m.coordinate_names])
    z = np.zeros((1, m.nq))
    tau = m.inverse_dynamics(q[None], z, z)[0]
    tau_os = m.to_opensim_generalized_forces(q, tau)
    g = m.metadata["coupled_coordinates"]["knee_angle_r_beta"]["function"]
    k = m.coordinate_index("knee_angle_r")
    expected = np.array([ref["tau"][n] for n in m.coordinate_names])
    expected[k] += g.df(q[k : k + 1])[0] * ref["tau"]["knee_angle_r_beta"]
    assert abs(ref["tau"]["knee_angle_r_beta"]) > 1e-3  # the patella term is really exercised
    assert np.allclose(tau_os, expected, atol=1e-9)
    ball = [m.coordinate_index(n) for n in ("sh_y", "sh_z", "pelvis_rz")]
    assert np.abs(tau[ball] - tau_os[ball]).max() > 0.1  # conversion matters for ball joints
    plain = [i for i, n in enumerate(m.coordinate_names) if not n.startswith(("sh_", "pelvis_r"))]
    assert np.array_equal(tau[plain], tau_os[plain])


def test_coupled_generalized_force_is_gradient_of_potential():
    """Static ID under gravity: τ_q = ∂V/∂q, V = -Σ m g·p_cm, through every coupling (virtual work)."""
    m = load_model(DATA / "coupler_knee_40000.osim")
    rng = np.random.default_rng(1)
    q = m.default_q + rng.uniform(-0.4, 0.4, m.nq)
    z = np.zeros((1, m.nq))
    tau = m.inverse_dynamics(q[None], z, z)[0]

    def V(qq):
        return -m.total_mass * float(m.gravity_W @ m.com_position(qq))

    h = 1e-6
    for i in range(m.nq):
        dq = np.zeros(m.nq)
        dq[i] = h
        assert tau[i] == pytest.approx((V(q + dq) - V(q - dq)) / (2 * h), abs=1e-6), m.coordinate_names[i]


def test_fmm_spline_reproduces_cubics_and_extrapolates_linearly():
    x = np.array([-1.0, -0.3, 0.2, 0.9, 1.5, 2.0])
    p = np.poly1d([0.3, -1.0, 0.5, 2.0])
    s = fn.FMMSpline(x, p(x))
    xt = np.linspace(-1, 2, 41)
    assert np.allclose(s.f(xt), p(xt), atol=1e-12)
    assert np.allclose(s.df(xt), p.deriv()(xt), atol=1e-11)
    assert np.allclose(s.d2f(xt), p.deriv(2)(xt), atol=1e-10)
    assert s.f(np.array([3.0]))[0] == pytest.approx(p(2.0) + p.deriv()(2.0) * 1.0)
    for v in (-2.0, -0.3, 0.7, 2.5):
        assert s.scalar3(v) == pytest.approx((s.f(np.array([v]))[0], s.df(np.array([v]))[0], s.d2f(np.array([v]))[0]))


def test_bad_files_raise_specific_errors(tmp_path):
    with pytest.raises(InputFileError, match="not found"):
        load_model(tmp_path / "missing.osim")
    bad = tmp_path / "bad.osim"
    bad.write_text("<OpenSimDocument><Model name='x'><BodySet><objects/></BodySet></Model>")
    with pytest.raises(InputFileError, match="bad.osim"):
        load_model(bad)
    txt = (DATA / "leg_30000.osim").read_text().replace("<PinJoint name=\"ankle_r\">", "<EllipsoidJoint name=\"ankle_r\">").replace("</PinJoint>", "</EllipsoidJoint>")
    ell = tmp_path / "ell.osim"
    ell.write_text(txt)
    with pytest.raises(UnsupportedFileError, match="EllipsoidJoint"):
        load_model(ell)


def test_contacts_derived_from_foot_markers(s01_model, tmp_path):
    m = s01_model
    q = m.default_q
    for side in ("r", "l"):
        c = m.contacts[side]
        assert c.body == f"calcn_{side}" and c.point_names == ("heel_med", "heel_lat", "meta1", "meta5", "toe")
        P = m.contact_positions(q[None])[side][0]
        heel = m.marker_positions(q)[m.marker_index(("R" if side == "r" else "L") + ".Heel")]
        tip = m.marker_positions(q)[m.marker_index(("R" if side == "r" else "L") + ".Toe.Tip")]
        assert P[0, 0] == pytest.approx(heel[0], abs=1e-9)  # heel at the most posterior foot marker
        assert P[4, 0] == pytest.approx(tip[0], abs=1e-9)  # toe at the most anterior one
        assert np.ptp(P[:, 2]) < 0.005  # a flat sole at the default pose
        lateral = -1 if side == "r" else 1  # right is -Y in W
        assert (P[3, 1] - P[2, 1]) * lateral > 0.05  # meta5 lateral of meta1
    # without foot markers (and no toes body) the rule falls back on the calcaneus origin and breadth ratios
    txt = (DATA / "leg_30000.osim").read_text()
    a, b = txt.index("<MarkerSet>"), txt.index("</MarkerSet>")
    bare_path = tmp_path / "bare.osim"
    bare_path.write_text(txt[:a] + "<MarkerSet><objects /></MarkerSet>" + txt[b + len("</MarkerSet>") :])
    bare = load_model(bare_path)
    c = bare.contacts["r"]
    assert bare.markers == () and c.point_bodies == ("calcn_r",) * 5
    heel_x, mtp_x, toe_x = c.p_BC[0, 0], c.p_BC[2, 0], c.p_BC[4, 0]
    assert heel_x == 0.0 and mtp_x > heel_x and toe_x == pytest.approx(mtp_x + 0.35 * (mtp_x - heel_x))
    assert c.p_BC[3, 2] - c.p_BC[2, 2] == pytest.approx(0.38 * (toe_x - heel_x))  # forefoot breadth ratio


# ------------------------------------------------------------------ OpenSim's IK marker errors
def test_marker_errors_at_opensim_ik_solution_match_opensim(shared, s01_model, s01_ik):
    from gaitopt.io.opensim import read_ik_setup, read_storage, read_trc

    m = s01_model
    times, q = s01_ik
    trc = read_trc(shared(S01 + "subject01_walk1.trc"))
    ref = read_storage(shared(S01 + "reference_opensim46/subject01_ik_marker_errors.sto"))
    w = read_ik_setup(shared(S01 + "subject01_Setup_IK.xml")).marker_weights
    names = [k for k, v in w.items() if v > 0 and k in m.marker_names and k in trc.marker_names]
    assert len(names) >= 30
    rows = np.array([int(np.argmin(np.abs(trc.times - t))) for t in times])
    assert np.abs(trc.times[rows] - times).max() < 1e-6
    P = m.marker_positions(q)[:, [m.marker_index(n) for n in names]]
    E = np.linalg.norm(P - trc.p_WM[rows][:, [trc.marker_names.index(n) for n in names]], axis=2)
    n_ok = np.isfinite(E).sum(1)
    rms = np.sqrt(np.nansum(E**2, 1) / n_ok)
    mx = np.nanmax(E, 1)
    # OpenSim's errors (8 decimals) and its coordinates (8 decimals of a degree) are rounded: measured
    # differences 5.8e-9 m (RMS), 1.05e-8 m (max), 5.9e-9 m² (total squared error).
    assert np.abs(rms - ref.column("marker_error_RMS")).max() < 5e-8
    assert np.abs(mx - ref.column("marker_error_max")).max() < 5e-8
    assert np.abs(np.nansum(E**2, 1) - ref.column("total_squared_error")).max() < 5e-8


# ------------------------------------------------------------------ OpenSim's inverse dynamics
def test_inverse_dynamics_matches_opensim_id_tool(shared, s01_model, s01_ik):
    """Same model, OpenSim's IK coordinates filtered like its ID tool, measured GRF: OpenSim's moments."""
    from gaitopt.dynamics.filtering import derivatives_like_opensim, interpolating_spline, opensim_output_times
    from gaitopt.io.opensim import read_grf_mot, read_id_setup, read_storage

    m = s01_model
    times, q = s01_ik
    setup = read_id_setup(shared(S01 + "subject01_Setup_InverseDynamics.xml"))
    ref = read_storage(shared(S01 + "reference_opensim46/subject01_walk1_id.sto"))
    t = opensim_output_times(times, setup.lowpass_cutoff_hz, setup.time_range)
    assert np.abs(t - ref.times).max() < 1e-9 and len(t) == 76
    Q, Qd, Qdd = derivatives_like_opensim(times, q, setup.lowpass_cutoff_hz, at=t)
    wrenches = []
    for L in read_grf_mot(shared(S01 + "subject01_walk1_grf.mot"), shared(S01 + "subject01_walk1_grf.xml")):
        # OpenSim's ExternalForce interpolates plate data with a cubic GCV spline
        sp = [interpolating_spline(L.times, a, 3)(t) for a in (L.p_WP, L.f_W, L.tau_W)]
        wrenches.append(ExternalWrench(L.body, *sp))
    tau = m.inverse_dynamics(Q, Qd, Qdd, wrenches)
    tau_plain = _plain_knee(m).inverse_dynamics(Q, Qd, Qdd, wrenches)
    checked = 0
    for i, n in enumerate(m.coordinate_names):
        col = n + ("_moment" if m.coordinate_units[i] == "rad" else "_force")
        d = tau[:, i] - ref.column(col)
        rms = float(np.sqrt(np.mean(d**2)))
        # The reference has 8 decimals: rounding alone is 1e-8/sqrt(12) = 2.9e-9 RMS.  Measured: at most
        # 3.3e-9 N·m (4.6e-11 N·m/kg, mtp_angle_r) on every coordinate, pelvis residuals included.
        assert rms <= ID_ROUNDING_TOL, f"{col}: RMS difference {rms:.3g} from OpenSim"
        checked += 1
        if n.startswith("knee_angle"):
            # the coupled knee is what makes the agreement: a plain pin knee is far worse (measured 1.95, 1.86 N·m)
            rms_plain = float(np.sqrt(np.mean((tau_plain[:, i] - ref.column(col)) ** 2)))
            assert rms_plain > 1.0
    assert checked == m.nq == 23


def test_filtering_properties():
    from gaitopt.dynamics.filtering import butterworth3_filtfilt, derivatives_like_opensim, opensim_pad

    dt, fc = 0.01, 6.0
    t = np.arange(0, 20, dt)
    y = np.sin(2 * np.pi * fc * t)
    yf = butterworth3_filtfilt(y, dt, fc)
    mid = slice(500, -500)
    assert np.max(np.abs(yf[mid])) == pytest.approx(0.5, abs=0.01)  # |H(fc)|² of a 3rd-order Butterworth
    tp, yp = opensim_pad(t[:10], t[:10] ** 2, 5)
    assert np.allclose(np.diff(tp), dt) and yp[5] == 0.0 and yp[4] == -yp[6]
    # no filtering: the quintic natural spline differentiates a quadratic exactly
    tt = np.linspace(0, 1, 31)
    q, qd, qdd = derivatives_like_opensim(tt, 3 * tt**2 - tt, None, at=tt[3:-3])
    assert np.allclose(qd, 6 * tt[3:-3] - 1, atol=1e-9) and np.allclose(qdd, 6, atol=1e-7)
