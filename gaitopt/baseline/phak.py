"""PHAK: the 8-DoF pelvis–hip–knee–ankle chain of González-Islas et al. (2020), both legs.

The model (document section "Pelvis - hip - knee - ankle system (PHAK)", Figure 3, eq. 16–17)
adds pelvis rotation and pelvis "tilt" to the sagittal HAK chain of :mod:`gaitopt.baseline.hak`
and treats both legs as open serial chains from the pelvis frame ``Σ0``. Each leg has the points
``Σ0`` pelvis, ``Σ1`` hip, ``Σ2`` knee, ``Σ3`` ankle, ``Σ4`` (big) toe, computed recursively as

    OΣ4f = Q1Q2 OΣ1 (Q1Q2)‾ + Q1Q2Q3 OΣ2 (…)‾ + Q1Q2Q3Q4 OΣ3 (…)‾ + Q1…Q5 OΣ4 (…)‾      (eq. 16)

(the partial sums are the hip, knee and ankle). Frame D of the document — ``x`` forward, ``y`` up,
``z`` to the right, origin at ``Σ0`` — has the axes of the OpenSim ground frame O, so every
position here is named ``p_O…``; :meth:`PhakPositions.p_WJ` rotates to the gaitopt world W
(Z up) with :data:`gaitopt.frames.R_WO`. The pelvis does not translate (the document: "the
translational movement of the pelvis has not been considered").

Mapping of the document's angles to gait2392 coordinates
--------------------------------------------------------
======  =============  ==========================  ===================  =====
symbol  document axis  document name               gait2392 coordinate  sign
======  =============  ==========================  ===================  =====
q1      u1 = j (up)    pelvis rotation             ``pelvis_rotation``  +1
q2      u2 = i (fwd)   pelvis "tilt"               ``pelvis_list``      +1
q3R/L   u3 = k         hip flexion-extension       ``hip_flexion_r/l``  +1
q4R/L   u4 = k         knee flexion-extension      ``knee_angle_r/l``   +1
q5R/L   u5 = k         ankle dorsi/plantarflexion  ``ankle_angle_r/l``  +1
======  =============  ==========================  ===================  =====

All signs are +1 because gait2392's ``ground_pelvis`` rotates about ground ``y`` (rotation) and
``x`` (list), its hips and knees about ``+z``, its ankles about an axis within 12° of ``+z``, and
the document's axes are the same right-handed axes: hip flexion swings the knee forward, a
negative ``knee_angle`` (gait2392's flexion) swings the ankle back, a positive ``ankle_angle``
(dorsiflexion) lifts the toe. Lengths: ``l1`` pelvis half-width (hip-centre ``z`` offset in the
pelvis), ``l2`` femur (|knee centre| in the femur at knee angle 0), ``l3`` tibia (|ankle centre| in the
tibia), ``l4`` foot (|toes origin| in the talus with subtalar and MTP angles 0), see
:func:`segment_lengths_from_osim`.

Where the document is ambiguous, and what is chosen here
--------------------------------------------------------
1. **Which "tilt".** The document's ``u2 = i`` (forward axis) is a frontal-plane rotation, i.e.
   OpenSim's ``pelvis_list`` (obliquity), not OpenSim's ``pelvis_tilt`` (about the lateral axis).
   ``pelvis_tilt`` is not in the 8-DoF model; its effect is part of the 8-vs-23-DoF difference.
2. **Order of the pelvis rotations.** Eq. (16) prints ``Q1 Q2`` = rotation (about ``j``) then tilt
   (about the rotated ``i``). gait2392's ``ground_pelvis`` is the body-fixed sequence tilt (``z``),
   list (``x``), rotation (``y``), which with tilt = 0 is list *then* rotation, ``Q2 Q1``. No
   choice of signs makes the two orders agree (the rotations do not commute), so
   ``pelvis_order="opensim"`` (default; ``Q_list Q_rot``) reproduces gait2392 exactly and
   ``pelvis_order="document"`` (``Q_rot Q_list``) is eq. (16) as printed. The difference is second
   order in the two pelvis angles: millimetres in normal gait, decimetres in a severe crouch whose
   pelvis rotates and lists by 15–45° (``studies/quaternion_fk_study.py`` reports it).
3. **The left leg.** Eq. (17) has its own ``Q1L, Q2L`` but the pelvis is one rigid body, so here the
   left leg uses the same pelvis quaternions as the right one. The left leg's geometry is the mirror
   image (``z → −z``) of the right one: offsets ``M p`` and axes ``−M u`` with ``M = diag(1, 1, −1)``
   (a reflection maps a rotation about ``u`` by θ to one about ``−M u`` by θ). The sagittal axes
   ``k`` map to ``k``, so the left sagittal angles have the same signs as the right ones — as in
   gait2392, whose ``_l`` hip/knee/ankle flexion axes are ``+z`` too.
4. **Garbles in the PHAK text.** "flexo-extension of hip and ankle" for ``Q3, Q4`` means hip and
   *knee*; "OΣ_ARf" in eq. (16) is ``OΣ4Rf``; the "…" inside the square roots of eq. (18)–(20) adds no
   term (the distance is the plain Euclidean norm of the three coordinate differences).
5. **The "big toe".** gait2392 has no big-toe point on its segment chain; the closest joint centre is
   the MTP joint (origin of ``toes_r/l``), used here as ``Σ4`` so that PHAK and gait2392 can be
   compared point for point. ``l4`` is then the ankle-to-MTP distance (≈ 0.14 m for subject01).
6. **Segments are straight in the document.** Its home pose hangs femur and tibia along ``−y`` and
   points the foot along ``+x``; gait2392's hip centre is also behind and below the pelvis origin,
   its knee centre slides with the knee angle (spline-coupled translations), its ankle axis is
   oblique and its MTP centre is below the ankle. :meth:`PhakGeometry.from_lengths` builds the
   document's straight geometry; :meth:`PhakGeometry.gait2392` builds the same 8-DoF chain with
   gait2392's exact offsets, axes and knee splines — with every other coordinate zero it gives the
   full model's joint centres to round-off, which is how the sign mapping above is verified.
7. **Origin.** The document's ``Σ0`` is on the line between the hips (``OΣ1R = l1 k``); the gait2392
   pelvis origin is about 7 cm in front of and 7 cm above it. With document geometry the ``pelvis`` point is the hip
   midpoint; to compare with gait2392 put both in the hip-midpoint origin (the study does).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Sequence

import numpy as np

from gaitopt.baseline import quaternion as qa
from gaitopt.baseline.hak import dh_chain
from gaitopt.errors import InputFileError, MissingDataError, ModelError
from gaitopt.frames import R_WO, apply_rotation
from gaitopt.io.files import atomic_write_text
from gaitopt.model.osim import read_osim_joints
from gaitopt.numfmt import format_vector

__all__ = [
    "PHAK_COORDINATES",
    "PHAK_POINTS",
    "PHAK_MAPPING",
    "SegmentLengths",
    "PhakGeometry",
    "PhakPositions",
    "PhakDistances",
    "segment_lengths_from_osim",
    "phak_angles_from_storage",
    "phak_quaternion",
    "phak_denavit_hartenberg",
    "phak_dh_tables",
    "phak_distances",
    "phak_sdf",
    "write_phak_sdf",
    "PhakDrakeModel",
    "mirror_angles",
    "MIRROR",
]

PHAK_COORDINATES = (
    "pelvis_rotation",
    "pelvis_list",
    "hip_flexion_r",
    "knee_angle_r",
    "ankle_angle_r",
    "hip_flexion_l",
    "knee_angle_l",
    "ankle_angle_l",
)
"""gait2392 names of the 8 PHAK angles, in the column order every ``angles`` array uses."""

PHAK_POINTS = ("pelvis", "hip", "knee", "ankle", "toe")
"""The document's ``Σ0 … Σ4`` per side, in the order of axis 1 of :class:`PhakPositions` arrays."""

