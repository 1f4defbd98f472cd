"""Trajectory IK: all frames solved jointly with a penalty on coordinate accelerations.

Objective over the whole trial (``x = (q_0, ..., q_{T-1})``):

.. math::

    C(x) = \\sum_t c_t(q_t) + \\sum_i \\lambda_i \\sum_{t=1}^{T-2} (q_{t-1,i} - 2 q_{t,i} + q_{t+1,i})^2

where ``c_t`` is the per-frame IK objective of :mod:`gaitopt.kinematics.ik` (weighted squared
marker distances plus coordinate tasks).  The second difference is ``q̈ Δt²``.  The problem is a
sparse nonlinear least-squares problem: its Gauss-Newton normal matrix is block-diagonal (one
``nq × nq`` block per frame) plus the banded penalty ``λ ⊗ DᵀD``; in time-major order it is
banded (bandwidth ``2 nq``, or ``3 nq - 1`` with a full ``Λ``) and, damped, positive definite: it is
assembled in LAPACK's banded storage and solved by banded Cholesky, so the cost is linear in the
number of frames.  Bounds and locked coordinates are handled as in the per-frame solver
(projected, damped Gauss-Newton with an active set).

Default weight
--------------
``λ_i`` is set from a cut-off frequency (default **6 Hz**, the low-pass cut-off OpenSim's
gait examples and Winter's *Biomechanics and Motor Control of Human Movement* use for walking
kinematics): for a coordinate seen by the markers with information ``d_i`` (mean over frames of
the diagonal of ``JᵀWJ``), the smoother's response to a sinusoid of frequency ``f`` is

.. math::  |H(f)| = 1 / (1 + (\\lambda_i / d_i)(2 - 2\\cos 2\\pi f \\Delta t)^2),

which equals that of a zero-phase (``filtfilt``) second-order Butterworth low-pass when
``λ_i = d_i / (2 - 2 cos 2π f_c Δt)²``.  The coupling between coordinates makes this an
approximation; the marker-error price of the smoothing is measured and reported in ``info``.

With ``coupling="matrix"`` the penalty is ``Σ_t q̈_tᵀ Λ q̈_t Δt⁴`` with ``Λ = H̄ / (2 - 2 cos 2π f_c Δt)²``
(``H̄`` the mean marker-information matrix ``JᵀWJ``): the response is then exactly the
Butterworth's in every direction of coordinate space, also for coupled coordinates (the same
smoothing as filtering the markers at ``f_c``).  The diagonal default smooths coupled
coordinates more than ``f_c``: on the shared C3D walking trials it costs about 1 mm more marker
RMS but gives smoother accelerations and lower dynamic residuals (estimated-GRF residual force
60-70 N instead of 85-110 N), which is what the dynamics stages need, at a third of the solve time.
"""

from __future__ import annotations

import time
import warnings
from typing import Callable, Mapping, Sequence

import numpy as np

from gaitopt.errors import InputFileError, SolveError
from gaitopt.kinematics._solver import TRAJECTORY_IK, bound_active_set, project
from gaitopt.kinematics.ik import CoordinateTask, IKProblem, package_kinematics, marker_errors, solve_frames, supported_range, trial_arrays, trim_info
from gaitopt.kinematics.types import Kinematics
from gaitopt.io.trial import source_name
from gaitopt.signal import on_time_grid

__all__ = ["solve_trajectory", "acceleration_weights", "DEFAULT_CUTOFF_HZ", "MIN_FRAMES"]

MIN_FRAMES = 3
"""Fewest frames trajectory IK takes: its penalty is on second differences."""

DEFAULT_CUTOFF_HZ = 6.0
"""Default equivalent low-pass cut-off of the acceleration penalty, Hz."""


