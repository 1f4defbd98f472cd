"""Shared fixtures. Real data comes from ../shared/data through one helper (gaitopt.datasets).

On a machine without the data the tests that need it skip.  In CI (``CI=true``) the data must be there:
a missing folder or a wrong ``GAITOPT_SHARED_DATA`` stops the run before any test, and a file missing
from the folder fails the test that needs it, instead of quietly skipping ~90 tests.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from gaitopt.datasets import SharedDataError, check_shared_data, running_in_ci


def pytest_configure(config):
    if running_in_ci():
        try:
            check_shared_data()
        except SharedDataError as e:
            raise pytest.UsageError(f"CI=true and the shared data is required: {e}") from None


def pytest_report_header(config):
    try:
        return f"gaitopt shared data: {check_shared_data()}"
    except SharedDataError as e:
        return f"gaitopt shared data: unavailable, tests that need it skip ({e})"


def _unavailable(msg: str):
    if running_in_ci():
        pytest.fail(f"CI=true: {msg}", pytrace=False)
    pytest.skip(msg)


@pytest.fixture(scope="session")
def shared_data():
    """The shared data folder (pathlib.Path); skips the test when it is absent (fails in CI)."""
    try:
        return check_shared_data()
    except SharedDataError as e:
        _unavailable(str(e))


@pytest.fixture(scope="session")
def shared(shared_data):
    """Callable returning a file inside the shared data folder, skipping when the file is absent (failing in CI)."""

    def get(relative: str):
        p = shared_data / relative
        if not p.exists():
            _unavailable(f"shared data file {relative} not found in {shared_data}")
        return p

    return get


@pytest.fixture(scope="session")
def demo_outputs(tmp_path_factory):
    """Folder written by ``gaitopt demo --quiet`` (synthetic trial, full pipeline, report and replay), run once per session."""
    from gaitopt.cli import main

    out = tmp_path_factory.mktemp("demo_run") / "demo"
    assert main(["demo", "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="session")
def opensim_python():
    """Path (str) of the separate Python with OpenSim 4.6, for side-by-side checks in a subprocess.

    ``$GAITOPT_OPENSIM_PYTHON`` when set, else ``venv-osim/bin/python`` next to this interpreter's venv;
    skips the test when the file does not exist (OpenSim is optional).
    """
    p = os.environ.get("GAITOPT_OPENSIM_PYTHON") or str(Path(sys.prefix).parent / "venv-osim" / "bin" / "python")
    if not Path(p).exists():
        pytest.skip("OpenSim python (GAITOPT_OPENSIM_PYTHON or ../venv-osim) not available")
    return p
