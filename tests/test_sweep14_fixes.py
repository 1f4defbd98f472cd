"""Fixes from the session-14 sweeps (invariance, degraded data, vendor files against synthetic truth): each test failed
before its fix."""

from __future__ import annotations

import warnings

import numpy as np

S01 = "opensim/gait2392_subject01/"


def test_a_cut_trial_gets_no_plate_samples_from_outside_its_range(shared):
    # gaitopt run --time-range 0.5 2.0 --forces FILE: the plates kept the file's whole span, and the gait analysis took
    # plate events at 0.465 and 2.017 s from outside the processed range (a step length and width the cut file lacks)
    from gaitopt.io import read_trial, trial_with_storage_plates

    trial = read_trial(shared(S01 + "subject01_walk1.trc")).window(0.5, 2.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cut = trial_with_storage_plates(trial, shared(S01 + "subject01_walk1_grf.mot"))
    t0, t1 = trial.times[0], trial.times[-1]
    assert len(cut.forceplates) == 2
    for fp in cut.forceplates:
        assert fp.times[0] >= t0 - 1e-9 and fp.times[-1] <= t1 + 1e-9 and len(fp.times) > 100
        assert all(t0 - 1e-9 <= a and b <= t1 + 1e-9 for a, b in fp.contact_intervals())
        assert len(fp.f_W_resampled) == len(trial.times)
