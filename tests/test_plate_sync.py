"""Plates and markers out of sync: the plates' loading against the feet's contact from the markers
(:func:`gaitopt.grf.plate_timing_offset`), and the warning and summary entry of ``gaitopt run``."""

from __future__ import annotations

import json
import warnings
from dataclasses import replace

import numpy as np
import pytest

from gaitopt.grf import assign_plates_to_feet, detect_contacts, plate_timing_offset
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
        meas = assign_plates_to_feet(s.trial, m, s.kinematics.q, times=s.kinematics.times)
    return contacts, meas


def _delayed(meas, frames: int):
    """The measured loads ``frames`` frames later (earlier when negative), unloaded where nothing comes in."""
    f = np.roll(meas.f_W, frames, axis=0)
    if frames > 0:
        f[:frames] = 0.0
    elif frames < 0:
        f[frames:] = 0.0
    return replace(meas, f_W=f)


def test_synchronised_plates_are_within_the_detection_error(synthetic_contacts):
    contacts, meas = synthetic_contacts
    sync = plate_timing_offset(contacts, meas)
    assert sync is not None and sync["windows"] >= 2
    assert abs(sync["offset_s"]) <= SYNC_TOLERANCE_S / 2
    assert not sync["out_of_sync"] and sync["without_contact"] == 0


@pytest.mark.parametrize("delay_s", [0.15, -0.15, 0.3])
def test_a_plate_clock_off_by_more_than_the_detection_error_is_found(synthetic_contacts, delay_s):
    contacts, meas = synthetic_contacts
    dt = float(np.median(np.diff(meas.times)))
    k = int(round(delay_s / dt))
    sync = plate_timing_offset(contacts, _delayed(meas, k))
    assert sync["out_of_sync"] and sync["windows"] >= 4
    # the smaller edge offset of each window: the shift, less the detection's own error at one edge (here the
    # kinematic contacts end 50 ms after the plates' 20 N crossing, so a late clock reads 50 ms short)
    assert abs(sync["offset_s"] - k * dt) <= 0.06


def test_a_foot_partly_on_the_plate_moves_one_edge_and_no_offset(synthetic_contacts):
    # a heel-only step onto a plate ends the plate's window early: its end moves, its start does not
    contacts, meas = synthetic_contacts
    from gaitopt.signal import true_runs

    f = meas.f_W.copy()
    for j in range(len(meas.sides)):
        for a, b in true_runs(f[:, j, 2] > 20.0):
            f[a + (b - a) // 3:b, j] = 0.0  # only the first third of every stance is on the plate
    sync = plate_timing_offset(contacts, replace(meas, f_W=f))
    assert not sync["out_of_sync"] and abs(sync["offset_s"]) <= SYNC_TOLERANCE_S / 2


def test_plate_timing_needs_the_same_frames(synthetic_contacts):
    contacts, meas = synthetic_contacts
    with pytest.raises(ValueError, match="same frames"):
        plate_timing_offset(contacts, replace(meas, times=meas.times + 0.5))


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
