"""Distribute a total ground wrench over the feet: one sparse OSQP quadratic program per trial.

Problem
-------
For every frame ``t`` and every sole contact point ``k`` (all feet) the unknown is a force ``f_tk``
(world frame).  Points are taken on the floor plane ``z = z_floor`` (the ground pushes at the floor; a
model sole point a few mm above or below it is kinematic error), so every foot's centre of pressure is
a convex combination of its active points and lies inside its support polygon, and the ZMP inside the
combined support polygon, by construction.

Constraints
    - unilateral: ``f_tk,z ≥ 0``;
    - friction: an ``n``-facet pyramid *inscribed* in the Coulomb cone, ``d_j · f_tk ≤ μ cos(π/n) f_tk,z``
      for ``n`` horizontal unit directions ``d_j`` (default ``n = 4``), so that every feasible force also
      satisfies ``|f_t| ≤ μ f_z``;
    - force only at active points: ``f_tk = 0`` where :class:`~gaitopt.grf.contact.ContactState` says
      the point is not in contact.

Objective (forces scaled by body weight ``mg``, moments by ``mg·L`` with ``L`` the foot length)
    ``M(r)  +  ε Σ_tk ‖f_tk‖²  +  (τ_s/Δt)² Σ_tk ‖f_t+1,k − f_tk‖²``
    with the residual ``r_t = Σ_k G_tk f_tk − w_t`` (``G`` maps point forces to the 6-D wrench about a
    reference point), ``ε`` a small regularisation that chooses the minimum-norm distribution in double
    stance, ``τ_s`` a smoothness time scale coupling neighbouring frames, and ``M`` the matching term.

Matching (``matching=``, chosen per kinematics by :func:`matching_for`)
    ``"exact"``, for a target known without error (exact synthetic or analytic kinematics):
    ``M = 10 Σ_t Σ_c w_c (|r_tc| + 10⁻³ r_tc²)``, an *exact L1 penalty*: its weight (10 per body weight)
    is above the multipliers of the regularisation and smoothness terms (the largest, the smoothness
    term's ``2 (τ_s/Δt)² Δf`` at a contact transition, is about 1 at τ_s = Δt), so whenever the
    contacts can produce the target the minimiser reproduces it exactly (to the OSQP tolerance), and
    smoothness only chooses among the splits that do.  Where they cannot, the L1 term leaves the
    residual in the few components that cannot be produced (it trades one component against another
    only at an exchange rate above the ratio of their weights, never "a little of everything" as a
    quadratic does), so the unmatched wrench is the infeasible part alone.  Moments are taken about
    ``p_WQ``, a floor point under the active contacts: there the horizontal moments are ``F_z`` times
    the CoP offset and the vertical one the free moment plus the shear's lever, and a horizontal force
    has no horizontal moment (about the CoM, ~1 m above, it has, and a CoP the feet cannot reach
    would be traded against horizontal force).  ``w_c = 1`` except the vertical moment,
    :data:`DEFAULT_YAW_WEIGHT` = 0.1: the yaw moment is the least reliable component of a
    kinematics-derived wrench (whole-body yaw angular momentum: arm swing, trunk rotation, segment
    inertias) and the one a point-contact model bounds most tightly (torsional friction of the sole),
    so a yaw moment beyond the soles' friction is reported as yaw moment rather than traded for force
    or CoP.
    ``"least-squares"``, for targets from measured kinematics (default of :func:`split_wrench`):
    ``M = Σ_t ‖r_t‖²`` about the target's own reference point (the whole-body CoM), traded against
    smoothness.  The required wrench is then itself an estimate (marker noise, a generic model's
    segment masses and CoM), and this quadratic fit, which lets the force yield to the moment about the
    CoM where the CoP would leave the feet, scores better against force plates than exact matching
    (``studies/grf_study.py``, right/left foot: subject01 vertical RMSE 3.8/4.5 vs 4.6/5.1 %BW, ML
    1.4/1.9 vs 1.6/3.3 %BW, CoP 31/29 vs 29/39 mm; PiG_Motion3_FF vertical 5.8/7.7 vs 11.0/13.6 %BW).
    Its residual mixes infeasible parts with what the fit chose not to follow; the study's
    matching-mode table gives the infeasible part alone (the exact mode's residual) for every trial.

The residual ``w_t − Σ_k G_tk f_tk`` is reported as the *unmatched* wrench (``unmatched_W`` about the
target's point; ``info["unmatched_about_floor_W"]`` about ``p_WQ``, one physical quantity per
component): where the contacts cannot produce the required wrench (both feet in the air while the body
accelerates, a CoP outside the active contact area, friction or torsional friction exceeded) it measures
the model/kinematics inconsistency instead of hiding it.  A solve OSQP does not report as "solved"
raises :class:`~gaitopt.errors.SolveError`, never returns.

Defaults: ``μ = 0.5``, a conservative shoe–floor static friction (dry shoe–floor pairs measure about
0.5–1.0, while level walking needs about 0.2–0.3).  ``τ_s = 10 ms`` for every kinematics: short against
a double support (0.1–0.2 s in walking), so that the body weight can move from one foot to the other
within it, and long against the frame interval (8–17 ms at 60–120 Hz), so that frame-to-frame noise in
the point forces is damped; the wrench itself already carries the kinematics' bandwidth (6 Hz low-pass).
``studies/grf_study.py`` reports the sensitivity to ``τ_s``.  ``ε = 1e-4`` only makes the split unique
where neither matching nor smoothness decide (results change by < 0.1 %BW for ε between 1e-5 and 1e-3
on the shared trial).  OSQP tolerance 1e-4 body weights for least squares, 1e-3 for exact matching
(:func:`split_wrench`), polishing off (the
redundant facets of unloaded points make the active set degenerate: polishing fails and costs a
factorisation).

Landing feet (``landing_regularization``, off by default)
    A foot the detection has in contact but whose landing rule (:mod:`gaitopt.grf.contact`, item 7) says is
    still descending gets the regularisation weight ``landing_regularization`` instead of ``ε`` on its
    points, so that it carries load only as far as the wrench needs it (the total CoP beyond the landed
    foot's points; ``tests/test_grf_closed_form.py``: none where the landed foot alone produces the
    wrench, the rest where its CoP reaches its front edge).  Measured with ``python
    studies/split_diagnosis.py --out DIR`` (the 8 held-out plate windows: median / worst vertical, median
    AP %BW, median CoP mm), without -> with ``landing_regularization=1``: options off 5.93 / 12.97 / 3.27 /
    33.1 -> 5.91 / 12.97 / 3.17 / 33.1; thorax axis held vertical (``upright_trunk_values(axis_B=
    thorax_axis(model))`` in calibration) 6.28 / 12.52 / 3.16 / 31.6 -> 6.12 / 12.52 / 3.02 / 31.6;
    ``sole_landmarks=True`` 6.00 / 11.26 / 3.45 / 19.9 -> 5.75 / 11.26 / 3.14 / 19.9; both 6.28 / 10.72 / 3.36
    / 20.3 -> 5.94 / 10.72 / 3.03 / 20.4 (weight 0.1: off 5.90, both 6.22; 3: off 6.32, both 5.92; 10: off
    6.43, both 5.84).  Not the default: ``python studies/grf_study.py`` rows get worse with it in every
    option combination (weight 1, options off, vertical %BW): Vicon_analysis 9.76 / 9.39 -> 10.71 / 9.80,
    pc_real right 5.46 -> 5.73, synthetic-ik right 7.62 -> 8.03 (CoP 18.1 / 19.1 -> 18.8 / 20.7 mm), while
    PiG_Motion3_FF gains (5.73 / 6.50 -> 5.69 / 6.11; with both options 6.76 / 7.60 -> 6.09 / 6.87).  On the
    synthetic-ik trial (exact truth) the contacts already open 20 ms *after* the true strikes, and a landing
    foot held unloaded hands its load to the trailing foot; on the plate trials the kinematics' total
    wrench rises before the strike (:mod:`gaitopt.grf.contact`, item 7), and whichever foot gets that rise
    is wrong against the raw plates.
"""

