"""Markers assigned to segments from the data, for labels no protocol names.

Method (for trials whose markers are technical clusters, e.g. ``RTH1..3``, ``L_SHANK_1..4``,
``PV1..4``):

1. **Rigid groups.**  Markers sharing a label stem (the label without its trailing number and
   separators, case-insensitive: ``RTH1``, ``rth_2`` -> ``rth``) are a candidate cluster; it is kept
   when the standard deviation over the trial of each of its mutual distances is below
   :data:`SKIN_ARTEFACT_SD_M` (markers on one segment keep their distances up to soft-tissue
   motion; markers on two segments change theirs with the joint angle).  Markers without a stem
   group are grouped by complete linkage on the same criterion at the data's own noise level
   (:func:`rigid_threshold`).  Groups of fewer than 3 markers cannot carry a pose and are left to
   the calibration's rigid attachment.
2. **Cluster poses.**  Each group's pose per frame (``R_WC``, ``p_WC``) is the least-squares
   rigid fit (Kabsch) of its mean shape to the markers present (at least 3).
3. **Joints.**  For two clusters A and B joined by a joint there is a point fixed in both
   (``R_WA c_A + p_WA = R_WB c_B + p_WB`` in every frame; the SCoRE method of Ehrig et al. 2006):
   a linear least-squares problem whose residual RMS is small (soft tissue, a few mm to 2 cm)
   for adjacent segments and large for any other pair.
4. **Chain topology.**  Per side (the sign of the lateral position relative to the body's
   midline; world Y is left), the foot is the lowest cluster, the shank the cluster of that side
   joined to the foot, the thigh the one joined to the shank, higher up; the pelvis the cluster
   joined to both thighs; the torso the one joined to the pelvis above it.  A joint is accepted
   when its residual RMS is below :data:`JOINT_RESIDUAL_MAX_M`.
5. **Placements.**  The joint centres (hip, knee, ankle, lumbar) give each segment's origin and
   long axis in the frame where that axis is closest to vertical; the forward axis is the
   walking direction (world X).  Markers get ``p_BM`` on the shipped humanoid's bodies; the
   calibration then fits the segment scales and these offsets (with a loose prior).

Everything else (arm clusters, single markers) is reported as not placed, and the segments no
cluster was found for are listed in one line.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field

import numpy as np

from gaitopt.model import humanoid
from gaitopt.model.model import MarkerSpec

__all__ = ["SegmentAssignment", "assign_segments", "place_markers", "rigid_threshold", "cluster_poses", "joint_centre",
           "SKIN_ARTEFACT_SD_M", "JOINT_RESIDUAL_MAX_M", "SEGMENT_BODIES"]

SKIN_ARTEFACT_SD_M = 0.015
"""Largest SD (m) over a trial of a mutual distance of two markers on one segment: soft-tissue
artefact between skin markers of one segment is up to 1-2 cm on the thigh (Leardini et al. 2005,
Gait Posture 21:212), a few mm on rigid plates."""

JOINT_RESIDUAL_MAX_M = 0.025
"""Largest residual RMS (m) of a common fixed point for two clusters to be taken as joined by a
joint: soft-tissue artefact of the thigh and shank clusters (1-2 cm, Leardini et al. 2005) plus
the knee's rolling (a few mm)."""

SEGMENT_BODIES = {"pelvis": "pelvis", "torso": "torso", "thigh_r": "femur_r", "shank_r": "tibia_r", "foot_r": "calcn_r",
                  "thigh_l": "femur_l", "shank_l": "tibia_l", "foot_l": "calcn_l"}
"""Segment -> body of the shipped humanoid that carries its cluster."""

_MODEL_OUTPUT = re.compile(r"^(PEL|HED|TRX|[LR](FE|TI|FO|TO|CL|HU|RA|HN))[OALP]$")


def _stem(label: str) -> str:
    s = str(label).strip()
    if ":" in s.rstrip(":"):
        s = s.rstrip(":").rsplit(":", 1)[1]
    s = re.sub(r"[\s._\-]*\d+$", "", s)
    return re.sub(r"[\s._\-:]+", "", s).lower()


