"""Vectorised forward kinematics and marker Jacobians over many frames at once.

The kinematic tree (joint types, axes, fixed offsets ``X_PF`` / ``X_MC``, parent/child bodies)
is read **once** from the Drake ``MultibodyPlant`` inside a :class:`gaitopt.model.model.Model`;
positions and Jacobians are then evaluated with numpy for a whole batch of frames, which is what
makes frame-batched Gauss-Newton fast.  ``tests/test_ik.py`` checks this path against Drake's
``CalcPointsPositions`` and ``CalcJacobianTranslationalVelocity`` to 1e-12, so the IK is built on
Drake's kinematics, evaluated in batch.

Conventions (Drake monogram): for a joint with parent body P, child body C, inboard frame F
(fixed on P) and outboard frame M (fixed on C), ``X_PC = X_PF · X_FM(q) · X_CM⁻¹``.  A revolute
joint rotates M about the unit axis ``â_F`` (same in F and M) through F's origin; a prismatic one
translates M along ``â_F``.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from gaitopt.errors import ModelError
from gaitopt.frames import skew
from gaitopt.model.model import MarkerSpec

__all__ = ["KinematicTree"]

_MALLOC_TUNED = False


def _tune_malloc() -> None:
    """Keep freed numpy temporaries in the heap instead of returning them to the OS.

    The batched kinematics allocates temporaries of ~0.1-2 MB per joint and iteration.  With
    glibc's defaults, blocks above 128 kB are ``mmap``-ed and unmapped on free, and the page
    faults on every re-allocation cost ~10x the arithmetic (measured: 0.9 ms vs 0.08 ms for one
    (244, 3, 150) subtraction on the 2-core test machine).  Raising ``M_MMAP_THRESHOLD`` /
    ``M_TRIM_THRESHOLD`` (``mallopt``) is process-wide but affects only memory reuse, never
    results.  Applied once, when the first :class:`KinematicTree` is built; a no-op off glibc.
    """
    global _MALLOC_TUNED
    if _MALLOC_TUNED:
        return
    _MALLOC_TUNED = True
    try:
        import ctypes
        import sys

        if not sys.platform.startswith("linux"):
            return
        libc = ctypes.CDLL("libc.so.6")
        M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3
        libc.mallopt(M_MMAP_THRESHOLD, 32 * 1024 * 1024)
        libc.mallopt(M_TRIM_THRESHOLD, 128 * 1024 * 1024)
        libc.mallopt(M_TOP_PAD, 16 * 1024 * 1024)
    except (OSError, AttributeError):  # not glibc: nothing to tune
        return


@dataclass
class _Joint:
    kind: str  # "revolute" | "prismatic" | "weld"
    parent: int  # body slot index (0 = world)
    child: int
    dof: int  # Drake position index, -1 for a weld
    R_PF: np.ndarray
    p_PF: np.ndarray
    R_MC: np.ndarray
    p_CM: np.ndarray  # position of M's origin in C, expressed in C (X_MC = X_CM^-1)
    axis_F: np.ndarray
    K: np.ndarray  # skew(axis)
    K2: np.ndarray
    R_FM_weld: np.ndarray | None = None
    p_FM_weld: np.ndarray | None = None

    def __post_init__(self):
        self.R_PF_is_I = bool(np.array_equal(self.R_PF, np.eye(3)))
        self.R_MC_is_I = bool(np.array_equal(self.R_MC, np.eye(3)))
        self.p_PF_is_0 = not self.p_PF.any()
        self.p_CM_is_0 = not self.p_CM.any()
        nz = np.flatnonzero(self.axis_F)
        self.unit_axis = int(nz[0]) if len(nz) == 1 and abs(abs(self.axis_F[nz[0]]) - 1.0) < 1e-15 else -1
        self.axis_sign = float(np.sign(self.axis_F[nz[0]])) if self.unit_axis >= 0 else 1.0


class KinematicTree:
    """A kinematic tree extracted from a :class:`~gaitopt.model.model.Model`'s Drake plant.

    Parameters
    ----------
    model : gaitopt.model.model.Model
        Every non-weld joint must be single-DoF (as ``Model`` already requires).

    Notes
    -----
    ``body_scale`` (optional, per body and axis) scales the fixed offsets expressed in a body
    (``p_PF`` of the joints whose parent is that body, ``p_CM`` of its own inboard joint) --
    the segment scaling used by calibration.  Marker positions are passed in explicitly, so they can be moved too.
    """

    @property
    def model(self):
        """The model this tree was extracted from (alive while anyone uses the tree through it)."""
        m = self._model_ref()
        if m is None:  # pragma: no cover - a tree is only reached through its live model
            raise ReferenceError("KinematicTree: its model no longer exists")
        return m

    def __init__(self, model):
        _tune_malloc()
        plant = model.plant
        # Weakly: the trees are cached per model in a WeakKeyDictionary (gaitopt.kinematics.ik._tree_for), whose values
        # must not hold their keys alive (each trial's models were kept for good: +1.5 MB per trial in a batch worker)
        try:
            self._model_ref = weakref.ref(model)
        except TypeError:  # not weak-referenceable: then it is not cached either
            self._model_ref = lambda: model
        self.nq_drake = model.nq_drake
        world = plant.world_body()
        joints = [plant.get_joint(ji) for ji in plant.GetJointIndices()]
        by_parent: dict[int, list] = {}
        for j in joints:
            by_parent.setdefault(int(j.parent_body().index()), []).append(j)
        self.body_names = ["world"]
        slot = {int(world.index()): 0}
        self.joints: list[_Joint] = []
        queue = [int(world.index())]
        while queue:
            b = queue.pop(0)
            for j in by_parent.get(b, []):
                c = int(j.child_body().index())
                if c in slot:
                    raise ModelError(f"{model.source or model.name}: body {j.child_body().name()!r} has two inboard joints (kinematic loop)")
                slot[c] = len(self.body_names)
                self.body_names.append(j.child_body().name())
                X_PF = j.frame_on_parent().GetFixedPoseInBodyFrame()
                X_CM = j.frame_on_child().GetFixedPoseInBodyFrame()
                X_MC = X_CM.inverse()
                t = j.type_name()
                if t == "revolute":
                    axis = np.asarray(j.revolute_axis(), float)
                elif t == "prismatic":
                    axis = np.asarray(j.translation_axis(), float)
                elif t == "weld":
                    axis = np.zeros(3)
                else:
                    raise ModelError(f"{model.source or model.name}: joint {j.name()!r} of type {t!r} is not supported by the fast kinematics (revolute, prismatic, weld only)")
                K = skew(axis)
                jj = _Joint(
                    kind=t,
                    parent=slot[b],
                    child=slot[c],
                    dof=j.position_start() if t != "weld" else -1,
                    R_PF=X_PF.rotation().matrix().copy(),
                    p_PF=X_PF.translation().copy(),
                    R_MC=X_MC.rotation().matrix().copy(),
                    p_CM=X_CM.translation().copy(),
                    axis_F=axis,
                    K=K,
                    K2=K @ K,
                )
                if t == "weld":
                    X_FM = j.X_FM()
                    jj.R_FM_weld = X_FM.rotation().matrix().copy()
                    jj.p_FM_weld = X_FM.translation().copy()
                self.joints.append(jj)
                queue.append(c)
        n_bodies = plant.num_bodies()
        if len(self.body_names) != n_bodies:
            missing = [plant.get_body(bi).name() for bi in plant.GetBodyIndices(plant.world_body().model_instance()) if int(bi) not in slot]
            raise ModelError(f"{model.source or model.name}: bodies not reachable from the world through joints: {missing}")
        self._slot = {n: i for i, n in enumerate(self.body_names)}
        # Ancestry: which Drake dofs move each body.
        self.body_dofs = np.zeros((len(self.body_names), self.nq_drake), dtype=bool)
        for jj in self.joints:  # topological order: parent row already complete
            self.body_dofs[jj.child] = self.body_dofs[jj.parent]
            if jj.dof >= 0:
                self.body_dofs[jj.child, jj.dof] = True
        self.dof_joint = {jj.dof: k for k, jj in enumerate(self.joints) if jj.dof >= 0}
        self.is_revolute = np.zeros(self.nq_drake, dtype=bool)
        self.is_prismatic = np.zeros(self.nq_drake, dtype=bool)
        for jj in self.joints:
            if jj.kind == "revolute":
                self.is_revolute[jj.dof] = True
            elif jj.kind == "prismatic":
                self.is_prismatic[jj.dof] = True
        # Coordinate maps (independent -> Drake), taken from the model.
        self._coord_dq = model.coordinate_drake_indices
        self._dep = model.dependent_maps
        self.nq = model.nq
        self._pair_cache: dict = {}
        self._group_cache: dict = {}
        self._recent: dict = {}  # the last answers of :meth:`_points_drake`
        # Batches up to this size go through Drake frame by frame (its C++ costs ~0.2 ms a frame; the numpy
        # tree, :meth:`body_poses`, ~50 numpy calls at any batch size: about 1 ms, so it wins from ~5 frames).
        self.drake_max_batch = 4
        self._build_flat()

    def _build_flat(self):
        """Per-joint constants of the whole-tree evaluation (:meth:`body_poses`).

        Joint k moves body slot k + 1 (bodies are numbered as their inboard joints are met, breadth first).
        Its child's pose in its parent is ``R_PC = A0 + u·A1 + v·A2`` and ``p_PC = c0 + l·e1 - R_PC·p_CM``
        with ``u = sin θ``, ``v = cos θ`` for a revolute joint (``R_FM = I + sin θ K + (1 - cos θ) K²``),
        ``l = q`` for a prismatic one, and ``u = v = l = 0`` otherwise: one vectorised expression for every
        joint.  The world poses then follow by pointer jumping (each body composes with its current ancestor's
        pose and takes that ancestor's ancestor: ``ceil(log2(depth))`` rounds over all bodies at once)
        instead of a Python loop over joints.
        """
        nj = len(self.joints)
        A0 = np.empty((nj, 3, 3))
        A1 = np.zeros((nj, 3, 3))
        A2 = np.zeros((nj, 3, 3))
        c0 = np.empty((nj, 3))
        e1 = np.zeros((nj, 3))
        aP = np.zeros((nj, 3))
        for k, jj in enumerate(self.joints):
            if jj.child != k + 1:  # pragma: no cover - guaranteed by the breadth-first numbering
                raise ModelError("internal: kinematic tree numbering")
            c0[k] = jj.p_PF
            if jj.kind == "revolute":
                A0[k] = jj.R_PF @ (np.eye(3) + jj.K2) @ jj.R_MC
                A1[k] = jj.R_PF @ jj.K @ jj.R_MC
                A2[k] = -(jj.R_PF @ jj.K2 @ jj.R_MC)
                aP[k] = jj.R_PF @ jj.axis_F
            elif jj.kind == "prismatic":
                A0[k] = jj.R_PF @ jj.R_MC
                e1[k] = jj.R_PF @ jj.axis_F
                aP[k] = e1[k]
            else:
                A0[k] = jj.R_PF @ jj.R_FM_weld @ jj.R_MC
                c0[k] = jj.p_PF + jj.R_PF @ jj.p_FM_weld
        self._A0, self._A1, self._A2, self._c0, self._e1, self._aP = A0, A1, A2, c0, e1, aP
        self._jparent = np.array([jj.parent for jj in self.joints], dtype=int)
        self._p_PF = np.array([jj.p_PF for jj in self.joints], float).reshape(nj, 3)
        self._p_CM = np.array([jj.p_CM for jj in self.joints], float).reshape(nj, 3)
        self._weld_offset = c0 - self._p_PF  # R_PF·p_FM of welds, 0 otherwise
        rev = np.array([jj.kind == "revolute" for jj in self.joints])
        pri = np.array([jj.kind == "prismatic" for jj in self.joints])
        self._rev_j = np.flatnonzero(rev)
        self._rev_dof = np.array([self.joints[k].dof for k in self._rev_j], dtype=int)
        self._pri_j = np.flatnonzero(pri)
        self._pri_dof = np.array([self.joints[k].dof for k in self._pri_j], dtype=int)
        self._mov_j = np.flatnonzero(rev | pri)
        self._mov_dof = np.array([self.joints[k].dof for k in self._mov_j], dtype=int)
        # Pointer-jumping ancestors, round by round (slot 0, the world, is its own ancestor).
        anc = np.r_[0, self._jparent]
        rounds = []
        while np.any(anc != 0):
            rounds.append(anc)
            anc = anc[anc]
        self._rounds = rounds

    def _points_drake(self, q, slots, p_BP, jacobian):
        """Small batches: Drake's own ``CalcPointsPositions`` / ``CalcJacobianTranslationalVelocity``."""
        key = (tuple(np.asarray(slots).tolist()), p_BP.tobytes())
        groups = self._group_cache.get(key)
        if groups is None:
            specs = [MarkerSpec(f"p{i}", self.body_names[s], np.asarray(p, float)) for i, (s, p) in enumerate(zip(slots, p_BP))]
            groups = self.model.marker_groups(specs)
            if len(self._group_cache) > 64:
                self._group_cache.clear()
            self._group_cache[key] = groups
        # A solve continued from an earlier one's result (the next key frame, a repair) asks again for the
        # coordinates it ended at: the last few answers are kept (exact bytes of q) and handed out as copies.
        mkey = (key, jacobian, q.shape, q.tobytes())
        kept = self._recent.get(mkey)
        if kept is not None:
            return tuple(x.copy() for x in kept) if jacobian else kept.copy()
        T, P = len(q), len(slots)
        p = np.empty((T, P, 3))
        J = np.empty((T, P, 3, self.nq)) if jacobian else None
        for t in range(T):
            if jacobian:
                p[t], J[t] = self.model.marker_positions_and_jacobian(q[t], groups)
            else:
                p[t] = self.model.marker_positions_and_jacobian(q[t], groups)[0]
        if len(self._recent) >= 8:
            try:  # the oldest (another thread may have just dropped it)
                self._recent.pop(next(iter(self._recent)), None)
            except (StopIteration, RuntimeError):
                pass
        self._recent[mkey] = (p.copy(), J.copy()) if jacobian else p.copy()
        return (p, J) if jacobian else p

    def _pairs(self, slots: tuple):
        """(point, dof) pairs where the dof moves the point, and where each lands in J."""
        cached = self._pair_cache.get(slots)
        if cached is not None:
            return cached
        sl = np.array(slots, dtype=int)
        pm, pk = np.nonzero(self.body_dofs[sl])
        nq = self.nq
        coord_of_dof = -np.ones(self.nq_drake, dtype=int)
        coord_of_dof[self._coord_dq] = np.arange(nq)
        ci = coord_of_dof[pk]
        sel = np.flatnonzero(ci >= 0)
        idx = [(pm[sel] * 3 + c) * nq + ci[sel] for c in range(3)]
        deps = []
        for k, i, _ in self._dep:
            if i is None:
                continue
            sel_k = np.flatnonzero(pk == k)
            if len(sel_k):
                deps.append((sel_k, [(pm[sel_k] * 3 + c) * nq + i for c in range(3)], k, i))
        out = (pm, pk, (sel, idx), deps)
        self._pair_cache[slots] = out
        return out

    # ------------------------------------------------------------------ public
    def body_slot(self, body: str) -> int:
        """Index of a body in :attr:`body_names` (raises :class:`ModelError`)."""
        try:
            return self._slot[body]
        except KeyError:
            raise ModelError(f"{self.model.source or self.model.name}: no body {body!r}") from None

    def drake_positions_and_map(self, q: np.ndarray):
        """Drake positions and the diagonal-plus-coupling map ``S = ∂q_d/∂q`` for a batch.

        Parameters
        ----------
        q : ndarray, shape (T, nq)

        Returns
        -------
        q_d : ndarray, shape (T, nq_drake)
        S : ndarray, shape (T, nq_drake, nq)
        """
        T = len(q)
        q_d = np.zeros((T, self.nq_drake))
        q_d[:, self._coord_dq] = q
        S = np.zeros((T, self.nq_drake, self.nq))
        S[:, self._coord_dq, np.arange(self.nq)] = 1.0
        for k, i, d in self._dep:
            if i is None:
                q_d[:, k] = d.f(np.zeros(T))
            else:
                q_d[:, k] = d.f(q[:, i])
                S[:, k, i] = d.df(q[:, i])
        return q_d, S

    def body_poses(self, q_d: np.ndarray, body_scale: np.ndarray | None = None):
        """World poses of every body and the world axis/origin of every Drake dof.

        Evaluated for every joint at once (see :meth:`_build_flat`); equal to the joint-by-joint
        recursion :meth:`body_poses_reference` to rounding (``tests/test_ik.py`` checks both against
        Drake, and each other with segment scales).

        Parameters
        ----------
        q_d : ndarray, shape (T, nq_drake)
            Drake positions.
        body_scale : ndarray, shape (n_bodies, 3), optional
            Per-body, per-axis scale of fixed offsets expressed in that body.

        Returns
        -------
        R_WB : ndarray, shape (T, n_bodies, 3, 3)
        p_WB : ndarray, shape (T, n_bodies, 3), m
        a_W : ndarray, shape (T, nq_drake, 3)
            Joint axis in world (unit).
        o_W : ndarray, shape (T, nq_drake, 3)
            A point on the joint axis (F's origin), world, m.
        """
        R, p, a, o = self._poses_frames_last(q_d, body_scale)
        return R.transpose(3, 0, 1, 2), p.transpose(2, 0, 1), a.transpose(2, 0, 1), o.transpose(2, 0, 1)

    def _poses_frames_last(self, q_d: np.ndarray, body_scale: np.ndarray | None = None):
        """:meth:`body_poses` with the frames on the last axis: R_WB (nb, 3, 3, T), p_WB (nb, 3, T), a_W, o_W (nqd, 3, T).

        Frames last, every operation is a contiguous vector operation over the frames; the 3×3 products are
        ``numpy.einsum`` without ``optimize`` (its own loops: no BLAS, so no thread-count dependence).
        """
        qT = np.asarray(q_d, float).T  # (nqd, T)
        T = qT.shape[1]
        nj = len(self.joints)
        u = np.zeros((nj, 1, 1, T))
        v = np.zeros((nj, 1, 1, T))
        th = qT[self._rev_dof]
        u[self._rev_j, 0, 0] = np.sin(th)
        v[self._rev_j, 0, 0] = np.cos(th)
        R = np.empty((nj + 1, 3, 3, T))
        R[0] = np.eye(3)[:, :, None]
        R[1:] = self._A0[..., None] + u * self._A1[..., None] + v * self._A2[..., None]
        if body_scale is None:
            p_PF, p_CM, c0 = self._p_PF, self._p_CM, self._c0
        else:
            bs = np.asarray(body_scale, float)
            p_PF = self._p_PF * bs[self._jparent]
            p_CM = self._p_CM * bs[1:]
            c0 = p_PF + self._weld_offset
        p = np.empty((nj + 1, 3, T))
        p[0] = 0.0
        p[1:] = c0[:, :, None] - np.einsum("jikt,jk->jit", R[1:], p_CM)
        if len(self._pri_j):
            p[1 + self._pri_j] += self._e1[self._pri_j][:, :, None] * qT[self._pri_dof][:, None, :]
        # Pointer jumping: X_(anc(b), b) <- X_(anc(anc(b)), anc(b)) · X_(anc(b), b), then anc(b) <- anc(anc(b)).
        for anc in self._rounds:
            Ra = R[anc]
            p = p[anc] + np.einsum("bijt,bjt->bit", Ra, p)
            R = np.einsum("bijt,bjkt->bikt", Ra, R)
        a_W = np.zeros((self.nq_drake, 3, T))
        o_W = np.zeros((self.nq_drake, 3, T))
        mj = self._mov_j
        if len(mj):
            par = self._jparent[mj]
            R_WP = R[par]
            a_W[self._mov_dof] = np.einsum("jikt,jk->jit", R_WP, self._aP[mj])
            o_W[self._mov_dof] = p[par] + np.einsum("jikt,jk->jit", R_WP, p_PF[mj])
        return R, p, a_W, o_W

    def body_poses_reference(self, q_d: np.ndarray, body_scale: np.ndarray | None = None):
        """:meth:`body_poses` by the joint-by-joint recursion ``X_WC = X_WP · X_PF · X_FM(q) · X_MC`` (reference for tests).

        Same parameters and returns as :meth:`body_poses`, computed independently of its flattened whole-tree form.
        """
        T = len(q_d)
        nb = len(self.body_names)
        R_WB = np.empty((T, nb, 3, 3))
        p_WB = np.empty((T, nb, 3))
        R_WB[:, 0] = np.eye(3)
        p_WB[:, 0] = 0.0
        a_W = np.zeros((T, self.nq_drake, 3))
        o_W = np.zeros((T, self.nq_drake, 3))
        for jj in self.joints:
            R_WP = R_WB[:, jj.parent]
            R_WF = R_WP if jj.R_PF_is_I else R_WP @ jj.R_PF
            if jj.p_PF_is_0:
                p_WF = p_WB[:, jj.parent]
            else:
                p_PF = jj.p_PF if body_scale is None else jj.p_PF * body_scale[jj.parent]
                p_WF = p_WB[:, jj.parent] + R_WP @ p_PF
            if jj.kind == "revolute":
                th = q_d[:, jj.dof]
                c, s_ = np.cos(th)[:, None], np.sin(th)[:, None]
                if jj.unit_axis >= 0:
                    # Rotation about a coordinate axis k: only the two other columns change.
                    k = jj.unit_axis
                    i, j = (k + 1) % 3, (k + 2) % 3
                    sg = jj.axis_sign
                    R_WM = np.empty_like(R_WF)
                    Ri, Rj = R_WF[:, :, i], R_WF[:, :, j]
                    R_WM[:, :, i] = c * Ri + (sg * s_) * Rj
                    R_WM[:, :, j] = c * Rj - (sg * s_) * Ri
                    R_WM[:, :, k] = R_WF[:, :, k]
                    a_W[:, jj.dof] = sg * R_WF[:, :, k]
                else:
                    R_FM = np.eye(3) + s_[:, :, None] * jj.K + (1.0 - c)[:, :, None] * jj.K2
                    R_WM = R_WF @ R_FM
                    a_W[:, jj.dof] = R_WF @ jj.axis_F
                p_WM = p_WF
                o_W[:, jj.dof] = p_WF
            elif jj.kind == "prismatic":
                R_WM = R_WF
                a = R_WF @ jj.axis_F
                p_WM = p_WF + a * q_d[:, jj.dof, None]
                a_W[:, jj.dof] = a
                o_W[:, jj.dof] = p_WF
            else:
                R_WM = R_WF @ jj.R_FM_weld
                p_WM = p_WF + R_WF @ jj.p_FM_weld
            R_WC = R_WM if jj.R_MC_is_I else R_WM @ jj.R_MC
            R_WB[:, jj.child] = R_WC
            if jj.p_CM_is_0:
                p_WB[:, jj.child] = p_WM
            else:
                p_CM = jj.p_CM if body_scale is None else jj.p_CM * body_scale[jj.child]
                p_WB[:, jj.child] = p_WM - R_WC @ p_CM
        return R_WB, p_WB, a_W, o_W

    def points(self, q: np.ndarray, slots: np.ndarray, p_BP: np.ndarray, *, jacobian: bool = True, body_scale=None):
        """Positions (and Jacobians w.r.t. the independent coordinates) of body-fixed points.

        Parameters
        ----------
        q : ndarray, shape (T, nq)
            Independent coordinates (rad, m).
        slots : ndarray of int, shape (P,)
            Body slot (:meth:`body_slot`) of each point.
        p_BP : ndarray, shape (P, 3) or (T, P, 3)
            Point positions in their body frames, m.
        jacobian : bool
            Also return the Jacobian.
        body_scale : ndarray, shape (n_bodies, 3), optional
            See :meth:`body_poses`.

        Returns
        -------
        p_WP : ndarray, shape (T, P, 3), m
        J : ndarray, shape (T, P, 3, nq), only when ``jacobian``
            ``∂p_WP/∂q`` chained through the couplings; a new array of the caller's (it may be modified in place).
        """
        q = np.asarray(q, float)
        if body_scale is None and p_BP.ndim == 2 and len(q) <= self.drake_max_batch:
            return self._points_drake(q, slots, p_BP, jacobian)
        T = len(q)
        q_d, dS = self._drake_positions(q, derivative=jacobian)
        R_WB, p_WB, aT, oT = self._poses_frames_last(q_d, body_scale)
        slots = np.asarray(slots)
        if p_BP.ndim == 2:
            pT = p_WB[slots] + np.einsum("pikt,pk->pit", R_WB[slots], p_BP)  # (P, 3, T)
        else:
            pT = p_WB[slots] + np.einsum("pikt,tpk->pit", R_WB[slots], p_BP)
        if not jacobian:
            return pT.transpose(2, 0, 1)
        P = len(slots)
        pm, pk, dst, deps = self._pairs(tuple(slots.tolist()))
        d = pT[pm] - oT[pk]  # (n_pairs, 3, T)
        a = aT[pk]
        Jp = np.empty_like(d)
        Jp[:, 0] = a[:, 1] * d[:, 2] - a[:, 2] * d[:, 1]
        Jp[:, 1] = a[:, 2] * d[:, 0] - a[:, 0] * d[:, 2]
        Jp[:, 2] = a[:, 0] * d[:, 1] - a[:, 1] * d[:, 0]
        pr = self.is_prismatic[pk]
        if pr.any():
            Jp[pr] = a[pr]
        # Written frames-first directly (no transposed copy of the mostly-zero J): the same values and sums.
        J = np.zeros((T, P * 3 * self.nq))
        sel, idx = dst
        Jsel = Jp if len(sel) == len(Jp) else Jp[sel]  # every pair lands in J unless some dofs are not coordinates
        for c in range(3):
            J[:, idx[c]] = Jsel[:, c].T
        for sel_k, idx_k, k, i in deps:
            for c in range(3):
                J[:, idx_k[c]] += (Jp[sel_k, c] * dS[k]).T
        J = J.reshape(T, P, 3, self.nq)
        return pT.transpose(2, 0, 1), J

    def _drake_positions(self, q: np.ndarray, *, derivative: bool):
        """Drake positions ``q_d`` (T, nq_drake) and, with ``derivative``, ``{k: dq_d[k]/dq[i]}`` (T,) of each coupled dof."""
        T = len(q)
        q_d = np.zeros((T, self.nq_drake))
        q_d[:, self._coord_dq] = q
        dS = {}
        for k, i, d in self._dep:
            if i is None:
                q_d[:, k] = d.f(np.zeros(T))
            elif T <= 4:  # a few frames (sequential key frames): the scalar path, same formulas without numpy's per-call cost
                v3 = [d.value3(float(x)) for x in q[:, i]]
                q_d[:, k] = [x[0] for x in v3]
                if derivative:
                    dS[k] = np.array([x[1] for x in v3])
            else:
                q_d[:, k] = d.f(q[:, i])
                if derivative:
                    dS[k] = d.df(q[:, i])
        return q_d, dS
