"""Checks on what the ``gaitopt`` CLI writes to stderr, on outcomes rather than exact line counts.

A dependency may write its own lines to stderr (a C++ library's notice, a deprecation warning); what the
user must get from gaitopt is exactly one error line, last, naming what is wrong, and no traceback.
"""

from __future__ import annotations

import re

ERROR_LINE = re.compile(r"^gaitopt(?: [\w-]+)?: error: ")


def the_error_line(stderr: str, *must_contain: str) -> str:
    """The single ``gaitopt [command]: error: ...`` line of ``stderr``; fails unless there is exactly one,
    it is the last line (the message does not run on over several lines), it contains every string of
    ``must_contain`` and nothing in ``stderr`` is a traceback."""
    assert "Traceback" not in stderr, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ERROR_LINE.match(ln)]
    assert len(errors) == 1, f"expected one gaitopt error line, got {len(errors)}:\n{stderr}"
    assert lines[-1] == errors[0], f"the error message runs on past its line:\n{stderr}"
    for s in must_contain:
        assert s in errors[0], f"{s!r} not in the error line {errors[0]!r}"
    return errors[0]


def warnings_shown(monkeypatch, argv, command) -> list:
    """The warning texts ``gaitopt.cli.main`` shows while ``command(args)`` stands in for the command ``argv`` parses to
    (its parser and option checks run; the command's work is ``command``)."""
    import warnings

    import gaitopt.cli as cli

    parser = cli.build_parser()
    real_parse = parser.parse_args
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    monkeypatch.setattr(parser, "parse_args", lambda a=None: real_parse(argv))
    monkeypatch.setattr(cli, "_dispatch", lambda p, a: command(a))
    with warnings.catch_warnings(record=True) as shown:
        warnings.simplefilter("always")
        assert cli.main([]) == 0
    return [str(w.message) for w in shown]