from __future__ import annotations

import time as _time
from typing import NamedTuple

import numpy as np

from gaitopt.errors import SolveError
from gaitopt.frames import skew
from gaitopt.grf.contact import detect_contacts, walking_heading
from gaitopt.grf.types import ContactLoads
from gaitopt.grf.wrench import cop_from_wrench, required_wrench
from gaitopt.kinematics.trunk import trunk_coordinates, upright_trunk
from gaitopt.model.model import Model

__all__ = [
    "DEFAULT_FRICTION",
    "DEFAULT_SMOOTHNESS_TIME",
    "DEFAULT_YAW_WEIGHT",
    "split_wrench",
    "matching_for",
    "smoothness_time_for",
    "estimate_grf",
    "split_measured_wrench",
    "foot_loads_from_point_forces",
    "plate_wrench",
]


DEFAULT_FRICTION = 0.5
"""Default friction coefficient μ (see the module docstring)."""
DEFAULT_SMOOTHNESS_TIME = 0.01
"""Default smoothness time scale τ_s, s (see the module docstring)."""
DEFAULT_YAW_WEIGHT = 0.1
"""Weight of the vertical moment in exact matching, relative to the other wrench components."""
_EXACT_PENALTY = 10.0  # L1 weight of the exact matching (scaled units; yaw: 10 x DEFAULT_YAW_WEIGHT)
_EXACT_QUADRATIC = 1e-2  # small quadratic on the exact-matching residual (unique residual where L1 ties)


def _osqp_1(osqp) -> bool:
    """Whether the imported OSQP has the 1.0 API (settings renamed, ``solve(raise_error=)``).

    Read from the module (``osqp.__version__``) when the QP is first solved, not from the package metadata at import:
    ``importlib.metadata`` costs every process ~30 ms of start-up.
    """
    try:
        v = getattr(osqp, "__version__", None)
        if v is None:
            from importlib.metadata import version

            v = version("osqp")
        return int(str(v).split(".")[0]) >= 1
    except Exception:  # pragma: no cover - no version to read: assume the current API
        return True


def _pyramid(n_facets: int, mu: float, heading: float = 0.0) -> np.ndarray:
    """Rows ``[d_x, d_y, -μ cos(π/n)]`` of the inscribed friction pyramid, shape (n, 3), its first facet's normal at
    ``heading`` (rad, about the vertical from world x)."""
    if n_facets < 4:
        raise ValueError(f"n_facets must be >= 4, got {n_facets}")
    if not mu > 0:
        raise ValueError(f"mu must be > 0, got {mu}")
    a = float(heading) + 2 * np.pi * np.arange(n_facets) / n_facets
    return np.column_stack([np.cos(a), np.sin(a), np.full(n_facets, -mu * np.cos(np.pi / n_facets))])


def foot_loads_from_point_forces(f_W: np.ndarray, p_WC: np.ndarray, floor_height: float, *, min_force: float = 1.0):
    """Total force, centre of pressure and free moment of one foot from its point forces.

    Parameters
    ----------
    f_W : ndarray, shape (T, C, 3)
        Point forces, N, world frame.
    p_WC : ndarray, shape (T, C, 3)
        Application points, m, world frame (on the floor plane).
    floor_height : float
        Height of the floor, m; the CoP is on that plane.
    min_force : float
        Vertical force below which the CoP is undefined (NaN), N (default 1).

    Returns
    -------
    F : ndarray, shape (T, 3), N
    p_WCp : ndarray, shape (T, 3), m (NaN where ``F_z < min_force``)
    tau : ndarray, shape (T,), N·m, free moment about the vertical through the CoP
    """
    F = f_W.sum(axis=1)
    M = np.cross(p_WC, f_W).sum(axis=1)  # about the world origin
    p, tau = cop_from_wrench(F, M, floor_height, min_force=min_force)
    return F, p, tau


