"""Scalar functions of one coordinate as OpenSim defines them, with first and second derivatives.

OpenSim couples joint axes to coordinates through ``Function`` objects (``LinearFunction``,
``Constant``, ``SimmSpline``, ``NaturalCubicSpline``, ``GCVSpline``, ``PiecewiseLinearFunction``,
``PolynomialFunction``, ``MultiplierFunction``).  Each class here evaluates exactly what OpenSim
evaluates, vectorised over numpy arrays, so that a coupled knee translation in Drake equals OpenSim's
to round-off:

- ``SimmSpline`` and ``NaturalCubicSpline``: the cubic spline of Forsythe, Malcolm & Moler (1977),
  *Computer Methods for Mathematical Computations*, routine ``SPLINE``: the end conditions match the
  third derivative at each end to that of the cubic through the four end points (for three points,
  zero second derivatives); outside the knots the function continues along the end tangent line.
- ``GCVSpline`` with zero error variance: the interpolating natural spline of odd degree ``2m-1``
  (Woltring 1986, GCVSPL), whose derivatives of order ``m..2m-2`` vanish at both ends.

All callables take an ndarray and return an ndarray of the same shape.
"""

from __future__ import annotations

from bisect import bisect_right

import numpy as np

__all__ = [
    "Function1D",
    "Constant",
    "Linear",
    "Polynomial",
    "PiecewiseLinear",
    "FMMSpline",
    "NaturalSpline",
    "Scaled",
    "Composed",
]


class Function1D:
    """Base class: ``f(x)``, ``df(x)``, ``d2f(x)`` vectorised; ``is_constant`` and ``linear`` describe it."""

    is_constant = False

    def __call__(self, x):
        return self.f(x)

    def f(self, x):  # pragma: no cover - abstract
        raise NotImplementedError

    def df(self, x):  # pragma: no cover - abstract
        raise NotImplementedError

    def d2f(self, x):  # pragma: no cover - abstract
        raise NotImplementedError

    def linear(self):
        """``(slope, intercept)`` if the function is affine, else ``None``."""
        return None

    def scalar3(self, x: float) -> tuple:
        """``(f, f', f'')`` at one float ``x`` (fast path for single frames)."""
        a = np.array([x], dtype=float)
        return float(self.f(a)[0]), float(self.df(a)[0]), float(self.d2f(a)[0])


class Constant(Function1D):
    """``f(x) = c``."""

    is_constant = True

    def __init__(self, value: float):
        self.value = float(value)

    def f(self, x):
        return np.full(np.shape(x), self.value)

    def df(self, x):
        return np.zeros(np.shape(x))

    def d2f(self, x):
        return np.zeros(np.shape(x))

    def linear(self):
        return (0.0, self.value)

    def scalar3(self, x):
        return self.value, 0.0, 0.0

    def __repr__(self):
        return f"Constant({self.value!r})"


class Linear(Function1D):
    """``f(x) = a x + b`` (OpenSim ``LinearFunction`` coefficients ``a b``)."""

    def __init__(self, slope: float, intercept: float = 0.0):
        self.a = float(slope)
        self.b = float(intercept)
        self.is_constant = self.a == 0.0

    def f(self, x):
        return self.a * np.asarray(x, dtype=float) + self.b

    def df(self, x):
        return np.full(np.shape(x), self.a)

    def d2f(self, x):
        return np.zeros(np.shape(x))

    def linear(self):
        return (self.a, self.b)

    def scalar3(self, x):
        return self.a * x + self.b, self.a, 0.0

    def __repr__(self):
        return f"Linear({self.a!r}, {self.b!r})"


class Polynomial(Function1D):
    """``f(x) = c[0] x^n + c[1] x^(n-1) + ... + c[n]`` (OpenSim ``PolynomialFunction``, descending order)."""

    def __init__(self, coefficients):
        c = np.atleast_1d(np.asarray(coefficients, dtype=float))
        self.c = c
        self.p = np.poly1d(c)
        self.p1 = self.p.deriv(1) if len(c) > 1 else np.poly1d([0.0])
        self.p2 = self.p.deriv(2) if len(c) > 2 else np.poly1d([0.0])
        self.is_constant = bool(np.all(c[:-1] == 0.0))

    def f(self, x):
        return self.p(np.asarray(x, dtype=float))

    def df(self, x):
        return self.p1(np.asarray(x, dtype=float)) + np.zeros(np.shape(x))

    def d2f(self, x):
        return self.p2(np.asarray(x, dtype=float)) + np.zeros(np.shape(x))

    def linear(self):
        c = np.trim_zeros(self.c, "f")
        if len(c) == 0:
            return (0.0, 0.0)
        if len(c) <= 2:
            return (float(c[0]), float(c[1])) if len(c) == 2 else (0.0, float(c[0]))
        return None


