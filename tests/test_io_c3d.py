"""C3D reading: every shared file behaves as documented; plates against OpenSim's reference; lab axes."""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from gaitopt.errors import InputFileError, UnsupportedFileError
from gaitopt.io import read_c3d, read_storage, read_trial

W = "c3d/walking/"
E = "c3d/edge/"

# file -> (expected outcome, expectations). Outcome "loads" or an exception class and message regex.
EXPECTED = {
    W + "PiG_Motion3_FF.c3d": ("loads", dict(T=293, rate=100.0, plates=3, events=12, vertical="+z")),
    W + "PiG_Calibration-FlatFoot-One.c3d": ("loads", dict(T=1, rate=100.0, plates=2, vertical="+z")),
    W + "Vicon_analysis.c3d": ("loads", dict(T=694, rate=120.0, plates=3, events=17, vertical="+z")),
    W + "walking2.c3d": ("loads", dict(T=1249, rate=250.0, plates=2, M=44, vertical="+z")),
    W + "pc_real.c3d": ("loads", dict(T=89, plates=2, vertical="+z")),
    W + "gait-pig.c3d": ("loads", dict(T=142, plates=2, events=9, vertical="+z")),
    E + "Eb015pi.c3d": ("loads", dict(T=450, plates=2, vertical="+z")),
    E + "Eb015pr.c3d": ("loads", dict(T=450, plates=2, vertical="+z")),
    E + "Eb015vi.c3d": ("loads", dict(T=450, plates=2, vertical="+z")),
    E + "Eb015vr.c3d": ("loads", dict(T=450, plates=2, vertical="+z")),
    E + "TYPE-2.C3D": ("loads", dict(T=199, plates=1, vertical="+z")),
    E + "TYPE-4.C3D": ("loads", dict(T=199, plates=1, vertical="+z")),
    E + "TYPE-3.c3d": ("loads", dict(T=515, plates=4, vertical="+z")),
    E + "evart.c3d": ("loads", dict(T=243, M=22, plates=0, vertical="+z", warn=r"FORCE_PLATFORM:CHANNEL")),
    E + "gait-pig-nz.c3d": ("loads", dict(T=301, plates=3, vertical="+z")),
    E + "giant.c3d": ("loads", dict(plates=0, all_missing=True, warn=r"missing in every frame")),
    E + "561xxa01_anonym.C3D": ("loads", dict(T=361, plates=0, vertical="+y", warn=r"18 analog values per frame .* not read")),
    E + "duplicate_labels.c3d": ("loads", dict(T=1050, plates=0, warn=r"duplicate marker labels")),
    E + "sgi_int.c3d": (UnsupportedFileError, r"unsupported processor type MIPS"),
    E + "bad_parameter_section.c3d": (InputFileError, r"bad_parameter_section\.c3d: corrupt"),
    E + "Empty.c3d": (InputFileError, r"Empty\.c3d: C3D file is empty"),
    E + "Dance.c3d": ("loads", dict(T=499, M=40, plates=0, warn=r"ANALOG:OFFSET stored as floats .* read as the integers")),
    E + "phasespace_sample.c3d": (InputFileError, r"phasespace_sample\.c3d: .*no frames"),
}


def test_expectation_table_covers_every_shared_c3d(shared_data):
    found = {str(p.relative_to(shared_data)) for p in (shared_data / "c3d").rglob("*") if p.suffix.lower() == ".c3d"}
    assert found == set(EXPECTED), f"files without expectations: {found ^ set(EXPECTED)}"


@pytest.mark.parametrize("rel", sorted(EXPECTED))
def test_every_shared_c3d_behaves_as_documented(shared, rel):
    path = shared(rel)
    outcome, exp = EXPECTED[rel]
    if outcome != "loads":
        with pytest.raises(outcome, match=exp):
            read_c3d(path)
        return
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        tr = read_trial(path)
    msgs = " | ".join(str(w.message) for w in rec)
    if "warn" in exp:
        assert re.search(exp["warn"], msgs), msgs
    if "T" in exp:
        assert tr.n_frames == exp["T"]
    if "M" in exp:
        assert len(tr.marker_names) == exp["M"]
    if "rate" in exp:
        assert tr.rate_hz == exp["rate"]
    assert len(tr.forceplates) == exp["plates"]
    if "events" in exp:
        assert len(tr.events) == exp["events"]
    if "vertical" in exp:
        assert tr.provenance.lab_vertical_axis == exp["vertical"]
    assert len(set(tr.marker_names)) == len(tr.marker_names)
    np.testing.assert_allclose(np.diff(tr.times), 1.0 / tr.rate_hz, rtol=1e-9)
    if exp.get("all_missing"):
        assert np.isnan(tr.p_WM).all()
        return
    # world frame: markers above the floor and below 2.5 m (robust percentiles: real data have outliers)
    z = tr.p_WM[..., 2][np.isfinite(tr.p_WM[..., 2])]
    assert np.percentile(z, 5) > -0.1 and np.percentile(z, 95) < 2.5
    for fp in tr.forceplates:
        _check_plate(tr, fp)


def _check_plate(tr, fp):
    """Physical checks of one plate: corners flat at z~0, CoP inside the plate, reaction points up."""
    assert np.ptp(fp.corners_W[:, 2]) < 0.01 and abs(fp.corners_W[:, 2].mean()) < 0.05
    loaded = fp.f_W[:, 2] > fp.threshold_n
    assert np.isnan(fp.p_WCp[~loaded]).all() and np.isfinite(fp.p_WCp[loaded]).all()
    assert (fp.free_moment[~loaded] == 0).all()
    if loaded.sum() > 5 and fp.f_W[:, 2].max() > 200:
        lo, hi = fp.corners_W.min(axis=0), fp.corners_W.max(axis=0)
        firm = fp.f_W[:, 2] > 100.0  # CoP is noisy at the edges of contact
        inside = ((fp.p_WCp[firm, :2] > lo[:2] - 0.02) & (fp.p_WCp[firm, :2] < hi[:2] + 0.02)).all(axis=1)
        assert inside.mean() > 0.98, f"plate {fp.index}: CoP outside the plate in {(~inside).sum()} samples"
        # reaction force points up: the vertical force is far more positive than negative
        assert fp.f_W[:, 2].max() > 5 * max(0.0, -fp.f_W[:, 2].min())
    assert fp.f_W_resampled.shape == (tr.n_frames, 3)


