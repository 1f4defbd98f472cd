"""The shipped humanoid: a gait2392-topology Drake model with de Leva (1996) segment parameters.

``python -m gaitopt.model.humanoid --write`` regenerates ``models/humanoid.sdf`` (male) and
``models/humanoid_female.sdf`` from this module; ``--check`` fails when they are out of date.

Model
-----
Topology, coordinate names, sign conventions, joint axes, joint locations and body frames are
those of OpenSim's gait2392 generic model (Delp et al. 1990; Anderson & Pandy 1999; as
distributed in opensim-models), so that angles and moments line up with OpenSim results:

- 12 bodies ``pelvis, femur_r, tibia_r, talus_r, calcn_r, toes_r, femur_l, tibia_l, talus_l,
  calcn_l, toes_l, torso``; body frames Y up, X forward, Z to the right, origins at the
  proximal joint centre (OpenSim's frames); the left side is the mirror image (``z -> -z``).
- 23 coordinates in OpenSim's order, each carried by one single-DoF Drake joint of the same
  name (massless intermediate links ``<joint>_link`` chain the multi-DoF joints).  The root: a
  link ``ground`` welded to the world at ``gaitopt.frames.R_WO`` (OpenSim's Y-up ground in the
  Z-up world), then ``pelvis_tx, pelvis_ty, pelvis_tz`` prismatic along ground X, Y, Z, then
  ``pelvis_tilt`` (Z), ``pelvis_list`` (X), ``pelvis_rotation`` (Y) as body-fixed rotations,
  exactly OpenSim's ``ground_pelvis`` CustomJoint (translations in the parent, then the
  rotations; checked against OpenSim 4.6).  Hips and the lumbar joint are Z-X-Y body-fixed
  (flexion, adduction, rotation / extension, bending, rotation); ankle, subtalar and
  metatarsophalangeal joints use gait2392's oblique axes.
- The knee is a **plain revolute joint** about the femur's Z axis, located where gait2392's knee
  translation splines put the tibia at full extension (-4.50 mm, -395.82 mm in the femur frame).  gait2392's tibia
  slides by about 2.6 cm over the knee's range; the shipped model does not (a model from an
  ``.osim`` file keeps the coupling).
- Joint limits are gait2392's coordinate ranges; the six pelvis coordinates are unbounded
  (they place the body in the lab; gait2392 does not clamp them either).
- Segment lengths and joint locations are gait2392's generic geometry scaled uniformly by
  ``height / 1.6885 m`` (1.6885 m is the height of gait2392's ``Top.Head`` marker above the
  floor at the default pose: the stature of the generic skeleton).  The sole is the floor of
  gait2392's default pose (pelvis 0.95 m above the floor at stature 1.6885 m), which puts the
  calcaneus origin 16.1 mm above the sole.
- Segment masses, centre-of-mass locations and inertias come from de Leva (1996) (see
  :mod:`gaitopt.model.anthropometry`): masses are table fractions of the body mass; each CoM
  lies on the model's segment axis (between the model's own endpoints: hip and knee centres,
  knee and ankle centres, heel and toe tip, omphalion and mid-hip) at the table's fraction;
  inertias are ``m (r L)²`` with the model's segment length L, about axes along and across the
  segment axis.  The pelvis is de Leva's lower trunk (omphalion taken at the lumbar joint,
  147.6 mm above the hip centres on the generic geometry against de Leva's 145.7 mm).  The torso
  lumps head, upper and middle trunk and both arms hanging at the sides (shoulder centres 40 mm
  below gait2392's acromion markers, ±170 mm from the midline), with de Leva's segment lengths
  scaled by stature and the vertex at the model's height.  The foot (talus + calcaneus + toes)
  has de Leva's foot mass, CoM and inertia at the default pose; the talus and toes take
  gait2392's share of its mass (6.4 % and 13.8 %; talus radius of gyration 20 mm, toes the
  inertia of a 70 x 20 x 90 mm box) and the calcaneus the rest.
- Named SDF frames: ``contact__<side>__<point>`` on the sole (``heel_medial``,
  ``heel_lateral``, ``meta1``, ``meta5`` on ``calcn_*``, ``toe`` on ``toes_*``, all at floor
  level at the default pose) and ``marker__<set>__<label>`` for every marker of
  :mod:`gaitopt.model.markersets`.

Gravity is not part of an SDF ``<model>``; :func:`load_shipped` sets the plant's gravity to
``gaitopt.frames.GRAVITY_W`` = (0, 0, -9.80665) m/s².
"""

