"""Subject calibration of the shipped models: segment scales and marker offsets, fitted with the poses.

Method (a maximum-a-posteriori fit in the spirit of AddBiomechanics, Werling et al. 2023):

Unknowns: the poses ``q_f`` of F calibration frames, one length scale ``s_g`` per segment group
(pelvis, torso, each thigh, shank and foot), and an offset ``δ_m`` of every marker from its
anatomical placement in the marker set.  Model marker positions are
``p_BM = s_g · p̄_BM + δ_m`` (``p̄`` the placement on the height-scaled model) and every joint
offset expressed in a segment scales with that segment.  The cost is

.. math::

    \\sum_f \\sum_m \\frac{\\lVert p_{WM}(q_f; s, δ) - \\hat p_{WM,f} \\rVert^2}{σ_m^2}
    + \\sum_g \\frac{(s_g - \\bar s)^2}{σ_s^2} + \\sum_m \\frac{\\lVert δ_m \\rVert^2}{σ_δ^2}
    + \\sum_f \\sum_{j} \\frac{q_{f,j}^2}{σ_q^2}

with ``σ_m = 1 cm`` (marker noise plus soft tissue), ``σ_s = 0.1`` (segment lengths within ±10 %
of the stature-based estimate: the scatter of segment-to-stature ratios in anthropometric
tables), ``σ_δ = 2 cm`` (marker placement on palpated landmarks) and, on a static trial,
``σ_q = 20°`` on the joint angles (standing upright); on a dynamic trial a weak ``σ_q = 1 rad``
(57°, the order of the largest joint excursions in walking: knee flexion about 60°, Perry and
Burnfield 2010), which pulls a coordinate the frame's markers resolve to ±5° towards zero by under 1 % of
its angle (σ²/(σ² + σ_q²)) but holds one they barely see (a subtalar angle with the foot's markers nearly in line) instead of
letting it wander to its range limit: without it the fit on such a trial crawled along that
near-null direction, stopped at its iteration limit unconverged, and its result changed by 1e-5
with the BLAS thread count.  It is solved by Levenberg-Marquardt with
the frame poses eliminated (Schur complement), in two stages: first one common scale
``s̄`` with no offsets (it gives the stature when the file does not), then the per-segment scales
(prior mean ``s̄``) and the offsets.  Frames: a static trial's frames (up to ``max_frames``), or,
without one, ``max_frames`` frames spread over the dynamic trial, so the range of motion
identifies the joint centres.

Coordinates the marker set cannot resolve (marker-based posterior sd above 10° at σ_m, e.g. a
subtalar joint seen only by heel and toe markers, an mtp joint without toe markers) are locked at
their default in the calibrated model.

Sole points (``sole_landmarks=True``; off by default).  The generic sole contact points (heel, 1st and
5th metatarsal heads, toe; :mod:`gaitopt.model.humanoid`) are fixed in the calcaneus frame, while the fit
moves the foot's markers from their anatomical placement wherever the subject's foot is not where the
generic chain puts it.  The foot's landmarks are the fitted markers on the calcaneus, toes and talus and
the malleolus markers on the tibia (within :data:`SOLE_LANDMARK_RADIUS` of the ankle), in calcaneus
coordinates at the zero pose; the rigid motion of the sole plane (a turn about the vertical and a shift,
least squares, a shift only when the landmarks do not span :data:`SOLE_YAW_MIN_SPREAD` along the foot)
that carries their anatomical placements onto their calibrated positions is applied to the contact points
(their heights are kept: :func:`gaitopt.grf.detect_contacts` measures each point's rest height).  On the
held-out Plug-in Gait trials the fit moves the ankle markers 27-54 mm and the heel markers 48-61 mm
medially (Plug-in Gait's own ankle centres in PiG_Motion3_FF lie 18-22 mm medial of the model's, its knee
centres within 7 mm: the hinge-knee shank carries the ankle lateral, and the foot lacks the subject's
toe-out), which put the plates' loading-response CoP 38-50 mm medial of the active sole points' centroid;
the sole motion turns the foot by 15-20° and moves the heel points 30-63 mm medially.  Measured with it on
(``studies/split_diagnosis.py``, ``studies/consistency_study.py --c3d --no-plates --skip-main``,
``studies/grf_study.py``): the held-out split's 8 windows, median vertical 5.93 -> 6.00 %BW, worst 12.97 ->
11.26, AP 3.27 -> 3.45, ML 1.8 -> 1.5, CoP 33.1 -> 19.9 mm; the consistent solve without plates 12.3 ->
6.7 / 18.7 -> 10.4 / 3.8 -> 3.6 / 1.7 -> 1.7 / 32.4 -> 21.8 mm.  The split of the plates' own summed wrench
gains most (grf_study ``measured-split``: Vicon_analysis right CoP 28.1 -> 8.7 mm and ML 1.6 -> 0.6 %BW,
gait-pig CoP 15.2 / 19.3 -> 6.1 / 9.9 mm), while some rows lose (QP vertical PiG_Motion3_FF 5.73 / 6.50 ->
6.11 / 6.97 %BW; AP up to +0.3 %BW on several rows): the loss is in double support (the
leading foot takes its load early: PiG_Motion3_FF left, mean error in the first half of double support
+8.2 -> +11.0 %BW), where the feet's vertical shares follow the kinematics' ZMP across the feet, now
closer together; shifting the model's CoM by the plates' estimate of its error (a diagnosis, not a
method) does not remove it.  Hence off by default.

The calibrated model is written as SDFormat (the shipped generator's file with the segment
offsets, inertial frames, contact points and markers replaced) plus a JSON of the scales and
offsets; :func:`load_calibrated` reads it back for the other trials of the subject.
"""

from __future__ import annotations

import json
import os
import time
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from gaitopt.errors import InputFileError, MissingDataError, ModelError, SolveError
from gaitopt.frames import GRAVITY_W
from gaitopt.io.files import atomic_write_text
from gaitopt.io.trial import source_name
from gaitopt.kinematics._fastfk import KinematicTree
from gaitopt.kinematics._solver import CALIBRATION, bound_active_set, project
from gaitopt.kinematics.ik import IKProblem, solve_frames
from gaitopt.kinematics.segments import assign_segments, place_markers
from gaitopt.kinematics.trunk import upright_trunk_values
from gaitopt.model import humanoid, load_model, markersets
from gaitopt.model.labels import match_labels
from gaitopt.model.model import ContactSpec, Coordinate, MarkerSpec, Model
from gaitopt.numfmt import format_number, format_vector

__all__ = ["Calibration", "calibrate", "calibrate_for_trial", "load_calibrated", "detect_marker_set", "match_marker_labels", "moved_markers",
           "MARKER_NOISE_SD_M", "SCALE_PRIOR_SD", "OFFSET_PRIOR_SD_M", "STATIC_POSE_PRIOR_SD_RAD",
           "DYNAMIC_POSE_PRIOR_SD_RAD"]

MARKER_NOISE_SD_M = 0.01
"""σ_m: marker noise plus soft-tissue motion, m."""
SCALE_PRIOR_SD = 0.10
"""σ_s: relative scatter of a segment's length around the stature-based estimate."""
OFFSET_PRIOR_SD_M = 0.02
"""σ_δ: marker placement uncertainty on a palpated landmark, m."""
STATIC_POSE_PRIOR_SD_RAD = np.deg2rad(20.0)
"""σ_q: joint angles of an upright standing (static) trial around zero, rad."""
DYNAMIC_POSE_PRIOR_SD_RAD = 1.0
"""σ_q of a dynamic trial, rad: weak; it holds a coordinate the frame's markers barely resolve near
zero instead of at its range limit and pulls one they resolve to ±5° by under 1 % of its angle."""

# Segment groups of the shipped humanoid (bodies scaled together).
_HUMANOID_GROUPS = {
    "pelvis": ("pelvis",),
    "torso": ("torso",),
    "thigh_r": ("femur_r",),
    "shank_r": ("tibia_r",),
    "foot_r": ("talus_r", "calcn_r", "toes_r"),
    "thigh_l": ("femur_l",),
    "shank_l": ("tibia_l",),
    "foot_l": ("talus_l", "calcn_l", "toes_l"),
}