def test_eb015_variants_are_the_same_trial(shared):
    trials = [read_c3d(shared(E + f"Eb015{v}.c3d")) for v in ("pi", "pr", "vi", "vr")]
    ref = trials[0]
    for tr in trials[1:]:
        assert tr.marker_names == ref.marker_names
        same_nan = np.isnan(tr.p_WM) == np.isnan(ref.p_WM)
        assert same_nan.all()
        ok = np.isfinite(ref.p_WM)
        d_mm = np.abs(tr.p_WM[ok] - ref.p_WM[ok]) * 1000.0
        # float files hold float32 values: above 2048 mm their spacing is 2.4e-4 mm, so the files
        # themselves differ by up to half of it; elsewhere they agree within 1e-4 mm.
        half_ulp_mm = 0.5 * np.spacing(np.abs(ref.p_WM[ok] * 1000.0).astype(np.float32)).astype(float)
        assert (d_mm <= np.maximum(1e-4, half_ulp_mm * 1.01)).all()
        assert (d_mm <= 1e-4).mean() > 0.99
        for a, b in zip(tr.forceplates, ref.forceplates):
            np.testing.assert_allclose(a.f_W, b.f_W, atol=1e-3)


def test_type2_and_type4_plates_agree(shared):
    a = read_c3d(shared(E + "TYPE-2.C3D")).forceplates[0]
    b = read_c3d(shared(E + "TYPE-4.C3D")).forceplates[0]
    assert (a.plate_type, b.plate_type) == (2, 4)
    assert np.abs(a.f_W - b.f_W).max() < 10.0
    assert a.f_W[:, 2].max() > 300  # the comparison is over a real loading


@pytest.fixture(scope="module")
def walking2(shared):
    return (read_c3d(shared(W + "walking2.c3d"), remove_baseline=False),
            read_c3d(shared(W + "walking2.c3d")),
            read_storage(shared(W + "std_cop_walking2_grfs.sto")))


def test_walking2_matches_opensim_reference(walking2):
    raw, _, ref = walking2
    R_LW = raw.provenance.R_WL.T
    for fp in raw.forceplates:
        i = fp.index
        k = np.rint((ref.times - fp.times[0]) * fp.rate_hz).astype(int)
        f_L = (fp.f_W @ R_LW.T)[k]
        p_L_mm = (fp.p_WCp @ R_LW.T)[k] * 1000.0
        tau_nmm = fp.free_moment[k] * 1000.0
        f_ref = np.column_stack([ref.column(f"f{i}_{c}") for c in (1, 2, 3)])
        p_ref = np.column_stack([ref.column(f"p{i}_{c}") for c in (1, 2, 3)])
        m_ref = np.column_stack([ref.column(f"m{i}_{c}") for c in (1, 2, 3)])
        loaded = f_ref[:, 2] > fp.threshold_n
        assert loaded.sum() >= 8
        assert np.abs(f_L - f_ref)[loaded].max() < 0.5
        assert np.abs(p_L_mm - p_ref)[loaded].max() < 1.0
        assert np.abs(tau_nmm - m_ref[:, 2])[loaded].max() < 1.0  # N·mm
        assert np.abs(m_ref[loaded, 2]).max() > 1000  # a real free moment was compared


def test_walking2_baseline_removal_is_the_unloaded_offset(walking2):
    raw, clean, _ = walking2
    for a, b in zip(raw.forceplates, clean.forceplates):
        assert b.baseline_W is not None and a.baseline_W is None
        # removal shifts the whole record by one constant wrench
        np.testing.assert_allclose(a.f_W - b.f_W, np.broadcast_to(b.baseline_W[:3], a.f_W.shape), atol=1e-9)
        # the raw plates read -14 N and -20 N unloaded; after removal the unloaded plate reads ~0
        assert -25 < b.baseline_W[2] < -10
        quiet = b.f_W[:, 2] < b.threshold_n
        assert abs(np.median(b.f_W[quiet, 2])) < 0.5


def test_type3_unloaded_offsets_removed(shared):
    raw = read_c3d(shared(E + "TYPE-3.c3d"), remove_baseline=False)
    clean = read_c3d(shared(E + "TYPE-3.c3d"))
    assert [p.plate_type for p in clean.forceplates] == [3, 3, 2, 2]
    medians_raw = [np.median(p.f_W[:, 2]) for p in raw.forceplates]
    assert min(medians_raw) < -150  # the documented -80 .. -212 N offsets
    for p in clean.forceplates:
        assert abs(np.median(p.f_W[:, 2])) < 5.0
        assert p.f_W[:, 2].max() > 400


def test_resampled_plate_matches_native_and_keeps_impulse(walking2):
    _, tr, _ = walking2
    fp = tr.forceplates[0]
    native_at_frames = np.array([np.interp(tr.times, fp.times, fp.f_W[:, k]) for k in range(3)]).T
    # the anti-aliasing filter removes only content above ~100 Hz: the vertical force is unchanged within a few N
    err = np.abs(fp.f_W_resampled[:, 2] - native_at_frames[:, 2])
    assert np.median(err) < 2.0 and err.max() < 0.1 * fp.f_W[:, 2].max()
    imp_native = np.trapezoid(fp.f_W[:, 2], fp.times) if hasattr(np, "trapezoid") else np.trapz(fp.f_W[:, 2], fp.times)
    imp_res = np.trapezoid(fp.f_W_resampled[:, 2], tr.times) if hasattr(np, "trapezoid") else np.trapz(fp.f_W_resampled[:, 2], tr.times)
    assert abs(imp_res - imp_native) < 0.01 * abs(imp_native)
    loaded = fp.f_W_resampled[:, 2] > fp.threshold_n
    assert np.isfinite(fp.p_WCp_resampled[loaded]).all() and np.isnan(fp.p_WCp_resampled[~loaded]).all()


