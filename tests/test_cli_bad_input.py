"""Bad input to every sub-command: exit status 2, one line on stderr naming the option or file, no traceback,
no RuntimeWarning, nothing written, and a user's file given as ``--out`` left exactly as it was.

One parametrised test per command; each case fails in the argument parser or before any solve, so
the whole file runs in seconds.
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from gaitopt.cli import main

S01 = "opensim/gait2392_subject01/"
USER_TEXT = "the user's own notes\n"


def _snapshot(root: Path) -> dict:
    return {str(p.relative_to(root)): (p.is_dir(), p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob("*"))}


@pytest.fixture
def files(shared, tmp_path):
    """Paths for the ``{name}`` placeholders of the cases; the working folder is ``tmp_path/cwd``."""
    trc = shared(S01 + "subject01_walk1.trc")
    lines = trc.read_text().splitlines(keepends=True)
    bad = tmp_path / "inputs"
    bad.mkdir()
    (bad / "truncated.trc").write_text("".join(lines[:8]) + lines[8][: len(lines[8]) // 2])
    ik_setup = shared(S01 + "subject01_Setup_IK.xml").read_text()
    ref = re.sub(r"<IKTaskSet[^>]*>.*</IKTaskSet>", '<IKTaskSet file="missing_tasks.xml"/>', ik_setup, flags=re.S)
    ref = ref.replace("<model_file>subject01_simbody.osim</model_file>", f"<model_file>{shared(S01 + 'subject01_simbody.osim')}</model_file>")
    (bad / "setup_ref.xml").write_text(ref)
    (bad / "notes.txt").write_text(USER_TEXT)
    user_file = tmp_path / "user_file.txt"
    user_file.write_text(USER_TEXT)
    user_folder = tmp_path / "user_folder"
    user_folder.mkdir()
    (user_folder / "thesis.tex").write_text(USER_TEXT)
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    return {
        "trc": trc, "static": shared(S01 + "subject01_static.trc"), "osim": shared(S01 + "subject01_simbody.osim"),
        "ik_setup": shared(S01 + "subject01_Setup_IK.xml"), "id_setup": shared(S01 + "subject01_Setup_InverseDynamics.xml"),
        "ik_mot": shared(S01 + "reference_opensim46/subject01_walk1_ik.mot"), "grf_mot": shared(S01 + "subject01_walk1_grf.mot"),
        "c3d": shared("c3d/walking/pc_real.c3d"), "truncated": bad / "truncated.trc", "setup_ref": bad / "setup_ref.xml",
        "notes": bad / "notes.txt", "user_file": user_file, "under_file": user_file / "sub", "user_folder": user_folder,
        "new": tmp_path / "new_out", "missing": tmp_path / "no_such_file.c3d", "cwd": cwd, "tmp": tmp_path,
    }


def _check(case, files, capsys, monkeypatch):
    argv, expect = case
    argv = [a.format(**files) for a in argv]
    monkeypatch.chdir(files["cwd"])
    before = _snapshot(files["tmp"])
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        try:
            code = main(argv)
        except SystemExit as e:  # argparse
            code = e.code
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert code == 2, f"{argv}: exit {code}, stderr {err}"
    assert len(err) == 1, f"{argv}: stderr is not one line: {err}"
    assert expect in err[0], f"{argv}: {err[0]!r} does not name {expect!r}"
    assert "Traceback" not in captured.err and "Error:" not in err[0].split("error:", 1)[0]
    assert not [w for w in rec if issubclass(w.category, RuntimeWarning)], [str(w.message) for w in rec]
    after = _snapshot(files["tmp"])
    assert after == before, f"{argv}: files changed: {sorted(set(after) ^ set(before))}"
    assert files["user_file"].read_text() == USER_TEXT


INSPECT = [
    (["inspect", "{missing}"], "no_such_file.c3d"),
    (["inspect", "{notes}"], "notes.txt"),
    (["inspect", "{truncated}"], "truncated"),
    (["inspect", "{c3d}", "--threshold", "nan"], "--threshold"),
    (["inspect", "{c3d}", "--threshold", "-5"], "--threshold"),
    (["inspect", "{c3d}", "--threshold", "0"], "--threshold"),
    (["inspect", "{c3d}", "--vertical-axis", "up"], "--vertical-axis"),
    (["inspect", "{c3d}", "--bogus"], "--bogus"),
]

CONVERT = [
    (["convert", "{missing}", "--out", "{new}"], "no_such_file.c3d"),
    (["convert", "{trc}", "--out", "{new}"], "subject01_walk1.trc"),
    (["convert", "{c3d}", "--out", "{user_file}"], "--out"),
    (["convert", "{c3d}", "--out", "{under_file}"], "--out"),
    (["convert", "{c3d}", "--out", "{new}", "--threshold", "-5"], "--threshold"),
    (["convert", "{c3d}", "--out", "{new}", "--threshold", "nan"], "--threshold"),
    (["convert", "{c3d}", "--out", "{new}", "--frame", "sideways"], "--frame"),
    (["convert", "{c3d}", "--out", "{new}", "--vertical-axis=+y", "--forward-axis=-y"], "--forward-axis"),
    (["convert", "{c3d}"], "--out"),
]

MODEL = [
    (["model", "info", "no_such_model"], "no_such_model"),
    (["model", "info", "humanoid", "--height", "0"], "--height"),
    (["model", "info", "humanoid", "--height", "175"], "--height"),
    (["model", "info", "humanoid", "--mass", "-70"], "--mass"),
    (["model", "info", "humanoid", "--mass", "nan"], "--mass"),
]

IK = [
    (["ik"], "TRIAL"),
    (["ik", "{trc}", "--setup", "{ik_setup}"], "--setup"),
    (["ik", "--setup", "{ik_setup}", "--time-range", "0.6", "1.0", "--out", "{new}"], "--time-range"),
    (["ik", "--setup", "{ik_setup}", "--model", "{osim}", "--out", "{new}"], "--model"),
    (["ik", "--setup", "{ik_setup}", "--out", "{user_file}"], "--out"),
    (["ik", "--setup", "{missing}"], "no_such_file.c3d"),
    (["ik", "--setup", "{setup_ref}", "--out", "{new}"], "missing_tasks.xml"),
    (["ik", "{missing}", "--out", "{new}"], "no_such_file.c3d"),
    (["ik", "{truncated}", "--out", "{new}"], "truncated"),
    (["ik", "{trc}", "--out", "{new}", "--time-range", "50", "60"], "--time-range"),
    (["ik", "{trc}", "--out", "{new}", "--time-range", "1.6", "0.4"], "--time-range"),
    (["ik", "{trc}", "--out", "{new}", "--time-range", "nan", "1"], "--time-range"),
    (["ik", "{trc}", "--out", "{new}", "--height", "0"], "--height"),
    (["ik", "{trc}", "--out", "{new}", "--mass", "-70"], "--mass"),
    (["ik", "{trc}", "--out", "{new}", "--cutoff", "0", "--trajectory"], "--cutoff"),
    (["ik", "{trc}", "--out", "{new}", "--cutoff", "6"], "--cutoff"),
    (["ik", "{trc}", "--out", "{new}", "--cutoff", "45", "--trajectory"], "--cutoff"),
    (["ik", "{trc}", "--out", "{user_file}"], "--out"),
    (["ik", "{trc}", "--out", "{under_file}"], "--out"),
    (["ik", "{trc}", "--out", "{new}", "--model", "{tmp}/missing.osim"], "missing.osim"),
    (["ik", "{trc}", "--out", "{new}", "--static", "{missing}"], "no_such_file.c3d"),
]

GRF = [
    (["grf", "--model", "{osim}", "--coordinates", "{missing}", "--out", "{new}"], "no_such_file.c3d"),
    (["grf", "--model", "{osim}", "--coordinates", "{ik_mot}", "--out", "{new}", "--lowpass", "nan"], "--lowpass"),
    (["grf", "--model", "{osim}", "--coordinates", "{ik_mot}", "--out", "{new}", "--lowpass", "-1"], "--lowpass"),
    (["grf", "--model", "{osim}", "--coordinates", "{ik_mot}", "--out", "{new}", "--lowpass", "40"], "--lowpass"),
    (["grf", "--model", "{osim}", "--coordinates", "{ik_mot}", "--out", "{new}", "--floor-height", "nan"], "--floor-height"),
    (["grf", "--model", "{osim}", "--coordinates", "{ik_mot}", "--out", "{new}", "--floor-height", "inf"], "--floor-height"),
    (["grf", "--model", "{osim}", "--coordinates", "{ik_mot}", "--out", "{new}", "--mu", "0"], "--mu"),
    (["grf", "--model", "{osim}", "--coordinates", "{ik_mot}", "--out", "{new}", "--mu", "nan"], "--mu"),
    (["grf", "--model", "{osim}", "--coordinates", "{ik_mot}", "--out", "{new}", "--matching", "best"], "--matching"),
    (["grf", "--model", "{osim}", "--coordinates", "{ik_mot}", "--out", "{new}", "--name", "../escape"], "--name"),
    (["grf", "--model", "{osim}", "--coordinates", "{ik_mot}", "--out", "{user_file}"], "--out"),
    (["grf", "--model", "{osim}", "--coordinates", "{ik_mot}", "--out", "{under_file}"], "--out"),
    (["grf", "--model", "{tmp}/missing.osim", "--coordinates", "{ik_mot}", "--out", "{new}"], "missing.osim"),
    (["grf", "--coordinates", "{ik_mot}"], "--model"),
]

ID = [
    (["id", "--model", "{osim}", "--coordinates", "{ik_mot}", "--grf", "{grf_mot}", "--out", "{new}", "--time-range", "1.6", "0.4"], "--time-range"),
    (["id", "--model", "{osim}", "--coordinates", "{ik_mot}", "--grf", "{grf_mot}", "--out", "{new}", "--time-range", "50", "60"], "--time-range"),
    (["id", "--model", "{osim}", "--coordinates", "{ik_mot}", "--grf", "{grf_mot}", "--out", "{new}", "--time-range", "0", "inf"], "--time-range"),
    (["id", "--model", "{osim}", "--coordinates", "{ik_mot}", "--grf", "{grf_mot}", "--out", "{new}", "--lowpass", "nan"], "--lowpass"),
    (["id", "--model", "{osim}", "--coordinates", "{ik_mot}", "--grf", "{grf_mot}", "--out", "{new}", "--lowpass", "-3"], "--lowpass"),
    (["id", "--model", "{osim}", "--coordinates", "{ik_mot}", "--grf", "{grf_mot}", "--out", "{new}", "--lowpass", "40"], "--lowpass"),
    (["id", "--model", "{osim}", "--coordinates", "{ik_mot}", "--grf", "{grf_mot}", "--out", "{user_file}"], "--out"),
    (["id", "--model", "{osim}", "--coordinates", "{ik_mot}", "--grf", "{grf_mot}", "--out", "{under_file}"], "--out"),
    (["id", "--model", "{osim}", "--coordinates", "{ik_mot}", "--grf", "{grf_mot}", "--out", "{new}", "--name", "a/b"], "--name"),
    (["id", "--model", "{osim}", "--coordinates", "{missing}", "--grf", "{grf_mot}", "--out", "{new}"], "no_such_file.c3d"),
    (["id", "--model", "{osim}", "--coordinates", "{ik_mot}", "--grf", "{missing}", "--out", "{new}"], "no_such_file.c3d"),
    (["id", "--model", "{osim}", "--coordinates", "{ik_mot}", "--grf", "measured", "--out", "{new}"], "--trial"),
    (["id", "--model", "{osim}", "--coordinates", "{ik_mot}", "--out", "{new}"], "--grf"),
    (["id", "--setup", "{missing}", "--out", "{new}"], "no_such_file.c3d"),
    (["id", "--coordinates", "{ik_mot}", "--grf", "{grf_mot}"], "--model"),
]

RUN = [
    (["run", "{missing}"], "no_such_file.c3d"),
    (["run", "{truncated}", "--out", "{new}"], "truncated"),
    (["run", "{trc}", "--out", "{user_file}"], "--out"),
    (["run", "{trc}", "--out", "{user_folder}"], "--out"),
    (["run", "{trc}", "--out", "{under_file}"], "--out"),
    (["run", "{trc}", "--out", "{new}", "--height", "0"], "--height"),
    (["run", "{trc}", "--out", "{new}", "--mass", "-1"], "--mass"),
    (["run", "{trc}", "--out", "{new}", "--cutoff", "0"], "--cutoff"),
    (["run", "{trc}", "--out", "{new}", "--cutoff", "nan"], "--cutoff"),
    (["run", "{trc}", "--out", "{new}", "--cutoff", "45"], "--cutoff"),
    (["run", "{trc}", "--out", "{new}", "--forces", "{missing}"], "no_such_file.c3d"),
    (["run", "{trc}", "--out", "{new}", "--static", "{missing}"], "no_such_file.c3d"),
    (["run", "{trc}", "--out", "{new}", "--ik-setup", "{missing}"], "no_such_file.c3d"),
    (["run", "{trc}", "--out", "{new}", "--ik-setup", "{setup_ref}"], "missing_tasks.xml"),
    (["run", "{trc}", "--out", "{new}", "--grf", "plates"], "--grf"),
    (["run", "{trc}", "--out", "{new}", "--outputs", "ik-id", "--consistent"], "--consistent"),
    (["run", "{trc}", "--out", "{new}", "--outputs", "ik-id", "--segment-masses", "all"], "--segment-masses"),
]

DEMO = [
    (["demo", "--out", "{user_file}"], "--out"),
    (["demo", "--out", "{user_folder}"], "--out"),
    (["demo", "--out", "{new}", "--noise-mm", "-1"], "--noise-mm"),
    (["demo", "--out", "{new}", "--noise-mm", "nan"], "--noise-mm"),
    (["demo", "--out", "{new}", "--gaps", "1.5"], "--gaps"),
    (["demo", "--out", "{new}", "--gaps", "-0.1"], "--gaps"),
    (["demo", "--out", "{new}", "--seed", "-1"], "--seed"),
    (["demo", "--out", "{new}", "--cutoff", "0"], "--cutoff"),
]


@pytest.mark.parametrize("case", INSPECT, ids=lambda c: " ".join(c[0][1:]))
def test_inspect_bad_input(case, files, capsys, monkeypatch):
    _check(case, files, capsys, monkeypatch)


@pytest.mark.parametrize("case", CONVERT, ids=lambda c: " ".join(c[0][1:]))
def test_convert_bad_input(case, files, capsys, monkeypatch):
    _check(case, files, capsys, monkeypatch)


@pytest.mark.parametrize("case", MODEL, ids=lambda c: " ".join(c[0][1:]))
def test_model_info_bad_input(case, files, capsys, monkeypatch):
    _check(case, files, capsys, monkeypatch)


@pytest.mark.parametrize("case", IK, ids=lambda c: " ".join(c[0][1:]))
def test_ik_bad_input(case, files, capsys, monkeypatch):
    _check(case, files, capsys, monkeypatch)


@pytest.mark.parametrize("case", GRF, ids=lambda c: " ".join(c[0][1:]))
def test_grf_bad_input(case, files, capsys, monkeypatch):
    _check(case, files, capsys, monkeypatch)


@pytest.mark.parametrize("case", ID, ids=lambda c: " ".join(c[0][1:]))
def test_id_bad_input(case, files, capsys, monkeypatch):
    _check(case, files, capsys, monkeypatch)


@pytest.mark.parametrize("case", RUN, ids=lambda c: " ".join(c[0][1:]))
def test_run_bad_input(case, files, capsys, monkeypatch):
    _check(case, files, capsys, monkeypatch)


@pytest.mark.parametrize("case", DEMO, ids=lambda c: " ".join(c[0][1:]))
def test_demo_bad_input(case, files, capsys, monkeypatch):
    _check(case, files, capsys, monkeypatch)


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root ignores folder permissions, so a read-only folder cannot be simulated")
@pytest.mark.parametrize("command", ["convert", "grf", "run"])
def test_out_in_read_only_folder_is_one_line(command, files, capsys, monkeypatch):
    ro = files["tmp"] / "read_only"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        argv = {"convert": ["convert", "{c3d}", "--out", "{tmp}/read_only/o"],
                "grf": ["grf", "--model", "{osim}", "--coordinates", "{ik_mot}", "--out", "{tmp}/read_only/o"],
                "run": ["run", "{trc}", "--out", "{tmp}/read_only/o"]}[command]
        _check((argv, "not writable"), files, capsys, monkeypatch)
    finally:
        ro.chmod(0o755)


def test_output_folder_is_all_or_nothing(tmp_path):
    from gaitopt.errors import InputFileError
    from gaitopt.io.files import output_folder

    out = tmp_path / "a" / "b"
    with pytest.raises(RuntimeError):
        with output_folder(out) as tmp:
            (tmp / "first.sto").write_text("x")
            raise RuntimeError("a writer failed half-way")
    assert list(tmp_path.rglob("*")) == []  # no folder created, no partial file
    with output_folder(out) as tmp:
        (tmp / "first.sto").write_text("1")
    (out / "keep.txt").write_text("mine")
    with output_folder(out) as tmp:
        (tmp / "first.sto").write_text("2")
        (tmp / "second.sto").write_text("2")
    assert sorted(p.name for p in out.iterdir()) == ["first.sto", "keep.txt", "second.sto"]
    assert (out / "first.sto").read_text() == "2" and (out / "keep.txt").read_text() == "mine"
    f = tmp_path / "f.txt"
    f.write_text("data")
    with pytest.raises(InputFileError, match="existing file"):
        with output_folder(f):
            pass
    assert f.read_text() == "data"


def test_ik_task_set_file_reference_is_followed(shared, tmp_path):
    from gaitopt.io import read_ik_setup

    setup = shared(S01 + "subject01_Setup_IK.xml")
    text = setup.read_text()
    block = re.search(r"<IKTaskSet[^>]*>.*</IKTaskSet>", text, flags=re.S).group(0)
    (tmp_path / "tasks.xml").write_text(f'<?xml version="1.0"?>\n<OpenSimDocument Version="30000">{block}</OpenSimDocument>\n')
    (tmp_path / "setup.xml").write_text(text.replace(block, '<IKTaskSet file="tasks.xml"/>'))
    inline, by_file = read_ik_setup(setup), read_ik_setup(tmp_path / "setup.xml")
    assert len(inline.marker_tasks) > 10
    assert by_file.marker_tasks == inline.marker_tasks and by_file.coordinate_tasks == inline.coordinate_tasks


def test_truncated_trc_is_refused_not_read_short(shared, tmp_path):
    from gaitopt.errors import InputFileError
    from gaitopt.io import read_trc

    lines = shared(S01 + "subject01_walk1.trc").read_text().splitlines(keepends=True)
    (tmp_path / "cut_rows.trc").write_text("".join(lines[:40]))  # whole rows, fewer than NumFrames
    with pytest.raises(InputFileError, match="NumFrames=151 but the file has only 34"):
        read_trc(tmp_path / "cut_rows.trc")
    full = read_trc(shared(S01 + "subject01_walk1.trc"))
    assert full.n_frames == 151 and np.isfinite(full.p_WM).any()


def test_a_command_that_stops_before_reading_its_c3d_leaves_no_early_reader(files, capsys):
    # gaitopt run starts reading a .c3d argument before it imports the library; a command that stops first (here a
    # --static file that does not exist) must not leave that child for a later read of the file in this process (a
    # test, a notebook calling main): the later read would take its answer whatever reader it asks for
    from gaitopt import _c3d_spawn

    assert main(["run", str(files["c3d"]), "--static", str(files["missing"]), "--out", str(files["new"])]) == 2
    assert "no_such_file" in capsys.readouterr().err
    assert _c3d_spawn.take(files["c3d"]) is None
