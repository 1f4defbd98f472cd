"""Import an OpenSim model (``.osim``, 3.x and 4.x formats) into a Drake plant as a :class:`Model`.

What is read
------------
- Bodies (mass, mass centre, inertia about the mass centre in the body frame), ground, gravity.
- Joints: ``CustomJoint`` (its ``SpatialTransform``), ``PinJoint``, ``SliderJoint``, ``WeldJoint``,
  ``UniversalJoint``, ``GimbalJoint``, ``BallJoint``, ``FreeJoint``, ``PlanarJoint``; parent/child frames
  as 4.x ``PhysicalOffsetFrame`` s (joint-local or model-level) or the 3.x ``location_in_parent`` /
  ``orientation_in_parent`` / ``location`` / ``orientation`` properties.
- Coordinates (name, range, default, ``locked``, ``clamped``), markers (body, location, ``fixed``),
  ``CoordinateCouplerConstraint`` (single independent coordinate).

How a joint becomes Drake joints
--------------------------------
Every OpenSim joint becomes a chain of single-DoF Drake joints (``RevoluteJoint`` /
``PrismaticJoint``) separated by massless bodies, from the joint's parent offset frame F to its child
offset frame M.  For a ``CustomJoint`` the chain is the three translations (along their axes, in F),
then the three rotations as successive body-fixed rotations about their axes; this is the transform
Simbody's function-based mobilizer computes (``p_FM = Σ tᵢ(q) aᵢ`` in F, ``R_FM = Π R(aᵢ, θᵢ(q))``), and it
was checked numerically against OpenSim 4.6 (``tests/data_osim``).  Axes whose function is constant are
folded into fixed frames.  An axis whose function is ``±q + c`` carries coordinate ``q`` itself (the
sign goes into the joint axis, ``c`` into a fixed frame); any other function of ``q`` (the gait2392 knee
translations, ``SimmSpline`` of the knee angle) makes the Drake joint a :class:`DependentDof` that
follows ``f(q)`` with ``f'`` and ``f''``.  A ``CoordinateCouplerConstraint`` is eliminated: its dependent
coordinate disappears and the axes it drove follow the composed function of the independent one.

Coupled coordinates and OpenSim's reports
-----------------------------------------
An eliminated coordinate (e.g. Rajagopal's ``knee_angle_r_beta``) is not a gaitopt coordinate: IK moves
it through its coupler, and inverse dynamics reports the independent coordinate's generalized force by
virtual work, ``τ_θ + g'(θ) τ_β`` (OpenSim's ID tool ignores constraints and reports ``τ_θ`` and ``τ_β``
in two columns; their virtual-work sum is what gaitopt reports).  ``Model.eliminated_coordinates(q)``
gives the eliminated values for motion files.  ``metadata["opensim_motion_types"]`` holds OpenSim's
rotational/translational/coupled classification, which decides which ``.mot`` columns OpenSim writes
in degrees and whether an ID column is ``_moment`` or ``_force``.

For ``BallJoint`` / ``FreeJoint`` rotations OpenSim's generalized speeds are angular-velocity components,
so its ID tool reports the joint moment in the parent frame where gaitopt reports the generalized
forces of the X-Y-Z angles; ``Model.to_opensim_generalized_forces`` converts (checked against OpenSim's
``InverseDynamicsSolver``, ``tests/data_osim``).  All other joint types report identical numbers.

Ground and gravity
------------------
OpenSim's ground (Y up) becomes a massless body ``ground`` welded to the Drake world at
:data:`gaitopt.frames.R_WO`, so every OpenSim location, axis and pelvis translation keeps its OpenSim
value and world positions are ``p_W = R_WO p_O``.  Gravity is the file's ``<gravity>`` mapped to W.

Contact points
--------------
For each side with a calcaneus body (``calcn_r`` / ``calcn_l``; the OpenSim foot convention: X forward,
Y up, Z to the right in the anatomical pose), five sole points are derived, expressed in the calcaneus
frame (toe on the toes body when there is one):

- sole height: the lowest, along calcaneus +Y, of the calcaneus origin, the toes origin (MTP joint
  centre) and every marker on the foot bodies;
- heel x: the most posterior of the calcaneus origin and the foot markers;
  MTP x: the toes origin (or 0.75 of the foot length when there is no toes body);
  toe x: the most anterior foot marker, or, without markers, MTP + 0.35·(MTP − heel);
- half widths: from the medial/lateral spread of the foot markers when they span at least 4 cm,
  otherwise the published breadth ratios of the foot (forefoot breadth 0.38, heel breadth 0.25 of the
  heel-to-toe length; e.g. Hawes & Sovak 1994).

Points: ``heel_med``, ``heel_lat``, ``meta1`` (medial forefoot), ``meta5`` (lateral forefoot), ``toe``.
The rule uses only bodies and markers that gait2392, gait2354, gait10dof and Rajagopal models share.
"""

from __future__ import annotations

import math
import os
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gaitopt.errors import InputFileError, ModelError, UnsupportedFileError
from gaitopt.frames import R_WO
from gaitopt.model import _spline as fn
from gaitopt.model.model import ContactSpec, Coordinate, DependentDof, MarkerSpec, Model

__all__ = ["load_osim", "read_osim_joints", "OsimJoint", "OsimAxis", "OsimWarning"]


class OsimWarning(UserWarning):
    """Something in an .osim file was read but not represented (e.g. an unsupported constraint)."""


_FUNCTION_TAGS = {
    "Constant",
    "LinearFunction",
    "SimmSpline",
    "NaturalCubicSpline",
    "GCVSpline",
    "PiecewiseLinearFunction",
    "PolynomialFunction",
    "MultiplierFunction",
    "PiecewiseConstantFunction",
}