def test_events_subject_and_model_outputs(shared):
    tr = read_c3d(shared(W + "PiG_Motion3_FF.c3d"))
    kinds = [(e.side, e.kind) for e in tr.events]
    assert kinds.count(("L", "foot_strike")) == 3 and kinds.count(("R", "foot_off")) == 3
    assert all(tr.times[0] - 0.5 <= e.time_s <= tr.times[-1] + 0.5 for e in tr.events)
    assert tr.subject.mass_kg == pytest.approx(74.0) and tr.subject.height_m == pytest.approx(1.76)
    assert "LKneeAnglesV" in tr.model_outputs["angles"]
    assert "LKneeAnglesV" not in tr.marker_names and "LASI" in tr.marker_names
    # the first foot strike falls where a plate starts being loaded (within 2 frames)
    onsets = [iv[0] for fp in tr.forceplates for iv in fp.contact_intervals()]
    strikes = [e.time_s for e in tr.events if e.kind == "foot_strike"]
    near = [min(abs(s - o) for o in onsets) for s in strikes]
    assert min(near) < 2.0 / tr.rate_hz


def test_nonzero_first_frame_sets_time_axis(shared):
    tr = read_c3d(shared(E + "gait-pig-nz.c3d"))
    assert tr.times[0] == pytest.approx(299 / 120.0)
    fp = tr.forceplates[0]
    assert fp.times[0] == pytest.approx(tr.times[0])
    assert len(tr.events) == 7 and all(tr.times[0] - 1 < e.time_s < tr.times[-1] + 1 for e in tr.events)


def test_prefix_and_duplicate_labels(shared):
    tr = read_c3d(shared(W + "gait-pig.c3d"))
    assert not any(n.startswith("A22:") for n in tr.marker_names)
    with pytest.warns(UserWarning, match="duplicate marker labels"):
        d = read_c3d(shared(E + "duplicate_labels.c3d"))
    names = d.marker_names
    # its copies are never in the same frame (a labelling split): merged, each label once
    assert len(names) == len(set(names)) and "T8" in names and not any(re.search(r"_(dup)?\d+$", n) for n in names)
    assert read_c3d(shared(E + "duplicate_labels.c3d")).marker_names == names  # deterministic


def _rotated_copy(src, out, R_L2L1):
    """Write a copy of a C3D with points and plate corners rotated (the analog data stay in plate axes)."""
    ezc3d = pytest.importorskip("ezc3d")
    c = ezc3d.c3d(str(src))
    n, na = c["data"]["points"].shape[1], c["data"]["analogs"].shape[1]
    c["parameters"]["POINT"]["LABELS"]["value"] = c["parameters"]["POINT"]["LABELS"]["value"][:n]
    for k in ("DESCRIPTIONS", "SCALE", "OFFSET", "UNITS", "LABELS"):
        c["parameters"]["ANALOG"][k]["value"] = c["parameters"]["ANALOG"][k]["value"][:na]
    P = c["data"]["points"]
    P[:3] = np.einsum("ij,jmt->imt", R_L2L1, P[:3])
    c["data"]["points"] = P
    C = np.array(c["parameters"]["FORCE_PLATFORM"]["CORNERS"]["value"])
    c["parameters"]["FORCE_PLATFORM"]["CORNERS"]["value"] = np.einsum("ij,jkn->ikn", R_L2L1, C)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c.write(str(out))
    return out


@pytest.mark.parametrize("R, up", [
    (np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]]), "+y"),   # Y-up lab
    (np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]]), "+x"),   # X-up lab
    (np.array([[-1.0, 0, 0], [0, 1, 0], [0, 0, -1]]), "-z"),  # Z-down lab
])
def test_vertical_axis_detected_and_world_result_invariant(shared, tmp_path, R, up):
    src = shared(W + "pc_real.c3d")
    a = read_c3d(src)
    b = read_c3d(_rotated_copy(src, tmp_path / "rot.c3d", R))
    assert b.provenance.lab_vertical_axis == up
    np.testing.assert_allclose(b.p_WM, a.p_WM, atol=1e-9)
    for pa, pb in zip(a.forceplates, b.forceplates):
        np.testing.assert_allclose(pb.f_W, pa.f_W, atol=1e-9)
        np.testing.assert_allclose(pb.p_WCp, pa.p_WCp, atol=1e-9)
    # an override is honoured
    c = read_c3d(tmp_path / "rot.c3d", vertical_axis=up, forward_axis=None)
    assert c.provenance.lab_vertical_axis == up


def test_walking_direction_is_world_x(shared):
    for rel in (W + "PiG_Motion3_FF.c3d", W + "gait-pig.c3d", W + "Vicon_analysis.c3d", E + "TYPE-2.C3D"):
        tr = read_c3d(shared(rel))
        ok = np.isfinite(tr.p_WM).all(axis=2)
        disp = [tr.p_WM[np.flatnonzero(ok[:, m])[-1], m] - tr.p_WM[np.flatnonzero(ok[:, m])[0], m]
                for m in range(len(tr.marker_names)) if ok[:, m].sum() > 1]
        D = np.median(disp, axis=0)
        assert D[0] > 0.5 and abs(D[0]) > 3 * abs(D[1]), rel