from __future__ import annotations

import argparse
import logging
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from gaitopt._shipped import SHIPPED_NAMES, VARIANTS
from gaitopt.errors import ModelError
from gaitopt.frames import GRAVITY_W, R_WO
from gaitopt.io.files import atomic_write_text
from gaitopt.model import anthropometry, markersets
from gaitopt.model.model import ContactSpec, Coordinate, MarkerSpec, Model
from gaitopt.numfmt import format_number, format_vector, same_numbers, snap_zeros

__all__ = [
    "SHIPPED_NAMES",
    "VARIANTS",
    "GENERIC_STATURE_M",
    "COORDINATE_NAMES",
    "FLOATING_COORDINATES",
    "BODY_NAMES",
    "CONTACT_POINTS",
    "generate_sdf",
    "shipped_path",
    "load_shipped",
    "write_models",
]

_log = logging.getLogger(__name__)

# ------------------------------------------------------------------ gait2392 generic geometry
# Body origin offsets in the parent body frame at zero coordinates (right side), metres,
# from gait2392_generic.osim (opensim-models, Pipelines/Gait2392_Simbody).
_HIP_R = np.array([-0.0707, -0.0661, 0.0835])  # femur_r in pelvis
_KNEE_R = np.array([-0.00449986, -0.3958207, 0.0])  # tibia_r in femur_r: gait2392's knee splines at 0 rad (OpenSim 4.6)
_ANKLE_R = np.array([0.0, -0.43, 0.0])  # talus_r in tibia_r
_SUBTALAR_R = np.array([-0.04877, -0.04195, 0.00792])  # calcn_r in talus_r
_MTP_R = np.array([0.1788, -0.002, 0.00108])  # toes_r in calcn_r
_LUMBAR = np.array([-0.1007, 0.0815, 0.0])  # torso in pelvis
_PELVIS_TY_GENERIC = 0.95  # gait2392 default pelvis height: feet on the floor
_TOP_HEAD_Y = 0.657  # gait2392 Top.Head marker, torso frame

GENERIC_STATURE_M = _PELVIS_TY_GENERIC + _LUMBAR[1] + _TOP_HEAD_Y
"""Stature of the generic gait2392 skeleton (floor to Top.Head at the default pose), m."""

# Joint axes (right side) in the joint frame (aligned with the parent body frame at zero).
_AX = {
    "x": (1.0, 0.0, 0.0),
    "y": (0.0, 1.0, 0.0),
    "z": (0.0, 0.0, 1.0),
    "ankle": (-0.10501355, -0.17402245, 0.97912632),
    "subtalar": (0.78717961, 0.60474746, -0.12094949),
    "mtp": (-0.5809544, 0.0, 0.81393611),
}
_DEG120 = 2.0943951
_DEG90 = 1.57079633
_DEG10 = 0.17453293

# Sole landmarks on the generic geometry (right side); the sole plane in the calcn frame.
_SOLE_Y = -(_PELVIS_TY_GENERIC + _HIP_R[1] + _KNEE_R[1] + _ANKLE_R[1] + _SUBTALAR_R[1])
_CONTACTS_R = (  # (name, body, p) with p on the generic geometry
    ("heel_medial", "calcn", (0.015, _SOLE_Y, -0.020)),
    ("heel_lateral", "calcn", (0.015, _SOLE_Y, 0.020)),
    ("meta1", "calcn", (0.180, _SOLE_Y, -0.030)),
    ("meta5", "calcn", (0.150, _SOLE_Y, 0.032)),
    ("toe", "toes", (0.055, _SOLE_Y - _MTP_R[1], -0.020)),
)
_HEEL_R = np.array([-0.010, _SOLE_Y + 0.026, 0.0])  # de Leva HEEL (pternion), calcn frame
_TTIP_R = np.array([0.240, _SOLE_Y + 0.013, -0.005])  # de Leva TTIP (acropodion), calcn frame at mtp = 0
_TALUS_SHARE, _TOES_SHARE = 0.1 / 1.5666, 0.2166 / 1.5666  # gait2392 talus, toes share of its foot mass
_TALUS_RGYR = 0.02  # talus radius of gyration (generic), m
_TOES_COM = np.array([0.0346, 0.006, -0.0175])  # gait2392 toes_r CoM
# Toes radii of gyration: uniform box 70 mm long (x), 20 mm high (y), 90 mm wide (z) on the generic
# geometry (gait2392's own toes inertia sits on the triangle-inequality boundary).
_TOES_BOX = np.array([0.070, 0.020, 0.090])
_TOES_RGYR = np.sqrt((np.sum(_TOES_BOX**2) - _TOES_BOX**2) / 12.0)
# Torso layout (torso frame, generic): segment line, shoulder centres.
_SPINE_X = -0.03  # gait2392 torso CoM x
_SJC_R = np.array([-0.03, 0.40, 0.17])

