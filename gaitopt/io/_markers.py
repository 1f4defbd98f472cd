"""Marker clouds and labels, shared by every marker reader (C3D, TRC): lab axes, unique labels, warnings.

The readers of :mod:`gaitopt.io.c3d` and :mod:`gaitopt.io.opensim` both call these; they live here so
neither reader imports the other.
"""

from __future__ import annotations

import re
import warnings

import numpy as np

from gaitopt.signal import true_runs

__all__ = ["anatomical_vertical", "cloud_extent", "cloud_extent_per_axis", "detect_lab_axes", "drop_misplaced_pieces", "find_label_swaps",
           "find_misplaced_pieces", "fix_label_swaps", "merge_duplicate_labels", "repair_labels", "unique_names", "warn_all_missing"]

_AXES = "xyz"


# --------------------------------------------------------------------------------------------
# Labels
# --------------------------------------------------------------------------------------------


def unique_names(names, path) -> list[str]:
    """Make labels unique deterministically: the second ``A`` becomes ``A_2``, the third ``A_3``."""
    seen: dict = {}
    out = []
    dups = []
    used = set(names)
    for n in names:
        if n not in seen:
            seen[n] = 1
            out.append(n)
            continue
        k = seen[n] + 1
        while f"{n}_{k}" in used:
            k += 1
        seen[n] = k
        new = f"{n}_{k}"
        used.add(new)
        out.append(new)
        dups.append(f"{n}->{new}")
    if dups:
        warnings.warn(f"{path}: duplicate marker labels renamed: {', '.join(dups)}", stacklevel=3)
    return out


SAME_MARKER_M = 0.025
"""Two copies of a label further apart than this (median over their common frames, m) are two markers: distinct
markers touching are a diameter apart at least, and gait markers are 9-25 mm across; closer copies are taken as one
marker (merged, their mean: within half this of either)."""


def merge_duplicate_labels(names, p, path):
    """Labels that occur more than once, resolved from their trajectories ``p`` (T, M, 3; NaN where missing).

    - Copies never present in the same frame are one marker whose labelling was split (a gap filled under a second
      entry): merged into one trajectory under the label.
    - Copies present together within :data:`SAME_MARKER_M` of each other are one marker written twice: merged.
    - Copies present together and further apart are different markers under one label (or one of them a ghost): which
      is the labelled marker cannot be told, so
      every copy is renamed ``A_dup1``, ``A_dup2``... (no model marker matches them; ``A`` is then missing).  Taking
      the first copy had put a heel marker labelled LTOE on the toe, with a left vertical GRF error of 44 %BW and no
      word but "renamed".

    The names then pass through :func:`unique_names` (a ``_dup`` name that collides with another label gets a number).
    Each case is warned, naming the label.

    Parameters
    ----------
    names : sequence of str
    p : ndarray, shape (T, M, 3)
    path : str or path-like
        For the messages.

    Returns
    -------
    (list of str, ndarray)
        The labels, unique, and their trajectories (merged copies removed).
    """
    names = list(names)
    p = np.asarray(p, float)
    groups: dict = {}
    for i, n in enumerate(names):
        groups.setdefault(n, []).append(i)
    if all(len(v) == 1 for v in groups.values()):
        return names, p
    merged, ambiguous = [], []
    out_names = []
    cols = []
    for n, idx in groups.items():
        if len(idx) == 1:
            out_names.append(n)
            cols.append(p[:, idx[0]])
            continue
        present = np.isfinite(p[:, idx]).all(axis=2)  # (T, k)
        together = present.sum(axis=1) > 1
        if together.any():
            A = p[:, idx][together]  # (t, k, 3)
            spread = np.nanmax(np.linalg.norm(A - np.nanmean(A, axis=1, keepdims=True), axis=2), axis=1)
            d = float(np.nanmedian(spread)) * 2.0
        else:
            d = 0.0
        if d <= SAME_MARKER_M:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                x = np.nanmean(p[:, idx], axis=1)
            out_names.append(n)
            cols.append(x)
            merged.append(f"{n} ({len(idx)} copies, {'never in the same frame' if not together.any() else f'{1000 * d:.1f} mm apart'})")
        else:
            for k, i in enumerate(idx, 1):
                out_names.append(f"{n}_dup{k}")
                cols.append(p[:, i])
            ambiguous.append(f"{n} ({len(idx)} copies, {1000 * d:.0f} mm apart in {int(together.sum())} frames)")
    if merged:
        warnings.warn(f"{path}: duplicate marker labels merged into one trajectory each (the same marker): "
                      + "; ".join(merged), stacklevel=3)
    if ambiguous:
        warnings.warn(f"{path}: duplicate marker labels whose copies disagree in the same frames, so none of them is used "
                      f"(renamed LABEL_dup1, LABEL_dup2...): {'; '.join(ambiguous)}; relabel them in the capture software",
                      stacklevel=3)
    out = np.stack(cols, axis=1) if cols else p[:, :0]
    return unique_names(out_names, path), out


