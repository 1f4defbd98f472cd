"""Joint centres and foot/trunk landmarks from markers, as the thesis locates them (Table 2.1).

The thesis (section 2) uses the ISB/Qualisys labels of Schreiber & Moissenet (2019):
the hip is the greater trochanter ``L_FTC``; the knee the midpoint of the femoral epicondyles
``L_FLE``/``L_FME``; the ankle the midpoint of the malleoli ``L_FAL``/``L_TAM``; the heel the
posterior calcaneus ``L_FCC``; the forefoot the 2nd metatarsal head ``L_FM2``; the trunk the
suprasternal notch ``SXS``.  Other marker sets carry the same landmarks under other names,
or virtual joint centres computed by the lab software. :data:`LANDMARK_RULES` lists, per
landmark, the rules tried in order (the first whose markers exist wins):

- hip: greater trochanter (``FTC``) -> virtual joint centre (``HJC``) -> Plug-in Gait femur
  "bone" proximal point (``FEP``) -> Harrington et al. (2007, J. Biomech. 40:595, the
  pelvis-width/depth equations) from the ASIS and PSIS (or sacral) markers;
- knee: midpoint of the epicondyles (``FLE/FME``, ``LFC/MFC``, ``LK/MK``, ``Knee.Lat/Knee.Med``)
  -> virtual ``KJC`` -> Plug-in Gait femur origin ``FEO``;
- ankle: midpoint of the malleoli (``FAL/TAM``, ``LMAL/MMAL``, ``LA/MA``, ``Ankle.Lat/Ankle.Med``)
  -> virtual ``AJC`` -> Plug-in Gait tibia origin ``TIO``;
- heel: ``FCC``, ``CAL``, ``HEE``, ``Heel``; forefoot: ``FM2``, ``MT2``, ``TOE``, ``Toe.Tip``;
- trunk (shoulder level, used to place the trunk CoM): ``SXS``, ``CLAV``, midpoint of the
  acromion markers (``SHO``, ``Acromium``/``Acromion``), ``Sternum``, ``C7``.

Labels are compared after removing a subject prefix (``"A22:RKNE"`` -> ``"RKNE"``), case and
every non-alphanumeric character, with the side as the first letter (``R_FTC``, ``RHJC``,
``R.Heel`` all match side ``R``).  When a landmark has no rule whose markers exist,
:class:`~gaitopt.errors.MissingDataError` names the markers tried.

Trials without these landmarks (e.g. OpenSim's gait2392 marker set, which has no epicondyle
or malleolus markers) get joint centres from a model fitted to the markers:
:func:`joint_centres_from_model`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from gaitopt.errors import MissingDataError
from gaitopt.io.trial import source_name

__all__ = [
    "JointCentres",
    "LANDMARK_RULES",
    "LANDMARKS",
    "joint_centres_from_markers",
    "joint_centres_from_model",
    "DEFAULT_MODEL_JOINTS",
    "harrington_hip_centres",
    "progression_rotation",
]

LANDMARKS = ("hip", "knee", "ankle", "heel", "forefoot")
"""Per-side landmark names; the full names are ``f"{landmark}_{side}"`` with side ``r``/``l``."""

# (kind, codes, description); codes are normalised labels without the side letter.
LANDMARK_RULES = {
    "hip": [
        ("marker", ("FTC",), "greater trochanter (thesis)"),
        ("marker", ("GTR", "TROC"), "greater trochanter"),
        ("marker", ("HJC",), "virtual hip joint centre from the file"),
        ("marker", ("FEP",), "Plug-in Gait femur proximal point (= hip joint centre)"),
        ("harrington", (), "Harrington et al. 2007 regression from ASIS/PSIS"),
    ],
    "knee": [
        ("midpoint", ("FLE", "FME"), "midpoint of femoral epicondyles (thesis)"),
        ("midpoint", ("LFC", "MFC"), "midpoint of femoral condyles"),
        ("midpoint", ("LFE", "MFE"), "midpoint of femoral epicondyles"),
        ("midpoint", ("KNEELAT", "KNEEMED"), "midpoint of lateral/medial knee markers"),
        ("midpoint", ("LK", "MK"), "midpoint of lateral/medial knee markers"),
        ("midpoint", ("KNE", "KNM"), "midpoint of lateral/medial knee markers"),
        ("marker", ("KJC",), "virtual knee joint centre from the file"),
        ("marker", ("FEO",), "Plug-in Gait femur origin (= knee joint centre)"),
    ],
    "ankle": [
        ("midpoint", ("FAL", "TAM"), "midpoint of malleoli (thesis)"),
        ("midpoint", ("LMAL", "MMAL"), "midpoint of malleoli"),
        ("midpoint", ("ANKLELAT", "ANKLEMED"), "midpoint of lateral/medial ankle markers"),
        ("midpoint", ("LA", "MA"), "midpoint of malleoli"),
        ("midpoint", ("ANK", "MED"), "midpoint of lateral/medial malleolus markers"),
        ("marker", ("AJC",), "virtual ankle joint centre from the file"),
        ("marker", ("TIO",), "Plug-in Gait tibia origin (= ankle joint centre)"),
    ],
    "heel": [
        ("marker", ("FCC",), "posterior calcaneus (thesis)"),
        ("marker", ("CAL", "HEE", "HEEL"), "heel marker"),
    ],
    "forefoot": [
        ("marker", ("FM2",), "2nd metatarsal head (thesis)"),
        ("marker", ("MT2", "TOE", "TOETIP"), "forefoot marker"),
    ],
}
"""Ordered rules per landmark (see the module docstring)."""

TRUNK_RULES = [
    ("marker", ("SXS",), "suprasternal notch (thesis)"),
    ("marker", ("CLAV",), "clavicle / jugular notch"),
    ("bimidpoint", ("SHO", "ACROMIUM", "ACROMION"), "midpoint of the acromion markers"),
    ("marker", ("STERNUM",), "sternum"),
    ("marker", ("C7",), "7th cervical vertebra"),
]
"""Rules for the trunk landmark (no side letter)."""


def _norm(label: str) -> str:
    label = label.rsplit(":", 1)[-1]
    return re.sub(r"[^A-Z0-9]", "", label.upper())


@dataclass(frozen=True)
class JointCentres:
    """Joint centres and landmarks over a trial.

    Attributes
    ----------
    times : ndarray, shape (T,)
        s.
    names : tuple of str, length J
        ``hip_r, knee_r, ankle_r, heel_r, forefoot_r`` then the same for ``_l``, then
        ``trunk`` when available.
    p_WJ : ndarray, shape (T, J, 3)
        Positions, m, world frame; NaN where the markers are missing.
    sources : dict
        Name -> how it was obtained (markers used, regression or model).
    source : str
        ``"markers"`` or ``"model"`` (or a mix, described in ``sources``).
    """

    times: np.ndarray
    names: tuple
    p_WJ: np.ndarray
    sources: dict = field(default_factory=dict)
    source: str = "markers"

    def __post_init__(self):
        T, J = len(self.times), len(self.names)
        if self.p_WJ.shape != (T, J, 3):
            raise ValueError(f"JointCentres.p_WJ: expected {(T, J, 3)}, got {self.p_WJ.shape}")

    def __getitem__(self, name: str) -> np.ndarray:
        """Trajectory of one landmark, shape (T, 3), m, world frame."""
        try:
            return self.p_WJ[:, self.names.index(name), :]
        except ValueError:
            raise MissingDataError(f"joint centres: no landmark {name!r}; have {', '.join(self.names)}") from None

    def has(self, name: str) -> bool:
        """Whether the landmark ``name`` is present."""
        return name in self.names

    def median_distance(self, a: str, b: str) -> float:
        """Median over frames of the distance between two landmarks, m (NaN frames ignored)."""
        d = np.linalg.norm(self[a] - self[b], axis=1)
        d = d[np.isfinite(d)]
        if d.size == 0:
            raise MissingDataError(f"joint centres: {a} and {b} are never visible together")
        return float(np.median(d))


def harrington_hip_centres(p_RASI: np.ndarray, p_LASI: np.ndarray, p_midPSIS: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hip joint centres from the pelvis markers, Harrington et al. (2007) width/depth equations.

    In the pelvis frame (origin mid-ASIS, x anterior, y superior, z right), with pelvis width
    PW = |RASI - LASI| and depth PD = |mid-ASIS - mid-PSIS| (mm):
    ``x = -0.24 PD - 9.9``, ``y = -0.30 PW - 10.9``, ``z = ±(0.33 PW + 7.3)``.

    Parameters
    ----------
    p_RASI, p_LASI, p_midPSIS : ndarray, shape (T, 3)
        m, world frame (mid-PSIS may be a sacral marker).

    Returns
    -------
    (p_W_hip_r, p_W_hip_l) : tuple of ndarray, shape (T, 3)
        m, world frame.
    """
    mid_asis = 0.5 * (p_RASI + p_LASI)
    z = p_RASI - p_LASI
    pw = np.linalg.norm(z, axis=1, keepdims=True)
    z = z / pw
    a = mid_asis - p_midPSIS
    pd = np.linalg.norm(a, axis=1, keepdims=True)
    x = a - np.sum(a * z, axis=1, keepdims=True) * z
    x = x / np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    pw_mm, pd_mm = 1000.0 * pw, 1000.0 * pd
    cx = (-0.24 * pd_mm - 9.9) / 1000.0
    cy = (-0.30 * pw_mm - 10.9) / 1000.0
    cz = (0.33 * pw_mm + 7.3) / 1000.0
    r = mid_asis + cx * x + cy * y + cz * z
    l_ = mid_asis + cx * x + cy * y - cz * z
    return r, l_