def test_overrides_and_truncated_file(shared, tmp_path):
    src = shared(W + "pc_real.c3d")
    tr = read_c3d(src, vertical_axis="+z", forward_axis="+x")
    np.testing.assert_array_equal(tr.provenance.R_WL, np.eye(3))
    data = src.read_bytes()
    (tmp_path / "cut.c3d").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputFileError, match="truncated"):
        read_c3d(tmp_path / "cut.c3d")
    with pytest.raises(InputFileError, match="not found"):
        read_c3d(tmp_path / "absent.c3d")
    with pytest.raises(UnsupportedFileError, match=r"\.xyz"):
        read_trial(tmp_path / "x.xyz")


def test_child_crash_and_hang_become_clean_errors(shared, tmp_path, monkeypatch):
    import gaitopt.io.c3d as c3d_mod

    src = shared(W + "pc_real.c3d")
    crash = tmp_path / "crash.py"
    crash.write_text("import os, signal\nos.kill(os.getpid(), signal.SIGSEGV)\n")
    monkeypatch.setattr(c3d_mod, "_CHILD", crash)
    with pytest.raises(InputFileError, match=r"pc_real\.c3d: the C3D reader \(ezc3d\) crashed .*signal 11"):
        read_c3d(src)
    hang = tmp_path / "hang.py"
    hang.write_text("import time\ntime.sleep(60)\n")
    monkeypatch.setattr(c3d_mod, "_CHILD", hang)
    with pytest.raises(InputFileError, match=r"took more than 1 s"):
        read_c3d(src, timeout_s=1.0)


def test_a_reader_child_that_cannot_import_its_reader_is_retried_once_and_then_named(shared, tmp_path, monkeypatch):
    """A child whose import of ezc3d fails reports an environment problem, not a corrupt file: the read is tried once
    more in a new child (a transient failure reads the file), and a second failure says what failed."""
    import gaitopt.io.c3d as c3d_mod

    src = shared(W + "pc_real.c3d")
    calls = tmp_path / "calls"
    # fails its first run with the ModuleNotFoundError a child without ezc3d reports, then runs the real child
    flaky = tmp_path / "flaky.py"
    flaky.write_text(
        "import os, pickle, runpy, sys\n"
        f"calls = {str(calls)!r}\n"
        "n = len(open(calls).read()) if os.path.exists(calls) else 0\n"
        "open(calls, 'a').write('x')\n"
        "if n == 0:\n"
        "    pickle.dump({'error': 'ModuleNotFoundError', 'message': \"No module named 'ezc3d'\"}, open(sys.argv[2], 'wb'))\n"
        "    sys.exit(0)\n"
        f"sys.argv[0] = {str(c3d_mod._CHILD)!r}\n"
        f"runpy.run_path({str(c3d_mod._CHILD)!r}, run_name='__main__')\n")
    expected = read_c3d(src)
    monkeypatch.setattr(c3d_mod, "_CHILD", flaky)
    again = read_c3d(src)
    assert calls.read_text() == "xx"
    np.testing.assert_array_equal(again.p_WM, expected.p_WM)
    broken = tmp_path / "broken.py"
    broken.write_text("import pickle, sys\n"
                      "pickle.dump({'error': 'ModuleNotFoundError', 'message': \"No module named 'ezc3d'\"}, open(sys.argv[2], 'wb'))\n")
    monkeypatch.setattr(c3d_mod, "_CHILD", broken)
    with pytest.raises(InputFileError, match=r"pc_real\.c3d: not read: .*could not import .*No module named 'ezc3d'.*twice; "
                                             r"check that ezc3d is installed") as e:
        read_c3d(src)
    assert "corrupt" not in str(e.value)


def test_all_missing_markers_load_then_a_stage_gets_a_clear_error(shared):
    from gaitopt.errors import MissingDataError

    with pytest.warns(UserWarning, match="missing in every frame"):
        tr = read_c3d(shared(E + "giant.c3d"))
    assert np.isnan(tr.p_WM).all()
    with pytest.raises(MissingDataError, match=r"giant\.c3d: markers missing in \(almost\) every frame: 100000"):
        tr.require_markers([tr.marker_names[0]])
    ok = read_c3d(shared(W + "pc_real.c3d"))
    assert ok.require_markers(["RTH1", "LTH1"]) == [ok.marker_names.index("RTH1"), ok.marker_names.index("LTH1")]
    with pytest.raises(MissingDataError, match="NOPE"):
        ok.require_markers(["NOPE"])


def test_walking2_markers_match_opensim_trc(shared):
    """OpenSim's own export of walking2's markers (every 10th frame, Z-up lab, 0.1 mm print precision)."""
    with pytest.warns(UserWarning, match="not Y-up"):
        ref = read_trial(shared(W + "std_walking2_markers.trc"))
    assert ref.provenance.lab_vertical_axis == "+z"
    tr = read_c3d(shared(W + "walking2.c3d"))
    k = np.rint((ref.times - tr.times[0]) * tr.rate_hz).astype(int)
    cols = [tr.marker_names.index(n) for n in ref.marker_names]
    ours = tr.p_WM[k][:, cols]
    np.testing.assert_array_equal(np.isnan(ours), np.isnan(ref.p_WM))
    assert np.nanmax(np.abs(ours - ref.p_WM)) <= 5.0e-5 + 1e-9


def test_subject_faces_world_x_in_walking_and_standing_trials(shared):
    """Independent of how the axis was found: the pelvis (ASIS ahead of PSIS/sacrum) faces world +X."""
    for rel in (W + "PiG_Calibration-FlatFoot-One.c3d", W + "PiG_Motion3_FF.c3d", W + "gait-pig.c3d",
                W + "walking2.c3d", W + "Vicon_analysis.c3d"):
        tr = read_c3d(shared(rel))
        a = [i for i, n in enumerate(tr.marker_names) if "ASI" in n.upper()]
        b = [i for i, n in enumerate(tr.marker_names) if "PSI" in n.upper() or "SACR" in n.upper()]
        d = np.nanmedian(np.nanmean(tr.p_WM[:, a], axis=1) - np.nanmean(tr.p_WM[:, b], axis=1), axis=0)
        assert d[0] > 0.1 and abs(d[1]) < 0.05, (rel, d)


