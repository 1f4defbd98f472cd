"""The OSQP split against closed-form answers on one rigid sole: what the contacts cannot produce is
left unmatched, exactly that and nothing else.

One foot, four sole points on the floor (a 0.2 m x 0.1 m rectangle), constant targets, exact matching
(the L1 penalty of :func:`gaitopt.grf.split_wrench`), no smoothness term.  With the inscribed ``n``-facet
pyramid the largest shear along a facet normal is ``μ cos(π/n) F_z``; a CoP can reach the sole's edge and
no further.
"""

import numpy as np
import pytest

from gaitopt.grf import ContactState, split_wrench

BW = 700.0  # body weight, N
T = 5
SOLE = np.array([[0.0, -0.05, 0.0], [0.2, -0.05, 0.0], [0.2, 0.05, 0.0], [0.0, 0.05, 0.0]])  # floor points, m
CENTRE = SOLE.mean(axis=0)


def _one_foot():
    t = np.arange(T) * 0.01
    return ContactState(
        times=t, sides=("r",), bodies=("calcn_r",), p_WC=(np.broadcast_to(SOLE, (T, 4, 3)).copy(),),
        point_active=(np.ones((T, 4), bool),), in_contact=np.ones((T, 1), bool), floor_height=0.0,
        floor_source="given", rest_offset=(np.zeros(4),), height_on=0.01, height_off=0.015, speed_on=0.2, speed_off=0.3,
    )  # fmt: skip


def _split(force, cop, *, mu=0.5, n_facets=4):
    """Split the wrench of ``force`` (N) applied at floor point ``cop`` (m), given about the sole centre."""
    f = np.asarray(force, float)
    m = np.cross(np.asarray(cop, float) - CENTRE, f)
    w = np.tile(np.concatenate([m, f]), (T, 1))
    cs = _one_foot()
    loads = split_wrench(cs.times, w, np.tile(CENTRE, (T, 1)), cs, body_weight_n=BW, matching="exact", mu=mu,
                         n_facets=n_facets, smoothness_time=0.0)
    assert loads.info["raw_constraint_violation"] <= loads.info["raw_constraint_tolerance"]
    return loads


@pytest.mark.parametrize("n_facets", [4, 8])
def test_friction_demand_above_mu_fz_leaves_exactly_the_excess_unmatched(n_facets):
    mu, fz = 0.5, 600.0
    lim = mu * np.cos(np.pi / n_facets) * fz  # the largest shear along a facet normal (+x is one)
    fx = lim + 100.0
    loads = _split([fx, 0.0, fz], CENTRE, mu=mu, n_facets=n_facets)
    tol = 2 * loads.info["eps"] * BW  # OSQP tolerance on the scaled problem, in N
    u = loads.unmatched_W
    assert np.abs(u[:, 3] - (fx - lim)).max() <= tol  # the excess shear, and only it
    assert np.abs(u[:, 4:]).max() <= tol and np.abs(u[:, :3]).max() <= tol * 0.2
    assert np.abs(loads.f_W[:, 0, 0] - lim).max() <= tol and np.abs(loads.f_W[:, 0, 2] - fz).max() <= tol


def test_friction_demand_below_mu_fz_is_matched():
    loads = _split([200.0, -50.0, 600.0], CENTRE)
    assert np.abs(loads.unmatched_W).max() <= 2 * loads.info["eps"] * BW


@pytest.mark.parametrize("beyond", [(0.1, 0.0), (0.0, 0.04)])
def test_cop_outside_the_sole_leaves_fz_times_the_distance_unmatched(beyond):
    fz = 600.0
    edge = np.array([0.2, 0.0, 0.0]) if beyond[0] else np.array([0.1, 0.05, 0.0])  # nearest point of the sole
    cop = edge + np.array([beyond[0], beyond[1], 0.0])
    loads = _split([0.0, 0.0, fz], cop)
    tol = 2 * loads.info["eps"] * BW
    u = loads.info["unmatched_about_floor_W"]  # about a floor point: horizontal moment = F_z x CoP offset
    d = float(np.hypot(*beyond))
    assert np.abs(np.linalg.norm(u[:, :2], axis=1) - fz * d).max() <= tol * 0.25
    expected = np.cross(cop - edge, [0.0, 0.0, fz])  # the moment of the part of the CoP beyond the edge
    assert np.abs(u[:, :3] - expected).max() <= tol * 0.25
    assert np.abs(u[:, 3:]).max() <= tol  # the force itself is produced
    assert np.abs(loads.p_WCp[:, 0, :2] - edge[:2]).max() <= 1e-3  # the CoP goes to the edge


