"""The dynamically consistent reconstruction (gaitopt.reconstruct) against synthetic truth."""

import dataclasses

import numpy as np
import pytest

from gaitopt.errors import SolveError


@pytest.fixture(scope="module")
def syn():
    from gaitopt.synthetic import make_walking_trial

    return make_walking_trial(duration_s=1.2, n_balance_iterations=2)


@pytest.fixture(scope="module")
def model(syn):
    from gaitopt.model import load_model

    return load_model(syn.model_name, height_m=syn.height_m, mass_kg=syn.mass_kg, markerset=syn.markerset)


def _operator_consistent_plates(model, syn):
    """The true per-foot loads, corrected so that they balance the motion with the solve's own
    difference accelerations (the synthetic truth balances its spline accelerations): the
    difference is added to the more loaded foot, its CoP and free moment recomputed exactly."""
    from gaitopt.grf.wrench import cop_from_wrench, required_wrench
    from gaitopt.reconstruct import difference_operators

    kin, L = syn.kinematics, syn.loads
    D1, D2 = difference_operators(kin.n_frames, float(kin.times[1] - kin.times[0]))
    kfd = dataclasses.replace(kin, qd=np.asarray(D1 @ kin.q), qdd=np.asarray(D2 @ kin.q))
    dW = required_wrench(model, kfd, method="inverse-dynamics", about="origin") - required_wrench(model, kin, method="inverse-dynamics", about="origin")
    z0 = float(np.nanmedian(L.p_WCp[..., 2]))
    f, p, tau = L.f_W.copy(), L.p_WCp.copy(), L.free_moment.copy()
    j = np.argmax(f[:, :, 2], axis=1)
    rows = np.arange(len(f))
    pj = np.nan_to_num(p[rows, j])
    F = f[rows, j] + dW[:, 3:]
    M = np.cross(pj, f[rows, j]) + np.array([0, 0, 1.0]) * tau[rows, j][:, None] + dW[:, :3]
    pc, tc = cop_from_wrench(F, M, z0)
    f[rows, j], p[rows, j], tau[rows, j] = F, pc, tc
    return dataclasses.replace(L, f_W=f, p_WCp=p, free_moment=tau, source="measured")


def test_difference_operators_exact_on_quadratics():
    from gaitopt.reconstruct import difference_operators

    t = np.linspace(0.0, 1.0, 11)
    x = 3.0 * t**2 - 2.0 * t + 1.0
    D1, D2 = difference_operators(len(t), 0.1)
    np.testing.assert_allclose(D1 @ x, 6.0 * t - 2.0, atol=1e-9)
    np.testing.assert_allclose(D2 @ x, 6.0, atol=1e-9)


def test_with_body_inertias_changes_dynamics_and_keeps_through_copies(model):
    m, c, I = model.body_inertia("torso")
    m2 = model.with_body_inertias({"torso": (m + 2.0, c + [0.01, 0.0, 0.0], None)})
    assert m2.total_mass == pytest.approx(model.total_mass + 2.0)
    assert m2.with_markers(keep=m2.marker_names[:4]).total_mass == pytest.approx(model.total_mass + 2.0)
    np.testing.assert_allclose(m2.body_inertia("torso")[2], I, atol=1e-12)
    assert model.body_inertia("torso")[0] == pytest.approx(m)  # the original is unchanged


def test_recovers_perturbed_mass_and_trunk_com_with_plates(model, syn):
    from gaitopt.reconstruct import reconstruct

    plates = _operator_consistent_plates(model, syn)
    shift = np.array([0.02, 0.0, 0.0])
    ch = {b: (mb * 1.05, cb + (shift if b == "torso" else 0.0), Ib * 1.05) for b in model.body_names for mb, cb, Ib in [model.body_inertia(b)]}
    wrong = model.with_body_inertias(ch)
    r = reconstruct(wrong, syn.trial, syn.kinematics, measured=plates)
    print("recovered", r.parameters["total_mass_kg"], r.parameters["trunk_com_offset_m"], r.info["marker_rms_m"], r.info["solve_time_s"])
    assert r.info["converged"]
    # The true mass and trunk CoM are recovered from a model 5 % too heavy with the trunk CoM 2 cm off.
    assert r.parameters["total_mass_kg"]["after"] == pytest.approx(model.total_mass, rel=0.01)
    assert r.parameters["trunk_com_offset_m"][0] == pytest.approx(-shift[0], abs=0.004)
    # ... without moving the kinematics away from the (exact) markers
    assert r.info["marker_rms_m"]["after"] < 3e-3  # measured 1.5 mm: priors and the sole-contact penalties pull a little
    # Residuals vanish (inverse dynamics of the written q, differentiated by the same operator).
    inner = slice(1, -1)
    bw = r.model.total_mass * 9.80665
    assert np.max(np.linalg.norm(r.joint_loads.residual_force_W[inner], axis=1)) < 1e-3 * bw
    assert np.max(np.linalg.norm(r.joint_loads.residual_moment_W[inner], axis=1)) < 1e-3 * bw
    np.testing.assert_allclose(r.kinematics.qdd[2:-2], (r.kinematics.q[4:] - 2 * r.kinematics.q[2:-2] + r.kinematics.q[:-4]) * 0 +
                               np.diff(r.kinematics.q, 2, axis=0)[1:-1] / (r.kinematics.times[1] - r.kinematics.times[0]) ** 2, rtol=1e-9, atol=1e-9)