BODY_NAMES = ("pelvis", "femur_r", "tibia_r", "talus_r", "calcn_r", "toes_r", "femur_l", "tibia_l", "talus_l", "calcn_l", "toes_l", "torso")
"""The 12 anatomical bodies (gait2392's)."""

COORDINATE_NAMES = (
    "pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx", "pelvis_ty", "pelvis_tz",
    "hip_flexion_r", "hip_adduction_r", "hip_rotation_r", "knee_angle_r", "ankle_angle_r", "subtalar_angle_r", "mtp_angle_r",
    "hip_flexion_l", "hip_adduction_l", "hip_rotation_l", "knee_angle_l", "ankle_angle_l", "subtalar_angle_l", "mtp_angle_l",
    "lumbar_extension", "lumbar_bending", "lumbar_rotation",
)  # fmt: skip
"""Coordinates in OpenSim gait2392's order."""

FLOATING_COORDINATES = COORDINATE_NAMES[:6]
"""The six ``ground_pelvis`` coordinates, whose generalized forces are the residuals."""

CONTACT_POINTS = tuple(n for n, _, _ in _CONTACTS_R)
"""Sole contact points per foot; frame names are ``contact__<r|l>__<point>``."""

# VARIANTS: shipped variants and their default subject (height m, mass kg, de Leva table); SHIPPED_NAMES: the names
# load_shipped accepts. Defined in the standard-library-only gaitopt._shipped (gaitopt batch's parent reads them
# without loading numpy and Drake).

_MODELS_DIR = Path(__file__).resolve().parents[2] / "models"


def _mirror_p(p, side):
    p = np.asarray(p, dtype=float)
    return p if side == "r" else p * np.array([1.0, 1.0, -1.0])


def _mirror_axis(a, side):
    a = np.asarray(a, dtype=float)
    return a if side == "r" else a * np.array([-1.0, -1.0, 1.0])


def _mirror_I(I, side):
    D = np.diag([1.0, 1.0, -1.0]) if side == "l" else np.eye(3)
    return D @ I @ D


def _shift(m, c):
    """Inertia of a point mass m at c about the origin: m (|c|² E − c cᵀ)."""
    c = np.asarray(c, dtype=float)
    return m * (c @ c * np.eye(3) - np.outer(c, c))


@dataclass(frozen=True)
class _Segment:
    """A de Leva segment placed in a body frame."""

    mass: float
    com: np.ndarray  # (3,) in the body frame
    inertia: np.ndarray  # (3, 3) about com, body axes


def _segment(params, mass, origin, other):
    origin, other = np.asarray(origin, float), np.asarray(other, float)
    d = other - origin
    L = float(np.linalg.norm(d))
    y = d / L
    z = np.array([0.0, 0.0, 1.0]) - y[2] * y
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    R = np.column_stack([x, y, z])
    I = R @ np.diag(anthropometry.principal_inertia(params, mass, L)) @ R.T
    return _Segment(mass, origin + params.com_fraction * d, I)


def _combine(segments):
    m = sum(s.mass for s in segments)
    c = sum(s.mass * s.com for s in segments) / m
    I = sum(s.inertia + _shift(s.mass, s.com - c) for s in segments)
    return _Segment(m, c, I)


def _subtract(total, parts):
    """Remaining segment so that ``combine([rest] + parts) == total``."""
    m = total.mass - sum(p.mass for p in parts)
    c = (total.mass * total.com - sum(p.mass * p.com for p in parts)) / m
    I_O = total.inertia + _shift(total.mass, total.com) - sum(p.inertia + _shift(p.mass, p.com) for p in parts)
    return _Segment(m, c, I_O - _shift(m, c))


