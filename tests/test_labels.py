"""Marker-label normaliser and protocol aliases (gaitopt.model.labels) and their use by calibration."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gaitopt.model.labels import PROTOCOLS, match_labels, normalise, split_side


@pytest.mark.parametrize("label", ["Subject01:LASI", "s1_LASI", "LASI", "lasi", " LASI "])
def test_prefixes_case_and_spaces_reach_the_plug_in_gait_label(label):
    assert match_labels([label]).mapping == {label: "LASI"}


@pytest.mark.parametrize("label", ["L.ASIS", "l asis", "LASIS", "L_ASIS", "ASIS_L", "Left ASIS", "left-asis"])
def test_asis_spellings_reach_the_left_asis(label):
    assert match_labels([label]).mapping[label] in ("LASI", "L.ASIS")  # L.ASIS is gait2392's own label


def test_normalise_and_side():
    assert normalise("Subject01:L.ASIS") == "lasis" and normalise("r knee 1") == "rknee1"
    assert ("r", "knee1") in split_side("r knee 1") and ("l", "asis") in split_side("ASIS_L")


def test_protocols_recognised_by_their_spelling():
    hh = ["l asis", "r asis", "sacrum", "l thigh", "r thigh", "l knee 1", "r knee 1", "l bar 2", "r bar 2", "l mall", "r mall", "l met", "r met"]
    pig = ["LASI", "RASI", "LPSI", "RPSI", "LTHI", "RTHI", "LKNE", "RKNE", "LTIB", "RTIB", "LANK", "RANK", "LHEE", "RHEE", "LTOE", "RTOE"]
    isb = ["L_IAS", "R_IAS", "L_IPS", "R_IPS", "L_FLE", "R_FLE", "L_FAL", "R_FAL", "L_FCC", "R_FCC", "L_FM2", "R_FM2"]
    raj = ["LASI", "RASI", "LPSI", "RPSI", "RLFC", "RMFC", "RLMAL", "RMMAL", "RCAL", "RTOE", "RMT5", "RTH1", "RTH2", "RTB1"]
    cast = ["RASIS", "LASIS", "RPSIS", "LPSIS", "RGT", "RLE", "RME", "RHF", "RTT", "RLM", "RMM", "RCA", "RFM", "RVM"]
    g23 = ["R.ASIS", "L.ASIS", "V.Sacral", "R.Thigh.Upper", "R.Knee.Lat", "R.Knee.Med", "R.Ankle.Lat", "R.Heel", "R.Toe.Tip"]
    for labels, prot in ((hh, "Helen Hayes/Davis"), (pig, "Plug-in Gait/CGM"), (isb, "Qualisys/ISB"), (raj, "OpenSim Rajagopal/Hamner"),
                         (cast, "CAST/IOR"), (g23, "OpenSim gait2392/Cleveland")):
        m = match_labels(labels)
        assert m.protocol == prot, (prot, m.protocol_counts)
        assert prot in PROTOCOLS
    m = match_labels(hh)
    assert m.mapping["l knee 1"] == "LKNE" and m.mapping["r mall"] == "RANK" and m.mapping["sacrum"] == "SACR"
    assert "l bar 2" in m.unmatched  # a wand: placed from the data, not by name
    r = match_labels(raj)
    assert r.mapping["RMMAL"] == "R_TAM" and r.mapping["RCAL"] == "RHEE" and r.mapping["RLFC"] == "RKNE"
    assert {"RTH1", "RTH2", "RTB1"} <= set(r.unmatched)


def test_exact_labels_win_and_each_placement_is_used_once():
    m = match_labels(["RKNE", "RLFC", "R.Knee.Lat", "RTOE", "RMT2"])
    assert m.mapping["RKNE"] == "RKNE" and m.mapping["R.Knee.Lat"] == "R.Knee.Lat" and m.mapping["RTOE"] == "RTOE"
    assert "RLFC" in m.unmatched and "RMT2" in m.unmatched
    assert len(set(m.mapping.values())) == len(m.mapping)


def test_unlabelled_and_model_outputs_are_not_mapped():
    m = match_labels(["*12", "PELO", "LFEO", "LASI"])
    assert m.mapping == {"LASI": "LASI"}


HH = {"LASI": "l asis", "RASI": "r asis", "SACR": "sacrum", "LTHI": "l thigh", "RTHI": "r thigh", "LKNE": "l knee 1", "RKNE": "r knee 1",
      "LTIB": "l bar 2", "RTIB": "r bar 2", "LANK": "l mall", "RANK": "r mall", "LHEE": "l heel", "RHEE": "r heel", "LTOE": "l met", "RTOE": "r met"}


@pytest.fixture(scope="module")
def walking():
    from gaitopt.synthetic import make_walking_trial

    return make_walking_trial(noise_m=0.002, duration_s=1.2).trial


@pytest.mark.parametrize("kind", ["helen_hayes", "prefixed"])
def test_relabelled_trial_calibrates_with_the_shipped_model(walking, kind, tmp_path):
    """A Plug-in Gait trial relabelled with Helen Hayes labels (lower case, spaces, a wand of no
    anatomical placement) or with a Nexus subject prefix calibrates and tracks as the original."""
    from gaitopt.kinematics import calibrate, solve_ik, summarize

    tr = walking
    if kind == "helen_hayes":
        keep = [i for i, n in enumerate(tr.marker_names) if n in HH]
        names = tuple(HH[tr.marker_names[i]] for i in keep)
    else:
        keep = list(range(len(tr.marker_names)))
        names = tuple("Subject01:" + n for n in tr.marker_names)
    t2 = dataclasses.replace(tr, marker_names=names, p_WM=tr.p_WM[:, keep])
    cal = calibrate("humanoid", t2)
    assert cal.info["protocol"] == ("Helen Hayes/Davis" if kind == "helen_hayes" else "Plug-in Gait/CGM")
    assert set(cal.model.marker_names) <= set(names)
    if kind == "helen_hayes":
        assert cal.info["label_map"]["l knee 1"] == "LKNE"
        assert cal.info["attached_markers"]["r bar 2"]["body"] == "tibia_r"
    kin = solve_ik(cal.model, t2)
    assert summarize(kin)["mean_rms_m"] < 0.005  # 2 mm noise
    from gaitopt.kinematics import load_calibrated

    _, js = cal.save(tmp_path / "cal")
    back = load_calibrated(js)
    assert back.marker_names == cal.model.marker_names
    np.testing.assert_allclose(back.marker_positions(kin.q[:3]), cal.model.marker_positions(kin.q[:3]), atol=1e-9)