_JOINT_TAGS = {
    "CustomJoint",
    "PinJoint",
    "SliderJoint",
    "WeldJoint",
    "UniversalJoint",
    "GimbalJoint",
    "BallJoint",
    "FreeJoint",
    "PlanarJoint",
}


# --------------------------------------------------------------------------- small helpers
def _floats(text, n=None, *, what="", src=""):
    try:
        v = [float(t) for t in (text or "").split()]
    except ValueError:
        raise InputFileError(f"{src}: {what}: cannot read numbers from {text!r}") from None
    if n is not None and len(v) != n:
        raise InputFileError(f"{src}: {what}: expected {n} numbers, got {len(v)} ({text!r})")
    return np.array(v, dtype=float)


def _child_text(el, tag, default=None):
    c = el.find(tag)
    if c is None or c.text is None:
        return default
    return c.text.strip()


def _bool(text, default=False):
    if text is None:
        return default
    return text.strip().lower() in ("true", "1", "yes")


def _rot_axis(axis, angle):
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    c, s = math.cos(angle), math.sin(angle)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def _xyz_body_fixed(angles):
    """OpenSim ``orientation``: X-Y-Z body-fixed Euler angles, ``R = Rx(a) Ry(b) Rz(c)``."""
    a, b, c = angles
    return _rot_axis([1, 0, 0], a) @ _rot_axis([0, 1, 0], b) @ _rot_axis([0, 0, 1], c)


def _X(R=None, p=None):
    X = np.eye(4)
    if R is not None:
        X[:3, :3] = R
    if p is not None:
        X[:3, 3] = p
    return X


def _Xinv(X):
    Xi = np.eye(4)
    Xi[:3, :3] = X[:3, :3].T
    Xi[:3, 3] = -X[:3, :3].T @ X[:3, 3]
    return Xi


# --------------------------------------------------------------------------- functions
def _find_function(el, prop, src):
    """The function element of property ``prop`` inside ``el`` (4.x: ``<Tag name=prop>``; 3.x: ``<prop><Tag>``)."""
    for c in el:
        if c.tag in _FUNCTION_TAGS and c.get("name", "") == prop:
            return c
    w = el.find(prop)
    if w is not None:
        for c in w:
            if c.tag in _FUNCTION_TAGS:
                return c
        if len(w) and w[0].tag not in _FUNCTION_TAGS:
            raise UnsupportedFileError(f"{src}: function type {w[0].tag!r} is not supported (supported: {', '.join(sorted(_FUNCTION_TAGS))})")
    for c in el:
        if c.tag in _FUNCTION_TAGS:
            return c
    return None


def _parse_function(el, src) -> fn.Function1D:
    tag = el.tag
    if tag == "Constant":
        return fn.Constant(float(_child_text(el, "value", "0")))
    if tag == "LinearFunction":
        c = _floats(_child_text(el, "coefficients", "1 0"), 2, what="LinearFunction coefficients", src=src)
        return fn.Linear(c[0], c[1])
    if tag in ("SimmSpline", "NaturalCubicSpline"):
        x = _floats(_child_text(el, "x", ""), what=f"{tag} x", src=src)
        y = _floats(_child_text(el, "y", ""), what=f"{tag} y", src=src)
        if len(x) == 1:
            return fn.Constant(y[0])
        return fn.FMMSpline(x, y)
    if tag == "PiecewiseLinearFunction":
        x = _floats(_child_text(el, "x", ""), what="PiecewiseLinearFunction x", src=src)
        y = _floats(_child_text(el, "y", ""), what="PiecewiseLinearFunction y", src=src)
        return fn.PiecewiseLinear(x, y)
    if tag == "GCVSpline":
        deg = int(float(_child_text(el, "degree", "5")))
        x = _floats(_child_text(el, "x", ""), what="GCVSpline x", src=src)
        y = _floats(_child_text(el, "y", ""), what="GCVSpline y", src=src)
        return fn.NaturalSpline(deg, x, y)
    if tag == "PolynomialFunction":
        return fn.Polynomial(_floats(_child_text(el, "coefficients", "0"), what="PolynomialFunction coefficients", src=src))
    if tag == "MultiplierFunction":
        inner = _find_function(el, "function", src)
        if inner is None:
            raise InputFileError(f"{src}: MultiplierFunction without an inner function")
        return fn.Scaled(_parse_function(inner, src), float(_child_text(el, "scale", "1")))
    raise UnsupportedFileError(f"{src}: function type {tag!r} is not supported (supported: {', '.join(sorted(_FUNCTION_TAGS))})")


# --------------------------------------------------------------------------- parsed model
@dataclass
class _Coord:
    name: str
    default: float = 0.0
    lower: float = -np.inf
    upper: float = np.inf
    locked: bool = False
    clamped: bool = False
    motion: str | None = None  # "rotational"/"translational"/"coupled" when the file says


@dataclass
class OsimAxis:
    """One axis of a parsed OpenSim joint: ``kind`` "R"/"T", unit ``axis`` (3,) in the joint's parent
    offset frame F, the driving coordinate (``None`` for a constant), its function ``f`` of that
    coordinate (rad or m) and its label (``rotation1`` ... ``translation3`` for a CustomJoint)."""

    kind: str  # "R" or "T"
    axis: np.ndarray
    coord: str | None
    f: fn.Function1D
    label: str