def plate_wrench(f_W: np.ndarray, p_WCp: np.ndarray, free_moment: np.ndarray, p_Wref: np.ndarray) -> np.ndarray:
    """6-D wrench ``[moment about ref, force]`` of loads given as force, CoP and free moment.

    Parameters
    ----------
    f_W : ndarray, shape (T, 3) or (T, K, 3)
        Forces, N (several plates along axis 1 are summed).
    p_WCp : ndarray, same shape as ``f_W``
        Centres of pressure, m (NaN where unloaded: contributes nothing).
    free_moment : ndarray, shape (T,) or (T, K)
        Free moments about the vertical, N·m.
    p_Wref : ndarray, shape (3,) or (T, 3)
        Reference point, m.

    Returns
    -------
    ndarray, shape (T, 6), world frame.
    """
    f = np.asarray(f_W, float)
    p = np.asarray(p_WCp, float)
    tau = np.asarray(free_moment, float)
    if f.ndim == 2:
        f, p, tau = f[:, None], p[:, None], tau[:, None]
    loaded = np.all(np.isfinite(p), axis=2) & np.all(np.isfinite(f), axis=2)
    f = np.where(loaded[..., None], f, 0.0)
    r = np.where(loaded[..., None], p - np.broadcast_to(np.asarray(p_Wref, float), (len(f), 3))[:, None], 0.0)
    out = np.zeros((len(f), 6))
    out[:, 3:] = f.sum(axis=1)
    out[:, :3] = np.cross(r, f).sum(axis=1)
    out[:, 2] += np.where(loaded, tau, 0.0).sum(axis=1)
    return out