PHAK_MAPPING = (
    # (document symbol, document axis (unit vector in D), gait2392 coordinate, sign)
    ("q1", (0.0, 1.0, 0.0), "pelvis_rotation", +1),
    ("q2", (1.0, 0.0, 0.0), "pelvis_list", +1),
    ("q3", (0.0, 0.0, 1.0), "hip_flexion", +1),
    ("q4", (0.0, 0.0, 1.0), "knee_angle", +1),
    ("q5", (0.0, 0.0, 1.0), "ankle_angle", +1),
)
"""Document angle → gait2392 coordinate (``_r``/``_l`` suffix for q3–q5) and sign."""

MIRROR = np.diag([1.0, 1.0, -1.0])
"""Reflection ``M`` in the sagittal plane of frame D/O (``z → −z``)."""

_X = np.array([1.0, 0.0, 0.0])
_Y = np.array([0.0, 1.0, 0.0])
_Z = np.array([0.0, 0.0, 1.0])

PelvisOrder = Literal["opensim", "document"]


# ----------------------------------------------------------------------------- geometry
@dataclass(frozen=True)
class SegmentLengths:
    """The document's four anthropometric lengths (``l1 … l4``), m.

    Attributes
    ----------
    pelvis_half_width : float
        ``l1``: pelvis origin ``Σ0`` to each hip centre, along the lateral axis.
    femur, tibia, foot : float
        ``l2, l3, l4``: hip–knee, knee–ankle, ankle–toe.
    source : str
        Where the numbers came from (a file path, or ``"user"``).
    """

    pelvis_half_width: float
    femur: float
    tibia: float
    foot: float
    source: str = "user"

    def __post_init__(self):
        for name in ("pelvis_half_width", "femur", "tibia", "foot"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"SegmentLengths.{name} must be a finite length ≥ 0 m, got {v}")
            object.__setattr__(self, name, v)

    def as_array(self) -> np.ndarray:
        """``(l1, l2, l3, l4)``, shape (4,), m."""
        return np.array([self.pelvis_half_width, self.femur, self.tibia, self.foot])