def acceleration_weights(information: np.ndarray, dt: float, cutoff_hz: float = DEFAULT_CUTOFF_HZ) -> np.ndarray:
    """Penalty weights ``λ_i`` equivalent to a zero-phase 2nd-order Butterworth at ``cutoff_hz``.

    Parameters
    ----------
    information : ndarray, shape (nq,)
        Marker information per coordinate, ``mean_t diag(JᵀWJ)`` (m²/rad² or dimensionless).
    dt : float
        Sample interval, s.
    cutoff_hz : float
        Cut-off frequency, Hz; must be below the Nyquist frequency ``1/(2 dt)``.

    Returns
    -------
    ndarray, shape (nq,)
        ``λ_i``, same units as ``information``.
    """
    if not 0 < cutoff_hz < 0.5 / dt:
        raise ValueError(f"cutoff_hz must be in (0, {0.5 / dt:g}) Hz for a {1 / dt:g} Hz trial, got {cutoff_hz}")
    s = 2.0 - 2.0 * np.cos(2.0 * np.pi * cutoff_hz * dt)
    return np.asarray(information, float) / s**2


def _second_difference(T: int):
    import scipy.sparse as sp

    if T < 3:
        return sp.csr_matrix((0, T))
    e = np.ones(T - 2)
    return sp.diags([e, -2 * e, e], [0, 1, 2], shape=(T - 2, T), format="csr")


def solve_trajectory(
    model,
    trial,
    *,
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    acceleration_weight: float | np.ndarray | None = None,
    marker_weights: Mapping[str, float] | None = None,
    coordinate_tasks: Sequence[CoordinateTask] = (),
    time_range: tuple[float, float] | None = None,
    initial: Kinematics | None = None,
    trim_unsupported: bool = True,
    coupling: str = "diagonal",
    max_iterations: int = 30,
    tolerance: float = 1e-10,
    progress: Callable[[int, int], None] | None = None,
) -> Kinematics:
    """Fit all frames jointly with an acceleration penalty; returns smooth ``q``, ``q̇``, ``q̈``.

    Parameters
    ----------
    model : gaitopt.model.model.Model
    trial : gaitopt.io.trial.Trial
        Markers (T, M, 3), m, world; NaN where missing.  Uniformly sampled.
    cutoff_hz : float
        Equivalent low-pass cut-off of the penalty (default 6 Hz; see the module docstring).
    acceleration_weight : float or ndarray (nq,), optional
        Explicit ``λ_i`` on squared second differences (overrides ``cutoff_hz``).
    marker_weights, coordinate_tasks, time_range
        As for :func:`gaitopt.kinematics.solve_ik`.
    initial : Kinematics, optional
        A per-frame solution on the same frames to start from; default: computed with
        :func:`gaitopt.kinematics.solve_ik`.
    coupling : {"diagonal", "matrix"}
        Penalty weights per coordinate (default) or the full marker-information matrix (see
        the module docstring).
    trim_unsupported : bool
        Solve only from the first to the last frame whose markers determine the pose
        (:func:`gaitopt.kinematics.pose_support`); default True.  Before and after, the
        acceleration penalty alone would extrapolate the coordinates without bound (they drift
        to the joint limits); the kept range is in ``info["support_range"]``.  Frames inside
        the range without support are bridged by the smoother and flagged in
        ``info["pose_supported"]``.
    max_iterations : int
        Gauss-Newton iterations (default 30).
    tolerance : float
        Stop when the relative decrease of the total cost falls below this (default 1e-10).
    progress : callable(done, total), optional

    Returns
    -------
    Kinematics
        ``q`` (T, nq); ``qd`` central first differences and ``qdd`` second differences of the
        smooth ``q`` (the quantity penalised), ``derivative_method="trajectory-ik"``.  ``info``
        adds ``acceleration_weight`` (nq,), ``cutoff_hz``, ``per_frame_mean_rms_m``,
        ``smoothing_rms_increase_m`` (the marker-error cost of smoothing), ``gn_iterations``.

    Raises
    ------
    InputFileError
        Non-uniform sampling, or fewer than 3 frames.
    MissingDataError
        With ``trim_unsupported``: no frame whose markers determine the pose.
    SolveError
        The Gauss-Newton iteration produced non-finite values.
    """
    t_start = time.perf_counter()
    times, p_WM = trial_arrays(trial, time_range)
    if len(times) < MIN_FRAMES:
        raise InputFileError(f"{source_name(trial)}: {len(times)} frame{'s' if len(times) != 1 else ''} in the range, trajectory IK "
                             f"needs at least {MIN_FRAMES} (its penalty is on second differences); a one-frame file is a static trial")
    keep = _uniform_part(trial, times)
    times, p_WM = times[keep], p_WM[keep]
    prob = IKProblem(model, trial.marker_names, marker_weights=marker_weights, coordinate_tasks=coordinate_tasks)
    targets, w = prob.targets(p_WM)
    dt = _uniform_step(trial, times)
    times, targets, w, q0, support_range, support = _start_and_support(prob, trial, times, targets, w, initial, trim_unsupported)
    T = len(times)
    per_frame_rms = _mean_rms(prob, q0, targets, w)

    # ---- acceleration weights: explicit, or from the cut-off and the marker information at the start
    c_data, rw, Jw = _data_terms(prob, q0, targets, w)
    Lam, lam_source = _penalty_matrix(prob, Jw, dt, cutoff_hz, acceleration_weight, coupling)
    lam = np.diag(Lam).copy()

    # ---- damped, bounded Gauss-Newton on all frames at once
    q, rw, cost, n_it, gn_converged = _gauss_newton(model, prob, q0, targets, w, Lam, c_data, rw, Jw, max_iterations, tolerance, progress)
    if not gn_converged:
        warnings.warn(f"trajectory IK on model {model.name!r}: stopped after {max_iterations} Gauss-Newton iterations before the "
                      f"relative cost decrease fell below {tolerance:g}", stacklevel=2)

    # ---- derivatives of the smooth q and the report
    qd, qdd = _differences(q, dt)
    wall = time.perf_counter() - t_start
    smooth_rms = _mean_rms(prob, q, targets, w)
    cst = np.einsum("tr,tr->t", rw, rw)
    extra = {
        "acceleration_weight": lam,
        "acceleration_weight_matrix": Lam,
        "acceleration_weight_source": lam_source,
        "cutoff_hz": cutoff_hz if acceleration_weight is None else None,
        "per_frame_mean_rms_m": per_frame_rms,
        "smoothing_rms_increase_m": smooth_rms - per_frame_rms,
        "gn_iterations": n_it,
        "gn_converged": gn_converged,
        "total_cost": cost,
        "solver": "trajectory Gauss-Newton, scipy.sparse normal equations",
        "support_range": support_range,
    }
    conv = np.full(T, gn_converged)
    return package_kinematics(prob, times, q, targets, w, cst, np.full(T, n_it), conv, wall, derivative="trajectory-ik", qd=qd, qdd=qdd, extra=extra,
                    support=support, warn_unconverged=False)


