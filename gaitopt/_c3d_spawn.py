"""Parent side of the guarded C3D reader: start the ezc3d child process (:mod:`gaitopt.io._c3d_child`).

Standard library only and outside :mod:`gaitopt.io` (whose package import pulls in numpy), so that
the command line can start the child first thing (:func:`gaitopt.cli.start_reading_c3d`): the child
then reads the file while this process imports numpy and the rest, and :func:`gaitopt.io.read_c3d`
claims its result with :func:`take`.
"""

from __future__ import annotations

import os
import sys

__all__ = ["CHILD", "limits", "spawn", "start", "take", "discard"]

CHILD = os.path.join(os.path.dirname(os.path.abspath(__file__)), "io", "_c3d_child.py")
"""The child script: ``python _c3d_child.py FILE OUT.pickle MEM_LIMIT_BYTES``."""

_STARTED: dict = {}


def limits(size: int) -> tuple:
    """``(timeout_s, memory_limit_bytes)`` of the child for a file of ``size`` bytes."""
    return 60.0 + 2.0 * size / 1e6, int(1.5e9 + 64 * size)


def _key(path):
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (os.path.realpath(path), st.st_size, st.st_mtime_ns)


def spawn(path, script=None):
    """Start a child reading ``path`` (running ``script``, default :data:`CHILD`); returns ``(process, temporary folder, result path)``."""
    import subprocess
    import tempfile

    size = os.path.getsize(path)
    td = tempfile.mkdtemp(prefix="gaitopt_c3d_")
    out = os.path.join(td, "raw.pickle")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, str(script or CHILD), str(path), out, str(limits(size)[1])],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    return proc, td, out


def start(path) -> None:
    """Start reading ``path`` now; the next guarded read of the same (unchanged) file claims the result.

    Used by the command line before it imports the library; a child that nobody claims is killed at exit.
    """
    key = _key(path)
    if key is None or key in _STARTED:
        return
    if not _STARTED:
        import atexit

        atexit.register(_discard_all)
    _STARTED[key] = spawn(path)


def take(path):
    """The child started by :func:`start` for ``path`` (``(process, folder, result path)``), or None."""
    key = _key(path)
    return _STARTED.pop(key, None) if key is not None else None


def discard(started) -> None:
    """Stop a child (if still running) and remove its temporary folder."""
    import shutil

    proc, td, _ = started
    if proc.poll() is None:
        proc.kill()
    try:
        proc.communicate()
    except (OSError, ValueError):
        pass
    shutil.rmtree(td, ignore_errors=True)


def _discard_all() -> None:
    while _STARTED:
        discard(_STARTED.popitem()[1])