@dataclass
class OsimJoint:
    """A parsed OpenSim joint: ``parent`` = (body, ``X_PF`` 4x4), ``child`` = (body, ``X_CM`` 4x4),
    its coordinate names and :class:`OsimAxis` es in the order OpenSim applies them (as in the file,
    before any coupler elimination)."""

    name: str
    type: str
    parent: tuple  # (body name, X_PF 4x4)
    child: tuple  # (body name, X_CM 4x4)
    coords: list
    axes: list = field(default_factory=list)


class _Parser:
    def __init__(self, path: Path):
        self.src = str(path)
        try:
            tree = ET.parse(path)
        except ET.ParseError as e:
            raise InputFileError(f"{path}: not a readable OpenSim model XML ({e})") from None
        except OSError as e:
            raise InputFileError(f"{path}: cannot read the model file ({e.strerror})") from None
        root = tree.getroot()
        self.doc_version = int(float(root.get("Version", "0") or 0))
        model = root.find("Model") if root.tag == "OpenSimDocument" else (root if root.tag == "Model" else None)
        if model is None:
            raise InputFileError(f"{path}: no <Model> element; is this an OpenSim .osim model?")
        self.model_el = model
        # OpenSim 2.x keeps gravity, bodies, constraints and markers inside <DynamicsEngine><SimbodyEngine>.
        eng = model.find("DynamicsEngine/SimbodyEngine")
        self.engine_el = eng if (model.find("BodySet") is None and eng is not None) else model
        self.name = model.get("name", path.stem)
        self.bodies = {}  # name -> (mass, com, inertia6)
        self.ground = "ground"
        self.frames = {}  # global offset frame name -> (body, X)
        self.joints = []
        self.coords = {}
        self.coord_order = []
        self.markers = []
        self.couplers = []
        self.gravity_O = np.array([0.0, -9.80665, 0.0])
        self._joint_frames = []
        self._parse()

    # -------------------------------------------------------------- top level
    def _parse(self):
        m = self.engine_el
        g = _child_text(m, "gravity")
        if g is not None:
            self.gravity_O = _floats(g, 3, what="gravity", src=self.src)
        gr = m.find("Ground")
        if gr is not None:
            self.ground = gr.get("name", "ground")
        bodyset = m.find("BodySet/objects")
        if bodyset is None:
            raise InputFileError(f"{self.src}: no <BodySet> in the model")
        joint_els = []
        for b in bodyset.findall("Body"):
            name = b.get("name")
            if gr is None and name == "ground":
                self.ground = name
            else:
                self.bodies[name] = self._inertial(b)
            # 3.x: joint inside the body element
            jw = b.find("Joint")
            if jw is not None:
                for j in jw:
                    if j.tag in _JOINT_TAGS:
                        joint_els.append(("3", j, name))
                    elif j.tag not in ("",):
                        raise UnsupportedFileError(f"{self.src}: body {name!r}: joint type {j.tag!r} is not supported (supported: {', '.join(sorted(_JOINT_TAGS))})")
            self._collect_components(b, name)
        # 4.x model-level offset frames (<components>), joints, coordinates
        comps = m.find("components")
        if comps is not None:
            for pof in comps.findall("PhysicalOffsetFrame"):
                self._register_frame(pof, self.frames, None)
        js = m.find("JointSet/objects")
        if js is not None:
            for j in js:
                if j.tag in _JOINT_TAGS:
                    joint_els.append(("4", j, None))
                else:
                    raise UnsupportedFileError(f"{self.src}: joint {j.get('name')!r} of type {j.tag!r} is not supported (supported: {', '.join(sorted(_JOINT_TAGS))})")
        # resolve global frames lazily in joints
        for ver, j, child in joint_els:
            self.joints.append(self._joint(j, ver, child))
        self._markers()
        self._constraints()

    def _inertial(self, b):
        name = b.get("name")
        mass = float(_child_text(b, "mass", "0"))
        com = _floats(_child_text(b, "mass_center", "0 0 0"), 3, what=f"body {name} mass_center", src=self.src)
        if b.find("inertia") is not None:
            I6 = _floats(_child_text(b, "inertia"), 6, what=f"body {name} inertia", src=self.src)
        else:
            keys = ["inertia_xx", "inertia_yy", "inertia_zz", "inertia_xy", "inertia_xz", "inertia_yz"]
            I6 = np.array([float(_child_text(b, k, "0")) for k in keys])
        if mass < 0:
            raise ModelError(f"{self.src}: body {name!r} has negative mass {mass}")
        return mass, com, I6

    def _collect_components(self, b, body):
        comps = b.find("components")
        if comps is not None:
            for pof in comps.findall("PhysicalOffsetFrame"):
                self._register_frame(pof, self.frames, body)

    def _register_frame(self, pof, table, default_parent):
        name = pof.get("name")
        parent = _child_text(pof, "socket_parent") or default_parent or ".."
        t = _floats(_child_text(pof, "translation", "0 0 0"), 3, what=f"frame {name} translation", src=self.src)
        o = _floats(_child_text(pof, "orientation", "0 0 0"), 3, what=f"frame {name} orientation", src=self.src)
        table[name] = (parent, _X(_xyz_body_fixed(o), t))

    def _resolve(self, ref, local=None, owner_body=None, seen=()):
        """Resolve a frame path to ``(body, X_BF)``."""
        ref = (ref or "").strip()
        if ref in ("", ".."):
            if owner_body is None:
                raise InputFileError(f"{self.src}: a frame has no parent")
            return owner_body, np.eye(4)
        parts = [p for p in ref.split("/") if p not in ("", ".", "..")]
        last = parts[-1] if parts else ref
        if ref in seen:
            raise InputFileError(f"{self.src}: frame {ref!r} refers to itself")
        if local and last in local and (len(parts) == 1 or "jointset" in parts or parts[-2:-1] != ["bodyset"]):
            parent, X = local[last]
            b, Xp = self._resolve(parent, local, owner_body, seen + (ref,))
            return b, Xp @ X
        if last == self.ground or last == "ground":
            return self.ground, np.eye(4)
        if last in self.bodies:
            return last, np.eye(4)
        if last in self.frames:
            parent, X = self.frames[last]
            b, Xp = self._resolve(parent, None, owner_body, seen + (ref,))
            return b, Xp @ X
        # a joint-owned frame referred to by path from outside the joint (e.g. a marker)
        if "jointset" in parts:
            jname = parts[parts.index("jointset") + 1]
            for j in self._joint_frames:
                if j[0] == jname and last in j[1]:
                    parent, X = j[1][last]
                    b, Xp = self._resolve(parent, j[1], None, seen + (ref,))
                    return b, Xp @ X
        raise InputFileError(f"{self.src}: frame {ref!r} is neither a body, ground nor a known offset frame")

    # -------------------------------------------------------------- joints
    def _coord(self, c, src_joint):
        name = c.get("name")
        rng = _floats(_child_text(c, "range", "-inf inf").replace("infinity", "inf"), what=f"coordinate {name} range", src=self.src)
        lo, hi = (rng[0], rng[1]) if len(rng) == 2 else (-np.inf, np.inf)
        d = float(_child_text(c, "default_value", "0"))
        mt = _child_text(c, "motion_type")
        cd = _Coord(name, d, lo, hi, _bool(_child_text(c, "locked")), _bool(_child_text(c, "clamped")), mt)
        if name in self.coords:
            raise ModelError(f"{self.src}: coordinate {name!r} is defined twice (joints {src_joint})")
        self.coords[name] = cd
        self.coord_order.append(name)
        return name

    def _joint(self, j, ver, child_from_body):
        jname = j.get("name")
        jtype = j.tag
        src = f"{self.src}: joint {jname!r}"
        if _bool(_child_text(j, "reverse")):
            raise UnsupportedFileError(f"{src}: reversed joints (<reverse>true</reverse>) are not supported; re-save the model with OpenSim 4")
        coord_els = []
        if ver == "4":
            ce = j.find("coordinates")
            if ce is not None:
                coord_els = ce.findall("Coordinate")
            local = {}
            fr = j.find("frames")
            if fr is not None:
                for pof in fr.findall("PhysicalOffsetFrame"):
                    self._register_frame(pof, local, None)
            self._joint_frames.append((jname, local))
            pref = _child_text(j, "socket_parent_frame") or _child_text(j, "socket_parent_frame_connectee_name")
            cref = _child_text(j, "socket_child_frame") or _child_text(j, "socket_child_frame_connectee_name")
            if pref is None or cref is None:
                raise InputFileError(f"{src}: missing socket_parent_frame or socket_child_frame")
            parent = self._resolve(pref, local)
            child = self._resolve(cref, local)
        else:
            ce = j.find("CoordinateSet/objects")
            if ce is not None:
                coord_els = ce.findall("Coordinate")
            pb = _child_text(j, "parent_body")
            if pb is None:
                raise InputFileError(f"{src}: missing <parent_body>")
            lip = _floats(_child_text(j, "location_in_parent", "0 0 0"), 3, what="location_in_parent", src=src)
            oip = _floats(_child_text(j, "orientation_in_parent", "0 0 0"), 3, what="orientation_in_parent", src=src)
            loc = _floats(_child_text(j, "location", "0 0 0"), 3, what="location", src=src)
            ori = _floats(_child_text(j, "orientation", "0 0 0"), 3, what="orientation", src=src)
            pbody = self.ground if pb == "ground" else pb
            parent = (pbody, _X(_xyz_body_fixed(oip), lip))
            child = (child_from_body, _X(_xyz_body_fixed(ori), loc))
        for b in (parent[0], child[0]):
            if b != self.ground and b not in self.bodies:
                raise InputFileError(f"{src}: refers to unknown body {b!r}")
        cnames = [self._coord(c, jname) for c in coord_els]
        J = OsimJoint(jname, jtype, parent, child, cnames)
        ex, ey, ez = np.eye(3)

        def need(n):
            if len(cnames) != n:
                raise InputFileError(f"{src}: a {jtype} needs {n} coordinates, found {len(cnames)}")

        ident = fn.Linear(1.0, 0.0)
        if jtype == "CustomJoint":
            st = j.find("SpatialTransform")
            if st is None:
                raise InputFileError(f"{src}: CustomJoint without <SpatialTransform>")
            tas = {ta.get("name"): ta for ta in st.findall("TransformAxis")}
            for label in ("translation1", "translation2", "translation3", "rotation1", "rotation2", "rotation3"):
                ta = tas.get(label)
                if ta is None:
                    continue
                axis = _floats(_child_text(ta, "axis", "0 0 0"), 3, what=f"{label} axis", src=src)
                if np.linalg.norm(axis) == 0:
                    continue
                cn = (_child_text(ta, "coordinates", "") or "").split()
                fel = _find_function(ta, "function", f"{src} {label}")
                if len(cn) > 1:
                    raise UnsupportedFileError(f"{src}: {label} depends on several coordinates {cn}; only one is supported")
                if fel is None:
                    f = ident if cn else fn.Constant(0.0)
                else:
                    f = _parse_function(fel, f"{src} {label}")
                if cn and cn[0] not in cnames:
                    raise InputFileError(f"{src}: {label} refers to coordinate {cn[0]!r}, which the joint does not define")
                J.axes.append(OsimAxis("T" if label.startswith("t") else "R", axis / np.linalg.norm(axis), cn[0] if cn else None, f, label))
        elif jtype == "PinJoint":
            need(1)
            J.axes = [OsimAxis("R", ez, cnames[0], ident, "rz")]
        elif jtype == "SliderJoint":
            need(1)
            J.axes = [OsimAxis("T", ex, cnames[0], ident, "tx")]
        elif jtype == "WeldJoint":
            need(0)
        elif jtype == "UniversalJoint":
            need(2)
            J.axes = [OsimAxis("R", ex, cnames[0], ident, "rx"), OsimAxis("R", ey, cnames[1], ident, "ry")]
        elif jtype in ("GimbalJoint", "BallJoint"):
            need(3)
            J.axes = [OsimAxis("R", a, c, ident, lab) for a, c, lab in zip((ex, ey, ez), cnames, ("rx", "ry", "rz"))]
        elif jtype == "FreeJoint":
            need(6)
            J.axes = [OsimAxis("T", a, c, ident, lab) for a, c, lab in zip((ex, ey, ez), cnames[3:], ("tx", "ty", "tz"))]
            J.axes += [OsimAxis("R", a, c, ident, lab) for a, c, lab in zip((ex, ey, ez), cnames[:3], ("rx", "ry", "rz"))]
        elif jtype == "PlanarJoint":
            need(3)
            J.axes = [OsimAxis("T", ex, cnames[1], ident, "tx"), OsimAxis("T", ey, cnames[2], ident, "ty"), OsimAxis("R", ez, cnames[0], ident, "rz")]
        return J

    # -------------------------------------------------------------- markers, constraints
    def _markers(self):
        ms = self.model_el.find("MarkerSet/objects")
        if ms is None:
            ms = self.engine_el.find("MarkerSet/objects")
        if ms is None:
            return
        for mk in ms.findall("Marker"):
            name = mk.get("name")
            ref = _child_text(mk, "socket_parent_frame") or _child_text(mk, "body")
            if ref is None:
                raise InputFileError(f"{self.src}: marker {name!r} has no parent frame")
            body, X = self._resolve(ref)
            loc = _floats(_child_text(mk, "location", "0 0 0"), 3, what=f"marker {name} location", src=self.src)
            p = X[:3, :3] @ loc + X[:3, 3]
            self.markers.append((name, body, p, _bool(_child_text(mk, "fixed"))))

    def _constraints(self):
        cs = self.engine_el.find("ConstraintSet/objects")
        if cs is None:
            return
        for c in cs:
            cname = c.get("name")
            disabled = _bool(_child_text(c, "isDisabled")) or (_child_text(c, "isEnforced") is not None and not _bool(_child_text(c, "isEnforced"), True))
            if disabled:
                continue
            if c.tag != "CoordinateCouplerConstraint":
                warnings.warn(f"{self.src}: constraint {cname!r} of type {c.tag} is not represented in Drake; kinematics ignore it", OsimWarning, stacklevel=3)
                continue
            dep = _child_text(c, "dependent_coordinate_name")
            ind = (_child_text(c, "independent_coordinate_names", "") or "").split()
            if not dep or len(ind) != 1:
                raise UnsupportedFileError(f"{self.src}: CoordinateCouplerConstraint {cname!r}: exactly one independent coordinate is supported, got {ind}")
            fel = _find_function(c, "coupled_coordinates_function", f"{self.src} constraint {cname}")
            if fel is None:
                raise InputFileError(f"{self.src}: CoordinateCouplerConstraint {cname!r} has no coupled_coordinates_function")
            f = _parse_function(fel, f"{self.src} constraint {cname}")
            sf = _child_text(c, "scale_factor")
            if sf is not None and float(sf) != 1.0:
                f = fn.Scaled(f, float(sf))
            self.couplers.append((cname, dep, ind[0], f))