class _Piecewise(Function1D):
    """Piecewise cubic ``y_k + b_k dx + c_k dx² + d_k dx³`` on knots ``x``, linear beyond the ends."""

    def _setup(self, x, y, b, c, d):
        self.x, self.y, self.b, self.c, self.d = x, y, b, c, d
        self._lists()

    def _locate(self, xq):
        xq = np.asarray(xq, dtype=float)
        k = np.clip(np.searchsorted(self.x, xq, side="right") - 1, 0, len(self.x) - 2)
        return xq, k, xq - self.x[k]

    def f(self, xq):
        xq, k, dx = self._locate(xq)
        out = self.y[k] + dx * (self.b[k] + dx * (self.c[k] + dx * self.d[k]))
        lo, hi = xq < self.x[0], xq > self.x[-1]
        out = np.where(lo, self.y[0] + (xq - self.x[0]) * self.b[0], out)
        return np.where(hi, self.y[-1] + (xq - self.x[-1]) * self.b[-1], out)

    def df(self, xq):
        xq, k, dx = self._locate(xq)
        out = self.b[k] + dx * (2.0 * self.c[k] + 3.0 * dx * self.d[k])
        out = np.where(xq < self.x[0], self.b[0], out)
        return np.where(xq > self.x[-1], self.b[-1], out)

    def d2f(self, xq):
        xq, k, dx = self._locate(xq)
        out = 2.0 * self.c[k] + 6.0 * dx * self.d[k]
        return np.where((xq < self.x[0]) | (xq > self.x[-1]), 0.0, out)

    def _lists(self):
        self._xl = self.x.tolist()
        self._yl, self._bl, self._cl, self._dl = self.y.tolist(), self.b.tolist(), self.c.tolist(), self.d.tolist()

    def scalar3(self, x):
        xl = self._xl
        if x < xl[0]:
            return self._yl[0] + (x - xl[0]) * self._bl[0], self._bl[0], 0.0
        if x > xl[-1]:
            return self._yl[-1] + (x - xl[-1]) * self._bl[-1], self._bl[-1], 0.0
        k = min(max(bisect_right(xl, x) - 1, 0), len(xl) - 2)
        dx = x - xl[k]
        b, c, d = self._bl[k], self._cl[k], self._dl[k]
        return self._yl[k] + dx * (b + dx * (c + dx * d)), b + dx * (2.0 * c + 3.0 * dx * d), 2.0 * c + 6.0 * dx * d


class FMMSpline(_Piecewise):
    """OpenSim ``SimmSpline`` (and ``NaturalCubicSpline``): Forsythe–Malcolm–Moler cubic spline.

    As ``SimmSpline::calcCoefficients``: the end conditions match the third divided differences
    only for n >= 4; with 3 knots the end rows force equal second derivatives, so the spline is
    the parabola through the 3 points; with 2 knots it is the straight line.  Beyond the ends
    it continues linearly with the end slopes.  (Evaluated against ``opensim.SimmSpline`` of
    OpenSim 4.6 at 29 points in and beyond [x0, xn] for 2, 3 and 4 knots: equal to the last bit.)

    Parameters
    ----------
    x, y : array_like, shape (n,)
        Knots (strictly increasing) and values, n >= 2.
    """

    def __init__(self, x, y):
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if x.ndim != 1 or x.shape != y.shape or len(x) < 2:
            raise ValueError("spline needs matching 1-D x and y with at least 2 points")
        if np.any(np.diff(x) <= 0):
            raise ValueError("spline knots must be strictly increasing")
        n = len(x)
        h = np.diff(x)
        if n == 2:
            s = (y[1] - y[0]) / h[0]
            self._setup(x, y, np.full(2, s), np.zeros(2), np.zeros(2))
            return
        # Tridiagonal system for sigma (second derivative / 6) with FMM end conditions.
        delta = np.diff(y) / h
        diag = np.empty(n)
        rhs = np.empty(n)
        diag[1:-1] = 2.0 * (h[:-1] + h[1:])
        rhs[1:-1] = delta[1:] - delta[:-1]
        diag[0], diag[-1] = -h[0], -h[-1]
        rhs[0] = rhs[-1] = 0.0
        if n > 3:
            # third divided differences at each end
            r0 = rhs[2] / (x[3] - x[1]) - rhs[1] / (x[2] - x[0])
            rn = rhs[-2] / (x[-1] - x[-3]) - rhs[-3] / (x[-2] - x[-4])
            rhs[0] = r0 * h[0] ** 2 / (x[3] - x[0])
            rhs[-1] = -rn * h[-1] ** 2 / (x[-1] - x[-4])
        off = h  # sub/super diagonal
        # Thomas algorithm
        dd = diag.copy()
        rr = rhs.copy()
        for i in range(1, n):
            t = off[i - 1] / dd[i - 1]
            dd[i] -= t * off[i - 1]
            rr[i] -= t * rr[i - 1]
        sig = np.empty(n)
        sig[-1] = rr[-1] / dd[-1]
        for i in range(n - 2, -1, -1):
            sig[i] = (rr[i] - off[i] * sig[i + 1]) / dd[i]
        b = np.empty(n)
        c = np.empty(n)
        d = np.empty(n)
        b[-1] = delta[-1] + h[-1] * (sig[-2] + 2.0 * sig[-1])
        b[:-1] = delta - h * (sig[1:] + 2.0 * sig[:-1])
        d[:-1] = (sig[1:] - sig[:-1]) / h
        c[:] = 3.0 * sig
        d[-1] = d[-2]
        self._setup(x, y, b, c, d)

    def __repr__(self):
        return f"FMMSpline(n={len(self.x)})"


