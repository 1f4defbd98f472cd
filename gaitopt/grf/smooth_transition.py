"""Baseline split of the total ground wrench: the smooth-transition assumption (Ren et al. 2008 style).

Ren, Jones & Howard (2008, *J Biomech* 41:2750) estimate each foot's loads from kinematics alone by
assuming that, in double support, the loads under the *trailing* foot decay smoothly (exponentially)
from their value at the leading foot's strike, the leading foot taking the rest of the total.  Here:

- single support: the foot in contact takes the whole wrench; its CoP on the floor and free moment follow
  from the wrench (a CoP outside the foot is kept: the baseline has no support-polygon constraint);
- double support ``[t_a, t_b]`` of duration ``T_ds``: the trailing foot's force and its moment about the
  floor point under its CoP at ``t_a`` are ``s(t)`` times their values at ``t_a`` with
  ``s(t) = exp(−((t − t_a)/T_c)²)``, ``T_c`` chosen so that ``s(t_b) = end_fraction`` (default 0.01); its
  CoP stays where it was at ``t_a``; the leading foot takes ``W_total − W_trailing``.
- The trailing foot is the one whose contact ends at ``t_b``; a double support cut by the trial's end
  uses the median duration of the trial's complete double supports.

No friction or unilateral constraint is enforced (a negative vertical force on the leading foot is kept
and reported as it is).
"""

from __future__ import annotations

import numpy as np

from gaitopt.grf.contact import detect_contacts
from gaitopt.grf.types import ContactLoads
from gaitopt.grf.wrench import cop_from_wrench, required_wrench
from gaitopt.kinematics.trunk import upright_trunk
from gaitopt.signal import true_runs

__all__ = ["smooth_transition_split", "smooth_transition_grf"]


def smooth_transition_split(times, w_W, p_Wref, contacts, *, end_fraction: float = 0.01) -> ContactLoads:
    """Split the total ground wrench between the feet with the smooth-transition assumption.

    Parameters
    ----------
    times : ndarray, shape (T,), s
    w_W : ndarray, shape (T, 6)
        Total ground wrench ``[moment about p_Wref (N·m), force (N)]``, world frame.
    p_Wref : ndarray, shape (T, 3) or (3,)
        Reference point of the moments, m.
    contacts : gaitopt.grf.contact.ContactState
        Which foot is in contact (two feet), and the floor height.
    end_fraction : float
        Trailing foot's share left at the end of double support (default 0.01, in (0, 1)).

    Returns
    -------
    gaitopt.grf.types.ContactLoads
        ``source="smooth-transition"``; ``unmatched_W`` is the total where no foot is in contact (about
        ``p_Wref``), zero elsewhere (the baseline always reproduces the total).
    """
    if not 0.0 < end_fraction < 1.0:
        raise ValueError(f"end_fraction must be in (0, 1), got {end_fraction}")
    times = np.asarray(times, float)
    w = np.asarray(w_W, float)
    T = len(times)
    p_ref = np.broadcast_to(np.asarray(p_Wref, float), (T, 3))
    z0 = float(contacts.floor_height)
    F_tot = w[:, 3:]
    M_tot_O = w[:, :3] + np.cross(p_ref, F_tot)  # about the world origin
    ic = np.asarray(contacts.in_contact, bool)
    nF = ic.shape[1]
    F = np.zeros((T, nF, 3))
    M = np.zeros((T, nF, 3))
    single = ic.sum(axis=1) == 1
    for k in range(nF):
        on = single & ic[:, k]
        F[on, k] = F_tot[on]
        M[on, k] = M_tot_O[on]
    # Double-support runs as inclusive (first, last) frame indices.
    ds = [(a, b - 1) for a, b in true_runs(ic.sum(axis=1) >= 2)] if nF == 2 else []
    complete = [times[b] - times[a] for a, b in ds if a > 0 and b < T - 1]
    typical = float(np.median(complete)) if complete else None
    info_ds = []
    for a, b in ds:
        # Trailing foot: the one whose contact ends right after the double support.
        after = min(b + 1, T - 1)
        if b < T - 1 and ic[after].sum() == 1:
            trail = 1 - int(np.flatnonzero(ic[after])[0])
        elif a > 0 and ic[a - 1].sum() == 1:
            trail = int(np.flatnonzero(ic[a - 1])[0])
        else:
            trail = 0
        lead = 1 - trail
        T_ds = times[b] - times[a] if b < T - 1 or typical is None else max(typical, times[b] - times[a])
        T_ds = max(T_ds, 1e-9)
        Tc = T_ds / np.sqrt(-np.log(end_fraction))
        F0 = F_tot[a].copy()
        M0 = M_tot_O[a].copy()
        if a > 0 and ic[a - 1, trail] and not ic[a - 1, lead]:
            F0, M0 = F[a - 1, trail].copy(), M[a - 1, trail].copy()
        sl = slice(a, b + 1)
        s = np.exp(-(((times[sl] - times[a]) / Tc) ** 2))
        F[sl, trail] = s[:, None] * F0
        M[sl, trail] = s[:, None] * M0
        F[sl, lead] = F_tot[sl] - F[sl, trail]
        M[sl, lead] = M_tot_O[sl] - M[sl, trail]
        info_ds.append({"t0": float(times[a]), "t1": float(times[b]), "trailing": contacts.sides[trail], "T_ds": float(T_ds)})
    p = np.full((T, nF, 3), np.nan)
    tau = np.zeros((T, nF))
    for k in range(nF):
        p[:, k], tau[:, k] = cop_from_wrench(F[:, k], M[:, k], z0)
        p[~ic[:, k], k] = np.nan
    unmatched = np.where((~ic.any(axis=1))[:, None], w, 0.0)
    return ContactLoads(
        times=times,
        sides=tuple(contacts.sides),
        bodies=tuple(contacts.bodies),
        f_W=F,
        p_WCp=p,
        free_moment=tau,
        in_contact=ic.copy(),
        unmatched_W=unmatched,
        source="smooth-transition",
        info={"double_support": info_ds, "end_fraction": end_fraction, "floor_height": z0},
    )


def smooth_transition_grf(model, kin, *, contacts=None, plates=(), wrench_method: str = "momentum", end_fraction: float = 0.01) -> ContactLoads:
    """Smooth-transition baseline from kinematics (required wrench, contact detection, split).

    Parameters
    ----------
    model : gaitopt.model.model.Model
    kin : gaitopt.kinematics.types.Kinematics
    contacts : gaitopt.grf.contact.ContactState, optional
        Detected from ``kin`` when not given.
    plates : sequence of gaitopt.io.trial.ForcePlate, optional
        Only for the floor height.
    wrench_method : {"momentum", "inverse-dynamics"}
    end_fraction : float
        See :func:`smooth_transition_split`.

    Returns
    -------
    gaitopt.grf.types.ContactLoads
    """
    if contacts is None:
        contacts = detect_contacts(model, kin, plates=plates)
    kin = upright_trunk(model, kin)  # the same wrench as estimate_grf(trunk="auto"): a locked, unobserved trunk held upright
    com = model.com_position(np.asarray(kin.q, float))
    w = required_wrench(model, kin, method=wrench_method, about=com)
    return smooth_transition_split(kin.times, w, com, contacts, end_fraction=end_fraction)
