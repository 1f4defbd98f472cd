"""Parent side of the guarded C3D reader: start the ezc3d child process (:mod:`gaitopt.io._c3d_child`).

Standard library only and outside :mod:`gaitopt.io` (whose package import pulls in numpy), so that
the command line can start the child first thing (:func:`gaitopt.cli.start_reading_c3d`): the child
then reads the file while this process imports numpy and the rest, and :func:`gaitopt.io.read_c3d`
claims its result with :func:`take`.

A batch worker reads many files: :func:`keep_reader` makes it keep one child for all of them
(:func:`read_served`), so that the child's start (Python, numpy and ezc3d imports: about 0.3 s CPU,
more than ezc3d's own read of a short trial) is paid once per worker rather than once per file. The
child is still a separate process with a memory limit per file and a timeout, and a crash or hang
costs only that child (a new one serves the next file).
"""

from __future__ import annotations

import os
import sys

__all__ = ["CHILD", "limits", "spawn", "start", "take", "discard", "keep_reader", "read_served"]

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


def _child_env() -> dict:
    return dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")


def spawn(path, script=None):
    """Start a child reading ``path`` (running ``script``, default :data:`CHILD`); returns ``(process, temporary folder, result path)``."""
    import subprocess
    import tempfile

    size = os.path.getsize(path)
    td = tempfile.mkdtemp(prefix="gaitopt_c3d_")
    out = os.path.join(td, "raw.pickle")
    proc = subprocess.Popen([sys.executable, str(script or CHILD), str(path), out, str(limits(size)[1])],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_child_env())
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

        atexit.register(discard_started)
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


def discard_started() -> None:
    """Stop every child :func:`start` started that no read claimed (a command that stopped before reading its file)."""
    while _STARTED:
        discard(_STARTED.popitem()[1])


_SERVER: dict = {"enabled": False, "proc": None, "dir": None, "n": 0, "lock": None}


def keep_reader(enabled: bool = True) -> None:
    """Serve every guarded read of this process from one long-lived child (:func:`read_served`); False stops it."""
    import threading

    if _SERVER["lock"] is None:
        _SERVER["lock"] = threading.Lock()
    _SERVER["enabled"] = bool(enabled)
    if not enabled:
        with _SERVER["lock"]:
            _stop_server()


def serving() -> bool:
    """Whether :func:`keep_reader` is on in this process."""
    return _SERVER["enabled"]


def _stop_server() -> None:
    import shutil

    proc, _SERVER["proc"] = _SERVER["proc"], None
    if proc is not None:
        try:
            proc.stdin.close()
        except OSError:
            pass
        try:
            proc.wait(timeout=5)
        except Exception:  # noqa: BLE001 - a child that does not stop is killed
            proc.kill()
            proc.wait()
    if _SERVER["dir"] is not None:
        shutil.rmtree(_SERVER["dir"], ignore_errors=True)
        _SERVER["dir"] = None


def _server():
    import subprocess
    import tempfile

    proc = _SERVER["proc"]
    if proc is not None and proc.poll() is None:
        return proc
    if proc is not None:
        _stop_server()
    if not _SERVER.get("atexit"):
        import atexit

        atexit.register(lambda: keep_reader(False))
        _SERVER["atexit"] = True
    _SERVER["dir"] = tempfile.mkdtemp(prefix="gaitopt_c3d_")
    # stderr to a file: a pipe nobody reads between requests could fill and block the child
    err = open(os.path.join(_SERVER["dir"], "stderr.txt"), "wb")
    try:
        _SERVER["proc"] = subprocess.Popen([sys.executable, CHILD, "--serve", _SERVER["dir"]], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                           stderr=err, env=_child_env(), text=True, bufsize=1)
    finally:
        err.close()
    return _SERVER["proc"]


def read_served(path, timeout_s: float):
    """Read ``path`` in the serving child; the child's pickled answer (``{"ok": raw}`` or ``{"error", "message"}``).

    Returns
    -------
    dict or tuple
        The answer, or ``("timeout", None)`` (the child was stopped) or ``("died", returncode, stderr tail)``
        when the child did not answer; the next call starts a new child.
    """
    import json
    import pickle
    import select

    with _SERVER["lock"]:
        proc = _server()
        _SERVER["n"] += 1
        out = os.path.join(_SERVER["dir"], f"raw{_SERVER['n']}.pickle")
        try:
            proc.stdin.write(json.dumps([os.fspath(path), out, limits(os.path.getsize(path))[1]]) + "\n")
            proc.stdin.flush()
            ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
            line = proc.stdout.readline() if ready else None
        except (OSError, ValueError):
            line = ""
        if line is None:
            proc.kill()
            _stop_server()
            return ("timeout", None)
        if line.strip() != "done" or not os.path.exists(out):
            proc.kill()
            rc = proc.wait()
            try:
                with open(os.path.join(_SERVER["dir"], "stderr.txt"), "rb") as f:
                    tail = f.read().decode("utf-8", "replace").strip().splitlines()[-1:]
            except OSError:
                tail = []
            _stop_server()
            return ("died", rc, tail[0] if tail else "no message")
        try:
            with open(out, "rb") as f:
                return pickle.load(f)  # written by our own child process
        finally:
            os.unlink(out)
