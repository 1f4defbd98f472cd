"""Plates and markers out of sync: the plates' loading against the feet's contact from the markers
(:func:`gaitopt.grf.plate_timing_offset`), and the warning and summary entry of ``gaitopt run``."""

from __future__ import annotations

import json
import warnings
from dataclasses import replace

import numpy as np
import pytest

from gaitopt.grf import detect_contacts, plate_timing_offset
from gaitopt.grf.measured import SYNC_TOLERANCE_S


@pytest.fixture(scope="module")
def synthetic_contacts():
    from gaitopt.model import load_model
    from gaitopt.synthetic import make_walking_trial

    s = make_walking_trial(duration_s=3.5)
    m = load_model(s.model_name, height_m=s.height_m, mass_kg=s.mass_kg, markerset=s.markerset)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        contacts = detect_contacts(m, s.kinematics, plates=s.trial.forceplates)
    return contacts, s.trial.forceplates


def _delayed(plates, delay_s: float):
    """The plates with their clock ``delay_s`` late (early when negative)."""
    return [replace(p, times=np.asarray(p.times) + delay_s) for p in plates]


def test_synchronised_plates_are_within_the_detection_error(synthetic_contacts):
    contacts, plates = synthetic_contacts
    sync = plate_timing_offset(contacts, plates)
    assert sync is not None and sync["windows"] >= 2
    assert abs(sync["offset_s"]) <= SYNC_TOLERANCE_S / 2
    assert not sync["out_of_sync"] and sync["without_contact"] == 0


@pytest.mark.parametrize("delay_s", [0.15, -0.15, 0.3, -0.5])
def test_a_plate_clock_off_by_more_than_the_detection_error_is_found(synthetic_contacts, delay_s):
    # each plate window is paired with the step that landed where it was loaded, whatever the time: a clock half a
    # second off is read as such overground (the plates' assignment to the feet by time had split such windows)
    contacts, plates = synthetic_contacts
    sync = plate_timing_offset(contacts, _delayed(plates, delay_s))
    assert sync["out_of_sync"] and sync["windows"] >= 2
    # the smaller edge offset of each window: the shift, less the detection's own error at one edge (the synthetic
    # trial's kinematic contacts end 50 ms after the plates' 20 N crossing, so a late clock reads up to 50 ms short)
    assert abs(sync["offset_s"] - delay_s) <= 0.06


def test_a_foot_partly_on_the_plate_moves_one_edge_and_no_offset(synthetic_contacts):
    # a heel-only step onto a plate ends the plate's window early: its end moves, its start does not
    contacts, plates = synthetic_contacts
    from gaitopt.signal import true_runs

    cut = []
    for p in plates:
        f = np.asarray(p.f_W, float).copy()
        for a, b in true_runs(np.nan_to_num(f[:, 2]) > 20.0):
            f[a + (b - a) // 3:b] = 0.0  # only the first third of every stance is on the plate
        cut.append(replace(p, f_W=f))
    sync = plate_timing_offset(contacts, cut)
    assert not sync["out_of_sync"] and abs(sync["offset_s"]) <= SYNC_TOLERANCE_S / 2


def test_a_plate_under_no_foot_is_counted(synthetic_contacts):
    contacts, plates = synthetic_contacts
    far = [replace(p, p_WCp=np.asarray(p.p_WCp) + np.array([0.0, 3.0, 0.0])) for p in plates]  # 3 m to the side
    sync = plate_timing_offset(contacts, far)
    assert sync["windows"] == 0 and sync["without_contact"] >= 2 and not sync["out_of_sync"]


def _shifted_grf(src, dst, shift_s):
    lines = src.read_text().splitlines()
    first = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader") + 2
    rows = ["\t".join([f"{float(r.split()[0]) + shift_s:.6f}"] + r.split()[1:]) for r in lines[first:] if r.strip()]
    dst.write_text("\n".join(lines[:first] + rows) + "\n")
    return dst


@pytest.mark.parametrize("shift_s", [0.0, 0.2])
def test_run_warns_of_plates_out_of_sync(shared, tmp_path, shift_s):
    # a GRF file 0.2 s late ran with exit 0: measured-GRF residuals 204 vs 37 N RMS, the plate mass 76.4 vs 73.2 kg
    from gaitopt.cli import main

    d = "opensim/gait2392_subject01/"
    grf = _shifted_grf(shared(d + "subject01_walk1_grf.mot"), tmp_path / "late_grf.mot", shift_s)
    out = tmp_path / "out"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["run", str(shared(d + "subject01_walk1.trc")), "--static", str(shared(d + "subject01_static.trc")),
                     "--forces", str(grf), "--outputs", "ik-id", "--out", str(out), "--quiet"]) == 0
    said = [str(w.message) for w in caught if "out of sync" in str(w.message)]
    timing = json.loads((out / "summary.json").read_text())["plate_timing"]
    if shift_s:
        assert timing["out_of_sync"] and timing["offset_s"] > 0.1
        assert len(said) == 1 and "subject mass taken from the plates" in said[0]
        assert "moving the force data's times by about -0." in said[0]
    else:
        assert not timing["out_of_sync"] and abs(timing["offset_s"]) < SYNC_TOLERANCE_S
        assert not said
