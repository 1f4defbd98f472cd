"""Headless Chromium helpers for the report/replay browser test.

One Chromium process per call, with a fresh profile, a hard timeout (the whole process group is
killed when it expires) and the software WebGL renderer (SwiftShader) so three.js/Meshcat draws
on machines without a GPU.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["find_chromium", "run_chromium", "read_png"]

_CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")

# Flags for a quiet, offline, headless run (root needs --no-sandbox; containers have a small /dev/shm).
_BASE_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
    "--hide-scrollbars",
    # No network at all: the pages must be self-contained, and a stray fetch cannot stall the run.
    "--host-resolver-rules=MAP * ~NOTFOUND",
)
# Software WebGL: Chromium no longer falls back to SwiftShader silently.
_WEBGL_FLAGS = ("--use-angle=swiftshader", "--enable-unsafe-swiftshader")


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome binary: ``$GAITOPT_CHROMIUM``, else the first one on ``PATH``; None if none."""
    env = os.environ.get("GAITOPT_CHROMIUM")
    if env and shutil.which(env):
        return shutil.which(env)
    for name in _CANDIDATES:
        found = shutil.which(name)
        if found:
            return found
    return None


def run_chromium(binary: str, page: str | os.PathLike, *, screenshot: str | os.PathLike | None = None,
                 dump_dom: bool = False, window: tuple[int, int] = (1280, 900),
                 virtual_time_ms: int | None = None, timeout: float = 60.0, fragment: str = "") -> str:
    """Open a local HTML file in headless Chromium; take a screenshot or dump the DOM.

    Parameters
    ----------
    binary : str
        Chromium executable.
    page : path-like
        Local HTML file.
    screenshot : path-like, optional
        PNG to write (viewport of size ``window``).
    dump_dom : bool, default False
        Return the serialised DOM after the page's scripts ran.
    window : (int, int), default (1280, 900)
        Viewport width and height, px.
    virtual_time_ms : int, optional
        ``--virtual-time-budget``: virtual time to let scripts/animations run before capture.
        Avoid it for WebGL pages with a render loop (Meshcat): every virtual frame is rendered in
        software, and the run can take minutes.  Without it Chromium captures once the page loaded
        and drew its first frames.
    timeout : float, default 60
        Wall-clock limit, s; on expiry the process group is killed and ``TimeoutError`` raised.
    fragment : str, default ""
        Appended to the page's URL after ``#``.

    Returns
    -------
    str
        Chromium's stdout (the DOM when ``dump_dom``).

    Raises
    ------
    TimeoutError
        Chromium did not finish in ``timeout`` s.
    RuntimeError
        Chromium exited non-zero, or the screenshot was not written.
    """
    if (screenshot is None) == (not dump_dom):
        raise ValueError("run_chromium: give exactly one of screenshot= or dump_dom=True")
    url = Path(page).resolve().as_uri() + (f"#{fragment}" if fragment else "")
    with tempfile.TemporaryDirectory(prefix="gaitopt-chromium-") as profile:
        cmd = [binary, *_BASE_FLAGS, *_WEBGL_FLAGS, f"--user-data-dir={profile}", f"--window-size={window[0]},{window[1]}"]
        if virtual_time_ms is not None:
            cmd.append(f"--virtual-time-budget={int(virtual_time_ms)}")
        if screenshot is not None:
            screenshot = Path(screenshot)
            if screenshot.exists():
                screenshot.unlink()
            cmd.append(f"--screenshot={screenshot}")
        else:
            cmd.append("--dump-dom")
        cmd.append(url)
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                                start_new_session=True, text=True, errors="replace")
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
            raise TimeoutError(f"chromium did not finish {url} within {timeout:.0f} s") from None
        finally:
            # Chromium helpers (GPU, renderer) share the group; make sure none outlive the call.
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    if proc.returncode != 0:
        raise RuntimeError(f"chromium exited {proc.returncode} on {url}: {err.strip()[-2000:]}")
    if screenshot is not None and not Path(screenshot).is_file():
        raise RuntimeError(f"chromium wrote no screenshot for {url}: {err.strip()[-2000:]}")
    return out


def read_png(path: str | os.PathLike) -> np.ndarray:
    """Decode a PNG to ``uint8`` RGB, shape (H, W, 3)."""
    import matplotlib.image as mpimg

    a = mpimg.imread(os.fspath(path))
    if a.dtype != np.uint8:
        a = np.clip(np.rint(a * 255.0), 0, 255).astype(np.uint8)
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    return a[:, :, :3]