class _Lookup:
    def __init__(self, trial):
        self.trial = trial
        self.index = {}
        for i, n in enumerate(trial.marker_names):
            self.index.setdefault(_norm(n), i)

    def get(self, key: str):
        i = self.index.get(key)
        if i is None:
            return None
        p = self.trial.p_WM[:, i, :]
        if not np.isfinite(p).any():
            return None
        return p, self.trial.marker_names[i]


def _apply_rules(look: _Lookup, side: str, landmark: str, rules) -> tuple[np.ndarray, str] | None:
    S = side.upper()
    for kind, codes, desc in rules:
        if kind == "marker":
            for c in codes:
                got = look.get(S + c)
                if got is not None:
                    return got[0], f"{desc}: {got[1]}"
        elif kind == "midpoint":
            a, b = look.get(S + codes[0]), look.get(S + codes[1])
            if a is not None and b is not None:
                return 0.5 * (a[0] + b[0]), f"{desc}: midpoint of {a[1]}, {b[1]}"
        elif kind == "bimidpoint":
            for c in codes:
                a, b = look.get("R" + c), look.get("L" + c)
                if a is not None and b is not None:
                    return 0.5 * (a[0] + b[0]), f"{desc}: midpoint of {a[1]}, {b[1]}"
        elif kind == "harrington":
            ra, la = look.get("RASI") or look.get("RASIS"), look.get("LASI") or look.get("LASIS")
            rp, lp = look.get("RPSI") or look.get("RPSIS"), look.get("LPSI") or look.get("LPSIS")
            sac = look.get("SACR") or look.get("VSACRAL") or look.get("SACRUM")
            if ra is None or la is None or ((rp is None or lp is None) and sac is None):
                continue
            if rp is not None and lp is not None:
                mid_psis, psis_desc = 0.5 * (rp[0] + lp[0]), f"{rp[1]}, {lp[1]}"
            else:
                mid_psis, psis_desc = sac[0], sac[1]
            r, l_ = harrington_hip_centres(ra[0], la[0], mid_psis)
            return (r if side == "r" else l_), f"{desc}: {ra[1]}, {la[1]}, {psis_desc}"
    return None