def _mass_properties(height_m, mass_kg, sex):
    """``body -> _Segment`` (right-side bodies; left by mirroring) on the scaled model."""
    s = height_m / GENERIC_STATURE_M
    table = anthropometry.de_leva(sex)
    frac = anthropometry.mass_fractions(sex)
    ref = anthropometry.REFERENCE_SUBJECT[sex]
    k = height_m / ref["stature_m"]  # de Leva lengths scale with stature
    M = mass_kg
    out = {}
    # Pelvis = lower trunk: omphalion at the lumbar joint, mid-hip between the hip centres.
    midh = _HIP_R * np.array([1.0, 1.0, 0.0]) * s
    out["pelvis"] = _segment(table["lower_trunk"], frac["lower_trunk"] * M, _LUMBAR * s, midh)
    out["femur"] = _segment(table["thigh"], frac["thigh"] * M, np.zeros(3), _KNEE_R * s)
    out["tibia"] = _segment(table["shank"], frac["shank"] * M, np.zeros(3), _ANKLE_R * s)
    # Foot in the calcn frame, split into talus, toes and calcaneus.
    foot = _segment(table["foot"], frac["foot"] * M, _HEEL_R * s, _TTIP_R * s)
    m_ta, m_to = _TALUS_SHARE * foot.mass, _TOES_SHARE * foot.mass
    talus_in_calcn = _Segment(m_ta, -_SUBTALAR_R * s, m_ta * (_TALUS_RGYR * s) ** 2 * np.eye(3))
    toes_in_calcn = _Segment(m_to, (_MTP_R + _TOES_COM) * s, m_to * np.diag((_TOES_RGYR * s) ** 2))
    calcn = _subtract(foot, [talus_in_calcn, toes_in_calcn])
    if np.linalg.eigvalsh(calcn.inertia).min() <= 0:
        raise ModelError("humanoid generator: calcaneus inertia is not positive definite after the foot split")
    out["calcn"] = calcn
    out["talus"] = _Segment(m_ta, np.zeros(3), talus_in_calcn.inertia)
    out["toes"] = _Segment(m_to, _TOES_COM * s, toes_in_calcn.inertia)
    # Torso: head, upper and middle trunk along a vertical line, arms hanging at the sides.
    x0 = _SPINE_X * s
    omph = np.array([x0, 0.0, 0.0])
    xyph = omph + [0.0, table["middle_trunk"].length_mm / 1000 * k, 0.0]
    supr = xyph + [0.0, table["upper_trunk"].length_mm / 1000 * k, 0.0]
    vert = np.array([x0, _TOP_HEAD_Y * s, 0.0])
    midg = vert - [0.0, table["head"].length_mm / 1000 * k, 0.0]
    if midg[1] <= supr[1]:
        raise ModelError(f"humanoid generator: de Leva trunk and head lengths do not fit between the lumbar joint and the vertex ({sex})")
    parts = [
        _segment(table["head"], frac["head"] * M, vert, midg),
        _segment(table["upper_trunk"], frac["upper_trunk"] * M, supr, xyph),
        _segment(table["middle_trunk"], frac["middle_trunk"] * M, xyph, omph),
    ]
    for side in ("r", "l"):
        sjc = _mirror_p(_SJC_R * s, side)
        ejc = sjc - [0.0, table["upper_arm"].length_mm / 1000 * k, 0.0]
        wjc = ejc - [0.0, table["forearm"].length_mm / 1000 * k, 0.0]
        met3 = wjc - [0.0, table["hand"].length_mm / 1000 * k, 0.0]
        parts += [
            _segment(table["upper_arm"], frac["upper_arm"] * M, sjc, ejc),
            _segment(table["forearm"], frac["forearm"] * M, ejc, wjc),
            _segment(table["hand"], frac["hand"] * M, wjc, met3),
        ]
    out["torso"] = _combine(parts)
    return out


# ------------------------------------------------------------------------------ SDF writing
def _f(v) -> str:
    return format_number(v)  # fixed significant digits: the same text on every CPU (see gaitopt.numfmt)


def _vec(v) -> str:
    return format_vector(v)  # components that are rounding noise beside the largest one written as 0


def _link(lines, name, parent, p_PL, seg=None, comment=None):
    if comment:
        lines.append(f"    <!-- {comment} -->")
    lines.append(f'    <link name="{name}">')
    lines.append(f'      <pose relative_to="{parent}">{_vec(p_PL)} 0 0 0</pose>')
    if seg is None:
        lines.append("      <inertial><mass>0</mass><inertia><ixx>0</ixx><iyy>0</iyy><izz>0</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>")
    else:
        I = snap_zeros(seg.inertia)  # R @ diag @ R.T leaves ~1e-33 off-diagonals that are 0 by construction
        lines.append("      <inertial>")
        lines.append(f"        <pose>{_vec(seg.com)} 0 0 0</pose>")
        lines.append(f"        <mass>{_f(seg.mass)}</mass>")
        lines.append(
            f"        <inertia><ixx>{_f(I[0, 0])}</ixx><iyy>{_f(I[1, 1])}</iyy><izz>{_f(I[2, 2])}</izz>"
            f"<ixy>{_f(I[0, 1])}</ixy><ixz>{_f(I[0, 2])}</ixz><iyz>{_f(I[1, 2])}</iyz></inertia>"
        )
        lines.append("      </inertial>")
    lines.append("    </link>")