def _distance_sd(P):
    """Per pair: SD (m) of the distance over frames where both are present, and the count."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        D = np.linalg.norm(P[:, :, None, :] - P[:, None, :, :], axis=3)
        n = np.isfinite(D).sum(0)
        sd = np.nanstd(D, axis=0)
    sd[n < 10] = np.inf
    return sd


def rigid_threshold(sd: np.ndarray) -> float:
    """The data's noise floor: 4 × the median over markers of the SD of the distance to the
    marker's most rigid partner, at least 3 mm (digitisation noise plus plate wobble)."""
    s = np.where(np.eye(len(sd), dtype=bool), np.inf, sd)
    best = s.min(axis=1)
    best = best[np.isfinite(best)]
    return float(max(4.0 * np.median(best), 0.003)) if len(best) else 0.003


def _linkage_groups(idx, sd, tau):
    """Complete-linkage groups of ``idx`` at threshold ``tau``."""
    groups = [[i] for i in idx]
    while True:
        best, pair = tau, None
        for a in range(len(groups)):
            for b in range(a + 1, len(groups)):
                d = max(sd[i, j] for i in groups[a] for j in groups[b])
                if d <= best:
                    best, pair = d, (a, b)
        if pair is None:
            return groups
        a, b = pair
        groups[a] = groups[a] + groups[b]
        del groups[b]


def cluster_poses(P: np.ndarray):
    """Rigid pose per frame of one marker cluster.

    Parameters
    ----------
    P : ndarray, shape (T, K, 3)
        The cluster's markers, world frame, m (NaN where missing).

    Returns
    -------
    R_WC : ndarray, shape (T, 3, 3)
    p_WC : ndarray, shape (T, 3)
        Pose of the cluster frame (NaN where fewer than 3 markers are present).
    shape_C : ndarray, shape (K, 3)
        Marker positions in the cluster frame (the cluster's mean shape), m.
    """
    T, K, _ = P.shape
    ok = np.all(np.isfinite(P), axis=2)
    full = np.flatnonzero(ok.all(axis=1))
    ref = full[0] if len(full) else int(np.argmax(ok.sum(1)))
    shape = P[ref] - np.nanmean(P[ref], axis=0)
    R = np.full((T, 3, 3), np.nan)
    o = np.full((T, 3), np.nan)
    for _ in range(2):
        for f in range(T):
            m = ok[f]
            if m.sum() < 3:
                continue
            a, b = shape[m], P[f, m]
            ca, cb = a.mean(0), b.mean(0)
            H = (a - ca).T @ (b - cb)
            U, _, Vt = np.linalg.svd(H)
            dfix = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
            Rf = Vt.T @ dfix @ U.T
            R[f], o[f] = Rf, cb - Rf @ ca
        good = np.isfinite(o[:, 0])
        if not good.any():
            break
        loc = np.einsum("fji,fkj->fki", R[good], P[good] - o[good, None, :])  # R^T (p - o)
        shape = np.nanmean(loc, axis=0)
        shape = np.where(np.isfinite(shape), shape, 0.0)
    return R, o, shape


def joint_centre(RA, oA, RB, oB):
    """A point fixed in two moving frames (SCoRE, Ehrig et al. 2006).

    Parameters
    ----------
    RA, RB : ndarray, shape (T, 3, 3)
    oA, oB : ndarray, shape (T, 3)
        Poses of the two cluster frames in world, m (NaN frames ignored).

    Returns
    -------
    c_A, c_B : ndarray, shape (3,)
        The point in each cluster frame, m.
    rms_m : float
        RMS over frames of the distance between its two world positions (inf with < 10 frames).
    """
    ok = np.isfinite(oA[:, 0]) & np.isfinite(oB[:, 0])
    if ok.sum() < 10:
        return np.zeros(3), np.zeros(3), np.inf
    A = np.concatenate([RA[ok], -RB[ok]], axis=2).reshape(-1, 6)
    b = (oB[ok] - oA[ok]).reshape(-1)
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    r = (A @ x - b).reshape(-1, 3)
    return x[:3], x[3:], float(np.sqrt(np.mean(np.sum(r**2, axis=1))))


