"""``read_trial``: one entry point that picks the reader from the file's suffix."""

from __future__ import annotations

import os
from pathlib import Path

from gaitopt.errors import UnsupportedFileError
from gaitopt.io.trial import Trial
from gaitopt.io.c3d import read_c3d
from gaitopt.io.opensim import read_trc

__all__ = ["read_trial"]


def read_trial(path: str | os.PathLike, **kwargs) -> Trial:
    """Read a marker trial (.c3d or .trc) into a world-frame, SI :class:`Trial`.

    Parameters
    ----------
    path : str or path-like
        ``.c3d`` (any case) goes to :func:`gaitopt.io.read_c3d`, ``.trc`` to :func:`gaitopt.io.read_trc`.
    **kwargs
        Keyword options of that reader (e.g. ``vertical_axis="+y"``).

    Returns
    -------
    Trial

    Raises
    ------
    gaitopt.errors.UnsupportedFileError
        Any other suffix.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".c3d":
        return read_c3d(p, **kwargs)
    if suffix == ".trc":
        return read_trc(p, **kwargs)
    raise UnsupportedFileError(f"{p}: unknown trial file type {suffix or '(no suffix)'!r}; expected .c3d or .trc")