def _two_feet_leading_landing():
    """Trailing foot (r) landed, x 0-0.2 m; leading foot (l) 0.5-0.7 m ahead, in contact but still landing."""
    t = np.arange(T) * 0.01
    pr = np.broadcast_to(SOLE, (T, 4, 3)).copy()
    pl = np.broadcast_to(SOLE + [0.5, 0.2, 0.0], (T, 4, 3)).copy()
    return ContactState(
        times=t, sides=("r", "l"), bodies=("calcn_r", "calcn_l"), p_WC=(pr, pl), point_active=(np.ones((T, 4), bool),) * 2,
        in_contact=np.ones((T, 2), bool), floor_height=0.0, floor_source="given", rest_offset=(np.zeros(4),) * 2, height_on=0.01,
        height_off=0.015, speed_on=0.2, speed_off=0.3, landed_in_contact=np.column_stack([np.ones(T, bool), np.zeros(T, bool)]),
    )  # fmt: skip


@pytest.mark.parametrize("matching", ["least-squares", "exact"])
def test_landing_regularization_keeps_a_landing_foot_unloaded_where_the_landed_foot_produces_the_wrench(matching):
    # Truth: body weight through a CoP inside the landed foot, nothing on the landing foot.
    cs = _two_feet_leading_landing()
    ref = np.array([0.2, 0.05, 0.9])
    f = np.array([0.0, 0.0, BW])
    w = np.tile(np.concatenate([np.cross(np.array([0.1, 0.0, 0.0]) - ref, f), f]), (T, 1))
    kw = dict(body_weight_n=BW, matching=matching, smoothness_time=0.0)
    plain = split_wrench(cs.times, w, np.tile(ref, (T, 1)), cs, **kw)
    held = split_wrench(cs.times, w, np.tile(ref, (T, 1)), cs, landing_regularization=1.0, **kw)
    assert plain.f_W[:, 1, 2].min() > 0.01 * BW  # minimum norm shares the load with the landing foot
    assert held.f_W[:, 1, 2].max() < 0.001 * BW  # the truth: none on it
    np.testing.assert_allclose(held.f_W[:, 0], np.tile(f, (T, 1)), atol=0.002 * BW)
    np.testing.assert_allclose(held.p_WCp[:, 0, :2], np.tile([0.1, 0.0], (T, 1)), atol=2e-3)


def test_landing_regularization_still_loads_a_landing_foot_the_wrench_needs():
    # A CoP between the feet, beyond the landed foot's reach: exact matching reproduces it with both feet.
    cs = _two_feet_leading_landing()
    ref = np.array([0.2, 0.05, 0.9])
    f = np.array([0.0, 0.0, BW])
    w = np.tile(np.concatenate([np.cross(np.array([0.35, 0.1, 0.0]) - ref, f), f]), (T, 1))
    held = split_wrench(cs.times, w, np.tile(ref, (T, 1)), cs, body_weight_n=BW, matching="exact", smoothness_time=0.0,
                        landing_regularization=1.0)
    assert np.abs(held.info["unmatched_about_floor_W"]).max() < 0.005 * BW  # the OSQP tolerance (1e-3 BW) scale
    # The landed foot's CoP at its front edge: the landing foot carries only what that edge cannot.
    np.testing.assert_allclose(held.p_WCp[:, 0, 0], 0.2, atol=2e-3)
    assert (held.f_W[:, 1, 2] > 0.2 * BW).all() and (held.f_W[:, 1, 2] < 0.5 * BW).all()
