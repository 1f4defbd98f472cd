"""Regression tests for the input-layer bugs found by the user-style sweep (io-fixes branch)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

_PLATES_2_4 = ["c3d/walking/pc_real.c3d", "c3d/edge/TYPE-2.C3D", "c3d/edge/TYPE-4.C3D", "c3d/walking/Vicon_analysis.c3d",
               "c3d/walking/gait-pig.c3d", "c3d/edge/gait-pig-nz.c3d"]


# ------------------------------------------------------------------------------------------------
# 4. no numpy RuntimeWarning from reading a file (the CoP of unloaded type-2/4 plate samples)
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("rel", _PLATES_2_4)
def test_reading_type_2_4_plates_emits_no_runtime_warning(shared, rel):
    from gaitopt.io import read_c3d
    from gaitopt.io._export import summarize_file

    path = shared(rel)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        trial = read_c3d(path, isolate=False)  # in this process, as `gaitopt inspect`'s child reads it
        summarize_file(str(path), isolate=False)
    runtime = [str(w.message) for w in rec if issubclass(w.category, RuntimeWarning)]
    assert runtime == []
    assert trial.forceplates


def test_unloaded_type_2_4_samples_have_nan_cop(shared):
    import ezc3d

    from gaitopt.io._c3d_child import _platforms_type_2_3_4 as _platforms_type_2_4

    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        plates = _platforms_type_2_4(ezc3d.c3d(str(shared("c3d/walking/pc_real.c3d"))))
    assert plates
    for pf in plates:
        fz_zero = np.asarray(pf["force"])[2] == 0.0  # the plate's z is normal to it; pc_real's plates lie flat
        cop = np.asarray(pf["center_of_pressure"])
        assert np.isnan(cop[:2, fz_zero]).all()


# ------------------------------------------------------------------------------------------------
# 2. a Y-up TRC (gaitopt convert's) read back Y-up: the labelled body outweighs the marker cloud's extent
# ------------------------------------------------------------------------------------------------

_WALKING_C3D = ["PiG_Calibration-FlatFoot-One.c3d", "PiG_Motion3_FF.c3d", "Vicon_analysis.c3d", "gait-pig.c3d", "pc_real.c3d",
                "walking2.c3d"]


@pytest.fixture(scope="module")
def converted_walking(shared, tmp_path_factory):
    """Every C3D of c3d/walking through ``gaitopt convert`` (Y up, X forward): {stem: (c3d path, folder)}."""
    from gaitopt.cli import main

    out = {}
    for name in _WALKING_C3D:
        src = shared("c3d/walking/" + name)
        d = tmp_path_factory.mktemp("conv_" + src.stem.replace("-", "_"))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            assert main(["convert", str(src), "--out", str(d)]) == 0
        out[src.stem] = (src, d)
    return out


def test_converted_trc_files_read_back_y_up(converted_walking):
    from gaitopt.io import read_c3d, read_trc

    for stem, (src, d) in converted_walking.items():
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            tr = read_trc(d / f"{stem}.trc")
        assert not [w for w in rec if "not Y-up" in str(w.message)], stem
        assert tr.provenance.lab_vertical_axis == "+y", stem
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            c3d = read_c3d(src)
        # the same world markers as the C3D read directly (the TRC prints 0.1 um)
        k = [c3d.marker_names.index(n) for n in tr.marker_names]
        np.testing.assert_allclose(tr.p_WM, c3d.p_WM[:, k], atol=1e-6, err_msg=stem)


def test_shared_trc_files_vertical_axis(shared):
    from gaitopt.io import read_trc

    y_up = ["opensim/gait2392_subject01/subject01_walk1.trc", "opensim/gait2392_subject01/subject01_static.trc",
            "opensim/rajagopal_running/ExpData/motion_capture_run.trc", "opensim/rajagopal_running/ExpData/static_run.trc"]
    for rel in y_up:
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            tr = read_trc(shared(rel))
        assert tr.provenance.lab_vertical_axis == "+y" and not [w for w in rec if "not Y-up" in str(w.message)], rel
    # OpenSim's export of walking2 in the C3D's own Z-up lab: the pelvis is 1.2 m above the feet along z
    with pytest.warns(UserWarning, match=r"not Y-up.*pelvis/trunk markers 1\.2\d m above the foot markers along \+z"):
        tr = read_trc(shared("c3d/walking/std_walking2_markers.trc"))
    assert tr.provenance.lab_vertical_axis == "+z"


def _body(T=50, stray=None):
    """A Y-up body walking along x (pelvis 0.95 m, feet 0.05 m), optionally with a far stray marker."""
    t = np.arange(T) / 100.0
    names = ["LASI", "RASI", "LPSI", "RPSI", "LHEE", "RHEE", "LTOE", "RTOE", "LKNE", "RKNE"]
    y = [0.95, 0.95, 0.97, 0.97, 0.05, 0.05, 0.04, 0.04, 0.5, 0.5]
    x0 = [0.1, 0.1, -0.05, -0.05, -0.1, -0.1, 0.1, 0.1, 0.0, 0.0]
    z = [-0.12, 0.12, -0.05, 0.05, -0.1, 0.1, -0.1, 0.1, -0.1, 0.1]
    P = np.array([[[x + 1.2 * tt, yy, zz] for x, yy, zz in zip(x0, y, z)] for tt in t])
    if stray is not None:
        names.append("*1")
        P = np.concatenate([P, np.broadcast_to(np.asarray(stray, float), (T, 1, 3))], axis=1)
    return t, names, P


def test_stray_marker_does_not_turn_a_y_up_trc(tmp_path):
    from gaitopt.io import read_trc, write_trc

    t, names, P = _body(stray=[-2.4, -0.4, 0.9])  # as PiG_Motion3_FF's unlabeled *1: 2.4 m behind, in every frame
    f = write_trc(tmp_path / "stray.trc", t, names, P, units="mm", rate_hz=100.0)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        tr = read_trc(f)
    assert tr.provenance.lab_vertical_axis == "+y" and not [w for w in rec if "not Y-up" in str(w.message)]
    # the same body in a Z-up lab (y -> z, z -> -y) is still detected, its sign from the body
    Pz = np.stack([P[..., 0], -P[..., 2], P[..., 1]], axis=-1)
    f = write_trc(tmp_path / "zup.trc", t, names, Pz, units="mm", rate_hz=100.0)
    with pytest.warns(UserWarning, match="not Y-up"):
        tr = read_trc(f)
    assert tr.provenance.lab_vertical_axis == "+z"
    np.testing.assert_allclose(tr.p_WM[:, names.index("LASI"), 2], 0.95, atol=1e-6)


# ------------------------------------------------------------------------------------------------
# 1. --forces data are used only within their own time span
# ------------------------------------------------------------------------------------------------

S01 = "opensim/gait2392_subject01/"


def test_forces_wholly_outside_the_trial_are_refused(shared, capsys, tmp_path):
    from gaitopt.cli import main
    from gaitopt.errors import InputFileError
    from gaitopt.io import plates_from_storage

    grf = shared(S01 + "subject01_walk1_grf.mot")  # 0-2.5 s
    with pytest.raises(InputFileError, match=r"cover 0\.000-2\.500 s but the trial \(P\.c3d\) spans 7\.240-10\.160 s"):
        plates_from_storage(grf, times=np.arange(7.24, 10.165, 0.01), times_source="P.c3d")
    c3d = shared("c3d/walking/PiG_Motion3_FF.c3d")  # 7.24-10.16 s
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["run", str(c3d), "--forces", str(grf), "--out", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert "0.000-2.500 s" in err and "7.240-10.160 s" in err and "PiG_Motion3_FF.c3d" in err and "subject01_walk1_grf.mot" in err
    assert not (tmp_path / "nope").exists()


def test_forces_partly_outside_the_trial_are_not_extended(shared):
    from gaitopt.io import plates_from_storage

    grf = shared(S01 + "subject01_walk1_grf.mot")  # 0-2.5 s
    times = np.round(np.arange(0.23, 5.3201, 0.01), 6)  # the running trial's frames
    with pytest.warns(UserWarning, match=r"no measured load at 2\.510-5\.320 s \(282 of 510 frames\)"):
        plates = plates_from_storage(grf, times=times, times_source="run.trc")
    beyond = times > 2.5 + 0.5 / 600
    for pl in plates:
        assert np.isnan(pl.f_W_resampled[beyond]).all() and np.isnan(pl.free_moment_resampled[beyond]).all()
        assert np.isfinite(pl.f_W_resampled[~beyond]).all()


def test_loads_from_plates_never_hold_a_plates_last_sample():
    from test_dynamics import pelvis_model

    from gaitopt.grf.measured import loads_from_plates, within_plate_samples
    from gaitopt.io.trial import ForcePlate

    model = pelvis_model(legs=("r", "l"))
    times = np.linspace(0, 1.0, 11)  # kinematics 0-1 s
    q = np.zeros((len(times), model.nq))
    q[:, 2] = 0.94
    under_r = model.contact_positions(q)["r"].mean(axis=1)[0] * [1, 1, 0]
    tp = np.linspace(0, 0.5, 51)  # the plate recorded 0-0.5 s only, loaded to its last sample
    f = np.tile([0.0, 0.0, 600.0], (len(tp), 1))
    p = np.tile(under_r, (len(tp), 1))
    plate = ForcePlate(index=1, plate_type=0, rate_hz=100.0, times=tp, f_W=f, p_WCp=p, free_moment=np.zeros(len(tp)),
                       corners_W=np.full((4, 3), np.nan), f_W_resampled=f[::5], p_WCp_resampled=p[::5],
                       free_moment_resampled=np.zeros(11))
    inside = within_plate_samples(times, plate)
    assert inside.tolist() == [True] * 6 + [False] * 5
    loads = loads_from_plates(model, q, times, [plate])
    r = loads.sides.index("r")
    assert loads.in_contact[:, r].tolist() == [True] * 6 + [False] * 5
    assert np.allclose(loads.f_W[6:], 0.0) and np.allclose(loads.f_W[:6, r, 2], 600.0)
    assert [a["t1"] for a in loads.info["assignment"]] == [0.5]


def test_c3d_plates_replaced_by_forces_warns(shared, tmp_path):
    from gaitopt.frames import R_OW, apply_rotation
    from gaitopt.io import read_c3d, trial_with_storage_plates, write_storage

    src = shared("c3d/walking/PiG_Motion3_FF.c3d")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trial = read_c3d(src)
    pl = trial.forceplates[0]  # its plate 1, in OpenSim's layout (ground_force_v*, ground_force_p*, ground_torque_*)
    labels = [f"ground_force_v{a}" for a in "xyz"] + [f"ground_force_p{a}" for a in "xyz"] + [f"ground_torque_{a}" for a in "xyz"]
    tq = np.zeros((len(pl.times), 3))
    tq[:, 2] = pl.free_moment
    data = np.column_stack([apply_rotation(R_OW, pl.f_W), apply_rotation(R_OW, np.nan_to_num(pl.p_WCp)), apply_rotation(R_OW, tq)])
    mot = write_storage(tmp_path / "plate1_grf.mot", pl.times, labels, data, in_degrees=False, name="plate1_grf.mot", kind="mot")
    with pytest.warns(UserWarning, match=r"PiG_Motion3_FF\.c3d: its own 3 force plate\(s\) are replaced by the 1 of .*plate1_grf\.mot"):
        out = trial_with_storage_plates(trial, mot)
    assert len(out.forceplates) == 1 and out.forceplates[0].plate_type == 0
    on = pl.f_W[:, 2] > pl.threshold_n
    np.testing.assert_allclose(out.forceplates[0].f_W[on], pl.f_W[on], atol=1e-3)


# ------------------------------------------------------------------------------------------------
# 3. every GRF file gaitopt writes reads back as plates (--forces, id --grf FILE)
# ------------------------------------------------------------------------------------------------

def test_storage_force_groups_layouts():
    from gaitopt.grf.io import grf_labels
    from gaitopt.io import storage_force_groups

    def cols(pre):
        return [f"{pre}force_v{a}" for a in "xyz"] + [f"{pre}force_p{a}" for a in "xyz"] + [f"{pre}torque_{a}" for a in "xyz"]

    assert storage_force_groups(cols("ground_") + cols("1_ground_")) == [
        ("ground_force_v", "ground_force_p", "ground_torque_"), ("1_ground_force_v", "1_ground_force_p", "1_ground_torque_")]
    assert storage_force_groups(cols("R_ground_") + cols("L_ground_")[:6]) == [
        ("R_ground_force_v", "R_ground_force_p", "R_ground_torque_"), ("L_ground_force_v", "L_ground_force_p", None)]
    assert storage_force_groups(grf_labels("r") + grf_labels("l")) == [
        ("ground_force_r_v", "ground_force_r_p", "ground_torque_r_"), ("ground_force_l_v", "ground_force_l_p", "ground_torque_l_")]
    conv = [f"ground_force_{i}_v{a}" for i in (1, 2) for a in "xyz"] + [f"ground_force_{i}_p{a}" for i in (1, 2) for a in "xyz"]
    assert [g[0] for g in storage_force_groups(conv)] == ["ground_force_1_v", "ground_force_2_v"]
    assert storage_force_groups(["time", "ground_force_vx", "ground_force_vy", "ground_force_vz"]) == []  # no point columns


@pytest.mark.parametrize("stem", ["PiG_Motion3_FF", "walking2", "Vicon_analysis"])
def test_converted_grf_reads_back_as_the_c3d_plates(converted_walking, stem):
    from gaitopt.io import read_c3d, read_trc, trial_with_storage_plates

    src, d = converted_walking[stem]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c3d = read_c3d(src)
        trc = trial_with_storage_plates(read_trc(d / f"{stem}.trc"), d / f"{stem}_grf.mot")
    assert len(trc.forceplates) == len(c3d.forceplates) > 0
    for a, b in zip(c3d.forceplates, trc.forceplates):
        np.testing.assert_allclose(b.times, a.times, atol=1e-6)
        on = a.f_W[:, 2] > a.threshold_n
        np.testing.assert_allclose(b.f_W[on], a.f_W[on], atol=1e-3, rtol=1e-6)
        np.testing.assert_allclose(b.p_WCp[on], a.p_WCp[on], atol=1e-6)
        np.testing.assert_allclose(b.free_moment[on], a.free_moment[on], atol=1e-3)


def test_round_trip_convert_then_run_measures_what_the_c3d_does(converted_walking, tmp_path):
    """gaitopt run X.trc --forces X_grf.mot (from gaitopt convert X.c3d) against gaitopt run X.c3d: the same measured loads;
    then gaitopt id --grf grf_estimated.mot (gaitopt run's own GRF file) reads back."""
    import json

    from gaitopt.cli import main
    from gaitopt.io import read_storage

    src, d = converted_walking["PiG_Motion3_FF"]
    common = ["--mass", "70", "--no-replay", "--quiet"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["run", str(src), *common, "--out", str(tmp_path / "c3d")]) == 0
        assert main(["run", str(d / "PiG_Motion3_FF.trc"), "--forces", str(d / "PiG_Motion3_FF_grf.mot"), *common,
                     "--out", str(tmp_path / "trc")]) == 0
    a, b = (json.loads((tmp_path / k / "summary.json").read_text()) for k in ("c3d", "trc"))
    ma, mb = a["residuals"]["measured"], b["residuals"]["measured"]
    assert ma["n_frames"] == mb["n_frames"] > 100
    assert mb["force_rms_n"] == pytest.approx(ma["force_rms_n"], rel=0.01)
    assert mb["moment_rms_nm"] == pytest.approx(ma["moment_rms_nm"], rel=0.01)
    for side in ("r", "l"):
        for axis in "xyz":
            assert b["grf"][side][axis]["n_frames"] == a["grf"][side][axis]["n_frames"]
            assert b["grf"][side][axis]["rmse_n"] == pytest.approx(a["grf"][side][axis]["rmse_n"], rel=0.02, abs=0.5)
    ia, ib = read_storage(tmp_path / "c3d" / "id_measured_grf.sto"), read_storage(tmp_path / "trc" / "id_measured_grf.sto")
    assert ia.labels == ib.labels
    assert np.abs(ia.data - ib.data).max() < 0.005 * np.abs(ia.data).max()
    # gaitopt id with gaitopt run's grf_estimated.mot
    r = tmp_path / "c3d"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["id", "--model", str(r / "calibrated_model.json"), "--coordinates", str(r / "ik.mot"),
                     "--grf", str(r / "grf_estimated.mot"), "--trial", str(src), "--out", str(tmp_path / "id")]) == 0
    s = json.loads((tmp_path / "id" / "ik_id_summary.json").read_text())
    assert s