# --------------------------------------------------------------------------- building
def _translation(axis, d):
    return _X(None, np.asarray(axis) * d)


def _rotation(axis, a):
    return _X(_rot_axis(axis, a), None)


def _fixed(kind, axis, value):
    return _rotation(axis, value) if kind == "R" else _translation(axis, value)


def read_osim_joints(path) -> dict:
    """The joints of an ``.osim`` file as read, before any Drake model is built.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    dict
        Joint name -> :class:`OsimJoint` (offset frames, coordinates and axis functions, the
        functions being this package's ports of OpenSim's, e.g. ``SimmSpline``).

    Raises
    ------
    InputFileError, UnsupportedFileError, ModelError
        As :func:`load_osim` for what the parser checks.
    """
    path = Path(os.fspath(path))
    if not path.exists():
        raise InputFileError(f"{path}: model file not found")
    return {J.name: J for J in _Parser(path).joints}


def load_osim(path, *, name: str | None = None) -> Model:
    """Build a :class:`Model` from an OpenSim ``.osim`` file.

    Parameters
    ----------
    path : str or path-like
        The ``.osim`` file (OpenSim 3.x or 4.x format).
    name : str, optional
        Model name (default: the file's ``<Model name>``).

    Returns
    -------
    Model
        Coordinates in the file's order with OpenSim names (rad / m); markers on their bodies;
        contacts per foot as described in the module docstring; floating coordinates are the
        coordinates of the joint between ground and the root body.

    Raises
    ------
    InputFileError
        The file is missing, not XML, or inconsistent (unknown body, missing frame...).
    UnsupportedFileError
        A joint, function or constraint type that gaitopt does not represent.
    """
    path = Path(os.fspath(path))
    if not path.exists():
        raise InputFileError(f"{path}: model file not found")
    P = _Parser(path)
    src = str(path)
    motion = _motion_types(P)
    coupled, own = _eliminate_couplers(P, src)
    primary = _primary_axes(P, own)
    _check_tree(P, src)
    plant, bodies = _new_plant(P, src)
    joint_of_axis, dependents, joint_centers, root_joints = _add_joints(plant, P, bodies, primary)
    plant.Finalize()
    coords = _coordinates(P, coupled, primary, joint_of_axis, src)

    markers = [MarkerSpec(n, b, p, fixed) for n, b, p, fixed in P.markers]
    floating = []
    if root_joints:
        rj = max(root_joints, key=lambda J: len(J.coords))
        floating = [c for c in rj.coords if c not in coupled]
    jc = {n: (b, p) for n, (b, p, _) in joint_centers.items()}
    model = Model(
        plant,
        coordinates=coords,
        dependents=dependents,
        markers=markers,
        contacts=(),
        floating_coordinates=floating,
        name=name or P.name,
        source=src,
        joint_centers=jc,
        metadata={
            "format": "osim",
            "R_WG": R_WO.copy(),
            "body_names": list(P.bodies),
            "opensim_motion_types": motion,
            "ball_rotations": [tuple(J.coords[:3]) for J in P.joints if J.type in ("BallJoint", "FreeJoint") and not set(J.coords[:3]) & set(coupled)],
            "opensim_document_version": P.doc_version,
            "gravity_O": P.gravity_O.tolist(),
            "coupled_coordinates": {d: {"independent": i, "function": f} for d, (i, f) in coupled.items()},
            "opensim_joints": {J.name: {"type": J.type, "parent": J.parent[0], "child": J.child[0], "coordinates": list(J.coords)} for J in P.joints},
        },
    )
    contacts = _derive_contacts(model, P)
    if contacts:
        model = model.with_contacts(contacts)
    return model


