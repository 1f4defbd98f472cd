"""Marker inverse kinematics by weighted least squares, frame by frame.

For every frame t the solver minimises OpenSim's IK objective

.. math::

    c_t(q) = \\sum_m w_m \\lVert p_{WM}(q) - \\hat p_{WM,t} \\rVert^2 + \\sum_c w_c (q_c - \\bar q_c)^2

over the free coordinates, with the coordinates' ranges as bounds and locked coordinates held at
their default.  Markers missing in a frame (NaN) drop out of that frame's sum.

Solver: a bounded Levenberg-Marquardt (Gauss-Newton with Marquardt's diagonal damping, a step
clipped to the bounds, an active set for coordinates pinned at a bound), run on many frames at
once with numpy: marker positions and Jacobians come from the model's Drake kinematic tree,
extracted once (:mod:`gaitopt.kinematics._fastfk`, checked against Drake's
``CalcPointsPositions`` / ``CalcJacobianTranslationalVelocity``).

Order of solution (the warm start):

1. the first frame is initialised automatically: the root (pelvis) coordinates are fitted to
   the markers of the root body from several headings, then all coordinates from several
   perturbations of the default pose; the lowest cost wins;
2. *key frames*, every ``keyframe_spacing_s`` (0.25 s), are solved in sequence, each starting
   from the previous key frame's solution;
3. the frames between key frames are then solved together, each starting from the linear
   interpolation of its solved neighbours, in intervals divided by 4 each pass;
4. steps 2-3 only provide warm starts and stop at a coarse tolerance (:data:`COARSE_X_TOL`); every
   frame is then finished to the requested accuracy in one batch, continuing from its own coarse
   solution with the damping it had reached;
5. a frame whose cost is well above a neighbour's is re-solved from that neighbour's solution
   (the better answer is kept), guarding against a wrong local minimum.

Gauss-Newton converges only linearly on large-residual marker fits; where two successive steps lie
along one direction the step to the limit of that geometric series is tried beside the plain step
(in the same batch, see :func:`_lm`).

Every frame is therefore warm-started from solved neighbouring frames, and the cost is linear in
the number of frames.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

from gaitopt.errors import InputFileError, MissingDataError, SolveError
from gaitopt.io.opensim import read_ik_setup, read_storage, read_trc
from gaitopt.kinematics._fastfk import KinematicTree
from gaitopt.kinematics._solver import FRAME_IK, bound_active_set, damped_dense_step, project
from gaitopt.kinematics.types import Kinematics
from gaitopt.model.osim import load_osim
from gaitopt.io.trial import source_name

__all__ = ["CoordinateTask", "IKProblem", "solve_ik", "marker_errors", "summarize", "pose_support", "run_info"]


@dataclass(frozen=True)
class CoordinateTask:
    """A coordinate target added to the IK objective (OpenSim ``IKCoordinateTask``).

    Attributes
    ----------
    name : str
        Coordinate name.
    weight : float
        Weight ``w_c`` of ``(q_c - value)²`` (1/rad² or 1/m², same scale as marker weights in 1/m²).
    value : float or None
        Target in rad or m; ``None`` means the model's default value (OpenSim ``default_value``).
    """

    name: str
    weight: float
    value: float | None = None


_TREES: "weakref.WeakKeyDictionary" = None


def _tree_for(model) -> KinematicTree:
    """The model's kinematic tree, extracted once per model object (cached weakly)."""
    global _TREES
    import weakref

    if _TREES is None:
        _TREES = weakref.WeakKeyDictionary()
    try:
        tree = _TREES.get(model)
    except TypeError:  # not weak-referenceable
        return KinematicTree(model)
    if tree is None:
        tree = KinematicTree(model)
        _TREES[model] = tree
    return tree


class IKProblem:
    """The static part of an IK problem: model, markers used, weights, bounds and tasks.

    Build it once per (model, marker set); :func:`solve_ik` uses it for every frame.

    Parameters
    ----------
    model : gaitopt.model.model.Model
    marker_names : sequence of str
        Markers available in the trial; those absent from the model are ignored.
    marker_weights : mapping of str to float, optional
        Per-marker weights (OpenSim ``IKMarkerTask`` weights).  When given, only the markers it
        names with a positive weight are used (as OpenSim does with a task set); default: every
        model marker present in the trial with weight 1.
    coordinate_tasks : sequence of CoordinateTask
        Extra coordinate targets.

    Notes
    -----
    Bounds: the coordinates' ranges, except for models imported from OpenSim (``metadata["format"]
    == "osim"``), where, as in OpenSim's IK, only ``clamped`` coordinates are bounded.
    """

    def __init__(self, model, marker_names: Sequence[str], *, marker_weights: Mapping[str, float] | None = None, coordinate_tasks: Sequence[CoordinateTask] = ()):
        self.model = model
        self.tree = _tree_for(model)
        model_markers = {m.name: m for m in model.markers}
        trial_names = list(marker_names)
        used, weights, missing = [], [], []
        if marker_weights is None:
            for n in trial_names:
                if n in model_markers:
                    used.append(n)
                    weights.append(1.0)
            missing = [n for n in model_markers if n not in set(trial_names)]
        else:
            tset = set(trial_names)
            for n, w in marker_weights.items():
                if w is not None and not (np.isfinite(float(w)) and float(w) >= 0):
                    raise InputFileError(f"marker weight of {n}: {w!r}; a weight must be a finite number >= 0 (0 leaves the "
                                         "marker out)")
                if w is None or float(w) == 0:
                    continue
                if n not in model_markers or n not in tset:
                    missing.append(n)
                    continue
                used.append(n)
                weights.append(float(w))
        if len(used) < 3 and marker_weights is not None:
            raise MissingDataError(
                f"model {model.name!r}: the marker weights (marker_weights, or the IK task set) name {len(used)} marker(s) that are in "
                f"both the model and the trial ({', '.join(used) or 'none'}); at least 3 are needed. Weighted but not found: "
                f"{', '.join(missing[:12]) or 'none'}; trial markers: {', '.join(trial_names)}"
            )
        if len(used) < 3:
            raise MissingDataError(
                f"model {model.name!r}: only {len(used)} of its markers ({', '.join(used) or 'none'}) are in the trial; "
                f"at least 3 are needed. Model markers: {', '.join(model_markers)}; trial markers: {', '.join(trial_names)}"
            )
        self.marker_names = tuple(used)
        self.unused_model_markers = tuple(missing)
        kept = set(used)
        self.ignored_trial_markers = tuple(n for n in trial_names if n not in kept and n not in model_markers)
        # in the model and the trial, but given no weight (a marker an IK task set disables)
        self.weighted_out_markers = tuple(n for n in trial_names if n not in kept and n in model_markers)
        self.trial_index = np.array([trial_names.index(n) for n in used], dtype=int)
        self.weights = np.array(weights, float)
        specs = [model_markers[n] for n in used]
        self.slots = np.array([self.tree.body_slot(s.body) for s in specs], dtype=int)
        self.p_BM = np.array([s.p_BM for s in specs], float).reshape(-1, 3)
        # Coordinate tasks.
        ci, cw, cv = [], [], []
        for task in coordinate_tasks:
            i = model.coordinate_index(task.name)
            if task.weight <= 0:
                continue
            ci.append(i)
            cw.append(float(task.weight))
            cv.append(float(model.default_q[i] if task.value is None else task.value))
        self.task_index = np.array(ci, dtype=int)
        self.task_weight = np.array(cw, float)
        self.task_value = np.array(cv, float)
        self.lower = model.lower.copy()
        self.upper = model.upper.copy()
        if (model.metadata or {}).get("format") == "osim":
            # OpenSim semantics: a coordinate's range bounds IK only when the coordinate is clamped.
            clamped = np.array([bool(getattr(c, "clamped", True)) for c in model.coordinates])
            self.lower[~clamped] = -np.inf
            self.upper[~clamped] = np.inf
        self.free = ~model.locked
        self.default_q = np.clip(model.default_q, self.lower, self.upper)
        # Root coordinates and the one that turns the body about the vertical (for heading seeds).
        self.root = np.array([model.coordinate_index(n) for n in model.floating_coordinates], dtype=int)
        self.root_body_markers = self._root_body_markers()
        self.heading = self._heading_coordinate()

    # ------------------------------------------------------------- helpers
    def _root_body_markers(self):
        """Indices (into ``marker_names``) of markers on the body moved by the root joints only."""
        if len(self.root) == 0:
            return np.arange(len(self.marker_names))
        root_dofs = set(self.model.coordinate_drake_indices[self.root].tolist())
        dofs = self.tree.body_dofs[self.slots]  # (M, nqd)
        on_root = np.array([set(np.flatnonzero(d).tolist()) <= root_dofs for d in dofs])
        return np.flatnonzero(on_root)

    def _heading_coordinate(self):
        """Root rotational coordinate whose axis is most vertical in the default pose (or None)."""
        if len(self.root) == 0:
            return None
        q_d, _ = self.tree.drake_positions_and_map(self.default_q[None])
        _, _, a_W, _ = self.tree.body_poses(q_d)
        best, best_c = None, 0.7
        for i in self.root:
            k = self.model.coordinate_drake_indices[i]
            if self.tree.is_revolute[k]:
                c = abs(a_W[0, k, 2])
                if c > best_c:
                    best, best_c = int(i), c
        return best

    def targets(self, p_WM_trial: np.ndarray):
        """Measured positions of the used markers and their per-frame weights.

        Parameters
        ----------
        p_WM_trial : ndarray, shape (T, M_trial, 3)

        Returns
        -------
        targets : ndarray, shape (T, M, 3), NaN replaced by 0
        w : ndarray, shape (T, M), 0 where missing
        """
        x = np.asarray(p_WM_trial, float)[:, self.trial_index, :]
        ok = np.all(np.isfinite(x), axis=2)
        w = self.weights[None, :] * ok
        return np.where(ok[..., None], x, 0.0), w

    def fk(self, q, *, jacobian=True):
        """Model positions (and Jacobians) of the used markers, shapes (T, M, 3) and (T, M, 3, nq)."""
        return self.tree.points(q, self.slots, self.p_BM, jacobian=jacobian)

    def cost(self, q, targets, w):
        """Objective value per frame, shape (T,)."""
        p = self.fk(q, jacobian=False)
        r = p - targets
        c = np.einsum("tm,tmk,tmk->t", w, r, r)
        if len(self.task_index):
            c = c + ((q[:, self.task_index] - self.task_value) ** 2 * self.task_weight).sum(1)
        return c


