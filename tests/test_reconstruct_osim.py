"""``model_consistent.osim``: the input .osim with the consistent reconstruction's masses and trunk CoM."""

from __future__ import annotations

import json
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data_osim"
_MASS_TAGS = {"mass", "mass_center", "inertia", "inertia_xx", "inertia_yy", "inertia_zz", "inertia_xy", "inertia_xz", "inertia_yz"}


def _adjusted(model, scale=1.04, shift=(0.011, -0.017, 0.004)):
    """What the reconstruction's body-parameter update does: every mass and inertia scaled, the trunk CoM moved."""
    from gaitopt.kinematics.trunk import trunk_body

    trunk = trunk_body(model)
    ch = {b: (scale * m, c + (np.asarray(shift) if b == trunk else 0.0), scale * I) for b in model.body_names for m, c, I in [model.body_inertia(b)]}
    return model.with_body_inertias(ch), trunk


def _without_mass_properties(path):
    root = ET.parse(path).getroot()
    for b in root.iter("Body"):
        for e in [e for e in b if e.tag in _MASS_TAGS]:
            b.remove(e)
    return ET.tostring(root)


@pytest.mark.parametrize("name", ["leg_30000.osim", "coupler_knee_40000.osim"])
def test_written_osim_reads_back_with_the_adjusted_parameters(name, tmp_path):
    from gaitopt.model.osim import load_osim
    from gaitopt.reconstruct import write_consistent_osim

    src = DATA / name
    m0 = load_osim(src)
    m1, trunk = _adjusted(m0)
    out = write_consistent_osim(src, m1, tmp_path / "model_consistent.osim")
    back = load_osim(out)
    assert back.total_mass == pytest.approx(1.04 * m0.total_mass, rel=1e-12)
    assert back.total_mass == pytest.approx(m1.total_mass, rel=1e-12)
    for b in m0.body_names:
        for got, want in zip(back.body_inertia(b), m1.body_inertia(b)):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(back.body_inertia(trunk)[1] - m0.body_inertia(trunk)[1], [0.011, -0.017, 0.004], atol=1e-12)
    # Everything but the mass properties is as in the input (joints, markers, coordinates, comments' removal aside).
    assert _without_mass_properties(out) == _without_mass_properties(src)
    assert back.coordinate_names == m0.coordinate_names and back.marker_names == m0.marker_names


def test_written_osim_refuses_a_model_from_another_file(tmp_path):
    from gaitopt.errors import ModelError
    from gaitopt.model.osim import load_osim
    from gaitopt.reconstruct import write_consistent_osim

    other = load_osim(DATA / "leg_30000.osim")
    with pytest.raises(ModelError, match="not in the model"):
        write_consistent_osim(DATA / "coupler_knee_40000.osim", other.with_body_inertias({}), tmp_path / "x.osim")


@pytest.fixture(scope="module")
def subject01_consistent(shared, tmp_path_factory):
    """``gaitopt run --consistent`` on OpenSim's subject01_walk1 with its scaled .osim (about 20 s)."""
    from gaitopt.cli import main

    d = "opensim/gait2392_subject01"
    out = tmp_path_factory.mktemp("s01c") / "run"
    rc = main(["run", str(shared(f"{d}/subject01_walk1.trc")), "--model", str(shared(f"{d}/subject01_simbody.osim")),
               "--forces", str(shared(f"{d}/subject01_walk1_grf.mot")), "--out", str(out), "--quiet", "--no-replay", "--consistent"])
    assert rc == 0
    return out, json.loads((out / "summary.json").read_text())["consistent"]["parameters"], shared(f"{d}/subject01_simbody.osim")


def test_run_writes_model_consistent_osim_gaitopt_reads_back(subject01_consistent):
    from gaitopt.model.osim import load_osim

    out, p, src = subject01_consistent
    back, m0 = load_osim(out / "model_consistent.osim"), load_osim(src)
    assert back.total_mass == pytest.approx(p["total_mass_kg"]["after"], rel=1e-9)
    assert p["total_mass_kg"]["before"] == pytest.approx(m0.total_mass, rel=1e-9)
    want = np.asarray(p["trunk_com_before_m"]) + np.asarray(p["trunk_com_offset_m"])
    np.testing.assert_allclose(back.body_inertia(p["trunk_body"])[1], want, atol=1e-9)
    for b in m0.body_names:  # every other body: the same CoM, mass scaled by the one factor
        assert back.body_inertia(b)[0] == pytest.approx(p["mass_scale"] * m0.body_inertia(b)[0], rel=1e-9)
        if b != p["trunk_body"]:
            np.testing.assert_allclose(back.body_inertia(b)[1], m0.body_inertia(b)[1], atol=1e-12)