def _motion_types(P: _Parser) -> dict:
    """OpenSim's motion type of each coordinate (``CustomJoint::constructCoordinates``).

    An axis whose function is a LinearFunction of slope ±1 makes its coordinate rotational or
    translational, anything else coupled; a ``motion_type`` in the file overrides.
    """
    motion = {}
    for J in P.joints:
        for ax in sorted(J.axes, key=lambda a: a.kind != "R"):
            if ax.coord is None:
                continue
            pure = isinstance(ax.f, fn.Linear) and abs(ax.f.a) == 1.0
            if pure:
                motion[ax.coord] = "rotational" if ax.kind == "R" else "translational"
            else:
                motion.setdefault(ax.coord, "coupled")
    for cn, c in P.coords.items():
        if c.motion:
            motion[cn] = c.motion.strip().lower()
        motion.setdefault(cn, "rotational")
    return motion


def _eliminate_couplers(P: _Parser, src: str):
    """Eliminate coupled coordinates: the axes they drive follow the composed function of the root one.

    Rewrites ``ax.f`` and ``ax.coord`` of the parsed axes in place.  Returns ``coupled``
    (dependent -> (independent, function)) and ``own`` (``id(axis)`` -> driven by a coordinate
    of its own joint rather than through a coupler).
    """
    coupled = {}
    for cname, dep, ind, f in P.couplers:
        if dep not in P.coords or ind not in P.coords:
            raise InputFileError(f"{src}: CoordinateCouplerConstraint {cname!r} refers to unknown coordinate {dep if dep not in P.coords else ind!r}")
        coupled[dep] = (ind, f)

    # resolve chains dep -> ind -> ...
    def root_of(c, seen=()):
        if c not in coupled:
            return c, fn.Linear(1.0, 0.0)
        if c in seen:
            raise ModelError(f"{src}: circular CoordinateCouplerConstraints through {c!r}")
        ind, f = coupled[c]
        r, g = root_of(ind, seen + (c,))
        return r, fn.Composed(f, g) if not isinstance(g, fn.Linear) or g.a != 1.0 or g.b != 0.0 else f

    own = {}  # axes driven by a coordinate of their own joint (not through a coupler)
    for J in P.joints:
        for ax in J.axes:
            own[id(ax)] = ax.coord not in coupled
            if ax.coord in coupled:
                r, g = root_of(ax.coord)
                ax.f = fn.Composed(ax.f, g)
                ax.coord = r
    return coupled, own