@dataclass(frozen=True)
class PhakGeometry:
    """Right-leg geometry of the PHAK chain in frame D (x forward, y up, z right); left = mirror.

    Each offset is expressed in the frame of the segment it belongs to; at the home pose (all angles
    zero) every segment frame is parallel to D.

    Attributes
    ----------
    p_PH : numpy.ndarray, shape (3,)
        Right hip centre from the pelvis origin ``Σ0``, pelvis frame, m (document: ``(0, 0, l1)``).
    p_FK : numpy.ndarray, shape (3,)
        Knee centre from the hip centre, femur frame, m, at knee angle 0 (document: ``(0, −l2, 0)``).
    p_TA : numpy.ndarray, shape (3,)
        Ankle centre from the knee centre, tibia frame, m (document: ``(0, −l3, 0)``).
    p_AX : numpy.ndarray, shape (3,)
        Toe point from the ankle centre, foot frame, m (document: ``(l4, 0, 0)``).
    u_hip, u_knee, u_ankle : numpy.ndarray, shape (3,)
        Unit joint axes in the parent segment's frame (document: ``k`` for all three).
    knee_translation : tuple or None
        ``None`` for a fixed knee offset; otherwise three callables of the knee angle (rad,
        shape (T,)) giving the femur-frame ``x, y, z`` of the knee centre (gait2392's splines;
        a ``None`` entry means that component is the constant in ``p_FK``).
    name : str
        ``"document"``, ``"gait2392"`` or user text.
    source : str
        File the numbers came from, or ``"user"``.
    """

    p_PH: np.ndarray
    p_FK: np.ndarray
    p_TA: np.ndarray
    p_AX: np.ndarray
    u_hip: np.ndarray = field(default_factory=lambda: _Z.copy())
    u_knee: np.ndarray = field(default_factory=lambda: _Z.copy())
    u_ankle: np.ndarray = field(default_factory=lambda: _Z.copy())
    knee_translation: tuple | None = None
    name: str = "user"
    source: str = "user"

    def __post_init__(self):
        for f in ("p_PH", "p_FK", "p_TA", "p_AX", "u_hip", "u_knee", "u_ankle"):
            v = np.array(getattr(self, f), dtype=float).reshape(-1)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"PhakGeometry.{f} must be 3 finite numbers, got {getattr(self, f)!r}")
            if f.startswith("u_"):
                n = np.linalg.norm(v)
                if n == 0:
                    raise ValueError(f"PhakGeometry.{f} is a zero axis")
                v = v / n
            v.setflags(write=False)
            object.__setattr__(self, f, v)

    # ---------------------------------------------------------------- constructors
    @classmethod
    def from_lengths(cls, lengths: SegmentLengths | Sequence[float]) -> "PhakGeometry":
        """The document's straight geometry: ``OΣ1 = l1 k, OΣ2 = −l2 j, OΣ3 = −l3 j, OΣ4 = l4 i``.

        Parameters
        ----------
        lengths : SegmentLengths or sequence of 4 float
            ``(l1, l2, l3, l4)`` pelvis half-width, femur, tibia, foot, m.

        Returns
        -------
        PhakGeometry
        """
        if not isinstance(lengths, SegmentLengths):
            vals = np.asarray(lengths, dtype=float).reshape(-1)
            if vals.shape != (4,):
                raise ValueError(f"need 4 lengths (pelvis half-width, femur, tibia, foot), got {vals.shape[0]}")
            lengths = SegmentLengths(*vals)
        l1, l2, l3, l4 = lengths.as_array()
        return cls(
            p_PH=l1 * _Z,
            p_FK=-l2 * _Y,
            p_TA=-l3 * _Y,
            p_AX=l4 * _X,
            name="document",
            source=lengths.source,
        )

    @classmethod
    def gait2392(cls, osim_path: str | os.PathLike) -> "PhakGeometry":
        """The 8-DoF chain with the exact joint offsets, axes and knee splines of a gait2392 model.

        Parameters
        ----------
        osim_path : str or path-like
            An OpenSim 4 ``.osim`` of the gait2392 family (joints ``hip_r``, ``knee_r``, ``ankle_r``,
            ``subtalar_r``, ``mtp_r``). The toe point is the ``toes_r`` origin with the subtalar and
            MTP angles at zero.

        Returns
        -------
        PhakGeometry
            ``name="gait2392"``; ``p_FK`` is the knee offset at knee angle 0.

        Raises
        ------
        gaitopt.errors.InputFileError
            Unreadable file, or a joint/offset missing (the message names it).
        """
        parsed = _parse_osim(osim_path)
        joints = _read_osim_joints(osim_path, parsed=parsed)
        hip = joints["hip_r"]
        knee = joints["knee_r"]
        ankle = joints["ankle_r"]
        sub = joints["subtalar_r"]
        mtp = joints["mtp_r"]
        for j in (hip, knee, ankle, sub, mtp):
            if j["parent_rotated"] or j["child_rotated"]:
                raise InputFileError(f"{osim_path}: joint {j['name']} has a rotated offset frame; not supported by PHAK")
            if np.any(np.abs(j["child_translation"]) > 0):
                raise InputFileError(f"{osim_path}: joint {j['name']} has a child offset; not supported by PHAK")
        for j, coord in ((hip, "hip_flexion_r"), (knee, "knee_angle_r"), (ankle, "ankle_angle_r")):
            if j["rotation_coordinate"] != coord:
                raise InputFileError(
                    f"{osim_path}: joint {j['name']} turns first about {j['rotation_coordinate'] or 'a constant'!r}, "
                    f"not {coord!r}; PHAK needs the gait2392 coordinate layout"
                )
        _warn_if_asymmetric(osim_path, joints, parsed)
        fns = knee["translation_functions"]
        knee_translation = tuple(fns) if any(f is not None for f in fns) else None
        p_FK = knee["parent_translation"] + np.array([0.0 if f is None else float(f(np.array(0.0))) for f in fns])
        return cls(
            p_PH=hip["parent_translation"],
            p_FK=p_FK,
            p_TA=ankle["parent_translation"],
            p_AX=sub["parent_translation"] + mtp["parent_translation"],
            u_hip=hip["rotation_axis"],
            u_knee=knee["rotation_axis"],
            u_ankle=ankle["rotation_axis"],
            knee_translation=knee_translation,
            name="gait2392",
            source=str(osim_path),
        )

    # ---------------------------------------------------------------- helpers
    @property
    def is_straight(self) -> bool:
        """True for the document's geometry (axis-aligned offsets, ``k`` axes, fixed knee)."""
        return (
            self.knee_translation is None
            and np.count_nonzero(self.p_PH[:2]) == 0
            and np.count_nonzero(self.p_FK[[0, 2]]) == 0
            and np.count_nonzero(self.p_TA[[0, 2]]) == 0
            and np.count_nonzero(self.p_AX[1:]) == 0
            and all(np.array_equal(u, _Z) for u in (self.u_hip, self.u_knee, self.u_ankle))
        )

    def lengths(self) -> SegmentLengths:
        """Segment lengths (norms of the offsets; ``l1`` the lateral hip offset), m."""
        return SegmentLengths(
            abs(float(self.p_PH[2])),
            float(np.linalg.norm(self.p_FK)),
            float(np.linalg.norm(self.p_TA)),
            float(np.linalg.norm(self.p_AX)),
            source=self.source,
        )

    def femur_vectors(self, knee_angle: np.ndarray) -> np.ndarray:
        """Knee centre from the hip centre in the femur frame, per sample.

        Parameters
        ----------
        knee_angle : numpy.ndarray, shape (T,)
            ``knee_angle`` (rad).

        Returns
        -------
        numpy.ndarray, shape (T, 3), m (right leg).
        """
        knee_angle = np.asarray(knee_angle, dtype=float)
        out = np.broadcast_to(self.p_FK, knee_angle.shape + (3,)).copy()
        if self.knee_translation is not None:
            for c, f in enumerate(self.knee_translation):
                if f is not None:
                    out[..., c] = self.p_FK[c] - f(np.array(0.0)) + f(knee_angle)
        return out

    def mirrored(self) -> "PhakGeometry":
        """The left leg: offsets ``M p``, axes ``−M u`` (``M = diag(1, 1, −1)``), same knee splines."""
        m = MIRROR
        return PhakGeometry(
            p_PH=m @ self.p_PH,
            p_FK=m @ self.p_FK,
            p_TA=m @ self.p_TA,
            p_AX=m @ self.p_AX,
            u_hip=-(m @ self.u_hip),
            u_knee=-(m @ self.u_knee),
            u_ankle=-(m @ self.u_ankle),
            knee_translation=None
            if self.knee_translation is None
            else tuple(
                (None if f is None else (f if c < 2 else _Negated(f))) for c, f in enumerate(self.knee_translation)
            ),
            name=self.name + " (mirrored)",
            source=self.source,
        )


