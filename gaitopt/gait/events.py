"""Gait events (foot strike, foot off per side) from four independent sources.

Sources
-------
``plates``
    Measured force plates where a foot is on one: the vertical force of the plates assigned to that
    foot (:func:`gaitopt.grf.assign_plates_to_feet`), at the plates' native rate, crossing a threshold
    (20 N by default, the usual force-plate practice), the crossing time linearly interpolated between
    samples.  Only contacts that start (or end) on a plate give an event: a foot standing beside the
    plates, or a contact cut by the trial's ends, gives none.
``estimated``
    The estimated contact forces (:func:`gaitopt.grf.estimate_grf`) everywhere, with the plates' own
    definition (:func:`estimated_events`): foot strike where the foot's estimated vertical force rises
    through the same threshold (20 N), foot off where it falls through it, averaged with Zeni's foot off
    when the other foot is loaded then (double support, i.e. walking; :func:`combine_foot_off`): there the
    estimate's load ends early (the split hands it to the leading foot while the trailing toe still pushes)
    and Zeni's late.  Zeni's method is for walking: in running it is 80-100 ms late, and the estimate alone
    is used.  Known limits, measured in ``studies/gait_events_study.py``: the estimate loads a foot as soon
    as the contact detection (:mod:`gaitopt.grf.contact`) opens its contact, so its timing is that of the
    contact set.  A contact opens when a sole point is both near its rest height and slow, and at the
    strike it is the speed that decides: the heel reaches its stance level while still moving (PiG_Motion3_FF:
    the heel 6 mm above its level, descending at 0.35 m/s, 30 ms before the plate loads), or is already down
    but still sliding faster than the threshold (gait-pig; TYPE-3 at 60 Hz: the low-passed heel still moves
    at 0.5-0.8 m/s 20-40 ms after the plate loads, against a threshold of 0.38 m/s).  Rest heights per
    stance, and any height threshold from 10 to 38 mm, move none of those onsets; a lower speed threshold or
    a gate on the heel's vertical deceleration (Hreljac & Marshall 2000) moves the early trials later and the
    late ones later still.
    Landing (:func:`landed_strikes`, ``detect_events(landing=True)``, the default): a foot strike of the
    estimate before the foot has landed is moved to the landing, the opening of the foot's contact when a
    point still descending above its rest height faster than the vertical-velocity noise at rest may not
    open it (``ContactState.landed_in_contact``, from the same detection as the estimate's contacts; item 7
    of :mod:`gaitopt.grf.contact`); the estimate itself keeps the earlier opening (GRF on the landed
    contacts: ``--landing-grf``).  Against the plates this moves PiG_Motion3_FF 38.2 -> 18.2 ms,
    Vicon_analysis 27.1 -> 5.1, pc_real 21.1 -> 12.8 and the synthetic trials 15.0 -> 10.2 and 17.8 ->
    10.1 (against their true instants 3.8 -> 2.3 and 3.1 -> 5.0), and no other trial's strikes; against the
    files' events gait-pig-nz 9.6 -> 26.6 ms (its left heel is 10 mm above its level at the file's strikes);
    ``studies/gait_events_study.py``, whose row ``estimated, strike without landing`` is the estimate
    without it or the double-support rule below.
    Double support (:func:`double_support_strikes`): a strike whose estimated load rises more than a frame
    after the landed contact opened moves back to the opening while the other foot carries the load, the
    split being unobservable there (Eb015pi at 0.3 m/s: 50.2 ms with one of two strikes paired -> 26.1 ms with
    both; its right contact opens 2 ms after the plate's strike, the estimate reaches 20 N 167 ms later; no
    other row moves, ``studies/gait_events_study.py``).
    Pressed points (:func:`pressed_foot_offs`, ``detect_events(pressed=True)``, the default, before the
    average with Zeni's): a foot off of the estimate whose contact closed while a sole point was more than
    ``h_on`` below its rest height (pressed into the floor, sliding: the model's error) moves by the delay
    to the closing of ``ContactState.pressed_in_contact`` (item 8 of :mod:`gaitopt.grf.contact`): Eb015pi's
    foot offs 40.2 -> 14.2 ms (its toe point 45-52 mm below its level, sliding at 0.3-0.4 m/s while the plate
    read 77-79 N: the contacts closed 45-54 ms early), gait-pig-nz's 11.0 -> 15.2 ms against its plate and
    0.6 -> 3.6 ms against the file's events, no other row (``studies/gait_events_study.py``).
    Not reached: TYPE-3's strikes (24.7 ms: the heel sliding, above), Eb015pi's second strike (+50 ms: the
    heel still settling, 10 mm above its level and descending, while its plate loads), and the synthetic trials' foot offs (47 and 52 ms: the estimate's 20 N alone is 31 and
    34 ms late, Zeni's, which it is averaged with, 63 and 71 ms: the generator's toe leaves more slowly than a
    real one, whose Zeni foot off is 4-16 ms late on the shared walking trials).  walking2's left strike,
    43 ms early, is no longer a plate event: its heel had landed 10-13 cm behind the plate (:func:`plate_events`).
    Landing on the markers (``detect_events(marker_landing=True)``, the default since session 6): the landing detected as
    above but on the sole points moved, frame by frame, with the foot's measured markers
    (:func:`gaitopt.grf.contact.sole_points_from_markers`: the raw markers' bandwidth, not the 6 Hz fit's; the
    vertical-velocity noise limit from those points at rest: 0.08-0.45 m/s on the walking trials, against
    0.06-0.36 on the fit), a strike moved earlier or later by as much as that landing opens before or after the estimate's contact
    (``landed_strikes(earlier=True)``).  Against the plates (median |Δt|, landing on the fit -> on the markers,
    ``studies/gait_events_study.py --landing-grf``, rows ``estimated, landing on the fit`` and ``estimated``): TYPE-3 24.7 ->
    14.5 ms, Eb015pi 26.1 -> 14.0, PiG_Motion3_FF 18.2 -> 9.0, gait-pig-nz 5.5 -> 2.8, running 3.5 -> 2.2,
    Vicon_analysis and pc_real unchanged, but subject01 2.0 -> 6.6, gait-pig 6.2 -> 10.1, walking2 12.8 ->
    16.8, the shipped humanoid's running 3.0 -> 6.3 and the synthetic walks 10.2 -> 42.5 and 10.1 -> 50.1
    (30-35 ms before the generator's instants): the generator's swing ends at rest at the strike (a quintic),
    its measured heel is within 2 mm of its level and slower than ``v_on`` 40-50 ms before its plate reads 20 N,
    where the 6 Hz fit is still descending: a foot at rest on the floor 40-50 ms before it loads, which a real
    heel, landing at speed and loaded at once, is not.  The generator was fixed (the foot now lands moving and comes to rest
    40 ms later, :mod:`gaitopt.synthetic`; real rows unchanged): the synthetic walks 1.4 and 4.6 ms (landing on the fit
    21.5 and 25.3).  On exact (noise-free) markers the landing's vertical-speed limit is ~0 and the strike waits for the
    heel to stop, ~27 ms after the true 20 N (``tests/test_gait_analysis.py``).  Every real trial within 20 ms:
    the default, for real trials (``marker_landing=False`` gives the landing on the fit, the study's row
    ``estimated, landing on the fit``).  No bandwidth in between keeps every row: the marker points low-passed at 10 Hz (2nd-order
    Butterworth, zero phase) give synthetic 20.1 and 34.4 ms and PiG_Motion3_FF 38.2; at 15 Hz 32.5, 40.1 and 9.0
    (script over the study's trials with ``sole_points_from_markers`` filtered, not committed).
``kinematics``
    Zeni et al. (2008): foot strike at the most anterior position of the heel relative to the pelvis
    along the walking direction, foot off at the most posterior position of the toe.  Heel and toe are
    the foot's rearmost and foremost sole contact points (``model.contacts``), the pelvis its origin,
    all from the fitted coordinates: it works with any marker set.  The fit's low-pass does not delay these extremes: on the
    sole points moved with the measured markers (:func:`gaitopt.grf.contact.sole_points_from_markers`) the
    strikes' median |Δt| against the plates moves by 0.1-3.2 ms on every trial but Eb015pi (8.6 -> 26.9 ms),
    the foot offs' by 0-7 ms, mostly up (Eb015pi 28.4 -> 9.5) (script over the study's trials, not
    committed).
``c3d``
    The events the capture software stored in the file's EVENT section (``Trial.events``), when present.

:func:`compare_events` pairs the events of two sources (same side and kind, nearest in time) and gives
the timing differences; :func:`detect_events` runs every source available and chooses the events the
gait cycles are cut at (plates where they have them, the estimate elsewhere).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Sequence

import numpy as np

from gaitopt.grf.contact import detect_contacts, sole_points_from_markers, walking_direction  # noqa: F401 (re-exported)
from gaitopt.grf.measured import over_plate

__all__ = [
    "GaitEvent", "GaitEvents", "detect_events", "plate_events", "estimated_events", "kinematic_events", "file_events",
    "threshold_crossings", "compare_events", "combine_foot_off", "in_double_support", "landed_strikes", "double_support_strikes",
    "pressed_foot_offs", "SOURCES",
]

SOURCES = ("plates", "estimated", "kinematics", "c3d")
"""Event sources, in order of trust for timing (plates measure the contact itself)."""

FORCE_THRESHOLD_N = 20.0
"""Vertical force above which a foot is loaded, N (common force-plate practice, e.g. 10-20 N)."""

MIN_CONTACT_S = 0.03
"""Shortest loaded interval of a plate that counts as a contact, s (the contact detection's ``min_duration``:
shorter than any physiological stance, running's included; longer than the noise of an unloaded plate
hovering at the threshold, e.g. ``gait-pig-nz.c3d``'s plate 1)."""

WHOLE_FOOT_FRACTION = 0.5
"""Smallest peak vertical force of a plate contact that gives plate events, as a fraction of body weight.
A foot wholly on a plate carries about body weight or more in single support (walking: two peaks of
1.0-1.2 BW; slow walking about 1 BW; running 2-3 BW); a contact peaking below half of it is a foot's edge
on the plate or an unloaded plate's noise (``gait-pig-nz.c3d``: plates 1 and 3 peak at 34 and 145 N, and
their 20 N crossings are 46-86 ms from the file's own events)."""

MIN_SWING_S = 0.2
"""Shortest time a foot can be off the floor between two stances, s (swing lasts about 0.4 s in walking and
0.3-0.5 s in running): a shorter gap in the estimate's load is a drop-out inside one stance."""

SAME_EVENT_S = 0.3
"""Largest time between a plate event and an event of the estimate of the same side and kind taken as the
same event when choosing the ``used`` events, s: half the shortest stride (running, ~0.6 s), so that the
next stride's event is always nearer to its own (Eb015pi.c3d, 0.3 m/s: the estimate's strike is 186 ms
after the plate's, and both were kept as two strikes)."""

PLATE_MARGIN_M = 0.02
"""Outward growth of a plate's outline within which a sole point counts as over the plate, m (the model's sole
points lie within a couple of cm of the true sole: marker placement and soft tissue)."""

MATCH_WINDOW_S = 0.15
"""Largest time between two events of different sources paired as the same event, s (about half a
double-support phase at a slow walk; any physiological stance or swing is longer)."""


@dataclass(frozen=True)
class GaitEvent:
    """One gait event.

    Attributes
    ----------
    time_s : float
        s, on the trial's time axis.
    side : {"L", "R"}
    kind : {"foot_strike", "foot_off"}
    source : {"plates", "estimated", "kinematics", "c3d"}
        Where the event comes from (see the module docstring).
    """

    time_s: float
    side: Literal["L", "R"]
    kind: Literal["foot_strike", "foot_off"]
    source: str

    def __post_init__(self):
        if self.side not in ("L", "R"):
            raise ValueError(f"GaitEvent.side must be 'L' or 'R', got {self.side!r}")
        if self.kind not in ("foot_strike", "foot_off"):
            raise ValueError(f"GaitEvent.kind must be 'foot_strike' or 'foot_off', got {self.kind!r}")
        if self.source not in SOURCES:
            raise ValueError(f"GaitEvent.source must be one of {SOURCES}, got {self.source!r}")

    def as_dict(self) -> dict:
        """``{"time_s", "side", "kind", "source"}`` (JSON-ready)."""
        return {"time_s": float(self.time_s), "side": self.side, "kind": self.kind, "source": self.source}


@dataclass(frozen=True)
class GaitEvents:
    """The events of every source of one trial, and those the gait cycles are cut at.

    Attributes
    ----------
    by_source : dict
        ``source -> tuple of GaitEvent`` sorted by time, for each source that ran (a source with no
        usable data is absent; one that ran and found nothing maps to an empty tuple).
    used : tuple of GaitEvent
        The events the cycles are cut at: plate events where the foot was on a plate, estimated events
        elsewhere (kinematic events when there is no estimate), each keeping its own ``source``.
    time_range_s : tuple of float
        First and last time of the kinematics the events were detected on, s.
    info : dict
        Per source: thresholds and how the instants were found.
    """

    by_source: dict
    used: tuple
    time_range_s: tuple
    info: dict = field(default_factory=dict)

    def select(self, *, source: str | None = None, side: str | None = None, kind: str | None = None) -> list:
        """Events of ``source`` (default: the ``used`` events), optionally one side / kind, sorted by time."""
        evs = self.used if source is None else self.by_source.get(source, ())
        return [e for e in evs if (side is None or e.side == side.upper()) and (kind is None or e.kind == kind)]

    def comparison(self, *, window_s: float = MATCH_WINDOW_S) -> dict:
        """Timing differences of every pair of sources (see :func:`compare_events`).

        Returns
        -------
        dict
            ``"<source> vs <reference>" -> {kind: {...}}`` with the reference the more trusted source
            (order of :data:`SOURCES`).
        """
        out = {}
        have = [s for s in SOURCES if s in self.by_source]
        for i, ref in enumerate(have):
            for src in have[i + 1:]:
                out[f"{src} vs {ref}"] = compare_events(self.by_source[src], self.by_source[ref], window_s=window_s)
        return out


# ----------------------------------------------------------------------------------------- helpers
def threshold_crossings(times: np.ndarray, x: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Upward and downward crossings of ``threshold`` by a sampled signal, linearly interpolated.

    Parameters
    ----------
    times : ndarray, shape (N,)
        s, increasing.
    x : ndarray, shape (N,)
        The signal (NaN counts as below the threshold).
    threshold : float

    Returns
    -------
    up, down : ndarray of float
        Crossing times, s.  A signal already above the threshold at the first sample has no crossing
        there (the contact started before the record), likewise at the last sample.
    """
    times = np.asarray(times, float)
    x = np.nan_to_num(np.asarray(x, float), nan=-np.inf)
    above = x > threshold
    d = np.diff(above.astype(int))

    def at(i):  # crossing between samples i and i+1
        x0, x1 = x[i], x[i + 1]
        if not (np.isfinite(x0) and np.isfinite(x1)) or x1 == x0:
            return float(times[i + 1] if x1 > threshold else times[i])
        a = (threshold - x0) / (x1 - x0)
        return float(times[i] + np.clip(a, 0.0, 1.0) * (times[i + 1] - times[i]))

    up = np.array([at(i) for i in np.flatnonzero(d == 1)])
    down = np.array([at(i) for i in np.flatnonzero(d == -1)])
    return up, down


def _sorted(evs) -> tuple:
    return tuple(sorted(evs, key=lambda e: (e.time_s, e.side, e.kind)))


def file_events(trial, *, time_range_s: tuple | None = None) -> tuple:
    """The events stored in the trial file (C3D EVENT section), as :class:`GaitEvent` with source ``c3d``.

    Parameters
    ----------
    trial : gaitopt.io.trial.Trial
    time_range_s : (float, float), optional
        Keep only events inside this interval, s.

    Returns
    -------
    tuple of GaitEvent
    """
    lo, hi = time_range_s if time_range_s is not None else (-np.inf, np.inf)
    return _sorted(GaitEvent(float(e.time_s), e.side, e.kind, "c3d") for e in trial.events if lo <= e.time_s <= hi)


def _drop_short_contacts(up: np.ndarray, down: np.ndarray, loaded_at_start: bool, min_s: float, *,
                         min_gap_s: float | None = None) -> tuple:
    """Upward and downward crossings without the unloaded gaps shorter than ``min_gap_s`` (default
    ``min_s``) inside a contact, then without the loaded intervals shorter than ``min_s``."""
    edges = sorted([(float(x), 1) for x in up] + [(float(x), -1) for x in down])
    # Loaded intervals [a, b] (a = -inf / b = +inf where the record starts / ends loaded).
    ivals, a = [], (-np.inf if loaded_at_start else None)
    for x, k in edges:
        if k == 1 and a is None:
            a = x
        elif k == -1 and a is not None:
            ivals.append([a, x])
            a = None
    if a is not None:
        ivals.append([a, np.inf])
    gap = min_s if min_gap_s is None else min_gap_s
    merged = []
    for iv in ivals:
        if merged and iv[0] - merged[-1][1] < gap:
            merged[-1][1] = iv[1]
        else:
            merged.append(iv)
    keep = [iv for iv in merged if iv[1] - iv[0] >= min_s]
    return (np.array([iv[0] for iv in keep if np.isfinite(iv[0])]), np.array([iv[1] for iv in keep if np.isfinite(iv[1])]))


def plate_events(trial, measured, model, q: np.ndarray, times: np.ndarray, *, threshold_n: float = FORCE_THRESHOLD_N,
                 contact_positions: dict | None = None) -> tuple:
    """Foot strikes and foot offs from the force plates, where a foot is on one.

    Per foot, the vertical forces of the plates assigned to it (``measured.info["assignment"]``) are
    summed at the plates' native rate; the foot strikes at an upward crossing of ``threshold_n``, leaves
    at a downward one (linear interpolation between samples); loaded intervals (and gaps) shorter than
    :data:`MIN_CONTACT_S` are threshold noise and give no event, and neither does a contact whose peak is
    below :data:`WHOLE_FOOT_FRACTION` of the model's body weight (only part of the foot on the plate).  An
    event is kept only when the contact change it marks happens on an assigned plate, within
    :data:`PLATE_MARGIN_M`, judged from the footprints of the foot's sole points (``model.contacts``; a point's
    footprint is where it is slowest while the plate carries the contact): a foot strike needs every footprint
    over the plate (the whole foot lands on it), a foot off the toe's (the foremost point, the last to leave).
    A foot landing beside a plate and rolling onto it is not a foot strike, nor is a forefoot coming down onto
    a plate behind which the heel has already landed (``walking2.c3d``: the left heel at rest 10-13 cm behind
    plate 2's rear edge 40 ms before the plate reads 20 N; the foot's sole centre at the event, the previous
    test, lay on the plate).

    Parameters
    ----------
    trial : gaitopt.io.trial.Trial
        With force plates.
    measured : gaitopt.grf.types.ContactLoads
        The plates assigned to the feet (its ``info["assignment"]``).
    model : gaitopt.model.model.Model
    q : ndarray, shape (T, nq)
        Coordinates at ``times``.
    times : ndarray, shape (T,), s
    threshold_n : float
        N (default 20).
    contact_positions : dict, optional
        ``model.contact_positions(q)`` when the caller has it (the gait analysis reads it in several places);
        computed otherwise.

    Returns
    -------
    tuple of GaitEvent
        Source ``plates``.
    """
    plates = {p.index: p for p in trial.forceplates}
    assignment = measured.info.get("assignment", []) if measured is not None else []
    body_weight = float(model.total_mass) * float(np.linalg.norm(model.gravity_W))
    if not plates or not assignment:
        return ()
    ref = next(iter(plates.values()))
    tn = np.asarray(ref.times, float)
    feet = model.contact_positions(np.atleast_2d(q)) if contact_positions is None else contact_positions
    # An assigned interval, widened by two kinematics frames so its native-rate edges are inside.
    pad = 2.0 * float(np.median(np.diff(times))) if len(times) > 1 else 0.0

    def window(a):
        return (tn >= a["t0"] - pad) & (tn <= a["t1"] + pad)

    # Where both feet stand on one plate (a treadmill belt) the plate's force is the sum of both feet's:
    # there each foot's own share, as the measured loads split it, at the kinematics times.
    shared = [a for a in assignment if a["side"] == "both" and a["plate"] in plates]
    out = []
    for side in measured.sides:
        recs = [a for a in assignment if a["side"] == side and a["plate"] in plates]
        if not recs and not shared:
            continue
        fz = np.zeros(len(tn))
        used = []
        for a in recs:
            p = plates[a["plate"]]
            f = np.nan_to_num(np.asarray(p.f_W[:, 2], float))
            if len(p.times) != len(tn) or not np.allclose(p.times, tn):
                f = np.interp(tn, p.times, f)
            fz = fz + np.where(window(a), f, 0.0)
            used.append(p)
        k_side = measured.sides.index(side)
        for a in shared:
            win = window(a)
            fz[win] = np.interp(tn[win], measured.times, measured.f_W[:, k_side, 2])
            used.append(plates[a["plate"]])
        up, down = _drop_short_contacts(*threshold_crossings(tn, fz, threshold_n), fz[0] > threshold_n, MIN_CONTACT_S)
        c = feet[side]
        speed = np.linalg.norm(np.gradient(c, times, axis=0), axis=2) if len(times) > 2 else np.zeros(c.shape[:2])
        for kind, ts in (("foot_strike", up), ("foot_off", down)):
            for t in ts:
                # The contact this event begins or ends must carry the weight of a whole foot.
                if kind == "foot_strike":
                    nxt = down[down > t]
                    lo, hi = t, (nxt[0] if len(nxt) else tn[-1])
                else:
                    prv = up[up < t]
                    lo, hi = (prv[-1] if len(prv) else tn[0]), t
                seg = fz[(tn >= lo) & (tn <= hi)]
                if not len(seg) or seg.max() < WHOLE_FOOT_FRACTION * body_weight:
                    continue
                # Corners unknown (OpenSim files, virtual plates): trust the assignment.
                if any(over_plate(p.corners_W, np.zeros(2)) is None for p in used):
                    out.append(GaitEvent(float(t), side.upper(), kind, "plates"))
                    continue
                # Each sole point's footprint: where it is slowest while the plate carries this contact
                # (a landing heel comes to rest where it landed; the kinematics' low-pass smears its motion
                # at the event itself).
                kk = np.flatnonzero((times >= lo) & (times <= hi))
                if not len(kk):
                    kk = np.array([int(np.clip(np.searchsorted(times, t), 0, len(times) - 1))])
                foot = c[kk][np.argmin(speed[kk], axis=0), np.arange(c.shape[1]), :2]
                if kind == "foot_off":
                    foot = foot[[heel_toe_points(model)[side][1]]]  # the toe leaves last: the heel may have risen off the plate's edge
                if np.logical_or.reduce([over_plate(p.corners_W, foot, margin=PLATE_MARGIN_M) for p in used]).all():
                    out.append(GaitEvent(float(t), side.upper(), kind, "plates"))
    return _sorted(out)


ESTIMATE_PEAK_FRACTION = 0.10
"""Fraction of each stance's peak estimated vertical force of the previous foot-strike rule (a comparison
row of ``studies/gait_events_study.py``, not used by :func:`detect_events`).

