"""The trajectory IK's banded normal-matrix solve against the sparse assembly it replaces."""

import numpy as np
import pytest
import scipy.sparse as sp

from gaitopt.kinematics.trajectory import _NormalBand, _band_to_sparse, _second_difference


def _sparse_reference(H_blocks, Lpen, fx, mu):
    """The damped, held normal matrix as the sparse assembly builds it (block diagonal + penalty)."""
    T, nq, _ = H_blocks.shape
    rows = (np.arange(T)[:, None, None] * nq + np.arange(nq)[None, :, None]).repeat(nq, axis=2)
    cols = (np.arange(T)[:, None, None] * nq + np.arange(nq)[None, None, :]).repeat(nq, axis=1)
    H = sp.coo_matrix((H_blocks.reshape(-1), (rows.reshape(-1), cols.reshape(-1))), shape=(T * nq, T * nq)).tocsr() + Lpen
    diag = H.diagonal()
    keep = sp.diags((~fx).astype(float))
    return (keep @ H @ keep + sp.diags(np.where(fx, 1.0, mu * np.maximum(diag, 1e-12)))).toarray()


def _problem(rng, T, nq, full_lambda, definite=True):
    J = rng.normal(size=(T, 2 * nq, nq))
    J[0, :, 0] = 0.0  # a coordinate no marker sees at the first frame: the damping's floor (with T < 3, no penalty either)
    H_blocks = np.einsum("tri,trj->tij", J, J)
    if not definite:
        H_blocks = -H_blocks
    A = rng.normal(size=(nq, nq))
    Lam = A @ A.T if full_lambda else np.diag(rng.uniform(0.5, 2.0, nq))
    D = _second_difference(T)
    Lpen = sp.kron((D.T @ D).tocsr(), sp.csr_matrix(Lam), format="csr")
    fx = rng.uniform(size=T * nq) < 0.2
    return H_blocks, Lpen, fx


@pytest.mark.parametrize("full_lambda, T", [(False, 9), (True, 9), (False, 2), (True, 1)])
def test_band_is_the_sparse_assembly_entry_for_entry_and_solves_it(full_lambda, T):
    rng = np.random.default_rng(3)
    nq, mu = 4, 1e-3
    H_blocks, Lpen, fx = _problem(rng, T, nq, full_lambda)
    band = _NormalBand(T, nq, Lpen)
    assert band.width == (nq - 1 if T < 3 else 3 * nq - 1 if full_lambda else 2 * nq)
    ref = _sparse_reference(H_blocks, Lpen, fx, mu)
    got = _band_to_sparse(band.matrix(H_blocks, fx, mu)).toarray()
    np.testing.assert_array_equal(got, ref)  # the same floating-point operations, not merely close
    rhs = np.where(fx, 0.0, rng.normal(size=T * nq))
    x = band.solve(H_blocks, fx, mu, rhs)
    np.testing.assert_allclose(x, np.linalg.solve(ref, rhs), rtol=0, atol=1e-10 * np.abs(x).max())
    assert np.all(x[fx] == 0.0)


def test_band_solve_falls_back_to_lu_when_not_positive_definite():
    rng = np.random.default_rng(4)
    T, nq, mu = 6, 3, 1e-6
    H_blocks, Lpen, fx = _problem(rng, T, nq, False, definite=False)
    band = _NormalBand(T, nq, Lpen)
    ref = _sparse_reference(H_blocks, Lpen, fx, mu)
    assert np.linalg.eigvalsh(ref).min() < 0  # Cholesky must fail here
    rhs = rng.normal(size=T * nq)
    x = band.solve(H_blocks, fx, mu, rhs)
    np.testing.assert_allclose(ref @ x, rhs, rtol=0, atol=1e-9 * np.abs(rhs).max())
