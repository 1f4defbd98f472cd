"""What a user-style sweep of the command line over the shared files found (session 12), each fixed and kept fixed."""

from __future__ import annotations

import json
import os
import stat
import warnings

import pytest

from _cli import the_error_line, warnings_shown
from gaitopt.cli import check_time_range, main
from gaitopt.cli._run import _print_summary


def test_summary_without_a_scorable_frame_prints_instead_of_crashing(capsys):
    # a --time-range where no foot stands wholly on a plate: the measured residuals have no frame (None), which the
    # summary printer formatted as numbers (a TypeError after every file had been written, exit 1)
    none = {"n_frames": 0, "force_rms_n": None, "force_peak_n": None, "moment_rms_nm": None, "moment_peak_nm": None}
    s = {"n_frames": 10, "marker_rms_m": 0.004, "marker_max_m": 0.01, "timings_s": {"total": 1.0},
         "residuals": {"estimated": {"n_frames": 10, "force_rms_n": 20.0, "force_peak_n": 40.0, "moment_rms_nm": 2.0, "moment_peak_nm": 4.0},
                       "measured": {**none, "frames": "frames where every foot in contact is on a plate"}}}
    _print_summary(s)
    out = capsys.readouterr().out
    assert "residuals (estimated GRF): force RMS 20.0 N" in out
    assert "residuals (measured GRF): none" in out and "every foot in contact is on a plate" in out


def test_a_one_frame_file_is_named_a_static_trial(shared, tmp_path, capsys):
    static = str(shared("c3d/walking/PiG_Calibration-FlatFoot-One.c3d"))
    assert main(["run", static, "--out", str(tmp_path / "a")]) == 2
    the_error_line(capsys.readouterr().err, "1 frame", "static", "--static")
    assert not (tmp_path / "a").exists()
    assert main(["ik", static, "--trajectory", "--out", str(tmp_path / "b")]) == 2
    the_error_line(capsys.readouterr().err, "1 frame", "trajectory IK needs at least 3")


def test_too_short_a_time_range_for_frame_ik_is_one_line(shared, tmp_path, capsys):
    c3d = str(shared("c3d/walking/PiG_Motion3_FF.c3d"))  # 100 Hz: 8.00-8.02 s holds 3 frames
    assert main(["run", c3d, "--time-range", "8", "8.02", "--ik", "frame", "--out", str(tmp_path / "a")]) == 2
    the_error_line(capsys.readouterr().err, "3 frames", "at least 4", "--time-range")
    assert not (tmp_path / "a").exists()


def test_a_time_range_reaching_beyond_the_trial_is_warned_with_the_range_used():
    times = [7.24, 8.0, 9.0, 10.16]
    with pytest.warns(UserWarning, match=r"reaches beyond T\.c3d.*7\.240-10\.160 s: using 7\.240-8\.000 s"):
        check_time_range((6.0, 8.0), times, what="T.c3d")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_time_range((7.5, 9.0), times, what="T.c3d")  # inside: silent
    with pytest.raises(Exception, match="outside T.c3d"):
        check_time_range((1.0, 2.0), times, what="T.c3d")


