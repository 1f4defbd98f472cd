"""OpenSim file I/O: storage, TRC, ExternalLoads and setup xml (synthetic round trips + subject01)."""

from __future__ import annotations


import numpy as np
import pytest

from gaitopt.errors import InputFileError, UnsupportedFileError
from gaitopt.frames import R_OW, R_WO, apply_rotation
from gaitopt.grf import measured_contact_loads
from gaitopt.io import (
    ExternalForceSpec,
    read_external_loads,
    read_grf_mot,
    read_id_setup,
    read_ik_setup,
    read_storage,
    read_trc,
    write_external_loads,
    write_storage,
    write_trc,
)

SUBJ = "opensim/gait2392_subject01/"


def _rng_table(T=37, n=5, seed=0):
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.001, 0.02, T))
    data = rng.normal(size=(T, n)) * 10.0 ** rng.integers(-8, 8, size=(1, n))
    data[3, 1] = np.nan
    return times, [f"c{i}" for i in range(n)], data


@pytest.mark.parametrize("kind", ["mot", "sto"])
@pytest.mark.parametrize("in_degrees", [True, False])
def test_storage_round_trip_is_exact(tmp_path, kind, in_degrees):
    times, labels, data = _rng_table()
    p = write_storage(tmp_path / f"x.{kind}", times, labels, data, in_degrees=in_degrees, name="tbl", kind=kind)
    s = read_storage(p)
    assert s.name == "tbl" and s.in_degrees is in_degrees
    assert s.labels == tuple(labels)
    np.testing.assert_array_equal(s.times, times)
    np.testing.assert_array_equal(s.data, data)  # NaN == NaN for assert_array_equal
    assert s.header["nRows"] == str(len(times)) and s.header["nColumns"] == str(len(labels) + 1)
    assert not list(tmp_path.glob(".*tmp"))


def test_storage_space_separated_opensim3_header(tmp_path):
    text = "name ds_test\ndatacolumns 3\ndatarows 2\nrange 0 0.1\nendheader\n  time  a  b\n 0 1 2\n 0.1 3 nan\n"
    (tmp_path / "a.sto").write_text(text)
    s = read_storage(tmp_path / "a.sto")
    assert s.name == "ds_test" and s.labels == ("a", "b") and not s.in_degrees
    np.testing.assert_array_equal(s.data[0], [1, 2])
    assert np.isnan(s.data[1, 1])


def test_storage_errors(tmp_path):
    (tmp_path / "e.mot").write_text("")
    with pytest.raises(InputFileError, match="empty"):
        read_storage(tmp_path / "e.mot")
    (tmp_path / "noend.mot").write_text("x\nversion=1\ntime\ta\n0\t1\n")
    with pytest.raises(InputFileError, match="endheader"):
        read_storage(tmp_path / "noend.mot")
    (tmp_path / "rag.mot").write_text("x\nendheader\ntime\ta\tb\n0\t1\n")
    with pytest.raises(InputFileError, match="line 4"):
        read_storage(tmp_path / "rag.mot")
    (tmp_path / "txt.mot").write_text("x\nendheader\ntime\ta\n0\tabc\n")
    with pytest.raises(InputFileError, match="not a number"):
        read_storage(tmp_path / "txt.mot")
    with pytest.raises(InputFileError, match="not found"):
        read_storage(tmp_path / "missing.mot")


def test_trc_round_trip_exact_in_metres_and_mm(tmp_path):
    rng = np.random.default_rng(1)
    T, M = 20, 4
    times = np.arange(T) / 100.0
    P = rng.normal(size=(T, M, 3))
    P[2, 1] = np.nan
    names = ["A", "B", "C.D", "E"]
    write_trc(tmp_path / "m.trc", times, names, P, units="m", rate_hz=100.0)
    tr = read_trc(tmp_path / "m.trc", vertical_axis="+z", forward_axis="+x")
    np.testing.assert_array_equal(tr.p_WM, P)  # identity frame, metres: bit-exact
    np.testing.assert_array_equal(tr.times, times)
    assert tr.marker_names == tuple(names) and tr.rate_hz == 100.0
    # mm: read -> write -> read reproduces the file's numbers exactly
    write_trc(tmp_path / "mm.trc", times, names, P, units="mm")
    a = read_trc(tmp_path / "mm.trc")
    write_trc(tmp_path / "mm2.trc", a.times, a.marker_names, apply_rotation(R_OW, a.p_WM), units="mm")
    b = read_trc(tmp_path / "mm2.trc")
    np.testing.assert_allclose(b.p_WM, a.p_WM, rtol=1e-15, atol=1e-18)
    np.testing.assert_allclose(a.p_WM, apply_rotation(R_WO, P), rtol=1e-14, atol=1e-15)


