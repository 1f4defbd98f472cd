"""OpenSim's ``SimmSpline`` port (``gaitopt.model._spline.FMMSpline``), the one used by the model and PHAK readers."""

import numpy as np
import pytest

from gaitopt.model._spline import FMMSpline


@pytest.mark.parametrize("x, y", [([0.0, 1.0, 3.0], [0.0, 2.0, 1.0]), ([-1.0, 0.5, 2.0], [1.0, -1.0, 4.0])])
def test_three_knots_give_the_interpolating_parabola(x, y):
    # SimmSpline::calcCoefficients with n == 3: the end rows -h0 s0 + h0 s1 = 0 and h1 s1 - h1 s2 = 0
    # make the second derivative constant, i.e. the quadratic through the points (not a straight line).
    s = FMMSpline(x, y)
    a2, a1, a0 = np.polyfit(x, y, 2)
    t = np.linspace(x[0], x[-1], 41)
    np.testing.assert_allclose(s(t), a0 + a1 * t + a2 * t**2, atol=1e-12)
    np.testing.assert_allclose(s.d2f(t[1:-1]), 2 * a2, atol=1e-12)
    # linear beyond the ends with the end slopes
    for xe, dx in ((x[0], -0.7), (x[-1], 0.9)):
        slope = a1 + 2 * a2 * xe
        assert s(np.array([xe + dx]))[0] == pytest.approx(np.polyval([a2, a1, a0], xe) + slope * dx, abs=1e-12)


def test_two_knots_give_the_line():
    s = FMMSpline([0.0, 2.0], [1.0, 5.0])
    t = np.linspace(-1.0, 3.0, 9)
    np.testing.assert_allclose(s(t), 1.0 + 2.0 * t, atol=1e-15)
    np.testing.assert_allclose(s.d2f(t), 0.0)