@dataclass(frozen=True)
class SegmentAssignment:
    """Markers grouped into clusters and clusters assigned to the shipped humanoid's segments.

    Attributes
    ----------
    segments : dict
        Segment (``pelvis``, ``thigh_r``, ...; see :data:`SEGMENT_BODIES`) -> tuple of marker names.
    joints : dict
        Joint (``hip_r``, ``knee_r``, ``ankle_r``, ``lumbar``...) -> world positions (T, 3), m.
    joint_rms_m : dict
        Joint -> residual RMS of the common fixed point, m.
    clusters : tuple of tuple of str
        Every rigid group found.
    unplaced : tuple of str
        Markers in no segment.
    missing : tuple of str
        Segments no cluster was found for.
    rigid_sd_m : float
        Threshold used for markers without a label stem, m.
    """

    segments: dict
    joints: dict
    joint_rms_m: dict
    clusters: tuple
    unplaced: tuple
    missing: tuple
    rigid_sd_m: float
    poses: dict = field(default_factory=dict, repr=False)

    def summary(self) -> str:
        """One line: which segments carry which markers, which lack markers."""
        have = "; ".join(f"{s}: {', '.join(n)}" for s, n in self.segments.items())
        miss = f"; no markers on {', '.join(self.missing)}" if self.missing else ""
        return (have or "no segment placed") + miss