def test_model_consistent_osim_loads_in_opensim_with_the_reported_parameters(subject01_consistent, opensim_python):
    out, p, _ = subject01_consistent
    code = ("import json, sys, opensim\n"
            "m = opensim.Model(sys.argv[1]); s = m.initSystem()\n"
            "c = m.getBodySet().get(sys.argv[2]).getMassCenter()\n"
            "print(json.dumps({'mass': m.getTotalMass(s), 'com': [c.get(i) for i in range(3)]}))\n")
    r = subprocess.run([opensim_python, "-c", code, str(out / "model_consistent.osim"), p["trunk_body"]], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    print("opensim", got, "gaitopt", p["total_mass_kg"], p["trunk_com_before_m"], p["trunk_com_offset_m"])
    assert got["mass"] == pytest.approx(p["total_mass_kg"]["after"], rel=1e-9)
    np.testing.assert_allclose(got["com"], np.asarray(p["trunk_com_before_m"]) + np.asarray(p["trunk_com_offset_m"]), atol=1e-9)


OSIM_ID = r'''
import sys, opensim as osim
model, mot, xml, out = sys.argv[1:5]
tool = osim.InverseDynamicsTool()
tool.setModelFileName(model); tool.setCoordinatesFileName(mot); tool.setExternalLoadsFileName(xml)
tool.setLowpassCutoffFrequency(-1)  # no filter: OpenSim differentiates the written coordinates as they are
ex = osim.ArrayStr(); ex.append("Muscles"); tool.setExcludedForces(ex)
sto = osim.Storage(mot)
tool.setStartTime(sto.getFirstTime()); tool.setEndTime(sto.getLastTime())
tool.setResultsDir(out); tool.setOutputGenForceFileName("id_opensim.sto")
tool.run()
'''


def test_opensim_id_on_the_consistent_outputs_gives_gaitopt_residuals(subject01_consistent, opensim_python, tmp_path):
    """Independent check of issue #14: OpenSim 4.6's own ID tool (no low-pass filter, its quintic GCV splines) on
    ik_consistent.mot + grf_consistent.xml + model_consistent.osim reproduces id_consistent.sto, pelvis residuals
    included.  Measured: every column within 5e-9 N / N·m; with central differences instead of the spline OpenSim's
    pelvis residual force was 7.09 N RMS (peak 50.6 N) where gaitopt reported 3.19 N (peak 4.6 N)."""
    from gaitopt.io import read_storage

    out, _, _ = subject01_consistent
    script = tmp_path / "osim_id.py"
    script.write_text(OSIM_ID)
    # run in the outputs' folder: the ExternalLoads file names its data file relative to itself
    r = subprocess.run([opensim_python, str(script), str(out / "model_consistent.osim"), "ik_consistent.mot", "grf_consistent.xml", str(tmp_path)],
                       capture_output=True, text=True, timeout=600, cwd=out)
    assert r.returncode == 0, r.stderr[-2000:]
    osim_id, ours = read_storage(tmp_path / "id_opensim.sto"), read_storage(out / "id_consistent.sto")
    np.testing.assert_allclose(osim_id.times, ours.times, atol=1e-6)
    inner = slice(1, -1)
    F = {}
    for name, s in (("opensim", osim_id), ("gaitopt", ours)):
        F[name] = np.linalg.norm(np.column_stack([np.asarray(s.column(f"pelvis_t{a}_force"), float) for a in "xyz"]), axis=1)[inner]
    rms = {k: float(np.sqrt(np.mean(v**2))) for k, v in F.items()}
    print("pelvis residual force RMS", rms, "peaks", {k: float(v.max()) for k, v in F.items()})
    assert rms["opensim"] == pytest.approx(rms["gaitopt"], rel=1e-3, abs=1e-3)
    assert F["opensim"].max() == pytest.approx(F["gaitopt"].max(), rel=1e-3, abs=1e-3)
    for c in ours.labels:  # every generalised force, residuals and joint moments alike
        a, b = np.asarray(ours.column(c), float)[inner], np.asarray(osim_id.column(c), float)[inner]
        np.testing.assert_allclose(b, a, atol=1e-3 + 1e-4 * np.max(np.abs(a)), err_msg=c)


def test_run_segment_masses_option_names_a_wrong_body(shared, tmp_path, capsys):
    """``gaitopt run --segment-masses`` implies --consistent and passes the bodies to the reconstruction; a body the
    model does not have ends with exit 2 and one line naming the option and the model's bodies."""
    from gaitopt.cli import main

    d = "opensim/gait2392_subject01"
    rc = main(["run", str(shared(f"{d}/subject01_walk1.trc")), "--model", str(shared(f"{d}/subject01_simbody.osim")),
               "--forces", str(shared(f"{d}/subject01_walk1_grf.mot")), "--out", str(tmp_path / "o"), "--quiet", "--no-replay",
               "--segment-masses", "femur_r,thigh_x"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "--segment-masses" in err and "thigh_x" in err and "femur_r" in err.split("its bodies are")[1]
    assert not (tmp_path / "o" / "summary.json").exists()


def test_segment_masses_option_parsing():
    import argparse

    from gaitopt.cli._run import _consistent_options
    from gaitopt.errors import InputFileError

    assert _consistent_options(argparse.Namespace(segment_masses=None)) is None
    assert _consistent_options(argparse.Namespace(segment_masses="all")) == {"segment_masses": "all"}
    assert _consistent_options(argparse.Namespace(segment_masses=" femur_r, femur_l ")) == {"segment_masses": ("femur_r", "femur_l")}
    with pytest.raises(InputFileError, match="--segment-masses"):
        _consistent_options(argparse.Namespace(segment_masses=" , "))