def split_wrench(
    times: np.ndarray,
    w_W: np.ndarray,
    p_Wref: np.ndarray,
    contacts,
    *,
    body_weight_n: float,
    matching: str = "least-squares",
    mu: float = DEFAULT_FRICTION,
    n_facets: int = 4,
    regularization: float = 1e-4,
    smoothness_time: float | None = None,
    moment_length: float | None = None,
    yaw_weight: float = DEFAULT_YAW_WEIGHT,
    eps: float | None = None,
    max_iter: int = 20000,
    polish: bool = False,
    source: str = "estimated",
    landing_regularization: float | None = None,
    facet_heading: float = 0.0,
) -> ContactLoads:
    """Split a target ground wrench between the feet's active sole points (one QP over all frames).

    Parameters
    ----------
    times : ndarray, shape (T,), s
    w_W : ndarray, shape (T, 6)
        Target ground wrench ``[moment about p_Wref (N·m), force (N)]``, world frame.
    p_Wref : ndarray, shape (T, 3)
        Reference point of the moments of ``w_W`` and of the returned ``unmatched_W``, m (the whole-body
        CoM for kinematics-derived targets).
    contacts : gaitopt.grf.contact.ContactState
        Sole points and which are active.
    body_weight_n : float
        ``m·g``, N: scale of forces in the objective.
    matching : {"least-squares", "exact"}
        How the target is matched (module docstring, "Matching").  ``"exact"`` (an exact L1 penalty about a
        floor point): for a target known without error (exact kinematics); every part the contacts can
        produce is reproduced and ``unmatched_W`` is only the infeasible part.  ``"least-squares"``
        (default): for targets from measured kinematics, a quadratic fit about ``p_Wref`` traded against
        the smoothness term.
    mu : float
        Friction coefficient (default :data:`DEFAULT_FRICTION` = 0.5).
    n_facets : int
        Facets of the inscribed friction pyramid (default 4, at least 4).
    facet_heading : float
        Direction of the pyramid's first facet normal about the vertical, rad from world x (default 0).
        :func:`estimate_grf` puts it along the walking direction, so that the cone's inscribed pyramid, and with it
        the estimate, turns with the walk and not with the lab's axes (4 facets at world x/y on a walkway at 37° to
        them: up to 4 N of horizontal force and 3.5 N·m of hip moment differed from the same trial in a lab along it).
    regularization : float
        Weight ε of the force regularisation (default 1e-4).
    smoothness_time : float, optional
        Time scale τ_s of the temporal smoothness term, s; default :data:`DEFAULT_SMOOTHNESS_TIME`
        (10 ms); 0 disables.
    moment_length : float, optional
        Length scaling moments in the objective, m (default: the longest foot's point spread).
    yaw_weight : float
        ``matching="exact"`` only: weight of the vertical moment relative to the other five components
        (default :data:`DEFAULT_YAW_WEIGHT` = 0.1): a yaw moment beyond the soles' torsional friction is
        left unmatched as yaw moment instead of being traded for force or CoP.
    eps : float, optional
        OSQP absolute and relative tolerance on the scaled problem (forces in body weights); default 1e-3
        for exact matching (0.7 N for 70 kg; the matched wrench then agrees to ~0.1 N RMS, and ADMM,
        which converges linearly on the L1 term, needs ~300 iterations), 1e-4 for least squares.
    max_iter : int
        OSQP iteration limit (default 20000).
    polish : bool
        OSQP solution polishing (default False: on this problem it rarely succeeds, the redundant friction
        facets of unloaded points making the active set degenerate, and costs a KKT factorisation;
        ``info["polish"]`` reports the outcome when enabled).
    source : str
        ``ContactLoads.source`` of the result.
    landing_regularization : float, optional
        Regularisation weight, replacing ``regularization``, of the points of a foot in contact that has not
        landed yet (``contacts.in_contact`` and not ``contacts.landed_in_contact``: the foot still descending,
        :mod:`gaitopt.grf.contact` item 7); default None: none such (every point ``regularization``).

    Returns
    -------
    gaitopt.grf.types.ContactLoads
        Per foot force, CoP (on the floor; NaN when unloaded), free moment; ``unmatched_W`` the part of
        the target the estimate does not reproduce (about ``p_Wref``); ``info`` holds the solver status,
        primal/dual residuals, times, iterations, the largest constraint violation (zero: forces are
        projected onto the constraint set after the solve and the residual recomputed), the solver's
        own largest violation before that projection, N (``raw_constraint_violation``), with the bound
        OSQP's termination guarantees for it (``raw_constraint_tolerance``, N), and
        ``unmatched_about_floor_W`` (the same residual about ``p_WQ``, a floor point under the contacts,
        where each component is one physical quantity: CoP × F_z, free moment, force).

    Raises
    ------
    gaitopt.errors.SolveError
        If OSQP does not report "solved" (iteration limit, "solved inaccurate", infeasible, non-convex) or
        returns non-finite values; never for an unmatched wrench, which is a result.
    """
    # deferred: a run with measured loads only (the OpenSim-like ID) never splits; scipy.sparse is 0.15 s of import
    import scipy.sparse as sp

    t_start = _time.perf_counter()
    if matching not in ("least-squares", "exact"):
        raise ValueError(f"matching must be 'least-squares' or 'exact', got {matching!r}")
    exact = matching == "exact"
    if eps is None:
        eps = 1e-3 if exact else 1e-4
    times, w, p_ref = _checked_target(times, w_W, p_Wref, contacts, yaw_weight)
    g = _split_geometry(contacts, w, p_ref, moment_length, body_weight_n, n_facets, mu, exact, facet_heading)
    T, P = g.pts.shape[:2]
    nf = T * P * 3
    ne = 6 * T
    n_e = 2 * ne if exact else ne  # exact: e = e+ - e-, both >= 0 (L1); least squares: e free
    n = nf + n_e
    reg = np.full((T, P), float(regularization))
    if landing_regularization is not None and contacts.landed_in_contact is not None:
        landing = np.asarray(contacts.in_contact, bool) & ~np.asarray(contacts.landed_in_contact, bool)  # (T, F)
        reg[np.repeat(landing, g.counts, axis=1)] = float(landing_regularization)
    Pm, qv, smoothness_time = _objective(times, P, nf, ne, n, exact=exact, yaw_weight=yaw_weight, regularization=np.repeat(reg.ravel(), 3),
                                         smoothness_time=smoothness_time)
    A, lo, up, Gm, w_s, base, nk = _constraints(g.pts, g.p_M, g.w_M, g.s_f, g.s_m, g.D, nf=nf, ne=ne, n=n, exact=exact)
    x0 = _warm_start(Gm, g.active, w_s, A, g.D, nf=nf, ne=ne, n=n, exact=exact, regularization=regularization)
    # --- drop the variables of inactive points (fixed at zero) and their constraint rows: same problem,
    # fewer unknowns (in single stance half the points are inactive).
    keep_var = np.concatenate([np.repeat(g.active.ravel(), 3), np.ones(n_e, bool)])
    keep_row = np.concatenate([np.ones(ne, bool), np.tile(g.active.ravel(), n_facets), np.ones(base - ne - n_facets * nk, bool)])
    Pr = sp.triu(Pm[keep_var][:, keep_var], format="csc")
    Ar = A[keep_row][:, keep_var].tocsc()
    lo_r, up_r = lo[keep_row], up[keep_row]
    t_setup = _time.perf_counter()
    res = _solve_osqp(Pr, qv[keep_var], Ar, lo_r, up_r, x0[keep_var], exact=exact, eps=eps, max_iter=max_iter, polish=polish, T=T)
    x = np.zeros(n)
    x[keep_var] = res.x
    sol = _split_solution(x[:nf].reshape(T, P, 3) * g.s_f, res, Ar, g, w, p_ref, eps)
    info = {
        "solver": "osqp",
        "matching": matching,
        "status": str(res.info.status),
        **_osqp_report(res, eps),
        "build_s": float(t_setup - t_start),
        "total_s": float(_time.perf_counter() - t_start),
        "n_variables": int(keep_var.sum()),
        "n_constraints": int(keep_row.sum()),
        "mu": float(mu),
        "n_facets": int(n_facets),
        "facet_heading_rad": float(facet_heading),
        "regularization": float(regularization),
        "landing_regularization": None if landing_regularization is None else float(landing_regularization),
        "smoothness_time": float(smoothness_time),
        "moment_length": float(g.L),
        "yaw_weight": float(yaw_weight) if exact else None,
        **_residual_report(sol, g, contacts),
        "moment_reference": (
            "unmatched_W about the target's reference point (whole-body CoM for kinematics); "
            + ("matched about p_WQ (floor point under the active contacts)" if exact else "matched about the same point")
        ),
    }
    return ContactLoads(
        times=times,
        sides=tuple(contacts.sides),
        bodies=tuple(contacts.bodies),
        f_W=np.stack(sol.F_feet, axis=1),
        p_WCp=np.stack(sol.p_feet, axis=1),
        free_moment=np.stack(sol.tau_feet, axis=1),
        in_contact=np.asarray(contacts.in_contact, bool).copy(),
        unmatched_W=sol.unmatched,
        source=source,
        info=info,
    )


def _checked_target(times, w_W, p_Wref, contacts, yaw_weight):
    """The target as arrays ``times`` (T,) s, ``w`` (T, 6), ``p_ref`` (T, 3) m, after checking shapes and values."""
    times = np.asarray(times, float)
    w = np.asarray(w_W, float)
    T = len(times)
    if w.shape != (T, 6):
        raise ValueError(f"w_W: expected shape {(T, 6)}, got {w.shape}")
    p_ref = np.broadcast_to(np.asarray(p_Wref, float), (T, 3))
    if not np.all(np.isfinite(w)) or not np.all(np.isfinite(p_ref)):
        bad = np.flatnonzero(~(np.isfinite(w).all(1) & np.isfinite(p_ref).all(1)))
        raise SolveError(f"GRF split: target wrench is not finite at {len(bad)} frames (first t = {times[bad[0]]:.3f} s); fill gaps in the kinematics first")
    if len(contacts.times) != T or any(p.shape[0] != T for p in contacts.p_WC):
        raise ValueError(f"contacts cover {len(contacts.times)} frames, the target wrench {T}")
    if not yaw_weight > 0:
        raise ValueError(f"yaw_weight must be > 0, got {yaw_weight}")
    return times, w, p_ref