# ---------------------------------------------------------------------------- LM core
def _lm(prob: IKProblem, q0, targets, w, *, free=None, max_iterations=50, x_tol=1e-6, f_tol=1e-12, markers=None, task_values=None,
        extrapolate=True, mu0=None, return_mu=False):
    """Bounded Levenberg-Marquardt on a batch of independent problems.

    Parameters
    ----------
    q0 : ndarray, shape (B, nq)
    targets : ndarray, shape (B, M, 3)
    w : ndarray, shape (B, M)
    free : ndarray of bool, shape (nq,), optional
        Coordinates allowed to move (default: the unlocked ones).
    markers : ndarray of int, optional
        Restrict to these marker indices (e.g. root-body markers).
    task_values : ndarray, shape (B, n_tasks), optional
        Per-problem coordinate-task targets (default: ``prob.task_value``).
    extrapolate : bool
        Where two successive accepted steps lie along one direction (|cosine| above
        :data:`EXTRAPOLATION_COSINE`: the same way, or alternating), Gauss-Newton is converging linearly
        along it with ratio ``ρ = δ_k·δ_{k-1} / |δ_{k-1}|²`` (negative when it overshoots); the step to the
        limit of that geometric series,
        ``δ_k / (1 - ρ)``, is then evaluated beside the plain step (in the same batch) and the one of
        lower cost is taken, when it does not raise the cost.  Every accepted step still lowers the
        cost and convergence is still declared on a step below ``x_tol``: the same minimum in fewer
        iterations (large-residual marker fits converge only linearly, ρ ≈ 0.25-0.5).

    mu0 : ndarray, shape (B,), optional
        Initial damping per problem (default ``FRAME_IK.initial``): a solve continued from an earlier
        one's result keeps its damping (restarting at the initial damping would shorten the steps along
        weakly observed directions and stop them early).
    return_mu : bool
        Also return the final damping (to continue the solve later with ``mu0``).

    Returns
    -------
    q : ndarray (B, nq), cost : ndarray (B,), iterations : ndarray (B,), converged : ndarray (B,) bool
        And, with ``return_mu``, mu : ndarray (B,).
    """
    tree = prob.tree
    slots, p_BM = prob.slots, prob.p_BM
    if markers is not None:
        slots, p_BM = slots[markers], p_BM[markers]
        targets, w = targets[:, markers], w[:, markers]
    free = prob.free if free is None else free
    lo, hi = prob.lower, prob.upper
    B, nq = q0.shape
    ti, tw = prob.task_index, prob.task_weight
    tv = np.broadcast_to(prob.task_value, (B, len(ti))) if task_values is None else np.asarray(task_values, float)
    if markers is not None:
        keep = free[ti] if len(ti) else np.zeros(0, bool)
        ti, tw, tv = ti[keep], tw[keep], tv[:, keep]
    q = np.clip(np.array(q0, float), lo, hi)
    q[:, ~free] = np.clip(q0[:, ~free], lo[~free], hi[~free])

    def evaluate(qb, tb, wb, tvb):
        p, J = tree.points(qb, slots, p_BM)
        r = p - tb
        sw = np.sqrt(wb)[..., None]
        rw = (r * sw).reshape(len(qb), -1)
        J *= sw[..., None]  # in place: J is this call's own array (no second (B, 3M, nq) buffer)
        Jw = J.reshape(len(qb), -1, nq)
        c = np.einsum("ti,ti->t", rw, rw)
        if len(ti):
            e = qb[:, ti] - tvb
            c = c + (e**2 * tw).sum(1)
        return c, rw, Jw

    cost, rw, Jw = evaluate(q, targets, w, tv)
    iters = np.zeros(B, int)
    converged = np.zeros(B, bool)
    # Working copies of the frames still iterating (compacted when some finish: no gathers per iteration).
    idx = np.arange(B)
    qw, cw, rww, Jww = q.copy(), cost.copy(), rw, Jw
    tgw, wgw, tvw = targets, w, tv
    muw = np.full(B, FRAME_IK.initial) if mu0 is None else np.array(mu0, float)
    mu = muw.copy()
    itw = np.zeros(B, int)
    pdw = np.zeros((B, nq))
    for _ in range(max_iterations):
        if len(idx) == 0:
            break
        n = len(idx)
        JT = Jww.transpose(0, 2, 1)
        g = np.matmul(JT, rww[..., None])[..., 0]
        H = np.matmul(JT, Jww)
        if len(ti):
            g[:, ti] += tw * (qw[:, ti] - tvw)
            H[:, ti, ti] += tw
        fixed = bound_active_set(qw, g, lo, hi, free)
        dq = damped_dense_step(H, g, fixed, muw)
        q_try = project(qw + dq, lo, hi)
        ex = ()
        if extrapolate:
            dd, pp, ss = np.einsum("bi,bi->b", dq, pdw), np.einsum("bi,bi->b", pdw, pdw), np.einsum("bi,bi->b", dq, dq)
            with np.errstate(invalid="ignore", divide="ignore"):
                rho = dd / pp
                ex = np.flatnonzero((np.abs(dd) > EXTRAPOLATION_COSINE * np.sqrt(pp * ss)) & (np.abs(rho) < EXTRAPOLATION_MAX_RATIO))
        if len(ex):
            q_ex = project(qw[ex] + dq[ex] / (1.0 - rho[ex, None]), lo, hi)
            sel = np.r_[np.arange(n), ex]
            c2, rw2, Jw2 = evaluate(np.concatenate([q_try, q_ex]), tgw[sel], wgw[sel], tvw[sel])
            better = np.flatnonzero(c2[n:] < c2[:n][ex])
            c_try, rw_try, Jw_try = c2[:n], rw2[:n], Jw2[:n]
            if len(better):
                bx = ex[better]
                q_try[bx], c_try[bx], rw_try[bx], Jw_try[bx] = q_ex[better], c2[n + better], rw2[n + better], Jw2[n + better]
        else:
            c_try, rw_try, Jw_try = evaluate(q_try, tgw, wgw, tvw)
        step = np.abs(q_try - qw).max(axis=1)
        ok = c_try <= cw
        dec = cw - c_try
        small = (step < x_tol) | (ok & (dec <= f_tol * cw))
        if ok.all():
            qw, cw, rww, Jww = q_try, c_try, rw_try, Jw_try
            muw = FRAME_IK.accepted(muw)
            pdw = dq  # the plain step: the ratio is measured between Gauss-Newton steps
        else:
            qw[ok], cw[ok], rww[ok], Jww[ok] = q_try[ok], c_try[ok], rw_try[ok], Jw_try[ok]
            muw = np.where(ok, FRAME_IK.accepted(muw), FRAME_IK.rejected(muw))
            pdw = np.where(ok[:, None], dq, 0.0)
        itw = itw + 1
        fin = small | FRAME_IK.exhausted(muw)
        if fin.any():
            f = idx[fin]
            q[f], cost[f], iters[f], converged[f], mu[f] = qw[fin], cw[fin], itw[fin], small[fin], muw[fin]
            keep = ~fin
            idx = idx[keep]
            qw, cw, rww, Jww, muw, itw, pdw = qw[keep], cw[keep], rww[keep], Jww[keep], muw[keep], itw[keep], pdw[keep]
            tgw, wgw, tvw = tgw[keep], wgw[keep], tvw[keep]
    if len(idx):
        q[idx], cost[idx], iters[idx], mu[idx] = qw, cw, itw, muw
    if return_mu:
        return q, cost, iters, converged, mu
    return q, cost, iters, converged


