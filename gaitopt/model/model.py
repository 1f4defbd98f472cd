"""The :class:`Model` object: a Drake ``MultibodyPlant`` plus the names and maps later stages need.

Coordinates
-----------
gaitopt works in *independent coordinates* ``q`` (shape ``(nq,)``, or ``(T, nq)`` time-first),
named and signed as OpenSim names them (``pelvis_tilt``, ``hip_flexion_r``, ``knee_angle_r``...),
in rad for rotations and m for translations.  Every model is built from single-degree-of-freedom
Drake joints (revolute or prismatic, with massless intermediate bodies where a joint has several
DoF), so Drake's positions ``q_d`` equal its velocities' integrals (``v_d = q̇_d``).  A Drake joint is
either

- a coordinate: ``q_d[j] = q[i]``;
- coupled: ``q_d[j] = f(q[i])`` (OpenSim ``CustomJoint`` translations that follow a spline of the
  knee angle, ``CoordinateCouplerConstraint``), with derivatives ``f'`` and ``f''``;
- constant: ``q_d[j] = c`` (OpenSim ``Constant`` functions).

The map ``q -> q_d`` and its Jacobian ``S(q) = ∂q_d/∂q`` are applied here; kinematic Jacobians
are chained through ``S`` and generalized forces are projected by virtual work
(``τ = Sᵀ τ_d``), which is what OpenSim reports for a ``CustomJoint`` coordinate.

Stages never touch the plant directly: they call the batch methods below.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Callable, Literal, Sequence

import numpy as np

from gaitopt.errors import ModelError

__all__ = ["Coordinate", "DependentDof", "MarkerSpec", "ContactSpec", "ExternalWrench", "Model"]


_GAIT2392_JOINT_OF_CHILD = {"pelvis": "ground_pelvis", "torso": "back"}
for _s in ("r", "l"):
    _GAIT2392_JOINT_OF_CHILD.update({f"femur_{_s}": f"hip_{_s}", f"tibia_{_s}": f"knee_{_s}", f"talus_{_s}": f"ankle_{_s}", f"calcn_{_s}": f"subtalar_{_s}", f"toes_{_s}": f"mtp_{_s}"})


class _MarkerGroups:
    """Markers grouped by body (opaque; from :meth:`Model.marker_groups`)."""

    __slots__ = ("n", "items", "perm")

    def __init__(self, n, items, perm):
        self.n = n
        self.items = items  # (frame, rows3 slice, rows slice, p_BM (3, k), marker indices)
        self.perm = perm  # None when markers are already grouped in order

    def __iter__(self):  # tuple view (frame, marker indices, p_BM (3, k))
        return iter([(fr, ix, pts) for fr, _, _, pts, ix in self.items])


@dataclass(frozen=True)
class Coordinate:
    """One independent coordinate.

    Attributes
    ----------
    name : str
        OpenSim-style name, e.g. ``"knee_angle_r"``.
    joint : str
        Name of the single-DoF Drake joint carrying it.
    unit : {"rad", "m"}
    lower, upper : float
        Range (rad or m); ``-inf``/``inf`` when unbounded.
    default : float
        Default value (rad or m).
    locked : bool
        OpenSim ``locked``: IK keeps it at ``default``.
    clamped : bool
        OpenSim ``clamped``: the range is a hard limit (IK bounds); otherwise informative.
    """

    name: str
    joint: str
    unit: Literal["rad", "m"]
    lower: float = -np.inf
    upper: float = np.inf
    default: float = 0.0
    locked: bool = False
    clamped: bool = False


@dataclass(frozen=True)
class DependentDof:
    """A Drake single-DoF joint whose position is a function of one coordinate (or constant).

    Attributes
    ----------
    joint : str
        Drake joint name.
    independent : str or None
        Name of the coordinate it follows; ``None`` for a constant.
    f, df, d2f : callable
        Vectorised ``f(θ)``, ``f'(θ)``, ``f''(θ)`` taking and returning arrays of the same shape.
    scalar : callable, optional
        ``scalar(θ: float) -> (f, f', f'')`` as floats: a fast path for single frames (IK
        iterations).  Default: derived from the vectorised callables.
    """

    joint: str
    independent: str | None
    f: Callable[[np.ndarray], np.ndarray]
    df: Callable[[np.ndarray], np.ndarray]
    d2f: Callable[[np.ndarray], np.ndarray]
    scalar: Callable[[float], tuple] | None = None

    def value3(self, theta: float) -> tuple:
        """``(f, f', f'')`` at one angle/length ``theta`` (floats)."""
        if self.scalar is not None:
            return self.scalar(theta)
        a = np.array([theta], dtype=float)
        return float(self.f(a)[0]), float(self.df(a)[0]), float(self.d2f(a)[0])


@dataclass(frozen=True)
class MarkerSpec:
    """A marker fixed on a body.

    Attributes
    ----------
    name : str
    body : str
        Drake body name.
    p_BM : ndarray, shape (3,)
        Position of marker M in body frame B, m.
    fixed : bool
        OpenSim ``fixed`` flag (calibration does not move it).
    """

    name: str
    body: str
    p_BM: np.ndarray
    fixed: bool = False


@dataclass(frozen=True)
class ContactSpec:
    """Sole contact points of one foot, for contact detection and the GRF stage.

    Attributes
    ----------
    side : {"r", "l"}
    body : str
        Drake body the loads are applied to (e.g. ``calcn_r``); the points may lie on it or
        on ``point_bodies``.
    point_names : tuple of str, length C
    point_bodies : tuple of str, length C
        Body each point is fixed to (heel points on the calcaneus, toe points may be on ``toes``).
    p_BC : ndarray, shape (C, 3)
        Point positions in their body frames, m.
    """

    side: Literal["r", "l"]
    body: str
    point_names: tuple
    point_bodies: tuple
    p_BC: np.ndarray


@dataclass(frozen=True)
class ExternalWrench:
    """A time series of external loads applied to one body.

    Attributes
    ----------
    body : str
        Drake body name.
    p_WP : ndarray, shape (T, 3)
        Application point in world, m (e.g. the CoP). NaN rows mean no load.
    f_P_W : ndarray, shape (T, 3)
        Force at P, world frame, N.
    tau_W : ndarray, shape (T, 3)
        Torque 3-vector applied at P (besides the force), world frame, N·m; for a foot load
        ``[0, 0, free moment]`` (the scalar ``ContactLoads.free_moment``).
    """

    body: str
    p_WP: np.ndarray
    f_P_W: np.ndarray
    tau_W: np.ndarray


class Model:
    """A humanoid (or any tree of single-DoF joints) for IK, GRF and inverse dynamics.

    Construct through :func:`gaitopt.model.load_model`; the constructor only stores and indexes
    what it is given.

    Parameters
    ----------
    plant : pydrake.multibody.plant.MultibodyPlant
        Finalized plant whose joints are all single-DoF (revolute, prismatic) or welds.
    coordinates : sequence of Coordinate
        Independent coordinates in gaitopt's order.
    dependents : sequence of DependentDof
        Every other non-weld Drake joint.
    markers : sequence of MarkerSpec
    contacts : sequence of ContactSpec
    floating_coordinates : sequence of str
        The six coordinates of the root joint (pelvis), whose generalized forces are the residuals:
        three translations then three rotations are *not* assumed; order is the model's.
    name : str
    source : str
        Path or shipped name it came from.
    metadata : dict, optional
        Free-form facts about the source (format, gravity in the file's frame, eliminated coupled
        coordinates, ``R_WG`` the rotation from the file's ground to world...).
    joint_centers : mapping, optional
        ``joint name -> (body, p_BJ)``: the centre of each anatomical joint as a point fixed on the
        child body (OpenSim: the joint's child-frame origin).  Default: the child-frame origin of
        every Drake joint whose child body has mass, named after the OpenSim gait2392 joint when the
        child body has a gait2392 name (``femur_r`` -> ``hip_r``, ``tibia_r`` -> ``knee_r``, ``talus_r``
        -> ``ankle_r``, ``calcn_r`` -> ``subtalar_r``, ``toes_r`` -> ``mtp_r``, ``torso`` -> ``back``,
        ``pelvis`` -> ``ground_pelvis``), otherwise after the Drake joint.
    """

    def __init__(
        self,
        plant,
        *,
        coordinates: Sequence[Coordinate],
        dependents: Sequence[DependentDof] = (),
        markers: Sequence[MarkerSpec] = (),
        contacts: Sequence[ContactSpec] = (),
        floating_coordinates: Sequence[str] = (),
        name: str = "model",
        source: str = "",
        metadata: dict | None = None,
        joint_centers: dict | None = None,
        body_inertias: dict | None = None,
    ):
        from pydrake.multibody.tree import JacobianWrtVariable

        self._JacobianWrtVariable = JacobianWrtVariable
        self.plant = plant
        self.name = name
        self.source = source
        self.metadata = dict(metadata or {})
        self.coordinates = tuple(coordinates)
        self.dependents = tuple(dependents)
        self.markers = tuple(markers)
        self.contacts = {c.side: c for c in contacts}
        self.floating_coordinates = tuple(floating_coordinates)
        # Drake's state for this model's calls: the constructing thread's context, and a clone of it for any other
        # thread (``_context``), so that threads sharing one model (a Dask worker's, a user's pool) do not set each
        # other's positions between two Drake calls
        self._context_owner = (threading.get_ident(), plant.CreateDefaultContext())
        self._thread_contexts = threading.local()
        self._memo = {}  # (kind, shape, bytes of q) -> result, see _remember
        self._body_inertias = {}
        for b, (m, com, I_cm) in (body_inertias or {}).items():
            self._set_body_inertia(b, float(m), np.asarray(com, float).reshape(3), np.asarray(I_cm, float).reshape(3, 3), source or name)
        self.nq_drake = plant.num_positions()
        if plant.num_velocities() != self.nq_drake:
            raise ModelError(f"{source or name}: every Drake joint must be single-DoF (found nq={plant.num_positions()} != nv={plant.num_velocities()})")
        self.coordinate_names = tuple(c.name for c in self.coordinates)
        if len(set(self.coordinate_names)) != len(self.coordinate_names):
            raise ModelError(f"{source or name}: duplicate coordinate names")
        self._coord_index = {n: i for i, n in enumerate(self.coordinate_names)}
        for f in self.floating_coordinates:
            if f not in self._coord_index:
                raise ModelError(f"{source or name}: floating coordinate {f!r} is not a coordinate")
        # Drake position index of each joint.
        self._joint_q = {}
        for ji in plant.GetJointIndices():
            j = plant.get_joint(ji)
            if j.num_positions() == 1:
                self._joint_q[j.name()] = j.position_start()
            elif j.num_positions() > 1:
                raise ModelError(f"{source or name}: joint {j.name()!r} has {j.num_positions()} DoF; only single-DoF joints are supported")
        self._coord_dq = np.array([self._joint_q[c.joint] for c in self.coordinates], dtype=int)
        covered = set(self._coord_dq.tolist()) | {self._joint_q[d.joint] for d in self.dependents}
        if covered != set(range(self.nq_drake)):
            missing = [n for n, k in self._joint_q.items() if k not in covered]
            raise ModelError(f"{source or name}: Drake joints {missing} are neither coordinates nor dependent")
        self._dep = [(self._joint_q[d.joint], None if d.independent is None else self._coord_index[d.independent], d) for d in self.dependents]
        self.coordinate_units = tuple(c.unit for c in self.coordinates)
        self.lower = np.array([c.lower for c in self.coordinates], dtype=float)
        self.upper = np.array([c.upper for c in self.coordinates], dtype=float)
        self.default_q = np.array([c.default for c in self.coordinates], dtype=float)
        self.locked = np.array([c.locked for c in self.coordinates], dtype=bool)
        self.marker_names = tuple(m.name for m in self.markers)
        self._marker_index = {n: i for i, n in enumerate(self.marker_names)}
        self.total_mass = float(plant.CalcTotalMass(self._context))
        self.gravity_W = np.asarray(plant.gravity_field().gravity_vector(), dtype=float).copy()
        self._world = plant.world_frame()
        self._body_frames = {}
        self._ctor = dict(coordinates=self.coordinates, dependents=self.dependents, markers=self.markers, contacts=tuple(self.contacts.values()),
                          floating_coordinates=self.floating_coordinates, name=name, source=source, metadata=self.metadata,
                          body_inertias=dict(self._body_inertias))
        self._kV = JacobianWrtVariable.kV
        self._zero3 = np.zeros(3)
        if joint_centers is None:
            joint_centers = {}
            for ji in plant.GetJointIndices():
                j = plant.get_joint(ji)
                child = j.child_body()
                if j.parent_body().index() == plant.world_body().index() and j.num_positions() == 0:
                    continue
                if child.default_mass() > 0:
                    name = _GAIT2392_JOINT_OF_CHILD.get(child.name(), j.name())
                    joint_centers[name] = (child.name(), j.frame_on_child().GetFixedPoseInBodyFrame().translation().copy())
        self._joint_centers = {n: (b, np.asarray(p, dtype=float).reshape(3)) for n, (b, p) in joint_centers.items()}
        self._ctor["joint_centers"] = self._joint_centers
        self.joint_center_names = tuple(self._joint_centers)
        from pydrake.multibody.tree import BodyIndex

        massive = tuple(plant.get_body(BodyIndex(i)).name() for i in range(1, plant.num_bodies()) if plant.get_body(BodyIndex(i)).default_mass() > 0)
        self.body_names = tuple(self.metadata.get("body_names", massive))
        self._S_base = np.zeros((self.nq_drake, self.nq))
        self._S_base[self._coord_dq, np.arange(self.nq)] = 1.0
        self._dep_coupled = [(k, i, d) for k, i, d in self._dep if i is not None]
        self._dep_const = [(k, d.value3(0.0)[0]) for k, i, d in self._dep if i is None]
        self._dep_fast = [(k, i, d.scalar if d.scalar is not None else d.value3) for k, i, d in self._dep_coupled]
        self._marker_groups = self._group(self.markers)
        self._contact_groups_cache = None  # built by the first contact_positions

    # ----------------------------------------------------------------- helpers
    @property
    def nq(self) -> int:
        """Number of independent coordinates."""
        return len(self.coordinates)

    @property
    def coordinate_drake_indices(self) -> np.ndarray:
        """Drake position index of each independent coordinate, shape (nq,) int: ``q_d[idx] = q``."""
        return self._coord_dq

    @property
    def dependent_maps(self) -> list:
        """``[(drake_index, coordinate_index or None, DependentDof), ...]``: ``q_d[k] = f(q[i])`` (None: constant)."""
        return list(self._dep)

    def floating_base_body(self) -> str:
        """Name of the body moved by the floating coordinates (the pelvis of a humanoid).

        It is the child body of the floating joint that is not the parent of another floating joint
        (the end of the ground-to-pelvis chain).

        Returns
        -------
        str
            Drake body name.

        Raises
        ------
        gaitopt.errors.ModelError
            No floating coordinates, or they do not form one chain ending at a body.
        """
        if len(self.floating_coordinates) == 0:
            raise ModelError(f"{self.source or self.name}: the model has no floating coordinates")
        joints = [self.plant.GetJointByName(self.coordinates[self.coordinate_index(c)].joint) for c in self.floating_coordinates]
        parents = {j.parent_body().index() for j in joints}
        ends = {j.child_body().name() for j in joints if j.child_body().index() not in parents}
        if len(ends) != 1:
            raise ModelError(f"{self.source or self.name}: floating coordinates {self.floating_coordinates} do not form one chain "
                             f"ending at a body (ends: {sorted(ends)})")
        return ends.pop()

    def coordinate_index(self, name: str) -> int:
        """Index of a coordinate by name (raises :class:`ModelError` naming the model)."""
        try:
            return self._coord_index[name]
        except KeyError:
            raise ModelError(f"{self.source or self.name}: no coordinate {name!r}; coordinates are {', '.join(self.coordinate_names)}") from None

    def marker_index(self, name: str) -> int:
        """Index of a marker by name."""
        try:
            return self._marker_index[name]
        except KeyError:
            raise ModelError(f"{self.source or self.name}: no marker {name!r}") from None

    def body_frame(self, body: str):
        """Drake body frame by body name (cached)."""
        fr = self._body_frames.get(body)
        if fr is None:
            try:
                fr = self.plant.GetBodyByName(body).body_frame()
            except RuntimeError:
                raise ModelError(f"{self.source or self.name}: no body {body!r}") from None
            self._body_frames[body] = fr
        return fr

    def _group(self, markers):
        groups = {}
        for i, m in enumerate(markers):
            groups.setdefault(m.body, []).append(i)
        items = []
        order = []
        start = 0
        for b, ix in groups.items():
            k = len(ix)
            items.append((self.body_frame(b), slice(3 * start, 3 * (start + k)), slice(start, start + k), np.array([markers[i].p_BM for i in ix], dtype=float).T.copy(), np.array(ix)))
            order.extend(ix)
            start += k
        order = np.array(order, dtype=int)
        perm = None
        if not np.array_equal(order, np.arange(len(order))):
            perm = np.empty_like(order)
            perm[order] = np.arange(len(order))  # row of marker i in group order
        return _MarkerGroups(len(markers), items, perm)

    @staticmethod
    def _as_batch(q, n):
        q = np.asarray(q, dtype=float)
        single = q.ndim == 1
        q = np.atleast_2d(q)
        if q.shape[1] != n:
            raise ValueError(f"expected coordinates of shape (T, {n}), got {q.shape}")
        return q, single

    # ------------------------------------------------------- coordinate maps
    def drake_positions(self, q: np.ndarray) -> np.ndarray:
        """Drake positions ``q_d`` from independent coordinates.

        Parameters
        ----------
        q : ndarray, shape (nq,) or (T, nq)

        Returns
        -------
        ndarray, shape (nq_drake,) or (T, nq_drake)
        """
        q = np.asarray(q, dtype=float)
        if q.ndim == 1 and q.shape[0] == self.nq:
            return self._drake_positions_one(q)[0]
        qb, single = self._as_batch(q, self.nq)
        qd = np.zeros((len(qb), self.nq_drake))
        qd[:, self._coord_dq] = qb
        for k, i, d in self._dep:
            qd[:, k] = d.f(qb[:, i]) if i is not None else d.f(np.zeros(len(qb)))
        return qd[0] if single else qd

    def drake_map_jacobian(self, q: np.ndarray) -> np.ndarray:
        """``S(q) = ∂q_d/∂q``, shape (nq_drake, nq) for one frame ``q`` of shape (nq,)."""
        S = self._S_base.copy()
        if self._dep_fast:
            q = np.asarray(q, dtype=float)
            for k, i, sc in self._dep_fast:
                S[k, i] = sc(float(q[i]))[1]
        return S

    def drake_state(self, q, qd, qdd=None):
        """Drake positions, velocities and accelerations from independent ones.

        Parameters
        ----------
        q, qd, qdd : ndarray, shape (T, nq)
            Coordinates (rad, m), their rates and second derivatives.

        Returns
        -------
        tuple of ndarray, each shape (T, nq_drake)
            ``q_d``, ``v_d = S q̇``, ``v̇_d = S q̈ + f'' q̇²`` (the last only when ``qdd`` is given).
        """
        qb, _ = self._as_batch(q, self.nq)
        vb, _ = self._as_batch(qd, self.nq)
        q_d = self.drake_positions(qb)
        v_d = np.zeros_like(q_d)
        v_d[:, self._coord_dq] = vb
        a_d = None
        if qdd is not None:
            ab, _ = self._as_batch(qdd, self.nq)
            a_d = np.zeros_like(q_d)
            a_d[:, self._coord_dq] = ab
        for k, i, d in self._dep:
            if i is None:
                continue
            th = qb[:, i]
            v_d[:, k] = d.df(th) * vb[:, i]
            if a_d is not None:
                a_d[:, k] = d.df(th) * ab[:, i] + d.d2f(th) * vb[:, i] ** 2
        return (q_d, v_d, a_d) if qdd is not None else (q_d, v_d)

    def set_coordinates(self, q: np.ndarray, qd: np.ndarray | None = None):
        """Set the internal context to one frame; returns the Drake context (read-only use)."""
        self.plant.SetPositions(self._context, self.drake_positions(q))
        if qd is not None:
            _, v = self.drake_state(q[None], qd[None])
            self.plant.SetVelocities(self._context, v[0])
        return self._context

    # -------------------------------------------------------------- kinematics
    def points_positions(self, q: np.ndarray, bodies: Sequence[str], p_BP: np.ndarray) -> np.ndarray:
        """World positions of points fixed on bodies, for a batch of frames.

        Parameters
        ----------
        q : ndarray, shape (T, nq) or (nq,)
        bodies : sequence of str, length P
        p_BP : ndarray, shape (P, 3), m

        Returns
        -------
        ndarray, shape (T, P, 3) (or (P, 3) for a single frame), m, world frame.
        """
        qb, single = self._as_batch(q, self.nq)
        specs = [MarkerSpec(f"p{i}", b, np.asarray(p, float)) for i, (b, p) in enumerate(zip(bodies, np.asarray(p_BP, float)))]
        groups = self._group(specs)
        out = self._fk(qb, groups, len(specs))
        return out[0] if single else out

    def _fk(self, qb, groups, n):
        plant, ctx, W = self.plant, self._context, self._world
        q_d = self.drake_positions(qb)
        # Rows in group order (each group a contiguous slice), put in point order once at the end.
        out = np.empty((len(qb), n, 3))
        items = [(frame, s1, pts) for frame, _, s1, pts, _ in groups.items]
        for t in range(len(qb)):
            plant.SetPositions(ctx, q_d[t])
            o = out[t]
            for frame, s1, pts in items:
                o[s1] = plant.CalcPointsPositions(ctx, frame, pts, W).T
        return out if groups.perm is None else np.ascontiguousarray(out[:, groups.perm])  # C order, as callers always had it

    def marker_positions(self, q: np.ndarray) -> np.ndarray:
        """Model marker positions ``p_WM``.

        Parameters
        ----------
        q : ndarray, shape (T, nq) or (nq,)

        Returns
        -------
        ndarray, shape (T, M, 3) or (M, 3), m, world frame; M in ``marker_names`` order.
        """
        qb, single = self._as_batch(q, self.nq)
        out = self._fk(qb, self._marker_groups, len(self.markers))
        return out[0] if single else out

    def marker_positions_and_jacobian(self, q: np.ndarray, groups=None):
        """Marker positions and their Jacobian with respect to the independent coordinates (one frame).

        One Drake call per body carrying markers (``CalcJacobianTranslationalVelocity`` for all its
        markers at once, which also yields their positions), chained through the coupling map ``S``.

        Parameters
        ----------
        q : ndarray, shape (nq,)
        groups : optional
            Precomputed marker grouping from :meth:`marker_groups` (a subset of markers).

        Returns
        -------
        p_WM : ndarray, shape (M, 3), m
        J : ndarray, shape (M, 3, nq)
            ``∂p_WM/∂q`` (m/rad or m/m), chained through couplings.
        """
        groups = self._marker_groups if groups is None else groups
        n = groups.n
        plant, ctx, W = self.plant, self._context, self._world
        q = np.asarray(q, dtype=float)
        q_d, dvals = self._drake_positions_one(q)
        plant.SetPositions(ctx, q_d)
        Jd = np.empty((3 * n, self.nq_drake))
        p = np.empty((n, 3))
        kV = self._kV
        for frame, s3, s1, pts, _ in groups.items:
            Jd[s3] = plant.CalcJacobianTranslationalVelocity(ctx, kV, frame, pts, W, W)
            p[s1] = plant.CalcPointsPositions(ctx, frame, pts, W).T
        J = Jd[:, self._coord_dq]
        for (k, i, _), dv in zip(self._dep_fast, dvals):
            if dv != 0.0:
                J[:, i] += dv * Jd[:, k]
        J = J.reshape(n, 3, self.nq)
        if groups.perm is not None:
            return p[groups.perm], J[groups.perm]
        return p, J

    def _drake_positions_one(self, q):
        """Drake positions for one frame and the couplings' ``f'`` (fast scalar path)."""
        q_d = np.empty(self.nq_drake)
        q_d[self._coord_dq] = q
        for k, c in self._dep_const:
            q_d[k] = c
        dvals = []
        for k, i, sc in self._dep_fast:
            v, dv, _ = sc(float(q[i]))
            q_d[k] = v
            dvals.append(dv)
        return q_d, dvals

    def marker_groups(self, markers: Sequence[MarkerSpec] | None = None):
        """Precompute a marker grouping (by body) for :meth:`marker_positions_and_jacobian`.

        Parameters
        ----------
        markers : sequence of MarkerSpec, optional
            Defaults to the model's markers; pass a subset or moved markers (calibration).
        """
        return self._group(self.markers if markers is None else markers)

    def contact_positions(self, q: np.ndarray) -> dict:
        """Sole contact point positions per foot.

        Parameters
        ----------
        q : ndarray, shape (T, nq)

        Returns
        -------
        dict
            ``side -> ndarray (T, C, 3)``, m, world frame.
        """
        qb, _ = self._as_batch(np.atleast_2d(q), self.nq)
        if not self.contacts:
            return {}
        groups, rows = self._contact_groups()
        out = self._remembered("contacts", qb)
        if out is None:
            out = self._fk(qb, groups, groups.n)  # every side's points in one pass over the frames
            self._remember("contacts", qb, out)
        return {s: out[:, r].copy() for s, r in rows.items()}  # copies: the caller's to change

    _REMEMBERED = 8
    """Results kept per model by :meth:`_remember` (the stages of one trial ask again for the same frames)."""

    @property
    def _context(self):
        """The calling thread's Drake context of this model (its parameters: masses and inertias as constructed)."""
        owner, ctx = self._context_owner
        if threading.get_ident() == owner:
            return ctx
        mine = getattr(self._thread_contexts, "ctx", None)
        if mine is None:
            mine = self._thread_contexts.ctx = ctx.Clone()
        return mine

    def _remembered(self, kind: str, qb: np.ndarray):
        """A result :meth:`_remember` kept for exactly these coordinates (the same bytes), else None; the caller copies it."""
        return self._memo.get((kind, qb.shape, qb.tobytes()))

    def _remember(self, kind: str, qb: np.ndarray, value: np.ndarray) -> None:
        """Keep ``value``, computed from ``qb`` alone (kinematics of this model's plant and context), for :meth:`_remembered`."""
        if len(self._memo) >= self._REMEMBERED:
            try:  # the oldest (another thread may have just dropped it)
                self._memo.pop(next(iter(self._memo)), None)
            except (StopIteration, RuntimeError):
                pass
        self._memo[(kind, qb.shape, qb.tobytes())] = value

    def _contact_groups(self):
        """Every side's contact points grouped as :meth:`points_positions` groups each side (the same Drake
        calls, one after the other), and the rows of each side; built once per model."""
        cached = self._contact_groups_cache
        if cached is None:
            items, rows, start = [], {}, 0
            for s, c in self.contacts.items():
                specs = [MarkerSpec(f"p{i}", b, np.asarray(p, float)) for i, (b, p) in enumerate(zip(c.point_bodies, np.asarray(c.p_BC, float)))]
                g = self._group(specs)
                k0 = 0
                for frame, _, s1, pts, ix in g.items:
                    k = s1.stop - s1.start
                    items.append((frame, None, slice(start + k0, start + k0 + k), pts, start + np.asarray(ix)))
                    k0 += k
                n = len(specs)
                rows[s] = (start, n, g.perm)
                start += n
            perm = np.concatenate([np.arange(n) + st if p is None else p + st for st, n, p in rows.values()])
            groups = _MarkerGroups(start, items, None if np.array_equal(perm, np.arange(start)) else perm)
            cached = (groups, {s: slice(st, st + n) for s, (st, n, _) in rows.items()})
            self._contact_groups_cache = cached
        return cached

    def com_position(self, q: np.ndarray) -> np.ndarray:
        """Whole-body centre of mass ``p_WCom``, shape (T, 3) (or (3,)), m."""
        qb, single = self._as_batch(q, self.nq)
        out = self._remembered("com", qb)
        if out is None:
            q_d = self.drake_positions(qb)
            out = np.empty((len(qb), 3))
            for t in range(len(qb)):
                self.plant.SetPositions(self._context, q_d[t])
                out[t] = self.plant.CalcCenterOfMassPositionInWorld(self._context)
            self._remember("com", qb, out)
        out = out.copy()
        return out[0] if single else out

    def spatial_momentum(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Whole-body spatial momentum about the world origin, expressed in world.

        Parameters
        ----------
        q, qd : ndarray, shape (T, nq)

        Returns
        -------
        ndarray, shape (T, 6)
            ``[h_WWo_W (3, kg·m²/s), l_W (3, kg·m/s)]`` angular then linear (Drake's order).
        """
        qb, _ = self._as_batch(q, self.nq)
        q_d, v_d = self.drake_state(qb, qd)
        out = np.empty((len(qb), 6))
        o = np.zeros(3)
        for t in range(len(qb)):
            self.plant.SetPositions(self._context, q_d[t])
            self.plant.SetVelocities(self._context, v_d[t])
            L = self.plant.CalcSpatialMomentumInWorldAboutPoint(self._context, o)
            out[t, :3] = L.rotational()
            out[t, 3:] = L.translational()
        return out

    def body_pose(self, q: np.ndarray, body: str) -> np.ndarray:
        """Pose ``X_WB`` of a body for one frame.

        Parameters
        ----------
        q : ndarray, shape (nq,)
        body : str

        Returns
        -------
        ndarray, shape (4, 4)
            Homogeneous transform (rotation ``R_WB``, translation ``p_WBo`` in m).
        """
        frame = self.body_frame(body)
        self.plant.SetPositions(self._context, self.drake_positions(np.asarray(q, dtype=float)))
        return frame.CalcPoseInWorld(self._context).GetAsMatrix4()

    def joint_centers(self, q: np.ndarray) -> dict:
        """World positions of every joint centre (child-frame origin of each anatomical joint).

        Parameters
        ----------
        q : ndarray, shape (T, nq) or (nq,)

        Returns
        -------
        dict
            ``joint name -> ndarray (T, 3)`` (or (3,) for a single frame), m, world frame; names in
            ``joint_center_names`` (OpenSim joint names such as ``hip_r``, ``knee_r``, ``ankle_r`` for
            imported models).
        """
        names = self.joint_center_names
        bodies = [self._joint_centers[n][0] for n in names]
        pts = np.array([self._joint_centers[n][1] for n in names]).reshape(-1, 3)
        P = self.points_positions(q, bodies, pts)
        if P.ndim == 2:
            return {n: P[i] for i, n in enumerate(names)}
        return {n: P[:, i] for i, n in enumerate(names)}

    def eliminated_coordinates(self, q: np.ndarray) -> dict:
        """Values of coordinates eliminated by couplings (OpenSim ``CoordinateCouplerConstraint``).

        Parameters
        ----------
        q : ndarray, shape (T, nq) or (nq,)

        Returns
        -------
        dict
            ``name -> ndarray (T,)`` (or float), in the coupled coordinate's unit; e.g. Rajagopal's
            ``knee_angle_r_beta``, for writing OpenSim motion files that carry them.
        """
        qb, single = self._as_batch(q, self.nq)
        out = {}
        for name, spec in self.metadata.get("coupled_coordinates", {}).items():
            v = np.asarray(spec["function"].f(qb[:, self.coordinate_index(spec["independent"])]), dtype=float)
            out[name] = float(v[0]) if single else v
        return out

    def to_opensim_generalized_forces(self, q: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Convert generalized forces to the quantities OpenSim's ID tool reports for ball-type joints.

        gaitopt's ``tau`` is conjugate to the coordinates' rates (power ``τ·q̇``).  For OpenSim
        ``BallJoint`` and ``FreeJoint`` rotations, whose generalized speeds are angular-velocity
        components in the parent frame F, OpenSim reports the joint moment ``M_F = E⁻ᵀ τ`` instead
        (``ω_F = E(q) q̇`` for the X-Y-Z body-fixed angles).  Every other coordinate is returned
        unchanged (for CustomJoint, Pin, Gimbal, Universal, Planar and Slider joints the two agree).

        Parameters
        ----------
        q : ndarray, shape (T, nq) or (nq,)
        tau : ndarray, same shape
            Generalized forces from :meth:`inverse_dynamics` (N·m, N).

        Returns
        -------
        ndarray, same shape as ``tau``
        """
        groups = self.metadata.get("ball_rotations", ())
        tau = np.array(tau, dtype=float, copy=True)
        if not groups:
            return tau
        qb, single = self._as_batch(q, self.nq)
        tb = np.atleast_2d(tau)
        for names in groups:
            ix = [self.coordinate_index(n) for n in names]
            for t in range(len(qb)):
                a, b = qb[t, ix[0]], qb[t, ix[1]]
                ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
                # columns: e_x, Rx(a) e_y, Rx(a) Ry(b) e_z
                E = np.array([[1.0, 0.0, sb], [0.0, ca, -sa * cb], [0.0, sa, ca * cb]])
                tb[t, ix] = np.linalg.solve(E.T, tb[t, ix])
        return tb[0] if single else tb

    def coordinate_limits(self) -> dict:
        """``coordinate name -> (lower, upper)`` in rad or m (``±inf`` when unbounded)."""
        return {c.name: (c.lower, c.upper) for c in self.coordinates}

    def _set_body_inertia(self, body, m, com, I_cm, where):
        from pydrake.multibody.tree import RotationalInertia, SpatialInertia

        try:
            b = self.plant.GetBodyByName(body)
        except RuntimeError:
            raise ModelError(f"{where}: no body {body!r} to set the inertia of") from None
        if not (np.isfinite(m) and m >= 0 and np.all(np.isfinite(com)) and np.all(np.isfinite(I_cm))):
            raise ModelError(f"{where}: body {body!r}: mass, centre of mass and inertia must be finite (mass >= 0)")
        I = RotationalInertia(I_cm[0, 0], I_cm[1, 1], I_cm[2, 2], I_cm[0, 1], I_cm[0, 2], I_cm[1, 2])
        b.SetSpatialInertiaInBodyFrame(self._context, SpatialInertia.MakeFromCentralInertia(m, com, I))
        self._memo.clear()  # the centre of mass moves
        self._body_inertias[body] = (m, com.copy(), I_cm.copy())

    def body_inertia(self, body: str) -> tuple:
        """Mass properties of one body as this model uses them (its own values, not the file's if changed).

        Parameters
        ----------
        body : str
            Drake body name.

        Returns
        -------
        mass : float
            kg.
        p_BoBcm_B : ndarray, shape (3,)
            Centre of mass in the body frame, m.
        I_BBcm_B : ndarray, shape (3, 3)
            Rotational inertia about the centre of mass, body frame, kg·m².
        """
        b = self.body_frame(body).body()
        M = b.CalcSpatialInertiaInBodyFrame(self._context)
        com = np.asarray(M.get_com(), float).copy()
        I_cm = M.Shift(com).CalcRotationalInertia().CopyToFullMatrix3()
        return float(M.get_mass()), com, np.asarray(I_cm, float)

    def with_body_inertias(self, changes: dict) -> "Model":
        """A model sharing this plant with other masses, centres of mass or inertias of some bodies.

        The values live in the new model's own context (the plant and this model are unchanged);
        every method of the new model (inverse dynamics, centre of mass, momentum) uses them.

        Parameters
        ----------
        changes : dict
            ``body name -> (mass kg, p_BoBcm_B (3,) m, I_BBcm_B (3, 3) kg·m²)``; an entry may give
            None for any of the three to keep this model's value.

        Returns
        -------
        Model
            ``total_mass`` recomputed.
        """
        inertias = dict(self._body_inertias)
        for body, (m, com, I_cm) in changes.items():
            m0, c0, I0 = self.body_inertia(body)
            inertias[body] = (m0 if m is None else float(m), c0 if com is None else np.asarray(com, float), I0 if I_cm is None else np.asarray(I_cm, float))
        return self._replace(body_inertias=inertias)

    def _replace(self, **changes) -> "Model":
        kw = dict(self._ctor)
        kw.update(changes)
        return Model(self.plant, **kw)

    def with_markers(self, markers: Sequence[MarkerSpec] | None = None, *, keep: Sequence[str] | None = None, replace: bool = True) -> "Model":
        """A model sharing this plant with another marker set.

        Parameters
        ----------
        markers : sequence of MarkerSpec, optional
            New markers.  With ``replace=True`` (default) they replace the marker set; with
            ``replace=False`` they are added, a marker of the same name being moved.
        keep : sequence of str, optional
            Keep only these marker names (applied after ``markers``), in the given order.
        replace : bool

        Returns
        -------
        Model
        """
        cur = list(self.markers)
        if markers is not None:
            for m in markers:
                self.body_frame(m.body)
            if replace:
                cur = list(markers)
            else:
                by = {m.name: m for m in cur}
                for m in markers:
                    by[m.name] = m
                cur = list(by.values())
        if keep is not None:
            by = {m.name: m for m in cur}
            missing = [k for k in keep if k not in by]
            if missing:
                raise ModelError(f"{self.source or self.name}: markers {missing} are not in the model")
            cur = [by[k] for k in keep]
        return self._replace(markers=tuple(cur))

    def with_dependents(self, dependents: Sequence[DependentDof]) -> "Model":
        """A model sharing this plant with other coupling functions (e.g. a knee whose translations are frozen).

        Parameters
        ----------
        dependents : sequence of DependentDof
            Must cover the same Drake joints as ``self.dependents``.

        Returns
        -------
        Model
        """
        if {d.joint for d in dependents} != {d.joint for d in self.dependents}:
            raise ModelError(f"{self.source or self.name}: with_dependents needs the same dependent joints {sorted(d.joint for d in self.dependents)}")
        return self._replace(dependents=tuple(dependents))

    def with_contacts(self, contacts: Sequence[ContactSpec]) -> "Model":
        """A model sharing this plant with other contact points (one :class:`ContactSpec` per side)."""
        for c in contacts:
            self.body_frame(c.body)
            for b in c.point_bodies:
                self.body_frame(b)
        return self._replace(contacts=tuple(contacts))

    # ---------------------------------------------------------------- dynamics
    def inverse_dynamics(self, q, qd, qdd, wrenches: Sequence[ExternalWrench] = (), *, gravity: bool = True) -> np.ndarray:
        """Generalized forces that produce the motion under gravity and external wrenches.

        ``τ = Sᵀ [M(q_d) v̇_d + C(q_d, v_d) v_d − τ_g(q_d) − Σ Jᵀ F_ext]`` with Drake's
        ``CalcInverseDynamics``, projected on the independent coordinates by virtual work.

        Parameters
        ----------
        q, qd, qdd : ndarray, shape (T, nq)
            Coordinates and derivatives (rad, rad/s, rad/s² or m, m/s, m/s²).
        wrenches : sequence of ExternalWrench
            External loads; rows whose ``p_WP`` is NaN are treated as no load.
        gravity : bool
            Include gravity (default True).

        Returns
        -------
        ndarray, shape (T, nq)
            N·m for rotational, N for translational coordinates.  The floating coordinates'
            entries are the residual forces and moments.
        """
        from pydrake.multibody.tree import MultibodyForces

        qb, _ = self._as_batch(q, self.nq)
        T = len(qb)
        q_d, v_d, a_d = self.drake_state(qb, qd, qdd)
        plant, ctx, W = self.plant, self._context, self._world
        from pydrake.multibody.math import SpatialForce

        # Per load, for all frames at once: where it acts (finite p_WP) and its moment and force with NaN as 0.
        loads = []
        for w in wrenches:
            p_WP = np.asarray(w.p_WP)
            loads.append((plant.GetBodyByName(w.body), p_WP, np.all(np.isfinite(p_WP), axis=-1), np.nan_to_num(w.tau_W), np.nan_to_num(w.f_P_W)))
        tau = np.empty((T, self.nq))
        forces = MultibodyForces(plant)
        for t in range(T):
            plant.SetPositions(ctx, q_d[t])
            plant.SetVelocities(ctx, v_d[t])
            forces.SetZero()
            if gravity:
                plant.CalcForceElementsContribution(ctx, forces)
            for body, p_WP, acts, tau_W, f_P_W in loads:
                if not acts[t]:
                    continue
                p_WBo = body.EvalPoseInWorld(ctx).translation()
                F = SpatialForce(tau_W[t], f_P_W[t])
                body.AddInForce(ctx, p_WP[t] - p_WBo, F, W, forces)
            tau_d = plant.CalcInverseDynamics(ctx, a_d[t], forces)
            tau[t] = self.drake_map_jacobian(qb[t]).T @ tau_d
        return tau

    def __repr__(self) -> str:
        return f"Model({self.name!r}, nq={self.nq}, markers={len(self.markers)}, mass={self.total_mass:.2f} kg)"