class _SplitGeometry(NamedTuple):
    """The split's fixed geometry and scales.

    ``z0`` floor height, m; ``counts`` sole points per foot; ``pts`` (T, P, 3) the points on the floor, m; ``active``
    (T, P); ``L`` moment length, m; ``s_f`` = body weight, N, ``s_m`` = ``s_f·L``, N·m; ``D`` (n_facets, 3) pyramid
    facets; ``p_Q`` (T, 3) the floor point under the active contacts and ``w_Q`` (T, 6) the target about it; ``p_M``,
    ``w_M`` the matching term's moment reference and target (``p_Q`` when exact, else ``p_Wref``).
    """

    z0: float
    counts: list
    pts: np.ndarray
    active: np.ndarray
    L: float
    s_f: float
    s_m: float
    D: np.ndarray
    p_Q: np.ndarray
    w_Q: np.ndarray
    p_M: np.ndarray
    w_M: np.ndarray


def _split_geometry(contacts, w, p_ref, moment_length, body_weight_n, n_facets, mu, exact, heading=0.0) -> _SplitGeometry:
    """The sole points on the floor, the scales, the friction pyramid and the matching term's reference point."""
    T = len(w)
    z0 = float(contacts.floor_height)
    counts = [p.shape[1] for p in contacts.p_WC]
    pts = np.concatenate(contacts.p_WC, axis=1).copy()  # (T, P, 3)
    pts[:, :, 2] = z0
    active = np.concatenate(contacts.point_active, axis=1)  # (T, P)
    if moment_length is None:
        L = max((_spread(p[0, :, :2]) for p in contacts.p_WC), default=0.0)
        L = L if L > 1e-3 else 0.25  # a single point per foot: a typical foot length
    else:
        L = float(moment_length)
    s_f = float(body_weight_n)
    s_m = s_f * L
    D = _pyramid(n_facets, mu, heading)
    # Floor point under the active contacts (their centroid; under p_Wref where none is active).
    n_act = active.sum(axis=1)
    p_Q = np.empty((T, 3))
    p_Q[:, :2] = np.where(n_act[:, None] > 0, (pts[:, :, :2] * active[:, :, None]).sum(1) / np.maximum(n_act, 1)[:, None], p_ref[:, :2])
    p_Q[:, 2] = z0
    w_Q = w.copy()
    w_Q[:, :3] += np.cross(p_ref - p_Q, w[:, 3:])
    # Moment reference of the matching term: the floor point (exact) or the target's point (least squares).
    p_M, w_M = (p_Q, w_Q) if exact else (p_ref, w)
    return _SplitGeometry(z0, counts, pts, active, L, s_f, s_m, D, p_Q, w_Q, p_M, w_M)


def _solve_osqp(Pr, qr, Ar, lo_r, up_r, x0r, *, exact, eps, max_iter, polish, T):
    """OSQP on the reduced problem (upper-triangular ``Pr``), warm-started at ``x0r``; raises SolveError unless solved."""
    import osqp

    osqp_1 = _osqp_1(osqp)
    solver = osqp.OSQP()
    # rho: OSQP's initial ADMM step (adapted during the solve); 0.01 (least squares) and 0.001 (exact)
    # instead of OSQP's 0.1 suit the scaled problem (unit body weight): 2-3x fewer iterations on the
    # walking trials.  Termination checked every 5 iterations (OSQP: 25).
    settings = dict(verbose=False, eps_abs=eps, eps_rel=eps, max_iter=max_iter, warm_starting=True, rho=1e-3 if exact else 1e-2, check_termination=5)
    settings["polishing" if osqp_1 else "polish"] = bool(polish)  # renamed in OSQP 1.0
    if not osqp_1:
        settings["warm_start"] = settings.pop("warm_starting")
    solver.setup(Pr, qr, Ar, lo_r, up_r, **settings)
    solver.warm_start(x=x0r)
    res = solver.solve(raise_error=False) if osqp_1 else solver.solve()
    status = str(res.info.status)
    if res.info.status_val != 1 or res.x is None or not np.all(np.isfinite(res.x)):
        raise SolveError(
            f"GRF split: OSQP returned {status!r} after {res.info.iter} iterations on {T} frames "
            f"(primal residual {float(res.info.prim_res):.2e}, dual {float(res.info.dual_res):.2e}, tolerance {eps:g}); "
            "check the target wrench for outliers (huge values, a gap filled badly), or raise max_iter"
        )
    return res


class _SplitSolution(NamedTuple):
    """Point forces ``f`` (T, P, 3) N after projection onto the pyramids and the constraint violations before
    (``raw_violation``, with OSQP's bound ``raw_tolerance``) and after, N; the unmatched wrench about ``p_Wref``
    (``unmatched``) and about ``p_WQ`` (``u_Q``), (T, 6); per-foot force, CoP and free moment lists."""

    f: np.ndarray
    raw_violation: float
    raw_tolerance: float
    violation: float
    unmatched: np.ndarray
    u_Q: np.ndarray
    F_feet: list
    p_feet: list
    tau_feet: list


def _split_solution(f_raw, res, Ar, g: _SplitGeometry, w, p_ref, eps) -> _SplitSolution:
    """From OSQP's point forces ``f_raw`` (T, P, 3) N: projected forces, violations, unmatched wrench, per-foot loads."""
    # The solver's own answer must satisfy the constraints to its tolerance: OSQP stops when
    # |A x - z|_inf <= eps_abs + eps_rel max(|A x|_inf, |z|_inf) with z in [l, u], and a row's violation
    # is at most |A x - z|; in newtons (rows are scaled by the body weight).
    raw_violation = _violation(f_raw, g.active, g.D)
    ax_max = float(np.abs(Ar @ res.x).max(initial=0.0))
    raw_tolerance = g.s_f * eps * (1.0 + ax_max + float(res.info.prim_res))
    f = _project(f_raw, g.active, g.D)
    violation = _violation(f, g.active, g.D)
    f_sum = f.sum(axis=1)
    pts = g.pts
    unmatched = w - np.concatenate([np.cross(pts - p_ref[:, None, :], f).sum(axis=1), f_sum], axis=1)
    u_Q = g.w_Q - np.concatenate([np.cross(pts - g.p_Q[:, None, :], f).sum(axis=1), f_sum], axis=1)
    F_feet, p_feet, tau_feet = [], [], []
    o = 0
    for c in g.counts:
        Ff, pf, tf = foot_loads_from_point_forces(f[:, o : o + c], pts[:, o : o + c], g.z0)
        F_feet.append(Ff)
        p_feet.append(pf)
        tau_feet.append(tf)
        o += c
    return _SplitSolution(f, raw_violation, raw_tolerance, violation, unmatched, u_Q, F_feet, p_feet, tau_feet)


