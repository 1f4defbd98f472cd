"""Files and summary of the consistent reconstruction (OpenSim formats)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from gaitopt.dynamics import write_id_storage
from gaitopt.errors import InputFileError, ModelError
from gaitopt.frames import STANDARD_GRAVITY
from gaitopt.grf import write_grf
from gaitopt.io.files import atomic_write_text
from gaitopt.kinematics.io import write_ik_outputs

__all__ = ["write_consistent", "consistent_summary", "residual_stats", "write_consistent_osim"]


def residual_stats(joint_loads, frames=None) -> dict:
    """Pelvis residual magnitudes over some frames, with the issue's normalisations.

    Parameters
    ----------
    joint_loads : gaitopt.dynamics.types.JointLoads
    frames : ndarray of bool, shape (T,), optional
        Frames to use (default all).

    Returns
    -------
    dict
        ``n_frames``, ``force_rms_n``, ``force_peak_n``, ``moment_rms_nm``, ``moment_peak_nm``,
        ``force_rms_percent_bw``, ``force_peak_percent_peak_external``,
        ``moment_rms_percent_peak_external_x_1m`` (None where undefined).
    """
    T = len(joint_loads.times)
    sel = np.ones(T, bool) if frames is None else np.asarray(frames, bool)
    F = np.linalg.norm(joint_loads.residual_force_W[sel], axis=1)
    M = np.linalg.norm(joint_loads.residual_moment_W[sel], axis=1)
    bw = joint_loads.body_mass_kg * STANDARD_GRAVITY
    pk = float(joint_loads.info.get("peak_external_force_n") or 0.0)
    if not len(F):
        return {"n_frames": 0}
    out = {"n_frames": int(sel.sum()), "force_rms_n": float(np.sqrt(np.mean(F**2))), "force_peak_n": float(F.max()),
           "moment_rms_nm": float(np.sqrt(np.mean(M**2))), "moment_peak_nm": float(M.max())}
    out["force_rms_percent_bw"] = 100 * out["force_rms_n"] / bw
    out["force_peak_percent_peak_external"] = 100 * out["force_peak_n"] / pk if pk > 0 else None
    out["moment_rms_percent_peak_external_x_1m"] = 100 * out["moment_rms_nm"] / pk if pk > 0 else None
    return out


def consistent_summary(recon, *, before=None, frames=None) -> dict:
    """The ``consistent`` block of ``summary.json``.

    Parameters
    ----------
    recon : gaitopt.reconstruct.types.Reconstruction
    before : gaitopt.dynamics.types.JointLoads, optional
        Inverse dynamics of the input kinematics with the same loads source (plain IK + measured or
        estimated GRF), for the residuals before.
    frames : ndarray of bool, shape (T,), optional
        Frames for the residual statistics (e.g. those where every foot in contact is on a plate);
        the first and last frame are always left out (their accelerations are one-sided).

    Returns
    -------
    dict
        ``residuals`` (``before``/``after``, see :func:`residual_stats`), ``marker_rms_m``
        (``before``/``after``), ``coordinate_rms_change`` (deg or m per coordinate), ``parameters``,
        ``solve_time_s``, ``converged``, ``stationarity_certified`` (the last QP solved to its minimum, its active set
        settled; False: the iteration ended on the small full step of a QP whose active set did not settle),
        ``iterations``, ``eom_penalty_continuation`` (None, or the penalty continuation's scale, steps and first solve's
        residual when the first solve ended stationary off the equations of motion), ``held_coordinates``.
    """
    T = recon.kinematics.n_frames
    sel = np.ones(T, bool) if frames is None else np.asarray(frames, bool).copy()
    sel[[0, -1]] = False
    res = {"after": residual_stats(recon.joint_loads, sel)}
    if before is not None:
        res["before"] = residual_stats(before, sel)
    i = recon.info
    return {"residuals": res, "residual_frames": "interior frames" + ("" if frames is None else " selected by the caller"),
            "marker_rms_m": i["marker_rms_m"], "coordinate_rms_change": i["coordinate_rms_change"],
            "coordinate_rms_change_units": i["coordinate_rms_change_units"], "max_rotation_rms_change_deg": i["max_rotation_rms_change_deg"],
            "parameters": recon.parameters, "solve_time_s": i["solve_time_s"], "converged": i["converged"],
            "stationarity_certified": i.get("stationarity_certified"), "iterations": i["iterations"],
            "eom_penalty_continuation": i.get("eom_penalty_continuation"),
            "held_coordinates": i.get("held_coordinates", []), "options": i.get("options", {})}


def write_consistent(recon, out_dir: str | os.PathLike) -> list:
    """Write ``ik_consistent.mot``, ``marker_errors_consistent.sto``, ``grf_consistent.mot`` + ``.xml`` and ``id_consistent.sto``.

    Parameters
    ----------
    recon : gaitopt.reconstruct.types.Reconstruction
    out_dir : str or path-like
        Existing folder.

    Returns
    -------
    list of pathlib.Path
        The files written.  ``ik_consistent.mot`` has OpenSim coordinate columns (degrees);
        its numerical second differences are the accelerations the solve balanced.
    """
    out = Path(out_dir)
    files = list(write_ik_outputs(recon.kinematics, recon.model, out / "ik_consistent.mot", out / "marker_errors_consistent.sto"))
    g = write_grf(recon.loads, out, stem="grf_consistent")
    files += list(g) if isinstance(g, (tuple, list)) else [g]
    files.append(write_id_storage(out / "id_consistent.sto", recon.joint_loads, list(recon.model.coordinate_units)))
    return files


_INERTIA_KEYS = ("inertia_xx", "inertia_yy", "inertia_zz", "inertia_xy", "inertia_xz", "inertia_yz")


def write_consistent_osim(source_osim: str | os.PathLike, model, path: str | os.PathLike) -> Path:
    """Write ``model_consistent.osim``: the input ``.osim`` with the body masses, centres of mass and inertias of ``model``.

    Only the ``<mass>``, ``<mass_center>`` and inertia elements (``<inertia>``, or OpenSim 3.x's ``<inertia_xx>`` ...)
    of the bodies with mass in the file are rewritten; everything else (joints, markers, geometry, comments) is kept
    as read by :mod:`xml.etree.ElementTree`.  The values are ``model.body_inertia(body)`` (mass kg, CoM m and
    inertia about the CoM kg·m², body frame: the OpenSim body frame, as :func:`gaitopt.model.osim.load_osim` builds it).

    Parameters
    ----------
    source_osim : str or path-like
        The ``.osim`` the model was loaded from.
    model : gaitopt.model.model.Model
        The adjusted model (``Reconstruction.model``), loaded from ``source_osim``.
    path : str or path-like
        Output ``.osim`` (written atomically).

    Returns
    -------
    pathlib.Path

    Raises
    ------
    gaitopt.errors.InputFileError
        ``source_osim`` is missing or not XML.
    gaitopt.errors.ModelError
        A body with mass in the file is not in ``model`` (the model was not loaded from this file).
    """
    import xml.etree.ElementTree as ET

    src = Path(os.fspath(source_osim))
    if not src.is_file():
        raise InputFileError(f"{src}: model file not found (needed to write model_consistent.osim)")
    try:
        tree = ET.parse(src, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    except ET.ParseError as e:
        raise InputFileError(f"{src}: not a readable .osim (XML) file: {e}") from None

    def num(v) -> str:
        return repr(float(v))

    names = set(model.body_names)
    for objects in tree.getroot().iter("BodySet"):
        for b in objects.iter("Body"):
            name, me = b.get("name"), b.find("mass")
            if me is None or float(me.text or 0.0) <= 0.0:
                continue
            if name not in names:
                raise ModelError(f"{src}: body {name!r} is not in the model {model.name!r}: write model_consistent.osim from the model loaded from this file")
            m, c, I = model.body_inertia(name)
            me.text = num(m)
            ce = b.find("mass_center")
            if ce is None:
                ce = ET.SubElement(b, "mass_center")
            ce.text = " ".join(num(v) for v in c)
            six = (I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2])
            ie = b.find("inertia")
            if ie is not None or b.find("inertia_xx") is None:
                if ie is None:
                    ie = ET.SubElement(b, "inertia")
                ie.text = " ".join(num(v) for v in six)
            else:
                for k, v in zip(_INERTIA_KEYS, six):
                    e = b.find(k)
                    if e is None:
                        e = ET.SubElement(b, k)
                    e.text = num(v)
    text = '<?xml version="1.0" encoding="UTF-8" ?>\n' + ET.tostring(tree.getroot(), encoding="unicode") + "\n"
    return atomic_write_text(path, text, create_parents=True)
