"""Interpolating natural B-splines of odd degree in numpy (what ``scipy.interpolate.make_interp_spline`` does for them),
without importing ``scipy.interpolate`` or ``scipy.linalg``.

``scipy.interpolate`` costs 0.2 s of import beside Drake and the pipeline (it imports ``scipy.optimize`` and
``scipy.spatial``, and its array-API decorators parse ~300 docstrings), paid by every process and batch worker that
differentiates coordinates as OpenSim's ID tool does (:func:`gaitopt.kinematics.filtering.derivatives_like_opensim`);
``scipy.linalg`` another 0.19 s (:mod:`gaitopt._banded`).

Construction, as scipy's for odd ``k`` with derivative end conditions: knots ``t`` = ``x₀`` repeated ``k`` times, the
samples, ``x_{T-1}`` repeated ``k`` times (``T + k − 1`` coefficients); the ``T`` interpolation conditions and, at each
end, the derivatives of orders ``(k+1)/2 … k−1`` set to zero (``k = 5``: the third and fourth, OpenSim's ``GCVSpline``
of zero variance; ``k = 3``: the natural cubic spline); one banded square system, ``k`` sub- and super-diagonals
(:func:`gaitopt._banded.solve_banded`: blocked Householder QR in numpy).  Basis values by Cox–de Boor's recurrence
(Piegl & Tiller, *The NURBS Book*, A2.2), derivatives by differencing the coefficients (de Boor, *A Practical Guide to
Splines*, X (15)).
"""

from __future__ import annotations

import numpy as np

__all__ = ["InterpolatingSpline", "basis"]


def basis(x, t, k):
    """Non-zero B-spline basis values at ``x``: ``(N, first)``, ``N`` shape (len(x), k + 1), ``B_{first+r}(x_i) = N[i, r]``.

    Cox–de Boor's recurrence (Piegl & Tiller A2.2), vectorised over the points. A point outside ``[t[k], t[-k-1]]``
    takes the polynomial piece of the nearest end span (extrapolation, as ``scipy.interpolate.BSpline``); the last
    knot belongs to the last span.

    Parameters
    ----------
    x : array_like, shape (P,)
    t : ndarray, shape (n + k + 1,)
        Knots, non-decreasing.
    k : int
        Degree.

    Returns
    -------
    N : ndarray, shape (P, k + 1)
    first : ndarray of int, shape (P,)
        Index of the first non-zero basis function at each point.
    """
    x, t = np.atleast_1d(np.asarray(x, float)), np.asarray(t, float)
    n = len(t) - k - 1
    i = np.clip(np.searchsorted(t, x, side="right") - 1, k, n - 1)
    N = np.zeros((len(x), k + 1))
    N[:, 0] = 1.0
    left = np.zeros((len(x), k + 1))
    right = np.zeros((len(x), k + 1))
    for j in range(1, k + 1):
        left[:, j] = x - t[i + 1 - j]
        right[:, j] = t[i + j] - x
        saved = np.zeros(len(x))
        for r in range(j):
            temp = N[:, r] / (right[:, r + 1] + left[:, j - r])
            N[:, r] = saved + right[:, r + 1] * temp
            saved = left[:, j - r] * temp
        N[:, j] = saved
    return N, i - k


def _derivative(t, c, k):
    """Knots and coefficients (along axis 0) of the derivative of the degree-``k`` spline ``(t, c)``."""
    span = t[k + 1:-1] - t[1:-k - 1]
    w = np.divide(k, span, out=np.zeros_like(span), where=span > 0)
    return t[1:-1], (c[1:] - c[:-1]) * w.reshape((-1,) + (1,) * (c.ndim - 1))


def _evaluate(x, t, c, k, nu):
    for _ in range(nu):
        t, c = _derivative(t, c, k)
        k -= 1
    if k < 0:
        return np.zeros((len(x),) + c.shape[1:])
    N, first = basis(x, t, k)
    idx = first[:, None] + np.arange(k + 1)
    return np.einsum("pr,pr...->p...", N, c[idx])


class InterpolatingSpline:
    """The natural interpolating spline of odd degree ``k`` through ``(x, y)``; call it with ``nu`` for derivatives.

    Parameters
    ----------
    x : array_like, shape (T,), strictly increasing
    y : array_like, shape (T, ...)
    k : {1, 3, 5, 7}
        Degree (1: the broken line through the samples).

    Attributes
    ----------
    t : ndarray
        Knots.
    c : ndarray, shape (T + k − 1, ...)
        B-spline coefficients.
    k : int
    """

    def __init__(self, x, y, k: int = 5):
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        if k < 1 or k % 2 == 0:
            raise ValueError(f"the degree must be odd and positive, got {k}")
        if x.ndim != 1 or len(x) < k + 1 or len(y) != len(x):
            raise ValueError(f"need x of shape (T,) with T >= {k + 1} and y with T rows, got {x.shape} and {y.shape}")
        if np.any(np.diff(x) <= 0):
            raise ValueError("x must be strictly increasing")
        self.k = k
        self.t = np.r_[np.full(k, x[0]), x, np.full(k, x[-1])]
        if k == 1:
            self.c = y.copy()
            return
        self.c = self._solve(x, y)

    def _solve(self, x, y):
        from gaitopt._banded import solve_banded

        k, t, T = self.k, self.t, len(x)
        n = T + k - 1
        m = (k + 1) // 2
        orders = range(m, k)  # (k - 1) / 2 conditions per end
        top = len(orders)
        ab = np.zeros((2 * k + 1, n))  # A[i, j] at ab[k + i - j, j] (k sub- and super-diagonals)

        def put(i, first, vals):  # rows i (P,), their first non-zero columns (P,), values (P, k + 1)
            cols = first[:, None] + np.arange(k + 1)
            ab[k + i[:, None] - cols, cols] = vals

        N, first = basis(x, t, k)
        put(top + np.arange(T), first, N)
        eye = np.eye(k + 1)
        for r, d in enumerate(orders):
            # the derivatives at the first sample involve the first k + 1 coefficients, at the last the last k + 1
            for i, j0, at in ((r, 0, x[:1]), (top + T + r, n - k - 1, x[-1:])):
                coef = np.zeros((n, k + 1))
                coef[j0:j0 + k + 1] = eye
                put(np.array([i]), np.array([j0]), _evaluate(at, t, coef, k, d))
        flat = y.reshape(T, -1)
        rhs = np.zeros((n, flat.shape[1]))
        rhs[top:top + T] = flat
        try:
            c = solve_banded(k, k, ab, rhs)
        except np.linalg.LinAlgError as e:
            raise np.linalg.LinAlgError(f"the spline's collocation system could not be solved: {e}") from None
        return c.reshape((n,) + y.shape[1:])

    def __call__(self, x, nu: int = 0):
        """Values (``nu = 0``) or the ``nu``-th derivative at ``x``, shape ``x.shape + y.shape[1:]``.

        Parameters
        ----------
        x : array_like
        nu : int
            Derivative order.
        """
        xa = np.asarray(x, float)
        out = _evaluate(xa.ravel(), self.t, self.c, self.k, int(nu))
        return out.reshape(xa.shape + self.c.shape[1:])
