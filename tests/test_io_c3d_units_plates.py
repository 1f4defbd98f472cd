"""C3D variants: no POINT:UNITS (markers in metres; plates without markers), analog-only plates.

Files are written with ezc3d from the shared ``TYPE-2.C3D`` (one type-2 plate, 13 markers, mm) or from
scratch; each is read back and compared with the quantities it was made from.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from gaitopt.io.c3d import read_c3d

E = "c3d/edge/"


def _read(path):
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        tr = read_c3d(path)
    return tr, [str(x.message) for x in w]


def _analog_only(ezc3d, src, *, units, metres=False):
    """TYPE-2.C3D with its markers removed; optionally every length (corners, origin, moment channels) in m."""
    c = ezc3d.c3d(str(src))
    T = c["data"]["points"].shape[2]
    c["data"]["points"] = np.zeros((4, 0, T))
    del c["data"]["meta_points"]
    c["parameters"]["POINT"]["LABELS"]["value"] = []
    c["parameters"]["POINT"]["DESCRIPTIONS"]["value"] = []
    c["parameters"]["POINT"]["UNITS"]["value"] = units
    if metres:
        fp = c["parameters"]["FORCE_PLATFORM"]
        fp["CORNERS"]["value"] = np.asarray(fp["CORNERS"]["value"], float) / 1000.0
        fp["ORIGIN"]["value"] = np.asarray(fp["ORIGIN"]["value"], float) / 1000.0
        an = np.array(c["data"]["analogs"], float)
        an[0, 3:6] /= 1000.0  # moment channels N·mm -> N·m
        c["data"]["analogs"] = an
    return c


def test_analog_only_plates_read_like_the_file_with_markers(shared, tmp_path):
    """A C3D with force plates and no markers: the plates are read (vertical from their normals) and
    equal those of the same file with its markers."""
    ezc3d = pytest.importorskip("ezc3d")
    src = shared(E + "TYPE-2.C3D")
    ref = read_c3d(src)
    c = _analog_only(ezc3d, src, units=["mm"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c.write(str(tmp_path / "plates_only.c3d"))
    tr, msgs = _read(tmp_path / "plates_only.c3d")
    assert tr.p_WM.shape == (len(ref.times), 0, 3) and tr.marker_names == ()
    assert len(tr.forceplates) == len(ref.forceplates) == 1
    a, b = tr.forceplates[0], ref.forceplates[0]
    np.testing.assert_allclose(a.corners_W, b.corners_W, atol=1e-9)
    np.testing.assert_allclose(a.f_W, b.f_W, atol=1e-6)
    ok = np.isfinite(b.p_WCp).all(axis=1)
    assert ok.sum() > 100
    np.testing.assert_allclose(a.p_WCp[ok], b.p_WCp[ok], atol=1e-9)
    assert not any("POINT:UNITS" in m for m in msgs)


@pytest.mark.parametrize("metres", [False, True])
def test_no_point_units_and_no_markers_unit_from_the_plates_size(shared, tmp_path, metres):
    """No POINT:UNITS and no markers: the unit comes from the plates' size (0.46 x 0.51 m plate: 688 in mm,
    0.69 in m), with a warning; plates in m and in mm read the same."""
    ezc3d = pytest.importorskip("ezc3d")
    src = shared(E + "TYPE-2.C3D")
    ref = read_c3d(src).forceplates[0]
    c = _analog_only(ezc3d, src, units=[""], metres=metres)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c.write(str(tmp_path / "nounits.c3d"))
    tr, msgs = _read(tmp_path / "nounits.c3d")
    unit = "m" if metres else "mm"
    assert tr.provenance.units["points"] == unit
    assert any("POINT:UNITS is missing" in m and f"inferred {unit} from the force plates' size" in m for m in msgs)
    fp = tr.forceplates[0]
    np.testing.assert_allclose(fp.corners_W, ref.corners_W, atol=1e-6)
    np.testing.assert_allclose(fp.f_W, ref.f_W, atol=1e-3)
    ok = np.isfinite(ref.p_WCp).all(axis=1) & (ref.f_W[:, 2] > 100.0)
    np.testing.assert_allclose(fp.p_WCp[ok], ref.p_WCp[ok], atol=1e-5)


def test_no_point_units_markers_in_metres_inferred_from_the_cloud(tmp_path):
    """A walking marker set written in metres with POINT:UNITS empty: inferred m from the cloud's size."""
    ezc3d = pytest.importorskip("ezc3d")
    rate, T = 100.0, 150
    t = np.arange(T) / rate
    body = {"HEAD": (0.0, 0.0, 1.70), "LASI": (0.1, 0.12, 1.0), "RASI": (0.1, -0.12, 1.0), "SACR": (-0.1, 0.0, 1.0),
            "LKNE": (0.0, 0.1, 0.5), "RKNE": (0.0, -0.1, 0.5), "LANK": (0.0, 0.1, 0.08), "RANK": (0.0, -0.1, 0.08)}
    names = list(body)
    P = np.zeros((T, len(names), 3))
    for j, n in enumerate(names):
        x, y, z = body[n]
        P[:, j] = np.column_stack([1.2 * t + x, np.full(T, y), np.full(T, z)])
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [rate]
    c["parameters"]["POINT"]["LABELS"]["value"] = names
    c["parameters"]["POINT"]["UNITS"]["value"] = [""]
    pts = np.ones((4, len(names), T))
    pts[:3] = np.transpose(P, (2, 1, 0))
    c["data"]["points"] = pts
    c.write(str(tmp_path / "m.c3d"))
    tr, msgs = _read(tmp_path / "m.c3d")
    assert tr.provenance.units["points"] == "m"
    assert any("POINT:UNITS is missing" in m and "inferred m from the marker cloud" in m for m in msgs)
    np.testing.assert_allclose(tr.p_WM, P, atol=1e-5)