def _tried(side: str, rules) -> str:
    S = side.upper()
    out = []
    for kind, codes, _ in rules:
        if kind == "marker":
            out.append(" or ".join(S + c for c in codes))
        elif kind == "midpoint":
            out.append(f"{S}{codes[0]}+{S}{codes[1]}")
        elif kind == "bimidpoint":
            out.append(" or ".join(f"R{c}+L{c}" for c in codes))
        else:
            out.append("RASI+LASI+(RPSI+LPSI or SACR)")
    return "; ".join(out)


def joint_centres_from_markers(
    trial,
    *,
    landmarks: tuple = LANDMARKS,
    sides: tuple = ("r", "l"),
    trunk: bool = True,
    require_trunk: bool = False,
) -> JointCentres:
    """Joint centres and landmarks from the trial's markers, by name (module docstring).

    Parameters
    ----------
    trial : gaitopt.io.trial.Trial
    landmarks : tuple of str
        Which per-side landmarks are required (default all of :data:`LANDMARKS`).
    sides : tuple of str
        ``"r"`` and/or ``"l"``.
    trunk : bool
        Also look for the trunk landmark (default True); absent is not an error unless
        ``require_trunk``.
    require_trunk : bool
        Raise when no trunk marker exists (default False).

    Returns
    -------
    JointCentres

    Raises
    ------
    gaitopt.errors.MissingDataError
        Naming every landmark that could not be located and the markers that were tried.
    """
    look = _Lookup(trial)
    names, arrays, sources, missing = [], [], {}, []
    for side in sides:
        for lm in landmarks:
            got = _apply_rules(look, side, lm, LANDMARK_RULES[lm])
            if got is None:
                missing.append(f"{lm}_{side} (tried {_tried(side, LANDMARK_RULES[lm])})")
                continue
            names.append(f"{lm}_{side}")
            arrays.append(got[0])
            sources[f"{lm}_{side}"] = got[1]
    if trunk:
        got = _apply_rules(look, "", "trunk", TRUNK_RULES)
        if got is not None:
            names.append("trunk")
            arrays.append(got[0])
            sources["trunk"] = got[1]
        elif require_trunk:
            missing.append(f"trunk (tried {_tried('', TRUNK_RULES)})")
    if missing:
        src = source_name(trial)
        raise MissingDataError(
            f"{src}: cannot locate the thesis' landmarks: " + " | ".join(missing)
            + ". Add these markers or take the joint centres from a fitted model (joint_centres_from_model)."
        )
    p = np.stack(arrays, axis=1) if arrays else np.zeros((trial.n_frames, 0, 3))
    return JointCentres(np.asarray(trial.times, float), tuple(names), p, sources, "markers")