def _synthetic_type2(shared, out, *, points_in_m=False):
    """Known GRF, CoP and free moment written as type-2 channels (C3D convention) into ``out``.

    Template: TYPE-2.C3D (one type-2 plate, 6 channels at 1200 Hz). Channels are the force and the
    moment about the transducer origin in plate axes (x = c1->c0, y = c3->c0 orthogonalised,
    z = x × y, pointing into the floor), with ORIGIN the vector from the transducer to the surface
    centre. A constant offset is added to every channel to check the unloaded-baseline removal.
    With ``points_in_m`` the points, CORNERS and ORIGIN are rescaled to metres (POINT:UNITS m) and the
    moment channels left in N·mm, as a converter that rescales the points and not the analog channels.
    Returns (R plate -> lab, f_L, p_L, tau, offset) in the lab frame, SI.
    """
    ezc3d = pytest.importorskip("ezc3d")
    src = shared(E + "TYPE-2.C3D")
    c = ezc3d.c3d(str(src), extract_forceplat_data=True)
    pf = c["data"]["platform"][0]
    corners = pf["corners"].T / 1000.0  # m
    origin = pf["origin"] / 1000.0  # as ezc3d uses it (z < 0)
    ex, ey = corners[0] - corners[1], corners[0] - corners[3]
    ez = np.cross(ex, ey)
    ey = np.cross(ez, ex)
    R = np.column_stack([v / np.linalg.norm(v) for v in (ex, ey, ez)])  # plate -> lab
    centre = corners.mean(axis=0)
    n_up = -R[:, 2]
    Ta = c["data"]["analogs"].shape[2]
    t = np.arange(Ta) / 1200.0
    s = np.clip((t - 1.0) / 1.2, 0.0, 1.0)  # stance from 1.0 s to 2.2 s
    load = np.sin(np.pi * s) ** 0.7 * (s > 0) * (s < 1)
    f_L = np.column_stack([80 * np.sin(2 * np.pi * s), 30 * np.cos(np.pi * s), 720 * load]) * (load > 0)[:, None]
    e1 = R[:, 0]
    e2 = np.cross(n_up, e1)
    p_L = centre + np.outer(0.18 * (s - 0.5), e1) + np.outer(0.03 * np.sin(np.pi * s), e2)
    tau = 3.0 * np.sin(2 * np.pi * s) * (load > 0)
    m_c_L = np.cross(p_L - centre, f_L) + tau[:, None] * n_up  # about the surface centre
    F_raw = f_L @ R  # R.T @ f per row
    M_raw = m_c_L @ R - np.cross(F_raw, origin)  # about the transducer
    offset = np.array([4.0, -3.0, -35.0, 1500.0, -800.0, 200.0])  # N and N·mm, constant
    an = np.column_stack([F_raw, M_raw * 1000.0]) + offset  # channels in N and N·mm
    c["data"]["analogs"] = an.T[None].astype(float)
    n, na = c["data"]["points"].shape[1], 6
    c["parameters"]["POINT"]["LABELS"]["value"] = c["parameters"]["POINT"]["LABELS"]["value"][:n]
    for k in ("DESCRIPTIONS", "SCALE", "OFFSET", "UNITS", "LABELS"):
        if k in c["parameters"]["ANALOG"]:
            c["parameters"]["ANALOG"][k]["value"] = c["parameters"]["ANALOG"][k]["value"][:na]
    if points_in_m:
        c["parameters"]["POINT"]["UNITS"]["value"] = ["m"]
        c["data"]["points"][:3] /= 1000.0
        fp = c["parameters"]["FORCE_PLATFORM"]
        c.add_parameter("FORCE_PLATFORM", "CORNERS", np.asarray(fp["CORNERS"]["value"], float) / 1000.0)
        c.add_parameter("FORCE_PLATFORM", "ORIGIN", np.asarray(fp["ORIGIN"]["value"], float) / 1000.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c.write(str(out))
    return R, f_L, p_L, tau, offset


def test_synthetic_type2_plate_exact_cop_free_moment_and_baseline(shared, tmp_path):
    """Known GRF, CoP and free moment written as type-2 channels come back exactly (:func:`_synthetic_type2`)."""
    R, f_L, p_L, tau, offset = _synthetic_type2(shared, tmp_path / "syn.c3d")
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # units right: no moment-unit correction
        tr = read_c3d(tmp_path / "syn.c3d")
    fp = tr.forceplates[0]
    assert fp.baseline_W is not None
    R_LW = tr.provenance.R_WL.T
    f_got = fp.f_W @ R_LW.T
    loaded = f_L[:, 2] > 100.0
    np.testing.assert_allclose(f_got, f_L, atol=1e-3)  # offset removed everywhere
    np.testing.assert_allclose((fp.p_WCp @ R_LW.T)[loaded], p_L[loaded], atol=1e-6)
    np.testing.assert_allclose(fp.free_moment[loaded], tau[loaded], atol=1e-4)
    # without baseline removal the constant offset stays in the force
    raw = read_c3d(tmp_path / "syn.c3d", remove_baseline=False).forceplates[0]
    off_L = (raw.f_W @ R_LW.T - f_L)
    np.testing.assert_allclose(off_L, np.broadcast_to(R @ offset[:3], off_L.shape), atol=1e-3)


def test_moment_channels_in_nmm_with_points_in_metres_are_read_in_nmm(shared, tmp_path):
    # points rescaled to metres, moment channels left in N·mm: read at face value every CoP lay tens of metres off the
    # plate (and the ID's foot moments 1000x); the CoP says which unit the channels are in
    R, f_L, p_L, tau, _ = _synthetic_type2(shared, tmp_path / "m.c3d", points_in_m=True)
    with pytest.warns(UserWarning, match=r"m\.c3d: force plate 1: with its moment channels in Nm .*the CoP of its loads lies "
                                         r"\d+ m from the plate's centre .*read in N·mm"):
        tr = read_c3d(tmp_path / "m.c3d")
    fp = tr.forceplates[0]
    R_LW = tr.provenance.R_WL.T
    loaded = f_L[:, 2] > 100.0
    np.testing.assert_allclose((fp.p_WCp @ R_LW.T)[loaded], p_L[loaded], atol=1e-6)
    np.testing.assert_allclose(fp.free_moment[loaded], tau[loaded], atol=1e-4)
    assert any("moment channels read in N·mm" in n for n in tr.provenance.notes)


def test_points_only_c3d_written_by_ezc3d_y_up_walking_minus_z(tmp_path):
    """A C3D with no analog data, in metres, Y up, walking along -Z: axes found from the markers alone."""
    ezc3d = pytest.importorskip("ezc3d")
    rate, T = 100.0, 200
    t = np.arange(T) / rate
    # body points (forward offset, height, lateral offset) in a subject frame: X forward, Z up, Y left
    body = {"HEAD": (0.0, 1.70, 0.0), "LASI": (0.1, 1.0, 0.12), "RASI": (0.1, 1.0, -0.12), "SACR": (-0.1, 1.0, 0.0),
            "LKNE": (0.0, 0.5, 0.1), "RKNE": (0.0, 0.5, -0.1), "LANK": (0.0, 0.08, 0.1), "RANK": (0.0, 0.08, -0.1)}
    names = list(body)
    P_S = np.zeros((T, len(names), 3))
    for j, n in enumerate(names):
        fx, h, ly = body[n]
        swing = 0.3 * np.sin(2 * np.pi * 1.0 * t + (0 if n[0] == "L" else np.pi)) if n.endswith(("ANK", "KNE")) else 0
        P_S[:, j] = np.column_stack([1.2 * t + fx + swing, np.full(T, ly), np.full(T, h)])
    # lab: Y up, walking along -Z, so lab = (x_L, y_L, z_L) = (-y_S, z_S, -x_S)
    P_L = np.stack([-P_S[..., 1], P_S[..., 2], -P_S[..., 0]], axis=-1)
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [rate]
    c["parameters"]["POINT"]["LABELS"]["value"] = names
    c["parameters"]["POINT"]["UNITS"]["value"] = ["m"]
    pts = np.ones((4, len(names), T))
    pts[:3] = np.transpose(P_L, (2, 1, 0))
    c["data"]["points"] = pts
    c.write(str(tmp_path / "pts.c3d"))
    tr = read_c3d(tmp_path / "pts.c3d")
    assert tr.provenance.lab_vertical_axis == "+y"
    assert tr.forceplates == ()
    np.testing.assert_allclose(tr.p_WM, P_S, atol=1e-5)  # float32 storage


def test_kept_reader_child_reads_the_same_and_survives_crash_and_hang(shared, tmp_path, monkeypatch):
    """A batch worker's one reader child (gaitopt._c3d_spawn.keep_reader): the same data as a child per file,
    one process for several files, and a crash or hang of it gives the errors a child per file gives."""
    import gaitopt.io.c3d as c3d_mod
    from gaitopt import _c3d_spawn

    src = shared(W + "pc_real.c3d")
    ref = read_c3d(src)
    _c3d_spawn.keep_reader(True)
    try:
        a = read_c3d(src)
        pid = _c3d_spawn._SERVER["proc"].pid
        b = read_c3d(shared(W + "walking2.c3d"))
        assert _c3d_spawn._SERVER["proc"].pid == pid  # one child for both files
        np.testing.assert_array_equal(a.p_WM, ref.p_WM)
        np.testing.assert_array_equal(a.forceplates[0].f_W, ref.forceplates[0].f_W)
        assert a.marker_names == ref.marker_names and b.n_frames > 0
        crash = tmp_path / "crash.py"  # the serving child and a child per file alike die with SIGSEGV
        crash.write_text("import os, signal\nos.kill(os.getpid(), signal.SIGSEGV)\n")
        for mod in (c3d_mod, _c3d_spawn):
            monkeypatch.setattr(mod, "_CHILD" if mod is c3d_mod else "CHILD", str(crash))
        _c3d_spawn.keep_reader(False)  # a new serving child runs the crashing script
        _c3d_spawn.keep_reader(True)
        with pytest.raises(InputFileError, match=r"pc_real\.c3d: the C3D reader \(ezc3d\) crashed .*signal 11"):
            read_c3d(src)
        hang = tmp_path / "hang.py"
        hang.write_text("import time\ntime.sleep(60)\n")
        for mod in (c3d_mod, _c3d_spawn):
            monkeypatch.setattr(mod, "_CHILD" if mod is c3d_mod else "CHILD", str(hang))
        with pytest.raises(InputFileError, match=r"took more than 1 s"):
            read_c3d(src, timeout_s=1.0)
        assert _c3d_spawn._SERVER["proc"] is None  # stopped; the next read starts a new one
    finally:
        _c3d_spawn.keep_reader(False)


def test_kept_reader_child_removes_its_folder_when_its_worker_is_killed(shared, tmp_path):
    """A batch worker killed with SIGKILL runs no clean-up of its own: its reader child, seeing its requests'
    pipe close, removes the worker's ``gaitopt_c3d_*`` folder before it exits."""
    import signal
    import subprocess
    import sys
    import time

    src = shared(W + "pc_real.c3d")
    code = ("import sys, time\nfrom gaitopt import _c3d_spawn\nfrom gaitopt.io.c3d import read_c3d\n"
            "_c3d_spawn.keep_reader(True)\nread_c3d(sys.argv[1])\n"
            "print(_c3d_spawn._SERVER['dir'], _c3d_spawn._SERVER['proc'].pid, flush=True)\ntime.sleep(120)\n")
    p = subprocess.Popen([sys.executable, "-c", code, str(src)], stdout=subprocess.PIPE, text=True)
    try:
        folder, child = p.stdout.readline().split()
        assert Path(folder).is_dir() and Path(folder).name.startswith("gaitopt_c3d_")
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
        deadline = time.monotonic() + 30
        while Path(folder).exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not Path(folder).exists()
        stat = Path(f"/proc/{child}/stat")
        while time.monotonic() < deadline:  # and the child itself has ended (gone, or a zombie nobody reaps)
            try:
                if stat.read_text().rsplit(")", 1)[1].split()[0] == "Z":
                    break
            except (FileNotFoundError, ProcessLookupError):
                break
            time.sleep(0.05)
        else:
            raise AssertionError(f"reader child {child} still running")
    finally:
        if p.poll() is None:
            p.kill()


@pytest.mark.parametrize("rel, hdr, par, upper, knee, ankle", [
    ("561xxa01_anonym.C3D", 18, 0, "r should", "r knee 1", "r mall"),  # Intel float storage
    ("evart.c3d", 476, 448, "RSHO", "RKNE", "RANK"),  # DEC integer storage
])
def test_frames_read_with_the_header_layout_when_the_parameters_disagree(shared, rel, hdr, par, upper, knee, ankle):
    """The header gives more analog values per frame than the parameters (561xxa01: ANALOG:USED 0; evart: 28 channels
    x 16 samples where the frames hold 17), and the file's size fits the header. ezc3d's frames (from the parameters)
    are misaligned after the first; the markers are read with the header's frames instead, and say so."""
    with pytest.warns(UserWarning, match=rf"header gives {hdr} analog values per frame and the parameters {par} "):
        tr = read_c3d(shared(E + rel))
    z = {n: tr.p_WM[:, tr.marker_names.index(n), 2] for n in (upper, knee, ankle)}
    # a walking subject: shoulder above knee above ankle in every frame, each at a steady height (misread: 0.26-0.46 m sd)
    ok = np.isfinite(z[upper]) & np.isfinite(z[knee]) & np.isfinite(z[ankle])
    assert ok.mean() > 0.8
    assert np.all(z[upper][ok] > z[knee][ok]) and np.all(z[knee][ok] > z[ankle][ok])
    assert max(float(np.nanstd(z[n])) for n in (upper, knee)) < 0.05
    step = np.linalg.norm(np.diff(tr.p_WM[:, tr.marker_names.index(upper)], axis=0), axis=1)
    assert np.nanmedian(step) * tr.rate_hz < 3.0  # m/s: walking, not frames of unrelated numbers


def test_frames_that_jump_faster_than_a_runner_are_reported_as_misread(shared, monkeypatch):
    """Read as ezc3d frames it (the header layout switched off), 561xxa01's markers jump 128 m/s from frame to frame:
    the reader warns that the frames are probably misread; read right (and every other shared file) they move < 2 m/s."""
    import gaitopt.io._c3d_child as child
    from gaitopt.io import c3d as c3d_mod

    src = shared(E + "561xxa01_anonym.C3D")
    good = read_c3d(src)
    assert c3d_mod._median_marker_speed(good.p_WM, good.rate_hz) < 2.0
    monkeypatch.setattr(child, "_points_in_header_layout", lambda path, c: None)
    with pytest.warns(UserWarning, match=r"the markers move 1\d\d m/s from frame to frame .* probably misread"):
        bad = read_c3d(src, isolate=False)
    assert any("frames suspicious" in n for n in bad.provenance.notes)


@pytest.mark.parametrize("rel", ["c3d/walking/Vicon_analysis.c3d", "c3d/walking/walking2.c3d", "c3d/edge/TYPE-4.C3D",
                                 "c3d/edge/Eb015pi.c3d", "c3d/walking/gait-pig.c3d", "c3d/edge/TYPE-3.c3d"])
def test_type_2_3_and_4_plates_computed_as_ezc3d_does(shared, rel):
    # the reader child computes type 2/3/4 plates on the analog array at once (ezc3d's wrapper converts its samples one
    # call at a time: 0.44 s of Vicon_analysis' read); every quantity equals ezc3d's extraction (TYPE-3.c3d: types
    # 3, 3, 2, 2, its Kistler az0 negative as the convention has it)
    import ezc3d

    from gaitopt.io._c3d_child import _platforms_type_2_3_4 as _platforms_type_2_4

    path = str(shared(rel))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ours = _platforms_type_2_4(ezc3d.c3d(path))
        ref = ezc3d.c3d(path, extract_forceplat_data=True)["data"]["platform"]
    assert ours is not None and len(ours) == len(ref) > 0
    for a, b in zip(ours, ref):
        for k in ("unit_force", "unit_moment", "unit_position"):
            assert a[k] == b[k]
        for k in ("force", "moment", "center_of_pressure", "Tz", "corners", "origin", "cal_matrix"):
            A, B = np.asarray(a[k], float), np.asarray(b[k], float)
            assert A.shape == B.shape and np.array_equal(np.isfinite(A), np.isfinite(B)), k
            ok = np.isfinite(B)
            np.testing.assert_allclose(A[ok], B[ok], rtol=0, atol=1e-12 * max(np.abs(B[ok]).max(), 1.0), err_msg=k)


def test_kistler_plate_with_a_positive_az0_reads_as_the_same_plate(shared, tmp_path):
    # Kistler's az0 (the sensor plane below the surface) is negative by convention; a file writing it positive means
    # the same plate. ezc3d negates the whole ORIGIN there, a and b too: the CoP mirrored through the plate's centre
    # (up to 2.6 m off on a 3.6 m plate, the loads handed to the other foot)
    import ezc3d

    src = shared("c3d/edge/TYPE-3.c3d")
    c = ezc3d.c3d(str(src))
    o = np.array(c["parameters"]["FORCE_PLATFORM"]["ORIGIN"]["value"], float)
    assert (o[2, :2] < 0).all()  # its two Kistler plates
    o[2, :2] = -o[2, :2]
    c["parameters"]["FORCE_PLATFORM"]["ORIGIN"]["value"] = o
    c.write(str(tmp_path / "posz.c3d"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a, b = read_c3d(src), read_c3d(tmp_path / "posz.c3d")
    assert len(a.forceplates) == len(b.forceplates) == 4
    for pa, pb in zip(a.forceplates, b.forceplates):
        np.testing.assert_allclose(pb.f_W, pa.f_W, atol=1e-6)
        np.testing.assert_allclose(pb.p_WCp, pa.p_WCp, atol=1e-6, equal_nan=True)
        np.testing.assert_allclose(pb.free_moment, pa.free_moment, atol=1e-6, equal_nan=True)


def test_other_plate_types_are_left_to_ezc3d(shared):
    import ezc3d

    from gaitopt.io._c3d_child import _platforms_type_2_3_4 as _platforms_type_2_4

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert _platforms_type_2_4(ezc3d.c3d(str(shared("c3d/edge/561xxa01_anonym.C3D")))) is None  # type 1


def _analog_offset_record(b: bytes) -> tuple:
    """``(name_end, next-record offset, data start, n values)`` of the ANALOG:OFFSET record (int16) of C3D bytes."""
    import struct

    pos, groups = (b[0] - 1) * 512 + 4, {}
    while True:
        nlen, gid = struct.unpack_from("<bb", b, pos)
        assert nlen != 0 and gid != 0, "no ANALOG:OFFSET record"
        name_end = pos + 2 + abs(nlen)
        name = b[pos + 2:name_end].decode("latin-1").strip().upper()
        off = struct.unpack_from("<h", b, name_end)[0]
        q = name_end + 2
        if gid < 0:
            groups[-gid] = name
        elif groups.get(gid) == "ANALOG" and name == "OFFSET":
            assert struct.unpack_from("<b", b, q)[0] == 2
            ndim = b[q + 1]
            return name_end, off, q + 2 + ndim, int(np.prod(list(b[q + 2:q + 2 + ndim])))
        pos = name_end + off


def _with_int_offsets(b: bytes, values) -> bytes:
    """The C3D bytes with ANALOG:OFFSET set to ``values`` (ADC counts; ezc3d writes 0 and its analogs in units)."""
    import struct

    _, _, d0, n = _analog_offset_record(b)
    assert n == len(values)
    return b[:d0] + struct.pack(f"<{n}h", *values) + b[d0 + 2 * n:]


def _with_float_offsets(b: bytes) -> bytes:
    """The C3D bytes with ANALOG:OFFSET (int16) stored as 32-bit floats, as some writers do: the record grows by 2
    bytes per value, the records after it move up, the section's zero padding at its end shrinks by as much."""
    import struct

    name_end, off, d0, n = _analog_offset_record(b)
    pend = (struct.unpack_from("<H", b, 16)[0] - 1) * 512
    vals = struct.unpack_from(f"<{n}h", b, d0)
    q = name_end + 2
    grown = (b[:name_end] + struct.pack("<h", off + 2 * n) + bytes([4]) + b[q + 1:d0]
             + struct.pack(f"<{n}f", *map(float, vals)) + b[d0 + 2 * n:pend])
    assert grown[pend:] == bytes(2 * n), "no padding at the end of the parameter section"
    return grown[:pend] + b[pend:]


def test_float_analog_offsets_are_read_as_the_integers_they_are(shared, tmp_path):
    """ANALOG:OFFSET stored as floats (Dance.c3d's writer; ezc3d refuses it: "OFFSET parameter is not an INT") is read
    as the integer ADC counts it holds, with a warning naming it: the same plates as the file with integer offsets."""
    ezc3d = pytest.importorskip("ezc3d")
    _synthetic_type2(shared, tmp_path / "zero.c3d")
    counts = [3, -2, 40, 7, -11, 5]
    (tmp_path / "int.c3d").write_bytes(_with_int_offsets((tmp_path / "zero.c3d").read_bytes(), counts))
    (tmp_path / "float.c3d").write_bytes(_with_float_offsets((tmp_path / "int.c3d").read_bytes()))
    with pytest.raises(ValueError, match="OFFSET parameter is not an INT"):
        ezc3d.c3d(str(tmp_path / "float.c3d"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = read_c3d(tmp_path / "int.c3d")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        b = read_c3d(tmp_path / "float.c3d")
    assert any("ANALOG:OFFSET stored as floats" in str(w.message) and str(counts) in str(w.message) for w in caught)
    assert len(a.forceplates) == len(b.forceplates) == 1
    from gaitopt.io.c3d import _read_raw

    # the counts as ezc3d applies them (a constant channel offset leaves the plates themselves unchanged: the reader
    # removes the unloaded baseline)
    for f in ("int.c3d", "float.c3d"):
        raw = _read_raw(tmp_path / f, isolate=True, timeout_s=60)
        assert list(raw["parameters"]["ANALOG"]["OFFSET"]) == counts
    np.testing.assert_array_equal(a.p_WM, b.p_WM)
    for x, y in zip(a.forceplates, b.forceplates):
        np.testing.assert_array_equal(x.f_W, y.f_W)
        np.testing.assert_array_equal(np.nan_to_num(x.p_WCp), np.nan_to_num(y.p_WCp))