# ---------------------------------------------------------------------------- initialisation
def _initial_pose(prob: IKProblem, targets1, w1, *, n_headings=8, n_seeds=6, rng_seed=0, task_values=None):
    """Automatic initial pose for one frame (targets1 (M, 3), w1 (M,)); returns q (nq,), cost."""
    nq = prob.model.nq
    q_def = prob.default_q.copy()
    valid = w1 > 0
    if len(prob.root):
        # Root translation: put the model's marker centroid on the measured one.
        p0 = prob.fk(q_def[None], jacobian=False)[0]
        shift = (targets1[valid] - p0[valid]).mean(axis=0)
        seeds = np.tile(q_def, (n_headings, 1))
        for i in prob.root:
            k = prob.model.coordinate_drake_indices[i]
            if prob.tree.is_prismatic[k]:
                _, _, a_W, _ = prob.tree.body_poses(prob.tree.drake_positions_and_map(q_def[None])[0])
                seeds[:, i] += float(a_W[0, k] @ shift)
        if prob.heading is not None:
            seeds[:, prob.heading] = np.linspace(-np.pi, np.pi, n_headings, endpoint=False)
        rm = prob.root_body_markers
        rm = rm[valid[rm]]
        if len(rm) < 3:
            rm = np.flatnonzero(valid)
        free_root = np.zeros(nq, bool)
        free_root[prob.root] = prob.free[prob.root]
        T1 = np.broadcast_to(targets1, (n_headings,) + targets1.shape)
        W1 = np.broadcast_to(w1, (n_headings,) + w1.shape)
        tv1 = None if task_values is None else np.broadcast_to(task_values, (n_headings, len(task_values)))
        qr, cr, _, _ = _lm(prob, seeds, T1, W1, free=free_root, markers=rm, max_iterations=20, task_values=tv1, x_tol=1e-4, f_tol=1e-4)
        q_start = _canonical_angles(prob, qr[int(np.argmin(cr))][None])[0]
    else:
        q_start = q_def
    # Seeds for the other coordinates: the default and random perturbations inside the limits.
    rng = np.random.default_rng(rng_seed)
    seeds = np.tile(q_start, (n_seeds, 1))
    joints = np.setdiff1d(np.flatnonzero(prob.free), prob.root)
    rot = np.array([prob.model.coordinate_units[i] == "rad" for i in joints], bool)
    joints = joints[rot]
    seeds[1:, joints] += rng.uniform(-0.5, 0.5, (n_seeds - 1, len(joints)))
    seeds = np.clip(seeds, prob.lower, prob.upper)
    T1 = np.broadcast_to(targets1, (n_seeds,) + targets1.shape)
    W1 = np.broadcast_to(w1, (n_seeds,) + w1.shape)
    tv1 = None if task_values is None else np.broadcast_to(task_values, (n_seeds, len(task_values)))
    # A coarse solve: the first key frame refines the winner to full accuracy.
    qs, cs, _, _ = _lm(prob, seeds, T1, W1, max_iterations=30, task_values=tv1, x_tol=1e-5, f_tol=1e-6)
    b = int(np.argmin(cs))
    return _canonical_angles(prob, qs[b][None])[0], cs[b]


# ---------------------------------------------------------------------------- trial solve
def trial_arrays(trial, time_range):
    times = np.asarray(trial.times, float)
    sel = np.ones(len(times), bool)
    if time_range is not None:
        t0, t1 = time_range
        eps = 1e-9 * max(1.0, abs(t1))
        sel = (times >= t0 - eps) & (times <= t1 + eps)
        if not sel.any():
            src = source_name(trial)
            raise MissingDataError(f"{src}: no frame in time range {t0}-{t1} s (trial spans {times[0]:.3f}-{times[-1]:.3f} s)")
    return times[sel], np.asarray(trial.p_WM, float)[sel]