It was chosen on the shared trials, where a 20 N threshold on the estimate is early (PiG_Motion3_FF
-32 ms mean: the contact detection opens the contact ~25 ms before the heel is down).  On held-out trials
it is worse than the 20 N crossing: a relative threshold assumes a loading rate that scales with the
stance peak, and a slow walk loads gradually (``c3d/edge/Eb015pi.c3d``, 0.3 m/s: +83 ms, and +280 ms on
a second strike, against +26 ms for 20 N; TYPE-3 22 vs 16 ms; running 17 vs 12 ms)."""


def estimated_events(estimated, *, threshold_n: float = FORCE_THRESHOLD_N, peak_fraction: float | None = None,
                     off_peak_fraction: float | None = None) -> tuple:
    """Foot strikes and foot offs from the estimated per-foot vertical force.

    By default the plates' own definition: each stance of the estimate begins at an upward crossing of
    ``threshold_n`` and ends at the next downward one (linear interpolation between samples); a stance
    cut by the trial's ends gives no event there.  An unloaded gap shorter than :data:`MIN_SWING_S` does not
    end a stance (no foot swings that fast: TYPE-3.c3d's estimate unloads the trailing foot 100 ms before the
    plate does, then loads its toe again for 29 ms, up to the plate's foot off), and, as for the plates, a
    loaded interval shorter than :data:`MIN_CONTACT_S` is not a stance.  ``peak_fraction`` /
    ``off_peak_fraction`` (the comparison rows of ``studies/gait_events_study.py``) instead place the foot strike / foot off at that
    fraction of the stance's peak estimated force (never below ``threshold_n``), searched within 0.2 s
    outside the stance's ``threshold_n`` bracket.

    Parameters
    ----------
    estimated : gaitopt.grf.types.ContactLoads
        Estimated loads, ``f_W`` (T, F, 3) N.
    threshold_n : float
        N (default :data:`FORCE_THRESHOLD_N`, as for the plates).
    peak_fraction, off_peak_fraction : float, optional
        Fraction of the stance peak, in (0, 1), for the foot strike / foot off (default: none, the
        ``threshold_n`` crossing).

    Returns
    -------
    tuple of GaitEvent
        Source ``estimated``.
    """
    for name, v in (("peak_fraction", peak_fraction), ("off_peak_fraction", off_peak_fraction)):
        if v is not None and not 0.0 < v < 1.0:
            raise ValueError(f"{name} must lie in (0, 1), got {v}")
    t = np.asarray(estimated.times, float)
    out = []
    for j, side in enumerate(estimated.sides):
        fz = np.nan_to_num(np.asarray(estimated.f_W[:, j, 2], float))
        up, down = _drop_short_contacts(*threshold_crossings(t, fz, threshold_n), fz[0] > threshold_n, MIN_CONTACT_S,
                                        min_gap_s=MIN_SWING_S)
        # Stance brackets: (start, end), +-inf where the stance runs past the trial's ends.
        edges = sorted([(x, +1) for x in up] + [(x, -1) for x in down])
        brackets = []
        start = -np.inf if fz[0] > threshold_n else None
        for x, kind in edges:
            if kind == +1:
                start = x
            elif start is not None:
                brackets.append((start, x))
                start = None
        if start is not None:
            brackets.append((start, np.inf))
        for a, b in brackets:
            m = (t >= a) & (t <= b)
            if not m.any():
                continue
            peak = float(fz[m].max())
            if np.isfinite(a):
                ts = a
                if peak_fraction is not None:
                    w = (t >= a - 0.2) & (t <= min(b, a + 0.5))
                    u2, _ = threshold_crossings(t, np.where(w, fz, 0.0), max(peak_fraction * peak, threshold_n))
                    u2 = [x for x in u2 if x >= a - 0.2 and x > t[0]]
                    ts = u2[0] if u2 else None
                if ts is not None:
                    out.append(GaitEvent(float(ts), side.upper(), "foot_strike", "estimated"))
            if np.isfinite(b):
                to = b
                if off_peak_fraction is not None:
                    w = (t >= max(a, b - 0.5)) & (t <= b + 0.2)
                    _, d2 = threshold_crossings(t, np.where(w, fz, 0.0), max(off_peak_fraction * peak, threshold_n))
                    d2 = [x for x in d2 if x <= b + 0.2 and x < t[-1]]
                    to = d2[-1] if d2 else None
                if to is not None:
                    out.append(GaitEvent(float(to), side.upper(), "foot_off", "estimated"))
    return _sorted(out)


def _local_maxima(t: np.ndarray, x: np.ndarray, *, min_separation_s: float, min_prominence: float) -> list:
    """Interior local maxima of ``x`` (parabolic sub-sample time), at least ``min_separation_s`` apart
    (the higher kept) and rising ``min_prominence`` above the lowest value between neighbouring maxima."""
    if len(x) < 3:
        return []
    i = np.flatnonzero((x[1:-1] >= x[:-2]) & (x[1:-1] > x[2:])) + 1
    i = sorted(i, key=lambda k: -x[k])
    kept = []
    for k in i:
        if all(abs(t[k] - t[j]) >= min_separation_s for j in kept):
            kept.append(k)
    kept.sort()
    out = []
    for n, k in enumerate(kept):
        lo = kept[n - 1] if n > 0 else 0
        hi = kept[n + 1] if n + 1 < len(kept) else len(x) - 1
        base = max(x[lo:k + 1].min(), x[k:hi + 1].min())
        if x[k] - base < min_prominence:
            continue
        y0, y1, y2 = x[k - 1], x[k], x[k + 1]
        den = y0 - 2 * y1 + y2
        frac = 0.5 * (y0 - y2) / den if den != 0 else 0.0
        out.append(float(t[k] + frac * (t[k + 1] - t[k])))
    return out


def heel_toe_points(model) -> dict:
    """Index of each foot's heel (rearmost) and toe (foremost) sole contact point, in the default pose.

    Parameters
    ----------
    model : gaitopt.model.model.Model

    Returns
    -------
    dict
        ``side -> (heel_index, toe_index)`` into ``model.contact_positions(q)[side]``.
    """
    p0 = model.contact_positions(model.default_q[None])
    return {s: (int(np.argmin(p[0, :, 0])), int(np.argmax(p[0, :, 0]))) for s, p in p0.items()}


def kinematic_events(model, kinematics, *, min_step_s: float = 0.3, contact_positions: dict | None = None) -> tuple:
    """Zeni et al. (2008): foot strike at the heel's most anterior position relative to the pelvis, foot off
    at the toe's most posterior position, along the walking direction.

    Parameters
    ----------
    model : gaitopt.model.model.Model
        With sole contact points (heel and toe are the rearmost and foremost).
    kinematics : gaitopt.kinematics.types.Kinematics
    min_step_s : float
        Shortest time between two events of one kind on one side, s (default 0.3: shorter than any walking
        or running stride).
    contact_positions : dict, optional
        ``model.contact_positions(kinematics.q)`` when the caller has it (the gait analysis reads it in several places);
        computed otherwise.

    Returns
    -------
    tuple of GaitEvent
        Source ``kinematics``.  Extremes at the first or last frame are not events.
    """
    q = np.asarray(kinematics.q, float)
    t = np.asarray(kinematics.times, float)
    if len(t) < 5:
        return ()
    u = walking_direction(model, q)
    pelvis = model.points_positions(q, [model.floating_base_body()], np.zeros((1, 3)))[:, 0, :2]
    pos = model.contact_positions(q) if contact_positions is None else contact_positions
    out = []
    for side, (h, k) in heel_toe_points(model).items():
        heel = (pos[side][:, h, :2] - pelvis) @ u
        toe = (pos[side][:, k, :2] - pelvis) @ u
        for kind, x in (("foot_strike", heel), ("foot_off", -toe)):
            prom = 0.25 * float(np.ptp(x))  # a stride moves the foot by most of the signal's range
            for tm in _local_maxima(t, x, min_separation_s=min_step_s, min_prominence=prom):
                out.append(GaitEvent(tm, side.upper(), kind, "kinematics"))
    return _sorted(out)


def compare_events(events: Sequence, reference: Sequence, *, window_s: float = MATCH_WINDOW_S) -> dict:
    """Timing of ``events`` against ``reference``: each reference event paired with the nearest event of
    the same side and kind within ``window_s``.

    Parameters
    ----------
    events, reference : sequence of GaitEvent
    window_s : float
        s (default :data:`MATCH_WINDOW_S`).

    Returns
    -------
    dict
        ``kind -> {"n_reference", "n_matched", "median_abs_dt_s", "max_abs_dt_s", "mean_dt_s", "dt_s"}``
        (``dt = event - reference``, s, negative when early; None without a pair).
    """
    out = {}
    for kind in ("foot_strike", "foot_off"):
        dts = []
        refs = [e for e in reference if e.kind == kind]
        for r in refs:
            cand = [e.time_s - r.time_s for e in events if e.kind == kind and e.side == r.side and abs(e.time_s - r.time_s) <= window_s]
            if cand:
                dts.append(min(cand, key=abs))
        a = np.abs(dts)
        out[kind] = {"n_reference": len(refs), "n_matched": len(dts),
                     "median_abs_dt_s": float(np.median(a)) if dts else None, "max_abs_dt_s": float(a.max()) if dts else None,
                     "mean_dt_s": float(np.mean(dts)) if dts else None, "dt_s": [float(x) for x in dts]}
    return out


def combine_foot_off(estimated: Sequence, kinematic: Sequence, *, window_s: float = 0.1) -> tuple:
    """Foot offs of the GRF estimate averaged with Zeni's kinematic foot offs of the same side within ``window_s``.

    The two err in opposite directions in walking: the estimate's load ends early (the split hands it to the
    leading foot while the trailing toe still pushes), Zeni's most posterior toe comes slightly after the toe
    leaves the floor.  Zeni's method is for walking: in running (rajagopal_running) it is 80-100 ms late, so
    :func:`detect_events` averages only foot offs in double support (:func:`in_double_support`).

    Equal weights: an inverse-variance weighting needs each source's own error variance, and with two sources
    the data give only the variance of their difference (the three-cornered hat needs a third independent
    source; the plates are one only where they are used instead); the errors are moreover mostly biases of
    each method (Zeni late by 4-16 ms on the shared walking trials, by 60-70 ms on the synthetic walk), which
    no noise estimate sees.  Measured (median |dt| against the plates, weight of Zeni's 0 / 0.25 / 0.5 / 0.75
    / 1): subject01 4.0 / 3.7 / 3.0 / 7.2 / 12.1 ms, PiG_Motion3_FF 7.6 / 4.6 / 1.3 / 1.2 / 4.1, Vicon_analysis
    4.0 / 1.5 / 4.5 / 8.8 / 13.1, gait-pig 20.6 / 18.8 / 17.0 / 15.3 / 14.6, walking2 2.4 / 2.5 / 6.8 / 11.2 /
    15.5, pc_real 0.7 / 1.6 / 2.9 / 4.2 / 5.4, TYPE-3 17.0 / 15.0 / 13.0 / 14.0 / 15.7, Eb015pi 38.0 / 21.4 /
    14.2 / 14.0 / 28.4, gait-pig-nz 9.5 / 12.3 / 15.2 / 18.0 / 20.8, synthetic 31.4 / 39.8 / 47.4 / 55.0 / 63.2:
    no weight is best on every trial; on the real ones the mean has the smallest largest median (17.0 ms, 18.0
    at 0.75, 21.4 at 0.25), and no weight brings the synthetic walk within 30 ms (both sources late).

    Parameters
    ----------
    estimated, kinematic : sequence of GaitEvent
    window_s : float
        Largest time between the two to average them, s (default 0.1).

    Returns
    -------
    events : tuple of GaitEvent
        ``estimated`` with the foot offs replaced (source stays ``estimated``).
    n_combined : int
        Foot offs averaged.
    """
    out, n = [], 0
    for e in estimated:
        if e.kind == "foot_off":
            k = [x.time_s for x in kinematic if x.kind == "foot_off" and x.side == e.side and abs(x.time_s - e.time_s) <= window_s]
            if k:
                tk = min(k, key=lambda x: abs(x - e.time_s))
                e = GaitEvent(0.5 * (e.time_s + tk), e.side, e.kind, e.source)
                n += 1
        out.append(e)
    return _sorted(out), n


def in_double_support(estimated, event, *, threshold_n: float = FORCE_THRESHOLD_N) -> bool:
    """Whether the other foot's estimated vertical force exceeds ``threshold_n`` at ``event`` (walking's
    double support; running has a flight phase instead).

    Parameters
    ----------
    estimated : gaitopt.grf.types.ContactLoads
    event : GaitEvent
    threshold_n : float
        N.

    Returns
    -------
    bool
    """
    others = [j for j, s in enumerate(estimated.sides) if s.upper() != event.side]
    t = np.asarray(estimated.times, float)
    return any(np.interp(event.time_s, t, np.nan_to_num(np.asarray(estimated.f_W[:, j, 2], float))) > threshold_n for j in others)


def landed_strikes(events: Sequence, contact_mask: np.ndarray, landed, *, window_s: float = MATCH_WINDOW_S,
                   earlier: bool = False) -> tuple:
    """Foot strikes of ``events`` no earlier than the foot's landing.

    Parameters
    ----------
    events : sequence of GaitEvent
    contact_mask : ndarray of bool, shape (T, F)
        The contacts the events' source was computed with (the estimate's ``in_contact``), at
        ``landed.times``, feet in the order of ``landed.sides``.
    landed : gaitopt.grf.contact.ContactState
        Contacts detected with ``landing=True``: a point still descending above its rest height does not
        open a contact (only its ``times``, ``sides`` and ``in_contact`` are read).
    window_s : float
        Largest delay, s (default :data:`MATCH_WINDOW_S`).
    earlier : bool
        Also move a strike earlier, by as much as the landed contact opens before the strike's contact
        (the landed contact open at the strike's opening frame: by the time from its own opening, within
        ``window_s``); for landed contacts detected on sole points of a higher bandwidth than the
        estimate's (:func:`gaitopt.grf.contact.sole_points_from_markers`), whose landing the low-pass does
        not delay.  Default False.

    Returns
    -------
    events : tuple of GaitEvent
        ``events`` with each foot strike that comes before the foot's landing moved to it: where the landed
        contact opens later than the strike's contact in ``contact_mask`` (the nearest opening within
        ``window_s``), by at most ``window_s``, the strike is moved to the landed opening frame, less the
        part of a frame the strike preceded its own opening frame by (a load jumping from zero at the
        opening crosses the threshold between the two frames), and never earlier than it was (a load that
        rises after the foot has landed is kept).  Sources are kept.
    n_moved : int
    """
    t = np.asarray(landed.times, float)

    def moved(e, k0, land):
        if earlier and land[k0]:
            k1 = np.flatnonzero(~land[:k0 + 1])
            kl = int(k1[-1]) + 1 if len(k1) else 0
            if kl > 0 and 0.0 < t[k0] - t[kl] <= window_s:
                return e.time_s - float(t[k0] - t[kl])
        elif not land[k0]:
            k1 = np.flatnonzero(land[k0:])
            if len(k1) and 0.0 < t[k0 + k1[0]] - t[k0] <= window_s:
                # The crossing's place between the opening frame and the one before it is kept (a load
                # jumping from zero at the opening crosses the threshold just after the frame before).
                ts = max(e.time_s, float(t[k0 + k1[0]]) + min(e.time_s - float(t[k0]), 0.0))
                if ts > e.time_s:
                    return ts
        return None

    return _move_at_changes(events, "foot_strike", contact_mask, landed, window_s, moved)


def _move_at_changes(events: Sequence, kind: str, contact_mask, other, window_s: float, moved) -> tuple:
    """The shared walk of :func:`landed_strikes` and :func:`pressed_foot_offs`: each event of ``kind`` on a foot of
    ``other.sides`` whose contact in ``contact_mask`` opens (a foot strike) or closes (a foot off) within ``window_s``
    gets the time ``moved(event, change_frame, other_contact_column)`` returns (None: kept).  Returns the events
    sorted and the number moved."""
    t = np.asarray(other.times, float)
    sides = [s.upper() for s in other.sides]
    mask = np.asarray(contact_mask, dtype=bool)
    out, n = [], 0
    for e in events:
        if e.kind == kind and e.side in sides:
            f = sides.index(e.side)
            k0 = _nearest_change(mask[:, f], t, e.time_s, window_s, opening=kind == "foot_strike")
            ts = None if k0 is None else moved(e, k0, np.asarray(other.in_contact, bool)[:, f])
            if ts is not None:
                e = GaitEvent(ts, e.side, e.kind, e.source)
                n += 1
        out.append(e)
    return _sorted(out), n


def _by_sides(columns, sides, order) -> np.ndarray:
    """The per-foot ``columns`` (T, F) in ``sides``' order, rearranged to the feet of ``order``."""
    columns = np.asarray(columns)
    return np.stack([columns[:, list(sides).index(s)] for s in order], axis=1)