@dataclass(frozen=True)
class _Negated:
    f: object

    def __call__(self, t):
        return -self.f(t)


_NEEDED_JOINTS = ("hip_r", "knee_r", "ankle_r", "subtalar_r", "mtp_r")


def _parse_osim(osim_path) -> dict:
    """All joints of the file, read by the model package's OpenSim reader (one port of OpenSim's XML and functions)."""
    path = Path(osim_path)
    if not path.is_file():
        raise InputFileError(f"{path}: model file not found; pass the path of a gait2392 .osim")
    try:
        return read_osim_joints(path)
    except InputFileError as exc:
        raise InputFileError(f"{exc}; PHAK needs a gait2392-family model (joints {', '.join(_NEEDED_JOINTS)})") from None


def _read_osim_joints(osim_path, names: Sequence[str] = _NEEDED_JOINTS, parsed: dict | None = None) -> dict:
    """Joint offsets, first rotation axis and translation functions of the named CustomJoints."""
    path = Path(osim_path)
    parsed = _parse_osim(path) if parsed is None else parsed
    joints = {}
    for name in names:
        J = parsed.get(name)
        if J is None or J.type != "CustomJoint":
            raise InputFileError(f"{path}: no CustomJoint {name!r}; PHAK needs a gait2392-family model")
        axes = {ax.label: ax for ax in J.axes}
        rot1 = axes.get("rotation1")
        if rot1 is None:
            raise InputFileError(f"{path}: joint {name}: no rotation1 TransformAxis")
        trans = []
        for k in ("translation1", "translation2", "translation3"):
            i = len(trans)
            ax = axes.get(k)
            if ax is None:  # a zero axis: no translation
                trans.append(None)
                continue
            if not np.allclose(np.abs(ax.axis), np.eye(3)[i]):
                raise InputFileError(f"{path}: joint {name} {k} axis {ax.axis} is not the frame's axis; not supported")
            if ax.f.is_constant or ax.coord is None:
                value = float(ax.f.f(np.zeros(1))[0])
                f = None if value == 0 else value
            elif ax.f.linear() is not None:
                raise InputFileError(f"{path}: joint {name} {k}: a translation linear in a coordinate is not supported")
            else:
                f = ax.f
            if f is not None and np.sign(ax.axis[i]) < 0:
                f = _Negated(f) if callable(f) else -f
            trans.append(f)
        const = np.array([f if isinstance(f, float) else 0.0 for f in trans])
        (_, X_PF), (_, X_CM) = J.parent, J.child
        joints[name] = {
            "name": name,
            "parent_translation": X_PF[:3, 3] + const,
            "parent_rotated": not np.array_equal(X_PF[:3, :3], np.eye(3)),
            "child_rotated": not np.array_equal(X_CM[:3, :3], np.eye(3)),
            "child_translation": X_CM[:3, 3].copy(),
            "rotation_axis": rot1.axis.copy(),
            "rotation_coordinate": rot1.coord or "",
            "translation_functions": [f if callable(f) else None for f in trans],
        }
    return joints


def _warn_if_asymmetric(osim_path, joints: dict, parsed: dict) -> None:
    """PHAK mirrors the right leg; warn when the model's left leg is not that mirror image."""
    try:
        left = _read_osim_joints(osim_path, tuple(n[:-1] + "l" for n in _NEEDED_JOINTS), parsed)
    except InputFileError:
        warnings.warn(f"{osim_path}: no left-leg joints found; PHAK uses the mirrored right leg", stacklevel=3)
        return
    for n in _NEEDED_JOINTS:
        r, l = joints[n], left[n[:-1] + "l"]
        dp = np.max(np.abs(MIRROR @ r["parent_translation"] - l["parent_translation"]))
        du = np.max(np.abs(-(MIRROR @ r["rotation_axis"]) - l["rotation_axis"]))
        if dp > 1e-9 or du > 1e-9:
            warnings.warn(
                f"{osim_path}: joint {n[:-1]}l is not the mirror image of {n} (offset differs by {dp:.2g} m, "
                f"axis by {du:.2g}); PHAK uses the mirrored right leg for both sides",
                stacklevel=3,
            )