def _joint(lines, name, kind, parent, child, axis, lower=None, upper=None):
    lines.append(f'    <joint name="{name}" type="{kind}">')
    lines.append(f"      <parent>{parent}</parent><child>{child}</child>")
    lim = "" if lower is None else f"<lower>{_f(lower)}</lower><upper>{_f(upper)}</upper>"
    lines.append(f"      <axis><xyz>{_vec(axis)}</xyz><limit>{lim}<effort>0</effort></limit></axis>")
    lines.append("    </joint>")


def _chain(lines, parent, child, p_PC, joints, seg, comment):
    """Single-DoF joints (name, kind, axis, lower, upper) from parent to child through massless links."""
    links = [f"{j[0]}_link" for j in joints[:-1]] + [child]
    prev, p = parent, p_PC
    for (jname, kind, axis, lo, hi), link in zip(joints, links):
        is_child = link == child
        _link(lines, link, prev, p, seg if is_child else None, comment if is_child else None)
        _joint(lines, jname, kind, prev, link, axis, lo, hi)
        prev, p = link, np.zeros(3)


def _coordinate_table():
    """``coordinate -> (kind, axis key or vector, lower, upper)`` for the right side and centre."""
    inf = None
    t = {
        "pelvis_tx": ("prismatic", "x", inf, inf),
        "pelvis_ty": ("prismatic", "y", inf, inf),
        "pelvis_tz": ("prismatic", "z", inf, inf),
        "pelvis_tilt": ("revolute", "z", inf, inf),
        "pelvis_list": ("revolute", "x", inf, inf),
        "pelvis_rotation": ("revolute", "y", inf, inf),
        "lumbar_extension": ("revolute", "z", -_DEG90, _DEG90),
        "lumbar_bending": ("revolute", "x", -_DEG90, _DEG90),
        "lumbar_rotation": ("revolute", "y", -_DEG90, _DEG90),
    }
    for side in ("r", "l"):
        t[f"hip_flexion_{side}"] = ("revolute", "z", -_DEG120, _DEG120)
        t[f"hip_adduction_{side}"] = ("revolute", "x", -_DEG120, _DEG120)
        t[f"hip_rotation_{side}"] = ("revolute", "y", -_DEG120, _DEG120)
        t[f"knee_angle_{side}"] = ("revolute", "z", -_DEG120, _DEG10)
        t[f"ankle_angle_{side}"] = ("revolute", "ankle", -_DEG90, _DEG90)
        t[f"subtalar_angle_{side}"] = ("revolute", "subtalar", -_DEG90, _DEG90)
        t[f"mtp_angle_{side}"] = ("revolute", "mtp", -_DEG90, _DEG90)
    return t


def _joint_rows(coords, side=None):
    t = _coordinate_table()
    rows = []
    for c in coords:
        kind, ax, lo, hi = t[c]
        axis = np.array(_AX[ax])
        if side is not None:
            axis = _mirror_axis(axis, side)
        rows.append((c, kind, axis, lo, hi))
    return rows


def _check_subject(height_m, mass_kg, sex):
    h, m = float(height_m), float(mass_kg)
    if not (np.isfinite(h) and 0.5 <= h <= 2.6):
        raise ModelError(f"humanoid: height {height_m!r} m is outside 0.5–2.6 m; give the subject's stature in metres")
    if not (np.isfinite(m) and 5.0 <= m <= 400.0):
        raise ModelError(f"humanoid: mass {mass_kg!r} kg is outside 5–400 kg; give the subject's body mass in kilograms")
    anthropometry.de_leva(sex)
    return h, m