def test_plates_too_brief_to_weigh_the_subject_are_said_so(shared, tmp_path):
    # gait-pig-nz.c3d: no subject mass, and the plates carry the whole body 0.37 s (mass_from_plates needs 0.5 s): the
    # default mass was used without a word on stderr and the report said "there are no plates"; also, with
    # --no-replay the report linked to a replay.html that was not written, and the output folder was private (0700)
    out = tmp_path / "nz"
    with pytest.warns(UserWarning, match="no subject mass and the force plates carry the whole body in only .*--mass"):
        assert main(["run", str(shared("c3d/edge/gait-pig-nz.c3d")), "--no-replay", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["model"]["mass_unknown"] and summary["model"]["mass_plates_frames"] > 0
    report = (out / "report.html").read_text()
    assert "there are no plates" not in report and "too few frames to weigh it" in report
    assert not (out / "replay.html").exists() and "replay.html" not in report
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o777 & ~umask


def test_a_capped_cutoff_says_so(shared):
    # std_walking2_markers.trc is sampled at 25 Hz: 8 x its 1.035 Hz stride (8.28 Hz) is above a quarter of the rate, so
    # 6.25 Hz is used, while the method said "8 x the stride frequency" alone
    from gaitopt.io import read_trial
    from gaitopt.pipeline import choose_cutoff

    trial = read_trial(shared("c3d/walking/std_walking2_markers.trc"))
    fc, info = choose_cutoff(trial, "auto")
    assert fc == pytest.approx(0.25 * trial.rate_hz) and info["capped_at_quarter_rate"]
    assert "capped at a quarter of the 25 Hz marker rate" in info["method"]


def test_batch_out_naming_a_file_and_colliding_trial_folders_are_one_line(shared, tmp_path, capsys):
    c3d = shared("c3d/walking/pc_real.c3d")
    study = tmp_path / "study"
    (study / "a").mkdir(parents=True)
    (study / "a" / "w x.c3d").symlink_to(c3d)
    (study / "a" / "w_x.c3d").symlink_to(c3d)
    assert main(["batch", str(study), "--out", str(tmp_path / "o")]) == 2
    the_error_line(capsys.readouterr().err, "w x.c3d", "w_x.c3d", "'a/w_x'", "rename")
    assert not (tmp_path / "o").exists()
    (study / "a" / "w_x.c3d").unlink()
    (tmp_path / "file.txt").write_text("keep")
    assert main(["batch", str(study), "--out", str(tmp_path / "file.txt")]) == 2
    the_error_line(capsys.readouterr().err, "file.txt", "not a folder", "--out")
    assert (tmp_path / "file.txt").read_text() == "keep"


def test_subject_folders_keep_letters_of_any_script():
    from gaitopt.batch import _safe_name

    # "s ü" and "s ä" were both "s": two subjects' trials in one folder name, refused as a collision
    assert _safe_name("s ü") == "s_ü" and _safe_name("s ä") == "s_ä"
    assert _safe_name("../x y") == "x_y" and _safe_name("  ") == "subject"


def test_a_finding_reached_with_different_numbers_is_shown_once_and_warnings_name_the_file(monkeypatch):
    # Eb015pi.c3d: the sole-point warning came three times, its heights measured from the floor of three detections
    # (the estimate's, the plates', the events' marker-based soles); some warnings named no file
    import gaitopt.cli as cli
    from gaitopt.errors import Finding

    def stages(args):
        warnings.warn(Finding("sole points resting ... foot l: heel 130 mm", key="sole points above"), stacklevel=1)
        warnings.warn(Finding("sole points resting ... foot l: heel 104 mm", key="sole points above"), stacklevel=2)
        warnings.warn("trajectory IK stopped after 30 iterations", stacklevel=1)
        return 0

    texts = warnings_shown(monkeypatch, ["inspect", "walk.c3d"], stages)
    assert texts == ["sole points resting ... foot l: heel 130 mm", "trajectory IK stopped after 30 iterations"]
    fmt = cli._one_line_warning_for("data/walk.c3d")
    assert fmt("trajectory IK stopped", UserWarning, "f", 1) == "gaitopt: warning: data/walk.c3d: trajectory IK stopped\n"
    assert fmt("walk.c3d: plate 1 pulls", UserWarning, "f", 1) == "gaitopt: warning: walk.c3d: plate 1 pulls\n"
    assert cli._one_line_warning_for(None)("no file", UserWarning, "f", 1) == "gaitopt: warning: no file\n"


def test_convert_warns_on_stderr(shared, tmp_path, capsys):
    # evart.c3d: its plates cannot be extracted (a warning), which convert printed on stdout among the written files
    assert main(["convert", str(shared("c3d/edge/evart.c3d")), "--out", str(tmp_path / "o")]) == 0
    cap = capsys.readouterr()
    assert "warning" not in cap.out and "gaitopt: warning:" in cap.err


def test_version_and_id_measured_with_a_trc_trial(shared, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.startswith("gaitopt ")
    s01 = "opensim/gait2392_subject01/"
    argv = ["id", "--model", str(shared(s01 + "subject01_simbody.osim")), "--coordinates",
            str(shared(s01 + "reference_opensim46/subject01_walk1_ik.mot")), "--grf", "measured",
            "--trial", str(shared(s01 + "subject01_walk1.trc")), "--out", str(tmp_path / "o")]
    assert main(argv) == 2  # was: "not a C3D file (header key byte is 0x61, expected 0x50)"
    the_error_line(capsys.readouterr().err, "--trial", ".trc", "--grf FILE.mot")


def test_segment_masses_are_checked_right_after_the_model(shared):
    # a mistyped body (or segment masses without plates) was refused only after IK, the GRF and the inverse dynamics
    from gaitopt.errors import MissingDataError, ModelError
    from gaitopt.io import read_trial
    from gaitopt.pipeline import run

    trial = read_trial(shared("c3d/walking/gait-pig.c3d"))
    stages = []
    with pytest.raises(ModelError, match="nonsense are not bodies"):
        run(trial, consistent=True, consistent_options={"segment_masses": ["femur_r", "nonsense"]}, progress=False, on_stage=stages.append)
    assert stages == ["model"]
    stages.clear()
    with pytest.raises(MissingDataError, match="needs measured loads"):
        run(trial, grf="estimated", consistent=True, consistent_options={"segment_masses": "all"}, progress=False, on_stage=stages.append)
    assert stages == ["model"]


def test_convert_names_a_plate_that_pulls(shared, tmp_path, capsys):
    # gait-pig-nz.c3d: plates 1 and 3 read down to -100 / -72 N (cross-talk), which run leaves out with a warning and
    # convert wrote without a word
    assert main(["convert", str(shared("c3d/edge/gait-pig-nz.c3d")), "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert "force plate 1: vertical force below" in err and "force plate 3: vertical force below" in err
    assert "force plate 2: vertical force below" not in err


def test_results_write_never_replaces_a_users_file_or_folder(tmp_path):
    # the library call replaced a folder of other files whole, and an existing file with a folder; the CLI refused both
    from _synthetic_results import synthetic_results
    from gaitopt.errors import InputFileError

    _, _, res = synthetic_results(source="synthetic_walk.c3d")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("x")
    (tmp_path / "f.json").write_text("{}")
    with pytest.raises(InputFileError, match="other files in it"):
        res.write(mine, plots=False, replay=False)
    with pytest.raises(InputFileError, match="existing file"):
        res.write(tmp_path / "f.json", plots=False, replay=False)
    assert (mine / "notes.txt").read_text() == "x" and (tmp_path / "f.json").read_text() == "{}"
    out = res.write(tmp_path / "out", plots=False, replay=False)
    assert res.write(out, plots=False, replay=False) == out  # an earlier gaitopt output is replaced


def test_marker_weights_must_be_finite_and_not_negative(shared, tmp_path, capsys):
    # a NaN weight reached Drake (SetPositions: condition 'AllFinite(q)' failed: the process aborted); a negative one
    # dropped the marker silently; an IK task set with one said "none of the markers weighted (LASI) is in the trial"
    from gaitopt.errors import InputFileError, MissingDataError
    from gaitopt.io import read_trial
    from gaitopt.kinematics.ik import IKProblem
    from gaitopt.model import load_model

    trial = read_trial(shared("c3d/walking/PiG_Motion3_FF.c3d"))
    model = load_model("humanoid")
    for bad in (float("nan"), -5.0, float("inf")):
        with pytest.raises(InputFileError, match="marker weight of LASI"):
            IKProblem(model, trial.marker_names, marker_weights={"LASI": bad, "RASI": 1.0})
    with pytest.raises(MissingDataError, match="Weighted but not found: LASI_typo"):
        IKProblem(model, trial.marker_names, marker_weights={"LASI_typo": 1.0})
    setup = shared("opensim/gait2392_subject01/subject01_Setup_IK.xml").read_text()
    i = setup.index("<weight>", setup.index("<IKMarkerTask"))
    bad_setup = tmp_path / "Setup_IK.xml"
    bad_setup.write_text(setup[:i] + "<weight>-5</weight>" + setup[setup.index("</weight>", i) + len("</weight>"):])
    from gaitopt.io import read_ik_setup

    with pytest.raises(InputFileError, match="has weight -5"):
        read_ik_setup(bad_setup)


def _ik_mot_variant(shared, tmp_path, name, edit):
    """subject01's reference IK .mot with its header or rows changed by ``edit(header_lines, rows) -> (header, rows)``."""
    lines = shared("opensim/gait2392_subject01/reference_opensim46/subject01_walk1_ik.mot").read_text().splitlines()
    end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader")
    head, rows = edit(lines[:end + 2], lines[end + 2:])
    p = tmp_path / name
    p.write_text("\n".join(head + rows) + "\n")
    return p


def test_coordinate_files_that_go_wrong_are_named(shared, tmp_path, capsys):
    # a repeated time row, two rows, or degrees without inDegrees=yes gave tracebacks or an all-zero GRF with exit 0
    osim = str(shared("opensim/gait2392_subject01/subject01_simbody.osim"))
    cases = {
        "dup.mot": (lambda h, r: (h, r[:50] + [r[50]] + r[50:]), ["does not increase at data row", "repeated"]),
        "two.mot": (lambda h, r: (h, r[:2]), ["2 row(s)", "at least 4"]),
        "deg.mot": (lambda h, r: ([ln.replace("inDegrees=yes", "inDegrees=no") for ln in h], r), ["look like degrees", "inDegrees=yes"]),
    }
    for name, (edit, words) in cases.items():
        f = _ik_mot_variant(shared, tmp_path, name, edit)
        for cmd in (["grf", "--model", osim, "--coordinates", str(f), "--out", str(tmp_path / f"g_{name}")],
                    ["id", "--model", osim, "--coordinates", str(f), "--grf", "estimated", "--out", str(tmp_path / f"i_{name}")]):
            assert main(cmd) == 2, (name, cmd[0])
            the_error_line(capsys.readouterr().err, name, *words)


def test_grf_says_when_no_foot_ever_touches_the_floor(shared, tmp_path):
    # gait2392's normal.mot has no pelvis translation: the feet never reach the floor and the GRF written is all zero
    osim = str(shared("opensim/gait2392_subject01/subject01_simbody.osim"))
    mot = str(shared("opensim/gait2392_motions/normal.mot"))
    with pytest.warns(UserWarning, match="no foot is in contact with the floor in any frame"):
        assert main(["grf", "--model", osim, "--coordinates", mot, "--out", str(tmp_path / "g")]) == 0


def test_run_checks_its_modes_and_consistent_options_first():
    # ik="bogus" ran frame IK silently; an unknown consistent option raised TypeError after IK, the GRF and ID
    from gaitopt.pipeline import run
    from gaitopt.synthetic import make_walking_trial

    trial = make_walking_trial().trial
    stages = []
    with pytest.raises(ValueError, match="ik must be"):
        run(trial, ik="bogus", progress=False, on_stage=stages.append)
    with pytest.raises(ValueError, match="no_such_option not options of gaitopt.reconstruct.reconstruct"):
        run(trial, consistent=True, consistent_options={"no_such_option": 1}, progress=False, on_stage=stages.append)
    assert stages == []


def test_id_refuses_external_loads_that_its_grf_mode_would_ignore(shared, tmp_path, capsys):
    # --grf estimated --external-loads X.xml used the XML's measured loads, and said "loads: ExternalLoads"
    s01 = "opensim/gait2392_subject01/"
    argv = ["id", "--model", str(shared(s01 + "subject01_simbody.osim")), "--coordinates",
            str(shared(s01 + "reference_opensim46/subject01_walk1_ik.mot")), "--grf", "estimated",
            "--external-loads", str(shared(s01 + "subject01_walk1_grf.xml")), "--out", str(tmp_path / "o")]
    assert main(argv) == 2
    the_error_line(capsys.readouterr().err, "--external-loads", "--grf estimated")
    assert not (tmp_path / "o").exists()


def test_ik_with_an_osim_refuses_calibration_options(shared, tmp_path, capsys):
    # --static / --height with an .osim model gave output identical to running without them
    s01 = "opensim/gait2392_subject01/"
    argv = ["ik", str(shared(s01 + "subject01_walk1.trc")), "--model", str(shared(s01 + "subject01_simbody.osim")),
            "--static", str(shared(s01 + "subject01_static.trc")), "--height", "1.8", "--out", str(tmp_path / "o")]
    assert main(argv) == 2
    the_error_line(capsys.readouterr().err, ".osim model is used as it is", "--static", "--height")


def test_an_interrupted_batch_writes_up_what_it_finished(tmp_path, monkeypatch):
    # Ctrl-C on a batch wrote no batch.csv or index.html, though some trials had finished
    import gaitopt.batch as B
    from gaitopt.synthetic import make_walking_trial
    from gaitopt.io import write_trc

    study = tmp_path / "study" / "s1"
    study.mkdir(parents=True)
    tr = make_walking_trial().trial
    for k in range(2):
        write_trc(study / f"walk{k}.trc", tr.times, tr.marker_names, tr.p_WM, units="m", rate_hz=tr.rate_hz)

    def drive(jobs, run_job, executor_now, recreate, capacity, blas_threads, on_job, env_ctx):
        on_job(jobs[0], None, "stand-in for a finished trial")  # one trial's outcome is in, then Ctrl-C
        raise KeyboardInterrupt

    monkeypatch.setattr(B, "_drive", drive)
    with pytest.raises(KeyboardInterrupt):
        B.run_batch([str(tmp_path / "study")], tmp_path / "out", workers=1, progress=False)
    rows = (tmp_path / "out" / "batch.csv").read_text().splitlines()
    assert len(rows) == 3 and sum("interrupted before it finished" in r for r in rows) == 1
    assert (tmp_path / "out" / "index.html").exists()


def test_id_warns_when_a_foot_load_lies_under_the_other_foot(shared, tmp_path, capsys):
    # left and right GRF columns swapped under an ExternalLoads file: the right knee moment 247 N·m off, nothing said
    s01 = shared("opensim/gait2392_subject01")
    lines = (s01 / "subject01_walk1_grf.mot").read_text().splitlines()
    end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader") + 1
    head = lines[end].split("\t")
    swapped = ["\t".join(h[2:] if h.startswith("1_") else ("1_" + h if h.startswith("ground_") else h) for h in head)]
    f = tmp_path / "swapped_grf.mot"
    f.write_text("\n".join(lines[:end] + swapped + lines[end + 1:]) + "\n")
    argv = ["id", "--model", str(s01 / "subject01_simbody.osim"), "--coordinates", str(s01 / "reference_opensim46/subject01_walk1_ik.mot"),
            "--external-loads", str(s01 / "subject01_walk1_grf.xml")]
    assert main(argv + ["--out", str(tmp_path / "a")]) == 0
    assert "nearer the" not in capsys.readouterr().err  # the file as shipped: no warning
    assert main(argv + ["--grf", str(f), "--out", str(tmp_path / "b")]) == 0
    err = capsys.readouterr().err
    assert "calcn_r lies nearer the l foot" in err and "calcn_l lies nearer the r foot" in err and "swapped" in err


def test_summary_names_the_markers_the_fit_could_not_use(shared):
    # a renamed marker (R.Heel -> R.Hee1) was dropped without a mention in the warnings or summary.json
    import dataclasses

    from gaitopt.io import read_trial
    from gaitopt.kinematics import run_info, solve_ik
    from gaitopt.model import load_model

    s01 = shared("opensim/gait2392_subject01")
    trial = read_trial(s01 / "subject01_walk1.trc")
    names = tuple("R.Hee1" if n == "R.Heel" else n for n in trial.marker_names)
    trial = dataclasses.replace(trial, marker_names=names)
    model = load_model(s01 / "subject01_simbody.osim")
    info = run_info(solve_ik(model, trial, time_range=(1.0, 1.1), progress=None))
    assert "R.Heel" in info["unused_model_markers"] and "R.Hee1" in info["ignored_trial_markers"]
    assert "R.Heel" not in info["markers_used"] and "L.Heel" in info["markers_used"]


def test_a_floor_far_above_the_feet_is_warned(shared, tmp_path):
    # grf --floor-height 0.5 (0.47 m above the resting soles) was accepted without a word, the CoP written at 0.5 m
    s01 = shared("opensim/gait2392_subject01")
    argv = ["grf", "--model", str(s01 / "subject01_simbody.osim"), "--coordinates", str(s01 / "reference_opensim46/subject01_walk1_ik.mot")]
    with pytest.warns(UserWarning, match=r"the floor \(given: z = 0\.500 m\) is 0\.4\d m above the feet"):
        assert main(argv + ["--floor-height", "0.5", "--out", str(tmp_path / "a")]) == 0
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        assert main(argv + ["--out", str(tmp_path / "b")]) == 0
    assert not any("the floor (" in str(w.message) for w in rec)


def test_a_static_trial_without_dynamic_trials_is_warned(shared, tmp_path):
    # with --group-by metadata a static trial whose SUBJECTS:NAMES differs from its dynamic trials' was silently absent
    from gaitopt.batch import discover_trials

    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "walk.c3d").symlink_to(shared("c3d/walking/PiG_Motion3_FF.c3d"))
    (tmp_path / "t").mkdir()
    (tmp_path / "t" / "static_cal.c3d").symlink_to(shared("c3d/walking/PiG_Calibration-FlatFoot-One.c3d"))
    with pytest.warns(UserWarning, match="static_cal.c3d: static trial of subject 't' .*no dynamic trials: not used"):
        specs = discover_trials([tmp_path])
    assert [s.name for s in specs] == ["walk"] and specs[0].static is None


@pytest.mark.parametrize("kw", [{"gap_fraction": 1.0}, {"gap_fraction": -0.1}, {"noise_m": -0.001}, {"rate_hz": 0.0},
                                {"duration_s": 0.01}, {"noise_m": float("nan")}])
def test_the_synthetic_generator_checks_its_arguments(kw):
    # accepted silently (gap_fraction 1.0, negative gaps and noise) or a raw scipy / NaN-conversion error
    from gaitopt.synthetic import make_walking_trial

    with pytest.raises(ValueError, match="out of range"):
        make_walking_trial(**kw)


def test_a_saved_calibration_refuses_size_options(shared, tmp_path, capsys):
    # gaitopt run/ik --model calibrated_model.json --mass 90 ignored the mass (summary: the calibration's)
    c3d = str(shared("c3d/walking/pc_real.c3d"))
    assert main(["run", c3d, "--outputs", "ik-id", "--out", str(tmp_path / "a")]) == 0
    cal = tmp_path / "a" / "calibrated_model.json"
    capsys.readouterr()
    assert main(["run", c3d, "--model", str(cal), "--mass", "90", "--out", str(tmp_path / "b")]) == 2
    the_error_line(capsys.readouterr().err, "calibrated_model.json", "saved calibration", "mass")
    assert not (tmp_path / "b").exists()