def test_measured_contact_loads_refuse_times_beyond_the_loads(shared):
    # the library's per-foot route (GRF .mot + ExternalLoads) held the last sample for times past the data, as --forces did
    from gaitopt.errors import InputFileError
    from gaitopt.grf import measured_contact_loads
    from gaitopt.io import read_grf_mot

    base = shared("opensim/gait2392_subject01")
    loads = read_grf_mot(base / "subject01_walk1_grf.mot", base / "subject01_walk1_grf.xml")
    ok = measured_contact_loads(loads, times=np.linspace(0.5, 2.0, 10))
    assert ok.f_W.shape == (10, 2, 3)
    with pytest.raises(InputFileError, match=r"covers 0\.000-2\.500 s.*2\.000-3\.000 s"):
        measured_contact_loads(loads, times=np.linspace(2.0, 3.0, 10))


def test_external_loads_carry_no_load_beyond_their_data(shared, tmp_path):
    # the ExternalLoads route (id --setup, id --grf FILE --external-loads XML) extrapolated the splines beyond the data,
    # as OpenSim's ID tool does: a GRF file 0.3 s late gave kilonewtons from nothing
    from gaitopt.dynamics.external_loads import external_wrenches

    s01 = shared("opensim/gait2392_subject01")
    lines = (s01 / "subject01_walk1_grf.mot").read_text().splitlines()
    end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader") + 2
    rows = ["\t".join([f"{float(r.split()[0]) + 0.3:.6f}"] + r.split()[1:]) for r in lines[end:] if r.strip()]
    late = tmp_path / "late_grf.mot"
    late.write_text("\n".join(lines[:end] + rows) + "\n")
    t = np.linspace(0.05, 2.5, 100)
    with pytest.warns(UserWarning, match=r"late_grf\.mot: external load data cover 0\.3-2\.8 s.*carry no load"):
        ws = external_wrenches(s01 / "subject01_walk1_grf.xml", t, storage=late)
    assert all(np.abs(w.f_P_W[t < 0.29]).max() == 0.0 and np.abs(w.tau_W[t < 0.29]).max() == 0.0 for w in ws)
    assert max(np.abs(w.f_P_W[t > 0.31]).max() for w in ws) > 500.0  # the data themselves are used
    inside = external_wrenches(s01 / "subject01_walk1_grf.xml", np.linspace(0.5, 2.0, 50))  # no warning inside the span
    assert len(inside) == 2