def segment_lengths_from_osim(osim_path: str | os.PathLike) -> SegmentLengths:
    """The document's ``l1 … l4`` from the joint locations of a gait2392 ``.osim`` (right side).

    - ``l1`` pelvis half-width: the hip centre's lateral (``z``) offset in the pelvis;
    - ``l2`` femur: distance hip centre → knee centre at knee angle 0 (gait2392's knee
      translation splines evaluated at 0);
    - ``l3`` tibia: distance knee centre → ankle centre (the ``tibia_r`` offset of ``ankle_r``);
    - ``l4`` foot: distance ankle centre → MTP centre (``subtalar_r`` + ``mtp_r`` offsets) with the
      subtalar and MTP angles at 0.

    Parameters
    ----------
    osim_path : str or path-like

    Returns
    -------
    SegmentLengths
        m, ``source`` = the path.

    Raises
    ------
    gaitopt.errors.InputFileError
        When the file or one of those joints is missing.
    """
    return PhakGeometry.gait2392(osim_path).lengths()


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class PhakPositions:
    """PHAK points per sample, frame D = OpenSim ground axes (x forward, y up, z right), m.

    Attributes
    ----------
    p_OJ_r, p_OJ_l : numpy.ndarray, shape (T, 5, 3)
        Right / left ``pelvis, hip, knee, ankle, toe`` (:data:`PHAK_POINTS`), from the pelvis origin.
    """

    p_OJ_r: np.ndarray
    p_OJ_l: np.ndarray

    def __post_init__(self):
        for f in ("p_OJ_r", "p_OJ_l"):
            a = np.asarray(getattr(self, f), dtype=float)
            if a.ndim != 3 or a.shape[1:] != (len(PHAK_POINTS), 3):
                raise ValueError(f"PhakPositions.{f} must have shape (T, 5, 3), got {a.shape}")
            object.__setattr__(self, f, a)
        if self.p_OJ_r.shape != self.p_OJ_l.shape:
            raise ValueError("PhakPositions: right and left arrays differ in shape")

    @property
    def n_samples(self) -> int:
        """Number of samples T."""
        return self.p_OJ_r.shape[0]

    def point(self, side: str, name: str) -> np.ndarray:
        """One point's trajectory, shape (T, 3), m, frame D.

        Parameters
        ----------
        side : {"r", "l"}
        name : one of :data:`PHAK_POINTS`

        Returns
        -------
        numpy.ndarray, shape (T, 3)
        """
        if side not in ("r", "l"):
            raise ValueError(f"side must be 'r' or 'l', got {side!r}")
        if name not in PHAK_POINTS:
            raise ValueError(f"point must be one of {PHAK_POINTS}, got {name!r}")
        arr = self.p_OJ_r if side == "r" else self.p_OJ_l
        return arr[:, PHAK_POINTS.index(name)]

    @property
    def p_OJ(self) -> np.ndarray:
        """Both sides, shape (T, 2, 5, 3) (axis 1: right, left), frame D/O, m."""
        return np.stack([self.p_OJ_r, self.p_OJ_l], axis=1)

    @property
    def p_WJ(self) -> np.ndarray:
        """Both sides in the gaitopt world axes W (Z up), shape (T, 2, 5, 3), m."""
        return apply_rotation(R_WO, self.p_OJ)


@dataclass(frozen=True)
class PhakDistances:
    """Right–left Euclidean distances per sample (eq. 18–20, plus the hips), m.

    Attributes
    ----------
    hip, knee, ankle, toe : numpy.ndarray, shape (T,)
        ``|OΣ1R − OΣ1L|`` (constant for a rigid pelvis), eq. (18) knees, eq. (19) ankles,
        eq. (20) toes.
    """

    hip: np.ndarray
    knee: np.ndarray
    ankle: np.ndarray
    toe: np.ndarray


def phak_distances(positions: PhakPositions) -> PhakDistances:
    """Right–left distances of hips, knees (eq. 18), ankles (eq. 19) and toes (eq. 20).

    Parameters
    ----------
    positions : PhakPositions

    Returns
    -------
    PhakDistances
        Each field shape (T,), m, ≥ 0.
    """
    d = np.sqrt(np.sum((positions.p_OJ_r - positions.p_OJ_l) ** 2, axis=-1))  # (T, 5)
    return PhakDistances(hip=d[:, 1], knee=d[:, 2], ankle=d[:, 3], toe=d[:, 4])


# ----------------------------------------------------------------------------- angles
def _check_angles(angles) -> np.ndarray:
    a = np.asarray(angles, dtype=float)
    a = np.atleast_2d(a)
    if a.ndim != 2 or a.shape[1] != len(PHAK_COORDINATES):
        raise ValueError(f"PHAK angles must have shape (T, 8) in the order {PHAK_COORDINATES}, got {np.shape(angles)}")
    return a


def phak_angles_from_storage(storage) -> np.ndarray:
    """The 8 PHAK angles from an OpenSim motion table, in :data:`PHAK_COORDINATES` order.

    Parameters
    ----------
    storage : gaitopt.io.opensim.Storage
        A table with gait2392 coordinate columns (``.labels``, ``.data``, ``.in_degrees``).

    Returns
    -------
    numpy.ndarray, shape (T, 8)
        Angles, rad (converted from degrees when the file says ``inDegrees=yes``).

    Raises
    ------
    gaitopt.errors.MissingDataError
        When a needed column is missing (the message names it and the table).
    """
    labels = tuple(storage.labels)
    missing = [c for c in PHAK_COORDINATES if c not in labels]
    if missing:
        raise MissingDataError(
            f"motion {getattr(storage, 'name', '')!r}: no column(s) {', '.join(missing)}; PHAK needs {', '.join(PHAK_COORDINATES)}"
        )
    a = np.stack([storage.data[:, labels.index(c)] for c in PHAK_COORDINATES], axis=1).astype(float)
    return np.deg2rad(a) if storage.in_degrees else a


