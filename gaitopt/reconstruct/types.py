"""Output of the reconstruction layer."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Reconstruction"]


@dataclass(frozen=True)
class Reconstruction:
    """A dynamically consistent reconstruction of one trial.

    Attributes
    ----------
    model : gaitopt.model.model.Model
        The model with the adjusted body parameters (its ``with_body_inertias``); coordinates as
        the input model's.
    kinematics : gaitopt.kinematics.types.Kinematics
        ``q`` (T, nq) rad/m, and ``qd``, ``qdd`` (T, nq) obtained from that same ``q`` by the
        fixed difference operators the solve used (central differences inside, second-order
        one-sided at the two ends); marker errors against the trial, m.
    loads : gaitopt.grf.types.ContactLoads
        Per-foot ground loads (T, F, 3) N, CoP m, free moment N·m, world frame: the plate loads
        where a foot stands on a plate, the solved sole-point forces elsewhere (``source`` is
        ``"consistent"``).
    joint_loads : gaitopt.dynamics.types.JointLoads
        Inverse dynamics of ``kinematics`` with ``loads`` on ``model`` (residuals included).
    point_forces : tuple of ndarray, each shape (T, C_f, 3)
        Solved force at each sole contact point of each foot (``loads.sides`` order), N, world
        frame; zero where the point is not in contact or the foot stands on a plate.
    point_active : tuple of ndarray of bool, each shape (T, C_f)
        Contact state of each sole point at convergence.
    parameters : dict
        Body-parameter corrections: ``mass_scale`` (dimensionless, all segments), ``total_mass_kg``
        before/after, ``trunk_body``, ``trunk_com_offset_m`` (3,) in the trunk body frame,
        ``segment_scale_factors`` (the segments' own factors, when asked for), ``segment_mass_scale``
        (each body's total scale) and ``segment_mass_kg`` (before/after per body), and their prior
        standard deviations and bounds.
    info : dict
        ``converged`` (bool, always True: an unconverged solve raises), ``iterations``,
        ``solve_time_s``, per-iteration history (step, cost, nonlinear residual), the residual and
        marker statistics before and after, per-coordinate RMS change from the input kinematics
        (deg or m), the options used.
    """

    model: object
    kinematics: object
    loads: object
    joint_loads: object
    point_forces: tuple
    point_active: tuple
    parameters: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        T = self.kinematics.n_frames
        if len(self.point_forces) != len(self.point_active):
            raise ValueError("Reconstruction: point_forces and point_active must have one entry per foot")
        for f, a in zip(self.point_forces, self.point_active):
            if f.shape[0] != T or f.shape[2:] != (3,) or a.shape != f.shape[:2]:
                raise ValueError(f"Reconstruction: point forces {f.shape} / activity {a.shape} do not match {T} frames")
        if len(self.loads.times) != T:
            raise ValueError("Reconstruction: loads and kinematics must have the same frames")