def _nearest_change(column: np.ndarray, t: np.ndarray, time_s: float, window_s: float, *, opening: bool) -> int | None:
    """The frame of ``column``'s opening (first frame on; ``opening``) or closing (first frame off) nearest ``time_s``
    within ``window_s``, or None."""
    k0 = np.flatnonzero(np.diff(column.astype(int)) == (1 if opening else -1)) + 1
    k0 = k0[np.abs(t[k0] - time_s) <= window_s] if len(k0) else k0
    return int(k0[np.argmin(np.abs(t[k0] - time_s))]) if len(k0) else None


def pressed_foot_offs(events: Sequence, contact_mask: np.ndarray, pressed, *, window_s: float = MATCH_WINDOW_S) -> tuple:
    """Foot offs of ``events`` no earlier than the foot's pressed contact closes.

    The mirror of :func:`landed_strikes` at the foot off: a sole point of the model more than ``h_on`` below
    its rest height is pressed into the floor (beyond the noise of a point at rest), and moving then is the
    model's error (a rigid foot's toe point rotating into the floor as the heel rises, sliding), not the foot
    leaving; ``ContactState.pressed_in_contact`` (item 8 of :mod:`gaitopt.grf.contact`) keeps such a point's
    contact open, and a foot off of the estimate whose contact closed while the pressed contact was still open
    is moved by the delay between the two closings.

    Parameters
    ----------
    events : sequence of GaitEvent
    contact_mask : ndarray of bool, shape (T, F)
        The contacts the events' source was computed with (the estimate's ``in_contact``), at
        ``pressed.times``, feet in the order of ``pressed.sides``.
    pressed : object with ``times``, ``sides`` and ``in_contact``
        The pressed-point rule's contacts as ``in_contact`` (e.g. a :class:`gaitopt.grf.contact.ContactState`
        detected elsewhere, with its ``pressed_in_contact`` as ``in_contact``), at the times of ``contact_mask``.
    window_s : float
        Largest delay, s (default :data:`MATCH_WINDOW_S`).

    Returns
    -------
    events : tuple of GaitEvent
        Sources kept.
    n_moved : int
    """
    t = np.asarray(pressed.times, float)

    def moved(e, k0, held):
        if held[k0] and held[k0 - 1]:
            k1 = np.flatnonzero(~held[k0:])
            if len(k1) and 0.0 < t[k0 + k1[0]] - t[k0] <= window_s:
                return e.time_s + float(t[k0 + k1[0]] - t[k0])
        return None

    return _move_at_changes(events, "foot_off", contact_mask, pressed, window_s, moved)