def _primary_axes(P: _Parser, own: dict) -> dict:
    """The Drake joint carrying each coordinate, as coordinate -> (OpenSim joint, axis label).

    The first axis of the coordinate's own joint whose function is ±q + c, else (a linear
    coupler) the first such axis anywhere.
    """
    primary = {}
    for pass_own in (True, False):
        for J in P.joints:
            for ax in J.axes:
                if ax.coord is None or ax.coord in primary or ax.f.is_constant or (pass_own and not own[id(ax)]):
                    continue
                lin = ax.f.linear()
                if lin is not None and abs(abs(lin[0]) - 1.0) < 1e-15:
                    primary[ax.coord] = (J.name, ax.label)
    return primary


def _check_tree(P: _Parser, src: str) -> None:
    """Refuse bodies without an inboard joint (they would float freely in Drake) and closed loops."""
    children = [J.child[0] for J in P.joints]
    orphans = [b for b in P.bodies if b not in children]
    if orphans:
        raise ModelError(f"{src}: bodies {orphans} have no joint to a parent; every OpenSim body needs one")
    twice = sorted({b for b in children if children.count(b) > 1})
    if twice:
        raise UnsupportedFileError(f"{src}: bodies {twice} are the child of several joints (closed loops are not supported)")


def _new_plant(P: _Parser, src: str):
    """A MultibodyPlant with the file's gravity, ground welded to the world at ``R_WO`` and every body.

    Returns ``(plant, bodies)`` with ``bodies`` OpenSim body name -> Drake RigidBody.
    """
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import RotationalInertia, SpatialInertia

    plant = MultibodyPlant(0.0)
    g_W = R_WO @ P.gravity_O
    plant.mutable_gravity_field().set_gravity_vector(g_W)
    zero = SpatialInertia.Zero()
    bodies = {}
    ground = plant.AddRigidBody(P.ground, zero)
    bodies[P.ground] = ground
    plant.WeldFrames(plant.world_frame(), ground.body_frame(), RigidTransform(RotationMatrix(R_WO), np.zeros(3)))
    for bname, (mass, com, I6) in P.bodies.items():
        if mass > 0:
            M = SpatialInertia.MakeFromCentralInertia(mass, com, RotationalInertia(*I6))
        else:
            if np.any(I6 != 0):
                # stacklevel 3: the caller of load_osim
                warnings.warn(f"{src}: body {bname!r} has zero mass but non-zero inertia; treated as massless", OsimWarning, stacklevel=3)
            M = zero
        bodies[bname] = plant.AddRigidBody(bname, M)
    return plant, bodies


