"""load_model dispatch (shipped names, .osim, .sdf/.urdf), Model helpers, and ``gaitopt model info``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gaitopt.cli import main
from gaitopt.errors import InputFileError, ModelError, UnsupportedFileError
from gaitopt.model import MarkerSpec, load_model, shipped_names

DATA = Path(__file__).parent / "data_osim"

SDF = """<?xml version="1.0"?>
<sdf version="1.9"><model name="arm">
<link name="base"><inertial><mass>1</mass><inertia><ixx>0.01</ixx><iyy>0.01</iyy><izz>0.01</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial></link>
<link name="upper"><pose>0 0 -0.3 0 0 0</pose><inertial><mass>2</mass><inertia><ixx>0.02</ixx><iyy>0.02</iyy><izz>0.01</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial></link>
<joint name="fix" type="fixed"><parent>world</parent><child>base</child></joint>
<joint name="shoulder" type="revolute"><parent>base</parent><child>upper</child><pose relative_to="upper">0 0 0.3 0 0 0</pose>
  <axis><xyz>0 1 0</xyz><limit><lower>-1</lower><upper>2</upper></limit></axis></joint>
<frame name="marker_ELB" attached_to="upper"><pose relative_to="upper">0 0 -0.3 0 0 0</pose></frame>
<frame name="marker_SHO" attached_to="base"><pose relative_to="base">0 0.1 0 0 0 0</pose></frame>
</model></sdf>"""


def test_sdf_file_coordinates_markers_joint_centres(tmp_path):
    p = tmp_path / "arm.sdf"
    p.write_text(SDF)
    m = load_model(p)
    assert m.coordinate_names == ("shoulder",) and m.coordinate_units == ("rad",)
    assert m.coordinate_limits()["shoulder"] == (-1.0, 2.0)
    assert set(m.marker_names) == {"ELB", "SHO"}
    P = m.marker_positions(np.array([np.pi / 2]))
    # elbow 0.6 m below the shoulder axis at q=0; rotating +90° about +Y swings it to -X
    assert np.allclose(P[m.marker_index("ELB")], [-0.6, 0, 0], atol=1e-12)
    jc = m.joint_centers(np.zeros(1))
    assert np.allclose(jc["shoulder"], [0, 0, 0], atol=1e-12)
    assert m.total_mass == pytest.approx(3.0)
    sub = load_model(p, markerset="ELB")
    assert sub.marker_names == ("ELB",)


def test_load_model_errors(tmp_path):
    with pytest.raises(ModelError, match="neither a shipped model"):
        load_model("no_such_model")
    txt = tmp_path / "model.txt"
    txt.write_text("x")
    with pytest.raises(UnsupportedFileError, match=r"\.osim, \.sdf or \.urdf"):
        load_model(txt)
    with pytest.raises(InputFileError, match="not found"):
        load_model(tmp_path / "gone.sdf")
    with pytest.raises(ModelError, match="shipped models only"):
        load_model(DATA / "leg_30000.osim", height_m=1.8)
    broken = tmp_path / "broken.sdf"
    broken.write_text("<sdf version='1.9'><model name='x'><link name='a'/><joint name='j' type='revolute'><parent>a</parent></joint></model></sdf>")
    with pytest.raises(InputFileError, match="broken.sdf"):
        load_model(broken)


def test_shipped_names_dispatch_to_humanoid():
    names = shipped_names()
    assert "humanoid" in names
    m = load_model("humanoid", height_m=1.80, mass_kg=80.0)
    assert m.total_mass == pytest.approx(80.0, rel=1e-9)
    assert "knee_angle_r" in m.coordinate_names and set(m.contacts) == {"r", "l"}
    # joint centres carry the OpenSim joint names, as for imported .osim models
    osim = load_model(DATA / "leg_30000.osim")
    assert {"hip_r", "knee_r", "ankle_r"} <= set(m.joint_center_names) & set(osim.joint_center_names)
    jc = m.joint_centers(m.default_q)
    assert jc["hip_r"][2] > jc["knee_r"][2] > jc["ankle_r"][2] and jc["hip_r"][1] < 0 < jc["hip_l"][1]


def test_with_markers_subset_replace_add():
    m = load_model(DATA / "leg_30000.osim")
    sub = m.with_markers(keep=["TOE", "ASIS"])
    assert sub.marker_names == ("TOE", "ASIS") and sub.plant is m.plant
    p_full = m.marker_positions(m.default_q)
    assert np.allclose(sub.marker_positions(m.default_q), p_full[[m.marker_index("TOE"), m.marker_index("ASIS")]])
    moved = m.with_markers([MarkerSpec("ASIS", "pelvis", np.array([0.0, 0.0, 0.2])), MarkerSpec("NEW", "tibia_r", np.zeros(3))], replace=False)
    assert moved.marker_names[-1] == "NEW" and len(moved.markers) == len(m.markers) + 1
    assert np.allclose(moved.markers[moved.marker_index("ASIS")].p_BM, [0, 0, 0.2])
    with pytest.raises(ModelError, match="NOPE"):
        m.with_markers(keep=["NOPE"])
    with pytest.raises(ModelError, match="no body"):
        m.with_markers([MarkerSpec("X", "nobody", np.zeros(3))])
    # Jacobians of a subset agree with the full set (grouping is order independent)
    q = m.default_q + 0.1
    _, J = m.marker_positions_and_jacobian(q)
    _, Js = sub.marker_positions_and_jacobian(q)
    assert np.allclose(Js, J[[m.marker_index("TOE"), m.marker_index("ASIS")]])


def test_cli_model_info_text_and_json(capsys):
    path = str(DATA / "coupler_knee_40000.osim")
    assert main(["model", "info", path]) == 0
    out = capsys.readouterr().out
    assert "total mass 30.890 kg" in out and "knee_angle_r_beta <- f(knee_angle_r)" in out
    assert "knee_angle_r" in out and "PAT" in out and "patella_r" in out
    assert main(["model", "info", path, "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["total_mass_kg"] == pytest.approx(30.89)
    coords = {c["name"]: c for c in s["coordinates"]}
    assert coords["pelvis_ty"]["unit"] == "m" and coords["knee_angle_r"]["upper"] == pytest.approx(2.0944)
    assert coords["mtp_twist_r"]["locked"] is True
    assert {m["name"] for m in s["markers"]} >= {"PAT", "HEEL", "TOE"}
    assert main(["model", "info", "no_such_model"]) == 2
    assert "neither a shipped model" in capsys.readouterr().err