@dataclass(frozen=True)
class Calibration:
    """A shipped model calibrated to one subject.

    Attributes
    ----------
    model : gaitopt.model.model.Model
        The calibrated model (markers moved, segments scaled).
    base_model : str
        Shipped model name it was built from.
    height_m, mass_kg : float
        Subject stature and mass used (stature estimated by the fit when not given).
    marker_sets : tuple of str
    segment_scales : dict
        Group name -> scale relative to the stature-scaled model (1 = as predicted from height).
    marker_offsets : dict
        Marker name -> offset ``δ`` (3,) from the anatomical placement, body frame, m.
    marker_rms_m : float
        RMS marker error over the calibration frames, m.
    source : str
        What it was calibrated on.
    frames_used : int
    sdf_text : str
        SDFormat of the calibrated model.
    info : dict
        Iterations, wall time, priors, per-marker RMS.
    calibrated : bool
        False when the model was only scaled to the given height (no fit).
    """

    model: object
    base_model: str
    height_m: float
    mass_kg: float
    marker_sets: tuple
    segment_scales: dict
    marker_offsets: dict
    marker_rms_m: float
    source: str
    frames_used: int
    sdf_text: str
    info: dict = field(default_factory=dict)
    calibrated: bool = True

    def __iter__(self):
        """Unpacks as ``(model, summary)``: ``model, summary = calibrate(...)``."""
        return iter((self.model, self.to_json()))

    def to_json(self) -> dict:
        """The scales, offsets and subject data as a JSON-serialisable dict."""
        return {
            "format": "gaitopt-calibration-1",
            "base_model": self.base_model,
            "height_m": self.height_m,
            "mass_kg": self.mass_kg,
            "marker_sets": list(self.marker_sets),
            "segment_scales": {k: float(v) for k, v in self.segment_scales.items()},
            "marker_offsets_m": {k: [float(x) for x in v] for k, v in self.marker_offsets.items()},
            "markers": {m.name: {"body": m.body, "p_BM_m": [float(x) for x in m.p_BM]} for m in self.model.markers},
            "marker_rms_m": self.marker_rms_m,
            "source": self.source,
            "frames_used": self.frames_used,
            "locked_coordinates": list(self.model.metadata.get("locked_coordinates", ())),
            "locked_values": {k: float(v) for k, v in (self.model.metadata.get("locked_values") or {}).items()},
            "priors": self.info.get("priors", {}),
        }

    def with_mass(self, mass_kg: float) -> "Calibration":
        """The same subject at another body mass, without fitting again.

        Every segment's mass and inertia scale with the body mass; segment lengths, joint centres,
        marker placements and locked values do not depend on it, so they are kept exactly (the
        kinematics solved on this model stay valid).  For a fitted calibration the SDF is generated again
        at ``mass_kg`` with the same scales and markers; for a shipped model only scaled to a stature it
        is loaded again at that stature and mass.

        Parameters
        ----------
        mass_kg : float
            Body mass, kg (> 0).

        Returns
        -------
        Calibration
            Same fields, ``mass_kg`` and ``model`` (and ``sdf_text``) at the new mass.

        Raises
        ------
        gaitopt.errors.ModelError
            When the model is not a shipped humanoid (a file model's masses are its own).
        """
        if not (mass_kg > 0 and np.isfinite(mass_kg)):
            raise ValueError(f"mass_kg must be a positive number of kg, got {mass_kg!r}")
        if self.base_model not in humanoid.SHIPPED_NAMES:
            raise ModelError(f"{self.source}: only a shipped model's mass can be changed (this model is {self.base_model or 'a file'})")
        if not self.calibrated:
            m = humanoid.load_shipped(self.base_model, height_m=self.height_m, mass_kg=float(mass_kg), markerset=self.marker_sets)
            return replace(self, model=m, mass_kg=float(mass_kg))
        md = dict(self.model.metadata)
        markers = {m.name: (m.body, np.asarray(m.p_BM, float)) for m in self.model.markers}
        sdf_text = _calibrated_sdf(self.base_model, self.height_m, float(mass_kg), md.get("sex", humanoid.VARIANTS[self.base_model]["sex"]), self.info["body_scales"], markers,
                                   self.marker_sets, soles=bool(md.get("sole_placement")))
        keys = ("height_m", "mass_kg", "sex", "segment_scales", "locked_coordinates", "locked_values", "sole_placement")
        meta = {k: md[k] for k in keys if k in md}
        meta["mass_kg"] = float(mass_kg)
        model = _model_from_sdf(sdf_text, self.base_model, self.marker_sets, keep=list(markers), source=self.model.source, metadata=meta)
        return replace(self, model=model, mass_kg=float(mass_kg), sdf_text=sdf_text, info={**self.info, "mass_changed_from_kg": self.mass_kg})

    def save(self, stem: str | os.PathLike) -> list:
        """Write ``<stem>.sdf`` and ``<stem>.json`` atomically; returns both paths.

        Parameters
        ----------
        stem : str or path-like
            Path without extension.

        Returns
        -------
        list of pathlib.Path
        """
        stem = Path(stem)
        sdf, js = stem.with_suffix(".sdf"), stem.with_suffix(".json")
        d = self.to_json()
        d["sdf"] = sdf.name
        atomic_write_text(sdf, self.sdf_text, create_parents=True)
        atomic_write_text(js, json.dumps(d, indent=2) + "\n", create_parents=True)
        return [sdf, js]


# ----------------------------------------------------------------------------- marker sets
def match_marker_labels(labels: Sequence[str], *, source: str = "the trial", min_labels: int = 3):
    """A trial's labels mapped onto the shipped placements, protocol recognised by its spelling.

    Parameters
    ----------
    labels : sequence of str
    source : str
        Name of the trial file, for the error message.
    min_labels : int
        Fewest mapped labels accepted (default 3).

    Returns
    -------
    gaitopt.model.labels.LabelMatch
        ``mapping`` trial label -> shipped label, ``sets``, ``protocol``.

    Raises
    ------
    MissingDataError
        When fewer than ``min_labels`` labels map onto a shipped placement.
    """
    match = match_labels(labels)
    if len(match.mapping) < min_labels:
        have = [str(x) for x in labels]
        shown = ", ".join(sorted(have)[:12]) + (f", ... ({len(have)} labels)" if len(have) > 12 else "")
        examples = ", ".join(m.name for m in markersets.marker_set("plugin_gait")[:6])
        raise MissingDataError(
            f"{source}: its markers ({shown}) match no shipped marker set ({len(match.mapping)} "
            f"{'label names' if len(match.mapping) == 1 else 'labels name'} a known "
            f"landmark of Plug-in Gait, Helen Hayes, CAST, ISB, gait2392 or Rajagopal), "
            f"so the shipped model cannot be placed on them; run with --model MODEL.osim (an OpenSim model whose markers have "
            f"these names), or relabel the anatomical markers with Plug-in Gait ({examples}, ...), ISB or gait2392 names"
        )
    return match


def detect_marker_set(labels: Sequence[str], *, source: str = "the trial") -> tuple:
    """The shipped marker set(s) that hold a trial's labels (after :mod:`gaitopt.model.labels` aliasing).

    Parameters
    ----------
    labels : sequence of str
    source : str
        Name of the trial file, for the error message.

    Returns
    -------
    tuple of str
        The sets holding the mapped placements, the one with the most first (``joint_centres``
        last).

    Raises
    ------
    MissingDataError
        When fewer than 3 labels map onto a shipped placement.
    """
    return _ordered_sets(match_marker_labels(labels, source=source))


def _ordered_sets(match) -> tuple:
    targets = set(match.mapping.values())
    counts = {n: sum(m.name in targets for m in markersets.marker_set(n)) for n in match.sets}
    main = sorted((n for n in counts if n != "joint_centres"), key=lambda n: -counts[n])
    return tuple(main + [n for n in counts if n == "joint_centres"])


def _segments_from_data(trial, error, src):
    """Clusters assigned to segments from the motion (:mod:`gaitopt.kinematics.segments`), or ``error``
    (with what the data showed) when not even a pelvis-and-leg chain can be placed."""
    a = assign_segments(trial)
    legs = [s for s in ("thigh_r", "shank_r", "thigh_l", "shank_l") if s in a.segments]
    if "pelvis" not in a.segments or len(legs) < 2:
        raise MissingDataError(
            f"{error}; nor could its markers be placed from the data ({len(a.clusters)} rigid clusters of >= 3 markers; "
            f"{a.summary()})") from None
    unplaced = [n for n in a.unplaced if not n.startswith("*") and not _MODEL_OUTPUT.match(n)]
    warnings.warn(f"{src}: no protocol names these markers; placed from the data (rigid clusters, joint centres from the motion): "
                  f"{a.summary()}" + (f"; not placed: {', '.join(unplaced)}" if unplaced else ""), stacklevel=3)
    return a


def _renamed_markers(model, mapping: dict):
    """The model's markers under the trial's labels (``mapping`` trial label -> model label)."""
    by = {m.name: m for m in model.markers}
    return [MarkerSpec(lab, by[t].body, np.asarray(by[t].p_BM, float)) for lab, t in mapping.items() if t in by]


# ----------------------------------------------------------------------------- frames
def _pick_frames(trial, names, max_frames, *, min_fraction=0.8):
    """Frames with most markers present, spread evenly over the trial."""
    idx = [trial.marker_names.index(n) for n in names if n in trial.marker_names]
    ok = np.all(np.isfinite(trial.p_WM[:, idx, :]), axis=2)  # (T, M)
    n = ok.sum(1)
    good = np.flatnonzero(n >= max(3, min_fraction * n.max()))
    if len(good) == 0:
        src = source_name(trial)
        raise MissingDataError(f"{src}: no frame has enough of the model's markers for calibration")
    if len(good) <= max_frames:
        return good
    pick = np.linspace(0, len(good) - 1, max_frames).round().astype(int)
    return good[np.unique(pick)]


