"""Small file helpers shared by the readers and writers (atomic writes, path checks).

Standard library only (numpy is used by :func:`jsonable` when the caller has loaded it) and outside :mod:`gaitopt.io`,
whose package import loads numpy and every reader/writer (0.25 s): the parent of ``gaitopt batch`` records each
finished trial with :func:`atomic_write_text` while its workers wait for their next trial.  Re-exported as
:mod:`gaitopt.io.files`.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any, Iterator

from gaitopt.errors import InputFileError

__all__ = ["atomic_output", "atomic_write_text", "check_readable", "check_output_folder", "is_results_folder", "output_folder", "jsonable", "publish_mode",
           "check_results_folder"]


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, *, suffix: str = ".tmp", create_parents: bool = False) -> Iterator[Path]:
    """Context manager for writing ``path`` atomically: yield a temporary path, then rename it onto ``path``.

    The temporary file is created empty (``.<name>.XXXX<suffix>``) in the destination folder, so the
    rename is atomic. On a normal exit it is given mode ``0o644`` and renamed onto ``path``; on an
    exception it is removed and the destination is left untouched.

    Parameters
    ----------
    path : str or path-like
        Destination.
    suffix : str, default ".tmp"
        Ending of the temporary name; writers that infer the format from it (e.g. matplotlib's
        ``savefig``) need the real extension, such as ``".png"``.
    create_parents : bool, default False
        Create missing parent folders. Otherwise a missing folder is an :class:`InputFileError`.

    Yields
    ------
    pathlib.Path
        The temporary path to write to.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if create_parents:
        folder.mkdir(parents=True, exist_ok=True)
    elif not folder.is_dir():
        raise InputFileError(f"{path}: folder {folder} does not exist; create it first")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=folder)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def atomic_write_text(path: str | os.PathLike, text: str, *, create_parents: bool = False) -> Path:
    """Write ``text`` (UTF-8, ``\\n`` line ends) to ``path`` atomically: a temporary file in the same folder, then rename.

    Parameters
    ----------
    path : str or path-like
        Destination.
    text : str
    create_parents : bool, default False
        Create missing parent folders; otherwise the folder must exist (:class:`InputFileError`).

    Returns
    -------
    pathlib.Path
        The destination path.
    """
    with atomic_output(path, create_parents=create_parents) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
    return Path(path)