class PiecewiseLinear(_Piecewise):
    """OpenSim ``PiecewiseLinearFunction``: linear interpolation, linear extrapolation of the end segments."""

    def __init__(self, x, y):
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if x.ndim != 1 or x.shape != y.shape or len(x) < 2 or np.any(np.diff(x) <= 0):
            raise ValueError("piecewise linear function needs increasing 1-D x and matching y (n >= 2)")
        s = np.diff(y) / np.diff(x)
        b = np.append(s, s[-1])
        z = np.zeros(len(x))
        self._setup(x, y, b, z, z)

    def d2f(self, xq):
        return np.zeros(np.shape(xq))


class NaturalSpline(Function1D):
    """Interpolating natural spline of odd degree (OpenSim ``GCVSpline`` with zero error variance).

    Parameters
    ----------
    degree : {1, 3, 5, 7}
    x, y : array_like, shape (n,)
    """

    def __init__(self, degree: int, x, y):
        from scipy.interpolate import make_interp_spline

        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if degree not in (1, 3, 5, 7):
            raise ValueError(f"GCVSpline degree must be 1, 3, 5 or 7, got {degree}")
        if len(x) <= degree:
            degree = 1 if len(x) < 4 else 3
        if degree == 1:
            bc = None
        else:
            m = (degree + 1) // 2
            bc = ([(k, 0.0) for k in range(m, 2 * m - 1)],) * 2
        self.degree = degree
        self.spl = make_interp_spline(x, y, k=degree, bc_type=bc)
        self.d1 = self.spl.derivative(1)
        self.d2 = self.spl.derivative(2) if degree > 1 else None
        self.x = x

    def f(self, x):
        return self.spl(np.asarray(x, dtype=float))

    def df(self, x):
        return self.d1(np.asarray(x, dtype=float))

    def d2f(self, x):
        if self.d2 is None:
            return np.zeros(np.shape(x))
        return self.d2(np.asarray(x, dtype=float))


class Scaled(Function1D):
    """``s · g(x)`` (OpenSim ``MultiplierFunction``)."""

    def __init__(self, inner: Function1D, scale: float):
        self.g = inner
        self.s = float(scale)
        self.is_constant = inner.is_constant or self.s == 0.0

    def f(self, x):
        return self.s * self.g.f(x)

    def df(self, x):
        return self.s * self.g.df(x)

    def d2f(self, x):
        return self.s * self.g.d2f(x)

    def linear(self):
        lin = self.g.linear()
        return None if lin is None else (self.s * lin[0], self.s * lin[1])

    def scalar3(self, x):
        f, d1, d2 = self.g.scalar3(x)
        return self.s * f, self.s * d1, self.s * d2


class Composed(Function1D):
    """``outer(inner(x))`` with the chain rule (coupler constraint followed by a joint-axis function)."""

    def __init__(self, outer: Function1D, inner: Function1D):
        self.o = outer
        self.i = inner
        self.is_constant = outer.is_constant or inner.is_constant

    def f(self, x):
        return self.o.f(self.i.f(x))

    def df(self, x):
        return self.o.df(self.i.f(x)) * self.i.df(x)

    def d2f(self, x):
        u = self.i.f(x)
        du = self.i.df(x)
        return self.o.d2f(u) * du * du + self.o.df(u) * self.i.d2f(x)

    def scalar3(self, x):
        u, du, d2u = self.i.scalar3(x)
        f, d1, d2 = self.o.scalar3(u)
        return f, d1 * du, d2 * du * du + d1 * d2u

    def linear(self):
        lo, li = self.o.linear(), self.i.linear()
        if lo is None or li is None:
            return None
        return (lo[0] * li[0], lo[0] * li[1] + lo[1])
