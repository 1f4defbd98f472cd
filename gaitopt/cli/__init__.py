"""Command-line interface: ``gaitopt <command> ...``.

The CLI is thin: each sub-command lives in a private module ``gaitopt/cli/_<name>.py`` that
defines ``register(subparsers)``; it parses arguments, calls the library and writes files.
Errors derived from :class:`gaitopt.errors.GaitoptError` are printed as one line on stderr with
exit status 2 (a traceback only with ``--debug``).
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import pkgutil
import sys
import warnings

from gaitopt._shipped import HEIGHT_RANGE_M, MASS_RANGE_KG
from gaitopt.errors import GaitoptError

__all__ = ["main", "build_parser", "axis_argument", "finite_float", "positive_float", "nonnegative_float", "nonnegative_int", "positive_int",
           "bounded_float", "height_m", "mass_kg", "cutoff_argument", "TimeRange", "check_time_range", "check_below_nyquist",
           "start_reading_c3d"]


def axis_argument(text: str) -> str:
    """``argparse`` type for a lab axis: ``x``, ``+y``, ``-z`` … (case-insensitive); returns e.g. ``"+y"``."""
    t = text.strip().lower()
    if len(t) == 1:
        t = "+" + t
    if len(t) != 2 or t[0] not in "+-" or t[1] not in "xyz":
        raise argparse.ArgumentTypeError(f"{text!r} is not an axis; use one of +x, -x, +y, -y, +z, -z")
    return t


class _Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line on stderr (exit status 2), like every other error."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}; see {self.prog} --help\n")


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser with every sub-command module found in this package.

    The sub-command modules import only the standard library at module level (the library is
    imported when a command runs), so building the parser, and ``gaitopt --help``, stay cheap.
    """
    parser = _Parser(prog="gaitopt", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    from gaitopt import __version__  # the package's __init__ is standard library only

    parser.add_argument("--version", action="version", version=f"gaitopt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_") and not info.name.startswith("__"):
            module = importlib.import_module(f"{__name__}.{info.name}")
            module.register(sub)
    return parser


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None


def finite_float(text: str) -> float:
    """``argparse`` type for a finite number (a floor height in m …); refuses ``nan`` and ``inf``."""
    x = _number(text)
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be a finite number, not {text!r}")
    return x


def positive_float(text: str) -> float:
    """``argparse`` type for a strictly positive, finite number (a cut-off in Hz, a friction coefficient …)."""
    x = _number(text)
    if not (0 < x < math.inf):
        raise argparse.ArgumentTypeError(f"must be a positive number, not {text!r}")
    return x


def nonnegative_float(text: str) -> float:
    """``argparse`` type for a finite number >= 0 (a noise level in mm, a cut-off where 0 means none …)."""
    x = _number(text)
    if not (0 <= x < math.inf):
        raise argparse.ArgumentTypeError(f"must be a number >= 0, not {text!r}")
    return x


def _whole_number(text: str, low: int) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < low:
        raise argparse.ArgumentTypeError(f"must be a whole number >= {low}, not {text!r}")
    return n


def nonnegative_int(text: str) -> int:
    """``argparse`` type for an integer >= 0 (a random seed …)."""
    return _whole_number(text, 0)


def positive_int(text: str) -> int:
    """``argparse`` type for an integer >= 1 (a number of workers or threads …)."""
    return _whole_number(text, 1)


def bounded_float(low: float, high: float, unit: str, *, low_open: bool = False, high_open: bool = False, hint: str = ""):
    """``argparse`` type factory: a finite number in ``[low, high]`` (ends open when asked), in ``unit``.

    Parameters
    ----------
    low, high : float
        Allowed range.
    unit : str
        Unit named in the message (``"m"``, ``"kg"``).
    low_open, high_open : bool
        Exclude the end.
    hint : str
        Appended to the message (e.g. ``"the height is in metres"``).

    Returns
    -------
    callable(str) -> float
    """
    def parse(text: str) -> float:
        x = _number(text)
        ok = math.isfinite(x) and (x > low if low_open else x >= low) and (x < high if high_open else x <= high)
        if not ok:
            lo, hi = ("(" if low_open else "["), (")" if high_open else "]")
            raise argparse.ArgumentTypeError(f"must be in {lo}{low:g}, {high:g}{hi} {unit}, not {text!r}" + (f" ({hint})" if hint else ""))
        return x

    parse.__name__ = f"number in {unit}"
    return parse


# Plausible human stature and mass (gaitopt._shipped): they catch a height in cm or mm and a mass in g, not unusual subjects.
height_m = bounded_float(*HEIGHT_RANGE_M, "m", hint="the stature in metres, e.g. 1.75")
mass_kg = bounded_float(*MASS_RANGE_KG, "kg", low_open=True, hint="the body mass in kilograms, e.g. 72")


def cutoff_argument(text: str):
    """``argparse`` type for a kinematics cut-off: a positive frequency in Hz, ``"auto"`` or ``"none"``."""
    t = text.strip().lower()
    if t in ("auto", "none"):
        return t
    try:
        hz = float(t)
    except ValueError:
        raise argparse.ArgumentTypeError(f"takes a frequency in Hz, 'auto' or 'none', not {text!r}") from None
    if not (0 < hz < math.inf):
        raise argparse.ArgumentTypeError(f"must be a positive frequency in Hz ('none' for no low-pass), not {text!r}")
    return hz


class TimeRange(argparse.Action):
    """``argparse`` action for ``--time-range T0 T1``: two finite times in s with ``T0 < T1``."""

    def __call__(self, parser, namespace, values, option_string=None):
        t0, t1 = values
        if not (math.isfinite(t0) and math.isfinite(t1)):
            raise argparse.ArgumentError(self, f"times must be finite numbers, not {t0:g} {t1:g}")
        if not t0 < t1:
            raise argparse.ArgumentError(self, f"T0 must be before T1 (got {t0:g} {t1:g}); give the start first, e.g. 0.4 1.6")
        setattr(namespace, self.dest, (t0, t1))


def check_time_range(time_range, times, *, what, option: str = "--time-range") -> None:
    """Raise :class:`gaitopt.errors.InputFileError` unless ``--time-range`` overlaps ``times``; warn when part of it lies
    outside them (that part is dropped: the range used is named).

    Parameters
    ----------
    time_range : (float, float) or None
        s.
    times : array-like, shape (T,)
        Sample times of the file, s.
    what : str
        The file, for the message.
    option : str
        Where the range came from, for the message (default ``"--time-range"``; e.g. a setup's ``<time_range>``).
    """
    if time_range is None or len(times) == 0:
        return
    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt.errors import InputFileError

    a, b = float(times[0]), float(times[-1])
    t0, t1 = time_range
    if t1 < a or t0 > b:
        raise InputFileError(f"{option} {t0:g} {t1:g} s is outside {what}, which covers {a:.3f}-{b:.3f} s; "
                             "give times inside it")
    if t0 < a or t1 > b:
        import warnings

        warnings.warn(f"{option} {t0:g} {t1:g} s reaches beyond {what}, which covers {a:.3f}-{b:.3f} s: using "
                      f"{max(t0, a):.3f}-{min(t1, b):.3f} s", stacklevel=2)


def check_below_nyquist(cutoff_hz, rate_hz: float, *, option: str, what, rate_name: str = "sample rate") -> None:
    """Raise :class:`gaitopt.errors.InputFileError` unless ``cutoff_hz`` is below half of ``rate_hz``.

    Parameters
    ----------
    cutoff_hz : float or None
        Hz; None (no filter) always passes.
    rate_hz : float
        Sample rate of the file, Hz.
    option : str
        The option, for the message (``"--cutoff"``).
    what : str
        The file, for the message.
    rate_name : str
        What the rate is (``"marker rate"``), for the message.
    """
    if not isinstance(cutoff_hz, float) or not math.isfinite(rate_hz):
        return
    if not cutoff_hz < rate_hz / 2:
        # deferred: building the parser (gaitopt --help) must not load numpy or Drake
        from gaitopt.errors import InputFileError

        raise InputFileError(f"{what}: {option} {cutoff_hz:g} Hz is not below half the {rate_name} ({rate_hz / 2:g} Hz); "
                             "choose a lower cut-off (6 Hz is usual for walking)")


def start_reading_c3d(path) -> None:
    """Start the guarded ezc3d child for a ``.c3d`` argument before the command imports the library.

    The child (:mod:`gaitopt._c3d_spawn`, standard library only) then reads the file
    while this process imports numpy and the rest; :func:`gaitopt.io.read_c3d` claims its result.
    Anything that is not an existing ``.c3d`` file is left to the command's own checks.

    Parameters
    ----------
    path : str or path-like or None
    """
    if path is None or not str(path).lower().endswith(".c3d") or not os.path.isfile(path):
        return
    # deferred: building the parser (gaitopt --help) must not load numpy or Drake
    from gaitopt import _c3d_spawn

    _c3d_spawn.start(path)


def _one_line_warning_for(subject: str | None):
    """``warnings.formatwarning`` for a command: one line, prefixed with the file the command reads (TRIAL, FILE) when
    the message does not name it."""

    def formatwarning(message, category, filename, lineno, line=None):
        text = str(message)
        if subject and os.path.basename(subject) not in text:
            text = f"{subject}: {text}"
        return f"gaitopt: warning: {text}\n"

    return formatwarning


def _show_once(show):
    """``warnings.showwarning`` that prints each message text once per command: the same finding (a sole point resting
    too high, a plate left out) is reached by several stages, and Python's own filter repeats it once per calling line."""
    seen = set()

    def showwarning(message, category, filename, lineno, file=None, line=None):
        key = getattr(message, "key", None) or str(message)  # a gaitopt.errors.Finding: its key, without the numbers
        if key in seen:
            return
        seen.add(key)
        show(message, category, filename, lineno, file, line)

    return showwarning


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``gaitopt`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    subject = next((v for v in (getattr(args, "trial", None), getattr(args, "file", None)) if isinstance(v, str)), None)
    shown, formatted = warnings.showwarning, warnings.formatwarning
    if not args.debug:
        warnings.formatwarning = _one_line_warning_for(subject)
        warnings.showwarning = _show_once(shown)
    try:
        return _dispatch(parser, args)
    finally:
        warnings.showwarning, warnings.formatwarning = shown, formatted  # a caller's own (a test calling main twice) come back
        spawn = sys.modules.get("gaitopt._c3d_spawn")
        if spawn is not None:
            # a C3D read started early (start_reading_c3d) that the command did not claim, because it stopped first
            # (a missing --static file, say), must not serve a later read of the same file in this process
            spawn.discard_started()


def _dispatch(parser, args) -> int:
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except GaitoptError as e:
        if args.debug:
            raise
        print(f"gaitopt {args.command}: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # output piped into e.g. ``head`` that exited early: not an error of the run
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0
    except OSError as e:
        # the environment refused a file operation (permissions, disk full, ...): one line, no traceback
        if args.debug:
            raise
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        print(f"gaitopt {args.command}: error: {where}{e.strerror or e}; check the path and its permissions "
              "(gaitopt --debug shows the traceback)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gaitopt: interrupted", file=sys.stderr)
        return 130