def _add_joints(plant, P: _Parser, bodies: dict, primary: dict):
    """Add every OpenSim joint as a chain of single-DoF Drake joints (a weld when it has no active axis).

    Returns ``(joint_of_axis, dependents, joint_centers, root_joints)``: (OpenSim joint, axis
    label) -> Drake joint name; the :class:`DependentDof` s; joint name -> (child body, p_CM,
    parent); the joints whose parent is ground.
    """
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.tree import FixedOffsetFrame, WeldJoint

    def frame_on(body, X, label):
        if np.allclose(X, np.eye(4), atol=0, rtol=0):
            return body.body_frame()
        return plant.AddFrame(FixedOffsetFrame(label, body.body_frame(), RigidTransform(RotationMatrix(_orthonormal(X[:3, :3])), X[:3, 3].copy())))

    joint_of_axis = {}
    dependents = []
    joint_centers = {}
    root_joints = []
    for J in P.joints:
        pb, X_PF = J.parent
        cb, X_CM = J.child
        if pb == P.ground:
            root_joints.append(J)
        joint_centers[J.name] = (cb, X_CM[:3, 3].copy(), J.parent)
        cur_body, X_cur = _add_axis_chain(plant, J, bodies, primary, frame_on, joint_of_axis, dependents)
        if cur_body is not None:  # no active axis
            fp = frame_on(cur_body, X_cur, f"{J.name}_F")
            fc = frame_on(bodies[cb], X_CM, f"{J.name}_M")
            plant.AddJoint(WeldJoint(J.name, fp, fc, RigidTransform()))
    return joint_of_axis, dependents, joint_centers, root_joints


def _add_axis_chain(plant, J: OsimJoint, bodies, primary, frame_on, joint_of_axis, dependents):
    """Add joint ``J``'s active axes as Revolute/Prismatic joints separated by massless bodies.

    Constant axes fold into fixed frames.  Fills ``joint_of_axis`` and ``dependents``; returns
    ``(parent body, X)`` still to be welded to the child when ``J`` has no active axis, else
    ``(None, None)``.
    """
    from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint, SpatialInertia

    zero = SpatialInertia.Zero()
    pb, X_PF = J.parent
    cb, X_CM = J.child
    active = [ax for ax in J.axes if not (ax.coord is None or ax.f.is_constant)]
    cur_body = bodies[pb]
    X_cur = X_PF.copy()
    k_active = 0
    for ax in J.axes:
        if ax.coord is None or ax.f.is_constant:
            X_cur = X_cur @ _fixed(ax.kind, ax.axis, float(ax.f.f(np.zeros(1))[0]))
            continue
        k_active += 1
        is_primary = primary.get(ax.coord) == (J.name, ax.label)
        axis = ax.axis.copy()
        if is_primary:
            a, b = ax.f.linear()
            if b != 0.0:
                X_cur = X_cur @ _fixed(ax.kind, axis, b)
            axis = axis * np.sign(a)
        last = k_active == len(active)
        if last:
            # constants after the last active axis
            X_after = np.eye(4)
            seen_self = False
            for ax2 in J.axes:
                if ax2 is ax:
                    seen_self = True
                    continue
                if seen_self:
                    X_after = X_after @ _fixed(ax2.kind, ax2.axis, float(ax2.f.f(np.zeros(1))[0]))
            next_body = bodies[cb]
            X_child = X_CM @ _Xinv(X_after)
        else:
            next_body = plant.AddRigidBody(f"{J.name}_{ax.label}_body", zero)
            X_child = np.eye(4)
        jn = f"{J.name}_{ax.label}"
        fp = frame_on(cur_body, X_cur, f"{J.name}_{ax.label}_F")
        fc = frame_on(next_body, X_child, f"{J.name}_{ax.label}_M")
        if ax.kind == "R":
            plant.AddJoint(RevoluteJoint(jn, fp, fc, axis, 0.0))
        else:
            plant.AddJoint(PrismaticJoint(jn, fp, fc, axis, -np.inf, np.inf, 0.0))
        joint_of_axis[(J.name, ax.label)] = jn
        if not is_primary:
            f = ax.f
            dependents.append(DependentDof(jn, ax.coord, f.f, f.df, f.d2f, f.scalar3))
        cur_body = next_body
        X_cur = np.eye(4)
    if not active:
        return cur_body, X_cur
    return None, None


