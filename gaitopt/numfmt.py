"""Machine-independent text for numbers in generated files, and comparison of such files by value.

Why
---
A value computed through BLAS (``R @ diag(I) @ R.T``, a norm) can differ in its last bit from one
CPU kernel to another, so ``repr()`` of it -- the shortest text that reads back as the same double --
changes from machine to machine, and a checked-in generated file stops matching its generator. Every
generated artefact (the shipped SDF models, the PHAK chain, calibrated models) therefore writes numbers
with a fixed number of significant digits (:data:`SIGNIFICANT_DIGITS`, far below the last-bit noise and
far above any physical resolution: 1e-12 relative is a picometre on a metre), and writes exact zeros for
entries that are zero by construction but carry rounding noise (an off-diagonal inertia of -2.9e-33
beside diagonal entries of 1e-2).

Checked-in files are compared with their generator by :func:`same_numbers`: the texts must agree token
by token, numbers to a relative tolerance; a digit flipped at a rounding boundary on another machine is
not a difference.
"""

from __future__ import annotations

import math
import re
from typing import Iterable

import numpy as np

__all__ = ["SIGNIFICANT_DIGITS", "format_number", "format_vector", "snap_zeros", "same_numbers"]

#: Significant digits of every number written to a generated file.
SIGNIFICANT_DIGITS = 12

#: Entries smaller than this fraction of the largest entry of the same vector/matrix are rounding noise.
_NOISE_FRACTION = 1e-12


def format_number(v: float, digits: int = SIGNIFICANT_DIGITS) -> str:
    """Text of ``v`` with ``digits`` significant digits, ``"0"`` for zero (no ``-0``).

    Parameters
    ----------
    v : float
        Finite value (``nan``/``inf`` are written as ``NaN``/``inf``/``-inf``).
    digits : int
        Significant digits (default :data:`SIGNIFICANT_DIGITS`).

    Returns
    -------
    str
    """
    v = float(v)
    if v == 0.0:
        return "0"
    if not math.isfinite(v):
        return "NaN" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return f"{v:.{digits}g}"


def snap_zeros(a, fraction: float = _NOISE_FRACTION) -> np.ndarray:
    """Copy of ``a`` with entries below ``fraction`` × its largest magnitude set to exactly 0.

    Parameters
    ----------
    a : array_like
        Vector or matrix (any shape).
    fraction : float
        Relative noise level (default 1e-12).

    Returns
    -------
    numpy.ndarray
        Float array of the same shape.
    """
    x = np.array(a, dtype=float)
    if x.size == 0:
        return x
    scale = float(np.max(np.abs(x[np.isfinite(x)]))) if np.any(np.isfinite(x)) else 0.0
    x[np.abs(x) <= fraction * scale] = 0.0
    return x


def format_vector(v: Iterable[float], digits: int = SIGNIFICANT_DIGITS) -> str:
    """Space-separated :func:`format_number` of a vector after :func:`snap_zeros`.

    Parameters
    ----------
    v : iterable of float
    digits : int

    Returns
    -------
    str
    """
    return " ".join(format_number(x, digits) for x in snap_zeros(list(v)).ravel())


_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def same_numbers(a: str, b: str, *, rtol: float = 1e-10, atol: float = 1e-15) -> tuple[bool, str]:
    """Whether two generated texts are equal, numbers compared by value.

    The texts are split into numbers and the text between them; the text must be identical and
    each pair of numbers within ``atol + rtol * max(|x|, |y|)``.

    Parameters
    ----------
    a, b : str
        The two documents.
    rtol, atol : float
        Tolerances for each pair of numbers.

    Returns
    -------
    (bool, str)
        ``True, ""`` when equal; otherwise ``False`` and a one-line description of the first difference
        (line number and both values).
    """
    la, lb = a.splitlines(), b.splitlines()
    if len(la) != len(lb):
        return False, f"{len(la)} lines against {len(lb)}"
    for i, (x, y) in enumerate(zip(la, lb), start=1):
        if x == y:
            continue
        if _NUMBER.split(x) != _NUMBER.split(y):
            return False, f"line {i}: {x.strip()!r} against {y.strip()!r}"
        nx, ny = _NUMBER.findall(x), _NUMBER.findall(y)
        for u, w in zip(nx, ny):
            fu, fw = float(u), float(w)
            if abs(fu - fw) > atol + rtol * max(abs(fu), abs(fw)):
                return False, f"line {i}: {u} against {w}"
    return True, ""
