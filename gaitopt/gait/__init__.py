"""Gait analysis: events, gait cycles and spatio-temporal parameters (a layer above grf/dynamics, below pipeline).

``analyse_gait`` runs the three steps on one trial's stage results:

1. :mod:`gaitopt.gait.events`: foot strikes and foot offs per side from the plates, the GRF estimate, the
   kinematics (Zeni et al. 2008) and the file's own events, compared with each other;
2. :mod:`gaitopt.gait.cycles`: every series cut into strides and normalised to 101 points;
3. :mod:`gaitopt.gait.spatiotemporal`: cadence, speed, stride/step length, step width, stance/swing/double support.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gaitopt.gait.cycles import N_POINTS, GaitCycles, cut_cycles, stride_bounds
from gaitopt.gait.events import (
    SOURCES, GaitEvent, GaitEvents, combine_foot_off, compare_events, detect_events, estimated_events, file_events, kinematic_events,
    double_support_strikes, landed_strikes, plate_events, pressed_foot_offs, threshold_crossings,
)
from gaitopt.gait.spatiotemporal import PARAMETERS, spatiotemporal_csv, spatiotemporal_parameters
from gaitopt.io.files import atomic_write_text

__all__ = [
    "GaitAnalysis", "analyse_gait", "write_gait_outputs", "GaitEvent", "GaitEvents", "GaitCycles", "detect_events", "plate_events",
    "estimated_events", "kinematic_events", "file_events", "compare_events", "combine_foot_off", "landed_strikes", "double_support_strikes", "pressed_foot_offs", "threshold_crossings", "cut_cycles", "stride_bounds",
    "spatiotemporal_parameters", "spatiotemporal_csv", "N_POINTS", "SOURCES", "PARAMETERS",
]


@dataclass(frozen=True)
class GaitAnalysis:
    """Events, cycles and spatio-temporal parameters of one trial.

    Attributes
    ----------
    events : GaitEvents
    cycles : GaitCycles
    spatiotemporal : dict
        See :func:`gaitopt.gait.spatiotemporal.spatiotemporal_parameters`.
    """

    events: GaitEvents
    cycles: GaitCycles
    spatiotemporal: dict

    def summary(self) -> dict:
        """The ``events``, ``spatiotemporal`` and ``cycles`` blocks of ``summary.json`` (JSON-ready)."""
        ev = self.events
        return {
            "events": {
                "used": [e.as_dict() for e in ev.used],
                "used_from": ev.info.get("used"),
                "by_source": {s: {"n": len(v), "events": [e.as_dict() for e in v]} for s, v in ev.by_source.items()},
                "comparison": ev.comparison(),
                "methods": {k: v for k, v in ev.info.items() if k != "used"},
            },
            "spatiotemporal": self.spatiotemporal,
            "cycles": {
                "n_cycles": {s: self.cycles.n_cycles(s) for s in ("L", "R")},
                "n_partial": dict(self.cycles.n_partial),
                "partial_strides": self.cycles.info.get("partial_strides"),
                "n_points": N_POINTS,
                "variables": {v: self.cycles.units[v] for v in self.cycles.variables},
                "kinetics": self.cycles.info.get("kinetics"),
            },
        }


def analyse_gait(trial, model, kinematics, *, grf_estimated=None, grf_measured=None, id_estimated=None,
                 id_measured=None) -> GaitAnalysis:
    """Events, cycles and spatio-temporal parameters from a run's stage results.

    Parameters
    ----------
    trial : gaitopt.io.trial.Trial
    model : gaitopt.model.model.Model
    kinematics : gaitopt.kinematics.types.Kinematics
    grf_estimated, grf_measured : gaitopt.grf.types.ContactLoads, optional
        At the kinematics times.
    id_estimated, id_measured : gaitopt.dynamics.types.JointLoads, optional
        Inverse dynamics with the estimated and with the plates' loads (:func:`gaitopt.gait.cycles.cut_cycles`).

    Returns
    -------
    GaitAnalysis
    """
    feet = model.contact_positions(kinematics.q)  # read by the events, the cycles and the spatio-temporal parameters
    ev = detect_events(trial, model, kinematics, estimated=grf_estimated, measured=grf_measured, contact_positions=feet)
    plates = {}
    for e in ev.by_source.get("plates", ()):
        plates.setdefault((e.side, e.kind), []).append(e.time_s)
    cyc = cut_cycles(ev.used, kinematics=kinematics, model=model, grf_estimated=grf_estimated, grf_measured=grf_measured,
                     id_estimated=id_estimated, id_measured=id_measured, plate_event_times=plates, contact_positions=feet)
    st = spatiotemporal_parameters(ev.used, cyc.strides, model=model, kinematics=kinematics, contact_positions=feet)
    return GaitAnalysis(events=ev, cycles=cyc, spatiotemporal=st)


def write_gait_outputs(out_dir, results) -> tuple:
    """Run :func:`analyse_gait` on a pipeline run and write ``cycles.csv``, ``spatiotemporal.csv`` and ``events.csv``.

    Parameters
    ----------
    out_dir : path-like
        Folder being written (the pipeline's temporary output folder).
    results : object
        With ``trial``, ``model``, ``kinematics``, ``grf_estimated``, ``grf_measured``, ``id_estimated`` (and ``id_measured``;
        the plates are left out when ``summary["plate_timing"]`` says they are out of sync)
        (a :class:`gaitopt.pipeline.Results`).

    Returns
    -------
    analysis : GaitAnalysis
    summary_blocks : dict
        ``events``, ``spatiotemporal``, ``cycles`` for ``summary.json``.
    """
    r = results
    # plates whose clock is off (gaitopt.grf.plate_timing_offset) would time the events and the measured cycles wrongly
    in_sync = not ((getattr(r, "summary", None) or {}).get("plate_timing") or {}).get("out_of_sync")
    ga = analyse_gait(r.trial, r.model, r.kinematics, grf_estimated=r.grf_estimated, grf_measured=r.grf_measured if in_sync else None,
                      id_estimated=r.id_estimated, id_measured=getattr(r, "id_measured", None) if in_sync else None)
    out = Path(out_dir)
    atomic_write_text(out / "cycles.csv", ga.cycles.to_csv())
    atomic_write_text(out / "spatiotemporal.csv", spatiotemporal_csv(ga.spatiotemporal))
    rows = ["time_s,side,kind,source,used"]
    used = {(e.time_s, e.side, e.kind, e.source) for e in ga.events.used}
    for src, evs in ga.events.by_source.items():
        rows += [f"{e.time_s:.4f},{e.side},{e.kind},{src},{int((e.time_s, e.side, e.kind, e.source) in used)}" for e in evs]
    atomic_write_text(out / "events.csv", "\n".join(rows) + "\n")
    return ga, ga.summary()
