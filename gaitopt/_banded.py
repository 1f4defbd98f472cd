"""Banded linear systems in numpy alone: what ``scipy.linalg.solve_banded`` does, without importing ``scipy.linalg``.

``scipy.linalg`` costs about 0.19 s of import in a process that already has numpy and Drake (scipy's array-API layer
clones numpy's namespace, which loads ``numpy.testing`` and ``numpy.f2py``).  The OpenSim-like path (per-frame IK,
ID with measured loads: what ``gaitopt batch --outputs ik-id`` runs) needs linear algebra only for its interpolating
splines (:mod:`gaitopt.kinematics._bspline`), so a batch worker on that path would pay the import for a few
milliseconds of work; 0.19 s is a third of such a worker's start-up and more than one trial's whole run.

Method: banded QR by blocks of ``b`` columns (Golub & Van Loan, *Matrix Computations*, 4th ed., 5.2 and 4.3): the
rows that reach a block's columns (its new rows and the rows left over from the block before, at most ``l + u``
columns wide beyond it) are reduced by one dense Householder QR of that panel (LAPACK ``geqrf``/``orgqr`` through
``numpy.linalg.qr``); its first ``b`` rows are the block's rows of the triangular factor, the rest carry on to the next
block; then back substitution.  Orthogonal elimination needs no pivoting, so any non-singular banded matrix is solved
stably (a block LU that pivots only inside its blocks is not enough: the spline systems' end-condition rows make some
of their leading blocks singular).  Rows are first scaled to a largest entry of one (a spline system's derivative
rows are ``h⁻ᵏ`` times its interpolation rows), so that a diagonal entry of the triangular factor below 1e-13 means
a matrix singular to working precision, which is refused; and the residual ``‖A x − r‖`` is checked against the
data's scale, a :class:`numpy.linalg.LinAlgError` raised beyond rounding, so that an inaccurate answer is never
returned silently.
"""

from __future__ import annotations

import numpy as np

__all__ = ["solve_banded"]


def _product(l: int, u: int, ab: np.ndarray, x: np.ndarray) -> tuple:
    """``A @ x`` for ``A`` in ``ab`` storage, and ``|A| @ |x|`` (the scale of its rounding error)."""
    n = ab.shape[1]
    y = np.zeros_like(x)
    s = np.zeros_like(x)
    for d, i0, i1 in _diagonals(l, u, n):
        a = ab[u - d, i0 + d:i1 + d, None]
        y[i0:i1] += a * x[i0 + d:i1 + d]
        s[i0:i1] += np.abs(a) * np.abs(x[i0 + d:i1 + d])
    return y, s


def _diagonals(l: int, u: int, n: int):
    """``(d, i0, i1)`` per diagonal ``d`` with rows: ``A[i, i + d] = ab[u - d, i + d]`` for ``i0 <= i < i1``."""
    return [(d, max(0, -d), min(n, n - d)) for d in range(-l, u + 1) if min(n, n - d) > max(0, -d)]


def solve_banded(l: int, u: int, ab: np.ndarray, rhs: np.ndarray, block: int | None = None) -> np.ndarray:
    """Solve ``A x = rhs`` for a banded ``A`` stored as ``scipy.linalg.solve_banded`` takes it.

    Parameters
    ----------
    l, u : int
        Numbers of sub- and super-diagonals.
    ab : ndarray, shape (l + u + 1, n)
        ``A[i, j] = ab[u + i - j, j]``.
    rhs : ndarray, shape (n,) or (n, m)
    block : int, optional
        Columns eliminated per step (default ``max(64, 2 (l + u))``: fewer, larger steps cost less Python).

    Returns
    -------
    ndarray, shape of ``rhs``

    Raises
    ------
    numpy.linalg.LinAlgError
        A singular matrix, or a solution whose residual exceeds rounding.
    """
    ab = np.asarray(ab, float)
    rhs = np.asarray(rhs, float)
    n = ab.shape[1]
    if ab.shape[0] != l + u + 1 or rhs.shape[0] != n:
        raise ValueError(f"ab must have shape ({l + u + 1}, n) and rhs n rows, got {ab.shape} and {rhs.shape}")
    r = rhs.reshape(n, -1)
    m = r.shape[1]
    # rows scaled to unit largest entry (the spline systems' derivative rows are ~h^-k times its others), so that the
    # triangular factor's diagonal measures singularity, not the rows' units
    big = np.zeros(n)
    for d, i0, i1 in _diagonals(l, u, n):
        big[i0:i1] = np.maximum(big[i0:i1], np.abs(ab[u - d, i0 + d:i1 + d]))
    if not np.all(np.isfinite(big)) or np.any(big == 0):
        raise np.linalg.LinAlgError("banded solve: the matrix is singular (a row of zeros) or not finite")
    ab_s = ab.copy()
    for d, i0, i1 in _diagonals(l, u, n):
        ab_s[u - d, i0 + d:i1 + d] /= big[i0:i1]
    r_s = r / big[:, None]
    b = int(block or max(64, 2 * (l + u)))
    w = l + u  # a row's extent beyond its first column; W: the columns a step touches
    W = b + w
    steps = []  # (c0, c1, R, U, y) per step
    carry_M = np.zeros((0, w))
    carry_y = np.zeros((0, m))
    for c0 in range(0, n, b):
        c1 = min(n, c0 + b)
        # new rows: those whose first non-zero column, max(0, i - l), lies in [c0, c1)
        i0, i1 = (0 if c0 == 0 else c0 + l), min(n, c1 + l)
        rows = np.arange(i0, i1)
        M = np.zeros((len(carry_M) + len(rows), W))
        M[:len(carry_M), :w] = carry_M
        jj = rows[:, None] + np.arange(-l, u + 1)  # columns of each new row's band
        ok = (jj >= 0) & (jj < n)
        rr, cc = np.nonzero(ok)
        M[len(carry_M) + rr, jj[rr, cc] - c0] = ab_s[u + rows[rr] - jj[rr, cc], jj[rr, cc]]
        y = np.concatenate([carry_y, r_s[i0:i1]])
        bw, cols = c1 - c0, min(W, n - c0)
        if len(M) < bw:
            raise np.linalg.LinAlgError(f"banded solve: the matrix is singular (columns {c0}-{c1 - 1} have {len(M)} rows)")
        Q, _ = np.linalg.qr(M[:, :bw], mode="complete")
        MT = Q.T @ M[:, :cols]
        yT = Q.T @ y
        steps.append((c0, c1, MT[:bw, :bw], MT[:bw, bw:], yT[:bw]))
        carry_M = np.zeros((len(M) - bw, w))
        carry_M[:, :cols - bw] = MT[bw:, bw:]
        carry_y = yT[bw:]
    x = np.zeros((n, m))
    for c0, c1, R, U, y in reversed(steps):
        if not np.all(np.isfinite(R)) or np.min(np.abs(np.diag(R))) <= 1e-13:
            raise np.linalg.LinAlgError(f"banded solve: the matrix is singular (columns {c0}-{c1 - 1})")
        x[c0:c1] = np.linalg.solve(R, y - U @ x[c1:c1 + U.shape[1]])
    Ax, scale = _product(l, u, ab, x)
    err = np.abs(Ax - r)
    tol = 1e-10 * (scale + np.abs(r)).max(axis=0, initial=0.0)
    if not np.all(np.isfinite(x)) or np.any(err > tol):
        raise np.linalg.LinAlgError(f"banded solve inaccurate: residual {float(np.max(err)):.3g} against a scale of "
                                    f"{float(np.max(scale)):.3g} (n = {n}, band {l}/{u})")
    return x.reshape(rhs.shape)