def double_support_strikes(events: Sequence, landed, estimated, *, threshold_n: float = FORCE_THRESHOLD_N) -> tuple:
    """Foot strikes of the estimate no later than the foot's landing while the other foot carries the load.

    In double support the split of the total wrench between the feet is not observable from kinematics: the
    estimate may leave a foot that has landed unloaded for a while and carry the body on the other foot
    (``Eb015pi.c3d``, 0.3 m/s: the right contact opens 2 ms after the plate's strike, the estimate reaches
    20 N 167 ms later).  A foot strike is moved back to the opening of the foot's landed contact when that
    contact opens more than one frame before it, stays open up to it, and the other foot's estimated
    vertical force exceeds ``threshold_n`` over the whole delay (double support; after a flight phase the
    landing foot must take the load at once and its rise is kept).

    Parameters
    ----------
    events : sequence of GaitEvent
    landed : gaitopt.grf.contact.ContactState
        Contacts of the landing rule (only ``times``, ``sides`` and ``in_contact`` are read), at the times of
        ``estimated``.
    estimated : gaitopt.grf.types.ContactLoads
        The estimate the events come from (its ``f_W``, ``sides``).
    threshold_n : float
        N (default 20).

    Returns
    -------
    events : tuple of GaitEvent
        Sources kept.
    n_moved : int
    """
    t = np.asarray(landed.times, float)
    sides = [s.upper() for s in landed.sides]
    est_sides = [s.upper() for s in estimated.sides]
    fz = np.nan_to_num(np.asarray(estimated.f_W, float)[:, :, 2])
    out, n = [], 0
    for e in events:
        if e.kind == "foot_strike" and e.side in sides and e.side in est_sides:
            land = np.asarray(landed.in_contact, bool)[:, sides.index(e.side)]
            k = np.flatnonzero(np.diff(land.astype(int)) == 1) + 1
            k = k[t[k] <= e.time_s]
            if len(k):
                k = int(k[-1])
                j = int(np.searchsorted(t, e.time_s))  # first frame at or after the strike
                others = [i for i, s in enumerate(est_sides) if s != e.side]
                if (e.time_s - t[k] > t[k] - t[k - 1] and land[k:j].all() and others
                        and np.all(fz[k:j][:, others].max(axis=1) > threshold_n)):
                    e = GaitEvent(float(t[k]), e.side, e.kind, e.source)
                    n += 1
        out.append(e)
    return _sorted(out), n