def _coordinates(P: _Parser, coupled: dict, primary: dict, joint_of_axis: dict, src: str) -> list:
    """The gaitopt :class:`Coordinate` s in the file's order (eliminated ones left out)."""
    coords = []
    for cn in P.coord_order:
        if cn in coupled:
            continue
        c = P.coords[cn]
        if cn in primary:
            jn = joint_of_axis[primary[cn]]
            kind = next(ax.kind for J in P.joints for ax in J.axes if (J.name, ax.label) == primary[cn])
        else:
            used = [ax for J in P.joints for ax in J.axes if ax.coord == cn and not ax.f.is_constant]
            if not used:
                # stacklevel 3: the caller of load_osim
                warnings.warn(f"{src}: coordinate {cn!r} drives no joint axis; it is dropped", OsimWarning, stacklevel=3)
                continue
            raise UnsupportedFileError(
                f"{src}: coordinate {cn!r} drives its joint axes only through non-identity functions "
                f"({', '.join(type(ax.f).__name__ for ax in used)}); gaitopt needs one axis with a LinearFunction of slope ±1 for each coordinate"
            )
        unit = "rad" if kind == "R" else "m"
        if c.motion and c.motion.lower().startswith("transl"):
            unit = "m"
        coords.append(Coordinate(cn, jn, unit, c.lower, c.upper, c.default, c.locked, c.clamped))
    return coords


def _orthonormal(R):
    U, _, Vt = np.linalg.svd(R)
    Rn = U @ Vt
    if np.linalg.det(Rn) < 0:
        U[:, -1] *= -1
        Rn = U @ Vt
    return Rn


# --------------------------------------------------------------------------- contacts
FOREFOOT_BREADTH_RATIO = 0.38
"""Forefoot breadth / foot length (adult feet; e.g. Hawes & Sovak 1994), used without foot markers."""
HEEL_BREADTH_RATIO = 0.25
"""Heel breadth / foot length, used without foot markers."""


def _derive_contacts(model: Model, P: _Parser) -> list:
    out = []
    q0 = model.default_q
    for side in ("r", "l"):
        calcn = next((b for b in P.bodies if b.lower() in (f"calcn_{side}", f"calcaneus_{side}", f"foot_{side}")), None)
        if calcn is None:
            continue
        toes = next((b for b in P.bodies if b.lower() in (f"toes_{side}", f"toe_{side}")), None)
        # positions in the calcaneus frame at the default pose
        X_WC = model.body_pose(q0, calcn)
        R_CW = X_WC[:3, :3].T

        def to_C(p_W):
            return R_CW @ (np.asarray(p_W) - X_WC[:3, 3])

        pts = [np.zeros(3)]
        mtp = None
        if toes is not None:
            X_WT = model.body_pose(q0, toes)
            mtp = to_C(X_WT[:3, 3])
            pts.append(mtp)
        foot_markers = [m for m in model.markers if m.body in (calcn, toes)]
        mk_C = []
        for m in foot_markers:
            X = model.body_pose(q0, m.body)
            mk_C.append(to_C(X[:3, :3] @ m.p_BM + X[:3, 3]))
        mk_C = np.array(mk_C).reshape(-1, 3)
        allp = np.vstack([np.array(pts), mk_C]) if len(mk_C) else np.array(pts)
        y_sole = float(allp[:, 1].min())
        x_heel = float(min(0.0, mk_C[:, 0].min() if len(mk_C) else 0.0))
        if len(mk_C):
            x_toe = float(max(mk_C[:, 0].max(), mtp[0] if mtp is not None else -np.inf))
        else:
            x_toe = None
        if mtp is not None:
            x_mtp = float(mtp[0])
        else:
            x_mtp = x_heel + 0.75 * ((x_toe if x_toe is not None else 0.25) - x_heel)
        if x_toe is None:
            x_toe = x_mtp + 0.35 * (x_mtp - x_heel)
        length = x_toe - x_heel
        lat = 1.0 if side == "r" else -1.0  # +Z is to the right in OpenSim foot frames
        z_mid = 0.0
        if len(mk_C) and np.ptp(mk_C[:, 2]) >= 0.04:
            zl = mk_C[:, 2] * lat
            half_f = 0.5 * (zl.max() - zl.min())
            z_mid = 0.5 * (zl.max() + zl.min()) * lat
            half_h = half_f * HEEL_BREADTH_RATIO / FOREFOOT_BREADTH_RATIO
        else:
            half_f = 0.5 * FOREFOOT_BREADTH_RATIO * length
            half_h = 0.5 * HEEL_BREADTH_RATIO * length
        names = ("heel_med", "heel_lat", "meta1", "meta5", "toe")
        p_C = np.array(
            [
                [x_heel, y_sole, z_mid - lat * half_h],
                [x_heel, y_sole, z_mid + lat * half_h],
                [x_mtp, y_sole, z_mid - lat * half_f],
                [x_mtp, y_sole, z_mid + lat * half_f],
                [x_toe, y_sole, z_mid],
            ]
        )
        bodies_ = [calcn] * 4 + [calcn]
        if toes is not None:
            X_WT = model.body_pose(q0, toes)
            p_W = X_WC[:3, :3] @ p_C[4] + X_WC[:3, 3]
            p_C[4] = X_WT[:3, :3].T @ (p_W - X_WT[:3, 3])
            bodies_[4] = toes
        out.append(ContactSpec(side, calcn, names, tuple(bodies_), p_C))
    return out
