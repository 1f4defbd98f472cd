"""The dynamically consistent reconstruction (gaitopt.reconstruct) against synthetic truth."""

import dataclasses

import re
import warnings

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
    accelerations, those of the natural quintic spline OpenSim's ID fits (the synthetic truth balances a not-a-knot
    quintic spline; they differ near the ends): the difference is added to the more loaded foot, its CoP and free
    moment recomputed exactly."""
    from gaitopt.grf.wrench import cop_from_wrench, required_wrench
    from gaitopt.reconstruct import SplineDerivatives

    kin, L = syn.kinematics, syn.loads
    qd, qdd = SplineDerivatives(kin.n_frames, float(kin.times[1] - kin.times[0])).derivatives(kin.q)
    kfd = dataclasses.replace(kin, qd=qd, qdd=qdd)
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


def _natural_quintic(t, y, nu):
    """The nu-th derivative at the samples of the interpolating quintic spline with zero third and fourth derivatives
    at both ends (OpenSim's GCVSplineSet(5, ...) with zero error variance), by scipy's own construction."""
    from scipy.interpolate import make_interp_spline

    z = np.zeros(y.shape[1:])
    return make_interp_spline(t, y, k=5, bc_type=([(3, z), (4, z)], [(3, z), (4, z)])).derivative(nu)(t)


@pytest.mark.parametrize("T", [6, 7, 40])
def test_spline_derivatives_are_the_natural_quintic_spline(T):
    from gaitopt.reconstruct import SplineDerivatives

    rng = np.random.default_rng(T)
    dt = 0.01
    t = 0.3 + dt * np.arange(T)
    y = rng.normal(size=(T, 3))
    S = SplineDerivatives(T, dt)
    qd, qdd = S.derivatives(y)
    np.testing.assert_allclose(qd, _natural_quintic(t, y, 1), rtol=1e-9, atol=1e-9 * np.abs(qd).max())
    np.testing.assert_allclose(qdd, _natural_quintic(t, y, 2), rtol=1e-9, atol=1e-9 * np.abs(qdd).max())
    c = S.coefficients(y)
    np.testing.assert_allclose(S.B0 @ c, y, atol=1e-12)  # interpolating
    assert np.abs(S.E @ c).max() < 1e-7 * np.abs(qdd).max() / dt**2  # natural ends
    # exact on quadratics (the natural end conditions do not bend them)
    x = 3.0 * t**2 - 2.0 * t + 1.0
    np.testing.assert_allclose(S.derivatives(x)[1], 6.0, rtol=1e-8)
    with pytest.raises(ValueError, match="6 frames"):
        SplineDerivatives(5, dt)


def test_spline_end_basis_spans_the_natural_splines():
    from gaitopt.reconstruct import SplineDerivatives

    T, dt = 30, 0.01
    S = SplineDerivatives(T, dt)
    N = S.N.toarray()
    assert N.shape == (S.n, T)
    assert np.abs(S.E @ N).max() < 1e-12 * np.abs(S.E).max()  # every c = N z has natural ends
    assert np.linalg.cond((S.B0 @ S.N).toarray()) < 100  # and every q is one such spline (measured 7.5 at T = 71)
    assert max(np.ptp(np.flatnonzero(col)) for col in N.T) <= 4  # local: each column spans at most five coefficients
    rng = np.random.default_rng(3)
    y = rng.normal(size=(T, 2))
    z = np.linalg.solve((S.B0 @ S.N).toarray(), y)
    np.testing.assert_allclose(S.N @ z, S.coefficients(y), atol=1e-9)


def test_banded_factor_solves_a_bordered_banded_system():
    import scipy.sparse as sp

    from gaitopt.reconstruct.consistent import _BandedFactor

    rng = np.random.default_rng(0)
    n, k, nb = 60, 3, 2
    A = sp.random(n + nb, n + nb, density=0.0, random_state=0).tolil()
    for i in range(n):
        for j in range(max(0, i - k), i + 1):
            A[i, j] = rng.normal()
    A[n:, :] = rng.normal(size=(nb, n + nb))  # the border couples to every variable
    A = A.tocsr()
    H = (A.T @ A + sp.identity(n + nb)).tocsr()
    perm = rng.permutation(n)  # banded in the order `order`, given scrambled
    P = sp.identity(n + nb, format="csr")[np.r_[perm, np.arange(n, n + nb)]]
    Hs = (P.T @ H @ P).tocsr()
    order = np.argsort(perm)
    F = _BandedFactor(Hs, order, np.arange(n, n + nb))
    b = rng.normal(size=(n + nb, 3))
    np.testing.assert_allclose(Hs @ F.solve(b), b, atol=1e-9)
    with pytest.raises(np.linalg.LinAlgError):
        _BandedFactor(-Hs, order, np.arange(n, n + nb))


def test_band_layout_is_reused_only_for_the_same_pattern():
    """A QP with the sparsity pattern of the last one reuses its band layout (same object, same band); another pattern
    gets its own; the factor of a matrix is the same either way."""
    import scipy.sparse as sp

    from gaitopt.reconstruct.consistent import _BandedFactor, _BandLayout, _Reuse

    rng = np.random.default_rng(1)
    n = 30
    rows, cols = np.nonzero(np.abs(np.subtract.outer(np.arange(n), np.arange(n))) <= 2)
    order, border = np.arange(n), np.zeros(0, int)
    reuse = _Reuse()
    a = _BandLayout.reused(order, border, rows, cols, n, reuse)
    assert _BandLayout.reused(order.copy(), border, rows.copy(), cols.copy(), n, reuse) is a
    b = _BandLayout.reused(order, border, rows[:-1], cols[:-1], n, reuse)  # one entry fewer: another pattern
    assert b is not a and _BandLayout.reused(order, border, rows, cols, n, reuse) is not a
    assert _BandLayout.reused(order, border, rows, cols, n, _Reuse()) is not _BandLayout.reused(order, border, rows, cols, n, reuse)
    M = rng.normal(size=(n, n))
    vals = (M + M.T + 10.0 * np.eye(n))[rows, cols]  # symmetric, positive definite on the band
    for x, y in zip(_BandLayout(order, border, rows, cols, n).assemble(vals), _BandLayout.reused(order, border, rows, cols, n, reuse).assemble(vals)):
        np.testing.assert_array_equal(x, y)
    H = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    reuse = _Reuse()
    x1 = _BandedFactor(H, order, border, reuse).solve(np.ones(n))
    x2 = _BandedFactor(H, order, border, reuse).solve(np.ones(n))  # the second with the reused layout
    x3 = _BandedFactor(H, order, border).solve(np.ones(n))
    np.testing.assert_array_equal(x1, x2)
    np.testing.assert_array_equal(x1, x3)
    np.testing.assert_allclose(H @ x1, np.ones(n), atol=1e-10)


def test_wrench_jacobians_match_finite_differences(model, syn):
    """The frame-by-frame Jacobians of the floating-base wrench (one Drake context, exact in q̈) against forward
    differences of the wrench itself, and the analytic trunk CoM columns against central differences."""
    from gaitopt.reconstruct import SplineDerivatives
    from gaitopt.reconstruct.consistent import _Dynamics

    q = np.asarray(syn.kinematics.q, float)[10:16]
    qd, qdd = SplineDerivatives(len(q), 0.01).derivatives(q)
    dyn = _Dynamics(model, "torso")
    mdl = dyn.model(np.array([0.02, 0.01, -0.01, 0.005]))
    W0 = dyn.wrench(mdl, None, q, qd, qdd)
    A, B, C = dyn.jacobians(mdl, None, q, qd, qdd)
    # the base evaluation handed to the linearisation is wrench()'s and floating_map()'s, to the last bit
    (A2, B2, C2), W_base, JT_base = dyn.jacobians_and_base(mdl, None, q, qd, qdd)
    np.testing.assert_array_equal(W_base, W0)
    np.testing.assert_array_equal(JT_base, dyn.floating_map(mdl, q))
    for x, y in ((A, A2), (B, B2), (C, C2)):
        np.testing.assert_array_equal(x, y)
    rng = np.random.default_rng(1)
    for J, k, h in ((A, 0, 1e-6), (B, 1, 1e-4), (C, 2, 1.0)):
        for i in rng.choice(model.nq, 6, replace=False):
            x = [q, qd, qdd]
            x[k] = x[k].copy()
            x[k][:, i] += h
            fd = (dyn.wrench(mdl, None, *x) - W0) / h
            np.testing.assert_allclose(J[:, :, i], fd, rtol=0, atol=1e-7 * np.abs(W0).max())
    m, c, I = mdl.body_inertia("torso")
    cols = dyn.parameter_jacobian(mdl, np.zeros(4), q, W0, qd, qdd)[:, :, 1:4]
    for j in range(3):
        e = 1e-3 * np.eye(3)[j]
        fd = (dyn.wrench(mdl.with_body_inertias({"torso": (m, c + e, I)}), None, q, qd, qdd)
              - dyn.wrench(mdl.with_body_inertias({"torso": (m, c - e, I)}), None, q, qd, qdd)) / 2e-3
        np.testing.assert_allclose(cols[:, :, j], fd, atol=1e-8 * np.abs(fd).max() + 1e-9)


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
    calls = []
    r = reconstruct(wrong, syn.trial, syn.kinematics, measured=plates, progress=lambda done, total: calls.append((done, total)))
    # one progress call per SQP iteration, counting up to the iteration cap
    assert calls == [(k + 1, 20) for k in range(r.info["iterations"])]
    assert r.info["stationarity_certified"]  # ended at the step of an exactly solved QP
    print("recovered", r.parameters["total_mass_kg"], r.parameters["trunk_com_offset_m"], r.info["marker_rms_m"], r.info["solve_time_s"])
    assert r.info["converged"]
    assert r.info["options"]["jerk_rolloff"] is False  # with measured loads the correction's prior is trajectory IK's
    # The true mass and trunk CoM are recovered from a model 5 % too heavy with the trunk CoM 2 cm off.
    assert r.parameters["total_mass_kg"]["after"] == pytest.approx(model.total_mass, rel=0.01)
    assert r.parameters["trunk_com_offset_m"][0] == pytest.approx(-shift[0], abs=0.004)
    # ... without moving the kinematics away from the (exact) markers
    assert r.info["marker_rms_m"]["after"] < 3e-3  # measured 1.5 mm: priors and the sole-contact penalties pull a little
    # Residuals vanish (inverse dynamics of the written q, differentiated as OpenSim's ID does).
    inner = slice(1, -1)
    bw = r.model.total_mass * 9.80665
    # measured with the spline accelerations: RMS 0.08 N; max 0.88 N (0.12 % BW) at 0.69 s, the right toe-off, where the
    # plate reads under the 20 N plate threshold and the toe's free point forces are weakly determined
    F = np.linalg.norm(r.joint_loads.residual_force_W[inner], axis=1)
    assert np.sqrt(np.mean(F**2)) < 2e-4 * bw and F.max() < 2e-3 * bw
    assert np.max(np.linalg.norm(r.joint_loads.residual_moment_W[inner], axis=1)) < 1e-3 * bw
    np.testing.assert_allclose(r.kinematics.qdd, _natural_quintic(r.kinematics.times, r.kinematics.q, 2), rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(r.kinematics.qd, _natural_quintic(r.kinematics.times, r.kinematics.q, 1), rtol=1e-7, atol=1e-8)


def test_without_plates_free_forces_are_physical_and_residuals_vanish(model, syn):
    """no_plate_loads="free" (not the default): free point forces at the feet in contact."""
    from gaitopt.reconstruct import reconstruct

    r = reconstruct(model, syn.trial, syn.kinematics, no_plate_loads="free")
    # every QP reaches its certified minimum (feasible, multipliers of the right sign): measured 15-21 rounds per QP
    assert all(h["qp_settled"] for h in r.info["history"])
    # without measured loads the body parameters are not estimated by default (the free forces would absorb them)
    assert r.parameters["estimated"] is False and r.parameters["total_mass_kg"]["after"] == pytest.approx(model.total_mass, rel=1e-12)
    bw = model.total_mass * 9.80665
    inner = slice(1, -1)
    # Without plates the EOM hold to within what the (unestimated) segment masses and trunk CoM allow (their prior
    # propagated to the wrench): measured 1.21 N RMS, 5.32 N max (0.17 / 0.75 % BW); with the 0.1 % BW sd of the
    # with-plates solve they were 0.003 N RMS.
    res_f = np.linalg.norm(r.joint_loads.residual_force_W[inner], axis=1)
    assert np.sqrt(np.mean(res_f**2)) < 5e-3 * bw and np.max(res_f) < 1.5e-2 * bw
    for f, a in zip(r.point_forces, r.point_active):
        assert np.all(f[..., 2] >= -1e-6 * bw)  # unilateral
        assert np.all(np.linalg.norm(f[..., :2], axis=-1) <= 0.5 * np.sqrt(2) * f[..., 2] + 1e-6 * bw)  # friction pyramid
        assert np.all(f[~a] == 0.0)  # no force off contact
    # The total ground force is the one the (nearly unchanged) motion needs: close to the truth.
    # measured: RMS 0.87 % BW with the jerk roll-off of the correction (jerk_rolloff; 1.34 without); before it, 1.34 % BW
    # with the force-rate penalty at contact ends (rate_ends; 2.00 % BW without) and the contact penalties softened to what the input kinematics show at each point (3.47 % BW with the strict 5 mm / 0.05 m/s for
    # every point the detection puts in contact), the spline
    # accelerations OpenSim's ID takes, the split's force-rate prior and the friction facets' multiplier check
    err = np.abs(r.loads.f_W.sum(axis=1) - syn.loads.f_W.sum(axis=1))[inner, 2]
    assert np.sqrt(np.mean(err**2)) < 0.03 * bw
    # exact kinematics stay nearly unchanged: measured 0.86 deg RMS largest coordinate change (2.55 with strict penalties)
    assert r.info["max_rotation_rms_change_deg"] < 1.5
    # The correction's prior rolls off above the IK cut-off (jerk_rolloff, the default without plates): each foot's
    # vertical force nearer the truth than with trajectory IK's acceleration penalty alone (measured 4.27/4.58 against
    # 5.07/5.54 % BW RMS, total vertical 0.87 against 1.34 % BW)
    assert r.info["options"]["jerk_rolloff"] is True
    r0 = reconstruct(model, syn.trial, syn.kinematics, no_plate_loads="free", jerk_rolloff=False)
    foot_err = lambda rec: [np.sqrt(np.mean((rec.loads.f_W[:, j, 2] - syn.loads.f_W[:, syn.loads.sides.index(s), 2]) ** 2))
                            for j, s in enumerate(rec.loads.sides)]
    assert all(a < b for a, b in zip(foot_err(r), foot_err(r0)))
    assert all(e < 0.05 * bw for e in foot_err(r))


def test_without_plates_split_loads_are_the_known_loads(model, syn):
    """Without measured loads the default (no_plate_loads="split"): the split's per-foot loads are the feet's known loads
    (as plates are with plates), so the consistent loads equal the split's and the new kinematics obey the floating-base
    equations with them."""
    from gaitopt.grf import estimate_grf
    from gaitopt.reconstruct import reconstruct

    est = estimate_grf(model, syn.kinematics, trunk="as-is")
    r = reconstruct(model, syn.trial, syn.kinematics, estimated=est)
    assert r.info["options"]["known_loads"] == "split" and r.info["n_point_force_variables"] == 0
    # the body parameters stay at the model's (the split's total force comes from the same model's mass)
    assert r.parameters["estimated"] is False and r.parameters["total_mass_kg"]["after"] == pytest.approx(model.total_mass, rel=1e-12)
    np.testing.assert_allclose(r.loads.f_W, est.f_W, rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.loads.free_moment, est.free_moment, rtol=0, atol=1e-9)
    loaded = est.f_W[:, :, 2] > 1.0
    np.testing.assert_allclose(r.loads.p_WCp[loaded], est.p_WCp[loaded], rtol=0, atol=1e-9)
    bw = model.total_mass * 9.80665
    inner = slice(1, -1)
    # residuals of the written kinematics with the split's loads (inverse dynamics on the spline's q-dot, q-ddot);
    # measured 0.07 % BW RMS, 0.15 % BW peak force, 1.31 N·m RMS moment, against 5.92 N·m with the input kinematics
    F = np.linalg.norm(r.joint_loads.residual_force_W[inner], axis=1)
    M = np.linalg.norm(r.joint_loads.residual_moment_W[inner], axis=1)
    assert np.sqrt(np.mean(F**2)) < 5e-3 * bw and F.max() < 1e-2 * bw
    from gaitopt.dynamics import inverse_dynamics

    M0 = np.linalg.norm(inverse_dynamics(model, syn.kinematics, est).residual_moment_W[inner], axis=1)
    assert np.sqrt(np.mean(M**2)) < 0.5 * np.sqrt(np.mean(M0**2))
    # kinematic changes within the limits (measured +2.7 mm marker RMS, 1.06 deg largest coordinate change)
    assert r.info["marker_rms_m"]["after"] - r.info["marker_rms_m"]["before"] < 0.005
    assert r.info["max_rotation_rms_change_deg"] < 5.0


def test_qp_reuse_on_the_same_matrices_changes_no_number(model, syn, monkeypatch):
    """A QP on the last QP's matrices (the second-order correction's, beside its iteration's) takes their reduced
    Hessian and first factorisation from the solve's record: its answer is the one computed afresh, to the last bit."""
    import gaitopt.reconstruct.consistent as C
    from gaitopt.grf import estimate_grf

    est = estimate_grf(model, syn.kinematics, trunk="as-is")
    seen = []
    real = C._solve_active_set

    def record(*a, **k):
        if not seen:
            seen.append((a, k, set(a[7])))
        return real(*a, **k)

    monkeypatch.setattr(C, "_solve_active_set", record)
    C.reconstruct(model, syn.trial, syn.kinematics, estimated=est)
    a, k, fs = seen[0]
    assert isinstance(k.get("reuse"), C._Reuse)  # the solve passes its record

    def solve(reuse):
        args = list(a)
        args[7] = set(fs)  # the held facets, changed in place by the solve
        return real(*args, **{**k, "reuse": reuse})[0]

    reuse = C._Reuse()
    x1 = solve(reuse)
    Hu = reuse.qp[4][2]
    x2 = solve(reuse)  # the same Hmat and Aeom: reused
    assert reuse.qp[4][2] is Hu
    x3 = solve(None)  # nothing recorded or reused
    fresh = C._Reuse()
    x4 = solve(fresh)
    assert fresh.qp[4][2] is not Hu
    for x in (x2, x3, x4):
        np.testing.assert_array_equal(x, x1)


def test_segment_masses_without_measured_loads_is_refused(model, syn):
    from gaitopt.errors import MissingDataError
    from gaitopt.reconstruct import reconstruct

    with pytest.raises(MissingDataError, match="segment_masses .* needs measured loads"):
        reconstruct(model, syn.trial, syn.kinematics, segment_masses=["torso"])


def test_plates_out_of_sync_raise(model, syn):
    from gaitopt.reconstruct import reconstruct

    L = syn.loads
    k = 10  # 0.1 s late
    late = dataclasses.replace(L, f_W=np.roll(L.f_W, k, axis=0), p_WCp=np.roll(L.p_WCp, k, axis=0), free_moment=np.roll(L.free_moment, k, axis=0))
    with pytest.raises(SolveError, match="synchronisation"):
        reconstruct(model, syn.trial, syn.kinematics, measured=late, max_iterations=3)


def test_an_unconverged_solve_says_where_its_last_iterate_stands(model, syn):
    # how far the iterate had to leave the markers, the largest coordinate change and the mass: a solve that must move
    # far from them to balance the loads points at loads and markers that disagree
    from gaitopt.reconstruct import reconstruct

    joints = np.array([u == "rad" and not n.startswith("pelvis") for n, u in zip(model.coordinate_names, model.coordinate_units)])
    wobble = 0.03 * np.sin(np.linspace(0, 6 * np.pi, len(syn.kinematics.times)))[:, None] * joints  # joints 0.03 rad off
    kin = dataclasses.replace(syn.kinematics, q=syn.kinematics.q + wobble)
    with pytest.raises(SolveError, match="did not converge in 1 iterations") as e:
        reconstruct(model, syn.trial, kin, measured=syn.loads, max_iterations=1)
    m = re.search(r"at the last iterate the marker RMS is ([\d.]+) mm \(the input kinematics' ([\d.]+)\), the largest coordinate "
                  r"change ([\d.]+) deg RMS \((\w+)\), the mass ([\d.]+) kg \(([\d.]+) given, ([+-][\d.]+) prior sd\)", str(e.value))
    assert m, str(e.value)
    assert float(m.group(2)) > 5 and float(m.group(3)) > 0 and m.group(4) in model.coordinate_names
    assert abs(float(m.group(6)) - model.total_mass) < 0.05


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
        # measured: 12.23 kg -> 10.87 / 10.80 kg, true 10.20 kg (the 0.1 prior sd keeps a third of the error; 10.51 /
        # 10.67 kg with central differences and the trunk CoM's long-axis component free)
        assert abs(after - true) < 0.4 * abs(before - true), b
        assert p["segment_mass_scale"][b] == pytest.approx(p["mass_scale"] * p["segment_scale_factors"][b])
        assert r.model.body_inertia(b)[0] == pytest.approx(after)
    assert p["total_mass_kg"]["after"] == pytest.approx(model.total_mass, rel=0.01)  # measured 72.38 kg, true 72.0
    assert r.info["marker_rms_m"]["after"] < 3e-3
    from gaitopt.errors import ModelError

    with pytest.raises(ModelError, match="segment_masses"):
        reconstruct(model, syn.trial, syn.kinematics, measured=plates, segment_masses=("no_such_body",))


def _shifted(L, k):
    """The loads ``k`` frames late (the first frames unloaded): plates and markers out of sync."""
    f, p, tau = np.roll(L.f_W, k, axis=0), np.roll(L.p_WCp, k, axis=0), np.roll(L.free_moment, k, axis=0)
    f[:k], tau[:k] = 0.0, 0.0
    return dataclasses.replace(L, f_W=f, p_WCp=p, free_moment=tau)


def test_plates_out_of_sync_by_300ms_raise_naming_the_cause(model, syn):
    from gaitopt.errors import GaitoptError
    from gaitopt.reconstruct import reconstruct

    k = int(round(0.3 / float(syn.kinematics.times[1] - syn.kinematics.times[0])))
    with pytest.raises(GaitoptError, match="synchronisation") as e:
        reconstruct(model, syn.trial, syn.kinematics, measured=_shifted(syn.loads, k))
    print(e.value)
    assert isinstance(e.value, SolveError) and "\n" not in str(e.value)


def test_a_loaded_plate_under_no_foot_raises(model, syn):
    """The right foot's measured load moved 0.5 m sideways (a plate no foot stands on): refused before any solve."""
    from gaitopt.reconstruct import reconstruct

    L = syn.loads
    p = L.p_WCp.copy()
    p[:, 0, 1] += 0.5
    with pytest.raises(SolveError, match="under no foot") as e:
        reconstruct(model, syn.trial, syn.kinematics, measured=dataclasses.replace(L, p_WCp=p), max_iterations=1)
    assert f"{L.sides[0]} foot" in str(e.value)


def test_friction_facets_with_negative_multiplier_are_dropped():
    from gaitopt.reconstruct.consistent import _facets_to_drop

    mu = 0.5
    fr = np.array([[1, 0, -mu], [-1, 0, -mu], [0, 1, -mu], [0, -1, -mu]], float)
    held = {(0, k) for k in range(4)} | {(1, k) for k in range(4)} | {(2, 0)}
    # point 0: the cost falls as it is loaded (gradient -z): held at f = 0 wrongly, all its facets go;
    # point 1: the cost falls as it pulls (+z): the four facets push back with positive multipliers, kept;
    # point 2: on facet 0 (f_x = mu f_z), the cost wants more f_x: kept; point 3 holds nothing
    grad = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert _facets_to_drop(held, set(), fr, grad) == {(0, k) for k in range(4)}
    # on facet 0 with the cost wanting less f_x, the facet does not push back: dropped
    assert _facets_to_drop({(2, 0)}, set(), fr, np.array([[0, 0, 0], [0, 0, 0], [1.0, 0.0, 0.0]])) == {(2, 0)}


def test_pyramid_projection_is_the_nearest_feasible_force():
    from gaitopt.reconstruct.consistent import _project_pyramid

    mu = 0.6
    fr = np.array([[1, 0, -mu], [-1, 0, -mu], [0, 1, -mu], [0, -1, -mu]], float)
    rng = np.random.default_rng(3)
    F = rng.normal(size=(500, 3))
    P = _project_pyramid(F, mu)
    assert np.max(P @ fr.T) <= 1e-12  # feasible
    inside = np.all(F @ fr.T <= 0, axis=1)
    np.testing.assert_array_equal(P[inside], F[inside])  # a feasible force is kept
    # no feasible force is nearer (first-order optimality of a projection onto a convex set: (F - P)·(G - P) <= 0)
    G = _project_pyramid(rng.normal(size=(500, 3)) * 2.0, mu)
    assert np.max(np.einsum("ij,ij->i", F - P, G - P)) <= 1e-12
    np.testing.assert_allclose(_project_pyramid(np.array([[0.0, 0.0, -1.0]]), mu), 0.0)  # pulling: the apex


class _QuadraticMerit:
    """A stand-in for the SQP's true objective over one coordinate x (no forces): the QP's model
    m(x) = ½(x − c)²; its true value ``true(x)`` (default: the model itself)."""

    def __init__(self, center, true=None):
        self.center, self.true = float(center), true

    def model(self, x):
        return 0.5 * float(x[0] - self.center) ** 2

    def x_of(self, f_pts):
        return np.zeros(1)

    def value(self, q, f_pts, theta):
        x = float(q[0, 0])
        return (self.true(x) if self.true else self.model(np.r_[x])), np.zeros((1, 6))


def _step(merit, x_qp):
    """_take_step on a one-coordinate problem from x = 0 with the QP's answer ``x_qp`` (trust region not binding)."""
    from types import SimpleNamespace

    from gaitopt.reconstruct.consistent import _take_step

    pb = SimpleNamespace(T=1, nq=1, BW=1.0)
    lay = SimpleNamespace(nf=0, nx=1, off_f=1, off_th=1, off_r=1)
    S = SimpleNamespace(trust_region=10.0)
    none = np.zeros((1, 0), bool)
    phi0 = merit.value(np.zeros((1, 1)), None, None)[0]
    qn, fn, thn, dq, scale, rec = _take_step(pb, lay, np.array([x_qp]), none, none.copy(), np.zeros((1, 1)), np.zeros((1, 0, 3)),
                                             np.zeros(4), 0, S, merit, phi0)
    return float(qn[0, 0]), scale, rec, phi0


def test_step_is_shortened_until_the_true_cost_decreases():
    """The SQP's step is a Gauss-Newton step: where the true cost curves up faster than the model (here it rises beyond
    x = 0.3 while the model's minimum is at x = 1), the full step increases it.  The line search halves it until the
    true cost decreases (Armijo); without it the full step was taken (the wandering of issue 14)."""
    true = lambda x: 0.5 * (x - 1.0) ** 2 + 20.0 * max(0.0, x - 0.3) ** 2
    x, scale, rec, phi0 = _step(_QuadraticMerit(1.0, true), 1.0)
    assert true(1.0) > phi0  # the full step would increase the true cost
    assert rec["accepted"] and true(x) < phi0 and scale < 1.0 and rec["trials"] > 1
    assert rec["t_model"] == 1.0  # the QP's answer is the model's minimum: a full SQP step, only shortened


def test_an_inexact_qp_answer_is_not_taken_in_full_nor_called_stationary():
    """When the QP's active set stops short of its minimum its answer can be worse in the model than the current point
    (Eb015pi from its 7th iteration): the step goes to the model's minimum on the segment towards it, and the point is
    not counted as stationary."""
    from gaitopt.reconstruct.consistent import _segment_minimum_is_full

    merit = _QuadraticMerit(0.25)  # the model's minimum at x = 0.25; the "QP" answers x = 1
    x, scale, rec, phi0 = _step(merit, 1.0)
    assert merit.model(np.ones(1)) > phi0  # the answer is worse than the current point
    assert rec["accepted"] and x == pytest.approx(0.25)
    assert rec["t_model"] == pytest.approx(0.25) and not _segment_minimum_is_full(rec)


def _pyramid_qp(seed, T=12, P=5):
    """A small QP of the consistent solve's form (:func:`_solve_active_set`): one coordinate, ``P`` sole points in
    contact at every frame whose forces must meet a required wrench per interior frame (the EOM residual weighted 1e6,
    as the 0.1 %BW sd does) that asks for more friction than the pyramids give, force magnitude and rate priors."""
    import scipy.sparse as sp
    from types import SimpleNamespace

    from gaitopt.frames import skew
    from gaitopt.reconstruct.consistent import _layout
    from gaitopt.reconstruct.spline import SplineDerivatives

    rng = np.random.default_rng(seed)
    nq, dt = 1, 0.01
    pb = SimpleNamespace(T=T, nq=nq, dt=dt, spl=SplineDerivatives(T, dt), src="small", interior=np.arange(1, T - 1),
                         prob=SimpleNamespace(lower=np.full(nq, -np.inf), upper=np.full(nq, np.inf)))
    lay = _layout(pb, np.ones((T, P), bool), 0)
    a_, b_ = lay.fidx[:-1].ravel(), lay.fidx[1:].ravel()
    i3 = np.arange(3 * len(a_))
    Dr = sp.csr_matrix((np.r_[-np.ones(len(i3)), np.ones(len(i3))],
                        (np.r_[i3, i3], np.r_[(3 * a_[:, None] + np.arange(3)).ravel(), (3 * b_[:, None] + np.arange(3)).ravel()])),
                       shape=(len(i3), 3 * lay.nf))
    Hf = 1e-3 * sp.identity(3 * lay.nf) + 10.0 * (Dr.T @ Dr)
    Hmat = sp.block_diag([1e2 * sp.identity(T * nq), sp.csc_matrix((pb.spl.n * nq,) * 2), Hf, 1e6 * sp.identity(lay.n_r)], format="csc")
    rows, cols, vals = [], [], []
    p = rng.normal(size=(P, 3)) * [0.1, 0.05, 0.0]
    for j, t in enumerate(pb.interior):
        for pt in range(P):
            M = np.concatenate([-skew(p[pt]), -np.eye(3)])
            a, b = np.nonzero(M)
            rows += list(6 * j + a)
            cols += list(lay.off_f + 3 * lay.fidx[t, pt] + b)
            vals += list(M[a, b])
        rows += list(6 * j + np.arange(6))
        cols += [t * nq] * 6
        vals += list(rng.normal(size=6))
    rows += list(range(lay.n_r))
    cols += list(lay.off_r + np.arange(lay.n_r))
    vals += [1.0] * lay.n_r
    Aeom = sp.csr_matrix((vals, (rows, cols)), shape=(lay.n_r, lay.N))
    rhs = (rng.normal(size=(len(pb.interior), 6)) * [0.05, 0.05, 0.02, 0.6, 0.6, 0.3] - [0, 0, 0, 0, 0, 1]).ravel()
    S = SimpleNamespace(mu=0.5, facet_heading=0.0, mass_bound=0.1, com_bound_m=0.05, segment_bound=0.3, known_loads="free")
    par = SimpleNamespace(n_theta=0, dyn=SimpleNamespace(segments=()))
    return pb, lay, Hmat, np.zeros(lay.N), Aeom, rhs, S, par


def _osqp_minimum(pb, lay, Hmat, gvec, Aeom, rhs, mu):
    """The same QP solved by OSQP to 1e-10 (with polish) in the unreduced variables: the EOM rows, ``dq = B0 dc`` and
    the natural end conditions (``dc`` in the range of ``N``) as equalities, the pyramids' facets as inequalities."""
    import osqp
    import scipy.sparse as sp
    from scipy.linalg import null_space

    T, n_c = pb.T, pb.spl.n
    E = null_space(pb.spl.N.toarray().T).T
    Z = lambda r, c: sp.csr_matrix((r, c))  # noqa: E731
    nrest = lay.N - lay.off_f
    spline = sp.hstack([sp.identity(T), -pb.spl.B0, Z(T, nrest)])
    ends = sp.hstack([Z(len(E), T), sp.csr_matrix(E), Z(len(E), nrest)])
    fr = np.array([[1, 0, -mu], [-1, 0, -mu], [0, 1, -mu], [0, -1, -mu]], float)
    facets = sp.hstack([Z(4 * lay.nf, lay.off_f), sp.kron(sp.identity(lay.nf), fr), Z(4 * lay.nf, lay.N - lay.off_th)])
    A = sp.vstack([Aeom, spline, ends, facets], format="csc")
    neq = A.shape[0] - 4 * lay.nf
    lo = np.r_[rhs, np.zeros(neq - len(rhs)), np.full(4 * lay.nf, -np.inf)]
    hi = np.r_[rhs, np.zeros(neq - len(rhs)), np.zeros(4 * lay.nf)]
    solver = osqp.OSQP()
    solver.setup(sp.csc_matrix(Hmat), gvec, A, lo, hi, eps_abs=1e-10, eps_rel=1e-10, max_iter=200000, polishing=True, verbose=False)
    res = solver.solve(raise_error=True)
    assert res.info.status == "solved"
    x = res.x
    return 0.5 * x @ (Hmat @ x) + gvec @ x


@pytest.mark.parametrize("seed", [0, 2])
def test_qp_reaches_its_minimum_where_the_primal_dual_active_set_cycles(seed):
    """On a small QP of the solve's form with the EOM coupling the points' forces, the add-all/drop-all active set
    cycled (the earlier scheme: unsettled after 41-42 rounds, its answer 4.5 % / 0.02 % above the minimum for seeds
    0 / 2); the interior point and its crossover settle in two solves on OSQP's minimum."""
    from gaitopt.reconstruct.consistent import _solve_active_set

    pb, lay, Hmat, gvec, Aeom, rhs, S, par = _pyramid_qp(seed)
    x, n_as, _, settled, n_ip = _solve_active_set(pb, lay, Hmat, gvec, Aeom, rhs, np.ones(1, bool), set(), np.zeros(4),
                                            np.zeros((pb.T, 1)), par, S, None, 0, np.zeros((lay.nf, 3)))
    cost = 0.5 * x @ (Hmat @ x) + gvec @ x
    F = x[lay.off_f:lay.off_th].reshape(-1, 3)
    assert settled
    assert np.max(np.abs(F[:, :2]) - S.mu * F[:, 2:]) <= 1e-12  # inside the pyramids
    np.testing.assert_allclose(x[lay.off_r:], rhs - Aeom[:, :lay.off_r] @ x[:lay.off_r], atol=1e-12)  # r as defined
    ref = _osqp_minimum(pb, lay, Hmat, gvec, Aeom, rhs, S.mu)
    assert cost <= ref * (1 + 1e-7)
    assert cost >= ref * (1 - 1e-6)  # (OSQP's own answer is feasible only to its tolerance)


def test_interior_point_matches_the_exact_minimum_of_a_bounded_qp():
    """The interior point on a random strictly convex QP with box and coupled inequalities: converged, its cost within
    its duality gap of the exact minimum (the equality-constrained minimiser on the active set it identifies, which
    meets every inequality and whose multipliers are all non-negative)."""
    import scipy.sparse as sp

    from gaitopt.reconstruct.consistent import _interior_point

    rng = np.random.default_rng(1)
    n = 40
    Ab = sp.diags([rng.normal(size=n - k) for k in range(3)], [0, 1, 2], format="csr")
    H = (Ab.T @ Ab + 0.1 * sp.identity(n)).tocsr()  # banded, half-bandwidth 2
    g = rng.normal(size=n) * 5
    C = sp.vstack([sp.identity(n), -sp.identity(n), sp.diags([np.ones(n - 1), -np.ones(n - 1)], [0, 1], shape=(n - 1, n))], format="csr")
    d = np.r_[np.full(n, 1.0), np.full(n, 1.0), np.full(n - 1, 0.5)]
    u, lam, s, conv, k = _interior_point(H, g, C, d, np.arange(n), np.zeros(0, int), np.zeros(n), 1e-9)
    assert conv and k < 40
    act = np.flatnonzero(lam > s)
    Ca = C[act].toarray()
    K = np.block([[H.toarray(), Ca.T], [Ca, np.zeros((len(act), len(act)))]])
    sol = np.linalg.solve(K, np.r_[-g, d[act]])
    u_ex, lam_ex = sol[:n], sol[n:]
    assert np.max(C @ u_ex - d) <= 1e-10 and np.min(lam_ex) >= -1e-10  # KKT: the exact minimum
    q = lambda v: 0.5 * v @ (H @ v) + g @ v  # noqa: E731
    assert q(u_ex) - 1e-12 <= q(u) <= q(u_ex) + float(s @ lam) + 1e-9
    np.testing.assert_allclose(u, u_ex, atol=1e-5)


def test_a_result_far_from_the_kinematics_or_the_mass_is_warned_about(model, syn):
    # plates reading 8 % heavy: the solve balances them with a heavier body (4 prior sds), which it says
    from gaitopt.reconstruct import reconstruct

    L = _operator_consistent_plates(model, syn)
    heavy = dataclasses.replace(L, f_W=1.08 * L.f_W, free_moment=1.08 * L.free_moment)
    with pytest.warns(UserWarning, match=r"body parameters went far from their priors: the mass scale 1\.0[6-8]\d \(\+[34]\.\d prior sd; "
                                         r"total mass 72\.0 -> 7[6-8]\.\d kg\)"):
        rec = reconstruct(model, syn.trial, syn.kinematics, measured=heavy)
    assert rec.info["converged"]
    with warnings.catch_warnings(record=True) as caught:  # the plates as they are: no such warning
        warnings.simplefilter("always")
        reconstruct(model, syn.trial, syn.kinematics, measured=L)
    assert not [w for w in caught if "moved far" in str(w.message) or "far from their priors" in str(w.message)]


class _ValleyMerit:
    """Two coordinates (u, v) from (0, 0): prior ½h((u − 1)² + v²) and a stiff residual r = v − βu² (weight w), whose
    Gauss-Newton model at the origin is r ≈ v: the model's step (1, 0) leaves the valley v = βu², the true cost rises
    there although the model predicts a decrease (the Maratos effect; the split mode's bilinear ∂M/∂q·dq·dq̈ term)."""

    h, w, beta = 1.0, 100.0, 0.5

    def __init__(self):
        import scipy.sparse as sp

        self.Ae = sp.csr_matrix(np.array([[0.0, -1.0]]))  # the QP's residual r = rhs − Ae x = v (rhs = 0)

    def model(self, x):
        return 0.5 * self.h * ((x[0] - 1.0) ** 2 + x[1] ** 2) + 0.5 * self.w * x[1] ** 2

    def x_of(self, f_pts):
        return np.zeros(2)

    def value(self, q, f_pts, theta):
        u, v = q[0]
        r = v - self.beta * u**2
        return 0.5 * self.h * ((u - 1.0) ** 2 + v**2) + 0.5 * self.w * r**2, np.array([[-r]])  # eom/BW = −r (one residual row)


def test_second_order_correction_follows_a_curved_valley():
    """Where the full Gauss-Newton step's true decrease is poor, the EOM residual's remainder along it is cancelled by the
    same QP (second-order correction): on the valley the corrected full step is taken and lands near the valley's floor,
    where the plain line search only halves the step."""
    from types import SimpleNamespace

    from gaitopt.reconstruct.consistent import _take_step

    m = _ValleyMerit()
    pb = SimpleNamespace(T=1, nq=2, BW=1.0, prob=SimpleNamespace(lower=np.full(2, -10.0), upper=np.full(2, 10.0)))
    lay = SimpleNamespace(nf=0, nx=2, off_f=2, off_th=2, off_r=2)
    S = SimpleNamespace(trust_region=10.0)
    none = np.zeros((1, 0), bool)
    phi0 = m.value(np.zeros((1, 2)), None, None)[0]

    def correction(b, q_s):  # the QP without gradient for residual b: (hI + w AᵀA) p = w Aᵀ b
        A = m.Ae.toarray()
        return np.linalg.solve(m.h * np.eye(2) + m.w * A.T @ A, m.w * A.T @ b)

    def step(corr):
        return _take_step(pb, lay, np.array([1.0, 0.0]), none, none.copy(), np.zeros((1, 2)), np.zeros((1, 0, 3)), np.zeros(4), 0, S, m,
                          phi0, correction=corr, rhs=np.zeros(1))

    assert m.value(np.array([[1.0, 0.0]]), None, None)[0] > phi0  # the model's full step raises the true cost
    q_plain, *_, scale_plain, rec_plain = step(None)
    q_soc, *_, scale_soc, rec_soc = step(correction)
    phi_plain, phi_soc = m.value(q_plain, None, None)[0], m.value(q_soc, None, None)[0]
    assert rec_plain["accepted"] and scale_plain < 1.0 and not rec_plain.get("corrected", False)
    assert rec_soc["accepted"] and rec_soc["corrected"] and scale_soc == 1.0
    assert phi_soc < 0.5 * phi_plain and phi0 - phi_soc >= 0.25 * rec_soc["predicted_decrease"]  # 0.124 against 0.330
    assert abs(q_soc[0, 1] - m.beta * q_soc[0, 0] ** 2) < 0.01  # near the valley's floor


def test_a_foot_partly_beside_its_plate_gets_free_forces_at_the_points_off_it(model, syn):
    """With plates, a foot whose plate outline leaves some of its sole points off (the right heel 28-52 mm behind the
    edge in the first stance) keeps the plate's load and gets free point forces at those points only (the plate may read
    part of its load); with the plate's full reading here they stay small, and the loads written are the plate's plus
    theirs."""
    from gaitopt.reconstruct import reconstruct

    plates = _operator_consistent_plates(model, syn)
    pl = next(p for p in syn.trial.forceplates if np.nanmean(p.p_WCp[p.f_W[:, 2] > 20.0, 1]) < 0)  # the right foot's
    corners = np.array([[0.25, -0.4, 0.0], [1.6, -0.4, 0.0], [1.6, 0.0, 0.0], [0.25, 0.0, 0.0]])
    trial = dataclasses.replace(syn.trial, forceplates=tuple(dataclasses.replace(p, corners_W=corners) if p is pl else p
                                                             for p in syn.trial.forceplates))
    r = reconstruct(model, trial, syn.kinematics, measured=plates)
    assert r.info["converged"]
    assert r.info["n_point_force_variables"] > 0  # none where every foot on a plate lies over it (the other tests)
    on = r.loads.info["on_plate"]
    j = r.loads.sides.index("r")
    bw = model.total_mass * 9.80665
    k = plates.sides.index("r")
    extra = r.loads.f_W[on[:, j], j] - plates.f_W[on[:, j], k]
    assert np.abs(extra).max() > 0.0  # the heel's free forces are in the written loads
    assert np.sqrt(np.mean(extra[:, 2] ** 2)) < 0.02 * bw  # and small: the plate reads the whole load here
    inner = slice(1, -1)
    F = np.linalg.norm(r.joint_loads.residual_force_W[inner], axis=1)
    assert np.sqrt(np.mean(F**2)) < 5e-3 * bw


def _moved_lab(trial, loads, angle, offset):
    """The trial and its per-foot loads in a lab turned by ``angle`` (rad) about the vertical, its origin moved by
    ``offset`` (m): every position ``R p + d``, every force and moment ``R f``."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    d = np.asarray(offset, float)

    def at(p):
        return p @ R.T + d

    def plate(fp):
        return dataclasses.replace(fp, f_W=fp.f_W @ R.T, p_WCp=at(fp.p_WCp), corners_W=at(fp.corners_W),
                                   f_W_resampled=fp.f_W_resampled @ R.T, p_WCp_resampled=at(fp.p_WCp_resampled),
                                   m_W=None if fp.m_W is None else fp.m_W @ R.T,
                                   baseline_W=None if fp.baseline_W is None else np.r_[R @ fp.baseline_W[:3], R @ fp.baseline_W[3:]])

    moved = dataclasses.replace(trial, p_WM=at(trial.p_WM), forceplates=tuple(plate(fp) for fp in trial.forceplates))
    return moved, dataclasses.replace(loads, f_W=loads.f_W @ R.T, p_WCp=at(loads.p_WCp))


def test_the_consistent_solve_is_the_same_in_a_lab_turned_and_moved(model, syn):
    """PiG_Motion3_FF re-expressed in a lab turned 37° with its origin 5.8 m away gave a residual moment of 3.3 against
    1.5 N·m and hip moments up to 50 N·m apart: the EOM residual was weighted about the world origin (a residual
    force weighed more the further the lab's origin), the floor's speed was the stance feet's per-axis median (3 cm/s
    overground, kept though the detection found a still floor) and the friction facets lay along the lab's axes."""
    from gaitopt.kinematics import solve_trajectory
    from gaitopt.reconstruct import reconstruct

    moved, loads = _moved_lab(syn.trial, syn.loads, np.radians(37.0), [3.0, -5.0, 0.0])
    out = []
    for trial, L in ((syn.trial, syn.loads), (moved, loads)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            kin = solve_trajectory(model, trial)
            out.append((kin, reconstruct(model, trial, kin, measured=L)))
    (k0, r0), (k1, r1) = out
    joints = [i for i, c in enumerate(model.coordinate_names) if c not in model.floating_coordinates]
    ik_change = np.max(np.abs(k1.q[:, joints] - k0.q[:, joints]))  # the plain IK's own difference (its smoothing)
    assert np.max(np.abs(r1.kinematics.q[:, joints] - r0.kinematics.q[:, joints])) <= 2 * ik_change + 1e-4
    tau0, tau1 = r0.joint_loads.tau[:, joints], r1.joint_loads.tau[:, joints]
    assert np.max(np.abs(tau1 - tau0)) <= 0.01 * np.max(np.abs(tau0))
    m0 = np.sqrt(np.mean(np.sum(r0.joint_loads.residual_moment_W[1:-1] ** 2, axis=1)))
    m1 = np.sqrt(np.mean(np.sum(r1.joint_loads.residual_moment_W[1:-1] ** 2, axis=1)))
    assert m1 == pytest.approx(m0, rel=0.05, abs=0.05)
    assert r1.info["options"]["facet_heading_rad"] == pytest.approx(r0.info["options"]["facet_heading_rad"] + np.radians(37.0), abs=1e-3)


def _noisy(trial, sd_m, seed=0):
    rng = np.random.default_rng(seed)
    p = np.asarray(trial.p_WM, float)
    return dataclasses.replace(trial, p_WM=p + rng.normal(scale=sd_m, size=p.shape))


def test_marker_noise_sd_is_the_scatter_about_each_markers_offset(model, syn):
    """The with-plates marker scale comes from the trial: injected noise is found, a constant offset is not noise."""
    from gaitopt.kinematics import IKProblem
    from gaitopt.reconstruct.consistent import _marker_noise_sd

    prob = IKProblem(model, syn.trial.marker_names)
    q = np.asarray(syn.kinematics.q, float)
    for sd in (0.002, 0.008):
        targets, w = prob.targets(np.asarray(_noisy(syn.trial, sd).p_WM, float)[: len(q)])
        assert _marker_noise_sd(prob, q, targets, w) == pytest.approx(sd, rel=0.05)
        # every marker shifted by its own constant offset (a placement error): the same scale
        off = np.random.default_rng(1).normal(scale=0.03, size=(1, targets.shape[1], 3))
        assert _marker_noise_sd(prob, q, targets + off, w) == pytest.approx(_marker_noise_sd(prob, q, targets, w), rel=1e-9)
        # weights 4x: the sd of a weight-1 marker 2x, the weighted cost unchanged
        assert _marker_noise_sd(prob, q, targets, 4.0 * w) == pytest.approx(2.0 * _marker_noise_sd(prob, q, targets, w), rel=1e-12)


def test_the_consistent_solve_does_not_depend_on_a_common_factor_of_the_marker_weights(model, syn):
    """IK's weights are relative; with plates the consistent solve's answer must not change when all are scaled."""
    from gaitopt.reconstruct import reconstruct

    plates = _operator_consistent_plates(model, syn)
    trial = _noisy(syn.trial, 0.004)
    names = list(trial.marker_names)
    r1 = reconstruct(model, trial, syn.kinematics, measured=plates, marker_weights={n: 1.0 for n in names})
    r10 = reconstruct(model, trial, syn.kinematics, measured=plates, marker_weights={n: 10.0 for n in names})
    assert r10.info["options"]["marker_sd_m"] == pytest.approx(np.sqrt(10.0) * r1.info["options"]["marker_sd_m"], rel=1e-9)
    # before the scale was estimated, a weight-1 marker's sd was 1 cm whatever the weights: coordinates 10x stiffer
    np.testing.assert_allclose(r10.kinematics.q, r1.kinematics.q, atol=1e-7)
    assert r10.parameters["total_mass_kg"]["after"] == pytest.approx(r1.parameters["total_mass_kg"]["after"], rel=1e-7)


def _horizontally_biased(model, syn, amp_bw):
    """The measured loads with a 2 Hz fore-aft force of ``amp_bw`` BW shared by the loaded feet (a plate artefact)."""
    L = syn.loads
    f = L.f_W.copy()
    on = np.nan_to_num(f[:, :, 2]) > 20.0
    share = on / np.maximum(on.sum(axis=1, keepdims=True), 1)
    f[:, :, 0] += amp_bw * model.total_mass * 9.81 * np.sin(2 * np.pi * 2.0 * syn.kinematics.times)[:, None] * share
    return dataclasses.replace(L, f_W=f)


def test_a_solve_stationary_off_the_equations_of_motion_is_continued_with_a_stiffer_penalty(model, syn, monkeypatch):
    # stiff markers (0.1 mm) against loads with a 6 %BW artefact: the first solve stops 14 sds off the equations of motion
    # (more than the 10 of 1 %BW), which had been a SolveError; stiffening the penalty twice balances them
    import gaitopt.reconstruct.consistent as C
    from gaitopt.reconstruct import reconstruct

    biased = _horizontally_biased(model, syn, 0.06)
    with pytest.warns(UserWarning, match=r"equations of motion 1\d standard deviations off .*solved again with their penalty .*stiffer, "
                                         r"it converged [\d.]+ sds off"):
        r = reconstruct(model, syn.trial, syn.kinematics, measured=biased, marker_sd_m=1e-4)
    c = r.info["eom_penalty_continuation"]
    assert c["first_solve_eom_residual_sd"] > C.EOM_RESIDUAL_SD_LIMIT and 1 <= c["steps"] <= C.CONTINUATION_STEPS and c["penalty_scale"] > 2
    assert r.info["converged"] and r.info["history"][-1]["eom_residual_sd"] <= C.EOM_RESIDUAL_SD_LIMIT
    # the same solve without the continuation is refused, naming the residual
    monkeypatch.setattr(C, "CONTINUATION_STEPS", 0)
    with pytest.raises(SolveError, match="stationary with the equations of motion 1\\d standard deviations off"):
        reconstruct(model, syn.trial, syn.kinematics, measured=biased, marker_sd_m=1e-4)
    # a solve that converges at once has no continuation
    assert reconstruct(model, syn.trial, syn.kinematics, measured=syn.loads).info["eom_penalty_continuation"] is None
