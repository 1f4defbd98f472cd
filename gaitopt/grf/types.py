"""Output of the GRF stage (and of measured plates assigned to feet)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["ContactLoads"]


@dataclass(frozen=True)
class ContactLoads:
    """Ground reaction loads per foot over a trial.

    Attributes
    ----------
    times : ndarray, shape (T,)
        s.
    sides : tuple of str, length F
        Foot sides, e.g. ``("r", "l")``.
    bodies : tuple of str, length F
        Body each foot's load is applied to (e.g. ``("calcn_r", "calcn_l")``).
    f_W : ndarray, shape (T, F, 3)
        Ground reaction force on the foot, N, world frame (zero when not loaded).
    p_WCp : ndarray, shape (T, F, 3)
        Centre of pressure on the floor, m, world frame; NaN when not loaded.
    free_moment : ndarray, shape (T, F)
        Free moment about the world vertical (+z) at the CoP, N·m (a scalar per foot and frame;
        zero when not loaded).
    in_contact : ndarray of bool, shape (T, F)
    unmatched_W : ndarray, shape (T, 6) or None
        Part of the required external wrench the estimate could not match,
        ``[moment (3, N·m, about the CoM), force (3, N)]``, world frame; None for measured loads.
    source : str
        ``"estimated"`` (QP), ``"measured"``, ``"smooth-transition"``, ``"zmp"``...
    info : dict
    """

    times: np.ndarray
    sides: tuple
    bodies: tuple
    f_W: np.ndarray
    p_WCp: np.ndarray
    free_moment: np.ndarray
    in_contact: np.ndarray
    unmatched_W: np.ndarray | None = None
    source: str = ""
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        T, F = len(self.times), len(self.sides)
        for name, shape in (("f_W", (T, F, 3)), ("p_WCp", (T, F, 3)), ("free_moment", (T, F)), ("in_contact", (T, F))):
            a = getattr(self, name)
            if a.shape != shape:
                raise ValueError(f"ContactLoads.{name}: expected shape {shape}, got {a.shape}")
        if len(self.bodies) != F:
            raise ValueError("ContactLoads.bodies must have one body per side")
        if self.unmatched_W is not None and self.unmatched_W.shape != (T, 6):
            raise ValueError(f"ContactLoads.unmatched_W: expected {(T, 6)}, got {self.unmatched_W.shape}")