def keyframe_interval_for(times: np.ndarray, spacing_s: float) -> int:
    """Frames between key frames for a trial sampled at ``times`` (at least 1)."""
    if len(times) < 2:
        return 1
    dt = float(np.median(np.diff(times)))
    return max(1, int(round(spacing_s / dt))) if dt > 0 else 1


MISFIT_FLOOR_M = 0.005
"""Marker error (m) below which a cost difference between neighbouring frames is not taken as a wrong minimum."""

REPAIR_JUMP = 1.25
"""A frame whose cost exceeds a neighbour's by this factor is re-solved from the neighbour."""

KEYFRAME_JUMP = 2.0
"""A key frame whose cost exceeds the previous key frame's by this factor (0.25 s earlier) is
also tried from fresh starts (extrapolation, automatic initialisation)."""

EXTRAPOLATION_COSINE = 0.95
"""Two successive Gauss-Newton steps whose |cosine| exceeds this are taken as linear convergence along one direction (see :func:`_lm`)."""

EXTRAPOLATION_MAX_RATIO = 0.9
"""Largest |ρ| extrapolated (the limit step δ/(1-ρ) is at most 10 plain steps' length)."""

COARSE_X_TOL = 1e-3
"""Step (rad or m) below which a key frame or fill-in frame is solved well enough to serve as a warm start.

The key frames and the fill-in passes of :func:`solve_frames` only provide starting points: each frame
is then finished to the requested accuracy in one batch of all frames, continuing from its own coarse
solution (so it ends in the same minimum, to the final tolerance).  1e-3 rad (0.06°) / 1 mm is far below
the frame-to-frame motion that the interpolated warm starts already differ by, and the convergence
tail of the slowest frames (Gauss-Newton converges only linearly on large residuals) is paid once
instead of once per pass."""

COARSE_F_TOL = 1e-6
"""Relative cost decrease below which a warm-start solve stops (see :data:`COARSE_X_TOL`)."""

KEYFRAME_SPACING_S = 0.25
"""Default time between sequentially solved key frames, s (a quarter of a gait cycle's step)."""


SUPPORT_MARKER_NOISE_M = 0.01
"""Marker noise σ_m (m) at which the per-frame observability of the pose is judged (as in calibration)."""

SUPPORT_SD_RAD = np.deg2rad(30.0)
"""A rotational coordinate is *determined* in a frame when its posterior sd at σ_m is below this
(rad).  Markers either pin a coordinate (sd of a few degrees; the calibration locks coordinates
whose sd exceeds 10° on average) or, when the markers that see it are missing, leave it free
(sd of 10⁵ degrees and more); 30° -- half a typical gait range of motion -- separates the two with
margin on both sides, so that a weakly resolved coordinate (subtalar from ankle and toe markers,
sd 10-20°) does not count as missing."""

SUPPORT_SD_M = 0.05
"""Same for translational coordinates, m."""

SUPPORT_MIN_FRACTION = 0.5
"""A free coordinate enters the per-frame support test when it is observed in at least this
fraction of the frames: coordinates the markers rarely see (a marker present in a few frames
only) must not decide which frames count as solved."""


def pose_support(prob: IKProblem, q: np.ndarray, w: np.ndarray, *, marker_noise_m: float = SUPPORT_MARKER_NOISE_M,
                 sd_rad: float = SUPPORT_SD_RAD, sd_m: float = SUPPORT_SD_M, min_fraction: float = SUPPORT_MIN_FRACTION):
    """Which frames have markers enough to determine the pose.

    A coordinate is *observed* in frame t when its posterior standard deviation from that
    frame's markers, ``sqrt([(JᵀWJ/σ_m²)⁻¹]_ii)`` over the free coordinates at ``q_t``, is below
    ``sd_rad`` (rotations) or ``sd_m`` (translations).  A frame is *supported* when the free
    root (floating-base) coordinates and every coordinate observed in at least ``min_fraction``
    of the frames are observed in it.

    Parameters
    ----------
    prob : IKProblem
    q : ndarray, shape (T, nq)
        Poses at which the Jacobians are evaluated (rad, m).
    w : ndarray, shape (T, M)
        Marker weights per frame, 0 where missing.
    marker_noise_m, sd_rad, sd_m, min_fraction : float
        See the module constants ``SUPPORT_*`` (defaults 10 mm, 30°, 50 mm, 0.5).

    Returns
    -------
    supported : ndarray of bool, shape (T,)
    observed : ndarray of bool, shape (T, nq)
        False for locked coordinates.
    checked : ndarray of bool, shape (nq,)
        Coordinates entering the test.
    """
    q = np.asarray(q, float)
    T, nq = q.shape
    free = np.flatnonzero(prob.free)
    observed = np.zeros((T, nq), bool)
    if len(free) == 0:
        return np.ones(T, bool), observed, np.zeros(nq, bool)
    units = np.array(prob.model.coordinate_units)[free]
    thr = np.where(units == "m", sd_m, sd_rad)
    rel = w / marker_noise_m**2
    for a in range(0, T, 256):
        b = min(T, a + 256)
        _, J = prob.fk(q[a:b])
        Jf = J[..., free] * np.sqrt(rel[a:b])[..., None, None]
        Jf = Jf.reshape(b - a, -1, len(free))
        H = np.matmul(Jf.transpose(0, 2, 1), Jf)
        lam, V = np.linalg.eigh(H)
        # Pseudo-inverse with a floor on the eigenvalues: a direction without information gives a
        # huge variance to every coordinate it involves.
        lam = np.maximum(lam, np.maximum(1e-12 * lam[:, -1:], 1e-300))
        var = np.einsum("tik,tk->ti", V**2, 1.0 / lam)
        observed[a:b, free] = np.sqrt(var) < thr
    frac = observed.mean(axis=0) if T else np.zeros(nq)
    checked = np.zeros(nq, bool)
    checked[free] = frac[free] >= min_fraction
    checked[prob.root] = prob.free[prob.root]  # without the root, no pose at all
    supported = observed[:, checked].all(axis=1) if checked.any() else np.ones(T, bool)
    return supported, observed, checked


def supported_range(prob, q, w, times, source: str):
    """Slice of the frames from the first to the last supported one, and the support arrays.

    Raises
    ------
    MissingDataError
        No frame is supported.
    """
    supported, observed, checked = pose_support(prob, q, w)
    if not supported.any():
        names = prob.model.coordinate_names
        worst = np.argsort(observed[:, prob.free].mean(axis=0))[:3]
        free_names = [names[i] for i in np.flatnonzero(prob.free)]
        raise MissingDataError(
            f"{source}: no frame has markers enough to determine the pose of model {prob.model.name!r} "
            f"(least observed: {', '.join(free_names[i] for i in worst)}); check the marker labels and gaps, or lock those coordinates")
    idx = np.flatnonzero(supported)
    return slice(int(idx[0]), int(idx[-1]) + 1), supported, observed, checked


