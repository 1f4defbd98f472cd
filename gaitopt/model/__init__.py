"""Humanoid models: the :class:`Model` object and loaders for shipped models, SDFormat/URDF and OpenSim files.

``load_model(name_or_path)`` is the one entry point: a shipped model name (see
``gaitopt.model.humanoid.SHIPPED_NAMES``), a ``.sdf`` / ``.urdf`` file, or an OpenSim ``.osim``
file (imported by :func:`gaitopt.model.osim.load_osim`).
"""

from __future__ import annotations

import os
from pathlib import Path

from gaitopt.errors import InputFileError, ModelError, UnsupportedFileError
from gaitopt.model.model import ContactSpec, Coordinate, DependentDof, ExternalWrench, MarkerSpec, Model
from gaitopt.model.osim import load_osim

__all__ = [
    "load_model",
    "shipped_names",
    "Model",
    "Coordinate",
    "DependentDof",
    "MarkerSpec",
    "ContactSpec",
    "ExternalWrench",
]


def shipped_names() -> tuple:
    """Names of the models gaitopt ships (empty when the shipped-model module is unavailable)."""
    try:
        # deferred: python -m gaitopt.model.humanoid must not find humanoid already imported by this package
        from gaitopt.model import humanoid
    except ImportError:
        return ()
    return tuple(getattr(humanoid, "SHIPPED_NAMES", ()))


def load_model(name_or_path, *, height_m: float | None = None, mass_kg: float | None = None, markerset: str | None = None) -> Model:
    """Load a model by shipped name or from a file.

    Parameters
    ----------
    name_or_path : str or path-like
        A shipped model name, or a path to a ``.osim``, ``.sdf`` or ``.urdf`` file.
    height_m : float, optional
        Body height, m: scales a shipped model (ignored, with an error, for files).
    mass_kg : float, optional
        Body mass, kg: scales a shipped model.
    markerset : str, optional
        Keep only the markers of this named set (shipped models: the set's name; files: a
        comma-separated list of marker names).

    Returns
    -------
    Model

    Raises
    ------
    InputFileError
        The file does not exist or cannot be read.
    UnsupportedFileError
        The extension is not one gaitopt reads.
    ModelError
        Unknown shipped name, or scaling requested for a file model.
    """
    s = os.fspath(name_or_path)
    names = shipped_names()
    if s in names:
        # deferred: python -m gaitopt.model.humanoid must not find humanoid already imported by this package
        from gaitopt.model import humanoid

        kwargs = {"height_m": height_m, "mass_kg": mass_kg}
        if markerset is not None:
            try:
                return humanoid.load_shipped(s, markerset=markerset, **kwargs)
            except TypeError:
                model = humanoid.load_shipped(s, **kwargs)
                return _select_markers(model, markerset)
        return humanoid.load_shipped(s, **kwargs)
    p = Path(s)
    ext = p.suffix.lower()
    if ext not in (".osim", ".sdf", ".urdf"):
        if not p.exists():
            known = ", ".join(names) if names else "(none installed)"
            raise ModelError(f"{s!r} is neither a shipped model ({known}) nor a .osim/.sdf/.urdf file")
        raise UnsupportedFileError(f"{p}: model files must be .osim, .sdf or .urdf (got {ext or 'no extension'})")
    if not p.exists():
        raise InputFileError(f"{p}: model file not found")
    if height_m is not None or mass_kg is not None:
        raise ModelError(f"{p}: height/mass scaling applies to shipped models only; scale the file model with its own tools (e.g. OpenSim's Scale tool)")
    if ext == ".osim":
        model = load_osim(p)
    elif p.stem in names and _is_shipped_file(p):
        from gaitopt.model import humanoid

        return humanoid.load_shipped(p.stem, markerset=markerset)
    else:
        model = _load_drake_file(p)
    return _select_markers(model, markerset) if markerset else model


def _is_shipped_file(p: Path) -> bool:
    try:
        # deferred: python -m gaitopt.model.humanoid must not find humanoid already imported by this package
        from gaitopt.model import humanoid

        return Path(humanoid.shipped_path(p.stem)).resolve() == p.resolve()
    except (ImportError, AttributeError, ModelError):
        return False


def _select_markers(model: Model, markerset: str) -> Model:
    keep = [m.strip() for m in markerset.split(",") if m.strip()]
    return model.with_markers(keep=keep)


def _load_drake_file(p: Path) -> Model:
    """A plain SDFormat/URDF file: every single-DoF joint is a coordinate, frames named ``marker_*`` are markers."""
    try:
        # deferred: python -m gaitopt.model.humanoid must not find humanoid already imported by this package
        from gaitopt.model import humanoid

        loader = getattr(humanoid, "load_file", None)
    except ImportError:
        loader = None
    if loader is not None:
        return loader(p)
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import JointIndex, PrismaticJoint

    plant = MultibodyPlant(0.0)
    try:
        Parser(plant).AddModels(str(p))
    except Exception as e:  # Drake raises RuntimeError with the parser's message
        raise InputFileError(f"{p}: Drake could not parse the model ({str(e).splitlines()[0]})") from None
    plant.Finalize()
    coords = []
    for i in range(plant.num_joints()):
        j = plant.get_joint(JointIndex(i))
        if j.num_positions() == 1:
            unit = "m" if isinstance(j, PrismaticJoint) else "rad"
            lo, hi = float(j.position_lower_limits()[0]), float(j.position_upper_limits()[0])
            coords.append(Coordinate(j.name(), j.name(), unit, lo, hi, float(j.default_positions()[0])))
        elif j.num_positions() > 1:
            raise ModelError(f"{p}: joint {j.name()!r} has {j.num_positions()} DoF; gaitopt needs single-DoF joints (chain them with massless links)")
    markers = []
    for i in range(plant.num_frames()):
        from pydrake.multibody.tree import FrameIndex

        fr = plant.get_frame(FrameIndex(i))
        if fr.name().startswith("marker_"):
            markers.append(MarkerSpec(fr.name()[len("marker_"):], fr.body().name(), fr.GetFixedPoseInBodyFrame().translation().copy()))
    return Model(plant, coordinates=coords, markers=markers, name=p.stem, source=str(p), metadata={"format": ext_of(p)})


def ext_of(p: Path) -> str:
    """File format name from the extension (``sdf``/``urdf``/``osim``)."""
    return p.suffix.lower().lstrip(".")