def _uniform_part(trial, times) -> slice:
    """The frames on the trial's uniform time grid: all of them, or all but a few at the ends whose steps are off it.

    Exports often end (or start) on a shorter step: the record's true last sample after decimation (OpenSim's
    ``std_walking2_markers.trc`` ends 4.96 → 4.992 s after 0.04 s steps).  Steps within a tenth of the median step are
    on the grid (printed times are rounded); when the off-grid steps are all at the ends, the frames beyond them are
    dropped with a warning.  Off-grid steps inside the record are left to :func:`_uniform_step`, which refuses them.
    """
    T = len(times)
    if T < 3:
        return slice(0, T)
    med, on = on_time_grid(times)
    if on.all() or not on.any():
        return slice(0, T)
    a = int(np.argmax(on))  # first on-grid step
    b = int(len(on) - np.argmax(on[::-1]))  # one past the last on-grid step
    if not on[a:b].all():
        return slice(0, T)
    dropped = [f"{times[i]:.6g} s" for i in [*range(0, a), *range(b + 1, T)]]
    warnings.warn(f"{source_name(trial)}: frame(s) at {', '.join(dropped)} are off the {med:.6g} s time grid of the others "
                  f"(an export's last or first sample): trajectory IK leaves them out", stacklevel=3)
    return slice(a, b + 1)