def assign_segments(trial, *, candidates=None) -> SegmentAssignment:
    """Group a trial's markers into rigid clusters and assign them to the humanoid's segments.

    Parameters
    ----------
    trial : gaitopt.io.trial.Trial
        A dynamic trial (the joints are found from the motion), world frame Z up, X forward.
    candidates : sequence of str, optional
        Markers to consider (default: all but unlabelled ``*N`` points and Plug-in Gait's
        modelled segment points).

    Returns
    -------
    SegmentAssignment
    """
    names = [n for n in (candidates if candidates is not None else trial.marker_names)
             if not str(n).startswith("*") and not _MODEL_OUTPUT.match(str(n))]
    P = np.asarray(trial.p_WM, float)[:, [trial.marker_names.index(n) for n in names]]
    present = np.isfinite(P[..., 0]).mean(0)
    keep = present >= 0.5
    names = [n for n, k in zip(names, keep) if k]
    P = P[:, keep]
    sd = _distance_sd(P)
    tau = rigid_threshold(sd) if len(names) > 1 else 0.003
    by_stem: dict = {}
    for i, n in enumerate(names):
        by_stem.setdefault(_stem(n), []).append(i)
    groups, loose = [], []
    for idx in by_stem.values():
        if len(idx) >= 3:
            # drop members not rigid with the rest of their stem group
            sub = [i for i in idx if np.median([sd[i, j] for j in idx if j != i]) <= SKIN_ARTEFACT_SD_M]
            if len(sub) >= 3:
                groups.append(sub)
                loose += [i for i in idx if i not in sub]
                continue
        loose += idx
    groups += [g for g in _linkage_groups(loose, sd, tau) if len(g) >= 3]
    clusters = [tuple(names[i] for i in g) for g in groups]
    poses = {c: cluster_poses(P[:, g]) for c, g in zip(clusters, groups)}
    # lateral position relative to the midline, height
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        cent = {c: poses[c][1] for c in clusters}
        mid_y = np.nanmedian(np.stack([cent[c][:, 1] for c in clusters], axis=1), axis=1) if clusters else np.zeros(len(P))
        lat = {c: float(np.nanmedian(cent[c][:, 1] - mid_y)) for c in clusters}
        z = {c: float(np.nanmedian(cent[c][:, 2])) for c in clusters}
    jc_cache: dict = {}

    def jc(a, b):
        key = (a, b)
        if key not in jc_cache:
            RA, oA, _ = poses[a]
            RB, oB, _ = poses[b]
            jc_cache[key] = joint_centre(RA, oA, RB, oB)
        return jc_cache[key]

    segments, joints, joint_rms = {}, {}, {}
    used: set = set()

    def world(a, c_local):
        R, o, _ = poses[a]
        return np.einsum("fij,j->fi", R, c_local) + o

    def attach(seg, cand, ref, joint):
        """Best cluster of ``cand`` joined to ``ref`` (residual below the limit)."""
        best = None
        for c in cand:
            if c in used:
                continue
            r = jc(ref, c)[2]
            if r <= JOINT_RESIDUAL_MAX_M and (best is None or r < best[1]):
                best = (c, r)
        if best is None:
            return None
        c, r = best
        segments[seg] = c
        used.add(c)
        cA, _, _ = jc(ref, c)
        joints[joint] = world(ref, cA)
        joint_rms[joint] = r
        return c

    for side, sign in (("r", -1.0), ("l", 1.0)):
        mine = [c for c in clusters if np.sign(lat[c]) == sign and abs(lat[c]) > 0.02]
        if not mine:
            continue
        foot = min(mine, key=lambda c: z[c])
        if z[foot] > 0.25:  # no cluster near the floor on this side
            continue
        segments[f"foot_{side}"] = foot
        used.add(foot)
        shank = attach(f"shank_{side}", [c for c in mine if z[c] > z[foot]], foot, f"ankle_{side}")
        if shank is None:
            continue
        attach(f"thigh_{side}", [c for c in mine if z[c] > z[shank]], shank, f"knee_{side}")
    thighs = [segments[s] for s in ("thigh_r", "thigh_l") if s in segments]
    if thighs:
        top = max(z[t] for t in thighs)
        best = None
        for c in clusters:
            if c in used or z[c] <= top:
                continue
            rs = [jc(t, c)[2] for t in thighs]
            if max(rs) <= JOINT_RESIDUAL_MAX_M and (best is None or np.mean(rs) < best[1]):
                best = (c, float(np.mean(rs)))
        if best is not None:
            pel = best[0]
            segments["pelvis"] = pel
            used.add(pel)
            for t, side in ((segments.get("thigh_r"), "r"), (segments.get("thigh_l"), "l")):
                if t is not None:
                    cT, _, r = jc(t, pel)
                    joints[f"hip_{side}"] = world(t, cT)
                    joint_rms[f"hip_{side}"] = r
            attach("torso", [c for c in clusters if z[c] > z[pel]], pel, "lumbar")
    # foot clusters joined to nothing are not trusted
    for side in ("r", "l"):
        if f"foot_{side}" in segments and f"ankle_{side}" not in joints:
            used.discard(segments.pop(f"foot_{side}"))
    seg_names = {s: tuple(segments[s]) for s in SEGMENT_BODIES if s in segments}
    placed = {n for c in seg_names.values() for n in c}
    unplaced = tuple(n for n in trial.marker_names if n not in placed)
    missing = tuple(s for s in SEGMENT_BODIES if s not in seg_names)
    return SegmentAssignment(segments=seg_names, joints=joints, joint_rms_m=joint_rms, clusters=tuple(clusters), unplaced=unplaced,
                             missing=missing, rigid_sd_m=tau, poses={s: poses[c] + (c,) for s, c in segments.items()})


def _frame(y_up, forward=np.array([1.0, 0.0, 0.0])):
    """R_WB with body Y along ``y_up``, X as close to ``forward`` as possible, Z = X × Y (right)."""
    y = y_up / np.linalg.norm(y_up)
    x = forward - y * (forward @ y)
    x /= np.linalg.norm(x)
    return np.column_stack([x, y, np.cross(x, y)])