def warn_all_missing(names, p_WM, path) -> None:
    """Warn (naming the file) about markers that are missing in every frame of ``p_WM`` (T, M, 3)."""
    if p_WM.shape[0] == 0:
        return
    missing = [n for n, ok in zip(names, np.isfinite(p_WM).all(axis=2).any(axis=0)) if not ok]
    if missing:
        shown = ", ".join(missing[:10]) + (f" ... ({len(missing)} in all)" if len(missing) > 10 else "")
        warnings.warn(f"{path}: markers missing in every frame: {shown}", stacklevel=3)


# --------------------------------------------------------------------------------------------
# Lab axes
# --------------------------------------------------------------------------------------------


def cloud_extent(p_LM: np.ndarray):
    """Median over frames (with >= 3 markers) of the largest extent of the marker cloud, in p_LM units."""
    fin = np.isfinite(p_LM).all(axis=2)
    rows = fin.sum(axis=1) >= 3
    if not rows.any():
        return None
    Q = p_LM[rows]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return float(np.nanmedian(np.nanmax(np.nanmax(Q, axis=1) - np.nanmin(Q, axis=1), axis=1)))


_ASIS = re.compile(r"asi", re.I)
_PSIS = re.compile(r"psi|sacr|sacrum", re.I)


def _pelvis_facing(P: np.ndarray, names) -> np.ndarray | None:
    """Mean vector from the PSIS/sacrum markers to the ASIS markers (lab frame), or None."""
    a = [i for i, n in enumerate(names) if _ASIS.search(n)]
    b = [i for i, n in enumerate(names) if _PSIS.search(n) and i not in a]
    if not a or not b:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        d = np.nanmean(P[:, a, :], axis=1) - np.nanmean(P[:, b, :], axis=1)
        v = np.nanmedian(d, axis=0)
    return v if np.isfinite(v).all() else None


#: Markers on the feet and ankles (heel, toe, ankle/malleoli, metatarsals, calcaneus, ankle joint centre) and on the
#: pelvis, trunk and head (ASIS, PSIS, sacrum, hip joint centre, C7, T10, clavicle, sternum, shoulders, head), by the
#: names of the common marker sets (Plug-in Gait, OpenSim's gait models, CAST, Helen Hayes).
_LOW = re.compile(r"hee|heel|toe|ank|mal|mt\d|met|mh\d|calc|cal$|[lr]?cal\d|ajc|foot", re.I)
_HIGH = re.compile(r"asi|psi|sacr|hjc|^c7$|^t10$|clav|strn|sho|head|[fb]hd$", re.I)
_LOW_EXCLUDE = re.compile(r"^\*|clav|shank", re.I)


def anatomical_vertical(p_LM: np.ndarray, marker_names) -> tuple | None:
    """The vertical axis from which markers are above which: pelvis, trunk and head markers above the feet's.

    Gravity orders a standing, walking or running body: whatever the lab's axes, the pelvis/trunk/head markers
    (``*ASI*``, ``*PSI*``, ``SACR``, ``C7``, ``CLAV``, ``*SHO*``, ``*HD``...) are 0.6-1.5 m above the foot markers
    (``*HEE*``, ``*TOE*``, ``*ANK*``, ``*MAL*``, ``*MT1``...), and the horizontal offset between the two groups
    averages out over a trial.  The median over frames of (mean of the upper markers - mean of the foot markers) thus
    points up.  Unlike the marker cloud's extent or motion, it does not depend on the lab's size, on stray or unlabeled
    markers (``*1`` lying metres away) or on the walking distance.

    Parameters
    ----------
    p_LM : ndarray, shape (T, M, 3)
        Markers in the lab frame, m (NaN where missing).
    marker_names : sequence of str
        Their labels.

    Returns
    -------
    (int, float, float) or None
        Axis index (0, 1, 2 for x, y, z), sign (+1 or -1) and the median height of the upper markers above the foot
        markers along it, m; None when the labels name no upper and no foot markers, or when the evidence is not clear
        (less than 0.25 m along the strongest axis, or less than twice any other component).
    """
    if marker_names is None:
        return None
    names = list(marker_names)
    P = np.asarray(p_LM, dtype=float)
    if P.ndim != 3 or P.shape[1] != len(names) or P.shape[0] == 0:
        return None
    low = [i for i, n in enumerate(names) if _LOW.search(n) and not _LOW_EXCLUDE.search(n)]
    high = [i for i, n in enumerate(names) if _HIGH.search(n) and not n.startswith("*") and i not in low]
    if not low or not high:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        d = np.nanmean(P[:, high, :], axis=1) - np.nanmean(P[:, low, :], axis=1)
        d = d[np.isfinite(d).all(axis=1)]
        if not len(d):
            return None
        v = np.median(d, axis=0)
    a = np.abs(v)
    k = int(np.argmax(a))
    if a[k] < 0.25 or a[k] < 2.0 * np.delete(a, k).max():
        return None
    return k, float(np.sign(v[k])), float(a[k])


