"""Locate the shared public example data (``../shared/data``) used by tests and studies.

The project never copies these files; it reads them in place. The folder is found, in order:

1. the environment variable ``GAITOPT_SHARED_DATA`` (a path to the ``data`` folder);
2. ``../shared/data`` relative to the project checkout (the folder holding ``pyproject.toml``);
3. ``../shared/data`` relative to the current working directory.

:func:`shared_data_dir` answers "is it there?" (``None`` when not, for studies and a user's machine
without the data); :func:`check_shared_data` says *why* not, for callers that must not go on without
it (the test suite in CI: ``CI=true``, see :func:`running_in_ci`).
"""

from __future__ import annotations

import os
from pathlib import Path

from gaitopt.errors import MissingDataError

__all__ = ["shared_data_dir", "shared_file", "check_shared_data", "running_in_ci", "SharedDataError", "SHARED_DATA_ENV"]

SHARED_DATA_ENV = "GAITOPT_SHARED_DATA"
# Top-level folders of the shared data (its README describes them); a folder with neither is not it.
_EXPECTED_SUBFOLDERS = ("opensim", "c3d")


class SharedDataError(MissingDataError):
    """The shared data folder is not where it was said or looked for; the message says where to put it."""


def running_in_ci() -> bool:
    """True when the environment says this is a CI run (``CI`` set to ``true``/``1``/``yes``, any case).

    Returns
    -------
    bool
    """
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def _candidates() -> list[Path]:
    checkout = Path(__file__).resolve().parents[1]  # the folder holding pyproject.toml (editable install)
    return [checkout.parent / "shared" / "data", Path.cwd().parent / "shared" / "data"]


def _looks_like_data(p: Path) -> bool:
    return p.is_dir() and any((p / s).is_dir() for s in _EXPECTED_SUBFOLDERS)


def check_shared_data() -> Path:
    """Return the shared data folder, or raise saying why it cannot be used.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    SharedDataError
        ``GAITOPT_SHARED_DATA`` names something that is not a folder, or a folder without the data's
        ``opensim/`` and ``c3d/`` sub-folders (e.g. ``shared`` instead of ``shared/data``); or it is
        unset and no ``../shared/data`` exists next to the checkout or the current folder.
    """
    env = os.environ.get(SHARED_DATA_ENV)
    if env:
        p = Path(env).expanduser()
        if not p.is_dir():
            raise SharedDataError(f"{SHARED_DATA_ENV}={env} is not a folder; point it at the shared 'data' folder or unset it")
        if not _looks_like_data(p):
            raise SharedDataError(
                f"{SHARED_DATA_ENV}={env} has no {' or '.join(s + '/' for s in _EXPECTED_SUBFOLDERS)} inside: "
                "it is not the shared data folder; point it at the 'data' folder itself")
        return p
    looked = []
    for p in _candidates():
        if _looks_like_data(p):
            return p
        looked.append(str(p))
    raise SharedDataError(f"shared data folder not found (looked in {', '.join(dict.fromkeys(looked))}); "
                          f"put it at ../shared/data next to the checkout or set {SHARED_DATA_ENV}")


def shared_data_dir() -> Path | None:
    """Return the shared data folder, or ``None`` when it cannot be found (:func:`check_shared_data` says why).

    Returns
    -------
    pathlib.Path or None
    """
    try:
        return check_shared_data()
    except SharedDataError:
        return None


def shared_file(relative: str) -> Path | None:
    """Path of one file inside the shared data folder, or ``None`` if absent.

    Parameters
    ----------
    relative : str
        Path relative to the data folder, e.g. ``"c3d/walking/walking2.c3d"``.

    Returns
    -------
    pathlib.Path or None
    """
    root = shared_data_dir()
    if root is None:
        return None
    p = root / relative
    return p if p.exists() else None
