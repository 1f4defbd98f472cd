"""A self-contained 3D replay (static HTML) of a trial with Drake's Meshcat.

The skeleton is drawn as one cylinder per segment (from each massive body's origin to its child
bodies' origins) and animated with the bodies' poses; measured markers are spheres; ground
reaction forces are arrows from the centre of pressure, length 1 m per body weight.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Mapping

import numpy as np

from gaitopt.frames import cross3
from gaitopt.io.files import atomic_write_text

__all__ = ["write_replay"]

_log = logging.getLogger(__name__)


def _rotation_z_to(v):
    """Rotation matrix whose z axis points along v (any v ≠ 0)."""
    z = v / np.linalg.norm(v)
    a = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = cross3(a, z)
    x /= np.linalg.norm(x)
    y = cross3(z, x)
    return np.column_stack([x, y, z])


def _skeleton(plant, context):
    """Massive bodies, and segments (parent body name, child origin in the parent's frame) between them."""
    world = plant.world_body()
    bodies = [b for b in (plant.get_body(i) for i in _body_indices(plant)) if b.index() != world.index() and b.default_mass() > 0]
    massive = {b.index() for b in bodies}
    segs = []
    for b in bodies:
        p = _parent_body(plant, b)
        while p is not None and p.index() not in massive:
            p = _parent_body(plant, p)
        if p is None:
            continue
        X_WP = p.EvalPoseInWorld(context)
        X_WB = b.EvalPoseInWorld(context)
        segs.append((p.name(), (X_WP.inverse() @ X_WB).translation()))
    # A body with no massive child (torso, toes) gets a segment from its origin through its centre
    # of mass (to twice the CoM offset), so the trunk is drawn as well as the legs.
    parents = {name for name, _ in segs}
    for b in bodies:
        if b.name() not in parents:
            segs.append((b.name(), 2.0 * np.asarray(b.CalcCenterOfMassInBodyFrame(context), float)))
    return bodies, segs


def _body_indices(plant):
    from pydrake.multibody.tree import BodyIndex

    return [BodyIndex(i) for i in range(plant.num_bodies())]


def _parent_body(plant, body):
    for ji in plant.GetJointIndices():
        j = plant.get_joint(ji)
        if j.child_body().index() == body.index():
            return None if j.parent_body().index() == plant.world_body().index() else j.parent_body()
    return None


def write_replay(path, model, times: np.ndarray, q: np.ndarray, *, markers_W: np.ndarray | None = None,
                 loads: Mapping[str, object] | None = None, fps: float | None = None) -> Path:
    """Record the skeleton over the trial and save a static Meshcat HTML page.

    Parameters
    ----------
    path : path-like
        Output ``replay.html``.
    model : gaitopt.model.model.Model
    times : ndarray, shape (T,)
        s.
    q : ndarray, shape (T, nq)
        Coordinates.
    markers_W : ndarray, shape (T, M, 3), optional
        Measured markers (m, world); NaN hidden.
    loads : mapping of str to ContactLoads, optional
        E.g. ``{"estimated": ..., "measured": ...}``; drawn as arrows (estimated blue, measured orange).
    fps : float, optional
        Animation frame rate; defaults to the trial's rate, capped at 60 Hz (frames are subsampled).

    Returns
    -------
    pathlib.Path
    """
    from pydrake.geometry import Cylinder, Meshcat, MeshcatAnimation, Rgba, Sphere
    from pydrake.math import RigidTransform, RotationMatrix

    times = np.asarray(times, float)
    q = np.atleast_2d(np.asarray(q, float))
    rate = 1.0 / np.median(np.diff(times)) if len(times) > 1 else 30.0
    fps = float(min(rate, 60.0) if fps is None else fps)
    step = max(1, int(round(rate / fps)))
    frames = np.arange(0, len(times), step)
    fps = rate / step  # play the kept frames at the rate they were sampled at: real time (100 Hz, step 2 -> 50 fps)
    plant = model.plant
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, model.drake_positions(model.default_q))
    bodies, segs = _skeleton(plant, ctx)

    drake_log = logging.getLogger("drake")
    level = drake_log.level
    drake_log.setLevel(logging.WARNING)  # Meshcat announces its (local, temporary) port at INFO
    try:
        meshcat = Meshcat()
    finally:
        drake_log.setLevel(level)
    try:
        meshcat.Delete()
        bone = Rgba(0.85, 0.85, 0.8, 1.0)
        for i, (parent, p) in enumerate(segs):
            L = float(np.linalg.norm(p))
            if L < 1e-6:
                continue
            X = RigidTransform(RotationMatrix(_rotation_z_to(p)), p / 2)
            meshcat.SetObject(f"/skeleton/{parent}/seg{i}", Cylinder(0.015, L), bone)
            meshcat.SetTransform(f"/skeleton/{parent}/seg{i}", X)
        for b in bodies:
            meshcat.SetObject(f"/skeleton/{b.name()}/joint", Sphere(0.022), Rgba(0.3, 0.3, 0.35, 1.0))
        n_markers = 0 if markers_W is None else markers_W.shape[1]
        for m in range(n_markers):
            meshcat.SetObject(f"/markers/m{m}", Sphere(0.01), Rgba(0.1, 0.7, 0.2, 1.0))
        colors = {"estimated": Rgba(0.1, 0.3, 0.9, 0.9), "measured": Rgba(0.95, 0.5, 0.1, 0.9)}
        arrows = []
        for name, ld in (loads or {}).items():
            for j, side in enumerate(ld.sides):
                p = f"/grf/{name}/{side}"
                meshcat.SetObject(p + "/shaft", Cylinder(0.012, 1.0), colors.get(name, Rgba(0.6, 0.1, 0.6, 0.9)))
                meshcat.SetTransform(p + "/shaft", RigidTransform([0, 0, 0.5]))
                arrows.append((p, ld, j))
        # Static pose = first frame, so the scene is posed even before (or without) the animation.
        plant.SetPositions(ctx, model.drake_positions(q[0]))
        for b in bodies:
            meshcat.SetTransform(f"/skeleton/{b.name()}", b.EvalPoseInWorld(ctx))
        bw = model.total_mass * float(np.linalg.norm(model.gravity_W))
        anim = MeshcatAnimation(fps)
        q_d = model.drake_positions(q)
        # (T, M) Python bools: one isfinite call, not one per marker and frame
        seen = np.all(np.isfinite(markers_W), axis=2).tolist() if n_markers else None
        body_paths = [(b, f"/skeleton/{b.name()}") for b in bodies]
        marker_paths = [f"/markers/m{m}" for m in range(n_markers)]
        # One marker pose, moved to each position: SetTransform copies it into the track, and setting a
        # translation costs a quarter of constructing a RigidTransform from a point (pybind tries each of the
        # constructor's overloads in turn); the rotation stays the identity, as RigidTransform(p)'s.
        X_WMarker = RigidTransform()
        for k, t in enumerate(frames):
            plant.SetPositions(ctx, q_d[t])
            for b, path_b in body_paths:
                anim.SetTransform(k, path_b, b.EvalPoseInWorld(ctx))
            if n_markers:
                p_WM_t, seen_t = markers_W[t], seen[t]
            for m, path_m in enumerate(marker_paths):
                ok = seen_t[m]
                anim.SetProperty(k, path_m, "visible", ok)
                if ok:
                    X_WMarker.set_translation(p_WM_t[m])
                    anim.SetTransform(k, path_m, X_WMarker)
            for p, ld, j in arrows:
                ti = int(np.argmin(np.abs(ld.times - times[t])))
                f = ld.f_W[ti, j]
                c = ld.p_WCp[ti, j]
                ok = bool(np.all(np.isfinite(c)) and np.linalg.norm(f) > 1e-3 * bw)
                anim.SetProperty(k, p, "visible", ok)
                if ok:
                    anim.SetTransform(k, p, RigidTransform(RotationMatrix(_rotation_z_to(f)), c))
                    s = float(np.linalg.norm(f) / bw)
                    anim.SetProperty(k, p, "scale", [1.0, 1.0, max(s, 1e-3)])
        meshcat.SetAnimation(anim)
        html = meshcat.StaticHtml()
    finally:
        del meshcat
    return atomic_write_text(path, html, create_parents=True)
