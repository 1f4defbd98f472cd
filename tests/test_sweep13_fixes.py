"""Fixes from the session-13 user sweep (running, consistent, OpenSim models): each test failed before its fix."""

from __future__ import annotations

import json
import warnings

import pytest

from gaitopt.cli import main

RUN = "opensim/rajagopal_running/"


def test_consistent_on_a_window_with_no_scored_frame_prints_its_summary(shared, tmp_path, capsys):
    # a 0.08 s flight window with --consistent: KeyError 'force_rms_n' in the summary printer, after the folder was written
    out = tmp_path / "flight"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["run", str(shared(RUN + "ExpData/motion_capture_run.trc")), "--model", str(shared(RUN + "Scale/subject_scaled_run.osim")),
                     "--forces", str(shared(RUN + "ExpData/grf_run.mot")), "--grf", "measured", "--time-range", "1.12", "1.20",
                     "--consistent", "--no-replay", "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "consistent: residuals: none: no frame qualifies" in printed
    assert json.loads((out / "summary.json").read_text())["consistent"]["residuals"]["after"]["n_frames"] == 0
    # and the window is shorter than one period of the 6 Hz cut-off: its free fall cannot be followed
    said = [str(w.message) for w in caught if "less than one period of the kinematics cut-off" in str(w.message)]
    assert len(said) == 1 and "0.080 s" in said[0] and "--cutoff none" in said[0]


def test_a_window_of_a_cutoff_period_or_more_is_not_warned():
    import numpy as np

    from gaitopt.pipeline import check_window_for_cutoff

    class T:  # the two fields the check reads
        times = np.linspace(0.0, 0.2, 25)
        provenance = None

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_window_for_cutoff(T, 6.0) is False  # 0.2 s >= 1/6 s
        assert check_window_for_cutoff(T, None) is False
    with pytest.warns(UserWarning, match=r"spans 0\.200 s, less than one period .*4 Hz: 0\.250 s"):
        assert check_window_for_cutoff(T, 4.0) is True