def cloud_extent_per_axis(p_LM: np.ndarray):
    """Median over frames (with >= 4 markers) of the marker cloud's extent along each axis, shape (3,)."""
    fin = np.isfinite(p_LM).all(axis=2)
    rows = fin.sum(axis=1) >= 4
    if not rows.any():
        return None
    Q = p_LM[rows]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmedian(np.nanmax(Q, axis=1) - np.nanmin(Q, axis=1), axis=0)


def _axis_spec(k: int, sign: float) -> str:
    return ("+" if sign >= 0 else "-") + _AXES[k]


def detect_lab_axes(p_LM: np.ndarray, corners_L=(), *, vertical_axis: str | None = None,
                    forward_axis: str | None = None, marker_names=None, source: str = "") -> tuple[str, str, tuple]:
    """Find the lab's vertical and walking axes from plate corners and marker motion.

    Evidence for the vertical axis, strongest first: the plates' normals (plates lie flat on the floor); the labelled
    body (:func:`anatomical_vertical`: pelvis, trunk and head markers above the foot markers, which also gives the
    sign); the axis of the marker cloud's largest extent (a person is taller than wide, but a cloud stretched by the
    walk, by stray or unlabeled markers far from the subject, is not: it is the weakest evidence, used only without the
    other two).  Without the body's evidence the sign is that of the markers' median height above the plates (or
    the lab origin).

    Parameters
    ----------
    p_LM : ndarray, shape (T, M, 3)
        Markers in the lab frame, m (NaN where missing).
    corners_L : sequence of ndarray, shape (4, 3)
        Plate corners in the lab frame, m.
    vertical_axis, forward_axis : str, optional
        Overrides (e.g. ``"+y"``); the other one is then detected.
    marker_names : sequence of str, optional
        Labels of the markers: foot and pelvis/trunk/head markers give the vertical axis without plates
        (:func:`anatomical_vertical`); when the markers do not move (a standing trial), pelvis landmarks (``*ASI*``
        ahead of ``*PSI*``/``SACR*``) give the facing direction.
    source : str
        File name used in warnings.

    Returns
    -------
    vertical : str
        e.g. ``"+z"``.
    forward : str
        e.g. ``"-x"``.
    notes : tuple of str
        How each was decided.
    """
    notes = []
    P = np.asarray(p_LM, dtype=float)
    finite = np.isfinite(P).all(axis=2)
    corners = [np.asarray(c, dtype=float) for c in corners_L if np.isfinite(c).all()]
    if vertical_axis is not None:
        vk = _AXES.index(vertical_axis.strip().lower()[-1])
        vs = -1.0 if vertical_axis.strip().startswith("-") else 1.0
        notes.append(f"vertical axis {_axis_spec(vk, vs)} given by the caller")
    else:
        vk = None
        normals = []
        for c in corners:
            nrm = np.cross(c[0] - c[1], c[0] - c[3])
            if np.linalg.norm(nrm) > 1e-9:
                normals.append(nrm / np.linalg.norm(nrm))
        if normals:
            ks = [int(np.argmax(np.abs(n))) for n in normals]
            vk = max(set(ks), key=ks.count)
            how = "plate normals"
        anat = anatomical_vertical(P, marker_names)
        anat_sign = None
        if anat is not None:
            if vk is None:
                vk, anat_sign = anat[0], anat[1]
                how = f"pelvis/trunk markers {anat[2]:.2f} m above the foot markers"
            elif anat[0] != vk:
                notes.append(f"pelvis/trunk markers are above the foot markers along {_AXES[anat[0]]} but plates lie flat "
                             f"in {_AXES[vk]}: trusting plates")
        spread = None
        if finite.sum(axis=1).max(initial=0) >= 4:
            rows = finite.sum(axis=1) >= 4
            Q = np.where(finite[..., None], P, np.nan)[rows]
            spread = np.nanmedian(np.nanmax(Q, axis=1) - np.nanmin(Q, axis=1), axis=0)
            mk = int(np.argmax(spread))
            if vk is None:
                srt = np.sort(spread)
                if srt[-1] > 1.2 * srt[-2]:
                    vk, how = mk, "tallest extent of the marker cloud"
            elif mk != vk and spread[mk] > 1.5 * spread[vk]:
                notes.append(f"markers are tallest along {_AXES[mk]} but {'plates lie flat' if normals else 'the body stands'} "
                             f"in {_AXES[vk]}: trusting {'plates' if normals else 'the body'}")
        if vk is None:
            vk, how = 2, "default (no plates and no usable markers)"
            warnings.warn(f"{source or 'trial'}: cannot detect the lab's vertical axis (no plates, too few markers): "
                          "assuming +z; pass vertical_axis= to override", stacklevel=3)
        floor = float(np.mean([c[:, vk].mean() for c in corners])) if corners else 0.0
        h = float(np.nanmedian(P[..., vk][finite])) - floor if finite.any() else 0.0
        if anat_sign is not None:
            vs = anat_sign
            notes.append(f"vertical axis {_axis_spec(vk, vs)} from {how}")
        elif abs(h) > 0.05:
            vs = 1.0 if h > 0 else -1.0
            notes.append(f"vertical axis {_axis_spec(vk, vs)} from {how}; sign: markers lie above the "
                         f"{'plate surface' if corners else 'lab origin'}")
        else:
            vs = 1.0
            notes.append(f"vertical axis {_axis_spec(vk, vs)} from {how}; sign assumed (markers not above the floor)")
    if forward_axis is not None:
        fk = _AXES.index(forward_axis.strip().lower()[-1])
        fs = -1.0 if forward_axis.strip().startswith("-") else 1.0
        if fk == vk:
            raise ValueError(f"forward axis {forward_axis!r} is the vertical axis")
        notes.append(f"forward axis {_axis_spec(fk, fs)} given by the caller")
    else:
        hor = [k for k in range(3) if k != vk]
        fk, fs, how = None, 1.0, ""
        if finite.any() and P.shape[0] > 1:
            disp = []
            for m in range(P.shape[1]):
                idx = np.flatnonzero(finite[:, m])
                if len(idx) >= 2:
                    disp.append(P[idx[-1], m] - P[idx[0], m])
            D = np.median(np.array(disp), axis=0) if disp else np.zeros(3)
            kk = hor[int(np.argmax(np.abs(D[hor])))]
            if abs(D[kk]) > 0.5:
                fk, fs, how = kk, float(np.sign(D[kk])), "net displacement of the markers"
            else:
                heights = np.array([np.nanmedian(P[finite[:, m], m, vk]) if finite[:, m].any() else np.nan
                                    for m in range(P.shape[1])])
                ok = np.isfinite(heights)
                if ok.sum() >= 2 and P.shape[0] >= 10:
                    low = np.flatnonzero(ok & (heights * vs <= np.nanpercentile(heights * vs, 30)))
                    V = np.diff(P[:, low, :], axis=0)
                    V = V.reshape(-1, 3)
                    V = V[np.isfinite(V).all(axis=1)]
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore", RuntimeWarning)
                        sweep = np.nanmax(np.nanmax(P[:, low, :], axis=0) - np.nanmin(P[:, low, :], axis=0), axis=0)
                    if len(V) > 20 and np.nanmax(sweep[hor]) > 0.2:  # the feet step (not a standing trial)
                        sd = V[:, hor].std(axis=0)
                        kk = hor[int(np.argmax(sd))]
                        v = V[:, kk] - np.median(V[:, kk])
                        skew = float(np.mean(v ** 3)) / (float(np.std(v)) ** 3 + 1e-300)
                        if abs(skew) > 0.2:
                            fk, fs = kk, float(np.sign(skew))
                            how = "motion of the lowest markers (in-place walking: fast forward swing)"
        if fk is None and marker_names is not None:
            facing = _pelvis_facing(P, marker_names)
            if facing is not None:
                kk = hor[int(np.argmax(np.abs(facing[hor])))]
                if abs(facing[kk]) > 0.05:
                    fk, fs, how = kk, float(np.sign(facing[kk])), "pelvis markers (ASIS ahead of PSIS/sacrum)"
        if fk is None:
            fk = 0 if vk != 0 else 1
            fs = 1.0
            how = "default (no clear walking direction in the markers)"
        notes.append(f"forward axis {_axis_spec(fk, fs)} from {how}")
    return _axis_spec(vk, vs), _axis_spec(fk, fs), tuple(notes)


