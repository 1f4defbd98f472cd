"""Kinematics as OpenSim files: IK results written as the IK tool writes them (coordinates ``.mot``, marker-error
``.sto``), and a coordinates file read back as :class:`Kinematics` the way the ID tool reads it."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from gaitopt.errors import InputFileError, MissingDataError
from gaitopt.io.opensim import Storage, check_increasing_times, read_storage, write_storage
from gaitopt.kinematics.filtering import MIN_SAMPLES, prepare_kinematics
from gaitopt.kinematics.types import Kinematics

__all__ = ["write_ik_outputs", "kinematics_from_storage", "MARKER_ERROR_COLUMNS"]

MARKER_ERROR_COLUMNS = ("total_squared_error", "marker_error_RMS", "marker_error_max")
"""Columns of OpenSim's ``<name>_ik_marker_errors.sto`` (after ``time``)."""


def write_ik_outputs(kin, model, motion_path, errors_path) -> tuple:
    """Write the coordinates ``.mot`` (degrees) and the marker-error ``.sto`` as OpenSim's IK tool does.

    Parameters
    ----------
    kin : gaitopt.kinematics.types.Kinematics
        ``q`` (T, nq) in rad/m; ``marker_error`` (T, M), ``marker_rms``/``marker_max`` (T,) in m.
    model : gaitopt.model.model.Model
        For the coordinate units: rotational coordinates are written in degrees.
    motion_path, errors_path : str or path-like

    Returns
    -------
    tuple of pathlib.Path
        ``(motion_path, errors_path)``.  The ``.mot`` has OpenSim's header (name
        ``Coordinates``, ``inDegrees=yes``) and one column per coordinate, named as in the
        model; the ``.sto`` has ``time``, ``total_squared_error`` (m², unweighted sum over the
        markers present), ``marker_error_RMS`` and ``marker_error_max`` (m).
    """
    q = np.array(kin.q, float)
    units = dict(zip(model.coordinate_names, model.coordinate_units))
    rot = np.array([units.get(n, "rad") == "rad" for n in kin.coordinate_names], bool)
    q[:, rot] = np.rad2deg(q[:, rot])
    motion_path, errors_path = Path(motion_path), Path(errors_path)
    write_storage(motion_path, kin.times, list(kin.coordinate_names), q, in_degrees=True, name="Coordinates", kind="mot")
    if kin.marker_error is not None:
        tot = np.nansum(np.asarray(kin.marker_error) ** 2, axis=1)
        data = np.column_stack([tot, kin.marker_rms, kin.marker_max])
    else:
        data = np.full((kin.n_frames, 3), np.nan)
    write_storage(errors_path, kin.times, list(MARKER_ERROR_COLUMNS), data, in_degrees=False, name="Model Marker Errors from IK", kind="sto")
    return motion_path, errors_path


def kinematics_from_storage(
    storage,
    model,
    *,
    lowpass_hz: float | None = None,
    time_range: tuple[float, float] | None = None,
    source: str | None = None,
):
    """Coordinates of an OpenSim ``.mot``/``.sto`` as :class:`Kinematics`, prepared as OpenSim's ID tool does.

    Rotational coordinates are converted from degrees when the file says ``inDegrees=yes``
    (translations never are).  Columns are matched by coordinate name; an OpenSim 4 states file
    (``/jointset/<joint>/<coordinate>/value``) is accepted too.  Coordinates the model has but the file lacks are held at their default
    values (with a warning, as OpenSim does).  Then the coordinates are low-pass filtered (when
    ``lowpass_hz`` is given) and differentiated as OpenSim's ID tool does
    (:func:`gaitopt.kinematics.filtering.derivatives_like_opensim`), and the tool's frames are selected.

    Parameters
    ----------
    storage : gaitopt.io.opensim.Storage or path
    model : gaitopt.model.model.Model
    lowpass_hz : float or None, keyword-only
        Low-pass cut-off, Hz; None (default) for none.
    time_range : (float, float) or None, keyword-only
        s; None keeps every frame.
    source : str, optional
        The file, for messages (default the path given, else the storage's name).

    Returns
    -------
    Kinematics
        Coordinates in the model's order (rad, m) with ``qd``, ``qdd``.

    Raises
    ------
    InputFileError
        Times not strictly increasing, fewer than 4 rows (the ID tool's filter and spline need 4), or joint angles beyond
        a full turn in a file not marked ``inDegrees=yes`` (degrees read as radians).
    MissingDataError
        No column for any coordinate, or missing values.
    """
    st = storage if isinstance(storage, Storage) else read_storage(storage)
    src = source or (st.name if isinstance(storage, Storage) else str(storage))
    t = np.asarray(st.times, float)
    if len(t) < MIN_SAMPLES:
        raise InputFileError(f"{src}: {len(t)} row(s); the coordinates need at least {MIN_SAMPLES} (OpenSim's ID-tool filter and "
                             "spline derivatives)")
    check_increasing_times(src, t, column="time column")
    if any("/" in lab for lab in st.labels):
        # OpenSim 4 states file: /jointset/<joint>/<coordinate>/value (speeds and other states ignored)
        keep = [i for i, lab in enumerate(st.labels) if lab.endswith("/value") and lab.count("/") >= 2]
        names = tuple(st.labels[i].split("/")[-2] for i in keep)
        st = Storage(times=st.times, labels=names, data=st.data[:, keep], in_degrees=st.in_degrees, header=st.header, name=st.name)
    T = len(st.times)
    q = np.tile(np.asarray(model.default_q, float), (T, 1))
    missing = []
    for j, (name, unit) in enumerate(zip(model.coordinate_names, model.coordinate_units)):
        if st.has(name):
            v = np.asarray(st.column(name), float)
            q[:, j] = np.deg2rad(v) if (st.in_degrees and unit == "rad") else v
        else:
            missing.append(name)
    if not st.in_degrees:
        # a joint angle beyond a full turn is not a joint angle: degrees in a file whose header does not say so
        floating = set(getattr(model, "floating_coordinates", ()) or ())
        turns = [(name, float(np.nanmax(np.abs(q[:, j])))) for j, (name, unit) in enumerate(zip(model.coordinate_names, model.coordinate_units))
                 if unit == "rad" and name not in floating and name not in missing and np.nanmax(np.abs(q[:, j])) > 2 * np.pi]
        if turns:
            name, v = max(turns, key=lambda x: x[1])
            raise InputFileError(f"{src}: {name} reaches {v:.1f} rad ({len(turns)} joint angle(s) beyond a full turn) and the header "
                                 "does not say inDegrees=yes: the values look like degrees; add inDegrees=yes to the header")
    if len(missing) == model.nq:
        raise MissingDataError(f"{src}: no column matches a coordinate of model {model.name!r} (columns: {', '.join(st.labels[:8])}...)")
    if missing:
        warnings.warn(f"{src}: no column for coordinates {', '.join(missing)}; holding them at their default values", stacklevel=2)
    if np.isnan(q).any():
        bad = [model.coordinate_names[j] for j in np.flatnonzero(np.isnan(q).any(axis=0))]
        raise MissingDataError(f"{src}: coordinates {', '.join(bad)} have missing (NaN) values; fill or remove those rows (every frame "
                               "needs every coordinate)")
    zero = np.zeros_like(q)
    kin = Kinematics(times=np.asarray(st.times, float), coordinate_names=tuple(model.coordinate_names), q=q, qd=zero, qdd=zero,
                     derivative_method="none", model_name=model.name, info={"source": st.name, "missing_coordinates": missing})
    return prepare_kinematics(kin, lowpass_hz=lowpass_hz, time_range=time_range, differentiate=True)
