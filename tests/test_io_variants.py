"""File variants written by other tools: TRC/MOT/STO headers with any white space, C3D without POINT:UNITS."""

from __future__ import annotations

import numpy as np
import pytest

from gaitopt.io import read_storage, read_trc, write_trc

SUBJ = "opensim/gait2392_subject01/"


def _trc_text(tmp_path):
    rng = np.random.default_rng(1)
    T, names = 20, ["R.ASIS", "L.ASIS", "V.Sacral"]
    p = rng.normal(0, 0.1, (T, 3, 3)) + [0.0, 1.0, 0.0]
    path = write_trc(tmp_path / "base.trc", np.arange(T) / 100.0, names, p, units="mm", rate_hz=100.0)
    return path.read_text(), p


@pytest.mark.parametrize("sep", ["\t\t", "\t \t", "   ", " \t  "])
def test_trc_header_rows_with_repeated_separators(tmp_path, sep):
    """The keyword and value rows are matched by keyword whatever separates them (an OpenSim example
    TRC with repeated tabs was read as Units '238' by a positional parser)."""
    text, p = _trc_text(tmp_path)
    lines = text.splitlines()
    lines[2] = sep.join(lines[2].split("\t"))  # keys single-tab, values otherwise: positions no longer line up
    lines[3] = "\t\t".join(t for t in lines[3].split("\t") if t)  # repeated tabs between the labels too
    f = tmp_path / "variant.trc"
    f.write_text("\n".join(lines) + "\n")
    tr = read_trc(f)
    assert tr.rate_hz == 100.0 and tr.marker_names == ("R.ASIS", "L.ASIS", "V.Sacral")
    ref = read_trc(tmp_path / "base.trc")
    np.testing.assert_allclose(tr.p_WM, ref.p_WM, atol=1e-9)


def test_trc_header_keys_in_another_order_and_case(tmp_path):
    text, _ = _trc_text(tmp_path)
    lines = text.splitlines()
    keys, vals = lines[1].split("\t"), lines[2].split("\t")
    order = list(reversed(range(len(keys))))
    lines[1] = "\t".join(keys[i].lower() if keys[i] == "Units" else keys[i] for i in order)
    lines[2] = "\t".join(vals[i] for i in order)
    f = tmp_path / "order.trc"
    f.write_text("\n".join(lines) + "\n")
    tr = read_trc(f)
    assert tr.provenance.units["points"] == "mm"
    np.testing.assert_allclose(tr.p_WM, read_trc(tmp_path / "base.trc").p_WM, atol=1e-9)


def test_subject01_trc_with_repeated_tab_header_reads_like_the_original(shared, tmp_path):
    src = shared(SUBJ + "subject01_walk1.trc")
    lines = src.read_text().splitlines()
    lines[2] = "\t\t".join(lines[2].split("\t"))
    f = tmp_path / "subject01_tabs.trc"
    f.write_text("\n".join(lines) + "\n")
    a, b = read_trc(src), read_trc(f)
    assert a.marker_names == b.marker_names and a.rate_hz == b.rate_hz
    np.testing.assert_array_equal(np.isnan(a.p_WM), np.isnan(b.p_WM))
    np.testing.assert_allclose(a.p_WM[np.isfinite(a.p_WM)], b.p_WM[np.isfinite(b.p_WM)])


@pytest.mark.parametrize("sep", ["\t\t", "  ", "\t"])
def test_storage_labels_and_rows_with_repeated_separators(tmp_path, sep):
    """OpenSim 3.x (``nRows``/``nColumns``) and 4.x (``version=1``) headers, values separated by repeated tabs or spaces."""
    for header in ("Coordinates\nversion=1\nnRows=2\nnColumns=3\ninDegrees=yes\nendheader",
                   "Coordinates\nnRows=2\nnColumns=3\ninDegrees=yes\nendheader"):
        rows = [["time", "knee_angle_r", "hip_flexion_r"], ["0.0", "1.5", "-2"], ["0.01", "2.5", "nan"]]
        text = header + "\n" + "\n".join(sep.join(r) for r in rows) + "\n"
        (tmp_path / "x.mot").write_text(text)
        s = read_storage(tmp_path / "x.mot")
        assert s.labels == ("knee_angle_r", "hip_flexion_r") and s.in_degrees
        np.testing.assert_array_equal(s.times, [0.0, 0.01])
        assert s.data[1, 0] == 2.5 and np.isnan(s.data[1, 1])


def test_c3d_without_point_units_is_judged_from_the_marker_cloud(shared):
    """561xxa01 has no POINT:UNITS: the unit is chosen from the size of the marker cloud, with a warning."""
    import warnings

    from gaitopt.io import read_trial

    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        tr = read_trial(shared("c3d/edge/561xxa01_anonym.C3D"))
    msgs = [str(x.message) for x in w]
    assert any("POINT:UNITS is missing" in m and "inferred mm" in m for m in msgs)
    assert tr.provenance.units["points"] == "mm"


def test_run_helen_hayes_trc_with_repeated_tab_header_end_to_end(tmp_path):
    """`gaitopt run` on a file this project has not seen: Helen Hayes labels (lower case, spaces, a
    shank wand), header values separated by repeated tabs; shipped model, no .osim."""
    import json

    from gaitopt.cli import main
    from gaitopt.frames import R_OW, apply_rotation
    from gaitopt.synthetic import make_walking_trial

    hh = {"LASI": "l asis", "RASI": "r asis", "SACR": "sacrum", "LTHI": "l thigh", "RTHI": "r thigh", "LKNE": "l knee 1",
          "RKNE": "r knee 1", "LTIB": "l bar 2", "RTIB": "r bar 2", "LANK": "l mall", "RANK": "r mall", "LHEE": "l heel",
          "RHEE": "r heel", "LTOE": "l met", "RTOE": "r met"}
    tr = make_walking_trial(noise_m=0.002, duration_s=1.2).trial
    keep = [i for i, n in enumerate(tr.marker_names) if n in hh]
    f = write_trc(tmp_path / "hh.trc", tr.times, [hh[tr.marker_names[i]] for i in keep], apply_rotation(R_OW, tr.p_WM[:, keep]),
                  rate_hz=tr.rate_hz)
    lines = f.read_text().splitlines()
    lines[2] = "\t\t".join(lines[2].split("\t"))
    f.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    assert main(["run", str(f), "--out", str(out), "--quiet", "--no-replay", "--mass", "72"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["model"]["marker_protocol"] == "Helen Hayes/Davis" and s["model"]["marker_labels_mapped"]["r knee 1"] == "RKNE"
    assert s["marker_rms_m"] <= 0.015
