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
    "warning_texts",
    "merge_warnings",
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
    """Warning texts with their finding keys (``keys``, one per text: a :class:`Finding`'s key, else the text)."""

    def __init__(self, texts=(), keys=None):
        super().__init__(texts)
        self.keys = list(self) if keys is None else list(keys)


def warning_texts(records) -> list:
    """The data's warnings among recorded ones (``warnings.catch_warnings(record=True)``'s list), one text per finding.

    Parameters
    ----------
    records : sequence of warnings.WarningMessage

    Returns
    -------
    list of str
        In order, the ``UserWarning`` kinds only (not a library's ``RuntimeWarning``), with ``keys``.
    """
    seen: dict = {}
    for w in records:
        if issubclass(w.category, UserWarning):
            seen.setdefault(getattr(w.message, "key", None) or str(w.message), str(w.message))
    return _Texts(seen.values(), seen)


def merge_warnings(*groups) -> list:
    """One list of warning texts from several (:func:`recording_warnings`' or :func:`warning_texts`' lists, or plain
    lists of texts), in order, each finding once: a text, or a finding's key, already there is not repeated.

    Parameters
    ----------
    *groups : sequence of str

    Returns
    -------
    list of str
        With ``keys``.
    """
    out = _Texts()
    for g in groups:
        g = g if isinstance(g, _Texts) else _Texts(g)
        for t, k in zip(g, g.keys):
            if t not in out and k not in out.keys:
                out.append(t)
                out.keys.append(k)
    return out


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
        said = warning_texts(recorded)
        texts[:], texts.keys = said, said.keys