def mirror_angles(angles: np.ndarray) -> np.ndarray:
    """Angles of the mirror-image posture: pelvis rotation and list negated, sides swapped.

    Parameters
    ----------
    angles : numpy.ndarray, shape (T, 8)
        :data:`PHAK_COORDINATES` order, rad.

    Returns
    -------
    numpy.ndarray, shape (T, 8)
        With these, the left positions are ``M`` × the right positions of ``angles`` and vice versa.
    """
    a = _check_angles(angles)
    out = np.empty_like(a)
    out[:, 0] = -a[:, 0]
    out[:, 1] = -a[:, 1]
    out[:, 2:5] = a[:, 5:8]
    out[:, 5:8] = a[:, 2:5]
    return out


# ----------------------------------------------------------------------------- quaternion FK
def _pelvis_quaternion(a: np.ndarray, pelvis_order: str) -> np.ndarray:
    Q_rot = qa.axis_angle(_Y, a[:, 0])  # q1, u1 = j
    Q_list = qa.axis_angle(_X, a[:, 1])  # q2, u2 = i
    if pelvis_order == "opensim":
        return qa.hamilton_product(Q_list, Q_rot)
    if pelvis_order == "document":
        return qa.hamilton_product(Q_rot, Q_list)
    raise ValueError(f"pelvis_order must be 'opensim' or 'document', got {pelvis_order!r}")


def _leg_quaternion(Q_P, hip, knee, ankle, g: PhakGeometry) -> np.ndarray:
    T = len(hip)
    out = np.zeros((T, 5, 3))
    out[:, 1] = qa.rotate(Q_P, g.p_PH)  # Q1Q2 OΣ1 (Q1Q2)‾
    Q = qa.hamilton_product(Q_P, qa.axis_angle(g.u_hip, hip))
    out[:, 2] = out[:, 1] + qa.rotate(Q, g.femur_vectors(knee))  # + Q1Q2Q3 OΣ2 (…)‾
    Q = qa.hamilton_product(Q, qa.axis_angle(g.u_knee, knee))
    out[:, 3] = out[:, 2] + qa.rotate(Q, g.p_TA)  # + Q1…Q4 OΣ3 (…)‾
    Q = qa.hamilton_product(Q, qa.axis_angle(g.u_ankle, ankle))
    out[:, 4] = out[:, 3] + qa.rotate(Q, g.p_AX)  # + Q1…Q5 OΣ4 (…)‾
    return out


def phak_quaternion(
    angles: np.ndarray,
    geometry: PhakGeometry | SegmentLengths | Sequence[float],
    *,
    pelvis_order: PelvisOrder = "opensim",
) -> PhakPositions:
    """PHAK forward kinematics by quaternions, eq. (16)–(17), vectorised over samples.

    Parameters
    ----------
    angles : numpy.ndarray, shape (T, 8)
        :data:`PHAK_COORDINATES` (gait2392 names and signs), rad.
    geometry : PhakGeometry, SegmentLengths or sequence of 4 float
        Right-leg geometry (the left one is its mirror image); lengths mean the document's straight
        geometry (:meth:`PhakGeometry.from_lengths`).
    pelvis_order : {"opensim", "document"}, default "opensim"
        ``"opensim"``: ``Q_list Q_rot`` (gait2392's body-fixed sequence with tilt = 0);
        ``"document"``: ``Q_rot Q_list`` as eq. (16) prints ``Q1 Q2``. See the module docstring.

    Returns
    -------
    PhakPositions
        Frame D (x forward, y up, z right), m.
    """
    a = _check_angles(angles)
    g = geometry if isinstance(geometry, PhakGeometry) else PhakGeometry.from_lengths(geometry)
    Q_P = _pelvis_quaternion(a, pelvis_order)
    right = _leg_quaternion(Q_P, a[:, 2], a[:, 3], a[:, 4], g)
    left = _leg_quaternion(Q_P, a[:, 5], a[:, 6], a[:, 7], g.mirrored())
    return PhakPositions(right, left)