@dataclass(frozen=True)
class _Landed:
    """The part of a :class:`gaitopt.grf.contact.ContactState` :func:`landed_strikes` reads."""

    times: np.ndarray
    sides: tuple
    in_contact: np.ndarray


def _merge(primary: Sequence, secondary: Sequence, window_s: float) -> tuple:
    """``primary`` events, plus those of ``secondary`` with no primary event of the same side and kind
    within ``window_s``."""
    out = list(primary)
    for e in secondary:
        if not any(p.side == e.side and p.kind == e.kind and abs(p.time_s - e.time_s) <= window_s for p in primary):
            out.append(e)
    return _sorted(out)


def detect_events(trial, model, kinematics, *, estimated=None, measured=None, threshold_n: float = FORCE_THRESHOLD_N,
                  landing: bool = True, pressed: bool = True, marker_landing: bool = True,
                  contact_positions: dict | None = None) -> GaitEvents:
    """Gait events from every source available, and the ones gait cycles are cut at.

    Parameters
    ----------
    trial : gaitopt.io.trial.Trial
        Its plates (``plates``) and its file events (``c3d``), when it has them.
    model : gaitopt.model.model.Model
    kinematics : gaitopt.kinematics.types.Kinematics
    estimated : gaitopt.grf.types.ContactLoads, optional
        The GRF estimate (``estimated`` source).
    measured : gaitopt.grf.types.ContactLoads, optional
        The plates assigned to the feet (``plates`` source).
    threshold_n : float
        Force threshold of the plates and of the estimate, N (default 20).
    landing : bool
        Delay the estimate's foot strikes to the foot's landing (:func:`landed_strikes`; default True).
    pressed : bool
        Delay the estimate's foot offs while a sole point is pressed below its rest height
        (:func:`pressed_foot_offs`, before the average with Zeni's; default True).
    marker_landing : bool
        With ``landing``, detect the landing on the sole points moved with the foot's measured markers
        (:func:`gaitopt.grf.contact.sole_points_from_markers`) where the trial has them, and move the
        estimate's strikes earlier or later to it (the default); else on the fitted coordinates, later only.  The
        default since session 6: every shared and held-out real trial within 20 ms of its plates, the synthetic walks
        not (their generator's foot stops at rest before it loads; module docstring, ``estimated``).
    contact_positions : dict, optional
        ``model.contact_positions(kinematics.q)`` when the caller has it (the gait analysis reads it in several places);
        computed otherwise.

    Returns
    -------
    GaitEvents
        ``used``: plate events, completed by estimated events (kinematic ones without an estimate) where no
        plate event of that side and kind lies within :data:`SAME_EVENT_S`.
    """
    t = np.asarray(kinematics.times, float)
    rng = (float(t[0]), float(t[-1]))
    by, info = {}, {}
    if measured is not None and trial.forceplates:
        by["plates"] = plate_events(trial, measured, model, kinematics.q, t, threshold_n=threshold_n, contact_positions=contact_positions)
        info["plates"] = {"threshold_n": threshold_n, "rate_hz": float(trial.forceplates[0].rate_hz),
                          "min_contact_s": MIN_CONTACT_S, "whole_foot_fraction_of_body_weight": WHOLE_FOOT_FRACTION,
                          "method": "vertical force of the plates assigned to the foot crossing the threshold (native rate, interpolated)"}
    by["kinematics"] = kinematic_events(model, kinematics, contact_positions=contact_positions)
    if estimated is not None:
        est = estimated_events(estimated, threshold_n=threshold_n)
        te = np.asarray(estimated.times, float)
        same_frames = len(te) == len(t) and np.allclose(te, t) and set(estimated.sides) >= set(model.contacts)
        n_pressed = 0
        if pressed and same_frames:
            held = estimated.info.get("pressed_in_contact")
            if held is None or np.shape(held) != np.shape(estimated.in_contact):
                c = detect_contacts(model, kinematics, plates=trial.forceplates)
                held = _by_sides(c.pressed_in_contact, c.sides, estimated.sides)
            est, n_pressed = pressed_foot_offs(est, estimated.in_contact, _Landed(te, tuple(estimated.sides), np.asarray(held, bool)))
        walking = [e for e in est if e.kind == "foot_off" and in_double_support(estimated, e, threshold_n=threshold_n)]
        comb, n_comb = combine_foot_off(walking, by["kinematics"])
        est = _sorted([e for e in est if e not in walking] + list(comb))
        n_land = n_ds = 0
        if landing and same_frames:
            landed = estimated.info.get("landed_in_contact")
            points = sole_points_from_markers(model, kinematics, trial) if marker_landing else None
            if points is not None:
                # The landing on the sole points at the markers' bandwidth: it may come before the estimate's opening too.
                landed = detect_contacts(model, kinematics, plates=trial.forceplates, landing=True, points=points)
                mask = _by_sides(estimated.in_contact, estimated.sides, landed.sides)
                est, n_land = landed_strikes(est, mask, landed, earlier=True)
            elif landed is not None and np.shape(landed) == np.shape(estimated.in_contact):
                # The estimate's own detection gave its landed contacts too (estimate_grf).
                landed = _Landed(te, tuple(estimated.sides), np.asarray(landed, bool))
                est, n_land = landed_strikes(est, estimated.in_contact, landed)
            else:
                landed = detect_contacts(model, kinematics, plates=trial.forceplates, landing=True)
                mask = _by_sides(estimated.in_contact, estimated.sides, landed.sides)
                est, n_land = landed_strikes(est, mask, landed)
            est, n_ds = double_support_strikes(est, landed, estimated, threshold_n=threshold_n)
        by["estimated"] = est
        info["estimated"] = {"threshold_n": threshold_n, "min_contact_s": MIN_CONTACT_S, "min_swing_s": MIN_SWING_S, "n_foot_off_with_kinematics": n_comb,
                             "n_foot_strike_delayed_to_landing": n_land, "n_foot_strike_at_landing_in_double_support": n_ds,
                             "n_foot_off_delayed_while_pressed": n_pressed,
                             "method": "foot strike: estimated vertical force of the foot crossing the plates' threshold"
                                       + (", delayed to the foot's landing (a sole point still descending above its rest height opens no "
                                          "contact), and no later than it while the other foot carries the load (double support)" if landing else "")
                                       + "; foot off: its "
                                       "threshold crossing, averaged with Zeni's toe-off within 0.1 s where the other foot is loaded "
                                       "(double support: walking; Zeni's method is for walking, in running it is 80-100 ms late)"
                                       + ("; a foot off is first delayed while a sole point is pressed more than h_on below its rest height "
                                          "(its speed is the model's error there, not the foot leaving)" if pressed else "")}
    info["kinematics"] = {"method": "Zeni et al. 2008: heel most anterior / toe most posterior relative to the pelvis"}
    if trial.events:
        by["c3d"] = file_events(trial, time_range_s=rng)
        info["c3d"] = {"method": "the file's EVENT section", "n_in_file": len(trial.events)}
    fill = by.get("estimated", by["kinematics"])
    used = _merge(by.get("plates", ()), fill, SAME_EVENT_S)
    info["used"] = "plates where the foot is on one, " + ("estimated GRF" if "estimated" in by else "kinematics (Zeni)") + " elsewhere"
    return GaitEvents(by_source=by, used=used, time_range_s=rng, info=info)
