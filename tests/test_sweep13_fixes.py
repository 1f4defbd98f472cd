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


S01 = "opensim/gait2392_subject01/"


@pytest.mark.parametrize("ik", ["frame", "trajectory"])
def test_run_with_an_ik_setup_applies_its_coordinate_tasks(shared, tmp_path, ik):
    # subject01's setup holds subtalar and mtp at 0 (weight 1000); run --ik-setup took only the marker weights:
    # subtalar up to 17.5 deg from OpenSim's IK, mtp a constant 10.8 deg, knee moment 12.2 N·m off
    import numpy as np

    from gaitopt.io import read_storage

    out = tmp_path / "o"
    assert main(["run", str(shared(S01 + "subject01_walk1.trc")), "--model", str(shared(S01 + "subject01_simbody.osim")),
                 "--ik-setup", str(shared(S01 + "subject01_Setup_IK.xml")), "--ik", ik, "--grf", "estimated", "--outputs", "ik-id",
                 "--out", str(out), "--quiet"]) == 0
    got = read_storage(out / "ik.mot")
    for c in ("subtalar_angle_r", "subtalar_angle_l", "mtp_angle_r", "mtp_angle_l"):
        assert np.abs(got.data[:, got.labels.index(c)]).max() < 0.5, c  # degrees
    if ik == "frame":  # OpenSim's IK tool with the same tasks, low-passed as its ID tool does
        ref = read_storage(shared(S01 + "reference_opensim46/subject01_walk1_ik.mot"))
        inside = (got.times >= ref.times[0]) & (got.times <= ref.times[-1])
        for c in ("knee_angle_r", "hip_flexion_r", "ankle_angle_r"):
            d = got.data[inside, got.labels.index(c)] - np.interp(got.times[inside], ref.times, ref.data[:, ref.labels.index(c)])
            assert np.sqrt(np.mean(d ** 2)) < 0.5, c