# ----------------------------------------------------------------------------- the fit
class _Fit:
    """Joint LM over frame poses, segment scales and marker offsets."""

    def __init__(self, model, frames_p, frames_w, *, groups, static, priors, sigma_d=None):
        self.model = model
        self.tree = KinematicTree(model)
        self.targets = frames_p  # (F, M, 3), zeros where missing
        self.w = frames_w  # (F, M)
        self.names = [m.name for m in model.markers]
        self.slots = np.array([self.tree.body_slot(m.body) for m in model.markers])
        self.p0 = np.array([m.p_BM for m in model.markers], float)
        self.nb = len(self.tree.body_names)
        self.groups = groups  # list of (name, [slots])
        self.G = len(groups)
        self.body_group = -np.ones(self.nb, int)
        for g, (_, sl) in enumerate(groups):
            self.body_group[sl] = g
        self.marker_group = self.body_group[self.slots]
        self.static = static
        self.pr = priors
        self.sigma_d = np.full(len(self.names), priors["sigma_d"]) if sigma_d is None else np.asarray(sigma_d, float)

    def body_scale(self, s):
        bs = np.ones((self.nb, 3))
        has = self.body_group >= 0
        bs[has] = s[self.body_group[has], None]
        return bs

    def marker_p(self, s, d):
        ms = np.where(self.marker_group >= 0, s[np.maximum(self.marker_group, 0)], 1.0)
        return self.p0 * ms[:, None] + d

    def residual_parts(self, q, s, d, *, jac=True):
        bs = self.body_scale(s)
        pB = self.marker_p(s, d)
        if jac:
            p, J = self.tree.points(q, self.slots, pB, body_scale=bs)
        else:
            p = self.tree.points(q, self.slots, pB, body_scale=bs, jacobian=False)
            J = None
        r = (p - self.targets) * np.sqrt(self.w)[..., None] / self.pr["sigma_m"]
        return p, r, J

    def cost(self, q, s, d, s_bar, use_scales, use_offsets):
        _, r, _ = self.residual_parts(q, s, d, jac=False)
        c = float((r**2).sum())
        c += self._prior_cost(q, s, d, s_bar, use_scales, use_offsets)
        return c

    def _prior_cost(self, q, s, d, s_bar, use_scales, use_offsets):
        c = 0.0
        if use_scales:
            c += float((((s - s_bar) / self.pr["sigma_s"]) ** 2).sum())
        if use_offsets:
            c += float(((d / self.sigma_d[:, None]) ** 2).sum())
        if self.pr["sigma_q"]:
            c += float(((q[:, self.joint_idx] / self.pr["sigma_q"]) ** 2).sum())
        return c

    def solve(self, q, s, d, *, s_bar, mode, max_iterations=40, tol=1e-9):
        """mode: 'global' (one common scale, no offsets) or 'full'."""
        model = self.model
        F, nq = q.shape
        M = len(self.names)
        free = ~model.locked
        root = set(model.coordinate_index(n) for n in model.floating_coordinates)
        self.joint_idx = np.array([i for i in range(nq) if i not in root and model.coordinate_units[i] == "rad"], int)
        lo, hi = model.lower, model.upper
        use_offsets = mode == "full"
        use_scales = mode == "full"
        # theta = [scales (G or 1), offsets (3M or 0)]
        n_s = self.G if mode == "full" else 1
        n_d = 3 * M if use_offsets else 0
        n_t = n_s + n_d
        mu = CALIBRATION.initial
        cost = self.cost(q, s, d, s_bar, use_scales, use_offsets)
        it = 0
        for it in range(1, max_iterations + 1):
            p, r, Jq = self.residual_parts(q, s, d)
            sw = (np.sqrt(self.w)[..., None] / self.pr["sigma_m"])  # (F, M, 1)
            Jq = (Jq * sw[..., None]).reshape(F, 3 * M, nq)
            rf = r.reshape(F, 3 * M)
            # Scale Jacobian by forward differences (G cheap batched FK evaluations).
            Js = np.zeros((F, 3 * M, n_s))
            h = 1e-6
            for k in range(n_s):
                s2 = s.copy()
                if mode == "full":
                    s2[k] += h
                else:
                    s2 = s + h
                p2 = self.tree.points(q, self.slots, self.marker_p(s2, d), body_scale=self.body_scale(s2), jacobian=False)
                Js[:, :, k] = ((p2 - p) / h * sw).reshape(F, 3 * M)
            # Normal equations (the offset Jacobian is block-sparse: ∂p_m/∂δ_m = R_WB), frame poses eliminated.
            JqT = Jq.transpose(0, 2, 1)
            Hqq = np.matmul(JqT, Jq)
            gq = np.matmul(JqT, rf[..., None])[..., 0]
            Hqt = np.zeros((F, nq, n_t))
            Hqt[:, :, :n_s] = np.matmul(JqT, Js)
            Js2 = Js.reshape(-1, n_s)
            Htt = np.zeros((n_t, n_t))
            Htt[:n_s, :n_s] = Js2.T @ Js2
            gt = np.zeros(n_t)
            gt[:n_s] = Js2.T @ rf.reshape(-1)
            if use_offsets:
                q_d, _ = self.tree.drake_positions_and_map(q)
                R_WB, _, _, _ = self.tree.body_poses(q_d, self.body_scale(s))
                Dm = R_WB[:, self.slots] * sw[..., None]  # (F, M, 3, 3): weighted ∂p/∂δ
                Jq4 = Jq.reshape(F, M, 3, nq)
                Hqt[:, :, n_s:] = np.einsum("fmri,fmrc->fimc", Jq4, Dm).reshape(F, nq, 3 * M)
                Js4 = Js.reshape(F, M, 3, n_s)
                Hso = np.einsum("fmrk,fmrc->kmc", Js4, Dm).reshape(n_s, 3 * M)
                Htt[:n_s, n_s:] = Hso
                Htt[n_s:, :n_s] = Hso.T
                Doo = np.einsum("fmrc,fmre->mce", Dm, Dm)  # (M, 3, 3) block diagonal
                for m in range(M):
                    Htt[n_s + 3 * m : n_s + 3 * m + 3, n_s + 3 * m : n_s + 3 * m + 3] = Doo[m]
                gt[n_s:] = np.einsum("fmrc,fmr->mc", Dm, rf.reshape(F, M, 3)).reshape(-1)
            if self.pr["sigma_q"] and len(self.joint_idx):
                ji = self.joint_idx
                Hqq[:, ji, ji] += 1.0 / self.pr["sigma_q"] ** 2
                gq[:, ji] += q[:, ji] / self.pr["sigma_q"] ** 2
            if use_scales:
                Htt[np.arange(n_s), np.arange(n_s)] += 1.0 / self.pr["sigma_s"] ** 2
                gt[:n_s] += (s - s_bar) / self.pr["sigma_s"] ** 2
            if use_offsets:
                sd2 = np.repeat(self.sigma_d, 3) ** 2
                Htt[n_s + np.arange(n_d), n_s + np.arange(n_d)] += 1.0 / sd2
                gt[n_s:] += d.reshape(-1) / sd2
            fixed = bound_active_set(q, gq, lo, hi, free)
            dq_all, dt = _schur_step(Hqq, gq, Hqt, Htt, gt, fixed, mu)
            q_try = project(q + dq_all, lo, hi)
            if mode == "full":
                s_try = np.clip(s + dt[:n_s], 0.5, 2.0)
            else:
                s_try = np.clip(s + dt[0], 0.5, 2.0)
            d_try = d + (dt[n_s:].reshape(M, 3) if use_offsets else 0.0)
            c_try = self.cost(q_try, s_try, d_try, s_bar, use_scales, use_offsets)
            if c_try <= cost:
                dec = cost - c_try
                q, s, d, cost = q_try, s_try, d_try, c_try
                mu = CALIBRATION.accepted(mu)
                if dec <= tol * cost:
                    break
            else:
                mu = CALIBRATION.rejected(mu)
                if CALIBRATION.exhausted(mu):
                    break
        return q, s, d, cost, it


def _schur_step(Hqq, gq, Hqt, Htt, gt, fixed, mu):
    """Damped Gauss-Newton step with the per-frame pose blocks eliminated."""
    F, nq, _ = Hqq.shape
    n_t = len(gt)
    eye = np.eye(nq)
    d = np.einsum("fii->fi", Hqq)
    A = Hqq + mu * np.maximum(d, 1e-9)[:, :, None] * eye
    A = np.where(fixed[:, :, None] | fixed[:, None, :], 0.0, A)
    A[:, np.arange(nq), np.arange(nq)] = np.where(fixed, 1.0, A[:, np.arange(nq), np.arange(nq)])
    gq = np.where(fixed, 0.0, gq)
    B = np.where(fixed[:, :, None], 0.0, Hqt)
    Ainv_g = np.linalg.solve(A, gq[..., None])[..., 0]
    Ainv_B = np.linalg.solve(A, B)
    B2, X2 = B.reshape(F * nq, n_t), Ainv_B.reshape(F * nq, n_t)
    S = Htt + mu * np.diag(np.maximum(np.diag(Htt), 1e-9)) - B2.T @ X2
    rhs = gt - B2.T @ Ainv_g.reshape(-1)
    if n_t:
        dt = -np.linalg.solve(S, rhs)
    else:
        dt = np.zeros(0)
    dq = -(Ainv_g + Ainv_B @ dt)
    return dq, dt