def test_without_plates_forces_are_physical_and_residuals_vanish(model, syn):
    from gaitopt.reconstruct import reconstruct

    r = reconstruct(model, syn.trial, syn.kinematics, estimate_parameters=False)
    bw = model.total_mass * 9.80665
    inner = slice(1, -1)
    assert np.max(np.linalg.norm(r.joint_loads.residual_force_W[inner], axis=1)) < 1e-3 * bw
    for f, a in zip(r.point_forces, r.point_active):
        assert np.all(f[..., 2] >= -1e-6 * bw)  # unilateral
        assert np.all(np.linalg.norm(f[..., :2], axis=-1) <= 0.5 * np.sqrt(2) * f[..., 2] + 1e-6 * bw)  # friction pyramid
        assert np.all(f[~a] == 0.0)  # no force off contact
    # The total ground force is the one the (nearly unchanged) motion needs: close to the truth.
    err = np.abs(r.loads.f_W.sum(axis=1) - syn.loads.f_W.sum(axis=1))[inner, 2]
    assert np.sqrt(np.mean(err**2)) < 0.05 * bw
    assert r.info["max_rotation_rms_change_deg"] < 5.0


def test_plates_out_of_sync_raise(model, syn):
    from gaitopt.reconstruct import reconstruct

    L = syn.loads
    k = 10  # 0.1 s late
    late = dataclasses.replace(L, f_W=np.roll(L.f_W, k, axis=0), p_WCp=np.roll(L.p_WCp, k, axis=0), free_moment=np.roll(L.free_moment, k, axis=0))
    with pytest.raises(SolveError, match="synchronisation"):
        reconstruct(model, syn.trial, syn.kinematics, measured=late, max_iterations=3)


def test_public_names_documented():
    import inspect

    import gaitopt.reconstruct as mod

    for n in mod.__all__:
        obj = getattr(mod, n)
        if inspect.isfunction(obj):
            assert "Parameters" in (inspect.getdoc(obj) or ""), n
        elif inspect.isclass(obj):
            assert inspect.getdoc(obj), n


def test_segment_mass_scale_factors_move_the_wrong_segments(model, syn):
    """Both thighs 20 % too heavy (the rest true): their own scale factors take most of the error back."""
    from gaitopt.reconstruct import reconstruct

    plates = _operator_consistent_plates(model, syn)
    thighs = ("femur_r", "femur_l")
    wrong = model.with_body_inertias({b: (1.2 * m, None, 1.2 * I) for b in thighs for m, _, I in [model.body_inertia(b)]})
    r = reconstruct(wrong, syn.trial, syn.kinematics, measured=plates, segment_masses=thighs)
    p = r.parameters
    print("segments", p["segment_scale_factors"], p["total_mass_kg"], {b: p["segment_mass_kg"][b] for b in thighs})
    assert set(p["segment_scale_factors"]) == set(thighs) and set(p["segment_mass_kg"]) == set(model.body_names)
    for b in thighs:
        true, before, after = model.body_inertia(b)[0], p["segment_mass_kg"][b]["before"], p["segment_mass_kg"][b]["after"]
        assert before == pytest.approx(1.2 * true)
        # measured: 12.23 kg -> 10.51 / 10.67 kg, true 10.20 kg (the 0.1 prior sd keeps a little of the error)
        assert abs(after - true) < 0.3 * abs(before - true), b
        assert p["segment_mass_scale"][b] == pytest.approx(p["mass_scale"] * p["segment_scale_factors"][b])
        assert r.model.body_inertia(b)[0] == pytest.approx(after)
    assert p["total_mass_kg"]["after"] == pytest.approx(model.total_mass, rel=0.01)  # measured 72.38 kg, true 72.0
    assert r.info["marker_rms_m"]["after"] < 3e-3
    with pytest.raises(ValueError, match="segment_masses"):
        reconstruct(model, syn.trial, syn.kinematics, measured=plates, segment_masses=("no_such_body",))