def _uniform_step(trial, times) -> float:
    """The sampling interval ``dt`` (s) of uniformly sampled ``times``; 1.0 for a single frame.

    Raises :class:`InputFileError` when the intervals vary by more than a tenth of a sample.
    """
    T = len(times)
    if T <= 1:
        return 1.0
    dts = np.diff(times)
    # The mean step: files print rounded times (60 Hz TRC: 0.016/0.017 s), whose median is off by 2 %.
    dt = float((times[-1] - times[0]) / (T - 1))
    # Files print times rounded (60 Hz TRC: 0.016/0.017 s steps): jitter below a tenth of a
    # sample is rounding, not irregular sampling.
    off = np.flatnonzero(np.abs(dts - dt) > 0.1 * dt)
    if len(off):
        src = source_name(trial)
        k = int(off[0])
        raise InputFileError(f"{src}: trajectory IK needs uniformly sampled frames, and the intervals range {dts.min():.6g}-"
                             f"{dts.max():.6g} s ({len(off)} of {T - 1} off the mean {dt:.6g} s, the first from {times[k]:.6g} "
                             f"to {times[k + 1]:.6g} s); keep a uniformly sampled part with --time-range T0 T1, fit frame by "
                             "frame with --ik frame, or resample the file")
    return dt


def _start_and_support(prob, trial, times, targets, w, initial, trim_unsupported):
    """The starting ``q0`` (clipped to the limits) and, with ``trim_unsupported``, the supported frames.

    Returns ``(times, targets, w, q0, support_range, support)`` cut to the supported range
    (unchanged without trimming; ``support_range`` and ``support`` are then ``None``).
    """
    T, nq = len(times), prob.model.nq
    if initial is not None:
        if initial.q.shape != (T, nq):
            raise ValueError(f"initial: expected q of shape {(T, nq)}, got {initial.q.shape}")
        q0 = np.array(initial.q, float)
    else:
        q0, *_ = solve_frames(prob, targets, w, warn_interpolated=not trim_unsupported)
    q0 = np.clip(q0, prob.lower, prob.upper)
    if not trim_unsupported:
        return times, targets, w, q0, None, None
    src = source_name(trial)
    sl, sup, obs, chk = supported_range(prob, q0, w, times, src)
    support_range = trim_info(times, sl, sup, obs, chk, prob, source=src, w=w)
    return times[sl], targets[sl], w[sl], q0[sl], support_range, (sup[sl], obs[sl], chk)


def _data_terms(prob, q, targets, w):
    """Marker and coordinate-task cost at ``q`` (T, nq), the weighted residuals (T, 3M) and Jacobians (T, 3M, nq)."""
    T, nq = q.shape
    ti, tw, tv = prob.task_index, prob.task_weight, prob.task_value
    p, J = prob.fk(q)
    r = p - targets
    sw = np.sqrt(w)[..., None]
    rw = (r * sw).reshape(T, -1)
    Jw = (J * sw[..., None]).reshape(T, -1, nq)
    c = float(np.einsum("ti,ti->", rw, rw))
    if len(ti):
        c += float(((q[:, ti] - tv) ** 2 * tw).sum())
    return c, rw, Jw


def _penalty_matrix(prob, Jw, dt, cutoff_hz, acceleration_weight, coupling):
    """The symmetric acceleration-weight matrix ``Λ`` (nq, nq) and a description of where it came from."""
    T, _, nq = Jw.shape
    free = prob.free
    if acceleration_weight is None:
        H_blocks = np.einsum("tri,trj->tij", Jw, Jw, optimize=True)
        fmask = free.astype(float)
        s_c = (2.0 - 2.0 * np.cos(2.0 * np.pi * cutoff_hz * dt)) ** 2
        acceleration_weights(np.ones(1), dt, cutoff_hz)  # validates cutoff_hz
        if coupling not in ("diagonal", "matrix"):
            raise ValueError(f"coupling must be 'diagonal' or 'matrix', got {coupling!r}")
        if coupling == "matrix":
            Hbar = H_blocks.mean(axis=0) * np.outer(fmask, fmask)
        else:
            Hbar = np.diag(np.einsum("tii->i", H_blocks) / T * fmask)
        dg = np.diag(Hbar)
        Hbar = Hbar + np.diag(np.where(free, 1e-12 * max(dg.max(), 1e-12), 0.0))
        Lam = Hbar / s_c
        lam_source = f"cut-off {cutoff_hz:g} Hz" + (" (marker-information matrix)" if coupling == "matrix" else " (diagonal)")
    else:
        lam = np.broadcast_to(np.asarray(acceleration_weight, float), (nq,)).copy()
        Lam = np.diag(np.where(free, lam, 0.0))
        lam_source = "explicit"
    return 0.5 * (Lam + Lam.T), lam_source