def generate_sdf(*, height_m: float, mass_kg: float, sex: str = "male", name: str = "humanoid") -> str:
    """SDFormat text of the humanoid scaled to a subject.

    Parameters
    ----------
    height_m : float
        Stature, m (lengths scale with ``height_m / GENERIC_STATURE_M``).
    mass_kg : float
        Body mass, kg (segment masses are de Leva fractions of it).
    sex : {"male", "female"}
        Which de Leva table to use (default ``"male"``).
    name : str
        SDF model name (default ``"humanoid"``).

    Returns
    -------
    str
        A complete ``<sdf>`` document with one ``<model>``; deterministic for given inputs.

    Raises
    ------
    ModelError
        If height or mass is not plausible for a person.
    """
    h, M = _check_subject(height_m, mass_kg, sex)
    s = h / GENERIC_STATURE_M
    mp = _mass_properties(h, M, sex)
    L = []
    L.append('<?xml version="1.0"?>')
    L.append("<!--")
    L.append("  Generated by gaitopt.model.humanoid (python -m gaitopt.model.humanoid --write). Do not edit.")
    L.append(f"  Subject: height {_f(h)} m, mass {_f(M)} kg, segment parameters for {sex}s; length scale {_f(s)}")
    L.append(f"  (gait2392 generic stature {_f(GENERIC_STATURE_M)} m).")
    L.append("  Topology, coordinates, joint axes and locations, body frames and ranges: OpenSim gait2392")
    L.append("  (Delp SL et al. 1990, IEEE Trans Biomed Eng 37:757-767; Anderson FC & Pandy MG 1999,")
    L.append("  Comput Methods Biomech Biomed Engin 2:201-231; opensim-models gait2392_generic.osim),")
    L.append("  geometry scaled uniformly by height. Knee: plain revolute (no tibial translation coupling).")
    L.append(f"  Segment masses, CoM locations and inertias: {anthropometry.CITATION},")
    L.append("  applied to the model's own segment lengths; torso = head + trunk + arms (lumped).")
    L.append("  Frames contact__<side>__<point>: sole points (floor level at the default pose).")
    L.append("  Frames marker__<set>__<label>: marker sets of gaitopt.model.markersets.")
    L.append("  Gravity is set by gaitopt to (0, 0, -9.80665) m/s^2 in the Z-up world.")
    L.append("-->")
    L.append('<sdf version="1.9">')
    L.append(f'  <model name="{name}">')
    rpy = (float(np.arctan2(R_WO[2, 1], R_WO[2, 2])), float(np.arcsin(-R_WO[2, 0])), float(np.arctan2(R_WO[1, 0], R_WO[0, 0])))
    L.append("    <!-- OpenSim ground: Y up, X forward, Z right (gaitopt.frames.R_WO) -->")
    L.append('    <link name="ground">')
    # In degrees: R_WO's angles are multiples of 90 degrees, exact as text (radians would truncate pi/2).
    L.append(f'      <pose degrees="true">0 0 0 {_vec(np.round(np.degrees(rpy), 9))}</pose>')
    L.append("      <inertial><mass>0</mass><inertia><ixx>0</ixx><iyy>0</iyy><izz>0</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>")
    L.append("    </link>")
    L.append('    <joint name="ground_weld" type="fixed"><parent>world</parent><child>ground</child></joint>')
    pelvis_rows = _joint_rows(["pelvis_tx", "pelvis_ty", "pelvis_tz", "pelvis_tilt", "pelvis_list", "pelvis_rotation"])
    _chain(L, "ground", "pelvis", np.zeros(3), pelvis_rows, mp["pelvis"], "pelvis (de Leva lower trunk)")
    for side in ("r", "l"):
        sd = lambda b: f"{b}_{side}"  # noqa: E731
        ms = lambda key: _Segment(mp[key].mass, _mirror_p(mp[key].com, side), _mirror_I(mp[key].inertia, side))  # noqa: E731
        _chain(L, "pelvis", sd("femur"), _mirror_p(_HIP_R * s, side),
               _joint_rows([f"hip_flexion_{side}", f"hip_adduction_{side}", f"hip_rotation_{side}"], side), ms("femur"), f"thigh ({side})")
        _chain(L, sd("femur"), sd("tibia"), _mirror_p(_KNEE_R * s, side), _joint_rows([f"knee_angle_{side}"], side), ms("tibia"), f"shank ({side})")
        _chain(L, sd("tibia"), sd("talus"), _mirror_p(_ANKLE_R * s, side), _joint_rows([f"ankle_angle_{side}"], side), ms("talus"), f"talus ({side})")
        _chain(L, sd("talus"), sd("calcn"), _mirror_p(_SUBTALAR_R * s, side), _joint_rows([f"subtalar_angle_{side}"], side), ms("calcn"), f"calcaneus ({side})")
        _chain(L, sd("calcn"), sd("toes"), _mirror_p(_MTP_R * s, side), _joint_rows([f"mtp_angle_{side}"], side), ms("toes"), f"toes ({side})")
    _chain(L, "pelvis", "torso", _LUMBAR * s, _joint_rows(["lumbar_extension", "lumbar_bending", "lumbar_rotation"]), mp["torso"],
           "torso (de Leva head + upper and middle trunk + arms)")  # fmt: skip
    L.append("    <!-- sole contact points -->")
    for side in ("r", "l"):
        for pname, body, p in _CONTACTS_R:
            L.append(f'    <frame name="contact__{side}__{pname}" attached_to="{body}_{side}"><pose>{_vec(_mirror_p(np.array(p) * s, side))} 0 0 0</pose></frame>')
    for set_name in markersets.SET_NAMES:
        L.append(f"    <!-- marker set {set_name} -->")
        for m in markersets.marker_set(set_name, scale=s):
            L.append(f'    <frame name="marker__{set_name}__{m.name}" attached_to="{m.body}"><pose>{_vec(m.p_BM)} 0 0 0</pose></frame>')
    L.append("  </model>")
    L.append("</sdf>")
    return "\n".join(L) + "\n"