def _groups_for(model):
    tree_bodies = {m.body for m in model.markers}
    plant = model.plant
    names = []
    for bi in range(plant.num_bodies()):
        from pydrake.multibody.tree import BodyIndex

        names.append(plant.get_body(BodyIndex(bi)).name())
    if all(b in names for bs in _HUMANOID_GROUPS.values() for b in bs):
        return {g: bs for g, bs in _HUMANOID_GROUPS.items()}
    # Any other model: every massive body is its own segment.
    ctx = plant.CreateDefaultContext()
    out = {}
    for bi in range(1, plant.num_bodies()):
        from pydrake.multibody.tree import BodyIndex

        b = plant.get_body(BodyIndex(bi))
        if b.get_mass(ctx) > 0 or b.name() in tree_bodies:
            out[b.name()] = (b.name(),)
    return out


@dataclass(frozen=True)
class _Start:
    """Where a calibration starts: the model whose markers are fitted and the priors on it.

    ``model`` carries the prior marker placements (``present``, fitted in that order);
    ``h_given`` the stature given (m; None or 0: the fit estimates it), ``h0`` the stature (m)
    and ``mass_kg`` the mass (kg) of the prior model; ``prior_rel`` body -> scale a prior
    calibration already applied; ``scale_sd`` σ_s; ``match`` / ``placed`` how the markers were
    named (label match) or placed from the data (no protocol names the labels), else None.
    """

    model: Model
    sets: tuple
    present: list
    h_given: float | None
    h0: float
    mass_kg: float
    prior_rel: dict
    scale_sd: float
    match: object = None
    placed: object = None


def _shipped_defaults(model_name, trial, markerset, height_m, mass_kg):
    """``(name, markerset, height_m, mass_kg)``: a loaded shipped model gives its name, and its marker
    sets, stature and mass where neither the caller nor ``trial.subject`` does."""
    if isinstance(model_name, str):
        return model_name, markerset, height_m, mass_kg
    md = getattr(model_name, "metadata", {}) or {}
    if markerset is None and md.get("marker_sets"):
        markerset = tuple(md["marker_sets"])
    subj = getattr(trial, "subject", None)
    if height_m is None and not (subj is not None and subj.height_m):
        height_m = md.get("height_m")
    if mass_kg is None and not (subj is not None and subj.mass_kg):
        mass_kg = md.get("mass_kg")
    return str(md.get("base_model", getattr(model_name, "name", ""))), markerset, height_m, mass_kg


def _start_from_prior(prior, model_name, trial, moved_markers, scale_prior_sd) -> _Start:
    """Refinement: the prior calibration's model, its markers at their calibrated placements except
    the moved ones (anatomical placement again, or judged again from this trial's motion)."""
    sets = tuple(prior.marker_sets)
    h_given, h0, M_kg = prior.height_m, float(prior.height_m), float(prior.mass_kg)
    anat = humanoid.load_shipped(model_name, height_m=h0, mass_kg=M_kg, markerset=_shipped_sets(sets) or None)
    anat_p = {m.name: (m.body, m.p_BM) for m in anat.markers}
    anat_p.update({lab: anat_p[t] for lab, t in (prior.info.get("label_map") or {}).items() if t in anat_p})
    prior_rel = {b: r for b, r in prior.info.get("body_scales", {}).items()}
    base_markers = {m.name: m for m in prior.model.markers}
    present = [n for n in anat_p if n in trial.marker_names]
    present += [n for n in base_markers if n not in anat_p and n in trial.marker_names]
    specs = []
    for n in present:
        if n in set(moved_markers) and n not in anat_p:
            continue  # attached from the data, not anatomical: judged again on this trial's motion
        if n in base_markers and (n not in set(moved_markers) or n not in anat_p):
            specs.append(base_markers[n])
        else:  # anatomical placement on the calibrated segments
            b, p = anat_p[n]
            specs.append(MarkerSpec(n, b, np.asarray(p) * prior_rel.get(b, 1.0)))
    return _Start(model=prior.model.with_markers(specs), sets=sets, present=present, h_given=h_given, h0=h0, mass_kg=M_kg,
                  prior_rel=prior_rel, scale_sd=scale_prior_sd / 3.0)


def _start_from_labels(model_name, trial, markerset, height_m, mass_kg, scale_prior_sd, src) -> _Start:
    """First calibration: the shipped model at the given (or default) stature and mass, with the marker
    set(s) named, matched from the labels, or placed from the data."""
    v = humanoid.VARIANTS[model_name]
    match = placed = None
    if markerset:
        sets = tuple([markerset] if isinstance(markerset, str) else markerset)
    else:
        try:
            match = match_marker_labels(trial.marker_names, source=src)
            sets = _ordered_sets(match)
        except MissingDataError as e:  # no protocol names these labels: place the markers from the data
            placed = _segments_from_data(trial, e, src)
            sets = ("auto",)
    subj = getattr(trial, "subject", None)
    h_given = height_m if height_m is not None else (subj.height_m if subj is not None and subj.height_m else None)
    m_given = mass_kg if mass_kg is not None else (subj.mass_kg if subj is not None and subj.mass_kg else None)
    h0 = float(h_given) if h_given else float(v["height_m"])
    M_kg = float(m_given) if m_given else float(v["mass_kg"])
    prior_model = humanoid.load_shipped(model_name, height_m=h0, mass_kg=M_kg, markerset=_shipped_sets(sets) or None)
    if placed is not None:
        prior_model = prior_model.with_markers(place_markers(placed, trial, prior_model))
    if match is not None and match.renamed:  # aliased labels: the model's markers take the trial's names
        prior_model = prior_model.with_markers(_renamed_markers(prior_model, match.mapping))
        sets = tuple(sets) + ("auto",)
    present = [m.name for m in prior_model.markers if m.name in trial.marker_names]
    model = prior_model.with_markers(keep=present) if len(present) >= 4 else prior_model
    return _Start(model=model, sets=sets, present=present, h_given=h_given, h0=h0, mass_kg=M_kg, prior_rel={},
                  scale_sd=scale_prior_sd, match=match, placed=placed)


def _initial_poses(start: _Start, trial, frames, attach_unknown: bool):
    """Per-frame IK with the prior model, then the trial's unknown markers attached.

    Returns ``(start, q, targets, w, attached)``: the start with the attached markers added,
    poses (F, nq), targets (F, M, 3) m and weights (F, M) in ``start.present`` order, and the
    attachment report (marker -> dict).
    """
    model, present, sets = start.model, start.present, start.sets
    prob = IKProblem(model, trial.marker_names)
    targets, w = prob.targets(trial.p_WM[frames])
    q, *_ = solve_frames(prob, targets, w, keyframe_interval=4)
    attached = {}
    if attach_unknown and len(frames) >= 5:
        extra, report = _attach_unknown(model, trial, frames, q, known=set(present))
        attached = report
        if extra:
            model = model.with_markers(extra, replace=False)
            present = present + [m.name for m in extra]
            if "auto" not in sets:
                sets = tuple(sets) + ("auto",)
            prob = IKProblem(model, trial.marker_names)
            targets, w = prob.targets(trial.p_WM[frames])
    order = [prob.marker_names.index(n) for n in present]
    return replace(start, model=model, present=present, sets=sets), q, targets[:, order], w[:, order], attached


@dataclass(frozen=True)
class _Solved:
    """The joint fit's result: ``q`` (F, nq) poses, ``s`` (G,) group scales, ``d`` (M, 3) m marker
    offsets, ``s_bar`` the common scale (stature / prior stature), ``iterations`` (global, full)."""

    fit: _Fit
    groups_b: dict
    fit_groups: list
    priors: dict
    q: np.ndarray
    s: np.ndarray
    d: np.ndarray
    s_bar: float
    iterations: tuple


def _pose_prior_sd(static: bool, start, static_sd: float, dynamic_sd: float | None) -> float | None:
    """σ_q of the fit: the static one, the dynamic one, or none for markers placed from the data (clusters): their
    placement defines the segment frames, so a joint angle's offset is free and a prior at zero would bias it."""
    if static:
        return static_sd
    return None if start.placed is not None else dynamic_sd


def _solve_fit(start: _Start, q, targets, w, *, static, loose, marker_noise_sd, offset_prior_sd, pose_prior_sd,
               what: str) -> _Solved:
    """Joint LM over poses, segment scales and marker offsets: first the common scale alone when no
    stature is given, then everything with the group scales' prior at that scale."""
    model, present = start.model, start.present
    groups_b = _groups_for(model)
    kt = KinematicTree(model)
    fit_groups = [(g, [kt.body_slot(b) for b in bodies]) for g, bodies in groups_b.items()]
    priors = {"sigma_m": marker_noise_sd, "sigma_s": start.scale_sd, "sigma_d": offset_prior_sd, "sigma_q": pose_prior_sd}
    sigma_d = np.array([(2.5 * offset_prior_sd if n in loose else offset_prior_sd) for n in present])
    fit = _Fit(model, targets, w, groups=fit_groups, static=static, priors=priors, sigma_d=sigma_d)
    G, Mk = len(fit_groups), len(present)
    s = np.ones(G)
    d = np.zeros((Mk, 3))
    it1 = 0
    if not start.h_given:
        q, s, d, _, it1 = fit.solve(q, s, d, s_bar=np.ones(G), mode="global")
    s_bar = float(s[0])
    q, s, d, cost, it2 = fit.solve(q, s, d, s_bar=np.full(G, s_bar), mode="full")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(s)) and np.all(np.isfinite(d))):
        raise SolveError(f"calibration of {what}: the fit diverged (non-finite values)")
    return _Solved(fit=fit, groups_b=groups_b, fit_groups=fit_groups, priors=priors, q=q, s=s, d=d, s_bar=s_bar, iterations=(it1, it2))