# ----------------------------------------------------------------------------- D-H
def phak_dh_tables(lengths: SegmentLengths | Sequence[float], *, pelvis_order: PelvisOrder = "opensim") -> dict:
    """Denavit–Hartenberg tables of both PHAK legs (document geometry).

    Standard D-H (``Rot_z θ · Trans_z d · Trans_x a · Rot_x α``), five joints per leg: the two pelvis
    joints, then Table 2 of the HAK chain with ``d3 = ±l1`` (the hip offset lies along the hip axis).

    ``pelvis_order="opensim"``: ``θ = (list + π/2, rotation + π/2, hip − π/2, knee, ankle + π/2)``,
    ``α = (π/2, π/2, 0, 0, 0)``, base frame axes ``(x0, y0, z0) = (y, z, x)`` of D.
    ``pelvis_order="document"``: ``θ = (rotation, list − π/2, hip + π, knee, ankle + π/2)``,
    ``α = (−π/2, −π/2, 0, 0, 0)``, base axes ``(z, x, y)``. In both, ``a = (0, 0, l2, l3, l4)``.

    Parameters
    ----------
    lengths : SegmentLengths or sequence of 4 float
    pelvis_order : {"opensim", "document"}

    Returns
    -------
    dict
        ``base`` (4, 4); ``columns`` (5,) indices into the 8 angles for each joint per side (key
        ``"r"``/``"l"``); ``theta_offset``, ``a``, ``alpha`` (5,); ``d`` per side (5,); units m/rad.
    """
    if not isinstance(lengths, SegmentLengths):
        lengths = SegmentLengths(*np.asarray(lengths, dtype=float).reshape(4))
    l1, l2, l3, l4 = lengths.as_array()
    base = np.eye(4)
    if pelvis_order == "opensim":
        base[:3, :3] = np.column_stack([_Y, _Z, _X])
        theta_offset = np.array([np.pi / 2, np.pi / 2, -np.pi / 2, 0.0, np.pi / 2])
        alpha = np.array([np.pi / 2, np.pi / 2, 0.0, 0.0, 0.0])
        pelvis_cols = [1, 0]
    elif pelvis_order == "document":
        base[:3, :3] = np.column_stack([_Z, _X, _Y])
        theta_offset = np.array([0.0, -np.pi / 2, np.pi, 0.0, np.pi / 2])
        alpha = np.array([-np.pi / 2, -np.pi / 2, 0.0, 0.0, 0.0])
        pelvis_cols = [0, 1]
    else:
        raise ValueError(f"pelvis_order must be 'opensim' or 'document', got {pelvis_order!r}")
    return {
        "base": base,
        "columns": {"r": np.array(pelvis_cols + [2, 3, 4]), "l": np.array(pelvis_cols + [5, 6, 7])},
        "theta_offset": theta_offset,
        "a": np.array([0.0, 0.0, l2, l3, l4]),
        "alpha": alpha,
        "d": {"r": np.array([0.0, 0.0, l1, 0.0, 0.0]), "l": np.array([0.0, 0.0, -l1, 0.0, 0.0])},
    }


def phak_denavit_hartenberg(
    angles: np.ndarray,
    lengths: SegmentLengths | Sequence[float] | PhakGeometry,
    *,
    pelvis_order: PelvisOrder = "opensim",
) -> PhakPositions:
    """PHAK forward kinematics by products of D-H homogeneous matrices (document geometry).

    Parameters
    ----------
    angles : numpy.ndarray, shape (T, 8)
        :data:`PHAK_COORDINATES`, rad.
    lengths : SegmentLengths, sequence of 4 float, or a straight PhakGeometry
    pelvis_order : {"opensim", "document"}, default "opensim"

    Returns
    -------
    PhakPositions
        Frame D, m. The hip is ``H_0^2 · (0, 0, d3, 1)``; knee, ankle, toe are D-H frame 3–5 origins.

    Raises
    ------
    ValueError
        For a geometry that is not the document's straight one (use :func:`phak_quaternion`).
    """
    if isinstance(lengths, PhakGeometry):
        if not lengths.is_straight:
            raise ValueError("phak_denavit_hartenberg needs the document's straight geometry; use phak_quaternion")
        lengths = lengths.lengths()
    a = _check_angles(angles)
    tab = phak_dh_tables(lengths, pelvis_order=pelvis_order)
    sides = []
    for s in ("r", "l"):
        th = a[:, tab["columns"][s]] + tab["theta_offset"]
        H = dh_chain(th, tab["d"][s], tab["a"], tab["alpha"], base=tab["base"])
        pts = np.zeros((len(a), 5, 3))
        pts[:, 0] = H[:, 2, :3, 3]
        pts[:, 1] = H[:, 2, :3, 3] + H[:, 2, :3, 2] * tab["d"][s][2]
        pts[:, 2:] = H[:, 3:, :3, 3]
        sides.append(pts)
    return PhakPositions(*sides)


# ----------------------------------------------------------------------------- Drake model
_PELVIS_JOINTS = {"rotation": ("pelvis_rotation", _Y), "list": ("pelvis_list", _X)}