def _osqp_report(res, eps) -> dict:
    """The solver's part of ``info``: iterations, residuals, tolerance, polishing, its own times."""
    polish_val = int(getattr(res.info, "status_polish", 0))
    return {
        "iterations": int(res.info.iter),
        "primal_residual": float(res.info.prim_res),
        "dual_residual": float(res.info.dual_res),
        "eps": float(eps),
        "polish": {1: "succeeded", 0: "not run", -1: "unsuccessful", 2: "unnecessary"}.get(polish_val, str(polish_val)),
        "setup_s": float(getattr(res.info, "setup_time", float("nan"))),
        "solve_s": float(res.info.solve_time) + float(getattr(res.info, "polish_time", 0.0) or 0.0),
    }


def _residual_report(sol: _SplitSolution, g: _SplitGeometry, contacts) -> dict:
    """The result's part of ``info``: constraint violations, unmatched wrench, point forces."""
    in_contact = np.asarray(contacts.in_contact, bool)
    # A frame is "unmatched" when its residual exceeds 0.1 %BW in force or 0.1 %BW x foot length in moment
    # about the floor point (about the CoM a force residual would also count as a ~1 m-lever moment).
    tol_f = 1e-3 * g.s_f
    u_Q, unmatched = sol.u_Q, sol.unmatched
    unmatched_any = (np.linalg.norm(u_Q[:, 3:], axis=1) > tol_f) | (np.linalg.norm(u_Q[:, :3], axis=1) > tol_f * g.L)
    return {
        "constraint_violation": float(sol.violation),
        "raw_constraint_violation": float(sol.raw_violation),
        "raw_constraint_tolerance": float(sol.raw_tolerance),
        "unmatched_force_rms": float(np.sqrt(np.mean(np.sum(unmatched[:, 3:] ** 2, axis=1)))),
        "unmatched_moment_rms": float(np.sqrt(np.mean(np.sum(unmatched[:, :3] ** 2, axis=1)))),
        "unmatched_about_floor_W": u_Q,
        "p_WQ": g.p_Q,
        "unmatched_frames": int(np.sum(unmatched_any)),
        "no_contact_frames": int(np.sum(~in_contact.any(axis=1))),
        "floor_height": g.z0,
        "point_forces_W": sol.f,
    }


def _objective(times, P, nf, ne, n, *, exact, yaw_weight, regularization, smoothness_time):
    """Quadratic and linear objective terms of the split (scaled variables); returns ``(Pm, qv, smoothness_time)``."""
    import scipy.sparse as sp

    T = len(times)
    # --- objective in scaled variables f~ = f / s_f, e~ = [e_m / s_m, e_f / s_f]
    if exact:
        cw = np.tile(np.array([1.0, 1.0, yaw_weight, 1.0, 1.0, 1.0]), 2 * T)
        e_quad = 2.0 * _EXACT_QUADRATIC * cw
        qv = np.concatenate([np.zeros(nf), _EXACT_PENALTY * cw])
    else:
        e_quad = np.full(ne, 2.0)
        qv = np.zeros(n)
    Pm = sp.diags(np.concatenate([np.broadcast_to(2.0 * np.asarray(regularization, float), (nf,)), e_quad]), format="csc")
    if smoothness_time is None:
        smoothness_time = DEFAULT_SMOOTHNESS_TIME
    if smoothness_time > 0 and T > 1:
        dt = np.diff(times)
        lam = (smoothness_time / np.maximum(dt, 1e-9)) ** 2  # (T-1,)
        blk = P * 3
        rows = np.arange((T - 1) * blk)
        Dm = sp.csr_matrix(
            (np.concatenate([-np.ones(len(rows)), np.ones(len(rows))]), (np.concatenate([rows, rows]), np.concatenate([rows, rows + blk]))),
            shape=((T - 1) * blk, n),
        )
        Wl = sp.diags(np.repeat(lam, blk))
        Pm = Pm + 2.0 * (Dm.T @ Wl @ Dm)
    Pm = Pm.tocsr()
    return Pm, qv, smoothness_time


