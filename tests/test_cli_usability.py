"""CLI usability: bad option values and missing setup inputs give one-line errors, not tracebacks."""

import pytest

from _cli import the_error_line, warnings_shown
from gaitopt.cli import axis_argument, main


def test_axis_argument_normalises_and_rejects():
    assert axis_argument("Y") == "+y"
    assert axis_argument(" -X ") == "-x"
    for bad in ("up", "+w", "++z", ""):
        with pytest.raises(Exception, match="not an axis"):
            axis_argument(bad)


def test_inspect_bad_vertical_axis_is_a_usage_error(shared, capsys):
    trc = shared("opensim/gait2392_subject01/subject01_walk1.trc")
    with pytest.raises(SystemExit) as e:
        main(["inspect", str(trc), "--vertical-axis", "up"])
    assert e.value.code == 2
    assert "'up' is not an axis" in capsys.readouterr().err


def test_id_setup_with_missing_coordinates_file_names_setup(shared, tmp_path, capsys):
    setup = shared("opensim/gait2392_subject01/subject01_Setup_InverseDynamics.xml")
    assert main(["id", "--setup", str(setup), "--out", str(tmp_path / "out")]) == 2
    the_error_line(capsys.readouterr().err, "<coordinates_file>", "--coordinates")
    assert not (tmp_path / "out").exists()


def test_id_grf_given_an_external_loads_xml_points_to_external_loads(shared, tmp_path, capsys):
    s01 = "opensim/gait2392_subject01/"
    argv = ["id", "--model", str(shared(s01 + "subject01_simbody.osim")),
            "--coordinates", str(shared(s01 + "reference_opensim46/subject01_walk1_ik.mot")),
            "--grf", str(shared(s01 + "subject01_walk1_grf.xml")), "--out", str(tmp_path / "out")]
    assert main(argv) == 2
    the_error_line(capsys.readouterr().err, "--external-loads")


def test_convert_same_vertical_and_forward_axis_is_one_line_error(shared, tmp_path, capsys):
    c3d = shared("c3d/walking/pc_real.c3d")
    assert main(["convert", str(c3d), "--out", str(tmp_path / "o"), "--vertical-axis", "+z", "--forward-axis=-z"]) == 2
    the_error_line(capsys.readouterr().err, "same lab axis")
    assert not (tmp_path / "o").exists()


def test_run_rejects_non_positive_and_above_nyquist_cutoff(shared, tmp_path, capsys):
    c3d = str(shared("c3d/walking/PiG_Motion3_FF.c3d"))
    with pytest.raises(SystemExit) as e:
        main(["run", c3d, "--cutoff", "0", "--out", str(tmp_path / "a")])
    assert e.value.code == 2 and "positive frequency" in capsys.readouterr().err
    assert main(["run", c3d, "--cutoff", "60", "--out", str(tmp_path / "b")]) == 2  # 100 Hz trial
    the_error_line(capsys.readouterr().err, "half the marker rate")
    assert not (tmp_path / "b").exists()


def test_run_ik_setup_for_other_marker_names_is_one_line_error(shared, tmp_path, capsys):
    argv = ["run", str(shared("c3d/walking/PiG_Motion3_FF.c3d")),
            "--ik-setup", str(shared("opensim/gait2392_subject01/subject01_Setup_IK.xml")), "--out", str(tmp_path / "o")]
    assert main(argv) == 2
    the_error_line(capsys.readouterr().err, "IK task set", "PiG_Motion3_FF.c3d")


def test_positive_float_options(shared, tmp_path, capsys):
    s01 = "opensim/gait2392_subject01/"
    with pytest.raises(SystemExit) as e:
        main(["grf", "--model", "humanoid", "--coordinates", str(shared(s01 + "reference_opensim46/subject01_walk1_ik.mot")),
              "--mu", "-1", "--out", str(tmp_path / "g")])
    assert e.value.code == 2 and "positive number" in capsys.readouterr().err
    trc = str(shared(s01 + "subject01_walk1.trc"))
    assert main(["ik", trc, "--model", str(shared(s01 + "subject01_simbody.osim")), "--trajectory",
                 "--cutoff", "100", "--out", str(tmp_path / "i")]) == 2
    assert "half the marker rate" in capsys.readouterr().err


def test_the_command_line_prints_each_warning_text_once(monkeypatch):
    """The same finding reached by several stages (warned from different lines) is printed once per command, and the
    caller's showwarning is back afterwards."""
    import warnings

    def twice(args):
        warnings.warn("a finding reached twice", stacklevel=1)
        warnings.warn("a finding reached twice", stacklevel=2)
        warnings.warn("another finding", stacklevel=1)
        return 0

    before = warnings.showwarning
    texts = warnings_shown(monkeypatch, ["inspect", "x.c3d"], twice)
    assert texts.count("a finding reached twice") == 1 and texts.count("another finding") == 1
    assert warnings.showwarning is before