def test_dead_and_saturated_plate_channels_are_named():
    # a zeroed Fz or Mx channel and an Fz clipped at 500 N read without a word (PiG_Motion3_FF with its channels
    # damaged: the clipped plate showed only as a mass 66.7 against 74.0 kg, the zeroed ones not at all)
    from gaitopt.io.c3d import _channel_faults

    rate = 1000.0
    t = np.arange(1500) / rate
    rng = np.random.default_rng(1)
    stance = (t > 0.3) & (t < 0.95)
    fz = np.where(stance, 700 * np.sin(np.pi * np.clip((t - 0.3) / 0.65, 0, 1)) ** 0.7, 0.0) + rng.normal(0, 0.4, t.size)
    fx = 0.15 * np.gradient(fz) * 50 + rng.normal(0, 0.2, t.size)
    ch = np.column_stack([fx, fx * 0.3, fz, fz * 0.05, fz * 0.02, fx * 0.01])
    labels = ["Fx1", "Fy1", "Fz1", "Mx1", "My1", "Mz1"]
    loaded = np.linalg.norm(ch[:, :3], axis=1) > 100.0
    assert _channel_faults(ch, labels, loaded, rate, 0.0) == []  # a working plate: nothing
    dead = ch.copy()
    dead[:, 3] = 0.0
    (msg,) = _channel_faults(dead, labels, loaded, rate, 0.0)
    assert msg.startswith("analog channel Mx1 reads a constant (0)")
    clipped = ch.copy()
    clipped[:, 2] = np.round(np.minimum(clipped[:, 2], 500.0), 1)
    (msg,) = _channel_faults(clipped, labels, np.linalg.norm(clipped[:, :3], axis=1) > 100.0, rate, 0.0)
    assert "Fz1 holds its largest value (500)" in msg and "saturated" in msg
    # a peak held within one ADC step for a few ms, as a working channel's is, is not saturation
    quantised = ch.copy()
    quantised[:, 2] = np.round(quantised[:, 2] / 2.0) * 2.0
    assert _channel_faults(quantised, labels, loaded, rate, 0.0) == []


def test_a_dead_moment_channel_in_a_c3d_is_warned(shared, tmp_path):
    ezc3d = pytest.importorskip("ezc3d")
    src = shared(E + "TYPE-2.C3D")
    c = ezc3d.c3d(str(src))
    ch = int(np.asarray(c["parameters"]["FORCE_PLATFORM"]["CHANNEL"]["value"])[3, 0]) - 1  # the plate's Mx
    an = np.array(c["data"]["analogs"], float)
    an[0, ch] = 0.0
    c["data"]["analogs"] = an
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c.write(str(tmp_path / "dead_mx.c3d"))
    _, msgs = _read(tmp_path / "dead_mx.c3d")
    assert any("force plate 1: analog channel MX1 reads a constant (" in m for m in msgs), msgs
    _, msgs = _read(src)
    assert not any("analog channel" in m for m in msgs)