# ------------------------------------------------------------------------------ loading
def shipped_path(name: str = "humanoid") -> Path:
    """Path of a checked-in shipped model file (``models/<name>.sdf``).

    Parameters
    ----------
    name : str
        One of :data:`SHIPPED_NAMES`.

    Returns
    -------
    pathlib.Path
        May not exist in an installation without the ``models/`` folder.
    """
    _variant(name)
    return _MODELS_DIR / f"{name}.sdf"


def _variant(name):
    try:
        return VARIANTS[name]
    except KeyError:
        raise ModelError(f"no shipped model {name!r}; shipped models are {', '.join(SHIPPED_NAMES)}") from None


def _select_sets(markerset):
    if markerset is None:
        return markersets.SET_NAMES
    sets = (markerset,) if isinstance(markerset, str) else tuple(markerset)
    for s in sets:
        if s not in markersets.SET_NAMES:
            raise ModelError(f"unknown marker set {s!r}; the shipped humanoid has {', '.join(markersets.SET_NAMES)}")
    if not sets:
        raise ModelError("markerset is empty; pass None for all marker sets or one of " + ", ".join(markersets.SET_NAMES))
    return sets


def load_shipped(name: str = "humanoid", *, height_m: float | None = None, mass_kg: float | None = None, markerset: str | Sequence[str] | None = None):
    """Load a shipped humanoid as a :class:`gaitopt.model.model.Model`.

    Parameters
    ----------
    name : str
        One of :data:`SHIPPED_NAMES` (default ``"humanoid"``, male; ``"humanoid_female"``).
    height_m : float, optional
        Subject stature, m.  Default: the variant's (1.75 m male, 1.65 m female).
    mass_kg : float, optional
        Body mass, kg.  Default: the variant's (75 kg male, 60 kg female).
    markerset : str or sequence of str, optional
        Marker set(s) to expose as the model's markers: ``"plugin_gait"``, ``"isb"``,
        ``"gait2392"``, ``"joint_centres"``.  Default ``None``: all of them (labels are unique
        across sets).

    Returns
    -------
    Model
        23 coordinates in OpenSim order (rad, m), markers ``MarkerSpec(label, body, p_BM)``,
        one ``ContactSpec`` per side (body ``calcn_<side>``, points named
        ``contact__<side>__<point>``), floating coordinates = the six pelvis coordinates,
        ``metadata`` with height, mass, sex, length scale, citation.  Gravity (0, 0, -9.80665).

    Raises
    ------
    ModelError
        Unknown name or marker set, implausible height or mass.

    Notes
    -----
    Without ``height_m`` and ``mass_kg`` the checked-in ``models/<name>.sdf`` is parsed (it is
    identical to :func:`generate_sdf` at the defaults; when the folder is not installed the
    text is generated).  With either given the SDF is generated in memory for that subject.
    """
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    v = _variant(name)
    sets = _select_sets(markerset)
    h = v["height_m"] if height_m is None else height_m
    M = v["mass_kg"] if mass_kg is None else mass_kg
    h, M = _check_subject(h, M, v["sex"])
    path = shipped_path(name)
    if height_m is None and mass_kg is None and path.is_file():
        text, source = path.read_text(), str(path)
    else:
        if height_m is None and mass_kg is None:
            _log.debug("%s not found; generating the shipped model in memory", path)
        text, source = generate_sdf(height_m=h, mass_kg=M, sex=v["sex"], name=name), f"{name}(height_m={_f(h)}, mass_kg={_f(M)})"
    plant = MultibodyPlant(0.0)
    try:
        Parser(plant).AddModelsFromString(text, "sdf")
    except Exception as e:  # pydrake raises RuntimeError with the parser's message
        raise ModelError(f"{source}: Drake could not parse the humanoid SDF: {e}") from e
    plant.mutable_gravity_field().set_gravity_vector(GRAVITY_W)
    plant.Finalize()
    s = h / GENERIC_STATURE_M

    coords = []
    for c in COORDINATE_NAMES:
        j = plant.GetJointByName(c)
        unit = "m" if j.type_name() == "prismatic" else "rad"
        default = _PELVIS_TY_GENERIC * s if c == "pelvis_ty" else 0.0
        coords.append(Coordinate(c, c, unit, float(j.position_lower_limits()[0]), float(j.position_upper_limits()[0]), default))

    def frame_point(frame_name):
        try:
            f = plant.GetFrameByName(frame_name)
        except RuntimeError:
            raise ModelError(f"{source}: frame {frame_name!r} is missing; regenerate with python -m gaitopt.model.humanoid --write") from None
        return f.body().name(), np.array(f.GetFixedPoseInBodyFrame().translation(), dtype=float)

    markers = []
    for set_name in sets:
        for m in markersets.marker_set(set_name):
            body, p = frame_point(f"marker__{set_name}__{m.name}")
            markers.append(MarkerSpec(m.name, body, p))
    contacts = []
    for side in ("r", "l"):
        names, bodies, pts = [], [], []
        for pname in CONTACT_POINTS:
            fname = f"contact__{side}__{pname}"
            body, p = frame_point(fname)
            names.append(fname)
            bodies.append(body)
            pts.append(p)
        contacts.append(ContactSpec(side, f"calcn_{side}", tuple(names), tuple(bodies), np.array(pts)))
    metadata = {
        "height_m": h,
        "mass_kg": M,
        "sex": v["sex"],
        "length_scale": s,
        "generic_stature_m": GENERIC_STATURE_M,
        "marker_sets": tuple(sets),
        "citation": anthropometry.CITATION,
        "geometry": "OpenSim gait2392 generic (Delp et al. 1990; Anderson & Pandy 1999), scaled by height; knee as plain revolute",
    }
    return Model(plant, coordinates=coords, markers=markers, contacts=contacts, floating_coordinates=FLOATING_COORDINATES,
                 name=name, source=source, metadata=metadata)  # fmt: skip