def _constraints(pts, p_M, w_M, s_f, s_m, D, *, nf, ne, n, exact):
    """Constraint matrix and bounds: wrench rows, friction pyramids, (exact) e+/e- >= 0.

    Returns ``(A, lo, up, Gm, w_s, base, nk)``: ``A`` (rows, n) CSC, the moment rows ``Gm`` (T, P, 3, 3), the
    scaled target ``w_s`` (6T,), the row count ``base`` and the number of point-frames ``nk``.
    """
    import scipy.sparse as sp

    T, P = pts.shape[:2]
    n_facets = len(D)
    # --- wrench rows: G f~ - e~ = w~   (e~ = e+ - e- when exact)
    r = pts - p_M[:, None, :]  # (T, P, 3)
    Gm = skew(r) * (s_f / s_m)  # moment rows (T, P, 3, 3)
    t_i, k_i, a_i, b_i = np.meshgrid(np.arange(T), np.arange(P), np.arange(3), np.arange(3), indexing="ij")
    col = (t_i * P + k_i) * 3 + b_i
    rows_m = t_i * 6 + a_i
    rows_f = t_i * 6 + 3 + a_i
    vals_m = Gm[t_i, k_i, a_i, b_i]
    eye = (a_i == b_i).astype(float)
    A_rows = [rows_m.ravel(), rows_f.ravel(), np.arange(ne)]
    A_cols = [col.ravel(), col.ravel(), nf + np.arange(ne)]
    A_vals = [vals_m.ravel(), eye.ravel(), -np.ones(ne)]
    if exact:
        A_rows.append(np.arange(ne))
        A_cols.append(nf + ne + np.arange(ne))
        A_vals.append(np.ones(ne))
    w_s = np.concatenate([w_M[:, :3] / s_m, w_M[:, 3:] / s_f], axis=1).ravel()
    l_list, u_list = [w_s], [w_s]
    # --- friction pyramid rows (they imply f_z >= 0: opposite facets sum to -2 μ cos(π/n) f_z <= 0)
    base = ne
    nk = T * P
    kk = np.arange(nk)
    for j in range(n_facets):
        A_rows += [base + j * nk + kk] * 3
        A_cols += [kk * 3, kk * 3 + 1, kk * 3 + 2]
        A_vals += [np.full(nk, D[j, 0]), np.full(nk, D[j, 1]), np.full(nk, D[j, 2])]
    l_list.append(np.full(n_facets * nk, -np.inf))
    u_list.append(np.zeros(n_facets * nk))
    base += n_facets * nk
    if exact:  # e+ >= 0, e- >= 0
        A_rows.append(base + np.arange(2 * ne))
        A_cols.append(nf + np.arange(2 * ne))
        A_vals.append(np.ones(2 * ne))
        l_list.append(np.zeros(2 * ne))
        u_list.append(np.full(2 * ne, np.inf))
        base += 2 * ne
    A = sp.csc_matrix((np.concatenate(A_vals), (np.concatenate(A_rows), np.concatenate(A_cols))), shape=(base, n))
    lo, up = np.concatenate(l_list), np.concatenate(u_list)
    return A, lo, up, Gm, w_s, base, nk


def _warm_start(Gm, active, w_s, A, D, *, nf, ne, n, exact, regularization):
    """Initial ADMM iterate ``x0`` (n,)."""
    T, P = active.shape
    # --- warm start: per frame, the minimum-norm point forces reproducing the target (regularised least
    # squares over the active points), projected onto the friction pyramids.
    x0 = np.zeros(n)
    Gt = np.zeros((T, 6, P * 3))
    Gt[:, :3, :] = (Gm * active[:, :, None, None]).transpose(0, 2, 1, 3).reshape(T, 3, P * 3)
    Gt[:, 3:, :] = (np.broadcast_to(np.eye(3), (T, P, 3, 3)) * active[:, :, None, None]).transpose(0, 2, 1, 3).reshape(T, 3, P * 3)
    wt = w_s.reshape(T, 6)
    GGt = Gt @ Gt.transpose(0, 2, 1) + max(regularization, 1e-6) * np.eye(6)
    f0 = (Gt.transpose(0, 2, 1) @ np.linalg.solve(GGt, wt[:, :, None]))[:, :, 0].reshape(T, P, 3)
    f0 = _project(f0, active, D)
    x0[:nf] = f0.ravel()
    e0 = (A[:ne, :nf] @ x0[:nf]) - w_s
    if exact:
        x0[nf : nf + ne] = np.maximum(e0, 0.0)
        x0[nf + ne :] = np.maximum(-e0, 0.0)
    else:
        x0[nf:] = e0
    return x0


def _spread(p: np.ndarray) -> float:
    """Largest distance between two points of a set, shape (C, 2) -> m."""
    d = p[:, None, :] - p[None, :, :]
    return float(np.sqrt((d**2).sum(-1)).max()) if len(p) else 0.0