DEFAULT_MODEL_JOINTS = {"hip": "hip_{s}", "knee": "knee_{s}", "ankle": "ankle_{s}"}
"""Model joints whose centres are the hip, knee and ankle (OpenSim gait2392/Rajagopal joint names)."""


def joint_centres_from_model(
    model,
    q: np.ndarray,
    times: np.ndarray,
    *,
    trial=None,
    joints: dict | None = None,
    sides: tuple = ("r", "l"),
    fit_description: str = "fitted model",
) -> JointCentres:
    """Hip, knee and ankle centres of a model posed by coordinates fitted to the markers.

    The centres are the model's joint centres (:meth:`gaitopt.model.model.Model.joint_centers`:
    child-frame origin of each joint, so the gait2392 knee includes its flexion-coupled
    translation). Heel, forefoot and trunk landmarks are taken from ``trial``'s markers when
    given (the rules of :data:`LANDMARK_RULES`).

    Parameters
    ----------
    model : gaitopt.model.model.Model
    q : ndarray, shape (T, nq)
        Coordinates fitted to the markers (rad, m), in ``model.coordinate_names`` order.
    times : ndarray, shape (T,)
        s.
    trial : gaitopt.io.trial.Trial, optional
        Source of heel/forefoot/trunk markers; must have the same frames as ``q``.
    joints : dict, optional
        Landmark -> joint name pattern with ``{s}`` for the side; default
        :data:`DEFAULT_MODEL_JOINTS`.
    sides : tuple of str
    fit_description : str
        How ``q`` was obtained (recorded in ``sources``).

    Returns
    -------
    JointCentres

    Raises
    ------
    gaitopt.errors.MissingDataError
        A joint is not in the model, or a heel/forefoot marker is missing from ``trial``.
    """
    joints = dict(DEFAULT_MODEL_JOINTS if joints is None else joints)
    centres = model.joint_centers(np.atleast_2d(q))
    names, arrays, sources = [], [], {}
    for s in sides:
        for lm, pat in joints.items():
            jn = pat.format(s=s)
            if jn not in centres:
                raise MissingDataError(f"model {model.name!r} has no joint {jn!r}; joints are {', '.join(centres)}")
            names.append(f"{lm}_{s}")
            arrays.append(centres[jn])
            sources[f"{lm}_{s}"] = f"centre of joint {jn} of model {model.name} posed by {fit_description}"
    if trial is not None:
        if len(trial.times) != len(times):
            raise ValueError("joint_centres_from_model: trial and q must have the same frames")
        look = _Lookup(trial)
        for s in sides:
            for lm in ("heel", "forefoot"):
                got = _apply_rules(look, s, lm, LANDMARK_RULES[lm])
                if got is None:
                    src = source_name(trial)
                    raise MissingDataError(f"{src}: no {lm} marker on side {s} (tried {_tried(s, LANDMARK_RULES[lm])})")
                names.append(f"{lm}_{s}")
                arrays.append(got[0])
                sources[f"{lm}_{s}"] = got[1]
        got = _apply_rules(look, "", "trunk", TRUNK_RULES)
        if got is not None:
            names.append("trunk")
            arrays.append(got[0])
            sources["trunk"] = got[1]
    order = [f"{lm}_{s}" for s in sides for lm in LANDMARKS if f"{lm}_{s}" in names] + (["trunk"] if "trunk" in names else [])
    idx = [names.index(n) for n in order]
    return JointCentres(np.asarray(times, float), tuple(order), np.stack([arrays[i] for i in idx], axis=1), sources, "model")


def progression_rotation(p_W: np.ndarray) -> np.ndarray:
    """Rotation about the vertical taking world vectors to a heading frame H whose x is the walking direction.

    The walking direction is the horizontal displacement of ``p_W`` (e.g. the pelvis centre)
    from its first to its last valid sample; when it moved less than 0.1 m (treadmill,
    standing) the world x axis is kept.

    Parameters
    ----------
    p_W : ndarray, shape (T, 3)
        m, world frame.

    Returns
    -------
    R_HW : ndarray, shape (3, 3)
        ``v_H = R_HW @ v_W``; H is Z up, x forward, y left.
    """
    ok = np.all(np.isfinite(p_W), axis=1)
    if ok.sum() < 2:
        return np.eye(3)
    d = p_W[np.flatnonzero(ok)[-1], :2] - p_W[np.flatnonzero(ok)[0], :2]
    n = float(np.linalg.norm(d))
    if n < 0.1:
        return np.eye(3)
    c, s = d / n
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
