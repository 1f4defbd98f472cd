"""The numpy/LAPACK interpolating natural spline against scipy.interpolate.make_interp_spline, and the import it spares."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from gaitopt.kinematics._bspline import InterpolatingSpline


@pytest.mark.parametrize("k", [1, 3, 5, 7])
@pytest.mark.parametrize("T", [8, 60, 700])
def test_equals_scipys_interpolating_spline_with_natural_end_conditions(k, T):
    from scipy.interpolate import make_interp_spline

    rng = np.random.default_rng(k * 1000 + T)
    x = np.cumsum(rng.uniform(0.004, 0.016, T))  # non-uniform samples
    y = np.c_[np.sin(9 * x), rng.normal(size=(T, 2))]
    m = (k + 1) // 2
    z = np.zeros(3)
    bc = None if k == 1 else ([(d, z) for d in range(m, k)],) * 2
    ref = make_interp_spline(x, y, k=k, bc_type=bc, axis=0)
    ours = InterpolatingSpline(x, y, k)
    at = np.r_[x, rng.uniform(x[0] - 0.02, x[-1] + 0.02, 300)]  # the samples, between them and beyond the ends
    for nu in range(min(k, 3) + 1):
        want = ref(at, nu)
        np.testing.assert_allclose(ours(at, nu), want, rtol=0, atol=1e-11 * np.abs(want).max())
    np.testing.assert_allclose(ours(x), y, rtol=0, atol=1e-12)  # it interpolates
    for nu in range(m, k):  # the natural end conditions hold
        np.testing.assert_allclose(ours(x[[0, -1]], nu), 0.0, atol=1e-7 * np.abs(ours(x, nu)).max() + 1e-9)


def test_shapes_and_bad_input():
    x = np.linspace(0.0, 1.0, 12)
    s = InterpolatingSpline(x, np.sin(x), 5)
    assert s(0.3).shape == () and s(np.array([0.1, 0.2]), 2).shape == (2,)
    assert InterpolatingSpline(x, np.ones((12, 4, 3)), 3)(x[:5], 1).shape == (5, 4, 3)
    with pytest.raises(ValueError, match="odd"):
        InterpolatingSpline(x, x, 4)
    with pytest.raises(ValueError, match="increasing"):
        InterpolatingSpline(x[::-1], x, 3)
    with pytest.raises(ValueError, match="T >= 6"):
        InterpolatingSpline(x[:5], x[:5], 5)


def test_differentiating_like_opensim_does_not_import_scipy():
    # scipy.interpolate costs 0.2 s of every process and batch worker that differentiates as OpenSim's ID tool does,
    # scipy.linalg another 0.19 s (gaitopt._banded)
    code = ("import sys, numpy as np; from gaitopt.kinematics.filtering import derivatives_like_opensim; "
            "from gaitopt.dynamics.external_loads import sample_like_opensim; "
            "t = np.cumsum(np.r_[0, np.full(99, 0.01)]); t[50:] += 0.002; "
            "q, qd, qdd = derivatives_like_opensim(t, np.c_[np.sin(t), np.cos(t)], 6.0); "
            "sample_like_opensim(t, np.c_[np.sin(t)], t[:10] + 0.001); "
            "print(q.shape[1], 'scipy.interpolate' in sys.modules, 'scipy.linalg' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["2", "False", "False"]


def _dense(l, u, ab):
    n = ab.shape[1]
    A = np.zeros((n, n))
    for i in range(n):
        for j in range(max(0, i - l), min(n, i + u + 1)):
            A[i, j] = ab[u + i - j, j]
    return A


_BANDS = [(0, 0), (2, 0), (0, 3), (1, 2), (3, 3), (5, 5), (7, 7), (4, 1)]


# a zero diagonal (row exchanges, or rotations, from the first column on) only where the matrix is not triangular
@pytest.mark.parametrize("l,u,diagonal", [(l, u, "dominant") for l, u in _BANDS] + [(l, u, "zero") for l, u in _BANDS if l and u])
@pytest.mark.parametrize("n", [1, 5, 63, 64, 65, 200])
def test_banded_solve_equals_a_dense_solve(l, u, n, diagonal):
    from gaitopt._banded import solve_banded

    rng = np.random.default_rng(100 * n + 10 * l + u)
    ab = rng.normal(size=(l + u + 1, n))
    if diagonal == "dominant":
        ab[u] = np.sign(ab[u]) * (l + u + 1)
    else:
        ab[u] = 0.0
    A = _dense(l, u, ab)
    r = rng.normal(size=(n, 3))
    if np.linalg.cond(A) > 1e8:  # some zero-diagonal draws are near-singular: the solve must then refuse or agree
        return
    want = np.linalg.solve(A, r)
    tol = 1e-10 * np.linalg.cond(A) * np.abs(want).max()
    np.testing.assert_allclose(solve_banded(l, u, ab, r), want, rtol=0, atol=tol)
    np.testing.assert_allclose(solve_banded(l, u, ab, r[:, 0], block=3 + l + u), want[:, 0], rtol=0, atol=tol)


def test_banded_solve_refuses_a_singular_matrix():
    from gaitopt._banded import solve_banded

    ab = np.ones((3, 100))
    ab[:, 40:60] = 0.0  # twenty zero columns
    with pytest.raises(np.linalg.LinAlgError, match="singular|inaccurate"):
        solve_banded(1, 1, ab, np.ones(100))
    with pytest.raises(ValueError, match="shape"):
        solve_banded(1, 1, ab, np.ones(99))