def _existing_ancestor(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_output_folder(path: str | os.PathLike, *, option: str = "--out") -> Path:
    """Check that ``path`` can become an output folder, before any work is done; return it as a Path.

    Refused (:class:`InputFileError`, one line naming ``option``): an existing file that is not a
    folder (it is never replaced), a path below a file, and a folder (or the nearest existing parent
    of a folder to create) that this user cannot write to.

    Parameters
    ----------
    path : str or path-like
    option : str
        The command-line option that gave the path, for the message.

    Returns
    -------
    pathlib.Path
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputFileError(f"{option} {p}: is an existing file, not a folder; give a folder path (the file is left as it is)")
    anc = _existing_ancestor(p)
    if not anc.is_dir():
        raise InputFileError(f"{option} {p}: cannot create this folder, {anc} is a file; give another folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        what = "folder" if anc == p.absolute() else f"folder {anc} (where {p} would be created)"
        raise InputFileError(f"{option} {p}: the {what} is not writable; choose another folder with {option}")
    return p


def is_results_folder(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a folder a gaitopt run wrote (it holds the run's ``summary.json``).

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    bool
    """
    p = Path(path)
    return p.is_dir() and (p / "summary.json").is_file()


def check_results_folder(path: str | os.PathLike, *, option: str = "--out") -> Path:
    """Check that ``path`` may be replaced whole by a run's results (``gaitopt run``, :meth:`gaitopt.pipeline.Results.write`).

    The results replace the whole folder (atomically), so it must be new, empty, or an earlier gaitopt output (it has
    ``summary.json``); besides, :func:`check_output_folder` (an existing file is never replaced).

    Parameters
    ----------
    path : str or path-like
    option : str
        What gave the path (``--out``, ``out_dir``), for the message.

    Returns
    -------
    pathlib.Path
    """
    out = check_output_folder(path, option=option)
    if out.is_dir() and any(out.iterdir()) and not is_results_folder(out):
        raise InputFileError(f"{option} {out}: is a folder with other files in it, not an earlier gaitopt output (no summary.json); "
                             "the results replace the whole folder: give a new or empty folder")
    return out


def publish_mode(folder: str | os.PathLike) -> None:
    """Give a temporary folder about to become an output folder the mode a new folder gets (``0o777`` less the umask).

    ``tempfile.mkdtemp`` makes its folders private (0700), which would leave reports that others (a colleague, a web
    server serving ``index.html``) cannot open.

    Parameters
    ----------
    folder : str or path-like
    """
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(folder, 0o777 & ~umask)


@contextlib.contextmanager
def output_folder(path: str | os.PathLike, *, option: str = "--out") -> Iterator[Path]:
    """All-or-nothing output into a folder: yield a temporary folder, move its files into ``path`` on success.

    The temporary folder (``.gaitopt-partial-XXXX``) is created in ``path`` when it exists, else in
    its nearest existing parent (same file system, so the final moves are renames). When the block
    completes, each file written there is renamed into ``path`` (created, with missing parents, only
    now; when it did not exist the whole temporary folder is renamed onto it). When the block raises,
    the temporary folder is removed and ``path`` is left as it was: no half-written files, no new
    empty folder. Other files already in ``path`` are kept; files of the same name are replaced.

    Parameters
    ----------
    path : str or path-like
        Destination folder; checked with :func:`check_output_folder`.
    option : str
        The command-line option that gave the path, for messages.

    Yields
    ------
    pathlib.Path
        The temporary folder to write into (same file names as the final ones).
    """
    out = check_output_folder(path, option=option)
    existed = out.is_dir()
    base = out if existed else _existing_ancestor(out)
    try:
        stage = Path(tempfile.mkdtemp(prefix=".gaitopt-partial-", dir=base))
    except OSError as e:
        raise InputFileError(f"{option} {out}: cannot write in {base}: {e.strerror}; choose another folder with {option}") from None
    try:
        yield stage
        try:
            if not existed:
                out.parent.mkdir(parents=True, exist_ok=True)
                publish_mode(stage)
                os.replace(stage, out)
            else:
                for src in sorted(stage.rglob("*")):
                    if src.is_dir():
                        continue
                    dest = out / src.relative_to(stage)
                    dest.parent.mkdir(parents=True, exist_ok=True)
                    os.replace(src, dest)
        except OSError as e:
            raise InputFileError(f"{option} {out}: cannot move the results into place ({e}); "
                                 f"choose another folder with {option}") from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def check_readable(path: str | os.PathLike, *, what: str = "file") -> Path:
    """Return ``path`` as a Path, raising :class:`InputFileError` if it is missing, a folder or empty.

    Parameters
    ----------
    path : str or path-like
    what : str
        Word used in the message (e.g. ``"C3D file"``).

    Returns
    -------
    pathlib.Path
    """
    p = Path(path)
    if not p.exists():
        raise InputFileError(f"{p}: {what} not found; check the path")
    if p.is_dir():
        raise InputFileError(f"{p}: is a folder, expected a {what}")
    if p.stat().st_size == 0:
        raise InputFileError(f"{p}: {what} is empty (0 bytes); re-export it from the capture software")
    return p


def jsonable(x: Any, *, max_array_size: int = 64) -> Any:
    """``x`` with numpy values made JSON-safe, for the ``summary.json`` files the CLI and studies write.

    Dict keys become ``str``; lists/tuples are converted element-wise; numpy arrays become lists, or
    ``None`` when larger than ``max_array_size`` elements (summaries carry numbers, not series); numpy
    scalars become Python scalars; paths become ``str``. Anything else is returned unchanged.

    Parameters
    ----------
    x : object
    max_array_size : int, default 64

    Returns
    -------
    object
    """
    if isinstance(x, dict):
        return {str(k): jsonable(v, max_array_size=max_array_size) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v, max_array_size=max_array_size) for v in x]
    np = sys.modules.get("numpy")  # no numpy value exists where numpy is not loaded
    if np is not None and isinstance(x, np.ndarray):
        return None if x.size > max_array_size else x.tolist()
    if np is not None and isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, os.PathLike):
        return os.fspath(x)
    return x