def _unresolved_coordinates(model, w, Jq, n_frames, marker_noise_sd, src):
    """Coordinates the marker set cannot resolve, to lock at their default: ``(lock, sd_q)``.

    A rotational coordinate whose posterior sd (at the marker noise σ_m, from the mean information
    over the ``n_frames`` calibration frames) is above OBSERVABILITY_SD_RAD is locked, as OpenSim
    users lock an unmeasured subtalar or mtp joint; warns for those the markers see at all.
    """
    info_q = np.einsum("fm,fmki,fmkj->ij", w, Jq, Jq) / n_frames / marker_noise_sd**2
    sd_q = np.sqrt(np.clip(np.diag(np.linalg.pinv(info_q + 1e-12 * np.eye(model.nq))), 0, None))
    sd_q[np.diag(info_q) <= 1e-12] = np.inf
    root = set(model.coordinate_index(c) for c in model.floating_coordinates)
    lock = tuple(c for i, c in enumerate(model.coordinate_names)
                 if model.locked[i] or (i not in root and model.coordinate_units[i] == "rad" and sd_q[i] > OBSERVABILITY_SD_RAD))
    weak = [c for c in lock if np.isfinite(sd_q[model.coordinate_index(c)]) and not model.locked[model.coordinate_index(c)]]
    if weak:
        warnings.warn(
            f"calibration on {src}: the markers barely resolve {', '.join(weak)} (posterior sd "
            + ", ".join(f"{np.rad2deg(sd_q[model.coordinate_index(c)]):.0f}°" for c in weak)
            + f" > {np.rad2deg(OBSERVABILITY_SD_RAD):.0f}° at σ_m = {marker_noise_sd * 1000:.0f} mm): locked at their default in the calibrated model",
            stacklevel=3)  # the caller of calibrate
    return lock, sd_q


def _calibrated_model(model_name, start: _Start, sol: _Solved, lock, src, sole_landmarks=False):
    """The calibrated model: generator at the fitted stature, segments scaled by s_g / s̄, markers moved.

    Returns ``(cal_model, sdf_text, height_m, body_rel, group_rel, offsets, locked_values)``.
    """
    v = humanoid.VARIANTS[model_name]
    model, present, sets, M_kg = start.model, start.present, start.sets, start.mass_kg
    s, s_bar = sol.s, sol.s_bar
    height_m = start.h0 * s_bar
    rel = {g: float(s[k] / s_bar) for k, (g, _) in enumerate(sol.fit_groups)}
    body_rel = {b: rel[g] * start.prior_rel.get(b, 1.0) for g, bodies in sol.groups_b.items() for b in bodies}
    group_rel = {g: body_rel[bodies[0]] for g, bodies in sol.groups_b.items()}
    p_final = sol.fit.marker_p(s, sol.d) / s_bar  # positions on the model regenerated at the fitted stature
    marker_pos = {n: (model.markers[i].body, p_final[i] * s_bar) for i, n in enumerate(present)}
    anat = humanoid.load_shipped(model_name, height_m=height_m, mass_kg=M_kg, markerset=_shipped_sets(sets) or None)
    anat_p = {m.name: m.p_BM for m in anat.markers}
    first = {m.name: np.asarray(m.p_BM) for m in model.markers}  # placement the fit started from (auto markers)
    offsets = {n: marker_pos[n][1] - (np.asarray(anat_p[n]) * body_rel.get(marker_pos[n][0], 1.0) if n in anat_p else first[n])
               for n in present}
    placement = {} if sole_landmarks else None
    sdf_text = _calibrated_sdf(model_name, height_m, M_kg, v["sex"], body_rel, marker_pos, sets, placement, soles=sole_landmarks)
    # A trunk no marker sees is held upright (its mean long axis vertical over the fitted frames)
    # instead of following the pelvis frame, which sits 10-15° reclined in walking.
    locked_values = upright_trunk_values(model, sol.q, lock, marker_bodies={marker_pos[n][0] for n in present})
    cal_model = _model_from_sdf(sdf_text, model_name, sets, keep=present,
                                source=f"{model_name} calibrated on {src}",
                                metadata={"height_m": height_m, "mass_kg": M_kg, "sex": v["sex"], "segment_scales": group_rel,
                                          "locked_coordinates": lock, "locked_values": locked_values, "sole_placement": placement})
    return cal_model, sdf_text, height_m, body_rel, group_rel, offsets, locked_values


def _provenance_info(start: _Start, prior) -> dict:
    """``protocol``, ``segments_from_data``, ``label_map`` of ``Calibration.info``: from the prior
    calibration when refining, else from how the markers were named or placed."""
    match, placed = start.match, start.placed
    return {
        "protocol": (prior.info.get("protocol") if prior is not None else (match.protocol if match is not None else
                                                                            ("clusters placed from the data" if placed is not None else None))),
        "segments_from_data": (prior.info.get("segments_from_data") if prior is not None else
                               ({k: list(v) for k, v in placed.segments.items()} if placed is not None else None)),
        "label_map": (dict(prior.info.get("label_map", {})) if prior is not None else (match.renamed if match is not None else {})),
    }


def calibrate(
    model_name,
    trial,
    *,
    static: bool = False,
    markerset: str | Sequence[str] | None = None,
    height_m: float | None = None,
    mass_kg: float | None = None,
    max_frames: int = 40,
    marker_noise_sd: float = MARKER_NOISE_SD_M,
    scale_prior_sd: float = SCALE_PRIOR_SD,
    offset_prior_sd: float = OFFSET_PRIOR_SD_M,
    static_pose_prior_sd: float = STATIC_POSE_PRIOR_SD_RAD,
    dynamic_pose_prior_sd: float | None = DYNAMIC_POSE_PRIOR_SD_RAD,
    prior: "Calibration | None" = None,
    moved_markers: Sequence[str] = (),
    attach_unknown: bool = True,
    sole_landmarks: bool = False,
) -> Calibration:
    """Calibrate a shipped model to a subject from a static or a dynamic trial.

    Parameters
    ----------
    model_name : str or gaitopt.model.model.Model
        Shipped model name (``gaitopt.model.humanoid.SHIPPED_NAMES``, e.g. ``"humanoid"``), or a
        shipped model as loaded by ``load_model`` (its name, height, mass and marker sets are
        used as defaults).
    trial : gaitopt.io.trial.Trial
        Markers (T, M, 3), m, world frame.
    static : bool
        The trial is a static (standing) trial: adds the upright-pose prior.
    markerset : str or sequence of str, optional
        Marker set(s) of the shipped model; default: detected from the trial's labels.
    height_m, mass_kg : float, optional
        Stature (m) and mass (kg); default from ``trial.subject``, else the stature is
        estimated by the fit (common scale) and the mass is the shipped model's.
    max_frames : int
        Largest number of frames used (default 40), spread over the trial.
    marker_noise_sd, scale_prior_sd, offset_prior_sd, static_pose_prior_sd : float
        σ_m (m), σ_s, σ_δ (m), σ_q (rad); defaults in the module docstring.
    dynamic_pose_prior_sd : float or None
        σ_q (rad) on the joint angles of a dynamic trial (default 1 rad; None: no pose prior); not used for
        markers placed from the data (clusters, whose placement defines the joint angles' offsets).
    prior : Calibration, optional
        Refine this calibration (e.g. from the static trial) on ``trial``: its scales and marker
        positions become the prior means, with a third of ``scale_prior_sd`` on the scales.
    moved_markers : sequence of str
        With ``prior``: markers placed differently in ``trial`` (see
        :func:`moved_markers`); their prior is the anatomical placement again.
    attach_unknown : bool
        Trial markers that belong to no shipped set (technical clusters, extra landmarks) are
        attached to the segment on which they stay most rigid over the calibration frames
        (scatter of their body-frame position below 2 cm), then fitted with the others
        (set ``"auto"``).  Needs a dynamic trial (at least 5 frames).  Unlabelled points
        (``*12``) and Plug-in Gait's modelled segment points (``LFEO``, ``PELA``...) are never
        attached.  Default True.
    sole_landmarks : bool
        Carry the sole contact points with the foot's landmarks (module docstring, "Sole points"): the rigid
        motion of the sole plane that takes the foot markers' anatomical placements (calcaneus, toes, malleoli)
        to their calibrated positions moves the contact points too.  Default False: the contact points are the
        generic ones, scaled with the foot.

    Returns
    -------
    Calibration

    Raises
    ------
    MissingDataError
        No marker set matches, or no frame has enough markers.
    SolveError
        The fit produced non-finite values.
    """
    t0 = time.perf_counter()
    model_name, markerset, height_m, mass_kg = _shipped_defaults(model_name, trial, markerset, height_m, mass_kg)
    if model_name not in humanoid.VARIANTS:
        raise ModelError(f"calibration needs a shipped model ({', '.join(humanoid.SHIPPED_NAMES)}); got {model_name!r}")
    src = source_name(trial)
    if prior is not None:
        start = _start_from_prior(prior, model_name, trial, moved_markers, scale_prior_sd)
    else:
        start = _start_from_labels(model_name, trial, markerset, height_m, mass_kg, scale_prior_sd, src)
    if len(start.present) < 4:
        raise MissingDataError(f"{src}: only {len(start.present)} markers of the {'/'.join(start.sets)} set(s) are in the trial; calibration needs at least 4")
    frames = _pick_frames(trial, start.present, max_frames)
    start, q, targets, w, attached = _initial_poses(start, trial, frames, attach_unknown)
    loose = set(moved_markers) | {n for n, r in attached.items() if r.get("body")}
    if start.placed is not None:  # markers placed from the data: their placement is loose
        loose |= set(start.present)
    sol = _solve_fit(start, q, targets, w, static=static, loose=loose, marker_noise_sd=marker_noise_sd, offset_prior_sd=offset_prior_sd,
                     pose_prior_sd=_pose_prior_sd(static, start, static_pose_prior_sd, dynamic_pose_prior_sd), what=f"{model_name!r} on {src}")
    q, present = sol.q, start.present
    p, _, Jq = sol.fit.residual_parts(q, sol.s, sol.d)
    err = np.where(w > 0, np.linalg.norm(p - targets, axis=2), np.nan)
    lock, sd_q = _unresolved_coordinates(start.model, w, Jq, len(q), marker_noise_sd, src)
    rms = float(np.sqrt(np.nanmean(err**2)))
    cal_model, sdf_text, height_m, body_rel, group_rel, offsets, locked_values = _calibrated_model(model_name, start, sol, lock, src,
                                                                                                    sole_landmarks)
    info = {
        "iterations": sol.iterations,
        "wall_time_s": time.perf_counter() - t0,
        "priors": sol.priors,
        # NaN for a marker missing in every fitted frame (numpy's 'Mean of empty slice' had reached users as a warning)
        "per_marker_rms_m": {n: (float(np.sqrt(np.nanmean(err[:, i] ** 2))) if np.isfinite(err[:, i]).any() else float("nan"))
                             for i, n in enumerate(present)},
        "frames": frames,
        "q": q,
        "height_estimated": not start.h_given,
        "body_scales": body_rel,
        "refined_from": prior.source if prior is not None else None,
        "moved_markers": tuple(moved_markers),
        "attached_markers": attached,
        **_provenance_info(start, prior),
        "coordinate_sd_rad": dict(zip(start.model.coordinate_names, sd_q.tolist())),
        "locked_coordinates": lock,
        "locked_values": locked_values,
        "sole_placement": cal_model.metadata.get("sole_placement"),
    }
    what = "static" if static else "dynamic"
    source = f"{what} trial {src}" if prior is None else f"{prior.source}, refined on {what} trial {src}"
    return Calibration(
        model=cal_model,
        base_model=model_name,
        height_m=float(height_m),
        mass_kg=start.mass_kg,
        marker_sets=start.sets,
        segment_scales=group_rel,
        marker_offsets=offsets,
        marker_rms_m=rms,
        source=source,
        frames_used=len(frames),
        sdf_text=sdf_text,
        info=info,
    )