def test_run_refuses_coordinate_tasks_from_a_file(shared, tmp_path, capsys):
    text = shared(S01 + "subject01_Setup_IK.xml").read_text()
    setup = tmp_path / "setup_from_file.xml"
    setup.write_text(text.replace("<value_type>default_value</value_type>", "<value_type>from_file</value_type>", 1))
    assert main(["run", str(shared(S01 + "subject01_walk1.trc")), "--model", str(shared(S01 + "subject01_simbody.osim")),
                 "--ik-setup", str(setup), "--outputs", "ik-id", "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "setup_from_file.xml: coordinate tasks subtalar_angle_r take their values from the setup's coordinate file" in err
    assert not (tmp_path / "o").exists()


def test_a_model_file_refuses_the_options_that_size_a_shipped_model(shared, tmp_path, capsys):
    # run --model subject_scaled_run.osim --mass 720 ran with exit 0 and outputs identical to those without --mass
    from gaitopt.batch import RunOptions
    from gaitopt.errors import InputFileError

    osim = str(shared(RUN + "Scale/subject_scaled_run.osim"))
    argv = ["run", str(shared(RUN + "ExpData/motion_capture_run.trc")), "--model", osim, "--mass", "720",
            "--outputs", "ik-id", "--out", str(tmp_path / "o")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "subject_scaled_run.osim: a model file is used as it is" in err and "mass" in err
    assert not (tmp_path / "o").exists()
    with pytest.raises(InputFileError, match=r"model file is used as it is .*mass_kg, height_m would not be used"):
        RunOptions(model=osim, mass_kg=80.0, height_m=1.8)
    RunOptions(model=osim)  # alone it is fine
    RunOptions(mass_kg=80.0, height_m=1.8)  # and so are sizes for the shipped model


@pytest.mark.parametrize("mass", ["140", "72"])
def test_a_mass_the_plates_contradict_is_warned(shared, tmp_path, mass):
    # --mass 140 for a 73 kg subject: measured-GRF residual 1091 N RMS, estimated vertical GRF 72-80 %BW off, no word
    out = tmp_path / "o"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["run", str(shared(S01 + "subject01_walk1.trc")), "--static", str(shared(S01 + "subject01_static.trc")),
                     "--forces", str(shared(S01 + "subject01_walk1_grf.mot")), "--mass", mass, "--outputs", "ik-id",
                     "--out", str(out), "--quiet"]) == 0
    said = [str(w.message) for w in caught if "force plates weigh the subject" in str(w.message)]
    assert json.loads((out / "summary.json").read_text())["model"]["mass_from_plates_kg"] == pytest.approx(73.1, abs=1.0)
    if mass == "140":
        assert len(said) == 1 and "73.1 kg, but the model's mass is 140.0 kg (given: --mass)" in said[0] and "kg, not lb" in said[0]
    else:
        assert not said


def _link(src, dst):
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.symlink_to(src)
    return dst


def test_subject_folders_of_the_same_name_stay_apart(shared, tmp_path):
    # S01/day1 and S02/day1 were one subject 'day1': S01's trial was calibrated on S02's static trial
    from gaitopt.batch import discover_trials

    w = "c3d/walking/"
    _link(shared(w + "gait-pig.c3d"), tmp_path / "S01" / "day1" / "walk01.c3d")
    _link(shared(w + "PiG_Motion3_FF.c3d"), tmp_path / "S02" / "day1" / "walk02.c3d")
    _link(shared(w + "PiG_Calibration-FlatFoot-One.c3d"), tmp_path / "S02" / "day1" / "PiG_Calibration.c3d")
    _link(shared(w + "Vicon_analysis.c3d"), tmp_path / "S03" / "walk03.c3d")
    specs = {s.name: s for s in discover_trials([tmp_path])}
    assert (specs["walk01"].subject, specs["walk02"].subject, specs["walk03"].subject) == ("S01_day1", "S02_day1", "S03")
    assert specs["walk01"].static is None and specs["walk02"].static.endswith("S02/day1/PiG_Calibration.c3d")


def test_a_c3d_flagged_static_is_static_whatever_the_pattern(shared, tmp_path):
    # --static PATTERN had switched off the C3D's own SUBJECTS:IS_STATIC flag
    import ezc3d

    from gaitopt.batch import _c3d_flags, discover_trials

    c = ezc3d.c3d(str(shared("c3d/walking/PiG_Calibration-FlatFoot-One.c3d")))
    c.add_parameter("SUBJECTS", "IS_STATIC", [1])  # the shared file says 0; a name the default rule does not flag
    (tmp_path / "s").mkdir()
    c.write(str(tmp_path / "s" / "Trial05.c3d"))
    assert _c3d_flags(tmp_path / "s" / "Trial05.c3d")["SUBJECTS:IS_STATIC"] == 1
    _link(shared("c3d/walking/gait-pig.c3d"), tmp_path / "s" / "Trial06.c3d")
    for pattern in (None, "*_st*"):
        (spec,) = discover_trials([tmp_path], static_pattern=pattern)
        assert spec.name == "Trial06" and spec.static.endswith("Trial05.c3d"), pattern


def test_batch_arguments_are_checked_before_any_worker_starts(shared, tmp_path):
    from gaitopt.batch import RunOptions, discover_trials, run_batch

    with pytest.raises(ValueError, match="group_by must be 'folder' or 'metadata'"):
        run_batch([tmp_path], tmp_path / "o", group_by="metdata")
    with pytest.raises(ValueError, match="workers must be a whole number >= 1"):
        run_batch([tmp_path], tmp_path / "o", workers=0)
    with pytest.raises(TypeError, match="options must be a RunOptions"):
        run_batch([tmp_path], tmp_path / "o", options=["grf"])
    for bad, match in (({"grf": "measurd"}, "RunOptions.grf must be one of"), ({"cutoff": "6"}, "RunOptions.cutoff must be"),
                       ({"mass_kg": 74000}, "RunOptions.mass_kg must be above 0 and at most 1000 kg"),
                       ({"ik": "frames"}, "RunOptions.ik must be one of")):
        with pytest.raises(ValueError, match=match):
            RunOptions(**bad)
        with pytest.raises(ValueError, match=match):
            run_batch([tmp_path], tmp_path / "o", options=bad)  # a dict of RunOptions fields is taken too
    assert not (tmp_path / "o").exists()
    # one folder given as a string is that folder, not its characters (the first, "/", was the whole file system)
    _link(shared("c3d/walking/gait-pig.c3d"), tmp_path / "one" / "walk.c3d")
    with pytest.raises(Exception) as e:
        run_batch(str(tmp_path / "one" / "missing"), tmp_path / "o")
    assert "missing: no such file or folder" in str(e.value)
    assert [s.name for s in discover_trials([tmp_path / "one"])] == ["walk"]


def test_a_link_to_no_file_is_warned(shared, tmp_path):
    from gaitopt.batch import discover_trials

    _link(shared("c3d/walking/gait-pig.c3d"), tmp_path / "s" / "walk.c3d")
    _link(tmp_path / "gone.c3d", tmp_path / "s" / "dangling.c3d")
    with pytest.warns(UserWarning, match=r"dangling\.c3d: symbolic link\(s\) to no file .*skipped"):
        specs = discover_trials([tmp_path])
    assert [s.name for s in specs] == ["walk"]


def test_pipeline_run_takes_trial_paths(shared):
    from gaitopt.pipeline import run

    res = run(str(shared("opensim/gait2392_subject01/subject01_walk1.trc")), static=shared("opensim/gait2392_subject01/subject01_static.trc"),
              grf="estimated", ik="frame", progress=False)
    assert res.kinematics.n_frames == 151 and res.calibration is not None and res.calibration.calibrated


@pytest.mark.parametrize("window", [("1.0", "2.0"), ("1.12", "1.20")])
def test_the_report_lists_the_runs_warnings_and_knows_measured_plates(shared, tmp_path, window):
    # --grf measured --forces: the report said "No force plates"; a run that warned and failed every residual limit was
    # headed "No warnings"
    import html
    import re

    out = tmp_path / "o"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["run", str(shared(RUN + "ExpData/motion_capture_run.trc")), "--model", str(shared(RUN + "Scale/subject_scaled_run.osim")),
                     "--forces", str(shared(RUN + "ExpData/grf_run.mot")), "--grf", "measured", "--time-range", *window,
                     "--no-replay", "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["warnings"]) <= {str(w.message) for w in caught}  # what the command printed, recorded
    page = (out / "report.html").read_text()
    head = re.sub(r"\s+", " ", page[page.index("<div class='warn'>"):page.index("</div>", page.index("<div class='warn'>"))])
    assert "No force plates" not in page and "No warnings" not in page
    if window == ("1.0", "2.0"):  # 1 s of running: residuals beyond the limits with the plates
        assert "exceed the Hicks et al. (2015) limits" in head
    else:  # 0.08 s of flight: shorter than one period of the cut-off, which the run warned of
        assert any("less than one period" in t for t in summary["warnings"])
    for text in summary["warnings"]:
        assert re.sub(r"\s+", " ", html.escape(text))[:80] in head


def test_id_names_a_setups_time_range_and_its_loads_file(shared, tmp_path):
    # the setup's <time_range> was called "--time-range", which the user had not given; a GRF file (even
    # grf_estimated.mot) was labelled "measured ... plates assigned to feet"
    setup = str(shared(S01 + "subject01_Setup_InverseDynamics.xml"))
    coords = str(shared(S01 + "reference_opensim46/subject01_walk1_ik.mot"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["id", "--setup", setup, "--coordinates", coords, "--out", str(tmp_path / "a")]) == 0
    said = [str(w.message) for w in caught if "reaches beyond" in str(w.message)]
    assert len(said) == 1 and said[0].startswith(f"the <time_range> of {setup} 0.4 1.6 s")
    assert main(["id", "--model", str(shared(S01 + "subject01_simbody.osim")), "--coordinates", coords,
                 "--grf", str(shared(S01 + "subject01_walk1_grf.mot")), "--lowpass", "6", "--out", str(tmp_path / "b")]) == 0
    (summary,) = (tmp_path / "b").glob("*_id_summary.json")
    assert json.loads(summary.read_text())["loads"] == "subject01_walk1_grf.mot (its force columns assigned to the feet)"


def test_convert_says_what_it_writes_for_a_pulling_plate(shared, tmp_path, capsys):
    # gait-pig-nz: "written as read", while every sample below 20 N is written as 0
    assert main(["convert", str(shared("c3d/edge/gait-pig-nz.c3d")), "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert "vertical force below -20 N" in err and "written as read" not in err
    assert "the GRF file has 0 wherever the vertical force is below 20 N" in err


def test_grf_columns_error_names_an_option_the_command_has(tmp_path):
    from gaitopt.errors import InputFileError
    from gaitopt.io import plates_from_storage

    bad = tmp_path / "bad_grf.mot"
    bad.write_text("bad\nversion=1\nnRows=2\nnColumns=3\ninDegrees=no\nendheader\ntime\tFx\tFy\n0\t1\t2\n0.01\t1\t2\n")
    with pytest.raises(InputFileError, match=r"rename the columns so, or with gaitopt id give the ExternalLoads \.xml"):
        plates_from_storage(bad)


def test_consistent_parameter_warnings_say_what_moved():
    # subject01 --segment-masses all: "moved far from the input kinematics (RMS change beyond 5 deg / 20 mm)" while the
    # coordinates changed by 4.3 deg and 1.9 mm at most, and segment factors at their 0.7 bound were not named
    from types import SimpleNamespace

    from gaitopt.reconstruct.consistent import _warn_far_from_kinematics

    S = SimpleNamespace(mass_prior_sd=0.02)
    info = {"coordinate_rms_change": {"knee_angle_r": 4.31, "pelvis_tx": 0.0019}, "coordinate_rms_change_units": {"knee_angle_r": "deg", "pelvis_tx": "m"}}
    params = {"estimated": True, "mass_scale": 0.935, "total_mass_kg": {"before": 72.6, "after": 72.68},
              "at_bound": ["segment factor calcn_r 0.700 (bound 1 ± 0.3)"]}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _warn_far_from_kinematics("t.trc", info, params, S)
    (w,) = [str(c.message) for c in caught]
    assert "moved far from the input kinematics" not in w
    assert "mass scale 0.935 (-3.2 prior sd; total mass 72.6 -> 72.7 kg)" in w and "segment factor calcn_r 0.700" in w
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _warn_far_from_kinematics("t.trc", info, {"estimated": True, "mass_scale": 1.01, "at_bound": []}, S)


def test_away_from_ends():
    import numpy as np

    from gaitopt.signal import away_from_ends

    t = np.arange(0.0, 1.0001, 0.01)
    keep = away_from_ends(t, 10.0)  # 0.05 s from each end
    assert not keep[:6].any() and not keep[-6:].any() and keep[6:-6].all()
    none = away_from_ends(t, None)
    assert not none[0] and not none[-1] and none[1:-1].all()


def test_residual_scores_leave_out_the_smoothers_end_frames(shared, tmp_path):
    # the running trial from 0.8 to 1.6 s starts and ends in flight: the end frames' pelvis force, 580 and 349 N where no
    # load acts, was the reported peak (trajectory IK's acceleration penalty makes the end accelerations zero)
    import numpy as np

    from gaitopt.io import read_storage

    out = tmp_path / "o"
    assert main(["run", str(shared(RUN + "ExpData/motion_capture_run.trc")), "--model", str(shared(RUN + "Scale/subject_scaled_run.osim")),
                 "--forces", str(shared(RUN + "ExpData/grf_run.mot")), "--grf", "both", "--time-range", "0.8", "1.6",
                 "--outputs", "ik-id", "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    fc = s["cutoff"]["cutoff_hz"]
    sto = read_storage(out / "id_estimated_grf.sto")
    F = np.linalg.norm(sto.data[:, [sto.labels.index(f"pelvis_t{a}_force") for a in "xyz"]], axis=1)
    edge = (sto.times - sto.times[0] <= 0.5 / fc) | (sto.times[-1] - sto.times <= 0.5 / fc)
    r = s["residuals"]["estimated"]
    assert r["frames_left_out_at_the_ends"] == int(edge.sum()) >= 2
    assert r["force_peak_n"] == pytest.approx(F[~edge].max(), rel=1e-6)
    assert F[edge].max() > 2 * r["force_peak_n"]  # what had been reported


def test_a_second_static_trial_is_named_as_unused(shared, tmp_path):
    from gaitopt.batch import discover_trials

    cal = shared("c3d/walking/PiG_Calibration-FlatFoot-One.c3d")
    _link(cal, tmp_path / "s" / "Static1.c3d")
    _link(cal, tmp_path / "s" / "Static_old.c3d")
    _link(shared("c3d/walking/PiG_Motion3_FF.c3d"), tmp_path / "s" / "walk.c3d")
    with pytest.warns(UserWarning, match=r"subject 's' has 2 static trials: Static1\.c3d .* Static_old\.c3d not used"):
        (spec,) = discover_trials([tmp_path])
    assert spec.static.endswith("Static1.c3d")


def test_a_marker_the_task_set_disables_is_not_called_one_the_model_lacks(shared, tmp_path):
    # the running trial's setup disables LUA1 (in the model): summary listed it among ignored_trial_markers, "markers the
    # model lacks"
    out = tmp_path / "o"
    assert main(["run", str(shared(RUN + "ExpData/motion_capture_run.trc")), "--model", str(shared(RUN + "Scale/subject_scaled_run.osim")),
                 "--ik-setup", str(shared(RUN + "IK/ik_setup_run.xml")), "--ik", "frame", "--grf", "estimated",
                 "--time-range", "1.0", "1.5", "--outputs", "ik-id", "--out", str(out), "--quiet"]) == 0
    ik = json.loads((out / "summary.json").read_text())["ik"]
    assert "LUA1" in ik["weighted_out_markers"] and "LUA1" not in ik["ignored_trial_markers"]
    assert not set(ik["weighted_out_markers"]) & set(ik["markers_used"])


def test_inspect_gives_the_time_span_and_no_axes_for_a_table_without_positions(shared, capsys):
    assert main(["inspect", str(shared(S01 + "reference_opensim46/subject01_walk1_id.sto"))]) == 0
    out = capsys.readouterr().out
    assert "0.396-1.596 s)" in out and "vertical axis" not in out
    assert main(["inspect", str(shared(S01 + "subject01_walk1_grf.mot"))]) == 0
    assert "vertical axis:   +y" in capsys.readouterr().out


def test_a_file_whose_markers_are_all_missing_says_so(shared, tmp_path, capsys):
    # giant.c3d: 29 labels, every sample missing, failed as "match no shipped marker set"
    assert main(["run", str(shared("c3d/edge/giant.c3d")), "--outputs", "ik-id", "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert not (tmp_path / "o").exists()
    err = capsys.readouterr().err
    assert "no marker has a position in any of its 355 frames" in err and "marker set" not in err


def test_reading_warnings_reach_the_summary_and_api_type_errors(shared, tmp_path):
    # 561xxa01: the reader's warnings (units inferred, labels renamed) were printed but left out of summary.json
    out = tmp_path / "o"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["run", str(shared("c3d/edge/561xxa01_anonym.C3D")), "--outputs", "ik-id", "--out", str(out), "--quiet"]) == 0
    said = json.loads((out / "summary.json").read_text())["warnings"]
    assert any("POINT:UNITS is missing" in t for t in said) and any("duplicate marker labels whose copies disagree" in t for t in said)
    assert len(said) == len(set(said)) and set(said) <= {str(w.message) for w in caught}
    from gaitopt.grf import estimate_grf
    from gaitopt.reconstruct import reconstruct

    with pytest.raises(TypeError, match=r"estimate_grf\(model, kin\): a gaitopt Model and Kinematics"):
        estimate_grf("kin", "model")
    with pytest.raises(TypeError, match=r"reconstruct\(measured=\.\.\.\): per-foot ContactLoads"):
        reconstruct(None, None, None, measured="plates")


def test_convert_in_any_frame_then_run_reads_the_plates_in_the_markers_frame(shared, tmp_path):
    # convert --frame world wrote a z-up TRC and GRF .mot; run detected the TRC's axis but read the GRF as y-up: every
    # plate's load was left out ("cross-talk"), the mass defaulted
    res = {}
    for frame in ("opensim", "world"):
        conv, out = tmp_path / f"c_{frame}", tmp_path / f"o_{frame}"
        assert main(["convert", str(shared("c3d/walking/PiG_Motion3_FF.c3d")), "--frame", frame, "--out", str(conv)]) == 0
        assert main(["run", str(conv / "PiG_Motion3_FF.trc"), "--forces", str(conv / "PiG_Motion3_FF_grf.mot"), "--ik", "frame",
                     "--outputs", "ik-id", "--out", str(out), "--quiet"]) == 0
        res[frame] = json.loads((out / "summary.json").read_text())
    for frame in res:
        assert res[frame]["residuals"]["measured"]["force_rms_n"] < 80.0, frame
    assert res["world"]["residuals"]["measured"]["force_rms_n"] == pytest.approx(res["opensim"]["residuals"]["measured"]["force_rms_n"], rel=1e-6)
    assert res["world"]["model"]["mass_kg"] == pytest.approx(res["opensim"]["model"]["mass_kg"], rel=1e-6)


def test_convert_says_how_to_keep_the_subjects_mass(shared, tmp_path, capsys):
    assert main(["convert", str(shared("c3d/walking/PiG_Motion3_FF.c3d")), "--out", str(tmp_path / "c")]) == 0
    assert "is not stored in a TRC: give gaitopt run --mass 74" in capsys.readouterr().out


@pytest.mark.parametrize("grf", ["both", "measured"])
def test_gait_cycles_have_kinetics_with_the_plates(shared, tmp_path, grf):
    # --grf measured gave no cycle kinetics at all (and `both` only the estimate's)
    out = tmp_path / "o"
    assert main(["run", str(shared(S01 + "subject01_walk1.trc")), "--static", str(shared(S01 + "subject01_static.trc")),
                 "--forces", str(shared(S01 + "subject01_walk1_grf.mot")), "--grf", grf, "--no-replay", "--out", str(out), "--quiet"]) == 0
    cyc = json.loads((out / "summary.json").read_text())["cycles"]
    assert "knee_angle_moment_measured" in cyc["variables"] and "plates' loads" in cyc["kinetics"]
    assert ("knee_angle_moment" in cyc["variables"]) == (grf == "both")
    svg = (out / "cycles_kinetics.svg").read_text()
    assert ("plates dashed" in svg) == (grf == "both") and ("strides on plates" in svg) == (grf == "measured")


def test_recording_warnings_passes_every_warning_on_and_records_the_data_ones():
    from gaitopt.errors import Finding, recording_warnings

    with warnings.catch_warnings(record=True) as outer:
        warnings.simplefilter("always")
        with pytest.raises(ValueError):
            with recording_warnings() as texts:
                warnings.warn("plate 1 pulls")
                warnings.warn(RuntimeWarning("Mean of empty slice"))
                warnings.warn(Finding("sole 130 mm", key="sole"))
                warnings.warn(Finding("sole 104 mm", key="sole"))
                raise ValueError("the run failed")  # the warnings still reach the caller: they may say why
    assert texts == ["plate 1 pulls", "sole 130 mm"]
    assert [str(w.message) for w in outer] == ["plate 1 pulls", "Mean of empty slice", "sole 130 mm", "sole 104 mm"]


def test_a_manual_coordinate_task_value_is_in_the_coordinates_units(shared, tmp_path):
    # OpenSim 4.6's IK tool holds subtalar_angle_r at 11.459 deg for manual_value 0.2 (radians); gaitopt had read 0.2 deg
    import numpy as np

    from gaitopt.io import read_storage

    text = shared(S01 + "subject01_Setup_IK.xml").read_text()
    i = text.index('<IKCoordinateTask name="subtalar_angle_r">')
    j = text.index("</IKCoordinateTask>", i)
    task = text[i:j].replace("<value_type>default_value</value_type>", "<value_type>manual_value</value_type>")
    task = task.replace("<value>0</value>", "<value>0.2</value>")
    assert "<value>0.2</value>" in task
    setup = tmp_path / "setup_manual.xml"
    setup.write_text(text[:i] + task + text[j:])
    assert main(["run", str(shared(S01 + "subject01_walk1.trc")), "--model", str(shared(S01 + "subject01_simbody.osim")),
                 "--ik-setup", str(setup), "--ik", "frame", "--grf", "estimated", "--outputs", "ik-id",
                 "--out", str(tmp_path / "o"), "--quiet"]) == 0
    ik = read_storage(tmp_path / "o" / "ik.mot")
    assert np.mean(ik.data[:, ik.labels.index("subtalar_angle_r")]) == pytest.approx(np.degrees(0.2), abs=0.5)


def test_a_window_too_short_for_contact_detection_is_warned(shared, tmp_path, capsys):
    # subject01 from 1.5 to 1.8 s: an all-zero estimated GRF (593.8 N residual) with exit 0, "no plate loaded by this foot"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["run", str(shared(S01 + "subject01_walk1.trc")), "--static", str(shared(S01 + "subject01_static.trc")),
                     "--forces", str(shared(S01 + "subject01_walk1_grf.mot")), "--mass", "72", "--time-range", "1.5", "1.8",
                     "--outputs", "ik-id", "--out", str(tmp_path / "o"), "--quiet"]) == 0
    said = [str(w.message) for w in caught if "no foot is in contact with the floor in any frame" in str(w.message)]
    assert len(said) == 1 and "analyse at least a stride" in said[0]
    assert "r undefined (the estimate is constant)" in capsys.readouterr().out


def test_the_gait_analysis_findings_and_a_model_files_mass_reach_the_summary(shared, tmp_path):
    # the running trial with its .osim: the sole-point warning came from the gait events' contact detection, after the run,
    # and was missing from summary.json; the .osim's mass was missing too (the report said "Subject unknown")
    out = tmp_path / "o"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["run", str(shared(RUN + "ExpData/motion_capture_run.trc")), "--model", str(shared(RUN + "Scale/subject_scaled_run.osim")),
                     "--forces", str(shared(RUN + "ExpData/grf_run.mot")), "--ik-setup", str(shared(RUN + "IK/ik_setup_run.xml")),
                     "--time-range", "1.0", "3.0", "--no-replay", "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    shown = {str(w.message) for w in caught}
    assert s["warnings"] and set(s["warnings"]) <= shown and "_warning_keys" not in s
    assert any("sole points" in t for t in shown) == any("sole points" in t for t in s["warnings"])
    assert s["model"]["mass_kg"] == pytest.approx(72.84, abs=0.01)
    assert "Subject</b> unknown" not in (out / "report.html").read_text()


def test_plates_out_of_sync_are_left_out_of_the_gait_cycles(shared, tmp_path):
    # subject01's GRF 0.2 s late: the cycles' knee moment with the plates peaked at 2.09 N·m/kg (0.52 in sync)
    from test_plate_sync import _shifted_grf

    out = tmp_path / "o"
    grf = _shifted_grf(shared(S01 + "subject01_walk1_grf.mot"), tmp_path / "late_grf.mot", 0.2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["run", str(shared(S01 + "subject01_walk1.trc")), "--static", str(shared(S01 + "subject01_static.trc")),
                     "--forces", str(grf), "--no-replay", "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["plate_timing"]["out_of_sync"]
    assert not [v for v in s["cycles"]["variables"] if v.endswith("_measured") or v.startswith("grf_measured")]
    assert any("the gait events and cycles leave the plates out" in str(w.message) for w in caught)


def test_the_summary_printer_says_when_only_end_frames_were_there(capsys):
    from gaitopt.cli._run import _print_summary

    _print_summary({"n_frames": 11, "marker_rms_m": 0.01, "marker_max_m": 0.02,
                    "residuals": {"estimated": {"n_frames": 0, "force_rms_n": None, "frames_left_out_at_the_ends": 11}}})
    assert "11 frames near the trial's ends are left out" in capsys.readouterr().out


def test_a_trial_that_fails_on_a_rerun_leaves_no_outputs_of_the_earlier_run(shared, tmp_path):
    # a trial re-run by --resume after its input changed, and failing, kept the earlier run's folder: old results for new inputs
    import shutil

    from gaitopt.batch import RunOptions, run_batch

    study = tmp_path / "study" / "s1"
    study.mkdir(parents=True)
    shutil.copy(shared(S01 + "subject01_walk1.trc"), study / "walk.trc")
    opts = RunOptions(grf="estimated", outputs="ik-id", ik="frame")
    first = run_batch([tmp_path / "study"], tmp_path / "out", options=opts, workers=1, progress=False)
    assert [o.status for o in first.outcomes] == ["ok"] and (tmp_path / "out" / "s1" / "walk" / "summary.json").is_file()
    (study / "walk.trc").write_text("not a TRC\n")
    again = run_batch([tmp_path / "study"], tmp_path / "out", options=opts, workers=1, progress=False, resume=True)
    assert [o.status for o in again.outcomes] == ["failed"]
    assert not (tmp_path / "out" / "s1" / "walk").exists()


def test_a_batch_trials_summary_holds_the_warnings_of_its_row(shared, tmp_path):
    # PiG_Motion3_FF in a batch: summary.json had warnings [] while its batch.csv row carried the calibration's
    from gaitopt.batch import RunOptions, read_batch_csv, run_batch

    _link(shared("c3d/walking/PiG_Motion3_FF.c3d"), tmp_path / "study" / "s" / "walk.c3d")
    _link(shared("c3d/walking/PiG_Calibration-FlatFoot-One.c3d"), tmp_path / "study" / "s" / "PiG_Calibration.c3d")
    res = run_batch([tmp_path / "study"], tmp_path / "out", options=RunOptions(outputs="ik-id", ik="frame"), workers=1, progress=False)
    (row,) = read_batch_csv(tmp_path / "out" / "batch.csv")
    assert [o.status for o in res.outcomes] == ["ok"] and row["warnings"]
    said = json.loads((tmp_path / "out" / "s" / "walk" / "summary.json").read_text())["warnings"]
    assert said and all(any(t.startswith(w[:40]) or w.startswith(t[:40]) for t in said) for w in row["warnings"].split(" | "))


def test_merge_warnings_keeps_each_finding_once_in_order():
    from gaitopt.errors import Finding, merge_warnings, warning_texts

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warnings.warn(Finding("sole 130 mm", key="sole"))
        warnings.warn(RuntimeWarning("Mean of empty slice"))
    later = warning_texts(caught)
    assert later == ["sole 130 mm"] and later.keys == ["sole"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warnings.warn(Finding("sole 104 mm", key="sole"))  # the same finding, other numbers
    merged = merge_warnings(["units inferred"], later, warning_texts(caught), ["units inferred", "plate 1 pulls"])
    assert merged == ["units inferred", "sole 130 mm", "plate 1 pulls"]