def test_trc_time_column_must_increase(shared, tmp_path):
    # a duplicated row gave "coordinate times must be strictly increasing" (a traceback) with --ik frame
    from gaitopt.errors import InputFileError
    from gaitopt.io import read_trial

    lines = shared("opensim/gait2392_subject01/subject01_walk1.trc").read_text().splitlines()
    first = next(i for i, ln in enumerate(lines) if ln.split("\t")[0].strip() == "1")
    dup = tmp_path / "dup.trc"
    dup.write_text("\n".join(lines[:first + 60] + [lines[first + 60]] + lines[first + 60:]) + "\n")
    with pytest.raises(InputFileError, match=r"dup\.trc: the Time column does not increase at data row 62"):
        read_trial(dup)


@pytest.mark.parametrize("kind", ["repeated", "swapped"])
def test_storage_time_column_must_increase(shared, tmp_path, kind):
    # a GRF .mot with a repeated or two swapped rows only warned at read, and `run --forces` went on with exit 0
    from gaitopt.errors import InputFileError
    from gaitopt.io import read_storage

    lines = shared("opensim/gait2392_subject01/subject01_walk1_grf.mot").read_text().splitlines()
    first = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader") + 2
    k = first + 300
    body = lines[:k] + ([lines[k]] + lines[k:] if kind == "repeated" else [lines[k + 1], lines[k]] + lines[k + 2:])
    bad = tmp_path / "bad_grf.mot"
    bad.write_text("\n".join(body) + "\n")
    with pytest.raises(InputFileError, match=r"bad_grf\.mot: the time column does not increase at data row 302"):
        read_storage(bad)
    assert len(read_storage(shared("opensim/gait2392_subject01/subject01_walk1_grf.mot")).times) == len(lines) - first