def _gauss_newton(model, prob, q0, targets, w, Lam, c_data, rw, Jw, max_iterations, tolerance, progress):
    """Minimise data cost + ``Σ_t (D q)_t Λ (D q)_t`` from ``q0`` with the shared damped, bounded GN step.

    Returns ``(q, rw, cost, iterations, converged)``; ``rw`` the weighted residuals at ``q``.
    """
    import scipy.sparse as sp

    T, nq = q0.shape
    ti, tw, tv = prob.task_index, prob.task_weight, prob.task_value
    lo, hi = prob.lower, prob.upper
    D = _second_difference(T)
    P = (D.T @ D).tocsr()

    def penalty(q):
        dd = (D @ q) if T >= 3 else np.zeros((0, nq))
        return float(np.einsum("ti,ij,tj->", dd, Lam, dd))

    q = q0.copy()
    cost = c_data + penalty(q)
    mu = TRAJECTORY_IK.initial
    Lpen = sp.kron(P, sp.csr_matrix(Lam), format="csr")
    band = _NormalBand(T, nq, Lpen)
    n_it = 0
    for it in range(max_iterations):
        n_it = it + 1
        g = np.einsum("tri,tr->ti", Jw, rw)
        H_blocks = np.einsum("tri,trj->tij", Jw, Jw, optimize=True)
        if len(ti):
            g[:, ti] += tw * (q[:, ti] - tv)
            H_blocks[:, ti, ti] += tw
        g = g.reshape(-1) + Lpen @ q.reshape(-1)
        gq = g.reshape(T, nq)
        fixed = bound_active_set(q, gq, lo, hi, prob.free)
        fx = fixed.reshape(-1)
        rhs = -np.where(fx, 0.0, g)
        dx = band.solve(H_blocks, fx, mu, rhs)
        if not np.all(np.isfinite(dx)):
            raise SolveError(f"trajectory IK on model {model.name!r}: the Gauss-Newton step is not finite at iteration {n_it}")
        q_try = project(q + dx.reshape(T, nq), lo, hi)
        c_try_data, rw_try, Jw_try = _data_terms(prob, q_try, targets, w)
        c_try = c_try_data + penalty(q_try)
        if progress:
            progress(n_it, max_iterations)
        if c_try <= cost:
            dec = cost - c_try
            q, rw, Jw, cost = q_try, rw_try, Jw_try, c_try
            mu = TRAJECTORY_IK.accepted(mu)
            if dec <= tolerance * cost or np.abs(dx).max() < 1e-10:
                return q, rw, cost, n_it, True
        else:
            mu = TRAJECTORY_IK.rejected(mu)
            if TRAJECTORY_IK.exhausted(mu):  # no descent left at this damping: a stationary point to working precision
                return q, rw, cost, n_it, True
    return q, rw, cost, n_it, False


def _differences(q, dt):
    """Central first differences and second differences (ends copied from their neighbours) of ``q``."""
    T = len(q)
    qd = np.gradient(q, dt, axis=0) if T > 1 else np.zeros_like(q)
    qdd = np.zeros_like(q)
    if T >= 3:
        qdd[1:-1] = (q[2:] - 2 * q[1:-1] + q[:-2]) / dt**2
        qdd[0], qdd[-1] = qdd[1], qdd[-2]
    return qd, qdd


