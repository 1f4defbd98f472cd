"""Exceptions raised by gaitopt.

Every failure a user can cause (a bad file, a model that cannot be built, a solve that
does not converge) raises a subclass of :class:`GaitoptError` whose message names the
file or object, says what is wrong and what to do. The CLI prints that message on one
line and exits with status 2.
"""

from __future__ import annotations

import contextlib
import warnings

__all__ = [
    "GaitoptError",
    "InputFileError",
    "UnsupportedFileError",
    "ModelError",
    "SolveError",
    "MissingDataError",
    "Finding",
    "recording_warnings",
]


class GaitoptError(Exception):
    """Base class of every error gaitopt raises on purpose."""


class InputFileError(GaitoptError):
    """A trial, motion, setup or model file is missing, empty, corrupt or inconsistent."""


class UnsupportedFileError(InputFileError):
    """A file is valid but uses a format variant gaitopt does not read (e.g. MIPS C3D)."""


class ModelError(GaitoptError):
    """A model cannot be built or does not carry what a stage needs (markers, contacts...)."""


class MissingDataError(GaitoptError):
    """A stage needs data the trial does not carry (markers all missing, no force plates...)."""


class SolveError(GaitoptError):
    """An optimisation (IK, calibration, GRF QP) failed; the message says how and where."""


class Finding(UserWarning):
    """A warning about the data that several stages reach, each with its own numbers (a sole point's height above a
    floor that one stage takes from the plates and another from the feet): ``key`` names the finding, so that a command
    shows it once (:func:`gaitopt.cli.main`), the first stage's text.

    Parameters
    ----------
    message : str
    key : str
        What the finding is, without its numbers.
    """

    def __init__(self, message: str, key: str):
        super().__init__(message)
        self.key = key


class _Texts(list):
    """The texts :func:`recording_warnings` records, with their finding keys (``keys``)."""

    keys: list = []


@contextlib.contextmanager
def recording_warnings():
    """Record the warnings raised inside the block, for a summary, and pass each on to the caller when it ends (also
    when it raises: they may say why), as it would have been shown (category, file and line kept; once per text and
    line, as Python's default filter shows them; the caller's filters apply).

    Yields
    ------
    list of str
        Filled when the block ends: one text per finding (a :class:`Finding`'s key, else the text), in order, of the
        ``UserWarning`` kinds (a library's ``RuntimeWarning`` is passed on but not recorded); its ``keys`` attribute
        holds each text's finding key.
    """
    texts = _Texts()
    recorded: list = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                yield texts
            finally:
                recorded = list(caught)
    finally:
        registry: dict = {}
        for w in recorded:  # outside the recording: the caller's filters and display apply
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, registry=registry)
        seen: dict = {}
        for w in recorded:  # warnings about the data (UserWarning and its kinds), not a library's RuntimeWarning
            if issubclass(w.category, UserWarning):
                seen.setdefault(getattr(w.message, "key", None) or str(w.message), str(w.message))
        texts[:] = list(seen.values())
        texts.keys = list(seen)