def test_grf_rows_without_values_are_warned(shared, tmp_path):
    # 60 NaN rows of a GRF .mot were read as no load without a word, splitting a stance in two
    from gaitopt.io import plates_from_storage

    lines = shared("opensim/gait2392_subject01/subject01_walk1_grf.mot").read_text().splitlines()
    end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader") + 2
    rows = [r.split() for r in lines[end:] if r.strip()]
    for r in rows[300:360]:
        r[1:] = ["nan"] * (len(r) - 1)
    f = tmp_path / "holes_grf.mot"
    f.write_text("\n".join(lines[:end] + ["\t".join(r) for r in rows]) + "\n")
    with pytest.warns(UserWarning, match=r"holes_grf\.mot: force plate 1 .*no values \(NaN\) in 60 row\(s\), first at 0\.500-0\.598 s"):
        plates_from_storage(f)


def test_grf_storage_offset_while_unloaded_is_removed_with_a_warning(shared, tmp_path):
    # a GRF .mot whose plate read +30 N while unloaded (not zeroed before the trial) added 30 N to every frame and
    # 3 kg to the plates' subject mass without a word; the C3D reader removed such an offset, the .mot reader did not
    import warnings

    from gaitopt.io import plates_from_storage, read_storage

    src = shared("opensim/gait2392_subject01/subject01_walk1_grf.mot")
    lines = src.read_text().splitlines()
    end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader") + 1
    labels = lines[end].split()
    vy, ty = labels.index("ground_force_vy"), labels.index("ground_torque_y")
    rows = [r.split() for r in lines[end + 1:] if r.strip()]
    for r in rows:
        r[vy] = repr(float(r[vy]) + 30.0)
        r[ty] = repr(float(r[ty]) + 2.0)
    f = tmp_path / "offset_grf.mot"
    f.write_text("\n".join(lines[:end + 1] + ["\t".join(r) for r in rows]) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the lab-zeroed original has no offset to remove
        clean = plates_from_storage(src)
    assert all(p.baseline_W is None for p in clean)
    with pytest.warns(UserWarning, match=r"offset_grf\.mot: force plate 1 \(ground_force_v\*\) reads 30\.0 N .*while unloaded"):
        fixed = plates_from_storage(f)
    assert fixed[1].baseline_W is None
    np.testing.assert_allclose(fixed[0].baseline_W[[2, 5]], [30.0, 2.0], atol=1e-6)
    for a, b in zip(clean, fixed):
        np.testing.assert_allclose(b.f_W, a.f_W, atol=1e-6)
        np.testing.assert_allclose(b.free_moment, a.free_moment, atol=1e-6)
        np.testing.assert_array_equal(np.isnan(b.p_WCp), np.isnan(a.p_WCp))
    kept = plates_from_storage(f, remove_baseline=False)
    assert kept[0].baseline_W is None
    np.testing.assert_allclose(kept[0].f_W[:, 2] - clean[0].f_W[:, 2], 30.0, atol=1e-6)
    assert len(read_storage(f).times) == len(rows)