class _NormalBand:
    """The damped Gauss-Newton normal matrix of the trajectory problem in LAPACK's lower banded storage.

    In time-major order ``H = blockdiag(JₜᵀWJₜ (+ tasks)) + λ ⊗ DᵀD`` is banded: the frame blocks reach
    ``nq - 1`` off the diagonal, the penalty ``2 nq`` (diagonal ``Λ``) or ``3 nq - 1`` (full ``Λ``).  The
    penalty's band is built once; each iteration adds the frame blocks, holds the fixed coordinates and
    damps the diagonal, entry for entry the same floating-point operations as the sparse assembly
    ``keep H keep + diag(fixed ? 1 : μ max(H_ii, 1e-12))`` it replaces.  With ``μ > 0`` that matrix is
    symmetric positive definite, so it is solved by LAPACK's banded Cholesky (``dpbsv``; measured 6x
    cheaper than SuperLU in the natural order on 126-446 frames x 23 coordinates, bandwidth 46); should
    the factorisation meet a non-positive pivot (a numerically singular system at the damping floor), the
    step falls back to the sparse LU.
    """

    def __init__(self, T: int, nq: int, Lpen):
        n = T * nq
        pen = Lpen.tocoo()
        low = pen.row >= pen.col
        self.width = int(max(nq - 1, (pen.row - pen.col).max(initial=0)))
        self.pen = np.zeros((self.width + 1, n))
        self.pen[pen.row[low] - pen.col[low], pen.col[low]] = pen.data[low]
        i, j = np.tril_indices(nq)
        self.block_ij = (i, j)
        self.block_at = ((i - j)[None, :].repeat(T, axis=0).reshape(-1), (np.arange(T)[:, None] * nq + j[None, :]).reshape(-1))
        self.below = np.arange(n)[None, :] + np.arange(self.width + 1)[:, None]  # the row of each band entry

    def matrix(self, H_blocks, fx, mu):
        """The damped, held normal matrix in lower banded storage, shape ``(width + 1, T nq)``."""
        i, j = self.block_ij
        ab = self.pen.copy()
        ab[self.block_at] += H_blocks[:, i, j].reshape(-1)
        diag = ab[0].copy()
        if fx.any():
            held = fx[None, :] | np.concatenate([fx, np.zeros(self.width, bool)])[self.below]
            ab[held] = 0.0
        ab[0] = np.where(fx, 1.0, ab[0] + mu * np.maximum(diag, 1e-12))
        return ab

    def solve(self, H_blocks, fx, mu, rhs):
        """The damped Gauss-Newton step ``δx`` (T nq,)."""
        import scipy.linalg as sl

        ab = self.matrix(H_blocks, fx, mu)
        try:
            return sl.solveh_banded(ab, rhs, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            return _solve_banded_sparse(_band_to_sparse(ab), rhs)


def _band_to_sparse(ab):
    """The symmetric sparse matrix (CSC) whose lower band is ``ab`` (LAPACK's lower banded storage)."""
    import scipy.sparse as sp

    n = ab.shape[1]
    offsets = list(range(1, ab.shape[0]))
    diags = [ab[0]] + [ab[k, : n - k] for k in offsets] + [ab[k, : n - k] for k in offsets]
    return sp.diags(diags, [0] + [-k for k in offsets] + offsets, shape=(n, n), format="csc")


def _solve_banded_sparse(H, rhs):
    """Solve ``H x = rhs`` for the (banded, time-major) trajectory normal matrix by sparse LU.

    SuperLU with the natural ordering: the matrix is already banded, so the factors stay in the band
    and the cost is linear in the number of frames.  The fallback of :meth:`_NormalBand.solve`.
    """
    import scipy.sparse.linalg as spla

    return spla.splu(H.tocsc(), permc_spec="NATURAL").solve(rhs)


def _mean_rms(prob, q, targets, w):
    _, rms, _, _ = marker_errors(prob, q, targets, w)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return float(np.nanmean(rms))