# ------------------------------------------------------------------------------ CLI
def write_models(directory: str | Path | None = None) -> list:
    """Write every shipped variant at its default subject.

    Parameters
    ----------
    directory : path, optional
        Output folder (default: the repository's ``models/``).

    Returns
    -------
    list of pathlib.Path
        Files written (atomically).
    """
    d = Path(directory) if directory is not None else _MODELS_DIR
    out = []
    for name, v in VARIANTS.items():
        p = d / f"{name}.sdf"
        atomic_write_text(p, generate_sdf(height_m=v["height_m"], mass_kg=v["mass_kg"], sex=v["sex"], name=name))
        out.append(p)
    return out


def main(argv=None) -> int:
    """``python -m gaitopt.model.humanoid [--write | --check] [--dir DIR]``."""
    ap = argparse.ArgumentParser(prog="python -m gaitopt.model.humanoid", description="Regenerate or check the shipped humanoid SDF files.")
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", action="store_true", help="write models/<name>.sdf for every shipped variant")
    g.add_argument("--check", action="store_true", help="exit 1 if a checked-in file differs from the generator")
    ap.add_argument("--dir", default=None, help="models folder (default: the repository's models/)")
    a = ap.parse_args(argv)
    if a.write:
        for p in write_models(a.dir):
            print(p)
        return 0
    d = Path(a.dir) if a.dir else _MODELS_DIR
    stale = []
    for name, v in VARIANTS.items():
        p = d / f"{name}.sdf"
        if not p.is_file():
            stale.append(f"{p} (missing)")
            continue
        same, why = same_numbers(p.read_text(), generate_sdf(height_m=v["height_m"], mass_kg=v["mass_kg"], sex=v["sex"], name=name))
        if not same:
            stale.append(f"{p} ({why})")
    for p in stale:
        print(f"out of date: {p}")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