def trim_info(times, sl, supported, observed, checked, prob, *, source="trial", w=None):
    """Describe (and warn about) the kept range ``sl`` of ``times``."""
    T = len(times)
    n0, n1 = sl.start, T - sl.stop
    inner = ~supported[sl]
    few = int(((w[sl] > 0).sum(axis=1) < 3).sum()) if w is not None else 0
    if n0 or n1:
        warnings.warn(f"{source}: the markers determine the pose only from {times[sl.start]:.3f} s to {times[sl.stop - 1]:.3f} s; "
                      f"IK solved that range ({sl.stop - sl.start} of {T} frames: {n0} dropped at the start, {n1} at the end)", stacklevel=3)
    if inner.any():
        warnings.warn(f"{source}: {int(inner.sum())} frame(s) inside the solved range have markers too few to determine the pose "
                      f"({few} with fewer than 3 markers); their coordinates are bridged from the neighbouring frames "
                      "(info['pose_supported'] is False there)", stacklevel=3)
    return {
        "trimmed": bool(n0 or n1),
        "input_time_range_s": (float(times[0]), float(times[-1])),
        "time_range_s": (float(times[sl.start]), float(times[sl.stop - 1])),
        "frames_dropped_start": int(n0),
        "frames_dropped_end": int(n1),
        "reason": "frames whose markers do not determine the pose (posterior sd > "
                  f"{np.rad2deg(SUPPORT_SD_RAD):.0f}° / {1000 * SUPPORT_SD_M:.0f} mm at σ_m = {1000 * SUPPORT_MARKER_NOISE_M:.0f} mm)",
    }


