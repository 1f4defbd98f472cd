"""The derivatives OpenSim's inverse dynamics takes of a coordinates file, as sparse linear operators.

OpenSim's ``InverseDynamicsTool`` (4.x, ``InverseDynamicsTool::run``) fits ``GCVSplineSet(5, coordinates)`` to the
coordinates (after the optional low-pass filter, which gaitopt's consistency check switches off) and evaluates the
splines' first and second derivatives at the file's times.  ``GCVSplineSet``'s default error variance is 0: the
splines are Woltring's GCVSPL natural splines of degree 5 *interpolating* the data, i.e. the quintic spline with knots
at the samples and ``f''' = f'''' = 0`` at both ends.  On ``ik_consistent.mot`` of OpenSim's subject01_walk1
(151 frames, 23 coordinates) this module's operators give OpenSim's own spline values to 5e-13 rad/s (``q̇``) and
9e-11 rad/s² (``q̈``, of up to 112 rad/s²); measured with ``opensim.GCVSplineSet(5, storage)`` in OpenSim 4.6.

Written as B-spline coefficients ``c`` (``T + 4`` per coordinate), the spline's values, first and second derivatives
at the samples are *banded* linear maps of ``c`` (six coefficients per sample), and interpolation plus the four end
conditions is one banded square system ``M c = [0, 0, q, 0, 0]``.  Differentiating ``q`` this way is dense in ``q``
(each ``q̈_t`` depends on every sample, with weights decaying by about 0.43 per frame) but stays sparse in ``(q, c)``,
which is how :func:`gaitopt.reconstruct.reconstruct` keeps its QP banded while balancing the accelerations OpenSim
will compute from the written file.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SplineDerivatives", "DEGREE"]

#: Degree of the spline OpenSim's inverse dynamics fits to coordinates (``GCVSplineSet(5, ...)``).
DEGREE = 5


class SplineDerivatives:
    """Natural interpolating quintic spline on ``T`` uniform samples, as sparse operators.

    Parameters
    ----------
    T : int
        Samples (>= 6).
    dt : float
        Sample interval, s.

    Attributes
    ----------
    n : int
        B-spline coefficients, ``T + 4``.
    B0, B1, B2 : scipy.sparse.csr_matrix, shape (T, n)
        Value, first derivative (1/s) and second derivative (1/s²) of the spline at the samples, per coefficient.
    E : scipy.sparse.csr_matrix, shape (4, n)
        Third and fourth derivatives at the first and at the last sample (zero for the natural spline).
    N : scipy.sparse.csr_matrix, shape (n, T)
        A banded basis of the natural splines' coefficients (``E N = 0``, ``B0 N`` invertible): ``c = N z``.
    """

    def __init__(self, T: int, dt: float):
        import scipy.sparse as sp

        k = DEGREE
        if T < k + 1:
            raise ValueError(f"need at least {k + 1} frames for a quintic spline, got {T}")
        self.T, self.dt = int(T), float(dt)
        x = np.arange(T) * float(dt)
        knots = np.r_[np.full(k, x[0]), x, np.full(k, x[-1])]  # as scipy's make_interp_spline for odd k
        self.n = n = len(knots) - k - 1  # T + 4
        self._x, self._knots = x, knots

        def design(points, nu):
            # the nu-th derivative spline's coefficients are a banded map of c (differences over the knot spans)
            t, kk, Dm = knots, k, sp.identity(n, format="csr")
            for _ in range(nu):
                span = t[kk + 1:-1] - t[1:-kk - 1]
                w = np.divide(kk, span, out=np.zeros_like(span), where=span > 0)
                m = len(span)
                Dk = sp.diags([-w, w], [0, 1], shape=(m, m + 1), format="csr")
                Dm = (Dk @ Dm).tocsr()
                t, kk = t[1:-1], kk - 1
            return sp.csr_matrix(_design_matrix(points, t, kk) @ Dm)

        self.B0, self.B1, self.B2 = design(x, 0), design(x, 1), design(x, 2)
        ends = np.array([x[0], x[-1]])
        D3, D4 = design(ends, 3), design(ends, 4)
        self.E = sp.csr_matrix(sp.vstack([D3[0], D4[0], D3[1], D4[1]]))
        self._M = sp.vstack([self.E[:2], self.B0, self.E[2:]], format="csc")
        self._lu = None
        self.N = self._end_nullspace(sp)

    def _end_nullspace(self, sp):
        """A banded basis of the coefficients meeting the natural end conditions: ``c = N z`` with ``E N = 0``, shape (n, T).

        The end conditions involve the first and the last five coefficients only (third and fourth derivatives at a
        clamped end); an orthonormal basis of the null space of each end's 2x5 block (three columns) and the identity
        on the coefficients in between keep ``N`` local (banded), its columns ordered along the knots."""
        n, m = self.n, 5
        E = self.E.toarray()
        N = np.zeros((n, self.T))
        for rows, cols, zcols in ((slice(0, 2), np.arange(m), np.arange(3)), (slice(2, 4), np.arange(n - m, n), np.arange(self.T - 3, self.T))):
            if np.any(np.delete(E[rows], cols, axis=1)):
                raise AssertionError("the natural end conditions involve more than the five end coefficients")
            _, _, Vt = np.linalg.svd(E[rows][:, cols] / np.abs(E[rows][:, cols]).max(axis=1, keepdims=True))
            N[np.ix_(cols, zcols)] = Vt[2:].T  # (5, 3) orthonormal, the end block times it is 0
        mid = np.arange(m, n - m)
        N[mid, 3 + np.arange(len(mid))] = 1.0
        return sp.csr_matrix(N)

    def coefficients(self, q):
        """B-spline coefficients interpolating ``q`` (T, ...) with the natural end conditions, shape (n, ...)."""
        import scipy.sparse.linalg as spla

        if self._lu is None:
            self._lu = spla.splu(self._M)
        q = np.asarray(q, float)
        flat = q.reshape(self.T, -1)
        rhs = np.zeros((self.n, flat.shape[1]))
        rhs[2:2 + self.T] = flat
        return self._lu.solve(rhs).reshape((self.n,) + q.shape[1:])

    def derivatives(self, q):
        """``(q̇, q̈)`` of the natural quintic spline through ``q`` (T, ...), each the shape of ``q`` (1/s, 1/s²)."""
        c = self.coefficients(q)
        flat = c.reshape(self.n, -1)
        shape = np.shape(q)
        return np.asarray(self.B1 @ flat).reshape(shape), np.asarray(self.B2 @ flat).reshape(shape)


def _design_matrix(x, t, k):
    """B-spline basis values ``B_j(x_i)`` (len(x), len(t) − k − 1) as a sparse matrix (:func:`gaitopt.kinematics._bspline.basis`:
    Cox-de Boor's recurrence, without importing scipy.interpolate, which took 0.7-1.4 s of the reconstruction);
    ``x`` inside ``[t[k], t[-k-1]]``, the last knot in the last span (as ``scipy.interpolate.BSpline.design_matrix``)."""
    import scipy.sparse as sp

    from gaitopt.kinematics._bspline import basis

    N, first = basis(x, t, k)
    n = len(t) - k - 1
    rows = np.repeat(np.arange(len(N)), k + 1)
    cols = (first[:, None] + np.arange(k + 1)).ravel()
    return sp.csr_matrix((N.ravel(), (rows, cols)), shape=(len(N), n))