# --------------------------------------------------------------------------------------------
# Label swaps
# --------------------------------------------------------------------------------------------

#: A frame's jump (second difference, the error of a constant-velocity prediction from the two frames before) counts as
#: a jump when above this multiple of the marker's median one, plus :data:`SWAP_JUMP_FLOOR_M`.  Ten medians: the
#: second difference of a marker is its acceleration times dt² plus noise, a swap's is the markers' distance (a heel
#: and a toe 15-25 cm apart against medians of a few mm).  A heel strike may pass it too; only a swap also lands each
#: marker on the other's prediction (:data:`SWAP_RATIO`).
SWAP_JUMP_MEDIANS = 10.0
SWAP_JUMP_FLOOR_M = 1e-3
#: Two jumping markers are taken as swapped when each lands on the other's prediction: the swapped assignment's
#: prediction error at most this fraction of the kept one's.
SWAP_RATIO = 0.25


def find_label_swaps(p: np.ndarray) -> tuple[np.ndarray, list]:
    """Frames where two markers' labels are exchanged (an auto-labelling error), found from the trajectories alone.

    A marker moves smoothly: its position at frame t is, within its usual prediction error, ``2 p(t-1) - p(t-2)``.
    When the labels of markers a and b are exchanged at frame t, both jump by about their distance and each lands
    where the other was predicted.  So a frame where a and b both jump (more than :data:`SWAP_JUMP_MEDIANS` times
    their median second difference, plus :data:`SWAP_JUMP_FLOOR_M`) and the exchanged assignment predicts them at
    least ``1 / SWAP_RATIO`` times better is a swap's boundary.  The frames are scanned in order with the
    corrections so far applied (a swap's second frame then shows no jump; its end is the next boundary of the pair).
    A swap does not outlast a gap of either marker: in each stretch where both are present, the labelling the file
    gives for the larger part of the stretch is kept (a swap from a frame to the end is corrected on the shorter
    side), and each run of exchanged frames must be confirmed by the markers' distances to their rigid neighbours
    (:func:`_neighbours_confirm`), so that a missed boundary does not carry a short swap over the rest of the
    stretch.  Nothing is decided from a frame next to a gap (no prediction there): a swap that starts or ends in a gap
    is not found.  Markers closer together than the jump threshold (about ten times their median second difference,
    a few cm) are not told apart; such a swap is small for the fit too.

    Parameters
    ----------
    p : ndarray, shape (T, M, 3)
        Marker trajectories, m, in any frame (the test is rotation invariant), NaN where missing.

    Returns
    -------
    (ndarray of int, shape (T, M); list of (int, int, ndarray of bool))
        ``perm``: column ``perm[t, m]`` of the input is marker m's trajectory at frame t; and per swapped pair
        ``(a, b, frames)``, the frames at which a and b are exchanged.
    """
    p = np.asarray(p, float)
    T, M, _ = p.shape
    if T < 4 or M < 2:
        return np.tile(np.arange(M), (T, 1)), []
    with np.errstate(invalid="ignore"):
        en = np.linalg.norm(p[2:] - 2 * p[1:-1] + p[:-2], axis=2)  # (T-2, M): the jump at frame t = index + 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a marker never present: all-NaN median
        J = SWAP_JUMP_MEDIANS * np.nanmedian(en, axis=0) + SWAP_JUMP_FLOOR_M
    J = np.where(np.isfinite(J), J, np.inf)
    # candidate frames: two markers jump there in the file, or the frame after (a boundary's second difference spans
    # three frames); corrections only remove jumps, so the file's are a superset of the corrected data's
    jumped = np.nan_to_num(en, nan=0.0) > J
    cand = np.flatnonzero(jumped.sum(axis=1) >= 2) + 2
    cand = np.unique(np.concatenate([cand, cand + 1]))
    cand = cand[cand < T]
    toggles: dict = {}
    cur = p.copy()
    for t in cand:
        pred = 2 * cur[t - 1] - cur[t - 2]
        e = np.linalg.norm(cur[t] - pred, axis=1)
        jm = np.flatnonzero(np.isfinite(e) & (e > J))
        if len(jm) < 2:
            continue
        D = np.linalg.norm(cur[t, jm][:, None] - pred[jm][None], axis=2)  # D[i, j]: jumper i from jumper j's prediction
        ratio = (D + D.T) / (e[jm][:, None] + e[jm][None])  # each pair's exchanged over kept prediction error
        ratio[np.tril_indices(len(jm))] = np.inf
        i, j = np.unravel_index(int(np.argmin(ratio)), ratio.shape)
        if not ratio[i, j] < SWAP_RATIO:
            continue
        a, b = jm[i], jm[j]
        cur[t:, [a, b]] = cur[t:, [b, a]]
        toggles.setdefault((int(min(a, b)), int(max(a, b))), []).append(int(t))
    if not toggles:
        return np.tile(np.arange(M), (T, 1)), []
    # per pair: the exchanged frames (parity of its boundaries), the labelling the file gives for the minority of the
    # frames, each run confirmed by the rigid neighbours.  A marker in two pairs (labels rotating among three markers) is
    # left as the file gives it: which label is whose is not decided from pairwise exchanges.
    counts: dict = {}
    for a, b in toggles:
        counts[a] = counts.get(a, 0) + 1
        counts[b] = counts.get(b, 0) + 1
    perm = np.tile(np.arange(M), (T, 1))
    swaps = []
    for (a, b), ts in toggles.items():
        if counts[a] > 1 or counts[b] > 1:
            continue
        # A swap does not outlast a gap of either marker (after one the labels are the capture software's new
        # guess): per stretch where both are present, the boundaries in it alternate the labelling, and each run of the
        # exchange must be confirmed by the rigid neighbours against all other frames.
        both = np.isfinite(p[:, [a, b]]).all(axis=(1, 2))
        frames = np.zeros(T, bool)
        for s0, e0 in true_runs(both):
            inside = [t for t in ts if s0 < t < e0]
            if not inside:
                continue
            alt = np.zeros(T, bool)
            for t in inside:
                alt[t:e0] ^= True
            # the exchange is the minority of the stretch's frames (the file's labels are right most of the time)
            cand_frames = (alt if alt[s0:e0].sum() <= 0.5 * (e0 - s0) else ~alt) & both
            cand_frames[:s0] = cand_frames[e0:] = False
            ref = frames | cand_frames
            runs = true_runs(cand_frames)
            if runs and all(_neighbours_confirm(p, a, b, ref, s, e) for s, e in runs):
                frames |= cand_frames
        if frames.any():
            perm[frames, a], perm[frames, b] = b, a
            swaps.append((a, b, frames))
    return perm, swaps