def solve_ik(
    model,
    trial,
    *,
    marker_weights: Mapping[str, float] | None = None,
    coordinate_tasks: Sequence[CoordinateTask] = (),
    time_range: tuple[float, float] | None = None,
    keyframe_spacing_s: float = KEYFRAME_SPACING_S,
    accuracy: float = 1e-5,
    max_iterations: int = 100,
    initial_q: np.ndarray | None = None,
    trim_unsupported: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> Kinematics:
    """Fit the model to the trial's markers frame by frame.

    Parameters
    ----------
    model : gaitopt.model.model.Model
    trial : gaitopt.io.trial.Trial
        Markers ``p_WM`` (T, M, 3) in m, world frame; NaN where missing.
    marker_weights : mapping, optional
        Marker name -> weight (OpenSim IK task set).  Default: weight 1 for every model marker
        found in the trial.
    coordinate_tasks : sequence of CoordinateTask
        Coordinate targets (OpenSim ``IKCoordinateTask``).
    time_range : (float, float), optional
        Solve only frames with ``t0 <= t <= t1`` (s).  Default: all frames.
    keyframe_spacing_s : float
        Time between sequentially solved key frames (default 0.25 s); the frames in between
        are solved in batches from interpolated warm starts.  0 solves every frame in sequence.
    accuracy : float
        A frame has converged when a Levenberg-Marquardt step changes no coordinate by more
        than this (rad or m), or the cost by less than ``accuracy / 1000`` relative (default
        1e-5: weakly observed coordinates, which converge only linearly, stop once the cost is
        flat to 1e-8).
    max_iterations : int
        Levenberg-Marquardt iterations per frame and pass (default 100; flat directions with
        large residuals converge only linearly).
    initial_q : ndarray, shape (nq,), optional
        Initial pose of the first frame; default: found automatically.
    trim_unsupported : bool
        Drop the leading and trailing frames whose markers do not determine the pose (see
        :func:`pose_support`); default False (every frame, as OpenSim's IK tool reports).
    progress : callable(done, total), optional
        Called after each batch with the number of frames solved so far.

    Returns
    -------
    Kinematics
        ``q`` (T, nq); ``qd``/``qdd`` by central finite differences (``numpy.gradient``) of
        ``q`` -- use :func:`gaitopt.kinematics.solve_trajectory` for smooth derivatives.
        ``marker_error`` (T, M) m, ``marker_rms`` (T,) (unweighted, over present markers, as
        OpenSim's ``marker_error_RMS``), ``marker_max`` (T,); ``info`` holds ``worst_marker``
        (T,) names, ``iterations``, ``converged`` and ``cost`` (T,) (cost NaN on frames with
        fewer than 3 markers, whose coordinates are interpolated), wall time and the markers
        used/ignored, ``pose_supported`` (T,) bool (see :func:`pose_support`),
        ``locked_coordinates``, ``unobserved_coordinates`` and, with ``trim_unsupported``,
        ``support_range`` (the input and kept time ranges).

    Raises
    ------
    MissingDataError
        Fewer than 3 model markers in the trial, or no frame in ``time_range``; with
        ``trim_unsupported``, no frame whose markers determine the pose.
    SolveError
        No frame has 3 or more markers present.
    """
    t_start = time.perf_counter()
    times, p_WM = trial_arrays(trial, time_range)
    prob = IKProblem(model, trial.marker_names, marker_weights=marker_weights, coordinate_tasks=coordinate_tasks)
    targets, w = prob.targets(p_WM)
    K = keyframe_interval_for(times, keyframe_spacing_s) if keyframe_spacing_s > 0 else 1
    q, cost, iters, conv = solve_frames(prob, targets, w, keyframe_interval=K, max_iterations=max_iterations, initial_q=initial_q,
                                         progress=progress, x_tol=accuracy, f_tol=1e-3 * accuracy, warn_interpolated=not trim_unsupported)
    extra = {"keyframe_interval": K}
    support = None
    if trim_unsupported:
        src = source_name(trial)
        sl, sup, obs, chk = supported_range(prob, q, w, times, src)
        extra["support_range"] = trim_info(times, sl, sup, obs, chk, prob, source=src, w=w)
        times, targets, w, q, cost, iters, conv = (a[sl] for a in (times, targets, w, q, cost, iters, conv))
        support = (sup[sl], obs[sl], chk)
    wall = time.perf_counter() - t_start
    return package_kinematics(prob, times, q, targets, w, cost, iters, conv, wall, derivative="central finite differences of per-frame IK (numpy.gradient)",
                    extra=extra, support=support)


def solve_frames(prob, targets, w, *, keyframe_interval=8, refine=4, max_iterations=100, initial_q=None, progress=None,
                  task_values=None, x_tol=1e-6, f_tol=1e-12, warn_interpolated=True):
    """Solve all frames (see the module docstring for the order). Returns q, cost, iters, converged."""
    T = len(targets)
    nq = prob.model.nq
    n_present = (w > 0).sum(axis=1)
    usable = n_present >= 3
    if not usable.any():
        raise SolveError(f"model {prob.model.name!r}: no frame has 3 or more of the markers {', '.join(prob.marker_names)} present")
    q = np.full((T, nq), np.nan)
    cost = np.full(T, np.nan)
    iters = np.zeros(T, int)
    conv = np.zeros(T, bool)
    mu = np.full(T, FRAME_IK.initial)
    solved = np.zeros(T, bool)
    frames = np.flatnonzero(usable)
    f0 = frames[0]
    tvs = np.broadcast_to(prob.task_value, (T, len(prob.task_value))) if task_values is None else np.asarray(task_values, float)
    tol = dict(x_tol=x_tol, f_tol=f_tol, max_iterations=max_iterations)
    # Key frames and fill-in passes only provide warm starts: solved to the coarse tolerance, then every
    # frame is finished to ``tol`` in one batch (each frame continues to its own minimum; see COARSE_X_TOL).
    coarse = dict(x_tol=max(x_tol, COARSE_X_TOL), f_tol=max(f_tol, COARSE_F_TOL), max_iterations=max_iterations)
    if initial_q is None:
        q_init, _ = _initial_pose(prob, targets[f0], w[f0], task_values=tvs[f0])
    else:
        q_init = np.asarray(initial_q, float)
    K = max(1, int(keyframe_interval))
    keys = frames[::K]
    if keys[-1] != frames[-1]:
        keys = np.append(keys, frames[-1])
    done_count = 0
    prev, prev2, c_prev = q_init, None, None
    for k in keys:
        # Warm start from the previous key frame.
        qk, ck, ik_, cv, mk = _lm(prob, prev[None], targets[k : k + 1], w[k : k + 1], task_values=tvs[k : k + 1], return_mu=True, **coarse)
        if c_prev is not None and ck[0] > KEYFRAME_JUMP * c_prev + _cost_floor(w[k]):
            # The cost jumped: maybe another local minimum.  Also try the constant-velocity
            # extrapolation of the last two key frames and a fresh automatic initialisation.
            alts = [_initial_pose(prob, targets[k], w[k], task_values=tvs[k])[0]]
            if prev2 is not None:
                alts.append(np.clip(2 * prev - prev2, prob.lower, prob.upper))
            A = np.array(alts)
            qa, ca, ia, cva, ma = _lm(prob, A, np.repeat(targets[k : k + 1], len(A), 0), np.repeat(w[k : k + 1], len(A), 0),
                                      task_values=np.repeat(tvs[k : k + 1], len(A), 0), return_mu=True, **coarse)
            b = int(np.argmin(ca))
            if ca[b] < ck[0]:
                qk, ck, ik_, cv, mk = qa[b : b + 1], ca[b : b + 1], ik_ + ia[b : b + 1], cva[b : b + 1], ma[b : b + 1]
        q[k], cost[k], iters[k], conv[k], mu[k] = qk[0], ck[0], ik_[0], cv[0], mk[0]
        solved[k] = True
        prev2, prev, c_prev = prev, qk[0], ck[0]
        done_count += 1
    if progress:
        progress(done_count, len(frames))
    # Fill in between key frames, dividing the interval by `refine` each pass.
    step = K
    while not solved[frames].all():
        step = max(1, step // max(2, int(refine)))
        todo = np.array([f for i, f in enumerate(frames) if not solved[f] and (i % step == 0 or step == 1)], dtype=int)
        if len(todo) == 0:
            continue
        sf = np.flatnonzero(solved)
        guess = np.empty((len(todo), nq))
        for i in range(nq):
            guess[:, i] = np.interp(todo, sf, q[sf, i])
        qb, cb, ib, cvb, mb = _lm(prob, guess, targets[todo], w[todo], task_values=tvs[todo], return_mu=True, **coarse)
        q[todo], cost[todo], iters[todo], conv[todo], mu[todo] = qb, cb, ib, cvb, mb
        solved[todo] = True
        done_count += len(todo)
        if progress:
            progress(done_count, len(frames))
    # Every frame to full accuracy from its coarse solution, in one batch.
    qb, cb, ib, cvb = _lm(prob, q[frames], targets[frames], w[frames], task_values=tvs[frames], mu0=mu[frames], **tol)
    q[frames], cost[frames], conv[frames] = qb, cb, cvb
    iters[frames] += ib
    _repair(prob, q, cost, iters, conv, frames, targets, w, tvs, tol, run=K)
    q[frames] = _canonical_angles(prob, q[frames], unwrap=True)
    # Frames without enough markers: interpolate, and say so.
    bad = np.flatnonzero(~usable)
    if len(bad):
        for i in range(nq):
            q[bad, i] = np.interp(bad, frames, q[frames, i])
        if warn_interpolated:
                warnings.warn(f"IK: {len(bad)} frame(s) have fewer than 3 markers present; their coordinates are interpolated", stacklevel=3)
    return q, cost, iters, conv


def _canonical_angles(prob: IKProblem, q: np.ndarray, *, unwrap: bool = False) -> np.ndarray:
    """One representative of each pose among equivalent coordinate values.

    Unbounded rotational coordinates are wrapped into (-π, π]; when the root's three rotations
    are a Tait-Bryan sequence (orthogonal axes), the twin solution ``(a + π, ±π - b, c + π)``
    with ``|b| > π/2`` is replaced by the one with ``|b| <= π/2`` (checked by forward kinematics:
    the markers must not move).  With ``unwrap`` the wrapped angles are then made continuous in
    time (``numpy.unwrap``) starting from the first frame's representative.

    Parameters
    ----------
    q : ndarray, shape (T, nq)

    Returns
    -------
    ndarray, shape (T, nq)
    """
    q = np.array(q, float)
    units = prob.model.coordinate_units
    span = prob.upper - prob.lower
    free_angle = np.array([u == "rad" for u in units]) & ~(span < 2 * np.pi) & prob.free
    if not free_angle.any():
        return q
    wrap = lambda x: np.mod(x + np.pi, 2 * np.pi) - np.pi  # noqa: E731
    q[:, free_angle] = wrap(q[:, free_angle])
    rr = [int(i) for i in prob.root if units[i] == "rad"]
    rr.sort(key=lambda i: prob.tree.dof_joint.get(int(prob.model.coordinate_drake_indices[i]), 0))
    if len(rr) == 3 and all(free_angle[rr]):
        a, b, c = rr
        axes = []
        for i in rr:
            jj = prob.tree.joints[prob.tree.dof_joint[int(prob.model.coordinate_drake_indices[i])]]
            axes.append(jj.R_PF @ jj.axis_F)
        orth = abs(axes[0] @ axes[1]) < 1e-9 and abs(axes[1] @ axes[2]) < 1e-9
        flip = np.abs(q[:, b]) > np.pi / 2
        if orth and flip.any():
            q2 = q[flip].copy()
            q2[:, a] = wrap(q2[:, a] + np.pi)
            q2[:, b] = np.sign(q2[:, b]) * np.pi - q2[:, b]
            q2[:, c] = wrap(q2[:, c] + np.pi)
            same = np.abs(prob.fk(q2, jacobian=False) - prob.fk(q[flip], jacobian=False)).max(axis=(1, 2)) < 1e-9
            idx = np.flatnonzero(flip)[same]
            q[idx] = q2[same]
    if unwrap and len(q) > 1:
        q[:, free_angle] = np.unwrap(q[:, free_angle], axis=0)
    return q


def _cost_floor(w_frame: np.ndarray) -> float:
    """Cost increase that a wrong local minimum at least causes: 5 mm more error on every marker.

    A frame's optimum that is worse than its neighbour's by less than this is within the
    frame-to-frame variation of soft-tissue and noise (and of tiny costs on static trials),
    not another basin; wrong minima move markers by centimetres.
    """
    return float(np.sum(w_frame)) * MISFIT_FLOOR_M**2


def _repair(prob, q, cost, iters, conv, frames, targets, w, tvs, tol, *, jump=None, sweeps=10, run=None):
    """Re-solve frames whose cost jumps above a neighbour's, warm-started from that neighbour.

    Marker trajectories are continuous, so a frame whose optimum is ``jump`` times worse than a
    neighbour's has likely converged to another local minimum.  The frame and the ``run`` frames
    after it (in the direction away from the good neighbour) are re-solved from the good
    neighbour's solution, and each keeps the better of its two answers.  Repeated until nothing
    improves.  (A marker reappearing also raises the cost; then the re-solve simply confirms the
    first answer.)
    """
    jump = REPAIR_JUMP if jump is None else jump
    n = len(frames)
    if n < 2:
        return
    run = n if run is None else max(1, int(run))
    for _ in range(sweeps):
        c = cost[frames]
        left = np.r_[np.inf, c[:-1]]
        right = np.r_[c[1:], np.inf]
        nb = np.where(left <= right, -1, 1)
        ref = np.minimum(left, right)
        floor = np.array([_cost_floor(w[f]) for f in frames])
        sus = np.flatnonzero(c > jump * ref + floor)
        if len(sus) == 0:
            return
        fi, si = [], []
        for j in sus:
            d = -nb[j]  # walk away from the good neighbour
            good = j + nb[j]
            k = j
            while 0 <= k < n and abs(k - j) < run:
                fi.append(k)
                si.append(good)
                k += d
        fi, si = np.array(fi), np.array(si)
        # One candidate per frame (the first listed: the nearest good neighbour's run).
        _, first = np.unique(fi, return_index=True)
        fi, si = fi[first], si[first]
        f, src = frames[fi], frames[si]
        qb, cb, ib, cvb = _lm(prob, q[src], targets[f], w[f], task_values=tvs[f], **tol)
        c_old = cost[f].copy()
        better = cb < c_old * (1 - 1e-9)
        iters[f] += ib
        fb = f[better]
        q[fb], cost[fb], conv[fb] = qb[better], cb[better], cvb[better]
        # Another sweep only when some frame escaped a genuinely worse minimum.
        if not np.any(better & (cb < c_old - floor[fi])):
            return


def marker_errors(prob: IKProblem, q: np.ndarray, targets: np.ndarray, w: np.ndarray):
    """Per-marker distances and per-frame summaries.

    Parameters
    ----------
    prob : IKProblem
    q : ndarray, shape (T, nq)
    targets : ndarray, shape (T, M, 3)
    w : ndarray, shape (T, M)
        Zero where a marker is missing.

    Returns
    -------
    err : ndarray, shape (T, M), m (NaN where missing)
    rms : ndarray, shape (T,), m -- ``sqrt(mean over present markers of err²)``
    mx : ndarray, shape (T,), m
    worst : ndarray of str, shape (T,)
    """
    p = prob.fk(q, jacobian=False)
    err = np.linalg.norm(p - targets, axis=2)
    err = np.where(w > 0, err, np.nan)
    n = (w > 0).sum(1)
    with np.errstate(invalid="ignore"):
        rms = np.sqrt(np.nansum(err**2, axis=1) / np.maximum(n, 1))
    rms[n == 0] = np.nan
    e0 = np.where(np.isnan(err), -1.0, err)
    wi = np.argmax(e0, axis=1)
    mx = np.where(n > 0, e0[np.arange(len(q)), wi], np.nan)
    names = np.array(prob.marker_names, dtype=object)
    worst = np.where(n > 0, names[wi], "")
    return err, rms, mx, worst


def package_kinematics(prob, times, q, targets, w, cost, iters, conv, wall, *, derivative, qd=None, qdd=None, extra=None, support=None, warn_unconverged=True):
    err, rms, mx, worst = marker_errors(prob, q, targets, w)
    sup, obs, chk = pose_support(prob, q, w) if support is None else support
    names = prob.model.coordinate_names
    if qd is None:
        if len(times) > 1:
            qd = np.gradient(q, times, axis=0)
            qdd = np.gradient(qd, times, axis=0)
        else:
            qd = np.zeros_like(q)
            qdd = np.zeros_like(q)
    n_fail = int((~conv & np.isfinite(cost)).sum())
    if n_fail and warn_unconverged:
        warnings.warn(f"IK: {n_fail} of {len(times)} frames stopped at the iteration limit before converging", stacklevel=3)
    info = {
        "worst_marker": worst,
        "iterations": iters,
        "converged": conv,
        "cost": cost,
        "wall_time_s": wall,
        "frames_per_s": len(times) / wall if wall > 0 else np.inf,
        "marker_weights": dict(zip(prob.marker_names, prob.weights.tolist())),
        "unused_model_markers": prob.unused_model_markers,
        "ignored_trial_markers": prob.ignored_trial_markers,
        "weighted_out_markers": prob.weighted_out_markers,
        "solver": "bounded Levenberg-Marquardt, frame-batched, Drake kinematic tree",
        "locked_coordinates": tuple(n for n, l in zip(names, prob.model.locked) if l),
        "unobserved_coordinates": tuple(names[i] for i in np.flatnonzero(prob.free & ~chk)),
        "pose_supported": sup,
    }
    if extra:
        info.update(extra)
    return Kinematics(
        times=np.asarray(times, float),
        coordinate_names=tuple(prob.model.coordinate_names),
        q=q,
        qd=qd,
        qdd=qdd,
        derivative_method=derivative,
        marker_names=prob.marker_names,
        marker_error=err,
        marker_rms=rms,
        marker_max=mx,
        model_name=prob.model.name,
        info=info,
    )


def summarize(kin: Kinematics) -> dict:
    """Trial summary of a marker fit.

    Parameters
    ----------
    kin : Kinematics

    Returns
    -------
    dict
        ``frames``, ``mean_rms_m``, ``max_rms_m``, ``mean_max_m``, ``max_error_m``,
        ``worst_marker`` (largest error over the trial), ``worst_frame_time_s``,
        ``per_marker_rms_m`` (dict), ``wall_time_s``, ``frames_per_s``.
    """
    err = kin.marker_error
    out = {"frames": kin.n_frames}
    if err is None or kin.marker_rms is None:
        return out
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        out["mean_rms_m"] = float(np.nanmean(kin.marker_rms))
        out["max_rms_m"] = float(np.nanmax(kin.marker_rms))
        out["mean_max_m"] = float(np.nanmean(kin.marker_max))
        e0 = np.where(np.isnan(err), -1.0, err)
        t, m = np.unravel_index(int(np.argmax(e0)), e0.shape)
        out["max_error_m"] = float(e0[t, m])
        out["worst_marker"] = kin.marker_names[m]
        out["worst_frame_time_s"] = float(kin.times[t])
        out["per_marker_rms_m"] = {n: float(np.sqrt(np.nanmean(err[:, i] ** 2))) for i, n in enumerate(kin.marker_names)}
    for k in ("wall_time_s", "frames_per_s"):
        if k in kin.info:
            out[k] = float(kin.info[k])
    return out


def run_info(kin: Kinematics) -> dict:
    """JSON-ready facts about how a trial was solved, for a run's ``summary.json`` (key ``ik``).

    Parameters
    ----------
    kin : Kinematics
        From :func:`solve_ik` or :func:`gaitopt.kinematics.solve_trajectory`.

    Returns
    -------
    dict
        ``solver``, ``n_frames``, ``time_range_s`` (first, last), ``locked_coordinates`` (held at
        the model default), ``unobserved_coordinates`` (free but rarely seen by the markers), ``markers_used``,
        ``unused_model_markers`` (model markers the trial lacks), ``ignored_trial_markers`` (trial markers the model
        lacks) and ``weighted_out_markers`` (in both, but given no weight: a marker the IK task set disables),
        ``n_unsupported_frames`` (frames kept whose markers do not determine the pose: bridged
        by the smoother or interpolated), ``support_range`` (trimming of the leading/trailing
        unsupported frames, when done), ``converged`` (bool: every frame / the trajectory solve),
        and for trajectory IK ``cutoff_hz``, ``gn_iterations``, ``smoothing_rms_increase_m``.
    """
    info = kin.info
    out = {
        "solver": info.get("solver", ""),
        "n_frames": int(kin.n_frames),
        "time_range_s": [float(kin.times[0]), float(kin.times[-1])] if kin.n_frames else None,
        "locked_coordinates": list(info.get("locked_coordinates", ())),
        "unobserved_coordinates": list(info.get("unobserved_coordinates", ())),
        # which markers the fit used and which it could not: a renamed or mislabelled marker shows here
        "markers_used": list(kin.marker_names),
        "unused_model_markers": list(info.get("unused_model_markers", ())),
        "ignored_trial_markers": list(info.get("ignored_trial_markers", ())),
        "weighted_out_markers": list(info.get("weighted_out_markers", ())),
    }
    sup = info.get("pose_supported")
    if sup is not None:
        out["n_unsupported_frames"] = int(np.size(sup) - np.count_nonzero(sup))
    if info.get("support_range") is not None:
        sr = dict(info["support_range"])
        out["support_range"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in sr.items()}
    conv = info.get("converged")
    cost = info.get("cost")
    if conv is not None:
        conv = np.asarray(conv, bool)
        fin = np.isfinite(np.asarray(cost, float)) if cost is not None else np.ones(len(conv), bool)
        out["converged"] = bool(np.all(conv | ~fin))
        out["n_unconverged_frames"] = int(np.count_nonzero(~conv & fin))
    for k in ("cutoff_hz", "gn_iterations", "gn_converged", "smoothing_rms_increase_m", "per_frame_mean_rms_m"):
        if k in info and info[k] is not None:
            v = info[k]
            out[k] = v.item() if isinstance(v, np.generic) else v
    return out


# ---------------------------------------------------------------------------- OpenSim setups
def coordinate_tasks_from_setup(setup, model) -> tuple:
    """Coordinate tasks of an OpenSim IK setup as :class:`CoordinateTask` (SI values).

    Parameters
    ----------
    setup : gaitopt.io.opensim.IKSetup
    model : gaitopt.model.model.Model

    Returns
    -------
    tasks : tuple of CoordinateTask
        ``default_value`` -> ``value=None``; ``manual_value`` as written (the coordinate's own units:
        radians or metres, as OpenSim's IK tool takes it); ``from_file`` tasks are returned with ``value=nan`` and listed in
        ``from_file`` for :func:`solve_ik_setup` to fill per frame.
    from_file : tuple of str
        Names of the coordinates whose targets come from ``setup.coordinate_file``.
    """
    tasks, from_file = [], []
    for t in setup.coordinate_tasks:
        if not t.apply or t.weight <= 0:
            continue
        if t.name not in model.coordinate_names:
            warnings.warn(f"{setup.source}: coordinate task {t.name!r} names no coordinate of model {model.name!r}; ignored", stacklevel=2)
            continue
        i = model.coordinate_index(t.name)
        if t.value_type == "default_value":
            tasks.append(CoordinateTask(t.name, t.weight, None))
        elif t.value_type == "manual_value":
            # in the coordinate's own units, radians or metres, as OpenSim 4.6's IK tool reads it (a setup's 0.2 on
            # subtalar_angle_r holds it at 11.46 deg there)
            tasks.append(CoordinateTask(t.name, t.weight, float(t.value)))
        elif t.value_type == "from_file":
            tasks.append(CoordinateTask(t.name, t.weight, float("nan")))
            from_file.append(t.name)
        else:
            raise InputFileError(f"{setup.source}: coordinate task {t.name!r} has value_type {t.value_type!r}; expected default_value, manual_value or from_file")
    return tuple(tasks), tuple(from_file)


def solve_ik_setup(setup_path, *, model=None, progress: Callable[[int, int], None] | None = None, keyframe_spacing_s: float = KEYFRAME_SPACING_S, accuracy: float = 1e-5):
    """Run an OpenSim ``InverseKinematicsTool`` setup file as it is.

    Reads the model (``.osim``, imported with :func:`gaitopt.model.osim.load_osim`), the TRC marker
    file, the task set (marker weights, coordinate tasks) and the time range from the setup.

    Parameters
    ----------
    setup_path : str or path-like
    model : gaitopt.model.model.Model, optional
        Use this model instead of the setup's ``model_file``.
    progress : callable(done, total), optional
    keyframe_spacing_s, accuracy : float
        See :func:`solve_ik`.

    Returns
    -------
    kin : Kinematics
    setup : gaitopt.io.opensim.IKSetup
    model : gaitopt.model.model.Model

    Raises
    ------
    gaitopt.errors.InputFileError
        The setup names no model or marker file, or a file is unreadable.
    """
    setup = read_ik_setup(setup_path)
    if model is None:
        if setup.model_file is None:
            raise InputFileError(f"{setup.source}: <model_file> is empty; give the .osim model in the setup")
        model = load_osim(setup.model_file)
    if setup.marker_file is None:
        raise InputFileError(f"{setup.source}: <marker_file> is empty; give the .trc marker file in the setup")
    trial = read_trc(setup.marker_file)
    tasks, from_file = coordinate_tasks_from_setup(setup, model)
    weights = setup.marker_weights if setup.marker_tasks else None
    t_start = time.perf_counter()
    times, p_WM = trial_arrays(trial, setup.time_range)
    prob = IKProblem(model, trial.marker_names, marker_weights=weights, coordinate_tasks=tasks)
    task_values = None
    if from_file:
        if setup.coordinate_file is None:
            raise InputFileError(f"{setup.source}: coordinate tasks {', '.join(from_file)} use from_file but <coordinate_file> is empty")
        st = read_storage(setup.coordinate_file)
        task_values = np.broadcast_to(prob.task_value, (len(times), len(prob.task_value))).copy()
        names = [model.coordinate_names[i] for i in prob.task_index]
        for j, n in enumerate(names):
            if n in from_file:
                col = st.column(n)
                if st.in_degrees and model.coordinate_units[model.coordinate_index(n)] == "rad":
                    col = np.deg2rad(col)
                task_values[:, j] = np.interp(times, st.times, col)
    targets, w = prob.targets(p_WM)
    K = keyframe_interval_for(times, keyframe_spacing_s) if keyframe_spacing_s > 0 else 1
    q, cost, iters, conv = solve_frames(prob, targets, w, keyframe_interval=K, progress=progress, task_values=task_values,
                                         x_tol=accuracy, f_tol=1e-3 * accuracy)
    wall = time.perf_counter() - t_start
    kin = package_kinematics(prob, times, q, targets, w, cost, iters, conv, wall, derivative="central finite differences of per-frame IK (numpy.gradient)",
                   extra={"setup": str(setup.source), "marker_file": str(setup.marker_file), "model_file": str(model.source)})
    return kin, setup, model