def moved_markers(model, static_trial, dynamic_trial, *, tolerance_m: float = 0.02) -> tuple:
    """Markers whose distance to another marker on the same segment differs between two trials.

    Markers on one body keep their mutual distances up to soft-tissue motion (a few mm to
    ~1 cm on the thigh); a change larger than ``tolerance_m`` (default 2 cm) means a marker was
    placed elsewhere (a new session, a re-taped wand).

    Parameters
    ----------
    model : gaitopt.model.model.Model
        For which body each marker is on.
    static_trial, dynamic_trial : gaitopt.io.trial.Trial
    tolerance_m : float

    Returns
    -------
    tuple of str
        Both markers of every inconsistent pair (a pair alone cannot tell which one moved).
    """
    by_body: dict = {}
    for m in model.markers:
        if m.name in static_trial.marker_names and m.name in dynamic_trial.marker_names:
            by_body.setdefault(m.body, []).append(m.name)
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for names in by_body.values():
            for i in range(len(names)):
                for j in range(i + 1, len(names)):
                    a, b = names[i], names[j]
                    ds = np.nanmedian(np.linalg.norm(static_trial.marker(a) - static_trial.marker(b), axis=1))
                    dd = np.nanmedian(np.linalg.norm(dynamic_trial.marker(a) - dynamic_trial.marker(b), axis=1))
                    if np.isfinite(ds) and np.isfinite(dd) and abs(ds - dd) > tolerance_m:
                        out += [a, b]
    return tuple(dict.fromkeys(out))


def _shipped_sets(sets) -> tuple:
    return tuple(x for x in sets if x != "auto")


import re as _re

OBSERVABILITY_SD_RAD = np.deg2rad(10.0)
"""A joint coordinate whose marker-based posterior sd (at σ_m) exceeds this is locked at its
default in the calibrated model: the marker set does not measure it (e.g. the subtalar joint with
only heel and toe markers, the mtp joint without toe-tip markers)."""

_MODEL_OUTPUT = _re.compile(r"^(PEL|HED|TRX|[LR](FE|TI|FO|TO|CL|HU|RA|HN))[OALP]$")
"""Labels of the segment points Vicon's Plug-in Gait model writes into C3D files (origin,
anterior, lateral, proximal of each segment: ``PELO``, ``LFEO``, ``RTIA``...): model outputs, not
measurements, so never attached as markers."""

AUTO_ATTACH_SCATTER_M = 0.02
"""Largest scatter (RMS, m) of a marker's body-frame position for it to be attached to that body."""