def _project(f: np.ndarray, active: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Project point forces exactly onto the constraint set (removes solver tolerance)."""
    f = f.copy()
    f[~active] = 0.0
    fz = np.maximum(f[..., 2], 0.0)
    f[..., 2] = fz
    lim = -D[0, 2] * fz  # μ cos(π/n) fz
    proj = np.einsum("tkc,jc->tkj", f[..., :2], D[:, :2]).max(axis=-1)
    s = np.where(proj > lim, np.where(proj > 0, lim / np.where(proj > 0, proj, 1.0), 0.0), 1.0)
    f[..., :2] *= s[..., None]
    return f


def _violation(f: np.ndarray, active: np.ndarray, D: np.ndarray) -> float:
    fz = f[..., 2]
    v = max(0.0, float(-fz.min(initial=0.0)))
    v = max(v, float(np.abs(f[~active]).max(initial=0.0)))
    g = np.einsum("tkc,jc->tkj", f, D).max(axis=-1, initial=-np.inf) if f.size else np.zeros(0)
    return max(v, float(np.max(g, initial=0.0)))


def _is_exact(kin) -> bool:
    method = (getattr(kin, "derivative_method", "") or "").lower()
    return method.startswith(("exact", "analytic")) or "interpolating" in method


def matching_for(kin) -> str:
    """Matching mode of the QP for these kinematics: ``"exact"`` or ``"least-squares"``.

    ``"exact"`` for kinematics taken as error-free: exact (synthetic or analytic, ``derivative_method``
    starting with "exact"/"analytic") and those differentiated by an *interpolating* spline
    (``derivative_method`` containing "interpolating": :func:`gaitopt.pipeline.run` with
    ``cutoff_hz=None``, its path for noise-free markers, as in ``gaitopt demo``), whose required wrench
    carries no measurement error: the QP then reproduces it wherever the contacts can.
    ``"least-squares"`` for kinematics from filtered markers or trajectory IK, whose required wrench is
    itself an estimate.

    Parameters
    ----------
    kin : gaitopt.kinematics.types.Kinematics

    Returns
    -------
    str
    """
    return "exact" if _is_exact(kin) else "least-squares"


def smoothness_time_for(kin) -> float:
    """Smoothness time scale for these kinematics, s.

    :data:`DEFAULT_SMOOTHNESS_TIME` (10 ms) for every kinematics.  (Exact kinematics used 1 ms while the
    matching was least squares, so that the smoothness term would not pull the estimate off an exact
    target; with :func:`matching_for` giving exact matching there, smoothness only chooses among the
    splits that reproduce the target, and 10 ms gives the more gradual load transfer.)

    Parameters
    ----------
    kin : gaitopt.kinematics.types.Kinematics

    Returns
    -------
    float
    """
    return DEFAULT_SMOOTHNESS_TIME


def estimate_grf(
    model,
    kin,
    *,
    contacts=None,
    plates=(),
    wrench_method: str = "momentum",
    trunk: str = "auto",
    **options,
) -> ContactLoads:
    """Ground reaction loads per foot from kinematics alone.

    The required wrench (:func:`gaitopt.grf.wrench.required_wrench`, about the whole-body CoM), contact
    detection (:func:`gaitopt.grf.contact.detect_contacts`) and the QP split (:func:`split_wrench`).

    Parameters
    ----------
    model : gaitopt.model.model.Model
    kin : gaitopt.kinematics.types.Kinematics
    contacts : gaitopt.grf.contact.ContactState, optional
        Detected from ``kin`` when not given.
    plates : sequence of gaitopt.io.trial.ForcePlate, optional
        Only their floor height is used (never their forces).
    wrench_method : {"momentum", "inverse-dynamics"}
    trunk : {"auto", "as-is", "upright"}
        ``"auto"`` (default): when the IK held every trunk coordinate locked (no trunk markers,
        :func:`gaitopt.kinematics.trunk.unobserved_trunk_coordinates`), the required wrench is computed with the
        trunk at its mean world orientation (:func:`gaitopt.kinematics.trunk.upright_trunk`: walking stabilises the
        thorax in space, it does not turn rigidly with the pelvis); otherwise, and with ``"as-is"``, the
        kinematics as given; ``"upright"``: the trunk held at its mean world orientation whatever the IK did.
        ``info["trunk"]`` says what was done.
    **options
        Keyword options of :func:`split_wrench` (``matching``, ``mu``, ``n_facets``, ``regularization``, ``landing_regularization``,
        ``smoothness_time``...).  ``smoothness_time`` defaults to :func:`smoothness_time_for` ``(kin)``,
        ``matching`` to :func:`matching_for` ``(kin)`` (exact for exact kinematics).

    Returns
    -------
    gaitopt.grf.types.ContactLoads
        ``source="estimated"``; ``info`` adds ``derivative_method``, ``wrench_method``, contact thresholds, and
        ``landed_in_contact`` and ``pressed_in_contact`` (the contacts' ``ContactState`` fields of those names).
    """
    if trunk not in ("auto", "as-is", "upright"):
        raise ValueError(f"trunk must be 'auto', 'as-is' or 'upright', got {trunk!r}")
    if not isinstance(model, Model) or not hasattr(kin, "q"):
        raise TypeError(f"estimate_grf(model, kin): a gaitopt Model and Kinematics, got {type(model).__name__} and "
                        f"{type(kin).__name__}")
    if contacts is None:
        contacts = detect_contacts(model, kin, plates=plates)
    kin_w = kin if trunk == "as-is" else upright_trunk(model, kin, coordinates=trunk_coordinates(model) if trunk == "upright" else None)
    trunk_info = kin_w.info.get("trunk") if kin_w is not kin else "as given"
    com = model.com_position(np.asarray(kin_w.q, float))
    w = required_wrench(model, kin_w, method=wrench_method, about=com)
    if "smoothness_time" not in options:
        options["smoothness_time"] = smoothness_time_for(kin)
    if "matching" not in options:
        options["matching"] = matching_for(kin)
    if "facet_heading" not in options:
        options["facet_heading"] = walking_heading(model, np.asarray(kin.q, float))
    loads = split_wrench(kin.times, w, com, contacts, body_weight_n=model.total_mass * float(np.linalg.norm(model.gravity_W)), **options)
    loads.info.update(
        {
            "derivative_method": kin.derivative_method,
            "wrench_method": wrench_method,
            "trunk": trunk_info,
            "required_wrench_W": w,
            "p_WCom": com,
            "floor_source": contacts.floor_source,
            "contact_height_on": contacts.height_on,
            "contact_speed_on": contacts.speed_on,
            # The landing rule's contacts of the same detection (gaitopt.gait.detect_events' foot strikes).
            "landed_in_contact": contacts.landed_in_contact,
            # The pressed-point rule's contacts (gaitopt.gait.detect_events' foot offs).
            "pressed_in_contact": contacts.pressed_in_contact,
        }
    )
    return loads


def split_measured_wrench(model, kin, f_W, p_WCp, free_moment, *, contacts=None, plates=(), **options) -> ContactLoads:
    """Split a *measured* combined wrench (both feet on one plate, single-belt treadmill) between the feet.

    Parameters
    ----------
    model : gaitopt.model.model.Model
    kin : gaitopt.kinematics.types.Kinematics
        Kinematics at the same times as the measured loads.
    f_W, p_WCp : ndarray, shape (T, 3) or (T, K, 3)
        Measured force (N) and CoP (m) of one or several plates, world frame.
    free_moment : ndarray, shape (T,) or (T, K)
        Measured free moment, N·m.
    contacts : gaitopt.grf.contact.ContactState, optional
    plates : sequence of gaitopt.io.trial.ForcePlate, optional
        For the floor height when ``contacts`` is not given.
    **options
        As :func:`split_wrench`.

    Returns
    -------
    gaitopt.grf.types.ContactLoads
        ``source="measured-split"``; ``unmatched_W`` about the whole-body CoM.
    """
    if contacts is None:
        contacts = detect_contacts(model, kin, plates=plates)
    com = model.com_position(np.asarray(kin.q, float))
    w = plate_wrench(f_W, p_WCp, free_moment, com)
    loads = split_wrench(
        kin.times, w, com, contacts, body_weight_n=model.total_mass * float(np.linalg.norm(model.gravity_W)), source="measured-split", **options
    )
    loads.info["target_wrench_W"] = w
    return loads