def place_markers(assignment: SegmentAssignment, trial, model) -> list:
    """Body-frame placements of the assigned markers on a (height-scaled) shipped humanoid.

    Parameters
    ----------
    assignment : SegmentAssignment
    trial : gaitopt.io.trial.Trial
        The trial the assignment was made on.
    model : gaitopt.model.model.Model
        The shipped humanoid at the subject's stature (its joint offsets give the pelvis origin
        relative to the hips and the calcaneus relative to the ankle).

    Returns
    -------
    list of gaitopt.model.model.MarkerSpec
        ``p_BM`` (m) in the bodies of :data:`SEGMENT_BODIES`.
    """
    s = float(model.metadata.get("height_m", humanoid.VARIANTS["humanoid"]["height_m"])) / humanoid.GENERIC_STATURE_M
    J = assignment.joints
    up = np.array([0.0, 0.0, 1.0])

    def most_vertical(a, b):
        v = a - b
        n = np.linalg.norm(v, axis=1)
        c = np.where(np.isfinite(n) & (n > 0), v[:, 2] / np.where(n > 0, n, 1), -np.inf)
        f = int(np.argmax(c))
        return f, v[f]

    origin_frame = {}
    for side in ("r", "l"):
        mir = np.array([1.0, 1.0, 1.0 if side == "r" else -1.0])
        if f"hip_{side}" in J and f"knee_{side}" in J:
            f, v = most_vertical(J[f"hip_{side}"], J[f"knee_{side}"])
            origin_frame[f"thigh_{side}"] = (f, J[f"hip_{side}"][f], _frame(v))
        if f"knee_{side}" in J and f"ankle_{side}" in J:
            f, v = most_vertical(J[f"knee_{side}"], J[f"ankle_{side}"])
            origin_frame[f"shank_{side}"] = (f, J[f"knee_{side}"][f], _frame(v))
        if f"ankle_{side}" in J and f"foot_{side}" in assignment.poses:
            _, o, _, _ = assignment.poses[f"foot_{side}"]
            speed = np.linalg.norm(np.diff(o, axis=0), axis=1)
            speed = np.where(np.isfinite(speed), speed, np.inf)
            f = int(np.argmin(speed))
            R = _frame(up)
            origin_frame[f"foot_{side}"] = (f, J[f"ankle_{side}"][f] + R @ (np.array(humanoid._SUBTALAR_R) * mir * s), R)
    hips = [J[k] for k in ("hip_r", "hip_l") if k in J]
    if "pelvis" in assignment.poses and hips:
        ok = np.all([np.isfinite(h[:, 0]) for h in hips], axis=0)
        f = int(np.flatnonzero(ok)[len(np.flatnonzero(ok)) // 2]) if ok.any() else 0
        if len(hips) == 2:
            zr = J["hip_r"][f] - J["hip_l"][f]
            zr /= np.linalg.norm(zr)
            y = up - zr * (up @ zr)
            y /= np.linalg.norm(y)
            R = np.column_stack([np.cross(y, zr), y, zr])
            origin = 0.5 * (J["hip_r"][f] + J["hip_l"][f]) - R @ (np.array([humanoid._HIP_R[0], humanoid._HIP_R[1], 0.0]) * s)
        else:
            side = "r" if "hip_r" in J else "l"
            R = _frame(up)
            mir = np.array([1.0, 1.0, 1.0 if side == "r" else -1.0])
            origin = J[f"hip_{side}"][f] - R @ (np.array(humanoid._HIP_R) * mir * s)
        origin_frame["pelvis"] = (f, origin, R)
    if "torso" in assignment.poses and "lumbar" in J:
        f = origin_frame.get("pelvis", (0,))[0]
        origin_frame["torso"] = (f, J["lumbar"][f], _frame(up))
    specs = []
    for seg, (f, p_WB, R_WB) in origin_frame.items():
        if seg not in assignment.poses:
            continue
        Rc, oc, shape, names = assignment.poses[seg]
        if not np.isfinite(oc[f, 0]):
            continue
        p_W = np.einsum("ij,kj->ki", Rc[f], shape) + oc[f]
        for n, p in zip(names, p_W):
            specs.append(MarkerSpec(n, SEGMENT_BODIES[seg], R_WB.T @ (p - p_WB)))
    return specs
