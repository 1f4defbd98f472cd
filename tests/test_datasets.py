"""Finding the shared data: a wrong GAITOPT_SHARED_DATA is named; in CI (CI=true) missing data stops the run."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from gaitopt import datasets
from gaitopt.datasets import SharedDataError, check_shared_data, running_in_ci, shared_data_dir
from gaitopt.errors import GaitoptError


def _fake_data(root: Path) -> Path:
    d = root / "shared" / "data"
    (d / "opensim").mkdir(parents=True)
    (d / "opensim" / "x.txt").write_text("x")
    return d


def test_env_variable_wins_and_wrong_values_are_named(tmp_path, monkeypatch):
    d = _fake_data(tmp_path)
    monkeypatch.setenv(datasets.SHARED_DATA_ENV, str(d))
    assert check_shared_data() == d == shared_data_dir()
    assert datasets.shared_file("opensim/x.txt") == d / "opensim" / "x.txt" and datasets.shared_file("opensim/y.txt") is None
    for wrong, says in ((tmp_path / "nope", "is not a folder"), (tmp_path / "shared", "not the shared data folder"),
                        (d / "opensim" / "x.txt", "is not a folder")):
        monkeypatch.setenv(datasets.SHARED_DATA_ENV, str(wrong))
        with pytest.raises(SharedDataError, match=says) as e:
            check_shared_data()
        assert str(wrong) in str(e.value) and datasets.SHARED_DATA_ENV in str(e.value) and "\n" not in str(e.value)
        assert isinstance(e.value, GaitoptError)
        assert shared_data_dir() is None and datasets.shared_file("opensim/x.txt") is None


def test_found_next_to_the_working_folder_without_the_variable(tmp_path, monkeypatch):
    d = _fake_data(tmp_path)
    (tmp_path / "checkout").mkdir()
    monkeypatch.delenv(datasets.SHARED_DATA_ENV, raising=False)
    monkeypatch.chdir(tmp_path / "checkout")
    # the checkout's own ../shared/data may exist on this machine: it comes first, else the working folder's
    found = check_shared_data()
    assert found == d or found == Path(datasets.__file__).resolve().parents[1].parent / "shared" / "data"
    monkeypatch.setattr(datasets, "_candidates", lambda: [tmp_path / "elsewhere" / "shared" / "data"])
    with pytest.raises(SharedDataError, match="not found") as e:
        check_shared_data()
    assert "elsewhere" in str(e.value) and datasets.SHARED_DATA_ENV in str(e.value)


@pytest.mark.parametrize("value,expected", [("true", True), ("TRUE", True), ("1", True), ("false", False), ("", False), (None, False)])
def test_running_in_ci(monkeypatch, value, expected):
    if value is None:
        monkeypatch.delenv("CI", raising=False)
    else:
        monkeypatch.setenv("CI", value)
    assert running_in_ci() is expected


_PROBE = '''
def test_needs_data(shared):
    assert shared("opensim/x.txt").is_file()

def test_needs_missing_file(shared):
    shared("opensim/not_there.txt")

def test_no_data_needed():
    assert True
'''


def _pytest_in(tmp_path, env_changes):
    """Run pytest on a probe test file using this suite's conftest; returns (returncode, output)."""
    probe = tmp_path / "probe"
    probe.mkdir(exist_ok=True)
    (probe / "conftest.py").write_text((Path(__file__).parent / "conftest.py").read_text())
    (probe / "test_probe.py").write_text(_PROBE)
    env = {k: v for k, v in os.environ.items() if k not in ("CI", datasets.SHARED_DATA_ENV, "PYTEST_ADDOPTS")}
    env.update({k: v for k, v in env_changes.items() if v is not None})
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", str(probe)], cwd=probe,
                       capture_output=True, text=True, env=env, timeout=120)
    return p.returncode, p.stdout + p.stderr


def test_ci_fails_the_run_on_missing_or_wrong_data_and_a_user_machine_skips(tmp_path):
    d = _fake_data(tmp_path)
    # CI with a wrong variable: the run stops before any test, naming the variable.
    rc, out = _pytest_in(tmp_path, {"CI": "true", datasets.SHARED_DATA_ENV: str(tmp_path / "shared")})
    assert rc != 0 and "not the shared data folder" in out and "passed" not in out, out
    # CI with the data: a file missing from it fails (not skips) the test that needs it.
    rc, out = _pytest_in(tmp_path, {"CI": "true", datasets.SHARED_DATA_ENV: str(d)})
    assert rc == 1 and "1 failed, 2 passed" in out and "not_there.txt" in out, out
    # A user's machine with a wrong variable: the tests that need the data skip and say why.
    rc, out = _pytest_in(tmp_path, {datasets.SHARED_DATA_ENV: str(tmp_path / "nope")})
    assert rc == 0 and "1 passed, 2 skipped" in out and "is not a folder" in out, out