def test_subject01_trc_is_y_up_and_converted(shared):
    tr = read_trc(shared(SUBJ + "subject01_walk1.trc"))
    assert tr.p_WM.shape == (151, 41, 3) and tr.rate_hz == 60.0
    np.testing.assert_array_equal(tr.provenance.R_WL, R_WO)
    assert tr.provenance.lab_vertical_axis == "+y"
    # in world (Z up) the pelvis markers are ~1 m high, the heels near the floor
    assert 0.85 < np.nanmean(tr.marker("R.ASIS")[:, 2]) < 1.2
    assert np.nanmin(tr.marker("R.Heel")[:, 2]) < 0.1
    # the walking direction is X (a treadmill trial): the heel sweeps far more along X than along Y
    heel = tr.marker("R.Heel")
    assert np.ptp(heel[:, 0]) > 3 * np.ptp(heel[:, 1]) and np.ptp(heel[:, 0]) > 0.4
    # the file's first value, R.ASIS X = 617.24762 mm
    assert tr.p_WM[0, 0, 0] == pytest.approx(0.61724762, abs=1e-12)


def test_subject01_grf_and_external_loads(shared):
    specs = read_external_loads(shared(SUBJ + "subject01_walk1_grf.xml"))
    assert [s.applied_to_body for s in specs] == ["calcn_r", "calcn_l"]
    assert specs[0].force_identifier == "ground_force_v" and specs[1].point_identifier == "1_ground_force_p"
    assert specs[1].torque_identifier == "1_ground_torque_"
    assert specs[0].data_file == shared(SUBJ + "subject01_walk1_grf.mot").resolve()
    st = read_storage(specs[0].data_file)
    assert len(st.times) == 1501 and len(st.labels) == 18
    for s in specs:
        for ident in (s.force_identifier, s.point_identifier, s.torque_identifier):
            assert all(st.has(ident + c) for c in "xyz")
    loads = read_grf_mot(st, specs)
    # vertical (OpenSim Y) becomes world Z; body weight ~ 72.6 kg -> peaks above 1.0 BW
    fz_r = loads[0].f_W[:, 2]
    np.testing.assert_array_equal(fz_r, st.column("ground_force_vy"))
    np.testing.assert_array_equal(loads[0].f_W[:, 1], -st.column("ground_force_vz"))
    assert fz_r.max() > 700
    # double stance: both feet loaded above 20 N at once
    both = (loads[0].f_W[:, 2] > 20) & (loads[1].f_W[:, 2] > 20)
    assert both.sum() > 10
    cl = measured_contact_loads(loads)
    assert cl.bodies == ("calcn_r", "calcn_l") and cl.sides == ("r", "l")
    assert np.isnan(cl.p_WCp[~cl.in_contact]).all() and np.isfinite(cl.p_WCp[cl.in_contact]).all()


def test_external_loads_write_read(tmp_path):
    specs = [ExternalForceSpec("right", "calcn_r", "ground", "ground", "ground_force_1_v", "ground_force_1_p",
                               "ground_torque_1_")]
    p = write_external_loads(tmp_path / "el.xml", specs, data_file="t_grf.mot")
    back = read_external_loads(p)
    assert back[0].applied_to_body == "calcn_r" and back[0].torque_identifier == "ground_torque_1_"
    assert back[0].data_file == (tmp_path / "t_grf.mot").resolve()
    bad = [ExternalForceSpec("x", "calcn_r", "calcn_r", "ground", "f", "p", "")]
    st = tmp_path / "s.mot"
    write_storage(st, [0.0, 0.1], ["fx", "fy", "fz", "px", "py", "pz"], np.zeros((2, 6)), in_degrees=False)
    with pytest.raises(UnsupportedFileError, match="calcn_r"):
        read_grf_mot(st, bad)
    with pytest.raises(InputFileError, match="absent"):
        read_grf_mot(st, [ExternalForceSpec("y", "calcn_l", force_identifier="g")])