def _attach_unknown(model, trial, frames, q, *, known):
    """Attach markers of no known set to the body they move rigidly with.

    For every candidate body B and calibration frame f, ``p_BM,f = R_WBᵀ (p_WM,f - p_WB)`` with
    the poses fitted on the known markers; a marker fixed on B gives a constant ``p_BM``.  The
    body with the smallest scatter wins if it is below :data:`AUTO_ATTACH_SCATTER_M`.

    Returns
    -------
    specs : list of MarkerSpec
    report : dict
        ``name -> {"body": str or None, "scatter_m": float}``.
    """
    cand = [n for n in trial.marker_names if n not in known and not n.startswith("*") and not _MODEL_OUTPUT.match(n)]
    if not cand:
        return [], {}
    tree = KinematicTree(model)
    bodies = [b for bs in _groups_for(model).values() for b in bs]
    slots = np.array([tree.body_slot(b) for b in bodies])
    q_d, _ = tree.drake_positions_and_map(q)
    R_WB, p_WB, _, _ = tree.body_poses(q_d)
    R, P = R_WB[:, slots], p_WB[:, slots]  # (F, nb, 3, 3), (F, nb, 3)
    specs, report = [], {}
    for n in cand:
        x = np.asarray(trial.marker(n), float)[frames]
        ok = np.all(np.isfinite(x), axis=1)
        if ok.sum() < max(5, len(frames) // 4):
            continue
        pB = np.einsum("fbji,fbj->fbi", R[ok], x[ok, None, :] - P[ok])  # (F', nb, 3)
        c = pB.mean(axis=0)
        scatter = np.sqrt(np.mean(np.sum((pB - c) ** 2, axis=2), axis=0))
        k = int(np.argmin(scatter))
        if scatter[k] <= AUTO_ATTACH_SCATTER_M:
            specs.append(MarkerSpec(n, bodies[k], c[k]))
            report[n] = {"body": bodies[k], "scatter_m": float(scatter[k])}
        else:
            report[n] = {"body": None, "scatter_m": float(scatter[k])}
    return specs, report


# ----------------------------------------------------------------------------- SDF
SOLE_LANDMARK_RADIUS = 0.10
"""Tibia markers within this distance (m, on the generic geometry) of the ankle joint centre are ankle landmarks
(the malleoli: 40-55 mm from it; the next shank markers lie 200 mm above) that place the foot's sole points."""
SOLE_YAW_MIN_SPREAD = 0.05
"""Least spread of the foot landmarks along the foot (m, generic geometry) for which the sole points are also turned
about the vertical (heel-to-toe landmarks); below it they are only shifted."""


def _sole_placement(landmarks, scale):
    """Rigid motion of the sole plane (calcn x, z) that carries the foot landmarks' anatomical placements onto their
    calibrated positions: ``(R (2, 2), a_bar (2,), p_bar (2,))`` with ``p = R (a - a_bar) + p_bar``; the identity
    without landmarks, a shift with one or with landmarks closer than :data:`SOLE_YAW_MIN_SPREAD` along the foot."""
    if not landmarks:
        return np.eye(2), np.zeros(2), np.zeros(2)
    A = np.array([a[[0, 2]] for a, _ in landmarks], float)
    P = np.array([p[[0, 2]] for _, p in landmarks], float)
    a_bar, p_bar = A.mean(axis=0), P.mean(axis=0)
    R = np.eye(2)
    if len(A) >= 2 and np.ptp(A[:, 0]) >= SOLE_YAW_MIN_SPREAD * scale:
        U, _, Vt = np.linalg.svd((P - p_bar).T @ (A - a_bar))
        R = U @ np.diag([1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt  # proper rotation in the (x, z) plane
    return R, a_bar, p_bar


def _calibrated_sdf(model_name, height_m, mass_kg, sex, body_rel, marker_pos, sets, placement=None, *, soles=False) -> str:
    """The generator's SDF at ``height_m`` with segment offsets/inertia scaled and markers moved; with ``soles`` the sole
    contact points are carried with the foot's landmarks (module docstring) and ``placement`` (a dict), when given,
    receives each side's sole-plane motion (yaw in degrees, landmark count, shift of each contact point in m)."""
    import re

    text = humanoid.generate_sdf(height_m=height_m, mass_kg=mass_kg, sex=sex, name=model_name)
    # The generator's comments may contain "--", which strict XML parsers reject: drop them.
    text = re.sub(r"<!--.*?-->", "", text, flags=re.S)
    root = ET.fromstring(text.split("?>", 1)[1] if text.lstrip().startswith("<?xml") else text)
    mdl = root.find("model")

    def scale_pose(el, r):
        vals = [float(x) for x in el.text.split()]
        el.text = format_vector([x * r for x in vals[:3]]) + " " + format_vector(vals[3:])

    for link in mdl.findall("link"):
        pose = link.find("pose")
        if pose is not None and pose.get("relative_to") in body_rel:
            scale_pose(pose, body_rel[pose.get("relative_to")])
        name = link.get("name")
        if name in body_rel:
            r = body_rel[name]
            inert = link.find("inertial")
            if inert is not None:
                ip = inert.find("pose")
                if ip is not None:
                    scale_pose(ip, r)
                I = inert.find("inertia")
                if I is not None:
                    for c in I:
                        c.text = format_number(float(c.text) * r * r)
    set_names = set(sets)
    # Scaled joint offsets of the feet: talus in tibia, calcn in talus, toes in calcn (body frames aligned at zero).
    offset = {link.get("name"): np.array([float(x) for x in link.find("pose").text.split()[:3]]) for link in mdl.findall("link")
              if link.find("pose") is not None and link.find("pose").get("relative_to")} if soles else {}
    s_len = height_m / humanoid.GENERIC_STATURE_M
    landmarks = {"r": [], "l": []}  # side -> [(anatomical, calibrated) in calcn coordinates at zero pose]
    contacts = []
    for fr in mdl.findall("frame"):
        n = fr.get("name", "")
        body = fr.get("attached_to")
        pose = fr.find("pose")
        if n.startswith("contact__") and body in body_rel:
            scale_pose(pose, body_rel[body])
            contacts.append(fr)
        elif n.startswith("marker__"):
            _, set_name, label = n.split("__", 2)
            if set_name in set_names and label in marker_pos:
                b, p = marker_pos[label]
                if soles and b == body and body in body_rel:  # the foot's landmarks, for the sole placement below
                    a = np.array([float(x) for x in pose.text.split()[:3]]) * body_rel[body]
                    to_calcn = _to_calcn(body, offset, a, s_len)
                    if to_calcn is not None:
                        landmarks[body[-1]].append((a + to_calcn, np.asarray(p, float) + to_calcn))
                fr.set("attached_to", b)
                pose.text = format_vector(p) + " 0 0 0"
            elif body in body_rel:
                scale_pose(pose, body_rel[body])
    # The sole points sit under the foot's bony landmarks: where the fit moved the landmarks' markers from their
    # anatomical placement (a rigid motion in the sole plane), it moved the sole with them.
    for side in (("r", "l") if soles else ()):
        R, a_bar, p_bar = _sole_placement(landmarks[side], s_len)
        moved = {}
        for fr in contacts:
            body = fr.get("attached_to")
            if body not in (f"calcn_{side}", f"toes_{side}"):
                continue
            pose = fr.find("pose")
            vals = [float(x) for x in pose.text.split()]
            c = np.zeros(3) if body.startswith("calcn") else offset[body]
            p = np.array(vals[:3]) + c
            p[[0, 2]] = R @ (p[[0, 2]] - a_bar) + p_bar
            moved[fr.get("name").split("__")[-1]] = p - c - np.array(vals[:3])
            pose.text = format_vector(p - c) + " " + format_vector(vals[3:])
        if placement is not None:
            placement[side] = {"yaw_deg": float(np.degrees(np.arctan2(R[1, 0], R[0, 0]))), "landmarks": len(landmarks[side]),
                               "shift_m": {k: [float(x) for x in v] for k, v in moved.items()}}
    written = set()
    for fr in mdl.findall("frame"):
        parts = fr.get("name", "").split("__", 2)
        if len(parts) == 3 and parts[0] == "marker" and parts[1] in set_names:
            written.add(parts[2])
    for label, (b, p) in marker_pos.items():
        if label not in written:
            fr = ET.SubElement(mdl, "frame", {"name": f"marker__auto__{label}", "attached_to": b})
            pose = ET.SubElement(fr, "pose")
            pose.text = format_vector(p) + " 0 0 0"
    header = (f"<!-- gaitopt calibrated model: base {model_name}, stature {height_m:.4f} m, mass {mass_kg:.2f} kg;\n"
              f"     segment scales (relative to the stature-scaled model): "
              + ", ".join(f"{b} {r:.4f}" for b, r in sorted(body_rel.items())) + " -->\n")
    return '<?xml version="1.0"?>\n' + header + ET.tostring(root, encoding="unicode") + "\n"


def _to_calcn(body, offset, p_B, s_len):
    """Shift from ``body`` coordinates to the calcaneus' at the zero pose, for the foot's landmarks (markers on the
    calcaneus, toes or talus, and on the tibia within :data:`SOLE_LANDMARK_RADIUS` of the ankle); None for others."""
    side = body[-1]
    if body == f"calcn_{side}":
        return np.zeros(3)
    if body == f"toes_{side}":
        return offset[body]
    if body == f"talus_{side}":
        return -offset[f"calcn_{side}"]
    if body == f"tibia_{side}" and np.linalg.norm(p_B - offset[f"talus_{side}"]) < SOLE_LANDMARK_RADIUS * s_len:
        return -offset[f"talus_{side}"] - offset[f"calcn_{side}"]
    return None


def _model_from_sdf(sdf_text, model_name, sets, *, keep=None, source="", metadata=None):
    """Build a Model from a (calibrated) humanoid SDF, with the shipped loader's conventions."""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.0)
    try:
        Parser(plant).AddModelsFromString(sdf_text, "sdf")
    except Exception as e:  # Drake's parser raises RuntimeError
        raise ModelError(f"{source}: Drake could not parse the calibrated SDF: {e}") from e
    plant.mutable_gravity_field().set_gravity_vector(GRAVITY_W)
    plant.Finalize()
    h = float((metadata or {}).get("height_m", humanoid.VARIANTS[model_name]["height_m"]))
    s = h / humanoid.GENERIC_STATURE_M
    coords = []
    for c in humanoid.COORDINATE_NAMES:
        j = plant.GetJointByName(c)
        unit = "m" if j.type_name() == "prismatic" else "rad"
        default = 0.95 * s if c == "pelvis_ty" else 0.0
        locked = c in tuple((metadata or {}).get("locked_coordinates", ()))
        if locked:
            default = float(((metadata or {}).get("locked_values") or {}).get(c, default))
        coords.append(Coordinate(c, c, unit, float(j.position_lower_limits()[0]), float(j.position_upper_limits()[0]), default, locked))
    markers = []
    for i in range(plant.num_frames()):
        from pydrake.multibody.tree import FrameIndex

        fr = plant.get_frame(FrameIndex(i))
        n = fr.name()
        if n.startswith("marker__"):
            _, set_name, label = n.split("__", 2)
            if set_name in sets and (keep is None or label in keep):
                markers.append(MarkerSpec(label, fr.body().name(), np.array(fr.GetFixedPoseInBodyFrame().translation(), float)))
    if keep is not None:
        by = {m.name: m for m in markers}
        markers = [by[k] for k in keep if k in by]
    contacts = []
    for side in ("r", "l"):
        names, bodies, pts = [], [], []
        for pname in humanoid.CONTACT_POINTS:
            f = plant.GetFrameByName(f"contact__{side}__{pname}")
            names.append(f.name())
            bodies.append(f.body().name())
            pts.append(np.array(f.GetFixedPoseInBodyFrame().translation(), float))
        contacts.append(ContactSpec(side, f"calcn_{side}", tuple(names), tuple(bodies), np.array(pts)))
    md = {"marker_sets": tuple(sets), "calibrated": True, "base_model": model_name}
    md.update(metadata or {})
    return Model(plant, coordinates=coords, markers=markers, contacts=contacts, floating_coordinates=humanoid.FLOATING_COORDINATES,
                 name=f"{model_name}_calibrated", source=source, metadata=md)


def load_calibrated(path: str | os.PathLike):
    """Load a calibrated model saved by :meth:`Calibration.save` (the ``.json`` or the ``.sdf``).

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    gaitopt.model.model.Model

    Raises
    ------
    InputFileError
        When the JSON or SDF is missing or not a gaitopt calibration.
    """
    p = Path(path)
    js = p.with_suffix(".json")
    if not js.exists():
        raise InputFileError(f"{js}: calibration JSON not found (save writes <stem>.sdf and <stem>.json side by side)")
    try:
        d = json.loads(js.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise InputFileError(f"{js}: not a readable calibration JSON ({e})") from None
    if d.get("format") != "gaitopt-calibration-1":
        raise InputFileError(f"{js}: not a gaitopt calibration (format {d.get('format')!r})")
    sdf = js.with_name(d.get("sdf", js.with_suffix(".sdf").name))
    if not sdf.exists():
        raise InputFileError(f"{sdf}: calibrated SDF not found next to {js.name}")
    return _model_from_sdf(sdf.read_text(), d["base_model"], tuple(d["marker_sets"]), keep=list(d["markers"]),
                           source=str(sdf), metadata={"height_m": d["height_m"], "mass_kg": d["mass_kg"], "segment_scales": d["segment_scales"],
                                                      "locked_coordinates": tuple(d.get("locked_coordinates", ())),
                                                      "locked_values": dict(d.get("locked_values", {}))})


# ----------------------------------------------------------------------------- model specs
def is_calibration_file(spec) -> bool:
    """Whether a model spec names a saved calibration: a ``.json``, or an ``.sdf`` with its ``.json`` beside it.

    Parameters
    ----------
    spec : str or path-like

    Returns
    -------
    bool
    """
    p = Path(str(spec))
    return p.suffix.lower() == ".json" or (p.suffix.lower() == ".sdf" and p.with_suffix(".json").exists())


def load_model_spec(spec):
    """The model a ``--model`` option names: a saved calibration, a shipped name, or a model file.

    The one resolver of model specs (the CLI's ``grf``/``id``/``ik`` and :func:`calibrate_for_trial`).

    Parameters
    ----------
    spec : str or path-like
        A calibration written by :meth:`Calibration.save` (``.json``, or the ``.sdf`` beside it), a
        shipped model name, or an ``.osim``/``.sdf``/``.urdf`` file.

    Returns
    -------
    gaitopt.model.model.Model

    Raises
    ------
    gaitopt.errors.InputFileError, gaitopt.errors.ModelError, gaitopt.errors.UnsupportedFileError
        As :func:`load_calibrated` and :func:`gaitopt.model.load_model`.
    """
    if is_calibration_file(spec):
        return load_calibrated(Path(str(spec)))
    return load_model(spec)


# ----------------------------------------------------------------------------- CLI helper
def calibrate_for_trial(spec, trial, *, static=None, markerset=None, height_m=None, mass_kg=None, fit: bool = True,
                        static_calibration: Calibration | None = None, sole_landmarks: bool = False) -> Calibration:
    """Model for ``gaitopt ik TRIAL``: calibrated on the static trial, or on the trial itself.

    Parameters
    ----------
    spec : str
        Shipped model name, or a saved calibration (``.json``/``.sdf`` written by
        :meth:`Calibration.save`), or any model file accepted by ``gaitopt.model.load_model``.
    trial : gaitopt.io.trial.Trial
        The dynamic trial.
    static : gaitopt.io.trial.Trial, optional
        Static calibration trial of the same subject.
    markerset, height_m, mass_kg
        See :func:`calibrate`; stature and mass default to the static trial's then the
        dynamic trial's metadata.
    fit : bool
        False: only scale the shipped model to the height (no calibration fit).
    static_calibration : Calibration, optional
        The calibration on ``static`` this function would compute first (``calibrate(spec, static,
        static=True, markerset=..., height_m=..., mass_kg=..., attach_unknown=False)`` with the same
        stature and mass), computed once for a subject's trials (:mod:`gaitopt.batch`): used instead of
        fitting it again; the refinement on ``trial`` (moved or unknown markers) is done as without it.
    sole_landmarks : bool
        See :func:`calibrate` (default False); passed to every fit this function runs (not to a given
        ``static_calibration``).

    Returns
    -------
    Calibration
        ``calibrated`` is False when nothing was fitted (file models, ``calibrate=False``).
    """
    p = Path(str(spec))
    if is_calibration_file(p):
        given = [n for n, v in (("height", height_m), ("mass", mass_kg), ("static trial", static)) if v is not None]
        if given:  # a saved calibration is the subject: these would go unused
            raise InputFileError(f"{p}: a saved calibration fixes the subject's size and markers, so its {', '.join(given)} cannot "
                                 "be changed here; calibrate the shipped model again with them (e.g. gaitopt run TRIAL --static "
                                 "STATIC --mass KG)")
        m = load_calibrated(p)
        return Calibration(m, m.metadata.get("base_model", ""), float(m.metadata.get("height_m", np.nan)), float(m.metadata.get("mass_kg", np.nan)),
                           tuple(m.metadata.get("marker_sets", ())), dict(m.metadata.get("segment_scales", {})), {}, float("nan"),
                           str(p), 0, "", calibrated=False)
    if str(spec) not in humanoid.SHIPPED_NAMES:
        given = [n for n, v in (("height", height_m), ("mass", mass_kg), ("static trial", static), ("marker set", markerset)) if v is not None]
        if given:  # they size and calibrate a shipped model: with a model file they would go unused
            raise InputFileError(f"{p}: a model file is used as it is (its own segments and masses), so the {', '.join(given)} given "
                                 "would not be used; drop them, or scale the model first (OpenSim's Scale tool)")
        m = load_model_spec(spec)
        return Calibration(m, str(spec), float("nan"), float(m.total_mass), (), {}, {}, float("nan"), str(spec), 0, "", calibrated=False)

    def subj(tr, attr):
        s = getattr(tr, "subject", None) if tr is not None else None
        v = getattr(s, attr, None) if s is not None else None
        return v if v else None

    h = height_m or subj(static, "height_m") or subj(trial, "height_m")
    mk = mass_kg or subj(static, "mass_kg") or subj(trial, "mass_kg")
    src_name = source_name(trial, "the trial")
    if not fit:
        v = humanoid.VARIANTS[str(spec)]
        if markerset:
            sets = (markerset,)
            m = humanoid.load_shipped(str(spec), height_m=h, mass_kg=mk, markerset=sets)
        else:
            match = match_marker_labels(trial.marker_names, source=src_name)
            sets = _ordered_sets(match)
            m = humanoid.load_shipped(str(spec), height_m=h, mass_kg=mk, markerset=sets)
            if match.renamed:
                m = m.with_markers(_renamed_markers(m, match.mapping))
        return Calibration(m, str(spec), float(h or v["height_m"]), float(mk or v["mass_kg"]), sets, {}, {}, float("nan"),
                           "not calibrated (height scaling only)", 0, "", calibrated=False)
    if static is None:
        return calibrate(str(spec), trial, static=False, markerset=markerset, height_m=h, mass_kg=mk, sole_landmarks=sole_landmarks)
    # Markers of no known placement are attached from the motion of the dynamic trial: in a
    # standing trial every marker is rigid with every segment.
    if not markerset:
        try:
            match_marker_labels(static.marker_names, source=source_name(static, "the static trial"))
        except MissingDataError:  # clusters only: placed from the motion, which a standing trial does not have
            warnings.warn(f"{source_name(static, 'the static trial')}: no protocol names its markers and a standing "
                          f"trial has no motion to place clusters from: calibrating on {src_name} instead", stacklevel=2)
            return calibrate(str(spec), trial, static=False, markerset=markerset, height_m=h, mass_kg=mk, sole_landmarks=sole_landmarks)
    cal = static_calibration
    if cal is None:
        cal = calibrate(str(spec), static, static=True, markerset=markerset, height_m=h, mass_kg=mk, attach_unknown=False, sole_landmarks=sole_landmarks)
    unknown = [n for n in trial.marker_names if n not in cal.model.marker_names and not n.startswith("*") and not _MODEL_OUTPUT.match(n)]
    if unknown:
        named = [n for n in cal.model.marker_names if n in trial.marker_names]
        # Landmarks only in the static trial (CAST: the dynamic trial's clusters are placed from its motion), or a trial
        # most of whose landmarks the static calibration does not know (another protocol: walking2's gait2392 set beside a
        # Plug-in Gait static left 20 landmarks and 12 other markers to be attached to a model fitted to 12, and the
        # refinement locked every leg joint): calibrated on its own markers, with the stature calibrated on the static
        # trial.  Clusters are not landmarks: the running trial's 28 cluster markers beside its 14 landmarks, all 14 in the
        # static's calibration, are attached from the motion to the static's calibrated model.
        landmarks = set(match_labels(unknown).mapping)
        if len(named) < 4 or len(landmarks) > len(named):
            warnings.warn(f"{src_name}: only {len(named)} of its {len(named) + len(unknown)} markers are among the static trial's "
                          f"calibrated markers: its markers are placed from its own motion, with the stature calibrated on the "
                          f"static trial ({cal.height_m:.3f} m)", stacklevel=2)
            return calibrate(str(spec), trial, static=False, markerset=markerset, height_m=h or cal.height_m, mass_kg=mk, sole_landmarks=sole_landmarks)
        return calibrate(str(spec), trial, static=False, prior=cal, moved_markers=moved_markers(cal.model, static, trial),
                         sole_landmarks=sole_landmarks)
    moved = moved_markers(cal.model, static, trial)
    if not moved:
        return cal
    warnings.warn(
        f"markers {', '.join(moved)} sit more than 2 cm away, relative to the other markers of their segment, in "
        f"{source_name(trial, 'the trial')} than in the static trial (re-placed markers, or markers on parts "
        f"the model treats as rigid): refining the calibration on the dynamic trial", stacklevel=2)
    return calibrate(str(spec), trial, static=False, prior=cal, moved_markers=moved, sole_landmarks=sole_landmarks)