def phak_sdf(geometry: PhakGeometry | SegmentLengths | Sequence[float], *, pelvis_order: PelvisOrder = "opensim") -> str:
    """SDFormat text of the 8-DoF PHAK chain as Drake revolute joints, in world axes W (Z up).

    The model is kinematic: every link has a nominal 1 kg point-like inertia. Joint names are
    :data:`PHAK_COORDINATES`; bodies ``pelvis``, ``femur_r``, ``tibia_r``, ``foot_r`` (and ``_l``),
    with frames ``toe_r``/``toe_l``; the pelvis origin is the world origin.

    Parameters
    ----------
    geometry : PhakGeometry (fixed knee offset), SegmentLengths or sequence of 4 float
    pelvis_order : {"opensim", "document"}, default "opensim"

    Returns
    -------
    str
        SDFormat 1.9 XML.

    Raises
    ------
    gaitopt.errors.ModelError
        For a geometry whose knee offset depends on the knee angle (not a revolute chain).
    """
    g = geometry if isinstance(geometry, PhakGeometry) else PhakGeometry.from_lengths(geometry)
    if g.knee_translation is not None:
        raise ModelError(f"PHAK geometry {g.name!r} has a knee translation coupled to the knee angle; an SDF revolute chain cannot carry it")
    if pelvis_order not in ("opensim", "document"):
        raise ValueError(f"pelvis_order must be 'opensim' or 'document', got {pelvis_order!r}")

    def v(x):
        return format_vector(R_WO @ np.asarray(x, float))  # fixed digits, exact zeros (gaitopt.numfmt)

    def link(name, p_O):
        return (
            f'    <link name="{name}">\n      <pose>{v(p_O)} 0 0 0</pose>\n'
            "      <inertial><mass>1.0</mass><inertia><ixx>1e-3</ixx><iyy>1e-3</iyy><izz>1e-3</izz>"
            "<ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>\n    </link>\n"
        )

    def joint(name, parent, child, u_O):
        return (
            f'    <joint name="{name}" type="revolute">\n      <parent>{parent}</parent><child>{child}</child>\n'
            f'      <axis><xyz expressed_in="__model__">{v(u_O)}</xyz>'
            "<limit><lower>-1e6</lower><upper>1e6</upper></limit></axis>\n    </joint>\n"
        )

    first, second = ("list", "rotation") if pelvis_order == "opensim" else ("rotation", "list")
    j1, u1 = _PELVIS_JOINTS[first]
    j2, u2 = _PELVIS_JOINTS[second]
    parts = [
        '<?xml version="1.0"?>\n<!-- Generated by gaitopt.baseline.phak.phak_sdf: the 8-DoF PHAK chain of '
        "González-Islas et al. (2020),\n"
        f"     geometry {g.name!r} from {Path(g.source).name!r}, pelvis_order={pelvis_order!r}; world axes W (x forward, y left, z up). -->\n",
        '<sdf version="1.9">\n  <model name="phak8">\n',
        link(f"pelvis_{first}_link", np.zeros(3)),
        joint(j1, "world", f"pelvis_{first}_link", u1),
        link("pelvis", np.zeros(3)),
        joint(j2, f"pelvis_{first}_link", "pelvis", u2),
    ]
    for side, gs in (("r", g), ("l", g.mirrored())):
        p_hip = gs.p_PH
        p_knee = p_hip + gs.p_FK
        p_ankle = p_knee + gs.p_TA
        parts += [
            link(f"femur_{side}", p_hip),
            joint(f"hip_flexion_{side}", "pelvis", f"femur_{side}", gs.u_hip),
            link(f"tibia_{side}", p_knee),
            joint(f"knee_angle_{side}", f"femur_{side}", f"tibia_{side}", gs.u_knee),
            link(f"foot_{side}", p_ankle),
            joint(f"ankle_angle_{side}", f"tibia_{side}", f"foot_{side}", gs.u_ankle),
            f'    <frame name="toe_{side}" attached_to="foot_{side}"><pose relative_to="foot_{side}">{v(gs.p_AX)} 0 0 0</pose></frame>\n',
        ]
    parts.append("  </model>\n</sdf>\n")
    return "".join(parts)


def write_phak_sdf(
    path: str | os.PathLike,
    geometry: PhakGeometry | SegmentLengths | Sequence[float],
    *,
    pelvis_order: PelvisOrder = "opensim",
) -> Path:
    """Write :func:`phak_sdf` to ``path`` atomically (temporary file, then rename).

    Parameters
    ----------
    path : str or path-like
    geometry : PhakGeometry, SegmentLengths or sequence of 4 float
    pelvis_order : {"opensim", "document"}, default "opensim"

    Returns
    -------
    pathlib.Path
    """
    path = Path(path)
    text = phak_sdf(geometry, pelvis_order=pelvis_order)
    return atomic_write_text(path, text, create_parents=True)


class PhakDrakeModel:
    """The PHAK SDF loaded in a Drake ``MultibodyPlant``, with a per-sample forward-kinematics loop.

    Parameters
    ----------
    sdf : str or path-like
        A file written by :func:`write_phak_sdf` (or SDF text when ``is_text=True``).
    is_text : bool, default False
    """

    _BODIES = {"hip": "femur", "knee": "tibia", "ankle": "foot"}

    def __init__(self, sdf, *, is_text: bool = False):
        from pydrake.multibody.parsing import Parser
        from pydrake.multibody.plant import MultibodyPlant

        plant = MultibodyPlant(time_step=0.0)
        parser = Parser(plant)
        if is_text:
            parser.AddModelsFromString(str(sdf), "sdf")
        else:
            parser.AddModels(str(sdf))
        plant.Finalize()
        self.plant = plant
        self.context = plant.CreateDefaultContext()
        self._q_index = np.array([plant.GetJointByName(n).position_start() for n in PHAK_COORDINATES], dtype=int)
        if plant.num_positions() != len(PHAK_COORDINATES):
            raise ModelError(f"{sdf if not is_text else 'SDF text'}: expected 8 positions, found {plant.num_positions()}")
        self._frames = {}
        for s in ("r", "l"):
            self._frames[s] = [plant.GetBodyByName("pelvis").body_frame()] + [
                plant.GetBodyByName(f"{self._BODIES[p]}_{s}").body_frame() for p in ("hip", "knee", "ankle")
            ] + [plant.GetFrameByName(f"toe_{s}")]

    def positions(self, angles: np.ndarray) -> PhakPositions:
        """Drake forward kinematics, one ``SetPositions`` + frame poses per sample.

        Parameters
        ----------
        angles : numpy.ndarray, shape (T, 8)
            :data:`PHAK_COORDINATES`, rad.

        Returns
        -------
        PhakPositions
            Converted from W back to frame D/O (``R_OW``), m.
        """
        a = _check_angles(angles)
        plant, ctx = self.plant, self.context
        q = np.zeros(plant.num_positions())
        out = np.empty((len(a), 2, 5, 3))
        fr_r, fr_l = self._frames["r"], self._frames["l"]
        for t in range(len(a)):
            q[self._q_index] = a[t]
            plant.SetPositions(ctx, q)
            for k in range(5):
                out[t, 0, k] = fr_r[k].CalcPoseInWorld(ctx).translation()
                out[t, 1, k] = fr_l[k].CalcPoseInWorld(ctx).translation()
        out = apply_rotation(R_WO.T, out)
        return PhakPositions(out[:, 0], out[:, 1])