def test_subject01_setups(shared):
    ik = read_ik_setup(shared(SUBJ + "subject01_Setup_IK.xml"))
    folder = shared(SUBJ + "subject01_Setup_IK.xml").resolve().parent
    assert ik.model_file == folder / "subject01_simbody.osim" and ik.model_file.exists()
    assert ik.marker_file == folder / "subject01_walk1.trc" and ik.marker_file.exists()
    assert ik.time_range == (0.5, 2.5)
    assert ik.output_motion_file.name == "subject01_walk1_ik.mot"
    assert ik.marker_weights["R.ASIS"] == 10 and ik.marker_weights["Top.Head"] == 0.1
    assert {t.name for t in ik.coordinate_tasks} >= {"subtalar_angle_r", "mtp_angle_l"}
    # every weighted marker exists in the trial
    tr = read_trc(ik.marker_file)
    assert set(ik.marker_weights) <= set(tr.marker_names)
    idd = read_id_setup(shared(SUBJ + "subject01_Setup_InverseDynamics.xml"))
    assert idd.time_range == (0.4, 1.6) and idd.lowpass_cutoff_hz == 6.0
    assert idd.external_loads_file == folder / "subject01_walk1_grf.xml"
    assert idd.coordinates_file == folder / "subject01_walk1_ik.mot"
    assert idd.output_gen_force_file.name == "InverseDynamicsOutput.sto"


def test_id_setup_negative_cutoff_is_none_and_relative_paths(tmp_path):
    sub = tmp_path / "setup"
    sub.mkdir()
    (sub / "id.xml").write_text(
        "<OpenSimDocument><InverseDynamicsTool name='a'><model_file>../m.osim</model_file>"
        "<coordinates_file>q.mot</coordinates_file><time_range>0 1</time_range>"
        "<lowpass_cutoff_frequency_for_coordinates>-1</lowpass_cutoff_frequency_for_coordinates>"
        "</InverseDynamicsTool></OpenSimDocument>"
    )
    s = read_id_setup(sub / "id.xml")
    assert s.lowpass_cutoff_hz is None
    assert s.model_file.resolve() == (tmp_path / "m.osim").resolve()
    assert s.coordinates_file == (sub / "q.mot").resolve()
    (sub / "bad.xml").write_text("<OpenSimDocument><Inverse")
    with pytest.raises(InputFileError, match="not valid XML"):
        read_id_setup(sub / "bad.xml")
    with pytest.raises(InputFileError, match="InverseKinematicsTool"):
        read_ik_setup(sub / "id.xml")


def test_reference_storages_parse(shared):
    ik = read_storage(shared(SUBJ + "reference_opensim46/subject01_walk1_ik.mot"))
    assert ik.in_degrees and len(ik.times) == 121 and "knee_angle_r" in ik.labels
    idf = read_storage(shared(SUBJ + "reference_opensim46/subject01_walk1_id.sto"))
    assert not idf.in_degrees and len(idf.times) == 76
    ref = read_storage(shared("c3d/walking/std_cop_walking2_grfs.sto"))
    assert ref.labels[:3] == ("f1_1", "f1_2", "f1_3") and len(ref.times) == 101
    normal = read_storage(shared("opensim/gait2392_motions/normal.mot"))
    assert len(normal.times) == 51 and normal.in_degrees


def test_trc_static_trial_keeps_opensim_convention(shared):
    st = read_trc(shared(SUBJ + "subject01_static.trc"))
    np.testing.assert_array_equal(st.provenance.R_WL, R_WO)
    forced = read_trc(shared(SUBJ + "subject01_walk1.trc"), vertical_axis="+y", forward_axis="-x")
    base = read_trc(shared(SUBJ + "subject01_walk1.trc"))
    np.testing.assert_allclose(forced.p_WM[..., 0], -base.p_WM[..., 0])