#: Rigid neighbours of a marker used to confirm a swap: the markers whose distance to it varies least (median absolute
#: deviation over the unswapped frames), up to this many.
SWAP_NEIGHBOURS = 3
#: ... and the exchanged labels must fit better in at least this fraction of the run's frames (a run extended past a
#: missed boundary fits worse in the frames past it).
SWAP_CONFIRM_FRACTION = 0.8


def _distance_spread(D: np.ndarray):
    """Per column of distances ``D`` (frames, M) from one marker: the median and the median absolute deviation about it
    (how rigidly each marker keeps its distance), m; the deviation infinite for a marker never seen with it."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # markers never seen with it: all-NaN columns
        med = np.nanmedian(D, axis=0)
        mad = np.nanmedian(np.abs(D - med), axis=0)
    mad[~np.isfinite(mad)] = np.inf
    return med, mad


def _neighbours_confirm(p, a, b, frames, s, e) -> bool:
    """Whether the distances of a and b to their rigid neighbours say that frames s:e hold them exchanged.

    Independent of the jumps that proposed the run: a marker keeps its distances to the markers on its segment, so in a
    run where a and b are exchanged, each is at the other's distances from them.  The run is confirmed when the
    exchanged labels fit those distances less than half as badly as the file's (median over the run's frames) and
    better in :data:`SWAP_CONFIRM_FRACTION` of its frames; a missed boundary (a run that would extend a short swap over
    the rest of the trial) fits worse past it and is refused.
    """
    ref = ~frames
    cost_keep, cost_swap = [], []
    for m, o in ((a, b), (b, a)):
        with np.errstate(invalid="ignore"):
            med, mad = _distance_spread(np.linalg.norm(p[ref][:, [m]] - p[ref], axis=2))
        mad[[a, b]] = np.inf
        nb = [c for c in np.argsort(mad)[:SWAP_NEIGHBOURS] if np.isfinite(mad[c])]
        if not nb:
            return False
        run = p[s:e]
        cost_keep.append(np.abs(np.linalg.norm(run[:, [m]] - run[:, nb], axis=2) - med[nb]))
        cost_swap.append(np.abs(np.linalg.norm(run[:, [o]] - run[:, nb], axis=2) - med[nb]))
    ck, cs = np.concatenate(cost_keep, axis=1), np.concatenate(cost_swap, axis=1)
    both = np.isfinite(ck) & np.isfinite(cs)  # compare like with like: a term only where both labellings give it
    ck, cs = np.where(both, ck, 0.0).sum(axis=1), np.where(both, cs, 0.0).sum(axis=1)
    ev = both.any(axis=1)
    if not ev.any():
        return False
    ck, cs = ck[ev], cs[ev]
    return bool(np.median(cs) < 0.5 * np.median(ck) and np.mean(cs < ck) >= SWAP_CONFIRM_FRACTION)


def fix_label_swaps(names, p: np.ndarray, times: np.ndarray, path) -> tuple[np.ndarray, list]:
    """``p`` with the label swaps of :func:`find_label_swaps` undone, warned per pair; and notes for the provenance.

    Parameters
    ----------
    names : sequence of str
    p : ndarray, shape (T, M, 3)
    times : ndarray, shape (T,)
    path : str or path-like
        For the messages.

    Returns
    -------
    (ndarray, list of str)
    """
    perm, swaps = find_label_swaps(p)
    if not swaps:
        return p, []
    out = np.take_along_axis(p, perm[:, :, None], axis=1)
    notes = []
    for a, b, frames in swaps:
        runs = [f"{times[s]:.3f}-{times[e - 1]:.3f} s" for s, e in true_runs(frames)]
        shown = ", ".join(runs[:5]) + (f" and {len(runs) - 5} more" if len(runs) > 5 else "")
        warnings.warn(f"{path}: markers {names[a]} and {names[b]} exchange labels at {shown} ({int(frames.sum())} frame(s)): "
                      "their trajectories jump onto each other's path there, so they are read swapped back; relabel them in "
                      "the capture software (gaitopt run/batch --keep-labels, or read_trial(..., fix_swaps=False), keeps the file's labels)", stacklevel=4)
        notes.append(f"labels {names[a]}/{names[b]} swapped back in {int(frames.sum())} frame(s) ({len(runs)} run(s))")
    return out, notes


# --------------------------------------------------------------------------------------------
# Misplaced pieces
# --------------------------------------------------------------------------------------------

#: A piece of a marker's trajectory whose distances to the marker's rigid neighbours are off their usual values by more
#: than this (m, median over the piece, above the marker's own median elsewhere) is not that marker: skin markers move
#: on the bone they track by up to 2-4 cm (soft-tissue artefact, thigh the worst: Leardini et al. 2005, Gait Posture
#: 21:212), so two markers' distance on one segment changes by about as much; another marker's piece is off by the
#: distance between the two (a heel for a toe: 15-25 cm).
MISPLACED_EXCESS_M = 0.04
#: Fewest frames of a marker outside a piece for the piece to be judged.
MISPLACED_MIN_REFERENCE = 10
#: A neighbour is rigid when its distance to the marker varies by at most this (m, median absolute deviation): a quarter of
#: :data:`MISPLACED_EXCESS_M`, so that the distances a piece is judged by move by much less than the excess tested.
MISPLACED_RIGID_MAD_M = 0.01


def find_misplaced_pieces(p: np.ndarray) -> list:
    """Pieces of marker trajectories (runs between gaps) that are not where the marker's rigid neighbours put it.

    A capture system labels a trajectory piece by piece: after an occlusion the piece that reappears gets a label of its
    own, and sometimes the wrong one (another marker's, or a ghost's); merging duplicate labels can do the same.  Within
    one piece, two labels exchanged show as jumps (:func:`find_label_swaps`); a wrong piece between gaps shows only in
    where it is: its distances to the markers that keep a nearly constant distance to this marker are off.  The rigid
    neighbours are the markers whose distance to it varies least over its frames (median absolute deviation at most
    :data:`MISPLACED_RIGID_MAD_M`, the best 2 × :data:`SWAP_NEIGHBOURS` of them); per frame the deviation is the median
    over the best :data:`SWAP_NEIGHBOURS` present of their distances' departures from their medians.  A piece is
    misplaced when its median deviation exceeds the marker's median over its other frames by more than
    :data:`MISPLACED_EXCESS_M`.  Only a marker seen in more than one piece and with rigid neighbours is judged, and only a
    piece outside which the marker has most of its frames (and at least :data:`MISPLACED_MIN_REFERENCE`): the labels the
    file gives most of the time are taken as right.  Cost: one pass over the frames per marker with gaps.

    Parameters
    ----------
    p : ndarray, shape (T, M, 3)
        Marker trajectories, m, NaN where missing.

    Returns
    -------
    list of (int, int, int, float, float)
        ``(marker, start, stop, deviation_m, reference_deviation_m)`` per misplaced piece (frames ``start:stop``).
    """
    p = np.asarray(p, float)
    T, M, _ = p.shape
    seen = np.isfinite(p).all(axis=2)
    out = []
    for a in range(M):
        runs = true_runs(seen[:, a])
        if len(runs) < 2:
            continue
        sa = seen[:, a]
        n_seen = int(sa.sum())
        with np.errstate(invalid="ignore"):
            D = np.linalg.norm(p - p[:, [a]], axis=2)  # (T, M): distances to marker a
        d_ref, mad = _distance_spread(D[sa])
        mad[a] = np.inf
        nb = [int(c) for c in np.argsort(mad)[:2 * SWAP_NEIGHBOURS] if mad[c] <= MISPLACED_RIGID_MAD_M]
        if not nb:
            continue
        dev = np.abs(D[:, nb] - d_ref[nb])  # (T, K), NaN where a neighbour is missing; columns in rank order
        ok = np.isfinite(dev)
        best = ok & (np.cumsum(ok, axis=1) <= SWAP_NEIGHBOURS)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            dev_f = np.nanmedian(np.where(best, dev, np.nan), axis=1)  # (T,)
        for s, t in runs:
            rest = sa.copy()
            rest[s:t] = False
            n_rest = int(rest.sum())
            if n_rest < max(MISPLACED_MIN_REFERENCE, n_seen - n_rest + 1):
                continue
            piece, other = dev_f[s:t], dev_f[rest]
            if not (np.isfinite(piece).any() and np.isfinite(other).any()):
                continue
            dev_piece, dev_rest = float(np.nanmedian(piece)), float(np.nanmedian(other))
            if dev_piece - dev_rest > MISPLACED_EXCESS_M:
                out.append((a, s, t, dev_piece, dev_rest))
    return out


def drop_misplaced_pieces(names, p: np.ndarray, times: np.ndarray, path) -> tuple[np.ndarray, list]:
    """``p`` with the pieces of :func:`find_misplaced_pieces` missing (NaN), warned once; and notes for the provenance."""
    found = find_misplaced_pieces(p)
    if not found:
        return p, []
    out = np.array(p, float, copy=True)
    described, notes = [], []
    for a, s, t, dev, ref in found:
        out[s:t, a] = np.nan
        described.append(f"{names[a]} at {times[s]:.3f}-{times[t - 1]:.3f} s ({t - s} frame(s), {1000 * dev:.0f} mm off its "
                         f"neighbours' distances, {1000 * ref:.0f} mm elsewhere)")
        notes.append(f"marker {names[a]} left out at {times[s]:.3f}-{times[t - 1]:.3f} s: misplaced piece")
    shown = "; ".join(described[:6]) + (f"; and {len(described) - 6} more" if len(described) > 6 else "")
    warnings.warn(f"{path}: marker trajectory piece(s) between gaps that are not where the marker's rigid neighbours put it, read "
                  f"as missing: {shown}; such a piece was labelled after an occlusion with another marker's name (or a ghost's): "
                  "relabel it in the capture software (gaitopt run/batch --keep-labels, or read_trial(..., drop_misplaced=False), keeps it)", stacklevel=4)
    return out, notes


def repair_labels(names, p: np.ndarray, times: np.ndarray, path, *, fix_swaps: bool = True, drop_misplaced: bool = True):
    """The readers' label repairs, in order: exchanged labels undone (:func:`fix_label_swaps`), then misplaced pieces read
    as missing (:func:`drop_misplaced_pieces`); each warned.  Returns ``(p, notes)``."""
    notes: list = []
    if fix_swaps:
        p, more = fix_label_swaps(names, p, times, path)
        notes.extend(more)
    if drop_misplaced:
        p, more = drop_misplaced_pieces(names, p, times, path)
        notes.extend(more)
    return p, notes
